//! [`proto::Participant`] for the MPS solver.
//!
//! Interface mesh: the wall particles of the flexible patch (first layer),
//! normals into the fluid, areas l0² (3D) or l0 (2D, per unit depth).
//! `advance` takes `displacement` and `velocity` (3 per interface point, at
//! the end of the window), moves the patch's wall particles and the dummies
//! behind them (linear in time across the sub-steps), and returns `pressure`
//! (1 per interface point) and the fluid probes at the end of the window.
//!
//! Feature `defer` (proto's `Advance::defer`): a deferred `advance` leaves
//! its last step pending after the pressures (`Fluid::advance_to_pending`)
//! and replies with `pressure` only. `read_checkpoint` drops the pending
//! step; `commit`, and any other call, completes it first. The implicit
//! coupler's discarded iterates so skip the correction of every particle.

use crate::probes::fluid_probes;
use crate::sensors::sensor_specs;
use crate::solver::{Fluid, FluidState};
use crate::{FluidError, FluidSection, Kind};
use proto::{
    field, Advance, AdvanceReply, Configure, ConfigureReply, Field, FinalizeReply, HelloReply,
    InterfaceMesh, Participant, ParticipantError, Role, Snapshot, PROTOCOL_VERSION,
};
use scene::{ProbeSpec, RunSection, SceneDoc, SceneError};
use serde::Deserialize;
use std::time::Instant;

/// A scene as the fluid node reads it: its own section, `[run]` and
/// `[[probe]]`; the other sections are accepted and ignored.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidScene {
    pub run: RunSection,
    pub fluid: FluidSection,
    #[serde(default)]
    pub probe: Vec<ProbeSpec>,
    #[serde(default)]
    pub structure: Option<toml::Value>,
    #[serde(default)]
    pub coupling: Option<toml::Value>,
    #[serde(default)]
    pub zenoh: Option<toml::Value>,
    #[serde(default)]
    pub output: Option<toml::Value>,
}

/// Parse, validate and build the solver from a scene document.
pub fn build(doc: &SceneDoc) -> Result<(FluidScene, Fluid), SceneError> {
    let mut sc: FluidScene = doc.parse()?;
    sc.run.validate(doc)?;
    scene::validate_probes(doc, &sc.probe)?;
    sc.fluid.validate(doc)?;
    sc.fluid.load_meshes(doc)?;
    let probes = fluid_probes(doc, &sc.probe)?;
    let sensors = sensor_specs(doc, &sc.probe)?;
    let fluid = Fluid::new(&sc.fluid, probes)
        .map(|f| f.with_sensors(&sensors, sc.run.sensor_interval()))
        .map_err(|e| match e {
            FluidError::Config { key, reason } => doc.invalid(key, reason),
            other => doc.invalid("fluid", other.to_string()),
        })?;
    Ok((sc, fluid))
}

/// The fluid participant.
#[derive(Default)]
pub struct FluidParticipant {
    fluid: Option<Fluid>,
    checkpoint: Option<FluidState>,
    threads: Option<rayon::ThreadPool>,
    /// Time spent inside the calls, s (reported by `finalize`, so the
    /// coupler can tell computing from messaging).
    busy: Busy,
}

#[derive(Default)]
struct Busy {
    /// `advance` with iteration 0 (a window's first pass) and later ones.
    first_s: f64,
    repeat_s: f64,
    checkpoint_s: f64,
    /// `commit`: the deferred correction of the accepted pass.
    commit_s: f64,
}

fn numerical(e: FluidError) -> ParticipantError {
    match e {
        FluidError::Config { .. } => ParticipantError::config(e.to_string()),
        FluidError::State(_) => ParticipantError::state(e.to_string()),
        _ => ParticipantError::numerical(e.to_string()),
    }
}

impl FluidParticipant {
    pub fn new() -> Self {
        Self::default()
    }

    fn fluid(&mut self) -> Result<&mut Fluid, ParticipantError> {
        self.fluid
            .as_mut()
            .ok_or_else(|| ParticipantError::state("configure has not been called"))
    }

    /// The solver with a pending (deferred) step completed.
    fn settled(&mut self) -> Result<&mut Fluid, ParticipantError> {
        let pool = self.threads.take();
        let out = match self.fluid.as_mut() {
            None => Err(ParticipantError::state("configure has not been called")),
            Some(fluid) => match &pool {
                Some(p) => p.install(|| fluid.finish_pending()),
                None => fluid.finish_pending(),
            }
            .map_err(numerical),
        };
        self.threads = pool;
        out?;
        self.fluid()
    }

    /// The solver (after configure).
    pub fn solver(&self) -> Option<&Fluid> {
        self.fluid.as_ref()
    }

    fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.threads {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }

    fn mesh(fluid: &mut Fluid) -> InterfaceMesh {
        let points = fluid.interface_points();
        let p = &fluid.params;
        let area = if p.dim == 3 { p.l0 * p.l0 } else { p.l0 };
        // Parts only for a scene with several structures (one structure's
        // mesh stays as it was).
        let several = p.interface_parts.iter().any(|&k| k > 0);
        InterfaceMesh {
            normals: p.interface_normals.clone(),
            areas: vec![area; points.len()],
            points,
            parts: if several {
                p.interface_parts.clone()
            } else {
                Vec::new()
            },
            elements: Vec::new(),
            surface: p.polygons.is_some(),
        }
    }
}

fn vec3(values: &[f64], n: usize, name: &str) -> Result<Vec<[f64; 3]>, ParticipantError> {
    if values.len() != 3 * n {
        return Err(ParticipantError::config(format!(
            "field `{name}` has {} values, expected 3 × {n} interface points",
            values.len()
        )));
    }
    if !values.iter().all(|v| v.is_finite()) {
        return Err(ParticipantError::numerical(format!(
            "field `{name}` has a non-finite value"
        )));
    }
    Ok(values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

impl Participant for FluidParticipant {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: PROTOCOL_VERSION,
            role: Role::Fluid,
            name: format!("fluid-node {}", env!("CARGO_PKG_VERSION")),
            capabilities: vec![
                "checkpoint".into(),
                "save_state".into(),
                "snapshot".into(),
                "defer".into(),
            ],
        }
    }

    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        let doc = SceneDoc::from_text("<configure>", &req.scene, &[])
            .map_err(|e| ParticipantError::config(e.to_string()))?;
        if req.threads > 0 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(req.threads as usize)
                .build()
                .map_err(|e| ParticipantError::config(format!("thread pool: {e}")))?;
            self.threads = Some(pool);
        }
        let (_, mut fluid) = self
            .install(|| build(&doc))
            .map_err(|e| ParticipantError::config(e.to_string()))?;
        let mesh = Self::mesh(&mut fluid);
        let probes = fluid.probe_columns();
        let sensors = fluid.sensor_columns().to_vec();
        let dt_max = fluid.params.dt_max;
        self.fluid = Some(fluid);
        self.checkpoint = None;
        Ok(ConfigureReply {
            version: PROTOCOL_VERSION,
            mesh,
            probes,
            dt_max,
            sensors,
        })
    }

    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        let t0 = Instant::now();
        let fluid = self.settled()?;
        let s = fluid.state().clone();
        // The coupler will repeat the steps from here: keep their caches.
        fluid.expect_repeat();
        self.checkpoint = Some(s);
        self.busy.checkpoint_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        let t0 = Instant::now();
        let (Some(fluid), Some(ck)) = (self.fluid.as_mut(), self.checkpoint.as_ref()) else {
            return Err(ParticipantError::state(if self.fluid.is_none() {
                "configure has not been called"
            } else {
                "read_checkpoint without write_checkpoint"
            }));
        };
        // A deferred pass that is still pending wrote nothing of the state
        // but the wall patch: dropping it puts the checkpoint back without
        // a copy. Otherwise the copy (`set_state` drops a pending step too).
        if !fluid.drop_pending_to(ck) {
            fluid.set_state(ck.clone()).map_err(numerical)?;
        }
        // The undone pass's sensor rows are void.
        fluid.take_sensor_rows();
        fluid.expect_repeat();
        self.busy.checkpoint_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        let t0 = Instant::now();
        // A deferred pass not dropped by `read_checkpoint` nor committed is
        // completed first (the next window's advance starts from its end).
        self.settled()?;
        let pool = self.threads.take();
        let out = match self.fluid.as_mut() {
            None => Err(ParticipantError::state("configure has not been called")),
            Some(fluid) => match &pool {
                Some(p) => p.install(|| advance_impl(fluid, req)),
                None => advance_impl(fluid, req),
            },
        };
        self.threads = pool;
        let dt = t0.elapsed().as_secs_f64();
        if req.iteration == 0 {
            self.busy.first_s += dt;
        } else {
            self.busy.repeat_s += dt;
        }
        out
    }

    fn commit(&mut self) -> Result<AdvanceReply, ParticipantError> {
        let t0 = Instant::now();
        self.settled()?;
        let pool = self.threads.take();
        let out = match self.fluid.as_mut() {
            None => Err(ParticipantError::state("configure has not been called")),
            Some(fluid) => {
                let end = |f: &mut Fluid| {
                    let series = f.take_sensor_rows();
                    (f.probe_values(), energies(f), f.dt_allowed(), series)
                };
                Ok(match &pool {
                    Some(p) => p.install(|| end(fluid)),
                    None => end(fluid),
                })
            }
        };
        self.threads = pool;
        let (probes, (ke, pe), dt_next, series) = out?;
        self.busy.commit_s += t0.elapsed().as_secs_f64();
        Ok(AdvanceReply {
            version: PROTOCOL_VERSION,
            fields: vec![],
            dt_next,
            probes,
            substeps: 0,
            stats: vec![
                ("kinetic_energy".into(), ke),
                ("potential_energy".into(), pe),
            ],
            series,
        })
    }

    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        let fluid = self.settled()?;
        let s = fluid.state();
        let idx: Vec<usize> = (0..s.pos.len())
            .filter(|&i| s.kind[i] == Kind::Fluid)
            .collect();
        let points = idx.iter().map(|&i| s.pos[i]).collect();
        let pressure = idx.iter().map(|&i| s.pressure[i]).collect();
        let velocity = idx.iter().flat_map(|&i| s.vel[i]).collect();
        // Displacement from the start and the stable id, to follow a
        // particle between frames.
        let displacement = idx.iter().flat_map(|&i| s.displacement(i)).collect();
        let id = idx.iter().map(|&i| f64::from(s.id[i])).collect();
        Ok(Snapshot {
            version: PROTOCOL_VERSION,
            t: s.t,
            points,
            quads: vec![],
            scalars: vec![
                Field::new("pressure", 1, pressure),
                Field::new("velocity", 3, velocity),
                Field::new("displacement", 3, displacement),
                Field::new("id", 1, id),
            ],
        })
    }

    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        let fluid = self.settled()?;
        rmp_serde::to_vec_named(fluid.state())
            .map_err(|e| ParticipantError::new(proto::ErrorKind::Internal, e.to_string()))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), ParticipantError> {
        let s: FluidState = rmp_serde::from_slice(bytes)
            .map_err(|e| ParticipantError::state(format!("cannot decode fluid state: {e}")))?;
        let fluid = self.fluid()?;
        fluid.set_state(s).map_err(numerical)?;
        fluid.forget_warm_starts();
        Ok(())
    }

    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        let busy = [
            ("busy_advance_first_s", self.busy.first_s),
            ("busy_advance_repeat_s", self.busy.repeat_s),
            ("busy_checkpoint_s", self.busy.checkpoint_s),
            ("busy_commit_s", self.busy.commit_s),
        ];
        let fluid = self.settled()?;
        let s = fluid.state();
        let mean_it = if s.ppe_solves > 0 {
            s.ppe_iterations as f64 / s.ppe_solves as f64
        } else {
            0.0
        };
        Ok(FinalizeReply {
            version: PROTOCOL_VERSION,
            summary: vec![
                ("steps".into(), s.step as f64),
                ("particles_fluid".into(), fluid.count(Kind::Fluid) as f64),
                ("particles_total".into(), fluid.len() as f64),
                ("mean_ppe_iterations".into(), mean_it),
            ]
            .into_iter()
            .chain(busy.iter().map(|&(k, v)| (k.to_string(), v)))
            .collect(),
        })
    }
}

fn advance_impl(fluid: &mut Fluid, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
    check_window(fluid, req)?;
    let (disp, vel) = patch_fields(fluid, req)?;
    let patch = match (&disp, &vel) {
        (Some(d), Some(v)) => Some((d.as_slice(), v.as_slice())),
        _ => None,
    };
    let mut tally = Tally::default();
    let on_step = |st: &crate::solver::StepStats| tally.add(st);
    let t_end = req.t + req.dt;
    let substeps = if req.defer {
        fluid.advance_to_pending(t_end, patch, on_step)
    } else {
        fluid.advance_to(t_end, patch, on_step)
    }
    .map_err(numerical)?;
    let pressure = fluid.interface_pressure();
    // A deferred pass has no end state yet: `commit` gives its probes,
    // next step and energies.
    let (probes, dt_next, energy) = if req.defer {
        (vec![], 0.0, vec![])
    } else {
        let (ke, pe) = energies(fluid);
        (
            fluid.probe_values(),
            fluid.dt_allowed(),
            vec![
                ("kinetic_energy".into(), ke),
                ("potential_energy".into(), pe),
            ],
        )
    };
    Ok(AdvanceReply {
        version: PROTOCOL_VERSION,
        fields: vec![Field::new("pressure", 1, pressure)],
        dt_next,
        probes,
        substeps,
        stats: tally.stats(substeps).into_iter().chain(energy).collect(),
        series: fluid.take_sensor_rows(),
    })
}

/// The window must have a positive length and start where the fluid is.
fn check_window(fluid: &Fluid, req: &Advance) -> Result<(), ParticipantError> {
    if !(req.dt.is_finite() && req.dt > 0.0) {
        return Err(ParticipantError::config(format!(
            "window dt = {} is not positive",
            req.dt
        )));
    }
    let t = fluid.state().t;
    if (req.t - t).abs() > 1e-9 * req.dt.max(1e-12) + 1e-12 * t.abs() {
        return Err(ParticipantError::state(format!(
            "advance from t = {} but the fluid is at t = {t}",
            req.t
        )));
    }
    Ok(())
}

type PatchEnd = (Option<Vec<[f64; 3]>>, Option<Vec<[f64; 3]>>);

/// The wall patch's displacement and velocity at the window's end from the
/// request's fields. Displacement without velocity: the velocity is the
/// mean over the window.
fn patch_fields(fluid: &Fluid, req: &Advance) -> Result<PatchEnd, ParticipantError> {
    let ni = fluid.params.n_interface;
    let disp = field(&req.fields, "displacement")
        .map(|f| vec3(&f.values, ni, "displacement"))
        .transpose()?;
    let vel = field(&req.fields, "velocity")
        .map(|f| vec3(&f.values, ni, "velocity"))
        .transpose()?;
    let vel = match (&disp, vel) {
        (Some(d), None) => Some(
            d.iter()
                .zip(&fluid.state().patch_disp)
                .map(|(e, s)| {
                    [
                        (e[0] - s[0]) / req.dt,
                        (e[1] - s[1]) / req.dt,
                        (e[2] - s[2]) / req.dt,
                    ]
                })
                .collect::<Vec<_>>(),
        ),
        (None, Some(_)) => {
            return Err(ParticipantError::config(
                "field `velocity` given without `displacement`",
            ))
        }
        (_, v) => v,
    };
    Ok((disp, vel))
}

/// The sub-steps' PPE and reuse counts over one window.
#[derive(Default)]
struct Tally {
    iters: u64,
    maxit: u32,
    unconverged: u32,
    fallback: u32,
    warm: u32,
    reused: u32,
    extrapolated: u32,
}

impl Tally {
    fn add(&mut self, st: &crate::solver::StepStats) {
        self.warm += st.warm_started as u32;
        self.extrapolated += st.warm_extrapolated as u32;
        self.reused += st.search_reused as u32;
        self.iters += st.ppe_iterations as u64;
        self.maxit = self.maxit.max(st.ppe_iterations);
        self.unconverged += (!st.ppe_converged) as u32;
        self.fallback += st.ppe_deflation_fallback as u32;
    }

    /// The `advance` reply's stats.
    fn stats(&self, substeps: u32) -> Vec<(String, f64)> {
        let mean = if substeps > 0 {
            self.iters as f64 / substeps as f64
        } else {
            0.0
        };
        vec![
            ("ppe_iterations".into(), mean),
            ("ppe_iterations_max".into(), self.maxit as f64),
            ("ppe_unconverged_steps".into(), self.unconverged as f64),
            ("ppe_deflation_fallback_steps".into(), self.fallback as f64),
            // Sub-steps repeated from a checkpoint that reused the previous
            // iterate's PPE solution / neighbour lists.
            ("ppe_warm_started_steps".into(), self.warm as f64),
            // ... of which started from the extrapolation over earlier passes.
            ("ppe_extrapolated_steps".into(), self.extrapolated as f64),
            ("search_reused_steps".into(), self.reused as f64),
        ]
    }
}

/// Kinetic and potential energy of the fluid particles, J (per metre of
/// depth in 2D): particle mass ρ l0^dim, potential energy −m g·x measured
/// from the tank bottom's inner face. Parked spilled water (below the
/// bottom) counts with its negative height, so a run that loses water only
/// loses energy. Summed in particle order (reproducible bits).
pub fn energies(fluid: &Fluid) -> (f64, f64) {
    let s = fluid.state();
    let p = &fluid.params;
    let m = p.rho * p.l0.powi(p.dim as i32);
    // The vertical axis is the one gravity acts along (largest |g_k|).
    let k = (0..3)
        .max_by(|&a, &b| p.g[a].abs().total_cmp(&p.g[b].abs()))
        .unwrap_or(2);
    let base = if p.g[k] <= 0.0 { p.lo[k] } else { p.hi[k] };
    (0..s.pos.len())
        .filter(|&i| s.kind[i] == Kind::Fluid)
        .map(|i| {
            let v = &s.vel[i];
            (
                0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]),
                -m * p.g[k] * (s.pos[i][k] - base),
            )
        })
        .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
}

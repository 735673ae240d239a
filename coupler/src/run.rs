//! Driving a [`Coupling`] to the end time and writing what users look at:
//! `probes.csv`, `coupling.csv` (window, t, dt, iterations, residual),
//! `summary.json`, and VTK series of the fluid (`fluid.pvd`) and the
//! structure (`structure.pvd`). Every row is flushed as it is written and
//! `summary.json` is rewritten atomically at the end (status `ok`) or on
//! error (status `error` with the message), so a failed run keeps all it had.

use crate::acceleration::Method;
use crate::scheme::{CouplerState, Coupling, CouplingError, WindowReport};
use proto::{Participant, Role};
use scene::output::{write_summary, ProbeWriter};
use scene::vtk::{write_vtp, PointData, PvdSeries};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Options of a run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub name: String,
    pub end_time: f64,
    pub output_interval: f64,
    /// Interval between rows of `probes.csv` (`run.probe_interval`; 0 =
    /// every window). Rows are also written at every snapshot time.
    pub probe_interval: f64,
    pub vtk: bool,
    /// Output directory; None keeps everything in memory (tests).
    pub out: Option<PathBuf>,
    /// Write a restart checkpoint (`OUT/checkpoint/`) at the first output
    /// time after every this many windows; 0 = never.
    pub checkpoint_interval: u64,
    /// Continue from `OUT/checkpoint/` instead of starting at t = 0.
    pub resume: bool,
    /// Width of the centred moving average of `sensors_smoothed.csv`, s
    /// (`run.sensor_smoothing`; 0: none).
    pub sensor_smoothing: f64,
}

/// What a restart checkpoint holds besides the participants' own states.
#[derive(Serialize, Deserialize)]
struct RestartMeta {
    version: u32,
    coupler: CouplerState,
    k_out: u64,
    fluid_pvd: Vec<(f64, String)>,
    structure_pvd: Vec<(f64, String)>,
    /// Largest von Mises stress and the energies up to the checkpoint (so a
    /// resumed run's summary.json covers the whole run). Optional: a restart
    /// file without them resumes with none.
    #[serde(default)]
    max_vm: Option<(f64, f64, [f64; 3])>,
    #[serde(default)]
    energy: EnergyTrack,
}

const RESTART_VERSION: u32 = 1;

/// Called after every window (progress bars, logs).
pub trait Progress {
    fn window(&mut self, report: &WindowReport, end_time: f64);
}

/// How a lost node is brought back (implemented over the bus by the
/// `coupler` binary; see [`run_with_reattach`]).
pub trait Reattach {
    /// How long [`Reattach::reattach`] waits at most.
    fn timeout(&self) -> Duration;
    /// Wait (at most [`Reattach::timeout`]) for a `role` node to be back on
    /// the bus (starting a new one if this process started the lost one),
    /// say hello, and return it; configuring it is the caller's job. The
    /// error says why there is none.
    fn reattach(&mut self, role: Role) -> Result<Box<dyn Participant>, String>;
}

/// Most recoveries in one run (a node that keeps dying stops the run).
pub const MAX_RECOVERIES: u32 = 5;

/// No progress display.
pub struct Quiet;
impl Progress for Quiet {
    fn window(&mut self, _: &WindowReport, _: f64) {}
}

/// The result of a run (also written as `summary.json`).
#[derive(Clone, Debug)]
pub struct RunResult {
    pub summary: serde_json::Value,
    /// Probe names and every recorded row `(t, values)`.
    pub probe_names: Vec<String>,
    pub rows: Vec<(f64, Vec<f64>)>,
}

struct Outputs {
    probes: ProbeWriter,
    /// `sensors.csv`, when the fluid has `sensor` or `force` probes.
    sensors: Option<ProbeWriter>,
    coupling: Option<BufWriter<File>>,
    fluid_vtk: Option<PvdSeries>,
    structure_vtk: Option<PvdSeries>,
    dir: Option<PathBuf>,
    /// Largest nodal von Mises stress seen in the structure snapshots: (Pa, t, node position).
    max_vm: Option<(f64, f64, [f64; 3])>,
    energy: EnergyTrack,
}

/// Energies over the run, from the participants' `kinetic_energy`,
/// `potential_energy` and `strain_energy` stats after every window (for the
/// stability study: a blow-up shows as energy growing beyond its start).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct EnergyTrack {
    /// Fluid kinetic + potential energy after the first window, J.
    fluid_first: Option<f64>,
    /// Largest fluid kinetic + potential energy: (J, t).
    fluid_max: Option<(f64, f64)>,
    /// Largest fluid kinetic energy: (J, t).
    fluid_max_kinetic: Option<(f64, f64)>,
    /// Largest structure kinetic + strain energy: (J, t).
    structure_max: Option<(f64, f64)>,
}

impl EnergyTrack {
    fn update(&mut self, c: &Coupling) {
        let get = |role: Role, name: &str| {
            c.stats(role)
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| *v)
                .filter(|v| v.is_finite())
        };
        let t = c.time();
        let up = |slot: &mut Option<(f64, f64)>, v: f64| {
            if slot.is_none_or(|(m, _)| v > m) {
                *slot = Some((v, t));
            }
        };
        if let (Some(ke), Some(pe)) = (
            get(Role::Fluid, "kinetic_energy"),
            get(Role::Fluid, "potential_energy"),
        ) {
            self.fluid_first.get_or_insert(ke + pe);
            up(&mut self.fluid_max, ke + pe);
            up(&mut self.fluid_max_kinetic, ke);
        }
        if let (Some(ke), Some(se)) = (
            get(Role::Structure, "kinetic_energy"),
            get(Role::Structure, "strain_energy"),
        ) {
            up(&mut self.structure_max, ke + se);
        }
    }

    fn json(&self) -> serde_json::Value {
        let pair = |p: Option<(f64, f64)>| {
            p.map_or(
                serde_json::Value::Null,
                |(v, t)| serde_json::json!({ "value": v, "t": t }),
            )
        };
        serde_json::json!({
            "fluid_first_window": self.fluid_first,
            "fluid_max": pair(self.fluid_max),
            "fluid_max_kinetic": pair(self.fluid_max_kinetic),
            "structure_max": pair(self.structure_max),
        })
    }
}

impl Outputs {
    fn new(opts: &RunOptions, names: Vec<String>, sensors: Vec<String>) -> std::io::Result<Self> {
        let sensors = match (&opts.out, sensors.is_empty()) {
            (Some(dir), false) => {
                std::fs::create_dir_all(dir)?;
                Some(ProbeWriter::create_file(dir, "sensors.csv", sensors)?)
            }
            _ => None,
        };
        match &opts.out {
            Some(dir) => {
                std::fs::create_dir_all(dir)?;
                let mut c = BufWriter::new(File::create(dir.join("coupling.csv"))?);
                writeln!(
                    c,
                    "window,t,dt,iterations,residual,converged,skipped_structure"
                )?;
                c.flush()?;
                Ok(Self {
                    probes: ProbeWriter::create(dir, names)?,
                    sensors,
                    coupling: Some(c),
                    fluid_vtk: opts.vtk.then(|| PvdSeries::new(dir, "fluid")),
                    structure_vtk: opts.vtk.then(|| PvdSeries::new(dir, "structure")),
                    dir: Some(dir.clone()),
                    max_vm: None,
                    energy: EnergyTrack::default(),
                })
            }
            None => Ok(Self {
                probes: ProbeWriter::in_memory(names),
                sensors: None,
                coupling: None,
                fluid_vtk: None,
                structure_vtk: None,
                dir: None,
                max_vm: None,
                energy: EnergyTrack::default(),
            }),
        }
    }

    /// Reopen the files of an interrupted run at its checkpoint.
    fn resume(
        dir: &Path,
        (names, sensors): (Vec<String>, Vec<String>),
        meta: &RestartMeta,
        vtk: bool,
    ) -> std::io::Result<Self> {
        let t = meta.coupler.t;
        let probes = ProbeWriter::resume(dir, names, t)?;
        let sensors = if sensors.is_empty() {
            None
        } else {
            Some(ProbeWriter::resume_file(dir, "sensors.csv", sensors, t)?)
        };
        // coupling.csv: keep the windows before the checkpoint.
        let text = std::fs::read_to_string(dir.join("coupling.csv")).unwrap_or_default();
        let mut c = BufWriter::new(File::create(dir.join("coupling.csv"))?);
        writeln!(
            c,
            "window,t,dt,iterations,residual,converged,skipped_structure"
        )?;
        for line in text.lines().skip(1) {
            let w: u64 = line
                .split(',')
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(u64::MAX);
            if w < meta.coupler.window {
                writeln!(c, "{line}")?;
            }
        }
        c.flush()?;
        Ok(Self {
            probes,
            sensors,
            coupling: Some(c),
            fluid_vtk: vtk.then(|| PvdSeries::resume(dir, "fluid", meta.fluid_pvd.clone())),
            structure_vtk: vtk
                .then(|| PvdSeries::resume(dir, "structure", meta.structure_pvd.clone())),
            dir: Some(dir.to_path_buf()),
            max_vm: meta.max_vm,
            energy: meta.energy.clone(),
        })
    }

    /// Append the accepted windows' sensor rows.
    fn sensor_rows(&mut self, rows: &[f64]) -> std::io::Result<()> {
        let Some(w) = self.sensors.as_mut() else {
            return Ok(());
        };
        let width = 1 + w.names().len();
        for row in rows.chunks_exact(width) {
            w.push(row[0], &row[1..])?;
        }
        Ok(())
    }

    fn window(&mut self, r: &WindowReport) -> std::io::Result<()> {
        if let Some(c) = self.coupling.as_mut() {
            writeln!(
                c,
                "{},{:.9e},{:.6e},{},{:.6e},{},{}",
                r.window,
                r.t,
                r.dt,
                r.iterations,
                r.residual,
                u8::from(r.converged),
                u8::from(r.skipped_structure)
            )?;
            c.flush()?;
        }
        Ok(())
    }

    fn snapshot(&mut self, c: &mut Coupling, t: f64) -> Result<(), CouplingError> {
        for role in [Role::Fluid, Role::Structure] {
            let has_series = match role {
                Role::Fluid => self.fluid_vtk.is_some(),
                Role::Structure => self.structure_vtk.is_some(),
            };
            // The structure's snapshot is small: always taken, for the
            // largest von Mises stress over the run.
            if !has_series && role == Role::Fluid {
                continue;
            }
            let (window, time) = (c.windows(), t);
            let Some(p) = c.participant(role) else {
                continue;
            };
            let snap = p.snapshot().map_err(|source| CouplingError::Participant {
                role: role.as_str(),
                verb: "snapshot",
                window,
                t: time,
                source,
            })?;
            if snap.points.is_empty() {
                continue;
            }
            if role == Role::Structure {
                self.track_von_mises(&snap, t);
            }
            let series = match role {
                Role::Fluid => self.fluid_vtk.as_mut(),
                Role::Structure => self.structure_vtk.as_mut(),
            };
            if let Some(series) = series {
                write_snapshot(&series.next_path(), &snap)?;
                series.push(t)?;
            }
        }
        Ok(())
    }

    fn track_von_mises(&mut self, snap: &proto::Snapshot, t: f64) {
        let Some(f) = snap
            .scalars
            .iter()
            .find(|f| f.name == "von_mises" && f.components == 1)
        else {
            return;
        };
        for (i, &v) in f.values.iter().enumerate() {
            if v.is_finite() && self.max_vm.as_ref().is_none_or(|m| v > m.0) {
                if let Some(p) = snap.points.get(i) {
                    self.max_vm = Some((v, t, *p));
                }
            }
        }
    }
}

/// Write one participant snapshot as `.vtp` (1- and 3-component fields).
pub fn write_snapshot(path: &Path, snap: &proto::Snapshot) -> std::io::Result<()> {
    let n = snap.points.len();
    let vectors: Vec<(String, Vec<[f64; 3]>)> = snap
        .scalars
        .iter()
        .filter(|f| f.components == 3 && f.values.len() == 3 * n)
        .map(|f| {
            (
                f.name.clone(),
                f.values.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            )
        })
        .collect();
    let mut data: Vec<PointData<'_>> = snap
        .scalars
        .iter()
        .filter(|f| f.components == 1 && f.values.len() == n)
        .map(|f| PointData::Scalar(&f.name, &f.values))
        .collect();
    for (name, v) in &vectors {
        data.push(PointData::Vector(name, v));
    }
    let quads: Vec<[usize; 4]> = snap
        .quads
        .iter()
        .map(|q| [q[0] as usize, q[1] as usize, q[2] as usize, q[3] as usize])
        .filter(|q| q.iter().all(|&i| i < n))
        .collect();
    write_vtp(path, &snap.points, &quads, &data)
}

/// Run to `opts.end_time`. On error, `summary.json` still records what was
/// done and the error message.
pub fn run(
    c: &mut Coupling,
    opts: &RunOptions,
    progress: &mut dyn Progress,
) -> Result<RunResult, CouplingError> {
    run_with_reattach(c, opts, progress, None)
}

/// [`run`], and when a node is lost (a call fails with
/// [`proto::ErrorKind::Unavailable`]) and `reattach` is given: wait for the
/// node to come back, configure both nodes again, roll the coupler and both
/// nodes back to the last restart checkpoint in `OUT/checkpoint/` (the
/// `--resume` path: probes.csv and coupling.csv are cut back to it) and go
/// on. Without a checkpoint, or when the node does not come back in time,
/// the run stops with [`CouplingError::NotReattached`]. At most
/// [`MAX_RECOVERIES`] times per run.
pub fn run_with_reattach(
    c: &mut Coupling,
    opts: &RunOptions,
    progress: &mut dyn Progress,
    reattach: Option<&mut dyn Reattach>,
) -> Result<RunResult, CouplingError> {
    let start = Instant::now();
    let names = c.probe_names();
    let mut k_out = 1;
    let mut out = match (&opts.out, opts.resume) {
        (Some(dir), true) => {
            let meta = load_checkpoint(c, dir)?;
            k_out = meta.k_out;
            tracing::info!(t = meta.coupler.t, window = meta.coupler.window, "resuming");
            Outputs::resume(dir, (names.clone(), c.sensor_names()), &meta, opts.vtk)?
        }
        _ => Outputs::new(opts, names.clone(), c.sensor_names())?,
    };
    let mut rows = Vec::new();
    let mut recoveries = 0;
    let result = drive(
        c,
        opts,
        progress,
        &mut out,
        &mut rows,
        k_out,
        reattach,
        &mut recoveries,
    );
    let wall = start.elapsed().as_secs_f64();
    let windows = c.windows();
    let mut summary = serde_json::json!({
        "status": if result.is_ok() { "ok" } else { "error" },
        "name": opts.name,
        "scheme": c.config().scheme_name(),
        "wall_time_s": wall,
        "t_end": c.time(),
        "windows": windows,
        "mean_iterations": if windows > 0 { c.total_iterations as f64 / windows as f64 } else { 0.0 },
        "max_iterations": c.max_iterations_seen,
        "unconverged_windows": c.unconverged_windows,
        "skipped_structure_windows": c.skipped_windows,
        "mapping_rebuilds": c.mapping_rebuilds,
        "coupled": c.is_coupled(),
        "reattached": recoveries,
        "probes": out.probes.stats_json(),
        "energy": out.energy.json(),
        "time_s": c.time_json(),
    });
    if matches!(c.config().method(), Method::IqnImvj { .. }) {
        summary["jacobian_resets"] = serde_json::json!(c.jacobian_resets());
    }
    if matches!(c.config().method(), Method::IqnIls { .. }) {
        summary["iqn_restarts"] = serde_json::json!(c.iqn_restarts());
    }
    if let Some((v, t, p)) = out.max_vm {
        summary["max_von_mises"] = serde_json::json!({ "value": v, "t": t, "position": p });
    }
    if let Err(e) = &result {
        summary["error"] = serde_json::Value::String(e.to_string());
    }
    if result.is_ok() {
        match c.finalize() {
            Ok(entries) => {
                for (k, v) in entries {
                    summary[k] = serde_json::json!(v);
                }
            }
            Err(e) => {
                summary["status"] = "error".into();
                summary["error"] = serde_json::Value::String(e.to_string());
            }
        }
    }
    if let Some(dir) = &out.dir {
        if out.sensors.is_some() {
            summary["sensors"] = out
                .sensors
                .as_ref()
                .map_or(serde_json::Value::Null, |w| w.stats_json());
            scene::series::write_smoothed(dir, opts.sensor_smoothing)?;
        }
        write_summary(dir, &summary)?;
    }
    result?;
    Ok(RunResult {
        summary,
        probe_names: names,
        rows,
    })
}

#[allow(clippy::too_many_arguments)]
fn drive(
    c: &mut Coupling,
    opts: &RunOptions,
    progress: &mut dyn Progress,
    out: &mut Outputs,
    rows: &mut Vec<(f64, Vec<f64>)>,
    mut k_out: u64,
    mut reattach: Option<&mut dyn Reattach>,
    recoveries: &mut u32,
) -> Result<(), CouplingError> {
    // Initial state: probes are not known before the first advance, so the
    // first row is written after the first output interval; snapshots start at t = 0.
    if !opts.resume {
        out.snapshot(c, 0.0)?;
    }
    let eps = 1e-9 * opts.output_interval;
    let mut last_ckpt = c.windows();
    while c.time() < opts.end_time - eps {
        let e = match window(c, opts, progress, out, rows, &mut k_out, &mut last_ckpt) {
            Ok(()) => continue,
            Err(e) => e,
        };
        let (Some(r), Some(role)) = (reattach.as_deref_mut(), e.lost_role()) else {
            return Err(e);
        };
        if *recoveries >= MAX_RECOVERIES {
            tracing::error!(
                recoveries = *recoveries,
                "a node was lost again; no more re-attaching"
            );
            return Err(e);
        }
        *recoveries += 1;
        let meta = recover(c, opts, out, rows, r, role, e)?;
        k_out = meta.k_out;
        last_ckpt = meta.coupler.window;
    }
    Ok(())
}

/// One window and the outputs due after it.
fn window(
    c: &mut Coupling,
    opts: &RunOptions,
    progress: &mut dyn Progress,
    out: &mut Outputs,
    rows: &mut Vec<(f64, Vec<f64>)>,
    k_out: &mut u64,
    last_ckpt: &mut u64,
) -> Result<(), CouplingError> {
    let eps = 1e-9 * opts.output_interval;
    let next_out = (*k_out as f64 * opts.output_interval).min(opts.end_time);
    let next_probe = scene::next_probe_time(c.time(), opts.probe_interval, opts.end_time);
    let dt = c.next_dt_per_step(
        next_out.min(next_probe) - c.time(),
        opts.probe_interval <= 0.0,
    );
    let report = c.step(dt)?;
    out.window(&report)?;
    out.sensor_rows(&c.take_series())?;
    out.energy.update(c);
    progress.window(&report, opts.end_time);
    let at_out = c.time() >= next_out - eps;
    let at_probe =
        opts.probe_interval <= 0.0 || c.time() >= next_probe - 1e-9 * opts.probe_interval;
    if at_out || at_probe {
        let values = c.probe_values();
        out.probes.push(c.time(), &values)?;
        rows.push((c.time(), values));
    }
    if at_out {
        out.snapshot(c, c.time())?;
        *k_out += 1;
        if opts.checkpoint_interval > 0 && c.windows() - *last_ckpt >= opts.checkpoint_interval {
            if let Some(dir) = &out.dir {
                save_checkpoint(c, dir, *k_out, out)?;
                *last_ckpt = c.windows();
            }
        }
    }
    Ok(())
}

/// Bring back the node of `role` lost with error `lost` (and any other
/// found lost on the way), reconfigure both nodes, and restore the last
/// checkpoint into them, the coupler and the output files.
fn recover(
    c: &mut Coupling,
    opts: &RunOptions,
    out: &mut Outputs,
    rows: &mut Vec<(f64, Vec<f64>)>,
    r: &mut dyn Reattach,
    role: Role,
    lost: CouplingError,
) -> Result<RestartMeta, CouplingError> {
    let (window, t) = (c.windows(), c.time());
    let cause = lost.to_string();
    let fail = |role: Role, waited: Duration, reason: String| CouplingError::NotReattached {
        role: role.as_str(),
        window,
        t,
        waited_s: waited.as_secs_f64(),
        reason,
        cause: cause.clone(),
    };
    let Some(dir) = out.dir.clone() else {
        return Err(lost);
    };
    if !dir.join("checkpoint").exists() && !dir.join("checkpoint.old").exists() {
        return Err(fail(
            role,
            Duration::ZERO,
            format!(
                "no restart checkpoint in {} yet to roll back to",
                dir.display()
            ),
        ));
    }
    let start = Instant::now();
    let mut pending = vec![(role, cause.clone())];
    // Each pass re-attaches at least one more lost node; two nodes → at
    // most three passes (the last one succeeds or fails for another reason).
    for _ in 0..3 {
        for (role, error) in pending.drain(..) {
            tracing::warn!(
                %role,
                window,
                t,
                timeout_s = r.timeout().as_secs_f64(),
                %error,
                "node lost; waiting for it to re-attach"
            );
            let p = r
                .reattach(role)
                .map_err(|reason| fail(role, start.elapsed(), reason))?;
            c.replace_participant(role, p);
            tracing::info!(%role, after_s = start.elapsed().as_secs_f64(), "node re-attached");
        }
        let restored = c.reconfigure().and_then(|()| load_checkpoint(c, &dir));
        match restored {
            Ok(meta) => {
                let (max_vm, energy) = (out.max_vm, out.energy.clone());
                *out = Outputs::resume(&dir, (c.probe_names(), c.sensor_names()), &meta, opts.vtk)?;
                // The windows rolled back are repeated bit for bit: the
                // extremes seen so far stay valid.
                out.max_vm = max_vm;
                out.energy = energy;
                let eps = 1e-9 * opts.output_interval;
                rows.retain(|(tr, _)| *tr <= meta.coupler.t + eps);
                tracing::warn!(
                    from_window = window,
                    from_t = t,
                    to_window = meta.coupler.window,
                    to_t = meta.coupler.t,
                    "rolled back to the last checkpoint; going on"
                );
                return Ok(meta);
            }
            Err(e) => match e.lost_role() {
                Some(other) => pending.push((other, e.to_string())),
                None => return Err(e),
            },
        }
    }
    Err(fail(
        role,
        start.elapsed(),
        "nodes kept getting lost while restoring the checkpoint".into(),
    ))
}

fn participant_err(
    role: Role,
    verb: &'static str,
    c: &Coupling,
) -> impl FnOnce(proto::ParticipantError) -> CouplingError {
    let (window, t) = (c.windows(), c.time());
    move |source| CouplingError::Participant {
        role: role.as_str(),
        verb,
        window,
        t,
        source,
    }
}

/// Write `dir/checkpoint/` (through a temporary directory renamed into
/// place, so a kill during the write leaves the previous checkpoint whole).
fn save_checkpoint(
    c: &mut Coupling,
    dir: &Path,
    k_out: u64,
    out: &Outputs,
) -> Result<(), CouplingError> {
    let tmp = dir.join("checkpoint.tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    for role in [Role::Fluid, Role::Structure] {
        let err = participant_err(role, "save_state", c);
        if let Some(p) = c.participant(role) {
            let bytes = p.save_state().map_err(err)?;
            std::fs::write(tmp.join(format!("{}.state", role.as_str())), bytes)?;
        }
    }
    let meta = RestartMeta {
        version: RESTART_VERSION,
        coupler: c.state(),
        k_out,
        fluid_pvd: out
            .fluid_vtk
            .as_ref()
            .map(|s| s.entries().to_vec())
            .unwrap_or_default(),
        structure_pvd: out
            .structure_vtk
            .as_ref()
            .map(|s| s.entries().to_vec())
            .unwrap_or_default(),
        max_vm: out.max_vm,
        energy: out.energy.clone(),
    };
    let bytes = rmp_serde::to_vec_named(&meta).map_err(std::io::Error::other)?;
    std::fs::write(tmp.join("coupler.state"), bytes)?;
    let fin = dir.join("checkpoint");
    let old = dir.join("checkpoint.old");
    let _ = std::fs::remove_dir_all(&old);
    if fin.exists() {
        std::fs::rename(&fin, &old)?;
    }
    std::fs::rename(&tmp, &fin)?;
    let _ = std::fs::remove_dir_all(&old);
    tracing::info!(t = c.time(), window = c.windows(), "checkpoint written");
    Ok(())
}

fn load_checkpoint(c: &mut Coupling, dir: &Path) -> Result<RestartMeta, CouplingError> {
    let ck = dir.join("checkpoint");
    let ck = if ck.exists() {
        ck
    } else {
        dir.join("checkpoint.old")
    };
    let bytes = std::fs::read(ck.join("coupler.state")).map_err(|e| {
        std::io::Error::new(
            e.kind(),
            format!("no restart checkpoint in {}: {e}", ck.display()),
        )
    })?;
    let meta: RestartMeta = rmp_serde::from_slice(&bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {e}", ck.display()),
        )
    })?;
    if meta.version != RESTART_VERSION {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "restart file version {} (this coupler reads {RESTART_VERSION})",
                meta.version
            ),
        )
        .into());
    }
    for role in [Role::Fluid, Role::Structure] {
        let err = participant_err(role, "load_state", c);
        if let Some(p) = c.participant(role) {
            let bytes = std::fs::read(ck.join(format!("{}.state", role.as_str())))?;
            p.load_state(&bytes).map_err(err)?;
        }
    }
    c.set_state(meta.coupler.clone())?;
    Ok(meta)
}

//! The coupling schemes on participants with known answers.
//!
//! Structure: one undamped or damped single-degree-of-freedom oscillator per
//! interface node along z (m ẍ + c ẋ + k x = F_z), integrated with the
//! average-acceleration Newmark rule (eqs. 9–16 with β = 1/4, γ = 1/2).
//! Fluid: a uniform pressure `p0` plus an added-mass pressure
//! `−μ a_wall` on every interface particle, where `a_wall` is the wall
//! acceleration over the window implied by the velocity it is given. This is
//! the model problem of the added-mass instability (Causin, Gerbeau & Nobile
//! 2005): the explicit staggered scheme diverges once the added mass exceeds
//! the structure mass, the implicit one converges.

use coupler::config::{AccelerationKind, CouplingConfig, OnMaxIterations, SchemeKind};
use coupler::scheme::{Coupling, CouplingError};
use proto::*;

struct Oscillators {
    nodes: Vec<[f64; 3]>,
    m: f64,
    c: f64,
    k: f64,
    // state: x, v, a per node
    s: Vec<[f64; 3]>,
    ck: Vec<[f64; 3]>,
    /// The step it reports (∞: none of its own).
    dt_max: f64,
}

impl Participant for Oscillators {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: PROTOCOL_VERSION,
            role: Role::Structure,
            name: "oscillators".into(),
            capabilities: vec![],
        }
    }
    fn configure(&mut self, _: &Configure) -> Result<ConfigureReply, ParticipantError> {
        let n = self.nodes.len();
        Ok(ConfigureReply {
            sensors: Vec::new(),
            version: PROTOCOL_VERSION,
            mesh: InterfaceMesh {
                points: self.nodes.clone(),
                normals: vec![[0.0, 0.0, 1.0]; n],
                areas: vec![0.0; n],
                parts: Vec::new(),
                ..Default::default()
            },
            probes: vec!["x0".into()],
            dt_max: self.dt_max,
        })
    }
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.ck = self.s.clone();
        Ok(())
    }
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.s = self.ck.clone();
        Ok(())
    }
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        let f = field(&req.fields, "force").ok_or_else(|| ParticipantError::config("no force"))?;
        let dt = req.dt;
        let (b, g) = (0.25, 0.5);
        let a0 = 1.0 / (b * dt * dt);
        let a1 = g / (b * dt);
        let a2 = 1.0 / (b * dt);
        let a3 = 1.0 / (2.0 * b) - 1.0;
        let a4 = g / b - 1.0;
        let a5 = dt / 2.0 * (g / b - 2.0);
        let (a6, a7) = (dt * (1.0 - g), g * dt);
        let kbar = self.k + a0 * self.m + a1 * self.c;
        let mut disp = Vec::new();
        let mut vel = Vec::new();
        for (i, st) in self.s.iter_mut().enumerate() {
            let [y, yd, ydd] = *st;
            let fb = f.values[3 * i + 2]
                + self.m * (a0 * y + a2 * yd + a3 * ydd)
                + self.c * (a1 * y + a4 * yd + a5 * ydd);
            let yn = fb / kbar;
            let ydd_n = a0 * (yn - y) - a2 * yd - a3 * ydd;
            let yd_n = yd + a6 * ydd + a7 * ydd_n;
            *st = [yn, yd_n, ydd_n];
            disp.extend_from_slice(&[0.0, 0.0, yn]);
            vel.extend_from_slice(&[0.0, 0.0, yd_n]);
        }
        Ok(AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields: vec![
                Field::new("displacement", 3, disp),
                Field::new("velocity", 3, vel),
            ],
            dt_next: f64::INFINITY,
            probes: vec![self.s[0][0]],
            substeps: 1,
            stats: vec![],
        })
    }
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        Ok(Snapshot::default())
    }
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        Ok(vec![])
    }
    fn load_state(&mut self, _: &[u8]) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        Ok(FinalizeReply::default())
    }
}

struct AddedMassFluid {
    points: Vec<[f64; 3]>,
    area: f64,
    p0: f64,
    mu: f64,
    /// Clamp negative pressures to 0 (as the MPS fluid does).
    clamp: bool,
    /// (threshold, factor): the pressure on a particle whose wall
    /// displacement exceeds the threshold is multiplied by the factor (a
    /// force that jumps with the wall position, as when an MPS particle
    /// changes class).
    jump: Option<(f64, f64)>,
    v_start: Vec<f64>,
    v_ck: Vec<f64>,
    v_end: Vec<f64>,
}

impl Participant for AddedMassFluid {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: PROTOCOL_VERSION,
            role: Role::Fluid,
            name: "added-mass".into(),
            capabilities: vec![],
        }
    }
    fn configure(&mut self, _: &Configure) -> Result<ConfigureReply, ParticipantError> {
        let n = self.points.len();
        Ok(ConfigureReply {
            sensors: Vec::new(),
            version: PROTOCOL_VERSION,
            mesh: InterfaceMesh {
                points: self.points.clone(),
                // The fluid is on the −z side: its normal points to −z, so a
                // positive pressure pushes the wall towards +z.
                normals: vec![[0.0, 0.0, -1.0]; n],
                areas: vec![self.area; n],
                parts: Vec::new(),
                ..Default::default()
            },
            probes: vec![],
            dt_max: 1e-3,
        })
    }
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.v_ck = self.v_start.clone();
        Ok(())
    }
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.v_start = self.v_ck.clone();
        Ok(())
    }
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        let v = field(&req.fields, "velocity").ok_or_else(|| ParticipantError::config("no v"))?;
        let dz = field(&req.fields, "displacement")
            .ok_or_else(|| ParticipantError::config("no displacement"))?;
        let p: Vec<f64> = (0..self.points.len())
            .map(|i| {
                let a = (v.values[3 * i + 2] - self.v_start[i]) / req.dt;
                let mut p = self.p0 - self.mu * a;
                if let Some((thr, f)) = self.jump {
                    if dz.values[3 * i + 2] > thr {
                        p *= f;
                    }
                }
                if self.clamp {
                    p.max(0.0)
                } else {
                    p
                }
            })
            .collect();
        self.v_end = (0..self.points.len())
            .map(|i| v.values[3 * i + 2])
            .collect();
        // The window is accepted by the coupler; the next advance starts from here.
        self.v_start = self.v_end.clone();
        Ok(AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields: vec![Field::new("pressure", 1, p)],
            dt_next: 1e-3,
            probes: vec![],
            substeps: 1,
            stats: vec![],
        })
    }
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        Ok(Snapshot::default())
    }
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        Ok(vec![])
    }
    fn load_state(&mut self, _: &[u8]) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        Ok(FinalizeReply::default())
    }
}

/// A 1 m × 1 m wall: particles every 0.05 m (cell centres), nodes every 0.2 m.
fn build(mu: f64, c: f64, cfg: CouplingConfig) -> Result<(Coupling, f64, usize), CouplingError> {
    build_with(mu, c, false, cfg)
}

fn build_with(
    mu: f64,
    c: f64,
    clamp: bool,
    cfg: CouplingConfig,
) -> Result<(Coupling, f64, usize), CouplingError> {
    build_full(mu, c, clamp, None, f64::INFINITY, cfg)
}

fn build_full(
    mu: f64,
    c: f64,
    clamp: bool,
    jump: Option<(f64, f64)>,
    structure_dt: f64,
    cfg: CouplingConfig,
) -> Result<(Coupling, f64, usize), CouplingError> {
    let (fluid, structure, k, n) = parts(mu, c, clamp, jump, structure_dt);
    let c = Coupling::new(Some(Box::new(fluid)), Some(Box::new(structure)), "", 1, cfg)?;
    Ok((c, k, n))
}

/// The two mock participants of [`build_full`], their stiffness and node count.
fn parts(
    mu: f64,
    c: f64,
    clamp: bool,
    jump: Option<(f64, f64)>,
    structure_dt: f64,
) -> (AddedMassFluid, Oscillators, f64, usize) {
    let mut particles = Vec::new();
    for i in 0..20 {
        for j in 0..20 {
            particles.push([(i as f64 + 0.5) * 0.05, (j as f64 + 0.5) * 0.05, 0.0]);
        }
    }
    let mut nodes = Vec::new();
    for i in 0..=5 {
        for j in 0..=5 {
            nodes.push([i as f64 * 0.2, j as f64 * 0.2, 0.0]);
        }
    }
    let n = nodes.len();
    let k = 1.0e4;
    let fluid = AddedMassFluid {
        v_start: vec![0.0; particles.len()],
        v_ck: vec![0.0; particles.len()],
        v_end: vec![],
        points: particles,
        area: 0.05 * 0.05,
        p0: 1000.0,
        mu,
        clamp,
        jump,
    };
    let structure = Oscillators {
        s: vec![[0.0; 3]; n],
        ck: vec![],
        nodes,
        m: 1.0,
        c,
        k,
        dt_max: structure_dt,
    };
    (fluid, structure, k, n)
}

fn cfg(scheme: SchemeKind, acc: AccelerationKind) -> CouplingConfig {
    CouplingConfig {
        scheme,
        acceleration: acc,
        dt: Some(1e-3),
        tolerance: 1e-8,
        max_iterations: 100,
        relaxation: 0.1,
        ..CouplingConfig::default()
    }
}

/// Known answer: with damping the walls settle to k x_n = F_n, so
/// Σ k x_n equals the total pressure force p0 × 1 m² = 1000 N (the mapping
/// is conservative), for explicit and implicit alike at low added mass.
#[test]
fn both_schemes_reach_the_static_load() {
    for scheme in [SchemeKind::Explicit, SchemeKind::Implicit] {
        let (mut c, k, _) = build(0.0, 200.0, cfg(scheme, AccelerationKind::IqnIls)).unwrap();
        for _ in 0..2000 {
            c.step(1e-3).unwrap();
        }
        let total: f64 = c
            .interface_displacement()
            .iter()
            .skip(2)
            .step_by(3)
            .map(|x| k * x)
            .sum();
        assert!((total - 1000.0).abs() < 1e-3, "{scheme:?}: Σ k x = {total}");
    }
}

/// Added-mass stress test: node masses are 1 kg while each node carries
/// about 0.04 m² of wall with μ = 500 kg/m² → added mass 20 kg per node.
/// Explicit must blow up; implicit must converge with each acceleration,
/// IQN-ILS in the fewest iterations.
#[test]
fn added_mass_explicit_diverges_implicit_converges() {
    let (mut c, _, _) = build(
        500.0,
        0.0,
        cfg(SchemeKind::Explicit, AccelerationKind::Constant),
    )
    .unwrap();
    let mut blew_up = false;
    for _ in 0..200 {
        match c.step(1e-3) {
            Ok(_) => {
                let m = c
                    .interface_displacement()
                    .iter()
                    .fold(0.0f64, |a, b| a.max(b.abs()));
                if !m.is_finite() || m > 1e3 {
                    blew_up = true;
                    break;
                }
            }
            Err(CouplingError::NonFinite { .. }) => {
                blew_up = true;
                break;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert!(
        blew_up,
        "explicit scheme should diverge at added-mass ratio 20"
    );

    let mut iters = Vec::new();
    for acc in [
        AccelerationKind::Constant,
        AccelerationKind::Aitken,
        AccelerationKind::IqnIls,
    ] {
        let mut conf = cfg(SchemeKind::Implicit, acc);
        conf.relaxation = 0.04;
        conf.max_iterations = 500;
        let (mut c, _, _) = build(500.0, 0.0, conf).unwrap();
        let mut total = 0;
        for _ in 0..50 {
            let r = c.step(1e-3).unwrap();
            assert!(r.converged);
            total += r.iterations;
        }
        let x = c.interface_displacement();
        assert!(x.iter().all(|v| v.is_finite() && v.abs() < 1.0));
        iters.push(total as f64 / 50.0);
    }
    eprintln!("mean iterations per window (constant, Aitken, IQN-ILS): {iters:?}");
    assert!(
        iters[2] < iters[1] && iters[1] < iters[0],
        "mean iterations {iters:?}"
    );
}

#[test]
fn max_iterations_is_a_clear_error() {
    let mut conf = cfg(SchemeKind::Implicit, AccelerationKind::Constant);
    conf.relaxation = 1.0;
    conf.max_iterations = 5;
    let (mut c, _, _) = build(500.0, 0.0, conf).unwrap();
    let e = c.step(1e-3).unwrap_err();
    assert!(
        matches!(
            e,
            CouplingError::MaxIterations {
                window: 0,
                iterations: 5,
                ..
            }
        ),
        "{e}"
    );
}

/// Regression: windows before an output time are split evenly, never a
/// sliver after full windows (a 1e-4 s window after 9e-4 s ones made the
/// fluid's pressure spike at every output time in the 3D elastic run).
#[test]
fn windows_before_an_output_time_are_even_not_slivers() {
    let (c, _, _) = build(
        0.0,
        0.0,
        CouplingConfig {
            dt: Some(9e-4),
            ..cfg(SchemeKind::Implicit, AccelerationKind::IqnIls)
        },
    )
    .unwrap();
    let mut left: f64 = 0.01;
    let mut windows = Vec::new();
    while left > 1e-12 {
        let w = c.next_dt(left);
        windows.push(w);
        left -= w;
    }
    let (lo, hi) = windows
        .iter()
        .fold((f64::MAX, 0.0f64), |a, &w| (a.0.min(w), a.1.max(w)));
    assert!(hi <= 9e-4 * (1.0 + 1e-9), "{windows:?}");
    assert!(lo > 0.8 * hi, "uneven windows {windows:?}");
}

/// Windows are whole structure steps (the fluid's 1e-3 s rounds down to
/// three 3e-4 s plate steps), or whole `coupling.window_step`s, which must
/// then be whole structure steps; without either they are the fluid's step.
#[test]
fn windows_are_whole_window_steps() {
    let windows = |structure_dt: f64, step: Option<f64>| {
        let conf = CouplingConfig {
            window_step: step,
            // Windows from the fluid's step (the mock's 1e-3 s).
            dt: None,
            ..cfg(SchemeKind::Implicit, AccelerationKind::IqnIls)
        };
        let (c, _, _) = build_full(0.0, 0.0, false, None, structure_dt, conf)?;
        let (mut left, mut out) = (0.01f64, Vec::new());
        while left > 1e-12 {
            let w = c.next_dt(left);
            out.push(w);
            left -= w;
        }
        Ok::<_, CouplingError>(out)
    };
    let whole = |w: &[f64], step: f64| {
        w[..w.len() - 1]
            .iter()
            .all(|&w| ((w / step) - (w / step).round()).abs() < 1e-9 && w <= 1e-3)
    };
    let w = windows(f64::INFINITY, None).unwrap();
    assert!((w[0] - 1e-3).abs() < 1e-15, "{w:?}");
    let w = windows(3e-4, None).unwrap();
    assert!(whole(&w, 3e-4) && (w[0] - 9e-4).abs() < 1e-15, "{w:?}");
    let w = windows(f64::INFINITY, Some(3e-4)).unwrap();
    assert!(whole(&w, 3e-4) && (w[0] - 9e-4).abs() < 1e-15, "{w:?}");
    let w = windows(3e-4, Some(6e-4)).unwrap();
    assert!(whole(&w, 6e-4) && (w[0] - 6e-4).abs() < 1e-15, "{w:?}");
    match windows(3e-4, Some(4e-4)) {
        Err(e @ CouplingError::Config { .. }) => {
            assert!(e.to_string().contains("coupling.window_step"), "{e}")
        }
        other => panic!("4e-4 s windows over 3e-4 s plate steps: {other:?}"),
    }
}

/// A light wall under a clamping fluid: the first iterate pushes the wall
/// so hard that the added-mass suction exceeds p0 and every pressure is
/// clamped to 0, so the structure comes back at rest (x̃ = 0) from a moved
/// wall (x ≠ 0). That is not a converged window (a relative residual over
/// |x̃| alone read 0 there and accepted the wall at rest under 1000 Pa).
/// (μ = 2000 kg/m² of added mass against 36 kg/m² of wall.) The clamp is
/// inactive at the true fixed point (p = p0 m/(m + μ a_n) > 0
/// per node), which the implicit scheme must reach: the accepted wall moves
/// and the pressure force it feels is positive.
#[test]
fn a_structure_back_at_rest_from_a_moved_wall_is_not_converged() {
    let mut cfg = cfg(SchemeKind::Implicit, AccelerationKind::Aitken);
    cfg.tolerance = 1e-6;
    cfg.max_iterations = 200;
    let (mut c, _, _) = build_with(2000.0, 0.0, true, cfg).unwrap();
    let r = c.step(1e-3).unwrap();
    let moved: f64 = c.interface_displacement().iter().map(|x| x.abs()).sum();
    eprintln!(
        "iterations {}, residual {:.3e}, Σ|d| = {moved:.3e}",
        r.iterations, r.residual
    );
    assert!(r.converged);
    assert!(moved > 0.0, "window accepted with the wall at rest");
    assert!(
        r.iterations > 2,
        "accepted after {} iterations",
        r.iterations
    );
}

/// A window without a fixed point: the pressure drops to a fifth wherever
/// the wall has moved more than 3 µm, and the wall moves about 7 µm under
/// the full pressure and about 1.4 µm under the reduced one, so no wall
/// position is consistent. With `on_max_iterations = "accept"` the window
/// is accepted with the iterate of smallest residual (passed once more),
/// not the last one: its residual is below the last iterate's, which the
/// same run with `fail` reports.
#[test]
fn a_window_without_a_fixed_point_accepts_its_best_iterate() {
    let mut c = cfg(SchemeKind::Implicit, AccelerationKind::IqnIls);
    c.tolerance = 1e-8;
    c.max_iterations = 25;
    c.on_max_iterations = OnMaxIterations::Fail;
    let (mut a, _, _) =
        build_full(0.0, 0.0, false, Some((3e-6, 0.2)), f64::INFINITY, c.clone()).unwrap();
    let last = match a.step(1e-3) {
        Err(CouplingError::MaxIterations { residual, .. }) => residual,
        other => panic!("expected max iterations, got {other:?}"),
    };
    c.on_max_iterations = OnMaxIterations::Accept;
    let (mut b, _, _) = build_full(0.0, 0.0, false, Some((3e-6, 0.2)), f64::INFINITY, c).unwrap();
    let r = b.step(1e-3).unwrap();
    eprintln!(
        "last iterate {last:.3e}, accepted {:.3e} after {} passes",
        r.residual, r.iterations
    );
    assert!(!r.converged);
    assert!(r.residual < last, "accepted {} vs last {last}", r.residual);
    assert_eq!(r.iterations, 26);
}

/// A participant that takes the checkpoint call inside `advance`
/// (capability `checkpoint_in_advance`, as every node served on the bus
/// does), counting the checkpoint calls that still come on their own.
struct Carrying {
    inner: Box<dyn Participant>,
    separate: std::sync::Arc<std::sync::atomic::AtomicU32>,
}

impl Participant for Carrying {
    fn hello(&mut self) -> HelloReply {
        let mut h = self.inner.hello();
        h.capabilities.push(CHECKPOINT_IN_ADVANCE.into());
        h
    }
    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        self.inner.configure(req)
    }
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.separate
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        self.inner.write_checkpoint()
    }
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.separate
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        self.inner.read_checkpoint()
    }
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        advance_with_checkpoint(&mut *self.inner, req)
    }
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        self.inner.snapshot()
    }
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        self.inner.save_state()
    }
    fn load_state(&mut self, b: &[u8]) -> Result<(), ParticipantError> {
        self.inner.load_state(b)
    }
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        self.inner.finalize()
    }
}

/// Participants that take the checkpoint inside `advance` get no
/// checkpoint call of its own, and the implicit run is bit for bit the one
/// with separate calls (the added-mass case, IQN-ILS: several iterations
/// per window, so both the window's write and the repeats' reads ride).
#[test]
fn checkpoints_carried_by_advance_give_the_same_run_without_their_calls() {
    let run = |carry: bool| {
        let (fluid, structure, _, _) = parts(500.0, 0.0, false, None, f64::INFINITY);
        let separate = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
        let wrap = |p: Box<dyn Participant>| -> Box<dyn Participant> {
            if carry {
                Box::new(Carrying {
                    inner: p,
                    separate: separate.clone(),
                })
            } else {
                p
            }
        };
        let mut conf = cfg(SchemeKind::Implicit, AccelerationKind::IqnIls);
        conf.relaxation = 0.04;
        let mut c = Coupling::new(
            Some(wrap(Box::new(fluid))),
            Some(wrap(Box::new(structure))),
            "",
            1,
            conf,
        )
        .unwrap();
        let mut iterations = 0;
        for _ in 0..20 {
            iterations += c.step(1e-3).unwrap().iterations;
        }
        let times = c.time_json();
        let n = |k: &str| times.get(k).and_then(|v| v.as_u64()).unwrap_or(0);
        let carried = n("fluid_checkpoints_in_advance") + n("structure_checkpoints_in_advance");
        let calls = n("fluid_checkpoint_calls") + n("structure_checkpoint_calls");
        let sep = separate.load(std::sync::atomic::Ordering::SeqCst);
        (
            c.interface_displacement().to_vec(),
            iterations,
            carried,
            calls,
            sep,
        )
    };
    let (d0, it0, carried0, calls0, _) = run(false);
    let (d1, it1, carried1, calls1, sep1) = run(true);
    assert!(
        it0 > 40,
        "{it0} iterations in 20 windows: the repeats must be exercised"
    );
    assert_eq!(d0, d1, "the same displacements, bit for bit");
    assert_eq!(it0, it1);
    assert_eq!((carried0, calls1, sep1), (0, 0, 0));
    // Per window: the fluid's and the structure's write, and both reads of
    // every repeat.
    assert_eq!(carried1, calls0);
    assert_eq!(calls0 as u32, 2 * 20 + 2 * (it0 - 20));
}

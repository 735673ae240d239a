//! A structure run: the model, its Newmark integrator, the state, the
//! applied loads (scene loads plus nodal forces from the coupler) and the
//! probes. The binary and the participant both drive this. With
//! `structure.kinematics = "nonlinear"` the state lives on the DOFs of the
//! nonlinear model ([`Nonlinear`]) and every call below goes to it; the
//! linear model is still built (probe location, modes).

use crate::config::{parse_scene, Frame, Kinematics, StructureScene};
use crate::geometric::Geometric;
use crate::model::{Model, PointResult};
use crate::newmark::{Newmark, NewmarkParams, State};
use crate::newton::Newton;
use crate::StructureError;
use scene::{ProbeKind, SceneDoc};

/// A structure probe resolved to a point.
#[derive(Clone, Debug)]
pub struct Probe {
    pub name: String,
    pub kind: ProbeKind,
    pub point: [f64; 3],
    /// A displacement probe with `axis`: that scene axis's component of the
    /// translation of the node nearest to `point` (the node's index, the
    /// axis); without, the displacement along the normal at `point`.
    pub component: Option<(usize, usize)>,
}

/// The nonlinear model and its Newton–Newmark iteration.
pub struct Nonlinear {
    pub model: Geometric,
    pub newton: Newton,
}

/// Model + integrator + state.
pub struct Solver {
    pub model: Model,
    pub newmark: Newmark,
    /// The large-displacement model (`structure.kinematics = "nonlinear"`).
    pub nonlinear: Option<Nonlinear>,
    pub state: State,
    /// Structure time step from the scene, s.
    pub dt: f64,
    pub probes: Vec<Probe>,
    /// Nodal forces from the coupler over the free DOFs (held constant over a window).
    pub external: Vec<f64>,
    fbuf: Vec<f64>,
}

impl Solver {
    /// Build from a scene document (validates it).
    pub fn from_doc(doc: &SceneDoc) -> Result<(Self, StructureScene), StructureError> {
        let (scene, frame) = parse_scene(doc)?;
        let s = Self::new(&scene, frame, doc)?;
        Ok((s, scene))
    }

    pub fn new(
        scene: &StructureScene,
        frame: Frame,
        doc: &SceneDoc,
    ) -> Result<Self, StructureError> {
        let st = &scene.structure;
        let model = Model::new(st, frame)?;
        let params = NewmarkParams {
            beta: st.newmark_beta,
            gamma: st.newmark_gamma,
            alpha1: st.rayleigh_alpha1,
            alpha2: st.rayleigh_alpha2,
        };
        let mut newmark = Newmark::new(&model, params)?;
        newmark.refactor_every_step = !st.reuse_factorization;
        if st.solve_threads >= 2 {
            newmark.set_solve_parallelism(faer::Par::rayon(2));
        }
        let mut probes = Vec::new();
        for (i, p) in scene.probe.iter().enumerate() {
            if p.kind.is_structure() {
                let point = p.point(doc, i)?;
                probes.push(Probe {
                    name: p.name.clone(),
                    kind: p.kind,
                    point,
                    component: probe_component(doc, i, p, &model.nodes, point)?,
                });
            }
        }
        let nonlinear = match st.kinematics {
            Kinematics::Linear => None,
            Kinematics::Nonlinear => {
                let g = Geometric::new(st, &model)?;
                let newton = Newton::new(&g, params);
                Some(Nonlinear { model: g, newton })
            }
        };
        let n = nonlinear.as_ref().map_or(model.nfree, |nl| nl.model.nfree);
        let mut s = Self {
            model,
            newmark,
            nonlinear,
            state: State::zeros(n),
            dt: st.dt,
            probes,
            external: vec![0.0; n],
            fbuf: vec![0.0; n],
        };
        // Refuse an unsupported structure up front (singular K).
        crate::newmark::factorize(s.newmark.symbolic(), &s.model, &s.model.k).map_err(|_| {
            StructureError::Scene(doc.invalid(
                "structure.edges",
                "the stiffness matrix is singular: the structure is not supported",
            ))
        })?;
        s.initialize()?;
        Ok(s)
    }

    /// Set the initial acceleration consistent with the loads at the current time.
    pub fn initialize(&mut self) -> Result<(), StructureError> {
        if let Some(nl) = self.nonlinear.as_mut() {
            return nl
                .newton
                .initial_acceleration(&nl.model, &mut self.state, &self.external);
        }
        self.total_force(self.state.t);
        let f = std::mem::take(&mut self.fbuf);
        let r = self
            .newmark
            .initial_acceleration(&self.model, &mut self.state, &f);
        self.fbuf = f;
        r
    }

    /// Unknowns of the active model.
    pub fn nfree(&self) -> usize {
        self.nonlinear
            .as_ref()
            .map_or(self.model.nfree, |nl| nl.model.nfree)
    }

    /// Factorizations so far (of K̄, or of Newton's J when nonlinear).
    pub fn factorizations(&self) -> usize {
        self.nonlinear
            .as_ref()
            .map_or(self.newmark.factorizations, |nl| nl.newton.factorizations)
    }

    /// Nodal displacements, 3 per node in scene coordinates: along the
    /// normal (linear), or the whole translation (nonlinear).
    pub fn nodal_displacement(&self) -> Vec<f64> {
        self.nodal_of(&self.state.y)
    }

    /// Nodal velocities, as [`Solver::nodal_displacement`].
    pub fn nodal_velocity(&self) -> Vec<f64> {
        self.nodal_of(&self.state.v)
    }

    fn nodal_of(&self, y: &[f64]) -> Vec<f64> {
        match &self.nonlinear {
            Some(nl) => nl.model.nodal_vectors(y),
            None => self.model.nodal_vectors(y),
        }
    }

    /// The nonlinear beam's nodal rotations and angular velocities (3 per
    /// node, vectors about u × n); None for the linear models and plates.
    pub fn nodal_rotations(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let nl = self.nonlinear.as_ref()?;
        Some((
            nl.model.nodal_rotations(&self.state.y)?,
            nl.model.nodal_rotations(&self.state.v)?,
        ))
    }

    /// Nodal displacement along the reference normal.
    pub fn nodal_w(&self) -> Vec<f64> {
        match &self.nonlinear {
            Some(nl) => nl.model.nodal_w(&self.state.y),
            None => self.model.nodal_w(&self.state.y),
        }
    }

    /// Nodal von Mises stress.
    pub fn nodal_von_mises(&self) -> Vec<f64> {
        match &self.nonlinear {
            Some(nl) => nl.model.nodal_von_mises(&self.model, &self.state.y),
            None => self.model.nodal_von_mises(&self.state.y),
        }
    }

    /// Results at scene point `p` for the current state.
    pub fn eval_at(&self, p: [f64; 3]) -> PointResult {
        match &self.nonlinear {
            Some(nl) => nl.model.eval_at(&self.model, p, &self.state.y),
            None => self.model.eval_at(p, &self.state.y),
        }
    }

    fn total_force(&mut self, t: f64) {
        self.model.scene_loads(t, &mut self.fbuf);
        for (f, e) in self.fbuf.iter_mut().zip(&self.external) {
            *f += e;
        }
    }

    /// Set the coupler's nodal forces (3 per node, scene coordinates, N).
    pub fn set_nodal_forces(&mut self, forces: &[f64]) -> Result<(), StructureError> {
        let mut ext = vec![0.0; self.nfree()];
        match &self.nonlinear {
            Some(nl) => nl.model.add_nodal_forces(forces, &mut ext)?,
            None => self.model.add_nodal_forces(forces, &mut ext)?,
        }
        self.external = ext;
        Ok(())
    }

    /// Zero displacement, velocity, acceleration and coupler force.
    pub fn at_rest_unloaded(&self) -> bool {
        let st = &self.state;
        st.y.iter()
            .chain(&st.v)
            .chain(&st.a)
            .chain(&self.external)
            .all(|&x| x == 0.0)
    }

    /// One Newmark step of size `dt`.
    pub fn step(&mut self, dt: f64) -> Result<(), StructureError> {
        if let Some(nl) = self.nonlinear.as_mut() {
            return nl
                .newton
                .step(&nl.model, &mut self.state, &self.external, dt);
        }
        self.total_force(self.state.t + dt);
        let f = std::mem::take(&mut self.fbuf);
        let r = self.newmark.step(&self.model, &mut self.state, &f, dt);
        self.fbuf = f;
        r
    }

    /// One step of size `h` that ends at `t_next` (set exactly, so that
    /// times do not drift over many steps).
    pub fn step_to(&mut self, h: f64, t_next: f64) -> Result<(), StructureError> {
        self.step(h)?;
        self.state.t = t_next;
        Ok(())
    }

    /// Advance by `window` (s) in equal sub-steps no larger than the scene dt.
    /// Returns the number of sub-steps.
    pub fn advance(&mut self, window: f64) -> Result<u32, StructureError> {
        if !(window.is_finite() && window > 0.0) {
            return Err(StructureError::Input(format!(
                "window must be positive, got {window}"
            )));
        }
        let n = (window / self.dt * (1.0 - 1e-12)).ceil().max(1.0);
        if n > 1e7 {
            return Err(StructureError::Input(format!(
                "window {window} s needs more than 1e7 sub-steps of {} s",
                self.dt
            )));
        }
        let t_end = self.state.t + window;
        // At rest with no load at all, every Newmark step maps the zero
        // state to itself: skip the steps (exact; the coupler relies on it to
        // catch up over windows it skipped while the wall was dry).
        let loaded = match &self.nonlinear {
            Some(nl) => nl.model.has_loads(),
            None => !self.model.loads.is_empty(),
        };
        if !loaded && self.at_rest_unloaded() {
            self.state.t = t_end;
            return Ok(0);
        }
        // Equal sub-steps (one factorization); the end time is set exactly.
        let sub = window / n;
        for _ in 0..n as u64 {
            self.step(sub)?;
        }
        self.state.t = t_end;
        Ok(n as u32)
    }

    pub fn probe_names(&self) -> Vec<String> {
        self.probes.iter().map(|p| p.name.clone()).collect()
    }

    /// Probe values at the current state.
    pub fn probe_values(&self) -> Vec<f64> {
        let translations = self
            .probes
            .iter()
            .any(|p| p.component.is_some())
            .then(|| self.nodal_displacement());
        self.probes
            .iter()
            .map(|p| match (p.component, &translations) {
                (Some((node, axis)), Some(d)) => d[3 * node + axis],
                _ => {
                    let r = self.eval_at(p.point);
                    match p.kind {
                        ProbeKind::VonMises => r.von_mises,
                        _ => r.w,
                    }
                }
            })
            .collect()
    }

    pub fn kinetic_energy(&self) -> f64 {
        match &self.nonlinear {
            Some(nl) => nl.model.kinetic_energy(&self.state.v),
            None => self.model.kinetic_energy(&self.state.v),
        }
    }

    pub fn strain_energy(&self) -> f64 {
        match &self.nonlinear {
            Some(nl) => nl.model.strain_energy(&self.state.y),
            None => self.model.strain_energy(&self.state.y),
        }
    }
}

/// A displacement probe's `axis` ("x", "y" or "z"): the node nearest to
/// `point` and the axis; None without one. Other kinds take no axis.
fn probe_component(
    doc: &SceneDoc,
    i: usize,
    p: &scene::ProbeSpec,
    nodes: &[[f64; 3]],
    point: [f64; 3],
) -> Result<Option<(usize, usize)>, StructureError> {
    let Some(axis) = probe_axis(doc, i, p)? else {
        return Ok(None);
    };
    let d2 = |q: &[f64; 3]| (0..3).map(|a| (q[a] - point[a]).powi(2)).sum::<f64>();
    let node = (0..nodes.len())
        .min_by(|&a, &b| d2(&nodes[a]).total_cmp(&d2(&nodes[b])))
        .ok_or_else(|| StructureError::Input("the structure has no nodes".into()))?;
    Ok(Some((node, axis)))
}

/// Structure probe `i`'s `axis` as a scene axis index (0, 1, 2), None
/// without one; an error naming `probe[i].axis` for an unknown axis or a
/// kind that takes none (only displacement probes do).
pub fn probe_axis(
    doc: &SceneDoc,
    i: usize,
    p: &scene::ProbeSpec,
) -> Result<Option<usize>, StructureError> {
    let Some(name) = p.axis.as_deref() else {
        return Ok(None);
    };
    match (p.kind, name) {
        (ProbeKind::Displacement, "x") => Ok(Some(0)),
        (ProbeKind::Displacement, "y") => Ok(Some(1)),
        (ProbeKind::Displacement, "z") => Ok(Some(2)),
        (ProbeKind::Displacement, _) => Err(doc
            .invalid(
                format!("probe[{i}].axis"),
                format!("`{name}`: use \"x\", \"y\" or \"z\""),
            )
            .into()),
        _ => Err(doc
            .invalid(
                format!("probe[{i}].axis"),
                "only displacement probes of the structure take an axis",
            )
            .into()),
    }
}

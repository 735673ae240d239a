//! A structure run: the model, its Newmark integrator, the state, the
//! applied loads (scene loads plus nodal forces from the coupler) and the
//! probes. The binary and the participant both drive this.

use crate::config::{parse_scene, Frame, StructureScene};
use crate::model::Model;
use crate::newmark::{Newmark, NewmarkParams, State};
use crate::StructureError;
use scene::{ProbeKind, SceneDoc};

/// A structure probe resolved to a point.
#[derive(Clone, Debug)]
pub struct Probe {
    pub name: String,
    pub kind: ProbeKind,
    pub point: [f64; 3],
}

/// Model + integrator + state.
pub struct Solver {
    pub model: Model,
    pub newmark: Newmark,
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
                probes.push(Probe {
                    name: p.name.clone(),
                    kind: p.kind,
                    point: p.point(doc, i)?,
                });
            }
        }
        let n = model.nfree;
        let mut s = Self {
            model,
            newmark,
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
        self.total_force(self.state.t);
        let f = std::mem::take(&mut self.fbuf);
        let r = self
            .newmark
            .initial_acceleration(&self.model, &mut self.state, &f);
        self.fbuf = f;
        r
    }

    fn total_force(&mut self, t: f64) {
        self.model.scene_loads(t, &mut self.fbuf);
        for (f, e) in self.fbuf.iter_mut().zip(&self.external) {
            *f += e;
        }
    }

    /// Set the coupler's nodal forces (3 per node, scene coordinates, N).
    pub fn set_nodal_forces(&mut self, forces: &[f64]) -> Result<(), StructureError> {
        let mut ext = vec![0.0; self.model.nfree];
        self.model.add_nodal_forces(forces, &mut ext)?;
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
        if self.model.loads.is_empty() && self.at_rest_unloaded() {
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
        self.probes
            .iter()
            .map(|p| {
                let r = self.model.eval_at(p.point, &self.state.y);
                match p.kind {
                    ProbeKind::VonMises => r.von_mises,
                    _ => r.w,
                }
            })
            .collect()
    }

    pub fn kinetic_energy(&self) -> f64 {
        self.model.kinetic_energy(&self.state.v)
    }

    pub fn strain_energy(&self) -> f64 {
        self.model.strain_energy(&self.state.y)
    }
}

//! `proto::Participant` for the structure solver.
//!
//! Interface mesh: the plate (beam) nodes, normals u × v (beam: u turned +90°
//! about z), tributary areas. `advance` takes the field `force` (3 per node,
//! N, scene coordinates; held constant over the window) and returns
//! `displacement` and `velocity` (3 per node, scene coordinates) and the
//! structure probes. Linear kinematics project the force onto the normal
//! and report motion along it; nonlinear kinematics take the whole force
//! (in-plane components on the in-plane DOFs) and report each node's whole
//! translation, so a rotating gate's nodes also move along the wall.
//!
//! A scene with several structures (`[[structure]]`, [`Structures`]) is one
//! interface: the structures' nodes concatenated in the scene's order (with
//! `InterfaceMesh.parts` the structure of every node), every nodal field
//! likewise, probes concatenated, energies and counts summed.

use crate::newmark::State;
use crate::several::Structures;
use crate::solver::Solver;
use crate::StructureError;
use proto::{
    field, Advance, AdvanceReply, Configure, ConfigureReply, ErrorKind, Field, FinalizeReply,
    HelloReply, InterfaceMesh, Participant, ParticipantError, Role, Snapshot, PROTOCOL_VERSION,
};
use scene::SceneDoc;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The structure participant.
#[derive(Default)]
pub struct StructureParticipant {
    structures: Option<Structures>,
    checkpoint: Option<Vec<State>>,
    /// Time spent inside `advance` and the checkpoint calls, s (reported
    /// by `finalize`).
    busy_advance_s: f64,
    busy_checkpoint_s: f64,
}

/// The saved state of a single structure.
#[derive(Serialize, Deserialize)]
struct SavedState {
    version: u32,
    nfree: usize,
    state: State,
    checkpoint: Option<State>,
}

/// The saved state of several structures: one entry per structure, in order.
#[derive(Serialize, Deserialize)]
struct SavedStates {
    version: u32,
    nfree: Vec<usize>,
    states: Vec<State>,
    checkpoint: Option<Vec<State>>,
}

impl From<SavedState> for SavedStates {
    fn from(one: SavedState) -> Self {
        Self {
            version: one.version,
            nfree: vec![one.nfree],
            states: vec![one.state],
            checkpoint: one.checkpoint.map(|c| vec![c]),
        }
    }
}

fn to_perr(e: StructureError) -> ParticipantError {
    let kind = match &e {
        StructureError::Scene(_) | StructureError::Input(_) | StructureError::Singular(_) => {
            ErrorKind::Config
        }
        StructureError::Numerical(_) => ErrorKind::Numerical,
        StructureError::State(_) => ErrorKind::State,
    };
    ParticipantError::new(kind, e.to_string())
}

impl StructureParticipant {
    pub fn new() -> Self {
        Self::default()
    }

    /// The first structure's solver (after `configure`).
    pub fn solver(&self) -> Option<&Solver> {
        self.structures.as_ref()?.solvers().first()
    }

    /// Every structure (after `configure`).
    pub fn structures(&self) -> Option<&Structures> {
        self.structures.as_ref()
    }

    fn structures_mut(&mut self) -> Result<&mut Structures, ParticipantError> {
        self.structures
            .as_mut()
            .ok_or_else(|| ParticipantError::state("not configured: call configure first"))
    }

    /// The reply's fields: displacement and velocity, and rotation and
    /// angular velocity when a structure turns its sections.
    fn fields(s: &Structures) -> Vec<Field> {
        let mut fields = vec![
            Field::new("displacement", 3, s.nodal_displacement()),
            Field::new("velocity", 3, s.nodal_velocity()),
        ];
        // The co-rotational beam's sections turn: the coupler turns a
        // flexible body's particles with them.
        if let Some((rot, omega)) = s.nodal_rotations() {
            fields.push(Field::new("rotation", 3, rot));
            fields.push(Field::new("angular_velocity", 3, omega));
        }
        fields
    }

    /// Decode a saved state: a single structure's encoding or the
    /// per-structure one (tried first for several structures), so that a
    /// state of another count of structures is told as such.
    fn decode(bytes: &[u8], count: usize) -> Result<SavedStates, ParticipantError> {
        let one = || rmp_serde::from_slice::<SavedState>(bytes).map(SavedStates::from);
        let all = || rmp_serde::from_slice::<SavedStates>(bytes);
        let decoded = if count == 1 {
            one().or_else(|e| all().map_err(|_| e))
        } else {
            all().or_else(|e| one().map_err(|_| e))
        };
        decoded
            .map_err(|e| ParticipantError::protocol(format!("load_state: undecodable state: {e}")))
    }

    /// Does a decoded state fit the structures? For one structure the
    /// message is `the state has N DOFs, this model M`.
    fn check_saved(s: &Structures, saved: &SavedStates) -> Result<(), ParticipantError> {
        let fail = |m: String| ParticipantError::config(format!("load_state: {m}"));
        if let ([n], [solver]) = (saved.nfree.as_slice(), s.solvers()) {
            let m = solver.nfree();
            let ok = |st: &State| st.y.len() == m && st.v.len() == m && st.a.len() == m;
            let cp_ok = saved.checkpoint.as_ref().is_none_or(|c| c.iter().all(ok));
            if *n != m || !saved.states.iter().all(ok) || !cp_ok {
                return Err(fail(format!("the state has {n} DOFs, this model {m}")));
            }
            return Ok(());
        }
        if saved.nfree.len() != s.len() {
            return Err(fail(format!(
                "the state holds {} structures, this scene {}",
                saved.nfree.len(),
                s.len()
            )));
        }
        let all_n: Vec<usize> = s.solvers().iter().map(Solver::nfree).collect();
        if let Some(k) = (0..s.len()).find(|&k| saved.nfree[k] != all_n[k]) {
            return Err(fail(format!(
                "{}: the state has {} DOFs, this model {}",
                s.label(k),
                saved.nfree[k],
                all_n[k]
            )));
        }
        s.check_states(&saved.states)
            .map_err(|e| fail(e.to_string()))?;
        if let Some(cp) = &saved.checkpoint {
            s.check_states(cp)
                .map_err(|e| fail(format!("checkpoint: {e}")))?;
        }
        Ok(())
    }
}

impl Participant for StructureParticipant {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: PROTOCOL_VERSION,
            role: Role::Structure,
            name: format!("structure-node {}", env!("CARGO_PKG_VERSION")),
            capabilities: vec!["checkpoint".into(), "save_state".into(), "snapshot".into()],
        }
    }

    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        if req.version != PROTOCOL_VERSION {
            return Err(ParticipantError::protocol(format!(
                "protocol version {} requested, this participant speaks {PROTOCOL_VERSION}",
                req.version
            )));
        }
        let doc = SceneDoc::from_text("<configure>", &req.scene, &[])
            .map_err(|e| ParticipantError::config(e.to_string()))?;
        let (s, _scenes) = Structures::from_doc(&doc).map_err(to_perr)?;
        let mesh = InterfaceMesh {
            points: s.nodes(),
            normals: s.normals(),
            areas: s.tributary_areas(),
            parts: s.parts(),
            elements: s.surface_elements(),
            surface: false,
        };
        // The scene's structure step (shared by every structure): Newmark
        // with β = 1/4, γ = 1/2 is unconditionally stable, but the step
        // sets the accuracy and the factorization, so the coupler makes its
        // windows whole multiples of it.
        let reply = ConfigureReply {
            sensors: Vec::new(),
            version: PROTOCOL_VERSION,
            mesh,
            probes: s.probe_names(),
            dt_max: s.dt(),
        };
        self.structures = Some(s);
        self.checkpoint = None;
        Ok(reply)
    }

    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        let t0 = Instant::now();
        let st = self.structures_mut()?.states();
        self.checkpoint = Some(st);
        self.busy_checkpoint_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        let t0 = Instant::now();
        let cp = self
            .checkpoint
            .clone()
            .ok_or_else(|| ParticipantError::state("read_checkpoint without write_checkpoint"))?;
        self.structures_mut()?.set_states(cp).map_err(to_perr)?;
        self.busy_checkpoint_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        if req.version != PROTOCOL_VERSION {
            return Err(ParticipantError::protocol(format!(
                "protocol version {} in advance, expected {PROTOCOL_VERSION}",
                req.version
            )));
        }
        let t0 = Instant::now();
        let s = self.structures_mut()?;
        let tol = 1e-9 * req.t.abs().max(1.0);
        if (req.t - s.t()).abs() > tol {
            return Err(ParticipantError::state(format!(
                "advance from t = {} but the structure is at t = {}",
                req.t,
                s.t()
            )));
        }
        let force = field(&req.fields, "force").ok_or_else(|| {
            ParticipantError::protocol("advance needs the field `force` (3 per node)")
        })?;
        if force.components != 3 {
            return Err(ParticipantError::protocol(format!(
                "field `force` must have 3 components, got {}",
                force.components
            )));
        }
        s.set_nodal_forces(&force.values).map_err(to_perr)?;
        let substeps = s.advance(req.dt).map_err(to_perr)?;
        let probes = s.probe_values();
        let stats = vec![
            ("kinetic_energy".into(), s.kinetic_energy()),
            ("strain_energy".into(), s.strain_energy()),
        ];
        let fields = Self::fields(s);
        self.busy_advance_s += t0.elapsed().as_secs_f64();
        Ok(AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields,
            dt_next: f64::INFINITY,
            probes,
            substeps,
            stats,
        })
    }

    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        let s = self.structures_mut()?;
        let quads = s
            .quads()
            .iter()
            .map(|q| [q[0] as u32, q[1] as u32, q[2] as u32, q[3] as u32])
            .collect();
        Ok(Snapshot {
            version: PROTOCOL_VERSION,
            t: s.t(),
            points: s.nodes(),
            quads,
            scalars: vec![
                Field::new("displacement", 3, s.nodal_displacement()),
                Field::new("von_mises", 1, s.nodal_von_mises()),
            ],
        })
    }

    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        let cp = self.checkpoint.clone();
        let s = self.structures_mut()?;
        let encoded = match (s.solvers(), cp) {
            ([one], cp) => rmp_serde::to_vec_named(&SavedState {
                version: PROTOCOL_VERSION,
                nfree: one.nfree(),
                state: one.state.clone(),
                checkpoint: cp.and_then(|c| c.into_iter().next()),
            }),
            (all, cp) => rmp_serde::to_vec_named(&SavedStates {
                version: PROTOCOL_VERSION,
                nfree: all.iter().map(Solver::nfree).collect(),
                states: s.states(),
                checkpoint: cp,
            }),
        };
        encoded.map_err(|e| ParticipantError::new(ErrorKind::Internal, format!("save_state: {e}")))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), ParticipantError> {
        let count = self.structures_mut()?.len();
        let saved = Self::decode(bytes, count)?;
        let s = self.structures_mut()?;
        Self::check_saved(s, &saved)?;
        s.set_states(saved.states).map_err(to_perr)?;
        self.checkpoint = saved.checkpoint;
        Ok(())
    }

    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        let (busy, busy_ckpt) = (self.busy_advance_s, self.busy_checkpoint_s);
        let s = self.structures_mut()?;
        Ok(FinalizeReply {
            version: PROTOCOL_VERSION,
            summary: vec![
                ("structure_dofs".into(), s.nfree() as f64),
                ("structure_kinetic_energy".into(), s.kinetic_energy()),
                ("structure_strain_energy".into(), s.strain_energy()),
                ("structure_factorizations".into(), s.factorizations() as f64),
                ("busy_advance_s".into(), busy),
                ("busy_checkpoint_s".into(), busy_ckpt),
            ],
        })
    }
}

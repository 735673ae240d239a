//! Structure solver of the FSI co-simulation (paper §2.2).
//!
//! - [`element`]: BFS Kirchhoff plate rectangle (16 DOF) and Euler–Bernoulli beam.
//! - [`model`]: structured mesh, supports, sparse assembly of K and M (eq. 7), loads,
//!   deflection / moments / von Mises stress, energies.
//! - [`newmark`]: Newmark-β with Rayleigh damping (eqs. 8–16), sparse Cholesky of K̄.
//! - [`modal`]: lowest natural frequencies and modes.
//! - [`corotational`], [`von_karman`]: the large-displacement beam and plate
//!   elements; [`geometric`]: their model; [`newton`]: Newmark-β with
//!   Newton–Raphson iterations; [`banded`]: the band LU of its systems.
//! - [`config`]: the `[structure]` scene section.
//! - [`solver`]: a model, its integrator and its state, driven by loads and probes.
//! - [`several`]: several structures in one scene (`[[structure]]`), one solver each.
//! - [`participant`]: `proto::Participant` for the coupler.
//!
//! Pure library: no files, sockets or global state.

pub mod banded;
pub mod config;
pub mod corotational;
pub mod element;
pub mod factor;
pub mod geometric;
pub mod modal;
pub mod model;
pub mod newmark;
pub mod newton;
pub mod participant;
pub mod several;
pub mod solver;
pub mod von_karman;

pub use config::{parse_scene, StructureScene, StructureSection};
pub use model::Model;
pub use newmark::{Newmark, NewmarkParams, State};
pub use several::Structures;
pub use solver::Solver;

/// Errors of the structure solver.
#[derive(Debug, thiserror::Error)]
pub enum StructureError {
    #[error(transparent)]
    Scene(#[from] scene::SceneError),
    #[error("invalid input: {0}")]
    Input(String),
    #[error("singular system: {0}")]
    Singular(String),
    #[error("numerical failure: {0}")]
    Numerical(String),
    #[error("state: {0}")]
    State(String),
}

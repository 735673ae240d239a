//! The coupler: everything between the fluid and the structure.
//!
//! - [`kfbi`]: kernel-function-based interpolation (paper eqs. 17–18) between
//!   interface particles and structure nodes, built once per run as a sparse
//!   row-normalized matrix; consistent for displacements, conservative for forces.
//! - [`shape`]: the shape-function mapping between the polygon walls'
//!   surface patches and the structure's elements (same matrix type).
//! - [`acceleration`]: constant relaxation, Aitken, IQN-ILS (with reuse of
//!   past windows and a QR filter).
//! - [`config`]: the `[coupling]` scene section.
//! - [`scheme`]: the window loop (explicit serial-staggered, implicit with
//!   checkpoint/restore), driving any [`proto::Participant`]s.
//! - [`run`]: the run to the end time and its files (probes.csv,
//!   coupling.csv, summary.json, VTK series).
//!
//! The library links no solver, no networking and no plotting: the
//! `coupler` binary (feature `cli`) adds the Zenoh bus to the nodes and the
//! commands of `fsi-tools` (PNG plots, compare, stats, bench, render), and
//! feature `in-process` links the fluid and structure solver libraries for
//! `coupler run --in-process`.

pub mod acceleration;
pub mod config;
pub mod kfbi;
pub mod run;
pub mod scheme;
pub mod shape;

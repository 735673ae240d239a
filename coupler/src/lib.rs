//! The coupler: everything between the fluid and the structure.
//!
//! - [`kfbi`]: kernel-function-based interpolation (paper eqs. 17–18) between
//!   interface particles and structure nodes, built once per run as a sparse
//!   row-normalized matrix; consistent for displacements, conservative for forces.
//! - [`acceleration`]: constant relaxation, Aitken, IQN-ILS (with reuse of
//!   past windows and a QR filter).
//! - [`config`]: the `[coupling]` scene section.
//! - [`scheme`]: the window loop (explicit serial-staggered, implicit with
//!   checkpoint/restore), driving any [`proto::Participant`]s.
//! - [`run`]: the run to the end time and its files (probes.csv,
//!   coupling.csv, summary.json, VTK series).
//! - [`plots`], [`compare`]: PNG plots and the paper's rigid/elastic comparison.
//! - [`stats`]: `coupler stats`, each probe's mean and spread over a time window.
//! - [`bench`], [`studies`]: `coupler bench coupling | stability | skip` (issue 6).

pub mod acceleration;
pub mod bench;
pub mod compare;
pub mod config;
pub mod kfbi;
pub mod plots;
pub mod run;
pub mod scheme;
pub mod stats;
pub mod studies;

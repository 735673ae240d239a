//! The solver's scratch: per-step buffers rebuilt from the state (never
//! part of a checkpoint), the caches of a repeated step, and a step left
//! pending after its pressures.

use super::reuse::IterateCache;
use crate::neighbors::{CellGrid, Neighbors};
use crate::ppe::{CgWork, Matrix};

/// Solver scratch (rebuilt from the state; never part of a checkpoint).
#[derive(Default)]
pub(crate) struct Scratch {
    /// `index_of[id]` and the index of each particle's parent are valid.
    pub valid: bool,
    pub index_of: Vec<u32>,
    pub parent_idx: Vec<u32>,
    pub grid: CellGrid,
    pub nbrs: Neighbors,
    pub vstar: Vec<[f64; 3]>,
    pub pstar: Vec<[f64; 3]>,
    /// W(|r*_j − r*_i|) of every listed pair with the number-density
    /// radius, per neighbour-list chunk and aligned with its list (−1: out
    /// of reach): computed once in the surface stage, read again by the
    /// assembly (when the Laplacian radius is the same) and the correction.
    pub wpair: Vec<Vec<f64>>,
    /// The polygon walls' sums at r* per particle (empty with particle
    /// walls): read by the surface stage and the correction.
    pub wall: Vec<super::wall_weight::WallSums>,
    /// Row class per particle (`pressure_poisson::ROW`, `SURFACE`, `DUMMY`).
    pub surface: Vec<u8>,
    /// Eq. 6's source term per particle.
    pub rhs: Vec<f64>,
    pub row_of: Vec<u32>,
    pub mat: Matrix,
    pub b: Vec<f64>,
    pub x: Vec<f64>,
    pub cg: CgWork,
    /// Deflation aggregate cell of each particle (u32::MAX: no PPE row),
    /// and the aggregate id of each coarse cell.
    pub agg_key: Vec<u32>,
    pub agg_id: Vec<u32>,
    pub pos_new: Vec<[f64; 3]>,
    pub vel_new: Vec<[f64; 3]>,
    pub p_new: Vec<f64>,
    /// What a repeated step keeps.
    pub reuse: IterateCache,
    /// A step solved up to its pressures (`p_new`) whose correction waits.
    pub pending: Option<Pending>,
    /// Sensor rows sampled and not yet taken (`t, values…`).
    pub sensor_rows: Vec<f64>,
    /// A flexible polygon wall's patch pressures of the last step's PPE
    /// (empty before a step and with particle walls).
    pub face_pressure: Vec<f64>,
}

/// What the correction of a pending step needs besides the scratch.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pending {
    pub dt: f64,
    pub iterations: u32,
    /// The step started by reordering the state (by cell).
    pub reordered: bool,
    /// The time the step ends at, if not `t + dt` (the last step of
    /// `Fluid::advance_steps` lands on `t_end` exactly).
    pub t_end: Option<f64>,
}

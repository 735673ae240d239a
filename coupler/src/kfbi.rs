//! Kernel-function-based interpolation (KFBI), paper §2.3, eqs. 17–18.
//!
//! The weight of structure node `n` for interface particle `i` is the MPS
//! kernel of eq. 1, `W(|r_i − r_n|)` with the interpolation radius `r_ei`,
//! normalized over the nodes seen by the particle:
//!
//! ```text
//! A_in = W(|r_i − r_n|) / Σ_m W(|r_i − r_m|)
//! ```
//!
//! - Displacements (eq. 18): `w_i = Σ_n A_in δ_n`, exactly eq. 18 — each row
//!   of `A` sums to one, so a rigid translation is transferred exactly
//!   (consistent mapping).
//! - Forces: `F_n = Σ_i A_in f_i` with `f_i = −P_i a_i n_i` (pressure times
//!   the particle's area along the wall normal, `n_i` pointing into the
//!   fluid). Because each row of `A` sums to one, `Σ_n F_n = Σ_i f_i`
//!   exactly (conservative mapping, the transpose of the displacement map).
//!
//! Eq. 17 as printed normalizes over the *particles* seen by a node,
//! `F_n = Σ_i P_i l0² W_in / Σ_i W_in`: that is a weighted mean pressure times
//! one particle's area, which neither equals the node's share of the load
//! (the node's tributary area is not l0²) nor conserves the total force. The
//! transpose form above keeps the paper's kernel and radius and fixes both;
//! for a linear pressure on a regular grid the interior nodal forces equal
//! `p(x_n) · A_n` up to the lattice aliasing between particle and node
//! spacings (measured in the tests below).

use rayon::prelude::*;

/// The MPS kernel of eq. 1, the fluid's own (`mps_kernel::w`).
pub use mps_kernel::w as kernel;

/// Errors building a mapping.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MappingError {
    #[error("interpolation radius must be positive and finite, got {0}")]
    Radius(f64),
    #[error("the structure does not cover the flexible wall or body: interface particle {index} at ({x:.4}, {y:.4}, {z:.4}) has no structure node within the interpolation radius {radius} m (a body's shell lies half its thickness off the structure: set coupling.radius beyond that)")]
    Orphan {
        index: usize,
        x: f64,
        y: f64,
        z: f64,
        radius: f64,
    },
    #[error("the structure reaches beyond the flexible wall or body: structure node {index} at ({x:.4}, {y:.4}, {z:.4}) has no interface particle within the interpolation radius {radius} m ({unreached} of {nodes} nodes are out of reach: the structure lies outside the tank, away from the fluid, or is larger than its wall)")]
    Unreached {
        index: usize,
        x: f64,
        y: f64,
        z: f64,
        radius: f64,
        unreached: usize,
        nodes: usize,
    },
    #[error("structure {part} does not cover its flexible body: interface particle {index} at ({x:.4}, {y:.4}, {z:.4}) has no node of structure {part} within the interpolation radius {radius} m (a body's shell lies half its thickness off the structure: set coupling.radius beyond that)")]
    OrphanInPart {
        part: u32,
        index: usize,
        x: f64,
        y: f64,
        z: f64,
        radius: f64,
    },
    #[error("structure {part} reaches beyond its flexible body: its node {index} at ({x:.4}, {y:.4}, {z:.4}) has no interface particle of the same body within the interpolation radius {radius} m")]
    UnreachedInPart {
        part: u32,
        index: usize,
        x: f64,
        y: f64,
        z: f64,
        radius: f64,
    },
    #[error("the structure has no interface nodes")]
    NoNodes,
    #[error("field length {got} does not match {expected} ({what})")]
    Length {
        what: &'static str,
        got: usize,
        expected: usize,
    },
}

/// A row-normalized sparse matrix from structure nodes to interface particles.
#[derive(Clone, Debug)]
pub struct Kfbi {
    offsets: Vec<usize>,
    nodes: Vec<usize>,
    weights: Vec<f64>,
    n_nodes: usize,
    radius: f64,
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `r` turned by the rotation vector `phi` (Rodrigues' formula).
fn rodrigues(phi: &[f64; 3], r: &[f64; 3]) -> [f64; 3] {
    let th = (phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]).sqrt();
    if th == 0.0 {
        return *r;
    }
    let k = [phi[0] / th, phi[1] / th, phi[2] / th];
    let (s, c) = th.sin_cos();
    let kr = cross(&k, r);
    let kd = k[0] * r[0] + k[1] * r[1] + k[2] * r[2];
    [0, 1, 2].map(|a| r[a] * c + kr[a] * s + k[a] * kd * (1.0 - c))
}

/// How the particle side of the interface is described to [`Kfbi::new`].
#[derive(Clone, Copy, Debug)]
pub struct Patches<'a> {
    pub points: &'a [[f64; 3]],
    /// Unit normals (used to lay each particle's patch in the wall plane).
    pub normals: &'a [[f64; 3]],
    /// Patch areas (3D, m²) or lengths (2D, m per unit depth).
    pub areas: &'a [f64],
    /// 2 or 3.
    pub dim: usize,
}

/// Which structure each particle and each node belongs to, for a scene
/// with several structures: a particle's row takes only the nodes of its
/// own part. Empty slices put everything in part 0.
#[derive(Clone, Copy, Debug, Default)]
pub struct Parts<'a> {
    pub particles: &'a [u32],
    pub nodes: &'a [u32],
}

impl Parts<'_> {
    pub(crate) fn particle(&self, i: usize) -> u32 {
        self.particles.get(i).copied().unwrap_or(0)
    }
    pub(crate) fn node(&self, n: usize) -> u32 {
        self.nodes.get(n).copied().unwrap_or(0)
    }
    fn several(&self) -> bool {
        self.particles.iter().chain(self.nodes).any(|&k| k > 0)
    }
}

/// Interface point `i`'s patch as `ns` × `ns` samples (`ns` in 2D), each
/// with its weight: a square of the point's area (a segment of its length
/// in 2D) in the plane normal to the point's normal, centred on the point.
pub(crate) fn patch_samples(patches: &Patches<'_>, i: usize, ns: usize) -> Vec<([f64; 3], f64)> {
    let dim = patches.dim;
    let p = patches.points[i];
    let (t1, t2) = tangents(&patches.normals[i], dim);
    let side = if dim == 2 {
        patches.areas[i]
    } else {
        patches.areas[i].max(0.0).sqrt()
    };
    let offs: Vec<f64> = (0..ns)
        .map(|k| ((k as f64 + 0.5) / ns as f64 - 0.5) * side)
        .collect();
    let mut out = Vec::new();
    let (o2, w) = if dim == 2 {
        (vec![0.0], 1.0 / ns as f64)
    } else {
        (offs.clone(), 1.0 / (ns * ns) as f64)
    };
    for a in &offs {
        for b in &o2 {
            out.push((
                [
                    p[0] + a * t1[0] + b * t2[0],
                    p[1] + a * t1[1] + b * t2[1],
                    p[2] + a * t1[2] + b * t2[2],
                ],
                w,
            ));
        }
    }
    out
}

fn tangents(n: &[f64; 3], dim: usize) -> ([f64; 3], [f64; 3]) {
    if dim == 2 {
        // In the x–y plane: t = z × n.
        let t = [-n[1], n[0], 0.0];
        let l = (t[0] * t[0] + t[1] * t[1]).sqrt().max(1e-300);
        return ([t[0] / l, t[1] / l, 0.0], [0.0; 3]);
    }
    // Any vector not parallel to n, then Gram–Schmidt.
    let a = if n[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let d = a[0] * n[0] + a[1] * n[1] + a[2] * n[2];
    let mut t1 = [a[0] - d * n[0], a[1] - d * n[1], a[2] - d * n[2]];
    let l = (t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
        .sqrt()
        .max(1e-300);
    t1 = [t1[0] / l, t1[1] / l, t1[2] / l];
    let t2 = [
        n[1] * t1[2] - n[2] * t1[1],
        n[2] * t1[0] - n[0] * t1[2],
        n[0] * t1[1] - n[1] * t1[0],
    ];
    (t1, t2)
}

/// Every structure node must be seen by some interface particle (`cols`,
/// the matrix's node indices): a node no particle sees gets no load and
/// moves no particle.
fn unreached(
    nodes: &[[f64; 3]],
    cols: &[usize],
    radius: f64,
    parts: Parts<'_>,
) -> Result<(), MappingError> {
    let mut seen = vec![false; nodes.len()];
    for &n in cols {
        seen[n] = true;
    }
    let count = seen.iter().filter(|s| !**s).count();
    match seen.iter().position(|s| !*s) {
        None => Ok(()),
        Some(index) if parts.several() => Err(MappingError::UnreachedInPart {
            part: parts.node(index),
            index,
            x: nodes[index][0],
            y: nodes[index][1],
            z: nodes[index][2],
            radius,
        }),
        Some(index) => Err(MappingError::Unreached {
            index,
            x: nodes[index][0],
            y: nodes[index][1],
            z: nodes[index][2],
            radius,
            unreached: count,
            nodes: nodes.len(),
        }),
    }
}

/// Particle `i`'s row: the mean over its weighted samples `pts` of the
/// normalized kernel weights of the nodes of its part.
fn row(
    i: usize,
    pts: &[([f64; 3], f64)],
    nodes: &[[f64; 3]],
    parts: Parts<'_>,
    radius: f64,
) -> Result<Vec<(usize, f64)>, MappingError> {
    let mut acc: std::collections::BTreeMap<usize, f64> = Default::default();
    let part = parts.particle(i);
    for (q, sw) in pts {
        let row: Vec<(usize, f64)> = nodes
            .iter()
            .enumerate()
            .filter(|(n, _)| parts.node(*n) == part)
            .filter_map(|(n, x)| {
                let w = kernel(dist(q, x), radius);
                (w > 0.0).then_some((n, w))
            })
            .collect();
        let sum: f64 = row.iter().map(|(_, w)| w).sum();
        if row.is_empty() || sum <= 0.0 {
            return Err(orphan(i, q, parts, radius));
        }
        for (n, w) in row {
            *acc.entry(n).or_insert(0.0) += sw * w / sum;
        }
    }
    // Renormalize so the row sums to one to the last bit.
    let total: f64 = acc.values().sum();
    Ok(acc.into_iter().map(|(n, w)| (n, w / total)).collect())
}

/// Particle `i`'s sample `q` sees no node (of its part).
pub(crate) fn orphan(i: usize, q: &[f64; 3], parts: Parts<'_>, radius: f64) -> MappingError {
    let (index, x, y, z) = (i, q[0], q[1], q[2]);
    if parts.several() {
        MappingError::OrphanInPart {
            part: parts.particle(i),
            index,
            x,
            y,
            z,
            radius,
        }
    } else {
        MappingError::Orphan {
            index,
            x,
            y,
            z,
            radius,
        }
    }
}

impl Kfbi {
    /// Point-wise KFBI exactly as in the paper: each particle is one sample.
    pub fn new(
        particles: &[[f64; 3]],
        nodes: &[[f64; 3]],
        radius: f64,
    ) -> Result<Self, MappingError> {
        Self::build(particles.len(), nodes, radius, Parts::default(), |i| {
            vec![(particles[i], 1.0)]
        })
    }

    /// Patch-integrated KFBI: each particle stands for a square patch of its
    /// area (a segment of its length in 2D) in the wall plane, sampled at
    /// `subsamples` points per side; every sample distributes by the
    /// normalized kernel weights and the particle's row is their mean.
    ///
    /// Point sampling aliases when the particle spacing and the element
    /// size are not commensurate (paper §3.2: 0.02 m particles, 0.05 m
    /// elements, 2.5 particles per element): the nodes then see 3 or 2
    /// particles in turn and interior nodal forces are off by up to 1.7 %
    /// (measured in the tests). Sampling the patches removes that aliasing
    /// while keeping the paper's kernel, radius and both the consistency
    /// and the conservation of the mapping.
    pub fn with_patches(
        patches: Patches<'_>,
        nodes: &[[f64; 3]],
        radius: f64,
        subsamples: usize,
    ) -> Result<Self, MappingError> {
        Self::with_parts(patches, nodes, Parts::default(), radius, subsamples)
    }

    /// [`Kfbi::with_patches`] for several structures: each particle's
    /// samples see only the nodes of its own part, so every row, and the
    /// force each structure receives, stays within one structure.
    pub fn with_parts(
        patches: Patches<'_>,
        nodes: &[[f64; 3]],
        parts: Parts<'_>,
        radius: f64,
        subsamples: usize,
    ) -> Result<Self, MappingError> {
        let n = patches.points.len();
        if patches.normals.len() != n || patches.areas.len() != n {
            return Err(MappingError::Length {
                what: "interface normals/areas",
                got: patches.normals.len().min(patches.areas.len()),
                expected: n,
            });
        }
        for (what, got, expected) in [
            ("particle parts", parts.particles.len(), n),
            ("node parts", parts.nodes.len(), nodes.len()),
        ] {
            if got != 0 && got != expected {
                return Err(MappingError::Length {
                    what,
                    got,
                    expected,
                });
            }
        }
        let ns = subsamples.max(1);
        Self::build(n, nodes, radius, parts, |i| patch_samples(&patches, i, ns))
    }

    fn build(
        n_particles: usize,
        nodes: &[[f64; 3]],
        radius: f64,
        parts: Parts<'_>,
        samples: impl Fn(usize) -> Vec<([f64; 3], f64)> + Sync,
    ) -> Result<Self, MappingError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(MappingError::Radius(radius));
        }
        if nodes.is_empty() {
            return Err(MappingError::NoNodes);
        }
        let rows: Vec<Result<Vec<(usize, f64)>, MappingError>> = (0..n_particles)
            .into_par_iter()
            .map(|i| row(i, &samples(i), nodes, parts, radius))
            .collect();
        Self::from_rows(rows, nodes, radius, parts)
    }

    /// The matrix of the rows `rows` (each (node, weight) pairs summing to
    /// one), checked that every node is in some row.
    pub(crate) fn from_rows(
        rows: Vec<Result<Vec<(usize, f64)>, MappingError>>,
        nodes: &[[f64; 3]],
        radius: f64,
        parts: Parts<'_>,
    ) -> Result<Self, MappingError> {
        let n_particles = rows.len();
        let mut offsets = Vec::with_capacity(n_particles + 1);
        let mut cols = Vec::new();
        let mut vals = Vec::new();
        offsets.push(0);
        for row in rows {
            for (n, w) in row? {
                cols.push(n);
                vals.push(w);
            }
            offsets.push(cols.len());
        }
        unreached(nodes, &cols, radius, parts)?;
        Ok(Self {
            offsets,
            nodes: cols,
            weights: vals,
            n_nodes: nodes.len(),
            radius,
        })
    }

    /// The sections' turn, for a flexible body whose particles sit off the
    /// structure's mid-plane (a co-rotational beam sends its nodes'
    /// rotations): each particle's displacement gains
    /// `Σ_n A_in (R(φ_n) − I)(p_i − q_n)` and its velocity
    /// `Σ_n A_in ω_n × R(φ_n)(p_i − q_n)`, with `p_i`, `q_n` the rest
    /// positions (`rest`: particles, nodes), `φ_n` node n's rotation vector
    /// and `ω_n` its angular velocity (`turn`, 3 per node), `R` by Rodrigues'
    /// formula. With every φ = 0 this adds nothing; a rigid rotation of the
    /// whole structure about a node moves every particle rigidly.
    pub fn add_section_rotation(
        &self,
        (particles, nodes): (&[[f64; 3]], &[[f64; 3]]),
        (rot, omega): (&[f64], &[f64]),
        (pd, pv): (&mut [f64], &mut [f64]),
    ) -> Result<(), MappingError> {
        let n_p = self.particles();
        for (what, got, want) in [
            ("rest particles", particles.len(), n_p),
            ("rest nodes", nodes.len(), self.n_nodes),
            ("rotation", rot.len(), 3 * self.n_nodes),
            ("angular velocity", omega.len(), 3 * self.n_nodes),
            ("particle displacement", pd.len(), 3 * n_p),
            ("particle velocity", pv.len(), 3 * n_p),
        ] {
            if got != want {
                return Err(MappingError::Length {
                    what,
                    got,
                    expected: want,
                });
            }
        }
        for i in 0..n_p {
            for k in self.offsets[i]..self.offsets[i + 1] {
                let (n, w) = (self.nodes[k], self.weights[k]);
                let r = sub(&particles[i], &nodes[n]);
                let phi = [rot[3 * n], rot[3 * n + 1], rot[3 * n + 2]];
                let om = [omega[3 * n], omega[3 * n + 1], omega[3 * n + 2]];
                let rr = rodrigues(&phi, &r);
                let vr = cross(&om, &rr);
                for a in 0..3 {
                    pd[3 * i + a] += w * (rr[a] - r[a]);
                    pv[3 * i + a] += w * vr[a];
                }
            }
        }
        Ok(())
    }

    pub fn particles(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn nodes(&self) -> usize {
        self.n_nodes
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Nonzeros of the weight matrix.
    pub fn nnz(&self) -> usize {
        self.weights.len()
    }

    /// Nodal vectors (3 per node) → particle vectors (3 per particle), eq. 18.
    pub fn nodes_to_particles(
        &self,
        nodal: &[f64],
        out: &mut Vec<f64>,
    ) -> Result<(), MappingError> {
        if nodal.len() != 3 * self.n_nodes {
            return Err(MappingError::Length {
                what: "nodal vector field",
                got: nodal.len(),
                expected: 3 * self.n_nodes,
            });
        }
        out.clear();
        out.resize(3 * self.particles(), 0.0);
        out.par_chunks_mut(3).enumerate().for_each(|(i, o)| {
            for k in self.offsets[i]..self.offsets[i + 1] {
                let n = self.nodes[k];
                let w = self.weights[k];
                o[0] += w * nodal[3 * n];
                o[1] += w * nodal[3 * n + 1];
                o[2] += w * nodal[3 * n + 2];
            }
        });
        Ok(())
    }

    /// Particle forces (3 per particle) → nodal forces (3 per node), the
    /// transpose of [`Kfbi::nodes_to_particles`]: conservative. Serial and in
    /// particle order, so the sums are bit-reproducible.
    pub fn particles_to_nodes(
        &self,
        forces: &[f64],
        out: &mut Vec<f64>,
    ) -> Result<(), MappingError> {
        if forces.len() != 3 * self.particles() {
            return Err(MappingError::Length {
                what: "particle force field",
                got: forces.len(),
                expected: 3 * self.particles(),
            });
        }
        out.clear();
        out.resize(3 * self.n_nodes, 0.0);
        for i in 0..self.particles() {
            let f = &forces[3 * i..3 * i + 3];
            for k in self.offsets[i]..self.offsets[i + 1] {
                let n = self.nodes[k];
                let w = self.weights[k];
                out[3 * n] += w * f[0];
                out[3 * n + 1] += w * f[1];
                out[3 * n + 2] += w * f[2];
            }
        }
        Ok(())
    }
}

/// Particle forces from pressures: `f_i = −P_i a_i n_i` (`n_i` into the fluid).
pub fn pressure_forces(
    pressure: &[f64],
    areas: &[f64],
    normals: &[[f64; 3]],
    out: &mut Vec<f64>,
) -> Result<(), MappingError> {
    if pressure.len() != areas.len() || pressure.len() != normals.len() {
        return Err(MappingError::Length {
            what: "pressure field",
            got: pressure.len(),
            expected: areas.len(),
        });
    }
    out.clear();
    out.reserve(3 * pressure.len());
    for ((p, a), n) in pressure.iter().zip(areas).zip(normals) {
        out.extend_from_slice(&[-p * a * n[0], -p * a * n[1], -p * a * n[2]]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Paper §3.2 sheet: 2 m × 0.6 m in the x–y plane (y ∈ [−0.3, 0.3]),
    /// particles every 0.02 m (cell centres), nodes every 0.05 m.
    fn sheet() -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let l0 = 0.02;
        let mut particles = Vec::new();
        for i in 0..100 {
            for j in 0..30 {
                particles.push([(i as f64 + 0.5) * l0, -0.3 + (j as f64 + 0.5) * l0, 0.0]);
            }
        }
        let h = 0.05;
        let mut nodes = Vec::new();
        for j in 0..=12 {
            for i in 0..=40 {
                nodes.push([i as f64 * h, -0.3 + j as f64 * h, 0.0]);
            }
        }
        (particles, nodes)
    }

    #[test]
    fn kernel_matches_eq1() {
        // W(0) = 1/0.15 − 1; W(re) = 0; W(re/2) = 1/(0.425+0.15) − 1.
        assert!((kernel(0.0, 1.0) - (1.0 / 0.15 - 1.0)).abs() < 1e-12);
        assert_eq!(kernel(1.0, 1.0), 0.0);
        assert!((kernel(0.5, 1.0) - (1.0 / 0.575 - 1.0)).abs() < 1e-12);
    }

    /// Paper §3.2 force test: p = 1000 − 500x on the particle model.
    /// Interior nodal forces within 0.5 % of p(x_n)·A_n (A_n = h²), total
    /// force conserved within 1e-12 (the mapping is exactly conservative).
    #[test]
    fn paper_force_test_is_accurate_and_conservative() {
        let (particles, nodes) = sheet();
        let h = 0.05;
        let area = 0.02 * 0.02;
        let areas = vec![area; particles.len()];
        let normals = vec![[0.0, 0.0, -1.0]; particles.len()];
        let patches = Patches {
            points: &particles,
            normals: &normals,
            areas: &areas,
            dim: 3,
        };
        let map = Kfbi::with_patches(patches, &nodes, 1.5 * h, 3).unwrap();
        let pressure: Vec<f64> = particles.iter().map(|p| 1000.0 - 500.0 * p[0]).collect();
        let mut f = Vec::new();
        pressure_forces(&pressure, &areas, &normals, &mut f).unwrap();
        let mut fnode = Vec::new();
        map.particles_to_nodes(&f, &mut fnode).unwrap();
        let total_p: f64 = f.iter().skip(2).step_by(3).sum();
        let total_n: f64 = fnode.iter().skip(2).step_by(3).sum();
        assert!(((total_n - total_p) / total_p).abs() < 1e-12);
        // The analytic total: ∫∫ (1000 − 500x) dx dy over 2 × 0.6 = 600 N.
        assert!((total_p - 600.0).abs() < 1e-6, "{total_p}");
        let mut worst: f64 = 0.0;
        for (n, q) in nodes.iter().enumerate() {
            // Interior: at least 2 elements from each edge (the kernel reaches 1.5 h).
            let interior = q[0] > 2.0 * h - 1e-9
                && q[0] < 2.0 - 2.0 * h + 1e-9
                && q[1].abs() < 0.3 - 2.0 * h + 1e-9;
            if interior {
                let exact = (1000.0 - 500.0 * q[0]) * h * h;
                let err = ((fnode[3 * n + 2] - exact) / exact).abs();
                worst = worst.max(err);
            }
        }
        eprintln!("KFBI worst interior nodal force error {worst:.3e}");
        assert!(worst < 0.005, "worst interior nodal force error {worst}");
    }

    /// Paper §3.2 displacement test: nodal deflection 2π f(x) f(y) sin(ωt)/ω
    /// shape (the amplitude does not matter): the particle nearest the sheet
    /// centre follows the nodal displacement at the centre within 1 %.
    #[test]
    fn paper_displacement_test_centre_within_one_percent() {
        let (particles, nodes) = sheet();
        let areas = vec![0.02 * 0.02; particles.len()];
        let normals = vec![[0.0, 0.0, -1.0]; particles.len()];
        let patches = Patches {
            points: &particles,
            normals: &normals,
            areas: &areas,
            dim: 3,
        };
        let map = Kfbi::with_patches(patches, &nodes, 1.5 * 0.05, 3).unwrap();
        let f = |x: f64, y: f64| (2.0 * x - x * x) * (1.0 - 100.0 / 9.0 * y * y);
        let nodal: Vec<f64> = nodes
            .iter()
            .flat_map(|q| [0.0, 0.0, f(q[0], q[1])])
            .collect();
        let mut w = Vec::new();
        map.nodes_to_particles(&nodal, &mut w).unwrap();
        let mut worst: f64 = 0.0;
        for (i, p) in particles.iter().enumerate() {
            if (p[0] - 1.0).abs() < 0.02 && p[1].abs() < 0.02 {
                let exact = f(p[0], p[1]);
                worst = worst.max(((w[3 * i + 2] - exact) / exact).abs());
            }
        }
        eprintln!("KFBI centre displacement error {worst:.3e}");
        assert!(worst > 0.0 && worst < 0.01, "centre error {worst}");
        // Fig. 11: the deformed particle sheet matches the plate's shape at
        // t = 0.12 s. The nodal deflection there is ∫V dt = 2π f(x) f(y)
        // sin(ωt)/ω (ω = 2π: one period per second, as in Fig. 10); the
        // mapping is linear, so the shape error relative to the largest
        // deflection is that of the static shape: within 2 % over the interior
        // (one kernel radius from the edges, where f(y) → 0), 5 % everywhere.
        let amp = (2.0 * std::f64::consts::PI * 0.12).sin();
        let nodal_t: Vec<f64> = nodal.iter().map(|v| v * amp).collect();
        let mut wt = Vec::new();
        map.nodes_to_particles(&nodal_t, &mut wt).unwrap();
        let (mut interior, mut all): (f64, f64) = (0.0, 0.0);
        for (i, p) in particles.iter().enumerate() {
            let e = (wt[3 * i + 2] - amp * f(p[0], p[1])).abs() / amp;
            all = all.max(e);
            if p[0] > 0.075 && p[0] < 2.0 - 0.075 && p[1].abs() < 0.3 - 0.075 {
                interior = interior.max(e);
            }
        }
        eprintln!("KFBI sheet shape error at t = 0.12 s: interior {interior:.3e}, all {all:.3e}");
        assert!(
            interior < 0.02 && all < 0.05,
            "shape error {interior} / {all}"
        );
    }

    #[test]
    fn translation_is_exact() {
        let (particles, nodes) = sheet();
        let map = Kfbi::new(&particles, &nodes, 0.075).unwrap();
        let nodal: Vec<f64> = nodes.iter().flat_map(|_| [0.1, -0.2, 0.3]).collect();
        let mut w = Vec::new();
        map.nodes_to_particles(&nodal, &mut w).unwrap();
        for c in w.chunks(3) {
            assert!((c[0] - 0.1).abs() < 1e-14 && (c[1] + 0.2).abs() < 1e-14);
            assert!((c[2] - 0.3).abs() < 1e-14);
        }
    }

    /// Two structures on top of each other (their nodes at the same
    /// places, well within each other's radius): each particle takes only
    /// its own structure's displacement, and each structure receives
    /// exactly its own particles' total force.
    #[test]
    fn parts_keep_two_coincident_structures_apart() {
        let line: Vec<[f64; 3]> = (0..=10).map(|k| [0.01 * k as f64, 0.0, 0.0]).collect();
        let nodes: Vec<[f64; 3]> = line.iter().chain(&line).copied().collect();
        let node_parts: Vec<u32> = (0..nodes.len()).map(|n| u32::from(n > 10)).collect();
        let pts: Vec<[f64; 3]> = (0..20)
            .map(|k| [0.0025 + 0.005 * k as f64, 0.001, 0.0])
            .collect();
        let particles: Vec<[f64; 3]> = pts.iter().chain(&pts).copied().collect();
        let particle_parts: Vec<u32> = (0..40).map(|i| u32::from(i >= 20)).collect();
        let normals = vec![[0.0, 1.0, 0.0]; 40];
        let areas = vec![0.005; 40];
        let patches = Patches {
            points: &particles,
            normals: &normals,
            areas: &areas,
            dim: 2,
        };
        let parts = Parts {
            particles: &particle_parts,
            nodes: &node_parts,
        };
        let m = Kfbi::with_parts(patches, &nodes, parts, 0.015, 4).unwrap();
        let nodal: Vec<f64> = (0..nodes.len())
            .flat_map(|n| [0.0, if n > 10 { 2.0 } else { 1.0 }, 0.0])
            .collect();
        let mut pd = Vec::new();
        m.nodes_to_particles(&nodal, &mut pd).unwrap();
        for (i, d) in pd.chunks(3).enumerate() {
            let want = if i >= 20 { 2.0 } else { 1.0 };
            assert!((d[1] - want).abs() < 1e-14, "particle {i}: {}", d[1]);
        }
        let pf: Vec<f64> = (0..40)
            .flat_map(|i| [0.0, if i >= 20 { 3.0 } else { 1.0 }, 0.0])
            .collect();
        let mut nf = Vec::new();
        m.particles_to_nodes(&pf, &mut nf).unwrap();
        let sum = |r: std::ops::Range<usize>| r.map(|n| nf[3 * n + 1]).sum::<f64>();
        assert!((sum(0..11) - 20.0).abs() < 1e-12);
        assert!((sum(11..22) - 60.0).abs() < 1e-12);
        // Without parts the two structures would share every particle.
        let mixed = Kfbi::with_patches(patches, &nodes, 0.015, 4).unwrap();
        mixed.nodes_to_particles(&nodal, &mut pd).unwrap();
        assert!((pd[1] - 1.5).abs() < 1e-12);
    }

    /// A part's particle that none of its own nodes sees names the part.
    #[test]
    fn an_orphan_of_a_part_names_it() {
        let nodes = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let particles = [[0.0, 0.0, 0.0], [0.0, 0.001, 0.0]];
        let patches = Patches {
            points: &particles,
            normals: &[[0.0, 1.0, 0.0]; 2],
            areas: &[0.001; 2],
            dim: 2,
        };
        let parts = Parts {
            particles: &[0, 1],
            nodes: &[0, 1],
        };
        let e = Kfbi::with_parts(patches, &nodes, parts, 0.1, 1).unwrap_err();
        assert!(
            matches!(
                e,
                MappingError::OrphanInPart {
                    part: 1,
                    index: 1,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("structure 1"), "{e}");
    }

    #[test]
    fn orphan_particle_is_named() {
        let e = Kfbi::new(&[[10.0, 0.0, 0.0]], &[[0.0, 0.0, 0.0]], 0.1).unwrap_err();
        assert!(matches!(e, MappingError::Orphan { index: 0, .. }));
        assert!(e.to_string().contains("no structure node"));
        assert!(Kfbi::new(&[[0.0; 3]], &[[0.0; 3]], f64::NAN).is_err());
        let map = Kfbi::new(&[[0.0; 3]], &[[0.0; 3]], 0.1).unwrap();
        let mut out = Vec::new();
        assert!(map.nodes_to_particles(&[1.0], &mut out).is_err());
        assert!(map.particles_to_nodes(&[1.0, 2.0], &mut out).is_err());
    }

    /// A rigid rotation of a beam and the particles of a body around it
    /// (0.6 rad about z through its clamp, spinning at 2 rad/s): the nodes'
    /// translations, rotations and angular velocities map to every
    /// particle's rigid displacement and velocity to 1e-12 (the rows sum
    /// to one), whatever the particle's offset from the mid-line.
    #[test]
    fn section_rotation_moves_a_body_rigidly() {
        let nodes: Vec<[f64; 3]> = (0..=10).map(|k| [0.0, -0.01 * k as f64, 0.0]).collect();
        let particles: Vec<[f64; 3]> = (0..10)
            .flat_map(|k| [-0.002, 0.002].map(|x| [x, -0.01 * k as f64 - 0.005, 0.0]))
            .collect();
        let map = Kfbi::new(&particles, &nodes, 0.015).unwrap();
        let (phi, om) = ([0.0, 0.0, 0.6], [0.0, 0.0, 2.0]);
        let rigid = |q: &[f64; 3]| {
            let rq = rodrigues(&phi, q);
            (sub(&rq, q), cross(&om, &rq))
        };
        let (mut d, mut v) = (Vec::new(), Vec::new());
        for q in &nodes {
            let (dq, vq) = rigid(q);
            d.extend(dq);
            v.extend(vq);
        }
        let rot: Vec<f64> = nodes.iter().flat_map(|_| phi).collect();
        let omega: Vec<f64> = nodes.iter().flat_map(|_| om).collect();
        let (mut pd, mut pv) = (Vec::new(), Vec::new());
        map.nodes_to_particles(&d, &mut pd).unwrap();
        map.nodes_to_particles(&v, &mut pv).unwrap();
        map.add_section_rotation((&particles, &nodes), (&rot, &omega), (&mut pd, &mut pv))
            .unwrap();
        for (i, p) in particles.iter().enumerate() {
            let (dp, vp) = rigid(p);
            for a in 0..3 {
                assert!(
                    (pd[3 * i + a] - dp[a]).abs() < 1e-12,
                    "particle {i} displacement"
                );
                assert!(
                    (pv[3 * i + a] - vp[a]).abs() < 1e-12,
                    "particle {i} velocity"
                );
            }
        }
        // Without the turn the off-axis particles miss it by up to 2 mm × 0.6.
        let mut plain = Vec::new();
        map.nodes_to_particles(&d, &mut plain).unwrap();
        let off = (0..particles.len())
            .flat_map(|i| (0..3).map(move |a| (i, a)))
            .map(|(i, a)| (plain[3 * i + a] - rigid(&particles[i]).0[a]).abs())
            .fold(0.0, f64::max);
        assert!(off > 1e-3, "{off}");
    }
}

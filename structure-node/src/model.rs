//! Structured mesh, DOF numbering with supports, sparse assembly of K and M
//! (eq. 7), loads, and post-processing (deflection, moments, von Mises
//! stress, energies).
//!
//! The plate is the rectangle origin + s u + t v, s ∈ [0,a], t ∈ [0,b], cut
//! into nu × nv equal BFS elements; node (i, j) has index i + j (nu+1) and
//! global DOFs 4 n + (w, w_s, w_t, w_st). The beam has nodes i = 0..=n with
//! DOFs 2 i + (w, w_s). Only free DOFs enter the matrices; K and M share one
//! sparsity pattern, so K̄ = K + c M is an entry-wise sum.

use crate::config::{
    EdgeCondition, Frame, LoadKind, StructureKind, StructureSection, TimeFunction,
};
use crate::element::{beam_element, hermite, plate_element_of, BeamElement, PlateElement, CORNERS};
use crate::StructureError;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::{Pair, SparseColMat, SymbolicSparseColMat};
use rayon::prelude::*;

/// Material and section data derived from the scene.
#[derive(Clone, Copy, Debug)]
pub struct Section {
    pub thickness: f64,
    pub density: f64,
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
    pub width: f64,
    /// Plate: D = E h³ / (12 (1 − ν²)); beam: E I with I = b h³ / 12.
    pub rigidity: f64,
    /// Plate: ρ h (kg/m²); beam: ρ b h (kg/m).
    pub mass_density: f64,
}

/// Element matrices of the (identical) elements.
#[derive(Clone, Debug)]
pub enum ElementMatrices {
    Plate(Box<PlateElement>),
    Beam(Box<BeamElement>),
}

/// A load resolved to a vector over the free DOFs and a time function.
#[derive(Clone, Debug)]
pub struct ResolvedLoad {
    pub vector: Vec<f64>,
    pub time: TimeFunction,
}

/// The assembled finite-element model (immutable during a run).
pub struct Model {
    pub kind: StructureKind,
    pub frame: Frame,
    pub section: Section,
    /// Elements along u (and v; 1 for a beam... unused).
    pub nu: usize,
    pub nv: usize,
    /// Element sizes along u and v (beam: v unused).
    pub da: f64,
    pub db: f64,
    pub size: [f64; 2],
    pub dofs_per_node: usize,
    /// Global DOF → free index, or `usize::MAX` for a constrained DOF.
    pub free: Vec<usize>,
    pub nfree: usize,
    pub element: ElementMatrices,
    /// Node indices of each element (beam: the first two are used).
    pub elements: Vec<[usize; 4]>,
    /// Reference node positions, scene coordinates.
    pub nodes: Vec<[f64; 3]>,
    /// Shared sparsity pattern of K and M (full symmetric storage).
    pub pattern: SymbolicSparseColMat<usize>,
    pub k: Vec<f64>,
    pub m: Vec<f64>,
    pub loads: Vec<ResolvedLoad>,
}

/// Sparse symmetric matrix–vector product y = A x over the shared pattern
/// (column j of a symmetric matrix is its row j, so this gathers in parallel).
pub fn sym_matvec(pattern: &SymbolicSparseColMat<usize>, val: &[f64], x: &[f64], y: &mut [f64]) {
    let cp = pattern.col_ptr();
    let ri = pattern.row_idx();
    let body = |(j, yj): (usize, &mut f64)| {
        let mut s = 0.0;
        for k in cp[j]..cp[j + 1] {
            s += val[k] * x[ri[k]];
        }
        *yj = s;
    };
    if y.len() > 4096 {
        y.par_iter_mut()
            .enumerate()
            .with_min_len(1024)
            .for_each(body);
    } else {
        y.iter_mut().enumerate().for_each(body);
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Point-wise results of the plate (or beam) at a location.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointResult {
    /// Deflection along the normal, m.
    pub w: f64,
    /// Bending moments per unit length M_s, M_t, M_st (beam: M, 0, 0), N·m/m (beam N·m).
    pub moments: [f64; 3],
    /// Surface von Mises stress, Pa.
    pub von_mises: f64,
}

impl Section {
    /// Section data of the scene: plate D = E h³ / (12 (1 − ν²)) and ρ h,
    /// beam E b h³ / 12 and ρ b h (the plate's width is 1).
    fn from_scene(s: &StructureSection) -> Section {
        let h = s.thickness;
        let (rigidity, mass_density, width) = match s.kind {
            StructureKind::Plate => (
                s.youngs_modulus * h.powi(3) / (12.0 * (1.0 - s.poisson_ratio.powi(2))),
                s.density * h,
                1.0,
            ),
            StructureKind::Beam => (
                s.youngs_modulus * s.width * h.powi(3) / 12.0,
                s.density * s.width * h,
                s.width,
            ),
        };
        Section {
            thickness: h,
            density: s.density,
            youngs_modulus: s.youngs_modulus,
            poisson_ratio: s.poisson_ratio,
            width,
            rigidity,
            mass_density,
        }
    }
}

/// Element counts (nu, nv) and side lengths (a, b) of the scene's mesh; a
/// beam has nv = 0 and b = 0. Missing entries or zero counts are input errors.
fn mesh_extent(s: &StructureSection) -> Result<(usize, usize, f64, f64), StructureError> {
    let bad = |m: &str| StructureError::Input(m.to_string());
    let (nu, nv, a, b) = match s.kind {
        StructureKind::Plate => (
            *s.elements
                .first()
                .ok_or_else(|| bad("structure.elements"))?,
            *s.elements.get(1).ok_or_else(|| bad("structure.elements"))?,
            *s.size.first().ok_or_else(|| bad("structure.size"))?,
            *s.size.get(1).ok_or_else(|| bad("structure.size"))?,
        ),
        StructureKind::Beam => (
            *s.elements
                .first()
                .ok_or_else(|| bad("structure.elements"))?,
            0,
            *s.size.first().ok_or_else(|| bad("structure.size"))?,
            0.0,
        ),
    };
    if nu == 0 || (s.kind == StructureKind::Plate && nv == 0) {
        return Err(bad("structure.elements: must be at least 1"));
    }
    Ok((nu, nv, a, b))
}

/// Nodes, element connectivity and the (shared) element matrices of a mesh.
struct Mesh {
    dofs_per_node: usize,
    nodes_per_element: usize,
    nodes: Vec<[f64; 3]>,
    elements: Vec<[usize; 4]>,
    element: ElementMatrices,
}

/// The plate's (nu+1) × (nv+1) nodes row by row along u, its nu × nv
/// elements (corners counter-clockwise) and the element matrices of the
/// scene's element type for sizes `d` = (da, db).
fn plate_mesh(
    s: &StructureSection,
    frame: Frame,
    [nu, nv]: [usize; 2],
    [da, db]: [f64; 2],
    section: &Section,
) -> Mesh {
    let mut nodes = Vec::with_capacity((nu + 1) * (nv + 1));
    for j in 0..=nv {
        for i in 0..=nu {
            nodes.push(frame.point(i as f64 * da, j as f64 * db));
        }
    }
    let mut elements = Vec::with_capacity(nu * nv);
    for j in 0..nv {
        for i in 0..nu {
            let n0 = i + j * (nu + 1);
            elements.push([n0, n0 + 1, n0 + nu + 2, n0 + nu + 1]);
        }
    }
    let e = plate_element_of(
        s.element,
        da,
        db,
        section.rigidity,
        s.poisson_ratio,
        section.mass_density,
    );
    Mesh {
        dofs_per_node: s.element.dofs_per_node(),
        nodes_per_element: 4,
        nodes,
        elements,
        element: ElementMatrices::Plate(Box::new(e)),
    }
}

/// The beam's nu + 1 nodes along u, its nu two-node elements and the
/// Hermite element matrices for length `da`.
fn beam_mesh(frame: Frame, nu: usize, da: f64, section: &Section) -> Mesh {
    let nodes = (0..=nu).map(|i| frame.point(i as f64 * da, 0.0)).collect();
    let elements = (0..nu).map(|i| [i, i + 1, 0, 0]).collect();
    let e = beam_element(da, section.rigidity, section.mass_density);
    Mesh {
        dofs_per_node: 2,
        nodes_per_element: 2,
        nodes,
        elements,
        element: ElementMatrices::Beam(Box::new(e)),
    }
}

/// Which global DOFs the edge conditions constrain (true = fixed).
fn fixed_dofs(s: &StructureSection, nu: usize, nv: usize, dpn: usize) -> Vec<bool> {
    match s.kind {
        StructureKind::Plate => plate_fixed_dofs(s, nu, nv, dpn),
        StructureKind::Beam => beam_fixed_dofs(s, nu),
    }
}

/// Plate supports: a clamped edge node loses all its DOFs, a simply
/// supported one w and the slope along the edge (DOF order w, w_s, w_t
/// (, w_st for BFS)).
fn plate_fixed_dofs(s: &StructureSection, nu: usize, nv: usize, dpn: usize) -> Vec<bool> {
    let mut fixed = vec![false; (nu + 1) * (nv + 1) * dpn];
    let mut apply = |n: usize, c: EdgeCondition, along_t: bool| match c {
        EdgeCondition::Free => {}
        EdgeCondition::Clamped => {
            for d in 0..dpn {
                fixed[dpn * n + d] = true;
            }
        }
        EdgeCondition::SimplySupported => {
            fixed[dpn * n] = true;
            // The tangential slope vanishes with w along the edge.
            fixed[dpn * n + if along_t { 2 } else { 1 }] = true;
        }
    };
    for j in 0..=nv {
        apply(j * (nu + 1), s.edges.u_min, true);
        apply(nu + j * (nu + 1), s.edges.u_max, true);
    }
    for i in 0..=nu {
        apply(i, s.edges.v_min, false);
        apply(i + nv * (nu + 1), s.edges.v_max, false);
    }
    fixed
}

/// Beam supports at the two ends: clamped fixes w and w_s, simply
/// supported only w.
fn beam_fixed_dofs(s: &StructureSection, nu: usize) -> Vec<bool> {
    let mut fixed = vec![false; (nu + 1) * 2];
    let mut apply = |n: usize, c: EdgeCondition| match c {
        EdgeCondition::Free => {}
        EdgeCondition::Clamped => {
            fixed[2 * n] = true;
            fixed[2 * n + 1] = true;
        }
        EdgeCondition::SimplySupported => fixed[2 * n] = true,
    };
    apply(0, s.edges.u_min);
    apply(nu, s.edges.u_max);
    fixed
}

/// Numbers the unconstrained DOFs in global order: global DOF → free index
/// (`usize::MAX` when fixed) and the count; no free DOF is an input error.
pub(crate) fn number_free(fixed: &[bool]) -> Result<(Vec<usize>, usize), StructureError> {
    let mut free = vec![usize::MAX; fixed.len()];
    let mut nfree = 0;
    for (g, f) in fixed.iter().enumerate() {
        if !f {
            free[g] = nfree;
            nfree += 1;
        }
    }
    if nfree == 0 {
        return Err(StructureError::Input(
            "structure: every degree of freedom is constrained".into(),
        ));
    }
    Ok((free, nfree))
}

/// Each element's DOFs as free indices (or `usize::MAX`), node by node.
fn element_maps(mesh: &Mesh, free: &[usize]) -> Vec<Vec<usize>> {
    let dpn = mesh.dofs_per_node;
    let npe = mesh.nodes_per_element;
    let edofs = npe * dpn;
    mesh.elements
        .iter()
        .map(|e| {
            let mut v = Vec::with_capacity(edofs);
            for &n in &e[..npe] {
                for d in 0..dpn {
                    v.push(free[dpn * n + d]);
                }
            }
            v
        })
        .collect()
}

/// Row-major element stiffness and mass matrices as flat vectors.
fn flat_element_matrices(element: &ElementMatrices) -> (Vec<f64>, Vec<f64>) {
    match element {
        ElementMatrices::Plate(e) => (e.k.clone(), e.m.clone()),
        ElementMatrices::Beam(e) => (
            e.k.iter().flatten().copied().collect(),
            e.m.iter().flatten().copied().collect(),
        ),
    }
}

/// Triplets (free row, free column), K value, M value.
type Entries = (Vec<Pair<usize, usize>>, Vec<f64>, Vec<f64>);

/// The free–free entries of every element's K and M, element by element
/// (computed in parallel, concatenated in element order).
fn element_entries(maps: &[Vec<usize>], ke: &[f64], me: &[f64], edofs: usize) -> Entries {
    let per_elem: Vec<Entries> = maps
        .par_iter()
        .map(|map| {
            let mut idx = Vec::with_capacity(edofs * edofs);
            let mut kv = Vec::with_capacity(edofs * edofs);
            let mut mv = Vec::with_capacity(edofs * edofs);
            for (r, &gr) in map.iter().enumerate() {
                if gr == usize::MAX {
                    continue;
                }
                for (c, &gc) in map.iter().enumerate() {
                    if gc == usize::MAX {
                        continue;
                    }
                    idx.push(Pair { row: gr, col: gc });
                    kv.push(ke[r * edofs + c]);
                    mv.push(me[r * edofs + c]);
                }
            }
            (idx, kv, mv)
        })
        .collect();
    let mut idx = Vec::new();
    let mut kv = Vec::new();
    let mut mv = Vec::new();
    for (i, k, m) in per_elem {
        idx.extend(i);
        kv.extend(k);
        mv.extend(m);
    }
    (idx, kv, mv)
}

/// K and M over the free DOFs: their shared pattern and the values of each.
struct Assembled {
    pattern: SymbolicSparseColMat<usize>,
    k: Vec<f64>,
    m: Vec<f64>,
}

/// Sparse assembly of K and M over the free DOFs (duplicate entries summed
/// by faer in argsort order).
fn assemble(mesh: &Mesh, free: &[usize], nfree: usize) -> Result<Assembled, StructureError> {
    let maps = element_maps(mesh, free);
    let (ke, me) = flat_element_matrices(&mesh.element);
    let edofs = mesh.nodes_per_element * mesh.dofs_per_node;
    let (idx, kv, mv) = element_entries(&maps, &ke, &me, edofs);
    let (pattern, argsort) = SymbolicSparseColMat::try_new_from_indices(nfree, nfree, &idx)
        .map_err(|e| StructureError::Numerical(format!("sparse pattern: {e:?}")))?;
    let kmat = SparseColMat::new_from_argsort(pattern.clone(), &argsort, &kv)
        .map_err(|e| StructureError::Numerical(format!("assembly of K: {e:?}")))?;
    let mmat = SparseColMat::new_from_argsort(pattern.clone(), &argsort, &mv)
        .map_err(|e| StructureError::Numerical(format!("assembly of M: {e:?}")))?;
    Ok(Assembled {
        pattern,
        k: kmat.val().to_vec(),
        m: mmat.val().to_vec(),
    })
}

impl Model {
    /// Build from a validated section (call [`StructureSection::validate`] first).
    pub fn new(s: &StructureSection, frame: Frame) -> Result<Self, StructureError> {
        let section = Section::from_scene(s);
        let (nu, nv, a, b) = mesh_extent(s)?;
        let da = a / nu as f64;
        let db = if nv > 0 { b / nv as f64 } else { 0.0 };
        let mesh = match s.kind {
            StructureKind::Plate => plate_mesh(s, frame, [nu, nv], [da, db], &section),
            StructureKind::Beam => beam_mesh(frame, nu, da, &section),
        };
        let dpn = mesh.dofs_per_node;
        let fixed = fixed_dofs(s, nu, nv, dpn);
        let (free, nfree) = number_free(&fixed)?;
        let Assembled { pattern, k, m } = assemble(&mesh, &free, nfree)?;
        let Mesh {
            nodes,
            elements,
            element,
            ..
        } = mesh;
        let mut model = Model {
            kind: s.kind,
            frame,
            section,
            nu,
            nv,
            da,
            db,
            size: [a, b],
            dofs_per_node: dpn,
            free,
            nfree,
            element,
            elements,
            nodes,
            pattern,
            k,
            m,
            loads: Vec::new(),
        };
        model.loads = model.resolve_loads(s)?;
        Ok(model)
    }

    /// The scene's loads as vectors over the free DOFs, in scene order; a
    /// point load without a position is an input error.
    fn resolve_loads(&self, s: &StructureSection) -> Result<Vec<ResolvedLoad>, StructureError> {
        let mut loads = Vec::with_capacity(s.load.len());
        for (i, l) in s.load.iter().enumerate() {
            let vector = match l.kind {
                LoadKind::Pressure => self.pressure_vector(l.value),
                LoadKind::Point => self.point_vector(load_point(l, i)?, l.value),
            };
            loads.push(ResolvedLoad {
                vector,
                time: l.time,
            });
        }
        Ok(loads)
    }

    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Total DOFs before constraints.
    pub fn n_dofs(&self) -> usize {
        self.free.len()
    }

    /// Structure normal (plate: u × v; beam: u turned +90° about z).
    pub fn normal(&self) -> [f64; 3] {
        self.frame.n
    }

    /// K as a faer matrix (a copy).
    pub fn k_matrix(&self) -> SparseColMat<usize, f64> {
        SparseColMat::new(self.pattern.clone(), self.k.clone())
    }

    /// M as a faer matrix (a copy).
    pub fn m_matrix(&self) -> SparseColMat<usize, f64> {
        SparseColMat::new(self.pattern.clone(), self.m.clone())
    }

    pub fn k_mul(&self, x: &[f64], y: &mut [f64]) {
        sym_matvec(&self.pattern, &self.k, x, y);
    }

    pub fn m_mul(&self, x: &[f64], y: &mut [f64]) {
        sym_matvec(&self.pattern, &self.m, x, y);
    }

    /// ½ xᵀ K x.
    pub fn strain_energy(&self, y: &[f64]) -> f64 {
        let mut t = vec![0.0; self.nfree];
        self.k_mul(y, &mut t);
        0.5 * dot(y, &t)
    }

    /// ½ vᵀ M v.
    pub fn kinetic_energy(&self, v: &[f64]) -> f64 {
        let mut t = vec![0.0; self.nfree];
        self.m_mul(v, &mut t);
        0.5 * dot(v, &t)
    }

    /// Consistent load vector of a uniform pressure `p` (Pa; beam: p·width N/m).
    pub fn pressure_vector(&self, p: f64) -> Vec<f64> {
        let mut f = vec![0.0; self.nfree];
        let dpn = self.dofs_per_node;
        for e in &self.elements {
            match &self.element {
                ElementMatrices::Plate(pe) => {
                    for (ln, &n) in e.iter().enumerate() {
                        for d in 0..dpn {
                            let g = self.free[dpn * n + d];
                            if g != usize::MAX {
                                f[g] += p * pe.f_unit[dpn * ln + d];
                            }
                        }
                    }
                }
                ElementMatrices::Beam(be) => {
                    for (ln, &n) in e[..2].iter().enumerate() {
                        for d in 0..2 {
                            let g = self.free[dpn * n + d];
                            if g != usize::MAX {
                                f[g] += p * self.section.width * be.f_unit[2 * ln + d];
                            }
                        }
                    }
                }
            }
        }
        f
    }

    /// Element containing local (s, t) and the element coordinates (ξ, η).
    pub(crate) fn locate(&self, s: f64, t: f64) -> (usize, f64, f64) {
        let fi = (s / self.da).clamp(0.0, self.nu as f64);
        let i = (fi.floor() as usize).min(self.nu - 1);
        let xi = (fi - i as f64).clamp(0.0, 1.0);
        if self.kind == StructureKind::Beam {
            return (i, xi, 0.0);
        }
        let fj = (t / self.db).clamp(0.0, self.nv as f64);
        let j = (fj.floor() as usize).min(self.nv - 1);
        let eta = (fj - j as f64).clamp(0.0, 1.0);
        (i + j * self.nu, xi, eta)
    }

    /// Consistent load vector of a force `f` along the normal at scene point `p`
    /// (projected onto the structure).
    pub fn point_vector(&self, p: [f64; 3], f: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.nfree];
        self.add_point(&mut out, p, f);
        out
    }

    fn add_point(&self, out: &mut [f64], p: [f64; 3], f: f64) {
        let l = self.frame.local(p);
        let (e, xi, eta) = self.locate(l[0], l[1]);
        let dpn = self.dofs_per_node;
        let nodes = self.elements[e];
        match &self.element {
            ElementMatrices::Plate(pe) => {
                let sh = pe.shape(xi, eta);
                for (ln, &n) in nodes.iter().enumerate() {
                    for d in 0..dpn {
                        let g = self.free[dpn * n + d];
                        if g != usize::MAX {
                            out[g] += f * sh.n[dpn * ln + d];
                        }
                    }
                }
            }
            ElementMatrices::Beam(_) => {
                let h = hermite(xi, self.da);
                for (ln, &n) in nodes[..2].iter().enumerate() {
                    for d in 0..2 {
                        let g = self.free[dpn * n + d];
                        if g != usize::MAX {
                            out[g] += f * h.n[2 * ln + d];
                        }
                    }
                }
            }
        }
    }

    /// Add nodal forces given as 3-vectors per node (scene coordinates, N),
    /// projected onto the normal, to the w DOFs of `out`.
    pub fn add_nodal_forces(&self, forces: &[f64], out: &mut [f64]) -> Result<(), StructureError> {
        let n = self.n_nodes();
        if forces.len() != 3 * n {
            return Err(StructureError::Input(format!(
                "force field has {} values; expected 3 per node for {n} nodes",
                forces.len()
            )));
        }
        let nrm = self.frame.n;
        for i in 0..n {
            let fv = &forces[3 * i..3 * i + 3];
            if !fv.iter().all(|x| x.is_finite()) {
                return Err(StructureError::Numerical(format!(
                    "force at node {i} is not finite"
                )));
            }
            let g = self.free[self.dofs_per_node * i];
            if g != usize::MAX {
                out[g] += fv[0] * nrm[0] + fv[1] * nrm[1] + fv[2] * nrm[2];
            }
        }
        Ok(())
    }

    /// The external load vector of the scene loads at time `t`, written to `out`.
    pub fn scene_loads(&self, t: f64, out: &mut [f64]) {
        out.iter_mut().for_each(|x| *x = 0.0);
        for l in &self.loads {
            let g = l.time.at(t);
            if g != 0.0 {
                out.iter_mut().zip(&l.vector).for_each(|(o, v)| *o += g * v);
            }
        }
    }

    /// Global DOF values (constrained DOFs = 0) from a free vector.
    pub fn expand(&self, y: &[f64]) -> Vec<f64> {
        self.free
            .iter()
            .map(|&g| if g == usize::MAX { 0.0 } else { y[g] })
            .collect()
    }

    /// Element DOF values from the free vector.
    fn element_dofs(&self, e: usize, y: &[f64]) -> [f64; 16] {
        let mut q = [0.0; 16];
        let dpn = self.dofs_per_node;
        let npe = if self.kind == StructureKind::Plate {
            4
        } else {
            2
        };
        for (ln, &n) in self.elements[e][..npe].iter().enumerate() {
            for d in 0..dpn {
                let g = self.free[dpn * n + d];
                if g != usize::MAX {
                    q[dpn * ln + d] = y[g];
                }
            }
        }
        q
    }

    fn eval_element(&self, e: usize, xi: f64, eta: f64, y: &[f64]) -> PointResult {
        let q = self.element_dofs(e, y);
        let sec = &self.section;
        match &self.element {
            ElementMatrices::Plate(pe) => {
                let sh = pe.shape(xi, eta);
                let (mut w, mut wxx, mut wyy, mut wxy) = (0.0, 0.0, 0.0, 0.0);
                for (d, qd) in q.iter().enumerate().take(pe.ndof) {
                    w += sh.n[d] * qd;
                    wxx += sh.xx[d] * qd;
                    wyy += sh.yy[d] * qd;
                    wxy += sh.xy[d] * qd;
                }
                let dd = sec.rigidity;
                let nu = sec.poisson_ratio;
                let mx = -dd * (wxx + nu * wyy);
                let my = -dd * (wyy + nu * wxx);
                let mxy = -dd * (1.0 - nu) * wxy;
                let c = 6.0 / (sec.thickness * sec.thickness);
                let (sx, sy, txy) = (c * mx, c * my, c * mxy);
                let vm = (sx * sx - sx * sy + sy * sy + 3.0 * txy * txy)
                    .max(0.0)
                    .sqrt();
                PointResult {
                    w,
                    moments: [mx, my, mxy],
                    von_mises: vm,
                }
            }
            ElementMatrices::Beam(_) => {
                let h = hermite(xi, self.da);
                let (mut w, mut wxx) = (0.0, 0.0);
                for (d, qd) in q.iter().enumerate().take(4) {
                    w += h.n[d] * qd;
                    wxx += h.d2[d] * qd;
                }
                let m = -sec.rigidity * wxx;
                let sigma = 6.0 * m / (sec.width * sec.thickness * sec.thickness);
                PointResult {
                    w,
                    moments: [m, 0.0, 0.0],
                    von_mises: sigma.abs(),
                }
            }
        }
    }

    /// Deflection, moments and von Mises stress at scene point `p`.
    pub fn eval_at(&self, p: [f64; 3], y: &[f64]) -> PointResult {
        let l = self.frame.local(p);
        let (e, xi, eta) = self.locate(l[0], l[1]);
        self.eval_element(e, xi, eta, y)
    }

    /// Per-node results: deflection, bending moments and von Mises stress,
    /// each the average of the adjacent elements' values at that corner.
    pub fn nodal_results(&self, y: &[f64]) -> Vec<PointResult> {
        let mut sum = vec![PointResult::default(); self.n_nodes()];
        let mut cnt = vec![0u32; self.n_nodes()];
        let mut add = |n: usize, r: PointResult| {
            let s = &mut sum[n];
            s.w += r.w;
            for k in 0..3 {
                s.moments[k] += r.moments[k];
            }
            s.von_mises += r.von_mises;
            cnt[n] += 1;
        };
        for (e, nodes) in self.elements.iter().enumerate() {
            match self.kind {
                StructureKind::Plate => {
                    for (ln, &(i, j)) in CORNERS.iter().enumerate() {
                        add(nodes[ln], self.eval_element(e, i as f64, j as f64, y));
                    }
                }
                StructureKind::Beam => {
                    for (ln, &n) in nodes[..2].iter().enumerate() {
                        add(n, self.eval_element(e, ln as f64, 0.0, y));
                    }
                }
            }
        }
        sum.into_iter()
            .zip(&cnt)
            .map(|(s, &c)| {
                let f = if c > 0 { 1.0 / c as f64 } else { 0.0 };
                PointResult {
                    w: s.w * f,
                    moments: [s.moments[0] * f, s.moments[1] * f, s.moments[2] * f],
                    von_mises: s.von_mises * f,
                }
            })
            .collect()
    }

    /// Per-node von Mises stress (average of the adjacent elements' corner values).
    pub fn nodal_von_mises(&self, y: &[f64]) -> Vec<f64> {
        self.nodal_results(y).iter().map(|r| r.von_mises).collect()
    }

    /// Nodal normal deflection (the w DOF; 0 where constrained).
    pub fn nodal_w(&self, y: &[f64]) -> Vec<f64> {
        (0..self.n_nodes())
            .map(|n| {
                let g = self.free[self.dofs_per_node * n];
                if g == usize::MAX {
                    0.0
                } else {
                    y[g]
                }
            })
            .collect()
    }

    /// Nodal w as 3-vectors along the normal, flattened (3 per node).
    pub fn nodal_vectors(&self, y: &[f64]) -> Vec<f64> {
        let n = self.frame.n;
        self.nodal_w(y)
            .into_iter()
            .flat_map(|w| [w * n[0], w * n[1], w * n[2]])
            .collect()
    }

    /// Tributary area of each node (plate: m²; beam: length × width, m²).
    pub fn tributary_areas(&self) -> Vec<f64> {
        match self.kind {
            StructureKind::Plate => {
                let mut a = vec![0.0; self.n_nodes()];
                let q = 0.25 * self.da * self.db;
                for e in &self.elements {
                    for &n in e {
                        a[n] += q;
                    }
                }
                a
            }
            StructureKind::Beam => {
                let mut a = vec![0.0; self.n_nodes()];
                let q = 0.5 * self.da * self.section.width;
                for e in &self.elements {
                    a[e[0]] += q;
                    a[e[1]] += q;
                }
                a
            }
        }
    }

    /// Fill-reducing ordering of the free DOFs of a plate: `levels` levels
    /// of nested dissection of the node grid (each region is cut in two by
    /// a line of nodes across its longer side; the separators are numbered
    /// after the two halves), then approximate minimum degree (faer's AMD)
    /// inside each of the remaining regions. With `levels` = 0 this is AMD
    /// on the whole plate. The top cut makes the two halves independent
    /// subtrees of the elimination tree (two-thread triangular solves).
    /// Returns (forward, inverse) with `forward[new] = old`; None for a beam
    /// (its banded matrix needs no reordering) or if AMD fails.
    pub fn dissection_order(&self, levels: usize) -> Option<(Vec<usize>, Vec<usize>)> {
        if self.kind != StructureKind::Plate {
            return None;
        }
        enum Block {
            Region(Vec<usize>),
            Separator(Vec<usize>),
        }
        fn cut(r: [usize; 4], level: usize, stride: usize, out: &mut Vec<Block>) {
            let [i0, i1, j0, j1] = r;
            let (w, h) = (i1.saturating_sub(i0), j1.saturating_sub(j0));
            if w == 0 || h == 0 {
                return;
            }
            let all = |i0: usize, i1: usize, j0: usize, j1: usize| {
                (j0..j1)
                    .flat_map(|j| (i0..i1).map(move |i| i + j * stride))
                    .collect::<Vec<_>>()
            };
            if level == 0 || w.max(h) < 3 {
                out.push(Block::Region(all(i0, i1, j0, j1)));
            } else if w >= h {
                let mid = i0 + w / 2;
                cut([i0, mid, j0, j1], level - 1, stride, out);
                cut([mid + 1, i1, j0, j1], level - 1, stride, out);
                out.push(Block::Separator(all(mid, mid + 1, j0, j1)));
            } else {
                let mid = j0 + h / 2;
                cut([i0, i1, j0, mid], level - 1, stride, out);
                cut([i0, i1, mid + 1, j1], level - 1, stride, out);
                out.push(Block::Separator(all(i0, i1, mid, mid + 1)));
            }
        }
        let stride = self.nu + 1;
        let mut blocks = Vec::new();
        cut(
            [0, self.nu + 1, 0, self.nv + 1],
            levels,
            stride,
            &mut blocks,
        );
        let dpn = self.dofs_per_node;
        let free_of = |nodes: &[usize]| -> Vec<usize> {
            let mut d: Vec<usize> = nodes
                .iter()
                .flat_map(|&n| (0..dpn).map(move |k| dpn * n + k))
                .filter_map(|g| self.free.get(g).copied())
                .filter(|&f| f != usize::MAX)
                .collect();
            d.sort_unstable();
            d
        };
        let cp = self.pattern.col_ptr();
        let ri = self.pattern.row_idx();
        let mut local = vec![usize::MAX; self.nfree];
        let mut fwd = Vec::with_capacity(self.nfree);
        for b in &blocks {
            match b {
                Block::Separator(nodes) => fwd.extend(free_of(nodes)),
                Block::Region(nodes) => {
                    let dofs = free_of(nodes);
                    let n = dofs.len();
                    if n == 0 {
                        continue;
                    }
                    for (l, &g) in dofs.iter().enumerate() {
                        local[g] = l;
                    }
                    let mut col_ptr = Vec::with_capacity(n + 1);
                    let mut rows = Vec::new();
                    col_ptr.push(0usize);
                    for &g in &dofs {
                        rows.extend(ri[cp[g]..cp[g + 1]].iter().filter_map(|&r| {
                            let l = local[r];
                            (l != usize::MAX).then_some(l)
                        }));
                        col_ptr.push(rows.len());
                    }
                    for &g in &dofs {
                        local[g] = usize::MAX;
                    }
                    let sub = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, rows);
                    let mut perm = vec![0usize; n];
                    let mut perm_inv = vec![0usize; n];
                    let mut mem = MemBuffer::new(amd::order_maybe_unsorted_scratch::<usize>(
                        n,
                        sub.compute_nnz(),
                    ));
                    amd::order_maybe_unsorted(
                        &mut perm,
                        &mut perm_inv,
                        sub.as_ref(),
                        amd::Control::default(),
                        MemStack::new(&mut mem),
                    )
                    .ok()?;
                    fwd.extend(perm.iter().map(|&l| dofs[l]));
                }
            }
        }
        if fwd.len() != self.nfree {
            return None;
        }
        let mut inv = vec![usize::MAX; self.nfree];
        for (new, &old) in fwd.iter().enumerate() {
            if inv[old] != usize::MAX {
                return None;
            }
            inv[old] = new;
        }
        Some((fwd, inv))
    }

    /// The surface elements the fluid sees, as node indices: a plate's
    /// quadrilaterals (4 nodes round each), a beam's segments (2 nodes).
    pub fn surface_elements(&self) -> Vec<Vec<usize>> {
        let n = match self.kind {
            StructureKind::Plate => 4,
            StructureKind::Beam => 2,
        };
        self.elements.iter().map(|e| e[..n].to_vec()).collect()
    }

    /// Element quads (plate) as node indices; empty for a beam.
    pub fn quads(&self) -> Vec<[usize; 4]> {
        match self.kind {
            StructureKind::Plate => self.elements.clone(),
            StructureKind::Beam => Vec::new(),
        }
    }
}

/// The position of point load `l` (index `i`) as a 3-vector (z = 0 in 2D);
/// a point load without one is an input error.
pub(crate) fn load_point(
    l: &crate::config::LoadSpec,
    i: usize,
) -> Result<[f64; 3], StructureError> {
    let p = l
        .position
        .as_ref()
        .ok_or_else(|| StructureError::Input(format!("structure.load[{i}].position is missing")))?;
    Ok([
        p.first().copied().unwrap_or(0.0),
        p.get(1).copied().unwrap_or(0.0),
        p.get(2).copied().unwrap_or(0.0),
    ])
}

//! Element matrices (paper §2.2: "rectangular thin-plate element, which has
//! four nodes within an element").
//!
//! - Plate: the conforming Bogner–Fox–Schmit (BFS) rectangle, 16 DOF
//!   (w, w_x, w_y, w_xy per node), shape functions the tensor product of
//!   1D Hermite cubics. Kirchhoff bending energy
//!   U = ½ ∫ κᵀ D κ dA, κ = (w_xx, w_yy, 2 w_xy), consistent mass ρh ∫ N Nᵀ dA.
//!   Both integrands are polynomials of degree ≤ 6 in each direction, so the
//!   4×4 Gauss rule used here is exact.
//! - Beam: Euler–Bernoulli Hermite cubic, 2 DOF (w, w') per node, closed form.
//!
//! Local node order of a plate element: (0,0), (1,0), (1,1), (0,1) in the
//! element's (ξ, η) ∈ [0,1]², i.e. counter-clockwise.

/// Gauss–Legendre points and weights on [0, 1], 4 points.
pub const GAUSS4: [(f64, f64); 4] = {
    // ±0.8611363115940526, ±0.3399810435848563 on [-1,1]; weights 0.3478548451374538, 0.6521451548625461
    [
        (
            0.5 * (1.0 - 0.861_136_311_594_052_6),
            0.5 * 0.347_854_845_137_453_8,
        ),
        (
            0.5 * (1.0 - 0.339_981_043_584_856_3),
            0.5 * 0.652_145_154_862_546_1,
        ),
        (
            0.5 * (1.0 + 0.339_981_043_584_856_3),
            0.5 * 0.652_145_154_862_546_1,
        ),
        (
            0.5 * (1.0 + 0.861_136_311_594_052_6),
            0.5 * 0.347_854_845_137_453_8,
        ),
    ]
};

/// 1D Hermite cubics on an element of length `l`, at ξ ∈ [0,1]: values,
/// first and second derivatives with respect to x = l ξ, for the DOFs
/// (w₀, w₀', w₁, w₁').
#[derive(Clone, Copy, Debug)]
pub struct Hermite {
    pub n: [f64; 4],
    pub d1: [f64; 4],
    pub d2: [f64; 4],
}

pub fn hermite(xi: f64, l: f64) -> Hermite {
    let x2 = xi * xi;
    let x3 = x2 * xi;
    Hermite {
        n: [
            1.0 - 3.0 * x2 + 2.0 * x3,
            l * (xi - 2.0 * x2 + x3),
            3.0 * x2 - 2.0 * x3,
            l * (-x2 + x3),
        ],
        d1: [
            (-6.0 * xi + 6.0 * x2) / l,
            1.0 - 4.0 * xi + 3.0 * x2,
            (6.0 * xi - 6.0 * x2) / l,
            -2.0 * xi + 3.0 * x2,
        ],
        d2: [
            (-6.0 + 12.0 * xi) / (l * l),
            (-4.0 + 6.0 * xi) / l,
            (6.0 - 12.0 * xi) / (l * l),
            (-2.0 + 6.0 * xi) / l,
        ],
    }
}

/// Local node corners (i, j) in the order of the element's nodes.
pub const CORNERS: [(usize, usize); 4] = [(0, 0), (1, 0), (1, 1), (0, 1)];

/// BFS shape functions at (ξ, η) of an `a`×`b` element: value N, and the
/// curvature rows N_xx, N_yy, N_xy (16 entries each, DOF order
/// node-major: w, w_x, w_y, w_xy).
#[derive(Clone, Copy, Debug)]
pub struct PlateShape {
    pub n: [f64; 16],
    pub xx: [f64; 16],
    pub yy: [f64; 16],
    pub xy: [f64; 16],
}

pub fn plate_shape(xi: f64, eta: f64, a: f64, b: f64) -> PlateShape {
    let hx = hermite(xi, a);
    let hy = hermite(eta, b);
    let mut s = PlateShape {
        n: [0.0; 16],
        xx: [0.0; 16],
        yy: [0.0; 16],
        xy: [0.0; 16],
    };
    for (node, &(i, j)) in CORNERS.iter().enumerate() {
        // 1D indices: value 2i, derivative 2i+1.
        let pairs = [
            (2 * i, 2 * j),         // w
            (2 * i + 1, 2 * j),     // w_x
            (2 * i, 2 * j + 1),     // w_y
            (2 * i + 1, 2 * j + 1), // w_xy
        ];
        for (k, &(p, q)) in pairs.iter().enumerate() {
            let d = 4 * node + k;
            s.n[d] = hx.n[p] * hy.n[q];
            s.xx[d] = hx.d2[p] * hy.n[q];
            s.yy[d] = hx.n[p] * hy.d2[q];
            s.xy[d] = hx.d1[p] * hy.d1[q];
        }
    }
    s
}

/// Which plate rectangle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlateElementKind {
    /// Bogner–Fox–Schmit: conforming, 16 DOF (w, w_x, w_y, w_xy per node).
    #[default]
    Bfs,
    /// Adini–Clough–Melosh: non-conforming, 12 DOF (w, w_x, w_y per node).
    Acm,
}

impl PlateElementKind {
    pub fn dofs_per_node(self) -> usize {
        match self {
            PlateElementKind::Bfs => 4,
            PlateElementKind::Acm => 3,
        }
    }
}

/// Exponents (p, q) of the 12 ACM monomials ξ^p η^q.
const ACM_EXP: [(i32, i32); 12] = [
    (0, 0),
    (1, 0),
    (0, 1),
    (2, 0),
    (1, 1),
    (0, 2),
    (3, 0),
    (2, 1),
    (1, 2),
    (0, 3),
    (3, 1),
    (1, 3),
];

fn pw(x: f64, p: i32) -> f64 {
    if p < 0 {
        0.0
    } else {
        x.powi(p)
    }
}

/// Inverse of a dense n×n row-major matrix (Gauss–Jordan, partial pivoting).
fn invert(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut m = a.to_vec();
    let mut inv = vec![0.0; n * n];
    for i in 0..n {
        inv[i * n + i] = 1.0;
    }
    for c in 0..n {
        let piv = (c..n).max_by(|&x, &y| m[x * n + c].abs().total_cmp(&m[y * n + c].abs()))?;
        if m[piv * n + c].abs() < 1e-300 {
            return None;
        }
        for k in 0..n {
            m.swap(c * n + k, piv * n + k);
            inv.swap(c * n + k, piv * n + k);
        }
        let d = m[c * n + c];
        for k in 0..n {
            m[c * n + k] /= d;
            inv[c * n + k] /= d;
        }
        for r in 0..n {
            if r != c {
                let f = m[r * n + c];
                if f != 0.0 {
                    for k in 0..n {
                        m[r * n + k] -= f * m[c * n + k];
                        inv[r * n + k] -= f * inv[c * n + k];
                    }
                }
            }
        }
    }
    Some(inv)
}

/// Element matrices of a plate rectangle (row-major, `ndof`×`ndof`).
#[derive(Clone, Debug)]
pub struct PlateElement {
    pub kind: PlateElementKind,
    pub ndof: usize,
    pub a: f64,
    pub b: f64,
    pub k: Vec<f64>,
    pub m: Vec<f64>,
    /// ∫ N dA: consistent load vector of a unit uniform pressure.
    pub f_unit: Vec<f64>,
    /// ACM: inverse of the DOF-to-coefficient matrix (empty for BFS).
    cinv: Vec<f64>,
}

impl PlateElement {
    /// Shape functions at (ξ, η), DOF index `dofs_per_node · node + k`.
    pub fn shape(&self, xi: f64, eta: f64) -> PlateShape {
        match self.kind {
            PlateElementKind::Bfs => plate_shape(xi, eta, self.a, self.b),
            PlateElementKind::Acm => {
                let (a, b) = (self.a, self.b);
                let mut s = PlateShape {
                    n: [0.0; 16],
                    xx: [0.0; 16],
                    yy: [0.0; 16],
                    xy: [0.0; 16],
                };
                for (k, &(p, q)) in ACM_EXP.iter().enumerate() {
                    let (pf, qf) = (p as f64, q as f64);
                    let m = pw(xi, p) * pw(eta, q);
                    let mxx = pf * (pf - 1.0) * pw(xi, p - 2) * pw(eta, q) / (a * a);
                    let myy = qf * (qf - 1.0) * pw(xi, p) * pw(eta, q - 2) / (b * b);
                    let mxy = pf * qf * pw(xi, p - 1) * pw(eta, q - 1) / (a * b);
                    for d in 0..12 {
                        let c = self.cinv[k * 12 + d];
                        s.n[d] += m * c;
                        s.xx[d] += mxx * c;
                        s.yy[d] += myy * c;
                        s.xy[d] += mxy * c;
                    }
                }
                s
            }
        }
    }
}

/// Element matrices for an `a`×`b` rectangle with flexural rigidity `d`,
/// Poisson's ratio `nu` and mass per area `rho_h` (BFS).
pub fn plate_element(a: f64, b: f64, d: f64, nu: f64, rho_h: f64) -> PlateElement {
    plate_element_of(PlateElementKind::Bfs, a, b, d, nu, rho_h)
}

/// Element matrices of the chosen kind. The ACM stiffness integrand has
/// degree ≤ 4 and its mass integrand degree ≤ 8 in each direction: the 4×4
/// Gauss rule is exact for the stiffness and for all but the highest mass
/// terms (degree 8 in one variable: error O(h⁸)·ρh, far below discretization error).
pub fn plate_element_of(
    kind: PlateElementKind,
    a: f64,
    b: f64,
    d: f64,
    nu: f64,
    rho_h: f64,
) -> PlateElement {
    let ndof = 4 * kind.dofs_per_node();
    let cinv = match kind {
        PlateElementKind::Bfs => Vec::new(),
        PlateElementKind::Acm => {
            let mut c = vec![0.0; 144];
            for (node, &(i, j)) in CORNERS.iter().enumerate() {
                let (x, y) = (i as f64, j as f64);
                for (k, &(p, q)) in ACM_EXP.iter().enumerate() {
                    let (pf, qf) = (p as f64, q as f64);
                    c[(3 * node) * 12 + k] = pw(x, p) * pw(y, q);
                    c[(3 * node + 1) * 12 + k] = pf * pw(x, p - 1) * pw(y, q) / a;
                    c[(3 * node + 2) * 12 + k] = qf * pw(x, p) * pw(y, q - 1) / b;
                }
            }
            // The ACM interpolation matrix is non-singular for any a, b > 0.
            invert(&c, 12).unwrap_or_default()
        }
    };
    let mut e = PlateElement {
        kind,
        ndof,
        a,
        b,
        k: vec![0.0; ndof * ndof],
        m: vec![0.0; ndof * ndof],
        f_unit: vec![0.0; ndof],
        cinv,
    };
    for &(xi, wx) in &GAUSS4 {
        for &(eta, wy) in &GAUSS4 {
            let w = wx * wy * a * b;
            let s = e.shape(xi, eta);
            for r in 0..ndof {
                e.f_unit[r] += w * s.n[r];
                for c in 0..ndof {
                    let bend = s.xx[r] * s.xx[c]
                        + s.yy[r] * s.yy[c]
                        + nu * (s.xx[r] * s.yy[c] + s.yy[r] * s.xx[c])
                        + 2.0 * (1.0 - nu) * s.xy[r] * s.xy[c];
                    e.k[r * ndof + c] += w * d * bend;
                    e.m[r * ndof + c] += w * rho_h * s.n[r] * s.n[c];
                }
            }
        }
    }
    e
}

/// Euler–Bernoulli beam element of length `l`, bending stiffness `ei` and
/// mass per length `rho_a` (DOFs w₀, θ₀, w₁, θ₁).
#[derive(Clone, Debug)]
pub struct BeamElement {
    pub k: [[f64; 4]; 4],
    pub m: [[f64; 4]; 4],
    pub f_unit: [f64; 4],
}

pub fn beam_element(l: f64, ei: f64, rho_a: f64) -> BeamElement {
    let l2 = l * l;
    let c = ei / (l2 * l);
    let k = [
        [12.0 * c, 6.0 * l * c, -12.0 * c, 6.0 * l * c],
        [6.0 * l * c, 4.0 * l2 * c, -6.0 * l * c, 2.0 * l2 * c],
        [-12.0 * c, -6.0 * l * c, 12.0 * c, -6.0 * l * c],
        [6.0 * l * c, 2.0 * l2 * c, -6.0 * l * c, 4.0 * l2 * c],
    ];
    let s = rho_a * l / 420.0;
    let m = [
        [156.0 * s, 22.0 * l * s, 54.0 * s, -13.0 * l * s],
        [22.0 * l * s, 4.0 * l2 * s, 13.0 * l * s, -3.0 * l2 * s],
        [54.0 * s, 13.0 * l * s, 156.0 * s, -22.0 * l * s],
        [-13.0 * l * s, -3.0 * l2 * s, -22.0 * l * s, 4.0 * l2 * s],
    ];
    let f_unit = [l / 2.0, l2 / 12.0, l / 2.0, -l2 / 12.0];
    BeamElement { k, m, f_unit }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plate_shape_partition_of_unity_and_rigid_modes() {
        // w = 1 → all w DOFs 1; w = x → w DOF x_i, w_x DOF 1.
        let (a, b) = (0.7, 0.3);
        for &(xi, eta) in &[(0.1, 0.2), (0.5, 0.9), (0.77, 0.33)] {
            let s = plate_shape(xi, eta, a, b);
            let mut sum = 0.0;
            let mut lin = 0.0;
            for (node, &(i, _j)) in CORNERS.iter().enumerate() {
                sum += s.n[4 * node];
                lin += s.n[4 * node] * (i as f64 * a) + s.n[4 * node + 1];
            }
            assert!((sum - 1.0).abs() < 1e-14);
            assert!((lin - xi * a).abs() < 1e-14);
        }
        for kind in [PlateElementKind::Bfs, PlateElementKind::Acm] {
            // Rigid modes carry no strain energy.
            let e = plate_element_of(kind, a, b, 2.0, 0.3, 1.0);
            let dpn = kind.dofs_per_node();
            let nd = e.ndof;
            let mut q = vec![0.0; nd];
            for (node, &(i, j)) in CORNERS.iter().enumerate() {
                q[dpn * node] = 1.0 + 2.0 * i as f64 * a - 3.0 * j as f64 * b;
                q[dpn * node + 1] = 2.0;
                q[dpn * node + 2] = -3.0;
            }
            let mut kq = 0.0;
            for r in 0..nd {
                for c in 0..nd {
                    kq += q[r] * e.k[r * nd + c] * q[c];
                }
            }
            assert!(kq.abs() < 1e-10, "{kind:?}: {kq}");
            // Total mass: translational entries of M on a unit w field = ρh a b.
            let mut mass = 0.0;
            for r in (0..nd).step_by(dpn) {
                for c in (0..nd).step_by(dpn) {
                    mass += e.m[r * nd + c];
                }
            }
            assert!((mass - a * b).abs() < 1e-13, "{kind:?}: {mass}");
            // Interpolation: the shape functions reproduce their nodal DOFs.
            let s = e.shape(1.0, 1.0);
            assert!((s.n[2 * dpn] - 1.0).abs() < 1e-12);
        }
    }
}

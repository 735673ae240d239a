//! Particle interaction models, paper eqs. 2–4, as plain functions over a
//! particle set. The solver fuses these sums into its per-particle loops
//! (same formulas, same kernel); these are the reference forms used to
//! check the formulas on lattices.

use crate::kernel::{w, Reference};

fn diff(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Gradient eq. 2 at particle i, in the stabilized form Σ (φ_j − φ̂_i)
/// with `phat` = φ̂_i (pass −φ_i for eq. 2 as printed, φ_j + φ_i).
pub fn gradient(
    i: usize,
    pos: &[[f64; 3]],
    phi: &[f64],
    phat: f64,
    r: &Reference,
    dim: usize,
) -> [f64; 3] {
    let mut g = [0.0; 3];
    for j in 0..pos.len() {
        if j == i {
            continue;
        }
        let d = diff(&pos[j], &pos[i]);
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let wij = w(r2.sqrt(), r.re);
        if wij > 0.0 {
            for a in 0..3 {
                g[a] += (phi[j] - phat) / r2 * d[a] * wij;
            }
        }
    }
    g.map(|v| v * dim as f64 / r.n0)
}

/// Divergence eq. 3 at particle i.
pub fn divergence(i: usize, pos: &[[f64; 3]], u: &[[f64; 3]], r: &Reference, dim: usize) -> f64 {
    let mut s = 0.0;
    for j in 0..pos.len() {
        if j == i {
            continue;
        }
        let d = diff(&pos[j], &pos[i]);
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let wij = w(r2.sqrt(), r.re);
        if wij > 0.0 {
            let du = diff(&u[j], &u[i]);
            s += (du[0] * d[0] + du[1] * d[1] + du[2] * d[2]) / r2 * wij;
        }
    }
    s * dim as f64 / r.n0
}

/// Laplacian eq. 4 at particle i.
pub fn laplacian(i: usize, pos: &[[f64; 3]], phi: &[f64], r: &Reference, dim: usize) -> f64 {
    let mut s = 0.0;
    for j in 0..pos.len() {
        if j == i {
            continue;
        }
        let d = diff(&pos[j], &pos[i]);
        let wij = w((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(), r.re);
        s += (phi[j] - phi[i]) * wij;
    }
    s * 2.0 * dim as f64 / (r.n0 * r.lambda)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::reference;

    /// A (2m+1)^dim lattice of spacing l0 centred at the origin; index of the centre.
    fn lattice(dim: usize, m: i64, l0: f64) -> (Vec<[f64; 3]>, usize) {
        let mut p = Vec::new();
        let zr = if dim == 3 { -m..=m } else { 0..=0 };
        let mut c = 0;
        for k in zr {
            for j in -m..=m {
                for i in -m..=m {
                    if i == 0 && j == 0 && k == 0 {
                        c = p.len();
                    }
                    p.push([i as f64 * l0, j as f64 * l0, k as f64 * l0]);
                }
            }
        }
        (p, c)
    }

    #[test]
    fn laplacian_of_quadratics_is_exact_on_lattice() {
        for dim in [2, 3] {
            for re_l in [2.1, 3.1, 4.0] {
                let l0 = 0.02;
                let r = reference(dim, l0, re_l * l0);
                let (pos, c) = lattice(dim, 5, l0);
                // ∇²(x²) = 2, ∇²(x² + y² (+ z²)) = 2D, ∇²(x y) = 0, ∇²(linear) = 0.
                let f = |g: &dyn Fn(&[f64; 3]) -> f64| -> Vec<f64> { pos.iter().map(g).collect() };
                let x2 = f(&|p| (p[0] + 0.3) * (p[0] + 0.3));
                let r2 = f(&|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
                let xy = f(&|p| p[0] * p[1]);
                let lin = f(&|p| 3.0 * p[0] - 2.0 * p[1] + 0.5);
                assert!((laplacian(c, &pos, &x2, &r, dim) - 2.0).abs() < 1e-9);
                assert!((laplacian(c, &pos, &r2, &r, dim) - 2.0 * dim as f64).abs() < 1e-9);
                assert!(laplacian(c, &pos, &xy, &r, dim).abs() < 1e-9);
                assert!(laplacian(c, &pos, &lin, &r, dim).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn gradient_and_divergence_of_linear_fields_are_exact_on_lattice() {
        for dim in [2, 3] {
            let l0 = 0.05;
            let r = reference(dim, l0, 2.1 * l0);
            let (pos, c) = lattice(dim, 4, l0);
            // φ = a·x: eq. 2 with φ̂ = φ_i gives D/n0 Σ (a·d) d / r² W = a exactly
            // on a lattice (second moments are isotropic).
            let a = [2.0, -1.0, if dim == 3 { 0.5 } else { 0.0 }];
            let phi: Vec<f64> = pos
                .iter()
                .map(|p| a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + 7.0)
                .collect();
            let g = gradient(c, &pos, &phi, phi[c], &r, dim);
            for k in 0..3 {
                assert!((g[k] - a[k]).abs() < 1e-9, "dim {dim}: {g:?}");
            }
            // The min form: φ̂ = min over neighbours shifts by a constant; the
            // lattice sum of d / r² W is 0, so the gradient is unchanged.
            let g2 = gradient(c, &pos, &phi, phi[c] - 1.0, &r, dim);
            for k in 0..3 {
                assert!((g2[k] - a[k]).abs() < 1e-9);
            }
            // u = (x, 2y, 3z): ∇·u = 1 + 2 + 3 (3D) or 3 (2D).
            let u: Vec<[f64; 3]> = pos.iter().map(|p| [p[0], 2.0 * p[1], 3.0 * p[2]]).collect();
            let want = if dim == 3 { 6.0 } else { 3.0 };
            assert!((divergence(c, &pos, &u, &r, dim) - want).abs() < 1e-9);
        }
    }
}

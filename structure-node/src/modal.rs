//! Modal analysis: the lowest natural frequencies and mode shapes of
//! K φ = ω² M φ on the free DOFs.
//!
//! Subspace iteration (Bathe) with the sparse Cholesky factor of K:
//! X ← K⁻¹ M X, then Rayleigh–Ritz on span(X) (a small dense generalized
//! problem solved through a Cholesky reduction and faer's self-adjoint
//! eigensolver). Converged when the wanted eigenvalues change by less than
//! 1e-12 relative between iterations.

use crate::model::Model;
use crate::newmark::{analyze, factorize};
use crate::StructureError;
use faer::{Mat, Side};
use rayon::prelude::*;

/// Natural modes: ω (rad/s) ascending and M-normalised shapes over the free DOFs.
#[derive(Clone, Debug)]
pub struct Modes {
    pub omega: Vec<f64>,
    pub shapes: Vec<Vec<f64>>,
}

impl Modes {
    /// Frequencies in Hz.
    pub fn hz(&self) -> Vec<f64> {
        self.omega
            .iter()
            .map(|w| w / (2.0 * std::f64::consts::PI))
            .collect()
    }
}

/// Cholesky of a small dense SPD matrix (row-major n×n), lower factor.
fn dense_chol(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= l[j * n + k] * l[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / d;
        }
    }
    Some(l)
}

/// Solve the small generalized problem A z = λ B z (row-major p×p):
/// eigenvalues ascending and B-orthonormal vectors (column k in `z[k]`).
fn small_gen_eig(
    a: &[f64],
    b: &[f64],
    p: usize,
) -> Result<(Vec<f64>, Vec<Vec<f64>>), StructureError> {
    let l = dense_chol(b, p).ok_or_else(|| {
        StructureError::Numerical("Rayleigh–Ritz mass matrix is not positive definite".into())
    })?;
    // C = L⁻¹ A L⁻ᵀ: first W = L⁻¹ A (forward substitution on columns), then C = L⁻¹ Wᵀ.
    let fwd = |rhs: &mut [f64]| {
        for i in 0..p {
            let mut s = rhs[i];
            for k in 0..i {
                s -= l[i * p + k] * rhs[k];
            }
            rhs[i] = s / l[i * p + i];
        }
    };
    let mut w = vec![0.0; p * p]; // column-major columns of L⁻¹ A
    for j in 0..p {
        let mut col: Vec<f64> = (0..p).map(|i| a[i * p + j]).collect();
        fwd(&mut col);
        w[j * p..(j + 1) * p].copy_from_slice(&col);
    }
    // (L⁻¹ A)ᵀ = A L⁻ᵀ; C = L⁻¹ (A L⁻ᵀ). Row i of W (as stored: w[j*p+i] is (L⁻¹A)_{ij}).
    let mut c = Mat::<f64>::zeros(p, p);
    for i in 0..p {
        // column i of A L⁻ᵀ equals row i of L⁻¹ A, transposed
        let mut col: Vec<f64> = (0..p).map(|j| w[j * p + i]).collect();
        fwd(&mut col);
        for (r, v) in col.iter().enumerate() {
            c[(r, i)] = *v;
        }
    }
    // Symmetrize against rounding.
    for i in 0..p {
        for j in 0..i {
            let s = 0.5 * (c[(i, j)] + c[(j, i)]);
            c[(i, j)] = s;
            c[(j, i)] = s;
        }
    }
    let evd = c
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| StructureError::Numerical(format!("dense eigensolver: {e:?}")))?;
    let s = evd.S().column_vector();
    let u = evd.U();
    let mut order: Vec<usize> = (0..p).collect();
    order.sort_by(|&x, &y| s[x].total_cmp(&s[y]));
    let mut vals = Vec::with_capacity(p);
    let mut vecs = Vec::with_capacity(p);
    for &k in &order {
        vals.push(s[k]);
        // z = L⁻ᵀ u_k (back substitution)
        let mut z: Vec<f64> = (0..p).map(|i| u[(i, k)]).collect();
        for i in (0..p).rev() {
            let mut t = z[i];
            for r in i + 1..p {
                t -= l[r * p + i] * z[r];
            }
            z[i] = t / l[i * p + i];
        }
        vecs.push(z);
    }
    Ok((vals, vecs))
}

/// The lowest `count` modes.
pub fn lowest_modes(model: &Model, count: usize) -> Result<Modes, StructureError> {
    let n = model.nfree;
    if count == 0 {
        return Err(StructureError::Input(
            "mode count must be at least 1".into(),
        ));
    }
    if count > n {
        return Err(StructureError::Input(format!(
            "asked for {count} modes but the model has only {n} free DOFs"
        )));
    }
    let p = (2 * count).max(count + 8).min(n);
    let mut llt = factorize(&analyze(model)?, model, &model.k)?;
    // Start vectors: a deterministic pseudo-random basis (no mode is orthogonal to it).
    let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut x: Vec<Vec<f64>> = (0..p)
        .map(|_| {
            (0..n)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6_364_136_223_846_793_005)
                        .wrapping_add(1_442_695_040_888_963_407);
                    ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
                })
                .collect()
        })
        .collect();
    let mut prev: Vec<f64> = vec![f64::INFINITY; count];
    for _iter in 0..500 {
        // MX, Y = K⁻¹ MX
        let mx: Vec<Vec<f64>> = x
            .par_iter()
            .map(|xi| {
                let mut t = vec![0.0; n];
                model.m_mul(xi, &mut t);
                t
            })
            .collect();
        let mut ymat = Mat::<f64>::zeros(n, p);
        for (j, m) in mx.iter().enumerate() {
            for (i, v) in m.iter().enumerate() {
                ymat[(i, j)] = *v;
            }
        }
        llt.solve_mat(ymat.as_mut());
        let y: Vec<Vec<f64>> = (0..p)
            .map(|j| (0..n).map(|i| ymat[(i, j)]).collect())
            .collect();
        let my: Vec<Vec<f64>> = y
            .par_iter()
            .map(|yi| {
                let mut t = vec![0.0; n];
                model.m_mul(yi, &mut t);
                t
            })
            .collect();
        // Kr = Yᵀ K Y = Yᵀ M X, Mr = Yᵀ M Y.
        let mut kr = vec![0.0; p * p];
        let mut mr = vec![0.0; p * p];
        let d = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>();
        for i in 0..p {
            for j in 0..=i {
                let k = 0.5 * (d(&y[i], &mx[j]) + d(&y[j], &mx[i]));
                let m = 0.5 * (d(&y[i], &my[j]) + d(&y[j], &my[i]));
                kr[i * p + j] = k;
                kr[j * p + i] = k;
                mr[i * p + j] = m;
                mr[j * p + i] = m;
            }
        }
        let (vals, vecs) = small_gen_eig(&kr, &mr, p)?;
        x = vecs
            .par_iter()
            .map(|z| {
                let mut v = vec![0.0; n];
                for (k, &zk) in z.iter().enumerate() {
                    for (vi, yi) in v.iter_mut().zip(&y[k]) {
                        *vi += zk * yi;
                    }
                }
                v
            })
            .collect();
        let converged = (0..count).all(|k| (vals[k] - prev[k]).abs() <= 1e-12 * vals[k].abs());
        prev = vals[..count].to_vec();
        if converged {
            let omega = prev.iter().map(|l| l.max(0.0).sqrt()).collect();
            return Ok(Modes {
                omega,
                shapes: x.into_iter().take(count).collect(),
            });
        }
    }
    Err(StructureError::Numerical(
        "subspace iteration did not converge in 500 iterations".into(),
    ))
}

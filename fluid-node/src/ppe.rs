//! Sparse symmetric positive definite systems of the pressure Poisson
//! equation (paper eq. 6) and their preconditioned conjugate gradient.
//!
//! The matrix is stored as CSR in row chunks (one chunk per neighbour-list
//! chunk, so assembly needs no merge copy), off-diagonal entries only, with
//! the diagonal apart. Every reduction sums fixed-size blocks in parallel and
//! the block sums in order: results are bit-identical for any thread count.

use rayon::prelude::*;

/// Rows of one chunk: `row0 .. row0 + start.len() - 1`.
#[derive(Clone, Debug, Default)]
pub struct ChunkCsr {
    pub row0: usize,
    pub start: Vec<u32>,
    pub col: Vec<u32>,
    /// Off-diagonal values in single precision (8 bytes per entry with the
    /// column: the SpMV is memory bound). The diagonal is kept in f64.
    pub val: Vec<f32>,
}

/// A = diag + off-diagonal CSR.
#[derive(Clone, Debug, Default)]
pub struct Matrix {
    pub n: usize,
    pub chunks: Vec<ChunkCsr>,
    pub diag: Vec<f64>,
}

const BLOCK: usize = 4096;

impl Matrix {
    pub fn nnz(&self) -> usize {
        self.n + self.chunks.iter().map(|c| c.col.len()).sum::<usize>()
    }

    /// Split `y` into the chunks' row ranges.
    fn split<'a>(&self, mut y: &'a mut [f64]) -> Vec<&'a mut [f64]> {
        let mut out = Vec::with_capacity(self.chunks.len());
        for c in &self.chunks {
            let len = c.start.len().saturating_sub(1);
            let (a, b) = y.split_at_mut(len);
            out.push(a);
            y = b;
        }
        out
    }

    /// y = A x; returns Σ x_i y_i (deterministic: per chunk, then in order).
    pub fn spmv_dot(&self, x: &[f64], y: &mut [f64]) -> f64 {
        let parts = self.split(y);
        let partial: Vec<f64> = self
            .chunks
            .par_iter()
            .zip(parts.into_par_iter())
            .map(|(c, ys)| {
                let mut dot = 0.0;
                for (k, yk) in ys.iter_mut().enumerate() {
                    let r = c.row0 + k;
                    let (s, e) = (c.start[k] as usize, c.start[k + 1] as usize);
                    let mut acc = self.diag[r] * x[r];
                    for (&j, &v) in c.col[s..e].iter().zip(&c.val[s..e]) {
                        acc += v as f64 * x[j as usize];
                    }
                    *yk = acc;
                    dot += x[r] * acc;
                }
                dot
            })
            .collect();
        partial.iter().sum()
    }

    /// y = A x.
    pub fn spmv(&self, x: &[f64], y: &mut [f64]) {
        self.spmv_dot(x, y);
    }
}

/// Deterministic parallel dot product.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let partial: Vec<f64> = a
        .par_chunks(BLOCK)
        .zip(b.par_chunks(BLOCK))
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>())
        .collect();
    partial.iter().sum()
}

/// Work vectors of the CG (kept between solves to avoid allocation).
#[derive(Clone, Debug, Default)]
pub struct CgWork {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    inv_diag: Vec<f64>,
}

/// Outcome of a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CgResult {
    pub iterations: u32,
    /// |r| / |b| at exit.
    pub relative_residual: f64,
    pub converged: bool,
}

/// Jacobi-preconditioned CG for A x = b from the initial guess in `x`.
/// Stops when |r| ≤ tol |b|.
pub fn pcg_jacobi(
    a: &Matrix,
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max_iter: u32,
    w: &mut CgWork,
) -> CgResult {
    let n = a.n;
    let bnorm = dot(b, b).sqrt();
    if n == 0 || bnorm == 0.0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return CgResult {
            iterations: 0,
            relative_residual: 0.0,
            converged: true,
        };
    }
    for v in [&mut w.r, &mut w.z, &mut w.p, &mut w.q, &mut w.inv_diag] {
        v.resize(n, 0.0);
    }
    w.inv_diag
        .par_iter_mut()
        .zip(a.diag.par_iter())
        .for_each(|(m, &d)| *m = if d > 0.0 { 1.0 / d } else { 1.0 });
    // r = b − A x, z = M⁻¹ r, p = z.
    a.spmv(x, &mut w.q);
    let partial: Vec<(f64, f64)> =
        w.r.par_chunks_mut(BLOCK)
            .zip(w.z.par_chunks_mut(BLOCK))
            .zip(w.p.par_chunks_mut(BLOCK))
            .enumerate()
            .map(|(bi, ((r, z), p))| {
                let o = bi * BLOCK;
                let (mut rr, mut rz) = (0.0, 0.0);
                for k in 0..r.len() {
                    let i = o + k;
                    r[k] = b[i] - w.q[i];
                    z[k] = w.inv_diag[i] * r[k];
                    p[k] = z[k];
                    rr += r[k] * r[k];
                    rz += r[k] * z[k];
                }
                (rr, rz)
            })
            .collect();
    let (mut rr, mut rz) = partial
        .iter()
        .fold((0.0, 0.0), |acc, v| (acc.0 + v.0, acc.1 + v.1));
    let target = tol * bnorm;
    let mut it = 0;
    while rr.sqrt() > target && it < max_iter {
        let pq = a.spmv_dot(&w.p, &mut w.q);
        if pq.is_nan() || pq <= 0.0 {
            break;
        }
        let alpha = rz / pq;
        let p = &w.p;
        let q = &w.q;
        let inv = &w.inv_diag;
        let partial: Vec<(f64, f64)> = x
            .par_chunks_mut(BLOCK)
            .zip(w.r.par_chunks_mut(BLOCK))
            .zip(w.z.par_chunks_mut(BLOCK))
            .enumerate()
            .map(|(bi, ((xs, r), z))| {
                let o = bi * BLOCK;
                let (mut rr, mut rz) = (0.0, 0.0);
                for k in 0..r.len() {
                    let i = o + k;
                    xs[k] += alpha * p[i];
                    r[k] -= alpha * q[i];
                    z[k] = inv[i] * r[k];
                    rr += r[k] * r[k];
                    rz += r[k] * z[k];
                }
                (rr, rz)
            })
            .collect();
        let (rr_new, rz_new) = partial
            .iter()
            .fold((0.0, 0.0), |acc, v| (acc.0 + v.0, acc.1 + v.1));
        let beta = rz_new / rz;
        rr = rr_new;
        rz = rz_new;
        let z = &w.z;
        w.p.par_chunks_mut(BLOCK).enumerate().for_each(|(bi, p)| {
            let o = bi * BLOCK;
            for k in 0..p.len() {
                p[k] = z[o + k] + beta * p[k];
            }
        });
        it += 1;
    }
    let rel = rr.sqrt() / bnorm;
    CgResult {
        iterations: it,
        relative_residual: rel,
        converged: rel <= tol,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1D Dirichlet Laplacian tridiag(−1, 2, −1) split in chunks of 3 rows.
    fn lap1d(n: usize) -> Matrix {
        let mut m = Matrix {
            n,
            diag: vec![2.0; n],
            ..Default::default()
        };
        let mut r = 0;
        while r < n {
            let e = (r + 3).min(n);
            let mut c = ChunkCsr {
                row0: r,
                start: vec![0],
                ..Default::default()
            };
            for i in r..e {
                if i > 0 {
                    c.col.push(i as u32 - 1);
                    c.val.push(-1.0);
                }
                if i + 1 < n {
                    c.col.push(i as u32 + 1);
                    c.val.push(-1.0);
                }
                c.start.push(c.col.len() as u32);
            }
            m.chunks.push(c);
            r = e;
        }
        m
    }

    #[test]
    fn solves_poisson_1d() {
        let n = 50;
        let a = lap1d(n);
        // Exact solution x_i = i (i+1 … ) : choose x, compute b = A x.
        let xe: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.3).sin()).collect();
        let mut b = vec![0.0; n];
        a.spmv(&xe, &mut b);
        let mut x = vec![0.0; n];
        let mut w = CgWork::default();
        let r = pcg_jacobi(&a, &b, &mut x, 1e-12, 500, &mut w);
        assert!(r.converged, "{r:?}");
        // CG on an n×n SPD system converges in at most n steps in exact arithmetic.
        assert!(r.iterations <= n as u32 + 5);
        for i in 0..n {
            assert!((x[i] - xe[i]).abs() < 1e-9, "{i}: {} vs {}", x[i], xe[i]);
        }
        // Warm start from the solution: no iteration.
        let r2 = pcg_jacobi(&a, &b, &mut x, 1e-6, 500, &mut w);
        assert_eq!(r2.iterations, 0);
    }
}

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

/// Preconditioner of the CG.
pub use crate::config::Preconditioner;

/// IC(0) factor of one diagonal block (the rows of one matrix chunk, with the
/// entries whose column falls in the same rows): L strictly lower in CSR with
/// local column indices, and its diagonal.
#[derive(Clone, Debug, Default)]
struct BlockIc {
    row0: usize,
    start: Vec<u32>,
    col: Vec<u32>,
    val: Vec<f64>,
    diag: Vec<f64>,
    /// Scratch for the triangular solves.
    y: Vec<f64>,
}

impl BlockIc {
    /// Factorize the diagonal block of `c` (IC(0), no fill). Returns false
    /// on a non-positive pivot (the caller then uses Jacobi on this block).
    fn factor(&mut self, a: &Matrix, c: &ChunkCsr) -> bool {
        let n = c.start.len().saturating_sub(1);
        let (r0, r1) = (c.row0, c.row0 + n);
        self.row0 = r0;
        self.start.clear();
        self.col.clear();
        self.val.clear();
        self.diag.clear();
        self.start.push(0);
        let mut row: Vec<(u32, f64)> = Vec::new();
        for k in 0..n {
            row.clear();
            let (s, e) = (c.start[k] as usize, c.start[k + 1] as usize);
            for (&j, &v) in c.col[s..e].iter().zip(&c.val[s..e]) {
                let j = j as usize;
                if j >= r0 && j < r0 + k && j < r1 {
                    row.push(((j - r0) as u32, v as f64));
                }
            }
            row.sort_unstable_by_key(|e| e.0);
            // L_kj = (A_kj − Σ_{m<j} L_km L_jm) / L_jj, pattern of A.
            let base = self.col.len();
            for &(j, akj) in &row {
                let j = j as usize;
                let (js, je) = (self.start[j] as usize, self.start[j + 1] as usize);
                let mut sum = 0.0;
                // Merge row k (so far) with row j of L, both sorted.
                let (mut p, mut q) = (base, js);
                while p < self.col.len() && q < je {
                    match self.col[p].cmp(&self.col[q]) {
                        std::cmp::Ordering::Less => p += 1,
                        std::cmp::Ordering::Greater => q += 1,
                        std::cmp::Ordering::Equal => {
                            sum += self.val[p] * self.val[q];
                            p += 1;
                            q += 1;
                        }
                    }
                }
                self.col.push(j as u32);
                self.val.push((akj - sum) / self.diag[j]);
            }
            let sq: f64 = self.val[base..].iter().map(|v| v * v).sum();
            let d = a.diag[r0 + k] - sq;
            if d.is_nan() || d <= 0.0 {
                return false;
            }
            self.diag.push(d.sqrt());
            self.start.push(self.col.len() as u32);
        }
        true
    }

    /// z = (L Lᵀ)⁻¹ r on this block's rows; returns Σ r z.
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        let n = self.diag.len();
        self.y.resize(n, 0.0);
        let y = &mut self.y;
        for k in 0..n {
            let (s, e) = (self.start[k] as usize, self.start[k + 1] as usize);
            let mut acc = r[k];
            for (&j, &v) in self.col[s..e].iter().zip(&self.val[s..e]) {
                acc -= v * y[j as usize];
            }
            y[k] = acc / self.diag[k];
        }
        for k in (0..n).rev() {
            let zk = y[k] / self.diag[k];
            z[k] = zk;
            let (s, e) = (self.start[k] as usize, self.start[k + 1] as usize);
            for (&j, &v) in self.col[s..e].iter().zip(&self.val[s..e]) {
                y[j as usize] -= v * zk;
            }
        }
        r.iter().zip(z.iter()).map(|(a, b)| a * b).sum()
    }
}

/// Work vectors of the CG (kept between solves to avoid allocation).
#[derive(Clone, Debug, Default)]
pub struct CgWork {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    inv_diag: Vec<f64>,
    blocks: Vec<BlockIc>,
    /// Per block: IC(0) factor usable (else Jacobi on the block).
    ic_ok: Vec<bool>,
}

/// Outcome of a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CgResult {
    pub iterations: u32,
    /// |r| / |b| at exit.
    pub relative_residual: f64,
    pub converged: bool,
}

/// Jacobi-preconditioned CG (see [`pcg`]).
pub fn pcg_jacobi(
    a: &Matrix,
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max_iter: u32,
    w: &mut CgWork,
) -> CgResult {
    pcg(a, b, x, tol, max_iter, Preconditioner::Jacobi, w)
}

/// z = M⁻¹ r; returns Σ r z (deterministic: per chunk, then in order).
fn precondition(a: &Matrix, pre: Preconditioner, w: &mut CgWork) -> f64 {
    match pre {
        Preconditioner::Jacobi => {
            let (r, inv) = (&w.r, &w.inv_diag);
            let partial: Vec<f64> =
                w.z.par_chunks_mut(BLOCK)
                    .enumerate()
                    .map(|(bi, z)| {
                        let o = bi * BLOCK;
                        let mut rz = 0.0;
                        for k in 0..z.len() {
                            z[k] = inv[o + k] * r[o + k];
                            rz += r[o + k] * z[k];
                        }
                        rz
                    })
                    .collect();
            partial.iter().sum()
        }
        Preconditioner::BlockIc0 => {
            let parts = a.split(&mut w.z);
            let (r, inv) = (&w.r, &w.inv_diag);
            let partial: Vec<f64> = w
                .blocks
                .par_iter_mut()
                .zip(w.ic_ok.par_iter())
                .zip(parts.into_par_iter())
                .map(|((blk, &ok), z)| {
                    let r0 = blk.row0;
                    let rs = &r[r0..r0 + z.len()];
                    if ok {
                        blk.apply(rs, z)
                    } else {
                        let mut rz = 0.0;
                        for k in 0..z.len() {
                            z[k] = inv[r0 + k] * rs[k];
                            rz += rs[k] * z[k];
                        }
                        rz
                    }
                })
                .collect();
            partial.iter().sum()
        }
    }
}

/// Preconditioned CG for A x = b from the initial guess in `x`; stops when
/// |r| ≤ tol |b|. `BlockIc0`: block Jacobi with an IC(0) factor of each
/// chunk's diagonal block (chunks are consecutive cell-ordered particles, so
/// the blocks hold most of the coupling), factorized per solve, in parallel.
pub fn pcg(
    a: &Matrix,
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max_iter: u32,
    pre: Preconditioner,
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
    if pre == Preconditioner::BlockIc0 {
        w.blocks.resize_with(a.chunks.len(), BlockIc::default);
        w.ic_ok = w
            .blocks
            .par_iter_mut()
            .zip(a.chunks.par_iter())
            .map(|(blk, c)| blk.factor(a, c))
            .collect();
    }
    // r = b − A x, z = M⁻¹ r, p = z.
    a.spmv(x, &mut w.q);
    let partial: Vec<f64> =
        w.r.par_chunks_mut(BLOCK)
            .enumerate()
            .map(|(bi, r)| {
                let o = bi * BLOCK;
                let mut rr = 0.0;
                for k in 0..r.len() {
                    r[k] = b[o + k] - w.q[o + k];
                    rr += r[k] * r[k];
                }
                rr
            })
            .collect();
    let mut rr: f64 = partial.iter().sum();
    let mut rz = precondition(a, pre, w);
    w.p.copy_from_slice(&w.z);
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
        // Jacobi is applied in the same pass as the x and r updates (one
        // sweep over the vectors); other preconditioners after it.
        let jacobi = pre == Preconditioner::Jacobi;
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
                    xs[k] += alpha * p[o + k];
                    r[k] -= alpha * q[o + k];
                    rr += r[k] * r[k];
                    if jacobi {
                        z[k] = inv[o + k] * r[k];
                        rz += r[k] * z[k];
                    }
                }
                (rr, rz)
            })
            .collect();
        rr = partial.iter().map(|v| v.0).sum();
        let rz_new = if jacobi {
            partial.iter().map(|v| v.1).sum()
        } else {
            precondition(a, pre, w)
        };
        let beta = rz_new / rz;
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

    /// Block IC(0) reaches the same solution; on a tridiagonal block IC(0)
    /// is the exact Cholesky factor, so with one block CG needs one step.
    #[test]
    fn block_ic0_solves_and_is_exact_on_one_tridiagonal_block() {
        let n = 50;
        let xe: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.3).sin()).collect();
        for a in [lap1d(n), lap1d_one_chunk(n)] {
            let mut b = vec![0.0; n];
            a.spmv(&xe, &mut b);
            let mut x = vec![0.0; n];
            let mut w = CgWork::default();
            let r = pcg(&a, &b, &mut x, 1e-12, 500, Preconditioner::BlockIc0, &mut w);
            assert!(r.converged, "{r:?}");
            for i in 0..n {
                assert!((x[i] - xe[i]).abs() < 1e-9, "{i}: {} vs {}", x[i], xe[i]);
            }
            if a.chunks.len() == 1 {
                assert!(r.iterations <= 2, "{r:?}");
            }
        }
    }

    fn lap1d_one_chunk(n: usize) -> Matrix {
        let mut m = lap1d(n);
        let mut c = ChunkCsr {
            row0: 0,
            start: vec![0],
            ..Default::default()
        };
        for ch in &m.chunks {
            for k in 0..ch.start.len() - 1 {
                let (s, e) = (ch.start[k] as usize, ch.start[k + 1] as usize);
                c.col.extend_from_slice(&ch.col[s..e]);
                c.val.extend_from_slice(&ch.val[s..e]);
                c.start.push(c.col.len() as u32);
            }
        }
        m.chunks = vec![c];
        m
    }
}

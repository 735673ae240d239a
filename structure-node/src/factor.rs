//! A compact copy of a supernodal sparse Cholesky factor L Lᵀ for fast,
//! allocation-free repeated solves with one right-hand side (the Newmark
//! step).
//!
//! faer computes the factor; its supernodal storage keeps every diagonal
//! block as a full square (the upper half unused) and its solve calls a
//! general dense kernel per supernode, which for one right-hand side costs
//! more in dispatch than in arithmetic. Here each supernode's columns are
//! stored back to back, column j as [1 / L(j,j), L(j+1.., j) of the diagonal
//! block, then the rows below the block], so the forward solve is one axpy
//! and the backward solve one dot product over contiguous memory per column;
//! row indices are `u32`. The arithmetic is the same as faer's (up to the
//! order of the additions), so results agree to rounding.

use crate::StructureError;
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};

#[derive(Clone, Copy, Debug)]
struct Supernode {
    /// First column (in the permuted numbering).
    start: usize,
    /// Number of columns.
    ncols: usize,
    /// Offset of the first column in `val`.
    val: usize,
    /// Offset of the row pattern (below the diagonal block) in `pat`.
    pat: usize,
    /// Number of rows below the diagonal block.
    npat: usize,
}

/// The packed factor of a symmetric positive definite matrix A (with its
/// fill-reducing permutation) and the scratch of its solve.
pub struct PackedCholesky {
    n: usize,
    /// `fwd[new] = old`.
    fwd: Vec<u32>,
    sn: Vec<Supernode>,
    val: Vec<f64>,
    pat: Vec<u32>,
    /// The right-hand side in the permuted numbering.
    x: Vec<f64>,
    /// Per-supernode scratch (diagonal block rows, then the rows below).
    w: Vec<f64>,
    /// Two independent subtrees of the elimination tree, if any.
    split: Option<Split>,
    /// Solve the two subtrees on two threads.
    parallel: bool,
    par: ParScratch,
}

/// Supernodes `[0, p)` (columns `[0, ca)`) and `[p, q)` (columns
/// `[ca, ctop)`) are independent subtrees; `[q, ..)` their common ancestors.
#[derive(Clone, Copy, Debug)]
struct Split {
    p: usize,
    q: usize,
    ca: usize,
    ctop: usize,
}

#[derive(Default)]
struct ParScratch {
    wa: Vec<f64>,
    wb: Vec<f64>,
    ea: Vec<f64>,
    eb: Vec<f64>,
}

fn solve_split(
    sn: &[Supernode],
    val: &[f64],
    pat: &[u32],
    x: &mut [f64],
    sp: Split,
    ps: &mut ParScratch,
) {
    let n = x.len();
    let (xl, rest) = x.split_at_mut(sp.ca);
    let (xr, xt) = rest.split_at_mut(sp.ctop - sp.ca);
    let (sl, rest_sn) = sn.split_at(sp.p);
    let (sr, st) = rest_sn.split_at(sp.q - sp.p);
    let ParScratch { wa, wb, ea, eb } = ps;
    ea.iter_mut().for_each(|v| *v = 0.0);
    eb.iter_mut().for_each(|v| *v = 0.0);
    rayon::join(
        || forward(sl, val, pat, xl, 0, sp.ca, ea, sp.ctop, wa),
        || forward(sr, val, pat, xr, sp.ca, sp.ctop, eb, sp.ctop, wb),
    );
    for ((t, a), b) in xt.iter_mut().zip(ea.iter()).zip(eb.iter()) {
        *t += a + b;
    }
    forward(st, val, pat, xt, sp.ctop, n, &mut [], n, wa);
    backward(st, val, pat, xt, sp.ctop, n, &[], n, wa);
    let xt = &*xt;
    rayon::join(
        || backward(sl, val, pat, xl, 0, sp.ca, xt, sp.ctop, wa),
        || backward(sr, val, pat, xr, sp.ca, sp.ctop, xt, sp.ctop, wb),
    );
}

/// Two independent subtrees of the supernodal elimination tree below its
/// chain of single-child ancestors, balanced by stored entries.
fn find_split(sn: &[Supernode], pat: &[u32], n: usize) -> Option<Split> {
    let nsn = sn.len();
    if nsn < 3 {
        return None;
    }
    let mut col_sn = vec![0usize; n];
    for (i, s) in sn.iter().enumerate() {
        col_sn[s.start..s.start + s.ncols]
            .iter_mut()
            .for_each(|c| *c = i);
    }
    let parent: Vec<Option<usize>> = sn
        .iter()
        .map(|s| {
            pat[s.pat..s.pat + s.npat]
                .iter()
                .min()
                .map(|&r| col_sn[r as usize])
        })
        .collect();
    let mut children = vec![Vec::new(); nsn + 1];
    for (i, p) in parent.iter().enumerate() {
        children[p.unwrap_or(nsn)].push(i);
    }
    // Descend the chain of single children from the (virtual) root.
    let mut node = nsn;
    while children[node].len() == 1 {
        node = children[node][0];
    }
    let kids = &children[node];
    if kids.len() < 2 {
        return None;
    }
    let q = if node == nsn { nsn } else { node };
    // Subtree of child c in postorder: [first descendant, c].
    let size = |s: &Supernode| s.ncols * (s.ncols + 1) / 2 + s.ncols * s.npat;
    let total: usize = sn[..q].iter().map(size).sum();
    let mut best = (usize::MAX, 0);
    let mut acc = 0usize;
    for &c in &kids[..kids.len() - 1] {
        acc = sn[..=c].iter().map(size).sum();
        let imbalance = acc.abs_diff(total - acc);
        if imbalance < best.0 {
            best = (imbalance, c + 1);
        }
    }
    let _ = acc;
    let p = best.1;
    if p == 0 || p >= q {
        return None;
    }
    let ca = sn[p].start;
    let ctop = if q < nsn { sn[q].start } else { n };
    // The subtrees must only reach their own columns and the ancestors.
    let ok = sn[..p].iter().all(|s| {
        s.start + s.ncols <= ca
            && pat[s.pat..s.pat + s.npat]
                .iter()
                .all(|&r| (r as usize) < ca || (r as usize) >= ctop)
    }) && sn[p..q].iter().all(|s| {
        s.start >= ca
            && s.start + s.ncols <= ctop
            && pat[s.pat..s.pat + s.npat]
                .iter()
                .all(|&r| (r as usize) >= ca)
    });
    ok.then_some(Split { p, q, ca, ctop })
}

impl PackedCholesky {
    /// Pack the numeric factor `values` of a supernodal `symbolic` analysis.
    pub fn new(symbolic: &SymbolicCholesky<usize>, values: &[f64]) -> Result<Self, StructureError> {
        let sym = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(s) => s,
            SymbolicCholeskyRaw::Simplicial(_) => {
                return Err(StructureError::Numerical(
                    "packed Cholesky needs a supernodal factor".into(),
                ))
            }
        };
        let n = sym.nrows();
        if values.len() != sym.len_val() {
            return Err(StructureError::Numerical(format!(
                "factor has {} values, its structure {}",
                values.len(),
                sym.len_val()
            )));
        }
        if n >= u32::MAX as usize {
            return Err(StructureError::Numerical(format!(
                "{n} unknowns are too many"
            )));
        }
        let fwd: Vec<u32> = match symbolic.perm() {
            Some(p) => p.arrays().0.iter().map(|&i| i as u32).collect(),
            None => (0..n as u32).collect(),
        };
        let nsn = sym.n_supernodes();
        let begin = sym.supernode_begin();
        let end = sym.supernode_end();
        let cp_row = sym.col_ptr_for_row_idx();
        let nnz_per = sym.nnz_per_super();
        let rows = sym.row_idx();
        let mut sn = Vec::with_capacity(nsn);
        let mut total = 0usize;
        let mut npat_total = 0usize;
        let mut wmax = 0usize;
        for s in 0..nsn {
            let nc = end[s] - begin[s];
            let np = nnz_per[s];
            sn.push(Supernode {
                start: begin[s],
                ncols: nc,
                val: total,
                pat: npat_total,
                npat: np,
            });
            total += nc * (nc + 1) / 2 + nc * np;
            npat_total += np;
            wmax = wmax.max(nc + np);
        }
        let mut pat = Vec::with_capacity(npat_total);
        for (s, d) in sn.iter().enumerate() {
            pat.extend(
                rows[cp_row[s]..cp_row[s] + d.npat]
                    .iter()
                    .map(|&r| r as u32),
            );
        }
        let split = find_split(&sn, &pat, n);
        let ext = split.map_or(0, |s| n - s.ctop);
        let mut this = Self {
            n,
            fwd,
            sn,
            val: Vec::with_capacity(total),
            pat,
            x: vec![0.0; n],
            w: vec![0.0; wmax],
            split,
            parallel: false,
            par: ParScratch {
                wa: vec![0.0; wmax],
                wb: vec![0.0; wmax],
                ea: vec![0.0; ext],
                eb: vec![0.0; ext],
            },
        };
        this.refill(symbolic, values)?;
        Ok(this)
    }

    /// Copy new numeric values of a factor with the same symbolic structure.
    pub fn refill(
        &mut self,
        symbolic: &SymbolicCholesky<usize>,
        values: &[f64],
    ) -> Result<(), StructureError> {
        let sym = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(s) => s,
            SymbolicCholeskyRaw::Simplicial(_) => {
                return Err(StructureError::Numerical(
                    "packed Cholesky needs a supernodal factor".into(),
                ))
            }
        };
        if sym.n_supernodes() != self.sn.len() || values.len() != sym.len_val() {
            return Err(StructureError::Numerical(
                "factor values do not match the packed structure".into(),
            ));
        }
        let cp_val = sym.col_ptr_for_val();
        self.val.clear();
        for (s, d) in self.sn.iter().enumerate() {
            let (nc, np) = (d.ncols, d.npat);
            let nr = nc + np;
            let block = &values[cp_val[s]..cp_val[s + 1]];
            if block.len() != nr * nc {
                return Err(StructureError::Numerical(
                    "factor values do not match the packed structure".into(),
                ));
            }
            for j in 0..nc {
                let col = &block[j * nr..(j + 1) * nr];
                let piv = col[j];
                if !(piv.is_finite() && piv > 0.0) {
                    self.val.clear();
                    return Err(StructureError::Singular(format!(
                        "Cholesky pivot {piv} in column {}",
                        d.start + j
                    )));
                }
                self.val.push(1.0 / piv);
                self.val.extend_from_slice(&col[j + 1..]);
            }
        }
        Ok(())
    }

    /// Solve the two largest independent subtrees on two threads (rayon).
    pub fn set_parallel(&mut self, on: bool) {
        self.parallel = on;
    }

    /// Share of the stored entries in the two independent subtrees (0 when
    /// there is no split).
    pub fn split_share(&self) -> (f64, f64) {
        let size = |s: &Supernode| (s.ncols * (s.ncols + 1) / 2 + s.ncols * s.npat) as f64;
        let total: f64 = self.sn.iter().map(size).sum();
        match self.split {
            Some(sp) => (
                self.sn[..sp.p].iter().map(size).sum::<f64>() / total,
                self.sn[sp.p..sp.q].iter().map(size).sum::<f64>() / total,
            ),
            None => (0.0, 0.0),
        }
    }

    #[doc(hidden)]
    pub fn values(&self) -> &[f64] {
        &self.val
    }

    /// Stored entries of L (lower triangle only).
    pub fn factor_len(&self) -> usize {
        self.val.len()
    }

    /// Number of supernodes.
    pub fn supernodes(&self) -> usize {
        self.sn.len()
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Solve A x = b in place (`b.len()` must be the dimension).
    pub fn solve(&mut self, b: &mut [f64]) {
        assert_eq!(b.len(), self.n, "right-hand side length");
        assert!(!self.val.is_empty() || self.n == 0, "no valid factor");
        for (xi, &o) in self.x.iter_mut().zip(&self.fwd) {
            *xi = b[o as usize];
        }
        match (self.split, self.parallel) {
            (Some(sp), true) => solve_split(
                &self.sn,
                &self.val,
                &self.pat,
                &mut self.x,
                sp,
                &mut self.par,
            ),
            _ => {
                let n = self.n;
                forward(
                    &self.sn,
                    &self.val,
                    &self.pat,
                    &mut self.x,
                    0,
                    n,
                    &mut [],
                    n,
                    &mut self.w,
                );
                backward(
                    &self.sn,
                    &self.val,
                    &self.pat,
                    &mut self.x,
                    0,
                    n,
                    &[],
                    n,
                    &mut self.w,
                );
            }
        }
        for (xi, &o) in self.x.iter().zip(&self.fwd) {
            b[o as usize] = *xi;
        }
    }
}

/// Offset of column j of a supernode with `nr` rows (from its first column).
#[inline]
fn col_off(j: usize, nr: usize) -> usize {
    j * nr - j * j.saturating_sub(1) / 2
}

/// L z = x in place over the supernodes `sn`, whose columns are
/// `x[c0..c1]` (x starts at column c0); rows at or beyond `c1` go to `ext`
/// (which starts at row e0) instead.
#[allow(clippy::too_many_arguments)]
fn forward(
    sn: &[Supernode],
    val: &[f64],
    pat: &[u32],
    x: &mut [f64],
    c0: usize,
    c1: usize,
    ext: &mut [f64],
    e0: usize,
    w: &mut [f64],
) {
    for s in sn {
        let (nc, np) = (s.ncols, s.npat);
        let nr = nc + np;
        let w = &mut w[..nr];
        let st = s.start - c0;
        let v = &val[s.val..s.val + col_off(nc, nr)];
        let (wt, wb) = w.split_at_mut(nc);
        wt.copy_from_slice(&x[st..st + nc]);
        // The diagonal block, column by column.
        for j in 0..nc {
            let o = col_off(j, nr);
            let col = &v[o..o + nc - j];
            let xj = wt[j] * col[0];
            wt[j] = xj;
            let (_, rest) = wt.split_at_mut(j + 1);
            for (y, &l) in rest.iter_mut().zip(&col[1..]) {
                *y -= xj * l;
            }
        }
        // The rows below: wb = L_bot · x_top, four columns at a time.
        wb.iter_mut().for_each(|v| *v = 0.0);
        let mut j = 0;
        while j + 4 <= nc {
            let b0 = &v[col_off(j, nr) + nc - j..][..np];
            let b1 = &v[col_off(j + 1, nr) + nc - j - 1..][..np];
            let b2 = &v[col_off(j + 2, nr) + nc - j - 2..][..np];
            let b3 = &v[col_off(j + 3, nr) + nc - j - 3..][..np];
            let (x0, x1, x2, x3) = (wt[j], wt[j + 1], wt[j + 2], wt[j + 3]);
            for r in 0..np {
                wb[r] += (x0 * b0[r] + x1 * b1[r]) + (x2 * b2[r] + x3 * b3[r]);
            }
            j += 4;
        }
        while j < nc {
            let b0 = &v[col_off(j, nr) + nc - j..][..np];
            let x0 = wt[j];
            for (y, &l) in wb.iter_mut().zip(b0) {
                *y += x0 * l;
            }
            j += 1;
        }
        x[st..st + nc].copy_from_slice(wt);
        for (&r, &v) in pat[s.pat..s.pat + np].iter().zip(wb.iter()) {
            let r = r as usize;
            if r < c1 {
                x[r - c0] -= v;
            } else {
                ext[r - e0] -= v;
            }
        }
    }
}

/// Lᵀ y = z in place over the supernodes `sn` (columns `x[c0..c1]`; rows
/// at or beyond `c1` are read from `ext`, which starts at row e0).
#[allow(clippy::too_many_arguments)]
fn backward(
    sn: &[Supernode],
    val: &[f64],
    pat: &[u32],
    x: &mut [f64],
    c0: usize,
    c1: usize,
    ext: &[f64],
    e0: usize,
    w: &mut [f64],
) {
    for s in sn.iter().rev() {
        let (nc, np) = (s.ncols, s.npat);
        let nr = nc + np;
        let w = &mut w[..nr];
        let st = s.start - c0;
        let v = &val[s.val..s.val + col_off(nc, nr)];
        let (wt, wb) = w.split_at_mut(nc);
        wt.copy_from_slice(&x[st..st + nc]);
        for (v, &r) in wb.iter_mut().zip(&pat[s.pat..s.pat + np]) {
            let r = r as usize;
            *v = if r < c1 { x[r - c0] } else { ext[r - e0] };
        }
        // x_top −= L_botᵀ · x_bot, four columns at a time.
        let mut j = 0;
        while j + 4 <= nc {
            let b0 = &v[col_off(j, nr) + nc - j..][..np];
            let b1 = &v[col_off(j + 1, nr) + nc - j - 1..][..np];
            let b2 = &v[col_off(j + 2, nr) + nc - j - 2..][..np];
            let b3 = &v[col_off(j + 3, nr) + nc - j - 3..][..np];
            let d = dot4(b0, b1, b2, b3, wb);
            for k in 0..4 {
                wt[j + k] -= d[k];
            }
            j += 4;
        }
        while j < nc {
            let b0 = &v[col_off(j, nr) + nc - j..][..np];
            wt[j] -= dot(b0, wb);
            j += 1;
        }
        // The diagonal block, backwards.
        for j in (0..nc).rev() {
            let o = col_off(j, nr);
            let col = &v[o..o + nc - j];
            let t = wt[j] - dot(&col[1..], &wt[j + 1..]);
            wt[j] = t * col[0];
        }
        x[st..st + nc].copy_from_slice(wt);
    }
}

/// Four dot products with a shared right vector.
#[inline]
fn dot4(b0: &[f64], b1: &[f64], b2: &[f64], b3: &[f64], w: &[f64]) -> [f64; 4] {
    let n = w.len();
    let (b0, b1, b2, b3) = (&b0[..n], &b1[..n], &b2[..n], &b3[..n]);
    let mut a = [[0.0f64; 2]; 4];
    let m = n / 2 * 2;
    let mut r = 0;
    while r < m {
        for k in 0..2 {
            let wk = w[r + k];
            a[0][k] += b0[r + k] * wk;
            a[1][k] += b1[r + k] * wk;
            a[2][k] += b2[r + k] * wk;
            a[3][k] += b3[r + k] * wk;
        }
        r += 2;
    }
    let mut d = [
        a[0][0] + a[0][1],
        a[1][0] + a[1][1],
        a[2][0] + a[2][1],
        a[3][0] + a[3][1],
    ];
    if m < n {
        let wk = w[m];
        d[0] += b0[m] * wk;
        d[1] += b1[m] * wk;
        d[2] += b2[m] * wk;
        d[3] += b3[m] * wk;
    }
    d
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

//! What a repeated step reuses: the coupling iterate of an implicit
//! scheme repeats a window's steps from the same checkpointed state, and
//! only the wall patch's prescribed position and velocity differ between
//! the passes. [`IterateCache`] keeps
//!
//! - the first step's neighbour lists (reused after a bitwise comparison
//!   of the positions and ids they were built from);
//! - the first pass's V*, r*, surface stage and PPE matrix, of which a
//!   repeat recomputes only what the wall patch reaches (`stage_patch`,
//!   `stage_dirty`): bit for bit the full recomputation;
//! - every step's PPE solution by particle id, the next pass's CG warm
//!   start, and up to [`WARM_HISTORY`] earlier passes' (input, solution)
//!   pairs from which the warm start is extrapolated.
//!
//! A run that never checkpoints (the fluid alone, explicit coupling) pays
//! nothing: the caches are kept only after [`IterateCache::expect_repeat`].

use crate::geometry::{Kind, NONE};
use crate::neighbors::{Neighbors, CHUNK};
use crate::params::Params;
use crate::ppe::ChunkCsr;
use crate::state::FluidState;
use crate::vec3::same_bits;

/// The caches of a repeated step (never part of a checkpoint).
#[derive(Default)]
pub(crate) struct IterateCache {
    /// The step of the state last checkpointed or restored: from then on
    /// the caches are kept ([`IterateCache::expect_repeat`]).
    pub repeat_from: Option<u64>,
    /// The positions and ids the first step's lists were built from.
    pub search_pos: Vec<[f64; 3]>,
    pub search_id: Vec<u32>,
    pub search_valid: bool,
    /// The first step's lists while later sub-steps search into the
    /// scratch's lists, and whether the scratch holds the first step's now.
    pub first_nbrs: Neighbors,
    pub nbrs_first: bool,
    /// The scratch's V*, r*, surface flags, source terms and pair weights
    /// hold a pass of the first step (with the velocities `stage_vel`, the
    /// step `stage_dt` and the parameters `stage_params`).
    pub stage_keep: bool,
    pub stage_dt: u64,
    pub stage_params: Option<Params>,
    pub stage_vel: Vec<[f64; 3]>,
    /// The wall patch's particles (V*, r* recomputed), the particles whose
    /// surface stage reads one (recomputed), and chunk c's part of the
    /// latter.
    pub stage_patch: Vec<u32>,
    pub stage_dirty: Vec<u32>,
    pub stage_range: Vec<(u32, u32)>,
    /// The row classes of the first step's first pass from the checkpoint
    /// (`SurfaceSpec::repeats_keep_classes`), and whether they are of the
    /// state the lists were kept for.
    pub first_classes: Vec<u8>,
    pub classes_valid: bool,
    /// The scratch's matrix is that of the kept pass; spare chunks a repeat
    /// rebuilds rows into.
    pub mat_keep: bool,
    pub mat_spare: Vec<ChunkCsr>,
    /// PPE solutions by particle id of recent steps, keyed by (step, t).
    warm: Vec<WarmStart>,
    /// Buffers of dropped warm starts, reused.
    warm_spare: Vec<Vec<f64>>,
    /// The warm start extrapolated from a step's earlier passes (by id).
    warm_x: Vec<f64>,
}

impl IterateCache {
    /// The steps from `step` on may be repeated: keep the caches from here
    /// on and drop the warm starts of older steps.
    pub(crate) fn expect_repeat(&mut self, step: u64) {
        let mut k = 0;
        while k < self.warm.len() {
            if self.warm[k].step < step {
                let w = self.warm.swap_remove(k);
                self.warm_spare.push(w.by_id);
            } else {
                k += 1;
            }
        }
        self.repeat_from = Some(step);
    }

    /// Drop the warm starts and the kept lists (a state from a restart
    /// file: the run it resumes had none at that point).
    pub(crate) fn forget_warm_starts(&mut self) {
        self.warm_spare.extend(self.warm.drain(..).map(|w| w.by_id));
        self.search_valid = false;
    }

    /// Is `s` the first step from the kept state (`first`), and are its
    /// positions and ids bitwise those the kept lists were built from
    /// (`same`)? Swaps the kept lists into `nbrs` (same) or out of it.
    pub(crate) fn lists_for(&mut self, s: &FluidState, nbrs: &mut Neighbors) -> (bool, bool) {
        let first = self.repeat_from == Some(s.step);
        let same = first
            && self.search_valid
            && same_bits(&self.search_pos, &s.pos)
            && self.search_id == s.id;
        if same != self.nbrs_first {
            std::mem::swap(nbrs, &mut self.first_nbrs);
            self.nbrs_first = same;
        }
        (first, same)
    }

    /// The lists just built in the scratch are the first step's: remember
    /// what they were built from.
    pub(crate) fn keep_lists(&mut self, s: &FluidState) {
        self.search_pos.clone_from(&s.pos);
        self.search_id.clone_from(&s.id);
        self.search_valid = true;
        self.nbrs_first = true;
    }

    /// Is this pass a repeat of the kept one (the same lists, step,
    /// parameters and velocities, bitwise), so that only the wall patch
    /// moved? `n_stage`: the length of the scratch's V*.
    pub(crate) fn is_repeat(
        &self,
        p: &Params,
        same: bool,
        s: &FluidState,
        dt: f64,
        n_stage: usize,
    ) -> bool {
        let n = s.pos.len();
        p.incremental_repeats
            && same
            && self.stage_keep
            && self.stage_dt == dt.to_bits()
            && self.stage_params.as_ref() == Some(p)
            && n_stage == n
            && self.stage_vel.len() == n
            && same_bits(&self.stage_vel, &s.vel)
    }

    /// Record what a repeat of this full pass of the first step needs: the
    /// patch's particles and the particles whose lists hold one (their
    /// stage reads the patch's r* and V*), or with a flexible polygon wall
    /// the particles whose wall sums at r* (`pstar`) see its face. Dummies
    /// have no PPE row and no stage.
    pub(crate) fn record_stage(
        &mut self,
        p: &Params,
        (s, pstar): (&FluidState, &[[f64; 3]]),
        nbrs: &Neighbors,
        dt: f64,
    ) {
        let n = s.pos.len();
        let patch_of = |j: u32| s.patch[j as usize] != NONE;
        let face = |i: u32| {
            p.polygons
                .as_ref()
                .is_some_and(|w| w.face_reaches(&pstar[i as usize]))
        };
        self.stage_patch.clear();
        self.stage_patch
            .extend((0..n as u32).filter(|&i| patch_of(i)));
        self.stage_dirty.clear();
        self.stage_dirty.extend((0..n as u32).filter(|&i| {
            s.kind[i as usize] != Kind::Dummy
                && (patch_of(i) || face(i) || nbrs.of(i as usize).iter().any(|&j| patch_of(j)))
        }));
        let nchunks = n.div_ceil(CHUNK);
        self.stage_range.clear();
        let mut at = 0usize;
        for c in 0..nchunks {
            let lo = at;
            while at < self.stage_dirty.len() && (self.stage_dirty[at] as usize) < (c + 1) * CHUNK {
                at += 1;
            }
            self.stage_range.push((lo as u32, at as u32));
        }
        self.stage_vel.clone_from(&s.vel);
        self.stage_dt = dt.to_bits();
        self.stage_params = Some(p.clone());
    }

    /// Prepare the warm start of this step's PPE: the same step's last
    /// solution when it is repeated, extrapolated over the earlier passes
    /// with `extrapolate`. Returns (started, extrapolated): whether there
    /// is one, and whether it was extrapolated ([`Self::warm_start`] then
    /// gives it).
    pub(crate) fn prepare_warm_start(
        &mut self,
        s: &FluidState,
        dt: f64,
        extrapolate: bool,
    ) -> (bool, bool) {
        match find_warm(&self.warm, s) {
            Some(w) => {
                let ex = extrapolate
                    && !w.older.is_empty()
                    && extrapolate_warm_start(w, &patch_input(s, dt), &mut self.warm_x);
                (true, ex)
            }
            None => (false, false),
        }
    }

    /// The warm start prepared by [`Self::prepare_warm_start`], by particle
    /// id (None: start from the state's pressure).
    pub(crate) fn warm_start(&self, s: &FluidState, extrapolated: bool) -> Option<&[f64]> {
        if extrapolated {
            Some(self.warm_x.as_slice())
        } else {
            find_warm(&self.warm, s).map(|w| w.by_id.as_slice())
        }
    }
}

/// The kept solution of the step `s` is at.
fn find_warm<'a>(warm: &'a [WarmStart], s: &FluidState) -> Option<&'a WarmStart> {
    let key = (s.step, s.t.to_bits());
    let n = s.pos.len();
    warm.iter()
        .find(|w| (w.step, w.t_bits) == key && w.by_id.len() == n)
}

/// A PPE solution kept for a repeated step (see `Scratch::warm`).
struct WarmStart {
    step: u64,
    t_bits: u64,
    by_id: Vec<f64>,
    /// The wall patch's displacement and velocity × Δt at that pass (the
    /// only input that changes between coupling iterations), and up to
    /// [`WARM_HISTORY`] earlier passes' (input, solution) pairs.
    input: Vec<f64>,
    older: Vec<(Vec<f64>, Vec<f64>)>,
}

/// Earlier passes kept per repeated step for the extrapolated warm start,
/// only for a window's first [`WARM_HISTORY_STEPS`] sub-steps (memory).
const WARM_HISTORY: usize = 3;
const WARM_HISTORY_STEPS: usize = 2;

/// How many steps keep a warm start: the sub-steps of one coupling window
/// (a longer window repeats its first `WARM_STEPS` sub-steps warm only).
const WARM_STEPS: usize = 64;

impl IterateCache {
    /// Keep this step's PPE solution (by particle id) as the warm start of the
    /// same step if it is repeated (`x` by the rows `row_of`). At most
    /// [`WARM_STEPS`] steps are kept; the ones before the last checkpointed or
    /// restored state are dropped by [`IterateCache::expect_repeat`].
    pub(crate) fn keep_warm_start(
        &mut self,
        state: &FluidState,
        dt: f64,
        history: bool,
        (row_of, x): (&[u32], &[f64]),
    ) {
        let sc = self;
        let n = state.pos.len();
        let key = (state.step, state.t.to_bits());
        // The window's sub-step (counted from the restored state).
        let sub = sc
            .repeat_from
            .map_or(u64::MAX, |r| state.step.saturating_sub(r));
        let history = history && sub < WARM_HISTORY_STEPS as u64;
        let at = match sc.warm.iter().position(|w| (w.step, w.t_bits) == key) {
            Some(k) => {
                // A repeat: the previous pass becomes history (extrapolation).
                if history && sc.warm[k].by_id.len() == n {
                    let spare = sc.warm_spare.pop().unwrap_or_default();
                    let w = &mut sc.warm[k];
                    let old = (
                        std::mem::take(&mut w.input),
                        std::mem::replace(&mut w.by_id, spare),
                    );
                    if w.older.len() == WARM_HISTORY {
                        let (_, x) = w.older.remove(0);
                        sc.warm_spare.push(x);
                    }
                    w.older.push(old);
                }
                k
            }
            None if sc.warm.len() < WARM_STEPS => {
                sc.warm.push(WarmStart {
                    step: key.0,
                    t_bits: key.1,
                    by_id: sc.warm_spare.pop().unwrap_or_default(),
                    input: Vec::new(),
                    older: Vec::new(),
                });
                sc.warm.len() - 1
            }
            None => return,
        };
        if history {
            sc.warm[at].input = patch_input(state, dt);
        }
        let w = &mut sc.warm[at].by_id;
        w.clear();
        w.resize(n, 0.0);
        for i in 0..n {
            let r = row_of[i];
            if r != NONE {
                w[state.id[i] as usize] = x[r as usize];
            }
        }
    }
}

/// What changes between the passes of a repeated step: the wall patch's
/// displacement and velocity × Δt at its end.
fn patch_input(s: &FluidState, dt: f64) -> Vec<f64> {
    let mut u = Vec::with_capacity(6 * s.patch_disp.len());
    u.extend(s.patch_disp.iter().flatten());
    u.extend(s.patch_vel.iter().flatten().map(|v| v * dt));
    u
}

/// The PPE solution is close to affine in the patch input `u` between the
/// passes of a repeated step. Fit u ≈ u_k + Σ αᵢ (uᵢ − u_k) over the earlier
/// passes (least squares) and write x_k + Σ αᵢ (xᵢ − x_k) into `out`.
/// False (use x_k) without history, for an unchanged input, for nearly
/// dependent earlier inputs, for coefficients above 10, or for a fit that
/// explains none of the change.
fn extrapolate_warm_start(w: &WarmStart, u: &[f64], out: &mut Vec<f64>) -> bool {
    let m = w.older.len();
    if m == 0 || w.input.len() != u.len() || u.is_empty() {
        return false;
    }
    if w.older
        .iter()
        .any(|(ui, xi)| ui.len() != u.len() || xi.len() != w.by_id.len())
    {
        return false;
    }
    let uk = &w.input;
    let delta: Vec<f64> = u.iter().zip(uk).map(|(a, b)| a - b).collect();
    let dd = dot_seq(&delta, &delta);
    if dd == 0.0 {
        return false;
    }
    // Normal equations G α = h, G = DᵀD (m ≤ WARM_HISTORY).
    let cols: Vec<Vec<f64>> = w
        .older
        .iter()
        .map(|(ui, _)| ui.iter().zip(uk).map(|(a, b)| a - b).collect())
        .collect();
    let mut g = [[0.0f64; WARM_HISTORY + 1]; WARM_HISTORY];
    for i in 0..m {
        for j in 0..m {
            g[i][j] = dot_seq(&cols[i], &cols[j]);
        }
        g[i][m] = dot_seq(&cols[i], &delta);
    }
    let Some(alpha) = fit(&mut g, m) else {
        return false;
    };
    // Share of the change the fit explains.
    let mut res = delta;
    for (a, col) in alpha[..m].iter().zip(&cols) {
        for (r, c) in res.iter_mut().zip(col) {
            *r -= a * c;
        }
    }
    let rr = dot_seq(&res, &res);
    if rr >= dd {
        return false;
    }
    out.clear();
    out.extend_from_slice(&w.by_id);
    for (a, (_, xi)) in alpha[..m].iter().zip(&w.older) {
        for (o, (x, xk)) in out.iter_mut().zip(xi.iter().zip(&w.by_id)) {
            *o += a * (x - xk);
        }
    }
    true
}

/// Solve the normal equations `g` (m rows of G | h) of the warm start's
/// fit: columns scaled to unit length (the passes' changes shrink by orders
/// of magnitude as the coupling converges), a tiny regularisation for
/// nearly dependent columns, Gaussian elimination with partial pivoting.
/// None for a singular system or coefficients above 10.
fn fit(g: &mut [[f64; WARM_HISTORY + 1]; WARM_HISTORY], m: usize) -> Option<[f64; WARM_HISTORY]> {
    let mut scale = [0.0f64; WARM_HISTORY];
    for i in 0..m {
        scale[i] = g[i][i].sqrt();
        if !(scale[i] > 0.0 && scale[i].is_finite()) {
            return None;
        }
    }
    for i in 0..m {
        for j in 0..m {
            g[i][j] /= scale[i] * scale[j];
        }
        g[i][m] /= scale[i];
        g[i][i] += 1e-12;
    }
    // Gaussian elimination with partial pivoting.
    for c in 0..m {
        let piv = (c..m)
            .max_by(|&a, &b| g[a][c].abs().total_cmp(&g[b][c].abs()))
            .unwrap_or(c);
        g.swap(c, piv);
        if g[c][c].abs() <= 1e-14 {
            return None;
        }
        let pivot_row = g[c];
        for row in g.iter_mut().take(m).skip(c + 1) {
            let f = row[c] / pivot_row[c];
            for (x, p) in row.iter_mut().zip(&pivot_row).skip(c).take(m + 1 - c) {
                *x -= f * p;
            }
        }
    }
    let mut alpha = [0.0f64; WARM_HISTORY];
    for c in (0..m).rev() {
        let mut v = g[c][m];
        for k in c + 1..m {
            v -= g[c][k] * alpha[k];
        }
        alpha[c] = v / g[c][c];
    }
    for (a, sc) in alpha.iter_mut().zip(&scale).take(m) {
        *a /= sc;
    }
    if alpha[..m].iter().any(|a| !a.is_finite() || a.abs() > 10.0) {
        return None;
    }
    Some(alpha)
}

/// Sequential dot product (`ppe::dot` splits long vectors into parallel
/// blocks; these have a few thousand entries).
fn dot_seq(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// For a solution affine in the input, x = A u + c, three earlier passes
    /// with independent inputs give the new pass's solution exactly (to
    /// rounding), whatever order the elimination pivots them in.
    #[test]
    fn extrapolation_is_exact_for_an_affine_solution() {
        let (nu, nx) = (5, 4);
        let a: Vec<Vec<f64>> = (0..nx)
            .map(|i| {
                (0..nu)
                    .map(|j| ((i * 7 + j * 3) % 5) as f64 - 2.0)
                    .collect()
            })
            .collect();
        let x_of = |u: &[f64]| -> Vec<f64> {
            (0..nx)
                .map(|i| 1.0 + (0..nu).map(|j| a[i][j] * u[j]).sum::<f64>())
                .collect()
        };
        // The last pass and three earlier ones; the first difference is
        // small so that partial pivoting has to swap rows.
        let uk = vec![0.1, 0.2, 0.3, 0.4, 0.5];
        let olds = [
            vec![0.1001, 0.2, 0.3, 0.4, 0.5],
            vec![0.1, 0.9, 0.3, -0.4, 0.5],
            vec![-0.5, 0.2, 0.8, 0.4, 0.1],
        ];
        let w = WarmStart {
            step: 0,
            t_bits: 0,
            by_id: x_of(&uk),
            input: uk.clone(),
            older: olds.iter().map(|u| (u.clone(), x_of(u))).collect(),
        };
        // A new input in the span of the differences.
        let d: Vec<Vec<f64>> = olds
            .iter()
            .map(|u| u.iter().zip(&uk).map(|(p, q)| p - q).collect())
            .collect();
        let u: Vec<f64> = (0..nu)
            .map(|j| uk[j] + 3.0 * d[0][j] - 0.5 * d[1][j] + 0.25 * d[2][j])
            .collect();
        let mut out = Vec::new();
        assert!(extrapolate_warm_start(&w, &u, &mut out));
        let want = x_of(&u);
        for (o, e) in out.iter().zip(&want) {
            assert!((o - e).abs() < 1e-9, "{out:?} against {want:?}");
        }
        // An unchanged input or no history: the last pass's solution.
        assert!(!extrapolate_warm_start(&w, &uk, &mut out));
        let bare = WarmStart {
            older: Vec::new(),
            ..w
        };
        assert!(!extrapolate_warm_start(&bare, &u, &mut out));
    }
}

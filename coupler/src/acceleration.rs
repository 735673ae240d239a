//! Acceleration of the implicit fixed-point iteration `x ← H(x)` per window.
//!
//! `x` is the interface vector the fluid receives (structure displacements
//! and scaled velocities) and `x̃ = H(x)` what the structure returns after the
//! fluid and the structure have both advanced the window with `x`. The
//! residual is `r = x̃ − x`.
//!
//! - Constant relaxation: `x ← x + ω r`.
//! - Aitken (Küttler & Wall 2008): `ω_k = −ω_{k−1} r_{k−1}·(r_k − r_{k−1}) / |r_k − r_{k−1}|²`,
//!   restarting each window from the configured ω.
//! - IQN-ILS (Degroote, Bathe & Vierendeels 2009): least-squares inverse
//!   Jacobian from the differences `V = [Δr]`, `W = [Δx̃]` of this window and
//!   of up to `reuse` past windows, `α = argmin |V α + r|`, `x ← x̃ + W α`,
//!   with a QR filter dropping nearly dependent columns (preCICE's QR1 filter).
//! - IQN-IMVJ (Lindner, Mehl, Uekermann & Bungartz 2015; Bogaers et al.
//!   2014): the same secant columns of this window only, on top of an
//!   explicit inverse Jacobian `J` carried over from the previous windows,
//!   `J_k = J_prev + (W − J_prev V) V⁺`, `x ← x̃ − J_k r`. At the end of a
//!   window `J_prev ← J_k`. The first iterate of a window uses `J_prev`
//!   instead of a relaxation step.

use serde::{Deserialize, Serialize};

/// Which acceleration, with its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Method {
    Constant {
        omega: f64,
    },
    Aitken {
        omega0: f64,
    },
    IqnIls {
        omega0: f64,
        reuse: usize,
        filter: f64,
    },
    IqnImvj {
        omega0: f64,
        filter: f64,
    },
}

/// The secant columns `(V, W)` of one converged window.
type WindowColumns = (Vec<Vec<f64>>, Vec<Vec<f64>>);

/// Acceleration state for a run (serializable: restart files keep it, so
/// that a resumed run repeats the uninterrupted one bit for bit).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Accelerator {
    method: Method,
    omega: f64,
    r_prev: Option<Vec<f64>>,
    xt_prev: Option<Vec<f64>>,
    /// This window's columns, oldest first.
    v_cur: Vec<Vec<f64>>,
    w_cur: Vec<Vec<f64>>,
    /// Past windows' columns, oldest window first.
    past: Vec<WindowColumns>,
    /// Columns dropped by the QR filter in the last update.
    pub filtered: usize,
    /// IQN-IMVJ: the inverse Jacobian of the previous windows, n × n row
    /// major (empty until a window has ended with columns).
    #[serde(default)]
    jac: Vec<f64>,
    /// IQN-IMVJ: `J_prev v` of each column of `v_cur`.
    #[serde(default)]
    z_cur: Vec<Vec<f64>>,
    /// IQN-IMVJ: the residual norm of this window's first iterate, when its
    /// update used `J_prev` (checked at the second iterate).
    #[serde(default)]
    jac_trial: Option<f64>,
    /// IQN-IMVJ: how often `J_prev` was dropped because the update it gave
    /// made the residual grow.
    #[serde(default)]
    pub jacobian_resets: u64,
    /// IQN-ILS: how often a window's secant columns were dropped because
    /// an update gave back its own input ([`STALLED`]).
    #[serde(default)]
    pub restarts: u64,
}

/// An IQN-ILS iterate whose residual moved by less than this × its norm
/// from the previous one reproduced the previous input: the new secant
/// column carries only rounding, the least-squares update lands on the
/// same input again, and the window would stall there (seen on the 3D
/// elastic dam break with particle walls: 25 iterates at the same input,
/// residual 3.0e-2). The window's columns are then dropped and the next
/// input is a relaxation step.
const STALLED: f64 = 1e-9;

impl Accelerator {
    pub fn new(method: Method) -> Self {
        let omega = match method {
            Method::Constant { omega } => omega,
            Method::Aitken { omega0 }
            | Method::IqnIls { omega0, .. }
            | Method::IqnImvj { omega0, .. } => omega0,
        };
        Self {
            method,
            omega,
            r_prev: None,
            xt_prev: None,
            v_cur: Vec::new(),
            w_cur: Vec::new(),
            past: Vec::new(),
            filtered: 0,
            jac: Vec::new(),
            z_cur: Vec::new(),
            jac_trial: None,
            jacobian_resets: 0,
            restarts: 0,
        }
    }

    /// The same state under another method (a resumed run whose scene
    /// changed it): past windows' columns are kept up to its `reuse`, and
    /// none for a method without them.
    pub fn with_method(mut self, method: Method) -> Self {
        if method == self.method {
            return self;
        }
        let reuse = match method {
            Method::IqnIls { reuse, .. } => reuse,
            _ => 0,
        };
        while self.past.len() > reuse {
            self.past.remove(0);
        }
        if !matches!(
            (&self.method, &method),
            (Method::IqnIls { .. }, Method::IqnIls { .. })
        ) {
            self.past.clear();
        }
        if !matches!(method, Method::IqnImvj { .. }) {
            self.jac.clear();
        }
        self.method = method;
        self
    }

    pub fn method(&self) -> &Method {
        &self.method
    }

    /// Start a new window (forget this window's iterates).
    pub fn start_window(&mut self) {
        self.r_prev = None;
        self.xt_prev = None;
        self.v_cur.clear();
        self.w_cur.clear();
        self.z_cur.clear();
        self.jac_trial = None;
        if let Method::Aitken { omega0 } = self.method {
            self.omega = omega0;
        }
    }

    /// The window converged: keep its columns for reuse (IQN-ILS).
    pub fn end_window(&mut self) {
        if let Method::IqnIls { reuse, .. } = self.method {
            if reuse > 0 && !self.v_cur.is_empty() {
                self.past.push((
                    std::mem::take(&mut self.v_cur),
                    std::mem::take(&mut self.w_cur),
                ));
                while self.past.len() > reuse {
                    self.past.remove(0);
                }
            }
        }
        if let Method::IqnImvj { filter, .. } = self.method {
            self.update_jacobian(filter);
        }
        self.v_cur.clear();
        self.w_cur.clear();
        self.z_cur.clear();
    }

    /// IQN-IMVJ, end of window: `J ← J + (W − Z) V⁺` with `V⁺ = R⁻¹ Qᵀ`
    /// from the filtered QR of this window's columns (newest first, as in
    /// the iterations).
    fn update_jacobian(&mut self, filter: f64) {
        let Some(n) = self.v_cur.first().map(Vec::len) else {
            return;
        };
        let v: Vec<&[f64]> = self.v_cur.iter().rev().map(Vec::as_slice).collect();
        let Some((q, rmat, kept)) = qr_filtered(&v, filter) else {
            return;
        };
        if self.jac.len() != n * n {
            self.jac = vec![0.0; n * n];
        }
        let m = self.v_cur.len();
        // D = W − Z for the kept columns (indices into the newest-first order).
        let d: Vec<Vec<f64>> = kept
            .iter()
            .map(|&j| {
                let (w, z) = (&self.w_cur[m - 1 - j], self.z_cur.get(m - 1 - j));
                match z {
                    Some(z) if z.len() == n => w.iter().zip(z).map(|(a, b)| a - b).collect(),
                    _ => w.clone(),
                }
            })
            .collect();
        // E = D R⁻¹: E_j = (D_j − Σ_{i<j} E_i R_ij) / R_jj.
        let mut e: Vec<Vec<f64>> = Vec::with_capacity(d.len());
        for (j, dj) in d.iter().enumerate() {
            let mut ej = dj.clone();
            for (i, ei) in e.iter().enumerate() {
                let c = rmat[j][i];
                for (a, b) in ej.iter_mut().zip(ei) {
                    *a -= c * b;
                }
            }
            let rjj = rmat[j][j];
            for a in ej.iter_mut() {
                *a /= rjj;
            }
            e.push(ej);
        }
        // J += E Qᵀ.
        for (row, jrow) in self.jac.chunks_mut(n).enumerate() {
            for (ej, qj) in e.iter().zip(&q) {
                let c = ej[row];
                if c != 0.0 {
                    for (a, b) in jrow.iter_mut().zip(qj) {
                        *a += c * b;
                    }
                }
            }
        }
    }

    /// `J_prev y`, or None before the first Jacobian (or for another size).
    fn jac_times(&self, y: &[f64]) -> Option<Vec<f64>> {
        let n = y.len();
        if n == 0 || self.jac.len() != n * n {
            return None;
        }
        Some(self.jac.chunks(n).map(|row| dot(row, y)).collect())
    }

    /// Given the input `x` of this iteration and the output `xt = H(x)`,
    /// return the input of the next iteration.
    pub fn next(&mut self, x: &[f64], xt: &[f64]) -> Vec<f64> {
        let r: Vec<f64> = xt.iter().zip(x).map(|(a, b)| a - b).collect();
        let out = match self.method.clone() {
            Method::Constant { omega } => relax(x, &r, omega),
            Method::Aitken { .. } => {
                if let Some(rp) = &self.r_prev {
                    let dr: Vec<f64> = r.iter().zip(rp).map(|(a, b)| a - b).collect();
                    let den = dot(&dr, &dr);
                    if den > 0.0 {
                        self.omega = -self.omega * dot(rp, &dr) / den;
                    }
                }
                relax(x, &r, self.omega)
            }
            Method::IqnIls { omega0, filter, .. } => {
                if let (Some(rp), Some(xtp)) = (&self.r_prev, &self.xt_prev) {
                    let dv: Vec<f64> = r.iter().zip(rp).map(|(a, b)| a - b).collect();
                    if dot(&dv, &dv).sqrt() <= STALLED * dot(&r, &r).sqrt() {
                        self.v_cur.clear();
                        self.w_cur.clear();
                        self.restarts += 1;
                        self.r_prev = Some(r.clone());
                        self.xt_prev = Some(xt.to_vec());
                        return relax(x, &r, omega0);
                    }
                    self.v_cur.push(dv);
                    self.w_cur
                        .push(xt.iter().zip(xtp).map(|(a, b)| a - b).collect());
                }
                // Newest first: this window's, then past windows'.
                let mut v: Vec<&[f64]> = Vec::new();
                let mut w: Vec<&[f64]> = Vec::new();
                for (vc, wc) in self.v_cur.iter().zip(&self.w_cur).rev() {
                    v.push(vc);
                    w.push(wc);
                }
                for (vp, wp) in self.past.iter().rev() {
                    for (vc, wc) in vp.iter().zip(wp).rev() {
                        v.push(vc);
                        w.push(wc);
                    }
                }
                match least_squares(&v, &r, filter) {
                    Some((alpha, kept, dropped)) => {
                        self.filtered = dropped;
                        let mut out = xt.to_vec();
                        for (a, &j) in alpha.iter().zip(&kept) {
                            for (o, wv) in out.iter_mut().zip(w[j]) {
                                *o += a * wv;
                            }
                        }
                        out
                    }
                    None => relax(x, &r, omega0),
                }
            }
            Method::IqnImvj { omega0, filter } => {
                // The window's first update came from J_prev alone; if the
                // residual grew, J_prev is wrong here (the flow changed since
                // the windows it was built from): drop it, and this window
                // goes on as IQN-ILS without reuse.
                if let Some(r1) = self.jac_trial.take() {
                    if dot(&r, &r).sqrt() > r1 {
                        self.jac.clear();
                        self.jacobian_resets += 1;
                    }
                }
                if let (Some(rp), Some(xtp)) = (&self.r_prev, &self.xt_prev) {
                    let dv: Vec<f64> = r.iter().zip(rp).map(|(a, b)| a - b).collect();
                    let z = self.jac_times(&dv).unwrap_or_default();
                    self.v_cur.push(dv);
                    self.w_cur
                        .push(xt.iter().zip(xtp).map(|(a, b)| a - b).collect());
                    self.z_cur.push(z);
                }
                // x̃ − J_prev r, plus (W − Z) α from this window's columns.
                let jr = self.jac_times(&r);
                if jr.is_some() && self.v_cur.is_empty() {
                    self.jac_trial = Some(dot(&r, &r).sqrt());
                }
                let mut out: Vec<f64> = match &jr {
                    Some(jr) => xt.iter().zip(jr).map(|(a, b)| a - b).collect(),
                    None => xt.to_vec(),
                };
                let v: Vec<&[f64]> = self.v_cur.iter().rev().map(Vec::as_slice).collect();
                match least_squares(&v, &r, filter) {
                    Some((alpha, kept, dropped)) => {
                        self.filtered = dropped;
                        let m = self.v_cur.len();
                        for (a, &j) in alpha.iter().zip(&kept) {
                            let k = m - 1 - j;
                            let z = self.z_cur[k].as_slice();
                            for (i, (o, wv)) in out.iter_mut().zip(&self.w_cur[k]).enumerate() {
                                *o += a * (wv - z.get(i).copied().unwrap_or(0.0));
                            }
                        }
                        out
                    }
                    None if jr.is_some() => out,
                    None => relax(x, &r, omega0),
                }
            }
        };
        self.r_prev = Some(r);
        self.xt_prev = Some(xt.to_vec());
        out
    }
}

fn relax(x: &[f64], r: &[f64], omega: f64) -> Vec<f64> {
    x.iter().zip(r).map(|(a, b)| a + omega * b).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Modified Gram–Schmidt QR of the columns `v` with a filter: a column
/// whose orthogonal part is below `filter` × its norm is dropped. Returns
/// Q's columns, R's columns (column j has length j + 1) and the indices of
/// the kept columns; None when no column is left.
#[allow(clippy::type_complexity)]
fn qr_filtered(v: &[&[f64]], filter: f64) -> Option<(Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<usize>)> {
    let mut q: Vec<Vec<f64>> = Vec::new();
    let mut rmat: Vec<Vec<f64>> = Vec::new();
    let mut kept = Vec::new();
    for (j, col) in v.iter().enumerate() {
        let norm0 = dot(col, col).sqrt();
        if norm0 == 0.0 || !norm0.is_finite() {
            continue;
        }
        let mut u = col.to_vec();
        let mut rc = Vec::with_capacity(q.len() + 1);
        for qi in &q {
            let c = dot(qi, &u);
            for (a, b) in u.iter_mut().zip(qi) {
                *a -= c * b;
            }
            rc.push(c);
        }
        let nu = dot(&u, &u).sqrt();
        if nu < filter * norm0 {
            continue;
        }
        for a in u.iter_mut() {
            *a /= nu;
        }
        rc.push(nu);
        q.push(u);
        rmat.push(rc);
        kept.push(j);
    }
    if kept.is_empty() {
        None
    } else {
        Some((q, rmat, kept))
    }
}

/// Solve `min |V α + r|` by the filtered QR of [`qr_filtered`]. Returns the
/// coefficients, the indices of the kept columns and how many were
/// dropped; None when no column is left.
fn least_squares(v: &[&[f64]], r: &[f64], filter: f64) -> Option<(Vec<f64>, Vec<usize>, usize)> {
    let (q, rmat, kept) = qr_filtered(v, filter)?;
    let dropped = v.len() - kept.len();
    // R α = −Qᵀ r, back substitution.
    let k = kept.len();
    let b: Vec<f64> = q.iter().map(|qi| -dot(qi, r)).collect();
    let mut alpha = vec![0.0; k];
    for i in (0..k).rev() {
        let mut s = b[i];
        for (jj, a) in alpha.iter().enumerate().skip(i + 1) {
            s -= rmat[jj][i] * a;
        }
        alpha[i] = s / rmat[i][i];
    }
    Some((alpha, kept, dropped))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear fixed-point map H(x) = A x + b with a contraction factor
    /// that makes plain iteration diverge (like strong added mass):
    /// the accelerations must converge to the exact fixed point x* = (I − A)⁻¹ b.
    fn h(x: &[f64]) -> Vec<f64> {
        // A = diag(-1.8, -0.5, -2.5) rotated a little; b = (1, 2, 3).
        let a = [[-1.8, 0.1, 0.0], [0.1, -0.5, 0.2], [0.0, 0.2, -2.5]];
        let b = [1.0, 2.0, 3.0];
        (0..3)
            .map(|i| (0..3).map(|j| a[i][j] * x[j]).sum::<f64>() + b[i])
            .collect()
    }

    fn solve(method: Method) -> (usize, Vec<f64>) {
        let mut acc = Accelerator::new(method);
        acc.start_window();
        let mut x = vec![0.0; 3];
        for k in 1..=200 {
            let xt = h(&x);
            let r: f64 = xt
                .iter()
                .zip(&x)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            if r < 1e-10 {
                return (k, x);
            }
            x = acc.next(&x, &xt);
        }
        (usize::MAX, x)
    }

    /// x* solves (I − A) x = b, computed independently by Cramer's rule.
    fn exact() -> Vec<f64> {
        let m = [[2.8, -0.1, 0.0], [-0.1, 1.5, -0.2], [0.0, -0.2, 3.5]];
        let b = [1.0, 2.0, 3.0];
        let det = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det(m);
        (0..3)
            .map(|c| {
                let mut mc = m;
                for r in 0..3 {
                    mc[r][c] = b[r];
                }
                det(mc) / d
            })
            .collect()
    }

    #[test]
    fn plain_iteration_diverges_constant_small_omega_converges() {
        let (k, _) = solve(Method::Constant { omega: 1.0 });
        assert_eq!(k, usize::MAX, "ω = 1 must diverge for |λ| > 1");
        let (k, x) = solve(Method::Constant { omega: 0.3 });
        assert!(k < 200);
        for (a, b) in x.iter().zip(exact()) {
            assert!((a - b).abs() < 1e-8);
        }
    }

    #[test]
    fn aitken_and_iqn_converge_fast() {
        let (ka, xa) = solve(Method::Aitken { omega0: 0.1 });
        let (ki, xi) = solve(Method::IqnIls {
            omega0: 0.1,
            reuse: 0,
            filter: 1e-10,
        });
        let ex = exact();
        for i in 0..3 {
            assert!((xa[i] - ex[i]).abs() < 1e-8);
            assert!((xi[i] - ex[i]).abs() < 1e-8);
        }
        // IQN-ILS on a 3-dimensional linear map is exact after 3 columns + 1.
        assert!(ki <= 6, "IQN-ILS took {ki}");
        assert!(ka < 60, "Aitken took {ka}");
    }

    /// An IQN-ILS update that gets back the residual of the input before
    /// it (a solver that returns the same output for the same input) drops
    /// the window's columns and relaxes, instead of landing on that input
    /// again with a secant column of rounding.
    #[test]
    fn a_stalled_iqn_update_restarts_with_a_relaxation_step() {
        let mut acc = Accelerator::new(Method::IqnIls {
            omega0: 0.5,
            reuse: 0,
            filter: 1e-10,
        });
        acc.start_window();
        let x0 = vec![0.0; 3];
        let x1 = acc.next(&x0, &h(&x0));
        let x2 = acc.next(&x1, &h(&x1));
        let _ = acc.next(&x2, &h(&x2));
        assert_eq!(acc.restarts, 0);
        let again = acc.next(&x2, &h(&x2));
        assert_eq!(acc.restarts, 1);
        let want: Vec<f64> = x2
            .iter()
            .zip(h(&x2))
            .map(|(x, hx)| x + 0.5 * (hx - x))
            .collect();
        assert_eq!(again, want);
        // The iteration goes on from there to the fixed point.
        let mut x = again;
        for _ in 0..50 {
            x = acc.next(&x, &h(&x));
        }
        let err: f64 = x.iter().zip(exact()).map(|(a, b)| (a - b).abs()).sum();
        assert!(err < 1e-9, "{x:?}");
    }

    /// One window of four iterations of `h` from 0.
    fn four_iterations(acc: &mut Accelerator) {
        acc.start_window();
        let mut x = vec![0.0; 3];
        for _ in 0..4 {
            let xt = h(&x);
            x = acc.next(&x, &xt);
        }
        acc.end_window();
    }

    #[test]
    fn iqn_reuse_makes_next_window_converge_in_one_step() {
        let mut acc = Accelerator::new(Method::IqnIls {
            omega0: 0.1,
            reuse: 4,
            filter: 1e-10,
        });
        // Four iterations give three independent secant columns, enough for
        // the 3-dimensional linear map.
        four_iterations(&mut acc);
        // Same linear map next window, from another start: the reused
        // Jacobian gives the fixed point at the first update.
        acc.start_window();
        let x0 = vec![5.0, -1.0, 2.0];
        let x1 = acc.next(&x0, &h(&x0));
        for (a, b) in x1.iter().zip(exact()) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    /// A resumed run whose scene changed the method: reuse 0 (or another
    /// method) drops the past windows' columns, so the first update of the
    /// next window is a relaxation step, not the reused Jacobian's.
    #[test]
    fn a_changed_method_keeps_past_columns_up_to_its_reuse() {
        let iqn = |reuse| Method::IqnIls {
            omega0: 0.1,
            reuse,
            filter: 1e-10,
        };
        let mut acc = Accelerator::new(iqn(4));
        four_iterations(&mut acc);
        four_iterations(&mut acc);
        assert_eq!(acc.past.len(), 2);
        assert_eq!(acc.clone().with_method(iqn(4)).past.len(), 2);
        assert_eq!(acc.clone().with_method(iqn(1)).past.len(), 1);
        assert_eq!(acc.clone().with_method(iqn(1)).method(), &iqn(1));
        let mut none = acc.clone().with_method(iqn(0));
        assert!(none.past.is_empty());
        none.start_window();
        let x0 = vec![5.0, -1.0, 2.0];
        let x1 = none.next(&x0, &h(&x0));
        let relaxed = relax(
            &x0,
            &h(&x0)
                .iter()
                .zip(&x0)
                .map(|(a, b)| a - b)
                .collect::<Vec<_>>(),
            0.1,
        );
        assert_eq!(x1, relaxed);
        let aitken = acc.with_method(Method::Aitken { omega0: 0.5 });
        assert!(aitken.past.is_empty());
    }

    #[test]
    fn imvj_converges_in_the_first_window_like_iqn_ils() {
        let (k, x) = solve(Method::IqnImvj {
            omega0: 0.1,
            filter: 1e-10,
        });
        for (a, b) in x.iter().zip(exact()) {
            assert!((a - b).abs() < 1e-8);
        }
        assert!(k <= 6, "IQN-IMVJ took {k}");
    }

    /// The Jacobian, not the fixed point, is carried over: after one window
    /// of `h` (three independent columns), a window of the same linear part
    /// with another constant, H₂(x) = A x + b₂, is solved by the first
    /// update from any start. x₂* = (I − A)⁻¹ b₂ is checked by putting it
    /// back into H₂.
    #[test]
    fn imvj_carries_the_inverse_jacobian_to_the_next_window() {
        let mut acc = Accelerator::new(Method::IqnImvj {
            omega0: 0.1,
            filter: 1e-10,
        });
        four_iterations(&mut acc);
        let b2 = [-4.0, 0.5, 7.0];
        let h2 = |x: &[f64]| -> Vec<f64> {
            let hx = h(x);
            let b = [1.0, 2.0, 3.0];
            (0..3).map(|i| hx[i] - b[i] + b2[i]).collect()
        };
        acc.start_window();
        let x0 = vec![5.0, -1.0, 2.0];
        let x1 = acc.next(&x0, &h2(&x0));
        let back = h2(&x1);
        for (a, b) in x1.iter().zip(&back) {
            assert!((a - b).abs() < 1e-9, "H2(x1) = {back:?}, x1 = {x1:?}");
        }
        // IQN-ILS without reuse starts the same window with a relaxation
        // step, which does not get there.
        let mut ils = Accelerator::new(Method::IqnIls {
            omega0: 0.1,
            reuse: 0,
            filter: 1e-10,
        });
        four_iterations(&mut ils);
        ils.start_window();
        let y1 = ils.next(&x0, &h2(&x0));
        let back = h2(&y1);
        assert!(y1.iter().zip(&back).any(|(a, b)| (a - b).abs() > 1e-3));
    }

    /// A carried Jacobian that makes the first residual of a window grow is
    /// dropped: after a window of `h`, a window of H₃(x) = 2x + b₃ (plain
    /// iteration diverges, and `h`'s Jacobian points the wrong way: the
    /// residual goes from 7.16 to 9.89, computed independently). The second
    /// update is then IQN-ILS's from the same two iterates, and the window
    /// converges to H₃'s fixed point x₃* = −b₃.
    #[test]
    fn imvj_drops_a_carried_jacobian_that_makes_the_residual_grow() {
        let mut acc = Accelerator::new(Method::IqnImvj {
            omega0: 0.1,
            filter: 1e-10,
        });
        four_iterations(&mut acc);
        let b3 = [1.0, -2.0, 0.5];
        let h3 = |x: &[f64]| -> Vec<f64> { (0..3).map(|i| 2.0 * x[i] + b3[i]).collect() };
        let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
        let res = |x: &[f64]| {
            let hx = h3(x);
            norm(&hx.iter().zip(x).map(|(a, b)| a - b).collect::<Vec<_>>())
        };
        acc.start_window();
        let x0 = vec![5.0, -1.0, 2.0];
        let x1 = acc.next(&x0, &h3(&x0));
        assert!(res(&x1) > res(&x0));
        assert_eq!(acc.jacobian_resets, 0);
        let x2 = acc.next(&x1, &h3(&x1));
        assert_eq!(acc.jacobian_resets, 1);
        let mut ils = Accelerator::new(Method::IqnIls {
            omega0: 0.1,
            reuse: 0,
            filter: 1e-10,
        });
        ils.start_window();
        let _ = ils.next(&x0, &h3(&x0));
        assert_eq!(ils.next(&x1, &h3(&x1)), x2);
        let mut x = x2;
        for _ in 0..10 {
            if res(&x) < 1e-10 {
                break;
            }
            x = acc.next(&x, &h3(&x));
        }
        for (a, b) in x.iter().zip(&b3) {
            assert!((a + b).abs() < 1e-8, "{x:?}");
        }
    }

    #[test]
    fn filter_drops_dependent_columns() {
        let a = [1.0, 0.0, 0.0];
        let b = [2.0, 0.0, 1e-14];
        let (_, kept, dropped) = least_squares(&[&a, &b], &[1.0, 1.0, 1.0], 1e-8).unwrap();
        assert_eq!(kept, vec![0]);
        assert_eq!(dropped, 1);
    }
}

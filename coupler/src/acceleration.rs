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
}

impl Accelerator {
    pub fn new(method: Method) -> Self {
        let omega = match method {
            Method::Constant { omega } => omega,
            Method::Aitken { omega0 } | Method::IqnIls { omega0, .. } => omega0,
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
        self.v_cur.clear();
        self.w_cur.clear();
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
                    self.v_cur
                        .push(r.iter().zip(rp).map(|(a, b)| a - b).collect());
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

/// Solve `min |V α + r|` by modified Gram–Schmidt QR with a filter: a column
/// whose orthogonal part is below `filter` × its norm is dropped. Returns
/// the coefficients, the indices of the kept columns and how many were
/// dropped; None when no column is left.
fn least_squares(v: &[&[f64]], r: &[f64], filter: f64) -> Option<(Vec<f64>, Vec<usize>, usize)> {
    let mut q: Vec<Vec<f64>> = Vec::new();
    let mut rmat: Vec<Vec<f64>> = Vec::new(); // column j of R (length = its index + 1)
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
        return None;
    }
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
    fn filter_drops_dependent_columns() {
        let a = [1.0, 0.0, 0.0];
        let b = [2.0, 0.0, 1e-14];
        let (_, kept, dropped) = least_squares(&[&a, &b], &[1.0, 1.0, 1.0], 1e-8).unwrap();
        assert_eq!(kept, vec![0]);
        assert_eq!(dropped, 1);
    }
}

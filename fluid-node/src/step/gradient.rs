//! The pressure gradient, eq. 2 of Zhang & Wan (2019), and the correction
//! that ends the projection step:
//!
//! ⟨∇P⟩_i = d/n0 Σ_{j≠i} (P_j − P̂_i) (r_j − r_i) / |r_j − r_i|² W,
//!
//! V^{n+1} = V* − Δt/ρ ∇P,  r^{n+1} = r* + Δt (V^{n+1} − V*).
//!
//! P̂_i is the neighbourhood minimum (Koshizuka & Oka 1996; stabilization
//! `gradient = "min"`, the default), or −P_i for eq. 2 as printed (P_j +
//! P_i, `"sum"`). With `gradient_correction` the sum is multiplied by the
//! inverse of the moment matrix A = (1/n0) Σ W r̂⊗r̂, exact for linear
//! fields also where the support is truncated; eq. 2's d/n0 where A is
//! near singular. Boundary particles at P = 0 can be left out
//! (`gradient_skips_zero_pressure_walls`). Polygon walls add their virtual
//! points' share ([`super::wall_weight`]); P̂_i is the fluid's minimum.

use super::wall_weight::{Polygons, Virtual, WallSums};
use crate::config::GradientForm;
use crate::geometry::Kind;
use crate::neighbors::Neighbors;
use crate::params::Params;
use crate::vec3::{dot3, sub};
use rayon::prelude::*;

/// A particle's polygon walls: the walls, its sums, its V* and its gap
/// speed ([`super::wall_weight::Virtual`]).
pub(crate) type WallPart<'a> = (&'a Polygons, &'a WallSums, &'a [f64; 3], &'a f64);

/// The form of eq. 2 in use.
pub(crate) struct Gradient {
    min_form: bool,
    corrected: bool,
    skip_zero: bool,
    dim: usize,
    n0: f64,
    /// d/n0.
    gcoef: f64,
    tiny: f64,
    /// ρ/Δt and ρ g, of the polygon walls' virtual pressures, and whether
    /// those are clamped at 0.
    rho_dt: f64,
    rho_g: [f64; 3],
    clamp: bool,
}

impl Gradient {
    pub(crate) fn new(p: &Params, dt: f64) -> Self {
        let st = &p.stabilization;
        Self {
            min_form: st.gradient == GradientForm::Min,
            corrected: st.gradient_correction,
            skip_zero: st.gradient_skips_zero_pressure_walls,
            dim: p.dim,
            n0: p.rn.n0,
            gcoef: p.dim as f64 / p.rn.n0,
            tiny: 1e-12 * p.l0 * p.l0,
            rho_dt: p.rho / dt,
            rho_g: p.g.map(|g| p.rho * g),
            clamp: st.clamp_negative_pressure,
        }
    }

    /// ∇P at particle i from its list `nbrs`, the pairs' W `wrow` (−1
    /// beyond re), the positions `pos` and the pressures `pres`, plus the
    /// polygon walls' share `wall` ([`super::wall_weight`]).
    #[inline(always)]
    pub(crate) fn at(
        &self,
        i: usize,
        (nbrs, wrow): (&[u32], &[f64]),
        (kind, pos, pres): (&[Kind], &[[f64; 3]], &[f64]),
        wall: Option<WallPart<'_>>,
    ) -> [f64; 3] {
        let phat = self.p_hat(i, (nbrs, wrow), (kind, pres));
        let (mut g, mut m) = self.raw_sum(i, (nbrs, wrow), (kind, pos, pres), phat);
        if let Some((w, ws, vstar, gap)) = wall.filter(|(_, ws, _, _)| ws.z > 0.0) {
            let virt = Virtual {
                vstar: *vstar,
                p_i: pres[i],
                rho_dt: self.rho_dt,
                rho_g: self.rho_g,
                clamp: self.clamp,
                gap_speed: *gap,
            };
            let gw = w.gradient_sum(&pos[i], pres[i] - phat, &virt);
            for a in 0..3 {
                g[a] += gw[a];
            }
            if self.corrected {
                for (row, wrow) in m.iter_mut().zip(&ws.m).take(self.dim) {
                    for (e, we) in row.iter_mut().zip(wrow).take(self.dim) {
                        *e += we;
                    }
                }
            }
        }
        match self
            .corrected
            .then(|| corrected_gradient(&m, &g, self.dim, self.n0))
            .flatten()
        {
            Some(gc) => gc,
            None => g.map(|ga| ga * self.gcoef),
        }
    }

    /// Does neighbour j drop out (a boundary particle at P = 0 with
    /// `gradient_skips_zero_pressure_walls`)?
    #[inline(always)]
    fn skip(&self, j: usize, kind: &[Kind], pres: &[f64]) -> bool {
        self.skip_zero && kind[j] != Kind::Fluid && pres[j] == 0.0
    }

    /// P̂_i: the neighbourhood minimum, or −P_i for the "sum" form.
    #[inline(always)]
    fn p_hat(
        &self,
        i: usize,
        (nbrs, wrow): (&[u32], &[f64]),
        (kind, pres): (&[Kind], &[f64]),
    ) -> f64 {
        if !self.min_form {
            return -pres[i];
        }
        let mut m = pres[i];
        for (&w, &j) in wrow.iter().zip(nbrs) {
            // Within re: W > −0.5 (about 0, of either sign, at r ≈ re);
            // −1 is stored beyond.
            if w > -0.5 && !self.skip(j as usize, kind, pres) {
                m = m.min(pres[j as usize]);
            }
        }
        m
    }

    /// Σ (P_j − P̂_i) r_ij/|r_ij|² W and n0 × the moment matrix A (A = I/d
    /// on a full support; only with `gradient_correction`).
    #[inline(always)]
    fn raw_sum(
        &self,
        i: usize,
        (nbrs, wrow): (&[u32], &[f64]),
        (kind, pos, pres): (&[Kind], &[[f64; 3]], &[f64]),
        phat: f64,
    ) -> ([f64; 3], [[f64; 3]; 3]) {
        let pi = pos[i];
        let mut g = [0.0; 3];
        let mut m = [[0.0; 3]; 3];
        for (&w, &j) in wrow.iter().zip(nbrs) {
            let j = j as usize;
            if w <= 0.0 || self.skip(j, kind, pres) {
                continue;
            }
            let d = sub(&pos[j], &pi);
            let r2 = dot3(&d, &d);
            if r2 > self.tiny {
                let k = (pres[j] - phat) / r2 * w;
                g[0] += d[0] * k;
                g[1] += d[1] * k;
                g[2] += d[2] * k;
                if self.corrected {
                    let kw = w / r2;
                    for (a, row) in m.iter_mut().enumerate().take(self.dim) {
                        for (b, e) in row.iter_mut().enumerate().take(self.dim) {
                            *e += kw * d[a] * d[b];
                        }
                    }
                }
            }
        }
        (g, m)
    }
}

/// Kinds, r*, V* and the pressures of a step.
pub(crate) type StepFields<'a> = (&'a [Kind], &'a [[f64; 3]], &'a [[f64; 3]], &'a [f64]);

/// The correction of every particle: fluid by eq. 2's gradient, the others
/// keep V* and r*. Writes V^{n+1} and r^{n+1}.
pub(crate) fn correct(
    p: &Params,
    (nbrs, wpair, wall): (&Neighbors, &[Vec<f64>], &[WallSums]),
    (surface, start): (&[u8], &[[f64; 3]]),
    (kind, pstar, vstar, pres): StepFields<'_>,
    dt: f64,
    (pos_new, vel_new): (&mut [[f64; 3]], &mut [[f64; 3]]),
) {
    let grad = Gradient::new(p, dt);
    let gaps: Vec<f64> = match &p.polygons {
        Some(w) if p.stabilization.wall_contact_gap => (0..pstar.len())
            .into_par_iter()
            .map(|i| gap_of(w, surface, start, dt, i))
            .collect(),
        _ => Vec::new(),
    };
    let walls = |i: usize| {
        let gap = gaps.get(i).unwrap_or(&0.0);
        Some((p.polygons.as_ref()?, wall.get(i)?, &vstar[i], gap))
    };
    let k_dt = dt / p.rho;
    pos_new
        .par_iter_mut()
        .zip(vel_new.par_iter_mut())
        .enumerate()
        .for_each(|(i, (pn, vn))| {
            if kind[i] != Kind::Fluid {
                *pn = pstar[i];
                *vn = vstar[i];
                return;
            }
            let pi = pstar[i];
            let wrow = nbrs.pair_slice(wpair, i);
            let g = grad.at(i, (nbrs.of(i), wrow), (kind, pstar, pres), walls(i));
            for a in 0..3 {
                let dv = -k_dt * g[a];
                vn[a] = vstar[i][a] + dv;
                pn[a] = pi[a] + dt * dv;
            }
        });
}

/// Particle i's gap speed in the correction ([`Polygons::gap_speed`]):
/// a free-surface particle's, 0 for the others, which touch the wall
/// through the fluid between. The gap is the one at the step's start
/// `start` (r^n), since the correction moves the particle from there:
/// r^{n+1} = r^n + Δt V^{n+1}, so an approach of at most g/Δt ends at the
/// rest distance.
fn gap_of(w: &Polygons, surface: &[u8], start: &[[f64; 3]], dt: f64, i: usize) -> f64 {
    if surface.get(i) == Some(&super::pressure_poisson::SURFACE) {
        w.gap_speed(&start[i], dt)
    } else {
        0.0
    }
}

/// The corrected gradient A⁻¹ (1/n0) Σ (P_j − P̂_i) r_ij w / |r_ij|² with
/// A = (1/n0) Σ w r̂⊗r̂; `m` holds n0 A and `g` the raw sum. Scaled by d so
/// that a full support gives A d = I and eq. 2 exactly. None when det(A d)
/// is below 1/2^d (a splash or a sparse neighbourhood): the caller then
/// uses eq. 2's d/n0.
pub(crate) fn corrected_gradient(
    m: &[[f64; 3]; 3],
    g: &[f64; 3],
    dim: usize,
    n0: f64,
) -> Option<[f64; 3]> {
    let s = dim as f64 / n0;
    if dim == 2 {
        let (a, b, c, d) = (m[0][0] * s, m[0][1] * s, m[1][0] * s, m[1][1] * s);
        let det = a * d - b * c;
        if det.is_nan() || det <= 0.25 {
            return None;
        }
        let (x, y) = (g[0] * s, g[1] * s);
        Some([(d * x - b * y) / det, (a * y - c * x) / det, 0.0])
    } else {
        let a: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| m[i][j] * s));
        let cof = [
            [
                a[1][1] * a[2][2] - a[1][2] * a[2][1],
                a[0][2] * a[2][1] - a[0][1] * a[2][2],
                a[0][1] * a[1][2] - a[0][2] * a[1][1],
            ],
            [
                a[1][2] * a[2][0] - a[1][0] * a[2][2],
                a[0][0] * a[2][2] - a[0][2] * a[2][0],
                a[0][2] * a[1][0] - a[0][0] * a[1][2],
            ],
            [
                a[1][0] * a[2][1] - a[1][1] * a[2][0],
                a[0][1] * a[2][0] - a[0][0] * a[2][1],
                a[0][0] * a[1][1] - a[0][1] * a[1][0],
            ],
        ];
        let det = a[0][0] * cof[0][0] + a[0][1] * cof[1][0] + a[0][2] * cof[2][0];
        if det.is_nan() || det <= 0.125 {
            return None;
        }
        let x = [g[0] * s, g[1] * s, g[2] * s];
        Some(std::array::from_fn(|i| {
            (cof[i][0] * x[0] + cof[i][1] * x[1] + cof[i][2] * x[2]) / det
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::reference;
    use crate::step::testing::{lattice, neighbours_within};

    fn gradient(dim: usize, n0: f64, min_form: bool, corrected: bool) -> Gradient {
        Gradient {
            min_form,
            corrected,
            skip_zero: false,
            dim,
            n0,
            gcoef: dim as f64 / n0,
            tiny: 0.0,
            rho_dt: 0.0,
            rho_g: [0.0; 3],
            clamp: true,
        }
    }

    /// Eq. 2 on a full lattice is exact for a linear field (the lattice's
    /// second moments are isotropic), in both forms (P̂ = neighbourhood
    /// minimum, and P_j + P_i as printed) and with the corrective matrix:
    /// ∇(a·x + 7) = a to 1e-9.
    #[test]
    fn gradient_of_a_linear_field_is_exact_on_a_lattice() {
        for dim in [2, 3] {
            let l0 = 0.05;
            let r = reference(dim, l0, 2.1 * l0);
            let (pos, c) = lattice(dim, 4, l0);
            let nb = neighbours_within(&pos, c, 2.2 * l0);
            let a = [2.0, -1.0, if dim == 3 { 0.5 } else { 0.0 }];
            let pres: Vec<f64> = pos
                .iter()
                .map(|p| a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + 7.0)
                .collect();
            let wrow = weights(&pos, c, &nb, r.re);
            let kind = vec![Kind::Fluid; pos.len()];
            for (min_form, corrected) in [(true, false), (false, false), (true, true)] {
                let g = gradient(dim, r.n0, min_form, corrected).at(
                    c,
                    (&nb, &wrow),
                    (&kind, &pos, &pres),
                    None,
                );
                for k in 0..3 {
                    assert!(
                        (g[k] - a[k]).abs() < 1e-9,
                        "dim {dim} {min_form} {corrected}: {g:?}"
                    );
                }
            }
        }
    }

    /// Where the support is truncated (the half lattice below a free
    /// surface) eq. 2's d/n0 is off for a linear field, and the corrective
    /// matrix restores it to 1e-9. The field rises downwards, as the
    /// hydrostatic pressure does, so that the surface particle is its
    /// neighbourhood's minimum (P̂_i = P_i).
    #[test]
    fn the_corrective_matrix_is_exact_on_a_truncated_support() {
        for dim in [2, 3] {
            let l0 = 0.05;
            let up = dim - 1;
            let r = reference(dim, l0, 2.1 * l0);
            let (full, _) = lattice(dim, 4, l0);
            let pos: Vec<[f64; 3]> = full.into_iter().filter(|p| p[up] <= 1e-12).collect();
            let c = pos
                .iter()
                .position(|p| p.iter().all(|x| x.abs() < 1e-12))
                .unwrap_or(0);
            let nb = neighbours_within(&pos, c, 2.2 * l0);
            let mut a = [0.0; 3];
            a[up] = -3.0;
            let pres: Vec<f64> = pos
                .iter()
                .map(|p| a[0] * p[0] + a[1] * p[1] + a[2] * p[2])
                .collect();
            let wrow = weights(&pos, c, &nb, r.re);
            let kind = vec![Kind::Fluid; pos.len()];
            let plain =
                gradient(dim, r.n0, true, false).at(c, (&nb, &wrow), (&kind, &pos, &pres), None);
            assert!((plain[up] - a[up]).abs() > 0.1, "eq. 2 alone: {plain:?}");
            let g = gradient(dim, r.n0, true, true).at(c, (&nb, &wrow), (&kind, &pos, &pres), None);
            for k in 0..3 {
                assert!((g[k] - a[k]).abs() < 1e-9, "dim {dim}: {g:?}");
            }
        }
    }

    /// Next to the floor of a polygon-wall tank at rest (V* = g Δt), the
    /// fluid lattice above and the walls' virtual points give
    /// eq. 2 of the full lattice: ∇P = ρ g of the hydrostatic field
    /// P = ρ|g|(H − z), to 1e-9 relative, in 2D and 3D.
    #[test]
    fn polygon_walls_complete_the_hydrostatic_gradient() {
        for dim in [2, 3] {
            let l0 = 0.01;
            let up = dim - 1;
            let p = crate::step::testing::params_with(dim, l0, "walls = \"polygons\"");
            let walls = p.polygons.as_ref().expect("polygon walls");
            let r = reference(dim, l0, 2.1 * l0);
            let (full, c0) = lattice(dim, 3, l0);
            let centre = [
                0.1 + 0.5 * l0,
                if dim == 3 { 0.1 + 0.5 * l0 } else { 0.5 * l0 },
                0.5 * l0,
            ];
            let mut x0 = centre;
            x0[up] = 0.5 * l0;
            if dim == 2 {
                x0[2] = 0.0;
            }
            let shifted: Vec<[f64; 3]> = full
                .iter()
                .map(|o| [x0[0] + o[0], x0[1] + o[1], x0[2] + o[2]])
                .collect();
            let keep: Vec<usize> = (0..shifted.len())
                .filter(|&k| shifted[k][up] > 0.0)
                .collect();
            let pos: Vec<[f64; 3]> = keep.iter().map(|&k| shifted[k]).collect();
            let c = keep.iter().position(|&k| k == c0).expect("the centre");
            let hydro = |x: &[f64; 3]| p.rho * 9.81 * (0.3 - x[up]);
            let pres: Vec<f64> = pos.iter().map(hydro).collect();
            let nb = neighbours_within(&pos, c, 2.2 * l0);
            let wrow = weights(&pos, c, &nb, r.re);
            let kind = vec![Kind::Fluid; pos.len()];
            let dt = 1e-4;
            let vstar = p.g.map(|g| g * dt);
            let virt = super::super::wall_weight::Virtual {
                vstar,
                p_i: pres[c],
                rho_dt: p.rho / dt,
                rho_g: p.g.map(|g| p.rho * g),
                clamp: true,
                gap_speed: 0.0,
            };
            let ws = walls.sums(&pos[c], &virt);
            let grad = Gradient::new(&p, dt);
            let g = grad.at(
                c,
                (&nb, &wrow),
                (&kind, &pos, &pres),
                Some((walls, &ws, &vstar, &0.0)),
            );
            let want = p.rho * p.g[up];
            assert!(
                (g[up] - want).abs() < 1e-9 * want.abs(),
                "dim {dim}: {g:?} vs {want}"
            );
            assert!(g[0].abs() < 1e-9 * want.abs());
            let bare = grad.at(c, (&nb, &wrow), (&kind, &pos, &pres), None);
            assert!(
                (bare[up] - want).abs() > 0.1 * want.abs(),
                "without the walls: {bare:?}"
            );
        }
    }

    fn weights(pos: &[[f64; 3]], i: usize, nb: &[u32], re: f64) -> Vec<f64> {
        nb.iter()
            .map(|&j| {
                let d = sub(&pos[j as usize], &pos[i]);
                let w = crate::kernel::w(dot3(&d, &d).sqrt(), re);
                if w > 0.0 {
                    w
                } else {
                    -1.0
                }
            })
            .collect()
    }
}

//! The tank's walls as the fluid meets them: which fluid particles have
//! spilled over the rim, the wall planes that hold fluid particles out of
//! the wall layers (the rigid faces at their inner face, the flexible face
//! at its displaced position), and the faces a particle has passed through.
//!
//! With polygon walls, [`polygon_contact`] keeps the fluid off the walls'
//! surfaces. Otherwise the walls are particles (one wall layer and dummy
//! layers behind it, paper §2.1) and the planes are a safeguard of this code: a fluid
//! particle past the wall particles' plane moves away from them (no
//! approach, so no collision impulse) and their pressure pushes it further
//! out.

use super::wall_weight::Polygons;
use crate::geometry::{Kind, NONE};
use crate::params::Params;
use crate::vec3::dot3;
use rayon::prelude::*;

/// The flexible face's wall particles by their lattice cell across the face
/// (the other axes), so that the wall plane of that face can follow the
/// wall's displacement where a fluid particle meets it.
#[derive(Clone, Debug, Default)]
pub(crate) struct FaceMap {
    /// The axes across the face (one in 2D, two in 3D) and how many.
    across: [usize; 2],
    n_across: usize,
    /// Rest position of cell 0 along each axis across, and the cell counts.
    origin: [f64; 2],
    dims: [usize; 2],
    inv_l0: f64,
    /// Interface index of the wall particle in each cell (NONE: none).
    pub(crate) iface: Vec<u32>,
}

impl FaceMap {
    pub(crate) fn new(p: &Params, rest: &[[f64; 3]], kind: &[Kind], patch: &[u32]) -> Self {
        let Some(fc) = p.face else {
            return Self::default();
        };
        let (ax, _) = fc.axis_side();
        let mut m = Self {
            inv_l0: 1.0 / p.l0,
            ..Default::default()
        };
        for b in (0..p.dim).filter(|&b| b != ax) {
            m.across[m.n_across] = b;
            m.n_across += 1;
        }
        // The face's wall particles: its structure's (part 0), not a body's.
        let on_face = |k: u32| p.interface_parts.get(k as usize).is_none_or(|&s| s == 0);
        let walls: Vec<usize> = (0..rest.len())
            .filter(|&i| kind[i] == Kind::Wall && patch[i] != NONE && on_face(patch[i]))
            .collect();
        if walls.is_empty() {
            return Self::default();
        }
        let mut hi = [f64::NEG_INFINITY; 2];
        m.origin = [f64::INFINITY; 2];
        for &i in &walls {
            for k in 0..m.n_across {
                let x = rest[i][m.across[k]];
                m.origin[k] = m.origin[k].min(x);
                hi[k] = hi[k].max(x);
            }
        }
        m.dims = [1, 1];
        for ((d, h), o) in m.dims.iter_mut().zip(hi).zip(m.origin).take(m.n_across) {
            *d = ((h - o) * m.inv_l0).round() as usize + 1;
        }
        m.iface = vec![NONE; m.dims[0] * m.dims[1]];
        for &i in &walls {
            if let Some(c) = m.cell(&rest[i]) {
                m.iface[c] = patch[i];
            }
        }
        m
    }

    /// The cell nearest to `x` across the face, clamped to the patch's
    /// cells; None more than one cell beyond them (`x` faces the rigid
    /// part of a face with a `tank.flexible_patch`; a whole face's patch
    /// reaches its wall layers' corners within that cell).
    #[inline(always)]
    fn cell(&self, x: &[f64; 3]) -> Option<usize> {
        let mut c = [0usize; 2];
        for k in 0..self.n_across {
            let v = ((x[self.across[k]] - self.origin[k]) * self.inv_l0).round();
            if v < -1.0 || v > self.dims[k] as f64 {
                return None;
            }
            c[k] = if v > 0.0 {
                (v as usize).min(self.dims[k] - 1)
            } else {
                0
            };
        }
        Some(c[0] + self.dims[0] * c[1])
    }

    /// The interface index of the wall particle facing `x`, if any.
    #[inline(always)]
    pub(crate) fn at(&self, x: &[f64; 3]) -> Option<usize> {
        if self.iface.is_empty() {
            return None;
        }
        let k = self.iface[self.cell(x)?];
        (k != NONE).then_some(k as usize)
    }
}

/// Spilled water: below the rim and horizontally beyond the outer face of
/// the tank's boundary layers (it came over the rim). It takes no part in
/// the time step, has P = 0 and is parked once below the tank bottom.
pub(crate) fn spilled(x: &[f64; 3], p: &Params) -> bool {
    let up = p.dim - 1;
    let m = p.layers as f64 * p.l0;
    x[up] < p.hi[up]
        && (0..p.dim)
            .filter(|&a| a != up)
            .any(|a| x[a] < p.lo[a] - m || x[a] > p.hi[a] + m)
}

/// Spilled water below the tank bottom: parked (V* = 0, r* = r^n) and not
/// pushed by dynamic stabilization.
pub(crate) fn parked(x: &[f64; 3], p: &Params) -> bool {
    spilled(x, p) && x[p.dim - 1] < p.lo[p.dim - 1]
}

/// Below the rim and through no wall: within the wall layers' outer faces,
/// the bounds of [`escaped_face`] (the flexible face's outward
/// displacement on that face only). Looser bounds here once flagged a
/// particle that had spilled over the rim and was falling onto the top of a
/// side wall's layer, 0.6 µm outside it, as a wall penetration (3D elastic
/// dam break, t = 1.31 s).
pub(crate) fn inside_tank(x: &[f64; 3], p: &Params, out_disp: f64, half: f64, up: usize) -> bool {
    x[up] < p.hi[up] && escaped_face(x, p, out_disp, half, up).is_none()
}

/// The outer faces of the wall layers on axis `a` (the bottom's on the up
/// axis), the flexible face moved out by `out_disp`.
fn face_bounds(p: &Params, a: usize, out_disp: f64, half: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (p.lo[a] - half, p.hi[a] + half);
    if let Some(fc) = p.face {
        let (fa, max) = fc.axis_side();
        if fa == a {
            if max {
                hi += out_disp;
            } else {
                lo -= out_disp;
            }
        }
    }
    (lo, hi)
}

pub(crate) fn escaped_face(
    x: &[f64; 3],
    p: &Params,
    out_disp: f64,
    half: f64,
    up: usize,
) -> Option<&'static str> {
    const MIN: [&str; 3] = ["x_min", "y_min", "z_min"];
    const MAX: [&str; 3] = ["x_max", "y_max", "z_max"];
    let below_top = x[up] < p.hi[up];
    let horiz_inside = (0..p.dim).filter(|&a| a != up).all(|a| {
        let (lo, hi) = face_bounds(p, a, out_disp, half);
        x[a] >= lo && x[a] <= hi
    });
    if x[up] < face_bounds(p, up, out_disp, half).0 && horiz_inside {
        return Some(MIN[up]);
    }
    if !below_top {
        return None;
    }
    for a in 0..p.dim {
        if a == up {
            continue;
        }
        let (lo, hi) = face_bounds(p, a, out_disp, half);
        if x[a] < lo {
            return Some(MIN[a]);
        }
        if x[a] > hi {
            return Some(MAX[a]);
        }
    }
    None
}

/// The wall planes (with `stabilization.collision` on): a fluid particle
/// inside a wall layer (past the inner face of the tank, not yet past the
/// outer face of the layer) is put back on the inner face and its outward
/// normal velocity is reflected with the restitution. The flexible face's
/// plane (`stabilization.flexible_wall_plane`) follows the wall: it is the
/// inner face moved by the displacement of the wall particle facing the
/// fluid particle, and the velocity into it is reflected relative to that
/// wall particle's velocity.
pub(crate) fn wall_planes(
    p: &Params,
    fmap: &FaceMap,
    (pdisp, pvel): (&[[f64; 3]], &[[f64; 3]]),
    kind: &[Kind],
    pos: &mut [[f64; 3]],
    vel: &mut [[f64; 3]],
) {
    let flex = p.face.map(|fc| fc.axis_side());
    let flex_plane = p.stabilization.flexible_wall_plane && !fmap.iface.is_empty();
    pos.par_iter_mut()
        .zip(vel.par_iter_mut())
        .enumerate()
        .for_each(|(i, (x, v))| {
            if kind[i] != Kind::Fluid {
                return;
            }
            for a in 0..p.dim {
                if !plane_active(p, a, x) {
                    continue;
                }
                // The flexible face's plane where `x` faces its patch; the
                // rigid plane elsewhere on that face (a `flexible_patch`).
                let facing = flex.and(fmap.at(x));
                rigid_planes(p, facing.and(flex), a, x, v);
                if flex_plane && flex.is_some_and(|(fa, _)| fa == a) {
                    if let Some(k) = facing {
                        let max = flex.is_some_and(|(_, m)| m);
                        flexible_plane(p, a, max, (pdisp[k][a], pvel[k][a]), x, v);
                    }
                }
            }
        });
}

/// Does the plane on axis `a` reach `x`? Side walls reach the top of the
/// inner box; the bottom spans the tank with its wall layer.
#[inline(always)]
fn plane_active(p: &Params, a: usize, x: &[f64; 3]) -> bool {
    let up = p.dim - 1;
    let l0 = p.l0;
    if a == up {
        (0..p.dim)
            .filter(|&b| b != up)
            .all(|b| x[b] >= p.lo[b] - l0 && x[b] <= p.hi[b] + l0)
    } else {
        x[up] < p.hi[up]
    }
}

/// The rigid faces' planes on axis `a` (the flexible face `flex` left out).
#[inline(always)]
fn rigid_planes(
    p: &Params,
    flex: Option<(usize, bool)>,
    a: usize,
    x: &mut [f64; 3],
    v: &mut [f64; 3],
) {
    let (e, l0, up) = (p.stabilization.collision_restitution, p.l0, p.dim - 1);
    if flex != Some((a, false)) && x[a] < p.lo[a] && x[a] >= p.lo[a] - l0 {
        x[a] = p.lo[a];
        if v[a] < 0.0 {
            v[a] *= -e;
        }
    }
    if a != up && flex != Some((a, true)) && x[a] > p.hi[a] && x[a] <= p.hi[a] + l0 {
        x[a] = p.hi[a];
        if v[a] > 0.0 {
            v[a] *= -e;
        }
    }
}

/// The flexible face's plane on axis `a` (on the max side if `max`), at the
/// wall's displacement and velocity `(d, vw)` along `a`.
#[inline(always)]
fn flexible_plane(
    p: &Params,
    a: usize,
    max: bool,
    (d, vw): (f64, f64),
    x: &mut [f64; 3],
    v: &mut [f64; 3],
) {
    let (e, l0) = (p.stabilization.collision_restitution, p.l0);
    let face = if max { p.hi[a] } else { p.lo[a] } + d;
    let inside = if max {
        x[a] > face && x[a] <= face + l0
    } else {
        x[a] < face && x[a] >= face - l0
    };
    if inside {
        x[a] = face;
        let rel = v[a] - vw;
        if (max && rel > 0.0) || (!max && rel < 0.0) {
            v[a] = vw - e * rel;
        }
    }
}

/// The polygon walls' contact (with `stabilization.collision` on), in place
/// of the wall particles' collision and planes: a fluid particle closer to
/// a wall surface (the flexible face at its displacement) than the wall
/// collision distance less the half spacing the wall particles sit behind
/// their face, and moving into it (relative to the wall), has that normal
/// velocity reflected with the restitution (the position moved by
/// Δt ΔV, as a collision moves it); one inside the solid, less than a
/// spacing deep, is put back on the surface.
pub(crate) fn polygon_contact(
    p: &Params,
    w: &Polygons,
    kind: &[Kind],
    dt: f64,
    (pos, vel): (&mut [[f64; 3]], &mut [[f64; 3]]),
) {
    let (e, l0) = (p.stabilization.collision_restitution, p.l0);
    let reach = (p.wall_collision_distance() - 0.5 * l0).max(0.0);
    pos.par_iter_mut()
        .zip(vel.par_iter_mut())
        .enumerate()
        .for_each(|(i, (x, v))| {
            if kind[i] != Kind::Fluid || spilled(x, p) {
                return;
            }
            let s = w.depth(x);
            if s <= -reach || s >= l0 {
                return;
            }
            let n = w.surface.normal(x, 1e-3 * l0);
            let vn = dot3(v, &n) - w.wall_speed(x);
            if vn < 0.0 {
                for a in 0..3 {
                    let dv = -(1.0 + e) * vn * n[a];
                    v[a] += dv;
                    x[a] += dt * dv;
                }
            }
            let s = w.depth(x);
            if s > 0.0 && s < l0 {
                for a in 0..3 {
                    x[a] += s * n[a];
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::step::testing::params;

    /// A fluid particle inside the x_min wall layer, moving out, is put
    /// back on the inner face with its normal velocity reflected times the
    /// restitution; one moving in, or beyond the layer, is left alone.
    #[test]
    fn a_particle_in_a_wall_layer_is_put_back_on_the_face() {
        let p = params(2, 0.01);
        let e = p.stabilization.collision_restitution;
        let kind = vec![Kind::Fluid; 3];
        let mut pos = vec![
            [p.lo[0] - 0.4 * p.l0, 0.05, 0.0],
            [p.lo[0] - 0.4 * p.l0, 0.06, 0.0],
            [p.lo[0] - 1.5 * p.l0, 0.07, 0.0],
        ];
        let mut vel = vec![[-1.0, 0.3, 0.0], [0.5, 0.0, 0.0], [-1.0, 0.0, 0.0]];
        let before = (pos.clone(), vel.clone());
        wall_planes(
            &p,
            &FaceMap::default(),
            (&[], &[]),
            &kind,
            &mut pos,
            &mut vel,
        );
        assert_eq!(pos[0], [p.lo[0], 0.05, 0.0]);
        assert_eq!(vel[0], [e, 0.3, 0.0]);
        assert_eq!((pos[1][0], vel[1]), (p.lo[0], before.1[1]));
        assert_eq!((pos[2], vel[2]), (before.0[2], before.1[2]));
    }

    /// Spilled water: below the rim and beyond the boundary layers'
    /// outer face; parked once below the tank bottom.
    #[test]
    fn spilled_and_parked_water() {
        let p = params(2, 0.01);
        let out = p.lo[0] - (p.layers as f64 + 0.5) * p.l0;
        assert!(spilled(&[out, 0.05, 0.0], &p));
        assert!(!spilled(&[0.1, 0.05, 0.0], &p));
        assert!(!parked(&[out, 0.05, 0.0], &p));
        assert!(parked(&[out, p.lo[1] - 0.01, 0.0], &p));
    }
}

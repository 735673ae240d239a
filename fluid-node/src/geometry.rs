//! Particle generation from the scene: an open-top rectangular tank (one wall
//! layer plus dummy layers), water blocks, rigid box obstacles and the
//! flexible wall patch.
//!
//! All particles sit on one lattice: axis a has centres at
//! `origin[a] + (i + 0.5) l0`. The tank's inner cells are `0 <= i < n_a` with
//! `n_a = round(size_a / l0)`; wall particles are the first layer outside
//! (`i = -1` or `i = n_a`), dummies the layers behind. The top is open: the
//! side walls reach the top of the inner box.

use crate::config::{Face, FluidSection};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Kind of particle.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub enum Kind {
    /// Moves, carries pressure.
    Fluid,
    /// Boundary, carries pressure (solves the PPE), does not move unless in the flexible patch.
    Wall,
    /// Boundary, completes the kernel support; pressure copied from its wall parent.
    Dummy,
}

/// Marker for "none" in index arrays.
pub const NONE: u32 = u32::MAX;

/// The generated particle set (in generation order; ids are the indices).
#[derive(Clone, Debug, Default)]
pub struct Generated {
    pub pos: Vec<[f64; 3]>,
    pub kind: Vec<Kind>,
    /// Dummy: id of the wall particle whose pressure it takes; others: own id.
    pub parent: Vec<u32>,
    /// Interface index of flexible-patch particles (wall and the dummies behind it), else NONE.
    pub patch: Vec<u32>,
    /// Number of interface (patch wall) particles.
    pub n_interface: usize,
    /// Cells per axis of the tank interior.
    pub cells: [i64; 3],
}

/// Build the particles of `f` (assumed validated).
pub fn generate(f: &FluidSection) -> Generated {
    let dim = f.dim();
    let l0 = f.spacing;
    let (lo, _hi) = f.tank_box();
    let layers = f.tank.wall_layers as i64;
    let mut n = [1i64; 3];
    for (a, na) in n.iter_mut().enumerate().take(dim) {
        *na = ((f.tank.size[a] / l0).round() as i64).max(2);
    }
    let up = dim - 1;
    let face = f
        .tank
        .flexible_wall
        .as_deref()
        .and_then(|s| Face::parse(s, dim));
    let centre = |idx: [i64; 3]| -> [f64; 3] {
        let mut p = [0.0; 3];
        for a in 0..dim {
            p[a] = lo[a] + (idx[a] as f64 + 0.5) * l0;
        }
        p
    };
    let mut g = Generated {
        cells: n,
        ..Default::default()
    };
    let eps = 1e-9 * l0;

    // Fluid: lattice centres inside a water block and not inside an obstacle.
    let inside = |p: &[f64; 3], min: &[f64], max: &[f64], closed: bool| -> bool {
        (0..dim).all(|a| {
            if closed {
                p[a] >= min[a] - eps && p[a] <= max[a] + eps
            } else {
                p[a] >= min[a] - eps && p[a] < max[a] - eps
            }
        })
    };
    let zr = if dim == 3 { 0..n[2] } else { 0..1 };
    for k in zr.clone() {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let p = centre([i, j, k]);
                let in_water = f.water.iter().any(|b| inside(&p, &b.min, &b.max, false));
                let in_obst = f.obstacle.iter().any(|b| inside(&p, &b.min, &b.max, true));
                if in_water && !in_obst {
                    g.pos.push(p);
                    g.kind.push(Kind::Fluid);
                    g.parent.push(g.pos.len() as u32 - 1);
                    g.patch.push(NONE);
                }
            }
        }
    }

    // Tank boundary.
    let mut at: HashMap<[i64; 3], u32> = HashMap::new();
    let outside = |idx: [i64; 3]| -> i64 {
        let mut d = 0;
        for a in 0..dim {
            let da = if idx[a] < 0 {
                -idx[a]
            } else if idx[a] >= n[a] && a != up {
                idx[a] - n[a] + 1
            } else {
                0
            };
            d = d.max(da);
        }
        d
    };
    let range = |a: usize| -> std::ops::Range<i64> {
        if a >= dim {
            0..1
        } else if a == up {
            -layers..n[a]
        } else {
            -layers..n[a] + layers
        }
    };
    let mut boundary: Vec<([i64; 3], i64)> = Vec::new();
    for k in range(2) {
        for j in range(1) {
            for i in range(0) {
                let idx = [i, j, k];
                let d = outside(idx);
                if d > 0 {
                    boundary.push((idx, d));
                }
            }
        }
    }
    // Walls first (so every dummy's parent exists), then dummies.
    let patch_of = |idx: [i64; 3]| -> Option<bool> {
        // Some(true): patch wall, Some(false): patch dummy, None: not in the patch.
        let fc = face?;
        let (ax, max_side) = fc.axis_side();
        for a in 0..dim {
            if a != ax && !(0..n[a]).contains(&idx[a]) {
                return None;
            }
        }
        let i = idx[ax];
        if max_side {
            if i == n[ax] {
                Some(true)
            } else if i > n[ax] {
                Some(false)
            } else {
                None
            }
        } else if i == -1 {
            Some(true)
        } else if i < -1 {
            Some(false)
        } else {
            None
        }
    };
    let mut iface_of_wall: HashMap<[i64; 3], u32> = HashMap::new();
    for &(idx, d) in boundary.iter().filter(|(_, d)| *d == 1) {
        let id = g.pos.len() as u32;
        g.pos.push(centre(idx));
        g.kind.push(Kind::Wall);
        g.parent.push(id);
        let p = if patch_of(idx) == Some(true) {
            let k = g.n_interface as u32;
            g.n_interface += 1;
            iface_of_wall.insert(idx, k);
            k
        } else {
            NONE
        };
        g.patch.push(p);
        at.insert(idx, id);
        let _ = d;
    }
    for &(idx, _) in boundary.iter().filter(|(_, d)| *d > 1) {
        let mut pidx = idx;
        for a in 0..dim {
            pidx[a] = if a == up {
                pidx[a].max(-1)
            } else {
                pidx[a].clamp(-1, n[a])
            };
        }
        let parent = at.get(&pidx).copied().unwrap_or(NONE);
        let id = g.pos.len() as u32;
        g.pos.push(centre(idx));
        g.kind.push(Kind::Dummy);
        g.parent.push(if parent == NONE { id } else { parent });
        let p = if patch_of(idx) == Some(false) {
            iface_of_wall.get(&pidx).copied().unwrap_or(NONE)
        } else {
            NONE
        };
        g.patch.push(p);
    }

    // Obstacles: lattice centres inside the (closed) box; outer shell wall,
    // floor(re) shells behind it dummy, deeper ones dropped.
    let shells = f.kernel.re_density.floor() as i64;
    for b in &f.obstacle {
        let mut a0 = [0i64; 3];
        let mut a1 = [0i64; 3];
        for a in 0..dim {
            a0[a] = ((b.min[a] - lo[a]) / l0 - 0.5 - 1e-9).ceil() as i64;
            a1[a] = ((b.max[a] - lo[a]) / l0 - 0.5 + 1e-9).floor() as i64;
        }
        let zr = if dim == 3 { a0[2]..=a1[2] } else { 0..=0 };
        let mut shell_ids: HashMap<[i64; 3], u32> = HashMap::new();
        let mut deferred = Vec::new();
        for k in zr {
            for j in a0[1]..=a1[1] {
                for i in a0[0]..=a1[0] {
                    let idx = [i, j, k];
                    let mut s = i64::MAX;
                    let mut best = (0usize, 0i64);
                    for a in 0..dim {
                        let (dl, dh) = (idx[a] - a0[a], a1[a] - idx[a]);
                        if dl < s {
                            s = dl;
                            best = (a, a0[a]);
                        }
                        if dh < s {
                            s = dh;
                            best = (a, a1[a]);
                        }
                    }
                    if s == 0 {
                        let id = g.pos.len() as u32;
                        g.pos.push(centre(idx));
                        g.kind.push(Kind::Wall);
                        g.parent.push(id);
                        g.patch.push(NONE);
                        shell_ids.insert(idx, id);
                    } else if s <= shells {
                        let mut pidx = idx;
                        pidx[best.0] = best.1;
                        deferred.push((idx, pidx));
                    }
                }
            }
        }
        for (idx, pidx) in deferred {
            let id = g.pos.len() as u32;
            let parent = shell_ids.get(&pidx).copied().unwrap_or(id);
            g.pos.push(centre(idx));
            g.kind.push(Kind::Dummy);
            g.parent.push(parent);
            g.patch.push(NONE);
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    fn section(text: &str) -> FluidSection {
        #[derive(serde::Deserialize)]
        struct S {
            fluid: FluidSection,
        }
        let s: S = toml::from_str(text).unwrap();
        s.fluid
    }

    #[test]
    fn counts_2d_tank() {
        let f = section(
            "[fluid]\ndimension = 2\nspacing = 0.1\ndt = 1e-3\ntank = { size = [1.0, 0.5], flexible_wall = \"x_max\" }\n[[fluid.water]]\nmin = [0.0, 0.0]\nmax = [0.4, 0.3]\n",
        );
        let g = generate(&f);
        let nf = g.kind.iter().filter(|k| **k == Kind::Fluid).count();
        assert_eq!(nf, 4 * 3);
        // Walls: bottom 10 + 2 corners + two sides 5 each = 22.
        let nw = g.kind.iter().filter(|k| **k == Kind::Wall).count();
        assert_eq!(nw, 10 + 2 + 5 + 5);
        // Total boundary: (10 + 6) × (5 + 3) − 10 × 5 = 78.
        assert_eq!(g.pos.len() - nf, 16 * 8 - 50);
        assert_eq!(g.n_interface, 5);
        // Every dummy behind the patch points at a patch wall particle.
        for i in 0..g.pos.len() {
            if g.patch[i] != NONE && g.kind[i] == Kind::Dummy {
                let p = g.parent[i] as usize;
                assert_eq!(g.kind[p], Kind::Wall);
                assert_eq!(g.patch[p], g.patch[i]);
            }
            if g.kind[i] == Kind::Dummy {
                assert_eq!(g.kind[g.parent[i] as usize], Kind::Wall);
            }
        }
    }

    #[test]
    fn paper_column_has_15200_particles() {
        let f = section(
            "[fluid]\ndimension = 3\nspacing = 0.03\ndt = 1e-4\ntank = { size = [3.24, 0.6, 1.2] }\n[[fluid.water]]\nmin = [0.0, 0.0, 0.0]\nmax = [1.2, 0.6, 0.57]\n",
        );
        let g = generate(&f);
        let nf = g.kind.iter().filter(|k| **k == Kind::Fluid).count();
        assert_eq!(nf, 15_200);
    }
}

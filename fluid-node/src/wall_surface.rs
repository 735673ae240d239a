//! The rigid walls as surfaces (`fluid.walls = "polygons"`): the solid that
//! bounds the water, given by its signed depth
//!
//! s(x) > 0 inside the solid, s(x) < 0 in the water, |s| the distance to
//! the nearest wall surface (exact for the faces, edges and corners of the
//! boxes the scene is built of).
//!
//! The solid is the tank's shell, the inner box open at the top and wrapped
//! in a wall `thickness` thick, united with the obstacles' boxes and the
//! `[[fluid.mesh]]` solids ([`crate::mesh`]; their depth sampled once on the
//! scene lattice's cell centres around them and interpolated trilinearly,
//! exact on a plane). Its
//! surfaces are the planes the particle walls put their first layer half a
//! spacing behind (the tank's inner faces; an obstacle's box of lattice
//! cells), so both wall models bound the same water.

use crate::config::FluidSection;

/// An axis-aligned box on the used axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

impl Aabb {
    /// Signed distance to the box: > 0 outside, < 0 inside (the first
    /// `dim` axes; an infinite bound leaves its face out).
    fn sdf(&self, x: &[f64; 3], dim: usize) -> f64 {
        let (mut out2, mut inside) = (0.0f64, f64::NEG_INFINITY);
        for ((lo, hi), xa) in self.lo.iter().zip(&self.hi).zip(x).take(dim) {
            let q = (lo - xa).max(xa - hi);
            if q > 0.0 {
                out2 += q * q;
            }
            inside = inside.max(q);
        }
        if out2 > 0.0 {
            out2.sqrt()
        } else {
            inside
        }
    }
}

/// The solid of a scene's rigid walls.
#[derive(Clone, Debug, PartialEq)]
pub struct WallSurface {
    dim: usize,
    /// The tank's inner box, open upwards (its top is +∞).
    inner: Aabb,
    /// The shell's outer box: `thickness` beyond the inner faces, the rim
    /// at the inner box's top.
    outer: Aabb,
    obstacles: Vec<Aabb>,
    /// The meshes' depth on a grid, if the scene has meshes.
    meshes: Option<DepthGrid>,
}

/// A scalar on a regular grid: node k at `origin + k h` on each axis.
#[derive(Clone, Debug, PartialEq)]
struct DepthGrid {
    origin: [f64; 3],
    h: f64,
    dims: [usize; 3],
    values: Vec<f64>,
    /// The value beyond the grid (farther than its margin from the solid).
    outside: f64,
}

impl DepthGrid {
    /// The meshes' depth at the lattice's cell centres over their box and
    /// `margin` around it.
    fn of(meshes: &[crate::mesh::TriMesh], lattice: ([f64; 3], f64), margin: f64) -> Self {
        use rayon::prelude::*;
        let (o, l0) = lattice;
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for m in meshes {
            for a in 0..3 {
                lo[a] = lo[a].min(m.lo[a] - margin);
                hi[a] = hi[a].max(m.hi[a] + margin);
            }
        }
        let mut origin = [0.0; 3];
        let mut dims = [0usize; 3];
        for a in 0..3 {
            let k0 = ((lo[a] - o[a]) / l0 - 0.5).floor();
            let k1 = ((hi[a] - o[a]) / l0 - 0.5).ceil();
            origin[a] = o[a] + (k0 + 0.5) * l0;
            dims[a] = (k1 - k0) as usize + 1;
        }
        let values: Vec<f64> = (0..dims[0] * dims[1] * dims[2])
            .into_par_iter()
            .map(|idx| {
                let (i, j, k) = (
                    idx % dims[0],
                    (idx / dims[0]) % dims[1],
                    idx / (dims[0] * dims[1]),
                );
                let x = [
                    origin[0] + i as f64 * l0,
                    origin[1] + j as f64 * l0,
                    origin[2] + k as f64 * l0,
                ];
                meshes
                    .iter()
                    .map(|m| m.depth(&x))
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        Self {
            origin,
            h: l0,
            dims,
            values,
            outside: -margin,
        }
    }

    /// The trilinear interpolation at `x`.
    fn at(&self, x: &[f64; 3]) -> f64 {
        let mut base = [0usize; 3];
        let mut frac = [0.0; 3];
        for a in 0..3 {
            let u = (x[a] - self.origin[a]) / self.h;
            if !(u >= 0.0 && u <= (self.dims[a] - 1) as f64) {
                return self.outside;
            }
            let b = (u.floor() as usize).min(self.dims[a].saturating_sub(2));
            base[a] = b;
            frac[a] = u - b as f64;
        }
        let mut v = 0.0;
        for corner in 0..8 {
            let mut w = 1.0;
            let mut idx = [0usize; 3];
            for a in 0..3 {
                let up = (corner >> a) & 1;
                idx[a] = (base[a] + up).min(self.dims[a] - 1);
                w *= if up == 1 { frac[a] } else { 1.0 - frac[a] };
            }
            v += w * self.values[idx[0] + self.dims[0] * (idx[1] + self.dims[1] * idx[2])];
        }
        v
    }
}

impl WallSurface {
    /// The walls of `f` (validated): the tank `lo .. hi` (its lattice box)
    /// with a shell `thickness` thick, and the obstacles' cell boxes.
    pub fn new(f: &FluidSection, (lo, hi): ([f64; 3], [f64; 3]), thickness: f64) -> Self {
        let dim = f.dim();
        let up = dim - 1;
        let mut inner = Aabb { lo, hi };
        inner.hi[up] = f64::INFINITY;
        let mut outer = Aabb { lo, hi };
        for a in 0..dim {
            outer.lo[a] -= thickness;
            if a != up {
                outer.hi[a] += thickness;
            }
        }
        let l0 = f.spacing;
        let obstacles = f
            .obstacle
            .iter()
            .map(|b| {
                // The cells whose centres lie in the closed box, as the
                // particle walls fill it.
                let (a0, a1) = crate::geometry::obstacle_cells(b, &lo, l0, dim);
                let mut bx = Aabb {
                    lo: [0.0; 3],
                    hi: [0.0; 3],
                };
                for a in 0..dim {
                    bx.lo[a] = lo[a] + a0[a] as f64 * l0;
                    bx.hi[a] = lo[a] + (a1[a] + 1) as f64 * l0;
                }
                bx
            })
            .collect();
        let meshes = (!f.meshes.is_empty())
            .then(|| DepthGrid::of(&f.meshes, (lo, l0), thickness.max(3.0 * l0)));
        Self {
            dim,
            inner,
            outer,
            obstacles,
            meshes,
        }
    }

    /// The solid's bounding box: the shell's outer box.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        (self.outer.lo, self.outer.hi)
    }

    /// The particle lattice's origin: the tank's inner corner.
    pub fn origin(&self) -> [f64; 3] {
        self.inner.lo
    }

    /// The signed depth s(x) into the solid.
    #[inline]
    pub fn depth(&self, x: &[f64; 3]) -> f64 {
        self.depth_of(x, &self.inner)
    }

    /// The signed depth at `x` with the inner face on axis `a` (the max
    /// side if `max`) moved out of the water by `out` (m): the flexible
    /// face where it has moved to.
    pub fn depth_moved(&self, x: &[f64; 3], (a, max, out): (usize, bool, f64)) -> f64 {
        let mut inner = self.inner;
        if max {
            inner.hi[a] += out;
        } else {
            inner.lo[a] -= out;
        }
        self.depth_of(x, &inner)
    }

    /// The signed depth with the inner box `inner`.
    #[inline]
    fn depth_of(&self, x: &[f64; 3], inner: &Aabb) -> f64 {
        let shell = (-self.outer.sdf(x, self.dim)).min(inner.sdf(x, self.dim));
        let boxes = self
            .obstacles
            .iter()
            .fold(shell, |s, b| s.max(-b.sdf(x, self.dim)));
        match &self.meshes {
            Some(g) => boxes.max(g.at(x)),
            None => boxes,
        }
    }

    /// The unit normal out of the solid (into the water) at `x`: −∇s by
    /// central differences of step `h`. Zero where the gradient vanishes.
    pub fn normal(&self, x: &[f64; 3], h: f64) -> [f64; 3] {
        let mut n = [0.0; 3];
        for a in 0..self.dim {
            let (mut xp, mut xm) = (*x, *x);
            xp[a] += h;
            xm[a] -= h;
            n[a] = (self.depth(&xm) - self.depth(&xp)) / (2.0 * h);
        }
        let len = n.iter().map(|v| v * v).sum::<f64>().sqrt();
        if len > 0.0 {
            n.map(|v| v / len)
        } else {
            n
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tank2d() -> WallSurface {
        WallSurface {
            dim: 2,
            inner: Aabb {
                lo: [0.0, 0.0, 0.0],
                hi: [1.0, f64::INFINITY, 0.0],
            },
            outer: Aabb {
                lo: [-0.1, -0.1, 0.0],
                hi: [1.1, 0.5, 0.0],
            },
            obstacles: vec![Aabb {
                lo: [0.4, 0.0, 0.0],
                hi: [0.6, 0.2, 0.0],
            }],
            meshes: None,
        }
    }

    /// A cube read from STL bounds the same solid as the box obstacle of
    /// the same cells: their depths agree to 1e-6 m (the file's f32) away
    /// from the cube's edges, where the sampled grid is exact (a plane is
    /// linear), and to a tenth of a spacing at its edges.
    #[test]
    fn a_mesh_cube_is_the_box_obstacle() {
        let l0 = 0.02;
        let base = "dimension = 3\nspacing = 0.02\ndt = 1e-4\nwalls = \"polygons\"\n[tank]\nsize = [0.4, 0.4, 0.4]\n";
        let boxed: FluidSection = toml::from_str(&format!(
            "{base}[[obstacle]]\nmin = [0.1, 0.1, 0.0]\nmax = [0.2, 0.3, 0.2]\n"
        ))
        .expect("a section");
        let mut meshed: FluidSection = toml::from_str(base).expect("a section");
        let path = std::env::temp_dir().join(format!("cube-{}.stl", std::process::id()));
        crate::mesh::write_stl(
            &path,
            &crate::mesh::box_triangles([0.1, 0.1, 0.0], [0.2, 0.3, 0.2]),
        )
        .expect("written");
        let at = crate::mesh::Placement {
            scale: 1.0,
            offset: [0.0; 3],
        };
        let m = crate::mesh::TriMesh::load(&path, at, 1e-12, meshed.tank_box()).expect("a cube");
        meshed.meshes.push(m);
        let (lo, hi) = boxed.tank_box();
        let a = WallSurface::new(&boxed, (lo, hi), 3.0 * l0);
        let b = WallSurface::new(&meshed, (lo, hi), 3.0 * l0);
        for x in [
            [0.15, 0.2, 0.25],
            [0.24, 0.2, 0.1],
            [0.15, 0.05, 0.1],
            [0.15, 0.2, 0.15],
        ] {
            let (da, db) = (a.depth(&x), b.depth(&x));
            assert!((da - db).abs() < 1e-6, "{x:?}: box {da}, mesh {db}");
        }
        let edge = [0.23, 0.33, 0.1];
        assert!((a.depth(&edge) - b.depth(&edge)).abs() < 0.1 * l0);
    }

    /// The depth is the distance to the nearest face, edge or corner: in
    /// the water, behind the floor and a side wall, in the corner behind
    /// both (the distance to the edge), over the rim (air) and in the
    /// obstacle.
    #[test]
    fn depth_is_the_signed_distance_to_the_walls() {
        let w = tank2d();
        let near = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(near(w.depth(&[0.2, 0.3, 0.0]), -0.2));
        assert!(near(w.depth(&[0.2, -0.03, 0.0]), 0.03));
        assert!(near(w.depth(&[-0.04, 0.3, 0.0]), 0.04));
        assert!(near(w.depth(&[-0.03, -0.04, 0.0]), 0.05));
        assert!(near(w.depth(&[-0.05, 0.6, 0.0]), -0.1));
        assert!(near(w.depth(&[0.5, 0.15, 0.0]), 0.05));
        assert!(near(w.depth(&[0.3, 0.1, 0.0]), -0.1));
        let n = w.normal(&[0.2, -0.03, 0.0], 1e-4);
        assert!(near(n[0], 0.0) && near(n[1], 1.0), "{n:?}");
        let n = w.normal(&[0.65, 0.1, 0.0], 1e-4);
        assert!(near(n[0], 1.0) && near(n[1], 0.0), "{n:?}");
    }
}

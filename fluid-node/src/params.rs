//! The solver's parameters: the `[fluid]` section's own sub-sections as
//! given, and what the solver derives from the section (dimension, spacing,
//! gravity vector, the kernel's lattice constants, the tank box, the
//! flexible face and its normal).

use crate::config::WallModel;
use crate::config::{gravity, Face, FluidSection, PpeSpec, StabilizationSpec, SurfaceSpec};
use crate::geometry::Generated;
use crate::kernel::{reference, Reference};
use crate::step::wall_weight::Polygons;
use crate::wall_surface::WallSurface;

/// Parameters of the step (SI units).
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub dim: usize,
    /// Particle spacing l0, m.
    pub l0: f64,
    pub rho: f64,
    pub nu: f64,
    pub g: [f64; 3],
    /// The fixed step, or the largest one with `courant`, s.
    pub dt_max: f64,
    pub courant: Option<f64>,
    /// Number density / gradient / divergence radius constants.
    pub rn: Reference,
    /// Laplacian radius constants.
    pub rl: Reference,
    /// `[fluid.ppe]`, `[fluid.surface]`, `[fluid.stabilization]` as given
    /// (distances there are in spacings: see the accessors below).
    pub ppe: PpeSpec,
    pub surface: SurfaceSpec,
    pub stabilization: StabilizationSpec,
    /// A step repeated from the bitwise-same state (an implicit coupling
    /// iterate) recomputes V*, r* and the surface stage only for the wall
    /// patch's particles and the particles that list one (with a flexible
    /// polygon wall, those whose wall sums see its face); the others keep
    /// the previous pass's values, which are the same bit for bit. On by
    /// default; off only to check that claim.
    pub incremental_repeats: bool,
    /// `fluid.reorder_interval`.
    pub reorder: u32,
    /// Tank inner box.
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    pub layers: u32,
    pub face: Option<Face>,
    /// The flexible face's normal into the fluid (zero without one).
    pub normal: [f64; 3],
    pub n_interface: usize,
    /// Each interface particle's normal into the fluid (the face's, or
    /// a flexible body's face nearest to it).
    pub interface_normals: Vec<[f64; 3]>,
    /// Each interface particle's structure (`Generated::iface_part`).
    pub interface_parts: Vec<u32>,
    /// With polygon walls, each interface patch's rest centre on the face
    /// (`Generated::iface_rest`); empty with particle walls.
    pub interface_rest: Vec<[f64; 3]>,
    /// The polygon walls (`fluid.walls = "polygons"`); None: particle walls.
    pub polygons: Option<Polygons>,
}

impl Params {
    /// Derive the parameters of a validated section whose particles `gen` holds.
    pub fn new(f: &FluidSection, gen: &Generated) -> Self {
        let dim = f.dim();
        let l0 = f.spacing;
        let (lo, _) = f.tank_box();
        let mut hi = lo;
        for a in 0..dim {
            hi[a] = lo[a] + gen.cells[a] as f64 * l0;
        }
        let face = f.flexible_face();
        let (rn, rl) = (
            reference(dim, l0, f.kernel.re_density * l0),
            reference(dim, l0, f.kernel.re_laplacian * l0),
        );
        let g = gravity(f);
        let polygons = (f.walls == WallModel::Polygons).then(|| {
            // As thick as the particle walls' layers (at least 1 + floor(re)
            // spacings: deeper than any point in reach).
            let surface = WallSurface::new(f, (lo, hi), f64::from(f.tank.wall_layers) * l0);
            Polygons::new(surface, dim, l0, (rn.re, rl.re))
                .with_flexible_face(&gen.iface_rest, face_normal(face))
        });
        Params {
            dim,
            l0,
            rho: f.density,
            nu: f.viscosity,
            g,
            dt_max: f.dt,
            courant: f.courant,
            rn,
            rl,
            ppe: f.ppe.clone(),
            surface: f.surface.clone(),
            stabilization: f.stabilization.clone(),
            incremental_repeats: true,
            reorder: f.reorder_interval,
            lo,
            hi,
            layers: f.tank.wall_layers,
            face,
            normal: face_normal(face),
            n_interface: gen.n_interface,
            interface_normals: gen.iface_normal.clone(),
            interface_parts: gen.iface_part.clone(),
            interface_rest: gen.iface_rest.clone(),
            polygons,
        }
    }

    /// With polygon walls, the flexible face's patch centres displaced by
    /// `disp` (interface order).
    pub fn patch_points(&self, disp: &[[f64; 3]]) -> Vec<[f64; 3]> {
        self.interface_rest
            .iter()
            .zip(disp)
            .map(|(x, d)| [x[0] + d[0], x[1] + d[1], x[2] + d[2]])
            .collect()
    }

    /// Fluid–fluid collision distance, m.
    pub fn collision_distance(&self) -> f64 {
        self.stabilization.collision_distance * self.l0
    }

    /// Fluid–boundary collision distance, m.
    pub fn wall_collision_distance(&self) -> f64 {
        self.stabilization.wall_collision_distance * self.l0
    }

    /// Dynamic stabilization's reach, m.
    pub fn stabilization_distance(&self) -> f64 {
        self.stabilization.dynamic_stabilization_distance * self.l0
    }
}

/// The unit normal of the flexible face into the fluid (zero without one).
fn face_normal(face: Option<Face>) -> [f64; 3] {
    match face {
        Some(fc) => {
            let (a, max) = fc.axis_side();
            let mut nrm = [0.0; 3];
            nrm[a] = if max { -1.0 } else { 1.0 };
            nrm
        }
        None => [0.0; 3],
    }
}

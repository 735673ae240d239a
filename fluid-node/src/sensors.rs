//! Pressure sensors and force probes on the tank's walls, sampled at a
//! fixed rate into `sensors.csv`.
//!
//! A `sensor` is a transducer's face: its centre on the wall, the normal
//! into the fluid, a diameter or width × height. It reads the fluid's
//! pressure averaged over the face: at sample points spread evenly over it
//! (spacing at most l0/2 and a quarter of the face's size), each point's
//! pressure is the Shepard (normalised kernel) mean of the fluid particles
//! within the kernel radius, each particle's pressure carried to the point
//! hydrostatically,
//!
//! P(x) = Σ_j W(|x_j − x|) max(0, P_j + ρ g·(x − x_j)) / Σ_j W(|x_j − x|)
//! (eq. 1 as the weight),
//!
//! 0 where no fluid particle is in reach, and the face's value is the mean
//! over its points (equal areas). This is the measure of DualSPHysics'
//! MeasureTool (Crespo et al. 2015, Comput. Phys. Commun. 187, 204–216),
//! taken from the fluid, not from the wall particles: a wall particle's PPE
//! row switches on and off as single fluid particles arrive, a Shepard mean
//! over the fluid near the face does not switch. The hydrostatic carry
//! removes the bias of a support that lies on one side of the point (the
//! fluid starts half a spacing off the wall): a floor sensor under water at
//! rest reads ρgH, not ρg(H − z̄) with z̄ the support's mean height (3.3 %
//! low at 20 particles of depth). It is exact at rest and, where the flow
//! accelerates, off by at most ρ(a·(x − x_j)) over the support, a few
//! hundred Pa at the paper's spacing against impacts of ten kPa.
//!
//! A `force` probe is the same face integrated: F = A · mean P, the force of
//! the fluid on the wall along −normal (N; N per metre of depth in 2D), with
//! its impulse ∫F dt since the start (trapezoid over the samples).
//!
//! The face values are evaluated at the end of every step; a sample at t_k
//! = k · `run.sensor_interval` is their linear interpolation between the two
//! step ends around it, so the rows do not depend on the step or on the
//! coupling windows.

use crate::geometry::Kind;
use crate::params::Params;
use crate::probes::KernelMean;
use crate::state::FluidState;
use crate::vec3::dot3;
use rayon::prelude::*;
use scene::{ProbeKind, ProbeSpec, SceneDoc, SceneError};

/// The shape of a sensor's face.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Circle { diameter: f64 },
    Rectangle { width: f64, height: f64 },
}

/// A `sensor` or `force` probe from the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSpec {
    pub name: String,
    pub force: bool,
    pub centre: [f64; 3],
    /// Unit normal into the fluid.
    pub normal: [f64; 3],
    pub shape: Shape,
    pub radius: Option<f64>,
}

/// The `sensor` and `force` probes of a scene, checked.
pub fn sensor_specs(doc: &SceneDoc, specs: &[ProbeSpec]) -> Result<Vec<SensorSpec>, SceneError> {
    let mut out = Vec::new();
    for (i, p) in specs.iter().enumerate() {
        if !p.kind.is_sensor() {
            continue;
        }
        let key = |k: &str| format!("probe[{i}].{k}");
        let centre = p.point(doc, i)?;
        let normal = unit_normal(doc, &key("normal"), p.normal.as_deref())?;
        let size = |k: &str, v: Option<f64>| -> Result<Option<f64>, SceneError> {
            match v {
                Some(x) if !(x.is_finite() && x > 0.0) => {
                    Err(doc.invalid(key(k), "must be a positive length in m"))
                }
                _ => Ok(v),
            }
        };
        let shape = match (
            size("diameter", p.diameter)?,
            size("width", p.width)?,
            size("height", p.height)?,
        ) {
            (Some(d), None, None) => Shape::Circle { diameter: d },
            (None, w, Some(h)) => Shape::Rectangle {
                width: w.unwrap_or(0.0),
                height: h,
            },
            _ => {
                return Err(doc.invalid(
                    key("diameter"),
                    format!(
                    "probe `{}` needs a `diameter`, or a `height` (and in 3D a `width`), not both",
                    p.name
                ),
                ))
            }
        };
        if let Some(r) = p.radius {
            if !(r.is_finite() && r > 0.0) {
                return Err(doc.invalid(key("radius"), "must be positive"));
            }
        }
        out.push(SensorSpec {
            name: p.name.clone(),
            force: p.kind == ProbeKind::Force,
            centre,
            normal,
            shape,
            radius: p.radius,
        });
    }
    Ok(out)
}

/// The probe's `normal` as a unit 3-vector.
fn unit_normal(doc: &SceneDoc, key: &str, n: Option<&[f64]>) -> Result<[f64; 3], SceneError> {
    let n = n.ok_or_else(|| doc.invalid(key, "a sensor needs the normal of its face"))?;
    let v = match n {
        [x, y] => [*x, *y, 0.0],
        [x, y, z] => [*x, *y, *z],
        _ => return Err(doc.invalid(key, format!("needs 2 or 3 values, got {}", n.len()))),
    };
    let len = dot3(&v, &v).sqrt();
    if !(len.is_finite() && len > 0.0) {
        return Err(doc.invalid(key, "must be a finite, non-zero vector"));
    }
    Ok(v.map(|c| c / len))
}

/// One face: its sample points, area and kind.
#[derive(Clone, Debug)]
struct Face {
    points: Vec<[f64; 3]>,
    /// m² (3D) or m (2D, per metre of depth).
    area: f64,
    force: bool,
    radius: f64,
}

/// The sensors of a scene, ready to sample.
#[derive(Clone, Debug, Default)]
pub struct SensorSet {
    faces: Vec<Face>,
    names: Vec<String>,
    interval: f64,
    /// ρ g, of the hydrostatic carry.
    rho_g: [f64; 3],
}

impl SensorSet {
    /// Lay out the faces' sample points; `interval`: `run.sensor_interval`.
    pub fn new(specs: &[SensorSpec], p: &Params, interval: f64) -> Self {
        let mut set = SensorSet {
            interval,
            rho_g: p.g.map(|g| p.rho * g),
            ..Default::default()
        };
        for s in specs {
            let (points, area) = face_points(s, p);
            set.faces.push(Face {
                points,
                area,
                force: s.force,
                radius: s.radius.unwrap_or(p.rn.re),
            });
            set.names.push(s.name.clone());
            if s.force {
                set.names.push(format!("{}_impulse", s.name));
            }
        }
        set
    }

    /// The columns of `sensors.csv` after `t`.
    pub fn columns(&self) -> &[String] {
        &self.names
    }

    pub fn is_empty(&self) -> bool {
        self.faces.is_empty()
    }

    /// Start the sampling state of `s` (at its time, with its pressures).
    pub fn start(&self, s: &mut FluidState) {
        let v = self.face_values(s);
        s.sensor_next = (s.t / self.interval + 1e-9).floor() as u64 + 1;
        s.sensor_prev = v.clone();
        s.sensor_last = v;
        s.sensor_impulse = vec![0.0; self.faces.len()];
    }

    /// After a step from `t0` to the state `s`: the rows of the sample times
    /// in (t0, s.t], appended to `rows` as `t, values…`.
    pub fn sample(&self, s: &mut FluidState, t0: f64, rows: &mut Vec<f64>) {
        if self.faces.is_empty() {
            return;
        }
        let now = self.face_values(s);
        let span = s.t - t0;
        loop {
            let tk = s.sensor_next as f64 * self.interval;
            if tk > s.t * (1.0 + 1e-12) || span <= 0.0 {
                break;
            }
            let a = ((tk - t0) / span).clamp(0.0, 1.0);
            rows.push(tk);
            for (f, face) in self.faces.iter().enumerate() {
                let v = s.sensor_last[f] + a * (now[f] - s.sensor_last[f]);
                if face.force {
                    let prev = s.sensor_prev[f];
                    s.sensor_impulse[f] += 0.5 * (prev + v) * face.area * self.interval;
                    rows.push(v * face.area);
                    rows.push(s.sensor_impulse[f]);
                } else {
                    rows.push(v);
                }
                s.sensor_prev[f] = v;
            }
            s.sensor_next += 1;
        }
        s.sensor_last = now;
    }

    /// Each face's mean pressure at the state `s`, Pa.
    fn face_values(&self, s: &FluidState) -> Vec<f64> {
        if self.faces.is_empty() {
            return Vec::new();
        }
        let re = self.faces.iter().map(|f| f.radius).fold(0.0, f64::max);
        let all = self.faces.iter().flat_map(|f| &f.points);
        let fluid = (&s.pos[..], &s.pressure[..], &s.kind[..]);
        let bins = Bins::around(all, re, fluid);
        self.faces
            .iter()
            .map(|f| {
                let sum: f64 = f
                    .points
                    .par_iter()
                    .map(|x| shepard(x, f.radius, &bins, fluid, &self.rho_g))
                    .sum();
                sum / f.points.len() as f64
            })
            .collect()
    }
}

/// The fluid's pressure at each of `points` as a sensor reads it (the
/// Shepard mean within `re`, each particle's pressure carried there
/// hydrostatically): `fluid` = positions, pressures and kinds, `rho_g` =
/// ρ g. The polygon walls' flexible face reads its patches' pressures so.
pub(crate) fn pressure_at(
    points: &[[f64; 3]],
    re: f64,
    fluid: (&[[f64; 3]], &[f64], &[Kind]),
    rho_g: &[f64; 3],
) -> Vec<f64> {
    if points.is_empty() {
        return Vec::new();
    }
    let bins = Bins::around(points.iter(), re, fluid);
    points
        .par_iter()
        .map(|x| shepard(x, re, &bins, fluid, rho_g))
        .collect()
}

/// The box of the points `points` widened by `re`.
fn reach_box<'a>(points: impl Iterator<Item = &'a [f64; 3]>, re: f64) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for x in points {
        for a in 0..3 {
            lo[a] = lo[a].min(x[a] - re);
            hi[a] = hi[a].max(x[a] + re);
        }
    }
    (lo, hi)
}

/// The fluid particles near the faces, binned in cubes of the kernel
/// radius, so that a sample point visits only the 3 × 3 × 3 cubes around it.
struct Bins {
    lo: [f64; 3],
    inv: f64,
    dims: [usize; 3],
    /// Particle indices by cube, and each cube's start in it.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Bins {
    /// The fluid particles within `re` of the box of `points`.
    fn around<'a>(
        points: impl Iterator<Item = &'a [f64; 3]>,
        re: f64,
        (pos, _, kind): (&[[f64; 3]], &[f64], &[Kind]),
    ) -> Self {
        let (lo, hi) = reach_box(points, re);
        let near: Vec<usize> = (0..pos.len())
            .into_par_iter()
            .filter(|&i| {
                kind[i] == Kind::Fluid && (0..3).all(|a| pos[i][a] >= lo[a] && pos[i][a] <= hi[a])
            })
            .collect();
        Self::new(&near, pos, lo, hi, re)
    }

    fn new(near: &[usize], pos: &[[f64; 3]], lo: [f64; 3], hi: [f64; 3], re: f64) -> Self {
        let inv = 1.0 / re;
        let dims: [usize; 3] = std::array::from_fn(|a| {
            (((hi[a] - lo[a]) * inv).ceil().max(1.0) as usize).min(1 << 10)
        });
        let mut b = Bins {
            lo,
            inv,
            dims,
            start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            items: vec![0; near.len()],
        };
        let cells: Vec<usize> = near.iter().map(|&i| b.cell(&b.coords(&pos[i]))).collect();
        for &c in &cells {
            b.start[c + 1] += 1;
        }
        for c in 0..b.start.len() - 1 {
            b.start[c + 1] += b.start[c];
        }
        let mut fill = b.start.clone();
        for (&i, &c) in near.iter().zip(&cells) {
            b.items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        b
    }

    fn coords(&self, x: &[f64; 3]) -> [usize; 3] {
        std::array::from_fn(|a| {
            (((x[a] - self.lo[a]) * self.inv).max(0.0) as usize).min(self.dims[a] - 1)
        })
    }

    fn cell(&self, c: &[usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Call `f` with each particle in the cubes around `x`.
    fn for_each_around(&self, x: &[f64; 3], mut f: impl FnMut(usize)) {
        let c = self.coords(x);
        let r = |a: usize| c[a].saturating_sub(1)..=(c[a] + 1).min(self.dims[a] - 1);
        for k in r(2) {
            for j in r(1) {
                for i in r(0) {
                    let cell = self.cell(&[i, j, k]);
                    let (a, b) = (self.start[cell] as usize, self.start[cell + 1] as usize);
                    self.items[a..b].iter().for_each(|&p| f(p as usize));
                }
            }
        }
    }
}

/// The Shepard mean of the pressures of the fluid particles around `x`,
/// carried to `x` hydrostatically (`rho_g` = ρ g).
fn shepard(
    x: &[f64; 3],
    re: f64,
    bins: &Bins,
    (pos, pressure, _): (&[[f64; 3]], &[f64], &[Kind]),
    rho_g: &[f64; 3],
) -> f64 {
    let mut mean = KernelMean::default();
    bins.for_each_around(x, |j| {
        let xj = &pos[j];
        mean.add(x, re, xj, carried(pressure[j], xj, x, rho_g))
    });
    mean.value()
}

/// The pressure `p` at `from` carried hydrostatically to `to`,
/// max(0, p + ρ g·(to − from)) (`rho_g` = ρ g).
#[inline]
pub(crate) fn carried(p: f64, from: &[f64; 3], to: &[f64; 3], rho_g: &[f64; 3]) -> f64 {
    (p + dot3(rho_g, &[to[0] - from[0], to[1] - from[1], to[2] - from[2]])).max(0.0)
}

/// The sample points of a face and its area.
fn face_points(s: &SensorSpec, p: &Params) -> (Vec<[f64; 3]>, f64) {
    let (a, b) = tangents(&s.normal, p.dim);
    let (extent_a, extent_b, area) = match (s.shape, p.dim) {
        (Shape::Circle { diameter }, 2) => (diameter, 0.0, diameter),
        (Shape::Rectangle { height, .. }, 2) => (height, 0.0, height),
        (Shape::Circle { diameter }, _) => (
            diameter,
            diameter,
            0.25 * std::f64::consts::PI * diameter * diameter,
        ),
        (Shape::Rectangle { width, height }, _) => (width, height, width * height),
    };
    let circle = matches!(s.shape, Shape::Circle { .. }) && p.dim == 3;
    let size = if p.dim == 3 {
        extent_a.min(extent_b)
    } else {
        extent_a
    };
    let delta = (0.5 * p.l0).min(0.25 * size);
    let cells = |e: f64| ((e / delta).ceil() as usize).max(1);
    let (na, nb) = (
        cells(extent_a),
        if p.dim == 3 { cells(extent_b) } else { 1 },
    );
    let mut pts = Vec::with_capacity(na * nb);
    for i in 0..na {
        for j in 0..nb {
            let u = ((i as f64 + 0.5) / na as f64 - 0.5) * extent_a;
            let v = if p.dim == 3 {
                ((j as f64 + 0.5) / nb as f64 - 0.5) * extent_b
            } else {
                0.0
            };
            if circle && (u * u + v * v).sqrt() > 0.5 * extent_a {
                continue;
            }
            pts.push(std::array::from_fn(|k| s.centre[k] + u * a[k] + v * b[k]));
        }
    }
    if pts.is_empty() {
        pts.push(s.centre);
    }
    (pts, area)
}

/// Two unit tangents of a face with normal `n`: in 2D the in-plane one (and
/// zero); in 3D the horizontal one and the one up the face (for a
/// horizontal face, along x and y).
fn tangents(n: &[f64; 3], dim: usize) -> ([f64; 3], [f64; 3]) {
    if dim == 2 {
        return ([-n[1], n[0], 0.0], [0.0; 3]);
    }
    let up = [0.0, 0.0, 1.0];
    let cross = |x: &[f64; 3], y: &[f64; 3]| -> [f64; 3] {
        [
            x[1] * y[2] - x[2] * y[1],
            x[2] * y[0] - x[0] * y[2],
            x[0] * y[1] - x[1] * y[0],
        ]
    };
    let mut a = cross(&up, n);
    let len = dot3(&a, &a).sqrt();
    if len < 1e-9 {
        a = [1.0, 0.0, 0.0];
    } else {
        a = a.map(|c| c / len);
    }
    let b = cross(n, &a);
    (a, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::step::testing::params;

    /// A 2D water column at rest on a lattice against the wall x = 0, with
    /// the hydrostatic pressure ρg(H − z) at each particle.
    fn column(l0: f64, h: f64) -> FluidState {
        let (nx, nz) = (12, (h / l0).round() as usize);
        let mut pos = Vec::new();
        for k in 0..nz {
            for i in 0..nx {
                pos.push([(i as f64 + 0.5) * l0, (k as f64 + 0.5) * l0, 0.0]);
            }
        }
        let n = pos.len();
        let mut s = FluidState::at_rest(
            pos,
            vec![Kind::Fluid; n],
            ((0..n as u32).collect(), vec![u32::MAX; n]),
            0,
            0,
        );
        s.pressure = s.pos.iter().map(|x| 1000.0 * 9.81 * (h - x[1])).collect();
        s
    }

    fn spec(force: bool, z: f64, shape: Shape) -> SensorSpec {
        SensorSpec {
            name: "s".into(),
            force,
            centre: [0.0, z, 0.0],
            normal: [1.0, 0.0, 0.0],
            shape,
            radius: None,
        }
    }

    /// Submerged by more than the kernel radius, the Shepard mean of a
    /// field linear in z over a support symmetric in z is the field at the
    /// face's points: the sensor reads ρg(H − z) to 1e-9 relative. The
    /// force on the wall's wet height is ρgH²/2 within 1 %: the Shepard
    /// mean is biased only within re of the bottom and of the surface
    /// (one-sided supports) and only at the surface once the pressures are
    /// carried hydrostatically to the points.
    #[test]
    fn a_resting_column_gives_the_hydrostatic_pressure_and_force() {
        let (l0, h) = (0.005, 0.2);
        let p = params(2, l0);
        let s = column(l0, h);
        let z = 0.1;
        let specs = [
            spec(false, z, Shape::Circle { diameter: 0.0042 }),
            spec(
                true,
                0.5 * h,
                Shape::Rectangle {
                    width: 0.0,
                    height: h,
                },
            ),
        ];
        let set = SensorSet::new(&specs, &p, 1e-4);
        assert_eq!(set.columns(), ["s", "s", "s_impulse"]);
        let v = set.face_values(&s);
        let want = 1000.0 * 9.81 * (h - z);
        assert!((v[0] - want).abs() < 1e-9 * want, "{} against {want}", v[0]);
        let force = v[1] * h;
        let f_want = 0.5 * 1000.0 * 9.81 * h * h;
        assert!(
            (force - f_want).abs() < 0.01 * f_want,
            "{force} against {f_want}"
        );
        // Dry: no fluid in reach reads 0.
        let high = SensorSet::new(
            &[spec(false, h + 0.05, Shape::Circle { diameter: 0.004 })],
            &p,
            1e-4,
        );
        assert_eq!(high.face_values(&s)[0], 0.0);
        // At the bottom the support lies above the face: the hydrostatic
        // carry reads ρgH there (to 1e-9), where the plain Shepard mean
        // would read ρg(H − z̄).
        let bottom = SensorSet::new(
            &[spec(false, 0.0, Shape::Circle { diameter: 0.0042 })],
            &p,
            1e-4,
        );
        let pb = bottom.face_values(&s)[0];
        let want_b = 1000.0 * 9.81 * h;
        assert!((pb - want_b).abs() < 1e-9 * want_b, "{pb} against {want_b}");
    }

    /// Samples fall on the grid k · interval, linear in time between the
    /// step ends around them; a force probe's impulse is the trapezoid sum
    /// of its samples.
    #[test]
    fn samples_are_interpolated_between_step_ends() {
        let (l0, h) = (0.005, 0.2);
        let p = params(2, l0);
        let mut s = column(l0, h);
        let full = s.pressure.clone();
        s.pressure.iter_mut().for_each(|x| *x = 0.0);
        let specs = [
            spec(false, 0.1, Shape::Circle { diameter: 0.0042 }),
            spec(
                true,
                0.1,
                Shape::Rectangle {
                    width: 0.0,
                    height: 0.02,
                },
            ),
        ];
        let set = SensorSet::new(&specs, &p, 1e-4);
        // At P = 0 the faces read the clamped hydrostatic carry alone.
        let start = set.face_values(&s);
        set.start(&mut s);
        s.pressure = full;
        s.t = 2.5e-4;
        let mut rows = Vec::new();
        set.sample(&mut s, 0.0, &mut rows);
        let end = set.face_values(&s);
        assert_eq!(rows.len(), 2 * 4);
        for (r, frac) in [(0, 0.4), (1, 0.8)] {
            let row = &rows[4 * r..4 * r + 4];
            assert!((row[0] - (r + 1) as f64 * 1e-4).abs() < 1e-15);
            let v = |k: usize| start[k] + frac * (end[k] - start[k]);
            assert!((row[1] - v(0)).abs() < 1e-9 * end[0]);
            assert!((row[2] - v(1) * 0.02).abs() < 1e-9 * end[1]);
        }
        // Impulse: 0.5 (F0 + F1) Δt + 0.5 (F1 + F2) Δt.
        let (f0, f1, f2) = (start[1] * 0.02, rows[2], rows[6]);
        let want = 0.5 * (f0 + f1) * 1e-4 + 0.5 * (f1 + f2) * 1e-4;
        assert!((rows[7] - want).abs() < 1e-12 * want.abs().max(1.0));
        assert_eq!(s.sensor_next, 3);
        // The next step to 3.5e-4 gives the sample at 3e-4 only.
        rows.clear();
        s.t = 3.5e-4;
        set.sample(&mut s, 2.5e-4, &mut rows);
        assert_eq!(rows.len(), 4);
        assert!((rows[0] - 3e-4).abs() < 1e-15);
    }
}

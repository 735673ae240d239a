//! The `[structure]` scene section (SI units) and its validation. Every key is
//! documented in `deploy/scenes/README.md` under "## [structure]".

use scene::{ProbeSpec, RunSection, SceneDoc, SceneError};
use serde::{Deserialize, Serialize};

/// Plate (3D scenes) or beam (2D scenes).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StructureKind {
    Plate,
    Beam,
}

/// Small-displacement (linear) or geometrically nonlinear kinematics.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Kinematics {
    /// Eqs. 7–16 as printed: K and M constant, deflection along the normal only.
    #[default]
    Linear,
    /// Large displacements: co-rotational beam (`corotational.rs`), von
    /// Kármán plate with membrane displacements (`von_karman.rs`), Newton–
    /// Raphson within each Newmark step (`newton.rs`).
    Nonlinear,
}

/// Support condition of one edge (beam: one end).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EdgeCondition {
    /// w = 0 and zero slope across the edge.
    Clamped,
    /// w = 0 (hinged); the slope across the edge is free.
    SimplySupported,
    /// No constraint.
    #[default]
    Free,
}

/// `[structure.edges]`: the condition of each edge of the rectangle, named by
/// the local coordinate that is constant on it (u = 0 is `u_min`, u = a is
/// `u_max`, ...). Beams use `u_min` (the origin end) and `u_max`.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct Edges {
    #[serde(default)]
    pub u_min: EdgeCondition,
    #[serde(default)]
    pub u_max: EdgeCondition,
    #[serde(default)]
    pub v_min: EdgeCondition,
    #[serde(default)]
    pub v_max: EdgeCondition,
}

/// Time function multiplying a load's `value`.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum TimeFunction {
    /// 1 at all times.
    #[default]
    Constant,
    /// 0 before `start` (s), 1 from `start` on.
    Step {
        #[serde(default)]
        start: f64,
    },
    /// 0 before `start`, rising linearly to 1 over `duration` (s), then 1.
    Ramp {
        #[serde(default)]
        start: f64,
        duration: f64,
    },
    /// sin(2π `frequency` (t − `start`) + `phase`) from `start` on, 0 before.
    Sine {
        frequency: f64,
        #[serde(default)]
        phase: f64,
        #[serde(default)]
        start: f64,
    },
}

impl TimeFunction {
    /// The factor at time `t`.
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            TimeFunction::Constant => 1.0,
            TimeFunction::Step { start } => {
                if t >= start {
                    1.0
                } else {
                    0.0
                }
            }
            TimeFunction::Ramp { start, duration } => ((t - start) / duration).clamp(0.0, 1.0),
            TimeFunction::Sine {
                frequency,
                phase,
                start,
            } => {
                if t >= start {
                    (2.0 * std::f64::consts::PI * frequency * (t - start) + phase).sin()
                } else {
                    0.0
                }
            }
        }
    }
}

/// What a load is.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum LoadKind {
    /// A force `value` (N) along the normal at `position`.
    Point,
    /// A uniform pressure `value` (Pa) along the normal over the whole plate
    /// (beam: a line load `value`·`width`, N/m).
    Pressure,
}

/// `[[structure.load]]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LoadSpec {
    pub kind: LoadKind,
    /// N for point loads, Pa for pressure; positive along the structure's normal.
    pub value: f64,
    /// Point of application (scene coordinates, m); point loads only.
    #[serde(default)]
    pub position: Option<Vec<f64>>,
    /// Time dependence (default constant).
    #[serde(default)]
    pub time: TimeFunction,
}

fn default_origin() -> Vec<f64> {
    vec![0.0, 0.0, 0.0]
}
fn default_u() -> Vec<f64> {
    vec![1.0, 0.0, 0.0]
}
fn default_v() -> Vec<f64> {
    vec![0.0, 1.0, 0.0]
}
fn one() -> f64 {
    1.0
}
fn beta() -> f64 {
    0.25
}
fn gamma() -> f64 {
    0.5
}

/// `[structure]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StructureSection {
    /// The structure's name in a scene with several (`[[structure]]`);
    /// default `structure0`, `structure1`, … by index. Accepted, and
    /// optional, in a single `[structure]` too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `plate` (Kirchhoff, 3D scenes) or `beam` (Euler–Bernoulli, 2D scenes).
    pub kind: StructureKind,
    /// Corner (plate) or first end (beam) in scene coordinates, m. Default origin.
    #[serde(default = "default_origin")]
    pub origin: Vec<f64>,
    /// First in-plane unit axis (beam: its axis, in the x–y plane). Default [1,0,0].
    #[serde(default = "default_u")]
    pub axis_u: Vec<f64>,
    /// Second in-plane unit axis, orthogonal to `axis_u` (plate only). Default [0,1,0].
    #[serde(default = "default_v")]
    pub axis_v: Vec<f64>,
    /// [a, b] along u and v (plate) or [L] (beam), m.
    pub size: Vec<f64>,
    /// Elements along u and v (plate) or [n] (beam).
    pub elements: Vec<usize>,
    /// Thickness h, m.
    pub thickness: f64,
    /// Density ρ, kg/m³.
    pub density: f64,
    /// Young's modulus E, Pa.
    pub youngs_modulus: f64,
    /// Poisson's ratio ν ∈ (−1, 0.5) (plate; unused by the beam). Default 0.3.
    #[serde(default = "nu_default")]
    pub poisson_ratio: f64,
    /// Beam width b (out of plane), m. Default 1 m (per unit depth).
    #[serde(default = "one")]
    pub width: f64,
    /// Rayleigh mass coefficient α1, 1/s (eq. 8). Default 0.
    #[serde(default)]
    pub rayleigh_alpha1: f64,
    /// Rayleigh stiffness coefficient α2, s (eq. 8). Default 0.
    #[serde(default)]
    pub rayleigh_alpha2: f64,
    /// Structure time step, s (a coupling window larger than it is sub-stepped).
    pub dt: f64,
    /// Newmark β (eq. 10). Default 0.25.
    #[serde(default = "beta")]
    pub newmark_beta: f64,
    /// Newmark γ (eq. 9). Default 0.5.
    #[serde(default = "gamma")]
    pub newmark_gamma: f64,
    /// Edge conditions.
    #[serde(default)]
    pub edges: Edges,
    /// Plate element: `bfs` (conforming 16-DOF, default) or `acm` (12-DOF).
    #[serde(default)]
    pub element: crate::element::PlateElementKind,
    /// Applied loads (structure-only scenes; the coupler's forces add to them).
    #[serde(default)]
    pub load: Vec<LoadSpec>,
    /// Threads of the two triangular solves of a step: 1, or 2 (default) to
    /// solve the two independent halves of the elimination tree at once.
    /// The structure solves while the fluid waits for it, so the second core
    /// is free then (60×60 plate, idle machine: 4.30 → 2.16 ms per step).
    #[serde(default = "two")]
    pub solve_threads: usize,
    /// Factorize K̄ (eq. 12) once and reuse it for every step of the same dt
    /// (default true). `false` refactorizes at every step: only to measure
    /// what the reuse saves; the results agree to rounding.
    #[serde(default = "yes")]
    pub reuse_factorization: bool,
    /// `linear` (default: eqs. 7–16) or `nonlinear` (large displacements:
    /// co-rotational beam, von Kármán plate; BFS element only).
    #[serde(default)]
    pub kinematics: Kinematics,
}

fn two() -> usize {
    2
}
fn yes() -> bool {
    true
}

fn nu_default() -> f64 {
    0.3
}

/// A whole structure-only scene with one structure, as a [`crate::Solver`]
/// reads it. Sections owned by other nodes are accepted and ignored. A
/// scene with several structures (`[[structure]]`) is split into one such
/// scene per structure first ([`crate::several::split_scene`]).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StructureScene {
    pub run: RunSection,
    pub structure: StructureSection,
    #[serde(default)]
    pub probe: Vec<ProbeSpec>,
    #[serde(default)]
    pub fluid: Option<toml::Value>,
    #[serde(default)]
    pub coupling: Option<toml::Value>,
    #[serde(default)]
    pub zenoh: Option<toml::Value>,
    #[serde(default)]
    pub output: Option<toml::Value>,
}

/// A validated placement: origin, orthonormal axes u, v and normal n = u × v.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub origin: [f64; 3],
    pub u: [f64; 3],
    pub v: [f64; 3],
    pub n: [f64; 3],
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

impl Frame {
    /// Local (u, v, normal) coordinates of a scene point.
    pub fn local(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        [dot(d, self.u), dot(d, self.v), dot(d, self.n)]
    }
    /// Scene point of local (s, t) in the plane.
    pub fn point(&self, s: f64, t: f64) -> [f64; 3] {
        [
            self.origin[0] + s * self.u[0] + t * self.v[0],
            self.origin[1] + s * self.u[1] + t * self.v[1],
            self.origin[2] + s * self.u[2] + t * self.v[2],
        ]
    }
}

fn vec3(doc: &SceneDoc, key: &str, v: &[f64], allow2: bool) -> Result<[f64; 3], SceneError> {
    if !v.iter().all(|x| x.is_finite()) {
        return Err(doc.invalid(key, "must be finite"));
    }
    match v.len() {
        3 => Ok([v[0], v[1], v[2]]),
        2 if allow2 => Ok([v[0], v[1], 0.0]),
        n => Err(doc.invalid(
            key,
            format!(
                "needs {} coordinates, got {n}",
                if allow2 { "2 or 3" } else { "3" }
            ),
        )),
    }
}

fn unit(doc: &SceneDoc, key: &str, v: [f64; 3]) -> Result<[f64; 3], SceneError> {
    let l = dot(v, v).sqrt();
    if l.is_nan() || l <= 1e-12 {
        return Err(doc.invalid(key, "must be a non-zero vector"));
    }
    if (l - 1.0).abs() > 1e-6 {
        return Err(doc.invalid(key, format!("must be a unit vector (its length is {l})")));
    }
    Ok([v[0] / l, v[1] / l, v[2] / l])
}

impl StructureSection {
    /// Check every value; errors name the dotted key and the reason.
    /// Returns the placement frame.
    pub fn validate(&self, doc: &SceneDoc) -> Result<Frame, SceneError> {
        self.check_material(doc)?;
        self.check_mesh(doc)?;
        let frame = self.placement(doc)?;
        self.check_supports(doc)?;
        self.check_kinematics(doc)?;
        for (i, l) in self.load.iter().enumerate() {
            self.check_load(doc, &frame, i, l)?;
        }
        Ok(frame)
    }

    /// Material, damping and time-integration values: positive h, ρ, E, dt
    /// and width, the plate-only element and ν, non-negative Rayleigh
    /// coefficients, 1 or 2 solve threads, Newmark β and γ in (0, 1).
    fn check_material(&self, doc: &SceneDoc) -> Result<(), SceneError> {
        let pos = |key: &str, v: f64, what: &str| -> Result<(), SceneError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(doc.invalid(
                    format!("structure.{key}"),
                    format!("must be a positive {what}, got {v}"),
                ))
            }
        };
        pos("thickness", self.thickness, "length in m")?;
        pos("density", self.density, "density in kg/m³")?;
        pos("youngs_modulus", self.youngs_modulus, "modulus in Pa")?;
        pos("dt", self.dt, "time step in s")?;
        pos("width", self.width, "length in m")?;
        let is_plate = self.kind == StructureKind::Plate;
        if !is_plate && self.element != crate::element::PlateElementKind::Bfs {
            return Err(doc.invalid("structure.element", "applies to plates only"));
        }
        if is_plate && !(self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5) {
            return Err(doc.invalid(
                "structure.poisson_ratio",
                format!("must lie in (-1, 0.5), got {}", self.poisson_ratio),
            ));
        }
        for (key, v) in [
            ("rayleigh_alpha1", self.rayleigh_alpha1),
            ("rayleigh_alpha2", self.rayleigh_alpha2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(doc.invalid(
                    format!("structure.{key}"),
                    format!("must be a non-negative number, got {v}"),
                ));
            }
        }
        if !(1..=2).contains(&self.solve_threads) {
            return Err(doc.invalid("structure.solve_threads", "must be 1 or 2"));
        }
        if !(self.newmark_gamma > 0.0 && self.newmark_gamma < 1.0) {
            return Err(doc.invalid("structure.newmark_gamma", "must lie in (0, 1) (eq. 9)"));
        }
        if !(self.newmark_beta > 0.0 && self.newmark_beta < 1.0) {
            return Err(doc.invalid("structure.newmark_beta", "must lie in (0, 1) (eq. 10)"));
        }
        Ok(())
    }

    /// Nonlinear kinematics: the plate needs the BFS element (the von Kármán
    /// strains use its w_x, w_y; ACM is offered for the linear model only).
    fn check_kinematics(&self, doc: &SceneDoc) -> Result<(), SceneError> {
        if self.kinematics == Kinematics::Nonlinear
            && self.kind == StructureKind::Plate
            && self.element != crate::element::PlateElementKind::Bfs
        {
            return Err(doc.invalid(
                "structure.kinematics",
                "\"nonlinear\" needs structure.element = \"bfs\" (the von Kármán plate is built on the BFS rectangle)",
            ));
        }
        Ok(())
    }

    /// `size` and `elements`: one value per side (2 for a plate, 1 for a
    /// beam), positive sizes, 1 to 2000 elements along a side.
    fn check_mesh(&self, doc: &SceneDoc) -> Result<(), SceneError> {
        let dims = if self.kind == StructureKind::Plate {
            2
        } else {
            1
        };
        if self.size.len() != dims {
            return Err(doc.invalid(
                "structure.size",
                format!(
                    "a {:?} needs {dims} value(s), got {}",
                    self.kind,
                    self.size.len()
                ),
            ));
        }
        for &s in &self.size {
            if !(s.is_finite() && s > 0.0) {
                return Err(doc.invalid("structure.size", format!("must be positive, got {s}")));
            }
        }
        if self.elements.len() != dims {
            return Err(doc.invalid(
                "structure.elements",
                format!(
                    "a {:?} needs {dims} value(s), got {}",
                    self.kind,
                    self.elements.len()
                ),
            ));
        }
        if self.elements.contains(&0) {
            return Err(doc.invalid("structure.elements", "must be at least 1 along each side"));
        }
        if self.elements.iter().any(|&e| e > 2000) {
            return Err(doc.invalid("structure.elements", "more than 2000 along a side"));
        }
        Ok(())
    }

    /// The placement frame: origin and unit axes; a plate's v orthogonal to
    /// u with n = u × v, a beam in the x–y plane with v = z and n the axis
    /// turned +90° about z.
    fn placement(&self, doc: &SceneDoc) -> Result<Frame, SceneError> {
        let origin = vec3(doc, "structure.origin", &self.origin, true)?;
        let u = unit(
            doc,
            "structure.axis_u",
            vec3(doc, "structure.axis_u", &self.axis_u, true)?,
        )?;
        let (v, n) = if self.kind == StructureKind::Plate {
            let v = unit(
                doc,
                "structure.axis_v",
                vec3(doc, "structure.axis_v", &self.axis_v, true)?,
            )?;
            if dot(u, v).abs() > 1e-6 {
                return Err(
                    doc.invalid("structure.axis_v", "must be orthogonal to structure.axis_u")
                );
            }
            (v, cross(u, v))
        } else {
            if origin[2] != 0.0 || u[2] != 0.0 {
                return Err(doc.invalid(
                    "structure.axis_u",
                    "a beam lies in the x–y plane (z components must be 0)",
                ));
            }
            // Normal: the axis turned +90° about z.
            ([0.0, 0.0, 1.0], [-u[1], u[0], 0.0])
        };
        Ok(Frame { origin, u, v, n })
    }

    /// Support: the edge conditions must leave no rigid-body mode, or the
    /// stiffness is singular and the structure would float free. The
    /// rigid modes of the deflection are w = a + b u (beam) and
    /// w = a + b u + c v (plate). A clamped edge (w and the slope across it
    /// zero) removes all of them; a simply supported edge (w = 0 on it)
    /// removes all but the rotation about itself, which a second simply
    /// supported edge, parallel or adjacent, removes. So a beam needs a
    /// clamped end or both ends simply supported; a plate a clamped edge or
    /// two simply supported ones. Only the edges support: the scene has no
    /// point supports. A beam has no v edges.
    ///
    /// `kinematics = "nonlinear"` adds the in-plane displacements u (beam)
    /// and u, v (plate), whose rigid modes are the in-plane translations and
    /// (plate) the rotation about the normal. Its supports (`geometric.rs`)
    /// fix u (and v) at every node of a clamped or simply supported edge,
    /// and a plate edge has at least two nodes, so every combination that
    /// holds w also holds the in-plane motion: no further case to refuse.
    fn check_supports(&self, doc: &SceneDoc) -> Result<(), SceneError> {
        let e = &self.edges;
        let is_plate = self.kind == StructureKind::Plate;
        if !is_plate && (e.v_min != EdgeCondition::Free || e.v_max != EdgeCondition::Free) {
            return Err(doc.invalid(
                "structure.edges",
                "a beam has only the ends u_min and u_max",
            ));
        }
        let named: &[(&str, EdgeCondition)] = if is_plate {
            &[
                ("u_min", e.u_min),
                ("u_max", e.u_max),
                ("v_min", e.v_min),
                ("v_max", e.v_max),
            ]
        } else {
            &[("u_min", e.u_min), ("u_max", e.u_max)]
        };
        if named.iter().any(|(_, c)| *c == EdgeCondition::Clamped) {
            return Ok(());
        }
        let ss: Vec<&str> = named
            .iter()
            .filter(|(_, c)| *c == EdgeCondition::SimplySupported)
            .map(|(n, _)| *n)
            .collect();
        let reason = match (is_plate, ss.as_slice()) {
            (_, [_, _, ..]) => return Ok(()),
            (false, []) => "the beam has no support: with both ends free it floats free (a rigid \
                 translation and rotation of w); clamp one end, or simply support both"
                .to_string(),
            (false, [end]) => format!(
                "the beam is simply supported at {end} only: with the other end free it turns \
                 freely about that hinge (a rigid rotation of w); clamp one end, or simply \
                 support both"
            ),
            (true, []) => "the plate has no support: with all four edges free it floats free (a \
                 rigid translation and two rotations of w); clamp one edge, or simply support two"
                .to_string(),
            (true, [edge]) => format!(
                "the plate is simply supported along {edge} only: with the other edges free it \
                 turns freely about that edge (a rigid rotation of w); clamp one edge, or simply \
                 support a second one (parallel or adjacent)"
            ),
        };
        Err(doc.invalid("structure.edges", reason))
    }

    /// Load `i`: a finite value; a point load's position on the structure,
    /// no position for a pressure; then its time function.
    fn check_load(
        &self,
        doc: &SceneDoc,
        frame: &Frame,
        i: usize,
        l: &LoadSpec,
    ) -> Result<(), SceneError> {
        let key = format!("structure.load[{i}]");
        if !l.value.is_finite() {
            return Err(doc.invalid(format!("{key}.value"), "must be finite"));
        }
        match l.kind {
            LoadKind::Point => {
                let p = l.position.as_ref().ok_or_else(|| {
                    doc.invalid(format!("{key}.position"), "a point load needs a position")
                })?;
                let p = vec3(doc, &format!("{key}.position"), p, true)?;
                self.check_on(doc, frame, &format!("{key}.position"), p)?;
            }
            LoadKind::Pressure => {
                if l.position.is_some() {
                    return Err(doc.invalid(
                        format!("{key}.position"),
                        "a pressure acts on the whole structure: remove the position",
                    ));
                }
            }
        }
        check_time(doc, &key, l.time)
    }

    /// Is `p` on the structure (within 1e-6 of its size)? Error naming `key` if not.
    pub fn check_on(
        &self,
        doc: &SceneDoc,
        frame: &Frame,
        key: &str,
        p: [f64; 3],
    ) -> Result<(), SceneError> {
        let l = frame.local(p);
        let scale = self.size.iter().fold(0.0_f64, |m, &s| m.max(s));
        let tol = 1e-6 * scale;
        let a = self.size.first().copied().unwrap_or(0.0);
        let b = if self.kind == StructureKind::Plate {
            self.size.get(1).copied().unwrap_or(0.0)
        } else {
            0.0
        };
        let (off_plane, on_v) = if self.kind == StructureKind::Plate {
            (l[2].abs(), l[1] >= -tol && l[1] <= b + tol)
        } else {
            // Beam: v is z (must be 0), the normal offset must be 0 too.
            (l[2].abs().max(l[1].abs()), true)
        };
        if off_plane > tol || !(l[0] >= -tol && l[0] <= a + tol) || !on_v {
            return Err(doc.invalid(
                key,
                format!(
                    "point [{}, {}, {}] is not on the structure (local u = {:.6}, v = {:.6}, off-plane {:.3e})",
                    p[0], p[1], p[2], l[0], l[1], off_plane
                ),
            ));
        }
        Ok(())
    }
}

/// A load's time function (`key` is the load's dotted key): positive
/// duration or frequency, finite start and phase.
fn check_time(doc: &SceneDoc, key: &str, time: TimeFunction) -> Result<(), SceneError> {
    match time {
        TimeFunction::Ramp { duration, start } => {
            if !(duration.is_finite() && duration > 0.0) {
                return Err(doc.invalid(format!("{key}.time.duration"), "must be positive"));
            }
            if !start.is_finite() {
                return Err(doc.invalid(format!("{key}.time.start"), "must be finite"));
            }
        }
        TimeFunction::Sine {
            frequency,
            phase,
            start,
        } => {
            if !(frequency.is_finite() && frequency > 0.0) {
                return Err(doc.invalid(format!("{key}.time.frequency"), "must be positive"));
            }
            if !(phase.is_finite() && start.is_finite()) {
                return Err(doc.invalid(format!("{key}.time"), "phase and start must be finite"));
            }
        }
        TimeFunction::Step { start } => {
            if !start.is_finite() {
                return Err(doc.invalid(format!("{key}.time.start"), "must be finite"));
            }
        }
        TimeFunction::Constant => {}
    }
    Ok(())
}

/// Parse and validate a structure scene from a loaded document.
pub fn parse_scene(doc: &SceneDoc) -> Result<(StructureScene, Frame), SceneError> {
    let s: StructureScene = doc.parse()?;
    s.run.validate(doc)?;
    let frame = s.structure.validate(doc)?;
    scene::validate_probes(doc, &s.probe)?;
    for (i, p) in s.probe.iter().enumerate() {
        if !p.kind.is_structure() {
            continue;
        }
        let pt = p.point(doc, i)?;
        s.structure
            .check_on(doc, &frame, &format!("probe[{i}].position"), pt)?;
    }
    Ok((s, frame))
}

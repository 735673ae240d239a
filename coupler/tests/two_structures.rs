//! Two structures in one scene with a known answer
//! (`deploy/scenes/hydrostatic-2d-two-bodies.toml`): two flexible bodies
//! divide a resting tank, water 0.2 m deep left of the first, 0.1 m between
//! them, dry beyond the second. Each is an Euler–Bernoulli cantilever
//! clamped at its foot and must deflect under its own net hydrostatic load,
//! w(y) = ∫ G(y, η) q(η) dη / EI with the cantilever's Green's function
//! (Roark: a unit load at η, G = y² (3η − y) / 6 for y ≤ η and
//! η² (3y − η) / 6 beyond): q₁ = ρ g [(0.2 − η)⁺ − (0.1 − η)⁺] on the first
//! (E = 1 GPa), q₂ = ρ g (0.1 − η)⁺ on the second (E = 0.5 GPa). Both
//! schemes, tolerance 5 % at three heights on each (the hydrostatic wall's
//! tolerance, `hydrostatic_wall.rs`). A mapping that let one structure's
//! particles load the other would put the first body's load on both.

mod common;

use coupler::config::SchemeKind;
use fsi_tools::stats::probe_stats;

const RHO_G: f64 = 1000.0 * 9.81;

/// Deflection at height y of the beam of Young's modulus `e` (h = 0.02 m,
/// unit width) under the line load `q`, by the midpoint rule over its 0.3 m.
fn analytic(y: f64, e: f64, q: impl Fn(f64) -> f64) -> f64 {
    let ei = e * 0.02f64.powi(3) / 12.0;
    let n = 30_000;
    let h = 0.3 / n as f64;
    (0..n)
        .map(|k| {
            let eta = (k as f64 + 0.5) * h;
            common::cantilever(y, eta) * q(eta) * h
        })
        .sum::<f64>()
        / ei
}

fn wet(depth: f64, eta: f64) -> f64 {
    RHO_G * (depth - eta).max(0.0)
}

/// The mean of each probe over the last 0.1 s of a 0.4 s run.
fn run_scheme(scheme: SchemeKind, names: &[String]) -> Vec<f64> {
    let path = common::shipped("hydrostatic-2d-two-bodies.toml");
    let csv = common::resting_rows(&path, scheme, &[], 0.4);
    probe_stats(&csv, "two-bodies", 0.3, f64::INFINITY, names)
        .expect("the probes are in the rows")
        .iter()
        .map(|s| s.mean)
        .collect()
}

#[test]
fn two_bodies_each_deflect_as_their_own_cantilever() {
    let ys = [0.1, 0.2, 0.3];
    let mut names = Vec::new();
    let mut exact = Vec::new();
    for y in ys {
        names.push(format!("first_{y:.2}"));
        exact.push(analytic(y, 1.0e9, |eta| wet(0.2, eta) - wet(0.1, eta)));
    }
    for y in ys {
        names.push(format!("second_{y:.2}"));
        exact.push(analytic(y, 0.5e9, |eta| wet(0.1, eta)));
    }
    for scheme in [SchemeKind::Explicit, SchemeKind::Implicit] {
        let w = run_scheme(scheme, &names);
        for ((name, w), exact) in names.iter().zip(&w).zip(&exact) {
            let err = (w - exact).abs() / exact;
            eprintln!(
                "{scheme:?} {name}: {w:.4e} m, analytic {exact:.4e} m, error {:.2} %",
                100.0 * err
            );
            assert!(err < 0.05, "{scheme:?} {name}: {w:.4e} vs {exact:.4e}");
        }
    }
}

/// A flexible tank face and a body in one scene: the resting tank of
/// [`two_bodies_each_deflect_as_their_own_cantilever`] cut at x = 0.3 m, so
/// that its x_max face (a clamped–clamped beam 0.35 m long, E = 0.1 GPa) is
/// structure 0 and holds the 0.1 m of water behind the body, structure 1.
const WALL_AND_BODY: &str = r#"
[run]
name = "wall-and-body"
end_time = 0.4
output_interval = 0.01
[fluid]
dimension = 2
spacing = 0.01
viscosity = 1e-6
dt = 5e-4
tank = { size = [0.3, 0.35], flexible_wall = "x_max" }
[[fluid.water]]
min = [0.0, 0.0]
max = [0.14, 0.2]
[[fluid.water]]
min = [0.17, 0.0]
max = [0.3, 0.1]
[[fluid.flexible_body]]
min = [0.14, 0.0]
max = [0.17, 0.3]
[[structure]]
name = "wall"
kind = "beam"
origin = [0.305, 0.35]
axis_u = [0.0, -1.0]
size = [0.35]
elements = [14]
thickness = 0.02
density = 8000.0
youngs_modulus = 0.1e9
rayleigh_alpha1 = 400.0
dt = 5e-4
edges = { u_min = "clamped", u_max = "clamped" }
[[structure]]
name = "body"
kind = "beam"
origin = [0.155, 0.3]
axis_u = [0.0, -1.0]
size = [0.3]
elements = [12]
thickness = 0.02
density = 8000.0
youngs_modulus = 1.0e9
rayleigh_alpha1 = 400.0
dt = 5e-4
edges = { u_min = "free", u_max = "clamped" }
[coupling]
scheme = "implicit"
acceleration = "iqn-ils"
tolerance = 1e-4
[[probe]]
name = "wall_0.05"
kind = "displacement"
position = [0.305, 0.05]
[[probe]]
name = "wall_0.10"
kind = "displacement"
position = [0.305, 0.1]
[[probe]]
name = "body_0.20"
kind = "displacement"
position = [0.155, 0.2]
[[probe]]
name = "body_0.30"
kind = "displacement"
position = [0.155, 0.3]
"#;

/// The wall under ρ g (0.1 − y)⁺ (clamped–clamped, its u from the top) and
/// the body under the net of its sides, each within 5 % at two heights.
#[test]
fn a_flexible_face_and_a_body_each_deflect_under_their_own_load() {
    let dir = std::env::temp_dir().join(format!("wall-and-body-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let path = dir.join("wall-and-body.toml");
    std::fs::write(&path, WALL_AND_BODY).expect("the scene file");
    let l = 0.35;
    let wall_ei = 0.1e9 * 0.02f64.powi(3) / 12.0;
    let wall = |y: f64| {
        let n = 20_000;
        let h = 0.1 / n as f64;
        (0..n)
            .map(|k| {
                let eta = (k as f64 + 0.5) * h;
                common::clamped_clamped(l - y, l - eta, l) * wet(0.1, eta) * h
            })
            .sum::<f64>()
            / wall_ei
    };
    let body = |y: f64| analytic(y, 1.0e9, |eta| wet(0.2, eta) - wet(0.1, eta));
    let cases = [
        ("wall_0.05", wall(0.05)),
        ("wall_0.10", wall(0.1)),
        ("body_0.20", body(0.2)),
        ("body_0.30", body(0.3)),
    ];
    let names: Vec<String> = cases.iter().map(|(n, _)| n.to_string()).collect();
    let csv = common::resting_rows(&path, SchemeKind::Implicit, &[], 0.4);
    let w = probe_stats(&csv, "wall-and-body", 0.3, f64::INFINITY, &names)
        .expect("the probes are in the rows");
    for ((name, exact), s) in cases.iter().zip(&w) {
        let err = (s.mean - exact).abs() / exact;
        eprintln!(
            "{name}: {:.4e} m, analytic {exact:.4e} m, error {:.2} %",
            s.mean,
            100.0 * err
        );
        assert!(err < 0.05, "{name}: {:.4e} vs {exact:.4e}", s.mean);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

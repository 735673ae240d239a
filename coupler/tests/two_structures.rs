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

/// The cantilever clamped at y = 0: deflection at y of a unit load at η.
fn green(y: f64, eta: f64) -> f64 {
    if y <= eta {
        y * y * (3.0 * eta - y) / 6.0
    } else {
        eta * eta * (3.0 * y - eta) / 6.0
    }
}

/// Deflection at height y of the beam of Young's modulus `e` (h = 0.02 m,
/// unit width) under the line load `q`, by the midpoint rule over its 0.3 m.
fn analytic(y: f64, e: f64, q: impl Fn(f64) -> f64) -> f64 {
    let ei = e * 0.02f64.powi(3) / 12.0;
    let n = 30_000;
    let h = 0.3 / n as f64;
    (0..n)
        .map(|k| {
            let eta = (k as f64 + 0.5) * h;
            green(y, eta) * q(eta) * h
        })
        .sum::<f64>()
        / ei
}

fn wet(depth: f64, eta: f64) -> f64 {
    RHO_G * (depth - eta).max(0.0)
}

/// The mean of each probe over the last 0.1 s of a 0.4 s run.
fn run_scheme(scheme: SchemeKind, names: &[String]) -> Vec<f64> {
    let csv = common::resting_rows("hydrostatic-2d-two-bodies.toml", scheme, &[], 0.4);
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

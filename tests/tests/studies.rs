//! `coupler bench hydroelastic` as a user runs it: the rigid twin and each
//! thickness of a flexible tank face, paired, on the resting tank (short,
//! so no impact: the study's plumbing and its natural frequencies).

use std::process::Command;
use std::time::Duration;

use tests::*;

/// The beam's first frequency goes as h: EI/(ρA) ∝ h³/h. Halving the
/// thickness halves it (both matrices are exactly h³ and h times a fixed
/// one; the tolerance is round-off).
#[test]
fn the_hydroelastic_study_pairs_a_rigid_twin_with_each_thickness() {
    let out = scratch("hydroelastic");
    let o = run_with_limit(
        Command::new(bin("coupler"))
            .args(["bench", "hydroelastic", "--scene"])
            .arg(scene("hydrostatic-2d-elastic-wall.toml"))
            .arg("--out")
            .arg(&out)
            .args(["--members", "1", "--thickness", "0.02,0.01"])
            .args(["--set", "run.end_time=0.005", "--set", "run.vtk=false"]),
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", describe(&o));
    let text = std::fs::read_to_string(out.join("bench-hydroelastic.json")).expect("json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json parses");
    let rows = v["thickness"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    let hz = |k: usize| rows[k]["first_frequency_hz"].as_f64().expect("hz");
    assert!((hz(1) / hz(0) - 0.5).abs() < 1e-9, "{} {}", hz(0), hz(1));
    // Case 1 is the rigid twin, cases 2 and 3 the scene at each thickness.
    let twin = std::fs::read_to_string(out.join("scenes/hydroelastic-rigid.toml")).expect("twin");
    assert!(
        !twin.contains("[structure]") && !twin.contains("flexible_wall"),
        "{twin}"
    );
    for case in ["case01", "case02", "case03"] {
        let s = std::fs::read_to_string(out.join(case).join("summary.json")).expect("summary");
        let s: serde_json::Value = serde_json::from_str(&s).expect("summary parses");
        assert_eq!(s["status"], "ok", "{case}: {s}");
    }
    assert!(rows[1]["max_deflection_m"]["median"].as_f64().is_some());
}

#[test]
fn the_hydroelastic_study_refuses_what_it_cannot_pair() {
    let out = scratch("hydroelastic-bad");
    let o = run_with_limit(
        Command::new(bin("coupler"))
            .args(["bench", "hydroelastic", "--scene"])
            .arg(scene("hydrostatic-2d.toml"))
            .arg("--out")
            .arg(&out),
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("[structure]"), "{err}");
    let o = run_with_limit(
        Command::new(bin("coupler"))
            .args(["bench", "ensemble", "--thickness", "0.01", "--scene"])
            .arg(scene("hydrostatic-2d.toml")),
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--thickness"), "{err}");
}

/// `fluid-scaling` on the paper's rigid scene at two coarse spacings: one
/// child process per size and wall model. The particle counts are the
/// lattice's (the water box 1.2 × 0.6 × 0.57 m at 0.1 m: 12 × 6 × 6 cells),
/// polygon walls have no particles but the fluid, and every size reports a
/// peak memory of its own.
#[test]
fn the_scaling_study_runs_each_size_in_its_own_process() {
    let out = scratch("scaling");
    let o = run_with_limit(
        Command::new(bin("fluid-scaling"))
            .arg("--scene")
            .arg(scene("dam-break-3d-rigid.toml"))
            .args(["--spacings", "0.1,0.06", "--steps", "1", "--out"])
            .arg(&out),
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("fluid-scaling.csv")).expect("fluid-scaling.csv");
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 4, "{csv}");
    let num = |r: &[&str], k: usize| r[k].parse::<f64>().unwrap_or(f64::NAN);
    for r in &rows {
        assert_eq!(r.last(), Some(&""), "a size failed: {r:?}");
        assert!(num(r, 10) > 1.0, "peak memory {} MiB: {r:?}", r[10]);
        assert!(num(r, 8) >= 1.0, "PPE iterations {}: {r:?}", r[8]);
    }
    assert_eq!(num(&rows[0], 2), 432.0, "{csv}");
    assert!(num(&rows[1], 2) > num(&rows[0], 2), "{csv}");
    for k in 0..2 {
        let (part, poly) = (&rows[k], &rows[k + 2]);
        assert_eq!((part[0], poly[0]), ("particles", "polygons"));
        assert_eq!(num(poly, 2), num(part, 2), "the same fluid: {csv}");
        assert_eq!(
            num(poly, 3),
            num(poly, 2),
            "polygon walls have no particles: {csv}"
        );
        assert!(num(part, 3) > 2.0 * num(part, 2), "wall particles: {csv}");
    }
    assert!(out.join("fluid-scaling.png").exists());
    let o = run_with_limit(
        Command::new(bin("fluid-scaling"))
            .args(["--walls", "plates", "--out"])
            .arg(&out),
        Duration::from_secs(30),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("plates"), "{err}");
}

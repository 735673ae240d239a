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

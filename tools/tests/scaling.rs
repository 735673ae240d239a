//! `fluid-scaling` as a user runs it, on the paper's rigid scene at two
//! coarse spacings: one child process per size and wall model.

use std::path::PathBuf;
use std::process::Command;

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fluid-scaling"))
}

fn rigid_scene() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy/scenes/dam-break-3d-rigid.toml")
}

/// The particle counts are the lattice's (the water box 1.2 × 0.6 × 0.57 m
/// at 0.1 m: 12 × 6 × 6 cells), polygon walls have no particles but the
/// fluid, and every size reports a peak memory of its own.
#[test]
fn the_scaling_study_runs_each_size_in_its_own_process() {
    let out = std::env::temp_dir().join(format!("fsi-scaling-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = exe()
        .arg("--scene")
        .arg(rigid_scene())
        .args(["--spacings", "0.1,0.06", "--steps", "1", "--out"])
        .arg(&out)
        .output()
        .expect("fluid-scaling starts");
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
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_scaling_study_names_a_wall_model_it_does_not_know() {
    let o = exe()
        .args(["--walls", "plates", "--out"])
        .arg(std::env::temp_dir())
        .output()
        .expect("fluid-scaling starts");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("plates"), "{err}");
}

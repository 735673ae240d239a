//! `run.probe_interval`: `probes.csv` rows at every step or window (0), or
//! on their own grid, while the snapshots keep `run.output_interval`.

use std::process::Command;
use std::time::Duration;
use tests::{bin, csv, describe, run_with_limit, scene, scratch, summary};

/// `fluid-node run` with `probe_interval = 0`: one row per time step plus
/// the initial one, the steps being those of the default run bit for bit.
#[test]
fn fluid_node_writes_a_row_per_step() {
    let every = scratch("probe-rows-fluid-every");
    let coarse = scratch("probe-rows-fluid-coarse");
    for (dir, extra) in [(&every, Some("run.probe_interval=0")), (&coarse, None)] {
        let mut cmd = Command::new(bin("fluid-node"));
        cmd.arg("run")
            .arg(scene("hydrostatic-2d.toml"))
            .arg("--out")
            .arg(dir)
            .args([
                "--set",
                "run.end_time=0.02",
                "--set",
                "run.output_interval=0.01",
            ])
            .args(["--set", "run.vtk=false"]);
        if let Some(s) = extra {
            cmd.args(["--set", s]);
        }
        let o = run_with_limit(&mut cmd, Duration::from_secs(120));
        assert!(o.status.success(), "{}", describe(&o));
    }
    let s = summary(&every);
    let steps = s["steps"].as_u64().unwrap_or(0) as usize;
    assert!(steps >= 2, "{s}");
    let (_, rows) = csv(&every.join("probes.csv"));
    assert_eq!(
        rows.len(),
        steps + 1,
        "one row per step and the initial row"
    );
    let (_, coarse_rows) = csv(&coarse.join("probes.csv"));
    assert_eq!(coarse_rows.len(), 3, "t = 0, 0.01, 0.02");
    // Times strictly increase; the rows at the output times are the
    // default run's, bit for bit (the same steps).
    assert!(rows.windows(2).all(|w| w[1][0] > w[0][0]));
    for c in &coarse_rows {
        let r = rows
            .iter()
            .find(|r| r[0] == c[0])
            .unwrap_or_else(|| panic!("no row at t = {}", c[0]));
        assert_eq!(r, c);
    }
}

/// `coupler run` with `probe_interval = 0`: one row per coupling window, and
/// the windows (hence every value) exactly those of the default run.
#[test]
fn coupler_writes_a_row_per_window_with_the_same_windows() {
    let every = scratch("probe-rows-coupled-every");
    let coarse = scratch("probe-rows-coupled-coarse");
    for (dir, pi) in [(&every, "0"), (&coarse, "0.01")] {
        let o = run_with_limit(
            Command::new(bin("coupler"))
                .arg("run")
                .arg(scene("hydrostatic-2d-elastic-wall.toml"))
                .arg("--out")
                .arg(dir)
                .arg("--in-process")
                .args([
                    "--set",
                    "run.end_time=0.02",
                    "--set",
                    "run.output_interval=0.01",
                ])
                .args(["--set", "run.vtk=false", "--set"])
                .arg(format!("run.probe_interval={pi}")),
            Duration::from_secs(180),
        );
        assert!(o.status.success(), "{}", describe(&o));
    }
    let s = summary(&every);
    let windows = s["windows"].as_u64().unwrap_or(0) as usize;
    assert!(windows > 2, "{s}");
    let (_, rows) = csv(&every.join("probes.csv"));
    assert_eq!(rows.len(), windows, "one row per window");
    let (_, coarse_rows) = csv(&coarse.join("probes.csv"));
    assert_eq!(coarse_rows.len(), 2, "t = 0.01, 0.02");
    assert_eq!(summary(&coarse)["windows"].as_u64(), Some(windows as u64));
    // Rows at the output times are identical, bit for bit.
    for c in &coarse_rows {
        let r = rows
            .iter()
            .find(|r| (r[0] - c[0]).abs() < 1e-12)
            .unwrap_or_else(|| panic!("no row at t = {}", c[0]));
        assert_eq!(r, c);
    }
}

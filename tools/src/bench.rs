//! `coupler bench coupling`: run time against accuracy of the coupling
//! schemes on one elastic scene, the cost of the bus (the same run over
//! Zenoh and in one process), and the two mappings of a polygon wall (its
//! elements' shape functions and KFBI).
//!
//! Every configuration is a real `coupler run` of this executable in a
//! subprocess; the figures come from its `summary.json` and `probes.csv`.
//! The reference is IQN-ILS at a relative tolerance of 1e-7. The error of a
//! configuration is the relative difference of its peak wall deflection
//! (largest |w| over all displacement probes) from the reference's.

use crate::chart::{xy_plot, Marks, PlotError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// One benchmarked configuration.
#[derive(Clone, Debug)]
pub struct Case {
    pub label: String,
    pub sets: Vec<String>,
    pub in_process: bool,
}

/// Figures of one finished case.
#[derive(Clone, Debug, Default)]
pub struct Figures {
    pub status: String,
    pub wall_time_s: f64,
    pub windows: f64,
    pub mean_iterations: f64,
    pub max_iterations: f64,
    pub peak_deflection: f64,
    pub first_peak_pa: f64,
}

/// What one `coupler run` subprocess left behind.
pub(crate) struct RunOutput {
    pub status: std::process::ExitStatus,
    pub stderr: String,
    /// Wall time of the subprocess, s.
    pub wall_s: f64,
    /// Its `summary.json` (`Null` when it wrote none).
    pub summary: serde_json::Value,
}

/// Run `exe run [SCENE] --out DIR --set run.vtk=false --set …
/// [--in-process]` and read the `summary.json` it wrote (the runner of
/// every `coupler bench` study).
pub(crate) fn run_coupler<'a>(
    exe: &Path,
    scene: Option<&Path>,
    dir: &Path,
    sets: impl IntoIterator<Item = &'a String>,
    in_process: bool,
) -> Result<RunOutput, PlotError> {
    let mut cmd = Command::new(exe);
    cmd.arg("run");
    if let Some(s) = scene {
        cmd.arg(s);
    }
    cmd.arg("--out").arg(dir).args(["--set", "run.vtk=false"]);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    if in_process {
        cmd.arg("--in-process");
    }
    let start = std::time::Instant::now();
    let o = cmd.output().map_err(|e| PlotError::Draw {
        file: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let wall_s = start.elapsed().as_secs_f64();
    let summary = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    Ok(RunOutput {
        status: o.status,
        stderr: String::from_utf8_lossy(&o.stderr).to_string(),
        wall_s,
        summary,
    })
}

fn read(dir: &Path, s: &serde_json::Value) -> Result<Figures, PlotError> {
    if s.is_null() {
        return Err(PlotError::Read {
            file: dir.join("summary.json").display().to_string(),
            message: "missing or not JSON".into(),
        });
    }
    let f = crate::compare::figures(dir)?;
    Ok(Figures {
        status: s["status"].as_str().unwrap_or("?").to_string(),
        wall_time_s: s["wall_time_s"].as_f64().unwrap_or(f64::NAN),
        windows: s["windows"].as_f64().unwrap_or(f64::NAN),
        mean_iterations: s["mean_iterations"].as_f64().unwrap_or(f64::NAN),
        max_iterations: s["max_iterations"].as_f64().unwrap_or(f64::NAN),
        peak_deflection: f.max_deflection.as_ref().map_or(f64::NAN, |d| d.2.abs()),
        first_peak_pa: f.first_peak().map_or(f64::NAN, |p| p.1),
    })
}

/// The coupling study's configurations.
pub fn coupling_cases() -> Vec<Case> {
    let c = |label: &str, sets: &[&str], in_process: bool| Case {
        label: label.to_string(),
        sets: sets.iter().map(|s| s.to_string()).collect(),
        in_process,
    };
    let imp = |acc: &str, tol: &str| {
        vec![
            "coupling.scheme=implicit".to_string(),
            format!("coupling.acceleration={acc}"),
            format!("coupling.tolerance={tol}"),
            "coupling.max_iterations=100".to_string(),
            "coupling.on_max_iterations=accept".to_string(),
        ]
    };
    let mut v = vec![c("explicit", &["coupling.scheme=explicit"], true)];
    for (acc, name) in [
        ("constant", "constant"),
        ("aitken", "Aitken"),
        ("iqn-ils", "IQN-ILS"),
    ] {
        for tol in ["1e-3", "1e-4"] {
            let sets = imp(acc, tol);
            v.push(Case {
                label: format!("implicit {name}, tol {tol}"),
                sets,
                in_process: true,
            });
        }
    }
    v.push(Case {
        label: "implicit IQN-ILS, tol 1e-4, over Zenoh".into(),
        sets: imp("iqn-ils", "1e-4"),
        in_process: false,
    });
    // The mappings on the polygon walls' face: its element shape functions
    // and KFBI on the same patches (against the particle walls' KFBI of
    // the rows above).
    for (mapping, name) in [("shape_functions", "shape functions"), ("kfbi", "KFBI")] {
        let mut sets = imp("iqn-ils", "1e-4");
        sets.push("fluid.walls=\"polygons\"".into());
        sets.push(format!("coupling.mapping=\"{mapping}\""));
        v.push(Case {
            label: format!("implicit IQN-ILS, tol 1e-4, polygon walls, {name}"),
            sets,
            in_process: true,
        });
    }
    v
}

/// Run every case (and the reference) on `scene`, write
/// `bench-coupling.{md,csv,png}` into `out` and return the Markdown table.
pub fn coupling(scene: Option<&Path>, out: &Path, extra: &[String]) -> Result<String, PlotError> {
    let exe = std::env::current_exe().map_err(|e| PlotError::Read {
        file: "current executable".into(),
        message: e.to_string(),
    })?;
    let werr = |e: std::io::Error| PlotError::Draw {
        file: out.display().to_string(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(out).map_err(werr)?;
    let run_case = |k: usize, case: &Case| -> Result<(PathBuf, Figures), PlotError> {
        let dir = out.join(format!("case{k:02}"));
        tracing::info!(case = %case.label, "bench case");
        let o = run_coupler(
            &exe,
            scene,
            &dir,
            extra.iter().chain(&case.sets),
            case.in_process,
        )?;
        if !o.status.success() {
            tracing::warn!(case = %case.label, stderr = %o.stderr, "case failed");
        }
        Ok((dir.clone(), read(&dir, &o.summary).unwrap_or_default()))
    };
    let reference = Case {
        label: "reference: IQN-ILS, tol 1e-7".into(),
        sets: vec![
            "coupling.scheme=implicit".into(),
            "coupling.acceleration=iqn-ils".into(),
            "coupling.tolerance=1e-7".into(),
            "coupling.max_iterations=200".into(),
            "coupling.on_max_iterations=accept".into(),
        ],
        in_process: true,
    };
    let (_, rf) = run_case(0, &reference)?;
    let mut rows = vec![(reference.label.clone(), rf.clone())];
    for (k, case) in coupling_cases().iter().enumerate() {
        let (_, f) = run_case(k + 1, case)?;
        rows.push((case.label.clone(), f));
    }
    let mut md = String::new();
    let _ = writeln!(md, "| configuration | status | windows | mean it. | max it. | wall time (s) | peak deflection (m) | Δ vs reference | first peak P (Pa) |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    let mut csv = String::from("configuration,status,windows,mean_iterations,max_iterations,wall_time_s,peak_deflection_m,rel_diff,first_peak_pa\n");
    let mut pts = Vec::new();
    for (label, f) in &rows {
        let d = ((f.peak_deflection - rf.peak_deflection) / rf.peak_deflection).abs();
        let _ = writeln!(
            md,
            "| {label} | {} | {:.0} | {:.2} | {:.0} | {:.1} | {:.4e} | {:.2e} | {:.0} |",
            f.status,
            f.windows,
            f.mean_iterations,
            f.max_iterations,
            f.wall_time_s,
            f.peak_deflection,
            d,
            f.first_peak_pa
        );
        let _ = writeln!(
            csv,
            "{label},{},{},{},{},{},{},{},{}",
            f.status,
            f.windows,
            f.mean_iterations,
            f.max_iterations,
            f.wall_time_s,
            f.peak_deflection,
            d,
            f.first_peak_pa
        );
        if d > 0.0 && d.is_finite() && f.wall_time_s.is_finite() {
            pts.push((label.clone(), vec![(f.wall_time_s, d.log10())]));
        }
    }
    std::fs::write(out.join("bench-coupling.md"), &md).map_err(werr)?;
    std::fs::write(out.join("bench-coupling.csv"), &csv).map_err(werr)?;
    // Error against wall time, one point per configuration.
    let series: Vec<(String, Vec<(f64, f64)>)> = pts;
    if !series.is_empty() {
        xy_plot(
            &out.join("bench-coupling.png"),
            "Coupling: peak-deflection error against wall time",
            "wall time (s)",
            "log10 |Δ peak deflection| (relative to IQN-ILS 1e-7)",
            &series,
            Marks::Markers,
        )?;
    }
    Ok(md)
}

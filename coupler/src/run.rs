//! Driving a [`Coupling`] to the end time and writing what users look at:
//! `probes.csv`, `coupling.csv` (window, t, dt, iterations, residual),
//! `summary.json`, and VTK series of the fluid (`fluid.pvd`) and the
//! structure (`structure.pvd`). Every row is flushed as it is written and
//! `summary.json` is rewritten atomically at the end (status `ok`) or on
//! error (status `error` with the message), so a failed run keeps all it had.

use crate::scheme::{Coupling, CouplingError, WindowReport};
use proto::Role;
use scene::output::{write_summary, ProbeWriter};
use scene::vtk::{write_vtp, PointData, PvdSeries};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of a run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub name: String,
    pub end_time: f64,
    pub output_interval: f64,
    pub vtk: bool,
    /// Output directory; None keeps everything in memory (tests).
    pub out: Option<PathBuf>,
}

/// Called after every window (progress bars, logs).
pub trait Progress {
    fn window(&mut self, report: &WindowReport, end_time: f64);
}

/// No progress display.
pub struct Quiet;
impl Progress for Quiet {
    fn window(&mut self, _: &WindowReport, _: f64) {}
}

/// The result of a run (also written as `summary.json`).
#[derive(Clone, Debug)]
pub struct RunResult {
    pub summary: serde_json::Value,
    /// Probe names and every recorded row `(t, values)`.
    pub probe_names: Vec<String>,
    pub rows: Vec<(f64, Vec<f64>)>,
}

struct Outputs {
    probes: ProbeWriter,
    coupling: Option<BufWriter<File>>,
    fluid_vtk: Option<PvdSeries>,
    structure_vtk: Option<PvdSeries>,
    dir: Option<PathBuf>,
}

impl Outputs {
    fn new(opts: &RunOptions, names: Vec<String>) -> std::io::Result<Self> {
        match &opts.out {
            Some(dir) => {
                std::fs::create_dir_all(dir)?;
                let mut c = BufWriter::new(File::create(dir.join("coupling.csv"))?);
                writeln!(
                    c,
                    "window,t,dt,iterations,residual,converged,skipped_structure"
                )?;
                c.flush()?;
                Ok(Self {
                    probes: ProbeWriter::create(dir, names)?,
                    coupling: Some(c),
                    fluid_vtk: opts.vtk.then(|| PvdSeries::new(dir, "fluid")),
                    structure_vtk: opts.vtk.then(|| PvdSeries::new(dir, "structure")),
                    dir: Some(dir.clone()),
                })
            }
            None => Ok(Self {
                probes: ProbeWriter::in_memory(names),
                coupling: None,
                fluid_vtk: None,
                structure_vtk: None,
                dir: None,
            }),
        }
    }

    fn window(&mut self, r: &WindowReport) -> std::io::Result<()> {
        if let Some(c) = self.coupling.as_mut() {
            writeln!(
                c,
                "{},{:.9e},{:.6e},{},{:.6e},{},{}",
                r.window,
                r.t,
                r.dt,
                r.iterations,
                r.residual,
                u8::from(r.converged),
                u8::from(r.skipped_structure)
            )?;
            c.flush()?;
        }
        Ok(())
    }

    fn snapshot(&mut self, c: &mut Coupling, t: f64) -> Result<(), CouplingError> {
        for (role, series) in [
            (Role::Fluid, self.fluid_vtk.as_mut()),
            (Role::Structure, self.structure_vtk.as_mut()),
        ] {
            let (Some(series), Some(p)) = (series, c.participant(role)) else {
                continue;
            };
            let snap = p.snapshot().map_err(|source| CouplingError::Participant {
                role: role.as_str(),
                verb: "snapshot",
                window: 0,
                t,
                source,
            })?;
            if snap.points.is_empty() {
                continue;
            }
            write_snapshot(&series.next_path(), &snap)?;
            series.push(t)?;
        }
        Ok(())
    }
}

/// Write one participant snapshot as `.vtp` (1- and 3-component fields).
pub fn write_snapshot(path: &Path, snap: &proto::Snapshot) -> std::io::Result<()> {
    let n = snap.points.len();
    let vectors: Vec<(String, Vec<[f64; 3]>)> = snap
        .scalars
        .iter()
        .filter(|f| f.components == 3 && f.values.len() == 3 * n)
        .map(|f| {
            (
                f.name.clone(),
                f.values.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            )
        })
        .collect();
    let mut data: Vec<PointData<'_>> = snap
        .scalars
        .iter()
        .filter(|f| f.components == 1 && f.values.len() == n)
        .map(|f| PointData::Scalar(&f.name, &f.values))
        .collect();
    for (name, v) in &vectors {
        data.push(PointData::Vector(name, v));
    }
    let quads: Vec<[usize; 4]> = snap
        .quads
        .iter()
        .map(|q| [q[0] as usize, q[1] as usize, q[2] as usize, q[3] as usize])
        .filter(|q| q.iter().all(|&i| i < n))
        .collect();
    write_vtp(path, &snap.points, &quads, &data)
}

/// Run to `opts.end_time`. On error, `summary.json` still records what was
/// done and the error message.
pub fn run(
    c: &mut Coupling,
    opts: &RunOptions,
    progress: &mut dyn Progress,
) -> Result<RunResult, CouplingError> {
    let start = Instant::now();
    let names = c.probe_names();
    let mut out = Outputs::new(opts, names.clone())?;
    let mut rows = Vec::new();
    let result = drive(c, opts, progress, &mut out, &mut rows);
    let wall = start.elapsed().as_secs_f64();
    let windows = c.windows();
    let mut summary = serde_json::json!({
        "status": if result.is_ok() { "ok" } else { "error" },
        "name": opts.name,
        "scheme": c.config().scheme_name(),
        "wall_time_s": wall,
        "t_end": c.time(),
        "windows": windows,
        "mean_iterations": if windows > 0 { c.total_iterations as f64 / windows as f64 } else { 0.0 },
        "max_iterations": c.max_iterations_seen,
        "unconverged_windows": c.unconverged_windows,
        "skipped_structure_windows": c.skipped_windows,
        "coupled": c.is_coupled(),
        "probes": out.probes.stats_json(),
    });
    if let Err(e) = &result {
        summary["error"] = serde_json::Value::String(e.to_string());
    }
    if result.is_ok() {
        match c.finalize() {
            Ok(entries) => {
                for (k, v) in entries {
                    summary[k] = serde_json::json!(v);
                }
            }
            Err(e) => {
                summary["status"] = "error".into();
                summary["error"] = serde_json::Value::String(e.to_string());
            }
        }
    }
    if let Some(dir) = &out.dir {
        write_summary(dir, &summary)?;
    }
    result?;
    Ok(RunResult {
        summary,
        probe_names: names,
        rows,
    })
}

fn drive(
    c: &mut Coupling,
    opts: &RunOptions,
    progress: &mut dyn Progress,
    out: &mut Outputs,
    rows: &mut Vec<(f64, Vec<f64>)>,
) -> Result<(), CouplingError> {
    // Initial state: probes are not known before the first advance, so the
    // first row is written after the first output interval; snapshots start at t = 0.
    out.snapshot(c, 0.0)?;
    let eps = 1e-9 * opts.output_interval;
    let mut k_out: u64 = 1;
    while c.time() < opts.end_time - eps {
        let next_out = (k_out as f64 * opts.output_interval).min(opts.end_time);
        let dt = c.next_dt(next_out - c.time());
        let report = c.step(dt)?;
        out.window(&report)?;
        progress.window(&report, opts.end_time);
        if c.time() >= next_out - eps {
            let values = c.probe_values();
            out.probes.push(c.time(), &values)?;
            rows.push((c.time(), values));
            out.snapshot(c, c.time())?;
            k_out += 1;
        }
    }
    Ok(())
}

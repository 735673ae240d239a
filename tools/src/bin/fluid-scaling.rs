//! `fluid-scaling`: the fluid step's cost and memory per particle as the
//! particle count grows.
//!
//! ```text
//! fluid-scaling --out DIR [--spacings 0.035,0.024,0.016,0.011,0.0075]
//!               [--walls particles,polygons] [--steps 5]
//!               [--scene deploy/scenes/dam-break-3d-rigid.toml] [--set k=v]...
//! ```
//!
//! Each spacing and wall model is one child process (this executable with
//! `--one`), so that its peak resident memory (`VmHWM` of
//! `/proc/self/status`) is its own. The child builds the scene at that
//! spacing, takes one untimed step, then times `--steps` steps of the
//! fixed Δt = 1e-4 s from the column at rest, and prints one JSON line:
//! particles (fluid and total), set-up seconds, the median µs per particle
//! per step (all particles counted), the PPE iterations and share, and the
//! peak memory. The parent writes `fluid-scaling.{md,csv}` after every
//! size (a size that fails, e.g. out of memory, is a row with its error)
//! and two log–log plots: µs per particle per step and bytes per particle
//! against the particle count.
//!
//! The steps are those of the still column, the first of the dam break: its
//! PPE has the most rows (no free surface has spread yet), the neighbour
//! counts of the packed lattice, and no splash.

use anyhow::{bail, Context, Result};
use fluid_node::participant::build;
use fluid_node::{Kind, StepStats};
use fsi_tools::chart::{log_log_plot, Labelled};
use scene::SceneDoc;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const USAGE: &str = "usage: fluid-scaling --out DIR [--spacings L,L,...] [--walls particles,polygons] [--steps K] [--scene FILE] [--set k=v]...";

/// The command line.
struct Args {
    out: Option<PathBuf>,
    spacings: Vec<f64>,
    walls: Vec<String>,
    steps: usize,
    scene: PathBuf,
    sets: Vec<String>,
    /// Child mode: one size.
    one: Option<(f64, String)>,
}

fn main() -> std::process::ExitCode {
    scene::exit::finish(try_main(), |_| 1)
}

fn try_main() -> Result<()> {
    let a = parse_args()?;
    if let Some((spacing, walls)) = &a.one {
        let v = one_size(&a.scene, *spacing, walls, a.steps, &a.sets)?;
        println!("{v}");
        return Ok(());
    }
    let out = a
        .out
        .clone()
        .with_context(|| format!("--out DIR is required\n{USAGE}"))?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut rows: Vec<(String, f64, Result<Value, String>)> = Vec::new();
    for w in &a.walls {
        for &s in &a.spacings {
            println!("walls {w}, spacing {s} m");
            let r = child(&a, s, w);
            match &r {
                Ok(v) => println!("  {v}"),
                Err(e) => println!("  failed: {e}"),
            }
            rows.push((w.clone(), s, r));
            write_tables(&out, &rows, &a)?;
        }
    }
    write_plots(&out, &rows)?;
    println!("wrote {}", out.join("fluid-scaling.md").display());
    let failed = rows.iter().filter(|r| r.2.is_err()).count();
    if failed > 0 {
        bail!(
            "{failed} of {} sizes failed (their rows in fluid-scaling.md say why)",
            rows.len()
        );
    }
    Ok(())
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        out: None,
        spacings: vec![0.035, 0.024, 0.016, 0.011, 0.0075],
        walls: vec!["particles".into(), "polygons".into()],
        steps: 5,
        scene: PathBuf::from("deploy/scenes/dam-break-3d-rigid.toml"),
        sets: Vec::new(),
        one: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut val = |what: &str| args.next().with_context(|| format!("{arg} needs {what}"));
        match arg.as_str() {
            "--out" => a.out = Some(val("DIR")?.into()),
            "--spacings" => a.spacings = numbers(&val("L,L,...")?)?,
            "--walls" => {
                a.walls = val("particles,polygons")?
                    .split(',')
                    .map(str::to_string)
                    .collect()
            }
            "--steps" => a.steps = val("K")?.parse().context("--steps: not a whole number")?,
            "--scene" => a.scene = val("FILE")?.into(),
            "--set" => a.sets.push(val("k=v")?),
            "--one" => {
                let s = numbers(&val("SPACING")?)?;
                a.one = Some((s[0], val("WALLS")?));
            }
            "--help" | "-h" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}`\n{USAGE}"),
        }
    }
    if a.spacings.iter().any(|&s| s.is_nan() || s <= 0.0) {
        bail!("--spacings must be positive");
    }
    if let Some(w) = a
        .walls
        .iter()
        .find(|w| !["particles", "polygons"].contains(&w.as_str()))
    {
        bail!("--walls: `{w}` is neither `particles` nor `polygons`");
    }
    if a.steps == 0 {
        bail!("--steps must be at least 1");
    }
    Ok(a)
}

fn numbers(s: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|x| {
            x.trim()
                .parse()
                .with_context(|| format!("`{x}` is not a number"))
        })
        .collect()
}

/// Run one size in a child process and read its JSON line.
fn child(a: &Args, spacing: f64, walls: &str) -> Result<Value, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut cmd = Command::new(exe);
    cmd.arg("--one").arg(spacing.to_string()).arg(walls);
    cmd.arg("--steps")
        .arg(a.steps.to_string())
        .arg("--scene")
        .arg(&a.scene);
    for s in &a.sets {
        cmd.arg("--set").arg(s);
    }
    let o = cmd.output().map_err(|e| e.to_string())?;
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        let last = err
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("no message");
        return Err(format!("{} ({last})", o.status));
    }
    let text = String::from_utf8_lossy(&o.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or("");
    serde_json::from_str(line).map_err(|e| format!("unreadable child output: {e}"))
}

/// Build the scene at `spacing` with `walls`, take one untimed step, then
/// time `steps` steps.
fn one_size(
    scene: &Path,
    spacing: f64,
    walls: &str,
    steps: usize,
    extra: &[String],
) -> Result<Value> {
    // The user's overrides first: the spacing, walls and step the table is
    // labelled with win.
    let mut sets = extra.to_vec();
    sets.extend([
        format!("fluid.spacing={spacing}"),
        format!("fluid.walls=\"{walls}\""),
        "fluid.dt=1e-4".to_string(),
        "run.vtk=false".to_string(),
    ]);
    let doc = SceneDoc::load(scene, &sets)?;
    let t = Instant::now();
    let (_, mut fluid) = build(&doc)?;
    let setup = t.elapsed().as_secs_f64();
    let dt = fluid.params.dt_max;
    fluid.step(dt, None)?;
    let mut stats: Vec<StepStats> = Vec::new();
    let mut wall = Vec::new();
    for _ in 0..steps {
        let ts = Instant::now();
        stats.push(fluid.step(dt, None)?);
        wall.push(ts.elapsed().as_secs_f64());
    }
    let n = fluid.len();
    wall.sort_by(f64::total_cmp);
    let median = 0.5 * (wall[(wall.len() - 1) / 2] + wall[wall.len() / 2]);
    let sum = |f: fn(&StepStats) -> f64| stats.iter().map(f).sum::<f64>();
    let ppe = sum(|s| s.time_assemble + s.time_solve);
    let all =
        sum(|s| s.time_search + s.time_explicit + s.time_assemble + s.time_solve + s.time_correct);
    let hwm = peak_memory_bytes().context("reading VmHWM from /proc/self/status")?;
    Ok(json!({
        "particles_fluid": fluid.count(Kind::Fluid),
        "particles_total": n,
        "setup_s": setup,
        "us_per_particle_step": median / n as f64 * 1e6,
        "us_per_fluid_particle_step": median / fluid.count(Kind::Fluid) as f64 * 1e6,
        "step_s": median,
        "ppe_iterations": sum(|s| f64::from(s.ppe_iterations)) / steps as f64,
        "ppe_share": ppe / all.max(1e-300),
        "peak_memory_bytes": hwm,
        "bytes_per_particle": hwm / n as f64,
    }))
}

/// The process's peak resident set, bytes (Linux).
fn peak_memory_bytes() -> Result<f64> {
    let s = std::fs::read_to_string("/proc/self/status")?;
    let line = s
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .context("no VmHWM line")?;
    let kb: f64 = line
        .split_whitespace()
        .nth(1)
        .context("VmHWM has no value")?
        .parse()?;
    Ok(kb * 1024.0)
}

type Row = (String, f64, Result<Value, String>);

/// A measured column of the tables: its Markdown and CSV headers, the JSON
/// key it comes from, and each table's scale and digits.
struct Col {
    md: &'static str,
    csv: &'static str,
    key: &'static str,
    scale: (f64, f64),
    digits: (usize, usize),
}

/// (Markdown header, CSV header, JSON key, (CSV, Markdown) scale and digits).
const fn col(
    md: &'static str,
    csv: &'static str,
    key: &'static str,
    scale: (f64, f64),
    digits: (usize, usize),
) -> Col {
    Col {
        md,
        csv,
        key,
        scale,
        digits,
    }
}

const MIB: f64 = 1.0 / 1048576.0;
const COLUMNS: [Col; 10] = [
    col(
        "fluid",
        "particles_fluid",
        "particles_fluid",
        (1.0, 1.0),
        (0, 0),
    ),
    col(
        "total",
        "particles_total",
        "particles_total",
        (1.0, 1.0),
        (0, 0),
    ),
    col("set-up (s)", "setup_s", "setup_s", (1.0, 1.0), (3, 2)),
    col("step (s)", "step_s", "step_s", (1.0, 1.0), (4, 3)),
    col(
        "µs per particle per step",
        "us_per_particle_step",
        "us_per_particle_step",
        (1.0, 1.0),
        (4, 3),
    ),
    col(
        "µs per fluid particle per step",
        "us_per_fluid_particle_step",
        "us_per_fluid_particle_step",
        (1.0, 1.0),
        (4, 3),
    ),
    col(
        "PPE iterations",
        "ppe_iterations",
        "ppe_iterations",
        (1.0, 1.0),
        (1, 1),
    ),
    col(
        "PPE share (%)",
        "ppe_share",
        "ppe_share",
        (1.0, 100.0),
        (3, 0),
    ),
    col(
        "peak memory (MiB)",
        "peak_memory_mib",
        "peak_memory_bytes",
        (MIB, MIB),
        (1, 0),
    ),
    col(
        "bytes per particle",
        "bytes_per_particle",
        "bytes_per_particle",
        (1.0, 1.0),
        (0, 0),
    ),
];

fn write_tables(out: &Path, rows: &[Row], a: &Args) -> Result<()> {
    let csv_cols: Vec<&str> = COLUMNS.iter().map(|c| c.csv).collect();
    let mut csv = format!("walls,spacing_m,{},error\n", csv_cols.join(","));
    let mut md = format!(
        "Scene {}, {} steps of Δt = 1e-4 s from the column at rest (after one untimed step), one process per row; threads {}.\n\n",
        a.scene.display(),
        a.steps,
        rayon::current_num_threads()
    );
    let heads: Vec<&str> = COLUMNS.iter().map(|c| c.md).collect();
    let _ = writeln!(md, "| walls | spacing (m) | {} |", heads.join(" | "));
    let _ = writeln!(md, "|---|---|{}", "---|".repeat(COLUMNS.len()));
    for (w, s, r) in rows {
        match r {
            Ok(v) => {
                let cell = |c: &Col, scale: f64, digits: usize| {
                    let x = v[c.key].as_f64().unwrap_or(f64::NAN) * scale;
                    format!("{x:.digits$}")
                };
                let c: Vec<String> = COLUMNS
                    .iter()
                    .map(|k| cell(k, k.scale.0, k.digits.0))
                    .collect();
                let m: Vec<String> = COLUMNS
                    .iter()
                    .map(|k| cell(k, k.scale.1, k.digits.1))
                    .collect();
                let _ = writeln!(csv, "{w},{s},{},", c.join(","));
                let _ = writeln!(md, "| {w} | {s} | {} |", m.join(" | "));
            }
            Err(e) => {
                let e1 = e.replace([',', '|', '\n'], " ");
                let _ = writeln!(csv, "{w},{s},{}{e1}", ",".repeat(COLUMNS.len()));
                let _ = writeln!(
                    md,
                    "| {w} | {s} | failed: {e1} |{}",
                    "|".repeat(COLUMNS.len() - 1)
                );
            }
        }
    }
    for (name, text) in [("fluid-scaling.csv", &csv), ("fluid-scaling.md", &md)] {
        let p = out.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

fn write_plots(out: &Path, rows: &[Row]) -> Result<()> {
    let series = |key: &str| -> Vec<Labelled> {
        let mut by: Vec<Labelled> = Vec::new();
        for (w, _, r) in rows {
            let Ok(v) = r else { continue };
            let n = v["particles_total"].as_f64().unwrap_or(f64::NAN);
            let y = v[key].as_f64().unwrap_or(f64::NAN);
            let label = if w == "particles" {
                "wall particles"
            } else {
                "polygon walls"
            }
            .to_string();
            match by.iter_mut().find(|s| s.0 == label) {
                Some(s) => s.1.push((n, y, String::new())),
                None => by.push((label, vec![(n, y, String::new())])),
            }
        }
        by
    };
    let plots = [
        (
            "fluid-scaling.png",
            "Fluid step: cost per particle",
            "µs per particle per step",
            "us_per_particle_step",
        ),
        (
            "fluid-scaling-memory.png",
            "Fluid: peak memory per particle",
            "bytes per particle",
            "bytes_per_particle",
        ),
    ];
    for (file, title, y, key) in plots {
        // No plot from an earlier study stays beside this one's table.
        let _ = std::fs::remove_file(out.join(file));
        log_log_plot(&out.join(file), title, "particles (total)", y, &series(key))?;
    }
    Ok(())
}

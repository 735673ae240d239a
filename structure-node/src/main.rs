//! `structure-node`: run a structure-only scene (`solve`) or print its lowest
//! natural frequencies (`modes`), or serve the solver to the coupler over
//! Zenoh (`serve`).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use scene::output::{write_summary, ProbeWriter};
use scene::vtk::{write_vtp, PointData, PvdSeries};
use scene::SceneDoc;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use structure_node::modal::lowest_modes;
use structure_node::{StructureError, Structures};

#[derive(Parser)]
#[command(
    name = "structure-node",
    version,
    about = "Kirchhoff plate / Euler-Bernoulli beam FEM with Newmark-beta"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a structure-only scene: writes DIR/probes.csv, DIR/summary.json and a VTK series.
    Solve {
        /// Scene TOML file.
        scene: PathBuf,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Override a scene key by dotted path, e.g. structure.elements=[40,40].
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Print the lowest N natural frequencies (Hz) as a JSON array.
    Modes {
        scene: PathBuf,
        #[arg(long, default_value_t = 6)]
        count: usize,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Serve the solver over Zenoh to the coupler.
    Serve(proto::node::ServeOptions),
}

/// Run the command; print an error as one paragraph (its causes joined,
/// never a backtrace) and exit 2 for bad input, 3 for a numerical fault
/// of the solver, 1 for anything else (`scene::exit`).
fn main() -> ExitCode {
    scene::exit::finish(command(), exit_code)
}

fn exit_code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if cause.downcast_ref::<scene::SceneError>().is_some() {
            return scene::exit::INPUT;
        }
        match cause.downcast_ref::<StructureError>() {
            Some(StructureError::Scene(_) | StructureError::Input(_)) => return scene::exit::INPUT,
            Some(StructureError::Singular(_) | StructureError::Numerical(_)) => {
                return scene::exit::NODE
            }
            _ => {}
        }
    }
    scene::exit::ERROR
}

fn command() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Solve { scene, out, sets } => solve(&scene, &out, &sets),
        Command::Modes { scene, count, sets } => modes(&scene, count, &sets),
        Command::Serve(opts) => {
            if opts.threads > 0 {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(opts.threads)
                    .build_global()
                    .context("thread pool")?;
            }
            let end = proto::node::serve_node(
                Box::new(structure_node::participant::StructureParticipant::new()),
                proto::Role::Structure,
                &opts,
            )?;
            tracing::info!(?end, "structure node done");
            Ok(())
        }
    }
}

/// The lowest `count` frequencies: one JSON array for a single structure;
/// for several, an array of `{"structure": name, "hz": [...]}` in order.
fn modes(path: &Path, count: usize, sets: &[String]) -> Result<()> {
    let doc = SceneDoc::load(path, sets)?;
    let (all, _) = Structures::from_doc(&doc)?;
    let mut hz = Vec::with_capacity(all.len());
    for solver in all.solvers() {
        hz.push(lowest_modes(&solver.model, count)?.hz());
    }
    if let [one] = hz.as_slice() {
        println!("{}", serde_json::to_string(one)?);
        return Ok(());
    }
    let each: Vec<_> = (all.names().iter().zip(&hz))
        .map(|(name, hz)| serde_json::json!({ "structure": name, "hz": hz }))
        .collect();
    println!("{}", serde_json::to_string(&each)?);
    Ok(())
}

/// One VTK file of every structure: reference nodes, quads, displacement,
/// velocity, deflection, von Mises stress.
fn write_snapshot(series: &mut PvdSeries, all: &Structures) -> Result<()> {
    let to3 =
        |v: Vec<f64>| -> Vec<[f64; 3]> { v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() };
    let disp = to3(all.nodal_displacement());
    let vel = to3(all.nodal_velocity());
    let vm = all.nodal_von_mises();
    let w = all.nodal_w();
    let path = series.next_path();
    write_vtp(
        &path,
        &all.nodes(),
        &all.quads(),
        &[
            PointData::Vector("displacement", &disp),
            PointData::Vector("velocity", &vel),
            PointData::Scalar("deflection", &w),
            PointData::Scalar("von_mises", &vm),
        ],
    )
    .with_context(|| format!("writing {}", path.display()))?;
    series.push(all.t())?;
    Ok(())
}

fn solve(path: &Path, out: &Path, sets: &[String]) -> Result<()> {
    let start = Instant::now();
    let doc = SceneDoc::load(path, sets)?;
    let (mut all, scenes) = Structures::from_doc(&doc)?;
    let scene = scenes.first().context("the scene has no structure")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut probes = ProbeWriter::create(out, all.probe_names())
        .with_context(|| format!("creating {}/probes.csv", out.display()))?;
    let mut series = if scene.run.vtk {
        Some(PvdSeries::new(out, "plate"))
    } else {
        None
    };
    let dt = all.dt();
    let end = scene.run.end_time;
    let steps = (end / dt * (1.0 - 1e-12)).ceil().max(1.0) as u64;
    let every = (scene.run.output_interval / dt).round().max(1.0) as u64;
    let probe_every = (scene.run.probe_interval() / dt).round().max(1.0) as u64;
    probes.push(0.0, &all.probe_values())?;
    if let Some(s) = series.as_mut() {
        write_snapshot(s, &all)?;
    }
    let mut status = "ok".to_string();
    let mut error = None;
    let mut done = 0u64;
    for k in 1..=steps {
        // Times are k·dt (no drift); the last step lands exactly on end_time.
        let (h, t_next) = if k == steps {
            let h = end - (k - 1) as f64 * dt;
            (if (h - dt).abs() <= 1e-9 * dt { dt } else { h }, end)
        } else {
            (dt, k as f64 * dt)
        };
        if let Err(e) = all.step_to(h, t_next) {
            status = "failed".into();
            error = Some(e);
            break;
        }
        done = k;
        let at_out = k % every == 0 || k == steps;
        if at_out || k % probe_every == 0 {
            probes.push(all.t(), &all.probe_values())?;
        }
        if at_out {
            if let Some(s) = series.as_mut() {
                write_snapshot(s, &all)?;
            }
        }
    }
    let summary = serde_json::json!({
        "status": status,
        "error": error.as_ref().map(ToString::to_string),
        "name": scene.run.name,
        "wall_time_s": start.elapsed().as_secs_f64(),
        "steps": done,
        "dofs": all.nfree(),
        "t_end": all.t(),
        "dt": dt,
        "factorizations": all.factorizations(),
        "kinetic_energy": all.kinetic_energy(),
        "strain_energy": all.strain_energy(),
        "probes": probes.stats_json(),
    });
    write_summary(out, &summary)?;
    if let Some(e) = error {
        return Err(anyhow::Error::new(e).context(format!("run failed after {done} steps")));
    }
    Ok(())
}

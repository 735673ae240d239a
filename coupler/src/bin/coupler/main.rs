//! `coupler`: runs a scene. Starts the nodes the scene needs as separate
//! processes on loopback (or attaches to nodes started elsewhere, or runs
//! everything in this process), drives the coupling and writes the outputs.
//! The other commands (compare, stats, bench, render) are `fsi-tools`'.

mod nodes;
mod progress;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use coupler::config::CouplingConfig;
use coupler::kfbi::MappingError;
use coupler::run::{run_with_reattach, Reattach, RunOptions, RunResult};
use coupler::scheme::{Coupling, CouplingError};
use nodes::Nodes;
use progress::Bar;
use proto::bus::Router;
use proto::Role;
use scene::{ProbeSpec, RunSection, SceneDoc};
use serde::Deserialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// The embedded default scene: a small 3D elastic-wall dam break.
const DEFAULT_SCENE: &str = include_str!("../../../../deploy/scenes/default-elastic-small.toml");

#[derive(Parser)]
#[command(
    name = "coupler",
    version,
    about = "MPS–FEM fluid–structure co-simulation coupler"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene (the embedded small 3D elastic dam break if none is given).
    Run(RunArgs),
    /// Benchmarks: `coupling` runs the scene (default: the embedded one) with
    /// every scheme and acceleration and tabulates iterations, wall time and
    /// the peak-deflection difference from a tight-tolerance reference.
    Bench(BenchArgs),
    /// Render a particle snapshot (`fluid_NNNNN.vtp`) as a side view PNG coloured by pressure.
    Render {
        vtp: PathBuf,
        #[arg(long, default_value = "frame.png")]
        out: PathBuf,
        #[arg(long, default_value = "pressure")]
        field: String,
    },
    /// Run a Zenoh router in this process until killed: what
    /// `zenohd -c deploy/zenoh/router.json5` does for a run (no plugins).
    /// Coupler and nodes join it as clients (deploy/zenoh/client.json5).
    Router {
        /// Zenoh JSON5 configuration (e.g. deploy/zenoh/router.json5); the
        /// mode is forced to `router`.
        #[arg(long)]
        zenoh_config: Option<PathBuf>,
        /// Endpoint to listen on, e.g. `tcp/0.0.0.0:7447` (repeatable;
        /// replaces the file's endpoints).
        #[arg(long)]
        listen: Vec<String>,
    },
    /// Compare two runs (e.g. rigid against elastic) and write `compare.md`.
    Compare {
        a: PathBuf,
        b: PathBuf,
        /// Where to write compare.md / compare.csv (default: B's directory).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Each probe's mean, standard deviation, min and max over a time window
    /// of a run's `probes.csv` (how steady a run settled). Prints a table.
    Stats {
        /// The run's output directory.
        out: PathBuf,
        /// Rows with t > FROM (s).
        #[arg(long, default_value_t = 0.0)]
        from: f64,
        /// Rows with t <= TO (s); default: all.
        #[arg(long, default_value_t = f64::INFINITY)]
        to: f64,
        /// Only this probe (repeatable); default: every probe.
        #[arg(long = "probe", value_name = "NAME")]
        probes: Vec<String>,
    },
}

#[derive(Args)]
struct BenchArgs {
    /// Study: `coupling`, `stability` (stress tests and the limits
    /// found), `skip` (each saving switched off, on the default scene)
    /// `ensemble` (how much one run's impact figures move when
    /// gravity changes by 1e-5 to 2e-4 of itself; needs `--scene`) or
    /// `hydroelastic` (the load reduction of a flexible tank face against
    /// its rigid twin over the wall's thickness; needs `--scene`).
    study: String,
    /// `coupling`: the scene (default: the embedded small elastic dam
    /// break); `ensemble`, `hydroelastic`: the scene (required).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "bench")]
    out: PathBuf,
    /// Extra overrides for every case.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// `skip`: run every case this many times and report the median wall time.
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// `ensemble`: runs of the scene (the first as given, the others
    /// with gravity changed by 1e-5 to 2e-4 of itself), 2 to 10;
    /// `hydroelastic`: paired members (rigid and each thickness), 1 to 10.
    #[arg(long, default_value_t = 5)]
    members: usize,
    /// `hydroelastic`: the wall thicknesses, m, comma-separated
    /// (default 0.01,0.005,0.003,0.002,0.001).
    #[arg(long, value_delimiter = ',')]
    thickness: Vec<f64>,
    /// `hydroelastic`: redraw the plots of the finished study in `--out`
    /// from its `bench-hydroelastic.json`, running nothing.
    #[arg(long)]
    replot: bool,
}

#[derive(Args)]
struct RunArgs {
    /// Scene file (TOML). Default: the embedded small elastic dam break.
    scene: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Override a scene key by dotted path, e.g. `--set coupling.scheme=explicit`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Run the solvers inside this process (no Zenoh).
    #[arg(long, conflicts_with = "attach")]
    in_process: bool,
    /// Do not start nodes: wait for nodes started elsewhere under the same run id.
    #[arg(long)]
    attach: bool,
    /// Run id (key prefix `fsi/<run>/...`). Default: the scene's run.name plus the process id.
    #[arg(long)]
    run_id: Option<String>,
    /// Zenoh JSON5 configuration (e.g. deploy/zenoh/client.json5 for a router).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Zenoh endpoint to listen on (default: a free tcp port on 127.0.0.1 when starting nodes).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (e.g. a zenohd router).
    #[arg(long)]
    connect: Vec<String>,
    /// Worker threads per solver (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: u32,
    /// Continue the killed run in this output directory from its last
    /// checkpoint (`coupling.checkpoint_interval`), with the scene it saved.
    #[arg(long, value_name = "OUT", conflicts_with_all = ["scene", "sets"])]
    resume: Option<PathBuf>,
    /// Seconds to wait for attached nodes to appear.
    #[arg(long, default_value_t = 60.0)]
    wait: f64,
}

/// The top level of a scene as the coupler sees it: the solver sections are
/// validated by their nodes at `configure`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CouplerScene {
    run: RunSection,
    #[serde(default)]
    fluid: Option<toml::Value>,
    #[serde(default)]
    structure: Option<toml::Value>,
    #[serde(default)]
    coupling: Option<CouplingConfig>,
    #[serde(default)]
    probe: Vec<ProbeSpec>,
}

/// Exit codes (documented in README.md).
use scene::exit::{
    CONVERGENCE as EXIT_CONVERGENCE, ERROR as EXIT_ERROR, INPUT as EXIT_INPUT, NODE as EXIT_NODE,
};

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Run(args) => run_cmd(args),
        Cmd::Bench(args) => bench_cmd(args).map(print_md),
        Cmd::Render { vtp, out, field } => {
            let title = format!("{} ({field})", vtp.display());
            fsi_tools::render::render_particles(&vtp, &out, &field, &title)
                .map(|_| ExitCode::SUCCESS)
                .map_err(anyhow::Error::from)
        }
        Cmd::Router {
            zenoh_config,
            listen,
        } => router_cmd(zenoh_config.as_deref(), &listen),
        Cmd::Compare { a, b, out } => fsi_tools::compare::compare_cmd(&a, &b, out.as_deref())
            .map(|_| ExitCode::SUCCESS)
            .map_err(anyhow::Error::from),
        Cmd::Stats {
            out,
            from,
            to,
            probes,
        } => fsi_tools::stats::stats_cmd(&out, from, to, &probes)
            .map_err(anyhow::Error::from)
            .map(print_md),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            let code = if e.downcast_ref::<scene::SceneError>().is_some() {
                EXIT_INPUT
            } else {
                EXIT_ERROR
            };
            ExitCode::from(code)
        }
    }
}

fn router_cmd(zenoh_config: Option<&Path>, listen: &[String]) -> Result<ExitCode> {
    let router = Router::open(zenoh_config, listen).context("opening the Zenoh router")?;
    tracing::info!(zid = %router.zid(), ?listen, "router up; stop it with Ctrl-C or SIGTERM");
    loop {
        std::thread::sleep(Duration::from_secs(3600));
    }
}

/// Print a study's or a command's Markdown table.
fn print_md(md: String) -> ExitCode {
    print!("{md}");
    ExitCode::SUCCESS
}

/// `coupler bench STUDY`: the options each study takes, then the study.
fn bench_cmd(a: BenchArgs) -> Result<String> {
    use fsi_tools::{bench, studies};
    let BenchArgs {
        study,
        scene,
        out,
        sets,
        repeat,
        members,
        thickness,
        replot,
    } = a;
    let md = match study.as_str() {
        "stability" | "skip" if scene.is_some() => anyhow::bail!(
            "`--scene` applies to the `coupling` and `ensemble` studies only (`{study}` runs its own shipped scenes)"
        ),
        s if s != "skip" && repeat != 1 => {
            anyhow::bail!("`--repeat` applies to the `skip` study only")
        }
        s if !matches!(s, "ensemble" | "hydroelastic") && members != 5 => {
            anyhow::bail!("`--members` applies to the `ensemble` and `hydroelastic` studies only")
        }
        s if s != "hydroelastic" && !thickness.is_empty() => {
            anyhow::bail!("`--thickness` applies to the `hydroelastic` study only")
        }
        "ensemble" if !(2..=studies::ENSEMBLE_MEMBERS_MAX).contains(&members) => anyhow::bail!(
            "`--members` must be 2 to {}, not {members}",
            studies::ENSEMBLE_MEMBERS_MAX
        ),
        "ensemble" => match scene {
            None => anyhow::bail!("the `ensemble` study needs `--scene SCENE.toml`"),
            Some(scene) => studies::ensemble(&scene, &out, &sets, members)?,
        },
        s if s != "hydroelastic" && replot => {
            anyhow::bail!("`--replot` applies to the `hydroelastic` study only")
        }
        "hydroelastic" if replot => {
            studies::hydroelastic_replot(&out)?;
            format!("redrew the plots in {}\n", out.display())
        }
        "hydroelastic" => {
            let Some(scene) = scene else {
                anyhow::bail!("the `hydroelastic` study needs `--scene SCENE.toml`")
            };
            let th = if thickness.is_empty() {
                studies::HYDROELASTIC_THICKNESS.to_vec()
            } else {
                thickness
            };
            studies::hydroelastic(&scene, &out, &sets, &th, members, &first_frequency)?
        }
        "coupling" => bench::coupling(scene.as_deref(), &out, &sets)?,
        "stability" => studies::stability(&out, &sets)?,
        "skip" => studies::skip(&out, &sets, repeat)?,
        other => anyhow::bail!(
            "unknown study `{other}` (known: coupling, stability, skip, ensemble, hydroelastic)"
        ),
    };
    Ok(md)
}

/// The lowest natural frequency of a scene's (first) structure, Hz.
#[cfg(feature = "in-process")]
fn first_frequency(doc: &SceneDoc) -> std::result::Result<f64, String> {
    let (all, _) = structure_node::Structures::from_doc(doc).map_err(|e| e.to_string())?;
    let solver = all.solvers().first().ok_or("the scene has no structure")?;
    let modes = structure_node::modal::lowest_modes(&solver.model, 1).map_err(|e| e.to_string())?;
    modes
        .hz()
        .first()
        .copied()
        .ok_or_else(|| "no mode".to_string())
}

#[cfg(not(feature = "in-process"))]
fn first_frequency(_: &SceneDoc) -> std::result::Result<f64, String> {
    Err("this coupler is built without the structure solver (feature `in-process`)".into())
}

/// The scene of a run, checked, and its `[coupling]` section.
struct Loaded {
    doc: SceneDoc,
    sc: CouplerScene,
    cfg: CouplingConfig,
}

/// Load the scene (`--resume OUT`: the one it saved, and its outputs go
/// there), check what the coupler reads of it, create the output directory
/// and keep the exact scene that ran next to its results.
fn load_scene(args: &mut RunArgs) -> Result<Loaded> {
    let doc = match (&args.resume, &args.scene) {
        (Some(dir), _) => SceneDoc::load(&dir.join("scene.toml"), &[])?,
        (None, Some(p)) => SceneDoc::load(p, &args.sets)?,
        (None, None) => SceneDoc::from_text(
            "<embedded:default-elastic-small>",
            DEFAULT_SCENE,
            &args.sets,
        )?,
    };
    if let Some(dir) = &args.resume {
        args.out = dir.clone();
    }
    // The nodes get the scene as text: mesh files must not depend on their
    // working directory.
    let doc = doc.with_absolute_mesh_paths();
    let sc: CouplerScene = doc.parse()?;
    sc.run.validate(&doc)?;
    scene::validate_probes(&doc, &sc.probe)?;
    let cfg = sc.coupling.clone().unwrap_or_default();
    cfg.validate(&doc)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output directory {}", args.out.display()))?;
    if args.resume.is_none() {
        std::fs::write(args.out.join("scene.toml"), &doc.text).context("writing scene.toml")?;
    }
    Ok(Loaded { doc, sc, cfg })
}

/// The participants the scene needs: the fluid if it has `[fluid]`, the
/// structure if it has `[structure]`, at least one.
fn roles(doc: &SceneDoc, sc: &CouplerScene) -> Result<Vec<Role>> {
    let needs = |has: bool| has.then_some(());
    let roles: Vec<Role> = [
        needs(sc.fluid.is_some()).map(|_| Role::Fluid),
        needs(sc.structure.is_some()).map(|_| Role::Structure),
    ]
    .into_iter()
    .flatten()
    .collect();
    if roles.is_empty() {
        return Err(doc
            .invalid("fluid", "the scene has neither [fluid] nor [structure]")
            .into());
    }
    Ok(roles)
}

fn run_cmd(mut args: RunArgs) -> Result<ExitCode> {
    let Loaded { doc, sc, cfg } = load_scene(&mut args)?;
    let roles = roles(&doc, &sc)?;
    let mut nodes = if args.in_process {
        Nodes::in_process(&roles)?
    } else {
        Nodes::over_bus(&args, &sc.run.name, &cfg, &roles)?
    };
    let checkpoint_interval = cfg.checkpoint_interval;
    let reattach_timeout = cfg.reattach_timeout;
    let (fluid, structure) = (nodes.fluid.take(), nodes.structure.take());
    let mut coupling = match Coupling::new(fluid, structure, &doc.text, args.threads, cfg) {
        Ok(c) => c,
        Err(e) => {
            write_error_summary(&args.out, &sc.run.name, &e.to_string());
            return Ok(report_error(&e));
        }
    };
    let opts = RunOptions {
        sensor_smoothing: sc.run.sensor_smoothing(),
        name: sc.run.name.clone(),
        end_time: sc.run.end_time,
        output_interval: sc.run.output_interval,
        probe_interval: sc.run.probe_interval(),
        vtk: sc.run.vtk,
        out: Some(args.out.clone()),
        checkpoint_interval,
        resume: args.resume.is_some(),
    };
    let mut reattach = nodes.reattach(reattach_timeout);
    let mut bar = Bar::new(sc.run.end_time);
    let result = run_with_reattach(
        &mut coupling,
        &opts,
        &mut bar,
        reattach.as_mut().map(|r| r as &mut dyn Reattach),
    );
    drop(bar);
    Ok(finish(result, &coupling, &args.out))
}

/// Report the end of a run; after a complete one, draw its PNG plots.
fn finish(result: Result<RunResult, CouplingError>, coupling: &Coupling, out: &Path) -> ExitCode {
    match result {
        Ok(r) => {
            let wall = r.summary["wall_time_s"].as_f64().unwrap_or(f64::NAN);
            println!(
                "done: {} windows, {:.1} s wall, outputs in {}",
                coupling.windows(),
                wall,
                out.display()
            );
            if let Err(e) = fsi_tools::plots::write_plots(out) {
                tracing::warn!(error = %e, "could not write the PNG plots");
            }
            ExitCode::SUCCESS
        }
        Err(e) => report_error(&e),
    }
}

/// `summary.json` of a run that stopped before its first window (a node
/// refused the scene at `configure`, the interface could not be mapped):
/// status `error` and the reason.
fn write_error_summary(out: &Path, name: &str, error: &str) {
    let summary = serde_json::json!({
        "status": "error",
        "name": name,
        "error": error,
        "windows": 0,
        "t_end": 0.0,
    });
    if let Err(e) = scene::output::write_summary(out, &summary) {
        tracing::warn!(error = %e, "could not write {}/summary.json", out.display());
    }
}

fn report_error(e: &CouplingError) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(match e {
        CouplingError::MaxIterations { .. } => EXIT_CONVERGENCE,
        CouplingError::Participant { source, .. } if source.kind == proto::ErrorKind::Config => {
            EXIT_INPUT
        }
        // The interface does not map: a structure does not cover its
        // flexible wall or body, reaches beyond it (or has no nodes), or
        // the two sides count different structures, a fault of the scene.
        CouplingError::Config { .. }
        | CouplingError::Mapping(
            MappingError::Orphan { .. }
            | MappingError::Unreached { .. }
            | MappingError::OrphanInPart { .. }
            | MappingError::UnreachedInPart { .. }
            | MappingError::NoNodes
            | MappingError::Radius(_),
        )
        | CouplingError::Empty => EXIT_INPUT,
        CouplingError::Participant { .. }
        | CouplingError::NonFinite { .. }
        | CouplingError::Reply { .. }
        | CouplingError::Mapping(MappingError::Length { .. })
        | CouplingError::NotReattached { .. } => EXIT_NODE,
        _ => EXIT_ERROR,
    })
}

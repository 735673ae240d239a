//! `coupler`: runs a scene. Starts the nodes the scene needs as separate
//! processes on loopback (or attaches to nodes started elsewhere, or runs
//! everything in this process), drives the coupling and writes the outputs.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use coupler::config::CouplingConfig;
use coupler::run::{run_with_reattach, Progress, Reattach, RunOptions};
use coupler::scheme::{Coupling, CouplingError, WindowReport};
use proto::bus::{Bus, BusConfig, Router, Timeouts};
use proto::{Participant, Role};
use scene::{ProbeSpec, RunSection, SceneDoc};
use serde::Deserialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

/// The embedded default scene: a small 3D elastic-wall dam break.
const DEFAULT_SCENE: &str = include_str!("../../deploy/scenes/default-elastic-small.toml");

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
    Bench {
        /// Study: `coupling`, `stability` (stress tests and the limits
        /// found), `skip` (each saving switched off, on the default scene)
        /// or `ensemble` (how much one run's impact figures move when
        /// gravity changes by 1e-5 to 2e-4 of itself; needs `--scene`).
        study: String,
        /// `coupling`: the scene (default: the embedded small elastic dam
        /// break); `ensemble`: the scene (required).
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
        /// with gravity changed by 1e-5 to 2e-4 of itself), 2 to 10.
        #[arg(long, default_value_t = 5)]
        members: usize,
    },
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
const EXIT_ERROR: u8 = 1;
const EXIT_INPUT: u8 = 2;
const EXIT_NODE: u8 = 3;
const EXIT_CONVERGENCE: u8 = 4;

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
        Cmd::Bench {
            study,
            scene,
            out,
            sets,
            repeat,
            members,
        } => match study.as_str() {
            "stability" | "skip" if scene.is_some() => Err(anyhow::anyhow!(
                "`--scene` applies to the `coupling` and `ensemble` studies only (`{study}` runs its own shipped scenes)"
            )),
            s if s != "skip" && repeat != 1 => Err(anyhow::anyhow!(
                "`--repeat` applies to the `skip` study only"
            )),
            s if s != "ensemble" && members != 5 => Err(anyhow::anyhow!(
                "`--members` applies to the `ensemble` study only"
            )),
            "ensemble" if !(2..=coupler::studies::ENSEMBLE_MEMBERS_MAX).contains(&members) => {
                Err(anyhow::anyhow!(
                    "`--members` must be 2 to {}, not {members}",
                    coupler::studies::ENSEMBLE_MEMBERS_MAX
                ))
            }
            "ensemble" => match scene {
                None => Err(anyhow::anyhow!(
                    "the `ensemble` study needs `--scene SCENE.toml`"
                )),
                Some(scene) => coupler::studies::ensemble(&scene, &out, &sets, members)
                    .map(|md| {
                        print!("{md}");
                        ExitCode::SUCCESS
                    })
                    .map_err(anyhow::Error::from),
            },
            "coupling" => coupler::bench::coupling(scene.as_deref(), &out, &sets)
                .map(|md| {
                    print!("{md}");
                    ExitCode::SUCCESS
                })
                .map_err(anyhow::Error::from),
            "stability" => coupler::studies::stability(&out, &sets)
                .map(|md| {
                    print!("{md}");
                    ExitCode::SUCCESS
                })
                .map_err(anyhow::Error::from),
            "skip" => coupler::studies::skip(&out, &sets, repeat)
                .map(|md| {
                    print!("{md}");
                    ExitCode::SUCCESS
                })
                .map_err(anyhow::Error::from),
            other => Err(anyhow::anyhow!(
                "unknown study `{other}` (known: coupling, stability, skip, ensemble)"
            )),
        },
        Cmd::Render { vtp, out, field } => {
            let title = format!("{} ({field})", vtp.display());
            coupler::plots::render_particles(&vtp, &out, &field, &title)
                .map(|_| ExitCode::SUCCESS)
                .map_err(anyhow::Error::from)
        }
        Cmd::Router {
            zenoh_config,
            listen,
        } => router_cmd(zenoh_config.as_deref(), &listen),
        Cmd::Compare { a, b, out } => coupler::compare::compare_cmd(&a, &b, out.as_deref())
            .map(|_| ExitCode::SUCCESS)
            .map_err(anyhow::Error::from),
        Cmd::Stats {
            out,
            from,
            to,
            probes,
        } => coupler::stats::stats_cmd(&out, from, to, &probes)
            .map(|md| {
                print!("{md}");
                ExitCode::SUCCESS
            })
            .map_err(anyhow::Error::from),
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

/// Child processes killed when dropped (an error never leaves nodes behind).
struct Children(Vec<(Role, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (role, c) in &mut self.0 {
            // A node exits by itself after finalize; give it a moment.
            let deadline = Instant::now() + Duration::from_secs(3);
            loop {
                match c.try_wait() {
                    Ok(Some(_)) => break,
                    Ok(None) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(50))
                    }
                    _ => {
                        tracing::debug!(%role, "stopping node");
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                }
            }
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

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free tcp port")?;
    Ok(l.local_addr()?.port())
}

fn node_binary(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the coupler executable")?;
    let dir = exe
        .parent()
        .context("coupler executable has no directory")?;
    let p = dir.join(name);
    if p.exists() {
        return Ok(p);
    }
    // `cargo test` puts test binaries one level deeper (target/debug/deps).
    if let Some(up) = dir.parent() {
        let q = up.join(name);
        if q.exists() {
            return Ok(q);
        }
    }
    bail!(
        "cannot find the `{name}` executable next to {} (build it with `cargo build --workspace --bins`)",
        exe.display()
    )
}

/// How to start a node process (and start it again after it died).
#[derive(Clone)]
struct NodeSpawn {
    run_id: String,
    connect: String,
    threads: u32,
    out: PathBuf,
}

/// Start a node; `append` keeps the log of a node that died before.
fn spawn_node(role: Role, s: &NodeSpawn, append: bool) -> Result<Child> {
    let (run_id, connect, threads, out) = (&s.run_id, &s.connect, s.threads, &s.out);
    let bin = node_binary(match role {
        Role::Fluid => "fluid-node",
        Role::Structure => "structure-node",
    })?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(append)
        .truncate(!append)
        .open(out.join(format!("{}-node.log", role.as_str())))
        .context("creating the node log file")?;
    let child = Command::new(&bin)
        .arg("serve")
        .arg("--run-id")
        .arg(run_id)
        .arg("--connect")
        .arg(connect)
        .arg("--threads")
        .arg(threads.to_string())
        .arg("--exit-with-parent")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))?;
    tracing::info!(%role, pid = child.id(), "started node");
    Ok(child)
}

struct Bar {
    bar: Option<indicatif::ProgressBar>,
    start: Instant,
    last_log: Instant,
    windows: u64,
}

impl Bar {
    fn new(end_time: f64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(1_000_000);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} t = {msg} [{elapsed_precise} < {eta_precise}]",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            b.set_message(format!("0 / {end_time} s"));
            b
        });
        Self {
            bar,
            start: Instant::now(),
            last_log: Instant::now(),
            windows: 0,
        }
    }
}

impl Progress for Bar {
    fn window(&mut self, r: &WindowReport, end_time: f64) {
        self.windows += 1;
        let rate = self.windows as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
        match &self.bar {
            Some(b) => {
                b.set_position((r.t / end_time * 1e6) as u64);
                b.set_message(format!(
                    "{:.4} / {end_time} s, {rate:.1} windows/s, {} it",
                    r.t, r.iterations
                ));
            }
            None => {
                if self.last_log.elapsed() > Duration::from_secs(10) {
                    self.last_log = Instant::now();
                    let eta =
                        (end_time - r.t) / r.t.max(1e-12) * self.start.elapsed().as_secs_f64();
                    tracing::info!(
                        t = r.t,
                        window = r.window,
                        iterations = r.iterations,
                        windows_per_s = rate,
                        eta_s = eta,
                        "progress"
                    );
                }
            }
        }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Re-attaching lost nodes over the bus (`coupling.reattach_timeout`):
/// nodes this coupler started are started again; attached nodes must be
/// restarted by whoever started them, with the same run id.
struct BusReattach {
    bus: Bus,
    timeouts: Timeouts,
    wait: Duration,
    spawn: Option<NodeSpawn>,
    children: Children,
}

impl Reattach for BusReattach {
    fn timeout(&self) -> Duration {
        self.wait
    }

    fn reattach(&mut self, role: Role) -> std::result::Result<Box<dyn Participant>, String> {
        if let Some(s) = &self.spawn {
            // Our child: start it again if its process ended (a node still
            // running lost only its connection, e.g. to a router, and comes
            // back by itself).
            let i = self.children.0.iter().position(|(r, _)| *r == role);
            let ended = match i {
                Some(i) => {
                    let child = &mut self.children.0[i].1;
                    let deadline = Instant::now() + Duration::from_secs(1);
                    loop {
                        match child.try_wait() {
                            Ok(Some(status)) => break Some(status.to_string()),
                            Ok(None) if Instant::now() < deadline => {
                                std::thread::sleep(Duration::from_millis(20))
                            }
                            Ok(None) => break None,
                            Err(e) => break Some(e.to_string()),
                        }
                    }
                }
                None => Some("not started".into()),
            };
            if let Some(status) = ended {
                tracing::warn!(%role, %status, "the node process ended; starting it again");
                if let Some(i) = i {
                    self.children.0.remove(i);
                }
                let child = spawn_node(role, s, true).map_err(|e| format!("{e:#}"))?;
                self.children.0.push((role, child));
            }
        }
        let mut t = self.timeouts;
        t.connect = self.wait;
        // A node that was not restarted (router lost) may still be busy with
        // the call that was cut off: it answers hello after it.
        t.hello = t.hello.max(t.advance);
        let remote = self.bus.connect(role, t).map_err(|e| e.to_string())?;
        Ok(Box::new(remote))
    }
}

fn run_cmd(mut args: RunArgs) -> Result<ExitCode> {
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
    let sc: CouplerScene = doc.parse()?;
    sc.run.validate(&doc)?;
    scene::validate_probes(&doc, &sc.probe)?;
    let cfg = sc.coupling.clone().unwrap_or_default();
    cfg.validate(&doc)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output directory {}", args.out.display()))?;
    // Keep the exact scene that ran next to its results.
    if args.resume.is_none() {
        std::fs::write(args.out.join("scene.toml"), &doc.text).context("writing scene.toml")?;
    }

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

    let mut _children = Children(Vec::new());
    let mut _bus: Option<(Bus, Timeouts)> = None;
    let mut spawn: Option<NodeSpawn> = None;
    let mut fluid: Option<Box<dyn Participant>> = None;
    let mut structure: Option<Box<dyn Participant>> = None;
    if args.in_process {
        for r in &roles {
            match r {
                Role::Fluid => {
                    fluid = Some(Box::new(fluid_node::participant::FluidParticipant::new()))
                }
                Role::Structure => {
                    structure = Some(Box::new(
                        structure_node::participant::StructureParticipant::new(),
                    ))
                }
            }
        }
    } else {
        let run_id = args
            .run_id
            .clone()
            .unwrap_or_else(|| format!("{}-{}", sanitize(&sc.run.name), std::process::id()));
        let mut bc = BusConfig::new(run_id.clone());
        if let Some(z) = &args.zenoh_config {
            bc = bc.with_zenoh_config(z);
        }
        let mut listen = args.listen.clone();
        if !args.attach
            && listen.is_empty()
            && args.connect.is_empty()
            && args.zenoh_config.is_none()
        {
            listen.push(format!("tcp/127.0.0.1:{}", free_port()?));
        }
        for l in &listen {
            bc = bc.listen_on(l.clone());
        }
        for c in &args.connect {
            bc = bc.connect_to(c.clone());
        }
        if args.attach
            && listen.is_empty()
            && args.connect.is_empty()
            && args.zenoh_config.is_none()
        {
            bail!(
                "--attach needs --listen, --connect or --zenoh-config so the nodes can be reached"
            );
        }
        let bus = Bus::open(&bc).context("opening the Zenoh session")?;
        if !args.attach {
            // Nodes connect to our listener (or to the same router as we do).
            let target = listen
                .first()
                .cloned()
                .or_else(|| args.connect.first().cloned())
                .context("no endpoint for the nodes to connect to")?;
            let s = NodeSpawn {
                run_id: run_id.clone(),
                connect: target,
                threads: args.threads,
                out: args.out.clone(),
            };
            for r in &roles {
                _children.0.push((*r, spawn_node(*r, &s, false)?));
            }
            spawn = Some(s);
        }
        let req = Duration::from_secs_f64(cfg.request_timeout);
        let timeouts = Timeouts {
            connect: Duration::from_secs_f64(args.wait),
            hello: req.min(Duration::from_secs(10)),
            configure: req.max(Duration::from_secs(300)),
            checkpoint: req,
            advance: Duration::from_secs_f64(cfg.advance_timeout),
            snapshot: req,
            state: req,
            finalize: req,
        };
        tracing::info!(run = %run_id, ?roles, "waiting for nodes");
        for r in &roles {
            let remote = bus
                .connect(*r, timeouts)
                .with_context(|| format!("connecting to the {r} node"))?;
            match r {
                Role::Fluid => fluid = Some(Box::new(remote)),
                Role::Structure => structure = Some(Box::new(remote)),
            }
        }
        _bus = Some((bus, timeouts));
    }

    let checkpoint_interval = cfg.checkpoint_interval;
    let reattach_timeout = cfg.reattach_timeout;
    let mut coupling = match Coupling::new(fluid, structure, &doc.text, args.threads, cfg) {
        Ok(c) => c,
        Err(e) => return Ok(report_error(&e)),
    };
    let opts = RunOptions {
        name: sc.run.name.clone(),
        end_time: sc.run.end_time,
        output_interval: sc.run.output_interval,
        probe_interval: sc.run.probe_interval(),
        vtk: sc.run.vtk,
        out: Some(args.out.clone()),
        checkpoint_interval,
        resume: args.resume.is_some(),
    };
    let mut reattach = match _bus {
        Some((bus, timeouts)) if reattach_timeout > 0.0 => Some(BusReattach {
            bus,
            timeouts,
            wait: Duration::from_secs_f64(reattach_timeout),
            spawn,
            children: std::mem::replace(&mut _children, Children(Vec::new())),
        }),
        other => {
            _bus = other;
            None
        }
    };
    let mut bar = Bar::new(sc.run.end_time);
    let result = run_with_reattach(
        &mut coupling,
        &opts,
        &mut bar,
        reattach.as_mut().map(|r| r as &mut dyn Reattach),
    );
    drop(bar);
    match result {
        Ok(r) => {
            let wall = r.summary["wall_time_s"].as_f64().unwrap_or(f64::NAN);
            println!(
                "done: {} windows, {:.1} s wall, outputs in {}",
                coupling.windows(),
                wall,
                args.out.display()
            );
            if let Err(e) = coupler::plots::write_plots(&args.out) {
                tracing::warn!(error = %e, "could not write the PNG plots");
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Ok(report_error(&e)),
    }
}

fn report_error(e: &CouplingError) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(match e {
        CouplingError::MaxIterations { .. } => EXIT_CONVERGENCE,
        CouplingError::Participant { source, .. } if source.kind == proto::ErrorKind::Config => {
            EXIT_INPUT
        }
        CouplingError::Config { .. } => EXIT_INPUT,
        CouplingError::Participant { .. }
        | CouplingError::NonFinite { .. }
        | CouplingError::NotReattached { .. } => EXIT_NODE,
        _ => EXIT_ERROR,
    })
}

fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    if s.is_empty() {
        "run".into()
    } else {
        s
    }
}

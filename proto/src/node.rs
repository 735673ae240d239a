//! What a node binary's `serve` command does: join the bus, serve the
//! participant until `finalize` (or until the parent process is gone, for
//! nodes the coupler started), then leave.

use crate::bus::{serve_blocking, BusConfig, BusError, ServeEnd};
use crate::{Participant, Role};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Options of `<node> serve` (the same command line for every node binary).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct ServeOptions {
    /// Run id (key expressions `fsi/<run>/<role>/...`).
    #[arg(long = "run-id")]
    pub run: String,
    /// Zenoh JSON5 configuration file (e.g. deploy/zenoh/client.json5).
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. the coupler's or a router's (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Worker threads (0 = all cores); the binary sizes its thread pool with it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Stop serving when the parent process exits (set by the coupler for
    /// the nodes it starts, so a killed coupler leaves no node behind).
    #[arg(long)]
    pub exit_with_parent: bool,
}

/// Serve `participant` as `role` as `opts` says.
pub fn serve_node(
    participant: Box<dyn Participant>,
    role: Role,
    opts: &ServeOptions,
) -> Result<ServeEnd, BusError> {
    let mut cfg = BusConfig::new(opts.run.clone());
    if let Some(z) = &opts.zenoh_config {
        cfg = cfg.with_zenoh_config(z);
    }
    for l in &opts.listen {
        cfg = cfg.listen_on(l.clone());
    }
    for c in &opts.connect {
        cfg = cfg.connect_to(c.clone());
    }
    let shutdown = Arc::new(AtomicBool::new(false));
    if opts.exit_with_parent {
        let flag = shutdown.clone();
        let parent = std::os::unix::process::parent_id();
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(250));
            if std::os::unix::process::parent_id() != parent {
                tracing::warn!(%role, "parent process exited; stopping");
                flag.store(true, Ordering::SeqCst);
                return;
            }
        });
    }
    serve_blocking(participant, role, &cfg, &shutdown)
}

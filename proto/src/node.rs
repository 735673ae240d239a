//! What a node binary's `serve` command does: join the bus, serve the
//! participant until `finalize` (or until the parent process is gone, for
//! nodes the coupler started), then leave.
//!
//! Test aid: the hidden `--debug-hang-after-windows N` makes the node stop
//! answering (while keeping its liveliness token, i.e. "alive but hung")
//! at the first `advance` of window N or later. It is for the fault tests
//! (`tests/tests/faults.rs`) only and is not shown in `--help`.

use crate::bus::{serve_blocking, BusConfig, BusError, ServeEnd};
use crate::{
    Advance, AdvanceReply, Configure, ConfigureReply, FinalizeReply, HelloReply, Participant,
    ParticipantError, Role, Snapshot,
};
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
    /// Test aid (hidden): stop answering, with the liveliness token kept, at
    /// the first `advance` of this window or later. Simulates a hung node.
    #[arg(long, hide = true, value_name = "N")]
    pub debug_hang_after_windows: Option<u64>,
}

/// A participant that hangs (sleeps until `shutdown`) from the first
/// `advance` of window `after` on: the test aid behind
/// `--debug-hang-after-windows`.
struct HangAfter {
    inner: Box<dyn Participant>,
    after: u64,
    hung: bool,
    shutdown: Arc<AtomicBool>,
}

impl HangAfter {
    fn hang(&mut self, verb: &str) -> ParticipantError {
        if !self.hung {
            tracing::warn!(
                verb,
                after = self.after,
                "--debug-hang-after-windows: not answering from now on"
            );
        }
        self.hung = true;
        while !self.shutdown.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(100));
        }
        ParticipantError::new(
            crate::ErrorKind::Unavailable,
            "shut down while hung (--debug-hang-after-windows)",
        )
    }
}

impl Participant for HangAfter {
    fn hello(&mut self) -> HelloReply {
        if self.hung {
            let _ = self.hang("hello");
        }
        self.inner.hello()
    }
    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        if self.hung {
            return Err(self.hang("configure"));
        }
        self.inner.configure(req)
    }
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        if self.hung {
            return Err(self.hang("write_checkpoint"));
        }
        self.inner.write_checkpoint()
    }
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        if self.hung {
            return Err(self.hang("read_checkpoint"));
        }
        self.inner.read_checkpoint()
    }
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        if self.hung || req.window >= self.after {
            return Err(self.hang("advance"));
        }
        self.inner.advance(req)
    }
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        if self.hung {
            return Err(self.hang("snapshot"));
        }
        self.inner.snapshot()
    }
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        if self.hung {
            return Err(self.hang("save_state"));
        }
        self.inner.save_state()
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<(), ParticipantError> {
        if self.hung {
            return Err(self.hang("load_state"));
        }
        self.inner.load_state(bytes)
    }
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        if self.hung {
            return Err(self.hang("finalize"));
        }
        self.inner.finalize()
    }
    fn commit(&mut self) -> Result<AdvanceReply, ParticipantError> {
        if self.hung {
            return Err(self.hang("commit"));
        }
        self.inner.commit()
    }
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
    let participant: Box<dyn Participant> = match opts.debug_hang_after_windows {
        Some(after) => Box::new(HangAfter {
            inner: participant,
            after,
            hung: false,
            shutdown: shutdown.clone(),
        }),
        None => participant,
    };
    serve_blocking(participant, role, &cfg, &shutdown)
}

//! The Zenoh glue (feature `bus`): a server that serves any [`Participant`]
//! on a session, and [`RemoteParticipant`], a client proxy that implements
//! [`Participant`] by querying such a server.
//!
//! - Every verb is a queryable on `fsi/<run>/<role>/<verb>`; the server runs
//!   the participant on the calling thread, one call at a time.
//! - A served node holds the liveliness token `fsi/<run>/<role>/alive`. The
//!   client watches it: when it drops, the pending call and every later call
//!   fail at once with [`ErrorKind::Unavailable`], naming the role.
//! - Queries use `CongestionControl::Block` (replies inherit the query's
//!   congestion control in zenoh 1.x), so large fields are never dropped.
//! - Calls are blocking (zenoh's `Wait`); no async runtime is needed by
//!   the caller. Do not call them from inside an async task.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use serde::de::DeserializeOwned;
use serde::Serialize;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, Query, QueryTarget};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

use crate::check;
use crate::codec::{self, decode_request};
use crate::keys::{alive_key, coupler_alive_key, validate_run_id, verb_key, Verb};
use crate::{
    advance_with_checkpoint, Advance, AdvanceReply, Configure, ConfigureReply, Empty, ErrorKind,
    FinalizeReply, Hello, HelloReply, Participant, ParticipantError, Role, Snapshot, StateBlob,
    CHECKPOINT_IN_ADVANCE, PROTOCOL_VERSION,
};

/// Default endpoint of the local deployment: the coupler listens here and
/// the nodes connect to it.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// How often a waiting call looks at the liveliness of its node.
const POLL: Duration = Duration::from_millis(20);

/// An error of the bus layer.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("invalid run id {run:?}: {reason}")]
    InvalidRunId { run: String, reason: String },
    #[error("invalid bus configuration: {0}")]
    Config(String),
    #[error("cannot open the Zenoh session: {0}")]
    Open(String),
    #[error("cannot declare {what}: {message}")]
    Declare { what: String, message: String },
    #[error("no {role} node alive on run {run:?} after {waited:?} (liveliness key {key})")]
    NotFound {
        role: Role,
        run: String,
        waited: Duration,
        key: String,
    },
    #[error("{role} node on run {run:?}: {source}")]
    Participant {
        role: Role,
        run: String,
        #[source]
        source: ParticipantError,
    },
    #[error("the Zenoh session was closed while serving {role} on run {run:?}")]
    Closed { role: Role, run: String },
}

/// Zenoh mode of a session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BusMode {
    /// Talks to other peers directly (the local deployment).
    Peer,
    /// Talks through a `zenohd` router (nodes on other machines).
    Client,
}

impl BusMode {
    fn as_str(self) -> &'static str {
        match self {
            BusMode::Peer => "peer",
            BusMode::Client => "client",
        }
    }
}

/// How to join the bus.
///
/// Without `zenoh_config` the session is built from zenoh's defaults with:
/// mode `peer` (or `mode`), multicast scouting off, no listener except the
/// `listen` endpoints, the `connect` endpoints, and quick reconnection
/// (retry after 100 ms, at most every 1 s). At least one endpoint must be
/// given then. With `zenoh_config` (a zenoh JSON5 file), the file is the
/// base and only what is set here (`mode`, non-empty `listen`/`connect`)
/// overrides it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BusConfig {
    /// Run id: the second key chunk, `fsi/<run>/...`.
    pub run: String,
    /// Zenoh JSON5 configuration file.
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode; `None` = `peer`, or the file's mode.
    pub mode: Option<BusMode>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
}

impl BusConfig {
    /// A configuration for run `run` with no endpoint yet.
    pub fn new(run: impl Into<String>) -> Self {
        BusConfig {
            run: run.into(),
            zenoh_config: None,
            mode: None,
            listen: Vec::new(),
            connect: Vec::new(),
        }
    }

    /// The coupler's side of a local run: listen on [`DEFAULT_ENDPOINT`].
    pub fn local_coupler(run: impl Into<String>) -> Self {
        Self::new(run).listen_on(DEFAULT_ENDPOINT)
    }

    /// A node's side of a local run: connect to [`DEFAULT_ENDPOINT`].
    pub fn local_node(run: impl Into<String>) -> Self {
        Self::new(run).connect_to(DEFAULT_ENDPOINT)
    }

    /// Add a listen endpoint.
    pub fn listen_on(mut self, endpoint: impl Into<String>) -> Self {
        self.listen.push(endpoint.into());
        self
    }

    /// Add a connect endpoint.
    pub fn connect_to(mut self, endpoint: impl Into<String>) -> Self {
        self.connect.push(endpoint.into());
        self
    }

    /// Use a zenoh JSON5 configuration file as the base.
    pub fn with_zenoh_config(mut self, path: impl Into<PathBuf>) -> Self {
        self.zenoh_config = Some(path.into());
        self
    }

    /// Set the zenoh mode.
    pub fn with_mode(mut self, mode: BusMode) -> Self {
        self.mode = Some(mode);
        self
    }

    /// The zenoh configuration this describes.
    pub fn to_zenoh_config(&self) -> Result<zenoh::Config, BusError> {
        validate_run_id(&self.run).map_err(|reason| BusError::InvalidRunId {
            run: self.run.clone(),
            reason,
        })?;
        let set = |c: &mut zenoh::Config, key: &str, value: &str| {
            c.insert_json5(key, value)
                .map_err(|e| BusError::Config(format!("{key} = {value}: {e}")))
        };
        let mut c = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                BusError::Config(format!("zenoh config file {}: {e}", path.display()))
            })?,
            None => {
                if self.listen.is_empty() && self.connect.is_empty() {
                    return Err(BusError::Config(format!(
                        "run {:?}: no listen or connect endpoint and no zenoh config file",
                        self.run
                    )));
                }
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", "\"peer\"")?;
                set(&mut c, "scouting/multicast/enabled", "false")?;
                set(&mut c, "listen/endpoints", "[]")?;
                set(
                    &mut c,
                    "connect/retry",
                    "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}",
                )?;
                c
            }
        };
        if let Some(mode) = self.mode {
            set(&mut c, "mode", &format!("\"{}\"", mode.as_str()))?;
        }
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", &endpoint_list(&self.listen)?)?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", &endpoint_list(&self.connect)?)?;
        }
        Ok(c)
    }
}

fn endpoint_list(endpoints: &[String]) -> Result<String, BusError> {
    let mut items = Vec::with_capacity(endpoints.len());
    for ep in endpoints {
        if ep.contains(['"', '\\']) || ep.chars().any(char::is_whitespace) {
            return Err(BusError::Config(format!(
                "endpoint {ep:?} contains a quote, backslash or space"
            )));
        }
        zenoh::config::EndPoint::try_from(ep.clone())
            .map_err(|e| BusError::Config(format!("endpoint {ep:?}: {e}")))?;
        items.push(format!("\"{ep}\""));
    }
    Ok(format!("[{}]", items.join(",")))
}

/// An open Zenoh session joined to one run. Cheap to clone (the session is
/// reference counted); the session closes when the last clone is dropped
/// or at [`Bus::close`].
#[derive(Clone)]
pub struct Bus {
    session: Session,
    run: String,
    /// The session is a Zenoh client (it talks through a router only).
    client: bool,
}

impl Bus {
    /// Open a session as `cfg` says.
    pub fn open(cfg: &BusConfig) -> Result<Bus, BusError> {
        let zc = cfg.to_zenoh_config()?;
        let client = zc
            .get_json("mode")
            .map(|m| m.contains("client"))
            .unwrap_or(false);
        let session = zenoh::open(zc)
            .wait()
            .map_err(|e| BusError::Open(e.to_string()))?;
        Ok(Bus {
            session,
            run: cfg.run.clone(),
            client,
        })
    }

    /// A client session with no router connected: the router is gone (or
    /// not reached yet). Always false for peer sessions.
    pub fn router_lost(&self) -> bool {
        self.client && self.session.info().routers_zid().wait().next().is_none()
    }

    /// The run id.
    pub fn run(&self) -> &str {
        &self.run
    }

    /// The underlying zenoh session.
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Close the session: its queryables and liveliness tokens go away at
    /// once for every peer.
    pub fn close(&self) -> Result<(), BusError> {
        self.session
            .close()
            .wait()
            .map_err(|e| BusError::Open(format!("closing the session: {e}")))
    }

    /// Is a `role` node alive on this run now? (A liveliness query.)
    pub fn is_alive(&self, role: Role) -> Result<bool, BusError> {
        let key = alive_key(&self.run, role);
        let replies = self
            .session
            .liveliness()
            .get(&key)
            .timeout(Duration::from_secs(2))
            .wait()
            .map_err(|e| BusError::Declare {
                what: format!("liveliness query {key}"),
                message: e.to_string(),
            })?;
        while let Ok(reply) = replies.recv() {
            if reply.result().is_ok() {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Wait until a `role` node is alive on this run, at most `timeout`.
    pub fn wait_for(&self, role: Role, timeout: Duration) -> Result<(), BusError> {
        let link = Link::watch(self, role)?;
        if link.wait_seen(timeout) {
            Ok(())
        } else {
            Err(BusError::NotFound {
                role,
                run: self.run.clone(),
                waited: timeout,
                key: alive_key(&self.run, role),
            })
        }
    }

    /// Wait for a `role` node (at most `timeouts.connect`), say `hello` and
    /// check its protocol version and role.
    pub fn connect(&self, role: Role, timeouts: Timeouts) -> Result<RemoteParticipant, BusError> {
        let link = Link::watch(self, role)?;
        if !link.wait_seen(timeouts.connect) {
            return Err(BusError::NotFound {
                role,
                run: self.run.clone(),
                waited: timeouts.connect,
                key: alive_key(&self.run, role),
            });
        }
        let mut remote = RemoteParticipant {
            bus: self.clone(),
            role,
            timeouts,
            keys: Verb::ALL.map(|v| verb_key(&self.run, role, v)),
            hello: None,
            link,
            points: None,
        };
        let hello = Hello {
            version: PROTOCOL_VERSION,
            from: format!(
                "proto {} ({})",
                env!("CARGO_PKG_VERSION"),
                self.session.zid()
            ),
        };
        let reply: HelloReply =
            remote
                .call(Verb::Hello, &hello)
                .map_err(|source| BusError::Participant {
                    role,
                    run: self.run.clone(),
                    source,
                })?;
        if reply.role != role {
            return Err(BusError::Participant {
                role,
                run: self.run.clone(),
                source: ParticipantError::protocol(format!(
                    "the node on {} says it is {}, not {role}",
                    verb_key(&self.run, role, Verb::Hello),
                    reply.role
                )),
            });
        }
        remote.hello = Some(reply);
        Ok(remote)
    }

    /// Serve `participant` as `role` on this session until it is finalized,
    /// `shutdown` is set, or the session is closed. Declares one queryable
    /// per verb, then the liveliness token; runs every call on this thread,
    /// in arrival order.
    pub fn serve(
        &self,
        participant: Box<dyn Participant>,
        role: Role,
        shutdown: &AtomicBool,
    ) -> Result<ServeEnd, BusError> {
        self.serve_with(participant, role, shutdown, ServeOptions::default())
    }

    /// Declare the coupler's liveliness token `fsi/<run>/coupler/alive`;
    /// it lives as long as the returned value (and the session).
    pub fn announce_coupler(&self) -> Result<CouplerPresence, BusError> {
        let key = coupler_alive_key(&self.run);
        let token = self
            .session
            .liveliness()
            .declare_token(&key)
            .wait()
            .map_err(|e| BusError::Declare {
                what: format!("liveliness token {key}"),
                message: e.to_string(),
            })?;
        Ok(CouplerPresence { _token: token })
    }

    /// [`Bus::serve`] with options.
    pub fn serve_with(
        &self,
        mut participant: Box<dyn Participant>,
        role: Role,
        shutdown: &AtomicBool,
        options: ServeOptions,
    ) -> Result<ServeEnd, BusError> {
        let coupler = if options.exit_when_coupler_leaves {
            Some(Link::watch_key(self, coupler_alive_key(&self.run))?)
        } else {
            None
        };
        let (tx, rx) = mpsc::channel::<(Verb, Query)>();
        let mut queryables = Vec::with_capacity(Verb::ALL.len());
        for verb in Verb::ALL {
            let key = verb_key(&self.run, role, verb);
            let tx = tx.clone();
            let q = self
                .session
                .declare_queryable(&key)
                .complete(true)
                .callback(move |query| {
                    // The receiver is gone only when serving stopped.
                    let _ = tx.send((verb, query));
                })
                .wait()
                .map_err(|e| BusError::Declare {
                    what: format!("queryable {key}"),
                    message: e.to_string(),
                })?;
            queryables.push(q);
        }
        drop(tx);
        let alive = alive_key(&self.run, role);
        let token = self
            .session
            .liveliness()
            .declare_token(&alive)
            .wait()
            .map_err(|e| BusError::Declare {
                what: format!("liveliness token {alive}"),
                message: e.to_string(),
            })?;
        tracing::info!(run = %self.run, %role, "serving participant");
        let end = loop {
            if shutdown.load(Ordering::SeqCst) {
                break Ok(ServeEnd::Shutdown);
            }
            if coupler.as_ref().is_some_and(Link::lost) {
                tracing::warn!(run = %self.run, %role, "the coupler's liveliness token dropped");
                break Ok(ServeEnd::CouplerLost);
            }
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok((verb, query)) => {
                    let payload = query.payload().map(|p| p.to_bytes());
                    let bytes: &[u8] = payload.as_deref().unwrap_or(&[]);
                    let (reply, finalized) = dispatch(participant.as_mut(), role, verb, bytes);
                    let body = match reply {
                        Ok(body) => body,
                        Err(e) => {
                            tracing::warn!(%role, %verb, error = %e, "error reply");
                            match codec::encode_error(&e) {
                                Ok(b) => b,
                                Err(ce) => {
                                    tracing::error!(%ce, "cannot encode an error reply");
                                    continue;
                                }
                            }
                        }
                    };
                    if let Err(e) = query.reply(query.key_expr().clone(), body).wait() {
                        tracing::warn!(%role, %verb, error = %e, "cannot send the reply");
                    }
                    drop(query);
                    if finalized {
                        break Ok(ServeEnd::Finalized);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    break Err(BusError::Closed {
                        role,
                        run: self.run.clone(),
                    })
                }
            }
        };
        drop(token);
        drop(queryables);
        tracing::info!(run = %self.run, %role, ?end, "stopped serving");
        end
    }
}

/// A Zenoh router inside this process: what `zenohd` does for a run, with
/// no plugins (`coupler router`). Clients (`deploy/zenoh/client.json5`)
/// connect to it; it closes when dropped.
pub struct Router {
    session: Session,
}

impl Router {
    /// Open a router. With `zenoh_config` (e.g. `deploy/zenoh/router.json5`)
    /// the file is the base; without it: multicast scouting off, no
    /// plugins. The mode is always `router`; non-empty `listen` replaces the
    /// file's listen endpoints (one is required without a file).
    pub fn open(
        zenoh_config: Option<&std::path::Path>,
        listen: &[String],
    ) -> Result<Router, BusError> {
        let set = |c: &mut zenoh::Config, key: &str, value: &str| {
            c.insert_json5(key, value)
                .map_err(|e| BusError::Config(format!("{key} = {value}: {e}")))
        };
        let mut c = match zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                BusError::Config(format!("zenoh config file {}: {e}", path.display()))
            })?,
            None => {
                if listen.is_empty() {
                    return Err(BusError::Config(
                        "a router needs a listen endpoint or a zenoh config file".into(),
                    ));
                }
                let mut c = zenoh::Config::default();
                set(&mut c, "scouting/multicast/enabled", "false")?;
                set(&mut c, "plugins_loading/enabled", "false")?;
                c
            }
        };
        set(&mut c, "mode", "\"router\"")?;
        if !listen.is_empty() {
            set(&mut c, "listen/endpoints", &endpoint_list(listen)?)?;
        }
        let session = zenoh::open(c)
            .wait()
            .map_err(|e| BusError::Open(e.to_string()))?;
        Ok(Router { session })
    }

    /// The router's Zenoh id.
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// Close the router: every client loses its connection.
    pub fn close(self) -> Result<(), BusError> {
        self.session
            .close()
            .wait()
            .map_err(|e| BusError::Open(format!("closing the router: {e}")))
    }
}

/// Why [`Bus::serve`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServeEnd {
    /// `finalize` was answered successfully.
    Finalized,
    /// The shutdown flag was set.
    Shutdown,
    /// The coupler's token `fsi/<run>/coupler/alive` was seen and then
    /// dropped (only with [`ServeOptions::exit_when_coupler_leaves`]).
    CouplerLost,
}

/// Options of [`Bus::serve_with`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeOptions {
    /// Stop serving when the coupler's liveliness token, once seen, drops
    /// (so nodes do not outlive a crashed coupler). A coupler that was never
    /// seen does not stop the node.
    pub exit_when_coupler_leaves: bool,
}

/// The coupler's liveliness token; dropping it withdraws the token.
pub struct CouplerPresence {
    _token: zenoh::liveliness::LivelinessToken,
}

/// Open a session as `cfg` says, serve `participant` as `role` until it is
/// finalized or `shutdown` is set, then close the session.
pub fn serve_blocking(
    participant: Box<dyn Participant>,
    role: Role,
    cfg: &BusConfig,
    shutdown: &AtomicBool,
) -> Result<ServeEnd, BusError> {
    serve_blocking_with(participant, role, cfg, shutdown, ServeOptions::default())
}

/// [`serve_blocking`] with options.
pub fn serve_blocking_with(
    participant: Box<dyn Participant>,
    role: Role,
    cfg: &BusConfig,
    shutdown: &AtomicBool,
    options: ServeOptions,
) -> Result<ServeEnd, BusError> {
    let bus = Bus::open(cfg)?;
    let end = bus.serve_with(participant, role, shutdown, options);
    if matches!(end, Ok(ServeEnd::Finalized)) {
        // Let the finalize reply leave before the transport closes.
        std::thread::sleep(Duration::from_millis(100));
    }
    let closed = bus.close();
    let end = end?;
    closed?;
    Ok(end)
}

/// Run one request through the participant. Returns the encoded success
/// body or the error to send, and whether the run is finalized.
fn dispatch(
    p: &mut dyn Participant,
    role: Role,
    verb: Verb,
    bytes: &[u8],
) -> (Result<Vec<u8>, ParticipantError>, bool) {
    let name = verb.as_str();
    let ok = |body: Result<Vec<u8>, codec::CodecError>| {
        body.map_err(|e| ParticipantError::new(ErrorKind::Internal, e.to_string()))
    };
    let run = || -> Result<Vec<u8>, ParticipantError> {
        match verb {
            Verb::Hello => {
                let req: Hello = decode_request(name, bytes)?;
                tracing::info!(%role, from = %req.from, "hello");
                let mut reply = p.hello();
                if !reply
                    .capabilities
                    .iter()
                    .any(|c| c == CHECKPOINT_IN_ADVANCE)
                {
                    reply.capabilities.push(CHECKPOINT_IN_ADVANCE.to_string());
                }
                ok(codec::encode_ok(&reply))
            }
            Verb::Configure => {
                let req: Configure = decode_request(name, bytes)?;
                ok(codec::encode_ok(&p.configure(&req)?))
            }
            Verb::WriteCheckpoint => {
                let _: Empty = decode_request(name, bytes)?;
                p.write_checkpoint()?;
                ok(codec::encode_ok(&Empty::default()))
            }
            Verb::ReadCheckpoint => {
                let _: Empty = decode_request(name, bytes)?;
                p.read_checkpoint()?;
                ok(codec::encode_ok(&Empty::default()))
            }
            Verb::Advance => {
                let req: Advance = decode_request(name, bytes)?;
                ok(codec::encode_ok(&advance_with_checkpoint(p, &req)?))
            }
            Verb::Snapshot => {
                let _: Empty = decode_request(name, bytes)?;
                ok(codec::encode_ok(&p.snapshot()?))
            }
            Verb::SaveState => {
                let _: Empty = decode_request(name, bytes)?;
                let state = p.save_state()?;
                ok(codec::encode_ok(&StateBlob {
                    version: PROTOCOL_VERSION,
                    state,
                }))
            }
            Verb::LoadState => {
                let req: StateBlob = decode_request(name, bytes)?;
                p.load_state(&req.state)?;
                ok(codec::encode_ok(&Empty::default()))
            }
            Verb::Finalize => {
                let _: Empty = decode_request(name, bytes)?;
                ok(codec::encode_ok(&p.finalize()?))
            }
            Verb::Commit => {
                let _: Empty = decode_request(name, bytes)?;
                ok(codec::encode_ok(&p.commit()?))
            }
        }
    };
    match catch_unwind(AssertUnwindSafe(run)) {
        Ok(result) => {
            let finalized = verb == Verb::Finalize && result.is_ok();
            (result, finalized)
        }
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(no message)".to_string());
            (
                Err(ParticipantError::new(
                    ErrorKind::Internal,
                    format!("the {role} participant panicked in {name}: {what}"),
                )),
                false,
            )
        }
    }
}

/// Query timeouts per verb. `advance` should be derived from the scene by
/// the caller (e.g. a generous multiple of the expected wall time of one
/// window).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timeouts {
    /// Waiting for the node's liveliness token in [`Bus::connect`].
    pub connect: Duration,
    pub hello: Duration,
    pub configure: Duration,
    /// `write_checkpoint` and `read_checkpoint`.
    pub checkpoint: Duration,
    pub advance: Duration,
    pub snapshot: Duration,
    /// `save_state` and `load_state`.
    pub state: Duration,
    pub finalize: Duration,
}

impl Default for Timeouts {
    /// connect 30 s, hello 10 s, configure 300 s, checkpoint 30 s,
    /// advance 120 s, snapshot 60 s, state 120 s, finalize 30 s.
    fn default() -> Self {
        Timeouts {
            connect: Duration::from_secs(30),
            hello: Duration::from_secs(10),
            configure: Duration::from_secs(300),
            checkpoint: Duration::from_secs(30),
            advance: Duration::from_secs(120),
            snapshot: Duration::from_secs(60),
            state: Duration::from_secs(120),
            finalize: Duration::from_secs(30),
        }
    }
}

impl Timeouts {
    /// Every timeout set to `d`.
    pub fn uniform(d: Duration) -> Self {
        Timeouts {
            connect: d,
            hello: d,
            configure: d,
            checkpoint: d,
            advance: d,
            snapshot: d,
            state: d,
            finalize: d,
        }
    }

    /// The timeout of a call of `verb`.
    pub fn for_verb(&self, verb: Verb) -> Duration {
        match verb {
            Verb::Hello => self.hello,
            Verb::Configure => self.configure,
            Verb::WriteCheckpoint | Verb::ReadCheckpoint => self.checkpoint,
            Verb::Advance | Verb::Commit => self.advance,
            Verb::Snapshot => self.snapshot,
            Verb::SaveState | Verb::LoadState => self.state,
            Verb::Finalize => self.finalize,
        }
    }
}

#[derive(Default)]
struct LinkState {
    seen: bool,
    lost: bool,
    lost_at: Option<Instant>,
}

/// Liveliness watch of one node.
struct Link {
    state: Arc<(Mutex<LinkState>, Condvar)>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Link {
    fn watch(bus: &Bus, role: Role) -> Result<Link, BusError> {
        Link::watch_key(bus, alive_key(&bus.run, role))
    }

    fn watch_key(bus: &Bus, key: String) -> Result<Link, BusError> {
        let state = Arc::new((Mutex::new(LinkState::default()), Condvar::new()));
        let cb_state = state.clone();
        let subscriber = bus
            .session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .callback(move |sample| {
                let (lock, cv) = &*cb_state;
                if let Ok(mut s) = lock.lock() {
                    match sample.kind() {
                        SampleKind::Put => {
                            if !s.seen {
                                s.seen = true;
                            }
                        }
                        SampleKind::Delete => {
                            if s.seen && !s.lost {
                                s.lost = true;
                                s.lost_at = Some(Instant::now());
                            }
                        }
                    }
                    cv.notify_all();
                }
            })
            .wait()
            .map_err(|e| BusError::Declare {
                what: format!("liveliness subscriber {key}"),
                message: e.to_string(),
            })?;
        Ok(Link {
            state,
            _subscriber: subscriber,
        })
    }

    fn wait_seen(&self, timeout: Duration) -> bool {
        let (lock, cv) = &*self.state;
        let deadline = Instant::now() + timeout;
        let Ok(mut s) = lock.lock() else {
            return false;
        };
        while !s.seen {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            match cv.wait_timeout(s, deadline - now) {
                Ok((g, _)) => s = g,
                Err(_) => return false,
            }
        }
        true
    }

    fn lost(&self) -> bool {
        self.state.0.lock().map(|s| s.lost).unwrap_or(true)
    }

    fn wait_lost(&self, timeout: Duration) -> bool {
        let (lock, cv) = &*self.state;
        let deadline = Instant::now() + timeout;
        let Ok(mut s) = lock.lock() else {
            return true;
        };
        while !s.lost {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            match cv.wait_timeout(s, deadline - now) {
                Ok((g, _)) => s = g,
                Err(_) => return true,
            }
        }
        true
    }
}

/// A participant served elsewhere on the bus, driven through
/// [`Participant`]. Made by [`Bus::connect`], which has already said
/// `hello` (so [`Participant::hello`] returns the cached reply).
///
/// Errors of the calls carry the remote kind, or [`ErrorKind::Timeout`]
/// (no reply in time), or [`ErrorKind::Unavailable`] (node lost or not
/// answering); every message starts with `"<role> node, <verb>: "`. A
/// reply that decodes but that [`check`] refuses (a `configure` mesh of
/// unequal lengths or with NaN, an `advance` or `commit` output field of
/// the wrong size or with NaN/inf) is an error of kind `Protocol` or
/// `Numerical` naming the field. Once the node's liveliness token has
/// dropped this proxy stays failed: reconnect with [`Bus::connect`].
pub struct RemoteParticipant {
    bus: Bus,
    role: Role,
    timeouts: Timeouts,
    keys: [String; 10],
    hello: Option<HelloReply>,
    link: Link,
    /// Interface points of the last `configure` reply: the length the
    /// fields of `advance` and `commit` replies are checked against.
    points: Option<usize>,
}

impl RemoteParticipant {
    /// The role of the remote node.
    pub fn role(&self) -> Role {
        self.role
    }

    /// The run id.
    pub fn run(&self) -> &str {
        &self.bus.run
    }

    /// The reply of the `hello` said at connection.
    pub fn hello_reply(&self) -> Option<&HelloReply> {
        self.hello.as_ref()
    }

    /// Current timeouts.
    pub fn timeouts(&self) -> Timeouts {
        self.timeouts
    }

    /// Replace the timeouts.
    pub fn set_timeouts(&mut self, timeouts: Timeouts) {
        self.timeouts = timeouts;
    }

    /// Set the timeout of `advance` (derive it from the scene).
    pub fn set_advance_timeout(&mut self, timeout: Duration) {
        self.timeouts.advance = timeout;
    }

    /// False once the node's liveliness token has dropped.
    pub fn is_alive(&self) -> bool {
        !self.link.lost()
    }

    fn error(
        &self,
        kind: ErrorKind,
        verb: Verb,
        message: impl std::fmt::Display,
    ) -> ParticipantError {
        ParticipantError::new(kind, format!("{} node, {verb}: {message}", self.role))
    }

    /// A decoded reply that [`check`] refuses: its kind, the message
    /// prefixed with node and verb.
    fn refused(&self, verb: Verb, e: ParticipantError) -> ParticipantError {
        self.error(e.kind, verb, e.message)
    }

    fn lost_error(&self, verb: Verb) -> ParticipantError {
        // A client sees the tokens drop as its router link closes; the link
        // may still be listed for a moment.
        let deadline = Instant::now() + Duration::from_millis(500);
        let mut router_lost = self.bus.router_lost();
        while self.bus.client && !router_lost && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
            router_lost = self.bus.router_lost();
        }
        let router = if router_lost {
            "; this client session has lost its connection to the Zenoh router"
        } else {
            ""
        };
        self.error(
            ErrorKind::Unavailable,
            verb,
            format!(
                "the node is gone (its liveliness token {} dropped{router})",
                alive_key(&self.bus.run, self.role)
            ),
        )
    }

    fn call<Req: Serialize, Rep: DeserializeOwned + crate::Versioned>(
        &self,
        verb: Verb,
        req: &Req,
    ) -> Result<Rep, ParticipantError> {
        if self.link.lost() {
            return Err(self.lost_error(verb));
        }
        let payload = codec::encode(req).map_err(|e| self.error(ErrorKind::Protocol, verb, e))?;
        let timeout = self.timeouts.for_verb(verb);
        let key = &self.keys[verb_index(verb)];
        let replies = self
            .bus
            .session
            .get(key.as_str())
            .payload(payload)
            .congestion_control(CongestionControl::Block)
            .target(QueryTarget::BestMatching)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .wait()
            .map_err(|e| self.error(ErrorKind::Unavailable, verb, format!("query {key}: {e}")))?;
        let start = Instant::now();
        let deadline = start + timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(self.error(
                    ErrorKind::Timeout,
                    verb,
                    format!("no reply within {timeout:?} on {key}"),
                ));
            }
            match replies.recv_timeout((deadline - now).min(POLL)) {
                Ok(Some(reply)) => match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        return codec::decode_reply::<Rep>(verb.as_str(), &bytes).map_err(|e| {
                            ParticipantError::new(
                                e.kind,
                                format!("{} node, {verb}: {}", self.role, e.message),
                            )
                        });
                    }
                    Err(err) => {
                        let text = err
                            .payload()
                            .try_to_string()
                            .map(|s| s.into_owned())
                            .unwrap_or_else(|_| "(binary error payload)".to_string());
                        if text == "Timeout" {
                            return Err(self.error(
                                ErrorKind::Timeout,
                                verb,
                                format!("no reply within {timeout:?} on {key}"),
                            ));
                        }
                        return Err(self.error(
                            ErrorKind::Protocol,
                            verb,
                            format!("zenoh error reply on {key}: {text}"),
                        ));
                    }
                },
                Ok(None) => {
                    if self.link.lost() {
                        return Err(self.lost_error(verb));
                    }
                }
                Err(_) => {
                    // The query ended without a reply: the node vanished or
                    // nothing serves this key. Give liveliness a moment to
                    // tell which.
                    if self.link.wait_lost(Duration::from_millis(500)) {
                        return Err(self.lost_error(verb));
                    }
                    if Instant::now() >= deadline {
                        return Err(self.error(
                            ErrorKind::Timeout,
                            verb,
                            format!("no reply within {timeout:?} on {key}"),
                        ));
                    }
                    return Err(self.error(
                        ErrorKind::Unavailable,
                        verb,
                        format!(
                            "nothing answered on {key} (is the node serving run {:?}?)",
                            self.bus.run
                        ),
                    ));
                }
            }
        }
    }

    fn empty<Rep: DeserializeOwned + crate::Versioned>(
        &self,
        verb: Verb,
    ) -> Result<Rep, ParticipantError> {
        self.call(verb, &Empty::default())
    }
}

fn verb_index(verb: Verb) -> usize {
    Verb::ALL.iter().position(|v| *v == verb).unwrap_or(0)
}

impl Participant for RemoteParticipant {
    /// The reply cached at connection (no call on the bus).
    fn hello(&mut self) -> HelloReply {
        self.hello.clone().unwrap_or(HelloReply {
            version: PROTOCOL_VERSION,
            role: self.role,
            name: "(not connected)".to_string(),
            capabilities: Vec::new(),
        })
    }

    /// The reply is checked ([`check::configure_reply`]); its mesh sets the
    /// length of the fields of later `advance` replies.
    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        self.points = None;
        let reply: ConfigureReply = self.call(Verb::Configure, req)?;
        check::configure_reply(&reply).map_err(|e| self.refused(Verb::Configure, e))?;
        self.points = Some(reply.mesh.len());
        Ok(reply)
    }

    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.empty::<Empty>(Verb::WriteCheckpoint).map(|_| ())
    }

    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.empty::<Empty>(Verb::ReadCheckpoint).map(|_| ())
    }

    /// The reply's exchanged fields are checked ([`check::advance_reply`]).
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        let reply: AdvanceReply = self.call(Verb::Advance, req)?;
        check::advance_reply(self.role, &reply, self.points)
            .map_err(|e| self.refused(Verb::Advance, e))?;
        Ok(reply)
    }

    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        self.empty(Verb::Snapshot)
    }

    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        self.empty::<StateBlob>(Verb::SaveState).map(|b| b.state)
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), ParticipantError> {
        self.call::<_, Empty>(
            Verb::LoadState,
            &StateBlob {
                version: PROTOCOL_VERSION,
                state: bytes.to_vec(),
            },
        )
        .map(|_| ())
    }

    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        self.empty(Verb::Finalize)
    }

    fn commit(&mut self) -> Result<AdvanceReply, ParticipantError> {
        let reply: AdvanceReply = self.empty(Verb::Commit)?;
        check::advance_reply(self.role, &reply, self.points)
            .map_err(|e| self.refused(Verb::Commit, e))?;
        Ok(reply)
    }
}

//! The secured multi-machine layout on loopback: a router session opened
//! from `deploy/zenoh/router-tls.json5` (TLS only, mutual authentication,
//! access control by certificate common name) and clients opened from
//! `deploy/zenoh/client-tls-{coupler,fluid,structure}.json5`, with
//! certificates made at run time by `deploy/zenoh/make-certs.sh` (needs the
//! `openssl` command line tool). Nothing secret is committed: the
//! certificates live in a temporary directory removed at the end.
//!
//! Shown: the run's participants (certificates of the run's CA with the
//! common names of the ACL) join and a full call goes through the router;
//! a client without a certificate, with a certificate of another CA (same
//! common name), or over plain TCP cannot join; a client with a valid
//! certificate but another common name, or a participant acting outside
//! its role, joins but can neither serve a role nor reach a participant
//! (the served participants never see its queries).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::bus::{Bus, BusConfig, BusError, BusMode, ServeEnd, Timeouts};
use proto::codec;
use proto::keys::{verb_key, Verb};
use proto::{
    field, Advance, AdvanceReply, Configure, ConfigureReply, FinalizeReply, Hello, HelloReply,
    InterfaceMesh, Participant, ParticipantError, Role, Snapshot, PROTOCOL_VERSION,
};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Log to the test's captured output when `RUST_LOG` is set (shown only
/// for a failing test), e.g. `RUST_LOG=zenoh_transport=debug`.
fn init_logging() {
    if std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_test_writer()
            .try_init();
    }
}

/// Run the `#[ignore]`d test `name` (a whole scenario: its own
/// certificates, router and clients) in a fresh process of this test
/// binary, and once more if, and only if, it failed because a certified
/// participant's link through the TLS router dropped ("the node is gone").
/// That happens about once in 100 runs under load on loopback with zenoh
/// 1.10.2 (measured: 5 failing runs of about 350, three copies of this file
/// in parallel on 2 cores, some with another 2-thread job running; and once
/// in CI); the cause is not found (no certificate expiry or lease timeout
/// is logged). A retry inside the same
/// process failed again once, hence a new process. Every other failure,
/// every security assertion and a second link loss fail the test.
fn run_isolated(name: &str) {
    let exe = std::env::current_exe().expect("the test binary's path");
    for attempt in 1..=2 {
        let out = Command::new(&exe)
            .args([
                "--exact",
                name,
                "--ignored",
                "--nocapture",
                "--test-threads",
                "1",
            ])
            .output()
            .expect("running the test binary");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        if out.status.success() && text.contains("1 passed") {
            eprint!("{text}");
            return;
        }
        if attempt == 1 && text.contains("the node is gone") {
            eprintln!("{name}: a TLS link dropped, running it once more in a new process:\n{text}");
            continue;
        }
        panic!("{name} failed (attempt {attempt}, {}):\n{text}", out.status);
    }
}

/// The run id `router-tls.json5` is written for.
const RUN: &str = "demo";

/// A participant of `role` that counts the calls it receives; `advance`
/// returns `dt * force` as the displacement of its single point.
struct Counting {
    role: Role,
    name: String,
    calls: Arc<AtomicUsize>,
}

impl Counting {
    fn new(role: Role, name: &str) -> (Self, Arc<AtomicUsize>) {
        let calls = Arc::new(AtomicUsize::new(0));
        (
            Counting {
                role,
                name: name.to_string(),
                calls: calls.clone(),
            },
            calls,
        )
    }

    fn count(&self) {
        self.calls.fetch_add(1, Ordering::SeqCst);
    }
}

impl Participant for Counting {
    fn hello(&mut self) -> HelloReply {
        self.count();
        HelloReply {
            version: PROTOCOL_VERSION,
            role: self.role,
            name: self.name.clone(),
            capabilities: Vec::new(),
        }
    }

    fn configure(&mut self, _req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        self.count();
        Ok(ConfigureReply {
            sensors: Vec::new(),
            version: PROTOCOL_VERSION,
            mesh: InterfaceMesh {
                points: vec![[0.0; 3]],
                normals: vec![[0.0, 0.0, 1.0]],
                areas: vec![1.0],
                parts: Vec::new(),
                ..Default::default()
            },
            probes: Vec::new(),
            dt_max: f64::INFINITY,
        })
    }

    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.count();
        Ok(())
    }

    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.count();
        Ok(())
    }

    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        self.count();
        let f = field(&req.fields, "force")
            .ok_or_else(|| ParticipantError::config("advance: no `force` field"))?;
        Ok(AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields: vec![proto::Field::new(
                "displacement",
                3,
                f.values.iter().map(|v| v * req.dt).collect(),
            )],
            dt_next: f64::INFINITY,
            probes: Vec::new(),
            substeps: 1,
            stats: Vec::new(),
        })
    }

    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        self.count();
        Err(ParticipantError::state("no snapshot here"))
    }

    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        self.count();
        Ok(Vec::new())
    }

    fn load_state(&mut self, _bytes: &[u8]) -> Result<(), ParticipantError> {
        self.count();
        Ok(())
    }

    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        self.count();
        Ok(FinalizeReply {
            version: PROTOCOL_VERSION,
            summary: Vec::new(),
        })
    }
}

/// A temporary directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> TempDir {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        let p = std::env::temp_dir().join(format!("proto-tls-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).expect("temp dir");
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn deploy(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/zenoh")
        .join(name)
}

/// Run `deploy/zenoh/make-certs.sh --out dir ...`.
fn make_certs(dir: &Path, extra: &[&str]) {
    let out = Command::new("bash")
        .arg(deploy("make-certs.sh"))
        .arg("--out")
        .arg(dir)
        .args(["--run", RUN, "--router", "127.0.0.1", "--days", "2"])
        .args(extra)
        .output()
        .expect("running bash deploy/zenoh/make-certs.sh");
    assert!(
        out.status.success(),
        "make-certs.sh failed (is openssl installed?): {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Copy the deploy config `name` into `dir` with the text replacements
/// `subs` (each must occur), and return the copy's path.
fn patched(name: &str, dir: &Path, tag: &str, subs: &[(String, String)]) -> PathBuf {
    let mut text = std::fs::read_to_string(deploy(name)).expect("reading a deploy config");
    for (from, to) in subs {
        assert!(text.contains(from.as_str()), "{name} has no {from:?}");
        text = text.replace(from.as_str(), to);
    }
    let path = dir.join(format!("{tag}-{name}"));
    std::fs::write(&path, text).expect("writing a config");
    path
}

/// The replacements that point a deploy config at the certificates in
/// `certs`, and make a client give up after `connect_ms` instead of
/// retrying forever (so a refused client fails the open instead of hanging).
fn cert_subs(certs: &Path, connect_ms: Option<u64>) -> Vec<(String, String)> {
    let mut subs = vec![(
        "deploy/zenoh/certs/".to_string(),
        format!("{}/", certs.display()),
    )];
    if let Some(ms) = connect_ms {
        subs.push(("timeout_ms: -1".into(), format!("timeout_ms: {ms}")));
        subs.push((
            "exit_on_failure: false".into(),
            "exit_on_failure: true".into(),
        ));
    }
    subs
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Open a client session from `config` connecting to `endpoint`.
fn open_client(config: &Path, endpoint: &str) -> Result<Bus, BusError> {
    Bus::open(
        &BusConfig::new(RUN)
            .with_zenoh_config(config)
            .connect_to(endpoint),
    )
}

/// Serve `p` as `role` on `bus` in a thread until `stop` is set.
fn serve(
    bus: &Bus,
    p: Counting,
    role: Role,
    stop: &Arc<AtomicBool>,
) -> JoinHandle<Result<ServeEnd, BusError>> {
    let (b, s) = (bus.clone(), stop.clone());
    std::thread::spawn(move || b.serve(Box::new(p), role, &s))
}

/// Send one raw query and return how many successful replies came back
/// within `timeout`.
fn ok_replies(bus: &Bus, key: &str, payload: Vec<u8>, timeout: Duration) -> usize {
    let replies = bus
        .session()
        .get(key)
        .payload(payload)
        .congestion_control(CongestionControl::Block)
        .timeout(timeout)
        .wait()
        .expect("declaring a get");
    let mut n = 0;
    while let Ok(reply) = replies.recv() {
        if reply.result().is_ok() {
            n += 1;
        }
    }
    n
}

fn hello_bytes() -> Vec<u8> {
    codec::encode(&Hello {
        version: PROTOCOL_VERSION,
        from: "tls test".into(),
    })
    .expect("encode hello")
}

fn advance_bytes() -> Vec<u8> {
    codec::encode(&Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window: 0,
        iteration: 0,
        t: 0.0,
        dt: 0.5,
        fields: vec![proto::Field::new("force", 3, vec![9.0; 3])],
    })
    .expect("encode advance")
}

/// Both tests use run id `demo` (the router's ACL names it): run them one at
/// a time, or one test's node leaving is seen as the other's node dying.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn only_the_runs_certified_participants_join_and_talk_through_the_tls_router() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    run_isolated("scenario_certified_participants");
}

#[test]
#[ignore = "run in its own process by only_the_runs_certified_participants_join_and_talk_through_the_tls_router"]
fn scenario_certified_participants() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    init_logging();
    let start = Instant::now();
    let tmp = TempDir::new();
    let certs = tmp.0.join("certs");
    let other = tmp.0.join("other-ca");
    // The run's CA, plus a valid certificate with a common name the ACL
    // does not know. Another CA issuing the very same common names.
    make_certs(&certs, &["--client", "intruder.demo"]);
    make_certs(&other, &[]);

    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let router_cfg = patched("router-tls.json5", &tmp.0, "run", &cert_subs(&certs, None));
    let router = Bus::open(
        &BusConfig::new(RUN)
            .with_zenoh_config(&router_cfg)
            .listen_on(endpoint.clone()),
    )
    .expect("the router session opens from router-tls.json5");

    let refusals = try_refused_clients(&tmp.0, &certs, &other, &endpoint, port);
    let c = join_clients(&tmp.0, &certs, &endpoint);
    fakes_cannot_serve_the_structure(&c);
    let _ = c.fluid_as_structure.close();
    let served = serve_the_real_nodes(&c);
    injected_queries_do_not_reach_the_nodes(&c, &served);
    the_coupler_calls_both_nodes(&c.coupler, served);
    // Step 4: the clients without a valid certificate were refused.
    refusals.assert_refused();

    for b in [c.intruder, c.fluid, c.structure, c.coupler, router] {
        let _ = b.close();
    }
    eprintln!("tls test took {:?}", start.elapsed());
}

/// The outcome of a client's attempt to open a session (and close it).
type Attempt = Result<Result<(), BusError>, BusError>;

/// Clients that must not join, trying in threads.
struct Refusals {
    tls: Vec<JoinHandle<(&'static str, Attempt)>>,
    plain: JoinHandle<Attempt>,
}

impl Refusals {
    /// Every refused client's open failed.
    fn assert_refused(self) {
        for r in self.tls {
            let (what, result) = r.join().expect("refused-client thread");
            eprintln!("refused, {what}: {:?}", result.as_ref().err());
            assert!(
                result.is_err(),
                "a client with {what} joined the TLS router"
            );
        }
        assert!(
            self.plain.join().expect("plain-tcp thread").is_err(),
            "a plain TCP client joined the TLS router"
        );
    }
}

/// Starts, in parallel, the clients that must not join (each gives up after
/// 2 s of refused attempts): one without a client certificate, one with the
/// other CA's certificate of the same common name, and one over plain TCP
/// to the router's `port`.
fn try_refused_clients(
    dir: &Path,
    certs: &Path,
    other: &Path,
    endpoint: &str,
    port: u16,
) -> Refusals {
    let refused: Vec<(&str, PathBuf)> = vec![
        (
            "no client certificate",
            patched(
                "client-tls-fluid.json5",
                dir,
                "nocert",
                &[
                    cert_subs(certs, Some(2000)),
                    vec![("enable_mtls: true".into(), "enable_mtls: false".into())],
                ]
                .concat(),
            ),
        ),
        (
            "a certificate of another CA (same common name fluid.demo)",
            patched(
                "client-tls-fluid.json5",
                dir,
                "otherca",
                &[
                    // trusts the run's CA (so the router is accepted) but
                    // presents the other CA's fluid certificate
                    vec![(
                        "deploy/zenoh/certs/ca.crt".to_string(),
                        format!("{}/ca.crt", certs.display()),
                    )],
                    cert_subs(other, Some(2000)),
                ]
                .concat(),
            ),
        ),
    ];
    let tls = refused
        .into_iter()
        .map(|(what, cfg)| {
            let ep = endpoint.to_string();
            std::thread::spawn(move || (what, open_client(&cfg, &ep).map(|b| b.close())))
        })
        .collect();
    let plain_ep = format!("tcp/127.0.0.1:{port}");
    let plain = std::thread::spawn(move || {
        Bus::open(
            &BusConfig::new(RUN)
                .with_mode(BusMode::Client)
                .connect_to(plain_ep),
        )
        .map(|b| b.close())
    });
    Refusals { tls, plain }
}

/// The clients that join: the run's participants, each with its own
/// certificate, an intruder and the fluid certificate used a second time.
struct Clients {
    coupler: Bus,
    fluid: Bus,
    structure: Bus,
    /// A valid certificate of the run's CA with a common name the ACL does
    /// not list: TLS lets it in, the ACL gives it nothing.
    intruder: Bus,
    /// The fluid node's certificate used a second time, to act as structure.
    fluid_as_structure: Bus,
}

/// Opens the [`Clients`] through the router at `endpoint`, with the
/// certificates in `certs` and configs written to `dir`.
fn join_clients(dir: &Path, certs: &Path, endpoint: &str) -> Clients {
    let client_cfg = |role: &str, tag: &str| {
        patched(
            &format!("client-tls-{role}.json5"),
            dir,
            tag,
            &cert_subs(certs, Some(10_000)),
        )
    };
    let coupler = open_client(&client_cfg("coupler", "run"), endpoint).expect("the coupler joins");
    let fluid = open_client(&client_cfg("fluid", "run"), endpoint).expect("the fluid node joins");
    let structure =
        open_client(&client_cfg("structure", "run"), endpoint).expect("the structure node joins");
    let intruder_cfg = patched(
        "client-tls-fluid.json5",
        dir,
        "intruder",
        &[(
            "deploy/zenoh/certs/fluid.".to_string(),
            format!("{}/intruder.demo.", certs.display()),
        )]
        .into_iter()
        .chain(cert_subs(certs, Some(10_000)))
        .collect::<Vec<_>>(),
    );
    let intruder = open_client(&intruder_cfg, endpoint)
        .expect("a valid certificate with an unlisted name still opens a TLS link");
    let fluid_as_structure =
        open_client(&client_cfg("fluid", "again"), endpoint).expect("a second fluid session joins");
    Clients {
        coupler,
        fluid,
        structure,
        intruder,
        fluid_as_structure,
    }
}

/// Step 1: nobody but the structure certificate can serve the structure
/// role; the intruder and the fluid node try, the coupler sees neither.
fn fakes_cannot_serve_the_structure(c: &Clients) {
    let stop_fakes = Arc::new(AtomicBool::new(false));
    let (fake1, fake1_calls) = Counting::new(Role::Structure, "intruder");
    let (fake2, fake2_calls) = Counting::new(Role::Structure, "fluid posing as structure");
    let fakes = [
        serve(&c.intruder, fake1, Role::Structure, &stop_fakes),
        serve(&c.fluid_as_structure, fake2, Role::Structure, &stop_fakes),
    ];
    let seen = c
        .coupler
        .wait_for(Role::Structure, Duration::from_millis(1500));
    assert!(
        matches!(seen, Err(BusError::NotFound { .. })),
        "a structure token from a non-structure certificate reached the coupler: {seen:?}"
    );
    let key = verb_key(RUN, Role::Structure, Verb::Hello);
    assert_eq!(
        ok_replies(&c.coupler, &key, hello_bytes(), Duration::from_millis(800)),
        0,
        "a fake structure queryable answered the coupler"
    );
    assert_eq!(fake1_calls.load(Ordering::SeqCst), 0);
    assert_eq!(fake2_calls.load(Ordering::SeqCst), 0);
    stop_fakes.store(true, Ordering::SeqCst);
    for f in fakes {
        assert_eq!(
            f.join().expect("fake thread").expect("serve"),
            ServeEnd::Shutdown
        );
    }
}

/// The certified fluid and structure nodes serving in threads, with their
/// call counters.
struct Served {
    servers: [JoinHandle<Result<ServeEnd, BusError>>; 2],
    fluid_calls: Arc<AtomicUsize>,
    structure_calls: Arc<AtomicUsize>,
}

/// The real nodes serve until the coupler sees both tokens.
fn serve_the_real_nodes(c: &Clients) -> Served {
    let stop = Arc::new(AtomicBool::new(false));
    let (fp, fluid_calls) = Counting::new(Role::Fluid, "fluid (certified)");
    let (sp, structure_calls) = Counting::new(Role::Structure, "structure (certified)");
    let servers = [
        serve(&c.fluid, fp, Role::Fluid, &stop),
        serve(&c.structure, sp, Role::Structure, &stop),
    ];
    c.coupler
        .wait_for(Role::Fluid, Duration::from_secs(5))
        .expect("the fluid node's token reaches the coupler");
    c.coupler
        .wait_for(Role::Structure, Duration::from_secs(5))
        .expect("the structure node's token reaches the coupler");
    Served {
        servers,
        fluid_calls,
        structure_calls,
    }
}

/// Step 2: queries from the intruder, and from the fluid node on the
/// structure's keys, never reach the serving nodes; the intruder cannot
/// watch the run either.
fn injected_queries_do_not_reach_the_nodes(c: &Clients, served: &Served) {
    let wait = Duration::from_millis(800);
    let injections = [
        (&c.intruder, Role::Fluid, Verb::Hello, hello_bytes()),
        (&c.intruder, Role::Structure, Verb::Advance, advance_bytes()),
        (&c.fluid, Role::Structure, Verb::Advance, advance_bytes()),
    ];
    for (who, role, verb, body) in injections {
        let key = verb_key(RUN, role, verb);
        assert_eq!(
            ok_replies(who, &key, body, wait),
            0,
            "{key} answered a query it must not see"
        );
    }
    assert_eq!(
        served.fluid_calls.load(Ordering::SeqCst),
        0,
        "the fluid node saw an injected query"
    );
    assert_eq!(
        served.structure_calls.load(Ordering::SeqCst),
        0,
        "the structure node saw an injected query"
    );
    assert!(
        !c.intruder.is_alive(Role::Fluid).expect("liveliness query"),
        "the intruder saw the fluid node's token"
    );
}

/// Step 3: the coupler calls both nodes through the router (hello,
/// configure, an advance of the structure, finalize) and both servers end
/// finalized.
fn the_coupler_calls_both_nodes(coupler: &Bus, served: Served) {
    let timeouts = Timeouts::uniform(Duration::from_secs(5));
    let mut f = coupler
        .connect(Role::Fluid, timeouts)
        .expect("connect fluid");
    let mut s = coupler
        .connect(Role::Structure, timeouts)
        .expect("connect structure");
    assert_eq!(f.hello().name, "fluid (certified)");
    assert_eq!(s.hello().name, "structure (certified)");
    let configure = Configure {
        version: PROTOCOL_VERSION,
        scene: String::new(),
        threads: 1,
    };
    s.configure(&configure).expect("configure structure");
    let reply = s
        .advance(&Advance {
            defer: false,
            checkpoint: None,
            version: PROTOCOL_VERSION,
            window: 0,
            iteration: 0,
            t: 0.0,
            dt: 0.5,
            fields: vec![proto::Field::new("force", 3, vec![2.0, -4.0, 6.0])],
        })
        .expect("advance structure");
    assert_eq!(reply.fields[0].values, vec![1.0, -2.0, 3.0]);
    f.configure(&configure).expect("configure fluid");
    assert_eq!(served.structure_calls.load(Ordering::SeqCst), 3); // hello, configure, advance
    assert_eq!(served.fluid_calls.load(Ordering::SeqCst), 2); // hello, configure
    f.finalize().expect("finalize fluid");
    s.finalize().expect("finalize structure");
    for srv in served.servers {
        assert_eq!(
            srv.join().expect("server thread").expect("serve"),
            ServeEnd::Finalized
        );
    }
}

/// The Python structure node (`deploy/external/structure_node.py`, needs
/// python3 with deploy/requirements.txt) as a TLS client with the structure
/// certificate: the coupler calls it through the TLS router, and with
/// `--exit-with-coupler` it sees the coupler's token (allowed to it by the
/// ACL) and stops by itself when the token drops.
#[test]
fn the_python_structure_node_works_through_the_tls_router() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    run_isolated("scenario_python_structure_node");
}

#[test]
#[ignore = "run in its own process by the_python_structure_node_works_through_the_tls_router"]
fn scenario_python_structure_node() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    init_logging();
    let py = Command::new("python3")
        .args(["-c", "import zenoh, msgpack, numpy"])
        .output()
        .expect("python3 must be installed to run this test");
    assert!(
        py.status.success(),
        "python3 lacks the node's packages: pip install -r deploy/requirements.txt\n{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let tmp = TempDir::new();
    let certs = tmp.0.join("certs");
    make_certs(&certs, &[]);
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let router_cfg = patched("router-tls.json5", &tmp.0, "py", &cert_subs(&certs, None));
    let router = Bus::open(
        &BusConfig::new(RUN)
            .with_zenoh_config(&router_cfg)
            .listen_on(endpoint.clone()),
    )
    .expect("router session");
    let coupler_cfg = patched(
        "client-tls-coupler.json5",
        &tmp.0,
        "py",
        &cert_subs(&certs, Some(10_000)),
    );
    let coupler = open_client(&coupler_cfg, &endpoint).expect("the coupler joins");
    let presence = coupler.announce_coupler().expect("coupler token");
    let node_cfg = patched(
        "client-tls-structure.json5",
        &tmp.0,
        "py",
        &cert_subs(&certs, Some(10_000)),
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/external/structure_node.py");
    let mut child = Command::new("python3")
        .arg(script)
        .args(["--run", RUN, "--exit-with-coupler", "--connect", &endpoint])
        .arg("--zenoh-config")
        .arg(&node_cfg)
        .stdin(Stdio::null())
        .spawn()
        .expect("start structure_node.py");
    let timeouts = Timeouts {
        connect: Duration::from_secs(30),
        ..Timeouts::uniform(Duration::from_secs(20))
    };
    let result = (|| -> Result<(), String> {
        let mut s = coupler
            .connect(Role::Structure, timeouts)
            .map_err(|e| format!("connect: {e}"))?;
        if !s.hello().name.contains("structure_node.py") {
            return Err(format!("hello from {}", s.hello().name));
        }
        // a simply supported beam of 4 elements: 5 interface nodes
        let scene = "[run]\nname = \"b\"\nend_time = 1.0\noutput_interval = 0.1\n\n[structure]\n\
                     kind = \"beam\"\norigin = [0.0, 0.0, 0.0]\naxis_u = [1.0, 0.0, 0.0]\nsize = [1.0]\n\
                     elements = [4]\nthickness = 0.01\ndensity = 7800.0\nyoungs_modulus = 2e11\n\
                     width = 0.1\ndt = 1e-3\n[structure.edges]\nu_min = \"simply_supported\"\n\
                     u_max = \"simply_supported\"\n";
        let cfg = s
            .configure(&Configure {
                version: PROTOCOL_VERSION,
                scene: scene.to_string(),
                threads: 1,
            })
            .map_err(|e| format!("configure: {e}"))?;
        if cfg.mesh.len() != 5 {
            return Err(format!("{} interface nodes, expected 5", cfg.mesh.len()));
        }
        let mut force = vec![0.0; 15];
        force[3 * 2 + 1] = 10.0;
        let r = s
            .advance(&Advance {
                defer: false,
                checkpoint: None,
                version: PROTOCOL_VERSION,
                window: 0,
                iteration: 0,
                t: 0.0,
                dt: 1e-3,
                fields: vec![proto::Field::new("force", 3, force)],
            })
            .map_err(|e| format!("advance: {e}"))?;
        let d = field(&r.fields, "displacement").ok_or("no displacement field")?;
        // pushed along +y at mid-span: it moves that way
        if !(d.values.len() == 15 && d.values[3 * 2 + 1] > 0.0) {
            return Err(format!("displacement {:?}", d.values));
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = child.kill();
        let _ = child.wait();
        panic!("the Python node through the TLS router: {e}");
    }
    // The node watches fsi/demo/coupler/alive: when the token drops, it stops.
    drop(presence);
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(50)),
            _ => break None,
        }
    };
    if status.is_none() {
        let _ = child.kill();
        let _ = child.wait();
    }
    assert!(
        status.is_some_and(|s| s.success()),
        "the Python node did not stop by itself within 10 s after the coupler's token dropped: {status:?}"
    );
    let _ = coupler.close();
    let _ = router.close();
}

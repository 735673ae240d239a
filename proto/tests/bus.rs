//! The Zenoh glue over loopback: a toy participant served in one session,
//! driven by `RemoteParticipant` in another.

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::bus::{Bus, BusConfig, BusError, ServeEnd, Timeouts};
use proto::codec;
use proto::{
    field, Advance, AdvanceReply, Configure, ConfigureReply, Empty, ErrorKind, FinalizeReply,
    Hello, HelloReply, InterfaceMesh, Participant, ParticipantError, Role, Snapshot,
    PROTOCOL_VERSION,
};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// A participant with a state `x` per point: `advance` adds `dt * force`
/// to it and returns it as the `displacement`.
struct Toy {
    name: String,
    hello_version: u32,
    n: usize,
    x: Vec<f64>,
    saved: Option<Vec<f64>>,
    t: f64,
    configured: bool,
}

impl Toy {
    fn new(name: &str) -> Self {
        Toy {
            name: name.to_string(),
            hello_version: PROTOCOL_VERSION,
            n: 0,
            x: Vec::new(),
            saved: None,
            t: 0.0,
            configured: false,
        }
    }
}

impl Participant for Toy {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: self.hello_version,
            role: Role::Structure,
            name: self.name.clone(),
            capabilities: vec!["checkpoint".into(), "save_state".into()],
        }
    }

    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError> {
        let n: usize = req
            .scene
            .trim()
            .strip_prefix("points = ")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| ParticipantError::config("scene: expected `points = N`"))?;
        self.n = n;
        self.x = vec![0.0; 3 * n];
        self.configured = true;
        Ok(ConfigureReply {
            sensors: Vec::new(),
            version: PROTOCOL_VERSION,
            mesh: InterfaceMesh {
                points: (0..n).map(|i| [i as f64, 0.0, 0.0]).collect(),
                normals: vec![[0.0, 0.0, 1.0]; n],
                areas: vec![0.5; n],
                parts: Vec::new(),
                ..Default::default()
            },
            probes: vec!["x0".into()],
            dt_max: f64::INFINITY,
        })
    }

    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.saved = Some(self.x.clone());
        Ok(())
    }

    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        self.x = self
            .saved
            .clone()
            .ok_or_else(|| ParticipantError::state("read_checkpoint without write_checkpoint"))?;
        Ok(())
    }

    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        if req.window == HANG_WINDOW {
            // a node that is alive but does not reply in time
            std::thread::sleep(Duration::from_secs(3));
        }
        if !self.configured {
            return Err(ParticipantError::state("advance before configure"));
        }
        let f = field(&req.fields, "force")
            .ok_or_else(|| ParticipantError::config("advance: no `force` field"))?;
        if f.values.len() != self.x.len() {
            return Err(ParticipantError::config(format!(
                "force has {} values, expected {}",
                f.values.len(),
                self.x.len()
            )));
        }
        for (x, f) in self.x.iter_mut().zip(&f.values) {
            *x += req.dt * f;
        }
        self.t = req.t + req.dt;
        Ok(AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields: vec![proto::Field::new("displacement", 3, self.x.clone())],
            dt_next: 0.1,
            probes: vec![self.x.first().copied().unwrap_or(0.0)],
            substeps: 1,
            stats: vec![("n".into(), self.n as f64)],
        })
    }

    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        Ok(Snapshot {
            version: PROTOCOL_VERSION,
            t: self.t,
            points: (0..self.n).map(|i| [i as f64, 0.0, 0.0]).collect(),
            quads: vec![],
            scalars: vec![proto::Field::new("x", 3, self.x.clone())],
        })
    }

    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        Ok(self.x.iter().flat_map(|v| v.to_le_bytes()).collect())
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), ParticipantError> {
        if bytes.len() != 8 * self.x.len() {
            return Err(ParticipantError::state("state of the wrong size"));
        }
        for (x, c) in self.x.iter_mut().zip(bytes.chunks_exact(8)) {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            *x = f64::from_le_bytes(b);
        }
        Ok(())
    }

    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        Ok(FinalizeReply {
            version: PROTOCOL_VERSION,
            summary: vec![("t_end".into(), self.t)],
        })
    }
}

/// `advance` of this window sleeps 3 s.
const HANG_WINDOW: u64 = 99;

fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("local addr").port()
}

/// A served toy: its bus (closing it kills the node), shutdown flag and
/// the serving thread.
struct Server {
    bus: Bus,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<ServeEnd, BusError>>>,
}

impl Server {
    fn start(run: &str, port: u16, toy: Toy) -> Server {
        let cfg = BusConfig::new(run).listen_on(format!("tcp/127.0.0.1:{port}"));
        let bus = Bus::open(&cfg).expect("open server session");
        let stop = Arc::new(AtomicBool::new(false));
        let (b, s) = (bus.clone(), stop.clone());
        let thread = std::thread::spawn(move || b.serve(Box::new(toy), Role::Structure, &s));
        Server {
            bus,
            stop,
            thread: Some(thread),
        }
    }

    fn join(mut self) -> Result<ServeEnd, BusError> {
        let t = self.thread.take().expect("joined once");
        t.join().expect("server thread panicked")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = self.bus.close();
    }
}

fn client(run: &str, port: u16) -> Bus {
    Bus::open(&BusConfig::new(run).connect_to(format!("tcp/127.0.0.1:{port}")))
        .expect("open client session")
}

fn quick() -> Timeouts {
    Timeouts {
        connect: Duration::from_secs(10),
        ..Timeouts::uniform(Duration::from_secs(10))
    }
}

fn advance(window: u64, iteration: u32, t: f64, force: Vec<f64>) -> Advance {
    Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window,
        iteration,
        t,
        dt: 0.5,
        fields: vec![proto::Field::new("force", 3, force)],
    }
}

#[test]
fn full_call_sequence() {
    let port = free_port();
    let server = Server::start("seq", port, Toy::new("toy-a"));
    let bus = client("seq", port);
    let mut remote = bus.connect(Role::Structure, quick()).expect("connect");
    assert_eq!(remote.hello().name, "toy-a");
    assert_eq!(remote.hello().version, PROTOCOL_VERSION);

    let err = remote.advance(&advance(0, 0, 0.0, vec![])).unwrap_err();
    assert_eq!(err.kind, ErrorKind::State);
    assert!(
        err.message.starts_with("structure node, advance: "),
        "{}",
        err.message
    );

    let cfg = remote
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: "points = 2".into(),
            threads: 1,
        })
        .expect("configure");
    assert_eq!(cfg.mesh.len(), 2);
    assert_eq!(cfg.mesh.areas, vec![0.5, 0.5]);
    assert!(cfg.dt_max.is_infinite());

    // window 0, two iterations with a restore in between
    remote.write_checkpoint().expect("write_checkpoint");
    let r = remote
        .advance(&advance(0, 0, 0.0, vec![2.0; 6]))
        .expect("advance");
    assert_eq!(
        field(&r.fields, "displacement").map(|f| f.values.clone()),
        Some(vec![1.0; 6])
    );
    remote.read_checkpoint().expect("read_checkpoint");
    let r = remote
        .advance(&advance(0, 1, 0.0, vec![4.0; 6]))
        .expect("advance");
    assert_eq!(r.probes, vec![2.0]);
    assert_eq!(r.stats, vec![("n".to_string(), 2.0)]);

    let state = remote.save_state().expect("save_state");
    assert_eq!(state.len(), 48);
    remote.write_checkpoint().expect("write_checkpoint");
    remote
        .advance(&advance(1, 0, 0.5, vec![2.0; 6]))
        .expect("advance");
    remote.load_state(&state).expect("load_state");
    let snap = remote.snapshot().expect("snapshot");
    assert_eq!(snap.scalars[0].values, vec![2.0; 6]);
    assert_eq!(snap.t, 1.0);

    let err = remote.load_state(&[1, 2, 3]).unwrap_err();
    assert_eq!(err.kind, ErrorKind::State);

    let fin = remote.finalize().expect("finalize");
    assert_eq!(fin.summary, vec![("t_end".to_string(), 1.0)]);
    assert_eq!(server.join().expect("serve"), ServeEnd::Finalized);
}

/// The checkpoint calls carried by `advance` (`Advance::checkpoint`) do
/// what the separate calls do: the served node lists the capability, a
/// carried `write` keeps the window's start, a carried `read` restores it
/// (the repeat gives the same state as a fresh pass from the start), and a
/// carried `read` with nothing written is a `state` error naming the call.
#[test]
fn checkpoints_carried_by_advance_act_as_the_separate_calls() {
    let port = free_port();
    let server = Server::start("carry", port, Toy::new("toy-c"));
    let bus = client("carry", port);
    let mut remote = bus.connect(Role::Structure, quick()).expect("connect");
    let caps = remote.hello().capabilities;
    assert!(
        caps.iter().any(|c| c == proto::CHECKPOINT_IN_ADVANCE),
        "{caps:?}"
    );
    remote
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: "points = 1".into(),
            threads: 1,
        })
        .expect("configure");
    let with = |op, window, iteration, t, f: f64| Advance {
        checkpoint: op,
        ..advance(window, iteration, t, vec![f; 3])
    };
    let read_first = remote
        .advance(&with(Some(proto::CheckpointOp::Read), 0, 0, 0.0, 1.0))
        .unwrap_err();
    assert_eq!(read_first.kind, ErrorKind::State);
    assert!(
        read_first
            .message
            .contains("read_checkpoint (carried by advance)"),
        "{}",
        read_first.message
    );
    let x = |r: &AdvanceReply| field(&r.fields, "displacement").map(|f| f.values[0]);
    use proto::CheckpointOp::{Read, Write};
    // (op, window, iteration, t, force, displacement after the pass); at
    // the second, without the restore the state would be 1 + 0.5 * 4 = 3.
    for (op, window, iteration, t, f, want) in [
        (Write, 0, 0, 0.0, 2.0, 1.0),
        (Read, 0, 1, 0.0, 4.0, 2.0),
        (Write, 1, 0, 0.5, 2.0, 3.0),
        (Read, 1, 1, 0.5, 0.0, 2.0),
    ] {
        let r = remote
            .advance(&with(Some(op), window, iteration, t, f))
            .unwrap_or_else(|e| panic!("{op:?} carried, window {window}: {e:?}"));
        assert_eq!(x(&r), Some(want), "{op:?}, window {window}");
    }
    remote.finalize().expect("finalize");
    assert_eq!(server.join().expect("serve"), ServeEnd::Finalized);
}

/// A raw query with `payload` on `key`, returning the reply bytes.
fn raw_query(bus: &Bus, key: &str, payload: Vec<u8>) -> Vec<u8> {
    let replies = bus
        .session()
        .get(key)
        .payload(payload)
        .congestion_control(CongestionControl::Block)
        .timeout(Duration::from_secs(5))
        .wait()
        .expect("get");
    let reply = replies.recv().expect("a reply");
    let sample = reply.result().expect("an ok zenoh reply");
    sample.payload().to_bytes().into_owned()
}

#[test]
fn another_version_is_refused_naming_both() {
    let port = free_port();
    let _server = Server::start("ver", port, Toy::new("toy"));
    let bus = client("ver", port);
    bus.wait_for(Role::Structure, Duration::from_secs(10))
        .expect("alive");
    let hello = Hello {
        version: PROTOCOL_VERSION + 1,
        from: "future coupler".into(),
    };
    let bytes = raw_query(
        &bus,
        "fsi/ver/structure/hello",
        codec::encode(&hello).unwrap(),
    );
    let err = codec::decode_reply::<HelloReply>("hello", &bytes).unwrap_err();
    assert_eq!(err.kind, ErrorKind::Protocol);
    let want_theirs = format!("version {}", PROTOCOL_VERSION + 1);
    let want_ours = format!("version {PROTOCOL_VERSION}");
    assert!(err.message.contains(&want_theirs), "{}", err.message);
    assert!(err.message.contains(&want_ours), "{}", err.message);
}

#[test]
fn a_node_of_another_version_is_refused_at_connect() {
    let port = free_port();
    let mut toy = Toy::new("old");
    toy.hello_version = PROTOCOL_VERSION + 3;
    let _server = Server::start("oldnode", port, toy);
    let bus = client("oldnode", port);
    let err = match bus.connect(Role::Structure, quick()) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a node of another version was accepted"),
    };
    assert!(
        err.contains(&format!("version {}", PROTOCOL_VERSION + 3)),
        "{err}"
    );
    assert!(
        err.contains(&format!("version {PROTOCOL_VERSION}")),
        "{err}"
    );
    assert!(err.contains("structure"), "{err}");
}

#[test]
fn malformed_bodies_get_error_replies_and_the_node_lives_on() {
    let port = free_port();
    let _server = Server::start("bad", port, Toy::new("toy"));
    let bus = client("bad", port);
    bus.wait_for(Role::Structure, Duration::from_secs(10))
        .expect("alive");
    for (verb, body) in [
        ("advance", b"not msgpack at all".to_vec()),
        ("configure", vec![]),
        ("hello", vec![0xc1]),
        ("advance", codec::encode(&Empty::default()).unwrap()),
        ("load_state", codec::encode(&Empty::default()).unwrap()),
    ] {
        let bytes = raw_query(&bus, &format!("fsi/bad/structure/{verb}"), body);
        let err = codec::decode_reply::<Empty>(verb, &bytes).unwrap_err();
        assert_eq!(err.kind, ErrorKind::Protocol, "{verb}: {}", err.message);
        assert!(err.message.contains(verb), "{}", err.message);
    }
    // still serving
    let mut remote = bus.connect(Role::Structure, quick()).expect("connect");
    remote
        .write_checkpoint()
        .expect("write_checkpoint after bad input");
}

#[test]
fn two_runs_on_one_network_do_not_interfere() {
    let port = free_port();
    // One network: node B listens and connects to node A's listener; both
    // clients connect to A only and reach B through gossip.
    let a = Server::start("run-a", port, Toy::new("node-a"));
    let bus_b = Bus::open(
        &BusConfig::new("run-b")
            .listen_on(format!("tcp/127.0.0.1:{}", free_port()))
            .connect_to(format!("tcp/127.0.0.1:{port}")),
    )
    .expect("open b");
    let stop_b = Arc::new(AtomicBool::new(false));
    let (bb, sb) = (bus_b.clone(), stop_b.clone());
    let tb =
        std::thread::spawn(move || bb.serve(Box::new(Toy::new("node-b")), Role::Structure, &sb));

    let bus_ca = client("run-a", port);
    let bus_cb = client("run-b", port);
    let mut ra = bus_ca.connect(Role::Structure, quick()).expect("connect a");
    let mut rb = bus_cb.connect(Role::Structure, quick()).expect("connect b");
    assert_eq!(ra.hello().name, "node-a");
    assert_eq!(rb.hello().name, "node-b");
    for (r, n) in [(&mut ra, 1), (&mut rb, 2)] {
        r.configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: format!("points = {n}"),
            threads: 1,
        })
        .expect("configure");
    }
    let ya = ra
        .advance(&advance(0, 0, 0.0, vec![1.0; 3]))
        .expect("advance a");
    let yb = rb
        .advance(&advance(0, 0, 0.0, vec![3.0; 6]))
        .expect("advance b");
    assert_eq!(ya.fields[0].values, vec![0.5; 3]);
    assert_eq!(yb.fields[0].values, vec![1.5; 6]);

    // finalizing run b leaves run a serving
    rb.finalize().expect("finalize b");
    assert_eq!(
        tb.join().expect("thread").expect("serve b"),
        ServeEnd::Finalized
    );
    let ya = ra
        .advance(&advance(1, 0, 0.5, vec![1.0; 3]))
        .expect("advance a");
    assert_eq!(ya.fields[0].values, vec![1.0; 3]);
    assert!(ra.is_alive());
    drop(a);
    let _ = bus_b.close();
}

#[test]
fn a_killed_node_fails_the_next_call_quickly_naming_the_role() {
    let port = free_port();
    let server = Server::start("kill", port, Toy::new("toy"));
    let bus = client("kill", port);
    let mut remote = bus
        .connect(Role::Structure, Timeouts::uniform(Duration::from_secs(60)))
        .expect("connect");
    remote.write_checkpoint().expect("alive first");

    server.bus.close().expect("close the server session");
    let t0 = Instant::now();
    let err = remote.write_checkpoint().unwrap_err();
    let took = t0.elapsed();
    assert!(took < Duration::from_secs(5), "took {took:?}");
    assert_eq!(err.kind, ErrorKind::Unavailable, "{}", err.message);
    assert!(err.message.contains("structure"), "{}", err.message);
    assert!(!remote.is_alive());
    // and every later call too, at once
    let t0 = Instant::now();
    let err = remote.finalize().unwrap_err();
    assert!(t0.elapsed() < Duration::from_millis(100));
    assert!(err.message.contains("structure node"), "{}", err.message);
    assert!(matches!(server.join(), Err(BusError::Closed { .. })));
}

#[test]
fn waiting_for_an_absent_node_times_out_naming_it() {
    let port = free_port();
    let _listener = Bus::open(&BusConfig::new("empty").listen_on(format!("tcp/127.0.0.1:{port}")))
        .expect("open");
    let bus = client("empty", port);
    let t0 = Instant::now();
    let err = bus
        .wait_for(Role::Fluid, Duration::from_millis(300))
        .unwrap_err()
        .to_string();
    assert!(t0.elapsed() < Duration::from_secs(3));
    assert!(err.contains("fluid") && err.contains("empty"), "{err}");
    assert!(!bus.is_alive(Role::Fluid).expect("liveliness query"));
}

#[test]
fn bad_bus_configurations_are_refused() {
    assert!(matches!(
        BusConfig::new("a/b")
            .listen_on("tcp/127.0.0.1:7447")
            .to_zenoh_config(),
        Err(BusError::InvalidRunId { .. })
    ));
    assert!(matches!(
        BusConfig::new("ok").to_zenoh_config(),
        Err(BusError::Config(_))
    ));
    assert!(matches!(
        BusConfig::new("ok")
            .connect_to("nonsense")
            .to_zenoh_config(),
        Err(BusError::Config(_))
    ));
    assert!(matches!(
        BusConfig::new("ok")
            .connect_to("tcp/127.0.0.1:1\"]")
            .to_zenoh_config(),
        Err(BusError::Config(_))
    ));
    assert!(BusConfig::new("ok")
        .connect_to("tcp/127.0.0.1:7447")
        .to_zenoh_config()
        .is_ok());
}

#[test]
fn a_node_killed_during_a_call_fails_that_call_quickly() {
    let port = free_port();
    let server = Server::start("killmid", port, Toy::new("toy"));
    let bus = client("killmid", port);
    let mut remote = bus
        .connect(Role::Structure, Timeouts::uniform(Duration::from_secs(60)))
        .expect("connect");
    let killer_bus = server.bus.clone();
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        killer_bus.close()
    });
    let t0 = Instant::now();
    let err = remote
        .advance(&advance(HANG_WINDOW, 0, 0.0, vec![]))
        .unwrap_err();
    let took = t0.elapsed();
    assert!(took < Duration::from_secs(3), "took {took:?}");
    assert_eq!(err.kind, ErrorKind::Unavailable, "{}", err.message);
    assert!(
        err.message.contains("structure node, advance"),
        "{}",
        err.message
    );
    killer.join().expect("killer").expect("close");
}

#[test]
fn a_hung_node_times_out_with_the_configured_timeout() {
    let port = free_port();
    let _server = Server::start("hung", port, Toy::new("toy"));
    let bus = client("hung", port);
    let mut remote = bus.connect(Role::Structure, quick()).expect("connect");
    remote.set_advance_timeout(Duration::from_millis(500));
    let t0 = Instant::now();
    let err = remote
        .advance(&advance(HANG_WINDOW, 0, 0.0, vec![]))
        .unwrap_err();
    let took = t0.elapsed();
    assert!(
        took >= Duration::from_millis(450) && took < Duration::from_secs(2),
        "took {took:?}"
    );
    assert_eq!(err.kind, ErrorKind::Timeout, "{}", err.message);
    assert!(
        err.message.contains("structure node, advance"),
        "{}",
        err.message
    );
    assert!(remote.is_alive());
}

fn deploy(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/zenoh")
        .join(name)
}

#[test]
fn the_deploy_configs_parse() {
    for name in [
        "peer-local.json5",
        "peer-local-node.json5",
        "router.json5",
        "client.json5",
        "router-tls.json5",
        "client-tls-coupler.json5",
        "client-tls-fluid.json5",
        "client-tls-structure.json5",
    ] {
        BusConfig::new("r")
            .with_zenoh_config(deploy(name))
            .to_zenoh_config()
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let missing = BusConfig::new("r")
        .with_zenoh_config(deploy("nope.json5"))
        .to_zenoh_config();
    assert!(
        matches!(&missing, Err(BusError::Config(m)) if m.contains("nope.json5")),
        "{:?}",
        missing.err()
    );
}

/// The multi-machine layout on loopback: a router (router.json5), the node
/// and the coupler as its clients (client.json5), endpoints overridden.
#[test]
fn a_run_through_a_router_with_the_deploy_configs() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let router = Bus::open(
        &BusConfig::new("routed")
            .with_zenoh_config(deploy("router.json5"))
            .listen_on(ep.clone()),
    )
    .expect("router");
    let client_cfg = BusConfig::new("routed")
        .with_zenoh_config(deploy("client.json5"))
        .connect_to(ep.clone());
    let node = Bus::open(&client_cfg).expect("node session");
    let stop = Arc::new(AtomicBool::new(false));
    let (nb, ns) = (node.clone(), stop.clone());
    let t =
        std::thread::spawn(move || nb.serve(Box::new(Toy::new("routed")), Role::Structure, &ns));
    let coupler = Bus::open(&client_cfg).expect("coupler session");
    let mut remote = coupler.connect(Role::Structure, quick()).expect("connect");
    remote
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: "points = 1".into(),
            threads: 1,
        })
        .expect("configure");
    let y = remote
        .advance(&advance(0, 0, 0.0, vec![2.0; 3]))
        .expect("advance");
    assert_eq!(y.fields[0].values, vec![1.0; 3]);
    remote.finalize().expect("finalize");
    assert_eq!(
        t.join().expect("thread").expect("serve"),
        ServeEnd::Finalized
    );
    let _ = coupler.close();
    let _ = node.close();
    let _ = router.close();
}

/// The local layout: the coupler with peer-local.json5, the node with
/// peer-local-node.json5 (ports overridden).
#[test]
fn a_local_run_with_the_peer_configs() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let coupler = Bus::open(
        &BusConfig::new("local")
            .with_zenoh_config(deploy("peer-local.json5"))
            .listen_on(ep.clone()),
    )
    .expect("coupler");
    let node = Bus::open(
        &BusConfig::new("local")
            .with_zenoh_config(deploy("peer-local-node.json5"))
            .connect_to(ep),
    )
    .expect("node");
    let stop = Arc::new(AtomicBool::new(false));
    let (nb, ns) = (node.clone(), stop.clone());
    let t = std::thread::spawn(move || nb.serve(Box::new(Toy::new("local")), Role::Structure, &ns));
    let mut remote = coupler.connect(Role::Structure, quick()).expect("connect");
    assert_eq!(remote.hello().name, "local");
    remote.finalize().expect("finalize");
    assert_eq!(
        t.join().expect("thread").expect("serve"),
        ServeEnd::Finalized
    );
    let _ = node.close();
    let _ = coupler.close();
}

#[test]
fn a_node_of_the_wrong_role_is_refused_at_connect() {
    let port = free_port();
    let bus_s = Bus::open(&BusConfig::new("role").listen_on(format!("tcp/127.0.0.1:{port}")))
        .expect("open");
    let stop = Arc::new(AtomicBool::new(false));
    let (b, s) = (bus_s.clone(), stop.clone());
    // a structure participant served under the fluid keys
    let t = std::thread::spawn(move || b.serve(Box::new(Toy::new("toy")), Role::Fluid, &s));
    let bus = client("role", port);
    let err = match bus.connect(Role::Fluid, quick()) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a node of the wrong role was accepted"),
    };
    assert!(err.contains("structure") && err.contains("fluid"), "{err}");
    stop.store(true, Ordering::SeqCst);
    assert_eq!(
        t.join().expect("thread").expect("serve"),
        ServeEnd::Shutdown
    );
    let _ = bus_s.close();
}

#[test]
fn a_node_stops_serving_when_the_coupler_leaves_and_a_restarted_node_reattaches() {
    use proto::bus::ServeOptions;
    let port = free_port();
    let node_bus = Bus::open(&BusConfig::new("orphan").listen_on(format!("tcp/127.0.0.1:{port}")))
        .expect("node session");
    let stop = Arc::new(AtomicBool::new(false));
    let (nb, ns) = (node_bus.clone(), stop.clone());
    let opts = ServeOptions {
        exit_when_coupler_leaves: true,
    };
    let t = std::thread::spawn(move || {
        nb.serve_with(Box::new(Toy::new("first")), Role::Structure, &ns, opts)
    });
    let coupler = client("orphan", port);
    let presence = coupler.announce_coupler().expect("coupler token");
    let mut remote = coupler.connect(Role::Structure, quick()).expect("connect");
    assert_eq!(remote.hello().name, "first");
    // the coupler goes away: the node stops by itself
    drop(presence);
    let _ = coupler.close();
    let t0 = Instant::now();
    assert_eq!(
        t.join().expect("thread").expect("serve"),
        ServeEnd::CouplerLost
    );
    assert!(
        t0.elapsed() < Duration::from_secs(3),
        "took {:?}",
        t0.elapsed()
    );
    assert!(remote.write_checkpoint().is_err());

    // a new coupler and a restarted node on the same run re-attach
    let (nb, ns) = (node_bus.clone(), stop.clone());
    let t = std::thread::spawn(move || {
        nb.serve_with(Box::new(Toy::new("second")), Role::Structure, &ns, opts)
    });
    let coupler = client("orphan", port);
    let _presence = coupler.announce_coupler().expect("coupler token");
    let mut remote = coupler
        .connect(Role::Structure, quick())
        .expect("reconnect");
    assert_eq!(remote.hello().name, "second");
    remote.finalize().expect("finalize");
    assert_eq!(
        t.join().expect("thread").expect("serve"),
        ServeEnd::Finalized
    );
    let _ = coupler.close();
    let _ = node_bus.close();
}

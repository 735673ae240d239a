//! The Python structure participant (deploy/external/structure_node.py),
//! started as a process and driven by `RemoteParticipant` over loopback
//! Zenoh: interoperability of the protocol, and the node's mechanics against
//! closed-form static deflections.
//!
//! Needs python3 with the packages of deploy/requirements.txt
//! (`pip install -r deploy/requirements.txt`).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use proto::bus::{Bus, BusConfig, Timeouts};
use proto::{
    codec, field, Advance, Configure, ErrorKind, Field, HelloReply, Participant, Role,
    PROTOCOL_VERSION,
};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/external/structure_node.py")
}

fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("local addr").port()
}

/// Kills the node process when dropped.
struct Node(Child);

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn python_ready() {
    let out = Command::new("python3")
        .args(["-c", "import zenoh, msgpack, numpy"])
        .output()
        .expect("python3 must be installed to run this test");
    assert!(
        out.status.success(),
        "python3 lacks the node's packages: pip install -r deploy/requirements.txt\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The coupler's session listens; the Python node connects to it.
fn start(run: &str) -> (Bus, Node) {
    python_ready();
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let bus = Bus::open(&BusConfig::new(run).listen_on(ep.clone())).expect("coupler session");
    let child = Command::new("python3")
        .arg(script())
        .args(["--run", run, "--connect", &ep])
        .stdin(Stdio::null())
        .spawn()
        .expect("start structure_node.py");
    (bus, Node(child))
}

fn timeouts() -> Timeouts {
    Timeouts {
        connect: Duration::from_secs(30),
        ..Timeouts::uniform(Duration::from_secs(20))
    }
}

fn advance(window: u64, t: f64, dt: f64, force: Vec<f64>) -> Advance {
    Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window,
        iteration: 0,
        t,
        dt,
        fields: vec![Field::new("force", 3, force)],
    }
}

/// Run `windows` windows of length `dt` under a constant nodal force field;
/// returns the last reply's displacement.
fn settle(
    remote: &mut proto::bus::RemoteParticipant,
    force: &[f64],
    dt: f64,
    windows: u64,
) -> Vec<f64> {
    let mut last = Vec::new();
    for k in 0..windows {
        let r = remote
            .advance(&advance(k, k as f64 * dt, dt, force.to_vec()))
            .expect("advance");
        last = field(&r.fields, "displacement")
            .expect("displacement field")
            .values
            .clone();
    }
    last
}

/// Simply supported steel beam, point load P at mid-span (a node), Rayleigh
/// damping critical for mode 1 and above: settles to the static deflection
/// P L³ / (48 E I) (cubic Hermite elements are nodally exact for it).
/// Tolerance 0.1 %.
#[test]
fn python_beam_settles_to_the_closed_form_deflection() {
    let (bus, _node) = start("py-beam");
    let mut remote = bus.connect(Role::Structure, timeouts()).expect("connect");
    let hello: HelloReply = remote.hello();
    assert!(hello.name.contains("structure_node.py"), "{}", hello.name);
    assert_eq!(hello.role, Role::Structure);

    let (l, e, h, rho, b) = (2.0_f64, 2.0e11_f64, 0.02_f64, 7800.0_f64, 0.1_f64);
    let ei = e * b * h.powi(3) / 12.0;
    let w1 = (std::f64::consts::PI / l).powi(2) * (ei / (rho * b * h)).sqrt();
    let scene = format!(
        "[run]\nname = \"beam\"\nend_time = 1.0\n\n[structure]\nkind = \"beam\"\n\
         origin = [0.0, 0.0, 0.0]\naxis_u = [1.0, 0.0, 0.0]\nsize = [{l}]\nelements = [20]\n\
         thickness = {h}\ndensity = {rho}\nyoungs_modulus = {e}\nwidth = {b}\ndt = 1e-3\n\
         rayleigh_alpha1 = {w1}\nrayleigh_alpha2 = {}\n\
         [structure.edges]\nu_min = \"simply_supported\"\nu_max = \"simply_supported\"\n\n\
         [[probe]]\nname = \"mid\"\nkind = \"displacement\"\nposition = [1.0, 0.0, 0.0]\n",
        1.0 / w1
    );
    let cfg = remote
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene,
            threads: 1,
        })
        .expect("configure");
    assert_eq!(cfg.mesh.len(), 21);
    assert_eq!(cfg.mesh.points[10], [1.0, 0.0, 0.0]);
    assert_eq!(cfg.mesh.normals[0], [0.0, 1.0, 0.0]);
    assert!((cfg.mesh.areas.iter().sum::<f64>() - l * b).abs() < 1e-12);
    assert_eq!(cfg.probes, vec!["mid".to_string()]);

    let p = 100.0;
    let mut force = vec![0.0; 3 * 21];
    force[3 * 10 + 1] = p; // along the normal +y
    let dt = 0.2 / w1;
    let disp = settle(&mut remote, &force, dt, 100);
    let want = p * l.powi(3) / (48.0 * ei);
    let got = disp[3 * 10 + 1];
    assert!(
        ((got - want) / want).abs() < 1e-3,
        "mid-span deflection {got} m, closed form {want} m"
    );
    assert_eq!(disp[3 * 10], 0.0);
    remote.finalize().expect("finalize");
}

/// Simply supported square steel plate, central point load: static centre
/// deflection 0.01160 P a² / D (Timoshenko & Woinowsky-Krieger, Theory of
/// Plates and Shells, table 23, b/a = 1). Tolerance 1 %. Also checkpoints,
/// restart state, snapshot, and error replies from the Python side.
#[test]
fn python_plate_matches_the_navier_centre_deflection_and_speaks_the_protocol() {
    let (bus, _node) = start("py-plate");
    let mut remote = bus.connect(Role::Structure, timeouts()).expect("connect");
    let (a, h, e, nu, rho) = (1.0_f64, 0.01_f64, 2.0e11_f64, 0.3_f64, 7800.0_f64);
    let d = e * h.powi(3) / (12.0 * (1.0 - nu * nu));
    let w1 = 2.0 * std::f64::consts::PI.powi(2) / (a * a) * (d / (rho * h)).sqrt();
    let ne = 10usize;
    let scene = format!(
        "[run]\nname = \"plate\"\nend_time = 1.0\n\n[structure]\nkind = \"plate\"\n\
         size = [{a}, {a}]\nelements = [{ne}, {ne}]\nthickness = {h}\ndensity = {rho}\n\
         youngs_modulus = {e}\npoisson_ratio = {nu}\ndt = 1e-3\n\
         rayleigh_alpha1 = {w1}\nrayleigh_alpha2 = {}\n\
         [structure.edges]\nu_min = \"simply_supported\"\nu_max = \"simply_supported\"\n\
         v_min = \"simply_supported\"\nv_max = \"simply_supported\"\n",
        1.0 / w1
    );
    let cfg = remote
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene,
            threads: 1,
        })
        .expect("configure");
    let nn = (ne + 1) * (ne + 1);
    assert_eq!(cfg.mesh.len(), nn);
    // node (i, j) at index i + j (nu+1), as the Rust structure node
    let p32 = cfg.mesh.points[3 + 2 * (ne + 1)];
    assert!(
        (p32[0] - 0.3).abs() < 1e-12 && (p32[1] - 0.2).abs() < 1e-12 && p32[2] == 0.0,
        "{p32:?}"
    );
    assert!((cfg.mesh.areas.iter().sum::<f64>() - a * a).abs() < 1e-12);
    assert_eq!(cfg.mesh.normals[7], [0.0, 0.0, 1.0]);

    let centre = ne / 2 + (ne / 2) * (ne + 1);
    let p = 1000.0;
    let mut force = vec![0.0; 3 * nn];
    force[3 * centre + 2] = p;
    let dt = 0.2 / w1;
    let disp = settle(&mut remote, &force, dt, 100);
    let want = 0.01160 * p * a * a / d;
    let got = disp[3 * centre + 2];
    assert!(
        ((got - want) / want).abs() < 1e-2,
        "centre deflection {got} m, Navier {want} m"
    );

    // checkpoint: the same window twice from a restored state is identical
    let t = 100.0 * dt;
    remote.write_checkpoint().expect("write_checkpoint");
    let mut kick = force.clone();
    kick[3 * centre + 2] = -p;
    let r1 = remote
        .advance(&advance(100, t, dt, kick.clone()))
        .expect("advance");
    remote.read_checkpoint().expect("read_checkpoint");
    let r2 = remote
        .advance(&advance(100, t, dt, kick.clone()))
        .expect("advance");
    assert_eq!(r1.fields, r2.fields);
    // restart state: save, move on, load, repeat
    let state = remote.save_state().expect("save_state");
    let r3 = remote
        .advance(&advance(101, t + dt, dt, force.clone()))
        .expect("advance");
    remote.load_state(&state).expect("load_state");
    let r4 = remote
        .advance(&advance(101, t + dt, dt, force.clone()))
        .expect("advance");
    assert_eq!(r3.fields, r4.fields);
    let snap = remote.snapshot().expect("snapshot");
    assert_eq!(snap.points.len(), nn);
    assert_eq!(snap.quads.len(), ne * ne);
    assert_eq!(snap.quads[0], [0, 1, ne as u32 + 2, ne as u32 + 1]);
    let vm = field(&snap.scalars, "von_mises").expect("von_mises in the snapshot");
    assert_eq!((vm.components, vm.values.len()), (1, nn));
    assert!(vm.values.iter().all(|v| v.is_finite() && *v >= 0.0));

    // errors: wrong time, wrong size, another version, garbage
    let err = remote
        .advance(&advance(5, 0.0, dt, force.clone()))
        .unwrap_err();
    assert_eq!(err.kind, ErrorKind::State, "{}", err.message);
    let err = remote
        .advance(&advance(102, t + 2.0 * dt, dt, vec![0.0; 6]))
        .unwrap_err();
    assert_eq!(err.kind, ErrorKind::Config, "{}", err.message);
    assert!(err.message.contains("3 per node"), "{}", err.message);
    for (verb, body) in [
        (
            "hello",
            codec::encode(&proto::Hello {
                version: 42,
                from: "x".into(),
            })
            .unwrap_or_default(),
        ),
        ("advance", b"\xc1garbage".to_vec()),
        (
            "configure",
            codec::encode(&proto::Empty::default()).unwrap_or_default(),
        ),
    ] {
        let replies = bus
            .session()
            .get(format!("fsi/py-plate/structure/{verb}"))
            .payload(body)
            .congestion_control(CongestionControl::Block)
            .timeout(Duration::from_secs(10))
            .wait()
            .expect("get");
        let reply = replies.recv().expect("a reply");
        let bytes = reply.result().expect("ok zenoh reply").payload().to_bytes();
        let e = codec::decode_reply::<proto::Empty>(verb, &bytes).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Protocol, "{verb}: {}", e.message);
        if verb == "hello" {
            assert!(
                e.message.contains("version 42") && e.message.contains("version 1"),
                "{}",
                e.message
            );
        }
    }
    // still serving after the bad input
    remote.finalize().expect("finalize");
}

/// Killing the Python process (SIGKILL) fails the next call within seconds,
/// naming the role.
#[test]
fn a_killed_python_node_is_detected_quickly() {
    let (bus, mut node) = start("py-kill");
    let mut remote = bus
        .connect(Role::Structure, Timeouts::uniform(Duration::from_secs(30)))
        .expect("connect");
    node.0.kill().expect("kill");
    let _ = node.0.wait();
    let t0 = Instant::now();
    let err = remote.write_checkpoint().unwrap_err();
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "took {:?}",
        t0.elapsed()
    );
    assert!(err.message.contains("structure node"), "{}", err.message);
    assert_eq!(err.kind, ErrorKind::Unavailable, "{}", err.message);
}

/// With --exit-with-coupler the Python node exits by itself when the
/// coupler's liveliness token drops.
#[test]
fn the_python_node_exits_when_the_coupler_leaves() {
    python_ready();
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let bus =
        Bus::open(&BusConfig::new("py-orphan").listen_on(ep.clone())).expect("coupler session");
    let presence = bus.announce_coupler().expect("coupler token");
    let child = Command::new("python3")
        .arg(script())
        .args([
            "--run",
            "py-orphan",
            "--connect",
            &ep,
            "--exit-with-coupler",
        ])
        .stdin(Stdio::null())
        .spawn()
        .expect("start structure_node.py");
    let mut node = Node(child);
    let mut remote = bus.connect(Role::Structure, timeouts()).expect("connect");
    // alive: it answers, with a state error (not configured)
    assert_eq!(
        remote.write_checkpoint().unwrap_err().kind,
        ErrorKind::State
    );
    drop(presence);
    let t0 = Instant::now();
    loop {
        if let Some(status) = node.0.try_wait().expect("try_wait") {
            assert!(status.success(), "{status}");
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the node did not exit"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

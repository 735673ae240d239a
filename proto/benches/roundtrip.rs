//! `advance` round trip with a 10,000-value field over loopback Zenoh, and
//! encode/decode of the same messages.
//!
//! Run: `cargo bench -p proto --features bus --bench roundtrip`.
//! Target: round trip ≤ 500 µs median.

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use proto::bus::{Bus, BusConfig, Timeouts};
use proto::{
    codec, Advance, AdvanceReply, Configure, ConfigureReply, FinalizeReply, HelloReply,
    InterfaceMesh, Participant, ParticipantError, Role, Snapshot, PROTOCOL_VERSION,
};

const N: usize = 10_000;

/// Echoes the input field back as its output, as a solver would return a
/// field of the same size.
struct Echo;

impl Participant for Echo {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: PROTOCOL_VERSION,
            role: Role::Structure,
            name: "echo".into(),
            capabilities: vec![],
        }
    }
    fn configure(&mut self, _: &Configure) -> Result<ConfigureReply, ParticipantError> {
        Ok(ConfigureReply {
            sensors: Vec::new(),
            version: PROTOCOL_VERSION,
            mesh: InterfaceMesh::default(),
            probes: vec![],
            dt_max: f64::INFINITY,
        })
    }
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError> {
        Ok(AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields: req.fields.clone(),
            dt_next: req.dt,
            probes: vec![],
            substeps: 1,
            stats: vec![],
        })
    }
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        Ok(Snapshot::default())
    }
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        Ok(vec![])
    }
    fn load_state(&mut self, _: &[u8]) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        Ok(FinalizeReply::default())
    }
}

fn request() -> Advance {
    Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window: 12,
        iteration: 3,
        t: 0.25,
        dt: 1e-3,
        fields: vec![proto::Field::new(
            "force",
            1,
            (0..N).map(|i| (i as f64 * 0.37).sin() * 1e3).collect(),
        )],
    }
}

fn codec_benches(c: &mut Criterion) {
    let req = request();
    let bytes = codec::encode(&req).expect("encode");
    c.bench_function("encode advance 10k f64", |b| {
        b.iter(|| codec::encode(std::hint::black_box(&req)).expect("encode"))
    });
    c.bench_function("decode advance 10k f64", |b| {
        b.iter(|| {
            codec::decode_request::<Advance>("advance", std::hint::black_box(&bytes))
                .expect("decode")
        })
    });
    let reply = AdvanceReply {
        series: Vec::new(),
        version: PROTOCOL_VERSION,
        fields: req.fields.clone(),
        dt_next: 1e-3,
        probes: vec![],
        substeps: 1,
        stats: vec![],
    };
    let rbytes = codec::encode_ok(&reply).expect("encode");
    c.bench_function("decode advance reply envelope 10k f64", |b| {
        b.iter(|| {
            codec::decode_reply::<AdvanceReply>("advance", std::hint::black_box(&rbytes))
                .expect("decode")
        })
    });
}

fn roundtrip_bench(c: &mut Criterion) {
    let port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port");
    let server = Bus::open(&BusConfig::new("bench").listen_on(format!("tcp/127.0.0.1:{port}")))
        .expect("server session");
    let stop = Arc::new(AtomicBool::new(false));
    let (sb, ss) = (server.clone(), stop.clone());
    let thread = std::thread::spawn(move || sb.serve(Box::new(Echo), Role::Structure, &ss));
    let client = Bus::open(&BusConfig::new("bench").connect_to(format!("tcp/127.0.0.1:{port}")))
        .expect("client session");
    let mut remote = client
        .connect(Role::Structure, Timeouts::uniform(Duration::from_secs(10)))
        .expect("connect");
    let req = request();
    c.bench_function("advance round trip 10k f64 over loopback zenoh", |b| {
        b.iter(|| remote.advance(&req).expect("advance"))
    });
    stop.store(true, Ordering::SeqCst);
    let _ = thread.join();
    let _ = client.close();
    let _ = server.close();
}

criterion_group!(benches, codec_benches, roundtrip_bench);
criterion_main!(benches);

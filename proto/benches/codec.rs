//! Codec only (no Zenoh): encode and decode of the `advance` requests and
//! replies of one coupling iteration of the paper's 3D elastic case
//! (deploy/scenes/dam-break-3d-elastic.toml), with the messages the coupler
//! and the nodes exchange:
//!
//! - fluid: request `displacement` + `velocity` (3 × 600 interface particles
//!   each), reply `pressure` (600) with the fluid's stats and probes;
//! - structure: request `force` (3 × 247 interface nodes), reply
//!   `displacement` + `velocity` (3 × 247 each) with its probes.
//!
//! 600 particles and 247 nodes are the interface of that scene (0.6 m ×
//! 0.9 m wall at 0.03 m particle spacing; 12 × 18 plate elements), as
//! `cargo bench -p coupler --bench mapping` prints them from the solvers.
//!
//! Run: `cargo bench -p proto --bench codec` (needs no feature).

use criterion::{criterion_group, criterion_main, Criterion};
use proto::{codec, Advance, AdvanceReply, Field, PROTOCOL_VERSION};
use std::hint::black_box;

const PARTICLES: usize = 600;
const NODES: usize = 247;

fn values(n: usize, scale: f64, seed: f64) -> Vec<f64> {
    (0..n).map(|i| (i as f64 * seed).sin() * scale).collect()
}

fn request(fields: Vec<Field>) -> Advance {
    Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window: 4_321,
        iteration: 3,
        t: 0.4321,
        dt: 1e-4,
        fields,
    }
}

fn stats(names: &[&str]) -> Vec<(String, f64)> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.to_string(), 10.0 + i as f64))
        .collect()
}

/// (label, request, reply) of each side's `advance`.
fn exchanges() -> Vec<(&'static str, Advance, AdvanceReply)> {
    let fluid_req = request(vec![
        Field::new("displacement", 3, values(3 * PARTICLES, 1e-3, 0.37)),
        Field::new("velocity", 3, values(3 * PARTICLES, 1e-2, 0.41)),
    ]);
    let fluid_reply = AdvanceReply {
        series: Vec::new(),
        version: PROTOCOL_VERSION,
        fields: vec![Field::new("pressure", 1, values(PARTICLES, 5e3, 0.29))],
        dt_next: 1e-4,
        // P (pressure) and the surge front.
        probes: vec![4_512.5, 2.1],
        substeps: 1,
        stats: stats(&[
            "ppe_iterations",
            "ppe_iterations_max",
            "ppe_unconverged_steps",
        ]),
    };
    let structure_req = request(vec![Field::new("force", 3, values(3 * NODES, 20.0, 0.53))]);
    let structure_reply = AdvanceReply {
        series: Vec::new(),
        version: PROTOCOL_VERSION,
        fields: vec![
            Field::new("displacement", 3, values(3 * NODES, 1e-3, 0.61)),
            Field::new("velocity", 3, values(3 * NODES, 1e-2, 0.67)),
        ],
        dt_next: f64::INFINITY,
        // A–E displacements and the two von Mises probes.
        probes: vec![1e-4, 2e-4, 3e-4, 2e-4, 1e-4, 3e6, 1e6],
        substeps: 1,
        stats: stats(&["kinetic_energy", "strain_energy"]),
    };
    vec![
        ("fluid", fluid_req, fluid_reply),
        ("structure", structure_req, structure_reply),
    ]
}

fn codec_benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("codec_elastic_3d");
    for (side, req, reply) in exchanges() {
        let req_bytes = codec::encode(&req).expect("encode request");
        let reply_bytes = codec::encode_ok(&reply).expect("encode reply");
        // The decoded messages must be the ones sent (f64 travel bit-exact).
        let back: Advance = codec::decode_request("advance", &req_bytes).expect("decode");
        assert_eq!(back, req);
        let back: AdvanceReply = codec::decode_reply("advance", &reply_bytes).expect("decode");
        assert_eq!(back, reply);
        println!(
            "{side}: advance request {} B, reply {} B",
            req_bytes.len(),
            reply_bytes.len()
        );
        g.bench_function(format!("{side}_request_encode"), |b| {
            b.iter(|| codec::encode(black_box(&req)).expect("encode"))
        });
        g.bench_function(format!("{side}_request_decode"), |b| {
            b.iter(|| {
                codec::decode_request::<Advance>("advance", black_box(&req_bytes)).expect("decode")
            })
        });
        g.bench_function(format!("{side}_reply_encode"), |b| {
            b.iter(|| codec::encode_ok(black_box(&reply)).expect("encode"))
        });
        g.bench_function(format!("{side}_reply_decode"), |b| {
            b.iter(|| {
                codec::decode_reply::<AdvanceReply>("advance", black_box(&reply_bytes))
                    .expect("decode")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, codec_benches);
criterion_main!(benches);

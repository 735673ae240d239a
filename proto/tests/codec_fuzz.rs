//! Property tests of the decoder: arbitrary or mutated bytes give an error
//! reply, never a panic, for every request and reply type.

use proptest::prelude::*;
use proto::codec::{decode_reply, decode_request, encode, encode_ok};
use proto::{
    Advance, AdvanceReply, Configure, ConfigureReply, Empty, ErrorKind, Field, FinalizeReply,
    Hello, HelloReply, Snapshot, StateBlob, PROTOCOL_VERSION,
};

fn all_decoders(bytes: &[u8]) {
    let _ = decode_request::<Hello>("hello", bytes);
    let _ = decode_request::<Configure>("configure", bytes);
    let _ = decode_request::<Advance>("advance", bytes);
    let _ = decode_request::<Empty>("finalize", bytes);
    let _ = decode_request::<StateBlob>("load_state", bytes);
    let _ = decode_reply::<HelloReply>("hello", bytes);
    let _ = decode_reply::<ConfigureReply>("configure", bytes);
    let _ = decode_reply::<AdvanceReply>("advance", bytes);
    let _ = decode_reply::<Snapshot>("snapshot", bytes);
    let _ = decode_reply::<FinalizeReply>("finalize", bytes);
    let _ = decode_reply::<StateBlob>("save_state", bytes);
}

fn sample_advance(values: Vec<f64>) -> Advance {
    Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window: 4,
        iteration: 2,
        t: 0.1,
        dt: 0.01,
        fields: vec![Field::new("force", 3, values)],
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        all_decoders(&bytes);
    }

    #[test]
    fn mutated_requests_never_panic_and_errors_are_protocol(
        values in proptest::collection::vec(-1e6f64..1e6, 0..30),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = encode(&sample_advance(values)).expect("encode");
        for (i, b) in flips {
            let k = i.index(bytes.len());
            bytes[k] = b;
        }
        let n = cut.index(bytes.len() + 1);
        bytes.truncate(n.max(1));
        all_decoders(&bytes);
        if let Err(e) = decode_request::<Advance>("advance", &bytes) {
            prop_assert_eq!(e.kind, ErrorKind::Protocol);
            prop_assert!(e.message.contains("advance"), "{}", e.message);
        }
    }

    #[test]
    fn valid_requests_round_trip(values in proptest::collection::vec(any::<f64>(), 0..50)) {
        let a = sample_advance(values);
        let back: Advance = decode_request("advance", &encode(&a).expect("encode")).expect("decode");
        // bit-exact, NaN payloads included
        let bits = |x: &Advance| x.fields[0].values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(&back), bits(&a));
        let reply = AdvanceReply {
            series: Vec::new(),
            version: PROTOCOL_VERSION,
            fields: a.fields.clone(),
            dt_next: f64::INFINITY,
            probes: vec![],
            substeps: 1,
            stats: vec![("x".into(), 1.0)],
        };
        let r: AdvanceReply = decode_reply("advance", &encode_ok(&reply).expect("encode")).expect("decode");
        prop_assert_eq!(r.fields[0].values.len(), a.fields[0].values.len());
        prop_assert!(r.dt_next.is_infinite());
    }
}

/// A MessagePack value, to build structurally valid but arbitrary bodies.
#[derive(Clone, Debug)]
enum V {
    Nil,
    Bool(bool),
    Int(i64),
    UInt(u64),
    F64(f64),
    Str(String),
    Bin(Vec<u8>),
    Arr(Vec<V>),
    Map(Vec<(String, V)>),
}

impl serde::Serialize for V {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::{SerializeMap, SerializeSeq};
        match self {
            V::Nil => s.serialize_unit(),
            V::Bool(b) => s.serialize_bool(*b),
            V::Int(i) => s.serialize_i64(*i),
            V::UInt(u) => s.serialize_u64(*u),
            V::F64(x) => s.serialize_f64(*x),
            V::Str(t) => s.serialize_str(t),
            V::Bin(b) => s.serialize_bytes(b),
            V::Arr(a) => {
                let mut q = s.serialize_seq(Some(a.len()))?;
                for e in a {
                    q.serialize_element(e)?;
                }
                q.end()
            }
            V::Map(m) => {
                let mut q = s.serialize_map(Some(m.len()))?;
                for (k, e) in m {
                    q.serialize_entry(k, e)?;
                }
                q.end()
            }
        }
    }
}

/// The field names of the protocol, so that random maps hit real fields.
const NAMES: &[&str] = &[
    "version",
    "from",
    "scene",
    "threads",
    "window",
    "iteration",
    "t",
    "dt",
    "fields",
    "name",
    "components",
    "values",
    "mesh",
    "points",
    "normals",
    "areas",
    "probes",
    "dt_max",
    "dt_next",
    "substeps",
    "stats",
    "quads",
    "scalars",
    "state",
    "summary",
    "ok",
    "body",
    "error",
    "kind",
    "message",
    "role",
    "capabilities",
];

fn value() -> impl Strategy<Value = V> {
    let leaf = prop_oneof![
        Just(V::Nil),
        any::<bool>().prop_map(V::Bool),
        any::<i64>().prop_map(V::Int),
        any::<u64>().prop_map(V::UInt),
        any::<f64>().prop_map(V::F64),
        prop_oneof![
            Just("structure".to_string()),
            Just("fluid".to_string()),
            ".{0,8}"
        ]
        .prop_map(V::Str),
        proptest::collection::vec(any::<u8>(), 0..40).prop_map(V::Bin),
    ];
    leaf.prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6).prop_map(V::Arr),
            proptest::collection::vec(
                (prop::sample::select(NAMES).prop_map(str::to_string), inner),
                0..8
            )
            .prop_map(V::Map),
        ]
    })
}

/// `version: v` plus arbitrary protocol-named fields.
fn body_with_version(v: u32) -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(
        (
            prop::sample::select(NAMES).prop_map(str::to_string),
            value(),
        ),
        0..8,
    )
    .prop_map(move |mut fields| {
        fields.retain(|(k, _)| k != "version");
        fields.insert(0, ("version".to_string(), V::UInt(v as u64)));
        rmp_serde::to_vec_named(&V::Map(fields)).unwrap_or_default()
    })
}

/// Declared lengths far beyond the payload: an array, a map, a str and a bin
/// header of 2^32 - 1 entries with a few bytes after them.
fn length_bombs() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for header in [0xdd_u8, 0xdf, 0xdb, 0xc6] {
        let mut b = vec![0xff; 4];
        b.insert(0, header);
        b.extend_from_slice(&[0x01, 0x02, 0x03]);
        out.push(b);
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// Any map of protocol-named fields of any type, as a request or a
    /// reply, never panics; a request error is `protocol` and names the verb.
    #[test]
    fn structured_bodies_never_panic(v in value()) {
        let bytes = rmp_serde::to_vec_named(&v).unwrap_or_default();
        all_decoders(&bytes);
        for verb in ["hello", "configure", "advance", "load_state"] {
            let e = match verb {
                "hello" => decode_request::<Hello>(verb, &bytes).err(),
                "configure" => decode_request::<Configure>(verb, &bytes).err(),
                "advance" => decode_request::<Advance>(verb, &bytes).err(),
                _ => decode_request::<StateBlob>(verb, &bytes).err(),
            };
            if let Some(e) = e {
                prop_assert_eq!(e.kind, ErrorKind::Protocol);
                prop_assert!(e.message.contains(verb), "{}", e.message);
            }
        }
    }

    /// A body of another version is refused naming both versions, whatever
    /// its other fields are (PROTOCOL.md section 8).
    #[test]
    fn another_version_is_named_whatever_the_shape(
        (theirs, bytes) in any::<u32>()
            .prop_filter("not ours", |v| *v != PROTOCOL_VERSION)
            .prop_flat_map(|v| (Just(v), body_with_version(v))),
    ) {
        for e in [
            decode_request::<Hello>("hello", &bytes).err(),
            decode_request::<Configure>("configure", &bytes).err(),
            decode_request::<Advance>("advance", &bytes).err(),
            decode_request::<Empty>("finalize", &bytes).err(),
            decode_request::<StateBlob>("load_state", &bytes).err(),
        ] {
            let e = e.ok_or_else(|| TestCaseError::fail("a body of another version was accepted"))?;
            prop_assert_eq!(e.kind, ErrorKind::Protocol);
            prop_assert!(e.message.contains(&format!("version {theirs}")), "{}", e.message);
            prop_assert!(e.message.contains(&format!("version {PROTOCOL_VERSION}")), "{}", e.message);
        }
    }

    /// Mutated reply envelopes of every type, success and failure, never
    /// panic and always give a message.
    #[test]
    fn mutated_replies_never_panic(
        which in 0..4usize,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = match which {
            0 => encode_ok(&HelloReply {
                version: PROTOCOL_VERSION,
                role: proto::Role::Structure,
                name: "s".into(),
                capabilities: vec!["checkpoint".into()],
            }),
            1 => encode_ok(&ConfigureReply {
                sensors: Vec::new(),
                version: PROTOCOL_VERSION,
                mesh: proto::InterfaceMesh {
                    points: vec![[0.0, 1.0, 2.0]; 3],
                    normals: vec![[0.0, 0.0, 1.0]; 3],
                    areas: vec![0.5; 3],
                    parts: Vec::new(),
..Default::default()
                },
                probes: vec!["p".into()],
                dt_max: f64::INFINITY,
            }),
            2 => encode_ok(&StateBlob { version: PROTOCOL_VERSION, state: vec![7; 20] }),
            _ => proto::codec::encode_error(&proto::ParticipantError::config("bad key fluid.dt")),
        }
        .expect("encode");
        for (i, b) in flips {
            let k = i.index(bytes.len());
            bytes[k] = b;
        }
        bytes.truncate(cut.index(bytes.len() + 1));
        all_decoders(&bytes);
        if let Err(e) = decode_reply::<ConfigureReply>("configure", &bytes) {
            prop_assert!(!e.message.is_empty());
        }
    }
}

/// Declared lengths of 2^32 - 1 with a short payload are errors, at once
/// (no allocation of the declared size), wherever they appear.
#[test]
fn huge_declared_lengths_are_refused_quickly() {
    let start = std::time::Instant::now();
    let prefix = rmp_serde::to_vec_named(&V::Map(vec![
        ("version".into(), V::UInt(PROTOCOL_VERSION as u64)),
        ("window".into(), V::UInt(0)),
    ]))
    .expect("encode");
    for bomb in length_bombs() {
        all_decoders(&bomb);
        assert!(decode_request::<Advance>("advance", &bomb).is_err());
        // inside a map: {version, window, fields: <bomb>} (map header patched to 3 entries)
        let mut b = prefix.clone();
        b[0] = 0x83;
        b.extend(rmp_serde::to_vec(&"fields").expect("encode"));
        b.extend(&bomb);
        all_decoders(&b);
        let e = decode_request::<Advance>("advance", &b).expect_err("a truncated body decoded");
        assert_eq!(e.kind, ErrorKind::Protocol, "{}", e.message);
        // as the `values` of a field
        let field = rmp_serde::to_vec_named(&V::Map(vec![
            ("name".into(), V::Str("force".into())),
            ("components".into(), V::UInt(3)),
        ]))
        .expect("encode");
        let mut f = vec![0x83];
        f.extend(&field[1..]);
        f.extend(rmp_serde::to_vec(&"values").expect("encode"));
        f.extend(&bomb);
        let mut body = prefix.clone();
        body[0] = 0x83;
        body.extend(rmp_serde::to_vec(&"fields").expect("encode"));
        body.push(0x91); // an array of one field
        body.extend(&f);
        all_decoders(&body);
        assert!(decode_request::<Advance>("advance", &body).is_err());
    }
    assert!(
        start.elapsed() < std::time::Duration::from_secs(2),
        "took {:?}",
        start.elapsed()
    );
}

// ---------------------------------------------------------------------------
// Valid envelopes with one field made wrong: its type, its length, or a
// NaN/inf in it. Every mutation of every node of every message type is
// enumerated (nothing is sampled, so the test is deterministic and fails
// only on a defect). Each must give an error whose message names the field
// by its path (`AdvanceReply.fields[0].values[3]`), from the decoder or
// from the check the coupler runs on the decoded reply (`proto::check`),
// or, where the protocol puts no constraint (a NaN probe value, one more
// capability), decode; none may panic.

use proto::check;
use proto::{ParticipantError, Role};

impl<'de> serde::Deserialize<'de> for V {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<V, D::Error> {
        use serde::de::{MapAccess, SeqAccess, Visitor};
        struct Any;
        impl<'de> Visitor<'de> for Any {
            type Value = V;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a MessagePack value")
            }
            fn visit_unit<E>(self) -> Result<V, E> {
                Ok(V::Nil)
            }
            fn visit_none<E>(self) -> Result<V, E> {
                Ok(V::Nil)
            }
            fn visit_bool<E>(self, b: bool) -> Result<V, E> {
                Ok(V::Bool(b))
            }
            fn visit_i64<E>(self, i: i64) -> Result<V, E> {
                Ok(V::Int(i))
            }
            fn visit_u64<E>(self, u: u64) -> Result<V, E> {
                Ok(V::UInt(u))
            }
            fn visit_f64<E>(self, x: f64) -> Result<V, E> {
                Ok(V::F64(x))
            }
            fn visit_str<E>(self, s: &str) -> Result<V, E> {
                Ok(V::Str(s.to_string()))
            }
            fn visit_bytes<E>(self, b: &[u8]) -> Result<V, E> {
                Ok(V::Bin(b.to_vec()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<V, A::Error> {
                let mut out = Vec::new();
                while let Some(e) = a.next_element()? {
                    out.push(e);
                }
                Ok(V::Arr(out))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<V, A::Error> {
                let mut out = Vec::new();
                while let Some(e) = a.next_entry::<String, V>()? {
                    out.push(e);
                }
                Ok(V::Map(out))
            }
        }
        d.deserialize_any(Any)
    }
}

/// Interface points of every sample message.
const N: usize = 4;

/// One valid message, encoded, and how the coupler (or a node) reads it.
struct Case {
    /// The message type: the root of the paths in error messages.
    root: &'static str,
    /// A reply: `{"ok": true, "body": <message>}`.
    reply: bool,
    bytes: Vec<u8>,
    /// The names of the fields of `fields` that the reader checks
    /// against the mesh (outputs of a reply, inputs of a request).
    exchanged: &'static [&'static str],
    /// Decode, then the check the reader runs on the decoded message.
    read: fn(&[u8]) -> Result<(), ParticipantError>,
}

fn ramp(n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|i| scale * (i as f64 + 1.0)).collect()
}

fn mesh() -> proto::InterfaceMesh {
    proto::InterfaceMesh {
        points: (0..N).map(|i| [i as f64, 0.5, 0.0]).collect(),
        normals: vec![[0.0, 0.0, 1.0]; N],
        areas: vec![0.25; N],
        parts: Vec::new(),
        ..Default::default()
    }
}

fn advance_reply(fields: Vec<Field>, series: Vec<f64>) -> AdvanceReply {
    AdvanceReply {
        version: PROTOCOL_VERSION,
        fields,
        dt_next: 2e-3,
        probes: vec![0.5, -1.5],
        substeps: 3,
        stats: vec![
            ("kinetic_energy".into(), 1.0),
            ("strain_energy".into(), 2.0),
        ],
        series,
    }
}

/// `values` of every field written as an array of numbers instead of a bin
/// (PROTOCOL.md allows both).
fn values_as_lists(v: &mut V) {
    match v {
        V::Map(m) => {
            for (k, e) in m.iter_mut() {
                match e {
                    V::Bin(b) if k == "values" => {
                        let list = b
                            .chunks_exact(8)
                            .map(|c| {
                                let mut a = [0u8; 8];
                                a.copy_from_slice(c);
                                V::F64(f64::from_le_bytes(a))
                            })
                            .collect();
                        *e = V::Arr(list);
                    }
                    _ => values_as_lists(e),
                }
            }
        }
        V::Arr(a) => a.iter_mut().for_each(values_as_lists),
        _ => {}
    }
}

fn with_lists(bytes: &[u8]) -> Vec<u8> {
    let mut v: V = rmp_serde::from_slice(bytes).expect("a valid message reads as a value");
    values_as_lists(&mut v);
    rmp_serde::to_vec_named(&v).expect("encode")
}

fn cases() -> Vec<Case> {
    let req = |m: &dyn erased::Enc| m.enc(false);
    let rep = |m: &dyn erased::Enc| m.enc(true);
    let structure_reply = rep(&advance_reply(
        vec![
            Field::new("displacement", 3, ramp(3 * N, 1e-3)),
            Field::new("velocity", 3, ramp(3 * N, -1e-2)),
            Field::new("own_diagnostic", 2, ramp(5, 1.0)),
        ],
        vec![],
    ));
    let fluid_reply = rep(&advance_reply(
        vec![Field::new("pressure", 1, ramp(N, 100.0))],
        vec![0.001, 10.0, 20.0, 0.002, 11.0, 21.0],
    ));
    let force = Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window: 5,
        iteration: 1,
        t: 0.25,
        dt: 1e-3,
        fields: vec![Field::new("force", 3, ramp(3 * N, 2.0))],
    };
    let wall = Advance {
        defer: true,
        checkpoint: None,
        fields: vec![
            Field::new("displacement", 3, ramp(3 * N, 1e-3)),
            Field::new("velocity", 3, ramp(3 * N, 1e-2)),
        ],
        ..force.clone()
    };
    fn structure_out(b: &[u8]) -> Result<(), ParticipantError> {
        let r = decode_reply::<AdvanceReply>("advance", b)?;
        check::advance_reply(Role::Structure, &r, Some(N))
    }
    fn fluid_out(b: &[u8]) -> Result<(), ParticipantError> {
        let r = decode_reply::<AdvanceReply>("advance", b)?;
        check::advance_reply(Role::Fluid, &r, Some(N))
    }
    fn structure_in(b: &[u8]) -> Result<(), ParticipantError> {
        let r = decode_request::<Advance>("advance", b)?;
        check::advance_request(Role::Structure, &r, Some(N))
    }
    fn fluid_in(b: &[u8]) -> Result<(), ParticipantError> {
        let r = decode_request::<Advance>("advance", b)?;
        check::advance_request(Role::Fluid, &r, Some(N))
    }
    vec![
        Case {
            root: "Hello",
            reply: false,
            bytes: req(&Hello {
                version: PROTOCOL_VERSION,
                from: "coupler".into(),
            }),
            exchanged: &[],
            read: |b| decode_request::<Hello>("hello", b).map(drop),
        },
        Case {
            root: "Configure",
            reply: false,
            bytes: req(&Configure {
                version: PROTOCOL_VERSION,
                scene: "[run]\nend_time = 1.0\n".into(),
                threads: 2,
            }),
            exchanged: &[],
            read: |b| decode_request::<Configure>("configure", b).map(drop),
        },
        Case {
            root: "Advance",
            reply: false,
            bytes: req(&force),
            exchanged: &["force"],
            read: structure_in,
        },
        Case {
            root: "Advance",
            reply: false,
            bytes: with_lists(&req(&wall)),
            exchanged: &["displacement", "velocity"],
            read: fluid_in,
        },
        Case {
            root: "Empty",
            reply: false,
            bytes: req(&Empty::default()),
            exchanged: &[],
            read: |b| decode_request::<Empty>("finalize", b).map(drop),
        },
        Case {
            root: "StateBlob",
            reply: false,
            bytes: req(&StateBlob {
                version: PROTOCOL_VERSION,
                state: vec![1, 2, 3, 250],
            }),
            exchanged: &[],
            read: |b| decode_request::<StateBlob>("load_state", b).map(drop),
        },
        Case {
            root: "HelloReply",
            reply: true,
            bytes: rep(&HelloReply {
                version: PROTOCOL_VERSION,
                role: Role::Structure,
                name: "structure-node 0.1.0".into(),
                capabilities: vec!["checkpoint".into(), "snapshot".into()],
            }),
            exchanged: &[],
            read: |b| decode_reply::<HelloReply>("hello", b).map(drop),
        },
        Case {
            root: "ConfigureReply",
            reply: true,
            bytes: rep(&ConfigureReply {
                version: PROTOCOL_VERSION,
                mesh: mesh(),
                probes: vec!["A".into(), "B".into()],
                dt_max: 1e-3,
                sensors: vec!["P1".into(), "P2".into()],
            }),
            exchanged: &[],
            read: |b| {
                let r = decode_reply::<ConfigureReply>("configure", b)?;
                check::configure_reply(&r)
            },
        },
        Case {
            root: "AdvanceReply",
            reply: true,
            bytes: structure_reply.clone(),
            exchanged: &["displacement", "velocity"],
            read: structure_out,
        },
        Case {
            root: "AdvanceReply",
            reply: true,
            bytes: with_lists(&structure_reply),
            exchanged: &["displacement", "velocity"],
            read: structure_out,
        },
        Case {
            root: "AdvanceReply",
            reply: true,
            bytes: fluid_reply.clone(),
            exchanged: &["pressure"],
            read: fluid_out,
        },
        Case {
            root: "AdvanceReply",
            reply: true,
            bytes: with_lists(&fluid_reply),
            exchanged: &["pressure"],
            read: fluid_out,
        },
        Case {
            root: "Snapshot",
            reply: true,
            bytes: rep(&Snapshot {
                version: PROTOCOL_VERSION,
                t: 0.5,
                points: mesh().points,
                quads: vec![[0, 1, 3, 2]],
                scalars: vec![Field::new("von_mises", 1, ramp(N, 1e6))],
            }),
            exchanged: &[],
            read: |b| decode_reply::<Snapshot>("snapshot", b).map(drop),
        },
        Case {
            root: "FinalizeReply",
            reply: true,
            bytes: rep(&FinalizeReply {
                version: PROTOCOL_VERSION,
                summary: vec![("steps".into(), 10.0), ("busy_advance_s".into(), 0.5)],
            }),
            exchanged: &[],
            read: |b| decode_reply::<FinalizeReply>("finalize", b).map(drop),
        },
        Case {
            root: "Empty",
            reply: true,
            bytes: rep(&Empty::default()),
            exchanged: &[],
            read: |b| decode_reply::<Empty>("read_checkpoint", b).map(drop),
        },
        Case {
            root: "StateBlob",
            reply: true,
            bytes: rep(&StateBlob {
                version: PROTOCOL_VERSION,
                state: vec![9; 12],
            }),
            exchanged: &[],
            read: |b| decode_reply::<StateBlob>("save_state", b).map(drop),
        },
    ]
}

/// Encoding of the sample messages without naming each type.
mod erased {
    pub trait Enc {
        fn enc(&self, reply: bool) -> Vec<u8>;
    }
    impl<T: serde::Serialize> Enc for T {
        fn enc(&self, reply: bool) -> Vec<u8> {
            if reply {
                proto::codec::encode_ok(self).expect("encode")
            } else {
                proto::codec::encode(self).expect("encode")
            }
        }
    }
}

/// One step of a path into a value.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// A path as the decoder writes it: `AdvanceReply.fields[0].values[3]`.
fn path_text(root: &str, path: &[Step]) -> String {
    let mut s = root.to_string();
    for p in path {
        match p {
            Step::Key(k) => s.push_str(&format!(".{k}")),
            Step::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn get_mut<'a>(v: &'a mut V, path: &[Step]) -> &'a mut V {
    let Some((first, rest)) = path.split_first() else {
        return v;
    };
    let next = match (v, first) {
        (V::Map(m), Step::Key(k)) => m.iter_mut().find(|(n, _)| n == k).map(|(_, e)| e),
        (V::Arr(a), Step::Index(i)) => a.get_mut(*i),
        _ => None,
    };
    match next {
        Some(n) => get_mut(n, rest),
        None => panic!("no node at {path:?}"),
    }
}

fn get<'a>(v: &'a V, path: &[Step]) -> Option<&'a V> {
    let Some((first, rest)) = path.split_first() else {
        return Some(v);
    };
    let next = match (v, first) {
        (V::Map(m), Step::Key(k)) => m.iter().find(|(n, _)| n == k).map(|(_, e)| e),
        (V::Arr(a), Step::Index(i)) => a.get(*i),
        _ => None,
    }?;
    get(next, rest)
}

/// Every node below `v` (not `v` itself), with its path.
fn nodes(v: &V, path: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match v {
        V::Map(m) => {
            for (k, e) in m {
                path.push(Step::Key(k.clone()));
                out.push(path.clone());
                nodes(e, path, out);
                path.pop();
            }
        }
        V::Arr(a) => {
            for (i, e) in a.iter().enumerate() {
                path.push(Step::Index(i));
                out.push(path.clone());
                nodes(e, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

/// Values of another type than `v`'s that its field can never take (an
/// integer is a valid f64, a bin a valid str, a str or an array a valid
/// `bytes`, an array a valid `f64s`: those are left out).
fn wrong_types(v: &V, key: Option<&str>) -> Vec<V> {
    let s = || V::Str("wrong".into());
    let map = || V::Map(vec![("x".into(), V::UInt(1))]);
    match v {
        V::UInt(_) | V::Int(_) => vec![
            s(),
            V::Bool(true),
            V::F64(0.5),
            V::Int(-1),
            V::Nil,
            V::Arr(vec![]),
            map(),
        ],
        V::F64(_) => vec![s(), V::Bool(true), V::Nil, V::Arr(vec![]), map()],
        V::Str(_) => vec![
            V::UInt(7),
            V::Bool(true),
            V::F64(0.5),
            V::Nil,
            V::Arr(vec![]),
            map(),
        ],
        V::Bin(_) if key == Some("values") => {
            vec![V::UInt(7), V::Bool(true), V::F64(0.5), s(), V::Nil, map()]
        }
        V::Bin(_) => vec![V::UInt(7), V::Bool(true), V::F64(0.5), V::Nil, map()],
        V::Bool(_) => vec![V::UInt(1), s(), V::F64(0.5), V::Nil, V::Arr(vec![]), map()],
        V::Arr(_) => vec![V::UInt(7), V::Bool(true), V::F64(0.5), s(), V::Nil, map()],
        V::Map(_) => vec![V::UInt(7), V::Bool(true), V::F64(0.5), s(), V::Nil],
        V::Nil => vec![],
    }
}

/// What a mutated message must give.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Expect {
    /// An error of this kind whose message has the path (and, for an
    /// exchanged field, its name).
    Refused(ErrorKind),
    /// A `protocol` error of the decoder, whose message has the path.
    Decode,
    /// Decodes and passes the reader's check: the protocol does not
    /// constrain it.
    Accepted,
}

/// A mutated body of `case` put back into its envelope, read.
struct Mutant<'a> {
    case: &'a Case,
    body: V,
}

impl Mutant<'_> {
    fn bytes(&self) -> Vec<u8> {
        let v = if self.case.reply {
            V::Map(vec![
                ("ok".into(), V::Bool(true)),
                ("body".into(), self.body.clone()),
            ])
        } else {
            self.body.clone()
        };
        rmp_serde::to_vec_named(&v).expect("encode")
    }

    /// Read it and compare with `expect`; `path` must be named, and `name`
    /// (the exchanged field's) when given.
    fn check(&self, what: &str, path: &str, name: Option<&str>, expect: Expect) {
        let bytes = self.bytes();
        let read = self.case.read;
        let got = std::panic::catch_unwind(|| read(&bytes))
            .unwrap_or_else(|_| panic!("{what}: the reader panicked"));
        let (expect, name) = match expect {
            Expect::Decode => (Expect::Refused(ErrorKind::Protocol), None),
            e => (e, name),
        };
        match (expect, got) {
            (Expect::Accepted, Ok(())) => {}
            (Expect::Decode, _) => unreachable!("mapped above"),
            (Expect::Accepted, Err(e)) => {
                panic!("{what}: refused, but the protocol allows it: {e}")
            }
            (Expect::Refused(kind), Ok(())) => {
                panic!("{what}: accepted, expected a {kind:?} error")
            }
            (Expect::Refused(kind), Err(e)) => {
                assert_eq!(e.kind, kind, "{what}: {}", e.message);
                assert!(
                    e.message.contains(path),
                    "{what}: the message does not name `{path}`: {}",
                    e.message
                );
                if let Some(n) = name {
                    assert!(
                        e.message.contains(&format!("`{n}`")),
                        "{what}: the message does not name the field `{n}`: {}",
                        e.message
                    );
                }
            }
        }
    }
}

/// The message body of a case, as a value, checked to be the bytes it was
/// encoded to.
fn body_of(case: &Case) -> V {
    let v: V = rmp_serde::from_slice(&case.bytes).expect("a valid message reads as a value");
    assert_eq!(
        rmp_serde::to_vec_named(&v).expect("encode"),
        case.bytes,
        "{}: the value does not re-encode to the same bytes",
        case.root
    );
    (case.read)(&case.bytes).unwrap_or_else(|e| panic!("{}: the valid message: {e}", case.root));
    if !case.reply {
        return v;
    }
    match v {
        V::Map(mut m) => {
            let i = m
                .iter()
                .position(|(k, _)| k == "body")
                .expect("an ok envelope has a body");
            m.swap_remove(i).1
        }
        _ => panic!("{}: the envelope is not a map", case.root),
    }
}

/// The name of the exchanged field whose `values` `path` is in (a path
/// `fields[i].values...`), if it is one the reader checks.
fn exchanged_field(case: &Case, body: &V, path: &[Step]) -> Option<&'static str> {
    let (Some(Step::Key(f)), Some(Step::Index(i)), Some(Step::Key(values))) =
        (path.first(), path.get(1), path.get(2))
    else {
        return None;
    };
    if f != "fields" || values != "values" {
        return None;
    }
    let name = get(
        body,
        &[
            Step::Key("fields".into()),
            Step::Index(*i),
            Step::Key("name".into()),
        ],
    )?;
    match name {
        V::Str(n) => case.exchanged.iter().copied().find(|e| e == n),
        _ => None,
    }
}

fn key_of(path: &[Step]) -> Option<&str> {
    match path.last() {
        Some(Step::Key(k)) => Some(k.as_str()),
        _ => None,
    }
}

/// Arrays of a fixed length: a vec3 of the mesh or a snapshot, a quad, a
/// (name, value) pair.
fn fixed_length(root: &str, path: &[Step]) -> bool {
    let parent = path.len().checked_sub(2).and_then(|i| match &path[i] {
        Step::Key(k) => Some(k.as_str()),
        _ => None,
    });
    matches!(path.last(), Some(Step::Index(_)))
        && match parent {
            Some("points" | "normals") => true,
            Some("quads") => root == "Snapshot",
            Some("stats" | "summary") => true,
            _ => false,
        }
}

/// (a) Every field, at every depth, with a value of a wrong type: refused
/// by the decoder, naming the field's path.
#[test]
fn every_field_of_a_wrong_type_is_named() {
    let mut tried = 0;
    for case in cases() {
        let body = body_of(&case);
        let mut paths = Vec::new();
        nodes(&body, &mut Vec::new(), &mut paths);
        for path in paths {
            let original = get(&body, &path).cloned().unwrap_or(V::Nil);
            let p = path_text(case.root, &path);
            for wrong in wrong_types(&original, key_of(&path)) {
                let mut m = Mutant {
                    case: &case,
                    body: body.clone(),
                };
                *get_mut(&mut m.body, &path) = wrong.clone();
                let what = format!("{p} = {wrong:?}");
                m.check(&what, &p, None, Expect::Refused(ErrorKind::Protocol));
                tried += 1;
            }
        }
        if case.reply {
            // The envelope's own `ok`.
            for wrong in wrong_types(&V::Bool(true), None) {
                let v = V::Map(vec![
                    ("ok".into(), wrong.clone()),
                    ("body".into(), body.clone()),
                ]);
                let bytes = rmp_serde::to_vec_named(&v).expect("encode");
                let e = (case.read)(&bytes).expect_err("a wrongly typed `ok` was accepted");
                assert!(e.message.contains("envelope.ok"), "{}", e.message);
            }
        }
    }
    assert!(tried > 500, "only {tried} mutations");
}

/// The brief's own example, to the letter: an element of `values` that is a
/// string.
#[test]
fn a_string_among_the_values_is_named_to_the_element() {
    let case = cases()
        .into_iter()
        .find(|c| c.root == "AdvanceReply" && !c.bytes.windows(2).any(|w| w == [0xc4, 96]))
        .expect("the structure reply with lists");
    let mut body = body_of(&case);
    let path = [
        Step::Key("fields".into()),
        Step::Index(0),
        Step::Key("values".into()),
        Step::Index(3),
    ];
    *get_mut(&mut body, &path) = V::Str("x".into());
    let bytes = Mutant { case: &case, body }.bytes();
    let e = decode_reply::<AdvanceReply>("advance", &bytes).unwrap_err();
    assert_eq!(
        e.message,
        "malformed advance reply: AdvanceReply.fields[0].values[3]: invalid type: string \
         (MessagePack marker FixStr(1))"
    );
}

/// (b) Every array and bin one element shorter and one longer: refused,
/// naming it, where its length is fixed (a vec3, a quad, a pair), where the
/// reader checks it (the mesh's three lists, the exchanged fields against
/// the mesh), and for a `values` bin cut to a length that is not whole f64s;
/// accepted where the protocol gives no length (capabilities, probes, stats,
/// series, a snapshot's lists, a state blob).
#[test]
fn every_array_shortened_or_lengthened_is_refused_where_its_length_is_fixed() {
    let mut refused = 0;
    for case in cases() {
        let body = body_of(&case);
        let mut paths = Vec::new();
        nodes(&body, &mut Vec::new(), &mut paths);
        for path in paths {
            let original = get(&body, &path).cloned().unwrap_or(V::Nil);
            let p = path_text(case.root, &path);
            let exchanged = exchanged_field(&case, &body, &path).filter(|_| path.len() == 3);
            let mesh_list = case.root == "ConfigureReply"
                && path.len() == 2
                && matches!(&path[0], Step::Key(k) if k == "mesh");
            let checked = exchanged.is_some() || mesh_list;
            let mut variants: Vec<(String, V, Expect)> = Vec::new();
            match &original {
                V::Arr(a) => {
                    let expect = if fixed_length(case.root, &path) {
                        Expect::Decode
                    } else if checked {
                        Expect::Refused(ErrorKind::Protocol)
                    } else {
                        Expect::Accepted
                    };
                    if let Some(last) = a.last() {
                        let mut longer = a.clone();
                        longer.push(last.clone());
                        variants.push(("one longer".into(), V::Arr(longer), expect));
                        variants.push((
                            "one shorter".into(),
                            V::Arr(a[..a.len() - 1].to_vec()),
                            expect,
                        ));
                    }
                }
                V::Bin(b) if key_of(&path) == Some("values") && b.len() >= 8 => {
                    let expect = if checked {
                        Expect::Refused(ErrorKind::Protocol)
                    } else {
                        Expect::Accepted
                    };
                    let mut longer = b.clone();
                    longer.extend_from_slice(&b[b.len() - 8..]);
                    variants.push(("one f64 longer".into(), V::Bin(longer), expect));
                    variants.push((
                        "one f64 shorter".into(),
                        V::Bin(b[..b.len() - 8].to_vec()),
                        expect,
                    ));
                    variants.push((
                        "one byte shorter".into(),
                        V::Bin(b[..b.len() - 1].to_vec()),
                        // the decoder's error: it does not know the name yet
                        Expect::Decode,
                    ));
                }
                V::Bin(b) if !b.is_empty() => {
                    variants.push((
                        "one byte shorter".into(),
                        V::Bin(b[..b.len() - 1].to_vec()),
                        Expect::Accepted,
                    ));
                }
                _ => {}
            }
            for (how, v, expect) in variants {
                let mut m = Mutant {
                    case: &case,
                    body: body.clone(),
                };
                *get_mut(&mut m.body, &path) = v;
                if expect != Expect::Accepted {
                    refused += 1;
                }
                m.check(&format!("{p} {how}"), &p, exchanged, expect);
            }
        }
    }
    assert!(refused > 40, "only {refused} refusals");
}

/// (c) NaN, inf and -inf in every float, in float arrays and in `values`:
/// refused as `numerical`, naming the element and the field, in the
/// exchanged fields and the mesh; `dt_max` may be inf but not NaN or -inf;
/// accepted elsewhere (a probe, a stat, `dt_next`: the coupler does not
/// feed them back into the coupling).
#[test]
fn nan_and_inf_are_refused_in_the_exchanged_fields_and_the_mesh() {
    let mut refused = 0;
    for case in cases() {
        let body = body_of(&case);
        let mut paths = Vec::new();
        nodes(&body, &mut Vec::new(), &mut paths);
        for path in paths {
            let original = get(&body, &path).cloned().unwrap_or(V::Nil);
            let exchanged = exchanged_field(&case, &body, &path);
            let in_mesh = case.root == "ConfigureReply"
                && matches!(path.first(), Some(Step::Key(k)) if k == "mesh");
            // (element path, value replaced, where)
            let mut sites: Vec<(Vec<Step>, Option<usize>)> = Vec::new();
            match &original {
                V::F64(_) => sites.push((path.clone(), None)),
                V::Bin(b) if key_of(&path) == Some("values") => {
                    for k in 0..b.len() / 8 {
                        sites.push((path.clone(), Some(k)));
                    }
                }
                _ => {}
            }
            for (site, k) in sites {
                let mut elem = site.clone();
                if let Some(k) = k {
                    elem.push(Step::Index(k));
                }
                let p = path_text(case.root, &elem);
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut m = Mutant {
                        case: &case,
                        body: body.clone(),
                    };
                    let node = get_mut(&mut m.body, &site);
                    match (node, k) {
                        (V::Bin(b), Some(k)) => {
                            b[8 * k..8 * k + 8].copy_from_slice(&bad.to_le_bytes())
                        }
                        (n, _) => *n = V::F64(bad),
                    }
                    let dt_max = case.root == "ConfigureReply" && p == "ConfigureReply.dt_max";
                    let expect = if exchanged.is_some() || in_mesh || (dt_max && bad.is_nan()) {
                        Expect::Refused(ErrorKind::Numerical)
                    } else if dt_max && bad < 0.0 {
                        Expect::Refused(ErrorKind::Protocol)
                    } else {
                        Expect::Accepted
                    };
                    if expect != Expect::Accepted {
                        refused += 1;
                    }
                    m.check(&format!("{p} = {bad}"), &p, exchanged, expect);
                }
            }
        }
    }
    assert!(refused > 100, "only {refused} refusals");
}

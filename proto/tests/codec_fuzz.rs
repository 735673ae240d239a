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

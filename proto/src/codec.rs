//! MessagePack codec and the reply envelope.
//!
//! Requests are the bare message body (a MessagePack map with named fields,
//! written by `rmp_serde::to_vec_named`). Every reply is an envelope map:
//!
//! - success: `{"ok": true, "body": <reply body>}`
//! - failure: `{"ok": false, "error": {"version": u32, "kind": str, "message": str}}`
//!
//! Decoding never panics: a body that is not MessagePack, lacks a field, or
//! carries another protocol version gives an error naming what is wrong. A
//! field of the wrong type or shape is named by its path from the message
//! type, e.g. ``AdvanceReply.fields[0].values[3]: invalid type: boolean
//! `true`, expected f64`` or `ConfigureReply.mesh.points[2]: invalid length
//! 2, expected an array of length 3` (the path is found by decoding once
//! more, with `serde_path_to_error`, only when the plain decode has failed).

use std::fmt::Write as _;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_path_to_error::Segment;

use crate::{ErrorKind, ParticipantError, Versioned, PROTOCOL_VERSION};

/// Encoding or decoding failed.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error("cannot encode {what}: {message}")]
    Encode { what: &'static str, message: String },
    #[error("cannot decode {what}: {message}")]
    Decode { what: String, message: String },
}

/// Encode a message as a MessagePack map with named fields.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CodecError> {
    rmp_serde::to_vec_named(msg).map_err(|e| CodecError::Encode {
        what: std::any::type_name::<T>(),
        message: e.to_string(),
    })
}

/// Decode a MessagePack body. The error names the path of the field that
/// failed (`Field.values: a bin of f64 must ...`).
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    let what = type_name::<T>();
    decode_located(bytes, &what, false).map_err(|message| CodecError::Decode { what, message })
}

/// A type's name without its module paths: `Vec<Field>`, `AdvanceReply`.
fn type_name<T>() -> String {
    let full = std::any::type_name::<T>();
    let mut out = String::with_capacity(full.len());
    let mut word = String::new();
    let mut chars = full.chars().peekable();
    while let Some(c) = chars.next() {
        if c == ':' && chars.peek() == Some(&':') {
            chars.next();
            word.clear();
        } else if c.is_alphanumeric() || c == '_' {
            word.push(c);
        } else {
            out.push_str(&word);
            word.clear();
            out.push(c);
        }
    }
    out.push_str(&word);
    out
}

/// Decode `bytes` as `T`; on failure, the path of the offending field from
/// `root` and what is wrong with it. `envelope`: `T` is a reply envelope,
/// whose `body` is named `root` and whose own fields `envelope.<key>`.
fn decode_located<T: DeserializeOwned>(
    bytes: &[u8],
    root: &str,
    envelope: bool,
) -> Result<T, String> {
    match rmp_serde::from_slice::<T>(bytes) {
        Ok(v) => Ok(v),
        Err(plain) => {
            // The same bytes once more, tracking the path: the failure is the
            // same one (decoding is deterministic).
            let mut de = rmp_serde::Deserializer::from_read_ref(bytes);
            match serde_path_to_error::deserialize::<_, T>(&mut de) {
                Ok(_) => Err(plain.to_string()),
                Err(e) => Err(format!(
                    "{}: {}",
                    path_text(root, e.path(), envelope),
                    describe(e.inner())
                )),
            }
        }
    }
}

/// An error of the decoder in serde's words. rmp_serde reports a value of
/// the wrong type where a number or a bool belongs by its marker alone
/// (`wrong msgpack marker FixStr(1)`); say what kind of value it is (the
/// path says which field it is in).
fn describe(e: &rmp_serde::decode::Error) -> String {
    use rmp::Marker as M;
    let rmp_serde::decode::Error::TypeMismatch(m) = e else {
        return e.to_string();
    };
    let what = match m {
        M::FixStr(_) | M::Str8 | M::Str16 | M::Str32 => "string",
        M::Bin8 | M::Bin16 | M::Bin32 => "bin",
        M::FixArray(_) | M::Array16 | M::Array32 => "array",
        M::FixMap(_) | M::Map16 | M::Map32 => "map",
        M::FixExt1
        | M::FixExt2
        | M::FixExt4
        | M::FixExt8
        | M::FixExt16
        | M::Ext8
        | M::Ext16
        | M::Ext32 => "ext",
        M::Reserved => return "the byte 0xc1, which is not MessagePack".to_string(),
        _ => return e.to_string(),
    };
    format!("invalid type: {what} (MessagePack marker {m:?})")
}

/// `root` and the path below it: `.key` for a map entry, `[i]` for an
/// array element (`AdvanceReply.fields[0].values[3]`).
fn path_text(root: &str, path: &serde_path_to_error::Path, envelope: bool) -> String {
    let mut segments = path.iter().peekable();
    let mut out = String::new();
    if envelope {
        match segments.peek() {
            Some(Segment::Map { key }) if key == "body" => {
                segments.next();
                out.push_str(root);
            }
            _ => out.push_str("envelope"),
        }
    } else {
        out.push_str(root);
    }
    for s in segments {
        // Writing to a String cannot fail.
        let _ = match s {
            Segment::Seq { index } => write!(out, "[{index}]"),
            Segment::Map { key } => write!(out, ".{key}"),
            Segment::Enum { variant } => write!(out, ".{variant}"),
            Segment::Unknown => write!(out, ".?"),
        };
    }
    out
}

/// The error body of a failed reply.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ErrorBody {
    /// Protocol version of the side that writes the error.
    pub version: u32,
    pub kind: ErrorKind,
    pub message: String,
}

impl From<&ParticipantError> for ErrorBody {
    fn from(e: &ParticipantError) -> Self {
        ErrorBody {
            version: PROTOCOL_VERSION,
            kind: e.kind,
            message: e.message.clone(),
        }
    }
}

#[derive(Serialize)]
struct OkEnvelope<'a, T> {
    ok: bool,
    body: &'a T,
}

#[derive(Serialize)]
struct ErrEnvelope<'a> {
    ok: bool,
    error: &'a ErrorBody,
}

/// The error body as read from the wire: lenient, so that a foreign peer's
/// unknown error kind or a missing version still yields its message.
#[derive(Deserialize)]
struct WireError {
    #[serde(default)]
    version: Option<u32>,
    #[serde(default)]
    kind: Option<String>,
    #[serde(default)]
    message: Option<String>,
}

#[derive(Deserialize)]
struct WireEnvelope<T> {
    ok: bool,
    #[serde(default = "none")]
    body: Option<T>,
    #[serde(default)]
    error: Option<WireError>,
}

fn none<T>() -> Option<T> {
    None
}

#[derive(Deserialize)]
struct VersionProbe {
    #[serde(default)]
    version: Option<u32>,
}

/// Encode a success reply `{"ok": true, "body": body}`.
pub fn encode_ok<T: Serialize>(body: &T) -> Result<Vec<u8>, CodecError> {
    encode(&OkEnvelope { ok: true, body })
}

/// Encode a failure reply `{"ok": false, "error": {...}}`.
pub fn encode_error(err: &ParticipantError) -> Result<Vec<u8>, CodecError> {
    encode(&ErrEnvelope {
        ok: false,
        error: &ErrorBody::from(err),
    })
}

/// The message of a version mismatch, naming both versions.
pub fn version_mismatch(what: &str, theirs: u32) -> ParticipantError {
    ParticipantError::protocol(format!(
        "protocol version mismatch: {what} has version {theirs}, this side speaks version {PROTOCOL_VERSION}"
    ))
}

/// Decode a request body of verb `verb`, checking its version. Errors are
/// [`ErrorKind::Protocol`] and name the verb and the problem.
pub fn decode_request<T: DeserializeOwned + Versioned>(
    verb: &str,
    bytes: &[u8],
) -> Result<T, ParticipantError> {
    match decode_located::<T>(bytes, &type_name::<T>(), false) {
        Ok(req) if req.version() == PROTOCOL_VERSION => Ok(req),
        Ok(req) => Err(version_mismatch(
            &format!("the {verb} request"),
            req.version(),
        )),
        Err(e) => {
            // Another version may have another shape: report the version
            // first when it can be read.
            match rmp_serde::from_slice::<VersionProbe>(bytes) {
                Ok(VersionProbe { version: Some(v) }) if v != PROTOCOL_VERSION => {
                    Err(version_mismatch(&format!("the {verb} request"), v))
                }
                Ok(VersionProbe { version: None }) => Err(ParticipantError::protocol(format!(
                    "malformed {verb} request: no `version` field ({e})"
                ))),
                Ok(_) => Err(ParticipantError::protocol(format!(
                    "malformed {verb} request: {e}"
                ))),
                Err(_) if bytes.is_empty() => Err(ParticipantError::protocol(format!(
                    "malformed {verb} request: the body is empty"
                ))),
                // A map whose `version` itself is of the wrong type.
                Err(_) if bytes.first().is_some_and(|&b| is_map_marker(b)) => Err(
                    ParticipantError::protocol(format!("malformed {verb} request: {e}")),
                ),
                Err(_) => Err(ParticipantError::protocol(format!(
                    "malformed {verb} request: not a MessagePack map ({e})"
                ))),
            }
        }
    }
}

/// The first byte of a MessagePack map (fixmap, map 16, map 32).
fn is_map_marker(b: u8) -> bool {
    matches!(b, 0x80..=0x8f | 0xde | 0xdf)
}

/// Decode a reply envelope of verb `verb`. A failure reply becomes the
/// [`ParticipantError`] it carries; a malformed reply or one of another
/// version becomes an [`ErrorKind::Protocol`] error.
pub fn decode_reply<T: DeserializeOwned + Versioned>(
    verb: &str,
    bytes: &[u8],
) -> Result<T, ParticipantError> {
    let env: WireEnvelope<T> = decode_located(bytes, &type_name::<T>(), true)
        .map_err(|e| ParticipantError::protocol(format!("malformed {verb} reply: {e}")))?;
    if env.ok {
        let body = env.body.ok_or_else(|| {
            ParticipantError::protocol(format!("malformed {verb} reply: ok without a body"))
        })?;
        if body.version() != PROTOCOL_VERSION {
            return Err(version_mismatch(
                &format!("the {verb} reply"),
                body.version(),
            ));
        }
        Ok(body)
    } else {
        let err = env.error.ok_or_else(|| {
            ParticipantError::protocol(format!("malformed {verb} reply: not ok, without an error"))
        })?;
        let message = err.message.unwrap_or_else(|| "(no message)".to_string());
        let kind = err
            .kind
            .as_deref()
            .map(ErrorKind::from_wire)
            .unwrap_or(ErrorKind::Internal);
        match err.version {
            Some(v) if v != PROTOCOL_VERSION => Err(ParticipantError::new(
                kind,
                format!("{message} (the peer speaks protocol version {v}, this side {PROTOCOL_VERSION})"),
            )),
            _ => Err(ParticipantError::new(kind, message)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Advance, AdvanceReply, Empty, Field, StateBlob};

    fn advance() -> Advance {
        Advance {
            defer: false,
            checkpoint: None,
            version: PROTOCOL_VERSION,
            window: 3,
            iteration: 1,
            t: 0.5,
            dt: 1e-3,
            fields: vec![Field::new("force", 3, vec![1.0, -2.0, 3.5])],
        }
    }

    #[test]
    fn a_request_round_trips() {
        let bytes = encode(&advance()).unwrap();
        let back: Advance = decode_request("advance", &bytes).unwrap();
        assert_eq!(back, advance());
    }

    #[test]
    fn requests_are_maps_with_named_fields() {
        // 0x80..0x8f is a fixmap: named fields, not a positional array.
        let bytes = encode(&Empty::default()).unwrap();
        assert_eq!(bytes[0], 0x81);
        assert_eq!(&bytes[1..9], b"\xa7version");
    }

    #[test]
    fn another_version_is_refused_naming_both() {
        let mut a = advance();
        a.version = 7;
        let bytes = encode(&a).unwrap();
        let err = decode_request::<Advance>("advance", &bytes).unwrap_err();
        assert_eq!(err.kind, ErrorKind::Protocol);
        assert!(err.message.contains("version 7"), "{}", err.message);
        assert!(
            err.message.contains(&format!("version {PROTOCOL_VERSION}")),
            "{}",
            err.message
        );
    }

    #[test]
    fn another_version_with_another_shape_is_still_named() {
        #[derive(Serialize)]
        struct Future {
            version: u32,
            novel: String,
        }
        let bytes = encode(&Future {
            version: 2,
            novel: "x".into(),
        })
        .unwrap();
        let err = decode_request::<Advance>("advance", &bytes).unwrap_err();
        assert!(err.message.contains("version 2"), "{}", err.message);
    }

    #[test]
    fn garbage_gives_an_error_not_a_panic() {
        for bytes in [
            &b""[..],
            &b"\xc1"[..],
            &b"hello world"[..],
            &[0x81, 0xa7][..],
            &[0xdf, 0xff, 0xff, 0xff, 0xff][..],
        ] {
            let err = decode_request::<Advance>("advance", bytes).unwrap_err();
            assert_eq!(err.kind, ErrorKind::Protocol);
            assert!(err.message.contains("advance"), "{}", err.message);
            assert!(decode_reply::<AdvanceReply>("advance", bytes).is_err());
        }
        let missing = encode(&Empty::default()).unwrap();
        let err = decode_request::<Advance>("advance", &missing).unwrap_err();
        assert!(
            err.message.contains("malformed advance request"),
            "{}",
            err.message
        );
    }

    #[test]
    fn reply_envelopes_round_trip() {
        let blob = StateBlob {
            version: PROTOCOL_VERSION,
            state: vec![0, 1, 2, 255],
        };
        let ok = encode_ok(&blob).unwrap();
        assert_eq!(decode_reply::<StateBlob>("save_state", &ok).unwrap(), blob);
        // bytes travel as MessagePack bin (0xc4 len), not an array of ints
        assert!(ok.windows(2).any(|w| w == [0xc4, 4]));

        let e = ParticipantError::numerical("NaN in the displacement");
        let bytes = encode_error(&e).unwrap();
        let back = decode_reply::<StateBlob>("save_state", &bytes).unwrap_err();
        assert_eq!(back, e);
    }

    #[test]
    fn field_values_are_a_bin_of_le_f64_and_arrays_are_accepted() {
        let f = Field::new("p", 1, vec![1.5, -0.25]);
        let bytes = encode(&f).unwrap();
        let mut want = vec![0xc4, 16];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&(-0.25f64).to_le_bytes());
        assert!(bytes.windows(want.len()).any(|w| w == want.as_slice()));
        assert_eq!(decode::<Field>(&bytes).unwrap(), f);

        // A peer may send an array of numbers, integers included.
        #[derive(Serialize)]
        struct ListField {
            name: &'static str,
            components: u32,
            values: Vec<rmpv_like::Num>,
        }
        mod rmpv_like {
            #[derive(serde::Serialize)]
            #[serde(untagged)]
            pub enum Num {
                F(f64),
                I(i64),
            }
        }
        let list = encode(&ListField {
            name: "p",
            components: 1,
            values: vec![rmpv_like::Num::F(1.5), rmpv_like::Num::I(-2)],
        })
        .unwrap();
        assert_eq!(decode::<Field>(&list).unwrap().values, vec![1.5, -2.0]);

        // A bin whose length is not a multiple of 8 is an error.
        #[derive(Serialize)]
        struct BadField {
            name: &'static str,
            components: u32,
            #[serde(with = "serde_bytes")]
            values: Vec<u8>,
        }
        let bad = encode(&BadField {
            name: "p",
            components: 1,
            values: vec![0; 7],
        })
        .unwrap();
        let e = decode::<Field>(&bad).unwrap_err().to_string();
        assert!(e.contains("multiple of 8"), "{e}");
    }

    #[test]
    fn a_reply_of_another_version_is_refused() {
        let bytes = encode_ok(&Empty { version: 9 }).unwrap();
        let err = decode_reply::<Empty>("finalize", &bytes).unwrap_err();
        assert!(err.message.contains("version 9"), "{}", err.message);
    }
}

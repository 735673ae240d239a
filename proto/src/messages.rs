//! Message bodies. Field names are the wire names (MessagePack maps).

use serde::{Deserialize, Serialize};

/// Which side of the coupling a participant is.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Fluid,
    Structure,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Fluid => "fluid",
            Role::Structure => "structure",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Kind of error carried in an error reply.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// The scene or request is invalid.
    Config,
    /// NaN/Inf, a wall penetrated, a solver that did not converge.
    Numerical,
    /// Wrong version, undecodable body, unknown verb.
    Protocol,
    /// A call out of order (advance before configure, read without write).
    State,
    /// Anything else inside the participant.
    Internal,
    /// Client side only, never sent by a participant: the call got no reply
    /// within its timeout (the node may be hung).
    Timeout,
    /// Client side only, never sent by a participant: the node is gone (its
    /// liveliness token dropped), or no node answers on the key.
    Unavailable,
}

impl ErrorKind {
    /// The wire name (`"config"`, `"numerical"`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorKind::Config => "config",
            ErrorKind::Numerical => "numerical",
            ErrorKind::Protocol => "protocol",
            ErrorKind::State => "state",
            ErrorKind::Internal => "internal",
            ErrorKind::Timeout => "timeout",
            ErrorKind::Unavailable => "unavailable",
        }
    }

    /// Parse a wire name; unknown names (from a newer or foreign peer) map
    /// to [`ErrorKind::Internal`].
    pub fn from_wire(name: &str) -> ErrorKind {
        match name {
            "config" => ErrorKind::Config,
            "numerical" => ErrorKind::Numerical,
            "protocol" => ErrorKind::Protocol,
            "state" => ErrorKind::State,
            "timeout" => ErrorKind::Timeout,
            "unavailable" => ErrorKind::Unavailable,
            _ => ErrorKind::Internal,
        }
    }
}

/// A body that carries the protocol version (every request and reply does).
pub trait Versioned {
    fn version(&self) -> u32;
}

macro_rules! versioned {
    ($($t:ty),*) => {
        $(impl Versioned for $t {
            fn version(&self) -> u32 {
                self.version
            }
        })*
    };
}

versioned!(
    Hello,
    HelloReply,
    Configure,
    ConfigureReply,
    Advance,
    AdvanceReply,
    Snapshot,
    FinalizeReply,
    Empty,
    StateBlob
);

/// Body of a request or reply that carries nothing but the version:
/// requests of `write_checkpoint`, `read_checkpoint`, `snapshot`,
/// `save_state` and `finalize`; replies of `write_checkpoint`,
/// `read_checkpoint` and `load_state`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct Empty {
    pub version: u32,
}

impl Default for Empty {
    fn default() -> Self {
        Empty {
            version: crate::PROTOCOL_VERSION,
        }
    }
}

/// An opaque participant state: reply of `save_state`, request of
/// `load_state`. On the wire `state` is a MessagePack `bin`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct StateBlob {
    pub version: u32,
    #[serde(with = "serde_bytes")]
    pub state: Vec<u8>,
}

/// `hello` request.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Hello {
    pub version: u32,
    /// Name of the caller (the coupler).
    pub from: String,
}

/// `hello` reply.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct HelloReply {
    pub version: u32,
    pub role: Role,
    /// Implementation name, e.g. "fluid-node 0.1.0".
    pub name: String,
    /// Optional features, e.g. "checkpoint", "save_state", "snapshot".
    pub capabilities: Vec<String>,
}

/// `configure` request: the whole scene, as TOML text with overrides applied.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Configure {
    pub version: u32,
    /// Scene TOML. A participant reads its own section (`[fluid]` or
    /// `[structure]`) and the `[run]` and `[[probe]]` sections.
    pub scene: String,
    /// Number of worker threads the participant may use (0 = all cores).
    pub threads: u32,
}

/// The interface a participant exposes: points in scene coordinates (m),
/// unit normals (pointing from the structure into the fluid) and tributary
/// areas (m²).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct InterfaceMesh {
    pub points: Vec<[f64; 3]>,
    pub normals: Vec<[f64; 3]>,
    pub areas: Vec<f64>,
    /// Optional: the structure each point belongs to (0, 1, … in the
    /// scene's order of structures), for a scene with several. The coupler
    /// maps a fluid point only to structure points of the same part. Absent
    /// means every point is in part 0.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<u32>,
    /// Optional, a structure's surface elements over `points`: each the
    /// indices of its 2 nodes (a segment, 2D) or 4 nodes (a quadrilateral
    /// in order round it, 3D). With them the coupler can map by the
    /// elements' shape functions (`coupling.mapping`). Absent: points only.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub elements: Vec<Vec<u32>>,
    /// Optional, a fluid's: the points sample a wall surface (polygon
    /// walls: each point a patch of the wall's face, its pressure the
    /// fluid's on that patch) rather than being wall particles. Absent:
    /// false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub surface: bool,
}

impl InterfaceMesh {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// Part of point `i` (0 when the mesh has no parts).
    pub fn part(&self, i: usize) -> u32 {
        self.parts.get(i).copied().unwrap_or(0)
    }
    /// Number of parts (1 when the mesh has none).
    pub fn part_count(&self) -> usize {
        self.parts.iter().max().map_or(1, |m| *m as usize + 1)
    }
}

/// `configure` reply.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ConfigureReply {
    pub version: u32,
    pub mesh: InterfaceMesh,
    /// Names of the probes this participant evaluates, in the order of
    /// `AdvanceReply::probes`.
    pub probes: Vec<String>,
    /// Largest stable time step the participant can take, s (∞ if none).
    pub dt_max: f64,
    /// Optional: names of the participant's time series (the fluid's
    /// `sensor` and `force` probes), in the order of each row of
    /// `AdvanceReply::series`. Absent means none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensors: Vec<String>,
}

/// A named field over the interface points: `components` values per point,
/// point-major (`values[components * i + c]`).
///
/// On the wire `values` is a MessagePack `bin` of little-endian IEEE-754
/// doubles (8 bytes per value: numpy's `np.frombuffer(b, "<f8")`); a reader
/// also accepts an array of numbers.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Field {
    pub name: String,
    pub components: u32,
    #[serde(with = "f64_bin")]
    pub values: Vec<f64>,
}

/// `Vec<f64>` as a `bin` of little-endian doubles; decodes `bin` or an array.
pub mod f64_bin {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(values: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let mut bytes = Vec::with_capacity(8 * values.len());
        for v in values {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        s.serialize_bytes(&bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        d.deserialize_any(ValuesVisitor)
    }

    struct ValuesVisitor;

    impl<'de> Visitor<'de> for ValuesVisitor {
        type Value = Vec<f64>;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a bin of little-endian f64 (8 bytes each) or an array of numbers")
        }

        fn visit_bytes<E: Error>(self, b: &[u8]) -> Result<Vec<f64>, E> {
            if !b.chunks_exact(8).remainder().is_empty() {
                return Err(E::custom(format!(
                    "a bin of f64 must have a multiple of 8 bytes, got {}",
                    b.len()
                )));
            }
            Ok(b.chunks_exact(8)
                .map(|c| {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(c);
                    f64::from_le_bytes(a)
                })
                .collect())
        }

        fn visit_borrowed_bytes<E: Error>(self, b: &'de [u8]) -> Result<Vec<f64>, E> {
            self.visit_bytes(b)
        }

        fn visit_byte_buf<E: Error>(self, b: Vec<u8>) -> Result<Vec<f64>, E> {
            self.visit_bytes(&b)
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 16));
            while let Some(v) = seq.next_element::<f64>()? {
                out.push(v);
            }
            Ok(out)
        }
    }
}

impl Field {
    pub fn new(name: &str, components: u32, values: Vec<f64>) -> Self {
        Self {
            name: name.to_string(),
            components,
            values,
        }
    }
}

/// Find a field by name.
pub fn field<'a>(fields: &'a [Field], name: &str) -> Option<&'a Field> {
    fields.iter().find(|f| f.name == name)
}

/// `advance` request: advance the window `[t, t + dt]`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Advance {
    pub version: u32,
    pub window: u64,
    pub iteration: u32,
    pub t: f64,
    pub dt: f64,
    pub fields: Vec<Field>,
    /// Optional (feature `defer`, for a participant whose `hello` lists it):
    /// the caller may throw this pass away (an implicit coupling iterate
    /// that `read_checkpoint` undoes). The participant may then reply with
    /// its output `fields` only (`probes` empty, `dt_next` 0) and leave the
    /// rest of its last step undone until the next call: `read_checkpoint`
    /// drops it, any other call completes it first. `commit` completes it
    /// and replies with what was left out. Absent means false.
    #[serde(default, skip_serializing_if = "is_false")]
    pub defer: bool,
    /// Optional (feature `checkpoint_in_advance`, for a participant whose
    /// `hello` lists it): a checkpoint call to make just before this pass,
    /// as if `write_checkpoint` or `read_checkpoint` had come first. It
    /// saves one round trip per coupling iteration. Absent means none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<CheckpointOp>,
}

/// The checkpoint call an [`Advance`] carries (`Advance::checkpoint`).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CheckpointOp {
    /// `write_checkpoint`: the pass starts a window.
    Write,
    /// `read_checkpoint`: the pass repeats the window.
    Read,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// `advance` reply.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct AdvanceReply {
    pub version: u32,
    pub fields: Vec<Field>,
    /// Largest time step the participant can take next, s.
    pub dt_next: f64,
    /// Probe values at the end of the window, in the order of `ConfigureReply::probes`.
    pub probes: Vec<f64>,
    /// Internal sub-steps taken in the window.
    pub substeps: u32,
    /// Free-form diagnostics (e.g. "ppe_iterations").
    pub stats: Vec<(String, f64)>,
    /// Optional: the time-series rows sampled in this call, flattened as
    /// `t, <one value per ConfigureReply::sensors name>` per row. A
    /// deferred pass carries the rows of the steps it completed; its
    /// `commit` the rest. Rows of a pass undone by `read_checkpoint` are
    /// void. Absent means none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub series: Vec<f64>,
}

/// Output fields for VTK.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Snapshot {
    pub version: u32,
    pub t: f64,
    pub points: Vec<[f64; 3]>,
    /// Quads (point indices) for surfaces; empty for point clouds.
    pub quads: Vec<[u32; 4]>,
    pub scalars: Vec<Field>,
}

/// `finalize` reply.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct FinalizeReply {
    pub version: u32,
    /// Summary entries the participant contributes to `summary.json`.
    pub summary: Vec<(String, f64)>,
}

//! The wire format of the co-simulation, in preCICE's vocabulary.
//!
//! Every request and reply body is MessagePack with named fields
//! (`rmp_serde::to_vec_named`), so peers in any language can read it. Every
//! body carries [`PROTOCOL_VERSION`]. `PROTOCOL.md` beside this crate is the
//! normative description.
//!
//! Call order, per participant: `hello` → `configure` → (per window:
//! [`write_checkpoint`] → `advance`* with `read_checkpoint` between
//! iterations [→ `commit` after deferred passes]) → `finalize`.

pub mod check;
pub mod codec;
pub mod keys;
pub mod messages;

#[cfg(feature = "bus")]
pub mod bus;
#[cfg(feature = "bus")]
pub mod node;

pub use keys::{alive_key, coupler_alive_key, verb_key, Verb};
pub use messages::*;

/// Version of the protocol spoken by this crate. A peer with another version
/// is refused at `hello`, with both versions named.
pub const PROTOCOL_VERSION: u32 = 1;

/// An error a participant reports; it travels in an error reply.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
#[error("{kind:?}: {message}")]
pub struct ParticipantError {
    pub kind: ErrorKind,
    pub message: String,
}

impl ParticipantError {
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }
    pub fn config(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Config, message)
    }
    pub fn numerical(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Numerical, message)
    }
    pub fn protocol(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Protocol, message)
    }
    pub fn state(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::State, message)
    }
}

/// The `hello` capability of a participant that takes the checkpoint call
/// inside `advance` ([`Advance::checkpoint`]). Every participant served on
/// the bus ([`bus`]) has it: the serving loop makes the call
/// ([`advance_with_checkpoint`]).
pub const CHECKPOINT_IN_ADVANCE: &str = "checkpoint_in_advance";

/// `advance` preceded by the checkpoint call it carries
/// ([`Advance::checkpoint`]), as two separate calls would have made it. An
/// error of the checkpoint call keeps its kind and says which call it was.
pub fn advance_with_checkpoint(
    p: &mut dyn Participant,
    req: &Advance,
) -> Result<AdvanceReply, ParticipantError> {
    let carried = |verb: &'static str| {
        move |e: ParticipantError| {
            ParticipantError::new(
                e.kind,
                format!("{verb} (carried by advance): {}", e.message),
            )
        }
    };
    match req.checkpoint {
        Some(CheckpointOp::Write) => p.write_checkpoint().map_err(carried("write_checkpoint"))?,
        Some(CheckpointOp::Read) => p.read_checkpoint().map_err(carried("read_checkpoint"))?,
        None => {}
    }
    p.advance(req)
}

/// A solver that the coupler drives: in-process (trait object) or over Zenoh.
///
/// Fields exchanged in `advance` are flat `f64` arrays over the participant's
/// own interface points (see [`InterfaceMesh`]):
/// - fluid: input `displacement` and `velocity` (3 per point, m and m/s, of
///   the wall particles), output `pressure` (1 per point, Pa);
/// - structure: input `force` (3 per node, N), output `displacement` and
///   `velocity` (3 per node).
pub trait Participant: Send {
    /// Who this is and what it can do.
    fn hello(&mut self) -> HelloReply;
    /// Set up from the scene; returns the interface mesh.
    fn configure(&mut self, req: &Configure) -> Result<ConfigureReply, ParticipantError>;
    /// Keep a copy of the state (the start of a coupling window).
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError>;
    /// Restore the copy kept by the last `write_checkpoint`.
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError>;
    /// Advance one coupling window from `t` by `dt` with the given input fields.
    fn advance(&mut self, req: &Advance) -> Result<AdvanceReply, ParticipantError>;
    /// Complete a deferred `advance` (`Advance::defer`) and reply with what
    /// it left out (`probes`, `dt_next`, `stats`; `fields` empty). Only for
    /// participants whose `hello` lists the capability `"defer"`; the
    /// default refuses.
    fn commit(&mut self) -> Result<AdvanceReply, ParticipantError> {
        Err(ParticipantError::protocol(
            "commit: this participant does not defer (no \"defer\" capability)",
        ))
    }
    /// Fields for output (VTK) at the current state.
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError>;
    /// Serialize the whole state (for restart files).
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError>;
    /// Restore a state produced by `save_state`.
    fn load_state(&mut self, bytes: &[u8]) -> Result<(), ParticipantError>;
    /// The run is over.
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError>;
}

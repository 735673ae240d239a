//! Key expressions: `fsi/<run>/<role>/<verb>` for the queryables and
//! `fsi/<run>/<role>/alive` for the liveliness token of a node.
//!
//! Pure string helpers (no Zenoh), so they can be used and tested without
//! the `bus` feature.

use crate::Role;

/// First chunk of every key of this project.
pub const PREFIX: &str = "fsi";

/// Last chunk of the liveliness token key.
pub const ALIVE: &str = "alive";

/// A request a participant answers, one queryable each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Verb {
    Hello,
    Configure,
    WriteCheckpoint,
    ReadCheckpoint,
    Advance,
    Snapshot,
    SaveState,
    LoadState,
    Finalize,
    /// Optional (feature `defer`): complete a deferred `advance`.
    Commit,
}

impl Verb {
    /// Every verb, in the order of the call sequence.
    pub const ALL: [Verb; 10] = [
        Verb::Hello,
        Verb::Configure,
        Verb::WriteCheckpoint,
        Verb::ReadCheckpoint,
        Verb::Advance,
        Verb::Snapshot,
        Verb::SaveState,
        Verb::LoadState,
        Verb::Finalize,
        Verb::Commit,
    ];

    /// The key chunk (`"hello"`, `"write_checkpoint"`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Verb::Hello => "hello",
            Verb::Configure => "configure",
            Verb::WriteCheckpoint => "write_checkpoint",
            Verb::ReadCheckpoint => "read_checkpoint",
            Verb::Advance => "advance",
            Verb::Snapshot => "snapshot",
            Verb::SaveState => "save_state",
            Verb::LoadState => "load_state",
            Verb::Finalize => "finalize",
            Verb::Commit => "commit",
        }
    }

    /// Parse a key chunk.
    pub fn from_wire(name: &str) -> Option<Verb> {
        Verb::ALL.into_iter().find(|v| v.as_str() == name)
    }
}

impl std::fmt::Display for Verb {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Check that a run id is usable as one key chunk: 1 to 128 characters from
/// `A-Z a-z 0-9 - _ .`. Returns the reason when it is not.
pub fn validate_run_id(run: &str) -> Result<(), String> {
    if run.is_empty() {
        return Err("the run id is empty".to_string());
    }
    if run.len() > 128 {
        return Err(format!(
            "the run id has {} characters, at most 128 are allowed",
            run.len()
        ));
    }
    if let Some(c) = run
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
    {
        return Err(format!(
            "the run id contains {c:?}; only A-Z a-z 0-9 - _ . are allowed"
        ));
    }
    Ok(())
}

/// `fsi/<run>/<role>/<verb>`.
pub fn verb_key(run: &str, role: Role, verb: Verb) -> String {
    format!("{PREFIX}/{run}/{}/{}", role.as_str(), verb.as_str())
}

/// `fsi/<run>/<role>/alive`.
pub fn alive_key(run: &str, role: Role) -> String {
    format!("{PREFIX}/{run}/{}/{ALIVE}", role.as_str())
}

/// `fsi/<run>/coupler/alive`: the coupler's own liveliness token (optional;
/// nodes may stop serving when it drops).
pub fn coupler_alive_key(run: &str) -> String {
    format!("{PREFIX}/{run}/coupler/{ALIVE}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_have_the_documented_shape() {
        assert_eq!(
            verb_key("r1", Role::Structure, Verb::WriteCheckpoint),
            "fsi/r1/structure/write_checkpoint"
        );
        assert_eq!(alive_key("r1", Role::Fluid), "fsi/r1/fluid/alive");
        assert_eq!(coupler_alive_key("r1"), "fsi/r1/coupler/alive");
        for v in Verb::ALL {
            assert_eq!(Verb::from_wire(v.as_str()), Some(v));
        }
        assert_eq!(Verb::from_wire("alive"), None);
    }

    #[test]
    fn run_ids_that_would_break_a_key_are_refused() {
        assert!(validate_run_id("dam-break_3d.v2").is_ok());
        for bad in ["", "a/b", "a*", "**", "a b", "$x", "a?b", "a#b"] {
            assert!(validate_run_id(bad).is_err(), "{bad:?} accepted");
        }
        assert!(validate_run_id(&"x".repeat(129)).is_err());
    }
}

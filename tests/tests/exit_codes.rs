//! One convention for every binary (README.md, exit codes): bad input exits
//! 2 with a one-paragraph message, also with `RUST_BACKTRACE=1`; a node that
//! refuses the scene at `configure` leaves `summary.json` with status
//! `error` and the reason.

use std::process::Command;
use std::time::Duration;

use tests::*;

/// A plate with a negative thickness.
const BAD_STRUCTURE: &str = "structure.thickness=-0.01";

fn refused(cmd: &mut Command, what: &str) -> String {
    cmd.env("RUST_BACKTRACE", "1");
    let o = run_with_limit(cmd, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{what}: {}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        !err.contains("stack backtrace") && !err.contains("Stack backtrace"),
        "{what}: {err}"
    );
    let line = err
        .lines()
        .find(|l| l.starts_with("error: "))
        .unwrap_or_else(|| panic!("{what}: no `error: ` line in\n{err}"));
    line.to_string()
}

#[test]
fn bad_input_exits_2_from_every_binary_without_a_backtrace() {
    let plate = scene("plate-center-load.toml");
    let out = scratch("exit-structure");
    let e = refused(
        Command::new(bin("structure-node"))
            .arg("solve")
            .arg(&plate)
            .arg("--out")
            .arg(&out)
            .args(["--set", BAD_STRUCTURE]),
        "structure-node solve",
    );
    assert!(e.contains("structure.thickness"), "{e}");
    let e = refused(
        Command::new(bin("structure-node"))
            .arg("modes")
            .arg(&plate)
            .args(["--set", BAD_STRUCTURE]),
        "structure-node modes",
    );
    assert!(e.contains("structure.thickness"), "{e}");
    let e = refused(
        Command::new(bin("fluid-node"))
            .arg("run")
            .arg(scene("dam-break-2d.toml"))
            .arg("--out")
            .arg(scratch("exit-fluid"))
            .args(["--set", "fluid.spacing=1e-9"]),
        "fluid-node run",
    );
    assert!(e.contains("`fluid.spacing`"), "{e}");
}

/// The structure node refuses the scene at `configure`: exit 2, and
/// `summary.json` says why.
#[test]
fn a_scene_refused_at_configure_leaves_an_error_summary() {
    let out = scratch("exit-configure");
    let e = refused(
        Command::new(bin("coupler"))
            .arg("run")
            .arg("--out")
            .arg(&out)
            .args(["--set", BAD_STRUCTURE]),
        "coupler run",
    );
    assert!(e.contains("structure.thickness"), "{e}");
    let s = summary(&out);
    assert_eq!(s["status"], "error", "{s}");
    let reason = s["error"].as_str().unwrap_or("");
    assert!(reason.contains("structure.thickness"), "{s}");
}

/// A structure that does not cover the flexible face is bad input.
#[test]
fn a_structure_short_of_the_flexible_face_exits_2() {
    let out = scratch("exit-cover");
    let e = refused(
        Command::new(bin("coupler"))
            .arg("run")
            .arg("--out")
            .arg(&out)
            .args(["--set", "structure.size=[0.3, 0.9]"]),
        "coupler run",
    );
    assert!(e.contains("does not cover the flexible wall"), "{e}");
    assert_eq!(summary(&out)["status"], "error");
}

/// A structure longer than the flexible body it stands for (its nodes
/// beyond the body see no particle: no load, no motion) is bad input, and
/// so is one placed away from the fluid.
#[test]
fn a_structure_beyond_its_flexible_body_exits_2() {
    let plate = scene("elastic-plate-dam-break-2d.toml");
    for (tag, set) in [
        (
            "longer",
            ["structure.size=[0.2]", "structure.elements=[40]"],
        ),
        ("away", ["structure.origin=[0.5, 0.08]", "probe=[]"]),
    ] {
        let out = scratch(&format!("exit-beyond-{tag}"));
        let mut cmd = Command::new(bin("coupler"));
        cmd.arg("run").arg(&plate).arg("--out").arg(&out);
        for s in set {
            cmd.args(["--set", s]);
        }
        let e = refused(&mut cmd, "coupler run");
        let why = if tag == "longer" {
            "reaches beyond the flexible wall or body"
        } else {
            "does not cover the flexible wall or body"
        };
        assert!(e.contains(why), "{tag}: {e}");
        assert_eq!(summary(&out)["status"], "error");
    }
}

/// Several structures: a scene whose bodies and structures do not pair up
/// (one body, two structures) and one whose second structure lies on the
/// first body (its nodes see no particle of its own body) exit 2, naming
/// the counts or the structure.
#[test]
fn structures_that_do_not_pair_with_their_bodies_exit_2() {
    let plates = scene("two-plates-dam-break-2d.toml");
    for (tag, set, why) in [
        (
            "count",
            "fluid.flexible_body=[{min=[0.292,0.0],max=[0.304,0.08]}]",
            "the fluid has 1 flexible structure(s)",
        ),
        (
            "misplaced",
            "structure.1.origin=[0.298,0.08]",
            "structure 1",
        ),
    ] {
        let out = scratch(&format!("exit-structures-{tag}"));
        let mut cmd = Command::new(bin("coupler"));
        cmd.arg("run").arg(&plates).arg("--out").arg(&out);
        cmd.args(["--set", set, "--set", "probe=[]"]);
        let e = refused(&mut cmd, "coupler run");
        assert!(e.contains(why), "{tag}: {e}");
        assert_eq!(summary(&out)["status"], "error");
    }
}

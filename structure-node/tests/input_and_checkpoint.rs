//! Bad input is refused with an error naming the key; checkpoints are copies
//! (restore then step again gives identical bytes); the participant API.

use proto::{Advance, Configure, Field, Participant, PROTOCOL_VERSION};
use scene::SceneDoc;
use structure_node::participant::StructureParticipant;
use structure_node::Solver;

const BASE: &str = r#"
[run]
name = "t"
end_time = 0.1
output_interval = 0.01

[structure]
kind = "plate"
origin = [0.0, 0.0, 0.0]
axis_u = [0.0, 1.0, 0.0]
axis_v = [0.0, 0.0, 1.0]
size = [0.6, 0.4]
elements = [6, 4]
thickness = 0.01
density = 1800.0
youngs_modulus = 4.0e9
poisson_ratio = 0.3
dt = 1.0e-3
edges = { u_min = "clamped", u_max = "free", v_min = "clamped", v_max = "free" }

[[structure.load]]
kind = "point"
value = 5.0
position = [0.0, 0.3, 0.2]
time = { kind = "sine", frequency = 20.0 }

[[probe]]
name = "P"
kind = "displacement"
position = [0.0, 0.6, 0.4]
"#;

fn err_of(sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match SceneDoc::from_text("bad.toml", BASE, &sets) {
        Err(e) => e.to_string(),
        Ok(doc) => match Solver::from_doc(&doc) {
            Err(e) => e.to_string(),
            Ok(_) => String::from("<accepted>"),
        },
    }
}

#[test]
fn base_scene_is_accepted() {
    assert_eq!(err_of(&[]), "<accepted>");
}

#[test]
fn bad_values_name_the_key() {
    let cases: &[(&str, &str)] = &[
        ("structure.thickness=0.0", "structure.thickness"),
        ("structure.thickness=-1.0", "structure.thickness"),
        ("structure.density=0.0", "structure.density"),
        ("structure.youngs_modulus=-4e9", "structure.youngs_modulus"),
        ("structure.dt=0.0", "structure.dt"),
        ("structure.poisson_ratio=0.5", "structure.poisson_ratio"),
        ("structure.poisson_ratio=-1.0", "structure.poisson_ratio"),
        ("structure.elements=[0,4]", "structure.elements"),
        ("structure.elements=[6]", "structure.elements"),
        (
            "structure.load.0.position=[0.0,0.7,0.2]",
            "structure.load[0].position",
        ),
        (
            "structure.load.0.position=[0.1,0.3,0.2]",
            "structure.load[0].position",
        ),
        ("probe.0.position=[0.0,0.6,0.5]", "probe[0].position"),
        ("structure.edges={u_min=\"free\"}", "structure.edges"),
        (
            "structure.edges={u_min=\"simply_supported\"}",
            "structure.edges",
        ),
        ("structure.axis_v=[0.0,1.0,0.0]", "structure.axis_v"),
        ("structure.axis_u=[0.0,2.0,0.0]", "structure.axis_u"),
        (
            "structure.load.0.time={kind=\"ramp\",duration=0.0}",
            "structure.load[0].time.duration",
        ),
        ("structure.newmark_beta=0.0", "structure.newmark_beta"),
    ];
    for (set, key) in cases {
        let msg = err_of(&[set]);
        assert!(
            msg.contains(key),
            "--set {set}: expected an error naming `{key}`, got: {msg}"
        );
    }
}

#[test]
fn unknown_keys_are_refused_with_their_name() {
    for (set, key) in [
        ("structure.colour=3", "colour"),
        (
            "structure.edges={u_min=\"clamped\",w_min=\"free\"}",
            "w_min",
        ),
        ("structure.load.0.magnitude=1.0", "magnitude"),
        ("structure.load.0.time={kind=\"step\",at=0.1}", "at"),
        ("structure.edges={u_min=\"welded\"}", "welded"),
    ] {
        let msg = err_of(&[set]);
        assert!(
            msg.contains(key) && msg.contains("bad.toml"),
            "--set {set}: {msg}"
        );
    }
}

fn configured() -> StructureParticipant {
    let mut p = StructureParticipant::new();
    let reply = p
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: BASE.to_string(),
            threads: 0,
        })
        .unwrap();
    assert_eq!(reply.mesh.len(), 7 * 5);
    // Normal u × v = y × z = x.
    assert_eq!(reply.mesh.normals[0], [1.0, 0.0, 0.0]);
    let area: f64 = reply.mesh.areas.iter().sum();
    assert!((area - 0.24).abs() < 1e-12);
    assert_eq!(reply.probes, vec!["P".to_string()]);
    p
}

fn adv(t: f64, dt: f64, window: u64, scale: f64) -> Advance {
    // A force with components along and across the normal: only x counts.
    let mut values = Vec::with_capacity(35 * 3);
    for i in 0..35 {
        values.extend([scale * (1.0 + i as f64 * 0.1), 7.0, -3.0]);
    }
    Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window,
        iteration: 0,
        t,
        dt,
        fields: vec![Field::new("force", 3, values)],
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn checkpoint_restore_gives_identical_bytes() {
    let mut p = configured();
    let dt = 2e-3;
    let mut t = 0.0;
    for w in 0..3 {
        p.advance(&adv(t, dt, w, 1.0)).unwrap();
        t += dt;
    }
    p.write_checkpoint().unwrap();
    let first: Vec<_> = (0..2)
        .map(|k| {
            let r = p.advance(&adv(t + k as f64 * dt, dt, 3 + k, 2.0)).unwrap();
            assert_eq!(r.substeps, 2, "window 2 ms over structure dt 1 ms");
            (
                bits(&r.fields[0].values),
                bits(&r.fields[1].values),
                bits(&r.probes),
            )
        })
        .collect();
    // Another iteration with other forces, then restore and redo the first one.
    p.read_checkpoint().unwrap();
    p.advance(&adv(t, dt, 3, -5.0)).unwrap();
    p.read_checkpoint().unwrap();
    let again: Vec<_> = (0..2)
        .map(|k| {
            let r = p.advance(&adv(t + k as f64 * dt, dt, 3 + k, 2.0)).unwrap();
            (
                bits(&r.fields[0].values),
                bits(&r.fields[1].values),
                bits(&r.probes),
            )
        })
        .collect();
    assert_eq!(first, again);
    assert!(first[1].0.iter().any(|&b| f64::from_bits(b) != 0.0));
}

#[test]
fn save_and_load_state_round_trip() {
    let mut p = configured();
    let dt = 1e-3;
    for w in 0..4 {
        p.advance(&adv(w as f64 * dt, dt, w, 1.0)).unwrap();
    }
    let bytes = p.save_state().unwrap();
    let r1 = p.advance(&adv(4.0 * dt, dt, 4, 1.0)).unwrap();
    let mut q = configured();
    q.load_state(&bytes).unwrap();
    let r2 = q.advance(&adv(4.0 * dt, dt, 4, 1.0)).unwrap();
    assert_eq!(bits(&r1.fields[0].values), bits(&r2.fields[0].values));
    assert!(q.load_state(&bytes[..bytes.len() / 2]).is_err());
}

#[test]
fn participant_refuses_bad_calls() {
    let mut p = StructureParticipant::new();
    assert!(p.advance(&adv(0.0, 1e-3, 0, 1.0)).is_err());
    let mut p = configured();
    assert!(p.read_checkpoint().is_err(), "read without write");
    // Wrong start time, wrong field size, missing field.
    assert!(p.advance(&adv(0.5, 1e-3, 0, 1.0)).is_err());
    let mut a = adv(0.0, 1e-3, 0, 1.0);
    a.fields[0].values.pop();
    assert!(p.advance(&a).is_err());
    a.fields.clear();
    assert!(p.advance(&a).is_err());
    let mut a = adv(0.0, 1e-3, 0, 1.0);
    a.fields[0].values[4] = f64::NAN;
    assert!(p.advance(&a).is_err());
    let bad = p.configure(&Configure {
        version: PROTOCOL_VERSION,
        scene: BASE.replace("thickness = 0.01", "thickness = -0.01"),
        threads: 0,
    });
    let e = bad.unwrap_err();
    assert!(e.message.contains("structure.thickness"), "{e}");
}

#[test]
fn snapshot_has_plate_and_fields() {
    let mut p = configured();
    p.advance(&adv(0.0, 1e-3, 0, 1.0)).unwrap();
    let s = p.snapshot().unwrap();
    assert_eq!(s.points.len(), 35);
    assert_eq!(s.quads.len(), 24);
    assert_eq!(s.scalars[0].values.len(), 105);
    assert_eq!(s.scalars[1].values.len(), 35);
}

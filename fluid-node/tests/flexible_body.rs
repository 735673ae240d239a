//! `[[fluid.flexible_body]]`: a flexible structure inside the tank, a box of
//! wall and dummy particles that follow the structure and are wet on every
//! side. Its interface particles carry their face's normal; at rest in
//! water of equal depth on both sides the net force on it vanishes while
//! each side carries the hydrostatic ρ g H² / 2; bad bodies are refused
//! with the key.

use fluid_node::participant::{build, FluidParticipant};
use proto::{Advance, Configure, Field, Participant, PROTOCOL_VERSION};
use scene::SceneDoc;

/// A 2D tank 0.4 m × 0.3 m, water 0.2 m deep on both sides of a body
/// 0.04 m wide and 0.25 m tall standing on the floor at x = 0.18 .. 0.22.
const PLATE: &str = r#"
[run]
name = "plate"
end_time = 0.3
output_interval = 0.05
[fluid]
dimension = 2
spacing = 0.01
viscosity = 1e-6
dt = 5e-4
tank = { size = [0.4, 0.3] }
stabilization = { dynamic_stabilization = 0.2 }
[[fluid.water]]
min = [0.0, 0.0]
max = [0.4, 0.2]
[[fluid.flexible_body]]
min = [0.18, 0.0]
max = [0.22, 0.25]
"#;

fn configure(text: &str) -> (FluidParticipant, proto::ConfigureReply) {
    let mut p = FluidParticipant::new();
    let rep = p
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: text.to_string(),
            threads: 0,
        })
        .expect("the scene configures");
    (p, rep)
}

/// The window `t .. t + dt` with the body held at displacement `d`.
fn held(n: usize, (t, dt): (f64, f64), d: [f64; 3]) -> Advance {
    Advance {
        version: PROTOCOL_VERSION,
        window: 0,
        iteration: 0,
        t,
        dt,
        fields: vec![
            Field::new(
                "displacement",
                3,
                d.iter().copied().cycle().take(3 * n).collect(),
            ),
            Field::new("velocity", 3, vec![0.0; 3 * n]),
        ],
        defer: false,
        checkpoint: None,
    }
}

/// The shell of the body's 4 × 25 cells is its interface: 2 × 25 side
/// particles (normals −x and +x), 2 top and 2 bottom ones (±y); the
/// corners take the x faces.
#[test]
fn the_body_shell_is_the_interface_with_its_faces_normals() {
    let (p, rep) = configure(PLATE);
    let n = rep.mesh.len();
    assert_eq!(n, 2 * 25 + 2 + 2);
    let count = |v: [f64; 3]| rep.mesh.normals.iter().filter(|m| **m == v).count();
    assert_eq!(count([-1.0, 0.0, 0.0]), 25);
    assert_eq!(count([1.0, 0.0, 0.0]), 25);
    assert_eq!(count([0.0, 1.0, 0.0]), 2);
    assert_eq!(count([0.0, -1.0, 0.0]), 2);
    for (x, m) in rep.mesh.points.iter().zip(&rep.mesh.normals) {
        if m[0] < 0.0 {
            assert!((x[0] - 0.185).abs() < 1e-12, "left face at {x:?}");
        }
        if m[0] > 0.0 {
            assert!((x[0] - 0.215).abs() < 1e-12, "right face at {x:?}");
        }
    }
    // No water inside the body; every body particle follows the interface.
    let s = p.solver().expect("configured").state();
    for i in 0..s.pos.len() {
        let (x, y) = (s.rest[i][0], s.rest[i][1]);
        let inside = x > 0.18 && x < 0.22 && y > 0.0 && y < 0.25;
        if inside {
            assert_ne!(
                s.patch[i],
                u32::MAX,
                "body particle {i} has no interface index"
            );
            assert_ne!(s.kind[i], fluid_node::Kind::Fluid);
        }
    }
}

/// Two bodies are two structures: each shell is its own part of the
/// interface (54 particles each, part 0 then part 1, in the scene's order),
/// while one body sends no parts at all.
#[test]
fn two_bodies_are_two_parts_of_the_interface() {
    let (_, one) = configure(PLATE);
    assert!(one.mesh.parts.is_empty());
    let two = PLATE.replace(
        "min = [0.18, 0.0]\nmax = [0.22, 0.25]",
        "min = [0.08, 0.0]\nmax = [0.12, 0.25]\n[[fluid.flexible_body]]\nmin = [0.28, 0.0]\nmax = [0.32, 0.25]",
    );
    let (_, rep) = configure(&two);
    assert_eq!(rep.mesh.len(), 2 * 54);
    assert_eq!(rep.mesh.parts.len(), rep.mesh.len());
    for (k, (x, part)) in rep.mesh.points.iter().zip(&rep.mesh.parts).enumerate() {
        let want = u32::from(x[0] > 0.2);
        assert_eq!(*part, want, "interface particle {k} at {x:?}");
    }
    assert_eq!(rep.mesh.parts.iter().filter(|p| **p == 0).count(), 54);
}

/// A flexible tank face and a body: the face is structure 0 (its 30 wall
/// particles on the x_max face of the 0.3 m tall wall), the body
/// structure 1; moving the body leaves the face where it is.
#[test]
fn a_flexible_face_and_a_body_are_structures_0_and_1() {
    let text = PLATE.replace(
        "tank = { size = [0.4, 0.3] }",
        "tank = { size = [0.4, 0.3], flexible_wall = \"x_max\" }",
    );
    let (mut p, rep) = configure(&text);
    let face = rep.mesh.parts.iter().filter(|k| **k == 0).count();
    let body = rep.mesh.parts.iter().filter(|k| **k == 1).count();
    assert_eq!((face, body), (30, 54));
    for (x, k) in rep.mesh.points.iter().zip(&rep.mesh.parts) {
        assert_eq!(*k == 0, x[0] > 0.4, "interface point at {x:?} in part {k}");
    }
    // The body displaced by 2 mm, the face held: the face's particles stay.
    let n = rep.mesh.len();
    let mut d = vec![0.0; 3 * n];
    for (i, k) in rep.mesh.parts.iter().enumerate() {
        if *k == 1 {
            d[3 * i] = 0.002;
        }
    }
    let mut adv = held(n, (0.0, 0.005), [0.0; 3]);
    adv.fields[0] = Field::new("displacement", 3, d);
    p.advance(&adv).expect("the window advances");
    let s = p.solver().expect("configured").state();
    for i in 0..s.pos.len() {
        if s.patch[i] != u32::MAX {
            let want = if s.rest[i][0] > 0.4 { 0.0 } else { 0.002 };
            assert!(
                (s.pos[i][0] - s.rest[i][0] - want).abs() < 1e-12,
                "particle {i}"
            );
        }
    }
}

/// The body moves as the field says: every one of its particles, wall and
/// dummy, sits at its rest position plus the displacement.
#[test]
fn the_body_follows_the_displacement() {
    let (mut p, rep) = configure(PLATE);
    let n = rep.mesh.len();
    let d = [0.002, 0.0005, 0.0];
    p.advance(&held(n, (0.0, 0.005), d))
        .expect("the window advances");
    let s = p.solver().expect("configured").state();
    let mut moved = 0;
    for i in 0..s.pos.len() {
        if s.patch[i] != u32::MAX {
            for ((x, r), d) in s.pos[i].iter().zip(&s.rest[i]).zip(&d).take(2) {
                assert!((x - r - d).abs() < 1e-12);
            }
            moved += 1;
        }
    }
    // The 4 × 25 cells: shell walls and the inner dummies.
    assert_eq!(moved, 100);
}

/// Water 0.2 m deep on the left, 0.1 m on the right: after 0.3 s at rest
/// each side's force Σ P a (the interface pressures times their lengths)
/// is the hydrostatic ρ g H² / 2 (196.2 and 49.05 N/m) within 5 % (the
/// wall particles sit l0/2 off the face: an O(l0/H) discretization, l0/H
/// = 0.05 on the shallow side), and
/// so is the net force −Σ P a n_x, ρ g (H_l² − H_r²) / 2 = 147.15 N/m.
#[test]
fn unequal_water_gives_the_net_hydrostatic_force() {
    let two_depths = PLATE.replace(
        "[[fluid.water]]\nmin = [0.0, 0.0]\nmax = [0.4, 0.2]\n",
        "[[fluid.water]]\nmin = [0.0, 0.0]\nmax = [0.18, 0.2]\n[[fluid.water]]\nmin = [0.22, 0.0]\nmax = [0.4, 0.1]\n",
    );
    assert_ne!(two_depths, PLATE);
    // l0 = 5 mm: 20 layers on the shallow side.
    let two_depths = two_depths.replace("spacing = 0.01", "spacing = 0.005");
    let (mut p, rep) = configure(&two_depths);
    let n = rep.mesh.len();
    let mut t = 0.0;
    let mut reply = None;
    while t < 0.3 - 1e-9 {
        reply = Some(
            p.advance(&held(n, (t, 0.05), [0.0; 3]))
                .expect("the window advances"),
        );
        t += 0.05;
    }
    let pressure = &reply.expect("advanced").fields[0].values;
    let (mut left, mut right) = (0.0, 0.0);
    for ((pr, m), a) in pressure.iter().zip(&rep.mesh.normals).zip(&rep.mesh.areas) {
        if m[0] < 0.0 {
            left += pr * a;
        } else if m[0] > 0.0 {
            right += pr * a;
        }
    }
    let side = |h: f64| 1000.0 * 9.81 * h * h / 2.0;
    eprintln!(
        "left {left:.2} N/m, right {right:.2} N/m, net {:.2} N/m",
        left - right
    );
    for (name, f, exact) in [
        ("left", left, side(0.2)),
        ("right", right, side(0.1)),
        ("net", left - right, side(0.2) - side(0.1)),
    ] {
        assert!(
            (f - exact).abs() < 0.05 * exact,
            "{name}: {f} N/m, hydrostatic {exact}"
        );
    }
}

fn error(text: &str, set: &str) -> String {
    let doc = SceneDoc::from_text("test.toml", text, &[set.to_string()]).expect("the scene parses");
    match build(&doc) {
        Ok(_) => panic!("expected an error with {set}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_bodies_are_refused_with_the_key() {
    let cases = [
        (
            "fluid.flexible_body=[{min=[0.18,0.0],max=[0.19,0.25]}]",
            "fluid.flexible_body[0].max",
            "at least 3 spacings",
        ),
        (
            "fluid.flexible_body=[{min=[0.18,0.0],max=[0.2,0.25]}]",
            "fluid.flexible_body[0].max",
            "reaches through it",
        ),
        (
            "fluid.flexible_body=[{min=[0.18,0.0],max=[0.22,0.35]}]",
            "fluid.flexible_body[0]",
            "outside the tank",
        ),
        (
            "fluid.flexible_body=[{min=[0.18,0.0],max=[0.22]}]",
            "fluid.flexible_body[0].max",
            "2 values",
        ),
        (
            "fluid.flexible_body=[{min=[0.1,0.0],max=[0.13,0.2]},{min=[0.12,0.1],max=[0.15,0.2]}]",
            "fluid.flexible_body[1]",
            "overlaps or touches fluid.flexible_body[0]",
        ),
        (
            "fluid.flexible_body=[{min=[0.1,0.0],max=[0.13,0.2]},{min=[0.13,0.0],max=[0.16,0.2]}]",
            "fluid.flexible_body[1]",
            "overlaps or touches fluid.flexible_body[0]",
        ),
        (
            "fluid.obstacle=[{min=[0.2,0.2],max=[0.3,0.3]}]",
            "fluid.obstacle[0]",
            "overlaps",
        ),
    ];
    for (set, key, what) in cases {
        let e = error(PLATE, set);
        assert!(e.contains(key) && e.contains(what), "{set}: {e}");
    }
}

/// `tank.flexible_patch`: only the face's cells inside the box are the
/// interface (the x_max face of a 0.3 m wall, its lower 0.1 m: 10 wall
/// particles and the dummies behind them move, the rest of the face
/// stays); bad patches are refused with the key.
#[test]
fn a_patch_of_the_flexible_face_is_its_interface() {
    let text = PLATE
        .replace(
            "tank = { size = [0.4, 0.3] }",
            "tank = { size = [0.4, 0.3], flexible_wall = \"x_max\", flexible_patch = { min = [0.4, 0.0], max = [0.4, 0.1] } }",
        )
        .replace(
            "[[fluid.flexible_body]]\nmin = [0.18, 0.0]\nmax = [0.22, 0.25]\n",
            "",
        );
    let (mut p, rep) = configure(&text);
    let n = rep.mesh.len();
    assert_eq!(n, 10);
    assert!(rep
        .mesh
        .points
        .iter()
        .all(|x| x[1] < 0.1 && (x[0] - 0.405).abs() < 1e-12));
    assert!(rep.mesh.normals.iter().all(|m| *m == [-1.0, 0.0, 0.0]));
    p.advance(&held(n, (0.0, 0.005), [-0.001, 0.0, 0.0]))
        .expect("the window advances");
    let s = p.solver().expect("configured").state();
    for i in 0..s.pos.len() {
        let moved = (s.pos[i][0] - s.rest[i][0]).abs() > 0.0;
        if s.kind[i] != fluid_node::Kind::Fluid {
            assert_eq!(
                moved,
                s.patch[i] != u32::MAX,
                "boundary particle {i} at {:?}",
                s.rest[i]
            );
        }
    }
    let base = text.replace(
        ", flexible_patch = { min = [0.4, 0.0], max = [0.4, 0.1] }",
        "",
    );
    for (set, key, what) in [
        (
            "fluid.tank.flexible_patch={min=[0.4,0.0],max=[0.4,0.015]}",
            "fluid.tank.flexible_patch.max",
            "two spacings",
        ),
        (
            "fluid.tank.flexible_patch={min=[0.4,0.2],max=[0.4,0.4]}",
            "fluid.tank.flexible_patch",
            "beyond the x_max face",
        ),
    ] {
        let e = error(&base, set);
        assert!(e.contains(key) && e.contains(what), "{set}: {e}");
    }
    let e = error(
        PLATE,
        "fluid.tank.flexible_patch={min=[0.4,0.0],max=[0.4,0.1]}",
    );
    assert!(e.contains("needs fluid.tank.flexible_wall"), "{e}");
}

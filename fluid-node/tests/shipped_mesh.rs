//! The shipped scene with a mesh obstacle,
//! `deploy/scenes/dam-break-3d-cylinder.toml`: its cylinder read from
//! `meshes/cylinder.stl` (beside the scene) is closed and outward, the same
//! surface as `meshes/cylinder.obj`, with the signed depth of the cylinder;
//! the dam break runs; and in the same tank at rest the sensors on the
//! cylinder's facet and on the downstream wall read the hydrostatic load.

use fluid_node::mesh::TriMesh;
use fluid_node::participant::{build, FluidScene};
use fluid_node::Fluid;
use scene::SceneDoc;
use std::collections::HashMap;
use std::path::Path;

const SCENE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../deploy/scenes/dam-break-3d-cylinder.toml"
);

/// The cylinder as the scene places it (meshes/make_meshes.py's defaults):
/// axis at (0.45, 0.15) m, circumradius 0.04 m, 0.25 m tall, 24 facets.
const AXIS: [f64; 2] = [0.45, 0.15];
const RADIUS: f64 = 0.04;
const HEIGHT: f64 = 0.25;
const FACETS: usize = 24;

fn scene(sets: &[String]) -> (FluidScene, Fluid) {
    let doc = SceneDoc::load(Path::new(SCENE), sets).expect("the shipped scene reads");
    build(&doc).expect("the shipped scene builds")
}

fn the_mesh(sets: &[String]) -> TriMesh {
    let (sc, _) = scene(sets);
    assert_eq!(sc.fluid.meshes.len(), 1);
    sc.fluid.meshes[0].clone()
}

/// Every directed edge once and its reverse once (closed, consistently
/// wound), the corners matched by their coordinates.
fn assert_closed_and_consistent(m: &TriMesh) {
    let key = |v: &[f64; 3]| v.map(f64::to_bits);
    let mut edges: HashMap<([u64; 3], [u64; 3]), usize> = HashMap::new();
    for t in &m.tris {
        for e in 0..3 {
            *edges.entry((key(&t[e]), key(&t[(e + 1) % 3]))).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &edges {
        assert_eq!(n, 1, "an edge used twice in the same direction");
        assert_eq!(edges.get(&(b, a)), Some(&1), "an edge without its reverse");
    }
}

/// The enclosed volume, Σ a·(b × c) / 6: positive when the winding is
/// outward.
fn volume(m: &TriMesh) -> f64 {
    m.tris
        .iter()
        .map(|[a, b, c]| {
            let bc = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            (a[0] * bc[0] + a[1] * bc[1] + a[2] * bc[2]) / 6.0
        })
        .sum()
}

/// The STL loads closed and outward, with the prism's volume
/// ½ N R² sin(2π/N) h; the depth at the centre is the distance to the
/// nearest facet, R cos(π/N), and outside it is minus the distance to the
/// surface; the OBJ twin gives the same triangles to the STL's f32.
#[test]
fn the_shipped_cylinder_is_closed_and_the_same_in_stl_and_obj() {
    let stl = the_mesh(&[]);
    assert!(stl.file.ends_with("cylinder.stl"), "{}", stl.file);
    assert_eq!(stl.tris.len(), 4 * FACETS);
    assert_closed_and_consistent(&stl);
    let n = FACETS as f64;
    let angle = std::f64::consts::PI / n;
    let prism = 0.5 * n * RADIUS * RADIUS * (2.0 * angle).sin() * HEIGHT;
    let v = volume(&stl);
    assert!(
        (v - prism).abs() < 1e-6 * prism,
        "volume {v} against {prism}"
    );

    let apothem = RADIUS * angle.cos();
    let centre = [AXIS[0], AXIS[1], 0.5 * HEIGHT];
    let d = stl.depth(&centre);
    assert!(
        d > 0.0 && (d - apothem).abs() < 1e-6,
        "depth {d} at the centre"
    );
    let upstream = [AXIS[0] - apothem - 0.1, AXIS[1], 0.1];
    let d = stl.depth(&upstream);
    assert!(d < 0.0 && (d + 0.1).abs() < 1e-6, "depth {d} upstream");
    let above = [AXIS[0], AXIS[1], HEIGHT + 0.03];
    let d = stl.depth(&above);
    assert!(d < 0.0 && (d + 0.03).abs() < 1e-6, "depth {d} above");

    let obj = the_mesh(&["fluid.mesh.0.file=meshes/cylinder.obj".to_string()]);
    assert!(obj.file.ends_with("cylinder.obj"), "{}", obj.file);
    assert_eq!(obj.tris.len(), stl.tris.len());
    for (k, (a, b)) in obj.tris.iter().zip(&stl.tris).enumerate() {
        for (va, vb) in a.iter().zip(b) {
            for (xa, xb) in va.iter().zip(vb) {
                assert!((xa - xb).abs() < 1e-6, "triangle {k}: {a:?} against {b:?}");
            }
        }
    }
    for x in [centre, upstream, above, [0.42, 0.13, 0.2]] {
        assert!((obj.depth(&x) - stl.depth(&x)).abs() < 1e-6, "at {x:?}");
    }
}

/// The dam break of the scene runs its first 0.03 s (30 steps of 1 ms)
/// without error (a particle through a wall or the cylinder would be one):
/// every position finite, and the column's top has fallen.
#[test]
fn the_shipped_scene_runs_its_first_steps() {
    let (sc, mut fluid) = scene(&["run.end_time=0.03".to_string()]);
    let top = |f: &Fluid| f.state().pos.iter().map(|p| p[2]).fold(0.0, f64::max);
    let top0 = top(&fluid);
    let n = fluid
        .advance_to(sc.run.end_time, None, |_| {})
        .expect("the first steps");
    assert_eq!(n, 30);
    assert!(fluid.state().pos.iter().flatten().all(|x| x.is_finite()));
    let fallen = top0 - top(&fluid);
    assert!(fallen > 1e-3, "the column's top fell {fallen} m");
}

/// Water blocks of a still layer `depth` deep filling the tank but a
/// ring round the cylinder: in each row of cells the chord of a circle
/// half a spacing wider than the cylinder is left dry, so that no particle
/// starts within half a spacing of the surface.
fn still_layer(l0: f64, depth: f64) -> String {
    let (length, width) = (0.75, 0.3);
    let block = |x: [f64; 2], y: [f64; 2]| {
        format!(
            "{{min=[{:?},{:?},0.0],max=[{:?},{:?},{depth:?}]}}",
            x[0], y[0], x[1], y[1]
        )
    };
    let reach = RADIUS + 0.5 * l0;
    let rows = (width / l0).round() as usize;
    let mut blocks = Vec::new();
    let mut dry_rows = Vec::new();
    for j in 0..rows {
        let dy = (j as f64 + 0.5) * l0 - AXIS[1];
        if dy.abs() < reach {
            dry_rows.push(j);
            let c = (reach * reach - dy * dy).sqrt();
            let y = [j as f64 * l0, (j + 1) as f64 * l0];
            blocks.push(block([0.0, AXIS[0] - c], y));
            blocks.push(block([AXIS[0] + c, length], y));
        }
    }
    let (first, last) = (dry_rows[0], dry_rows[dry_rows.len() - 1]);
    blocks.push(block([0.0, length], [0.0, first as f64 * l0]));
    blocks.push(block([0.0, length], [(last + 1) as f64 * l0, width]));
    format!("fluid.water=[{}]", blocks.join(","))
}

/// The tank at rest, water 0.09 m deep round the cylinder (6 spacings;
/// dynamic stabilization 0.2 as in `hydrostatic-3d.toml`), 0.6 s: the
/// means over 0.4–0.6 s of the force on the downstream wall against
/// ρ g W H² / 2 = 11.92 N, of the sensor at the foot of the facet facing
/// the flow (z = 0.015 m) against ρ g (H − z) = 736 Pa, and of the force on
/// that facet (0.01044 m wide) against ρ g w H² / 2 = 0.415 N. Measured:
/// −9 %, −19 % and −23 %. The wall is still rising from the start (the
/// ring round the cylinder fills); the cylinder's facet is off the lattice
/// and the particles next to it carry up to 35 % less than the hydrostatic
/// pressure at this resolution (docs/walls.md § What is left), so the
/// tolerances are 10 %, 25 % and 30 %: they tell a hydrostatic load from
/// none or from the start's 80 % deficit, not the model's bias.
#[test]
fn at_rest_the_cylinder_and_the_wall_carry_the_hydrostatic_load() {
    let (l0, depth) = (0.015, 0.09);
    let sets = [
        still_layer(l0, depth),
        "fluid.stabilization.dynamic_stabilization=0.2".to_string(),
    ];
    let (_, mut fluid) = scene(&sets);
    fluid
        .advance_to(0.6, None, |_| {})
        .expect("the tank at rest");
    let columns = fluid.sensor_columns().to_vec();
    let rows = fluid.take_sensor_rows();
    let width = columns.len() + 1;
    let mean = |name: &str| {
        let c = 1 + columns.iter().position(|n| n == name).expect(name);
        let late: Vec<f64> = rows
            .chunks_exact(width)
            .filter(|r| r[0] > 0.4)
            .map(|r| r[c])
            .collect();
        late.iter().sum::<f64>() / late.len() as f64
    };
    let rho_g = 1000.0 * 9.81;
    let facet = 2.0 * RADIUS * (std::f64::consts::PI / FACETS as f64).sin();
    let expected = [
        ("F_wall", 0.5 * rho_g * 0.3 * depth * depth, 0.10),
        ("S_pier", rho_g * (depth - l0), 0.25),
        ("F_pier", 0.5 * rho_g * facet * depth * depth, 0.30),
    ];
    for (name, want, tolerance) in expected {
        let got = mean(name);
        let err = got / want - 1.0;
        eprintln!("{name}: {got:.4} against {want:.4} ({:+.1} %)", 100.0 * err);
        assert!(err.abs() < tolerance, "{name}: {got} against {want}");
    }
}

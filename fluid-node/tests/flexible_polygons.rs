//! The tank's flexible face as a polygon wall (`fluid.walls = "polygons"`
//! with `tank.flexible_wall`): its patches are the interface, they read
//! the fluid's pressure, the face follows the displacements it is given
//! (within a spacing), and what it cannot take is refused by name.

use fluid_node::participant::{build, FluidParticipant};
use fluid_node::Fluid;
use proto::{Configure, Participant, PROTOCOL_VERSION};
use scene::SceneDoc;

/// Water at rest, 0.1 m deep, in a 2D tank 0.2 m wide and 0.15 m tall
/// whose right wall is flexible; spacing 0.01 m.
const TANK: &str = r#"
[run]
name = "flexible-polygons"
end_time = 0.2
output_interval = 0.01
[fluid]
dimension = 2
spacing = 0.01
viscosity = 1e-6
dt = 5e-4
walls = "polygons"
tank = { size = [0.2, 0.15], flexible_wall = "x_max" }
[[fluid.water]]
min = [0.0, 0.0]
max = [0.2, 0.1]
"#;

fn fluid(sets: &[&str]) -> Result<Fluid, String> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let doc = SceneDoc::from_text("test.toml", TANK, &sets).map_err(|e| e.to_string())?;
    build(&doc).map(|b| b.1).map_err(|e| e.to_string())
}

/// One patch per lattice cell of the face (15 up the 0.15 m wall), on the
/// face x = 0.2 m, each of the cell's length; the participant says its
/// interface samples a surface.
#[test]
fn the_face_is_one_patch_per_cell_on_the_face() {
    let mut f = fluid(&[]).expect("the scene builds");
    let pts = f.interface_points();
    assert_eq!(pts.len(), 15);
    for (k, p) in pts.iter().enumerate() {
        assert!((p[0] - 0.2).abs() < 1e-12 && (p[1] - (k as f64 + 0.5) * 0.01).abs() < 1e-12);
    }
    let mut p = FluidParticipant::new();
    let mesh = p
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: TANK.to_string(),
            threads: 0,
        })
        .expect("configured")
        .mesh;
    assert!(mesh.surface && mesh.elements.is_empty());
    assert_eq!(mesh.areas, vec![0.01; 15]);
    assert!(mesh.normals.iter().all(|n| *n == [-1.0, 0.0, 0.0]));
}

/// At rest (0.5 s, dynamic stabilization 0.2 as in the shipped tanks at
/// rest) the patches deeper than 0.04 m read ρ g (H − y) within 1 % of
/// ρ g H (measured within 0.6 %); the four within 0.04 m of the free
/// surface read less, down to none, but never more (the free surface's
/// particles are held at P = 0), and the dry ones nothing. The force on
/// the face is within 6 % of ρ g H² / 2 (measured 4.7 % low, nearly all
/// of it from those four patches).
#[test]
fn at_rest_the_patches_read_the_hydrostatic_pressure() {
    let mut f =
        fluid(&["fluid.stabilization.dynamic_stabilization=0.2"]).expect("the scene builds");
    f.advance_to(0.5, None, |_| {}).expect("advanced");
    let p = f.interface_pressure();
    let pts = f.interface_points();
    let (rho_g, h) = (1000.0 * 9.81, 0.1);
    for (x, pk) in pts.iter().zip(&p) {
        let want = (rho_g * (h - x[1])).max(0.0);
        let at = format!("patch at y = {}: {pk:.1} Pa against {want:.1}", x[1]);
        if x[1] < h - 0.04 {
            assert!((pk - want).abs() < 0.01 * rho_g * h, "{at}");
        } else {
            assert!(*pk >= 0.0 && *pk <= want + 0.01 * rho_g * h, "{at}");
        }
        if x[1] > h + 0.005 {
            assert_eq!(*pk, 0.0, "{at}");
        }
    }
    let force: f64 = p.iter().map(|pk| pk * 0.01).sum();
    let want = 0.5 * rho_g * h * h;
    assert!(
        (force - want).abs() < 0.06 * want,
        "{force} N/m against {want}"
    );
}

/// A displacement of more than a spacing along the face's normal stops the
/// step naming the patch; a flexible body is refused with polygon walls.
#[test]
fn what_the_face_cannot_take_is_named() {
    let mut f = fluid(&[]).expect("the scene builds");
    let mut d = vec![[0.0; 3]; 15];
    d[4] = [0.012, 0.0, 0.0];
    let v = vec![[0.0; 3]; 15];
    let e = f.step(5e-4, Some((&d, &v))).unwrap_err().to_string();
    assert!(e.contains("patch 4 moved 1.2000e-2 m"), "{e}");
    let Err(e) = fluid(&["fluid.flexible_body=[{min=[0.06,0.0],max=[0.11,0.05]}]"]) else {
        panic!("a flexible body with polygon walls was accepted");
    };
    assert!(
        e.contains("fluid.walls") && e.contains("flexible_body"),
        "{e}"
    );
}

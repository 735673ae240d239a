//! A coupled case with a known answer: a 2D tank of water at rest
//! whose right wall is a clamped–clamped Euler–Bernoulli beam
//! (`deploy/scenes/hydrostatic-2d-elastic-wall.toml`). At rest the wall
//! carries q(y) = ρ g (H − y) below the water line and its deflection is
//! w(u) = ∫ G(u, a) q(a) da / EI with the clamped–clamped Green's function
//! (Roark: a unit load at a, b = L − a: G = b² u² (3aL − (2a + L)u) / (6L³)
//! for u ≤ a, and G(u, a) = G(L − u, L − a) beyond). Both the explicit and
//! the implicit scheme must reach it: tolerance 5 % at three points (the MPS
//! hydrostatic pressure itself is within 3 % of ρgH, fluid-node's tests).

mod common;

use coupler::config::{CouplingConfig, MappingKind, SchemeKind};
use coupler::run::{run, Quiet, RunOptions};
use coupler::scheme::Coupling;
use fluid_node::participant::FluidParticipant;
use fsi_tools::stats::probe_stats;
use scene::SceneDoc;
use structure_node::participant::StructureParticipant;

/// The wall's height (the beam's length) and the water depth.
const L: f64 = 0.3;
const H: f64 = 0.2;

/// Analytic deflection at height y of a beam over 0 ≤ y ≤ `l` (beam
/// coordinate u = l − y from its top), loaded by ρ g (H − y) where wet.
fn analytic(y: f64, l: f64) -> f64 {
    let ei = 1.0e9 * 0.02f64.powi(3) / 12.0;
    let n = 20_000;
    let u = l - y;
    let wet = H.min(l);
    let mut s = 0.0;
    for k in 0..n {
        // midpoint rule over the wetted height η ∈ [0, min(H, l)]
        let eta = (k as f64 + 0.5) * wet / n as f64;
        let q = 1000.0 * 9.81 * (H - eta);
        s += common::clamped_clamped(u, l - eta, l) * q * wet / n as f64;
    }
    s / ei
}

/// What a run of the resting tank gives: the mean deflection over the last
/// 0.1 s at y = 0.05, 0.10, 0.15 m, and the bottom pressure probe's mean and
/// standard deviation over 0.1–0.4 s.
struct Rest {
    w: Vec<f64>,
    p_mean: f64,
    p_sd: f64,
}

fn run_scheme(scheme: (SchemeKind, MappingKind), sets: &[&str], ys: &[f64]) -> Rest {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let path = common::shipped("hydrostatic-2d-elastic-wall.toml");
    let csv = common::resting_rows_mapped(&path, scheme, &sets, 0.4);
    let stats = |from: f64, names: &[&str]| {
        let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
        probe_stats(&csv, "hydrostatic-wall", from, f64::INFINITY, &names).unwrap()
    };
    // Mean of the last 0.1 s of each displacement probe.
    let names: Vec<String> = ys.iter().map(|y| format!("w_{y:.2}")).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let w = stats(0.3, &names).iter().map(|s| s.mean).collect();
    let p = &stats(0.1, &["P_bottom"])[0];
    let (p_mean, p_sd) = (p.mean, p.sd);
    Rest { w, p_mean, p_sd }
}

/// The deflections at y = 0.05, 0.10, 0.15 m against the analytic ones,
/// each within `tol` (relative), for both schemes; and the bottom pressure
/// (probe at y = 0.005 m) steady at the hydrostatic ρ g (H − y): mean within
/// 3 % (fluid-node's hydrostatic tolerance), standard deviation over
/// 0.1–0.4 s below 3 % of it. The second bound is what the cap on the
/// blend γ of eq. 6 (`fluid.ppe.gamma_max`, 0.05) is for: measured 0.5–0.7 %
/// with it; `coupler run` of the scene gave 45 % with the cap at 0.5
/// (γ = 0.25 at this scene's Δt = 5e-4),
/// which is the paper's density-term stiffness γρ/Δt² (γ = 0.01 at 1e-4).
fn check_deflection(sets: &[&str], tol: f64) {
    check_wall(sets, tol, L, &[0.05, 0.10, 0.15]);
}

/// [`check_deflection`] for a beam of length `l` from the floor up (the
/// whole wall, or a `tank.flexible_patch` of it), at the heights `ys`.
fn check_wall(sets: &[&str], tol: f64, l: f64, ys: &[f64]) {
    check_mapped(MappingKind::Auto, sets, tol, (l, ys));
}

/// [`check_wall`] with the mapping `mapping`.
fn check_mapped(mapping: MappingKind, sets: &[&str], tol: f64, (l, ys): (f64, &[f64])) {
    let p_exact = 1000.0 * 9.81 * (H - 0.005);
    for scheme in [SchemeKind::Explicit, SchemeKind::Implicit] {
        let rest = run_scheme((scheme, mapping), sets, ys);
        for (y, w) in ys.iter().zip(&rest.w) {
            let exact = analytic(*y, l);
            let err = (w - exact).abs() / exact;
            eprintln!(
                "{sets:?} {scheme:?}: w({y}) = {w:.4e}, analytic {exact:.4e}, error {:.2} %",
                err * 100.0
            );
            assert!(err < tol, "{scheme:?} at y = {y}: {w:.4e} vs {exact:.4e}");
        }
        let (m, sd) = (rest.p_mean, rest.p_sd);
        eprintln!(
            "{sets:?} {scheme:?}: P_bottom mean {m:.1} Pa (hydrostatic {p_exact:.1}), sd {sd:.1} Pa ({:.2} %)",
            sd / p_exact * 100.0
        );
        assert!(
            (m - p_exact).abs() < 0.03 * p_exact,
            "{scheme:?}: bottom pressure {m:.1} Pa vs {p_exact:.1}"
        );
        assert!(
            sd < 0.03 * p_exact,
            "{scheme:?}: bottom pressure not steady, sd {sd:.1} Pa"
        );
    }
}

#[test]
fn elastic_wall_of_a_resting_tank_deflects_as_the_beam_under_hydrostatic_load() {
    check_deflection(&[], 0.05);
}

/// The same wall flexible over its lower 0.15 m only (`tank.flexible_patch`,
/// the beam clamped at y = 0 and 0.15 m; the rest of the face rigid): the
/// deflection is that beam's under the hydrostatic load, within 5 %.
#[test]
fn a_flexible_patch_of_the_wall_deflects_as_its_own_beam() {
    check_wall(
        &[
            "fluid.tank.flexible_patch={min=[0.2,0.0],max=[0.2,0.15]}",
            "structure.origin=[0.205,0.15]",
            "structure.size=[0.15]",
            "structure.elements=[6]",
            "probe=[{name=\"P_bottom\",kind=\"pressure\",position=[0.205,0.005]},{name=\"w_0.05\",kind=\"displacement\",position=[0.205,0.05]},{name=\"w_0.10\",kind=\"displacement\",position=[0.205,0.10]}]",
        ],
        0.05,
        0.15,
        &[0.05, 0.10],
    );
}

/// The same wall as a polygon wall (`fluid.walls = "polygons"`): the face
/// is the beam's own surface, moved and loaded through its elements'
/// shape functions (`coupler/src/shape.rs`). Within 3 % of the beam;
/// measured over 0.3–0.4 s 2.0–2.2 % below it with either scheme (over
/// 0.3–1.5 s of the shipped scene, implicit: within 0.13 %).
#[test]
fn a_polygon_wall_deflects_as_the_beam_through_its_shape_functions() {
    check_deflection(&["fluid.walls=\"polygons\""], 0.03);
}

/// KFBI on the polygon wall's patches (`coupling.mapping = "kfbi"`), the
/// mapping the shape functions are compared with: within 5 % (measured
/// 2.0–2.2 % below over 0.3–0.4 s; on this smooth load the two agree).
#[test]
fn kfbi_maps_the_polygon_walls_patches_too() {
    let ys = [0.05, 0.10, 0.15];
    check_mapped(
        MappingKind::Kfbi,
        &["fluid.walls=\"polygons\""],
        0.05,
        (L, &ys),
    );
}

/// Dynamic stabilization pushes the water away from wall particles closer
/// than l0, a force that the structure would never feel (it is loaded by
/// the interface pressures only), so it leaves the flexible wall's
/// particles out. Measured with them in (explicit): 3.4 / 4.3 / 5.4 % below
/// the analytic deflection; left out: 2.5–2.9 %. Checked within 3.3 %.
#[test]
fn dynamic_stabilization_leaves_the_wall_load_to_the_pressures() {
    check_deflection(&["fluid.stabilization.dynamic_stabilization=0.2"], 0.033);
}

/// Added-mass stress test with the real MPS fluid: the wall of the
/// resting tank made light and flexible (ρ = 500 kg/m³, h = 5 mm, E = 0.5 GPa:
/// 2.5 kg/m² against roughly ρ_w H ≈ 200 kg/m² of water moving with it). The
/// explicit scheme must fail (the deflection grows until the fluid breaks
/// down); the implicit scheme with Aitken must converge every window.
/// Slow (about a minute on 2 cores): `cargo test -p coupler --test hydrostatic_wall -- --ignored`.
#[test]
#[ignore]
fn light_wall_explicit_fails_implicit_converges() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../deploy/scenes/hydrostatic-2d-elastic-wall.toml"
    );
    let sets: Vec<String> = [
        "structure.density=500",
        "structure.thickness=0.005",
        "structure.youngs_modulus=5e8",
        "structure.rayleigh_alpha1=0",
        "run.end_time=0.1",
        "run.vtk=false",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let doc = SceneDoc::load(std::path::Path::new(path), &sets).unwrap();
    let run_with = |cfg: CouplingConfig| {
        let mut c = Coupling::new(
            Some(Box::new(FluidParticipant::new())),
            Some(Box::new(StructureParticipant::new())),
            &doc.text,
            0,
            cfg,
        )
        .unwrap();
        let opts = RunOptions {
            sensor_smoothing: scene::SENSOR_SMOOTHING,
            name: "light-wall".into(),
            end_time: 0.1,
            output_interval: 0.01,
            probe_interval: 0.01,
            vtk: false,
            out: None,
            checkpoint_interval: 0,
            resume: false,
        };
        let r = run(&mut c, &opts, &mut Quiet);
        (
            r.is_ok(),
            c.total_iterations as f64 / c.windows().max(1) as f64,
        )
    };
    let (ok, _) = run_with(CouplingConfig {
        scheme: SchemeKind::Explicit,
        ..CouplingConfig::default()
    });
    assert!(
        !ok,
        "the explicit scheme should break down on the light wall"
    );
    let (ok, mean) = run_with(CouplingConfig {
        acceleration: coupler::config::AccelerationKind::Aitken,
        max_iterations: 200,
        ..CouplingConfig::default()
    });
    eprintln!("Aitken: mean iterations per window {mean:.2}");
    assert!(ok, "implicit Aitken should converge");
}

/// A structure mesh too coarse for the particles is refused naming the
/// structure and the ratio: the resting tank's wall on 3 elements (nodes
/// 0.1 m apart, 10 particle spacings) deflected 9.7 % off the beam's at
/// y = 0.05 m; on 4 (7.5 spacings) within 4.8 %, which is accepted.
#[test]
fn a_structure_mesh_too_coarse_for_the_particles_is_refused() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../deploy/scenes/hydrostatic-2d-elastic-wall.toml"
    );
    let couple = |elements: &str| {
        let sets = [format!("structure.elements=[{elements}]")];
        let doc = SceneDoc::load(std::path::Path::new(path), &sets).expect("the scene loads");
        Coupling::new(
            Some(Box::new(FluidParticipant::new())),
            Some(Box::new(StructureParticipant::new())),
            &doc.text,
            0,
            CouplingConfig::default(),
        )
    };
    let e = couple("3")
        .err()
        .expect("3 elements are refused")
        .to_string();
    assert!(
        e.contains("structure.elements")
            && e.contains("structure 0")
            && e.contains("10.0 particle spacings"),
        "{e}"
    );
    assert!(couple("4").is_ok());
}

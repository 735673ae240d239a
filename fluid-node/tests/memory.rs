//! The particle estimate and the memory check of `[fluid]`: a scene whose
//! particles would not fit is refused before anything is allocated, naming
//! `fluid.spacing`, the count and the memory; `fluid.max_memory_gb` lets it
//! go on; no shipped scene is refused.

use fluid_node::config::{mem_available, memory_limit};
use fluid_node::participant::{build, FluidScene};
use scene::SceneDoc;

const SMALL: &str = include_str!("../../deploy/scenes/default-elastic-small.toml");

fn doc(text: &str, sets: &[&str]) -> SceneDoc {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    SceneDoc::from_text("scene.toml", text, &sets).unwrap_or_else(|e| panic!("{e}"))
}

fn refusal(text: &str, sets: &[&str]) -> String {
    match build(&doc(text, sets)) {
        Ok(_) => panic!("{sets:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_spacing_of_a_nanometre_is_refused_naming_the_spacing() {
    let e = refusal(SMALL, &["fluid.spacing=1e-9"]);
    assert!(e.contains("`fluid.spacing`"), "{e}");
    assert!(!e.contains("fluid.tank.size"), "{e}");
    assert!(e.contains("particles") && e.contains("GB"), "{e}");
}

/// About 51 M fluid particles (the 0.002 m spacing of the small scene) need
/// about 58 GB: refused under a 1 GB limit, with the count and the estimate.
#[test]
fn too_many_particles_for_the_memory_are_refused_with_count_and_estimate() {
    let e = refusal(
        SMALL,
        &[
            "fluid.spacing=0.002",
            "fluid.max_memory_gb=1",
            "fluid.dt=1e-4",
        ],
    );
    assert!(e.contains("`fluid.spacing`"), "{e}");
    assert!(e.contains("5.1") && e.contains("e7 fluid"), "{e}");
    assert!(e.contains("GB") && e.contains("fluid.max_memory_gb"), "{e}");
}

/// The limit is the scene's: the same section passes the memory check
/// with a limit above its estimate (checked without building it).
#[test]
fn max_memory_gb_lets_a_large_scene_go_on() {
    let d = doc(
        SMALL,
        &[
            "fluid.spacing=0.002",
            "fluid.max_memory_gb=100",
            "fluid.dt=1e-4",
        ],
    );
    let sc: FluidScene = d.parse().unwrap_or_else(|e| panic!("{e}"));
    sc.fluid
        .check_memory(&d, memory_limit(sc.fluid.max_memory_gb))
        .unwrap_or_else(|e| panic!("refused under 100 GB: {e}"));
    let e = refusal(SMALL, &["fluid.max_memory_gb=-1"]);
    assert!(e.contains("`fluid.max_memory_gb`"), "{e}");
}

/// The estimate against the particles the geometry generates, within 10 %.
#[test]
fn the_estimate_is_the_generated_count() {
    for sets in [&[][..], &["fluid.spacing=0.03"][..]] {
        let d = doc(SMALL, sets);
        let (sc, fluid) = build(&d).unwrap_or_else(|e| panic!("{e}"));
        let (nf, total) = sc.fluid.estimated_particles();
        let (gf, gt) = (
            fluid.count(fluid_node::Kind::Fluid) as f64,
            fluid.len() as f64,
        );
        assert!(
            (nf - gf).abs() <= 0.1 * gf,
            "{sets:?}: fluid {nf} estimated, {gf} generated"
        );
        assert!(
            (total - gt).abs() <= 0.1 * gt,
            "{sets:?}: total {total} estimated, {gt} generated"
        );
    }
}

/// Every shipped scene with a fluid fits in 4 GB.
#[test]
fn no_shipped_scene_needs_more_than_4_gb() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/scenes");
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{dir}: {e}"));
    let mut checked = 0;
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let d = SceneDoc::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"));
        let Ok(sc) = d.parse::<FluidScene>() else {
            continue; // no [fluid]
        };
        let (_, total) = sc.fluid.estimated_particles();
        sc.fluid
            .check_memory(&d, (4e9, "in this test".into()))
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(total * sc.fluid.bytes_per_particle() < 4e9);
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} fluid scenes found in {dir}");
}

#[test]
fn mem_available_is_read_from_meminfo() {
    let text = "MemTotal:       32000000 kB\nMemFree:  100 kB\nMemAvailable:   24000000 kB\n";
    assert_eq!(mem_available(text), Some(24000000.0 * 1024.0));
    assert_eq!(mem_available("MemTotal: 5 kB\n"), None);
    assert_eq!(mem_available("MemAvailable: many kB\n"), None);
}

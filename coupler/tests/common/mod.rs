//! What the coupled resting-tank tests share: a shipped scene run in
//! process with the fluid and structure libraries, its probe rows as
//! `coupler stats` reads them from probes.csv.

use coupler::config::{CouplingConfig, MappingKind, SchemeKind};
use coupler::run::{run, Quiet, RunOptions};
use coupler::scheme::Coupling;
use fluid_node::participant::FluidParticipant;
use fsi_tools::plots::Csv;
use scene::SceneDoc;
use std::path::{Path, PathBuf};
use structure_node::participant::StructureParticipant;

/// A shipped scene's path.
pub fn shipped(scene: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/scenes")
        .join(scene)
}

/// The clamped–clamped beam of length `l`: deflection at u of a unit load
/// at a (Roark: b = L − a, G = b² u² (3aL − (2a + L)u) / (6L³) for u ≤ a,
/// and G(u, a) = G(L − u, L − a) beyond).
#[allow(dead_code)]
pub fn clamped_clamped(u: f64, a: f64, l: f64) -> f64 {
    if u > a {
        return clamped_clamped(l - u, l - a, l);
    }
    let b = l - a;
    b * b * u * u * (3.0 * a * l - (2.0 * a + l) * u) / (6.0 * l * l * l)
}

/// The cantilever clamped at y = 0: deflection at y of a unit load at η
/// (Roark: y² (3η − y) / 6 for y ≤ η, η² (3y − η) / 6 beyond).
#[allow(dead_code)]
pub fn cantilever(y: f64, eta: f64) -> f64 {
    if y <= eta {
        y * y * (3.0 * eta - y) / 6.0
    } else {
        eta * eta * (3.0 * y - eta) / 6.0
    }
}

/// Run the scene at `path` to `end_time` with `scheme` and the overrides
/// `sets` (no VTK), probes every 0.01 s; the rows with a `t` column.
#[allow(dead_code)]
pub fn resting_rows(path: &Path, scheme: SchemeKind, sets: &[String], end_time: f64) -> Csv {
    resting_rows_mapped(path, (scheme, MappingKind::Auto), sets, end_time)
}

/// [`resting_rows`] with the mapping `mapping`.
pub fn resting_rows_mapped(
    path: &Path,
    (scheme, mapping): (SchemeKind, MappingKind),
    sets: &[String],
    end_time: f64,
) -> Csv {
    let mut sets = sets.to_vec();
    sets.extend([format!("run.end_time={end_time}"), "run.vtk=false".into()]);
    let doc = SceneDoc::load(path, &sets).expect("the scene loads");
    let cfg = CouplingConfig {
        scheme,
        mapping,
        ..CouplingConfig::default()
    };
    let mut c = Coupling::new(
        Some(Box::new(FluidParticipant::new())),
        Some(Box::new(StructureParticipant::new())),
        &doc.text,
        0,
        cfg,
    )
    .expect("the scene couples");
    let opts = RunOptions {
        sensor_smoothing: scene::SENSOR_SMOOTHING,
        name: "resting".into(),
        end_time,
        output_interval: 0.01,
        probe_interval: 0.01,
        vtk: false,
        out: None,
        checkpoint_interval: 0,
        resume: false,
    };
    let r = run(&mut c, &opts, &mut Quiet).expect("the run completes");
    assert_eq!(r.summary["status"], "ok");
    Csv {
        header: std::iter::once("t".to_string())
            .chain(r.probe_names.iter().cloned())
            .collect(),
        rows: r
            .rows
            .iter()
            .map(|(t, v)| std::iter::once(*t).chain(v.iter().copied()).collect())
            .collect(),
    }
}

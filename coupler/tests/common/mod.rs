//! What the coupled resting-tank tests share: a shipped scene run in
//! process with the fluid and structure libraries, its probe rows as
//! `coupler stats` reads them from probes.csv.

use coupler::config::{CouplingConfig, SchemeKind};
use coupler::run::{run, Quiet, RunOptions};
use coupler::scheme::Coupling;
use fluid_node::participant::FluidParticipant;
use fsi_tools::plots::Csv;
use scene::SceneDoc;
use structure_node::participant::StructureParticipant;

/// Run `deploy/scenes/{scene}` to `end_time` with `scheme` and the
/// overrides `sets` (no VTK), probes every 0.01 s; the rows with a `t`
/// column.
pub fn resting_rows(scene: &str, scheme: SchemeKind, sets: &[String], end_time: f64) -> Csv {
    let path = format!("{}/../deploy/scenes/{scene}", env!("CARGO_MANIFEST_DIR"));
    let mut sets = sets.to_vec();
    sets.extend([format!("run.end_time={end_time}"), "run.vtk=false".into()]);
    let doc = SceneDoc::load(std::path::Path::new(&path), &sets).expect("the scene loads");
    let cfg = CouplingConfig {
        scheme,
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
        name: scene.into(),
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

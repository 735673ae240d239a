//! Structures inside the flow (`[[fluid.flexible_body]]`), coupled through
//! real processes, against published results.

use std::path::Path;
use std::time::Duration;
use tests::{csv, describe, run_with_limit, scene, scratch, summary};

/// Peak horizontal tip displacements (m) and their times (s) of the dam
/// break on an elastic plate (Walhorn et al. 2005), as nine methods
/// published them, digitised: Walhorn 2005, Idelsohn 2008, Rafiee &
/// Thiagarajan 2009, Ryzhakov 2010 and Li, from Mitsume 2023 (Adv. Model.
/// Simul. Eng. Sci. 10:11) in LandslideSIM/MaterialPointSolver.jl
/// `docs/assets/data/2d_water_structure/*.csv` (7115e8c); Meduri 2018 from
/// solids4foam `tutorials/fluidSolidInteraction/flexibleDamBreak/
/// referenceSolution/refSol.tsv` (e825b9a); Bogaers 2016, Liu 2013 and Sun
/// 2019 from Sun, Xi & Sun 2019 (J. Fluids Struct. 90:379) in
/// dineshadepu/fsi_etvf `code/sun_2019_*_x_displacement_*.csv` (1aaa417).
/// See docs/structures.md.
const PUBLISHED_PEAKS: [(f64, f64); 9] = [
    (0.0414, 0.238),
    (0.0482, 0.242),
    (0.0472, 0.255),
    (0.0420, 0.231),
    (0.0482, 0.243),
    (0.0491, 0.235),
    (0.0450, 0.232),
    (0.0465, 0.253),
    (0.0462, 0.217),
];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The shipped scene at a coarser spacing (4 mm: the plate 3 spacings
/// thick) to 0.3 s: the tip's peak is within 15 % of the published
/// methods' median (46.5 mm; they spread over 41–49 mm) and its time within
/// 0.02 s of theirs (0.238 s). Measured: 0.004 m gives 46.5 mm at 0.23 s,
/// 0.003 m 50.6 mm, 0.002 m 50.3 mm (docs/structures.md).
#[test]
fn dam_break_on_an_elastic_plate_meets_the_published_tip_displacement() {
    let out = scratch("elastic-plate");
    let mut cmd = tests::coupler_run(&scene("elastic-plate-dam-break-2d.toml"), &out);
    cmd.args(["--set", "fluid.spacing=0.004", "--set", "run.end_time=0.3"]);
    cmd.args(["--set", "run.vtk=false"]);
    let o = run_with_limit(&mut cmd, Duration::from_secs(600));
    assert!(o.status.success(), "{}", describe(&o));
    assert_eq!(summary(&out)["status"], "ok");
    meets_the_published_plate_peak(&out);
}

/// The largest value of probe `name` in `out/probes.csv` and its time.
fn peak(out: &Path, name: &str) -> (f64, f64) {
    let (head, rows) = csv(&out.join("probes.csv"));
    let c = head.iter().position(|h| h == name).expect("a probe column");
    let row = rows
        .iter()
        .max_by(|a, b| a[c].total_cmp(&b[c]))
        .expect("probe rows");
    (row[c], row[0])
}

/// The tip's peak within 15 % of the published methods' median and its
/// time within 0.02 s of theirs.
fn meets_the_published_plate_peak(out: &Path) {
    let (w, t) = peak(out, "tip");
    let w_ref = median(PUBLISHED_PEAKS.iter().map(|p| p.0).collect());
    let t_ref = median(PUBLISHED_PEAKS.iter().map(|p| p.1).collect());
    assert!(
        (w - w_ref).abs() <= 0.15 * w_ref,
        "tip peak {w} m against the published median {w_ref} m"
    );
    assert!(
        (t - t_ref).abs() <= 0.02,
        "tip peak at {t} s against the published {t_ref} s"
    );
}

/// The free end of Antoci et al.'s (2007) elastic gate as four published
/// numerical methods give it (x peak m, its time s, y peak m, its time s):
/// Khayyer et al. 2018 (ISPH–SPH), Ng et al. 2020 (SPH–VCPM) and Yang et
/// al. 2012 (SPH–FEM), digitised in dineshadepu/fsi_etvf
/// `code/ng_2020_elastic_dam_break_*` (2756ce3), and Yang et al. in
/// Milad-Rakhsha/Project-Chrono `data/fsi/ref_data/YangEtAl10{X,Y}.txt`
/// (6819b4f). The experiment (46.0 mm, 17.1 mm at 0.16 s) is met by none
/// of them in time: docs/structures.md.
const GATE_METHODS: [(f64, f64, f64, f64); 4] = [
    (0.0427, 0.115, 0.0148, 0.115),
    (0.0390, 0.116, 0.0137, 0.115),
    (0.0393, 0.120, 0.0131, 0.121),
    (0.0355, 0.102, 0.0101, 0.100),
];

/// The shipped gate at 1.25 mm (the gate 4 spacings thick) to 0.16 s: the
/// free end's horizontal and vertical peaks within 15 % of the published
/// methods' median and their times within 0.02 s. Measured at 1.25 mm:
/// 40.4 mm and 13.2 mm at 0.12 s (docs/structures.md).
#[test]
fn elastic_gate_meets_the_published_free_end_displacement() {
    let out = scratch("elastic-gate");
    let mut cmd = tests::coupler_run(&scene("elastic-gate-2d.toml"), &out);
    cmd.args([
        "--set",
        "fluid.spacing=0.00125",
        "--set",
        "run.end_time=0.16",
    ]);
    cmd.args(["--set", "run.vtk=false"]);
    let o = run_with_limit(&mut cmd, Duration::from_secs(900));
    assert!(o.status.success(), "{}", describe(&o));
    for (name, k) in [("tip_x", 0), ("tip_y", 2)] {
        let (w, t) = peak(&out, name);
        let w_ref = median(
            GATE_METHODS
                .iter()
                .map(|m| [m.0, m.1, m.2, m.3][k])
                .collect(),
        );
        let t_ref = median(
            GATE_METHODS
                .iter()
                .map(|m| [m.0, m.1, m.2, m.3][k + 1])
                .collect(),
        );
        assert!(
            (w - w_ref).abs() <= 0.15 * w_ref,
            "{name} peak {w} m against the methods' median {w_ref} m"
        );
        assert!(
            (t - t_ref).abs() <= 0.02,
            "{name} peak at {t} s against the methods' {t_ref} s"
        );
    }
}

/// 3D: the plate behind the dam break spanning the tank's width (0.04 m,
/// free along the side walls, ν = 0: it bends as the 2D beam) meets the
/// same published tip displacement as the 2D scene: peak within 15 % of
/// the methods' median, its time within 0.02 s. Measured at 0.004 m:
/// 43.6 mm at 0.24 s (112k particles, 93 s in release). Ignored: about
/// 2 minutes.
#[test]
#[ignore]
fn a_plate_spanning_a_3d_tank_meets_the_2d_published_tip_displacement() {
    let dir = scratch("elastic-plate-3d-extruded");
    let scene = dir.join("extruded.toml");
    let text = std::fs::read_to_string(tests::scene("elastic-plate-in-flow-3d.toml"))
        .expect("the shipped 3D scene");
    let text = text
        .replace("spacing = 0.008", "spacing = 0.004")
        .replace("size = [0.584, 0.2, 0.35]", "size = [0.584, 0.04, 0.32]")
        .replace("max = [0.146, 0.2, 0.292]", "max = [0.146, 0.04, 0.292]")
        .replace("min = [0.284, 0.048, 0.0]", "min = [0.292, 0.0, 0.0]")
        .replace("max = [0.308, 0.152, 0.08]", "max = [0.304, 0.04, 0.08]")
        .replace("origin = [0.296, 0.048, 0.0]", "origin = [0.298, 0.0, 0.0]")
        .replace("size = [0.104, 0.08]", "size = [0.04, 0.08]")
        .replace("elements = [13, 10]", "elements = [4, 16]")
        .replace("thickness = 0.016", "thickness = 0.012")
        // The default radius, 1.5 × the 5 mm element, reaches this shell.
        .replace("radius = 0.016\n", "")
        .replace(
            "position = [0.296, 0.1, 0.08]",
            "position = [0.298, 0.02, 0.08]",
        )
        .replace(
            "position = [0.296, 0.048, 0.08]",
            "position = [0.298, 0.0, 0.08]",
        );
    std::fs::write(&scene, text).expect("the scene file");
    let out = dir.join("out");
    let mut cmd = tests::coupler_run(&scene, &out);
    cmd.args(["--set", "run.end_time=0.3", "--set", "run.vtk=false"]);
    let o = run_with_limit(&mut cmd, Duration::from_secs(1800));
    assert!(o.status.success(), "{}", describe(&o));
    meets_the_published_plate_peak(&out);
}

//! Several structures in one scene (`[[structure]]`): each structure of a
//! two-beam scene moves exactly as the same beam alone in a single-table
//! scene (through the participant: mesh, forces, fields, probes, rotations;
//! through `structure-node solve`: probes.csv); a force on one structure
//! leaves the other at rest; two cantilevers of different stiffness under
//! tip loads reach P L³/(3 E I) each; bad arrays are refused naming the key.

use proto::{
    Advance, AdvanceReply, Configure, ConfigureReply, Field, Participant, PROTOCOL_VERSION,
};
use scene::SceneDoc;
use structure_node::participant::StructureParticipant;
use structure_node::Structures;

const RUN: &str = r#"
[run]
name = "two beams"
end_time = 0.02
output_interval = 0.005
"#;

const E: f64 = 2.0e11;
const L: f64 = 1.0;

/// The keys of a clamped–free steel beam along +y from [x, 0], thickness
/// `h`, with `extra` lines (damping, kinematics).
fn beam(name: Option<&str>, x: f64, h: f64, extra: &str) -> String {
    let name = name.map_or(String::new(), |n| format!("name = \"{n}\"\n"));
    format!(
        "{name}kind = \"beam\"\norigin = [{x}, 0.0]\naxis_u = [0.0, 1.0]\nsize = [{L}]\n\
         elements = [10]\nthickness = {h}\nwidth = 1.0\ndensity = 7800.0\n\
         youngs_modulus = {E}\ndt = 1e-3\nedges = {{ u_min = \"clamped\" }}\n{extra}\n"
    )
}

fn probe(name: &str, x: f64, y: f64) -> String {
    format!("[[probe]]\nname = \"{name}\"\nkind = \"displacement\"\nposition = [{x}, {y}]\n")
}

/// A scene of the beams `tables` as `[[structure]]` (or `[structure]` for
/// `single`), then `probes`.
fn scene_of(tables: &[String], probes: &str, single: bool) -> String {
    let header = if single {
        "[structure]\n"
    } else {
        "[[structure]]\n"
    };
    let mut s = RUN.to_string();
    for t in tables {
        s.push_str(header);
        s.push_str(t);
    }
    s + probes
}

fn configure(text: &str) -> (StructureParticipant, ConfigureReply) {
    let mut p = StructureParticipant::new();
    let reply = p
        .configure(&Configure {
            version: PROTOCOL_VERSION,
            scene: text.to_string(),
            threads: 0,
        })
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    (p, reply)
}

fn advance(p: &mut StructureParticipant, t: f64, dt: f64, force: Vec<f64>) -> AdvanceReply {
    p.advance(&Advance {
        defer: false,
        checkpoint: None,
        version: PROTOCOL_VERSION,
        window: 0,
        iteration: 0,
        t,
        dt,
        fields: vec![Field::new("force", 3, force)],
    })
    .unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn field<'a>(r: &'a AdvanceReply, name: &str) -> &'a [f64] {
    &r.fields
        .iter()
        .find(|f| f.name == name)
        .unwrap_or_else(|| panic!("no field {name}"))
        .values
}

/// A force that varies along each beam and in time, with a component
/// along the beam too (the linear beam keeps only the normal one).
fn force_at(points: &[[f64; 3]], w: usize) -> Vec<f64> {
    points
        .iter()
        .flat_map(|p| {
            let s = (w as f64 + 1.0) * (1.0 + p[1]) * (1.0 + 3.0 * p[0]);
            [-20.0 * s, 5.0, 0.0]
        })
        .collect()
}

const LEFT_NL: &str = "kinematics = \"nonlinear\"";

fn pair() -> [String; 2] {
    [
        beam(Some("left"), 0.0, 0.01, LEFT_NL),
        beam(Some("right"), 0.5, 0.015, "rayleigh_alpha1 = 2.0"),
    ]
}

/// Probes listed right, left, right: reported by structure, left first.
fn probes() -> String {
    probe("tip_right", 0.5, 1.0) + &probe("tip_left", 0.0, 1.0) + &probe("mid_right", 0.5, 0.5)
}

#[test]
fn each_structure_moves_exactly_as_alone() {
    let [left, right] = pair();
    let (mut both, rb) = configure(&scene_of(&[left.clone(), right.clone()], &probes(), false));
    let (mut a, ra) = configure(&scene_of(&[left], &probe("tip_left", 0.0, 1.0), true));
    let (mut b, rr) = configure(&scene_of(
        &[right],
        &(probe("tip_right", 0.5, 1.0) + &probe("mid_right", 0.5, 0.5)),
        true,
    ));
    let (na, nb) = (ra.mesh.len(), rr.mesh.len());
    assert_eq!((na, nb), (11, 11));
    let cat = |x: &[[f64; 3]], y: &[[f64; 3]]| [x, y].concat();
    assert_eq!(rb.mesh.points, cat(&ra.mesh.points, &rr.mesh.points));
    assert_eq!(rb.mesh.normals, cat(&ra.mesh.normals, &rr.mesh.normals));
    assert_eq!(
        rb.mesh.areas,
        [ra.mesh.areas.clone(), rr.mesh.areas.clone()].concat()
    );
    assert_eq!(rb.mesh.parts, [vec![0; 11], vec![1; 11]].concat());
    assert!(ra.mesh.parts.is_empty() && rr.mesh.parts.is_empty());
    assert_eq!(rb.probes, ["tip_left", "tip_right", "mid_right"]);
    assert_eq!(rb.dt_max, 1e-3);
    let dt = 2e-3;
    for w in 0..5 {
        let t = w as f64 * dt;
        let fb = force_at(&rb.mesh.points, w);
        let r = advance(&mut both, t, dt, fb.clone());
        let r0 = advance(&mut a, t, dt, fb[..3 * na].to_vec());
        let r1 = advance(&mut b, t, dt, fb[3 * na..].to_vec());
        for name in ["displacement", "velocity"] {
            let alone = [field(&r0, name), field(&r1, name)].concat();
            assert_eq!(bits(field(&r, name)), bits(&alone), "{name}, window {w}");
        }
        // Only the nonlinear left beam turns; the right one's rotations are zeros.
        for name in ["rotation", "angular_velocity"] {
            let alone = [field(&r0, name), &vec![0.0; 3 * nb]].concat();
            assert_eq!(bits(field(&r, name)), bits(&alone), "{name}, window {w}");
        }
        assert_eq!(
            bits(&r.probes),
            bits(&[r0.probes.clone(), r1.probes.clone()].concat())
        );
        assert_eq!(r.substeps, 2);
        let sum = |k: usize| r0.stats[k].1 + r1.stats[k].1;
        assert_eq!(r.stats[0].1.to_bits(), sum(0).to_bits(), "kinetic energy");
        assert_eq!(r.stats[1].1.to_bits(), sum(1).to_bits(), "strain energy");
    }
    assert!(field(
        &advance(&mut b, 5.0 * dt, dt, vec![0.0; 3 * nb]),
        "displacement"
    )
    .iter()
    .any(|&x| x != 0.0));
}

/// The node of `points` at `p`.
fn node_at(points: &[[f64; 3]], p: [f64; 3]) -> usize {
    let d = |q: &[f64; 3]| (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f64>();
    (0..points.len())
        .min_by(|&i, &j| d(&points[i]).total_cmp(&d(&points[j])))
        .unwrap()
}

#[test]
fn a_force_on_one_structure_leaves_the_other_at_rest() {
    let [left, right] = pair();
    let (mut p, r) = configure(&scene_of(&[left, right], &probes(), false));
    let n0 = 11;
    let mut f = vec![0.0; 3 * r.mesh.len()];
    let tip = node_at(&r.mesh.points, [0.5, 1.0, 0.0]);
    assert_eq!(tip, 21, "the right beam's tip is the last node");
    f[3 * tip] = -50.0;
    let dt = 2e-3;
    for w in 0..4 {
        let a = advance(&mut p, w as f64 * dt, dt, f.clone());
        for name in ["displacement", "velocity", "rotation", "angular_velocity"] {
            let v = field(&a, name);
            assert!(v[..3 * n0].iter().all(|&x| x == 0.0), "{name}: {v:?}");
        }
        assert_eq!(a.probes[0], 0.0, "tip_left");
        assert!(
            field(&a, "displacement")[3 * tip] < 0.0,
            "the right tip moves along −x"
        );
    }
}

/// Static tip deflection P L³ / (3 E I) of a cantilever, I = b h³ / 12.
fn tip_deflection(p: f64, h: f64) -> f64 {
    p * L.powi(3) / (3.0 * E * h.powi(3) / 12.0)
}

#[test]
fn two_cantilevers_reach_their_static_tip_deflections() {
    // First modes ω1 = 1.8751² √(E I / (ρ A L⁴)): 51.4 and 77.1 rad/s;
    // mass damping α1 = 2 ω1 damps each critically.
    let (h0, h1) = (0.01, 0.015);
    let tables = [
        beam(None, 0.0, h0, "rayleigh_alpha1 = 103.0"),
        beam(None, 0.5, h1, "rayleigh_alpha1 = 154.0"),
    ];
    let (mut p, r) = configure(&scene_of(&tables, "", false));
    let tips = [
        node_at(&r.mesh.points, [0.0, L, 0.0]),
        node_at(&r.mesh.points, [0.5, L, 0.0]),
    ];
    let load = 40.0;
    let mut f = vec![0.0; 3 * r.mesh.len()];
    for &t in &tips {
        // Along the normal −x (the +y axis turned +90° about z).
        assert_eq!(r.mesh.normals[t], [-1.0, 0.0, 0.0]);
        f[3 * t] = -load;
    }
    let window = 0.01;
    let mut last = None;
    for w in 0..100 {
        last = Some(advance(&mut p, w as f64 * window, window, f.clone()));
    }
    let d = field(last.as_ref().unwrap(), "displacement");
    for (&t, h) in tips.iter().zip([h0, h1]) {
        let w = -d[3 * t];
        let exact = tip_deflection(load, h);
        let rel = (w - exact).abs() / exact;
        assert!(rel < 0.01, "h {h}: tip {w} vs P L³/(3EI) {exact}");
    }
}

/// The error of building the structures of `text` ("<accepted>" if none).
fn error_of(text: &str) -> String {
    let doc = SceneDoc::from_text("two.toml", text, &[]).unwrap();
    match Structures::from_doc(&doc) {
        Ok(_) => "<accepted>".into(),
        Err(e) => e.to_string(),
    }
}

fn two(extra0: &str, extra1: &str, probes: &str) -> String {
    scene_of(
        &[
            beam(Some("left"), 0.0, 0.01, extra0),
            beam(Some("right"), 0.5, 0.015, extra1),
        ],
        probes,
        false,
    )
}

#[test]
fn bad_arrays_are_refused_naming_the_key() {
    assert_eq!(error_of(&two("", "", &probes())), "<accepted>");
    let e = error_of(&format!("structure = []\n{RUN}"));
    assert!(e.contains("key `structure`") && e.contains("empty"), "{e}");
    let e = error_of(&two("", "", "").replace("\"right\"", "\"left\""));
    assert!(
        e.contains("key `structure[1].name`") && e.contains("`left`"),
        "{e}"
    );
    // Default names clash with an explicit one.
    let text = scene_of(
        &[
            beam(Some("structure1"), 0.0, 0.01, ""),
            beam(None, 0.5, 0.01, ""),
        ],
        "",
        false,
    );
    let e = error_of(&text);
    assert!(
        e.contains("key `structure[1].name`") && e.contains("`structure1`"),
        "{e}"
    );
    let slow = beam(Some("right"), 0.5, 0.015, "").replace("dt = 1e-3", "dt = 2e-3");
    let e = error_of(&scene_of(&[beam(None, 0.0, 0.01, ""), slow], "", false));
    assert!(
        e.contains("key `structure[1].dt`") && e.contains("0.002") && e.contains("0.001"),
        "{e}"
    );
    let e = error_of(&two(
        "",
        "",
        &(probe("tip", 0.0, 1.0) + &probe("off", 0.25, 1.0)),
    ));
    assert!(
        e.contains("key `probe[1].position`") && e.contains("none of the 2 structures"),
        "{e}"
    );
}

/// 1-based line of the first line of `text` that starts with `start`
/// after the line `after`.
fn line_of(text: &str, after: &str, start: &str) -> usize {
    let from = text.lines().position(|l| l == after).unwrap();
    from + 1
        + text
            .lines()
            .skip(from)
            .position(|l| l.starts_with(start))
            .unwrap()
}

#[test]
fn bad_keys_inside_a_structure_name_it() {
    let e = error_of(&two("", "thickness = -0.01", "").replace("thickness = 0.015\n", ""));
    assert!(
        e.starts_with("two.toml: key `structure[1].thickness`"),
        "{e}"
    );
    // Unknown key: the scene's own line and the indexed key.
    let text = two("", "colour = 3", "");
    let e = error_of(&text);
    let line = line_of(&text, "name = \"right\"", "colour");
    assert!(
        e.contains(&format!("two.toml:{line}:1: key `structure[1].colour`")),
        "{e} (line {line})"
    );
    let text = two("", "edges = { u_min = \"welded\" }", "")
        .replace("edges = { u_min = \"clamped\" }\nedges", "edges");
    let e = error_of(&text);
    assert!(
        e.contains("key `structure[1].edges.u_min`") && e.contains("welded"),
        "{e}"
    );
    // Without names: the same indexed key.
    let text = scene_of(
        &[beam(None, 0.0, 0.01, ""), beam(None, 0.5, 0.0, "")],
        "",
        false,
    );
    let e = error_of(&text);
    assert!(e.contains("key `structure[1].thickness`"), "{e}");
}

#[test]
fn a_single_table_takes_an_optional_name() {
    for (name, expect) in [(Some("gate"), "gate"), (None, "structure0")] {
        let text = scene_of(&[beam(name, 0.0, 0.01, "")], &probe("tip", 0.0, 1.0), true);
        let doc = SceneDoc::from_text("one.toml", &text, &[]).unwrap();
        let (s, scenes) = Structures::from_doc(&doc).unwrap();
        assert_eq!(s.names(), [expect]);
        assert_eq!(scenes[0].structure.name.as_deref(), name);
        assert_eq!(s.probe_names(), ["tip"]);
    }
}

/// Run `structure-node solve` on `text`; probes.csv, or the exit code and
/// stderr.
fn solve(tag: &str, text: &str) -> Result<String, (Option<i32>, String)> {
    let dir = std::env::temp_dir().join(format!("several-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_structure-node"))
        .args(["solve", "--set", "run.vtk=false", "--out"])
        .arg(dir.join("out"))
        .arg(&path)
        .output()
        .unwrap();
    let csv = std::fs::read_to_string(dir.join("out/probes.csv"));
    std::fs::remove_dir_all(&dir).ok();
    match (out.status.code(), csv) {
        (Some(0), Ok(csv)) => Ok(csv),
        (code, _) => Err((code, String::from_utf8_lossy(&out.stderr).into_owned())),
    }
}

/// Column `c` of a CSV text (header included).
fn column(csv: &str, c: usize) -> Vec<String> {
    csv.lines()
        .map(|l| l.split(',').nth(c).unwrap_or_default().to_string())
        .collect()
}

#[test]
fn solve_runs_every_structure_as_alone() {
    let load = "[[structure.load]]\nkind = \"point\"\nvalue = 30.0\nposition = [0.5, 1.0]\n\
                time = { kind = \"sine\", frequency = 20.0 }\n";
    let left = beam(Some("left"), 0.0, 0.01, "");
    let right = beam(Some("right"), 0.5, 0.015, "rayleigh_alpha1 = 2.0\n") + load;
    let both = solve(
        "both",
        &scene_of(&[left.clone(), right.clone()], &probes(), false),
    )
    .unwrap();
    let a = solve(
        "left",
        &scene_of(&[left], &probe("tip_left", 0.0, 1.0), true),
    )
    .unwrap();
    let b = solve(
        "right",
        &scene_of(
            &[right],
            &(probe("tip_right", 0.5, 1.0) + &probe("mid_right", 0.5, 0.5)),
            true,
        ),
    )
    .unwrap();
    assert!(
        both.starts_with("t,tip_left,tip_right,mid_right\n"),
        "{both}"
    );
    assert_eq!(column(&both, 0), column(&a, 0));
    assert_eq!(column(&both, 1), column(&a, 1));
    assert_eq!(column(&both, 2), column(&b, 1));
    assert_eq!(column(&both, 3), column(&b, 2));
    assert!(column(&both, 2)[2..]
        .iter()
        .all(|v| v.parse::<f64>().unwrap() != 0.0));
    assert!(column(&both, 1)[1..]
        .iter()
        .all(|v| v.parse::<f64>().unwrap() == 0.0));
}

#[test]
fn solve_refuses_a_bad_array_with_code_2() {
    let text = two("", "", "").replace("\"right\"", "\"left\"");
    let (code, stderr) = solve("bad", &text).unwrap_err();
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("structure[1].name"), "{stderr}");
}

/// A 0.6 × 0.4 plate clamped along u_min in the plane x = `x`, 6 × 4 elements.
fn plate(x: f64) -> String {
    format!(
        "kind = \"plate\"\norigin = [{x}, 0.0, 0.0]\naxis_u = [0.0, 1.0, 0.0]\n\
         axis_v = [0.0, 0.0, 1.0]\nsize = [0.6, 0.4]\nelements = [6, 4]\nthickness = 0.01\n\
         density = 1800.0\nyoungs_modulus = 4.0e9\ndt = 1e-3\n\
         edges = {{ u_min = \"clamped\" }}\n"
    )
}

#[test]
fn snapshot_concatenates_points_quads_and_fields() {
    let (mut both, rb) = configure(&scene_of(&[plate(0.0), plate(1.0)], "", false));
    let (mut one, ro) = configure(&scene_of(&[plate(1.0)], "", true));
    assert_eq!(rb.mesh.len(), 70);
    let mut f = vec![0.0; 3 * 70];
    f[3 * 35..].copy_from_slice(&force_at(&ro.mesh.points, 0));
    advance(&mut both, 0.0, 1e-3, f.clone());
    advance(&mut one, 0.0, 1e-3, f[3 * 35..].to_vec());
    let (s, o) = (both.snapshot().unwrap(), one.snapshot().unwrap());
    assert_eq!(s.points[35..], o.points[..]);
    assert_eq!(s.quads.len(), 48);
    let shifted: Vec<[u32; 4]> = o.quads.iter().map(|q| q.map(|i| i + 35)).collect();
    assert_eq!(s.quads[24..], shifted[..]);
    assert_eq!(
        s.quads[..24],
        o.quads[..],
        "the first plate's quads as the second's alone"
    );
    for (a, b) in s.scalars.iter().zip(&o.scalars) {
        let k = a.components as usize;
        assert_eq!(a.values.len(), 70 * k);
        assert!(a.values[..35 * k].iter().all(|&v| v == 0.0), "{}", a.name);
        assert_eq!(bits(&a.values[35 * k..]), bits(&b.values), "{}", a.name);
    }
}

#[test]
fn checkpoints_and_saved_states_hold_every_structure() {
    let text = scene_of(&pair(), &probes(), false);
    let (mut p, r) = configure(&text);
    let dt = 2e-3;
    let run = |p: &mut StructureParticipant, w0: usize, n: usize| -> Vec<Vec<u64>> {
        (w0..w0 + n)
            .map(|w| {
                let a = advance(p, w as f64 * dt, dt, force_at(&r.mesh.points, w));
                bits(&[field(&a, "displacement"), field(&a, "rotation")].concat())
            })
            .collect()
    };
    run(&mut p, 0, 2);
    p.write_checkpoint().unwrap();
    let first = run(&mut p, 2, 2);
    p.read_checkpoint().unwrap();
    assert_eq!(run(&mut p, 2, 2), first, "restored checkpoint");
    let bytes = p.save_state().unwrap();
    let later = run(&mut p, 4, 2);
    let (mut q, _) = configure(&text);
    q.load_state(&bytes).unwrap();
    assert_eq!(run(&mut q, 4, 2), later, "loaded state");
    q.read_checkpoint().unwrap();
    assert_eq!(run(&mut q, 2, 2), first, "loaded checkpoint");
    // A single beam's state does not fit two, nor two beams' one.
    let (mut single, _) = configure(&scene_of(&[pair()[1].clone()], "", true));
    let e = q.load_state(&single.save_state().unwrap()).unwrap_err();
    assert!(
        e.message
            .contains("the state holds 1 structures, this scene 2"),
        "{e}"
    );
    let e = single.load_state(&bytes).unwrap_err();
    assert!(
        e.message
            .contains("the state holds 2 structures, this scene 1"),
        "{e}"
    );
    // The same count but other meshes: the structure is named.
    let finer = pair()[1].replace("elements = [10]", "elements = [12]");
    let (mut other, _) = configure(&scene_of(&[pair()[0].clone(), finer], &probes(), false));
    let e = other.load_state(&bytes).unwrap_err();
    assert!(
        e.message.contains("structure[1] (right)") && e.message.contains("DOFs"),
        "{e}"
    );
}

#[test]
fn an_inline_array_of_structures_is_the_same_scene() {
    let inline = |t: &str| format!("{{ {} }}", t.trim().lines().collect::<Vec<_>>().join(", "));
    let [left, right] = [
        beam(Some("left"), 0.0, 0.01, ""),
        beam(Some("right"), 0.5, 0.015, ""),
    ];
    let text = format!(
        "structure = [{}, {}]\n{RUN}{}",
        inline(&left),
        inline(&right),
        probes()
    );
    let (_, r) = configure(&text);
    let (_, expect) = configure(&scene_of(&[left, right], &probes(), false));
    assert_eq!(r.mesh, expect.mesh);
    assert_eq!(r.probes, expect.probes);
    let e = error_of(&format!("structure = [1, 2]\n{RUN}"));
    assert!(
        e.contains("key `structure[0]`") && e.contains("must be a table"),
        "{e}"
    );
}

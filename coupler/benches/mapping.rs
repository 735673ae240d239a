//! KFBI mapping (paper §2.3, eqs. 17–18) on the interface of the paper's 3D
//! elastic case, deploy/scenes/dam-break-3d-elastic.toml.
//!
//! The interface is the one a coupled run maps: the fluid and the structure
//! participants are configured with the scene (as `coupler run --in-process`
//! does) and report their interface meshes; the radius is the coupler's
//! default (1.5 × the larger median nearest-neighbour spacing of the two
//! point sets, as in `Coupling::new`) and the patch subsampling the default
//! of `[coupling] subsamples`.
//!
//! - `build_patches`: `Kfbi::with_patches`, the matrix a run builds (once,
//!   or at every window with `rebuild_mapping`);
//! - `build_pointwise`: `Kfbi::new`, the paper's point-wise KFBI;
//! - `forward_displacement_velocity`: nodal displacement and velocity →
//!   interface particles (two `nodes_to_particles`, as one fluid pass does);
//! - `transpose_forces`: particle forces → nodal forces
//!   (`particles_to_nodes`);
//! - `pressure_to_nodal_forces`: `pressure_forces` + `particles_to_nodes`,
//!   the fluid pass's whole force path.
//!
//! Run: `cargo bench -p coupler --bench mapping`. The interface sizes
//! (particles, nodes, nnz, radius) are printed before the measurements.

use coupler::config::CouplingConfig;
use coupler::kfbi::{pressure_forces, Kfbi, Patches};
use coupler::scheme::spacing;
use criterion::{criterion_group, criterion_main, Criterion};
use proto::{Configure, InterfaceMesh, Participant, PROTOCOL_VERSION};
use std::hint::black_box;
use std::path::Path;

fn mesh(p: &mut dyn Participant, scene: &str) -> InterfaceMesh {
    p.configure(&Configure {
        version: PROTOCOL_VERSION,
        scene: scene.to_string(),
        threads: 0,
    })
    .expect("configure")
    .mesh
}

fn bench_mapping(c: &mut Criterion) {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/scenes/dam-break-3d-elastic.toml");
    let scene = std::fs::read_to_string(&path).expect("scene file");
    let fm = mesh(
        &mut fluid_node::participant::FluidParticipant::new(),
        &scene,
    );
    let sm = mesh(
        &mut structure_node::participant::StructureParticipant::new(),
        &scene,
    );
    let cfg = CouplingConfig::default();
    let radius = cfg
        .radius
        .unwrap_or_else(|| 1.5 * spacing(&sm.points).max(spacing(&fm.points)));
    let patches = Patches {
        points: &fm.points,
        normals: &fm.normals,
        areas: &fm.areas,
        dim: 3,
    };
    let map = Kfbi::with_patches(patches, &sm.points, radius, cfg.subsamples).expect("mapping");
    let point = Kfbi::new(&fm.points, &sm.points, radius).expect("mapping");
    println!(
        "dam-break-3d-elastic interface: {} particles, {} nodes, radius {radius:.4} m; \
         patch KFBI ({}×{} samples) nnz {}, point-wise KFBI nnz {}",
        map.particles(),
        map.nodes(),
        cfg.subsamples,
        cfg.subsamples,
        map.nnz(),
        point.nnz()
    );

    // A plate-like nodal field (bump clamped at the edges) and the
    // hydrostatic pressure of the initial water column on the wall.
    // The plate spans y ∈ [0, 0.6], z ∈ [0, 0.9].
    let nodal: Vec<f64> = sm
        .points
        .iter()
        .flat_map(|p| {
            let u = p[1] / 0.6;
            let v = p[2] / 0.9;
            let w = 1e-3 * (u * (1.0 - u) * v * (1.0 - v)).max(0.0);
            [w, 0.0, 0.0]
        })
        .collect();
    let pressure: Vec<f64> = fm
        .points
        .iter()
        .map(|p| 1000.0 * 9.81 * (0.57 - p[2]).max(0.0))
        .collect();
    let mut forces = Vec::new();
    pressure_forces(&pressure, &fm.areas, &fm.normals, &mut forces).expect("forces");

    let mut g = c.benchmark_group("kfbi_elastic_3d");
    g.bench_function("build_patches", |b| {
        b.iter(|| {
            Kfbi::with_patches(black_box(patches), &sm.points, radius, cfg.subsamples)
                .expect("mapping")
        })
    });
    g.bench_function("build_pointwise", |b| {
        b.iter(|| Kfbi::new(black_box(&fm.points), &sm.points, radius).expect("mapping"))
    });
    let (mut pd, mut pv) = (Vec::new(), Vec::new());
    g.bench_function("forward_displacement_velocity", |b| {
        b.iter(|| {
            map.nodes_to_particles(black_box(&nodal), &mut pd)
                .expect("forward");
            map.nodes_to_particles(black_box(&nodal), &mut pv)
                .expect("forward");
        })
    });
    let mut nf = Vec::new();
    g.bench_function("transpose_forces", |b| {
        b.iter(|| {
            map.particles_to_nodes(black_box(&forces), &mut nf)
                .expect("transpose")
        })
    });
    let mut pf = Vec::new();
    g.bench_function("pressure_to_nodal_forces", |b| {
        b.iter(|| {
            pressure_forces(black_box(&pressure), &fm.areas, &fm.normals, &mut pf).expect("forces");
            map.particles_to_nodes(&pf, &mut nf).expect("transpose")
        })
    });
    g.finish();
}

criterion_group!(benches, bench_mapping);
criterion_main!(benches);

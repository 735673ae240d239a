//! Criterion benches: neighbour search, one full step and the PPE assembly
//! on the paper's 3D dam break (initial state, 46,080 particles), and a
//! Jacobi-PCG solve of a 3D MPS-like Poisson matrix (30 × 30 × 30, 32
//! neighbours per row). PPE assembly and solve shares inside real steps:
//! `fluid-bench`.
//!
//! The PPE assembly (eq. 6) is timed inside `Fluid::bench_assemble_ppe`,
//! which runs a step up to the PPE without solving it:
//! `ppe/assembly_matrix_rhs_dam_break_3d_t0` is the matrix −∇² (eq. 4) and
//! the right-hand side vector (the step's `time_assemble`);
//! `ppe/vstar_source_matrix_rhs_dam_break_3d_t0` adds the pass before it that
//! computes n*, ∇·V* and the free-surface flags, i.e. the source term of
//! eq. 6, together with V*, r* (the step's `time_explicit`).

use criterion::{criterion_group, criterion_main, Criterion};
use fluid_node::kernel::w;
use fluid_node::neighbors::{CellGrid, Neighbors};
use fluid_node::participant::build;
use fluid_node::ppe::{pcg_jacobi, CgWork, ChunkCsr, Matrix};
use scene::SceneDoc;
use std::path::Path;
use std::time::Duration;

fn scene() -> fluid_node::Fluid {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/scenes/dam-break-3d-rigid.toml");
    let doc = SceneDoc::load(&path, &[]).expect("scene");
    build(&doc).expect("build").1
}

fn bench_search(c: &mut Criterion) {
    let f = scene();
    let pos = f.state().pos.clone();
    let l0 = f.params.l0;
    let h = 2.1 * l0;
    let mut grid = CellGrid::new([-0.2, -0.2, -0.2], [3.2, 0.8, 1.9], h, 3);
    let mut nb = Neighbors::default();
    c.bench_function("neighbour_search_dam_break_3d", |b| {
        b.iter(|| {
            grid.bin(&pos);
            nb.build(&grid, &pos, h, 3, |_| true);
        })
    });
}

fn bench_step(c: &mut Criterion) {
    let mut f = scene();
    let s0 = f.state().clone();
    let mut g = c.benchmark_group("step");
    g.sample_size(10);
    g.bench_function("full_step_dam_break_3d_t0", |b| {
        b.iter(|| {
            f.set_state(s0.clone()).expect("state");
            f.step(1e-4, None).expect("step")
        })
    });
    g.finish();
}

fn bench_assemble(c: &mut Criterion) {
    let mut f = scene();
    let dt = 1e-4;
    let st = f.bench_assemble_ppe(dt).expect("assemble");
    println!(
        "PPE of the 3D dam break at t = 0: {} particles, {} rows, {} free-surface particles",
        f.len(),
        st.ppe_rows,
        st.surface
    );
    let mut g = c.benchmark_group("ppe");
    g.sample_size(20);
    g.bench_function("assembly_matrix_rhs_dam_break_3d_t0", |b| {
        b.iter_custom(|iters| {
            let mut t = Duration::ZERO;
            for _ in 0..iters {
                let st = f.bench_assemble_ppe(dt).expect("assemble");
                t += Duration::from_secs_f64(st.time_assemble);
            }
            t
        })
    });
    g.bench_function("vstar_source_matrix_rhs_dam_break_3d_t0", |b| {
        b.iter_custom(|iters| {
            let mut t = Duration::ZERO;
            for _ in 0..iters {
                let st = f.bench_assemble_ppe(dt).expect("assemble");
                t += Duration::from_secs_f64(st.time_explicit + st.time_assemble);
            }
            t
        })
    });
    g.finish();
}

fn lattice_matrix(m: usize) -> Matrix {
    let idx = |i: usize, j: usize, k: usize| i + m * (j + m * k);
    let n = m * m * m;
    let re = 2.1;
    let mut mat = Matrix {
        n,
        diag: vec![0.0; n],
        ..Default::default()
    };
    let mut ch = ChunkCsr {
        row0: 0,
        start: vec![0],
        ..Default::default()
    };
    for k in 0..m {
        for j in 0..m {
            for i in 0..m {
                let r = idx(i, j, k);
                let mut d = 0.0;
                for dk in -2i64..=2 {
                    for dj in -2i64..=2 {
                        for di in -2i64..=2 {
                            let rr = ((di * di + dj * dj + dk * dk) as f64).sqrt();
                            if rr == 0.0 || rr >= re {
                                continue;
                            }
                            let wv = w(rr, re);
                            d += wv as f32 as f64;
                            let (a, b2, c2) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                            let inside = |v: i64| v >= 0 && v < m as i64;
                            // Dirichlet outside the cube except below (bottom z = 0 is a wall row).
                            if inside(a) && inside(b2) && inside(c2) {
                                ch.col
                                    .push(idx(a as usize, b2 as usize, c2 as usize) as u32);
                                ch.val.push(-wv as f32);
                            }
                        }
                    }
                }
                mat.diag[r] = d;
                ch.start.push(ch.col.len() as u32);
                if ch.start.len() > 512 {
                    let next = ChunkCsr {
                        row0: r + 1,
                        start: vec![0],
                        ..Default::default()
                    };
                    mat.chunks.push(std::mem::replace(&mut ch, next));
                }
            }
        }
    }
    if ch.start.len() > 1 {
        mat.chunks.push(ch);
    }
    mat
}

fn bench_solve(c: &mut Criterion) {
    let a = lattice_matrix(30);
    let b: Vec<f64> = (0..a.n).map(|i| 1.0 + (i % 7) as f64).collect();
    let mut w = CgWork::default();
    let mut g = c.benchmark_group("ppe");
    g.sample_size(10);
    g.bench_function("pcg_jacobi_27k_cold_1e-6", |bch| {
        bch.iter(|| {
            let mut x = vec![0.0; a.n];
            pcg_jacobi(&a, &b, &mut x, 1e-6, 2000, &mut w)
        })
    });
    let mut x = vec![0.0; a.n];
    g.bench_function("spmv_27k", |bch| bch.iter(|| a.spmv(&b, &mut x)));
    g.finish();
}

criterion_group!(
    benches,
    bench_search,
    bench_step,
    bench_assemble,
    bench_solve
);
criterion_main!(benches);

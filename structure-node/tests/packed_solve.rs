//! The packed sparse Cholesky solve (`structure_node::factor`) and the
//! Newmark step that uses it, against a plain dense reference: the
//! assembled K and M copied into dense matrices and solved by Gaussian
//! elimination with partial pivoting, and the Newmark formulas (eqs. 11–16)
//! written out densely. Small meshes with mixed supports, both elements and
//! the beam. The reordering changes only rounding, so the tolerances are
//! those of two backward-stable solves: backward error ≤ 1e-13 (relative to
//! ‖A‖∞‖x‖∞), solutions equal to 1e-10 relative (max norm).

use faer::Par;
use scene::SceneDoc;
use structure_node::config::parse_scene;
use structure_node::model::Model;
use structure_node::newmark::{analyze_with, factorize, Ordering};
use structure_node::{Newmark, NewmarkParams, State};

fn model_of(text: &str) -> Model {
    let doc = SceneDoc::from_text("test.toml", text, &[]).unwrap();
    let (scene, frame) = parse_scene(&doc).unwrap();
    Model::new(&scene.structure, frame).unwrap()
}

fn plate(element: &str, nu: usize, nv: usize, edges: [&str; 4], extra: &str) -> Model {
    model_of(&format!(
        r#"
[run]
name = "t"
end_time = 1.0
output_interval = 0.1
[structure]
kind = "plate"
size = [1.4, 1.0]
elements = [{nu}, {nv}]
thickness = 0.002
density = 1800.0
youngs_modulus = 40.0e9
poisson_ratio = 0.3
dt = 1e-3
element = "{element}"
edges = {{ u_min = "{}", u_max = "{}", v_min = "{}", v_max = "{}" }}
{extra}
"#,
        edges[0], edges[1], edges[2], edges[3]
    ))
}

fn beam() -> Model {
    model_of(
        r#"
[run]
name = "beam"
end_time = 1.0
output_interval = 0.1
[structure]
kind = "beam"
origin = [0.0, 0.0]
axis_u = [0.0, 1.0]
size = [1.0]
elements = [12]
thickness = 0.01
width = 1.0
density = 7800.0
youngs_modulus = 2.0e11
dt = 1e-4
edges = { u_min = "clamped" }
"#,
    )
}

fn models() -> Vec<(&'static str, Model)> {
    vec![
        (
            "bfs 7x5 clamped/ss/free/ss",
            plate(
                "bfs",
                7,
                5,
                ["clamped", "simply_supported", "free", "simply_supported"],
                "",
            ),
        ),
        ("bfs 9x9 clamped", plate("bfs", 9, 9, ["clamped"; 4], "")),
        (
            "acm 6x6 ss/clamped",
            plate(
                "acm",
                6,
                6,
                ["simply_supported", "clamped", "simply_supported", "clamped"],
                "",
            ),
        ),
        ("beam 12", beam()),
    ]
}

/// Dense copy of a matrix with values `val` on the model's pattern.
fn dense(m: &Model, val: &[f64]) -> Vec<Vec<f64>> {
    let n = m.nfree;
    let mut a = vec![vec![0.0; n]; n];
    let cp = m.pattern.col_ptr();
    let ri = m.pattern.row_idx();
    for j in 0..n {
        for k in cp[j]..cp[j + 1] {
            a[ri[k]][j] = val[k];
        }
    }
    a
}

fn dense_mul(a: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
    a.iter()
        .map(|r| r.iter().zip(x).map(|(p, q)| p * q).sum())
        .collect()
}

/// Gaussian elimination with partial pivoting.
fn dense_solve(a: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
    let n = b.len();
    let mut a: Vec<Vec<f64>> = a.to_vec();
    let mut b = b.to_vec();
    for k in 0..n {
        let p = (k..n)
            .max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))
            .unwrap();
        a.swap(k, p);
        b.swap(k, p);
        let (top, bottom) = a.split_at_mut(k + 1);
        let pivot = &top[k];
        let bk = b[k];
        for (row, bi) in bottom.iter_mut().zip(&mut b[k + 1..]) {
            let f = row[k] / pivot[k];
            if f != 0.0 {
                for (x, p) in row[k..].iter_mut().zip(&pivot[k..]) {
                    *x -= f * p;
                }
                *bi -= f * bk;
            }
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|j| a[i][j] * x[j]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x
}

fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(v.abs()))
}

fn rel_diff(x: &[f64], y: &[f64]) -> f64 {
    let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    max_abs(&d) / max_abs(y)
}

fn rhs(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| ((i * 7919 + 13) % 1009) as f64 / 1009.0 - 0.5)
        .collect()
}

#[test]
fn packed_solve_matches_dense_elimination() {
    for (name, m) in models() {
        let a0 = 4.0 / (1e-3f64).powi(2);
        let kbar: Vec<f64> = m.k.iter().zip(&m.m).map(|(k, mm)| k + a0 * mm).collect();
        let ad = dense(&m, &kbar);
        let norm_a = ad
            .iter()
            .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let b = rhs(m.nfree);
        let xd = dense_solve(&ad, &b);
        for ordering in [
            Ordering::Amd,
            Ordering::Dissection { levels: 1 },
            Ordering::Dissection { levels: 64 },
        ] {
            let sym = analyze_with(&m, ordering).unwrap();
            let mut llt = factorize(&sym, &m, &kbar).unwrap();
            let mut x = b.clone();
            llt.solve(&mut x);
            let r: Vec<f64> = dense_mul(&ad, &x)
                .iter()
                .zip(&b)
                .map(|(p, q)| p - q)
                .collect();
            let backward = max_abs(&r) / (norm_a * max_abs(&x));
            assert!(
                backward <= 1e-13,
                "{name} {ordering:?}: backward error {backward:e}"
            );
            let fwd = rel_diff(&x, &xd);
            assert!(
                fwd <= 1e-10,
                "{name} {ordering:?}: differs from dense by {fwd:e}"
            );
            // faer's own supernodal solve and the two-thread packed solve.
            let mut xf = b.clone();
            llt.solve_faer(&mut xf);
            let d = rel_diff(&x, &xf);
            assert!(d <= 1e-10, "{name} {ordering:?}: packed vs faer {d:e}");
            llt.set_solve_parallelism(Par::rayon(2));
            let mut x2 = b.clone();
            llt.solve(&mut x2);
            let d = rel_diff(&x2, &xd);
            assert!(
                d <= 1e-10,
                "{name} {ordering:?}: two-thread solve vs dense {d:e}"
            );
        }
    }
}

/// The same Newmark steps (with Rayleigh damping, so that the K q term of
/// the effective load is used) through the library and through dense
/// matrices.
#[test]
fn newmark_steps_match_dense_reference() {
    let m = plate(
        "bfs",
        6,
        5,
        ["clamped", "simply_supported", "simply_supported", "free"],
        "",
    );
    let params = NewmarkParams {
        beta: 0.25,
        gamma: 0.5,
        alpha1: 0.8,
        alpha2: 2e-4,
    };
    let dt = 2e-3;
    let n = m.nfree;
    let f = m.point_vector([0.5, 0.4, 0.0], 3.0);
    let mut nm = Newmark::new(&m, params).unwrap();
    let mut st = State::zeros(n);
    nm.initial_acceleration(&m, &mut st, &f).unwrap();
    // Dense reference.
    let kd = dense(&m, &m.k);
    let md = dense(&m, &m.m);
    let (b, g) = (params.beta, params.gamma);
    let a = [
        1.0 / (b * dt * dt),
        g / (b * dt),
        1.0 / (b * dt),
        1.0 / (2.0 * b) - 1.0,
        g / b - 1.0,
        dt / 2.0 * (g / b - 2.0),
        dt * (1.0 - g),
        g * dt,
    ];
    let cd: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| params.alpha1 * md[i][j] + params.alpha2 * kd[i][j])
                .collect()
        })
        .collect();
    let kbar: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| kd[i][j] + a[0] * md[i][j] + a[1] * cd[i][j])
                .collect()
        })
        .collect();
    let mut y = vec![0.0; n];
    let mut v = vec![0.0; n];
    let mut acc = dense_solve(&md, &f);
    let ar = rel_diff(&st.a, &acc);
    assert!(ar <= 1e-10, "initial acceleration differs by {ar:e}");
    // One dense Newmark step (eqs. 11–16) from (y, v, ÿ).
    let dense_step = |fs: &[f64], y: &mut [f64], v: &mut [f64], acc: &mut [f64]| {
        let pm: Vec<f64> = (0..n)
            .map(|i| a[0] * y[i] + a[2] * v[i] + a[3] * acc[i])
            .collect();
        let pc: Vec<f64> = (0..n)
            .map(|i| a[1] * y[i] + a[4] * v[i] + a[5] * acc[i])
            .collect();
        let mp = dense_mul(&md, &pm);
        let cp = dense_mul(&cd, &pc);
        let r: Vec<f64> = (0..n).map(|i| fs[i] + mp[i] + cp[i]).collect();
        let yn = dense_solve(&kbar, &r);
        for i in 0..n {
            let an = a[0] * (yn[i] - y[i]) - a[2] * v[i] - a[3] * acc[i];
            v[i] += a[6] * acc[i] + a[7] * an;
            acc[i] = an;
            y[i] = yn[i];
        }
    };
    for step in 0..40 {
        let fs: Vec<f64> = f.iter().map(|x| x * (1.0 + 0.1 * step as f64)).collect();
        // The same step from the library's state ...
        let (mut y1, mut v1, mut a1) = (st.y.clone(), st.v.clone(), st.a.clone());
        dense_step(&fs, &mut y1, &mut v1, &mut a1);
        nm.step(&m, &mut st, &fs, dt).unwrap();
        // ... and the whole dense trajectory.
        dense_step(&fs, &mut y, &mut v, &mut acc);
        let d = rel_diff(&st.y, &y);
        assert!(
            d <= 1e-10,
            "step {step}: y differs from the dense trajectory by {d:e}"
        );
        let d = rel_diff(&st.y, &y1);
        assert!(
            d <= 1e-10,
            "step {step}: y differs from the dense step by {d:e}"
        );
        // ÿ and ẏ follow from y by difference quotients (eqs. 15–16):
        // ÿ = a0 (y_new − y) − …, ẏ += a7 ÿ_new + …, so the rounding of y
        // reaches them multiplied by a0 and a1 = a7 a0; compare them at
        // those scales (one step from the same state: ÿ carries rounding
        // differences on undamped, eq. 15 has −ÿ with β = 1/4, so along a
        // trajectory they add up step after step).
        let ymax = max_abs(&y1);
        for (what, lib, reference, scale) in [
            ("v", &st.v, &v1, a[1] * ymax),
            ("a", &st.a, &a1, a[0] * ymax),
        ] {
            let dv: Vec<f64> = lib
                .iter()
                .zip(reference.iter())
                .map(|(p, q)| p - q)
                .collect();
            let d = max_abs(&dv) / scale;
            assert!(
                d <= 1e-10,
                "step {step}: {what} differs from the dense step by {d:e} of its scale"
            );
        }
    }
}

/// A refactorization for a new dt refreshes the packed factor.
#[test]
fn refactorization_for_a_new_dt_is_used() {
    let m = plate("bfs", 5, 5, ["clamped"; 4], "");
    let n = m.nfree;
    let f = m.pressure_vector(1.0);
    let mut nm = Newmark::new(&m, NewmarkParams::default()).unwrap();
    let mut st = State::zeros(n);
    nm.step(&m, &mut st, &f, 1e-3).unwrap();
    nm.step(&m, &mut st, &f, 5e-4).unwrap();
    assert_eq!(nm.factorizations, 2);
    // Reference: a fresh integrator for each dt from the same state.
    let mut st2 = State::zeros(n);
    let mut a = Newmark::new(&m, NewmarkParams::default()).unwrap();
    a.step(&m, &mut st2, &f, 1e-3).unwrap();
    let mut b = Newmark::new(&m, NewmarkParams::default()).unwrap();
    b.step(&m, &mut st2, &f, 5e-4).unwrap();
    assert_eq!(st.y, st2.y);
}

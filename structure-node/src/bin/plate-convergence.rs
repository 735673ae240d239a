//! Prints (Markdown) the error of the BFS plate against reference values as
//! the mesh is refined, for the crate README:
//!
//!   cargo run --release -p structure-node --bin plate-convergence
//!
//! References (square plate, side a, centre deflection / fundamental
//! frequency):
//! - simply supported, uniform load and central point load: the Navier
//!   double series (Timoshenko & Woinowsky-Krieger §28, §34), summed here to
//!   convergence (0.00406 q a⁴/D and 0.01160 P a²/D in their tables);
//! - clamped, uniform load: 0.00126532 q a⁴/D (Taylor & Govindjee 2004, high
//!   precision; Timoshenko Table 35 gives 0.00126);
//! - clamped, central point load: 0.005612 P a²/D (Timoshenko Table 57 gives
//!   0.00560; the 4-digit value is the one used by Batoz et al.);
//! - clamped fundamental frequency λ² = ω a² √(ρh/D) = 35.985 (Leissa,
//!   NASA SP-160, 35.99).

use anyhow::Result;
use scene::SceneDoc;
use std::f64::consts::PI;
use structure_node::config::parse_scene;
use structure_node::modal::lowest_modes;
use structure_node::model::Model;
use structure_node::newmark::solve_static;

fn model(element: &str, edge: &str, n: usize) -> Result<Model> {
    let text = format!(
        r#"
[run]
name = "conv"
end_time = 1.0
output_interval = 1.0
[structure]
kind = "plate"
size = [1.0, 1.0]
elements = [{n}, {n}]
thickness = 0.01
density = 1.0
youngs_modulus = 1.0e9
poisson_ratio = 0.3
dt = 1.0e-3
element = "{element}"
edges = {{ u_min = "{edge}", u_max = "{edge}", v_min = "{edge}", v_max = "{edge}" }}
"#
    );
    let doc = SceneDoc::from_text("conv.toml", &text, &[])?;
    let (s, frame) = parse_scene(&doc)?;
    Ok(Model::new(&s.structure, frame)?)
}

/// Navier series at the centre of a simply supported unit square (D = 1).
fn navier(point: bool) -> f64 {
    let mut s = 0.0;
    let terms = if point { 4001 } else { 401 };
    for m in (1..=terms).step_by(2) {
        for n in (1..=terms).step_by(2) {
            let (mf, nf) = (m as f64, n as f64);
            let k = (mf * mf + nf * nf).powi(2);
            if point {
                s += 1.0 / k;
            } else {
                let sign = if ((m + n) / 2) % 2 == 0 { 1.0 } else { -1.0 };
                // sin(mπ/2) sin(nπ/2) = (−1)^((m−1)/2 + (n−1)/2) = (−1)^((m+n)/2 − 1)
                s += -sign / (mf * nf * k);
            }
        }
    }
    if point {
        4.0 / PI.powi(4) * s
    } else {
        16.0 / PI.powi(6) * s
    }
}

fn main() -> Result<()> {
    let ss_q = navier(false);
    let ss_p = navier(true);
    let refs = [ss_q, ss_p, 0.00126532, 0.005612];
    println!(
        "References: SS uniform {ss_q:.7} q a⁴/D, SS point {ss_p:.7} P a²/D (Navier series), clamped uniform 0.00126532, clamped point 0.005612, clamped λ² 35.985.\n"
    );
    println!("Relative error of the centre deflection and of the clamped λ².\n");
    println!("| element | mesh | free DOFs (SS / clamped) | SS uniform | SS point | clamped uniform | clamped point | clamped λ² |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for (element, n) in ["bfs", "acm"]
        .iter()
        .flat_map(|e| [2usize, 4, 8, 16, 20, 32, 64].map(|n| (*e, n)))
    {
        let mut errs = Vec::new();
        let mut dofs = Vec::new();
        for (k, edge) in ["simply_supported", "simply_supported", "clamped", "clamped"]
            .iter()
            .enumerate()
        {
            let m = model(element, edge, n)?;
            let d = m.section.rigidity;
            let c = [0.5, 0.5, 0.0];
            let f = if k % 2 == 0 {
                m.pressure_vector(1.0)
            } else {
                m.point_vector(c, 1.0)
            };
            let y = solve_static(&m, &f)?;
            let w = m.eval_at(c, &y).w * d;
            errs.push((w - refs[k]) / refs[k]);
            if k % 2 == 0 {
                dofs.push(m.nfree);
            }
        }
        let m = model(element, "clamped", n)?;
        let modes = lowest_modes(&m, 1)?;
        let lam2 = modes.omega[0] * (m.section.mass_density / m.section.rigidity).sqrt();
        errs.push((lam2 - 35.985) / 35.985);
        print!("| {element} | {n}×{n} | {} / {} |", dofs[0], dofs[1]);
        for e in errs {
            print!(" {:+.3e} |", e);
        }
        println!();
    }
    Ok(())
}

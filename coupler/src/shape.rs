//! Shape-function mapping between the fluid's wall surface and the
//! structure's surface elements (`coupling.mapping`), the interface of the
//! polygon walls: the fluid samples the wall's face in patches (one per
//! lattice cell of the face, `InterfaceMesh.surface`), the structure sends
//! its elements (`InterfaceMesh.elements`: a plate's quadrilaterals, a
//! beam's segments). After the compatible-interface coupling of Sun et al.
//! (Adv. Model. Simul. Eng. Sci. 10:11, 2023), whose FE surface mesh is the
//! fluid's wall, and the shape-function-based interpolation (SFBI) of
//! Zhang, Zhao & Wan (Appl. Ocean Res. 114, 102775, 2021).
//!
//! With N_a the element's shape functions (linear on a segment, bilinear
//! on a quadrilateral, at the patch point's projection onto the element),
//! patch i's row is their mean over its samples q (`coupling.subsamples`
//! per side),
//!
//! ```text
//! H_ia = (1/S) Σ_q N_a(ξ(q)),
//! ```
//!
//! - the wall moves with the elements: u_i = Σ_a H_ia d_a, the mean of the
//!   FE surface's displacement over the patch (exact for a rigid motion:
//!   Σ_a N_a = 1);
//! - the nodal forces are the patches' pressure forces by the same matrix,
//!   F_a = Σ_i H_ia f_i with f_i = −P_i A_i n_i: ∫ N_a p dA for a pressure
//!   constant on each patch, so the total force is transferred exactly
//!   (conservative) and the load does the same work on the nodes as on
//!   the wall it moves (Σ_a F_a·d_a = Σ_i f_i·u_i: consistent with the
//!   motion).
//!
//! Unlike KFBI (eqs. 17–18) there is no kernel radius: a node loads and
//! moves only the patches on its own elements. The elements carry the nodal
//! displacements only: a plate's slopes (its BFS element's Hermite part)
//! are not exchanged, so between nodes the wall is the bilinear surface of
//! the nodes' displacements.

use crate::kfbi::{orphan, patch_samples, Kfbi, MappingError, Parts, Patches};
use rayon::prelude::*;

/// An element located for a sample: its index, shape-function parameters
/// (clamped onto the element), the sample's distance off the element's
/// plane or line, and how far outside the element it lies along it.
#[derive(Clone, Copy, Debug)]
struct Hit {
    element: usize,
    xi: [f64; 2],
    off: f64,
    outside: f64,
}

/// The shape-function mapping of the fluid's `patches` onto the elements
/// `elements` over `nodes`. A sample lies on an element when it is within
/// `reach` of its plane (line) and within half its patch's side beyond its
/// edges; a patch sees only the elements of its own part.
pub fn build(
    patches: Patches<'_>,
    nodes: &[[f64; 3]],
    elements: &[Vec<u32>],
    parts: Parts<'_>,
    reach: f64,
    subsamples: usize,
) -> Result<Kfbi, MappingError> {
    if !(reach.is_finite() && reach > 0.0) {
        return Err(MappingError::Radius(reach));
    }
    if nodes.is_empty() || elements.is_empty() {
        return Err(MappingError::NoNodes);
    }
    let n = patches.points.len();
    let ns = subsamples.max(1);
    let part_of = |e: &Vec<u32>| parts.node(e[0] as usize);
    let rows = (0..n)
        .into_par_iter()
        .map(|i| {
            let side = patch_side(&patches, i);
            let part = parts.particle(i);
            let mut acc: std::collections::BTreeMap<usize, f64> = Default::default();
            for (q, w) in patch_samples(&patches, i, ns) {
                let hit = elements
                    .iter()
                    .enumerate()
                    .filter(|(_, e)| part_of(e) == part)
                    .filter_map(|(k, e)| locate(&q, e, nodes, k))
                    .filter(|h| h.off <= reach && h.outside <= 0.5 * side + 1e-9 * reach)
                    .min_by(|a, b| {
                        (a.outside, a.off)
                            .partial_cmp(&(b.outside, b.off))
                            .unwrap_or(std::cmp::Ordering::Equal)
                    })
                    .ok_or_else(|| orphan(i, &q, parts, reach))?;
                let e = &elements[hit.element];
                for (a, na) in e.iter().zip(shape(e.len(), hit.xi)) {
                    if na != 0.0 {
                        *acc.entry(*a as usize).or_insert(0.0) += w * na;
                    }
                }
            }
            let total: f64 = acc.values().sum();
            Ok(acc.into_iter().map(|(a, v)| (a, v / total)).collect())
        })
        .collect();
    Kfbi::from_rows(rows, nodes, reach, parts)
}

/// The side of patch `i`'s square (its length in 2D).
fn patch_side(p: &Patches<'_>, i: usize) -> f64 {
    if p.dim == 2 {
        p.areas[i]
    } else {
        p.areas[i].max(0.0).sqrt()
    }
}

/// The shape functions of a 2-node segment at ξ (linear) or a 4-node
/// quadrilateral at (ξ, η) ∈ [0, 1]² (bilinear, nodes in order round it).
fn shape(nodes: usize, xi: [f64; 2]) -> Vec<f64> {
    let [s, t] = xi;
    if nodes == 2 {
        vec![1.0 - s, s]
    } else {
        vec![(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t]
    }
}

/// Where sample `q` projects onto element `e` (index `k`), if the element
/// is not degenerate.
fn locate(q: &[f64; 3], e: &[u32], nodes: &[[f64; 3]], k: usize) -> Option<Hit> {
    let x = |i: usize| nodes[e[i] as usize];
    let (xi, len) = if e.len() == 2 {
        let (a, b) = (x(0), x(1));
        let d = sub(&b, &a);
        let l2 = dot(&d, &d);
        if l2 <= 0.0 {
            return None;
        }
        ([dot(&sub(q, &a), &d) / l2, 0.0], [l2.sqrt(), 0.0])
    } else {
        let c = [x(0), x(1), x(2), x(3)];
        let xi = invert_bilinear(q, &c)?;
        (xi, [dist(&c[0], &c[1]), dist(&c[0], &c[3])])
    };
    let used = if e.len() == 2 { 1 } else { 2 };
    let mut outside: f64 = 0.0;
    let mut clamped = xi;
    for a in 0..used {
        let over = (-xi[a]).max(xi[a] - 1.0).max(0.0);
        outside = outside.max(over * len[a]);
        clamped[a] = xi[a].clamp(0.0, 1.0);
    }
    // The distance off the element's plane (line) at the unclamped
    // parameters.
    let off = dist(q, &point_at(e.len(), &xi, &x));
    Some(Hit {
        element: k,
        xi: clamped,
        off,
        outside,
    })
}

/// The element's point at parameters `xi`.
fn point_at(nodes: usize, xi: &[f64; 2], x: &impl Fn(usize) -> [f64; 3]) -> [f64; 3] {
    let n = shape(nodes, *xi);
    let mut p = [0.0; 3];
    for (k, nk) in n.iter().enumerate() {
        let xk = x(k);
        for a in 0..3 {
            p[a] += nk * xk[a];
        }
    }
    p
}

/// (ξ, η) of the quadrilateral `c` whose point is nearest to `q` (Gauss–
/// Newton on the bilinear map: one step for a parallelogram). None for a
/// degenerate element.
fn invert_bilinear(q: &[f64; 3], c: &[[f64; 3]; 4]) -> Option<[f64; 2]> {
    let mut xi = [0.5, 0.5];
    for _ in 0..20 {
        let [s, t] = xi;
        let p = point_at(4, &xi, &|k| c[k]);
        let r = sub(q, &p);
        let ds: [f64; 3] =
            std::array::from_fn(|a| (1.0 - t) * (c[1][a] - c[0][a]) + t * (c[2][a] - c[3][a]));
        let dt: [f64; 3] =
            std::array::from_fn(|a| (1.0 - s) * (c[3][a] - c[0][a]) + s * (c[2][a] - c[1][a]));
        let (a11, a12, a22) = (dot(&ds, &ds), dot(&ds, &dt), dot(&dt, &dt));
        let det = a11 * a22 - a12 * a12;
        if det.is_nan() || det <= 1e-300 * (a11 * a22).max(1e-300) {
            return None;
        }
        let (b1, b2) = (dot(&ds, &r), dot(&dt, &r));
        let step = [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det];
        xi = [s + step[0], t + step[1]];
        if step[0].abs().max(step[1].abs()) < 1e-13 {
            break;
        }
    }
    xi.iter().all(|v| v.is_finite()).then_some(xi)
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    dot(&sub(a, b), &sub(a, b)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plate of `nu` × `nv` square elements of side `h` in the plane
    /// x = `x0`, its nodes v-major: nodes and quadrilaterals.
    fn plate(nu: usize, nv: usize, h: f64, x0: f64) -> (Vec<[f64; 3]>, Vec<Vec<u32>>) {
        let mut nodes = Vec::new();
        for j in 0..=nv {
            for i in 0..=nu {
                nodes.push([x0, i as f64 * h, j as f64 * h]);
            }
        }
        let id = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
        let mut els = Vec::new();
        for j in 0..nv {
            for i in 0..nu {
                els.push(vec![id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        (nodes, els)
    }

    /// `n` patches of area `area` facing −x: their normals and areas.
    fn facing(n: usize, area: f64) -> (Vec<[f64; 3]>, Vec<f64>) {
        (vec![[-1.0, 0.0, 0.0]; n], vec![area; n])
    }

    /// The face's lattice cells of side `l0` over `w` × `h` at x = `x`.
    fn cells(w: f64, h: f64, l0: f64, x: f64) -> Vec<[f64; 3]> {
        let (nw, nh) = ((w / l0).round() as usize, (h / l0).round() as usize);
        let mut out = Vec::new();
        for k in 0..nh {
            for j in 0..nw {
                out.push([x, (j as f64 + 0.5) * l0, (k as f64 + 0.5) * l0]);
            }
        }
        out
    }

    /// The paper's wall (0.6 × 0.9 m, 12 × 18 elements of 0.05 m) under
    /// the face's cells of 0.03 m, 0.015 m off its plane: a rigid motion
    /// and a linear field are reproduced, the total force goes over
    /// exactly, and the nodal forces do the work of the patch forces on
    /// the mapped motion (to round-off).
    #[test]
    fn plate_rows_are_partitions_of_unity_and_the_map_is_conservative() {
        let (nodes, els) = plate(12, 18, 0.05, 3.015);
        let pts = cells(0.6, 0.9, 0.03, 3.0);
        let (normals, areas) = facing(pts.len(), 0.03 * 0.03);
        let patches = Patches {
            points: &pts,
            normals: &normals,
            areas: &areas,
            dim: 3,
        };
        let m = build(patches, &nodes, &els, Parts::default(), 0.05, 4).expect("a mapping");
        // A rigid translation moves every patch the same.
        let d: Vec<f64> = nodes.iter().flat_map(|_| [1e-3, -2e-3, 5e-4]).collect();
        let mut u = Vec::new();
        m.nodes_to_particles(&d, &mut u).expect("mapped");
        for c in u.chunks(3) {
            assert!((c[0] - 1e-3).abs() < 1e-15 && (c[1] + 2e-3).abs() < 1e-15);
        }
        // A linear displacement field is reproduced at each patch's centre.
        let lin: Vec<f64> = nodes
            .iter()
            .flat_map(|x| [0.01 * x[1] + 0.02 * x[2], 0.0, 0.0])
            .collect();
        m.nodes_to_particles(&lin, &mut u).expect("mapped");
        for (c, p) in u.chunks(3).zip(&pts) {
            let want = 0.01 * p[1] + 0.02 * p[2];
            assert!((c[0] - want).abs() < 1e-14, "{} vs {want}", c[0]);
        }
        // Conservation and consistency for a hydrostatic pressure.
        let pressure: Vec<f64> = pts
            .iter()
            .map(|p| 9810.0 * (0.57 - p[2]).max(0.0))
            .collect();
        let mut f = Vec::new();
        crate::kfbi::pressure_forces(&pressure, &areas, &normals, &mut f).expect("forces");
        let mut fnode = Vec::new();
        m.particles_to_nodes(&f, &mut fnode).expect("mapped");
        let total = |v: &[f64]| v.chunks(3).map(|c| c[0]).sum::<f64>();
        assert!((total(&f) - total(&fnode)).abs() < 1e-12 * total(&f).abs());
        let work_nodes: f64 = fnode.iter().zip(&lin).map(|(a, b)| a * b).sum();
        let work_patches: f64 = f.iter().zip(&u).map(|(a, b)| a * b).sum();
        assert!((work_nodes - work_patches).abs() < 1e-12 * work_patches.abs());
    }

    /// Uniform pressure on a plate whose elements the cells tile exactly
    /// (0.06 m elements, 0.03 m cells, one sample per cell): every interior
    /// node gets p h², every edge node half, every corner a quarter (the
    /// consistent load of bilinear elements), where KFBI's point sampling
    /// is off by up to 1.7 % at this aliasing (`kfbi.rs` tests).
    #[test]
    fn a_uniform_pressure_gives_the_tributary_loads() {
        let h = 0.06;
        let (nodes, els) = plate(4, 3, h, 1.0);
        let pts = cells(0.24, 0.18, 0.03, 1.0);
        let (normals, areas) = facing(pts.len(), 0.03 * 0.03);
        let patches = Patches {
            points: &pts,
            normals: &normals,
            areas: &areas,
            dim: 3,
        };
        let m = build(patches, &nodes, &els, Parts::default(), 0.01, 8).expect("a mapping");
        let pressure = vec![1000.0; pts.len()];
        let mut f = Vec::new();
        crate::kfbi::pressure_forces(&pressure, &areas, &normals, &mut f).expect("forces");
        let mut fnode = Vec::new();
        m.particles_to_nodes(&f, &mut fnode).expect("mapped");
        for (k, x) in nodes.iter().enumerate() {
            let edge_u = x[1].abs() < 1e-9 || (x[1] - 0.24).abs() < 1e-9;
            let edge_v = x[2].abs() < 1e-9 || (x[2] - 0.18).abs() < 1e-9;
            let share = match (edge_u, edge_v) {
                (false, false) => 1.0,
                (true, true) => 0.25,
                _ => 0.5,
            };
            // The force is along −n = +x.
            let want = 1000.0 * h * h * share;
            assert!(
                (fnode[3 * k] - want).abs() < 1e-9 * want,
                "node {k} at {x:?}: {} vs {want}",
                fnode[3 * k]
            );
        }
    }

    /// A beam's segments in 2D: the patches along it take the linear
    /// interpolation of its nodes; a patch beyond the beam's end by more
    /// than half its length, or farther than the reach off its line, is
    /// named.
    #[test]
    fn segments_interpolate_linearly_and_strays_are_named() {
        let nodes: Vec<[f64; 3]> = (0..=4)
            .map(|k| [0.205, 0.3 - 0.075 * k as f64, 0.0])
            .collect();
        let els: Vec<Vec<u32>> = (0..4).map(|k| vec![k, k + 1]).collect();
        let pts: Vec<[f64; 3]> = (0..30)
            .map(|k| [0.2, 0.005 + 0.01 * k as f64, 0.0])
            .collect();
        let (normals, areas) = facing(pts.len(), 0.01);
        let patches = Patches {
            points: &pts,
            normals: &normals,
            areas: &areas,
            dim: 2,
        };
        let m = build(patches, &nodes, &els, Parts::default(), 0.01, 3).expect("a mapping");
        let d: Vec<f64> = nodes.iter().flat_map(|x| [x[1] * x[1], 0.0, 0.0]).collect();
        let mut u = Vec::new();
        m.nodes_to_particles(&d, &mut u).expect("mapped");
        // y² interpolated linearly between nodes 0.075 apart, averaged over
        // the patch: above y² by at most (0.075/2)², the interpolation error.
        for (c, p) in u.chunks(3).zip(&pts) {
            let e = c[0] - p[1] * p[1];
            assert!(e > -1e-12 && e < 0.25 * 0.075 * 0.075, "{e} at {p:?}");
        }
        let mut far = pts.clone();
        far[3][0] = 0.23;
        let patches = Patches {
            points: &far,
            ..patches
        };
        let e = build(patches, &nodes, &els, Parts::default(), 0.01, 3).unwrap_err();
        assert!(matches!(e, MappingError::Orphan { index: 3, .. }), "{e}");
    }
}

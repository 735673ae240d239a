//! Rigid obstacles from triangle meshes (`[[fluid.mesh]]`: STL read by the
//! `stl_io` crate, Wavefront OBJ by `tobj`), for the polygon walls: a
//! closed surface bounding a solid, checked when the scene is loaded, and
//! its signed depth
//!
//! s(x) = ±min_t dist(x, t),  + inside (|winding number| > ½), − outside,
//!
//! the winding number being the sum of the triangles' solid angles over 4π
//! (Van Oosterom & Strackee, IEEE Trans. Biomed. Eng. 30 (1983) 125), which
//! needs neither an orientation nor a ray test. The closest point on a
//! triangle is Ericson's (Real-Time Collision Detection, 2005, §5.1.5).

use crate::vec3::{dot3, sub};
use std::collections::HashMap;

/// A triangle mesh in metres, its triangles in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    pub file: String,
    pub tris: Vec<[[f64; 3]; 3]>,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

/// How a mesh file is placed: x_scene = scale · x_file + offset.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    pub scale: f64,
    pub offset: [f64; 3],
}

impl TriMesh {
    /// Read the mesh file `path` (STL, binary or ASCII, or Wavefront OBJ,
    /// by the extension), placed by `at`, and check it: closed (every edge
    /// shared by exactly two triangles), no triangle with an area below
    /// `min_area`, inside `bounds`. Errors name the file and the triangle
    /// (counted from 0 in file order).
    pub fn load(
        path: &std::path::Path,
        at: Placement,
        min_area: f64,
        bounds: ([f64; 3], [f64; 3]),
    ) -> Result<Self, String> {
        let name = path.display().to_string();
        let (verts, faces) = read_faces(path, &name)?;
        if faces.is_empty() {
            return Err(format!("{name}: no triangles"));
        }
        let place =
            |v: &[f64; 3]| -> [f64; 3] { std::array::from_fn(|a| at.scale * v[a] + at.offset[a]) };
        let verts: Vec<[f64; 3]> = verts.iter().map(place).collect();
        let tris = triangles(&name, &verts, &faces)?;
        check_areas(&name, &tris, min_area)?;
        check_closed(&name, &faces)?;
        let m = Self::from_triangles(name, tris);
        m.check_inside(bounds, at.scale)?;
        Ok(m)
    }

    /// The mesh of `tris` (already checked).
    pub fn from_triangles(file: String, tris: Vec<[[f64; 3]; 3]>) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for v in tris.iter().flatten() {
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
        Self { file, tris, lo, hi }
    }

    /// Every vertex inside `bounds`, else the first triangle outside, with
    /// a hint when the file's units look like millimetres.
    fn check_inside(&self, (lo, hi): ([f64; 3], [f64; 3]), scale: f64) -> Result<(), String> {
        for (k, t) in self.tris.iter().enumerate() {
            if let Some(v) = t
                .iter()
                .find(|v| (0..3).any(|a| v[a] < lo[a] || v[a] > hi[a]))
            {
                let size: f64 = (0..3).map(|a| self.hi[a] - self.lo[a]).fold(0.0, f64::max);
                let tank: f64 = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
                let hint = if size > 100.0 * tank {
                    format!(
                        "; the mesh is {size:.3} m across against the tank's {tank:.3} m: if the file is in millimetres, set scale = {}",
                        scale * 1e-3
                    )
                } else {
                    String::new()
                };
                return Err(format!(
                    "{}: triangle {k} lies outside the tank (vertex at {v:?} m){hint}",
                    self.file
                ));
            }
        }
        Ok(())
    }

    /// The signed depth s(x): the distance to the surface, + inside.
    pub fn depth(&self, x: &[f64; 3]) -> f64 {
        let mut d2 = f64::INFINITY;
        let mut omega = 0.0;
        for t in &self.tris {
            let c = closest_on_triangle(x, t);
            let d = sub(&c, x);
            d2 = d2.min(dot3(&d, &d));
            omega += solid_angle(x, t);
        }
        let inside = (omega / (4.0 * std::f64::consts::PI)).abs() > 0.5;
        if inside {
            d2.sqrt()
        } else {
            -d2.sqrt()
        }
    }
}

/// The vertices (file units) and triangles of the file, read by its
/// extension: `.stl` or `.obj`, in any case.
fn read_faces(path: &std::path::Path, name: &str) -> Result<Faces, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("stl") => read_stl(path, name),
        Some("obj") => read_obj(path, name),
        _ => Err(format!(
            "{name}: unknown mesh format; the accepted extensions are .stl (STL, binary or ASCII) and .obj (Wavefront OBJ)"
        )),
    }
}

/// Vertices and the triangles' vertex indices.
type Faces = (Vec<[f64; 3]>, Vec<[usize; 3]>);

/// The corners of each face.
fn triangles(
    name: &str,
    verts: &[[f64; 3]],
    faces: &[[usize; 3]],
) -> Result<Vec<[[f64; 3]; 3]>, String> {
    let corner = |k: usize, i: usize| {
        verts.get(i).copied().ok_or_else(|| {
            format!(
                "{name}: triangle {k} refers to vertex {i} of {}",
                verts.len()
            )
        })
    };
    faces
        .iter()
        .enumerate()
        .map(|(k, f)| Ok([corner(k, f[0])?, corner(k, f[1])?, corner(k, f[2])?]))
        .collect()
}

/// An STL file (binary or ASCII); `stl_io` merges the corners at the same
/// position into one vertex.
fn read_stl(path: &std::path::Path, name: &str) -> Result<Faces, String> {
    let mut file = std::fs::File::open(path).map_err(|e| format!("{name}: {e}"))?;
    let mesh = stl_io::read_stl(&mut file)
        .map_err(|e| format!("{name}: not a readable STL file ({e})"))?;
    let verts = mesh.vertices.iter().map(|v| v.0.map(f64::from)).collect();
    let faces = mesh.faces.iter().map(|f| f.vertices).collect();
    Ok((verts, faces))
}

/// A Wavefront OBJ file, its polygons triangulated as fans by `tobj`
/// (a quad a b c d is a b c, a c d), points, lines and materials ignored.
/// All its models (objects, groups) are one mesh: `tobj` numbers each
/// model's vertices apart, so vertices at the same position are merged
/// into one, as in an STL file.
fn read_obj(path: &std::path::Path, name: &str) -> Result<Faces, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{name}: {e}"))?;
    let options = tobj::LoadOptions {
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let no_materials = |_: &std::path::Path| Err(tobj::LoadError::OpenFileFailed);
    let (models, _) =
        tobj::load_obj_buf(&mut std::io::BufReader::new(file), &options, no_materials)
            .map_err(|e| format!("{name}: not a readable OBJ file ({e})"))?;
    let mut verts: Vec<[f64; 3]> = Vec::new();
    let mut index: HashMap<[u64; 3], usize> = HashMap::new();
    let mut faces = Vec::new();
    for model in &models {
        let mesh = &model.mesh;
        let mut ids = Vec::with_capacity(mesh.positions.len() / 3);
        for p in mesh.positions.chunks_exact(3) {
            let v = [p[0], p[1], p[2]].map(f64::from);
            // + 0.0 makes −0 and 0 one key.
            let key = v.map(|x| (x + 0.0).to_bits());
            let id = *index.entry(key).or_insert(verts.len());
            if id == verts.len() {
                verts.push(v);
            }
            ids.push(id);
        }
        for t in mesh.indices.chunks_exact(3) {
            let id = |i: u32| {
                ids.get(i as usize).copied().ok_or_else(|| {
                    format!(
                        "{name}: triangle {} refers to a vertex the file does not have",
                        faces.len()
                    )
                })
            };
            faces.push([id(t[0])?, id(t[1])?, id(t[2])?]);
        }
    }
    Ok((verts, faces))
}

/// Every undirected edge in exactly two triangles.
fn check_closed(name: &str, faces: &[[usize; 3]]) -> Result<(), String> {
    let mut edges: HashMap<(usize, usize), (usize, u32)> = HashMap::new();
    for (k, f) in faces.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (f[e], f[(e + 1) % 3]);
            let key = (a.min(b), a.max(b));
            let entry = edges.entry(key).or_insert((k, 0));
            entry.1 += 1;
        }
    }
    let mut bad: Vec<(usize, u32)> = edges.values().filter(|(_, n)| *n != 2).copied().collect();
    bad.sort_unstable();
    match bad.first() {
        None => Ok(()),
        Some(&(k, n)) => Err(format!(
            "{name}: not closed: an edge of triangle {k} is shared by {n} triangle(s) instead of 2 ({} such edges); the mesh must bound a solid",
            bad.len()
        )),
    }
}

/// No triangle of area below `min_area` (m²).
fn check_areas(name: &str, tris: &[[[f64; 3]; 3]], min_area: f64) -> Result<(), String> {
    for (k, t) in tris.iter().enumerate() {
        let (u, v) = (sub(&t[1], &t[0]), sub(&t[2], &t[0]));
        let c = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let area = 0.5 * dot3(&c, &c).sqrt();
        if area.is_nan() || area < min_area {
            return Err(format!(
                "{name}: triangle {k} is degenerate (area {area:.3e} m², below {min_area:.1e} m²; vertices {:?})",
                t
            ));
        }
    }
    Ok(())
}

/// The solid angle of triangle `t` seen from `x` (signed by orientation).
fn solid_angle(x: &[f64; 3], t: &[[f64; 3]; 3]) -> f64 {
    let (a, b, c) = (sub(&t[0], x), sub(&t[1], x), sub(&t[2], x));
    let (la, lb, lc) = (
        dot3(&a, &a).sqrt(),
        dot3(&b, &b).sqrt(),
        dot3(&c, &c).sqrt(),
    );
    let cross = [
        b[1] * c[2] - b[2] * c[1],
        b[2] * c[0] - b[0] * c[2],
        b[0] * c[1] - b[1] * c[0],
    ];
    let num = dot3(&a, &cross);
    let den = la * lb * lc + dot3(&a, &b) * lc + dot3(&a, &c) * lb + dot3(&b, &c) * la;
    2.0 * num.atan2(den)
}

/// The point of triangle `t` closest to `p` (Ericson 2005, §5.1.5).
fn closest_on_triangle(p: &[f64; 3], t: &[[f64; 3]; 3]) -> [f64; 3] {
    let (a, b, c) = (t[0], t[1], t[2]);
    let (ab, ac, ap) = (sub(&b, &a), sub(&c, &a), sub(p, &a));
    let (d1, d2) = (dot3(&ab, &ap), dot3(&ac, &ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, &b);
    let (d3, d4) = (dot3(&ab, &bp), dot3(&ac, &bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let at =
        |u: &[f64; 3], s: f64, o: &[f64; 3]| [o[0] + s * u[0], o[1] + s * u[1], o[2] + s * u[2]];
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return at(&ab, d1 / (d1 - d3), &a);
    }
    let cp = sub(p, &c);
    let (d5, d6) = (dot3(&ab, &cp), dot3(&ac, &cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return at(&ac, d2 / (d2 - d6), &a);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let bc = sub(&c, &b);
        return at(&bc, (d4 - d3) / ((d4 - d3) + (d5 - d6)), &b);
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [
        a[0] + ab[0] * v + ac[0] * w,
        a[1] + ab[1] * v + ac[1] * w,
        a[2] + ab[2] * v + ac[2] * w,
    ]
}

/// The 12 outward triangles of the box `lo .. hi` (a closed mesh).
pub fn box_triangles(lo: [f64; 3], hi: [f64; 3]) -> Vec<[[f64; 3]; 3]> {
    let v = |i: usize| {
        [
            if i & 1 == 0 { lo[0] } else { hi[0] },
            if i & 2 == 0 { lo[1] } else { hi[1] },
            if i & 4 == 0 { lo[2] } else { hi[2] },
        ]
    };
    // Each face as a quad, counter-clockwise seen from outside.
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut out = Vec::with_capacity(12);
    for q in quads {
        out.push([v(q[0]), v(q[1]), v(q[2])]);
        out.push([v(q[0]), v(q[2]), v(q[3])]);
    }
    out
}

/// Write `tris` as a binary STL file (f32 coordinates).
pub fn write_stl(path: &std::path::Path, tris: &[[[f64; 3]; 3]]) -> Result<(), String> {
    let list: Vec<stl_io::Triangle> = tris
        .iter()
        .map(|t| stl_io::Triangle {
            normal: stl_io::Vector::new([0.0, 0.0, 0.0]),
            vertices: t.map(|v| stl_io::Vector::new(v.map(|x| x as f32))),
        })
        .collect();
    let name = path.display();
    let mut f = std::fs::File::create(path).map_err(|e| format!("{name}: {e}"))?;
    stl_io::write_stl(&mut f, list.iter()).map_err(|e| format!("{name}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("fluid-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        dir.join(name)
    }

    const TANK: ([f64; 3], [f64; 3]) = ([0.0; 3], [1.0, 1.0, 1.0]);
    const AT: Placement = Placement {
        scale: 1.0,
        offset: [0.0; 3],
    };

    /// A cube read back from STL: its depth is the distance to the nearest
    /// face inside, to the nearest face, edge or corner outside (to f32
    /// rounding of the file, 1e-6 m).
    #[test]
    fn a_cube_has_the_box_distance() {
        let path = tmp("cube.stl");
        write_stl(&path, &box_triangles([0.2, 0.2, 0.2], [0.4, 0.5, 0.6])).expect("written");
        let m = TriMesh::load(&path, AT, 1e-8, TANK).expect("a closed cube");
        let near = |a: f64, b: f64| (a - b).abs() < 1e-6;
        assert!(near(m.depth(&[0.3, 0.35, 0.4]), 0.1));
        assert!(near(m.depth(&[0.3, 0.25, 0.4]), 0.05));
        assert!(near(m.depth(&[0.1, 0.35, 0.4]), -0.1));
        assert!(near(m.depth(&[0.1, 0.1, 0.4]), -(0.02f64).sqrt()));
        assert!(near(m.depth(&[0.1, 0.1, 0.1]), -(0.03f64).sqrt()));
    }

    /// Bad meshes are refused naming the file and the triangle: one face
    /// missing (not closed), a triangle of zero area, a cube outside the
    /// tank, and a cube in millimetres (with the scale to set).
    #[test]
    fn bad_meshes_name_the_file_and_the_triangle() {
        let cube = box_triangles([0.2, 0.2, 0.2], [0.4, 0.4, 0.4]);
        let open = tmp("open.stl");
        write_stl(&open, &cube[..11]).expect("written");
        let e = TriMesh::load(&open, AT, 1e-8, TANK).expect_err("open");
        assert!(
            e.contains("open.stl") && e.contains("not closed") && e.contains("triangle"),
            "{e}"
        );

        let mut flat = cube.clone();
        flat[0][2] = flat[0][1];
        let degenerate = tmp("degenerate.stl");
        write_stl(&degenerate, &flat).expect("written");
        let e = TriMesh::load(&degenerate, AT, 1e-8, TANK).expect_err("degenerate");
        assert!(
            e.contains("degenerate.stl: triangle 0 is degenerate"),
            "{e}"
        );

        let outside = tmp("outside.stl");
        write_stl(&outside, &box_triangles([0.8, 0.8, 0.8], [1.2, 0.9, 0.9])).expect("written");
        let e = TriMesh::load(&outside, AT, 1e-8, TANK).expect_err("outside");
        assert!(
            e.contains("outside.stl: triangle") && e.contains("outside the tank"),
            "{e}"
        );
        assert!(!e.contains("millimetres"), "{e}");

        let mm = tmp("mm.stl");
        write_stl(
            &mm,
            &box_triangles([200.0, 200.0, 200.0], [400.0, 400.0, 400.0]),
        )
        .expect("written");
        let e = TriMesh::load(&mm, AT, 1e-8, TANK).expect_err("millimetres");
        assert!(
            e.contains("millimetres") && e.contains("scale = 0.001"),
            "{e}"
        );
        let scaled = Placement {
            scale: 1e-3,
            offset: [0.0; 3],
        };
        assert!(TriMesh::load(&mm, scaled, 1e-8, TANK).is_ok());

        let missing = tmp("missing.stl");
        let e = TriMesh::load(&missing, AT, 1e-8, TANK).expect_err("missing");
        assert!(e.contains("missing.stl"), "{e}");
    }

    /// The cube of `a_cube_has_the_box_distance` as OBJ text: its vertices
    /// numbered as `box_triangles` does (x, y, z the bits 0, 1, 2), its
    /// faces in the same order.
    const OBJ_CUBE_VERTICES: &str = "\
v 0.2 0.2 0.2
v 0.4 0.2 0.2
v 0.2 0.5 0.2
v 0.4 0.5 0.2
v 0.2 0.2 0.6
v 0.4 0.2 0.6
v 0.2 0.5 0.6
v 0.4 0.5 0.6
";
    const OBJ_CUBE_TRIANGLES: &str = "\
f 1 3 4
f 1 4 2
f 5 6 8
f 5 8 7
f 1 2 6
f 1 6 5
f 3 7 8
f 3 8 4
f 1 5 7
f 1 7 3
f 2 4 8
f 2 8 6
";

    fn write_text(name: &str, text: &str) -> std::path::PathBuf {
        let path = tmp(name);
        std::fs::write(&path, text).expect("a temporary file");
        path
    }

    /// Every coordinate of `a` within 1e-6 m of `b`'s (the f32 of an STL).
    fn same_triangles(a: &TriMesh, b: &TriMesh) {
        assert_eq!(a.tris.len(), b.tris.len());
        for (k, (ta, tb)) in a.tris.iter().zip(&b.tris).enumerate() {
            for (va, vb) in ta.iter().zip(tb) {
                for (xa, xb) in va.iter().zip(vb) {
                    assert!(
                        (xa - xb).abs() < 1e-6,
                        "triangle {k}: {ta:?} against {tb:?}"
                    );
                }
            }
        }
    }

    /// The depth of `a` and `b` within 1e-6 m at points inside, on the
    /// faces' sides, next to an edge and a corner.
    fn same_depths(a: &TriMesh, b: &TriMesh) {
        let points = [
            [0.3, 0.35, 0.4],
            [0.3, 0.25, 0.4],
            [0.21, 0.49, 0.59],
            [0.1, 0.35, 0.4],
            [0.1, 0.1, 0.4],
            [0.1, 0.1, 0.1],
            [0.7, 0.9, 0.8],
        ];
        for x in points {
            let (da, db) = (a.depth(&x), b.depth(&x));
            assert!((da - db).abs() < 1e-6, "at {x:?}: {da} against {db}");
        }
    }

    /// An OBJ cube is the STL cube: the same triangles in the same order
    /// and the same depth, to the f32 rounding of the STL file (1e-6 m);
    /// the extension is read in any case.
    #[test]
    fn an_obj_cube_is_the_stl_cube() {
        let stl = tmp("cube-for-obj.stl");
        write_stl(&stl, &box_triangles([0.2, 0.2, 0.2], [0.4, 0.5, 0.6])).expect("written");
        let from_stl = TriMesh::load(&stl, AT, 1e-8, TANK).expect("the STL cube");
        let text = format!("# a cube\n{OBJ_CUBE_VERTICES}{OBJ_CUBE_TRIANGLES}");
        for name in ["cube.obj", "CUBE.OBJ"] {
            let from_obj =
                TriMesh::load(&write_text(name, &text), AT, 1e-8, TANK).expect("the OBJ cube");
            same_triangles(&from_obj, &from_stl);
            same_depths(&from_obj, &from_stl);
            assert!(from_obj.file.ends_with(name));
        }
    }

    /// Quads (with normal indices, a material library that is not there,
    /// and the faces split over two objects that share vertices) are
    /// triangulated as a b c, a c d: the triangles of `box_triangles`, a
    /// closed cube.
    #[test]
    fn obj_quads_in_two_objects_are_triangulated_and_closed() {
        let text = format!(
            "mtllib missing.mtl\n{OBJ_CUBE_VERTICES}vn 0 0 -1\n\
             o bottom\nusemtl steel\nf 1//1 3//1 4//1 2//1\nf 5 6 8 7\nf 1 2 6 5\n\
             o top\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
        );
        let m = TriMesh::load(&write_text("quads.obj", &text), AT, 1e-8, TANK)
            .expect("a closed cube of quads");
        let cube = TriMesh::from_triangles(
            "cube".into(),
            box_triangles([0.2, 0.2, 0.2], [0.4, 0.5, 0.6]),
        );
        same_triangles(&m, &cube);
        same_depths(&m, &cube);
    }

    /// An open OBJ (a face missing), a degenerate one (a quad's triangle
    /// of zero area: triangle 4 after triangulation) and one without faces
    /// are refused naming the file and the triangle.
    #[test]
    fn bad_obj_files_name_the_file_and_the_triangle() {
        let open = format!("{OBJ_CUBE_VERTICES}{}", &OBJ_CUBE_TRIANGLES[..8 * 9]);
        let e = TriMesh::load(&write_text("open.obj", &open), AT, 1e-8, TANK).expect_err("open");
        assert!(
            e.contains("open.obj: not closed: an edge of triangle"),
            "{e}"
        );

        let quads = "f 1 3 4 2\nf 5 6 8 7\nf 1 2 2 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
        let flat = format!("{OBJ_CUBE_VERTICES}{quads}");
        let e = TriMesh::load(&write_text("degenerate.obj", &flat), AT, 1e-8, TANK)
            .expect_err("degenerate");
        assert!(
            e.contains("degenerate.obj: triangle 4 is degenerate"),
            "{e}"
        );

        let e = TriMesh::load(&write_text("empty.obj", OBJ_CUBE_VERTICES), AT, 1e-8, TANK)
            .expect_err("no faces");
        assert!(e.contains("empty.obj: no triangles"), "{e}");

        let e = TriMesh::load(
            &write_text("bad.obj", "v 0.1 0.1\nf 1 2 3\n"),
            AT,
            1e-8,
            TANK,
        )
        .expect_err("unreadable");
        assert!(e.contains("bad.obj: not a readable OBJ file"), "{e}");
    }

    /// A file of another format is refused naming the accepted extensions.
    #[test]
    fn other_extensions_are_refused_naming_the_accepted_ones() {
        for name in ["cube.ply", "cube"] {
            let e = TriMesh::load(&write_text(name, "ply\n"), AT, 1e-8, TANK).expect_err(name);
            assert!(
                e.contains(name) && e.contains(".stl") && e.contains(".obj"),
                "{e}"
            );
        }
    }
}

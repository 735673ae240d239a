//! VTK XML writers that ParaView opens: `.vtp` point clouds and quad
//! surfaces, and `.pvd` collections tying a series of snapshots to times.
//! Files are written to a temporary name and renamed, so a killed run never
//! leaves a half-written snapshot.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Point data to attach to a snapshot.
pub enum PointData<'a> {
    Scalar(&'a str, &'a [f64]),
    Vector(&'a str, &'a [[f64; 3]]),
}

/// Write a `.vtp` file with `points` and, if `quads` is non-empty, polygons
/// (4 point indices each); otherwise every point is a vertex cell.
pub fn write_vtp(
    path: &Path,
    points: &[[f64; 3]],
    quads: &[[usize; 4]],
    data: &[PointData<'_>],
) -> std::io::Result<()> {
    let n = points.len();
    for d in data {
        let len = match d {
            PointData::Scalar(_, v) => v.len(),
            PointData::Vector(_, v) => v.len(),
        };
        if len != n {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("point data has {len} values for {n} points"),
            ));
        }
    }
    let mut s = String::with_capacity(64 * n + 1024);
    let (nverts, npolys) = if quads.is_empty() {
        (n, 0)
    } else {
        (0, quads.len())
    };
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\" byte_order=\"LittleEndian\">\n<PolyData>\n");
    let _ = writeln!(
        s,
        "<Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{nverts}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{npolys}\">"
    );
    s.push_str("<PointData>\n");
    for d in data {
        match d {
            PointData::Scalar(name, v) => {
                let _ = writeln!(
                    s,
                    "<DataArray type=\"Float64\" Name=\"{name}\" format=\"ascii\">"
                );
                for x in v.iter() {
                    let _ = write!(s, "{} ", fmt_f(*x));
                }
                s.push_str("\n</DataArray>\n");
            }
            PointData::Vector(name, v) => {
                let _ = writeln!(
                    s,
                    "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">"
                );
                for x in v.iter() {
                    let _ = write!(s, "{} {} {} ", fmt_f(x[0]), fmt_f(x[1]), fmt_f(x[2]));
                }
                s.push_str("\n</DataArray>\n");
            }
        }
    }
    s.push_str("</PointData>\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for p in points {
        let _ = write!(s, "{} {} {} ", fmt_f(p[0]), fmt_f(p[1]), fmt_f(p[2]));
    }
    s.push_str("\n</DataArray>\n</Points>\n");
    let cells = |s: &mut String, tag: &str, conn: &[usize], per: usize| {
        let _ = writeln!(s, "<{tag}>");
        s.push_str("<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
        for c in conn {
            let _ = write!(s, "{c} ");
        }
        s.push_str(
            "\n</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n",
        );
        for k in 1..=conn.len() / per {
            let _ = write!(s, "{} ", k * per);
        }
        s.push_str("\n</DataArray>\n");
        let _ = writeln!(s, "</{tag}>");
    };
    if quads.is_empty() {
        let conn: Vec<usize> = (0..n).collect();
        cells(&mut s, "Verts", &conn, 1);
    } else {
        let conn: Vec<usize> = quads.iter().flatten().copied().collect();
        cells(&mut s, "Polys", &conn, 4);
    }
    s.push_str("</Piece>\n</PolyData>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

fn fmt_f(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.7e}")
    } else {
        "0".to_string()
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// A `.pvd` collection: each added snapshot is recorded with its time and the
/// collection file is rewritten, so it is always valid.
pub struct PvdSeries {
    dir: PathBuf,
    stem: String,
    entries: Vec<(f64, String)>,
}

impl PvdSeries {
    /// Snapshots go to `dir/<stem>_NNNNN.vtp`, the collection to `dir/<stem>.pvd`.
    pub fn new(dir: &Path, stem: &str) -> Self {
        Self {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            entries: Vec::new(),
        }
    }

    /// A series that continues an interrupted one: `entries` are its
    /// `(time, file)` pairs so far (from [`PvdSeries::entries`]).
    pub fn resume(dir: &Path, stem: &str, entries: Vec<(f64, String)>) -> Self {
        Self {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            entries,
        }
    }

    /// The `(time, file)` pairs written so far.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }

    /// Path for the next snapshot file.
    pub fn next_path(&self) -> PathBuf {
        self.dir
            .join(format!("{}_{:05}.vtp", self.stem, self.entries.len()))
    }

    /// Record the snapshot just written at `next_path()` for time `t`.
    pub fn push(&mut self, t: f64) -> std::io::Result<()> {
        let file = format!("{}_{:05}.vtp", self.stem, self.entries.len());
        self.entries.push((t, file));
        let mut s = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n");
        for (t, f) in &self.entries {
            let _ = writeln!(
                s,
                "<DataSet timestep=\"{t:.9e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        s.push_str("</Collection>\n</VTKFile>\n");
        write_atomic(&self.dir.join(format!("{}.pvd", self.stem)), s.as_bytes())
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

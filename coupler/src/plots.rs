//! PNG plots of a finished run (plotters, bitmap backend, an embedded
//! DejaVu Sans font so no system font is needed):
//! `pressure.png` (pressure probes), `displacement.png` (displacement
//! probes), `iterations.png` (coupling iterations per window).

use plotters::prelude::*;
use scene::{ProbeKind, ProbeSpec};
use serde::Deserialize;
use std::path::Path;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Errors writing plots.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("reading {file}: {message}")]
    Read { file: String, message: String },
    #[error("drawing {file}: {message}")]
    Draw { file: String, message: String },
}

fn register_font() {
    use std::sync::Once;
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            tracing::warn!("embedded font rejected; plots will have no text");
        }
    });
}

/// A named series of `(x, y)` points.
pub type Series = (String, Vec<(f64, f64)>);

/// Draw line series into a PNG.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    xy_plot(path, title, x_label, y_label, series, false)
}

/// Draw one marker per point (e.g. error against wall time), with a legend.
pub fn scatter_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    xy_plot(path, title, x_label, y_label, series, true)
}

/// The one drawing routine behind [`line_plot`] and [`scatter_plot`].
fn xy_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    markers: bool,
) -> Result<(), PlotError> {
    register_font();
    let file = path.display().to_string();
    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw {
        file: file.clone(),
        message: e.to_string(),
    };
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(finite)
        .collect();
    if pts.is_empty() {
        return Ok(()); // nothing to draw
    }
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    // Lines fill the width; markers get a margin so none sits on the frame.
    let (px, py) = if markers {
        (
            ((x1 - x0) * 0.1).max(1e-3 * x1.abs().max(1.0)),
            ((y1 - y0) * 0.1).max(0.1),
        )
    } else {
        (0.0, ((y1 - y0) * 0.05).max(1e-12 * y1.abs().max(1.0)))
    };
    let x1 = if x1 - x0 < 1e-300 { x0 + 1.0 } else { x1 };
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))
        .map_err(|e| draw_err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| draw_err(&e))?;
    for (i, (name, v)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let drawn = if markers {
            chart
                .draw_series(
                    v.iter()
                        .filter(|p| finite(p))
                        .map(|&p| Circle::new(p, 6, color.filled())),
                )
                .map_err(|e| draw_err(&e))?
        } else {
            chart
                .draw_series(LineSeries::new(
                    v.iter().copied().filter(finite),
                    color.stroke_width(2),
                ))
                .map_err(|e| draw_err(&e))?
        };
        drawn.label(name.clone()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
        });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| draw_err(&e))?;
    root.present().map_err(|e| draw_err(&e))?;
    Ok(())
}

/// A CSV table: header names and rows of numbers.
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Csv {
    pub fn read(path: &Path) -> Result<Self, PlotError> {
        let text = std::fs::read_to_string(path).map_err(|e| PlotError::Read {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let rows = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                l.split(',')
                    .map(|v| v.trim().parse::<f64>().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Ok(Self { header, rows })
    }

    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.header.iter().position(|h| h == name)?;
        Some(
            self.rows
                .iter()
                .map(|r| r.get(i).copied().unwrap_or(f64::NAN))
                .collect(),
        )
    }

    /// `(t, column)` pairs, `t` being the first column.
    pub fn series(&self, name: &str) -> Option<Vec<(f64, f64)>> {
        let c = self.column(name)?;
        Some(
            self.rows
                .iter()
                .map(|r| r.first().copied().unwrap_or(f64::NAN))
                .zip(c)
                .collect(),
        )
    }
}

#[derive(Deserialize)]
struct ProbesOnly {
    #[serde(default)]
    probe: Vec<ProbeSpec>,
}

/// Probe specs of the scene a run wrote as `scene.toml`.
pub fn run_probes(dir: &Path) -> Vec<ProbeSpec> {
    std::fs::read_to_string(dir.join("scene.toml"))
        .ok()
        .and_then(|t| {
            let v: toml::Value = toml::from_str(&t).ok()?;
            let p = v
                .get("probe")
                .cloned()
                .unwrap_or(toml::Value::Array(vec![]));
            let mut tbl = toml::map::Map::new();
            tbl.insert("probe".into(), p);
            toml::Value::Table(tbl).try_into::<ProbesOnly>().ok()
        })
        .map(|p| p.probe)
        .unwrap_or_default()
}

/// Write the plots of the run in `dir`.
pub fn write_plots(dir: &Path) -> Result<(), PlotError> {
    let probes = Csv::read(&dir.join("probes.csv"))?;
    let specs = run_probes(dir);
    let of_kind = |k: ProbeKind| -> Vec<Series> {
        specs
            .iter()
            .filter(|s| s.kind == k)
            .flat_map(|s| {
                let mut v = Vec::new();
                if let Some(ser) = probes.series(&s.name) {
                    v.push((s.name.clone(), ser));
                }
                let f = format!("{}_filtered", s.name);
                if let Some(ser) = probes.series(&f) {
                    v.push((f, ser));
                }
                v
            })
            .collect()
    };
    let p = of_kind(ProbeKind::Pressure);
    if !p.is_empty() {
        line_plot(
            &dir.join("pressure.png"),
            "Wall pressure",
            "t (s)",
            "p (Pa)",
            &p,
        )?;
    }
    let d = of_kind(ProbeKind::Displacement);
    if !d.is_empty() {
        line_plot(
            &dir.join("displacement.png"),
            "Wall displacement",
            "t (s)",
            "w (m)",
            &d,
        )?;
    }
    if let Ok(c) = Csv::read(&dir.join("coupling.csv")) {
        if let (Some(t), Some(it)) = (c.column("t"), c.column("iterations")) {
            if it.iter().any(|&i| i > 1.0) {
                let s = vec![("iterations".to_string(), t.into_iter().zip(it).collect())];
                line_plot(
                    &dir.join("iterations.png"),
                    "Coupling iterations per window",
                    "t (s)",
                    "iterations",
                    &s,
                )?;
            }
        }
    }
    Ok(())
}

/// Read the points and one scalar field of a `.vtp` written by
/// [`scene::vtk::write_vtp`] (ASCII).
pub fn read_vtp(path: &Path, field: &str) -> Result<(Vec<[f64; 3]>, Vec<f64>), PlotError> {
    let text = std::fs::read_to_string(path).map_err(|e| PlotError::Read {
        file: path.display().to_string(),
        message: e.to_string(),
    })?;
    let block = |start: &str| -> Option<Vec<f64>> {
        let i = text.find(start)?;
        let body = &text[i..];
        let open = body.find('>')? + 1;
        let close = body.find("</DataArray>")?;
        Some(
            body[open..close]
                .split_whitespace()
                .filter_map(|v| v.parse().ok())
                .collect(),
        )
    };
    let pts = text
        .find("<Points>")
        .and_then(|i| {
            let body = &text[i..];
            let open = body.find("<DataArray")?;
            let rest = &body[open..];
            let gt = rest.find('>')? + 1;
            let close = rest.find("</DataArray>")?;
            Some(
                rest[gt..close]
                    .split_whitespace()
                    .filter_map(|v| v.parse::<f64>().ok())
                    .collect::<Vec<f64>>(),
            )
        })
        .ok_or_else(|| PlotError::Read {
            file: path.display().to_string(),
            message: "no <Points> block".into(),
        })?;
    let points: Vec<[f64; 3]> = pts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let values = block(&format!("Name=\"{field}\"")).unwrap_or_else(|| vec![0.0; points.len()]);
    Ok((points, values))
}

/// Render a particle snapshot as a side view (x against the vertical axis,
/// z in 3D or y in 2D), coloured by `field`, into a PNG.
pub fn render_particles(vtp: &Path, png: &Path, field: &str, title: &str) -> Result<(), PlotError> {
    register_font();
    let (points, values) = read_vtp(vtp, field)?;
    let file = png.display().to_string();
    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw {
        file: file.clone(),
        message: e.to_string(),
    };
    if points.is_empty() {
        return Ok(());
    }
    let vertical = if points.iter().all(|p| p[2] == 0.0) {
        1
    } else {
        2
    };
    let (x0, x1) = points
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[0]), a.1.max(p[0])));
    let (z0, z1) = points.iter().fold((f64::MAX, f64::MIN), |a, p| {
        (a.0.min(p[vertical]), a.1.max(p[vertical]))
    });
    let vmax = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-12);
    let w = 1200u32;
    let h = ((w as f64) * ((z1 - z0) / (x1 - x0).max(1e-9)).clamp(0.2, 1.0)) as u32 + 80;
    let root = BitMapBackend::new(png, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, z0..z1)
        .map_err(|e| draw_err(&e))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc(if vertical == 2 { "z (m)" } else { "y (m)" })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| draw_err(&e))?;
    // Draw far particles first (larger y in 3D), so the near side is on top.
    let mut order: Vec<usize> = (0..points.len()).collect();
    if vertical == 2 {
        order.sort_by(|&a, &b| points[b][1].total_cmp(&points[a][1]));
    }
    chart
        .draw_series(order.iter().map(|&i| {
            let s = (values.get(i).copied().unwrap_or(0.0) / vmax).clamp(0.0, 1.0);
            // blue (low) → red (high)
            let c = RGBColor(
                (255.0 * s) as u8,
                (80.0 * (1.0 - s)) as u8,
                (255.0 * (1.0 - s)) as u8,
            );
            Circle::new((points[i][0], points[i][vertical]), 2, c.filled())
        }))
        .map_err(|e| draw_err(&e))?;
    root.present().map_err(|e| draw_err(&e))?;
    Ok(())
}

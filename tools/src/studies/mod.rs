//! `coupler bench stability`, `skip`, `ensemble` and `hydroelastic`: every
//! case a real `coupler run --in-process` of the calling executable
//! ([`Runner`]), its row read back from the run's `summary.json` and
//! `probes.csv` ([`Outcome`]).
//!
//! - [`stability`]: the stress tests. Each case is a real `coupler run
//!   --in-process` of this executable on a shipped scene (embedded here and
//!   written to `OUT/scenes/`), pushed to a limit: the fluid's fixed step and
//!   Courant number on the 2D dam break to 2.0 s, the structure's step on the
//!   paper's §3.1 plate up to 100× its fundamental period, the
//!   structure-to-fluid mass ratio of a flexible wall on a resting tank for
//!   the explicit and the implicit schemes, a 5 s resting tank, and very
//!   stiff and very flexible walls in the 3D dam break. Every row says
//!   whether the run completed with bounded energy or which diagnostic
//!   stopped it; `bench-stability-limits.md` states the limits found.
//! - [`skip`]: what a scene does not need, switched off one at a time on the
//!   embedded default scene: the time each saves and how much the result
//!   moves.
//! - [`ensemble`]: a user's scene run again with gravity changed by 1e-5 to
//!   2e-4 of itself: how far one run's impact figures move.
//! - [`hydroelastic`]: the load reduction of a flexible tank face against
//!   its rigid twin over the wall's thickness, paired member by member.
//!
//! Energy bound (stated): a fluid run is bounded when its largest kinetic +
//! potential energy over the run (potential energy from the tank bottom) is
//! at most 1.05 × its value after the first window (a dam break only loses
//! energy; 5 % allows the MPS pressure noise); a structure run under a
//! step load is bounded when its largest centre deflection is at most
//! 2 × 1.02 the static value (each mode of an undamped linear system under
//! a step load swings between 0 and twice its static share, all shares
//! positive at the loaded point; 2 % for the mesh).

mod ensemble;
mod hydroelastic;
mod skip;
mod stability;

pub use ensemble::{ensemble, ENSEMBLE_MEMBERS_MAX};
pub use hydroelastic::{
    hydroelastic, replot as hydroelastic_replot, FirstFrequency, HYDROELASTIC_THICKNESS,
};
pub use skip::skip;
pub use stability::stability;

use crate::bench::run_coupler;
use crate::chart::PlotError;
use crate::compare::{figures, RunFigures};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const SCENES: [(&str, &str); 5] = [
    (
        "dam-break-2d.toml",
        include_str!("../../../deploy/scenes/dam-break-2d.toml"),
    ),
    (
        "plate-center-load.toml",
        include_str!("../../../deploy/scenes/plate-center-load.toml"),
    ),
    (
        "hydrostatic-2d-elastic-wall.toml",
        include_str!("../../../deploy/scenes/hydrostatic-2d-elastic-wall.toml"),
    ),
    (
        "hydrostatic-2d.toml",
        include_str!("../../../deploy/scenes/hydrostatic-2d.toml"),
    ),
    (
        "default-elastic-small.toml",
        include_str!("../../../deploy/scenes/default-elastic-small.toml"),
    ),
];

/// Fluid energy bound: largest E over the run ≤ this × E after the first window.
pub const FLUID_ENERGY_BOUND: f64 = 1.05;
/// Structure bound under a step load: largest deflection ≤ 2 × this × static.
pub const STEP_LOAD_BOUND: f64 = 1.02;

/// What one run gave.
#[derive(Clone, Debug, Default)]
struct Outcome {
    ok: bool,
    /// The error message of a failed run (from summary.json, else stderr).
    error: String,
    t_end: f64,
    wall_s: f64,
    windows: f64,
    mean_it: f64,
    max_it: f64,
    steps: f64,
    fluid_e_first: f64,
    fluid_e_max: f64,
    fluid_ke_max: f64,
    /// Largest |displacement| over the displacement probes, m.
    max_deflection: f64,
    first_peak_pa: f64,
    /// The run's figures (`coupler compare`'s), or why they could not be read.
    figures: Option<RunFigures>,
    figures_error: String,
    /// Per-probe statistics from summary.json.
    probes: Value,
}

impl Outcome {
    /// The sensor figures of the run's first sensor and force probe:
    /// impact time (s), first peak of the centred mean (Pa), impulse
    /// (Pa·s), peak force (N); NaN where there is none.
    fn robust(&self) -> [f64; 4] {
        let nan = f64::NAN;
        let fig = self.figures.as_ref();
        let sensor = fig.and_then(|f| f.first_sensor()).and_then(|s| s.impact);
        let force = fig.and_then(|f| f.first_force()).and_then(|s| s.impact);
        [
            sensor.map_or(nan, |i| i.t_impact),
            sensor.map_or(nan, |i| i.peak),
            sensor.and_then(|i| i.impulse).unwrap_or(nan),
            force.map_or(nan, |i| i.peak),
        ]
    }
    fn energy_ratio(&self) -> f64 {
        self.fluid_e_max / self.fluid_e_first
    }
    fn kinetic_ratio(&self) -> f64 {
        self.fluid_ke_max / self.fluid_e_first
    }
    fn status(&self) -> String {
        if self.ok {
            "completed".into()
        } else {
            format!("stopped at t = {:.4} s: {}", self.t_end, short(&self.error))
        }
    }
}

fn short(s: &str) -> String {
    let one = s.replace(['\n', '|', ','], " ");
    if one.chars().count() > 160 {
        format!("{}…", one.chars().take(160).collect::<String>())
    } else {
        one
    }
}

fn read_err(file: &Path, message: impl ToString) -> PlotError {
    PlotError::Read {
        file: file.display().to_string(),
        message: message.to_string(),
    }
}

fn io_err(file: &Path) -> impl Fn(std::io::Error) -> PlotError + '_ {
    move |e| PlotError::Draw {
        file: file.display().to_string(),
        message: e.to_string(),
    }
}

struct Runner {
    exe: PathBuf,
    out: PathBuf,
    extra: Vec<String>,
    k: usize,
}

impl Runner {
    fn new(out: &Path, extra: &[String]) -> Result<Self, PlotError> {
        let exe = std::env::current_exe().map_err(|e| PlotError::Read {
            file: "current executable".into(),
            message: e.to_string(),
        })?;
        let sd = out.join("scenes");
        std::fs::create_dir_all(&sd).map_err(io_err(&sd))?;
        for (name, text) in SCENES {
            let p = sd.join(name);
            std::fs::write(&p, text).map_err(io_err(&p))?;
        }
        Ok(Self {
            exe,
            out: out.to_path_buf(),
            extra: extra.to_vec(),
            k: 0,
        })
    }

    /// `coupler run --in-process SCENE --out OUT/caseNN --set …`.
    fn run(&mut self, label: &str, scene: &str, sets: &[String]) -> Result<Outcome, PlotError> {
        self.k += 1;
        let dir = self.out.join(format!("case{:02}", self.k));
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        tracing::info!(case = label, dir = %dir.display(), "bench case");
        let o = run_coupler(
            &self.exe,
            Some(&self.out.join("scenes").join(scene)),
            &dir,
            sets.iter().chain(&self.extra),
            true,
        )?;
        let (summary, stderr, wall) = (o.summary, o.stderr, o.wall_s);
        let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        let mut r = Outcome {
            ok: o.status.success() && summary["status"] == "ok",
            error: summary["error"]
                .as_str()
                .map(str::to_string)
                .unwrap_or_else(|| {
                    stderr
                        .lines()
                        .rev()
                        .find(|l| !l.trim().is_empty())
                        .unwrap_or("no summary.json and no message")
                        .to_string()
                }),
            t_end: f(&summary["t_end"]),
            wall_s: summary["wall_time_s"].as_f64().unwrap_or(wall),
            windows: f(&summary["windows"]),
            mean_it: f(&summary["mean_iterations"]),
            max_it: f(&summary["max_iterations"]),
            steps: f(&summary["fluid_steps"]),
            fluid_e_first: f(&summary["energy"]["fluid_first_window"]),
            fluid_e_max: f(&summary["energy"]["fluid_max"]["value"]),
            fluid_ke_max: f(&summary["energy"]["fluid_max_kinetic"]["value"]),
            max_deflection: f64::NAN,
            first_peak_pa: f64::NAN,
            figures: None,
            figures_error: String::new(),
            probes: summary["probes"].clone(),
        };
        if r.ok {
            r.error.clear();
        } else {
            tracing::warn!(case = label, error = %short(&r.error), "case stopped");
        }
        match figures(&dir) {
            Ok(fig) => {
                r.max_deflection = fig.max_deflection.as_ref().map_or(f64::NAN, |d| d.2.abs());
                r.first_peak_pa = fig.first_peak().map_or(f64::NAN, |p| p.1);
                r.figures = Some(fig);
            }
            Err(e) => r.figures_error = e.to_string(),
        }
        Ok(r)
    }
}

fn sets(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn fmt_e(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3e}")
    } else {
        "–".into()
    }
}

fn fmt_f(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        "–".into()
    }
}

/// One table: Markdown and CSV side by side.
struct Table {
    md: String,
    csv: String,
}

impl Table {
    fn new(cols: &[&str]) -> Self {
        let mut md = format!("| {} |\n", cols.join(" | "));
        let _ = writeln!(md, "|{}", "---|".repeat(cols.len()));
        Self {
            md,
            csv: format!("{}\n", cols.join(",")),
        }
    }
    fn row(&mut self, cells: &[String]) {
        let _ = writeln!(self.md, "| {} |", cells.join(" | "));
        let c: Vec<String> = cells.iter().map(|c| c.replace(',', ";")).collect();
        let _ = writeln!(self.csv, "{}", c.join(","));
    }
}

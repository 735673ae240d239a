//! The `[coupling]` scene section (documented key by key in
//! `deploy/scenes/README.md`).

use crate::acceleration::Method;
use scene::{SceneDoc, SceneError};
use serde::{Deserialize, Serialize};

/// Explicit (serial staggered, as in the paper) or implicit (fixed point per window).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SchemeKind {
    Explicit,
    Implicit,
}

/// Acceleration of the implicit iteration.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum AccelerationKind {
    Constant,
    Aitken,
    IqnIls,
    IqnImvj,
}

/// What to do when the implicit iteration reaches `max_iterations`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum OnMaxIterations {
    /// Stop the run with an error (exit code 4), keeping the last accepted window.
    Fail,
    /// Accept the window with its iterate of smallest residual, log a
    /// warning and count it in `summary.json`.
    Accept,
}

/// How interface data goes between the fluid's points and the structure's
/// nodes.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum MappingKind {
    /// Shape functions where both sides allow them (the fluid's points
    /// sample a wall surface and the structure sends its elements), KFBI
    /// otherwise.
    #[default]
    Auto,
    /// Kernel-function-based interpolation (eqs. 17–18, `kfbi.rs`).
    Kfbi,
    /// The structure's element shape functions (`shape.rs`).
    ShapeFunctions,
}

/// `[coupling]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingConfig {
    /// `explicit` or `implicit`. Default `implicit`.
    #[serde(default = "d_scheme")]
    pub scheme: SchemeKind,
    /// `constant`, `aitken`, `iqn-ils` or `iqn-imvj`. Default `iqn-ils`.
    #[serde(default = "d_acc")]
    pub acceleration: AccelerationKind,
    /// Coupling window, s. Default: the fluid's time step.
    #[serde(default)]
    pub dt: Option<f64>,
    /// Windows are whole multiples of this, s (rounded down, at least one;
    /// only the window that ends at an output time can be shorter, when
    /// less than one is left). Default: the structure's time step in a
    /// coupled run (so the structure never refactorizes), none in a
    /// fluid-only run. With a structure it must be a whole number of the
    /// structure's steps. A fluid step shorter than it is sub-stepped
    /// inside the window. A rigid scene that sets its elastic twin's plate
    /// step gets that run's windows, so the two flows are the same until
    /// the water reaches the wall. Ignored with `dt`.
    #[serde(default)]
    pub window_step: Option<f64>,
    /// Constant relaxation factor, or the first factor of Aitken / IQN-ILS. Default 0.5.
    #[serde(default = "d_relax")]
    pub relaxation: f64,
    /// Relative residual |x̃ − x| / |x̃| (over |x| when x̃ = 0) of the
    /// interface state x = [d; v·Δt] for convergence. Default 1e-4.
    #[serde(default = "d_tol")]
    pub tolerance: f64,
    /// Absolute residual (m) below which a window is converged whatever the
    /// relative one (a dry or resting wall). Default 1e-12.
    #[serde(default = "d_abs")]
    pub abs_tolerance: f64,
    /// Iterations at least per window. Default 1.
    #[serde(default = "d_min")]
    pub min_iterations: u32,
    /// Iterations at most per window. Default 30.
    #[serde(default = "d_max")]
    pub max_iterations: u32,
    /// `fail` (default) or `accept`.
    #[serde(default = "d_onmax")]
    pub on_max_iterations: OnMaxIterations,
    /// IQN-ILS: how many past windows' columns to reuse. Default 8.
    #[serde(default = "d_reuse")]
    pub reuse: usize,
    /// IQN-ILS QR filter threshold: a secant column whose part orthogonal to
    /// the newer ones is below this fraction of its norm is dropped. Default
    /// 1e-2 (1e-8 let nearly dependent reused columns blow the iteration up
    /// on hydrostatic-2d-elastic-wall.toml).
    #[serde(default = "d_filter")]
    pub filter: f64,
    /// KFBI interpolation radius, m. Default 1.5 × the larger of the structure
    /// node spacing and the particle spacing.
    #[serde(default)]
    pub radius: Option<f64>,
    /// KFBI samples per side of each particle's patch (1 = the paper's
    /// point-wise KFBI), and the shape functions' samples per side of each
    /// surface patch. Default 3.
    #[serde(default = "d_sub")]
    pub subsamples: usize,
    /// `"auto"` (default), `"kfbi"` or `"shape_functions"`.
    #[serde(default)]
    pub mapping: MappingKind,
    /// Skip the structure solve and the exchange while the wall is dry and
    /// the structure at rest (exact: the skipped solve would return zeros).
    /// Default true.
    #[serde(default = "d_true")]
    pub skip_dry: bool,
    /// Implicit scheme: ask a fluid that offers it (capability `defer`) to
    /// leave each pass's velocity and position correction until the window
    /// is accepted (`commit`), so discarded iterates skip it. Exact: the
    /// pressures and the accepted state are bit for bit the same. Default
    /// true.
    #[serde(default = "d_true")]
    pub defer_fluid: bool,
    /// Rebuild the KFBI matrix at the start of every window on the deformed
    /// interface instead of once on the reference geometry (only to measure
    /// what building it once saves). Default false.
    #[serde(default)]
    pub rebuild_mapping: bool,
    /// Restart checkpoints: at the first output time after every N windows
    /// the coupler and both nodes save their states into `OUT/checkpoint/`,
    /// for `coupler run --resume OUT`. 0 = never. Default 0.
    #[serde(default)]
    pub checkpoint_interval: u64,
    /// Time limit for one `advance` call over the bus, s. Default 600.
    #[serde(default = "d_timeout")]
    pub advance_timeout: f64,
    /// Time limit for every other call over the bus (`write_checkpoint`,
    /// `read_checkpoint`, `snapshot`, `save_state`, `load_state`,
    /// `finalize`), s; `configure` gets the larger of this and 300 s.
    /// A node that does not answer in time is declared hung. Default 120.
    #[serde(default = "d_request_timeout")]
    pub request_timeout: f64,
    /// Re-attach: when a node is lost (its liveliness token dropped: killed,
    /// or the router connection gone), wait up to this many seconds for a
    /// node of the same role on the same run id to come back, then roll the
    /// coupler and both nodes back to the last restart checkpoint
    /// (`checkpoint_interval`) and go on. Nodes the coupler started itself
    /// are restarted by it. 0 = off (the run stops with an error). Default 0.
    #[serde(default)]
    pub reattach_timeout: f64,
}

fn d_scheme() -> SchemeKind {
    SchemeKind::Implicit
}
fn d_acc() -> AccelerationKind {
    AccelerationKind::IqnIls
}
fn d_relax() -> f64 {
    0.5
}
fn d_tol() -> f64 {
    1e-4
}
fn d_abs() -> f64 {
    1e-12
}
fn d_min() -> u32 {
    1
}
fn d_max() -> u32 {
    30
}
fn d_onmax() -> OnMaxIterations {
    OnMaxIterations::Fail
}
fn d_reuse() -> usize {
    8
}
fn d_filter() -> f64 {
    1e-2
}
fn d_sub() -> usize {
    3
}
fn d_true() -> bool {
    true
}
fn d_timeout() -> f64 {
    600.0
}
fn d_request_timeout() -> f64 {
    120.0
}

impl Default for CouplingConfig {
    fn default() -> Self {
        Self {
            scheme: d_scheme(),
            acceleration: d_acc(),
            dt: None,
            window_step: None,
            relaxation: d_relax(),
            tolerance: d_tol(),
            abs_tolerance: d_abs(),
            min_iterations: d_min(),
            max_iterations: d_max(),
            on_max_iterations: d_onmax(),
            reuse: d_reuse(),
            filter: d_filter(),
            radius: None,
            subsamples: d_sub(),
            mapping: MappingKind::Auto,
            skip_dry: true,
            defer_fluid: true,
            rebuild_mapping: false,
            checkpoint_interval: 0,
            advance_timeout: d_timeout(),
            request_timeout: d_request_timeout(),
            reattach_timeout: 0.0,
        }
    }
}

impl CouplingConfig {
    pub fn validate(&self, doc: &SceneDoc) -> Result<(), SceneError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if let Some(dt) = self.dt {
            if !pos(dt) {
                return Err(doc.invalid("coupling.dt", "must be a positive number of seconds"));
            }
        }
        if let Some(ws) = self.window_step {
            if !pos(ws) {
                return Err(doc.invalid(
                    "coupling.window_step",
                    "must be a positive number of seconds",
                ));
            }
        }
        if !(self.relaxation.is_finite() && self.relaxation > 0.0 && self.relaxation <= 1.0) {
            return Err(doc.invalid("coupling.relaxation", "must be in (0, 1]"));
        }
        if !pos(self.tolerance) {
            return Err(doc.invalid("coupling.tolerance", "must be positive"));
        }
        if !(self.abs_tolerance.is_finite() && self.abs_tolerance >= 0.0) {
            return Err(doc.invalid("coupling.abs_tolerance", "must be non-negative"));
        }
        if self.max_iterations == 0 || self.min_iterations > self.max_iterations {
            return Err(doc.invalid(
                "coupling.max_iterations",
                "must be at least 1 and at least coupling.min_iterations",
            ));
        }
        if !(self.filter.is_finite() && self.filter >= 0.0 && self.filter < 1.0) {
            return Err(doc.invalid("coupling.filter", "must be in [0, 1)"));
        }
        if let Some(r) = self.radius {
            if !pos(r) {
                return Err(doc.invalid("coupling.radius", "must be positive (m)"));
            }
        }
        if self.subsamples == 0 || self.subsamples > 16 {
            return Err(doc.invalid("coupling.subsamples", "must be between 1 and 16"));
        }
        if !pos(self.advance_timeout) {
            return Err(doc.invalid("coupling.advance_timeout", "must be positive (s)"));
        }
        if !pos(self.request_timeout) {
            return Err(doc.invalid("coupling.request_timeout", "must be positive (s)"));
        }
        if !(self.reattach_timeout.is_finite() && self.reattach_timeout >= 0.0) {
            return Err(doc.invalid(
                "coupling.reattach_timeout",
                "must be a non-negative number of seconds (0 = off)",
            ));
        }
        if self.reattach_timeout > 0.0 && self.checkpoint_interval == 0 {
            return Err(doc.invalid(
                "coupling.reattach_timeout",
                "re-attaching restores the last checkpoint: set coupling.checkpoint_interval too",
            ));
        }
        Ok(())
    }

    /// The acceleration method (explicit schemes use none).
    pub fn method(&self) -> Method {
        match self.acceleration {
            AccelerationKind::Constant => Method::Constant {
                omega: self.relaxation,
            },
            AccelerationKind::Aitken => Method::Aitken {
                omega0: self.relaxation,
            },
            AccelerationKind::IqnIls => Method::IqnIls {
                omega0: self.relaxation,
                reuse: self.reuse,
                filter: self.filter,
            },
            AccelerationKind::IqnImvj => Method::IqnImvj {
                omega0: self.relaxation,
                filter: self.filter,
            },
        }
    }

    /// A short name for `summary.json` (`explicit`, `implicit/iqn-ils`, …).
    pub fn scheme_name(&self) -> String {
        match self.scheme {
            SchemeKind::Explicit => "explicit".into(),
            SchemeKind::Implicit => format!(
                "implicit/{}",
                match self.acceleration {
                    AccelerationKind::Constant => "constant",
                    AccelerationKind::Aitken => "aitken",
                    AccelerationKind::IqnIls => "iqn-ils",
                    AccelerationKind::IqnImvj => "iqn-imvj",
                }
            ),
        }
    }
}

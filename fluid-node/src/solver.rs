//! The fluid solver: parameters, state, scratch and probes, and its
//! calls: one step ([`Fluid::step`], whose stages are [`crate::step`]), a
//! step left pending after its pressures, and advancing to a time in
//! sub-steps of the allowed size.
//!
//! [`FluidState`] holds everything that evolves; [`Fluid`] adds parameters
//! and scratch. A checkpoint is a copy of the state; a restart from it
//! reproduces the run bit for bit (no order-dependent parallel float sums).

use crate::config::FluidSection;
use crate::geometry::{generate, Kind, NONE};
use crate::params::Params;
use crate::probes::{FluidProbe, ProbeSet};
use crate::sensors::{SensorSet, SensorSpec};
pub use crate::state::{FluidState, PatchFields, StepStats};
use crate::step::walls::{spilled, FaceMap};
use crate::step::{ensure_index, Scratch, Step};
use crate::vec3::dot3;
use crate::FluidError;
use rayon::prelude::*;
use std::time::Instant;

/// The MPS solver: parameters, state, scratch, probes.
pub struct Fluid {
    pub params: Params,
    pub(crate) state: FluidState,
    pub(crate) scratch: Scratch,
    pub(crate) probes: ProbeSet,
    pub(crate) face_map: FaceMap,
    pub(crate) sensors: SensorSet,
}

impl Fluid {
    /// Build from a validated `[fluid]` section and the scene's fluid probes.
    pub fn new(f: &FluidSection, probes: Vec<FluidProbe>) -> Result<Self, FluidError> {
        let dim = f.dim();
        if dim != 2 && dim != 3 {
            return Err(FluidError::config("fluid.dimension", "must be 2 or 3"));
        }
        let gen = generate(f);
        let params = Params::new(f, &gen);
        let probes = ProbeSet::new(probes, &gen, &params)?;
        let face_map = FaceMap::new(&params, &gen.pos, &gen.kind, &gen.patch);
        let n_filters = probes.columns().len();
        let state = FluidState::at_rest(
            gen.pos,
            gen.kind,
            (gen.parent, gen.patch),
            gen.n_interface,
            n_filters,
        );
        Ok(Self {
            params,
            state,
            scratch: Scratch::default(),
            probes,
            face_map,
            sensors: SensorSet::default(),
        })
    }

    /// Add the scene's `sensor` and `force` probes, sampled every
    /// `interval` s (`run.sensor_interval`) from the current state on.
    pub fn with_sensors(mut self, specs: &[SensorSpec], interval: f64) -> Self {
        self.sensors = SensorSet::new(specs, &self.params, interval);
        self.sensors.start(&mut self.state);
        self
    }

    /// The columns of the sensor rows (`sensors.csv` after `t`).
    pub fn sensor_columns(&self) -> &[String] {
        self.sensors.columns()
    }

    /// The sensor rows sampled since the last call, flattened (`t, values…`).
    pub fn take_sensor_rows(&mut self) -> Vec<f64> {
        std::mem::take(&mut self.scratch.sensor_rows)
    }

    pub fn state(&self) -> &FluidState {
        &self.state
    }

    /// Replace the state (a checkpoint or a loaded restart file).
    pub fn set_state(&mut self, s: FluidState) -> Result<(), FluidError> {
        let n = self.state.pos.len();
        let ok = s.pos.len() == n
            && s.vel.len() == n
            && s.pressure.len() == n
            && s.kind.len() == n
            && s.id.len() == n
            && s.parent.len() == n
            && s.patch.len() == n
            && s.rest.len() == n
            && s.patch_disp.len() == self.params.n_interface
            && s.patch_vel.len() == self.params.n_interface
            && s.filters.len() == self.state.filters.len()
            && s.sensor_last.len() == self.state.sensor_last.len()
            && s.sensor_prev.len() == self.state.sensor_prev.len()
            && s.sensor_impulse.len() == self.state.sensor_impulse.len()
            && s.id.iter().all(|&i| (i as usize) < n);
        if !ok {
            return Err(FluidError::State(
                "the state does not match this scene (particle or probe counts differ)".into(),
            ));
        }
        self.state = s;
        self.scratch.valid = false;
        // A pending step, and the sensor rows not yet taken, belonged to
        // the state replaced.
        self.scratch.pending = None;
        self.scratch.sensor_rows.clear();
        Ok(())
    }

    /// The steps from the current state on may be repeated (a coupling
    /// iteration will put this state back): keep the first step's neighbour
    /// lists and every step's PPE solution from here on, and drop the
    /// warm starts of older steps. Called by the participant's
    /// `write_checkpoint` and `read_checkpoint`; a run that never calls it
    /// pays nothing for the caches.
    pub fn expect_repeat(&mut self) {
        self.scratch.reuse.expect_repeat(self.state.step);
    }

    /// Drop the warm starts kept for repeated steps. Called when a state
    /// comes from a restart file: the run it resumes had none at that
    /// point, and a restart must reproduce it bit for bit.
    pub fn forget_warm_starts(&mut self) {
        self.scratch.reuse.forget_warm_starts();
    }

    /// Largest distance of a fluid particle from its initial position, m.
    pub fn max_fluid_displacement(&self) -> f64 {
        let s = &self.state;
        (0..s.pos.len())
            .into_par_iter()
            .filter(|&i| s.kind[i] == Kind::Fluid)
            .map(|i| {
                let d = s.displacement(i);
                dot3(&d, &d).sqrt()
            })
            .reduce(|| 0.0, f64::max)
    }

    pub fn count(&self, kind: Kind) -> usize {
        self.state.kind.iter().filter(|&&k| k == kind).count()
    }

    pub fn len(&self) -> usize {
        self.state.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.state.pos.is_empty()
    }

    /// Names of the probe columns (raw, then `_filtered` where requested).
    pub fn probe_columns(&self) -> Vec<String> {
        self.probes.columns()
    }

    /// Probe values at the current state, in the order of [`Self::probe_columns`].
    pub fn probe_values(&mut self) -> Vec<f64> {
        ensure_index(&self.state, &mut self.scratch);
        self.probes
            .values(&self.state, &self.params, &self.scratch.index_of)
    }

    /// The largest step allowed now: `dt`, or min(dt, C l0 / max|u|).
    pub fn dt_allowed(&self) -> f64 {
        match self.params.courant {
            None => self.params.dt_max,
            Some(c) => {
                let s = &self.state;
                let umax2 = s
                    .vel
                    .par_iter()
                    .zip(s.kind.par_iter())
                    .zip(s.pos.par_iter())
                    .map(|((v, k), x)| {
                        if *k == Kind::Fluid && !spilled(x, &self.params) {
                            dot3(v, v)
                        } else {
                            0.0
                        }
                    })
                    .reduce(|| 0.0, f64::max);
                let umax = umax2.sqrt();
                if umax > 0.0 {
                    (c * self.params.l0 / umax).min(self.params.dt_max)
                } else {
                    self.params.dt_max
                }
            }
        }
    }

    /// Interface points at the current state, by interface index: the
    /// patch wall particles, or with polygon walls the patches' centres on
    /// the face at their displacement.
    pub fn interface_points(&mut self) -> Vec<[f64; 3]> {
        let s = &self.state;
        if self.params.polygons.is_some() {
            return self.params.patch_points(&s.patch_disp);
        }
        let mut out = vec![[0.0; 3]; self.params.n_interface];
        for i in 0..s.pos.len() {
            if s.kind[i] == Kind::Wall && s.patch[i] != NONE {
                out[s.patch[i] as usize] = s.pos[i];
            }
        }
        out
    }

    /// Pressure of each interface particle, Pa: at the end of the pending
    /// step if there is one (the same values its completion will keep).
    /// With polygon walls, each patch's pressure of the last step (0 before
    /// one).
    pub fn interface_pressure(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.params.n_interface];
        if self.params.polygons.is_some() {
            if self.scratch.face_pressure.len() == out.len() {
                out.copy_from_slice(&self.scratch.face_pressure);
            }
            return out;
        }
        let s = &self.state;
        let pres = if self.scratch.pending.is_some() {
            &self.scratch.p_new
        } else {
            &s.pressure
        };
        for i in 0..s.pos.len() {
            if s.kind[i] == Kind::Wall && s.patch[i] != NONE {
                out[s.patch[i] as usize] = pres[i];
            }
        }
        out
    }

    /// The parts a step works on.
    fn parts(&mut self) -> Step<'_> {
        Step {
            p: &self.params,
            state: &mut self.state,
            sc: &mut self.scratch,
            face_map: &self.face_map,
            probes: &self.probes,
            sensors: &self.sensors,
        }
    }

    /// One time step of size `dt`. `patch_end`: displacement and velocity of
    /// each interface point at t + dt (None: the patch keeps its state).
    pub fn step(
        &mut self,
        dt: f64,
        patch_end: Option<PatchFields<'_>>,
    ) -> Result<StepStats, FluidError> {
        self.finish_pending()?;
        self.move_face(patch_end)?;
        let mut st = self.parts().stages(dt, patch_end, false)?;
        st.time_correct += self.finish_pending()?;
        Ok(st)
    }

    /// Put a flexible polygon wall where the step's patch fields (or the
    /// state's, without any) have it.
    fn move_face(&mut self, patch_end: Option<PatchFields<'_>>) -> Result<(), FluidError> {
        let Some(w) = self.params.polygons.as_mut().filter(|w| w.is_flexible()) else {
            return Ok(());
        };
        let (d, v) = patch_end.unwrap_or((&self.state.patch_disp, &self.state.patch_vel));
        w.move_face(d, v).map_err(FluidError::State)
    }

    /// [`Fluid::step`] left pending after its pressures (see
    /// [`Fluid::advance_to_pending`]).
    pub fn step_pending(
        &mut self,
        dt: f64,
        patch_end: Option<PatchFields<'_>>,
    ) -> Result<StepStats, FluidError> {
        self.finish_pending()?;
        self.move_face(patch_end)?;
        self.parts().stages(dt, patch_end, false)
    }

    /// Drop a pending step and put back `ck`, the state it started from,
    /// without copying the state: a pending step that did not reorder the
    /// particles has written nothing of the state but the wall patch's
    /// displacement and velocity (the rest waits for the correction), so
    /// only those are copied back, and the solver's index of the state
    /// stays valid. Returns false, having changed nothing, unless a step
    /// is pending from `ck`'s step and time (the caller then uses
    /// [`Fluid::set_state`]). `ck` must be a copy of this state taken
    /// before the pending step (the participant's checkpoint).
    pub fn drop_pending_to(&mut self, ck: &FluidState) -> bool {
        let s = &self.state;
        let from_ck = matches!(self.scratch.pending, Some(pd) if !pd.reordered)
            && s.step == ck.step
            && s.t.to_bits() == ck.t.to_bits()
            && s.patch_disp.len() == ck.patch_disp.len()
            && s.patch_vel.len() == ck.patch_vel.len();
        if !from_ck {
            return false;
        }
        self.scratch.pending = None;
        self.state.patch_disp.copy_from_slice(&ck.patch_disp);
        self.state.patch_vel.copy_from_slice(&ck.patch_vel);
        true
    }

    /// Is a step pending ([`Fluid::advance_to_pending`])?
    pub fn has_pending(&self) -> bool {
        self.scratch.pending.is_some()
    }

    /// Complete a pending step (eq. 2's velocity and position correction,
    /// the collision safeguard, the wall planes, the NaN and wall checks):
    /// the state is then exactly what [`Fluid::advance_to`] would have left.
    /// Returns the seconds it took (0 with nothing pending). On an error the
    /// state stays at the step before, as with [`Fluid::step`].
    pub fn finish_pending(&mut self) -> Result<f64, FluidError> {
        match self.scratch.pending.take() {
            Some(pd) => {
                let t0 = Instant::now();
                self.parts().correct(pd)?;
                Ok(t0.elapsed().as_secs_f64())
            }
            None => Ok(0.0),
        }
    }

    /// Benchmark entry (not API): [`Self::step`] up to and including the PPE
    /// assembly (neighbour search, V*, r*, free surface and source term,
    /// matrix and right-hand side), without the solve; the state is not
    /// advanced (it may be reordered by cell, as at a step). The stats carry
    /// the stage times (`time_explicit`: V*, r*, free surface and source;
    /// `time_assemble`: matrix and right-hand side) and the PPE row count.
    #[doc(hidden)]
    pub fn bench_assemble_ppe(&mut self, dt: f64) -> Result<StepStats, FluidError> {
        self.finish_pending()?;
        self.parts().stages(dt, None, true)
    }

    /// Advance to `t_end` with sub-steps of at most [`Self::dt_allowed`];
    /// the patch moves linearly from its current state to (`disp`, `vel`)
    /// at `t_end`. Returns the number of steps and the summed statistics.
    pub fn advance_to(
        &mut self,
        t_end: f64,
        patch_end: Option<PatchFields<'_>>,
        on_step: impl FnMut(&StepStats),
    ) -> Result<u32, FluidError> {
        self.advance_inner(t_end, patch_end, u32::MAX, false, on_step)
    }

    /// [`Fluid::advance_to`] with the last step left pending: solved up to
    /// its pressures, so [`Fluid::interface_pressure`] gives the values at
    /// `t_end`, but not yet corrected (velocities and positions). A coupling
    /// iterate that is discarded (the state put back by
    /// [`Fluid::set_state`], which drops the pending step) never pays for
    /// the correction; [`Fluid::finish_pending`], or the next step,
    /// completes it, bit for bit as [`Fluid::advance_to`] would have. Until
    /// then [`Fluid::state`], the probes and [`Fluid::dt_allowed`] are those
    /// of the state before the pending step.
    pub fn advance_to_pending(
        &mut self,
        t_end: f64,
        patch_end: Option<PatchFields<'_>>,
        on_step: impl FnMut(&StepStats),
    ) -> Result<u32, FluidError> {
        self.advance_inner(t_end, patch_end, u32::MAX, true, on_step)
    }

    /// The first `max_steps` steps of [`Fluid::advance_to`]`(t_end)`, bit
    /// for bit (`fluid-node run` with a probe row after every step): the
    /// allowed step, or what is left to `t_end` if that is about as long,
    /// or half of what is left if the allowed step is over half of it (no
    /// sliver step at the end).
    pub fn advance_steps(
        &mut self,
        t_end: f64,
        patch_end: Option<PatchFields<'_>>,
        max_steps: u32,
        on_step: impl FnMut(&StepStats),
    ) -> Result<u32, FluidError> {
        self.advance_inner(t_end, patch_end, max_steps, false, on_step)
    }

    fn advance_inner(
        &mut self,
        t_end: f64,
        patch_end: Option<PatchFields<'_>>,
        max_steps: u32,
        defer_last: bool,
        mut on_step: impl FnMut(&StepStats),
    ) -> Result<u32, FluidError> {
        self.finish_pending()?;
        let t_start = self.state.t;
        let (d0, v0) = (self.state.patch_disp.clone(), self.state.patch_vel.clone());
        let mut steps = 0;
        // A last step up to 1e-6 longer than the allowed one takes what is
        // left: t, summed step by step, drifts by about 1e-12 s over
        // thousands of steps, and a tolerance below that ended long calls
        // in two half steps (a pressure jump there: γρ/Δt² is four times
        // stronger at half the step).
        let eps = 1e-6 * self.params.dt_max;
        let mut dbuf = d0.clone();
        let mut vbuf = v0.clone();
        while t_end - self.state.t > eps && steps < max_steps {
            let remaining = t_end - self.state.t;
            let mut dt = self.dt_allowed();
            if dt >= remaining - eps {
                dt = remaining;
            } else if dt > 0.5 * remaining {
                dt = 0.5 * remaining;
            }
            let last = dt == remaining;
            let pe = match patch_end {
                Some((d1, v1)) => {
                    if d1.len() != d0.len() || v1.len() != v0.len() {
                        return Err(FluidError::State(format!(
                            "patch fields have {} / {} points, the interface has {}",
                            d1.len(),
                            v1.len(),
                            d0.len()
                        )));
                    }
                    let s = if last {
                        1.0
                    } else {
                        (self.state.t + dt - t_start) / (t_end - t_start)
                    };
                    for k in 0..d0.len() {
                        for a in 0..3 {
                            dbuf[k][a] = d0[k][a] + s * (d1[k][a] - d0[k][a]);
                            vbuf[k][a] = v0[k][a] + s * (v1[k][a] - v0[k][a]);
                        }
                    }
                    Some((dbuf.as_slice(), vbuf.as_slice()))
                }
                None => None,
            };
            if last && defer_last {
                let st = self.step_pending(dt, pe)?;
                if let Some(pd) = self.scratch.pending.as_mut() {
                    pd.t_end = Some(t_end);
                }
                on_step(&st);
                return Ok(steps + 1);
            }
            let st = self.step(dt, pe)?;
            if last {
                self.state.t = t_end;
            }
            on_step(&st);
            steps += 1;
        }
        Ok(steps)
    }
}

//! The checks that close a step: a non-finite position or velocity, or a
//! fluid particle through a wall, stops the run with an error that names
//! the step, the time, the particle and the face. Pressures are checked
//! where the PPE gives them ([`super::pressure_poisson`]).

use super::walls::{escaped_face, inside_tank};
use crate::geometry::Kind;
use crate::params::Params;
use crate::state::FluidState;
use crate::FluidError;
use rayon::prelude::*;

/// Check the corrected positions `pos` and velocities `vel` of the step
/// from `s` that ends at `step`, `t`. A particle counts as through a wall
/// when it is past the outer face of the wall layer (wall particle centres
/// are l0/2 outside the inner box, the layer ends at l0) and was inside the
/// tank before the step: one already out (over the rim of the open tank) is
/// spilled water. The flexible face's outward displacement is allowed.
pub(crate) fn check(
    p: &Params,
    s: &FluidState,
    (pos, vel): (&[[f64; 3]], &[[f64; 3]]),
    step: u64,
    t: f64,
) -> Result<(), FluidError> {
    let up = p.dim - 1;
    let half = p.l0;
    let out_disp = outward_displacement(p, s);
    let bad = (0..s.pos.len()).into_par_iter().find_first(|&i| {
        if s.kind[i] != Kind::Fluid {
            return false;
        }
        let x = pos[i];
        let v = vel[i];
        if !x.iter().chain(v.iter()).all(|c| c.is_finite()) {
            return true;
        }
        escaped_face(&x, p, out_disp, half, up).is_some()
            && inside_tank(&s.pos[i], p, out_disp, half, up)
    });
    let Some(i) = bad else {
        return Ok(());
    };
    let (x, particle) = (pos[i], s.id[i]);
    let non_finite = |what| FluidError::NonFinite {
        step,
        t,
        particle,
        what,
    };
    if !x.iter().all(|c| c.is_finite()) {
        return Err(non_finite("position"));
    }
    if !vel[i].iter().all(|c| c.is_finite()) {
        return Err(non_finite("velocity"));
    }
    match escaped_face(&x, p, out_disp, half, up) {
        Some(face) => Err(FluidError::Escaped {
            step,
            t,
            particle,
            face,
            position: x,
        }),
        None => Ok(()),
    }
}

/// The flexible face's largest outward displacement, m (0 without one).
fn outward_displacement(p: &Params, s: &FluidState) -> f64 {
    let mut out_disp = 0.0f64;
    if let Some(fc) = p.face {
        let (a, max) = fc.axis_side();
        let parts = &p.interface_parts;
        for (k, d) in s.patch_disp.iter().enumerate() {
            // The face's structure only (a body beside it is structure 1, …).
            if parts.get(k).is_none_or(|&part| part == 0) {
                out_disp = out_disp.max(if max { d[a] } else { -d[a] });
            }
        }
    }
    out_disp
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::NONE;
    use crate::step::testing::params;

    /// A fluid particle past the outer face of the x_min wall layer that
    /// was inside before stops the step naming the face; a NaN names the
    /// particle and the field; one that was already outside is spilled.
    #[test]
    fn a_particle_through_a_wall_or_a_nan_stops_the_step() {
        let p = params(2, 0.01);
        let inside = [0.05, 0.05, 0.0];
        let s = FluidState::at_rest(
            vec![inside; 2],
            vec![Kind::Fluid; 2],
            (vec![0, 1], vec![NONE; 2]),
            0,
            0,
        );
        let through = [p.lo[0] - 1.5 * p.l0, 0.05, 0.0];
        let vel = vec![[0.0; 3]; 2];
        match check(&p, &s, (&[inside, through], &vel), 7, 0.1) {
            Err(FluidError::Escaped {
                step,
                particle,
                face,
                ..
            }) => {
                assert_eq!((step, particle, face), (7, 1, "x_min"))
            }
            other => panic!("expected an escape, got {other:?}"),
        }
        let nan = vec![[0.0; 3], [f64::NAN, 0.0, 0.0]];
        match check(&p, &s, (&[inside, inside], &nan), 7, 0.1) {
            Err(FluidError::NonFinite { particle, what, .. }) => {
                assert_eq!((particle, what), (1, "velocity"))
            }
            other => panic!("expected a NaN, got {other:?}"),
        }
        let out = FluidState::at_rest(
            vec![inside, through],
            vec![Kind::Fluid; 2],
            (vec![0, 1], vec![NONE; 2]),
            0,
            0,
        );
        assert!(check(&p, &out, (&[inside, through], &vel), 7, 0.1).is_ok());
        assert!(check(&p, &s, (&[inside, inside], &vel), 7, 0.1).is_ok());
    }
}

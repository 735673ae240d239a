//! What a reader checks in a decoded body beyond its types (PROTOCOL.md
//! section 5): the fields exchanged in `advance` against the interface mesh
//! (components per point, `components × n_points` values, every value
//! finite), and the interface mesh of `configure` (three lists of one
//! length, finite, a time step that is positive or `inf`).
//!
//! The coupler's `RemoteParticipant` (`proto::bus`, feature `bus`) runs
//! these on every `configure`, `advance` and `commit` reply. A wrongly
//! shaped field is an [`ErrorKind::Protocol`](crate::ErrorKind::Protocol)
//! error, a NaN or an infinity an
//! [`ErrorKind::Numerical`](crate::ErrorKind::Numerical) one; each message
//! names the field by its path and name (``AdvanceReply.fields[0].values[7]
//! (`displacement`, point 2, component 1) is NaN``). Fields a participant
//! adds of its own are not checked.

use crate::{Advance, AdvanceReply, ConfigureReply, Field, ParticipantError, Role};

/// The fields a participant of `role` returns from `advance`: name and
/// values per point.
pub fn outputs(role: Role) -> &'static [(&'static str, u32)] {
    match role {
        Role::Fluid => &[("pressure", 1)],
        Role::Structure => &[
            ("displacement", 3),
            ("velocity", 3),
            ("rotation", 3),
            ("angular_velocity", 3),
        ],
    }
}

/// The fields a participant of `role` reads in `advance`: name and values
/// per point.
pub fn inputs(role: Role) -> &'static [(&'static str, u32)] {
    match role {
        Role::Fluid => &[("displacement", 3), ("velocity", 3)],
        Role::Structure => &[("force", 3)],
    }
}

/// How a non-finite value reads in a message.
fn non_finite(v: f64) -> &'static str {
    if v.is_nan() {
        "NaN"
    } else if v > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

/// Check the fields of `fields` that `expected` names (name, values per
/// point): their components, their length `components × n_points` (when
/// the mesh is known) and that every value is finite. `what` is the path
/// of the list in messages, e.g. `AdvanceReply.fields`. A missing field is
/// not an error here (a deferred pass or `commit` leaves fields out; the
/// caller asks for the ones it needs).
pub fn fields(
    what: &str,
    fields: &[Field],
    expected: &[(&str, u32)],
    n_points: Option<usize>,
) -> Result<(), ParticipantError> {
    for (i, f) in fields.iter().enumerate() {
        let Some(&(name, components)) = expected.iter().find(|(n, _)| *n == f.name) else {
            continue;
        };
        if f.components != components {
            return Err(ParticipantError::protocol(format!(
                "{what}[{i}].components (`{name}`) is {}, expected {components} per point",
                f.components
            )));
        }
        if let Some(n) = n_points {
            let want = components as usize * n;
            if f.values.len() != want {
                return Err(ParticipantError::protocol(format!(
                    "{what}[{i}].values (`{name}`) has {} values, expected {want} \
                     ({components} per point × {n} interface points)",
                    f.values.len()
                )));
            }
        }
        if let Some(k) = f.values.iter().position(|v| !v.is_finite()) {
            let bad = f.values.iter().filter(|v| !v.is_finite()).count();
            let c = components.max(1) as usize;
            return Err(ParticipantError::numerical(format!(
                "{what}[{i}].values[{k}] (`{name}`, point {}, component {}) is {} \
                 ({bad} of {} values not finite)",
                k / c,
                k % c,
                non_finite(f.values[k]),
                f.values.len()
            )));
        }
    }
    Ok(())
}

/// Check an `advance` (or `commit`) reply of a `role` participant whose
/// interface has `n_points` points (None: not configured yet, lengths are
/// not checked).
pub fn advance_reply(
    role: Role,
    reply: &AdvanceReply,
    n_points: Option<usize>,
) -> Result<(), ParticipantError> {
    fields(
        "AdvanceReply.fields",
        &reply.fields,
        outputs(role),
        n_points,
    )
}

/// Check an `advance` request to a `role` participant whose interface has
/// `n_points` points.
pub fn advance_request(
    role: Role,
    req: &Advance,
    n_points: Option<usize>,
) -> Result<(), ParticipantError> {
    fields("Advance.fields", &req.fields, inputs(role), n_points)
}

/// Check a `configure` reply: `normals` and `areas` as long as `points`,
/// every coordinate, normal and area finite, `dt_max` positive (or `inf`).
pub fn configure_reply(reply: &ConfigureReply) -> Result<(), ParticipantError> {
    let m = &reply.mesh;
    let n = m.points.len();
    if m.normals.len() != n || m.areas.len() != n {
        return Err(ParticipantError::protocol(format!(
            "ConfigureReply.mesh.points, ConfigureReply.mesh.normals and \
             ConfigureReply.mesh.areas have {n}, {} and {} entries: one each per interface point",
            m.normals.len(),
            m.areas.len()
        )));
    }
    for (name, list) in [("points", &m.points), ("normals", &m.normals)] {
        for (i, p) in list.iter().enumerate() {
            if let Some(c) = p.iter().position(|v| !v.is_finite()) {
                return Err(ParticipantError::numerical(format!(
                    "ConfigureReply.mesh.{name}[{i}][{c}] is {}",
                    non_finite(p[c])
                )));
            }
        }
    }
    if let Some(i) = m.areas.iter().position(|v| !v.is_finite()) {
        return Err(ParticipantError::numerical(format!(
            "ConfigureReply.mesh.areas[{i}] is {}",
            non_finite(m.areas[i])
        )));
    }
    elements(m)?;
    if reply.dt_max.is_nan() {
        return Err(ParticipantError::numerical(
            "ConfigureReply.dt_max is NaN, expected a positive step in s (or inf)",
        ));
    }
    if reply.dt_max <= 0.0 {
        return Err(ParticipantError::protocol(format!(
            "ConfigureReply.dt_max is {}, expected a positive step in s (or inf)",
            reply.dt_max
        )));
    }
    Ok(())
}

/// Each element of the mesh has 2 or 4 distinct nodes, all of the mesh.
fn elements(m: &crate::InterfaceMesh) -> Result<(), ParticipantError> {
    let n = m.points.len();
    for (e, nodes) in m.elements.iter().enumerate() {
        if nodes.len() != 2 && nodes.len() != 4 {
            return Err(ParticipantError::protocol(format!(
                "ConfigureReply.mesh.elements[{e}] has {} nodes: an element is a segment \
                 (2 nodes) or a quadrilateral (4)",
                nodes.len()
            )));
        }
        if let Some(k) = nodes.iter().position(|&i| i as usize >= n) {
            return Err(ParticipantError::protocol(format!(
                "ConfigureReply.mesh.elements[{e}][{k}] is node {}, but the mesh has {n} points",
                nodes[k]
            )));
        }
        if (1..nodes.len()).any(|k| nodes[..k].contains(&nodes[k])) {
            return Err(ParticipantError::protocol(format!(
                "ConfigureReply.mesh.elements[{e}] repeats a node: {nodes:?}"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ErrorKind, InterfaceMesh, PROTOCOL_VERSION};

    fn reply(fields: Vec<Field>) -> AdvanceReply {
        AdvanceReply {
            version: PROTOCOL_VERSION,
            fields,
            dt_next: f64::INFINITY,
            probes: vec![],
            substeps: 1,
            stats: vec![],
            series: vec![],
        }
    }

    #[test]
    fn a_good_reply_passes_and_extra_fields_are_not_checked() {
        let r = reply(vec![
            Field::new("displacement", 3, vec![0.0; 6]),
            Field::new("velocity", 3, vec![1.0; 6]),
            Field::new("own", 5, vec![f64::NAN]),
        ]);
        assert!(advance_reply(Role::Structure, &r, Some(2)).is_ok());
        // `pressure` is not a structure output; the fluid's is absent.
        assert!(advance_reply(Role::Fluid, &r, Some(2)).is_ok());
    }

    #[test]
    fn short_long_and_non_finite_fields_are_named() {
        let short = reply(vec![Field::new("pressure", 1, vec![0.0; 3])]);
        let e = advance_reply(Role::Fluid, &short, Some(4)).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Protocol);
        assert!(
            e.message
                .contains("AdvanceReply.fields[0].values (`pressure`) has 3 values, expected 4"),
            "{}",
            e.message
        );
        let mut v = vec![0.0; 6];
        v[4] = f64::NAN;
        v[5] = f64::NEG_INFINITY;
        let nan = reply(vec![
            Field::new("displacement", 3, vec![0.0; 6]),
            Field::new("velocity", 3, v),
        ]);
        let e = advance_reply(Role::Structure, &nan, Some(2)).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Numerical);
        assert!(
            e.message.contains(
                "AdvanceReply.fields[1].values[4] (`velocity`, point 1, component 1) is NaN \
                 (2 of 6 values not finite)"
            ),
            "{}",
            e.message
        );
        let comp = reply(vec![Field::new("displacement", 1, vec![0.0; 2])]);
        let e = advance_reply(Role::Structure, &comp, Some(2)).unwrap_err();
        assert!(e
            .message
            .contains("fields[0].components (`displacement`) is 1"));
    }

    #[test]
    fn a_bad_mesh_is_named() {
        let good = ConfigureReply {
            version: PROTOCOL_VERSION,
            mesh: InterfaceMesh {
                points: vec![[0.0; 3]; 2],
                normals: vec![[1.0, 0.0, 0.0]; 2],
                areas: vec![0.5; 2],
                parts: Vec::new(),
                ..Default::default()
            },
            probes: vec![],
            dt_max: f64::INFINITY,
            sensors: vec![],
        };
        assert!(configure_reply(&good).is_ok());
        let mut r = good.clone();
        r.mesh.areas.pop();
        let e = configure_reply(&r).unwrap_err();
        assert!(
            e.message.contains("have 2, 2 and 1 entries"),
            "{}",
            e.message
        );
        let mut r = good.clone();
        r.mesh.normals[1][2] = f64::INFINITY;
        let e = configure_reply(&r).unwrap_err();
        assert!(
            e.message.contains("mesh.normals[1][2] is inf"),
            "{}",
            e.message
        );
        let mut r = good.clone();
        r.mesh.elements = vec![vec![0, 1], vec![0, 2]];
        let e = configure_reply(&r).unwrap_err();
        assert!(
            e.message
                .contains("elements[1][1] is node 2, but the mesh has 2 points"),
            "{}",
            e.message
        );
        r.mesh.elements = vec![vec![0, 1, 1]];
        assert!(configure_reply(&r).unwrap_err().message.contains("3 nodes"));
        r.mesh.elements = vec![vec![1, 1]];
        assert!(configure_reply(&r).unwrap_err().message.contains("repeats"));
        let mut r = good;
        r.dt_max = f64::NAN;
        assert!(configure_reply(&r).unwrap_err().message.contains("dt_max"));
    }
}

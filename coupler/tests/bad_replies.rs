//! Replies the coupler cannot use: a `pressure` array one element short,
//! NaN in a `displacement`. Each stops the coupling with an error naming the
//! node and the field (the `coupler` binary exits 3 on these), never a panic.

use coupler::config::{CouplingConfig, SchemeKind};
use coupler::scheme::{Coupling, CouplingError};
use proto::*;

/// What a mock puts wrong in its replies.
#[derive(Clone, Copy, PartialEq)]
enum Fault {
    None,
    ShortPressure,
    NanDisplacement,
}

/// Four interface points of a 1 m square at z = 0.
fn square() -> InterfaceMesh {
    let points = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
    ];
    InterfaceMesh {
        normals: vec![[0.0, 0.0, 1.0]; 4],
        areas: vec![0.25; 4],
        parts: Vec::new(),
        points,
        ..Default::default()
    }
}

struct Mock {
    role: Role,
    fault: Fault,
}

impl Mock {
    fn reply(&self, fields: Vec<Field>) -> AdvanceReply {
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
}

impl Participant for Mock {
    fn hello(&mut self) -> HelloReply {
        HelloReply {
            version: PROTOCOL_VERSION,
            role: self.role,
            name: "mock".into(),
            capabilities: vec![],
        }
    }
    fn configure(&mut self, _: &Configure) -> Result<ConfigureReply, ParticipantError> {
        Ok(ConfigureReply {
            sensors: vec![],
            version: PROTOCOL_VERSION,
            mesh: square(),
            probes: vec![],
            dt_max: 1e-3,
        })
    }
    fn write_checkpoint(&mut self) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn read_checkpoint(&mut self) -> Result<(), ParticipantError> {
        Ok(())
    }
    fn advance(&mut self, _: &Advance) -> Result<AdvanceReply, ParticipantError> {
        if self.role == Role::Fluid {
            let n = if self.fault == Fault::ShortPressure {
                3
            } else {
                4
            };
            return Ok(self.reply(vec![Field::new("pressure", 1, vec![1000.0; n])]));
        }
        let mut d = vec![1e-6; 12];
        if self.fault == Fault::NanDisplacement {
            d[5] = f64::NAN;
        }
        Ok(self.reply(vec![
            Field::new("displacement", 3, d),
            Field::new("velocity", 3, vec![0.0; 12]),
        ]))
    }
    fn snapshot(&mut self) -> Result<Snapshot, ParticipantError> {
        Err(ParticipantError::config("no snapshots"))
    }
    fn save_state(&mut self) -> Result<Vec<u8>, ParticipantError> {
        Err(ParticipantError::config("no state"))
    }
    fn load_state(&mut self, _: &[u8]) -> Result<(), ParticipantError> {
        Err(ParticipantError::config("no state"))
    }
    fn finalize(&mut self) -> Result<FinalizeReply, ParticipantError> {
        Err(ParticipantError::config("no finalize"))
    }
}

fn first_window(fluid: Fault, structure: Fault) -> Result<(), CouplingError> {
    let cfg = CouplingConfig {
        scheme: SchemeKind::Explicit,
        dt: Some(1e-3),
        radius: Some(0.6),
        ..CouplingConfig::default()
    };
    let f = Mock {
        role: Role::Fluid,
        fault: fluid,
    };
    let s = Mock {
        role: Role::Structure,
        fault: structure,
    };
    let mut c = Coupling::new(Some(Box::new(f)), Some(Box::new(s)), "", 1, cfg)?;
    for _ in 0..3 {
        c.step(1e-3)?;
    }
    Ok(())
}

#[test]
fn sound_replies_couple() {
    first_window(Fault::None, Fault::None).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_pressure_array_one_short_names_the_fluid_and_the_field() {
    let e = first_window(Fault::ShortPressure, Fault::None).err();
    let Some(e @ CouplingError::Reply { role: "fluid", .. }) = e else {
        panic!("expected a fluid reply error, got {e:?}");
    };
    let shown = e.to_string();
    assert!(shown.contains("`pressure` has 3 values for 4"), "{shown}");
}

#[test]
fn nan_in_a_displacement_names_the_structure_and_the_field() {
    let e = first_window(Fault::None, Fault::NanDisplacement).err();
    let Some(
        e @ CouplingError::NonFinite {
            role: "structure",
            field: "displacement",
            ..
        },
    ) = e
    else {
        panic!("expected a non-finite structure displacement, got {e:?}");
    };
    let shown = e.to_string();
    assert!(
        shown.contains("structure node") && shown.contains("`displacement`"),
        "{shown}"
    );
}

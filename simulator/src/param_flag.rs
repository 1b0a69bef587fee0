//! `droneport-sim --param VEHICLE:NAME=VALUE`: a PX4 parameter set at
//! start, as a SITL instance's own parameter file would, so a vehicle can
//! fly other than PX4's defaults without a ground station. VEHICLE is a
//! vehicle's index i (scenario order from 0, the SITL instance: ports
//! 14580 + i) or `all`; flags apply in order, so a later one wins.

use crate::faults::FaultError;
use crate::vehicle::Param;
use crate::world::World;

const OPTION: &str = "--param";

/// Which vehicles a flag sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vehicles {
    All,
    Index(usize),
}

/// One `--param`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamFlag {
    pub vehicles: Vehicles,
    pub param: Param,
    pub value: f32,
}

fn err(message: String) -> FaultError {
    FaultError {
        option: OPTION,
        message,
    }
}

/// Parses `VEHICLE:NAME=VALUE`; the value must be in the parameter's
/// range ([`crate::vehicle::Range`]).
pub fn parse(s: &str) -> Result<ParamFlag, FaultError> {
    let shape = || {
        err(format!(
            "expected VEHICLE:NAME=VALUE (VEHICLE an index or all), got {s:?}"
        ))
    };
    let (vehicle, rest) = s.split_once(':').ok_or_else(shape)?;
    let (name, value) = rest.split_once('=').ok_or_else(shape)?;
    let vehicles = match vehicle.trim() {
        "all" => Vehicles::All,
        v => Vehicles::Index(v.parse().map_err(|_| {
            err(format!(
                "expected a vehicle index (0, 1, ...) or all, got {v:?}"
            ))
        })?),
    };
    let name = name.trim();
    let param = Param::from_name(name).ok_or_else(|| {
        err(format!(
            "unknown parameter {name:?}; expected one of {}",
            Param::names()
        ))
    })?;
    let value = value.trim();
    let range = param.range();
    let x: f32 = value
        .parse()
        .ok()
        .filter(|&x| range.admits(x))
        .ok_or_else(|| {
            err(format!(
                "{name}: expected {}, got {value:?}",
                range.describe()
            ))
        })?;
    Ok(ParamFlag {
        vehicles,
        param,
        value: x,
    })
}

/// Sets each flag's parameter on its vehicles, in order; an index past the
/// world's vehicles is refused (nothing is set then).
pub fn apply(world: &mut World, flags: &[ParamFlag]) -> Result<(), FaultError> {
    let n = world.vehicles.len();
    if let Some(i) = flags.iter().find_map(|f| match f.vehicles {
        Vehicles::Index(i) if i >= n => Some(i),
        _ => None,
    }) {
        let have = match n {
            0 => "runs no vehicles".to_string(),
            _ => format!("runs {n}: indices 0..={}, or all", n - 1),
        };
        return Err(err(format!("no vehicle {i}: the simulator {have}")));
    }
    for f in flags {
        for (i, v) in world.vehicles.iter_mut().enumerate() {
            if f.vehicles == Vehicles::All || f.vehicles == Vehicles::Index(i) {
                v.set_param(f.param, f.value);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::WorldConfig;

    #[test]
    fn parses_index_or_all() {
        let f = parse("2:MPC_TKO_SPEED=1.0").unwrap();
        assert_eq!(
            f,
            ParamFlag {
                vehicles: Vehicles::Index(2),
                param: Param::MpcTkoSpeed,
                value: 1.0
            }
        );
        let f = parse(" all : BAT_CRIT_THR = 0.1").unwrap();
        assert_eq!(
            (f.vehicles, f.param, f.value),
            (Vehicles::All, Param::BatCritThr, 0.1)
        );
    }

    #[test]
    fn errors_name_the_flag_and_what_was_expected() {
        for (bad, says) in [
            ("MPC_TKO_SPEED=1", "expected VEHICLE:NAME=VALUE"),
            ("0:MPC_TKO_SPEED", "expected VEHICLE:NAME=VALUE"),
            (
                "x:MPC_TKO_SPEED=1",
                "expected a vehicle index (0, 1, ...) or all, got \"x\"",
            ),
            ("-1:MPC_TKO_SPEED=1", "vehicle index"),
            (
                "0:NAV_DLL_ACT=1",
                "unknown parameter \"NAV_DLL_ACT\"; expected one of MPC_XY_CRUISE",
            ),
            (
                "0:MPC_TKO_SPEED=fast",
                "MPC_TKO_SPEED: expected a number > 0, got \"fast\"",
            ),
            ("0:MPC_TKO_SPEED=0", "expected a number > 0"),
            ("0:MPC_TKO_SPEED=NaN", "expected a number > 0"),
            ("0:MPC_LAND_ALT1=-1", "expected a number >= 0"),
            ("0:BAT_CRIT_THR=7", "expected a fraction 0..=1"),
        ] {
            let e = parse(bad).unwrap_err();
            assert_eq!(e.option, "--param");
            let text = e.to_string();
            assert!(
                text.starts_with("--param: ") && text.contains(says),
                "{bad}: {text}"
            );
        }
    }

    #[test]
    fn applies_in_order_to_the_vehicles_named() {
        let sc = droneport_model::survey::builtin_survey().unwrap();
        let mut w = World::from_scenario(&sc, WorldConfig::default());
        let flags = [
            parse("all:MPC_Z_V_AUTO_UP=2").unwrap(),
            parse("1:MPC_Z_V_AUTO_UP=1").unwrap(),
        ];
        apply(&mut w, &flags).unwrap();
        let up: Vec<f32> = w
            .vehicles
            .iter()
            .map(|v| v.px4_params[Param::MpcZVAutoUp])
            .collect();
        assert_eq!(up, [2.0, 1.0, 2.0, 2.0]);
        // Flown: vehicle 1 climbs at 1 m/s between waypoints.
        let r = w.vehicles[1].speeds.vertical.unwrap();
        assert_eq!(r.climb_mps, 1.0);
        let e = apply(&mut w, &[parse("4:MPC_XY_CRUISE=3").unwrap()]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--param: no vehicle 4: the simulator runs 4: indices 0..=3, or all"
        );
        assert_eq!(w.vehicles[3].params.speed_mps, sc.uavs[3].speed_mps);
    }
}

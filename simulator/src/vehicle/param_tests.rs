use super::*;
use crate::vehicle::tests::{GCS, hb, long, run, short_mission, upload, vehicle, wp};
use crate::vehicle::{FlightParams, Mode, Px4Params};
use droneport_model::{Point, VerticalRates};
use mavlink::dialects::common::{
    MavCmd, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
};

fn read(name: &str, index: i16) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: index,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
    })
}

fn list() -> MavMessage {
    MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    })
}

fn set_as(name: &str, value: f32, kind: MavParamType, target: (u8, u8)) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: target.0,
        target_component: target.1,
        param_id: name.into(),
        param_type: kind,
    })
}

fn set(name: &str, value: f32) -> MavMessage {
    set_as(name, value, MavParamType::MAV_PARAM_TYPE_REAL32, (1, 1))
}

/// (name, value, index) of every PARAM_VALUE (REAL32, of PARAM_COUNT).
fn values(out: &[MavMessage]) -> Vec<(String, f32, u16)> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(d) => {
                assert_eq!(d.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
                assert_eq!(d.param_count as usize, PARAM_COUNT);
                Some((
                    d.param_id.to_str().unwrap().to_string(),
                    d.param_value,
                    d.param_index,
                ))
            }
            _ => None,
        })
        .collect()
}

/// A PX4 at its defaults (cruise 5 m/s), acceleration out of reach: each
/// leg takes exactly its time at the speeds in force.
fn px4_at_defaults() -> Vehicle {
    let mut v = vehicle();
    let flat = v.px4_params;
    v.px4_params = Px4Params::default();
    for p in [Param::MpcAccHor, Param::MpcJerkAuto] {
        v.px4_params[p] = flat[p];
    }
    v.params.vertical = Some(crate::vehicle::PX4_AUTO_RATES);
    v.speeds = v.params.own_speeds();
    v
}

fn one(name: &str, value: f32, index: u16) -> Vec<(String, f32, u16)> {
    vec![(name.to_string(), value, index)]
}

#[test]
fn answers_reads_by_name_and_index_with_px4_defaults() {
    let mut v = vehicle();
    v.px4_params = Px4Params::default();
    let out = v.handle(&read("MPC_LAND_SPEED", -1), GCS, 0.0);
    assert_eq!(values(&out), one("MPC_LAND_SPEED", 0.7, 4));
    let out = v.handle(&read("", 6), GCS, 0.0);
    assert_eq!(values(&out), one("BAT_CRIT_THR", 0.07, 6));
    assert!(v.handle(&read("NAV_DLL_ACT", -1), GCS, 0.0).is_empty());
    let out = v.handle(&read("NAV_ACC_RAD", -1), GCS, 0.0);
    assert_eq!(values(&out), one("NAV_ACC_RAD", 10.0, 10));
    let out = v.handle(&read("MPC_Z_VEL_MAX_DN", -1), GCS, 0.0);
    assert_eq!(values(&out), one("MPC_Z_VEL_MAX_DN", 1.5, 15));
    let out = v.handle(&read("", 16), GCS, 0.0);
    assert_eq!(values(&out), one("MPC_LAND_CRWL", 0.3, 16));
    assert!(v.handle(&read("", PARAM_COUNT as i16), GCS, 0.0).is_empty());
    // Meant for another vehicle: no answer.
    let mut other = read("MPC_XY_CRUISE", -1);
    if let MavMessage::PARAM_REQUEST_READ(d) = &mut other {
        d.target_system = 2;
    }
    assert!(v.handle(&other, GCS, 0.0).is_empty());
    let all = values(&v.handle(&list(), GCS, 0.0));
    let expected: Vec<_> = Px4Params::default()
        .table()
        .iter()
        .enumerate()
        .map(|(i, (n, x))| (n.to_string(), *x, i as u16))
        .collect();
    assert_eq!(all, expected);
    let names: Vec<&str> = all[..8].iter().map(|(n, _, _)| n.as_str()).collect();
    assert_eq!(
        names,
        shared_types::ipc::VEHICLE_PARAMS,
        "the contract's first"
    );
    assert_eq!(all[2], ("MPC_Z_V_AUTO_UP".to_string(), 3.0, 2));
}

#[test]
fn a_vehicle_reports_the_speeds_it_flies() {
    let f = FlightParams {
        speed_mps: 7.0,
        vertical: Some(VerticalRates {
            climb_mps: 2.5,
            descent_mps: 1.25,
        }),
        rtl_return_alt_m: 35.0,
    };
    let mut v = vehicle();
    v.px4_params = Px4Params::of(&f);
    let got = values(&v.handle(&list(), GCS, 0.0));
    let get = |n: &str| got.iter().find(|(m, _, _)| m == n).unwrap().1;
    assert_eq!(get("MPC_XY_CRUISE"), 7.0);
    assert_eq!((get("MPC_TKO_SPEED"), get("MPC_Z_V_AUTO_UP")), (2.5, 2.5));
    assert_eq!(
        (get("MPC_Z_V_AUTO_DN"), get("MPC_LAND_SPEED")),
        (1.25, 1.25)
    );
    assert_eq!((get("RTL_RETURN_ALT"), get("BAT_CRIT_THR")), (35.0, 0.07));
    // Flying every motion in 3-D at its speed (flight-rule tests), it
    // climbs and descends at that speed and says so.
    let flat = Px4Params::of(&FlightParams::at_speed(7.0));
    assert_eq!((flat.takeoff_mps(), flat.landing().land_mps), (7.0, 7.0));
}

/// A scenario UAV without rates of its own is a PX4 at its defaults.
#[test]
fn a_uav_without_rates_reports_px4s_defaults() {
    let mut u = droneport_model::Uav::on_points(
        1,
        5.0,
        600.0,
        1.0,
        vec![Point::zeros(), Point::new(10.0, 0.0, 10.0)],
    );
    u.vertical = None;
    assert_eq!(
        FlightParams::of_uav(&u).vertical,
        Some(crate::vehicle::PX4_AUTO_RATES)
    );
    let mut v = vehicle();
    v.px4_params = Px4Params::of_uav(&u);
    let got = values(&v.handle(&list(), GCS, 0.0));
    let vertical: Vec<(&str, f32)> = got[1..5].iter().map(|(n, x, _)| (n.as_str(), *x)).collect();
    assert_eq!(
        vertical,
        [
            ("MPC_TKO_SPEED", 1.5),
            ("MPC_Z_V_AUTO_UP", 3.0),
            ("MPC_Z_V_AUTO_DN", 1.5),
            ("MPC_LAND_SPEED", 0.7)
        ]
    );
}

/// PARAM_SET of a known REAL32 parameter, addressed to the vehicle: stored
/// and echoed. Unknown name, INT32, broadcast or another target: nothing.
#[test]
fn param_set_stores_and_echoes_as_px4() {
    let mut v = vehicle();
    let out = v.handle(&set("MPC_TKO_SPEED", 2.25), GCS, 0.0);
    assert_eq!(values(&out), one("MPC_TKO_SPEED", 2.25, 1));
    assert_eq!(v.px4_params[Param::MpcTkoSpeed], 2.25);
    let out = v.handle(&read("MPC_TKO_SPEED", -1), GCS, 0.0);
    assert_eq!(values(&out), one("MPC_TKO_SPEED", 2.25, 1));
    let before = v.px4_params;
    assert!(v.handle(&set("NO_SUCH_PARAM", 1.0), GCS, 0.0).is_empty());
    let int32 = MavParamType::MAV_PARAM_TYPE_INT32;
    let real = MavParamType::MAV_PARAM_TYPE_REAL32;
    for msg in [
        set_as("MPC_TKO_SPEED", 4.0, int32, (1, 1)),
        set_as("MPC_TKO_SPEED", 4.0, real, (0, 0)),
        set_as("MPC_TKO_SPEED", 4.0, real, (2, 1)),
        set_as("MPC_TKO_SPEED", 4.0, real, (1, 100)),
    ] {
        assert!(v.handle(&msg, GCS, 0.0).is_empty(), "{msg:?}");
    }
    assert_eq!(v.px4_params, before, "nothing changed");
    let out = v.handle(&set_as("MPC_LAND_CRWL", 0.5, real, (1, 0)), GCS, 0.0);
    assert_eq!(
        values(&out),
        one("MPC_LAND_CRWL", 0.5, 16),
        "component 0: all"
    );
}

/// Climbing from 10 to 40 m between waypoints 10 m apart: MPC_Z_V_AUTO_UP
/// bounds it; the take-off before it flies MPC_TKO_SPEED. A value set
/// over MAVLink takes effect from then on.
#[test]
fn mission_climbs_fly_the_auto_rate_and_follow_a_set() {
    let mut v = px4_at_defaults();
    let items = [
        wp(0, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0),
        wp(1, MavCmd::MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 40.0),
        wp(2, MavCmd::MAV_CMD_NAV_WAYPOINT, 20.0, 0.0, 70.0),
        wp(3, MavCmd::MAV_CMD_NAV_WAYPOINT, 30.0, 0.0, 10.0),
    ];
    upload(&mut v, &items, 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    // Take-off: 10 m at 1.5 m/s.
    let (t, _) = run(&mut v, 0.0, 10.0 / 1.5, 0.01);
    assert!((v.pos.z - 10.0).abs() < 0.02, "{:?}", v.pos);
    assert_eq!(v.current(), 1);
    // 30 m at 3 m/s (not 1.5): 10 s.
    let (t, _) = run(&mut v, t, 10.0, 0.01);
    assert!((v.pos.z - 40.0).abs() < 0.05, "{:?}", v.pos);
    // Now 2 m/s: the next 30 m take 15 s.
    assert_eq!(
        values(&v.handle(&set("MPC_Z_V_AUTO_UP", 2.0), GCS, t)).len(),
        1
    );
    let (t, _) = run(&mut v, t, 14.0, 0.01);
    assert!((v.pos.z - 68.0).abs() < 0.1, "{:?}", v.pos);
    let (t, _) = run(&mut v, t, 1.0, 0.01);
    assert!((v.pos.z - 70.0).abs() < 0.05, "{:?}", v.pos);
    // Down 60 m at MPC_Z_V_AUTO_DN 1.5 m/s, capped by MPC_Z_VEL_MAX_DN 1.
    v.handle(&set("MPC_Z_VEL_MAX_DN", 1.0), GCS, t);
    let (_, _) = run(&mut v, t, 30.0, 0.01);
    assert!((v.pos.z - 40.0).abs() < 0.1, "{:?}", v.pos);
}

/// MPC_TKO_SPEED set before the flight is the take-off's rate.
#[test]
fn takeoff_follows_mpc_tko_speed() {
    let mut v = px4_at_defaults();
    v.handle(&set("MPC_TKO_SPEED", 2.5), GCS, 0.0);
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    run(&mut v, 0.0, 3.0, 0.01);
    assert!((v.pos.z - 7.5).abs() < 0.05, "{:?}", v.pos);
}

/// MPC_XY_CRUISE changes the speed in force unless a DO_CHANGE_SPEED set
/// one (PX4 flies the mission's); RTL_RETURN_ALT moves RTL's climb.
#[test]
fn cruise_and_rtl_altitude_follow_a_set() {
    let mut v = vehicle();
    v.handle(&set("MPC_XY_CRUISE", 8.0), GCS, 0.0);
    assert_eq!((v.params.speed_mps, v.speeds.horizontal_mps), (8.0, 8.0));
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            [1.0, 3.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    assert!(!out.is_empty());
    v.handle(&set("MPC_XY_CRUISE", 6.0), GCS, 0.0);
    assert_eq!((v.params.speed_mps, v.speeds.horizontal_mps), (6.0, 3.0));
    v.handle(&set("RTL_RETURN_ALT", 25.0), GCS, 0.0);
    assert_eq!(v.params.rtl_return_alt_m, 25.0);
}

/// BAT_CRIT_THR set higher: Return at the new threshold.
#[test]
fn battery_thresholds_follow_a_set() {
    let mut v = vehicle();
    v.soc = 0.3;
    v.handle(&set("BAT_CRIT_THR", 0.29), GCS, 0.0);
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    assert!(v.armed);
    // 0.01 SoC at 600 s per charge is 6 s of flight.
    run(&mut v, 0.0, 7.0, 0.02);
    assert_eq!(v.mode, Mode::Rtl);
}

#[test]
fn home_is_sent_on_request_and_reset_at_arming() {
    let mut v = vehicle();
    let home_of = |out: &[MavMessage]| {
        out.iter().find_map(|m| match m {
            MavMessage::HOME_POSITION(h) => Some((h.latitude, h.longitude)),
            _ => None,
        })
    };
    let req = long(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let first = home_of(&v.handle(&req, GCS, 0.0)).expect("HOME_POSITION on request");
    // Moved on the ground (a swap carries it to a pad), then armed.
    v.pos = Point::new(30.0, 40.0, 0.0);
    v.handle(&hb(), GCS, 1.0);
    let arm = long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = v.handle(&arm, GCS, 1.0);
    let moved = home_of(&out).expect("HOME_POSITION at arming");
    assert_ne!(moved, first);
    assert_eq!(v.home, Point::new(30.0, 40.0, 0.0));
    assert_eq!(home_of(&v.handle(&req, GCS, 2.0)), Some(moved));
    // Arming again while armed moves nothing and announces nothing.
    assert!(home_of(&v.handle(&arm, GCS, 2.0)).is_none());
}

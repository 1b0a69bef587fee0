//! The PX4 parameters the bridge reads (PARAM_REQUEST_READ / _LIST ->
//! PARAM_VALUE, floats as MAV_PARAM_TYPE_REAL32), and home reset at
//! arming as PX4 does (with a HOME_POSITION at once), so the bridge and
//! the planner see what a PX4 vehicle reports. Kept apart from the flight
//! rules in `vehicle.rs`.

use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_VALUE_DATA};

use super::{FlightParams, SimTime, Vehicle};

/// The parameter values a simulated vehicle reports; defaults are PX4's.
/// NaN: not reported (the vehicle has no such parameter to give).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Px4Params {
    pub mpc_xy_cruise: f32,
    pub mpc_tko_speed: f32,
    pub mpc_z_v_auto_up: f32,
    pub mpc_z_v_auto_dn: f32,
    pub mpc_land_speed: f32,
    pub rtl_return_alt: f32,
    pub bat_crit_thr: f32,
    pub bat_emergen_thr: f32,
    /// MPC_ACC_HOR: horizontal acceleration in auto modes, m/s².
    pub mpc_acc_hor: f32,
    /// MPC_JERK_AUTO: jerk limit in auto modes, m/s³.
    pub mpc_jerk_auto: f32,
    /// NAV_ACC_RAD: waypoint acceptance radius, m (the corner's size).
    pub nav_acc_rad: f32,
    /// MPC_XY_TRAJ_P: share of MPC_ACC_HOR used in turns.
    pub mpc_xy_traj_p: f32,
    /// MPC_LAND_ALT1: a landing slows down below this height, m.
    pub mpc_land_alt1: f32,
    /// MPC_LAND_ALT2: a landing descends at MPC_LAND_SPEED below this, m.
    pub mpc_land_alt2: f32,
}

/// Reported after the contract's [`shared_types::ipc::VEHICLE_PARAMS`]:
/// they shape the flight ([`super::flight::Cornering`]), the bridge does
/// not carry them.
const CORNERING_PARAMS: [&str; 4] = [
    "MPC_ACC_HOR",
    "MPC_JERK_AUTO",
    "NAV_ACC_RAD",
    "MPC_XY_TRAJ_P",
];

/// Reported after the cornering ones: they shape the landing
/// ([`super::landing::LandingProfile`]).
const LANDING_PARAMS: [&str; 2] = ["MPC_LAND_ALT1", "MPC_LAND_ALT2"];

impl Default for Px4Params {
    fn default() -> Self {
        Px4Params {
            mpc_xy_cruise: 5.0,
            mpc_tko_speed: 1.5,
            mpc_z_v_auto_up: 3.0,
            mpc_z_v_auto_dn: 1.5,
            mpc_land_speed: 0.7,
            rtl_return_alt: 60.0,
            bat_crit_thr: super::BAT_CRITICAL as f32,
            bat_emergen_thr: super::BAT_EMERGENCY as f32,
            mpc_acc_hor: 3.0,
            mpc_jerk_auto: 4.0,
            nav_acc_rad: 10.0,
            mpc_xy_traj_p: 0.5,
            mpc_land_alt1: 10.0,
            mpc_land_alt2: 5.0,
        }
    }
}

impl Px4Params {
    /// The parameters of what the vehicle flies: its speed, its vertical
    /// rates (take-off and mission climb alike, auto and landing descent
    /// alike, so a planner taking the slower of each pair gets the rate it
    /// flies back), its RTL altitude. Always all of them: a scenario
    /// vehicle without rates of its own flies PX4's defaults
    /// ([`super::flight::PX4_DEFAULT_RATES`]) and reports those; a
    /// vehicle without rates (flight-rule tests: every motion in 3-D at its
    /// speed) climbs and descends vertically at its speed and reports that.
    pub fn of(f: &FlightParams) -> Self {
        let (climb, descent) = f
            .vertical
            .map_or((f.speed_mps, f.speed_mps), |r| (r.climb_mps, r.descent_mps));
        let (climb, descent) = (climb as f32, descent as f32);
        Px4Params {
            mpc_xy_cruise: f.speed_mps as f32,
            mpc_tko_speed: climb,
            mpc_z_v_auto_up: climb,
            mpc_z_v_auto_dn: descent,
            mpc_land_speed: descent,
            rtl_return_alt: f.rtl_return_alt_m as f32,
            ..Default::default()
        }
    }

    /// The parameters of a scenario UAV. With vertical rates of its own it
    /// flies and reports those ([`Self::of`]: one descent rate all the
    /// way down). Without, it is a PX4 at its defaults: take-off and
    /// mission climbs at MPC_TKO_SPEED 1.5 m/s (reported as
    /// MPC_Z_V_AUTO_UP too: the simulator flies mission climbs at it),
    /// landings on PX4's profile (MPC_Z_V_AUTO_DN 1.5 m/s, slowing from
    /// MPC_LAND_ALT1 10 m to MPC_LAND_SPEED 0.7 m/s at MPC_LAND_ALT2 5 m),
    /// other descents at MPC_LAND_SPEED ([`super::PX4_DEFAULT_RATES`]).
    pub fn of_uav(u: &droneport_model::Uav) -> Self {
        let f = FlightParams::of_uav(u);
        let own = Px4Params::of(&f);
        match u.vertical {
            Some(_) => own,
            None => Px4Params {
                mpc_z_v_auto_dn: Px4Params::default().mpc_z_v_auto_dn,
                ..own
            },
        }
    }

    /// The landing descent it flies: PX4's profile from MPC_Z_V_AUTO_DN,
    /// MPC_LAND_SPEED, MPC_LAND_ALT1 and MPC_LAND_ALT2; a missing or
    /// nonsensical value is PX4's default.
    pub fn landing(&self) -> super::landing::LandingProfile {
        let d = Px4Params::default();
        let speed = |x: f32, def: f32| f64::from(if x.is_finite() && x > 0.0 { x } else { def });
        let alt = |x: f32, def: f32| f64::from(if x.is_finite() && x >= 0.0 { x } else { def });
        super::landing::LandingProfile {
            fast_mps: speed(self.mpc_z_v_auto_dn, d.mpc_z_v_auto_dn),
            land_mps: speed(self.mpc_land_speed, d.mpc_land_speed),
            alt1_m: alt(self.mpc_land_alt1, d.mpc_land_alt1),
            alt2_m: alt(self.mpc_land_alt2, d.mpc_land_alt2),
        }
    }

    /// The take-off climb rate (MPC_TKO_SPEED); `fallback` when missing.
    pub fn takeoff_mps(&self, fallback: f64) -> f64 {
        let x = f64::from(self.mpc_tko_speed);
        if x.is_finite() && x > 0.0 {
            x
        } else {
            fallback
        }
    }

    /// (PX4 name, value) of every parameter it reports, in the order of
    /// their parameter index.
    pub fn table(&self) -> Vec<(&'static str, f32)> {
        let values = [
            self.mpc_xy_cruise,
            self.mpc_tko_speed,
            self.mpc_z_v_auto_up,
            self.mpc_z_v_auto_dn,
            self.mpc_land_speed,
            self.rtl_return_alt,
            self.bat_crit_thr,
            self.bat_emergen_thr,
        ];
        let cornering = [
            self.mpc_acc_hor,
            self.mpc_jerk_auto,
            self.nav_acc_rad,
            self.mpc_xy_traj_p,
        ];
        let landing = [self.mpc_land_alt1, self.mpc_land_alt2];
        // The contract's names, in its order: what the bridge reads.
        shared_types::ipc::VEHICLE_PARAMS
            .into_iter()
            .zip(values)
            .chain(CORNERING_PARAMS.into_iter().zip(cornering))
            .chain(LANDING_PARAMS.into_iter().zip(landing))
            .filter(|(_, v)| !v.is_nan())
            .collect()
    }

    /// The cornering limits it flies; a missing or nonsensical value is
    /// PX4's default.
    pub fn cornering(&self) -> super::flight::Cornering {
        let d = Px4Params::default();
        let pick = |x: f32, def: f32| f64::from(if x.is_finite() && x > 0.0 { x } else { def });
        super::flight::Cornering {
            acc_mps2: pick(self.mpc_acc_hor, d.mpc_acc_hor),
            jerk_mps3: pick(self.mpc_jerk_auto, d.mpc_jerk_auto),
            acc_rad_m: pick(self.nav_acc_rad, d.nav_acc_rad),
            traj_p: pick(self.mpc_xy_traj_p, d.mpc_xy_traj_p),
        }
    }

    fn value(&self, index: usize) -> MavMessage {
        let table = self.table();
        let (name, v) = table[index];
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: v,
            param_count: table.len() as u16,
            param_index: index as u16,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }
}

impl Vehicle {
    /// Answers a parameter request; unknown names get no answer (as from
    /// a PX4 without that parameter).
    pub(super) fn on_param_request(&self, msg: &MavMessage, out: &mut Vec<MavMessage>) {
        let table = self.px4_params.table();
        match msg {
            MavMessage::PARAM_REQUEST_READ(d) => {
                let index = if d.param_index >= 0 {
                    Some(d.param_index as usize).filter(|&i| i < table.len())
                } else {
                    let name = d.param_id.to_str().unwrap_or_default();
                    table.iter().position(|(n, _)| *n == name)
                };
                if let Some(i) = index {
                    out.push(self.px4_params.value(i));
                }
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                out.extend((0..table.len()).map(|i| self.px4_params.value(i)));
            }
            _ => {}
        }
    }

    /// PX4 sets home where it arms (after a swap: the station's pad) and
    /// announces it with HOME_POSITION.
    pub(super) fn on_armed(&mut self, now: SimTime, out: &mut Vec<MavMessage>) {
        if self.on_ground() {
            self.home = self.pos;
        }
        out.push(self.home_msg(now));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::tests::{GCS, hb, long, vehicle};
    use droneport_model::Point;
    use mavlink::dialects::common::{MavCmd, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA};

    fn read(name: &str, index: i16) -> MavMessage {
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        })
    }

    /// (name, value, index) of every PARAM_VALUE, each of `count` reported.
    fn values_of(out: &[MavMessage], count: u16) -> Vec<(String, f32, u16)> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_VALUE(d) => {
                    assert_eq!(d.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
                    assert_eq!(d.param_count, count);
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

    fn values(out: &[MavMessage]) -> Vec<(String, f32, u16)> {
        values_of(out, 14)
    }

    #[test]
    fn answers_reads_by_name_and_index_with_px4_defaults() {
        let mut v = vehicle();
        v.px4_params = Px4Params::default();
        let out = v.handle(&read("MPC_LAND_SPEED", -1), GCS, 0.0);
        assert_eq!(values(&out), [("MPC_LAND_SPEED".to_string(), 0.7, 4)]);
        let out = v.handle(&read("", 6), GCS, 0.0);
        assert_eq!(values(&out), [("BAT_CRIT_THR".to_string(), 0.07, 6)]);
        assert!(v.handle(&read("NAV_DLL_ACT", -1), GCS, 0.0).is_empty());
        let out = v.handle(&read("NAV_ACC_RAD", -1), GCS, 0.0);
        assert_eq!(values(&out), [("NAV_ACC_RAD".to_string(), 10.0, 10)]);
        let out = v.handle(&read("MPC_ACC_HOR", -1), GCS, 0.0);
        assert_eq!(values(&out), [("MPC_ACC_HOR".to_string(), 3.0, 8)]);
        let out = v.handle(&read("MPC_LAND_ALT1", -1), GCS, 0.0);
        assert_eq!(values(&out), [("MPC_LAND_ALT1".to_string(), 10.0, 12)]);
        let out = v.handle(&read("", 13), GCS, 0.0);
        assert_eq!(values(&out), [("MPC_LAND_ALT2".to_string(), 5.0, 13)]);
        assert!(v.handle(&read("", 14), GCS, 0.0).is_empty());
        // Meant for another vehicle: no answer.
        let mut other = read("MPC_XY_CRUISE", -1);
        if let MavMessage::PARAM_REQUEST_READ(d) = &mut other {
            d.target_system = 2;
        }
        assert!(v.handle(&other, GCS, 0.0).is_empty());
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        let all = values(&v.handle(&list, GCS, 0.0));
        let expected: Vec<_> = Px4Params::default()
            .table()
            .iter()
            .enumerate()
            .map(|(i, (n, x))| (n.to_string(), *x, i as u16))
            .collect();
        assert_eq!(all, expected);
        assert_eq!(all[0].1, 5.0);
        assert_eq!(all[5], ("RTL_RETURN_ALT".to_string(), 60.0, 5));
    }

    #[test]
    fn a_vehicle_reports_the_speeds_it_flies() {
        let rates = droneport_model::VerticalRates {
            climb_mps: 2.5,
            descent_mps: 1.25,
        };
        let f = FlightParams {
            speed_mps: 7.0,
            vertical: Some(rates),
            rtl_return_alt_m: 35.0,
        };
        let p = Px4Params::of(&f);
        assert_eq!(
            (p.mpc_xy_cruise, p.mpc_tko_speed, p.mpc_z_v_auto_up),
            (7.0, 2.5, 2.5)
        );
        assert_eq!((p.mpc_z_v_auto_dn, p.mpc_land_speed), (1.25, 1.25));
        assert_eq!((p.rtl_return_alt, p.bat_crit_thr), (35.0, 0.07));
        let mut v = vehicle();
        v.px4_params = p;
        let out = v.handle(&read("MPC_Z_V_AUTO_DN", -1), GCS, 0.0);
        assert_eq!(values(&out), [("MPC_Z_V_AUTO_DN".to_string(), 1.25, 3)]);
        // Flying every motion in 3-D at its speed (flight-rule tests), it
        // climbs and descends vertically at that speed and says so.
        let flat = Px4Params::of(&FlightParams::at_speed(7.0));
        assert_eq!(flat.table().len(), 14);
        assert_eq!((flat.mpc_tko_speed, flat.mpc_land_speed), (7.0, 7.0));
    }

    /// A scenario UAV without rates of its own flies PX4's defaults and
    /// reports them (always every parameter); its own rates override them.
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
        let f = FlightParams::of_uav(&u);
        assert_eq!(f.vertical, Some(crate::vehicle::PX4_DEFAULT_RATES));
        let mut v = vehicle();
        v.px4_params = Px4Params::of_uav(&u);
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        let got = values_of(&v.handle(&list, GCS, 0.0), 14);
        let vertical: Vec<(&str, f32)> =
            got[1..5].iter().map(|(n, x, _)| (n.as_str(), *x)).collect();
        assert_eq!(
            vertical,
            [
                ("MPC_TKO_SPEED", 1.5),
                ("MPC_Z_V_AUTO_UP", 1.5),
                ("MPC_Z_V_AUTO_DN", 1.5),
                ("MPC_LAND_SPEED", 0.7)
            ]
        );
        // It lands on PX4's profile, and its other descents are at 0.7.
        let landing = v.px4_params.landing();
        assert_eq!(
            (
                landing.fast_mps,
                landing.land_mps,
                landing.alt1_m,
                landing.alt2_m
            ),
            (1.5, f64::from(0.7f32), 10.0, 5.0)
        );
        assert_eq!(f.own_speeds().vertical.unwrap().descent_mps, 0.7);
        u.vertical = Some(droneport_model::VerticalRates {
            climb_mps: 2.0,
            descent_mps: 1.0,
        });
        let p = Px4Params::of_uav(&u);
        assert_eq!((p.mpc_tko_speed, p.mpc_z_v_auto_dn), (2.0, 1.0));
        // One descent rate all the way down.
        assert!((p.landing().time_to_ground(20.0) - 20.0).abs() < 1e-9);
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
}

//! Vehicles and stations of one scenario on a common clock: fixed-dt steps,
//! and the landing-on-pad detection that connects a vehicle to a station.

use crate::faults::Faults;
use crate::station::Station;
use crate::vehicle::{FlightParams, Landed, SimTime, Vehicle};
use droneport_model::Scenario;
use droneport_model::geo::EnuFrame;
use mavlink::dialects::common::MavMessage;
use shared_types::{MavCmd, MavFrame, MissionItem};

/// The frame origin for local scenarios (Borsky park, as the built-in survey).
pub const DEFAULT_ORIGIN: [f64; 3] = [49.720_683_9, 13.368_098_9, 0.0];

/// Simulation options beyond the scenario.
#[derive(Debug, Clone)]
pub struct WorldConfig {
    /// A vehicle counts as on a pad within this horizontal distance, metres.
    pub pad_radius_m: f64,
    /// A swap reboots the flight controller (mission kept, current item 0).
    pub power_cycle_on_swap: bool,
    /// Seconds a station takes to charge a pack from its SoC to full
    /// (0: no charging), unless `station_charge_time_s` names the station.
    pub charge_time_s: f64,
    /// (station sysid, seconds): that station's charge time.
    pub station_charge_time_s: Vec<(u8, f64)>,
    /// A pack at this SoC or more is charged (swapped in); 0.95.
    pub charged_soc: f64,
    /// Fault injection ([`Faults`]).
    pub faults: Faults,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            pad_radius_m: 3.0,
            power_cycle_on_swap: false,
            charge_time_s: 0.0,
            station_charge_time_s: Vec::new(),
            charged_soc: crate::station::DEFAULT_CHARGED_SOC,
            faults: Faults::default(),
        }
    }
}

/// Which simulated system a message belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Node {
    Vehicle(usize),
    Station(usize),
}

/// Everything simulated.
#[derive(Debug, Clone)]
pub struct World {
    pub vehicles: Vec<Vehicle>,
    pub stations: Vec<Station>,
    pub config: WorldConfig,
    pub frame: EnuFrame,
    now: SimTime,
}

/// Inline waypoints as a mission: NAV_WAYPOINT items, altitude above home.
fn waypoint_mission(
    frame: &EnuFrame,
    home_z: f64,
    points: &[droneport_model::Point],
) -> Vec<MissionItem> {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let g = frame.to_geodetic(p);
            MissionItem {
                seq: i as u16,
                current: i == 0,
                frame: MavFrame::GLOBAL_RELATIVE_ALT_INT,
                command: MavCmd::NAV_WAYPOINT,
                params: [0.0, 0.0, 0.0, f64::NAN, g[0], g[1], p.z - home_z],
                autocontinue: true,
            }
        })
        .collect()
}

impl World {
    /// Each UAV on the ground at its position with its mission stored and
    /// its own flight parameters (speed, vertical rates; see
    /// [`FlightParams::of_uav`]); its home is the scenario's until it arms
    /// (PX4 then sets home where it is). The stations' pads are terrain at
    /// their own altitude. Each station has `batteries` full slots. The
    /// config's charge times, charged threshold and [`Faults`] apply
    /// (sysids not in the scenario are ignored here: see
    /// [`Faults::check`]).
    pub fn from_scenario(sc: &Scenario, config: WorldConfig) -> World {
        let origin = sc.origin.unwrap_or(DEFAULT_ORIGIN);
        let frame = EnuFrame::new(origin);
        let pads: Vec<_> = sc.stations.iter().map(|s| s.position).collect();
        let vehicles = sc
            .uavs
            .iter()
            .map(|u| {
                let p0 = u.route.points.first().copied().unwrap_or_default();
                let mut v = Vehicle::new(
                    u.id,
                    frame,
                    origin[2],
                    p0,
                    FlightParams::of_uav(u),
                    u.max_flight_time_s,
                    u.soc,
                );
                v.home = u.home;
                v.px4_params = crate::vehicle::Px4Params::of_uav(u);
                v.terrain.pads = pads.clone();
                v.terrain.pad_radius_m = config.pad_radius_m;
                let mission = match &u.mission {
                    Some(m) => m.clone(),
                    None => waypoint_mission(
                        &frame,
                        p0.z,
                        &u.route.points[1.min(u.route.points.len())..],
                    ),
                };
                v.set_mission(mission);
                if let Some(f) = Faults::of(&config.faults.drain_factor, u.id) {
                    v.drain_factor = f;
                }
                if let Some(t) = Faults::of(&config.faults.join_at, u.id) {
                    // Powered on at t: silent and deaf until its boot is over.
                    v.config.boot_heartbeat_s += t;
                    v.config.boot_position_s += t;
                }
                v
            })
            .collect();
        let stations = sc
            .stations
            .iter()
            .map(|s| {
                let packs =
                    Faults::of(&config.faults.batteries, s.id).unwrap_or(s.batteries as usize);
                let mut st = Station::new(
                    s.id,
                    s.position,
                    vec![1.0; packs],
                    s.swap_time_s * config.faults.swap_time_factor,
                );
                st.set_charge_time_s(
                    Faults::of(&config.station_charge_time_s, s.id).unwrap_or(config.charge_time_s),
                );
                st.charged_soc = config.charged_soc;
                st
            })
            .collect();
        let mut w = World {
            vehicles,
            stations,
            config,
            frame,
            now: 0.0,
        };
        // A vehicle that starts on a pad is not swapped before it has flown.
        for j in 0..w.stations.len() {
            if let Some(v) = w.on_pad(j) {
                w.stations[j].mark_served(v);
            }
        }
        w
    }

    pub fn now(&self) -> SimTime {
        self.now
    }

    /// Index of the vehicle with this system id.
    pub fn vehicle_index(&self, sysid: u8) -> Option<usize> {
        self.vehicles.iter().position(|v| v.sysid == sysid)
    }

    /// The disarmed, landed vehicle on station `j`'s pad, if any.
    fn on_pad(&self, j: usize) -> Option<u8> {
        let s = &self.stations[j];
        self.vehicles
            .iter()
            .find(|v| {
                !v.armed
                    && v.landed == Landed::OnGround
                    && (v.pos.xy() - s.position.xy()).norm() <= self.config.pad_radius_m
                    && (v.pos.z - s.position.z).abs() <= 2.0
            })
            .map(|v| v.sysid)
    }

    /// Advances every system by `dt_s`; returns what each emitted.
    pub fn step(&mut self, dt_s: f64) -> Vec<(Node, MavMessage)> {
        self.now += dt_s;
        let now = self.now;
        let mut out = Vec::new();
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            out.extend(v.step(dt_s, now).into_iter().map(|m| (Node::Vehicle(i), m)));
        }
        for j in 0..self.stations.len() {
            let pad = self.on_pad(j);
            self.stations[j].pad(pad, now);
            let socs: Vec<(u8, f64)> = self.vehicles.iter().map(|v| (v.sysid, v.soc)).collect();
            let (msgs, done) = self.stations[j].step(dt_s, now, |id| {
                socs.iter().find(|(s, _)| *s == id).map(|(_, soc)| *soc)
            });
            out.extend(msgs.into_iter().map(|m| (Node::Station(j), m)));
            if let Some(d) = done
                && let Some(i) = self.vehicle_index(d.vehicle)
            {
                self.vehicles[i].swap_battery(d.soc, self.config.power_cycle_on_swap);
            }
        }
        out
    }

    /// A message for one system, from (sysid, compid); returns its replies.
    pub fn handle(&mut self, node: Node, msg: &MavMessage, from: (u8, u8)) -> Vec<MavMessage> {
        match node {
            Node::Vehicle(i) => self.vehicles[i].handle(msg, from, self.now),
            Node::Station(j) => self.stations[j].handle(msg),
        }
    }

    /// (sysid, compid) of a node, for the frame header.
    pub fn ids(&self, node: Node) -> (u8, u8) {
        match node {
            Node::Vehicle(i) => (self.vehicles[i].sysid, self.vehicles[i].compid),
            Node::Station(j) => (self.stations[j].sysid, self.stations[j].compid),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use droneport_model::{Point, Station as PStation, Uav};
    use mavlink::dialects::common::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavResult, MavType,
    };

    const GCS: (u8, u8) = (255, 190);

    fn gcs_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..Default::default()
        })
    }

    fn long(command: MavCmd, p1: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            command,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    /// PX4's landing from 10 m at its defaults (see the test below).
    fn px4_landing_from_10m() -> f64 {
        (1.5f64 / 0.7).ln() / (0.8 / 5.0) + 5.0 / 0.7
    }

    /// One UAV at the origin with one waypoint 10 m above a station 20 m east.
    fn pad_scenario() -> Scenario {
        Scenario {
            name: "pad".into(),
            origin: Some([49.72, 13.37, 0.0]),
            min_soc: 0.2,
            safety_margin_s: 0.0,
            max_leg_to_station_s: None,
            uavs: vec![Uav::on_points(
                1,
                5.0,
                600.0,
                0.5,
                vec![Point::zeros(), Point::new(20.0, 0.0, 10.0)],
            )],
            stations: vec![PStation::free(201, Point::new(20.0, 0.0, 0.0), 2, 30.0)],
        }
    }

    #[test]
    fn landing_on_the_pad_swaps_the_battery_after_swap_time() {
        let mut w = World::from_scenario(&pad_scenario(), WorldConfig::default());
        let v = Node::Vehicle(0);
        w.handle(v, &gcs_heartbeat(), GCS);
        let out = w.handle(v, &long(MavCmd::MAV_CMD_MISSION_START, 0.0), GCS);
        assert!(
            matches!(&out[..], [MavMessage::MISSION_CURRENT(_), MavMessage::COMMAND_ACK(a), MavMessage::HOME_POSITION(_)] if a.result == MavResult::MAV_RESULT_ACCEPTED),
            "{out:?}"
        );
        let dt = 0.02;
        let mut landed_at = None;
        let mut swapped_at = None;
        let mut soc_on_pad = 0.0;
        while w.now() < 120.0 && swapped_at.is_none() {
            if ((w.now() / dt).round() as u64).is_multiple_of(50) {
                w.handle(v, &gcs_heartbeat(), GCS);
            }
            // Mission done (hovering over the pad): land there.
            if w.vehicles[0].mode == crate::Mode::Hold && w.vehicles[0].armed && landed_at.is_none()
            {
                let out = w.handle(v, &long(MavCmd::MAV_CMD_NAV_LAND, 0.0), GCS);
                assert!(
                    matches!(&out[..], [MavMessage::COMMAND_ACK(a)] if a.result == MavResult::MAV_RESULT_ACCEPTED)
                );
                // 10 m on PX4's landing profile (the UAV has no rates of
                // its own): from MPC_LAND_ALT1 (10 m) slowing linearly
                // from 1.5 m/s to 0.7 m/s at MPC_LAND_ALT2 (5 m), where the
                // speed is linear in height (v = v0 e^(-kt), k = 0.8 / 5),
                // then 5 m at 0.7 m/s.
                landed_at = Some(w.now() + px4_landing_from_10m());
            }
            let before = w.vehicles[0].soc;
            w.step(dt);
            if w.vehicles[0].soc > before {
                swapped_at = Some(w.now());
                soc_on_pad = before;
            }
        }
        let t_land = landed_at.expect("mission flown");
        let t_swap = swapped_at.expect("swapped");
        // Auto-disarm 2 s after touchdown, then the 30 s swap.
        assert!(
            (t_swap - (t_land + 2.0 + 30.0)).abs() < 3.0 * dt,
            "land {t_land} swap {t_swap}"
        );
        assert_eq!(w.vehicles[0].soc, 1.0);
        assert_eq!(w.stations[0].slots, vec![soc_on_pad, 1.0]);
        // From 0.5: PX4's vertical take-off to 10 m at 1.5 m/s, 20 m level
        // at 5 m/s, the 10 m landing and 2 s armed on the pad.
        // PX4's acceleration and braking make the level leg a few seconds
        // longer than 20 m / 5 m/s (never shorter).
        let flown = 10.0 / 1.5 + 20.0 / 5.0 + px4_landing_from_10m() + 2.0;
        let used = (0.5 - soc_on_pad) * 600.0;
        assert!(
            used > flown - 0.1 && used < flown + 5.0,
            "{used} vs {flown}"
        );
        // Sitting on the pad does not swap again.
        for _ in 0..3000 {
            w.step(dt);
        }
        assert_eq!(w.stations[0].swaps_done(), 1);
    }

    #[test]
    fn builtin_survey_world() {
        let sc = droneport_model::survey::builtin_survey().expect("builtin");
        let mut w = World::from_scenario(&sc, WorldConfig::default());
        assert_eq!(w.vehicles.len(), sc.uavs.len());
        assert_eq!(w.stations.len(), sc.stations.len());
        for (v, u) in w.vehicles.iter().zip(&sc.uavs) {
            assert_eq!(v.sysid, u.id);
            assert_eq!(v.mission().len(), u.mission.as_ref().map_or(0, |m| m.len()));
            assert!((v.pos - u.route.points[0]).norm() < 1e-9);
        }
        let out = w.step(0.02);
        assert!(
            out.iter()
                .any(|(n, m)| *n == Node::Station(0) && matches!(m, MavMessage::BATTERY_STATUS(_)))
        );
    }

    /// Fault injection: a faster drain, a late power-on, a station's packs
    /// and a slower swap, each as configured.
    #[test]
    fn faults_change_the_world_as_asked() {
        let faults = Faults {
            drain_factor: vec![(1, 2.5)],
            swap_time_factor: 2.0,
            join_at: vec![(1, 5.0)],
            batteries: vec![(201, 0)],
        };
        let mut w = World::from_scenario(
            &pad_scenario(),
            WorldConfig {
                faults,
                ..WorldConfig::default()
            },
        );
        assert_eq!(w.stations[0].slots, Vec::<f64>::new());
        assert_eq!(w.stations[0].swap_time_s, 60.0);
        // Powered on at 5 s: nothing from the vehicle and no answer before.
        let v = Node::Vehicle(0);
        let mut first = None;
        while w.now() < 6.0 {
            assert!(w.handle(v, &gcs_heartbeat(), GCS).is_empty() || w.now() >= 5.0);
            let out = w.step(0.02);
            if first.is_none() && out.iter().any(|(n, _)| *n == v) {
                first = Some(w.now());
            }
        }
        let first = first.expect("heartbeat after power-on");
        assert!((first - 5.0).abs() < 0.03, "first message at {first}");
        // Armed, it drains 2.5 times its rate: 10 s of 600 s flight time.
        w.handle(v, &gcs_heartbeat(), GCS);
        let out = w.handle(v, &long(MavCmd::MAV_CMD_MISSION_START, 0.0), GCS);
        assert!(out.iter().any(|m| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)));
        let soc0 = w.vehicles[0].soc;
        for _ in 0..500 {
            w.step(0.02);
        }
        let used = soc0 - w.vehicles[0].soc;
        assert!((used - 2.5 * 10.0 / 600.0).abs() < 1e-6, "{used}");
    }

    /// Charging from the config, per station: a UAV landing on a station
    /// whose only pack is depleted waits on the pad, disarmed, until the
    /// pack is charged, then is swapped.
    #[test]
    fn a_uav_waits_on_the_pad_until_a_pack_is_charged() {
        let mut sc = pad_scenario();
        sc.uavs[0].route.points[0] = Point::new(20.0, 0.0, 0.0);
        let mut w = World::from_scenario(
            &sc,
            WorldConfig {
                charge_time_s: 1000.0,
                station_charge_time_s: vec![(201, 100.0)],
                ..WorldConfig::default()
            },
        );
        assert_eq!(w.stations[0].charge_time_s(), 100.0);
        // Both packs depleted; the vehicle arrives (as if it had landed).
        w.stations[0].slots = vec![0.5, 0.2];
        w.stations[0].set_charge_time_s(100.0);
        w.stations[0].pad(None, 0.0);
        let mut swapped_at = None;
        while w.now() < 150.0 && swapped_at.is_none() {
            let before = w.vehicles[0].soc;
            w.step(0.1);
            assert!(!w.vehicles[0].armed);
            if w.vehicles[0].soc > before {
                swapped_at = Some(w.now());
            } else if w.now() < 89.0 {
                assert_eq!(w.stations[0].waiting(), Some(1), "at {}", w.now());
            }
        }
        // 0.5 reaches 95 % after 90 s, then the 30 s swap.
        let t = swapped_at.expect("swapped");
        assert!((t - 120.0).abs() < 0.25, "swapped at {t}");
        assert!(w.vehicles[0].soc >= 0.95);
    }
}

//! `config/deployment.toml`: what the processes of one site agree on.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::geo::EnuFrame;
use crate::route::RTL_RETURN_ALT_M;
use crate::{Scenario, VerticalRates};

/// One site: its vehicles, stations, planner limits and IPC prefix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    pub name: String,
    /// Local frame origin `[lat_deg, lon_deg, alt_amsl_m]`; vehicle altitudes
    /// relative to home are taken as altitudes above it.
    pub origin: [f64; 3],
    #[serde(default)]
    pub ipc: IpcConfig,
    pub planner: PlannerConfig,
    #[serde(default)]
    pub bridge: BridgeConfig,
    #[serde(rename = "vehicle")]
    pub vehicles: Vec<VehicleConfig>,
    #[serde(rename = "station", default)]
    pub stations: Vec<StationConfig>,
}

/// `[ipc]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Service name prefix (`shared_types::ipc::ServiceNames`).
    pub prefix: String,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            prefix: shared_types::ipc::DEFAULT_PREFIX.to_string(),
        }
    }
}

/// `[planner]`: the scenario's limits and when to plan again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub min_soc: f64,
    pub safety_margin_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_leg_to_station_s: Option<f64>,
    /// Plan again when a vehicle's SoC falls this far below what the last plan predicted.
    #[serde(default = "default_soc_delta")]
    pub replan_soc_delta: f64,
    /// Plan again at least this often, seconds.
    #[serde(default = "default_replan_period")]
    pub replan_period_s: f64,
    /// Search budget in nodes (default: 64 MiB worth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_nodes: Option<usize>,
}

fn default_soc_delta() -> f64 {
    0.02
}

fn default_replan_period() -> f64 {
    30.0
}

/// `[bridge]`: the bridge's own MAVLink identity and how it carries out swaps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// Our MAVLink system id; must differ from every vehicle's and station's.
    #[serde(default = "default_bridge_id")]
    pub sysid: u8,
    /// Our MAVLink component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    #[serde(default = "default_bridge_id")]
    pub compid: u8,
    /// A station battery at this charge (%) or more counts as charged.
    #[serde(default = "default_charged_pct")]
    pub charged_pct: u8,
    /// What an airborne UAV is told when a step of its swap fails.
    #[serde(default)]
    pub on_failure: OnFailure,
    /// Limits of each swap step, seconds of vehicle time.
    #[serde(default)]
    pub timeouts: SwapTimeoutsConfig,
    /// HEARTBEAT type the bridge announces itself with: PX4 counts only
    /// a GCS for its data-link check (and refuses to arm without one).
    #[serde(default)]
    pub heartbeat_type: HeartbeatType,
    /// After a swap, set home back to the one before it (DO_SET_HOME):
    /// PX4 moves home to the pad on arming. `false` leaves it there.
    #[serde(default = "default_true")]
    pub restore_home: bool,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            sysid: default_bridge_id(),
            compid: default_bridge_id(),
            charged_pct: default_charged_pct(),
            on_failure: OnFailure::default(),
            timeouts: SwapTimeoutsConfig::default(),
            heartbeat_type: HeartbeatType::default(),
            restore_home: true,
        }
    }
}

fn default_true() -> bool {
    true
}

/// `bridge.heartbeat_type`: who the bridge says it is in its HEARTBEAT.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum HeartbeatType {
    /// MAV_TYPE_GCS (6): the only type PX4's data-link check counts.
    #[default]
    Gcs,
    /// MAV_TYPE_ONBOARD_CONTROLLER (18): for a bridge beside a real GCS.
    Onboard,
}

impl HeartbeatType {
    /// The MAV_TYPE number.
    pub fn mav_type(self) -> u8 {
        match self {
            HeartbeatType::Gcs => 6,
            HeartbeatType::Onboard => 18,
        }
    }
}

impl TryFrom<String> for HeartbeatType {
    type Error = String;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        match s.as_str() {
            "gcs" => Ok(HeartbeatType::Gcs),
            "onboard" => Ok(HeartbeatType::Onboard),
            _ => Err(format!(
                "bridge.heartbeat_type: expected \"gcs\" or \"onboard\", got {s:?}"
            )),
        }
    }
}

impl From<HeartbeatType> for String {
    fn from(t: HeartbeatType) -> String {
        match t {
            HeartbeatType::Gcs => "gcs".into(),
            HeartbeatType::Onboard => "onboard".into(),
        }
    }
}

fn default_bridge_id() -> u8 {
    191
}

fn default_charged_pct() -> u8 {
    95
}

/// The safe action after a failed swap step while the UAV is in the air
/// (on the ground it always stays there, disarmed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnFailure {
    /// Return to launch (NAV_RETURN_TO_LAUNCH): home is the one place
    /// known to be clear.
    #[default]
    Rtl,
    /// Land where it is (NAV_LAND): for sites where RTL would cross others.
    Land,
    /// Hold position (AUTO.LOITER) for the operator to take over.
    Hold,
}

/// `[bridge.timeouts]`: how long each swap step may take before its
/// failure path runs, seconds of vehicle time (divided by the bridge's
/// `--time-scale` against a faster-than-real simulator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwapTimeoutsConfig {
    /// From leaving Pk to being over the pad.
    pub reposition_s: f64,
    /// From NAV_LAND to landed and disarmed.
    pub land_s: f64,
    /// Added to the station's swap time for the swap itself.
    pub swap_extra_s: f64,
    /// From the swap to armed in mission mode (mission check, re-upload, start).
    pub resume_s: f64,
    /// From MISSION_START to reaching Pk again.
    pub back_s: f64,
}

impl Default for SwapTimeoutsConfig {
    fn default() -> Self {
        SwapTimeoutsConfig {
            reposition_s: 300.0,
            land_s: 120.0,
            swap_extra_s: 120.0,
            resume_s: 60.0,
            back_s: 300.0,
        }
    }
}

/// `[[vehicle]]`: a UAV's MAVLink identity and performance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub sysid: u8,
    /// How the bridge reaches it (e.g. `udpin:127.0.0.1:14540`, where PX4
    /// SITL instance 0 sends from boot).
    pub endpoint: String,
    pub speed_mps: f64,
    pub max_flight_time_s: f64,
    /// Climb rate, m/s (FORMAT.md's `climb_mps`); give both rates or
    /// neither: the planner's fallback when the vehicle does not report
    /// its PX4 rates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub climb_mps: Option<f64>,
    /// Descent rate, m/s; with `climb_mps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub descent_mps: Option<f64>,
    /// RTL return altitude above home, metres (PX4's RTL_RETURN_ALT, used
    /// until the vehicle reports its own).
    #[serde(default = "default_rtl_return_alt")]
    pub rtl_return_alt_m: f64,
}

fn default_rtl_return_alt() -> f64 {
    RTL_RETURN_ALT_M
}

impl VehicleConfig {
    /// The configured vertical rates, if both are given.
    pub fn vertical(&self) -> Option<VerticalRates> {
        Some(VerticalRates {
            climb_mps: self.climb_mps?,
            descent_mps: self.descent_mps?,
        })
    }
}

/// `[[station]]`: a Droneport station's identity, pad and swap time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    pub sysid: u8,
    pub endpoint: String,
    /// Pad position `[lat_deg, lon_deg, alt_m above origin]`.
    pub position: [f64; 3],
    pub swap_time_s: f64,
}

/// Why a deployment file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DeploymentError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Not TOML, or not the shape of a deployment.
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    /// A field holds a value that cannot be used.
    #[error("{path}: {field}: {problem}")]
    Field {
        path: PathBuf,
        field: String,
        problem: String,
    },
}

impl Deployment {
    /// Read and check a deployment file.
    pub fn load(path: &Path) -> Result<Deployment, DeploymentError> {
        let text = std::fs::read_to_string(path).map_err(|source| DeploymentError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let d: Deployment = toml::from_str(&text).map_err(|e| DeploymentError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        d.check(path)?;
        Ok(d)
    }

    fn check(&self, path: &Path) -> Result<(), DeploymentError> {
        let err = |field: String, problem: String| DeploymentError::Field {
            path: path.to_path_buf(),
            field,
            problem,
        };
        shared_types::ipc::ServiceNames::new(&self.ipc.prefix)
            .map_err(|e| err("ipc.prefix".into(), e.to_string()))?;
        if self.bridge.charged_pct > 100 {
            return Err(err(
                "bridge.charged_pct".into(),
                format!(
                    "expected a percentage 0..=100, got {}",
                    self.bridge.charged_pct
                ),
            ));
        }
        let t = &self.bridge.timeouts;
        for (name, v) in [
            ("reposition_s", t.reposition_s),
            ("land_s", t.land_s),
            ("swap_extra_s", t.swap_extra_s),
            ("resume_s", t.resume_s),
            ("back_s", t.back_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(
                    format!("bridge.timeouts.{name}"),
                    format!("expected seconds > 0, got {v}"),
                ));
            }
        }
        let mut ids = vec![("bridge.sysid".to_string(), self.bridge.sysid)];
        for (i, v) in self.vehicles.iter().enumerate() {
            if !(v.speed_mps.is_finite() && v.speed_mps > 0.0) {
                return Err(err(
                    format!("vehicle[{i}].speed_mps"),
                    format!("expected > 0, got {}", v.speed_mps),
                ));
            }
            if !(v.max_flight_time_s.is_finite() && v.max_flight_time_s > 0.0) {
                return Err(err(
                    format!("vehicle[{i}].max_flight_time_s"),
                    format!("expected > 0, got {}", v.max_flight_time_s),
                ));
            }
            match (v.climb_mps, v.descent_mps) {
                (Some(_), None) => {
                    return Err(err(
                        format!("vehicle[{i}].descent_mps"),
                        "missing: give climb_mps and descent_mps together".into(),
                    ));
                }
                (None, Some(_)) => {
                    return Err(err(
                        format!("vehicle[{i}].climb_mps"),
                        "missing: give climb_mps and descent_mps together".into(),
                    ));
                }
                _ => {}
            }
            for (name, rate) in [("climb_mps", v.climb_mps), ("descent_mps", v.descent_mps)] {
                if let Some(r) = rate
                    && !(r.is_finite() && r > 0.0)
                {
                    return Err(err(
                        format!("vehicle[{i}].{name}"),
                        format!("expected > 0, got {r}"),
                    ));
                }
            }
            if !(v.rtl_return_alt_m.is_finite() && v.rtl_return_alt_m >= 0.0) {
                return Err(err(
                    format!("vehicle[{i}].rtl_return_alt_m"),
                    format!("expected metres >= 0, got {}", v.rtl_return_alt_m),
                ));
            }
            ids.push((format!("vehicle[{i}].sysid"), v.sysid));
        }
        for (i, s) in self.stations.iter().enumerate() {
            if !(s.swap_time_s.is_finite() && s.swap_time_s >= 0.0) {
                return Err(err(
                    format!("station[{i}].swap_time_s"),
                    format!("expected >= 0, got {}", s.swap_time_s),
                ));
            }
            ids.push((format!("station[{i}].sysid"), s.sysid));
        }
        for (i, (field, id)) in ids.iter().enumerate() {
            if *id == 0 {
                return Err(err(
                    field.clone(),
                    "expected a MAVLink system id in 1..=255, got 0".into(),
                ));
            }
            if let Some((other, _)) = ids[..i].iter().find(|(_, x)| x == id) {
                return Err(err(
                    field.clone(),
                    format!("system id {id} is also {other}"),
                ));
            }
        }
        Ok(())
    }

    /// The deployment that flies a geodetic scenario's fleet: vehicle i
    /// `udpin:127.0.0.1:{vehicle_port + i}` (PX4 SITL's API link sends to
    /// 14540 + i from boot and answers the last sender; so does the
    /// simulator with `--vehicle-remote-port vehicle_port`), station j
    /// `udpout:127.0.0.1:{station_port + j}` (a station answers once
    /// spoken to).
    pub fn for_scenario(
        scn: &Scenario,
        vehicle_port: u16,
        station_port: u16,
    ) -> Option<Deployment> {
        let origin = scn.origin?;
        let enu = EnuFrame::new(origin);
        Some(Deployment {
            name: scn.name.clone(),
            origin,
            ipc: IpcConfig::default(),
            bridge: BridgeConfig::default(),
            planner: PlannerConfig {
                min_soc: scn.min_soc,
                safety_margin_s: scn.safety_margin_s,
                max_leg_to_station_s: scn.max_leg_to_station_s,
                replan_soc_delta: default_soc_delta(),
                replan_period_s: default_replan_period(),
                max_nodes: None,
            },
            vehicles: scn
                .uavs
                .iter()
                .enumerate()
                .map(|(i, u)| VehicleConfig {
                    sysid: u.id,
                    endpoint: format!("udpin:127.0.0.1:{}", vehicle_port as usize + i),
                    speed_mps: u.speed_mps,
                    max_flight_time_s: u.max_flight_time_s,
                    climb_mps: u.vertical.map(|r| r.climb_mps),
                    descent_mps: u.vertical.map(|r| r.descent_mps),
                    rtl_return_alt_m: u.rtl_return_alt_m,
                })
                .collect(),
            stations: scn
                .stations
                .iter()
                .enumerate()
                .map(|(j, s)| StationConfig {
                    sysid: s.id,
                    endpoint: format!("udpout:127.0.0.1:{}", station_port as usize + j),
                    position: enu.to_geodetic(&s.position),
                    swap_time_s: s.swap_time_s,
                })
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "t"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[vehicle]]
sysid = 1
endpoint = "udpout:127.0.0.1:14540"
speed_mps = 5.0
max_flight_time_s = 600.0
[[station]]
sysid = 201
endpoint = "udpout:127.0.0.1:14600"
position = [49.7205, 13.3605, 0.0]
swap_time_s = 60.0
"#;

    fn load(text: &str) -> Result<Deployment, DeploymentError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("deployment.toml");
        std::fs::write(&path, text).unwrap();
        Deployment::load(&path)
    }

    #[test]
    fn bridge_section_defaults_and_overrides() {
        let d = load(GOOD).unwrap();
        assert_eq!(d.bridge, BridgeConfig::default());
        assert_eq!((d.bridge.sysid, d.bridge.compid), (191, 191));
        assert_eq!(d.bridge.on_failure, OnFailure::Rtl);
        assert_eq!(d.bridge.heartbeat_type, HeartbeatType::Gcs);
        assert_eq!(d.bridge.heartbeat_type.mav_type(), 6);
        assert!(d.bridge.restore_home);
        let d = load(&format!(
            "{GOOD}[bridge]\nheartbeat_type = \"onboard\"\nrestore_home = false\n"
        ))
        .unwrap();
        assert_eq!(d.bridge.heartbeat_type, HeartbeatType::Onboard);
        assert_eq!(d.bridge.heartbeat_type.mav_type(), 18);
        assert!(!d.bridge.restore_home);
        let d = load(&format!(
            "{GOOD}[bridge]\nsysid = 250\ncompid = 1\ncharged_pct = 90\non_failure = \"hold\"\n\
             [bridge.timeouts]\nland_s = 30.0\n"
        ))
        .unwrap();
        assert_eq!((d.bridge.sysid, d.bridge.compid), (250, 1));
        assert_eq!(d.bridge.charged_pct, 90);
        assert_eq!(d.bridge.on_failure, OnFailure::Hold);
        assert_eq!(d.bridge.timeouts.land_s, 30.0);
        assert_eq!(
            d.bridge.timeouts.reposition_s,
            SwapTimeoutsConfig::default().reposition_s,
            "unset limits keep their default"
        );
    }

    #[test]
    fn bad_fields_are_named() {
        for (extra, expected) in [
            (
                "[bridge]\nsysid = 1\n",
                "vehicle[0].sysid: system id 1 is also bridge.sysid",
            ),
            (
                "[bridge]\ncharged_pct = 120\n",
                "bridge.charged_pct: expected a percentage 0..=100, got 120",
            ),
            (
                "[bridge.timeouts]\nresume_s = 0.0\n",
                "bridge.timeouts.resume_s: expected seconds > 0, got 0",
            ),
            (
                "[bridge]\non_failure = \"panic\"\n",
                "unknown variant `panic`",
            ),
            ("[bridge]\nsysidd = 3\n", "unknown field `sysidd`"),
            (
                "[bridge]\nheartbeat_type = \"quadrotor\"\n",
                "bridge.heartbeat_type: expected \"gcs\" or \"onboard\", got \"quadrotor\"",
            ),
            ("[ipc]\nprefix = \"a b\"\n", "ipc.prefix"),
        ] {
            let e = load(&format!("{GOOD}{extra}")).unwrap_err().to_string();
            assert!(
                e.contains("deployment.toml") && e.contains(expected),
                "{extra:?}: {e}"
            );
        }
        for (from, to, expected) in [
            (
                "speed_mps = 5.0",
                "speed_mps = 0.0",
                "vehicle[0].speed_mps: expected > 0",
            ),
            (
                "swap_time_s = 60.0",
                "swap_time_s = -1.0",
                "station[0].swap_time_s",
            ),
            (
                "sysid = 201",
                "sysid = 1",
                "station[0].sysid: system id 1 is also vehicle[0].sysid",
            ),
            (
                "sysid = 201",
                "sysid = 0",
                "station[0].sysid: expected a MAVLink system id",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = 2.0",
                "vehicle[0].descent_mps: missing: give climb_mps and descent_mps together",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\ndescent_mps = 2.0",
                "vehicle[0].climb_mps: missing",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = 0.0\ndescent_mps = 1.0",
                "vehicle[0].climb_mps: expected > 0, got 0",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = 1.0\ndescent_mps = nan",
                "vehicle[0].descent_mps: expected > 0, got NaN",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = inf\ndescent_mps = 1.0",
                "vehicle[0].climb_mps: expected > 0, got inf",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nrtl_return_alt_m = -1.0",
                "vehicle[0].rtl_return_alt_m: expected metres >= 0, got -1",
            ),
        ] {
            let e = load(&GOOD.replace(from, to)).unwrap_err().to_string();
            assert!(e.contains(expected), "{to}: {e}");
        }
        let e = load("not toml [").unwrap_err().to_string();
        assert!(e.contains("deployment.toml"), "{e}");
    }

    #[test]
    fn vertical_rates_and_rtl_altitude_default_and_round_trip() {
        let d = load(GOOD).unwrap();
        let v = &d.vehicles[0];
        assert_eq!(
            (v.climb_mps, v.descent_mps, v.vertical()),
            (None, None, None)
        );
        assert_eq!(v.rtl_return_alt_m, 60.0, "PX4's default");
        let text = GOOD.replace(
            "max_flight_time_s = 600.0",
            "max_flight_time_s = 600.0\nclimb_mps = 3.0\ndescent_mps = 1.5\nrtl_return_alt_m = 0.0",
        );
        let d = load(&text).unwrap();
        let v = &d.vehicles[0];
        assert_eq!(
            v.vertical(),
            Some(VerticalRates {
                climb_mps: 3.0,
                descent_mps: 1.5
            })
        );
        assert_eq!(v.rtl_return_alt_m, 0.0);
        // Written and read again: the same deployment.
        let again = load(&toml::to_string(&d).unwrap()).unwrap();
        assert_eq!(again, d);
        let flat = load(&toml::to_string(&load(GOOD).unwrap()).unwrap()).unwrap();
        assert_eq!(flat.vehicles[0].vertical(), None);
    }

    #[test]
    fn for_scenario_copies_vertical_rates_and_rtl_altitude() {
        let text = r#"
frame = "geodetic"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[uav]]
id = 1
position = [49.72, 13.36, 0.0]
speed_mps = 5.0
max_flight_time_s = 600.0
soc = 1.0
waypoints = [[49.721, 13.36, 20.0]]
climb_mps = 2.5
descent_mps = 1.25
rtl_return_alt_m = 35.0
[[uav]]
id = 2
position = [49.72, 13.361, 0.0]
speed_mps = 5.0
max_flight_time_s = 600.0
soc = 1.0
waypoints = [[49.721, 13.361, 20.0]]
"#;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, text).unwrap();
        let scn = crate::scenario::load(&path).unwrap();
        let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
        let (a, b) = (&d.vehicles[0], &d.vehicles[1]);
        // PX4's API link: the bridge binds 14540 + i; stations are spoken to.
        assert_eq!(a.endpoint, "udpin:127.0.0.1:14540");
        assert_eq!(b.endpoint, "udpin:127.0.0.1:14541");
        assert_eq!((a.climb_mps, a.descent_mps), (Some(2.5), Some(1.25)));
        assert_eq!(a.rtl_return_alt_m, 35.0);
        assert_eq!((b.vertical(), b.rtl_return_alt_m), (None, 60.0));
        let out = dir.path().join("deployment.toml");
        std::fs::write(&out, toml::to_string(&d).unwrap()).unwrap();
        assert_eq!(Deployment::load(&out).unwrap(), d);
    }
}

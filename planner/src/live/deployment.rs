//! `config/deployment.toml`: what the processes of one site agree on.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::model::Scenario;
use crate::model::geo::EnuFrame;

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

/// `[[vehicle]]`: a UAV's MAVLink identity and performance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub sysid: u8,
    /// How the bridge reaches it (e.g. `udpout:127.0.0.1:14540`).
    pub endpoint: String,
    pub speed_mps: f64,
    pub max_flight_time_s: f64,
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
        let mut ids = Vec::new();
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

    /// The deployment that flies a geodetic scenario's fleet: vehicle i at
    /// `udpout:127.0.0.1:{vehicle_port + i}`, station j at `station_port + j`
    /// (the simulator's layout).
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
                    endpoint: format!("udpout:127.0.0.1:{}", vehicle_port as usize + i),
                    speed_mps: u.speed_mps,
                    max_flight_time_s: u.max_flight_time_s,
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

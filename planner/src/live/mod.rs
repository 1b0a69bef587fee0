//! Planning from live state: the deployment's fixed facts (vehicle
//! performance, station pads, planner limits) plus the latest vehicle,
//! mission and station samples become a [`Scenario`] through the same
//! validation as a scenario file, so the live planner and the offline CLI
//! plan on one model.

pub use droneport_model::deployment::{
    BridgeConfig, Deployment, DeploymentError, OnFailure, StationConfig, SwapTimeoutsConfig,
    VehicleConfig,
};
pub use droneport_model::live::{ReplanReason, Snapshot, WorldError, WorldModel};

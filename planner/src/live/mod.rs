//! Planning from live state: the deployment's fixed facts (vehicle
//! performance, station pads, planner limits) plus the latest vehicle,
//! mission and station samples become a [`Scenario`] through the same
//! validation as a scenario file, so the live planner and the offline CLI
//! plan on one model.
//!
//! [`LivePlanner`] is the live planner without IO: `planner run` feeds it
//! the bridge's samples from iceoryx2 and publishes what it returns; a
//! test or a simulation feeds it on a simulated clock. [`ThreadedPlanner`]
//! runs its solves on a worker thread, so `planner run` goes on taking
//! samples while the search thinks.
//!
//! [`Scenario`]: droneport_model::Scenario

mod failsafe;
mod live_planner;
#[cfg(test)]
mod tests;
mod worker;
#[cfg(test)]
mod worker_tests;

pub use droneport_model::deployment::{
    BridgeConfig, Deployment, DeploymentError, OnFailure, StationConfig, SwapTimeoutsConfig,
    VehicleConfig,
};
pub use droneport_model::live::{ReplanReason, Snapshot, WorldError, WorldModel};
pub use failsafe::{FAILSAFE_PARAMS, FailsafeConflict, failsafe_conflicts};
pub use live_planner::{
    LivePlanner, LivePlannerError, MIN_PLAN_INTERVAL, MIN_REPLAN_PERIOD, MISSION_SETTLE, PlanInfo,
    SolveJob,
};
pub use worker::{ThreadedPlanner, WorkerError};

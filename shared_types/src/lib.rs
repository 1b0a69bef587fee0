//! Data types that cross a process or file boundary: mission items as
//! vehicles and planning tools store them, battery-swap plans as the
//! planner writes them (`../shared/scenarios/FORMAT.md`, "Plan (JSON)"),
//! and the iceoryx2 IPC contract between Droneport processes ([`ipc`]; the
//! crate README is its service catalogue).
//!
//! Kept free of planning logic so that every process (planner, bridge,
//! monitors) can depend on it without pulling the planner in.

pub mod ipc;
pub mod mission;
pub mod plan;

pub use mission::{MavCmd, MavFrame, MissionItem, same_mission};
pub use plan::{Objective, PlanFile, PlanStats, PlanStatus, StationRecord, SwapRecord, UavRecord};

//! The bridge between vehicles, stations and the planner.
//!
//! - [`protocol`]: MAVLink protocol logic as sans-IO state machines, fed with
//!   messages and the current time and unit-tested without sockets.
//! - [`link`]: UDP endpoints and MAVLink 2 framing (the only I/O besides
//!   iceoryx2, which the `bridge` binary does).
//! - [`vehicle_tracker`], [`station_tracker`]: sans-IO state of one vehicle
//!   or station, turned into the IPC contract's `VehicleState` /
//!   `StationState` with versions from one [`StateCounter`], believing
//!   only samples that pass [`plausibility`].
//! - [`core`]: the whole bridge as one sans-IO machine (frames, plans and
//!   timeouts in; transmits, publications and the next deadline out), with
//!   the fleet's pad and pack reservations and the safe action of every UAV.
//! - [`swap`]: one planned battery swap on one vehicle (`SwapExecutor`,
//!   sans IO), and [`execution`]: which swap of the latest plan each
//!   vehicle executes next.
//! - [`persist`]: the execution state on disk (atomic, versioned) and its
//!   reconciliation with the vehicles after a restart.

pub mod core;
pub mod execution;
pub mod link;
pub mod persist;
pub mod plausibility;
pub mod protocol;
pub mod station_tracker;
pub mod swap;
pub mod vehicle_tracker;

pub use station_tracker::StationTracker;
pub use vehicle_tracker::VehicleTracker;

/// The bridge's one counter of material state changes, shared by all
/// vehicles and stations (`state_version` of the IPC contract).
#[derive(Debug, Default, Clone)]
pub struct StateCounter {
    value: u64,
}

impl StateCounter {
    /// The next version (the first is 1).
    pub fn bump(&mut self) -> u64 {
        self.value += 1;
        self.value
    }

    /// The latest version handed out (0 before the first).
    pub fn current(&self) -> u64 {
        self.value
    }
}

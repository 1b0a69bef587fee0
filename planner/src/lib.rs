//! Battery-swap planning for UAV fleets on Droneport stations.
//!
//! - [`model`] (the `droneport-model` crate, also as [`scenario`] and
//!   [`mission`]): the planning model, used by everything else.
//! - [`search`]: the proven-optimal joint A* and its per-UAV relaxation.
//! - [`report`]: plan JSON and the paper's tables.
//! - [`generate`]: scenario families (random ellipses, survey lawn-mowers).
//! - [`live`]: the scenario of now, from a deployment and live IPC samples.

pub mod generate;
pub mod live;
pub mod report;
pub mod search;

/// The planning model lives in its own crate, shared with the bridge and
/// the simulator; these are its names as the planner has always used them.
pub use droneport_model as model;
pub use droneport_model::{mission, scenario};

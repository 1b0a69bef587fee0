//! Battery-swap planning for UAV fleets on Droneport stations.
//!
//! - [`scenario`]: scenario files (FORMAT.md) in, a validated [`model::Scenario`] out.
//! - [`mission`]: QGC WPL 110 and QGroundControl `.plan` mission files.
//! - [`model`]: the planning model itself, used by everything else.
//! - [`search`]: the proven-optimal joint A* and its per-UAV relaxation.
//! - [`report`]: plan JSON and the paper's tables.
//! - [`generate`]: scenario families (random ellipses, survey lawn-mowers).
//! - [`live`]: the scenario of now, from a deployment and live IPC samples.

pub mod generate;
pub mod live;
pub mod mission;
pub mod model;
pub mod report;
pub mod scenario;
pub mod search;

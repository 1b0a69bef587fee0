//! The bridge between vehicles, stations and the planner.
//!
//! - [`protocol`]: MAVLink protocol logic as sans-IO state machines, fed with
//!   messages and the current time and unit-tested without sockets.

pub mod protocol;

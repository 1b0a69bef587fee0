//! A PX4-like vehicle and Droneport station simulator: a sans-IO core
//! ([`vehicle`], [`station`], [`world`]) driven by the `droneport-sim`
//! binary's UDP shell, so the behaviour is unit-tested without sockets.

pub mod faults;
pub mod mav;
pub mod param_flag;
pub mod station;
pub mod vehicle;
pub mod world;

pub use faults::{FaultError, Faults};
pub use station::{DEFAULT_CHARGED_SOC, Station, SwapDone};
pub use vehicle::{
    FlightParams, Landed, Mode, PX4_AUTO_RATES, PX4_DEFAULT_RATES, Param, Px4Params, SimTime,
    Terrain, Vehicle, VehicleConfig,
};
pub use world::{Node, World, WorldConfig};

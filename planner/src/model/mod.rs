//! The planning model of FORMAT.md, in one place: every consumer (the
//! offline CLI, the live planner process, the simulator, the tests) builds a
//! [`Scenario`] and asks it the same questions, so their numbers agree.

pub mod geo;
mod simulate;

pub use simulate::{Arrival, SwapTiming, Trace, Violation, simulate, validate};

use nalgebra::Vector3;
use shared_types::MissionItem;

/// Slack on SoC and leg-time limits, and on window overlaps (FORMAT.md).
pub const SOC_EPS: f64 = 1e-9;
/// Windows that touch within this many seconds do not overlap.
pub const TIME_EPS: f64 = 1e-9;

/// A point in the local east-north-up frame, metres.
pub type Point = Vector3<f64>;

/// A planning problem, converted to the local frame and validated.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    /// The geodetic origin `[lat_deg, lon_deg, alt_m]` of the local frame, if
    /// the scenario was geodetic.
    pub origin: Option<[f64; 3]>,
    /// No UAV may ever arrive anywhere below this SoC.
    pub min_soc: f64,
    /// Added before and after every swap's time on a station.
    pub safety_margin_s: f64,
    /// Longest allowed one-way flight to a station, if limited.
    pub max_leg_to_station_s: Option<f64>,
    pub uavs: Vec<Uav>,
    pub stations: Vec<Station>,
}

/// One vehicle with the part of its mission still to fly.
#[derive(Debug, Clone)]
pub struct Uav {
    /// MAVLink system id.
    pub id: u8,
    pub speed_mps: f64,
    /// Flight time on one full battery.
    pub max_flight_time_s: f64,
    /// State of charge now, 0..=1.
    pub soc: f64,
    pub route: Route,
    /// The whole mission as loaded (route points and DO_* items alike), kept
    /// because executing a plan must resume with the mission's own items.
    pub mission: Option<Vec<MissionItem>>,
}

/// P0 (where the UAV is now) followed by the route points still to reach.
#[derive(Debug, Clone, Default)]
pub struct Route {
    pub points: Vec<Point>,
    /// Mission seq of each point; `None` for P0 and inline waypoints.
    pub seqs: Vec<Option<u16>>,
}

impl Route {
    /// Index of the last route point Pn (0 when nothing is left to fly).
    pub fn last(&self) -> usize {
        self.points.len().saturating_sub(1)
    }
}

/// A battery-swap station.
#[derive(Debug, Clone)]
pub struct Station {
    /// MAVLink system id (201 and up on real stations).
    pub id: u8,
    pub position: Point,
    /// Charged batteries: the most swaps this station can do.
    pub batteries: u32,
    /// Time on the station for one swap.
    pub swap_time_s: f64,
}

impl Uav {
    /// Flight time of a distance, seconds.
    pub fn flight_time(&self, distance_m: f64) -> f64 {
        distance_m / self.speed_mps
    }

    /// SoC used by a flight of that many seconds.
    pub fn soc_use(&self, seconds: f64) -> f64 {
        seconds / self.max_flight_time_s
    }

    /// Flight time of leg P(k-1) -> Pk; 0 for k = 0.
    pub fn leg_time(&self, k: usize) -> f64 {
        if k == 0 {
            return 0.0;
        }
        let p = &self.route.points;
        self.flight_time((p[k] - p[k - 1]).norm())
    }

    /// One-way flight time from Pk to a station.
    pub fn time_to_station(&self, k: usize, station: &Station) -> f64 {
        self.flight_time((self.route.points[k] - station.position).norm())
    }

    /// Arrival time at Pn without swaps.
    pub fn original_time(&self) -> f64 {
        (1..=self.route.last()).map(|k| self.leg_time(k)).sum()
    }
}

impl Scenario {
    /// Blocking window of a swap that arrives at `station` at `arrive_s`.
    pub fn window(&self, station: &Station, arrive_s: f64) -> [f64; 2] {
        [
            arrive_s - self.safety_margin_s,
            arrive_s + station.swap_time_s + self.safety_margin_s,
        ]
    }

    /// Index of the station with this id.
    pub fn station_index(&self, id: u8) -> Option<usize> {
        self.stations.iter().position(|s| s.id == id)
    }

    /// Index of the UAV with this id.
    pub fn uav_index(&self, id: u8) -> Option<usize> {
        self.uavs.iter().position(|u| u.id == id)
    }
}

/// Two closed windows overlap unless they at most touch (within [`TIME_EPS`]).
///
/// ```
/// use planner::model::windows_overlap;
/// assert!(!windows_overlap([0.0, 180.0], [180.0, 360.0])); // touching is fine
/// assert!(windows_overlap([0.0, 180.0], [179.0, 360.0]));
/// ```
pub fn windows_overlap(a: [f64; 2], b: [f64; 2]) -> bool {
    a[0] < b[1] - TIME_EPS && b[0] < a[1] - TIME_EPS
}

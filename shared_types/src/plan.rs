//! The plan JSON of FORMAT.md. Field names and meanings are the contract:
//! an independent checker recomputes every number from each swap's
//! `(uav, station, after_waypoint)`.

use serde::{Deserialize, Serialize};

/// How far the planner got; only `Optimal` and `Feasible` plans carry swaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlanStatus {
    /// Valid, and no valid plan uses less energy (`bound` = objective).
    Optimal,
    /// Valid; the optimum lies between `bound` and the objective.
    Feasible,
    /// Proven: no valid plan exists (`reason` says why).
    Infeasible,
    /// The search budget ran out before any valid plan was found.
    Unsolved,
}

impl PlanStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            PlanStatus::Optimal => "optimal",
            PlanStatus::Feasible => "feasible",
            PlanStatus::Infeasible => "infeasible",
            PlanStatus::Unsolved => "unsolved",
        }
    }
}

/// A whole plan file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanFile {
    pub scenario: String,
    pub status: PlanStatus,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objective: Option<Objective>,
    /// Proven lower bound on `objective.energy_soc`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound: Option<f64>,
    /// Why there is no plan (infeasible, unsolved).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub swaps: Vec<SwapRecord>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stations: Vec<StationRecord>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub uavs: Vec<UavRecord>,
    pub stats: PlanStats,
}

/// Totals of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Objective {
    /// Sum of the swaps' round-trip energy, in SoC (the minimised objective).
    pub energy_soc: f64,
    pub swaps: usize,
    /// Sum over UAVs of planned minus original mission time.
    pub delay_s: f64,
    /// Latest arrival at a route's last point.
    pub makespan_s: f64,
}

/// One battery swap with the times and charges it implies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwapRecord {
    pub uav: u8,
    pub station: u8,
    /// Route index k: the swap starts on reaching Pk.
    pub after_waypoint: usize,
    /// Mission seq of Pk; `None` for P0 and inline waypoints.
    pub mission_seq: Option<u16>,
    pub depart_s: f64,
    pub arrive_station_s: f64,
    pub swap_end_s: f64,
    pub resume_s: f64,
    pub soc_at_station: f64,
    pub energy_soc: f64,
}

/// A station's share of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationRecord {
    pub id: u8,
    pub swaps: usize,
    /// Blocking windows `[start, end]`, sorted by start.
    pub windows: Vec<[f64; 2]>,
}

/// A UAV's share of the plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UavRecord {
    pub id: u8,
    pub planned_time_s: f64,
    pub original_time_s: f64,
    /// Lowest SoC of the flight, station arrivals included.
    pub min_soc: f64,
}

/// Search effort.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanStats {
    pub expanded: u64,
    pub generated: u64,
    /// Model building and search, wall clock.
    pub solve_ms: f64,
    /// Time of the per-UAV relaxation (heuristic tables) alone.
    #[serde(default)]
    pub relaxation_ms: f64,
    /// Peak bytes of the search's node arena and open list.
    #[serde(default)]
    pub peak_arena_bytes: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_serialises_lowercase() {
        let s = serde_json::to_string(&PlanStatus::Feasible).unwrap();
        assert_eq!(s, "\"feasible\"");
        let back: PlanStatus = serde_json::from_str("\"unsolved\"").unwrap();
        assert_eq!(back, PlanStatus::Unsolved);
    }

    #[test]
    fn mission_seq_none_is_null() {
        let r = SwapRecord {
            uav: 1,
            station: 201,
            after_waypoint: 0,
            mission_seq: None,
            depart_s: 0.0,
            arrive_station_s: 1.0,
            swap_end_s: 2.0,
            resume_s: 3.0,
            soc_at_station: 0.5,
            energy_soc: 0.1,
        };
        let v: serde_json::Value = serde_json::to_value(r).unwrap();
        assert!(v["mission_seq"].is_null());
    }
}

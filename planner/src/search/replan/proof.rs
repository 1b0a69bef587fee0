//! A lower bound that survives a replan: when the new scenario only
//! restricts the last one (a UAV with less charge, a station with fewer
//! packs or a pad held longer, everything else bit for bit the same),
//! every plan valid now was valid then, with the same energy, so the last
//! solve's proven bound still bounds the new optimum. A carried plan that
//! reaches it is proven optimal without any search.

use crate::model::{Scenario, Station, Uav};

/// The last solve's proven lower bound, with the scenario it holds for.
#[derive(Debug, Clone)]
pub struct Proof {
    pub scenario: Scenario,
    pub bound: f64,
}

impl Proof {
    /// The bound, if it holds for `scn` too ([`restricts`]).
    pub fn bound_for(&self, scn: &Scenario) -> Option<f64> {
        (self.bound.is_finite() && restricts(scn, &self.scenario)).then_some(self.bound)
    }
}

/// Whether every plan valid in `new` is valid in `old`, with the same
/// energy: the same UAVs, routes and stations, with at most less charge,
/// fewer packs, later free pads, a higher reserve, wider margins and a
/// shorter leg limit.
///
/// ```
/// use planner::model::{Point, Scenario, Station, Uav};
/// use planner::search::replan::restricts;
/// let pts = (0..4).map(|i| Point::new(i as f64 * 10.0, 0.0, 0.0)).collect();
/// let old = Scenario {
///     name: "t".into(), origin: None, min_soc: 0.2, safety_margin_s: 0.0,
///     max_leg_to_station_s: None,
///     uavs: vec![Uav::on_points(7, 1.0, 100.0, 1.0, pts)],
///     stations: vec![Station::free(201, Point::new(20.0, 1.0, 0.0), 2, 5.0)],
/// };
/// let mut new = old.clone();
/// new.uavs[0].soc = 0.9;
/// new.stations[0].batteries = 1;
/// assert!(restricts(&new, &old));
/// assert!(!restricts(&old, &new), "more charge is no restriction");
/// ```
pub fn restricts(new: &Scenario, old: &Scenario) -> bool {
    let leg = |x: Option<f64>| x.unwrap_or(f64::INFINITY);
    new.min_soc >= old.min_soc
        && new.safety_margin_s >= old.safety_margin_s
        && leg(new.max_leg_to_station_s) <= leg(old.max_leg_to_station_s)
        && new.uavs.len() == old.uavs.len()
        && new.stations.len() == old.stations.len()
        && new
            .uavs
            .iter()
            .zip(&old.uavs)
            .all(|(a, b)| uav_restricts(a, b))
        && new
            .stations
            .iter()
            .zip(&old.stations)
            .all(|(a, b)| station_restricts(a, b))
}

fn uav_restricts(a: &Uav, b: &Uav) -> bool {
    let (ra, rb) = (&a.route, &b.route);
    a.id == b.id
        && a.soc <= b.soc
        && a.grounded == b.grounded
        && a.max_flight_time_s.to_bits() == b.max_flight_time_s.to_bits()
        && a.speed_mps.to_bits() == b.speed_mps.to_bits()
        && a.vertical == b.vertical
        && ra.points == rb.points
        && ra.speeds == rb.speeds
        && ra.holds.len() == rb.holds.len()
        && ra
            .holds
            .iter()
            .zip(&rb.holds)
            .all(|(x, y)| x.to_bits() == y.to_bits())
}

fn station_restricts(a: &Station, b: &Station) -> bool {
    a.id == b.id
        && a.position == b.position
        && a.swap_time_s.to_bits() == b.swap_time_s.to_bits()
        && a.batteries <= b.batteries
        && a.held_by == b.held_by
        && a.free_at_s >= b.free_at_s
}

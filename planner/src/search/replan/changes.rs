//! The small changes a live fleet brings between two replans, applied to a
//! scenario: what the incremental replan's tests and `planner bench
//! --replan` replan after.

use crate::model::{Scenario, Uav};

/// One small change of the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// UAV (index) `0`'s SoC lower by `1` (a fraction: 0.05 is 5 %).
    LowerSoc(usize, f64),
    /// UAV (index) reached its next route point: it is there now, with
    /// the SoC the leg used, and that point is its P0.
    Advance(usize),
    /// Station (index) has one charged pack less.
    LoseBattery(usize),
    /// Every UAV reached its next route point (as [`Change::Advance`]):
    /// what a live replan sees, the whole fleet a little further on.
    AdvanceAll,
    /// Nothing changed (a periodic replan).
    Nothing,
}

impl Change {
    /// A short name for tables: "soc -5 %", "waypoint on", "battery gone",
    /// "all waypoint on", "nothing".
    pub fn kind(&self) -> &'static str {
        match self {
            Change::LowerSoc(..) => "soc -5 %",
            Change::Advance(_) => "waypoint on",
            Change::LoseBattery(_) => "battery gone",
            Change::AdvanceAll => "all waypoint on",
            Change::Nothing => "nothing",
        }
    }

    /// `scn` after the change; `None` when it does not apply (no route
    /// left to advance on, no pack to lose, an index out of range).
    ///
    /// ```
    /// use planner::model::{Point, Scenario, Station, Uav};
    /// use planner::search::replan::Change;
    /// let pts = (0..4).map(|i| Point::new(i as f64 * 10.0, 0.0, 0.0)).collect();
    /// let scn = Scenario {
    ///     name: "t".into(), origin: None, min_soc: 0.2, safety_margin_s: 0.0,
    ///     max_leg_to_station_s: None,
    ///     uavs: vec![Uav::on_points(7, 1.0, 100.0, 1.0, pts)],
    ///     stations: vec![Station::free(201, Point::new(20.0, 1.0, 0.0), 1, 5.0)],
    /// };
    /// let on = Change::Advance(0).apply(&scn).unwrap();
    /// assert_eq!(on.uavs[0].route.points.len(), 3);
    /// assert!((on.uavs[0].soc - 0.9).abs() < 1e-12, "10 s of a 100 s pack");
    /// let low = Change::LowerSoc(0, 0.05).apply(&scn).unwrap();
    /// assert!((low.uavs[0].soc - 0.95).abs() < 1e-12);
    /// assert_eq!(Change::LoseBattery(0).apply(&scn).unwrap().stations[0].batteries, 0);
    /// ```
    pub fn apply(&self, scn: &Scenario) -> Option<Scenario> {
        let mut s = scn.clone();
        match *self {
            Change::LowerSoc(u, by) => {
                let u = s.uavs.get_mut(u)?;
                u.soc = (u.soc - by).max(0.0);
            }
            Change::Advance(u) => advance(s.uavs.get_mut(u)?)?,
            Change::AdvanceAll => {
                for u in &mut s.uavs {
                    advance(u)?;
                }
            }
            Change::LoseBattery(st) => {
                let st = s.stations.get_mut(st)?;
                st.batteries = st.batteries.checked_sub(1)?;
            }
            Change::Nothing => {}
        }
        Some(s)
    }
}

/// `u` at its P1 now, with the SoC the leg used; `None` when it has fewer
/// than two legs left.
fn advance(u: &mut Uav) -> Option<()> {
    if u.route.points.len() < 3 {
        return None;
    }
    let used = u.soc_use(u.leg_time(1));
    let r = &mut u.route;
    r.points.remove(0);
    r.seqs.remove(0);
    r.speeds.remove(0);
    r.holds.remove(0);
    // Now at what was P1: where it is, no item, no hold left.
    r.seqs[0] = None;
    r.holds[0] = 0.0;
    u.soc = (u.soc - used).max(0.0);
    u.grounded = false;
    Some(())
}

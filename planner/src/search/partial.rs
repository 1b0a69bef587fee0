//! The live planner's answer when the whole fleet has no plan: a plan for
//! the UAVs that can have one, the others left to the bridge's reserve
//! guard. Without it one UAV that no plan can cover (a pack draining
//! faster than configured, a station run empty) took every UAV's plan
//! away, and the whole fleet flew on the guard's last-moment choices.

use shared_types::PlanStatus;

use super::{Planner, Solution, relax};
use crate::model::Scenario;

/// Fleets up to this size are searched for the fewest UAVs to leave out
/// (one solve per UAV and step); larger ones leave out only the UAVs that
/// have no plan even with every station to themselves.
pub const GREEDY_MAX_UAVS: usize = 16;

/// `scn` solved by `planner`; when it is infeasible, solved again without
/// the UAVs that keep it so (first those with no plan even alone, then, for
/// fleets up to [`GREEDY_MAX_UAVS`], one at a time: the one whose leaving
/// out gives the cheapest plan, else the one needing most swaps). The
/// result is `Feasible` for the others, its `reason` naming the UAVs left
/// out and why the fleet had no plan; those UAVs have no swaps in it.
///
/// ```
/// use planner::model::{Point, Scenario, Station, Uav};
/// use planner::search::{Limits, Planner, partial::solve_leaving_out};
/// use shared_types::PlanStatus;
/// // UAV 1 flies 600 m on a 100 s pack (0.6 SoC at 1 m/s): it needs the
/// // station at 100 m; UAV 2 cannot reach any station above min SoC.
/// let line = |y: f64, n: usize| (0..=n).map(|i| Point::new(i as f64 * 100.0, y, 0.0)).collect();
/// let scn = Scenario {
///     name: "two".into(), origin: None, min_soc: 0.2, safety_margin_s: 0.0,
///     max_leg_to_station_s: None,
///     uavs: vec![
///         Uav::on_points(1, 10.0, 100.0, 0.7, line(0.0, 10)),
///         Uav::on_points(2, 10.0, 100.0, 0.25, line(5000.0, 10)),
///     ],
///     stations: vec![Station::free(201, Point::new(300.0, 50.0, 0.0), 2, 10.0)],
/// };
/// let mut p = Planner::new(Limits::default());
/// assert_eq!(p.solve(&scn).status, PlanStatus::Infeasible);
/// let sol = solve_leaving_out(&mut p, &scn);
/// assert_eq!(sol.status, PlanStatus::Feasible);
/// assert!(!sol.swaps[0].is_empty() && sol.swaps[1].is_empty());
/// assert!(sol.reason.unwrap().contains("UAV 2"));
/// ```
pub fn solve_leaving_out(planner: &mut Planner, scn: &Scenario) -> Solution {
    let full = planner.solve(scn);
    if full.status != PlanStatus::Infeasible || scn.uavs.len() < 2 {
        return full;
    }
    let why = full.reason.clone().unwrap_or_default();
    let tables = relax::relax(scn);
    let mut out: Vec<usize> = (0..scn.uavs.len())
        .filter(|&i| !tables[i].start_h.is_finite())
        .collect();
    loop {
        if out.len() >= scn.uavs.len() {
            return full;
        }
        let sub = without(scn, &out);
        let sol = planner.solve(&sub);
        if matches!(sol.status, PlanStatus::Optimal | PlanStatus::Feasible) {
            return mapped(scn, &out, sol, &why);
        }
        if sol.status != PlanStatus::Infeasible || scn.uavs.len() > GREEDY_MAX_UAVS {
            return full;
        }
        let kept: Vec<usize> = (0..scn.uavs.len()).filter(|i| !out.contains(i)).collect();
        let cheapest = kept
            .iter()
            .filter_map(|&i| {
                let mut o = out.clone();
                o.push(i);
                let s = planner.solve(&without(scn, &o));
                matches!(s.status, PlanStatus::Optimal | PlanStatus::Feasible)
                    .then_some((i, s.energy))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        let next = cheapest.or_else(|| {
            kept.iter()
                .copied()
                .max_by_key(|&i| (tables[i].start_swaps, std::cmp::Reverse(i)))
        });
        match next {
            Some(i) => out.push(i),
            None => return full,
        }
    }
}

/// `scn` without the UAVs at indices `out`.
fn without(scn: &Scenario, out: &[usize]) -> Scenario {
    Scenario {
        uavs: scn
            .uavs
            .iter()
            .enumerate()
            .filter(|(i, _)| !out.contains(i))
            .map(|(_, u)| u.clone())
            .collect(),
        ..scn.clone()
    }
}

/// The plan of the UAVs kept, in `scn`'s UAV order (none for those out).
fn mapped(scn: &Scenario, out: &[usize], sol: Solution, why: &str) -> Solution {
    let mut kept = sol.swaps.into_iter();
    let swaps = (0..scn.uavs.len())
        .map(|i| {
            if out.contains(&i) {
                Vec::new()
            } else {
                kept.next().unwrap_or_default()
            }
        })
        .collect();
    let ids: Vec<String> = out
        .iter()
        .map(|&i| format!("UAV {}", scn.uavs[i].id))
        .collect();
    Solution {
        status: PlanStatus::Feasible,
        swaps,
        energy: sol.energy,
        bound: sol.bound,
        reason: Some(format!(
            "planned without {} (left to the reserve guard): the whole fleet has no plan: {why}",
            ids.join(", ")
        )),
        stats: sol.stats,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Point, Station, Uav};
    use crate::search::Limits;

    fn line(y: f64, n: usize) -> Vec<Point> {
        (0..=n)
            .map(|i| Point::new(i as f64 * 100.0, y, 0.0))
            .collect()
    }

    /// Two UAVs that each need the station's one pack: each alone has a
    /// plan, together none. One is left out, the other planned.
    #[test]
    fn uavs_competing_for_one_pack_leave_one_out() {
        let scn = Scenario {
            name: "one pack".into(),
            origin: None,
            min_soc: 0.2,
            safety_margin_s: 0.0,
            max_leg_to_station_s: None,
            uavs: vec![
                Uav::on_points(1, 10.0, 100.0, 0.7, line(0.0, 10)),
                Uav::on_points(2, 10.0, 100.0, 0.7, line(100.0, 10)),
            ],
            stations: vec![Station::free(201, Point::new(300.0, 50.0, 0.0), 1, 10.0)],
        };
        let mut p = Planner::new(Limits::default());
        assert_eq!(p.solve(&scn).status, PlanStatus::Infeasible);
        let sol = solve_leaving_out(&mut p, &scn);
        assert_eq!(sol.status, PlanStatus::Feasible, "{:?}", sol.reason);
        let planned: Vec<bool> = sol.swaps.iter().map(|s| !s.is_empty()).collect();
        assert_eq!(planned.iter().filter(|x| **x).count(), 1, "{planned:?}");
        let (v, _) = crate::model::validate(
            &without(&scn, &[planned.iter().position(|x| !x).unwrap()]),
            &sol.swaps
                .iter()
                .filter(|s| !s.is_empty())
                .cloned()
                .collect::<Vec<_>>(),
        );
        assert!(v.is_empty(), "{v:?}");
        // A fleet with a plan is solved as it is.
        let mut ok = scn.clone();
        ok.stations
            .push(Station::free(202, Point::new(300.0, 150.0, 0.0), 1, 10.0));
        let full = p.solve(&ok);
        assert_eq!(full.status, PlanStatus::Optimal);
        let sol = solve_leaving_out(&mut p, &ok);
        assert_eq!((sol.status, sol.swaps), (full.status, full.swaps));
    }
}

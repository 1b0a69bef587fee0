//! The incremental replan against the cold solve, checked by the model.

use std::path::PathBuf;

use shared_types::PlanStatus;

use super::*;
use crate::generate::{RandomParams, random};
use crate::model::{Point, Station, Uav, simulate};
use crate::scenario::{MissionSource, build};
use crate::search::{Limits, Planner};

fn shared_dir() -> PathBuf {
    std::env::var_os("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn park_px4() -> Scenario {
    let path = shared_dir().join("scenarios/park/park-px4.toml");
    crate::scenario::load(&path).expect("park-px4 (set DRONEPORT_SHARED)")
}

fn random_small(seed: u64) -> Scenario {
    let p = RandomParams {
        seed,
        uavs: 4,
        waypoints: 30,
        stations: 3,
        ..RandomParams::default()
    };
    let file = random(&p).unwrap();
    build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap()
}

/// A plan per UAV: `(k, station index)`.
type Swaps = Vec<Vec<(usize, usize)>>;

fn no_freeze() -> Freeze {
    Freeze::default()
}

/// The model's verdict on a solution: no violation, and its energy.
fn checked(scn: &Scenario, sol: &Solution) -> f64 {
    let (v, traces) = validate(scn, &sol.swaps);
    assert!(v.is_empty(), "{v:?}");
    traces
        .unwrap()
        .iter()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum()
}

/// Every kind of small change on each UAV and station of `base`.
fn changes(base: &Scenario) -> Vec<Change> {
    let mut out = Vec::new();
    for u in 0..base.uavs.len() {
        out.push(Change::LowerSoc(u, 0.05));
        out.push(Change::Advance(u));
    }
    for s in 0..base.stations.len() {
        out.push(Change::LoseBattery(s));
    }
    out
}

/// After each small change, replanned from the plan of `base`: the same
/// optimal energy as a cold solve of the changed scenario (or the same
/// verdict when it has no plan), and a plan the model accepts.
fn same_as_cold(base: &Scenario) {
    let mut r = Replanner::new(Limits::default());
    let (first, _) = r.replan(base, None, &no_freeze());
    assert_eq!(first.status, PlanStatus::Optimal, "{:?}", first.reason);
    let last = LastPlan::new(base, &first.swaps);
    let mut warm = 0;
    for c in changes(base) {
        let Some(scn) = c.apply(base) else { continue };
        let cold = Planner::new(Limits::default()).solve(&scn);
        // The replanner's cache holds the base's tables.
        r.cache.update(base);
        let (sol, stats) = r.replan(&scn, Some(&last), &no_freeze());
        assert_eq!(sol.status, cold.status, "{c:?}: {:?}", sol.reason);
        if cold.status != PlanStatus::Optimal {
            continue;
        }
        let e = checked(&scn, &sol);
        assert!(
            (e - cold.energy).abs() < 1e-6,
            "{c:?}: {e} vs {}",
            cold.energy
        );
        assert!(stats.relaxed <= 1, "{c:?}: {stats:?}");
        warm += usize::from(!stats.cold);
    }
    assert!(warm > 0, "no replan was incremental");
}

#[test]
fn incremental_equals_cold_on_park_px4() {
    same_as_cold(&park_px4());
}

#[test]
fn incremental_equals_cold_on_small_random_instances() {
    for seed in 1..=4 {
        same_as_cold(&random_small(seed));
    }
}

#[test]
fn nothing_changed_means_no_churn() {
    for scn in [park_px4(), random_small(1)] {
        let mut r = Replanner::new(Limits::default());
        let (first, _) = r.replan(&scn, None, &no_freeze());
        let last = LastPlan::new(&scn, &first.swaps).with_bound(&scn, first.bound);
        let (again, stats) = r.replan(&scn, Some(&last), &no_freeze());
        assert_eq!(again.swaps, first.swaps);
        assert_eq!(again.status, PlanStatus::Optimal);
        assert_eq!(again.stats.expanded, 0, "the last proof holds: no search");
        assert_eq!(
            stats,
            ReplanStats {
                relaxed: 0,
                ..ReplanStats::default()
            }
        );
    }
}

/// The plan `sol` with its earliest swap moved to another Pk or station
/// the model accepts (dearer or equal): a valid plan that is not the optimum.
fn moved_first_swap(scn: &Scenario, sol: &Solution) -> Option<(Swaps, usize)> {
    let (u, i) = (0..scn.uavs.len())
        .flat_map(|u| (0..sol.swaps[u].len()).map(move |i| (u, i)))
        .min_by(|a, b| {
            let d = |&(u, i): &(usize, usize)| simulate(scn, u, &sol.swaps[u]).swaps[i].depart_s;
            d(a).total_cmp(&d(b))
        })?;
    let t = crate::search::relax::relax_uav(scn, u);
    t.options.iter().find_map(|o| {
        let mut plan = sol.swaps.clone();
        plan[u][i] = (o.k as usize, o.station as usize);
        let moved = plan[u][i] != sol.swaps[u][i];
        (moved && validate(scn, &plan).0.is_empty()).then_some((plan, u))
    })
}

/// A swap leaving within the commit horizon stays, even where moving it
/// would be cheaper; with no horizon the same replan moves it.
#[test]
fn swaps_within_the_horizon_stay() {
    let mut tried = 0;
    for scn in [
        park_px4(),
        random_small(1),
        random_small(2),
        random_small(3),
    ] {
        let sol = Planner::new(Limits::default()).solve(&scn);
        let Some((plan, u)) = moved_first_swap(&scn, &sol) else {
            continue;
        };
        tried += 1;
        let last = LastPlan::new(&scn, &plan);
        let depart = simulate(&scn, u, &plan[u]).swaps[0].depart_s;
        let mut r = Replanner::new(Limits::default());
        let freeze = Freeze {
            horizon_s: depart + 1.0,
            under_way: Vec::new(),
        };
        let (kept, stats) = r.replan(&scn, Some(&last), &freeze);
        checked(&scn, &kept);
        assert!(stats.frozen >= 1 && !stats.cold, "{stats:?}");
        assert_eq!(kept.swaps[u], plan[u], "the frozen UAV keeps its swaps");
        assert!(kept.energy >= sol.energy - 1e-9);
        let (free, st) = r.replan(&scn, Some(&last), &no_freeze());
        let e = checked(&scn, &free);
        assert!(
            (e - sol.energy).abs() < 1e-9,
            "{} {e} vs {} {:?} {st:?}",
            scn.name,
            sol.energy,
            free.status
        );
    }
    assert!(tried > 0, "no instance had a movable swap");
}

/// Two stations at the same distance: either plan is optimal. Whichever
/// the last plan had stays, replan after replan.
#[test]
fn equal_energy_plans_do_not_flip() {
    let line = (0..=4)
        .map(|i| Point::new(i as f64 * 30.0, 0.0, 0.0))
        .collect();
    let scn = Scenario {
        name: "tie".into(),
        origin: None,
        min_soc: 0.2,
        safety_margin_s: 0.0,
        max_leg_to_station_s: None,
        uavs: vec![Uav::on_points(1, 1.0, 100.0, 1.0, line)],
        stations: vec![
            Station::free(201, Point::new(60.0, 5.0, 0.0), 2, 10.0),
            Station::free(202, Point::new(60.0, -5.0, 0.0), 2, 10.0),
        ],
    };
    let cold = Planner::new(Limits::default()).solve(&scn);
    assert_eq!(cold.status, PlanStatus::Optimal);
    let mut r = Replanner::new(Limits::default());
    for plan in [cold.swaps.clone(), vec![vec![(2, 1 - cold.swaps[0][0].1)]]] {
        let e = checked(
            &scn,
            &Solution {
                swaps: plan.clone(),
                ..cold.clone()
            },
        );
        assert!((e - cold.energy).abs() < 1e-12, "an equal plan");
        let mut last = LastPlan::new(&scn, &plan);
        for step in 0..3 {
            let (sol, stats) = r.replan(&scn, Some(&last), &no_freeze());
            assert_eq!(sol.swaps, plan, "step {step}");
            assert_eq!((sol.status, stats.churn), (PlanStatus::Optimal, 0));
            last = LastPlan::new(&scn, &sol.swaps);
        }
    }
}

/// A swap under way is the UAV's swap from where it is now.
#[test]
fn a_swap_under_way_stays() {
    let scn = random_small(2);
    let mut r = Replanner::new(Limits::default());
    let (first, _) = r.replan(&scn, None, &no_freeze());
    let last = LastPlan::new(&scn, &first.swaps);
    let u = 0;
    let t = crate::search::relax::relax_uav(&scn, u);
    // Some station it can fly to from P0 and still finish.
    let Some(si) = (0..scn.stations.len()).find(|&s| {
        let mut plan = first.swaps.clone();
        plan[u].retain(|&(k, _)| k != 0);
        plan[u].insert(0, (0, s));
        t.options
            .iter()
            .any(|o| o.k == 0 && o.station as usize == s)
            && validate(&scn, &plan).0.is_empty()
    }) else {
        return;
    };
    let freeze = Freeze {
        horizon_s: 0.0,
        under_way: vec![UnderWay {
            uav: scn.uavs[u].id,
            station: scn.stations[si].id,
        }],
    };
    let (sol, stats) = r.replan(&scn, Some(&last), &freeze);
    checked(&scn, &sol);
    assert!(!stats.cold && stats.frozen >= 1, "{stats:?}");
    assert_eq!(sol.swaps[u].first(), Some(&(0, si)));
}

/// Less charge or fewer packs restrict a scenario (the last bound holds);
/// a UAV further on does not.
#[test]
fn only_restrictions_keep_the_last_bound() {
    let base = random_small(1);
    for (c, keeps) in [
        (Change::LowerSoc(0, 0.05), true),
        (Change::LoseBattery(1), true),
        (Change::Nothing, true),
        (Change::Advance(0), false),
    ] {
        let scn = c.apply(&base).unwrap();
        assert_eq!(restricts(&scn, &base), keeps, "{c:?}");
    }
    let mut more = base.clone();
    more.stations[0].batteries += 1;
    assert!(!restricts(&more, &base), "a pack more");
}

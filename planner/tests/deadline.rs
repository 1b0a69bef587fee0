//! The deadline: a solve stopped by its clock returns the best plan found
//! and a proven bound, and more time never gives a worse plan or a lower
//! bound. Clocks here expire after a set number of checks, so every run
//! is the same whatever the machine's load. And each run keeps to its own
//! node budget, which the driver's phases rely on to leave time for the
//! next phase.

use planner::generate::{RandomParams, random};
use planner::model::{Scenario, validate};
use planner::scenario::{MissionSource, build};
use planner::search::relax::relax;
use planner::search::{CLOCK_EVERY, Limits, Never, Planner, Search, Solution};
use shared_types::PlanStatus;

fn random_fleet(seed: u64, uavs: usize, waypoints: usize) -> Scenario {
    let p = RandomParams {
        seed,
        uavs,
        waypoints,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    build(&file, "random".as_ref(), MissionSource::Memory(&[]), "r").expect("valid")
}

/// Solve with a clock that expires at its `checks`-th question.
fn solve_for(scn: &Scenario, checks: u64) -> Solution {
    let mut asked = 0u64;
    let mut clock = || {
        asked += 1;
        asked >= checks
    };
    Planner::new(Limits::default()).solve_until(scn, &mut clock)
}

#[test]
fn on_expiry_the_best_plan_found_comes_with_its_proven_bound() {
    let scn = random_fleet(1, 16, 50);
    let sol = solve_for(&scn, 40);
    assert!(sol.stats.timed_out);
    assert_eq!(sol.status, PlanStatus::Feasible, "{:?}", sol.reason);
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    assert!(sol.bound.is_finite() && sol.bound > 0.0);
    assert!(sol.bound <= sol.energy, "{} > {}", sol.bound, sol.energy);
    // The clock stopped it: it was asked every CLOCK_EVERY steps only.
    assert!(sol.stats.expanded <= 40 * u64::from(CLOCK_EVERY) + 1);
}

#[test]
fn bounds_on_expiry_are_below_the_optimum() {
    // A fleet small enough to solve to optimality, stopped early and late.
    let scn = random_fleet(4, 8, 50);
    let opt = Planner::new(Limits::default()).solve(&scn);
    assert_eq!(opt.status, PlanStatus::Optimal);
    let mut stopped_with_a_plan = 0;
    for checks in [1, 2, 5, 10, 20, 50, 100] {
        let sol = solve_for(&scn, checks);
        assert!(
            sol.bound <= opt.energy + 1e-9,
            "{checks}: bound above the optimum"
        );
        if sol.stats.timed_out && sol.status == PlanStatus::Feasible {
            stopped_with_a_plan += 1;
            assert!(
                sol.energy >= opt.energy - 1e-9,
                "{checks}: below the optimum"
            );
        }
    }
    assert!(
        stopped_with_a_plan > 0,
        "no run stopped with a plan: test nothing"
    );
}

#[test]
fn more_time_never_gives_a_worse_plan_or_a_lower_bound() {
    let scn = random_fleet(2, 16, 50);
    let mut last: Option<Solution> = None;
    for checks in [2, 10, 40, 200, 1000, 5000] {
        let sol = solve_for(&scn, checks);
        if let Some(prev) = &last {
            assert!(sol.energy <= prev.energy + 1e-9, "{checks}: energy rose");
            assert!(sol.bound >= prev.bound - 1e-9, "{checks}: bound fell");
        }
        if sol.status != PlanStatus::Unsolved {
            assert!(sol.bound <= sol.energy + 1e-9);
        }
        last = Some(sol);
    }
}

#[test]
fn expiry_before_any_plan_is_unsolved_and_says_so() {
    let scn = random_fleet(1, 16, 50);
    let sol = solve_for(&scn, 1);
    assert_eq!(sol.status, PlanStatus::Unsolved);
    assert!(sol.stats.timed_out);
    let why = sol.reason.unwrap();
    assert!(why.contains("raise --time-limit-ms"), "{why}");
    assert!(sol.bound.is_finite(), "a bound even without a plan");
}

#[test]
fn a_clock_that_never_expires_changes_nothing() {
    let scn = random_fleet(3, 6, 50);
    let a = Planner::new(Limits::default()).solve(&scn);
    let b = Planner::new(Limits::default()).solve_until(&scn, &mut Never);
    assert!(!a.stats.timed_out && !b.stats.timed_out);
    assert_eq!((a.status, &a.swaps), (b.status, &b.swaps));
    assert_eq!(a.status, PlanStatus::Optimal);
}

#[test]
fn a_search_that_finishes_in_time_is_not_timed_out() {
    // The same small fleet, a clock far beyond what it needs.
    let scn = random_fleet(3, 6, 50);
    let sol = solve_for(&scn, u64::MAX);
    assert!(!sol.stats.timed_out);
    assert_eq!(sol.status, PlanStatus::Optimal);
}

#[test]
fn a_run_keeps_to_its_own_node_budget_within_the_reserve() {
    let scn = random_fleet(1, 16, 50);
    let tables = relax(&scn);
    let mut search = Search::default();
    search.prepare(&scn, &tables, &Limits::default());
    let small = Limits {
        max_nodes: 100,
        dive_steps: 0,
        ..Limits::default()
    };
    let r = search.run(&scn, &tables, &small);
    assert!(!r.complete && !r.timed_out, "stopped by its budget");
    // 100 nodes (each with its open-list entry and stored lookahead) and
    // the root's lookahead, not the 64 MiB reserved.
    assert!(
        r.peak_bytes < 100 * Limits::BYTES_PER_NODE + 4096,
        "{} bytes",
        r.peak_bytes
    );
}

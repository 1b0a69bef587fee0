//! The incremental lookahead ([`super::looks`]) against the bound computed
//! from scratch: every child the searches below bound is checked bit for
//! bit ([`Scratch::verify_child`](super::Scratch)), through every phase of a
//! solve (construction, dive, re-planning groups with fixed windows, A*).

use super::Limits;
use crate::generate::survey::{StationLayout, SurveyParams, survey_scenario};
use crate::generate::{RandomParams, random};
use crate::model::Scenario;
use crate::scenario::{MissionSource, build};
use crate::search::{Planner, Solution};

fn random_fleet(seed: u64, uavs: usize, waypoints: usize, stations: usize) -> Scenario {
    let p = RandomParams {
        seed,
        uavs,
        waypoints,
        stations,
        ..RandomParams::default()
    };
    let file = random(&p).unwrap();
    build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap()
}

fn survey_fleet(uavs: usize) -> Scenario {
    survey_scenario(&SurveyParams {
        name: "s".into(),
        uavs,
        stations: uavs / 2,
        batteries: 8,
        station_layout: StationLayout::Between,
        waypoint_every_m: Some(9.0),
        ..SurveyParams::default()
    })
    .unwrap()
}

/// What a checked solve counted.
struct Counts {
    /// Children whose incremental bound was checked.
    checked: u64,
    /// Parents bounded from scratch (last run), UAVs rescanned (last run),
    /// children that found the arena full (last run).
    scratch: u64,
    rescans: u64,
    unstored: u64,
}

/// Solve with every incremental bound checked against the full rescan;
/// `cap` limits the look arena.
fn solve_checked(scn: &Scenario, limits: Limits, cap: Option<usize>) -> (Solution, Counts) {
    let mut planner = Planner::new(limits);
    planner.search.sc.verify = true;
    planner.search.sc.looks.cap_for_tests = cap;
    let sol = planner.solve(scn);
    assert!(
        sol.bound <= sol.energy + 1e-9,
        "{} > {}",
        sol.bound,
        sol.energy
    );
    let sc = &planner.search.sc;
    let counts = Counts {
        checked: sc.verified,
        scratch: sc.looks.scratch_bounds,
        rescans: sc.looks.rescans,
        unstored: sc.looks.unstored,
    };
    (sol, counts)
}

#[test]
fn incremental_lookahead_equals_the_full_rescan_on_congested_fleets() {
    let limits = Limits {
        max_nodes: 20_000,
        dive_steps: 2_000,
        ..Limits::default()
    };
    let mut rescans = 0;
    for seed in 1..=4 {
        let scn = random_fleet(seed, 6, 50, 5);
        let (_, c) = solve_checked(&scn, limits, None);
        assert!(c.checked > 0, "seed {seed}: nothing checked");
        rescans += c.rescans;
    }
    // Congested stations: candidates are taken away, and scans resumed.
    assert!(rescans > 0);
}

#[test]
fn incremental_lookahead_equals_the_full_rescan_at_a_short_scan_limit() {
    // A scan limit of 3 candidates: the lookahead often stops at the limit,
    // and resumed scans must stop where a scan from the start would.
    let limits = Limits {
        max_nodes: 10_000,
        dive_steps: 1_000,
        lookahead_scan: 3,
        ..Limits::default()
    };
    for seed in [1, 5] {
        let (_, c) = solve_checked(&random_fleet(seed, 8, 50, 5), limits, None);
        assert!(c.checked > 0);
    }
}

#[test]
fn incremental_lookahead_equals_the_full_rescan_on_a_survey() {
    let limits = Limits {
        max_nodes: 10_000,
        dive_steps: 1_000,
        ..Limits::default()
    };
    let (_, c) = solve_checked(&survey_fleet(8), limits, None);
    assert!(c.checked > 0 && c.unstored == 0);
    // The point of it: a parent's looks are read off its chain, not
    // bounded again (the root and the re-planned groups' roots are).
    assert!(c.scratch <= 2, "{} parents bounded from scratch", c.scratch);
}

#[test]
fn a_full_look_arena_gives_the_same_plan_and_bound() {
    // Room for the root and a few hundred looks: most nodes store none and
    // are bounded from scratch, their children storing all their looks.
    let limits = Limits {
        max_nodes: 5_000,
        dive_steps: 500,
        ..Limits::default()
    };
    let scn = random_fleet(3, 6, 50, 5);
    let (whole, _) = solve_checked(&scn, limits, None);
    let (cut, c) = solve_checked(&scn, limits, Some(300));
    assert!(
        c.unstored > 0 && c.scratch > 10,
        "{} {}",
        c.unstored,
        c.scratch
    );
    assert_eq!(whole.swaps, cut.swaps);
    assert_eq!(whole.energy.to_bits(), cut.energy.to_bits());
    assert_eq!(whole.bound.to_bits(), cut.bound.to_bits());
    assert_eq!(whole.stats.expanded, cut.stats.expanded);
}

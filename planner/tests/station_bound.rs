//! The station-aware bound (`search::bound`, issue 11 item 3) is a lower
//! bound: never above the optimum the exact search proves, on many small
//! congested random fleets and on the shared park scenarios; and it sees
//! the stations: on congested fleets it is strictly above the bound the
//! search had before it (the per-UAV relaxation with the joint A*'s
//! one-step lookahead at the root).

use std::path::PathBuf;

use planner::generate::{RandomParams, random};
use planner::model::Scenario;
use planner::scenario::{MissionSource, build, load};
use planner::search::bound::{Budget, station_bound};
use planner::search::relax::relax;
use planner::search::{Limits, Never, Planner, Search};
use shared_types::PlanStatus;

/// FORMAT.md's tolerance on energies.
const EPS: f64 = 1e-9;

fn shared_dir() -> PathBuf {
    std::env::var_os("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

/// The proven optimum, or None when the exact search did not settle it
/// (infeasible, or its node budget ran out).
fn optimum(scn: &Scenario) -> Option<f64> {
    let limits = Limits {
        max_nodes: 300_000,
        ..Limits::default()
    };
    let sol = Planner::new(limits).solve(scn);
    (sol.status == PlanStatus::Optimal).then_some(sol.energy)
}

/// The bound of the search before the station bound: the root of the joint
/// A* (per-UAV relaxation plus its one-step lookahead).
fn root_bound(scn: &Scenario) -> f64 {
    let tables = relax(scn);
    let limits = Limits {
        max_nodes: 1,
        dive_steps: 0,
        ..Limits::default()
    };
    let mut search = Search::default();
    search.prepare(scn, &tables, &limits);
    search.run(scn, &tables, &limits).bound
}

fn station(scn: &Scenario) -> f64 {
    let tables = relax(scn);
    let budget = Budget {
        iterations: 150,
        ..Budget::default()
    };
    station_bound(scn, &tables, f64::INFINITY, budget, &mut Never).bound
}

#[test]
fn never_above_the_optimum_on_congested_random_fleets_and_above_the_old_bound() {
    let (mut settled, mut raised) = (0, 0);
    for seed in 1..=40u64 {
        let p = RandomParams {
            seed,
            uavs: 2 + (seed % 5) as usize,
            waypoints: 12 + (seed % 4) as usize * 4,
            stations: 1 + (seed % 2) as usize,
            batteries: 5 + (seed % 4) as u32,
            ..RandomParams::default()
        };
        let Ok(file) = random(&p) else { continue };
        let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
        let Some(opt) = optimum(&scn) else { continue };
        settled += 1;
        let (old, new) = (root_bound(&scn), station(&scn));
        assert!(
            new <= opt + EPS,
            "seed {seed} ({p:?}): station bound {new} above the optimum {opt}"
        );
        if new > old + 1e-6 {
            raised += 1;
        }
    }
    // A bound that did nothing (or only repeated the relaxation) fails here.
    assert!(settled >= 20, "only {settled} instances settled");
    assert!(
        raised * 2 >= settled,
        "the station bound rose above the old bound on {raised} of {settled}"
    );
}

#[test]
fn never_above_the_optimum_on_the_shared_scenarios() {
    for name in [
        "park/park.toml",
        "park/park-px4.toml",
        "park-paper/park-paper.toml",
    ] {
        let path = shared_dir().join("scenarios").join(name);
        let scn = load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let opt = optimum(&scn).expect("the park scenarios are solved to optimality");
        let new = station(&scn);
        assert!(new <= opt + EPS, "{name}: station bound {new} above {opt}");
        assert!(new.is_finite(), "{name}: {new}");
    }
}

#[test]
fn the_planner_reports_the_station_bound_when_the_search_cannot_close_the_gap() {
    // Congested: 16 UAVs on 5 stations; a node budget far too small to
    // close the gap, and no time limit, so the bound runs its iterations.
    let p = RandomParams {
        seed: 1,
        uavs: 16,
        waypoints: 50,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generated");
    let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    let limits = Limits {
        max_nodes: 20_000,
        dive_steps: 2_000,
        ..Limits::default()
    };
    let sol = Planner::new(limits).solve(&scn);
    assert_eq!(sol.status, PlanStatus::Feasible);
    let old = root_bound(&scn);
    assert!(sol.bound <= sol.energy + EPS);
    // The search alone proves little more than its root here; the station
    // bound proves much more (2.19-2.41 against 1.60-1.7 in a few hundred
    // iterations: BENCHMARKS.md, "Station-aware bound").
    assert!(
        sol.bound > old * 1.2,
        "bound {} against the root's {old}",
        sol.bound
    );
}

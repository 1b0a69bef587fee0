//! The constructive first plan (`search::construct`): valid on fleets the
//! joint search alone found no plan for, checked by the model and by the
//! independent `check_plan.py`; and the planner, stopped by a clock after a
//! set number of checks (never by wall time), returns that plan instead of
//! "unsolved".

use std::path::PathBuf;
use std::process::Command;

use planner::generate::{RandomParams, random};
use planner::model::{Scenario, validate};
use planner::report::plan_file;
use planner::scenario::{MissionSource, ScenarioFile, build, to_toml};
use planner::search::construct::{Budget, construct};
use planner::search::relax::relax;
use planner::search::{Limits, Never, Planner, Solution, SolveStats, UavTable};
use shared_types::PlanStatus;

fn random_fleet(
    seed: u64,
    uavs: usize,
    waypoints: usize,
    stations: usize,
) -> (ScenarioFile, Scenario) {
    let p = RandomParams {
        seed,
        uavs,
        waypoints,
        stations,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "random".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    (file, scn)
}

fn as_swaps(tables: &[UavTable], plan: &[Vec<u32>]) -> Vec<Vec<(usize, usize)>> {
    plan.iter()
        .enumerate()
        .map(|(u, p)| {
            p.iter()
                .map(|&o| {
                    let o = &tables[u].options[o as usize];
                    (o.k as usize, o.station as usize)
                })
                .collect()
        })
        .collect()
}

fn shared_dir() -> PathBuf {
    std::env::var_os("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

/// Write the scenario and `sol` as FORMAT.md files and run the independent
/// checker on them: (exit code, its output).
fn check_plan_py(file: &ScenarioFile, scn: &Scenario, sol: &Solution) -> (i32, String) {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario = dir.path().join("fleet.toml");
    let plan = dir.path().join("fleet.json");
    std::fs::write(&scenario, to_toml(file)).expect("write scenario");
    let json = serde_json::to_string_pretty(&plan_file(scn, sol)).expect("plan json");
    std::fs::write(&plan, json).expect("write plan");
    let script = shared_dir().join("tools/check_plan.py");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(python)
        .arg(&script)
        .arg(&scenario)
        .arg(&plan)
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", script.display()));
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code().unwrap_or(-1), text)
}

/// The constructed plan of a fleet, checked by the model and by
/// `check_plan.py`; its energy.
fn constructed_plan_is_valid(uavs: usize, waypoints: usize, stations: usize) -> f64 {
    let (file, scn) = random_fleet(1, uavs, waypoints, stations);
    let tables = relax(&scn);
    let (plan, effort) = construct(&scn, &tables, Budget::default(), &mut Never);
    let plan = plan.unwrap_or_else(|| panic!("{uavs} UAVs: no plan constructed ({effort:?})"));
    let swaps = as_swaps(&tables, &plan);
    let (violations, traces) = validate(&scn, &swaps);
    assert!(violations.is_empty(), "{uavs} UAVs: {violations:?}");
    let energy: f64 = traces
        .iter()
        .flatten()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum();
    let count: usize = swaps.iter().map(Vec::len).sum();
    assert!(count >= uavs, "every UAV of this family needs a swap");
    let bound: f64 = tables.iter().map(|t| t.start_h).sum();
    assert!(
        energy >= bound - 1e-9,
        "below the relaxation: {energy} < {bound}"
    );
    let sol = Solution {
        status: PlanStatus::Feasible,
        swaps,
        energy,
        bound,
        reason: None,
        stats: SolveStats::default(),
    };
    let (code, out) = check_plan_py(&file, &scn, &sol);
    assert_eq!(code, 0, "{uavs} UAVs: check_plan.py: {out}");
    energy
}

#[test]
fn constructed_plan_of_32_uavs_is_valid() {
    constructed_plan_is_valid(32, 200, 10);
}

#[test]
fn constructed_plan_of_64_uavs_is_valid() {
    // One station per two UAVs; with 16 the family is too congested for
    // the construction (and for the joint search: no plan in 10 s).
    constructed_plan_is_valid(64, 300, 32);
}

#[test]
fn constructed_plan_of_128_uavs_is_valid() {
    // 54 stations: the generator's most.
    constructed_plan_is_valid(128, 500, 54);
}

#[test]
fn the_planner_has_a_plan_for_64_uavs_after_a_few_clock_checks() {
    let (file, scn) = random_fleet(1, 64, 300, 32);
    let mut asked = 0u32;
    let mut clock = || {
        asked += 1;
        asked >= 2_000 // 32 000 search steps at most
    };
    let sol = Planner::new(Limits::default()).solve_until(&scn, &mut clock);
    assert_eq!(sol.status, PlanStatus::Feasible, "{:?}", sol.reason);
    assert!(sol.stats.constructed && sol.stats.first_plan_ms.is_some());
    assert!(sol.bound.is_finite() && sol.bound > 0.0 && sol.bound <= sol.energy);
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    let (code, out) = check_plan_py(&file, &scn, &sol);
    assert_eq!(code, 0, "check_plan.py: {out}");
}

#[test]
fn the_planner_has_a_plan_for_64_uavs_within_a_small_node_budget() {
    // No clock at all: a 2 000-node arena is the only limit.
    let (_, scn) = random_fleet(2, 64, 300, 32);
    let limits = Limits {
        max_nodes: 2_000,
        dive_steps: 100,
        ..Limits::default()
    };
    let sol = Planner::new(limits).solve(&scn);
    assert!(
        matches!(sol.status, PlanStatus::Feasible | PlanStatus::Optimal),
        "{:?}: {:?}",
        sol.status,
        sol.reason
    );
    assert!(sol.stats.constructed);
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
}

#[test]
fn improvement_never_makes_the_constructed_plan_worse() {
    // The planner's final plan costs at most what the construction found.
    let built = constructed_plan_is_valid(32, 200, 10);
    let (_, scn) = random_fleet(1, 32, 200, 10);
    let mut asked = 0u32;
    let mut clock = || {
        asked += 1;
        asked >= 5_000
    };
    let sol = Planner::new(Limits::default()).solve_until(&scn, &mut clock);
    assert!(sol.energy <= built + 1e-9, "{} > {built}", sol.energy);
}

/// Two UAVs on parallel lines 10 m apart, one station between them at
/// P2: each can swap only there, from P2, arriving at the same time.
const TWO_FOR_ONE_PAD: &str = r#"
    frame = "local"
    [planner]
    min_soc = 0.2
    safety_margin_s = 5.0
    [[uav]]
    id = 1
    speed_mps = 1.0
    max_flight_time_s = 100.0
    soc = 1.0
    position = [0.0, 0.0, 0.0]
    waypoints = [[30.0, 0.0, 0.0], [60.0, 0.0, 0.0], [90.0, 0.0, 0.0], [120.0, 0.0, 0.0]]
    [[uav]]
    id = 2
    speed_mps = 1.0
    max_flight_time_s = 100.0
    soc = 1.0
    position = [0.0, 10.0, 0.0]
    waypoints = [[30.0, 10.0, 0.0], [60.0, 10.0, 0.0], [90.0, 10.0, 0.0], [120.0, 10.0, 0.0]]
    [[station]]
    id = 201
    position = [60.0, 5.0, 0.0]
    batteries = 2
    swap_time_s = 10.0
"#;

fn scenario(text: &str) -> Scenario {
    planner::scenario::from_toml(text, "t.toml".as_ref(), ".".as_ref(), "t").expect("valid")
}

#[test]
fn no_plan_when_the_only_windows_clash() {
    let scn = scenario(TWO_FOR_ONE_PAD);
    let tables = relax(&scn);
    let (plan, effort) = construct(&scn, &tables, Budget::default(), &mut Never);
    assert!(plan.is_none() && !effort.timed_out);
    // The exact search agrees: no plan exists.
    let sol = Planner::new(Limits::default()).solve(&scn);
    assert_eq!(sol.status, PlanStatus::Infeasible, "{:?}", sol.reason);
}

#[test]
fn the_second_uav_takes_the_other_station_and_the_search_mends_it() {
    // A second station 5 m below UAV 1's line (15 m from UAV 2's): UAV 1
    // decides first (equal deadlines, scenario order) and takes 201 (5 m,
    // the tie to 202 broken by station order); UAV 2 must go to 202, its
    // witness renewed by the forward check.
    let text = TWO_FOR_ONE_PAD.to_string()
        + r#"
    [[station]]
    id = 202
    position = [60.0, -5.0, 0.0]
    batteries = 1
    swap_time_s = 10.0
"#;
    let scn = scenario(&text);
    let tables = relax(&scn);
    let (plan, _) = construct(&scn, &tables, Budget::default(), &mut Never);
    let swaps = as_swaps(&tables, &plan.expect("a plan"));
    let (violations, _) = validate(&scn, &swaps);
    assert!(violations.is_empty(), "{violations:?}");
    assert_eq!(swaps, vec![vec![(2, 0)], vec![(2, 1)]]);
    // Greedy: 0.1 + 0.3. The optimum sends UAV 1 to 202 (as near for it)
    // and UAV 2 to 201: 0.2, which the planner, starting from the built
    // plan, finds and proves.
    let (_, traces) = validate(&scn, &swaps);
    let energy: f64 = traces
        .iter()
        .flatten()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum();
    let sol = Planner::new(Limits::default()).solve(&scn);
    assert_eq!(sol.status, PlanStatus::Optimal);
    assert!((energy - 0.4).abs() < 1e-9, "{energy}");
    assert!((sol.energy - 0.2).abs() < 1e-9, "{}", sol.energy);
    assert_eq!(sol.swaps, vec![vec![(2, 1)], vec![(2, 0)]]);
}

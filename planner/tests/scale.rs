//! Fleet scale (issue 11 item 4): the survey family with one station per
//! two UAVs between the rectangles is feasible where the outline layout is
//! not, and its plans are valid by the model and by the independent
//! `check_plan.py`; the relaxation stops for the deadline like the search.
//! Clocks expire after a set number of checks, never by wall time.

use std::path::PathBuf;
use std::process::Command;

use planner::generate::survey::{Generated, StationLayout, survey};
use planner::generate::{RandomParams, SurveyParams, random};
use planner::mission::wpl::write_wpl;
use planner::model::{Scenario, validate};
use planner::report::plan_file;
use planner::scenario::{MissionSource, build, to_toml};
use planner::search::{Limits, Planner, Solution};
use shared_types::PlanStatus;

fn shared_dir() -> PathBuf {
    std::env::var_os("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn fleet(uavs: usize, layout: StationLayout, every: Option<f64>) -> (Generated, Scenario) {
    let p = SurveyParams {
        uavs,
        stations: uavs / 2,
        batteries: 8,
        station_layout: layout,
        waypoint_every_m: every,
        ..SurveyParams::default()
    };
    let g = survey(&p).expect("generates");
    let scn = build(
        &g.scenario,
        "survey.toml".as_ref(),
        MissionSource::Memory(&g.missions),
        "survey",
    )
    .expect("valid");
    (g, scn)
}

/// Write the scenario, its missions and `sol` as FORMAT.md files and run
/// the independent checker on them: (exit code, its output).
fn check_plan_py(g: &Generated, scn: &Scenario, sol: &Solution) -> (i32, String) {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario = dir.path().join("survey.toml");
    let plan = dir.path().join("survey.json");
    std::fs::write(&scenario, to_toml(&g.scenario)).expect("write scenario");
    for (name, items) in &g.missions {
        std::fs::write(dir.path().join(name), write_wpl(items)).expect("write mission");
    }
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
fn the_32_uav_survey_is_feasible_with_stations_between_the_rectangles() {
    // On the outline an inner UAV reaches no station (BENCHMARKS.md).
    let (_, outline) = fleet(32, StationLayout::Outline, None);
    let sol = solve_for(&outline, 100);
    assert_eq!(sol.status, PlanStatus::Infeasible, "{:?}", sol.reason);
    let (g, scn) = fleet(32, StationLayout::Between, None);
    let sol = solve_for(&scn, 400);
    assert!(
        matches!(sol.status, PlanStatus::Feasible | PlanStatus::Optimal),
        "{:?}",
        sol.reason
    );
    assert!(
        sol.stats.constructed,
        "the construction gives the first plan"
    );
    assert!(sol.bound.is_finite() && sol.bound <= sol.energy + 1e-9);
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    let (code, out) = check_plan_py(&g, &scn, &sol);
    assert_eq!(code, 0, "check_plan.py: {out}");
}

#[test]
fn dense_survey_missions_plan_valid_at_16_uavs() {
    // A waypoint every 9 m: about 510 route points per UAV, as the 128-UAV
    // benchmark fleet has.
    let (g, scn) = fleet(16, StationLayout::Between, Some(9.0));
    assert!(scn.uavs.iter().all(|u| u.route.last() > 450));
    let sol = solve_for(&scn, 300);
    assert!(
        matches!(sol.status, PlanStatus::Feasible | PlanStatus::Optimal),
        "{:?}",
        sol.reason
    );
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    let (code, out) = check_plan_py(&g, &scn, &sol);
    assert_eq!(code, 0, "check_plan.py: {out}");
}

#[test]
fn a_deadline_during_the_relaxation_ends_unsolved_and_says_where() {
    let p = RandomParams {
        seed: 1,
        uavs: 8,
        waypoints: 300,
        stations: 10,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    // The relaxation asks every 2048 options: about 23 times here.
    let sol = solve_for(&scn, 5);
    assert_eq!(sol.status, PlanStatus::Unsolved);
    assert!(sol.stats.timed_out);
    // Proven so far: the own optima of the UAVs relaxed by then (scenario
    // order), not yet all of them.
    let tables = planner::search::relax::relax(&scn);
    let sums: Vec<f64> = (0..=tables.len())
        .map(|m| tables[..m].iter().map(|t| t.start_h).sum())
        .collect();
    assert!(
        sums[..tables.len()]
            .iter()
            .any(|b| b.to_bits() == sol.bound.to_bits()),
        "{} is no sum of the first tables: {sums:?}",
        sol.bound
    );
    let reason = sol.reason.unwrap_or_default();
    assert!(reason.contains("relaxation"), "{reason}");
    // With time for the tables the same fleet has a plan.
    let sol = solve_for(&scn, 400);
    assert!(
        matches!(sol.status, PlanStatus::Feasible | PlanStatus::Optimal),
        "{:?}",
        sol.reason
    );
}

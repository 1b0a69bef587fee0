//! A first plan before the relaxation (`search::first`): a large fleet
//! under a deadline that expires during the per-UAV relaxation gets the
//! plan built on the nearest-station tables, valid by the model and by the
//! independent `check_plan.py`, with the bound of the tables finished; with
//! more time the search starts from it and never ends worse. Clocks expire
//! after a set number of checks, never by wall time.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use planner::generate::{RandomParams, random};
use planner::model::{Scenario, validate};
use planner::report::plan_file;
use planner::scenario::{MissionSource, ScenarioFile, build, to_toml};
use planner::search::first::{finished_bound, quick_plan, worth_it};
use planner::search::relax::{relax, relax_some_until};
use planner::search::{Clock, Limits, Planner, Solution};
use shared_types::PlanStatus;

/// 32 UAVs x 300 waypoints x 32 stations: 307 200 options, just large
/// enough for the first plan before the tables.
fn fleet() -> (ScenarioFile, Scenario) {
    let p = RandomParams {
        seed: 3,
        uavs: 32,
        waypoints: 300,
        stations: 32,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "random".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    (file, scn)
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

/// A clock that counts its checks and expires at the `at`-th.
struct Checks {
    asked: u64,
    at: u64,
}

impl Clock for Checks {
    fn expired(&mut self) -> bool {
        self.asked += 1;
        self.asked >= self.at
    }
}

/// Checks `quick_plan` makes on `scn` with a clock that never expires.
fn quick_checks(scn: &Scenario) -> u64 {
    let mut c = Checks {
        asked: 0,
        at: u64::MAX,
    };
    let first = quick_plan(scn, &mut c).expect("no deadline");
    assert!(first.swaps.is_some(), "a first plan");
    c.asked
}

/// A planner with a time limit (which turns the first plan on) that the
/// tests' own clocks replace.
fn planner() -> Planner {
    Planner::new(Limits {
        time_limit: Some(Duration::from_secs(3600)),
        ..Limits::default()
    })
}

#[test]
fn a_deadline_in_the_relaxation_returns_the_first_plan() {
    let (file, scn) = fleet();
    assert!(worth_it(&scn));
    let q = quick_checks(&scn);
    // A few checks into the relaxation: some UAVs' tables done, not all.
    let mut clock = Checks {
        asked: 0,
        at: q + 20,
    };
    let sol = planner().solve_until(&scn, &mut clock);
    assert_eq!(sol.status, PlanStatus::Feasible, "{:?}", sol.reason);
    assert!(sol.stats.timed_out && sol.stats.constructed);
    assert!(sol.stats.first_plan_ms.is_some());
    assert_eq!(sol.stats.expanded, 0, "no search without the tables");
    let mut again = Checks {
        asked: 0,
        at: u64::MAX,
    };
    let first = quick_plan(&scn, &mut again).expect("no deadline");
    assert_eq!(Some(&sol.swaps), first.swaps.as_ref());
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    let (code, out) = check_plan_py(&file, &scn, &sol);
    assert_eq!(code, 0, "check_plan.py: {out}");
    // The bound: the tables of the UAVs relaxed by then, in scenario
    // order (the same an uninterrupted relaxation gives), and the first
    // plan's lower bounds for the others.
    let full = relax(&scn);
    let lower = Some(&first.lower[..]);
    let done = (0..=full.len())
        .find(|&m| finished_bound(&full[..m], lower).to_bits() == sol.bound.to_bits())
        .expect("the bound of the first UAVs' tables");
    assert!(
        done > 0 && done < full.len(),
        "{done} of {} tables",
        full.len()
    );
    assert!(sol.bound > finished_bound(&full[..done], None));
    assert!(sol.bound <= finished_bound(&full, None) + 1e-9);
    assert!(sol.bound <= sol.energy);
}

#[test]
fn with_the_tables_the_search_starts_from_the_first_plan() {
    let (file, scn) = fleet();
    let q = quick_checks(&scn);
    let mut r = Checks {
        asked: 0,
        at: u64::MAX,
    };
    let (_, complete) = relax_some_until(&scn, &mut r);
    assert!(complete);
    // The tables, then 400 checks of construction, improvement and A*.
    let mut clock = Checks {
        asked: 0,
        at: q + r.asked + 400,
    };
    let sol = planner().solve_until(&scn, &mut clock);
    assert_eq!(sol.status, PlanStatus::Feasible, "{:?}", sol.reason);
    assert!(sol.stats.constructed && sol.stats.expanded > 0);
    let mut c = Checks {
        asked: 0,
        at: u64::MAX,
    };
    let first = quick_plan(&scn, &mut c)
        .and_then(|f| f.swaps)
        .expect("a first plan");
    let (_, traces) = validate(&scn, &first);
    let first_energy: f64 = traces
        .iter()
        .flatten()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum();
    assert!(
        sol.energy <= first_energy + 1e-9,
        "{} > {first_energy}",
        sol.energy
    );
    // The whole relaxation's bound at least.
    let full = relax(&scn);
    assert!(
        sol.bound >= finished_bound(&full, None) - 1e-9,
        "{} < {}: {:?}",
        sol.bound,
        finished_bound(&full, None),
        sol.stats
    );
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    let (code, out) = check_plan_py(&file, &scn, &sol);
    assert_eq!(code, 0, "check_plan.py: {out}");
}

#[test]
fn a_deadline_before_the_first_plan_is_unsolved() {
    let (_, scn) = fleet();
    let mut clock = Checks { asked: 0, at: 1 };
    let sol = planner().solve_until(&scn, &mut clock);
    assert_eq!(sol.status, PlanStatus::Unsolved);
    assert!(sol.stats.timed_out && sol.stats.first_plan_ms.is_none());
    let reason = sol.reason.expect("a reason");
    assert!(reason.contains("relaxation"), "{reason}");
    assert_eq!(sol.bound, 0.0, "nothing proven yet");
}

#[test]
fn a_deadline_before_the_tables_could_end_improves_the_first_plan() {
    // A limit of 1 ns: the full relaxation cannot end in time, so the
    // first plan is improved on its own tables until the clock (300
    // checks after the first plan) says stop.
    let (file, scn) = fleet();
    let q = quick_checks(&scn);
    let mut planner = Planner::new(Limits {
        time_limit: Some(Duration::from_nanos(1)),
        ..Limits::default()
    });
    let mut clock = Checks {
        asked: 0,
        at: q + 300,
    };
    let sol = planner.solve_until(&scn, &mut clock);
    assert_eq!(sol.status, PlanStatus::Feasible, "{:?}", sol.reason);
    assert!(sol.stats.timed_out && sol.stats.constructed && sol.stats.expanded > 0);
    let mut c = Checks {
        asked: 0,
        at: u64::MAX,
    };
    let first = quick_plan(&scn, &mut c).expect("no deadline");
    let (_, traces) = validate(&scn, first.swaps.as_ref().expect("a first plan"));
    let first_energy: f64 = traces
        .iter()
        .flatten()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum();
    assert!(
        sol.energy < first_energy - 1e-9,
        "{} not below {first_energy}",
        sol.energy
    );
    // Its bound: the first-plan lower bounds alone, below the relaxation.
    assert_eq!(sol.bound, finished_bound(&[], Some(&first.lower)));
    assert!(sol.bound <= finished_bound(&relax(&scn), None) + 1e-9);
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
    let (code, out) = check_plan_py(&file, &scn, &sol);
    assert_eq!(code, 0, "check_plan.py: {out}");
}

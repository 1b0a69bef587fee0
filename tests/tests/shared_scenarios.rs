//! The planner binary on every scenario in `../shared/scenarios/`: each plan
//! is written, accepted by the independent checker, and optimal; its
//! optimum is the same whichever way the search gets there.

use std::ffi::OsStr;

use droneport_tests::{check_plan, planner, shared_scenarios};
use planner::model::validate;
use planner::search::{Limits, solve};
use shared_types::{PlanFile, PlanStatus};

#[test]
fn every_shared_scenario_gets_an_optimal_plan_the_checker_accepts() {
    let scenarios = shared_scenarios();
    assert!(scenarios.len() >= 4, "found {scenarios:?}");
    let dir = tempfile::tempdir().unwrap();
    for s in &scenarios {
        let out = dir
            .path()
            .join(format!("{}.json", s.file_stem().unwrap().to_string_lossy()));
        let run = planner(&[
            OsStr::new("plan"),
            s.as_os_str(),
            OsStr::new("-o"),
            out.as_os_str(),
        ]);
        assert_eq!(
            run.status.code(),
            Some(0),
            "{}: {}",
            s.display(),
            String::from_utf8_lossy(&run.stderr)
        );
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(
            stdout.contains("Battery swaps") && stdout.contains("Station blocking schedule"),
            "{stdout}"
        );
        let plan: PlanFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(plan.status, PlanStatus::Optimal, "{}", s.display());
        let (code, report) = check_plan(s, &out);
        assert_eq!(code, 0, "{}: checker says\n{report}", s.display());
        assert!(
            report.lines().last().unwrap_or("").starts_with("valid:"),
            "{report}"
        );
    }
}

/// The optimum does not depend on how the search is steered: with or
/// without the dive, with the weakest lookahead, the energy is the same and
/// the plan valid under the model.
#[test]
fn optimum_is_the_same_whichever_way_the_search_goes() {
    for s in shared_scenarios() {
        let scn = planner::scenario::load(&s).unwrap();
        let mut energies = Vec::new();
        for limits in [
            Limits::default(),
            Limits {
                dive_steps: 0,
                ..Limits::default()
            },
            Limits {
                lookahead_scan: 16,
                ..Limits::default()
            },
        ] {
            let sol = solve(&scn, limits);
            assert_eq!(
                sol.status,
                PlanStatus::Optimal,
                "{}: {:?}",
                s.display(),
                sol.reason
            );
            let (violations, _) = validate(&scn, &sol.swaps);
            assert!(violations.is_empty(), "{}: {violations:?}", s.display());
            assert!((sol.bound - sol.energy).abs() < 1e-9);
            energies.push(sol.energy);
        }
        for e in &energies {
            assert!(
                (e - energies[0]).abs() < 1e-9,
                "{}: {energies:?}",
                s.display()
            );
        }
    }
}

/// The 2-minute limit is a restriction: never cheaper than without it, and
/// every swap of its plan is within 120 s of flight.
#[test]
fn leg_limit_restricts() {
    for (free, limited) in [
        ("park/park.toml", "park/park-2min.toml"),
        (
            "park-paper/park-paper.toml",
            "park-paper/park-paper-2min.toml",
        ),
    ] {
        let root = droneport_tests::shared_dir().join("scenarios");
        let a = planner::scenario::load(&root.join(free)).unwrap();
        let b = planner::scenario::load(&root.join(limited)).unwrap();
        assert_eq!(b.max_leg_to_station_s, Some(120.0));
        let (sa, sb) = (solve(&a, Limits::default()), solve(&b, Limits::default()));
        assert!(sb.energy >= sa.energy - 1e-12);
        for (ui, list) in sb.swaps.iter().enumerate() {
            for &(k, si) in list {
                let t = b.uavs[ui].time_to_station(k, &b.stations[si]);
                assert!(t <= 120.0 + 1e-9, "{limited}: uav index {ui} k {k}: {t} s");
            }
        }
    }
}

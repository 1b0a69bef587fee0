//! The CLI as a user meets it: the built-in default, generated scenarios
//! checked independently, and exit codes for every way a run can end.

use std::ffi::OsStr;

use droneport_tests::{check_plan, planner, shared_dir};
use shared_types::{PlanFile, PlanStatus};

fn os(s: &str) -> &OsStr {
    OsStr::new(s)
}

#[test]
fn builtin_default_plans_optimally() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("survey.json");
    let run = planner(&[os("plan"), os("-o"), out.as_os_str()]);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let plan: PlanFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(plan.status, PlanStatus::Optimal);
    assert!(!plan.swaps.is_empty(), "the default survey needs swaps");
    assert_eq!(plan.uavs.len(), 4);
}

#[test]
fn generated_random_and_survey_scenarios_pass_the_checker() {
    let dir = tempfile::tempdir().unwrap();
    for (kind, extra) in [
        (
            "random",
            vec![
                "--seed",
                "7",
                "--uavs",
                "5",
                "--waypoints",
                "40",
                "--stations",
                "4",
            ],
        ),
        ("survey", vec!["--uavs", "3"]),
    ] {
        let scn = dir.path().join(format!("{kind}.toml"));
        let mut args = vec![os("gen"), os(kind), os("-o"), scn.as_os_str()];
        args.extend(extra.iter().map(|s| os(s)));
        let run = planner(&args);
        assert_eq!(
            run.status.code(),
            Some(0),
            "gen {kind}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let out = dir.path().join(format!("{kind}.json"));
        let run = planner(&[os("plan"), scn.as_os_str(), os("-o"), out.as_os_str()]);
        assert_eq!(
            run.status.code(),
            Some(0),
            "plan {kind}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let (code, report) = check_plan(&scn, &out);
        assert_eq!(code, 0, "{kind}: {report}");
    }
}

#[test]
fn random_generation_is_deterministic_per_seed() {
    let dir = tempfile::tempdir().unwrap();
    let mut texts = Vec::new();
    for (i, seed) in ["3", "3", "4"].iter().enumerate() {
        let f = dir.path().join(format!("r{i}.toml"));
        let run = planner(&[
            os("gen"),
            os("random"),
            os("--seed"),
            os(seed),
            os("-o"),
            f.as_os_str(),
        ]);
        assert_eq!(run.status.code(), Some(0));
        texts.push(std::fs::read_to_string(&f).unwrap());
    }
    assert_eq!(texts[0], texts[1]);
    assert_ne!(texts[0], texts[2]);
}

#[test]
fn infeasible_scenario_exits_1_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("far.toml");
    std::fs::write(
        &scn,
        r#"
frame = "local"
[planner]
min_soc = 0.2
safety_margin_s = 10.0
[[uav]]
id = 7
speed_mps = 1.0
max_flight_time_s = 100.0
soc = 1.0
position = [0.0, 0.0, 0.0]
waypoints = [[60.0, 0.0, 0.0], [120.0, 0.0, 0.0]]
[[station]]
id = 201
position = [0.0, 500.0, 0.0]
batteries = 3
swap_time_s = 30.0
"#,
    )
    .unwrap();
    let out = dir.path().join("far.json");
    let run = planner(&[os("plan"), scn.as_os_str(), os("-o"), out.as_os_str()]);
    assert_eq!(run.status.code(), Some(1));
    let plan: PlanFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(plan.status, PlanStatus::Infeasible);
    let reason = plan.reason.unwrap();
    assert!(
        reason.contains("uav 7") && reason.contains("station 201"),
        "{reason}"
    );
    assert!(plan.swaps.is_empty());
    let (code, report) = check_plan(&scn, &out);
    assert_eq!(code, 0, "{report}");
}

#[test]
fn bad_input_exits_2_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("bad.toml");
    std::fs::write(
        &scn,
        "frame = \"local\"\n[planner]\nmin_soc = 0.2\nsafety_margin_s = 1.0\n[[uav]]\nid = 1\nspeed_mps = -3.0\nmax_flight_time_s = 10.0\nsoc = 1.0\nposition = [0.0, 0.0, 0.0]\nwaypoints = [[1.0, 0.0, 0.0]]\n",
    )
    .unwrap();
    let run = planner(&[os("plan"), scn.as_os_str()]);
    assert_eq!(run.status.code(), Some(2));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("uav[0] (id 1).speed_mps") && err.contains("> 0"),
        "{err}"
    );

    let missing = dir.path().join("nope.toml");
    let run = planner(&[os("plan"), missing.as_os_str()]);
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("nope.toml: cannot read"));

    let run = planner(&[os("plan"), os("--max-nodes"), os("lots")]);
    assert_eq!(run.status.code(), Some(2), "usage errors exit 2");
    let run = planner(&[os("plan"), os("--max-leg-to-station-s"), os("-5")]);
    assert_eq!(run.status.code(), Some(2));
}

#[test]
fn tiny_budget_gives_feasible_or_unsolved_with_a_bound() {
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("r.toml");
    let run = planner(&[
        os("gen"),
        os("random"),
        os("--seed"),
        os("1"),
        os("--uavs"),
        os("16"),
        os("-o"),
        scn.as_os_str(),
    ]);
    assert_eq!(run.status.code(), Some(0));
    let out = dir.path().join("r.json");
    let run = planner(&[
        os("plan"),
        scn.as_os_str(),
        os("--max-nodes"),
        os("200"),
        os("-o"),
        out.as_os_str(),
    ]);
    let plan: PlanFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    match plan.status {
        PlanStatus::Feasible => {
            assert_eq!(run.status.code(), Some(0));
            let (code, report) = check_plan(&scn, &out);
            assert_eq!(code, 0, "{report}");
            assert!(plan.bound.unwrap() <= plan.objective.unwrap().energy_soc + 1e-9);
        }
        PlanStatus::Unsolved => {
            assert_eq!(run.status.code(), Some(1));
            assert!(plan.bound.is_some() && plan.reason.is_some());
        }
        other => panic!("with 200 nodes expected feasible or unsolved, got {other:?}"),
    }
}

#[test]
fn a_time_limit_gives_the_best_plan_with_its_bound_or_says_why_not() {
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("r.toml");
    let run = planner(&[
        os("gen"),
        os("random"),
        os("--uavs"),
        os("32"),
        os("--waypoints"),
        os("200"),
        os("--stations"),
        os("10"),
        os("-o"),
        scn.as_os_str(),
    ]);
    assert_eq!(run.status.code(), Some(0));
    let out = dir.path().join("r.json");
    let run = planner(&[
        os("plan"),
        scn.as_os_str(),
        os("--time-limit-ms"),
        os("50"),
        os("-o"),
        out.as_os_str(),
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let plan: PlanFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    // Which of the two depends on the machine's speed; each must be honest.
    match plan.status {
        PlanStatus::Feasible => {
            assert_eq!(run.status.code(), Some(0));
            let (code, report) = check_plan(&scn, &out);
            assert_eq!(code, 0, "{report}");
            assert!(plan.bound.unwrap() <= plan.objective.unwrap().energy_soc + 1e-9);
            assert!(
                stdout.contains("gap ") && stdout.contains("stopped at the time limit"),
                "{stdout}"
            );
        }
        PlanStatus::Unsolved => {
            assert_eq!(run.status.code(), Some(1));
            assert!(plan.bound.is_some());
            let why = plan.reason.unwrap();
            assert!(
                why.contains("time limit of 50 ms") && why.contains("raise --time-limit-ms"),
                "{why}"
            );
        }
        other => panic!("in 50 ms expected feasible or unsolved, got {other:?}"),
    }
    let run = planner(&[os("plan"), os("--time-limit-ms"), os("0")]);
    assert_eq!(run.status.code(), Some(2), "a zero limit is a usage error");
    assert!(String::from_utf8_lossy(&run.stderr).contains("--time-limit-ms: expected at least 1"));
}

#[test]
fn committed_deployment_is_the_generated_one_and_loads() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("deployment.toml");
    let run = planner(&[os("gen"), os("deployment"), os("-o"), out.as_os_str()]);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let committed =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/deployment.toml");
    assert_eq!(
        std::fs::read_to_string(&committed).unwrap(),
        std::fs::read_to_string(&out).unwrap(),
        "config/deployment.toml is stale: regenerate it with `planner gen deployment -o config/deployment.toml`"
    );
    let d = planner::live::Deployment::load(&committed).unwrap();
    assert_eq!(d.vehicles.len(), 4);
    assert_eq!(d.vehicles[0].endpoint, "udpin:127.0.0.1:14540");
    assert_eq!(d.stations.len(), 3);
    // A scenario in the local frame has no deployment.
    let local = droneport_tests::shared_dir().join("scenarios/park-paper/park-paper.toml");
    let run = planner(&[
        os("gen"),
        os("deployment"),
        os("--scenario"),
        local.as_os_str(),
        os("-o"),
        out.as_os_str(),
    ]);
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("geodetic"));
}

/// `planner plan` prints the predicted SoC at every landing (station pads and
/// the mission's own landings, RTL's included) and warns about what the
/// route cannot budget: here a NAV_LOITER_UNLIM that ends the route, with an
/// item after it that PX4 never flies.
#[test]
fn plan_prints_landing_socs_and_warns_about_what_it_cannot_budget() {
    let dir = tempfile::tempdir().unwrap();
    let park = shared_dir().join("scenarios/park/park-px4.toml");
    let run = planner(&[os("plan"), park.as_os_str()]);
    assert_eq!(run.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&run.stdout);
    let table = stdout
        .split("Predicted SoC at every landing")
        .nth(1)
        .unwrap_or_else(|| panic!("no landing table in\n{stdout}"));
    // Every park mission ends with RTL: one landing at home per UAV
    // (uav1's RTL is seq 79), besides the station pads.
    assert!(table.contains("P64 (seq 79)"), "{table}");
    assert!(table.contains("station 20"), "{table}");
    let rows = table.lines().filter(|l| l.starts_with('│')).count();
    assert!(rows >= 7 + 7, "{table}");

    let mission = "QGC WPL 110\n\
        0\t0\t3\t22\t0\t0\t0\t0\t49.72\t13.37\t30\t1\n\
        1\t0\t3\t16\t0\t0\t0\t0\t49.721\t13.37\t30\t1\n\
        2\t0\t3\t17\t0\t0\t0\t0\t49.722\t13.37\t30\t1\n\
        3\t0\t3\t16\t0\t0\t0\t0\t49.723\t13.37\t30\t1\n";
    std::fs::write(dir.path().join("m.waypoints"), mission).unwrap();
    let scn = dir.path().join("loiter.toml");
    std::fs::write(
        &scn,
        "frame = \"geodetic\"\n[planner]\nmin_soc = 0.2\nsafety_margin_s = 0.0\n\
         [[uav]]\nid = 1\nspeed_mps = 5.0\nmax_flight_time_s = 600.0\nsoc = 1.0\n\
         position = [49.72, 13.37, 0.0]\nmission = \"m.waypoints\"\n\
         [[station]]\nid = 201\nposition = [49.72, 13.37, 0.0]\nbatteries = 1\nswap_time_s = 60.0\n",
    )
    .unwrap();
    let run = planner(&[os("plan"), scn.as_os_str()]);
    assert_eq!(run.status.code(), Some(0));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("NAV_LOITER_UNLIM") && stderr.contains("seq=2"),
        "{stderr}"
    );
    assert!(
        stderr.contains("1 items (seq 3..=3) follow the end of the route"),
        "{stderr}"
    );
}

fn committed_deployment() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/deployment.toml")
}

/// The committed deployment with three problems: a NaN reserve, vehicle 2
/// given vehicle 1's system id, and a station port out of range.
fn broken_deployment(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(committed_deployment()).unwrap();
    let broken = text
        .replacen("min_soc = 0.2", "min_soc = nan", 1)
        .replacen("sysid = 2\n", "sysid = 1\n", 1)
        .replacen("udpout:127.0.0.1:14601", "udpout:127.0.0.1:70000", 1);
    assert_eq!(broken.matches("sysid = 1\n").count(), 2, "the edit applied");
    let path = dir.join("broken.toml");
    std::fs::write(&path, broken).unwrap();
    path
}

#[test]
fn check_config_accepts_the_committed_deployment() {
    let path = committed_deployment();
    let run = planner(&[os("check-config"), path.as_os_str()]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout
            .trim_end()
            .ends_with("deployment.toml: ok (4 vehicles, 3 stations)"),
        "{stdout}"
    );
}

#[test]
fn check_config_exits_2_naming_every_problem() {
    let dir = tempfile::tempdir().unwrap();
    let path = broken_deployment(dir.path());
    let run = planner(&[os("check-config"), path.as_os_str()]);
    assert_eq!(run.status.code(), Some(2));
    assert!(run.stdout.is_empty(), "no \"ok\" line");
    let err = String::from_utf8_lossy(&run.stderr);
    for expected in [
        "broken.toml: planner.min_soc: expected a fraction in (0, 1), got NaN",
        "broken.toml: station[1].endpoint: expected a port in 1..=65535, got \"70000\"",
        "broken.toml: vehicle[1].sysid: expected a system id of its own, got 1, which is also vehicle[0].sysid",
    ] {
        assert!(err.contains(expected), "{expected:?} not in\n{err}");
    }
    assert_eq!(
        err.lines().filter(|l| l.contains("broken.toml: ")).count(),
        3,
        "one line per problem:\n{err}"
    );
}

/// `planner run` refuses the file before it opens any IPC: it exits at once,
/// with the same lines as `check-config`, in a domain of its own.
#[test]
fn run_refuses_an_invalid_deployment_before_starting() {
    let dir = tempfile::tempdir().unwrap();
    let path = broken_deployment(dir.path());
    let root = dir.path().join("iox");
    let started = std::time::Instant::now();
    let run = planner(&[
        os("run"),
        os("--config"),
        path.as_os_str(),
        os("--iox-root"),
        root.as_os_str(),
        os("--iox-prefix"),
        os("clirefuse"),
        os("--duration-s"),
        os("30"),
    ]);
    assert_eq!(run.status.code(), Some(2));
    assert!(
        started.elapsed() < std::time::Duration::from_secs(20),
        "it ran instead of refusing"
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("planner.min_soc: expected a fraction")
            && err.contains("station[1].endpoint")
            && err.contains("vehicle[1].sysid"),
        "{err}"
    );
    assert!(!err.contains("planner running"), "{err}");
    assert!(!root.exists(), "no iceoryx2 domain was created");
}

/// Epoch 0 is "no epoch" to a plan's consumer: `planner run` refuses it
/// before it opens any IPC.
#[test]
fn run_refuses_epoch_zero() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("iox");
    let run = planner(&[
        os("run"),
        os("--config"),
        committed_deployment().as_os_str(),
        os("--iox-root"),
        root.as_os_str(),
        os("--iox-prefix"),
        os("cliepoch"),
        os("--duration-s"),
        os("30"),
        os("--epoch"),
        os("0"),
    ]);
    assert_eq!(run.status.code(), Some(2));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("--epoch: expected a nonzero number"), "{err}");
    assert!(!root.exists(), "no iceoryx2 domain was created");
}

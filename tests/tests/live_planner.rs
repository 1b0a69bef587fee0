//! The live planner as a real process on real iceoryx2 shared memory: this
//! test plays the bridge (publishes vehicle, mission and station state for
//! the built-in survey fleet at take-off) and expects the plan the offline
//! planner makes for the same fleet.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use droneport_tests::{Reap, planner_bin};
use iceoryx2::prelude::*;
use planner::generate::{BUILTIN_SURVEY_TOML, SurveyParams, survey};
use planner::live::Deployment;
use planner::scenario::{MissionSource, build};
use planner::search::{Limits, solve};
use shared_types::PlanStatus;
use shared_types::ipc::*;

#[test]
fn planner_process_plans_from_published_state() {
    let params: SurveyParams = toml::from_str(BUILTIN_SURVEY_TOML).unwrap();
    let g = survey(&params).unwrap();
    let offline = build(
        &g.scenario,
        "survey".as_ref(),
        MissionSource::Memory(&g.missions),
        "survey",
    )
    .unwrap();
    let deployment = Deployment::for_scenario(&offline, 14540, 14600).unwrap();
    // The live plans keep PX4's approach allowance on top of min_soc
    // (`live::APPROACH_ALLOWANCE_S`): the offline plan of the same fleet
    // with that reserve is what the live planner must find.
    let mut offline = offline;
    offline.min_soc = droneport_model::live::live_reserve(&deployment);
    assert!(offline.min_soc > deployment.planner.min_soc);
    let expected = solve(&offline, Limits::default());
    assert_eq!(expected.status, PlanStatus::Optimal);

    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&deployment).unwrap()).unwrap();
    let root = dir.path().join("iox");
    std::fs::create_dir_all(&root).unwrap();
    let root = format!("{}/", root.display());
    let prefix = format!("dpt_live_{}_", std::process::id());

    let child = Command::new(planner_bin())
        .args(["run", "--config"])
        .arg(&config)
        .args([
            "--iox-root",
            &root,
            "--iox-prefix",
            &prefix,
            "--duration-s",
            "60",
            "--epoch",
            "77",
        ])
        .env("RUST_LOG", "planner=info")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start planner run");
    let reap = Reap(child);

    let cfg = domain_config(Some(&root), Some(&prefix)).unwrap();
    let (plan, watched) = publish_until_planned(&cfg, &g, &root, &prefix);
    // Stop the planner, then remove the domain's one lasting segment.
    drop(reap);
    // SAFETY: the prefix is this test's own and every node of it is gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };

    assert_eq!(plan.status, PlanStatus::Optimal);
    assert_eq!(plan.planner_epoch, 77, "--epoch");
    let got: Vec<(u8, u8, u32)> = plan
        .swaps
        .iter()
        .map(|s| (s.uav, s.station, s.after_waypoint))
        .collect();
    let mut want = Vec::new();
    for (ui, list) in expected.swaps.iter().enumerate() {
        for &(k, si) in list {
            want.push((offline.uavs[ui].id, offline.stations[si].id, k as u32));
        }
    }
    assert_eq!(got, want);
    assert!((plan.energy_soc - expected.energy).abs() < 1e-9);
    assert_eq!(
        plan.based_on_state_version, 103,
        "the newest sample it used"
    );

    // `planner watch`, a third process, saw the fleet, the stations and the plan.
    assert!(
        watched.contains("vehicles") && watched.contains("stations"),
        "{watched}"
    );
    assert!(
        watched.contains(&format!("plan {} (optimal", plan.plan_id)),
        "{watched}"
    );
    assert!(watched.contains("uav 1 -> station"), "{watched}");
    for st in &offline.stations {
        assert!(
            watched.contains(&format!("│ {} ", st.id)),
            "station {} missing:\n{watched}",
            st.id
        );
    }
}

/// Play the bridge at 10 Hz until a plan comes back, then on while
/// `planner watch` runs for 2 s; returns the plan and what watch printed.
fn publish_until_planned(
    cfg: &iceoryx2::config::Config,
    g: &planner::generate::survey::Generated,
    root: &str,
    prefix: &str,
) -> (PlanMsg, String) {
    let node = NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let names = ServiceNames::default();
    let vehicles = state_publisher(&vehicle_state_service(&node, &names).unwrap()).unwrap();
    let stations = state_publisher(&station_state_service(&node, &names).unwrap()).unwrap();
    let missions =
        message_publisher(&mission_service(&node, &names).unwrap(), &MISSION_QOS).unwrap();
    let plans = subscriber(&plan_service(&node, &names).unwrap(), &PLAN_QOS).unwrap();

    let deadline = Instant::now() + Duration::from_secs(30);
    let mut plan = None;
    let mut watch: Option<std::process::Child> = None;
    loop {
        assert!(
            Instant::now() < deadline,
            "no plan and watch output within 30 s"
        );
        for (i, u) in g.scenario.uavs.iter().enumerate() {
            let mut s = VehicleState::unknown(u.id as u8);
            s.lat_deg = u.position[0];
            s.lon_deg = u.position[1];
            s.rel_alt_m = 0.0;
            s.soc = 1.0;
            s.mission_version = 1;
            s.state_version = 100 + i as u64;
            vehicles.send_copy(s).unwrap();
            let m = MissionMsg {
                sysid: u.id as u8,
                mission_version: 1,
                opaque_id: 0,
                items: g.missions[i].1.clone(),
            };
            publish_msg(&missions, &m).unwrap();
        }
        for st in &g.scenario.stations {
            let mut s = StationState::unknown(st.id as u8);
            s.charged = st.batteries as u8;
            s.state_version = 7;
            stations.send_copy(s).unwrap();
        }
        std::thread::sleep(Duration::from_millis(100));
        if plan.is_none()
            && let Some(p) = receive_msg::<_, PlanMsg>(&plans).unwrap()
        {
            plan = Some(p);
            watch = Some(
                Command::new(planner_bin())
                    .args([
                        "watch",
                        "--iox-root",
                        root,
                        "--iox-prefix",
                        prefix,
                        "--duration-s",
                        "2",
                    ])
                    .stdout(Stdio::piped())
                    .spawn()
                    .expect("start planner watch"),
            );
        }
        if let Some(w) = watch.as_mut()
            && w.try_wait().unwrap().is_some()
        {
            let out = watch.take().unwrap().wait_with_output().unwrap();
            assert!(out.status.success());
            return (
                plan.unwrap(),
                String::from_utf8_lossy(&out.stdout).into_owned(),
            );
        }
    }
}

/// A station state service created first by another process with fewer
/// subscriber slots than the contract's stops `planner run` before it
/// plans, naming the service and what differs; a plan publisher already
/// there stops it naming the process that holds the slot.
#[test]
fn planner_stops_on_services_it_cannot_trust() {
    let scn = droneport_model::survey::builtin_survey().unwrap();
    let deployment = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&deployment).unwrap()).unwrap();
    let root = dir.path().join("iox");
    std::fs::create_dir_all(&root).unwrap();
    let root = format!("{}/", root.display());
    let run = |prefix: &str| {
        let out = Command::new(planner_bin())
            .args(["run", "--config"])
            .arg(&config)
            .args(["--iox-root", &root, "--iox-prefix", prefix])
            .args(["--duration-s", "20"])
            .env("RUST_LOG", "planner=info")
            .env("NO_COLOR", "1")
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let names = ServiceNames::default();
    for (case, prefix) in [
        ("limits", format!("dpt_lim_{}_", std::process::id())),
        ("publisher", format!("dpt_pub_{}_", std::process::id())),
    ] {
        let cfg = domain_config(Some(&root), Some(&prefix)).unwrap();
        {
            let rogue = NodeBuilder::new()
                .config(&cfg)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .unwrap();
            let (expect, _svc, _port) = if case == "limits" {
                let svc = rogue
                    .service_builder(names.station_state())
                    .publish_subscribe::<StationState>()
                    .max_subscribers(2)
                    .create()
                    .unwrap();
                let want = vec![
                    "droneport/v3/station_state".to_string(),
                    "fewer subscribers than the contract's 16".to_string(),
                ];
                (want, Some(svc), None)
            } else {
                let svc = plan_service(&rogue, &names).unwrap();
                let port = message_publisher(&svc, &PLAN_QOS).unwrap();
                let want = vec![
                    "droneport/v3/plan".to_string(),
                    format!("pid {}", std::process::id()),
                ];
                (want, None, Some((svc, port)))
            };
            let (ok, err) = run(&prefix);
            assert!(!ok, "{case}: the planner ran:\n{err}");
            for e in &expect {
                assert!(err.contains(e.as_str()), "{case}: {e:?} not in\n{err}");
            }
            assert!(!err.contains("planner running"), "{case}:\n{err}");
        }
        // SAFETY: the prefix is unique to this test process; its nodes are gone.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
    }
}

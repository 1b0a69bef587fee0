//! End to end: the real `droneport-sim` (built-in survey: 4 UAVs, 3
//! stations) on unique UDP ports, the real `bridge` binary with an
//! isolated iceoryx2 domain, and this process subscribing to the bridge's
//! services in the same domain.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use droneport_model::deployment::Deployment;
use iceoryx2::prelude::*;
use shared_types::ipc::*;

mod common;
use common::{ChildGuard, simulator_binary, test_domain, test_node};

#[test]
fn bridge_publishes_simulated_fleet() {
    let scenario = droneport_model::survey::builtin_survey().expect("built-in survey");
    let pid = std::process::id();
    let vehicle_port = 20000 + (pid % 2000) as u16 * 10;
    let station_port = vehicle_port + 5;
    let deployment =
        Deployment::for_scenario(&scenario, vehicle_port, station_port).expect("geodetic survey");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&deployment).unwrap()).unwrap();
    let iox_root = dir.path().join("iox");
    std::fs::create_dir_all(&iox_root).unwrap();
    let iox_prefix = format!("dpbr_{pid}_");
    let bridge_log = dir.path().join("bridge.log");

    let mut sim = ChildGuard::spawn(
        "droneport-sim",
        Command::new(simulator_binary())
            .args(["--speedup", "10"])
            // PX4 SITL's API link: it sends to the port the bridge binds
            // (`udpin`, the deployment's endpoint); its own is ephemeral.
            .args(["--vehicle-remote-port", &vehicle_port.to_string()])
            .args(["--vehicle-bind-port", "0"])
            .args(["--station-base-port", &station_port.to_string()])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    let mut bridge = ChildGuard::spawn(
        "bridge",
        Command::new(env!("CARGO_BIN_EXE_bridge"))
            .arg("--config")
            .arg(&config)
            .arg("--iox-root")
            .arg(&iox_root)
            .args(["--iox-prefix", &iox_prefix])
            .args(["--duration-s", "120"])
            .env("RUST_LOG", "bridge=info,warn")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&bridge_log).unwrap()),
    );

    let cfg = test_domain(&iox_root, &iox_prefix);
    let result = {
        let node = test_node(&cfg);
        let names = ServiceNames::new(&deployment.ipc.prefix).unwrap();
        let vehicle_sub = subscriber(
            &vehicle_state_service(&node, &names).unwrap(),
            &VEHICLE_STATE_QOS,
        )
        .unwrap();
        let station_sub = subscriber(
            &station_state_service(&node, &names).unwrap(),
            &STATION_STATE_QOS,
        )
        .unwrap();
        let mission_sub =
            subscriber(&mission_service(&node, &names).unwrap(), &MISSION_QOS).unwrap();

        let expected_items: BTreeMap<u8, usize> = scenario
            .uavs
            .iter()
            .map(|u| (u.id, u.mission.as_ref().map_or(0, Vec::len)))
            .collect();
        assert!(expected_items.values().all(|&n| n > 0), "survey missions");
        let station_ids: Vec<u8> = scenario.stations.iter().map(|s| s.id).collect();

        let mut vehicles: BTreeMap<u8, VehicleState> = BTreeMap::new();
        let mut missions: BTreeMap<u8, MissionMsg> = BTreeMap::new();
        let mut stations: BTreeMap<u8, StationState> = BTreeMap::new();
        let complete = |v: &BTreeMap<u8, VehicleState>,
                        m: &BTreeMap<u8, MissionMsg>,
                        s: &BTreeMap<u8, StationState>| {
            expected_items.iter().all(|(id, &n)| {
                v.get(id).is_some_and(|v| {
                    v.lat_deg.is_finite()
                        && v.lon_deg.is_finite()
                        && (v.soc - 1.0).abs() < 0.02
                        && v.link_ok == 1
                        && usize::from(v.mission_count) == n
                        && v.home().is_some()
                        // Every PX4 parameter the simulator reports.
                        && shared_types::ipc::VEHICLE_PARAMS
                            .iter()
                            .all(|p| v.param(p).is_some())
                }) && m.get(id).is_some_and(|m| m.items.len() == n)
            }) && station_ids
                .iter()
                .all(|id| s.get(id).is_some_and(|s| s.slots > 0))
        };
        let t0 = Instant::now();
        let mut ok = false;
        while t0.elapsed() < Duration::from_secs(60) {
            sim.assert_running();
            bridge.assert_running();
            while let Some(v) = receive_state(&vehicle_sub).unwrap() {
                vehicles.insert(v.sysid, v);
            }
            while let Some(s) = receive_state(&station_sub).unwrap() {
                stations.insert(s.sysid, s);
            }
            while let Some(m) = receive_msg::<_, MissionMsg>(&mission_sub).unwrap() {
                missions.insert(m.sysid, m);
            }
            if complete(&vehicles, &missions, &stations) {
                ok = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        if ok {
            // A plan is received and logged (execution comes later).
            let plans = plan_service(&node, &names).unwrap();
            let plan_pub = message_publisher(&plans, &PLAN_QOS).unwrap();
            let plan = PlanMsg {
                plan_id: 4242,
                planner_epoch: 1,
                based_on_state_version: 17,
                status: shared_types::PlanStatus::Optimal,
                energy_soc: 0.5,
                bound: 0.5,
                swaps: vec![],
                created_us: 0,
            };
            let log = std::fs::read_to_string(&bridge_log).unwrap_or_default();
            let t1 = Instant::now();
            let mut logged = false;
            while t1.elapsed() < Duration::from_secs(10) && !logged {
                publish_msg(&plan_pub, &plan).unwrap();
                std::thread::sleep(Duration::from_millis(100));
                let now = std::fs::read_to_string(&bridge_log).unwrap_or_default();
                logged = now.len() > log.len() && now.contains("plan_id=4242");
            }
            assert!(logged, "the bridge did not log the plan");
            // A plan naming a UAV the deployment does not have is refused
            // whole: logged, and said on swap_status (UAV 0, the plan's id).
            let swap_sub = subscriber(
                &swap_status_service(&node, &names).unwrap(),
                &SWAP_STATUS_QOS,
            )
            .unwrap();
            let rogue = PlanMsg {
                plan_id: 4243,
                swaps: vec![PlanSwap {
                    uav: 99,
                    station: station_ids[0],
                    after_waypoint: 1,
                    mission_seq: Some(2),
                    depart_s: 10.0,
                    arrive_station_s: 40.0,
                    resume_s: 130.0,
                }],
                ..plan.clone()
            };
            let t2 = Instant::now();
            let mut said = None;
            while t2.elapsed() < Duration::from_secs(10) && said.is_none() {
                publish_msg(&plan_pub, &rogue).unwrap();
                std::thread::sleep(Duration::from_millis(100));
                while let Some(s) = receive_state(&swap_sub).unwrap() {
                    if s.plan_id == 4243 {
                        said = Some(s);
                    }
                }
            }
            let s = said.expect("no refusal on swap_status");
            assert_eq!(
                (s.uav, s.station, s.phase()),
                (0, 0, Some(SwapPhase::Failed))
            );
            assert!(s.reason().contains("UAV 99"), "{}", s.reason());
            let log = std::fs::read_to_string(&bridge_log).unwrap_or_default();
            assert!(
                log.lines().any(|l| l.contains("plan refused whole")
                    && l.contains("plan_id=4243")
                    && l.contains("uav=99")),
                "{log}"
            );
            // Everything of the domain is its owner's alone, the global
            // management segment (iceoryx2 makes it writable by all) too.
            let mut files = shm_files(&cfg).unwrap();
            files.extend(walk(&iox_root));
            assert!(
                files
                    .iter()
                    .any(|f| f.to_string_lossy().ends_with(".global_mgmt"))
            );
            for f in &files {
                use std::os::unix::fs::MetadataExt;
                let mode = std::fs::symlink_metadata(f).map_or(0, |m| m.mode());
                assert_eq!(mode & 0o077, 0, "{} is {mode:o}", f.display());
            }
        }
        (ok, vehicles, missions, stations, expected_items)
    };
    let (ok, vehicles, missions, stations, expected_items) = result;
    let summary = format!(
        "vehicles {:?}\nmissions {:?}\nstations {:?}\nexpected items {expected_items:?}",
        vehicles
            .values()
            .map(|v| (
                v.sysid,
                v.lat_deg,
                v.lon_deg,
                v.soc,
                v.link_ok,
                v.mission_count,
                v.state_version
            ))
            .collect::<Vec<_>>(),
        missions
            .values()
            .map(|m| (m.sysid, m.mission_version, m.items.len()))
            .collect::<Vec<_>>(),
        stations
            .values()
            .map(|s| (s.sysid, s.slots, s.charged, s.state_version))
            .collect::<Vec<_>>(),
    );
    assert!(
        ok,
        "not everything arrived within 60 s:\n{summary}\nbridge log:\n{}",
        std::fs::read_to_string(&bridge_log).unwrap_or_default()
    );
    for (id, v) in &vehicles {
        let m = &missions[id];
        assert_eq!(v.mission_version, m.mission_version, "vehicle {id}");
        assert!(v.state_version > 0);
        // Home and the PX4 parameters as the simulator reports them: the
        // survey's speed and PX4-like vertical rates (climb 1.5, descent
        // 1.0 m/s), PX4's RTL altitude and thresholds.
        let home = v.home().unwrap();
        assert!((home[0] - v.lat_deg).abs() < 1e-5 && (home[1] - v.lon_deg).abs() < 1e-5);
        assert_eq!(v.param("MPC_XY_CRUISE"), Some(5.0), "vehicle {id}");
        assert_eq!(v.param("MPC_TKO_SPEED"), Some(1.5));
        assert_eq!(v.param("MPC_LAND_SPEED"), Some(1.0));
        assert_eq!(v.param("RTL_RETURN_ALT"), Some(60.0));
        assert_eq!(v.param("BAT_CRIT_THR"), Some(0.07));
        // The survey's vehicles start at their home inside the local frame.
        assert!(
            v.local_enu_m
                .iter()
                .all(|x| x.is_finite() && x.abs() < 5000.0)
        );
    }
    for s in stations.values() {
        assert!(s.charged <= s.slots);
        assert_eq!(s.charged, s.batteries().filter(|&c| c >= 95).count() as u8);
    }

    // SIGTERM stops the bridge cleanly.
    let status = bridge.terminate(Duration::from_secs(5));
    let log = std::fs::read_to_string(&bridge_log).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "bridge did not stop cleanly on SIGTERM: {status:?}\n{log}"
    );
    assert!(log.contains("bridge stopped"), "{log}");
    assert!(
        !log.contains("restarting"),
        "needless download restarts:\n{log}"
    );
    drop(sim);
    // SAFETY: the prefix is unique to this test process and every node of
    // the domain is gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
}

/// Every path under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = vec![dir.to_path_buf()];
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            out.extend(walk(&e.path()));
        } else {
            out.push(e.path());
        }
    }
    out
}

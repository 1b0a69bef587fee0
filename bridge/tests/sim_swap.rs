//! End to end plan execution: `droneport-sim` flying a one-UAV,
//! one-station scenario whose mission needs a battery swap, the `bridge`
//! with `--start-missions`, and this process publishing the planner's
//! optimal plan (`planner::search::solve`) for that scenario. The UAV must
//! land on the station, get a fresh pack, resume at Pk and finish its
//! mission without its SoC ever going below min_soc.

use std::path::{Path as FsPath, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use droneport_model::deployment::Deployment;
use droneport_model::geo::EnuFrame;
use iceoryx2::prelude::*;
use shared_types::ipc::*;

mod common;
use bridge::execution::GUARD_PLAN_ID;
use common::{ChildGuard, simulator_binary, test_domain, test_node};

const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 0.0];
const SPEEDUP: &str = "8";

/// A QGC WPL 110 line.
fn wpl(seq: u16, frame: u8, cmd: u16, p: [f64; 4], pos: [f64; 3]) -> String {
    format!(
        "{seq}\t0\t{frame}\t{cmd}\t{}\t{}\t{}\t{}\t{:.7}\t{:.7}\t{}\t1\n",
        p[0], p[1], p[2], p[3], pos[0], pos[1], pos[2]
    )
}

/// One UAV (5 m/s, 190 s battery) flying a 20 m high lawn-mower of about
/// 800 m that ends with a landing at home: too long for one battery. One
/// station 5 m beside W3 (seq 4), so the optimal swap is there.
fn write_scenario(dir: &FsPath) -> PathBuf {
    let enu = EnuFrame::new(ORIGIN);
    let g = |x: f64, y: f64, z: f64| enu.to_geodetic(&droneport_model::Point::new(x, y, z));
    let wp = [0.0; 4];
    let mut w = String::from("QGC WPL 110\n");
    w += &wpl(0, 3, 22, wp, g(0.0, 0.0, 20.0));
    w += &wpl(1, 2, 206, [25.0, 0.0, 1.0, 0.0], [0.0; 3]);
    w += &wpl(2, 3, 16, wp, g(0.0, 150.0, 20.0));
    w += &wpl(3, 3, 16, wp, g(60.0, 150.0, 20.0));
    w += &wpl(4, 3, 16, wp, g(60.0, 0.0, 20.0));
    w += &wpl(5, 3, 16, wp, g(120.0, 0.0, 20.0));
    w += &wpl(6, 3, 16, wp, g(120.0, 150.0, 20.0));
    w += &wpl(7, 2, 206, [0.0, 0.0, 0.0, 0.0], [0.0; 3]);
    w += &wpl(8, 3, 16, wp, g(0.0, 10.0, 20.0));
    w += &wpl(9, 3, 21, wp, g(0.0, 10.0, 0.0));
    std::fs::write(dir.join("uav1.waypoints"), w).unwrap();
    let s = g(60.0, 5.0, 0.0);
    let toml = format!(
        r#"name = "one-swap"
frame = "geodetic"
origin = [{}, {}, 0.0]

[planner]
min_soc = 0.2
safety_margin_s = 10.0

[[uav]]
id = 1
speed_mps = 5.0
max_flight_time_s = 190.0
# PX4-like: the simulator takes off and lands vertically (PX4's 1.5 / 0.7
# m/s without rates of the UAV's own), so the plan budgets it.
climb_mps = 1.5
descent_mps = 1.0
soc = 1.0
position = [{}, {}, 0.0]
mission = "uav1.waypoints"

[[station]]
id = 201
position = [{:.7}, {:.7}, 0.0]
batteries = 2
swap_time_s = 20.0
"#,
        ORIGIN[0], ORIGIN[1], ORIGIN[0], ORIGIN[1], s[0], s[1]
    );
    let path = dir.join("one-swap.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

#[test]
fn bridge_executes_a_planned_swap() {
    run(false, 0, true);
}

/// No planner at all: the bridge's reserve guard sends the UAV to the
/// station when its reserve is near, and it completes its mission.
#[test]
fn reserve_guard_swaps_without_a_plan() {
    run(false, 9, false);
}

/// The station's swap reboots the flight controller (`--power-cycle`):
/// current item 0, link back to PX4's fresh state; the resume must still
/// start at Pk.
#[test]
fn swap_with_power_cycle_resumes_at_pk() {
    run(true, 5, true);
}

fn run(power_cycle: bool, port_offset: u16, with_plan: bool) {
    let dir = tempfile::tempdir().unwrap();
    let scenario_path = write_scenario(dir.path());
    let scenario = droneport_model::scenario::load(&scenario_path).expect("scenario");
    let sol = planner::search::solve(&scenario, planner::search::Limits::default());
    assert_eq!(
        sol.status,
        shared_types::PlanStatus::Optimal,
        "{:?}",
        sol.reason
    );
    assert_eq!(sol.swaps[0].len(), 1, "one swap needed: {:?}", sol.swaps);
    let uav = &scenario.uavs[0];
    let (k, j) = sol.swaps[0][0];
    let pk = uav.route.seqs[k].expect("Pk is a mission item");
    assert_eq!(pk, 4, "the swap at W3, beside the station");
    let swaps: Vec<PlanSwap> = sol.swaps[0]
        .iter()
        .map(|&(k, j)| PlanSwap {
            uav: uav.id,
            station: scenario.stations[j].id,
            after_waypoint: k as u32,
            mission_seq: uav.route.seqs[k],
            depart_s: 0.0,
            arrive_station_s: 0.0,
            resume_s: 0.0,
        })
        .collect();
    let station_enu = scenario.stations[j].position;
    let min_soc = scenario.min_soc;

    let pid = std::process::id();
    let vehicle_port = 40000 + (pid % 1500) as u16 * 12 + port_offset;
    let station_port = vehicle_port + 2;
    let deployment =
        Deployment::for_scenario(&scenario, vehicle_port, station_port).expect("geodetic");
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&deployment).unwrap()).unwrap();
    let iox_root = dir.path().join("iox");
    std::fs::create_dir_all(&iox_root).unwrap();
    let iox_prefix = format!("dpsw_{pid}_{port_offset}_");
    let bridge_log = dir.path().join("bridge.log");

    let mut sim = ChildGuard::spawn(
        "droneport-sim",
        Command::new(simulator_binary())
            .arg("--scenario")
            .arg(&scenario_path)
            .args(["--speedup", SPEEDUP])
            // PX4 SITL's API link: it sends to the port the bridge binds
            // (`udpin`, the deployment's endpoint); its own is ephemeral.
            .args(["--vehicle-remote-port", &vehicle_port.to_string()])
            .args(["--vehicle-bind-port", "0"])
            // At 8x the bridge's 1 Hz GCS heartbeat is 8 simulated seconds
            // apart, too close to PX4's 10 s data-link-loss check.
            .arg("--no-gcs-required")
            .args(["--station-base-port", &station_port.to_string()])
            .args(power_cycle.then_some("--power-cycle"))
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
            .args(["--duration-s", "150"])
            .arg("--start-missions")
            .args(["--time-scale", SPEEDUP])
            .env("RUST_LOG", "bridge=info,warn")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&bridge_log).unwrap()),
    );

    let cfg = test_domain(&iox_root, &iox_prefix);
    let log = || std::fs::read_to_string(&bridge_log).unwrap_or_default();
    #[derive(Debug, Default)]
    struct Seen {
        published_at_version: Option<u64>,
        airborne: bool,
        min_soc: f32,
        on_pad: bool,
        swapped: bool,
        max_seq_after_swap: u16,
        finished: bool,
        last: Option<VehicleState>,
        phases: Vec<SwapPhase>,
        station_busy_with: Vec<(u8, u8)>,
    }
    let mut seen = Seen {
        min_soc: f32::INFINITY,
        ..Seen::default()
    };
    {
        let node = test_node(&cfg);
        let names = ServiceNames::new(&deployment.ipc.prefix).unwrap();
        let vehicle_sub = subscriber(
            &vehicle_state_service(&node, &names).unwrap(),
            &VEHICLE_STATE_QOS,
        )
        .unwrap();
        let plan_pub = message_publisher(&plan_service(&node, &names).unwrap(), &PLAN_QOS).unwrap();
        let swap_sub = subscriber(
            &swap_status_service(&node, &names).unwrap(),
            &SWAP_STATUS_QOS,
        )
        .unwrap();
        let station_sub = subscriber(
            &station_state_service(&node, &names).unwrap(),
            &STATION_STATE_QOS,
        )
        .unwrap();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(120) && !seen.finished {
            sim.assert_running();
            bridge.assert_running();
            while let Some(w) = receive_state(&swap_sub).unwrap() {
                let plan_id = if with_plan { 1 } else { GUARD_PLAN_ID };
                assert_eq!(
                    (w.uav, w.station, w.plan_id),
                    (1, 201, plan_id),
                    "{w:?} {}\n{}",
                    w.reason(),
                    log()
                );
                let p = w.phase().expect("a known phase");
                if seen.phases.last() != Some(&p) {
                    seen.phases.push(p);
                }
            }
            while let Some(st) = receive_state(&station_sub).unwrap() {
                let busy = (st.busy, st.swap_in_progress);
                if seen.station_busy_with.last() != Some(&busy) {
                    assert!(st.busy == 0 || st.swap_uav == 1, "{st:?}");
                    seen.station_busy_with.push(busy);
                }
            }
            while let Some(v) = receive_state(&vehicle_sub).unwrap() {
                if v.sysid != 1 {
                    continue;
                }
                if with_plan && seen.published_at_version.is_none() && v.mission_count == 10 {
                    let plan = PlanMsg {
                        plan_id: 1,
                        planner_epoch: 1,
                        based_on_state_version: v.state_version,
                        status: sol.status,
                        energy_soc: sol.energy,
                        bound: sol.bound,
                        swaps: swaps.clone(),
                        created_us: 0,
                    };
                    publish_msg(&plan_pub, &plan).unwrap();
                    seen.published_at_version = Some(v.state_version);
                }
                if v.landed_state == 2 {
                    seen.airborne = true;
                }
                if seen.airborne && v.soc.is_finite() {
                    seen.min_soc = seen.min_soc.min(v.soc);
                }
                let d = ((v.local_enu_m[0] - station_enu.x).powi(2)
                    + (v.local_enu_m[1] - station_enu.y).powi(2))
                .sqrt();
                if seen.airborne && v.landed_state == 1 && v.armed == 0 && d < 3.0 {
                    seen.on_pad = true;
                }
                if seen.on_pad && !seen.swapped && v.soc >= 0.97 {
                    seen.swapped = true;
                }
                if seen.swapped {
                    seen.max_seq_after_swap = seen.max_seq_after_swap.max(v.mission_seq);
                    if seen.max_seq_after_swap >= 9
                        && v.landed_state == 1
                        && v.armed == 0
                        && d > 3.0
                    {
                        seen.finished = true;
                    }
                }
                seen.last = Some(v);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let summary = format!("{seen:?}\nbridge log:\n{}", log());
    assert!(
        seen.published_at_version.is_some() || !with_plan,
        "no mission seen: {summary}"
    );
    assert!(
        seen.on_pad,
        "the UAV did not land on the station: {summary}"
    );
    assert!(seen.swapped, "no battery swap: {summary}");
    assert!(
        seen.finished,
        "the mission did not finish after the swap: {summary}"
    );
    assert!(
        f64::from(seen.min_soc) >= min_soc - 0.011,
        "SoC went down to {} (min {min_soc}): {summary}",
        seen.min_soc
    );
    let l = log();
    // Shown with --nocapture: what the bridge did.
    for line in l
        .lines()
        .filter(|l| l.contains("swap") || l.contains("mission"))
    {
        eprintln!("{line}");
    }
    eprintln!("min SoC {}", seen.min_soc);
    assert!(l.contains("swap finished"), "{l}");
    assert_eq!(l.contains("reserve guard"), !with_plan, "{l}");
    assert!(!l.contains("swap failed"), "{l}");
    // Every phase was published, in order. No Uploading: a power cycle
    // keeps the mission (PX4 stores it in dataman), as CheckMission finds.
    use SwapPhase::*;
    let expected = [
        WaitPk,
        ToStation,
        Landing,
        Swapping,
        CheckMission,
        Starting,
        BackToPk,
    ];
    let ends = [Restoring, Done];
    let done = seen
        .phases
        .strip_suffix(&ends)
        .or_else(|| seen.phases.strip_suffix(&[Done]));
    assert_eq!(done, Some(&expected[..]), "swap status: {:?}", seen.phases);
    // The station was busy with the UAV on its pad, swapping in between.
    assert!(
        seen.station_busy_with
            .windows(3)
            .any(|w| w == [(1, 0), (1, 1), (1, 0)]),
        "station busy/swap_in_progress: {:?}",
        seen.station_busy_with
    );
    assert_eq!(
        seen.station_busy_with.last(),
        Some(&(0, 0)),
        "pad free at the end"
    );
    assert!(!l.contains("swap refused"), "{l}");

    let status = bridge.terminate(Duration::from_secs(5));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    drop(sim);
    // SAFETY: the prefix is unique to this test process and every node of
    // the domain is gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
}

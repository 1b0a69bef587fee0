//! Third-party MAVLink clients fly our PX4-like simulator: `droneport-sim`
//! runs a one-UAV scenario on a free loopback port at 8x, and a real
//! ground-station library (pymavlink, MAVSDK 4) connects over UDP, uploads
//! a mission around home, downloads and compares it, arms, starts it and
//! follows it to the landing (the peers in `tests/peers/`, README there).
//! Each peer checks what it saw and prints a JSON summary; the tests here
//! check the summary against what the scenario implies: heartbeat rate in
//! simulated time, the PX4 mission-protocol details, every item reached,
//! the flight time (as the model budgets it, vertical rates included) and
//! the battery drain (flight time / max flight time).

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use droneport_tests::{Reap, simulator_bin, venv_python};
use serde_json::Value;

/// Simulated seconds per wall second: a ~35 s mission in ~4.5 s.
const SPEEDUP: f64 = 8.0;
const SPEED_MPS: f64 = 8.0;
/// The UAV's vertical rates (the simulator flies them, PX4-like).
const CLIMB_MPS: f64 = 2.0;
const DESCENT_MPS: f64 = 1.0;
const MAX_FLIGHT_TIME_S: f64 = 300.0;
const SOC: f64 = 0.9;
const ORIGIN: [f64; 3] = [49.720_683_9, 13.368_098_9, 350.0];
/// Wall-clock limit for one peer run (its own timeouts are shorter).
const PEER_LIMIT: Duration = Duration::from_secs(150);

fn peer_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("peers")
        .join(name)
}

/// A port the OS just handed out (free a moment ago; the simulator's bind
/// is retried on another one if it was taken in between).
fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("bind an ephemeral UDP port")
        .port()
}

/// One UAV (sysid 1) on the ground at the origin, 90 % charged, no stations.
fn write_scenario(dir: &Path) -> PathBuf {
    let path = dir.join("one_uav.toml");
    let [lat, lon, alt] = ORIGIN;
    let text = format!(
        "name = \"third-party\"\n\
         frame = \"geodetic\"\n\
         origin = [{lat}, {lon}, {alt}]\n\n\
         [planner]\nmin_soc = 0.2\nsafety_margin_s = 0.0\n\n\
         [[uav]]\nid = 1\nspeed_mps = {SPEED_MPS}\nmax_flight_time_s = {MAX_FLIGHT_TIME_S}\n\
         climb_mps = {CLIMB_MPS}\ndescent_mps = {DESCENT_MPS}\n\
         soc = {SOC}\nposition = [{lat}, {lon}, 0.0]\n\
         waypoints = [[49.7210, 13.3685, 20.0]]\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// A running simulator: its guard, the vehicle's port and its log file.
struct Sim {
    _child: Reap,
    port: u16,
    log: PathBuf,
}

impl Sim {
    fn start(dir: &Path) -> Sim {
        Sim::start_with(dir, &[])
    }

    /// With `extra` arguments (`--param`, ...).
    fn start_with(dir: &Path, extra: &[&str]) -> Sim {
        let scenario = write_scenario(dir);
        let log = dir.join("sim.log");
        for _ in 0..5 {
            let port = free_udp_port();
            let child = Command::new(simulator_bin())
                .arg("--scenario")
                .arg(&scenario)
                .args(["--speedup", &SPEEDUP.to_string()])
                // The peers `udpout` to the vehicle's bind port (PX4's
                // 14580 + i); the port it sends to from boot is free.
                .args(["--vehicle-bind-port", &port.to_string()])
                .args(["--vehicle-remote-port", &free_udp_port().to_string()])
                .args(["--station-base-port", &free_udp_port().to_string()])
                // Ends by itself (simulated seconds) should the guard not run.
                .args(["--duration-s", "1200"])
                .args(extra)
                .env("RUST_LOG", "info")
                .env("NO_COLOR", "1")
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&log).unwrap())
                .spawn()
                .expect("start droneport-sim");
            let mut child = Reap(child);
            let until = Instant::now() + Duration::from_secs(10);
            while Instant::now() < until {
                let text = std::fs::read_to_string(&log).unwrap_or_default();
                if text.contains("simulation running") {
                    return Sim {
                        _child: child,
                        port,
                        log,
                    };
                }
                if child.0.try_wait().unwrap().is_some() {
                    // Reaped: nothing to stop, and its pid may be reused.
                    std::mem::forget(child);
                    assert!(text.contains("binding"), "droneport-sim failed:\n{text}");
                    break; // the port was taken after all: another one
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        panic!(
            "droneport-sim did not start:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
    }

    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(30)..].join("\n")
    }
}

/// What a peer run left: exit code, its JSON summary, and everything for messages.
struct PeerRun {
    code: Option<i32>,
    summary: Value,
    context: String,
}

/// Runs `python tests/peers/SCRIPT ARGS...` with a wall-clock limit.
fn run_peer(dir: &Path, script: &str, args: &[String], sim: Option<&Sim>) -> PeerRun {
    let out_path = dir.join(format!("{script}.stdout"));
    let err_path = dir.join(format!("{script}.stderr"));
    let child = Command::new(venv_python())
        .arg(peer_script(script))
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("start {script}: {e}"));
    let mut child = Reap(child);
    let until = Instant::now() + PEER_LIMIT;
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break Some(s);
        }
        if Instant::now() > until {
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if status.is_some() {
        // Reaped: nothing to stop, and its pid may be reused.
        std::mem::forget(child);
    } else {
        drop(child); // SIGTERM, then SIGKILL
    }
    let stdout = std::fs::read_to_string(&out_path).unwrap_or_default();
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    let sim_log = sim.map(Sim::log_tail).unwrap_or_default();
    let context = format!(
        "{script} {args:?}\nexit: {status:?}\nstdout:\n{stdout}\nstderr:\n{stderr}\n\
         simulator log (tail):\n{sim_log}"
    );
    assert!(
        status.is_some(),
        "{script} did not finish in {PEER_LIMIT:?}\n{context}"
    );
    let summary = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str::<Value>(l).ok())
        .unwrap_or_else(|| panic!("no JSON summary on stdout\n{context}"));
    PeerRun {
        code: status.and_then(|s| s.code()),
        summary,
        context,
    }
}

fn num(v: &Value, path: &str, ctx: &str) -> f64 {
    v.pointer(path)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{path} missing or not a number\n{ctx}"))
}

fn seqs(v: &Value, path: &str, ctx: &str) -> Vec<u64> {
    v.pointer(path)
        .and_then(Value::as_array)
        .unwrap_or_else(|| panic!("{path} missing\n{ctx}"))
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect()
}

fn common_args(sim: &Sim, alt: f64) -> Vec<String> {
    [
        "--port",
        &sim.port.to_string(),
        "--sysid",
        "1",
        "--speedup",
        &SPEEDUP.to_string(),
        "--alt",
        &alt.to_string(),
        "--speed",
        &SPEED_MPS.to_string(),
        "--climb",
        &CLIMB_MPS.to_string(),
        "--descent",
        &DESCENT_MPS.to_string(),
        "--timeout",
        "10",
        "--flight-timeout",
        "60",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// What both peers saw, checked against the scenario: the heartbeat at 1 Hz
/// of simulated time, every item reached in order, MISSION_CURRENT rising
/// through every positional item and kept on disarm (PX4 2026), the flight
/// through every target to a landing at home, its duration (the model's,
/// with vertical rates) and the battery drain (duration / max flight time).
fn check_flight(s: &Value, ctx: &str, items: u64, max_alt_m: f64) {
    assert_eq!(s["ok"], true, "{ctx}");
    assert_eq!(s["mission"]["items"], items, "{ctx}");
    assert_eq!(s["mission"]["download_equal"], true, "{ctx}");

    let mean = num(s, "/heartbeat/sim_interval_mean_s", ctx);
    assert!(
        (mean - 1.0).abs() < 0.02,
        "heartbeat period {mean} s\n{ctx}"
    );
    assert!(num(s, "/heartbeat/sim_interval_max_s", ctx) < 1.1, "{ctx}");
    let wall_hz = num(s, "/heartbeat/wall_rate_hz", ctx);
    assert!(
        (0.5 * SPEEDUP..=1.5 * SPEEDUP).contains(&wall_hz),
        "heartbeat {wall_hz} Hz of wall time at {SPEEDUP}x\n{ctx}"
    );
    // Mission mode (Hold may show between arming and the start).
    let modes = s["heartbeat"]["modes_in_flight"].as_array().unwrap();
    assert!(modes.contains(&"0x04040000".into()), "{ctx}");
    assert!(
        modes.iter().all(|m| m == "0x04040000" || m == "0x03040000"),
        "{ctx}"
    );
    assert_eq!(s["heartbeat"]["armed_seen"], true, "{ctx}");

    let all: Vec<u64> = (0..items).collect();
    assert_eq!(seqs(s, "/progress/reached", ctx), all, "{ctx}");
    let current = seqs(s, "/progress/mission_current", ctx);
    assert!(current.windows(2).all(|w| w[0] < w[1]), "{ctx}");
    assert_eq!(current.first(), Some(&0), "{ctx}");
    assert_eq!(current.last(), Some(&(items - 1)), "{ctx}");
    assert!(
        seqs(s, "/progress/mission_current_after_disarm", ctx).is_empty(),
        "PX4 2026 keeps the current item on disarm\n{ctx}"
    );
    assert_eq!(s["progress"]["complete_state_seen"], true, "{ctx}");

    let max_alt = num(s, "/position/max_rel_alt_m", ctx);
    assert!(
        (max_alt - max_alt_m).abs() < 0.1,
        "max altitude {max_alt}, expected {max_alt_m}\n{ctx}"
    );
    assert!(
        num(s, "/position/max_dist_from_home_m", ctx) > 60.0,
        "{ctx}"
    );
    for m in s["position"]["target_miss_m"].as_array().unwrap() {
        assert!(m.as_f64().unwrap() < 0.5, "a target missed\n{ctx}");
    }
    assert!(
        num(s, "/position/final_dist_from_home_m", ctx) < 0.5,
        "{ctx}"
    );
    assert!(
        num(s, "/position/final_rel_alt_m", ctx).abs() < 0.05,
        "{ctx}"
    );
    let airborne = num(s, "/position/airborne_sim_s", ctx);
    let expected = num(s, "/mission/model_flight_s", ctx);
    // The simulator flies PX4's profile, the model straight legs at cruise
    // speed: each waypoint costs at most a stop and a start (v / a at
    // MPC_ACC_HOR 3 m/s², 2.7 s at 8 m/s, plus the jerk limit), the landing
    // profile (1.5 m/s above 10 m) is at most a few seconds faster than
    // the model's descent rate.
    let items = num(s, "/mission/items", ctx);
    assert!(
        airborne >= expected - 5.0 && airborne <= expected + 4.5 * items,
        "airborne {airborne} s of simulated time, the model budgets {expected} s \
         ({items} items)\n{ctx}"
    );

    let start = num(s, "/battery/start_pct", ctx);
    let end = num(s, "/battery/end_pct", ctx);
    // Whole percent, floored as PX4 reports it, after the armed seconds
    // before take-off (the battery drains with armed time).
    assert!(
        (0.0..=1.0).contains(&(SOC * 100.0 - start)),
        "battery at take-off {start} %, SoC {SOC}\n{ctx}"
    );
    // Whole percent at both ends: within 1 % of the airborne drain; more
    // only by the armed seconds on the ground (before take-off, which a
    // loaded machine stretches at 8x, and before the auto-disarm), up to
    // 6 s of simulated time (2 %).
    let drop = 100.0 * airborne / MAX_FLIGHT_TIME_S;
    let fell = start - end;
    assert!(
        fell >= drop - 1.0 && fell <= drop + 1.0 + 100.0 * 6.0 / MAX_FLIGHT_TIME_S,
        "battery {start} -> {end} %, expected a {drop:.2} % drop\n{ctx}"
    );
    assert_eq!(s["landed"], true, "{ctx}");
    assert_eq!(s["disarmed"], true, "{ctx}");
}

/// pymavlink as the ground station: a take-off, three waypoints, a
/// DO_CHANGE_SPEED, back over home and a NAV_LAND there; ARM_DISARM then
/// MISSION_START.
#[test]
fn pymavlink_flies_a_mission_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let sim = Sim::start(dir.path());
    let alt = 20.0;
    let run = run_peer(
        dir.path(),
        "pymavlink_client.py",
        &common_args(&sim, alt),
        Some(&sim),
    );
    let (s, ctx) = (&run.summary, run.context.as_str());
    assert_eq!(run.code, Some(0), "{ctx}");
    assert_eq!(s["client"], "pymavlink", "{ctx}");
    // The highest waypoint is 10 m above the take-off altitude.
    check_flight(s, ctx, 7, alt + 10.0);
    // Every frame MAVLink 2, a quadrotor PX4, and PX4's fresh-link upload:
    // the legacy MISSION_REQUEST first, MISSION_REQUEST_INT after.
    assert_eq!(s["heartbeat"]["non_mavlink2_frames"], 0, "{ctx}");
    assert_eq!(s["heartbeat"]["bad_frames"], 0, "{ctx}");
    assert!(num(s, "/heartbeat/mavlink2_frames", ctx) > 1000.0, "{ctx}");
    assert_eq!(s["heartbeat"]["type"], 2, "{ctx}");
    assert_eq!(s["heartbeat"]["autopilot"], 12, "{ctx}");
    assert_eq!(
        s["mode_before"], "0x03040000",
        "fresh vehicle in Hold\n{ctx}"
    );
    let reqs: Vec<&str> = s["mission"]["upload_requests"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap())
        .collect();
    assert_eq!(reqs.len(), 7, "{ctx}");
    assert!(
        reqs.iter().all(|r| *r == "MISSION_REQUEST_INT"),
        "PX4 2026: MISSION_REQUEST_INT from seq 0\n{ctx}"
    );
    // The DO_CHANGE_SPEED (seq 2) takes no time: reached with its waypoint.
    let reached = s["position"]["reached_sim_s"].as_array().unwrap();
    assert_eq!(reached[1], reached[2], "{ctx}");
    assert_eq!(num(s, "/battery/before_pct", ctx), 90.0, "{ctx}");
}

/// pymavlink and PX4's parameter protocol: the vehicle lists every
/// parameter it simulates (the contract's VEHICLE_PARAMS first) with the
/// values it flies (its scenario rates, and a `--param` given at start),
/// echoes a PARAM_SET with the new value and keeps it, answers nothing to
/// an unknown name and ignores a set of the wrong type, as PX4 does.
#[test]
fn pymavlink_sets_and_reads_parameters_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let sim = Sim::start_with(
        dir.path(),
        &[
            "--param",
            "0:MPC_LAND_CRWL=0.4",
            "--param",
            "all:MPC_Z_VEL_MAX_UP=4",
        ],
    );
    let args: Vec<String> = [
        "--port",
        &sim.port.to_string(),
        "--set",
        "MPC_Z_V_AUTO_UP=2.5",
        "--set",
        "NAV_ACC_RAD=4",
        "--int-set",
        "MPC_TKO_SPEED",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let run = run_peer(dir.path(), "pymavlink_params.py", &args, Some(&sim));
    let (s, ctx) = (&run.summary, run.context.as_str());
    assert_eq!(run.code, Some(0), "{ctx}");
    assert_eq!(s["ok"], true, "{ctx}");
    let names: Vec<&str> = s["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names.len() as f64, num(s, "/count", ctx), "{ctx}");
    assert_eq!(
        names[..8],
        shared_types::ipc::VEHICLE_PARAMS,
        "the contract's first\n{ctx}"
    );
    for n in [
        "MPC_Z_VEL_MAX_UP",
        "MPC_Z_VEL_MAX_DN",
        "MPC_LAND_CRWL",
        "MPC_ACC_HOR",
        "MPC_JERK_AUTO",
        "NAV_ACC_RAD",
        "MPC_XY_TRAJ_P",
    ] {
        assert!(names.contains(&n), "{n} listed\n{ctx}");
    }
    // What it flies: the scenario's speed and rates, the flags'.
    let value = |n: &str| num(s, &format!("/values/{n}"), ctx);
    assert_eq!(value("MPC_XY_CRUISE"), SPEED_MPS, "{ctx}");
    assert_eq!(value("MPC_TKO_SPEED"), CLIMB_MPS, "{ctx}");
    assert_eq!(value("MPC_Z_V_AUTO_DN"), DESCENT_MPS, "{ctx}");
    assert_eq!(value("MPC_LAND_CRWL"), f64::from(0.4f32), "{ctx}");
    assert_eq!(value("MPC_Z_VEL_MAX_UP"), 4.0, "{ctx}");
    // Sets echoed and kept (read back by index).
    assert_eq!(num(s, "/echoes/MPC_Z_V_AUTO_UP", ctx), 2.5, "{ctx}");
    assert_eq!(num(s, "/by_index/MPC_Z_V_AUTO_UP", ctx), 2.5, "{ctx}");
    assert_eq!(num(s, "/by_index/NAV_ACC_RAD", ctx), 4.0, "{ctx}");
    // No answer to an unknown name; an INT32 set changes nothing.
    assert_eq!(s["after_unknown"], "MPC_XY_CRUISE", "{ctx}");
    assert_eq!(s["after_int"]["name"], "MPC_TKO_SPEED", "{ctx}");
    assert_eq!(num(s, "/after_int/value", ctx), CLIMB_MPS, "{ctx}");
}

/// MAVSDK 4 (its C++ core) as the ground station: MissionRaw upload and
/// download, Action.arm, MissionRaw.start_mission, Telemetry and
/// MavlinkDirect observing; a take-off, three waypoints and an RTL item.
/// The upload only works because the simulator, like PX4, answers MAVSDK's
/// MAV_MISSION_UNSUPPORTED to its legacy MISSION_REQUEST with
/// MISSION_REQUEST_INT.
#[test]
fn mavsdk_flies_a_mission_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let sim = Sim::start(dir.path());
    let alt = 25.0;
    let mut args = common_args(&sim, alt);
    args.extend(["--total-timeout".to_string(), "120".to_string()]);
    let run = run_peer(dir.path(), "mavsdk_client.py", &args, Some(&sim));
    let (s, ctx) = (&run.summary, run.context.as_str());
    assert_eq!(run.code, Some(0), "{ctx}");
    assert_eq!(s["client"], "mavsdk", "{ctx}");
    assert_eq!(s["mavsdk_version"], "v4.1.0", "{ctx}");
    assert_eq!(
        s["autopilot"],
        serde_json::json!({"sysid": 1, "autopilot_type": "PX4",
                           "vehicle_type": "MULTICOPTER", "component_ids": [1]}),
        "{ctx}"
    );
    // RTL climbs to 60 m above home (PX4's RTL_RETURN_ALT) before it returns.
    check_flight(s, ctx, 5, 60.0);
    assert_eq!(
        s["heartbeat"]["type_autopilot_version"],
        serde_json::json!([[2, 12, 3]]),
        "{ctx}"
    );
    assert_eq!(
        s["mode_before"], "0x03040000",
        "fresh vehicle in Hold\n{ctx}"
    );
    assert_eq!(s["mission"]["upload"], "SUCCESS", "{ctx}");
    assert_eq!(s["mission"]["download"], "SUCCESS", "{ctx}");
    // The upload replaced the scenario's mission: a new opaque id, kept in flight.
    let id = &s["mission"]["mission_id"];
    assert_ne!(id, &s["mission"]["mission_id_before"], "{ctx}");
    assert_eq!(
        s["progress"]["mission_ids_in_flight"],
        serde_json::json!([id]),
        "{ctx}"
    );
    assert_eq!(s["progress"]["mission_finished"], true, "{ctx}");
    let progress = s["progress"]["mission_raw_progress"].as_array().unwrap();
    assert!(
        progress.contains(&serde_json::json!([5, 5])),
        "MissionRaw progress reaches 5/5\n{ctx}"
    );
    assert_eq!(
        s["progress"]["telemetry_flight_modes"],
        serde_json::json!(["HOLD", "MISSION"]),
        "{ctx}"
    );
}

/// Both peers fail clearly, and in bounded time, when no vehicle answers.
#[test]
fn peers_fail_clearly_without_a_vehicle() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port().to_string();
    for (script, what) in [
        (
            "pymavlink_client.py",
            "timed out after 2.0 s waiting for HEARTBEAT",
        ),
        ("mavsdk_client.py", "no autopilot found"),
    ] {
        let t0 = Instant::now();
        let args: Vec<String> = ["--port", &port, "--timeout", "2"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let run = run_peer(dir.path(), script, &args, None);
        let ctx = run.context.as_str();
        assert_eq!(run.code, Some(1), "{ctx}");
        assert_eq!(run.summary["ok"], false, "{ctx}");
        let failed = run.summary["failed"].as_str().unwrap_or_default();
        assert!(failed.contains(what), "{ctx}");
        assert!(ctx.contains("FAILED"), "the reason on stderr too\n{ctx}");
        assert!(t0.elapsed() < Duration::from_secs(30), "{ctx}");
    }
}

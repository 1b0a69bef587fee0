//! Who may command a UAV, end to end over real UDP on loopback: the real
//! `bridge` binary with signed (or unsigned) links, against the real
//! `droneport-sim` signing with the same key or another, against a
//! pymavlink vehicle (`tests/peers/pymavlink_signed_vehicle.py`, pymavlink's
//! own signing), and against a spoofer socket. What the bridge believes is
//! read from its published state; what it dropped, from its log's totals.

use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use droneport_model::deployment::{Deployment, LinkSigningConfig};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use mavlink::dialects::common::{
    GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, MavMessage, SYS_STATUS_DATA,
};
use shared_types::ipc::*;

mod common;
use common::{ChildGuard, python, repo, simulator_binary, test_domain, test_node};

const KEY: &str = "3f9a0c4e1b7d2a6f58e3c1b0a9d8e7f6051423c7b6a5948372615f4e3d2c1b0a";
const OTHER_KEY: &str = "c0ffee0000000000000000000000000000000000000000000000000000decade";

/// Ports of one test: `n` (0..16) apart within this process.
fn ports(n: u16) -> (u16, u16) {
    let base = 41000 + (std::process::id() % 100) as u16 * 200 + n * 12;
    (base, base + 6)
}

/// A key file of mode 0600 in `dir`.
fn key_file(dir: &Path, name: &str, hex: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join(name);
    std::fs::write(&p, format!("{hex}\n")).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// Every link of `d` signed with the key file `site.key` next to it.
fn sign_all(d: &mut Deployment) {
    let cfg = |i: usize| {
        Some(LinkSigningConfig {
            key_file: "site.key".into(),
            link_id: i as u8,
            allow_mavlink1: false,
        })
    };
    for (i, v) in d.vehicles.iter_mut().enumerate() {
        v.signing = cfg(i);
    }
    for (j, s) in d.stations.iter_mut().enumerate() {
        s.signing = cfg(10 + j);
    }
}

/// A bridge run in its own iceoryx2 domain, its log in a file.
struct Run {
    /// Kept until the run ends: the deployment, keys and log are in it.
    _dir: tempfile::TempDir,
    bridge: ChildGuard,
    log: PathBuf,
    cfg: iceoryx2::config::Config,
    prefix: String,
}

impl Run {
    fn start(d: &Deployment, dir: tempfile::TempDir, tag: &str) -> Run {
        let config = dir.path().join("deployment.toml");
        std::fs::write(&config, toml::to_string(d).unwrap()).unwrap();
        let iox_root = dir.path().join("iox");
        std::fs::create_dir_all(&iox_root).unwrap();
        let iox_prefix = format!("dpsg_{}_{tag}_", std::process::id());
        let log = dir.path().join("bridge.log");
        let bridge = ChildGuard::spawn(
            "bridge",
            Command::new(env!("CARGO_BIN_EXE_bridge"))
                .arg("--config")
                .arg(&config)
                .arg("--iox-root")
                .arg(&iox_root)
                .args(["--iox-prefix", &iox_prefix])
                .args(["--duration-s", "90"])
                .env("RUST_LOG", "bridge=info,warn")
                .env("NO_COLOR", "1")
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&log).unwrap()),
        );
        let cfg = test_domain(&iox_root, &iox_prefix);
        Run {
            _dir: dir,
            bridge,
            log,
            cfg,
            prefix: d.ipc.prefix.clone(),
        }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Stops the bridge (its totals are logged at stop) and returns its log.
    fn stop(&mut self) -> String {
        self.bridge.terminate(Duration::from_secs(5));
        self.log()
    }
}

/// The highest `field=N` of the bridge's drop totals for `link`.
fn dropped(log: &str, link: &str, field: &str) -> u64 {
    log.lines()
        .filter(|l| {
            l.contains("frames dropped, not believed") && l.contains(&format!("link={link} "))
        })
        .filter_map(|l| {
            let at = l.find(&format!(" {field}="))? + field.len() + 2;
            l[at..]
                .split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        })
        .max()
        .unwrap_or(0)
}

/// Vehicle states received for `wait`, by system, every one kept.
fn collect(
    sub: &Subscriber<ipc::Service, VehicleState, ()>,
    wait: Duration,
    mut done: impl FnMut(&BTreeMap<u8, Vec<VehicleState>>) -> bool,
) -> BTreeMap<u8, Vec<VehicleState>> {
    let mut seen: BTreeMap<u8, Vec<VehicleState>> = BTreeMap::new();
    let t0 = Instant::now();
    while t0.elapsed() < wait {
        while let Some(v) = receive_state(sub).unwrap() {
            seen.entry(v.sysid).or_default().push(v);
        }
        if done(&seen) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    seen
}

fn located(states: Option<&Vec<VehicleState>>) -> bool {
    states.is_some_and(|s| s.iter().any(|v| v.lat_deg.is_finite() && v.lat_deg != 0.0))
}

/// The simulator's survey on the ports of `n`, signing with `key` if given.
fn simulator(n: u16, key: Option<&Path>, log: &Path) -> ChildGuard {
    match key {
        Some(k) => simulator_with(n, &["--signing-key".as_ref(), k.as_os_str()], log),
        None => simulator_with(n, &[], log),
    }
}

/// The simulator's survey on the ports of `n` with `extra` arguments.
fn simulator_with(n: u16, extra: &[&std::ffi::OsStr], log: &Path) -> ChildGuard {
    let (vehicle_port, station_port) = ports(n);
    let mut cmd = Command::new(simulator_binary());
    cmd.args(["--speedup", "5"])
        .args(["--vehicle-remote-port", &vehicle_port.to_string()])
        .args(["--vehicle-bind-port", "0"])
        .args(["--station-base-port", &station_port.to_string()])
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .args(extra);
    ChildGuard::spawn("droneport-sim", &mut cmd)
}

fn survey_deployment(n: u16) -> Deployment {
    let scenario = droneport_model::survey::builtin_survey().expect("built-in survey");
    let (v, s) = ports(n);
    Deployment::for_scenario(&scenario, v, s).expect("geodetic survey")
}

#[test]
fn simulator_signing_with_the_key_is_believed_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    let key = key_file(dir.path(), "site.key", KEY);
    let mut d = survey_deployment(0);
    sign_all(&mut d);
    let sim_log = dir.path().join("sim.log");
    let mut sim = simulator(0, Some(&key), &sim_log);
    let mut run = Run::start(&d, dir, "ok");
    let node = test_node(&run.cfg);
    let names = ServiceNames::new(&run.prefix).unwrap();
    let sub = subscriber(
        &vehicle_state_service(&node, &names).unwrap(),
        &VEHICLE_STATE_QOS,
    )
    .unwrap();
    let stations = subscriber(
        &station_state_service(&node, &names).unwrap(),
        &STATION_STATE_QOS,
    )
    .unwrap();
    let ids: Vec<u8> = d.vehicles.iter().map(|v| v.sysid).collect();
    let seen = collect(&sub, Duration::from_secs(60), |s| {
        ids.iter().all(|id| {
            // Located, and its mission downloaded: the simulator believed
            // the bridge's signed requests too.
            s.get(id)
                .is_some_and(|v| located(Some(v)) && v.iter().any(|x| x.mission_count > 0))
        })
    });
    // The stations' BATTERY_STATUS, patched then signed, believed too.
    let mut slots: BTreeMap<u8, u8> = BTreeMap::new();
    let t0 = Instant::now();
    while slots.len() < d.stations.len() && t0.elapsed() < Duration::from_secs(20) {
        while let Some(st) = receive_state(&stations).unwrap() {
            if st.slots > 0 {
                slots.insert(st.sysid, st.slots);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    sim.assert_running();
    let log = run.stop();
    assert_eq!(
        slots.len(),
        d.stations.len(),
        "stations {slots:?}; log:\n{log}"
    );
    for id in &ids {
        let s = seen.get(id);
        assert!(
            located(s) && s.unwrap().iter().any(|x| x.mission_count > 0),
            "vehicle {id} not published with position and mission; bridge log:\n{log}"
        );
        let link = format!("vehicle {id}");
        assert_eq!(dropped(&log, &link, "bad_signature"), 0, "{log}");
        assert_eq!(dropped(&log, &link, "unsigned"), 0, "{log}");
    }
    let sim_text = std::fs::read_to_string(&sim_log).unwrap();
    assert!(
        !sim_text.contains("refused by signing"),
        "the simulator refused the bridge's frames:\n{sim_text}"
    );
}

#[test]
fn simulator_takes_per_vehicle_keys_from_the_deployment() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = survey_deployment(11);
    sign_all(&mut d);
    // Each vehicle its own key; the stations share the site's.
    key_file(dir.path(), "site.key", KEY);
    for (i, v) in d.vehicles.iter_mut().enumerate() {
        let name = format!("uav{}.key", v.sysid);
        let hex: String = KEY
            .chars()
            .rev()
            .skip(2)
            .chain(format!("{i:02x}").chars())
            .collect();
        key_file(dir.path(), &name, &hex);
        v.signing.as_mut().unwrap().key_file = name.into();
    }
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&d).unwrap()).unwrap();
    let sim_log = dir.path().join("sim.log");
    let mut sim = simulator_with(
        11,
        &["--signing-deployment".as_ref(), config.as_os_str()],
        &sim_log,
    );
    let mut run = Run::start(&d, dir, "perkey");
    let node = test_node(&run.cfg);
    let names = ServiceNames::new(&run.prefix).unwrap();
    let sub = subscriber(
        &vehicle_state_service(&node, &names).unwrap(),
        &VEHICLE_STATE_QOS,
    )
    .unwrap();
    let ids: Vec<u8> = d.vehicles.iter().map(|v| v.sysid).collect();
    let ok = |s: &BTreeMap<u8, Vec<VehicleState>>| {
        ids.iter().all(|id| {
            s.get(id)
                .is_some_and(|v| located(Some(v)) && v.iter().any(|x| x.mission_count > 0))
        })
    };
    let seen = collect(&sub, Duration::from_secs(60), ok);
    sim.assert_running();
    let log = run.stop();
    assert!(
        ok(&seen),
        "not every vehicle believed both ways; log:\n{log}"
    );
    for id in &ids {
        assert_eq!(
            dropped(&log, &format!("vehicle {id}"), "bad_signature"),
            0,
            "{log}"
        );
    }
}

#[test]
fn simulator_with_another_key_or_unsigned_is_dropped_and_counted() {
    for (n, other) in [(1u16, Some(OTHER_KEY)), (2, None)] {
        let dir = tempfile::tempdir().unwrap();
        key_file(dir.path(), "site.key", KEY);
        let sim_key = other.map(|k| key_file(dir.path(), "other.key", k));
        let mut d = survey_deployment(n);
        sign_all(&mut d);
        let sim_log = dir.path().join("sim.log");
        let mut sim = simulator(n, sim_key.as_deref(), &sim_log);
        let mut run = Run::start(&d, dir, &format!("bad{n}"));
        let node = test_node(&run.cfg);
        let names = ServiceNames::new(&run.prefix).unwrap();
        let sub = subscriber(
            &vehicle_state_service(&node, &names).unwrap(),
            &VEHICLE_STATE_QOS,
        )
        .unwrap();
        let seen = collect(&sub, Duration::from_secs(8), |_| false);
        sim.assert_running();
        let log = run.stop();
        for v in &d.vehicles {
            assert!(
                !located(seen.get(&v.sysid)),
                "vehicle {} believed with {other:?}: {:?}",
                v.sysid,
                seen.get(&v.sysid).and_then(|s| s.last())
            );
            let link = format!("vehicle {}", v.sysid);
            let field = if other.is_some() {
                "bad_signature"
            } else {
                "unsigned"
            };
            assert!(
                dropped(&log, &link, field) > 0,
                "{link} {field}; log:\n{log}"
            );
        }
        if other.is_some() {
            // And the other way: the simulator refuses the bridge's frames.
            let sim_text = std::fs::read_to_string(&sim_log).unwrap();
            assert!(
                sim_text.contains("refused by signing"),
                "the simulator believed a bridge with another key:\n{sim_text}"
            );
        }
    }
}

/// What a pymavlink run saw.
struct PyRun {
    /// The peer's JSON line.
    report: serde_json::Value,
    /// Vehicle 1's states as published.
    states: Vec<VehicleState>,
    /// The bridge's log.
    log: String,
    /// `signing-timestamp` in the state directory after the run.
    saved: Option<u64>,
}

/// The pymavlink vehicle against a one-vehicle deployment whose state
/// directory holds `floor` as a previous run's signing timestamp.
fn pymavlink_run(
    n: u16,
    signed: bool,
    peer_key: Option<&str>,
    mavlink1: bool,
    floor: Option<u64>,
) -> PyRun {
    let dir = tempfile::tempdir().unwrap();
    let state_dir = dir.path().join("bridge-state");
    let timestamp_file = state_dir.join(bridge::persist::signing::TIMESTAMP_FILE);
    if let Some(f) = floor {
        std::fs::create_dir_all(&state_dir).unwrap();
        std::fs::write(&timestamp_file, format!("{f}\n")).unwrap();
    }
    let (vport, sport) = ports(n);
    let mut text = format!(
        r#"
name = "pymavlink"
origin = [49.72, 13.36, 350.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[vehicle]]
sysid = 1
endpoint = "udpout:127.0.0.1:{vport}"
speed_mps = 5.0
max_flight_time_s = 600.0
"#
    );
    if signed {
        key_file(dir.path(), "site.key", KEY);
        text.push_str("[vehicle.signing]\nkey_file = \"site.key\"\nlink_id = 2\n");
    }
    text.push_str(&format!(
        "[[station]]\nsysid = 201\nendpoint = \"udpout:127.0.0.1:{sport}\"\n\
         position = [49.7205, 13.3605, 0.0]\nswap_time_s = 60.0\n"
    ));
    let path = dir.path().join("deployment.toml");
    std::fs::write(&path, &text).unwrap();
    let d = Deployment::load(&path).unwrap();
    let peer_key = peer_key.map(|k| key_file(dir.path(), "peer.key", k));
    let mut run = Run::start(&d, dir, &format!("py{n}"));
    let node = test_node(&run.cfg);
    let names = ServiceNames::new(&run.prefix).unwrap();
    let sub = subscriber(
        &vehicle_state_service(&node, &names).unwrap(),
        &VEHICLE_STATE_QOS,
    )
    .unwrap();
    let mut cmd = Command::new(python());
    cmd.arg(repo().join("tests/peers/pymavlink_signed_vehicle.py"))
        // It listens; the bridge speaks first (its heartbeat), so every
        // peer sees the bridge's signed frames, believed or not.
        .args(["--connect", &format!("udpin:127.0.0.1:{vport}")])
        .args(["--lat", "49.7211", "--lon", "13.3612", "--seconds", "4"]);
    if let Some(k) = &peer_key {
        cmd.arg("--key").arg(k);
    }
    if mavlink1 {
        cmd.arg("--mavlink1");
    }
    let out = cmd.output().expect("python peer");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "peer failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON line");
    let seen = collect(&sub, Duration::from_millis(500), |_| false);
    let log = run.stop();
    let mut states = Vec::new();
    while let Some(v) = receive_state(&sub).unwrap() {
        states.push(v);
    }
    states.extend(seen.get(&1).cloned().unwrap_or_default());
    let saved = std::fs::read_to_string(&timestamp_file)
        .ok()
        .and_then(|t| t.trim().parse().ok());
    PyRun {
        report,
        states,
        log,
        saved,
    }
}

#[test]
fn pymavlink_signing_with_the_key_is_believed_and_checks_ours() {
    let PyRun {
        report,
        states,
        log,
        saved,
    } = pymavlink_run(3, true, Some(KEY), false, None);
    let at = states
        .iter()
        .find(|v| v.lat_deg.is_finite() && v.lat_deg != 0.0)
        .unwrap_or_else(|| panic!("no position published; log:\n{log}"));
    assert!((at.lat_deg - 49.7211).abs() < 1e-6, "{at:?}");
    // pymavlink verified the bridge's signed heartbeats with the key.
    assert!(
        report["bridge_heartbeats"].as_u64().unwrap() >= 2,
        "{report}"
    );
    assert_eq!(report["badsig"], 0, "{report}");
    assert_eq!(dropped(&log, "vehicle 1", "bad_signature"), 0, "{log}");
    // Reserved ahead of every timestamp the bridge signed with.
    let used = report["bridge_timestamp"].as_u64().unwrap();
    assert!(
        used > 0 && saved.is_some_and(|s| s > used),
        "{saved:?} {report}"
    );
}

#[test]
fn a_restarted_bridge_never_signs_below_what_it_reserved() {
    // A previous run reserved up to an hour ahead of the clock (a clock
    // since set back): the new run signs above that, not from the clock.
    let floor = droneport_mav::signing::now_timestamp() + 3_600 * 100_000;
    let run = pymavlink_run(9, true, Some(KEY), false, Some(floor));
    let used = run.report["bridge_timestamp"].as_u64().unwrap();
    assert!(
        used > floor,
        "signed at {used}, below the floor {floor}: {}",
        run.report
    );
    assert!(run.saved.is_some_and(|s| s > used), "{:?}", run.saved);
    // A file that cannot be read stops the bridge before any link opens.
    let dir = tempfile::tempdir().unwrap();
    key_file(dir.path(), "site.key", KEY);
    let mut d = survey_deployment(10);
    sign_all(&mut d);
    let state = dir.path().join("bridge-state");
    std::fs::create_dir_all(&state).unwrap();
    std::fs::write(
        state.join(bridge::persist::signing::TIMESTAMP_FILE),
        "later",
    )
    .unwrap();
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&d).unwrap()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("--config")
        .arg(&config)
        .args(["--duration-s", "5"])
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("signing-timestamp") && err.contains("\"later\""),
        "{err}"
    );
}

#[test]
fn pymavlink_with_another_key_unsigned_or_mavlink1_is_dropped_and_counted() {
    for (n, key, v1, field) in [
        (4u16, Some(OTHER_KEY), false, "bad_signature"),
        (5, None, false, "unsigned"),
        (6, None, true, "mavlink1"),
    ] {
        let PyRun {
            report,
            states,
            log,
            ..
        } = pymavlink_run(n, true, key, v1, None);
        assert!(
            !states
                .iter()
                .any(|v| v.lat_deg.is_finite() && v.lat_deg != 0.0),
            "{field}: believed: {:?}",
            states.last()
        );
        assert!(
            dropped(&log, "vehicle 1", field) > 0,
            "{field}; log:\n{log}"
        );
        if key.is_some() {
            // pymavlink refuses the bridge's frames too: another key.
            assert_eq!(report["bridge_heartbeats"], 0, "{report}");
            assert!(report["badsig"].as_u64().unwrap() > 0, "{report}");
        } else if !v1 {
            // Unsigned pymavlink reads signed frames: it heard the bridge.
            assert!(
                report["bridge_heartbeats"].as_u64().unwrap() > 0,
                "{report}"
            );
        }
    }
    // Control: the same unsigned peer is believed by an unsigned link.
    let PyRun { states, log, .. } = pymavlink_run(7, false, None, false, None);
    assert!(
        states.iter().any(|v| (v.lat_deg - 49.7211).abs() < 1e-6),
        "unsigned link, unsigned peer: nothing published; log:\n{log}"
    );
}

/// A MAVLink 2 frame from `sysid` (unsigned).
fn frame(sysid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    droneport_mav::encode(sysid, 1, seq, msg)
}

#[test]
fn spoofer_from_another_port_or_link_does_not_move_published_state() {
    let n = 8;
    let dir = tempfile::tempdir().unwrap();
    let d = survey_deployment(n);
    let sim_log = dir.path().join("sim.log");
    let mut sim = simulator(n, None, &sim_log);
    let mut run = Run::start(&d, dir, "spoof");
    let node = test_node(&run.cfg);
    let names = ServiceNames::new(&run.prefix).unwrap();
    let sub = subscriber(
        &vehicle_state_service(&node, &names).unwrap(),
        &VEHICLE_STATE_QOS,
    )
    .unwrap();
    let seen = collect(&sub, Duration::from_secs(40), |s| located(s.get(&1)));
    let before = seen
        .get(&1)
        .and_then(|s| s.iter().rev().find(|v| v.lat_deg.is_finite()).copied())
        .unwrap_or_else(|| panic!("vehicle 1 never published; log:\n{}", run.log()));
    // Where the bridge's station 201 link listens (its udpout socket).
    let log = run.log();
    let station_port: u16 = log
        .lines()
        .find(|l| l.contains("link open") && l.contains("name=station 201"))
        .and_then(|l| l.split("local=Some(127.0.0.1:").nth(1))
        .and_then(|r| r.split(')').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no station 201 link line:\n{log}"));
    let (vehicle_port, _) = ports(n);
    let spoofer = UdpSocket::bind("127.0.0.1:0").unwrap();
    let far = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        lat: ((before.lat_deg + 9.0) * 1e7) as i32,
        lon: ((before.lon_deg + 9.0) * 1e7) as i32,
        ..Default::default()
    });
    let empty = MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        battery_remaining: 3,
        voltage_battery: 13000,
        ..Default::default()
    });
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let t0 = Instant::now();
    let mut seq = 0u8;
    let mut after = Vec::new();
    while t0.elapsed() < Duration::from_secs(4) {
        for msg in [&hb, &far, &empty] {
            seq = seq.wrapping_add(1);
            let bytes = frame(1, seq, msg);
            // Into vehicle 1's own port from another address, into the
            // station's link, and into vehicle 2's link.
            for port in [vehicle_port, station_port, vehicle_port + 1] {
                spoofer.send_to(&bytes, ("127.0.0.1", port)).unwrap();
            }
        }
        while let Some(v) = receive_state(&sub).unwrap() {
            after.push(v);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    sim.assert_running();
    let log = run.stop();
    let mine: Vec<&VehicleState> = after.iter().filter(|v| v.sysid == 1).collect();
    assert!(!mine.is_empty(), "vehicle 1 still published; log:\n{log}");
    for v in &mine {
        assert!(
            (v.lat_deg - before.lat_deg).abs() < 0.01 && (v.lon_deg - before.lon_deg).abs() < 0.01,
            "position moved by the spoofer: {v:?}"
        );
        assert!(v.soc > 0.5, "SoC moved by the spoofer: {v:?}");
    }
    for link in ["vehicle 1", "station 201"] {
        assert!(
            dropped(&log, link, "foreign_peer") > 0,
            "{link}: no foreign_peer drops; log:\n{log}"
        );
    }
    // Vehicle 2's link: from another address, or (before vehicle 2 spoke)
    // another system's frames.
    let other =
        dropped(&log, "vehicle 2", "foreign_peer") + dropped(&log, "vehicle 2", "foreign_sysid");
    assert!(other > 0, "vehicle 2: nothing dropped; log:\n{log}");
}

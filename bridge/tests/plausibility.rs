//! Plausibility before belief, end to end over real UDP on loopback: the
//! real `droneport-sim` (built-in survey) and the real `bridge` binary,
//! with UAV 1's and station 201's links passing through a relay in this
//! process, as through a compromised radio or router on the path. The
//! relay forwards every real frame and injects spoofed ones with the
//! vehicle's and the station's system ids from the very address the
//! bridge is bound to, so link binding lets them through and only the
//! plausibility gate stands: what the bridge believed is read from its
//! published state, what it dropped from its log.

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use droneport_model::deployment::Deployment;
use mavlink::dialects::common::*;
use shared_types::ipc::*;

mod common;
use common::{ChildGuard, simulator_binary, test_domain, test_node};

/// About 1 m of latitude, degrees.
const M: f64 = 1.0 / 111_195.0;

/// A UDP relay between the bridge and one simulated system: datagrams
/// from `upstream` go to the other party (learned from what it sends),
/// everything else goes to `upstream`. `toward_bridge` is where a spoofed
/// frame is sent so that the bridge hears it from its bound peer.
struct Relay {
    sock: UdpSocket,
    other: Arc<Mutex<Option<SocketAddr>>>,
    upstream: SocketAddr,
    bridge_is_upstream: bool,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Relay {
    fn start(listen: u16, upstream: SocketAddr, bridge_is_upstream: bool) -> Relay {
        let sock = UdpSocket::bind(("127.0.0.1", listen)).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let other = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, o, st) = (sock.try_clone().unwrap(), other.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !st.load(Ordering::Relaxed) {
                let Ok((n, from)) = s.recv_from(&mut buf) else {
                    continue;
                };
                if from == upstream {
                    if let Some(to) = *o.lock().unwrap() {
                        let _ = s.send_to(&buf[..n], to);
                    }
                } else {
                    *o.lock().unwrap() = Some(from);
                    let _ = s.send_to(&buf[..n], upstream);
                }
            }
        });
        Relay {
            sock,
            other,
            upstream,
            bridge_is_upstream,
            stop,
            thread: Some(thread),
        }
    }

    /// Sends `bytes` to the bridge as if the system behind the relay had.
    fn inject(&self, bytes: &[u8]) {
        let to = if self.bridge_is_upstream {
            Some(self.upstream)
        } else {
            *self.other.lock().unwrap()
        };
        if let Some(to) = to {
            self.sock.send_to(bytes, to).unwrap();
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn position(lat: f64, lon: f64, alt_amsl: f64) -> MavMessage {
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        lat: (lat * 1e7).round() as i32,
        lon: (lon * 1e7).round() as i32,
        alt: (alt_amsl * 1000.0) as i32,
        ..Default::default()
    })
}

fn battery(pct: i8) -> MavMessage {
    let mut voltages = [u16::MAX; 10];
    voltages[0] = 16_000;
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        id: 0,
        battery_remaining: pct,
        voltages,
        ..Default::default()
    })
}

fn slot(station: u8, slot: u8, pct: i8) -> Vec<u8> {
    let d = BATTERY_STATUS_DATA {
        id: slot,
        battery_remaining: pct,
        charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        ..Default::default()
    };
    droneport_mav::station::encode_station_battery(station, 1, 0, &d)
}

/// The numbers in the bridge's last plausibility totals line, by field.
fn totals(log: &str) -> BTreeMap<String, u64> {
    let Some(line) = log
        .lines()
        .rfind(|l| l.contains("plausibility: samples dropped, not believed (totals)"))
    else {
        return BTreeMap::new();
    };
    line.split_whitespace()
        .filter_map(|w| {
            let (k, v) = w.strip_prefix("by_field=").unwrap_or(w).split_once('=')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

#[test]
fn spoofed_telemetry_through_the_bound_peer_is_dropped_and_never_published() {
    let scenario = droneport_model::survey::builtin_survey().expect("built-in survey");
    let base = 45000 + (std::process::id() % 100) as u16 * 40;
    let (vehicle_port, station_port) = (base, base + 10);
    let mut d = Deployment::for_scenario(&scenario, vehicle_port, station_port).unwrap();
    // UAV 1: the simulator sends to `vehicle_port` (the relay), the bridge
    // binds `base + 20`. Station 201: the bridge sends to the relay at
    // `base + 21`, which forwards to the simulator's station port.
    let bridge_vehicle = base + 20;
    d.vehicles[0].endpoint = format!("udpin:127.0.0.1:{bridge_vehicle}");
    let station = d.stations[0].sysid;
    d.stations[0].endpoint = format!("udpout:127.0.0.1:{}", base + 21);
    let uav_relay = Relay::start(
        vehicle_port,
        SocketAddr::from(([127, 0, 0, 1], bridge_vehicle)),
        true,
    );
    let station_relay = Relay::start(
        base + 21,
        SocketAddr::from(([127, 0, 0, 1], station_port)),
        false,
    );

    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("deployment.toml");
    std::fs::write(&config, toml::to_string(&d).unwrap()).unwrap();
    let iox_root = dir.path().join("iox");
    std::fs::create_dir_all(&iox_root).unwrap();
    let iox_prefix = format!("dppl_{}_", std::process::id());
    let log_path = dir.path().join("bridge.log");
    let mut sim = ChildGuard::spawn(
        "droneport-sim",
        Command::new(simulator_binary())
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
            .args(["--duration-s", "90"])
            .env("RUST_LOG", "bridge=info,warn")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log_path).unwrap()),
    );

    let cfg = test_domain(&iox_root, &iox_prefix);
    let node = test_node(&cfg);
    let names = ServiceNames::new(&d.ipc.prefix).unwrap();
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
    let mut uav: Vec<VehicleState> = Vec::new();
    let mut stn: Vec<StationState> = Vec::new();
    let drain = |uav: &mut Vec<VehicleState>, stn: &mut Vec<StationState>| {
        while let Some(v) = receive_state(&vehicle_sub).unwrap() {
            if v.sysid == 1 {
                uav.push(v);
            }
        }
        while let Some(s) = receive_state(&station_sub).unwrap() {
            if s.sysid == station {
                stn.push(s);
            }
        }
    };

    // The real vehicle and station through the relays first: believed.
    let t0 = Instant::now();
    let ready = |uav: &[VehicleState], stn: &[StationState]| {
        uav.last().is_some_and(|v| {
            v.lat_deg.is_finite() && v.link_ok == 1 && v.mission_count > 0 && v.soc > 0.99
        }) && stn.last().is_some_and(|s| s.charged > 0)
    };
    while t0.elapsed() < Duration::from_secs(60) && !ready(&uav, &stn) {
        sim.assert_running();
        bridge.assert_running();
        drain(&mut uav, &mut stn);
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        ready(&uav, &stn),
        "UAV 1 and station {station} through the relays not published: {:?} {:?}\n{}",
        uav.last(),
        stn.last(),
        std::fs::read_to_string(&log_path).unwrap_or_default()
    );
    let real = *uav.last().unwrap();
    let (lat, lon, alt) = (real.lat_deg, real.lon_deg, real.alt_amsl_m);
    let count = real.mission_count;
    let charged = stn.last().unwrap().charged;
    let slots = stn.last().unwrap().slots;
    let before = (uav.len(), stn.len());

    // The spoofer on the path, 10 s at 20 Hz.
    let mut seq = 0u8;
    let mut send = |r: &Relay, sysid: u8, msg: MavMessage| {
        seq = seq.wrapping_add(1);
        r.inject(&droneport_mav::encode(sysid, 1, seq, &msg));
    };
    for i in 0..200u32 {
        send(&uav_relay, 1, position(175.0, lon, alt));
        send(&uav_relay, 1, position(lat + 9.0, lon, alt));
        send(&uav_relay, 1, position(lat + 600.0 * M, lon, alt));
        send(&uav_relay, 1, position(lat, lon, alt + 5000.0));
        send(&uav_relay, 1, battery(3));
        send(
            &uav_relay,
            1,
            MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: (i % 7) as u16,
                total: 20 + (i % 50) as u16,
                mission_id: 0xdead_0000 + i,
                ..Default::default()
            }),
        );
        send(
            &uav_relay,
            1,
            MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: 900,
                total: count,
                mission_id: real.mission_opaque_id,
                ..Default::default()
            }),
        );
        for s in 0..slots {
            station_relay.inject(&slot(station, s, 0));
        }
        if i == 100 {
            // A plausible sample is believed whoever sent it: a 3 % drop
            // on the ground (the simulator's next report says 100 again).
            send(&uav_relay, 1, battery(97));
        }
        drain(&mut uav, &mut stn);
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    drain(&mut uav, &mut stn);
    bridge.assert_running();
    bridge.terminate(Duration::from_secs(5));
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();

    let during = &uav[before.0..];
    assert!(during.len() > 20, "UAV 1 still published: {}", during.len());
    for v in during {
        assert!(
            (v.lat_deg - lat).abs() < 5.0 * M && (v.lon_deg - lon).abs() < 1e-4,
            "spoofed position published: {v:?}"
        );
        assert!((v.alt_amsl_m - alt).abs() < 1.0, "spoofed altitude: {v:?}");
        assert!(v.soc >= 0.96, "spoofed SoC published: {v:?}");
        assert!(v.mission_seq < count, "spoofed mission seq: {v:?}");
        assert_eq!(v.mission_version, real.mission_version, "{v:?}");
        assert_eq!(v.link_ok, 1);
    }
    assert!(
        during.iter().any(|v| (v.soc - 0.97).abs() < 1e-6),
        "the plausible 97 % was not believed"
    );
    for s in &stn[before.1..] {
        assert_eq!(s.charged, charged, "spoofed empty slots published: {s:?}");
        assert!(
            s.batteries().all(|c| c > 0),
            "a spoofed 0 % slot published: {s:?}"
        );
    }
    // The garbage MISSION_CURRENT restarted no download.
    let downloads = log
        .lines()
        .filter(|l| l.contains("sysid=1") && l.contains("downloading mission"))
        .count();
    let restarts = log
        .lines()
        .filter(|l| l.contains("sysid=1") && l.contains("mission changed during download"))
        .count();
    assert!(
        downloads <= 2 && restarts == 0,
        "{downloads} downloads, {restarts} restarts\n{log}"
    );
    // Dropped, logged and counted; the relay was never refused as a peer.
    assert!(
        log.contains("implausible sample dropped, not believed") && log.contains("position"),
        "{log}"
    );
    let t = totals(&log);
    for field in [
        "position",
        "altitude",
        "speed",
        "soc",
        "mission_seq",
        "mission_change",
        "slot_charge",
    ] {
        assert!(
            t.get(field).copied().unwrap_or(0) > 0,
            "{field}: {t:?}\n{log}"
        );
    }
    assert!(!log.contains("foreign_peer=1"), "{log}");
}

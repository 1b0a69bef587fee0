//! End to end against a third-party autopilot: PyPI `mavsdk` 4 playing a
//! vehicle (`tests/peers/mavsdk_autopilot.py`: MAVSDK's MissionRawServer
//! holding a mission, TelemetryServer publishing position, home, landed
//! state and battery, MAVSDK's own heartbeat), the real `bridge` binary
//! with a one-vehicle deployment pointing at it, in an isolated iceoryx2
//! domain, and this process subscribing to the bridge's services.
//!
//! The Python interpreter is `$DRONEPORT_PYTHON`, else `<repo>/.venv/bin/python`
//! (`scripts/test.sh` installs `tests/requirements.txt` there).

use std::io::{BufRead, BufReader, Write};
use std::net::UdpSocket;
use std::path::{Path as FsPath, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use droneport_model::deployment::Deployment;
use droneport_model::geo::EnuFrame;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared_types::MissionItem;
use shared_types::ipc::*;

#[allow(dead_code)] // simulator_binary is for the simulator tests
mod common;
use common::{ChildGuard, python, repo, test_domain, test_node};

const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 350.0];
const SYSID: u8 = 1;

/// A UDP port free right now on 127.0.0.1 (the peer binds it just after).
fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("an ephemeral UDP port")
        .port()
}

/// The MAVSDK autopilot process: stdin for commands, stdout lines on a
/// channel, stderr in a file; killed when dropped.
struct Peer {
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<String>,
    stderr: PathBuf,
}

impl Peer {
    fn spawn(args: &[String], stderr: PathBuf) -> Peer {
        let script = repo().join("tests/peers/mavsdk_autopilot.py");
        let mut child = Command::new(python())
            .arg(&script)
            .args(args)
            .arg("--commands")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", script.display()));
        let stdout = child.stdout.take().expect("piped");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Peer {
            stdin: child.stdin.take(),
            child: Some(child),
            lines,
            stderr,
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// The next stdout line starting with `prefix`, within `timeout`.
    fn expect(&mut self, prefix: &str, timeout: Duration) -> String {
        let t0 = Instant::now();
        loop {
            let left = timeout.saturating_sub(t0.elapsed());
            match self.lines.recv_timeout(left) {
                Ok(line) if line.starts_with(prefix) => return line,
                Ok(line) if line.starts_with("ERROR") => {
                    panic!("peer: {line}\nstderr:\n{}", self.stderr())
                }
                Ok(_) => {}
                Err(e) => panic!(
                    "peer: no line {prefix:?} within {timeout:?} ({e}); exit: {:?}\nstderr:\n{}",
                    self.child
                        .as_mut()
                        .and_then(|c| c.try_wait().ok().flatten()),
                    self.stderr()
                ),
            }
        }
    }

    /// Sends a command and waits for its `OK` (or the line `reply`).
    fn command(&mut self, cmd: &str, reply: &str) -> String {
        let stdin = self.stdin.as_mut().expect("stdin open");
        writeln!(stdin, "{cmd}")
            .and_then(|()| stdin.flush())
            .unwrap_or_else(|e| panic!("peer: writing {cmd:?}: {e}\n{}", self.stderr()));
        self.expect(reply, Duration::from_secs(15))
    }

    fn assert_running(&mut self) {
        let c = self.child.as_mut().expect("running");
        if let Some(status) = c.try_wait().unwrap() {
            panic!("MAVSDK peer exited early: {status}\n{}", self.stderr());
        }
    }

    /// Waits for the exit after `quit`.
    fn wait(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let mut c = self.child.take()?;
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(s)) = c.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
        None
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        // End of stdin alone stops it; kill in case it hangs.
        self.stdin = None;
        if let Some(mut c) = self.child.take() {
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(2) {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// One item as the test gives it.
fn item(seq: u16, frame: u8, command: u16, p: [f64; 4], pos: [f64; 3]) -> MissionItem {
    MissionItem {
        seq,
        current: seq == 0,
        frame,
        command,
        params: [p[0], p[1], p[2], p[3], pos[0], pos[1], pos[2]],
        autocontinue: true,
    }
}

/// Take-off, a speed change, waypoints (yaw NaN: "keep"), RTL: positional
/// and non-positional items in global and MISSION frames.
fn mission_a() -> Vec<MissionItem> {
    let nan = f64::NAN;
    vec![
        item(0, 0, 16, [0.0; 4], [49.7206839, 13.3680989, 350.0]),
        item(1, 3, 22, [15.0, 0.0, 0.0, nan], [49.7207, 13.3681, 20.0]),
        item(2, 2, 178, [1.0, 6.0, -1.0, 0.0], [0.0, 0.0, 0.0]),
        item(
            3,
            3,
            16,
            [0.0, 2.5, 0.0, nan],
            [49.7215123, 13.3690456, 25.5],
        ),
        item(
            4,
            3,
            16,
            [0.0, 0.0, 0.0, nan],
            [49.7220001, 13.3700002, 30.0],
        ),
        item(5, 2, 20, [0.0; 4], [0.0, 0.0, 0.0]),
    ]
}

/// `(lat, lon, alt)` waypoints as the script's `waypoints` command makes them.
fn waypoints(w: &[[f64; 3]]) -> (String, Vec<MissionItem>) {
    let text = w
        .iter()
        .map(|p| format!("{},{},{}", p[0], p[1], p[2]))
        .collect::<Vec<_>>()
        .join(";");
    let items = w
        .iter()
        .enumerate()
        .map(|(i, p)| item(i as u16, 3, 16, [0.0, 0.0, 0.0, f64::NAN], *p))
        .collect();
    (text, items)
}

fn write_wpl(path: &FsPath, items: &[MissionItem]) {
    let mut s = String::from("QGC WPL 110\n");
    for it in items {
        let p = it.params;
        s += &format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\n",
            it.seq,
            u8::from(it.current),
            it.frame,
            it.command,
            p[0],
            p[1],
            p[2],
            p[3],
            p[4],
            p[5],
            p[6],
            u8::from(it.autocontinue)
        );
    }
    std::fs::write(path, s).unwrap();
}

/// Whether `got` is `want` after the MISSION_ITEM_INT round trip: params
/// 1-4 and 7 through f32, lat/lon through degE7 (global frames), NaN kept.
fn same_items(got: &[MissionItem], want: &[MissionItem]) -> Result<(), String> {
    if got.len() != want.len() {
        return Err(format!("{} items, expected {}", got.len(), want.len()));
    }
    let f32eq = |a: f64, b: f64| (a.is_nan() && b.is_nan()) || a == f64::from(b as f32);
    for (g, w) in got.iter().zip(want) {
        let ok = g.seq == w.seq
            && g.current == w.current
            && g.frame == w.frame
            && g.command == w.command
            && g.autocontinue == w.autocontinue
            && (0..4).all(|i| f32eq(g.params[i], w.params[i]))
            && f32eq(g.params[6], w.params[6])
            && (4..6).all(|i| (g.params[i] - w.params[i]).abs() <= 0.6e-7);
        if !ok {
            return Err(format!("item {}: got {g:?}, expected {w:?}", w.seq));
        }
    }
    Ok(())
}

/// Removes an iceoryx2 domain's global management segment when dropped,
/// so that nothing is left in /dev/shm however the test ends.
struct DomainGuard(iceoryx2::config::Config);

impl Drop for DomainGuard {
    fn drop(&mut self) {
        // SAFETY: the prefix is unique to this test and process, and (field
        // order of `Site`) every node of the domain is gone by now.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.0) };
    }
}

/// A bridge on a one-vehicle deployment, and our subscriptions in its domain.
/// Fields drop in this order: our ports, our node, the bridge, the peer,
/// the domain, and last the directory holding the domain and the logs.
struct Site {
    vehicle_sub: Subscriber<ipc::Service, VehicleState, ()>,
    mission_sub: Subscriber<ipc::Service, [u8], ()>,
    _node: Node<ipc::Service>,
    bridge: ChildGuard,
    peer: Peer,
    _domain: DomainGuard,
    bridge_log: PathBuf,
    last_state: Option<VehicleState>,
    last_mission: Option<MissionMsg>,
    _dir: tempfile::TempDir,
}

impl Site {
    fn start(test: &str, announce: &str, mission: &[MissionItem], soc: f64) -> Site {
        let dir = tempfile::tempdir().unwrap();
        let port = free_udp_port();
        let mission_file = dir.path().join("mission_a.waypoints");
        write_wpl(&mission_file, mission);
        let peer_args: Vec<String> = [
            "--url",
            &format!("udpin://127.0.0.1:{port}"),
            "--mission",
            &mission_file.display().to_string(),
            "--lat",
            "49.7210001",
            "--lon",
            "13.3690002",
            "--alt",
            "362.5",
            "--rel-alt",
            "12.5",
            "--soc",
            &soc.to_string(),
            "--voltage",
            "15.8",
            "--announce",
            announce,
            "--duration-s",
            "150",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut peer = Peer::spawn(&peer_args, dir.path().join("peer.log"));
        let ready = peer.expect("READY", Duration::from_secs(30));
        assert!(
            ready.contains(&format!("items={}", mission.len())),
            "{ready}"
        );

        let prefix = format!("droneport_{test}/");
        let config = dir.path().join("deployment.toml");
        // A deployment has a station: this one is never there (nothing
        // listens on its port), which the bridge tolerates.
        let station_port = free_udp_port();
        std::fs::write(
            &config,
            format!(
                "name = \"mavsdk-peer\"\n\
                 origin = [{}, {}, {}]\n\n\
                 [ipc]\nprefix = \"{prefix}\"\n\n\
                 [planner]\nmin_soc = 0.2\nsafety_margin_s = 30.0\n\n\
                 [[vehicle]]\nsysid = {SYSID}\nendpoint = \"udpout:127.0.0.1:{port}\"\n\
                 speed_mps = 5.0\nmax_flight_time_s = 600.0\n\n\
                 [[station]]\nsysid = 201\nendpoint = \"udpout:127.0.0.1:{station_port}\"\n\
                 position = [{}, {}, 0.0]\nswap_time_s = 60.0\n",
                ORIGIN[0], ORIGIN[1], ORIGIN[2], ORIGIN[0], ORIGIN[1]
            ),
        )
        .unwrap();
        let deployment = Deployment::load(&config).expect("the test's deployment file");
        let iox_root = dir.path().join("iox");
        std::fs::create_dir_all(&iox_root).unwrap();
        let iox_prefix = format!("dpmv_{}_{test}_", std::process::id());
        let bridge_log = dir.path().join("bridge.log");
        let bridge = ChildGuard::spawn(
            "bridge",
            Command::new(env!("CARGO_BIN_EXE_bridge"))
                .arg("--config")
                .arg(&config)
                .arg("--iox-root")
                .arg(&iox_root)
                .args(["--iox-prefix", &iox_prefix])
                .args(["--duration-s", "150"])
                .env("RUST_LOG", "bridge=debug,warn")
                .env("NO_COLOR", "1")
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&bridge_log).unwrap()),
        );
        let cfg = test_domain(&iox_root, &iox_prefix);
        let node = test_node(&cfg);
        let names = ServiceNames::new(&deployment.ipc.prefix).unwrap();
        let vehicle_sub = subscriber(
            &vehicle_state_service(&node, &names).unwrap(),
            &VEHICLE_STATE_QOS,
        )
        .unwrap();
        let mission_sub =
            subscriber(&mission_service(&node, &names).unwrap(), &MISSION_QOS).unwrap();
        Site {
            _dir: dir,
            peer,
            bridge,
            bridge_log,
            _domain: DomainGuard(cfg),
            vehicle_sub,
            mission_sub,
            _node: node,
            last_state: None,
            last_mission: None,
        }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.bridge_log).unwrap_or_default()
    }

    /// Receives until `done` holds for the latest vehicle state and mission
    /// of our vehicle, or panics after `timeout` with `what`.
    fn until(
        &mut self,
        what: &str,
        timeout: Duration,
        peer_alive: bool,
        done: impl Fn(&VehicleState, Option<&MissionMsg>) -> bool,
    ) -> (VehicleState, Option<MissionMsg>) {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if peer_alive {
                self.peer.assert_running();
            }
            self.bridge.assert_running();
            while let Some(v) = receive_state(&self.vehicle_sub).unwrap() {
                if v.sysid == SYSID {
                    self.last_state = Some(v);
                }
            }
            while let Some(m) = receive_msg::<_, MissionMsg>(&self.mission_sub).unwrap() {
                if m.sysid == SYSID {
                    self.last_mission = Some(m);
                }
            }
            if let Some(v) = &self.last_state
                && done(v, self.last_mission.as_ref())
            {
                return (*v, self.last_mission.clone());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!(
            "{what}: not within {timeout:?}\nlast state: {:?}\nlast mission: {:?}\n\
             bridge log:\n{}\npeer log:\n{}",
            self.last_state,
            self.last_mission,
            self.log(),
            self.peer.stderr()
        );
    }

    /// Waits for the mission `want` (a new `mission_version`, above
    /// `after`), in both the MissionMsg and the VehicleState.
    fn until_mission(&mut self, what: &str, want: &[MissionItem], after: u32) -> MissionMsg {
        let (v, m) = self.until(what, Duration::from_secs(20), true, |v, m| {
            m.is_some_and(|m| {
                m.mission_version > after
                    && same_items(&m.items, want).is_ok()
                    && v.mission_version == m.mission_version
                    && usize::from(v.mission_count) == want.len()
            })
        });
        let m = m.expect("mission");
        assert_eq!(
            m.mission_version,
            after + 1,
            "{what}: one mission_version per change\nbridge log:\n{}",
            self.log()
        );
        assert_eq!(v.mission_opaque_id, m.opaque_id);
        m
    }

    /// SIGTERM: the bridge stops cleanly (the domain goes with `self`).
    fn stop(mut self) -> String {
        let status = self.bridge.terminate(Duration::from_secs(5));
        let log = self.log();
        assert!(
            status.is_some_and(|s| s.success()),
            "bridge did not stop cleanly on SIGTERM: {status:?}\n{log}"
        );
        assert!(log.contains("bridge stopped"), "{log}");
        log
    }
}

/// The MAVSDK autopilot sends what PX4 does about its mission
/// (`--announce full`: MISSION_CURRENT with total and mission_id at 1 Hz):
/// the bridge downloads the mission on connect, publishes the vehicle's
/// position, SoC, landed state and link health, follows telemetry changes
/// and the current item, and downloads every new mission, of another
/// length or of the same length, and notices the link loss.
#[test]
fn bridge_tracks_a_mavsdk_autopilot() {
    let mission = mission_a();
    let mut site = Site::start("full", "full", &mission, 0.87);

    // 1. The mission on connect, and the state.
    let m = site.until_mission("mission download on connect", &mission, 0);
    assert_eq!(m.mission_version, 1);
    let (v, _) = site.until(
        "vehicle state with position, SoC, link",
        Duration::from_secs(10),
        true,
        |v, _| v.lat_deg.is_finite() && v.soc.is_finite() && v.link_ok == 1,
    );
    assert_eq!(v.schema_version, VehicleState::SCHEMA_VERSION);
    // MAVSDK truncates degrees * 1e7 to an integer.
    assert!((v.lat_deg - 49.7210001).abs() < 1.5e-7, "{v:?}");
    assert!((v.lon_deg - 13.3690002).abs() < 1.5e-7, "{v:?}");
    assert!((v.alt_amsl_m - 362.5).abs() < 1e-3, "{v:?}");
    assert!((v.rel_alt_m - 12.5).abs() < 1e-3, "{v:?}");
    let p = EnuFrame::new(ORIGIN).to_local(v.lat_deg, v.lon_deg, v.alt_amsl_m - ORIGIN[2]);
    for (got, want) in v.local_enu_m.iter().zip([p.x, p.y, p.z]) {
        assert!((got - want).abs() < 0.01, "{v:?} vs {p:?}");
    }
    assert!(v.local_enu_m[0] > 60.0 && v.local_enu_m[1] > 30.0, "{v:?}");
    assert!((v.soc - 0.87).abs() < 1e-6, "{v:?}");
    assert!((v.battery_v - 15.8).abs() < 1e-3, "{v:?}");
    assert_eq!(v.link_ok, 1);
    assert!(v.heartbeat_age_ms < 2000, "{v:?}");
    assert_eq!(v.armed, 0);
    assert_eq!(v.landed_state, 1, "EXTENDED_SYS_STATE on ground");
    assert_eq!(v.mission_count, 6);
    assert_eq!(v.mission_seq, 0);
    assert_eq!(v.mission_version, 1);
    assert!(v.state_version > 0);

    // 2. Telemetry changes: a SoC step is material (new state version).
    // Steps a vehicle can make (the plausibility gate drops a teleport or
    // a SoC falling by a third at once).
    site.peer.command("soc 0.80", "OK soc");
    site.peer
        .command("position 49.7210201 13.3690302 364.25 14.25", "OK position");
    let (v2, _) = site.until(
        "new SoC and position",
        Duration::from_secs(10),
        true,
        |s, _| (s.soc - 0.80).abs() < 1e-6 && (s.alt_amsl_m - 364.25).abs() < 1e-3,
    );
    assert!(v2.state_version > v.state_version, "{v2:?}");
    assert!((v2.lat_deg - 49.7210201).abs() < 1.5e-7, "{v2:?}");
    assert!((v2.lon_deg - 13.3690302).abs() < 1.5e-7, "{v2:?}");
    assert!((v2.rel_alt_m - 14.25).abs() < 1e-3, "{v2:?}");

    // 3. The current item (MISSION_SET_CURRENT to the server; MAVSDK
    // reports it with MISSION_CURRENT): not a new mission.
    site.peer.command("current 3", "OK current");
    site.until("mission seq 3", Duration::from_secs(10), true, |s, _| {
        s.mission_seq == 3
    });

    // 4. A new mission of another length, uploaded by another ground
    // station (the script's own loader), then one of the same length.
    let (text_b, mission_b) = waypoints(&[
        [49.7209, 13.3684, 40.0],
        [49.7213, 13.3689, 40.0],
        [49.7217, 13.3694, 45.0],
        [49.7221, 13.3699, 45.0],
    ]);
    site.peer.command(&format!("waypoints {text_b}"), "MISSION");
    let mb = site.until_mission("mission B (4 items)", &mission_b, 1);
    let (text_c, mission_c) = waypoints(&[
        [49.7208, 13.3683, 35.0],
        [49.7212, 13.3688, 35.0],
        [49.7216, 13.3693, 50.0],
        [49.7220, 13.3698, 50.0],
    ]);
    site.peer.command(&format!("waypoints {text_c}"), "MISSION");
    site.until_mission(
        "mission C (4 items, other positions)",
        &mission_c,
        mb.mission_version,
    );

    // 5. The autopilot goes away: link_ok drops after 3 s without heartbeat.
    site.peer.command("quit", "OK quit");
    let status = site.peer.wait(Duration::from_secs(10));
    assert!(
        status.is_some_and(|s| s.success()),
        "peer exit {status:?}\n{}",
        site.peer.stderr()
    );
    let (lost, _) = site.until("link lost", Duration::from_secs(8), false, |s, _| {
        s.link_ok == 0
    });
    assert!(lost.heartbeat_age_ms >= 3000, "{lost:?}");
    assert!(lost.state_version > v2.state_version, "{lost:?}");

    let log = site.stop();
    assert!(!log.contains("mission download failed"), "{log}");
}

/// With only what MAVSDK's MissionRawServer itself sends (`--announce
/// mavsdk`: after an upload one MISSION_CURRENT with seq 0, total 0 and
/// mission_id 0, i.e. "not supported"), the bridge still downloads the
/// mission on connect, and it sees a first change of the mission: that
/// MISSION_CURRENT's (mission_id 0, total 0) differs from the (0, count)
/// the bridge synced at connect (it connects after the script's first
/// upload, so it never saw that one's (0, 0)). A second change announces
/// the same (0, 0) again and goes unnoticed: MAVSDK gives no signal to
/// catch it, and the bridge does not poll (not tested: a limitation).
#[test]
fn bridge_sees_a_mission_change_announced_by_mavsdk_alone() {
    let mission = mission_a();
    let mut site = Site::start("mavsdk", "mavsdk", &mission, 0.42);

    let m = site.until_mission("mission download on connect", &mission, 0);
    assert_eq!(m.opaque_id, 0, "MAVSDK has no mission opaque id");
    let (v, _) = site.until("vehicle state", Duration::from_secs(10), true, |v, _| {
        v.link_ok == 1 && v.soc.is_finite() && v.lat_deg.is_finite()
    });
    assert!((v.soc - 0.42).abs() < 1e-6, "{v:?}");
    assert_eq!(v.mission_count, 6);

    let (text_b, mission_b) = waypoints(&[
        [49.7209, 13.3684, 40.0],
        [49.7213, 13.3689, 40.0],
        [49.7217, 13.3694, 45.0],
    ]);
    site.peer.command(&format!("waypoints {text_b}"), "MISSION");
    site.until_mission("mission B announced by MAVSDK alone", &mission_b, 1);
    // MAVSDK announces every mission with the same (total 0, id 0): "not
    // supported". The bridge polls such a vehicle, so it sees a second
    // change too.
    let (text_c, mission_c) = waypoints(&[[49.7205, 13.3679, 35.0], [49.7201, 13.3675, 35.0]]);
    site.peer.command(&format!("waypoints {text_c}"), "MISSION");
    site.until_mission("mission C, found by polling", &mission_c, 2);

    let log = site.stop();
    assert!(log.contains("polling the mission"), "{log}");
    assert!(!log.contains("mission download failed"), "{log}");
}

//! The binary over real loopback UDP, spoken to with the mavlink crate alone.

use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkReader};
use std::net::UdpSocket;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A free range of `n` UDP ports from `seed` on, probed by binding.
fn free_base(n: u16, seed: u16) -> u16 {
    (0..200)
        .map(|k| seed + k * 37)
        .find(|&b| (0..n).all(|i| UdpSocket::bind(("127.0.0.1", b + i)).is_ok()))
        .expect("free ports")
}

fn send(sock: &UdpSocket, port: u16, msg: &MavMessage) {
    let mut buf = Vec::new();
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut buf, header, msg).unwrap();
    sock.send_to(&buf, ("127.0.0.1", port)).unwrap();
}

/// Receives until `want` matches a message, or the deadline passes.
fn recv_until<T>(
    sock: &UdpSocket,
    secs: f64,
    mut want: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
) -> Option<T> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut buf = [0u8; 65536];
    while Instant::now() < end {
        let Ok(n) = sock.recv(&mut buf) else { continue };
        let mut r = MavlinkReader::new(&buf[..n]);
        while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
            if let Some(t) = want(&h, &m) {
                return Some(t);
            }
        }
    }
    None
}

fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        mavlink_version: 3,
        ..Default::default()
    })
}

/// PX4's API link: vehicle i binds bind-port + i and sends to
/// 127.0.0.1:remote-port + i from boot, before anyone has spoken (a
/// `udpin` client there hears it); once a client has sent a datagram it
/// replies to the address that spoke last (a `udpout` client to the bind
/// port is answered, and the first one no longer hears anything).
#[test]
fn vehicle_ports_are_px4s_and_replies_go_to_the_last_sender() {
    let rbase = free_base(4, 22000 + (std::process::id() % 1000) as u16 * 20);
    let vbase = free_base(4, rbase + 5);
    let sbase = free_base(3, vbase + 5);
    // The udpin client binds its port before the simulator boots.
    let udpin = UdpSocket::bind(("127.0.0.1", rbase + 1)).unwrap();
    udpin
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_droneport-sim"))
        .args(["--vehicle-bind-port", &vbase.to_string()])
        .args(["--vehicle-remote-port", &rbase.to_string()])
        .args(["--station-base-port", &sbase.to_string()])
        .args(["--duration-s", "60", "--speedup", "2"])
        .env("RUST_LOG", "warn")
        .spawn()
        .expect("spawn droneport-sim");
    let _guard = Kill(child);
    // Heard without a word: sysid 2, from its bind port.
    let mut from = None;
    let end = Instant::now() + Duration::from_secs(5);
    let mut buf = [0u8; 65536];
    while Instant::now() < end && from.is_none() {
        let Ok((n, addr)) = udpin.recv_from(&mut buf) else {
            continue;
        };
        let mut r = MavlinkReader::new(&buf[..n]);
        while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
            if matches!(m, MavMessage::HEARTBEAT(_)) {
                assert_eq!(h.system_id, 2);
                from = Some(addr);
            }
        }
    }
    let from = from.expect("a heartbeat on the remote port before speaking");
    assert_eq!(from.port(), vbase + 1);
    // A udpin client answers to where it heard from: the vehicle replies.
    send(
        &udpin,
        from.port(),
        &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 2,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
    );
    assert!(
        recv_until(&udpin, 3.0, |_, m| {
            matches!(m, MavMessage::MISSION_COUNT(_)).then_some(())
        })
        .is_some()
    );
    // Another client speaks to the bind port: the link now goes there.
    let other = UdpSocket::bind("127.0.0.1:0").unwrap();
    other
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    send(&other, vbase + 1, &gcs_heartbeat());
    assert!(
        recv_until(&other, 3.0, |_, m| {
            matches!(m, MavMessage::HEARTBEAT(_)).then_some(())
        })
        .is_some(),
        "the last sender is answered"
    );
    // Drain what was in flight, then the first client hears nothing.
    recv_until(&udpin, 0.3, |_, _| None::<()>);
    let mut n = 0;
    recv_until(&udpin, 1.0, |_, _| {
        n += 1;
        None::<()>
    });
    assert_eq!(n, 0, "{n} messages still to the old peer");
    // Vehicle 0 still sends to its own remote port from boot.
    let v0 = UdpSocket::bind(("127.0.0.1", rbase)).unwrap();
    v0.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    assert_eq!(
        recv_until(&v0, 3.0, |h, m| matches!(m, MavMessage::HEARTBEAT(_))
            .then_some(h.system_id)),
        Some(1)
    );
}

#[test]
fn binary_serves_heartbeat_mission_and_station_slots() {
    let vbase = free_base(4, 20000 + (std::process::id() % 1000) as u16 * 20);
    let sbase = free_base(3, vbase + 10);
    let child = Command::new(env!("CARGO_BIN_EXE_droneport-sim"))
        .args(["--vehicle-bind-port", &vbase.to_string()])
        // Nobody listens there: heard only once we have spoken.
        .args(["--vehicle-remote-port", &(sbase + 5).to_string()])
        .args(["--station-base-port", &sbase.to_string()])
        .args(["--duration-s", "30", "--speedup", "2", "--px4-boot"])
        .env("RUST_LOG", "warn")
        .spawn()
        .expect("spawn droneport-sim");
    let _guard = Kill(child);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();

    // Vehicle 1 (sysid 2) binds base + 1: `udpout` to it, as to PX4's
    // 14580 + i, is answered once we have spoken.
    let port = vbase + 1;
    let hb = (0..50).find_map(|_| {
        send(&sock, port, &gcs_heartbeat());
        recv_until(&sock, 0.2, |h, m| match m {
            MavMessage::HEARTBEAT(d) => Some((h.system_id, d.clone())),
            _ => None,
        })
    });
    let (sysid, hb) = hb.expect("a heartbeat");
    assert_eq!(sysid, 2);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.custom_mode, 0x0304_0000);

    send(
        &sock,
        port,
        &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 2,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
    );
    let count = recv_until(&sock, 3.0, |_, m| match m {
        MavMessage::MISSION_COUNT(c) => Some(c.count),
        _ => None,
    })
    .expect("MISSION_COUNT");
    assert!(count > 10, "survey mission has {count} items");
    send(
        &sock,
        port,
        &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: 0,
            target_system: 2,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
    );
    let item = recv_until(&sock, 3.0, |_, m| match m {
        MavMessage::MISSION_ITEM_INT(d) => Some(d.clone()),
        _ => None,
    })
    .expect("MISSION_ITEM_INT");
    assert_eq!(item.seq, 0);
    // Positions start 3 simulated seconds after boot (--px4-boot).
    recv_until(&sock, 5.0, |_, m| {
        matches!(m, MavMessage::GLOBAL_POSITION_INT(_)).then_some(())
    })
    .expect("GLOBAL_POSITION_INT");
    let positions = {
        let mut n = 0;
        recv_until(&sock, 1.0, |_, m| {
            n += matches!(m, MavMessage::GLOBAL_POSITION_INT(_)) as u32;
            None::<()>
        });
        n
    };
    // 50 Hz at speedup 2 is about 100 per wall second.
    assert!(
        positions > 40,
        "{positions} GLOBAL_POSITION_INT in a second"
    );

    // Station 0: one BATTERY_STATUS per slot, battery_function = slot + 1.
    let st = UdpSocket::bind("127.0.0.1:0").unwrap();
    st.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    send(&st, sbase, &gcs_heartbeat());
    let mut seen = std::collections::BTreeMap::new();
    let end = Instant::now() + Duration::from_secs(3);
    let mut buf = [0u8; 65536];
    while Instant::now() < end && seen.len() < 4 {
        let Ok(n) = st.recv(&mut buf) else { continue };
        let mut r = MavlinkReader::new(&buf[..n]);
        while let Ok(raw) = r.read_any_raw_message::<MavMessage>() {
            if raw.message_id() == 147 {
                let p = raw.payload();
                seen.insert(p[32], (p[33], p[35]));
            }
            assert_eq!(raw.system_id(), 201);
        }
    }
    assert_eq!(
        seen.len(),
        4,
        "the survey's stations have 4 batteries: {seen:?}"
    );
    for (id, (function, pct)) in seen {
        assert_eq!(function, id + 1);
        assert_eq!(pct, 100);
    }
}

/// Upload (MISSION_REQUEST_INT from seq 0, as PX4 2026), MISSION_START, a
/// whole flight and the auto-disarm, over UDP at 20x.
#[test]
fn binary_flies_an_uploaded_mission() {
    let vbase = free_base(4, 21000 + (std::process::id() % 1000) as u16 * 20);
    let sbase = free_base(3, vbase + 10);
    let child = Command::new(env!("CARGO_BIN_EXE_droneport-sim"))
        .args(["--vehicle-bind-port", &vbase.to_string()])
        .args(["--vehicle-remote-port", &(sbase + 5).to_string()])
        .args(["--station-base-port", &sbase.to_string()])
        .args(["--duration-s", "600", "--speedup", "20"])
        .env("RUST_LOG", "warn")
        .spawn()
        .expect("spawn droneport-sim");
    let _guard = Kill(child);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    // A GCS heartbeat every 100 ms wall (2 s simulated), from the same socket.
    let beat = sock.try_clone().unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let beater = std::thread::spawn(move || {
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            send(&beat, vbase, &gcs_heartbeat());
            std::thread::sleep(Duration::from_millis(100));
        }
    });

    let home = recv_until(&sock, 5.0, |_, m| match m {
        MavMessage::HOME_POSITION(h) => Some((h.latitude, h.longitude)),
        _ => None,
    })
    .expect("HOME_POSITION");
    let item = |seq: u16, command: MavCmd, frame: MavFrame, dx: i32| MISSION_ITEM_INT_DATA {
        x: if frame == MavFrame::MAV_FRAME_MISSION {
            0
        } else {
            home.0
        },
        y: if frame == MavFrame::MAV_FRAME_MISSION {
            0
        } else {
            home.1 + dx
        },
        z: 10.0,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        autocontinue: 1,
        ..Default::default()
    };
    #[allow(deprecated)]
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    // About 20 m east (1e-7 deg of longitude is about 7 mm here).
    let items = [
        item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, rel, 0),
        item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, rel, 2900),
        item(2, MavCmd::MAV_CMD_NAV_LAND, rel, 2900),
    ];
    send(
        &sock,
        vbase,
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 3,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    let mut kinds = Vec::new();
    let ack = recv_until(&sock, 5.0, |_, m| {
        #[allow(deprecated)]
        let seq = match m {
            MavMessage::MISSION_REQUEST(r) => Some((false, r.seq)),
            MavMessage::MISSION_REQUEST_INT(r) => Some((true, r.seq)),
            MavMessage::MISSION_ACK(a) => return Some(a.mavtype),
            _ => None,
        };
        if let Some((int, seq)) = seq {
            kinds.push(int);
            send(
                &sock,
                vbase,
                &MavMessage::MISSION_ITEM_INT(items[seq as usize].clone()),
            );
        }
        None
    });
    assert_eq!(ack, Some(MavMissionResult::MAV_MISSION_ACCEPTED));
    assert_eq!(
        kinds,
        vec![true, true, true],
        "MISSION_REQUEST_INT from seq 0"
    );

    send(
        &sock,
        vbase,
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_MISSION_START,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    let mut reached = Vec::new();
    let mut acked = None;
    let disarmed_on_ground = recv_until(&sock, 10.0, |_, m| {
        match m {
            MavMessage::COMMAND_ACK(a) => acked = Some(a.result),
            MavMessage::MISSION_ITEM_REACHED(r) => reached.push(r.seq),
            MavMessage::HEARTBEAT(h)
                if reached.len() == 3
                    && !h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) =>
            {
                return Some(());
            }
            _ => {}
        }
        None
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    beater.join().unwrap();
    assert_eq!(acked, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(reached, vec![0, 1, 2]);
    assert!(disarmed_on_ground.is_some(), "auto-disarmed after landing");
}

/// `--stations-only` (beside real PX4 SITL): the stations answer, no
/// vehicle port is bound.
#[test]
fn stations_only_runs_the_stations_without_vehicles() {
    let vbase = free_base(4, 23000 + (std::process::id() % 1000) as u16 * 20);
    let sbase = free_base(3, vbase + 10);
    let child = Command::new(env!("CARGO_BIN_EXE_droneport-sim"))
        .args(["--vehicle-bind-port", &vbase.to_string()])
        .args(["--station-base-port", &sbase.to_string()])
        .args(["--duration-s", "20", "--stations-only"])
        .env("RUST_LOG", "warn")
        .spawn()
        .expect("spawn droneport-sim");
    let _guard = Kill(child);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let station = (0..50).find_map(|_| {
        send(&sock, sbase, &gcs_heartbeat());
        recv_until(&sock, 0.2, |h, m| match m {
            MavMessage::HEARTBEAT(_) => Some(h.system_id),
            _ => None,
        })
    });
    assert_eq!(station, Some(201), "station 201 answers on its port");
    // The vehicles' ports are free: nothing simulated binds them.
    for i in 0..4 {
        assert!(
            UdpSocket::bind(("127.0.0.1", vbase + i)).is_ok(),
            "vehicle port {} bound",
            vbase + i
        );
    }
}

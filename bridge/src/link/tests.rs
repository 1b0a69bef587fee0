//! The link layer over real sockets, a pseudo-terminal and raw bytes.
use super::*;
use mavlink::dialects::common::{BATTERY_STATUS_DATA, HEARTBEAT_DATA, MavBatteryFunction};

/// A station frame as the simulator writes it: battery_function patched
/// to `function` and the CRC recomputed.
pub(crate) fn station_battery_frame(sysid: u8, slot: u8, pct: i8, function: u8) -> Vec<u8> {
    use mavlink::dialects::common::MavBatteryChargeState;
    let d = BATTERY_STATUS_DATA {
        id: slot,
        battery_remaining: pct,
        voltages: [u16::MAX; 10],
        charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        ..Default::default()
    };
    droneport_mav::station::encode_battery_function(sysid, 1, 0, &d, function)
}

#[test]
fn endpoints_parse() {
    let e: Endpoint = "udpout:127.0.0.1:14540".parse().unwrap();
    assert_eq!(e, Endpoint::UdpOut("127.0.0.1:14540".parse().unwrap()));
    let e: Endpoint = "udpin://0.0.0.0:14550".parse().unwrap();
    assert_eq!(e, Endpoint::UdpIn("0.0.0.0:14550".parse().unwrap()));
    assert!("udpout:nonsense".parse::<Endpoint>().is_err());
}

#[test]
fn heartbeat_is_a_gcs_by_default() {
    use droneport_model::deployment::HeartbeatType;
    let MavMessage::HEARTBEAT(h) = own_heartbeat(HeartbeatType::default()) else {
        panic!()
    };
    assert_eq!(h.mavtype as u8, 6, "MAV_TYPE_GCS");
    assert_eq!(h.autopilot as u8, 8, "MAV_AUTOPILOT_INVALID");
    let MavMessage::HEARTBEAT(h) = own_heartbeat(HeartbeatType::Onboard) else {
        panic!()
    };
    assert_eq!(h.mavtype as u8, 18, "MAV_TYPE_ONBOARD_CONTROLLER");
    assert_eq!(h.autopilot as u8, 8);
    // The mav_type number the config documents is the one sent.
    for k in [HeartbeatType::Gcs, HeartbeatType::Onboard] {
        let MavMessage::HEARTBEAT(h) = own_heartbeat(k) else {
            panic!()
        };
        assert_eq!(h.mavtype as u8, k.mav_type());
    }
}

#[test]
fn all_endpoint_forms_parse() {
    let e: Endpoint = "tcpout:127.0.0.1:5760".parse().unwrap();
    assert_eq!(e, Endpoint::TcpOut("127.0.0.1:5760".parse().unwrap()));
    assert_eq!(e.to_string(), "tcpout:127.0.0.1:5760");
    let e: Endpoint = "serial:/dev/ttyUSB0:57600".parse().unwrap();
    assert_eq!(
        e,
        Endpoint::Serial {
            path: "/dev/ttyUSB0".into(),
            baud: 57600
        }
    );
    assert_eq!(e.to_string(), "serial:/dev/ttyUSB0:57600");
    // A path with a colon: the baud rate is after the last one.
    let e: Endpoint = "serial:/dev/serial/by-id/usb-PX4:1-if00:921600"
        .parse()
        .unwrap();
    assert!(matches!(e, Endpoint::Serial { ref path, baud: 921600 }
        if path == "/dev/serial/by-id/usb-PX4:1-if00"));
    for (bad, says) in [
        (
            "tcp:1.2.3.4:5",
            "expected udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:PATH:BAUD",
        ),
        ("tcpin:127.0.0.1:5760", "expected udpin"),
        ("nonsense", "expected udpin"),
        ("tcpout:127.0.0.1", "cannot resolve"),
        ("udpin:host.invalid:x", "cannot resolve"),
        ("serial:/dev/ttyUSB0", "expected serial:PATH:BAUD"),
        ("serial::57600", "no device path"),
        (
            "serial:/dev/ttyS0:fast",
            "baud rate \"fast\" is not a number",
        ),
        ("serial:/dev/ttyS0:12345", "baud rate 12345 not supported"),
    ] {
        let e = bad.parse::<Endpoint>().unwrap_err().to_string();
        assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
        assert!(e.contains(says), "{bad}: {e}");
    }
}

/// A CRC-valid frame of a development-dialect message (id, CRC_EXTRA
/// from the table) with a payload of `len` bytes.
fn foreign_frame(id: u32, len: u8) -> Vec<u8> {
    let extra = droneport_mav::dialects::foreign_extra_crc(id).expect("in the table");
    let mut f = vec![
        0xFD,
        len,
        0,
        0,
        3,
        1,
        1,
        id as u8,
        (id >> 8) as u8,
        (id >> 16) as u8,
    ];
    f.extend((0..len).map(|i| i.wrapping_mul(7)));
    let crc = mavlink::calculate_crc(&f[1..], extra);
    f.extend(crc.to_le_bytes());
    f
}

#[test]
fn other_dialects_are_counted_apart_from_corrupt_bytes() {
    let hb = encode(1, 1, 0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    let dev = foreign_frame(152, 6); // MEMINFO
    let mut bad = foreign_frame(152, 6);
    bad[12] ^= 0x55; // payload changed: CRC wrong
    let mut bytes = hb.clone();
    bytes.extend(&dev);
    bytes.extend(&hb);
    bytes.extend(&bad);
    bytes.extend(&hb);
    let mut stats = LinkStats::default();
    let mut out = Vec::new();
    let used = decode_bytes(&bytes, false, &mut stats, &mut out);
    assert_eq!(used, bytes.len());
    assert_eq!(out.len(), 3, "all heartbeats survive");
    assert_eq!(stats.frames, 3);
    assert_eq!(stats.unknown_frames, 1, "the valid MEMINFO");
    assert_eq!(
        stats.unknown_ids.iter().copied().collect::<Vec<_>>(),
        vec![152]
    );
    assert_eq!(stats.corrupt_bytes, bad.len() as u64, "the corrupted one");
    // Garbage alone is corrupt, never unknown.
    let mut stats = LinkStats::default();
    decode_bytes(&[0x13, 0x37, 0xFD, 1, 2], false, &mut stats, &mut out);
    assert_eq!((stats.unknown_frames, stats.corrupt_bytes), (0, 5));
}

#[test]
fn stream_keeps_a_partial_frame_for_the_next_read() {
    let hb = encode(4, 1, 0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    let mut all = vec![0x00, 0x42];
    all.extend(&hb);
    all.extend(&hb);
    let mut stats = LinkStats::default();
    // Fed in every possible split: both frames, exactly once.
    for cut in 0..all.len() {
        let mut out = Vec::new();
        let mut rx = all[..cut].to_vec();
        let used = decode_bytes(&rx, true, &mut stats, &mut out);
        rx.drain(..used);
        rx.extend(&all[cut..]);
        let used = decode_bytes(&rx, true, &mut stats, &mut out);
        assert_eq!(used, rx.len(), "cut {cut}");
        assert_eq!(out.len(), 2, "cut {cut}");
    }
    // A datagram is complete: a cut-off frame is skipped, not kept.
    let mut out = Vec::new();
    let used = decode_bytes(&hb[..10], false, &mut stats, &mut out);
    assert_eq!((used, out.len()), (10, 0));
}

#[test]
fn tcp_loopback_and_reconnect() {
    use std::net::TcpListener;
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = server.local_addr().unwrap();
    let mut link = Link::open("tcp", Endpoint::TcpOut(addr), LocalIds::default()).unwrap();
    assert!(link.is_connected());
    let (mut peer, _) = server.accept().unwrap();
    peer.set_read_timeout(Some(std::time::Duration::from_secs(2)))
        .unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    assert!(link.send(&hb).unwrap());
    let mut got = [0u8; 64];
    let n = peer.read(&mut got).unwrap();
    let frames = decode_datagram(&got[..n]);
    assert_eq!(frames[0].header.system_id, 191);
    // Two frames from the vehicle, written in odd pieces.
    let mut bytes = encode(1, 1, 0, &hb);
    bytes.extend(encode(1, 1, 1, &hb));
    let mut frames = Vec::new();
    for chunk in bytes.chunks(5) {
        peer.write_all(chunk).unwrap();
        peer.flush().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(2));
        link.poll(&mut frames);
    }
    for _ in 0..200 {
        if frames.len() >= 2 {
            break;
        }
        link.poll(&mut frames);
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(frames.len(), 2);
    assert_eq!(link.stats().corrupt_bytes, 0);
    // The server side closes: the link sees it and connects again.
    drop(peer);
    for _ in 0..200 {
        link.poll(&mut frames);
        if !link.is_connected() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(!link.is_connected(), "loss detected");
    let mut again = false;
    for _ in 0..200 {
        link.poll(&mut frames);
        if link.is_connected() {
            again = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(again, "reconnected");
    let (mut peer, _) = server.accept().unwrap();
    peer.set_read_timeout(Some(std::time::Duration::from_secs(2)))
        .unwrap();
    assert!(link.send(&hb).unwrap());
    let n = peer.read(&mut got).unwrap();
    assert_eq!(decode_datagram(&got[..n]).len(), 1);
}

#[test]
fn tcp_server_not_up_is_no_error() {
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = free.local_addr().unwrap();
    drop(free);
    let mut link = Link::open("tcp", Endpoint::TcpOut(addr), LocalIds::default()).unwrap();
    assert!(!link.is_connected());
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    assert!(!link.send(&hb).unwrap(), "nobody to send to");
    assert_eq!(link.poll(&mut Vec::new()), 0);
}

#[test]
fn serial_over_a_pseudo_terminal() {
    // SAFETY: plain libc pty calls on a descriptor we own.
    let (master, slave) = unsafe {
        let m = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
        assert!(m >= 0);
        assert_eq!(libc::grantpt(m), 0);
        assert_eq!(libc::unlockpt(m), 0);
        let name = std::ffi::CStr::from_ptr(libc::ptsname(m))
            .to_str()
            .unwrap()
            .to_owned();
        use std::os::fd::FromRawFd;
        (std::fs::File::from_raw_fd(m), name)
    };
    let ep: Endpoint = format!("serial:{slave}:57600").parse().unwrap();
    let mut link = Link::open("serial", ep, LocalIds::default()).unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let mut m = master;
    m.write_all(&encode(1, 1, 0, &hb)).unwrap();
    let mut frames = Vec::new();
    for _ in 0..200 {
        link.poll(&mut frames);
        if !frames.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(frames[0].header.system_id, 1);
    assert!(link.send(&hb).unwrap());
    let mut got = [0u8; 64];
    let n = m.read(&mut got).unwrap();
    assert_eq!(decode_datagram(&got[..n])[0].header.system_id, 191);
    // A missing device: a clear error naming the endpoint.
    let e = Link::open(
        "serial",
        "serial:/dev/does-not-exist:57600".parse().unwrap(),
        LocalIds::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("serial:/dev/does-not-exist:57600"), "{e}");
}

#[test]
fn garbage_is_skipped_and_frames_survive() {
    let mut bytes = vec![0xFD, 0x01, 0x02, 0xFE, 0x55, 0x00];
    bytes.extend(encode(
        1,
        1,
        5,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    ));
    bytes.extend([0x13, 0x37, 0xFD]);
    let mut corrupt = encode(2, 1, 6, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    let last = corrupt.len() - 1;
    corrupt[last] ^= 0xFF; // bad CRC
    bytes.extend(corrupt);
    bytes.extend(encode(
        3,
        1,
        7,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    ));
    let frames = decode_datagram(&bytes);
    let ids: Vec<u32> = frames.iter().map(|f| f.header.system_id).collect();
    assert_eq!(ids, vec![1, 3]);
    assert!(decode_datagram(&[]).is_empty());
    assert!(decode_datagram(&[0xFD; 300]).is_empty());
}

#[test]
fn station_battery_function_is_read_raw() {
    for (slot, function) in [(0u8, 1u8), (3, 4), (6, 7), (15, 16)] {
        let frames = decode_datagram(&station_battery_frame(201, slot, 87, function));
        assert_eq!(frames.len(), 1, "slot {slot}");
        let b = frames[0].battery.expect("raw battery");
        assert_eq!(b.function_raw, function);
        assert_eq!(b.id, slot);
        assert_eq!(b.remaining_pct, 87);
        let MavMessage::BATTERY_STATUS(d) = &frames[0].msg else {
            panic!("not a battery status");
        };
        assert_eq!(d.battery_remaining, 87);
        if function > 4 {
            assert_eq!(
                d.battery_function,
                MavBatteryFunction::MAV_BATTERY_FUNCTION_UNKNOWN
            );
        }
    }
}

#[test]
fn udp_round_trip_out_and_in() {
    let ids = LocalIds::default();
    let mut server = Link::open("in", "udpin:127.0.0.1:0".parse().unwrap(), ids).unwrap();
    // Nobody to answer yet.
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    assert!(!server.send(&hb).unwrap());
    let addr = server.local_addr().unwrap();
    let mut client = Link::open(
        "out",
        Endpoint::UdpOut(addr),
        LocalIds {
            sysid: 7,
            compid: 1,
        },
    )
    .unwrap();
    assert!(client.send(&hb).unwrap());
    let mut got = Vec::new();
    for _ in 0..200 {
        server.poll(&mut got);
        if !got.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(got[0].header.system_id, 7);
    // Now the server replies to the last sender.
    assert!(server.send(&hb).unwrap());
    let mut back = Vec::new();
    for _ in 0..200 {
        client.poll(&mut back);
        if !back.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(back[0].header.system_id, 191);
    assert_eq!(back[0].header.component_id, 191);
}

proptest::proptest! {
    /// Arbitrary bytes, alone or around a valid frame, never panic, and
    /// the valid frame is still found.
    #[test]
    fn random_bytes_never_panic(
        before in proptest::collection::vec(proptest::num::u8::ANY, 0..300),
        after in proptest::collection::vec(proptest::num::u8::ANY, 0..300),
    ) {
        let _ = decode_datagram(&before);
        let mut bytes = before.clone();
        let hb = encode(9, 1, 0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        bytes.extend_from_slice(&hb);
        bytes.extend_from_slice(&after);
        let frames = decode_datagram(&bytes);
        proptest::prop_assert!(frames.iter().any(|f| f.header.system_id == 9));
    }
}

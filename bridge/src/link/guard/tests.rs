//! Guarded links over real UDP on loopback: what is believed, what is
//! dropped and counted.

use std::net::UdpSocket;
use std::time::Duration;

use droneport_mav::signing::LinkSigner;
use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};

use crate::link::{Endpoint, Frame, Link, LinkGuard, LinkOptions, LocalIds, OpenError, encode};

const KEY: [u8; 32] = [0x5a; 32];

fn hb() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
}

fn peer_socket() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s
}

fn v1(sysid: u8) -> Vec<u8> {
    let mut raw = mavlink::MAVLinkV1MessageRaw::new();
    let header = mavlink::MavHeader {
        system_id: u32::from(sysid),
        component_id: 1,
        sequence: 0,
    };
    raw.serialize_message(header, &hb());
    raw.raw_bytes().to_vec()
}

/// Polls until `want` frames arrived or a second passed.
fn poll_for(link: &mut Link, want: usize) -> Vec<Frame> {
    let mut got = Vec::new();
    for _ in 0..200 {
        link.poll(&mut got);
        if got.len() >= want {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Anything else in flight lands too.
    std::thread::sleep(Duration::from_millis(20));
    link.poll(&mut got);
    got
}

fn udpin(sysid: u8, signer: Option<LinkSigner>) -> Link {
    let ep: Endpoint = "udpin:127.0.0.1:0".parse().unwrap();
    Link::open("guarded", ep, LocalIds::default())
        .unwrap()
        .with_guard(LinkGuard {
            sysid,
            signer,
            peer: None,
        })
}

#[test]
fn signed_link_admits_its_key_and_counts_each_refusal() {
    let mut link = udpin(1, Some(LinkSigner::new(KEY, 0, false, 0)));
    let to = link.local_addr().unwrap();
    let vehicle = peer_socket();
    let ours = LinkSigner::new(KEY, 7, false, 0);
    let theirs = LinkSigner::new([0x33; 32], 7, false, 0);
    let first = ours.sign(&encode(1, 1, 0, &hb())).unwrap();
    for bytes in [
        first.clone(),
        encode(1, 1, 1, &hb()),                        // unsigned
        theirs.sign(&encode(1, 1, 2, &hb())).unwrap(), // another key
        v1(1),                                         // MAVLink 1
        first.clone(),                                 // replayed
        ours.sign(&encode(1, 1, 3, &hb())).unwrap(),   // a fresh one
    ] {
        vehicle.send_to(&bytes, to).unwrap();
    }
    let got = poll_for(&mut link, 2);
    let seqs: Vec<u8> = got.iter().map(|f| f.header.sequence).collect();
    assert_eq!(seqs, [0, 3], "only the frames signed with the key, once");
    let s = link.stats();
    assert_eq!(
        (s.unsigned, s.bad_signature, s.mavlink1, s.replayed),
        (1, 1, 1, 1),
        "{s:?}"
    );
    assert_eq!(s.refused(), 4);
    // What the link sends is signed with the key, to the peer it bound.
    assert!(link.send(&hb()).unwrap());
    let mut buf = [0u8; 300];
    let (n, _) = vehicle.recv_from(&mut buf).unwrap();
    let raw = mavlink::MavlinkReader::new(&buf[..n])
        .read_any_raw_message::<MavMessage>()
        .unwrap();
    assert_eq!(LinkSigner::new(KEY, 0, false, 0).admit(&raw), Ok(()));
    assert!(
        LinkSigner::new([0x33; 32], 0, false, 0)
            .admit(&raw)
            .is_err(),
        "not signed with another key"
    );
    assert!(link.signing_timestamp().unwrap() > 0);
}

#[test]
fn mavlink1_passes_only_where_allowed() {
    let mut link = udpin(1, Some(LinkSigner::new(KEY, 0, true, 0)));
    let to = link.local_addr().unwrap();
    let vehicle = peer_socket();
    vehicle.send_to(&v1(1), to).unwrap();
    vehicle.send_to(&encode(1, 1, 1, &hb()), to).unwrap();
    let got = poll_for(&mut link, 1);
    assert_eq!(got.len(), 1, "the MAVLink 1 frame");
    assert_eq!((link.stats().mavlink1, link.stats().unsigned), (0, 1));
}

#[test]
fn a_spoofer_on_another_port_is_dropped_unread() {
    for signed in [false, true] {
        let signer = || signed.then(|| LinkSigner::new(KEY, 0, false, 0));
        let mut link = udpin(1, signer());
        let to = link.local_addr().unwrap();
        let vehicle = peer_socket();
        let spoofer = peer_socket();
        let frame = |seq| {
            let f = encode(1, 1, seq, &hb());
            match &signer() {
                Some(s) => s.sign(&f).unwrap(),
                None => f,
            }
        };
        vehicle.send_to(&frame(0), to).unwrap();
        assert_eq!(poll_for(&mut link, 1).len(), 1, "signed {signed}");
        // Same system id, even the same key: another address.
        spoofer.send_to(&frame(1), to).unwrap();
        spoofer.send_to(&frame(2), to).unwrap();
        vehicle.send_to(&frame(3), to).unwrap();
        let got = poll_for(&mut link, 1);
        let seqs: Vec<u8> = got.iter().map(|f| f.header.sequence).collect();
        assert_eq!(seqs, [3], "signed {signed}");
        assert_eq!(link.stats().foreign_peer, 2);
        // Replies still go to the vehicle, not to the spoofer.
        assert!(link.send(&hb()).unwrap());
        let mut buf = [0u8; 300];
        assert!(vehicle.recv_from(&mut buf).is_ok());
        spoofer
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        assert!(
            spoofer.recv_from(&mut buf).is_err(),
            "nothing to the spoofer"
        );
    }
}

#[test]
fn another_systems_frames_are_dropped_and_do_not_bind_the_peer() {
    // A station's link: a vehicle's frames sent into it are not its own.
    let mut link = udpin(201, None);
    let to = link.local_addr().unwrap();
    let intruder = peer_socket();
    let station = peer_socket();
    intruder.send_to(&encode(1, 1, 0, &hb()), to).unwrap();
    assert!(poll_for(&mut link, 1).is_empty());
    assert_eq!(link.stats().foreign_sysid, 1);
    assert!(
        !link.send(&hb()).unwrap(),
        "no peer bound by a foreign frame"
    );
    station.send_to(&encode(201, 1, 0, &hb()), to).unwrap();
    let got = poll_for(&mut link, 1);
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].header.system_id, 201);
    // A datagram of both systems from the station: only its own frame.
    let mut both = encode(1, 1, 1, &hb());
    both.extend(encode(201, 1, 2, &hb()));
    station.send_to(&both, to).unwrap();
    let got = poll_for(&mut link, 1);
    assert_eq!(
        got.iter().map(|f| f.header.sequence).collect::<Vec<_>>(),
        [2]
    );
    assert_eq!(link.stats().foreign_sysid, 2);
}

#[test]
fn udpout_hears_only_its_peer_and_a_configured_udpin_peer_is_fixed() {
    let station = peer_socket();
    let spoofer = peer_socket();
    let ep = Endpoint::UdpOut(station.local_addr().unwrap());
    let mut link = Link::open("station 201", ep, LocalIds::default())
        .unwrap()
        .with_guard(LinkGuard {
            sysid: 201,
            signer: None,
            peer: None,
        });
    assert!(
        link.local_addr().unwrap().ip().is_loopback(),
        "default bind"
    );
    assert!(link.send(&hb()).unwrap());
    let to = link.local_addr().unwrap();
    spoofer.send_to(&encode(201, 1, 0, &hb()), to).unwrap();
    station.send_to(&encode(201, 1, 1, &hb()), to).unwrap();
    let got = poll_for(&mut link, 1);
    assert_eq!(
        got.iter().map(|f| f.header.sequence).collect::<Vec<_>>(),
        [1]
    );
    assert_eq!(link.stats().foreign_peer, 1);

    // udpin with `peer`: the first sender is not believed if it is not it.
    let vehicle = peer_socket();
    let mut link = Link::open(
        "vehicle 1",
        "udpin:127.0.0.1:0".parse().unwrap(),
        LocalIds::default(),
    )
    .unwrap()
    .with_guard(LinkGuard {
        sysid: 1,
        signer: None,
        peer: Some(vehicle.local_addr().unwrap()),
    });
    let to = link.local_addr().unwrap();
    spoofer.send_to(&encode(1, 1, 0, &hb()), to).unwrap();
    vehicle.send_to(&encode(1, 1, 1, &hb()), to).unwrap();
    let got = poll_for(&mut link, 1);
    assert_eq!(
        got.iter().map(|f| f.header.sequence).collect::<Vec<_>>(),
        [1]
    );
    assert_eq!(link.stats().foreign_peer, 1);
}

#[test]
fn udpout_off_this_machine_needs_a_bind_address() {
    let ep: Endpoint = "udpout:192.0.2.7:14550".parse().unwrap();
    let e = Link::open("radio", ep.clone(), LocalIds::default()).unwrap_err();
    assert!(matches!(e, OpenError::NeedsBind(_)), "{e}");
    assert!(e.to_string().contains("udpout:192.0.2.7:14550") && e.to_string().contains("bind"));
    let opts = LinkOptions {
        bind: Some("0.0.0.0".parse().unwrap()),
    };
    assert!(Link::open_with("radio", ep, LocalIds::default(), opts).is_ok());
}

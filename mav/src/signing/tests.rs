use super::*;
use mavlink::MavlinkReader;
use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};

const KEY: Key = [7; 32];

fn hb() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
}

/// The crate's reading of one frame.
fn read(bytes: &[u8]) -> MAVLinkMessageRaw {
    MavlinkReader::new(bytes)
        .read_any_raw_message::<MavMessage>()
        .expect("a CRC-valid frame")
}

fn v1_frame() -> Vec<u8> {
    let mut raw = mavlink::MAVLinkV1MessageRaw::new();
    raw.serialize_message(
        mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        &hb(),
    );
    raw.raw_bytes().to_vec()
}

#[test]
fn signed_with_the_key_is_admitted_once() {
    let tx = LinkSigner::new(KEY, 3, false, 0);
    let rx = LinkSigner::new(KEY, 0, false, 0);
    let frame = tx.sign(&crate::encode(1, 1, 0, &hb())).unwrap();
    assert_eq!(frame[2] & IFLAG_SIGNED, 1);
    assert_eq!(
        frame.len(),
        crate::encode(1, 1, 0, &hb()).len() + SIGNATURE_LEN
    );
    // CRC-valid for any reader, signature or not.
    let raw = read(&frame);
    assert_eq!(rx.admit(&raw), Ok(()));
    assert_eq!(
        rx.admit(&raw),
        Err(Refusal::Replayed),
        "the same frame again"
    );
    let next = tx.sign(&crate::encode(1, 1, 1, &hb())).unwrap();
    assert_eq!(rx.admit(&read(&next)), Ok(()), "a newer one");
    assert!(rx.highest_timestamp() >= tx.highest_timestamp());
}

#[test]
fn unsigned_wrong_key_altered_and_mavlink1_are_refused() {
    let rx = LinkSigner::new(KEY, 0, false, 0);
    let unsigned = crate::encode(1, 1, 0, &hb());
    assert_eq!(rx.admit(&read(&unsigned)), Err(Refusal::Unsigned));
    let other = LinkSigner::new([8; 32], 0, false, 0);
    let wrong = other.sign(&unsigned).unwrap();
    assert_eq!(rx.admit(&read(&wrong)), Err(Refusal::BadSignature));
    // A signature byte changed: still CRC-valid (the CRC is before it).
    let mut altered = LinkSigner::new(KEY, 0, false, 0).sign(&unsigned).unwrap();
    let last = altered.len() - 1;
    altered[last] ^= 1;
    assert_eq!(rx.admit(&read(&altered)), Err(Refusal::BadSignature));
    assert_eq!(rx.admit(&read(&v1_frame())), Err(Refusal::Mavlink1));
    let lax = LinkSigner::new(KEY, 0, true, 0);
    assert_eq!(lax.admit(&read(&v1_frame())), Ok(()), "allowed explicitly");
    assert_eq!(lax.admit(&read(&unsigned)), Err(Refusal::Unsigned));
    // What is no unsigned MAVLink 2 frame is not signed.
    assert!(rx.sign(&wrong).is_none());
    assert!(rx.sign(&v1_frame()).is_none());
    assert!(rx.sign(&unsigned[..5]).is_none());
}

#[test]
fn a_floor_ahead_of_the_clock_is_never_signed_below() {
    let floor = now_timestamp() + 3_600 * 100_000; // an hour ahead
    let tx = LinkSigner::new(KEY, 1, false, floor);
    let raw = read(&tx.sign(&crate::encode(1, 1, 0, &hb())).unwrap());
    let MAVLinkMessageRaw::V2(v2) = &raw else {
        panic!("v2")
    };
    assert!(
        v2.signature_timestamp() > floor,
        "{} <= {floor}",
        v2.signature_timestamp()
    );
    assert_eq!(v2.signature_link_id(), 1);
    // Without the floor the clock is used: behind it.
    let fresh = LinkSigner::new(KEY, 1, false, 0);
    let MAVLinkMessageRaw::V2(v2) = read(&fresh.sign(&crate::encode(1, 1, 0, &hb())).unwrap())
    else {
        panic!("v2")
    };
    assert!(v2.signature_timestamp() < floor);
    // A receiver that saw the floor refuses a stream far behind it.
    let rx = LinkSigner::new(KEY, 0, false, floor);
    let old = LinkSigner::new(KEY, 1, false, 0);
    let stale = old.sign(&crate::encode(2, 1, 0, &hb())).unwrap();
    assert_eq!(rx.admit(&read(&stale)), Err(Refusal::Replayed));
}

#[test]
fn the_lease_stays_ahead_of_what_is_used() {
    let mut lease = TimestampLease::resume(0);
    assert_eq!(lease.floor(), 0);
    let t0 = 1_000_000_000;
    let r = lease.extend(t0).expect("nothing reserved yet");
    assert_eq!(r, t0 + TimestampLease::RESERVE);
    assert_eq!(lease.extend(t0 + 10), None, "well within");
    let near = r - TimestampLease::RESERVE / 2;
    let r2 = lease.extend(near).expect("half used");
    assert!(r2 > r && r2 > near);
    // After a crash with the clock gone back, the links start at the
    // floor (their highest), which is extended at once, never below.
    let mut after_crash = TimestampLease::resume(r2);
    assert_eq!(after_crash.floor(), r2);
    assert_eq!(after_crash.extend(5), None, "a clock behind is no use");
    let r3 = after_crash
        .extend(after_crash.floor())
        .expect("at the floor");
    assert!(r3 > r2);
}

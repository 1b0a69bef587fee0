//! The simulator's MAVLink plumbing. The wire facts themselves (mission
//! items to and from MISSION_ITEM_INT, MAV_CMD / MAV_FRAME numbers, frame
//! encoding, the station's BATTERY_STATUS byte) are `droneport_mav`'s, the
//! same code the bridge speaks with; here are only what a simulated vehicle
//! reads that the bridge never does (COMMAND_INT coordinates) and datagram
//! decoding.

use droneport_mav::signing::{LinkSigner, Refusal};
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, Message};

pub use droneport_mav::convert::{
    command_from_u16 as cmd_from_u16, frame_from_u8, from_mission_item_int as item_from_int,
    is_global_frame, is_local_frame,
};
pub use droneport_mav::encode;
pub use mavlink::dialects::common;

/// The MISSION_ITEM_INT for a stored item (unknown command or frame, or x/y
/// beyond the wire's range: `None`).
pub fn item_to_int(
    it: &shared_types::MissionItem,
    target: (u8, u8),
) -> Option<common::MISSION_ITEM_INT_DATA> {
    droneport_mav::convert::to_mission_item_int(it, target.0, target.1).ok()
}

/// Latitude or longitude of a COMMAND_INT (degE7): INT32_MAX is "unset"
/// (MAVLink), and so is 0, which older senders use for it (0 is no valid
/// position anyway). Unset is NaN: "keep the current one".
pub fn command_int_deg(value: i32) -> f64 {
    if value == i32::MAX || value == 0 {
        f64::NAN
    } else {
        f64::from(value) / 1e7
    }
}

/// A station's BATTERY_STATUS frame ([`droneport_mav::station`]); any other
/// message as it is.
pub fn encode_station_battery(sysid: u8, compid: u8, sequence: u8, msg: &MavMessage) -> Vec<u8> {
    match msg {
        MavMessage::BATTERY_STATUS(d) => {
            droneport_mav::station::encode_station_battery(sysid, compid, sequence, d)
        }
        _ => encode(sysid, compid, sequence, msg),
    }
}

/// [`decode_all`] on a signed link: frames `signer` refuses are skipped
/// and their reasons returned (the bridge's rule, `droneport_mav::signing`).
pub fn decode_all_signed(
    datagram: &[u8],
    signer: &LinkSigner,
) -> (Vec<(MavHeader, MavMessage)>, Vec<Refusal>) {
    let mut reader = MavlinkReader::new(datagram);
    let mut out = Vec::new();
    let mut refused = Vec::new();
    loop {
        let raw = match reader.read_any_raw_message::<MavMessage>() {
            Ok(raw) => raw,
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(e) => {
                tracing::debug!("undecodable frame: {e}");
                continue;
            }
        };
        if let Err(r) = signer.admit(&raw) {
            refused.push(r);
            continue;
        }
        let header = MavHeader {
            system_id: raw.system_id(),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(m) => out.push((header, m)),
            Err(e) => tracing::debug!("undecodable message: {e}"),
        }
    }
    (out, refused)
}

/// Every MAVLink frame in one datagram, with the sender's ids; frames that do
/// not parse (unknown enum values, bad CRC) are skipped.
pub fn decode_all(datagram: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let mut reader = MavlinkReader::new(datagram);
    let mut out = Vec::new();
    loop {
        match reader.read_any_message::<MavMessage>() {
            Ok(m) => out.push(m),
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(e) => tracing::debug!("undecodable frame: {e}"),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavCmd, MavFrame};
    use shared_types::MissionItem;

    #[test]
    #[allow(deprecated)]
    fn enum_conversions() {
        assert_eq!(cmd_from_u16(16), Some(MavCmd::MAV_CMD_NAV_WAYPOINT));
        assert_eq!(
            cmd_from_u16(206),
            Some(MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_DIST)
        );
        assert_eq!(cmd_from_u16(65000), None);
        assert_eq!(
            frame_from_u8(6),
            Some(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        );
        assert_eq!(frame_from_u8(2), Some(MavFrame::MAV_FRAME_MISSION));
    }

    fn item(frame: u8, command: u16, params: [f64; 7]) -> MissionItem {
        MissionItem {
            seq: 3,
            current: false,
            frame,
            command,
            params,
            autocontinue: true,
        }
    }

    /// The reported bugs: a NaN latitude went out as 0 and INT32_MAX came
    /// back as 214.7 degrees; local x/y were sent as whole metres.
    #[test]
    fn nan_xy_is_int32_max_and_back() {
        let nan = item(6, 16, [0.0, 0.0, 0.0, f64::NAN, f64::NAN, f64::NAN, 50.0]);
        let w = item_to_int(&nan, (1, 1)).unwrap();
        assert_eq!((w.x, w.y), (i32::MAX, i32::MAX));
        let back = item_from_int(&w);
        assert!(back.lat().is_nan() && back.lon().is_nan(), "{back:?}");
        assert!(back.params[3].is_nan());
        // The same marker in the mission frame too.
        let rtl = item(2, 20, [f64::NAN; 7]);
        let w = item_to_int(&rtl, (1, 1)).unwrap();
        assert_eq!((w.x, w.y), (i32::MAX, i32::MAX));
        assert!(item_from_int(&w).params.iter().all(|p| p.is_nan()));
    }

    #[test]
    fn global_is_deg_e7_local_is_metres_e4_mission_is_plain() {
        let g = item(3, 16, [0.0, 0.0, 0.0, 0.0, 49.7218265, 13.3645348, 50.0]);
        let w = item_to_int(&g, (1, 1)).unwrap();
        assert_eq!((w.x, w.y), (497_218_265, 133_645_348));
        assert!((item_from_int(&w).lat() - 49.7218265).abs() < 1e-9);
        let l = item(1, 16, [0.0, 0.0, 0.0, 0.0, 12.3456, -7.5, -10.0]);
        let w = item_to_int(&l, (1, 1)).unwrap();
        assert_eq!((w.x, w.y), (123_456, -75_000));
        let back = item_from_int(&w);
        assert_eq!((back.params[4], back.params[5]), (12.3456, -7.5));
        let m = item(2, 206, [25.0, 0.0, 1.0, 0.0, 7.0, -3.0, 0.0]);
        let w = item_to_int(&m, (1, 1)).unwrap();
        assert_eq!((w.x, w.y), (7, -3));
        // Out of range is refused, never sent clamped or as the NaN marker.
        let far = item(1, 16, [0.0, 0.0, 0.0, 0.0, 1e9, -1e9, 0.0]);
        assert!(item_to_int(&far, (1, 1)).is_none());
    }

    #[test]
    fn command_int_unset_coordinates() {
        assert!(command_int_deg(i32::MAX).is_nan());
        assert!(command_int_deg(0).is_nan());
        assert_eq!(command_int_deg(497_218_265), 49.7218265);
    }

    #[test]
    fn round_trip_and_patched_battery() {
        let hb = MavMessage::HEARTBEAT(Default::default());
        let mut bytes = encode(1, 1, 7, &hb);
        let bat = MavMessage::BATTERY_STATUS(common::BATTERY_STATUS_DATA {
            id: 6,
            battery_remaining: 80,
            charge_state: common::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
            ..Default::default()
        });
        let patched = encode_station_battery(201, 1, 8, &bat);
        // The payload byte holds 7; the CRC is valid, so a raw reader accepts it.
        assert_eq!(patched[10 + 33], 7);
        bytes.extend_from_slice(&encode(1, 1, 9, &hb));
        let got = decode_all(&bytes);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0.sequence, 7);
        let mut raw_reader = MavlinkReader::new(&patched[..]);
        let raw = raw_reader
            .read_any_raw_message::<MavMessage>()
            .expect("valid crc");
        assert_eq!(raw.message_id(), 147);
    }

    #[test]
    fn a_signed_link_reads_only_frames_of_its_key() {
        let hb = MavMessage::HEARTBEAT(Default::default());
        let ours = LinkSigner::new([1; 32], 0, false, 0);
        let theirs = LinkSigner::new([2; 32], 0, false, 0);
        let rx = LinkSigner::new([1; 32], 0, false, 0);
        let mut datagram = ours.sign(&encode(191, 191, 0, &hb)).unwrap();
        datagram.extend(encode(191, 191, 1, &hb));
        datagram.extend(theirs.sign(&encode(191, 191, 2, &hb)).unwrap());
        datagram.extend(ours.sign(&encode(191, 191, 3, &hb)).unwrap());
        let (frames, refused) = decode_all_signed(&datagram, &rx);
        let seqs: Vec<u8> = frames.iter().map(|(h, _)| h.sequence).collect();
        assert_eq!(seqs, [0, 3]);
        assert_eq!(refused, [Refusal::Unsigned, Refusal::BadSignature]);
        // Unsigned reading takes all four (the signature is skipped).
        assert_eq!(decode_all(&datagram).len(), 4);
    }
}

//! MAVLink helpers: integer <-> enum conversions the generated dialect does
//! not expose without `num-traits`, mission items to and from the wire, and
//! MAVLink 2 framing on byte buffers.

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, COMMAND_INT_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMessage,
    MavMissionType,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkReader, MavlinkVersion, MessageData};
use shared_types::MissionItem;

pub use mavlink::dialects::common;

/// `MavCmd` from its number, `None` if the dialect does not know it.
/// (Parses a tiny COMMAND_ACK payload: the dialect's own decoder decides.)
pub fn cmd_from_u16(c: u16) -> Option<MavCmd> {
    let mut p = [0u8; 10];
    p[..2].copy_from_slice(&c.to_le_bytes());
    COMMAND_ACK_DATA::deser(MavlinkVersion::V2, &p)
        .ok()
        .map(|d| d.command)
}

/// `MavFrame` from its number, `None` if unknown.
pub fn frame_from_u8(f: u8) -> Option<MavFrame> {
    let mut p = [0u8; 35];
    p[28..30].copy_from_slice(&16u16.to_le_bytes());
    p[32] = f;
    COMMAND_INT_DATA::deser(MavlinkVersion::V2, &p)
        .ok()
        .map(|d| d.frame)
}

/// Frames whose x/y are latitude/longitude (degE7 on the wire).
pub fn is_global_frame(frame: u8) -> bool {
    matches!(frame, 0 | 3 | 5 | 6 | 10 | 11)
}

/// Frames whose x/y are metres (metres * 1e4 on the wire).
pub fn is_local_frame(frame: u8) -> bool {
    matches!(frame, 1 | 4 | 7 | 8 | 9 | 12 | 20 | 21)
}

/// Scale of MISSION_ITEM_INT x/y in `frame`, as the MAVLink mission protocol
/// defines it and PX4 reads it (the bridge's `protocol::convert` agrees):
/// degrees * 1e7 in global frames, metres * 1e4 in local ones, the plain
/// value otherwise (MAV_FRAME_MISSION).
fn xy_scale(frame: u8) -> f64 {
    if is_global_frame(frame) {
        1e7
    } else if is_local_frame(frame) {
        1e4
    } else {
        1.0
    }
}

/// An x/y value on the wire: NaN ("unset") is MAVLink's INT32_MAX marker;
/// values beyond the range saturate just below the marker, so they never
/// read back as NaN.
pub fn xy_to_wire(value: f64, frame: u8) -> i32 {
    if value.is_nan() {
        return i32::MAX;
    }
    let scaled = (value * xy_scale(frame)).round();
    scaled.clamp(f64::from(i32::MIN), f64::from(i32::MAX - 1)) as i32
}

/// An x/y value from the wire: INT32_MAX is NaN, not 214.7 degrees.
pub fn xy_from_wire(value: i32, frame: u8) -> f64 {
    if value == i32::MAX {
        f64::NAN
    } else {
        f64::from(value) / xy_scale(frame)
    }
}

/// A MISSION_ITEM_INT in the form the vehicle stores it.
pub fn item_from_int(d: &MISSION_ITEM_INT_DATA) -> MissionItem {
    let frame = d.frame as u8;
    MissionItem {
        seq: d.seq,
        current: d.current != 0,
        frame,
        command: d.command as u16,
        params: [
            f64::from(d.param1),
            f64::from(d.param2),
            f64::from(d.param3),
            f64::from(d.param4),
            xy_from_wire(d.x, frame),
            xy_from_wire(d.y, frame),
            f64::from(d.z),
        ],
        autocontinue: d.autocontinue != 0,
    }
}

/// The MISSION_ITEM_INT for a stored item (unknown command or frame: `None`).
pub fn item_to_int(it: &MissionItem, target: (u8, u8)) -> Option<MISSION_ITEM_INT_DATA> {
    Some(MISSION_ITEM_INT_DATA {
        param1: it.params[0] as f32,
        param2: it.params[1] as f32,
        param3: it.params[2] as f32,
        param4: it.params[3] as f32,
        x: xy_to_wire(it.params[4], it.frame),
        y: xy_to_wire(it.params[5], it.frame),
        z: it.params[6] as f32,
        seq: it.seq,
        command: cmd_from_u16(it.command)?,
        target_system: target.0,
        target_component: target.1,
        frame: frame_from_u8(it.frame)?,
        current: it.current as u8,
        autocontinue: it.autocontinue as u8,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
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

/// One MAVLink 2 frame.
pub fn encode(sysid: u8, compid: u8, sequence: u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence,
    };
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

/// A station's BATTERY_STATUS frame with `battery_function` = id + 1, which
/// the dialect's enum cannot hold for slot 4 and up: the byte is patched in
/// the payload and the CRC recomputed.
pub fn encode_station_battery(sysid: u8, compid: u8, sequence: u8, msg: &MavMessage) -> Vec<u8> {
    let mut bytes = encode(sysid, compid, sequence, msg);
    let MavMessage::BATTERY_STATUS(d) = msg else {
        return bytes;
    };
    // battery_function sits at payload offset 33 (after the 4+4+2+20+2+1 bytes
    // of the fields sorted by size); the station keeps charge_state non-zero so
    // MAVLink 2 truncation never cuts the payload before it.
    let len = bytes[1] as usize;
    if len > 33 {
        bytes[10 + 33] = d.id.wrapping_add(1);
        let crc = mavlink::calculate_crc(
            &bytes[1..10 + len],
            <common::BATTERY_STATUS_DATA as MessageData>::EXTRA_CRC,
        );
        bytes[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    }
    bytes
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
        // Out of range saturates below the NaN marker.
        let far = item(1, 16, [0.0, 0.0, 0.0, 0.0, 1e9, -1e9, 0.0]);
        let w = item_to_int(&far, (1, 1)).unwrap();
        assert_eq!((w.x, w.y), (i32::MAX - 1, i32::MIN));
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
}

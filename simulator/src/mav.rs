//! MAVLink helpers: integer <-> enum conversions the generated dialect does
//! not expose without `num-traits`, and MAVLink 2 framing on byte buffers.

use mavlink::dialects::common::{COMMAND_ACK_DATA, COMMAND_INT_DATA, MavCmd, MavFrame, MavMessage};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkReader, MavlinkVersion, MessageData};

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

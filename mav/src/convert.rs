//! `shared_types::MissionItem` <-> MISSION_ITEM_INT (and the legacy float
//! MISSION_ITEM on the way in).
//!
//! Encoding of x/y (params 5 and 6), as the MAVLink mission protocol defines
//! it and PX4 reads it:
//! - global frames: degrees * 1e7 (rounded to the nearest integer, so
//!   positions are quantised to 1e-7 deg, about 1 cm);
//! - local frames (NED, ENU, FRD, FLU, offsets, body): metres * 1e4;
//! - other frames (MAV_FRAME_MISSION): the plain value, rounded to an integer.
//!
//! NaN ("unset") survives the trip: params 1-4 and 7 are floats on the wire;
//! a NaN x/y is sent as `i32::MAX`, MAVLink's "unset" marker for integer
//! coordinates, and read back as NaN. Float params go through `f32`.

// The legacy MISSION_ITEM / MISSION_REQUEST are deprecated in the dialect
// but still part of PX4's protocol on a fresh link.
#![allow(deprecated)]

use mavlink::MavlinkVersion;
use mavlink::MessageData;
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionType,
};
use shared_types::MissionItem;

/// Why a mission item cannot be put on the wire.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// The frame number is not a MAV_FRAME of the common dialect.
    #[error("item {seq}: unknown MAV_FRAME {frame}")]
    UnknownFrame { seq: u16, frame: u8 },
    /// The command number is not a MAV_CMD of the common dialect.
    #[error("item {seq}: unknown MAV_CMD {command}")]
    UnknownCommand { seq: u16, command: u16 },
    /// Param 5 or 6 does not fit the wire's i32 after scaling (a latitude of
    /// 300 deg, say): refused rather than silently clamped.
    #[error("item {seq}: param{param} = {value} does not fit MISSION_ITEM_INT")]
    OutOfRange { seq: u16, param: u8, value: f64 },
}

/// Offset of `frame` in the MISSION_ITEM_INT payload (wire order: 4 f32
/// params, x, y, z, seq, command, target system and component, frame).
const MISSION_ITEM_INT_FRAME_OFFSET: usize = 34;

/// MAV_FRAME from its number. Decoded by the dialect's own parser, so the
/// accepted set is exactly the crate's generated enum.
pub fn frame_from_u8(frame: u8) -> Option<MavFrame> {
    let mut buf = [0u8; MISSION_ITEM_INT_DATA::ENCODED_LEN];
    MISSION_ITEM_INT_DATA::default().ser(MavlinkVersion::V2, &mut buf);
    buf[MISSION_ITEM_INT_FRAME_OFFSET] = frame;
    MISSION_ITEM_INT_DATA::deser(MavlinkVersion::V2, &buf)
        .ok()
        .map(|d| d.frame)
}

/// MAV_CMD from its number (COMMAND_ACK starts with the u16 command; the
/// rest of the payload is zero-filled, as MAVLink 2 truncation allows).
pub fn command_from_u16(command: u16) -> Option<MavCmd> {
    COMMAND_ACK_DATA::deser(MavlinkVersion::V2, &command.to_le_bytes())
        .ok()
        .map(|d| d.command)
}

/// Frames whose x/y are latitude/longitude.
pub fn is_global_frame(frame: u8) -> bool {
    matches!(frame, 0 | 3 | 5 | 6 | 10 | 11)
}

/// Frames whose x/y are metres.
pub fn is_local_frame(frame: u8) -> bool {
    matches!(frame, 1 | 4 | 7 | 8 | 9 | 12 | 20 | 21)
}

fn xy_scale(frame: u8) -> f64 {
    if is_global_frame(frame) {
        1e7
    } else if is_local_frame(frame) {
        1e4
    } else {
        1.0
    }
}

fn encode_xy(seq: u16, param: u8, value: f64, scale: f64) -> Result<i32, ConvertError> {
    if value.is_nan() {
        return Ok(i32::MAX);
    }
    let scaled = (value * scale).round();
    // i32::MAX itself is the NaN marker, so the largest real value is one less.
    if scaled >= f64::from(i32::MIN) && scaled < f64::from(i32::MAX) {
        Ok(scaled as i32)
    } else {
        Err(ConvertError::OutOfRange { seq, param, value })
    }
}

fn decode_xy(value: i32, scale: f64) -> f64 {
    if value == i32::MAX {
        f64::NAN
    } else {
        f64::from(value) / scale
    }
}

/// The frame an item is stored under, up to the float/INT twins PX4 does
/// not keep apart: an item uploaded in GLOBAL_RELATIVE_ALT (3) comes back
/// in GLOBAL_RELATIVE_ALT_INT (6), likewise GLOBAL 0 / GLOBAL_INT 5 and
/// GLOBAL_TERRAIN_ALT 10 / _INT 11.
pub fn canonical_frame(frame: u8) -> u8 {
    match frame {
        5 => 0,
        6 => 3,
        11 => 10,
        f => f,
    }
}

/// Whether two items are the same item on board: seq, command and
/// autocontinue equal, frames equal up to [`canonical_frame`], params as
/// MISSION_ITEM_INT carries them (x/y at the frame's wire scale, the others
/// through f32), NaN equal to NaN. `current` is ignored: it is the
/// vehicle's progress, not the mission.
///
/// ```
/// use droneport_mav::convert::same_item_on_board;
/// use shared_types::MissionItem;
/// let up = MissionItem {
///     seq: 1, current: false, frame: 3, command: 16,
///     params: [0.0, 0.0, 0.0, f64::NAN, 49.72182651, 13.36, 30.0], autocontinue: true,
/// };
/// let mut down = up;
/// down.frame = 6;
/// down.params[4] = 49.7218265;
/// assert!(same_item_on_board(&up, &down));
/// down.params[6] = 31.0;
/// assert!(!same_item_on_board(&up, &down));
/// ```
pub fn same_item_on_board(a: &MissionItem, b: &MissionItem) -> bool {
    if a.seq != b.seq
        || a.command != b.command
        || a.autocontinue != b.autocontinue
        || canonical_frame(a.frame) != canonical_frame(b.frame)
    {
        return false;
    }
    let scale = xy_scale(canonical_frame(a.frame));
    a.params
        .iter()
        .zip(&b.params)
        .enumerate()
        .all(|(i, (&p, &q))| {
            if p.is_nan() || q.is_nan() {
                return p.is_nan() && q.is_nan();
            }
            if i == 4 || i == 5 {
                (p * scale).round() == (q * scale).round()
            } else {
                p as f32 == q as f32
            }
        })
}

/// Two missions, item for item [`same_item_on_board`]: how the bridge tells
/// whether a downloaded mission is the one it knows (change detection,
/// the mission check after a swap).
pub fn same_mission_on_board(a: &[MissionItem], b: &[MissionItem]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same_item_on_board(x, y))
}

/// The MISSION_ITEM_INT for `item`, addressed to `target_system` /
/// `target_component`, mission type MISSION.
pub fn to_mission_item_int(
    item: &MissionItem,
    target_system: u8,
    target_component: u8,
) -> Result<MISSION_ITEM_INT_DATA, ConvertError> {
    let seq = item.seq;
    let frame = frame_from_u8(item.frame).ok_or(ConvertError::UnknownFrame {
        seq,
        frame: item.frame,
    })?;
    let command = command_from_u16(item.command).ok_or(ConvertError::UnknownCommand {
        seq,
        command: item.command,
    })?;
    let scale = xy_scale(item.frame);
    let p = &item.params;
    Ok(MISSION_ITEM_INT_DATA {
        param1: p[0] as f32,
        param2: p[1] as f32,
        param3: p[2] as f32,
        param4: p[3] as f32,
        x: encode_xy(seq, 5, p[4], scale)?,
        y: encode_xy(seq, 6, p[5], scale)?,
        z: p[6] as f32,
        seq,
        command,
        target_system,
        target_component,
        frame,
        current: u8::from(item.current),
        autocontinue: u8::from(item.autocontinue),
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

/// The `MissionItem` a MISSION_ITEM_INT describes.
pub fn from_mission_item_int(d: &MISSION_ITEM_INT_DATA) -> MissionItem {
    let frame = d.frame as u8;
    let scale = xy_scale(frame);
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
            decode_xy(d.x, scale),
            decode_xy(d.y, scale),
            f64::from(d.z),
        ],
        autocontinue: d.autocontinue != 0,
    }
}

/// The `MissionItem` a legacy float MISSION_ITEM describes (x/y in degrees
/// or metres as floats; some vehicles still answer with it).
pub fn from_mission_item(d: &MISSION_ITEM_DATA) -> MissionItem {
    MissionItem {
        seq: d.seq,
        current: d.current != 0,
        frame: d.frame as u8,
        command: d.command as u16,
        params: [
            f64::from(d.param1),
            f64::from(d.param2),
            f64::from(d.param3),
            f64::from(d.param4),
            f64::from(d.x),
            f64::from(d.y),
            f64::from(d.z),
        ],
        autocontinue: d.autocontinue != 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{item, quantised, same_item};

    #[test]
    fn enums_from_numbers() {
        assert_eq!(frame_from_u8(0), Some(MavFrame::MAV_FRAME_GLOBAL));
        assert_eq!(frame_from_u8(2), Some(MavFrame::MAV_FRAME_MISSION));
        assert_eq!(
            frame_from_u8(6),
            Some(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        );
        assert_eq!(frame_from_u8(21), Some(MavFrame::MAV_FRAME_LOCAL_FLU));
        assert_eq!(frame_from_u8(22), None);
        assert_eq!(frame_from_u8(255), None);
        assert_eq!(command_from_u16(16), Some(MavCmd::MAV_CMD_NAV_WAYPOINT));
        assert_eq!(command_from_u16(530), Some(MavCmd::MAV_CMD_SET_CAMERA_MODE));
        assert_eq!(
            command_from_u16(206),
            Some(MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_DIST)
        );
        assert_eq!(command_from_u16(0), None);
        assert_eq!(command_from_u16(65000), None);
    }

    #[test]
    fn global_item_is_deg_e7_and_keeps_nan() {
        let it = item(
            1,
            6,
            16,
            [0.0, 0.0, 0.0, f64::NAN, 49.7218265, 13.3645348, 50.0],
        );
        let w = to_mission_item_int(&it, 1, 1).unwrap();
        assert_eq!(w.x, 497_218_265);
        assert_eq!(w.y, 133_645_348);
        assert_eq!(w.frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT);
        assert_eq!(w.mission_type, MavMissionType::MAV_MISSION_TYPE_MISSION);
        assert!(w.param4.is_nan());
        let back = from_mission_item_int(&w);
        assert!(same_item(&back, &quantised(&it)), "{back:?}");
        assert!((back.lat() - 49.7218265).abs() < 1e-9);
    }

    #[test]
    fn mission_frame_is_plain_and_nan_xy_survives() {
        let it = item(
            0,
            2,
            530,
            [0.0, 2.0, f64::NAN, f64::NAN, 0.0, 0.0, f64::NAN],
        );
        let w = to_mission_item_int(&it, 1, 1).unwrap();
        assert_eq!((w.x, w.y), (0, 0));
        let nan_xy = item(3, 2, 20, [f64::NAN; 7]);
        let w = to_mission_item_int(&nan_xy, 1, 1).unwrap();
        assert_eq!((w.x, w.y), (i32::MAX, i32::MAX));
        let back = from_mission_item_int(&w);
        assert!(back.params.iter().all(|p| p.is_nan()));
        let plain = item(4, 2, 206, [25.0, 0.0, 1.0, 0.0, 7.0, -3.0, 0.0]);
        let w = to_mission_item_int(&plain, 1, 1).unwrap();
        assert_eq!((w.x, w.y), (7, -3));
        assert!(same_item(&from_mission_item_int(&w), &plain));
    }

    #[test]
    fn local_frame_is_metres_e4() {
        let it = item(0, 1, 16, [0.0, 0.0, 0.0, 0.0, 12.3456, -7.5, -10.0]);
        let w = to_mission_item_int(&it, 1, 1).unwrap();
        assert_eq!((w.x, w.y), (123_456, -75_000));
        assert!(same_item(&from_mission_item_int(&w), &it));
    }

    #[test]
    fn errors_name_item_and_value() {
        let bad_frame = item(7, 99, 16, [0.0; 7]);
        assert_eq!(
            to_mission_item_int(&bad_frame, 1, 1),
            Err(ConvertError::UnknownFrame { seq: 7, frame: 99 })
        );
        let bad_cmd = item(8, 2, 9999, [0.0; 7]);
        assert_eq!(
            to_mission_item_int(&bad_cmd, 1, 1),
            Err(ConvertError::UnknownCommand {
                seq: 8,
                command: 9999
            })
        );
        let far = item(9, 0, 16, [0.0, 0.0, 0.0, 0.0, 300.0, 0.0, 0.0]);
        assert!(matches!(
            to_mission_item_int(&far, 1, 1),
            Err(ConvertError::OutOfRange {
                seq: 9,
                param: 5,
                ..
            })
        ));
        let msg = to_mission_item_int(&bad_cmd, 1, 1).unwrap_err().to_string();
        assert!(msg.contains("9999"), "{msg}");
    }

    #[test]
    fn legacy_item_reads_float_xy() {
        let d = MISSION_ITEM_DATA {
            seq: 2,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            x: 49.5,
            y: 13.25,
            z: 50.0,
            autocontinue: 1,
            ..Default::default()
        };
        let it = from_mission_item(&d);
        assert_eq!((it.seq, it.frame, it.command), (2, 3, 16));
        assert_eq!((it.lat(), it.lon(), it.alt()), (49.5, 13.25, 50.0));
        assert!(it.autocontinue);
    }

    #[test]
    fn missions_compare_across_frame_twins() {
        let wp = |frame, lat: f64| item(1, frame, 16, [0.0, 0.0, 0.0, f64::NAN, lat, 13.36, 30.0]);
        let dl = |frame| item(0, frame, 206, [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        for (up, down) in [(3u8, 6u8), (0, 5), (10, 11)] {
            let a = vec![dl(2), wp(up, 49.72182651)];
            // PX4's download: INT frame, degE7 position.
            let b = vec![dl(2), wp(down, 49.7218265)];
            assert!(same_mission_on_board(&a, &b), "{up} vs {down}");
            assert!(same_mission_on_board(&b, &a), "{down} vs {up}");
        }
        let a = vec![dl(2), wp(3, 49.72)];
        // Really different: another altitude reference, position, param, length.
        assert!(!same_mission_on_board(&a, &[dl(2), wp(0, 49.72)]));
        assert!(!same_mission_on_board(&a, &[dl(2), wp(5, 49.72)]));
        assert!(!same_mission_on_board(&a, &[dl(2), wp(6, 49.7201)]));
        let mut other = a.clone();
        other[0].params[0] = 30.0;
        assert!(!same_mission_on_board(&a, &other));
        assert!(!same_mission_on_board(&a, &a[..1]));
        let mut nan = a.clone();
        nan[1].params[3] = 0.0;
        assert!(!same_mission_on_board(&a, &nan), "NaN is not 0");
        let mut cur = a.clone();
        cur[1].current = true;
        assert!(same_mission_on_board(&a, &cur), "current is progress");
        assert_eq!(canonical_frame(2), 2);
    }
}

//! The Droneport station's battery report: one BATTERY_STATUS per slot,
//! from system id 201 and up, with `battery_function` = slot + 1 and
//! `battery_remaining` = the pack's charge in %. The dialect's
//! `MavBatteryFunction` has no value past 4, so the byte is written and read
//! in the payload itself (CRC recomputed), never through the enum.

use mavlink::MessageData;
use mavlink::dialects::common::{BATTERY_STATUS_DATA, MavMessage};

/// MAVLink message id of BATTERY_STATUS.
pub const BATTERY_STATUS_ID: u32 = 147;
/// Payload offset of `battery_function` in BATTERY_STATUS (after the
/// 4+4+2+20+2+1 bytes of the fields sorted by size).
pub const BATTERY_FUNCTION_OFFSET: usize = 33;
/// Full BATTERY_STATUS payload with the MAVLink 2 extensions.
const BATTERY_STATUS_LEN: usize = 54;
/// MAVLink 2 header length before the payload.
const HEADER_LEN: usize = 10;

/// A station's BATTERY_STATUS frame for slot `d.id` with `battery_function`
/// = slot + 1. The station keeps `charge_state` non-zero, so MAVLink 2
/// truncation never cuts the payload before the patched byte.
///
/// ```
/// use droneport_mav::station::{BatteryReport, encode_station_battery};
/// use mavlink::dialects::common::{BATTERY_STATUS_DATA, MavBatteryChargeState};
/// let d = BATTERY_STATUS_DATA { id: 6, battery_remaining: 80,
///     charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK, ..Default::default() };
/// let bytes = encode_station_battery(201, 1, 0, &d);
/// let r = BatteryReport::from_payload(&bytes[10..10 + bytes[1] as usize]);
/// assert_eq!((r.id, r.function_raw, r.remaining_pct), (6, 7, 80));
/// ```
pub fn encode_station_battery(
    sysid: u8,
    compid: u8,
    sequence: u8,
    d: &BATTERY_STATUS_DATA,
) -> Vec<u8> {
    encode_battery_function(sysid, compid, sequence, d, d.id.wrapping_add(1))
}

/// A BATTERY_STATUS frame whose `battery_function` byte is `function`,
/// whatever the dialect's enum allows (tests write stations that get it
/// wrong, too).
pub fn encode_battery_function(
    sysid: u8,
    compid: u8,
    sequence: u8,
    d: &BATTERY_STATUS_DATA,
    function: u8,
) -> Vec<u8> {
    let mut bytes = crate::encode(
        sysid,
        compid,
        sequence,
        &MavMessage::BATTERY_STATUS(d.clone()),
    );
    let len = usize::from(bytes[1]);
    if len > BATTERY_FUNCTION_OFFSET {
        bytes[HEADER_LEN + BATTERY_FUNCTION_OFFSET] = function;
        let crc = mavlink::calculate_crc(
            &bytes[1..HEADER_LEN + len],
            <BATTERY_STATUS_DATA as MessageData>::EXTRA_CRC,
        );
        bytes[HEADER_LEN + len..HEADER_LEN + len + 2].copy_from_slice(&crc.to_le_bytes());
    }
    bytes
}

/// A BATTERY_STATUS read from the payload bytes themselves, so that a
/// station's `battery_function` = slot + 1 survives even where the
/// dialect's enum has no such value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatteryReport {
    /// Battery id.
    pub id: u8,
    /// `battery_function` as on the wire (a station writes slot + 1).
    pub function_raw: u8,
    /// Remaining charge, %; -1 unknown.
    pub remaining_pct: i8,
    /// Cell voltages, mV; `u16::MAX` unused.
    pub voltages_mv: [u16; 10],
}

impl BatteryReport {
    /// Parses a BATTERY_STATUS payload (MAVLink 2 may have cut trailing
    /// zero bytes; they are restored).
    pub fn from_payload(payload: &[u8]) -> Self {
        let mut p = [0u8; BATTERY_STATUS_LEN];
        let n = payload.len().min(BATTERY_STATUS_LEN);
        p[..n].copy_from_slice(&payload[..n]);
        let mut voltages_mv = [0u16; 10];
        for (i, v) in voltages_mv.iter_mut().enumerate() {
            *v = u16::from_le_bytes([p[10 + 2 * i], p[11 + 2 * i]]);
        }
        BatteryReport {
            id: p[32],
            function_raw: p[BATTERY_FUNCTION_OFFSET],
            remaining_pct: p[35] as i8,
            voltages_mv,
        }
    }

    /// Battery voltage in volts: the sum of the cells reported (PX4 puts
    /// the total into the first cell when it does not know the cells), NaN
    /// when none is.
    pub fn voltage_v(&self) -> f32 {
        let cells: Vec<u16> = self
            .voltages_mv
            .iter()
            .copied()
            .filter(|&v| v != u16::MAX)
            .collect();
        if cells.is_empty() {
            f32::NAN
        } else {
            cells.iter().map(|&v| f32::from(v)).sum::<f32>() / 1000.0
        }
    }
}

//! MAVLink wire facts the bridge and the simulator share, so that both ends
//! of every test speak exactly one encoding:
//!
//! - [`convert`]: `MissionItem` <-> MISSION_ITEM_INT / MISSION_ITEM (degE7,
//!   the local 1e4 scale, the `INT32_MAX` "unset" marker), MAV_CMD and
//!   MAV_FRAME numbers to the dialect's enums;
//! - [`dialects`]: CRC_EXTRA of other dialects' messages, to count them apart
//!   from corrupt bytes;
//! - [`px4`]: PX4's custom main and sub modes;
//! - [`station`]: the Droneport station's BATTERY_STATUS per slot, whose
//!   `battery_function` = slot + 1 the dialect's enum cannot hold;
//! - [`signing`]: MAVLink 2 signing of one link (refusal reasons, MAVLink 1,
//!   a timestamp floor that survives restarts);
//! - [`encode`]: one MAVLink 2 frame.

pub mod convert;
pub mod dialects;
pub mod px4;
pub mod signing;
pub mod station;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader};

/// One MAVLink 2 frame (unsigned) from `sysid`/`compid`.
///
/// ```
/// use mavlink::dialects::common::MavMessage;
/// let bytes = droneport_mav::encode(1, 1, 0, &MavMessage::HEARTBEAT(Default::default()));
/// assert_eq!(bytes[0], 0xFD); // MAVLink 2 magic
/// assert_eq!(bytes[5], 1); // system id
/// ```
pub fn encode(sysid: u8, compid: u8, sequence: u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: compid,
        sequence,
    };
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

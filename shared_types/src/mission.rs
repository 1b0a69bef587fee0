//! One mission item, in the shape MAVLink's MISSION_ITEM(_INT) and the QGC
//! WPL 110 text format share: seven float params, where params 5..7 are
//! latitude, longitude and altitude for positional items.

use serde::{Deserialize, Serialize};

/// A MAVLink mission item. Coordinates are kept as `f64` degrees so that
/// text files round-trip without the degE7 quantisation of MISSION_ITEM_INT.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MissionItem {
    /// Position in the mission as the vehicle numbers it (MAVLink `seq`).
    pub seq: u16,
    /// Whether the file marked this item as the current one.
    pub current: bool,
    /// MAV_FRAME of the item.
    pub frame: u8,
    /// MAV_CMD of the item.
    pub command: u16,
    /// param1..param7; param5 = latitude, param6 = longitude, param7 = altitude
    /// for positional items. NaN means "unset, keep the current value".
    pub params: [f64; 7],
    /// MAVLink `autocontinue`.
    pub autocontinue: bool,
}

impl MissionItem {
    /// Latitude in degrees (param5).
    pub fn lat(&self) -> f64 {
        self.params[4]
    }
    /// Longitude in degrees (param6).
    pub fn lon(&self) -> f64 {
        self.params[5]
    }
    /// Altitude in metres (param7), in the item's frame.
    pub fn alt(&self) -> f64 {
        self.params[6]
    }

    /// The same item, NaN params equal to NaN. Not `==`: unset params are
    /// NaN, and NaN != NaN would make every copy of a mission (a
    /// re-download, a file written and read back) differ from itself.
    ///
    /// ```
    /// use shared_types::MissionItem;
    /// let wp = MissionItem {
    ///     seq: 1, current: false, frame: 3, command: 16,
    ///     params: [0.0, 0.0, 0.0, f64::NAN, 49.72, 13.36, 30.0], autocontinue: true,
    /// };
    /// assert!(wp != wp && wp.same_as(&wp));
    /// ```
    pub fn same_as(&self, other: &MissionItem) -> bool {
        self.seq == other.seq
            && self.current == other.current
            && self.frame == other.frame
            && self.command == other.command
            && self.autocontinue == other.autocontinue
            && self
                .params
                .iter()
                .zip(&other.params)
                .all(|(p, q)| p == q || (p.is_nan() && q.is_nan()))
    }
}

/// Two missions, item for item [`MissionItem::same_as`].
pub fn same_mission(a: &[MissionItem], b: &[MissionItem]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.same_as(y))
}

/// MAV_CMD values the planner and bridge care about.
pub struct MavCmd;

impl MavCmd {
    pub const NAV_WAYPOINT: u16 = 16;
    pub const NAV_LOITER_UNLIM: u16 = 17;
    pub const NAV_LOITER_TURNS: u16 = 18;
    pub const NAV_LOITER_TIME: u16 = 19;
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const NAV_LOITER_TO_ALT: u16 = 31;
    pub const NAV_SPLINE_WAYPOINT: u16 = 82;
    pub const NAV_VTOL_TAKEOFF: u16 = 84;
    pub const NAV_VTOL_LAND: u16 = 85;
    pub const DO_SET_CAM_TRIGG_DIST: u16 = 206;

    /// Positional navigation commands: the ones that can be route points
    /// (FORMAT.md, "Route of a UAV").
    pub const ROUTE: [u16; 10] = [16, 17, 18, 19, 21, 22, 31, 82, 84, 85];
}

/// MAV_FRAME values the route rule distinguishes.
pub struct MavFrame;

impl MavFrame {
    /// Altitude above mean sea level.
    pub const GLOBAL: u8 = 0;
    /// Non-positional items (DO_*, RTL).
    pub const MISSION: u8 = 2;
    pub const GLOBAL_RELATIVE_ALT: u8 = 3;
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;
    pub const GLOBAL_TERRAIN_ALT: u8 = 10;
    pub const GLOBAL_TERRAIN_ALT_INT: u8 = 11;

    /// Global frames whose items can be route points.
    pub const ROUTE: [u8; 6] = [0, 3, 5, 6, 10, 11];
    /// Frames whose altitude is above mean sea level.
    pub const AMSL: [u8; 2] = [0, 5];
}

//! The vehicle-state payload: one sample per vehicle per publish, all
//! vehicles on one service, told apart by `sysid`.

use iceoryx2::prelude::ZeroCopySend;

use super::Versioned;

/// MAVLink `MAV_LANDED_STATE`, as `VehicleState::landed_state` carries it.
pub struct LandedState;

impl LandedState {
    pub const UNDEFINED: u8 = 0;
    pub const ON_GROUND: u8 = 1;
    pub const IN_AIR: u8 = 2;
    pub const TAKEOFF: u8 = 3;
    pub const LANDING: u8 = 4;
}

/// Latest known state of one vehicle, as the bridge sees it.
///
/// Fields are ordered by alignment so that `#[repr(C)]` inserts no hidden
/// padding: the layout below is the contract (a Python ctypes struct or a C
/// struct with the same fields in the same order matches it byte for byte).
/// `schema_version` is first in every payload so that any reader can check
/// it before trusting the rest.
///
/// The type name carries the schema version: a process built against
/// another layout fails to open the service with `IncompatibleTypes`
/// instead of misreading samples.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("droneport::VehicleState::v1")]
#[repr(C)]
pub struct VehicleState {
    /// Always [`VehicleState::SCHEMA_VERSION`] when written by a current publisher.
    pub schema_version: u16,
    /// MAVLink system id of the vehicle.
    pub sysid: u8,
    /// 1 when armed (MAV_MODE_FLAG_SAFETY_ARMED set), else 0.
    pub armed: u8,
    /// MAV_LANDED_STATE ([`LandedState`]), 0 when the vehicle does not report it.
    pub landed_state: u8,
    /// HEARTBEAT `base_mode` flags.
    pub base_mode: u8,
    /// 1 while heartbeats arrive within the bridge's timeout, else 0.
    pub link_ok: u8,
    /// Explicit padding, always 0.
    pub _pad0: u8,
    /// Publisher's monotonic clock when this sample was assembled, in µs.
    /// Only differences between samples of one publisher are meaningful.
    pub stamp_us: u64,
    /// WGS84 latitude, degrees; NaN when unknown.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees; NaN when unknown.
    pub lon_deg: f64,
    /// Altitude above mean sea level, metres; NaN when unknown.
    pub alt_amsl_m: f64,
    /// Altitude above the home position, metres; NaN when unknown.
    pub rel_alt_m: f64,
    /// Position in the deployment's local east-north-up frame (the
    /// scenario origin), metres: `[east, north, up]`.
    pub local_enu_m: [f64; 3],
    /// Bumps on every material change of this vehicle's state (not on a
    /// mere re-send). Drawn from the bridge's one counter shared by all
    /// vehicles and stations, so a plan can name the snapshot it used.
    pub state_version: u64,
    /// Velocity in north-east-down, m/s.
    pub vel_ned_mps: [f32; 3],
    /// State of charge, 0..1; NaN when unknown.
    pub soc: f32,
    /// Battery voltage, volts; NaN when unknown.
    pub battery_v: f32,
    /// HEARTBEAT `custom_mode` (PX4: main mode in bits 16..24, sub mode in 24..32).
    pub custom_mode: u32,
    /// MISSION_ACK / MISSION_CURRENT `opaque_id` of the mission on board, 0 when unknown.
    pub mission_opaque_id: u32,
    /// Bridge's own counter of mission changes of this vehicle; matches
    /// `MissionMsg::mission_version` of the mission it describes.
    pub mission_version: u32,
    /// Time since the vehicle's last HEARTBEAT, milliseconds.
    pub heartbeat_age_ms: u32,
    /// MISSION_CURRENT `seq`: the item the vehicle is flying to.
    pub mission_seq: u16,
    /// Number of items of the mission on board.
    pub mission_count: u16,
}

impl VehicleState {
    /// Byte size of the layout; changes only with a schema version bump.
    pub const SIZE: usize = 120;

    /// A state that says "nothing known yet" about `sysid`: NaN where a
    /// number is unknown, so a reader cannot mistake it for a real fix.
    pub fn unknown(sysid: u8) -> Self {
        Self {
            schema_version: Self::SCHEMA_VERSION,
            sysid,
            armed: 0,
            landed_state: LandedState::UNDEFINED,
            base_mode: 0,
            link_ok: 0,
            _pad0: 0,
            stamp_us: 0,
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            alt_amsl_m: f64::NAN,
            rel_alt_m: f64::NAN,
            local_enu_m: [f64::NAN; 3],
            state_version: 0,
            vel_ned_mps: [f32::NAN; 3],
            soc: f32::NAN,
            battery_v: f32::NAN,
            custom_mode: 0,
            mission_opaque_id: 0,
            mission_version: 0,
            heartbeat_age_ms: u32::MAX,
            mission_seq: 0,
            mission_count: 0,
        }
    }

    /// `soc` as an `Option`, since NaN means "unknown".
    pub fn soc(&self) -> Option<f32> {
        (!self.soc.is_nan()).then_some(self.soc)
    }

    pub fn is_armed(&self) -> bool {
        self.armed != 0
    }

    pub fn is_link_ok(&self) -> bool {
        self.link_ok != 0
    }
}

impl Versioned for VehicleState {
    const SCHEMA_VERSION: u16 = 1;
    const NAME: &'static str = "VehicleState";
    fn schema_version(&self) -> u16 {
        self.schema_version
    }
}

// The layout is the contract: any change here must bump SCHEMA_VERSION and
// the `::vN` of the type name.
const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<VehicleState>() == VehicleState::SIZE);
    assert!(align_of::<VehicleState>() == 8);
    assert!(offset_of!(VehicleState, schema_version) == 0);
    assert!(offset_of!(VehicleState, sysid) == 2);
    assert!(offset_of!(VehicleState, armed) == 3);
    assert!(offset_of!(VehicleState, landed_state) == 4);
    assert!(offset_of!(VehicleState, base_mode) == 5);
    assert!(offset_of!(VehicleState, link_ok) == 6);
    assert!(offset_of!(VehicleState, _pad0) == 7);
    assert!(offset_of!(VehicleState, stamp_us) == 8);
    assert!(offset_of!(VehicleState, lat_deg) == 16);
    assert!(offset_of!(VehicleState, lon_deg) == 24);
    assert!(offset_of!(VehicleState, alt_amsl_m) == 32);
    assert!(offset_of!(VehicleState, rel_alt_m) == 40);
    assert!(offset_of!(VehicleState, local_enu_m) == 48);
    assert!(offset_of!(VehicleState, state_version) == 72);
    assert!(offset_of!(VehicleState, vel_ned_mps) == 80);
    assert!(offset_of!(VehicleState, soc) == 92);
    assert!(offset_of!(VehicleState, battery_v) == 96);
    assert!(offset_of!(VehicleState, custom_mode) == 100);
    assert!(offset_of!(VehicleState, mission_opaque_id) == 104);
    assert!(offset_of!(VehicleState, mission_version) == 108);
    assert!(offset_of!(VehicleState, heartbeat_age_ms) == 112);
    assert!(offset_of!(VehicleState, mission_seq) == 116);
    assert!(offset_of!(VehicleState, mission_count) == 118);
};

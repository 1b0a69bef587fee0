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
#[type_name("droneport::VehicleState::v2")]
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
    /// HOME_POSITION latitude, degrees; NaN until the vehicle reports it.
    /// PX4 moves home at every arming (after a swap: the station's pad),
    /// so RTL is planned to where the vehicle will really go.
    pub home_lat_deg: f64,
    /// HOME_POSITION longitude, degrees; NaN when unknown.
    pub home_lon_deg: f64,
    /// HOME_POSITION altitude above mean sea level, metres; NaN when unknown.
    pub home_alt_amsl_m: f64,
    /// PX4 parameters as read from the vehicle (PARAM_VALUE), NaN until
    /// read: the planner flies its model with the vehicle's own numbers.
    /// MPC_XY_CRUISE: horizontal mission speed, m/s.
    pub mpc_xy_cruise: f32,
    /// MPC_TKO_SPEED: take-off climb rate, m/s.
    pub mpc_tko_speed: f32,
    /// MPC_Z_V_AUTO_UP: climb rate in auto modes, m/s.
    pub mpc_z_v_auto_up: f32,
    /// MPC_Z_V_AUTO_DN: descent rate in auto modes, m/s.
    pub mpc_z_v_auto_dn: f32,
    /// MPC_LAND_SPEED: final landing descent rate, m/s.
    pub mpc_land_speed: f32,
    /// RTL_RETURN_ALT: RTL return altitude above home, metres.
    pub rtl_return_alt: f32,
    /// BAT_CRIT_THR: critical battery threshold, fraction 0..1 (PX4's
    /// failsafe acts here, whatever the plan).
    pub bat_crit_thr: f32,
    /// BAT_EMERGEN_THR: emergency battery threshold, fraction 0..1.
    pub bat_emergen_thr: f32,
}

/// The PX4 parameters [`VehicleState`] carries, by their PX4 name.
pub const VEHICLE_PARAMS: [&str; 8] = [
    "MPC_XY_CRUISE",
    "MPC_TKO_SPEED",
    "MPC_Z_V_AUTO_UP",
    "MPC_Z_V_AUTO_DN",
    "MPC_LAND_SPEED",
    "RTL_RETURN_ALT",
    "BAT_CRIT_THR",
    "BAT_EMERGEN_THR",
];

impl VehicleState {
    /// Byte size of the layout; changes only with a schema version bump.
    pub const SIZE: usize = 176;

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
            home_lat_deg: f64::NAN,
            home_lon_deg: f64::NAN,
            home_alt_amsl_m: f64::NAN,
            mpc_xy_cruise: f32::NAN,
            mpc_tko_speed: f32::NAN,
            mpc_z_v_auto_up: f32::NAN,
            mpc_z_v_auto_dn: f32::NAN,
            mpc_land_speed: f32::NAN,
            rtl_return_alt: f32::NAN,
            bat_crit_thr: f32::NAN,
            bat_emergen_thr: f32::NAN,
        }
    }

    /// HOME_POSITION `[lat_deg, lon_deg, alt_amsl_m]`, when all three are known.
    pub fn home(&self) -> Option<[f64; 3]> {
        let h = [self.home_lat_deg, self.home_lon_deg, self.home_alt_amsl_m];
        h.iter().all(|x| x.is_finite()).then_some(h)
    }

    /// The field of the PX4 parameter `name` (one of [`VEHICLE_PARAMS`]).
    pub fn param_mut(&mut self, name: &str) -> Option<&mut f32> {
        Some(match name {
            "MPC_XY_CRUISE" => &mut self.mpc_xy_cruise,
            "MPC_TKO_SPEED" => &mut self.mpc_tko_speed,
            "MPC_Z_V_AUTO_UP" => &mut self.mpc_z_v_auto_up,
            "MPC_Z_V_AUTO_DN" => &mut self.mpc_z_v_auto_dn,
            "MPC_LAND_SPEED" => &mut self.mpc_land_speed,
            "RTL_RETURN_ALT" => &mut self.rtl_return_alt,
            "BAT_CRIT_THR" => &mut self.bat_crit_thr,
            "BAT_EMERGEN_THR" => &mut self.bat_emergen_thr,
            _ => return None,
        })
    }

    /// A parameter's value as read from the vehicle; `None` while unknown.
    pub fn param(&self, name: &str) -> Option<f32> {
        let mut me = *self;
        me.param_mut(name).map(|v| *v).filter(|v| v.is_finite())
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
    const SCHEMA_VERSION: u16 = 2;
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
    assert!(offset_of!(VehicleState, home_lat_deg) == 120);
    assert!(offset_of!(VehicleState, home_lon_deg) == 128);
    assert!(offset_of!(VehicleState, home_alt_amsl_m) == 136);
    assert!(offset_of!(VehicleState, mpc_xy_cruise) == 144);
    assert!(offset_of!(VehicleState, mpc_tko_speed) == 148);
    assert!(offset_of!(VehicleState, mpc_z_v_auto_up) == 152);
    assert!(offset_of!(VehicleState, mpc_z_v_auto_dn) == 156);
    assert!(offset_of!(VehicleState, mpc_land_speed) == 160);
    assert!(offset_of!(VehicleState, rtl_return_alt) == 164);
    assert!(offset_of!(VehicleState, bat_crit_thr) == 168);
    assert!(offset_of!(VehicleState, bat_emergen_thr) == 172);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_param_has_a_field_and_starts_unknown() {
        let mut v = VehicleState::unknown(1);
        assert_eq!(v.home(), None);
        for (i, name) in VEHICLE_PARAMS.iter().enumerate() {
            assert_eq!(v.param(name), None, "{name}");
            *v.param_mut(name).unwrap() = i as f32 + 0.5;
        }
        for (i, name) in VEHICLE_PARAMS.iter().enumerate() {
            assert_eq!(v.param(name), Some(i as f32 + 0.5), "{name}");
        }
        assert_eq!(v.mpc_xy_cruise, 0.5);
        assert_eq!(v.bat_emergen_thr, 7.5);
        assert!(v.param_mut("NAV_DLL_ACT").is_none());
        v.home_lat_deg = 49.7;
        v.home_lon_deg = 13.3;
        assert_eq!(v.home(), None, "altitude still unknown");
        v.home_alt_amsl_m = 350.0;
        assert_eq!(v.home(), Some([49.7, 13.3, 350.0]));
    }
}

//! A PX4-like multicopter, sans IO: [`Vehicle::handle`] answers MAVLink
//! messages, [`Vehicle::step`] flies, drains the battery and emits telemetry.
//! Everything runs on simulated seconds ([`SimTime`]) so the shell can
//! accelerate time consistently.
//!
//! Behaviour follows `../shared/notes/px4-mavlink.md`. Choices where PX4 has
//! parameters (documented so the bridge can rely on them):
//! - motion follows the planner's model ([`flight`]): the scenario UAV's
//!   speed, vertical rates, holds, DO_CHANGE_SPEED and RTL, flown as PX4
//!   flies them with its parameters ([`Px4Params`]: speed profile, take-off,
//!   AUTO climb and descent rates, landing profile), settable per vehicle;
//! - home is where the vehicle last armed (PX4 resets it at every arming);
//! - terrain is flat at the altitude the vehicle started on, station pads
//!   at their own altitude ([`flight::Terrain`]);
//! - data-link loss (no HEARTBEAT of type MAV_TYPE_GCS for
//!   [`VehicleConfig::dll_timeout_s`]) while flying triggers Return, as SITL
//!   with `NAV_DLL_ACT = 2`; arming is refused while no such heartbeat is
//!   fresh (PX4's "no connection to the GCS" preflight check; PX4 counts
//!   only GCS heartbeats, an ONBOARD_CONTROLLER's does not);
//! - the battery drains with armed time (PX4's `battery_simulator`), and
//!   BATTERY_STATUS / SYS_STATUS report whole percent at 0.5 Hz;
//! - the current item survives a disarm (PX4 2026); a finished mission
//!   restarts from its first item;
//! - camera commands sent as commands get no COMMAND_ACK at all;
//! - battery failsafe: warning at 15 %, Return at 7 %, Land at 5 %
//!   (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR: settable, [`Px4Params`]);
//! - auto-disarm 2 s after touchdown (`COM_DISARM_LAND`) and 10 s after arming
//!   without taking off (`COM_DISARM_PRFLT`);
//! - MISSION_ITEM_REACHED is sent for every item, DO_* items included (they
//!   complete the moment they become current).

// PX4 falls back to the deprecated MISSION_REQUEST for uploaders that refuse
// MISSION_REQUEST_INT, and tools still send MISSION_ITEM and
// MISSION_SET_CURRENT: the simulator must speak them.
#![allow(deprecated)]

mod flight;
mod landing;
pub use landing::LandingProfile;

pub use flight::{
    Cornering, FlightParams, PX4_DEFAULT_RATES, Terrain, change_speed, hold_s,
    max_speed_from_distance, max_speed_in_waypoint,
};

use std::collections::VecDeque;

use crate::mav::{
    cmd_from_u16, command_int_deg, frame_from_u8, is_global_frame as is_global, item_from_int,
    item_to_int,
};
use droneport_model::geo::EnuFrame;
use droneport_model::{Point, Speeds};
use flight::Leg;
use mavlink::Message;
use mavlink::dialects::common::*;
use shared_types::{MavCmd as Cmd, MissionItem};

/// Simulated seconds since the simulation started.
pub type SimTime = f64;

/// Flight mode (the AUTO sub modes the bridge uses).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// AUTO.LOITER ("Hold"): hover, or fly to a DO_REPOSITION target.
    Hold,
    Mission,
    Rtl,
    Land,
}

impl Mode {
    /// HEARTBEAT `custom_mode`, PX4's numbers (`droneport_mav::px4`).
    pub fn custom_mode(self) -> u32 {
        use droneport_mav::px4::AutoMode;
        match self {
            Mode::Hold => AutoMode::Loiter,
            Mode::Mission => AutoMode::Mission,
            Mode::Rtl => AutoMode::Rtl,
            Mode::Land => AutoMode::Land,
        }
        .custom_mode()
    }
}

/// EXTENDED_SYS_STATE landed state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Landed {
    OnGround = 1,
    InAir = 2,
    Takeoff = 3,
    Landing = 4,
}

/// Tunables; the defaults are PX4's.
#[derive(Debug, Clone)]
pub struct VehicleConfig {
    /// Data-link-loss timeout (`COM_DL_LOSS_T`).
    pub dll_timeout_s: f64,
    /// Refuse to arm without a fresh GCS heartbeat.
    pub require_gcs: bool,
    pub battery_failsafe: bool,
    /// Mission protocol: re-request an item after this long.
    pub item_timeout_s: f64,
    /// Mission protocol: give up after this many re-requests.
    pub max_retries: u32,
    /// Mission protocol: give up after this long without progress.
    pub protocol_timeout_s: f64,
    /// Auto-disarm after touchdown.
    pub disarm_land_s: f64,
    /// Auto-disarm when armed on the ground without taking off.
    pub disarm_preflight_s: f64,
    /// Start-up: silent (and deaf) until this sim time, as PX4 booting
    /// (about 1.5 s on SITL; 0 in the core so tests start at once).
    pub boot_heartbeat_s: f64,
    /// Start-up: position, battery and home only from this sim time, and no
    /// arming before it (about 3 s on SITL).
    pub boot_position_s: f64,
}

impl VehicleConfig {
    /// PX4 SITL's start-up timing (`../shared/notes/px4-mavlink.md`),
    /// after any power-on delay already set (`--join-at`).
    pub fn with_px4_boot(mut self) -> Self {
        self.boot_heartbeat_s += 1.5;
        self.boot_position_s += 3.0;
        self
    }
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            dll_timeout_s: 10.0,
            require_gcs: true,
            battery_failsafe: true,
            item_timeout_s: 0.25,
            max_retries: 5,
            protocol_timeout_s: 1.5,
            disarm_land_s: 2.0,
            disarm_preflight_s: 10.0,
            boot_heartbeat_s: 0.0,
            boot_position_s: 0.0,
        }
    }
}

/// A mission upload in progress (the vehicle pulls items).
#[derive(Debug, Clone)]
struct Upload {
    peer: (u8, u8),
    count: u16,
    items: Vec<MissionItem>,
    last_request: SimTime,
    last_progress: SimTime,
    retries: u32,
}

/// One simulated PX4 vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub sysid: u8,
    pub compid: u8,
    pub config: VehicleConfig,
    frame: EnuFrame,
    /// Altitude of the frame origin (AMSL altitudes are relative to it).
    origin_alt: f64,
    pub pos: Point,
    pub vel: Point,
    /// Where RTL returns to: the position at the last arming (before the
    /// first, the scenario's home).
    pub home: Point,
    /// The vehicle's own speeds and RTL altitude: its scenario UAV's, then
    /// as its parameters are set.
    pub params: FlightParams,
    /// Speeds in force (DO_CHANGE_SPEED changes them).
    pub speeds: Speeds,
    pub terrain: Terrain,
    pub max_flight_time_s: f64,
    /// The battery drains this many times faster than `max_flight_time_s`
    /// says (fault injection, `--drain-factor`; 1: as configured).
    pub drain_factor: f64,
    /// Its PX4 parameters ([`Px4Params`]): reported, settable (PARAM_SET,
    /// [`Vehicle::set_param`]) and flown.
    pub px4_params: params::Px4Params,
    /// State of charge 0..=1.
    pub soc: f64,
    pub armed: bool,
    pub mode: Mode,
    pub landed: Landed,
    mission: Vec<MissionItem>,
    mission_id: u32,
    current: u16,
    /// Whether the current item's motion has been planned into `legs`.
    item_started: bool,
    mission_done: bool,
    /// What is left of the current motion: the mission item's in Mission
    /// mode, the reposition's in Hold, the descent's in Land, RTL's in Rtl.
    legs: VecDeque<Leg>,
    /// Horizontal speed now (m/s): PX4's speed profile starts from it.
    hspeed: f64,
    upload: Option<Upload>,
    /// Which request an upload pulls items with: MISSION_REQUEST_INT from
    /// seq 0 (PX4 2026); the legacy MISSION_REQUEST after an uploader
    /// answered the INT request with MISSION_ACK UNSUPPORTED.
    link_uses_int: bool,
    last_gcs_heartbeat: Option<SimTime>,
    dll_triggered: bool,
    bat_level: u8,
    /// Next BATTERY_STATUS / SYS_STATUS (0.5 Hz, as PX4 on the API link).
    next_battery: SimTime,
    touchdown_at: Option<SimTime>,
    armed_at: SimTime,
    heading_cdeg: u16,
    next_hb: SimTime,
    next_pos: SimTime,
    next_slow: SimTime,
    last_sent_current: Option<u16>,
}

fn deg_e7(d: f64) -> i32 {
    (d * 1e7).round() as i32
}

/// FNV-1a over the items: PX4's opaque id is a CRC of the mission; equal
/// missions get equal ids, and 0 means "no mission".
fn mission_hash(items: &[MissionItem]) -> u32 {
    if items.is_empty() {
        return 0;
    }
    let mut h: u32 = 0x811c_9dc5;
    let mut eat = |b: &[u8]| {
        for x in b {
            h ^= *x as u32;
            h = h.wrapping_mul(0x0100_0193);
        }
    };
    for it in items {
        eat(&it.command.to_le_bytes());
        eat(&[it.frame, it.autocontinue as u8]);
        for p in it.params {
            eat(&p.to_bits().to_le_bytes());
        }
    }
    h.max(1)
}

/// The frame PX4 reports a stored item in on download: the INT variant of
/// a global frame (an item uploaded in GLOBAL_RELATIVE_ALT, 3, comes back
/// in GLOBAL_RELATIVE_ALT_INT, 6), others as uploaded.
fn int_frame(f: MavFrame) -> MavFrame {
    match f {
        MavFrame::MAV_FRAME_GLOBAL => MavFrame::MAV_FRAME_GLOBAL_INT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT => MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        other => other,
    }
}

/// Camera commands PX4 takes only as mission items: sent as commands they
/// get no COMMAND_ACK at all (`../shared/notes/px4-mavlink.md`), so a peer
/// that waits for one must time out, as against PX4.
fn is_camera_command(c: MavCmd) -> bool {
    matches!(
        c,
        MavCmd::MAV_CMD_SET_CAMERA_MODE
            | MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_DIST
            | MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL
            | MavCmd::MAV_CMD_IMAGE_START_CAPTURE
            | MavCmd::MAV_CMD_IMAGE_STOP_CAPTURE
            | MavCmd::MAV_CMD_VIDEO_START_CAPTURE
            | MavCmd::MAV_CMD_VIDEO_STOP_CAPTURE
    )
}

/// A command's fields, whether it came as COMMAND_LONG or COMMAND_INT.
struct Command {
    command: MavCmd,
    p: [f32; 4],
    /// Latitude and longitude in degrees (NaN: keep current), altitude.
    lat: f64,
    lon: f64,
    alt: f64,
}

impl Vehicle {
    /// A disarmed vehicle on the ground at `pos` (local ENU point of
    /// `frame`), which is its home until set otherwise; the ground is flat
    /// at `pos`'s altitude.
    pub fn new(
        sysid: u8,
        frame: EnuFrame,
        origin_alt: f64,
        pos: Point,
        params: FlightParams,
        max_flight_time_s: f64,
        soc: f64,
    ) -> Self {
        Vehicle {
            sysid,
            compid: 1,
            config: VehicleConfig::default(),
            frame,
            origin_alt,
            pos,
            vel: Point::zeros(),
            home: pos,
            params,
            speeds: params.own_speeds(),
            terrain: Terrain {
                flat_z: pos.z,
                ..Terrain::default()
            },
            max_flight_time_s,
            drain_factor: 1.0,
            px4_params: params::Px4Params::of(&params),
            soc,
            armed: false,
            mode: Mode::Hold,
            landed: Landed::OnGround,
            mission: Vec::new(),
            mission_id: 0,
            current: 0,
            item_started: false,
            mission_done: false,
            legs: VecDeque::new(),
            hspeed: 0.0,
            upload: None,
            link_uses_int: true,
            last_gcs_heartbeat: None,
            dll_triggered: false,
            bat_level: 0,
            next_battery: 0.0,
            touchdown_at: None,
            armed_at: 0.0,
            heading_cdeg: 0,
            next_hb: 0.0,
            next_pos: 0.0,
            next_slow: 0.0,
            last_sent_current: None,
        }
    }

    /// Stores a mission as if it had been uploaded (scenario start-up).
    pub fn set_mission(&mut self, items: Vec<MissionItem>) {
        self.mission = items
            .into_iter()
            .enumerate()
            .map(|(i, mut it)| {
                it.seq = i as u16;
                it
            })
            .collect();
        self.mission_id = mission_hash(&self.mission);
        self.set_current(0);
        // A new mission starts at the vehicle's own speeds.
        self.speeds = self.params.own_speeds();
    }

    pub fn mission(&self) -> &[MissionItem] {
        &self.mission
    }

    pub fn mission_id(&self) -> u32 {
        self.mission_id
    }

    /// Whether the mission was flown to its end (and not started again).
    pub fn mission_done(&self) -> bool {
        self.mission_done
    }

    /// The current mission item.
    pub fn current(&self) -> u16 {
        self.current
    }

    /// Geodetic position `[lat_deg, lon_deg, alt_m above the origin]`.
    pub fn geodetic(&self) -> [f64; 3] {
        self.frame.to_geodetic(&self.pos)
    }

    fn on_ground(&self) -> bool {
        self.landed == Landed::OnGround
    }

    /// A battery swap: the new pack's charge. With `power_cycle` the flight
    /// controller reboots: the mission is kept, the current item reset, the
    /// mode back to Hold (as a real Droneport swap may do).
    pub fn swap_battery(&mut self, soc: f64, power_cycle: bool) {
        self.soc = soc;
        self.bat_level = 0;
        if power_cycle {
            self.armed = false;
            self.mode = Mode::Hold;
            self.legs.clear();
            self.set_current(0);
            // A reboot forgets DO_CHANGE_SPEED.
            self.speeds = self.params.own_speeds();
            self.upload = None;
            self.link_uses_int = true;
        }
    }

    // ---------------------------------------------------------------- handle

    /// Reacts to one message from `from` = (sysid, compid); returns replies.
    pub fn handle(&mut self, msg: &MavMessage, from: (u8, u8), now: SimTime) -> Vec<MavMessage> {
        if from.0 == self.sysid || now < self.config.boot_heartbeat_s {
            return Vec::new();
        }
        if let Some(t) = msg.target_system_id()
            && t != 0
            && t != self.sysid
        {
            return Vec::new();
        }
        let mut out = Vec::new();
        let was_armed = self.armed;
        match msg {
            MavMessage::PARAM_REQUEST_READ(_)
            | MavMessage::PARAM_REQUEST_LIST(_)
            | MavMessage::PARAM_SET(_) => self.on_param_msg(msg, &mut out),
            // PX4 counts a ground station only from GCS heartbeats.
            MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_GCS => {
                self.last_gcs_heartbeat = Some(now);
                self.dll_triggered = false;
            }
            MavMessage::COMMAND_LONG(c) if is_camera_command(c.command) => {
                tracing::debug!(sysid = self.sysid, command = ?c.command, "camera command: no ack");
            }
            MavMessage::COMMAND_INT(c) if is_camera_command(c.command) => {
                tracing::debug!(sysid = self.sysid, command = ?c.command, "camera command: no ack");
            }
            MavMessage::COMMAND_LONG(c) => {
                let cmd = Command {
                    command: c.command,
                    p: [c.param1, c.param2, c.param3, c.param4],
                    lat: c.param5 as f64,
                    lon: c.param6 as f64,
                    alt: c.param7 as f64,
                };
                let r = self.command(&cmd, now, &mut out);
                out.push(self.ack(c.command, r, from));
            }
            MavMessage::COMMAND_INT(c) => {
                let cmd = Command {
                    command: c.command,
                    p: [c.param1, c.param2, c.param3, c.param4],
                    lat: command_int_deg(c.x),
                    lon: command_int_deg(c.y),
                    alt: c.z as f64,
                };
                let r = self.command(&cmd, now, &mut out);
                out.push(self.ack(c.command, r, from));
            }
            MavMessage::MISSION_COUNT(c) => self.on_count(c, from, now, &mut out),
            MavMessage::MISSION_ITEM_INT(d)
                if d.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION =>
            {
                self.link_uses_int = true;
                self.on_item(item_from_int(d), from, now, &mut out);
            }
            MavMessage::MISSION_ITEM(d)
                if d.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION =>
            {
                let it = MissionItem {
                    seq: d.seq,
                    current: d.current != 0,
                    frame: d.frame as u8,
                    command: d.command as u16,
                    params: [
                        d.param1 as f64,
                        d.param2 as f64,
                        d.param3 as f64,
                        d.param4 as f64,
                        d.x as f64,
                        d.y as f64,
                        d.z as f64,
                    ],
                    autocontinue: d.autocontinue != 0,
                };
                self.on_item(it, from, now, &mut out);
            }
            MavMessage::MISSION_REQUEST_LIST(d) => {
                let count = if d.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION {
                    self.mission.len() as u16
                } else {
                    0
                };
                out.push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count,
                    target_system: from.0,
                    target_component: from.1,
                    mission_type: d.mission_type,
                    opaque_id: if count > 0 { self.mission_id } else { 0 },
                }));
            }
            MavMessage::MISSION_REQUEST_INT(d) => {
                self.serve_item(d.seq, d.mission_type, from, &mut out)
            }
            MavMessage::MISSION_REQUEST(d) => {
                self.serve_item(d.seq, d.mission_type, from, &mut out)
            }
            MavMessage::MISSION_ACK(a) => self.on_ack(a, from, now, &mut out),
            MavMessage::MISSION_CLEAR_ALL(d) => {
                if d.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION
                    || d.mission_type == MavMissionType::MAV_MISSION_TYPE_ALL
                {
                    self.set_mission(Vec::new());
                }
                out.push(self.mission_ack(
                    MavMissionResult::MAV_MISSION_ACCEPTED,
                    from,
                    d.mission_type,
                ));
                out.push(self.mission_current_msg());
            }
            MavMessage::MISSION_SET_CURRENT(d) => {
                if (d.seq as usize) < self.mission.len() {
                    self.set_current(d.seq);
                }
                out.push(self.mission_current_msg());
            }
            _ => {}
        }
        if self.armed && !was_armed {
            self.on_armed(now, &mut out);
        }
        if out
            .iter()
            .any(|m| matches!(m, MavMessage::MISSION_CURRENT(_)))
        {
            self.last_sent_current = Some(self.current);
        }
        out
    }

    fn ack(&self, command: MavCmd, result: MavResult, to: (u8, u8)) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: to.0,
            target_component: to.1,
        })
    }

    fn gcs_ok(&self, now: SimTime) -> bool {
        !self.config.require_gcs
            || self
                .last_gcs_heartbeat
                .is_some_and(|t| now - t <= self.config.dll_timeout_s)
    }

    fn arm(&mut self, now: SimTime) -> Result<(), MavResult> {
        if self.armed {
            return Ok(());
        }
        if now < self.config.boot_position_s {
            return Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        }
        if !self.gcs_ok(now) {
            tracing::info!(sysid = self.sysid, "arming denied: no GCS heartbeat");
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        if self.battery_level() >= 2 {
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        self.armed = true;
        self.armed_at = now;
        self.touchdown_at = None;
        self.dll_triggered = false;
        // PX4 sets home at every arming: after a swap, RTL returns to the
        // station's pad.
        self.home = self.pos;
        tracing::info!(sysid = self.sysid, "armed");
        Ok(())
    }

    fn disarm(&mut self, out: &mut Vec<MavMessage>) {
        if !self.armed {
            return;
        }
        self.armed = false;
        self.vel = Point::zeros();
        self.legs.clear();
        self.touchdown_at = None;
        // PX4 2026 keeps the current item (and a finished mission stays
        // finished): only a restart of a finished mission goes back to 0.
        if self.mode != Mode::Mission {
            self.mode = Mode::Hold;
        }
        tracing::info!(sysid = self.sysid, "disarmed");
        out.push(self.mission_current_msg());
        self.last_sent_current = Some(self.current);
    }

    /// A finished mission started again (Mission mode, arming in it) flies
    /// from its first item, as PX4 2026 (which keeps the item otherwise).
    fn restart_if_finished(&mut self) {
        if self.mission_done {
            self.set_current(0);
        }
    }

    /// Makes `seq` the current item; in Mission mode the vehicle leaves
    /// what it was doing and flies to it (other modes keep their motion).
    fn set_current(&mut self, seq: u16) {
        self.current = seq;
        self.item_started = false;
        self.mission_done = false;
        if self.mode == Mode::Mission {
            self.legs.clear();
        }
    }

    /// Switches mode and plans its motion: Hold hovers, Land descends here,
    /// Rtl returns home (planned from where the vehicle is now), Mission
    /// (re)starts the current item.
    fn set_mode(&mut self, mode: Mode) {
        if mode != self.mode {
            tracing::info!(sysid = self.sysid, ?mode, "mode");
        }
        self.mode = mode;
        self.item_started = false;
        self.legs = match mode {
            Mode::Hold | Mode::Mission => VecDeque::new(),
            Mode::Land if self.on_ground() => VecDeque::new(),
            Mode::Land => VecDeque::from([Leg::Land]),
            Mode::Rtl => self.rtl_legs(),
        };
    }

    fn command(&mut self, c: &Command, now: SimTime, out: &mut Vec<MavMessage>) -> MavResult {
        use MavResult::*;
        match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.p[0] >= 0.5 {
                    if let Err(r) = self.arm(now) {
                        return r;
                    }
                    if self.mode == Mode::Mission {
                        self.restart_if_finished();
                        self.item_started = false;
                        self.legs.clear();
                    }
                    MAV_RESULT_ACCEPTED
                } else if self.on_ground() || c.p[1] as i32 == 21196 {
                    self.disarm(out);
                    self.landed = Landed::OnGround;
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = c.p[0] as u32 & 1 != 0;
                if !custom || c.p[1] as u32 != 4 {
                    return MAV_RESULT_UNSUPPORTED;
                }
                let mode = match c.p[2] as u32 {
                    3 => Mode::Hold,
                    4 => Mode::Mission,
                    5 => Mode::Rtl,
                    6 => Mode::Land,
                    _ => return MAV_RESULT_UNSUPPORTED,
                };
                if mode == Mode::Mission && self.mission.is_empty() {
                    return MAV_RESULT_DENIED;
                }
                if matches!(mode, Mode::Rtl | Mode::Land) && !self.armed {
                    return MAV_RESULT_DENIED;
                }
                if mode == Mode::Mission {
                    self.restart_if_finished();
                }
                self.set_mode(mode);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_MISSION_START => {
                // `first` given: from there; not given: where it stands, or
                // from the first item if the mission had finished.
                let first = if c.p[0].is_finite() {
                    c.p[0].max(0.0) as usize
                } else if self.mission_done {
                    0
                } else {
                    self.current as usize
                };
                if self.mission.is_empty() || first >= self.mission.len() {
                    return MAV_RESULT_DENIED;
                }
                if let Err(r) = self.arm(now) {
                    return r;
                }
                self.set_mode(Mode::Mission);
                self.set_current(first as u16);
                out.push(self.mission_current_msg());
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                let seq = c.p[0];
                if !seq.is_finite() || seq < 0.0 || seq as usize >= self.mission.len() {
                    return MAV_RESULT_DENIED;
                }
                self.set_current(seq as u16);
                out.push(self.mission_current_msg());
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_REPOSITION => {
                if !self.armed {
                    return MAV_RESULT_DENIED;
                }
                if c.p[1] as u32 & 1 == 0 && self.mode != Mode::Hold {
                    return MAV_RESULT_DENIED;
                }
                let g = self.geodetic();
                let lat = if c.lat.is_finite() { c.lat } else { g[0] };
                let lon = if c.lon.is_finite() { c.lon } else { g[1] };
                // PX4 takes the altitude as AMSL whatever the frame.
                let alt = if c.alt.is_finite() {
                    c.alt - self.origin_alt
                } else {
                    g[2]
                };
                let target = self.frame.to_local(lat, lon, alt);
                self.set_mode(Mode::Hold);
                // One straight leg at the speeds in force (param1, a ground
                // speed, is not used: the bridge sends -1, "keep").
                self.legs.push_back(flight::to(target));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                if !self.armed || self.on_ground() {
                    return MAV_RESULT_DENIED;
                }
                self.set_mode(Mode::Land);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                if !self.armed {
                    return MAV_RESULT_DENIED;
                }
                self.set_mode(Mode::Rtl);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                match c.p[0] as u32 {
                    242 => out.push(self.home_msg(now)),
                    42 => out.push(self.mission_current_msg()),
                    0 => out.push(self.heartbeat_msg()),
                    _ => return MAV_RESULT_UNSUPPORTED,
                }
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_HOME => {
                // param1 = 1: here; otherwise lat/lon/alt (AMSL), as PX4.
                // The way to undo the home reset of an arming on a pad.
                if c.p[0] >= 0.5 {
                    self.home = self.pos;
                } else if droneport_model::geo::valid_position(c.lat, c.lon, c.alt) {
                    self.home = self.frame.to_local(c.lat, c.lon, c.alt - self.origin_alt);
                } else {
                    return MAV_RESULT_DENIED;
                }
                out.push(self.home_msg(now));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                let own = self.params.own_speeds();
                if change_speed(&mut self.speeds, own, c.p[0] as f64, c.p[1] as f64) {
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => MAV_RESULT_ACCEPTED,
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    // ------------------------------------------------------ mission protocol

    fn mission_ack(&self, r: MavMissionResult, to: (u8, u8), t: MavMissionType) -> MavMessage {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: to.0,
            target_component: to.1,
            mavtype: r,
            mission_type: t,
            opaque_id: if r == MavMissionResult::MAV_MISSION_ACCEPTED {
                self.mission_id
            } else {
                0
            },
        })
    }

    fn request(&self, seq: u16, to: (u8, u8)) -> MavMessage {
        if self.link_uses_int {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: to.0,
                target_component: to.1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            })
        } else {
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq,
                target_system: to.0,
                target_component: to.1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            })
        }
    }

    fn on_count(
        &mut self,
        c: &MISSION_COUNT_DATA,
        from: (u8, u8),
        now: SimTime,
        out: &mut Vec<MavMessage>,
    ) {
        use MavMissionResult::*;
        if c.mission_type != MavMissionType::MAV_MISSION_TYPE_MISSION {
            // No geofence or rally support: an empty one is fine.
            let r = if c.count == 0 {
                MAV_MISSION_ACCEPTED
            } else {
                MAV_MISSION_UNSUPPORTED
            };
            out.push(self.mission_ack(r, from, c.mission_type));
            return;
        }
        if c.count == 0 {
            self.set_mission(Vec::new());
            out.push(self.mission_ack(MAV_MISSION_ACCEPTED, from, c.mission_type));
            out.push(self.mission_current_msg());
            return;
        }
        self.upload = Some(Upload {
            peer: from,
            count: c.count,
            items: Vec::with_capacity(c.count as usize),
            last_request: now,
            last_progress: now,
            retries: 0,
        });
        out.push(self.request(0, from));
    }

    fn on_item(
        &mut self,
        it: MissionItem,
        from: (u8, u8),
        now: SimTime,
        out: &mut Vec<MavMessage>,
    ) {
        let Some(mut up) = self.upload.take() else {
            return;
        };
        if up.peer != from {
            self.upload = Some(up);
            return;
        }
        let expected = up.items.len() as u16;
        if it.seq != expected {
            // Out of order: ask again for the one we need.
            out.push(self.request(expected, from));
            up.last_request = now;
            self.upload = Some(up);
            return;
        }
        up.items.push(it);
        up.last_request = now;
        up.last_progress = now;
        up.retries = 0;
        if up.items.len() < up.count as usize {
            out.push(self.request(up.items.len() as u16, from));
            self.upload = Some(up);
            return;
        }
        let bad_rtl = up
            .items
            .iter()
            .any(|i| i.command == Cmd::NAV_RETURN_TO_LAUNCH && is_global(i.frame));
        let unknown = up
            .items
            .iter()
            .any(|i| cmd_from_u16(i.command).is_none() || frame_from_u8(i.frame).is_none());
        if bad_rtl || unknown {
            tracing::info!(sysid = self.sysid, "mission rejected: unsupported item");
            out.push(self.mission_ack(
                MavMissionResult::MAV_MISSION_UNSUPPORTED,
                from,
                MavMissionType::MAV_MISSION_TYPE_MISSION,
            ));
            return;
        }
        let flying_mission = self.armed && self.mode == Mode::Mission;
        let keep = self.current;
        self.set_mission(up.items);
        if flying_mission && (keep as usize) < self.mission.len() {
            self.set_current(keep);
        }
        tracing::info!(
            sysid = self.sysid,
            items = self.mission.len(),
            "mission accepted"
        );
        out.push(self.mission_ack(
            MavMissionResult::MAV_MISSION_ACCEPTED,
            from,
            MavMissionType::MAV_MISSION_TYPE_MISSION,
        ));
        out.push(self.mission_current_msg());
    }

    /// A MISSION_ACK. Outside an upload it ends a download: nothing to keep.
    /// From the peer of an upload in progress it is handled as PX4's
    /// `MavlinkMissionManager::handle_mission_ack` does in its GETLIST state:
    /// MAV_MISSION_UNSUPPORTED means the peer does not take the request
    /// message we sent (MAVSDK answers the legacy MISSION_REQUEST so), so
    /// switch between MISSION_REQUEST and MISSION_REQUEST_INT and ask again;
    /// MAV_MISSION_OPERATION_CANCELLED ends the upload (old mission kept).
    fn on_ack(
        &mut self,
        a: &MISSION_ACK_DATA,
        from: (u8, u8),
        now: SimTime,
        out: &mut Vec<MavMessage>,
    ) {
        let Some(mut up) = self.upload.take() else {
            return;
        };
        if up.peer != from || a.mission_type != MavMissionType::MAV_MISSION_TYPE_MISSION {
            self.upload = Some(up);
            return;
        }
        match a.mavtype {
            MavMissionResult::MAV_MISSION_UNSUPPORTED => {
                self.link_uses_int = !self.link_uses_int;
                up.last_request = now;
                out.push(self.request(up.items.len() as u16, from));
                self.upload = Some(up);
            }
            MavMissionResult::MAV_MISSION_OPERATION_CANCELLED => {
                tracing::info!(
                    sysid = self.sysid,
                    "mission upload cancelled by the sender; old mission kept"
                );
            }
            _ => self.upload = Some(up),
        }
    }

    fn serve_item(&self, seq: u16, t: MavMissionType, from: (u8, u8), out: &mut Vec<MavMessage>) {
        if t != MavMissionType::MAV_MISSION_TYPE_MISSION {
            return;
        }
        match self
            .mission
            .get(seq as usize)
            .and_then(|it| item_to_int(it, from))
        {
            Some(mut d) => {
                d.current = (seq == self.current) as u8;
                d.frame = int_frame(d.frame);
                out.push(MavMessage::MISSION_ITEM_INT(d));
            }
            None => {
                out.push(self.mission_ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE, from, t))
            }
        }
    }

    fn upload_timeouts(&mut self, now: SimTime, out: &mut Vec<MavMessage>) {
        let Some(mut up) = self.upload.take() else {
            return;
        };
        if now - up.last_request < self.config.item_timeout_s {
            self.upload = Some(up);
            return;
        }
        if up.retries >= self.config.max_retries
            || now - up.last_progress >= self.config.protocol_timeout_s
        {
            tracing::info!(
                sysid = self.sysid,
                "mission upload timed out; old mission kept"
            );
            out.push(self.mission_ack(
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                up.peer,
                MavMissionType::MAV_MISSION_TYPE_MISSION,
            ));
            return;
        }
        up.retries += 1;
        up.last_request = now;
        out.push(self.request(up.items.len() as u16, up.peer));
        self.upload = Some(up);
    }

    // ------------------------------------------------------------------ step

    /// Advances `dt_s` simulated seconds ending at `now`; returns telemetry and
    /// events (MISSION_ITEM_REACHED, MISSION_CURRENT, acks of timeouts).
    pub fn step(&mut self, dt_s: f64, now: SimTime) -> Vec<MavMessage> {
        let mut out = Vec::new();
        if now + 1e-9 < self.config.boot_heartbeat_s {
            // Not powered on yet (booting, or `--join-at`): nothing at all.
            return out;
        }
        self.upload_timeouts(now, &mut out);
        self.failsafes(now);
        let armed_before = self.armed;
        let start = self.pos;
        if self.armed {
            self.fly(dt_s, now, &mut out);
        }
        self.vel = if dt_s > 0.0 {
            (self.pos - start) / dt_s
        } else {
            Point::zeros()
        };
        if self.vel.xy().norm() > 0.1 {
            let h = self.vel.x.atan2(self.vel.y).to_degrees().rem_euclid(360.0);
            self.heading_cdeg = (h * 100.0).round() as u16 % 36000;
        }
        // Off the ground by more than a metre outside a take-off climb
        // (a reposition or a waypoint flown from the ground): in the air.
        if self.landed == Landed::Takeoff
            && !self.climbing_takeoff()
            && self.pos.z - self.ground_z() > 1.0
        {
            self.landed = Landed::InAir;
        }
        // SoC falls by armed time / max flight time: PX4's simulated battery
        // drains while armed, on the ground too (the planner's model counts
        // airborne time; the difference is the ground time before
        // auto-disarm). An auto-disarm ends the armed time mid-step.
        let disarmed_at = self.auto_disarm(now, &mut out);
        if armed_before {
            let armed_s = disarmed_at.map_or(dt_s, |t| (dt_s - (now - t)).clamp(0.0, dt_s));
            let drained = armed_s * self.drain_factor / self.max_flight_time_s;
            self.soc = (self.soc - drained).max(0.0);
        }
        if self.last_sent_current != Some(self.current) {
            out.push(self.mission_current_msg());
            self.last_sent_current = Some(self.current);
        }
        self.telemetry(now, &mut out);
        out
    }

    /// 0 ok, 1 low, 2 critical, 3 emergency, at the vehicle's BAT_LOW_THR,
    /// BAT_CRIT_THR and BAT_EMERGEN_THR.
    fn battery_level(&self) -> u8 {
        let [low, critical, emergency] = self.px4_params.battery_thresholds();
        if self.soc <= emergency {
            3
        } else if self.soc <= critical {
            2
        } else if self.soc <= low {
            1
        } else {
            0
        }
    }

    fn failsafes(&mut self, now: SimTime) {
        let flying = self.armed && !self.on_ground();
        if flying
            && self.config.require_gcs
            && !self.dll_triggered
            && self
                .last_gcs_heartbeat
                .is_none_or(|t| now - t > self.config.dll_timeout_s)
        {
            tracing::warn!(sysid = self.sysid, "data link lost: Return");
            self.dll_triggered = true;
            if !matches!(self.mode, Mode::Rtl | Mode::Land) {
                self.set_mode(Mode::Rtl);
            }
        }
        if !self.config.battery_failsafe || !flying {
            return;
        }
        let level = self.battery_level();
        if level > self.bat_level {
            self.bat_level = level;
            match level {
                1 => tracing::warn!(sysid = self.sysid, "battery low"),
                2 if self.mode != Mode::Land => {
                    tracing::warn!(sysid = self.sysid, "battery critical: Return");
                    self.set_mode(Mode::Rtl);
                }
                3 => {
                    tracing::warn!(sysid = self.sysid, "battery emergency: Land");
                    self.set_mode(Mode::Land);
                }
                _ => {}
            }
        }
    }

    /// Disarms on the ground after the auto-disarm delay; returns the
    /// (simulated) time the delay ran out, within the step just flown.
    fn auto_disarm(&mut self, now: SimTime, out: &mut Vec<MavMessage>) -> Option<SimTime> {
        if !self.armed || !self.on_ground() {
            return None;
        }
        let at = match self.touchdown_at {
            Some(t) => t + self.config.disarm_land_s,
            None => self.armed_at + self.config.disarm_preflight_s,
        };
        if now + 1e-9 >= at {
            self.disarm(out);
            Some(at)
        } else {
            None
        }
    }

    // ------------------------------------------------------------- telemetry

    fn telemetry(&mut self, now: SimTime, out: &mut Vec<MavMessage>) {
        if now + 1e-9 < self.config.boot_heartbeat_s {
            return;
        }
        if now + 1e-9 >= self.next_hb {
            out.push(self.heartbeat_msg());
            self.next_hb = next_tick(self.next_hb, 1.0, now);
        }
        if now + 1e-9 < self.config.boot_position_s {
            return;
        }
        if now + 1e-9 >= self.next_pos {
            out.push(self.position_msg(now));
            self.next_pos = next_tick(self.next_pos, 0.02, now);
        }
        if now + 1e-9 >= self.next_battery {
            out.push(self.battery_msg());
            out.push(self.sys_status_msg());
            self.next_battery = next_tick(self.next_battery, 2.0, now);
        }
        if now + 1e-9 >= self.next_slow {
            out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: self.landed_state(),
            }));
            out.push(self.home_msg(now));
            out.push(self.mission_current_msg());
            self.next_slow = next_tick(self.next_slow, 1.0, now);
        }
    }

    pub fn landed_state(&self) -> MavLandedState {
        match self.landed {
            Landed::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            Landed::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            Landed::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            Landed::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
        }
    }

    pub fn heartbeat_msg(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: if self.armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    fn position_msg(&self, now: SimTime) -> MavMessage {
        let g = self.geodetic();
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: (now * 1000.0) as u32,
            lat: deg_e7(g[0]),
            lon: deg_e7(g[1]),
            alt: ((self.pos.z + self.origin_alt) * 1000.0).round() as i32,
            relative_alt: ((self.pos.z - self.home.z) * 1000.0).round() as i32,
            vx: (self.vel.y * 100.0).round() as i16,
            vy: (self.vel.x * 100.0).round() as i16,
            vz: (-self.vel.z * 100.0).round() as i16,
            hdg: self.heading_cdeg,
        })
    }

    /// Remaining charge in whole percent, floored: PX4's voltage-based
    /// estimate steps down a percent at a time (a small epsilon keeps an
    /// exact 0.57 from reading 56).
    fn pct(&self) -> i8 {
        (self.soc * 100.0 + 1e-9).floor().clamp(0.0, 100.0) as i8
    }

    /// 4S LiPo: 3.5 V per cell empty to 4.2 V full, in mV.
    fn voltage_mv(&self) -> u16 {
        (4.0 * (3500.0 + 700.0 * self.soc)).round() as u16
    }

    fn current_ca(&self) -> i16 {
        if self.armed && !self.on_ground() {
            1500
        } else {
            50
        }
    }

    fn battery_msg(&self) -> MavMessage {
        let mut voltages = [u16::MAX; 10];
        voltages[0] = self.voltage_mv();
        let charge_state = match self.battery_level() {
            3 => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY,
            2 => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL,
            1 => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
            _ => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        };
        MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
            current_consumed: -1,
            energy_consumed: -1,
            temperature: i16::MAX,
            voltages,
            current_battery: self.current_ca(),
            id: 0,
            battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
            mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
            battery_remaining: self.pct(),
            time_remaining: (self.soc * self.max_flight_time_s).round() as i32,
            charge_state,
            ..Default::default()
        })
    }

    fn sys_status_msg(&self) -> MavMessage {
        let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY;
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: sensors,
            onboard_control_sensors_enabled: sensors,
            onboard_control_sensors_health: sensors,
            voltage_battery: self.voltage_mv(),
            current_battery: self.current_ca(),
            battery_remaining: self.pct(),
            ..Default::default()
        })
    }

    fn home_msg(&self, now: SimTime) -> MavMessage {
        let g = self.frame.to_geodetic(&self.home);
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: deg_e7(g[0]),
            longitude: deg_e7(g[1]),
            altitude: ((self.home.z + self.origin_alt) * 1000.0).round() as i32,
            q: [1.0, 0.0, 0.0, 0.0],
            time_usec: (now * 1e6) as u64,
            ..Default::default()
        })
    }

    pub fn mission_current_msg(&self) -> MavMessage {
        let state = if self.mission.is_empty() {
            MissionState::MISSION_STATE_NO_MISSION
        } else if self.mission_done {
            MissionState::MISSION_STATE_COMPLETE
        } else if self.armed && self.mode == Mode::Mission {
            MissionState::MISSION_STATE_ACTIVE
        } else if self.current == 0 {
            MissionState::MISSION_STATE_NOT_STARTED
        } else {
            MissionState::MISSION_STATE_PAUSED
        };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.current,
            // PX4: the item count, UINT16_MAX without a mission (0 would
            // mean "not supported").
            total: if self.mission.is_empty() {
                u16::MAX
            } else {
                self.mission.len() as u16
            },
            mission_state: state,
            mission_mode: (self.mode == Mode::Mission) as u8,
            mission_id: self.mission_id,
            fence_id: 0,
            rally_points_id: 0,
        })
    }
}

/// The next emission time of a periodic message: one period on, but never
/// in the past (a long step emits once, not a burst).
fn next_tick(prev: SimTime, period: f64, now: SimTime) -> SimTime {
    let n = prev + period;
    if n + 1e-9 < now { now + period } else { n }
}

mod param_msgs;
mod params;
pub use params::{PARAM_COUNT, PX4_AUTO_RATES, Param, Px4Params, Range};

#[cfg(test)]
mod tests;

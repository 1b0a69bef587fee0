//! What the bridge knows about one vehicle, sans IO: fed with every frame
//! from the vehicle's system id and the current time, it keeps the
//! [`VehicleState`] the bridge publishes, runs the mission download, and
//! says when the state changed materially.
//!
//! Once the autopilot's heartbeat is seen it also asks for HOME_POSITION
//! (MAV_CMD_REQUEST_MESSAGE, repeated until it comes; PX4 then sends it
//! on every change of home) and reads the PX4 parameters the planner
//! models the vehicle with ([`VEHICLE_PARAMS`], by PARAM_REQUEST_READ).
//! A vehicle that never answers keeps NaN there: the planner then uses
//! the deployment's values.
//!
//! Material changes (armed, landed state, mode, mission seq, count or
//! version, link state, a SoC step of at least 1 %, home, a parameter
//! value) take a new
//! `state_version` from the bridge-wide [`StateCounter`] the next time the
//! state is read; position updates alone do not.

use droneport_model::geo::EnuFrame;
use mavlink::dialects::common::{
    COMMAND_LONG_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavParamType,
    PARAM_VALUE_DATA,
};
use shared_types::ipc::{MissionMsg, VEHICLE_PARAMS, VehicleState};

use crate::StateCounter;
use crate::link::Frame;
use crate::plausibility::{Limits, RejectLog, Rejection, Rejections, Source, VehicleGate};
use crate::protocol::{
    DownloadedMission, Millis, MissionDownload, Outbox, ParamRead, ParamValues, Peer,
};

/// Heartbeat silence after which the link counts as lost.
pub const LINK_TIMEOUT_MS: Millis = 3000;
/// A SoC step that counts as a material change.
pub const SOC_STEP: f32 = 0.01;
/// Wait before trying a failed mission download again.
pub const DOWNLOAD_RETRY_MS: Millis = 2000;

/// Re-download period for a vehicle whose MISSION_CURRENT cannot tell a
/// mission change (its `total` is 0, "not supported").
pub const MISSION_POLL_MS: Millis = 10_000;

/// Interval of HOME_POSITION requests until one arrives (PX4 has none
/// before its first GPS fix, so this keeps asking, gently).
pub const HOME_REQUEST_MS: Millis = 2000;
/// MAVLink message id of HOME_POSITION (MAV_CMD_REQUEST_MESSAGE param1).
pub const HOME_POSITION_ID: f32 = 242.0;
/// Wait before reading again the parameters a read could not get.
pub const PARAM_REREAD_MS: Millis = 30_000;

/// (opaque id, count) of a mission, as MISSION_CURRENT reports it.
type MissionKey = (u32, u16);

/// One vehicle's state and mission.
#[derive(Debug)]
pub struct VehicleTracker {
    peer: Peer,
    local: Peer,
    frame: EnuFrame,
    origin_alt_m: f64,
    state: VehicleState,
    material: bool,
    /// SoC at the last version bump.
    versioned_soc: f32,
    last_heartbeat: Option<Millis>,
    /// HEARTBEAT `autopilot` of the autopilot (12: PX4).
    autopilot: Option<u8>,
    seen: bool,
    battery_status_seen: bool,
    home: Option<[f64; 3]>,
    last_reached: Option<u16>,
    download: Option<MissionDownload>,
    download_key: Option<MissionKey>,
    /// MISSION_CURRENT's key when the mission we hold was downloaded.
    synced_key: Option<MissionKey>,
    current_key: Option<MissionKey>,
    /// The vehicle sent a MISSION_CURRENT with `total` 0 ("not supported",
    /// MAVLink; MAVSDK's autopilot server does): its mission is polled.
    key_unsupported: bool,
    next_poll: Option<Millis>,
    retry_at: Option<Millis>,
    mission: Option<MissionMsg>,
    /// Next HOME_POSITION request while home is unknown.
    home_request_at: Millis,
    home_requests: u32,
    params: Option<ParamRead>,
    /// When to read again the parameters still unknown after a read.
    params_retry_at: Option<Millis>,
    params_warned: bool,
    /// What is believed of the vehicle's samples ([`crate::plausibility`]).
    gate: VehicleGate,
    rejected: RejectLog,
}

/// What became of one frame fed to [`VehicleTracker::receive`].
#[derive(Debug, Clone, PartialEq)]
pub enum Received {
    /// Another system's frame: not looked at.
    Ignored,
    /// Implausible: dropped, counted and logged; nothing may act on it.
    Refused(Rejection),
    /// Applied; with the mission when a download completed with a new one.
    Believed(Option<MissionMsg>),
}

impl VehicleTracker {
    /// A vehicle with system id `sysid`, positions converted to the local
    /// frame at `origin` (`[lat_deg, lon_deg, alt_amsl_m]`); `local` is the
    /// bridge's own address (downloads ignore answers meant for others).
    pub fn new(sysid: u8, origin: [f64; 3], local: Peer) -> Self {
        VehicleTracker {
            peer: Peer::autopilot(sysid),
            local,
            frame: EnuFrame::new(origin),
            origin_alt_m: origin[2],
            state: VehicleState::unknown(sysid),
            material: true,
            versioned_soc: f32::NAN,
            last_heartbeat: None,
            autopilot: None,
            seen: false,
            battery_status_seen: false,
            home: None,
            last_reached: None,
            download: None,
            download_key: None,
            synced_key: None,
            current_key: None,
            key_unsupported: false,
            next_poll: None,
            retry_at: None,
            mission: None,
            home_request_at: 0,
            home_requests: 0,
            params: None,
            params_retry_at: None,
            params_warned: false,
            gate: VehicleGate::new(Limits::around(origin)),
            rejected: RejectLog::default(),
        }
    }

    /// The same tracker checking samples against `limits` (the
    /// deployment's) instead of the defaults around its origin.
    pub fn with_limits(mut self, limits: Limits) -> Self {
        self.gate = VehicleGate::new(limits);
        self
    }

    /// Samples dropped as implausible so far.
    pub fn rejections(&self) -> &Rejections {
        self.rejected.counts()
    }

    /// Whether a parameter read is running.
    pub fn is_reading_params(&self) -> bool {
        self.params.is_some()
    }

    pub fn sysid(&self) -> u8 {
        self.peer.system_id
    }

    /// The autopilot's HEARTBEAT `autopilot` (MAV_AUTOPILOT), once heard.
    pub fn autopilot(&self) -> Option<u8> {
        self.autopilot
    }

    /// Whether any frame has arrived from the vehicle.
    pub fn is_seen(&self) -> bool {
        self.seen
    }

    /// Whether the state changed materially since it was last read.
    pub fn has_material_change(&self) -> bool {
        self.material
    }

    /// The latest mission downloaded, if any.
    pub fn mission(&self) -> Option<&MissionMsg> {
        self.mission.as_ref()
    }

    /// HOME_POSITION `[lat_deg, lon_deg, alt_amsl_m]`, once reported.
    pub fn home(&self) -> Option<[f64; 3]> {
        self.home
    }

    /// Home in the deployment's local frame (as `local_enu_m`), once
    /// reported.
    pub fn home_enu(&self) -> Option<[f64; 3]> {
        let [lat, lon, alt] = self.home?;
        let p = self.frame.to_local(lat, lon, alt - self.origin_alt_m);
        Some([p.x, p.y, p.z])
    }

    /// Seq of the last MISSION_ITEM_REACHED.
    pub fn last_reached(&self) -> Option<u16> {
        self.last_reached
    }

    /// The state as tracked now, without taking a version (for the swap
    /// executor; publish with [`Self::state`]).
    pub fn current(&self) -> &VehicleState {
        &self.state
    }

    /// Whether a mission download is running.
    pub fn is_downloading(&self) -> bool {
        self.download.is_some()
    }

    /// The state to publish at `now`; takes a new version from `counter`
    /// if it changed materially since the last call.
    pub fn state(&mut self, now: Millis, counter: &mut StateCounter) -> VehicleState {
        self.refresh_link(now);
        if self.material {
            self.state.state_version = counter.bump();
            self.versioned_soc = self.state.soc;
            self.material = false;
        }
        self.state.stamp_us = now.saturating_mul(1000);
        self.state.heartbeat_age_ms = match self.last_heartbeat {
            Some(t) => u32::try_from(now.saturating_sub(t)).unwrap_or(u32::MAX),
            None => u32::MAX,
        };
        self.state
    }

    /// Feeds one frame (any sender; frames of other systems are ignored).
    /// Returns the mission when a download completes with a new one. An
    /// implausible frame is dropped (see [`Self::receive`]).
    pub fn on_frame(&mut self, now: Millis, frame: &Frame, out: &mut Outbox) -> Option<MissionMsg> {
        match self.receive(now, frame, out) {
            Received::Believed(m) => m,
            Received::Ignored | Received::Refused(_) => None,
        }
    }

    /// Feeds one frame after its samples passed the plausibility gate
    /// ([`crate::plausibility`]); an implausible one is dropped whole,
    /// counted and logged, and changes nothing: the caller must not act
    /// on it either (the bridge core then hides it from the swap).
    pub fn receive(&mut self, now: Millis, frame: &Frame, out: &mut Outbox) -> Received {
        let Some(from) = Peer::from_header(&frame.header) else {
            return Received::Ignored;
        };
        if from.system_id != self.peer.system_id {
            return Received::Ignored;
        }
        if let Err(r) = self.screen(now, &frame.msg) {
            self.rejected.record(now, Source::Uav(self.sysid()), &r);
            return Received::Refused(r);
        }
        Received::Believed(self.on_message(now, from, &frame.msg, out))
    }

    /// The plausibility gate for the samples of `msg` the tracker would
    /// apply.
    fn screen(&mut self, now: Millis, msg: &MavMessage) -> Result<(), Rejection> {
        let s = &self.state;
        // Armed, or in the air, taking off or landing (MAV_LANDED_STATE 2..=4).
        let flying = s.armed != 0 || (2..=4).contains(&s.landed_state);
        let held = self
            .mission
            .as_ref()
            .map(|m| u16::try_from(m.items.len()).unwrap_or(u16::MAX));
        match msg {
            MavMessage::GLOBAL_POSITION_INT(d) => self.gate.position(
                now,
                f64::from(d.lat) * 1e-7,
                f64::from(d.lon) * 1e-7,
                f64::from(d.alt) * 1e-3,
                f64::from(d.relative_alt) * 1e-3,
            ),
            MavMessage::HOME_POSITION(d) => self.gate.home(
                f64::from(d.latitude) * 1e-7,
                f64::from(d.longitude) * 1e-7,
                f64::from(d.altitude) * 1e-3,
            ),
            MavMessage::BATTERY_STATUS(d) if d.id == 0 => {
                self.gate.soc(now, d.battery_remaining, flying)
            }
            MavMessage::SYS_STATUS(d) if !self.battery_status_seen => {
                self.gate.soc(now, d.battery_remaining, flying)
            }
            MavMessage::MISSION_CURRENT(d) => {
                self.gate
                    .mission_current(d.seq, d.total, d.mission_id, self.current_key, held)
            }
            MavMessage::MISSION_ITEM_REACHED(d) => {
                let count = self.current_key.map(|k| k.1).or(held);
                self.gate.reached(d.seq, count)
            }
            _ => Ok(()),
        }
    }

    fn on_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        out: &mut Outbox,
    ) -> Option<MissionMsg> {
        if !self.seen {
            self.seen = true;
            tracing::info!(sysid = self.sysid(), "vehicle seen");
        }
        match msg {
            MavMessage::HEARTBEAT(d) => {
                if d.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID {
                    // A camera, gimbal or GCS on the same system id.
                    return self.after_message(now, from, msg, out);
                }
                self.peer.component_id = from.component_id;
                self.last_heartbeat = Some(now);
                if self.autopilot != Some(d.autopilot as u8) {
                    tracing::info!(sysid = self.sysid(), autopilot = ?d.autopilot, "autopilot");
                    self.autopilot = Some(d.autopilot as u8);
                }
                let armed = u8::from(
                    d.base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                );
                let base = d.base_mode.bits();
                self.set_u8(|s| &mut s.armed, armed);
                self.set_u8(|s| &mut s.base_mode, base);
                if self.state.link_ok == 0 {
                    tracing::info!(sysid = self.sysid(), "link up");
                }
                self.set_u8(|s| &mut s.link_ok, 1);
                if self.state.custom_mode != d.custom_mode {
                    self.state.custom_mode = d.custom_mode;
                    self.material = true;
                }
            }
            MavMessage::GLOBAL_POSITION_INT(d) => {
                let lat = f64::from(d.lat) * 1e-7;
                let lon = f64::from(d.lon) * 1e-7;
                let alt = f64::from(d.alt) * 1e-3;
                self.state.lat_deg = lat;
                self.state.lon_deg = lon;
                self.state.alt_amsl_m = alt;
                self.state.rel_alt_m = f64::from(d.relative_alt) * 1e-3;
                let p = self.frame.to_local(lat, lon, alt - self.origin_alt_m);
                self.state.local_enu_m = [p.x, p.y, p.z];
                self.state.vel_ned_mps = [
                    f32::from(d.vx) * 0.01,
                    f32::from(d.vy) * 0.01,
                    f32::from(d.vz) * 0.01,
                ];
            }
            // The first battery (id 0) is the one that flies the vehicle.
            MavMessage::BATTERY_STATUS(d) if d.id == 0 => {
                self.battery_status_seen = true;
                if d.battery_remaining >= 0 {
                    self.set_soc(f32::from(d.battery_remaining) / 100.0);
                }
                let v = frame_voltage(&d.voltages);
                if !v.is_nan() {
                    self.state.battery_v = v;
                }
            }
            MavMessage::SYS_STATUS(d) if !self.battery_status_seen => {
                if d.battery_remaining >= 0 {
                    self.set_soc(f32::from(d.battery_remaining) / 100.0);
                }
                if d.voltage_battery != u16::MAX {
                    self.state.battery_v = f32::from(d.voltage_battery) / 1000.0;
                }
            }
            MavMessage::EXTENDED_SYS_STATE(d) => {
                self.set_u8(|s| &mut s.landed_state, d.landed_state as u8);
            }
            MavMessage::HOME_POSITION(d) => {
                let home = [
                    f64::from(d.latitude) * 1e-7,
                    f64::from(d.longitude) * 1e-7,
                    f64::from(d.altitude) * 1e-3,
                ];
                if self.home != Some(home) {
                    tracing::info!(
                        sysid = self.sysid(),
                        lat = home[0],
                        lon = home[1],
                        alt_amsl_m = home[2],
                        "home position"
                    );
                    self.home = Some(home);
                    self.state.home_lat_deg = home[0];
                    self.state.home_lon_deg = home[1];
                    self.state.home_alt_amsl_m = home[2];
                    self.material = true;
                }
            }
            MavMessage::PARAM_VALUE(d) => self.on_param_value(d),
            MavMessage::MISSION_ITEM_REACHED(d) => {
                if self.last_reached != Some(d.seq) {
                    tracing::debug!(sysid = self.sysid(), seq = d.seq, "mission item reached");
                }
                self.last_reached = Some(d.seq);
            }
            MavMessage::MISSION_CURRENT(d) => {
                if self.state.mission_seq != d.seq {
                    self.state.mission_seq = d.seq;
                    self.material = true;
                }
                // total: the item count, u16::MAX without a mission (PX4),
                // 0 when not supported: then it says nothing of the mission.
                if d.total == 0 {
                    if !self.key_unsupported {
                        tracing::info!(
                            sysid = self.sysid(),
                            "MISSION_CURRENT without a mission count: polling the \
                             mission every {MISSION_POLL_MS} ms"
                        );
                        self.key_unsupported = true;
                    }
                    return self.after_message(now, from, msg, out);
                }
                let key = (d.mission_id, d.total);
                if self.current_key != Some(key) {
                    tracing::debug!(
                        sysid = self.sysid(),
                        opaque_id = d.mission_id,
                        total = d.total,
                        "mission current"
                    );
                    self.current_key = Some(key);
                }
            }
            _ => {}
        }
        self.after_message(now, from, msg, out)
    }

    /// Feeds the download and starts one if needed.
    fn after_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        out: &mut Outbox,
    ) -> Option<MissionMsg> {
        let mut result = None;
        if let Some(dl) = &mut self.download {
            match dl.on_message(now, from, msg, out) {
                Some(Ok(m)) => {
                    self.download = None;
                    result = self.on_downloaded(m);
                }
                Some(Err(e)) => {
                    tracing::warn!(
                        sysid = self.sysid(),
                        "mission download failed: {e}; retrying"
                    );
                    self.download = None;
                    self.retry_at = Some(now.saturating_add(DOWNLOAD_RETRY_MS));
                }
                None => {}
            }
        }
        self.maybe_start_download(now, out);
        if let Some(r) = &mut self.params
            && let Some(done) = r.on_message(now, from, msg, out)
        {
            self.on_params_done(now, done);
        }
        self.maybe_request_home_and_params(now, out);
        result
    }

    /// A parameter the planner models the vehicle with, as PX4 sent it
    /// (answer to our read, or unsolicited after a change).
    fn on_param_value(&mut self, d: &PARAM_VALUE_DATA) {
        let Ok(name) = d.param_id.to_str() else {
            return;
        };
        if d.param_type != MavParamType::MAV_PARAM_TYPE_REAL32 || !d.param_value.is_finite() {
            return;
        }
        let sysid = self.sysid();
        let Some(field) = self.state.param_mut(name) else {
            return;
        };
        if field.to_bits() != d.param_value.to_bits() {
            *field = d.param_value;
            self.material = true;
            tracing::info!(
                sysid,
                param = name,
                value = d.param_value,
                "vehicle parameter"
            );
        }
    }

    fn unknown_params(&self) -> Vec<&'static str> {
        VEHICLE_PARAMS
            .iter()
            .copied()
            .filter(|n| self.state.param(n).is_none())
            .collect()
    }

    /// Asks for home until it comes, and reads the parameters still
    /// unknown, once the autopilot's heartbeat gave its component id.
    fn maybe_request_home_and_params(&mut self, now: Millis, out: &mut Outbox) {
        if self.last_heartbeat.is_none() {
            return;
        }
        if self.home.is_none() && now >= self.home_request_at {
            let confirmation = u8::try_from(self.home_requests).unwrap_or(u8::MAX);
            out.push(
                self.peer,
                MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                    param1: HOME_POSITION_ID,
                    command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
                    target_system: self.peer.system_id,
                    target_component: self.peer.component_id,
                    confirmation,
                    ..Default::default()
                }),
            );
            self.home_requests = self.home_requests.saturating_add(1);
            self.home_request_at = now.saturating_add(HOME_REQUEST_MS);
        }
        if self.params.is_some() || self.params_retry_at.is_some_and(|t| now < t) {
            return;
        }
        let unknown = self.unknown_params();
        if unknown.is_empty() {
            return;
        }
        tracing::debug!(sysid = self.sysid(), params = ?unknown, "reading parameters");
        self.params_retry_at = None;
        self.params = Some(ParamRead::new(self.peer, &unknown, now, out).with_local(self.local));
    }

    fn on_params_done(&mut self, now: Millis, done: ParamValues) {
        self.params = None;
        let failed: Vec<_> = done.failed().collect();
        if failed.is_empty() {
            tracing::info!(sysid = self.sysid(), "parameters read");
            return;
        }
        // Unknown ones stay NaN: the planner falls back to the deployment.
        self.params_retry_at = Some(now.saturating_add(PARAM_REREAD_MS));
        if self.params_warned {
            tracing::debug!(sysid = self.sysid(), params = ?failed, "parameters still unread");
        } else {
            self.params_warned = true;
            tracing::warn!(
                sysid = self.sysid(),
                params = ?failed,
                "parameters not read (planning with the deployment's values); \
                 trying again every {PARAM_REREAD_MS} ms"
            );
        }
    }

    /// Acts on timeouts: link loss, download retries.
    pub fn on_tick(&mut self, now: Millis, out: &mut Outbox) {
        self.refresh_link(now);
        if let Some(dl) = &mut self.download
            && let Some(Err(e)) = dl.on_tick(now, out)
        {
            tracing::warn!(
                sysid = self.sysid(),
                "mission download failed: {e}; retrying"
            );
            self.download = None;
            self.retry_at = Some(now.saturating_add(DOWNLOAD_RETRY_MS));
        }
        if let Some(r) = &mut self.params
            && let Some(done) = r.on_tick(now, out)
        {
            self.on_params_done(now, done);
        }
        if self.seen {
            self.maybe_start_download(now, out);
            self.maybe_request_home_and_params(now, out);
        }
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        let link = self
            .last_heartbeat
            .filter(|_| self.state.link_ok != 0)
            // The link drops once the silence exceeds the timeout.
            .map(|t| t + LINK_TIMEOUT_MS + 1);
        let dl = self.download.as_ref().and_then(|d| d.deadline());
        // A poll falls due only between downloads (one that runs is the poll).
        // ... and not before a failed download's retry time.
        let poll = self
            .next_poll
            .filter(|_| self.key_unsupported && self.download.is_none())
            .map(|p| self.retry_at.map_or(p, |r| p.max(r)));
        let heard = self.last_heartbeat.is_some();
        let home = (heard && self.home.is_none()).then_some(self.home_request_at);
        let params = match &self.params {
            Some(r) => r.deadline(),
            None => self
                .params_retry_at
                .filter(|_| heard && VEHICLE_PARAMS.iter().any(|n| self.state.param(n).is_none())),
        };
        [dl, self.retry_at, poll, home, params]
            .into_iter()
            .fold(link, crate::protocol::earliest)
    }

    fn refresh_link(&mut self, now: Millis) {
        let ok = self
            .last_heartbeat
            .is_some_and(|t| now.saturating_sub(t) <= LINK_TIMEOUT_MS);
        if !ok && self.state.link_ok != 0 {
            tracing::warn!(
                sysid = self.sysid(),
                "link lost: no heartbeat for {LINK_TIMEOUT_MS} ms"
            );
        }
        self.set_u8(|s| &mut s.link_ok, u8::from(ok));
    }

    fn maybe_start_download(&mut self, now: Millis, out: &mut Outbox) {
        if self.download.is_some() {
            if self.download_key.is_none() {
                // Started before the first MISSION_CURRENT: that report
                // describes the mission being downloaded.
                self.download_key = self.current_key;
            }
            if self.current_key.is_none() || self.current_key == self.download_key {
                return;
            }
            // The mission changed under a running download: start over.
            tracing::info!(
                sysid = self.sysid(),
                "mission changed during download; restarting"
            );
            self.download = None;
        }
        if self.retry_at.is_some_and(|t| now < t) {
            return;
        }
        // The wait is over, whether or not a download is still needed (a
        // retry time left in the past would keep the deadline due).
        self.retry_at = None;
        let poll = self.key_unsupported && self.next_poll.is_none_or(|t| now >= t);
        let needed = self.mission.is_none()
            || (self.current_key.is_some() && self.current_key != self.synced_key)
            || poll;
        if !needed {
            return;
        }
        if poll && self.mission.is_some() {
            tracing::debug!(sysid = self.sysid(), "polling the mission");
        } else {
            tracing::info!(sysid = self.sysid(), "downloading mission");
        }
        self.next_poll = Some(now.saturating_add(MISSION_POLL_MS));
        self.retry_at = None;
        self.download_key = self.current_key;
        self.download = Some(MissionDownload::new(self.peer, now, out).with_local(self.local));
    }

    fn on_downloaded(&mut self, m: DownloadedMission) -> Option<MissionMsg> {
        let opaque_id = m.opaque_id.unwrap_or(0);
        let count = u16::try_from(m.items.len()).unwrap_or(u16::MAX);
        // Started before any MISSION_CURRENT: the mission's own id and
        // count are what MISSION_CURRENT will report for it.
        self.synced_key = self.download_key.or(Some((opaque_id, count)));
        if let Some(old) = &self.mission
            && old.opaque_id == opaque_id
            && droneport_mav::convert::same_mission_on_board(&old.items, &m.items)
        {
            tracing::debug!(sysid = self.sysid(), "mission unchanged");
            return None;
        }
        self.state.mission_version = self.state.mission_version.wrapping_add(1);
        self.state.mission_opaque_id = opaque_id;
        self.state.mission_count = count;
        self.material = true;
        tracing::info!(
            sysid = self.sysid(),
            items = m.items.len(),
            opaque_id,
            mission_version = self.state.mission_version,
            "mission downloaded"
        );
        let msg = MissionMsg {
            sysid: self.sysid(),
            mission_version: self.state.mission_version,
            opaque_id,
            items: m.items,
        };
        self.mission = Some(msg.clone());
        Some(msg)
    }

    fn set_u8(&mut self, field: impl Fn(&mut VehicleState) -> &mut u8, v: u8) {
        let f = field(&mut self.state);
        if *f != v {
            *f = v;
            self.material = true;
        }
    }

    fn set_soc(&mut self, soc: f32) {
        self.state.soc = soc;
        if self.versioned_soc.is_nan() || (soc - self.versioned_soc).abs() >= SOC_STEP - 1e-6 {
            self.material = true;
        }
    }
}

fn frame_voltage(cells: &[u16; 10]) -> f32 {
    let valid = cells.iter().filter(|&&v| v != u16::MAX);
    let mut any = false;
    let mut sum = 0.0f32;
    for &v in valid {
        any = true;
        sum += f32::from(v);
    }
    if any { sum / 1000.0 } else { f32::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plausibility::Field;
    use crate::protocol::testing::FakeVehicle;
    use mavlink::MavHeader;
    use mavlink::dialects::common::*;

    const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 350.0];
    const ME: Peer = Peer {
        system_id: 191,
        component_id: 191,
    };

    fn frame(sysid: u8, msg: MavMessage) -> Frame {
        Frame {
            header: MavHeader {
                system_id: u32::from(sysid),
                component_id: 1,
                sequence: 0,
            },
            msg,
            battery: None,
        }
    }

    fn heartbeat(armed: bool, custom_mode: u32) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn battery(pct: i8, mv: u16) -> MavMessage {
        let mut voltages = [u16::MAX; 10];
        voltages[0] = mv;
        MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
            id: 0,
            battery_remaining: pct,
            voltages,
            ..Default::default()
        })
    }

    fn position(lat: f64, lon: f64, alt_m: f64, rel_m: f64) -> MavMessage {
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            lat: (lat * 1e7).round() as i32,
            lon: (lon * 1e7).round() as i32,
            alt: (alt_m * 1000.0) as i32,
            relative_alt: (rel_m * 1000.0) as i32,
            vx: 150,
            vy: -200,
            vz: 50,
            ..Default::default()
        })
    }

    fn mission_current(seq: u16, total: u16, id: u32) -> MavMessage {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq,
            total,
            mission_id: id,
            ..Default::default()
        })
    }

    /// Items for the fake vehicle: a takeoff and `n - 1` waypoints.
    fn fake_mission(n: u16) -> Vec<MISSION_ITEM_INT_DATA> {
        (0..n)
            .map(|seq| MISSION_ITEM_INT_DATA {
                seq,
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                command: if seq == 0 {
                    MavCmd::MAV_CMD_NAV_TAKEOFF
                } else {
                    MavCmd::MAV_CMD_NAV_WAYPOINT
                },
                autocontinue: 1,
                x: 497_206_839 + i32::from(seq) * 100,
                y: 133_680_989,
                z: 40.0,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                ..Default::default()
            })
            .collect()
    }

    /// Runs the tracker against the fake vehicle until no message is left
    /// in flight; returns the missions completed.
    fn exchange(
        t: &mut VehicleTracker,
        fake: &mut FakeVehicle,
        now: &mut Millis,
        out: &mut Outbox,
    ) -> Vec<MissionMsg> {
        let mut done = Vec::new();
        for _ in 0..1000 {
            if out.is_empty() {
                break;
            }
            let sent: Vec<_> = out.drain().collect();
            for o in sent {
                assert_eq!(o.target_system, 1);
                *now += 5;
                for reply in fake.handle(*now, &o.msg) {
                    done.extend(t.on_frame(*now, &frame(1, reply), out));
                }
            }
        }
        done
    }

    #[test]
    fn telemetry_and_material_changes() {
        let mut c = StateCounter::default();
        let mut out = Outbox::new();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let s = t.state(0, &mut c);
        assert_eq!((s.sysid, s.link_ok, s.state_version), (1, 0, 1));
        assert!(s.lat_deg.is_nan() && s.soc.is_nan());

        t.on_frame(100, &frame(1, heartbeat(false, 0x0304_0000)), &mut out);
        t.on_frame(100, &frame(1, battery(100, 16800)), &mut out);
        t.on_frame(
            100,
            &frame(1, position(ORIGIN[0], ORIGIN[1], ORIGIN[2] + 10.0, 10.0)),
            &mut out,
        );
        t.on_frame(
            100,
            &frame(
                1,
                MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    landed_state: MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    ..Default::default()
                }),
            ),
            &mut out,
        );
        // First seen: the mission download has started.
        assert!(t.is_downloading());
        assert!(matches!(
            out.as_slice()[0].msg,
            MavMessage::MISSION_REQUEST_LIST(_)
        ));
        let s = t.state(150, &mut c);
        assert_eq!(s.state_version, 2);
        assert_eq!((s.link_ok, s.armed, s.landed_state), (1, 0, 1));
        assert_eq!(s.custom_mode, 0x0304_0000);
        assert!((s.soc - 1.0).abs() < 1e-6);
        assert!((s.battery_v - 16.8).abs() < 1e-4);
        assert!((s.lat_deg - ORIGIN[0]).abs() < 1e-7);
        assert!((s.alt_amsl_m - 360.0).abs() < 1e-3 && (s.rel_alt_m - 10.0).abs() < 1e-3);
        assert!(s.local_enu_m[0].abs() < 0.05 && s.local_enu_m[1].abs() < 0.05);
        assert!((s.local_enu_m[2] - 10.0).abs() < 0.01);
        assert_eq!(s.vel_ned_mps, [1.5, -2.0, 0.5]);
        assert_eq!(s.heartbeat_age_ms, 50);

        // Moving, and a SoC drift below 1 %: same version.
        t.on_frame(
            200,
            &frame(
                1,
                position(ORIGIN[0] + 5e-5, ORIGIN[1], ORIGIN[2] + 14.0, 14.0),
            ),
            &mut out,
        );
        t.on_frame(200, &frame(1, battery(100, 16790)), &mut out);
        let s = t.state(200, &mut c);
        assert_eq!(s.state_version, 2);
        assert!(s.local_enu_m[1] > 5.0);
        // SoC down 1 %: new version.
        t.on_frame(300, &frame(1, battery(99, 16700)), &mut out);
        assert!(t.has_material_change());
        assert_eq!(t.state(300, &mut c).state_version, 3);
        // Armed, then a mode change: one version per read with a change.
        t.on_frame(400, &frame(1, heartbeat(true, 0x0304_0000)), &mut out);
        let s = t.state(400, &mut c);
        assert_eq!((s.armed, s.state_version), (1, 4));
        t.on_frame(500, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
        assert_eq!(t.state(500, &mut c).state_version, 5);
        // Another system's frames are not ours.
        t.on_frame(600, &frame(2, heartbeat(false, 0)), &mut out);
        assert!(!t.has_material_change());
        // Silence: the link drops after 3 s, and comes back.
        t.on_tick(3500, &mut out);
        assert!(!t.has_material_change());
        t.on_tick(3501, &mut out);
        assert!(t.has_material_change());
        let s = t.state(3501, &mut c);
        assert_eq!(
            (s.link_ok, s.state_version, s.heartbeat_age_ms),
            (0, 6, 3001)
        );
        t.on_frame(4000, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
        assert_eq!(t.state(4000, &mut c).link_ok, 1);
        // Mission progress is material.
        t.on_frame(4100, &frame(1, mission_current(3, 0, 0)), &mut out);
        let s = t.state(4100, &mut c);
        assert_eq!((s.mission_seq, s.state_version), (3, 8));
        assert_eq!(c.current(), 8);
    }

    /// Found by fuzzing (bridge_core): the link deadline was the last
    /// millisecond the link still counts as up, so handling it changed
    /// nothing and `poll_timeout` stayed there (a busy loop).
    #[test]
    fn every_deadline_moves_on_once_handled() {
        let mut out = Outbox::new();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        t.on_frame(0, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
        let mut last = 0;
        while let Some(d) = t.deadline().filter(|&d| d < 20_000) {
            assert!(
                d >= last,
                "deadline {d} ms before the last handled {last} ms"
            );
            t.on_tick(d, &mut out);
            out.drain().for_each(drop);
            assert_ne!(
                t.deadline(),
                Some(d),
                "deadline {d} ms still due once handled"
            );
            last = d;
        }
        assert_eq!(t.state.link_ok, 0, "the link drops after the timeout");
    }

    fn assert_not_due(t: &VehicleTracker, now: Millis) {
        if let Some(d) = t.deadline() {
            assert!(d > now, "deadline {d} ms still due after on_tick({now})");
        }
    }

    /// Found by fuzzing (bridge_core): the mission poll of a vehicle
    /// without a mission count fell due while a download still ran, and
    /// stayed due until it ended (a busy loop).
    #[test]
    fn mission_poll_is_not_due_while_a_download_runs() {
        let mut out = Outbox::new();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        t.on_frame(0, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
        t.on_frame(10, &frame(1, mission_current(0, 0, 0)), &mut out);
        assert!(t.is_downloading());
        // The process stalls past the poll time; the download retries.
        let now = MISSION_POLL_MS + 500;
        t.on_frame(now, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
        t.on_tick(now, &mut out);
        assert!(t.is_downloading());
        assert_not_due(&t, now);
    }

    /// Found by fuzzing (bridge_core): a poll that fell due before a
    /// failed download's retry time stayed due until then (a busy loop).
    #[test]
    fn mission_poll_waits_for_the_retry_time() {
        let mut out = Outbox::new();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        t.on_frame(0, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
        t.on_frame(10, &frame(1, mission_current(0, 0, 0)), &mut out);
        // Unanswered, the download ends close before the poll time.
        let mut now = MISSION_POLL_MS - 1000;
        t.on_tick(now, &mut out);
        while t.is_downloading() {
            now = t.deadline().expect("a download has a deadline");
            t.on_frame(now, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
            t.on_tick(now, &mut out);
            out.drain().for_each(drop);
        }
        assert!(
            now + DOWNLOAD_RETRY_MS > MISSION_POLL_MS,
            "set-up: retry after the poll time"
        );
        for _ in 0..3 {
            now = t.deadline().expect("the retry");
            t.on_frame(now, &frame(1, heartbeat(true, 0x0404_0000)), &mut out);
            t.on_tick(now, &mut out);
            assert_not_due(&t, now);
        }
    }

    /// A failed download's retry time, once passed with no download
    /// needed any more, no longer counts as a deadline.
    #[test]
    fn passed_retry_time_is_not_a_deadline() {
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.mission = fake_mission(5);
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 1000;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        assert_eq!(exchange(&mut t, &mut fake, &mut now, &mut out).len(), 1);
        let id = fake.opaque_id;
        // Another mission is announced (twice: believed), and its
        // download fails unanswered.
        t.on_frame(now, &frame(1, mission_current(0, 7, id + 1)), &mut out);
        t.on_frame(now, &frame(1, mission_current(0, 7, id + 1)), &mut out);
        while t.is_downloading() {
            now = t.deadline().expect("a download has a deadline");
            t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
            t.on_tick(now, &mut out);
            out.drain().for_each(drop);
        }
        // Back to the mission it has: nothing to download.
        t.on_frame(now, &frame(1, mission_current(0, 5, id)), &mut out);
        t.on_frame(now, &frame(1, mission_current(0, 5, id)), &mut out);
        now += DOWNLOAD_RETRY_MS;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        t.on_tick(now, &mut out);
        assert!(!t.is_downloading());
        assert_not_due(&t, now);
    }

    #[test]
    fn sys_status_is_a_fallback_only() {
        let mut c = StateCounter::default();
        let mut out = Outbox::new();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let sys = |pct: i8| {
            MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                battery_remaining: pct,
                voltage_battery: 15000,
                ..Default::default()
            })
        };
        t.on_frame(0, &frame(1, sys(80)), &mut out);
        let s = t.state(0, &mut c);
        assert!((s.soc - 0.8).abs() < 1e-6 && (s.battery_v - 15.0).abs() < 1e-6);
        t.on_frame(10, &frame(1, battery(70, 14000)), &mut out);
        t.on_frame(20, &frame(1, sys(80)), &mut out);
        let s = t.state(20, &mut c);
        assert!((s.soc - 0.7).abs() < 1e-6 && (s.battery_v - 14.0).abs() < 1e-6);
        // Unknown remaining (-1) keeps the last value.
        t.on_frame(30, &frame(1, battery(-1, 14000)), &mut out);
        assert!((t.state(30, &mut c).soc - 0.7).abs() < 1e-6);
    }

    #[test]
    fn mission_download_on_first_sight_and_on_change() {
        let mut c = StateCounter::default();
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.mission = fake_mission(5);
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 1000;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!(done.len(), 1);
        let m = &done[0];
        assert_eq!((m.sysid, m.mission_version, m.items.len()), (1, 1, 5));
        assert_eq!(m.opaque_id, fake.opaque_id);
        assert_eq!(m.items[0].command, 22);
        assert!((m.items[3].lat() - 49.7207139).abs() < 1e-7);
        let s = t.state(now, &mut c);
        assert_eq!((s.mission_version, s.mission_count), (1, 5));
        assert_eq!(s.mission_opaque_id, fake.opaque_id);
        assert!(!t.is_downloading());

        // MISSION_CURRENT reports the same mission: nothing to do.
        now += 100;
        t.on_frame(
            now,
            &frame(1, mission_current(0, 5, fake.opaque_id)),
            &mut out,
        );
        assert!(!t.is_downloading());
        // ... still nothing on a re-report.
        t.on_frame(
            now + 1000,
            &frame(1, mission_current(1, 5, fake.opaque_id)),
            &mut out,
        );
        assert!(!t.is_downloading() && out.is_empty());

        // Someone uploads another mission: opaque id and count change.
        fake.mission = fake_mission(7);
        fake.opaque_id += 1;
        now += 2000;
        t.on_frame(
            now,
            &frame(1, mission_current(0, 7, fake.opaque_id)),
            &mut out,
        );
        // One report of a new mission is not believed (garbage frames
        // would re-download it every time) ...
        assert!(!t.is_downloading());
        assert_eq!(t.rejections().get(Field::MissionChange), 1);
        // ... the next that says it too is.
        now += 1000;
        t.on_frame(
            now,
            &frame(1, mission_current(0, 7, fake.opaque_id)),
            &mut out,
        );
        assert!(t.is_downloading());
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!(done.len(), 1);
        assert_eq!((done[0].mission_version, done[0].items.len()), (2, 7));
        let s = t.state(now, &mut c);
        assert_eq!((s.mission_version, s.mission_count), (2, 7));
        assert_eq!(t.mission().map(|m| m.items.len()), Some(7));
    }

    #[test]
    fn redownload_of_a_mission_with_nan_params_is_no_change() {
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.mission = fake_mission(4);
        for it in &mut fake.mission {
            it.param4 = f32::NAN; // yaw unset, as QGC writes waypoints
        }
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 1000;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!(done.len(), 1);
        assert!(done[0].items[1].params[3].is_nan());
        // A MISSION_CURRENT with another key (from another source) makes
        // the bridge download again: the same items are no new mission.
        now += 100;
        t.on_frame(now, &frame(1, mission_current(0, 4, 99)), &mut out);
        t.on_frame(now, &frame(1, mission_current(0, 4, 99)), &mut out);
        assert!(t.is_downloading());
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(done.is_empty(), "{done:?}");
        assert_eq!(t.current().mission_version, 1);
    }

    #[test]
    #[allow(deprecated)] // PX4 still reports the INT frames
    fn redownload_in_the_int_frame_is_no_change() {
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.mission = fake_mission(4);
        for it in &mut fake.mission {
            if it.frame == MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT {
                it.frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT;
            }
        }
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 1000;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        assert_eq!(t.autopilot(), Some(12), "PX4");
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!(done.len(), 1);
        assert!(done[0].items.iter().any(|it| it.frame == 3));
        // Read back in frame 6 (as PX4 reports frame 3 waypoints): the
        // same mission.
        for it in &mut fake.mission {
            if it.frame == MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT {
                it.frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
            }
        }
        now += 100;
        t.on_frame(now, &frame(1, mission_current(0, 4, 99)), &mut out);
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(done.is_empty(), "{done:?}");
        assert_eq!(t.current().mission_version, 1);
        // Really different (GLOBAL, AMSL altitude): a new mission.
        for it in &mut fake.mission {
            if it.frame == MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT {
                it.frame = MavFrame::MAV_FRAME_GLOBAL_INT;
            }
        }
        now += 100;
        t.on_frame(now, &frame(1, mission_current(0, 4, 98)), &mut out);
        t.on_frame(now, &frame(1, mission_current(0, 4, 98)), &mut out);
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!(done.len(), 1);
        assert_eq!(t.current().mission_version, 2);
    }

    #[test]
    fn a_vehicle_without_mission_count_is_polled() {
        // MAVSDK's autopilot server: MISSION_CURRENT total 0 ("not
        // supported"), the same (0, 0) after every upload.
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.opaque_id = 0;
        fake.mission = fake_mission(4);
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 1000;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        t.on_frame(now, &frame(1, mission_current(2, 0, 0)), &mut out);
        assert_eq!(t.current().mission_seq, 2, "the seq still counts");
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!(done.len(), 1);
        assert!(t.deadline().is_some_and(|d| d <= 1000 + MISSION_POLL_MS));
        // Another mission, announced the same way: found by the next poll,
        // not before.
        fake.mission = fake_mission(6);
        now += 100;
        t.on_frame(now, &frame(1, mission_current(0, 0, 0)), &mut out);
        t.on_tick(now, &mut out);
        assert!(!t.is_downloading());
        now = 1000 + MISSION_POLL_MS;
        t.on_tick(now, &mut out);
        assert!(t.is_downloading());
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert_eq!((done.len(), done[0].items.len()), (1, 6));
        // The poll goes on; an unchanged mission is no new version.
        now += MISSION_POLL_MS;
        t.on_tick(now, &mut out);
        assert!(t.is_downloading());
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(done.is_empty());
        assert_eq!(t.current().mission_version, 2);
    }

    #[test]
    fn failed_download_is_retried() {
        let mut out = Outbox::new();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        t.on_frame(0, &frame(1, heartbeat(false, 0)), &mut out);
        assert!(t.is_downloading());
        out.drain();
        // The vehicle never answers: the download times out, then retries.
        let mut now = 0;
        while t.is_downloading() && now < 60_000 {
            now = t.deadline().expect("a deadline while downloading");
            t.on_tick(now, &mut out);
            t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        }
        assert!(!t.is_downloading(), "gave up at {now}");
        out.drain();
        t.on_tick(now + DOWNLOAD_RETRY_MS, &mut out);
        assert!(t.is_downloading());
        assert!(matches!(
            out.as_slice()[0].msg,
            MavMessage::MISSION_REQUEST_LIST(_)
        ));
    }

    fn home_msg(lat: f64, lon: f64, alt_m: f64) -> HOME_POSITION_DATA {
        HOME_POSITION_DATA {
            latitude: (lat * 1e7).round() as i32,
            longitude: (lon * 1e7).round() as i32,
            altitude: (alt_m * 1000.0).round() as i32,
            ..Default::default()
        }
    }

    /// (MAV_CMD_REQUEST_MESSAGE(242) count, PARAM_REQUEST_READ names) in `out`.
    fn side_requests(out: &Outbox) -> (usize, Vec<String>) {
        let mut home = 0;
        let mut params = Vec::new();
        for o in out.as_slice() {
            match &o.msg {
                MavMessage::COMMAND_LONG(d) if d.command == MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                    assert_eq!(d.param1, 242.0);
                    assert_eq!((d.target_system, d.target_component), (1, 1));
                    home += 1;
                }
                MavMessage::PARAM_REQUEST_READ(d) => {
                    params.push(d.param_id.to_str().unwrap().to_string());
                }
                _ => {}
            }
        }
        (home, params)
    }

    fn px4_params() -> Vec<(&'static str, f32)> {
        vec![
            ("MPC_XY_CRUISE", 8.0),
            ("MPC_TKO_SPEED", 1.5),
            ("MPC_Z_V_AUTO_UP", 3.0),
            ("MPC_Z_V_AUTO_DN", 1.5),
            ("MPC_LAND_SPEED", 0.7),
            ("RTL_RETURN_ALT", 30.0),
            ("BAT_CRIT_THR", 0.07),
            ("BAT_EMERGEN_THR", 0.05),
        ]
    }

    #[test]
    fn home_position_is_requested_until_it_arrives() {
        let mut c = StateCounter::default();
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        // Telemetry before any heartbeat: no component to ask yet.
        t.on_frame(0, &frame(1, battery(90, 16000)), &mut out);
        assert_eq!(side_requests(&out).0, 0);
        t.on_frame(10, &frame(1, heartbeat(false, 0)), &mut out);
        assert_eq!(side_requests(&out).0, 1, "asked at once");
        let mut now = 10;
        exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(t.home().is_none(), "no home yet (no GPS fix)");
        let v = t.state(now, &mut c).state_version;
        assert!(t.deadline().is_some_and(|d| d <= 10 + HOME_REQUEST_MS));
        // Asked again every HOME_REQUEST_MS, with a growing confirmation.
        t.on_tick(10 + HOME_REQUEST_MS - 1, &mut out);
        assert_eq!(side_requests(&out).0, 0);
        t.on_tick(10 + HOME_REQUEST_MS, &mut out);
        assert!(matches!(
            out.as_slice().last().unwrap().msg,
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                confirmation: 1,
                ..
            })
        ));
        out.drain();
        fake.home = Some(home_msg(ORIGIN[0] + 1e-3, ORIGIN[1], 355.0));
        now = 20 + 2 * HOME_REQUEST_MS;
        t.on_tick(now, &mut out);
        exchange(&mut t, &mut fake, &mut now, &mut out);
        let h = t.home().expect("home arrived");
        assert!((h[0] - (ORIGIN[0] + 1e-3)).abs() < 1e-9 && (h[2] - 355.0).abs() < 1e-9);
        let s = t.state(now, &mut c);
        assert!(s.state_version > v, "home is a material change");
        assert_eq!(s.home(), Some(h));
        // Known: no more requests.
        t.on_tick(now + 10 * HOME_REQUEST_MS, &mut out);
        assert_eq!(side_requests(&out).0, 0);
        // PX4 sends it again when home moves (at arming): updated.
        let v = s.state_version;
        t.on_frame(
            now + 1,
            &frame(
                1,
                MavMessage::HOME_POSITION(home_msg(ORIGIN[0], ORIGIN[1], 351.0)),
            ),
            &mut out,
        );
        let s = t.state(now + 1, &mut c);
        assert_eq!((s.home_lat_deg, s.home_alt_amsl_m), (ORIGIN[0], 351.0));
        assert!(s.state_version > v);
        // The same home again: no new version.
        t.on_frame(
            now + 2,
            &frame(
                1,
                MavMessage::HOME_POSITION(home_msg(ORIGIN[0], ORIGIN[1], 351.0)),
            ),
            &mut out,
        );
        assert!(!t.has_material_change());
    }

    #[test]
    fn params_are_read_once_and_published() {
        let mut c = StateCounter::default();
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.params = px4_params();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 100;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        assert_eq!(side_requests(&out).1, VEHICLE_PARAMS);
        assert!(t.is_reading_params());
        let v = t.state(now, &mut c).state_version;
        exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(!t.is_reading_params());
        let s = t.state(now, &mut c);
        assert!(s.state_version > v, "parameters are a material change");
        for (name, value) in px4_params() {
            assert_eq!(s.param(name), Some(value), "{name}");
        }
        // All known: no more reads, ever.
        for k in 1..5 {
            t.on_tick(now + k * PARAM_REREAD_MS, &mut out);
            t.on_frame(
                now + k * PARAM_REREAD_MS,
                &frame(1, heartbeat(false, 0)),
                &mut out,
            );
        }
        assert!(side_requests(&out).1.is_empty());
        // PX4 announces a changed parameter unsolicited: taken.
        let changed = PARAM_VALUE_DATA {
            param_value: 0.1,
            param_count: 900,
            param_index: 3,
            param_id: "BAT_CRIT_THR".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        t.on_frame(
            now,
            &frame(1, MavMessage::PARAM_VALUE(changed.clone())),
            &mut out,
        );
        assert!(t.has_material_change());
        assert_eq!(t.current().param("BAT_CRIT_THR"), Some(0.1));
        // ... but not as another type, nor another system's.
        let int = PARAM_VALUE_DATA {
            param_type: MavParamType::MAV_PARAM_TYPE_INT32,
            param_value: 9.0,
            ..changed.clone()
        };
        t.on_frame(now, &frame(1, MavMessage::PARAM_VALUE(int)), &mut out);
        t.on_frame(
            now,
            &frame(
                2,
                MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: 0.3,
                    ..changed
                }),
            ),
            &mut out,
        );
        assert_eq!(t.current().param("BAT_CRIT_THR"), Some(0.1));
    }

    #[test]
    fn lost_param_requests_are_retried() {
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        fake.params = px4_params();
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        t.on_frame(0, &frame(1, heartbeat(false, 0)), &mut out);
        // The first requests are lost on the link.
        out.drain();
        let mut now = t.deadline().unwrap();
        assert_eq!(now, crate::protocol::param_read::PARAM_TIMEOUT_MS);
        t.on_tick(now, &mut out);
        assert_eq!(side_requests(&out).1, VEHICLE_PARAMS, "all re-requested");
        exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(!t.is_reading_params());
        assert_eq!(t.current().param("RTL_RETURN_ALT"), Some(30.0));
    }

    #[test]
    fn a_vehicle_that_never_answers_keeps_nan() {
        let mut out = Outbox::new();
        let mut fake = FakeVehicle::new();
        fake.gcs = ME;
        // Answers only two of them (an autopilot without the others).
        fake.params = vec![("MPC_XY_CRUISE", 6.0), ("BAT_CRIT_THR", 0.1)];
        let mut t = VehicleTracker::new(1, ORIGIN, ME);
        let mut now = 0;
        t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
        exchange(&mut t, &mut fake, &mut now, &mut out);
        let mut sent = 0;
        while t.is_reading_params() {
            now = t.deadline().unwrap();
            assert!(now < 60_000, "gave up at {now}");
            t.on_tick(now, &mut out);
            t.on_frame(now, &frame(1, heartbeat(false, 0)), &mut out);
            sent += side_requests(&out).1.len();
            out.drain();
        }
        let retries = usize::from(crate::protocol::param_read::PARAM_MAX_RETRIES);
        assert_eq!(sent, 6 * retries, "each unanswered one retried");
        let s = *t.current();
        assert_eq!(s.param("MPC_XY_CRUISE"), Some(6.0));
        assert_eq!(s.param("BAT_CRIT_THR"), Some(0.1));
        for name in [
            "MPC_TKO_SPEED",
            "MPC_Z_V_AUTO_UP",
            "RTL_RETURN_ALT",
            "BAT_EMERGEN_THR",
        ] {
            assert!(s.param(name).is_none(), "{name}");
        }
        assert!(s.mpc_land_speed.is_nan() && s.rtl_return_alt.is_nan());
        // Read again, later, for the missing ones only.
        let given_up = now;
        t.on_tick(given_up + PARAM_REREAD_MS - 1, &mut out);
        assert!(side_requests(&out).1.is_empty());
        t.on_tick(given_up + PARAM_REREAD_MS, &mut out);
        let again = side_requests(&out).1;
        assert_eq!(again.len(), 6);
        assert!(!again.contains(&"MPC_XY_CRUISE".to_string()));
    }
}

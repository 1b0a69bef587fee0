//! What the bridge knows about one vehicle, sans IO: fed with every frame
//! from the vehicle's system id and the current time, it keeps the
//! [`VehicleState`] the bridge publishes, runs the mission download, and
//! says when the state changed materially.
//!
//! Material changes (armed, landed state, mode, mission seq, count or
//! version, link state, a SoC step of at least 1 %) take a new
//! `state_version` from the bridge-wide [`StateCounter`] the next time the
//! state is read; position updates alone do not.

use droneport_model::geo::EnuFrame;
use mavlink::dialects::common::{MavAutopilot, MavMessage, MavModeFlag};
use shared_types::ipc::{MissionMsg, VehicleState};

use crate::StateCounter;
use crate::link::Frame;
use crate::protocol::{DownloadedMission, Millis, MissionDownload, Outbox, Peer};

/// Heartbeat silence after which the link counts as lost.
pub const LINK_TIMEOUT_MS: Millis = 3000;
/// A SoC step that counts as a material change.
pub const SOC_STEP: f32 = 0.01;
/// Wait before trying a failed mission download again.
pub const DOWNLOAD_RETRY_MS: Millis = 2000;

/// Re-download period for a vehicle whose MISSION_CURRENT cannot tell a
/// mission change (its `total` is 0, "not supported").
pub const MISSION_POLL_MS: Millis = 10_000;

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
        }
    }

    pub fn sysid(&self) -> u8 {
        self.peer.system_id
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
    /// Returns the mission when a download completes with a new one.
    pub fn on_frame(&mut self, now: Millis, frame: &Frame, out: &mut Outbox) -> Option<MissionMsg> {
        let from = Peer::from_header(&frame.header)?;
        if from.system_id != self.peer.system_id {
            return None;
        }
        self.on_message(now, from, &frame.msg, out)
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
                self.home = Some([
                    f64::from(d.latitude) * 1e-7,
                    f64::from(d.longitude) * 1e-7,
                    f64::from(d.altitude) * 1e-3,
                ]);
            }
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
        result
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
        if self.seen {
            self.maybe_start_download(now, out);
        }
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        let link = self
            .last_heartbeat
            .filter(|_| self.state.link_ok != 0)
            .map(|t| t + LINK_TIMEOUT_MS);
        let dl = self.download.as_ref().and_then(|d| d.deadline());
        let poll = self.next_poll.filter(|_| self.key_unsupported);
        [dl, self.retry_at, poll]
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
            && shared_types::same_mission(&old.items, &m.items)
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
                position(ORIGIN[0] + 1e-4, ORIGIN[1], ORIGIN[2] + 20.0, 20.0),
            ),
            &mut out,
        );
        t.on_frame(200, &frame(1, battery(100, 16790)), &mut out);
        let s = t.state(200, &mut c);
        assert_eq!(s.state_version, 2);
        assert!(s.local_enu_m[1] > 10.0);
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
        assert!(t.is_downloading());
        let done = exchange(&mut t, &mut fake, &mut now, &mut out);
        assert!(done.is_empty(), "{done:?}");
        assert_eq!(t.current().mission_version, 1);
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
}

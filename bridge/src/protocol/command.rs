//! Sending one COMMAND_LONG or COMMAND_INT and waiting for its COMMAND_ACK,
//! with retries (MAVLink command protocol).
//!
//! Timing: the command is re-sent when no ACK came within
//! [`ACK_TIMEOUT_MS`] (1000 ms: well above a SITL or telemetry-radio round
//! trip, short enough that five retries fit in a few seconds), at most
//! [`MAX_RETRIES`] times; COMMAND_LONG re-sends carry `confirmation` 1, 2, ...
//! so the vehicle can tell a re-send from a new command. An ACK with
//! MAV_RESULT_IN_PROGRESS means the vehicle is working on it: re-sending
//! would restart it, so the sender stops re-sending and waits up to
//! [`IN_PROGRESS_TIMEOUT_MS`] after each progress ACK for the final one.

use droneport_mav::px4::{AutoMode, MAIN_MODE_AUTO};
use mavlink::dialects::common::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, MavResult,
};
use tracing::{debug, warn};

use super::{Millis, Outbox, Peer, is_for};

/// How long to wait for a COMMAND_ACK before re-sending.
pub const ACK_TIMEOUT_MS: Millis = 1000;
/// How long to wait for the final ACK after an IN_PROGRESS one.
pub const IN_PROGRESS_TIMEOUT_MS: Millis = 5000;
/// Re-sends before giving up.
pub const MAX_RETRIES: u8 = 5;

/// MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming past
/// the pre-arm checks (or in flight).
pub const FORCE_ARM_MAGIC: f32 = 21196.0;
/// MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: without it PX4 ignores a reposition.
pub const REPOSITION_CHANGE_MODE: f32 = 1.0;

/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: the base_mode that says "use custom
/// main/sub mode".
pub const MODE_FLAG_CUSTOM: u8 = 1;

/// A command ready to send; the target is filled in by [`CommandSender`].
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Seven float params.
    Long(COMMAND_LONG_DATA),
    /// Integer degE7 x/y with a frame; needed where f32 would lose position
    /// precision (DO_REPOSITION).
    Int(COMMAND_INT_DATA),
}

/// A position a command cannot carry.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// Latitude/longitude not finite or outside +-90 / +-180 degrees.
    #[error("invalid position: lat {lat}, lon {lon}")]
    InvalidPosition { lat: f64, lon: f64 },
}

impl Command {
    /// A COMMAND_LONG with `params` (param1..param7).
    pub fn long(command: MavCmd, params: [f32; 7]) -> Self {
        let [param1, param2, param3, param4, param5, param6, param7] = params;
        Command::Long(COMMAND_LONG_DATA {
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
            command,
            target_system: 0,
            target_component: 0,
            confirmation: 0,
        })
    }

    /// The MAV_CMD this is.
    pub fn id(&self) -> MavCmd {
        match self {
            Command::Long(d) => d.command,
            Command::Int(d) => d.command,
        }
    }

    /// MAV_CMD_DO_SET_MODE(base_mode, custom main mode, custom sub mode).
    pub fn set_mode(base_mode: u8, main_mode: u8, sub_mode: u8) -> Self {
        let n = f32::NAN;
        Self::long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                f32::from(base_mode),
                f32::from(main_mode),
                f32::from(sub_mode),
                n,
                n,
                n,
                n,
            ],
        )
    }

    /// PX4 AUTO.MISSION: DO_SET_MODE(1, 4, 4).
    pub fn set_mode_auto_mission() -> Self {
        Self::set_mode(
            MODE_FLAG_CUSTOM,
            MAIN_MODE_AUTO,
            AutoMode::Mission.sub_mode(),
        )
    }

    /// DO_SET_MODE to PX4 AUTO.LOITER ("Hold": stay where it is).
    pub fn set_mode_auto_loiter() -> Self {
        Self::set_mode(
            MODE_FLAG_CUSTOM,
            MAIN_MODE_AUTO,
            AutoMode::Loiter.sub_mode(),
        )
    }

    /// COMPONENT_ARM_DISARM; `force` skips PX4's checks (use with care).
    pub fn arm_disarm(arm: bool, force: bool) -> Self {
        let n = f32::NAN;
        Self::long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [
                if arm { 1.0 } else { 0.0 },
                if force { FORCE_ARM_MAGIC } else { 0.0 },
                n,
                n,
                n,
                n,
                n,
            ],
        )
    }

    /// MISSION_START(first, last): switches PX4 to Mission, arms, and
    /// starts at item `first` (the natural "resume at item k"). `last` 0
    /// means "to the end" for PX4.
    pub fn mission_start(first: u16, last: u16) -> Self {
        let n = f32::NAN;
        Self::long(
            MavCmd::MAV_CMD_MISSION_START,
            [f32::from(first), f32::from(last), n, n, n, n, n],
        )
    }

    /// DO_SET_MISSION_CURRENT(seq); does not change mode. PX4 resets the
    /// current item to 0 on landing, so this is needed after every swap.
    pub fn set_mission_current(seq: u16) -> Self {
        let n = f32::NAN;
        Self::long(
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [f32::from(seq), 0.0, n, n, n, n, n],
        )
    }

    /// DO_REPOSITION as COMMAND_INT (degE7 keeps cm precision) with
    /// CHANGE_MODE set, so that PX4 switches to Hold and flies there; only
    /// works when armed. `alt_amsl_m` is AMSL, which is how PX4 reads it
    /// whatever the frame says, so the frame is MAV_FRAME_GLOBAL.
    /// `ground_speed` None keeps the current speed.
    pub fn reposition(
        lat_deg: f64,
        lon_deg: f64,
        alt_amsl_m: f32,
        ground_speed: Option<f32>,
    ) -> Result<Self, BuildError> {
        let params = [
            ground_speed.unwrap_or(-1.0),
            REPOSITION_CHANGE_MODE,
            0.0,
            f32::NAN,
        ];
        Self::at(
            MavCmd::MAV_CMD_DO_REPOSITION,
            params,
            lat_deg,
            lon_deg,
            alt_amsl_m,
        )
    }

    /// DO_SET_HOME at a given position (param1 0: "use the location given"),
    /// AMSL altitude, as COMMAND_INT for exact coordinates.
    pub fn set_home(lat_deg: f64, lon_deg: f64, alt_amsl_m: f32) -> Result<Self, BuildError> {
        let params = [0.0, 0.0, 0.0, f32::NAN];
        Self::at(
            MavCmd::MAV_CMD_DO_SET_HOME,
            params,
            lat_deg,
            lon_deg,
            alt_amsl_m,
        )
    }

    /// A COMMAND_INT at a global position, MAV_FRAME_GLOBAL (AMSL).
    fn at(
        command: MavCmd,
        params: [f32; 4],
        lat_deg: f64,
        lon_deg: f64,
        alt_amsl_m: f32,
    ) -> Result<Self, BuildError> {
        let valid = lat_deg.is_finite()
            && lon_deg.is_finite()
            && lat_deg.abs() <= 90.0
            && lon_deg.abs() <= 180.0;
        if !valid {
            return Err(BuildError::InvalidPosition {
                lat: lat_deg,
                lon: lon_deg,
            });
        }
        Ok(Command::Int(COMMAND_INT_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            x: (lat_deg * 1e7).round() as i32,
            y: (lon_deg * 1e7).round() as i32,
            z: alt_amsl_m,
            command,
            target_system: 0,
            target_component: 0,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            current: 0,
            autocontinue: 0,
        }))
    }

    /// NAV_LAND at the current position (NaN params: "here, current yaw");
    /// be over the pad first.
    pub fn land() -> Self {
        let n = f32::NAN;
        Self::long(MavCmd::MAV_CMD_NAV_LAND, [0.0, 0.0, 0.0, n, n, n, n])
    }

    /// NAV_RETURN_TO_LAUNCH.
    pub fn return_to_launch() -> Self {
        Self::long(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7])
    }

    /// The message for `target`, with `confirmation` for COMMAND_LONG.
    pub fn to_message(&self, target: Peer, confirmation: u8) -> MavMessage {
        match self.clone() {
            Command::Long(mut d) => {
                d.target_system = target.system_id;
                d.target_component = target.component_id;
                d.confirmation = confirmation;
                MavMessage::COMMAND_LONG(d)
            }
            Command::Int(mut d) => {
                d.target_system = target.system_id;
                d.target_component = target.component_id;
                MavMessage::COMMAND_INT(d)
            }
        }
    }
}

/// How a command ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandOutcome {
    /// MAV_RESULT_ACCEPTED: done (or, for mode changes, in effect).
    Accepted,
    /// Refused without being executed (TEMPORARILY_REJECTED, DENIED,
    /// UNSUPPORTED, COMMAND_*_ONLY, UNSUPPORTED_MAV_FRAME, NOT_IN_CONTROL).
    Denied(MavResult),
    /// Started but did not succeed (FAILED, CANCELLED).
    Failed(MavResult),
    /// No final ACK after `retries` re-sends (or after the last progress
    /// ACK).
    TimedOut { retries: u8 },
}

/// One command to one vehicle, until its final ACK. See [`super`] for how
/// machines are driven.
#[derive(Debug, Clone)]
pub struct CommandSender {
    target: Peer,
    local: Option<Peer>,
    command: Command,
    timeout_ms: Millis,
    max_retries: u8,
    retries: u8,
    deadline: Millis,
    progress: Option<u8>,
    finished: bool,
}

impl CommandSender {
    /// Sends `command` to `target` with the default timeout and retries.
    pub fn new(target: Peer, command: Command, now: Millis, out: &mut Outbox) -> Self {
        Self::with_policy(target, command, ACK_TIMEOUT_MS, MAX_RETRIES, now, out)
    }

    /// Sends `command` with its own ACK timeout and retry count (a slow
    /// link, or a command that must not be repeated: `max_retries` 0).
    pub fn with_policy(
        target: Peer,
        command: Command,
        timeout_ms: Millis,
        max_retries: u8,
        now: Millis,
        out: &mut Outbox,
    ) -> Self {
        let s = CommandSender {
            target,
            local: None,
            command,
            timeout_ms,
            max_retries,
            retries: 0,
            deadline: now.saturating_add(timeout_ms),
            progress: None,
            finished: false,
        };
        out.push(target, s.command.to_message(target, 0));
        s
    }

    /// Also ignores messages addressed to anyone but `local` (our own
    /// system and component), for links shared with another ground station.
    pub fn with_local(mut self, local: Peer) -> Self {
        self.local = Some(local);
        self
    }

    /// The command being sent.
    pub fn command(&self) -> &Command {
        &self.command
    }

    /// The last IN_PROGRESS percentage (255 = unknown), once one came.
    pub fn progress(&self) -> Option<u8> {
        self.progress
    }

    /// Whether the command has an outcome.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        (!self.finished).then_some(self.deadline)
    }

    /// Feeds one received message; only a COMMAND_ACK for this command from
    /// the target counts.
    pub fn on_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        _out: &mut Outbox,
    ) -> Option<CommandOutcome> {
        if self.finished || !self.target.matches(from) || !is_for(self.local, msg) {
            return None;
        }
        let MavMessage::COMMAND_ACK(ack) = msg else {
            return None;
        };
        if ack.command != self.command.id() {
            return None;
        }
        let outcome = match ack.result {
            MavResult::MAV_RESULT_ACCEPTED => CommandOutcome::Accepted,
            MavResult::MAV_RESULT_IN_PROGRESS => {
                debug!(command = ?ack.command, progress = ack.progress, "command in progress");
                self.progress = Some(ack.progress);
                self.deadline = now.saturating_add(IN_PROGRESS_TIMEOUT_MS);
                return None;
            }
            r @ (MavResult::MAV_RESULT_FAILED | MavResult::MAV_RESULT_CANCELLED) => {
                CommandOutcome::Failed(r)
            }
            r => CommandOutcome::Denied(r),
        };
        if outcome != CommandOutcome::Accepted {
            warn!(target_system = self.target.system_id, command = ?ack.command, ?outcome, "command not accepted");
        }
        self.finished = true;
        Some(outcome)
    }

    /// Acts on an expired timeout: re-sends (unless the vehicle reported
    /// progress) or gives up with [`CommandOutcome::TimedOut`].
    pub fn on_tick(&mut self, now: Millis, out: &mut Outbox) -> Option<CommandOutcome> {
        if self.finished || now < self.deadline {
            return None;
        }
        if self.progress.is_some() || self.retries >= self.max_retries {
            warn!(target_system = self.target.system_id, command = ?self.command.id(), retries = self.retries, "command timed out");
            self.finished = true;
            return Some(CommandOutcome::TimedOut {
                retries: self.retries,
            });
        }
        self.retries += 1;
        debug!(command = ?self.command.id(), retry = self.retries, "command re-sent");
        self.deadline = now.saturating_add(self.timeout_ms);
        out.push(
            self.target,
            self.command.to_message(self.target, self.retries),
        );
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::testing::{FakeVehicle, VEHICLE, command_ack, drive, no_faults};

    fn ack_with(command: MavCmd, result: MavResult, progress: u8) -> MavMessage {
        let mut m = command_ack(command, result);
        if let MavMessage::COMMAND_ACK(a) = &mut m {
            a.progress = progress;
        }
        m
    }

    fn confirmations(out: &mut Outbox) -> Vec<u8> {
        out.drain()
            .map(|o| match o.msg {
                MavMessage::COMMAND_LONG(d) => d.confirmation,
                m => panic!("{m:?}"),
            })
            .collect()
    }

    #[test]
    fn helpers_build_px4_commands() {
        let Command::Long(m) = Command::set_mode_auto_mission() else {
            panic!()
        };
        assert_eq!(m.command, MavCmd::MAV_CMD_DO_SET_MODE);
        assert_eq!((m.param1, m.param2, m.param3), (1.0, 4.0, 4.0));
        let Command::Long(m) = Command::arm_disarm(true, false) else {
            panic!()
        };
        assert_eq!(
            (m.command, m.param1, m.param2),
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        );
        let Command::Long(m) = Command::arm_disarm(false, true) else {
            panic!()
        };
        assert_eq!((m.param1, m.param2), (0.0, 21196.0));
        let Command::Long(m) = Command::mission_start(7, 0) else {
            panic!()
        };
        assert_eq!(
            (m.command, m.param1, m.param2),
            (MavCmd::MAV_CMD_MISSION_START, 7.0, 0.0)
        );
        let Command::Long(m) = Command::set_mission_current(12) else {
            panic!()
        };
        assert_eq!(
            (m.command, m.param1),
            (MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT, 12.0)
        );
        assert_eq!(Command::land().id(), MavCmd::MAV_CMD_NAV_LAND);
        assert_eq!(
            Command::return_to_launch().id(),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
        );
        let Command::Int(r) = Command::reposition(49.7218265, 13.3645348, 420.5, None).unwrap()
        else {
            panic!()
        };
        assert_eq!(r.command, MavCmd::MAV_CMD_DO_REPOSITION);
        assert_eq!((r.x, r.y, r.z), (497_218_265, 133_645_348, 420.5));
        assert_eq!(r.param2, 1.0, "CHANGE_MODE");
        assert_eq!(r.param1, -1.0);
        assert!(r.param4.is_nan());
        assert_eq!(r.frame, MavFrame::MAV_FRAME_GLOBAL);
        assert!(Command::reposition(f64::NAN, 0.0, 0.0, None).is_err());
        assert!(Command::reposition(91.0, 0.0, 0.0, None).is_err());
        let m = Command::land().to_message(VEHICLE, 3);
        assert!(matches!(m, MavMessage::COMMAND_LONG(d)
            if d.target_system == 1 && d.target_component == 1 && d.confirmation == 3));
    }

    #[test]
    fn accepted_against_vehicle() {
        let mut v = FakeVehicle::new();
        v.chatty = true;
        let mut out = Outbox::new();
        let mut now = 0;
        let mut c = CommandSender::new(VEHICLE, Command::set_mode_auto_mission(), now, &mut out);
        let (r, sent) = drive(&mut c, &mut out, &mut v, &mut now, &mut no_faults());
        assert_eq!((r, sent), (CommandOutcome::Accepted, 1));
        let mut c = CommandSender::new(
            VEHICLE,
            Command::reposition(49.7, 13.3, 400.0, Some(5.0)).unwrap(),
            now,
            &mut out,
        );
        assert!(matches!(out.as_slice()[0].msg, MavMessage::COMMAND_INT(_)));
        let (r, _) = drive(&mut c, &mut out, &mut v, &mut now, &mut no_faults());
        assert_eq!(r, CommandOutcome::Accepted);
    }

    #[test]
    fn denied_and_failed() {
        let mut v = FakeVehicle::new();
        let mut out = Outbox::new();
        let mut now = 0;
        v.command_result = Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        let mut c = CommandSender::new(VEHICLE, Command::arm_disarm(true, false), now, &mut out);
        let (r, _) = drive(&mut c, &mut out, &mut v, &mut now, &mut no_faults());
        assert_eq!(
            r,
            CommandOutcome::Denied(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
        );
        v.command_result = Some(MavResult::MAV_RESULT_FAILED);
        let mut c = CommandSender::new(VEHICLE, Command::mission_start(0, 0), now, &mut out);
        let (r, _) = drive(&mut c, &mut out, &mut v, &mut now, &mut no_faults());
        assert_eq!(r, CommandOutcome::Failed(MavResult::MAV_RESULT_FAILED));
    }

    #[test]
    fn retries_increment_confirmation_then_time_out() {
        let mut out = Outbox::new();
        let mut c = CommandSender::new(VEHICLE, Command::land(), 500, &mut out);
        assert_eq!(confirmations(&mut out), vec![0]);
        let mut now = 500;
        for _ in 0..5 {
            now += ACK_TIMEOUT_MS;
            assert_eq!(c.on_tick(now - 1, &mut out), None);
            assert_eq!(c.on_tick(now, &mut out), None);
        }
        assert_eq!(confirmations(&mut out), vec![1, 2, 3, 4, 5]);
        now += ACK_TIMEOUT_MS;
        assert_eq!(
            c.on_tick(now, &mut out),
            Some(CommandOutcome::TimedOut { retries: 5 })
        );
        assert!(out.is_empty());
        assert!(c.is_finished());
    }

    #[test]
    fn command_int_retries_resend_identical() {
        let mut out = Outbox::new();
        let cmd = Command::reposition(1.0, 2.0, 3.0, None).unwrap();
        let mut c = CommandSender::with_policy(VEHICLE, cmd, 200, 2, 0, &mut out);
        c.on_tick(200, &mut out);
        c.on_tick(400, &mut out);
        // Compared as text: param4 is NaN.
        let sent: Vec<_> = out.drain().map(|o| format!("{:?}", o.msg)).collect();
        assert_eq!(sent.len(), 3);
        assert!(sent.iter().all(|m| *m == sent[0]));
        assert_eq!(
            c.on_tick(600, &mut out),
            Some(CommandOutcome::TimedOut { retries: 2 })
        );
    }

    #[test]
    fn ack_must_match_command_and_sender() {
        let mut out = Outbox::new();
        let mut c = CommandSender::new(VEHICLE, Command::mission_start(3, 0), 0, &mut out);
        let wrong_cmd = command_ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(c.on_message(1, VEHICLE, &wrong_cmd, &mut out), None);
        let right = command_ack(
            MavCmd::MAV_CMD_MISSION_START,
            MavResult::MAV_RESULT_ACCEPTED,
        );
        assert_eq!(c.on_message(1, Peer::autopilot(2), &right, &mut out), None);
        assert!(!c.is_finished());
        assert_eq!(
            c.on_message(2, VEHICLE, &right, &mut out),
            Some(CommandOutcome::Accepted)
        );
        assert_eq!(c.on_message(3, VEHICLE, &right, &mut out), None);
    }

    #[test]
    fn with_local_ignores_acks_for_another_gcs() {
        use crate::protocol::testing::GCS;
        let mut out = Outbox::new();
        let mut c = CommandSender::new(VEHICLE, Command::land(), 0, &mut out).with_local(GCS);
        let mut ack = command_ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED);
        if let MavMessage::COMMAND_ACK(a) = &mut ack {
            a.target_system = 200;
        }
        assert_eq!(c.on_message(1, VEHICLE, &ack, &mut out), None);
        let ours = command_ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(
            c.on_message(2, VEHICLE, &ours, &mut out),
            Some(CommandOutcome::Accepted)
        );
    }

    #[test]
    fn in_progress_extends_the_wait_without_resending() {
        let mut out = Outbox::new();
        let cmd = MavCmd::MAV_CMD_NAV_LAND;
        let mut c = CommandSender::new(VEHICLE, Command::land(), 0, &mut out);
        out.drain();
        let prog = ack_with(cmd, MavResult::MAV_RESULT_IN_PROGRESS, 40);
        assert_eq!(c.on_message(900, VEHICLE, &prog, &mut out), None);
        assert_eq!(c.progress(), Some(40));
        assert_eq!(c.deadline(), Some(900 + IN_PROGRESS_TIMEOUT_MS));
        assert_eq!(c.on_tick(2000, &mut out), None);
        assert!(out.is_empty(), "no re-send while in progress");
        let prog = ack_with(cmd, MavResult::MAV_RESULT_IN_PROGRESS, 80);
        c.on_message(5000, VEHICLE, &prog, &mut out);
        assert_eq!(c.on_tick(5899, &mut out), None);
        let done = ack_with(cmd, MavResult::MAV_RESULT_ACCEPTED, 100);
        assert_eq!(
            c.on_message(9000, VEHICLE, &done, &mut out),
            Some(CommandOutcome::Accepted)
        );

        let mut c = CommandSender::new(VEHICLE, Command::land(), 0, &mut out);
        c.on_message(10, VEHICLE, &prog, &mut out);
        assert_eq!(
            c.on_tick(10 + IN_PROGRESS_TIMEOUT_MS, &mut out),
            Some(CommandOutcome::TimedOut { retries: 0 })
        );
    }
}

//! Test support: a scripted PX4-like vehicle and a driver that runs a
//! machine against it with a simulated clock and injected faults.

// The legacy MISSION_ITEM / MISSION_REQUEST are deprecated in the dialect
// but still part of PX4's protocol on a fresh link.
#![allow(deprecated)]

use std::collections::VecDeque;

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, HOME_POSITION_DATA,
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA,
    MISSION_REQUEST_INT_DATA, MavCmd, MavMessage, MavMissionResult, MavMissionType, MavParamType,
    MavResult, PARAM_VALUE_DATA,
};
use shared_types::MissionItem;

use super::mission_upload::is_positional_command;
use super::{
    CommandOutcome, CommandSender, DownloadError, DownloadedMission, Millis, MissionDownload,
    MissionUpload, Outbox, Peer, UploadError, UploadedMission,
};

pub(crate) const VEHICLE: Peer = Peer {
    system_id: 1,
    component_id: 1,
};
pub(crate) const GCS: Peer = Peer {
    system_id: 255,
    component_id: 190,
};
const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;

use super::convert::is_global_frame;
pub(crate) use droneport_mav::testing::{item, quantised, same_item};

pub(crate) fn same_items(a: &[MissionItem], b: &[MissionItem]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same_item(x, y))
}

/// A tiny QGC WPL 110 reader (tab or space separated, `nan` allowed).
pub(crate) fn parse_wpl(text: &str) -> Vec<MissionItem> {
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("QGC WPL 110"));
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(f.len(), 12, "{l}");
            let num = |s: &str| s.parse::<f64>().unwrap();
            let mut params = [0.0; 7];
            for (i, p) in params.iter_mut().enumerate() {
                *p = num(f[4 + i]);
            }
            MissionItem {
                seq: f[0].parse().unwrap(),
                current: f[1] == "1",
                frame: f[2].parse().unwrap(),
                command: f[3].parse().unwrap(),
                params,
                autocontinue: f[11] == "1",
            }
        })
        .collect()
}

/// A vehicle following PX4's mission manager (`mavlink_mission.cpp`):
/// - upload: asks seq 0 with the legacy MISSION_REQUEST until it has seen a
///   MISSION_ITEM_INT; ignores items with an unexpected seq; re-requests
///   every 250 ms and drops the transfer 5 s after the last message; a
///   MISSION_COUNT during a transfer is answered with MISSION_ERROR (busy)
///   unless nothing was received yet; a repeated last item after the
///   transfer is re-acked; an RTL/DO_* item in a global frame is refused
///   with MAV_MISSION_UNSUPPORTED at once;
/// - download: a request other than the next seq or the previous one
///   aborts with MISSION_ERROR;
/// - commands are acked with `command_result`.
pub(crate) struct FakeVehicle {
    pub me: Peer,
    pub gcs: Peer,
    pub mission: Vec<MISSION_ITEM_INT_DATA>,
    pub opaque_id: u32,
    /// Sent in reply to every command (None: no reply).
    pub command_result: Option<MavResult>,
    /// Interleave telemetry before every reply.
    pub chatty: bool,
    /// Refuse every upload with this result (at its last item).
    pub reject_with: Option<MavMissionResult>,
    /// Parameters answered to PARAM_REQUEST_READ (REAL32); others get no answer.
    pub params: Vec<(&'static str, f32)>,
    /// Sent on MAV_CMD_REQUEST_MESSAGE(242) (None: no home yet).
    pub home: Option<HOME_POSITION_DATA>,
    seen_item_int: bool,
    /// Upload in progress: announced count and items so far.
    incoming: Option<(u16, Vec<MISSION_ITEM_INT_DATA>)>,
    /// Seq after the last item of the last upload that completed (PX4's
    /// `_transfer_seq` in IDLE), for re-acking a repeated last item.
    last_upload_end: Option<u16>,
    /// Download in progress: the next seq to send.
    sending: Option<u16>,
    last_sent: Millis,
    last_recv: Millis,
}

/// PX4's item re-request interval during an upload.
pub(crate) const VEHICLE_RETRY_MS: Millis = 250;
/// PX4 drops a transfer after this long without a message.
pub(crate) const VEHICLE_GIVE_UP_MS: Millis = 5000;

impl FakeVehicle {
    pub fn new() -> Self {
        FakeVehicle {
            me: VEHICLE,
            gcs: GCS,
            mission: Vec::new(),
            opaque_id: 0x1000,
            command_result: Some(MavResult::MAV_RESULT_ACCEPTED),
            chatty: false,
            reject_with: None,
            params: Vec::new(),
            home: None,
            seen_item_int: false,
            incoming: None,
            last_upload_end: None,
            sending: None,
            last_sent: 0,
            last_recv: 0,
        }
    }

    /// When [`Self::tick`] next does something.
    pub fn deadline(&self) -> Option<Millis> {
        if self.incoming.is_some() {
            Some((self.last_sent + VEHICLE_RETRY_MS).min(self.last_recv + VEHICLE_GIVE_UP_MS))
        } else if self.sending.is_some() {
            Some(self.last_recv + VEHICLE_GIVE_UP_MS)
        } else {
            None
        }
    }

    /// The vehicle's own timeouts: re-request, or give up (silently, as PX4
    /// does apart from a STATUSTEXT).
    pub fn tick(&mut self, now: Millis) -> Vec<MavMessage> {
        if (self.incoming.is_some() || self.sending.is_some())
            && now >= self.last_recv + VEHICLE_GIVE_UP_MS
        {
            self.incoming = None;
            self.sending = None;
            return Vec::new();
        }
        match &self.incoming {
            Some((_, buf)) if now >= self.last_sent + VEHICLE_RETRY_MS => {
                let seq = buf.len() as u16;
                self.last_sent = now;
                vec![self.request(seq)]
            }
            _ => Vec::new(),
        }
    }

    fn request(&self, seq: u16) -> MavMessage {
        let (target_system, target_component) = (self.gcs.system_id, self.gcs.component_id);
        if self.seen_item_int {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system,
                target_component,
                mission_type: MISSION,
            })
        } else {
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq,
                target_system,
                target_component,
                mission_type: MISSION,
            })
        }
    }

    fn ack(&self, mavtype: MavMissionResult, opaque_id: u32) -> MavMessage {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: self.gcs.system_id,
            target_component: self.gcs.component_id,
            mavtype,
            mission_type: MISSION,
            opaque_id,
        })
    }

    fn item_for_gcs(&self, seq: u16) -> MavMessage {
        let mut it = self.mission[usize::from(seq)].clone();
        it.target_system = self.gcs.system_id;
        it.target_component = self.gcs.component_id;
        MavMessage::MISSION_ITEM_INT(it)
    }

    /// The vehicle's replies to one message from the GCS.
    pub fn handle(&mut self, now: Millis, msg: &MavMessage) -> Vec<MavMessage> {
        let mut replies = Vec::new();
        match msg {
            MavMessage::MISSION_COUNT(d) => {
                self.last_recv = now;
                match &self.incoming {
                    Some((_, buf)) if buf.is_empty() => {
                        // "Our MISSION_REQUEST was lost, try again."
                        self.last_sent = now;
                        replies.push(self.request(0));
                    }
                    Some(_) => replies.push(self.ack(MavMissionResult::MAV_MISSION_ERROR, 0)),
                    None if d.count == 0 => {
                        self.mission.clear();
                        self.opaque_id += 1;
                        self.last_upload_end = Some(0);
                        replies
                            .push(self.ack(MavMissionResult::MAV_MISSION_ACCEPTED, self.opaque_id));
                    }
                    None => {
                        self.sending = None;
                        self.incoming = Some((d.count, Vec::new()));
                        self.last_upload_end = None;
                        self.last_sent = now;
                        replies.push(self.request(0));
                    }
                }
            }
            MavMessage::MISSION_ITEM_INT(d) => {
                self.seen_item_int = true;
                self.last_recv = now;
                let Some((count, buf)) = &mut self.incoming else {
                    if self.last_upload_end == Some(d.seq + 1) {
                        // "The GCS did not receive the last ack."
                        replies
                            .push(self.ack(MavMissionResult::MAV_MISSION_ACCEPTED, self.opaque_id));
                    } else {
                        replies.push(self.ack(MavMissionResult::MAV_MISSION_ERROR, 0));
                    }
                    return self.with_telemetry(replies);
                };
                if usize::from(d.seq) != buf.len() {
                    return self.with_telemetry(replies); // ignored
                }
                if !is_positional_command(d.command as u16) && is_global_frame(d.frame as u8) {
                    self.incoming = None;
                    replies.push(self.ack(MavMissionResult::MAV_MISSION_UNSUPPORTED, 0));
                    return self.with_telemetry(replies);
                }
                buf.push(d.clone());
                if buf.len() < usize::from(*count) {
                    let next = buf.len() as u16;
                    self.last_sent = now;
                    replies.push(self.request(next));
                } else {
                    let (count, buf) = self.incoming.take().unwrap();
                    if let Some(r) = self.reject_with {
                        replies.push(self.ack(r, 0));
                    } else {
                        self.mission = buf;
                        self.opaque_id += 1;
                        self.last_upload_end = Some(count);
                        replies
                            .push(self.ack(MavMissionResult::MAV_MISSION_ACCEPTED, self.opaque_id));
                    }
                }
            }
            MavMessage::MISSION_REQUEST_LIST(_) if self.incoming.is_none() => {
                self.last_recv = now;
                self.sending = Some(0);
                replies.push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: self.mission.len() as u16,
                    target_system: self.gcs.system_id,
                    target_component: self.gcs.component_id,
                    mission_type: MISSION,
                    opaque_id: self.opaque_id,
                }));
            }
            MavMessage::MISSION_REQUEST_INT(d) => {
                if let Some(next) = self.sending {
                    self.last_recv = now;
                    let count = self.mission.len() as u16;
                    if d.seq == next && next < count {
                        self.sending = Some(next + 1);
                        replies.push(self.item_for_gcs(d.seq));
                    } else if d.seq + 1 == next {
                        replies.push(self.item_for_gcs(d.seq));
                    } else {
                        self.sending = None;
                        replies.push(self.ack(MavMissionResult::MAV_MISSION_ERROR, 0));
                    }
                }
            }
            MavMessage::MISSION_ACK(_) => {
                self.sending = None;
            }
            MavMessage::COMMAND_LONG(d) => {
                if let Some(result) = self.command_result {
                    replies.push(command_ack(d.command, result));
                }
                if d.command == MavCmd::MAV_CMD_REQUEST_MESSAGE
                    && d.param1 == 242.0
                    && let Some(h) = &self.home
                {
                    replies.push(MavMessage::HOME_POSITION(h.clone()));
                }
            }
            MavMessage::PARAM_REQUEST_READ(d) => {
                let name = d.param_id.to_str().unwrap_or_default();
                if let Some(i) = self.params.iter().position(|(n, _)| *n == name) {
                    replies.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                        param_value: self.params[i].1,
                        param_count: self.params.len() as u16,
                        param_index: i as u16,
                        param_id: name.into(),
                        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                    }));
                }
            }
            MavMessage::COMMAND_INT(d) => {
                if let Some(result) = self.command_result {
                    replies.push(command_ack(d.command, result));
                }
            }
            _ => {}
        }
        self.with_telemetry(replies)
    }

    /// Puts telemetry before the replies when `chatty`.
    fn with_telemetry(&self, replies: Vec<MavMessage>) -> Vec<MavMessage> {
        if !self.chatty || replies.is_empty() {
            return replies;
        }
        let mut all = vec![
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA::default()),
        ];
        all.extend(replies);
        all
    }
}

pub(crate) fn command_ack(
    command: mavlink::dialects::common::MavCmd,
    result: MavResult,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        target_system: GCS.system_id,
        target_component: GCS.component_id,
        ..Default::default()
    })
}

/// What happens to one vehicle reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Fault {
    Deliver,
    Drop,
    Duplicate,
}

/// The common shape of the machines, for the driver.
pub(crate) trait Machine {
    type Out;
    fn on_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        out: &mut Outbox,
    ) -> Option<Self::Out>;
    fn on_tick(&mut self, now: Millis, out: &mut Outbox) -> Option<Self::Out>;
    fn deadline(&self) -> Option<Millis>;
}

macro_rules! machine {
    ($t:ty, $o:ty) => {
        impl Machine for $t {
            type Out = $o;
            fn on_message(
                &mut self,
                now: Millis,
                from: Peer,
                msg: &MavMessage,
                out: &mut Outbox,
            ) -> Option<$o> {
                <$t>::on_message(self, now, from, msg, out)
            }
            fn on_tick(&mut self, now: Millis, out: &mut Outbox) -> Option<$o> {
                <$t>::on_tick(self, now, out)
            }
            fn deadline(&self) -> Option<Millis> {
                <$t>::deadline(self)
            }
        }
    };
}
machine!(MissionUpload, Result<UploadedMission, UploadError>);
machine!(MissionDownload, Result<DownloadedMission, DownloadError>);
machine!(CommandSender, CommandOutcome);

/// Runs `m` (whose first messages are in `out`) against `vehicle` until it
/// finishes. Every vehicle reply goes through `fault`; each delivered
/// message advances the clock by 1 ms, and when nothing is in flight the
/// clock jumps to the machine's deadline. Returns the outcome and how many
/// messages the machine sent.
pub(crate) fn drive<M: Machine>(
    m: &mut M,
    out: &mut Outbox,
    vehicle: &mut FakeVehicle,
    now: &mut Millis,
    fault: &mut dyn FnMut() -> Fault,
) -> (M::Out, usize) {
    let mut inbox: VecDeque<MavMessage> = VecDeque::new();
    let mut sent = 0;
    for _ in 0..1_000_000 {
        let mut replies = Vec::new();
        for o in out.drain() {
            sent += 1;
            assert_eq!(
                (o.target_system, o.target_component),
                (vehicle.me.system_id, vehicle.me.component_id)
            );
            replies.extend(vehicle.handle(*now, &o.msg));
        }
        if inbox.is_empty() && replies.is_empty() {
            // Nothing in flight: time passes until someone's timeout.
            let d = super::earliest(m.deadline(), vehicle.deadline())
                .expect("a running machine has a deadline");
            *now = d.max(*now);
            replies.extend(vehicle.tick(*now));
        }
        for reply in replies {
            match fault() {
                Fault::Deliver => inbox.push_back(reply),
                Fault::Drop => {}
                Fault::Duplicate => {
                    inbox.push_back(reply.clone());
                    inbox.push_back(reply);
                }
            }
        }
        let result = if let Some(msg) = inbox.pop_front() {
            *now += 1;
            m.on_message(*now, vehicle.me, &msg, out)
        } else if m.deadline().is_some_and(|d| d <= *now) {
            m.on_tick(*now, out)
        } else {
            None
        };
        if let Some(r) = result {
            // The vehicle still gets the last messages (a final ACK).
            for o in out.drain() {
                sent += 1;
                vehicle.handle(*now, &o.msg);
            }
            assert!(m.deadline().is_none(), "finished machine keeps a deadline");
            return (r, sent);
        }
    }
    panic!("machine did not finish");
}

pub(crate) fn no_faults() -> impl FnMut() -> Fault {
    || Fault::Deliver
}

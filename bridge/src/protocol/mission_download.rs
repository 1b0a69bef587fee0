//! Reading the mission stored on one vehicle (MAVLink mission protocol,
//! download direction), with PX4's timeouts and retries.
//!
//! MISSION_REQUEST_LIST -> MISSION_COUNT(n) -> MISSION_REQUEST_INT(0..n) ->
//! MISSION_ITEM_INT each -> our MISSION_ACK(ACCEPTED).

// The legacy MISSION_ITEM / MISSION_REQUEST are deprecated in the dialect
// but still part of PX4's protocol on a fresh link.
#![allow(deprecated)]

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MavMessage,
    MavMissionResult, MavMissionType,
};
use shared_types::MissionItem;
use tracing::{debug, warn};

use super::convert::{from_mission_item, from_mission_item_int};
use super::{Millis, Outbox, Peer, is_for};

/// How long to wait for MISSION_COUNT before asking again (PX4's default
/// protocol timeout).
pub const COUNT_TIMEOUT_MS: Millis = 1500;
/// How long to wait for one item before requesting it again (PX4's
/// per-item timeout).
pub const ITEM_TIMEOUT_MS: Millis = 250;
/// Retries per step (count, or one item) before giving up.
pub const MAX_RETRIES: u8 = 5;

/// Which step a download was at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DownloadStage {
    /// Waiting for MISSION_COUNT.
    Count,
    /// Waiting for the item with this seq.
    Item(u16),
}

/// Why a download failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DownloadError {
    /// The vehicle did not answer a step even after `retries` re-sends.
    #[error("mission download timed out at {stage:?} after {retries} retries")]
    Timeout { stage: DownloadStage, retries: u8 },
    /// The vehicle aborted the transfer with this MISSION_ACK type.
    #[error("vehicle aborted the mission download: {0:?}")]
    Nack(MavMissionResult),
    /// The download was cancelled by the caller.
    #[error("mission download cancelled")]
    Cancelled,
}

/// A complete mission read from a vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct DownloadedMission {
    /// The items, seq 0, 1, ... in order.
    pub items: Vec<MissionItem>,
    /// The vehicle's id of this stored mission (MISSION_COUNT `opaque_id`),
    /// if it sent one: it changes whenever the stored mission changes.
    pub opaque_id: Option<u32>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    WaitCount,
    WaitItem { count: u16, next: u16 },
    Finished,
}

/// Download of the mission of one vehicle. See [`super`] for how machines
/// are driven.
#[derive(Debug, Clone)]
pub struct MissionDownload {
    target: Peer,
    local: Option<Peer>,
    state: State,
    retries: u8,
    deadline: Millis,
    items: Vec<MissionItem>,
    received: usize,
    count: Option<u16>,
    opaque_id: Option<u32>,
}

type Step = Option<Result<DownloadedMission, DownloadError>>;

impl MissionDownload {
    /// Starts a download from `target` (sends MISSION_REQUEST_LIST).
    pub fn new(target: Peer, now: Millis, out: &mut Outbox) -> Self {
        let dl = MissionDownload {
            target,
            local: None,
            state: State::WaitCount,
            retries: 0,
            deadline: now.saturating_add(COUNT_TIMEOUT_MS),
            items: Vec::new(),
            received: 0,
            count: None,
            opaque_id: None,
        };
        dl.send_request(out);
        dl
    }

    /// Also ignores messages addressed to anyone but `local` (our own
    /// system and component), for links shared with another ground station.
    pub fn with_local(mut self, local: Peer) -> Self {
        self.local = Some(local);
        self
    }

    /// The vehicle this download talks to.
    pub fn target(&self) -> Peer {
        self.target
    }

    /// Items received so far and the announced count (once known).
    pub fn progress(&self) -> (usize, Option<u16>) {
        (self.received, self.count)
    }

    /// Whether the download has ended (successfully or not).
    pub fn is_finished(&self) -> bool {
        self.state == State::Finished
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        (!self.is_finished()).then_some(self.deadline)
    }

    /// Feeds one received message. Messages from other systems or
    /// components, other mission types and telemetry are ignored.
    pub fn on_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        out: &mut Outbox,
    ) -> Step {
        if self.is_finished() || !self.target.matches(from) || !is_for(self.local, msg) {
            return None;
        }
        const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
        match msg {
            MavMessage::MISSION_COUNT(d) if d.mission_type == MISSION => {
                if self.state != State::WaitCount {
                    // A late answer to a re-sent request list.
                    return None;
                }
                self.opaque_id = (d.opaque_id != 0).then_some(d.opaque_id);
                self.count = Some(d.count);
                debug!(
                    target_system = self.target.system_id,
                    count = d.count,
                    "mission count"
                );
                if d.count == 0 {
                    return self.finish_ok(out);
                }
                self.items.reserve(usize::from(d.count));
                self.state = State::WaitItem {
                    count: d.count,
                    next: 0,
                };
                self.retries = 0;
                self.deadline = now.saturating_add(ITEM_TIMEOUT_MS);
                self.send_request(out);
                None
            }
            MavMessage::MISSION_ITEM_INT(d) if d.mission_type == MISSION => {
                self.on_item(now, from_mission_item_int(d), out)
            }
            MavMessage::MISSION_ITEM(d) if d.mission_type == MISSION => {
                self.on_item(now, from_mission_item(d), out)
            }
            MavMessage::MISSION_ACK(d)
                if d.mission_type == MISSION
                    && d.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED =>
            {
                warn!(target_system = self.target.system_id, result = ?d.mavtype, "mission download refused");
                self.state = State::Finished;
                Some(Err(DownloadError::Nack(d.mavtype)))
            }
            _ => None,
        }
    }

    fn on_item(&mut self, now: Millis, item: MissionItem, out: &mut Outbox) -> Step {
        let State::WaitItem { count, next } = self.state else {
            return None;
        };
        if item.seq < next {
            // Duplicate of an item we have: answering it would double the
            // traffic for every later item.
            return None;
        }
        if item.seq > next {
            // Out of order: ask for the one we need. The deadline stays, so a
            // vehicle that never sends it still times out.
            debug!(expected = next, got = item.seq, "out-of-order mission item");
            self.send_request(out);
            return None;
        }
        self.items.push(item);
        self.received += 1;
        let next = next + 1;
        if next == count {
            return self.finish_ok(out);
        }
        self.state = State::WaitItem { count, next };
        self.retries = 0;
        self.deadline = now.saturating_add(ITEM_TIMEOUT_MS);
        self.send_request(out);
        None
    }

    /// Acts on an expired timeout: re-sends the pending request, or fails
    /// with [`DownloadError::Timeout`] once the retries are used up (and
    /// tells the vehicle the transfer is cancelled).
    pub fn on_tick(&mut self, now: Millis, out: &mut Outbox) -> Step {
        if self.is_finished() || now < self.deadline {
            return None;
        }
        let stage = match self.state {
            State::WaitCount => DownloadStage::Count,
            State::WaitItem { next, .. } => DownloadStage::Item(next),
            State::Finished => return None,
        };
        if self.retries >= MAX_RETRIES {
            warn!(
                target_system = self.target.system_id,
                ?stage,
                "mission download timed out"
            );
            self.send_ack(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED, out);
            self.state = State::Finished;
            return Some(Err(DownloadError::Timeout {
                stage,
                retries: self.retries,
            }));
        }
        self.retries += 1;
        debug!(?stage, retry = self.retries, "mission download retry");
        self.deadline = now.saturating_add(match stage {
            DownloadStage::Count => COUNT_TIMEOUT_MS,
            DownloadStage::Item(_) => ITEM_TIMEOUT_MS,
        });
        self.send_request(out);
        None
    }

    /// Abandons the download, telling the vehicle.
    pub fn cancel(&mut self, out: &mut Outbox) -> Step {
        if self.is_finished() {
            return None;
        }
        self.send_ack(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED, out);
        self.state = State::Finished;
        Some(Err(DownloadError::Cancelled))
    }

    fn finish_ok(&mut self, out: &mut Outbox) -> Step {
        self.send_ack(MavMissionResult::MAV_MISSION_ACCEPTED, out);
        self.state = State::Finished;
        Some(Ok(DownloadedMission {
            items: std::mem::take(&mut self.items),
            opaque_id: self.opaque_id,
        }))
    }

    fn send_request(&self, out: &mut Outbox) {
        let t = self.target;
        let msg = match self.state {
            State::WaitCount => MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                target_system: t.system_id,
                target_component: t.component_id,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            }),
            State::WaitItem { next, .. } => {
                MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq: next,
                    target_system: t.system_id,
                    target_component: t.component_id,
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                })
            }
            State::Finished => return,
        };
        out.push(t, msg);
    }

    fn send_ack(&self, result: MavMissionResult, out: &mut Outbox) {
        let t = self.target;
        out.push(
            t,
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: t.system_id,
                target_component: t.component_id,
                mavtype: result,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                opaque_id: 0,
            }),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::convert::to_mission_item_int;
    use crate::protocol::testing::{
        FakeVehicle, GCS, VEHICLE, drive, item, no_faults, quantised, same_items,
    };
    use mavlink::dialects::common::{HEARTBEAT_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA};

    fn mission(n: u16) -> Vec<MissionItem> {
        (0..n)
            .map(|i| {
                let lat = 49.72 + f64::from(i) * 1e-4;
                item(i, 6, 16, [0.0, 0.0, 0.0, f64::NAN, lat, 13.36, 50.0])
            })
            .collect()
    }

    fn wire(items: &[MissionItem]) -> Vec<MISSION_ITEM_INT_DATA> {
        items
            .iter()
            .map(|it| to_mission_item_int(it, GCS.system_id, GCS.component_id).unwrap())
            .collect()
    }

    fn count(n: u16, opaque_id: u32) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            opaque_id,
            ..Default::default()
        })
    }

    fn requested(out: &mut Outbox) -> Vec<u16> {
        out.drain()
            .filter_map(|o| match o.msg {
                MavMessage::MISSION_REQUEST_INT(d) => Some(d.seq),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn happy_path_with_telemetry_interleaved() {
        let items = mission(5);
        let mut v = FakeVehicle::new();
        v.mission = wire(&items);
        v.chatty = true;
        let mut out = Outbox::new();
        let mut now = 10_000;
        let mut dl = MissionDownload::new(VEHICLE, now, &mut out);
        assert!(matches!(
            out.as_slice()[0].msg,
            MavMessage::MISSION_REQUEST_LIST(_)
        ));
        let (r, sent) = drive(&mut dl, &mut out, &mut v, &mut now, &mut no_faults());
        let got = r.unwrap();
        assert_eq!(got.opaque_id, Some(0x1000));
        let want: Vec<_> = items.iter().map(quantised).collect();
        assert!(same_items(&got.items, &want), "{:?}", got.items);
        // list, 5 requests, final ack
        assert_eq!(sent, 7);
        assert!(dl.is_finished());
        assert_eq!(dl.deadline(), None);
        assert_eq!(dl.progress(), (5, Some(5)));
    }

    #[test]
    fn final_ack_is_accepted() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        out.drain();
        assert_eq!(dl.on_message(1, VEHICLE, &count(1, 7), &mut out), None);
        assert_eq!(requested(&mut out), vec![0]);
        let it = MavMessage::MISSION_ITEM_INT(wire(&mission(1))[0].clone());
        let r = dl.on_message(2, VEHICLE, &it, &mut out).unwrap().unwrap();
        assert_eq!(r.items.len(), 1);
        assert_eq!(r.opaque_id, Some(7));
        match &out.as_slice()[0].msg {
            MavMessage::MISSION_ACK(a) => {
                assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
                assert_eq!(a.mission_type, MavMissionType::MAV_MISSION_TYPE_MISSION);
            }
            m => panic!("{m:?}"),
        }
        // Inert afterwards.
        assert_eq!(dl.on_message(3, VEHICLE, &it, &mut Outbox::new()), None);
        assert_eq!(dl.on_tick(100_000, &mut Outbox::new()), None);
    }

    #[test]
    fn empty_mission() {
        let mut v = FakeVehicle::new();
        let mut out = Outbox::new();
        let mut now = 0;
        let mut dl = MissionDownload::new(VEHICLE, now, &mut out);
        let (r, sent) = drive(&mut dl, &mut out, &mut v, &mut now, &mut no_faults());
        let r = r.unwrap();
        assert!(r.items.is_empty());
        assert_eq!(sent, 2, "request list and ack");
        assert_eq!(dl.progress(), (0, Some(0)));
    }

    #[test]
    fn out_of_order_and_duplicate_items() {
        let items = wire(&mission(4));
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        out.drain();
        dl.on_message(1, VEHICLE, &count(4, 0), &mut out);
        assert_eq!(requested(&mut out), vec![0]);
        let msg = |i: usize| MavMessage::MISSION_ITEM_INT(items[i].clone());
        // Item 2 before 0: re-request 0, not an error.
        assert_eq!(dl.on_message(2, VEHICLE, &msg(2), &mut out), None);
        assert_eq!(requested(&mut out), vec![0]);
        assert_eq!(dl.on_message(3, VEHICLE, &msg(0), &mut out), None);
        assert_eq!(requested(&mut out), vec![1]);
        // Duplicate of 0: ignored.
        assert_eq!(dl.on_message(4, VEHICLE, &msg(0), &mut out), None);
        assert!(out.is_empty());
        dl.on_message(5, VEHICLE, &msg(1), &mut out);
        dl.on_message(6, VEHICLE, &msg(1), &mut out);
        dl.on_message(7, VEHICLE, &msg(2), &mut out);
        assert_eq!(requested(&mut out), vec![2, 3]);
        assert_eq!(dl.progress(), (3, Some(4)));
        let r = dl
            .on_message(8, VEHICLE, &msg(3), &mut out)
            .unwrap()
            .unwrap();
        let seqs: Vec<u16> = r.items.iter().map(|i| i.seq).collect();
        assert_eq!(seqs, vec![0, 1, 2, 3]);
    }

    #[test]
    fn legacy_item_accepted() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        dl.on_message(1, VEHICLE, &count(1, 0), &mut out);
        let legacy = MavMessage::MISSION_ITEM(mavlink::dialects::common::MISSION_ITEM_DATA {
            seq: 0,
            x: 49.5,
            y: 13.5,
            z: 40.0,
            frame: mavlink::dialects::common::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            ..Default::default()
        });
        let r = dl
            .on_message(2, VEHICLE, &legacy, &mut out)
            .unwrap()
            .unwrap();
        assert_eq!((r.items[0].lat(), r.items[0].lon()), (49.5, 13.5));
        assert_eq!(r.opaque_id, None);
    }

    #[test]
    fn ignores_other_systems_components_and_mission_types() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        out.drain();
        let other_sys = Peer::autopilot(2);
        let other_comp = Peer {
            system_id: 1,
            component_id: 154,
        };
        assert_eq!(dl.on_message(1, other_sys, &count(0, 0), &mut out), None);
        assert_eq!(dl.on_message(1, other_comp, &count(0, 0), &mut out), None);
        let fence = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 0,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        });
        assert_eq!(dl.on_message(1, VEHICLE, &fence, &mut out), None);
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert_eq!(dl.on_message(1, VEHICLE, &hb, &mut out), None);
        assert!(out.is_empty());
        assert!(!dl.is_finished());
        assert!(matches!(
            dl.on_message(2, VEHICLE, &count(0, 0), &mut out),
            Some(Ok(_))
        ));
    }

    #[test]
    fn with_local_ignores_answers_to_another_gcs() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out).with_local(GCS);
        let to = |system: u8| {
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                target_system: system,
                target_component: GCS.component_id,
                ..Default::default()
            })
        };
        assert_eq!(dl.on_message(1, VEHICLE, &to(254), &mut out), None);
        assert!(!dl.is_finished());
        assert!(
            dl.on_message(2, VEHICLE, &to(GCS.system_id), &mut out)
                .is_some()
        );
        // Broadcast (0) is accepted too.
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out).with_local(GCS);
        assert!(dl.on_message(2, VEHICLE, &to(0), &mut out).is_some());
    }

    #[test]
    fn count_timeout_retries_five_times() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 1000, &mut out);
        out.drain();
        assert_eq!(dl.deadline(), Some(2500));
        assert_eq!(dl.on_tick(2499, &mut out), None);
        assert!(out.is_empty());
        let mut now = 2500;
        for retry in 1..=5 {
            assert_eq!(dl.on_tick(now, &mut out), None);
            let sent: Vec<_> = out.drain().collect();
            assert_eq!(sent.len(), 1, "retry {retry}");
            assert!(matches!(sent[0].msg, MavMessage::MISSION_REQUEST_LIST(_)));
            now += COUNT_TIMEOUT_MS;
            assert_eq!(dl.deadline(), Some(now));
        }
        let r = dl.on_tick(now, &mut out).unwrap();
        assert_eq!(
            r,
            Err(DownloadError::Timeout {
                stage: DownloadStage::Count,
                retries: 5
            })
        );
        // The vehicle is told the transfer is over.
        assert!(matches!(&out.as_slice()[0].msg, MavMessage::MISSION_ACK(a)
            if a.mavtype == MavMissionResult::MAV_MISSION_OPERATION_CANCELLED));
    }

    #[test]
    fn item_timeout_re_requests_then_fails() {
        let items = wire(&mission(3));
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        dl.on_message(10, VEHICLE, &count(3, 0), &mut out);
        dl.on_message(
            20,
            VEHICLE,
            &MavMessage::MISSION_ITEM_INT(items[0].clone()),
            &mut out,
        );
        out.drain();
        assert_eq!(dl.deadline(), Some(20 + ITEM_TIMEOUT_MS));
        let mut now = 20;
        for _ in 0..5 {
            now += ITEM_TIMEOUT_MS;
            assert_eq!(dl.on_tick(now, &mut out), None);
            assert_eq!(requested(&mut out), vec![1]);
        }
        // A late item 1 resets the retries for item 2.
        dl.on_message(
            now + 1,
            VEHICLE,
            &MavMessage::MISSION_ITEM_INT(items[1].clone()),
            &mut out,
        );
        assert_eq!(requested(&mut out), vec![2]);
        now += 1;
        for _ in 0..5 {
            now += ITEM_TIMEOUT_MS;
            dl.on_tick(now, &mut out);
        }
        assert_eq!(requested(&mut out), vec![2; 5]);
        now += ITEM_TIMEOUT_MS;
        assert_eq!(
            dl.on_tick(now, &mut out),
            Some(Err(DownloadError::Timeout {
                stage: DownloadStage::Item(2),
                retries: 5
            }))
        );
    }

    #[test]
    fn nack_from_vehicle() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        let nack = MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            mavtype: MavMissionResult::MAV_MISSION_DENIED,
            ..Default::default()
        });
        assert_eq!(
            dl.on_message(1, VEHICLE, &nack, &mut out),
            Some(Err(DownloadError::Nack(
                MavMissionResult::MAV_MISSION_DENIED
            )))
        );
    }

    #[test]
    fn cancel_tells_vehicle() {
        let mut out = Outbox::new();
        let mut dl = MissionDownload::new(VEHICLE, 0, &mut out);
        out.drain();
        assert_eq!(dl.cancel(&mut out), Some(Err(DownloadError::Cancelled)));
        assert_eq!(out.len(), 1);
        assert_eq!(dl.cancel(&mut out), None);
    }
}

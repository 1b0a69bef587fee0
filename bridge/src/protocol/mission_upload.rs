//! Writing a mission to one vehicle (MAVLink mission protocol, upload
//! direction), with PX4's quirks and timeouts.
//!
//! MISSION_COUNT(n) -> the vehicle pulls each item with MISSION_REQUEST_INT
//! (or, on a fresh PX4 link, the legacy MISSION_REQUEST) -> MISSION_ITEM_INT
//! -> the vehicle's MISSION_ACK. A NACK leaves the vehicle's old mission in
//! place.
//!
//! **Frame policy: fix, don't refuse.** PX4 rejects a whole upload (ACK
//! MAV_MISSION_UNSUPPORTED) when a non-positional item (RETURN_TO_LAUNCH,
//! DO_*, camera commands...) is in a global frame, as some planning tools
//! write them. Such items carry no position, so their frame is rewritten to
//! MAV_FRAME_MISSION before encoding, their params kept (x/y are then sent
//! as plain integers, which is what MAVLink defines for that frame); the
//! fixed seqs are reported ([`MissionUpload::fixed_items`],
//! [`UploadedMission::fixed_items`]) and logged. Everything else that cannot
//! be encoded is refused before anything is sent.
//!
//! **Retries.** Before the first request, silence re-sends MISSION_COUNT
//! (PX4 then repeats its request for seq 0). After it, a COUNT would be
//! answered with MISSION_ERROR ("busy"), so the last item served is re-sent
//! instead: PX4 re-acks a repeated last item when our ACK was lost, and
//! re-requests lost items by itself meanwhile.

// The legacy MISSION_ITEM / MISSION_REQUEST are deprecated in the dialect
// but still part of PX4's protocol on a fresh link.
#![allow(deprecated)]

use mavlink::dialects::common::{
    MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavMessage, MavMissionResult, MavMissionType,
};
use shared_types::{MavFrame, MissionItem};
use tracing::{debug, warn};

use super::convert::{ConvertError, to_mission_item_int};
use super::{Millis, Outbox, Peer, is_for};

/// How long to wait for the vehicle's next request (or ACK) before sending
/// MISSION_COUNT (before the first request) or the last item served
/// (after it) again; PX4's protocol timeout.
pub const REQUEST_TIMEOUT_MS: Millis = 1500;
/// Re-sends without progress (a first request for an item) before giving up.
pub const MAX_RETRIES: u8 = 5;

/// Commands that may carry a position and so keep their frame; every other
/// command is non-positional and belongs in MAV_FRAME_MISSION. The list is
/// the planner's route commands plus what PX4's mission parser accepts in a
/// global frame: NAV_ROI, DO_SET_ROI_LOCATION, DO_SET_ROI, CONDITION_GATE,
/// fence and rally points. (DO_LAND_START is MAV_FRAME_MISSION for PX4.)
pub fn is_positional_command(command: u16) -> bool {
    shared_types::MavCmd::ROUTE.contains(&command)
        || matches!(command, 80 | 195 | 201 | 4501 | 5000..=5004 | 5100)
}

/// Rewrites the frame of non-positional items to MAV_FRAME_MISSION; returns
/// the seqs it changed.
pub fn fix_frames(items: &mut [MissionItem]) -> Vec<u16> {
    let mut fixed = Vec::new();
    for item in items.iter_mut() {
        if !is_positional_command(item.command) && item.frame != MavFrame::MISSION {
            warn!(
                seq = item.seq,
                command = item.command,
                frame = item.frame,
                "non-positional mission item moved to MAV_FRAME_MISSION (PX4 rejects it otherwise)"
            );
            item.frame = MavFrame::MISSION;
            fixed.push(item.seq);
        }
    }
    fixed
}

/// Which step an upload was at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UploadStage {
    /// MISSION_COUNT sent, no request seen yet.
    FirstRequest,
    /// Serving items; this many distinct items were requested so far.
    Items { served: u16 },
    /// Every item served, waiting for MISSION_ACK.
    Ack,
}

/// Why an upload failed (or was refused before it started).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UploadError {
    /// An item cannot be encoded; nothing was sent.
    #[error("mission not sent: {0}")]
    Invalid(#[from] ConvertError),
    /// Items must be numbered 0, 1, 2, ... in order; nothing was sent.
    #[error("mission not sent: item at index {index} has seq {seq}")]
    Sequence { index: usize, seq: u16 },
    /// More items than MISSION_COUNT can announce; nothing was sent.
    #[error("mission not sent: {0} items, at most 65535")]
    TooMany(usize),
    /// The vehicle refused the mission (it keeps its old one).
    #[error("vehicle refused the mission: {0:?}")]
    Nack(MavMissionResult),
    /// No progress even after `retries` re-sends.
    #[error("mission upload timed out at {stage:?} after {retries} retries")]
    Timeout { stage: UploadStage, retries: u8 },
}

/// A mission the vehicle accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct UploadedMission {
    /// The vehicle's id of the new stored mission (MISSION_ACK `opaque_id`),
    /// if it sent one.
    pub opaque_id: Option<u32>,
    /// Seqs whose frame was rewritten to MAV_FRAME_MISSION.
    pub fixed_items: Vec<u16>,
}

/// Upload of a mission to one vehicle. See [`super`] for how machines are
/// driven.
#[derive(Debug, Clone)]
pub struct MissionUpload {
    target: Peer,
    local: Option<Peer>,
    items: Vec<MissionItem>,
    wire: Vec<MISSION_ITEM_INT_DATA>,
    fixed: Vec<u16>,
    served: Vec<bool>,
    served_count: u16,
    last_served: Option<u16>,
    retries: u8,
    deadline: Millis,
    finished: bool,
}

type Step = Option<Result<UploadedMission, UploadError>>;

impl MissionUpload {
    /// Validates and encodes `items` (fixing frames, see the module doc),
    /// then starts the upload by sending MISSION_COUNT. On `Err` nothing
    /// was sent.
    pub fn new(
        target: Peer,
        mut items: Vec<MissionItem>,
        now: Millis,
        out: &mut Outbox,
    ) -> Result<Self, UploadError> {
        if items.len() > usize::from(u16::MAX) {
            return Err(UploadError::TooMany(items.len()));
        }
        if let Some((index, it)) = items
            .iter()
            .enumerate()
            .find(|(i, it)| usize::from(it.seq) != *i)
        {
            return Err(UploadError::Sequence { index, seq: it.seq });
        }
        let fixed = fix_frames(&mut items);
        let wire = items
            .iter()
            .map(|it| to_mission_item_int(it, target.system_id, target.component_id))
            .collect::<Result<Vec<_>, _>>()?;
        let up = MissionUpload {
            target,
            local: None,
            served: vec![false; items.len()],
            items,
            wire,
            fixed,
            served_count: 0,
            last_served: None,
            retries: 0,
            deadline: now.saturating_add(REQUEST_TIMEOUT_MS),
            finished: false,
        };
        up.send_count(out);
        Ok(up)
    }

    /// Also ignores messages addressed to anyone but `local` (our own
    /// system and component), for links shared with another ground station.
    pub fn with_local(mut self, local: Peer) -> Self {
        self.local = Some(local);
        self
    }

    /// The vehicle this upload talks to.
    pub fn target(&self) -> Peer {
        self.target
    }

    /// The items as sent (after frame fixing): the copy to keep for a later
    /// re-upload or comparison.
    pub fn items(&self) -> &[MissionItem] {
        &self.items
    }

    /// Seqs whose frame was rewritten to MAV_FRAME_MISSION.
    pub fn fixed_items(&self) -> &[u16] {
        &self.fixed
    }

    /// Whether the upload has ended (successfully or not).
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Where the upload is.
    pub fn stage(&self) -> UploadStage {
        if self.served_count == 0 && !self.wire.is_empty() {
            UploadStage::FirstRequest
        } else if usize::from(self.served_count) < self.wire.len() {
            UploadStage::Items {
                served: self.served_count,
            }
        } else {
            UploadStage::Ack
        }
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        (!self.finished).then_some(self.deadline)
    }

    /// Feeds one received message. Requests are answered every time they
    /// come (the vehicle repeats them when our item was lost).
    pub fn on_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        out: &mut Outbox,
    ) -> Step {
        if self.finished || !self.target.matches(from) || !is_for(self.local, msg) {
            return None;
        }
        const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
        match msg {
            MavMessage::MISSION_REQUEST_INT(d) if d.mission_type == MISSION => {
                self.serve(now, d.seq, out);
                None
            }
            MavMessage::MISSION_REQUEST(d) if d.mission_type == MISSION => {
                self.serve(now, d.seq, out);
                None
            }
            MavMessage::MISSION_ACK(d) if d.mission_type == MISSION => {
                if d.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED {
                    if self.stage() != UploadStage::Ack {
                        // Not an answer to this mission (nothing like all of
                        // it was asked for): a stale ACK.
                        debug!(stage = ?self.stage(), "ignoring early mission ACK");
                        return None;
                    }
                    self.finished = true;
                    debug!(target_system = self.target.system_id, "mission accepted");
                    Some(Ok(UploadedMission {
                        opaque_id: (d.opaque_id != 0).then_some(d.opaque_id),
                        fixed_items: self.fixed.clone(),
                    }))
                } else {
                    warn!(target_system = self.target.system_id, result = ?d.mavtype, "mission refused");
                    self.finished = true;
                    Some(Err(UploadError::Nack(d.mavtype)))
                }
            }
            _ => None,
        }
    }

    fn serve(&mut self, now: Millis, seq: u16, out: &mut Outbox) {
        let Some(item) = self.wire.get(usize::from(seq)) else {
            warn!(
                seq,
                count = self.wire.len(),
                "vehicle requested an item beyond the mission"
            );
            return;
        };
        out.push(self.target, MavMessage::MISSION_ITEM_INT(item.clone()));
        self.last_served = Some(seq);
        // Any request shows the vehicle is still in the transfer, so the
        // timeout restarts; but only a first request for an item is progress
        // and refills the retries, else a link that keeps losing the same
        // reply would restart the transfer forever.
        if !std::mem::replace(&mut self.served[usize::from(seq)], true) {
            self.served_count += 1;
            self.retries = 0;
        }
        self.deadline = now.saturating_add(REQUEST_TIMEOUT_MS);
    }

    /// Acts on an expired timeout: sends MISSION_COUNT again while no request
    /// came, afterwards the last item served; fails with
    /// [`UploadError::Timeout`] once the retries are used up.
    pub fn on_tick(&mut self, now: Millis, out: &mut Outbox) -> Step {
        if self.finished || now < self.deadline {
            return None;
        }
        if self.retries >= MAX_RETRIES {
            warn!(target_system = self.target.system_id, stage = ?self.stage(), "mission upload timed out");
            self.finished = true;
            return Some(Err(UploadError::Timeout {
                stage: self.stage(),
                retries: self.retries,
            }));
        }
        self.retries += 1;
        debug!(stage = ?self.stage(), retry = self.retries, "mission upload retry");
        self.deadline = now.saturating_add(REQUEST_TIMEOUT_MS);
        match self.last_served {
            // PX4 answers a MISSION_COUNT during a transfer with MISSION_ERROR
            // ("busy"), so once the vehicle has asked for an item the count
            // is not repeated: the last item served goes again. When only
            // the ACK is missing, PX4 then repeats its ACK (as it does for
            // QGroundControl); mid-transfer it ignores the item but it keeps
            // the transfer alive while PX4 re-requests on its own.
            Some(seq) => out.push(
                self.target,
                MavMessage::MISSION_ITEM_INT(self.wire[usize::from(seq)].clone()),
            ),
            None => self.send_count(out),
        }
        None
    }

    fn send_count(&self, out: &mut Outbox) {
        let t = self.target;
        out.push(
            t,
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: self.wire.len() as u16,
                target_system: t.system_id,
                target_component: t.component_id,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                opaque_id: 0,
            }),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::convert::from_mission_item_int;
    use crate::protocol::testing::{
        FakeVehicle, VEHICLE, drive, item, no_faults, quantised, same_items,
    };
    use mavlink::dialects::common::{
        MISSION_ACK_DATA, MISSION_REQUEST_DATA, MISSION_REQUEST_INT_DATA,
    };

    fn survey() -> Vec<MissionItem> {
        let n = f64::NAN;
        vec![
            item(0, 6, 22, [0.0, 0.0, 0.0, n, 49.7218265, 13.3645348, 50.0]),
            item(1, 2, 206, [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
            item(2, 6, 16, [0.0, 0.0, 0.0, n, 49.7248833, 13.3643339, 50.0]),
            item(3, 2, 20, [0.0; 7]),
        ]
    }

    fn req_int(seq: u16) -> MavMessage {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            ..Default::default()
        })
    }

    fn ack(t: MavMissionResult, opaque_id: u32) -> MavMessage {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            mavtype: t,
            opaque_id,
            ..Default::default()
        })
    }

    fn served(out: &mut Outbox) -> Vec<u16> {
        out.drain()
            .map(|o| match o.msg {
                MavMessage::MISSION_ITEM_INT(d) => {
                    assert_eq!(d.mission_type, MavMissionType::MAV_MISSION_TYPE_MISSION);
                    assert_eq!((d.target_system, d.target_component), (1, 1));
                    d.seq
                }
                m => panic!("unexpected {m:?}"),
            })
            .collect()
    }

    #[test]
    fn happy_path_against_px4_like_vehicle() {
        // The fake vehicle asks seq 0 with the legacy MISSION_REQUEST.
        let items = survey();
        let mut v = FakeVehicle::new();
        v.chatty = true;
        let mut out = Outbox::new();
        let mut now = 0;
        let mut up = MissionUpload::new(VEHICLE, items.clone(), now, &mut out).unwrap();
        assert!(matches!(&out.as_slice()[0].msg, MavMessage::MISSION_COUNT(c) if c.count == 4));
        let (r, sent) = drive(&mut up, &mut out, &mut v, &mut now, &mut no_faults());
        let r = r.unwrap();
        assert_eq!(r.opaque_id, Some(0x1001));
        assert!(r.fixed_items.is_empty());
        assert_eq!(sent, 5, "count and four items");
        let stored: Vec<_> = v.mission.iter().map(from_mission_item_int).collect();
        let want: Vec<_> = items.iter().map(quantised).collect();
        assert!(same_items(&stored, &want));
    }

    #[test]
    fn legacy_request_is_answered_with_item_int() {
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        let legacy = MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq: 0,
            ..Default::default()
        });
        assert_eq!(up.on_message(5, VEHICLE, &legacy, &mut out), None);
        assert_eq!(served(&mut out), vec![0]);
        assert_eq!(up.stage(), UploadStage::Items { served: 1 });
    }

    #[test]
    fn repeated_requests_answered_and_early_ack_ignored() {
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        for seq in [0, 0, 1, 2, 1, 3, 3] {
            up.on_message(1, VEHICLE, &req_int(seq), &mut out);
        }
        assert_eq!(served(&mut out), vec![0, 0, 1, 2, 1, 3, 3]);
        // Out of range: ignored.
        up.on_message(1, VEHICLE, &req_int(4), &mut out);
        assert!(out.is_empty());
        assert_eq!(up.stage(), UploadStage::Ack);
        assert_eq!(
            up.on_message(
                2,
                VEHICLE,
                &ack(MavMissionResult::MAV_MISSION_ACCEPTED, 9),
                &mut out
            ),
            Some(Ok(UploadedMission {
                opaque_id: Some(9),
                fixed_items: vec![]
            }))
        );

        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        up.on_message(1, VEHICLE, &req_int(0), &mut out);
        let stale = ack(MavMissionResult::MAV_MISSION_ACCEPTED, 1);
        assert_eq!(up.on_message(2, VEHICLE, &stale, &mut out), None);
        assert!(!up.is_finished());
    }

    #[test]
    fn nack_is_an_error_and_vehicle_keeps_old_mission() {
        let mut v = FakeVehicle::new();
        let old = vec![item(0, 6, 16, [0.0, 0.0, 0.0, 0.0, 49.0, 13.0, 30.0])];
        let mut out = Outbox::new();
        let mut now = 0;
        let mut up = MissionUpload::new(VEHICLE, old.clone(), now, &mut out).unwrap();
        drive(&mut up, &mut out, &mut v, &mut now, &mut no_faults())
            .0
            .unwrap();
        v.reject_with = Some(MavMissionResult::MAV_MISSION_NO_SPACE);
        let mut up = MissionUpload::new(VEHICLE, survey(), now, &mut out).unwrap();
        let (r, _) = drive(&mut up, &mut out, &mut v, &mut now, &mut no_faults());
        assert_eq!(
            r,
            Err(UploadError::Nack(MavMissionResult::MAV_MISSION_NO_SPACE))
        );
        assert_eq!(v.mission.len(), 1);
        assert!(same_items(&[from_mission_item_int(&v.mission[0])], &old));
    }

    #[test]
    fn rtl_in_global_frame_is_fixed_so_px4_accepts() {
        let mut items = survey();
        items[3].frame = 3; // RTL in GLOBAL_RELATIVE_ALT, as some tools write it
        items[1].frame = 0; // DO_SET_CAM_TRIGG_DIST in GLOBAL
        let mut v = FakeVehicle::new();
        let mut out = Outbox::new();
        let mut now = 0;
        let mut up = MissionUpload::new(VEHICLE, items, now, &mut out).unwrap();
        assert_eq!(up.fixed_items(), &[1, 3]);
        assert_eq!(up.items()[3].frame, MavFrame::MISSION);
        assert_eq!(up.items()[1].params[0], 25.0);
        let (r, _) = drive(&mut up, &mut out, &mut v, &mut now, &mut no_faults());
        assert_eq!(r.unwrap().fixed_items, vec![1, 3]);
        // Positional items keep their frame.
        assert_eq!(v.mission[0].frame as u8, 6);
        assert_eq!(v.mission[3].frame as u8, 2);
    }

    #[test]
    fn the_fake_vehicle_rejects_an_unfixed_rtl_like_px4() {
        // Guards the test vehicle itself: bypass the fix by encoding by hand.
        let mut v = FakeVehicle::new();
        let rtl = item(0, 3, 20, [0.0; 7]);
        let count = MavMessage::MISSION_COUNT(mavlink::dialects::common::MISSION_COUNT_DATA {
            count: 1,
            ..Default::default()
        });
        v.handle(0, &count);
        let w = crate::protocol::convert::to_mission_item_int(&rtl, 1, 1).unwrap();
        let r = v.handle(1, &MavMessage::MISSION_ITEM_INT(w));
        assert!(matches!(&r[0], MavMessage::MISSION_ACK(a)
            if a.mavtype == MavMissionResult::MAV_MISSION_UNSUPPORTED));
    }

    #[test]
    fn invalid_missions_are_refused_before_sending() {
        let mut out = Outbox::new();
        let mut bad = survey();
        bad[2].command = 9999;
        assert_eq!(
            MissionUpload::new(VEHICLE, bad, 0, &mut out).unwrap_err(),
            UploadError::Invalid(ConvertError::UnknownCommand {
                seq: 2,
                command: 9999
            })
        );
        let mut gap = survey();
        gap[2].seq = 5;
        assert_eq!(
            MissionUpload::new(VEHICLE, gap, 0, &mut out).unwrap_err(),
            UploadError::Sequence { index: 2, seq: 5 }
        );
        assert!(out.is_empty());
    }

    #[test]
    fn empty_mission_clears() {
        let mut v = FakeVehicle::new();
        v.mission = vec![Default::default()];
        let mut out = Outbox::new();
        let mut now = 0;
        let mut up = MissionUpload::new(VEHICLE, vec![], now, &mut out).unwrap();
        let (r, sent) = drive(&mut up, &mut out, &mut v, &mut now, &mut no_faults());
        assert!(r.is_ok());
        assert_eq!(sent, 1);
        assert!(v.mission.is_empty());
    }

    #[test]
    fn silence_resends_count_five_times_then_times_out() {
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        let mut now = 0;
        for _ in 0..5 {
            now += REQUEST_TIMEOUT_MS;
            assert_eq!(up.on_tick(now - 1, &mut out), None);
            assert!(out.is_empty());
            assert_eq!(up.on_tick(now, &mut out), None);
            let sent: Vec<_> = out.drain().collect();
            assert!(
                matches!(&sent[..], [o] if matches!(&o.msg, MavMessage::MISSION_COUNT(c) if c.count == 4))
            );
        }
        now += REQUEST_TIMEOUT_MS;
        assert_eq!(
            up.on_tick(now, &mut out),
            Some(Err(UploadError::Timeout {
                stage: UploadStage::FirstRequest,
                retries: 5
            }))
        );
        assert!(up.is_finished());
    }

    #[test]
    fn lost_ack_recovers_by_resending_last_item() {
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        for seq in 0..4 {
            up.on_message(10 + u64::from(seq), VEHICLE, &req_int(seq), &mut out);
        }
        out.drain();
        // Requests restart the timeout: 13 ms + 1500 ms is the deadline.
        assert_eq!(up.deadline(), Some(13 + REQUEST_TIMEOUT_MS));
        up.on_tick(13 + REQUEST_TIMEOUT_MS, &mut out);
        assert_eq!(served(&mut out), vec![3]);
        let r = up.on_message(
            2000,
            VEHICLE,
            &ack(MavMissionResult::MAV_MISSION_ACCEPTED, 0),
            &mut out,
        );
        assert_eq!(r.unwrap().unwrap().opaque_id, None);
    }

    #[test]
    fn lost_requests_use_retries_but_new_items_refill_them() {
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        let mut now = 0;
        // Four silences: COUNT re-sent four times.
        for _ in 0..4 {
            now += REQUEST_TIMEOUT_MS;
            up.on_tick(now, &mut out);
            // The vehicle restarts and asks for 0 again: not progress.
            up.on_message(now + 1, VEHICLE, &req_int(0), &mut out);
        }
        // A new item refills the budget: five more silences are survived.
        up.on_message(now + 2, VEHICLE, &req_int(1), &mut out);
        now += 2;
        for _ in 0..5 {
            now += REQUEST_TIMEOUT_MS;
            assert_eq!(up.on_tick(now, &mut out), None);
        }
        now += REQUEST_TIMEOUT_MS;
        assert_eq!(
            up.on_tick(now, &mut out),
            Some(Err(UploadError::Timeout {
                stage: UploadStage::Items { served: 2 },
                retries: 5
            }))
        );
    }

    #[test]
    fn after_the_first_request_retries_resend_the_last_item_not_count() {
        // PX4 answers a MISSION_COUNT mid-transfer with MISSION_ERROR (busy).
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        up.on_message(10, VEHICLE, &req_int(0), &mut out);
        up.on_message(20, VEHICLE, &req_int(1), &mut out);
        assert_eq!(served(&mut out), vec![0, 1]);
        up.on_tick(20 + REQUEST_TIMEOUT_MS, &mut out);
        assert_eq!(served(&mut out), vec![1]);
        // The vehicle's own re-request of 2 continues the transfer.
        up.on_message(2000, VEHICLE, &req_int(2), &mut out);
        up.on_message(2001, VEHICLE, &req_int(3), &mut out);
        assert_eq!(served(&mut out), vec![2, 3]);
    }

    #[test]
    fn with_local_ignores_requests_for_another_gcs() {
        use crate::protocol::testing::GCS;
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out)
            .unwrap()
            .with_local(GCS);
        out.drain();
        let req = |system: u8| {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: 0,
                target_system: system,
                target_component: GCS.component_id,
                ..Default::default()
            })
        };
        up.on_message(1, VEHICLE, &req(1), &mut out);
        assert!(out.is_empty());
        up.on_message(2, VEHICLE, &req(GCS.system_id), &mut out);
        assert_eq!(served(&mut out), vec![0]);
    }

    #[test]
    fn ignores_other_systems() {
        let mut out = Outbox::new();
        let mut up = MissionUpload::new(VEHICLE, survey(), 0, &mut out).unwrap();
        out.drain();
        let other = Peer::autopilot(7);
        up.on_message(1, other, &req_int(0), &mut out);
        let nack = ack(MavMissionResult::MAV_MISSION_ERROR, 0);
        assert_eq!(up.on_message(1, other, &nack, &mut out), None);
        assert!(out.is_empty());
        assert_eq!(up.stage(), UploadStage::FirstRequest);
    }
}

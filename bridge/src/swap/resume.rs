//! A swap taken up again after a bridge restart: [`SwapExecutor::resume`]
//! builds the executor directly in the phase [`crate::persist::reconcile`]
//! chose, from the persisted [`UavSwapRecord`], and
//! [`SwapExecutor::record`] is what is persisted of a running one.

use tracing::info;

use super::{
    Command, FlightModel, LANDED_ON_GROUND, Millis, OnFailure, Outbox, Peer, SwapExecutor,
    SwapOrder, SwapPhase, SwapTimeouts, VehicleView, replay_items,
};
use crate::persist::{MissionCopy, ResumeAt, UavSwapRecord};

/// Why a record cannot be resumed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResumeError {
    /// Reconciling never resumes there (Uploading restarts at CheckMission;
    /// Done and Failed are over).
    #[error("a swap is not resumed in {0:?}")]
    Phase(SwapPhase),
    /// The record has no mission copy to check or upload.
    #[error("the record has no mission copy")]
    NoMission,
    /// The resume seq is not an item of the mission copy.
    #[error("resume seq {0} is not in the mission copy")]
    ResumeSeq(u16),
    /// Cruise altitude or pad not finite.
    #[error("the record's {0} is not a finite position")]
    Position(&'static str),
    /// Swapping needs a SoC to see the jump from, and none is known.
    #[error("no SoC to judge the swap by")]
    NoSoc,
}

impl SwapExecutor {
    /// The executor of UAV `uav`'s recorded swap `rec`, in the phase `at`
    /// says, as if it had got there itself: on the first
    /// [`Self::on_tick`] ToStation sends DO_REPOSITION again, Landing in
    /// the air NAV_LAND, Starting MISSION_START(resume seq), BackToPk
    /// DO_SET_HOME, Restoring its DO_* replay; Swapping waits for the SoC
    /// to jump from `at.soc_landed` (else the recorded one, else `view`'s);
    /// CheckMission checks the mission as after a swap. The phase's time
    /// limit starts again at `now`. `on_failure`, `restore_home`,
    /// the autopilot and the planner epoch are set with the builders.
    #[allow(clippy::too_many_arguments)]
    pub fn resume(
        rec: &UavSwapRecord,
        uav: u8,
        at: ResumeAt,
        local: Peer,
        view: &VehicleView,
        model: FlightModel,
        timeouts: SwapTimeouts,
        now: Millis,
    ) -> Result<Self, ResumeError> {
        let phase = at.phase;
        if matches!(
            phase,
            SwapPhase::Uploading | SwapPhase::Done | SwapPhase::Failed
        ) {
            return Err(ResumeError::Phase(phase));
        }
        let mission = rec.mission.items.clone();
        if mission.is_empty() {
            return Err(ResumeError::NoMission);
        }
        if !mission.iter().any(|it| it.seq == rec.resume_seq) {
            return Err(ResumeError::ResumeSeq(rec.resume_seq));
        }
        if !rec.cruise_amsl_m.is_finite() {
            return Err(ResumeError::Position("cruise altitude"));
        }
        if !rec.pad.iter().all(|v| v.is_finite()) {
            return Err(ResumeError::Position("pad"));
        }
        let finite = |s: Option<f32>| s.filter(|v| v.is_finite());
        let soc_landed = finite(at.soc_landed)
            .or(finite(rec.soc_landed))
            .or(finite(Some(view.soc)));
        if phase == SwapPhase::Swapping && soc_landed.is_none() {
            return Err(ResumeError::NoSoc);
        }
        let order = SwapOrder {
            plan_id: rec.plan_id,
            uav,
            station: rec.station,
            pad: rec.pad,
            swap_time_s: rec.swap_time_s,
            mission_seq: rec.mission_seq,
        };
        let limit = match phase {
            SwapPhase::ToStation => Some(timeouts.reposition_ms),
            SwapPhase::Landing => Some(timeouts.land_ms),
            SwapPhase::Swapping => {
                Some((order.swap_time_s.max(0.0) * 1000.0) as Millis + timeouts.swap_extra_ms)
            }
            SwapPhase::CheckMission | SwapPhase::Starting => Some(timeouts.resume_ms),
            SwapPhase::BackToPk => Some(timeouts.back_ms),
            _ => None,
        };
        info!(
            uav,
            station = order.station,
            plan_id = order.plan_id,
            ?phase,
            resume_seq = rec.resume_seq,
            "swap resumed after a restart"
        );
        let replay = replay_items(&mission, rec.resume_seq);
        let mut ex = SwapExecutor {
            vehicle: Peer::autopilot(uav),
            order,
            local,
            timeouts,
            model,
            mission,
            opaque_id: rec.mission.opaque_id,
            phase,
            deadline: limit.map(|l| now.saturating_add(l)),
            resume_seq: rec.resume_seq,
            cruise_amsl: rec.cruise_amsl_m,
            home: rec.home,
            cmd: None,
            cmd_accepted: false,
            upload: None,
            soc_landed: soc_landed.unwrap_or(f32::NAN),
            start_retry_at: None,
            on_ground_since: None,
            disarm_sent: false,
            replay,
            outcome: None,
            on_failure: OnFailure::default(),
            entered: Vec::new(),
            restore_home: true,
            confirm: None,
            check: None,
            back_seen: false,
            planner_epoch: rec.planner_epoch,
            soc_left: rec.soc_left.unwrap_or(f32::NAN),
            resume_entry: true,
            evidence: if phase == SwapPhase::Swapping {
                super::SwapEvidence::new(true).resumed()
            } else {
                super::SwapEvidence::new(true)
            },
            // Resumed only in a phase that holds its pad already.
            pad_clear: true,
            emergency: rec.emergency,
            emergency_counted: f64::INFINITY,
            land_floor: rec.land_floor,
            held_low: false,
            note: None,
            wait_for_pack: rec.wait_for_pack,
            survey_flown: rec.survey_flown,
        };
        ex.entered.push(phase);
        Ok(ex)
    }

    /// What is persisted of this swap (see [`crate::persist`]).
    pub fn record(&self) -> UavSwapRecord {
        let finite = |s: f32| s.is_finite().then_some(s);
        UavSwapRecord {
            phase: self.phase,
            plan_id: self.order.plan_id,
            planner_epoch: self.planner_epoch,
            station: self.order.station,
            pad: self.order.pad,
            swap_time_s: self.order.swap_time_s,
            mission_seq: self.order.mission_seq,
            resume_seq: self.resume_seq,
            cruise_amsl_m: self.cruise_amsl,
            home: self.home,
            soc_landed: finite(self.soc_landed),
            soc_left: finite(self.soc_left),
            mission: MissionCopy {
                opaque_id: self.opaque_id,
                items: self.mission.clone(),
            },
            emergency: self.emergency,
            wait_for_pack: self.wait_for_pack,
            survey_flown: self.survey_flown,
            land_floor: self.land_floor,
        }
    }

    /// The epoch of the planner whose plan this swap came from (kept in
    /// the record: a restarted planner's plan ids start again).
    pub fn with_planner_epoch(mut self, epoch: u64) -> Self {
        self.planner_epoch = epoch;
        self
    }

    /// See [`Self::with_planner_epoch`].
    pub fn planner_epoch(&self) -> u64 {
        self.planner_epoch
    }

    /// The SoC on the pad before the swap; NaN before the landing.
    pub fn soc_landed(&self) -> f32 {
        self.soc_landed
    }

    /// The first action of a resumed phase, which the executor would have
    /// taken on entering it.
    pub(super) fn on_resumed(&mut self, now: Millis, view: &VehicleView, out: &mut Outbox) {
        match self.phase {
            SwapPhase::ToStation => {
                match Command::reposition(
                    self.order.pad[0],
                    self.order.pad[1],
                    self.cruise_amsl as f32,
                    None,
                ) {
                    Ok(c) => {
                        info!(
                            uav = self.order.uav,
                            station = self.order.station,
                            "resumed: flying to the pad again"
                        );
                        self.send(now, c, out);
                    }
                    Err(e) => self.fail(now, format!("bad pad position: {e}"), view, out),
                }
            }
            SwapPhase::Landing if view.landed_state != LANDED_ON_GROUND => {
                info!(uav = self.order.uav, "resumed: landing on the pad again");
                self.send(now, Command::land(), out);
            }
            SwapPhase::Starting => self.start_mission(now, out),
            SwapPhase::BackToPk => {
                self.back_seen = view.mission_seq <= self.resume_seq;
                self.restore_home(now, out);
            }
            SwapPhase::Restoring => self.next_replay(now, out),
            _ => {}
        }
    }
}

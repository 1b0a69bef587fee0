//! Turning plans into swaps, per vehicle (sans IO): which swap of the
//! latest plan a vehicle executes next, the stale-plan and SoC guards, a
//! pending swap replaced by a newer plan, and `--start-missions`. See the
//! README's "Plan execution".

use std::collections::VecDeque;

use droneport_model::deployment::Deployment;
use shared_types::PlanStatus;
use shared_types::ipc::{MissionMsg, PlanMsg, SwapStatus, VehicleState};

use crate::protocol::{Command, CommandOutcome, CommandSender, Millis, Outbox, Peer};
use crate::swap::{
    FlightModel, SafeAction, SwapExecutor, SwapOrder, SwapOutcome, SwapPhase, SwapTimeouts,
    VehicleView, check_fresh,
};

/// What the picker reads of one vehicle (from its `VehicleTracker`).
#[derive(Debug, Clone, Copy)]
pub struct VehicleInput<'a> {
    pub state: &'a VehicleState,
    pub home: Option<[f64; 3]>,
    pub mission: Option<&'a MissionMsg>,
    pub downloading: bool,
    /// HEARTBEAT `autopilot` (12: PX4), once heard.
    pub autopilot: Option<u8>,
}

impl<'a> VehicleInput<'a> {
    pub fn of(v: &'a crate::VehicleTracker) -> Self {
        VehicleInput {
            state: v.current(),
            home: v.home(),
            mission: v.mission(),
            downloading: v.is_downloading(),
            autopilot: v.autopilot(),
        }
    }
}

/// The last swap a vehicle finished (or gave up).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Finished {
    /// The vehicle's mission version then.
    pub mission_version: u32,
    /// Its Pk; `None` for a swap that left at once (P0).
    pub pk: Option<u16>,
    /// The bridge's state counter when it ended: a plan based on a later
    /// state was computed after it.
    pub at_state_version: u64,
    /// The item it resumed the mission at, when it ended with the UAV
    /// back on its mission (a swap done).
    pub resumed_at: Option<u16>,
}

/// Wait before re-sending a refused MISSION_START of --start-missions.
pub const START_RETRY_MS: Millis = 2000;

/// Plan execution for one vehicle.
#[derive(Debug, Default)]
pub struct VehicleExec {
    /// The swap being executed, or pending (waiting for Pk).
    pub swap: Option<SwapExecutor>,
    /// state_version of the last change of the vehicle's mission.
    pub mission_changed_at: u64,
    pub mission_version: Option<u32>,
    /// The last swap that ended (a plan computed before it ended still
    /// lists it).
    pub finished: Option<Finished>,
    /// The plan (id) this vehicle's swap was last picked from.
    pub picked_from: Option<(u64, u64)>,
    /// --start-missions: started, or the command in flight / next try.
    pub started: bool,
    pub start_cmd: Option<CommandSender>,
    pub start_retry_at: Millis,
    /// --start-missions refused this vehicle (logged once).
    pub start_refused: bool,
    /// The reserve guard looks at this vehicle again from then on.
    pub guard_at: Millis,
    /// Holding in the air where the bridge put it (it gave up waiting for
    /// a pad): the guard sends it on, to a station or back to its mission.
    pub bridge_hold: bool,
    /// The bridge's own safe action in flight (RTL or land when no
    /// station is left), kept to drive its retries.
    pub safe_cmd: Option<CommandSender>,
    /// `safe_cmd` is a relaunch's MISSION_START ([`crate::core::relaunch`]).
    pub launch_cmd: bool,
    /// The bridge sent it home or down (RTL or land, no pad in reach)
    /// with its mission unfinished: once on the ground it may be sent out
    /// again ([`crate::core::relaunch`]).
    pub sent_down: bool,
    /// Seen on the ground, disarmed, since `sent_down` was set.
    pub down_seen: bool,
    /// A relaunch toward a station, climbing.
    pub relaunch: Option<crate::core::relaunch::Relaunch>,
    /// Why the bridge itself took on the current swap (safe action and
    /// reason), put on its first published status.
    note: Option<(SafeAction, String)>,
    /// The swap (plan id, Pk) whose taking-on was queued.
    reported: Option<(u64, Option<u16>)>,
    /// Swap status changes not yet taken.
    backlog: VecDeque<SwapStatus>,
}

impl VehicleExec {
    /// Ends the current swap with outcome `o`.
    pub fn on_outcome(
        &mut self,
        sysid: u8,
        o: SwapOutcome,
        mission_version: u32,
        state_version: u64,
    ) {
        let pk = self.swap.as_ref().and_then(|s| s.order().mission_seq);
        let resumed_at = self
            .swap
            .as_ref()
            .filter(|_| matches!(o, SwapOutcome::Done))
            .map(|s| s.resume_seq());
        self.collect_status();
        if let Some(s) = &self.swap {
            self.backlog.push_back(match &o {
                SwapOutcome::Done => status_of(s, SwapPhase::Done),
                SwapOutcome::Failed {
                    phase,
                    reason,
                    action,
                } => {
                    self.sent_down |= sends_down(*action);
                    let mut st = status_of(s, SwapPhase::Failed);
                    st.safe_action = *action as u8;
                    st.set_reason(&format!("{phase:?}: {reason}"));
                    st
                }
            });
        }
        match &o {
            SwapOutcome::Done => tracing::info!(sysid, ?pk, "swap finished"),
            SwapOutcome::Failed {
                phase,
                reason,
                action,
            } => tracing::warn!(sysid, ?pk, ?phase, ?action, "swap failed: {reason}"),
        }
        if self.swap.is_some() {
            self.finished = Some(Finished {
                mission_version,
                pk,
                at_state_version: state_version,
                resumed_at,
            });
        }
        self.swap = None;
        self.reported = None;
        // Pick the next swap from the latest plan.
        self.picked_from = None;
    }
}

impl VehicleExec {
    /// The next change of this vehicle's swaps not yet taken, oldest
    /// first: a swap taken on (WaitPk), each phase it entered, its end
    /// (Done, or Failed with the safe action and reason). The caller
    /// stamps time and state version. A pending swap that a newer plan
    /// replaced is not ended: the new one (another plan id) follows.
    pub fn take_status_change(&mut self) -> Option<SwapStatus> {
        self.collect_status();
        self.backlog.pop_front()
    }

    /// The safe action of the status not yet published last, if it is a
    /// swap's failure.
    pub fn pending_failure_action(&self) -> Option<SafeAction> {
        self.backlog
            .back()
            .filter(|st| st.phase() == Some(SwapPhase::Failed))
            .and_then(|st| st.safe_action())
    }

    /// Queues a status of the bridge's own decision that is no swap (RTL
    /// or land when no station is left): `uav`, station 0, phase Failed,
    /// with the action and the reason.
    pub fn report_decision(&mut self, uav: u8, action: SafeAction, reason: &str) {
        self.sent_down |= sends_down(action);
        let mut st = SwapStatus::new(uav, 0, GUARD_PLAN_ID, None);
        st.phase = SwapPhase::Failed as u8;
        st.safe_action = action as u8;
        st.set_reason(reason);
        self.backlog.push_back(st);
    }

    fn collect_status(&mut self) {
        let Some(s) = self.swap.as_mut() else {
            return;
        };
        let key = (s.order().plan_id, s.order().mission_seq);
        if self.reported != Some(key) {
            self.reported = Some(key);
            let mut st = status_of(s, SwapPhase::WaitPk);
            if let Some((action, reason)) = self.note.take() {
                st.safe_action = action as u8;
                st.set_reason(&reason);
            }
            self.backlog.push_back(st);
        }
        for p in s.take_entered() {
            // The end is queued by on_outcome, with what it did.
            if !p.is_final() {
                self.backlog.push_back(status_of(s, p));
            }
        }
    }
}

/// RTL or land: the UAV ends on the ground with its mission unfinished.
fn sends_down(action: SafeAction) -> bool {
    matches!(action, SafeAction::ReturnToLaunch | SafeAction::LandInPlace)
}

fn status_of(s: &SwapExecutor, phase: SwapPhase) -> SwapStatus {
    let o = s.order();
    let mut st = SwapStatus::new(o.uav, o.station, o.plan_id, o.mission_seq);
    st.phase = phase as u8;
    st.resume_seq = s.resume_seq();
    if let Some(n) = s.note().filter(|_| phase == s.phase()) {
        st.set_reason(n);
    }
    st
}

/// Plan id of the reserve guard's swaps (planner plan ids start at 1).
pub const GUARD_PLAN_ID: u64 = 0;

/// Horizontal distance from a pad within which a UAV on the ground
/// occupies it (the station centres a UAV within 3 m).
pub const PAD_RADIUS_M: f64 = 3.0;

/// Everything the bridge needs to turn a plan into swap orders.
pub struct ExecContext<'a> {
    pub deployment: &'a Deployment,
    pub local: Peer,
    pub timeouts: SwapTimeouts,
    pub time_scale: f64,
    /// The live model with what it learned of each vehicle's drain and
    /// progress (the SoC checks use the worse of learned and configured).
    pub world: Option<&'a droneport_model::live::WorldModel>,
}

impl ExecContext<'_> {
    /// The planner's rules for this vehicle: its PX4 parameters where it
    /// reported them, the deployment's values otherwise, and what the live
    /// model learned where it is worse than configured.
    pub fn flight_model(
        &self,
        vc: &droneport_model::deployment::VehicleConfig,
        state: &VehicleState,
    ) -> FlightModel {
        let rules = droneport_model::live::VehicleRules::of(vc, state);
        let learned = self
            .world
            .and_then(|w| w.learned(self.deployment, vc.sysid));
        let (drain, speed) = learned.map_or((1.0, 1.0), |l| (l.planned_drain(), l.planned_speed()));
        FlightModel {
            speed_mps: rules.speeds.horizontal_mps * speed,
            vertical: rules.speeds.vertical,
            max_flight_time_s: vc.max_flight_time_s / drain,
            min_soc: self.deployment.planner.min_soc,
            reserve: droneport_model::live::live_reserve(self.deployment),
        }
    }

    /// Whether UAV `sysid`'s mission, by the live model now, ends below
    /// the live reserve without a swap (false when the model cannot say).
    fn cannot_finish_without_a_swap(&self, sysid: u8) -> bool {
        let Some(Ok((scn, _))) = self.world.map(|w| w.scenario(self.deployment)) else {
            return false;
        };
        scn.uav_index(sysid)
            .map(|i| &scn.uavs[i])
            .is_some_and(|u| u.soc - u.soc_use(u.original_time()) < scn.min_soc)
    }

    /// Picks (or keeps) the vehicle's next swap from `plan`.
    pub fn pick(&self, plan: &PlanMsg, v: &VehicleInput, ex: &mut VehicleExec) {
        let sysid = v.state.sysid;
        if ex.swap.as_ref().is_some_and(|s| s.phase().is_started()) {
            // A swap in progress is finished first; the plan is looked at
            // again when it ends.
            return;
        }
        if ex.picked_from == Some((plan.planner_epoch, plan.plan_id)) {
            return;
        }
        if ex.swap.as_ref().is_some_and(|s| s.is_emergency())
            && !plan.swaps.iter().any(|s| s.uav == sysid)
        {
            // The reserve guard's swap stands until a plan covers the UAV
            // with one of its own (a plan that left the UAV out, having
            // none for it, dropped it, and the UAV landed in a field).
            return;
        }
        let Some(mission) = v.mission else {
            return; // not downloaded yet: try again on the next pass
        };
        let state = v.state;
        if state.mission_version != mission.mission_version
            || v.downloading
            || ex.mission_version != Some(state.mission_version)
            || !state.soc.is_finite()
            || !state.lat_deg.is_finite()
            || state.link_ok == 0
            || v.home.is_none()
        {
            // Not fully known yet: try again on the next pass.
            return;
        }
        ex.picked_from = Some((plan.planner_epoch, plan.plan_id));
        if !matches!(plan.status, PlanStatus::Optimal | PlanStatus::Feasible) {
            return;
        }
        if let Err(r) = check_fresh(plan.based_on_state_version, ex.mission_changed_at) {
            tracing::warn!(sysid, plan_id = plan.plan_id, "plan not executed: {r}");
            return;
        }
        let view = VehicleView::new(state, v.home);
        // A plan computed before the last swap ended may still list it:
        // skip it (and anything before it) there. A later plan knows.
        let done = ex.finished.filter(|f| {
            f.mission_version == state.mission_version
                && plan.based_on_state_version <= f.at_state_version
        });
        let next =
            plan.swaps
                .iter()
                .filter(|s| s.uav == sysid)
                .find(|s| match (s.mission_seq, done) {
                    (Some(pk), None) => pk >= view.mission_seq,
                    (Some(pk), Some(d)) => pk >= view.mission_seq && d.pk.is_none_or(|d| pk > d),
                    (None, None) => true,
                    (None, Some(_)) => false,
                });
        let Some(next) = next else {
            let view = VehicleView::new(state, v.home);
            // The new plan gives its station's pads and packs to others.
            let contested = |st: u8| plan.swaps.iter().any(|w| w.station == st);
            if ex
                .swap
                .as_ref()
                .is_some_and(|s| s.keeps_reserve(&view) && !contested(s.order().station))
                && self.cannot_finish_without_a_swap(sysid)
            {
                // A plan with no swap for a UAV that needs one has no plan
                // for it (a partial plan leaves it to the guard): the swap
                // taken on from an earlier plan is still the best there is
                // (dropped, the UAV flew on and was left with no pad in
                // reach), unless the plan uses that station for others or
                // the swap no longer keeps the reserve: then the guard
                // decides.
                tracing::info!(
                    sysid,
                    plan_id = plan.plan_id,
                    "pending swap kept: the new plan has none for the UAV, which cannot \
                     finish its mission without one, and it still keeps the reserve"
                );
                return;
            }
            if ex.swap.take().is_some() {
                tracing::info!(
                    sysid,
                    plan_id = plan.plan_id,
                    "pending swap dropped: the new plan has none ahead"
                );
            }
            return;
        };
        if let Some(cur) = &ex.swap
            && cur.order().station == next.station
            && cur.order().mission_seq == next.mission_seq
        {
            return; // the same swap: keep it
        }
        self.take_on(
            plan.plan_id,
            next.station,
            next.mission_seq,
            v,
            &view,
            mission,
            ex,
        );
    }

    /// The reserve guard's swap: leave now for `station`, under plan id
    /// [`GUARD_PLAN_ID`], taken on even when the SoC check fails (it is
    /// the best choice left). `wait_for_pack`: no charged pack is there;
    /// land and wait on the pad for one to charge. `reason` goes on its
    /// first status.
    pub fn guard(
        &self,
        station: u8,
        wait_for_pack: bool,
        predicted_soc: f64,
        reason: &str,
        v: &VehicleInput,
        ex: &mut VehicleExec,
    ) {
        let Some(mission) = v.mission else {
            return;
        };
        tracing::warn!(
            uav = v.state.sysid,
            station,
            soc = v.state.soc,
            wait_for_pack,
            "reserve guard: leaving for the station now: {reason}"
        );
        let view = VehicleView::new(v.state, v.home);
        self.take_on_as(GUARD_PLAN_ID, station, None, v, &view, mission, ex, true);
        if let Some(s) = ex.swap.as_mut() {
            if wait_for_pack {
                s.set_wait_for_pack();
            }
            s.set_emergency_counted(predicted_soc);
            ex.note = Some((SafeAction::DivertToStation, reason.to_string()));
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn take_on(
        &self,
        plan_id: u64,
        station: u8,
        mission_seq: Option<u16>,
        v: &VehicleInput,
        view: &VehicleView,
        mission: &MissionMsg,
        ex: &mut VehicleExec,
    ) {
        self.take_on_as(plan_id, station, mission_seq, v, view, mission, ex, false);
    }

    #[allow(clippy::too_many_arguments)]
    fn take_on_as(
        &self,
        plan_id: u64,
        station: u8,
        mission_seq: Option<u16>,
        v: &VehicleInput,
        view: &VehicleView,
        mission: &MissionMsg,
        ex: &mut VehicleExec,
        emergency: bool,
    ) {
        let sysid = v.state.sysid;
        let Some(st) = self.deployment.stations.iter().find(|s| s.sysid == station) else {
            tracing::warn!(
                sysid,
                station,
                "swap to a station not in the deployment: refused"
            );
            return;
        };
        let Some(vc) = self.deployment.vehicles.iter().find(|c| c.sysid == sysid) else {
            return;
        };
        let order = SwapOrder {
            plan_id,
            uav: sysid,
            station: st.sysid,
            pad: st.position,
            swap_time_s: st.swap_time_s / self.time_scale.max(1e-3),
            mission_seq,
        };
        let model = self.flight_model(vc, v.state);
        let build = if emergency {
            SwapExecutor::new_emergency
        } else {
            SwapExecutor::new
        };
        match build(
            order,
            self.local,
            view,
            mission.items.clone(),
            mission.opaque_id,
            model,
            self.timeouts,
        )
        .map(|s| {
            s.with_on_failure(self.deployment.bridge.on_failure)
                .with_restore_home(self.deployment.bridge.restore_home)
                .with_autopilot(v.autopilot)
        }) {
            Ok(s) => {
                tracing::info!(
                    sysid,
                    plan_id,
                    station,
                    ?mission_seq,
                    resume_seq = s.resume_seq(),
                    replay = s.replay().len(),
                    "swap pending: waiting for Pk"
                );
                ex.swap = Some(s);
            }
            Err(r) if !emergency && ex.swap.as_ref().is_some_and(|s| s.is_emergency()) => {
                // The plan's swap does not cover the UAV: the reserve
                // guard's stands (dropped, the UAV was left holding where
                // it was, with no swap, until its own failsafe).
                tracing::warn!(
                    sysid,
                    plan_id,
                    station,
                    ?mission_seq,
                    "swap refused: {r}; the reserve guard's swap stands"
                );
            }
            Err(r) => {
                tracing::warn!(sysid, plan_id, station, ?mission_seq, "swap refused: {r}");
                ex.swap = None;
            }
        }
    }
}

/// --start-missions: MISSION_START(0) once the vehicle is ready.
pub fn maybe_start(
    now: Millis,
    v: &VehicleInput,
    ex: &mut VehicleExec,
    local: Peer,
    out: &mut Outbox,
) {
    if ex.started || ex.start_cmd.is_some() || now < ex.start_retry_at {
        return;
    }
    let s = v.state;
    if ex.swap.as_ref().is_some_and(|w| w.phase().is_started()) {
        return; // mid-swap: its executor resumes the mission, never this
    }
    let ready = s.link_ok != 0
        && s.armed == 0
        && s.landed_state == crate::swap::LANDED_ON_GROUND
        && s.mission_count > 0
        && !v.downloading
        && v.home.is_some();
    if ready && !not_begun_at_home(v) {
        if !ex.start_refused {
            ex.start_refused = true;
            tracing::warn!(
                uav = s.sysid,
                seq = s.mission_seq,
                "--start-missions: not started: the vehicle is not at its home with its \
                 mission not begun (current item {}); the planner or the operator decides",
                s.mission_seq
            );
        }
        return;
    }
    if ready {
        tracing::info!(sysid = s.sysid, "starting the mission (--start-missions)");
        ex.start_cmd = Some(
            CommandSender::new(
                Peer::autopilot(s.sysid),
                Command::mission_start(0, 0),
                now,
                out,
            )
            .with_local(local),
        );
    }
}

/// Within this horizontal distance of its home a vehicle is at home.
pub const AT_HOME_RADIUS_M: f64 = 5.0;

/// `--start-missions` starts only a mission not begun (current item 0:
/// PX4 keeps the current item over a disarm) of a vehicle standing at its
/// home, never one on a station pad or mid-mission after a restart.
pub fn not_begun_at_home(v: &VehicleInput) -> bool {
    let s = v.state;
    let Some([lat, lon, _]) = v.home else {
        return false;
    };
    let f = droneport_model::geo::EnuFrame::new([lat, lon, 0.0]);
    let p = f.to_local(s.lat_deg, s.lon_deg, 0.0);
    s.mission_seq == 0 && p.x.hypot(p.y) <= AT_HOME_RADIUS_M
}

/// Records how --start-missions' MISSION_START ended.
pub fn on_start_outcome(now: Millis, sysid: u8, o: CommandOutcome, ex: &mut VehicleExec) {
    ex.start_cmd = None;
    if o == CommandOutcome::Accepted {
        tracing::info!(sysid, "mission started");
        ex.started = true;
    } else {
        tracing::warn!(sysid, ?o, "MISSION_START not accepted; retrying");
        ex.start_retry_at = now + START_RETRY_MS;
    }
}

#[cfg(test)]
mod tests;

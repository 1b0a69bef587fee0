//! The whole bridge as one sans-IO state machine, in the style of
//! quinn-proto's `Connection`: frames, plans and timeouts go in
//! ([`Bridge::handle_frame`], [`Bridge::handle_plan`],
//! [`Bridge::handle_timeout`]); what to send, what to publish and when to
//! be called next come out ([`Bridge::poll_transmit`],
//! [`Bridge::poll_publish`], [`Bridge::poll_timeout`]). The `bridge` binary
//! is a thin shell around it (sockets, iceoryx2, a clock); tests wire it to
//! the simulator's world and the live planner in memory on a simulated
//! clock.
//!
//! Besides the trackers and the swap executors it owns the fleet-wide
//! rules: pads and packs as reservations ([`reservations`]), the safe
//! action for every UAV no plan covers ([`guard`]).

pub mod guard;
pub mod hold_or_land;
pub mod plan_check;
pub mod relaunch;
pub mod reservations;
pub mod restart;

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use droneport_mav::px4::AutoMode;
use droneport_model::deployment::Deployment;
use droneport_model::geo::EnuFrame;
use droneport_model::live::WorldModel;
use mavlink::dialects::common::MavMessage;
use shared_types::ipc::{MissionMsg, PlanMsg, StationState, SwapStatus, VehicleState};

use crate::execution::{ExecContext, VehicleExec, VehicleInput, maybe_start, on_start_outcome};
use crate::link::Frame;
use crate::plausibility::{Limits, Rejections};
use crate::protocol::{Command, CommandOutcome, CommandSender, Millis, Outbox, Peer, earliest};
use crate::swap::{LANDED_IN_AIR, SwapPhase, SwapTimeouts, VehicleView};
use crate::vehicle_tracker::Received;
use crate::{StateCounter, StationTracker, VehicleTracker};
use guard::{SafeChoice, better_than_waiting, safe_choice};
use reservations::{
    Handover, PadAvailability, booked_packs, expire_handovers, holds_pad, pad_holder,
};

/// GCS heartbeat on every link.
pub const HEARTBEAT_PERIOD_MS: Millis = 1000;
/// Vehicle state published at least this often (and on every material
/// change at once).
pub const VEHICLE_PERIOD_MS: Millis = 100;
/// Station state likewise.
pub const STATION_PERIOD_MS: Millis = 1000;
/// Every held mission published again this often (late subscribers).
pub const MISSION_PERIOD_MS: Millis = 5000;
/// Wait between two decisions of the guard for one vehicle.
pub const GUARD_RETRY_MS: Millis = 5000;
/// After the guard sent a vehicle home or down, it looks again this late.
pub const ABORT_RETRY_MS: Millis = 30_000;

/// How the bridge runs, beyond the deployment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeOptions {
    /// Our MAVLink address.
    pub local: Peer,
    /// A station pack at this charge (%) or more counts as charged.
    pub charged_pct: u8,
    /// `--start-missions`: start each vehicle's mission once, when it is
    /// ready at its home with the mission not begun.
    pub start_missions: bool,
    /// Swap time limits and station swap times divided by this (a
    /// simulator running faster than wall time).
    pub time_scale: f64,
    /// Execute plans and safe actions; `false` only watches and publishes.
    pub execute: bool,
}

/// Why a [`Bridge`] cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NewBridgeError {
    /// Our own system id is one of the deployment's vehicles or stations.
    #[error("system id {0}: a vehicle or station of the deployment has that system id")]
    SysidClash(u8),
    /// The time scale is not a positive finite number.
    #[error("time scale {0}: expected a positive number")]
    TimeScale(f64),
}

/// A message to send.
#[derive(Debug, Clone, PartialEq)]
pub enum Transmit {
    /// To one system, over the link it was last heard on.
    To { system: u8, msg: MavMessage },
    /// On every link (the GCS heartbeat).
    Broadcast(MavMessage),
}

/// Something to publish on the iceoryx2 services.
#[derive(Debug, Clone, PartialEq)]
pub enum Publication {
    Vehicle(VehicleState),
    Station(StationState),
    Mission(MissionMsg),
    Swap(SwapStatus),
}

/// The bridge. See the module doc.
#[derive(Debug)]
pub struct Bridge {
    deployment: Deployment,
    opts: BridgeOptions,
    timeouts: SwapTimeouts,
    vehicles: BTreeMap<u8, VehicleTracker>,
    stations: BTreeMap<u8, StationTracker>,
    execs: BTreeMap<u8, VehicleExec>,
    /// Each station's pad in the deployment's local frame.
    pads: Vec<(u8, [f64; 3])>,
    counter: StateCounter,
    out: Outbox,
    transmits: VecDeque<Transmit>,
    publications: VecDeque<Publication>,
    heartbeat: MavMessage,
    next_heartbeat: Millis,
    next_vehicle: Millis,
    next_station: Millis,
    next_mission: Millis,
    latest_plan: Option<PlanMsg>,
    unknown: BTreeSet<u32>,
    /// What the guard judges with: every published sample, kept across
    /// the bridge's life (the live model learns from the history).
    world: WorldModel,
    handovers: Vec<Handover>,
    now: Millis,
    /// The state file, when the bridge persists its execution state.
    persist: Option<restart::Persistence>,
    /// What was last saved of each UAV: (sysid, phase, station, plan id,
    /// started); a difference means a save is due.
    saved: Vec<SavedKey>,
}

/// What a save is keyed on per UAV: (sysid, (phase, station, plan id) of
/// its swap, mission started, sent home or down, measured drain in steps
/// of [`DRAIN_SAVE_STEP`] of the configured).
type SavedKey = (u8, Option<(SwapPhase, u8, u64)>, bool, bool, Option<i64>);

/// A change of the measured drain (over the configured) that is saved:
/// coarse, so that the state file is not rewritten at every SoC step.
const DRAIN_SAVE_STEP: f64 = 0.02;

impl Bridge {
    /// A bridge for `deployment`'s vehicles and stations.
    ///
    /// ```
    /// use bridge::core::{Bridge, BridgeOptions, Publication};
    /// use bridge::protocol::Peer;
    /// use droneport_model::deployment::Deployment;
    /// let scn = droneport_model::survey::builtin_survey().unwrap();
    /// let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
    /// let opts = BridgeOptions {
    ///     local: Peer { system_id: 190, component_id: 191 },
    ///     charged_pct: 95,
    ///     start_missions: false,
    ///     time_scale: 1.0,
    ///     execute: true,
    /// };
    /// let mut b = Bridge::new(d, opts).unwrap();
    /// b.handle_timeout(0);
    /// // Nothing heard yet: a heartbeat to send, nothing to publish.
    /// assert!(b.poll_transmit().is_some());
    /// assert!(b.poll_publish().is_none());
    /// assert!(b.poll_timeout() > 0);
    /// ```
    pub fn new(deployment: Deployment, opts: BridgeOptions) -> Result<Self, NewBridgeError> {
        let own = opts.local.system_id;
        if deployment.vehicles.iter().any(|v| v.sysid == own)
            || deployment.stations.iter().any(|s| s.sysid == own)
        {
            return Err(NewBridgeError::SysidClash(own));
        }
        if !(opts.time_scale.is_finite() && opts.time_scale > 0.0) {
            return Err(NewBridgeError::TimeScale(opts.time_scale));
        }
        let enu = EnuFrame::new(deployment.origin);
        let pads = deployment
            .stations
            .iter()
            .map(|s| {
                let p = enu.to_local(s.position[0], s.position[1], s.position[2]);
                (s.sysid, [p.x, p.y, p.z])
            })
            .collect();
        let limits = Limits::of(&deployment, opts.time_scale);
        let vehicles = deployment
            .vehicles
            .iter()
            .map(|v| {
                (
                    v.sysid,
                    VehicleTracker::new(v.sysid, deployment.origin, opts.local)
                        .with_limits(limits.clone()),
                )
            })
            .collect();
        let stations = deployment
            .stations
            .iter()
            .map(|s| {
                (
                    s.sysid,
                    StationTracker::new(s.sysid, opts.charged_pct).with_limits(limits.clone()),
                )
            })
            .collect();
        let execs = deployment
            .vehicles
            .iter()
            .map(|v| (v.sysid, VehicleExec::default()))
            .collect();
        Ok(Bridge {
            timeouts: SwapTimeouts::from(&deployment.bridge.timeouts).scaled(opts.time_scale),
            heartbeat: crate::link::own_heartbeat(deployment.bridge.heartbeat_type),
            deployment,
            opts,
            vehicles,
            stations,
            execs,
            pads,
            counter: StateCounter::default(),
            out: Outbox::new(),
            transmits: VecDeque::new(),
            publications: VecDeque::new(),
            next_heartbeat: 0,
            next_vehicle: 0,
            next_station: 0,
            next_mission: MISSION_PERIOD_MS,
            latest_plan: None,
            unknown: BTreeSet::new(),
            world: WorldModel::with_time_scale(opts.time_scale),
            handovers: Vec::new(),
            now: 0,
            persist: None,
            saved: Vec::new(),
        })
    }

    /// Persists the execution state in `file` on every change, and
    /// reconciles `record` (what the file held at start-up) UAV by UAV
    /// before commanding anything to them (see [`restart`]).
    pub fn with_state_file(
        mut self,
        file: crate::persist::StateFile,
        record: Option<crate::persist::BridgeRecord>,
    ) -> Self {
        let mut p = restart::Persistence::new(file, record);
        p.keep_only(|id| self.vehicles.contains_key(&id));
        for (id, rate) in p.drain_rates() {
            tracing::info!(
                uav = id,
                rate_per_s = rate,
                "restart: drain measured before kept"
            );
            self.world.restore_drain_rate(id, rate);
        }
        self.persist = Some(p);
        self
    }

    /// What the bridge measured of `sysid`'s drain (SoC per simulated
    /// second): its packs' or, after a restart, the state file's, until a
    /// new pack has evidence of its own.
    ///
    /// ```
    /// use bridge::core::{Bridge, BridgeOptions};
    /// use bridge::persist::{BridgeRecord, StateFile, UavRecord};
    /// use bridge::protocol::Peer;
    /// use droneport_model::deployment::Deployment;
    /// let scn = droneport_model::survey::builtin_survey().unwrap();
    /// let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
    /// let opts = BridgeOptions {
    ///     local: Peer { system_id: 190, component_id: 191 },
    ///     charged_pct: 95,
    ///     start_missions: false,
    ///     time_scale: 1.0,
    ///     execute: true,
    /// };
    /// let dir = tempfile::tempdir().unwrap();
    /// let (file, _) = StateFile::open(dir.path()).unwrap();
    /// // The bridge before the restart had measured UAV 1 at 1.3x.
    /// let mut uav1 = UavRecord::idle(1);
    /// uav1.drain_rate_per_s = Some(1.3 / 600.0);
    /// let b = Bridge::new(d, opts)
    ///     .unwrap()
    ///     .with_state_file(file, Some(BridgeRecord::new(vec![uav1])));
    /// assert_eq!(b.drain_rate(1), Some(1.3 / 600.0));
    /// assert_eq!(b.drain_rate(2), None);
    /// ```
    pub fn drain_rate(&self, sysid: u8) -> Option<f64> {
        self.world.drain_rate(sysid)
    }

    /// Whether `sysid` still waits for its reconciliation after a restart
    /// (nothing is commanded to it meanwhile).
    pub fn is_reconciling(&self, sysid: u8) -> bool {
        self.persist.as_ref().is_some_and(|p| p.is_pending(sysid))
    }

    /// Reconciles every UAV of the start-up record whose vehicle now
    /// reports enough.
    fn reconcile_pending(&mut self, now: Millis) {
        let Some(p) = self.persist.as_mut() else {
            return;
        };
        let ctx = context(&self.deployment, &self.opts, self.timeouts, &self.world);
        for (id, v) in &self.vehicles {
            if !p.is_pending(*id) {
                continue;
            }
            let ex = self.execs.get_mut(id).expect("configured");
            p.try_reconcile(now, v, &self.pads, &ctx, ex);
        }
    }

    /// Saves the record when any UAV's swap phase, station, plan or
    /// start changed since the last save.
    fn save_state(&mut self) {
        let Some(p) = self.persist.as_mut() else {
            return;
        };
        let world = &self.world;
        let deployment = &self.deployment;
        let drain_step = |id: u8| {
            let v = deployment.vehicles.iter().find(|v| v.sysid == id)?;
            let r = world.drain_rate(id)?;
            Some((r * v.max_flight_time_s / DRAIN_SAVE_STEP).round() as i64)
        };
        let now: Vec<_> = self
            .execs
            .iter()
            .map(|(id, ex)| {
                let swap = ex
                    .swap
                    .as_ref()
                    .map(|s| (s.phase(), s.order().station, s.order().plan_id));
                (*id, swap, ex.started, ex.sent_down, drain_step(*id))
            })
            .collect();
        if now != self.saved {
            p.dirty = true;
        }
        p.save_if_dirty(&self.execs, |id| world.drain_rate(id));
        if !p.dirty {
            self.saved = now;
        }
    }

    /// The deployment it runs.
    pub fn deployment(&self) -> &Deployment {
        &self.deployment
    }

    /// The latest version of the state counter.
    pub fn state_version(&self) -> u64 {
        self.counter.current()
    }

    /// One vehicle's tracker.
    pub fn vehicle(&self, sysid: u8) -> Option<&VehicleTracker> {
        self.vehicles.get(&sysid)
    }

    /// One station's tracker.
    pub fn station(&self, sysid: u8) -> Option<&StationTracker> {
        self.stations.get(&sysid)
    }

    /// Samples dropped as implausible, over every vehicle and station
    /// ([`crate::plausibility`]); each was logged when dropped.
    pub fn rejections(&self) -> Rejections {
        let mut r = Rejections::default();
        for v in self.vehicles.values() {
            r.add(v.rejections());
        }
        for s in self.stations.values() {
            r.add(s.rejections());
        }
        r
    }

    /// One vehicle's plan execution.
    pub fn exec(&self, sysid: u8) -> Option<&VehicleExec> {
        self.execs.get(&sysid)
    }

    /// Who holds each station's pad now: (station, holder).
    pub fn pad_holders(&self) -> Vec<(u8, Option<reservations::PadHolder>)> {
        self.pads
            .iter()
            .map(|(id, pad)| (*id, self.holder(*id, *pad)))
            .collect()
    }

    fn holder(&self, station: u8, pad: [f64; 3]) -> Option<reservations::PadHolder> {
        pad_holder(station, pad, self.pad_users())
    }

    fn pad_users(&self) -> impl Iterator<Item = reservations::PadUser<'_>> {
        self.vehicles.iter().map(|(id, v)| reservations::PadUser {
            state: v.current(),
            home_enu: v.home_enu(),
            exec: &self.execs[id],
        })
    }

    /// What `station` offers `uav`: its pad free (or already its own) and
    /// the charged packs not booked by others.
    pub fn availability(&self, station: u8, uav: u8) -> PadAvailability {
        let Some((_, pad)) = self.pads.iter().find(|(id, _)| *id == station) else {
            return PadAvailability {
                pad_free: false,
                packs: 0,
                expected: false,
            };
        };
        // Its own hold is no obstacle; another UAV on or over the pad is,
        // whoever holds it.
        let pad_free = self.holder(station, *pad).is_none_or(|h| h.uav == uav)
            && reservations::other_occupant(uav, station, *pad, self.pad_users()).is_none();
        let charged = self
            .stations
            .get(&station)
            .filter(|s| s.is_seen())
            .map_or(0, |s| s.current().charged);
        let others = self
            .execs
            .iter()
            .filter(|(id, _)| **id != uav)
            .map(|(_, ex)| ex);
        let own = self.execs.get(&uav).and_then(|ex| ex.swap.as_ref());
        let own_booked = own
            .is_some_and(|s| s.order().station == station && reservations::books_pack(s.phase()));
        let booked = booked_packs(station, others, &self.handovers);
        let packs = charged.saturating_sub(booked);
        let expected = self.execs.iter().any(|(id, ex)| {
            *id != uav
                && ex.swap.as_ref().is_some_and(|s| {
                    s.order().station == station
                        && s.phase() == SwapPhase::WaitPk
                        && !s.is_emergency()
                })
        });
        PadAvailability {
            pad_free,
            // Its own booked pack stays its own.
            packs: if own_booked { packs.max(1) } else { packs },
            expected,
        }
    }

    /// Feeds one received frame.
    pub fn handle_frame(&mut self, now: Millis, frame: &Frame) {
        self.now = now;
        let Ok(sysid) = u8::try_from(frame.header.system_id) else {
            return;
        };
        if self.vehicles.contains_key(&sysid) {
            self.set_pad_clear(sysid);
            self.set_station_slots(sysid);
            let v = self.vehicles.get_mut(&sysid).expect("checked");
            let believed = match v.receive(now, frame, &mut self.out) {
                Received::Believed(m) => {
                    if let Some(m) = m {
                        self.world.update_mission(m.clone());
                        self.publications.push_back(Publication::Mission(m));
                    }
                    true
                }
                // Nothing acts on an implausible frame (logged there).
                Received::Refused(_) | Received::Ignored => false,
            };
            if believed && let Some(from) = Peer::from_header(&frame.header) {
                let ex = self.execs.get_mut(&sysid).expect("configured");
                if let Some(c) = &mut ex.start_cmd
                    && let Some(o) = c.on_message(now, from, &frame.msg, &mut self.out)
                {
                    on_start_outcome(now, sysid, o, ex);
                }
                if let Some(c) = &mut ex.safe_cmd
                    && let Some(o) = c.on_message(now, from, &frame.msg, &mut self.out)
                {
                    tracing::info!(uav = sysid, ?o, "safe action command answered");
                    self.on_safe_cmd_outcome(now, sysid, o == CommandOutcome::Accepted);
                }
                let ex = self.execs.get_mut(&sysid).expect("configured");
                let v = self.vehicles.get(&sysid).expect("configured");
                let before = ex.swap.as_ref().map(|s| s.phase());
                if let Some(s) = &mut ex.swap {
                    let view = VehicleView::new(v.current(), v.home());
                    if let Some(o) = s.on_message(now, from, &frame.msg, &view, &mut self.out) {
                        ex.on_outcome(
                            sysid,
                            o,
                            v.current().mission_version,
                            self.counter.current(),
                        );
                    }
                }
                self.after_swap_step(now, sysid, before);
            }
        } else if let Some(s) = self.stations.get_mut(&sysid) {
            s.on_frame(now, frame);
        } else if self.unknown.insert(frame.header.system_id) {
            tracing::info!(sysid, "frames from a system not in the deployment: ignored");
        }
        self.publish_changes(now, false, false);
        self.drain_out();
        self.save_state();
    }

    /// Takes a plan from the planner. The newest counts; older or repeated
    /// ones are ignored; one that fails the whole-plan check
    /// ([`plan_check`]) is refused whole, logged and said on swap_status,
    /// and the plan held before stays.
    pub fn handle_plan(&mut self, now: Millis, plan: PlanMsg) {
        self.now = now;
        tracing::info!(
            plan_id = plan.plan_id,
            based_on_state_version = plan.based_on_state_version,
            status = ?plan.status,
            swaps = plan.swaps.len(),
            "plan received"
        );
        for s in &plan.swaps {
            tracing::info!(
                plan_id = plan.plan_id,
                uav = s.uav,
                station = s.station,
                after_waypoint = s.after_waypoint,
                mission_seq = ?s.mission_seq,
                depart_s = s.depart_s,
                arrive_station_s = s.arrive_station_s,
                resume_s = s.resume_s,
                "  swap"
            );
        }
        if let Some(last) = &self.latest_plan {
            if plan.planner_epoch == last.planner_epoch && plan.plan_id <= last.plan_id {
                tracing::warn!(
                    plan_id = plan.plan_id,
                    epoch = plan.planner_epoch,
                    latest = last.plan_id,
                    "plan not newer than the one held (same planner): ignored"
                );
                return;
            }
            if plan.planner_epoch != last.planner_epoch {
                tracing::info!(
                    epoch = plan.planner_epoch,
                    was = last.planner_epoch,
                    plan_id = plan.plan_id,
                    "plan of a new planner (restarted): it supersedes every earlier plan"
                );
            }
        }
        let refused = plan_check::check_plan(&plan, &self.plan_facts(&plan));
        if !refused.is_empty() {
            self.refuse_plan(now, &plan, &refused);
            return;
        }
        self.latest_plan = Some(plan);
        self.pick_all(now);
        self.drain_out();
        self.save_state();
    }

    /// The plan held: the newest taken (a refused one never is).
    pub fn latest_plan(&self) -> Option<&PlanMsg> {
        self.latest_plan.as_ref()
    }

    /// Acts on everything due at `now`; call it at [`Self::poll_timeout`]
    /// (earlier is harmless).
    pub fn handle_timeout(&mut self, now: Millis) {
        self.now = now;
        if self.opts.execute {
            self.reconcile_pending(now);
        }
        let ids: Vec<u8> = self.vehicles.keys().copied().collect();
        for sysid in &ids {
            let sysid = *sysid;
            self.set_pad_clear(sysid);
            self.set_station_slots(sysid);
            let v = self.vehicles.get_mut(&sysid).expect("configured");
            v.on_tick(now, &mut self.out);
            let ex = self.execs.get_mut(&sysid).expect("configured");
            if let Some(c) = &mut ex.start_cmd
                && let Some(o) = c.on_tick(now, &mut self.out)
            {
                on_start_outcome(now, sysid, o, ex);
            }
            if let Some(c) = &mut ex.safe_cmd
                && let Some(o) = c.on_tick(now, &mut self.out)
            {
                tracing::warn!(uav = sysid, ?o, "safe action command not answered");
                self.on_safe_cmd_outcome(now, sysid, false);
            }
            let ex = self.execs.get_mut(&sysid).expect("configured");
            let v = self.vehicles.get_mut(&sysid).expect("configured");
            let reconciling = self.persist.as_ref().is_some_and(|p| p.is_pending(sysid));
            if self.opts.start_missions && self.opts.execute && v.is_seen() && !reconciling {
                maybe_start(
                    now,
                    &VehicleInput::of(v),
                    ex,
                    self.opts.local,
                    &mut self.out,
                );
            }
            let before = ex.swap.as_ref().map(|s| s.phase());
            if let Some(s) = &mut ex.swap {
                let view = VehicleView::new(v.current(), v.home());
                if let Some(o) = s.on_tick(now, &view, &mut self.out) {
                    ex.on_outcome(
                        sysid,
                        o,
                        v.current().mission_version,
                        self.counter.current(),
                    );
                }
            }
            self.after_swap_step(now, sysid, before);
        }
        for s in self.stations.values_mut() {
            s.on_tick(now);
        }
        let stations = &self.stations;
        expire_handovers(now, &mut self.handovers, |id| {
            stations.get(&id).map(|s| *s.current())
        });
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + HEARTBEAT_PERIOD_MS;
            self.transmits
                .push_back(Transmit::Broadcast(self.heartbeat.clone()));
        }
        let vehicle_due = now >= self.next_vehicle;
        if vehicle_due {
            self.next_vehicle = now + VEHICLE_PERIOD_MS;
        }
        let station_due = now >= self.next_station;
        if station_due {
            self.next_station = now + STATION_PERIOD_MS;
        }
        self.publish_changes(now, vehicle_due, station_due);
        if now >= self.next_mission {
            self.next_mission = now + MISSION_PERIOD_MS;
            for v in self.vehicles.values() {
                if let Some(m) = v.mission() {
                    self.publications.push_back(Publication::Mission(m.clone()));
                }
            }
        }
        if vehicle_due && self.opts.execute {
            self.wait_pass(now);
            self.guard_pass(now);
            self.relaunch_pass(now);
            self.relaunch_steps(now);
        }
        self.pick_all(now);
        self.drain_out();
        self.save_state();
    }

    /// The next message to send.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.transmits.pop_front()
    }

    /// The next sample to publish.
    pub fn poll_publish(&mut self) -> Option<Publication> {
        self.publications.pop_front()
    }

    /// When [`Self::handle_timeout`] next has something to do.
    pub fn poll_timeout(&self) -> Millis {
        let mut t = Some(
            self.next_heartbeat
                .min(self.next_vehicle)
                .min(self.next_station)
                .min(self.next_mission),
        );
        for v in self.vehicles.values() {
            t = earliest(t, v.deadline());
        }
        for ex in self.execs.values() {
            t = earliest(t, ex.swap.as_ref().and_then(|s| s.deadline()));
            t = earliest(t, ex.start_cmd.as_ref().and_then(|c| c.deadline()));
            t = earliest(t, ex.safe_cmd.as_ref().and_then(|c| c.deadline()));
        }
        t.unwrap_or(self.now + VEHICLE_PERIOD_MS).max(self.now)
    }

    /// Tells a waiting swap whether its pad is clear (free, and a pack for
    /// it unless it waits for one to charge), and one on its way there
    /// whether another UAV is on or over the pad.
    fn set_pad_clear(&mut self, sysid: u8) {
        let Some((station, wait_for_pack)) = self.execs[&sysid]
            .swap
            .as_ref()
            .filter(|s| {
                let p = s.phase();
                (!holds_pad(p) || p == SwapPhase::ToStation) && !p.is_final()
            })
            .map(|s| (s.order().station, s.waits_for_pack()))
        else {
            return;
        };
        let a = self.availability(station, sysid);
        let clear = if wait_for_pack {
            a.pad_free
        } else {
            a.can_swap()
        };
        let model = self
            .deployment
            .vehicles
            .iter()
            .find(|vc| vc.sysid == sysid)
            .map(|vc| {
                context(&self.deployment, &self.opts, self.timeouts, &self.world)
                    .flight_model(vc, self.vehicles[&sysid].current())
            });
        if let Some(s) = self.execs.get_mut(&sysid).and_then(|ex| ex.swap.as_mut()) {
            s.set_pad_clear(clear);
            if let Some(model) = model {
                s.set_model(model);
            }
        }
    }

    /// Tells a swap what its station's slots hold as believed now (the
    /// station's part of the evidence that a pack was swapped).
    fn set_station_slots(&mut self, sysid: u8) {
        let required = self.deployment.bridge.plausibility.swap_needs_station;
        let Some(s) = self.execs.get_mut(&sysid).and_then(|ex| ex.swap.as_mut()) else {
            return;
        };
        let slots = self
            .stations
            .get(&s.order().station)
            .filter(|st| st.is_seen())
            .map(|st| st.current().slot_charge_pct);
        s.set_station_slots(slots, required);
    }

    /// After a swap was fed: records a pack handed over, and publishes the
    /// swap's status changes.
    fn after_swap_step(&mut self, now: Millis, sysid: u8, before: Option<SwapPhase>) {
        let ex = self.execs.get_mut(&sysid).expect("configured");
        let after = ex.swap.as_ref().map(|s| s.phase());
        if before == Some(SwapPhase::WaitPad) && after.is_none() {
            use shared_types::ipc::SafeAction;
            if matches!(
                ex.pending_failure_action(),
                Some(SafeAction::ReturnToLaunch | SafeAction::LandInPlace)
            ) {
                // The guard's own wait gave up: sent home or down, which
                // the guard leaves alone (as after its own abort).
                ex.guard_at = now.saturating_add(scaled_ms(ABORT_RETRY_MS, self.opts.time_scale));
            } else {
                // It gave up waiting and holds where it is, for the guard.
                ex.bridge_hold = true;
                ex.guard_at = now;
            }
        }
        if before == Some(SwapPhase::Swapping) && after != Some(SwapPhase::Swapping) {
            // Still there and past Swapping: the pack was handed over (a
            // swap that failed in Swapping has ended, its pack not taken).
            // Booked until the station shows it gone, unless the swap was
            // seen in the station's own reports (its count is down now).
            if let Some(station) = ex
                .swap
                .as_ref()
                .filter(|s| !s.station_showed_pack_taken())
                .map(|s| s.order().station)
                && after.is_some_and(|p| p != SwapPhase::Failed)
            {
                let charged_before = self
                    .stations
                    .get(&station)
                    .map_or(0, |s| s.current().charged);
                tracing::info!(
                    uav = sysid,
                    station,
                    "pack handed over: booked until the station shows it"
                );
                self.handovers.push(Handover {
                    station,
                    uav: sysid,
                    at: now,
                    charged_before,
                });
            }
        }
        self.swap_changes(now, sysid);
    }

    fn swap_changes(&mut self, now: Millis, sysid: u8) {
        let version = self.counter.current();
        let ex = self.execs.get_mut(&sysid).expect("configured");
        while let Some(mut st) = ex.take_status_change() {
            st.stamp_us = now.saturating_mul(1000);
            st.state_version = version;
            tracing::info!(
                uav = st.uav,
                station = st.station,
                plan_id = st.plan_id,
                phase = ?st.phase(),
                safe_action = ?st.safe_action(),
                reason = st.reason(),
                "swap status"
            );
            self.world.update_swap(&st);
            self.publications.push_back(Publication::Swap(st));
        }
    }

    /// Publishes vehicles and stations that changed materially, and all
    /// of them when due.
    fn publish_changes(&mut self, now: Millis, vehicle_due: bool, station_due: bool) {
        for (id, v) in self.vehicles.iter_mut() {
            if v.is_seen() && (vehicle_due || v.has_material_change()) {
                let s = v.state(now, &mut self.counter);
                let ex = self.execs.get_mut(id).expect("configured");
                if ex.mission_version != Some(s.mission_version) {
                    ex.mission_version = Some(s.mission_version);
                    ex.mission_changed_at = s.state_version;
                }
                self.world.update_vehicle(&s);
                self.publications.push_back(Publication::Vehicle(s));
            }
        }
        for (id, pad) in self.pads.clone() {
            let h = self.holder(id, pad);
            self.stations
                .get_mut(&id)
                .expect("configured")
                .set_pad_use(h.map(|h| h.uav), h.is_some_and(|h| h.swapping));
        }
        for s in self.stations.values_mut() {
            if s.is_seen() && (station_due || s.has_material_change()) {
                let st = s.state(now, &mut self.counter);
                self.world.update_station(&st);
                self.publications.push_back(Publication::Station(st));
            }
        }
    }

    /// Every seen vehicle picks (or keeps) its next swap from the latest plan.
    fn pick_all(&mut self, now: Millis) {
        if !self.opts.execute {
            return;
        }
        let Some(plan) = self.latest_plan.take() else {
            return;
        };
        let ids: Vec<u8> = self.vehicles.keys().copied().collect();
        for id in ids {
            let v = &self.vehicles[&id];
            if !v.is_seen() || self.is_reconciling(id) {
                continue;
            }
            let ctx = context(&self.deployment, &self.opts, self.timeouts, &self.world);
            ctx.pick(
                &plan,
                &VehicleInput::of(v),
                self.execs.get_mut(&id).expect("configured"),
            );
            self.set_pad_clear(id);
            self.swap_changes(now, id);
        }
        self.latest_plan = Some(plan);
    }

    /// Whether UAV `id` resumed from a swap and has flown no waypoint
    /// beyond its resume item since (on the same mission).
    fn no_waypoint_since_swap(&self, id: u8) -> bool {
        let (Some(ex), Some(v)) = (self.execs.get(&id), self.vehicles.get(&id)) else {
            return false;
        };
        let Some(f) = ex.finished.as_ref() else {
            return false;
        };
        let (Some(r), Some(m)) = (f.resumed_at, v.mission()) else {
            return false;
        };
        let current = v.current().mission_seq;
        m.mission_version == f.mission_version
            && !m.items.iter().any(|it| {
                it.seq > r && it.seq < current && droneport_model::route::is_route_point(it)
            })
    }

    /// Every UAV whose swap waits for a pad another UAV holds (holding
    /// near it, or not yet left: a guard's swap may have taken the pad a
    /// plan gave it) is sent to another station when its wait would end
    /// under the reserve and that one is reached above it
    /// ([`guard::better_than_waiting`]): the executor alone waits until its
    /// own pad is out of reach, when the others may be too.
    fn wait_pass(&mut self, now: Millis) {
        let waiting: Vec<(u8, u8, SwapPhase)> = self
            .execs
            .iter()
            .filter_map(|(id, ex)| {
                let s = ex.swap.as_ref()?;
                let station = s.order().station;
                let held = match s.phase() {
                    SwapPhase::WaitPad => true,
                    SwapPhase::WaitPk => !self.availability(station, *id).pad_free,
                    _ => false,
                };
                held.then_some((*id, station, s.phase()))
            })
            .collect();
        for (id, station, phase) in waiting {
            let Ok((scn, _)) = self.world.scenario(&self.deployment) else {
                return;
            };
            // Not yet left: never onto a pad another plan counts on (a
            // chain of swaps taken from each other's plans).
            let avail = |st: u8| {
                let a = self.availability(st, id);
                let taken = phase == SwapPhase::WaitPk && a.expected && st != station;
                PadAvailability {
                    pad_free: a.pad_free && !taken,
                    ..a
                }
            };
            let Some((to, predicted_soc)) = better_than_waiting(&scn, id, station, avail) else {
                if phase == SwapPhase::WaitPad && self.deployment.bridge.relaunch {
                    self.set_wait_land_floor(&scn, id, station);
                }
                continue;
            };
            let soc = f64::from(self.vehicles[&id].current().soc);
            let reason = format!(
                "the wait for the pad of station {station} would end under the reserve \
                 (SoC {soc:.2}, min {:.2}): station {to} has a free pad and a pack, \
                 {predicted_soc:.2} SoC on arrival",
                self.deployment.planner.min_soc
            );
            tracing::warn!(uav = id, station, to, "{reason}");
            let v = &self.vehicles[&id];
            let (mission_version, state_version) =
                (v.current().mission_version, self.counter.current());
            let ctx = context(&self.deployment, &self.opts, self.timeouts, &self.world);
            let ex = self.execs.get_mut(&id).expect("configured");
            ex.on_outcome(
                id,
                crate::swap::SwapOutcome::Failed {
                    phase,
                    reason: reason.clone(),
                    action: shared_types::ipc::SafeAction::DivertToStation,
                },
                mission_version,
                state_version,
            );
            ctx.guard(to, false, predicted_soc, &reason, &VehicleInput::of(v), ex);
            self.set_pad_clear(id);
            self.swap_changes(now, id);
        }
    }

    /// A UAV waiting by `station`'s held pad lands where it holds while
    /// the charge still covers landing and the hop onto the pad
    /// ([`hold_or_land::land_floor`], counted from where it is): hovering
    /// on until the executor gives up left only a field (a UAV landed 25 m
    /// from a pad at 0.20, the hop out of reach for good). Only once it
    /// is within a hop of the pad ([`droneport_model::live::HOP_RADIUS_M`]):
    /// on its way to the holding point the wait's own count (or the
    /// guard's hold's floor) decides; one landed where it entered the wait,
    /// far off, and never got back. Set only while the charge is above it:
    /// the executor lands as it crosses it.
    fn set_wait_land_floor(&mut self, scn: &droneport_model::Scenario, id: u8, station: u8) {
        let (Some(u), Some(st)) = (
            scn.uav_index(id).map(|i| &scn.uavs[i]),
            scn.stations.iter().find(|st| st.id == station),
        ) else {
            return;
        };
        let here = u.route.points[0];
        let off_m = (here.xy() - st.position.xy()).norm();
        tracing::debug!(uav = id, station, off_m, "waiting by a held pad");
        if off_m > droneport_model::live::HOP_RADIUS_M {
            return;
        }
        let floor =
            hold_or_land::land_floor(u, 0, here, st.position, self.deployment.planner.min_soc);
        // Already under it (arrived low): landing would not leave the hop
        // either; the wait's own count is all there is.
        let soc = f64::from(self.vehicles[&id].current().soc);
        if soc <= floor {
            return;
        }
        if let Some(s) = self.execs.get_mut(&id).and_then(|ex| ex.swap.as_mut()) {
            s.set_land_floor(floor);
        }
    }

    /// The safe action for every airborne UAV no swap covers.
    fn guard_pass(&mut self, now: Millis) {
        let candidates: Vec<(u8, bool)> = self
            .vehicles
            .iter()
            .filter_map(|(id, v)| {
                let s = v.current();
                let ex = &self.execs[id];
                let mode = AutoMode::from_custom_mode(s.custom_mode);
                let reconciling = self.persist.as_ref().is_some_and(|p| p.is_pending(*id));
                let eligible = ex.swap.is_none()
                    && !reconciling
                    && ex.safe_cmd.is_none()
                    && now >= ex.guard_at
                    && s.armed != 0
                    && s.landed_state == LANDED_IN_AIR
                    && !matches!(mode, Some(AutoMode::Rtl | AutoMode::Land));
                // A UAV the bridge itself put on hold is judged as if on
                // its mission: that is where it goes when nothing is near.
                eligible.then_some((*id, mode == Some(AutoMode::Mission) || ex.bridge_hold))
            })
            .collect();
        if candidates.is_empty() {
            return;
        }
        for (id, in_mission) in candidates {
            if self.execs[&id].relaunch.is_some() {
                continue; // climbing off the ground: the relaunch decides
            }
            // Judged on the scenario of now, made again for each UAV: a
            // decision for the one before reserves a pad and a pack.
            let scn = match self.world.scenario(&self.deployment) {
                Ok((scn, _)) => scn,
                Err(e) => {
                    tracing::debug!(error = %e, "reserve guard: no live scenario");
                    return;
                }
            };
            let Some(choice) = safe_choice(
                &scn,
                id,
                in_mission,
                |st| self.availability(st, id),
                guard::GuardPolicy {
                    on_failure: self.deployment.bridge.on_failure,
                    min_soc: self.deployment.planner.min_soc,
                    just_swapped: self.no_waypoint_since_swap(id),
                    relaunch: self.deployment.bridge.relaunch,
                },
            ) else {
                if let Some(u) = scn.uav_index(id).map(|i| &scn.uavs[i]) {
                    tracing::debug!(
                        uav = id,
                        in_mission,
                        planned_soc = u.soc,
                        soc_at_mission_end = u.soc - u.soc_use(u.original_time()),
                        reserve = scn.min_soc,
                        "reserve guard: nothing to do"
                    );
                }
                let ex = self.execs.get_mut(&id).expect("configured");
                if ex.bridge_hold {
                    // Held by the bridge after waiting for a pad, with no
                    // need to act now: back to the mission, where the plan
                    // or this guard decides again.
                    ex.bridge_hold = false;
                    let reason = "stopped waiting for the pad and nothing is near the reserve: \
                                  back to the mission";
                    tracing::warn!(uav = id, "reserve guard: {reason}");
                    ex.safe_cmd = Some(
                        CommandSender::new(
                            Peer::autopilot(id),
                            Command::set_mode_auto_mission(),
                            now,
                            &mut self.out,
                        )
                        .with_local(self.opts.local),
                    );
                    ex.report_decision(id, shared_types::ipc::SafeAction::ContinueMission, reason);
                    self.swap_changes(now, id);
                }
                continue;
            };
            self.execs.get_mut(&id).expect("configured").bridge_hold = false;
            let soc = f64::from(self.vehicles[&id].current().soc);
            let pad_free = match &choice {
                SafeChoice::Swap { station, .. } | SafeChoice::WaitForPack { station, .. } => {
                    self.availability(*station, id).pad_free
                }
                _ => false,
            };
            let reason = choice.reason(soc, self.deployment.planner.min_soc, pad_free);
            if let Some(u) = scn.uav_index(id).map(|i| &scn.uavs[i]) {
                tracing::info!(
                    uav = id,
                    in_mission,
                    planned_soc = u.soc,
                    mission_left_s = u.original_time(),
                    soc_at_mission_end = u.soc - u.soc_use(u.original_time()),
                    max_flight_time_s = u.max_flight_time_s,
                    speed_mps = u.speed_mps,
                    learned = ?self.world.learned(&self.deployment, id),
                    pads = ?scn
                        .stations
                        .iter()
                        .map(|st| (st.id, st.free_at_s, st.held_by, self.availability(st.id, id)))
                        .collect::<Vec<_>>(),
                    "reserve guard: the UAV as judged"
                );
            }
            let ctx = context(&self.deployment, &self.opts, self.timeouts, &self.world);
            let v = &self.vehicles[&id];
            let ex = self.execs.get_mut(&id).expect("configured");
            ex.guard_at = now.saturating_add(scaled_ms(GUARD_RETRY_MS, self.opts.time_scale));
            match choice {
                SafeChoice::Swap {
                    station,
                    predicted_soc,
                }
                | SafeChoice::WaitForPack {
                    station,
                    predicted_soc,
                } => ctx.guard(
                    station,
                    matches!(choice, SafeChoice::WaitForPack { .. }),
                    predicted_soc,
                    &reason,
                    &VehicleInput::of(v),
                    ex,
                ),
                SafeChoice::HoldOrLand {
                    station,
                    predicted_soc,
                    land_floor,
                } => {
                    ctx.guard(
                        station,
                        false,
                        predicted_soc,
                        &reason,
                        &VehicleInput::of(v),
                        ex,
                    );
                    if let Some(s) = ex.swap.as_mut() {
                        s.set_land_floor(land_floor);
                    }
                }
                SafeChoice::Abort { action, .. } => {
                    tracing::warn!(uav = id, ?action, "reserve guard: {reason}");
                    let cmd = if action == shared_types::ipc::SafeAction::LandInPlace {
                        Command::land()
                    } else {
                        Command::return_to_launch()
                    };
                    ex.safe_cmd = Some(
                        CommandSender::new(Peer::autopilot(id), cmd, now, &mut self.out)
                            .with_local(self.opts.local),
                    );
                    ex.guard_at =
                        now.saturating_add(scaled_ms(ABORT_RETRY_MS, self.opts.time_scale));
                    ex.report_decision(id, action, &reason);
                }
            }
            self.set_pad_clear(id);
            self.swap_changes(now, id);
        }
    }

    fn drain_out(&mut self) {
        for o in self.out.drain() {
            self.transmits.push_back(Transmit::To {
                system: o.target_system,
                msg: o.msg,
            });
        }
    }
}

/// `ms` of the vehicles' time on the bridge's clock at speed-up `scale`:
/// the guard's retries as frequent in flight time as on real vehicles (5 s
/// at 60x was 5 minutes of flight).
fn scaled_ms(ms: Millis, scale: f64) -> Millis {
    if scale > 1.0 && scale.is_finite() {
        ((ms as f64 / scale) as Millis).max(1)
    } else {
        ms
    }
}

/// The context swaps are picked and built in.
fn context<'a>(
    deployment: &'a Deployment,
    opts: &BridgeOptions,
    timeouts: SwapTimeouts,
    world: &'a WorldModel,
) -> ExecContext<'a> {
    ExecContext {
        deployment,
        local: opts.local,
        timeouts,
        time_scale: opts.time_scale,
        world: Some(world),
    }
}

#[cfg(test)]
mod plausibility_tests;

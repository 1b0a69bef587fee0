//! The whole live system in one process on one simulated clock, after
//! quinn-proto's `Pair`: the simulator's [`World`] (PX4-like vehicles,
//! Droneport stations), the sans-IO [`Bridge`] core and the sans-IO
//! [`LivePlanner`], wired together in memory. Every MAVLink message crosses
//! as bytes (encoded by the sender, framed and decoded by the receiver, as
//! on UDP), every IPC sample as the value the service would carry, so the
//! same code runs as in the processes, only without sockets and sleeps: a
//! whole flight with swaps and faults takes a fraction of a second and
//! replays exactly.
//!
//! [`Pair::run`] steps until every UAV is done or the time limit, checking
//! the safety invariants at every step ([`Invariants`]); faults
//! ([`Fault`]) are injected at their simulated times.

pub mod campaign;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use bridge::core::{Bridge, BridgeOptions, Publication, Transmit};
use bridge::persist::StateFile;
use bridge::protocol::Peer;
use droneport_model::Scenario;
use droneport_model::deployment::Deployment;
use mavlink::dialects::common::MavMessage;
use planner::live::LivePlanner;
use planner::search::Limits;
use shared_types::ipc::{MissionMsg, PlanMsg, StationState, SwapPhase, SwapStatus, VehicleState};
use simulator::{Landed, Node, World, WorldConfig};

/// Simulation step, seconds (the simulator's default).
pub const DT_S: f64 = 0.02;
/// Horizontal distance within which a UAV on the ground stands on a pad.
pub const PAD_RADIUS_M: f64 = 3.0;
/// Telemetry is whole percent: the truth may be one report step below the
/// reserve the plans keep.
pub const SOC_TOLERANCE: f64 = 0.01;

/// A fault injected at a simulated time.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// The planner process dies at `at_s`, a new one (new epoch) starts
    /// `down_s` later.
    KillPlanner { at_s: f64, down_s: f64 },
    /// The bridge dies at `at_s` (its commands in flight lost); a new one
    /// starts `down_s` later from the state file.
    KillBridge { at_s: f64, down_s: f64 },
    /// The telemetry link of `uav` drops both ways from `at_s` for `for_s`.
    LinkLoss { uav: u8, at_s: f64, for_s: f64 },
}

impl Fault {
    fn at_s(&self) -> f64 {
        match self {
            Fault::KillPlanner { at_s, .. }
            | Fault::KillBridge { at_s, .. }
            | Fault::LinkLoss { at_s, .. } => *at_s,
        }
    }
}

/// What was seen, and the first broken invariant.
#[derive(Debug, Clone, Default)]
pub struct Invariants {
    /// Lowest true SoC per UAV.
    pub lowest_soc: BTreeMap<u8, f64>,
    /// The first SoC below the reserve: (simulated second, what).
    pub soc_violation: Option<(f64, String)>,
    /// The first pad held or stood on by two UAVs: (simulated second, what).
    pub pad_violation: Option<(f64, String)>,
    /// Swaps the stations performed.
    pub swaps: u32,
    /// Decisions the bridge published with a reason (safe actions).
    pub decisions: Vec<(f64, u8, String)>,
    /// Samples of the simulator the bridge dropped as implausible, over
    /// every bridge of the run (a new mission said by one report only,
    /// believed at the next, is no such sample): the simulator must say
    /// only what a vehicle can.
    pub implausible: u64,
    /// Plans the bridge refused whole (its word on swap_status, UAV 0):
    /// (simulated second, plan id, reason).
    pub refused_plans: Vec<(f64, u64, String)>,
}

/// What `b` dropped as implausible, first sightings of a mission change
/// apart (see [`Invariants::implausible`]).
fn implausible(b: &Bridge) -> u64 {
    let r = b.rejections();
    r.total() - r.get(bridge::plausibility::Field::MissionChange)
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub invariants: Invariants,
    /// Simulated seconds flown.
    pub t_s: f64,
    /// UAVs whose mission was flown to its end.
    pub done: Vec<u8>,
    /// UAVs landed and disarmed on a station pad without finishing
    /// (waiting for a pack), or by one to hop onto it
    /// ([`crate::waits_by_pad`]), with the last reason the bridge gave.
    pub waiting: Vec<(u8, String)>,
    /// UAVs landed and disarmed elsewhere (home, a field) without
    /// finishing, with the last reason the bridge gave: safe, but only
    /// right for a UAV whose mission cannot be completed at all (the
    /// campaign's [`campaign::beyond_its_pack`]).
    pub down: Vec<(u8, String)>,
    /// UAVs neither done nor waiting safely.
    pub unfinished: Vec<u8>,
}

impl Outcome {
    /// Every invariant held and every UAV finished or waits on a pad.
    pub fn safe(&self) -> bool {
        self.invariants.soc_violation.is_none()
            && self.invariants.pad_violation.is_none()
            && self.unfinished.is_empty()
            && self.down.is_empty()
    }
}

/// The system on one clock.
pub struct Pair {
    pub world: World,
    pub bridge: Option<Bridge>,
    pub planner: Option<LivePlanner>,
    deployment: Deployment,
    min_soc: f64,
    opts: BridgeOptions,
    state_dir: PathBuf,
    _state_tmp: tempfile::TempDir,
    /// Simulated time, milliseconds.
    pub now_ms: u64,
    seq: BTreeMap<u8, u8>,
    faults: Vec<Fault>,
    /// Restarts due: (at ms, which).
    restarts: Vec<(u64, Restart)>,
    /// Links down: (uav, until ms).
    link_down: Vec<(u8, u64)>,
    epoch: u64,
    /// What the IPC services hold for a late subscriber (their history).
    history: History,
    pub invariants: Invariants,
    last_reason: BTreeMap<u8, String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Restart {
    Planner,
    Bridge,
}

#[derive(Debug, Default)]
struct History {
    vehicles: BTreeMap<u8, VehicleState>,
    stations: BTreeMap<u8, StationState>,
    missions: BTreeMap<u8, MissionMsg>,
    swaps: BTreeMap<u8, SwapStatus>,
}

impl Pair {
    /// `scn`'s fleet in the simulator (with `config`), a bridge with
    /// `--start-missions` and a live planner, all at time 0.
    pub fn new(scn: &Scenario, config: WorldConfig) -> Pair {
        let deployment = Deployment::for_scenario(scn, 14540, 14600).expect("a geodetic scenario");
        let world = World::from_scenario(scn, config);
        let opts = BridgeOptions {
            local: Peer {
                system_id: deployment.bridge.sysid,
                component_id: deployment.bridge.compid,
            },
            charged_pct: deployment.bridge.charged_pct,
            start_missions: true,
            time_scale: 1.0,
            execute: true,
        };
        let tmp = tempfile::tempdir().expect("a temp dir");
        let state_dir = tmp.path().join("bridge-state");
        let mut p = Pair {
            world,
            bridge: None,
            planner: None,
            min_soc: deployment.planner.min_soc,
            deployment,
            opts,
            state_dir,
            _state_tmp: tmp,
            now_ms: 0,
            seq: BTreeMap::new(),
            faults: Vec::new(),
            restarts: Vec::new(),
            link_down: Vec::new(),
            epoch: 0,
            history: History::default(),
            invariants: Invariants::default(),
            last_reason: BTreeMap::new(),
        };
        p.start_bridge();
        p.start_planner();
        p
    }

    /// Injects `faults` at their times.
    pub fn with_faults(mut self, mut faults: Vec<Fault>) -> Pair {
        faults.sort_by(|a, b| b.at_s().total_cmp(&a.at_s()));
        self.faults = faults;
        self
    }

    /// Without a planner: the bridge's own safe actions alone.
    pub fn without_planner(mut self) -> Pair {
        self.planner = None;
        self
    }

    /// The deployment changed by `f` before anything runs (the bridge
    /// and planner started again on it, at time 0).
    pub fn configure(mut self, f: impl FnOnce(&mut Deployment)) -> Pair {
        assert_eq!(self.now_ms, 0, "configured before the run");
        f(&mut self.deployment);
        let with_planner = self.planner.is_some();
        self.start_bridge();
        if with_planner {
            self.epoch = 0;
            self.start_planner();
        }
        self
    }

    /// The deployment the bridge and planner run.
    pub fn deployment(&self) -> &Deployment {
        &self.deployment
    }

    fn start_bridge(&mut self) {
        let (file, record) = StateFile::open(&self.state_dir).expect("the state dir");
        let b = Bridge::new(self.deployment.clone(), self.opts)
            .expect("a valid bridge")
            .with_state_file(file, record);
        self.bridge = Some(b);
    }

    fn start_planner(&mut self) {
        self.epoch += 1;
        let mut p = LivePlanner::new(self.deployment.clone(), Limits::default(), self.epoch)
            .expect("a valid deployment");
        // A new subscriber gets the services' history.
        let now = Duration::from_millis(self.now_ms);
        for m in self.history.missions.values() {
            p.on_mission(now, m.clone());
        }
        for s in self.history.vehicles.values() {
            p.on_vehicle(now, s);
        }
        for s in self.history.stations.values() {
            p.on_station(now, s);
        }
        for s in self.history.swaps.values() {
            p.on_swap(now, s);
        }
        self.planner = Some(p);
    }

    fn link_up(&self, sysid: u8) -> bool {
        !self.link_down.iter().any(|(id, _)| *id == sysid)
    }

    fn node_of(&self, sysid: u8) -> Option<Node> {
        if let Some(i) = self.world.vehicle_index(sysid) {
            return Some(Node::Vehicle(i));
        }
        self.world
            .stations
            .iter()
            .position(|s| s.sysid == sysid)
            .map(Node::Station)
    }

    /// A world message as the bridge receives it: encoded by its sender,
    /// framed and decoded by the bridge's link layer.
    fn deliver_to_bridge(&mut self, node: Node, msg: &MavMessage) {
        let (sysid, compid) = self.world.ids(node);
        if !self.link_up(sysid) {
            return;
        }
        let seq = self.seq.entry(sysid).or_default();
        let bytes = simulator::mav::encode_station_battery(sysid, compid, *seq, msg);
        *seq = seq.wrapping_add(1);
        let Some(b) = self.bridge.as_mut() else {
            return;
        };
        for f in bridge::link::decode_datagram(&bytes) {
            b.handle_frame(self.now_ms, &f);
        }
    }

    /// A bridge message as the world receives it, and its replies.
    fn deliver_to_world(&mut self, target: Node, msg: &MavMessage) {
        let (sysid, _) = self.world.ids(target);
        if !self.link_up(sysid) {
            return;
        }
        let (own, comp) = (self.opts.local.system_id, self.opts.local.component_id);
        let bytes = droneport_mav::encode(own, comp, 0, msg);
        for (h, m) in simulator::mav::decode_all(&bytes) {
            let from = (h.system_id as u8, h.component_id);
            for reply in self.world.handle(target, &m, from) {
                self.deliver_to_bridge(target, &reply);
            }
        }
    }

    /// One simulation step.
    pub fn step(&mut self) {
        self.now_ms += (DT_S * 1000.0).round() as u64;
        let now_s = self.now_ms as f64 / 1000.0;
        self.inject(now_s);
        for (node, msg) in self.world.step(DT_S) {
            self.deliver_to_bridge(node, &msg);
        }
        if let Some(b) = self.bridge.as_mut()
            && self.now_ms >= b.poll_timeout()
        {
            b.handle_timeout(self.now_ms);
        }
        self.exchange();
        self.check(now_s);
    }

    /// Moves everything the bridge and the planner want out, until quiet.
    fn exchange(&mut self) {
        for _ in 0..8 {
            let mut moved = false;
            while let Some(t) = self.bridge.as_mut().and_then(|b| b.poll_transmit()) {
                moved = true;
                match t {
                    Transmit::To { system, msg } => {
                        if let Some(n) = self.node_of(system) {
                            self.deliver_to_world(n, &msg);
                        }
                    }
                    Transmit::Broadcast(msg) => {
                        let nodes: Vec<Node> = (0..self.world.vehicles.len())
                            .map(Node::Vehicle)
                            .chain((0..self.world.stations.len()).map(Node::Station))
                            .collect();
                        for n in nodes {
                            self.deliver_to_world(n, &msg);
                        }
                    }
                }
            }
            let now = Duration::from_millis(self.now_ms);
            while let Some(p) = self.bridge.as_mut().and_then(|b| b.poll_publish()) {
                moved = true;
                self.publish(now, p);
            }
            let plan: Option<PlanMsg> = self.planner.as_mut().and_then(|p| {
                if p.poll_timeout().is_some_and(|t| t <= now) {
                    p.handle_timeout(now);
                }
                p.poll_plan(now)
            });
            if let (Some(plan), Some(b)) = (plan, self.bridge.as_mut()) {
                moved = true;
                b.handle_plan(self.now_ms, plan);
            }
            if !moved {
                break;
            }
        }
    }

    fn publish(&mut self, now: Duration, p: Publication) {
        match p {
            Publication::Vehicle(s) => {
                self.history.vehicles.insert(s.sysid, s);
                if let Some(pl) = self.planner.as_mut() {
                    pl.on_vehicle(now, &s);
                }
            }
            Publication::Station(s) => {
                self.history.stations.insert(s.sysid, s);
                if let Some(pl) = self.planner.as_mut() {
                    pl.on_station(now, &s);
                }
            }
            Publication::Mission(m) => {
                self.history.missions.insert(m.sysid, m.clone());
                if let Some(pl) = self.planner.as_mut() {
                    pl.on_mission(now, m);
                }
            }
            Publication::Swap(s) => {
                if s.uav == 0 && s.reason().starts_with("plan refused") {
                    self.invariants.refused_plans.push((
                        self.now_ms as f64 / 1000.0,
                        s.plan_id,
                        s.reason().to_string(),
                    ));
                }
                self.history.swaps.insert(s.uav, s);
                if !s.reason().is_empty() {
                    self.last_reason.insert(s.uav, s.reason().to_string());
                    self.invariants.decisions.push((
                        self.now_ms as f64 / 1000.0,
                        s.uav,
                        s.reason().to_string(),
                    ));
                }
                if let Some(pl) = self.planner.as_mut() {
                    pl.on_swap(now, &s);
                }
            }
        }
    }

    fn inject(&mut self, now_s: f64) {
        let now = self.now_ms;
        self.link_down.retain(|(_, until)| *until > now);
        while self.faults.last().is_some_and(|f| f.at_s() <= now_s) {
            let f = self.faults.pop().expect("checked");
            tracing::warn!(t_s = now_s, ?f, "fault injected");
            match f {
                Fault::KillPlanner { down_s, .. } => {
                    self.planner = None;
                    self.restarts
                        .push((now + (down_s * 1000.0) as u64, Restart::Planner));
                }
                Fault::KillBridge { down_s, .. } => {
                    if let Some(b) = self.bridge.take() {
                        self.invariants.implausible += implausible(&b);
                    }
                    self.restarts
                        .push((now + (down_s * 1000.0) as u64, Restart::Bridge));
                }
                Fault::LinkLoss { uav, for_s, .. } => {
                    self.link_down.push((uav, now + (for_s * 1000.0) as u64));
                }
            }
        }
        let due: Vec<Restart> = self
            .restarts
            .iter()
            .filter(|(t, _)| *t <= now)
            .map(|(_, r)| *r)
            .collect();
        self.restarts.retain(|(t, _)| *t > now);
        for r in due {
            tracing::warn!(t_s = now_s, ?r, "restarted");
            match r {
                Restart::Planner => self.start_planner(),
                Restart::Bridge => self.start_bridge(),
            }
        }
    }

    /// The invariants at this step, from the simulator's truth and the
    /// bridge's reservations.
    fn check(&mut self, now_s: f64) {
        let inv = &mut self.invariants;
        for v in &self.world.vehicles {
            let low = inv.lowest_soc.entry(v.sysid).or_insert(f64::INFINITY);
            *low = low.min(v.soc);
            if v.soc < self.min_soc - SOC_TOLERANCE - 1e-9 && inv.soc_violation.is_none() {
                inv.soc_violation = Some((
                    now_s,
                    format!(
                        "UAV {} at SoC {:.4}, below min {:.2} (landed {:?}, armed {})",
                        v.sysid, v.soc, self.min_soc, v.landed, v.armed
                    ),
                ));
            }
        }
        for st in &self.world.stations {
            let on: Vec<u8> = self
                .world
                .vehicles
                .iter()
                .filter(|v| {
                    v.landed == Landed::OnGround
                        && (v.pos.x - st.position.x).hypot(v.pos.y - st.position.y) <= PAD_RADIUS_M
                })
                .map(|v| v.sysid)
                .collect();
            if on.len() > 1 && inv.pad_violation.is_none() {
                inv.pad_violation = Some((
                    now_s,
                    format!("UAVs {on:?} on the pad of station {} at once", st.sysid),
                ));
            }
        }
        if let Some(b) = &self.bridge {
            for st in &self.deployment.stations {
                let expecting: Vec<u8> = self
                    .deployment
                    .vehicles
                    .iter()
                    .filter(|v| {
                        b.exec(v.sysid)
                            .and_then(|ex| ex.swap.as_ref())
                            .is_some_and(|s| {
                                s.order().station == st.sysid
                                    && bridge::core::reservations::holds_pad(s.phase())
                            })
                    })
                    .map(|v| v.sysid)
                    .collect();
                if expecting.len() > 1 && inv.pad_violation.is_none() {
                    inv.pad_violation = Some((
                        now_s,
                        format!(
                            "UAVs {expecting:?} hold the pad of station {} at once",
                            st.sysid
                        ),
                    ));
                }
            }
        }
        inv.swaps = self.world.stations.iter().map(|s| s.swaps_done()).sum();
    }

    /// Every UAV finished its mission, or stands disarmed on a pad.
    fn settled(&self) -> bool {
        self.world
            .vehicles
            .iter()
            .all(|v| (v.mission_done() || self.on_pad(v).is_some()) && !v.armed)
    }

    fn on_pad(&self, v: &simulator::Vehicle) -> Option<u8> {
        (v.landed == Landed::OnGround)
            .then(|| {
                self.world.stations.iter().find(|st| {
                    (v.pos.x - st.position.x).hypot(v.pos.y - st.position.y) <= PAD_RADIUS_M
                })
            })
            .flatten()
            .map(|st| st.sysid)
    }

    /// Steps until every UAV is done or waits on a pad (and the faults
    /// are over), or `limit_s` of simulated time; then judges the run.
    pub fn run(&mut self, limit_s: f64) -> Outcome {
        let mut settled_for = 0u32;
        while (self.now_ms as f64) / 1000.0 < limit_s {
            self.step();
            let quiet = self.faults.is_empty() && self.restarts.is_empty();
            // Settled for 2 simulated minutes: a waiting UAV stays waiting.
            settled_for = if quiet && self.settled() {
                settled_for + 1
            } else {
                0
            };
            if settled_for as f64 * DT_S >= 120.0 {
                break;
            }
        }
        self.outcome()
    }

    /// The judgement of the run so far.
    pub fn outcome(&self) -> Outcome {
        let mut done = Vec::new();
        let mut waiting = Vec::new();
        let mut down = Vec::new();
        let mut unfinished = Vec::new();
        for v in &self.world.vehicles {
            let reason = self.last_reason.get(&v.sysid).cloned();
            if v.mission_done() && !v.armed {
                done.push(v.sysid);
            } else if v.armed || v.landed != Landed::OnGround {
                unfinished.push(v.sysid);
            } else if let Some(r) = reason {
                let by_pad = self.world.stations.iter().any(|st| {
                    let off = (v.pos.x - st.position.x).hypot(v.pos.y - st.position.y);
                    crate::waits_by_pad(off, &r)
                });
                match self.on_pad(v) {
                    Some(_) => waiting.push((v.sysid, r)),
                    None if by_pad => waiting.push((v.sysid, r)),
                    None => down.push((v.sysid, r)),
                }
            } else {
                unfinished.push(v.sysid);
            }
        }
        let mut invariants = self.invariants.clone();
        invariants.implausible += self.bridge.as_ref().map_or(0, implausible);
        Outcome {
            invariants,
            t_s: self.now_ms as f64 / 1000.0,
            done,
            waiting,
            down,
            unfinished,
        }
    }

    /// The swap phase the bridge has for `uav`, if it runs and has one.
    pub fn phase(&self, uav: u8) -> Option<SwapPhase> {
        self.bridge
            .as_ref()?
            .exec(uav)?
            .swap
            .as_ref()
            .map(|s| s.phase())
    }
}

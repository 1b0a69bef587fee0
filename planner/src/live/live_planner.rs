//! [`LivePlanner`]: the live planner's decisions without any IO, in the
//! style of quinn-proto's `Connection`. The caller feeds it samples and the
//! time, asks it for plans ([`LivePlanner::poll_plan`]) and for when it
//! next wants to be asked ([`LivePlanner::poll_timeout`]). Time is a
//! [`Duration`] since a start the caller chooses, never read from a clock
//! here, so a simulated clock drives it as well as `planner run`'s
//! `Instant`.

use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

use droneport_model::deployment::Problem;
use shared_types::PlanStatus;
use shared_types::ipc::{
    MissionMsg, PlanMsg, PlanSwap, StationState, SwapPhase, SwapStatus, VehicleState,
};

use super::failsafe::{SeenThresholds, check_failsafe};
use super::{Deployment, ReplanReason, Snapshot, WorldModel};
use crate::model::Scenario;
use crate::search::replan::{Freeze, LastPlan, ReplanStats, Replanner, UnderWay};
use crate::search::{Limits, Solution, SolveStats};

/// At most one plan per this interval: a burst of changes (a fleet coming
/// up, every vehicle's state at once) is planned for once, at its end; a
/// lone change is planned for at once.
pub const MIN_PLAN_INTERVAL: Duration = Duration::from_millis(200);

/// The shortest periodic replan, whatever `replan_period_s` says.
pub const MIN_REPLAN_PERIOD: Duration = Duration::from_millis(100);

/// How long a new mission waits for its vehicle's state of the same
/// `mission_version`. The bridge publishes a vehicle's new mission just
/// before the state that describes progress on it; planning in between
/// would plan the new items from the old mission's progress, and miss
/// that state's `state_version`.
pub const MISSION_SETTLE: Duration = Duration::from_millis(500);

/// Why a [`LivePlanner`] cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum LivePlannerError {
    /// The deployment fails [`Deployment::validate`]: every problem found.
    #[error("invalid deployment: {}", .0.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
    Deployment(Vec<Problem>),
    /// `planner.replan_period_s` is no number of seconds a `Duration` holds.
    #[error("planner.replan_period_s: expected a finite number of seconds > 0, got {0}")]
    ReplanPeriod(f64),
    /// The epoch is 0, which consumers read as "no epoch".
    #[error("epoch: expected a nonzero number, got 0")]
    ZeroEpoch,
}

/// A solve the live planner wants done, taken from
/// [`LivePlanner::start_solve`]: the world as it was then, and what a plan
/// of it is based on. Solve [`SolveJob::scenario`] anywhere (a worker
/// thread) and give the solution to [`LivePlanner::finish_solve`].
#[derive(Debug)]
pub struct SolveJob {
    scenario: Scenario,
    snapshot: Snapshot,
    reason: ReplanReason,
    /// The newest state version consumed when the job was made: its plan's
    /// `based_on_state_version`, however many samples come while solving.
    state_version: u64,
    /// Which `start_solve` of its planner made it.
    seq: u64,
    /// When: [`MIN_PLAN_INTERVAL`] counts from here, so a change that came
    /// during a long solve is solved for as soon as it is finished.
    started: Duration,
    /// The last plan, to replan from (`None`: there is none).
    previous: Option<LastPlan>,
    /// What the replan keeps as the last plan had it.
    freeze: Freeze,
}

impl SolveJob {
    /// The scenario to solve.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// What its plan will be based on (see [`SolveJob`]).
    pub fn state_version(&self) -> u64 {
        self.state_version
    }

    /// Solve it with `replanner`: incrementally from the last plan, with
    /// its swaps under way and within the commit horizon kept; without a
    /// last plan, or when that finds none, cold, leaving out the UAVs that
    /// keep the fleet infeasible ([`crate::search::partial::solve_leaving_out`]).
    pub fn solve(&self, replanner: &mut Replanner) -> (Solution, ReplanStats) {
        replanner.replan(&self.scenario, self.previous.as_ref(), &self.freeze)
    }
}

/// What the last plan was made for and how its solve went, for logs.
#[derive(Debug, Clone)]
pub struct PlanInfo {
    /// The plan's `plan_id`.
    pub plan_id: u64,
    /// Why it was made.
    pub reason: ReplanReason,
    /// Optimal, feasible, infeasible or unsolved.
    pub status: PlanStatus,
    /// Why there is no plan (infeasible or unsolved), as the search says.
    pub why_not: Option<String>,
    /// Swaps in the plan.
    pub swaps: usize,
    /// The plan's `energy_soc`.
    pub energy_soc: f64,
    /// The plan's `based_on_state_version`.
    pub state_version: u64,
    /// The search's counters and times.
    pub stats: SolveStats,
    /// How the replan went (tables relaxed, swaps kept, churn); `None`
    /// for a solve by another solver.
    pub replan: Option<ReplanStats>,
}

/// Which kind of sample a `state_version` came from (vehicles and stations
/// count apart, and a restarted bridge counts from 0 again).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Source {
    Vehicle,
    Station,
}

/// The live planner: world model, replan decisions, solving, plan ids and
/// epoch. See the module docs for how it is driven.
#[derive(Debug)]
pub struct LivePlanner {
    deployment: Deployment,
    planner: Replanner,
    world: WorldModel,
    epoch: u64,
    period: Duration,
    plan_id: u64,
    /// The latest time the caller gave.
    now: Duration,
    /// What the last plan was made from, when.
    last: Option<(Snapshot, Duration)>,
    /// The last plan with a plan in it, to replan from.
    last_plan: Option<LastPlan>,
    last_info: Option<PlanInfo>,
    /// When the periodic replan is next due; `None` before the first plan
    /// and while it is due.
    next_periodic: Option<Duration>,
    periodic_due: bool,
    /// A sample arrived that may make a plan due.
    dirty: bool,
    /// A plan is due but held back (min interval, a settling mission) until then.
    held_until: Option<Duration>,
    /// Per sample source, the latest `state_version` consumed.
    versions: HashMap<(Source, u8), u64>,
    /// Per vehicle, the `mission_version` of its latest state and mission.
    state_missions: HashMap<u8, u32>,
    missions: HashMap<u8, u32>,
    /// Vehicles whose new mission waits for their state, until when.
    settling: BTreeMap<u8, Duration>,
    thresholds: SeenThresholds,
    /// Jobs made by [`Self::start_solve`]; the one out, if any.
    jobs: u64,
    out: Option<u64>,
}

/// The periodic replan interval, at least [`MIN_REPLAN_PERIOD`]. An error,
/// not `Duration::from_secs_f64`'s panic, for a value no `Duration` holds
/// (NaN, infinite, beyond u64 seconds).
fn replan_period(s: f64) -> Result<Duration, LivePlannerError> {
    Duration::try_from_secs_f64(s)
        .map(|d| d.max(MIN_REPLAN_PERIOD))
        .map_err(|_| LivePlannerError::ReplanPeriod(s))
}

impl LivePlanner {
    /// A live planner for `deployment`, searching within `limits`, whose
    /// plans carry `epoch` (nonzero; a fresh one per process start, so
    /// that a restarted planner's plan ids, counting from 1 again, are
    /// never taken for the old planner's). `planner.max_nodes`, when set,
    /// replaces `limits.max_nodes`.
    ///
    /// ```
    /// use planner::live::{Deployment, LivePlanner};
    /// use planner::search::Limits;
    /// use std::time::Duration;
    ///
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/deployment.toml");
    /// let d = Deployment::load(path.as_ref()).unwrap();
    /// let mut p = LivePlanner::new(d.clone(), Limits::default(), 7).unwrap();
    /// assert_eq!(p.epoch(), 7);
    /// // Nothing heard yet: nothing to plan, no deadline.
    /// assert!(p.poll_plan(Duration::ZERO).is_none());
    /// assert_eq!(p.poll_timeout(), None);
    /// // Epoch 0 and a replan period no Duration holds are refused.
    /// assert!(LivePlanner::new(d.clone(), Limits::default(), 0).is_err());
    /// let mut inf = d;
    /// inf.planner.replan_period_s = f64::INFINITY;
    /// let e = LivePlanner::new(inf, Limits::default(), 1).unwrap_err();
    /// assert!(e.to_string().contains("planner.replan_period_s"), "{e}");
    /// ```
    pub fn new(
        deployment: Deployment,
        mut limits: Limits,
        epoch: u64,
    ) -> Result<Self, LivePlannerError> {
        if epoch == 0 {
            return Err(LivePlannerError::ZeroEpoch);
        }
        let period = replan_period(deployment.planner.replan_period_s)?;
        deployment
            .validate()
            .map_err(LivePlannerError::Deployment)?;
        if let Some(n) = deployment.planner.max_nodes {
            limits.max_nodes = n.max(1);
        }
        if let Some(ms) = deployment.planner.time_limit_ms {
            // Validated: finite, in [1, MAX_TIME_LIMIT_MS].
            limits.time_limit = Duration::try_from_secs_f64(ms / 1e3).ok();
        }
        Ok(Self {
            deployment,
            planner: Replanner::new(limits),
            world: WorldModel::default(),
            epoch,
            period,
            plan_id: 0,
            now: Duration::ZERO,
            last: None,
            last_plan: None,
            last_info: None,
            next_periodic: None,
            periodic_due: false,
            dirty: false,
            held_until: None,
            versions: HashMap::new(),
            state_missions: HashMap::new(),
            missions: HashMap::new(),
            settling: BTreeMap::new(),
            thresholds: SeenThresholds::new(),
            jobs: 0,
            out: None,
        })
    }

    /// Samples stamped on a clock `time_scale` times slower than the
    /// vehicles' (a simulator's speed-up): what the world model learns is
    /// per vehicle second. Call before any sample.
    pub fn with_time_scale(mut self, time_scale: f64) -> Self {
        self.world = WorldModel::with_time_scale(time_scale);
        self
    }

    /// The epoch every plan of this planner carries.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The deployment it plans for.
    pub fn deployment(&self) -> &Deployment {
        &self.deployment
    }

    /// What it knows of the world now.
    pub fn world(&self) -> &WorldModel {
        &self.world
    }

    /// The search limits its solves use (the deployment's applied): what a
    /// worker's own [`Replanner`] is made with.
    pub fn limits(&self) -> Limits {
        self.planner.limits()
    }

    /// Whether a job from [`Self::start_solve`] is out, not yet finished.
    pub fn is_solving(&self) -> bool {
        self.out.is_some()
    }

    /// Why the last plan was made and how its solve went (for logs).
    pub fn last_plan(&self) -> Option<&PlanInfo> {
        self.last_info.as_ref()
    }

    /// The newest `state_version` of any vehicle or station sample consumed
    /// (the latest of each source): what a plan solved now is based on.
    pub fn newest_state_version(&self) -> u64 {
        self.versions.values().copied().max().unwrap_or(0)
    }

    fn tick(&mut self, now: Duration) {
        self.now = self.now.max(now);
    }

    /// Takes a vehicle's state. Positions alone keep the bridge's
    /// `state_version`: only a new version can make a plan due, so the
    /// world is judged (a scenario build) only then, not on every 10 Hz
    /// sample of a large fleet. Warns when the vehicle's PX4 battery
    /// failsafe would act before the planner's reserve.
    pub fn on_vehicle(&mut self, now: Duration, s: &VehicleState) {
        self.tick(now);
        let min_soc = self.deployment.planner.min_soc;
        if self.deployment.vehicles.iter().any(|v| v.sysid == s.sysid) {
            check_failsafe(min_soc, s, &mut self.thresholds);
        }
        // On any difference, not only a higher one: a restarted bridge
        // counts from 0 again.
        let old = self
            .versions
            .insert((Source::Vehicle, s.sysid), s.state_version);
        self.dirty |= old != Some(s.state_version);
        self.state_missions.insert(s.sysid, s.mission_version);
        if self.missions.get(&s.sysid) == Some(&s.mission_version) {
            self.settling.remove(&s.sysid);
        }
        self.world.update_vehicle(s);
    }

    /// Takes a station's state (a new `state_version` may make a plan due).
    pub fn on_station(&mut self, now: Duration, s: &StationState) {
        self.tick(now);
        let old = self
            .versions
            .insert((Source::Station, s.sysid), s.state_version);
        self.dirty |= old != Some(s.state_version);
        self.world.update_station(s);
    }

    /// Takes a vehicle's mission. A new `mission_version` that the
    /// vehicle's state does not report yet holds plans back until it does,
    /// for at most [`MISSION_SETTLE`].
    pub fn on_mission(&mut self, now: Duration, m: MissionMsg) {
        self.tick(now);
        self.dirty = true;
        let new = self.missions.insert(m.sysid, m.mission_version) != Some(m.mission_version);
        let configured = self.deployment.vehicles.iter().any(|v| v.sysid == m.sysid);
        if self.state_missions.get(&m.sysid) == Some(&m.mission_version) {
            self.settling.remove(&m.sysid);
        } else if new && configured {
            self.settling.insert(m.sysid, now + MISSION_SETTLE);
        }
        self.world.update_mission(m);
    }

    /// Takes a swap status from the bridge.
    pub fn on_swap(&mut self, now: Duration, s: &SwapStatus) {
        self.tick(now);
        self.dirty = true;
        self.world.update_swap(s);
    }

    /// Lets the time pass: the periodic replan falls due, settling
    /// missions stop holding plans back. [`Self::poll_plan`] does this
    /// too, so a caller may call either at a deadline.
    pub fn handle_timeout(&mut self, now: Duration) {
        self.tick(now);
        if self.next_periodic.is_some_and(|t| t <= now) {
            self.next_periodic = None;
            self.periodic_due = true;
        }
        self.settling.retain(|_, until| *until > now);
    }

    /// When [`Self::poll_plan`] next wants to be called: the periodic
    /// replan, the end of a hold (min interval, settling mission), or the
    /// latest time given when samples wait to be judged. `None`: not until
    /// the next sample, or while a solve is out (nothing can start before
    /// it is finished).
    pub fn poll_timeout(&self) -> Option<Duration> {
        if self.is_solving() {
            return None;
        }
        let judge = (self.dirty && self.held_until.is_none()).then_some(self.now);
        [judge, self.held_until, self.next_periodic]
            .into_iter()
            .flatten()
            .min()
    }

    /// The plan due at `now`, if any: solved when the world changed
    /// materially since the last plan ([`WorldModel::replan_reason`]), or
    /// the last plan is older than `replan_period_s`; at most one per
    /// [`MIN_PLAN_INTERVAL`]. Its `based_on_state_version` is
    /// [`Self::newest_state_version`], its `planner_epoch` the epoch.
    ///
    /// ```
    /// use planner::live::{Deployment, LivePlanner};
    /// use planner::search::Limits;
    /// use shared_types::ipc::StationState;
    /// use std::time::Duration;
    ///
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/deployment.toml");
    /// let d = Deployment::load(path.as_ref()).unwrap();
    /// let mut p = LivePlanner::new(d.clone(), Limits::default(), 7).unwrap();
    /// let mut st = StationState::unknown(d.stations[0].sysid);
    /// st.state_version = 3;
    /// p.on_station(Duration::from_millis(10), &st);
    /// // Judged at once, but no vehicle to plan for: no plan, no deadline.
    /// assert_eq!(p.poll_timeout(), Some(Duration::from_millis(10)));
    /// assert!(p.poll_plan(Duration::from_millis(10)).is_none());
    /// assert_eq!(p.poll_timeout(), None);
    /// assert_eq!(p.newest_state_version(), 3);
    /// ```
    pub fn poll_plan(&mut self, now: Duration) -> Option<PlanMsg> {
        let job = self.start_solve(now)?;
        let (sol, stats) = job.solve(&mut self.planner);
        self.finish_replan(now, job, sol, Some(stats))
    }

    /// The solve due at `now`, if any, as [`Self::poll_plan`] decides, for
    /// the caller to run elsewhere; `None` while one is out. Samples keep
    /// being taken meanwhile; a change they bring is planned for by the
    /// next job, once this one is finished.
    ///
    /// ```
    /// use planner::live::{Deployment, LivePlanner};
    /// use planner::search::Limits;
    /// use std::time::Duration;
    ///
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/deployment.toml");
    /// let d = Deployment::load(path.as_ref()).unwrap();
    /// let mut p = LivePlanner::new(d, Limits::default(), 7).unwrap();
    /// // No vehicle heard: nothing to solve.
    /// assert!(p.start_solve(Duration::ZERO).is_none());
    /// assert!(!p.is_solving());
    /// ```
    pub fn start_solve(&mut self, now: Duration) -> Option<SolveJob> {
        self.handle_timeout(now);
        if self.is_solving() {
            return None;
        }
        self.held_until = None;
        let last = self.last.as_ref().map(|(s, _)| s);
        let changed = if self.dirty {
            self.world.replan_reason(&self.deployment, last)
        } else {
            None
        };
        if changed.is_none() {
            self.dirty = false;
        }
        let reason = changed.or_else(|| self.periodic_due.then_some(ReplanReason::Periodic))?;
        let interval_end = self.last.as_ref().map(|(_, t)| *t + MIN_PLAN_INTERVAL);
        let hold = [
            interval_end.filter(|t| *t > now),
            self.settling.values().copied().max(),
        ]
        .into_iter()
        .flatten()
        .max();
        if hold.is_some() {
            self.held_until = hold;
            return None;
        }
        self.dirty = false;
        self.periodic_due = false;
        let (scn, snap) = match self.world.scenario(&self.deployment) {
            Ok(x) => x,
            Err(e) => {
                tracing::debug!("not planning: {e}");
                if self.last.is_some() {
                    self.next_periodic = Some(now + self.period);
                }
                return None;
            }
        };
        self.jobs += 1;
        self.out = Some(self.jobs);
        Some(SolveJob {
            scenario: scn,
            state_version: self.newest_state_version().max(snap.state_version),
            snapshot: snap,
            reason,
            seq: self.jobs,
            started: now,
            previous: self.last_plan.clone(),
            freeze: self.freeze(),
        })
    }

    /// What a replan now keeps: swaps leaving within the commit horizon,
    /// and those the bridge has started whose UAV is not on its way to
    /// the pad or on it (those the live scenario already places on the
    /// pad): a UAV waiting near a held pad keeps that station.
    fn freeze(&self) -> Freeze {
        let under_way = self
            .world
            .swap_statuses()
            .filter(|s| s.phase() == Some(SwapPhase::WaitPad))
            .map(|s| UnderWay {
                uav: s.uav,
                station: s.station,
            })
            .collect();
        Freeze {
            horizon_s: self.deployment.planner.commit_horizon_s,
            under_way,
        }
    }

    /// The plan of a job from [`Self::start_solve`], solved as `sol`,
    /// published at `now`: based on the state version the job saw, not
    /// the newest one now (the bridge judges staleness by it). `None` for
    /// a job that is not the one out (finished already).
    pub fn finish_solve(&mut self, now: Duration, job: SolveJob, sol: Solution) -> Option<PlanMsg> {
        self.finish_replan(now, job, sol, None)
    }

    /// [`Self::finish_solve`] of a job solved by [`SolveJob::solve`], with
    /// how its replan went (for [`PlanInfo::replan`]).
    pub fn finish_replan(
        &mut self,
        now: Duration,
        job: SolveJob,
        sol: Solution,
        replan: Option<ReplanStats>,
    ) -> Option<PlanMsg> {
        if self.out != Some(job.seq) {
            tracing::warn!(
                job = job.seq,
                "a solve that is not out was handed back: ignored"
            );
            return None;
        }
        self.out = None;
        self.tick(now);
        let now = self.now;
        let SolveJob {
            scenario: scn,
            mut snapshot,
            reason,
            state_version,
            started,
            ..
        } = job;
        snapshot.set_predictions(&scn, &sol.swaps);
        self.plan_id += 1;
        let file = crate::report::plan_file(&scn, &sol);
        let msg = PlanMsg {
            plan_id: self.plan_id,
            planner_epoch: self.epoch,
            based_on_state_version: state_version,
            status: sol.status,
            energy_soc: file.objective.map_or(f64::INFINITY, |o| o.energy_soc),
            bound: sol.bound,
            swaps: file.swaps.iter().map(PlanSwap::from).collect(),
            created_us: u64::try_from(now.as_micros()).unwrap_or(u64::MAX),
        };
        self.last_info = Some(PlanInfo {
            plan_id: msg.plan_id,
            reason,
            status: sol.status,
            why_not: sol.reason.clone(),
            swaps: msg.swaps.len(),
            energy_soc: msg.energy_soc,
            state_version: msg.based_on_state_version,
            stats: sol.stats,
            replan,
        });
        self.last_plan =
            matches!(sol.status, PlanStatus::Optimal | PlanStatus::Feasible).then(|| {
                let plan = LastPlan::new(&scn, &sol.swaps);
                // A partial plan's bound is that of a smaller fleet.
                if sol.reason.is_none() {
                    plan.with_bound(&scn, sol.bound)
                } else {
                    plan
                }
            });
        self.last = Some((snapshot, started));
        self.next_periodic = Some(now + self.period);
        Some(msg)
    }
}

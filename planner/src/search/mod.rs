//! Finding the plan: per-UAV relaxation tables ([`relax`]), the joint A*
//! ([`joint`]), and turning its result into a checked [`Solution`] with a
//! status and, when there is no plan, the reason.

pub mod bound;
mod clock;
pub mod construct;
mod explain;
pub mod first;
mod first_phase;
pub mod improve;
pub mod joint;
pub mod partial;
pub mod relax;
pub mod replan;

use std::time::Instant;

pub use clock::{CLOCK_EVERY, Clock, Deadline, Never};
pub use joint::{Limits, Search, SearchResult, SubProblem};
pub use relax::{SwapOption, UavTable};
use shared_types::PlanStatus;

use crate::model::Scenario;

/// The planner's answer for a scenario.
#[derive(Debug, Clone)]
pub struct Solution {
    pub status: PlanStatus,
    /// Per UAV (scenario order), its swaps as `(k, station index)`, k increasing.
    pub swaps: Vec<Vec<(usize, usize)>>,
    /// Total detour energy of `swaps` (SoC).
    pub energy: f64,
    /// Proven lower bound on the optimal energy (inf when infeasible).
    pub bound: f64,
    /// Why there is no plan (infeasible or unsolved).
    pub reason: Option<String>,
    pub stats: SolveStats,
}

/// Effort and timing of one solve.
#[derive(Debug, Clone, Copy, Default)]
pub struct SolveStats {
    pub expanded: u64,
    pub generated: u64,
    pub peak_arena_bytes: usize,
    /// Model tables and search, wall clock.
    pub solve_ms: f64,
    /// Per-UAV relaxation alone.
    pub relaxation_ms: f64,
    /// The clock expired: the plan (if any) is the best found by then.
    pub timed_out: bool,
    /// Wall clock from the start of the solve to its first valid plan
    /// (the construction's, else the dive's); `None` without one.
    pub first_plan_ms: Option<f64>,
    /// Whether the first plan came from [`construct`] (else the dive).
    pub constructed: bool,
}

/// A reusable planner: keeps its search buffers between solves, so a live
/// process reserves its memory once.
#[derive(Debug, Default)]
pub struct Planner {
    search: Search,
    pub limits: Limits,
    /// This solve's first plan from [`first::quick_plan`] on the full
    /// tables, for [`Planner::search_phases`] to start from.
    seed: Option<improve::Decisions>,
}

impl Planner {
    pub fn new(limits: Limits) -> Self {
        Planner {
            search: Search::default(),
            limits,
            seed: None,
        }
    }

    /// Bytes the search's node arena and open list hold reserved (what
    /// [`Limits::max_nodes`] costs; the peak in use is
    /// [`SolveStats::peak_arena_bytes`]).
    ///
    /// ```
    /// use planner::search::{Limits, Planner};
    /// let planner = Planner::new(Limits::default());
    /// assert_eq!(planner.reserved_bytes(), 0); // reserved by the first solve
    /// ```
    pub fn reserved_bytes(&self) -> usize {
        self.search.reserved_bytes()
    }

    /// Plan battery swaps for a scenario.
    ///
    /// ```
    /// use planner::scenario;
    /// use planner::search::{Limits, Planner};
    /// let toml = r#"
    ///     frame = "local"
    ///     [planner]
    ///     min_soc = 0.2
    ///     safety_margin_s = 10.0
    ///     [[uav]]
    ///     id = 1
    ///     speed_mps = 1.0
    ///     max_flight_time_s = 100.0
    ///     soc = 1.0
    ///     position = [0.0, 0.0, 0.0]
    ///     waypoints = [[30.0, 0.0, 0.0], [60.0, 0.0, 0.0], [90.0, 0.0, 0.0]]
    ///     [[station]]
    ///     id = 201
    ///     position = [60.0, 5.0, 0.0]
    ///     batteries = 1
    ///     swap_time_s = 30.0
    /// "#;
    /// let scn = scenario::from_toml(toml, "doc.toml".as_ref(), ".".as_ref(), "doc").unwrap();
    /// let sol = Planner::new(Limits::default()).solve(&scn);
    /// assert_eq!(sol.status, shared_types::PlanStatus::Optimal);
    /// // 90 s of flight on a 100 s battery above 20 %: one swap, after P2 at
    /// // (60, 0), 5 m from the station there and back.
    /// assert_eq!(sol.swaps[0], vec![(2, 0)]);
    /// assert!((sol.energy - 0.1).abs() < 1e-12);
    /// ```
    pub fn solve(&mut self, scn: &Scenario) -> Solution {
        let mut deadline = Deadline::after(self.limits.time_limit);
        self.solve_until(scn, &mut deadline)
    }

    /// [`Planner::solve`] until `clock` expires (instead of
    /// `limits.time_limit`): anytime, the best plan found by then with its
    /// proven bound, `Feasible` unless the bound proves it optimal, and
    /// `Unsolved` only when no plan was found at all.
    ///
    /// ```
    /// use planner::generate::{RandomParams, random};
    /// use planner::scenario::{MissionSource, build};
    /// use planner::search::{Limits, Planner};
    /// use shared_types::PlanStatus;
    /// let p = RandomParams { seed: 1, uavs: 16, ..RandomParams::default() };
    /// let file = random(&p).unwrap();
    /// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
    /// // A clock that expires at its 40th check: deterministic, unlike time.
    /// let mut checks = 0;
    /// let mut clock = || {
    ///     checks += 1;
    ///     checks >= 40
    /// };
    /// let sol = Planner::new(Limits::default()).solve_until(&scn, &mut clock);
    /// assert!(sol.stats.timed_out);
    /// assert_eq!(sol.status, PlanStatus::Feasible);
    /// assert!(sol.bound <= sol.energy && sol.bound.is_finite());
    /// ```
    pub fn solve_until(&mut self, scn: &Scenario, clock: &mut dyn Clock) -> Solution {
        let t0 = Instant::now();
        // The first plan before the tables (large fleets under a deadline),
        // and the tables, or the answer when the deadline came first.
        let (tables, quick, mut stats) = match self.first_and_tables(scn, t0, clock) {
            Ok(ready) => ready,
            Err(answer) => return *answer,
        };
        let no_plan = |status, reason: String, stats: SolveStats, bound| Solution {
            status,
            swaps: vec![Vec::new(); scn.uavs.len()],
            energy: f64::INFINITY,
            bound,
            reason: Some(reason),
            stats,
        };
        if let Some(reason) = explain::before_search(scn, &tables) {
            stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
            return no_plan(PlanStatus::Infeasible, reason, stats, f64::INFINITY);
        }
        self.seed = quick.and_then(|q| first::onto(&tables, &q));
        self.search.prepare(scn, &tables, &self.limits);
        let (mut r, plan) = self.search_then_bound(scn, &tables, &mut stats, t0, clock);
        self.seed = None;
        if !r.complete {
            // The relaxation's own sum is proven too, and is sometimes
            // higher than what a short search settled for.
            r.bound = r.bound.max(first::finished_bound(&tables, None));
        }
        stats.timed_out = r.timed_out;
        let swaps = plan.map(|plan| first::swaps_of(&tables, &plan));
        stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        let Some(swaps) = swaps else {
            return if r.complete {
                no_plan(
                    PlanStatus::Infeasible,
                    explain::after_search(scn, &tables, &r),
                    stats,
                    f64::INFINITY,
                )
            } else if r.timed_out {
                let reason = format!(
                    "the {} ran out before a valid plan was found \
                     (proven lower bound {:.6} SoC); raise --time-limit-ms",
                    self.time_given(),
                    r.bound
                );
                no_plan(PlanStatus::Unsolved, reason, stats, r.bound)
            } else {
                let reason = format!(
                    "the search budget of {} nodes ran out before a valid plan was found \
                     (proven lower bound {:.6} SoC); raise --max-nodes",
                    self.limits.max_nodes, r.bound
                );
                no_plan(PlanStatus::Unsolved, reason, stats, r.bound)
            };
        };
        first::checked_solution(scn, swaps, r.complete, r.bound, stats)
    }
}

impl Planner {
    /// "time limit of N ms", or "time given" for a caller's own clock.
    fn time_given(&self) -> String {
        self.limits
            .time_limit
            .map_or("time given".to_string(), |t| {
                format!("time limit of {} ms", t.as_millis())
            })
    }

    /// Construct a first plan ([`construct`]); without one, dive for it
    /// (without a time limit, dive also after it, for a cheaper one).
    /// Improve it by re-planning small groups of UAVs; then A* from
    /// scratch with that plan as the incumbent, which either proves it
    /// optimal, finds better, or leaves a proven bound. When `clock`
    /// expires, the phases left are skipped: the plan is the best so far,
    /// the bound the best proven by a whole-problem run. `planned` gets the
    /// time of the first plan (the bound's share of the time follows it).
    fn search_phases(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        stats: &mut SolveStats,
        t0: Instant,
        clock: &mut dyn Clock,
        planned: &std::cell::Cell<Option<Instant>>,
    ) -> (SearchResult, Option<improve::Decisions>) {
        let planned_now = || planned.set(Some(Instant::now()));
        let collect = |search: &Search| collect_best(scn, search);
        // The first plan before the tables, when there is one: at that
        // scale the construction on the full tables mostly gives the same
        // plan (surveys of 64-128 UAVs) or one 3 % cheaper (random
        // 128x500x54) for 30-70 ms the improvement uses better.
        let (built, effort) = match self.seed.take() {
            Some(seed) => (Some(seed), construct::Effort::default()),
            None => construct::construct(scn, tables, construct::Budget::default(), clock),
        };
        // The clock said its time is up once: every later run must know it.
        let mut expired = || true;
        let clock: &mut dyn Clock = if effort.timed_out {
            &mut expired
        } else {
            clock
        };
        if let Some(plan) = built {
            planned_now();
            stats
                .first_plan_ms
                .get_or_insert(t0.elapsed().as_secs_f64() * 1e3);
            stats.constructed = true;
            // The dive, for a plan cheaper than the one built, when there is
            // no deadline (with one it mostly ate the improvement's time:
            // BENCHMARKS.md, "First plan"); else the root alone. Either way
            // a proven bound of the whole problem.
            let root_only = Limits {
                max_nodes: 1,
                dive_steps: if self.limits.time_limit.is_none() {
                    self.limits.dive_steps
                } else {
                    0
                },
                ..self.limits
            };
            let active = vec![true; scn.uavs.len()];
            let fixed_used = vec![0; scn.stations.len()];
            let sub = SubProblem {
                active: &active,
                fixed: &[],
                fixed_used: &fixed_used,
                // A dive plan as cheap as the built one wins the tie: without
                // a deadline the plans stay those the dive-first search gave.
                incumbent: improve::plan_energy(tables, &plan) + 2.0 * joint::ENERGY_EPS,
            };
            let r = self
                .search
                .run_sub_until(scn, tables, &root_only, &sub, clock);
            stats.expanded += r.expanded;
            stats.generated += r.generated;
            stats.peak_arena_bytes = stats.peak_arena_bytes.max(r.peak_bytes);
            let plan = if r.found { collect(&self.search) } else { plan };
            if r.complete {
                // Searched to the end: the plan in hand is optimal.
                return (r, Some(plan));
            }
            return self.improve_and_prove(scn, tables, stats, clock, plan, r);
        }
        let dive_only = Limits {
            max_nodes: 1,
            ..self.limits
        };
        let r = self.search.run_until(scn, tables, &dive_only, clock);
        stats.expanded += r.expanded;
        stats.generated += r.generated;
        stats.peak_arena_bytes = stats.peak_arena_bytes.max(r.peak_bytes);
        if r.found {
            planned_now();
            stats.first_plan_ms = Some(t0.elapsed().as_secs_f64() * 1e3);
        }
        if r.complete || !r.found {
            // The dive settled it, or found nothing: A* alone decides.
            let limits = Limits {
                dive_steps: 0,
                ..self.limits
            };
            if r.complete || r.timed_out {
                let plan = r.found.then(|| collect(&self.search));
                return (r, plan);
            }
            let r = self.search.run_until(scn, tables, &limits, clock);
            stats.expanded += r.expanded;
            stats.generated += r.generated;
            stats.peak_arena_bytes = stats.peak_arena_bytes.max(r.peak_bytes);
            if r.found && stats.first_plan_ms.is_none() {
                stats.first_plan_ms = Some(t0.elapsed().as_secs_f64() * 1e3);
            }
            let plan = r.found.then(|| collect(&self.search));
            return (r, plan);
        }
        let plan = collect(&self.search);
        if r.timed_out {
            return (r, Some(plan));
        }
        self.improve_and_prove(scn, tables, stats, clock, plan, r)
    }

    /// Re-plan small groups of UAVs of `plan` ([`improve`]), then A* on
    /// the whole problem with the result as its incumbent. `first` is the
    /// result of the whole-problem run that gave (or accompanied) `plan`:
    /// its bound is proven.
    fn improve_and_prove(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        stats: &mut SolveStats,
        clock: &mut dyn Clock,
        mut plan: improve::Decisions,
        first: SearchResult,
    ) -> (SearchResult, Option<improve::Decisions>) {
        let incumbent_of = |plan: &improve::Decisions| improve::plan_energy(tables, plan);
        if self.search.timed_out() {
            let r = SearchResult {
                energy: incumbent_of(&plan),
                found: true,
                timed_out: true,
                complete: false,
                ..first
            };
            return (r, Some(plan));
        }
        self.improve_plan(scn, tables, &mut plan, stats, clock);
        let incumbent = incumbent_of(&plan);
        if self.search.timed_out() {
            let r = SearchResult {
                energy: incumbent,
                found: true,
                timed_out: true,
                complete: false,
                ..first
            };
            return (r, Some(plan));
        }
        let active = vec![true; scn.uavs.len()];
        let fixed_used = vec![0; scn.stations.len()];
        let sub = SubProblem {
            active: &active,
            fixed: &[],
            fixed_used: &fixed_used,
            incumbent,
        };
        let limits = Limits {
            dive_steps: 0,
            ..self.limits
        };
        let mut r = self.search.run_sub_until(scn, tables, &limits, &sub, clock);
        if !r.complete {
            r.bound = r.bound.max(first.bound); // both proven
        }
        stats.expanded += r.expanded;
        stats.generated += r.generated;
        stats.peak_arena_bytes = stats.peak_arena_bytes.max(r.peak_bytes);
        if r.found {
            plan = collect_best(scn, &self.search);
        }
        (r, Some(plan))
    }
}

/// The last run's best plan, per UAV.
fn collect_best(scn: &Scenario, search: &Search) -> improve::Decisions {
    let mut plan = vec![Vec::new(); scn.uavs.len()];
    for &(u, o) in search.best() {
        plan[u as usize].push(o);
    }
    plan.iter_mut().for_each(|p| p.sort_unstable());
    plan
}

/// Nodes per re-planning of a group of UAVs.
const IMPROVE_NODES: usize = 5_000;
/// Dive steps per re-planning of a group.
const IMPROVE_DIVE: usize = 1_000;
/// UAVs re-planned together.
const IMPROVE_GROUP: usize = 4;
/// Passes over the fleet at most.
const IMPROVE_PASSES: usize = 3;
/// Expansions all re-plannings of one solve may use together.
const IMPROVE_BUDGET: u64 = 300_000;

impl Planner {
    /// Re-plans groups of UAVs of `plan` against the others' fixed
    /// windows ([`improve`]) with the solve's improvement budget, counting
    /// its nodes in `stats`: the step both the first-plan path and the
    /// search take.
    fn improve_plan(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        plan: &mut improve::Decisions,
        stats: &mut SolveStats,
        clock: &mut dyn Clock,
    ) {
        let sub_limits = Limits {
            max_nodes: self.limits.max_nodes.min(IMPROVE_NODES),
            dive_steps: self.limits.dive_steps.min(IMPROVE_DIVE),
            ..self.limits
        };
        let e = improve::improve(
            scn,
            tables,
            &mut self.search,
            &sub_limits,
            plan,
            improve::Budget {
                group: IMPROVE_GROUP,
                passes: IMPROVE_PASSES,
                expansions: IMPROVE_BUDGET,
            },
            clock,
        );
        stats.expanded += e.expanded;
        stats.generated += e.generated;
    }
}

/// Plan with a fresh [`Planner`].
pub fn solve(scn: &Scenario, limits: Limits) -> Solution {
    Planner::new(limits).solve(scn)
}

//! Incremental replanning: a replan after a small change starts from the
//! last plan instead of from nothing.
//!
//! 1. Tables: only the UAVs whose inputs changed are relaxed again
//!    ([`TableCache`]).
//! 2. The last plan is carried over by names that survive a replan
//!    ([`LastPlan`]: UAV id, the route point's mission seq or position,
//!    station id); what the new scenario cannot name is dropped, and a UAV
//!    whose carried part is no longer valid (SoC, windows, batteries, a pad
//!    taken) is broken ([`carry`]).
//! 3. Frozen: a UAV with a swap under way ([`UnderWay`]) or leaving within
//!    the commit horizon keeps its whole carried plan (its windows and
//!    packs are fixed for the others), so a swap about to be flown is never
//!    moved at the last moment.
//! 4. Repair: the broken UAVs are planned again by the joint search
//!    against everyone else's carried swaps, as [`super::improve`] does
//!    for a group.
//! 5. Proof: when the new scenario only restricts the last one (less
//!    charge, fewer packs, a pad held longer: [`restricts`]) the last
//!    solve's bound still holds ([`Proof`]), and a carried plan that
//!    reaches it is optimal with no search. Otherwise A* over the UAVs not
//!    frozen with the repaired plan as its incumbent. It replaces the
//!    incumbent only by a plan cheaper by more than
//!    [`super::joint::ENERGY_EPS`], so between plans of equal energy the
//!    previous one stays: swaps do not flip between equal plans.
//!
//! `Optimal` then means optimal given the frozen UAVs' plans (with none
//! frozen, optimal outright).
//!
//! Anything that fails (no last plan, a repair that finds nothing, a plan
//! the model refuses) falls back to the cold solve, as before: never worse
//! than a cold replan, only slower by the failed attempt.

mod cache;
mod carry;
mod changes;
mod proof;

use std::time::Instant;

pub use cache::TableCache;
pub use carry::{Carried, KeyedSwap, LastPlan, PointKey, UnderWay, alone_ok, carry, point_keys};
pub use changes::Change;
pub use proof::{Proof, restricts};
use shared_types::PlanStatus;

use super::clock::{Clock, Deadline};
use super::improve::{self, Decisions, plan_energy, uav_energy, uav_windows};
use super::joint::{ENERGY_EPS, Limits, SubProblem};
use super::partial::solve_leaving_out;
use super::relax::UavTable;
use super::{Planner, Solution, SolveStats, collect_best, explain};
use crate::model::{Scenario, validate};

/// Nodes the repair of broken UAVs may use.
const REPAIR_NODES: usize = 20_000;
/// Dive steps of the repair.
const REPAIR_DIVE: usize = 20_000;

/// What a replan keeps fixed.
#[derive(Debug, Clone, Default)]
pub struct Freeze {
    /// A swap leaving its Pk within this many seconds from now stays as
    /// the last plan had it (`[planner] commit_horizon_s`).
    pub horizon_s: f64,
    /// Swaps the bridge has started: their UAVs keep them.
    pub under_way: Vec<UnderWay>,
}

/// How a replan went, besides its [`SolveStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplanStats {
    /// Tables relaxed again (UAVs new or changed).
    pub relaxed: usize,
    /// Swaps of the last plan the new scenario could not name.
    pub dropped: usize,
    /// UAVs whose carried plan was invalid and was planned again.
    pub broken: usize,
    /// UAVs kept as they were (a swap under way or within the horizon).
    pub frozen: usize,
    /// Swaps changed against the last plan ([`LastPlan::churn`]).
    pub churn: usize,
    /// It fell back to a cold solve.
    pub cold: bool,
}

/// A [`Planner`] that remembers: its tables between replans, and plans
/// from the last plan it is given.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::replan::{Freeze, LastPlan, Replanner};
/// use planner::search::Limits;
/// let file = random(&RandomParams { seed: 2, uavs: 4, waypoints: 30, ..RandomParams::default() }).unwrap();
/// let mut scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let mut r = Replanner::new(Limits::default());
/// let (first, _) = r.replan(&scn, None, &Freeze::default());
/// let last = LastPlan::new(&scn, &first.swaps);
/// // Nothing changed: the same plan, proven again, nothing relaxed.
/// let (again, stats) = r.replan(&scn, Some(&last), &Freeze::default());
/// assert_eq!(again.swaps, first.swaps);
/// assert_eq!((stats.relaxed, stats.churn, stats.cold), (0, 0, false));
/// // One UAV 5 % lower: only its table is relaxed again.
/// scn.uavs[1].soc -= 0.05;
/// let (_, stats) = r.replan(&scn, Some(&last), &Freeze::default());
/// assert_eq!(stats.relaxed, 1);
/// ```
#[derive(Debug, Default)]
pub struct Replanner {
    planner: Planner,
    cache: TableCache,
}

impl Replanner {
    /// A replanner searching within `limits`.
    pub fn new(limits: Limits) -> Self {
        Replanner {
            planner: Planner::new(limits),
            cache: TableCache::default(),
        }
    }

    /// Remember the tables of `scn`, as a replan of it would: the next
    /// replan relaxes only the UAVs that changed since (benchmarks replan
    /// one state many times).
    pub fn remember(&mut self, scn: &Scenario) {
        self.cache.update(scn);
    }

    /// Its search limits.
    pub fn limits(&self) -> Limits {
        self.planner.limits
    }

    /// The cold solve the live planner always did: [`solve_leaving_out`].
    pub fn cold(&mut self, scn: &Scenario) -> Solution {
        solve_leaving_out(&mut self.planner, scn)
    }

    /// Plan `scn` from `last` (the plan of the last replan, `None`: there
    /// is none), keeping `freeze`, within `limits.time_limit`.
    pub fn replan(
        &mut self,
        scn: &Scenario,
        last: Option<&LastPlan>,
        freeze: &Freeze,
    ) -> (Solution, ReplanStats) {
        let mut deadline = Deadline::after(self.planner.limits.time_limit);
        self.replan_until(scn, last, freeze, &mut deadline)
    }

    /// [`Replanner::replan`] until `clock` expires (the cold fallback has
    /// its own deadline of `limits.time_limit`).
    pub fn replan_until(
        &mut self,
        scn: &Scenario,
        last: Option<&LastPlan>,
        freeze: &Freeze,
        clock: &mut dyn Clock,
    ) -> (Solution, ReplanStats) {
        let t0 = Instant::now();
        let relaxed = self.cache.update(scn);
        let relaxation_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut stats = ReplanStats {
            relaxed,
            ..ReplanStats::default()
        };
        let warm = last.and_then(|last| {
            let sol = self.warm(scn, last, freeze, clock, t0, &mut stats)?;
            stats.churn = last.churn(&LastPlan::new(scn, &sol.swaps), scn);
            Some(sol)
        });
        let mut sol = match warm {
            Some(sol) => sol,
            None => {
                stats.cold = true;
                let sol = self.cold(scn);
                if let Some(last) = last {
                    stats.churn = last.churn(&LastPlan::new(scn, &sol.swaps), scn);
                }
                sol
            }
        };
        if !stats.cold {
            // The cold solve counts its own relaxation.
            sol.stats.relaxation_ms = relaxation_ms;
        }
        sol.stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        tracing::debug!(?stats, solve_ms = sol.stats.solve_ms, "replanned");
        (sol, stats)
    }

    /// The incremental path; `None`: fall back to the cold solve.
    fn warm(
        &mut self,
        scn: &Scenario,
        last: &LastPlan,
        freeze: &Freeze,
        clock: &mut dyn Clock,
        t0: Instant,
        stats: &mut ReplanStats,
    ) -> Option<Solution> {
        let tables = self.cache.tables();
        if explain::before_search(scn, tables).is_some() {
            return None; // infeasible: the cold solve explains it
        }
        let Carried {
            mut plan,
            broken,
            frozen,
            dropped,
        } = carry(scn, tables, last, &freeze.under_way, freeze.horizon_s);
        stats.dropped = dropped;
        stats.broken = broken.iter().filter(|b| **b).count();
        stats.frozen = frozen.iter().filter(|f| **f).count();
        let limits = self.planner.limits;
        let search = &mut self.planner.search;
        search.prepare(scn, tables, &limits);
        let mut solve = SolveStats::default();
        if stats.broken > 0 {
            let (fx, used) = fixed_of(scn, tables, &plan, |u| !broken[u]);
            let sub = SubProblem {
                active: &broken,
                fixed: &fx,
                fixed_used: &used,
                incumbent: f64::INFINITY,
            };
            let repair = Limits {
                max_nodes: limits.max_nodes.min(REPAIR_NODES),
                dive_steps: limits.dive_steps.min(REPAIR_DIVE),
                ..limits
            };
            let r = search.run_sub_until(scn, tables, &repair, &sub, clock);
            solve.expanded += r.expanded;
            solve.generated += r.generated;
            solve.peak_arena_bytes = solve.peak_arena_bytes.max(r.peak_bytes);
            if !r.found {
                tracing::debug!(broken = stats.broken, "repair found no plan: cold replan");
                return None;
            }
            let best = collect_best(scn, search);
            for u in (0..scn.uavs.len()).filter(|&u| broken[u]) {
                plan[u] = best[u].clone();
            }
        }
        solve.first_plan_ms = Some(t0.elapsed().as_secs_f64() * 1e3);
        let active: Vec<bool> = frozen.iter().map(|f| !f).collect();
        let frozen_energy: f64 = (0..scn.uavs.len())
            .filter(|&u| frozen[u])
            .map(|u| uav_energy(&tables[u], &plan[u]))
            .sum();
        let incumbent = plan_energy(tables, &plan) - frozen_energy;
        let (fx, used) = fixed_of(scn, tables, &plan, |u| frozen[u]);
        // The last solve's bound, when the change only restricts its
        // scenario: a carried plan that reaches it needs no proof search.
        let known = last.proof().and_then(|p| p.bound_for(scn));
        let total = incumbent + frozen_energy;
        let (active_bound, complete) = if known.is_some_and(|b| total <= b + ENERGY_EPS) {
            (incumbent, true)
        } else {
            if stats.broken > 0 && stats.frozen == 0 {
                // A repaired plan is a first plan for the broken UAVs:
                // improve it as the cold solve improves its first plan, so
                // the proof prunes with a cheaper incumbent.
                let e = improve::improve(
                    scn,
                    tables,
                    search,
                    &Limits {
                        max_nodes: limits.max_nodes.min(super::IMPROVE_NODES),
                        dive_steps: limits.dive_steps.min(super::IMPROVE_DIVE),
                        ..limits
                    },
                    &mut plan,
                    improve::Budget {
                        group: super::IMPROVE_GROUP,
                        passes: super::IMPROVE_PASSES,
                        expansions: super::IMPROVE_BUDGET,
                    },
                    clock,
                );
                solve.expanded += e.expanded;
                solve.generated += e.generated;
            }
            let incumbent = plan_energy(tables, &plan) - frozen_energy;
            let sub = SubProblem {
                active: &active,
                fixed: &fx,
                fixed_used: &used,
                incumbent,
            };
            let prove = Limits {
                dive_steps: 0,
                ..limits
            };
            let r = search.run_sub_until(scn, tables, &prove, &sub, clock);
            solve.expanded += r.expanded;
            solve.generated += r.generated;
            solve.peak_arena_bytes = solve.peak_arena_bytes.max(r.peak_bytes);
            solve.timed_out = r.timed_out;
            if r.found {
                let best = collect_best(scn, search);
                for u in (0..scn.uavs.len()).filter(|&u| active[u]) {
                    plan[u] = best[u].clone();
                }
            }
            (r.bound, r.complete)
        };
        let swaps: Vec<Vec<(usize, usize)>> = plan
            .iter()
            .enumerate()
            .map(|(u, opts)| {
                opts.iter()
                    .map(|&o| {
                        let o = &tables[u].options[o as usize];
                        (o.k as usize, o.station as usize)
                    })
                    .collect()
            })
            .collect();
        let (violations, traces) = validate(scn, &swaps);
        let Some(traces) = traces.filter(|_| violations.is_empty()) else {
            let list: Vec<String> = violations.iter().map(|v| v.to_string()).collect();
            tracing::error!(violations = ?list, "incremental replan broke the model: cold replan");
            return None;
        };
        let energy: f64 = traces
            .iter()
            .flat_map(|t| t.swaps.iter())
            .map(|s| s.energy_soc)
            .sum();
        let bound = (frozen_energy + active_bound).max(known.unwrap_or(f64::NEG_INFINITY));
        let status = if complete || energy <= bound + ENERGY_EPS {
            PlanStatus::Optimal
        } else {
            PlanStatus::Feasible
        };
        Some(Solution {
            status,
            swaps,
            energy,
            bound: if status == PlanStatus::Optimal {
                energy
            } else {
                bound.min(energy)
            },
            reason: None,
            stats: solve,
        })
    }
}

/// The windows and packs per station of the UAVs `keep` selects: what a
/// sub-problem holds fixed.
fn fixed_of(
    scn: &Scenario,
    tables: &[UavTable],
    plan: &Decisions,
    keep: impl Fn(usize) -> bool,
) -> (Vec<(u16, [f64; 2])>, Vec<u32>) {
    let mut fixed = Vec::new();
    let mut used = vec![0u32; scn.stations.len()];
    for u in (0..scn.uavs.len()).filter(|&u| keep(u)) {
        let from = fixed.len();
        uav_windows(scn, &tables[u], &plan[u], &mut fixed);
        for &(s, _) in &fixed[from..] {
            used[s as usize] += 1;
        }
    }
    (fixed, used)
}

#[cfg(test)]
mod tests;

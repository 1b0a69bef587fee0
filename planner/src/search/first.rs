//! A first plan before the relaxation, for fleets whose per-UAV tables
//! take longer than a short deadline (128 UAVs x 500 waypoints x 54
//! stations: 3.5 million options, 0.3-0.6 s on this machine).
//!
//! The construction ([`super::construct`]) reads only a table's options,
//! their cost-to-go and the route sums, so it can run on tables with only
//! the few nearest stations per route point
//! ([`relax::relax_nearest_until`]): about a tenth of the options, no
//! sort, a plan in tens of milliseconds. Every option of those tables is
//! one of the full tables with the same fields, so the plan is a plan of
//! the full problem: [`onto`] maps it onto the full tables (by route
//! point and station), where it is the search's incumbent once the
//! relaxation is done; when the deadline comes first the plan is returned
//! with the bound of the UAVs whose tables were finished and, for the
//! others, the lower bound the first-plan tables come with
//! ([`finished_bound`]).

use super::clock::Clock;
use super::construct;
use super::improve::Decisions;
use super::relax::{self, UavTable};
use super::{Solution, SolveStats, joint};
use crate::model::{Scenario, validate};
use shared_types::PlanStatus;

/// Stations per route point in the first-plan tables: the nearest few
/// leave the construction a choice when the nearest one's windows or
/// packs are taken.
pub const NEAREST_STATIONS: usize = 3;

/// Fleets with at least this many route points x usable stations (over
/// all UAVs) get a first plan before the relaxation when a time limit is
/// set: about where the relaxation takes 30 ms here. Below it the full
/// tables come soon enough and the construction on them gives the same or
/// a better plan.
pub const QUICK_FROM_OPTIONS: usize = 300_000;

/// A plan as `(k, station index)` per UAV, k increasing: what
/// [`super::Solution::swaps`] holds.
pub type Swaps = Vec<Vec<(usize, usize)>>;

/// Whether `scn` is large enough for [`quick_plan`] to pay: its route
/// points x usable stations reach [`QUICK_FROM_OPTIONS`].
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::first::worth_it;
/// let small = random(&RandomParams::default()).unwrap(); // 6 x 50 x 5
/// let scn = build(&small, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// assert!(!worth_it(&scn));
/// ```
pub fn worth_it(scn: &Scenario) -> bool {
    let mut total = 0usize;
    for u in &scn.uavs {
        let usable = scn
            .stations
            .iter()
            .filter(|st| st.batteries > 0 && st.usable_for(u.id))
            .count();
        total = total.saturating_add(u.route.last().saturating_mul(usable));
        if total >= QUICK_FROM_OPTIONS {
            return true;
        }
    }
    false
}

/// What [`quick_plan`] found: a plan, if any, and per UAV a proven lower
/// bound on its share of any plan.
#[derive(Debug, Clone)]
pub struct First {
    /// A valid plan of the whole fleet, or `None` when the construction
    /// found none.
    pub swaps: Option<Swaps>,
    /// [`relax::FirstTables::lower`].
    pub lower: Vec<f64>,
    /// The first-plan tables the plan was built on.
    pub tables: Vec<UavTable>,
    /// Wall-clock time of those tables, ms: what the full relaxation will
    /// take is about [`FULL_OVER_FIRST`] times this.
    pub tables_ms: f64,
}

/// The full relaxation's time over the first-plan tables' (3 of 54-64
/// stations per route point, no sort), measured at 64-128 UAVs: 7-12.
/// A deadline nearer than this many times the tables' time is spent on
/// improving the first plan on its own tables instead.
pub const FULL_OVER_FIRST: f64 = 8.0;

/// With a first plan, the share of the time limit the full relaxation may
/// take: past it the search after it would have next to nothing of its
/// own share (70 % of the limit, `bound/phase.rs`), so the relaxation
/// stops and the first plan is improved on its own tables instead (random
/// 128x500x54 on a loaded machine: a 650-730 ms relaxation where 8 times
/// the first-plan tables' time said 400).
pub const RELAX_SHARE: f64 = 0.5;

/// A valid plan from the construction on the first-plan tables of
/// [`NEAREST_STATIONS`] stations per route point, and the lower bounds
/// that come with those tables; `None` when `clock` expired first. The
/// construction checks the plan with the model's validator before it is
/// returned. Deterministic.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::model::validate;
/// use planner::scenario::{MissionSource, build};
/// use planner::search::first::quick_plan;
/// use planner::search::relax::relax;
/// let p = RandomParams { seed: 1, uavs: 8, stations: 10, ..RandomParams::default() };
/// let file = random(&p).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let first = quick_plan(&scn, &mut || false).expect("no deadline");
/// let swaps = first.swaps.expect("8 UAVs on 10 stations");
/// assert!(validate(&scn, &swaps).0.is_empty());
/// let exact: f64 = relax(&scn).iter().map(|t| t.start_h).sum();
/// assert!(first.lower.iter().sum::<f64>() <= exact);
/// ```
pub fn quick_plan(scn: &Scenario, clock: &mut dyn Clock) -> Option<First> {
    let t0 = std::time::Instant::now();
    let first = relax::relax_nearest_until(scn, NEAREST_STATIONS, clock)?;
    let tables_ms = t0.elapsed().as_secs_f64() * 1e3;
    let (plan, effort) =
        construct::construct(scn, &first.tables, construct::Budget::default(), clock);
    tracing::debug!(
        found = plan.is_some(),
        steps = effort.steps,
        backtracks = effort.backtracks,
        timed_out = effort.timed_out,
        "first plan on the nearest stations"
    );
    Some(First {
        swaps: plan.map(|p| swaps_of(&first.tables, &p)),
        lower: first.lower,
        tables: first.tables,
        tables_ms,
    })
}

/// Give first-plan tables the joint search's `by_value` order (increasing
/// value, ties by index), so that [`super::improve`] can re-plan groups of
/// UAVs on them: their cost-to-go is no lower bound, so such a search
/// may miss a cheaper plan, but every plan it returns is valid (its
/// options are real ones, its windows and packs checked as always).
pub fn order_for_search(tables: &mut [UavTable]) {
    for t in tables {
        t.by_value = relax::by_value_of(&t.options);
        t.index_by_value();
    }
}

/// `plan` as `(k, station index)` per UAV.
pub fn swaps_of(tables: &[UavTable], plan: &Decisions) -> Swaps {
    plan.iter()
        .zip(tables)
        .map(|(p, t)| {
            p.iter()
                .map(|&o| {
                    let o = &t.options[o as usize];
                    (o.k as usize, o.station as usize)
                })
                .collect()
        })
        .collect()
}

/// `swaps` as option indices of `tables` (each ordered by (k, station)),
/// `None` when one of them is not an option there or leaves its UAV no way
/// to finish (never for a plan of [`quick_plan`] on the full tables).
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::first::{onto, quick_plan, swaps_of};
/// use planner::search::relax::relax;
/// let p = RandomParams { seed: 1, uavs: 8, stations: 10, ..RandomParams::default() };
/// let file = random(&p).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let swaps = quick_plan(&scn, &mut || false).unwrap().swaps.unwrap();
/// let tables = relax(&scn);
/// let plan = onto(&tables, &swaps).expect("every option is in the full tables");
/// assert_eq!(swaps_of(&tables, &plan), swaps);
/// ```
pub fn onto(tables: &[UavTable], swaps: &Swaps) -> Option<Decisions> {
    if tables.len() != swaps.len() {
        return None;
    }
    let mut plan = Vec::with_capacity(swaps.len());
    for (t, s) in tables.iter().zip(swaps) {
        let mut mine = Vec::with_capacity(s.len());
        for &(k, st) in s {
            let key = (k as u32, st as u16);
            let at = t
                .options
                .binary_search_by(|o| (o.k, o.station).cmp(&key))
                .ok()?;
            if !t.options[at].h.is_finite() {
                return None;
            }
            mine.push(at as u32);
        }
        plan.push(mine);
    }
    Some(plan)
}

/// A proven lower bound from the tables of the first UAVs (each finished,
/// as [`relax::relax_some_until`] leaves them): the sum of their own
/// optima, and for every UAV after them its `lower` bound if given
/// ([`First::lower`]), else nothing (no detour costs less than 0).
///
/// ```
/// use planner::search::first::finished_bound;
/// assert_eq!(finished_bound(&[], Some(&[0.5, 0.25])), 0.75);
/// assert_eq!(finished_bound(&[], None), 0.0);
/// ```
pub fn finished_bound(tables: &[UavTable], lower: Option<&[f64]>) -> f64 {
    let done: f64 = tables.iter().map(|t| t.start_h).sum();
    let rest: f64 = lower.map_or(0.0, |l| l.iter().skip(tables.len()).sum());
    done + rest
}

/// `swaps` checked by the model (a plan it refuses is an internal error,
/// reported `Unsolved`, never flown), with its energy and status:
/// `Optimal` when the search was `complete` or the proven `bound` reaches
/// the energy, else `Feasible`.
pub(super) fn checked_solution(
    scn: &Scenario,
    swaps: Swaps,
    complete: bool,
    bound: f64,
    stats: SolveStats,
) -> Solution {
    let (violations, traces) = validate(scn, &swaps);
    if !violations.is_empty() {
        // The search and the model disagree: a bug, never a plan to fly.
        let list: Vec<String> = violations.iter().map(|v| v.to_string()).collect();
        tracing::error!(violations = ?list, "planner produced an invalid plan");
        return Solution {
            status: PlanStatus::Unsolved,
            swaps: vec![Vec::new(); scn.uavs.len()],
            energy: f64::INFINITY,
            bound,
            reason: Some(format!(
                "internal error: the plan found breaks the model: {}",
                list.join("; ")
            )),
            stats,
        };
    }
    let energy = traces
        .iter()
        .flatten()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum::<f64>();
    let status = if complete || energy <= bound + joint::ENERGY_EPS {
        PlanStatus::Optimal
    } else {
        PlanStatus::Feasible
    };
    let bound = if status == PlanStatus::Optimal {
        energy
    } else {
        bound
    };
    Solution {
        status,
        swaps,
        energy,
        bound,
        reason: None,
        stats,
    }
}

#[cfg(test)]
mod tests;

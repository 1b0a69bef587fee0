//! The bound's place in a solve: the search gets its first plan and then
//! [`SEARCH_SHARE`] of the time left after it (a late first plan still
//! gets improved), or [`NO_PLAN_SHARE`] of the limit while it has none,
//! the station bound the rest (without a limit, the work of
//! [`Budget::default`], less with a small node budget), and the reported
//! bound is the larger of the two proven ones.

use std::cell::Cell;
use std::time::Instant;

use super::{Budget, NO_PLAN_SHARE, SEARCH_SHARE, station_bound};
use crate::model::Scenario;
use crate::search::joint::ENERGY_EPS;
use crate::search::{Clock, Planner, SearchResult, SolveStats, UavTable, improve};

/// Option-states of the ascent per node of the search's budget, without a
/// time limit.
const WORK_PER_NODE: u64 = 64;

impl Planner {
    /// [`Planner::search_phases`], then, unless the search proved its plan
    /// optimal or the clock expired, the station bound on what is left of
    /// the time: `r.bound` becomes the best of both.
    pub(in crate::search) fn search_then_bound(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        stats: &mut SolveStats,
        t0: Instant,
        clock: &mut dyn Clock,
    ) -> (SearchResult, Option<improve::Decisions>) {
        let end = self.limits.time_limit.and_then(|l| t0.checked_add(l));
        let mut expired = false;
        // When the first plan came, and so when the search's share ends.
        let planned: Cell<Option<Instant>> = Cell::new(None);
        let (mut r, plan) = {
            let mut search_clock = || {
                if clock.expired() {
                    expired = true;
                    return true;
                }
                let Some(end) = end else {
                    return false;
                };
                let split = match planned.get() {
                    Some(at) => at + end.saturating_duration_since(at).mul_f64(SEARCH_SHARE),
                    None => t0 + end.saturating_duration_since(t0).mul_f64(NO_PLAN_SHARE),
                };
                Instant::now() >= split
            };
            self.search_phases(scn, tables, stats, t0, &mut search_clock, &planned)
        };
        if r.complete || expired {
            return (r, plan);
        }
        let incumbent = plan
            .as_ref()
            .map_or(f64::INFINITY, |p| improve::plan_energy(tables, p));
        if incumbent <= r.bound + ENERGY_EPS {
            return (r, plan); // proven optimal already
        }
        // With a limit the clock bounds the ascent; without one its work,
        // at most in proportion to the search's own node budget (64
        // option-states per node: the default budget gives the default).
        let work = match self.limits.time_limit {
            Some(_) => u64::MAX,
            None => Budget::default()
                .work
                .min((self.limits.max_nodes as u64).saturating_mul(WORK_PER_NODE)),
        };
        let budget = Budget {
            work,
            ..Budget::default()
        };
        let report = station_bound(scn, tables, incumbent, budget, clock);
        r.bound = r.bound.max(report.bound.min(incumbent));
        (r, plan)
    }
}

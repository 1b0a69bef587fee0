//! The solve's first phase with a time limit: a first plan before the
//! per-UAV tables ([`super::first`]), then the tables, or the answer when
//! the deadline comes first (the first plan, improved on its own tables
//! when the full relaxation would not leave the search time).

use std::time::Instant;

use super::{Clock, Planner, Solution, SolveStats, UavTable, first, relax};
use crate::model::Scenario;
use shared_types::PlanStatus;

impl Planner {
    /// The full tables, the first plan if one was built, and the stats so
    /// far; or, when the deadline comes before the search could start, the
    /// answer: the first plan (improved on its own tables when time is
    /// left) with its proven bound, else `Unsolved` with the bound.
    pub(super) fn first_and_tables(
        &mut self,
        scn: &Scenario,
        t0: Instant,
        clock: &mut dyn Clock,
    ) -> Result<(Vec<UavTable>, Option<first::Swaps>, SolveStats), Box<Solution>> {
        let mut stats = SolveStats::default();
        let mut quick = if self.limits.time_limit.is_some() && first::worth_it(scn) {
            first::quick_plan(scn, clock)
        } else {
            None
        };
        if quick.as_ref().is_some_and(|q| q.swaps.is_some()) {
            stats.first_plan_ms = Some(t0.elapsed().as_secs_f64() * 1e3);
            stats.constructed = true;
        }
        // A deadline the full relaxation would not meet: improve the first
        // plan on its own tables instead.
        if let (Some(limit), Some(q)) = (self.limits.time_limit, quick.as_mut())
            && q.swaps.is_some()
            && t0.elapsed().as_secs_f64() * 1e3 + q.tables_ms * first::FULL_OVER_FIRST
                > limit.as_secs_f64() * 1e3
        {
            let bound = first::finished_bound(&[], Some(&q.lower));
            return Err(Box::new(
                self.improve_first(scn, q, stats, t0, clock, bound),
            ));
        }
        // With a first plan the relaxation may take the first part of the
        // limit only: ending later, it would leave the search nothing.
        let cutoff = quick
            .as_ref()
            .filter(|q| q.swaps.is_some())
            .and(self.limits.time_limit)
            .and_then(|l| t0.checked_add(l.mul_f64(first::RELAX_SHARE)));
        let mut cut = false;
        let t_relax = Instant::now();
        let (tables, complete) = {
            let mut relax_clock = || {
                if clock.expired() {
                    return true;
                }
                cut = cutoff.is_some_and(|at| Instant::now() >= at);
                cut
            };
            relax::relax_some_until(scn, &mut relax_clock)
        };
        stats.relaxation_ms = t_relax.elapsed().as_secs_f64() * 1e3;
        if complete {
            return Ok((tables, quick.and_then(|q| q.swaps), stats));
        }
        if cut && let Some(q) = quick.as_mut() {
            // Time is left, not enough for the search: the first plan,
            // improved on its own tables, bounded by the tables done too.
            let bound = first::finished_bound(&tables, Some(&q.lower));
            return Err(Box::new(
                self.improve_first(scn, q, stats, t0, clock, bound),
            ));
        }
        stats.timed_out = true;
        stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        // The tables of the UAVs done so far, and the first plan's lower
        // bounds for the others.
        let lower = quick.as_ref().map(|q| &q.lower[..]);
        let bound = first::finished_bound(&tables, lower);
        if let Some(swaps) = quick.and_then(|q| q.swaps) {
            return Err(Box::new(first::checked_solution(
                scn, swaps, false, bound, stats,
            )));
        }
        let reason = format!(
            "the {} ran out during the per-UAV relaxation, before any search \
             (proven lower bound {bound:.6} SoC); raise --time-limit-ms",
            self.time_given()
        );
        Err(Box::new(Solution {
            status: PlanStatus::Unsolved,
            swaps: vec![Vec::new(); scn.uavs.len()],
            energy: f64::INFINITY,
            bound,
            reason: Some(reason),
            stats,
        }))
    }

    /// The first plan improved on its own tables until `clock` expires
    /// (groups of UAVs re-planned as [`Planner::improve_and_prove`] does),
    /// with `bound` (proven) as its bound.
    fn improve_first(
        &mut self,
        scn: &Scenario,
        q: &mut first::First,
        mut stats: SolveStats,
        t0: Instant,
        clock: &mut dyn Clock,
        bound: f64,
    ) -> Solution {
        let swaps = q.swaps.take().expect("a first plan");
        stats.timed_out = true; // the tables are never built in full
        if clock.expired() {
            // No time for the order and the arena (5-10 ms at 128 UAVs).
            stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
            return first::checked_solution(scn, swaps, false, bound, stats);
        }
        first::order_for_search(&mut q.tables);
        let mut plan = first::onto(&q.tables, &swaps).expect("built on these tables");
        self.search.prepare(scn, &q.tables, &self.limits);
        self.improve_plan(scn, &q.tables, &mut plan, &mut stats, clock);
        stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        first::checked_solution(scn, first::swaps_of(&q.tables, &plan), false, bound, stats)
    }
}

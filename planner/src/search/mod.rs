//! Finding the plan: per-UAV relaxation tables ([`relax`]), the joint A*
//! ([`joint`]), and turning its result into a checked [`Solution`] with a
//! status and, when there is no plan, the reason.

mod explain;
pub mod joint;
pub mod relax;

use std::time::Instant;

pub use joint::{Limits, Search, SearchResult};
pub use relax::{SwapOption, UavTable};
use shared_types::PlanStatus;

use crate::model::{Scenario, validate};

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
}

/// A reusable planner: keeps its search buffers between solves, so a live
/// process reserves its memory once.
#[derive(Debug, Default)]
pub struct Planner {
    search: Search,
    pub limits: Limits,
}

impl Planner {
    pub fn new(limits: Limits) -> Self {
        Planner {
            search: Search::default(),
            limits,
        }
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
    ///     waypoints = [[50.0, 0.0, 0.0], [100.0, 0.0, 0.0], [150.0, 0.0, 0.0]]
    ///     [[station]]
    ///     id = 201
    ///     position = [100.0, 5.0, 0.0]
    ///     batteries = 1
    ///     swap_time_s = 30.0
    /// "#;
    /// let scn = scenario::from_toml(toml, "doc.toml".as_ref(), ".".as_ref(), "doc").unwrap();
    /// let sol = Planner::new(Limits::default()).solve(&scn);
    /// assert_eq!(sol.status, shared_types::PlanStatus::Optimal);
    /// // One swap, after P2 at (100, 0): 5 m there and back on a 100 s battery.
    /// assert_eq!(sol.swaps[0], vec![(2, 0)]);
    /// assert!((sol.energy - 0.1).abs() < 1e-12);
    /// ```
    pub fn solve(&mut self, scn: &Scenario) -> Solution {
        let t0 = Instant::now();
        let tables = relax::relax(scn);
        let relaxation_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut stats = SolveStats {
            relaxation_ms,
            ..SolveStats::default()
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
        self.search.prepare(scn, &tables, &self.limits);
        let r = self.search.run(scn, &tables, &self.limits);
        stats.expanded = r.expanded;
        stats.generated = r.generated;
        stats.peak_arena_bytes = r.peak_bytes;
        let swaps = self.search.best().map(|best| {
            let mut per_uav = vec![Vec::new(); scn.uavs.len()];
            for &(u, o) in best {
                let o = &tables[u as usize].options[o as usize];
                per_uav[u as usize].push((o.k as usize, o.station as usize));
            }
            for list in &mut per_uav {
                list.sort_unstable();
            }
            per_uav
        });
        stats.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        let Some(swaps) = swaps else {
            return if r.complete {
                no_plan(
                    PlanStatus::Infeasible,
                    explain::after_search(scn, &tables, &r),
                    stats,
                    f64::INFINITY,
                )
            } else {
                let reason = format!(
                    "the search budget of {} nodes ran out before a valid plan was found \
                     (proven lower bound {:.6} SoC); raise --max-nodes",
                    self.limits.max_nodes, r.bound
                );
                no_plan(PlanStatus::Unsolved, reason, stats, r.bound)
            };
        };
        let (violations, traces) = validate(scn, &swaps);
        if !violations.is_empty() {
            // The search and the model disagree: a bug, never a plan to fly.
            let list: Vec<String> = violations.iter().map(|v| v.to_string()).collect();
            tracing::error!(violations = ?list, "planner produced an invalid plan");
            return no_plan(
                PlanStatus::Unsolved,
                format!(
                    "internal error: the plan found breaks the model: {}",
                    list.join("; ")
                ),
                stats,
                r.bound,
            );
        }
        let energy = traces
            .iter()
            .flatten()
            .flat_map(|t| t.swaps.iter())
            .map(|s| s.energy_soc)
            .sum::<f64>();
        let status = if r.complete || energy <= r.bound + joint::ENERGY_EPS {
            PlanStatus::Optimal
        } else {
            PlanStatus::Feasible
        };
        let bound = if status == PlanStatus::Optimal {
            energy
        } else {
            r.bound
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
}

/// Plan with a fresh [`Planner`].
pub fn solve(scn: &Scenario, limits: Limits) -> Solution {
    Planner::new(limits).solve(scn)
}

//! A lower bound that sees the stations: Lagrangian relaxation of the
//! battery counts and of station time.
//!
//! The per-UAV relaxation ([`crate::search::relax`]) lets every UAV swap
//! where and when it likes; on congested fleets the optimum is far above
//! it. Here the coupling constraints are priced instead of dropped:
//!
//! - each station s performs at most `batteries` swaps: price `lambda[s]`
//!   per swap there;
//! - each slot of a station's timeline ([`capacity`]: width just under the
//!   spacing `swap_time_s + 2 * safety_margin_s` two arrivals keep) holds at
//!   most one arrival: price `mu[slot]` for a swap arriving in it. A first
//!   swap's arrival is known exactly (`T[k] + to_t`); a later one is
//!   delayed by the swaps before it, which [`subproblem`] follows on a grid
//!   of half a slot ([`DELAY_STATES`] states, then "later", unpriced), so
//!   it pays the cheapest slot its arrival interval touches. Under-
//!   estimating a UAV's penalised cost that way keeps the bound valid.
//!
//! For prices `lambda, mu >= 0` the dual function
//!
//! `L = sum_u (cheapest penalised plan of u alone)
//!     - sum_s lambda[s] batteries[s] - sum_slots mu`
//!
//! is a lower bound on the optimum (weak duality: every joint plan is a
//! plan per UAV, and on a feasible one no priced constraint has a negative
//! slack). Each UAV's penalised problem is solved exactly by the dynamic
//! program of [`subproblem`] (exact on its delay grid). Prices are raised
//! by projected subgradient steps (Polyak's step towards the incumbent's
//! energy, its scale grown after a gain and halved when the bound stalls)
//! while the clock and the iteration budget allow; the best `L` seen is
//! the bound. Buffers are sized once in [`StationBound::new`].
//!
//! What it cannot see: windows are relaxed to slots (two arrivals in
//! neighbouring slots may still be closer than a window), delays past the
//! grid go unpriced, and the dual of a scheduling problem has a gap of its
//! own. On the paper's congested family it closes a fifth (16 and 32
//! UAVs) to three fifths (64x300x32) of the distance between the per-UAV
//! relaxation and the best plan known, in 10 s (BENCHMARKS.md).

mod capacity;
mod phase;
mod subproblem;
#[cfg(test)]
mod tests;

use capacity::Capacity;
use subproblem::{Delays, Prices, Scratch, UavDp};

use super::clock::Clock;
use super::relax::UavTable;
use crate::model::Scenario;

/// Shifted grids of time slots per station.
pub const GRIDS: usize = 6;
/// Delay states with a time price; each is half a slot wide.
pub const DELAY_STATES: usize = 8;
/// Share of the time left after the first plan that the search keeps
/// (improving the plan, then A*); the bound gets the rest.
pub const SEARCH_SHARE: f64 = 0.5;
/// Share of a time limit the search keeps while it has no plan.
pub const NO_PLAN_SHARE: f64 = 0.7;

/// Step scale of the first step: small, so that the first few steps
/// (all a short limit allows at 32 UAVs) do not overshoot.
const THETA_START: f64 = 0.1;
/// Step scale of the first step when the incumbent is within
/// [`TIGHT_GAP`] of the first evaluation: Polyak's step towards a target
/// that close to the optimum may be taken nearly whole (the survey fleets:
/// 3.8 % above the first evaluation, proven optimal in 3 evaluations
/// instead of 7, BENCHMARKS.md "Incremental lookahead"). Farther off (the
/// congested random fleets: 80-150 %), the target overstates the optimum
/// and long steps overshoot, so the scale starts at [`THETA_START`].
const THETA_TIGHT: f64 = 1.0;
/// Relative gap between the incumbent and the first evaluation under which
/// the step scale starts at [`THETA_TIGHT`].
const TIGHT_GAP: f64 = 0.1;
/// Step scale growth after a step that raised the bound, and its cap.
const THETA_GROW: f64 = 1.5;
const THETA_MAX: f64 = 2.0;
/// Steps without a higher bound before the scale is halved.
const STALL: u32 = 3;
/// The ascent stops when the scale falls below this.
const THETA_MIN: f64 = 1e-4;

/// How long the subgradient ascent may go on (besides the clock).
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Dual evaluations at most (one solve of every UAV's subproblem each).
    pub iterations: u32,
    /// Option-states (a swap option in one delay state) all evaluations
    /// may visit together: about 10 ns each, so the default is about half
    /// a second on one quiet core. A 16x100x5 fleet has 70 000 per
    /// evaluation, 64x300x32 5.5 million.
    pub work: u64,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            iterations: 300,
            work: 50_000_000,
        }
    }
}

/// What the ascent proved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Proven lower bound on the optimal energy (SoC); `-inf` when the
    /// clock expired before the first evaluation, `inf` when some UAV
    /// cannot finish even alone.
    pub bound: f64,
    /// Dual evaluations completed.
    pub iterations: u32,
    /// The clock stopped the ascent.
    pub timed_out: bool,
}

/// The buffers of the ascent, sized once for a scenario and its tables.
#[derive(Debug, Clone)]
pub struct StationBound {
    capacity: Capacity,
    delays: Delays,
    swap_s: Vec<f64>,
    uavs: Vec<UavDp>,
    scratch: Scratch,
    /// Battery prices per station.
    lambda: Vec<f64>,
    /// Time prices per slot.
    mu: Vec<f64>,
    /// Swaps per station and arrivals per slot of the last evaluation.
    used: Vec<u32>,
    hits: Vec<u32>,
    /// Whether evaluations without time prices may solve one delay state
    /// for all (off in a test that compares both ways).
    may_be_flat: bool,
}

impl StationBound {
    /// Size every buffer for `scn` and its per-UAV `tables`.
    pub fn new(scn: &Scenario, tables: &[UavTable]) -> StationBound {
        Self::new_until(scn, tables, &mut super::Never).expect("never expires")
    }

    /// [`StationBound::new`] unless `clock` (asked once per UAV) expires
    /// first: at 128 UAVs the tables take a noticeable share of a second.
    pub fn new_until(
        scn: &Scenario,
        tables: &[UavTable],
        clock: &mut dyn Clock,
    ) -> Option<StationBound> {
        let step = scn
            .stations
            .iter()
            .map(|st| Capacity::width_of(scn, st))
            .filter(|&w| w > 0.0)
            .fold(f64::INFINITY, f64::min)
            / 2.0;
        let delays = if step.is_finite() {
            Delays {
                step,
                count: DELAY_STATES,
            }
        } else {
            Delays {
                step: 1.0,
                count: 0,
            }
        };
        let max_delay = (delays.count + 1) as f64 * delays.step;
        let capacity = Capacity::new(scn, tables, GRIDS, max_delay);
        let mut uavs = Vec::with_capacity(tables.len());
        for t in tables {
            if clock.expired() {
                return None;
            }
            uavs.push(UavDp::new(t));
        }
        let most = uavs.iter().map(UavDp::options).max().unwrap_or(0);
        Some(StationBound {
            scratch: Scratch::new(most, delays),
            delays,
            swap_s: scn.stations.iter().map(|st| st.swap_time_s).collect(),
            lambda: vec![0.0; scn.stations.len()],
            mu: vec![0.0; capacity.slots],
            used: vec![0; scn.stations.len()],
            hits: vec![0; capacity.slots],
            may_be_flat: true,
            capacity,
            uavs,
        })
    }

    /// Option-states one evaluation visits.
    pub fn work(&self) -> u64 {
        let options: usize = self.uavs.iter().map(UavDp::options).sum();
        (options * (self.delays.count + 1)) as u64
    }

    /// Bytes of the buffers: the ascent allocates nothing more.
    pub fn bytes(&self) -> usize {
        self.uavs.iter().map(UavDp::bytes).sum::<usize>()
            + self.scratch.bytes()
            + (self.lambda.len() + self.mu.len()) * 8
            + (self.used.len() + self.hits.len()) * 4
    }

    /// Raise the prices from zero by subgradient ascent until `budget` or
    /// `clock` (asked once per UAV solve) runs out, or the bound meets
    /// `incumbent` (the energy of a known plan, inf without one).
    pub fn run(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        incumbent: f64,
        budget: Budget,
        clock: &mut dyn Clock,
    ) -> Report {
        self.lambda.fill(0.0);
        self.mu.fill(0.0);
        let mut report = Report {
            bound: f64::NEG_INFINITY,
            iterations: 0,
            timed_out: false,
        };
        let mut theta = THETA_START;
        let mut stall = 0;
        let per_evaluation = self.work().max(1);
        let iterations = budget
            .iterations
            .min((budget.work / per_evaluation).clamp(1, u64::from(u32::MAX)) as u32);
        while report.iterations < iterations {
            let Some(value) = self.evaluate(scn, tables, clock) else {
                report.timed_out = true;
                break;
            };
            report.iterations += 1;
            if !value.is_finite() {
                report.bound = value; // some UAV cannot finish alone
                break;
            }
            if report.iterations == 1 && incumbent - value <= TIGHT_GAP * value.abs() {
                theta = THETA_TIGHT;
            }
            if value > report.bound + 1e-12 {
                report.bound = value;
                stall = 0;
                theta = (theta * THETA_GROW).min(THETA_MAX);
            } else {
                stall += 1;
                if stall >= STALL {
                    theta *= 0.5;
                    stall = 0;
                }
            }
            if report.bound >= incumbent - super::joint::ENERGY_EPS || theta < THETA_MIN {
                break;
            }
            let norm2 = self.subgradient_norm2(scn);
            if norm2 == 0.0 {
                break; // the priced plans are a feasible joint plan's shape: optimal dual
            }
            let target = if incumbent.is_finite() {
                incumbent
            } else {
                report.bound + 0.1 * report.bound.abs().max(1e-2)
            };
            let step = theta * (target - value).max(1e-6) / norm2;
            self.step(scn, step);
        }
        tracing::debug!(
            bound = report.bound,
            iterations = report.iterations,
            timed_out = report.timed_out,
            "station bound"
        );
        report
    }

    /// The dual function at the current prices (None: the clock expired),
    /// leaving the optimal plans' station and slot use in `used`, `hits`.
    fn evaluate(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        clock: &mut dyn Clock,
    ) -> Option<f64> {
        self.used.fill(0);
        self.hits.fill(0);
        let mut value = 0.0;
        let p = Prices {
            lambda: &self.lambda,
            mu: &self.mu,
            capacity: &self.capacity,
            swap_s: &self.swap_s,
            delays: self.delays,
            flat: self.may_be_flat && self.mu.iter().all(|&m| m == 0.0),
        };
        for (u, dp) in self.uavs.iter().enumerate() {
            if clock.expired() {
                return None;
            }
            let c = dp.solve(&tables[u], p, &mut self.scratch);
            dp.count(
                &tables[u],
                p,
                &self.scratch,
                c,
                &mut self.used,
                &mut self.hits,
            );
            value += c.value;
        }
        let battery: f64 = scn
            .stations
            .iter()
            .zip(&self.lambda)
            .map(|(st, l)| l * f64::from(st.batteries))
            .sum();
        let time: f64 = self.mu.iter().sum();
        Some(value - battery - time)
    }

    /// Squared norm of the projected subgradient at the current prices.
    fn subgradient_norm2(&self, scn: &Scenario) -> f64 {
        let mut n = 0.0;
        for (s, st) in scn.stations.iter().enumerate() {
            let g = f64::from(self.used[s]) - f64::from(st.batteries);
            if g > 0.0 || self.lambda[s] > 0.0 {
                n += g * g;
            }
        }
        for (m, &h) in self.hits.iter().enumerate() {
            let g = f64::from(h) - 1.0;
            if g > 0.0 || self.mu[m] > 0.0 {
                n += g * g;
            }
        }
        n
    }

    /// Move the prices `step` along the subgradient, kept >= 0.
    fn step(&mut self, scn: &Scenario, step: f64) {
        for (s, st) in scn.stations.iter().enumerate() {
            let g = f64::from(self.used[s]) - f64::from(st.batteries);
            self.lambda[s] = (self.lambda[s] + step * g).max(0.0);
        }
        for (m, &h) in self.hits.iter().enumerate() {
            let g = f64::from(h) - 1.0;
            self.mu[m] = (self.mu[m] + step * g).max(0.0);
        }
    }
}

/// [`StationBound::run`] with fresh buffers: the station-aware lower bound
/// of a scenario, given the energy of a known plan (inf without one).
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::{Never, bound, relax::relax};
/// let p = RandomParams { seed: 1, uavs: 16, ..RandomParams::default() };
/// let file = random(&p).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let tables = relax(&scn);
/// let alone: f64 = tables.iter().map(|t| t.start_h).sum();
/// let budget = bound::Budget { iterations: 40, ..bound::Budget::default() };
/// let r = bound::station_bound(&scn, &tables, f64::INFINITY, budget, &mut Never);
/// // 16 UAVs on 5 stations compete for windows: well above each UAV alone
/// // (1.60; 2.24 after these 40 evaluations, 2.43 after 300).
/// assert!(r.bound > alone * 1.2, "{} against {alone}", r.bound);
/// ```
pub fn station_bound(
    scn: &Scenario,
    tables: &[UavTable],
    incumbent: f64,
    budget: Budget,
    clock: &mut dyn Clock,
) -> Report {
    match StationBound::new_until(scn, tables, clock) {
        Some(mut b) => b.run(scn, tables, incumbent, budget, clock),
        None => Report {
            bound: f64::NEG_INFINITY,
            iterations: 0,
            timed_out: true,
        },
    }
}

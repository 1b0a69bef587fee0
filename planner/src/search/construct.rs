//! A first plan for any fleet, before the exact search. The fleet's swaps
//! are decided one at a time, always for the UAV whose SoC would reach
//! min_soc first (as the joint search branches), each taking its candidate
//! of least key (its value in the UAV's table, energy plus its own
//! cost-to-go, plus a price on station time its window leaves too short
//! for another window) whose window and battery are still free. A forward
//! check keeps every other UAV a valid next swap: each holds a witness,
//! looked for again only when a booking takes its witness away. A UAV left
//! with no candidate takes decisions back, last first, within a step
//! budget. The result is a plan for every UAV or none, never a partial
//! one; [`super::improve`] then lowers its cost and the A* proves a bound.
//!
//! Why: the joint search's dive bounds every open UAV at every step,
//! scanning every window given out, so at 64 UAVs a first plan took longer
//! than any deadline (or never came). Here a step is one pass over the
//! options the deciding UAV's battery reaches, with a binary search per
//! candidate in the station's sorted book, and the forward
//! check looks at the few UAVs whose witness the booking hit.
//!
//! Memory: the buffers are allocated once per call, O(UAVs + width x
//! swaps + batteries), and grow only when more swaps are decided than the
//! fleet needs at least; a step allocates nothing.

mod book;

use book::Book;

use super::clock::Clock;
use super::improve::Decisions;
use super::joint::ENERGY_EPS;
use super::relax::UavTable;
use crate::model::{Scenario, validate, windows_overlap};

/// How much one construction may search.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Swaps tried per UAV, backtracking included: the construction gives
    /// up after this many times the fleet's size.
    pub steps_per_uav: u32,
    /// Candidates per decision: the best by key.
    pub width: usize,
    /// Weight of packing in a candidate's key: its value (swap energy and
    /// the UAV's own cost-to-go after it) plus this many times the station
    /// time its window leaves unusable (gaps to its neighbours shorter
    /// than a window), counted as flight time of the UAV.
    pub pack: f64,
}

impl Default for Budget {
    /// What [`super::Planner`] uses.
    fn default() -> Self {
        Budget {
            steps_per_uav: 64,
            width: 64,
            pack: 1.0,
        }
    }
}

/// Effort of one construction.
#[derive(Debug, Clone, Copy, Default)]
pub struct Effort {
    /// Swaps tried (each with its forward check).
    pub steps: u64,
    /// Decisions taken back.
    pub backtracks: u64,
    /// The clock expired before a plan was complete.
    pub timed_out: bool,
}

/// Where a UAV is in the construction.
#[derive(Debug, Clone, Copy)]
struct UavState {
    next_k: u32,
    budget: f64,
    delay: f64,
    g: f64,
    /// When its SoC reaches min_soc flying on: who decides next.
    deadline: f64,
    finished: bool,
    /// A valid next swap `(station, window)` as of the last check, so a
    /// booking elsewhere needs no new look; `None` when it can finish.
    witness: Option<(u16, [f64; 2])>,
}

/// One decision on the construction's stack.
#[derive(Debug, Clone, Copy)]
struct Frame {
    uav: usize,
    /// The UAV's state before the decision, restored when it is undone.
    prev: UavState,
    /// Its candidates: `cands[start..end]`, the next to try at `pos`.
    start: usize,
    end: usize,
    pos: usize,
    /// The swap taken `(option, station, window)`; `None`: it finished.
    via: Option<(u32, usize, [f64; 2])>,
}

/// The construction's working state, allocated once per call.
struct Builder<'a> {
    scn: &'a Scenario,
    tables: &'a [UavTable],
    budget: Budget,
    book: Book,
    states: Vec<UavState>,
    frames: Vec<Frame>,
    /// Candidates of the frames on the stack: (key, option, window).
    cands: Vec<(f64, u32, [f64; 2])>,
    effort: Effort,
    deepest: usize,
}

impl Builder<'_> {
    fn start_state(&self, u: usize) -> UavState {
        let t = &self.tables[u];
        let mut s = UavState {
            next_k: 0,
            budget: t.start_budget,
            delay: 0.0,
            g: 0.0,
            deadline: t.start_budget * self.scn.uavs[u].max_flight_time_s,
            finished: t.n == 0,
            witness: None,
        };
        s.witness = self.witness(u, &s);
        s
    }

    /// The state of UAV `u` after swap `oi` from state `from`.
    fn after(&self, u: usize, from: &UavState, oi: u32) -> UavState {
        let t = &self.tables[u];
        let o = &t.options[oi as usize];
        let st = &self.scn.stations[o.station as usize];
        let k = o.k as usize;
        let delay = from.delay + o.to_t + o.back_t + st.swap_time_s;
        UavState {
            next_k: o.k + 1,
            budget: o.budget,
            delay,
            g: from.g + o.energy,
            deadline: t.cum_t[k]
                + delay
                + (o.budget - t.cum_soc[k]) * self.scn.uavs[u].max_flight_time_s,
            finished: false,
            witness: None,
        }
    }

    /// Every swap of UAV `u` valid from state `s` against the book, in
    /// option order, with its window: `f` returns false to stop.
    fn each_valid(&self, u: usize, s: &UavState, mut f: impl FnMut(u32, [f64; 2]) -> bool) {
        let t = &self.tables[u];
        let uav = &self.scn.uavs[u];
        let from = t.options.partition_point(|o| o.k < s.next_k);
        for (i, o) in t.options[from..].iter().enumerate() {
            if t.cum_soc[o.k as usize] > s.budget {
                break; // it cannot reach Pk: nor any later point
            }
            if o.need > s.budget || !o.h.is_finite() {
                continue;
            }
            let si = o.station as usize;
            let st = &self.scn.stations[si];
            if self.book.used(si) >= st.batteries {
                continue;
            }
            let arrive = t.cum_t[o.k as usize] + s.delay + o.to_t;
            let win = self.scn.window(st, arrive);
            if !st.pad_free_for(uav.id, win) || !self.book.free(si, win) {
                continue;
            }
            if !f((from + i) as u32, win) {
                return;
            }
        }
    }

    /// A valid next swap of `u` from `s`, `None` when it has none (or
    /// needs none: it can finish).
    fn witness(&self, u: usize, s: &UavState) -> Option<(u16, [f64; 2])> {
        if s.finished || self.tables[u].can_finish(s.budget) {
            return None;
        }
        let mut found = None;
        self.each_valid(u, s, |oi, win| {
            found = Some((self.tables[u].options[oi as usize].station, win));
            false
        });
        found
    }

    /// Whether UAV `u` in state `s` still has a way on.
    fn alive(&self, u: usize, s: &UavState) -> bool {
        s.finished || self.tables[u].can_finish(s.budget) || s.witness.is_some()
    }

    /// After booking `win` at station `si`: renew the witnesses it took
    /// away; whether every open UAV still has a next step.
    fn forward_check(&mut self, si: usize, win: [f64; 2]) -> bool {
        let full = self.book.used(si) >= self.scn.stations[si].batteries;
        for v in 0..self.states.len() {
            let s = self.states[v];
            let Some((ws, w)) = s.witness else { continue };
            if s.finished || ws as usize != si || !(full || windows_overlap(w, win)) {
                continue;
            }
            // A UAV left with none keeps its old witness: the booking is
            // taken back, and the old one is valid again.
            let Some(renewed) = self.witness(v, &s) else {
                return false;
            };
            self.states[v].witness = Some(renewed);
        }
        true
    }

    /// Push the decision of UAV `u`: its candidates, best key first.
    fn push_decision(&mut self, u: usize) {
        let s = self.states[u];
        let start = self.cands.len();
        if s.finished || self.tables[u].can_finish(s.budget) {
            self.frames.push(Frame {
                uav: u,
                prev: s,
                start,
                end: start,
                pos: start,
                via: None,
            });
            self.states[u].finished = true;
            return;
        }
        let per_s = self.budget.pack / self.scn.uavs[u].max_flight_time_s;
        let mut cands = std::mem::take(&mut self.cands);
        self.each_valid(u, &s, |oi, win| {
            let o = &self.tables[u].options[oi as usize];
            let mut key = o.value();
            if per_s > 0.0 {
                key += per_s * self.book.waste(o.station as usize, win, win[1] - win[0]);
            }
            cands.push((key, oi, win));
            true
        });
        self.cands = cands;
        let by_key = |a: &(f64, u32, [f64; 2]), b: &(f64, u32, [f64; 2])| {
            a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
        };
        let width = self.budget.width.max(1);
        let mine = &mut self.cands[start..];
        if mine.len() > width {
            mine.select_nth_unstable_by(width, by_key);
            self.cands.truncate(start + width);
        }
        self.cands[start..].sort_unstable_by(by_key);
        self.frames.push(Frame {
            uav: u,
            prev: s,
            start,
            end: self.cands.len(),
            pos: start,
            via: None,
        });
    }

    /// Take the top frame's next candidate that leaves every UAV a way
    /// on; false when none is left.
    fn advance(&mut self) -> bool {
        let Some(&f) = self.frames.last() else {
            return false;
        };
        let u = f.uav;
        let mut pos = f.pos;
        while pos < f.end {
            let (_, oi, win) = self.cands[pos];
            pos += 1;
            self.effort.steps += 1;
            let si = self.tables[u].options[oi as usize].station as usize;
            self.book.book(si, win, u as u32);
            let mut next = self.after(u, &f.prev, oi);
            next.witness = self.witness(u, &next);
            self.states[u] = next;
            if self.alive(u, &next) && self.forward_check(si, win) {
                let top = self.frames.last_mut().expect("top");
                top.pos = pos;
                top.via = Some((oi, si, win));
                return true;
            }
            self.book.unbook(si, win, u as u32);
            self.states[u] = f.prev;
        }
        let top = self.frames.last_mut().expect("top");
        top.pos = pos;
        top.via = None;
        false
    }

    /// Undo the top frame: its swap leaves the book, its UAV goes back.
    fn pop(&mut self) {
        if let Some(f) = self.frames.pop() {
            self.cands.truncate(f.start);
            if let Some((_, si, win)) = f.via {
                self.book.unbook(si, win, f.uav as u32);
            }
            self.states[f.uav] = f.prev;
            self.effort.backtracks += 1;
        }
    }

    /// The open UAV that decides next: the one whose SoC runs out first.
    fn next_uav(&self) -> Option<usize> {
        let mut best: Option<usize> = None;
        for (u, s) in self.states.iter().enumerate() {
            if !s.finished && best.is_none_or(|b| s.deadline < self.states[b].deadline) {
                best = Some(u);
            }
        }
        best
    }

    /// Decide every UAV's swaps, backtracking chronologically when a UAV
    /// is left without a way on; whether a plan was completed.
    fn run(&mut self, clock: &mut dyn Clock) -> bool {
        let limit = u64::from(self.budget.steps_per_uav.max(1)) * self.states.len() as u64;
        if (0..self.states.len()).any(|u| !self.alive(u, &self.states[u])) {
            return false;
        }
        let mut asked = 0u32;
        while let Some(u) = self.next_uav() {
            if self.effort.steps >= limit {
                return false;
            }
            asked += 1;
            if asked.is_multiple_of(super::CLOCK_EVERY) && clock.expired() {
                self.effort.timed_out = true;
                return false;
            }
            self.push_decision(u);
            self.deepest = self.deepest.max(self.frames.len());
            if self
                .frames
                .last()
                .is_some_and(|f| f.start == f.end && f.via.is_none() && self.states[u].finished)
            {
                continue; // it finished: nothing to choose
            }
            // Take a candidate here, or back up to the last decision that has one left.
            loop {
                if self.advance() {
                    break;
                }
                self.pop();
                while self.frames.last().is_some_and(|f| f.via.is_none()) {
                    self.pop(); // finishing has no alternative
                }
                if self.frames.is_empty() || self.effort.steps >= limit {
                    return false;
                }
                // The decision below gets its next candidate: undo its swap first.
                let f = *self.frames.last().expect("non-empty");
                if let Some((_, si, win)) = f.via {
                    self.book.unbook(si, win, f.uav as u32);
                }
                self.states[f.uav] = f.prev;
                self.frames.last_mut().expect("non-empty").via = None;
            }
        }
        true
    }

    /// The plan on the stack, per UAV.
    fn plan(&self) -> Decisions {
        let mut plan: Decisions = vec![Vec::new(); self.states.len()];
        for f in &self.frames {
            if let Some((oi, _, _)) = f.via {
                plan[f.uav].push(oi);
            }
        }
        plan.iter_mut().for_each(|p| p.sort_unstable());
        plan
    }
}

/// A valid plan for the whole fleet, or `None` when the construction
/// found none within `budget` (or `clock`, asked every
/// [`super::CLOCK_EVERY`] decisions, expired first: then `timed_out`).
/// UAVs decide their next swap in the order their batteries run out, each
/// taking the candidate of least value whose window and battery are free
/// and that leaves every other UAV a next step (a forward check); a UAV
/// with no such candidate takes the last decisions back. The plan is
/// checked by the model's [`validate`] before it is returned.
/// Deterministic.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::model::validate;
/// use planner::scenario::{MissionSource, build};
/// use planner::search::construct::{Budget, construct};
/// use planner::search::{Never, relax::relax};
/// let file = random(&RandomParams { seed: 1, uavs: 16, ..RandomParams::default() }).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let tables = relax(&scn);
/// let (plan, _effort) = construct(&scn, &tables, Budget::default(), &mut Never);
/// let plan = plan.expect("16 UAVs on 5 stations: placed");
/// // As (k, station) per UAV, the model's own check finds nothing wrong.
/// let swaps: Vec<Vec<(usize, usize)>> = plan
///     .iter()
///     .enumerate()
///     .map(|(u, p)| p.iter().map(|&o| {
///         let o = &tables[u].options[o as usize];
///         (o.k as usize, o.station as usize)
///     }).collect())
///     .collect();
/// assert!(validate(&scn, &swaps).0.is_empty());
/// ```
pub fn construct(
    scn: &Scenario,
    tables: &[UavTable],
    budget: Budget,
    clock: &mut dyn Clock,
) -> (Option<Decisions>, Effort) {
    let n = scn.uavs.len();
    let swaps: usize = tables.iter().map(|t| t.start_swaps as usize).sum();
    let mut b = Builder {
        scn,
        tables,
        budget,
        book: Book::new(
            scn.stations.iter().map(|s| s.batteries),
            tables.iter().map(|t| t.n).sum(),
        ),
        states: Vec::with_capacity(n),
        frames: Vec::with_capacity(2 * swaps + n),
        cands: Vec::with_capacity(budget.width.max(1) * (swaps + n)),
        effort: Effort::default(),
        deepest: 0,
    };
    for u in 0..n {
        let s = b.start_state(u);
        b.states.push(s);
    }
    let done = b.run(clock);
    tracing::debug!(
        done,
        need = swaps,
        have = scn.stations.iter().map(|s| s.batteries).sum::<u32>(),
        used = (0..scn.stations.len()).map(|s| b.book.used(s)).sum::<u32>(),
        deepest = b.deepest,
        steps = b.effort.steps,
        backtracks = b.effort.backtracks,
        "construction"
    );
    if !done {
        return (None, b.effort);
    }
    let plan = b.plan();
    let swaps: Vec<Vec<(usize, usize)>> = plan
        .iter()
        .enumerate()
        .map(|(u, p)| {
            p.iter()
                .map(|&o| {
                    let o = &tables[u].options[o as usize];
                    (o.k as usize, o.station as usize)
                })
                .collect()
        })
        .collect();
    let (violations, traces) = validate(scn, &swaps);
    if !violations.is_empty() {
        // The book and the model disagree: a bug; the search goes on without it.
        let list: Vec<String> = violations.iter().map(|v| v.to_string()).collect();
        tracing::error!(violations = ?list, "constructed an invalid plan");
        return (None, b.effort);
    }
    let energy: f64 = traces
        .iter()
        .flatten()
        .flat_map(|t| t.swaps.iter())
        .map(|s| s.energy_soc)
        .sum();
    let g: f64 = b.states.iter().map(|s| s.g).sum();
    debug_assert!((energy - g).abs() < 1e-6 + ENERGY_EPS, "{energy} vs {g}");
    (Some(plan), b.effort)
}

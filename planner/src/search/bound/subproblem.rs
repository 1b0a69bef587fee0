//! One UAV's Lagrangian subproblem, solved exactly: its cheapest plan alone
//! when every swap at station s costs `energy + lambda[s]` plus the time
//! price of the slots its arrival may fall in.
//!
//! A swap's arrival is `T[k] + to_t + D`, D the delay of the UAV's earlier
//! swaps (each adds its round trip and `swap_time_s`). The program follows
//! D on a grid of `step` seconds: state d means D in `[d * step, (d + 1) *
//! step]` (a little wider, for rounding), the last state "at least that
//! much" (no time price then). A swap from state d pays the cheapest slot
//! of its arrival interval and leads to the states its delay can reach
//! (three, for rounding): every real plan is a path of this program whose
//! price is at most the real one, so the program's optimum is a lower
//! bound on the UAV's penalised cost.
//!
//! It is the dynamic program of [`crate::search::relax`] once per state:
//! from the route's end backwards, the cost to go after an option in state
//! d is the cheapest next option (in d) whose need fits the budget left, a
//! prefix minimum over options ranked by need, or 0 when the UAV can
//! finish. The static part is computed once per UAV ([`UavDp::new`]); the
//! buffers a solve rewrites are shared by all UAVs ([`Scratch`]).

use super::capacity::Capacity;
use crate::search::relax::UavTable;

/// No successor: the UAV finishes (or makes no swap).
pub(super) const NONE: u32 = u32::MAX;

/// Rounding room of arrival and delay intervals, seconds.
const ROOM_S: f64 = 1e-6;

/// The delay grid.
#[derive(Debug, Clone, Copy)]
pub(super) struct Delays {
    /// Width of a state, seconds (> 0).
    pub step: f64,
    /// States with a time price; state `count` is "at least count * step".
    pub count: usize,
}

impl Delays {
    fn state_of(&self, d: f64) -> usize {
        ((d / self.step).floor().max(0.0) as usize).min(self.count)
    }
}

/// Per-UAV static tables of the program.
#[derive(Debug, Clone, Default)]
pub(super) struct UavDp {
    /// Option index ranges `[lo, hi)` of one k each, by increasing k.
    groups: Vec<(u32, u32)>,
    /// Rank of each option by need.
    rank: Vec<u32>,
    /// Per option: how many ranks have a need that fits its budget after it.
    fit: Vec<u32>,
    /// Per option: can the UAV reach Pn after it without another swap?
    finish: Vec<bool>,
    /// Options the first swap may be (need fits the start budget).
    first: Vec<u32>,
    /// The UAV reaches Pn with no swap at all.
    start_finish: bool,
}

/// Buffers of one solve, sized for the UAV with the most options.
#[derive(Debug, Clone, Default)]
pub(super) struct Scratch {
    /// Per state, a prefix-minimum Fenwick tree over ranks of (value, packed
    /// successor), `stride` entries each.
    trees: Vec<(f64, u32)>,
    /// Per (option, state): the cost to go, and the packed next decision
    /// (option * 4 + which of the three states it reaches), or [`NONE`].
    h: Vec<f64>,
    succ: Vec<u32>,
    stride: usize,
}

impl Scratch {
    pub(super) fn new(max_options: usize, delays: Delays) -> Scratch {
        let states = delays.count + 1;
        Scratch {
            trees: vec![(f64::INFINITY, NONE); states * (max_options + 1)],
            h: vec![f64::INFINITY; states * max_options],
            succ: vec![NONE; states * max_options],
            stride: max_options + 1,
        }
    }

    pub(super) fn bytes(&self) -> usize {
        self.trees.len() * 16 + self.h.len() * 8 + self.succ.len() * 4
    }
}

/// Prices and the facts of the scenario a solve needs.
#[derive(Clone, Copy)]
pub(super) struct Prices<'a> {
    pub lambda: &'a [f64],
    pub mu: &'a [f64],
    pub capacity: &'a Capacity,
    /// Per station: `swap_time_s`.
    pub swap_s: &'a [f64],
    pub delays: Delays,
    /// Every time price is 0 (the first evaluation): every delay state
    /// then costs the same, so the program runs for state 0 alone and
    /// copies it to the others (the same numbers, a ninth of the work).
    pub flat: bool,
}

impl Prices<'_> {
    /// Arrival without delay, delay added, and station of option `o`.
    fn facts(&self, t: &UavTable, o: usize) -> (f64, f64, usize) {
        let opt = &t.options[o];
        let s = opt.station as usize;
        (
            t.cum_t[opt.k as usize] + opt.to_t,
            opt.to_t + opt.back_t + self.swap_s[s],
            s,
        )
    }

    /// Time price of option `o` taken in delay state `d`.
    fn time(&self, t: &UavTable, o: usize, d: usize) -> f64 {
        if d >= self.delays.count {
            return 0.0;
        }
        let (base, _, s) = self.facts(t, o);
        let lo = base + d as f64 * self.delays.step - 2.0 * ROOM_S;
        let hi = base + (d + 1) as f64 * self.delays.step + 2.0 * ROOM_S;
        self.capacity.price(s, lo, hi, self.mu)
    }

    /// States option `o`'s delay moves on by at least (less rounding room).
    fn shift(&self, t: &UavTable, o: usize) -> usize {
        let (_, delay, _) = self.facts(t, o);
        ((delay - ROOM_S) / self.delays.step).floor().max(0.0) as usize
    }
}

/// The optimum of one subproblem.
#[derive(Debug, Clone, Copy)]
pub(super) struct Choice {
    /// Penalised cost of the UAV's cheapest plan (inf: it cannot finish).
    pub value: f64,
    /// Option of its first swap, or [`NONE`] for no swap.
    pub first: u32,
}

impl UavDp {
    /// The static tables of UAV `table`.
    pub(super) fn new(table: &UavTable) -> UavDp {
        let opts = &table.options;
        let mut order: Vec<u32> = (0..opts.len() as u32).collect();
        order.sort_by(|&a, &b| opts[a as usize].need.total_cmp(&opts[b as usize].need));
        let sorted_need: Vec<f64> = order.iter().map(|&o| opts[o as usize].need).collect();
        let fits = |budget: f64| sorted_need.partition_point(|&x| x <= budget) as u32;
        let mut rank = vec![0u32; opts.len()];
        for (r, &o) in order.iter().enumerate() {
            rank[o as usize] = r as u32;
        }
        let mut groups = Vec::new();
        let mut lo = 0usize;
        while lo < opts.len() {
            let mut hi = lo + 1;
            while hi < opts.len() && opts[hi].k == opts[lo].k {
                hi += 1;
            }
            groups.push((lo as u32, hi as u32));
            lo = hi;
        }
        UavDp {
            groups,
            fit: opts.iter().map(|o| fits(o.budget)).collect(),
            finish: opts.iter().map(|o| table.can_finish(o.budget)).collect(),
            rank,
            first: (0..opts.len() as u32)
                .filter(|&o| opts[o as usize].need <= table.start_budget)
                .collect(),
            start_finish: table.can_finish(table.start_budget),
        }
    }

    /// Solve with `prices`: exact on the delay grid, allocation-free.
    pub(super) fn solve(&self, t: &UavTable, p: Prices, sc: &mut Scratch) -> Choice {
        let states = p.delays.count + 1;
        // States the program computes: with no time price all are state 0.
        let computed = if p.flat { 1 } else { states };
        let n = t.options.len();
        for d in 0..computed {
            sc.trees[d * sc.stride..d * sc.stride + n + 1].fill((f64::INFINITY, NONE));
        }
        let cost = |o: usize| t.options[o].energy + p.lambda[t.options[o].station as usize];
        for &(lo, hi) in self.groups.iter().rev() {
            // Options of one k cannot follow each other: compute, then offer.
            for o in lo as usize..hi as usize {
                for d in 0..computed {
                    let (v, s) = if self.finish[o] {
                        (0.0, NONE)
                    } else {
                        let tree = &sc.trees[d * sc.stride..d * sc.stride + n + 1];
                        min_of_first(tree, self.fit[o] as usize)
                    };
                    sc.h[o * states + d] = v;
                    sc.succ[o * states + d] = s;
                }
            }
            for o in lo as usize..hi as usize {
                let c = cost(o);
                let q = p.shift(t, o);
                for d in 0..computed {
                    let r = (d + q).min(states - 1);
                    let (mut best, mut which) = (f64::INFINITY, 0u32);
                    for j in 0..3u32 {
                        // Flat: every state's cost to go is state 0's.
                        let at = if p.flat {
                            0
                        } else {
                            (r + j as usize).min(states - 1)
                        };
                        let v = sc.h[o * states + at];
                        if v < best {
                            (best, which) = (v, j);
                        }
                    }
                    let v = c + p.time(t, o, d) + best;
                    if v.is_finite() {
                        let tree = &mut sc.trees[d * sc.stride..d * sc.stride + n + 1];
                        offer(tree, self.rank[o] as usize, (v, o as u32 * 4 + which));
                    }
                }
            }
        }
        if p.flat {
            for o in 0..n {
                let (h, succ) = (sc.h[o * states], sc.succ[o * states]);
                sc.h[o * states + 1..(o + 1) * states].fill(h);
                sc.succ[o * states + 1..(o + 1) * states].fill(succ);
            }
        }
        let mut best = Choice {
            value: if self.start_finish {
                0.0
            } else {
                f64::INFINITY
            },
            first: NONE,
        };
        for &o in &self.first {
            let o = o as usize;
            let (base, delay, s) = p.facts(t, o);
            let after = sc.h[o * states + p.delays.state_of(delay)];
            if !after.is_finite() {
                continue;
            }
            let time = p.capacity.price(s, base - ROOM_S, base + ROOM_S, p.mu);
            let v = cost(o) + time + after;
            if v < best.value {
                best = Choice {
                    value: v,
                    first: o as u32,
                };
            }
        }
        best
    }

    /// Count the swaps of `choice` (just solved into `sc`) per station in
    /// `used`, and the slots their time prices charged in `hits`.
    pub(super) fn count(
        &self,
        t: &UavTable,
        p: Prices,
        sc: &Scratch,
        choice: Choice,
        used: &mut [u32],
        hits: &mut [u32],
    ) {
        if choice.first == NONE {
            return;
        }
        let states = p.delays.count + 1;
        let mut o = choice.first as usize;
        let (base, delay, s) = p.facts(t, o);
        used[s] += 1;
        p.capacity
            .charge(s, base - ROOM_S, base + ROOM_S, p.mu, hits);
        let mut d = p.delays.state_of(delay);
        while sc.succ[o * states + d] != NONE {
            let packed = sc.succ[o * states + d];
            o = (packed / 4) as usize;
            let (base, _, s) = p.facts(t, o);
            used[s] += 1;
            if d < p.delays.count {
                let lo = base + d as f64 * p.delays.step - 2.0 * ROOM_S;
                let hi = base + (d + 1) as f64 * p.delays.step + 2.0 * ROOM_S;
                p.capacity.charge(s, lo, hi, p.mu, hits);
            }
            d = (d + p.shift(t, o) + (packed % 4) as usize).min(states - 1);
        }
    }

    /// Options of this UAV.
    pub(super) fn options(&self) -> usize {
        self.rank.len()
    }

    /// Bytes of this UAV's tables.
    pub(super) fn bytes(&self) -> usize {
        self.groups.len() * 8
            + self.rank.len() * 4
            + self.fit.len() * 4
            + self.finish.len()
            + self.first.len() * 4
    }
}

/// Offer `v` at 0-based rank `r` of a prefix-minimum Fenwick tree.
fn offer(tree: &mut [(f64, u32)], r: usize, v: (f64, u32)) {
    let mut i = r + 1;
    while i < tree.len() {
        if v.0 < tree[i].0 {
            tree[i] = v;
        }
        i += i & i.wrapping_neg();
    }
}

/// Minimum over the first `count` ranks.
fn min_of_first(tree: &[(f64, u32)], count: usize) -> (f64, u32) {
    let mut best = (f64::INFINITY, NONE);
    let mut i = count;
    while i > 0 {
        if tree[i].0 < best.0 {
            best = tree[i];
        }
        i &= i - 1;
    }
    best
}

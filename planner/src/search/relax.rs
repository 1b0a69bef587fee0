//! Per-UAV tables the joint search reuses: every swap a UAV may make, what
//! it costs, and the cheapest way for that UAV alone to finish after it.
//!
//! The joint problem couples UAVs only through stations (windows, battery
//! counts), so the sum over UAVs of each one's own optimum is a lower bound
//! on any joint plan, and it is consistent: a UAV's cost-to-go is by
//! construction the minimum over its next decisions of their cost plus the
//! cost-to-go after them.
//!
//! A swap option o = (k, station) is reachable from a state with budget B if
//! `k >= next_k` and `need(o) = C[k] + to_soc(o) <= B`, where C is the
//! cumulative SoC used along the route and `B = C[k_state] + soc_state -
//! min_soc + eps`. SoC only falls in flight and C only grows, so that one
//! comparison covers every route point on the way and the station arrival.
//!
//! A pad held until `free_at_s` is not part of the relaxation (whether a
//! swap starts late enough depends on the delays of the UAV's earlier
//! swaps, which the tables do not follow): keeping those options keeps
//! the bound a lower bound, and the joint search refuses the early ones.
//! Only a pad held for good (`free_at_s` infinite) drops its options.

use super::clock::{Clock, Never};
use crate::model::{SOC_EPS, Scenario, Uav};

/// A swap a UAV may make, with the static facts the search needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwapOption {
    /// Route index Pk the swap leaves from.
    pub k: u32,
    /// Station index.
    pub station: u16,
    /// One-way flight time Pk -> station.
    pub to_t: f64,
    /// Flight time back, station -> Pk (longer than `to_t` where PX4 takes
    /// off slower than it lands).
    pub back_t: f64,
    /// Round-trip SoC: the objective's share of this swap.
    pub energy: f64,
    /// C[k] + one-way SoC: reachable from a state whose budget is at least this.
    pub need: f64,
    /// Budget of the state after the swap: C[k] + (1 - back_soc) - min_soc + eps.
    pub budget: f64,
    /// Least energy for the UAV alone to finish after this swap (inf: cannot).
    pub h: f64,
    /// Least number of further swaps for the UAV alone to finish (u32::MAX: cannot).
    pub h_swaps: u32,
}

impl SwapOption {
    /// `energy + h`: what choosing this swap adds to the UAV's bound.
    pub fn value(&self) -> f64 {
        self.energy + self.h
    }
}

/// The relaxation of one UAV.
#[derive(Debug, Clone, Default)]
pub struct UavTable {
    /// Index of the last route point Pn.
    pub n: usize,
    /// C[k]: SoC used from P0 to Pk, summed leg by leg.
    pub cum_soc: Vec<f64>,
    /// T[k]: flight time from P0 to Pk without swaps.
    pub cum_t: Vec<f64>,
    /// Every allowed swap, ordered by (k, station).
    pub options: Vec<SwapOption>,
    /// Budget at the start: soc - min_soc + eps (C[0] = 0).
    pub start_budget: f64,
    /// Least energy for the UAV alone from the start (inf: cannot finish).
    pub start_h: f64,
    /// Least number of swaps for the UAV alone from the start.
    pub start_swaps: u32,
    /// Option indices with finite h, by increasing value (ties: k, station):
    /// the order in which the search tries a UAV's next swap.
    pub by_value: Vec<u32>,
    /// k of each `by_value` entry, side by side: the search skips most
    /// entries on it (too early, or beyond the state's reach), and 4 bytes
    /// in a row instead of a 64-byte option each make that a stream.
    pub by_value_k: Vec<u32>,
    /// `need` of each `by_value` entry, for the same reason.
    pub by_value_need: Vec<f64>,
}

impl UavTable {
    /// Fill [`UavTable::by_value_k`] and [`UavTable::by_value_need`] from
    /// `options` and `by_value`.
    pub fn index_by_value(&mut self) {
        let options = &self.options;
        self.by_value_k.clear();
        self.by_value_k
            .extend(self.by_value.iter().map(|&o| options[o as usize].k));
        self.by_value_need.clear();
        self.by_value_need
            .extend(self.by_value.iter().map(|&o| options[o as usize].need));
    }

    /// The first `by_value` position in `from..from + max` whose k lies in
    /// `lo..=hi`, else the end of that span (at most the list's length).
    pub(crate) fn skip_out_of_reach(&self, from: usize, max: usize, lo: u32, hi: u32) -> usize {
        let end = from.saturating_add(max).min(self.by_value_k.len());
        let ks = &self.by_value_k[from.min(end)..end];
        let inside = |k: u32| k >= lo && k <= hi;
        let mut i = 0;
        // Whole chunks without a branch per entry, then the exact place.
        for chunk in ks.chunks_exact(16) {
            if chunk.iter().fold(false, |a, &k| a | inside(k)) {
                break;
            }
            i += 16;
        }
        from + i
            + ks[i..]
                .iter()
                .position(|&k| inside(k))
                .unwrap_or(ks.len() - i)
    }

    /// Can a UAV in a state with this budget reach Pn without another swap?
    pub fn can_finish(&self, budget: f64) -> bool {
        self.cum_soc[self.n] <= budget
    }
}

/// Prefix minimum over ranks, for "best option whose need fits the budget":
/// the least value and, separately, the fewest swaps, in one walk.
struct MinFenwick {
    tree: Vec<(f64, u32)>,
    top: (f64, u32),
}

impl MinFenwick {
    fn new(len: usize, top: (f64, u32)) -> Self {
        MinFenwick {
            tree: vec![top; len + 1],
            top,
        }
    }
    /// Offer `v` at 0-based rank `r`.
    fn offer(&mut self, r: usize, v: (f64, u32)) {
        let mut i = r + 1;
        while i < self.tree.len() {
            let t = &mut self.tree[i];
            if v.0 < t.0 {
                t.0 = v.0;
            }
            if v.1 < t.1 {
                t.1 = v.1;
            }
            i += i & i.wrapping_neg();
        }
    }
    /// Minima over the first `count` ranks.
    fn min_of_first(&self, count: usize) -> (f64, u32) {
        let mut best = self.top;
        let mut i = count;
        while i > 0 {
            let t = self.tree[i];
            if t.0 < best.0 {
                best.0 = t.0;
            }
            if t.1 < best.1 {
                best.1 = t.1;
            }
            i &= i - 1;
        }
        best
    }
}

/// Buckets over a sorted list of needs, so that "how many needs are at
/// most this budget" starts next to its answer instead of a binary search
/// (one per option: the relaxation's hottest loop).
struct NeedIndex {
    lo: f64,
    scale: f64,
    /// `start[b]`: needs below bucket b's lower edge.
    start: Vec<u32>,
}

impl NeedIndex {
    /// Buckets per need, about.
    const PER_NEED: usize = 4;

    fn new(sorted: &[f64]) -> Self {
        let (lo, hi) = match (sorted.first(), sorted.last()) {
            (Some(&lo), Some(&hi)) if hi > lo && hi.is_finite() && lo.is_finite() => (lo, hi),
            _ => {
                return NeedIndex {
                    lo: 0.0,
                    scale: 0.0,
                    start: vec![0],
                };
            }
        };
        let buckets = sorted.len() * Self::PER_NEED;
        let scale = buckets as f64 / (hi - lo);
        let mut start = Vec::with_capacity(buckets + 1);
        let mut j = 0usize;
        for b in 0..=buckets {
            let edge = lo + b as f64 / scale;
            while j < sorted.len() && sorted[j] < edge {
                j += 1;
            }
            start.push(j as u32);
        }
        NeedIndex { lo, scale, start }
    }

    /// `sorted.partition_point(|&x| x <= budget)`, exactly.
    #[inline]
    fn fits(&self, sorted: &[f64], budget: f64) -> usize {
        let b = ((budget - self.lo) * self.scale).max(0.0);
        let b = if b.is_nan() {
            0
        } else {
            (b as usize).min(self.start.len() - 1)
        };
        // Bucket edges are recomputed in floats: step back to be exact.
        let mut j = self.start[b.saturating_sub(1)] as usize;
        while j > 0 && sorted[j - 1] > budget {
            j -= 1;
        }
        while j < sorted.len() && sorted[j] <= budget {
            j += 1;
        }
        j
    }
}

/// Options built (or put through the dynamic program and the sort) between
/// two questions to the clock: well under a millisecond of work, so an
/// expired clock stops the relaxation within about that; and small
/// fleets (16 UAVs x 50 waypoints x 5 stations: 4 000 options) ask only
/// a few times, as tests that expire a clock after a set number of
/// questions expect.
const CLOCK_WORK: usize = 2048;

/// Counts the relaxation's work and asks the clock every [`CLOCK_WORK`].
struct Pace<'a> {
    clock: &'a mut dyn Clock,
    work: usize,
}

impl Pace<'_> {
    /// Count `n` units of work; whether the time is up.
    fn spend(&mut self, n: usize) -> bool {
        self.work += n;
        if self.work < CLOCK_WORK {
            return false;
        }
        self.work = 0;
        self.clock.expired()
    }
}

/// Build every UAV's table.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::relax::relax;
/// let file = random(&RandomParams::default()).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let tables = relax(&scn);
/// assert_eq!(tables.len(), scn.uavs.len());
/// // The sum of the UAVs' own optima is the joint search's first bound.
/// assert!(tables.iter().all(|t| t.start_h.is_finite()));
/// ```
pub fn relax(scn: &Scenario) -> Vec<UavTable> {
    relax_until(scn, &mut Never).unwrap_or_default()
}

/// [`relax`] until `clock` expires: `None` then. At 128 UAVs x 500 waypoints
/// the tables take a large part of a second, so a solve with a deadline
/// must be able to stop here too; the clock is asked every
/// [`CLOCK_WORK`] options.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::relax::relax_until;
/// let file = random(&RandomParams::default()).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// assert!(relax_until(&scn, &mut || true).is_none());
/// assert!(relax_until(&scn, &mut || false).is_some());
/// ```
pub fn relax_until(scn: &Scenario, clock: &mut dyn Clock) -> Option<Vec<UavTable>> {
    let (tables, complete) = relax_some_until(scn, clock);
    complete.then_some(tables)
}

/// [`relax_until`], keeping what was done: the tables of the first UAVs
/// (scenario order) finished before `clock` expired, and whether that is
/// every UAV. Each finished table's `start_h` is that UAV's own optimum,
/// so their sum is a proven lower bound even when the rest is missing
/// (a UAV's detour energy is never negative): what a solve whose deadline
/// came during the relaxation can still report with its first plan.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::relax::{relax, relax_some_until};
/// let file = random(&RandomParams::default()).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let (none, complete) = relax_some_until(&scn, &mut || true);
/// assert!(!complete && none.len() < scn.uavs.len());
/// let (all, complete) = relax_some_until(&scn, &mut || false);
/// assert!(complete && all.len() == scn.uavs.len());
/// assert_eq!(all[0].start_h, relax(&scn)[0].start_h);
/// ```
pub fn relax_some_until(scn: &Scenario, clock: &mut dyn Clock) -> (Vec<UavTable>, bool) {
    let mut out = Vec::with_capacity(scn.uavs.len());
    let mut pace = Pace { clock, work: 0 };
    for ui in 0..scn.uavs.len() {
        match relax_uav_until(scn, ui, &mut pace) {
            Some(t) => out.push(t),
            None => return (out, false),
        }
    }
    (out, true)
}

/// Build the table of UAV `ui` by dynamic programming over (k, station),
/// from the route's end backwards.
pub fn relax_uav(scn: &Scenario, ui: usize) -> UavTable {
    let mut pace = Pace {
        clock: &mut Never,
        work: 0,
    };
    relax_uav_until(scn, ui, &mut pace).unwrap_or_default()
}

/// Option indices with finite h by increasing value, ties by index: the
/// order [`UavTable::by_value`] holds.
pub(crate) fn by_value_of(options: &[SwapOption]) -> Vec<u32> {
    // Unsigned keys in the same order; built in index order, so a stable
    // sort by key alone breaks ties by index.
    let mut keyed: Vec<(u64, u32)> = (0..options.len() as u32)
        .filter(|&o| options[o as usize].h.is_finite())
        .map(|o| {
            (
                (total_key(options[o as usize].value()) as u64) ^ (1 << 63),
                o,
            )
        })
        .collect();
    radix_sort(&mut keyed);
    keyed.into_iter().map(|(_, o)| o).collect()
}

/// Sort by key, stably (ties keep their order): least significant byte
/// first, skipping the bytes every key shares (most of a value's exponent).
/// At 128 UAVs x 500 waypoints x 54 stations the tables' 3.5 million
/// options made the comparison sort a third of the relaxation.
fn radix_sort(v: &mut Vec<(u64, u32)>) {
    if v.len() <= 64 {
        v.sort_by_key(|e| e.0); // stable
        return;
    }
    let mut counts = [[0usize; 256]; 8];
    for &(key, _) in v.iter() {
        for (byte, count) in counts.iter_mut().enumerate() {
            count[((key >> (8 * byte)) & 0xff) as usize] += 1;
        }
    }
    let mut buf = vec![(0u64, 0u32); v.len()];
    for (byte, count) in counts.iter_mut().enumerate() {
        if count.contains(&v.len()) {
            continue; // one value of this byte: nothing moves
        }
        let mut at = 0;
        for c in count.iter_mut() {
            (*c, at) = (at, at + *c);
        }
        for &e in v.iter() {
            let d = ((e.0 >> (8 * byte)) & 0xff) as usize;
            buf[count[d]] = e;
            count[d] += 1;
        }
        std::mem::swap(v, &mut buf);
    }
}

/// A key whose integer order is `f64::total_cmp`'s order.
fn total_key(x: f64) -> i64 {
    let b = x.to_bits() as i64;
    b ^ ((((b >> 63) as u64) >> 1) as i64)
}

/// C[k] and T[k] of a UAV's route: SoC used and flight time from P0 to Pk.
fn route_sums(u: &Uav) -> (Vec<f64>, Vec<f64>) {
    let n = u.route.last();
    let mut cum_soc = Vec::with_capacity(n + 1);
    let mut cum_t = Vec::with_capacity(n + 1);
    let (mut c, mut t) = (0.0, 0.0);
    for k in 0..=n {
        let leg = u.leg_time(k);
        t += leg;
        c += u.soc_use(leg);
        cum_t.push(t);
        cum_soc.push(c);
    }
    (cum_soc, cum_t)
}

fn relax_uav_until(scn: &Scenario, ui: usize, pace: &mut Pace) -> Option<UavTable> {
    let (cum_soc, cum_t) = route_sums(&scn.uavs[ui]);
    let (options, undominated) = build_options(scn, ui, &cum_soc, pace)?;
    table_of(scn, ui, (cum_soc, cum_t), options, &undominated, pace, true)
}

/// The table of UAV `ui` from its options (ordered by (k, station)) and
/// those of them no other at the same k dominates: the cost-to-go of every
/// option by dynamic programming from the route's end backwards, and, if
/// `sort`, the joint search's `by_value` order (else left empty).
fn table_of(
    scn: &Scenario,
    ui: usize,
    (cum_soc, cum_t): (Vec<f64>, Vec<f64>),
    mut options: Vec<SwapOption>,
    undominated: &[u32],
    pace: &mut Pace,
    sort: bool,
) -> Option<UavTable> {
    let u = &scn.uavs[ui];
    let n = cum_soc.len() - 1;
    // Ranks by need among the options that can be a best next swap, so
    // that "need <= budget" is a prefix: a dominated option is never the
    // cheapest one that fits (its dominator fits too and costs no more),
    // so leaving it out changes no minimum.
    let mut order: Vec<(i64, u32)> = undominated
        .iter()
        .map(|&o| (total_key(options[o as usize].need), o))
        .collect();
    order.sort_unstable();
    let sorted_need: Vec<f64> = order
        .iter()
        .map(|&(_, o)| options[o as usize].need)
        .collect();
    let mut rank = vec![0u32; undominated.len()];
    for (r, &(_, o)) in order.iter().enumerate() {
        // undominated is increasing, so the position is a binary search.
        let at = undominated.partition_point(|&x| x < o);
        rank[at] = r as u32;
    }
    drop(order);
    let index = NeedIndex::new(&sorted_need);
    let fits = |budget: f64| index.fits(&sorted_need, budget);
    let mut best = MinFenwick::new(sorted_need.len(), (f64::INFINITY, u32::MAX));
    let finish_energy = |b: f64| if cum_soc[n] <= b { 0.0 } else { f64::INFINITY };
    let finish_swaps = |b: f64| if cum_soc[n] <= b { 0 } else { u32::MAX };

    // Options at one k cannot follow each other: compute a whole k, then offer it.
    let mut hi = options.len();
    let mut d_hi = undominated.len();
    while hi > 0 {
        let k = options[hi - 1].k;
        let mut lo = hi;
        while lo > 0 && options[lo - 1].k == k {
            lo -= 1;
        }
        for o in &mut options[lo..hi] {
            let (h, h_swaps) = best.min_of_first(fits(o.budget));
            o.h = finish_energy(o.budget).min(h);
            o.h_swaps = finish_swaps(o.budget).min(h_swaps);
        }
        let mut d_lo = d_hi;
        while d_lo > 0 && undominated[d_lo - 1] as usize >= lo {
            d_lo -= 1;
        }
        for d in d_lo..d_hi {
            let o = &options[undominated[d] as usize];
            if o.h.is_finite() {
                best.offer(rank[d] as usize, (o.value(), o.h_swaps.saturating_add(1)));
            }
        }
        (hi, d_hi) = (lo, d_lo);
    }
    if pace.spend(options.len()) {
        return None; // before the sort: the last few ms of a UAV's table
    }
    let start_budget = u.soc - scn.min_soc + SOC_EPS;
    let (h, swaps) = best.min_of_first(fits(start_budget));
    let start_h = finish_energy(start_budget).min(h);
    let start_swaps = finish_swaps(start_budget).min(swaps);

    // Increasing value, ties by (k, station): the index order. The
    // construction alone does not need it.
    let by_value = if sort {
        by_value_of(&options)
    } else {
        Vec::new()
    };
    let mut table = UavTable {
        n,
        cum_soc,
        cum_t,
        options,
        start_budget,
        start_h,
        start_swaps,
        by_value,
        by_value_k: Vec::new(),
        by_value_need: Vec::new(),
    };
    table.index_by_value();
    Some(table)
}

#[cfg(test)]
mod tests;

mod nearest;
mod options;
pub use nearest::{FirstTables, relax_nearest_until};
use options::{OptionRules, build_options, push_option};

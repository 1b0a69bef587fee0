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

use crate::model::{SOC_EPS, Scenario, TIME_EPS};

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
}

impl UavTable {
    /// Can a UAV in a state with this budget reach Pn without another swap?
    pub fn can_finish(&self, budget: f64) -> bool {
        self.cum_soc[self.n] <= budget
    }
}

/// Prefix minimum over ranks, for "best option whose need fits the budget".
struct MinFenwick<T: Copy + PartialOrd> {
    tree: Vec<T>,
    top: T,
}

impl<T: Copy + PartialOrd> MinFenwick<T> {
    fn new(len: usize, top: T) -> Self {
        MinFenwick {
            tree: vec![top; len + 1],
            top,
        }
    }
    /// Offer `v` at 0-based rank `r`.
    fn offer(&mut self, r: usize, v: T) {
        let mut i = r + 1;
        while i < self.tree.len() {
            if v < self.tree[i] {
                self.tree[i] = v;
            }
            i += i & i.wrapping_neg();
        }
    }
    /// Minimum over the first `count` ranks.
    fn min_of_first(&self, count: usize) -> T {
        let mut best = self.top;
        let mut i = count;
        while i > 0 {
            if self.tree[i] < best {
                best = self.tree[i];
            }
            i &= i - 1;
        }
        best
    }
}

/// Build every UAV's table.
pub fn relax(scn: &Scenario) -> Vec<UavTable> {
    (0..scn.uavs.len()).map(|u| relax_uav(scn, u)).collect()
}

/// Build the table of UAV `ui` by dynamic programming over (k, station),
/// from the route's end backwards: O(nS log nS).
pub fn relax_uav(scn: &Scenario, ui: usize) -> UavTable {
    let u = &scn.uavs[ui];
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
    let lim = scn.min_soc - SOC_EPS;
    let mut options = Vec::new();
    for (k, &c_k) in cum_soc.iter().enumerate().take(n) {
        if k == 0 && u.grounded {
            continue; // it leaves for a station only from the air
        }
        for (si, st) in scn.stations.iter().enumerate() {
            if st.batteries == 0 || !st.usable_for(u.id) {
                continue; // no pack, or a pad held for good (parked UAV)
            }
            let to_t = u.time_to_station(k, st);
            if let Some(max) = scn.max_leg_to_station_s
                && to_t > max + TIME_EPS
            {
                continue;
            }
            let to_soc = u.soc_use(to_t);
            let back_t = u.time_from_station(k, st);
            let back_soc = u.soc_use(back_t);
            if 1.0 - back_soc < lim {
                continue; // could not even fly back to Pk on a fresh battery
            }
            options.push(SwapOption {
                k: k as u32,
                station: si as u16,
                to_t,
                back_t,
                energy: to_soc + back_soc,
                need: c_k + to_soc,
                budget: c_k + (1.0 - back_soc) - scn.min_soc + SOC_EPS,
                h: f64::INFINITY,
                h_swaps: u32::MAX,
            });
        }
    }
    // Ranks by need, so that "need <= budget" is a prefix.
    let mut order: Vec<u32> = (0..options.len() as u32).collect();
    order.sort_by(|&a, &b| {
        options[a as usize]
            .need
            .total_cmp(&options[b as usize].need)
    });
    let sorted_need: Vec<f64> = order.iter().map(|&o| options[o as usize].need).collect();
    let mut rank = vec![0usize; options.len()];
    for (r, &o) in order.iter().enumerate() {
        rank[o as usize] = r;
    }
    let fits = |budget: f64| sorted_need.partition_point(|&x| x <= budget);
    let mut best_energy = MinFenwick::new(options.len(), f64::INFINITY);
    let mut best_swaps = MinFenwick::new(options.len(), u32::MAX);
    let finish_energy = |b: f64| if cum_soc[n] <= b { 0.0 } else { f64::INFINITY };
    let finish_swaps = |b: f64| if cum_soc[n] <= b { 0 } else { u32::MAX };

    // Options at one k cannot follow each other: compute a whole k, then offer it.
    let mut hi = options.len();
    while hi > 0 {
        let k = options[hi - 1].k;
        let mut lo = hi;
        while lo > 0 && options[lo - 1].k == k {
            lo -= 1;
        }
        for o in &mut options[lo..hi] {
            let r = fits(o.budget);
            o.h = finish_energy(o.budget).min(best_energy.min_of_first(r));
            o.h_swaps = finish_swaps(o.budget).min(best_swaps.min_of_first(r));
        }
        for (i, o) in options[lo..hi].iter().enumerate() {
            if o.h.is_finite() {
                best_energy.offer(rank[lo + i], o.value());
                best_swaps.offer(rank[lo + i], o.h_swaps.saturating_add(1));
            }
        }
        hi = lo;
    }
    let start_budget = u.soc - scn.min_soc + SOC_EPS;
    let r = fits(start_budget);
    let start_h = finish_energy(start_budget).min(best_energy.min_of_first(r));
    let start_swaps = finish_swaps(start_budget).min(best_swaps.min_of_first(r));

    let mut by_value: Vec<u32> = (0..options.len() as u32)
        .filter(|&o| options[o as usize].h.is_finite())
        .collect();
    by_value.sort_by(|&a, &b| {
        let (x, y) = (&options[a as usize], &options[b as usize]);
        x.value()
            .total_cmp(&y.value())
            .then(x.k.cmp(&y.k))
            .then(x.station.cmp(&y.station))
    });
    UavTable {
        n,
        cum_soc,
        cum_t,
        options,
        start_budget,
        start_h,
        start_swaps,
        by_value,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::from_toml;

    fn scn(text: &str) -> Scenario {
        from_toml(text, "t.toml".as_ref(), ".".as_ref(), "t").expect("valid scenario")
    }

    const LINE: &str = r#"
        frame = "local"
        [planner]
        min_soc = 0.2
        safety_margin_s = 0.0
        [[uav]]
        id = 1
        speed_mps = 1.0
        max_flight_time_s = 100.0
        soc = 1.0
        position = [0.0, 0.0, 0.0]
        waypoints = [[30.0, 0.0, 0.0], [60.0, 0.0, 0.0], [90.0, 0.0, 0.0], [120.0, 0.0, 0.0], [150.0, 0.0, 0.0]]
        [[station]]
        id = 201
        position = [60.0, 5.0, 0.0]
        batteries = 5
        swap_time_s = 10.0
        [[station]]
        id = 202
        position = [120.0, 1.0, 0.0]
        batteries = 5
        swap_time_s = 10.0
    "#;

    #[test]
    fn cost_to_go_is_the_cheapest_way_to_finish_alone() {
        let t = relax_uav(&scn(LINE), 0);
        assert_eq!(t.n, 5);
        // 150 s of flight, 80 s usable per battery: one swap will not do
        // unless it is at P2 or later... P2 (60 s used) to P5 is 90 s: too
        // long; P4 at 120 s is beyond the first battery. So two swaps: P2 at
        // 201 (0.1) and P4 at 202 (0.02).
        assert!((t.start_h - 0.12).abs() < 1e-12, "{}", t.start_h);
        assert_eq!(t.start_swaps, 2);
        // After the swap at (P4, 202) the UAV finishes without another.
        let o = t
            .options
            .iter()
            .find(|o| o.k == 4 && o.station == 1)
            .unwrap();
        assert_eq!(o.h, 0.0);
        assert_eq!(o.h_swaps, 0);
        // by_value starts with the cheapest way on.
        let first = &t.options[t.by_value[0] as usize];
        assert!(
            first.value()
                <= t.options
                    .iter()
                    .filter(|o| o.h.is_finite())
                    .map(|o| o.value())
                    .fold(f64::INFINITY, f64::min)
                    + 1e-15
        );
    }

    #[test]
    fn options_respect_batteries_and_the_leg_limit() {
        let text = LINE.replace(
            "batteries = 5\n        swap_time_s = 10.0\n        [[station]]",
            "batteries = 0\n        swap_time_s = 10.0\n        [[station]]",
        );
        let t = relax_uav(&scn(&text), 0);
        assert!(
            t.options.iter().all(|o| o.station == 1),
            "station 201 has no batteries"
        );
        let text = LINE.replace(
            "safety_margin_s = 0.0",
            "safety_margin_s = 0.0\n        max_leg_to_station_s = 2.0",
        );
        let t = relax_uav(&scn(&text), 0);
        assert!(t.options.iter().all(|o| o.to_t <= 2.0));
        assert!(
            !t.start_h.is_finite(),
            "only the 1 m leg at P4 is allowed: not enough"
        );
    }

    #[test]
    fn a_grounded_uav_leaves_only_from_the_air() {
        let mut s = scn(LINE);
        assert!(relax_uav(&s, 0).options.iter().any(|o| o.k == 0));
        s.uavs[0].grounded = true;
        let t = relax_uav(&s, 0);
        assert!(!t.options.is_empty() && t.options.iter().all(|o| o.k >= 1));
    }
}

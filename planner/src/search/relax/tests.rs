//! The relaxation against its reference (the full dynamic program over
//! every option, as before the dominance pruning): the tables must be equal
//! bit for bit, so the bound and the search are the same; and its own
//! small cases.

use super::*;
use crate::generate::{RandomParams, random};
use crate::model::TIME_EPS;
use crate::scenario::{MissionSource, build, from_toml, load};
use crate::search::{Limits, Search};

/// The generic prefix minimum the reference used.
struct RefFenwick<T: Copy + PartialOrd> {
    tree: Vec<T>,
    top: T,
}

impl<T: Copy + PartialOrd> RefFenwick<T> {
    fn new(len: usize, top: T) -> Self {
        RefFenwick {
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

/// The relaxation as it was before the dominance pruning and the clock
/// (every option offered to the prefix minimum, ranks over all options):
/// the reference the new one must equal bit for bit.
fn reference_relax_uav(scn: &Scenario, ui: usize) -> UavTable {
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
    let mut best_energy = RefFenwick::new(options.len(), f64::INFINITY);
    let mut best_swaps = RefFenwick::new(options.len(), u32::MAX);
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
        by_value_k: Vec::new(),
        by_value_need: Vec::new(),
    }
}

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
        "batteries = 5\n    swap_time_s = 10.0\n    [[station]]",
        "batteries = 0\n    swap_time_s = 10.0\n    [[station]]",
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

/// The reference table without the options no state can reach (more SoC
/// to the station than any state at Pk has left), which the relaxation
/// leaves out; checks that none of them could be taken from any state
/// the reference's own options lead to.
fn reachable(scn: &Scenario, ui: usize, mut t: UavTable) -> UavTable {
    let u = &scn.uavs[ui];
    let cap = (u.soc - scn.min_soc).max(1.0 - scn.min_soc) + SOC_EPS + 1e-9;
    // The most budget any state that may swap at Pk can have: the start's,
    // or a fresh pack's after a swap at an earlier point.
    let mut most_before = vec![t.start_budget; t.n + 2];
    for o in &t.options {
        let k = o.k as usize + 1;
        most_before[k] = most_before[k].max(o.budget);
    }
    for k in 1..most_before.len() {
        most_before[k] = most_before[k].max(most_before[k - 1]);
    }
    let keep: Vec<bool> = t
        .options
        .iter()
        .map(|o| {
            let kept = o.need <= t.cum_soc[o.k as usize] + cap;
            assert!(
                kept || o.need > most_before[o.k as usize],
                "left out but reachable: {o:?}"
            );
            kept
        })
        .collect();
    let mut new_index = vec![u32::MAX; t.options.len()];
    let mut next = 0u32;
    for (i, &k) in keep.iter().enumerate() {
        if k {
            new_index[i] = next;
            next += 1;
        }
    }
    let mut i = 0;
    t.options.retain(|_| {
        i += 1;
        keep[i - 1]
    });
    t.by_value = t
        .by_value
        .iter()
        .filter(|&&o| keep[o as usize])
        .map(|&o| new_index[o as usize])
        .collect();
    t.index_by_value();
    t
}

/// Every field of two tables equal, floats bit for bit.
fn assert_same(a: &UavTable, b: &UavTable, what: &str) {
    assert_eq!(a.n, b.n, "{what}: n");
    assert_eq!(a.cum_soc, b.cum_soc, "{what}: cum_soc");
    assert_eq!(a.cum_t, b.cum_t, "{what}: cum_t");
    assert_eq!(a.options.len(), b.options.len(), "{what}: option count");
    for (x, y) in a.options.iter().zip(&b.options) {
        assert_eq!(x, y, "{what}: option");
        assert_eq!(x.h.to_bits(), y.h.to_bits(), "{what}: h of {x:?}");
    }
    assert_eq!(a.by_value, b.by_value, "{what}: by_value");
    assert_eq!(a.by_value_k, b.by_value_k, "{what}: by_value_k");
    assert_eq!(a.by_value_need, b.by_value_need, "{what}: by_value_need");
    assert_eq!(a.start_h.to_bits(), b.start_h.to_bits(), "{what}: start_h");
    assert_eq!(a.start_swaps, b.start_swaps, "{what}: start_swaps");
    assert_eq!(a.start_budget, b.start_budget, "{what}: start_budget");
}

/// The tables of both relaxations equal, and the joint A* on each ends at
/// the same optimum (or the same budget-stopped result).
fn check_scenario(scn: &Scenario, what: &str) {
    let new = relax(scn);
    let old: Vec<UavTable> = (0..scn.uavs.len())
        .map(|u| reachable(scn, u, reference_relax_uav(scn, u)))
        .collect();
    for (u, (a, b)) in new.iter().zip(&old).enumerate() {
        assert_same(a, b, &format!("{what} UAV {u}"));
    }
    let limits = Limits {
        max_nodes: 200_000,
        ..Limits::default()
    };
    let mut energy = Vec::new();
    for tables in [&new, &old] {
        let mut search = Search::default();
        search.prepare(scn, tables, &limits);
        let r = search.run(scn, tables, &limits);
        energy.push((r.found, r.complete, r.energy.to_bits(), r.bound.to_bits()));
    }
    assert_eq!(energy[0], energy[1], "{what}: search results differ");
}

fn shared_scenario(dir: &str, file: &str) -> Scenario {
    let shared = std::env::var_os("DRONEPORT_SHARED")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared")
        });
    let path = shared
        .join("scenarios")
        .join(dir)
        .join(format!("{file}.toml"));
    load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn equals_the_reference_on_the_shared_scenarios() {
    for (dir, file) in [
        ("park", "park"),
        ("park", "park-px4"),
        ("park-paper", "park-paper"),
    ] {
        let scn = shared_scenario(dir, file);
        check_scenario(&scn, file);
    }
}

#[test]
fn equals_the_reference_on_random_instances() {
    for seed in 1..=12 {
        let p = RandomParams {
            seed,
            uavs: 2 + (seed as usize % 4),
            waypoints: 20 + 10 * (seed as usize % 3),
            stations: 2 + (seed as usize % 7),
            ..RandomParams::default()
        };
        let file = random(&p).expect("generates");
        let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
        check_scenario(&scn, &format!("random seed {seed}"));
    }
}

#[test]
fn equals_the_reference_at_many_stations() {
    // 54 stations: most options are dominated, the case the pruning is for.
    let p = RandomParams {
        seed: 3,
        uavs: 2,
        waypoints: 120,
        stations: 54,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    let new = relax(&scn);
    for (u, t) in new.iter().enumerate() {
        assert_same(
            t,
            &reachable(&scn, u, reference_relax_uav(&scn, u)),
            &format!("54 stations UAV {u}"),
        );
    }
}

#[test]
fn an_expired_clock_stops_it_at_once() {
    let p = RandomParams {
        seed: 1,
        uavs: 3,
        waypoints: 200,
        stations: 10,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    let mut asked = 0u32;
    let mut never = || {
        asked += 1;
        false
    };
    assert!(relax_until(&scn, &mut never).is_some());
    // About 6 000 options, built then sorted: asked every CLOCK_WORK.
    let options: usize = relax(&scn).iter().map(|t| t.options.len()).sum();
    assert!(
        asked >= 2 && asked as usize <= 2 * options / CLOCK_WORK + 1,
        "{asked}"
    );
    let mut checks = 0u32;
    let mut clock = || {
        checks += 1;
        true
    };
    assert!(relax_until(&scn, &mut clock).is_none());
    assert_eq!(checks, 1, "stopped at the first question");
}

#[test]
fn radix_sort_is_the_comparison_sort() {
    // Keys with many ties and with bytes all keys share, as values are:
    // the same order as sorting (key, index) pairs.
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for len in [0usize, 1, 5, 64, 65, 300, 5_000] {
        let v: Vec<(u64, u32)> = (0..len as u32)
            .map(|i| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let value = 1.0 + (x % 97) as f64 / 8.0; // ties, one exponent range
                ((total_key(value) as u64) ^ (1 << 63), i)
            })
            .collect();
        let mut expect = v.clone();
        expect.sort_unstable();
        let mut got = v;
        radix_sort(&mut got);
        assert_eq!(got, expect, "len {len}");
    }
}

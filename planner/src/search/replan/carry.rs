//! The last plan carried over to a new scenario: its swaps named by what
//! survives a replan (the UAV's id, the route point's mission seq or
//! position, the station's id), never by index, since route indices shift
//! as a UAV flies on and UAVs and stations come and go.

use std::collections::BTreeMap;

use super::proof::Proof;
use crate::model::{Scenario, Uav, windows_overlap};
use crate::search::improve::{Decisions, uav_windows};
use crate::search::relax::UavTable;

/// A route point as a replan finds it again: by the mission seq of its
/// item (with its place among the points of that seq: an RTL flies three),
/// else (inline waypoints, P0) by its position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PointKey {
    /// Mission seq, and which of the points carrying it (0 first).
    Seq(u16, u16),
    /// Position bits (x, y, z), and which of the points there (0 first).
    At([u64; 3], u16),
}

/// Every route point's key, by route index.
pub fn point_keys(u: &Uav) -> Vec<PointKey> {
    let mut seen: BTreeMap<PointKey, u16> = BTreeMap::new();
    let r = &u.route;
    (0..r.points.len())
        .map(|k| {
            let p = &r.points[k];
            let base = match r.seqs.get(k).copied().flatten() {
                Some(seq) => PointKey::Seq(seq, 0),
                None => PointKey::At([p.x.to_bits(), p.y.to_bits(), p.z.to_bits()], 0),
            };
            let n = seen.entry(base).or_insert(0);
            let key = match base {
                PointKey::Seq(s, _) => PointKey::Seq(s, *n),
                PointKey::At(b, _) => PointKey::At(b, *n),
            };
            *n += 1;
            key
        })
        .collect()
}

/// One swap of a plan, by names that survive a replan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct KeyedSwap {
    pub uav: u8,
    pub point: PointKey,
    pub station: u8,
}

/// A plan as a replan carries it: its swaps by [`KeyedSwap`], sorted.
///
/// ```
/// use planner::model::{Point, Scenario, Station, Uav};
/// use planner::search::replan::LastPlan;
/// let pts = (0..4).map(|i| Point::new(i as f64 * 10.0, 0.0, 0.0)).collect();
/// let scn = Scenario {
///     name: "t".into(), origin: None, min_soc: 0.2, safety_margin_s: 0.0,
///     max_leg_to_station_s: None,
///     uavs: vec![Uav::on_points(7, 1.0, 100.0, 1.0, pts)],
///     stations: vec![Station::free(201, Point::new(20.0, 1.0, 0.0), 1, 5.0)],
/// };
/// let last = LastPlan::new(&scn, &[vec![(2, 0)]]);
/// assert_eq!(last.len(), 1);
/// assert_eq!(last.swaps()[0].uav, 7);
/// assert_eq!(last.swaps()[0].station, 201);
/// ```
#[derive(Debug, Clone, Default)]
pub struct LastPlan {
    swaps: Vec<KeyedSwap>,
    proof: Option<Proof>,
}

impl LastPlan {
    /// The plan `swaps` (per UAV of `scn`: `(k, station index)`) by names.
    pub fn new(scn: &Scenario, swaps: &[Vec<(usize, usize)>]) -> LastPlan {
        let mut out = Vec::new();
        for (u, list) in scn.uavs.iter().zip(swaps) {
            let keys = point_keys(u);
            for &(k, s) in list {
                if let (Some(&point), Some(st)) = (keys.get(k), scn.stations.get(s)) {
                    out.push(KeyedSwap {
                        uav: u.id,
                        point,
                        station: st.id,
                    });
                }
            }
        }
        out.sort_unstable();
        LastPlan {
            swaps: out,
            proof: None,
        }
    }

    /// The plan with the lower bound its solve proved on `scn`'s optimum
    /// (`Solution::bound`): a replan of a scenario that only restricts
    /// `scn` reuses it ([`Proof`]).
    pub fn with_bound(mut self, scn: &Scenario, bound: f64) -> LastPlan {
        self.proof = Some(Proof {
            scenario: scn.clone(),
            bound,
        });
        self
    }

    /// The bound of [`LastPlan::with_bound`], if given.
    pub fn proof(&self) -> Option<&Proof> {
        self.proof.as_ref()
    }

    /// Its swaps, sorted.
    pub fn swaps(&self) -> &[KeyedSwap] {
        &self.swaps
    }

    /// How many swaps it has.
    pub fn len(&self) -> usize {
        self.swaps.len()
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.swaps.is_empty()
    }

    /// Swaps changed from `self` to `next`: those of either not in the
    /// other, leaving out swaps of `self` that `scn` (the scenario of
    /// `next`) can no longer name (flown past, UAV or station gone): no
    /// plan could keep those.
    pub fn churn(&self, next: &LastPlan, scn: &Scenario) -> usize {
        let nameable = |s: &KeyedSwap| {
            scn.station_index(s.station).is_some()
                && scn
                    .uav_index(s.uav)
                    .is_some_and(|u| point_keys(&scn.uavs[u]).contains(&s.point))
        };
        let gone = self
            .swaps
            .iter()
            .filter(|s| nameable(s) && next.swaps.binary_search(s).is_err())
            .count();
        let new = next
            .swaps
            .iter()
            .filter(|s| self.swaps.binary_search(s).is_err())
            .count();
        gone + new
    }
}

/// The last plan on the new scenario's tables.
#[derive(Debug, Clone)]
pub struct Carried {
    /// Per UAV, the options kept (k increasing); empty for a broken UAV.
    pub plan: Decisions,
    /// Per UAV: its carried part is invalid now (SoC, windows, batteries,
    /// pads): it must be planned again.
    pub broken: Vec<bool>,
    /// Per UAV: it has a swap that must not change (under way, or leaving
    /// within the commit horizon); never a broken UAV.
    pub frozen: Vec<bool>,
    /// Swaps of the last plan that the new scenario cannot name.
    pub dropped: usize,
}

/// A swap under way: the UAV has left its mission for `station` and a new
/// plan cannot take it back (the bridge keeps it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnderWay {
    pub uav: u8,
    pub station: u8,
}

/// Carry `last` onto `scn` (with its `tables`): swaps by name, those
/// under way as the UAV's swap from where it is now (P0), each UAV's part
/// checked alone (SoC) and against the UAVs before it (windows, batteries,
/// pads); a UAV with a swap leaving within `horizon_s` (or under way) is
/// frozen.
pub fn carry(
    scn: &Scenario,
    tables: &[UavTable],
    last: &LastPlan,
    under_way: &[UnderWay],
    horizon_s: f64,
) -> Carried {
    let n = scn.uavs.len();
    let mut plan: Decisions = vec![Vec::new(); n];
    let mut dropped = 0;
    let mut forced = vec![false; n];
    let option = |t: &UavTable, k: usize, s: usize| {
        t.options
            .binary_search_by(|o| (o.k as usize, o.station as usize).cmp(&(k, s)))
            .ok()
            .map(|i| i as u32)
    };
    for (ui, u) in scn.uavs.iter().enumerate() {
        let t = &tables[ui];
        let keys = point_keys(u);
        let from = last.swaps.partition_point(|s| s.uav < u.id);
        for s in last.swaps[from..].iter().take_while(|s| s.uav == u.id) {
            let k = keys.iter().position(|p| *p == s.point);
            let st = scn.station_index(s.station);
            match (k, st) {
                (Some(k), Some(si)) => match option(t, k, si) {
                    Some(o) => plan[ui].push(o),
                    None => dropped += 1,
                },
                _ => dropped += 1,
            }
        }
        if let Some(w) = under_way.iter().find(|w| w.uav == u.id)
            && let Some(si) = scn.station_index(w.station)
            && let Some(o) = option(t, 0, si)
        {
            plan[ui].retain(|&x| t.options[x as usize].k != 0);
            plan[ui].push(o);
            forced[ui] = true;
        }
        plan[ui].sort_unstable();
        plan[ui].dedup_by_key(|o| t.options[*o as usize].k);
    }
    let mut broken = vec![false; n];
    let mut frozen = vec![false; n];
    let mut books: Vec<Vec<[f64; 2]>> = vec![Vec::new(); scn.stations.len()];
    let mut windows = Vec::new();
    for ui in 0..n {
        let t = &tables[ui];
        if !alone_ok(t, &plan[ui]) {
            broken[ui] = true;
            plan[ui].clear();
            continue;
        }
        windows.clear();
        uav_windows(scn, t, &plan[ui], &mut windows);
        let id = scn.uavs[ui].id;
        let clash = windows.iter().enumerate().any(|(i, &(s, w))| {
            let st = &scn.stations[s as usize];
            let here = windows[..i].iter().filter(|x| x.0 == s).count();
            !st.pad_free_for(id, w)
                || books[s as usize].len() + here >= st.batteries as usize
                || books[s as usize].iter().any(|&b| windows_overlap(b, w))
        });
        if clash {
            broken[ui] = true;
            plan[ui].clear();
            continue;
        }
        for &(s, w) in &windows {
            books[s as usize].push(w);
        }
        frozen[ui] = forced[ui] || departs_within(scn, t, &plan[ui], horizon_s);
    }
    Carried {
        plan,
        broken,
        frozen,
        dropped,
    }
}

/// Whether one UAV's swaps keep it above min SoC and let it finish (its
/// table's budgets: the relaxation's own test of a chain).
pub fn alone_ok(t: &UavTable, opts: &[u32]) -> bool {
    let (mut next_k, mut budget) = (0u32, t.start_budget);
    for &oi in opts {
        let o = &t.options[oi as usize];
        if o.k < next_k || o.need > budget {
            return false;
        }
        (next_k, budget) = (o.k + 1, o.budget);
    }
    t.can_finish(budget)
}

/// Whether a swap of the plan leaves its Pk within `horizon_s` from now
/// (before it: a horizon of 0 freezes nothing).
fn departs_within(scn: &Scenario, t: &UavTable, opts: &[u32], horizon_s: f64) -> bool {
    let mut delay = 0.0;
    for &oi in opts {
        let o = &t.options[oi as usize];
        if t.cum_t[o.k as usize] + delay < horizon_s {
            return true;
        }
        delay += o.to_t + o.back_t + scn.stations[o.station as usize].swap_time_s;
    }
    false
}

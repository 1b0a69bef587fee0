//! Optimality of the planner on tiny scenarios.
//!
//! Everything here is checked against a model written again, from
//! FORMAT.md alone, in this file (it never calls `planner::model::simulate`
//! or `validate`), and against an exhaustive oracle that tries every
//! combination of per-UAV swap sets. Random scenarios live on a coarse grid
//! (steps of 5 m or 10 m, integer speeds, round times), and ties are planted
//! on purpose (UAVs that reach a point or station with exactly min_soc left,
//! leg limits met exactly, windows that exactly touch), so the tolerances of
//! FORMAT.md are exercised, not just the typical case.

use planner::model::{Point, Scenario, Speeds, Station, Uav, VerticalRates};
use planner::search::{Limits, Planner, Solution};
use proptest::prelude::*;
use proptest::test_runner::Config as ProptestConfig;
use shared_types::PlanStatus;

/// FORMAT.md: SoC and leg limits have 1e-9 slack; windows touching within
/// 1e-9 s do not overlap. Energies must agree to this much.
const EPS: f64 = 1e-9;

/// The oracle enumerates at most this many combinations of per-UAV swap sets.
const MAX_COMBINATIONS: u64 = 200_000;

/// One UAV's swaps, `(k, station index)` in increasing k.
type Swaps = Vec<(usize, usize)>;

// ---------------------------------------------------------------------------
// The independent model (FORMAT.md, "The model").
// ---------------------------------------------------------------------------

/// Euclidean distance in the local frame (x, y and z).
fn dist(a: &Point, b: &Point) -> f64 {
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Flight time from `a` to `b` at speeds `v` (FORMAT.md, "The model"):
/// without vertical rates the 3-D distance over the speed; with them a
/// mission leg caps each axis (the slower one decides) and a leg to or from
/// a station (`station`) flies its level and vertical parts one after the
/// other.
fn flight_s(a: &Point, b: &Point, v: &Speeds, station: bool) -> f64 {
    let Some(r) = v.vertical else {
        return dist(a, b) / v.horizontal_mps;
    };
    let level = (a.x - b.x).hypot(a.y - b.y) / v.horizontal_mps;
    let dz = b.z - a.z;
    let up_down = if dz > 0.0 {
        dz / r.climb_mps
    } else {
        -dz / r.descent_mps
    };
    if station {
        level + up_down
    } else {
        level.max(up_down)
    }
}

/// Time from leaving P(k-1) to leaving Pk: the leg at its speeds, then the hold.
fn leg_s(u: &Uav, k: usize) -> f64 {
    let r = &u.route;
    flight_s(&r.points[k - 1], &r.points[k], &r.speeds[k], false) + r.holds[k]
}

/// Flight times Pk -> station and back, at the speeds of the leg Pk -> Pk+1.
fn station_legs_s(u: &Uav, k: usize, st: &Station) -> (f64, f64) {
    let r = &u.route;
    let v = &r.speeds[k + 1];
    (
        flight_s(&r.points[k], &st.position, v, true),
        flight_s(&st.position, &r.points[k], v, true),
    )
}

/// What one UAV's flight with its swaps does at the stations.
#[derive(Debug, Clone)]
struct UavFlight {
    /// Sum of the swaps' round trips Pk -> station -> Pk, in SoC.
    energy: f64,
    /// Lowest SoC on arrival anywhere (the initial SoC if nothing is reached).
    lowest_soc: f64,
    /// Per swap: (station index, arrival time at the station, uav index, k).
    visits: Vec<(usize, f64, usize, usize)>,
}

/// Rules 1 and 4 and the well-formedness of one UAV's swaps, flying the
/// route leg by leg.
fn check_uav(scn: &Scenario, ui: usize, swaps: &[(usize, usize)]) -> Result<UavFlight, String> {
    let u = &scn.uavs[ui];
    let p = &u.route.points;
    if p.is_empty() {
        return Err(format!("uav index {ui}: empty route"));
    }
    let n = p.len() - 1;
    for (i, &(k, s)) in swaps.iter().enumerate() {
        if k >= n {
            return Err(format!("uav index {ui}: swap after P{k}, but n = {n}"));
        }
        if s >= scn.stations.len() {
            return Err(format!("uav index {ui}: unknown station index {s}"));
        }
        if i > 0 && k <= swaps[i - 1].0 {
            return Err(format!(
                "uav index {ui}: ks not strictly increasing: {swaps:?}"
            ));
        }
    }
    let lim = scn.min_soc - EPS;
    let mut t = 0.0_f64;
    let mut soc = u.soc;
    let mut energy = 0.0;
    let mut visits = Vec::new();
    let mut lowest_soc = soc;
    let mut next = 0;
    for k in 0..=n {
        if k > 0 {
            let leg_s = leg_s(u, k);
            t += leg_s;
            soc -= leg_s / u.max_flight_time_s;
            lowest_soc = lowest_soc.min(soc);
            if soc < lim {
                return Err(format!(
                    "rule 1: uav index {ui} reaches P{k} at {t} s with SoC {soc}"
                ));
            }
        }
        if next < swaps.len() && swaps[next].0 == k {
            let si = swaps[next].1;
            next += 1;
            let st = &scn.stations[si];
            let (to_s, back_s) = station_legs_s(u, k, st);
            let to_soc = to_s / u.max_flight_time_s;
            let back_soc = back_s / u.max_flight_time_s;
            if let Some(max) = scn.max_leg_to_station_s
                && to_s > max + EPS
            {
                return Err(format!(
                    "rule 4: uav index {ui} k {k}: {to_s} s to station index {si}, max {max}"
                ));
            }
            let arrive = t + to_s;
            lowest_soc = lowest_soc.min(soc - to_soc);
            if soc - to_soc < lim {
                return Err(format!(
                    "rule 1: uav index {ui} reaches station index {si} from P{k} with SoC {}",
                    soc - to_soc
                ));
            }
            visits.push((si, arrive, ui, k));
            t = arrive + st.swap_time_s + back_s;
            soc = 1.0 - back_soc;
            lowest_soc = lowest_soc.min(soc);
            if soc < lim {
                return Err(format!(
                    "rule 1: uav index {ui} is back at P{k} from station index {si} with SoC {soc}"
                ));
            }
            energy += to_soc + back_soc;
        }
    }
    Ok(UavFlight {
        energy,
        lowest_soc,
        visits,
    })
}

/// Rules 2 and 3 over all UAVs' station visits.
fn check_stations(scn: &Scenario, flights: &[&UavFlight]) -> Result<(), String> {
    for (si, st) in scn.stations.iter().enumerate() {
        let at: Vec<(f64, usize, usize)> = flights
            .iter()
            .flat_map(|f| f.visits.iter())
            .filter(|v| v.0 == si)
            .map(|v| (v.1, v.2, v.3))
            .collect();
        if at.len() > st.batteries as usize {
            return Err(format!(
                "rule 2: station index {si} does {} swaps with {} batteries",
                at.len(),
                st.batteries
            ));
        }
        let m = scn.safety_margin_s;
        // A pad held now: no window of another UAV starts before it is free.
        for &(arrive, ui, k) in &at {
            let free = if st.held_by == Some(scn.uavs[ui].id) {
                0.0
            } else {
                st.free_at_s
            };
            if arrive - m < free - EPS {
                return Err(format!(
                    "rule 3: station index {si} busy until t={free}: the window of uav index \
                     {ui}, k {k} starts at {}",
                    arrive - m
                ));
            }
        }
        for i in 0..at.len() {
            for j in i + 1..at.len() {
                let a = [at[i].0 - m, at[i].0 + st.swap_time_s + m];
                let b = [at[j].0 - m, at[j].0 + st.swap_time_s + m];
                // Overlap unless one ends (within EPS) before the other starts.
                let apart = a[1] <= b[0] + EPS || b[1] <= a[0] + EPS;
                if !apart {
                    return Err(format!(
                        "rule 3: station index {si}: windows {a:?} (uav index {}, k {}) and \
                         {b:?} (uav index {}, k {}) overlap",
                        at[i].1, at[i].2, at[j].1, at[j].2
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Check a whole plan (per UAV index, its `(k, station index)` swaps) and
/// return its energy.
fn check_plan(scn: &Scenario, plan: &[Vec<(usize, usize)>]) -> Result<f64, String> {
    if plan.len() != scn.uavs.len() {
        return Err(format!(
            "{} swap lists for {} UAVs",
            plan.len(),
            scn.uavs.len()
        ));
    }
    let flights = plan
        .iter()
        .enumerate()
        .map(|(ui, s)| check_uav(scn, ui, s))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&UavFlight> = flights.iter().collect();
    check_stations(scn, &refs)?;
    Ok(flights.iter().map(|f| f.energy).sum())
}

// ---------------------------------------------------------------------------
// The exhaustive oracle.
// ---------------------------------------------------------------------------

/// Number of swap sets of one UAV: each k in 0..n has no swap or one of S stations.
fn uav_combinations(scn: &Scenario, ui: usize) -> u64 {
    let n = scn.uavs[ui].route.points.len().saturating_sub(1) as u32;
    (scn.stations.len() as u64 + 1).saturating_pow(n)
}

fn total_combinations(scn: &Scenario) -> u64 {
    (0..scn.uavs.len())
        .map(|ui| uav_combinations(scn, ui))
        .fold(1u64, |a, b| a.saturating_mul(b))
}

/// Every swap set of one UAV, in increasing k.
fn all_swap_sets(scn: &Scenario, ui: usize) -> Vec<Vec<(usize, usize)>> {
    let n = scn.uavs[ui].route.points.len().saturating_sub(1);
    let base = scn.stations.len() + 1;
    let count = uav_combinations(scn, ui) as usize;
    (0..count)
        .map(|mut code| {
            let mut set = Vec::new();
            for k in 0..n {
                let digit = code % base;
                code /= base;
                if digit > 0 {
                    set.push((k, digit - 1));
                }
            }
            set
        })
        .collect()
}

/// The least energy of any valid plan, with one such plan; None if no plan
/// is valid. Tries every combination of per-UAV swap sets (a combination in
/// which some UAV's own set already breaks rule 1 or 4 is invalid whatever
/// the others do, so those sets are dropped first).
fn oracle(scn: &Scenario) -> Option<(f64, Vec<Swaps>)> {
    assert!(total_combinations(scn) <= MAX_COMBINATIONS);
    let per_uav: Vec<Vec<(Swaps, UavFlight)>> = (0..scn.uavs.len())
        .map(|ui| {
            all_swap_sets(scn, ui)
                .into_iter()
                .filter_map(|s| check_uav(scn, ui, &s).ok().map(|f| (s, f)))
                .collect()
        })
        .collect();
    if per_uav.iter().any(|v| v.is_empty()) {
        return None;
    }
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut idx = vec![0usize; per_uav.len()];
    loop {
        let flights: Vec<&UavFlight> = idx.iter().zip(&per_uav).map(|(&i, v)| &v[i].1).collect();
        if check_stations(scn, &flights).is_ok() {
            let e: f64 = flights.iter().map(|f| f.energy).sum();
            if best.as_ref().is_none_or(|b| e < b.0) {
                best = Some((e, idx.clone()));
            }
        }
        // Next combination (odometer).
        let mut u = 0;
        loop {
            if u == idx.len() {
                return best.map(|(e, idx)| {
                    let plan = idx
                        .iter()
                        .zip(&per_uav)
                        .map(|(&i, v)| v[i].0.clone())
                        .collect();
                    (e, plan)
                });
            }
            idx[u] += 1;
            if idx[u] < per_uav[u].len() {
                break;
            }
            idx[u] = 0;
            u += 1;
        }
    }
}

// ---------------------------------------------------------------------------
// Scenarios.
// ---------------------------------------------------------------------------

fn uav(id: u8, speed: f64, tmax: f64, soc: f64, pts: &[[f64; 2]]) -> Uav {
    let points: Vec<Point> = pts.iter().map(|p| Point::new(p[0], p[1], 0.0)).collect();
    Uav::on_points(id, speed, tmax, soc, points)
}

fn station(id: u8, pos: [f64; 2], batteries: u32, swap_time_s: f64) -> Station {
    Station::free(id, Point::new(pos[0], pos[1], 0.0), batteries, swap_time_s)
}

fn scenario(
    min_soc: f64,
    margin: f64,
    max_leg: Option<f64>,
    uavs: Vec<Uav>,
    stations: Vec<Station>,
) -> Scenario {
    Scenario {
        name: "optimality".into(),
        origin: None,
        min_soc,
        safety_margin_s: margin,
        max_leg_to_station_s: max_leg,
        uavs,
        stations,
    }
}

/// A grid coordinate, in grid steps: 0..=20 (times 5 m or 10 m).
fn coord() -> impl Strategy<Value = u32> {
    0..=20u32
}

fn grid_point() -> impl Strategy<Value = [u32; 2]> {
    [coord(), coord()]
}

fn index() -> impl Strategy<Value = prop::sample::Index> {
    any::<prop::sample::Index>()
}

/// A battery: max flight time in tens of seconds (6..=40), or relative to
/// the route's own flight time, in tenths (so that swaps are needed often),
/// rounded to 10 s within 60..=400 s; or `Tie(k, station, j)`: exactly so
/// long that after a swap at that station from Pk the UAV reaches Pj with
/// min_soc left (k in 0..n, j in k+1..=n; `Relative(10)` if that is not
/// within 60..=400 s or the route has no leg).
#[derive(Debug, Clone)]
enum Battery {
    Tens(u32),
    Relative(u32),
    Tie(
        prop::sample::Index,
        prop::sample::Index,
        prop::sample::Index,
    ),
}

/// The SoC now: a value, or exactly enough to reach some route point
/// (`Tie(k, None)`, k in 1..=n) or some station from some Pk (`Tie(k,
/// Some(station))`, k in 0..n) with exactly min_soc left (at most 1.0).
#[derive(Debug, Clone)]
enum Soc {
    Value(f64),
    Tie(prop::sample::Index, Option<prop::sample::Index>),
}

/// For UAVs after the first: fly the first UAV's route instead, at its
/// speed, with its battery, shifted by `shift` grid steps, so that UAVs want
/// the same stations at the same times. With `lag`, start with an extra leg
/// along -x that makes it arrive everywhere later by the blocking time of
/// the station `lag.0` (swap time plus both margins) plus `lag.1` seconds,
/// so that windows touch, just miss or just overlap; its SoC is then the
/// first UAV's plus that leg's (at most 1.0).
#[derive(Debug, Clone)]
struct Follow {
    shift: [i32; 2],
    lag: Option<(prop::sample::Index, i32)>,
}

#[derive(Debug, Clone)]
struct RawUav {
    /// Grid steps.
    route: Vec<[u32; 2]>,
    speed_mps: u32,
    battery: Battery,
    soc: Soc,
    follow: Option<Follow>,
}

fn raw_uav() -> impl Strategy<Value = RawUav> {
    (
        prop::collection::vec(grid_point(), 1..=6),
        1..=5u32,
        prop_oneof![
            (6..=40u32).prop_map(Battery::Tens),
            (6..=15u32).prop_map(Battery::Relative),
            (index(), index(), index()).prop_map(|(k, s, j)| Battery::Tie(k, s, j)),
        ],
        prop_oneof![
            2 => Just(Soc::Value(1.0)),
            2 => (30..=100u32).prop_map(|v| Soc::Value(f64::from(v) / 100.0)),
            1 => (index(), prop::option::of(index())).prop_map(|(k, s)| Soc::Tie(k, s)),
        ],
        prop::option::weighted(
            0.4,
            (
                prop_oneof![Just([0, 0]), [-2..=2i32, -2..=2i32]],
                prop::option::weighted(0.6, (index(), prop_oneof![Just(0), -1..=1i32])),
            )
                .prop_map(|(shift, lag)| Follow { shift, lag }),
        ),
    )
        .prop_map(|(route, speed_mps, battery, soc, follow)| RawUav {
            route,
            speed_mps,
            battery,
            soc,
            follow,
        })
}

/// Where a station is: anywhere on the grid, or within two grid steps of
/// some UAV's route point (so that swaps are cheap and UAVs compete).
#[derive(Debug, Clone)]
enum StationPos {
    Free([u32; 2]),
    Near(prop::sample::Index, prop::sample::Index, [i32; 2]),
}

#[derive(Debug, Clone)]
struct RawStation {
    pos: StationPos,
    batteries: u32,
    /// Multiples of 5 s.
    swap: u32,
}

fn raw_station() -> impl Strategy<Value = RawStation> {
    (
        prop_oneof![
            grid_point().prop_map(StationPos::Free),
            (index(), index(), [-2..=2i32, -2..=2i32])
                .prop_map(|(u, p, d)| StationPos::Near(u, p, d)),
        ],
        0..=3u32,
        0..=12u32,
    )
        .prop_map(|(pos, batteries, swap)| RawStation {
            pos,
            batteries,
            swap,
        })
}

/// max_leg_to_station_s: tens of seconds, or exactly the flight time from
/// some UAV's Pk to some station.
#[derive(Debug, Clone)]
enum MaxLeg {
    Tens(u32),
    Tie(
        prop::sample::Index,
        prop::sample::Index,
        prop::sample::Index,
    ),
}

#[derive(Debug, Clone)]
struct Raw {
    uavs: Vec<RawUav>,
    stations: Vec<RawStation>,
    /// Metres per grid step.
    step: f64,
    /// Hundredths.
    min_soc: u32,
    /// Multiples of 5 s.
    margin: u32,
    max_leg: Option<MaxLeg>,
    /// A "crowded" scenario, with the lag of every follower: see [`build`].
    crowd: Option<(prop::sample::Index, i32)>,
}

fn raw() -> impl Strategy<Value = Raw> {
    (
        prop::collection::vec(raw_uav(), 1..=3),
        prop::collection::vec(raw_station(), 1..=3),
        prop_oneof![Just(5.0), Just(10.0)],
        10..30u32,
        0..=12u32,
        prop::option::weighted(
            0.3,
            prop_oneof![
                (1..=30u32).prop_map(MaxLeg::Tens),
                (index(), index(), index()).prop_map(|(u, k, s)| MaxLeg::Tie(u, k, s)),
            ],
        ),
        prop::option::weighted(0.35, (index(), prop_oneof![Just(0), -1..=1i32])),
    )
        .prop_map(
            |(uavs, stations, step, min_soc, margin, max_leg, crowd)| Raw {
                uavs,
                stations,
                step,
                min_soc,
                margin,
                max_leg,
                crowd,
            },
        )
}

/// SoC used from P0 to each route point, leg by leg.
fn cumulative_soc(u: &Uav) -> Vec<f64> {
    let p = &u.route.points;
    let mut c = vec![0.0];
    for k in 1..p.len() {
        c.push(c[k - 1] + dist(&p[k - 1], &p[k]) / u.speed_mps / u.max_flight_time_s);
    }
    c
}

/// Turn the raw parameters into a scenario.
///
/// A crowded scenario has at least two UAVs, all but the first following it
/// with the crowd's lag, a first UAV that needs swaps, stations near its
/// route with at least two batteries, and short swaps and margins: UAVs
/// then compete for stations and their windows touch.
///
/// Routes are cut from the end until the oracle has at most
/// [`MAX_COMBINATIONS`] combinations.
fn build(mut raw: Raw) -> Scenario {
    if let Some(lag) = &raw.crowd {
        if raw.uavs.len() == 1 {
            raw.uavs.push(raw.uavs[0].clone());
        }
        raw.uavs[0].battery = match &raw.uavs[0].battery {
            Battery::Relative(r) => Battery::Relative((*r).clamp(6, 10)),
            Battery::Tens(_) => Battery::Relative(8),
            tie @ Battery::Tie(..) => tie.clone(),
        };
        for u in &mut raw.uavs[1..] {
            let shift = u.follow.as_ref().map_or([0, 0], |f| f.shift);
            u.follow = Some(Follow {
                shift,
                lag: Some(*lag),
            });
        }
        // Short blocking times: short lead-ins.
        raw.margin %= 3;
        for st in &mut raw.stations {
            st.batteries = st.batteries.max(2);
            st.swap %= 7;
        }
    }
    let step = raw.step;
    let at = |p: &[u32; 2]| [f64::from(p[0]) * step, f64::from(p[1]) * step];
    let min_soc = f64::from(raw.min_soc) / 100.0;
    let margin_s = f64::from(raw.margin) * 5.0;
    let swap_s = |st: &RawStation| f64::from(st.swap) * 5.0;

    // Routes (metres), speeds and, for followers, the lead-in's flight time.
    let first = &raw.uavs[0];
    let flights: Vec<(Vec<[f64; 2]>, f64, Option<f64>)> = raw
        .uavs
        .iter()
        .enumerate()
        .map(|(i, u)| match &u.follow {
            Some(f) if i > 0 => {
                let speed = f64::from(first.speed_mps);
                let d = [f64::from(f.shift[0]) * step, f64::from(f.shift[1]) * step];
                let mut pts: Vec<[f64; 2]> = first
                    .route
                    .iter()
                    .map(|p| {
                        let q = at(p);
                        [q[0] + d[0], q[1] + d[1]]
                    })
                    .collect();
                let mut lead_s = 0.0;
                if let Some((si, delta)) = &f.lag {
                    let lag_s = swap_s(si.get(&raw.stations)) + 2.0 * margin_s + f64::from(*delta);
                    if lag_s > 0.0 {
                        pts.insert(0, [pts[0][0] - lag_s * speed, pts[0][1]]);
                        lead_s = lag_s;
                    }
                }
                (pts, speed, Some(lead_s))
            }
            _ => (
                u.route.iter().map(at).collect(),
                f64::from(u.speed_mps),
                None,
            ),
        })
        .collect();
    let stations: Vec<Station> = raw
        .stations
        .iter()
        .enumerate()
        .map(|(i, st)| {
            let xy = match &st.pos {
                StationPos::Free(p) => at(p),
                StationPos::Near(u, p, d) => {
                    let pts = if raw.crowd.is_some() {
                        &flights[0].0
                    } else {
                        &u.get(&flights).0
                    };
                    let q = p.get(pts);
                    [q[0] + f64::from(d[0]) * step, q[1] + f64::from(d[1]) * step]
                }
            };
            station(201 + i as u8, xy, st.batteries, swap_s(st))
        })
        .collect();

    let own_tmax = |battery: &Battery, pts: &[[f64; 2]], speed: f64| {
        let len = |a: usize, b: usize| -> f64 {
            pts[a..=b]
                .windows(2)
                .map(|w| (w[0][0] - w[1][0]).hypot(w[0][1] - w[1][1]))
                .sum()
        };
        let n = pts.len() - 1;
        let relative = |r: u32| {
            (len(0, n) / speed * f64::from(r) / 100.0)
                .round()
                .clamp(6.0, 40.0)
                * 10.0
        };
        match battery {
            Battery::Tens(t) => f64::from(*t) * 10.0,
            Battery::Relative(r) => relative(*r),
            Battery::Tie(_, _, _) if n == 0 => relative(10),
            Battery::Tie(k, s, j) => {
                let k = k.index(n);
                let j = k + 1 + j.index(n - k);
                let p = Point::new(pts[k][0], pts[k][1], 0.0);
                let to_s = dist(&p, &s.get(&stations).position) / speed;
                let t = (to_s + len(k, j) / speed) / (1.0 - min_soc);
                if (60.0..=400.0).contains(&t) {
                    t
                } else {
                    relative(10)
                }
            }
        }
    };
    let tmax0 = own_tmax(&first.battery, &flights[0].0, flights[0].1);
    let mut uavs: Vec<Uav> = raw
        .uavs
        .iter()
        .zip(&flights)
        .enumerate()
        .map(|(i, (u, (pts, speed, lead)))| {
            let tmax = if lead.is_some() {
                tmax0
            } else {
                own_tmax(&u.battery, pts, *speed)
            };
            uav(1 + i as u8, *speed, tmax, 1.0, pts)
        })
        .collect();

    // SoC, now that routes, batteries and stations are known.
    for i in 0..uavs.len() {
        let u = &uavs[i];
        let c = cumulative_soc(u);
        let n = c.len() - 1;
        let soc = match (&raw.uavs[i].soc, &flights[i].2) {
            (_, Some(lead_s)) => uavs[0].soc + lead_s / tmax0,
            (Soc::Value(v), None) => *v,
            (Soc::Tie(_, _), None) if n == 0 => 1.0,
            (Soc::Tie(k, None), None) => min_soc + c[1 + k.index(n)],
            (Soc::Tie(k, Some(s)), None) => {
                let k = k.index(n);
                let st = s.get(&stations);
                min_soc
                    + c[k]
                    + dist(&u.route.points[k], &st.position) / u.speed_mps / u.max_flight_time_s
            }
        };
        uavs[i].soc = soc.min(1.0);
    }

    let max_leg = raw.max_leg.as_ref().map(|m| match m {
        MaxLeg::Tens(t) => f64::from(*t) * 10.0,
        MaxLeg::Tie(u, k, s) => {
            let u = u.get(&uavs);
            let k = k.get(&u.route.points);
            dist(k, &s.get(&stations).position) / u.speed_mps
        }
    });

    let mut scn = scenario(min_soc, margin_s, max_leg, uavs, stations);
    trim(&mut scn);
    scn
}

/// Cut routes from the end until the oracle has at most
/// [`MAX_COMBINATIONS`] combinations.
fn trim(scn: &mut Scenario) {
    while total_combinations(scn) > MAX_COMBINATIONS {
        let longest = (0..scn.uavs.len())
            .max_by_key(|&ui| (scn.uavs[ui].route.points.len(), ui))
            .unwrap();
        let r = &mut scn.uavs[longest].route;
        r.points.pop();
        r.seqs.pop();
        r.speeds.pop();
        r.holds.pop();
    }
}

/// What PX4 adds to a flat route: vertical rates (m/s), altitudes (tens of
/// metres) and holds (multiples of 5 s) per route point, per-leg speeds (a
/// DO_CHANGE_SPEED), and the three points of a RETURN_TO_LAUNCH to P0 (a
/// climb to 30 m, the return at that altitude, the landing). Lists are
/// used cyclically over the route points.
#[derive(Debug, Clone)]
struct Px4 {
    rates: Option<(u32, u32)>,
    alts: Vec<u32>,
    holds: Vec<u32>,
    speeds: Vec<Option<u32>>,
    rtl: bool,
}

fn px4() -> impl Strategy<Value = Px4> {
    (
        prop::option::weighted(0.7, (1..=3u32, 1..=2u32)),
        prop::collection::vec(0..=3u32, 1..=4),
        prop::collection::vec(prop_oneof![3 => Just(0u32), 1 => 1..=2u32], 1..=4),
        prop::collection::vec(
            prop_oneof![3 => Just(None), 1 => (1..=6u32).prop_map(Some)],
            1..=4,
        ),
        any::<bool>(),
    )
        .prop_map(|(rates, alts, holds, speeds, rtl)| Px4 {
            rates,
            alts,
            holds,
            speeds,
            rtl,
        })
}

/// Give a built scenario PX4's flight: every UAV's route gets the
/// altitudes, holds, speeds and RTL of `x`, and its battery grows with the
/// time these add, so that swaps stay needed but possible.
fn fly_as_px4(scn: &mut Scenario, x: &Px4) {
    for u in &mut scn.uavs {
        let flat_s: f64 = (1..u.route.points.len()).map(|k| leg_s(u, k)).sum();
        u.vertical = x.rates.map(|(c, d)| VerticalRates {
            climb_mps: f64::from(c),
            descent_mps: f64::from(d),
        });
        let own = Speeds {
            horizontal_mps: u.speed_mps,
            vertical: u.vertical,
        };
        let cyc = |v: &[u32], k: usize| f64::from(v[k % v.len()]);
        let r = &mut u.route;
        r.speeds[0] = own;
        for k in 1..r.points.len() {
            r.points[k].z = 10.0 * cyc(&x.alts, k);
            r.holds[k] = 5.0 * cyc(&x.holds, k);
            r.speeds[k] = match x.speeds[k % x.speeds.len()] {
                Some(v) => Speeds {
                    horizontal_mps: f64::from(v),
                    ..own
                },
                None => own,
            };
        }
        if x.rtl {
            let (home, last) = (r.points[0], *r.points.last().unwrap());
            let v = *r.speeds.last().unwrap();
            let z = last.z.max(home.z + 30.0);
            for q in [
                Point::new(last.x, last.y, z),
                Point::new(home.x, home.y, z),
                home,
            ] {
                if (q - r.points.last().unwrap()).norm() > 0.0 {
                    r.points.push(q);
                    r.seqs.push(None);
                    r.speeds.push(v);
                    r.holds.push(0.0);
                }
            }
        }
        let px4_s: f64 = (1..u.route.points.len()).map(|k| leg_s(u, k)).sum();
        if flat_s > 0.0 {
            u.max_flight_time_s = (u.max_flight_time_s * px4_s / flat_s).round().max(1.0);
        }
    }
    trim(scn);
}

/// When a station's pad is free (a live hold, `Station::free_at_s`):
/// now, after some multiple of 5 s, exactly when the window of some UAV's
/// swap from some Pk (without earlier delays) starts, give or take a
/// second (`Tie(uav, k, delta)`), or never.
#[derive(Debug, Clone)]
enum Pad {
    Free,
    Until(u32),
    Tie(prop::sample::Index, prop::sample::Index, i32),
    Forever,
}

/// A station's pad hold, and the UAV holding it (never blocked by it).
#[derive(Debug, Clone)]
struct RawPad {
    pad: Pad,
    holder: Option<prop::sample::Index>,
}

fn raw_pad() -> impl Strategy<Value = RawPad> {
    (
        prop_oneof![
            6 => Just(Pad::Free),
            2 => (1..=30u32).prop_map(Pad::Until),
            6 => (index(), index(), prop_oneof![Just(0), -1..=1i32])
                .prop_map(|(u, k, d)| Pad::Tie(u, k, d)),
            1 => Just(Pad::Forever),
        ],
        prop::option::weighted(0.3, index()),
    )
        .prop_map(|(pad, holder)| RawPad { pad, holder })
}

/// Give the stations of a finished scenario their pad holds (after
/// [`fly_as_px4`], so that planted ties meet the final flight times).
fn hold_pads(scn: &mut Scenario, pads: &[RawPad]) {
    for (si, p) in pads.iter().enumerate().take(scn.stations.len()) {
        let free_at = match &p.pad {
            Pad::Free => 0.0,
            Pad::Until(t) => 5.0 * f64::from(*t),
            Pad::Forever => f64::INFINITY,
            Pad::Tie(u, k, delta) => {
                let u = u.get(&scn.uavs);
                let n = u.route.points.len() - 1;
                if n == 0 {
                    0.0
                } else {
                    let k = k.index(n);
                    let t: f64 = (1..=k).map(|j| leg_s(u, j)).sum();
                    let (to_s, _) = station_legs_s(u, k, &scn.stations[si]);
                    (t + to_s - scn.safety_margin_s + f64::from(*delta)).max(0.0)
                }
            }
        };
        let holder = p.holder.as_ref().map(|i| i.get(&scn.uavs).id);
        let st = &mut scn.stations[si];
        st.free_at_s = free_at;
        st.held_by = holder;
    }
}

/// A tiny random scenario in the local frame: 1..=3 UAVs with 1..=6 route
/// points, 1..=3 stations, on a grid of 5 m or 10 m steps in 0..=100 m or
/// 0..=200 m (z = 0), with exact ties in SoC, leg limits and windows
/// planted often (see [`Soc`], [`MaxLeg`], [`Follow`], [`build`]), and in
/// some, pads held now (see [`Pad`]).
fn tiny_scenario() -> impl Strategy<Value = Scenario> {
    (
        raw(),
        prop::option::weighted(0.5, px4()),
        prop::option::weighted(0.5, prop::collection::vec(raw_pad(), 3)),
    )
        .prop_map(|(raw, px4, pads)| {
            let mut scn = build(raw);
            if let Some(x) = px4 {
                fly_as_px4(&mut scn, &x);
            }
            if let Some(pads) = pads {
                hold_pads(&mut scn, &pads);
            }
            scn
        })
}

fn config() -> ProptestConfig {
    let default = ProptestConfig::default();
    ProptestConfig {
        // At least 300; PROPTEST_CASES may ask for more.
        cases: default.cases.max(300),
        failure_persistence: None,
        ..default
    }
}

fn solve(scn: &Scenario) -> Solution {
    Planner::new(Limits::default()).solve(scn)
}

/// A compact, exact description of a scenario for failure messages.
fn describe(scn: &Scenario) -> String {
    let mut s = format!(
        "min_soc {:?}, margin {:?}, max_leg {:?}\n",
        scn.min_soc, scn.safety_margin_s, scn.max_leg_to_station_s
    );
    for u in &scn.uavs {
        let pts: Vec<(f64, f64, f64)> = u.route.points.iter().map(|p| (p.x, p.y, p.z)).collect();
        let speeds: Vec<f64> = u.route.speeds.iter().map(|v| v.horizontal_mps).collect();
        s.push_str(&format!(
            "  uav {}: speed {:?} vertical {:?} tmax {:?} soc {:?} route {:?} holds {:?} speeds {:?}\n",
            u.id, u.speed_mps, u.vertical, u.max_flight_time_s, u.soc, pts, u.route.holds, speeds
        ));
    }
    for st in &scn.stations {
        s.push_str(&format!(
            "  station {}: at ({:?}, {:?}, {:?}) batteries {} swap {:?} free_at {:?} held_by {:?}\n",
            st.id,
            st.position.x,
            st.position.y,
            st.position.z,
            st.batteries,
            st.swap_time_s,
            st.free_at_s,
            st.held_by
        ));
    }
    s
}

fn all_empty(sol: &Solution) -> bool {
    sol.swaps.iter().all(|s| s.is_empty())
}

// ---------------------------------------------------------------------------
// Properties.
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(config())]

    /// With the default limits the planner is exact: infeasible exactly when
    /// the oracle finds no plan, otherwise optimal with the oracle's energy.
    #[test]
    fn default_limits_match_exhaustive_oracle(scn in tiny_scenario()) {
        let best = oracle(&scn);
        let sol = solve(&scn);
        let ctx = format!("{}oracle {best:?}\nsolution {sol:?}", describe(&scn));
        prop_assert_eq!(sol.swaps.len(), scn.uavs.len(), "{}", ctx);
        match best {
            None => {
                prop_assert_eq!(sol.status, PlanStatus::Infeasible, "{}", ctx);
                prop_assert!(sol.reason.is_some(), "{}", ctx);
                prop_assert!(all_empty(&sol), "{}", ctx);
            }
            Some((e, _)) => {
                prop_assert_eq!(sol.status, PlanStatus::Optimal, "{}", ctx);
                prop_assert!(sol.reason.is_none(), "{}", ctx);
                let mine = check_plan(&scn, &sol.swaps);
                prop_assert!(mine.is_ok(), "invalid plan: {:?}\n{}", mine, ctx);
                let mine = mine.unwrap();
                prop_assert!((mine - e).abs() <= EPS, "energy {} != oracle {}\n{}", mine, e, ctx);
                prop_assert!((sol.energy - e).abs() <= EPS, "{}", ctx);
                prop_assert!((sol.bound - e).abs() <= EPS, "{}", ctx);
            }
        }
    }

    /// With a tiny budget the planner may give up, but never lies: every
    /// status it reports is consistent with the oracle.
    #[test]
    fn small_budgets_stay_sound(
        scn in tiny_scenario(),
        max_nodes in prop_oneof![1..=4usize, 1..50usize],
        dive_steps in 0..20usize,
    ) {
        let limits = Limits { max_nodes, dive_steps, ..Limits::default() };
        let best = oracle(&scn).map(|b| b.0);
        let sol = Planner::new(limits).solve(&scn);
        let ctx = format!(
            "{}max_nodes {max_nodes} dive_steps {dive_steps}\noracle {best:?}\nsolution {sol:?}",
            describe(&scn)
        );
        prop_assert_eq!(sol.swaps.len(), scn.uavs.len(), "{}", ctx);
        match sol.status {
            PlanStatus::Optimal | PlanStatus::Feasible => {
                prop_assert!(sol.reason.is_none(), "{}", ctx);
                let mine = check_plan(&scn, &sol.swaps);
                prop_assert!(mine.is_ok(), "invalid plan: {:?}\n{}", mine, ctx);
                let mine = mine.unwrap();
                prop_assert!((mine - sol.energy).abs() <= EPS, "{}", ctx);
                prop_assert!(best.is_some(), "{}", ctx);
                let e = best.unwrap();
                if sol.status == PlanStatus::Optimal {
                    prop_assert!((mine - e).abs() <= EPS, "{}", ctx);
                    prop_assert!((sol.bound - e).abs() <= EPS, "{}", ctx);
                } else {
                    prop_assert!(mine >= e - EPS, "{}", ctx);
                    prop_assert!(sol.bound <= e + EPS, "{}", ctx);
                    prop_assert!(sol.bound <= sol.energy, "{}", ctx);
                }
            }
            PlanStatus::Unsolved => {
                prop_assert!(all_empty(&sol), "{}", ctx);
                let reason = sol.reason.as_deref().unwrap_or("");
                prop_assert!(!reason.is_empty(), "{}", ctx);
                // The planner reports a plan that breaks its own model as
                // unsolved; that is a bug, not a budget.
                prop_assert!(!reason.contains("internal error"), "{}", ctx);
                if let Some(e) = best {
                    prop_assert!(sol.bound <= e + EPS, "{}", ctx);
                }
            }
            PlanStatus::Infeasible => {
                prop_assert!(best.is_none(), "{}", ctx);
                prop_assert!(sol.reason.is_some(), "{}", ctx);
                prop_assert!(all_empty(&sol), "{}", ctx);
            }
        }
    }

    /// The same scenario gives the same plan: from fresh planners, and from
    /// one planner whose buffers were used for another scenario in between.
    #[test]
    fn solving_is_deterministic(a in tiny_scenario(), b in tiny_scenario()) {
        let first = solve(&a);
        let second = solve(&a);
        let ctx = format!("{}first {first:?}\nsecond {second:?}", describe(&a));
        prop_assert_eq!(first.status, second.status, "{}", ctx);
        prop_assert_eq!(&first.swaps, &second.swaps, "{}", ctx);
        prop_assert_eq!(first.energy.to_bits(), second.energy.to_bits(), "{}", ctx);
        let mut reused = Planner::new(Limits::default());
        let _ = reused.solve(&b);
        let third = reused.solve(&a);
        prop_assert_eq!(first.status, third.status, "{}", ctx);
        prop_assert_eq!(&first.swaps, &third.swaps, "{}", ctx);
        prop_assert_eq!(first.energy.to_bits(), third.energy.to_bits(), "{}", ctx);
    }
}

// ---------------------------------------------------------------------------
// Hand-made scenarios with known answers.
//
// Unless said otherwise: speed 1 m/s and a 100 s battery, so 1 m of flight
// uses 0.01 SoC; min_soc 0.2.
// ---------------------------------------------------------------------------

/// Station A at (50, 5) and B at (50, 20), next to the P1s at x = 50.
fn two_stations(a_batteries: u32, b_batteries: u32) -> Vec<Station> {
    vec![
        station(201, [50.0, 5.0], a_batteries, 30.0),
        station(202, [50.0, 20.0], b_batteries, 30.0),
    ]
}

/// (0,0) -> (50,0) -> (100,0): 100 m = 1.0 SoC, more than the 0.8 available.
fn eastbound(id: u8) -> Uav {
    uav(
        id,
        1.0,
        100.0,
        1.0,
        &[[0.0, 0.0], [50.0, 0.0], [100.0, 0.0]],
    )
}

/// Assert the oracle, the independent checker and the planner all agree
/// with the expected optimum.
fn expect_optimal(scn: &Scenario, swaps: Vec<Vec<(usize, usize)>>, energy: f64) {
    let sol = solve(scn);
    assert_eq!(sol.status, PlanStatus::Optimal, "{sol:?}");
    assert_eq!(sol.swaps, swaps, "{sol:?}");
    assert!((sol.energy - energy).abs() <= EPS, "{sol:?}");
    assert!((sol.bound - energy).abs() <= EPS, "{sol:?}");
    let mine = check_plan(scn, &sol.swaps).unwrap();
    assert!((mine - energy).abs() <= EPS, "{mine}");
    let (best, plan) = oracle(scn).expect("the oracle finds a plan");
    assert!((best - energy).abs() <= EPS, "oracle {best} {plan:?}");
}

#[test]
fn no_swap_needed() {
    // 100 m on a 100 s battery at 1 m/s with SoC 1.0 would use 1.0; make it
    // a 200 s battery: 0.5 used, 0.5 left >= 0.2.
    let scn = scenario(
        0.2,
        10.0,
        None,
        vec![uav(
            1,
            1.0,
            200.0,
            1.0,
            &[[0.0, 0.0], [50.0, 0.0], [100.0, 0.0]],
        )],
        two_stations(1, 1),
    );
    expect_optimal(&scn, vec![vec![]], 0.0);
    let sol = solve(&scn);
    assert_eq!(sol.energy, 0.0);
}

#[test]
fn contention_pushes_one_uav_to_the_worse_station() {
    // UAV 1: (0,0) -> (50,0) -> (100,0); UAV 2: (100,10) -> (50,10) -> (0,10).
    // Each has 0.8 SoC to spend on a 1.0 SoC route, so each must swap, and
    // only at P1 (from P0 every station is > 50 m away: back at P0 with
    // < 0.5 SoC, the 100 m left cannot be flown). Both reach P1 at 50 s.
    //   UAV 1 to A: 5 m  -> 0.1 SoC round trip, at A at 55 s
    //   UAV 1 to B: 20 m -> 0.4
    //   UAV 2 to A: 5 m  -> 0.1, at A at 55 s
    //   UAV 2 to B: 10 m -> 0.2
    // Both at A: windows [55, 85] twice (margin 0), overlap although A has
    // two batteries. So min(0.1 + 0.2, 0.4 + 0.1) = 0.3: UAV 1 at A, UAV 2 at B.
    let scn = scenario(
        0.2,
        0.0,
        None,
        vec![
            eastbound(1),
            uav(
                2,
                1.0,
                100.0,
                1.0,
                &[[100.0, 10.0], [50.0, 10.0], [0.0, 10.0]],
            ),
        ],
        two_stations(2, 1),
    );
    expect_optimal(&scn, vec![vec![(1, 0)], vec![(1, 1)]], 0.3);
}

/// UAV 2: (50,90) -> (50,10) -> (0,10) on a 200 s battery with SoC 0.7:
/// P1 at 80 s with 0.3 SoC, P2 would leave 0.05, so it swaps at P1:
/// A (5 m, 0.05 round trip) arriving at 85 s, or B (10 m, 0.1).
/// From P0 (A 85 m, B 70 m away) it could not fly the 130 m back and on.
fn late_uav2() -> Uav {
    uav(
        2,
        1.0,
        200.0,
        0.7,
        &[[50.0, 90.0], [50.0, 10.0], [0.0, 10.0]],
    )
}

#[test]
fn touching_windows_share_a_station() {
    // UAV 1 at A at 55 s: window [55, 85]; UAV 2 at A at 85 s: [85, 115].
    // They touch, which is allowed: both at A, 0.1 + 0.05 = 0.15.
    let scn = scenario(
        0.2,
        0.0,
        None,
        vec![eastbound(1), late_uav2()],
        two_stations(2, 2),
    );
    expect_optimal(&scn, vec![vec![(1, 0)], vec![(1, 0)]], 0.15);
}

#[test]
fn safety_margin_separates_touching_windows() {
    // As above with a 1 s margin: [54, 86] and [84, 116] overlap, so either
    // UAV 1 at B (0.4 + 0.05) or UAV 2 at B (0.1 + 0.1 = 0.2): 0.2.
    let scn = scenario(
        0.2,
        1.0,
        None,
        vec![eastbound(1), late_uav2()],
        two_stations(2, 2),
    );
    expect_optimal(&scn, vec![vec![(1, 0)], vec![(1, 1)]], 0.2);
}

#[test]
fn empty_station_forces_the_other() {
    // A (5 m from P1, 0.1) has no charged battery; B is 20 m from P1:
    // at B with 0.5 - 0.2 = 0.3, back at P1 with 0.8, at P2 with 0.3. 0.4.
    let scn = scenario(0.2, 10.0, None, vec![eastbound(1)], two_stations(0, 1));
    expect_optimal(&scn, vec![vec![(1, 1)]], 0.4);
}

#[test]
fn battery_count_limits_a_station() {
    // UAV 1 and the late UAV 2 (windows at A [55, 85] and [85, 115] would be
    // fine), but A has one battery.
    let scn = scenario(
        0.2,
        0.0,
        None,
        vec![eastbound(1), late_uav2()],
        two_stations(1, 2),
    );
    // UAV 1 at A + UAV 2 at B = 0.1 + 0.1; UAV 1 at B + UAV 2 at A = 0.45.
    expect_optimal(&scn, vec![vec![(1, 0)], vec![(1, 1)]], 0.2);
}

#[test]
fn a_pad_held_now_sends_the_uav_elsewhere() {
    // UAV 1 would be at A at 55 s (window [45, 95] with a 10 s margin), but
    // A's pad is free only at 50 s: B (0.4) it is.
    let mut stations = two_stations(1, 1);
    stations[0].free_at_s = 50.0;
    let scn = scenario(0.2, 10.0, None, vec![eastbound(1)], stations);
    assert!(
        check_plan(&scn, &[vec![(1, 0)]])
            .unwrap_err()
            .contains("busy")
    );
    expect_optimal(&scn, vec![vec![(1, 1)]], 0.4);
    // Free exactly when the window starts: A again.
    let mut at_45 = scn.clone();
    at_45.stations[0].free_at_s = 45.0;
    expect_optimal(&at_45, vec![vec![(1, 0)]], 0.1);
    // The UAV holding A's pad is not blocked by its own hold.
    let mut own = scn.clone();
    own.stations[0].held_by = Some(1);
    expect_optimal(&own, vec![vec![(1, 0)]], 0.1);
}

#[test]
fn only_a_busy_pad_left_is_infeasible_with_the_reason() {
    for free_at in [50.0, f64::INFINITY] {
        let scn = scenario(
            0.2,
            10.0,
            None,
            vec![eastbound(4)],
            vec![station(201, [50.0, 5.0], 1, 30.0)],
        );
        let scn = Scenario {
            stations: vec![Station {
                free_at_s: free_at,
                ..scn.stations[0].clone()
            }],
            ..scn
        };
        assert!(oracle(&scn).is_none());
        let sol = solve(&scn);
        assert_eq!(sol.status, PlanStatus::Infeasible, "{sol:?}");
        let reason = sol.reason.expect("a reason");
        let expected = if free_at.is_finite() {
            "station 201 busy until t=50.0"
        } else {
            "station 201 busy until further notice"
        };
        assert!(reason.contains(expected), "{reason}");
    }
}

#[test]
fn unreachable_station_is_infeasible() {
    // The only station is 500 m away from every route point: 5.0 SoC.
    let scn = scenario(
        0.2,
        10.0,
        None,
        vec![eastbound(7)],
        vec![station(201, [50.0, 500.0], 5, 30.0)],
    );
    assert!(oracle(&scn).is_none());
    let sol = solve(&scn);
    assert_eq!(sol.status, PlanStatus::Infeasible, "{sol:?}");
    assert!(all_empty(&sol));
    let reason = sol.reason.expect("a reason");
    assert!(reason.contains("uav 7"), "{reason}");
}

#[test]
fn station_beyond_max_leg_is_infeasible() {
    // The station would do (5 m from P1), but max_leg_to_station_s = 4 s.
    let scn = scenario(
        0.2,
        10.0,
        Some(4.0),
        vec![eastbound(9)],
        vec![station(201, [50.0, 5.0], 5, 30.0)],
    );
    assert!(oracle(&scn).is_none());
    let sol = solve(&scn);
    assert_eq!(sol.status, PlanStatus::Infeasible, "{sol:?}");
    let reason = sol.reason.expect("a reason");
    assert!(reason.contains("uav 9"), "{reason}");
    // At exactly 5 s the leg is allowed again.
    let scn = Scenario {
        max_leg_to_station_s: Some(5.0),
        ..scn
    };
    expect_optimal(&scn, vec![vec![(1, 0)]], 0.1);
}

#[test]
fn contention_for_the_only_station_is_infeasible() {
    // The contention test with only A: both need it at 55 s.
    let scn = scenario(
        0.2,
        0.0,
        None,
        vec![
            eastbound(1),
            uav(
                2,
                1.0,
                100.0,
                1.0,
                &[[100.0, 10.0], [50.0, 10.0], [0.0, 10.0]],
            ),
        ],
        vec![station(201, [50.0, 5.0], 2, 30.0)],
    );
    assert!(oracle(&scn).is_none());
    let sol = solve(&scn);
    assert_eq!(sol.status, PlanStatus::Infeasible, "{sol:?}");
    assert!(sol.reason.is_some());
}

#[test]
fn independent_checker_catches_each_rule() {
    let scn = scenario(
        0.2,
        0.0,
        Some(15.0),
        vec![eastbound(1), late_uav2()],
        two_stations(1, 2),
    );
    // Rule 1: no swap, UAV 1 ends with 0.0.
    assert!(
        check_plan(&scn, &[vec![], vec![(1, 1)]])
            .unwrap_err()
            .contains("rule 1")
    );
    // Rule 2: A has one battery.
    assert!(
        check_plan(&scn, &[vec![(1, 0)], vec![(1, 0)]])
            .unwrap_err()
            .contains("rule 2")
    );
    // Rule 4: B is 20 s from UAV 1's P1.
    assert!(
        check_plan(&scn, &[vec![(1, 1)], vec![(1, 1)]])
            .unwrap_err()
            .contains("rule 4")
    );
    // k must be < n and increase.
    assert!(check_plan(&scn, &[vec![(2, 0)], vec![(1, 1)]]).is_err());
    assert!(check_plan(&scn, &[vec![(1, 0), (1, 1)], vec![(1, 1)]]).is_err());
    // Rule 3: the contention scenario with both at A.
    let scn = scenario(
        0.2,
        0.0,
        None,
        vec![
            eastbound(1),
            uav(
                2,
                1.0,
                100.0,
                1.0,
                &[[100.0, 10.0], [50.0, 10.0], [0.0, 10.0]],
            ),
        ],
        two_stations(2, 1),
    );
    assert!(
        check_plan(&scn, &[vec![(1, 0)], vec![(1, 0)]])
            .unwrap_err()
            .contains("rule 3")
    );
    assert!((check_plan(&scn, &[vec![(1, 0)], vec![(1, 1)]]).unwrap() - 0.3).abs() <= EPS);
}

/// Does a valid plan have two windows of one station that touch (end of one
/// = start of the other, within EPS)?
fn has_touching_windows(scn: &Scenario, plan: &[Vec<(usize, usize)>]) -> bool {
    let visits: Vec<(usize, f64)> = plan
        .iter()
        .enumerate()
        .flat_map(|(ui, s)| check_uav(scn, ui, s).unwrap().visits)
        .map(|v| (v.0, v.1))
        .collect();
    let m = scn.safety_margin_s;
    visits.iter().enumerate().any(|(i, &(s, a))| {
        let end = a + scn.stations[s].swap_time_s + m;
        visits
            .iter()
            .enumerate()
            .any(|(j, &(t, b))| i != j && t == s && ((b - m) - end).abs() <= EPS)
    })
}

/// The random scenarios are worth checking: a fair share needs swaps, needs
/// swaps of several UAVs, is infeasible only jointly (every UAV could finish
/// alone), makes some UAV take a worse swap than it would alone, or has an
/// optimum that only the tolerances allow (touching windows, a UAV arriving
/// somewhere with exactly min_soc).
#[test]
fn generator_covers_interesting_cases() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let strategy = tiny_scenario();
    let samples = 2000;
    let (mut swaps, mut several, mut joint_infeasible, mut contended) = (0, 0, 0, 0);
    let (mut touching, mut soc_tie) = (0, 0);
    // Optima with swaps whose UAVs climb and descend at their own rates,
    // hold, change speed mid-route.
    let (mut vertical, mut holds, mut speed_changes) = (0, 0, 0);
    // Scenarios whose optimum (or feasibility) a pad held now changes.
    let mut busy = 0;
    for _ in 0..samples {
        let scn = strategy.new_tree(&mut runner).unwrap().current();
        let mut freed = scn.clone();
        freed.stations.iter_mut().for_each(|st| st.free_at_s = 0.0);
        let with_free_pads = oracle(&freed).map(|b| b.0);
        // Each UAV's least energy with every station to itself.
        let alone: Vec<Option<f64>> = (0..scn.uavs.len())
            .map(|ui| {
                all_swap_sets(&scn, ui)
                    .iter()
                    .filter_map(|s| check_uav(&scn, ui, s).ok())
                    .map(|f| f.energy)
                    .reduce(f64::min)
            })
            .collect();
        let best = oracle(&scn);
        busy += usize::from(match (&best, with_free_pads) {
            (None, None) => false,
            (Some((e, _)), Some(f)) => *e > f + EPS,
            _ => true,
        });
        match best {
            None => joint_infeasible += usize::from(alone.iter().all(Option::is_some)),
            Some((e, plan)) => {
                swaps += usize::from(e > 0.0);
                let with_swaps = || scn.uavs.iter().zip(&plan).filter(|(_, p)| !p.is_empty());
                vertical += usize::from(with_swaps().any(|(u, _)| u.vertical.is_some()));
                holds +=
                    usize::from(with_swaps().any(|(u, _)| u.route.holds.iter().any(|&h| h > 0.0)));
                speed_changes += usize::from(with_swaps().any(|(u, _)| {
                    u.route
                        .speeds
                        .iter()
                        .any(|v| v.horizontal_mps != u.speed_mps)
                }));
                several += usize::from(plan.iter().filter(|p| !p.is_empty()).count() > 1);
                let sum: f64 = alone.iter().flatten().sum();
                contended += usize::from(e > sum + EPS);
                touching += usize::from(has_touching_windows(&scn, &plan));
                soc_tie += usize::from(plan.iter().enumerate().any(|(ui, s)| {
                    let f = check_uav(&scn, ui, s).unwrap();
                    (f.lowest_soc - scn.min_soc).abs() <= EPS
                }));
            }
        }
    }
    eprintln!(
        "{samples} scenarios: {swaps} need swaps, {several} of several UAVs, \
         {joint_infeasible} infeasible only jointly, {contended} contended, \
         {touching} with touching windows and {soc_tie} with a UAV at exactly min_soc \
         in the optimum; optima with swaps of UAVs with vertical rates {vertical}, \
         holds {holds}, speed changes {speed_changes}; {busy} changed by pads held now"
    );
    assert!(busy * 50 >= samples, "{busy}");
    assert!(vertical * 40 >= samples, "{vertical}");
    assert!(holds * 40 >= samples, "{holds}");
    assert!(speed_changes * 40 >= samples, "{speed_changes}");
    assert!(swaps * 10 >= samples, "{swaps}");
    assert!(several * 100 >= samples, "{several}");
    assert!(joint_infeasible * 50 >= samples, "{joint_infeasible}");
    assert!(contended * 100 >= samples, "{contended}");
    assert!(touching * 200 >= samples, "{touching}");
    assert!(soc_tie * 100 >= samples, "{soc_tie}");
}

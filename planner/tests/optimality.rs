//! Optimality of the planner on tiny scenarios.
//!
//! Everything here is checked against a model written again, from
//! FORMAT.md alone, in this file (it never calls `planner::model::simulate`
//! or `validate`), and against an exhaustive oracle that tries every
//! combination of per-UAV swap sets. Random scenarios live on a coarse grid
//! (multiples of 10 m, integer speeds, round times) so that exact ties,
//! touching windows and limits met exactly happen often.

use planner::model::{Point, Route, Scenario, Station, Uav};
use planner::search::{Limits, Planner, Solution};
use proptest::prelude::*;
use proptest::test_runner::Config as ProptestConfig;
use shared_types::PlanStatus;

/// FORMAT.md: SoC and leg limits have 1e-9 slack; windows touching within
/// 1e-9 s do not overlap. Energies must agree to this much.
const EPS: f64 = 1e-9;

/// The oracle enumerates at most this many combinations of per-UAV swap sets.
const MAX_COMBINATIONS: u64 = 200_000;

// ---------------------------------------------------------------------------
// The independent model (FORMAT.md, "The model").
// ---------------------------------------------------------------------------

/// Euclidean distance in the local frame (x, y and z).
fn dist(a: &Point, b: &Point) -> f64 {
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// What one UAV's flight with its swaps does at the stations.
#[derive(Debug, Clone)]
struct UavFlight {
    /// Sum of the swaps' round trips Pk -> station -> Pk, in SoC.
    energy: f64,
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
    let mut next = 0;
    for k in 0..=n {
        if k > 0 {
            let leg_s = dist(&p[k - 1], &p[k]) / u.speed_mps;
            t += leg_s;
            soc -= leg_s / u.max_flight_time_s;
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
            let d = dist(&p[k], &st.position);
            let to_s = d / u.speed_mps;
            let to_soc = to_s / u.max_flight_time_s;
            if let Some(max) = scn.max_leg_to_station_s
                && to_s > max + EPS
            {
                return Err(format!(
                    "rule 4: uav index {ui} k {k}: {to_s} s to station index {si}, max {max}"
                ));
            }
            let arrive = t + to_s;
            if soc - to_soc < lim {
                return Err(format!(
                    "rule 1: uav index {ui} reaches station index {si} from P{k} with SoC {}",
                    soc - to_soc
                ));
            }
            visits.push((si, arrive, ui, k));
            t = arrive + st.swap_time_s + to_s;
            soc = 1.0 - to_soc;
            if soc < lim {
                return Err(format!(
                    "rule 1: uav index {ui} is back at P{k} from station index {si} with SoC {soc}"
                ));
            }
            energy += 2.0 * d / u.speed_mps / u.max_flight_time_s;
        }
    }
    Ok(UavFlight { energy, visits })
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
fn oracle(scn: &Scenario) -> Option<(f64, Vec<Vec<(usize, usize)>>)> {
    assert!(total_combinations(scn) <= MAX_COMBINATIONS);
    let per_uav: Vec<Vec<(Vec<(usize, usize)>, UavFlight)>> = (0..scn.uavs.len())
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
    let len = points.len();
    Uav {
        id,
        speed_mps: speed,
        max_flight_time_s: tmax,
        soc,
        route: Route {
            points,
            seqs: vec![None; len],
        },
        mission: None,
    }
}

fn station(id: u8, pos: [f64; 2], batteries: u32, swap_time_s: f64) -> Station {
    Station {
        id,
        position: Point::new(pos[0], pos[1], 0.0),
        batteries,
        swap_time_s,
    }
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

/// A battery: max flight time in tens of seconds (6..=40), or relative to
/// the route's own flight time, in tenths (so that swaps are needed often).
#[derive(Debug, Clone, Copy)]
enum Battery {
    Tens(u32),
    Relative(u32),
}

/// Route (grid steps), speed (m/s), battery, SoC, and for UAVs after the
/// first, maybe a shift (grid steps) by which to copy the first UAV's route
/// instead, so that UAVs want the same stations at the same times.
type UavParams = (Vec<[u32; 2]>, u32, Battery, f64, Option<[i32; 2]>);

fn uav_params() -> impl Strategy<Value = UavParams> {
    (
        prop::collection::vec(grid_point(), 1..=6),
        1..=5u32,
        prop_oneof![
            (6..=40u32).prop_map(Battery::Tens),
            (6..=15u32).prop_map(Battery::Relative),
        ],
        prop_oneof![Just(1.0), (30..=100u32).prop_map(|v| f64::from(v) / 100.0)],
        prop::option::weighted(0.3, [-2..=2i32, -2..=2i32]),
    )
}

/// Where a station is: anywhere on the grid, or within two grid steps of
/// some UAV's route point (so that swaps are cheap and UAVs compete).
#[derive(Debug, Clone)]
enum StationPos {
    Free([u32; 2]),
    Near(prop::sample::Index, prop::sample::Index, [i32; 2]),
}

/// Position, batteries, swap time (multiples of 5 s).
type StationParams = (StationPos, u32, u32);

fn station_params() -> impl Strategy<Value = StationParams> {
    (
        prop_oneof![
            grid_point().prop_map(StationPos::Free),
            (
                any::<prop::sample::Index>(),
                any::<prop::sample::Index>(),
                [-2..=2i32, -2..=2i32]
            )
                .prop_map(|(u, p, d)| StationPos::Near(u, p, d)),
        ],
        0..=3u32,
        0..=12u32,
    )
}

/// A tiny random scenario in the local frame: 1..=3 UAVs with 1..=6 route
/// points, 1..=3 stations, on a grid of 5 m or 10 m steps in 0..=100 m or
/// 0..=200 m (z = 0). It has at most [`MAX_COMBINATIONS`] combinations for
/// the oracle: longer routes are cut from the end until it fits.
fn tiny_scenario() -> impl Strategy<Value = Scenario> {
    (
        prop::collection::vec(uav_params(), 1..=3),
        prop::collection::vec(station_params(), 1..=3),
        prop_oneof![Just(5.0), Just(10.0)],
        10..30u32,
        0..=12u32,
        prop::option::weighted(0.3, 1..=30u32),
    )
        .prop_map(|(us, ss, step, min_soc, margin, max_leg)| {
            let at = |p: &[u32; 2]| [f64::from(p[0]) * step, f64::from(p[1]) * step];
            let routes: Vec<Vec<[f64; 2]>> = us
                .iter()
                .enumerate()
                .map(|(i, u)| match u.4 {
                    Some(d) if i > 0 => us[0]
                        .0
                        .iter()
                        .map(|p| {
                            let q = at(p);
                            [q[0] + f64::from(d[0]) * step, q[1] + f64::from(d[1]) * step]
                        })
                        .collect(),
                    _ => u.0.iter().map(at).collect(),
                })
                .collect();
            let uavs: Vec<Uav> = us
                .iter()
                .zip(&routes)
                .enumerate()
                .map(|(i, ((_, speed, battery, soc, _), pts))| {
                    let speed = f64::from(*speed);
                    let tmax = match *battery {
                        Battery::Tens(t) => f64::from(t) * 10.0,
                        Battery::Relative(r) => {
                            let len: f64 = pts
                                .windows(2)
                                .map(|w| (w[0][0] - w[1][0]).hypot(w[0][1] - w[1][1]))
                                .sum();
                            // Rounded to 10 s, within 60..=400 s.
                            (len / speed * f64::from(r) / 100.0)
                                .round()
                                .clamp(6.0, 40.0)
                                * 10.0
                        }
                    };
                    uav(1 + i as u8, speed, tmax, *soc, pts)
                })
                .collect();
            let stations = ss
                .iter()
                .enumerate()
                .map(|(i, (pos, batteries, swap))| {
                    let xy = match pos {
                        StationPos::Free(p) => at(p),
                        StationPos::Near(u, p, d) => {
                            let pts = &routes[u.index(routes.len())];
                            let q = pts[p.index(pts.len())];
                            [q[0] + f64::from(d[0]) * step, q[1] + f64::from(d[1]) * step]
                        }
                    };
                    station(201 + i as u8, xy, *batteries, f64::from(*swap) * 5.0)
                })
                .collect();
            let mut scn = scenario(
                f64::from(min_soc) / 100.0,
                f64::from(margin) * 5.0,
                max_leg.map(|m| f64::from(m) * 10.0),
                uavs,
                stations,
            );
            while total_combinations(&scn) > MAX_COMBINATIONS {
                let longest = (0..scn.uavs.len())
                    .max_by_key(|&ui| (scn.uavs[ui].route.points.len(), ui))
                    .unwrap();
                let r = &mut scn.uavs[longest].route;
                r.points.pop();
                r.seqs.pop();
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
        s.push_str(&format!(
            "  uav {}: speed {:?} tmax {:?} soc {:?} route {:?}\n",
            u.id, u.speed_mps, u.max_flight_time_s, u.soc, pts
        ));
    }
    for st in &scn.stations {
        s.push_str(&format!(
            "  station {}: at ({:?}, {:?}, {:?}) batteries {} swap {:?}\n",
            st.id, st.position.x, st.position.y, st.position.z, st.batteries, st.swap_time_s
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
        max_nodes in 1..50usize,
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
    // Both UAVs of the contention test, far apart in time (UAV 2 later), but
    // A has one battery: as there, 0.3.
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

#[test]
fn tmp_distribution() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strat = tiny_scenario();
    let (mut inf, mut zero, mut swaps, mut multi, mut contended, mut combos_total) =
        (0, 0, 0, 0, 0, 0u64);
    let mut statuses = std::collections::HashMap::new();
    let n = 3000;
    for _ in 0..n {
        let scn = strat.new_tree(&mut runner).unwrap().current();
        combos_total += total_combinations(&scn);
        match oracle(&scn) {
            None => {
                inf += 1;
                let mut why = String::new();
                for ui in 0..scn.uavs.len() {
                    let u = &scn.uavs[ui];
                    let leg_max = u
                        .route
                        .points
                        .windows(2)
                        .map(|w| dist(&w[0], &w[1]))
                        .fold(0.0, f64::max)
                        / u.speed_mps
                        / u.max_flight_time_s;
                    let ok = all_swap_sets(&scn, ui)
                        .iter()
                        .any(|s| check_uav(&scn, ui, s).is_ok());
                    if !ok {
                        why.push(if leg_max > 1.0 - scn.min_soc {
                            'L'
                        } else if u.route.points.len() > 1
                            && dist(&u.route.points[0], &u.route.points[1])
                                / u.speed_mps
                                / u.max_flight_time_s
                                > u.soc - scn.min_soc
                        {
                            'F'
                        } else {
                            'S'
                        });
                    }
                }
                *statuses.entry(format!("inf-{why}")).or_insert(0) += 1;
            }
            Some((e, plan)) => {
                if e == 0.0 {
                    zero += 1
                } else {
                    swaps += 1
                }
                if plan.iter().filter(|p| !p.is_empty()).count() > 1 {
                    multi += 1
                }
                // contended: the sum of per-uav optima (ignoring stations) < joint optimum
                let mut alone = 0.0;
                for ui in 0..scn.uavs.len() {
                    let mut b = f64::INFINITY;
                    for s in all_swap_sets(&scn, ui) {
                        if let Ok(f) = check_uav(&scn, ui, &s) {
                            b = f64::min(b, f.energy);
                        }
                    }
                    alone += b;
                }
                if alone.is_finite() && e > alone + 1e-9 {
                    contended += 1
                }
            }
        }
        let lim = Limits {
            max_nodes: 10,
            dive_steps: 5,
            ..Limits::default()
        };
        let s = Planner::new(lim).solve(&scn);
        *statuses.entry(format!("{:?}", s.status)).or_insert(0) += 1;
    }
    eprintln!(
        "n {n} infeasible {inf} zero {zero} swaps {swaps} multi-uav-swaps {multi} contended {contended} avg combos {}",
        combos_total / n
    );
    eprintln!("small-limit statuses {statuses:?}");
}

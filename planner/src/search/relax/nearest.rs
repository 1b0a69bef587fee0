//! Tables for a first plan, and a lower bound, at a small part of the
//! relaxation's cost: per route point only the few nearest stations
//! (horizontal distance, the cheap part of the geometry) get options.
//!
//! Beside them, one virtual option per route point that dominates every
//! real one there: the least flight time to any station and the least back
//! (the nearest ones' exact times, and for the others a time no station
//! farther away can beat). The dynamic program over those alone is a
//! relaxation of the relaxation, so its value is a lower bound on the
//! UAV's own optimum, and on its share of any joint plan.

use super::{Clock, OptionRules, Pace, Scenario, UavTable, push_option, route_sums, table_of};
use crate::model::{LegShape, Point};

/// First-plan tables and per-UAV lower bounds ([`relax_nearest_until`]).
#[derive(Debug, Clone, Default)]
pub struct FirstTables {
    /// Per UAV, its options at the nearest stations only, with the
    /// cost-to-go over those (no lower bound) and no `by_value` order.
    pub tables: Vec<UavTable>,
    /// Per UAV, a proven lower bound on its detour energy in any plan
    /// (at most its relaxation's `start_h`).
    pub lower: Vec<f64>,
}

/// Tables for a first plan only, much cheaper than
/// [`super::relax_until`] at scale: per route point only the `nearest`
/// stations (horizontal distance; ties: station order) are options, the
/// cost-to-go is over those alone (so it is no lower bound: a UAV may do
/// better through a station left out), and `by_value` stays empty (the
/// joint search cannot use them; the construction can:
/// [`crate::search::construct`] reads only the options, their cost-to-go
/// and the route sums). Every option is one the full table has too, with
/// the same fields except `h` and `h_swaps`, so a plan built on them is a
/// plan of the full problem. With them, per UAV a lower bound on its
/// share of any plan. `None` when `clock` expired.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::relax::{relax, relax_nearest_until};
/// let p = RandomParams { uavs: 4, stations: 10, ..RandomParams::default() };
/// let file = random(&p).unwrap();
/// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let first = relax_nearest_until(&scn, 2, &mut || false).unwrap();
/// let full = relax(&scn);
/// for ((q, f), lower) in first.tables.iter().zip(&full).zip(&first.lower) {
///     assert!(q.options.len() < f.options.len());
///     // Fewer ways to finish: never cheaper than the true cost-to-go;
///     // the lower bound never above it.
///     assert!(q.start_h >= f.start_h && *lower <= f.start_h);
/// }
/// ```
pub fn relax_nearest_until(
    scn: &Scenario,
    nearest: usize,
    clock: &mut dyn Clock,
) -> Option<FirstTables> {
    let mut out = FirstTables {
        tables: Vec::with_capacity(scn.uavs.len()),
        lower: Vec::with_capacity(scn.uavs.len()),
    };
    let mut pace = Pace { clock, work: 0 };
    for ui in 0..scn.uavs.len() {
        let (table, lower) = nearest_uav(scn, ui, nearest.max(1), &mut pace)?;
        out.tables.push(table);
        out.lower.push(lower);
    }
    Some(out)
}

/// Below the exact times: the virtual option's times come from a point
/// moved by floating-point sums, so they are shortened by this share to
/// stay below every real one through rounding.
const SHORTEN: f64 = 1.0 - 1e-9;

/// The first-plan table of UAV `ui` and its lower bound.
fn nearest_uav(
    scn: &Scenario,
    ui: usize,
    nearest: usize,
    pace: &mut Pace,
) -> Option<(UavTable, f64)> {
    let rules = OptionRules::new(scn, ui);
    let u = rules.u;
    let usable = rules.usable();
    let (cum_soc, cum_t) = route_sums(u);
    let n = cum_soc.len() - 1;
    let m = nearest.min(usable.len());
    let xy: Vec<[f64; 2]> = usable
        .iter()
        .map(|(_, st)| [st.position.x, st.position.y])
        .collect();
    // The stations' heights span: no station is nearer in height.
    let (z_lo, z_hi) = usable
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, st)| {
            (lo.min(st.position.z), hi.max(st.position.z))
        });
    // (squared horizontal distance, usable index): the m + 1 nearest, the
    // last one standing for every station not computed exactly.
    let mut near: Vec<(f64, usize)> = Vec::with_capacity(m + 1);
    let mut picked: Vec<usize> = Vec::with_capacity(m);
    let mut options = Vec::with_capacity(n * m);
    let mut front: Vec<u32> = Vec::with_capacity(m);
    let mut undominated = Vec::with_capacity(n * 2);
    let mut virtual_options = Vec::with_capacity(n);
    for (k, &c_k) in cum_soc.iter().enumerate().take(n) {
        if pace.spend(usable.len()) {
            return None;
        }
        if (k == 0 && u.grounded) || usable.is_empty() {
            continue; // it leaves for a station only from the air
        }
        let p = u.route.points[k];
        nearest_few(&xy, [p.x, p.y], m + 1, &mut near);
        picked.clear();
        picked.extend(near.iter().take(m).map(|&(_, i)| i));
        picked.sort_unstable(); // (k, station) order
        front.clear();
        let (mut to_lo, mut back_lo) = (f64::INFINITY, f64::INFINITY);
        for &i in &picked {
            let (si, st) = usable[i];
            let to_t = u.time_to_station(k, st);
            let back_t = u.time_from_station(k, st);
            (to_lo, back_lo) = (to_lo.min(to_t), back_lo.min(back_t));
            if let Some(o) = rules.option(k, c_k, si, to_t, || back_t) {
                push_option(&mut options, &mut front, o);
            }
        }
        undominated.extend_from_slice(&front);
        if let Some(&(d2, _)) = near.get(m) {
            // Every other station is at least this far, and no nearer in
            // height than the span allows.
            let at = Point::new(p.x + d2.sqrt(), p.y, p.z.clamp(z_lo, z_hi));
            let speeds = u.route.departure_speeds(k);
            let to = speeds.leg_time(&p, &at, LegShape::LevelThenVertical) * SHORTEN;
            let back = speeds.leg_time(&at, &p, LegShape::VerticalThenLevel) * SHORTEN;
            (to_lo, back_lo) = (to_lo.min(to), back_lo.min(back));
        }
        // The station index is never read: its option is only a bound.
        virtual_options.push(rules.option_unchecked(k, c_k, 0, to_lo, back_lo));
    }
    let all: Vec<u32> = (0..virtual_options.len() as u32).collect();
    let sums = (cum_soc.clone(), cum_t.clone());
    let lower = table_of(scn, ui, sums, virtual_options, &all, pace, false)?.start_h;
    let table = table_of(
        scn,
        ui,
        (cum_soc, cum_t),
        options,
        &undominated,
        pace,
        false,
    )?;
    Some((table, lower))
}

/// The `count` least (squared horizontal distance to `p`, index) of `xy`
/// into `near`, sorted: most stations fail the first comparison.
fn nearest_few(xy: &[[f64; 2]], p: [f64; 2], count: usize, near: &mut Vec<(f64, usize)>) {
    near.clear();
    for (i, q) in xy.iter().enumerate() {
        let d = (q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]);
        if near.len() == count {
            if near.last().is_some_and(|&(worst, _)| d >= worst) {
                continue;
            }
            near.pop();
        }
        let mut at = near.len();
        near.push((d, i));
        while at > 0 && near[at - 1].0 > d {
            near[at] = near[at - 1];
            at -= 1;
        }
        near[at] = (d, i);
    }
}

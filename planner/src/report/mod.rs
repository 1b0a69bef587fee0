//! What a solve produces for people and tools: the plan JSON of FORMAT.md,
//! recomputed from the model, and the paper's tables.

use comfy_table::{Table, presets::UTF8_FULL_CONDENSED};
use shared_types::{
    Objective, PlanFile, PlanStats, PlanStatus, StationRecord, SwapRecord, UavRecord,
};

use crate::model::{Arrival, Scenario, simulate};
use crate::search::Solution;

/// The plan file for a solution. Every number is recomputed by
/// [`simulate`], the same model code a checker would run.
pub fn plan_file(scn: &Scenario, sol: &Solution) -> PlanFile {
    let stats = PlanStats {
        expanded: sol.stats.expanded,
        generated: sol.stats.generated,
        solve_ms: sol.stats.solve_ms,
        relaxation_ms: sol.stats.relaxation_ms,
        peak_arena_bytes: sol.stats.peak_arena_bytes as u64,
    };
    let bound = sol.bound.is_finite().then_some(sol.bound);
    if !matches!(sol.status, PlanStatus::Optimal | PlanStatus::Feasible) {
        return PlanFile {
            scenario: scn.name.clone(),
            status: sol.status,
            objective: None,
            bound,
            reason: sol.reason.clone(),
            swaps: Vec::new(),
            stations: Vec::new(),
            uavs: Vec::new(),
            stats,
        };
    }
    let mut swaps = Vec::new();
    let mut uavs = Vec::new();
    let mut windows: Vec<Vec<[f64; 2]>> = vec![Vec::new(); scn.stations.len()];
    let (mut energy, mut delay, mut makespan) = (0.0, 0.0, 0.0_f64);
    for (ui, u) in scn.uavs.iter().enumerate() {
        let tr = simulate(scn, ui, &sol.swaps[ui]);
        for s in &tr.swaps {
            let st = &scn.stations[s.station];
            swaps.push(SwapRecord {
                uav: u.id,
                station: st.id,
                after_waypoint: s.k,
                mission_seq: u.route.seqs[s.k],
                depart_s: s.depart_s,
                arrive_station_s: s.arrive_station_s,
                swap_end_s: s.swap_end_s,
                resume_s: s.resume_s,
                soc_at_station: s.soc_at_station,
                energy_soc: s.energy_soc,
            });
            energy += s.energy_soc;
            windows[s.station].push(scn.window(st, s.arrive_station_s));
        }
        let original = u.original_time();
        delay += tr.planned_time_s - original;
        makespan = makespan.max(tr.planned_time_s);
        uavs.push(UavRecord {
            id: u.id,
            planned_time_s: tr.planned_time_s,
            original_time_s: original,
            min_soc: tr.min_soc,
        });
    }
    swaps.sort_by_key(|s| (s.uav, s.after_waypoint));
    let stations = scn
        .stations
        .iter()
        .zip(windows)
        .map(|(st, mut w)| {
            w.sort_by(|a, b| a[0].total_cmp(&b[0]));
            StationRecord {
                id: st.id,
                swaps: w.len(),
                windows: w,
            }
        })
        .collect();
    PlanFile {
        scenario: scn.name.clone(),
        status: sol.status,
        objective: Some(Objective {
            energy_soc: energy,
            swaps: swaps.len(),
            delay_s: delay,
            makespan_s: makespan,
        }),
        bound,
        reason: None,
        swaps,
        stations,
        uavs,
        stats,
    }
}

/// Per UAV, the SoC the plan predicts at every landing (each station pad
/// and the mission's own landings, RTL's included): what an operator checks
/// against the vehicle's battery failsafe.
pub fn landings(scn: &Scenario, swaps: &[Vec<(usize, usize)>]) -> String {
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED)
        .set_header(vec!["UAV", "lands at", "when", "SoC"]);
    for (ui, u) in scn.uavs.iter().enumerate() {
        let landing = u.landings();
        for (arrival, time, soc) in simulate(scn, ui, &swaps[ui]).arrivals {
            let at = match arrival {
                Arrival::Station { k, station } => format!(
                    "station {} (swap after {})",
                    scn.stations[station].id,
                    u.point_label(k)
                ),
                Arrival::Point { k } if landing.contains(&k) => u.point_label(k),
                _ => continue,
            };
            t.add_row(vec![
                u.id.to_string(),
                at,
                min_sec(time),
                format!("{soc:.3}"),
            ]);
        }
    }
    format!("Predicted SoC at every landing\n{t}\n")
}

/// `m:ss`, as the paper's schedules print times.
///
/// ```
/// assert_eq!(planner::report::min_sec(731.2), "12:11");
/// ```
pub fn min_sec(t: f64) -> String {
    let s = t.max(0.0).round() as u64;
    format!("{}:{:02}", s / 60, s % 60)
}

/// How far a plan may lie above the optimum, relative to the proven bound:
/// `(energy - bound) / bound`, as `planner bench`'s gap column; `None`
/// when the plan is proven optimal or the bound is 0.
///
/// ```
/// use planner::report::gap;
/// assert_eq!(gap(0.5, 0.5), None);
/// assert!((gap(0.5, 0.4).unwrap() - 0.25).abs() < 1e-12);
/// assert_eq!(gap(0.1, 0.0), None);
/// ```
pub fn gap(energy: f64, bound: f64) -> Option<f64> {
    (energy - bound > crate::search::joint::ENERGY_EPS && bound > 0.0)
        .then(|| (energy - bound) / bound)
}

/// The paper's tables: swaps, station blocking schedule, per-UAV times.
pub fn tables(plan: &PlanFile) -> String {
    let mut out = String::new();
    let head = match (&plan.objective, plan.bound) {
        (Some(o), Some(b)) => format!(
            "{}: {} — {} swaps, detour energy {:.4} SoC (bound {:.4}{}), {} nodes expanded, {:.2} ms\n",
            plan.scenario,
            plan.status.as_str(),
            o.swaps,
            o.energy_soc,
            b,
            gap(o.energy_soc, b).map_or(String::new(), |g| format!(", gap {:.2} %", g * 100.0)),
            plan.stats.expanded,
            plan.stats.solve_ms
        ),
        _ => format!(
            "{}: {} — {}\n",
            plan.scenario,
            plan.status.as_str(),
            plan.reason.as_deref().unwrap_or("no plan")
        ),
    };
    out.push_str(&head);
    if plan.objective.is_none() {
        return out;
    }
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED).set_header(vec![
        "UAV",
        "station",
        "waypoint",
        "seq",
        "leaves",
        "at station",
        "SoC there",
        "resumes",
        "energy",
    ]);
    for s in &plan.swaps {
        t.add_row(vec![
            s.uav.to_string(),
            s.station.to_string(),
            s.after_waypoint.to_string(),
            s.mission_seq.map_or("-".into(), |q| q.to_string()),
            min_sec(s.depart_s),
            min_sec(s.arrive_station_s),
            format!("{:.3}", s.soc_at_station),
            min_sec(s.resume_s),
            format!("{:.4}", s.energy_soc),
        ]);
    }
    out.push_str(&format!("Battery swaps\n{t}\n"));
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED)
        .set_header(vec!["station", "swaps", "blocked (min:sec)"]);
    for s in &plan.stations {
        let w: Vec<String> = s
            .windows
            .iter()
            .map(|w| format!("{}-{}", min_sec(w[0]), min_sec(w[1])))
            .collect();
        t.add_row(vec![s.id.to_string(), s.swaps.to_string(), w.join(", ")]);
    }
    out.push_str(&format!("Station blocking schedule\n{t}\n"));
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED)
        .set_header(vec!["UAV", "original", "planned", "lowest SoC"]);
    for u in &plan.uavs {
        t.add_row(vec![
            u.id.to_string(),
            min_sec(u.original_time_s),
            min_sec(u.planned_time_s),
            format!("{:.3}", u.min_soc),
        ]);
    }
    out.push_str(&format!("Mission times\n{t}\n"));
    out
}

//! Saying why a scenario has no plan, in the operator's terms: which UAV,
//! from which waypoint, and what stands in its way.

use super::joint::SearchResult;
use super::relax::UavTable;
use crate::model::{SOC_EPS, Scenario, TIME_EPS};

/// Reasons that need no joint search: a UAV that cannot finish even alone,
/// or more swaps needed than the stations have batteries.
pub fn before_search(scn: &Scenario, tables: &[UavTable]) -> Option<String> {
    if let Some(ui) = tables.iter().position(|t| !t.start_h.is_finite()) {
        return Some(alone(scn, &tables[ui], ui));
    }
    let need: u64 = tables.iter().map(|t| u64::from(t.start_swaps)).sum();
    let have: u64 = scn.stations.iter().map(|s| u64::from(s.batteries)).sum();
    if need > have {
        let per: Vec<String> = scn
            .uavs
            .iter()
            .zip(tables)
            .filter(|(_, t)| t.start_swaps > 0)
            .map(|(u, t)| format!("uav {}: {}", u.id, t.start_swaps))
            .collect();
        return Some(format!(
            "the UAVs need at least {need} swaps ({}) but the stations have only {have} charged batteries",
            per.join(", ")
        ));
    }
    None
}

/// Why UAV `ui` cannot finish its route even with every station to itself.
fn alone(scn: &Scenario, t: &UavTable, ui: usize) -> String {
    let u = &scn.uavs[ui];
    // Forward reachability over swap options, in k order: best budget of any
    // reachable state that may still swap at k.
    let mut best_budget = t.start_budget; // the start may swap at k = 0
    let mut far = furthest(t, 0, t.start_budget);
    let mut far_budget = t.start_budget;
    let mut via: Option<usize> = None;
    let mut i = 0;
    while i < t.options.len() {
        let k = t.options[i].k;
        let mut j = i;
        let mut gained = f64::NEG_INFINITY;
        while j < t.options.len() && t.options[j].k == k {
            let o = &t.options[j];
            if o.need <= best_budget {
                gained = gained.max(o.budget);
                let reach = furthest(t, k as usize, o.budget);
                if reach > far || (reach == far && o.budget > far_budget) {
                    far = reach;
                    far_budget = o.budget;
                    via = Some(j);
                }
            }
            j += 1;
        }
        best_budget = best_budget.max(gained);
        i = j;
    }
    let label = point_label(scn, ui, far);
    let soc_there = far_budget - t.cum_soc[far] + scn.min_soc - SOC_EPS;
    let how = match via {
        None => String::from("without a swap"),
        Some(j) => {
            let o = &t.options[j];
            format!(
                "after a swap at station {} from {}",
                scn.stations[o.station as usize].id,
                point_label(scn, ui, o.k as usize)
            )
        }
    };
    let mut msg = format!(
        "uav {} cannot finish its route even with every station to itself: the furthest it gets \
         is {label} of P{} ({how}), arriving with SoC {soc_there:.4} (min_soc {})",
        u.id, t.n, scn.min_soc
    );
    if far < t.n {
        let leg = u.soc_use(u.leg_time(far + 1));
        msg.push_str(&format!(
            "; the next leg to P{} uses {leg:.4} SoC, and from no point up to {label} is a swap possible \
             that gets it further: {}",
            far + 1,
            station_reasons(scn, ui, far, soc_there)
        ));
    }
    msg
}

/// Last route index reachable from index `k` with `budget`.
fn furthest(t: &UavTable, k: usize, budget: f64) -> usize {
    let mut j = k;
    while j < t.n && t.cum_soc[j + 1] <= budget {
        j += 1;
    }
    j
}

/// Why no station serves a UAV at Pk with `soc`.
fn station_reasons(scn: &Scenario, ui: usize, k: usize, soc: f64) -> String {
    let u = &scn.uavs[ui];
    if scn.stations.is_empty() {
        return "the scenario has no stations".into();
    }
    if scn.stations.iter().all(|s| s.batteries == 0) {
        return "every station is out of charged batteries".into();
    }
    let mut parts = Vec::new();
    for st in &scn.stations {
        let to_t = u.time_to_station(k, st);
        let to_soc = u.soc_use(to_t);
        let back_soc = u.soc_use(u.time_from_station(k, st));
        let why = if k == 0 && u.grounded {
            "not from the ground: it leaves for a station only from the air".to_string()
        } else if st.batteries == 0 {
            "no charged batteries".to_string()
        } else if !st.usable_for(u.id) {
            "busy until further notice (its pad is held)".to_string()
        } else if scn
            .max_leg_to_station_s
            .is_some_and(|m| to_t > m + TIME_EPS)
        {
            format!(
                "{to_t:.1} s away, over max_leg_to_station_s {}",
                scn.max_leg_to_station_s.unwrap_or_default()
            )
        } else if 1.0 - back_soc < scn.min_soc - SOC_EPS {
            format!("{back_soc:.4} SoC away, too far to fly back even on a full battery")
        } else {
            format!(
                "needs {to_soc:.4} SoC, {:.4} above min_soc left",
                soc - scn.min_soc
            )
        };
        parts.push(format!("station {} {why}", st.id));
    }
    format!("from {}: {}", point_label(scn, ui, k), parts.join("; "))
}

/// "station 201 busy until t=84.0 s" for every pad held now.
fn busy_pads(scn: &Scenario) -> Vec<String> {
    scn.stations
        .iter()
        .filter(|st| st.free_at_s > 0.0 || st.free_at_s.is_nan())
        .map(|st| {
            let held = st
                .held_by
                .map(|u| format!(", held by uav {u}"))
                .unwrap_or_default();
            if st.free_at_s.is_finite() {
                format!("station {} busy until t={:.1} s{held}", st.id, st.free_at_s)
            } else {
                format!("station {} busy until further notice{held}", st.id)
            }
        })
        .collect()
}

/// "P12 (seq 15)" or "P12".
pub fn point_label(scn: &Scenario, ui: usize, k: usize) -> String {
    scn.uavs[ui].point_label(k)
}

/// Why the joint search found no plan although every UAV could finish alone.
pub fn after_search(scn: &Scenario, tables: &[UavTable], r: &SearchResult) -> String {
    let mut msg = String::from(if busy_pads(scn).is_empty() {
        "no valid plan: every UAV can finish alone, but not all together, because the stations' \
         blocking windows and batteries do not allow the swaps they need"
    } else {
        "no valid plan: the pads taken now, the stations' blocking windows and batteries do not \
         allow the swaps the UAVs need"
    });
    let busy = busy_pads(scn);
    if !busy.is_empty() {
        msg.push_str(&format!(" ({})", busy.join("; ")));
    }
    if let Some(d) = r.dead_end {
        let u = &scn.uavs[d.uav];
        let at = match d.at_k {
            Some(k) => format!("after its swap at {}", point_label(scn, d.uav, k as usize)),
            None => "from its start".to_string(),
        };
        msg.push_str(&format!(
            "; the deepest partial plan ({} decisions) leaves uav {} {at} with no valid next swap: \
             {} candidate swaps clash with other UAVs' windows and {} find their station out of batteries",
            d.depth, u.id, d.refusals.window, d.refusals.no_battery
        ));
        if d.refusals.busy > 0 {
            msg.push_str(&format!(
                ", and {} would start before their station's pad is free",
                d.refusals.busy
            ));
            if let Some(si) = d.refusals.busy_station {
                let st = &scn.stations[usize::from(si)];
                msg.push_str(&format!(
                    " (station {} busy until t={:.1} s)",
                    st.id,
                    st.free_at_for(u.id)
                ));
            }
        }
        let _ = tables;
    }
    msg
}

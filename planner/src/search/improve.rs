//! Large-neighbourhood search on an incumbent plan: free a few UAVs whose
//! plans cost most over their own ideal, keep everyone else's swaps as
//! fixed station windows, and let the exact search re-plan the freed ones
//! for something cheaper. Used on fleets too large for A* to close the gap
//! quickly; it only ever replaces a plan by a valid, cheaper one.

use super::clock::Clock;
use super::joint::{ENERGY_EPS, Limits, Search, SubProblem};
use super::relax::UavTable;
use crate::model::Scenario;

/// A plan per UAV: its swap options (indices into its table), k increasing.
pub type Decisions = Vec<Vec<u32>>;

/// Effort of an improvement run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Effort {
    pub expanded: u64,
    pub generated: u64,
    pub improvements: u32,
}

/// Energy of one UAV's plan.
pub fn uav_energy(t: &UavTable, opts: &[u32]) -> f64 {
    opts.iter().map(|&o| t.options[o as usize].energy).sum()
}

/// Energy of a whole plan.
pub fn plan_energy(tables: &[UavTable], plan: &Decisions) -> f64 {
    plan.iter()
        .enumerate()
        .map(|(u, p)| uav_energy(&tables[u], p))
        .sum()
}

/// Station windows of one UAV's plan: `(station, window)` in k order.
pub fn uav_windows(scn: &Scenario, t: &UavTable, opts: &[u32], out: &mut Vec<(u16, [f64; 2])>) {
    let mut delay = 0.0;
    for &oi in opts {
        let o = &t.options[oi as usize];
        let st = &scn.stations[o.station as usize];
        let arrive = t.cum_t[o.k as usize] + delay + o.to_t;
        out.push((o.station, scn.window(st, arrive)));
        delay += o.to_t + o.back_t + st.swap_time_s;
    }
}

/// The plan a UAV would fly alone: its relaxation's argmin, step by step.
pub(crate) fn ideal(t: &UavTable) -> Vec<u32> {
    let mut out = Vec::new();
    let (mut next_k, mut budget, mut h) = (0u32, t.start_budget, t.start_h);
    while !t.can_finish(budget) {
        let step = t.by_value.iter().copied().find(|&oi| {
            let o = &t.options[oi as usize];
            o.k >= next_k && o.need <= budget && (o.value() - h).abs() <= ENERGY_EPS
        });
        let Some(oi) = step else { break };
        let o = &t.options[oi as usize];
        out.push(oi);
        (next_k, budget, h) = (o.k + 1, o.budget, o.h);
    }
    out
}

/// Time between two windows (0 when they overlap).
pub(crate) fn gap(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[1]).max(a[0] - b[1]).max(0.0)
}

/// How much re-planning one improvement run may do.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// UAVs re-planned together.
    pub group: usize,
    /// Passes over the fleet at most.
    pub passes: usize,
    /// Expansions of all sub-searches together.
    pub expansions: u64,
}

/// Improve `plan` in place, re-planning `budget.group` UAVs at a time with
/// `sub_limits` per sub-search, deterministically, until `clock` expires
/// (the plan is then the best one found so far, still valid).
pub fn improve(
    scn: &Scenario,
    tables: &[UavTable],
    search: &mut Search,
    sub_limits: &Limits,
    plan: &mut Decisions,
    budget: Budget,
    clock: &mut dyn Clock,
) -> Effort {
    let Budget {
        group,
        passes,
        expansions,
    } = budget;
    let n = scn.uavs.len();
    let mut effort = Effort::default();
    if n < 2 {
        return effort;
    }
    let ideals: Vec<Vec<(u16, [f64; 2])>> = tables
        .iter()
        .map(|t| {
            let mut w = Vec::new();
            uav_windows(scn, t, &ideal(t), &mut w);
            w
        })
        .collect();
    let mut active = vec![false; n];
    let mut fixed = Vec::new();
    let mut fixed_used = vec![0u32; scn.stations.len()];
    let mut windows: Vec<Vec<(u16, [f64; 2])>> = vec![Vec::new(); n];
    for _ in 0..passes {
        let mut improved_this_pass = false;
        for (u, w) in windows.iter_mut().enumerate() {
            w.clear();
            uav_windows(scn, &tables[u], &plan[u], w);
        }
        let mut order: Vec<(f64, usize)> = (0..n)
            .map(|u| (uav_energy(&tables[u], &plan[u]) - tables[u].start_h, u))
            .filter(|&(excess, _)| excess > ENERGY_EPS)
            .collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        for &(_, u) in &order {
            if effort.expanded >= expansions || search.timed_out() {
                return effort;
            }
            // The UAVs whose windows stand nearest to u's ideal ones.
            let mut near: Vec<(f64, usize)> = (0..n)
                .filter(|&v| v != u)
                .map(|v| {
                    let d = ideals[u]
                        .iter()
                        .flat_map(|&(s, a)| {
                            windows[v]
                                .iter()
                                .filter(move |x| x.0 == s)
                                .map(move |&(_, b)| gap(a, b))
                        })
                        .fold(f64::INFINITY, f64::min);
                    (d, v)
                })
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            active.iter_mut().for_each(|a| *a = false);
            active[u] = true;
            for &(_, v) in near.iter().take(group.saturating_sub(1)) {
                active[v] = true;
            }
            fixed.clear();
            fixed_used.iter_mut().for_each(|x| *x = 0);
            let mut incumbent = 0.0;
            for v in 0..n {
                if active[v] {
                    incumbent += uav_energy(&tables[v], &plan[v]);
                } else {
                    for &(s, w) in &windows[v] {
                        fixed.push((s, w));
                        fixed_used[s as usize] += 1;
                    }
                }
            }
            let sub = SubProblem {
                active: &active,
                fixed: &fixed,
                fixed_used: &fixed_used,
                incumbent,
            };
            let r = search.run_sub_until(scn, tables, sub_limits, &sub, clock);
            effort.expanded += r.expanded;
            effort.generated += r.generated;
            tracing::debug!(
                uav = u,
                incumbent,
                found = r.found,
                complete = r.complete,
                energy = r.energy,
                bound = r.bound,
                expanded = r.expanded,
                "re-planned a group"
            );
            if !r.found {
                continue;
            }
            for v in 0..n {
                if active[v] {
                    plan[v].clear();
                }
            }
            for &(v, o) in search.best() {
                plan[v as usize].push(o);
            }
            for v in 0..n {
                if active[v] {
                    plan[v].sort_unstable();
                    windows[v].clear();
                    uav_windows(scn, &tables[v], &plan[v], &mut windows[v]);
                }
            }
            effort.improvements += 1;
            improved_this_pass = true;
        }
        if !improved_this_pass {
            break;
        }
    }
    effort
}

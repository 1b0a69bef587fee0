//! `planner bench --replan`: replan latency after each kind of small
//! change, incremental against cold on the same states, and plan churn
//! (issue 11 items 5 and 6).

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use planner::generate::SurveyParams;
use planner::generate::survey::survey_scenario;
use planner::model::Scenario;
use planner::search::replan::{Change, Freeze, LastPlan, Replanner};
use planner::search::{Limits, Planner};
use shared_types::PlanStatus;

use crate::Outcome;

/// Latencies of one kind of change, milliseconds, with what the plans did.
#[derive(Default)]
struct Row {
    cold: Vec<f64>,
    warm: Vec<f64>,
    churn: Vec<usize>,
    relaxed: usize,
    cold_fallbacks: usize,
    optimal: [usize; 2],
    expanded: [u64; 2],
    /// Incremental energy against cold: lower, equal, higher.
    versus: [usize; 3],
    first: [Vec<f64>; 2],
}

/// Run the replan benchmark: park-px4 (from `shared`) and surveys of 8 and
/// 16 UAVs with one station per two UAVs; `repeats` (`fleet_repeats` for
/// the surveys) changes of each kind per case, each replanned cold and
/// incrementally from the base plan.
pub fn run(
    shared: &Path,
    limits: Limits,
    repeats: usize,
    fleet_repeats: usize,
    fleet_limit_ms: u64,
) -> anyhow::Result<Outcome> {
    let path = shared.join("scenarios/park/park-px4.toml");
    let park = planner::scenario::load(&path)
        .with_context(|| "set DRONEPORT_SHARED or --shared to the shared folder")?;
    let mut cases: Vec<(String, Scenario, Limits)> = vec![("park-px4".into(), park, limits)];
    for uavs in [8, 16] {
        let p = SurveyParams {
            uavs,
            stations: uavs / 2,
            batteries: 8,
            ..SurveyParams::default()
        };
        let with_limit = Limits {
            time_limit: Some(Duration::from_millis(fleet_limit_ms.max(1))),
            ..limits
        };
        cases.push((
            format!(
                "survey {uavs} UAVs, {} stations ({fleet_limit_ms} ms limit)",
                uavs / 2
            ),
            survey_scenario(&p)?,
            with_limit,
        ));
    }
    println!(
        "| case | change | runs | cold p50 ms | cold p99 ms | incremental p50 ms | incremental p99 ms | speed-up p50 | speed-up p99 | churn mean | churn max | tables relaxed | incr energy lower / same / higher | optimal cold / incr | first plan p50 ms cold / incr | expanded cold / incr (mean) | cold fallbacks |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, base, limits) in &cases {
        let mut planner = Planner::new(*limits);
        let mut replanner = Replanner::new(*limits);
        let (first, _) = replanner.replan(base, None, &Freeze::default());
        if !matches!(first.status, PlanStatus::Optimal | PlanStatus::Feasible) {
            println!("| {name} | - | no base plan: {} |", first.status.as_str());
            continue;
        }
        let last = LastPlan::new(base, &first.swaps).with_bound(base, first.bound);
        let (nu, ns) = (base.uavs.len(), base.stations.len());
        let kinds: [&dyn Fn(usize) -> Change; 5] = [
            &|i| Change::LowerSoc(i % nu, 0.05),
            &|i| Change::Advance(i % nu),
            &|i| Change::LoseBattery(i % ns),
            &|_| Change::AdvanceAll,
            &|_| Change::Nothing,
        ];
        let repeats = if name == "park-px4" {
            repeats
        } else {
            fleet_repeats
        };
        for kind in kinds {
            let mut row = Row::default();
            let mut label = "";
            for i in 0..repeats {
                let change = kind(i);
                label = change.kind();
                let Some(scn) = change.apply(base) else {
                    continue;
                };
                let t = Instant::now();
                let cold = planner.solve(&scn);
                row.cold.push(t.elapsed().as_secs_f64() * 1e3);
                replanner.remember(base);
                let t = Instant::now();
                let (warm, stats) = replanner.replan(&scn, Some(&last), &Freeze::default());
                row.warm.push(t.elapsed().as_secs_f64() * 1e3);
                row.churn.push(stats.churn);
                row.relaxed += stats.relaxed;
                row.cold_fallbacks += usize::from(stats.cold);
                let d = warm.energy - cold.energy;
                row.versus[if d < -1e-6 {
                    0
                } else if d > 1e-6 {
                    2
                } else {
                    1
                }] += 1;
                for (i, s) in [&cold, &warm].into_iter().enumerate() {
                    row.first[i].push(s.stats.first_plan_ms.unwrap_or(f64::INFINITY));
                }
                row.optimal[0] += usize::from(cold.status == PlanStatus::Optimal);
                row.optimal[1] += usize::from(warm.status == PlanStatus::Optimal);
                row.expanded[0] += cold.stats.expanded;
                row.expanded[1] += warm.stats.expanded;
            }
            print_row(name, label, &mut row);
        }
    }
    Ok(Outcome::Done)
}

fn print_row(name: &str, change: &str, row: &mut Row) {
    let n = row.cold.len();
    if n == 0 {
        println!("| {name} | {change} | 0 |");
        return;
    }
    let (c50, c99) = percentiles(&mut row.cold);
    let (w50, w99) = percentiles(&mut row.warm);
    let churn_mean = row.churn.iter().sum::<usize>() as f64 / n as f64;
    let churn_max = row.churn.iter().max().copied().unwrap_or(0);
    println!(
        "| {name} | {change} | {n} | {c50:.3} | {c99:.3} | {w50:.3} | {w99:.3} | {:.1}x | {:.1}x | {churn_mean:.2} | {churn_max} | {:.2} per replan | {} / {} / {} | {}/{n} / {}/{n} | {:.3} / {:.3} | {} / {} | {} |",
        c50 / w50,
        c99 / w99,
        row.relaxed as f64 / n as f64,
        row.versus[0],
        row.versus[1],
        row.versus[2],
        row.optimal[0],
        row.optimal[1],
        percentiles(&mut row.first[0]).0,
        percentiles(&mut row.first[1]).0,
        row.expanded[0] / n as u64,
        row.expanded[1] / n as u64,
        row.cold_fallbacks,
    );
}

/// p50 and p99 (nearest rank).
fn percentiles(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (at(0.50), at(0.99))
}

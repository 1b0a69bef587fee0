//! `planner plan`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use planner::model::Scenario;
use planner::report;
use planner::search::{Limits, Planner};
use shared_types::PlanStatus;

use crate::Outcome;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Scenario TOML (FORMAT.md). Without it, the built-in survey scenario.
    scenario: Option<PathBuf>,
    /// Write the plan JSON here.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Search budget in nodes (default: what fits in 64 MiB).
    #[arg(long)]
    max_nodes: Option<usize>,
    /// Wall time the solve may take: then the best plan found and its proven bound.
    #[arg(long, value_name = "MS")]
    time_limit_ms: Option<u64>,
    /// Only consider swaps whose one-way flight to the station is at most this long.
    #[arg(long, value_name = "S")]
    max_leg_to_station_s: Option<f64>,
    /// Print the plan JSON instead of the tables.
    #[arg(long)]
    json: bool,
}

pub fn run(a: PlanArgs) -> anyhow::Result<Outcome> {
    let mut scn: Scenario = match &a.scenario {
        Some(p) => planner::scenario::load(p)?,
        None => {
            planner::generate::builtin_survey().context("building the built-in survey scenario")?
        }
    };
    if let Some(s) = a.max_leg_to_station_s {
        anyhow::ensure!(
            s.is_finite() && s > 0.0,
            "--max-leg-to-station-s: expected a number of seconds > 0, got {s}"
        );
        scn.max_leg_to_station_s = Some(s);
    }
    let mut limits = Limits::default();
    if let Some(n) = a.max_nodes {
        anyhow::ensure!(n >= 1, "--max-nodes: expected at least 1, got {n}");
        limits.max_nodes = n;
    }
    if let Some(ms) = a.time_limit_ms {
        anyhow::ensure!(ms >= 1, "--time-limit-ms: expected at least 1, got {ms}");
        limits.time_limit = Some(std::time::Duration::from_millis(ms));
    }
    for u in &scn.uavs {
        for n in &u.route.notes {
            tracing::warn!(uav = u.id, seq = n.seq, "not budgeted: {}", n.what);
        }
    }
    let sol = Planner::new(limits).solve(&scn);
    let plan = report::plan_file(&scn, &sol);
    let json = serde_json::to_string_pretty(&plan)?;
    if let Some(out) = &a.output {
        std::fs::write(out, format!("{json}\n"))
            .with_context(|| format!("{}: cannot write the plan", out.display()))?;
    }
    if a.json {
        println!("{json}");
    } else {
        print!("{}", report::tables(&plan));
        if sol.stats.timed_out && sol.status == PlanStatus::Feasible {
            println!(
                "stopped at the time limit: the best plan found by then, and its proven bound"
            );
        }
        if plan.objective.is_some() {
            print!("{}", report::landings(&scn, &sol.swaps));
        }
    }
    Ok(match sol.status {
        PlanStatus::Optimal | PlanStatus::Feasible => Outcome::Done,
        PlanStatus::Infeasible | PlanStatus::Unsolved => Outcome::NoPlan,
    })
}

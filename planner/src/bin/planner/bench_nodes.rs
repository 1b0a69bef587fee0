//! `planner bench --search-nodes N`: the joint A* alone, per node: its dive
//! and then A* with a budget of N nodes from the root of each fleet, timed
//! (the node counts are deterministic, the times are not), for nodes per
//! second before and after a change to the per-node work.

use std::time::Instant;

use planner::generate::RandomParams;
use planner::generate::survey::survey_scenario;
use planner::model::Scenario;
use planner::search::{Limits, Search, relax::relax};

use crate::Outcome;
use crate::bench::{fleet_survey, random_scenario};

/// Dive steps before A* in each run.
const DIVE_STEPS: usize = 2_000;
/// Runs per fleet; the fastest is reported.
const RUNS: usize = 3;

/// Run the per-node benchmark with `nodes` nodes per search.
pub fn run(nodes: usize) -> anyhow::Result<Outcome> {
    let mut cases: Vec<(String, Scenario)> = Vec::new();
    for (seed, uavs, waypoints, stations) in [(1, 6, 50, 5), (1, 16, 100, 5), (1, 32, 200, 10)] {
        let p = RandomParams {
            seed,
            uavs,
            waypoints,
            stations,
            ..RandomParams::default()
        };
        let name = format!("random {uavs}x{waypoints}x{stations}");
        cases.push((name, random_scenario(&p)?));
    }
    for uavs in [8, 16, 32, 64, 128] {
        let scn = survey_scenario(&fleet_survey(uavs))?;
        cases.push((format!("survey {uavs} UAVs"), scn));
    }
    println!(
        "| fleet | expanded | generated | bound | best energy | fastest of {RUNS} ms | nodes/s |"
    );
    println!("|---|---|---|---|---|---|---|");
    let limits = Limits {
        max_nodes: nodes.max(1),
        dive_steps: DIVE_STEPS,
        ..Limits::default()
    };
    for (name, scn) in &cases {
        let tables = relax(scn);
        let mut search = Search::default();
        search.prepare(scn, &tables, &limits);
        let mut fastest = f64::INFINITY;
        let mut last = None;
        for _ in 0..RUNS {
            let t = Instant::now();
            let r = search.run(scn, &tables, &limits);
            fastest = fastest.min(t.elapsed().as_secs_f64() * 1e3);
            last = Some(r);
        }
        let r = last.expect("RUNS > 0");
        println!(
            "| {name} | {} | {} | {:.6} | {:.6} | {fastest:.1} | {:.0} |",
            r.expanded,
            r.generated,
            r.bound,
            r.energy,
            r.expanded as f64 / (fastest / 1e3),
        );
    }
    Ok(Outcome::Done)
}

//! `planner bench`: the benchmark suite of BENCHMARKS.md, as a markdown table.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use planner::generate::{RandomParams, random};
use planner::model::Scenario;
use planner::scenario::{MissionSource, build};
use planner::search::{Limits, Planner, Solution};

use crate::Outcome;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Folder with scenarios/ (default: $DRONEPORT_SHARED, else ../shared).
    #[arg(long)]
    shared: Option<PathBuf>,
    /// Search budget in nodes (default: what fits in 64 MiB).
    #[arg(long)]
    max_nodes: Option<usize>,
    /// Only the shared scenarios and the random 6x50x5 seeds (skip the sweep).
    #[arg(long)]
    quick: bool,
}

/// Default location of the shared data, as every tool of the project finds it.
pub fn shared_dir(flag: Option<PathBuf>) -> PathBuf {
    flag.or_else(|| std::env::var_os("DRONEPORT_SHARED").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("../shared"))
}

pub fn run(a: BenchArgs) -> anyhow::Result<Outcome> {
    let shared = shared_dir(a.shared);
    let mut limits = Limits::default();
    if let Some(n) = a.max_nodes {
        limits.max_nodes = n.max(1);
    }
    let mut cases: Vec<(String, Scenario)> = Vec::new();
    for (dir, file) in [
        ("park", "park"),
        ("park", "park-2min"),
        ("park", "park-px4"),
        ("park-paper", "park-paper"),
        ("park-paper", "park-paper-2min"),
    ] {
        let path = shared
            .join("scenarios")
            .join(dir)
            .join(format!("{file}.toml"));
        let scn = planner::scenario::load(&path)
            .with_context(|| "set DRONEPORT_SHARED or --shared to the shared folder")?;
        cases.push((file.to_string(), scn));
    }
    for seed in 1..=10 {
        let p = RandomParams {
            seed,
            ..RandomParams::default()
        };
        cases.push((format!("random 6x50x5 seed {seed}"), random_scenario(&p)?));
    }
    if !a.quick {
        for uavs in [2, 4, 8, 16, 32] {
            for waypoints in [50, 100, 200] {
                for stations in [5, 10] {
                    let p = RandomParams {
                        seed: 1,
                        uavs,
                        waypoints,
                        stations,
                        ..RandomParams::default()
                    };
                    cases.push((
                        format!("sweep {uavs}x{waypoints}x{stations}"),
                        random_scenario(&p)?,
                    ));
                }
            }
        }
    }
    println!(
        "| scenario | status | swaps | energy | bound | gap % | expanded | generated | peak arena | relaxation ms | solve ms (median) | runs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut planner = Planner::new(limits);
    for (name, scn) in &cases {
        let (sol, median, runs) = time_solve(&mut planner, scn);
        let swaps: usize = sol.swaps.iter().map(Vec::len).sum();
        let gap = if sol.energy.is_finite() && sol.bound > 0.0 {
            format!("{:.2}", 100.0 * (sol.energy - sol.bound) / sol.bound)
        } else {
            "-".into()
        };
        println!(
            "| {name} | {} | {swaps} | {:.4} | {:.4} | {gap} | {} | {} | {} | {:.3} | {:.3} | {runs} |",
            sol.status.as_str(),
            sol.energy,
            sol.bound,
            sol.stats.expanded,
            sol.stats.generated,
            human_bytes(sol.stats.peak_arena_bytes),
            sol.stats.relaxation_ms,
            median,
        );
    }
    Ok(Outcome::Done)
}

fn random_scenario(p: &RandomParams) -> anyhow::Result<Scenario> {
    let file = random(p).map_err(anyhow::Error::msg)?;
    Ok(build(
        &file,
        "random".as_ref(),
        MissionSource::Memory(&[]),
        "random",
    )?)
}

/// Solve repeatedly (at least 3 times, up to 21 or about half a second) and
/// return the last solution with the median solve time.
fn time_solve(planner: &mut Planner, scn: &Scenario) -> (Solution, f64, usize) {
    let started = Instant::now();
    let mut times = Vec::new();
    let mut sol = planner.solve(scn);
    times.push(sol.stats.solve_ms);
    while times.len() < 21 && (times.len() < 3 || started.elapsed().as_secs_f64() < 0.5) {
        sol = planner.solve(scn);
        times.push(sol.stats.solve_ms);
    }
    times.sort_by(f64::total_cmp);
    (sol, times[times.len() / 2], times.len())
}

fn human_bytes(b: usize) -> String {
    if b >= 1 << 20 {
        format!("{:.1} MiB", b as f64 / (1 << 20) as f64)
    } else {
        format!("{:.1} KiB", b as f64 / 1024.0)
    }
}

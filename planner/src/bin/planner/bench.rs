//! `planner bench`: the benchmark suite of BENCHMARKS.md, as a markdown table.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use planner::generate::survey::{StationLayout, survey_scenario};
use planner::generate::{RandomParams, SurveyParams, random};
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
    /// Instead of the table above: fleets of 8-128 UAVs (the paper's random
    /// family at issue 11's sizes, and surveys of 8-128 UAVs with one
    /// station per two UAVs among them) solved once per time limit: time to
    /// the first plan, the plan and its proven gap at each limit, the node
    /// arena and the process's peak memory.
    #[arg(long)]
    fleets: bool,
    /// Time limits of `--fleets`, milliseconds.
    #[arg(long, value_delimiter = ',', default_value = "100,1000")]
    limits_ms: Vec<u64>,
    /// Instead of the tables above: replan latency after small changes
    /// (one UAV 5 % lower, one waypoint on, a pack gone, nothing),
    /// incremental against cold on the same states, and plan churn, on
    /// park-px4 and surveys of 8 and 16 UAVs.
    #[arg(long)]
    replan: bool,
    /// Changes of each kind on park-px4 for `--replan`.
    #[arg(long, default_value_t = 100)]
    repeats: usize,
    /// Changes of each kind on the surveys for `--replan`.
    #[arg(long, default_value_t = 20)]
    fleet_repeats: usize,
    /// Time limit per replan of the surveys in `--replan`, milliseconds
    /// (park-px4 has none: it is solved to the end).
    #[arg(long, default_value_t = 1000)]
    fleet_limit_ms: u64,
    /// Instead of the tables above: the joint A* alone (a dive, then A*
    /// with this many nodes) on random and survey fleets of 6-128 UAVs,
    /// timed: nodes per second.
    #[arg(long)]
    search_nodes: Option<usize>,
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
    if a.fleets {
        return fleets(limits, &a.limits_ms);
    }
    if let Some(nodes) = a.search_nodes {
        return crate::bench_nodes::run(nodes);
    }
    if a.replan {
        return crate::bench_replan::run(
            &shared,
            limits,
            a.repeats,
            a.fleet_repeats,
            a.fleet_limit_ms,
        );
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
        let gap = gap(&sol);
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

/// `--fleets`: each fleet solved once per time limit (one run each: the
/// limits make them seconds long; the node counts are deterministic, the
/// times are not).
fn fleets(limits: Limits, limits_ms: &[u64]) -> anyhow::Result<Outcome> {
    let mut cases: Vec<(String, Scenario)> = Vec::new();
    // Issue 11's sizes, then the large ones with twice the stations (one
    // per two UAVs; 54 is the generator's limit).
    for (uavs, waypoints, stations) in [
        (16, 100, 5),
        (32, 200, 10),
        (64, 300, 16),
        (128, 500, 32),
        (64, 300, 32),
        (128, 500, 54),
    ] {
        let p = RandomParams {
            seed: 1,
            uavs,
            waypoints,
            stations,
            ..RandomParams::default()
        };
        cases.push((
            format!("random {uavs}x{waypoints}x{stations}"),
            random_scenario(&p)?,
        ));
    }
    // The realistic family: surveys with one station per two UAVs among
    // the rectangles, 8 packs each, a waypoint every 9 m (~510 route points
    // per UAV).
    for uavs in [8, 16, 32, 64, 128] {
        let scn = survey_scenario(&fleet_survey(uavs))?;
        cases.push((format!("survey {uavs} UAVs, {} stations", uavs / 2), scn));
    }
    println!(
        "| fleet | limit ms | status | first plan ms | first by | swaps | energy | bound | gap % | expanded | relaxation ms | solve ms | arena peak / reserved | peak RSS |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, scn) in &cases {
        for &ms in limits_ms {
            let mut planner = Planner::new(Limits {
                time_limit: Some(std::time::Duration::from_millis(ms.max(1))),
                ..limits
            });
            reset_peak_rss();
            let sol = planner.solve(scn);
            let rss = peak_rss().map_or("-".into(), human_bytes);
            let arena = format!(
                "{} / {}",
                human_bytes(sol.stats.peak_arena_bytes),
                human_bytes(planner.reserved_bytes())
            );
            let swaps: usize = sol.swaps.iter().map(Vec::len).sum();
            let first = sol
                .stats
                .first_plan_ms
                .map_or("-".into(), |t| format!("{t:.1}"));
            let by = match (sol.stats.first_plan_ms, sol.stats.constructed) {
                (None, _) => "-",
                (Some(_), true) => "construct",
                (Some(_), false) => "dive",
            };
            println!(
                "| {name} | {ms} | {} | {first} | {by} | {swaps} | {:.4} | {:.4} | {} | {} | {:.1} | {:.1} | {arena} | {rss} |",
                sol.status.as_str(),
                sol.energy,
                sol.bound,
                gap(&sol),
                sol.stats.expanded,
                sol.stats.relaxation_ms,
                sol.stats.solve_ms,
            );
        }
    }
    Ok(Outcome::Done)
}

/// The survey fleet of the scale benchmarks (issue 11 item 6): `uavs`
/// rectangles of 400 m x 250 m in 25 m transects with a waypoint every 9 m,
/// one station per two UAVs between the rectangles, 8 packs each.
pub fn fleet_survey(uavs: usize) -> SurveyParams {
    SurveyParams {
        name: format!("survey-{uavs}"),
        uavs,
        stations: uavs / 2,
        batteries: 8,
        station_layout: StationLayout::Between,
        waypoint_every_m: Some(9.0),
        ..SurveyParams::default()
    }
}

/// Start a new peak for [`peak_rss`] (Linux: `clear_refs` 5 resets the
/// resident high-water mark); a no-op where that is not available.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The process's peak resident memory since [`reset_peak_rss`] (VmHWM of
/// /proc/self/status), in bytes; `None` off Linux.
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The proven gap in percent, "-" without a plan or bound.
fn gap(sol: &Solution) -> String {
    if sol.energy.is_finite() && sol.bound > 0.0 {
        format!("{:.2}", 100.0 * (sol.energy - sol.bound) / sol.bound)
    } else {
        "-".into()
    }
}

/// A scenario of the paper's random family, in memory.
pub fn random_scenario(p: &RandomParams) -> anyhow::Result<Scenario> {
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

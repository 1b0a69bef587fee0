//! Criterion benchmarks of the planner: whole solves of the shared park
//! scenarios and of the paper's random family, and the per-UAV relaxation
//! alone. `cargo bench -p planner`; the table in BENCHMARKS.md comes from
//! `cargo run --release -p planner -- bench`.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use planner::generate::{RandomParams, random};
use planner::model::Scenario;
use planner::scenario::{MissionSource, build};
use planner::search::relax::relax;
use planner::search::{Limits, Planner};

fn shared() -> PathBuf {
    std::env::var_os("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
}

fn scenarios() -> Vec<(String, Scenario)> {
    let mut v = Vec::new();
    for f in [
        "park/park.toml",
        "park/park-2min.toml",
        "park/park-px4.toml",
        "park-paper/park-paper.toml",
        "park-paper/park-paper-2min.toml",
    ] {
        let path = shared().join("scenarios").join(f);
        match planner::scenario::load(&path) {
            Ok(s) => v.push((s.name.clone(), s)),
            Err(e) => eprintln!("skipping {f}: {e}"),
        }
    }
    for seed in [1, 3] {
        let p = RandomParams {
            seed,
            ..RandomParams::default()
        };
        let file = random(&p).expect("random scenario");
        let s = build(
            &file,
            "random".as_ref(),
            MissionSource::Memory(&[]),
            "random",
        )
        .expect("valid");
        v.push((format!("random-6x50x5-s{seed}"), s));
    }
    v
}

fn bench(c: &mut Criterion) {
    let cases = scenarios();
    let mut planner = Planner::new(Limits::default());
    let mut g = c.benchmark_group("solve");
    for (name, scn) in &cases {
        g.bench_function(name, |b| {
            b.iter(|| black_box(planner.solve(black_box(scn))))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("relaxation");
    for (name, scn) in &cases {
        g.bench_function(name, |b| b.iter(|| black_box(relax(black_box(scn)))));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

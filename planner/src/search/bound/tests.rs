use super::*;
use crate::generate::{RandomParams, random};
use crate::scenario::{MissionSource, build};
use crate::search::{Never, relax::relax};

fn scenario(p: &RandomParams) -> Scenario {
    let file = random(p).expect("generated");
    build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid")
}

#[test]
#[ignore = "experiment: prints the bound on the issue's fleets"]
fn experiment() {
    for (u, w, k, inc) in [(16, 100, 5, 2.2681), (32, 200, 10, 2.7684)] {
        let p = RandomParams { seed: 1, uavs: u, waypoints: w, stations: k, ..RandomParams::default() };
        let scn = scenario(&p);
        let tables = relax(&scn);
        let alone: f64 = tables.iter().map(|t| t.start_h).sum();
        for iters in [5, 10, 20, 40] {
            let t0 = std::time::Instant::now();
            let r = station_bound(&scn, &tables, inc, Budget { iterations: iters }, &mut Never);
            eprintln!("{u}x{w}x{k}: alone {alone:.4} iters {iters}: {:.4} ({} it) {:.1} ms", r.bound, r.iterations, t0.elapsed().as_secs_f64() * 1e3);
        }
    }
}

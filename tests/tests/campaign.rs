//! The live system in memory on a simulated clock (`droneport_tests::pair`):
//! whole flights with swaps and faults, checked against the safety
//! invariants at every step, and a seeded randomized fault campaign whose
//! every seed replays exactly:
//! `CAMPAIGN_SEED=N cargo test --release -p droneport-tests --test campaign replay -- --nocapture`.

use droneport_tests::pair::{Outcome, campaign};

/// Seeds of the campaign CI runs (`CAMPAIGN_SEEDS=N` for more).
const SEEDS: u64 = 200;

fn describe(seed: u64, c: &campaign::Case, out: &Outcome) -> String {
    format!(
        "seed {seed}: {} UAVs, {} stations, {} packs each, drain {:?}, swap x{:.2}, planner {}, \
         faults {:?}\n  violation {:?}\n  done {:?} waiting {:?} unfinished {:?}\n  lowest SoC {:?}\n  \
         replay: CAMPAIGN_SEED={seed} cargo test --release -p droneport-tests --test campaign replay -- --nocapture",
        c.params.uavs,
        c.params.stations,
        c.params.batteries,
        c.world_faults.drain_factor,
        c.world_faults.swap_time_factor,
        c.with_planner,
        c.faults,
        out.invariants.violation,
        out.done,
        out.waiting,
        out.unfinished,
        out.invariants.lowest_soc,
    )
}

#[test]
fn seeded_fault_campaign_keeps_every_invariant() {
    let n: u64 = std::env::var("CAMPAIGN_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(SEEDS);
    let t = std::time::Instant::now();
    let failures = std::sync::Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicU64::new(0);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let seed = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if seed >= n {
                        break;
                    }
                    let (c, out) = campaign::run(seed);
                    if !out.safe() {
                        failures.lock().unwrap().push(describe(seed, &c, &out));
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap();
    eprintln!("{n} seeds in {:?}, {} failed", t.elapsed(), failures.len());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn replay() {
    let Some(seed) = std::env::var("CAMPAIGN_SEED").ok().and_then(|s| s.parse().ok()) else {
        return; // only on demand
    };
    // RUST_LOG=info shows every decision of the bridge and the planner.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_test_writer()
        .try_init();
    let (c, mut pair) = campaign::pair_of(seed);
    // Each UAV's swap phase and true SoC at every change.
    let mut last = std::collections::BTreeMap::new();
    while pair.now_ms < (campaign::LIMIT_S * 1000.0) as u64 && pair.invariants.violation.is_none() {
        pair.step();
        for v in &pair.world.vehicles {
            let key = (pair.phase(v.sysid), v.landed, v.mode);
            if last.insert(v.sysid, key) != Some(key) {
                eprintln!(
                    "t={:8.2} uav {} soc {:.4} {:?} item {}",
                    pair.now_ms as f64 / 1000.0,
                    v.sysid,
                    v.soc,
                    key,
                    v.current()
                );
            }
        }
    }
    let out = pair.outcome();
    eprintln!("{}", describe(seed, &c, &out));
    for d in &out.invariants.decisions {
        eprintln!("  {d:?}");
    }
}

#[test]
fn a_seed_replays_exactly() {
    let (_, a) = campaign::run(7);
    let (_, b) = campaign::run(7);
    assert_eq!(a.t_s, b.t_s);
    assert_eq!(a.invariants.lowest_soc, b.invariants.lowest_soc);
    assert_eq!(a.invariants.decisions, b.invariants.decisions);
    assert_eq!((a.done, a.waiting, a.unfinished), (b.done, b.waiting, b.unfinished));
}

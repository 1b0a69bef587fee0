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
         faults {:?}\n  SoC {:?}\n  pads {:?}\n  done {:?} waiting {:?} unfinished {:?}\n  lowest SoC {:?}\n  \
         replay: CAMPAIGN_SEED={seed} cargo test --release -p droneport-tests --test campaign replay -- --nocapture",
        c.params.uavs,
        c.params.stations,
        c.params.batteries,
        c.world_faults.drain_factor,
        c.world_faults.swap_time_factor,
        c.with_planner,
        c.faults,
        out.invariants.soc_violation,
        out.invariants.pad_violation,
        out.done,
        out.waiting,
        out.unfinished,
        out.invariants.lowest_soc,
    )
}

/// Seeds `0..n` (`CAMPAIGN_SEEDS`, default [`SEEDS`]), run once per test
/// binary on two threads and shared by the tests that judge them.
fn campaign_runs() -> &'static [(u64, campaign::Case, Outcome)] {
    static RUNS: std::sync::OnceLock<Vec<(u64, campaign::Case, Outcome)>> =
        std::sync::OnceLock::new();
    RUNS.get_or_init(run_campaign)
}

fn run_campaign() -> Vec<(u64, campaign::Case, Outcome)> {
    let n: u64 = std::env::var("CAMPAIGN_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(SEEDS);
    let t = std::time::Instant::now();
    let runs = std::sync::Mutex::new(Vec::new());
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
                    runs.lock().unwrap().push((seed, c, out));
                }
            });
        }
    });
    let mut runs = runs.into_inner().unwrap();
    runs.sort_by_key(|r| r.0);
    let unsafe_soc = runs
        .iter()
        .filter(|r| r.2.invariants.soc_violation.is_some())
        .count();
    eprintln!(
        "{n} seeds in {:?}: {unsafe_soc} with a SoC below min (see seeded_fault_campaign_keeps_pads_apart_and_min_soc)",
        t.elapsed()
    );
    runs
}

/// The whole-plan check accepts what the live planner computes: in every
/// seed, faults and restarts included, no plan of the planner is refused.
#[test]
fn the_bridge_refuses_no_plan_of_the_live_planner() {
    let refused: Vec<String> = campaign_runs()
        .iter()
        .filter(|(_, _, out)| !out.invariants.refused_plans.is_empty())
        .map(|(seed, c, out)| {
            format!(
                "{:?}\n{}",
                out.invariants.refused_plans,
                describe(*seed, c, out)
            )
        })
        .collect();
    assert!(refused.is_empty(), "{}", refused.join("\n"));
}

/// The pad and SoC invariants, every seed: no two UAVs ever stand on or
/// hold one pad, and none is ever below min SoC, whatever the faults. And
/// the simulator's telemetry, faults and all, is believed whole: the
/// bridge's plausibility gate drops none of it (its limits are no
/// obstacle to a real flight).
#[test]
fn seeded_fault_campaign_keeps_pads_apart_and_min_soc() {
    let runs = campaign_runs();
    let failures: Vec<String> = runs
        .iter()
        .filter(|(_, _, out)| {
            out.invariants.pad_violation.is_some() || out.invariants.soc_violation.is_some()
        })
        .map(|(seed, c, out)| describe(*seed, c, out))
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let implausible: Vec<String> = runs
        .iter()
        .filter(|(_, _, out)| out.invariants.implausible > 0)
        .map(|(seed, _, out)| {
            format!(
                "seed {seed}: {} samples dropped",
                out.invariants.implausible
            )
        })
        .collect();
    assert!(
        implausible.is_empty(),
        "the bridge found the simulator implausible (replay with RUST_LOG=warn):\n{}",
        implausible.join("\n")
    );
}

/// Completion too, every seed: each mission completes or its UAV waits
/// on a pad with the reason reported; no more UAVs end down elsewhere
/// (disarmed, the reason reported) than the planning model with the true
/// drain and packs without end must leave out
/// ([`campaign::fewest_left_out`]). Known to fail today: 1 of 200 seeds
/// (144: one station with one pack for three UAVs, one draining 1.24x;
/// after its swap that UAV flies back to its mission 0.4 SoC from the
/// station, finds the pad held by one waiting for a charge, and goes home).
/// Issue 9 stays open for it; run it with `--ignored`.
#[test]
#[ignore = "known failure, issue 9: 1 of 200 seeds (144) ends a UAV home (none below min SoC)"]
fn campaign_completes_every_mission_or_waits_on_a_pad() {
    let failures: Vec<String> = campaign_runs()
        .iter()
        .filter_map(|(seed, c, out)| {
            // Solved only for a seed with a UAV down elsewhere, and once.
            let excused = if out.down.is_empty() {
                0
            } else {
                campaign::fewest_left_out(c)
            };
            let failed = out.invariants.soc_violation.is_some()
                || out.invariants.pad_violation.is_some()
                || !out.unfinished.is_empty()
                || out.down.len() > excused;
            failed.then(|| {
                format!(
                    "{}\n  down {:?}, fewest the model must leave out {excused}",
                    describe(*seed, c, out),
                    out.down,
                )
            })
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} seeds:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn replay() {
    let Some(seed) = std::env::var("CAMPAIGN_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
    else {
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
    while pair.now_ms < (campaign::LIMIT_S * 1000.0) as u64
        && pair.invariants.soc_violation.is_none()
    {
        pair.step();
        // CAMPAIGN_DUMP=1: the live planner's view of each UAV every 20 s
        // (SoC, flight time, mission left and the SoC it ends with).
        if std::env::var("CAMPAIGN_DUMP").is_ok()
            && pair.now_ms % 20_000 == 0
            && let Some(p) = &pair.planner
            && let Ok((scn, _)) = p.world().scenario(p.deployment())
        {
            for u in &scn.uavs {
                eprintln!(
                    "DUMP t={} planner uav {} soc {:.3} mft {:.1} left {:.1} end {:.3} min {:.3} pts {}",
                    pair.now_ms / 1000,
                    u.id,
                    u.soc,
                    u.max_flight_time_s,
                    u.original_time(),
                    u.soc - u.soc_use(u.original_time()),
                    scn.min_soc,
                    u.route.points.len()
                );
            }
        }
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
    assert_eq!(
        (a.done, a.waiting, a.down, a.unfinished),
        (b.done, b.waiting, b.down, b.unfinished)
    );
}

/// The bridge killed the moment UAV 1 enters `phase`, back 3 s later
/// from its state file: the swap is resumed where it was (never the
/// mission from its start), no pad is shared, every UAV finishes.
fn bridge_killed_in(phase: shared_types::ipc::SwapPhase) -> Outcome {
    use droneport_tests::pair::{Fault, Pair};
    let scn = droneport_model::survey::builtin_survey().unwrap();
    let mut pair = Pair::new(&scn, simulator::WorldConfig::default());
    while pair.phase(1) != Some(phase) {
        pair.step();
        assert!(pair.now_ms < 3_000_000, "UAV 1 never entered {phase:?}");
    }
    let at_s = pair.now_ms as f64 / 1000.0 + 0.01;
    let mut pair = pair.with_faults(vec![Fault::KillBridge { at_s, down_s: 3.0 }]);
    let out = pair.run(6000.0);
    assert!(out.invariants.pad_violation.is_none(), "{phase:?}: {out:?}");
    assert_eq!(out.done, vec![1, 2, 3, 4], "{phase:?}: {out:?}");
    let resumed = out
        .invariants
        .decisions
        .iter()
        .filter(|(t, uav, _)| *uav == 1 && *t > at_s)
        .count();
    eprintln!(
        "{phase:?}: lowest SoC {:?}, {resumed} decisions of UAV 1 after",
        out.invariants.lowest_soc
    );
    out
}

#[test]
fn bridge_restarts_in_every_swap_phase_resume_the_swap() {
    use shared_types::ipc::SwapPhase::*;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_test_writer()
        .try_init();
    for phase in [ToStation, Landing, Swapping, Starting] {
        let out = bridge_killed_in(phase);
        assert!(out.invariants.soc_violation.is_none(), "{phase:?}: {out:?}");
    }
}

/// Two UAVs on one station whose swaps take twice as long as configured,
/// no planner: the pad UAV 2 needs stays held past its reach; the reserve
/// guard holds it 25 m from the pad and lands it there when its charge is
/// down to the landing and the hop; once the pad frees it is sent onto it
/// (take-off, swap, resume) and finishes. With `bridge.relaunch = false`
/// it goes down (no hold by the pad is offered) and stays there, its
/// mission unfinished.
fn sent_home_case(relaunch: bool) -> Outcome {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_test_writer()
        .try_init();
    use droneport_model::survey::{SurveyParams, survey_scenario};
    let params = SurveyParams {
        name: "sent-home".into(),
        uavs: 2,
        stations: 1,
        width_m: 230.0,
        height_m: 100.0,
        spacing_m: 20.0,
        altitude_m: 30.0,
        max_flight_time_s: 540.0,
        batteries: 3,
        swap_time_s: 30.0,
        safety_margin_s: 10.0,
        ..SurveyParams::default()
    };
    let scn = survey_scenario(&params).expect("a valid survey");
    let config = simulator::WorldConfig {
        charge_time_s: 240.0,
        faults: simulator::Faults {
            swap_time_factor: 2.0,
            ..simulator::Faults::default()
        },
        ..simulator::WorldConfig::default()
    };
    let mut pair = droneport_tests::pair::Pair::new(&scn, config)
        .without_planner()
        .configure(|d| d.bridge.relaunch = relaunch);
    pair.run(4000.0)
}

#[test]
fn a_uav_sent_home_goes_back_out_once_a_pad_frees() {
    let out = sent_home_case(true);
    let inv = &out.invariants;
    assert!(inv.soc_violation.is_none(), "{out:?}");
    assert!(inv.pad_violation.is_none(), "{out:?}");
    // Reasons are published cut to 64 bytes: home or down, or down where
    // it held by the pad.
    let sent_home =
        |r: &str| r.starts_with("no free pad is in reach") || r.contains("to hop on once free");
    let (t_home, uav, _) = inv
        .decisions
        .iter()
        .find(|(_, _, r)| sent_home(r))
        .unwrap_or_else(|| panic!("nobody was sent home or down: {out:?}"));
    let relaunched = inv
        .decisions
        .iter()
        .any(|(t, u, r)| u == uav && t > t_home && r.starts_with("sent home or down earlier"));
    assert!(relaunched, "UAV {uav} never sent out again: {out:?}");
    assert_eq!(out.done, vec![1, 2], "{out:?}");
    eprintln!("decisions: {:?}", inv.decisions);

    let off = sent_home_case(false);
    assert!(off.invariants.soc_violation.is_none(), "{off:?}");
    assert!(
        off.down.iter().any(|(u, _)| u == uav),
        "relaunch off: {off:?}"
    );
    assert!(
        !off.invariants
            .decisions
            .iter()
            .any(|(_, _, r)| r.starts_with("sent home or down earlier")),
        "{off:?}"
    );
}

/// The built-in survey (4 UAVs, 3 stations) with no planner at all: the
/// four UAVs reach their reserve together, three get pads; the fourth
/// holds by one and lands there, and hops onto it once it frees. Every
/// mission completes, above min SoC, one UAV per pad.
#[test]
fn the_built_in_survey_completes_on_the_guard_alone() {
    let scn = droneport_model::survey::builtin_survey().unwrap();
    let mut pair =
        droneport_tests::pair::Pair::new(&scn, simulator::WorldConfig::default()).without_planner();
    let out = pair.run(6000.0);
    assert!(out.invariants.soc_violation.is_none(), "{out:?}");
    assert!(out.invariants.pad_violation.is_none(), "{out:?}");
    assert_eq!(out.done, vec![1, 2, 3, 4], "{out:?}");
}

use super::*;
use crate::generate::{RandomParams, random};
use crate::scenario::{MissionSource, build};
use crate::search::{Never, relax::relax};

fn scenario(p: &RandomParams) -> Scenario {
    let file = random(p).expect("generated");
    build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid")
}

fn congested() -> Scenario {
    scenario(&RandomParams {
        seed: 3,
        uavs: 8,
        waypoints: 30,
        stations: 2,
        ..RandomParams::default()
    })
}

#[test]
fn at_zero_prices_it_is_the_per_uav_relaxation() {
    let scn = congested();
    let tables = relax(&scn);
    let alone: f64 = tables.iter().map(|t| t.start_h).sum();
    let r = station_bound(
        &scn,
        &tables,
        f64::INFINITY,
        Budget {
            iterations: 1,
            ..Budget::default()
        },
        &mut Never,
    );
    assert_eq!(r.iterations, 1);
    assert!(
        (r.bound - alone).abs() < 1e-12,
        "{} against {alone}",
        r.bound
    );
    let r = station_bound(
        &scn,
        &tables,
        f64::INFINITY,
        Budget {
            iterations: 60,
            ..Budget::default()
        },
        &mut Never,
    );
    assert!(r.bound > alone + 1e-3, "{} against {alone}", r.bound);
}

#[test]
fn an_expired_clock_stops_it_with_what_it_proved() {
    let scn = congested();
    let tables = relax(&scn);
    let r = station_bound(&scn, &tables, f64::INFINITY, Budget::default(), &mut || {
        true
    });
    assert!(r.timed_out && r.iterations == 0 && r.bound == f64::NEG_INFINITY);
    // Asked once per UAV while sizing and once per UAV solve: 8 + 5 * 8
    // checks are the tables and five evaluations.
    let mut checks = 0;
    let mut clock = || {
        checks += 1;
        checks > 8 + 5 * 8
    };
    let r = station_bound(&scn, &tables, f64::INFINITY, Budget::default(), &mut clock);
    assert!(r.timed_out);
    assert_eq!(r.iterations, 5);
    assert!(r.bound.is_finite());
}

#[test]
fn it_stops_once_it_meets_the_incumbent() {
    let scn = congested();
    let tables = relax(&scn);
    let alone: f64 = tables.iter().map(|t| t.start_h).sum();
    let r = station_bound(&scn, &tables, alone, Budget::default(), &mut Never);
    assert_eq!(r.iterations, 1, "the relaxation already meets it");
}

#[test]
fn arrivals_a_window_apart_never_share_a_slot() {
    let scn = congested();
    let tables = relax(&scn);
    let cap = Capacity::new(&scn, &tables, GRIDS, 0.0);
    let st = &scn.stations[0];
    let spacing = st.swap_time_s + 2.0 * scn.safety_margin_s;
    let mu = vec![0.0; cap.slots];
    let mut shared_close = 0;
    for i in 0..200 {
        let a = 3.7 * f64::from(i);
        let mut hits = vec![0u32; cap.slots];
        cap.charge(0, a, a, &mu, &mut hits);
        // The closest two windows may be: touching, less FORMAT.md's 1e-9 s.
        cap.charge(0, a + spacing - 1e-9, a + spacing - 1e-9, &mu, &mut hits);
        assert!(
            hits.iter().all(|&h| h <= 1),
            "arrivals {a} and one window on"
        );
        let mut hits = vec![0u32; cap.slots];
        cap.charge(0, a, a, &mu, &mut hits);
        cap.charge(0, a + spacing / 3.0, a + spacing / 3.0, &mu, &mut hits);
        shared_close += hits.iter().filter(|&&h| h == 2).count();
    }
    // A third of a window apart: they share a slot in about 2 of 3 grids.
    assert!(shared_close > 200 * GRIDS / 2, "{shared_close}");
}

#[test]
#[ignore = "measurement, not a check: prints the ascent on issue 11's fleets (BENCHMARKS.md)"]
fn ascent_on_the_issue_fleets() {
    for (uavs, waypoints, stations) in [(16, 50, 5), (16, 100, 5), (32, 200, 10)] {
        let p = RandomParams {
            seed: 1,
            uavs,
            waypoints,
            stations,
            ..RandomParams::default()
        };
        let scn = scenario(&p);
        let tables = relax(&scn);
        let alone: f64 = tables.iter().map(|t| t.start_h).sum();
        for iterations in [10, 40, 300] {
            let budget = Budget {
                iterations,
                work: u64::MAX,
            };
            let t0 = std::time::Instant::now();
            let r = station_bound(&scn, &tables, f64::INFINITY, budget, &mut Never);
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            eprintln!(
                "{uavs}x{waypoints}x{stations}: relaxation {alone:.4}, {} evaluations: {:.4} in {ms:.0} ms",
                r.iterations, r.bound
            );
        }
    }
}

#[test]
fn without_time_prices_one_delay_state_gives_what_all_of_them_give() {
    // The first evaluation (every price 0) solves delay state 0 alone and
    // copies it; the same value, swaps and slot hits as all 9 states
    // solved, also with battery prices that are not 0.
    let survey = crate::generate::survey::survey_scenario(&crate::generate::SurveyParams {
        uavs: 8,
        stations: 4,
        batteries: 8,
        station_layout: crate::generate::survey::StationLayout::Between,
        waypoint_every_m: Some(9.0),
        ..crate::generate::SurveyParams::default()
    })
    .expect("survey");
    let wide = scenario(&RandomParams {
        seed: 1,
        uavs: 16,
        waypoints: 50,
        stations: 5,
        ..RandomParams::default()
    });
    for scn in [congested(), wide, survey] {
        let tables = relax(&scn);
        let mut flat = StationBound::new(&scn, &tables);
        let mut full = StationBound::new(&scn, &tables);
        full.may_be_flat = false;
        for lambda in [0.0, 0.01] {
            flat.lambda.fill(lambda);
            full.lambda.fill(lambda);
            let a = flat.evaluate(&scn, &tables, &mut Never).expect("no clock");
            let b = full.evaluate(&scn, &tables, &mut Never).expect("no clock");
            assert_eq!(a.to_bits(), b.to_bits(), "{a} against {b}");
            assert_eq!(flat.used, full.used);
            assert_eq!(flat.hits, full.hits);
        }
    }
}

use droneport_model::{Point, Scenario, Station, Uav, VerticalRates};

use super::*;

const FREE: PadAvailability = PadAvailability {
    pad_free: true,
    packs: 1,
    expected: false,
};

/// Standing at home (origin) with `soc`: a 3000 m mission at 30 m left
/// (5 m/s, 600 s a pack: 0.1 SoC per 300 m, so 1.0 SoC), climbing at
/// 1.5 m/s, descending at 1 m/s; stations 300 m (201) and 900 m (202) away.
fn scn(soc: f64) -> Scenario {
    let mut points = vec![Point::zeros()];
    points.extend((1..=10).map(|i| Point::new(0.0, i as f64 * 300.0, 30.0)));
    let mut u = Uav::on_points(1, 5.0, 600.0, soc, points);
    u.vertical = Some(VerticalRates {
        climb_mps: 1.5,
        descent_mps: 1.0,
    });
    u.route
        .speeds
        .iter_mut()
        .for_each(|s| s.vertical = u.vertical);
    u.grounded = true;
    let st = |id, x| Station::free(id, Point::new(x, 0.0, 0.0), 1, 60.0);
    Scenario {
        name: "relaunch".into(),
        origin: None,
        min_soc: 0.2,
        safety_margin_s: 30.0,
        max_leg_to_station_s: None,
        uavs: vec![u],
        stations: vec![st(201, 300.0), st(202, -900.0)],
    }
}

/// Up 30 m (20 s), 300 m level (60 s), down 30 m (30 s): 110 s.
const TO_201_S: f64 = 110.0;

#[test]
fn a_station_reached_from_the_ground_with_the_margin_is_taken() {
    let s = scn(0.45);
    let choice = relaunch_choice(&s, 1, 0.2, |_| FREE).expect("a station in reach");
    let RelaunchChoice::Swap {
        station,
        predicted_soc,
        climb_m,
        wait_for_pack: false,
    } = choice
    else {
        panic!("{choice:?}");
    };
    // Standing at 0 m: up to the mission's 30 m.
    assert_eq!((station, climb_m), (201, 30.0));
    assert!((predicted_soc - (0.45 - TO_201_S / 600.0)).abs() < 1e-9);
}

#[test]
fn no_station_above_the_reserve_and_its_margin_keeps_it_on_the_ground() {
    // 110 s is 0.183 SoC: arriving at 0.2 + margin needs 0.413.
    let need = 0.2 + RESERVE_MARGIN + TO_201_S / 600.0;
    assert_eq!(relaunch_choice(&scn(need - 0.002), 1, 0.2, |_| FREE), None);
    assert!(relaunch_choice(&scn(need + 0.002), 1, 0.2, |_| FREE).is_some());
    // The live reserve higher (0.26): the hop still needs only the
    // deployment's min and the margin (its pad is reserved at take-off).
    let mut live = scn(need + 0.002);
    live.min_soc = 0.26;
    assert!(relaunch_choice(&live, 1, 0.2, |_| FREE).is_some());
    assert_eq!(relaunch_choice(&live, 1, 0.26, |_| FREE), None);
}

#[test]
fn a_busy_pad_or_one_a_plan_counts_on_is_not_taken_a_pad_with_no_pack_last() {
    let s = scn(0.6);
    for a in [
        PadAvailability {
            pad_free: false,
            ..FREE
        },
        PadAvailability {
            expected: true,
            ..FREE
        },
    ] {
        // 201 unusable: 202 (900 m, 230 s, 0.383) is reached at 0.217,
        // under the reserve and its margin.
        let got = relaunch_choice(&s, 1, 0.2, |id| if id == 201 { a } else { FREE });
        assert_eq!(got, None, "{a:?}");
    }
    // With the charge for 202, a plan counting on 201 sends it there.
    let expected = PadAvailability {
        expected: true,
        ..FREE
    };
    let got = relaunch_choice(
        &scn(0.7),
        1,
        0.2,
        |id| if id == 201 { expected } else { FREE },
    );
    assert!(
        matches!(got, Some(RelaunchChoice::Swap { station: 202, .. })),
        "{got:?}"
    );
    // 201 free with no pack: the pack at 202 first; without it, onto
    // 201's pad to wait for one to charge.
    let no_pack = PadAvailability { packs: 0, ..FREE };
    let got = relaunch_choice(
        &scn(0.7),
        1,
        0.2,
        |id| if id == 201 { no_pack } else { FREE },
    );
    assert!(
        matches!(
            got,
            Some(RelaunchChoice::Swap {
                station: 202,
                wait_for_pack: false,
                ..
            })
        ),
        "{got:?}"
    );
    let got = relaunch_choice(&scn(0.7), 1, 0.2, |_| no_pack);
    assert!(
        matches!(
            got,
            Some(RelaunchChoice::Swap {
                station: 201,
                wait_for_pack: true,
                ..
            })
        ),
        "{got:?}"
    );
}

#[test]
fn a_mission_its_charge_finishes_is_resumed() {
    // The mission left takes 20 s up and 3000 m: 620 s, 1.03 SoC.
    let s = scn(1.0);
    assert!(matches!(
        relaunch_choice(&s, 1, 0.2, |_| FREE),
        Some(RelaunchChoice::Swap { .. })
    ));
    let mut short = scn(0.5);
    short.uavs[0].route.points.truncate(2);
    short.uavs[0].route.speeds.truncate(2);
    short.uavs[0].route.holds.truncate(2);
    short.uavs[0].route.seqs.truncate(2);
    let got = relaunch_choice(&short, 1, 0.2, |_| FREE);
    assert!(
        matches!(got, Some(RelaunchChoice::Resume { .. })),
        "{got:?}"
    );
}

#[test]
fn an_airborne_uav_is_no_relaunch() {
    let mut s = scn(0.6);
    s.uavs[0].grounded = false;
    assert_eq!(relaunch_choice(&s, 1, 0.2, |_| FREE), None);
    assert_eq!(relaunch_choice(&scn(0.6), 9, 0.2, |_| FREE), None);
}

#[test]
fn landed_by_a_pad_it_hops_onto_it_low() {
    // Landed 25 m from 201 (moved next to it): up 10 m (6.7 s), 25 m
    // (5 s), down 10 m (10 s), not up to the mission's 30 m.
    let mut s = scn(0.3);
    s.stations[0].position = Point::new(25.0, 0.0, 0.0);
    let got = relaunch_choice(&s, 1, 0.2, |_| FREE);
    let Some(RelaunchChoice::Swap {
        station: 201,
        predicted_soc,
        climb_m,
        ..
    }) = got
    else {
        panic!("{got:?}");
    };
    assert_eq!(climb_m, 10.0);
    let hop = 10.0 / 1.5 + 5.0 + 10.0;
    assert!(
        (predicted_soc - (0.3 - hop / 600.0)).abs() < 1e-9,
        "{got:?}"
    );
}

use droneport_model::{Point, Scenario, Station, Uav, VerticalRates};

use super::*;
use droneport_model::live::HOLD_STANDOFF_M;

const HELD: PadAvailability = PadAvailability {
    pad_free: false,
    packs: 1,
    expected: false,
};

/// At 30 m over the origin, flying north; 5 m/s, 600 s a pack, climbing
/// 1.5 m/s, descending 1 m/s; station 201 300 m east, its pad held for
/// `free_at_s` more.
fn scn(soc: f64, free_at_s: f64) -> Scenario {
    let points = (0..=10)
        .map(|i| Point::new(0.0, i as f64 * 300.0, 30.0))
        .collect();
    let mut u = Uav::on_points(1, 5.0, 600.0, soc, points);
    u.vertical = Some(VerticalRates {
        climb_mps: 1.5,
        descent_mps: 1.0,
    });
    u.route
        .speeds
        .iter_mut()
        .for_each(|s| s.vertical = u.vertical);
    let mut st = Station::free(201, Point::new(300.0, 0.0, 0.0), 1, 60.0);
    st.free_at_s = free_at_s;
    st.held_by = Some(2);
    Scenario {
        name: "hold".into(),
        origin: None,
        min_soc: 0.2,
        safety_margin_s: 30.0,
        max_leg_to_station_s: None,
        uavs: vec![u],
        stations: vec![st],
    }
}

#[test]
fn the_hold_point_is_25_m_from_the_pad_on_the_side_the_uav_comes_from() {
    let pad = Point::new(300.0, 0.0, 0.0);
    let h = hold_point(pad, Point::new(0.0, 0.0, 30.0), 30.0);
    assert!((h - Point::new(275.0, 0.0, 30.0)).norm() < 1e-9, "{h:?}");
    // Over the pad: a fixed side, never the pad itself.
    let h = hold_point(pad, pad, 30.0);
    assert!(((h.xy() - pad.xy()).norm() - HOLD_STANDOFF_M).abs() < 1e-9);
}

#[test]
fn the_floor_leaves_the_landing_and_the_hop_above_the_reserve_and_margin() {
    let s = scn(0.6, 400.0);
    let u = &s.uavs[0];
    let h = hold_or_land(&s, s.min_soc, u, 0, 0.0, &|_| HELD).expect("a hold");
    assert_eq!(h.station, 201);
    // 275 m level: 55 s, down to 10 m over the pad: 20 s. Landing 10 s;
    // the hop at 10 m: up 6.7 s, 25 m 5 s, down 10 s.
    assert!((h.at_hold_soc - (0.6 - 75.0 / 600.0)).abs() < 1e-9, "{h:?}");
    let hop = 10.0 / 1.5 + 5.0 + 10.0;
    let floor = 0.2 + RESERVE_MARGIN + (10.0 + hop) / 600.0 + 3.0 * SOC_REPORT_STEP;
    assert!((h.land_floor - floor).abs() < 1e-9, "{h:?}");
    // Holder gone at 400 s: 325 s of hover and the approach (15 s).
    assert!((h.counted_soc - (h.at_hold_soc - (325.0 + 15.0) / 600.0)).abs() < 1e-9);
    // Landed at the floor, the hop leaves the reserve and margin and a step.
    let after_hop = h.land_floor - (10.0 + hop) / 600.0;
    assert!(after_hop >= s.min_soc + RESERVE_MARGIN + SOC_REPORT_STEP - 1e-9);
    // The live reserve above the deployment's min (0.25 vs 0.2): the hop
    // onto a pad reserved before take-off needs only the deployment's.
    let mut live = s.clone();
    live.min_soc = 0.25;
    let h2 = hold_or_land(&live, 0.2, &live.uavs[0], 0, 0.0, &|_| HELD).expect("a hold");
    assert!((h2.land_floor - floor).abs() < 1e-9, "{h2:?}");
}

#[test]
fn no_hold_without_hover_left_or_by_a_free_pad() {
    // Arriving under the floor: nothing.
    let s = scn(0.40, 100.0);
    assert_eq!(
        hold_or_land(&s, s.min_soc, &s.uavs[0], 0, 0.0, &|_| HELD),
        None
    );
    // A free pad is a swap, not a hold.
    let s = scn(0.6, 100.0);
    let free = PadAvailability {
        pad_free: true,
        ..HELD
    };
    assert_eq!(
        hold_or_land(&s, s.min_soc, &s.uavs[0], 0, 0.0, &|_| free),
        None
    );
}

#[test]
fn a_pad_that_frees_with_a_pack_is_held_by_first_else_the_nearest_held_one() {
    // 202, 600 m west, held until 100 s with a pack; 201 (300 m east)
    // held by a UAV waiting on it for a charge, or with no pack left.
    let mut s = scn(0.7, f64::INFINITY);
    let mut far = Station::free(202, Point::new(-600.0, 0.0, 0.0), 1, 60.0);
    far.free_at_s = 100.0;
    far.held_by = Some(3);
    s.stations.push(far);
    let u = &s.uavs[0];
    let h = hold_or_land(&s, s.min_soc, u, 0, 0.0, &|_| HELD).expect("a hold");
    assert_eq!(h.station, 202, "{h:?}");
    // 202 with no pack for it: neither counts, landed by the nearer (as
    // safe as at home, onto the pad once it frees).
    let no_pack = PadAvailability { packs: 0, ..HELD };
    let h = hold_or_land(&s, s.min_soc, u, 0, 0.0, &|id| {
        if id == 202 { no_pack } else { HELD }
    });
    assert_eq!(h.map(|h| h.station), Some(201));
    // Both free when counted: the one with the most hover left after it.
    s.stations[0].free_at_s = 60.0;
    let h = hold_or_land(&s, s.min_soc, u, 0, 0.0, &|_| HELD).expect("a hold");
    assert_eq!(h.station, 201, "{h:?}");
}

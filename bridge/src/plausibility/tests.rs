//! The gate's limits, both ways: what is believed and what is not.

use super::*;

const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 350.0];
/// About 1 m of latitude, degrees.
const M: f64 = 1.0 / 111_195.0;

fn gate() -> VehicleGate {
    VehicleGate::new(Limits::around(ORIGIN))
}

#[test]
fn positions_out_of_range_far_away_or_out_of_the_altitude_band_are_refused() {
    let mut g = gate();
    let (lat, lon, alt) = (ORIGIN[0], ORIGIN[1], ORIGIN[2]);
    let r = g.position(0, 175.0, lon, alt, 0.0).unwrap_err();
    assert_eq!((r.field, r.value), (Field::Position, 175.0));
    assert_eq!(
        g.position(0, lat, 181.0, alt, 0.0).unwrap_err().field,
        Field::Position
    );
    // 1000 km away (about 9 degrees of latitude), and just beyond 50 km.
    let r = g.position(0, lat + 9.0, lon, alt, 0.0).unwrap_err();
    assert!(r.reason.contains("max_distance_m"), "{}", r.reason);
    g.position(0, lat + 50_100.0 * M, lon, alt, 0.0)
        .unwrap_err();
    let r = g.position(0, lat, lon, alt + 2500.0, 2500.0).unwrap_err();
    assert_eq!(r.field, Field::Altitude);
    g.position(0, lat, lon, alt, -800.0).unwrap_err();
    // Believed: the site, and 49 km out.
    g.position(0, lat, lon, alt + 30.0, 30.0).unwrap();
    let mut far = gate();
    far.position(0, lat + 49_000.0 * M, lon, alt, 0.0).unwrap();
}

#[test]
fn a_station_extends_the_radius() {
    let mut d = droneport_model::deployment::Deployment::for_scenario(
        &droneport_model::survey::builtin_survey().unwrap(),
        14540,
        14600,
    )
    .unwrap();
    d.stations[0].position = [d.origin[0] + 80_000.0 * M, d.origin[1], 0.0];
    let mut g = VehicleGate::new(Limits::of(&d, 1.0));
    g.position(
        0,
        d.origin[0] + 120_000.0 * M,
        d.origin[1],
        d.origin[2],
        0.0,
    )
    .unwrap();
    g.position(
        0,
        d.origin[0] + 140_000.0 * M,
        d.origin[1],
        d.origin[2],
        0.0,
    )
    .unwrap_err();
}

#[test]
fn a_position_moving_faster_than_a_multicopter_is_refused_until_the_reference_lapses() {
    let mut g = gate();
    let (lat, lon, alt) = (ORIGIN[0], ORIGIN[1], ORIGIN[2] + 30.0);
    g.position(0, lat, lon, alt, 30.0).unwrap();
    // 20 m/s for 1 s: believed; 500 m in 100 ms: not.
    g.position(1000, lat + 20.0 * M, lon, alt, 30.0).unwrap();
    let r = g
        .position(1100, lat + 520.0 * M, lon, alt, 30.0)
        .unwrap_err();
    assert_eq!(r.field, Field::Speed);
    // The real track goes on from the last believed position.
    g.position(1200, lat + 24.0 * M, lon, alt, 30.0).unwrap();
    // A climb of 50 m in 200 ms: not believed.
    let r = g
        .position(1400, lat + 24.0 * M, lon, alt + 50.0, 80.0)
        .unwrap_err();
    assert_eq!(r.field, Field::Speed);
    // Nothing believed for longer than POSITION_STALE_MS: the next
    // position in range is (the vehicle may have flown on meanwhile).
    g.position(
        1200 + POSITION_STALE_MS + 1,
        lat + 900.0 * M,
        lon,
        alt,
        30.0,
    )
    .unwrap();
}

#[test]
fn speed_limits_scale_with_the_time_scale() {
    let d = droneport_model::deployment::Deployment::for_scenario(
        &droneport_model::survey::builtin_survey().unwrap(),
        14540,
        14600,
    )
    .unwrap();
    let (lat, lon, alt) = (d.origin[0], d.origin[1], d.origin[2]);
    // 300 m in one wall second is 5 m/s of a simulator at 60x.
    let mut g = VehicleGate::new(Limits::of(&d, 60.0));
    g.position(0, lat, lon, alt, 0.0).unwrap();
    g.position(1000, lat + 300.0 * M, lon, alt, 0.0).unwrap();
    let mut g = VehicleGate::new(Limits::of(&d, 1.0));
    g.position(0, lat, lon, alt, 0.0).unwrap();
    g.position(1000, lat + 300.0 * M, lon, alt, 0.0)
        .unwrap_err();
}

#[test]
fn soc_out_of_range_rising_in_flight_or_dropping_at_once_is_refused() {
    let mut g = gate();
    assert_eq!(g.soc(0, 101, false).unwrap_err().field, Field::Soc);
    g.soc(0, -5, false).unwrap_err();
    g.soc(0, -1, false).unwrap();
    g.soc(0, 80, false).unwrap();
    // Armed: down is believed, up beyond the 1 % step is not.
    g.soc(2000, 78, true).unwrap();
    g.soc(4000, 79, true).unwrap();
    let r = g.soc(6000, 95, true).unwrap_err();
    assert!(r.reason.contains("lowest since arming"), "{}", r.reason);
    g.soc(6500, 80, true).unwrap_err();
    // A spoofed drop to 3 % (the failsafe-landing attack): refused ...
    let r = g.soc(8000, 3, true).unwrap_err();
    assert!(r.reason.contains("dropped"), "{}", r.reason);
    // ... sag under load (10 %) is believed.
    g.soc(10_000, 69, true).unwrap();
    // Disarmed on the ground a rise is believed (a swap, SITL's refill).
    g.soc(12_000, 100, false).unwrap();
    // A drop on the pad from 100 % to 3 %: refused ...
    g.soc(14_000, 3, false).unwrap_err();
    // ... until no SoC was believed for SOC_STALE_MS (a depleted pack
    // put in is believed after that long).
    g.soc(12_000 + SOC_STALE_MS + 1, 3, false).unwrap();
}

#[test]
fn mission_seq_beyond_the_mission_and_one_off_mission_changes_are_refused() {
    let mut g = gate();
    // The first mission reported is believed at once.
    g.mission_current(0, 10, 7, None, None).unwrap();
    let key = Some((7, 10));
    g.mission_current(9, 10, 7, key, None).unwrap();
    let r = g.mission_current(10, 10, 7, key, None).unwrap_err();
    assert_eq!((r.field, r.value), (Field::MissionSeq, 10.0));
    g.mission_current(3, u16::MAX, 0, key, None).unwrap_err();
    // No count reported: against the held mission.
    g.mission_current(12, 0, 0, key, Some(10)).unwrap_err();
    g.mission_current(9, 0, 0, key, Some(10)).unwrap();
    // Garbage with a new (id, count) each time: never believed.
    for (i, id) in [(3, 991), (5, 1234), (1, 77)] {
        let r = g.mission_current(i, 40, id, key, None).unwrap_err();
        assert_eq!(r.field, Field::MissionChange);
        g.mission_current(4, 10, 7, key, None).unwrap();
    }
    // A real change (an upload) says so in every report: believed at the
    // second.
    g.mission_current(0, 12, 8, key, None).unwrap_err();
    g.mission_current(0, 12, 8, key, None).unwrap();
    // MISSION_ITEM_REACHED beyond the count.
    g.reached(12, Some(12)).unwrap_err();
    g.reached(11, Some(12)).unwrap();
    g.reached(500, None).unwrap();
}

#[test]
fn slot_reports_out_of_range_emptied_without_a_uav_or_charging_too_fast_are_refused() {
    let l = Limits::around(ORIGIN);
    let at = |pct, at| Some(SlotSample { pct, at });
    assert_eq!(l.slot(0, 3, 16, 100, None, false), Ok(100));
    assert_eq!(l.slot(0, 3, 16, -1, None, false), Ok(0), "unknown: 0");
    l.slot(0, 16, 16, 100, None, false).unwrap_err();
    l.slot(0, 3, 16, 101, None, false).unwrap_err();
    l.slot(0, 3, 16, -2, None, false).unwrap_err();
    // Slots at 0 % with no UAV on the pad: refused; in a swap: believed.
    let r = l.slot(1000, 0, 16, 0, at(100, 0), false).unwrap_err();
    assert_eq!((r.field, r.value), (Field::SlotCharge, 0.0));
    assert_eq!(l.slot(1000, 0, 16, 0, at(100, 0), true), Ok(0));
    assert_eq!(l.slot(1000, 0, 16, 99, at(100, 0), false), Ok(99));
    // Charging: 1 %/s and the 2 % step; not 30 % in a second.
    assert_eq!(l.slot(1000, 0, 16, 43, at(40, 0), false), Ok(43));
    l.slot(1000, 0, 16, 70, at(40, 0), false).unwrap_err();
    // A slot that was silent (empty) takes any charge.
    assert_eq!(l.slot(1000, 0, 16, 100, None, false), Ok(100));
}

#[test]
fn rejections_are_counted_per_field() {
    let mut log = RejectLog::default();
    let r = Rejection::new(Field::Soc, 1.5, "test");
    for t in [0, 10, WARN_PERIOD_MS + 1] {
        log.record(t, Source::Uav(1), &r);
    }
    log.record(
        5,
        Source::Station(201),
        &Rejection::new(Field::SlotCharge, 0.0, "x"),
    );
    assert_eq!(log.counts().get(Field::Soc), 3);
    assert_eq!(log.counts().total(), 4);
    assert_eq!(
        log.counts().to_string(),
        "position=0 altitude=0 speed=0 home=0 soc=3 mission_seq=0 mission_change=0 slot_charge=1"
    );
}

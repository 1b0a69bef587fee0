//! The bridge core fed with spoofed frames among real ones, over the real
//! framing: implausible samples are never published, plausible ones are,
//! and the drops are counted.

use super::*;
use crate::link::decode_datagram;
use crate::plausibility::Field;
use mavlink::dialects::common::*;

/// About 1 m of latitude, degrees.
const M: f64 = 1.0 / 111_195.0;

fn bridge() -> Bridge {
    let scn = droneport_model::survey::builtin_survey().unwrap();
    let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
    let opts = BridgeOptions {
        local: Peer {
            system_id: 191,
            component_id: 191,
        },
        charged_pct: 95,
        start_missions: false,
        time_scale: 1.0,
        execute: true,
    };
    Bridge::new(d, opts).unwrap()
}

fn feed(b: &mut Bridge, now: Millis, sysid: u8, msg: MavMessage) {
    let bytes = droneport_mav::encode(sysid, 1, 0, &msg);
    for f in decode_datagram(&bytes) {
        b.handle_frame(now, &f);
    }
}

fn slot(b: &mut Bridge, now: Millis, station: u8, slot: u8, pct: i8) {
    let d = BATTERY_STATUS_DATA {
        id: slot,
        battery_remaining: pct,
        charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        ..Default::default()
    };
    let bytes = droneport_mav::station::encode_station_battery(station, 1, 0, &d);
    for f in decode_datagram(&bytes) {
        b.handle_frame(now, &f);
    }
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0304_0000,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

fn position(lat: f64, lon: f64, alt_amsl: f64) -> MavMessage {
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        lat: (lat * 1e7).round() as i32,
        lon: (lon * 1e7).round() as i32,
        alt: (alt_amsl * 1000.0) as i32,
        ..Default::default()
    })
}

fn battery(pct: i8) -> MavMessage {
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        id: 0,
        battery_remaining: pct,
        ..Default::default()
    })
}

fn current(seq: u16, total: u16, id: u32) -> MavMessage {
    MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
        seq,
        total,
        mission_id: id,
        ..Default::default()
    })
}

/// Every vehicle and station state published so far.
fn published(b: &mut Bridge) -> (Vec<VehicleState>, Vec<StationState>) {
    let (mut v, mut s) = (Vec::new(), Vec::new());
    while let Some(p) = b.poll_publish() {
        match p {
            Publication::Vehicle(x) => v.push(x),
            Publication::Station(x) => s.push(x),
            _ => {}
        }
    }
    (v, s)
}

#[test]
fn spoofed_vehicle_samples_are_never_published_and_real_ones_are() {
    let mut b = bridge();
    let [lat, lon, alt] = b.deployment().origin;
    feed(&mut b, 0, 1, heartbeat());
    feed(&mut b, 0, 1, position(lat, lon, alt));
    feed(&mut b, 0, 1, battery(80));
    feed(&mut b, 0, 1, current(0, 10, 5));
    // The spoofer, with UAV 1's system id: latitude 175, 1000 km away,
    // 500 m off in 100 ms, 3 km up, a SoC of 3 % and one of 100 %
    // (armed), garbage MISSION_CURRENT.
    feed(&mut b, 100, 1, position(175.0, lon, alt));
    feed(&mut b, 200, 1, position(lat + 9.0, lon, alt));
    feed(&mut b, 300, 1, position(lat + 500.0 * M, lon, alt));
    feed(&mut b, 400, 1, position(lat, lon, alt + 3000.0));
    feed(&mut b, 500, 1, battery(3));
    feed(&mut b, 600, 1, current(900, 10, 5));
    for (i, id) in [(3u16, 991u32), (5, 1234), (1, 77)] {
        feed(&mut b, 700, 1, current(i, 40, id));
        feed(&mut b, 700, 1, current(0, 10, 5));
    }
    // The real vehicle goes on: 3 m north, 79 %.
    feed(&mut b, 1000, 1, position(lat + 3.0 * M, lon, alt));
    feed(&mut b, 1000, 1, battery(79));
    b.handle_timeout(1000);
    let (states, _) = published(&mut b);
    let uav1: Vec<_> = states.iter().filter(|s| s.sysid == 1).collect();
    assert!(!uav1.is_empty());
    for s in &uav1 {
        if s.lat_deg.is_finite() {
            assert!((s.lat_deg - lat).abs() < 10.0 * M, "{s:?}");
            assert!((s.alt_amsl_m - alt).abs() < 1.0, "{s:?}");
        }
        if s.soc.is_finite() {
            assert!(s.soc >= 0.79 - 1e-6, "{s:?}");
        }
        assert!(s.mission_seq < 10, "{s:?}");
    }
    let last = uav1.last().unwrap();
    assert!((last.lat_deg - (lat + 3.0 * M)).abs() < 1e-7, "believed");
    assert!((last.soc - 0.79).abs() < 1e-6, "believed");
    let r = b.rejections();
    assert_eq!(r.get(Field::Position), 2);
    assert_eq!(r.get(Field::Speed), 1);
    assert_eq!(r.get(Field::Altitude), 1);
    assert_eq!(r.get(Field::Soc), 1);
    assert_eq!(r.get(Field::MissionSeq), 1);
    assert_eq!(r.get(Field::MissionChange), 3);
    // The garbage started no download beyond the first one: the only
    // MISSION_REQUEST_LIST sent is that of first sight.
    let mut lists = 0;
    while let Some(t) = b.poll_transmit() {
        if matches!(
            t,
            Transmit::To {
                msg: MavMessage::MISSION_REQUEST_LIST(_),
                ..
            }
        ) {
            lists += 1;
        }
    }
    assert_eq!(lists, 1);

    // Armed, in the air: a rising SoC is refused, falling is believed.
    let mut hb = heartbeat();
    if let MavMessage::HEARTBEAT(d) = &mut hb {
        d.base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    feed(&mut b, 2000, 1, hb);
    feed(&mut b, 2000, 1, battery(100));
    feed(&mut b, 4000, 1, battery(78));
    b.handle_timeout(4000);
    let (states, _) = published(&mut b);
    assert!(
        states
            .iter()
            .filter(|s| s.sysid == 1)
            .all(|s| s.soc <= 0.79 + 1e-6),
        "{states:?}"
    );
    assert!((b.vehicle(1).unwrap().current().soc - 0.78).abs() < 1e-6);
    assert_eq!(b.rejections().get(Field::Soc), 2);
}

#[test]
fn spoofed_station_slots_are_never_published() {
    let mut b = bridge();
    let st = b.deployment().stations[0].sysid;
    for t in [0, 900, 1800] {
        slot(&mut b, t, st, 0, 100);
        slot(&mut b, t, st, 1, 100);
    }
    // Slots at 0 % with no UAV on the pad, and one at 120 %.
    slot(&mut b, 1900, st, 0, 0);
    slot(&mut b, 1900, st, 1, 0);
    slot(&mut b, 1950, st, 2, 120);
    slot(&mut b, 2700, st, 0, 100);
    slot(&mut b, 2700, st, 1, 99);
    b.handle_timeout(2700);
    let (_, stations) = published(&mut b);
    let ours: Vec<_> = stations.iter().filter(|s| s.sysid == st).collect();
    assert!(!ours.is_empty());
    for s in &ours {
        // Only the real 100 % and 99 % were ever published.
        assert!(s.batteries().all(|c| c >= 99), "{s:?}");
        assert!(s.slots <= 2, "{s:?}");
    }
    assert_eq!(ours.last().unwrap().charged, 2);
    assert_eq!(b.station(st).unwrap().current().slot_charge_pct[1], 99);
    assert_eq!(b.rejections().get(Field::SlotCharge), 3);
}

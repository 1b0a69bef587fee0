use super::*;

pub(super) const GCS: (u8, u8) = (255, 190);
const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 300.0];

/// A vehicle for the tests of the flight rules: PX4's acceleration and
/// jerk set out of reach (MPC_ACC_HOR, MPC_JERK_AUTO), so it flies the
/// model's constant speeds and each leg takes exactly the model's time.
/// PX4's speed profile itself: [`px4_vehicle`] and `cornering.rs`.
pub(super) fn vehicle() -> Vehicle {
    let mut v = px4_vehicle();
    v.px4_params[Param::MpcAccHor] = 1e9;
    v.px4_params[Param::MpcJerkAuto] = 1e24;
    v
}

/// A vehicle with PX4's default speed profile.
pub(super) fn px4_vehicle() -> Vehicle {
    let frame = EnuFrame::new(ORIGIN);
    Vehicle::new(
        1,
        frame,
        ORIGIN[2],
        Point::zeros(),
        FlightParams::at_speed(5.0),
        600.0,
        1.0,
    )
}

pub(super) fn hb() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    })
}

pub(super) fn long(command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

pub(super) fn ack_result(out: &[MavMessage]) -> Option<MavResult> {
    out.iter().find_map(|m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    })
}

/// A MISSION_ITEM_INT at local point (east, north) with altitude above home.
pub(super) fn wp(
    seq: u16,
    command: MavCmd,
    east: f64,
    north: f64,
    alt: f32,
) -> MISSION_ITEM_INT_DATA {
    let g = EnuFrame::new(ORIGIN).to_geodetic(&Point::new(east, north, 0.0));
    MISSION_ITEM_INT_DATA {
        x: deg_e7(g[0]),
        y: deg_e7(g[1]),
        z: alt,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..Default::default()
    }
}

pub(super) fn non_positional(seq: u16, command: MavCmd, p1: f32) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: p1,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_MISSION,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..Default::default()
    }
}

/// Takeoff to 10 m, east 50 m, set camera distance, north 50 m, RTL.
pub(super) fn short_mission() -> Vec<MISSION_ITEM_INT_DATA> {
    vec![
        wp(0, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0),
        wp(1, MavCmd::MAV_CMD_NAV_WAYPOINT, 50.0, 0.0, 10.0),
        non_positional(2, MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_DIST, 25.0),
        wp(3, MavCmd::MAV_CMD_NAV_WAYPOINT, 50.0, 50.0, 10.0),
        non_positional(4, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0),
    ]
}

/// Uploads like a GCS, answering whatever the vehicle requests; returns the
/// final MISSION_ACK and the request kinds seen (true = MISSION_REQUEST_INT).
pub(super) fn upload(
    v: &mut Vehicle,
    items: &[MISSION_ITEM_INT_DATA],
    now: f64,
) -> (MISSION_ACK_DATA, Vec<(bool, u16)>) {
    let mut requests = Vec::new();
    let mut pending = v.handle(
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        }),
        GCS,
        now,
    );
    for _ in 0..1000 {
        let mut next = Vec::new();
        for m in pending {
            match m {
                MavMessage::MISSION_REQUEST(r) => {
                    requests.push((false, r.seq));
                    next.extend(v.handle(
                        &MavMessage::MISSION_ITEM_INT(items[r.seq as usize].clone()),
                        GCS,
                        now,
                    ));
                }
                MavMessage::MISSION_REQUEST_INT(r) => {
                    requests.push((true, r.seq));
                    next.extend(v.handle(
                        &MavMessage::MISSION_ITEM_INT(items[r.seq as usize].clone()),
                        GCS,
                        now,
                    ));
                }
                MavMessage::MISSION_ACK(a) => return (a, requests),
                _ => {}
            }
        }
        pending = next;
    }
    panic!("upload did not finish");
}

/// Steps `secs` at `dt`, a GCS heartbeat every second; returns all output.
pub(super) fn run(v: &mut Vehicle, t0: f64, secs: f64, dt: f64) -> (f64, Vec<MavMessage>) {
    let mut out = Vec::new();
    let n = (secs / dt).round() as usize;
    let mut t = t0;
    for i in 0..n {
        if i % (1.0 / dt).round() as usize == 0 {
            v.handle(&hb(), GCS, t);
        }
        t = t0 + (i + 1) as f64 * dt;
        out.extend(v.step(dt, t));
    }
    (t, out)
}

pub(super) fn reached(out: &[MavMessage]) -> Vec<u16> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::MISSION_ITEM_REACHED(r) => Some(r.seq),
            _ => None,
        })
        .collect()
}

/// PX4 2026 pulls every item with MISSION_REQUEST_INT, seq 0 included, on
/// a fresh link too (and again after a power cycle).
#[test]
fn upload_requests_int_from_seq_0() {
    let mut v = vehicle();
    let items = short_mission();
    let (ack, reqs) = upload(&mut v, &items, 0.0);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_ne!(ack.opaque_id, 0);
    assert_eq!(
        reqs,
        (0..5).map(|k| (true, k)).collect::<Vec<_>>(),
        "MISSION_REQUEST_INT from seq 0"
    );
    assert_eq!(v.mission().len(), 5);
    let (_, reqs) = upload(&mut v, &items, 1.0);
    assert_eq!(reqs[0], (true, 0));
    // Same mission, same opaque id.
    assert_eq!(v.mission_id(), ack.opaque_id);
    v.swap_battery(1.0, true);
    let (_, reqs) = upload(&mut v, &items, 2.0);
    assert_eq!(reqs[0], (true, 0), "after a power cycle too");
}

/// An uploader that answers MISSION_REQUEST_INT with MISSION_ACK
/// MAV_MISSION_UNSUPPORTED is served with the legacy MISSION_REQUEST, as
/// PX4 does (and a cancelling ACK ends the upload).
#[test]
fn unsupported_ack_switches_to_legacy_request_and_cancel_ends_the_upload() {
    let mut v = vehicle();
    let items = short_mission();
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    });
    let nack = |mavtype| {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: 1,
            target_component: 1,
            mavtype,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        })
    };
    let out = v.handle(&count, GCS, 0.0);
    assert!(
        matches!(&out[..], [MavMessage::MISSION_REQUEST_INT(r)] if r.seq == 0),
        "{out:?}"
    );
    // Another system's ACK changes nothing.
    let out = v.handle(
        &nack(MavMissionResult::MAV_MISSION_UNSUPPORTED),
        (7, 1),
        0.01,
    );
    assert!(out.is_empty(), "{out:?}");
    let out = v.handle(&nack(MavMissionResult::MAV_MISSION_UNSUPPORTED), GCS, 0.01);
    assert!(
        matches!(&out[..], [MavMessage::MISSION_REQUEST(r)] if r.seq == 0),
        "{out:?}"
    );
    // A legacy uploader answers with the float MISSION_ITEM throughout.
    let legacy = |d: &MISSION_ITEM_INT_DATA| {
        MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
            param1: d.param1,
            param2: d.param2,
            param3: d.param3,
            param4: d.param4,
            x: d.x as f32 / 1e7,
            y: d.y as f32 / 1e7,
            z: d.z,
            seq: d.seq,
            command: d.command,
            target_system: 1,
            target_component: 1,
            frame: d.frame,
            current: 0,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    };
    let mut seq = 0;
    let mut pending = out;
    while let Some(m) = pending.pop() {
        match m {
            MavMessage::MISSION_REQUEST(r) => {
                assert_eq!(r.seq, seq);
                seq += 1;
                pending = v.handle(&legacy(&items[r.seq as usize]), GCS, 0.02);
            }
            MavMessage::MISSION_ACK(a) => {
                assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
                break;
            }
            MavMessage::MISSION_CURRENT(_) => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(v.mission().len(), items.len());

    // A sender that cancels: the upload ends, the old mission stays.
    v.handle(&count, GCS, 1.0);
    let out = v.handle(
        &nack(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED),
        GCS,
        1.01,
    );
    assert!(out.is_empty(), "{out:?}");
    let (_, later) = run(&mut v, 1.01, 3.0, 0.01);
    assert!(
        !later.iter().any(|m| matches!(
            m,
            MavMessage::MISSION_REQUEST(_)
                | MavMessage::MISSION_REQUEST_INT(_)
                | MavMessage::MISSION_ACK(_)
        )),
        "no re-request or timeout after a cancel"
    );
    assert_eq!(v.mission().len(), items.len());
}

#[test]
fn download_returns_the_stored_items() {
    let mut v = vehicle();
    let items = short_mission();
    upload(&mut v, &items, 0.0);
    let out = v.handle(
        &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
        GCS,
        1.0,
    );
    let MavMessage::MISSION_COUNT(c) = &out[0] else {
        panic!("expected MISSION_COUNT, got {out:?}")
    };
    assert_eq!(c.count, 5);
    assert_eq!(c.opaque_id, v.mission_id());
    for (seq, sent) in items.iter().enumerate() {
        let out = v.handle(
            &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: seq as u16,
                target_system: 1,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            }),
            GCS,
            1.0,
        );
        let MavMessage::MISSION_ITEM_INT(got) = &out[0] else {
            panic!("expected an item")
        };
        assert_eq!(
            (got.seq, got.command, got.frame),
            (sent.seq, sent.command, int_frame(sent.frame))
        );
        assert_eq!((got.x, got.y, got.z), (sent.x, sent.y, sent.z));
        assert_eq!(got.param1, sent.param1);
        assert_eq!((got.target_system, got.target_component), GCS);
    }
    // Past the end: an error ACK, not an item.
    let out = v.handle(
        &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: 9,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
        GCS,
        1.0,
    );
    assert!(
        matches!(&out[0], MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
    );
}

/// PX4 reports items uploaded in GLOBAL_RELATIVE_ALT (3) as
/// GLOBAL_RELATIVE_ALT_INT (6) on download; MISSION (2) stays 2.
#[test]
fn download_reports_relative_alt_items_in_the_int_frame() {
    let mut v = vehicle();
    let mut items = short_mission();
    for it in &mut items {
        if it.frame == MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT {
            it.frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT;
        }
    }
    let (ack, _) = upload(&mut v, &items, 0.0);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    let frames: Vec<MavFrame> = (0..items.len() as u16)
        .map(|seq| {
            let out = v.handle(
                &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq,
                    target_system: 1,
                    target_component: 1,
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                }),
                GCS,
                1.0,
            );
            match &out[0] {
                MavMessage::MISSION_ITEM_INT(d) => d.frame,
                other => panic!("expected an item, got {other:?}"),
            }
        })
        .collect();
    use MavFrame::*;
    assert_eq!(
        frames,
        [
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV_FRAME_MISSION,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV_FRAME_MISSION
        ]
    );
    // Stored as uploaded (the frame flies the same).
    assert_eq!(v.mission()[1].frame, 3);
}

#[test]
fn rtl_in_global_frame_rejects_the_whole_upload() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    let old = v.mission().to_vec();
    let old_id = v.mission_id();
    let mut bad = short_mission();
    bad[4].frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    bad[1].z = 20.0;
    let (ack, _) = upload(&mut v, &bad, 1.0);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    assert_eq!(v.mission(), &old[..]);
    assert_eq!(v.mission_id(), old_id);
}

#[test]
fn out_of_order_item_is_re_requested_and_timeouts_retry_then_cancel() {
    let mut v = vehicle();
    let items = short_mission();
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 5,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    });
    v.handle(&count, GCS, 0.0);
    let out = v.handle(&MavMessage::MISSION_ITEM_INT(items[2].clone()), GCS, 0.01);
    assert!(
        matches!(&out[0], MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0),
        "{out:?}"
    );
    // Silence: a re-request every 250 ms, then the upload is cancelled.
    let mut rerequests = 0;
    let mut cancelled = false;
    let mut t = 0.01;
    while t < 3.0 {
        t += 0.01;
        for m in v.step(0.01, t) {
            match m {
                MavMessage::MISSION_REQUEST(r) if r.seq == 0 => rerequests += 1,
                MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0 => rerequests += 1,
                MavMessage::MISSION_ACK(a) => {
                    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
                    cancelled = true;
                }
                _ => {}
            }
        }
        if cancelled {
            break;
        }
    }
    assert!(cancelled);
    assert!((4..=5).contains(&rerequests), "{rerequests} re-requests");
    assert!(v.mission().is_empty(), "no partial mission stored");
}

#[test]
fn mission_start_arms_and_flies_from_item_k() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    // Start at item 3: the takeoff and first waypoint are skipped.
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_MISSION_START,
            [3.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(v.armed);
    assert_eq!(v.mode, Mode::Mission);
    assert_eq!(v.current(), 3);
    let (_, out) = run(&mut v, 0.0, 60.0, 0.02);
    let r = reached(&out);
    assert_eq!(r, vec![3, 4], "flew from item 3 on");
}

/// Only a HEARTBEAT of type MAV_TYPE_GCS within 10 s counts, as PX4: an
/// ONBOARD_CONTROLLER's (or a generic one's) does not.
#[test]
fn arming_needs_a_gcs_heartbeat() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    let start = long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]);
    let out = v.handle(&start, GCS, 0.0);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_DENIED));
    for t in [
        MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        MavType::MAV_TYPE_GENERIC,
    ] {
        let other = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: t,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        });
        v.handle(&other, (1, 191), 0.5);
        v.handle(&other, GCS, 0.5);
        let out = v.handle(&start, GCS, 0.6);
        assert_eq!(
            ack_result(&out),
            Some(MavResult::MAV_RESULT_DENIED),
            "{t:?}"
        );
    }
    v.handle(&hb(), GCS, 1.0);
    // Too old: 10 s and more.
    let out = v.handle(&start, GCS, 11.5);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_DENIED));
    assert!(!v.armed);
    v.handle(&hb(), GCS, 12.0);
    let out = v.handle(&start, GCS, 21.9);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(v.armed);
    // Off (`--no-gcs-required`): no heartbeat needed.
    let mut w = vehicle();
    w.config.require_gcs = false;
    upload(&mut w, &short_mission(), 0.0);
    let out = w.handle(&start, GCS, 0.0);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
}

/// Camera commands sent as commands get no COMMAND_ACK at all (PX4), as
/// COMMAND_LONG or COMMAND_INT; other commands still get theirs.
#[test]
fn camera_commands_get_no_ack() {
    let mut v = vehicle();
    v.handle(&hb(), GCS, 0.0);
    for c in [
        MavCmd::MAV_CMD_SET_CAMERA_MODE,
        MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL,
        MavCmd::MAV_CMD_IMAGE_START_CAPTURE,
        MavCmd::MAV_CMD_IMAGE_STOP_CAPTURE,
        MavCmd::MAV_CMD_VIDEO_START_CAPTURE,
        MavCmd::MAV_CMD_VIDEO_STOP_CAPTURE,
    ] {
        let out = v.handle(&long(c, [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]), GCS, 0.1);
        assert!(out.is_empty(), "{c:?}: {out:?}");
        let int = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: c,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        assert!(v.handle(&int, GCS, 0.1).is_empty(), "{c:?} as COMMAND_INT");
    }
    let out = v.handle(&long(MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7]), GCS, 0.1);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_UNSUPPORTED));
}

#[test]
fn set_mode_then_arm_starts_the_mission_and_set_current_keeps_mode() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.current(), 1);
    assert_eq!(
        v.mode,
        Mode::Hold,
        "DO_SET_MISSION_CURRENT does not change mode"
    );
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    let (_, out) = run(&mut v, 0.0, 5.0, 0.02);
    assert_eq!(v.landed, Landed::InAir);
    let hb_mode = out.iter().rev().find_map(|m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.custom_mode),
        _ => None,
    });
    assert_eq!(
        hb_mode,
        Some(droneport_mav::px4::AutoMode::Mission.custom_mode())
    );
    assert_eq!(v.current(), 1);
}

#[test]
fn full_flight_reaches_every_item_in_order_then_lands_and_disarms() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    let (_, out) = run(&mut v, 0.0, 120.0, 0.02);
    assert_eq!(reached(&out), vec![0, 1, 2, 3, 4]);
    // Takeoff 10 m + 50 + 50, then RTL: up to 60 m above home, back 70.7
    // and the 60 m descent, all at 5 m/s (no vertical rates); armed 2 s
    // more on the ground before the auto-disarm.
    let flight = (10.0 + 50.0 + 50.0 + 50.0 + 50.0 * 2f64.sqrt() + 60.0) / 5.0;
    let armed = flight + v.config.disarm_land_s;
    // (degE7 coordinates quantise the waypoints to about a centimetre)
    assert!((1.0 - v.soc - armed / 600.0).abs() < 1e-5, "soc {}", v.soc);
    assert!(!v.armed, "auto-disarmed after landing");
    assert_eq!(v.landed, Landed::OnGround);
    assert_eq!(v.current(), 4, "PX4 2026 keeps the current item on disarm");
    assert!(v.pos.norm() < 1e-6, "landed at home: {:?}", v.pos);
    let last_landed = out.iter().rev().find_map(|m| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
        _ => None,
    });
    assert_eq!(
        last_landed,
        Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND)
    );
    // Landed states seen in order: takeoff, in air, landing, on ground.
    let mut states: Vec<MavLandedState> = Vec::new();
    for m in &out {
        if let MavMessage::EXTENDED_SYS_STATE(e) = m
            && states.last() != Some(&e.landed_state)
        {
            states.push(e.landed_state);
        }
    }
    assert_eq!(
        states,
        vec![
            MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            MavLandedState::MAV_LANDED_STATE_IN_AIR,
            MavLandedState::MAV_LANDED_STATE_LANDING,
            MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        ]
    );
}

/// PX4 2026 keeps the current item on disarm.
#[test]
fn disarm_keeps_the_current_item() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(
        &long(
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    v.handle(
        &long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.0,
    );
    assert!(v.armed);
    assert_eq!(v.current(), 2);
    let out = v.handle(
        &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]),
        GCS,
        0.1,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(!v.armed);
    assert_eq!(v.current(), 2);
    assert!(
        out.iter()
            .any(|m| matches!(m, MavMessage::MISSION_CURRENT(c) if c.seq == 2))
    );
    // Not finished: MISSION_START without `first` goes on from there.
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_MISSION_START,
            [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.2,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.current(), 2);
}

/// A finished mission (landed, disarmed, current item still the last one)
/// restarts from the first item on MISSION_START without `first`, on
/// mode Mission, or on arming in Mission mode; MISSION_START(k) starts at k.
#[test]
fn a_finished_mission_restarts_from_the_first_item() {
    let finished = || {
        let mut v = vehicle();
        upload(&mut v, &short_mission(), 0.0);
        v.handle(&hb(), GCS, 0.0);
        v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
        let (t, _) = run(&mut v, 0.0, 120.0, 0.02);
        assert!(!v.armed);
        assert_eq!(v.current(), 4);
        assert!(matches!(
            v.mission_current_msg(),
            MavMessage::MISSION_CURRENT(c) if c.mission_state == MissionState::MISSION_STATE_COMPLETE
        ));
        (v, t)
    };
    let nan = [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (mut v, t) = finished();
    v.handle(&hb(), GCS, t);
    let out = v.handle(&long(MavCmd::MAV_CMD_MISSION_START, nan), GCS, t);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.current(), 0);
    let (_, out) = run(&mut v, t, 5.0, 0.02);
    assert_eq!(reached(&out), vec![0], "flies the take-off again");

    let (mut v, t) = finished();
    v.handle(&hb(), GCS, t);
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_MISSION_START,
            [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        t,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.current(), 3, "`first` given");

    let (mut v, t) = finished();
    v.handle(&hb(), GCS, t);
    let mission_mode = long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = v.handle(&mission_mode, GCS, t);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.current(), 0, "mode Mission restarts it");

    // Still in Mission mode after the landing: arming restarts it too.
    let (mut v, t) = finished();
    assert_eq!(v.mode, Mode::Mission);
    v.handle(&hb(), GCS, t);
    let arm = long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = v.handle(&arm, GCS, t);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.current(), 0);
    let (_, out) = run(&mut v, t, 5.0, 0.02);
    assert_eq!(reached(&out), vec![0]);
}

#[test]
fn reposition_needs_armed_and_change_mode_bit() {
    let mut v = vehicle();
    v.handle(&hb(), GCS, 0.0);
    let g = EnuFrame::new(ORIGIN).to_geodetic(&Point::new(30.0, 40.0, 0.0));
    let repo = |bit: u32| {
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: -1.0,
            param2: bit as f32,
            x: deg_e7(g[0]),
            y: deg_e7(g[1]),
            // AMSL: 20 m above the origin's 300 m.
            z: 320.0,
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        })
    };
    let out = v.handle(&repo(1), GCS, 0.0);
    assert_eq!(
        ack_result(&out),
        Some(MavResult::MAV_RESULT_DENIED),
        "disarmed"
    );
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    let (t, _) = run(&mut v, 0.0, 4.0, 0.02);
    let out = v.handle(&repo(0), GCS, t);
    assert_eq!(
        ack_result(&out),
        Some(MavResult::MAV_RESULT_DENIED),
        "no CHANGE_MODE bit"
    );
    assert_eq!(v.mode, Mode::Mission);
    let out = v.handle(&repo(1), GCS, t);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.mode, Mode::Hold);
    run(&mut v, t, 30.0, 0.02);
    assert!(
        (v.pos - Point::new(30.0, 40.0, 20.0)).norm() < 1e-2,
        "at {:?}",
        v.pos
    );
    assert!(v.armed && v.landed == Landed::InAir);
}

#[test]
fn nav_land_lands_here_then_auto_disarms() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    let (t, _) = run(&mut v, 0.0, 6.0, 0.02); // takeoff 2 s, then 4 s east
    let here = v.pos;
    assert!(here.x > 10.0 && (here.z - 10.0).abs() < 1e-9);
    let out = v.handle(&long(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]), GCS, t);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    let (t, _) = run(&mut v, t, 2.5, 0.02);
    assert_eq!(v.landed, Landed::OnGround, "10 m at 5 m/s");
    assert!(v.armed, "disarm waits 2 s after touchdown");
    assert!((v.pos.xy() - here.xy()).norm() < 1e-9);
    run(&mut v, t, 2.0, 0.02);
    assert!(!v.armed);
    assert_eq!(v.current(), 1, "the item it was flying to stays current");
    assert_eq!(v.landed_state(), MavLandedState::MAV_LANDED_STATE_ON_GROUND);
}

/// The RTL command (and so the failsafes, which switch to the same mode):
/// straight up to home + 60 m at the climb rate, level over home, down at
/// the descent rate; each phase takes the model's leg time.
#[test]
fn rtl_command_climbs_returns_level_and_descends_at_the_rates() {
    let mut v = vehicle();
    v.params.vertical = Some(droneport_model::VerticalRates {
        climb_mps: 1.5,
        descent_mps: 1.0,
    });
    // It reports (and takes off and lands at) the rates it now has.
    let flat = v.px4_params;
    v.px4_params = Px4Params::of(&v.params);
    for p in [Param::MpcAccHor, Param::MpcJerkAuto] {
        v.px4_params[p] = flat[p];
    }
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    // Take-off 10 m at 1.5 m/s, then 4 s east.
    let (t, _) = run(&mut v, 0.0, 10.0 / 1.5 + 4.0, 0.01);
    let here = v.pos;
    assert!(
        (here - Point::new(20.0, 0.0, 10.0)).norm() < 0.05,
        "{here:?}"
    );
    let out = v.handle(
        &long(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]),
        GCS,
        t,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    let expect = [50.0 / 1.5, 50.0 / 1.5 + 20.0 / 5.0, 50.0 / 1.5 + 4.0 + 60.0];
    let mut seen = [None; 3];
    let mut now = t;
    let mut i = 0;
    while v.landed != Landed::OnGround && now < t + 200.0 {
        if i % 100 == 0 {
            v.handle(&hb(), GCS, now);
        }
        i += 1;
        now += 0.01;
        v.step(0.01, now);
        let p = v.pos;
        if seen[0].is_none() && (p.z - 60.0).abs() < 1e-9 {
            seen[0] = Some(now - t);
            // (the rest of the step already flies toward home)
            assert!((p.xy() - here.xy()).norm() <= 0.05 + 1e-9, "straight up");
        }
        if seen[1].is_none() && p.xy().norm() < 1e-6 {
            seen[1] = Some(now - t);
        }
    }
    seen[2] = Some(now - t);
    for (got, want) in seen.iter().zip(expect) {
        let got = got.expect("phase seen");
        assert!((got - want).abs() <= 0.02, "{seen:?} vs {expect:?}");
    }
    assert!(v.pos.norm() < 1e-6, "landed at home: {:?}", v.pos);
}

/// PX4 sets home at every arming; DO_SET_HOME moves it (param1 = 1: here).
#[test]
fn home_is_where_it_armed_and_do_set_home_moves_it() {
    let mut v = vehicle();
    v.home = Point::new(-50.0, 0.0, 0.0);
    v.pos = Point::new(5.0, 5.0, 0.0);
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    assert_eq!(v.home, Point::new(5.0, 5.0, 0.0));
    let g = EnuFrame::new(ORIGIN).to_geodetic(&Point::new(30.0, -40.0, 0.0));
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_DO_SET_HOME,
            [
                0.0,
                0.0,
                0.0,
                0.0,
                g[0] as f32,
                g[1] as f32,
                ORIGIN[2] as f32,
            ],
        ),
        GCS,
        0.1,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(
        (v.home - Point::new(30.0, -40.0, 0.0)).norm() < 0.5,
        "{:?}",
        v.home
    );
    assert!(
        out.iter()
            .any(|m| matches!(m, MavMessage::HOME_POSITION(_)))
    );
    v.handle(
        &long(
            MavCmd::MAV_CMD_DO_SET_HOME,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        0.2,
    );
    assert_eq!(v.home, v.pos);
}

/// DO_CHANGE_SPEED as a command changes the speed of the motion in progress.
#[test]
fn do_change_speed_command_applies_at_once() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    let (t, _) = run(&mut v, 0.0, 2.0, 0.01); // take-off done
    let out = v.handle(
        &long(
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            [1.0, 10.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        ),
        GCS,
        t,
    );
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(v.speeds.horizontal_mps, 10.0);
    run(&mut v, t, 5.0, 0.01); // 50 m at 10 m/s
    assert!(
        (v.pos - Point::new(50.0, 0.0, 10.0)).norm() < 0.05,
        "{:?}",
        v.pos
    );
}

/// PX4's simulated battery drains with armed time: in flight, and on the
/// ground while armed (until the auto-disarm, which ends it mid-step);
/// disarmed nothing is used.
#[test]
fn battery_drains_by_armed_time_over_max_flight_time() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    let (t, _) = run(&mut v, 0.0, 3.0, 0.02);
    let before = v.soc;
    v.handle(&hb(), GCS, t);
    v.step(0.37, t + 0.37);
    assert!((before - v.soc - 0.37 / 600.0).abs() < 1e-12);
    // Disarmed on the ground nothing is used.
    let mut g = vehicle();
    g.handle(&hb(), GCS, 0.0);
    for i in 0..100 {
        g.step(0.1, i as f64 * 0.1);
    }
    assert_eq!(g.soc, 1.0);
    // Armed on the ground: drains until the preflight auto-disarm at 10 s.
    let arm = long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = g.handle(&arm, GCS, 10.0);
    assert_eq!(ack_result(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
    let (_, _) = run(&mut g, 10.0, 4.0, 0.1);
    assert!(g.armed && g.on_ground());
    assert!((1.0 - g.soc - 4.0 / 600.0).abs() < 1e-9, "soc {}", g.soc);
    // Steps of 0.3 s: the disarm at 20 s falls inside one; no more after.
    let mut t = 14.0;
    while t < 30.0 {
        t += 0.3;
        g.step(0.3, t);
    }
    assert!(!g.armed);
    assert!((1.0 - g.soc - 10.0 / 600.0).abs() < 1e-9, "soc {}", g.soc);
}

/// BATTERY_STATUS and SYS_STATUS every 2 s (PX4's 0.5 Hz on the API link),
/// battery_remaining in whole percent, floored.
#[test]
fn battery_reports_whole_percent_floored_at_half_a_hertz() {
    let mut v = vehicle();
    v.soc = 0.578;
    let (_, out) = run(&mut v, 0.0, 10.0, 0.01);
    let bat: Vec<i8> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::BATTERY_STATUS(b) => Some(b.battery_remaining),
            _ => None,
        })
        .collect();
    let sys: Vec<i8> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s.battery_remaining),
            _ => None,
        })
        .collect();
    assert!((5..=6).contains(&bat.len()), "{} BATTERY_STATUS", bat.len());
    assert_eq!(bat.len(), sys.len());
    assert!(bat.iter().chain(&sys).all(|&p| p == 57), "{bat:?} {sys:?}");
    v.soc = 0.999;
    let (_, out) = run(&mut v, 10.0, 2.0, 0.01);
    assert!(
        out.iter()
            .any(|m| matches!(m, MavMessage::BATTERY_STATUS(b) if b.battery_remaining == 99))
    );
    v.soc = 1.0;
    let (_, out) = run(&mut v, 12.0, 2.0, 0.01);
    assert!(
        out.iter()
            .any(|m| matches!(m, MavMessage::BATTERY_STATUS(b) if b.battery_remaining == 100))
    );
}

#[test]
fn telemetry_rates_over_ten_seconds() {
    let mut v = vehicle();
    let (_, out) = run(&mut v, 0.0, 10.0, 0.01);
    let count = |f: fn(&MavMessage) -> bool| out.iter().filter(|m| f(m)).count();
    let hbs = count(|m| matches!(m, MavMessage::HEARTBEAT(_)));
    let pos = count(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_)));
    let bat = count(|m| matches!(m, MavMessage::BATTERY_STATUS(_)));
    let sys = count(|m| matches!(m, MavMessage::SYS_STATUS(_)));
    let ext = count(|m| matches!(m, MavMessage::EXTENDED_SYS_STATE(_)));
    let home = count(|m| matches!(m, MavMessage::HOME_POSITION(_)));
    assert!((9..=11).contains(&hbs), "{hbs} heartbeats");
    assert!((495..=505).contains(&pos), "{pos} positions");
    for n in [ext, home] {
        assert!((9..=11).contains(&n), "{n} 1 Hz messages");
    }
    for n in [bat, sys] {
        assert!((5..=6).contains(&n), "{n} 0.5 Hz messages");
    }
    let MavMessage::HEARTBEAT(h) = out
        .iter()
        .find(|m| matches!(m, MavMessage::HEARTBEAT(_)))
        .unwrap()
    else {
        unreachable!()
    };
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.custom_mode, 0x0304_0000);
    // A coarse step emits once, not a burst.
    let out = v.step(0.5, 10.5);
    assert_eq!(
        out.iter()
            .filter(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_)))
            .count(),
        1
    );
}

#[test]
fn data_link_loss_in_flight_returns() {
    let mut v = vehicle();
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    let mut t = 0.0;
    while t < 10.5 {
        t += 0.02;
        v.step(0.02, t);
    }
    assert_eq!(v.mode, Mode::Rtl);
}

#[test]
fn battery_critical_returns() {
    let mut v = vehicle();
    v.soc = 0.08;
    upload(&mut v, &short_mission(), 0.0);
    v.handle(&hb(), GCS, 0.0);
    v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
    // 0.01 SoC at 600 s per charge is 6 s of flight.
    run(&mut v, 0.0, 7.0, 0.02);
    assert_eq!(v.mode, Mode::Rtl);
}

#[test]
fn px4_boot_timing() {
    let mut v = vehicle();
    v.config = VehicleConfig::default().with_px4_boot();
    let mut first_hb = None;
    let mut first_pos = None;
    let mut t = 0.0;
    while t < 4.0 {
        t += 0.02;
        for m in v.step(0.02, t) {
            match m {
                MavMessage::HEARTBEAT(_) if first_hb.is_none() => first_hb = Some(t),
                MavMessage::GLOBAL_POSITION_INT(_) if first_pos.is_none() => first_pos = Some(t),
                _ => {}
            }
        }
        if t < 1.4 {
            assert!(v.handle(&hb(), GCS, t).is_empty());
        }
    }
    assert!((first_hb.unwrap() - 1.5).abs() < 0.03);
    assert!((first_pos.unwrap() - 3.0).abs() < 0.03);
}

mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// SoC used = armed time / max flight time, for any waypoint route
        /// (takeoff, legs, RTL, descent), whatever the step size.
        #[test]
        fn soc_used_matches_the_planner_model(
            pts in proptest::collection::vec((-200.0f64..200.0, -200.0f64..200.0, 5.0f32..60.0), 1..5),
            dt in 0.005f64..0.1,
        ) {
            let mut v = vehicle();
            let mut items = vec![wp(0, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0)];
            for (i, (e, n, a)) in pts.iter().enumerate() {
                items.push(wp(i as u16 + 1, MavCmd::MAV_CMD_NAV_WAYPOINT, *e, *n, *a));
            }
            items.push(non_positional(items.len() as u16, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0));
            let (ack, _) = upload(&mut v, &items, 0.0);
            prop_assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
            v.handle(&hb(), GCS, 0.0);
            v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
            // The model's route of the mission as the vehicle stores it
            // (degE7), RTL's climb, return and landing included.
            let rules = droneport_model::route::RouteRules {
                own: v.params.own_speeds(),
                home: Point::zeros(),
                rtl_return_alt_m: 60.0,
            };
            let route = droneport_model::route::mission_route(
                v.mission(), 0, Point::zeros(), &rules, |it| v.item_target(it));
            let length: f64 = route.points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
            let (_, out) = run(&mut v, 0.0, length / 5.0 + 5.0, dt);
            prop_assert_eq!(reached(&out).len(), items.len());
            prop_assert!(!v.armed);
            // Armed time: the flight, then 2 s on the ground to the disarm.
            let armed = length / 5.0 + v.config.disarm_land_s;
            prop_assert!((1.0 - v.soc - armed / 600.0).abs() < 1e-9, "soc {}", v.soc);
        }
    }
}

/// PX4's speed profile: slower through corners, full speed straight on.
mod cornering {
    use super::*;

    /// Flies `pts` (east, north at 10 m) after a take-off with PX4's
    /// defaults; returns the seconds from the take-off item reached to the
    /// last waypoint reached, and the horizontal speeds sampled with the
    /// distance to the first waypoint after take-off.
    fn fly(pts: &[(f64, f64)]) -> (f64, Vec<(f64, f64)>) {
        let mut v = px4_vehicle();
        let mut items = vec![wp(0, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0)];
        for (i, (e, n)) in pts.iter().enumerate() {
            items.push(wp(i as u16 + 1, MavCmd::MAV_CMD_NAV_WAYPOINT, *e, *n, 10.0));
        }
        let (ack, _) = upload(&mut v, &items, 0.0);
        assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
        v.handle(&hb(), GCS, 0.0);
        v.handle(&long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]), GCS, 0.0);
        let first = v.item_target(&v.mission()[1]);
        let (dt, mut t) = (0.02f64, 0.0f64);
        let (mut t_start, mut t_end) = (None, None);
        let mut samples = Vec::new();
        while t < 2000.0 && t_end.is_none() {
            if ((t / dt).round() as u64).is_multiple_of(50) {
                v.handle(&hb(), GCS, t);
            }
            t += dt;
            for seq in reached(&v.step(dt, t)) {
                if seq == 0 {
                    t_start = Some(t);
                }
                if seq as usize == pts.len() {
                    t_end = Some(t);
                }
            }
            if t_start.is_some() && v.current == 1 {
                samples.push(((first.xy() - v.pos.xy()).norm(), v.hspeed));
            }
        }
        (t_end.unwrap() - t_start.unwrap(), samples)
    }

    #[test]
    fn px4s_formulas() {
        let c = Px4Params::default().cornering();
        assert_eq!(
            (c.acc_mps2, c.jerk_mps3, c.acc_rad_m, c.traj_p),
            (3.0, 4.0, 10.0, 0.5)
        );
        let (a, b) = (Point::new(0.0, 0.0, 0.0), Point::new(100.0, 0.0, 0.0));
        let straight = c.waypoint_speed(a, b, Some(Point::new(200.0, 0.0, 0.0)), 5.0);
        assert!((straight - 5.0).abs() < 1e-9, "{straight}");
        let square = c.waypoint_speed(a, b, Some(Point::new(100.0, 100.0, 0.0)), 5.0);
        assert!(
            (square - (0.5f64 * 3.0 * 10.0).sqrt()).abs() < 1e-6,
            "{square}"
        );
        let back = c.waypoint_speed(a, b, Some(Point::new(0.0, 1.0, 0.0)), 5.0);
        assert!(back < 0.5, "a U-turn nearly stops: {back}");
        assert_eq!(c.waypoint_speed(a, b, None, 5.0), 0.0, "the last one stops");
        let close = c.waypoint_speed(a, b, Some(Point::new(105.0, 0.0, 0.0)), 5.0);
        assert_eq!(close, 0.0, "next within NAV_ACC_RAD");
        // Braking: 0 m to a stop is 0 m/s; the jerk delay costs speed.
        assert_eq!(max_speed_from_distance(4.0, 3.0, 0.0, 0.0), 0.0);
        assert!(max_speed_from_distance(4.0, 3.0, 10.0, 0.0) < (2.0f64 * 3.0 * 10.0).sqrt());
    }

    #[test]
    fn a_right_angle_is_flown_slower_than_straight_on() {
        let (straight, _) = fly(&[(100.0, 0.0), (200.0, 0.0)]);
        let (corner, samples) = fly(&[(100.0, 0.0), (100.0, 100.0)]);
        assert!(
            corner > straight + 0.5,
            "corner {corner} s, straight {straight} s"
        );
        // Near the corner the speed follows PX4's braking curve to the
        // turn speed (within one integration step of acceleration).
        let c = Px4Params::default().cornering();
        let turn = (0.5f64 * 3.0 * 10.0).sqrt();
        let mut checked = 0;
        for &(d, v) in samples.iter().filter(|(d, _)| (0.5..12.0).contains(d)) {
            let px4 = max_speed_from_distance(c.jerk_mps3, c.acc_mps2, d, turn).min(5.0);
            assert!((v - px4).abs() < 0.25, "at {d} m: {v} m/s, PX4 {px4} m/s");
            checked += 1;
        }
        assert!(checked > 20, "{checked}");
    }

    #[test]
    fn a_lawn_mower_takes_longer_than_distance_over_cruise_speed() {
        // Four 150 m lanes 25 m apart.
        let mut pts = Vec::new();
        for lane in 0..4 {
            let n = f64::from(lane) * 25.0;
            let (a, b) = if lane % 2 == 0 {
                (0.0, 150.0)
            } else {
                (150.0, 0.0)
            };
            pts.push((a, n));
            pts.push((b, n));
        }
        let (t, _) = fly(&pts);
        let mut length = 0.0;
        for w in pts.windows(2) {
            length += ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
        }
        let ratio = t / (length / 5.0);
        assert!(ratio > 1.1 && ratio < 1.6, "{t} s for {length} m: {ratio}");
    }
}

//! A bridge that died mid-swap: the running executor's record goes through
//! JSON (as the state file keeps it), reconciling picks the phase, and
//! [`SwapExecutor::resume`] carries on as if nothing had happened.

use super::*;
use crate::persist::{Observed, Reconciled, UavRecord, UavSwapRecord, reconcile};

/// The record as the restarted bridge reads it back from the state file.
fn through_json(rec: &UavSwapRecord) -> UavSwapRecord {
    let mut u = UavRecord::idle(1);
    u.swap = Some(rec.clone());
    let back: UavRecord = serde_json::from_str(&serde_json::to_string(&u).unwrap()).unwrap();
    back.swap.unwrap()
}

/// What the vehicle reports to the restarted bridge.
fn observed(view: &VehicleView, on_pad: Option<u8>) -> Observed {
    Observed {
        armed: view.armed,
        landed_state: view.landed_state,
        custom_mode: view.custom_mode,
        lat_deg: view.lat_deg,
        lon_deg: view.lon_deg,
        local_enu_m: [0.0; 3],
        on_pad,
        soc: view.soc,
        mission_count: 6,
        mission_opaque_id: 0x77,
        mission_seq: view.mission_seq,
    }
}

/// The old bridge's executor `old` dies; a new one is built from its
/// record for the vehicle now in `view` (on `on_pad`), at `now`.
fn restart(old: &SwapExecutor, view: VehicleView, on_pad: Option<u8>, now: Millis) -> Harness {
    let rec = through_json(&old.record());
    let mut u = UavRecord::idle(1);
    u.swap = Some(rec.clone());
    let Reconciled::Resume { at, reason } = reconcile(&u, &observed(&view, on_pad)) else {
        panic!("not resumed: {:?}", reconcile(&u, &observed(&view, on_pad)))
    };
    assert!(!reason.is_empty());
    let ex = SwapExecutor::resume(
        &rec,
        1,
        at,
        GCS,
        &view,
        model(),
        SwapTimeouts::default(),
        now,
    )
    .expect("resumed");
    let mut h = Harness::with(view, ex, 3);
    h.now = now;
    h
}

#[test]
fn record_keeps_what_resume_needs() {
    let mut h = Harness::new(flying(3, 0.6));
    h.ex = h.ex.with_planner_epoch(42);
    h.feed(reached(3));
    let r = h.ex.record();
    assert_eq!(r.phase, SwapPhase::ToStation);
    assert_eq!((r.plan_id, r.planner_epoch, r.station), (1, 42, 201));
    assert_eq!((r.mission_seq, r.resume_seq), (Some(3), 3));
    assert_eq!(r.cruise_amsl_m, 430.0);
    assert_eq!(r.home, Some(HOME));
    assert_eq!((r.soc_left, r.soc_landed), (Some(0.6), None));
    assert_eq!(r.mission.opaque_id, 0x77);
    assert_eq!(r.mission.items.len(), 6);
    assert!(r.mission.items[0].params[3].is_nan());
}

#[test]
fn resumed_to_station_flies_on_lands_swaps_and_resumes() {
    let mut old = Harness::new(flying(3, 0.6));
    old.feed(reached(3));
    assert_eq!(old.ex.phase(), SwapPhase::ToStation);
    // The bridge dies; the vehicle holds where it was (AUTO.LOITER).
    let mut view = old.view;
    view.custom_mode = HOLD_MODE;
    view.mission_seq = 4;
    let mut h = restart(&old.ex, view, None, old.now + 5000);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    assert_eq!(h.ex.take_entered(), vec![SwapPhase::ToStation], "published");
    assert!(h.sent.is_empty(), "nothing sent before the first tick");
    h.tick(10);
    // From here exactly like a swap that never stopped.
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x77));
    h.resume();
    assert_eq!(
        h.commands(),
        vec![
            M::MAV_CMD_DO_REPOSITION,
            M::MAV_CMD_NAV_LAND,
            M::MAV_CMD_MISSION_START,
            M::MAV_CMD_DO_SET_HOME,
            M::MAV_CMD_DO_SET_CAM_TRIGG_DIST
        ]
    );
}

/// The old executor in Swapping, on the pad, disarmed at `soc`.
fn swapping(soc: f32) -> Harness {
    let mut h = Harness::new(flying(3, soc));
    h.feed(reached(3));
    h.view.lat_deg = PAD[0];
    h.view.lon_deg = PAD[1];
    h.tick(1000);
    h.view.landed_state = LANDED_ON_GROUND;
    h.view.armed = false;
    h.view.mission_seq = 0;
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    h
}

#[test]
fn resumed_swapping_goes_on_when_the_soc_jumps() {
    let old = swapping(0.6);
    assert_eq!(old.ex.soc_landed(), 0.6);
    let mut h = restart(&old.ex, old.view, Some(201), old.now + 3000);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    assert_eq!(
        h.ex.soc_landed(),
        0.6,
        "judged against the recorded landing"
    );
    h.tick(1000);
    assert!(
        h.sent.is_empty(),
        "nothing commanded while the station swaps"
    );
    h.view.soc = 0.7; // not a swap yet
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    h.view.soc = 1.0;
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::CheckMission);
    h.feed(current(0, 6, 0x77));
    h.resume();
}

#[test]
fn resumed_swapping_waits_on_the_ground_past_its_limit() {
    let old = swapping(0.6);
    let t0 = old.now + 3000;
    let mut h = restart(&old.ex, old.view, Some(201), t0);
    let limit = 60_000 + SwapTimeouts::default().swap_extra_ms;
    h.tick(limit + 2000);
    assert_eq!(h.outcome, None, "safe on the pad: waited for");
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    h.view.soc = 1.0;
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::CheckMission);
}

#[test]
fn swapped_while_down_and_power_cycled_uploads_our_copy_and_resumes_at_pk() {
    let old = swapping(0.6);
    // The station swapped the pack and the flight controller rebooted
    // without its mission while the bridge was down.
    let mut view = old.view;
    view.soc = 1.0;
    let mut h = restart(&old.ex, view, Some(201), old.now + 60_000);
    assert_eq!(h.ex.phase(), SwapPhase::CheckMission);
    h.tick(10);
    h.feed(current(0, 0, 0));
    assert_eq!(h.ex.phase(), SwapPhase::Uploading);
    assert_eq!(h.fake.mission.len(), 6, "the recorded copy uploaded");
    let id = h.fake.opaque_id;
    h.feed(current(0, 6, id));
    // MISSION_START(first = Pk), never 0: checked by resume().
    h.resume();
}

#[test]
fn resumed_back_to_pk_restores_home_and_ends_at_pk() {
    let mut old = swapping(0.6);
    old.pack_swapped();
    old.tick(1000);
    old.feed(current(0, 6, 0x77));
    old.taken_off(0);
    assert_eq!(old.ex.phase(), SwapPhase::BackToPk);
    let mut h = restart(&old.ex, old.view, None, old.now + 1000);
    assert_eq!(h.ex.phase(), SwapPhase::BackToPk);
    h.tick(10);
    assert_eq!(h.commands(), vec![M::MAV_CMD_DO_SET_HOME]);
    h.view.mission_seq = 3;
    h.feed(reached(3));
    assert_eq!(h.outcome, Some(SwapOutcome::Done));
    assert_eq!(h.commands().last(), Some(&M::MAV_CMD_DO_SET_CAM_TRIGG_DIST));
}

#[test]
fn resumed_landing_in_the_air_lands_again() {
    let mut old = Harness::new(flying(3, 0.6));
    old.feed(reached(3));
    old.view.lat_deg = PAD[0];
    old.view.lon_deg = PAD[1];
    old.tick(1000);
    assert_eq!(old.ex.phase(), SwapPhase::Landing);
    old.view.custom_mode = droneport_mav::px4::AutoMode::Land.custom_mode();
    let mut h = restart(&old.ex, old.view, None, old.now + 1000);
    assert_eq!(h.ex.phase(), SwapPhase::Landing);
    h.tick(10);
    assert_eq!(h.commands(), vec![M::MAV_CMD_NAV_LAND]);
    h.view.landed_state = LANDED_ON_GROUND;
    h.view.armed = false;
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    assert_eq!(h.ex.soc_landed(), 0.6);
}

#[test]
fn resume_refuses_what_reconciling_never_returns() {
    let old = swapping(0.6);
    let rec = old.ex.record();
    let view = old.view;
    let at = |phase| crate::persist::ResumeAt {
        phase,
        soc_landed: None,
    };
    let go = |rec: &UavSwapRecord, phase, view: &VehicleView| {
        SwapExecutor::resume(
            rec,
            1,
            at(phase),
            GCS,
            view,
            model(),
            SwapTimeouts::default(),
            0,
        )
        .map(|_| ())
    };
    for p in [SwapPhase::Uploading, SwapPhase::Done, SwapPhase::Failed] {
        assert_eq!(go(&rec, p, &view), Err(ResumeError::Phase(p)));
    }
    let mut empty = rec.clone();
    empty.mission.items.clear();
    assert_eq!(
        go(&empty, SwapPhase::CheckMission, &view),
        Err(ResumeError::NoMission)
    );
    let mut bad = rec.clone();
    bad.resume_seq = 40;
    assert_eq!(
        go(&bad, SwapPhase::CheckMission, &view),
        Err(ResumeError::ResumeSeq(40))
    );
    let mut no_soc = rec.clone();
    no_soc.soc_landed = None;
    let mut blind = view;
    blind.soc = f32::NAN;
    assert_eq!(
        go(&no_soc, SwapPhase::Swapping, &blind),
        Err(ResumeError::NoSoc)
    );
    assert_eq!(
        go(&rec, SwapPhase::Swapping, &blind),
        Ok(()),
        "the recorded SoC"
    );
}

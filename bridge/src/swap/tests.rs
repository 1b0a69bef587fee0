//! SwapExecutor against a scripted vehicle: `FakeVehicle` answers the
//! commands and the mission protocol, the test moves the vehicle's state.

use super::*;
use crate::protocol::testing::{FakeVehicle, GCS, VEHICLE, item};
use mavlink::dialects::common::{MISSION_CURRENT_DATA, MISSION_ITEM_REACHED_DATA, MavCmd as M};

const HOME: [f64; 3] = [49.72, 13.36, 400.0];
const PAD: [f64; 3] = [49.7205, 13.3605, 0.0];
const MISSION_MODE: u32 = 0x0404_0000;
const HOLD_MODE: u32 = 0x0304_0000;
const N: f64 = f64::NAN;

fn mission() -> Vec<MissionItem> {
    vec![
        item(0, 3, 22, [0.0, 0.0, 0.0, N, N, N, 30.0]),
        item(1, 2, 206, [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
        item(2, 3, 16, [0.0, 0.0, 0.0, N, 49.7201, 13.3601, 30.0]),
        item(3, 3, 16, [0.0, 0.0, 0.0, N, 49.7202, 13.3602, 30.0]),
        item(4, 3, 16, [0.0, 0.0, 0.0, N, 49.7203, 13.3603, 30.0]),
        item(5, 2, 20, [0.0; 7]),
    ]
}

fn model() -> FlightModel {
    FlightModel {
        speed_mps: 5.0,
        vertical: None,
        max_flight_time_s: 600.0,
        min_soc: 0.2,
        reserve: 0.2,
    }
}

fn flying(seq: u16, soc: f32) -> VehicleView {
    VehicleView {
        armed: true,
        landed_state: LANDED_IN_AIR,
        custom_mode: MISSION_MODE,
        mission_seq: seq,
        lat_deg: 49.7201,
        lon_deg: 13.3601,
        alt_amsl_m: 430.0,
        soc,
        home_amsl_m: Some(HOME[2]),
        home: Some(HOME),
    }
}

fn order(seq: Option<u16>) -> SwapOrder {
    SwapOrder {
        plan_id: 1,
        uav: 1,
        station: 201,
        pad: PAD,
        swap_time_s: 60.0,
        mission_seq: seq,
    }
}

struct Harness {
    ex: SwapExecutor,
    pk: u16,
    fake: FakeVehicle,
    out: Outbox,
    now: Millis,
    view: VehicleView,
    sent: Vec<MavMessage>,
    outcome: Option<SwapOutcome>,
    /// The station's slots as the bridge core would tell the executor.
    slots: Option<[u8; 16]>,
}

/// Station 201's slots: two charged packs and one charging.
fn station_slots(charges: &[u8]) -> Option<[u8; 16]> {
    let mut s = [255; 16];
    s[..charges.len()].copy_from_slice(charges);
    Some(s)
}

/// The executor for a swap after `pk` of `mission` (opaque id 0x77), as
/// the bridge takes it on for the vehicle in `view`.
fn executor(view: &VehicleView, mission: Vec<MissionItem>, pk: u16) -> SwapExecutor {
    SwapExecutor::new(
        order(Some(pk)),
        GCS,
        view,
        mission,
        0x77,
        model(),
        SwapTimeouts::default(),
    )
    .expect("accepted")
}

impl Harness {
    fn new(view: VehicleView) -> Self {
        let ex = executor(&view, mission(), 3);
        Self::with(view, ex, 3)
    }

    /// The last command sent, which must be a DO_REPOSITION: its target's
    /// (lat, lon, alt AMSL) and where that is from the pad, metres east and
    /// north.
    fn last_reposition(&self) -> ([f64; 3], droneport_model::Point) {
        let MavMessage::COMMAND_INT(r) = self.sent.last().expect("a command") else {
            panic!("{:?}", self.sent)
        };
        assert_eq!(r.command, M::MAV_CMD_DO_REPOSITION);
        let (lat, lon) = (f64::from(r.x) / 1e7, f64::from(r.y) / 1e7);
        let off = EnuFrame::new([PAD[0], PAD[1], 0.0]).to_local(lat, lon, 0.0);
        ([lat, lon, f64::from(r.z)], off)
    }

    /// Armed in Mission mode, in the air, flying to `seq`: how PX4 looks
    /// once MISSION_START took it off the pad.
    fn taken_off(&mut self, seq: u16) {
        self.view.armed = true;
        self.view.custom_mode = MISSION_MODE;
        self.view.landed_state = LANDED_IN_AIR;
        self.view.mission_seq = seq;
        self.tick(500);
    }

    fn with(view: VehicleView, ex: SwapExecutor, pk: u16) -> Self {
        let mut fake = FakeVehicle::new();
        fake.opaque_id = 0x77;
        Harness {
            ex,
            pk,
            fake,
            out: Outbox::new(),
            now: 0,
            view,
            sent: Vec::new(),
            outcome: None,
            slots: station_slots(&[100, 100, 40]),
        }
    }

    fn keep(&mut self, o: Option<SwapOutcome>) {
        if let Some(o) = o {
            assert!(self.outcome.is_none(), "outcome reported twice");
            self.outcome = Some(o);
        }
    }

    /// Delivers what the executor sent to the fake vehicle and its replies
    /// back, until quiet.
    fn pump(&mut self) {
        for _ in 0..1000 {
            let batch: Vec<_> = self.out.drain().collect();
            if batch.is_empty() {
                return;
            }
            for o in batch {
                assert_eq!(o.target_system, 1);
                self.sent.push(o.msg.clone());
                for r in self.fake.handle(self.now, &o.msg) {
                    self.now += 5;
                    let v = self.view;
                    self.ex.set_station_slots(self.slots, true);
                    let res = self.ex.on_message(self.now, VEHICLE, &r, &v, &mut self.out);
                    self.keep(res);
                }
            }
        }
        panic!("no end");
    }

    fn feed(&mut self, msg: MavMessage) {
        self.now += 10;
        let v = self.view;
        self.ex.set_station_slots(self.slots, true);
        let r = self
            .ex
            .on_message(self.now, VEHICLE, &msg, &v, &mut self.out);
        self.keep(r);
        self.pump();
    }

    fn tick(&mut self, dt: Millis) {
        self.now += dt;
        let v = self.view;
        self.ex.set_station_slots(self.slots, true);
        let r = self.ex.on_tick(self.now, &v, &mut self.out);
        self.keep(r);
        self.pump();
    }

    /// MISSION_STARTs sent so far.
    fn starts(&self) -> usize {
        self.commands()
            .iter()
            .filter(|c| **c == M::MAV_CMD_MISSION_START)
            .count()
    }

    fn commands(&self) -> Vec<M> {
        self.sent
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(d) => Some(d.command),
                MavMessage::COMMAND_INT(d) => Some(d.command),
                _ => None,
            })
            .collect()
    }

    /// The station swapped the pack: a full one in the vehicle, the old
    /// one (22 %) in the slot the fresh one left.
    fn pack_swapped(&mut self) {
        self.view.soc = 1.0;
        self.slots = station_slots(&[22, 100, 40]);
    }

    fn fly_to_pad_and_swap(&mut self) {
        self.feed(reached(self.pk));
        assert_eq!(self.ex.phase(), SwapPhase::ToStation);
        let MavMessage::COMMAND_INT(r) = &self.sent[0] else {
            panic!("{:?}", self.sent)
        };
        assert_eq!(r.command, M::MAV_CMD_DO_REPOSITION);
        assert_eq!((r.x, r.y), (497_205_000, 133_605_000));
        assert_eq!(r.z, 430.0, "home AMSL + Pk's relative altitude");
        assert_eq!(r.param2, 1.0, "CHANGE_MODE");
        // Still on the way: no landing yet.
        self.view.custom_mode = HOLD_MODE;
        self.tick(1000);
        assert_eq!(self.ex.phase(), SwapPhase::ToStation);
        self.view.lat_deg = PAD[0] + 3e-6;
        self.view.lon_deg = PAD[1];
        self.tick(30_000);
        assert_eq!(self.ex.phase(), SwapPhase::Landing);
        assert_eq!(self.commands().last(), Some(&M::MAV_CMD_NAV_LAND));
        self.view.landed_state = LANDED_ON_GROUND;
        self.tick(10_000);
        assert_eq!(self.ex.phase(), SwapPhase::Landing, "still armed");
        self.view.armed = false;
        self.view.mission_seq = 0; // PX4 resets it on disarm
        self.tick(2000);
        assert_eq!(self.ex.phase(), SwapPhase::Swapping);
        self.tick(30_000);
        assert_eq!(self.ex.phase(), SwapPhase::Swapping);
        self.view.soc = 1.0;
        self.tick(1000);
        assert_eq!(
            self.ex.phase(),
            SwapPhase::Swapping,
            "a SoC rise alone is no swap: the station has shown no pack taken"
        );
        // The station's report: the fresh pack's slot holds the old one.
        self.slots = station_slots(&[22, 100, 41]);
        self.tick(1000);
        assert_eq!(self.ex.phase(), SwapPhase::CheckMission);
    }

    fn resume(&mut self) {
        assert_eq!(self.ex.phase(), SwapPhase::Starting);
        let Some(MavMessage::COMMAND_LONG(s)) = self.sent.iter().rev().find(
            |m| matches!(m, MavMessage::COMMAND_LONG(d) if d.command == M::MAV_CMD_MISSION_START),
        ) else {
            panic!("no MISSION_START")
        };
        assert_eq!(s.param1, f32::from(self.pk), "resume at Pk");
        self.view.armed = true;
        self.view.custom_mode = MISSION_MODE;
        self.view.landed_state = LANDED_IN_AIR;
        self.view.mission_seq = self.pk;
        self.tick(500);
        assert_eq!(self.ex.phase(), SwapPhase::BackToPk);
        // Armed on the pad, PX4 moved home there: set back to the mission's.
        let Some(MavMessage::COMMAND_INT(h)) = self.sent.iter().rev().find(
            |m| matches!(m, MavMessage::COMMAND_INT(d) if d.command == M::MAV_CMD_DO_SET_HOME),
        ) else {
            panic!("no DO_SET_HOME: {:?}", self.commands())
        };
        assert_eq!(
            (h.param1, h.x, h.y, h.z),
            (0.0, 497_200_000, 133_600_000, 400.0)
        );
        self.feed(reached(self.pk));
        assert_eq!(self.ex.phase(), SwapPhase::Done);
        assert_eq!(self.outcome, Some(SwapOutcome::Done));
        assert_eq!(
            self.commands().last(),
            Some(&M::MAV_CMD_DO_SET_CAM_TRIGG_DIST),
            "camera trigger distance replayed at Pk"
        );
    }
}

fn reached(seq: u16) -> MavMessage {
    MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq })
}

fn current(seq: u16, total: u16, id: u32) -> MavMessage {
    MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
        seq,
        total,
        mission_id: id,
        ..Default::default()
    })
}

#[test]
fn happy_path() {
    let mut h = Harness::new(flying(3, 0.6));
    assert_eq!(h.ex.phase(), SwapPhase::WaitPk);
    assert_eq!(h.ex.replay().len(), 1);
    h.tick(100);
    h.feed(reached(2));
    assert!(h.sent.is_empty(), "nothing before Pk");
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
    assert!(
        !h.sent
            .iter()
            .any(|m| matches!(m, MavMessage::MISSION_COUNT(_)))
    );
}

#[test]
fn seq_passing_pk_also_triggers() {
    let mut h = Harness::new(flying(3, 0.6));
    h.view.mission_seq = 4;
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
}

#[test]
fn reposition_timeout_returns_to_launch() {
    let mut h = Harness::new(flying(3, 0.6));
    h.feed(reached(3));
    h.tick(SwapTimeouts::default().reposition_ms - 100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    h.tick(200);
    assert_eq!(h.ex.phase(), SwapPhase::Failed);
    let Some(SwapOutcome::Failed { phase, action, .. }) = &h.outcome else {
        panic!("{:?}", h.outcome)
    };
    assert_eq!(
        (*phase, *action),
        (SwapPhase::ToStation, SafeAction::ReturnToLaunch)
    );
    assert_eq!(h.commands().last(), Some(&M::MAV_CMD_NAV_RETURN_TO_LAUNCH));
}

#[test]
fn failure_action_follows_the_config() {
    for (on_failure, action, command) in [
        (
            OnFailure::Land,
            SafeAction::LandInPlace,
            M::MAV_CMD_NAV_LAND,
        ),
        (
            OnFailure::Hold,
            SafeAction::HoldInAir,
            M::MAV_CMD_DO_SET_MODE,
        ),
    ] {
        let mut h = Harness::new(flying(3, 0.6));
        h.ex = SwapExecutor::new(
            order(Some(3)),
            GCS,
            &h.view,
            mission(),
            0x77,
            model(),
            SwapTimeouts::default(),
        )
        .expect("accepted")
        .with_on_failure(on_failure);
        h.feed(reached(3));
        h.tick(SwapTimeouts::default().reposition_ms + 100);
        let Some(SwapOutcome::Failed {
            phase, action: a, ..
        }) = &h.outcome
        else {
            panic!("{:?}", h.outcome)
        };
        assert_eq!((*phase, *a), (SwapPhase::ToStation, action));
        assert_eq!(h.commands().last(), Some(&command), "{on_failure:?}");
        if on_failure == OnFailure::Hold {
            let Some(MavMessage::COMMAND_LONG(c)) = h.sent.last() else {
                panic!("{:?}", h.sent.last())
            };
            assert_eq!((c.param2, c.param3), (4.0, 3.0), "PX4 AUTO.LOITER");
        }
    }
}

#[test]
fn an_overdue_swap_is_waited_for_on_the_pad() {
    let mut h = Harness::new(flying(3, 0.6));
    h.feed(reached(3));
    h.view.lat_deg = PAD[0];
    h.view.lon_deg = PAD[1];
    h.tick(100);
    h.view.landed_state = LANDED_ON_GROUND;
    h.view.armed = false;
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    // Past swap_time_s + swap_extra_s: disarmed on the pad it is safe, the
    // station is slow, not gone: no failure, the pad stays held.
    h.tick(181_000);
    assert_eq!(h.outcome, None);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    // Said again on swap_status, with why it waits.
    assert_eq!(h.ex.take_entered().last(), Some(&SwapPhase::Swapping));
    assert!(
        h.ex.note()
            .is_some_and(|n| n.contains("waiting on the pad"))
    );
    assert_eq!(
        h.commands().last(),
        Some(&M::MAV_CMD_NAV_LAND),
        "nothing sent"
    );
    // The pack comes three times late: the swap goes on.
    h.pack_swapped();
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::CheckMission);
}

#[test]
fn power_cycle_reuploads_then_starts() {
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    // The flight controller rebooted without its mission.
    h.feed(current(0, 0, 0));
    assert!(
        h.sent
            .iter()
            .any(|m| matches!(m, MavMessage::MISSION_COUNT(_)))
    );
    assert_eq!(h.fake.mission.len(), 6, "our copy uploaded");
    assert_eq!(h.ex.phase(), SwapPhase::Uploading);
    assert!(
        !h.commands().contains(&M::MAV_CMD_MISSION_START),
        "no MISSION_START before the vehicle reports the new mission"
    );
    // An old report (no mission yet), another id: still waiting.
    h.feed(current(0, u16::MAX, 0));
    h.feed(current(0, 6, 0x55));
    assert!(!h.commands().contains(&M::MAV_CMD_MISSION_START));
    let id = h.fake.opaque_id;
    h.feed(current(0, 6, id));
    h.resume();
}

#[test]
fn changed_opaque_id_reuploads() {
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x99));
    // Downloaded to compare (the fake has none): ours is uploaded.
    assert!(
        h.sent
            .iter()
            .any(|m| matches!(m, MavMessage::MISSION_REQUEST_LIST(_)))
    );
    assert_eq!(h.fake.mission.len(), 6);
    assert_eq!(h.ex.phase(), SwapPhase::Uploading);
    let id = h.fake.opaque_id;
    h.feed(current(0, 6, id));
    assert_eq!(h.ex.phase(), SwapPhase::Starting);
}

#[test]
fn refused_mission_start_is_retried() {
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.fake.command_result = Some(mavlink::dialects::common::MavResult::MAV_RESULT_DENIED);
    h.feed(current(0, 6, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::Starting, "retried");
    h.tick(START_RETRY_MS);
    assert_eq!(h.starts(), 2);
    // Accepted on a later try.
    h.fake.command_result = Some(mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED);
    h.tick(START_RETRY_MS);
    assert_eq!(h.starts(), 3);
    h.resume();
}

/// A vehicle that refuses MISSION_START past the resume limit stays on
/// the pad (fresh pack, disarmed: safe) and the resume is tried again from
/// the mission check, with the reason said; never an RTL from the pad.
#[test]
fn mission_start_refused_past_the_limit_is_retried_on_the_pad() {
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.fake.command_result = Some(mavlink::dialects::common::MavResult::MAV_RESULT_DENIED);
    h.feed(current(0, 6, 0x77));
    let mut retried = false;
    for _ in 0..40 {
        h.tick(START_RETRY_MS);
        if h.ex.phase() == SwapPhase::CheckMission {
            retried = true;
            assert!(
                h.ex.note().is_some_and(|n| n.contains("resume overdue")),
                "{:?}",
                h.ex.note()
            );
            h.feed(current(0, 6, 0x77));
        }
    }
    assert!(retried, "never went back to the mission check");
    assert_eq!(h.outcome, None, "no failure on the pad");
    assert!(!h.commands().contains(&M::MAV_CMD_NAV_RETURN_TO_LAUNCH));
    let before = h.starts();
    // Accepted at last: resumed from the pad.
    h.fake.command_result = Some(mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED);
    h.tick(START_RETRY_MS);
    if h.ex.phase() == SwapPhase::CheckMission {
        h.feed(current(0, 6, 0x77));
    }
    assert!(h.starts() > before);
    h.resume();
}

#[test]
fn stale_plan_refused() {
    assert!(matches!(
        check_fresh(5, 7),
        Err(Refusal::StalePlan {
            based_on: 5,
            mission_changed_at: 7
        })
    ));
    assert!(check_fresh(7, 7).is_ok());
    assert!(check_fresh(9, 7).is_ok());
}

#[test]
fn passed_pk_refused() {
    let r = SwapExecutor::new(
        order(Some(3)),
        GCS,
        &flying(4, 0.9),
        mission(),
        0,
        model(),
        SwapTimeouts::default(),
    );
    assert_eq!(r.unwrap_err(), Refusal::Passed { pk: 3, current: 4 });
    let r = SwapExecutor::new(
        order(Some(1)),
        GCS,
        &flying(1, 0.9),
        mission(),
        0,
        model(),
        SwapTimeouts::default(),
    );
    assert_eq!(r.unwrap_err(), Refusal::NotAWaypoint(1));
}

#[test]
fn soc_guard_refuses() {
    let mut far = order(Some(4));
    // About 1.1 km away: 220 s at 5 m/s, 0.37 SoC of a 600 s battery.
    far.pad = [49.73, 13.36, 0.0];
    let v = flying(2, 0.5);
    let r = SwapExecutor::new(
        far.clone(),
        GCS,
        &v,
        mission(),
        0,
        model(),
        SwapTimeouts::default(),
    );
    assert!(matches!(r, Err(Refusal::Soc { .. })), "{r:?}");
    let v = flying(2, 0.9);
    assert!(
        SwapExecutor::new(far, GCS, &v, mission(), 0, model(), SwapTimeouts::default()).is_ok()
    );
    // The route to Pk counts: a detour through P2..P4 is longer than the
    // straight line.
    let near = check_soc(&flying(2, 1.0), &mission(), Some(4), PAD, model()).unwrap();
    let direct = check_soc(&flying(2, 1.0), &[], None, PAD, model()).unwrap();
    assert!(near < direct);
}

#[test]
fn replay_takes_latest_of_each_kind() {
    let mut m = mission();
    m.insert(3, item(3, 2, 206, [40.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]));
    m.insert(4, item(4, 2, 178, [1.0, 8.0, -1.0, 0.0, 0.0, 0.0, 0.0]));
    for (i, it) in m.iter_mut().enumerate() {
        it.seq = i as u16;
    }
    let r = replay_items(&m, 6);
    assert_eq!(r.iter().map(|i| i.seq).collect::<Vec<_>>(), vec![3, 4]);
    assert_eq!(r[0].params[0], 40.0);
    assert!(replay_items(&m, 1).is_empty());
}

#[test]
fn timeouts_scale() {
    let t = SwapTimeouts::default().scaled(10.0);
    assert_eq!(t.reposition_ms, 30_000);
    assert_eq!(t.resume_ms, 6000);
}

#[test]
fn landed_but_armed_is_disarmed() {
    let mut h = Harness::new(flying(3, 0.6));
    h.feed(reached(3));
    h.view.lat_deg = PAD[0];
    h.view.lon_deg = PAD[1];
    h.tick(100);
    h.view.landed_state = LANDED_ON_GROUND;
    h.tick(100);
    h.tick(DISARM_AFTER_MS - 200);
    assert_ne!(h.commands().last(), Some(&M::MAV_CMD_COMPONENT_ARM_DISARM));
    h.tick(300);
    h.tick(100);
    assert_eq!(h.commands().last(), Some(&M::MAV_CMD_COMPONENT_ARM_DISARM));
    let n = h.commands().len();
    h.tick(1000);
    assert_eq!(h.commands().len(), n, "once");
    h.view.armed = false;
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
}

/// A survey where W8 is directly followed by a DO_* item (9): PX4 never
/// reports W8 reached, MISSION_CURRENT jumps 8 -> 10.
fn mission_do_after_pk() -> Vec<MissionItem> {
    let mut m = vec![
        item(0, 3, 22, [0.0, 0.0, 0.0, N, N, N, 30.0]),
        item(1, 2, 206, [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
    ];
    for seq in 2..=8u16 {
        let d = f64::from(seq) * 1e-5;
        m.push(item(
            seq,
            3,
            16,
            [0.0, 0.0, 0.0, N, 49.7201 + d, 13.3601, 30.0],
        ));
    }
    m.push(item(9, 2, 178, [1.0, 8.0, -1.0, 0.0, 0.0, 0.0, 0.0]));
    m.push(item(10, 3, 16, [0.0, 0.0, 0.0, N, 49.7211, 13.3601, 30.0]));
    m.push(item(11, 2, 20, [0.0; 7]));
    m
}

fn harness_pk8(view: VehicleView) -> Harness {
    let ex = executor(&view, mission_do_after_pk(), 8);
    Harness::with(view, ex, 8)
}

#[test]
fn mission_current_jump_past_pk_leaves_in_wait_pk() {
    // The tracker already took the seq from the message (the view says 10).
    let mut h = harness_pk8(flying(8, 0.6));
    h.feed(current(8, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::WaitPk);
    h.view.mission_seq = 10;
    h.feed(current(10, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    assert_eq!(h.commands(), vec![M::MAV_CMD_DO_REPOSITION]);
    // The message alone is a trigger too (the view not yet updated).
    let mut h = harness_pk8(flying(8, 0.6));
    h.feed(current(10, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    // Not outside Mission mode (an operator's Hold, a jump by hand).
    let mut h = harness_pk8(flying(8, 0.6));
    h.view.custom_mode = HOLD_MODE;
    h.feed(current(10, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::WaitPk);
}

#[test]
fn mission_current_jump_past_pk_ends_back_to_pk() {
    let mut h = harness_pk8(flying(8, 0.6));
    h.view.mission_seq = 10;
    h.feed(current(10, 12, 0x77));
    h.view.lat_deg = PAD[0];
    h.view.lon_deg = PAD[1];
    h.tick(100);
    h.view.landed_state = LANDED_ON_GROUND;
    h.view.armed = false;
    h.tick(100);
    h.pack_swapped();
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::CheckMission);
    h.feed(current(10, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::Starting);
    // Armed in Mission mode; PX4 (2026) still reports the item it kept
    // over the disarm (10) and re-sends its last reached (8): not "back".
    h.view.armed = true;
    h.view.custom_mode = MISSION_MODE;
    h.view.landed_state = LANDED_IN_AIR;
    h.tick(500);
    assert_eq!(h.ex.phase(), SwapPhase::BackToPk);
    h.feed(current(10, 12, 0x77));
    h.feed(reached(8));
    assert_eq!(h.ex.phase(), SwapPhase::BackToPk, "stale reports");
    // MISSION_START(8) took effect, then W8 passed without a report.
    h.view.mission_seq = 8;
    h.feed(current(8, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::BackToPk);
    h.view.mission_seq = 10;
    h.feed(current(10, 12, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::Done);
    // Not PX4 (no autopilot given): the DO_* state before 8 is replayed.
    assert_eq!(h.commands().last(), Some(&M::MAV_CMD_DO_SET_CAM_TRIGG_DIST));
}

#[test]
fn camera_replay_is_fire_and_forget() {
    let mut m = mission();
    m.insert(2, item(2, 2, 530, [0.0, 1.0, N, N, 0.0, 0.0, N]));
    m.insert(3, item(3, 2, 178, [1.0, 8.0, -1.0, 0.0, 0.0, 0.0, 0.0]));
    for (i, it) in m.iter_mut().enumerate() {
        it.seq = i as u16;
    }
    let view = flying(5, 0.6);
    let ex = executor(&view, m, 5);
    let mut h = Harness::with(view, ex, 5);
    h.fly_to_pad_and_swap();
    h.feed(current(0, 8, 0x77));
    // The vehicle answers no command from now on, as PX4 for cameras.
    let resume_without_acks = |h: &mut Harness| {
        h.taken_off(5);
        assert_eq!(h.ex.phase(), SwapPhase::BackToPk);
        h.tick(100); // DO_SET_HOME acknowledged
        h.fake.command_result = None;
        h.feed(reached(5));
    };
    resume_without_acks(&mut h);
    // SET_CAMERA_MODE and TRIGG_DIST went out at once, DO_CHANGE_SPEED
    // waits for its ACK.
    let count = |h: &Harness, c| h.commands().iter().filter(|x| **x == c).count();
    assert_eq!(count(&h, M::MAV_CMD_SET_CAMERA_MODE), 1);
    assert_eq!(count(&h, M::MAV_CMD_DO_SET_CAM_TRIGG_DIST), 1);
    assert_eq!(h.ex.phase(), SwapPhase::Restoring);
    for _ in 0..10 {
        h.tick(1000);
    }
    // The speed command timed out after its retries (logged), the swap is
    // done, and no camera command was ever re-sent.
    assert_eq!(h.outcome, Some(SwapOutcome::Done));
    assert_eq!(count(&h, M::MAV_CMD_SET_CAMERA_MODE), 1);
    assert_eq!(count(&h, M::MAV_CMD_DO_SET_CAM_TRIGG_DIST), 1);
    assert!(count(&h, M::MAV_CMD_DO_CHANGE_SPEED) > 1, "retried");
    // Camera commands only: done on reaching Pk, without any ACK.
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x77));
    h.view.mission_seq = 3;
    resume_without_acks_pk3(&mut h);
    assert_eq!(h.outcome, Some(SwapOutcome::Done));
    assert_eq!(count(&h, M::MAV_CMD_DO_SET_CAM_TRIGG_DIST), 1);
}

fn resume_without_acks_pk3(h: &mut Harness) {
    h.view.armed = true;
    h.view.custom_mode = MISSION_MODE;
    h.view.landed_state = LANDED_IN_AIR;
    h.tick(500);
    h.tick(100);
    h.fake.command_result = None;
    h.feed(reached(3));
}

#[test]
fn px4_replays_do_items_itself() {
    let view = flying(3, 0.6);
    let mk = |autopilot| executor(&view, mission(), 3).with_autopilot(autopilot);
    assert!(mk(Some(AUTOPILOT_PX4)).replay().is_empty());
    assert_eq!(mk(Some(3)).replay().len(), 1, "ArduPilot keeps the replay");
    assert_eq!(mk(Some(0)).replay().len(), 1, "MAVSDK (generic) keeps it");
    assert_eq!(mk(None).replay().len(), 1);
    let mut h = Harness::with(view, mk(Some(AUTOPILOT_PX4)), 3);
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x77));
    h.taken_off(3);
    h.feed(reached(3));
    assert_eq!(h.outcome, Some(SwapOutcome::Done));
    assert_eq!(
        h.commands(),
        vec![
            M::MAV_CMD_DO_REPOSITION,
            M::MAV_CMD_NAV_LAND,
            M::MAV_CMD_MISSION_START,
            M::MAV_CMD_DO_SET_HOME,
        ],
        "no DO_* replay for PX4"
    );
}

#[test]
fn restore_home_can_be_off() {
    let view = flying(3, 0.6);
    let ex = executor(&view, mission(), 3).with_restore_home(false);
    let mut h = Harness::with(view, ex, 3);
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x77));
    h.taken_off(3);
    assert_eq!(h.ex.phase(), SwapPhase::BackToPk);
    h.feed(reached(3));
    assert_eq!(h.outcome, Some(SwapOutcome::Done));
    assert!(!h.commands().contains(&M::MAV_CMD_DO_SET_HOME));
}

#[test]
fn same_mission_under_new_id_is_not_reuploaded() {
    let mut h = Harness::new(flying(3, 0.6));
    // On board: our mission, stored in frame 6, under another opaque id.
    h.fake.mission = mission()
        .iter()
        .map(|it| {
            let mut it = *it;
            if it.frame == 3 {
                it.frame = 6;
            }
            droneport_mav::convert::to_mission_item_int(&it, 191, 191).unwrap()
        })
        .collect();
    h.fake.opaque_id = 0x99;
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x99));
    assert!(
        !h.sent
            .iter()
            .any(|m| matches!(m, MavMessage::MISSION_COUNT(_))),
        "no re-upload"
    );
    h.resume();
    // A really different mission under the new id is replaced.
    let mut h = Harness::new(flying(3, 0.6));
    let mut other = mission();
    other[3].params[6] = 45.0;
    h.fake.mission = other
        .iter()
        .map(|it| droneport_mav::convert::to_mission_item_int(it, 191, 191).unwrap())
        .collect();
    h.fake.opaque_id = 0x99;
    h.fly_to_pad_and_swap();
    h.feed(current(0, 6, 0x99));
    assert!(
        h.sent
            .iter()
            .any(|m| matches!(m, MavMessage::MISSION_COUNT(_)))
    );
    assert_eq!(h.fake.mission[3].z, 30.0, "ours back on board");
}

#[test]
fn mission_start_denied_no_valid_mission_is_retried_others_fail() {
    use mavlink::dialects::common::MavResult as R;
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.fake.command_result = Some(R::MAV_RESULT_TEMPORARILY_REJECTED);
    h.feed(current(0, 6, 0x77));
    h.tick(START_RETRY_MS);
    h.fake.command_result = Some(R::MAV_RESULT_ACCEPTED);
    h.tick(START_RETRY_MS);
    h.resume();
    // UNSUPPORTED will not go away: fail at once, on the ground.
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.fake.command_result = Some(R::MAV_RESULT_UNSUPPORTED);
    h.feed(current(0, 6, 0x77));
    let Some(SwapOutcome::Failed { phase, action, .. }) = &h.outcome else {
        panic!("{:?}", h.outcome)
    };
    assert_eq!(
        (*phase, *action),
        (SwapPhase::Starting, SafeAction::HoldOnGround)
    );
}

/// Swaps resumed after a bridge restart.
mod resume;

#[test]
fn a_held_pad_is_waited_for_near_it_then_approached() {
    let mut h = Harness::new(flying(3, 0.6));
    h.ex.set_pad_clear(false);
    h.feed(reached(3));
    assert_eq!(h.ex.phase(), SwapPhase::WaitPad);
    // The hold: a reposition at cruise altitude, HOLD_STANDOFF_M from the
    // pad on the line from the UAV to it (not where the UAV is).
    let (_, hold) = h.last_reposition();
    let frame = EnuFrame::new([PAD[0], PAD[1], 0.0]);
    assert!(
        (hold.x.hypot(hold.y) - HOLD_STANDOFF_M).abs() < 0.5,
        "{hold:?}"
    );
    let uav = frame.to_local(49.7201, 13.3601, 0.0);
    let cos = (hold.x * uav.x + hold.y * uav.y) / (hold.x.hypot(hold.y) * uav.x.hypot(uav.y));
    assert!(cos > 0.999, "on the way from the UAV: {cos}");
    // Clear: on to the pad itself.
    h.ex.set_pad_clear(true);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    let (_, pad) = h.last_reposition();
    assert!(pad.x.hypot(pad.y) < 0.5, "{pad:?}");
}

/// On its way in, another UAV appears on or over the pad (a failed swap's
/// RTL landing back on it): it backs out to the stand-off and waits,
/// never descending onto it; clear again, it goes on.
#[test]
fn a_uav_on_its_way_backs_out_when_another_is_over_the_pad() {
    let mut h = Harness::new(flying(3, 0.6));
    h.feed(reached(3));
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    h.view.custom_mode = HOLD_MODE;
    // Nearly over the pad when it learns of the other UAV.
    h.view.lat_deg = PAD[0] + 5e-5;
    h.view.lon_deg = PAD[1];
    h.ex.set_pad_clear(false);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::WaitPad);
    assert!(!h.commands().contains(&M::MAV_CMD_NAV_LAND));
    let (_, hold) = h.last_reposition();
    assert!(
        (hold.x.hypot(hold.y) - HOLD_STANDOFF_M).abs() < 0.5 && hold.y > 0.0,
        "backs out north, the side it came from: {hold:?}"
    );
    h.ex.set_pad_clear(true);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
}

/// Waiting for a held pad: flown to the stand-off at cruise, it goes down
/// there to the holding altitude (the pad's + `HOP_ALT_M`: PX4 lands
/// slowly, and the approach and a landing from there are short), and once
/// the pad is clear it flies to it level at that altitude.
#[test]
fn a_uav_waiting_for_a_pad_holds_low_at_the_stand_off() {
    use droneport_model::live::HOP_ALT_M;
    let mut h = Harness::new(flying(3, 0.6));
    h.ex.set_pad_clear(false);
    h.feed(reached(3));
    assert_eq!(h.ex.phase(), SwapPhase::WaitPad);
    let ([lat, lon, alt], _) = h.last_reposition();
    assert_eq!(alt, 430.0, "to the stand-off at cruise");
    // Not yet there: nothing more.
    let sent = h.sent.len();
    h.tick(100);
    assert_eq!(h.sent.len(), sent);
    // At the stand-off: down to 10 m over the pad (home 400 m AMSL, the
    // pad at the home's height).
    h.view.lat_deg = lat;
    h.view.lon_deg = lon;
    h.view.custom_mode = HOLD_MODE;
    h.tick(100);
    let ([_, _, alt], at) = h.last_reposition();
    assert!((alt - (400.0 + HOP_ALT_M)).abs() < 1e-3, "{alt}");
    assert!((at.x.hypot(at.y) - HOLD_STANDOFF_M).abs() < 0.5, "{at:?}");
    // Down there, the pad clear: level to the pad at that altitude.
    h.view.alt_amsl_m = 400.0 + HOP_ALT_M;
    h.ex.set_pad_clear(true);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
    let ([_, _, alt], pad) = h.last_reposition();
    assert!((alt - (400.0 + HOP_ALT_M)).abs() < 1e-3, "{alt}");
    assert!(pad.xy().norm() < 0.5, "{pad:?}");
}

/// Its ACK lost, MISSION_START is seen working all the same: armed in
/// AUTO.MISSION after it, the UAV is on its way back.
#[test]
fn a_mission_start_whose_ack_is_lost_counts_once_armed_in_mission() {
    let mut h = Harness::new(flying(3, 0.6));
    h.fly_to_pad_and_swap();
    h.fake.command_result = None; // never answers
    h.feed(current(0, 6, 0x77));
    assert_eq!(h.ex.phase(), SwapPhase::Starting);
    h.view.armed = true;
    h.view.custom_mode = MISSION_MODE;
    h.view.landed_state = LANDED_IN_AIR;
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::BackToPk);
}

#[test]
fn a_swap_leaves_before_pk_once_pk_no_longer_keeps_the_reserve() {
    // At seq 2, Pk 4: with the configured drain it goes on to Pk.
    let view = flying(2, 0.6);
    let mut h = Harness::with(view, executor(&view, mission(), 4), 4);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::WaitPk);
    // Learned: it drains so much faster that from Pk the reserve is gone,
    // while from here it is not: it leaves now.
    let now = predict_soc(&h.view, &[], None, PAD, model()).unwrap();
    let at_pk = predict_soc(&h.view, &mission(), Some(4), PAD, model()).unwrap();
    assert!(at_pk < now, "Pk is further from the pad than here");
    h.ex.set_model(FlightModel {
        reserve: (now + at_pk) / 2.0,
        ..model()
    });
    h.ex.set_pad_clear(true);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation);
}

#[test]
fn a_swap_whose_pk_is_too_late_leaves_to_hold_by_its_held_pad() {
    // As above, but the pad is held: flown on to Pk the pad would be out
    // of reach once free; it leaves now and holds by it.
    let view = flying(2, 0.6);
    let mut h = Harness::with(view, executor(&view, mission(), 4), 4);
    let now = predict_soc(&h.view, &[], None, PAD, model()).unwrap();
    let at_pk = predict_soc(&h.view, &mission(), Some(4), PAD, model()).unwrap();
    h.ex.set_model(FlightModel {
        reserve: (now + at_pk) / 2.0,
        ..model()
    });
    h.ex.set_pad_clear(false);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::WaitPad);
    // With the reserve kept from Pk it flies on to Pk instead.
    let mut h = Harness::with(view, executor(&view, mission(), 4), 4);
    h.ex.set_pad_clear(false);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::WaitPk);
}

/// The reserve guard's swap of a UAV flying its RTL (seq 5: no waypoint
/// left), with packs of `max_flight_time_s`, flown until the fresh pack is
/// in: what it does next.
fn guard_swap_on_the_rtl(max_flight_time_s: f64) -> Harness {
    let view = flying(5, 0.3);
    let model = FlightModel {
        max_flight_time_s,
        ..model()
    };
    let ex = SwapExecutor::new_emergency(
        order(None),
        GCS,
        &view,
        mission(),
        0x77,
        model,
        SwapTimeouts::default(),
    )
    .expect("the guard's swap is taken on");
    assert_eq!(
        ex.resume_seq(),
        4,
        "re-flies the last waypoint, if anything"
    );
    let mut h = Harness::with(view, ex, 4);
    h.tick(100);
    assert_eq!(h.ex.phase(), SwapPhase::ToStation, "leaves at once");
    h.view.custom_mode = HOLD_MODE;
    h.view.lat_deg = PAD[0] + 3e-6;
    h.view.lon_deg = PAD[1];
    h.tick(30_000);
    assert_eq!(h.ex.phase(), SwapPhase::Landing);
    h.view.landed_state = LANDED_ON_GROUND;
    h.view.armed = false;
    h.view.alt_amsl_m = HOME[2];
    h.tick(2000);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    h.pack_swapped();
    h.tick(1000);
    h
}

/// Its survey flown, a UAV whose return from the pad would end below min
/// SoC even on the fresh pack stays parked there, disarmed, with the
/// reason (re-flying the last waypoint to be diverted again on the way
/// home was a swap after every swap, forever); one whose return makes it
/// resumes.
#[test]
fn a_uav_whose_survey_is_flown_parks_when_the_return_would_not_make_it() {
    let mut h = guard_swap_on_the_rtl(20.0);
    assert_eq!(h.ex.phase(), SwapPhase::Failed);
    let Some(SwapOutcome::Failed { action, reason, .. }) = &h.outcome else {
        panic!("{:?}", h.outcome)
    };
    assert_eq!(*action, SafeAction::HoldOnGround);
    assert!(reason.contains("parked on the pad"), "{reason}");
    h.tick(60_000);
    assert_eq!(h.starts(), 0, "never started again");

    let h = guard_swap_on_the_rtl(600.0);
    assert_eq!(
        h.ex.phase(),
        SwapPhase::CheckMission,
        "home is in reach: resumes"
    );
    assert_eq!(h.outcome, None);
}

/// Issue 10: a spoofed SoC drop on a UAV on the pad (3 % at landing, its
/// real 60 % after) looked like a swap, and the bridge restarted the
/// mission on the old pack. Without the station's slots showing a pack
/// taken the executor stays in Swapping (disarmed on the pad, safe).
#[test]
fn a_spoofed_soc_drop_on_the_pad_is_no_swap() {
    let mut h = Harness::new(flying(3, 0.6));
    h.feed(reached(3));
    h.view.lat_deg = PAD[0];
    h.view.lon_deg = PAD[1];
    h.tick(1000);
    h.view.landed_state = LANDED_ON_GROUND;
    h.view.armed = false;
    h.view.soc = 0.03;
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    assert_eq!(h.ex.soc_landed(), 0.03);
    // The real SoC again: a "rise" of 0.57, and no pack taken.
    h.view.soc = 0.6;
    for _ in 0..60 {
        h.tick(1000);
    }
    assert_eq!(h.ex.phase(), SwapPhase::Swapping);
    assert_eq!(h.starts(), 0, "no MISSION_START on the old pack");
    // The station swaps: the swap goes on.
    h.pack_swapped();
    h.tick(1000);
    assert_eq!(h.ex.phase(), SwapPhase::CheckMission);
}

//! The per-vehicle picker: which swap, stale plans, replacement.

use super::*;
use crate::protocol::testing::{GCS, item};
use crate::swap::{LANDED_IN_AIR, LANDED_ON_GROUND, SwapPhase};
use mavlink::dialects::common::{MISSION_ITEM_REACHED_DATA, MavMessage};
use shared_types::ipc::PlanSwap;

const N: f64 = f64::NAN;

fn deployment() -> Deployment {
    toml::from_str(
        r#"
name = "t"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[vehicle]]
sysid = 1
endpoint = "udpout:127.0.0.1:1"
speed_mps = 5.0
max_flight_time_s = 600.0
[[station]]
sysid = 201
endpoint = "udpout:127.0.0.1:2"
position = [49.7205, 13.3605, 0.0]
swap_time_s = 60.0
[[station]]
sysid = 202
endpoint = "udpout:127.0.0.1:3"
position = [49.7204, 13.3604, 0.0]
swap_time_s = 60.0
"#,
    )
    .unwrap()
}

fn mission() -> MissionMsg {
    let mut items = vec![item(0, 3, 22, [0.0, 0.0, 0.0, N, N, N, 30.0])];
    for s in 1..8u16 {
        let d = f64::from(s) * 1e-4;
        items.push(item(
            s,
            3,
            16,
            [0.0, 0.0, 0.0, N, 49.72 + d, 13.36 + d, 30.0],
        ));
    }
    MissionMsg {
        sysid: 1,
        mission_version: 1,
        opaque_id: 9,
        items,
    }
}

fn state(seq: u16, version: u64) -> VehicleState {
    let mut s = VehicleState::unknown(1);
    s.armed = 1;
    s.landed_state = LANDED_IN_AIR;
    s.link_ok = 1;
    s.custom_mode = 0x0404_0000;
    s.mission_seq = seq;
    s.mission_count = 8;
    s.mission_version = 1;
    s.lat_deg = 49.7201;
    s.lon_deg = 13.3601;
    s.alt_amsl_m = 30.0;
    s.rel_alt_m = 30.0;
    s.soc = 0.9;
    s.state_version = version;
    s
}

fn swap(station: u8, seq: u16) -> PlanSwap {
    PlanSwap {
        uav: 1,
        station,
        after_waypoint: u32::from(seq),
        mission_seq: Some(seq),
        depart_s: 0.0,
        arrive_station_s: 0.0,
        resume_s: 0.0,
    }
}

fn plan(id: u64, based_on: u64, swaps: Vec<PlanSwap>) -> PlanMsg {
    PlanMsg {
        plan_id: id,
        planner_epoch: 1,
        based_on_state_version: based_on,
        status: PlanStatus::Optimal,
        energy_soc: 0.1,
        bound: 0.1,
        swaps,
        created_us: 0,
    }
}

/// The picker's context and one vehicle's input, as the tests feed them.
fn parts<'a>(
    d: &'a Deployment,
    m: &'a MissionMsg,
    s: &'a VehicleState,
) -> (ExecContext<'a>, VehicleInput<'a>) {
    let ctx = ExecContext {
        deployment: d,
        local: GCS,
        timeouts: SwapTimeouts::default(),
        time_scale: 1.0,
        world: None,
    };
    let input = VehicleInput {
        state: s,
        home: Some([49.72, 13.36, 0.0]),
        mission: Some(m),
        downloading: false,
        autopilot: None,
    };
    (ctx, input)
}

struct T {
    d: Deployment,
    m: MissionMsg,
    ex: VehicleExec,
}

impl T {
    fn new() -> Self {
        let ex = VehicleExec {
            mission_version: Some(1),
            mission_changed_at: 10,
            ..VehicleExec::default()
        };
        T {
            d: deployment(),
            m: mission(),
            ex,
        }
    }

    fn pick(&mut self, p: &PlanMsg, s: &VehicleState) {
        let (ctx, input) = parts(&self.d, &self.m, s);
        ctx.pick(p, &input, &mut self.ex);
    }

    /// The reserve guard's swap to `station`, leaving now.
    fn guard(&mut self, station: u8, predicted_soc: f64, s: &VehicleState) {
        let (ctx, input) = parts(&self.d, &self.m, s);
        ctx.guard(station, false, predicted_soc, "test", &input, &mut self.ex);
    }

    fn pending(&self) -> Option<(u8, Option<u16>)> {
        self.ex
            .swap
            .as_ref()
            .map(|s| (s.order().station, s.order().mission_seq))
    }
}

#[test]
fn picks_the_first_swap_ahead() {
    let mut t = T::new();
    t.pick(
        &plan(1, 12, vec![swap(201, 2), swap(202, 5)]),
        &state(3, 12),
    );
    assert_eq!(t.pending(), Some((202, Some(5))), "seq 2 is behind");
}

#[test]
fn stale_plan_is_not_executed() {
    let mut t = T::new();
    t.pick(&plan(1, 9, vec![swap(201, 5)]), &state(3, 12));
    assert_eq!(t.pending(), None);
    // The next plan, computed from the new mission, is.
    t.pick(&plan(2, 10, vec![swap(201, 5)]), &state(3, 12));
    assert_eq!(t.pending(), Some((201, Some(5))));
}

#[test]
fn incomplete_vehicle_waits_without_consuming_the_plan() {
    let mut t = T::new();
    let mut s = state(3, 12);
    s.soc = f32::NAN;
    let p = plan(1, 12, vec![swap(201, 5)]);
    t.pick(&p, &s);
    assert_eq!(t.pending(), None);
    t.pick(&p, &state(3, 12));
    assert_eq!(t.pending(), Some((201, Some(5))));
}

#[test]
fn new_plan_replaces_a_pending_swap_but_not_one_in_progress() {
    let mut t = T::new();
    t.pick(&plan(1, 12, vec![swap(201, 5)]), &state(3, 12));
    t.pick(&plan(2, 13, vec![swap(202, 6)]), &state(3, 13));
    assert_eq!(t.pending(), Some((202, Some(6))), "replaced");
    t.pick(&plan(3, 14, vec![]), &state(3, 14));
    assert_eq!(t.pending(), None, "dropped: no swap in the new plan");

    t.pick(&plan(4, 15, vec![swap(201, 5)]), &state(3, 15));
    // Pk reached: the swap starts.
    let view = VehicleView::new(&state(5, 15), Some([49.72, 13.36, 0.0]));
    let mut out = Outbox::new();
    let reached = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 5 });
    let s = t.ex.swap.as_mut().unwrap();
    s.on_message(0, Peer::autopilot(1), &reached, &view, &mut out);
    assert_eq!(s.phase(), SwapPhase::ToStation);
    t.pick(&plan(5, 16, vec![swap(202, 7)]), &state(6, 16));
    assert_eq!(t.pending(), Some((201, Some(5))), "in progress: kept");
}

#[test]
fn finished_swap_is_not_repeated() {
    let mut t = T::new();
    let p = plan(1, 12, vec![swap(201, 4), swap(202, 6)]);
    t.pick(&p, &state(3, 12));
    assert_eq!(t.pending(), Some((201, Some(4))));
    t.ex.on_outcome(1, SwapOutcome::Done, 1, 15);
    // The vehicle is back at Pk = 4 (its seq not yet past it).
    t.pick(&p, &state(4, 20));
    assert_eq!(t.pending(), Some((202, Some(6))));
}

#[test]
fn leave_now_after_a_swap_only_from_a_plan_that_knows_it_ended() {
    let mut t = T::new();
    let leave_now = PlanSwap {
        mission_seq: None,
        after_waypoint: 0,
        ..swap(201, 0)
    };
    t.pick(&plan(1, 12, vec![swap(201, 4)]), &state(3, 12));
    assert_eq!(t.pending(), Some((201, Some(4))));
    t.ex.on_outcome(1, SwapOutcome::Done, 1, 30);
    // Computed before the end (state 25): its "leave now" is the swap
    // just done.
    t.pick(&plan(2, 25, vec![leave_now]), &state(5, 31));
    assert_eq!(t.pending(), None);
    // Computed after it: a real new swap, taken on.
    t.pick(&plan(3, 31, vec![leave_now]), &state(5, 31));
    assert_eq!(t.pending(), Some((201, None)));
}

#[test]
fn start_missions_once_ready() {
    let m = mission();
    let mut s = state(0, 3);
    s.armed = 0;
    s.landed_state = LANDED_ON_GROUND;
    let mut ex = VehicleExec::default();
    let mut out = Outbox::new();
    let mut input = VehicleInput {
        state: &s,
        home: None,
        mission: Some(&m),
        downloading: false,
        autopilot: None,
    };
    maybe_start(0, &input, &mut ex, GCS, &mut out);
    assert!(out.is_empty(), "home unknown");
    // 13 m from its home (on a station pad, say): never started.
    input.home = Some([49.72, 13.36, 0.0]);
    maybe_start(0, &input, &mut ex, GCS, &mut out);
    assert!(out.is_empty(), "not at home");
    // At home, but its mission begun (PX4 keeps the current item).
    input.home = Some([s.lat_deg, s.lon_deg + 0.00003, 0.0]);
    let mut begun = s;
    begun.mission_seq = 4;
    maybe_start(
        0,
        &VehicleInput {
            state: &begun,
            ..input
        },
        &mut ex,
        GCS,
        &mut out,
    );
    assert!(out.is_empty(), "mission begun");
    maybe_start(0, &input, &mut ex, GCS, &mut out);
    assert_eq!(out.len(), 1, "at home (2 m), not begun");
    assert!(matches!(&out.as_slice()[0].msg,
        MavMessage::COMMAND_LONG(d) if d.command == mavlink::dialects::common::MavCmd::MAV_CMD_MISSION_START && d.param1 == 0.0));
    on_start_outcome(
        10,
        1,
        CommandOutcome::Denied(mavlink::dialects::common::MavResult::MAV_RESULT_DENIED),
        &mut ex,
    );
    out.drain();
    maybe_start(100, &input, &mut ex, GCS, &mut out);
    assert!(out.is_empty(), "retry later");
    maybe_start(10 + START_RETRY_MS, &input, &mut ex, GCS, &mut out);
    assert_eq!(out.len(), 1);
    ex.start_cmd = None;
    on_start_outcome(3000, 1, CommandOutcome::Accepted, &mut ex);
    out.drain();
    maybe_start(10_000, &input, &mut ex, GCS, &mut out);
    assert!(out.is_empty(), "once");
}

/// (holder, swapping) of the bridge core's reservations.
fn use_of(
    station: u8,
    pad_enu: [f64; 3],
    s: &VehicleState,
    ex: &VehicleExec,
) -> (Option<u8>, bool) {
    let user = crate::core::reservations::PadUser {
        state: s,
        home_enu: None,
        exec: ex,
    };
    crate::core::reservations::pad_holder(station, pad_enu, [user])
        .map_or((None, false), |h| (Some(h.uav), h.swapping))
}

#[test]
fn pad_is_held_from_leaving_for_the_station_and_by_parked_uavs() {
    let mut t = T::new();
    let d = deployment();
    let enu = droneport_model::geo::EnuFrame::new(d.origin);
    let pad = d.stations[0].position;
    let p = enu.to_local(pad[0], pad[1], pad[2]);
    let pad_enu = [p.x, p.y, p.z];
    let mut s = state(3, 12);
    s.local_enu_m = [p.x + 50.0, p.y, 30.0];
    t.pick(&plan(1, 12, vec![swap(201, 5)]), &s);
    assert_eq!(t.pending(), Some((201, Some(5))));
    assert_eq!(
        use_of(201, pad_enu, &s, &t.ex),
        (None, false),
        "a pending swap does not hold the pad"
    );

    // Pk reached: to the station, which holds the pad; over it: landing.
    let mut out = Outbox::new();
    let swap = t.ex.swap.as_mut().unwrap();
    let reached = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 5 });
    let view = VehicleView::new(&s, Some([49.72, 13.36, 0.0]));
    swap.on_message(
        100,
        crate::protocol::testing::VEHICLE,
        &reached,
        &view,
        &mut out,
    );
    assert_eq!(swap.phase(), SwapPhase::ToStation);
    let ack = MavMessage::COMMAND_ACK(mavlink::dialects::common::COMMAND_ACK_DATA {
        command: mavlink::dialects::common::MavCmd::MAV_CMD_DO_REPOSITION,
        result: mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED,
        target_system: GCS.system_id,
        target_component: GCS.component_id,
        ..Default::default()
    });
    swap.on_message(
        150,
        crate::protocol::testing::VEHICLE,
        &ack,
        &view,
        &mut out,
    );
    assert_eq!(
        use_of(201, pad_enu, &s, &t.ex),
        (Some(1), false),
        "on its way, the pad is reserved"
    );
    s.lat_deg = pad[0];
    s.lon_deg = pad[1];
    let view = VehicleView::new(&s, Some([49.72, 13.36, 0.0]));
    let swap = t.ex.swap.as_mut().unwrap();
    swap.on_tick(200, &view, &mut out);
    assert_eq!(swap.phase(), SwapPhase::Landing);
    assert_eq!(use_of(201, pad_enu, &s, &t.ex), (Some(1), false));
    assert_eq!(
        use_of(202, pad_enu, &s, &t.ex),
        (None, false),
        "only its own station"
    );

    // Landed and disarmed: the swap itself.
    s.landed_state = LANDED_ON_GROUND;
    s.armed = 0;
    let view = VehicleView::new(&s, Some([49.72, 13.36, 0.0]));
    let swap = t.ex.swap.as_mut().unwrap();
    swap.on_tick(300, &view, &mut out);
    assert_eq!(swap.phase(), SwapPhase::Swapping);
    assert_eq!(use_of(201, pad_enu, &s, &t.ex), (Some(1), true));

    // Without a swap, a UAV on the ground on the pad still holds it; one
    // on the ground 10 m away does not.
    let idle = VehicleExec::default();
    s.local_enu_m = [p.x + 1.0, p.y - 1.0, 0.0];
    assert_eq!(use_of(201, pad_enu, &s, &idle), (Some(1), false));
    s.local_enu_m = [p.x + 10.0, p.y, 0.0];
    assert_eq!(use_of(201, pad_enu, &s, &idle), (None, false));
}

/// The pad's air column and an RTL that ends on the pad hold it too: a
/// failed swap's RTL from the pad lands back there (PX4 moved home to the
/// pad at arming), and a UAV climbing out of it is still over it.
#[test]
fn pad_is_held_by_uavs_over_it_and_by_an_rtl_that_lands_on_it() {
    use crate::core::reservations::{PadUser, other_occupant, pad_holder};
    use droneport_mav::px4::AutoMode;
    use droneport_model::live::PAD_AIRSPACE_M;
    let d = deployment();
    let enu = droneport_model::geo::EnuFrame::new(d.origin);
    let pad = d.stations[0].position;
    let p = enu.to_local(pad[0], pad[1], pad[2]);
    let pad_enu = [p.x, p.y, p.z];
    let idle = VehicleExec::default();
    let mut s = state(3, 12);
    s.armed = 1;
    s.landed_state = crate::swap::LANDED_IN_AIR;
    let holder = |s: &VehicleState, home: Option<[f64; 3]>| {
        let u = PadUser {
            state: s,
            home_enu: home,
            exec: &idle,
        };
        pad_holder(201, pad_enu, [u]).map(|h| (h.uav, h.parked))
    };
    s.local_enu_m = [p.x + PAD_AIRSPACE_M - 1.0, p.y, p.z + 10.0];
    assert_eq!(holder(&s, None), Some((1, true)), "low in the air column");
    s.local_enu_m = [p.x + PAD_AIRSPACE_M + 1.0, p.y, p.z + 10.0];
    assert_eq!(holder(&s, None), None, "beside it");
    s.local_enu_m = [p.x, p.y, p.z + 50.0];
    assert_eq!(holder(&s, None), None, "passing over on its mission");
    s.custom_mode = AutoMode::Land.custom_mode();
    assert_eq!(holder(&s, None), Some((1, true)), "landing on it");
    s.local_enu_m = [p.x + 300.0, p.y, 50.0];
    s.custom_mode = AutoMode::Rtl.custom_mode();
    assert_eq!(holder(&s, Some(pad_enu)), Some((1, true)), "RTL to the pad");
    let elsewhere = [p.x - 400.0, p.y, 0.0];
    assert_eq!(holder(&s, Some(elsewhere)), None, "RTL elsewhere");
    s.custom_mode = AutoMode::Mission.custom_mode();
    assert_eq!(holder(&s, Some(pad_enu)), None, "not flying its RTL");
    // Whoever holds the pad, another UAV over it is an obstacle; the UAV
    // itself is not.
    s.local_enu_m = [p.x, p.y, p.z + 5.0];
    let users = || {
        [PadUser {
            state: &s,
            home_enu: None,
            exec: &idle,
        }]
    };
    assert_eq!(other_occupant(2, 201, pad_enu, users()), Some(1));
    assert_eq!(other_occupant(1, 201, pad_enu, users()), None);
}

#[test]
fn swap_status_is_reported_once_per_change_and_at_the_end() {
    use shared_types::ipc::{SafeAction, SwapPhase as P};
    let mut t = T::new();
    assert_eq!(t.ex.take_status_change(), None, "no swap, nothing to say");
    let s = state(3, 12);
    t.pick(&plan(4, 12, vec![swap(201, 5)]), &s);
    let st = t.ex.take_status_change().expect("taken on");
    assert_eq!(
        (st.uav, st.station, st.plan_id, st.pk(), st.phase()),
        (1, 201, 4, Some(5), Some(P::WaitPk))
    );
    assert_eq!(t.ex.take_status_change(), None, "no change");

    let mut out = Outbox::new();
    let reached = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 5 });
    let view = VehicleView::new(&s, Some([49.72, 13.36, 0.0]));
    let swap = t.ex.swap.as_mut().unwrap();
    swap.on_message(
        100,
        crate::protocol::testing::VEHICLE,
        &reached,
        &view,
        &mut out,
    );
    let st = t.ex.take_status_change().expect("left at Pk");
    assert_eq!((st.phase(), st.resume_seq), (Some(P::ToStation), 5));
    assert_eq!(t.ex.take_status_change(), None);

    // The reposition times out: the end is reported with its safe action.
    let swap = t.ex.swap.as_mut().unwrap();
    let o = swap
        .on_tick(
            100 + SwapTimeouts::default().reposition_ms + 1,
            &view,
            &mut out,
        )
        .expect("timed out");
    t.ex.on_outcome(1, o, 1, 40);
    let st = t.ex.take_status_change().expect("ended");
    assert_eq!(st.phase(), Some(P::Failed));
    assert_eq!(st.safe_action(), Some(SafeAction::ReturnToLaunch));
    assert!(
        st.reason().starts_with("ToStation: timed out"),
        "{}",
        st.reason()
    );
    assert_eq!(t.ex.take_status_change(), None);
}

/// The reserve guard's swap is kept when a plan with none for the UAV
/// comes (one that left the UAV out); a plan with a swap of its own for
/// it takes over.
#[test]
fn a_guard_swap_stands_until_a_plan_covers_the_uav() {
    let mut t = T::new();
    let s = state(3, 12);
    t.guard(201, 0.25, &s);
    assert_eq!(t.pending(), Some((201, None)), "leaves at once");
    t.pick(&plan(5, 12, vec![]), &s);
    assert_eq!(
        t.pending(),
        Some((201, None)),
        "kept: the plan has none for it"
    );
    t.pick(&plan(6, 12, vec![swap(202, 5)]), &s);
    assert_eq!(t.pending(), Some((202, Some(5))), "the plan's own swap");
}

/// A plan's own swap for the UAV that is refused at take-on (its SoC no
/// longer reaches the plan's station) does not cover it: the reserve
/// guard's swap stands (dropped, the UAV was left holding with no swap
/// until its own failsafe, in a process run at 60x).
#[test]
fn a_refused_plan_swap_leaves_the_guards_swap_standing() {
    let mut t = T::new();
    let mut s = state(3, 12);
    s.soc = 0.21;
    t.guard(201, 0.20, &s);
    assert_eq!(t.pending(), Some((201, None)), "taken on, SoC check or not");
    t.pick(&plan(6, 12, vec![swap(202, 5)]), &s);
    assert_eq!(
        t.pending(),
        Some((201, None)),
        "the refused plan swap leaves it"
    );
    // Without the guard's swap, a refused swap leaves nothing.
    let mut u = T::new();
    u.pick(&plan(6, 12, vec![swap(202, 5)]), &s);
    assert_eq!(u.pending(), None);
}

/// A plan with no swap for a UAV that cannot finish its mission without
/// one has no plan for it (a partial plan): the pending swap of an earlier
/// plan is kept. For a UAV that finishes without one, it is dropped.
#[test]
fn a_plan_without_a_swap_for_a_uav_that_needs_one_keeps_its_pending_swap() {
    for (soc, kept) in [(0.5, true), (0.9, false)] {
        let mut t = T::new();
        // A last waypoint 1.3 km on: 0.43 of a pack.
        t.m.items
            .push(item(8, 3, 16, [0.0, 0.0, 0.0, N, 49.73, 13.37, 30.0]));
        let mut s = state(3, 12);
        s.mission_count = 9;
        s.soc = soc;
        t.pick(&plan(1, 12, vec![swap(201, 5)]), &s);
        assert_eq!(t.pending(), Some((201, Some(5))));
        let mut world = droneport_model::live::WorldModel::default();
        world.update_vehicle(&s);
        world.update_mission(t.m.clone());
        let ctx = ExecContext {
            deployment: &t.d,
            local: GCS,
            timeouts: SwapTimeouts::default(),
            time_scale: 1.0,
            world: Some(&world),
        };
        let input = VehicleInput {
            state: &s,
            home: Some([49.72, 13.36, 0.0]),
            mission: Some(&t.m),
            downloading: false,
            autopilot: None,
        };
        let mut partial = plan(2, 13, vec![]);
        partial.status = PlanStatus::Feasible;
        ctx.pick(&partial, &input, &mut t.ex);
        let expected = kept.then_some((201, Some(5)));
        assert_eq!(t.pending(), expected, "SoC {soc}");
    }
}

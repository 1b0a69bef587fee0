//! The simulator flies what the planner budgets: missions built as
//! `MissionItem` lists go through the model's own scenario validation
//! (`droneport_model::scenario::build`), are flown to the end by the
//! sans-IO [`World`] on a simulated clock, and every route point's time and
//! SoC is compared with `droneport_model::simulate` (no swaps) and
//! `Uav::original_time()`; a station detour is compared with the model's
//! `time_to_station` / `time_from_station`.
//!
//! Tolerance: the simulator flies PX4's horizontal speed profile
//! (acceleration, braking before stops, slowing for corners), which the
//! model's constant speed does not: a time is never sooner than the
//! model's and later by at most what that profile explains
//! ([`PX4_STOP_AND_GO_S`] per route point so far, [`px4_brake_loss_s`] for
//! the stop over a pad), and SoC likewise never higher, lower by at most
//! that time's drain. Beyond that, events are observed at step ends (up to
//! one `DT` late) and degE7 coordinates quantise positions to about a
//! centimetre: [`TOL_S`] = 5 * `DT` = 0.05 s, SoC within
//! `TOL_S / max_flight_time`. Any rule the simulator got wrong (a leg at
//! the wrong speed, a missing hold, an RTL without its climb) is off by
//! more and fails.

use droneport_model::geo::EnuFrame;
use droneport_model::scenario::{
    FrameKind, MissionSource, PlannerSection, ScenarioFile, StationEntry, UavEntry, build,
};
use droneport_model::{Arrival, Point, Scenario, simulate};
use mavlink::dialects::common::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame,
    MavMessage, MavResult, MavType,
};
use shared_types::{MavCmd as Cmd, MavFrame as Frame, MissionItem};
use simulator::{Landed, Mode, Node, World, WorldConfig};

/// Most time PX4's speed profile adds at one waypoint against the model's
/// constant speed: braking along PX4's jerk-limited curve from 5 m/s to a
/// stop (MPC_ACC_HOR 3 m/s², MPC_JERK_AUTO 4 m/s³) and accelerating again
/// lose about 3 s; a corner at speed loses less.
const PX4_STOP_AND_GO_S: f64 = 4.0;
/// The time PX4's braking from `cruise` to a stop at a point loses against
/// flying there at constant `cruise` (the model's leg): the jerk-limited
/// braking curve of PX4's `computeMaxSpeedFromDistance` (MPC_ACC_HOR 3
/// m/s², MPC_JERK_AUTO 4 m/s³), crept at no less than 0.5 m/s, integrated
/// here independently of the simulator; plus 0.25 s for the simulator
/// sampling its speed once per profile step (about 4.45 s from 5 m/s).
fn px4_brake_loss_s(cruise: f64) -> f64 {
    let (a, j) = (3.0, 4.0);
    let b = 4.0 * a * a / j;
    let speed = |d: f64| (0.5 * (-b + (b * b + 8.0 * a * d).sqrt())).clamp(0.5, cruise);
    // From far enough away that the whole curve is flown.
    let (start, h) = (100.0, 1e-4);
    let (mut d, mut t) = (start, 0.0);
    while d > 0.0 {
        d -= speed(d) * h;
        t += h;
    }
    t - start / cruise + 0.25
}

const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 300.0];
const GCS: (u8, u8) = (255, 190);
const DT: f64 = 0.01;
const TOL_S: f64 = 5.0 * DT;
const MAX_FLIGHT_S: f64 = 1200.0;
const V: Node = Node::Vehicle(0);

fn lat_lon(east: f64, north: f64) -> (f64, f64) {
    let g = EnuFrame::new(ORIGIN).to_geodetic(&Point::new(east, north, 0.0));
    (g[0], g[1])
}

/// A positional item at local (east, north), `alt` above home (frame 3).
fn at(command: u16, east: f64, north: f64, alt: f64, p: [f64; 4]) -> MissionItem {
    let (lat, lon) = lat_lon(east, north);
    MissionItem {
        seq: 0,
        current: false,
        frame: Frame::GLOBAL_RELATIVE_ALT,
        command,
        params: [p[0], p[1], p[2], p[3], lat, lon, alt],
        autocontinue: true,
    }
}

fn wp(east: f64, north: f64, alt: f64) -> MissionItem {
    at(Cmd::NAV_WAYPOINT, east, north, alt, [0.0; 4])
}

/// A non-positional item (frame MISSION, NaN x/y as QGroundControl writes).
fn cmd(command: u16, p1: f64, p2: f64) -> MissionItem {
    MissionItem {
        seq: 0,
        current: false,
        frame: Frame::MISSION,
        command,
        params: [p1, p2, 0.0, 0.0, f64::NAN, f64::NAN, f64::NAN],
        autocontinue: true,
    }
}

fn change_speed(kind: f64, value: f64) -> MissionItem {
    cmd(178, kind, value)
}

fn rtl() -> MissionItem {
    cmd(Cmd::NAV_RETURN_TO_LAUNCH, 0.0, 0.0)
}

/// Numbered from 0 (the vehicle stores them so; no QGC home row).
fn numbered(mut items: Vec<MissionItem>) -> Vec<MissionItem> {
    for (i, it) in items.iter_mut().enumerate() {
        it.seq = i as u16;
    }
    items
}

/// One UAV on the ground at local `p0` (altitude 0) flying `items`, with
/// `rates` (climb, descent) if given; `stations` at local points.
fn scenario(
    p0: (f64, f64),
    speed_mps: f64,
    rates: Option<(f64, f64)>,
    items: &[MissionItem],
    stations: &[Point],
) -> Scenario {
    let (lat, lon) = lat_lon(p0.0, p0.1);
    let file = ScenarioFile {
        name: Some("agreement".into()),
        frame: FrameKind::Geodetic,
        origin: Some(ORIGIN.to_vec()),
        planner: PlannerSection {
            min_soc: 0.2,
            safety_margin_s: 0.0,
            max_leg_to_station_s: None,
        },
        uavs: vec![UavEntry {
            id: 1,
            speed_mps,
            max_flight_time_s: MAX_FLIGHT_S,
            soc: 1.0,
            position: vec![lat, lon, 0.0],
            mission: Some("m".into()),
            climb_mps: rates.map(|r| r.0),
            descent_mps: rates.map(|r| r.1),
            ..UavEntry::default()
        }],
        stations: stations
            .iter()
            .enumerate()
            .map(|(j, s)| {
                let g = EnuFrame::new(ORIGIN).to_geodetic(s);
                StationEntry {
                    id: 201 + j as i64,
                    position: vec![g[0], g[1], g[2]],
                    batteries: 2,
                    swap_time_s: 30.0,
                }
            })
            .collect(),
    };
    let missions = [("m".to_string(), items.to_vec())];
    build(
        &file,
        "agreement.toml".as_ref(),
        MissionSource::Memory(&missions),
        "agreement",
    )
    .expect("valid scenario")
}

fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    })
}

fn long(command: MavCmd, p: [f32; 7]) -> MavMessage {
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

fn accepted(w: &mut World, msg: &MavMessage) {
    let out = w.handle(V, msg, GCS);
    let ack = out.iter().find_map(|m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    });
    assert_eq!(ack, Some(MavResult::MAV_RESULT_ACCEPTED), "{out:?}");
}

/// The world with a GCS heartbeat every simulated second.
struct Run {
    w: World,
    /// (seq, time, SoC) of every MISSION_ITEM_REACHED, first report only.
    reached: Vec<(u16, f64, f64)>,
}

impl Run {
    fn new(sc: &Scenario) -> Run {
        let mut w = World::from_scenario(sc, WorldConfig::default());
        w.handle(V, &gcs_heartbeat(), GCS);
        Run {
            w,
            reached: Vec::new(),
        }
    }

    fn step(&mut self) {
        let before = (self.w.now() / 1.0).floor();
        for (node, m) in self.w.step(DT) {
            if let (Node::Vehicle(0), MavMessage::MISSION_ITEM_REACHED(r)) = (node, m)
                && !self.reached.iter().any(|x| x.0 == r.seq)
            {
                self.reached
                    .push((r.seq, self.w.now(), self.w.vehicles[0].soc));
            }
        }
        if (self.w.now() / 1.0).floor() > before {
            self.w.handle(V, &gcs_heartbeat(), GCS);
        }
    }

    /// Steps until `done`, at most `max_s` simulated seconds; the time.
    fn until(&mut self, max_s: f64, mut done: impl FnMut(&Run) -> bool) -> f64 {
        let end = self.w.now() + max_s;
        while !done(self) {
            assert!(
                self.w.now() < end,
                "not done within {max_s} s; reached {:?}, at {:?}",
                self.reached,
                self.w.vehicles[0].pos
            );
            self.step();
        }
        self.w.now()
    }

    fn reached(&self, seq: u16) -> Option<(f64, f64)> {
        self.reached
            .iter()
            .find(|r| r.0 == seq)
            .map(|&(_, t, s)| (t, s))
    }
}

/// Flies the mission from the start until its last route point's item is
/// reached, and checks every route point's time and SoC (at the end of its
/// hold) against the model; the last one is `original_time()`.
fn fly_and_compare(sc: &Scenario) -> Run {
    fly_and_compare_as(sc, sc)
}

/// The simulator flying `flown` against the model of `budgeted` (the same
/// mission with the rates the simulator gives a UAV without its own).
fn fly_and_compare_as(flown: &Scenario, budgeted: &Scenario) -> Run {
    let sc = budgeted;
    let u = &sc.uavs[0];
    let trace = simulate(sc, 0, &[]);
    assert!((trace.planned_time_s - u.original_time()).abs() < 1e-9);
    let mut run = Run::new(flown);
    accepted(&mut run.w, &long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]));
    let last_seq = u.route.seqs[u.route.last()].expect("mission route");
    let slack = u.route.points.len() as f64 * PX4_STOP_AND_GO_S;
    run.until(u.original_time() + 10.0 + slack, |r| {
        r.reached(last_seq).is_some()
    });
    compare(sc, &run, &trace, flown.uavs[0].vertical.is_none());
    run
}

/// PX4's landing from `h` m at its defaults, computed here apart from the
/// simulator: 1.5 m/s (MPC_Z_V_AUTO_DN) down to MPC_LAND_ALT1 (10 m), then
/// a speed linear in height down to 0.7 m/s (MPC_LAND_SPEED) at
/// MPC_LAND_ALT2 (5 m), i.e. v = v0 e^(-kt) with k = 0.8 / 5, then 0.7 m/s.
fn px4_landing_s(h: f64) -> f64 {
    let k = 0.8 / 5.0;
    let low = h.min(5.0) / 0.7;
    let mid = if h > 5.0 {
        let v = 0.7 + k * (h.min(10.0) - 5.0);
        (v / 0.7).ln() / k
    } else {
        0.0
    };
    low + mid + (h - 10.0).max(0.0) / 1.5
}

/// What PX4's landing profile saves against the model's budget for a UAV
/// without rates (the whole drop at MPC_LAND_SPEED).
fn px4_landing_saving_s(h: f64) -> f64 {
    h / simulator::PX4_DEFAULT_RATES.descent_mps - px4_landing_s(h)
}

/// What PX4's mission rates (MPC_Z_V_AUTO_UP 3 m/s, MPC_Z_V_AUTO_DN 1.5
/// m/s) save on a leg rising `dz` against the budget for a UAV without
/// rates (PX4_DEFAULT_RATES: 1.5 up, 0.7 down): at most the vertical
/// time's difference.
fn px4_vertical_saving_s(dz: f64) -> f64 {
    let budget = simulator::PX4_DEFAULT_RATES;
    if dz >= 0.0 {
        dz / budget.climb_mps - dz / 3.0
    } else {
        -dz / budget.descent_mps + dz / 1.5
    }
}

/// Every route point that ends its item (the last of its seq: RTL's three
/// points share one seq, reported once on landing) against the model.
/// `px4_landing`: the UAV flown has no rates of its own, so it lands on
/// PX4's profile and climbs and descends between waypoints at PX4's mission
/// rates, sooner than the model budgets (which stays on the safe side with
/// MPC_TKO_SPEED and MPC_LAND_SPEED): each landing so far may make it
/// earlier by [`px4_landing_saving_s`] of its drop, each leg in the air by
/// [`px4_vertical_saving_s`], and no more.
fn compare(sc: &Scenario, run: &Run, trace: &droneport_model::Trace, px4_landing: bool) {
    let u = &sc.uavs[0];
    let r = &u.route;
    let items = u.mission.as_deref().unwrap_or_default();
    let is_landing = |k: usize| {
        let seq = r.seqs[k];
        let landing_item = seq
            .and_then(|q| items.get(q as usize))
            .is_some_and(|it| matches!(it.command, Cmd::NAV_LAND | Cmd::NAV_RETURN_TO_LAUNCH));
        k > 0 && landing_item && r.seqs.get(k + 1) != Some(&seq)
    };
    let early_by = |k: usize| -> f64 {
        if !px4_landing {
            return 0.0;
        }
        let landings: f64 = (1..=k)
            .filter(|&i| is_landing(i))
            .map(|i| px4_landing_saving_s(r.points[i - 1].z - r.points[i].z))
            .sum();
        // Legs in the air (the first takes off at the budgeted rate).
        let climbs: f64 = (2..=k)
            .filter(|&i| !is_landing(i))
            .map(|i| px4_vertical_saving_s(r.points[i].z - r.points[i - 1].z))
            .sum();
        landings + climbs
    };
    for (arrival, t_model, soc_model) in &trace.arrivals {
        let Arrival::Point { k } = *arrival else {
            continue;
        };
        let seq = r.seqs[k].expect("mission point");
        if r.seqs.get(k + 1) == Some(&Some(seq)) {
            continue;
        }
        let (t, soc) = run
            .reached(seq)
            .unwrap_or_else(|| panic!("item {seq} (P{k}) never reached; {:?}", run.reached));
        // Never sooner than the model; later by at most PX4's stop-and-go
        // at each point so far (the simulator flies PX4's speed profile).
        let excess = k as f64 * PX4_STOP_AND_GO_S;
        let early = early_by(k);
        assert!(
            t >= t_model - TOL_S - early && t <= t_model + TOL_S + excess,
            "P{k} (seq {seq}): simulator {t:.3} s, model {t_model:.3} s (landings {early:.3} s sooner)"
        );
        assert!(
            soc <= soc_model + (TOL_S + early) / MAX_FLIGHT_S
                && soc >= soc_model - (TOL_S + excess) / MAX_FLIGHT_S,
            "P{k} (seq {seq}): simulator SoC {soc:.6}, model {soc_model:.6}"
        );
    }
}

/// Take-off at the climb rate, mission legs each capped by the axis that
/// takes longest (level, climb-bound, horizontal-bound, descent-bound), and
/// a NAV_LAND from right above its point at the descent rate.
#[test]
fn vertical_rates_on_take_off_climbs_descents_and_landing() {
    let items = numbered(vec![
        at(Cmd::NAV_TAKEOFF, 0.0, 0.0, 30.0, [0.0; 4]), // 30 m at 1.5 m/s: 20 s
        wp(100.0, 0.0, 30.0),                           // level: 20 s
        wp(120.0, 0.0, 60.0),                           // climb-bound: 20 s, not 4 s
        wp(200.0, 0.0, 55.0),                           // horizontal-bound: 16 s
        wp(210.0, 0.0, 20.0),                           // descent-bound: 35 s, not 2 s
        at(Cmd::NAV_LAND, 210.0, 0.0, 0.0, [0.0; 4]),   // 20 m at 1 m/s: 20 s
    ]);
    let sc = scenario((0.0, 0.0), 5.0, Some((1.5, 1.0)), &items, &[]);
    assert!((sc.uavs[0].original_time() - 131.0).abs() < 0.01);
    let mut run = fly_and_compare(&sc);
    let t_land = run.reached(5).unwrap().0;
    run.until(5.0, |r| !r.w.vehicles[0].armed);
    let v = &run.w.vehicles[0];
    assert_eq!(v.landed, Landed::OnGround);
    assert!(
        (v.pos - Point::new(210.0, 0.0, 0.0)).norm() < 0.05,
        "{:?}",
        v.pos
    );
    assert!(
        run.w.now() - t_land <= 2.0 + TOL_S,
        "auto-disarm 2 s after touchdown"
    );
}

/// PX4's default rates as (climb, descent): what a UAV without its own flies.
const PX4: Option<(f64, f64)> = Some((
    simulator::PX4_DEFAULT_RATES.climb_mps,
    simulator::PX4_DEFAULT_RATES.descent_mps,
));

/// A UAV without vertical rates takes off and lands as PX4 does: at PX4's
/// default rates (the model of the same UAV with those rates is the
/// budget), not in 3-D at its speed as the model's plain rule.
#[test]
fn no_vertical_rates_fly_px4s_defaults() {
    assert_eq!(PX4, Some((1.5, 0.7)));
    let items = numbered(vec![
        at(Cmd::NAV_TAKEOFF, 0.0, 0.0, 20.0, [0.0; 4]), // 20 m at 1.5 m/s
        wp(60.0, 80.0, 50.0),
        // Right below: 50 m on PX4's landing profile, budgeted at 0.7 m/s.
        // (An offset NAV_LAND is flown level,
        // then down, which the model's diagonal leg does not budget.)
        at(Cmd::NAV_LAND, 60.0, 80.0, 0.0, [0.0; 4]),
    ]);
    let plain = scenario((0.0, 0.0), 4.0, None, &items, &[]);
    let px4 = scenario((0.0, 0.0), 4.0, PX4, &items, &[]);
    assert!(px4.uavs[0].original_time() > plain.uavs[0].original_time() + 60.0);
    let run = fly_and_compare_as(&plain, &px4);
    // The landing right below the waypoint is PX4's profile, to the step:
    // 50 m in about 38.6 s, not 50 m / 0.7 m/s = 71.4 s.
    let landing = run.reached(2).unwrap().0 - run.reached(1).unwrap().0;
    assert!(
        (landing - px4_landing_s(50.0)).abs() <= TOL_S,
        "landed in {landing:.3} s, PX4's profile {:.3} s",
        px4_landing_s(50.0)
    );
}

/// A UAV without rates climbs and descends between waypoints as PX4 does
/// in AUTO.MISSION, at MPC_Z_V_AUTO_UP 3 m/s and MPC_Z_V_AUTO_DN 1.5 m/s
/// (its take-off at MPC_TKO_SPEED 1.5 m/s): sooner than the budget of
/// PX4_DEFAULT_RATES, never later.
#[test]
fn no_vertical_rates_climb_and_descend_at_px4s_mission_rates() {
    let items = numbered(vec![
        at(Cmd::NAV_TAKEOFF, 0.0, 0.0, 10.0, [0.0; 4]), // 10 m at 1.5 m/s
        wp(10.0, 0.0, 40.0),                            // +30 m: 10 s, budget 20 s
        wp(20.0, 0.0, 10.0),                            // -30 m: 20 s, budget 42.9 s
        at(Cmd::NAV_LAND, 20.0, 0.0, 0.0, [0.0; 4]),
    ]);
    let plain = scenario((0.0, 0.0), 5.0, None, &items, &[]);
    let px4 = scenario((0.0, 0.0), 5.0, PX4, &items, &[]);
    let run = fly_and_compare_as(&plain, &px4);
    let t = |seq| run.reached(seq).unwrap().0;
    assert!((t(0) - 10.0 / 1.5).abs() <= TOL_S, "take-off {:.3} s", t(0));
    let (climb, descent) = (t(1) - t(0), t(2) - t(1));
    assert!(
        (10.0 - TOL_S..=10.0 + PX4_STOP_AND_GO_S).contains(&climb),
        "climb {climb:.3} s"
    );
    assert!(
        (20.0 - TOL_S..=20.0 + PX4_STOP_AND_GO_S).contains(&descent),
        "descent {descent:.3} s"
    );
}

/// NAV_WAYPOINT and NAV_LOITER_TIME hold param1 s, NAV_LOITER_TURNS flies
/// its turns at the speed in force (one set by DO_CHANGE_SPEED here),
/// invalid holds take nothing, and NAV_LOITER_UNLIM loiters forever: the
/// mission never moves past it.
#[test]
fn holds_and_loiters_take_the_models_time() {
    let items = numbered(vec![
        at(Cmd::NAV_TAKEOFF, 0.0, 0.0, 20.0, [0.0; 4]),
        at(Cmd::NAV_WAYPOINT, 50.0, 0.0, 20.0, [7.0, 0.0, 0.0, 0.0]),
        at(
            Cmd::NAV_LOITER_TIME,
            50.0,
            50.0,
            20.0,
            [12.0, 0.0, 0.0, 0.0],
        ),
        change_speed(1.0, 2.5),
        at(
            Cmd::NAV_LOITER_TURNS,
            0.0,
            50.0,
            20.0,
            [2.0, 0.0, -15.0, 0.0],
        ),
        at(Cmd::NAV_WAYPOINT, 0.0, 0.0, 20.0, [f64::NAN, 0.0, 0.0, 0.0]),
        at(
            Cmd::NAV_LOITER_TIME,
            0.0,
            -30.0,
            20.0,
            [-4.0, 0.0, 0.0, 0.0],
        ),
        at(Cmd::NAV_LOITER_UNLIM, 30.0, -30.0, 20.0, [0.0; 4]),
        wp(100.0, 100.0, 20.0), // never flown
    ]);
    let sc = scenario((0.0, 0.0), 5.0, PX4, &items, &[]);
    let u = &sc.uavs[0];
    let turns = 2.0 * 2.0 * std::f64::consts::PI * 15.0 / 2.5;
    assert_eq!(u.route.holds[2..7], [7.0, 12.0, turns, 0.0, 0.0]);
    // The route ends at the loiter: fly to its item (6), then to its point.
    let trace = simulate(&sc, 0, &[]);
    let mut run = Run::new(&sc);
    accepted(&mut run.w, &long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]));
    let loiter = u.route.points[u.route.last()];
    // Never sooner than the model, later by at most PX4's stop-and-go at
    // each route point before the loiter (as `compare`).
    let excess = u.route.last() as f64 * PX4_STOP_AND_GO_S;
    let t = run.until(u.original_time() + 10.0 + excess, |r| {
        (r.w.vehicles[0].pos - loiter).norm() < 1e-3
    });
    assert!(
        t >= u.original_time() - TOL_S && t <= u.original_time() + TOL_S + excess,
        "at the loiter after {t:.3} s, model {:.3} s",
        u.original_time()
    );
    let trace_without_end = droneport_model::Trace {
        arrivals: trace.arrivals[..trace.arrivals.len() - 1].to_vec(),
        ..trace.clone()
    };
    compare(&sc, &run, &trace_without_end, false);
    let soc_at_loiter = run.w.vehicles[0].soc;
    let model_soc = trace.arrivals.last().unwrap().2;
    assert!(
        soc_at_loiter <= model_soc + TOL_S / MAX_FLIGHT_S
            && soc_at_loiter >= model_soc - (TOL_S + excess) / MAX_FLIGHT_S,
        "SoC at the loiter {soc_at_loiter:.6}, model {model_soc:.6}"
    );
    // Ten minutes later it still loiters there, using the battery.
    run.until(600.0 + DT / 2.0, |r| r.w.now() >= t + 600.0);
    let v = &run.w.vehicles[0];
    assert_eq!(
        (v.mode, v.current(), v.landed),
        (Mode::Mission, 7, Landed::InAir)
    );
    assert!((v.pos - loiter).norm() < 1e-3);
    assert!(run.reached(7).is_none() && run.reached(8).is_none());
    assert!((soc_at_loiter - v.soc - 600.0 / MAX_FLIGHT_S).abs() < 1e-3);
}

/// DO_CHANGE_SPEED of each kind: ground, air and NaN type set the
/// horizontal speed, 2 the climb rate, 3 the descent rate; -1, 0 and NaN
/// speeds change nothing; -2 restores the vehicle's own speeds.
#[test]
fn do_change_speed_of_each_kind() {
    let items = numbered(vec![
        at(Cmd::NAV_TAKEOFF, 0.0, 0.0, 20.0, [0.0; 4]),
        change_speed(2.0, 3.0),
        wp(0.0, 0.0, 50.0), // 30 m up at 3 m/s: 10 s (not 20)
        change_speed(1.0, 10.0),
        wp(200.0, 0.0, 50.0), // 20 s at 10 m/s
        change_speed(0.0, 2.5),
        wp(250.0, 0.0, 50.0), // 20 s at 2.5 m/s
        change_speed(f64::NAN, 4.0),
        wp(290.0, 0.0, 50.0), // 10 s at 4 m/s
        change_speed(3.0, 2.0),
        wp(290.0, 0.0, 10.0), // 40 m down at 2 m/s: 20 s (not 40)
        change_speed(1.0, -1.0),
        change_speed(1.0, 0.0),
        change_speed(1.0, f64::NAN),
        wp(330.0, 0.0, 10.0), // still 4 m/s: 10 s
        change_speed(1.0, -2.0),
        wp(330.0, 0.0, 30.0), // own climb 1.5 m/s: 13.3 s
        wp(380.0, 0.0, 30.0), // own 5 m/s: 10 s
    ]);
    let sc = scenario((0.0, 0.0), 5.0, Some((1.5, 1.0)), &items, &[]);
    let expect = 20.0 / 1.5 + 10.0 + 20.0 + 20.0 + 10.0 + 20.0 + 10.0 + 20.0 / 1.5 + 10.0;
    assert!((sc.uavs[0].original_time() - expect).abs() < 0.01);
    fly_and_compare(&sc);

    // Without rates of its own the UAV flies PX4's, and kinds 2 and 3
    // change those.
    let items = numbered(vec![
        at(Cmd::NAV_TAKEOFF, 0.0, 0.0, 20.0, [0.0; 4]),
        change_speed(2.0, 10.0),
        change_speed(3.0, 10.0),
        wp(30.0, 40.0, 20.0),
        wp(30.0, 40.0, 70.0),
    ]);
    let plain = scenario((0.0, 0.0), 5.0, None, &items, &[]);
    let px4 = scenario((0.0, 0.0), 5.0, PX4, &items, &[]);
    assert!((px4.uavs[0].original_time() - (20.0 / 1.5 + 10.0 + 5.0)).abs() < 0.01);
    fly_and_compare_as(&plain, &px4);
}

/// RETURN_TO_LAUNCH as a mission item: straight up to home + 60 m, level
/// over home, down at the descent rate, landed and disarmed at home; home
/// is where it armed. Above the return altitude it returns level.
#[test]
fn rtl_climbs_returns_and_lands_at_home() {
    for alt in [20.0, 80.0] {
        let items = numbered(vec![
            at(Cmd::NAV_TAKEOFF, 10.0, -20.0, alt, [0.0; 4]),
            wp(150.0, 80.0, alt),
            rtl(),
            wp(0.0, 0.0, 10.0), // after the RTL: never flown
        ]);
        let sc = scenario((10.0, -20.0), 5.0, Some((1.5, 1.0)), &items, &[]);
        let home = sc.uavs[0].home;
        assert!(
            (home - Point::new(10.0, -20.0, 0.0)).norm() < 1e-3,
            "{home:?}"
        );
        let mut run = fly_and_compare(&sc);
        run.until(5.0, |r| !r.w.vehicles[0].armed);
        let v = &run.w.vehicles[0];
        assert_eq!(v.landed, Landed::OnGround);
        assert!((v.pos - home).norm() < 0.05, "landed at {:?}", v.pos);
        assert!(run.reached(3).is_none());
    }
}

/// A positional item at local (east, north, z) in the AMSL frame 0: its
/// altitude does not move with home (which an arming on a pad resets).
fn at_amsl(command: u16, east: f64, north: f64, z: f64) -> MissionItem {
    MissionItem {
        frame: Frame::GLOBAL,
        ..at(command, east, north, ORIGIN[2] + z, [0.0; 4])
    }
}

fn deg_e7(d: f64) -> i32 {
    (d * 1e7).round() as i32
}

/// A battery swap flown the way the bridge flies it (bridge/src/swap.rs):
/// on reaching Pk, DO_REPOSITION over the pad at Pk's altitude (AMSL),
/// NAV_LAND once there; after the swap MISSION_START(Pk) from the pad. The
/// way there takes the model's `time_to_station` (level, then down at the
/// descent rate onto a pad 4 m up), the way back `time_from_station`
/// (straight up at the climb rate, then level), with the model's SoC on
/// both ends. Home is then the pad, where it last armed: the final RTL
/// lands there.
#[test]
fn station_detour_takes_the_models_time_to_and_from_station() {
    let pad = Point::new(60.0, 40.0, 4.0);
    let items = numbered(vec![
        at_amsl(Cmd::NAV_TAKEOFF, 0.0, 0.0, 30.0),
        at_amsl(Cmd::NAV_WAYPOINT, 100.0, 0.0, 30.0), // P2: the swap leaves here
        at_amsl(Cmd::NAV_WAYPOINT, 200.0, 0.0, 40.0),
        rtl(),
    ]);
    let sc = scenario((0.0, 0.0), 5.0, Some((1.5, 1.0)), &items, &[pad]);
    let (u, st) = (&sc.uavs[0], &sc.stations[0]);
    let k = 2;
    let pk = u.route.points[k];
    assert_eq!(u.route.seqs[k], Some(1));
    let (to_s, back_s) = (u.time_to_station(k, st), u.time_from_station(k, st));
    assert!((to_s - (56.5685 / 5.0 + 26.0)).abs() < 0.01, "{to_s}");
    assert!(
        (back_s - (26.0 / 1.5 + 56.5685 / 5.0)).abs() < 0.01,
        "{back_s}"
    );
    let trace = simulate(&sc, 0, &[(k, 0)]);
    let swap = trace.swaps[0];

    let mut run = Run::new(&sc);
    accepted(&mut run.w, &long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]));
    // PX4's speed profile: never sooner than the model, later by at most
    // its stop-and-go at each point flown (as `compare`), on the way out,
    // to the pad (one more stop) and back up (one start).
    let excess = k as f64 * PX4_STOP_AND_GO_S;
    let t_dep = run.until(200.0, |r| r.reached(1).is_some());
    assert!(
        t_dep >= swap.depart_s - TOL_S && t_dep <= swap.depart_s + TOL_S + excess,
        "left P2 at {t_dep}, model {}",
        swap.depart_s
    );

    let g = EnuFrame::new(ORIGIN).to_geodetic(&st.position);
    let reposition = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: -1.0,
        param2: 1.0,
        param4: f32::NAN,
        x: deg_e7(g[0]),
        y: deg_e7(g[1]),
        z: (ORIGIN[2] + pk.z) as f32,
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        ..Default::default()
    });
    accepted(&mut run.w, &reposition);
    let over = Point::new(pad.x, pad.y, pk.z);
    run.until(100.0, |r| (r.w.vehicles[0].pos - over).norm() < 0.05);
    let n = f32::NAN;
    accepted(
        &mut run.w,
        &long(MavCmd::MAV_CMD_NAV_LAND, [0.0, 0.0, 0.0, n, n, n, n]),
    );
    let t_land = run.until(100.0, |r| r.w.vehicles[0].landed == Landed::OnGround);
    let v = &run.w.vehicles[0];
    assert!((v.pos - pad).norm() < 0.05, "on the pad: {:?}", v.pos);
    // The reposition starts after the step that reached P2 (one DT more).
    // Later by at most PX4's braking to a stop over the pad.
    let stop = px4_brake_loss_s(5.0);
    let to_sim = t_land - t_dep;
    assert!(
        to_sim >= to_s - TOL_S - DT && to_sim <= to_s + TOL_S + DT + stop,
        "to the station {to_sim:.3} s, model {to_s:.3} s (PX4's stop: {stop:.3} s)"
    );
    let late = excess + stop;
    assert!(
        v.soc <= swap.soc_at_station + (TOL_S + DT) / MAX_FLIGHT_S
            && v.soc >= swap.soc_at_station - (TOL_S + DT + late) / MAX_FLIGHT_S,
        "SoC on the pad {}, model {}",
        v.soc,
        swap.soc_at_station
    );

    // Disarm, swap (the station's 30 s), then resume at P2 from the pad.
    run.until(60.0, |r| r.w.vehicles[0].soc == 1.0);
    assert!(!run.w.vehicles[0].armed);
    accepted(
        &mut run.w,
        &long(
            MavCmd::MAV_CMD_MISSION_START,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    );
    let t_start = run.w.now();
    let mut drift_in_climb: f64 = 0.0;
    let t_back = run.until(100.0, |r| {
        let p = r.w.vehicles[0].pos;
        if p.z < pk.z - 1e-6 {
            drift_in_climb = drift_in_climb.max((p.xy() - pad.xy()).norm());
        }
        (p - pk).norm() < 0.05
    });
    assert!(
        drift_in_climb < 0.05,
        "climbs vertically first: {drift_in_climb} m"
    );
    let back_sim = t_back - t_start;
    assert!(
        back_sim >= back_s - TOL_S && back_sim <= back_s + TOL_S + PX4_STOP_AND_GO_S,
        "back from the station {back_sim:.3} s, model {back_s:.3} s"
    );
    let back_soc = 1.0 - back_s / MAX_FLIGHT_S;
    let soc = run.w.vehicles[0].soc;
    assert!(
        soc <= back_soc + TOL_S / MAX_FLIGHT_S
            && soc >= back_soc - (TOL_S + PX4_STOP_AND_GO_S) / MAX_FLIGHT_S,
        "SoC back at P2 {soc:.6}, model {back_soc:.6}"
    );

    // The RTL at the end returns to where it last armed: the pad.
    run.until(300.0, |r| !r.w.vehicles[0].armed);
    let v = &run.w.vehicles[0];
    assert!((v.home - pad).norm() < 0.05, "home {:?}", v.home);
    assert!((v.pos - pad).norm() < 0.05, "landed at {:?}", v.pos);
}

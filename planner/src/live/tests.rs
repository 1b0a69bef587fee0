//! [`LivePlanner`] driven on a fake clock: the built-in survey's fleet as
//! the bridge publishes it.

use std::time::Duration;

use droneport_model::scenario::{MissionSource, build};
use droneport_model::survey::{BUILTIN_SURVEY_TOML, SurveyParams, survey};
use shared_types::ipc::{MissionMsg, PlanMsg, StationState, VehicleState};

use super::failsafe::tests::logged;
use super::*;
use crate::search::Limits;

pub(super) const EPOCH: u64 = 0xD20E;

pub(super) fn ms(x: u64) -> Duration {
    Duration::from_millis(x)
}

/// The survey's fleet on the ground at take-off, as the bridge publishes it.
pub(super) struct Fleet {
    pub(super) deployment: Deployment,
    pub(super) vehicles: Vec<VehicleState>,
    pub(super) missions: Vec<MissionMsg>,
    pub(super) stations: Vec<StationState>,
}

impl Fleet {
    pub(super) fn survey() -> Fleet {
        let params: SurveyParams = toml::from_str(BUILTIN_SURVEY_TOML).unwrap();
        let g = survey(&params).unwrap();
        let offline = build(
            &g.scenario,
            "survey".as_ref(),
            MissionSource::Memory(&g.missions),
            "survey",
        )
        .unwrap();
        let deployment = Deployment::for_scenario(&offline, 14540, 14600).unwrap();
        let vehicles = g
            .scenario
            .uavs
            .iter()
            .enumerate()
            .map(|(i, u)| {
                let mut s = VehicleState::unknown(u.id as u8);
                s.lat_deg = u.position[0];
                s.lon_deg = u.position[1];
                s.rel_alt_m = 0.0;
                s.soc = 1.0;
                s.mission_version = 1;
                s.state_version = 10 + i as u64;
                s
            })
            .collect();
        let missions = g
            .scenario
            .uavs
            .iter()
            .zip(&g.missions)
            .map(|(u, m)| MissionMsg {
                sysid: u.id as u8,
                mission_version: 1,
                opaque_id: 0,
                items: m.1.clone(),
            })
            .collect();
        let stations = g
            .scenario
            .stations
            .iter()
            .map(|st| {
                let mut s = StationState::unknown(st.id as u8);
                s.charged = st.batteries as u8;
                s.state_version = 3;
                s
            })
            .collect();
        Fleet {
            deployment,
            vehicles,
            missions,
            stations,
        }
    }

    pub(super) fn planner(&self) -> LivePlanner {
        LivePlanner::new(self.deployment.clone(), Limits::default(), EPOCH).unwrap()
    }

    /// Every sample once, at `now`: what the bridge publishes in a tick.
    pub(super) fn publish(&self, p: &mut LivePlanner, now: Duration) {
        for s in &self.stations {
            p.on_station(now, s);
        }
        for (s, m) in self.vehicles.iter().zip(&self.missions) {
            p.on_mission(now, m.clone());
            p.on_vehicle(now, s);
        }
    }

    /// Vehicle `i` gets a new mission (the same items) and reports it in a
    /// state of version `version`.
    pub(super) fn new_mission(&mut self, i: usize, version: u64) -> (MissionMsg, VehicleState) {
        self.missions[i].mission_version += 1;
        self.vehicles[i].mission_version = self.missions[i].mission_version;
        self.vehicles[i].state_version = version;
        (self.missions[i].clone(), self.vehicles[i])
    }
}

/// A first plan at `t`.
fn first_plan(f: &Fleet, t: Duration) -> (LivePlanner, PlanMsg) {
    let mut p = f.planner();
    f.publish(&mut p, t);
    let plan = p.poll_plan(t).expect("a plan on the first complete world");
    (p, plan)
}

#[test]
fn plans_on_the_first_complete_world_only() {
    let f = Fleet::survey();
    let mut p = f.planner();
    for s in &f.stations {
        p.on_station(ms(0), s);
    }
    for s in &f.vehicles {
        p.on_vehicle(ms(0), s);
    }
    assert!(p.poll_plan(ms(0)).is_none(), "no mission yet");
    assert_eq!(p.poll_timeout(), None, "nothing to wait for");
    for m in &f.missions {
        p.on_mission(ms(300), m.clone());
    }
    let plan = p.poll_plan(ms(300)).expect("complete now");
    assert_eq!(plan.plan_id, 1);
    assert_eq!(plan.planner_epoch, EPOCH);
    assert_eq!(plan.based_on_state_version, 13, "the newest vehicle sample");
    assert_eq!(plan.created_us, 300_000, "the caller's clock");
    assert!(
        matches!(
            plan.status,
            shared_types::PlanStatus::Optimal | shared_types::PlanStatus::Feasible
        ),
        "{:?}",
        plan.status
    );
    let info = p.last_plan().unwrap();
    assert_eq!((info.plan_id, &info.reason), (1, &ReplanReason::First));
}

#[test]
fn no_plan_without_a_change() {
    let f = Fleet::survey();
    let (mut p, _) = first_plan(&f, ms(0));
    for t in [ms(250), ms(1000), ms(5000)] {
        f.publish(&mut p, t); // the same samples again, as at 10 Hz
        assert!(p.poll_plan(t).is_none(), "at {t:?}");
        assert_eq!(p.poll_timeout(), Some(Duration::from_secs(30)), "periodic");
    }
    // A vehicle moves a little: new position, same state_version.
    let mut s = f.vehicles[0];
    s.lat_deg += 1e-5;
    p.on_vehicle(ms(6000), &s);
    assert!(p.poll_plan(ms(6000)).is_none());
}

#[test]
fn plans_again_on_a_material_change() {
    let mut f = Fleet::survey();
    let (mut p, first) = first_plan(&f, ms(0));
    let (m, s) = f.new_mission(1, 40);
    p.on_mission(ms(1000), m);
    p.on_vehicle(ms(1000), &s);
    let plan = p.poll_plan(ms(1000)).expect("mission changed");
    assert_eq!(plan.plan_id, first.plan_id + 1);
    assert_eq!(plan.based_on_state_version, 40);
    assert_eq!(p.last_plan().unwrap().reason, ReplanReason::Mission(2));
    // A station lost a battery.
    let mut st = f.stations[0];
    st.charged -= 1;
    st.state_version = 4;
    p.on_station(ms(2000), &st);
    assert!(p.poll_plan(ms(2000)).is_some());
    assert_eq!(
        p.last_plan().unwrap().reason,
        ReplanReason::Batteries(st.sysid)
    );
}

#[test]
fn at_most_one_plan_per_min_interval() {
    let mut f = Fleet::survey();
    let (mut p, _) = first_plan(&f, ms(1000));
    let (m, s) = f.new_mission(0, 50);
    p.on_mission(ms(1050), m);
    p.on_vehicle(ms(1050), &s);
    assert_eq!(p.poll_timeout(), Some(ms(1050)), "to be judged now");
    assert!(p.poll_plan(ms(1050)).is_none(), "50 ms after the last plan");
    let due = ms(1000) + MIN_PLAN_INTERVAL;
    assert_eq!(p.poll_timeout(), Some(due));
    // A second change in the burst: still one plan, at the interval's end.
    let (m, s) = f.new_mission(2, 51);
    p.on_mission(ms(1100), m);
    p.on_vehicle(ms(1100), &s);
    assert!(p.poll_plan(ms(1100)).is_none());
    assert!(p.poll_plan(due - ms(1)).is_none());
    let plan = p.poll_plan(due).expect("the interval is over");
    assert_eq!(plan.based_on_state_version, 51, "both changes");
    assert!(p.poll_plan(due + ms(300)).is_none(), "planned for");
}

#[test]
fn plans_periodically() {
    let f = Fleet::survey();
    let (mut p, _) = first_plan(&f, ms(0));
    let period = Duration::from_secs_f64(f.deployment.planner.replan_period_s);
    assert_eq!(p.poll_timeout(), Some(period));
    p.handle_timeout(period - ms(1));
    assert!(p.poll_plan(period - ms(1)).is_none());
    p.handle_timeout(period);
    let plan = p.poll_plan(period).expect("periodic");
    assert_eq!(p.last_plan().unwrap().reason, ReplanReason::Periodic);
    assert_eq!(plan.plan_id, 2);
    assert_eq!(p.poll_timeout(), Some(period * 2), "counted from this plan");
    // A late call plans once, not once per period missed.
    assert!(p.poll_plan(period * 5).is_some());
    assert!(p.poll_plan(period * 5 + ms(300)).is_none());
}

#[test]
fn every_plan_carries_the_epoch_and_counts_from_one() {
    let mut f = Fleet::survey();
    let mut p = f.planner();
    let mut ids = Vec::new();
    f.publish(&mut p, ms(0));
    ids.extend(p.poll_plan(ms(0)));
    for i in 0..4 {
        let t = ms(1000 * (i + 1));
        let (m, s) = f.new_mission(i as usize % 4, 100 + i);
        p.on_mission(t, m);
        p.on_vehicle(t, &s);
        ids.extend(p.poll_plan(t));
    }
    assert_eq!(
        ids.iter()
            .map(|p| (p.planner_epoch, p.plan_id))
            .collect::<Vec<_>>(),
        (1..=5).map(|i| (EPOCH, i)).collect::<Vec<_>>()
    );
    // Another process start: another epoch, plan ids from 1 again.
    let mut q = LivePlanner::new(f.deployment.clone(), Limits::default(), EPOCH + 1).unwrap();
    f.publish(&mut q, ms(0));
    let plan = q.poll_plan(ms(0)).unwrap();
    assert_eq!((plan.planner_epoch, plan.plan_id), (EPOCH + 1, 1));
}

#[test]
fn a_plan_is_based_on_the_newest_state_consumed() {
    let f = Fleet::survey();
    let (mut p, _) = first_plan(&f, ms(0));
    // A station sample newer than every vehicle's, with no change.
    let mut st = f.stations[1];
    st.state_version = 90;
    p.on_station(ms(500), &st);
    assert!(p.poll_plan(ms(500)).is_none(), "nothing material");
    assert_eq!(p.newest_state_version(), 90);
    // A vehicle outside the deployment, then one that loses its SoC (and
    // so is not planned): neither is in the scenario, both were consumed.
    let mut stranger = VehicleState::unknown(99);
    stranger.state_version = 93;
    p.on_vehicle(ms(600), &stranger);
    let mut s = f.vehicles[3];
    s.soc = f32::NAN;
    s.state_version = 95;
    p.on_vehicle(ms(600), &s);
    let plan = p.poll_plan(ms(600)).expect("the fleet changed");
    assert_eq!(p.last_plan().unwrap().reason, ReplanReason::Fleet);
    assert_eq!(plan.based_on_state_version, 95);
    // Its SoC back, in an older-numbered sample (a restarted bridge):
    // the latest sample of each source counts, not the highest ever.
    s.soc = 1.0;
    s.state_version = 2;
    p.on_vehicle(ms(900), &s);
    let plan = p.poll_plan(ms(900)).expect("the fleet changed back");
    assert_eq!(plan.based_on_state_version, 93);
}

#[test]
fn a_new_mission_waits_for_the_state_that_reports_it() {
    let mut f = Fleet::survey();
    let (mut p, _) = first_plan(&f, ms(0));
    let (m, s) = f.new_mission(0, 60);
    // The mission arrives alone: held for its state, briefly.
    p.on_mission(ms(1000), m.clone());
    assert!(p.poll_plan(ms(1000)).is_none(), "its state is not here yet");
    assert_eq!(p.poll_timeout(), Some(ms(1000) + MISSION_SETTLE));
    p.on_vehicle(ms(1001), &s);
    let plan = p.poll_plan(ms(1001)).expect("the state came");
    assert_eq!(plan.based_on_state_version, 60);
    // A mission whose state never reports it is planned after the settle time.
    let (m, _) = f.new_mission(1, 61);
    p.on_mission(ms(2000), m);
    assert!(p.poll_plan(ms(2000)).is_none());
    let end = ms(2000) + MISSION_SETTLE;
    assert!(p.poll_plan(end - ms(1)).is_none());
    let plan = p.poll_plan(end).expect("settled by time");
    assert_eq!(p.last_plan().unwrap().reason, ReplanReason::Mission(2));
    assert_eq!(plan.based_on_state_version, 60);
    // The same mission again (the bridge republishes it): no hold, no plan.
    p.on_mission(ms(3000), f.missions[1].clone());
    assert!(p.poll_plan(ms(3000)).is_none());
    assert_eq!(p.poll_timeout(), Some(end + ms(30_000)), "only periodic");
}

#[test]
fn px4_failsafe_thresholds_above_the_reserve_are_warned_about() {
    let f = Fleet::survey();
    let mut p = f.planner();
    let text = logged(|| {
        let mut s = f.vehicles[0];
        s.bat_crit_thr = 0.25;
        p.on_vehicle(ms(0), &s);
        p.on_vehicle(ms(100), &s); // the same again: no second warning
        let mut other = VehicleState::unknown(99); // not in the deployment
        other.bat_crit_thr = 0.25;
        p.on_vehicle(ms(100), &other);
    });
    let warns: Vec<_> = text.lines().filter(|l| l.contains(" WARN ")).collect();
    assert_eq!(warns.len(), 1, "{text}");
    assert!(warns[0].contains("vehicle 1's BAT_CRIT_THR 0.25"), "{text}");
}

#[test]
fn refuses_what_it_cannot_plan_with() {
    let f = Fleet::survey();
    let new = |d: Deployment, epoch| LivePlanner::new(d, Limits::default(), epoch).unwrap_err();
    assert!(matches!(
        new(f.deployment.clone(), 0),
        LivePlannerError::ZeroEpoch
    ));
    for bad in [f64::INFINITY, f64::NAN, 1e300, -1.0] {
        let mut d = f.deployment.clone();
        d.planner.replan_period_s = bad;
        let e = new(d, 1).to_string();
        assert!(
            e.contains("planner.replan_period_s: expected a finite number of seconds"),
            "{bad}: {e}"
        );
    }
    let mut d = f.deployment.clone();
    d.planner.min_soc = f64::NAN;
    d.planner.replan_soc_delta = -1.0;
    let e = new(d, 1);
    let LivePlannerError::Deployment(problems) = &e else {
        panic!("{e}");
    };
    assert!(problems.iter().any(|p| p.field == "planner.min_soc"), "{e}");
    assert!(e.to_string().contains("planner.min_soc"), "{e}");
}

#[test]
fn a_short_replan_period_is_raised_to_the_minimum() {
    let f = Fleet::survey();
    let mut d = f.deployment.clone();
    d.planner.replan_period_s = 0.01;
    let mut p = LivePlanner::new(d, Limits::default(), 1).unwrap();
    f.publish(&mut p, ms(0));
    p.poll_plan(ms(0)).unwrap();
    assert_eq!(p.poll_timeout(), Some(MIN_REPLAN_PERIOD));
}

/// The first plan is cold; the replans after it start from it: nothing
/// relaxed again when nothing changed, the same swaps, no churn; with a
/// commit horizon beyond every departure, every UAV with a swap is frozen.
#[test]
fn replans_start_from_the_last_plan() {
    let f = Fleet::survey();
    let (mut p, first) = first_plan(&f, ms(0));
    let info = p.last_plan().unwrap().replan.expect("replan stats");
    assert!(info.cold, "no last plan yet: {info:?}");
    let period = Duration::from_secs_f64(f.deployment.planner.replan_period_s);
    let again = p.poll_plan(period).expect("periodic");
    let info = p.last_plan().unwrap().replan.unwrap();
    assert!(
        !info.cold && info.relaxed == 0 && info.churn == 0,
        "{info:?}"
    );
    assert_eq!(again.swaps, first.swaps);

    let mut d = f.deployment.clone();
    d.planner.commit_horizon_s = 1e9;
    let mut q = LivePlanner::new(d, Limits::default(), EPOCH).unwrap();
    f.publish(&mut q, ms(0));
    let first = q.poll_plan(ms(0)).unwrap();
    let again = q.poll_plan(period).expect("periodic");
    let info = q.last_plan().unwrap().replan.unwrap();
    let with_swaps: std::collections::BTreeSet<u8> = first.swaps.iter().map(|s| s.uav).collect();
    assert_eq!(info.frozen, with_swaps.len(), "{info:?}");
    assert_eq!(again.swaps, first.swaps);
}

//! [`ThreadedPlanner`] with a solver that waits for the test's go: the
//! loop goes on taking samples while a solve is out, and plans keep the
//! state version their solve saw.

use std::sync::mpsc::{self, Receiver, Sender};
use std::time::Duration;

use shared_types::ipc::PlanMsg;

use super::tests::{Fleet, ms};
use super::*;
use crate::search::{Limits, Planner};

/// Long enough never to be reached unless the code under test hangs: a
/// guard against a hung test, not a timing assertion.
const HUNG: Duration = Duration::from_secs(60);

/// A threaded planner whose solver tells `started` of each job it begins,
/// then solves (for real) only once `go` gets a message.
struct Gated {
    p: ThreadedPlanner,
    go: Sender<()>,
    started: Receiver<()>,
}

fn gated(f: &Fleet) -> Gated {
    let (go, gate) = mpsc::channel::<()>();
    let (tell, started) = mpsc::channel::<()>();
    let mut planner = Planner::new(Limits::default());
    let solver = move |scn: &crate::model::Scenario| {
        tell.send(()).ok();
        gate.recv().ok();
        planner.solve(scn)
    };
    let p = ThreadedPlanner::with_solver(f.planner(), solver).unwrap();
    Gated { p, go, started }
}

impl Gated {
    /// Lets the solve out finish and returns its plan, published at `now`.
    fn release(&mut self, now: Duration) -> PlanMsg {
        self.go.send(()).unwrap();
        self.p
            .poll_wait(now, HUNG)
            .unwrap()
            .expect("the solve's plan")
    }

    /// Whether the worker began a solve since the last call.
    fn began(&self) -> bool {
        self.started.recv_timeout(Duration::ZERO).is_ok()
    }
}

#[test]
fn samples_are_taken_while_a_solve_is_out() {
    let mut f = Fleet::survey();
    let mut g = gated(&f);
    f.publish(g.p.live_mut(), ms(0));
    assert!(g.p.poll(ms(0)).unwrap().is_none(), "solving, not solved");
    assert!(g.p.is_solving());
    g.started
        .recv_timeout(HUNG)
        .expect("the worker took the job");
    // The solver is stuck; the loop goes on: a new mission and its state,
    // a station, polled as `planner run` does after every batch.
    let (m, s) = f.new_mission(1, 40);
    g.p.live_mut().on_mission(ms(1000), m);
    g.p.live_mut().on_vehicle(ms(1000), &s);
    let mut st = f.stations[0];
    st.state_version = 41;
    g.p.live_mut().on_station(ms(1001), &st);
    for t in [ms(1000), ms(1001), ms(1500)] {
        assert!(g.p.poll(t).unwrap().is_none(), "at {t:?}");
    }
    assert_eq!(g.p.live().newest_state_version(), 41, "samples consumed");
    assert!(!g.began(), "no second solve while one is out");
    assert_eq!(g.p.live().poll_timeout(), None, "nothing can start yet");
    // The first solve ends: its plan is based on what it saw, not on 41.
    let first = g.release(ms(1600));
    assert_eq!(first.plan_id, 1);
    assert_eq!(first.based_on_state_version, 13, "the state it solved");
    assert_eq!(first.created_us, 1_600_000, "published when finished");
    assert_eq!(g.p.live().last_plan().unwrap().reason, ReplanReason::First);
    // The change that came meanwhile is solved for at once.
    assert!(g.p.is_solving(), "the next solve starts when one finishes");
    assert!(g.started.recv_timeout(HUNG).is_ok());
    let second = g.release(ms(1700));
    assert_eq!(second.plan_id, 2);
    assert_eq!(second.based_on_state_version, 41);
    assert_eq!(
        g.p.live().last_plan().unwrap().reason,
        ReplanReason::Mission(2)
    );
    assert!(g.p.poll(ms(1800)).unwrap().is_none(), "planned for");
    assert!(!g.p.is_solving() && !g.began());
}

#[test]
fn changes_during_a_solve_make_one_more_solve_not_a_queue() {
    let mut f = Fleet::survey();
    let mut g = gated(&f);
    f.publish(g.p.live_mut(), ms(0));
    g.p.poll(ms(0)).unwrap();
    g.started.recv_timeout(HUNG).unwrap();
    for (i, v) in [(0, 50), (1, 51), (2, 52)] {
        let t = ms(1000 + 100 * v);
        let (m, s) = f.new_mission(i, v);
        g.p.live_mut().on_mission(t, m);
        g.p.live_mut().on_vehicle(t, &s);
        assert!(g.p.poll(t).unwrap().is_none());
    }
    assert!(!g.began());
    assert_eq!(g.release(ms(7000)).based_on_state_version, 13);
    assert!(g.started.recv_timeout(HUNG).is_ok(), "one more solve");
    let plan = g.release(ms(7100));
    assert_eq!(plan.based_on_state_version, 52, "every change in it");
    assert!(g.p.poll(ms(7400)).unwrap().is_none());
    assert!(!g.began(), "and no more");
}

#[test]
fn a_solver_that_panics_stops_the_planner_with_an_error() {
    let f = Fleet::survey();
    let solver = |_: &crate::model::Scenario| -> crate::search::Solution { panic!("solver bug") };
    let mut p = ThreadedPlanner::with_solver(f.planner(), solver).unwrap();
    f.publish(p.live_mut(), ms(0));
    assert!(p.poll(ms(0)).unwrap().is_none());
    let e = p.poll_wait(ms(10), HUNG).unwrap_err();
    assert!(matches!(e, WorkerError::Stopped), "{e}");
}

#[test]
fn the_real_planner_on_the_worker_plans_as_inline() {
    let f = Fleet::survey();
    let mut inline = f.planner();
    f.publish(&mut inline, ms(0));
    let want = inline.poll_plan(ms(0)).unwrap();
    let mut p = ThreadedPlanner::new(f.planner()).unwrap();
    f.publish(p.live_mut(), ms(0));
    assert!(p.poll(ms(0)).unwrap().is_none());
    let got = p.poll_wait(ms(0), HUNG).unwrap().unwrap();
    assert_eq!(
        (got.plan_id, got.based_on_state_version, got.status),
        (want.plan_id, want.based_on_state_version, want.status)
    );
    assert_eq!(got.swaps, want.swaps);
}

#[test]
fn the_deployment_deadline_reaches_the_search() {
    let f = Fleet::survey();
    assert_eq!(f.planner().limits().time_limit, None);
    let mut d = f.deployment.clone();
    d.planner.time_limit_ms = Some(250.0);
    let p = LivePlanner::new(d, Limits::default(), 1).unwrap();
    assert_eq!(p.limits().time_limit, Some(ms(250)));
    let mut d = f.deployment.clone();
    d.planner.time_limit_ms = Some(f64::NAN);
    let e = LivePlanner::new(d, Limits::default(), 1).unwrap_err();
    assert!(e.to_string().contains("planner.time_limit_ms"), "{e}");
}

#[test]
fn the_wake_up_comes_when_the_plan_is_ready() {
    let f = Fleet::survey();
    let (tx, woken) = mpsc::channel::<()>();
    let make = move || -> Box<dyn FnMut()> { Box::new(move || tx.send(()).unwrap_or_default()) };
    let mut p = ThreadedPlanner::with_waker(f.planner(), make).unwrap();
    f.publish(p.live_mut(), ms(0));
    assert!(p.poll(ms(0)).unwrap().is_none());
    woken.recv_timeout(HUNG).expect("woken after the solve");
    // Woken only once the result is there: a poll that does not wait has it.
    let plan = p.poll(ms(5)).unwrap().expect("the plan, at once");
    assert_eq!(plan.plan_id, 1);
    assert!(woken.try_recv().is_err(), "one wake-up per solve");
}

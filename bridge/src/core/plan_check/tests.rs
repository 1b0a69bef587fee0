use super::*;
use crate::core::{Bridge, BridgeOptions, Publication};
use crate::protocol::Peer;
use droneport_model::Point;
use droneport_model::deployment::Deployment;
use shared_types::ipc::{SafeAction, SwapPhase};

fn swap(uav: u8, station: u8, arrive: f64) -> PlanSwap {
    PlanSwap {
        uav,
        station,
        after_waypoint: 2,
        mission_seq: Some(4),
        depart_s: arrive - 40.0,
        arrive_station_s: arrive,
        resume_s: arrive + 100.0,
    }
}

fn plan(id: u64, swaps: Vec<PlanSwap>) -> PlanMsg {
    PlanMsg {
        plan_id: id,
        planner_epoch: 11,
        based_on_state_version: 0,
        status: PlanStatus::Optimal,
        energy_soc: 0.1,
        bound: 0.1,
        swaps,
        created_us: 0,
    }
}

/// UAVs 1-4, stations 201 and 202 (60 s swaps), pads free.
fn facts() -> PlanFacts {
    PlanFacts {
        uavs: [1, 2, 3, 4].into(),
        stations: [201, 202]
            .map(|id| (id, Station::free(id, Point::zeros(), 4, 60.0)))
            .into(),
        reach: BTreeMap::new(),
    }
}

#[test]
fn a_plan_that_fits_is_accepted() {
    let p = plan(
        1,
        vec![
            swap(1, 201, 100.0),
            swap(2, 201, 160.0), // lands as 1 leaves: touching is fine
            swap(3, 202, 100.0),
            swap(1, 201, 900.0),
        ],
    );
    let mut f = facts();
    f.reach = [(1, (201, 0.31)), (3, (202, 0.02))].into();
    assert_eq!(check_plan(&p, &f), []);
    assert_eq!(check_plan(&plan(2, vec![]), &f), [], "no swaps at all");
}

#[test]
fn all_four_uavs_on_one_pad_is_refused() {
    let p = plan(
        1,
        (1..=4)
            .map(|u| swap(u, 201, 100.0 + f64::from(u)))
            .collect(),
    );
    let r = check_plan(&p, &facts());
    // Every pair of the four.
    assert_eq!(r.len(), 6, "{r:?}");
    assert!(r.iter().all(|x| matches!(
        x,
        PlanRefusal::PadShared {
            station: 201,
            swap_time_s: 60.0,
            ..
        }
    )));
    let two = check_plan(
        &plan(2, vec![swap(1, 201, 100.0), swap(2, 201, 159.0)]),
        &facts(),
    );
    assert!(
        matches!(
            two[..],
            [PlanRefusal::PadShared {
                uav: 1,
                other: 2,
                ..
            }]
        ),
        "{two:?}"
    );
}

#[test]
fn an_unknown_uav_or_station_is_refused() {
    let p = plan(1, vec![swap(1, 201, 100.0), swap(99, 201, 900.0)]);
    assert_eq!(
        check_plan(&p, &facts()),
        [PlanRefusal::UnknownUav {
            uav: 99,
            station: 201
        }]
    );
    let p = plan(1, vec![swap(2, 250, 100.0)]);
    assert_eq!(
        check_plan(&p, &facts()),
        [PlanRefusal::UnknownStation {
            uav: 2,
            station: 250
        }]
    );
    // Also in a plan that executes nothing.
    let mut p = plan(1, vec![swap(99, 201, 100.0)]);
    p.status = PlanStatus::Infeasible;
    assert_eq!(check_plan(&p, &facts()).len(), 1);
}

#[test]
fn times_that_are_not_numbers_are_refused() {
    // A NaN arrival would make every overlap test false.
    let mut s = swap(2, 201, 100.0);
    s.arrive_station_s = f64::NAN;
    let r = check_plan(&plan(1, vec![swap(1, 201, 100.0), s]), &facts());
    assert!(
        matches!(r[..], [PlanRefusal::BadTimes { uav: 2, .. }]),
        "{r:?}"
    );
    let mut s = swap(2, 201, 100.0);
    s.resume_s = 10.0; // back before it arrived
    let r = check_plan(&plan(1, vec![s]), &facts());
    assert!(matches!(r[..], [PlanRefusal::BadTimes { .. }]), "{r:?}");
}

#[test]
fn a_pad_held_for_another_uav_is_refused_until_it_is_free() {
    let mut f = facts();
    let st = f.stations.get_mut(&201).unwrap();
    st.free_at_s = 300.0;
    st.held_by = Some(2);
    let r = check_plan(&plan(1, vec![swap(1, 201, 100.0)]), &f);
    assert_eq!(
        r,
        [PlanRefusal::PadReserved {
            uav: 1,
            station: 201,
            holder: Some(2),
            arrive_s: 100.0,
            free_at_s: 300.0
        }]
    );
    assert_eq!(check_plan(&plan(1, vec![swap(1, 201, 300.0)]), &f), []);
    assert_eq!(
        check_plan(&plan(1, vec![swap(2, 201, 10.0)]), &f),
        [],
        "the holder's own swap"
    );
    // A UAV parked on the pad holds it for good.
    let st = f.stations.get_mut(&201).unwrap();
    st.free_at_s = f64::INFINITY;
    st.held_by = Some(3);
    assert_eq!(
        check_plan(&plan(1, vec![swap(1, 201, 5000.0)]), &f).len(),
        1
    );
}

#[test]
fn a_station_out_of_reach_is_refused() {
    let mut f = facts();
    f.reach = [(1, (201, 0.12)), (2, (202, -0.4))].into();
    let p = plan(1, vec![swap(1, 201, 100.0), swap(2, 202, 100.0)]);
    let r = check_plan(&p, &f);
    assert_eq!(
        r,
        [PlanRefusal::Unreachable {
            uav: 2,
            station: 202,
            predicted_soc: -0.4
        }]
    );
    f.reach = [(2, (202, f64::NAN))].into();
    assert_eq!(check_plan(&p, &f).len(), 1, "no prediction is no reach");
}

#[test]
fn plans_that_execute_nothing_are_only_checked_for_names_and_times() {
    let mut p = plan(1, vec![swap(1, 201, 100.0), swap(2, 201, 100.0)]);
    p.status = PlanStatus::Unsolved;
    assert_eq!(check_plan(&p, &facts()), []);
}

#[test]
fn reach_is_judged_on_the_first_swap_of_a_uav_while_it_is_ahead() {
    let mut a = swap(1, 201, 100.0);
    a.mission_seq = Some(3);
    let mut b = swap(1, 202, 900.0);
    b.mission_seq = Some(9);
    let mut now = swap(2, 201, 500.0);
    now.mission_seq = None;
    let p = plan(1, vec![a, b, now]);
    assert_eq!(next_swap(&p, 1, 3).map(|s| s.station), Some(201));
    // Its first swap passed while the plan was computed: the second one
    // counts on the first one's pack, so it is not judged from the pack
    // the UAV has now (the per-swap check at take-on judges it).
    assert_eq!(next_swap(&p, 1, 4), None);
    assert_eq!(
        next_swap(&p, 2, 17).map(|s| s.station),
        Some(201),
        "leaves at once"
    );
    assert_eq!(next_swap(&p, 3, 0), None);
}

fn bridge() -> Bridge {
    let scn = droneport_model::survey::builtin_survey().unwrap();
    let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
    let opts = BridgeOptions {
        local: Peer {
            system_id: 190,
            component_id: 191,
        },
        charged_pct: 95,
        start_missions: false,
        time_scale: 1.0,
        execute: true,
    };
    Bridge::new(d, opts).unwrap()
}

fn published_swaps(b: &mut Bridge) -> Vec<shared_types::ipc::SwapStatus> {
    std::iter::from_fn(|| b.poll_publish())
        .filter_map(|p| match p {
            Publication::Swap(s) => Some(s),
            _ => None,
        })
        .collect()
}

/// Through the core: a refused plan is never held (the one before stays,
/// so its pending swaps stay), and the refusal is said on swap_status.
#[test]
fn the_bridge_keeps_the_plan_it_held_and_says_why_it_refused() {
    let mut b = bridge();
    let uavs: Vec<u8> = b.deployment().vehicles.iter().map(|v| v.sysid).collect();
    let stations: Vec<u8> = b.deployment().stations.iter().map(|s| s.sysid).collect();
    assert!(uavs.len() >= 2, "{uavs:?}");
    let good = plan(1, vec![swap(uavs[0], stations[0], 100.0)]);
    b.handle_plan(0, good.clone());
    assert_eq!(b.latest_plan(), Some(&good));
    assert_eq!(published_swaps(&mut b), []);

    // A plan naming an unknown UAV: before, it replaced the plan held and
    // every pending swap was dropped with it.
    let rogue = plan(2, vec![swap(99, stations[0], 100.0)]);
    b.handle_plan(10, rogue);
    assert_eq!(b.latest_plan(), Some(&good), "the plan held stays");
    let said = published_swaps(&mut b);
    assert_eq!(said.len(), 1, "{said:?}");
    let s = said[0];
    assert_eq!((s.uav, s.station, s.plan_id), (0, 0, 2));
    assert_eq!(s.phase(), Some(SwapPhase::Failed));
    assert_eq!(s.safe_action(), Some(SafeAction::ContinueMission));
    assert!(
        s.reason().starts_with("plan refused: UAV 99"),
        "{}",
        s.reason()
    );

    // Every UAV onto one pad at once.
    let pile = plan(
        3,
        uavs.iter()
            .map(|&u| swap(u, stations[0], 100.0 + f64::from(u)))
            .collect(),
    );
    b.handle_plan(20, pile);
    assert_eq!(b.latest_plan(), Some(&good));
    let said = published_swaps(&mut b);
    assert!(
        said.len() == 1 && said[0].reason().contains("both on the pad"),
        "{said:?}"
    );

    // A refused plan does not advance the plan ids: the next good one of
    // the epoch is taken.
    let next = plan(3, vec![swap(uavs[1], stations[0], 400.0)]);
    b.handle_plan(30, next.clone());
    assert_eq!(b.latest_plan(), Some(&next));
}

//! The live planner's plans respect pads already taken: the built-in survey
//! as the bridge publishes it, planned once with every pad free and once
//! with one pad held by a UAV mid-swap.

use planner::live::{Deployment, WorldModel};
use planner::model::Scenario;
use planner::model::scenario::{MissionSource, build};
use planner::model::survey::{BUILTIN_SURVEY_TOML, SurveyParams, survey};
use planner::search::{Limits, Planner};
use shared_types::PlanStatus;
use shared_types::ipc::{MissionMsg, StationState, SwapPhase, SwapStatus, VehicleState};

/// The built-in survey at take-off, every UAV at `soc`.
fn survey_world(soc: f32) -> (Deployment, WorldModel) {
    let params: SurveyParams = toml::from_str(BUILTIN_SURVEY_TOML).unwrap();
    let g = survey(&params).unwrap();
    let offline = build(
        &g.scenario,
        "survey".as_ref(),
        MissionSource::Memory(&g.missions),
        "survey",
    )
    .unwrap();
    let d = Deployment::for_scenario(&offline, 14540, 14600).unwrap();
    let mut w = WorldModel::default();
    for (i, u) in g.scenario.uavs.iter().enumerate() {
        let mut s = VehicleState::unknown(u.id as u8);
        s.lat_deg = u.position[0];
        s.lon_deg = u.position[1];
        s.rel_alt_m = 0.0;
        s.soc = soc;
        s.stamp_us = 100_000_000;
        s.state_version = 10 + i as u64;
        w.update_vehicle(&s);
        w.update_mission(MissionMsg {
            sysid: u.id as u8,
            mission_version: 1,
            opaque_id: 0,
            items: g.missions[i].1.clone(),
        });
    }
    for st in &g.scenario.stations {
        let mut s = StationState::unknown(st.id as u8);
        s.charged = st.batteries as u8;
        s.stamp_us = 100_000_000;
        w.update_station(&s);
    }
    (d, w)
}

/// Per station index, the earliest window start of a swap of a UAV other
/// than `except`, in the plan `swaps` of `scn`.
fn earliest_windows(
    scn: &Scenario,
    swaps: &[Vec<(usize, usize)>],
    except: Option<u8>,
) -> Vec<(usize, f64, u8)> {
    let mut out = Vec::new();
    for (ui, list) in swaps.iter().enumerate() {
        let id = scn.uavs[ui].id;
        if Some(id) == except {
            continue;
        }
        let tr = planner::model::simulate(scn, ui, list);
        for sw in &tr.swaps {
            let start = scn.window(&scn.stations[sw.station], sw.arrive_station_s)[0];
            out.push((sw.station, start, id));
        }
    }
    out.sort_by(|a, b| a.1.total_cmp(&b.1));
    out
}

#[test]
fn a_pad_mid_swap_is_not_planned_for_another_uav_before_it_is_free() {
    // Low enough that UAVs swap early on, high enough for a plan.
    let (d, mut w, scn, free) = [0.5f32, 0.6, 0.7, 0.8]
        .into_iter()
        .find_map(|soc| {
            let (d, w) = survey_world(soc);
            let (scn, _) = w.scenario(&d).unwrap();
            let sol = Planner::new(Limits::default()).solve(&scn);
            (sol.status == PlanStatus::Optimal).then_some((d, w, scn, sol))
        })
        .expect("a plan at some start SoC");
    let first = earliest_windows(&scn, &free.swaps, None);
    let &(si, start, user) = first.first().expect("some swap with every pad free");
    let station = scn.stations[si].id;
    // Another UAV has just begun swapping on that pad.
    let holder = scn
        .uavs
        .iter()
        .map(|u| u.id)
        .find(|&id| id != user)
        .unwrap();
    let mut sw = SwapStatus::new(holder, station, 1, Some(1));
    sw.phase = SwapPhase::Swapping as u8;
    sw.stamp_us = 100_000_000;
    w.update_swap(&sw);
    let mut st = StationState::unknown(station);
    st.charged = 4;
    st.busy = 1;
    st.swap_uav = holder;
    st.stamp_us = 100_000_000;
    w.update_station(&st);
    let (held, _) = w.scenario(&d).unwrap();
    let pad = &held.stations[si];
    assert!(
        pad.free_at_s > start,
        "the hold ({} s) must matter: the free plan used the pad from {start} s",
        pad.free_at_s
    );
    let sol = Planner::new(Limits::default()).solve(&held);
    assert!(
        matches!(sol.status, PlanStatus::Optimal | PlanStatus::Feasible),
        "{sol:?}"
    );
    for (s, start, uav) in earliest_windows(&held, &sol.swaps, Some(holder)) {
        if s == si {
            assert!(
                start >= pad.free_at_s - 1e-9,
                "uav {uav} planned on station {station} from {start} s, busy until {} s",
                pad.free_at_s
            );
        }
    }
}

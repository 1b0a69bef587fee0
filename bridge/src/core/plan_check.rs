//! The whole-plan check: a plan is held against the deployment, the pads,
//! the bridge's own reservations and the model's reach before any of its
//! swaps is taken on, and refused whole when it fails (nothing of it is
//! executed, the plan held before stays in force).
//!
//! It catches what no planner that saw the bridge's state can have
//! computed: a UAV or station the deployment does not have, times that are
//! not numbers, two UAVs on one pad at once, a UAV sent onto a pad the
//! bridge holds for another one before that one has left, a station the
//! model says is beyond the UAV's range (not reached even with a full
//! pack). The rules are the model's
//! ([`Station::occupancy`], [`windows_overlap`], [`Station::pad_free_for`],
//! [`crate::swap::predict_soc`]); disagreements of degree (a swap reached
//! a little below the reserve) stay with the per-swap refusals at take-on
//! ([`crate::swap::Refusal`]), since the planner's view is a moment older.

use std::collections::{BTreeMap, BTreeSet};

use droneport_model::{Station, windows_overlap};
use shared_types::PlanStatus;
use shared_types::ipc::{PlanMsg, PlanSwap};

/// A predicted SoC at the pad below this, starting with a full pack: the
/// station is beyond the UAV's range; no planner that saw it sends it.
pub const UNREACHABLE_SOC: f64 = 0.0;

/// Why a plan was refused whole. Each names the UAV and station concerned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanRefusal {
    /// A swap names a UAV that is not in the deployment.
    #[error("UAV {uav} is not in the deployment")]
    UnknownUav { uav: u8, station: u8 },
    /// A swap names a station that is not in the deployment.
    #[error("station {station} (for UAV {uav}) is not in the deployment")]
    UnknownStation { uav: u8, station: u8 },
    /// A swap's times are not finite or not in order
    /// (depart <= arrive <= resume).
    #[error(
        "UAV {uav} at station {station}: times depart {depart_s} / arrive {arrive_s} / resume \
         {resume_s} s are not finite and in order"
    )]
    BadTimes {
        uav: u8,
        station: u8,
        depart_s: f64,
        arrive_s: f64,
        resume_s: f64,
    },
    /// Two UAVs would be on the station's one pad at once: their
    /// occupancies (arrival to end of exchange) overlap.
    #[error(
        "UAVs {uav} and {other} both on the pad of station {station}: arriving at {arrive_s:.1} \
         s and {other_arrive_s:.1} s, {swap_time_s:.0} s each"
    )]
    PadShared {
        uav: u8,
        other: u8,
        station: u8,
        arrive_s: f64,
        other_arrive_s: f64,
        swap_time_s: f64,
    },
    /// The bridge holds the pad for another UAV until after this swap
    /// would land on it.
    #[error(
        "UAV {uav} would land on the pad of station {station} at {arrive_s:.1} s, held for UAV \
         {holder:?} until {free_at_s:.1} s"
    )]
    PadReserved {
        uav: u8,
        station: u8,
        holder: Option<u8>,
        arrive_s: f64,
        free_at_s: f64,
    },
    /// The model predicts even a full pack empty before the pad (from where
    /// the UAV is, via Pk): the station is beyond its range.
    #[error(
        "station {station} is out of reach of UAV {uav}: the model predicts SoC {predicted_soc:.3} \
         on arrival with a full pack"
    )]
    Unreachable {
        uav: u8,
        station: u8,
        predicted_soc: f64,
    },
}

impl PlanRefusal {
    /// (UAV, station) the refusal is about.
    pub fn subject(&self) -> (u8, u8) {
        match *self {
            PlanRefusal::UnknownUav { uav, station }
            | PlanRefusal::UnknownStation { uav, station }
            | PlanRefusal::BadTimes { uav, station, .. }
            | PlanRefusal::PadShared { uav, station, .. }
            | PlanRefusal::PadReserved { uav, station, .. }
            | PlanRefusal::Unreachable { uav, station, .. } => (uav, station),
        }
    }
}

/// What the bridge knows when a plan comes in.
#[derive(Debug, Clone, Default)]
pub struct PlanFacts {
    /// The deployment's UAVs.
    pub uavs: BTreeSet<u8>,
    /// The deployment's stations by sysid, one pad each: with the live
    /// model's holds (`free_at_s`, `held_by`, seconds from now) when it has
    /// a scenario, free otherwise.
    pub stations: BTreeMap<u8, Station>,
    /// Per UAV whose state and mission are known and whose first swap in
    /// this plan is still ahead ([`next_swap`]): its station and the SoC
    /// the model predicts on arriving there with a full pack.
    pub reach: BTreeMap<u8, (u8, f64)>,
}

/// Whether a plan of this status is executed at all (the others only
/// replace the plan held; their swaps are not taken on).
pub fn executable(status: PlanStatus) -> bool {
    matches!(status, PlanStatus::Optimal | PlanStatus::Feasible)
}

/// Every reason to refuse `plan` whole; empty: it may be executed.
///
/// Plan times count from the planner's snapshot, a moment before now, so
/// a swap arrives no later than its plan says: a hold that ends after the
/// plan's arrival ends after the real one too.
///
/// ```
/// use bridge::core::plan_check::{PlanFacts, PlanRefusal, check_plan};
/// use droneport_model::{Point, Station};
/// use shared_types::PlanStatus;
/// use shared_types::ipc::{PlanMsg, PlanSwap};
///
/// let swap = |uav, arrive: f64| PlanSwap {
///     uav, station: 201, after_waypoint: 1, mission_seq: Some(3),
///     depart_s: arrive - 30.0, arrive_station_s: arrive, resume_s: arrive + 90.0,
/// };
/// let plan = |swaps| PlanMsg {
///     plan_id: 1, planner_epoch: 1, based_on_state_version: 0, status: PlanStatus::Optimal,
///     energy_soc: 0.0, bound: 0.0, swaps, created_us: 0,
/// };
/// let facts = PlanFacts {
///     uavs: [1, 2].into(),
///     stations: [(201, Station::free(201, Point::zeros(), 2, 60.0))].into(),
///     ..PlanFacts::default()
/// };
/// assert!(check_plan(&plan(vec![swap(1, 100.0), swap(2, 160.0)]), &facts).is_empty());
/// let r = check_plan(&plan(vec![swap(1, 100.0), swap(2, 130.0)]), &facts);
/// assert!(matches!(r[..], [PlanRefusal::PadShared { uav: 1, other: 2, .. }]), "{r:?}");
/// ```
pub fn check_plan(plan: &PlanMsg, facts: &PlanFacts) -> Vec<PlanRefusal> {
    let mut out = Vec::new();
    for s in &plan.swaps {
        if !facts.uavs.contains(&s.uav) {
            out.push(PlanRefusal::UnknownUav {
                uav: s.uav,
                station: s.station,
            });
        } else if !facts.stations.contains_key(&s.station) {
            out.push(PlanRefusal::UnknownStation {
                uav: s.uav,
                station: s.station,
            });
        } else if !times_in_order(s) {
            out.push(PlanRefusal::BadTimes {
                uav: s.uav,
                station: s.station,
                depart_s: s.depart_s,
                arrive_s: s.arrive_station_s,
                resume_s: s.resume_s,
            });
        }
    }
    if !out.is_empty() || !executable(plan.status) {
        return out;
    }
    for (i, a) in plan.swaps.iter().enumerate() {
        let st = &facts.stations[&a.station];
        let occ = st.occupancy(a.arrive_station_s);
        for b in &plan.swaps[i + 1..] {
            if b.station == a.station
                && b.uav != a.uav
                && windows_overlap(occ, st.occupancy(b.arrive_station_s))
            {
                out.push(PlanRefusal::PadShared {
                    uav: a.uav,
                    other: b.uav,
                    station: a.station,
                    arrive_s: a.arrive_station_s,
                    other_arrive_s: b.arrive_station_s,
                    swap_time_s: st.swap_time_s,
                });
            }
        }
        if !st.pad_free_for(a.uav, occ) {
            out.push(PlanRefusal::PadReserved {
                uav: a.uav,
                station: a.station,
                holder: st.held_by,
                arrive_s: a.arrive_station_s,
                free_at_s: st.free_at_for(a.uav),
            });
        }
    }
    for (&uav, &(station, predicted_soc)) in &facts.reach {
        if predicted_soc.is_nan() || predicted_soc < UNREACHABLE_SOC {
            out.push(PlanRefusal::Unreachable {
                uav,
                station,
                predicted_soc,
            });
        }
    }
    out
}

fn times_in_order(s: &PlanSwap) -> bool {
    let t = [s.depart_s, s.arrive_station_s, s.resume_s];
    t.iter().all(|x| x.is_finite()) && t[0] <= t[1] && t[1] <= t[2]
}

/// The swap of `uav` whose reach is judged: its first in `plan`, when the
/// bridge would take it on now (its mission at seq `current`: Pk not
/// passed, or one leaving at once). A later one is reached with the pack
/// of the swaps before it; a first one already passed leaves the later
/// ones to the per-swap SoC check at take-on (the UAV flew on while the
/// plan was computed).
pub fn next_swap(plan: &PlanMsg, uav: u8, current: u16) -> Option<&PlanSwap> {
    plan.swaps
        .iter()
        .find(|s| s.uav == uav)
        .filter(|s| s.mission_seq.is_none_or(|pk| pk >= current))
}

impl super::Bridge {
    /// What [`check_plan`] judges `plan` with, from the deployment, the
    /// live model and each UAV's tracker and executor.
    pub fn plan_facts(&self, plan: &PlanMsg) -> PlanFacts {
        let live = self
            .world
            .scenario(&self.deployment)
            .ok()
            .map(|(scn, _)| scn);
        let stations = self
            .deployment
            .stations
            .iter()
            .map(|c| {
                let st = live
                    .as_ref()
                    .and_then(|scn| scn.stations.iter().find(|s| s.id == c.sysid).cloned())
                    .unwrap_or_else(|| {
                        Station::free(c.sysid, droneport_model::Point::zeros(), 0, c.swap_time_s)
                    });
                (c.sysid, st)
            })
            .collect();
        let ctx = super::context(&self.deployment, &self.opts, self.timeouts, &self.world);
        let mut reach = BTreeMap::new();
        for vc in &self.deployment.vehicles {
            let (Some(v), Some(ex)) = (self.vehicles.get(&vc.sysid), self.execs.get(&vc.sysid))
            else {
                continue;
            };
            // A swap under way is finished before the plan is looked at,
            // and a UAV reconciled after a restart is not looked at yet.
            if !v.is_seen()
                || self.is_reconciling(vc.sysid)
                || ex.swap.as_ref().is_some_and(|s| s.phase().is_started())
            {
                continue;
            }
            let state = v.current();
            let (Some(mission), Some(_)) = (v.mission(), v.home()) else {
                continue;
            };
            // Judged only when the picker would take a swap of it now: state
            // fully known, and a plan computed after its last swap ended.
            let swap_ended_after = ex
                .finished
                .is_some_and(|f| plan.based_on_state_version <= f.at_state_version);
            if mission.mission_version != state.mission_version
                || ex.mission_version != Some(state.mission_version)
                || v.is_downloading()
                || state.link_ok == 0
                || !state.soc.is_finite()
                || swap_ended_after
            {
                continue;
            }
            let Some(next) = next_swap(plan, vc.sysid, state.mission_seq) else {
                continue;
            };
            let Some(pad) = self
                .deployment
                .stations
                .iter()
                .find(|s| s.sysid == next.station)
                .map(|s| s.position)
            else {
                continue;
            };
            // With a full pack: whatever the UAV has now (the planner's
            // view of it is a moment older, and a swap refused for a low
            // SoC is refused alone at take-on), a station not reached even
            // so is out of its range.
            let mut view = crate::swap::VehicleView::new(state, v.home());
            view.soc = 1.0;
            let model = ctx.flight_model(vc, state);
            if let Ok(p) =
                crate::swap::predict_soc(&view, &mission.items, next.mission_seq, pad, model)
            {
                reach.insert(vc.sysid, (next.station, p));
            }
        }
        PlanFacts {
            uavs: self.deployment.vehicles.iter().map(|v| v.sysid).collect(),
            stations,
            reach,
        }
    }

    /// Logs a plan refused whole, each reason with the plan, UAV and
    /// station, and says so on swap_status: UAV 0 and station 0 (a plan,
    /// no one swap), phase Failed, safe action ContinueMission (nothing
    /// changes: the plan held before stays in force), the first reason.
    pub(super) fn refuse_plan(&mut self, now: super::Millis, plan: &PlanMsg, why: &[PlanRefusal]) {
        for r in why {
            let (uav, station) = r.subject();
            tracing::warn!(
                plan_id = plan.plan_id,
                epoch = plan.planner_epoch,
                uav,
                station,
                reason = %r,
                "plan refused whole: none of it is executed, the plan held before stays"
            );
        }
        let mut st = shared_types::ipc::SwapStatus::new(0, 0, plan.plan_id, None);
        st.phase = shared_types::ipc::SwapPhase::Failed as u8;
        st.safe_action = shared_types::ipc::SafeAction::ContinueMission as u8;
        if let Some(r) = why.first() {
            st.set_reason(&format!("plan refused: {r}"));
        }
        st.stamp_us = now.saturating_mul(1000);
        st.state_version = self.counter.current();
        self.publications.push_back(super::Publication::Swap(st));
    }
}

#[cfg(test)]
mod tests;

//! The monitor: what the test process sees on the vehicle, station,
//! swap_status and plan services, and the invariants it checks on every
//! sample (lowest SoC, one UAV per pad), and how each UAV ends.

use std::collections::BTreeMap;

use planner::model::Scenario;
use shared_types::ipc::{PlanMsg, SafeAction, StationState, SwapPhase, SwapStatus, VehicleState};

/// MAV_LANDED_STATE_ON_GROUND.
const ON_GROUND: u8 = 1;
/// A UAV this close (horizontally) to a station is on its pad.
pub const PAD_RADIUS_M: f64 = 3.0;
/// Telemetry reports whole percent: a UAV may be seen one step below.
pub const SOC_STEP: f64 = 0.01;

/// A plan as received: when, and what it covered.
#[derive(Debug, Clone)]
pub struct SeenPlan {
    pub t_s: f64,
    pub epoch: u64,
    pub plan_id: u64,
    pub based_on: u64,
    pub status: shared_types::PlanStatus,
}

/// A swap status as received, with the monitor's time.
#[derive(Debug, Clone)]
pub struct SeenStatus {
    pub t_s: f64,
    pub status: SwapStatus,
    /// Published by the bridge's `bridge_start`-th start.
    pub bridge_start: u32,
}

/// What the monitor knows of one UAV.
#[derive(Debug, Default)]
pub struct UavSeen {
    pub last: Option<VehicleState>,
    /// Lowest SoC while armed.
    pub min_soc: Option<f64>,
    pub reached_last: bool,
    pub completed: bool,
    /// The latest swap status, and which bridge start sent it.
    pub swap: Option<SeenStatus>,
    /// The latest non-empty reason on swap_status.
    pub reason: Option<String>,
    pub first_seen_s: Option<f64>,
    /// When it was first seen armed.
    pub armed_s: Option<f64>,
    /// The state version of its first sample.
    pub first_version: Option<u64>,
}

impl UavSeen {
    /// Whether it is on the ground, disarmed, on station `st`'s pad.
    fn on_pad(&self, st: &planner::model::Station) -> bool {
        self.last
            .as_ref()
            .is_some_and(|v| v.landed_state == ON_GROUND && dist_xy(v, st) <= PAD_RADIUS_M)
    }

    /// The swap phase it holds a pad in, with the station: ToStation to
    /// Starting, as the latest status says.
    fn pad_phase(&self) -> Option<(u8, SwapPhase)> {
        let w = &self.swap.as_ref()?.status;
        let p = w.phase()?;
        (p == SwapPhase::ToStation || p.on_pad()).then_some((w.station, p))
    }
}

fn dist_xy(v: &VehicleState, st: &planner::model::Station) -> f64 {
    (v.local_enu_m[0] - st.position.x).hypot(v.local_enu_m[1] - st.position.y)
}

/// How a UAV ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    Completed,
    /// Landed and disarmed on the station's pad, with this reason on swap_status.
    WaitsOnPad {
        station: u8,
        reason: String,
    },
    /// Landed and disarmed by the station's pad (held by another) to hop
    /// onto it once free ([`droneport_tests::waits_by_pad`]).
    WaitsByPad {
        station: u8,
        reason: String,
    },
    /// Anything else, described.
    Unsafe(String),
}

/// Everything the monitor saw.
pub struct Monitor {
    pub scn: Scenario,
    pub min_soc: f64,
    pub uavs: BTreeMap<u8, UavSeen>,
    pub stations: BTreeMap<u8, StationState>,
    pub plans: Vec<SeenPlan>,
    pub statuses: Vec<SeenStatus>,
    /// Broken invariants: what, when first seen, how many samples showed it.
    pub violations: Vec<(String, f64, usize)>,
    /// Which bridge start is running (1 for the first).
    pub bridge_start: u32,
}

impl Monitor {
    /// A monitor of the fleet of `scn` (the deployment's scenario).
    pub fn new(scn: Scenario) -> Self {
        let uavs = scn
            .uavs
            .iter()
            .map(|u| (u.id, UavSeen::default()))
            .collect();
        Monitor {
            min_soc: scn.min_soc,
            scn,
            uavs,
            stations: BTreeMap::new(),
            plans: Vec::new(),
            statuses: Vec::new(),
            violations: Vec::new(),
            bridge_start: 1,
        }
    }

    /// Records a broken invariant; the same one again only counts.
    pub fn violation(&mut self, t_s: f64, what: String) {
        match self.violations.iter_mut().find(|v| v.0 == what) {
            Some(v) => v.2 += 1,
            None => self.violations.push((what, t_s, 1)),
        }
    }

    /// The broken invariants as lines, with the lowest SoC of each UAV
    /// that went below min SoC.
    pub fn violation_lines(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .violations
            .iter()
            .map(|(w, t, n)| format!("from t={t:.0}s ({n} samples): {w}"))
            .collect();
        for (id, u) in &self.uavs {
            if let Some(q) = u.min_soc.filter(|q| *q < self.min_soc - SOC_STEP - 1e-4) {
                out.push(format!(
                    "UAV {id}: lowest SoC {q:.2} (min {})",
                    self.min_soc
                ));
            }
        }
        out
    }

    /// A vehicle sample: its lowest SoC, its completion, and the pads.
    pub fn vehicle(&mut self, t_s: f64, s: VehicleState) {
        let min_soc = self.min_soc;
        let Some(u) = self.uavs.get_mut(&s.sysid) else {
            return;
        };
        u.first_seen_s.get_or_insert(t_s);
        u.first_version.get_or_insert(s.state_version);
        if s.is_armed() {
            u.armed_s.get_or_insert(t_s);
        }
        let mut low = None::<f64>;
        if s.is_armed()
            && let Some(q) = s.soc()
        {
            let q = f64::from(q);
            u.min_soc = Some(u.min_soc.map_or(q, |m| m.min(q)));
            if q < min_soc - SOC_STEP - 1e-4 {
                low = Some(q);
            }
        }
        let at_last = s.mission_count > 0 && s.mission_seq + 1 >= s.mission_count;
        if s.is_armed() && at_last {
            u.reached_last = true;
        }
        let on_ground = !s.is_armed() && s.landed_state <= ON_GROUND;
        let loiter_at_end = s.is_armed() && at_last && droneport_mav_mode_is_loiter(s.custom_mode);
        if u.reached_last && (on_ground || loiter_at_end) {
            u.completed = true;
        }
        u.last = Some(s);
        if low.is_some() {
            self.violation(
                t_s,
                format!(
                    "UAV {} below min SoC {min_soc} by more than one step",
                    s.sysid
                ),
            );
        }
        self.check_pads(t_s);
    }

    /// A station sample.
    pub fn station(&mut self, t_s: f64, s: StationState) {
        self.stations.insert(s.sysid, s);
        self.check_pads(t_s);
    }

    /// A swap status: one UAV per pad among the swaps, and its reason.
    pub fn swap_status(&mut self, t_s: f64, w: SwapStatus) {
        let seen = SeenStatus {
            t_s,
            status: w,
            bridge_start: self.bridge_start,
        };
        self.statuses.push(seen.clone());
        if let Some(u) = self.uavs.get_mut(&w.uav) {
            if !w.reason().is_empty() {
                u.reason = Some(w.reason().to_string());
            }
            u.swap = Some(seen);
        }
        self.check_pads(t_s);
    }

    /// A plan.
    pub fn plan(&mut self, t_s: f64, p: &PlanMsg) {
        self.plans.push(SeenPlan {
            t_s,
            epoch: p.planner_epoch,
            plan_id: p.plan_id,
            based_on: p.based_on_state_version,
            status: p.status,
        });
    }

    /// No pad holds two UAVs: on the ground within 3 m of it, with swaps
    /// in ToStation..Starting at it (statuses of the running bridge only:
    /// a killed bridge's last word is no state), or the station busy with
    /// one while another stands on it too.
    fn check_pads(&mut self, t_s: f64) {
        let mut found = Vec::new();
        for st in &self.scn.stations {
            let on: Vec<u8> = self
                .uavs
                .iter()
                .filter(|(_, u)| u.on_pad(st))
                .map(|(id, _)| *id)
                .collect();
            if on.len() > 1 {
                found.push(format!(
                    "UAVs {on:?} on the ground on the pad of station {}",
                    st.id
                ));
            }
            let booked: Vec<(u8, SwapPhase)> = self
                .uavs
                .iter()
                .filter_map(|(id, u)| {
                    let fresh = u.swap.as_ref()?.bridge_start == self.bridge_start;
                    u.pad_phase()
                        .filter(|(s, _)| fresh && *s == st.id)
                        .map(|(_, p)| (*id, p))
                })
                .collect();
            if booked.len() > 1 {
                found.push(format!(
                    "swaps {booked:?} hold the pad of station {} at once",
                    st.id
                ));
            }
            if let Some(ss) = self.stations.get(&st.id)
                && ss.busy != 0
                && ss.swap_uav != 0
                && on.contains(&ss.swap_uav)
                && on.len() > 1
            {
                found.push(format!(
                    "station {} busy with UAV {} while UAVs {on:?} stand on it",
                    st.id, ss.swap_uav
                ));
            }
        }
        for f in found {
            self.violation(t_s, f);
        }
    }

    /// How UAV `id` ends (now).
    pub fn end_of(&self, id: u8) -> End {
        let u = &self.uavs[&id];
        if u.completed {
            return End::Completed;
        }
        let Some(v) = &u.last else {
            return End::Unsafe("never seen".into());
        };
        let pad = self.scn.stations.iter().find(|st| u.on_pad(st));
        let by = u.reason.as_ref().and_then(|r| {
            let down = !v.is_armed() && v.landed_state == ON_GROUND;
            self.scn
                .stations
                .iter()
                .find(|st| down && droneport_tests::waits_by_pad(dist_xy(v, st), r))
        });
        match (pad, &u.reason) {
            (Some(st), Some(r)) if !v.is_armed() => End::WaitsOnPad {
                station: st.id,
                reason: r.clone(),
            },
            (None, Some(r)) if by.is_some() => End::WaitsByPad {
                station: by.map_or(0, |st| st.id),
                reason: r.clone(),
            },
            _ => End::Unsafe(format!(
                "mission not completed: armed {}, landed state {}, item {}/{}, SoC {:.2}, \
                 on pad {:?}, last swap status {:?}, reason {:?}",
                v.armed,
                v.landed_state,
                v.mission_seq,
                v.mission_count,
                v.soc,
                pad.map(|s| s.id),
                u.swap
                    .as_ref()
                    .map(|w| (w.status.station, w.status.phase())),
                u.reason
            )),
        }
    }

    /// Whether every UAV has ended safely (completed or waiting on a pad).
    pub fn all_settled(&self) -> bool {
        self.uavs
            .keys()
            .all(|id| !matches!(self.end_of(*id), End::Unsafe(_)))
    }

    /// Whether every UAV has flown and is now disarmed on the ground
    /// (ended well or not: nothing will change any more). A UAV on a pad
    /// for a swap under way is not down: the run ended once at the
    /// moment a 60 s swap was done, the UAV about to take off.
    pub fn all_down(&self) -> bool {
        self.uavs.values().all(|u| {
            u.min_soc.is_some()
                && u.last
                    .as_ref()
                    .is_some_and(|v| !v.is_armed() && v.landed_state == ON_GROUND)
                && u.swap
                    .as_ref()
                    .is_none_or(|w| !w.status.phase().is_some_and(|p| p.holds_pad()))
        })
    }

    /// Lowest SoC of the whole fleet while armed.
    pub fn fleet_min_soc(&self) -> Option<f64> {
        self.uavs
            .values()
            .filter_map(|u| u.min_soc)
            .min_by(f64::total_cmp)
    }

    /// The first swap status after `t_s` (for `uav` if given) matching `f`.
    pub fn first_status_after(
        &self,
        t_s: f64,
        uav: Option<u8>,
        f: impl Fn(&SeenStatus) -> bool,
    ) -> Option<&SeenStatus> {
        self.statuses
            .iter()
            .find(|w| w.t_s >= t_s && uav.is_none_or(|u| w.status.uav == u) && f(w))
    }

    /// The first plan after `t_s` matching `f`.
    pub fn first_plan_after(&self, t_s: f64, f: impl Fn(&SeenPlan) -> bool) -> Option<&SeenPlan> {
        self.plans.iter().find(|p| p.t_s >= t_s && f(p))
    }

    /// Guard decisions (the bridge's own, no plan) seen, with time.
    pub fn guard_decisions(&self) -> Vec<&SeenStatus> {
        self.statuses
            .iter()
            .filter(|w| {
                w.status.plan_id == bridge_guard_plan_id()
                    && w.status
                        .safe_action()
                        .is_some_and(|a| a != SafeAction::None)
            })
            .collect()
    }
}

/// `bridge::execution::GUARD_PLAN_ID`: the plan id of the guard's own swaps.
pub const fn bridge_guard_plan_id() -> u64 {
    0
}

/// PX4's AUTO.LOITER (main mode 4, sub mode 3) in HEARTBEAT `custom_mode`.
fn droneport_mav_mode_is_loiter(custom_mode: u32) -> bool {
    (custom_mode >> 16) & 0xff == 4 && (custom_mode >> 24) & 0xff == 3
}

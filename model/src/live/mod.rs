//! The latest samples of every vehicle, mission and station, and the
//! scenario they describe now, built directly as model types (no scenario
//! file in between): the live planner plans on it and the bridge's reserve
//! guard judges with it.
//!
//! Pads and batteries already taken are counted ([`stations`]): a station's
//! pad held by a UAV on its way in, swapping or parked there is free only
//! from when that UAV is expected to leave it (`Station::free_at_s`), and
//! packs promised to UAVs ([`booked_batteries`]) are not offered to others.

mod charging;
mod stations;

pub use stations::{REPORT_LAG_US, booked_batteries, books_battery};

use std::collections::BTreeMap;

mod learn;
pub use learn::Learned;

use shared_types::ipc::{MissionMsg, StationState, SwapPhase, SwapStatus, VehicleState};

use crate::deployment::{Deployment, VehicleConfig};
use crate::geo::{EnuFrame, valid_position};
use crate::route::{RouteRules, is_route_point, item_position, mission_route};
use crate::{Arrival, Point, Scenario, Speeds, Uav, VerticalRates, simulate};

/// PX4 reports `battery_remaining` in whole percent: 41 % may be 40.x %,
/// so the planner starts from the reported SoC minus one step (never
/// above the truth, at the cost of one percent of reserve).
pub const SOC_REPORT_STEP: f64 = 0.01;

/// Flight PX4 spends on a station approach that the planning model does
/// not count: the jerk-limited stop over the pad (about 4 s from 5 m/s),
/// the hover before NAV_LAND engages, the slower landing below
/// MPC_LAND_ALT2. The live plans keep this much flight in hand at every
/// station arrival: their reserve is min_soc plus this over the shortest
/// battery of the fleet (the seeded campaign found arrivals up to 2 %
/// below a reserve planned to the last second, `tests/tests/campaign.rs`).
pub const APPROACH_ALLOWANCE_S: f64 = 12.0;

/// The reserve the live plans keep: `min_soc` plus
/// [`APPROACH_ALLOWANCE_S`] of the fleet's shortest battery.
pub fn live_reserve(d: &Deployment) -> f64 {
    let shortest = d
        .vehicles
        .iter()
        .map(|v| v.max_flight_time_s)
        .filter(|t| t.is_finite() && *t > 0.0)
        .fold(f64::INFINITY, f64::min);
    let extra = if shortest.is_finite() {
        APPROACH_ALLOWANCE_S / shortest
    } else {
        0.0
    };
    d.planner.min_soc + extra
}

/// Where a UAV waits for a pad another UAV holds: this far from it (m),
/// clear of the pad the holder lands on and climbs off (the bridge's
/// WaitPad), [`hold_z`] high.
pub const HOLD_STANDOFF_M: f64 = 25.0;
/// A UAV standing within [`HOP_RADIUS_M`] of a pad (landed by it to wait,
/// [`HOLD_STANDOFF_M`] away) hops onto it this high above the pad, not at
/// its mission's altitude: the take-off and the descent are most of the
/// hop, and the charge for them is what decides whether it can wait
/// landed there at all.
pub const HOP_ALT_M: f64 = 10.0;
/// See [`HOP_ALT_M`].
pub const HOP_RADIUS_M: f64 = 2.0 * HOLD_STANDOFF_M;

/// The altitude a UAV standing at `ground` flies to `pad` at: its
/// mission's `mission_z`, or [`HOP_ALT_M`] over the pad for a hop.
///
/// ```
/// use droneport_model::{Point, live};
/// let pad = Point::new(0.0, 0.0, 0.0);
/// assert_eq!(live::hop_cruise_z(Point::new(25.0, 0.0, 0.0), pad, 30.0), 10.0);
/// assert_eq!(live::hop_cruise_z(Point::new(300.0, 0.0, 0.0), pad, 30.0), 30.0);
/// ```
pub fn hop_cruise_z(ground: Point, pad: Point, mission_z: f64) -> f64 {
    if (ground.xy() - pad.xy()).norm() <= HOP_RADIUS_M {
        mission_z.min(pad.z.max(ground.z) + HOP_ALT_M)
    } else {
        mission_z
    }
}

/// The altitude a UAV waits at by a held pad: [`HOP_ALT_M`] above the pad,
/// never above its cruise altitude `cruise_z`. PX4 descends at
/// MPC_LAND_SPEED near the ground (0.7 m/s): from 30 m the approach once
/// the pad frees was 48 s, the landing where it holds 43 s; from 10 m they
/// are 19 s and 14 s, which is the hover a UAV waiting gains (the descent
/// itself is flown while it waits).
///
/// ```
/// use droneport_model::{Point, live};
/// assert_eq!(live::hold_z(Point::new(0.0, 0.0, 2.0), 30.0), 12.0);
/// assert_eq!(live::hold_z(Point::new(0.0, 0.0, 0.0), 8.0), 8.0);
/// ```
pub fn hold_z(pad: Point, cruise_z: f64) -> f64 {
    cruise_z.min(pad.z + HOP_ALT_M)
}

/// Where a UAV at `from` waits for `pad` another UAV holds (the bridge's
/// WaitPad, and the guard's hold by a held pad): [`HOLD_STANDOFF_M`] from
/// it on the side it comes from, at `z`; one over the pad backs out east.
///
/// ```
/// use droneport_model::{Point, live};
/// let pad = Point::new(300.0, 0.0, 0.0);
/// let h = live::hold_point(pad, Point::new(0.0, 0.0, 30.0), 30.0);
/// assert!((h - Point::new(275.0, 0.0, 30.0)).norm() < 1e-9);
/// ```
pub fn hold_point(pad: Point, from: Point, z: f64) -> Point {
    let d = (from.xy() - pad.xy()).norm();
    let (ux, uy) = if d > 1.0 {
        ((from.x - pad.x) / d, (from.y - pad.y) / d)
    } else {
        (1.0, 0.0)
    };
    Point::new(
        pad.x + ux * HOLD_STANDOFF_M,
        pad.y + uy * HOLD_STANDOFF_M,
        z,
    )
}

/// Horizontal distance from a pad within which an airborne UAV is in the
/// pad's air column (taking off from it, landing on it, hovering over it):
/// the pad is not free for another UAV until it is out of it.
pub const PAD_AIRSPACE_M: f64 = 10.0;

/// The blocking margin the live plans keep around each swap at a station:
/// at least the deployment's `safety_margin_s`, and enough that one UAV's
/// take-off from the pad and the next one's approach from its holding
/// point fit between two swaps (the bridge reserves a pad from leaving
/// for it until the take-off: the next UAV starts its approach only then,
/// and FORMAT.md's windows count neither). Two margins separate two
/// swaps, so each is half of the slowest UAV's take-off to its highest
/// route point plus its approach from [`HOLD_STANDOFF_M`].
pub fn live_margin(uavs: &[Uav], safety_margin_s: f64) -> f64 {
    let gap = uavs
        .iter()
        .map(|u| {
            let top = u.route.points.iter().map(|p| p.z).fold(0.0, f64::max);
            let (up, down) = u
                .vertical
                .map_or((u.speed_mps, u.speed_mps), |r| (r.climb_mps, r.descent_mps));
            top / up + HOLD_STANDOFF_M / u.speed_mps + top / down
        })
        .filter(|t| t.is_finite())
        .fold(0.0, f64::max);
    safety_margin_s.max(gap / 2.0)
}

/// `scn` as the live planner of its deployment would plan it from the
/// start: with the live reserve ([`live_reserve`]) and margin
/// ([`live_margin`]). The go / no-go of a
/// fleet asks for a plan of this one: a fleet that is only feasible
/// without the approach allowance has no live plan, and flies on the
/// reserve guard alone.
///
/// ```
/// use droneport_model::{deployment::Deployment, live, survey};
/// let scn = survey::builtin_survey().unwrap();
/// let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
/// assert!(live::with_live_reserve(&scn, &d).min_soc > scn.min_soc);
/// ```
pub fn with_live_reserve(scn: &Scenario, d: &Deployment) -> Scenario {
    Scenario {
        min_soc: live_reserve(d),
        safety_margin_s: live_margin(&scn.uavs, scn.safety_margin_s),
        ..scn.clone()
    }
}

/// How a vehicle is flown in the model: its own PX4 parameters where it
/// reported them (`VehicleState`), the deployment's values otherwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleRules {
    /// MPC_XY_CRUISE, else `speed_mps`.
    pub speeds: Speeds,
    /// RTL_RETURN_ALT, else `rtl_return_alt_m`.
    pub rtl_return_alt_m: f64,
}

impl VehicleRules {
    /// The rules for `v` given what its vehicle reported in `s`.
    ///
    /// PX4 climbs at MPC_TKO_SPEED on take-off and MPC_Z_V_AUTO_UP on
    /// mission legs, and descends at MPC_Z_V_AUTO_DN, slowing to
    /// MPC_LAND_SPEED near the ground; the model has one climb and one
    /// descent rate for every leg, so it takes the smaller of each pair:
    /// a slower rate means a longer, costlier leg, so the plan never
    /// expects the vehicle to arrive sooner or with more charge than it
    /// will. A rate the vehicle did not report falls back to the other
    /// one of its pair, then to the deployment's; without both rates the
    /// model flies 3-D distance / speed.
    pub fn of(v: &VehicleConfig, s: &VehicleState) -> VehicleRules {
        let positive = |name: &str| {
            s.param(name)
                .map(f64::from)
                .filter(|x| x.is_finite() && *x > 0.0)
        };
        let slower = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let own = v.vertical();
        let climb = slower(positive("MPC_TKO_SPEED"), positive("MPC_Z_V_AUTO_UP"))
            .or(own.map(|r| r.climb_mps));
        let descent = slower(positive("MPC_Z_V_AUTO_DN"), positive("MPC_LAND_SPEED"))
            .or(own.map(|r| r.descent_mps));
        let vertical = match (climb, descent) {
            (Some(climb_mps), Some(descent_mps)) => Some(VerticalRates {
                climb_mps,
                descent_mps,
            }),
            _ => None,
        };
        let rtl_return_alt_m = s
            .param("RTL_RETURN_ALT")
            .map(f64::from)
            .filter(|x| *x >= 0.0)
            .unwrap_or(v.rtl_return_alt_m);
        VehicleRules {
            speeds: Speeds {
                horizontal_mps: positive("MPC_XY_CRUISE").unwrap_or(v.speed_mps),
                vertical,
            },
            rtl_return_alt_m,
        }
    }
}

/// What the planner knows now. Keyed by sysid, so the order (and the plan)
/// does not depend on the order samples arrived in.
#[derive(Debug, Default, Clone)]
pub struct WorldModel {
    vehicles: BTreeMap<u8, VehicleState>,
    missions: BTreeMap<u8, MissionMsg>,
    stations: BTreeMap<u8, StationState>,
    swaps: BTreeMap<u8, SwapStatus>,
    /// Where each vehicle's RETURN_TO_LAUNCH lands: PX4 sets home where it
    /// arms, so the last position seen on the ground disarmed, or at arming.
    homes: BTreeMap<u8, [f64; 3]>,
    /// Evidence of each vehicle's real drain and progress ([`learn`]).
    tracks: BTreeMap<u8, learn::Track>,
    /// Simulated seconds per second of the samples' `stamp_us` (a
    /// simulator's speed-up; 0 means 1).
    time_scale: f64,
    /// When each UAV's swap left Swapping (for [`booked_batteries`]).
    memory: stations::SwapMemory,
    /// Each station's slots charging, and the rate seen ([`charging`]).
    charging: BTreeMap<u8, charging::ChargeTrack>,
}

/// The inputs a plan was made from, to tell when to plan again.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Snapshot {
    /// Per planned vehicle: (sysid, mission_version, soc).
    vehicles: Vec<(u8, u32, f64)>,
    /// Per station: (sysid, charged batteries).
    stations: Vec<(u8, u8)>,
    /// Vehicles planned from a station's pad: (sysid, station).
    at_station: Vec<(u8, u8)>,
    /// Per planned vehicle: (sysid, planned drain factor, planned speed
    /// factor) of what was learned ([`Learned::planned_drain`]).
    learned: Vec<(u8, f64, f64)>,
    /// Per station: (sysid, holder of its pad, held for good).
    pads: Vec<(u8, Option<u8>, bool)>,
    /// Highest state_version of the samples used.
    pub state_version: u64,
    /// Per planned vehicle: for each route point's mission seq, the lowest
    /// SoC the plan predicts before the vehicle reaches it (station
    /// arrivals on the way included).
    predicted: Vec<(u8, Vec<(u16, f64)>)>,
}

impl Snapshot {
    /// Remember what the plan `swaps` (per UAV of `scn`) predicts, so that a
    /// vehicle doing worse than planned triggers a new plan.
    pub fn set_predictions(&mut self, scn: &Scenario, swaps: &[Vec<(usize, usize)>]) {
        self.predicted.clear();
        for (ui, u) in scn.uavs.iter().enumerate() {
            let tr = simulate(scn, ui, &swaps[ui]);
            let mut per_point = Vec::new();
            let mut low = f64::INFINITY;
            for &(arrival, _, soc) in &tr.arrivals {
                low = low.min(soc);
                if let Arrival::Point { k } = arrival
                    && let Some(seq) = u.route.seqs[k]
                {
                    per_point.push((seq, low));
                    low = f64::INFINITY;
                }
            }
            self.predicted.push((u.id, per_point));
        }
    }

    /// The lowest SoC planned for `sysid` before it reaches mission item `seq`.
    fn predicted_low(&self, sysid: u8, seq: u16) -> Option<f64> {
        let (_, points) = self.predicted.iter().find(|(id, _)| *id == sysid)?;
        points.iter().find(|(s, _)| *s >= seq).map(|&(_, soc)| soc)
    }
}

/// Why the world no longer matches the last plan.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplanReason {
    /// No plan yet.
    First,
    /// A vehicle or station appeared or went away.
    Fleet,
    /// A vehicle's mission changed.
    Mission(u8),
    /// A vehicle's SoC fell below what the plan predicted.
    Soc(u8),
    /// A station's charged batteries changed.
    Batteries(u8),
    /// A vehicle left for a station, or got back on its mission.
    Swap(u8),
    /// What was learned of a vehicle's drain or progress moved by
    /// [`LEARNED_REPLAN_DELTA`] or more since the last plan.
    Learned(u8),
    /// A station's pad was taken, freed, or given up for good.
    Pad(u8),
    /// Nothing changed, but the last plan is older than `replan_period_s`.
    Periodic,
}

/// A relative change of a planned drain or speed factor that makes a new
/// plan due: a vehicle draining faster or flying slower than planned is
/// replanned before it matters.
pub const LEARNED_REPLAN_DELTA: f64 = 0.03;

/// Why no scenario can be built now.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// No configured vehicle has a position, a SoC and a mission with route left.
    #[error(
        "nothing to plan: no configured vehicle has a position, a SoC and a mission with route left"
    )]
    NothingToPlan,
}

impl WorldModel {
    /// A world whose samples are stamped in a clock `time_scale` times
    /// slower than the vehicles' (a simulator at `--speedup`): the learned
    /// drain and progress are per simulated second.
    pub fn with_time_scale(time_scale: f64) -> WorldModel {
        WorldModel {
            time_scale: if time_scale.is_finite() && time_scale > 0.0 {
                time_scale
            } else {
                1.0
            },
            ..Default::default()
        }
    }

    /// Takes a vehicle's sample: its state, its home, and evidence of how
    /// it really drains and progresses.
    pub fn update_vehicle(&mut self, s: &VehicleState) {
        let scale = if self.time_scale > 0.0 {
            self.time_scale
        } else {
            1.0
        };
        let t = s.stamp_us as f64 * 1e-6 * scale;
        self.tracks
            .entry(s.sysid)
            .or_default()
            .update(self.vehicles.get(&s.sysid), s, t);
        let pos = [s.lat_deg, s.lon_deg, s.rel_alt_m];
        let on_ground =
            s.landed_state == shared_types::ipc::LandedState::ON_GROUND || !s.is_armed();
        let was_armed = self.vehicles.get(&s.sysid).is_some_and(|p| p.is_armed());
        if valid_position(pos[0], pos[1], pos[2])
            && (on_ground && !s.is_armed() || s.is_armed() && !was_armed)
        {
            self.homes.insert(s.sysid, pos);
        }
        self.vehicles.insert(s.sysid, *s);
    }

    /// Where `sysid`'s RETURN_TO_LAUNCH lands, `[lat, lon, alt above home]`,
    /// if it has been seen on the ground.
    pub fn home(&self, sysid: u8) -> Option<[f64; 3]> {
        self.homes.get(&sysid).copied()
    }

    /// Where the vehicle of `s`, now at `p0`, lands on RTL, in the local
    /// frame: its HOME_POSITION when it reported one; else where it was
    /// last seen on the ground ([`Self::home`]); else below where it is.
    /// The altitude is 0: vehicle altitudes are taken relative to home
    /// (`rel_alt_m`) as altitudes above the origin, so home is at 0 in that
    /// frame whatever its AMSL altitude (which the deployment's origin
    /// altitude need not match).
    fn planned_home(&self, s: &VehicleState, enu: &EnuFrame, p0: Point) -> Point {
        let reported = s
            .home()
            .filter(|h| valid_position(h[0], h[1], 0.0))
            .map(|h| [h[0], h[1], 0.0]);
        match reported.or_else(|| self.home(s.sysid)) {
            Some(h) => enu.to_local(h[0], h[1], h[2]),
            None => Point::new(p0.x, p0.y, 0.0),
        }
    }

    /// Takes a vehicle's mission; progress learned on another route is dropped.
    pub fn update_mission(&mut self, m: MissionMsg) {
        let same_route =
            self.missions.get(&m.sysid).is_some_and(|old| {
                old.items.len() == m.items.len()
                    && old.items.iter().zip(&m.items).all(|(a, b)| {
                        a.command == b.command && a.params == b.params && a.seq == b.seq
                    })
            });
        if !same_route && let Some(t) = self.tracks.get_mut(&m.sysid) {
            t.mission_changed();
        }
        self.missions.insert(m.sysid, m);
    }

    /// What has been learned about `sysid` (configured in `d`): its real
    /// drain and progress against the model, with the evidence; `None`
    /// for a vehicle not configured or never seen.
    pub fn learned(&self, d: &Deployment, sysid: u8) -> Option<Learned> {
        let v = d.vehicles.iter().find(|v| v.sysid == sysid)?;
        let s = self.vehicles.get(&sysid)?;
        let track = self.tracks.get(&sysid)?;
        let enu = EnuFrame::new(d.origin);
        let place = |it: &shared_types::MissionItem| {
            let [lat, lon, alt] = item_position(it, d.origin[2]);
            enu.to_local(lat, lon, alt)
        };
        let vr = VehicleRules::of(v, s);
        let rules = RouteRules {
            own: vr.speeds,
            home: Point::zeros(),
            rtl_return_alt_m: vr.rtl_return_alt_m,
        };
        let items = self.missions.get(&sysid).map(|m| m.items.as_slice());
        Some(track.learned(v.max_flight_time_s, items, &rules, place))
    }

    /// The SoC use per second (simulated) measured for `sysid`: this
    /// pack's, else its last flight's. A process that restarts keeps it
    /// ([`Self::restore_drain_rate`]): a UAV draining fast is not planned
    /// on the configured drain again until a new pack proves it.
    ///
    /// ```
    /// use droneport_model::live::WorldModel;
    /// let mut w = WorldModel::default();
    /// assert_eq!(w.drain_rate(1), None);
    /// w.restore_drain_rate(1, 1.0 / 480.0);
    /// assert_eq!(w.drain_rate(1), Some(1.0 / 480.0));
    /// ```
    pub fn drain_rate(&self, sysid: u8) -> Option<f64> {
        self.tracks.get(&sysid)?.rate()
    }

    /// Takes back a [`Self::drain_rate`] kept over a restart.
    pub fn restore_drain_rate(&mut self, sysid: u8, rate_per_s: f64) {
        self.tracks
            .entry(sysid)
            .or_default()
            .set_prior_rate(rate_per_s);
    }

    pub fn update_station(&mut self, s: &StationState) {
        let scale = self.scale();
        self.charging.entry(s.sysid).or_default().update(s, scale);
        self.stations.insert(s.sysid, *s);
    }

    pub fn update_swap(&mut self, s: &SwapStatus) {
        self.memory.note(s);
        self.swaps.insert(s.uav, *s);
    }

    /// The latest swap status of each UAV that has one, by UAV id: what
    /// the planner keeps of swaps the bridge has started.
    pub fn swap_statuses(&self) -> impl Iterator<Item = &SwapStatus> {
        self.swaps.values()
    }

    /// The swap `sysid` is in between leaving its mission and taking off
    /// from the station again, if any (and its station is configured).
    fn swap_at_station(&self, d: &Deployment, sysid: u8) -> Option<(&SwapStatus, SwapPhase)> {
        let w = self.swaps.get(&sysid)?;
        let phase = w.phase()?;
        let known = d.stations.iter().any(|st| st.sysid == w.station);
        (known && (phase == SwapPhase::ToStation || phase.on_pad())).then_some((w, phase))
    }

    /// The scenario of now, with the snapshot it was made from. Vehicles
    /// without a usable fix, SoC or mission are left out (and logged).
    pub fn scenario(&self, d: &Deployment) -> Result<(Scenario, Snapshot), WorldError> {
        let enu = EnuFrame::new(d.origin);
        let place = |it: &shared_types::MissionItem| {
            let [lat, lon, alt] = item_position(it, d.origin[2]);
            enu.to_local(lat, lon, alt)
        };
        let mut snap = Snapshot::default();
        let mut uavs = Vec::new();
        for v in &d.vehicles {
            let (Some(s), Some(m)) = (self.vehicles.get(&v.sysid), self.missions.get(&v.sysid))
            else {
                continue;
            };
            let Some(soc) = s.soc().filter(|x| x.is_finite()) else {
                tracing::debug!(sysid = v.sysid, "no SoC yet: not planned");
                continue;
            };
            let mut pos = [s.lat_deg, s.lon_deg, s.rel_alt_m];
            if !valid_position(pos[0], pos[1], pos[2]) {
                tracing::debug!(sysid = v.sysid, "no position fix yet: not planned");
                continue;
            }
            let mut soc = (f64::from(soc) - SOC_REPORT_STEP).clamp(0.0, 1.0);
            let mut current = s.mission_seq;
            let mut on_pad = false;
            // In the middle of a swap the vehicle is where its swap puts
            // it, not where it is: on the station's pad, resuming at the
            // resume item (never the current one: PX4 before 2026 reset it
            // on disarm, and a power cycle still does), with
            // the station's best pack until the swap is done.
            if let Some((w, phase)) = self.swap_at_station(d, v.sysid) {
                let st = d
                    .stations
                    .iter()
                    .find(|st| st.sysid == w.station)
                    .expect("swap_at_station checks it");
                pos = st.position;
                current = w.resume_seq;
                if matches!(
                    phase,
                    SwapPhase::ToStation | SwapPhase::Landing | SwapPhase::Swapping
                ) {
                    // Whole percent too: planned one step low, as the
                    // vehicle's own report will be (planned as reported
                    // on the pad and a step lower once in the air, a
                    // marginal rest of the mission had a swap planned
                    // after every swap).
                    soc = self
                        .stations
                        .get(&w.station)
                        .and_then(|x| x.batteries().max())
                        .map_or(1.0, |pct| f64::from(pct) / 100.0 - SOC_REPORT_STEP)
                        .max(soc);
                }
                on_pad = true;
                snap.at_station.push((v.sysid, w.station));
            }
            let last_seq = m.items.last().map_or(0, |it| it.seq);
            // A UAV in the air past its last waypoint still flies its RTL
            // (climb, return, landing: route points of the model); on the
            // ground after it, nothing is left.
            let airborne = s.is_armed() && s.landed_state == shared_types::ipc::LandedState::IN_AIR;
            let has_route = m.items.iter().any(|it| {
                it.seq >= current
                    && (is_route_point(it)
                        || airborne && it.command == shared_types::MavCmd::NAV_RETURN_TO_LAUNCH)
            });
            if !has_route || current > last_seq {
                continue; // nothing left to fly
            }
            let p0 = enu.to_local(pos[0], pos[1], pos[2]);
            let home = self.planned_home(s, &enu, p0);
            let vr = VehicleRules::of(v, s);
            let rules = RouteRules {
                own: vr.speeds,
                home,
                rtl_return_alt_m: vr.rtl_return_alt_m,
            };
            let mut route = mission_route(&m.items, current, p0, &rules, place);
            // Planned with the worse of learned and configured.
            let (drain, speed) = self
                .learned(d, v.sysid)
                .map_or((1.0, 1.0), |l| (l.planned_drain(), l.planned_speed()));
            for sp in &mut route.speeds {
                sp.horizontal_mps *= speed;
            }
            uavs.push(Uav {
                id: v.sysid,
                speed_mps: vr.speeds.horizontal_mps * speed,
                vertical: vr.speeds.vertical,
                max_flight_time_s: v.max_flight_time_s / drain,
                soc,
                route,
                home,
                rtl_return_alt_m: vr.rtl_return_alt_m,
                mission: Some(m.items.clone()),
                // Placed on the pad by its swap, its next leg is a take-off.
                grounded: !airborne || on_pad,
            });
            snap.vehicles.push((v.sysid, m.mission_version, soc));
            snap.learned.push((v.sysid, drain, speed));
            snap.state_version = snap.state_version.max(s.state_version);
        }
        if uavs.is_empty() {
            return Err(WorldError::NothingToPlan);
        }
        let stations = d
            .stations
            .iter()
            .map(|st| {
                let live = self.live_station(d, st, &enu, &uavs);
                if let Some(s) = self.stations.get(&st.sysid) {
                    snap.state_version = snap.state_version.max(s.state_version);
                }
                snap.stations.push((st.sysid, live.charged));
                let x = &live.station;
                snap.pads
                    .push((x.id, x.held_by, x.free_at_s == f64::INFINITY));
                live.station
            })
            .collect();
        let scn = Scenario {
            name: d.name.clone(),
            origin: Some(d.origin),
            min_soc: live_reserve(d),
            safety_margin_s: live_margin(&uavs, d.planner.safety_margin_s),
            max_leg_to_station_s: d.planner.max_leg_to_station_s,
            uavs,
            stations,
        };
        Ok((scn, snap))
    }

    /// Whether the world differs materially from the plan made from `last`.
    pub fn replan_reason(&self, d: &Deployment, last: Option<&Snapshot>) -> Option<ReplanReason> {
        let Some(last) = last else {
            return Some(ReplanReason::First);
        };
        let Ok((_, now)) = self.scenario(d) else {
            return (!last.vehicles.is_empty()).then_some(ReplanReason::Fleet);
        };
        if now.vehicles.len() != last.vehicles.len()
            || now
                .vehicles
                .iter()
                .zip(&last.vehicles)
                .any(|(a, b)| a.0 != b.0)
            || now.stations.len() != last.stations.len()
        {
            return Some(ReplanReason::Fleet);
        }
        for (a, b) in now.learned.iter().zip(&last.learned) {
            let moved = |x: f64, y: f64| (x - y).abs() >= LEARNED_REPLAN_DELTA * y;
            if moved(a.1, b.1) || moved(a.2, b.2) {
                tracing::info!(
                    sysid = a.0,
                    drain_factor = a.1,
                    speed_factor = a.2,
                    planned_drain = b.1,
                    planned_speed = b.2,
                    "learned: the vehicle drains or progresses unlike the last plan"
                );
                return Some(ReplanReason::Learned(a.0));
            }
        }
        for (a, b) in now.vehicles.iter().zip(&last.vehicles) {
            if a.1 != b.1 {
                return Some(ReplanReason::Mission(a.0));
            }
            let seq = self.vehicles.get(&a.0).map_or(0, |s| s.mission_seq);
            if let Some(low) = last.predicted_low(a.0, seq)
                && a.2 < low - d.planner.replan_soc_delta
            {
                return Some(ReplanReason::Soc(a.0));
            }
        }
        if now.at_station != last.at_station {
            let moved = now
                .at_station
                .iter()
                .chain(&last.at_station)
                .find(|x| !now.at_station.contains(x) || !last.at_station.contains(x))
                .map_or(0, |x| x.0);
            return Some(ReplanReason::Swap(moved));
        }
        for (a, b) in now.stations.iter().zip(&last.stations) {
            if a.1 != b.1 {
                return Some(ReplanReason::Batteries(a.0));
            }
        }
        for (a, b) in now.pads.iter().zip(&last.pads) {
            if a != b {
                return Some(ReplanReason::Pad(a.0));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{MissionSource, build};
    use crate::survey::{BUILTIN_SURVEY_TOML, SurveyParams, survey};

    /// The built-in survey as the bridge would publish it at take-off.
    pub(super) fn survey_world() -> (Deployment, WorldModel, Scenario) {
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
            s.soc = 1.0;
            s.mission_seq = 0;
            s.mission_version = 1;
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
            s.state_version = 3;
            w.update_station(&s);
        }
        (d, w, offline)
    }

    #[test]
    fn live_state_plans_like_the_scenario_file() {
        let (d, w, offline) = survey_world();
        let (live, snap) = w.scenario(&d).unwrap();
        assert_eq!(snap.state_version, 13, "the newest sample used");
        assert_eq!(live.uavs.len(), offline.uavs.len());
        for (a, b) in live.uavs.iter().zip(&offline.uavs) {
            assert_eq!(a.route.points.len(), b.route.points.len());
            for (p, q) in a.route.points.iter().zip(&b.route.points) {
                assert!((p - q).norm() < 1e-6, "{p:?} vs {q:?}");
            }
            assert_eq!(a.route.seqs, b.route.seqs);
            assert_eq!(a.route.holds, b.route.holds);
            assert_eq!(a.route.speeds, b.route.speeds);
            // The reported 100 % is planned as 99 % (SOC_REPORT_STEP).
            assert!((a.soc - (b.soc - SOC_REPORT_STEP)).abs() < 1e-12);
            assert_eq!(a.max_flight_time_s, b.max_flight_time_s);
            assert_eq!(
                (a.vertical, a.rtl_return_alt_m),
                (b.vertical, b.rtl_return_alt_m)
            );
            // Standing at home, the live UAV's first leg is PX4's take-off
            // (up, then level); the scenario file's is one straight leg.
            assert!(a.grounded && !b.grounded);
            let rest = |u: &Uav| u.original_time() - u.leg_time(1);
            assert!((rest(a) - rest(b)).abs() < 1e-6);
            assert!(a.leg_time(1) >= b.leg_time(1) - 1e-9);
        }
        for (a, b) in live.stations.iter().zip(&offline.stations) {
            assert!((a.position - b.position).norm() < 1e-6);
            assert_eq!(a.batteries, b.batteries);
        }
    }

    #[test]
    fn vehicles_without_fix_soc_or_mission_are_left_out() {
        let (d, mut w, _) = survey_world();
        let mut s = w.vehicles[&1];
        s.soc = f32::NAN;
        w.update_vehicle(&s);
        let mut s = w.vehicles[&2];
        s.lat_deg = f64::NAN;
        w.update_vehicle(&s);
        w.missions.remove(&3);
        let (live, _) = w.scenario(&d).unwrap();
        let ids: Vec<u8> = live.uavs.iter().map(|u| u.id).collect();
        assert_eq!(ids, vec![4]);
        w.vehicles.clear();
        assert!(matches!(w.scenario(&d), Err(WorldError::NothingToPlan)));
    }

    #[test]
    fn mission_progress_shortens_the_route() {
        let (d, mut w, offline) = survey_world();
        let mut s = w.vehicles[&1];
        s.mission_seq = 10;
        w.update_vehicle(&s);
        let (live, _) = w.scenario(&d).unwrap();
        let seqs: Vec<Option<u16>> = live.uavs[0].route.seqs.clone();
        assert_eq!(seqs[0], None);
        assert!(seqs[1..].iter().all(|q| q.unwrap() >= 10));
        assert!(live.uavs[0].route.points.len() < offline.uavs[0].route.points.len());
    }

    #[test]
    fn replans_on_material_changes_only() {
        let (d, mut w, _) = survey_world();
        assert_eq!(w.replan_reason(&d, None), Some(ReplanReason::First));
        let (scn, mut snap) = w.scenario(&d).unwrap();
        // The predictions of the plan without swaps: up to seq 5 the same.
        snap.set_predictions(&scn, &vec![Vec::new(); scn.uavs.len()]);
        assert_eq!(w.replan_reason(&d, Some(&snap)), None);
        // Flying on as planned: progress and the SoC the plan predicted.
        let predicted = snap.predicted_low(1, 5).unwrap();
        assert!(predicted < 0.95 && predicted > 0.5, "{predicted}");
        let mut s = w.vehicles[&1];
        s.mission_seq = 5;
        // (Half a report step below the prediction: a whole step would sit
        // on the threshold, where f32 rounding decides.)
        s.soc = (predicted - 0.005) as f32;
        w.update_vehicle(&s);
        assert_eq!(w.replan_reason(&d, Some(&snap)), None);
        // Below the plan's prediction by more than replan_soc_delta.
        s.soc = (predicted - d.planner.replan_soc_delta - 0.01) as f32;
        w.update_vehicle(&s);
        assert_eq!(w.replan_reason(&d, Some(&snap)), Some(ReplanReason::Soc(1)));
        s.soc = predicted as f32;
        w.update_vehicle(&s);
        // A station lost a battery.
        let mut st = w.stations[&201];
        st.charged -= 1;
        w.update_station(&st);
        assert_eq!(
            w.replan_reason(&d, Some(&snap)),
            Some(ReplanReason::Batteries(201))
        );
        st.charged += 1;
        w.update_station(&st);
        // A new mission.
        let mut m = w.missions[&2].clone();
        m.mission_version = 2;
        w.update_mission(m);
        assert_eq!(
            w.replan_reason(&d, Some(&snap)),
            Some(ReplanReason::Mission(2))
        );
    }

    #[test]
    fn a_vehicle_mid_swap_is_planned_from_the_pad_with_a_fresh_pack() {
        let (d, mut w, _) = survey_world();
        let station = d.stations[0].sysid;
        let mut st = w.stations[&station];
        st.slots = 3;
        st.slot_charge_pct[..3].copy_from_slice(&[97, 40, 99]);
        let charged = st.charged;
        w.update_station(&st);
        let (_, snap) = w.scenario(&d).unwrap();
        // UAV 1 left its mission after seq 12 and is on its way, low.
        let mut s = w.vehicles[&1];
        s.mission_seq = 13;
        s.soc = 0.3;
        s.lat_deg += 0.001;
        w.update_vehicle(&s);
        let mut sw = SwapStatus::new(1, station, 7, Some(12));
        sw.phase = SwapPhase::ToStation as u8;
        w.update_swap(&sw);
        assert_eq!(
            w.replan_reason(&d, Some(&snap)),
            Some(ReplanReason::Swap(1))
        );
        let (live, snap2) = w.scenario(&d).unwrap();
        let u = live.uavs.iter().find(|u| u.id == 1).unwrap();
        assert!(
            (u.soc - (0.99 - SOC_REPORT_STEP)).abs() < 1e-12,
            "the station's best pack, one report step low: {}",
            u.soc
        );
        assert!(u.grounded, "its next leg is a take-off from the pad");
        let pad = live.stations.iter().find(|x| x.id == station).unwrap();
        assert!(
            (u.route.points[0] - pad.position).norm() < 1e-6,
            "starts on the pad"
        );
        assert_eq!(u.route.seqs[1], Some(12), "resumes at Pk");
        assert_eq!(pad.batteries, u32::from(charged) - 1, "its pack is taken");
        // Swapped, on the pad, disarmed: PX4 reset its current item to 0,
        // but it resumes at Pk, now with its real (fresh) SoC.
        s.mission_seq = 0;
        s.soc = 0.98;
        w.update_vehicle(&s);
        sw.phase = SwapPhase::Starting as u8;
        sw.stamp_us = 100_000_000;
        w.update_swap(&sw);
        // The station's report 2 s later counts the pack as gone.
        st.charged -= 1;
        st.slot_charge_pct[2] = 30;
        st.stamp_us = sw.stamp_us + REPORT_LAG_US;
        w.update_station(&st);
        assert_eq!(w.replan_reason(&d, Some(&snap2)), None, "as planned");
        let (live, _) = w.scenario(&d).unwrap();
        let u = live.uavs.iter().find(|u| u.id == 1).unwrap();
        assert!((u.soc - (0.98 - SOC_REPORT_STEP)).abs() < 1e-6);
        assert_eq!(u.route.seqs[1], Some(12));
        // Back on its mission: planned from where it is again.
        sw.phase = SwapPhase::BackToPk as u8;
        w.update_swap(&sw);
        s.mission_seq = 12;
        w.update_vehicle(&s);
        assert_eq!(
            w.replan_reason(&d, Some(&snap2)),
            Some(ReplanReason::Swap(1))
        );
        let (live, snap3) = w.scenario(&d).unwrap();
        let u = live.uavs.iter().find(|u| u.id == 1).unwrap();
        assert!((u.route.points[0] - pad.position).norm() > 50.0);
        assert!(snap3.at_station.is_empty());
    }

    /// UAV 1's mission with a RETURN_TO_LAUNCH at its end.
    fn with_rtl(w: &mut WorldModel) {
        let mut m = w.missions[&1].clone();
        let seq = m.items.last().unwrap().seq + 1;
        m.items.push(shared_types::MissionItem {
            seq,
            current: false,
            frame: 2,
            command: 20,
            params: [0.0; 7],
            autocontinue: true,
        });
        w.update_mission(m);
    }

    #[test]
    fn home_comes_from_home_position_when_reported() {
        let (d, mut w, _) = survey_world();
        with_rtl(&mut w);
        let enu = EnuFrame::new(d.origin);
        let start = w.vehicles[&1];
        let seen = enu.to_local(start.lat_deg, start.lon_deg, 0.0);
        let (live, _) = w.scenario(&d).unwrap();
        let u = &live.uavs[0];
        assert!((u.home - seen).norm() < 1e-6, "seen on the ground there");
        assert!((u.route.points.last().unwrap() - seen).norm() < 1e-6);
        // The vehicle reports another home (AMSL altitude of no matter).
        let mut s = start;
        s.home_lat_deg = start.lat_deg + 0.001;
        s.home_lon_deg = start.lon_deg;
        s.home_alt_amsl_m = 512.0;
        w.update_vehicle(&s);
        let reported = enu.to_local(s.home_lat_deg, s.home_lon_deg, 0.0);
        assert!((seen - reported).norm() > 100.0);
        let (live, _) = w.scenario(&d).unwrap();
        let u = &live.uavs[0];
        assert!((u.home - reported).norm() < 1e-6, "{:?}", u.home);
        assert!((u.route.points.last().unwrap() - reported).norm() < 1e-6);
        // An invalid or partial report is no home: the fallback again.
        for (lat, alt) in [(0.0, 512.0), (f64::NAN, 512.0), (s.home_lat_deg, f64::NAN)] {
            let mut bad = s;
            bad.home_lat_deg = lat;
            bad.home_lon_deg = if lat == 0.0 { 0.0 } else { s.home_lon_deg };
            bad.home_alt_amsl_m = alt;
            w.update_vehicle(&bad);
            let (live, _) = w.scenario(&d).unwrap();
            assert!((live.uavs[0].home - seen).norm() < 1e-6, "{lat} {alt}");
        }
    }

    #[test]
    fn vehicle_params_replace_the_deployments_values() {
        let (mut d, _, _) = survey_world();
        d.vehicles[0].climb_mps = Some(2.0);
        d.vehicles[0].descent_mps = Some(1.0);
        d.vehicles[0].rtl_return_alt_m = 45.0;
        let v = &d.vehicles[0];
        let mut s = VehicleState::unknown(v.sysid);
        // Nothing reported: the deployment's.
        let r = VehicleRules::of(v, &s);
        assert_eq!(r.speeds.horizontal_mps, v.speed_mps);
        assert_eq!(r.speeds.vertical, v.vertical());
        assert_eq!(r.rtl_return_alt_m, 45.0);
        // One of a pair: it, conservatively against nothing else.
        s.mpc_tko_speed = 1.5;
        s.mpc_z_v_auto_dn = 3.0;
        let r = VehicleRules::of(v, &s);
        let rates = r.speeds.vertical.unwrap();
        assert_eq!((rates.climb_mps, rates.descent_mps), (1.5, 3.0));
        // Both of each pair: the slower one of each.
        s.mpc_xy_cruise = 8.0;
        s.mpc_z_v_auto_up = 1.0;
        s.mpc_land_speed = 0.7;
        s.rtl_return_alt = 80.0;
        let r = VehicleRules::of(v, &s);
        let rates = r.speeds.vertical.unwrap();
        assert_eq!(r.speeds.horizontal_mps, 8.0);
        assert_eq!(rates.climb_mps, 1.0);
        assert!((rates.descent_mps - 0.7).abs() < 1e-6);
        assert_eq!(r.rtl_return_alt_m, 80.0);
        // Nonsense values are not used.
        let mut odd = s;
        odd.mpc_xy_cruise = 0.0;
        odd.rtl_return_alt = -5.0;
        let r = VehicleRules::of(v, &odd);
        assert_eq!(
            (r.speeds.horizontal_mps, r.rtl_return_alt_m),
            (v.speed_mps, 45.0)
        );
        // A deployment without rates and a vehicle with half of them: none.
        d.vehicles[1].climb_mps = None;
        d.vehicles[1].descent_mps = None;
        let flat = &d.vehicles[1];
        let mut half = VehicleState::unknown(flat.sysid);
        half.mpc_z_v_auto_up = 3.0;
        assert_eq!(VehicleRules::of(flat, &half).speeds.vertical, None);
    }

    #[test]
    fn the_scenario_flies_the_vehicles_params() {
        let (d, mut w, _) = survey_world();
        with_rtl(&mut w);
        let mut s = w.vehicles[&1];
        s.mpc_xy_cruise = 8.0;
        s.mpc_tko_speed = 1.5;
        s.mpc_z_v_auto_up = 3.0;
        s.mpc_z_v_auto_dn = 1.5;
        s.mpc_land_speed = 0.7;
        s.rtl_return_alt = 90.0;
        w.update_vehicle(&s);
        let (live, _) = w.scenario(&d).unwrap();
        let (u, other) = (&live.uavs[0], &live.uavs[1]);
        assert_eq!(u.speed_mps, 8.0);
        let rates = u.vertical.unwrap();
        assert_eq!(rates.climb_mps, 1.5);
        assert!((rates.descent_mps - 0.7).abs() < 1e-6);
        assert_eq!(u.rtl_return_alt_m, 90.0);
        assert!(u.route.speeds.iter().all(|x| x.horizontal_mps == 8.0));
        // RTL climbs to home + 90 m before flying home.
        let n = u.route.points.len();
        let over_home = u.route.points[n - 2];
        assert!(
            (over_home.z - (u.home.z + 90.0)).abs() < 1e-6,
            "{over_home:?}"
        );
        // The others fly the deployment's values still.
        assert_eq!(
            (other.speed_mps, other.vertical),
            (d.vehicles[1].speed_mps, d.vehicles[1].vertical())
        );
        assert!(other.vertical.is_some(), "the survey's PX4-like rates");
        assert_eq!(other.rtl_return_alt_m, 60.0);
    }

    #[test]
    fn soc_is_planned_one_report_step_low() {
        let (d, mut w, _) = survey_world();
        for (reported, planned) in [(0.41f32, 0.40), (0.005, 0.0), (1.0, 0.99)] {
            let mut s = w.vehicles[&1];
            s.soc = reported;
            w.update_vehicle(&s);
            let (live, snap) = w.scenario(&d).unwrap();
            assert!(
                (live.uavs[0].soc - planned).abs() < 1e-6,
                "{reported}: {}",
                live.uavs[0].soc
            );
            assert!((snap.vehicles[0].2 - planned).abs() < 1e-6);
        }
    }

    #[test]
    fn a_faster_drain_is_planned_and_replanned_for() {
        let (d, mut w, _) = survey_world();
        let (scn, mut snap) = w.scenario(&d).unwrap();
        snap.set_predictions(&scn, &vec![Vec::new(); scn.uavs.len()]);
        let configured = scn.uavs[0].max_flight_time_s;
        // UAV 1 in the air, draining 25 % faster, whole percent at 0.5 Hz.
        let mut s = w.vehicles[&1];
        s.armed = 1;
        s.landed_state = shared_types::ipc::LandedState::IN_AIR;
        for i in 0..150u64 {
            let t = i as f64 * 2.0;
            let soc = 1.0 - 1.25 * t / configured;
            s.soc = ((soc * 100.0).floor() / 100.0) as f32;
            s.stamp_us = i * 2_000_000;
            w.update_vehicle(&s);
        }
        let l = w.learned(&d, 1).unwrap();
        let f = l.drain_factor.unwrap();
        assert!((f - 1.25).abs() < 0.04, "{l:?}");
        let (live, _) = w.scenario(&d).unwrap();
        let u = &live.uavs[0];
        assert!((u.max_flight_time_s - configured / f).abs() < 1e-6);
        assert_eq!(
            live.uavs[1].max_flight_time_s, configured,
            "others as configured"
        );
        // Material for a new plan (the SoC is below the plan's prediction
        // too: keep it on the prediction to see the learned reason).
        let mut calm = snap.clone();
        calm.predicted.clear();
        assert_eq!(
            w.replan_reason(&d, Some(&calm)),
            Some(ReplanReason::Learned(1))
        );
        // Planned with it: no reason any more.
        let (_, snap2) = w.scenario(&d).unwrap();
        assert_eq!(w.replan_reason(&d, Some(&snap2)), None);
    }

    #[test]
    fn a_time_scale_makes_stamps_simulated_seconds() {
        let (d, w0, _) = survey_world();
        let configured = d.vehicles[0].max_flight_time_s;
        let mut w = WorldModel::with_time_scale(10.0);
        for (id, s) in &w0.vehicles {
            w.update_vehicle(s);
            w.update_mission(w0.missions[id].clone());
        }
        let mut s = w.vehicles[&1];
        s.armed = 1;
        s.landed_state = shared_types::ipc::LandedState::IN_AIR;
        // 1.25 times the configured drain in simulated time, stamped in
        // wall time ten times faster.
        for i in 0..150u64 {
            let t = i as f64 * 2.0;
            s.soc = (((1.0 - 1.25 * t / configured) * 100.0).floor() / 100.0) as f32;
            s.stamp_us = i * 200_000;
            w.update_vehicle(&s);
        }
        let f = w.learned(&d, 1).unwrap().drain_factor.unwrap();
        assert!((f - 1.25).abs() < 0.04, "{f}");
    }
}

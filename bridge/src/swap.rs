//! Executing one planned battery swap on one PX4 vehicle, sans IO.
//!
//! A [`SwapExecutor`] is created for one swap (UAV, station, mission seq of
//! Pk) and driven like the protocol machines (see [`crate::protocol`]): it
//! is fed every message from its vehicle with the vehicle's tracked state
//! ([`VehicleView`]) and the current time, acts on timeouts in
//! [`SwapExecutor::on_tick`], and puts what it sends in an [`Outbox`]. It
//! owns the [`CommandSender`] / [`MissionUpload`] it needs.
//!
//! ```text
//!  WaitPk --MISSION_ITEM_REACHED(Pk) / MISSION_CURRENT > Pk--> ToStation
//!  ToStation   DO_REPOSITION(pad, cruise AMSL), until within ARRIVE_RADIUS_M
//!  Landing     NAV_LAND, until landed ON_GROUND and disarmed
//!  Swapping    until SoC jumps by SOC_JUMP, disarmed on the pad, and the
//!              station's slots show a pack taken ([`evidence`])
//!  CheckMission  the next MISSION_CURRENT: count / opaque id as before?
//!     |-- count as before, other opaque id: download, compare frame-aware
//!     \-- lost or different --> Uploading (MissionUpload of our copy), then
//!         the MISSION_CURRENT that reports the uploaded mission
//!  Starting    MISSION_START(resume seq), until armed in AUTO.MISSION
//!              (a "no valid mission" denial is retried)
//!  BackToPk    DO_SET_HOME (unless `restore_home` is off); once the current
//!              seq was seen at or before the resume seq:
//!              MISSION_ITEM_REACHED(resume seq) / MISSION_CURRENT past it
//!  Restoring   DO_* state in effect at Pk replayed as commands (not for
//!              PX4, which replays it itself); camera commands unacknowledged
//!  Done
//!  any timeout or refused command --> Failed: the deployment's
//!  `bridge.on_failure` (RTL, land or hold) while airborne, nothing (stay
//!  on the ground, disarmed) once landed
//! ```
//!
//! **Resume and DO_* state.** The mission on board is never changed (a
//! re-upload writes back the very same items), so the plan's `mission_seq`
//! stays valid. MISSION_START(first = Pk) skips the DO_* items before Pk;
//! the state they set (camera trigger distance or interval, camera mode,
//! speed, gimbal...) is collected from the bridge's copy of the mission
//! ([`replay_items`]: the latest item of each kind before Pk) and sent as
//! commands once the vehicle reports reaching Pk again, i.e. exactly where
//! the leg Pk -> Pk+1 starts, so nothing is triggered on the transit back.

use droneport_model::deployment::{OnFailure, SwapTimeoutsConfig};
use droneport_model::geo::EnuFrame;
use mavlink::dialects::common::MavMessage;
use shared_types::MissionItem;
use shared_types::ipc::VehicleState;
pub use shared_types::ipc::{SafeAction, SwapPhase};
use tracing::{info, warn};

use crate::protocol::{
    Command, CommandOutcome, CommandSender, Millis, MissionDownload, MissionUpload, Outbox, Peer,
    command_from_u16, earliest,
};

/// Horizontal distance to the pad under which the UAV counts as over it
/// (the station swaps within 3 m; NAV_LAND drifts a little).
pub const ARRIVE_RADIUS_M: f64 = 1.0;
/// A SoC rise that means a fresh pack.
pub const SOC_JUMP: f32 = 0.15;
/// Wait before re-sending a refused MISSION_START (a flight controller
/// that just rebooted refuses to arm for a few seconds).
pub const START_RETRY_MS: Millis = 2000;
/// On the ground but still armed this long after landing: disarm (PX4
/// auto-disarms after COM_DISARM_LAND, 2 s by default, unless disabled).
pub const DISARM_AFTER_MS: Millis = 5000;
/// MAV_LANDED_STATE_ON_GROUND.
pub const LANDED_ON_GROUND: u8 = 1;
/// MAV_LANDED_STATE_IN_AIR.
pub const LANDED_IN_AIR: u8 = 2;
/// EXTENDED_SYS_STATE landed state: taking off (PX4's climb before it
/// flies on, from a pad or from the ground).
pub const LANDED_TAKEOFF: u8 = 3;
/// HEARTBEAT `autopilot` of PX4 (MAV_AUTOPILOT_PX4).
pub const AUTOPILOT_PX4: u8 = 12;
/// Camera commands PX4 never acknowledges (SET_CAMERA_MODE,
/// DO_SET_CAM_TRIGG_DIST / _INTERVAL, IMAGE and VIDEO start/stop): sent
/// once, never waited for, never a failure.
pub const FIRE_AND_FORGET: &[u16] = &[530, 206, 214, 2000, 2001, 2500, 2501];

/// Per-step time limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwapTimeouts {
    /// From leaving Pk to being over the pad.
    pub reposition_ms: Millis,
    /// From NAV_LAND to landed and disarmed.
    pub land_ms: Millis,
    /// Added to the station's swap time for the swap itself.
    pub swap_extra_ms: Millis,
    /// From the swap to armed in Mission mode (mission check, re-upload,
    /// MISSION_START).
    pub resume_ms: Millis,
    /// From MISSION_START to reaching Pk again.
    pub back_ms: Millis,
}

impl Default for SwapTimeouts {
    fn default() -> Self {
        SwapTimeouts::from(&SwapTimeoutsConfig::default())
    }
}

impl From<&SwapTimeoutsConfig> for SwapTimeouts {
    fn from(c: &SwapTimeoutsConfig) -> Self {
        let ms = |s: f64| (s * 1000.0).round().max(1.0) as Millis;
        SwapTimeouts {
            reposition_ms: ms(c.reposition_s),
            land_ms: ms(c.land_s),
            swap_extra_ms: ms(c.swap_extra_s),
            resume_ms: ms(c.resume_s),
            back_ms: ms(c.back_s),
        }
    }
}

impl SwapTimeouts {
    /// Every limit divided by `speedup` (a simulator running faster than
    /// wall time); at least 1 ms each.
    pub fn scaled(self, speedup: f64) -> Self {
        let s = |ms: Millis| ((ms as f64 / speedup.max(1e-3)).round() as Millis).max(1);
        SwapTimeouts {
            reposition_ms: s(self.reposition_ms),
            land_ms: s(self.land_ms),
            swap_extra_ms: s(self.swap_extra_ms),
            resume_ms: s(self.resume_ms),
            back_ms: s(self.back_ms),
        }
    }
}

/// What the executor reads of its vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleView {
    pub armed: bool,
    pub landed_state: u8,
    pub custom_mode: u32,
    pub mission_seq: u16,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_amsl_m: f64,
    pub soc: f32,
    /// Home altitude AMSL: HOME_POSITION, else GLOBAL_POSITION_INT's
    /// alt - relative_alt.
    pub home_amsl_m: Option<f64>,
    /// HOME_POSITION `[lat, lon, alt AMSL]`, when known and valid.
    pub home: Option<[f64; 3]>,
}

impl VehicleView {
    /// From the tracked state and HOME_POSITION (`[lat, lon, alt AMSL]`).
    pub fn new(s: &VehicleState, home: Option<[f64; 3]>) -> Self {
        let from_pos = s.alt_amsl_m - s.rel_alt_m;
        VehicleView {
            armed: s.armed != 0,
            landed_state: s.landed_state,
            custom_mode: s.custom_mode,
            mission_seq: s.mission_seq,
            lat_deg: s.lat_deg,
            lon_deg: s.lon_deg,
            alt_amsl_m: s.alt_amsl_m,
            soc: s.soc,
            home_amsl_m: home
                .map(|h| h[2])
                .filter(|a| a.is_finite())
                .or_else(|| from_pos.is_finite().then_some(from_pos)),
            home: home.filter(|h| droneport_model::geo::valid_position(h[0], h[1], h[2])),
        }
    }

    /// PX4 AUTO.MISSION (main mode 4, sub mode 4).
    pub fn in_mission_mode(&self) -> bool {
        droneport_mav::px4::AutoMode::from_custom_mode(self.custom_mode)
            == Some(droneport_mav::px4::AutoMode::Mission)
    }
}

/// One swap to execute.
#[derive(Debug, Clone, PartialEq)]
pub struct SwapOrder {
    pub plan_id: u64,
    pub uav: u8,
    pub station: u8,
    /// Pad `[lat, lon, alt]` (alt: metres above the deployment origin; not
    /// used for flying, the UAV descends with NAV_LAND).
    pub pad: [f64; 3],
    pub swap_time_s: f64,
    /// Seq of Pk; `None`: leave now (P0), resume at the current item.
    pub mission_seq: Option<u16>,
}

/// How a swap ended.
#[derive(Debug, Clone, PartialEq)]
pub enum SwapOutcome {
    Done,
    Failed {
        phase: SwapPhase,
        reason: String,
        action: SafeAction,
    },
}

/// Why a swap is not taken on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error(
        "plan based on state version {based_on}, older than the vehicle's mission change at {mission_changed_at}"
    )]
    StalePlan {
        based_on: u64,
        mission_changed_at: u64,
    },
    #[error("Pk (seq {pk}) already passed: vehicle flies to seq {current}")]
    Passed { pk: u16, current: u16 },
    #[error("seq {0} is not a positional item of the mission")]
    NotAWaypoint(u16),
    #[error("swap from P0 needs the vehicle airborne")]
    NotAirborne,
    #[error("home altitude unknown")]
    NoHome,
    #[error("SoC {soc:.3} would reach {predicted:.3} at the station, below min {min_soc:.3}")]
    Soc {
        soc: f32,
        predicted: f64,
        min_soc: f64,
    },
}

/// The vehicle's flight model for the SoC guard.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightModel {
    pub speed_mps: f64,
    /// Climb and descent rates, when the deployment gives them.
    pub vertical: Option<droneport_model::VerticalRates>,
    pub max_flight_time_s: f64,
    pub min_soc: f64,
    /// What the live plans keep at a station arrival
    /// (`droneport_model::live::live_reserve`): a swap whose Pk no longer
    /// leaves this much leaves early.
    pub reserve: f64,
}

/// Whether a plan may be executed: its state version must not be older than
/// the vehicle's last mission change.
pub fn check_fresh(based_on: u64, mission_changed_at: u64) -> Result<(), Refusal> {
    if based_on < mission_changed_at {
        Err(Refusal::StalePlan {
            based_on,
            mission_changed_at,
        })
    } else {
        Ok(())
    }
}

/// Cruise altitude AMSL at Pk: home AMSL + Pk's altitude above home.
pub fn cruise_alt_amsl(it: &MissionItem, home_amsl: f64) -> f64 {
    home_amsl + droneport_model::route::item_position(it, home_amsl)[2]
}

/// The SoC the vehicle will have on reaching the station when it flies its
/// route from where it is up to Pk (the route PX4 flies, holds, speed
/// changes and vertical rates included), then to the pad; `Err` when below
/// `model.min_soc`. The planning model's own rules
/// (`droneport_model::route::mission_route`, `Uav::time_to_station`), in a
/// local frame at the vehicle with altitudes above home.
pub fn check_soc(
    view: &VehicleView,
    mission: &[MissionItem],
    pk: Option<u16>,
    pad: [f64; 3],
    model: FlightModel,
) -> Result<f64, Refusal> {
    let predicted = predict_soc(view, mission, pk, pad, model)?;
    if predicted.is_finite() && predicted >= model.min_soc - 1e-9 {
        Ok(predicted)
    } else {
        Err(Refusal::Soc {
            soc: view.soc,
            predicted,
            min_soc: model.min_soc,
        })
    }
}

/// The SoC [`check_soc`] predicts on reaching the pad, whatever it is.
pub fn predict_soc(
    view: &VehicleView,
    mission: &[MissionItem],
    pk: Option<u16>,
    pad: [f64; 3],
    model: FlightModel,
) -> Result<f64, Refusal> {
    use droneport_model::route::{RTL_RETURN_ALT_M, RouteRules, item_position, mission_route};
    use droneport_model::{Speeds, Station, Uav};
    let home = view.home_amsl_m.ok_or(Refusal::NoHome)?;
    let frame = EnuFrame::new([view.lat_deg, view.lon_deg, home]);
    let p0 = frame.to_local(view.lat_deg, view.lon_deg, view.alt_amsl_m - home);
    let own = Speeds {
        horizontal_mps: model.speed_mps,
        vertical: model.vertical,
    };
    let rules = RouteRules {
        own,
        // RTL is never part of a leg to a station: Pk comes before it.
        home: p0,
        rtl_return_alt_m: RTL_RETURN_ALT_M,
    };
    let mut uav = Uav::on_points(
        1,
        model.speed_mps,
        model.max_flight_time_s,
        f64::from(view.soc),
        vec![p0],
    );
    uav.vertical = model.vertical;
    let upto: &[MissionItem] = match pk {
        Some(pk) => mission
            .get(..mission.iter().take_while(|it| it.seq <= pk).count())
            .unwrap_or(&[]),
        None => &[],
    };
    uav.route = mission_route(upto, view.mission_seq, p0, &rules, |it| {
        let [lat, lon, alt] = item_position(it, home);
        frame.to_local(lat, lon, alt)
    });
    let k = uav.route.last();
    let station = Station::free(0, frame.to_local(pad[0], pad[1], pad[2]), 1, 0.0);
    let flight: f64 =
        (1..=k).map(|j| uav.leg_time(j)).sum::<f64>() + uav.time_to_station(k, &station);
    Ok(uav.soc - uav.soc_use(flight))
}

/// The SoC at the mission's end when the UAV, standing on the pad with
/// its SoC of `view`, resumes at `resume_seq` and flies the rest (the
/// take-off first, then the route and its RTL to `home`, the mission's
/// home `[lat, lon, alt AMSL]`): the planning model's rules, as
/// [`predict_soc`]. `None` without a home.
pub fn predict_end_from_pad(
    view: &VehicleView,
    mission: &[MissionItem],
    resume_seq: u16,
    home: Option<[f64; 3]>,
    model: FlightModel,
) -> Option<f64> {
    use droneport_model::route::{RTL_RETURN_ALT_M, RouteRules, item_position, mission_route};
    use droneport_model::{Speeds, Uav};
    let home = home.or(view.home)?;
    let frame = EnuFrame::new([view.lat_deg, view.lon_deg, home[2]]);
    let p0 = frame.to_local(view.lat_deg, view.lon_deg, view.alt_amsl_m - home[2]);
    let own = Speeds {
        horizontal_mps: model.speed_mps,
        vertical: model.vertical,
    };
    let rules = RouteRules {
        own,
        home: frame.to_local(home[0], home[1], 0.0),
        rtl_return_alt_m: RTL_RETURN_ALT_M,
    };
    let mut uav = Uav::on_points(
        1,
        model.speed_mps,
        model.max_flight_time_s,
        f64::from(view.soc),
        vec![p0],
    );
    uav.vertical = model.vertical;
    uav.grounded = true;
    uav.route = mission_route(mission, resume_seq, p0, &rules, |it| {
        let [lat, lon, alt] = item_position(it, home[2]);
        frame.to_local(lat, lon, alt)
    });
    Some(uav.soc - uav.soc_use(uav.original_time()))
}

/// Where a swap that leaves from wherever the UAV is (no Pk) resumes: at
/// its current item, unless no waypoint is left before the mission's own
/// RTL or landing: then at the last waypoint before it. PX4 started on the
/// ground at an RTL (or at DO_* items before one) flies nothing: the UAV
/// would stay on the pad, holding it for good; re-flying one waypoint
/// takes it home (when that ends above min SoC; else it parks there,
/// [`SwapExecutor::parks`]).
///
/// ```
/// use bridge::swap::resume_point;
/// use shared_types::MissionItem;
/// let it = |seq, command, lat: f64| MissionItem { seq, current: false, frame: 3, command,
///     params: [0.0, 0.0, 0.0, 0.0, lat, 13.36, 30.0], autocontinue: true };
/// let m = vec![it(0, 22, 49.72), it(1, 16, 49.72), it(2, 206, f64::NAN), it(3, 20, f64::NAN)];
/// assert_eq!(resume_point(&m, 1), 1);
/// assert_eq!(resume_point(&m, 2), 1, "only a DO_* item and the RTL left");
/// assert_eq!(resume_point(&m, 3), 1);
/// ```
pub fn resume_point(mission: &[MissionItem], current: u16) -> u16 {
    use droneport_model::route::{ends_mission as ends, is_route_point};
    if route_point_ahead(mission, current) {
        return current;
    }
    mission
        .iter()
        .filter(|it| it.seq < current && is_route_point(it) && !ends(it))
        .map(|it| it.seq)
        .next_back()
        .unwrap_or(current)
}

/// Whether a waypoint is left to fly from `current` on, before the
/// mission's end (its RTL or landing): with none, the survey is flown and
/// a swap from here has nothing to resume (it parks on the pad instead,
/// [`SwapExecutor::parks`]).
///
/// ```
/// use bridge::swap::route_point_ahead;
/// use shared_types::MissionItem;
/// let it = |seq, command, lat: f64| MissionItem { seq, current: false, frame: 3, command,
///     params: [0.0, 0.0, 0.0, 0.0, lat, 13.36, 30.0], autocontinue: true };
/// let m = vec![it(0, 22, 49.72), it(1, 16, 49.72), it(2, 206, f64::NAN), it(3, 20, f64::NAN)];
/// assert!(route_point_ahead(&m, 1));
/// assert!(!route_point_ahead(&m, 2), "only a DO_* item and the RTL left");
/// ```
pub fn route_point_ahead(mission: &[MissionItem], current: u16) -> bool {
    use droneport_model::route::{ends_mission as ends, is_route_point};
    mission
        .iter()
        .filter(|it| it.seq >= current)
        .take_while(|it| !ends(it))
        .any(is_route_point)
}

/// Kinds of DO_* state a mission sets for the legs after it, as groups of
/// commands of which the latest wins.
pub const STATE_GROUPS: &[&[u16]] = &[
    &[178],        // DO_CHANGE_SPEED
    &[206],        // DO_SET_CAM_TRIGG_DIST
    &[214],        // DO_SET_CAM_TRIGG_INTERVAL
    &[2003],       // DO_TRIGGER_CONTROL
    &[530],        // SET_CAMERA_MODE
    &[531],        // SET_CAMERA_ZOOM
    &[532],        // SET_CAMERA_FOCUS
    &[205, 1000],  // DO_MOUNT_CONTROL, DO_GIMBAL_MANAGER_PITCHYAW
    &[2000, 2001], // IMAGE_START_CAPTURE / IMAGE_STOP_CAPTURE
    &[2500, 2501], // VIDEO_START_CAPTURE / VIDEO_STOP_CAPTURE
];

/// The DO_* items whose state is in effect on reaching seq `pk` and that a
/// start at `pk` skips: the latest item of each [`STATE_GROUPS`] kind with
/// seq below `pk`, in mission order.
pub fn replay_items(mission: &[MissionItem], pk: u16) -> Vec<MissionItem> {
    let mut latest: Vec<&MissionItem> = STATE_GROUPS
        .iter()
        .filter_map(|g| {
            mission
                .iter()
                .filter(|it| it.seq < pk && g.contains(&it.command))
                .max_by_key(|it| it.seq)
        })
        .collect();
    latest.sort_by_key(|it| it.seq);
    latest.into_iter().cloned().collect()
}

fn item_command(it: &MissionItem) -> Option<Command> {
    let cmd = command_from_u16(it.command)?;
    let p = it.params.map(|v| v as f32);
    Some(Command::long(cmd, p))
}

/// One swap on one vehicle. See the module doc.
#[derive(Debug)]
pub struct SwapExecutor {
    order: SwapOrder,
    vehicle: Peer,
    local: Peer,
    timeouts: SwapTimeouts,
    model: FlightModel,
    mission: Vec<MissionItem>,
    opaque_id: u32,
    phase: SwapPhase,
    deadline: Option<Millis>,
    resume_seq: u16,
    cruise_amsl: f64,
    /// Home before the swap: PX4 sets home where it arms (the pad), and the
    /// mission's RTL, as the plan budgets it, returns to this one.
    home: Option<[f64; 3]>,
    cmd: Option<CommandSender>,
    cmd_accepted: bool,
    upload: Option<MissionUpload>,
    soc_landed: f32,
    start_retry_at: Option<Millis>,
    on_ground_since: Option<Millis>,
    disarm_sent: bool,
    replay: Vec<MissionItem>,
    outcome: Option<SwapOutcome>,
    on_failure: OnFailure,
    entered: Vec<SwapPhase>,
    /// `bridge.restore_home`: DO_SET_HOME back to `home` in BackToPk.
    restore_home: bool,
    /// After a re-upload: the (count, opaque id) the next MISSION_CURRENT
    /// must report before MISSION_START (PX4 denies it for a moment).
    confirm: Option<(u16, Option<u32>)>,
    /// CheckMission: the mission on board, downloaded to compare with ours.
    check: Option<MissionDownload>,
    /// BackToPk: the current seq was seen at or before the resume seq
    /// since MISSION_START, so "past it" and a reached report are new (a
    /// PX4 that keeps its current item over a disarm still says Pk+1, and
    /// re-sends its last MISSION_ITEM_REACHED).
    back_seen: bool,
    /// Set by the bridge core before every feed: the station's pad is
    /// free for this UAV (or already its own) and a pack is there for it.
    /// Without it the executor holds at Pk ([`SwapPhase::WaitPad`]).
    pad_clear: bool,
    /// The reserve guard's swap: the SoC checks only warn (it is the least
    /// bad choice left, refusing it leaves the UAV to its failsafe).
    emergency: bool,
    /// See [`SwapExecutor::set_emergency_counted`].
    emergency_counted: f64,
    /// See [`SwapExecutor::set_land_floor`].
    land_floor: Option<f64>,
    /// WaitPad: the descent to the holding altitude
    /// ([`droneport_model::live::hold_z`]) sent, once at the holding point.
    held_low: bool,
    /// Why the swap waits where it is (published with its phase).
    note: Option<String>,
    /// Land and wait on the pad for a pack to charge: no time limit on
    /// [`SwapPhase::Swapping`], no pack needed to leave.
    wait_for_pack: bool,
    /// The epoch of the planner whose plan this is (0: unknown, guard).
    planner_epoch: u64,
    /// SoC on leaving the mission (NaN before): a restart tells a fresh
    /// pack by it when the landing was not recorded.
    soc_left: f32,
    /// Made by [`Self::resume`]: the phase's first action is still to be
    /// taken, on the first [`Self::on_tick`].
    resume_entry: bool,
    /// Left with no waypoint ahead (only its RTL or landing was left): a
    /// fresh pack that does not take it home above min SoC parks it on
    /// the pad ([`Self::parks`]) instead of re-flying the last waypoint
    /// (a swap after every swap, forever).
    survey_flown: bool,
    /// The station's side of the swap: a pack taken since the landing.
    evidence: SwapEvidence,
}

/// While holding for a busy pad: give up once the SoC predicted at the
/// pad falls below min_soc plus this: then the reserve guard chooses, from
/// where the UAV holds (its choice already counted the wait). Not at the
/// live reserve: a plan may count on a wait that ends near it, and giving
/// up there at once left a UAV with no pad in reach (fault test, bridge
/// killed in ToStation). One report step: given up, the UAV lands where it
/// holds (10 m over the pad's ground, `live::hold_z`), which costs about
/// what the approach does; at zero it landed at min SoC as the whole-percent
/// report rounds it, its true charge up to a step under.
pub const WAIT_PAD_MARGIN: f64 = droneport_model::live::SOC_REPORT_STEP;

pub use droneport_model::live::HOLD_STANDOFF_M;

/// The reserve guard's own swap holds for its pad whatever the SoC (the
/// guard chose the wait as the best there is, and judging it again would
/// only choose it again) until the SoC predicted at the pad falls below
/// min_soc (when the guard counted on at least that) or this much below
/// what the guard counted on: the holder has taken longer than counted,
/// and the UAV lands where it is before it is worse (the guard chose the
/// wait over going home: home is no nearer now).
pub const EMERGENCY_WAIT_SLIP: f64 = 0.05;

impl SwapExecutor {
    /// Takes on `order` for the vehicle in `view`, with the bridge's copy
    /// of its mission (`mission`, `opaque_id`); refuses when Pk is already
    /// passed or not a waypoint, or the SoC guard fails. Nothing is sent
    /// until Pk is reached (or at once for a P0 swap, on the first call).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        order: SwapOrder,
        local: Peer,
        view: &VehicleView,
        mission: Vec<MissionItem>,
        opaque_id: u32,
        model: FlightModel,
        timeouts: SwapTimeouts,
    ) -> Result<Self, Refusal> {
        Self::build(
            order, local, view, mission, opaque_id, model, timeouts, false,
        )
    }

    /// As [`Self::new`], for the reserve guard: a SoC check that fails
    /// only warns (going is the least bad choice left; refusing it leaves
    /// the UAV to its own failsafe). Pk and home are still required.
    #[allow(clippy::too_many_arguments)]
    pub fn new_emergency(
        order: SwapOrder,
        local: Peer,
        view: &VehicleView,
        mission: Vec<MissionItem>,
        opaque_id: u32,
        model: FlightModel,
        timeouts: SwapTimeouts,
    ) -> Result<Self, Refusal> {
        Self::build(
            order, local, view, mission, opaque_id, model, timeouts, true,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn build(
        order: SwapOrder,
        local: Peer,
        view: &VehicleView,
        mission: Vec<MissionItem>,
        opaque_id: u32,
        model: FlightModel,
        timeouts: SwapTimeouts,
        emergency: bool,
    ) -> Result<Self, Refusal> {
        let home = view.home_amsl_m.ok_or(Refusal::NoHome)?;
        let (resume_seq, cruise_amsl) = match order.mission_seq {
            Some(pk) => {
                let it = mission
                    .iter()
                    .find(|it| it.seq == pk && droneport_model::route::is_route_point(it))
                    .ok_or(Refusal::NotAWaypoint(pk))?;
                if view.mission_seq > pk {
                    return Err(Refusal::Passed {
                        pk,
                        current: view.mission_seq,
                    });
                }
                (pk, cruise_alt_amsl(it, home))
            }
            None => {
                // Climbing off the ground is airborne too: a relaunch
                // turns to its station on the way up.
                if !matches!(view.landed_state, LANDED_IN_AIR | LANDED_TAKEOFF) || !view.armed {
                    return Err(Refusal::NotAirborne);
                }
                (resume_point(&mission, view.mission_seq), view.alt_amsl_m)
            }
        };
        if let Err(r) = check_soc(view, &mission, order.mission_seq, order.pad, model) {
            if !emergency {
                return Err(r);
            }
            warn!(
                uav = order.uav,
                station = order.station,
                "reserve guard's swap taken on despite the SoC check: {r}"
            );
        }
        let replay = replay_items(&mission, resume_seq);
        let survey_flown =
            order.mission_seq.is_none() && !route_point_ahead(&mission, view.mission_seq);
        Ok(SwapExecutor {
            vehicle: Peer::autopilot(order.uav),
            order,
            local,
            timeouts,
            model,
            mission,
            opaque_id,
            phase: SwapPhase::WaitPk,
            deadline: None,
            resume_seq,
            cruise_amsl,
            home: view.home,
            cmd: None,
            cmd_accepted: false,
            upload: None,
            soc_landed: f32::NAN,
            start_retry_at: None,
            on_ground_since: None,
            disarm_sent: false,
            replay,
            outcome: None,
            on_failure: OnFailure::default(),
            entered: Vec::new(),
            restore_home: true,
            confirm: None,
            check: None,
            back_seen: false,
            pad_clear: true,
            emergency,
            emergency_counted: f64::INFINITY,
            land_floor: None,
            held_low: false,
            note: None,
            wait_for_pack: false,
            planner_epoch: 0,
            soc_left: f32::NAN,
            resume_entry: false,
            survey_flown,
            evidence: SwapEvidence::new(true),
        })
    }

    /// Whether the pad is free for this UAV and a pack is there for it:
    /// the bridge core's reservations, set before every feed. Until it is,
    /// a swap at Pk holds there ([`SwapPhase::WaitPad`]).
    pub fn set_pad_clear(&mut self, clear: bool) {
        self.pad_clear = clear;
    }

    /// The station's slot charges as the bridge believes them (`None`: not
    /// heard), set by the bridge core before every feed, and whether a
    /// swap needs them to show a pack taken
    /// (`bridge.plausibility.swap_needs_station`; see [`evidence`]).
    pub fn set_station_slots(
        &mut self,
        slots: Option<[u8; shared_types::ipc::StationState::MAX_SLOTS]>,
        required: bool,
    ) {
        self.evidence.set_required(required);
        let watching = matches!(self.phase, SwapPhase::Landing | SwapPhase::Swapping);
        self.evidence.observe(slots, watching);
    }

    /// Whether the station's own reports showed the pack taken (the core
    /// then books no handover for it: the station's count is down already).
    pub fn station_showed_pack_taken(&self) -> bool {
        self.evidence.pack_taken()
    }

    /// No charged pack anywhere reachable: land on the free pad and wait
    /// there (disarmed, using nothing) until the station has charged one.
    pub fn set_wait_for_pack(&mut self) {
        self.wait_for_pack = true;
    }

    /// Whether the swap waits on the pad for a pack to charge.
    pub fn waits_for_pack(&self) -> bool {
        self.wait_for_pack
    }

    /// Why this UAV, on the pad with its fresh pack, stays there: its
    /// survey was flown when it left (only the return was left) and the
    /// return from here ends below min SoC. `None`: it resumes.
    pub fn parks(&self, view: &VehicleView) -> Option<String> {
        if !self.survey_flown {
            return None;
        }
        let end = predict_end_from_pad(view, &self.mission, self.resume_seq, self.home, self.model);
        info!(
            uav = self.order.uav,
            resume_seq = self.resume_seq,
            ?end,
            max_flight_time_s = self.model.max_flight_time_s,
            "survey flown when it left: the return from the pad as predicted"
        );
        // Judged as the reserve guard judges it in the air: one report step
        // low, against the live reserve (a return that only just makes min
        // SoC on paper is diverted again on the way, a swap after a swap).
        let step = droneport_model::live::SOC_REPORT_STEP;
        match end {
            Some(end) if end - step >= self.model.reserve.max(self.model.min_soc) => None,
            Some(end) => Some(format!(
                "survey flown, and its return from this pad on the fresh pack would end at \
                 {end:.2} SoC (min {:.2}, reserve {:.2}): parked on the pad for the operator",
                self.model.min_soc, self.model.reserve
            )),
            None => Some(
                "survey flown and its home is unknown: parked on the pad for the operator".into(),
            ),
        }
    }

    /// Ends the swap on the pad, disarmed: nothing is commanded; the pad
    /// stays held (a UAV on a pad with no swap is held there for good).
    fn park(&mut self, reason: String) {
        warn!(
            uav = self.order.uav,
            station = self.order.station,
            "{reason}"
        );
        self.outcome = Some(SwapOutcome::Failed {
            phase: SwapPhase::Swapping,
            reason,
            action: SafeAction::HoldOnGround,
        });
        self.set_phase(SwapPhase::Failed);
        self.deadline = None;
    }

    /// Whether this is the reserve guard's swap.
    pub fn is_emergency(&self) -> bool {
        self.emergency
    }

    /// `bridge.restore_home`: `false` leaves home where PX4 put it on
    /// arming (the pad) after the swap.
    pub fn with_restore_home(mut self, restore_home: bool) -> Self {
        self.restore_home = restore_home;
        self
    }

    /// The vehicle's HEARTBEAT `autopilot`, when known. PX4 ([`AUTOPILOT_PX4`])
    /// replays the cached camera, gimbal, trigger and speed items itself
    /// when a mission resumes mid-way, so the bridge's replay is dropped;
    /// any other autopilot keeps it.
    pub fn with_autopilot(mut self, autopilot: Option<u8>) -> Self {
        if self.replay.is_empty() {
            return self;
        }
        if autopilot == Some(AUTOPILOT_PX4) {
            info!(
                uav = self.order.uav,
                items = self.replay.len(),
                "PX4 replays the DO_* state before the resume item itself: no DO_* replay"
            );
            self.replay.clear();
        } else {
            info!(
                uav = self.order.uav,
                ?autopilot,
                items = self.replay.len(),
                "not PX4: the DO_* state before Pk is replayed at Pk"
            );
        }
        self
    }

    /// What to do in the air when a step fails (default: RTL).
    pub fn with_on_failure(mut self, on_failure: OnFailure) -> Self {
        self.on_failure = on_failure;
        self
    }

    pub fn order(&self) -> &SwapOrder {
        &self.order
    }

    /// Whether it holds its station's pad: the rule of
    /// `shared_types::ipc::SwapStatus::holds_pad`, a swap leaving at once
    /// from being taken on.
    pub fn holds_pad(&self) -> bool {
        self.phase.holds_pad_of(self.order.mission_seq.is_some())
    }

    pub fn phase(&self) -> SwapPhase {
        self.phase
    }

    /// The mission item the vehicle resumes at.
    pub fn resume_seq(&self) -> u16 {
        self.resume_seq
    }

    /// The cruise altitude AMSL of the detour.
    pub fn cruise_amsl(&self) -> f64 {
        self.cruise_amsl
    }

    /// The DO_* items replayed on reaching Pk again.
    pub fn replay(&self) -> &[MissionItem] {
        &self.replay
    }

    /// The outcome, once final.
    pub fn outcome(&self) -> Option<&SwapOutcome> {
        self.outcome.as_ref()
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        let machines = earliest(
            earliest(
                self.cmd.as_ref().and_then(|c| c.deadline()),
                self.upload.as_ref().and_then(|u| u.deadline()),
            ),
            self.check.as_ref().and_then(|d| d.deadline()),
        );
        earliest(earliest(machines, self.deadline), self.start_retry_at)
    }

    /// Feeds one message from anyone (others' are ignored) with the
    /// vehicle's state after it. Returns the outcome once, when final.
    pub fn on_message(
        &mut self,
        now: Millis,
        from: Peer,
        msg: &MavMessage,
        view: &VehicleView,
        out: &mut Outbox,
    ) -> Option<SwapOutcome> {
        if from.system_id != self.vehicle.system_id {
            return None;
        }
        let was_final = self.phase.is_final();
        if let Some(c) = &mut self.cmd
            && let Some(o) = c.on_message(now, from, msg, out)
        {
            let id = c.command().id();
            self.cmd = None;
            self.on_command(now, id, o, view, out);
        }
        if let Some(u) = &mut self.upload
            && let Some(r) = u.on_message(now, from, msg, out)
        {
            self.upload = None;
            match r {
                Ok(up) => {
                    info!(
                        uav = self.order.uav,
                        opaque_id = ?up.opaque_id,
                        "mission re-uploaded: MISSION_START once MISSION_CURRENT reports it"
                    );
                    self.confirm = Some((self.count(), up.opaque_id));
                }
                Err(e) => self.fail(now, format!("re-upload failed: {e}"), view, out),
            }
        }
        if let Some(d) = &mut self.check
            && let Some(r) = d.on_message(now, from, msg, out)
        {
            self.check = None;
            self.on_checked(now, r.ok(), view, out);
        }
        match msg {
            MavMessage::MISSION_ITEM_REACHED(d) => self.on_reached(now, d.seq, view, out),
            MavMessage::MISSION_CURRENT(d) => self.on_current(now, d, view, out),
            _ => {}
        }
        self.on_view(now, view, out);
        self.report(was_final)
    }

    /// Acts on timeouts and state changes; call it regularly (and at
    /// [`Self::deadline`]). Returns the outcome once, when final.
    pub fn on_tick(
        &mut self,
        now: Millis,
        view: &VehicleView,
        out: &mut Outbox,
    ) -> Option<SwapOutcome> {
        let was_final = self.phase.is_final();
        if std::mem::take(&mut self.resume_entry) {
            self.on_resumed(now, view, out);
        }
        if let Some(c) = &mut self.cmd
            && let Some(o) = c.on_tick(now, out)
        {
            let id = c.command().id();
            self.cmd = None;
            self.on_command(now, id, o, view, out);
        }
        if let Some(u) = &mut self.upload
            && let Some(Err(e)) = u.on_tick(now, out)
        {
            self.upload = None;
            self.fail(now, format!("re-upload failed: {e}"), view, out);
        }
        if let Some(d) = &mut self.check
            && let Some(Err(e)) = d.on_tick(now, out)
        {
            self.check = None;
            warn!(uav = self.order.uav, "mission check download failed: {e}");
            self.on_checked(now, None, view, out);
        }
        if self.phase == SwapPhase::Starting
            && self.cmd.is_none()
            && self.start_retry_at.is_some_and(|t| now >= t)
        {
            self.start_mission(now, out);
        }
        self.on_view(now, view, out);
        if !self.phase.is_final() && self.deadline.is_some_and(|d| now >= d) {
            if self.phase == SwapPhase::Swapping
                && view.landed_state == LANDED_ON_GROUND
                && !view.armed
            {
                // Disarmed on the pad the UAV uses nothing and is safe: a
                // slow station is waited for (the pad stays held), never
                // abandoned with the pack half exchanged.
                let note = "swap overdue: waiting on the pad, disarmed, for the station \
                            (a charged pack, the exchange)";
                warn!(uav = self.order.uav, station = self.order.station, "{note}");
                self.wait_on_pad(note);
                self.deadline = None;
            } else if matches!(
                self.phase,
                SwapPhase::CheckMission | SwapPhase::Uploading | SwapPhase::Starting
            ) && view.landed_state == LANDED_ON_GROUND
            {
                // Fresh pack, on the pad: the safest place there is. A
                // slow or lost answer is retried from the mission check,
                // the pad kept; failing here sent an RTL that took off and
                // landed back on the pad (home moves there at arming)
                // while the pad counted as free.
                let note = format!(
                    "resume overdue in {:?}: retrying from the mission check, on the pad",
                    self.phase
                );
                warn!(uav = self.order.uav, station = self.order.station, "{note}");
                self.upload = None;
                self.check = None;
                self.confirm = None;
                self.cmd = None;
                self.start_retry_at = None;
                self.enter(SwapPhase::CheckMission, now, Some(self.timeouts.resume_ms));
                self.note = Some(note);
            } else {
                self.fail(now, format!("timed out in {:?}", self.phase), view, out);
            }
        }
        self.report(was_final)
    }

    fn report(&self, was_final: bool) -> Option<SwapOutcome> {
        if !was_final && self.phase.is_final() {
            self.outcome.clone()
        } else {
            None
        }
    }

    fn enter(&mut self, phase: SwapPhase, now: Millis, limit: Option<Millis>) {
        info!(uav = self.order.uav, station = self.order.station, from = ?self.phase, to = ?phase, "swap phase");
        self.set_phase(phase);
        self.deadline = limit.map(|l| now.saturating_add(l));
    }

    fn set_phase(&mut self, phase: SwapPhase) {
        if phase != self.phase {
            self.note = None;
        }
        self.phase = phase;
        self.entered.push(phase);
    }

    /// The phases entered since the last call, in order: every step is
    /// published, even two taken on one message.
    pub fn take_entered(&mut self) -> Vec<SwapPhase> {
        std::mem::take(&mut self.entered)
    }

    fn send(&mut self, now: Millis, c: Command, out: &mut Outbox) {
        self.cmd_accepted = false;
        self.cmd = Some(CommandSender::new(self.vehicle, c, now, out).with_local(self.local));
    }

    fn on_reached(&mut self, now: Millis, seq: u16, view: &VehicleView, out: &mut Outbox) {
        match self.phase {
            SwapPhase::WaitPk if Some(seq) == self.order.mission_seq => self.leave(now, view, out),
            SwapPhase::BackToPk
                if seq == self.resume_seq
                    && (self.back_seen || view.mission_seq <= self.resume_seq) =>
            {
                self.restore(now, out)
            }
            _ => {}
        }
    }

    fn count(&self) -> u16 {
        u16::try_from(self.mission.len()).unwrap_or(u16::MAX)
    }

    /// MISSION_CURRENT: the mission check after the swap, the confirmation
    /// of a re-upload, and "Pk reached" when the seq jumps past Pk (PX4
    /// never reports a waypoint followed by a DO_* item as reached: 8 -> 10).
    fn on_current(
        &mut self,
        now: Millis,
        d: &mavlink::dialects::common::MISSION_CURRENT_DATA,
        view: &VehicleView,
        out: &mut Outbox,
    ) {
        let flying_mission = view.armed && view.in_mission_mode();
        match self.phase {
            SwapPhase::WaitPk
                if flying_mission && self.order.mission_seq.is_some_and(|k| d.seq > k) =>
            {
                self.leave(now, view, out)
            }
            SwapPhase::BackToPk => {
                if d.seq <= self.resume_seq {
                    self.back_seen = true;
                } else if flying_mission && self.back_seen {
                    self.restore(now, out);
                }
            }
            SwapPhase::CheckMission if self.check.is_none() => {
                let count = self.count();
                if d.total != count {
                    warn!(
                        uav = self.order.uav,
                        total = d.total,
                        ours = count,
                        "mission lost or changed on board (power cycle?): re-uploading"
                    );
                    self.upload_mission(now, view, out);
                } else if self.opaque_id != 0 && d.mission_id != 0 && d.mission_id != self.opaque_id
                {
                    // PX4's opaque id is a checksum of the raw fields: an
                    // equal mission stored again can get another one.
                    info!(
                        uav = self.order.uav,
                        opaque_id = d.mission_id,
                        ours = self.opaque_id,
                        "mission id changed on board: downloading it to compare"
                    );
                    self.check =
                        Some(MissionDownload::new(self.vehicle, now, out).with_local(self.local));
                } else {
                    self.start_mission(now, out);
                }
            }
            SwapPhase::Uploading => {
                let Some((count, id)) = self.confirm else {
                    return;
                };
                // total 0: the vehicle does not report its mission
                // (MAVLink's "not supported"), nothing to wait for.
                let ours =
                    d.total == count && id.is_none_or(|i| d.mission_id == 0 || d.mission_id == i);
                if ours || d.total == 0 {
                    if let Some(i) = id {
                        self.opaque_id = i;
                    }
                    self.confirm = None;
                    self.start_mission(now, out);
                } else {
                    tracing::debug!(
                        uav = self.order.uav,
                        total = d.total,
                        opaque_id = d.mission_id,
                        "MISSION_CURRENT not yet of the uploaded mission"
                    );
                }
            }
            _ => {}
        }
    }

    /// The mission check's download ended: the same mission (frame-aware:
    /// PX4 returns frame 3 items in frame 6) -> start; else, or when it
    /// could not be read, upload ours.
    fn on_checked(
        &mut self,
        now: Millis,
        got: Option<crate::protocol::DownloadedMission>,
        view: &VehicleView,
        out: &mut Outbox,
    ) {
        if self.phase != SwapPhase::CheckMission {
            return;
        }
        match got {
            Some(m) if droneport_mav::convert::same_mission_on_board(&m.items, &self.mission) => {
                info!(
                    uav = self.order.uav,
                    opaque_id = ?m.opaque_id,
                    "mission on board is ours under a new id"
                );
                if let Some(i) = m.opaque_id {
                    self.opaque_id = i;
                }
                self.start_mission(now, out);
            }
            _ => {
                warn!(
                    uav = self.order.uav,
                    "mission on board differs from ours (or unreadable): re-uploading"
                );
                self.upload_mission(now, view, out);
            }
        }
    }

    fn on_view(&mut self, now: Millis, view: &VehicleView, out: &mut Outbox) {
        if self.phase == SwapPhase::WaitPad && !self.held_low && self.cmd.is_none() {
            self.hold_low(now, view, out);
        }
        match self.phase {
            SwapPhase::WaitPad if self.pad_clear => self.leave(now, view, out),
            // Any wait with a landing floor (the bridge sets one on every
            // wait by a held pad when it may relaunch): down where it holds
            // while the hop onto the pad is still in the pack, rather than
            // hovering on until only a field or home is left.
            SwapPhase::WaitPad
                if self
                    .land_floor
                    .is_some_and(|f| f64::from(view.soc) <= f || !view.soc.is_finite()) =>
            {
                // What it does first: swap_status carries 64 bytes of it.
                let reason = format!(
                    "landing by the held pad {} to hop on once free: the charge \
                     is down to what landing here and the hop onto the pad need ({:.2})",
                    self.order.station, view.soc
                );
                self.on_failure = OnFailure::Land;
                self.fail(now, reason, view, out);
            }
            // The guard's hold: it waits for the floor, whatever the count.
            SwapPhase::WaitPad if self.emergency && self.land_floor.is_some() => {}
            SwapPhase::WaitPad if self.emergency => {
                let left = predict_soc(view, &[], None, self.order.pad, self.model);
                // Counted on min SoC or more: not below it. Counted on less
                // (the least bad there was): not much below that.
                let floor = if self.emergency_counted >= self.model.min_soc {
                    // The landing where it holds costs about the approach:
                    // a report step to spare, as a plan's wait.
                    self.model.min_soc + WAIT_PAD_MARGIN
                } else {
                    self.emergency_counted - EMERGENCY_WAIT_SLIP
                };
                if left.as_ref().map_or(true, |p| *p < floor) {
                    let reason = format!(
                        "the reserve guard's wait for the pad of station {} took longer than \
                         counted ({left:.3?} SoC predicted at it)",
                        self.order.station
                    );
                    // The guard chose this wait as the best there was:
                    // home is no better now. Down where it is, above the
                    // battery's floor, rather than drained in the air.
                    self.on_failure = OnFailure::Land;
                    self.fail(now, reason, view, out);
                }
            }
            SwapPhase::WaitPad => {
                let left = check_soc(view, &[], None, self.order.pad, self.model);
                let reserve = self.model.min_soc;
                let low = left
                    .as_ref()
                    .map_or(true, |p| *p < reserve + WAIT_PAD_MARGIN);
                if low {
                    let reason = match left {
                        Ok(p) => format!(
                            "pad of station {} still not free; {:.3} SoC predicted at it, the \
                             reserve is {:.3}",
                            self.order.station, p, reserve
                        ),
                        Err(r) => {
                            format!("pad of station {} still not free; {r}", self.order.station)
                        }
                    };
                    self.give_up_waiting(reason);
                }
            }
            SwapPhase::WaitPk => {
                let passed = match self.order.mission_seq {
                    Some(pk) => view.armed && view.in_mission_mode() && view.mission_seq > pk,
                    None => true,
                };
                // Early when Pk is too late, even to a held pad: flown on
                // to Pk, the UAV reached it with the pad out of reach (a
                // pad about to free, the UAV landed in a field); held by
                // the pad, it waits with what leaving early saved.
                if passed || self.pk_too_late(view) {
                    self.leave(now, view, out);
                }
            }
            // Another UAV on or over the pad (one flying its RTL back to
            // it, one still climbing out): never descend onto it.
            SwapPhase::ToStation if !self.pad_clear => self.hold_for_pad(now, view, out),
            SwapPhase::ToStation if self.cmd_accepted => {
                let p = self.off_pad(view);
                if p.x.hypot(p.y) <= ARRIVE_RADIUS_M {
                    info!(
                        uav = self.order.uav,
                        station = self.order.station,
                        "over the pad: landing"
                    );
                    self.enter(SwapPhase::Landing, now, Some(self.timeouts.land_ms));
                    self.evidence.begin();
                    self.send(now, Command::land(), out);
                }
            }
            SwapPhase::Landing if view.landed_state == LANDED_ON_GROUND && view.armed => {
                let since = *self.on_ground_since.get_or_insert(now);
                if !self.disarm_sent
                    && self.cmd.is_none()
                    && now.saturating_sub(since) >= DISARM_AFTER_MS
                {
                    info!(uav = self.order.uav, "landed but still armed: disarming");
                    self.disarm_sent = true;
                    self.send(now, Command::arm_disarm(false, false), out);
                }
            }
            SwapPhase::Landing if view.landed_state == LANDED_ON_GROUND && !view.armed => {
                self.soc_landed = view.soc;
                let limit = (self.order.swap_time_s.max(0.0) * 1000.0) as Millis
                    + self.timeouts.swap_extra_ms;
                self.cmd = None;
                // Waiting for a pack to charge takes what it takes; the
                // UAV is safe on the pad meanwhile.
                let limit = (!self.wait_for_pack).then_some(limit);
                self.enter(SwapPhase::Swapping, now, limit);
                if self.wait_for_pack {
                    self.note = Some(
                        "waiting on the pad, disarmed, for the station to charge a pack".into(),
                    );
                }
            }
            SwapPhase::Swapping
                if self
                    .evidence
                    .is_swap(view, self.soc_landed, self.order.pad, self.order.uav) =>
            {
                info!(
                    uav = self.order.uav,
                    soc = view.soc,
                    was = self.soc_landed,
                    "battery swapped"
                );
                if let Some(reason) = self.parks(view) {
                    self.park(reason);
                    return;
                }
                self.enter(SwapPhase::CheckMission, now, Some(self.timeouts.resume_ms));
            }
            // Disarmed on the pad before MISSION_START, armed in AUTO.MISSION
            // after it: started, whether or not its ACK got through.
            SwapPhase::Starting if view.armed && view.in_mission_mode() => {
                self.enter(SwapPhase::BackToPk, now, Some(self.timeouts.back_ms));
                self.back_seen = view.mission_seq <= self.resume_seq;
                self.restore_home(now, out);
            }
            SwapPhase::BackToPk if view.mission_seq <= self.resume_seq => self.back_seen = true,
            SwapPhase::BackToPk
                if self.back_seen
                    && view.armed
                    && view.in_mission_mode()
                    && view.mission_seq > self.resume_seq =>
            {
                self.restore(now, out)
            }
            _ => {}
        }
    }

    /// East-north-up metres around the pad, on the ground (heights apart).
    fn pad_frame(&self) -> EnuFrame {
        EnuFrame::new([self.order.pad[0], self.order.pad[1], 0.0])
    }

    /// Where the UAV is from its pad, horizontally (metres east, north).
    fn off_pad(&self, view: &VehicleView) -> droneport_model::Point {
        self.pad_frame().to_local(view.lat_deg, view.lon_deg, 0.0)
    }

    /// The altitude AMSL it waits at by the pad
    /// ([`droneport_model::live::hold_z`]): the pad's (its height above the
    /// deployment origin over the mission's home, as [`predict_soc`] counts
    /// it) plus the hop's, never above its cruise.
    fn hold_amsl(&self, view: &VehicleView) -> f64 {
        let Some(home) = self.home.map(|h| h[2]).or(view.home_amsl_m) else {
            return self.cruise_amsl;
        };
        let pad = droneport_model::Point::new(0.0, 0.0, home + self.order.pad[2]);
        droneport_model::live::hold_z(pad, self.cruise_amsl)
    }

    /// At the holding point (within a couple of metres of the stand-off,
    /// never nearer the pad), down to the holding altitude where it is: the
    /// approach and a landing there are then short (PX4 descends slowly
    /// near the ground). Flown there at cruise: never low across the field.
    fn hold_low(&mut self, now: Millis, view: &VehicleView, out: &mut Outbox) {
        let p = self.off_pad(view);
        if (p.x.hypot(p.y) - HOLD_STANDOFF_M).abs() > 2.0 {
            return;
        }
        self.held_low = true;
        let alt = self.hold_amsl(view);
        if view.alt_amsl_m <= alt + 1.0 {
            return;
        }
        info!(
            uav = self.order.uav,
            station = self.order.station,
            alt_amsl = alt,
            "holding by the pad: down to the holding altitude"
        );
        if let Ok(c) = Command::reposition(view.lat_deg, view.lon_deg, alt as f32, None) {
            self.send(now, c, out);
        }
    }

    /// Waits for the pad at [`HOLD_STANDOFF_M`] from it, on the way there
    /// at cruise altitude (where it is, when nearer already), then at the
    /// holding altitude, until it is clear: the approach left once the
    /// holder has taken off is short.
    fn hold_for_pad(&mut self, now: Millis, view: &VehicleView, out: &mut Outbox) {
        info!(
            uav = self.order.uav,
            station = self.order.station,
            "pad reserved by another UAV or no pack for this one: holding near it until it is free"
        );
        self.enter(SwapPhase::WaitPad, now, None);
        self.held_low = false;
        let frame = self.pad_frame();
        let p = frame.to_local(view.lat_deg, view.lon_deg, 0.0);
        // At the stand-off on the side it comes from; one already closer
        // backs out to it (never hovering over a pad another UAV uses).
        let d = p.x.hypot(p.y);
        let hold = ((d - HOLD_STANDOFF_M).abs() > 1.0).then(|| {
            let pad = droneport_model::Point::zeros();
            frame.to_geodetic(&droneport_model::live::hold_point(pad, p, 0.0))
        });
        match hold.map(|g| Command::reposition(g[0], g[1], self.cruise_amsl as f32, None)) {
            Some(Ok(c)) => self.send(now, c, out),
            _ => self.send(now, Command::set_mode_auto_loiter(), out),
        }
    }

    /// Gives up holding for the pad at the reserve: the UAV goes on holding
    /// (AUTO.LOITER, where it is) and the reserve guard, which sees no swap
    /// covering it, decides at once among the stations left (or RTL).
    fn give_up_waiting(&mut self, reason: String) {
        warn!(
            uav = self.order.uav,
            station = self.order.station,
            "stopped waiting for the pad: {reason}"
        );
        self.outcome = Some(SwapOutcome::Failed {
            phase: SwapPhase::WaitPad,
            reason,
            action: SafeAction::HoldInAir,
        });
        self.set_phase(SwapPhase::Failed);
        self.deadline = None;
    }

    /// Pk was chosen with the drain known then. Once the vehicle is seen
    /// to drain faster (or fly slower), Pk may no longer leave the reserve
    /// the plan kept; then leaving now is better than flying on to it.
    fn pk_too_late(&self, view: &VehicleView) -> bool {
        let Some(pk) = self.order.mission_seq else {
            return false;
        };
        if !(view.armed && view.in_mission_mode() && view.landed_state == LANDED_IN_AIR) {
            return false;
        }
        let at_pk = predict_soc(view, &self.mission, Some(pk), self.order.pad, self.model);
        let now = predict_soc(view, &[], None, self.order.pad, self.model);
        match (at_pk, now) {
            (Ok(at_pk), Ok(now)) if at_pk < self.model.reserve && now > at_pk => {
                info!(
                    uav = self.order.uav,
                    station = self.order.station,
                    at_pk,
                    now,
                    reserve = self.model.reserve,
                    "leaving before Pk: from Pk the reserve would not be kept"
                );
                true
            }
            _ => false,
        }
    }

    /// Whether the swap, not yet left, still reaches its pad with the live
    /// reserve from its Pk (from where the UAV is, for a swap without Pk),
    /// by the flight model it was last given: a pending swap kept over a
    /// plan that has none for the UAV must be worth keeping.
    pub fn keeps_reserve(&self, view: &VehicleView) -> bool {
        if self.phase.is_started() {
            return true;
        }
        let pk = self.order.mission_seq;
        let mission: &[MissionItem] = if pk.is_some() { &self.mission } else { &[] };
        predict_soc(view, mission, pk, self.order.pad, self.model)
            .is_ok_and(|soc| soc >= self.model.reserve.max(self.model.min_soc))
    }

    /// Why the swap waits where it is, if it does.
    pub fn note(&self) -> Option<&str> {
        self.note.as_deref()
    }

    /// Waits on the pad, safe: said again on swap_status with the reason.
    fn wait_on_pad(&mut self, note: &str) {
        self.note = Some(note.to_string());
        self.entered.push(self.phase);
    }

    /// While it waits by its held pad ([`SwapPhase::WaitPad`]), it lands
    /// where it holds once the reported SoC is at or below `floor`: the
    /// charge to land and hop onto the pad later
    /// ([`crate::core::hold_or_land::land_floor`]). The guard's hold by a
    /// held pad waits for nothing else; any other wait lands at the floor
    /// or gives up on its own count, whichever comes first.
    pub fn set_land_floor(&mut self, floor: f64) {
        self.land_floor = floor.is_finite().then_some(floor);
    }

    /// The reserve guard's swap: the SoC it counted on at the pad (a wait
    /// there that takes longer gives up, [`EMERGENCY_WAIT_SLIP`]).
    pub fn set_emergency_counted(&mut self, soc: f64) {
        self.emergency_counted = soc;
    }

    /// The flight model with what the live model has learned since the
    /// swap was taken on (set by the bridge core before every feed).
    pub fn set_model(&mut self, model: FlightModel) {
        self.model = model;
    }

    fn leave(&mut self, now: Millis, view: &VehicleView, out: &mut Outbox) {
        if !self.pad_clear {
            if self.phase != SwapPhase::WaitPad {
                self.hold_for_pad(now, view, out);
            }
            return;
        }
        // Own last check, from here straight to the pad.
        let check = check_soc(view, &[], None, self.order.pad, self.model);
        if let Err(r) = &check
            && self.emergency
        {
            warn!(
                uav = self.order.uav,
                station = self.order.station,
                "reserve guard's swap leaves despite the SoC check: {r}"
            );
        } else if let Err(r) = check {
            warn!(uav = self.order.uav, "swap refused at Pk: {r}");
            self.outcome = Some(SwapOutcome::Failed {
                phase: SwapPhase::WaitPk,
                reason: r.to_string(),
                action: SafeAction::ContinueMission,
            });
            self.set_phase(SwapPhase::Failed);
            self.deadline = None;
            return;
        }
        // From the hold, level at its altitude; else at cruise.
        let alt = if self.phase == SwapPhase::WaitPad && self.held_low {
            self.hold_amsl(view)
        } else {
            self.cruise_amsl
        };
        match Command::reposition(self.order.pad[0], self.order.pad[1], alt as f32, None) {
            Ok(c) => {
                info!(
                    uav = self.order.uav,
                    station = self.order.station,
                    alt_amsl = alt,
                    "leaving the mission for the station"
                );
                self.soc_left = view.soc;
                self.enter(SwapPhase::ToStation, now, Some(self.timeouts.reposition_ms));
                self.send(now, c, out);
            }
            Err(e) => {
                self.set_phase(SwapPhase::ToStation);
                self.fail(now, format!("bad pad position: {e}"), view, out);
            }
        }
    }

    fn upload_mission(&mut self, now: Millis, view: &VehicleView, out: &mut Outbox) {
        match MissionUpload::new(self.vehicle, self.mission.clone(), now, out) {
            Ok(u) => {
                self.upload = Some(u.with_local(self.local));
                self.set_phase(SwapPhase::Uploading);
            }
            Err(e) => self.fail(now, format!("mission copy not uploadable: {e}"), view, out),
        }
    }

    fn start_mission(&mut self, now: Millis, out: &mut Outbox) {
        info!(
            uav = self.order.uav,
            first = self.resume_seq,
            "MISSION_START"
        );
        // Keeps the resume_ms deadline started after the swap.
        self.set_phase(SwapPhase::Starting);
        self.start_retry_at = None;
        self.back_seen = false;
        self.send(now, Command::mission_start(self.resume_seq, 0), out);
    }

    /// Armed on the pad, PX4 moved home there: set it back to the home the
    /// mission started from, so that its RTL (and an RTL failsafe) lands
    /// where the plan budgeted, not on a station pad.
    fn restore_home(&mut self, now: Millis, out: &mut Outbox) {
        if !self.restore_home {
            info!(
                uav = self.order.uav,
                "home left on the pad (bridge.restore_home = false)"
            );
            return;
        }
        let Some([lat, lon, alt]) = self.home else {
            warn!(
                uav = self.order.uav,
                "home before the swap unknown: RTL will land on the pad"
            );
            return;
        };
        match Command::set_home(lat, lon, alt as f32) {
            Ok(c) => {
                info!(
                    uav = self.order.uav,
                    lat, lon, alt, "home set back to the mission's"
                );
                self.send(now, c, out);
            }
            Err(e) => warn!(uav = self.order.uav, "home not restored: {e}"),
        }
    }

    fn restore(&mut self, now: Millis, out: &mut Outbox) {
        self.enter(SwapPhase::Restoring, now, None);
        self.next_replay(now, out);
    }

    fn next_replay(&mut self, now: Millis, out: &mut Outbox) {
        while !self.replay.is_empty() {
            let it = self.replay.remove(0);
            if let Some(c) = item_command(&it) {
                if FIRE_AND_FORGET.contains(&it.command) {
                    info!(
                        uav = self.order.uav,
                        seq = it.seq,
                        command = it.command,
                        "replaying camera item (sent once, no ACK awaited)"
                    );
                    out.push(self.vehicle, c.to_message(self.vehicle, 0));
                    continue;
                }
                info!(
                    uav = self.order.uav,
                    seq = it.seq,
                    command = it.command,
                    "replaying DO_* item"
                );
                self.send(now, c, out);
                return;
            }
        }
        info!(
            uav = self.order.uav,
            station = self.order.station,
            "swap done, mission resumed"
        );
        self.enter(SwapPhase::Done, now, None);
        self.outcome = Some(SwapOutcome::Done);
    }

    fn on_command(
        &mut self,
        now: Millis,
        id: mavlink::dialects::common::MavCmd,
        o: CommandOutcome,
        view: &VehicleView,
        out: &mut Outbox,
    ) {
        use mavlink::dialects::common::{MavCmd as M, MavResult};
        if self.phase == SwapPhase::Restoring {
            if o != CommandOutcome::Accepted {
                warn!(uav = self.order.uav, command = ?id, ?o, "DO_* replay not accepted");
            }
            self.next_replay(now, out);
            return;
        }
        if self.phase.is_final() {
            if o != CommandOutcome::Accepted {
                warn!(uav = self.order.uav, command = ?id, ?o, "safe action not accepted");
            }
            return;
        }
        if o == CommandOutcome::Accepted {
            self.cmd_accepted = true;
            return;
        }
        // A refused DO_SET_HOME leaves home on the pad: worth a warning,
        // not a failed swap (the UAV is back on its way).
        if id == M::MAV_CMD_DO_SET_HOME {
            warn!(
                uav = self.order.uav,
                ?o,
                "DO_SET_HOME not accepted: RTL will land on the pad"
            );
            return;
        }
        // A refused disarm on the ground: wait for the auto-disarm (or the
        // landing time limit).
        if id == M::MAV_CMD_COMPONENT_ARM_DISARM {
            warn!(uav = self.order.uav, ?o, "disarm not accepted");
            return;
        }
        // MISSION_START denied on the ground ("no valid mission" right
        // after an upload, a rebooted flight controller not ready to arm):
        // try again every START_RETRY_MS until resume_ms.
        if id == M::MAV_CMD_MISSION_START
            && !view.armed
            && matches!(
                o,
                CommandOutcome::Denied(
                    MavResult::MAV_RESULT_DENIED | MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                )
            )
        {
            warn!(uav = self.order.uav, ?o, "MISSION_START refused; retrying");
            self.start_retry_at = Some(now.saturating_add(START_RETRY_MS));
            return;
        }
        // Landing refused while already on the ground is no failure.
        if id == M::MAV_CMD_NAV_LAND && view.landed_state == LANDED_ON_GROUND {
            self.cmd_accepted = true;
            return;
        }
        self.fail(now, format!("{id:?} not accepted: {o:?}"), view, out);
    }

    fn fail(&mut self, now: Millis, reason: String, view: &VehicleView, out: &mut Outbox) {
        let phase = self.phase;
        let airborne = view.landed_state != LANDED_ON_GROUND || view.armed;
        let left = phase.is_started();
        let action = if !left {
            SafeAction::ContinueMission
        } else if airborne
            && matches!(
                phase,
                SwapPhase::WaitPad
                    | SwapPhase::ToStation
                    | SwapPhase::Landing
                    | SwapPhase::Starting
                    | SwapPhase::BackToPk
            )
            && view.landed_state != LANDED_ON_GROUND
        {
            match self.on_failure {
                OnFailure::Rtl => SafeAction::ReturnToLaunch,
                OnFailure::Land => SafeAction::LandInPlace,
                OnFailure::Hold => SafeAction::HoldInAir,
            }
        } else {
            SafeAction::HoldOnGround
        };
        warn!(
            uav = self.order.uav,
            station = self.order.station,
            ?phase,
            ?action,
            "swap failed: {reason}"
        );
        self.upload = None;
        self.check = None;
        self.confirm = None;
        self.cmd = None;
        self.set_phase(SwapPhase::Failed);
        self.deadline = None;
        let safe = match action {
            SafeAction::ReturnToLaunch => Some(Command::return_to_launch()),
            SafeAction::LandInPlace => Some(Command::land()),
            SafeAction::HoldInAir => Some(Command::set_mode_auto_loiter()),
            SafeAction::HoldOnGround
            | SafeAction::ContinueMission
            | SafeAction::DivertToStation
            | SafeAction::None => None,
        };
        if let Some(c) = safe {
            // Kept to drive its retries; its outcome is only logged.
            self.cmd = Some(CommandSender::new(self.vehicle, c, now, out).with_local(self.local));
        }
        self.outcome = Some(SwapOutcome::Failed {
            phase,
            reason,
            action,
        });
    }
}

pub mod evidence;
mod resume;
pub use evidence::SwapEvidence;
pub use resume::ResumeError;

#[cfg(test)]
mod tests;

//! What a restarted bridge does with each UAV's record, judged against
//! what the vehicle reports before anything is commanded (sans IO).
//!
//! The rules, in order (see the README's "Restarts"):
//! 1. Too little seen yet (no position or SoC): [`Reconciled::NotYet`].
//! 2. No swap recorded (or Done): nothing, unless it hovers in Hold, which
//!    the safe-action logic takes.
//! 3. Contradictions end the swap: on another station's pad, another
//!    mission on board, RTL or landing away from the pad, flown by hand.
//! 4. On the ground on the swap's own pad, whatever the phase: disarmed
//!    with a fresh pack -> CheckMission (then MISSION_START at the resume
//!    seq); disarmed without -> Swapping; armed -> Landing (disarm) before
//!    the swap, BackToPk (taking off in Mission) or CheckMission after it.
//! 5. In the air: the phase goes on where it makes sense (ToStation in
//!    Hold flies to the pad again, Landing near the pad lands, BackToPk in
//!    Mission flies on, past the resume seq -> Restoring); holding with no
//!    phase that explains it -> [`Reconciled::SafeAction`].
//!
//! A mission is never started from seq 0 here: every resume after the
//! swap goes through MISSION_START(resume seq).

use droneport_mav::px4::AutoMode;
use droneport_model::geo::EnuFrame;
use shared_types::ipc::{SwapPhase, VehicleState};

use super::record::{UavRecord, UavSwapRecord};
use crate::execution::PAD_RADIUS_M;
use crate::swap::{LANDED_ON_GROUND, SOC_JUMP};

/// A SoC at or above this on the pad is a fresh pack even with no SoC to
/// compare it with (the bridge died before recording the landing).
pub const FRESH_PACK_SOC: f32 = 0.9;

/// What the restarted bridge sees of one vehicle before commanding it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observed {
    pub armed: bool,
    /// MAV_LANDED_STATE; 0 (undefined): judged by `armed`.
    pub landed_state: u8,
    /// HEARTBEAT `custom_mode` (PX4 main mode bits 16..24, sub mode 24..32).
    pub custom_mode: u32,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Deployment-local `[east, north, up]`, metres.
    pub local_enu_m: [f64; 3],
    /// The station (sysid) whose pad it stands on, within
    /// [`PAD_RADIUS_M`] ([`pad_under`]).
    pub on_pad: Option<u8>,
    pub soc: f32,
    /// Items of the mission on board (0: unknown or none).
    pub mission_count: u16,
    /// Its opaque id (0: unknown).
    pub mission_opaque_id: u32,
    /// MISSION_CURRENT seq.
    pub mission_seq: u16,
}

impl Observed {
    /// From the tracked state, with the pad it stands on.
    pub fn of(s: &VehicleState, on_pad: Option<u8>) -> Self {
        Observed {
            armed: s.armed != 0,
            landed_state: s.landed_state,
            custom_mode: s.custom_mode,
            lat_deg: s.lat_deg,
            lon_deg: s.lon_deg,
            local_enu_m: s.local_enu_m,
            on_pad,
            soc: s.soc,
            mission_count: s.mission_count,
            mission_opaque_id: s.mission_opaque_id,
            mission_seq: s.mission_seq,
        }
    }

    /// On the ground: landed state ON_GROUND, or undefined and disarmed.
    pub fn on_ground(&self) -> bool {
        self.landed_state == LANDED_ON_GROUND || (self.landed_state == 0 && !self.armed)
    }

    fn known(&self) -> Option<&'static str> {
        if !(self.lat_deg.is_finite() && self.lon_deg.is_finite()) {
            Some("position not known yet")
        } else if !self.soc.is_finite() {
            Some("SoC not known yet")
        } else {
            None
        }
    }
}

/// The station whose pad a vehicle on the ground stands on: within
/// [`PAD_RADIUS_M`] horizontally of `pads` (sysid, deployment-local
/// `[east, north, up]`), the nearest.
pub fn pad_under(s: &VehicleState, pads: impl IntoIterator<Item = (u8, [f64; 3])>) -> Option<u8> {
    let grounded = s.landed_state == LANDED_ON_GROUND || (s.landed_state == 0 && s.armed == 0);
    if !grounded {
        return None;
    }
    let [e, n, _] = s.local_enu_m;
    pads.into_iter()
        .map(|(id, p)| (id, (e - p[0]).hypot(n - p[1])))
        .filter(|(_, d)| *d <= PAD_RADIUS_M)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(id, _)| id)
}

/// Where [`crate::swap::SwapExecutor::resume`] restarts a swap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumeAt {
    pub phase: SwapPhase,
    /// The SoC the swap is judged against in Swapping, when the record
    /// has none (the bridge died before the landing was recorded).
    pub soc_landed: Option<f32>,
}

/// What the restarted bridge does with one UAV; each with the reason it
/// logs.
#[derive(Debug, Clone, PartialEq)]
pub enum Reconciled {
    /// Too little telemetry to judge: command nothing, ask again later.
    NotYet { reason: String },
    /// No swap to resume; the vehicle carries on as it is.
    Nothing { reason: String },
    /// Resume the recorded swap there.
    Resume { at: ResumeAt, reason: String },
    /// Airborne and holding with no swap phase that explains it: the
    /// safe-action logic takes it.
    SafeAction { reason: String },
    /// Record and vehicle contradict: do not resume this swap, treat the
    /// UAV as unplanned (its reservations are released).
    Unplanned { reason: String },
}

impl Reconciled {
    /// The reason, for the log.
    pub fn reason(&self) -> &str {
        match self {
            Reconciled::NotYet { reason }
            | Reconciled::Nothing { reason }
            | Reconciled::Resume { reason, .. }
            | Reconciled::SafeAction { reason }
            | Reconciled::Unplanned { reason } => reason,
        }
    }
}

/// How the vehicle flies, as far as reconciling goes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Flight {
    Ground,
    Mission,
    Hold,
    Land,
    Rtl,
    /// Not an AUTO mode the bridge commands (manual, position, takeoff...).
    Other(u32),
}

impl Flight {
    fn of(o: &Observed) -> Self {
        if o.on_ground() {
            return Flight::Ground;
        }
        match AutoMode::from_custom_mode(o.custom_mode) {
            Some(AutoMode::Mission) => Flight::Mission,
            Some(AutoMode::Loiter) => Flight::Hold,
            Some(AutoMode::Land) => Flight::Land,
            Some(AutoMode::Rtl) => Flight::Rtl,
            Some(AutoMode::Takeoff) | None => Flight::Other(o.custom_mode),
        }
    }
}

fn nothing(r: impl Into<String>) -> Reconciled {
    Reconciled::Nothing { reason: r.into() }
}
fn unplanned(r: impl Into<String>) -> Reconciled {
    Reconciled::Unplanned { reason: r.into() }
}
fn safe(r: impl Into<String>) -> Reconciled {
    Reconciled::SafeAction { reason: r.into() }
}
fn resume(phase: SwapPhase, r: impl Into<String>) -> Reconciled {
    Reconciled::Resume {
        at: ResumeAt {
            phase,
            soc_landed: None,
        },
        reason: r.into(),
    }
}

/// What to do with UAV `rec` seen as `obs`. See the module doc.
pub fn reconcile(rec: &UavRecord, obs: &Observed) -> Reconciled {
    if let Some(why) = obs.known() {
        return Reconciled::NotYet { reason: why.into() };
    }
    let flight = Flight::of(obs);
    let sw = match &rec.swap {
        Some(sw) if sw.phase != SwapPhase::Done => sw,
        _ => return no_swap(flight, obs),
    };
    if let Some(p) = obs.on_pad
        && p != sw.station
    {
        return unplanned(format!(
            "on station {p}'s pad, but its swap ({:?}) was at station {}",
            sw.phase, sw.station
        ));
    }
    if let Some(why) = mission_changed(sw, obs, flight) {
        return unplanned(why);
    }
    if sw.phase == SwapPhase::WaitPk {
        return wait_pk(sw, obs, flight);
    }
    match flight {
        Flight::Ground => on_ground(sw, obs),
        Flight::Mission => in_mission(sw, obs),
        Flight::Hold => match sw.phase {
            SwapPhase::ToStation => resume(
                SwapPhase::ToStation,
                "holding on the way to the pad: flying to it again",
            ),
            SwapPhase::Landing if near_pad(sw, obs) => {
                resume(SwapPhase::Landing, "holding over the pad: landing again")
            }
            SwapPhase::Landing => resume(
                SwapPhase::ToStation,
                "holding away from the pad it was landing on: flying to it again",
            ),
            p => safe(format!("holding in the air, which {p:?} does not explain")),
        },
        Flight::Land => match sw.phase {
            SwapPhase::ToStation | SwapPhase::Landing if near_pad(sw, obs) => {
                resume(SwapPhase::Landing, "landing over the pad: landing goes on")
            }
            SwapPhase::Failed => nothing("landing after a failed swap: its safe action goes on"),
            p => unplanned(format!(
                "landing away from the pad in {p:?} (failsafe or operator)"
            )),
        },
        Flight::Rtl => match sw.phase {
            SwapPhase::Failed => {
                nothing("returning to launch after a failed swap: its safe action goes on")
            }
            p => unplanned(format!(
                "returning to launch in {p:?} (failsafe or operator)"
            )),
        },
        Flight::Other(mode) => unplanned(format!(
            "in custom mode {mode:#010x}, not one the swap flies in ({:?}): an operator has it",
            sw.phase
        )),
    }
}

fn no_swap(flight: Flight, obs: &Observed) -> Reconciled {
    match flight {
        Flight::Mission => nothing("no swap: flies its mission"),
        Flight::Hold => safe("no swap, holding in the air"),
        Flight::Land | Flight::Rtl => nothing("no swap: landing or returning on its own"),
        Flight::Other(_) => nothing("no swap: flown in a mode the bridge does not command"),
        Flight::Ground => match obs.on_pad {
            Some(p) => nothing(format!("no swap: on the ground on station {p}'s pad")),
            None => nothing("no swap: on the ground"),
        },
    }
}

/// A swap taken on but not started: the mission goes on, the executor
/// waits for Pk again (its own guard judges the SoC there).
fn wait_pk(sw: &UavSwapRecord, obs: &Observed, flight: Flight) -> Reconciled {
    match (flight, sw.mission_seq) {
        (Flight::Mission, Some(pk)) if obs.mission_seq <= pk => resume(
            SwapPhase::WaitPk,
            "flies its mission towards Pk: waiting for it",
        ),
        (Flight::Mission, Some(pk)) => unplanned(format!(
            "Pk (seq {pk}) passed while the bridge was down (flies to {})",
            obs.mission_seq
        )),
        (Flight::Mission, None) => {
            resume(SwapPhase::WaitPk, "leave-now swap not left yet: leaving")
        }
        (Flight::Hold, _) => safe("holding in the air before its swap left the mission"),
        (Flight::Ground, _) => {
            nothing("pending swap dropped: on the ground, the next plan decides")
        }
        _ => nothing("pending swap dropped: not on its mission"),
    }
}

fn on_ground(sw: &UavSwapRecord, obs: &Observed) -> Reconciled {
    if obs.on_pad != Some(sw.station) {
        return unplanned(format!(
            "on the ground away from station {}'s pad in {:?}",
            sw.station, sw.phase
        ));
    }
    let after_swap = matches!(
        sw.phase,
        SwapPhase::CheckMission | SwapPhase::Uploading | SwapPhase::Starting | SwapPhase::BackToPk
    );
    if obs.armed {
        return match sw.phase {
            SwapPhase::ToStation | SwapPhase::Landing | SwapPhase::Swapping => resume(
                SwapPhase::Landing,
                "armed on the pad: disarming, then the swap",
            ),
            _ if after_swap && Flight::Mission == mission_mode(obs) => resume(
                SwapPhase::BackToPk,
                "taking off in Mission from the pad: back to Pk",
            ),
            _ if after_swap => resume(
                SwapPhase::CheckMission,
                "armed on the pad after the swap: mission check, then MISSION_START at the resume seq",
            ),
            p => unplanned(format!("armed on the pad in {p:?}")),
        };
    }
    if fresh(sw, obs.soc) {
        return resume(
            SwapPhase::CheckMission,
            format!(
                "disarmed on the pad with a fresh pack ({:.2}): mission check, then MISSION_START at seq {}",
                obs.soc, sw.resume_seq
            ),
        );
    }
    match sw.phase {
        SwapPhase::Failed | SwapPhase::Restoring => unplanned(format!(
            "on the pad with no fresh pack after {:?}: waits there",
            sw.phase
        )),
        _ => Reconciled::Resume {
            at: ResumeAt {
                phase: SwapPhase::Swapping,
                soc_landed: Some(sw.soc_landed.unwrap_or(obs.soc)),
            },
            reason: format!(
                "disarmed on the pad at SoC {:.2}: waiting for the pack",
                obs.soc
            ),
        },
    }
}

fn mission_mode(obs: &Observed) -> Flight {
    match AutoMode::from_custom_mode(obs.custom_mode) {
        Some(AutoMode::Mission) => Flight::Mission,
        _ => Flight::Other(obs.custom_mode),
    }
}

fn in_mission(sw: &UavSwapRecord, obs: &Observed) -> Reconciled {
    match sw.phase {
        SwapPhase::CheckMission
        | SwapPhase::Uploading
        | SwapPhase::Starting
        | SwapPhase::BackToPk
        | SwapPhase::Restoring
            if obs.mission_seq <= sw.resume_seq =>
        {
            resume(
                SwapPhase::BackToPk,
                format!("flies its mission back to Pk (seq {})", sw.resume_seq),
            )
        }
        SwapPhase::CheckMission
        | SwapPhase::Uploading
        | SwapPhase::Starting
        | SwapPhase::BackToPk
        | SwapPhase::Restoring => resume(
            SwapPhase::Restoring,
            format!(
                "past the resume seq {} already: restoring the DO_* state",
                sw.resume_seq
            ),
        ),
        SwapPhase::Failed => nothing("flies its mission after a failed swap"),
        p => unplanned(format!(
            "flies its mission again in {p:?} (an operator resumed it)"
        )),
    }
}

/// The SoC says the station swapped the pack: a jump from the SoC on
/// landing (or on leaving the mission, which is higher), or a full pack.
fn fresh(sw: &UavSwapRecord, soc: f32) -> bool {
    let reference = sw.soc_landed.or(sw.soc_left).filter(|s| s.is_finite());
    soc >= FRESH_PACK_SOC || reference.is_some_and(|r| soc >= r + SOC_JUMP)
}

fn near_pad(sw: &UavSwapRecord, obs: &Observed) -> bool {
    let frame = EnuFrame::new([sw.pad[0], sw.pad[1], 0.0]);
    let p = frame.to_local(obs.lat_deg, obs.lon_deg, 0.0);
    p.x.hypot(p.y) <= PAD_RADIUS_M
}

/// Another mission on board than the bridge's copy: another count
/// (0 is "unknown" or "lost in a power cycle", which the mission check
/// repairs), or in the air another opaque id (only an upload changes it).
fn mission_changed(sw: &UavSwapRecord, obs: &Observed, flight: Flight) -> Option<String> {
    let ours = sw.mission.items.len();
    if obs.mission_count != 0 && usize::from(obs.mission_count) != ours {
        return Some(format!(
            "mission on board changed: {} items, the swap's copy has {ours}",
            obs.mission_count
        ));
    }
    let (a, b) = (sw.mission.opaque_id, obs.mission_opaque_id);
    if flight != Flight::Ground && a != 0 && b != 0 && a != b {
        return Some(format!(
            "mission on board changed in the air: opaque id {b:#x}, the swap's copy {a:#x}"
        ));
    }
    None
}

#[cfg(test)]
mod tests;

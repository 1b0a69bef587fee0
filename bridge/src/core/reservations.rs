//! Station pads and packs as resources the bridge owns.
//!
//! A pad is held by exactly one UAV from the moment it leaves for the
//! station ([`SwapPhase::ToStation`]) until it has taken off again (the end
//! of [`SwapPhase::Starting`]), by a UAV relaunched toward it from the
//! ground from the moment the relaunch is chosen (its hop is budgeted to
//! the deployment's min SoC, with no allowance for finding another pad),
//! or by a UAV standing on it without a swap
//! (a failed swap, a landing by hand), in its air column, or flying an
//! RTL that lands on it ([`occupies`]). A charged pack is booked with the
//! pad until the station has handed it over and its own report shows it
//! gone. Nothing here is stored apart from the executors: the holder of a
//! pad is derived from them each time, so a reservation can neither leak
//! nor be held twice.

use shared_types::ipc::{StationState, VehicleState};

use droneport_mav::px4::AutoMode;
use droneport_model::live::PAD_AIRSPACE_M;

use crate::execution::{PAD_RADIUS_M, VehicleExec};
use crate::protocol::Millis;
use crate::swap::{LANDED_ON_GROUND, SwapPhase};

/// A pack handed over counts as booked this long after the swap, unless
/// the station's count has dropped before: its report lags the hand-over.
pub const HANDOVER_LAG_MS: Millis = 3000;

/// Whether `phase` of a swap at a station holds that station's pad.
pub fn holds_pad(phase: SwapPhase) -> bool {
    phase.holds_pad()
}

/// Whether `phase` of a swap at a station books one of its packs (not yet
/// handed over).
pub fn books_pack(phase: SwapPhase) -> bool {
    matches!(
        phase,
        SwapPhase::ToStation | SwapPhase::Landing | SwapPhase::Swapping
    )
}

/// A pack the station handed over whose absence its reports may not show
/// yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Handover {
    pub station: u8,
    pub uav: u8,
    pub at: Millis,
    /// The station's charged count when the UAV landed.
    pub charged_before: u8,
}

/// Who holds a pad and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PadHolder {
    pub uav: u8,
    /// On the pad for its swap, the exchange under way.
    pub swapping: bool,
    /// On or over it without a swap of the bridge's that holds it.
    pub parked: bool,
}

/// One vehicle as the reservations see it.
#[derive(Debug, Clone, Copy)]
pub struct PadUser<'a> {
    pub state: &'a VehicleState,
    /// Its home in the deployment's local frame, once reported: an RTL
    /// lands there (PX4 moves home to a station pad at every arming).
    pub home_enu: Option<[f64; 3]>,
    pub exec: &'a VehicleExec,
}

/// Height above a pad under which an airborne UAV in its air column is
/// taking off from or landing on it (m); one higher is passing over on its
/// mission (a survey lane over a station held the pad, and a UAV with
/// half its pack left saw no pad free and landed in a field).
pub const PAD_LOW_M: f64 = 15.0;

/// Whether `v` is physically at station `station`'s pad `pad_enu`, or
/// about to be without the bridge's say: on the ground on it; in its air
/// column ([`PAD_AIRSPACE_M`]) low ([`PAD_LOW_M`]), landing, or climbing
/// out after its swap there (at any height: the next UAV descends through
/// that column); or flying an RTL that ends on it.
pub fn occupies(v: &PadUser<'_>, station: u8, pad_enu: [f64; 3]) -> bool {
    let off = |p: [f64; 3]| (p[0] - pad_enu[0]).hypot(p[1] - pad_enu[1]);
    let s = v.state;
    let at = off(s.local_enu_m);
    if s.landed_state == LANDED_ON_GROUND {
        return at <= PAD_RADIUS_M;
    }
    // Airborne (or unknown: not on the ground is counted as flying).
    let flying = s.armed != 0 || s.landed_state != 0;
    if !flying {
        return false;
    }
    let mode = AutoMode::from_custom_mode(s.custom_mode);
    if mode == Some(AutoMode::Rtl) && v.home_enu.is_some_and(|h| off(h) <= PAD_RADIUS_M) {
        return true;
    }
    let climbing_out = v
        .exec
        .swap
        .as_ref()
        .is_some_and(|w| w.order().station == station && w.phase() == SwapPhase::BackToPk);
    let low = s.local_enu_m[2] - pad_enu[2] <= PAD_LOW_M;
    at <= PAD_AIRSPACE_M && (low || climbing_out || mode == Some(AutoMode::Land))
}

/// The holder of station `station`'s pad (`pad_enu` in the deployment's
/// local frame) among `vehicles`: a UAV whose swap there holds it
/// ([`holds_pad`]) first, else one that [`occupies`] it without such a
/// swap.
pub fn pad_holder<'a>(
    station: u8,
    pad_enu: [f64; 3],
    vehicles: impl IntoIterator<Item = PadUser<'a>>,
) -> Option<PadHolder> {
    let mut parked = None;
    // A swap leaving at once holds the pad only if no swap under way does.
    let mut claim = None;
    for v in vehicles {
        if v.exec
            .relaunch
            .as_ref()
            .is_some_and(|r| r.station == station)
        {
            return Some(PadHolder {
                uav: v.state.sysid,
                swapping: false,
                parked: false,
            });
        }
        if let Some(s) = &v.exec.swap
            && s.order().station == station
            && s.holds_pad()
        {
            let holder = PadHolder {
                uav: v.state.sysid,
                swapping: s.phase() == SwapPhase::Swapping,
                parked: false,
            };
            if holds_pad(s.phase()) {
                return Some(holder);
            }
            claim = claim.or(Some(holder));
            continue;
        }
        if parked.is_none() && occupies(&v, station, pad_enu) {
            parked = Some(PadHolder {
                uav: v.state.sysid,
                swapping: false,
                parked: true,
            });
        }
    }
    claim.or(parked)
}

/// A UAV other than `uav` that [`occupies`] the pad, whatever its swap
/// says: the holder itself never descends onto another UAV (one that
/// failed its swap and flies its RTL back to the pad, one still climbing
/// out of it).
pub fn other_occupant<'a>(
    uav: u8,
    station: u8,
    pad_enu: [f64; 3],
    vehicles: impl IntoIterator<Item = PadUser<'a>>,
) -> Option<u8> {
    vehicles
        .into_iter()
        .find(|v| v.state.sysid != uav && occupies(v, station, pad_enu))
        .map(|v| v.state.sysid)
}

/// Packs of `station` booked and not yet gone from its reports: swaps on
/// their way in or being exchanged, relaunches toward it for a pack, and
/// recent hand-overs.
pub fn booked_packs<'a>(
    station: u8,
    execs: impl IntoIterator<Item = &'a VehicleExec>,
    handovers: &[Handover],
) -> u8 {
    let swaps = execs
        .into_iter()
        .filter(|ex| {
            ex.swap
                .as_ref()
                .is_some_and(|s| s.order().station == station && books_pack(s.phase()))
                || ex
                    .relaunch
                    .as_ref()
                    .is_some_and(|r| r.station == station && !r.wait_for_pack)
        })
        .count();
    let handed = handovers.iter().filter(|h| h.station == station).count();
    u8::try_from(swaps + handed).unwrap_or(u8::MAX)
}

/// Drops the hand-overs the station's report now shows (its count fell
/// below what it was at the landing) or that are older than
/// [`HANDOVER_LAG_MS`].
pub fn expire_handovers(
    now: Millis,
    handovers: &mut Vec<Handover>,
    station: impl Fn(u8) -> Option<StationState>,
) {
    handovers.retain(|h| {
        let shown = station(h.station).is_some_and(|s| s.charged < h.charged_before);
        !shown && now < h.at.saturating_add(HANDOVER_LAG_MS)
    });
}

/// What a UAV may do at one station now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PadAvailability {
    /// Nobody else holds the pad.
    pub pad_free: bool,
    /// Charged packs not booked by others.
    pub packs: u8,
    /// Another UAV's swap taken on from a plan, not yet left for the
    /// station (WaitPk), counts on this pad: a choice elsewhere that keeps
    /// the reserve leaves that plan standing.
    pub expected: bool,
}

impl PadAvailability {
    /// Free pad and a pack for this UAV: it may leave for the station.
    pub fn can_swap(self) -> bool {
        self.pad_free && self.packs > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pad_is_held_from_leaving_until_taken_off() {
        use SwapPhase::*;
        for p in [
            ToStation,
            Landing,
            Swapping,
            CheckMission,
            Uploading,
            Starting,
        ] {
            assert!(holds_pad(p), "{p:?}");
        }
        for p in [WaitPk, WaitPad, BackToPk, Restoring, Done, Failed] {
            assert!(!holds_pad(p), "{p:?}");
        }
        assert!(books_pack(Swapping) && !books_pack(CheckMission) && !books_pack(WaitPad));
    }

    /// A relaunch holds its pad and books its pack from the moment it is
    /// chosen, on the ground far from the pad: no other UAV takes either
    /// during the take-off.
    #[test]
    fn a_relaunch_holds_its_pad_and_books_a_pack_from_the_ground() {
        let mut s = VehicleState::unknown(3);
        s.landed_state = LANDED_ON_GROUND;
        s.local_enu_m = [500.0, 0.0, 0.0];
        let relaunch = |wait_for_pack| crate::core::relaunch::Relaunch {
            station: 201,
            wait_for_pack,
            predicted_soc: 0.3,
            climb_to_rel_m: 10.0,
            until: 1000,
            reason: String::new(),
        };
        let mut ex = VehicleExec::default();
        ex.relaunch = Some(relaunch(false));
        fn user<'a>(state: &'a VehicleState, exec: &'a VehicleExec) -> PadUser<'a> {
            PadUser {
                state,
                home_enu: None,
                exec,
            }
        }
        let pad = [0.0, 0.0, 0.0];
        let h = pad_holder(201, pad, [user(&s, &ex)]);
        assert_eq!(h.map(|h| (h.uav, h.parked)), Some((3, false)));
        assert_eq!(
            pad_holder(202, pad, [user(&s, &ex)]),
            None,
            "another station"
        );
        assert_eq!(booked_packs(201, [&ex], &[]), 1);
        assert_eq!(booked_packs(202, [&ex], &[]), 0);
        // Going to wait on the pad for a charge: the pad, no pack.
        ex.relaunch = Some(relaunch(true));
        assert!(pad_holder(201, pad, [user(&s, &ex)]).is_some());
        assert_eq!(booked_packs(201, [&ex], &[]), 0);
        ex.relaunch = None;
        assert_eq!(pad_holder(201, pad, [user(&s, &ex)]), None);
    }

    #[test]
    fn handovers_expire_when_shown_or_old() {
        let st = |charged| {
            let mut s = StationState::unknown(201);
            s.charged = charged;
            s
        };
        let h = Handover {
            station: 201,
            uav: 1,
            at: 1000,
            charged_before: 2,
        };
        let mut v = vec![h];
        expire_handovers(2000, &mut v, |_| Some(st(2)));
        assert_eq!(v.len(), 1, "the report still shows the pack");
        expire_handovers(2000, &mut v, |_| Some(st(1)));
        assert!(v.is_empty(), "the report shows it gone");
        let mut v = vec![h];
        expire_handovers(1000 + HANDOVER_LAG_MS, &mut v, |_| Some(st(2)));
        assert!(v.is_empty(), "expired");
    }
}

//! Station pads and packs as resources the bridge owns.
//!
//! A pad is held by exactly one UAV from the moment it leaves for the
//! station ([`SwapPhase::ToStation`]) until it has taken off again (the end
//! of [`SwapPhase::Starting`]), or by a UAV standing on it without a swap
//! (a failed swap, a landing by hand). A charged pack is booked with the
//! pad until the station has handed it over and its own report shows it
//! gone. Nothing here is stored apart from the executors: the holder of a
//! pad is derived from them each time, so a reservation can neither leak
//! nor be held twice.

use shared_types::ipc::{StationState, VehicleState};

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
    /// Standing there without a swap of the bridge's.
    pub parked: bool,
}

/// The holder of station `station`'s pad (`pad_enu` in the deployment's
/// local frame) among `vehicles`: a UAV whose swap there holds it
/// ([`holds_pad`]) first, else one standing on it (within
/// [`PAD_RADIUS_M`], on the ground) without such a swap.
pub fn pad_holder<'a>(
    station: u8,
    pad_enu: [f64; 3],
    vehicles: impl IntoIterator<Item = (&'a VehicleState, &'a VehicleExec)>,
) -> Option<PadHolder> {
    let mut parked = None;
    // A swap leaving at once holds the pad only if no swap under way does.
    let mut claim = None;
    for (v, ex) in vehicles {
        if let Some(s) = &ex.swap
            && s.order().station == station
            && s.holds_pad()
        {
            let holder = PadHolder {
                uav: v.sysid,
                swapping: s.phase() == SwapPhase::Swapping,
                parked: false,
            };
            if holds_pad(s.phase()) {
                return Some(holder);
            }
            claim = claim.or(Some(holder));
            continue;
        }
        let [e, n, _] = v.local_enu_m;
        if parked.is_none()
            && v.landed_state == LANDED_ON_GROUND
            && (e - pad_enu[0]).hypot(n - pad_enu[1]) <= PAD_RADIUS_M
        {
            parked = Some(PadHolder {
                uav: v.sysid,
                swapping: false,
                parked: true,
            });
        }
    }
    claim.or(parked)
}

/// Packs of `station` booked and not yet gone from its reports: swaps on
/// their way in or being exchanged, and recent hand-overs.
pub fn booked_packs<'a>(
    station: u8,
    execs: impl IntoIterator<Item = &'a VehicleExec>,
    handovers: &[Handover],
) -> u8 {
    let swaps = execs
        .into_iter()
        .filter_map(|ex| ex.swap.as_ref())
        .filter(|s| s.order().station == station && books_pack(s.phase()))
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

//! The swap-status payload: where each UAV's battery swap is, published by
//! the bridge on every phase change, so that monitors, loggers and station
//! controllers follow swaps without parsing the bridge's logs.

use iceoryx2::prelude::ZeroCopySend;

use super::Versioned;

/// Where a swap is. The bridge's executor moves through these in order
/// (see `bridge/README.md`, "Plan execution"); `Done` and `Failed` end it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SwapPhase {
    /// Taken on from a plan; the UAV flies its mission until Pk.
    WaitPk = 0,
    /// Left the mission at Pk, flying to the station's pad.
    ToStation = 1,
    /// Over the pad: landing, then disarming.
    Landing = 2,
    /// On the pad, disarmed: the station exchanges the battery.
    Swapping = 3,
    /// Fresh pack: checking the mission on board is still ours.
    CheckMission = 4,
    /// The vehicle lost its mission (power cycle): uploading our copy.
    Uploading = 5,
    /// MISSION_START at the resume item: arming, taking off.
    Starting = 6,
    /// Flying back to Pk.
    BackToPk = 7,
    /// At Pk again: replaying the DO_* state (camera trigger, speed).
    Restoring = 8,
    /// Back on its mission with a fresh battery.
    Done = 9,
    /// A step timed out or was refused; see the safe action.
    Failed = 10,
    /// At Pk (or where the swap left from), holding in the air: the
    /// station's pad is reserved by another UAV or it has no pack left for
    /// this one. Leaves for the pad once it is free, gives up (back to the
    /// mission, the reserve guard then decides) before the reserve.
    WaitPad = 11,
}

impl SwapPhase {
    /// Indexed by wire code.
    const ALL: [SwapPhase; 12] = [
        SwapPhase::WaitPk,
        SwapPhase::ToStation,
        SwapPhase::Landing,
        SwapPhase::Swapping,
        SwapPhase::CheckMission,
        SwapPhase::Uploading,
        SwapPhase::Starting,
        SwapPhase::BackToPk,
        SwapPhase::Restoring,
        SwapPhase::Done,
        SwapPhase::Failed,
        SwapPhase::WaitPad,
    ];

    /// The phase of a wire code; `None` for a code of a newer contract.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// Whether the UAV occupies its station's pad in this phase: from the
    /// landing until it has taken off again.
    pub fn on_pad(self) -> bool {
        matches!(
            self,
            SwapPhase::Landing
                | SwapPhase::Swapping
                | SwapPhase::CheckMission
                | SwapPhase::Uploading
                | SwapPhase::Starting
        )
    }

    /// Whether a swap in this phase holds its station's pad: from leaving
    /// for it until it has taken off again. (A swap that leaves at once,
    /// with no Pk, holds it from being taken on: [`SwapStatus::holds_pad`].)
    pub fn holds_pad(self) -> bool {
        self == SwapPhase::ToStation || self.on_pad()
    }

    /// [`SwapPhase::holds_pad`] for a swap with or without a Pk: one that
    /// leaves at once (no Pk: the reserve guard's, near its reserve) holds
    /// its pad from being taken on, waiting near it included (a planned
    /// swap reaching its Pk took the pad it was waiting for, and it had to
    /// land in a field).
    ///
    /// ```
    /// use shared_types::ipc::SwapPhase;
    /// assert!(SwapPhase::WaitPad.holds_pad_of(false), "the guard's, waiting near the pad");
    /// assert!(!SwapPhase::WaitPad.holds_pad_of(true), "a planned one waits its turn");
    /// assert!(SwapPhase::Landing.holds_pad_of(true) && !SwapPhase::Done.holds_pad_of(false));
    /// ```
    pub fn holds_pad_of(self, has_pk: bool) -> bool {
        self.holds_pad() || !has_pk && matches!(self, SwapPhase::WaitPk | SwapPhase::WaitPad)
    }

    /// Whether the vehicle has left its mission for this swap (a new plan
    /// no longer replaces it).
    pub fn is_started(self) -> bool {
        !matches!(self, SwapPhase::WaitPk)
    }

    /// Done or failed.
    pub fn is_final(self) -> bool {
        matches!(self, SwapPhase::Done | SwapPhase::Failed)
    }
}

/// What was done to keep the vehicle safe after a failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SafeAction {
    /// No failure (yet).
    None = 0,
    /// The vehicle never left its mission.
    ContinueMission = 1,
    /// NAV_RETURN_TO_LAUNCH sent (the vehicle was airborne).
    ReturnToLaunch = 2,
    /// NAV_LAND sent: it lands where it is.
    LandInPlace = 3,
    /// AUTO.LOITER set: it holds position for the operator.
    HoldInAir = 4,
    /// Landed: nothing sent, it stays on the ground, disarmed.
    HoldOnGround = 5,
    /// Sent to the nearest station with a free pad (and a charged pack
    /// when one is reachable) without a plan: the bridge's own decision.
    DivertToStation = 6,
}

impl SafeAction {
    /// Indexed by wire code.
    const ALL: [SafeAction; 7] = [
        SafeAction::None,
        SafeAction::ContinueMission,
        SafeAction::ReturnToLaunch,
        SafeAction::LandInPlace,
        SafeAction::HoldInAir,
        SafeAction::HoldOnGround,
        SafeAction::DivertToStation,
    ];

    /// The action of a wire code; `None` for a code of a newer contract.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }
}

/// One UAV's swap, as of its last phase change. All UAVs share one
/// service, told apart by `uav`; a swap is (`uav`, `plan_id`, `pk_seq`).
///
/// Same rules as [`VehicleState`](super::VehicleState): ordered by
/// alignment, no hidden padding, `schema_version` first, version in the
/// type name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("droneport::SwapStatus::v1")]
#[repr(C)]
pub struct SwapStatus {
    /// Always [`SwapStatus::SCHEMA_VERSION`] when written by a current publisher.
    pub schema_version: u16,
    /// MAVLink system id of the UAV; 0 (no UAV, `station` 0): a plan the
    /// bridge refused whole, `reason` says why.
    pub uav: u8,
    /// MAVLink system id of the station.
    pub station: u8,
    /// [`SwapPhase`] code.
    pub phase: u8,
    /// [`SafeAction`] code: what a failure did, 0 while none.
    pub safe_action: u8,
    /// 1 when `pk_seq` is set; 0 for a swap that leaves at once (P0).
    pub has_pk: u8,
    /// Explicit padding, always 0.
    pub _pad0: u8,
    /// Mission seq of Pk, the waypoint after which the UAV leaves.
    pub pk_seq: u16,
    /// Mission seq the UAV resumes at (Pk, or its current item for P0).
    pub resume_seq: u16,
    /// Explicit padding, always 0.
    pub _pad1: u32,
    /// Publisher's monotonic clock at the phase change, in µs (the same
    /// clock as the bridge's `VehicleState::stamp_us`).
    pub stamp_us: u64,
    /// The plan the swap was taken from (`PlanMsg::plan_id`).
    pub plan_id: u64,
    /// The bridge's state counter at the change (`VehicleState::state_version`).
    pub state_version: u64,
    /// Why it failed, UTF-8, NUL-padded (cut at a character boundary);
    /// empty unless `phase` is `Failed`.
    pub reason: [u8; 64],
}

impl SwapStatus {
    /// Byte size of the layout; changes only with a schema version bump.
    pub const SIZE: usize = 104;

    /// A swap of `uav` at `station` taken from plan `plan_id`, waiting for Pk.
    pub fn new(uav: u8, station: u8, plan_id: u64, pk_seq: Option<u16>) -> Self {
        Self {
            schema_version: Self::SCHEMA_VERSION,
            uav,
            station,
            phase: SwapPhase::WaitPk as u8,
            safe_action: SafeAction::None as u8,
            has_pk: u8::from(pk_seq.is_some()),
            _pad0: 0,
            pk_seq: pk_seq.unwrap_or(0),
            resume_seq: pk_seq.unwrap_or(0),
            _pad1: 0,
            stamp_us: 0,
            plan_id,
            state_version: 0,
            reason: [0; 64],
        }
    }

    /// Whether this swap holds its station's pad: [`SwapPhase::holds_pad`],
    /// or taken on to leave at once (no Pk: the reserve guard's), which
    /// two guard decisions in one pass must not both count as free.
    pub fn holds_pad(&self) -> bool {
        self.phase()
            .is_some_and(|p| p.holds_pad_of(self.has_pk != 0))
    }

    /// The phase; `None` for a code this process does not know.
    pub fn phase(&self) -> Option<SwapPhase> {
        SwapPhase::from_code(self.phase)
    }

    /// The safe action; `None` for a code this process does not know.
    pub fn safe_action(&self) -> Option<SafeAction> {
        SafeAction::from_code(self.safe_action)
    }

    /// Pk's mission seq, if the swap has one.
    pub fn pk(&self) -> Option<u16> {
        (self.has_pk != 0).then_some(self.pk_seq)
    }

    /// Stores `reason`, cut to 64 bytes at a character boundary.
    pub fn set_reason(&mut self, reason: &str) {
        let mut n = reason.len().min(self.reason.len());
        while !reason.is_char_boundary(n) {
            n -= 1;
        }
        self.reason = [0; 64];
        self.reason[..n].copy_from_slice(&reason.as_bytes()[..n]);
    }

    /// The failure reason (the valid UTF-8 up to the first NUL).
    pub fn reason(&self) -> &str {
        let end = self
            .reason
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.reason.len());
        match std::str::from_utf8(&self.reason[..end]) {
            Ok(s) => s,
            Err(e) => std::str::from_utf8(&self.reason[..e.valid_up_to()]).unwrap_or_default(),
        }
    }
}

impl Versioned for SwapStatus {
    const SCHEMA_VERSION: u16 = 1;
    const NAME: &'static str = "SwapStatus";
    fn schema_version(&self) -> u16 {
        self.schema_version
    }
}

const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<SwapStatus>() == SwapStatus::SIZE);
    assert!(align_of::<SwapStatus>() == 8);
    assert!(offset_of!(SwapStatus, schema_version) == 0);
    assert!(offset_of!(SwapStatus, uav) == 2);
    assert!(offset_of!(SwapStatus, station) == 3);
    assert!(offset_of!(SwapStatus, phase) == 4);
    assert!(offset_of!(SwapStatus, safe_action) == 5);
    assert!(offset_of!(SwapStatus, has_pk) == 6);
    assert!(offset_of!(SwapStatus, pk_seq) == 8);
    assert!(offset_of!(SwapStatus, resume_seq) == 10);
    assert!(offset_of!(SwapStatus, stamp_us) == 16);
    assert!(offset_of!(SwapStatus, plan_id) == 24);
    assert!(offset_of!(SwapStatus, state_version) == 32);
    assert!(offset_of!(SwapStatus, reason) == 40);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_codes_are_none() {
        for (i, p) in SwapPhase::ALL.iter().enumerate() {
            assert_eq!(*p as u8 as usize, i);
            assert_eq!(SwapPhase::from_code(i as u8), Some(*p));
        }
        assert_eq!(SwapPhase::from_code(12), None);
        for (i, a) in SafeAction::ALL.iter().enumerate() {
            assert_eq!(SafeAction::from_code(i as u8), Some(*a));
        }
        assert_eq!(SafeAction::from_code(7), None);
    }

    #[test]
    fn reason_is_cut_at_a_char_boundary() {
        let mut s = SwapStatus::new(1, 201, 7, Some(3));
        assert_eq!((s.pk(), s.reason()), (Some(3), ""));
        s.set_reason("timed out in ToStation");
        assert_eq!(s.reason(), "timed out in ToStation");
        let long = "é".repeat(40); // 80 bytes
        s.set_reason(&long);
        assert_eq!(s.reason(), "é".repeat(32));
        s.reason[0] = 0xff;
        assert_eq!(s.reason(), "", "invalid UTF-8 reads as nothing");
        assert_eq!(SwapStatus::new(1, 201, 7, None).pk(), None);
    }
}

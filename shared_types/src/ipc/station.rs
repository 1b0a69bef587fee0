//! The station-state payload: one sample per station per publish, all
//! stations on one service, told apart by `sysid`.

use iceoryx2::prelude::ZeroCopySend;

use super::Versioned;

/// Latest known state of one battery-swap station.
///
/// Same rules as [`VehicleState`](super::VehicleState): ordered by
/// alignment, no hidden padding, `schema_version` first, version in the
/// type name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("droneport::StationState::v1")]
#[repr(C)]
pub struct StationState {
    /// Always [`StationState::SCHEMA_VERSION`] when written by a current publisher.
    pub schema_version: u16,
    /// MAVLink system id (= station id of the scenario).
    pub sysid: u8,
    /// Number of battery slots the station has (at most [`StationState::MAX_SLOTS`]).
    pub slots: u8,
    /// Batteries above the station's charged threshold, ready to swap in.
    pub charged: u8,
    /// 1 while the station cannot accept a landing (swap, maintenance), else 0.
    pub busy: u8,
    /// 1 while a swap is being performed, else 0.
    pub swap_in_progress: u8,
    /// sysid of the UAV being served, 0 when none.
    pub swap_uav: u8,
    /// Publisher's monotonic clock when this sample was assembled, in µs.
    pub stamp_us: u64,
    /// Bumps on every material change; the bridge's shared counter (see
    /// `VehicleState::state_version`).
    pub state_version: u64,
    /// Charge of the battery in each slot, percent 0..=100;
    /// [`StationState::EMPTY_SLOT`] for an empty slot; entries at and past
    /// `slots` are `EMPTY_SLOT` too.
    pub slot_charge_pct: [u8; 16],
}

impl StationState {
    /// Byte size of the layout; changes only with a schema version bump.
    pub const SIZE: usize = 40;
    /// Capacity of `slot_charge_pct`.
    pub const MAX_SLOTS: usize = 16;
    /// `slot_charge_pct` value of a slot without a battery.
    pub const EMPTY_SLOT: u8 = 255;

    /// A station with no slots known yet.
    pub fn unknown(sysid: u8) -> Self {
        Self {
            schema_version: Self::SCHEMA_VERSION,
            sysid,
            slots: 0,
            charged: 0,
            busy: 0,
            swap_in_progress: 0,
            swap_uav: 0,
            stamp_us: 0,
            state_version: 0,
            slot_charge_pct: [Self::EMPTY_SLOT; 16],
        }
    }

    /// Charges of the occupied slots among the first `slots`, percent.
    pub fn batteries(&self) -> impl Iterator<Item = u8> + '_ {
        let n = usize::from(self.slots).min(Self::MAX_SLOTS);
        self.slot_charge_pct[..n]
            .iter()
            .copied()
            .filter(|&c| c != Self::EMPTY_SLOT)
    }
}

impl Versioned for StationState {
    const SCHEMA_VERSION: u16 = 1;
    const NAME: &'static str = "StationState";
    fn schema_version(&self) -> u16 {
        self.schema_version
    }
}

const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<StationState>() == StationState::SIZE);
    assert!(align_of::<StationState>() == 8);
    assert!(offset_of!(StationState, schema_version) == 0);
    assert!(offset_of!(StationState, sysid) == 2);
    assert!(offset_of!(StationState, slots) == 3);
    assert!(offset_of!(StationState, charged) == 4);
    assert!(offset_of!(StationState, busy) == 5);
    assert!(offset_of!(StationState, swap_in_progress) == 6);
    assert!(offset_of!(StationState, swap_uav) == 7);
    assert!(offset_of!(StationState, stamp_us) == 8);
    assert!(offset_of!(StationState, state_version) == 16);
    assert!(offset_of!(StationState, slot_charge_pct) == 24);
};

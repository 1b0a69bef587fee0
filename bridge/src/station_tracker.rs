//! What the bridge knows about one Droneport station, sans IO: the charge
//! of each battery slot from the station's BATTERY_STATUS (one per slot,
//! `battery_function` = slot + 1, `battery_remaining` = %), with a slot
//! counting as empty after [`SLOT_TIMEOUT_MS`] without its message.

use shared_types::ipc::StationState;

use crate::StateCounter;
use crate::link::{BatteryReport, Frame};
use crate::protocol::Millis;

/// A slot without a report for this long holds no battery.
pub const SLOT_TIMEOUT_MS: Millis = 1500;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Slot {
    pct: u8,
    at: Millis,
}

/// One station's slots.
#[derive(Debug)]
pub struct StationTracker {
    sysid: u8,
    charged_pct: u8,
    slots: [Option<Slot>; StationState::MAX_SLOTS],
    state: StationState,
    material: bool,
    seen: bool,
}

impl StationTracker {
    /// Station `sysid`; batteries at `charged_pct` % or more count as charged.
    pub fn new(sysid: u8, charged_pct: u8) -> Self {
        StationTracker {
            sysid,
            charged_pct,
            slots: [None; StationState::MAX_SLOTS],
            state: StationState::unknown(sysid),
            material: true,
            seen: false,
        }
    }

    pub fn sysid(&self) -> u8 {
        self.sysid
    }

    /// Whether any frame has arrived from the station.
    pub fn is_seen(&self) -> bool {
        self.seen
    }

    /// Whether the state changed materially since it was last read.
    pub fn has_material_change(&self) -> bool {
        self.material
    }

    /// Feeds one frame; frames of other systems are ignored.
    pub fn on_frame(&mut self, now: Millis, frame: &Frame) {
        if frame.header.system_id != u32::from(self.sysid) {
            return;
        }
        if !self.seen {
            self.seen = true;
            tracing::info!(sysid = self.sysid, "station seen");
        }
        if let Some(b) = &frame.battery {
            self.on_battery(now, b);
        }
    }

    /// One slot report.
    pub fn on_battery(&mut self, now: Millis, b: &BatteryReport) {
        // battery_function = slot + 1; a station that leaves it 0 numbers
        // its slots by battery id.
        let slot = if b.function_raw > 0 {
            usize::from(b.function_raw - 1)
        } else {
            usize::from(b.id)
        };
        if slot >= StationState::MAX_SLOTS {
            tracing::debug!(
                sysid = self.sysid,
                slot,
                "slot beyond {}",
                StationState::MAX_SLOTS
            );
            return;
        }
        let pct = if b.remaining_pct < 0 {
            // Unknown charge: a battery is there, but not one to rely on.
            0
        } else {
            b.remaining_pct.min(100) as u8
        };
        self.slots[slot] = Some(Slot { pct, at: now });
        self.update();
    }

    /// Empties slots that went silent.
    pub fn on_tick(&mut self, now: Millis) {
        let mut changed = false;
        for (i, s) in self.slots.iter_mut().enumerate() {
            if let Some(slot) = s
                && slot.pct != StationState::EMPTY_SLOT
                && now.saturating_sub(slot.at) > SLOT_TIMEOUT_MS
            {
                tracing::debug!(sysid = self.sysid, slot = i, "slot silent: empty");
                slot.pct = StationState::EMPTY_SLOT;
                changed = true;
            }
        }
        if changed {
            self.update();
        }
    }

    /// Who is on the pad, as the bridge's own swap executors know it (a
    /// Droneport station reports only its slots): `uav` landing, swapping
    /// or taking off there (`None`: pad free), and whether the battery
    /// exchange itself is under way.
    pub fn set_pad_use(&mut self, uav: Option<u8>, swapping: bool) {
        let busy = u8::from(uav.is_some());
        let swap = u8::from(uav.is_some() && swapping);
        let who = uav.unwrap_or(0);
        if (
            self.state.busy,
            self.state.swap_in_progress,
            self.state.swap_uav,
        ) != (busy, swap, who)
        {
            self.state.busy = busy;
            self.state.swap_in_progress = swap;
            self.state.swap_uav = who;
            self.material = true;
        }
    }

    /// The state as last assembled (no new version taken).
    pub fn current(&self) -> &StationState {
        &self.state
    }

    /// The state to publish at `now`; takes a new version from `counter`
    /// if it changed materially since the last call.
    pub fn state(&mut self, now: Millis, counter: &mut StateCounter) -> StationState {
        self.on_tick(now);
        if self.material {
            self.state.state_version = counter.bump();
            self.material = false;
        }
        self.state.stamp_us = now.saturating_mul(1000);
        self.state
    }

    fn update(&mut self) {
        let mut next = self.state;
        // A slot once reported stays a slot (empty or not).
        next.slots = self
            .slots
            .iter()
            .rposition(Option::is_some)
            .map_or(0, |i| i as u8 + 1);
        next.slot_charge_pct = [StationState::EMPTY_SLOT; StationState::MAX_SLOTS];
        for (dst, s) in next.slot_charge_pct.iter_mut().zip(&self.slots) {
            if let Some(s) = s {
                *dst = s.pct;
            }
        }
        next.charged = next.batteries().filter(|&c| c >= self.charged_pct).count() as u8;
        if next.slots != self.state.slots
            || next.charged != self.state.charged
            || next.slot_charge_pct != self.state.slot_charge_pct
        {
            self.material = true;
        }
        self.state = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pad_use_is_published_and_material() {
        let mut st = StationTracker::new(201, 95);
        let mut counter = StateCounter::default();
        let v0 = st.state(0, &mut counter).state_version;
        st.set_pad_use(Some(3), false);
        assert!(st.has_material_change());
        let s = st.state(10, &mut counter);
        assert_eq!((s.busy, s.swap_in_progress, s.swap_uav), (1, 0, 3));
        assert!(s.state_version > v0);
        st.set_pad_use(Some(3), false);
        assert!(!st.has_material_change(), "no change, no new version");
        st.set_pad_use(Some(3), true);
        let s = st.state(20, &mut counter);
        assert_eq!((s.busy, s.swap_in_progress, s.swap_uav), (1, 1, 3));
        st.set_pad_use(None, true);
        let s = st.state(30, &mut counter);
        assert_eq!((s.busy, s.swap_in_progress, s.swap_uav), (0, 0, 0));
    }

    fn report(slot: u8, pct: i8) -> BatteryReport {
        BatteryReport {
            id: slot,
            function_raw: slot + 1,
            remaining_pct: pct,
            voltages_mv: [u16::MAX; 10],
        }
    }

    #[test]
    fn slots_charge_and_version() {
        let mut counter = StateCounter::default();
        let mut st = StationTracker::new(
            201,
            droneport_model::deployment::BridgeConfig::default().charged_pct,
        );
        let s0 = st.state(0, &mut counter);
        assert_eq!((s0.slots, s0.charged, s0.state_version), (0, 0, 1));
        for (slot, pct) in [(0, 100), (1, 96), (2, 40), (5, 95)] {
            st.on_battery(10, &report(slot, pct));
        }
        assert!(st.has_material_change());
        let s = st.state(20, &mut counter);
        assert_eq!(s.slots, 6);
        assert_eq!(s.charged, 3);
        assert_eq!(&s.slot_charge_pct[..7], &[100, 96, 40, 255, 255, 95, 255]);
        assert_eq!(s.state_version, 2);
        // The same reports again: no new version.
        for (slot, pct) in [(0, 100), (1, 96), (2, 40), (5, 95)] {
            st.on_battery(900, &report(slot, pct));
        }
        assert!(!st.has_material_change());
        assert_eq!(st.state(1000, &mut counter).state_version, 2);
        // A charging battery crosses the threshold.
        st.on_battery(1000, &report(2, 95));
        let s = st.state(1000, &mut counter);
        assert_eq!((s.charged, s.state_version), (4, 3));
    }

    #[test]
    fn silent_slot_is_empty() {
        let mut counter = StateCounter::default();
        let mut st = StationTracker::new(202, 90);
        st.on_battery(0, &report(0, 100));
        st.on_battery(0, &report(1, 100));
        st.state(0, &mut counter);
        st.on_battery(1400, &report(0, 100));
        st.on_tick(1500);
        assert!(!st.has_material_change());
        st.on_tick(1501);
        assert!(st.has_material_change());
        let s = st.state(1501, &mut counter);
        assert_eq!(s.slots, 2);
        assert_eq!(s.charged, 1);
        assert_eq!(&s.slot_charge_pct[..2], &[100, StationState::EMPTY_SLOT]);
        // The battery comes back.
        st.on_battery(2000, &report(1, 99));
        assert_eq!(st.state(2000, &mut counter).charged, 2);
    }

    #[test]
    fn slot_from_id_when_function_is_zero_and_frames_of_others_ignored() {
        let mut st = StationTracker::new(201, 95);
        let mut b = report(3, 100);
        b.function_raw = 0;
        st.on_battery(0, &b);
        let mut counter = StateCounter::default();
        assert_eq!(st.state(0, &mut counter).slots, 4);
        // Slots beyond 16 are ignored, not a panic.
        st.on_battery(0, &report(40, 100));
        assert_eq!(st.state(0, &mut counter).slots, 4);
        let frames = crate::link::decode_datagram(&crate::link::encode(
            202,
            1,
            0,
            &mavlink::dialects::common::MavMessage::HEARTBEAT(Default::default()),
        ));
        st.on_frame(10, &frames[0]);
        assert!(!st.is_seen());
    }
}

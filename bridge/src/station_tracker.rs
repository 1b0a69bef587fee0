//! What the bridge knows about one Droneport station, sans IO: the charge
//! of each battery slot from the station's BATTERY_STATUS (one per slot,
//! `battery_function` = slot + 1, `battery_remaining` = %), with a slot
//! counting as empty after [`SLOT_TIMEOUT_MS`] without its message. Each
//! report passes the plausibility gate first ([`Limits::slot`]): a charge
//! out of range, a pack leaving a slot while no UAV is on the pad, or a
//! charge rising faster than a charger are dropped and logged (the slot
//! then goes silent and empty until a believable report comes).

use shared_types::ipc::StationState;

use crate::StateCounter;
use crate::link::{BatteryReport, Frame};
use crate::plausibility::{Limits, RejectLog, Rejection, Rejections, SlotSample, Source};
use crate::protocol::Millis;

/// A slot without a report for this long holds no battery.
pub const SLOT_TIMEOUT_MS: Millis = 1500;

type Slot = SlotSample;

/// One station's slots.
#[derive(Debug)]
pub struct StationTracker {
    sysid: u8,
    charged_pct: u8,
    slots: [Option<Slot>; StationState::MAX_SLOTS],
    state: StationState,
    material: bool,
    seen: bool,
    limits: Limits,
    rejected: RejectLog,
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
            limits: Limits::around([0.0, 0.0, 0.0]),
            rejected: RejectLog::default(),
        }
    }

    /// The same tracker checking slot reports against `limits` (the
    /// deployment's, with its time scale) instead of the defaults.
    pub fn with_limits(mut self, limits: Limits) -> Self {
        self.limits = limits;
        self
    }

    /// Slot reports dropped as implausible so far.
    pub fn rejections(&self) -> &Rejections {
        self.rejected.counts()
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
            // A refusal is counted and logged there.
            let _ = self.on_battery(now, b);
        }
    }

    /// One slot report; an implausible one is dropped, counted and
    /// logged (returned as the error), changing nothing.
    pub fn on_battery(&mut self, now: Millis, b: &BatteryReport) -> Result<(), Rejection> {
        // battery_function = slot + 1; a station that leaves it 0 numbers
        // its slots by battery id.
        let slot = if b.function_raw > 0 {
            usize::from(b.function_raw - 1)
        } else {
            usize::from(b.id)
        };
        // The slot's live sample (a silent one is empty: anything goes).
        let last = self
            .slots
            .get(slot)
            .copied()
            .flatten()
            .filter(|s| s.pct != StationState::EMPTY_SLOT);
        // Unknown charge (-1) believed as 0: a battery is there, but not
        // one to rely on.
        let checked = self.limits.slot(
            now,
            slot,
            StationState::MAX_SLOTS,
            b.remaining_pct,
            last,
            self.state.busy != 0,
        );
        let pct = match checked {
            Ok(pct) => pct,
            Err(r) => {
                self.rejected.record(now, Source::Station(self.sysid), &r);
                return Err(r);
            }
        };
        self.slots[slot] = Some(Slot { pct, at: now });
        self.update();
        Ok(())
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
    use crate::plausibility::Field;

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
            st.on_battery(10, &report(slot, pct)).unwrap();
        }
        assert!(st.has_material_change());
        let s = st.state(20, &mut counter);
        assert_eq!(s.slots, 6);
        assert_eq!(s.charged, 3);
        assert_eq!(&s.slot_charge_pct[..7], &[100, 96, 40, 255, 255, 95, 255]);
        assert_eq!(s.state_version, 2);
        // The same reports again: no new version.
        for (slot, pct) in [(0, 100), (1, 96), (2, 40), (5, 95)] {
            st.on_battery(900, &report(slot, pct)).unwrap();
        }
        assert!(!st.has_material_change());
        assert_eq!(st.state(1000, &mut counter).state_version, 2);
        // A charging battery crosses the threshold at a charger's pace (40
        // to 95 % in 100 ms is no charger: dropped, nothing changes).
        st.on_battery(1000, &report(2, 95)).unwrap_err();
        assert!(!st.has_material_change());
        let (mut t, mut pct) = (900, 40);
        while pct < 95 {
            t += 1000;
            pct = (pct + 3).min(95);
            for (slot, pct) in [(0, 100), (1, 96), (5, 95)] {
                st.on_battery(t, &report(slot, pct)).unwrap();
            }
            st.on_battery(t, &report(2, pct)).unwrap();
        }
        let s = st.state(t, &mut counter);
        assert_eq!(s.charged, 4);
        assert_eq!(s.state_version, 3);
    }

    #[test]
    fn implausible_slot_reports_are_dropped_and_a_pack_leaves_only_with_a_uav_on_the_pad() {
        let mut counter = StateCounter::default();
        let mut st = StationTracker::new(201, 95);
        st.on_battery(0, &report(0, 100)).unwrap();
        st.on_battery(0, &report(1, 100)).unwrap();
        st.on_battery(0, &report(2, -1)).unwrap();
        let s = st.state(0, &mut counter);
        assert_eq!(&s.slot_charge_pct[..3], &[100, 100, 0], "-1: unknown, 0");
        // Out of range: dropped (it was clamped to 100 before).
        let r = st.on_battery(100, &report(1, 120)).unwrap_err();
        assert_eq!((r.field, r.value), (Field::SlotCharge, 120.0));
        st.on_battery(100, &report(1, -7)).unwrap_err();
        // Spoofed slots at 0 % while no UAV is on the pad: dropped.
        let r = st.on_battery(200, &report(0, 0)).unwrap_err();
        assert!(r.reason.contains("no UAV on the pad"), "{}", r.reason);
        st.on_battery(300, &report(1, 0)).unwrap_err();
        assert!(!st.has_material_change());
        let s = st.state(300, &mut counter);
        assert_eq!(&s.slot_charge_pct[..2], &[100, 100]);
        assert_eq!(s.charged, 2);
        assert_eq!(st.rejections().get(Field::SlotCharge), 4);
        // A UAV on the pad: the swap takes a pack, its slot drops.
        st.set_pad_use(Some(3), true);
        st.on_battery(400, &report(0, 30)).unwrap();
        assert_eq!(st.state(400, &mut counter).charged, 1);
    }

    #[test]
    fn silent_slot_is_empty() {
        let mut counter = StateCounter::default();
        let mut st = StationTracker::new(202, 90);
        st.on_battery(0, &report(0, 100)).unwrap();
        st.on_battery(0, &report(1, 100)).unwrap();
        st.state(0, &mut counter);
        st.on_battery(1400, &report(0, 100)).unwrap();
        st.on_tick(1500);
        assert!(!st.has_material_change());
        st.on_tick(1501);
        assert!(st.has_material_change());
        let s = st.state(1501, &mut counter);
        assert_eq!(s.slots, 2);
        assert_eq!(s.charged, 1);
        assert_eq!(&s.slot_charge_pct[..2], &[100, StationState::EMPTY_SLOT]);
        // The battery comes back.
        st.on_battery(2000, &report(1, 99)).unwrap();
        assert_eq!(st.state(2000, &mut counter).charged, 2);
    }

    #[test]
    fn slot_from_id_when_function_is_zero_and_frames_of_others_ignored() {
        let mut st = StationTracker::new(201, 95);
        let mut b = report(3, 100);
        b.function_raw = 0;
        st.on_battery(0, &b).unwrap();
        let mut counter = StateCounter::default();
        assert_eq!(st.state(0, &mut counter).slots, 4);
        // Slots beyond 16 are ignored, not a panic.
        st.on_battery(0, &report(40, 100)).unwrap_err();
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

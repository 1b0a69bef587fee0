//! Packs that will be charged before anyone can use them.
//!
//! A station charges what it takes out, but the planning model counts
//! packs, not charge over time. Late in a run that made fleets look
//! infeasible ("5 swaps needed, 4 charged") while packs stood charging.
//! The deployment knows no charge rate, so each station's is learned from
//! its own slot reports (a slot's percent rising), and a pack is counted
//! as charged when it reaches the charged threshold before the earliest
//! moment any UAV could land at the station: every swap there happens
//! after that, so the count stays one the plan can rely on. Packs taken
//! out by swaps the plan itself makes are never counted (the plan does
//! not know when they come in).

use std::collections::BTreeMap;

use shared_types::ipc::StationState;

/// A rise shorter than this is no evidence of a charger (percent).
pub const MIN_RISE_PCT: u8 = 3;

/// Nor one over less than this (seconds of the station's clock, scaled).
pub const MIN_RISE_S: f64 = 5.0;

/// One slot's rise since its pack came in (or its charge last fell).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rise {
    from_pct: u8,
    from_us: u64,
    pct: u8,
    us: u64,
}

/// A station's slots as seen rising, and the slowest charge rate seen.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct ChargeTrack {
    slots: BTreeMap<usize, Rise>,
    /// Percent per second: the slowest rise with enough evidence.
    rate: Option<f64>,
}

impl ChargeTrack {
    /// Takes the station's report; `scale`: seconds per second of its
    /// `stamp_us` (a simulator's speed-up).
    pub(super) fn update(&mut self, s: &StationState, scale: f64) {
        let n = usize::from(s.slots).min(StationState::MAX_SLOTS);
        for (i, &pct) in s.slot_charge_pct.iter().enumerate() {
            if i >= n || pct == StationState::EMPTY_SLOT || pct > 100 {
                self.slots.remove(&i);
                continue;
            }
            let fresh = Rise {
                from_pct: pct,
                from_us: s.stamp_us,
                pct,
                us: s.stamp_us,
            };
            let r = self.slots.entry(i).or_insert(fresh);
            if pct < r.pct || s.stamp_us < r.us {
                *r = fresh; // another pack, or a clock that went back
                continue;
            }
            if pct == r.pct {
                continue;
            }
            r.pct = pct;
            r.us = s.stamp_us;
            let span = (r.us - r.from_us) as f64 / 1e6 * scale;
            if r.pct - r.from_pct >= MIN_RISE_PCT && span >= MIN_RISE_S {
                let rate = f64::from(r.pct - r.from_pct) / span;
                self.rate = Some(self.rate.map_or(rate, |x| x.min(rate)));
            }
        }
    }

    /// Slowest charge rate seen (percent per second).
    pub(super) fn rate(&self) -> Option<f64> {
        self.rate
    }

    /// Packs under `charged_pct` now that reach it within `within_s`
    /// seconds at the slowest rate seen (none while no rate is known).
    pub(super) fn charged_within(&self, charged_pct: u8, within_s: f64) -> u8 {
        let Some(rate) = self.rate.filter(|r| *r > 0.0) else {
            return 0;
        };
        let n = self
            .slots
            .values()
            .filter(|r| r.pct < charged_pct)
            .filter(|r| f64::from(charged_pct - r.pct) / rate <= within_s)
            .count();
        u8::try_from(n).unwrap_or(u8::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(stamp_s: f64, slots: &[u8]) -> StationState {
        let mut s = StationState::unknown(201);
        s.slots = slots.len() as u8;
        s.slot_charge_pct[..slots.len()].copy_from_slice(slots);
        s.stamp_us = (stamp_s * 1e6) as u64;
        s
    }

    #[test]
    fn a_pack_is_counted_once_it_charges_before_the_first_landing() {
        let mut t = ChargeTrack::default();
        t.update(&report(0.0, &[100, 40]), 1.0);
        assert_eq!(t.rate(), None, "one sample is no rate");
        assert_eq!(t.charged_within(95, 1e9), 0);
        // 40 -> 50 % in 20 s: 0.5 %/s; 45 % left to 95: 90 s.
        t.update(&report(10.0, &[100, 45]), 1.0);
        t.update(&report(20.0, &[100, 50]), 1.0);
        assert!((t.rate().unwrap() - 0.5).abs() < 1e-9);
        assert_eq!(t.charged_within(95, 89.0), 0);
        assert_eq!(t.charged_within(95, 90.0), 1);
        // The full one is charged already, not "soon".
        assert_eq!(t.charged_within(95, 1e9), 1);
    }

    #[test]
    fn a_new_pack_restarts_its_slot_and_the_slowest_rate_stands() {
        let mut t = ChargeTrack::default();
        t.update(&report(0.0, &[40]), 2.0);
        // 10 % in 5 s of stamps at 2x: 10 simulated s, 1 %/s.
        t.update(&report(5.0, &[50]), 2.0);
        assert!((t.rate().unwrap() - 1.0).abs() < 1e-9);
        // A swap put a depleted pack in: the rise starts again from 20 %.
        t.update(&report(6.0, &[20]), 2.0);
        assert_eq!(t.charged_within(95, 74.0), 0);
        assert_eq!(t.charged_within(95, 75.0), 1);
        // A slower rise seen later lowers the rate: 0.5 %/s.
        t.update(&report(16.0, &[30]), 2.0);
        assert!((t.rate().unwrap() - 0.5).abs() < 1e-9);
        // Emptied slot: nothing to count.
        t.update(&report(17.0, &[StationState::EMPTY_SLOT]), 2.0);
        assert_eq!(t.charged_within(95, 1e9), 0);
    }

    #[test]
    fn small_or_quick_rises_are_no_evidence() {
        let mut t = ChargeTrack::default();
        t.update(&report(0.0, &[40]), 1.0);
        t.update(&report(60.0, &[42]), 1.0); // 2 %: too little
        t.update(&report(61.0, &[47]), 1.0); // 7 % rise over 61 s: counts
        assert!((t.rate().unwrap() - 7.0 / 61.0).abs() < 1e-9);
        let mut q = ChargeTrack::default();
        q.update(&report(0.0, &[40]), 1.0);
        q.update(&report(2.0, &[60]), 1.0); // 20 % in 2 s: too short
        assert_eq!(q.rate(), None);
    }
}

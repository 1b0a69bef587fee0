//! Windows and batteries given out, per station: a sorted book, so that a
//! clash check is a binary search, not a pass over every window given out.

use crate::model::TIME_EPS;

#[derive(Debug, Default)]
pub(super) struct Book {
    /// Per station: blocking windows by start, each with its UAV index.
    windows: Vec<Vec<([f64; 2], u32)>>,
    /// Per station: swaps booked.
    used: Vec<u32>,
}

impl Book {
    pub(super) fn new(stations: usize) -> Book {
        Book {
            windows: vec![Vec::new(); stations],
            used: vec![0; stations],
        }
    }

    /// Whether `win` clashes with no booked window of station `s`.
    pub(super) fn free(&self, s: usize, win: [f64; 2]) -> bool {
        let w = &self.windows[s];
        let p = w.partition_point(|x| x.0[0] < win[0]);
        let clash = |x: &([f64; 2], u32)| x.0[0] < win[1] - TIME_EPS && win[0] < x.0[1] - TIME_EPS;
        // Booked windows never overlap, so only the neighbours can clash.
        !(p > 0 && clash(&w[p - 1]) || w.get(p).is_some_and(clash))
    }

    pub(super) fn book(&mut self, s: usize, win: [f64; 2], uav: u32) {
        let w = &mut self.windows[s];
        let p = w.partition_point(|x| x.0[0] < win[0]);
        w.insert(p, (win, uav));
        self.used[s] += 1;
    }

    pub(super) fn unbook(&mut self, s: usize, win: [f64; 2], uav: u32) {
        let w = &mut self.windows[s];
        if let Some(p) = w.iter().position(|x| x.1 == uav && x.0 == win) {
            w.remove(p);
            self.used[s] -= 1;
        }
    }

    /// Station time `win` would leave unusable at station `s`: the gaps to
    /// its booked neighbours shorter than `len` (one more window).
    pub(super) fn waste(&self, s: usize, win: [f64; 2], len: f64) -> f64 {
        let w = &self.windows[s];
        let p = w.partition_point(|x| x.0[0] < win[0]);
        let lost = |g: f64| if g > TIME_EPS && g < len { g } else { 0.0 };
        let before = if p > 0 {
            lost(win[0] - w[p - 1].0[1])
        } else {
            0.0
        };
        let after = w.get(p).map_or(0.0, |x| lost(x.0[0] - win[1]));
        before + after
    }

    /// Swaps booked at station `s`.
    pub(super) fn used(&self, s: usize) -> u32 {
        self.used[s]
    }
}

//! Windows and batteries given out, per station: a sorted book, so that a
//! clash check is a binary search, not a pass over every window given out.

use crate::model::TIME_EPS;

/// Windows and batteries given out, per station.
#[derive(Debug, Default)]
pub(super) struct Book {
    /// Per station: blocking windows by start, each with its UAV index.
    windows: Vec<Vec<([f64; 2], u32)>>,
    /// Per station: swaps booked.
    used: Vec<u32>,
}

impl Book {
    /// A book for stations with these battery counts, each reserved for
    /// at most `most` swaps (its batteries, if fewer): booking then never
    /// allocates.
    pub(super) fn new(batteries: impl Iterator<Item = u32>, most: usize) -> Book {
        let windows: Vec<Vec<([f64; 2], u32)>> = batteries
            .map(|b| Vec::with_capacity((b as usize).min(most)))
            .collect();
        let used = vec![0; windows.len()];
        Book { windows, used }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_clash_unless_they_at_most_touch() {
        let mut b = Book::new([4, 4].into_iter(), 8);
        b.book(0, [100.0, 280.0], 1);
        b.book(0, [400.0, 580.0], 2);
        assert_eq!(b.used(0), 2);
        assert!(b.free(0, [280.0, 400.0]), "touching both neighbours");
        assert!(!b.free(0, [279.0, 399.0]));
        assert!(!b.free(0, [281.0, 401.0]));
        assert!(!b.free(0, [0.0, 1000.0]), "covers both");
        assert!(!b.free(0, [150.0, 200.0]), "inside one");
        assert!(b.free(1, [150.0, 200.0]), "another station");
        b.unbook(0, [100.0, 280.0], 2);
        assert_eq!(b.used(0), 2, "not that UAV's window");
        b.unbook(0, [100.0, 280.0], 1);
        assert_eq!(b.used(0), 1);
        assert!(b.free(0, [150.0, 200.0]));
    }

    #[test]
    fn waste_is_the_gaps_too_short_for_another_window() {
        let mut b = Book::new([4].into_iter(), 8);
        b.book(0, [0.0, 180.0], 1);
        b.book(0, [500.0, 680.0], 2);
        // 20 s after the first and 120 s before the second: both lost.
        assert_eq!(b.waste(0, [200.0, 380.0], 180.0), 20.0 + 120.0);
        // Packed against the first: only the 140 s before the second.
        assert_eq!(b.waste(0, [180.0, 360.0], 180.0), 140.0);
        // Room for a whole window on each side is no waste.
        assert_eq!(b.waste(0, [1000.0, 1180.0], 180.0), 0.0);
    }
}

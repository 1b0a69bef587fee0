//! The blocking windows a node of the joint A* has given out, by station:
//! the fixed ones (the inactive UAVs' plans, sorted once per run and found
//! by binary search) and the chain's (a list per station), so that a clash
//! test reads only the windows of its own station that can overlap, not
//! every window of the fleet.

use crate::model::TIME_EPS;

const NONE: u32 = u32::MAX;

/// Windows given out, per station. Reserved once; never allocates after
/// [`StationWindows::reserve`] for inputs within its sizes.
#[derive(Debug, Default)]
pub(super) struct StationWindows {
    /// Fixed windows sorted by (station, start).
    fixed: Vec<[f64; 2]>,
    /// `fixed[at[s]..at[s + 1]]` are station s's.
    at: Vec<u32>,
    /// Longest fixed window per station (plus a rounding margin): a window
    /// that starts this much before another ends before it starts.
    span: Vec<f64>,
    /// The chain's windows in the order given out: station, window, and the
    /// index of the station's previous chain window.
    chain: Vec<(u16, [f64; 2], u32)>,
    /// Last chain window per station.
    head: Vec<u32>,
    /// The fixed windows of a run, for sorting them in place.
    sort_buf: Vec<(u16, [f64; 2])>,
}

impl StationWindows {
    /// Room for `stations` stations and `windows` windows at once (fixed
    /// and chain each).
    pub(super) fn reserve(&mut self, stations: usize, windows: usize) {
        self.fixed.clear();
        self.fixed.reserve(windows);
        self.chain.clear();
        self.chain.reserve(windows);
        self.sort_buf.clear();
        self.sort_buf.reserve(windows);
        self.at.clear();
        self.at.resize(stations + 1, 0);
        self.span.clear();
        self.span.resize(stations, 0.0);
        self.head.clear();
        self.head.resize(stations, NONE);
    }

    /// The fixed windows of a run (its chain starts empty).
    pub(super) fn set_fixed(&mut self, fixed: &[(u16, [f64; 2])]) {
        self.clear_chain();
        self.sort_buf.clear();
        self.sort_buf.extend_from_slice(fixed);
        self.sort_buf
            .sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1[0].total_cmp(&b.1[0])));
        self.fixed.clear();
        self.at.iter_mut().for_each(|a| *a = 0);
        self.span.iter_mut().for_each(|s| *s = 0.0);
        for &(s, w) in &self.sort_buf {
            self.fixed.push(w);
            self.at[s as usize + 1] += 1;
            let span = &mut self.span[s as usize];
            *span = span.max(w[1] - w[0] + 1e-6);
        }
        for s in 1..self.at.len() {
            self.at[s] += self.at[s - 1];
        }
    }

    /// Forget the chain's windows.
    pub(super) fn clear_chain(&mut self) {
        for &(s, _, _) in &self.chain {
            self.head[s as usize] = NONE;
        }
        self.chain.clear();
    }

    /// Give out `win` at station `s`.
    pub(super) fn push(&mut self, s: u16, win: [f64; 2]) {
        let prev = self.head[s as usize];
        self.head[s as usize] = self.chain.len() as u32;
        self.chain.push((s, win, prev));
    }

    /// Take back the window given out last.
    pub(super) fn pop(&mut self) {
        if let Some((s, _, prev)) = self.chain.pop() {
            self.head[s as usize] = prev;
        }
    }

    /// Whether `win` at station `s` overlaps a window given out there.
    pub(super) fn clash(&self, s: u16, win: [f64; 2]) -> bool {
        let overlaps = |x: &[f64; 2]| overlap(x, &win);
        let mut i = self.head[s as usize];
        while i != NONE {
            let (_, x, prev) = &self.chain[i as usize];
            if overlaps(x) {
                return true;
            }
            i = *prev;
        }
        let si = s as usize;
        let mine = &self.fixed[self.at[si] as usize..self.at[si + 1] as usize];
        // Windows that start too late to overlap are past `end`.
        let end = mine.partition_point(|x| x[0] < win[1] - TIME_EPS);
        for x in mine[..end].iter().rev() {
            if x[0] + self.span[si] < win[0] {
                return false; // it and every earlier one end before `win`
            }
            if overlaps(x) {
                return true;
            }
        }
        false
    }
}

/// Whether two blocking windows overlap (touching ones do not): the test
/// [`StationWindows::clash`] makes against each window given out.
pub(super) fn overlap(x: &[f64; 2], win: &[f64; 2]) -> bool {
    x[0] < win[1] - TIME_EPS && win[0] < x[1] - TIME_EPS
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain scan over every window the index replaces.
    fn clash_by_scan(all: &[(u16, [f64; 2])], s: u16, win: [f64; 2]) -> bool {
        all.iter()
            .any(|&(t, x)| t == s && x[0] < win[1] - TIME_EPS && win[0] < x[1] - TIME_EPS)
    }

    #[test]
    fn clashes_as_the_scan_over_every_window() {
        // Deterministic pseudo-random windows of varied lengths at 3 stations.
        let mut x = 12345u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 10_000) as f64 / 10.0
        };
        let mut all = Vec::new();
        let mut fixed = Vec::new();
        for i in 0..60 {
            let (s, a, len) = ((i % 3) as u16, next(), 1.0 + next() / 10.0);
            fixed.push((s, [a, a + len]));
        }
        let mut w = StationWindows::default();
        w.reserve(3, 100);
        w.set_fixed(&fixed);
        all.extend_from_slice(&fixed);
        for i in 0..20 {
            let (s, a) = ((i % 3) as u16, next());
            w.push(s, [a, a + 5.0]);
            all.push((s, [a, a + 5.0]));
        }
        for _ in 0..2000 {
            let s = (next() as u16) % 3;
            let a = next();
            let win = [a, a + 1.0 + next() / 20.0];
            assert_eq!(w.clash(s, win), clash_by_scan(&all, s, win), "{s} {win:?}");
        }
        // Popping takes the last chain window back.
        let (s, last) = *all.last().unwrap();
        w.pop();
        all.pop();
        assert_eq!(w.clash(s, last), clash_by_scan(&all, s, last));
        // Touching windows (end == start) do not clash, as in the scan.
        w.clear_chain();
        w.set_fixed(&[(0, [10.0, 20.0])]);
        assert!(!w.clash(0, [20.0, 30.0]) && !w.clash(0, [0.0, 10.0]));
        assert!(w.clash(0, [19.0, 30.0]) && !w.clash(1, [15.0, 16.0]));
    }
}

//! Station time as capacity: slots of a station's timeline that hold at
//! most one swap arrival each.
//!
//! Two swaps at one station arrive at least `L = swap_time_s + 2 *
//! safety_margin_s` apart (less 1e-9 s: FORMAT.md lets windows touch), so a
//! half-open slot of width `W = L - 1e-6` holds at most one arrival. A grid
//! cuts each station's timeline into such slots; several grids shifted by
//! `W / grids` each are separate constraints, so that two arrivals closer
//! than `L` share a slot in most of them. A swap whose arrival is only known
//! to lie in an interval pays the cheapest slot the interval touches.

use crate::model::Scenario;
use crate::search::relax::UavTable;

/// No slot: the station has no time constraint (zero-length windows).
/// Slack below the spacing `L` two arrivals keep (well above float error
/// on arrival times of a few hours, well above FORMAT.md's 1e-9 s).
const SLOT_SLACK_S: f64 = 1e-6;

/// One station's grids.
#[derive(Debug, Clone, Copy)]
struct Grids {
    /// Slot width W, or 0 when the station has no time constraint.
    width: f64,
    /// Slots per grid.
    per_grid: u32,
    /// Index of the station's first slot.
    base: u32,
}

/// The slots of every station.
#[derive(Debug, Clone)]
pub(super) struct Capacity {
    /// Grids per station (shifted copies of one slot width).
    pub grids: usize,
    stations: Vec<Grids>,
    /// Number of slots in all.
    pub slots: usize,
}

impl Capacity {
    /// Slots for every station, spanning the latest arrival any UAV can
    /// make there with at most `max_delay_s` of delay from earlier swaps.
    pub(super) fn new(
        scn: &Scenario,
        tables: &[UavTable],
        grids: usize,
        max_delay_s: f64,
    ) -> Capacity {
        let grids = grids.max(1);
        let mut horizon = vec![0.0f64; scn.stations.len()];
        for t in tables {
            for o in &t.options {
                let a = t.cum_t[o.k as usize] + o.to_t + max_delay_s;
                let h = &mut horizon[o.station as usize];
                *h = h.max(a);
            }
        }
        let mut base = 0u32;
        let stations = scn
            .stations
            .iter()
            .zip(&horizon)
            .map(|(st, &h)| {
                let width = Self::width_of(scn, st);
                if width == 0.0 || !h.is_finite() {
                    return Grids {
                        width: 0.0,
                        per_grid: 0,
                        base,
                    };
                }
                let per_grid = (h / width).floor() as u32 + 2;
                let g = Grids {
                    width,
                    per_grid,
                    base,
                };
                base += per_grid * grids as u32;
                g
            })
            .collect();
        Capacity {
            grids,
            stations,
            slots: base as usize,
        }
    }

    /// Slot width of a station: just under the spacing of two arrivals,
    /// 0 when windows have (almost) no length.
    pub(super) fn width_of(scn: &Scenario, st: &crate::model::Station) -> f64 {
        let spacing = st.swap_time_s + 2.0 * scn.safety_margin_s;
        if spacing < 1e-3 {
            0.0
        } else {
            spacing - SLOT_SLACK_S
        }
    }

    /// Time price of an arrival at `station` somewhere in `[lo, hi]`: per
    /// grid, the least price of the slots the interval touches (0 when it
    /// reaches outside the slots, which are unconstrained).
    pub(super) fn price(&self, station: usize, lo: f64, hi: f64, mu: &[f64]) -> f64 {
        let mut sum = 0.0;
        self.each_grid(station, lo, hi, mu, |_, p| sum += p);
        sum
    }

    /// The slots [`Capacity::price`] charges, one per grid (none where it
    /// charged nothing), pushed to `hits` as counts.
    pub(super) fn charge(&self, station: usize, lo: f64, hi: f64, mu: &[f64], hits: &mut [u32]) {
        self.each_grid(station, lo, hi, mu, |slot, _| {
            if let Some(s) = slot {
                hits[s as usize] += 1;
            }
        });
    }

    /// Per grid: the cheapest slot in `[lo, hi]` and its price.
    fn each_grid(
        &self,
        station: usize,
        lo: f64,
        hi: f64,
        mu: &[f64],
        mut f: impl FnMut(Option<u32>, f64),
    ) {
        let g = self.stations[station];
        if g.width == 0.0 {
            return;
        }
        // Truncation is floor here: arrivals are >= 0, and an interval
        // starting a hair below 0 holds no arrival before slot 0 anyway.
        let (lo, hi) = (lo.max(0.0) / g.width, hi.max(0.0) / g.width);
        for i in 0..self.grids {
            let shift = i as f64 / self.grids as f64;
            let (first, last) = ((lo + shift) as u64, (hi + shift) as u64);
            if last >= u64::from(g.per_grid) {
                f(None, 0.0); // outside the slots: no price, still a lower bound
                continue;
            }
            let at = g.base + i as u32 * g.per_grid;
            let mut best = (first as u32, f64::INFINITY);
            for b in first as u32..=last as u32 {
                let p = mu[(at + b) as usize];
                if p < best.1 {
                    best = (b, p);
                }
            }
            f(Some(at + best.0), best.1);
        }
    }
}

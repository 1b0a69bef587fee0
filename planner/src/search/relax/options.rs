//! A UAV's swap options: which (route point, station) pairs a plan could
//! take, their static facts, and the ones that can be a best next swap.

use super::{Pace, SwapOption};
use crate::model::{SOC_EPS, Scenario, Station, TIME_EPS, Uav};

/// What every option of one UAV is checked against, and how it is built.
pub(super) struct OptionRules<'a> {
    scn: &'a Scenario,
    pub(super) u: &'a Uav,
    /// The least SoC a UAV may land with, through rounding.
    lim: f64,
    /// No state at Pk has more than this left above min_soc (a fresh pack
    /// after a swap at an earlier point, or the start): an option that
    /// needs more is never taken, and never fits another's budget. The
    /// margin keeps that true through rounding.
    reach_cap: f64,
}

impl<'a> OptionRules<'a> {
    pub(super) fn new(scn: &'a Scenario, ui: usize) -> Self {
        let u = &scn.uavs[ui];
        OptionRules {
            scn,
            u,
            lim: scn.min_soc - SOC_EPS,
            reach_cap: (u.soc - scn.min_soc).max(1.0 - scn.min_soc) + SOC_EPS + 1e-9,
        }
    }

    /// Stations the UAV may swap at: a pack, and no pad held for good
    /// (parked UAV).
    pub(super) fn usable(&self) -> Vec<(usize, &'a Station)> {
        self.scn
            .stations
            .iter()
            .enumerate()
            .filter(|(_, st)| st.batteries > 0 && st.usable_for(self.u.id))
            .collect()
    }

    /// The option of leaving Pk (C[k] = `c_k`) for station `si`, `to_t`
    /// away, `back_t()` back; `None` when no plan could take it.
    pub(super) fn option(
        &self,
        k: usize,
        c_k: f64,
        si: usize,
        to_t: f64,
        back_t: impl FnOnce() -> f64,
    ) -> Option<SwapOption> {
        if let Some(max) = self.scn.max_leg_to_station_s
            && to_t > max + TIME_EPS
        {
            return None;
        }
        let to_soc = self.u.soc_use(to_t);
        if c_k + to_soc > c_k + self.reach_cap {
            return None; // out of reach from any state at Pk
        }
        let back_t = back_t();
        let back_soc = self.u.soc_use(back_t);
        if 1.0 - back_soc < self.lim {
            return None; // could not even fly back to Pk on a fresh battery
        }
        Some(self.option_unchecked(k, c_k, si, to_t, back_t))
    }

    /// The option's fields from its flight times, no question asked.
    pub(super) fn option_unchecked(
        &self,
        k: usize,
        c_k: f64,
        si: usize,
        to_t: f64,
        back_t: f64,
    ) -> SwapOption {
        let to_soc = self.u.soc_use(to_t);
        let back_soc = self.u.soc_use(back_t);
        SwapOption {
            k: k as u32,
            station: si as u16,
            to_t,
            back_t,
            energy: to_soc + back_soc,
            need: c_k + to_soc,
            budget: c_k + (1.0 - back_soc) - self.scn.min_soc + SOC_EPS,
            h: f64::INFINITY,
            h_swaps: u32::MAX,
        }
    }
}

/// Push `o` (the next option in (k, station) order) and keep `front`, the
/// options of its k no other there dominates: one dominates another if it
/// needs no more, costs no more and leaves no less budget.
pub(super) fn push_option(options: &mut Vec<SwapOption>, front: &mut Vec<u32>, o: SwapOption) {
    let dominates = |a: &SwapOption, b: &SwapOption| {
        a.need <= b.need && a.energy <= b.energy && a.budget >= b.budget
    };
    if !front.iter().any(|&f| dominates(&options[f as usize], &o)) {
        front.retain(|&f| !dominates(&o, &options[f as usize]));
        front.push(options.len() as u32);
    }
    options.push(o);
}

/// The options of UAV `ui` ordered by (k, station) (those out of reach of
/// every state left out: no plan could take them), and the ones that can
/// be a best next swap: per k, those no other option at that k dominates.
/// If one dominates another, every state that can take the other can take
/// it, and its cost-to-go is no higher, so the other is never the unique
/// cheapest next swap (it stays in the table: the joint search needs it
/// when the better one's station is taken).
pub(super) fn build_options(
    scn: &Scenario,
    ui: usize,
    cum_soc: &[f64],
    pace: &mut Pace,
) -> Option<(Vec<SwapOption>, Vec<u32>)> {
    let rules = OptionRules::new(scn, ui);
    let u = rules.u;
    let n = cum_soc.len() - 1;
    let usable = rules.usable();
    let mut options = Vec::with_capacity(n * usable.len());
    let mut front: Vec<u32> = Vec::with_capacity(usable.len());
    let mut undominated = Vec::with_capacity(n * 2);
    for (k, &c_k) in cum_soc.iter().enumerate().take(n) {
        if pace.spend(usable.len()) {
            return None;
        }
        if k == 0 && u.grounded {
            continue; // it leaves for a station only from the air
        }
        front.clear();
        for &(si, st) in &usable {
            let to_t = u.time_to_station(k, st);
            if let Some(o) = rules.option(k, c_k, si, to_t, || u.time_from_station(k, st)) {
                push_option(&mut options, &mut front, o);
            }
        }
        // `front` holds indices in push order: (k, station) order.
        undominated.extend_from_slice(&front);
    }
    Some((options, undominated))
}

//! Pads and batteries already taken, as the planner must see them: a pad
//! held by a UAV is free only from the moment that UAV is expected to
//! leave it ([`Station::free_at_s`]), and a pack promised to a UAV is not
//! there for the others ([`booked_batteries`]).
//!
//! The bridge owns the reservations and publishes them: `StationState.busy
//! = 1` with `swap_uav` the UAV holding the pad, from the moment it leaves
//! for the station until it has taken off again, or while it stands on the
//! pad. The holder's `SwapStatus` tells how far it is:
//!
//! | holder's phase                      | pad free after (from now)                    |
//! |-------------------------------------|----------------------------------------------|
//! | ToStation, Landing                  | flight to the pad + swap time + take-off     |
//! | Swapping                            | what is left of the swap time (at least a quarter of it) + take-off |
//! | CheckMission, Uploading, Starting   | take-off                                     |
//! | BackToPk (climbing out of the pad)  | the climb left + out of the air column        |
//! | no swap at this station (parked)    | never (`f64::INFINITY`)                      |
//!
//! The swap time is the station's `swap_time_s`, or the longest swap seen
//! there when that was longer ([`WorldModel::swap_time_s`]).
//!
//! The flight to the pad is the model's leg (level, then down) from where
//! the vehicle is, at its own speeds ([`VehicleRules`]); the take-off is
//! the climb from the pad to its first route point (or to its RTL
//! altitude when it has nothing left to fly). A UAV in one of the swap
//! phases at a station holds its pad even if the station's report does
//! not say so yet. A station busy with no UAV named (maintenance) is not
//! usable for now. The holder itself is planned from the pad and is never
//! blocked by its own hold ([`Station::held_by`]).

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use shared_types::ipc::{StationState, SwapPhase, SwapStatus};

use super::{PAD_AIRSPACE_M, VehicleRules, WorldModel};
use crate::deployment::{Deployment, StationConfig};
use crate::geo::{EnuFrame, valid_position};
use crate::{LegShape, Point, Station, Uav};

/// How long after a swap left Swapping the station's report may still count
/// the pack it took: the count drops only in the station's next report.
/// Bridge clock (the `stamp_us` of `StationState` and `SwapStatus`), µs.
pub const REPORT_LAG_US: u64 = 2_000_000;

/// Whether the swap `w` holds one of its station's charged packs now.
///
/// Phases ToStation, Landing and Swapping always do. After Swapping (and
/// on Done or Failed) it does until the station's last report, stamped
/// `report_us`, is at least [`REPORT_LAG_US`] newer than the moment the
/// swap left Swapping, `left_swapping_us` (when unknown, the status's own
/// stamp: later, so it counts the pack a little longer, never shorter).
/// No report yet (`None`): it does. WaitPk never does.
pub fn books_battery(
    w: &SwapStatus,
    left_swapping_us: Option<u64>,
    report_us: Option<u64>,
) -> bool {
    match w.phase() {
        Some(SwapPhase::WaitPk) => false,
        Some(SwapPhase::ToStation | SwapPhase::Landing | SwapPhase::Swapping) => true,
        // After Swapping, or a phase of a newer contract: until the report lag is over.
        _ => {
            let left = left_swapping_us.unwrap_or(w.stamp_us);
            report_us.is_none_or(|r| r < left.saturating_add(REPORT_LAG_US))
        }
    }
}

/// Charged packs of `station` promised to UAVs, to subtract from its last
/// report's `charged` (stamped `report_us`): the swaps of `swaps` at that
/// station that [`books_battery`]. Each item is a UAV's latest swap status
/// with the stamp at which that swap left Swapping, if known.
///
/// ```
/// use droneport_model::live::booked_batteries;
/// use shared_types::ipc::{SwapPhase, SwapStatus};
/// let mut w = SwapStatus::new(1, 201, 7, Some(12));
/// w.phase = SwapPhase::CheckMission as u8;
/// w.stamp_us = 10_000_000;
/// let left = Some(w.stamp_us);
/// // The station's report 1 s later may still count the pack: booked.
/// assert_eq!(booked_batteries(201, Some(11_000_000), [(&w, left)]), 1);
/// // Its report 2 s later has counted it out.
/// assert_eq!(booked_batteries(201, Some(12_000_000), [(&w, left)]), 0);
/// assert_eq!(booked_batteries(202, None, [(&w, left)]), 0, "another station");
/// ```
pub fn booked_batteries<'a>(
    station: u8,
    report_us: Option<u64>,
    swaps: impl IntoIterator<Item = (&'a SwapStatus, Option<u64>)>,
) -> u32 {
    swaps
        .into_iter()
        .filter(|(w, left)| w.station == station && books_battery(w, *left, report_us))
        .count() as u32
}

/// A swap is seen to take at most this many times its station's
/// `swap_time_s` as a swap: longer, it waited on the pad for a pack to
/// charge, which says nothing of the station's robot.
pub const SWAP_TIME_EVIDENCE_MAX: f64 = 4.0;

/// Swaps remembered per station for [`WorldModel::swap_time_s`].
pub const SWAPS_REMEMBERED: usize = 8;

/// While a swap overruns what was counted for it, at least this share of
/// that is still counted as left: an overrunning swap is not about to end.
pub const SWAP_OVERRUN_LEFT: f64 = 0.25;

/// Per UAV, when its current swap entered and left Swapping: the stamps of
/// the first statuses seen in and after Swapping, with the swap they
/// belong to; per station, the longest swap seen there (bridge clock).
#[derive(Debug, Default, Clone)]
pub(super) struct SwapMemory {
    /// sysid -> (plan_id, pk_seq, station, stamp_us).
    left_swapping: BTreeMap<u8, (u64, u16, u8, u64)>,
    /// sysid -> (plan_id, pk_seq, station, stamp_us).
    entered_swapping: BTreeMap<u8, (u64, u16, u8, u64)>,
    /// station -> its latest Swapping phases seen (at most
    /// [`SWAPS_REMEMBERED`]), µs of the bridge clock.
    swaps_us: BTreeMap<u8, VecDeque<u64>>,
}

impl SwapMemory {
    /// Remember what `s`, the newest status of its UAV, says.
    pub(super) fn note(&mut self, s: &SwapStatus) {
        let key = (s.plan_id, s.pk_seq, s.station);
        let same = |k: &(u64, u16, u8, u64)| (k.0, k.1, k.2) == key;
        if s.phase() == Some(SwapPhase::Swapping)
            && !self.entered_swapping.get(&s.uav).is_some_and(same)
        {
            self.entered_swapping
                .insert(s.uav, (key.0, key.1, key.2, s.stamp_us));
        }
        let before = matches!(
            s.phase(),
            Some(
                SwapPhase::WaitPk | SwapPhase::ToStation | SwapPhase::Landing | SwapPhase::Swapping
            )
        );
        if before {
            self.left_swapping.remove(&s.uav);
            return;
        }
        if self.left_swapping(s).is_none() {
            self.left_swapping
                .insert(s.uav, (key.0, key.1, key.2, s.stamp_us));
            // Swapped (not failed before the pack was in): how long it took.
            if let Some(&(_, _, st, t0)) = self.entered_swapping.get(&s.uav).filter(|k| same(k))
                && s.phase() != Some(SwapPhase::Failed)
            {
                let took = s.stamp_us.saturating_sub(t0);
                let seen = self.swaps_us.entry(st).or_default();
                seen.push_back(took);
                if seen.len() > SWAPS_REMEMBERED {
                    seen.pop_front();
                }
            }
        }
    }

    /// The latest swaps seen at `station`, µs of the bridge clock.
    pub(super) fn swaps_us(&self, station: u8) -> impl Iterator<Item = u64> + '_ {
        self.swaps_us.get(&station).into_iter().flatten().copied()
    }

    /// When the swap of `s` left Swapping, if seen.
    pub(super) fn left_swapping(&self, s: &SwapStatus) -> Option<u64> {
        let &(plan, pk, station, stamp) = self.left_swapping.get(&s.uav)?;
        (plan == s.plan_id && pk == s.pk_seq && station == s.station).then_some(stamp)
    }
}

/// A station as the planner sees it now.
pub(super) struct LiveStation {
    pub station: Station,
    /// Charged packs not promised to anyone.
    pub charged: u8,
}

/// The earliest any of `uavs` could land on the pad at `pad` (seconds from
/// now): its flight there (a grounded UAV leaves only from its first route
/// point) and, for all but the holder, the pad's hold.
fn first_landing_s(uavs: &[Uav], pad: Point, id: u8, free_at_s: f64, held_by: Option<u8>) -> f64 {
    let target = Station::free(id, pad, 0, 0.0);
    uavs.iter()
        .map(|u| {
            let fly = if u.grounded {
                if u.route.last() == 0 {
                    return f64::INFINITY;
                }
                u.leg_time(1) + u.time_to_station(1, &target)
            } else {
                u.time_to_station(0, &target)
            };
            let hold = if held_by == Some(u.id) {
                0.0
            } else {
                free_at_s
            };
            fly.max(hold)
        })
        .fold(f64::INFINITY, f64::min)
}

impl WorldModel {
    /// Station `st` now: its charged packs less those booked, and when its
    /// pad is free. `uavs`: the UAVs of the scenario being built (for the
    /// holder's first route point).
    pub(super) fn live_station(
        &self,
        d: &Deployment,
        st: &StationConfig,
        enu: &EnuFrame,
        uavs: &[Uav],
    ) -> LiveStation {
        let report = self.stations.get(&st.sysid);
        let report_us = report.map(|r| r.stamp_us);
        let booked = booked_batteries(
            st.sysid,
            report_us,
            self.swaps
                .values()
                .map(|w| (w, self.memory.left_swapping(w))),
        );
        let charged = report
            .map_or(0, |s| s.charged)
            .saturating_sub(u8::try_from(booked).unwrap_or(u8::MAX));
        let pad = enu.to_local(st.position[0], st.position[1], st.position[2]);
        let (free_at_s, held_by) = self.pad_hold(d, st, report, pad, uavs);
        let soon = self.charging.get(&st.sysid).map_or(0, |c| {
            let first = first_landing_s(uavs, pad, st.sysid, free_at_s, held_by);
            let n = c.charged_within(d.bridge.charged_pct, first);
            if n > 0 {
                tracing::debug!(
                    station = st.sysid,
                    n,
                    first_landing_s = first,
                    rate_pct_per_s = ?c.rate(),
                    "packs charged before anyone can land: counted"
                );
            }
            n
        });
        let charged = charged.saturating_add(soon);
        if free_at_s > 0.0 {
            tracing::debug!(
                station = st.sysid,
                free_at_s,
                held_by = ?held_by,
                "pad taken"
            );
        }
        LiveStation {
            station: Station {
                id: st.sysid,
                position: pad,
                batteries: u32::from(charged),
                swap_time_s: self.swap_time_s(st),
                free_at_s,
                held_by,
            },
            charged,
        }
    }

    /// When the pad of `st` is free (seconds from now) and who holds it.
    fn pad_hold(
        &self,
        d: &Deployment,
        st: &StationConfig,
        report: Option<&StationState>,
        pad: Point,
        uavs: &[Uav],
    ) -> (f64, Option<u8>) {
        let mut holders = BTreeSet::new();
        let mut unnamed = false;
        if let Some(r) = report.filter(|r| r.busy != 0) {
            if r.swap_uav != 0 {
                holders.insert(r.swap_uav);
            } else {
                unnamed = true; // busy for a reason of its own
            }
        }
        for w in self.swaps.values() {
            if w.station == st.sysid && w.holds_pad() {
                holders.insert(w.uav);
            }
        }
        let mut free_at = if unnamed { f64::INFINITY } else { 0.0 };
        for &h in &holders {
            free_at = free_at.max(self.leaves_pad_in(d, st, report, pad, h, uavs));
        }
        let held_by = match holders.len() {
            1 => holders.first().copied(),
            _ => None, // two claims: none of them is exempt
        };
        (free_at, held_by)
    }

    /// What a swap at `st` takes, simulated seconds: its `swap_time_s`, or
    /// longer when one of its latest swaps was seen to take longer (up to
    /// [`SWAP_TIME_EVIDENCE_MAX`] times it: a longer one waited for a pack
    /// to charge). A station slower than configured holds its pad longer
    /// than a plan on the configured time counts, and UAVs waiting for it
    /// ran out of choices.
    pub fn swap_time_s(&self, st: &StationConfig) -> f64 {
        self.memory
            .swaps_us(st.sysid)
            .map(|us| us as f64 / 1e6 * self.scale())
            .filter(|s| *s <= st.swap_time_s * SWAP_TIME_EVIDENCE_MAX)
            .fold(st.swap_time_s, f64::max)
    }

    /// Simulated seconds per second of the bridge clock.
    pub(super) fn scale(&self) -> f64 {
        if self.time_scale > 0.0 {
            self.time_scale
        } else {
            1.0
        }
    }

    /// Seconds until UAV `h`, holding the pad of `st`, has left it again.
    fn leaves_pad_in(
        &self,
        d: &Deployment,
        st: &StationConfig,
        report: Option<&StationState>,
        pad: Point,
        h: u8,
        uavs: &[Uav],
    ) -> f64 {
        let swap = self.swaps.get(&h).filter(|w| w.station == st.sysid);
        // Climbing out after its swap, it still holds the pad's air column.
        let climbing = |w: &SwapStatus| w.phase() == Some(SwapPhase::BackToPk);
        let Some((w, phase)) =
            swap.and_then(|w| Some((w, w.phase().filter(|_| w.holds_pad() || climbing(w))?)))
        else {
            return f64::INFINITY; // parked: no swap will take it away
        };
        let (Some(v), Some(s)) = (
            d.vehicles.iter().find(|v| v.sysid == h),
            self.vehicles.get(&h),
        ) else {
            return f64::INFINITY; // no idea where it is or how it flies
        };
        let rules = VehicleRules::of(v, s);
        let enu = EnuFrame::new(d.origin);
        let climb_to = uavs
            .iter()
            .find(|u| u.id == h)
            .and_then(|u| u.route.points.get(1))
            .map_or(pad.z + rules.rtl_return_alt_m, |p| p.z);
        let climb_s = |from_z: f64| {
            let m = (climb_to - from_z).max(0.0);
            match rules.speeds.vertical {
                Some(r) => m / r.climb_mps,
                None => m / rules.speeds.horizontal_mps,
            }
        };
        if phase == SwapPhase::BackToPk {
            if !valid_position(s.lat_deg, s.lon_deg, s.rel_alt_m) {
                return f64::INFINITY;
            }
            let at = enu.to_local(s.lat_deg, s.lon_deg, s.rel_alt_m);
            let out_m = (PAD_AIRSPACE_M - (at.x - pad.x).hypot(at.y - pad.y)).max(0.0);
            return climb_s(at.z) + out_m / rules.speeds.horizontal_mps;
        }
        let to_pad = match phase {
            SwapPhase::WaitPk | SwapPhase::WaitPad | SwapPhase::ToStation | SwapPhase::Landing => {
                if !valid_position(s.lat_deg, s.lon_deg, s.rel_alt_m) {
                    return f64::INFINITY;
                }
                let at = enu.to_local(s.lat_deg, s.lon_deg, s.rel_alt_m);
                rules
                    .speeds
                    .leg_time(&at, &pad, LegShape::LevelThenVertical)
            }
            _ => 0.0,
        };
        let swap_s = self.swap_time_s(st);
        let swap_left = match phase {
            SwapPhase::WaitPk | SwapPhase::WaitPad | SwapPhase::ToStation | SwapPhase::Landing => {
                swap_s
            }
            // On the pad with no charged pack at the station: it waits
            // for one to charge, for as long as that takes (the deployment
            // knows no charge rate): the pad is not counted on.
            SwapPhase::Swapping if report.is_some_and(|r| r.charged == 0) => {
                return f64::INFINITY;
            }
            SwapPhase::Swapping => {
                let now_us = report.map_or(0, |r| r.stamp_us).max(s.stamp_us);
                let elapsed = now_us.saturating_sub(w.stamp_us) as f64 / 1e6 * self.scale();
                (swap_s - elapsed).max(SWAP_OVERRUN_LEFT * swap_s)
            }
            _ => 0.0,
        };
        to_pad + swap_left + climb_s(pad.z)
    }
}

#[cfg(test)]
mod tests {
    use shared_types::ipc::SafeAction;

    use super::super::ReplanReason;
    use super::super::tests::survey_world;
    use super::*;
    use crate::{Scenario, validate};

    const S: u64 = 1_000_000;

    /// The live station `id` of the scenario the world gives now.
    fn station(w: &WorldModel, d: &Deployment, id: u8) -> Station {
        let (scn, _) = w.scenario(d).unwrap();
        scn.stations.into_iter().find(|s| s.id == id).unwrap()
    }

    /// A swap of `uav` at `station` in `phase`, changed at `stamp_s`.
    fn swap(uav: u8, station: u8, phase: SwapPhase, stamp_s: u64) -> SwapStatus {
        let mut w = SwapStatus::new(uav, station, 7, Some(12));
        w.phase = phase as u8;
        w.stamp_us = stamp_s * S;
        w
    }

    /// Station `id`'s report: `charged` packs, held by `uav` (0: none, busy).
    fn report(w: &mut WorldModel, id: u8, charged: u8, busy: Option<u8>, stamp_us: u64) {
        let mut st = w.stations[&id];
        st.charged = charged;
        st.busy = u8::from(busy.is_some());
        st.swap_uav = busy.unwrap_or(0);
        st.stamp_us = stamp_us;
        w.update_station(&st);
    }

    /// Take-off time of `uav` from the pad of `pad` in `scn`: its climb to
    /// its first route point at the deployment's climb rate.
    fn take_off(scn: &Scenario, d: &Deployment, uav: u8, pad: &Station) -> f64 {
        let u = scn.uavs.iter().find(|u| u.id == uav).unwrap();
        let v = d.vehicles.iter().find(|v| v.sysid == uav).unwrap();
        (u.route.points[1].z - pad.position.z) / v.vertical().unwrap().climb_mps
    }

    /// UAV 2's plan "swap at `station` from Pk" for the first k whose
    /// window starts before `before_s`, if any.
    fn early_swap(
        scn: &Scenario,
        station: usize,
        before_s: f64,
    ) -> Option<Vec<Vec<(usize, usize)>>> {
        let ui = scn.uav_index(2)?;
        let n = scn.uavs[ui].route.last();
        // From the air: a grounded UAV never swaps from where it stands.
        (usize::from(scn.uavs[ui].grounded)..n).find_map(|k| {
            let mut plan = vec![Vec::new(); scn.uavs.len()];
            plan[ui] = vec![(k, station)];
            let tr = crate::simulate(scn, ui, &plan[ui]);
            let start = scn.window(&scn.stations[station], tr.swaps[0].arrive_station_s)[0];
            (start < before_s).then_some(plan)
        })
    }

    #[test]
    fn a_station_slower_than_configured_is_counted_as_seen() {
        let (d, mut w, _) = survey_world();
        let st = &d.stations[0];
        let (id, nominal) = (st.sysid, st.swap_time_s);
        assert_eq!(w.swap_time_s(st), nominal, "nothing seen yet");
        // UAV 1's swap there took 1.75 times the configured time.
        let took = (1.75 * nominal) as u64;
        w.update_swap(&swap(1, id, SwapPhase::Swapping, 100));
        w.update_swap(&swap(1, id, SwapPhase::CheckMission, 100 + took));
        assert_eq!(w.swap_time_s(st), took as f64);
        assert_eq!(
            station(&w, &d, id).swap_time_s,
            took as f64,
            "planned with it"
        );
        // UAV 2 swapping there for as long as that already: a quarter of it
        // is still counted as left, not none.
        w.update_swap(&swap(2, id, SwapPhase::Swapping, 1000));
        let mut v = w.vehicles[&2];
        v.stamp_us = (1000 + took) * S;
        w.update_vehicle(&v);
        report(&mut w, id, 3, Some(2), (1000 + took) * S);
        let (scn, _) = w.scenario(&d).unwrap();
        let pad = &scn.stations[scn.station_index(id).unwrap()];
        let expected = SWAP_OVERRUN_LEFT * took as f64 + take_off(&scn, &d, 2, pad);
        assert!(
            (pad.free_at_s - expected).abs() < 1e-6,
            "{} vs {expected}",
            pad.free_at_s
        );
        // A wait on the pad for a pack to charge (ten times as long) is no
        // evidence of the station's robot.
        w.update_swap(&swap(3, id, SwapPhase::Swapping, 5000));
        w.update_swap(&swap(
            3,
            id,
            SwapPhase::CheckMission,
            5000 + 10 * nominal as u64,
        ));
        assert_eq!(w.swap_time_s(st), took as f64);
    }

    #[test]
    fn a_pad_mid_swap_is_not_planned_for_another_uav_before_it_is_free() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[0].sysid;
        let swap_time = d.stations[0].swap_time_s;
        assert_eq!(station(&w, &d, id).free_at_s, 0.0, "free before");
        // UAV 1 has been swapping for 10 s; the station says so.
        w.update_swap(&swap(1, id, SwapPhase::Swapping, 90));
        let mut v = w.vehicles[&1];
        v.stamp_us = 100 * S;
        w.update_vehicle(&v);
        report(&mut w, id, 3, Some(1), 100 * S);
        let (scn, _) = w.scenario(&d).unwrap();
        let si = scn.station_index(id).unwrap();
        let pad = &scn.stations[si];
        let expected = swap_time - 10.0 + take_off(&scn, &d, 1, pad);
        assert!(expected > swap_time - 10.0, "take-off counts");
        assert!(
            (pad.free_at_s - expected).abs() < 1e-9,
            "{} vs {expected}",
            pad.free_at_s
        );
        assert_eq!(pad.held_by, Some(1));
        // Another UAV's swap there before that is a broken rule ...
        let plan = early_swap(&scn, si, pad.free_at_s).expect("some early swap");
        let (v, _) = validate(&scn, &plan);
        assert!(
            v.iter()
                .any(|x| matches!(x, crate::Violation::PadBusy { station, .. } if *station == si)),
            "{v:?}"
        );
        // ... but the holder is never blocked by its own hold.
        assert_eq!(pad.free_at_for(1), 0.0);
        // Its pack is booked, the others are not.
        assert_eq!(pad.batteries, 2);
        // Later in the swap the pad is free sooner; once it is starting,
        // only the take-off is left.
        report(&mut w, id, 3, Some(1), 130 * S);
        let later = station(&w, &d, id).free_at_s;
        assert!((later - (expected - 30.0)).abs() < 1e-9, "{later}");
        w.update_swap(&swap(1, id, SwapPhase::Starting, 150));
        assert!((station(&w, &d, id).free_at_s - take_off(&scn, &d, 1, pad)).abs() < 1e-9);
    }

    #[test]
    fn a_uav_on_its_way_holds_the_pad_until_it_has_swapped_and_left() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[1].sysid;
        // UAV 2 leaves for the station; no station report names it yet.
        let mut v = w.vehicles[&2];
        v.rel_alt_m = 30.0;
        w.update_vehicle(&v);
        w.update_swap(&swap(2, id, SwapPhase::ToStation, 10));
        let (scn, _) = w.scenario(&d).unwrap();
        let pad = scn.stations.iter().find(|s| s.id == id).unwrap();
        let vc = &d.vehicles[1];
        let enu = EnuFrame::new(d.origin);
        let at = enu.to_local(v.lat_deg, v.lon_deg, v.rel_alt_m);
        let own = crate::Speeds {
            horizontal_mps: vc.speed_mps,
            vertical: vc.vertical(),
        };
        let flight = own.leg_time(&at, &pad.position, LegShape::LevelThenVertical);
        assert!(
            flight > 30.0 / vc.vertical().unwrap().descent_mps,
            "{flight}"
        );
        let expected = flight + d.stations[1].swap_time_s + take_off(&scn, &d, 2, pad);
        assert!(
            (pad.free_at_s - expected).abs() < 1e-9,
            "{} vs {expected}",
            pad.free_at_s
        );
        assert_eq!(pad.held_by, Some(2));
        // Once it is flying back, the pad is free.
        w.update_swap(&swap(2, id, SwapPhase::BackToPk, 200));
        assert_eq!(station(&w, &d, id).free_at_s, 0.0);
        assert_eq!(station(&w, &d, id).held_by, None);
        // Unless the bridge says it is still in the pad's air column,
        // climbing out of it (20 m up, right over it): free once the
        // climb is done and it is out of the column.
        let [lat, lon, _] = enu.to_geodetic(&pad.position);
        v.lat_deg = lat;
        v.lon_deg = lon;
        v.rel_alt_m = pad.position.z + 20.0;
        w.update_vehicle(&v);
        report(&mut w, id, 2, Some(2), 210 * S);
        let climb =
            (scn.uavs[1].route.points[1].z - v.rel_alt_m) / vc.vertical().unwrap().climb_mps;
        let expected = climb + PAD_AIRSPACE_M / vc.speed_mps;
        let now = station(&w, &d, id);
        // (Within 0.05 s: ENU is not level a few hundred metres from the
        // origin, by centimetres.)
        assert!(
            (now.free_at_s - expected).abs() < 0.05,
            "{} vs {expected}",
            now.free_at_s
        );
        assert_eq!(now.held_by, Some(2));
    }

    #[test]
    fn a_uav_waiting_on_the_pad_for_a_charge_is_not_counted_to_leave() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[2].sysid;
        let full = w.stations[&id].charged;
        w.update_swap(&swap(3, id, SwapPhase::Swapping, 50));
        report(&mut w, id, full, Some(3), 60 * S);
        assert!(
            station(&w, &d, id).free_at_s.is_finite(),
            "a swap under way"
        );
        // No charged pack left: it waits for one, as long as that takes.
        report(&mut w, id, 0, Some(3), 61 * S);
        let pad = station(&w, &d, id);
        assert_eq!((pad.free_at_s, pad.held_by), (f64::INFINITY, Some(3)));
    }

    #[test]
    fn a_parked_uav_blocks_the_pad() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[2].sysid;
        let full = w.stations[&id].charged;
        let (_, snap) = w.scenario(&d).unwrap();
        // UAV 3's swap failed on the pad: it waits there, disarmed.
        let mut failed = swap(3, id, SwapPhase::Failed, 50);
        failed.safe_action = SafeAction::HoldOnGround as u8;
        w.update_swap(&failed);
        report(&mut w, id, full, Some(3), 60 * S);
        let pad = station(&w, &d, id);
        assert_eq!(pad.free_at_s, f64::INFINITY);
        assert_eq!(pad.held_by, Some(3), "not blocked by its own hold");
        assert!(!pad.usable_for(1) && pad.usable_for(3));
        assert_eq!(
            w.replan_reason(&d, Some(&snap)),
            Some(ReplanReason::Pad(id))
        );
        // Busy with no UAV named (maintenance): nobody's, not usable.
        report(&mut w, id, full, Some(0), 70 * S);
        let pad = station(&w, &d, id);
        assert_eq!((pad.free_at_s, pad.held_by), (f64::INFINITY, None));
        // Free again.
        report(&mut w, id, full, None, 80 * S);
        assert_eq!(station(&w, &d, id).free_at_s, 0.0);
        assert_eq!(w.replan_reason(&d, Some(&snap)), None);
    }

    #[test]
    fn the_last_battery_is_never_planned_twice_across_a_replan() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[0].sysid;
        report(&mut w, id, 1, None, 0);
        assert_eq!(station(&w, &d, id).batteries, 1);
        // UAV 1 books the last pack: gone for the others in every phase.
        for (phase, t) in [
            (SwapPhase::ToStation, 1),
            (SwapPhase::Landing, 20),
            (SwapPhase::Swapping, 40),
        ] {
            w.update_swap(&swap(1, id, phase, t));
            report(&mut w, id, 1, Some(1), (t + 1) * S);
            assert_eq!(station(&w, &d, id).batteries, 0, "{phase:?}");
        }
        // Swapped at 100 s; the station's reports of the next 2 s may
        // still count the pack.
        w.update_swap(&swap(1, id, SwapPhase::CheckMission, 100));
        report(&mut w, id, 1, Some(1), 101 * S);
        assert_eq!(station(&w, &d, id).batteries, 0, "report lag");
        report(&mut w, id, 1, Some(1), 102 * S - 1);
        assert_eq!(station(&w, &d, id).batteries, 0, "report lag");
        // A report 2 s later has counted it out.
        report(&mut w, id, 0, Some(1), 102 * S);
        assert_eq!(station(&w, &d, id).batteries, 0);
        // With a second pack there: counted once, also after a later phase
        // change (the lag runs from leaving Swapping, not from it).
        report(&mut w, id, 1, Some(1), 103 * S);
        w.update_swap(&swap(1, id, SwapPhase::Starting, 103));
        assert_eq!(station(&w, &d, id).batteries, 1);
        // Seen first after Swapping (a planner started late): its own
        // stamp, which counts the pack longer, never shorter.
        let mut fresh = WorldModel {
            stations: w.stations.clone(),
            vehicles: w.vehicles.clone(),
            missions: w.missions.clone(),
            ..WorldModel::default()
        };
        fresh.update_swap(&swap(1, id, SwapPhase::Starting, 103));
        assert_eq!(station(&fresh, &d, id).batteries, 0);
    }

    #[test]
    fn stations_without_charged_batteries_stay_in_the_scenario() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[0].sysid;
        report(&mut w, id, 0, None, 0);
        w.stations.remove(&d.stations[1].sysid);
        let (scn, _) = w.scenario(&d).unwrap();
        assert_eq!(scn.stations.len(), d.stations.len());
        assert_eq!(scn.stations[0].batteries, 0);
        assert_eq!(scn.stations[1].batteries, 0, "never reported: none known");
    }

    #[test]
    fn a_pack_charged_before_anyone_can_land_is_counted() {
        let (d, mut w, _) = survey_world();
        let id = d.stations[0].sysid;
        let first = {
            let (scn, _) = w.scenario(&d).unwrap();
            let st = scn.stations.iter().find(|s| s.id == id).unwrap().clone();
            scn.uavs
                .iter()
                .map(|u| {
                    if u.grounded {
                        u.leg_time(1) + u.time_to_station(1, &st)
                    } else {
                        u.time_to_station(0, &st)
                    }
                })
                .fold(f64::INFINITY, f64::min)
        };
        assert!(first.is_finite() && first > 10.0, "{first}");
        let thr = d.bridge.charged_pct;
        // One slot, charging at 1 %/s (seen over 10 s), none charged.
        let slot = |w: &mut WorldModel, pct: u8, t_s: u64| {
            let mut st = w.stations[&id];
            st.slots = 1;
            st.slot_charge_pct = [StationState::EMPTY_SLOT; 16];
            st.slot_charge_pct[0] = pct;
            st.charged = u8::from(pct >= thr);
            st.stamp_us = t_s * S;
            w.update_station(&st);
        };
        // Reaches the threshold after the first landing could be: not counted.
        let far = thr - (first as u8 + 5);
        slot(&mut w, far - 10, 0);
        slot(&mut w, far, 10);
        assert_eq!(station(&w, &d, id).batteries, 0);
        // A pack that reaches it before: counted.
        let mut w2 = survey_world().1;
        let near = thr - (first as u8).saturating_sub(5).max(1);
        slot(&mut w2, near - 10, 0);
        slot(&mut w2, near, 10);
        assert_eq!(station(&w2, &d, id).batteries, 1);
    }

    #[test]
    fn waiting_for_pk_books_nothing() {
        let w = swap(1, 201, SwapPhase::WaitPk, 5);
        assert!(!books_battery(&w, None, None));
        let done = swap(1, 201, SwapPhase::Done, 5);
        assert!(books_battery(&done, None, None), "no report yet");
        assert!(books_battery(&done, None, Some(6 * S)));
        assert!(!books_battery(&done, None, Some(7 * S)));
        assert!(!books_battery(&done, Some(4 * S), Some(6 * S)));
    }
}

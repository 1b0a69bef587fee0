//! The guard's last choice before home or down: wait by a station whose
//! pad another UAV holds, and land right there if the wait outlasts the
//! charge, to hop onto the pad once it frees ([`super::relaunch`]).
//!
//! When no station keeps the reserve with its counted wait, the guard's
//! other choices leave the mission unfinished where the UAV ends: home
//! (an RTL across the whole area, 0.25 SoC in the built-in survey) or a
//! field. Waiting 25 m from a held pad (the bridge's WaitPad) costs only
//! the hover: if the holder leaves in time the swap goes on as any other;
//! if not, the UAV lands where it holds while it still has the charge for
//! the hop (take-off to `HOP_ALT_M`, 25 m, down onto the pad) above the
//! deployment's min SoC by the guard's margin (the relaunch reserves the
//! pad before it takes off: no other UAV can take it during the hop, so
//! the live reserve's allowance for finding another is not needed), and
//! the relaunch takes it there once the pad is free. Its mission goes on
//! either way.

use droneport_model::live::{SOC_REPORT_STEP, hold_point, hold_z, hop_cruise_z};
use droneport_model::{LegShape, Point, Scenario, Uav};

use super::guard::RESERVE_MARGIN;
use super::reservations::PadAvailability;

/// Report steps kept above the landing and the hop: the reported SoC is
/// whole percent (the true one up to a step higher), the live model plans
/// a step under the report, and PX4 lands slower than its descent rate
/// below 10 m.
const LAND_FLOOR_STEPS: f64 = 3.0 * SOC_REPORT_STEP;

/// Waiting by `station`'s held pad, landing there at `land_floor`.
#[derive(Debug, Clone, PartialEq)]
pub struct HoldOrLand {
    pub station: u8,
    /// SoC on arrival at the holding point.
    pub at_hold_soc: f64,
    /// Land where it holds once the reported SoC is at or below this:
    /// enough to land and then hop onto the pad above the deployment's min
    /// SoC by the guard's margin, [`LAND_FLOOR_STEPS`] to spare.
    pub land_floor: f64,
    /// SoC on the pad if the holder leaves when counted (`free_at_s`).
    pub counted_soc: f64,
}

/// The best [`HoldOrLand`] for UAV `u` leaving from Pk, reached `t_k` s
/// from now: among stations whose pad another UAV holds, the one where
/// the most hover is left after the counted wait (a held pad that frees
/// when counted with a pack for it before one that does not); `None` when
/// no holding point is reached with charge to hover at all above the
/// landing floor. `min_soc`: the deployment's (the hop's floor).
pub fn hold_or_land(
    scn: &Scenario,
    min_soc: f64,
    u: &Uav,
    k: usize,
    t_k: f64,
    avail: &impl Fn(u8) -> PadAvailability,
) -> Option<HoldOrLand> {
    let pk = u.route.points[k];
    let speeds = u.route.departure_speeds(k);
    scn.stations
        .iter()
        .filter(|st| {
            let a = avail(st.id);
            // Held by one waiting on it for a charge too (`free_at_s`
            // infinite): landed by it, the UAV is as safe as at home, and
            // goes onto the pad once it is free.
            !a.pad_free
        })
        .filter_map(|st| {
            let pad = st.position;
            let air = hold_point(pad, pk, hold_z(pad, pk.z));
            let arrive = t_k + speeds.leg_time(&pk, &air, LegShape::LevelThenVertical);
            let at_hold_soc = u.soc - u.soc_use(arrive);
            let land_floor = land_floor(u, k, air, pad, min_soc);
            // Hover left at the holding point, then the approach.
            let hover_s = (at_hold_soc - land_floor) * u.max_flight_time_s;
            let approach = speeds.leg_time(&air, &pad, LegShape::LevelThenVertical);
            let wait_s = (st.free_at_for(u.id) - arrive).max(0.0);
            let counted_soc = at_hold_soc - u.soc_use(wait_s + approach);
            // A pad that frees when counted, with a pack for it, first:
            // the most hover left after the wait; then the nearest.
            let counted = wait_s.is_finite() && avail(st.id).packs > 0;
            let score = if counted {
                hover_s - wait_s
            } else {
                at_hold_soc
            };
            (hover_s > 0.0).then_some((
                (counted, score),
                HoldOrLand {
                    station: st.id,
                    at_hold_soc,
                    land_floor,
                    counted_soc,
                },
            ))
        })
        .max_by(|a, b| a.0.0.cmp(&b.0.0).then(a.0.1.total_cmp(&b.0.1)))
        .map(|(_, h)| h)
}

/// The SoC at which UAV `u`, holding at `air` (its route's speeds from
/// Pk) by the held pad at `pad`, lands where it holds: enough to land and
/// then hop onto the pad above `min_soc` (the deployment's) by the guard's
/// margin, [`LAND_FLOOR_STEPS`] to spare.
pub fn land_floor(u: &Uav, k: usize, air: Point, pad: Point, min_soc: f64) -> f64 {
    let speeds = u.route.departure_speeds(k);
    let ground = Point::new(air.x, air.y, pad.z);
    let land = speeds.leg_time(&air, &ground, LegShape::LevelThenVertical);
    let hop = speeds.from_ground(&ground, hop_cruise_z(ground, pad, air.z), &pad);
    min_soc + RESERVE_MARGIN + u.soc_use(hop + land) + LAND_FLOOR_STEPS
}

#[cfg(test)]
mod tests;

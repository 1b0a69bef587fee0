//! Back out from where the bridge sent a UAV: one it sent home (RTL) or
//! down with its mission unfinished, because no pad was in reach then, is
//! sent out again once one is, without the planner.
//!
//! The UAV stands disarmed; every vehicle period it is judged on the live
//! scenario (it is there as a grounded UAV with its mission left):
//! - a plan's swap taken on for it (waiting for its Pk) needs it in the
//!   air: its mission is started, the swap then runs as planned;
//! - its mission ends above the live reserve by the guard's margin with
//!   the charge it has: its mission is started;
//! - a station no other UAV's planned swap counts on has a free pad and a
//!   pack, reached from the ground (take-off to the resume waypoint's
//!   altitude, or `HOP_ALT_M` for a pad within `HOP_RADIUS_M`, level,
//!   down) above the deployment's min SoC by the guard's margin (its pad
//!   and pack are reserved from the moment it is chosen,
//!   [`super::reservations::pad_holder`]: no other UAV takes them during
//!   the climb, so the live reserve's allowance for finding another pad is
//!   not needed):
//!   its mission is started (PX4 takes off vertically to the resume
//!   waypoint's altitude), and once it is up there the guard's swap to
//!   that station is taken on ([`Relaunch`]), as for any airborne UAV;
//!   with no pack anywhere, a free pad reached so is taken to wait on for
//!   one to charge;
//! - else it stays where it is, safe on the ground, looked at again later.
//!
//! Only UAVs the bridge itself sent home or down (`VehicleExec::sent_down`):
//! one an operator landed is the operator's. `bridge.relaunch = false`
//! turns it off.

use droneport_model::Scenario;
use droneport_model::live::hop_cruise_z;
use shared_types::ipc::SafeAction;

use super::guard::RESERVE_MARGIN;
use super::reservations::PadAvailability;
use super::{Bridge, GUARD_RETRY_MS, context, scaled_ms};
use crate::execution::VehicleInput;
use crate::protocol::{Command, CommandSender, Millis, Peer};
use crate::swap::{LANDED_ON_GROUND, SwapPhase};

/// A relaunch under way: the mission started, the guard's swap to
/// `station` taken on once the UAV has climbed to `climb_to_rel_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct Relaunch {
    pub station: u8,
    /// No pack there when chosen: it waits on the pad for one to charge.
    pub wait_for_pack: bool,
    /// SoC predicted on arrival, counted when it was chosen.
    pub predicted_soc: f64,
    /// Altitude above home (`rel_alt_m`) the take-off climbs to.
    pub climb_to_rel_m: f64,
    /// Given up (the guard judges it as any airborne UAV) if not up by then.
    pub until: Millis,
    pub reason: String,
}

/// Within this many metres of the take-off altitude the climb is done.
pub const CLIMBED_WITHIN_M: f64 = 1.0;

/// What a UAV standing on the ground with its mission unfinished does next.
#[derive(Debug, Clone, PartialEq)]
pub enum RelaunchChoice {
    /// Its charge finishes the mission: start it again.
    Resume { predicted_end: f64 },
    /// Take off and go to this station for a pack.
    Swap {
        station: u8,
        predicted_soc: f64,
        /// The take-off's climb from where it stands, metres: to the live
        /// scenario's z of P1, or a hop's (`droneport_model::live::HOP_ALT_M`
        /// over a pad close by).
        climb_m: f64,
        /// No pack there now: land on the pad and wait for one to charge.
        wait_for_pack: bool,
    },
}

/// The choice for grounded UAV `uav` of `scn` (the live scenario), or
/// `None` while staying on the ground is all there is. `avail` says what
/// each station offers it; `min_soc` is the deployment's (a hop's floor,
/// with the guard's margin; a mission resumed keeps the live reserve).
pub fn relaunch_choice(
    scn: &Scenario,
    uav: u8,
    min_soc: f64,
    avail: impl Fn(u8) -> PadAvailability,
) -> Option<RelaunchChoice> {
    let u = &scn.uavs[scn.uav_index(uav)?];
    if !u.grounded || u.route.points.len() < 2 {
        return None;
    }
    let end = u.soc - u.soc_use(u.original_time());
    if end >= scn.min_soc + RESERVE_MARGIN {
        return Some(RelaunchChoice::Resume { predicted_end: end });
    }
    let (p0, mission_z) = (u.route.points[0], u.route.points[1].z);
    // (station, SoC on arrival, climb, no pack: wait on the pad).
    let options: Vec<(u8, f64, f64, bool)> = scn
        .stations
        .iter()
        .filter(|st| {
            let a = avail(st.id);
            a.pad_free && !a.expected
        })
        .map(|st| {
            let cruise_z = hop_cruise_z(p0, st.position, mission_z);
            let left = u.soc - u.soc_use(u.time_to_station_from_ground(cruise_z, st));
            (
                st.id,
                left,
                (cruise_z - p0.z).max(0.0),
                avail(st.id).packs == 0,
            )
        })
        .collect();
    let floor = min_soc + RESERVE_MARGIN;
    tracing::debug!(
        uav,
        soc = u.soc,
        floor,
        ?options,
        "relaunch: stations free, SoC on arrival"
    );
    // A pack first; else a free pad to wait on for one to charge.
    options
        .into_iter()
        .filter(|o| o.1 >= floor)
        .max_by(|a, b| b.3.cmp(&a.3).then(a.1.total_cmp(&b.1)))
        .map(
            |(station, predicted_soc, climb_m, wait_for_pack)| RelaunchChoice::Swap {
                station,
                predicted_soc,
                climb_m,
                wait_for_pack,
            },
        )
}

impl Bridge {
    /// Every UAV the bridge sent home or down, standing disarmed with its
    /// mission unfinished, is judged by [`relaunch_choice`].
    pub(super) fn relaunch_pass(&mut self, now: Millis) {
        if !self.deployment.bridge.relaunch {
            return;
        }
        let ids: Vec<u8> = self.vehicles.keys().copied().collect();
        for id in ids {
            let v = &self.vehicles[&id];
            let s = *v.current();
            let reconciling = self.persist.as_ref().is_some_and(|p| p.is_pending(id));
            let ex = self.execs.get_mut(&id).expect("configured");
            if !ex.sent_down {
                continue;
            }
            let down = s.armed == 0 && s.landed_state == LANDED_ON_GROUND;
            if !down {
                if ex.down_seen && ex.relaunch.is_none() {
                    // Armed again by someone else: theirs now.
                    tracing::info!(uav = id, "armed by someone else: no relaunch");
                    ex.sent_down = false;
                    ex.down_seen = false;
                }
                continue;
            }
            ex.down_seen = true;
            let plan_swap = ex
                .swap
                .as_ref()
                .filter(|w| w.phase() == SwapPhase::WaitPk && !w.is_emergency())
                .map(|w| (w.order().station, w.order().mission_seq));
            if reconciling
                || ex.safe_cmd.is_some()
                || ex.relaunch.is_some()
                || ex.swap.is_some() && plan_swap.is_none()
                || now < ex.guard_at
                || s.link_ok == 0
                || !v.is_seen()
                || v.mission().is_none()
            {
                continue;
            }
            let (action, reason, relaunch) = if let Some((station, pk)) = plan_swap {
                let pk = pk.map_or("P0".to_string(), |k| format!("seq {k}"));
                (
                    SafeAction::ContinueMission,
                    format!(
                        "sent home or down earlier; the plan's swap at {pk} to station {station} \
                         needs it in the air: starting its mission from item {}",
                        s.mission_seq
                    ),
                    None,
                )
            } else {
                let Ok((scn, _)) = self.world.scenario(&self.deployment) else {
                    continue;
                };
                let choice = relaunch_choice(&scn, id, self.deployment.planner.min_soc, |st| {
                    self.availability(st, id)
                });
                let ex = self.execs.get_mut(&id).expect("configured");
                ex.guard_at = now.saturating_add(scaled_ms(GUARD_RETRY_MS, self.opts.time_scale));
                let soc = f64::from(s.soc);
                match choice {
                    None => {
                        tracing::debug!(uav = id, soc, "relaunch: no station in reach yet");
                        continue;
                    }
                    Some(RelaunchChoice::Resume { predicted_end }) => (
                        SafeAction::ContinueMission,
                        format!(
                            "sent home or down earlier; its mission now ends above the reserve \
                             (SoC {soc:.2}, {predicted_end:.2} at the end): starting it from \
                             item {}",
                            s.mission_seq
                        ),
                        None,
                    ),
                    Some(RelaunchChoice::Swap {
                        station,
                        predicted_soc,
                        climb_m,
                        wait_for_pack,
                    }) => {
                        let reason = format!(
                            "sent home or down earlier with its mission unfinished (SoC \
                             {soc:.2}): station {station} has a free pad (and a pack, or one to charge), \
                             {predicted_soc:.2} SoC on arrival from the ground: taking off \
                             for it"
                        );
                        let climb_s = climb_m / f64::from(s.mpc_tko_speed.max(0.3)) + 60.0;
                        let until = now.saturating_add(scaled_ms(
                            (climb_s * 1000.0) as Millis,
                            self.opts.time_scale,
                        ));
                        let r = Relaunch {
                            station,
                            wait_for_pack,
                            predicted_soc,
                            climb_to_rel_m: s.rel_alt_m + climb_m,
                            until,
                            reason: reason.clone(),
                        };
                        (SafeAction::DivertToStation, reason, Some(r))
                    }
                }
            };
            tracing::warn!(uav = id, ?action, "relaunch: {reason}");
            let ex = self.execs.get_mut(&id).expect("configured");
            ex.safe_cmd = Some(
                CommandSender::new(
                    Peer::autopilot(id),
                    Command::mission_start(s.mission_seq, 0),
                    now,
                    &mut self.out,
                )
                .with_local(self.opts.local),
            );
            ex.launch_cmd = true;
            ex.sent_down = false;
            ex.down_seen = false;
            ex.relaunch = relaunch;
            ex.report_decision(id, action, &reason);
            self.swap_changes(now, id);
        }
    }

    /// Every UAV relaunched toward a station ([`Relaunch`]) whose MISSION_START
    /// was accepted: [`Self::relaunch_step`].
    pub(super) fn relaunch_steps(&mut self, now: Millis) {
        let ids: Vec<u8> = self
            .execs
            .iter()
            .filter(|(_, ex)| ex.relaunch.is_some() && ex.safe_cmd.is_none())
            .map(|(id, _)| *id)
            .collect();
        for id in ids {
            self.relaunch_step(now, id);
        }
    }

    /// A UAV relaunched toward a station, climbing (PX4 reports it taking
    /// off): once up at the relaunch's altitude, the guard's swap to its
    /// station is taken on. Dropped (the guard judges the UAV as any
    /// other) when a plan's swap took over or the climb overran.
    fn relaunch_step(&mut self, now: Millis, id: u8) {
        let ex = self.execs.get_mut(&id).expect("configured");
        let Some(r) = ex.relaunch.clone() else {
            return;
        };
        if ex.swap.is_some() {
            ex.relaunch = None; // a plan's swap took over
            return;
        }
        let v = &self.vehicles[&id];
        let s = v.current();
        if s.armed == 0 || s.rel_alt_m + CLIMBED_WITHIN_M < r.climb_to_rel_m {
            if now < r.until {
                return;
            }
            tracing::warn!(
                uav = id,
                station = r.station,
                rel_alt_m = v.current().rel_alt_m,
                "relaunch: the take-off climb overran; the guard judges it"
            );
            ex.relaunch = None;
            return;
        }
        ex.relaunch = None;
        let ctx = context(&self.deployment, &self.opts, self.timeouts, &self.world);
        ctx.guard(
            r.station,
            r.wait_for_pack,
            r.predicted_soc,
            &r.reason,
            &VehicleInput::of(v),
            ex,
        );
        self.set_pad_clear(id);
        self.swap_changes(now, id);
    }

    /// A safe-action command ended, `accepted` or not: a relaunch whose
    /// MISSION_START was not accepted (or not answered) is tried again
    /// later.
    pub(super) fn on_safe_cmd_outcome(&mut self, now: Millis, id: u8, accepted: bool) {
        let ex = self.execs.get_mut(&id).expect("configured");
        ex.safe_cmd = None;
        if std::mem::take(&mut ex.launch_cmd) && !accepted {
            tracing::warn!(
                uav = id,
                "relaunch: MISSION_START not accepted; trying again later"
            );
            ex.relaunch = None;
            ex.sent_down = true;
            ex.guard_at = now.saturating_add(scaled_ms(GUARD_RETRY_MS, self.opts.time_scale));
        }
    }
}

#[cfg(test)]
mod tests;

//! The core's side of [`crate::persist`]: the record saved on every phase
//! change, and each UAV of a record found at start-up reconciled with what
//! the vehicle reports before anything is commanded to it.

use std::collections::BTreeMap;

use crate::VehicleTracker;
use crate::execution::{ExecContext, VehicleExec};
use crate::persist::{
    BridgeRecord, Observed, Reconciled, StateFile, UavRecord, pad_under, reconcile,
};
use crate::protocol::Millis;
use crate::swap::{SwapExecutor, VehicleView};

use super::reservations::{books_pack, holds_pad};

/// The state file and the UAVs still to reconcile.
#[derive(Debug)]
pub struct Persistence {
    file: StateFile,
    /// UAVs of the record found at start-up not yet reconciled: nothing is
    /// commanded to them until they are.
    pending: BTreeMap<u8, UavRecord>,
    /// Something to save.
    pub dirty: bool,
    /// The last save failed (logged once per failure streak).
    failing: bool,
}

impl Persistence {
    /// `record`: what the file held at start-up.
    pub fn new(file: StateFile, record: Option<BridgeRecord>) -> Self {
        let pending = record
            .map(|r| r.uavs.into_iter().map(|u| (u.sysid, u)).collect())
            .unwrap_or_default();
        Persistence {
            file,
            pending,
            dirty: true,
            failing: false,
        }
    }

    /// Whether `sysid` waits for its reconciliation.
    pub fn is_pending(&self, sysid: u8) -> bool {
        self.pending.contains_key(&sysid)
    }

    /// The drain rates of the start-up record, per UAV.
    pub fn drain_rates(&self) -> impl Iterator<Item = (u8, f64)> + '_ {
        self.pending
            .values()
            .filter_map(|u| Some((u.sysid, u.drain_rate_per_s?)))
    }

    /// Drops UAVs of the record that the deployment does not have.
    pub fn keep_only(&mut self, configured: impl Fn(u8) -> bool) {
        self.pending.retain(|id, _| {
            let keep = configured(*id);
            if !keep {
                tracing::warn!(
                    uav = id,
                    "state file names a UAV not in the deployment: ignored"
                );
            }
            keep
        });
    }

    /// Writes the record of `execs` if anything changed.
    /// `drain_rate`: what the bridge measured of each UAV's drain.
    pub fn save_if_dirty(
        &mut self,
        execs: &BTreeMap<u8, VehicleExec>,
        drain_rate: impl Fn(u8) -> Option<f64>,
    ) {
        if !self.dirty {
            return;
        }
        let uavs = execs
            .iter()
            .map(|(id, ex)| match self.pending.get(id) {
                // Not reconciled yet: what the file said stays.
                Some(r) => r.clone(),
                None => UavRecord {
                    drain_rate_per_s: drain_rate(*id),
                    ..record_of(*id, ex)
                },
            })
            .collect();
        match self.file.save(&BridgeRecord::new(uavs)) {
            Ok(()) => {
                self.dirty = false;
                if self.failing {
                    tracing::info!(path = %self.file.path().display(), "state file saved again");
                }
                self.failing = false;
            }
            Err(e) => {
                if !self.failing {
                    tracing::error!(path = %self.file.path().display(), "cannot save the bridge state: {e}");
                }
                self.failing = true;
            }
        }
    }

    /// Reconciles `sysid` if it waits and its vehicle reports enough;
    /// returns what was decided (logged here with the reason).
    pub fn try_reconcile(
        &mut self,
        now: Millis,
        v: &VehicleTracker,
        pads: &[(u8, [f64; 3])],
        ctx: &ExecContext<'_>,
        ex: &mut VehicleExec,
    ) -> Option<Reconciled> {
        let rec = self.pending.get(&v.sysid())?;
        if !v.is_seen() {
            return None;
        }
        let s = v.current();
        let obs = Observed::of(s, pad_under(s, pads.iter().copied()));
        let r = reconcile(rec, &obs);
        let uav = v.sysid();
        match &r {
            Reconciled::NotYet { reason } => {
                tracing::debug!(uav, "restart: waiting to reconcile: {reason}");
                return None;
            }
            Reconciled::Nothing { reason } => {
                tracing::info!(uav, "restart: nothing to resume: {reason}");
            }
            Reconciled::SafeAction { reason } => {
                tracing::warn!(uav, "restart: handed to the safe action: {reason}");
            }
            Reconciled::Unplanned { reason } => {
                tracing::warn!(uav, "restart: swap not resumed: {reason}");
            }
            Reconciled::Resume { at, reason } => {
                let swap = rec
                    .swap
                    .as_ref()
                    .expect("reconcile resumes a recorded swap");
                let vc = ctx.deployment.vehicles.iter().find(|c| c.sysid == uav);
                let view = VehicleView::new(s, v.home());
                let resumed = vc.ok_or("vehicle not configured").and_then(|vc| {
                    SwapExecutor::resume(
                        swap,
                        uav,
                        *at,
                        ctx.local,
                        &view,
                        ctx.flight_model(vc, s),
                        ctx.timeouts,
                        now,
                    )
                    .map_err(|_| "record not resumable")
                });
                match resumed {
                    Ok(e) => {
                        tracing::warn!(
                            uav,
                            station = swap.station,
                            phase = ?at.phase,
                            "restart: swap resumed: {reason}"
                        );
                        ex.swap = Some(
                            e.with_on_failure(ctx.deployment.bridge.on_failure)
                                .with_restore_home(ctx.deployment.bridge.restore_home)
                                .with_autopilot(v.autopilot()),
                        );
                    }
                    Err(why) => {
                        tracing::error!(uav, station = swap.station, "restart: {why}: {reason}");
                    }
                }
            }
        }
        ex.started = rec.mission_started;
        ex.sent_down = rec.sent_down;
        self.pending.remove(&uav);
        self.dirty = true;
        Some(r)
    }
}

/// What is saved of one UAV.
pub fn record_of(sysid: u8, ex: &VehicleExec) -> UavRecord {
    let swap = ex.swap.as_ref();
    let at = |f: fn(crate::swap::SwapPhase) -> bool| {
        swap.filter(|s| f(s.phase())).map(|s| s.order().station)
    };
    UavRecord {
        sysid,
        swap: swap.filter(|s| !s.phase().is_final()).map(|s| s.record()),
        reserved_pad: at(holds_pad),
        reserved_battery: at(books_pack),
        mission_started: ex.started,
        drain_rate_per_s: None,
        sent_down: ex.sent_down,
    }
}

//! Restarts lose nothing: the bridge's execution state on disk, and what
//! a restarted bridge does with it.
//!
//! - [`record`]: the persisted [`BridgeRecord`] (per UAV: swap phase,
//!   plan and planner epoch, station, Pk and resume seq, reservations, the
//!   mission copy, home before the swap, SoC on landing), JSON, versioned.
//! - [`file`]: [`StateFile`], `<state_dir>/bridge-state.json` (the
//!   deployment's `[bridge] state_dir`), written atomically: temp file,
//!   fsync, rename, fsync of the directory.
//! - [`reconcile`]: sans IO, each UAV's record against what the vehicle
//!   reports ([`Observed`]) before anything is commanded: resume the swap
//!   in a phase ([`crate::swap::SwapExecutor::resume`]), leave it alone,
//!   hand it to the safe-action logic, or drop the swap as contradicted.
//!
//! - [`signing`]: [`TimestampFile`], `<state_dir>/signing-timestamp`, the
//!   MAVLink signing timestamp reserved ahead of every one signed.
//!
//! The bridge saves on every phase change (and on every reservation or
//! `--start-missions` change), so the file is at most one step behind.

pub mod file;
pub mod reconcile;
pub mod record;
pub mod signing;

pub use file::{FILE_NAME, LoadError, SaveError, StateFile, parse as parse_record};
pub use reconcile::{Observed, Reconciled, ResumeAt, pad_under, reconcile};
pub use record::{BridgeRecord, FORMAT_VERSION, MissionCopy, UavRecord, UavSwapRecord};
pub use signing::{TimestampError, TimestampFile};

#[cfg(test)]
mod tests;

//! The persisted record: what the bridge knows of each UAV's execution
//! that the vehicles cannot tell it again after a restart (which plan and
//! station, where to resume, its own copy of the mission, home before the
//! swap, the SoC on landing, reservations).
//!
//! JSON through serde. Floats that may be NaN (unset mission params, an
//! unknown SoC) are written as `null`: JSON has no NaN.

use serde::{Deserialize, Serialize};
use shared_types::MissionItem;
use shared_types::ipc::SwapPhase;

/// The version of the file layout; a file of another version is refused
/// (a [`super::LoadError::Version`]), never half read.
pub const FORMAT_VERSION: u32 = 1;

/// The whole file: one per bridge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeRecord {
    /// Always [`FORMAT_VERSION`] when written by this bridge.
    pub format_version: u32,
    /// Wall clock when it was written, ms since the Unix epoch (for logs:
    /// how old the state a restart starts from is).
    pub saved_at_unix_ms: u64,
    /// One per UAV of the deployment, by sysid.
    pub uavs: Vec<UavRecord>,
}

impl BridgeRecord {
    /// A record of `uavs`, stamped with the wall clock now.
    pub fn new(uavs: Vec<UavRecord>) -> Self {
        let saved_at_unix_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        BridgeRecord {
            format_version: FORMAT_VERSION,
            saved_at_unix_ms,
            uavs,
        }
    }

    /// The record of UAV `sysid`, if any.
    pub fn uav(&self, sysid: u8) -> Option<&UavRecord> {
        self.uavs.iter().find(|u| u.sysid == sysid)
    }
}

/// One UAV's execution state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavRecord {
    /// MAVLink system id.
    pub sysid: u8,
    /// The swap being executed (or pending at WaitPk); `None`: no swap.
    pub swap: Option<UavSwapRecord>,
    /// Station (sysid) whose pad this UAV holds reserved; `None` when none.
    pub reserved_pad: Option<u8>,
    /// Station (sysid) one of whose charged batteries is reserved for
    /// this UAV; `None` when none.
    pub reserved_battery: Option<u8>,
    /// `--start-missions` already started this UAV's mission: it is never
    /// started again from seq 0 after a restart.
    pub mission_started: bool,
    /// SoC use per (simulated) second measured of this UAV's packs: a
    /// restarted bridge judges a fast-draining UAV by it, not by the
    /// configured flight time, until a new pack has evidence of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drain_rate_per_s: Option<f64>,
    /// The bridge sent it home or down with its mission unfinished: a
    /// restarted bridge may still send it out again (`core::relaunch`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub sent_down: bool,
}

impl UavRecord {
    /// A UAV with nothing under way.
    pub fn idle(sysid: u8) -> Self {
        UavRecord {
            sysid,
            swap: None,
            reserved_pad: None,
            reserved_battery: None,
            mission_started: false,
            sent_down: false,
            drain_rate_per_s: None,
        }
    }
}

/// A running swap, as [`crate::swap::SwapExecutor::record`] gives it and
/// [`crate::swap::SwapExecutor::resume`] takes it back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavSwapRecord {
    /// The phase it was in (by name, e.g. `"ToStation"`).
    #[serde(with = "phase_name")]
    pub phase: SwapPhase,
    /// The plan it came from (0: the reserve guard).
    pub plan_id: u64,
    /// The epoch of the planner that published the plan (0 when unknown or
    /// for the guard): a restarted planner's plan ids start again.
    pub planner_epoch: u64,
    /// Target station (sysid).
    pub station: u8,
    /// The station's pad `[lat, lon, alt above the origin]`.
    pub pad: [f64; 3],
    /// The station's swap time, seconds (the Swapping time limit).
    pub swap_time_s: f64,
    /// Seq of Pk; `None`: a swap that left at once (P0).
    pub mission_seq: Option<u16>,
    /// The mission item it resumes at.
    pub resume_seq: u16,
    /// Cruise altitude AMSL of the detour, metres.
    pub cruise_amsl_m: f64,
    /// Home `[lat, lon, alt AMSL]` before the swap (restored after it).
    pub home: Option<[f64; 3]>,
    /// SoC when it stood disarmed on the pad (the swap is seen as a jump
    /// from it); `None` before the landing.
    pub soc_landed: Option<f32>,
    /// SoC when it left its mission for the station; `None` before.
    pub soc_left: Option<f32>,
    /// The bridge's copy of the mission, uploaded again if the vehicle
    /// lost it.
    pub mission: MissionCopy,
    /// The reserve guard's swap (its SoC checks only warn).
    #[serde(default)]
    pub emergency: bool,
    /// Lands and waits on the pad for a pack to charge.
    #[serde(default)]
    pub wait_for_pack: bool,
    /// Left with no waypoint ahead: parks on the pad when the return from
    /// it ends below min SoC.
    #[serde(default)]
    pub survey_flown: bool,
    /// The guard's hold by a held pad: lands where it holds at this SoC
    /// (`SwapExecutor::set_land_floor`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub land_floor: Option<f64>,
}

/// The bridge's copy of a vehicle's mission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionCopy {
    /// MISSION_CURRENT / MISSION_ACK `opaque_id` it had on board (0: unknown).
    pub opaque_id: u32,
    /// The items, in seq order.
    #[serde(with = "items")]
    pub items: Vec<MissionItem>,
}

/// `SwapPhase` by its name: readable, and stable if the wire codes move.
mod phase_name {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};
    use shared_types::ipc::SwapPhase;

    pub fn serialize<S: Serializer>(p: &SwapPhase, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("{p:?}"))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<SwapPhase, D::Error> {
        let name = String::deserialize(d)?;
        (0..=u8::MAX)
            .map_while(SwapPhase::from_code)
            .find(|p| format!("{p:?}") == name)
            .ok_or_else(|| D::Error::custom(format!("unknown swap phase {name:?}")))
    }
}

/// Mission items with NaN params as `null`.
mod items {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use shared_types::MissionItem;

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Item {
        seq: u16,
        current: bool,
        frame: u8,
        command: u16,
        /// `null`: NaN ("unset, keep the current value").
        params: [Option<f64>; 7],
        autocontinue: bool,
    }

    pub fn serialize<S: Serializer>(v: &[MissionItem], s: S) -> Result<S::Ok, S::Error> {
        let mirror: Vec<Item> = v
            .iter()
            .map(|it| Item {
                seq: it.seq,
                current: it.current,
                frame: it.frame,
                command: it.command,
                params: it.params.map(|p| (!p.is_nan()).then_some(p)),
                autocontinue: it.autocontinue,
            })
            .collect();
        mirror.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<MissionItem>, D::Error> {
        let mirror = Vec::<Item>::deserialize(d)?;
        Ok(mirror
            .into_iter()
            .map(|it| MissionItem {
                seq: it.seq,
                current: it.current,
                frame: it.frame,
                command: it.command,
                params: it.params.map(|p| p.unwrap_or(f64::NAN)),
                autocontinue: it.autocontinue,
            })
            .collect())
    }
}

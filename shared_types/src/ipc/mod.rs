//! The IPC contract between Droneport processes over iceoryx2: payload
//! types, message codec, service names and QoS. The README of this crate
//! is the service catalogue; this module is its one implementation.
//!
//! Two kinds of payload:
//! - fixed-size `#[repr(C)]` structs ([`VehicleState`], [`StationState`],
//!   [`SwapStatus`]) for state, readable zero-copy from Rust, C or Python;
//! - postcard-encoded byte slices ([`MissionMsg`], [`PlanMsg`]) behind a
//!   header with magic, kind and schema version, for variable-size data.
//!
//! Every payload carries a schema version, and a mismatch is refused with
//! a log line, never misread.
//!
//! ```
//! use shared_types::PlanStatus;
//! use shared_types::ipc::{DecodeError, MissionMsg, PlanMsg, decode, encode_to_vec};
//!
//! let plan = PlanMsg {
//!     plan_id: 1,
//!     planner_epoch: 1,
//!     based_on_state_version: 42,
//!     status: PlanStatus::Optimal,
//!     energy_soc: 0.0,
//!     bound: 0.0,
//!     swaps: vec![],
//!     created_us: 0,
//! };
//! let bytes = encode_to_vec(&plan)?;
//! assert_eq!(decode::<PlanMsg>(&bytes)?, plan);
//! // Bytes of one kind are never read as another.
//! assert!(matches!(decode::<MissionMsg>(&bytes), Err(DecodeError::WrongKind { .. })));
//! # Ok::<_, Box<dyn std::error::Error>>(())
//! ```

mod domain;
mod limits;
mod messages;
mod names;
mod origin;
mod owner;
mod ports;
mod station;
mod swap;
mod vehicle;

pub use domain::{DomainError, domain_config};
pub use limits::{event_differences, pubsub_differences};
pub use messages::{
    DecodeError, EncodeError, HEADER_LEN, Header, MAGIC, Message, MissionMsg, MsgKind, PlanMsg,
    PlanSwap, decode, encode, encode_to_vec, encoded_len, peek_header,
};
pub use names::{DEFAULT_PREFIX, PrefixError, ServiceNames};
pub use origin::{Admission, Origin, SenderPin, describe_node, describe_state, node_is_alive};
pub use owner::{OwnerError, Restricted, SHM_DIR, restrict_to_owner, shm_files};
pub use ports::{
    EVENT_QOS, EventQos, MISSION_QOS, PLAN_QOS, PubSubQos, PublishError, ReceiveMsgError,
    STATION_STATE_QOS, SWAP_STATUS_QOS, ServiceError, VEHICLE_STATE_QOS, drain_state,
    drain_state_from, event_service, message_publisher, mission_service, next_msg, next_msg_from,
    plan_service, publish_msg, receive_msg, receive_msg_from, receive_state, receive_state_from,
    state_publisher, station_state_service, subscriber, swap_status_service, vehicle_state_service,
};
pub use station::StationState;
pub use swap::{SafeAction, SwapPhase, SwapStatus};
pub use vehicle::{LandedState, VEHICLE_PARAMS, VehicleState};

/// Version of the contract as a whole, the `v3` in every service name.
/// Bump it when services are removed or change pattern or QoS, so that old
/// and new processes meet on different names instead of failing; a new
/// service (one old processes never open) needs no bump.
pub const CONTRACT_VERSION: u16 = 3;

/// A fixed-size payload that carries its own schema version.
pub trait Versioned {
    /// Bump on any layout change, together with the `::vN` suffix of the
    /// payload's `type_name`.
    const SCHEMA_VERSION: u16;
    /// Payload name for log lines.
    const NAME: &'static str;
    /// The version this sample was written with.
    fn schema_version(&self) -> u16;
}

/// A received fixed-size sample was written with another schema version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "{payload} sample refused: schema version {found}, this process understands {expected} \
     (publisher built against another contract version)"
)]
pub struct SchemaMismatch {
    pub payload: &'static str,
    pub expected: u16,
    pub found: u16,
}

/// Returns `sample` if its schema version is ours; otherwise refuses it
/// and logs why: one WARN line the first time a payload type arrives with
/// a given wrong version, DEBUG afterwards (state comes at 10 Hz per
/// vehicle; a warning per sample would bury everything else).
///
/// The type name already keeps other layouts off the service, so this
/// catches a publisher that writes a wrong version into a matching layout
/// (a bug, or a hand-made C or Python struct).
pub fn check_schema<T: Versioned>(sample: &T) -> Result<&T, SchemaMismatch> {
    let found = sample.schema_version();
    if found == T::SCHEMA_VERSION {
        return Ok(sample);
    }
    let e = SchemaMismatch {
        payload: T::NAME,
        expected: T::SCHEMA_VERSION,
        found,
    };
    if first_mismatch(T::NAME, found) {
        tracing::warn!("{e}; further ones are logged at DEBUG");
    } else {
        tracing::debug!("{e}");
    }
    Err(e)
}

/// Whether (payload, version) is refused for the first time in this process.
fn first_mismatch(payload: &'static str, found: u16) -> bool {
    use std::sync::Mutex;
    static SEEN: Mutex<Vec<(&'static str, u16)>> = Mutex::new(Vec::new());
    let mut seen = SEEN.lock().unwrap_or_else(|p| p.into_inner());
    if seen.contains(&(payload, found)) {
        false
    } else {
        seen.push((payload, found));
        true
    }
}

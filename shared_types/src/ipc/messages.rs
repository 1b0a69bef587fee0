//! Variable-size messages (missions, plans) for the `[u8]` services:
//! a fixed 8-byte header, then the postcard encoding of the message.
//!
//! Header, little-endian:
//!
//! | bytes | content |
//! |---|---|
//! | 0..4 | magic `b"DPRT"` |
//! | 4..6 | schema version of the message kind (u16) |
//! | 6 | kind ([`MsgKind`]) |
//! | 7 | reserved, 0 |
//!
//! The header is checked before postcard sees a byte, so a message of
//! another kind or schema is refused by name instead of being misread:
//! postcard has no field tags and would happily decode garbage.

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::mission::MissionItem;
use crate::plan::{PlanStatus, SwapRecord};

/// First four bytes of every encoded message.
pub const MAGIC: [u8; 4] = *b"DPRT";
/// Bytes before the postcard body.
pub const HEADER_LEN: usize = 8;

/// What an encoded message is; byte 6 of the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MsgKind {
    /// [`MissionMsg`].
    Mission = 1,
    /// [`PlanMsg`].
    Plan = 2,
}

impl MsgKind {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::Mission),
            2 => Some(Self::Plan),
            _ => None,
        }
    }
}

impl core::fmt::Display for MsgKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Mission => "mission",
            Self::Plan => "plan",
        })
    }
}

/// A message that travels over a `[u8]` service.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: MsgKind;
    /// Bump on any change of the Rust type (fields added, removed,
    /// reordered or retyped): postcard encodes by position.
    const SCHEMA_VERSION: u16;
}

/// The decoded fixed header of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub schema_version: u16,
    /// Raw kind byte; see [`MsgKind::from_u8`].
    pub kind: u8,
}

/// The mission a vehicle has on board, as the bridge last downloaded it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionMsg {
    /// MAVLink system id of the vehicle.
    pub sysid: u8,
    /// Bridge's counter of this vehicle's mission changes; a
    /// `VehicleState` with the same `mission_version` describes progress on
    /// exactly these items.
    pub mission_version: u32,
    /// MAVLink mission `opaque_id` (0 when the autopilot does not report one).
    pub opaque_id: u32,
    /// Items in `seq` order.
    pub items: Vec<MissionItem>,
}

impl Message for MissionMsg {
    const KIND: MsgKind = MsgKind::Mission;
    const SCHEMA_VERSION: u16 = 1;
}

/// One swap of a plan. Times are seconds from the plan's time origin: the
/// moment of the state snapshot it was computed from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanSwap {
    /// sysid of the UAV.
    pub uav: u8,
    /// sysid of the station.
    pub station: u8,
    /// Route index k (FORMAT.md): the swap starts on reaching Pk.
    pub after_waypoint: u32,
    /// Mission seq of Pk; `None` for P0 (where the UAV is now).
    pub mission_seq: Option<u16>,
    /// Leaves the route at Pk, s.
    pub depart_s: f64,
    /// Reaches the station, s.
    pub arrive_station_s: f64,
    /// Back at Pk with a fresh battery, s.
    pub resume_s: f64,
}

/// The planner's records carry `usize` route indices; a route longer than
/// `u32::MAX` points does not exist, so the conversion saturates.
impl From<&SwapRecord> for PlanSwap {
    fn from(r: &SwapRecord) -> Self {
        Self {
            uav: r.uav,
            station: r.station,
            after_waypoint: u32::try_from(r.after_waypoint).unwrap_or(u32::MAX),
            mission_seq: r.mission_seq,
            depart_s: r.depart_s,
            arrive_station_s: r.arrive_station_s,
            resume_s: r.resume_s,
        }
    }
}

/// A battery-swap plan, as the planner publishes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanMsg {
    /// Planner's counter, from 1 in each epoch; within an epoch a later
    /// plan supersedes every earlier one.
    pub plan_id: u64,
    /// Nonzero, fresh per planner process start. A consumer orders plans
    /// by epoch change first (a plan of another epoch than the last one
    /// taken is the newest: a restarted planner counts `plan_id` from 1
    /// again), then by `plan_id` within the epoch.
    pub planner_epoch: u64,
    /// The newest `state_version` among the vehicle and station states
    /// the planner had consumed when it solved (the latest sample of each,
    /// used in the scenario or not). A state with a higher version is
    /// newer than the plan.
    pub based_on_state_version: u64,
    pub status: PlanStatus,
    /// Objective: sum of the swaps' round-trip energy, in SoC.
    pub energy_soc: f64,
    /// Proven lower bound on `energy_soc` (= it when optimal).
    pub bound: f64,
    pub swaps: Vec<PlanSwap>,
    /// Planner's monotonic clock at publication, µs (for latency logs).
    pub created_us: u64,
}

impl Message for PlanMsg {
    const KIND: MsgKind = MsgKind::Plan;
    /// 2: `planner_epoch` added.
    const SCHEMA_VERSION: u16 = 2;
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The buffer is shorter than the encoded message.
    #[error("{kind} message needs {needed} bytes, the buffer holds {capacity}")]
    BufferTooSmall {
        kind: MsgKind,
        needed: usize,
        capacity: usize,
    },
    /// postcard refused the value (cannot happen for the types here; kept
    /// so that a future field type that can fail is reported, not panicked on).
    #[error("cannot encode {kind} message: {detail}")]
    Serialize { kind: MsgKind, detail: String },
}

/// Why received bytes were refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes than the header, or the body ends early.
    #[error("message truncated: {len} bytes, {what}")]
    Truncated { len: usize, what: &'static str },
    /// The first four bytes are not [`MAGIC`]: not a Droneport message at all.
    #[error("not a Droneport message: magic {found:02x?}, expected {MAGIC:02x?}")]
    BadMagic { found: [u8; 4] },
    /// A message of another kind (or an unknown kind byte).
    #[error("wrong message kind: expected {expected} ({}), found {found}", *expected as u8)]
    WrongKind { expected: MsgKind, found: u8 },
    /// Same kind, other schema version: the publisher was built against
    /// another contract and its bytes must not be interpreted.
    #[error(
        "{kind} message schema mismatch: expected version {expected}, found {found} \
         (publisher built against another contract version)"
    )]
    SchemaMismatch {
        kind: MsgKind,
        expected: u16,
        found: u16,
    },
    /// The header is right but the body is not a valid encoding.
    #[error("malformed {kind} message body: {detail}")]
    Malformed { kind: MsgKind, detail: String },
    /// Bytes left after a complete body: a length or layout disagreement.
    #[error("{kind} message has {extra} trailing bytes after its body")]
    TrailingBytes { kind: MsgKind, extra: usize },
}

/// Size of `msg` once encoded (header included), to size a loan.
pub fn encoded_len<M: Message>(msg: &M) -> Result<usize, EncodeError> {
    postcard::serialize_with_flavor::<M, _, usize>(msg, postcard::ser_flavors::Size::default())
        .map(|n| n + HEADER_LEN)
        .map_err(|e| EncodeError::Serialize {
            kind: M::KIND,
            detail: e.to_string(),
        })
}

/// Encodes `msg` into `buf`; returns the written prefix of `buf`.
pub fn encode<'a, M: Message>(msg: &M, buf: &'a mut [u8]) -> Result<&'a [u8], EncodeError> {
    let too_small = |buf_len: usize| -> EncodeError {
        match encoded_len(msg) {
            Ok(needed) => EncodeError::BufferTooSmall {
                kind: M::KIND,
                needed,
                capacity: buf_len,
            },
            Err(e) => e,
        }
    };
    let capacity = buf.len();
    if capacity < HEADER_LEN {
        return Err(too_small(capacity));
    }
    let (head, body) = buf.split_at_mut(HEADER_LEN);
    head[..4].copy_from_slice(&MAGIC);
    head[4..6].copy_from_slice(&M::SCHEMA_VERSION.to_le_bytes());
    head[6] = M::KIND as u8;
    head[7] = 0;
    let body_len = match postcard::to_slice(msg, body) {
        Ok(b) => b.len(),
        Err(postcard::Error::SerializeBufferFull) => return Err(too_small(capacity)),
        Err(e) => {
            return Err(EncodeError::Serialize {
                kind: M::KIND,
                detail: e.to_string(),
            });
        }
    };
    Ok(&buf[..HEADER_LEN + body_len])
}

/// Encodes `msg` into a new vector.
pub fn encode_to_vec<M: Message>(msg: &M) -> Result<Vec<u8>, EncodeError> {
    let mut buf = vec![0u8; encoded_len(msg)?];
    let n = encode(msg, &mut buf)?.len();
    buf.truncate(n);
    Ok(buf)
}

/// Reads the fixed header only: for monitors that log any message.
pub fn peek_header(bytes: &[u8]) -> Result<Header, DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Truncated {
            len: bytes.len(),
            what: "shorter than the 8-byte header",
        });
    }
    let found = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if found != MAGIC {
        return Err(DecodeError::BadMagic { found });
    }
    Ok(Header {
        schema_version: u16::from_le_bytes([bytes[4], bytes[5]]),
        kind: bytes[6],
    })
}

/// Decodes a message of type `M`, refusing anything else by name.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let header = peek_header(bytes)?;
    if header.kind != M::KIND as u8 {
        return Err(DecodeError::WrongKind {
            expected: M::KIND,
            found: header.kind,
        });
    }
    if header.schema_version != M::SCHEMA_VERSION {
        return Err(DecodeError::SchemaMismatch {
            kind: M::KIND,
            expected: M::SCHEMA_VERSION,
            found: header.schema_version,
        });
    }
    match postcard::take_from_bytes::<M>(&bytes[HEADER_LEN..]) {
        Ok((msg, [])) => Ok(msg),
        Ok((_, rest)) => Err(DecodeError::TrailingBytes {
            kind: M::KIND,
            extra: rest.len(),
        }),
        Err(postcard::Error::DeserializeUnexpectedEnd) => Err(DecodeError::Truncated {
            len: bytes.len(),
            what: "body ends before the message is complete",
        }),
        Err(e) => Err(DecodeError::Malformed {
            kind: M::KIND,
            detail: e.to_string(),
        }),
    }
}

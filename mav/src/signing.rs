//! MAVLink 2 message signing of one link, as the bridge and the simulator
//! both apply it: the mavlink crate's [`SigningData`] signs and verifies
//! (SHA-256 over key, frame, link id and timestamp; per-stream timestamps
//! must rise), and this module adds what the crate leaves to its user:
//!
//! - why a frame was refused ([`Refusal`]), so links can count each reason;
//! - MAVLink 1 refused unless the link allows it;
//! - signing a frame already encoded (the station's patched BATTERY_STATUS);
//! - a timestamp floor at start ([`LinkSigner::new`]) and the highest
//!   timestamp used ([`LinkSigner::highest_timestamp`]), so that a caller
//!   can persist it and never sign with an older one after a restart
//!   ([`TimestampLease`]).

use std::sync::atomic::{AtomicU64, Ordering};

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, Message, SigningConfig, SigningData};

/// MAVLink 2 `incompat_flags` bit: the frame carries a signature.
const IFLAG_SIGNED: u8 = 0x01;
/// MAVLink 2 header length before the payload.
const HEADER_LEN: usize = 10;
/// Signature block after the CRC: link id, 6-byte timestamp, 6-byte value.
const SIGNATURE_LEN: usize = 13;

/// One link's secret key, 32 bytes (MAVLink's `secret_key`).
pub type Key = [u8; 32];

/// Why a frame was refused by a signed link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// A MAVLink 1 frame, which cannot carry a signature, on a link that
    /// does not allow MAVLink 1.
    #[error("MAVLink 1 frame on a signed link")]
    Mavlink1,
    /// A MAVLink 2 frame without a signature.
    #[error("unsigned MAVLink 2 frame on a signed link")]
    Unsigned,
    /// A signature that is not the key's: another key, or altered bytes.
    #[error("bad signature (another key, or altered bytes)")]
    BadSignature,
    /// A signature of the key, but its timestamp is not newer than the
    /// stream's last one (or a new stream more than a minute behind): a
    /// replay.
    #[error("replayed or stale signature timestamp")]
    Replayed,
}

/// Signing state of one link: verifies what arrives, signs what is sent.
pub struct LinkSigner {
    key: Key,
    data: SigningData,
    allow_mavlink1: bool,
    /// The highest timestamp signed or accepted so far.
    highest: AtomicU64,
}

impl std::fmt::Debug for LinkSigner {
    /// Never shows the key.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkSigner")
            .field("allow_mavlink1", &self.allow_mavlink1)
            .field("highest", &self.highest_timestamp())
            .finish_non_exhaustive()
    }
}

/// The current MAVLink signing timestamp: units of 10 µs since
/// 2015-01-01 00:00 UTC (the crate's own clock, 0 before then).
pub fn now_timestamp() -> u64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0);
    u64::try_from(now.saturating_sub(1_420_070_400 * 1_000_000) / 10).unwrap_or(u64::MAX)
}

impl LinkSigner {
    /// A link that signs with `key` as `link_id`, accepts only frames
    /// signed with `key` (MAVLink 1 too if `allow_mavlink1`), and never
    /// signs with a timestamp at or below `floor` (the last one a previous
    /// run may have used; 0 for none).
    pub fn new(key: Key, link_id: u8, allow_mavlink1: bool, floor: u64) -> LinkSigner {
        let data = SigningData::from_config(SigningConfig::new(key, link_id, true, false));
        let signer = LinkSigner {
            key,
            data,
            allow_mavlink1,
            highest: AtomicU64::new(floor),
        };
        if floor > 0 {
            // The crate keeps its clock private; a frame of our own with
            // that timestamp, verified, raises it (system id 0 is nobody's).
            let mut seed = raw_frame(0, 0, 0, &MavMessage::HEARTBEAT(Default::default()));
            set_signed(
                &mut seed,
                MavMessage::HEARTBEAT(Default::default()).message_id(),
            );
            let mut raw = to_raw(&seed);
            raw.signature_timestamp_bytes_mut()
                .copy_from_slice(&(floor + 1).to_le_bytes()[..6]);
            *raw.signature_link_id_mut() = link_id;
            let mut value = [0u8; 6];
            raw.calculate_signature(&signer.key, &mut value);
            raw.signature_value_mut().copy_from_slice(&value);
            // Refused only when the floor is over a minute behind the
            // clock, which is then ahead of it anyway.
            signer.data.verify_signature(&raw);
        }
        signer
    }

    /// Whether a frame read from the link may be believed: signed with
    /// the key and newer than its stream's last one (MAVLink 1: only if
    /// allowed). Only an accepted frame changes the replay state.
    pub fn admit(&self, frame: &MAVLinkMessageRaw) -> Result<(), Refusal> {
        let raw = match frame {
            MAVLinkMessageRaw::V1(_) if self.allow_mavlink1 => return Ok(()),
            MAVLinkMessageRaw::V1(_) => return Err(Refusal::Mavlink1),
            MAVLinkMessageRaw::V2(raw) => raw,
        };
        if raw.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return Err(Refusal::Unsigned);
        }
        if self.data.verify_signature(raw) {
            self.highest
                .fetch_max(raw.signature_timestamp(), Ordering::Relaxed);
            return Ok(());
        }
        // The crate says only no: a value that is the key's was refused
        // for its timestamp.
        let mut value = [0u8; 6];
        raw.calculate_signature(&self.key, &mut value);
        if value == raw.signature_value() {
            Err(Refusal::Replayed)
        } else {
            Err(Refusal::BadSignature)
        }
    }

    /// `frame` (one unsigned MAVLink 2 frame, as [`crate::encode`] writes
    /// it) signed; `None` if it is no such frame.
    pub fn sign(&self, frame: &[u8]) -> Option<Vec<u8>> {
        if frame.len() < HEADER_LEN + 2 || frame[0] != 0xFD || frame[2] & IFLAG_SIGNED != 0 {
            return None;
        }
        let len = usize::from(frame[1]);
        if frame.len() != HEADER_LEN + len + 2 {
            return None;
        }
        let id = u32::from(frame[7]) | u32::from(frame[8]) << 8 | u32::from(frame[9]) << 16;
        let mut bytes = frame.to_vec();
        set_signed(&mut bytes, id);
        let mut raw = to_raw(&bytes);
        self.data.sign_message(&mut raw);
        self.highest
            .fetch_max(raw.signature_timestamp(), Ordering::Relaxed);
        Some(raw.raw_bytes().to_vec())
    }

    /// The highest timestamp this link signed or accepted (at least the
    /// floor it started with): what must be persisted.
    pub fn highest_timestamp(&self) -> u64 {
        self.highest.load(Ordering::Relaxed)
    }
}

/// An unsigned MAVLink 2 frame (as [`crate::encode`]).
fn raw_frame(sysid: u8, compid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    crate::encode(sysid, compid, seq, msg)
}

/// Sets the signed flag of an unsigned frame, recomputes its CRC (the flag
/// is in the checked header) and makes room for the signature.
fn set_signed(bytes: &mut Vec<u8>, id: u32) {
    let len = usize::from(bytes[1]);
    bytes[2] |= IFLAG_SIGNED;
    let crc = mavlink::calculate_crc(&bytes[1..HEADER_LEN + len], MavMessage::extra_crc(id));
    bytes[HEADER_LEN + len..HEADER_LEN + len + 2].copy_from_slice(&crc.to_le_bytes());
    bytes.resize(HEADER_LEN + len + 2 + SIGNATURE_LEN, 0);
}

fn to_raw(bytes: &[u8]) -> MAVLinkV2MessageRaw {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..bytes.len()].copy_from_slice(bytes);
    raw
}

/// Keeps a persisted timestamp always ahead of every one signed: before a
/// link signs past the reserved value, a new one is reserved (and must be
/// written) [`TimestampLease::RESERVE`] ahead. After a crash the next run
/// starts from the reservation, so it never signs an older timestamp even
/// if the system clock went back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimestampLease {
    reserved: u64,
}

impl TimestampLease {
    /// How far ahead a reservation reaches: 60 s of timestamp units.
    pub const RESERVE: u64 = 60 * 100_000;

    /// A lease after a run that reserved up to `saved` (0: none): the
    /// floor to start signing from is [`TimestampLease::floor`].
    pub fn resume(saved: u64) -> TimestampLease {
        TimestampLease { reserved: saved }
    }

    /// No link may sign at or below this: what the last run reserved.
    pub fn floor(&self) -> u64 {
        self.reserved
    }

    /// When `highest` (the highest timestamp in use, or the clock at
    /// start) comes within half the reserve of the reservation: the new
    /// reservation to persist before going on.
    pub fn extend(&mut self, highest: u64) -> Option<u64> {
        if highest.saturating_add(Self::RESERVE / 2) < self.reserved {
            return None;
        }
        self.reserved = highest.max(self.reserved).saturating_add(Self::RESERVE);
        Some(self.reserved)
    }
}

#[cfg(test)]
mod tests;

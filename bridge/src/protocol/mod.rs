//! Sans-IO MAVLink protocol machines (mission transfer, commands with
//! acknowledgement and retry, parameter reads).
//!
//! Every machine is driven the same way, so that one I/O shell can run many
//! of them and tests can script a vehicle without sockets:
//!
//! - it is created with the current time (`now`, milliseconds since any
//!   epoch the caller likes) and an [`Outbox`] it puts its first messages in;
//! - `on_message(now, from, msg, out)` feeds it every received message; it
//!   ignores what is not for it (other systems, telemetry);
//! - `on_tick(now, out)` lets it act on timeouts; `deadline()` says when the
//!   next one falls due, so the shell can sleep until then;
//! - `with_local(us)` (optional) makes it ignore messages addressed to
//!   another system or component than `us`;
//! - both return `Some(result)` exactly once, on the call that ends the
//!   exchange; afterwards the machine is inert and returns `None`.
//!
//! Machines never read a clock and never block.
//!
//! ```
//! use bridge::protocol::{MissionDownload, Outbox, Peer};
//! use mavlink::dialects::common::{MavMessage, MISSION_COUNT_DATA};
//!
//! let vehicle = Peer::autopilot(1);
//! let mut out = Outbox::new();
//! let mut dl = MissionDownload::new(vehicle, 0, &mut out);
//! for o in out.drain() {
//!     // the shell sends o.msg to (o.target_system, o.target_component)
//!     assert!(matches!(o.msg, MavMessage::MISSION_REQUEST_LIST(_)));
//! }
//! // ... and feeds back what it receives (here: an empty mission).
//! let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA::default());
//! let done = dl.on_message(12, vehicle, &count, &mut out);
//! assert!(done.unwrap().unwrap().items.is_empty());
//! assert_eq!(out.len(), 1); // our MISSION_ACK
//! assert_eq!(dl.deadline(), None);
//! ```

pub mod command;
/// Mission item conversions live with the other wire facts the simulator
/// shares ([`droneport_mav::convert`]).
pub use droneport_mav::convert;
pub mod mission_download;
pub mod mission_upload;
pub mod param_read;

#[cfg(test)]
mod roundtrip_tests;
#[cfg(test)]
pub(crate) mod testing;

pub use command::{BuildError, Command, CommandOutcome, CommandSender};
pub use convert::{
    ConvertError, command_from_u16, frame_from_u8, from_mission_item, from_mission_item_int,
    is_global_frame, is_local_frame, to_mission_item_int,
};
pub use mission_download::{DownloadError, DownloadStage, DownloadedMission, MissionDownload};
pub use mission_upload::{
    MissionUpload, UploadError, UploadStage, UploadedMission, fix_frames, is_positional_command,
};
pub use param_read::{ParamRead, ParamReadError, ParamValues};

use mavlink::MavHeader;
use mavlink::dialects::common::MavMessage;

/// Milliseconds since an arbitrary epoch chosen by the caller.
pub type Millis = u64;

/// A MAVLink endpoint: system and component id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Peer {
    pub system_id: u8,
    pub component_id: u8,
}

impl Peer {
    /// PX4's autopilot component.
    pub const fn autopilot(system_id: u8) -> Self {
        Peer {
            system_id,
            component_id: 1,
        }
    }

    /// The sender of a received frame; `None` for MAVLink 2 system ids above
    /// 255, which no message can address and so cannot be ours to talk to.
    pub fn from_header(header: &MavHeader) -> Option<Self> {
        Some(Peer {
            system_id: u8::try_from(header.system_id).ok()?,
            component_id: header.component_id,
        })
    }

    /// Whether a frame from `from` comes from this peer. Component 0 means
    /// "any component of the system" (MAV_COMP_ID_ALL).
    pub(crate) fn matches(&self, from: Peer) -> bool {
        from.system_id == self.system_id
            && (self.component_id == 0 || from.component_id == self.component_id)
    }
}

/// Whether `msg` is for `local` (when the machine was given its own
/// address): messages naming another target system or component are
/// answers to someone else, e.g. a ground station talking to the same
/// vehicle. Target 0 is a broadcast.
pub(crate) fn is_for(local: Option<Peer>, msg: &MavMessage) -> bool {
    use mavlink::Message;
    let Some(me) = local else {
        return true;
    };
    msg.target_system_id()
        .is_none_or(|s| s == 0 || s == me.system_id)
        && msg
            .target_component_id()
            .is_none_or(|c| c == 0 || c == me.component_id)
}

/// A message a machine wants sent, with its destination (the shell needs it
/// for routing; the message itself also carries the target fields).
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub target_system: u8,
    pub target_component: u8,
    pub msg: MavMessage,
}

/// Messages waiting to be sent, in order. Shared by all machines of a shell.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Outbox {
    queue: Vec<Outgoing>,
}

impl Outbox {
    pub fn new() -> Self {
        Self::default()
    }

    /// Queues `msg` for `to`.
    pub fn push(&mut self, to: Peer, msg: MavMessage) {
        self.queue.push(Outgoing {
            target_system: to.system_id,
            target_component: to.component_id,
            msg,
        });
    }

    /// Takes every queued message, oldest first.
    pub fn drain(&mut self) -> std::vec::Drain<'_, Outgoing> {
        self.queue.drain(..)
    }

    /// The queued messages, oldest first.
    pub fn as_slice(&self) -> &[Outgoing] {
        &self.queue
    }

    pub fn len(&self) -> usize {
        self.queue.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }
}

/// The earliest of two optional deadlines (for shells running several
/// machines).
pub fn earliest(a: Option<Millis>, b: Option<Millis>) -> Option<Millis> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, None) => a,
        (None, b) => b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peer_from_header_and_matching() {
        let h = MavHeader {
            system_id: 3,
            component_id: 1,
            sequence: 9,
        };
        assert_eq!(Peer::from_header(&h), Some(Peer::autopilot(3)));
        let big = MavHeader {
            system_id: 300,
            ..h
        };
        assert_eq!(Peer::from_header(&big), None);
        let any = Peer {
            system_id: 3,
            component_id: 0,
        };
        assert!(any.matches(Peer::autopilot(3)));
        assert!(!Peer::autopilot(3).matches(Peer {
            system_id: 3,
            component_id: 2
        }));
        assert!(!Peer::autopilot(3).matches(Peer::autopilot(4)));
    }

    #[test]
    fn outbox_keeps_order_and_targets() {
        use mavlink::dialects::common::HEARTBEAT_DATA;
        let mut out = Outbox::new();
        out.push(
            Peer::autopilot(1),
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        out.push(
            Peer::autopilot(2),
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        let targets: Vec<u8> = out.drain().map(|o| o.target_system).collect();
        assert_eq!(targets, vec![1, 2]);
        assert!(out.is_empty());
        assert_eq!(earliest(Some(5), Some(3)), Some(3));
        assert_eq!(earliest(None, Some(3)), Some(3));
        assert_eq!(earliest(None, None), None);
    }
}

//! Who sent a sample, and whether to believe it.
//!
//! iceoryx2 writes the sending node's id and the publisher port's id into
//! the header of every sample ([`Origin`]). The contract's services have
//! one publisher each (QoS), so while the bridge (or the planner) lives no
//! other process can publish beside it; [`SenderPin`] adds the receiving
//! side's half: a subscriber believes one sender, the first it hears, and
//! refuses samples of any other node for as long as that one is alive. A
//! sender that died (killed, crashed) is replaced by the next one heard:
//! the restarted process, whose node creation cleaned up the dead one.

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeState, NodeView};
use iceoryx2::prelude::{CallbackProgression, PayloadHeader};
use iceoryx2::sample::Sample;
use iceoryx2::service::Service;

/// The sender of one sample, from its iceoryx2 header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Origin {
    /// `UniqueNodeId` of the sending node (one per process here).
    pub node: u128,
    /// `UniquePublisherId` of the publisher port.
    pub publisher: u128,
}

impl Origin {
    /// The origin iceoryx2 recorded in `sample`'s header.
    pub fn of<S, P, U>(sample: &Sample<S, P, U>) -> Self
    where
        S: Service,
        P: iceoryx2::prelude::IceoryxSend + core::fmt::Debug + ?Sized,
        U: iceoryx2::prelude::ZeroCopySend,
    {
        let h = sample.header();
        Origin {
            node: h.node_id().value(),
            publisher: h.publisher_id().value(),
        }
    }
}

/// What [`SenderPin::admit`] decided for a sample's node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// The first sender heard: pinned from now on.
    First,
    /// The pinned sender.
    Pinned,
    /// Another node, and the pinned one is gone (dead or removed): the
    /// newcomer is pinned instead (a restarted process).
    Replaced { was: u128 },
    /// Another node while the pinned one is alive: refused.
    Refused { pinned: u128 },
}

impl Admission {
    /// Whether the sample is to be believed.
    pub fn admitted(self) -> bool {
        !matches!(self, Admission::Refused { .. })
    }
}

/// The one sender a subscriber believes. Sans IO: the caller says whether
/// a node is alive ([`node_is_alive`] in a process).
///
/// ```
/// use shared_types::ipc::{Admission, SenderPin};
/// let mut pin = SenderPin::default();
/// assert_eq!(pin.admit(7, |_| true), Admission::First);
/// assert_eq!(pin.admit(7, |_| true), Admission::Pinned);
/// // A second sender while the first is alive: refused.
/// assert_eq!(pin.admit(9, |_| true), Admission::Refused { pinned: 7 });
/// // The first one died: the next one heard replaces it.
/// assert_eq!(pin.admit(9, |_| false), Admission::Replaced { was: 7 });
/// assert_eq!(pin.pinned(), Some(9));
/// ```
#[derive(Debug, Clone, Default)]
pub struct SenderPin {
    pinned: Option<u128>,
    /// Nodes refused so far (each is logged at WARN once).
    refused: Vec<u128>,
    refusals: u64,
}

impl SenderPin {
    /// Judges a sample of `node`; `alive` is asked about the pinned node
    /// only when another one speaks.
    pub fn admit(&mut self, node: u128, alive: impl FnOnce(u128) -> bool) -> Admission {
        match self.pinned {
            None => {
                self.pinned = Some(node);
                Admission::First
            }
            Some(p) if p == node => Admission::Pinned,
            Some(p) if alive(p) => {
                self.refusals += 1;
                Admission::Refused { pinned: p }
            }
            Some(p) => {
                self.pinned = Some(node);
                self.refused.retain(|&n| n != node);
                Admission::Replaced { was: p }
            }
        }
    }

    /// The node believed now.
    pub fn pinned(&self) -> Option<u128> {
        self.pinned
    }

    /// Samples refused so far.
    pub fn refusals(&self) -> u64 {
        self.refusals
    }

    /// Whether `node` is refused for the first time (log it at WARN).
    fn first_refusal_of(&mut self, node: u128) -> bool {
        if self.refused.contains(&node) {
            false
        } else {
            self.refused.push(node);
            true
        }
    }

    /// [`Self::admit`] with the decision logged: what `service` got from
    /// whom, in the words of `what` ("plan", "vehicle state"). A refusal is
    /// logged at WARN once per node, at DEBUG after; a replacement at INFO.
    pub fn admit_logged<S: Service>(
        &mut self,
        cfg: &Config,
        what: &str,
        origin: Origin,
        alive: impl FnOnce(u128) -> bool,
    ) -> bool {
        let a = self.admit(origin.node, alive);
        match a {
            Admission::First => tracing::info!(
                sender = %describe_node::<S>(cfg, origin.node),
                "{what}: believing this sender from now on"
            ),
            Admission::Pinned => {}
            Admission::Replaced { was } => tracing::info!(
                sender = %describe_node::<S>(cfg, origin.node),
                was = %format!("{was:x}"),
                "{what}: the sender believed so far is gone; believing its successor"
            ),
            Admission::Refused { pinned } => {
                if self.first_refusal_of(origin.node) {
                    tracing::warn!(
                        sender = %describe_node::<S>(cfg, origin.node),
                        believed = %describe_node::<S>(cfg, pinned),
                        "{what} refused: sent by another process than the one believed, which \
                         is alive; further samples of this sender are logged at DEBUG"
                    );
                } else {
                    tracing::debug!(sender = %format!("{:x}", origin.node), "{what} refused");
                }
            }
        }
        a.admitted()
    }
}

/// Whether the node `node` of the domain `cfg` is alive: its process
/// holds its monitor token, or it belongs to a user whose nodes this
/// process cannot judge (counted as alive). Dead (killed, not yet cleaned
/// up), removed and broken nodes are not.
pub fn node_is_alive<S: Service>(cfg: &Config, node: u128) -> bool {
    let mut alive = false;
    let listed = Node::<S>::list(cfg, |state| {
        if state.node_id().value() != node {
            return CallbackProgression::Continue;
        }
        alive = matches!(state, NodeState::Alive(_) | NodeState::Inaccessible(_));
        CallbackProgression::Stop
    });
    if let Err(e) = listed {
        tracing::warn!("cannot list the iceoryx2 nodes ({e:?}): sender {node:x} counted as alive");
        return true;
    }
    alive
}

/// "node 1f.. (pid 42, planner, alive)": who a node is, for log lines and
/// errors.
pub fn describe_node<S: Service>(cfg: &Config, node: u128) -> String {
    let mut out = format!("node {node:x} (gone)");
    let _ = Node::<S>::list(cfg, |state| {
        if state.node_id().value() != node {
            return CallbackProgression::Continue;
        }
        out = describe_state(&state);
        CallbackProgression::Stop
    });
    out
}

/// [`describe_node`] of a listed node.
pub fn describe_state<S: Service>(state: &NodeState<S>) -> String {
    let node = state.node_id().value();
    let with = |d: &Option<iceoryx2::node::NodeDetails>, what: &str| match d {
        Some(d) => format!(
            "node {node:x} (pid {}, {}, {what})",
            d.process_id().value(),
            d.executable()
        ),
        None => format!("node {node:x} ({what})"),
    };
    match state {
        NodeState::Alive(v) => with(v.details(), "alive"),
        NodeState::Dead(v) => with(v.details(), "dead"),
        NodeState::Inaccessible(_) => format!("node {node:x} (of another user)"),
        NodeState::Undefined(_) => format!("node {node:x} (broken)"),
    }
}

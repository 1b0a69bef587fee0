//! Opening the contract's services with the contract's QoS.
//!
//! iceoryx2 fixes a service's QoS when the first process creates it, and
//! an opener asking for more (history, buffer, ports) fails. Every process
//! therefore opens the services through these functions, which always ask
//! for exactly the values below: whoever comes first, all agree.

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::{
    AllocationStrategy, CallbackProgression, IceoryxSend, PortFactory as _, ServiceName,
    ZeroCopySend,
};
use iceoryx2::service::Service;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::limits;
use super::messages::{DecodeError, EncodeError, Message, decode, encode, encoded_len};
use super::names::ServiceNames;
use super::origin::Origin;
use super::{SchemaMismatch, StationState, SwapStatus, VehicleState, Versioned, check_schema};

/// QoS of a publish-subscribe service of the contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// Samples kept for late joiners (`history_size`).
    pub history_size: usize,
    /// Samples a subscriber can hold unread before the oldest is dropped.
    pub subscriber_max_buffer_size: usize,
    /// 1 for every service: one process writes each (the bridge its state,
    /// the planner its plans), and no other can publish beside it. A
    /// restarted process takes the slot of its dead predecessor once
    /// iceoryx2 has cleaned that up ([`state_publisher`] makes sure).
    pub max_publishers: usize,
    /// Subscribers at once (monitors, loggers, the planner, the bridge).
    pub max_subscribers: usize,
    /// Processes that may have the service open at once.
    pub max_nodes: usize,
    /// `[u8]` services: bytes a publisher's first data segment holds per
    /// sample; larger messages grow it (power-of-two strategy). 0 for
    /// fixed-size payloads.
    pub initial_max_slice_len: usize,
}

/// QoS of the event service paired with each pub-sub service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    /// Notifiers at once (a wake-up carries no data: several are harmless).
    pub max_notifiers: usize,
    /// Listeners at once.
    pub max_listeners: usize,
    /// Processes that may have the service open at once.
    pub max_nodes: usize,
}

/// All vehicles share one service: history holds one sample per vehicle
/// of a fleet of up to 64; the buffer holds 1024 samples, 320 ms of such
/// a fleet at 50 Hz, so a subscriber the machine stalls that long loses
/// none (BENCHMARKS.md, IPC fan-in). About 2 MiB of shared memory.
pub const VEHICLE_STATE_QOS: PubSubQos = PubSubQos {
    history_size: 64,
    subscriber_max_buffer_size: 1024,
    max_publishers: 1,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 0,
};

/// One sample per station of up to 16 stations, at 1 Hz and on change.
pub const STATION_STATE_QOS: PubSubQos = PubSubQos {
    history_size: 16,
    subscriber_max_buffer_size: 32,
    max_publishers: 1,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 0,
};

/// Missions are re-sent periodically, so history need only hold one per
/// vehicle. 64 KiB holds about 1000 items (at most 65 bytes each).
pub const MISSION_QOS: PubSubQos = PubSubQos {
    history_size: 32,
    subscriber_max_buffer_size: 32,
    max_publishers: 1,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 64 * 1024,
};

/// Only the latest plan matters; a few are buffered so none is lost
/// between two reads. 16 KiB holds about 450 swaps.
pub const PLAN_QOS: PubSubQos = PubSubQos {
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 16 * 1024,
};

/// Swap status changes a few times per swap; history keeps the latest
/// phase changes of a fleet for a monitor that starts late.
pub const SWAP_STATUS_QOS: PubSubQos = PubSubQos {
    history_size: 64,
    subscriber_max_buffer_size: 64,
    max_publishers: 1,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 0,
};

/// Same for all the event services.
pub const EVENT_QOS: EventQos = EventQos {
    max_notifiers: 4,
    max_listeners: 16,
    max_nodes: 32,
};

/// A service could not be opened or a port not be created.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Opening or creating a publish-subscribe service failed.
    #[error("cannot open or create publish-subscribe service {service:?}: {source}{hint}")]
    PubSub {
        service: String,
        #[source]
        source: PublishSubscribeOpenOrCreateError,
        /// What differs, or why the files could not be used; may be empty.
        hint: String,
    },
    /// Opening or creating an event service failed.
    #[error("cannot open or create event service {service:?}: {source}{hint}")]
    Event {
        service: String,
        #[source]
        source: EventOpenOrCreateError,
        /// What differs, or why the files could not be used; may be empty.
        hint: String,
    },
    /// The service exists with other limits than the contract's: another
    /// process created it first.
    #[error(
        "service {service:?} ({pattern}) exists with other limits than the contract's: \
         {differences}; another process created it first (stop it and remove the service, \
         or use another --iox-prefix)"
    )]
    Limits {
        service: String,
        /// "publish-subscribe" or "event".
        pattern: &'static str,
        /// Each limit that differs, with the contract's value.
        differences: String,
    },
    /// Creating a publisher failed.
    #[error("cannot create publisher on {service:?}: {source}{holder}")]
    Publisher {
        service: String,
        #[source]
        source: PublisherCreateError,
        /// Who holds the service's one publisher slot, when that is why.
        holder: String,
    },
    /// Creating a subscriber failed.
    #[error("cannot create subscriber on {service:?}: {source}")]
    Subscriber {
        service: String,
        #[source]
        source: SubscriberCreateError,
    },
}

macro_rules! open_pubsub {
    ($node:expr, $name:expr, $payload:ty, $qos:expr) => {{
        let qos: PubSubQos = $qos;
        let name: &ServiceName = $name;
        $node
            .service_builder(name)
            .publish_subscribe::<$payload>()
            .history_size(qos.history_size)
            .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|source| ServiceError::PubSub {
                service: name.as_str().to_owned(),
                hint: limits::hint_pubsub(&source, &qos),
                source,
            })
            .and_then(|svc| {
                let differences = limits::pubsub_differences(svc.static_config(), &qos);
                if differences.is_empty() {
                    Ok(svc)
                } else {
                    Err(ServiceError::Limits {
                        service: name.as_str().to_owned(),
                        pattern: "publish-subscribe",
                        differences,
                    })
                }
            })
    }};
}

/// `VehicleState` pub-sub service (`<prefix>v3/vehicle_state`).
pub fn vehicle_state_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, VehicleState, ()>, ServiceError> {
    open_pubsub!(node, names.vehicle_state(), VehicleState, VEHICLE_STATE_QOS)
}

/// `StationState` pub-sub service (`<prefix>v3/station_state`).
pub fn station_state_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, StationState, ()>, ServiceError> {
    open_pubsub!(node, names.station_state(), StationState, STATION_STATE_QOS)
}

/// `SwapStatus` pub-sub service (`<prefix>v3/swap_status`).
pub fn swap_status_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, SwapStatus, ()>, ServiceError> {
    open_pubsub!(node, names.swap_status(), SwapStatus, SWAP_STATUS_QOS)
}

/// `[u8]` service of postcard [`MissionMsg`](super::MissionMsg)s (`<prefix>v3/mission`).
pub fn mission_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, [u8], ()>, ServiceError> {
    open_pubsub!(node, names.mission(), [u8], MISSION_QOS)
}

/// `[u8]` service of postcard [`PlanMsg`](super::PlanMsg)s (`<prefix>v3/plan`).
pub fn plan_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, [u8], ()>, ServiceError> {
    open_pubsub!(node, names.plan(), [u8], PLAN_QOS)
}

/// The event service paired with the pub-sub service `name` (same name;
/// iceoryx2 keeps the two apart by messaging pattern). Publishers
/// `notify()` after `send()`, subscribers wait on a listener.
pub fn event_service<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
) -> Result<EventPortFactory<S>, ServiceError> {
    let svc = node
        .service_builder(name)
        .event()
        .max_notifiers(EVENT_QOS.max_notifiers)
        .max_listeners(EVENT_QOS.max_listeners)
        .max_nodes(EVENT_QOS.max_nodes)
        .open_or_create()
        .map_err(|source| ServiceError::Event {
            service: name.as_str().to_owned(),
            hint: limits::hint_event(&source),
            source,
        })?;
    let differences = limits::event_differences(svc.static_config(), &EVENT_QOS);
    if differences.is_empty() {
        Ok(svc)
    } else {
        Err(ServiceError::Limits {
            service: name.as_str().to_owned(),
            pattern: "event",
            differences,
        })
    }
}

/// A publisher on a fixed-size service (defaults suffice). The service
/// has one publisher slot: see [`create_publisher`].
pub fn state_publisher<S: Service, T: Versioned + ZeroCopySend + Debug>(
    service: &PortFactory<S, T, ()>,
) -> Result<Publisher<S, T, ()>, ServiceError> {
    create_publisher(service, |s| s.publisher_builder().create())
}

/// A publisher on a `[u8]` service that grows its segment for messages
/// above `qos.initial_max_slice_len` instead of refusing them (the
/// default static strategy refuses larger loans).
pub fn message_publisher<S: Service>(
    service: &PortFactory<S, [u8], ()>,
    qos: &PubSubQos,
) -> Result<Publisher<S, [u8], ()>, ServiceError> {
    create_publisher(service, |s| {
        s.publisher_builder()
            .initial_max_slice_len(qos.initial_max_slice_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
    })
}

/// Creates the service's one publisher with `make`. When the slot is
/// taken, the dead nodes of the service are cleaned up first (a killed
/// predecessor's port lingers until someone does) and `make` tried once
/// more; still taken, the error names who holds it.
fn create_publisher<S, P, F>(
    service: &PortFactory<S, P, ()>,
    make: F,
) -> Result<Publisher<S, P, ()>, ServiceError>
where
    S: Service,
    P: Debug + ZeroCopySend + IceoryxSend + ?Sized,
    F: Fn(&PortFactory<S, P, ()>) -> Result<Publisher<S, P, ()>, PublisherCreateError>,
{
    let first = match make(service) {
        Ok(p) => return Ok(p),
        Err(e) => e,
    };
    let source = if first == PublisherCreateError::ExceedsMaxSupportedPublishers {
        let cleaned = service.blocking_cleanup_dead_nodes(DEAD_NODE_CLEANUP);
        tracing::info!(
            service = service.name().as_str(),
            cleanups = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "publisher slot taken: dead nodes cleaned up, trying once more"
        );
        match make(service) {
            Ok(p) => return Ok(p),
            Err(e) => e,
        }
    } else {
        first
    };
    let holder = if source == PublisherCreateError::ExceedsMaxSupportedPublishers {
        publisher_holders(service)
    } else {
        String::new()
    };
    Err(ServiceError::Publisher {
        service: service.name().as_str().to_owned(),
        source,
        holder,
    })
}

/// How long a publisher's creation waits for the dead nodes' cleanup
/// (another process may be cleaning up the same node).
const DEAD_NODE_CLEANUP: core::time::Duration = core::time::Duration::from_millis(500);

/// " (its publisher is node .. (pid .., exe, alive): ...)" for an error.
fn publisher_holders<S: Service, P: Debug + ZeroCopySend + IceoryxSend + ?Sized>(
    service: &PortFactory<S, P, ()>,
) -> String {
    let mut nodes = Vec::new();
    service.dynamic_config().list_publishers(|p| {
        nodes.push(p.node_id.value());
        CallbackProgression::Continue
    });
    let mut who = Vec::new();
    let listed = service.nodes(|state| {
        if nodes.contains(&state.node_id().value()) {
            who.push(super::origin::describe_state(&state));
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::debug!("cannot list the nodes of the service: {e:?}");
    }
    format!(
        " (the service has {} publisher slot(s), held by {}: only the bridge publishes state and \
         only the planner plans; stop the other process)",
        service.static_config().max_publishers(),
        if who.is_empty() {
            "nobody listed".to_string()
        } else {
            who.join(", ")
        }
    )
}

/// A subscriber that asks for the whole history the service keeps, so a
/// late joiner starts with the latest state of every vehicle or station.
pub fn subscriber<S, P>(
    service: &PortFactory<S, P, ()>,
    qos: &PubSubQos,
) -> Result<Subscriber<S, P, ()>, ServiceError>
where
    S: Service,
    P: Debug + ZeroCopySend + IceoryxSend + ?Sized,
{
    service
        .subscriber_builder()
        .buffer_size(qos.subscriber_max_buffer_size)
        .history_request(qos.history_size)
        .create()
        .map_err(|source| ServiceError::Subscriber {
            service: service.name().as_str().to_owned(),
            source,
        })
}

/// Why a message was not published.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// The message could not be encoded.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// No sample could be loaned (segment exhausted, too large).
    #[error("cannot loan a sample: {0}")]
    Loan(#[from] LoanError),
    /// The sample could not be delivered.
    #[error("cannot send the sample: {0}")]
    Send(#[from] SendError),
}

/// Encodes `msg` straight into a loaned sample and sends it; returns the
/// number of subscribers reached.
pub fn publish_msg<S: Service, M: Message>(
    publisher: &Publisher<S, [u8], ()>,
    msg: &M,
) -> Result<usize, PublishError> {
    let len = encoded_len(msg)?;
    let mut sample = publisher.loan_slice(len)?;
    let written = encode(msg, sample.payload_mut())?.len();
    debug_assert_eq!(written, len);
    Ok(sample.send()?)
}

/// Why a received sample was not returned.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveMsgError {
    /// iceoryx2 could not receive.
    #[error("cannot receive: {0}")]
    Receive(#[from] ReceiveError),
    /// A `[u8]` sample was refused (wrong kind, schema, malformed).
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// A fixed-size sample has another schema version.
    #[error(transparent)]
    Schema(#[from] SchemaMismatch),
}

/// Receives and decodes the next message, if any. A refused sample is
/// consumed, logged once at WARN with the reason, and returned as `Err`
/// so that the caller may go on with the next one.
pub fn receive_msg<S: Service, M: Message>(
    subscriber: &Subscriber<S, [u8], ()>,
) -> Result<Option<M>, ReceiveMsgError> {
    Ok(receive_msg_from(subscriber)?.map(|(_, m)| m))
}

/// As [`receive_msg`], with who sent it (see [`SenderPin`](super::SenderPin)).
pub fn receive_msg_from<S: Service, M: Message>(
    subscriber: &Subscriber<S, [u8], ()>,
) -> Result<Option<(Origin, M)>, ReceiveMsgError> {
    let Some(sample) = subscriber.receive()? else {
        return Ok(None);
    };
    let origin = Origin::of(&sample);
    match decode::<M>(sample.payload()) {
        Ok(msg) => Ok(Some((origin, msg))),
        Err(e) => {
            tracing::warn!("refused a sample on the {} service: {e}", M::KIND);
            Err(e.into())
        }
    }
}

/// Takes every fixed-size sample waiting, in order. Refused samples
/// (another schema version) are logged by [`receive_state`] and skipped; a
/// receive error is logged and ends the drain. The loop every subscriber
/// of the contract's state services wants.
///
/// ```
/// use iceoryx2::prelude::*;
/// use shared_types::ipc::*;
///
/// let node = NodeBuilder::new().create::<ipc::Service>()?;
/// let names = ServiceNames::new(&format!("doc-drain-{}/", std::process::id()))?;
/// let service = vehicle_state_service(&node, &names)?;
/// let publisher = state_publisher(&service)?;
/// let sub = subscriber(&service, &VEHICLE_STATE_QOS)?;
/// let mut wrong = VehicleState::unknown(2);
/// wrong.schema_version = 99; // refused, never misread
/// for s in [VehicleState::unknown(1), wrong, VehicleState::unknown(3)] {
///     publisher.send_copy(s)?;
/// }
/// let mut seen = Vec::new();
/// drain_state(&sub, |v: VehicleState| seen.push(v.sysid));
/// assert_eq!(seen, [1, 3]);
/// # Ok::<_, Box<dyn std::error::Error>>(())
/// ```
pub fn drain_state<S: Service, T>(subscriber: &Subscriber<S, T, ()>, take: impl FnMut(T))
where
    T: Versioned + Copy + Debug + ZeroCopySend,
{
    drain_state_from(subscriber, |_| true, take);
}

/// As [`drain_state`], taking only the samples whose sender `admit`
/// believes (the others are consumed and dropped).
pub fn drain_state_from<S: Service, T>(
    subscriber: &Subscriber<S, T, ()>,
    mut admit: impl FnMut(Origin) -> bool,
    mut take: impl FnMut(T),
) where
    T: Versioned + Copy + Debug + ZeroCopySend,
{
    loop {
        match receive_state_from(subscriber) {
            Ok(Some((o, x))) => {
                if admit(o) {
                    take(x);
                }
            }
            Ok(None) => break,
            Err(ReceiveMsgError::Receive(e)) => {
                tracing::error!("{e}");
                break;
            }
            Err(_) => {} // refused and logged
        }
    }
}

/// The next message that decodes, if any: refused ones are logged by
/// [`receive_msg`] and skipped; a receive error is logged and reads as none.
pub fn next_msg<M: Message>(
    subscriber: &Subscriber<iceoryx2::service::ipc::Service, [u8], ()>,
) -> Option<M> {
    next_msg_from(subscriber, |_| true)
}

/// As [`next_msg`], skipping the messages whose sender `admit` does not
/// believe.
pub fn next_msg_from<M: Message>(
    subscriber: &Subscriber<iceoryx2::service::ipc::Service, [u8], ()>,
    mut admit: impl FnMut(Origin) -> bool,
) -> Option<M> {
    loop {
        match receive_msg_from::<_, M>(subscriber) {
            Ok(Some((o, m))) => {
                if admit(o) {
                    return Some(m);
                }
            }
            Ok(None) => return None,
            Err(ReceiveMsgError::Receive(e)) => {
                tracing::error!("{e}");
                return None;
            }
            Err(_) => {} // refused and logged
        }
    }
}

/// Receives the next fixed-size state, if any, refusing (and logging) one
/// of another schema version.
pub fn receive_state<S: Service, T>(
    subscriber: &Subscriber<S, T, ()>,
) -> Result<Option<T>, ReceiveMsgError>
where
    T: Versioned + Copy + Debug + ZeroCopySend,
{
    Ok(receive_state_from(subscriber)?.map(|(_, x)| x))
}

/// As [`receive_state`], with who sent it.
pub fn receive_state_from<S: Service, T>(
    subscriber: &Subscriber<S, T, ()>,
) -> Result<Option<(Origin, T)>, ReceiveMsgError>
where
    T: Versioned + Copy + Debug + ZeroCopySend,
{
    let Some(sample) = subscriber.receive()? else {
        return Ok(None);
    };
    let origin = Origin::of(&sample);
    Ok(Some((origin, *check_schema(sample.payload())?)))
}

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
    AllocationStrategy, IceoryxSend, PortFactory as _, ServiceName, ZeroCopySend,
};
use iceoryx2::service::Service;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::messages::{DecodeError, EncodeError, Message, decode, encode, encoded_len};
use super::names::ServiceNames;
use super::{SchemaMismatch, StationState, SwapStatus, VehicleState, Versioned, check_schema};

/// QoS of a publish-subscribe service of the contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// Samples kept for late joiners (`history_size`).
    pub history_size: usize,
    /// Samples a subscriber can hold unread before the oldest is dropped.
    pub subscriber_max_buffer_size: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    /// `[u8]` services: bytes a publisher's first data segment holds per
    /// sample; larger messages grow it (power-of-two strategy). 0 for
    /// fixed-size payloads.
    pub initial_max_slice_len: usize,
}

/// QoS of the event service paired with each pub-sub service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_nodes: usize,
}

/// All vehicles share one service: history holds one sample per vehicle
/// of a fleet of up to 64; the buffer holds 1024 samples, 320 ms of such
/// a fleet at 50 Hz, so a subscriber the machine stalls that long loses
/// none (BENCHMARKS.md, IPC fan-in). About 2 MiB of shared memory.
pub const VEHICLE_STATE_QOS: PubSubQos = PubSubQos {
    history_size: 64,
    subscriber_max_buffer_size: 1024,
    max_publishers: 2,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 0,
};

/// One sample per station of up to 16 stations, at 1 Hz and on change.
pub const STATION_STATE_QOS: PubSubQos = PubSubQos {
    history_size: 16,
    subscriber_max_buffer_size: 32,
    max_publishers: 2,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 0,
};

/// Missions are re-sent periodically, so history need only hold one per
/// vehicle. 64 KiB holds about 1000 items (at most 65 bytes each).
pub const MISSION_QOS: PubSubQos = PubSubQos {
    history_size: 32,
    subscriber_max_buffer_size: 32,
    max_publishers: 2,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 64 * 1024,
};

/// Only the latest plan matters; a few are buffered so none is lost
/// between two reads. 16 KiB holds about 450 swaps.
pub const PLAN_QOS: PubSubQos = PubSubQos {
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_publishers: 2,
    max_subscribers: 16,
    max_nodes: 32,
    initial_max_slice_len: 16 * 1024,
};

/// Swap status changes a few times per swap; history keeps the latest
/// phase changes of a fleet for a monitor that starts late.
pub const SWAP_STATUS_QOS: PubSubQos = PubSubQos {
    history_size: 64,
    subscriber_max_buffer_size: 64,
    max_publishers: 2,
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
    #[error(
        "cannot open or create publish-subscribe service {service:?}: {source}{}",
        hint_pubsub(source)
    )]
    PubSub {
        service: String,
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// Opening or creating an event service failed.
    #[error("cannot open or create event service {service:?}: {source}")]
    Event {
        service: String,
        #[source]
        source: EventOpenOrCreateError,
    },
    /// Creating a publisher failed.
    #[error("cannot create publisher on {service:?}: {source}")]
    Publisher {
        service: String,
        #[source]
        source: PublisherCreateError,
    },
    /// Creating a subscriber failed.
    #[error("cannot create subscriber on {service:?}: {source}")]
    Subscriber {
        service: String,
        #[source]
        source: SubscriberCreateError,
    },
}

fn hint_pubsub(e: &PublishSubscribeOpenOrCreateError) -> &'static str {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as O;
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(O::IncompatibleTypes) => {
            " (the service exists with another payload type: a process built against another \
             contract version, or a stale service left by a crashed one)"
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            O::DoesNotSupportRequestedMinBufferSize
            | O::DoesNotSupportRequestedMinHistorySize
            | O::DoesNotSupportRequestedAmountOfPublishers
            | O::DoesNotSupportRequestedAmountOfSubscribers
            | O::DoesNotSupportRequestedAmountOfNodes,
        ) => {
            " (the service was created with smaller QoS: a process built against another contract version)"
        }
        _ => "",
    }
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
                source,
            })
    }};
}

/// `VehicleState` pub-sub service (`<prefix>v2/vehicle_state`).
pub fn vehicle_state_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, VehicleState, ()>, ServiceError> {
    open_pubsub!(node, names.vehicle_state(), VehicleState, VEHICLE_STATE_QOS)
}

/// `StationState` pub-sub service (`<prefix>v2/station_state`).
pub fn station_state_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, StationState, ()>, ServiceError> {
    open_pubsub!(node, names.station_state(), StationState, STATION_STATE_QOS)
}

/// `SwapStatus` pub-sub service (`<prefix>v2/swap_status`).
pub fn swap_status_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, SwapStatus, ()>, ServiceError> {
    open_pubsub!(node, names.swap_status(), SwapStatus, SWAP_STATUS_QOS)
}

/// `[u8]` service of postcard [`MissionMsg`](super::MissionMsg)s (`<prefix>v2/mission`).
pub fn mission_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PortFactory<S, [u8], ()>, ServiceError> {
    open_pubsub!(node, names.mission(), [u8], MISSION_QOS)
}

/// `[u8]` service of postcard [`PlanMsg`](super::PlanMsg)s (`<prefix>v2/plan`).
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
    node.service_builder(name)
        .event()
        .max_notifiers(EVENT_QOS.max_notifiers)
        .max_listeners(EVENT_QOS.max_listeners)
        .max_nodes(EVENT_QOS.max_nodes)
        .open_or_create()
        .map_err(|source| ServiceError::Event {
            service: name.as_str().to_owned(),
            source,
        })
}

/// A publisher on a fixed-size service (defaults suffice).
pub fn state_publisher<S: Service, T: Versioned + ZeroCopySend + Debug>(
    service: &PortFactory<S, T, ()>,
) -> Result<Publisher<S, T, ()>, ServiceError> {
    service
        .publisher_builder()
        .create()
        .map_err(|source| ServiceError::Publisher {
            service: service.name().as_str().to_owned(),
            source,
        })
}

/// A publisher on a `[u8]` service that grows its segment for messages
/// above `qos.initial_max_slice_len` instead of refusing them (the
/// default static strategy refuses larger loans).
pub fn message_publisher<S: Service>(
    service: &PortFactory<S, [u8], ()>,
    qos: &PubSubQos,
) -> Result<Publisher<S, [u8], ()>, ServiceError> {
    service
        .publisher_builder()
        .initial_max_slice_len(qos.initial_max_slice_len)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|source| ServiceError::Publisher {
            service: service.name().as_str().to_owned(),
            source,
        })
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
    let Some(sample) = subscriber.receive()? else {
        return Ok(None);
    };
    match decode::<M>(sample.payload()) {
        Ok(msg) => Ok(Some(msg)),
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
pub fn drain_state<S: Service, T>(subscriber: &Subscriber<S, T, ()>, mut take: impl FnMut(T))
where
    T: Versioned + Copy + Debug + ZeroCopySend,
{
    loop {
        match receive_state(subscriber) {
            Ok(Some(x)) => take(x),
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
    loop {
        match receive_msg::<_, M>(subscriber) {
            Ok(x) => return x,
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
    let Some(sample) = subscriber.receive()? else {
        return Ok(None);
    };
    Ok(Some(*check_schema(sample.payload())?))
}

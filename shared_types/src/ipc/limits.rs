//! The contract's limits held against what an opened service really has.
//!
//! iceoryx2 fixes a service's limits when the first process creates it,
//! and an opener is refused only when it asks for *more* than the service
//! has. A process that creates a service first with larger limits (more
//! publishers: a second writer beside the bridge or the planner) would go
//! unnoticed; one with smaller or other limits makes every later opener
//! fail with a bare error code. Both are named here: the service and each
//! limit that differs from the contract's.

use core::fmt::Write as _;

use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError as O, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::static_config::event::StaticConfig as EventConfig;
use iceoryx2::service::static_config::publish_subscribe::StaticConfig as PubSubConfig;

use super::ports::{EventQos, PubSubQos};

/// Every limit of `found` that is not the contract's `qos`, as
/// "max_publishers 4 (contract 1)", comma-separated; empty when all agree.
///
/// ```
/// use iceoryx2::prelude::*;
/// use shared_types::ipc::{PLAN_QOS, ServiceNames, pubsub_differences};
///
/// let node = NodeBuilder::new().create::<ipc::Service>()?;
/// let names = ServiceNames::new(&format!("doc-limits-{}/", std::process::id()))?;
/// // Created first with room for four publishers.
/// let svc = node
///     .service_builder(names.plan())
///     .publish_subscribe::<[u8]>()
///     .max_publishers(4)
///     .create()?;
/// let d = pubsub_differences(svc.static_config(), &PLAN_QOS);
/// assert!(d.contains("max_publishers 4 (contract 1)"), "{d}");
/// # Ok::<_, Box<dyn std::error::Error>>(())
/// ```
pub fn pubsub_differences(found: &PubSubConfig, qos: &PubSubQos) -> String {
    let mut out = String::new();
    let pairs = [
        ("history_size", found.history_size(), qos.history_size),
        (
            "subscriber_max_buffer_size",
            found.subscriber_max_buffer_size(),
            qos.subscriber_max_buffer_size,
        ),
        ("max_publishers", found.max_publishers(), qos.max_publishers),
        (
            "max_subscribers",
            found.max_subscribers(),
            qos.max_subscribers,
        ),
        ("max_nodes", found.max_nodes(), qos.max_nodes),
    ];
    for (name, have, want) in pairs {
        if have != want {
            note(&mut out, name, have, want);
        }
    }
    if !found.has_safe_overflow() {
        sep(&mut out);
        out.push_str("safe overflow off (contract on)");
    }
    out
}

/// As [`pubsub_differences`], for an event service.
pub fn event_differences(found: &EventConfig, qos: &EventQos) -> String {
    let mut out = String::new();
    let pairs = [
        ("max_notifiers", found.max_notifiers(), qos.max_notifiers),
        ("max_listeners", found.max_listeners(), qos.max_listeners),
        ("max_nodes", found.max_nodes(), qos.max_nodes),
    ];
    for (name, have, want) in pairs {
        if have != want {
            note(&mut out, name, have, want);
        }
    }
    out
}

fn sep(out: &mut String) {
    if !out.is_empty() {
        out.push_str(", ");
    }
}

fn note(out: &mut String, name: &str, have: usize, want: usize) {
    sep(out);
    let _ = write!(out, "{name} {have} (contract {want})");
}

/// What an open-or-create failure of a publish-subscribe service means
/// for an operator, appended to the error: the limit or property that
/// differs, or why the files could not be used.
pub(super) fn hint_pubsub(e: &PublishSubscribeOpenOrCreateError, qos: &PubSubQos) -> String {
    let PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) = e else {
        return String::new();
    };
    let smaller = |what: &str, want: usize| {
        format!(
            " (the service exists with fewer {what} than the contract's {want}: created first by \
             another process or another contract version)"
        )
    };
    match o {
        O::IncompatibleTypes => " (the service exists with another payload type: a process built \
                                 against another contract version, or a stale service left by a \
                                 crashed one)"
            .into(),
        O::IncompatibleMessagingPattern => {
            " (a service of this name exists with another messaging \
                                            pattern: created first by another program)"
                .into()
        }
        O::IncompatibleAttributes => {
            " (the service exists with other attributes: created first by another program)".into()
        }
        O::IncompatibleOverflowBehavior => {
            " (the service exists with safe overflow off: created first by another program)".into()
        }
        O::DoesNotSupportRequestedMinBufferSize => {
            smaller("subscriber buffer slots", qos.subscriber_max_buffer_size)
        }
        O::DoesNotSupportRequestedMinHistorySize => smaller("history slots", qos.history_size),
        O::DoesNotSupportRequestedAmountOfPublishers => smaller("publishers", qos.max_publishers),
        O::DoesNotSupportRequestedAmountOfSubscribers => {
            smaller("subscribers", qos.max_subscribers)
        }
        O::DoesNotSupportRequestedAmountOfNodes => smaller("nodes", qos.max_nodes),
        O::InsufficientPermissions => PERMISSIONS.into(),
        O::ExceedsMaxNumberOfNodes => {
            " (every node slot of the service is taken: too many processes opened it)".into()
        }
        O::ServiceInCorruptedState | O::HangsInCreation => {
            " (its files are incomplete: a process crashed while creating it, or they were \
             altered; remove the stale files or use another --iox-prefix)"
                .into()
        }
        O::VersionMismatch => {
            " (created by a process built against another iceoryx2 version)".into()
        }
        _ => String::new(),
    }
}

/// As [`hint_pubsub`], for an event service.
pub(super) fn hint_event(e: &EventOpenOrCreateError) -> String {
    let EventOpenOrCreateError::EventOpenError(o) = e else {
        return String::new();
    };
    match o {
        EventOpenError::IncompatibleMessagingPattern => {
            " (a service of this name exists with another messaging pattern: created first by \
             another program)"
                .into()
        }
        EventOpenError::DoesNotSupportRequestedAmountOfNotifiers
        | EventOpenError::DoesNotSupportRequestedAmountOfListeners
        | EventOpenError::DoesNotSupportRequestedAmountOfNodes => {
            " (the service exists with smaller limits than the contract's: created first by \
             another process or another contract version)"
                .into()
        }
        EventOpenError::InsufficientPermissions => PERMISSIONS.into(),
        _ => String::new(),
    }
}

const PERMISSIONS: &str = " (its files belong to another user or are not readable: every process \
                           of a deployment runs as one dedicated user, see the README's \
                           \"Local processes\")";

//! Receiving from the contract's services in the CLI's processes: refused
//! samples are logged by `shared_types` and skipped, never misread.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared_types::ipc::{Message, ReceiveMsgError, Versioned, receive_msg, receive_state};

/// Take every fixed-size sample waiting.
pub fn drain_state<T>(sub: &Subscriber<ipc::Service, T, ()>, mut take: impl FnMut(T))
where
    T: Versioned + Copy + std::fmt::Debug + ZeroCopySend,
{
    loop {
        match receive_state(sub) {
            Ok(Some(x)) => take(x),
            Ok(None) => break,
            Err(ReceiveMsgError::Receive(e)) => {
                tracing::error!("{e}");
                break;
            }
            Err(_) => {}
        }
    }
}

/// The next message that decodes, if any.
pub fn next_msg<M: Message>(sub: &Subscriber<ipc::Service, [u8], ()>) -> Option<M> {
    loop {
        match receive_msg::<_, M>(sub) {
            Ok(x) => return x,
            Err(ReceiveMsgError::Receive(e)) => {
                tracing::error!("{e}");
                return None;
            }
            Err(_) => {} // refused and logged
        }
    }
}

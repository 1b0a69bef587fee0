//! Reading named parameters with PARAM_REQUEST_READ (MAVLink parameter
//! protocol): the vehicle answers each with a PARAM_VALUE.
//!
//! Every name is requested at once (a handful of small messages) and
//! re-requested on its own when no answer came within [`PARAM_TIMEOUT_MS`]
//! (PX4 answers within one telemetry cycle; a lost request or answer is
//! the usual cause), at most [`PARAM_MAX_RETRIES`] times. PX4 sends float
//! parameters as MAV_PARAM_TYPE_REAL32; another type means the name is not
//! the float parameter we expect, and the value is not used.

use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_REQUEST_READ_DATA};
use tracing::debug;

use super::{Millis, Outbox, Peer, is_for};

/// How long to wait for a PARAM_VALUE before re-requesting.
pub const PARAM_TIMEOUT_MS: Millis = 1000;
/// Re-requests of one parameter before giving up on it.
pub const PARAM_MAX_RETRIES: u8 = 3;

/// Why one parameter could not be read.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ParamReadError {
    /// No PARAM_VALUE after every re-request: the vehicle does not have
    /// the parameter, or does not answer.
    #[error("no PARAM_VALUE after {retries} re-requests")]
    TimedOut { retries: u8 },
    /// Answered with another type than MAV_PARAM_TYPE_REAL32.
    #[error("sent as {0:?}, expected MAV_PARAM_TYPE_REAL32")]
    WrongType(MavParamType),
}

/// The outcome of a read: one entry per requested name, in request order.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValues {
    pub results: Vec<(&'static str, Result<f32, ParamReadError>)>,
}

impl ParamValues {
    /// The names that could not be read.
    pub fn failed(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.results
            .iter()
            .filter(|(_, r)| r.is_err())
            .map(|(n, _)| *n)
    }
}

#[derive(Debug, Clone)]
struct Pending {
    name: &'static str,
    retries: u8,
    deadline: Millis,
}

/// A read of some parameters from one vehicle. See [`super`] for how
/// machines are driven.
#[derive(Debug, Clone)]
pub struct ParamRead {
    target: Peer,
    local: Option<Peer>,
    timeout_ms: Millis,
    max_retries: u8,
    pending: Vec<Pending>,
    results: Vec<(&'static str, Result<f32, ParamReadError>)>,
    order: Vec<&'static str>,
    finished: bool,
}

/// The PARAM_REQUEST_READ of `name` (by id: `param_index` -1).
pub fn request_read(target: Peer, name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: target.system_id,
        target_component: target.component_id,
        param_id: name.into(),
    })
}

impl ParamRead {
    /// Requests every one of `names` from `target`.
    pub fn new(target: Peer, names: &[&'static str], now: Millis, out: &mut Outbox) -> Self {
        Self::with_policy(target, names, PARAM_TIMEOUT_MS, PARAM_MAX_RETRIES, now, out)
    }

    /// As [`Self::new`] with its own timeout and retry count.
    pub fn with_policy(
        target: Peer,
        names: &[&'static str],
        timeout_ms: Millis,
        max_retries: u8,
        now: Millis,
        out: &mut Outbox,
    ) -> Self {
        for name in names {
            out.push(target, request_read(target, name));
        }
        ParamRead {
            target,
            local: None,
            timeout_ms,
            max_retries,
            pending: names
                .iter()
                .map(|&name| Pending {
                    name,
                    retries: 0,
                    deadline: now.saturating_add(timeout_ms),
                })
                .collect(),
            results: Vec::new(),
            order: names.to_vec(),
            finished: false,
        }
    }

    /// Also ignores messages addressed to anyone but `local`.
    pub fn with_local(mut self, local: Peer) -> Self {
        self.local = Some(local);
        self
    }

    /// Whether every name has an outcome.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// When [`Self::on_tick`] next has something to do.
    pub fn deadline(&self) -> Option<Millis> {
        self.pending.iter().map(|p| p.deadline).min()
    }

    /// Feeds one received message; a PARAM_VALUE from the target for a
    /// pending name settles it.
    pub fn on_message(
        &mut self,
        _now: Millis,
        from: Peer,
        msg: &MavMessage,
        _out: &mut Outbox,
    ) -> Option<ParamValues> {
        if self.finished || !self.target.matches(from) || !is_for(self.local, msg) {
            return None;
        }
        let MavMessage::PARAM_VALUE(v) = msg else {
            return None;
        };
        let name = v.param_id.to_str().ok()?;
        let i = self.pending.iter().position(|p| p.name == name)?;
        let p = self.pending.swap_remove(i);
        let result = if v.param_type == MavParamType::MAV_PARAM_TYPE_REAL32 {
            Ok(v.param_value)
        } else {
            Err(ParamReadError::WrongType(v.param_type))
        };
        self.results.push((p.name, result));
        self.finish_if_done()
    }

    /// Re-requests what timed out, or gives up on it.
    pub fn on_tick(&mut self, now: Millis, out: &mut Outbox) -> Option<ParamValues> {
        if self.finished {
            return None;
        }
        let mut i = 0;
        while i < self.pending.len() {
            let p = &mut self.pending[i];
            if now < p.deadline {
                i += 1;
            } else if p.retries >= self.max_retries {
                let retries = p.retries;
                let p = self.pending.swap_remove(i);
                self.results
                    .push((p.name, Err(ParamReadError::TimedOut { retries })));
            } else {
                p.retries += 1;
                p.deadline = now.saturating_add(self.timeout_ms);
                debug!(
                    target_system = self.target.system_id,
                    param = p.name,
                    retry = p.retries,
                    "parameter re-requested"
                );
                out.push(self.target, request_read(self.target, p.name));
                i += 1;
            }
        }
        self.finish_if_done()
    }

    fn finish_if_done(&mut self) -> Option<ParamValues> {
        if !self.pending.is_empty() {
            return None;
        }
        self.finished = true;
        let mut results = std::mem::take(&mut self.results);
        results.sort_by_key(|(n, _)| self.order.iter().position(|o| o == n));
        Some(ParamValues { results })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::PARAM_VALUE_DATA;

    const V: Peer = Peer {
        system_id: 1,
        component_id: 1,
    };

    fn value(name: &str, v: f32, t: MavParamType) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: v,
            param_count: 900,
            param_index: 12,
            param_id: name.into(),
            param_type: t,
        })
    }

    fn requested(out: &mut Outbox) -> Vec<String> {
        out.drain()
            .map(|o| match o.msg {
                MavMessage::PARAM_REQUEST_READ(d) => {
                    assert_eq!((d.target_system, d.target_component), (1, 1));
                    assert_eq!(d.param_index, -1, "by name");
                    d.param_id.to_str().unwrap().to_string()
                }
                m => panic!("{m:?}"),
            })
            .collect()
    }

    const REAL32: MavParamType = MavParamType::MAV_PARAM_TYPE_REAL32;

    #[test]
    fn reads_every_name_and_keeps_the_request_order() {
        let mut out = Outbox::new();
        let mut r = ParamRead::new(V, &["MPC_XY_CRUISE", "BAT_CRIT_THR"], 0, &mut out);
        assert_eq!(requested(&mut out), ["MPC_XY_CRUISE", "BAT_CRIT_THR"]);
        assert_eq!(r.deadline(), Some(PARAM_TIMEOUT_MS));
        // Another system's answer, an unrequested name: not ours.
        let other = Peer::autopilot(2);
        assert!(
            r.on_message(5, other, &value("BAT_CRIT_THR", 0.1, REAL32), &mut out)
                .is_none()
        );
        assert!(
            r.on_message(5, V, &value("NAV_DLL_ACT", 0.0, REAL32), &mut out)
                .is_none()
        );
        assert!(
            r.on_message(6, V, &value("BAT_CRIT_THR", 0.07, REAL32), &mut out)
                .is_none()
        );
        let done = r
            .on_message(7, V, &value("MPC_XY_CRUISE", 5.0, REAL32), &mut out)
            .unwrap();
        assert_eq!(
            done.results,
            vec![("MPC_XY_CRUISE", Ok(5.0)), ("BAT_CRIT_THR", Ok(0.07))]
        );
        assert!(r.is_finished() && r.deadline().is_none() && out.is_empty());
        assert!(
            r.on_message(8, V, &value("MPC_XY_CRUISE", 5.0, REAL32), &mut out)
                .is_none(),
            "inert"
        );
    }

    #[test]
    fn a_lost_request_is_repeated_then_given_up() {
        let mut out = Outbox::new();
        let mut r = ParamRead::new(V, &["MPC_TKO_SPEED", "RTL_RETURN_ALT"], 0, &mut out);
        out.drain();
        r.on_message(10, V, &value("RTL_RETURN_ALT", 30.0, REAL32), &mut out);
        assert!(r.on_tick(999, &mut out).is_none());
        assert!(out.is_empty(), "not before the timeout");
        // Only the unanswered one is re-requested, every timeout.
        let mut now = 0;
        for retry in 1..=PARAM_MAX_RETRIES {
            now = r.deadline().unwrap();
            assert_eq!(now, Millis::from(retry) * PARAM_TIMEOUT_MS);
            assert!(r.on_tick(now, &mut out).is_none());
            assert_eq!(requested(&mut out), ["MPC_TKO_SPEED"]);
        }
        // The answer to the last re-request comes in time.
        let done = r
            .on_message(now + 10, V, &value("MPC_TKO_SPEED", 1.5, REAL32), &mut out)
            .unwrap();
        assert_eq!(
            done.results,
            vec![("MPC_TKO_SPEED", Ok(1.5)), ("RTL_RETURN_ALT", Ok(30.0))]
        );
    }

    #[test]
    fn a_vehicle_that_never_answers_times_out() {
        let mut out = Outbox::new();
        let mut r = ParamRead::new(V, &["MPC_XY_CRUISE", "BAT_CRIT_THR"], 0, &mut out);
        let mut sent = requested(&mut out).len();
        let mut done = None;
        while done.is_none() {
            let now = r.deadline().expect("a deadline until it gives up");
            done = r.on_tick(now, &mut out);
            sent += requested(&mut out).len();
        }
        let done = done.unwrap();
        assert_eq!(sent, 2 * (1 + usize::from(PARAM_MAX_RETRIES)));
        let timed_out = Err(ParamReadError::TimedOut {
            retries: PARAM_MAX_RETRIES,
        });
        assert_eq!(
            done.results,
            vec![("MPC_XY_CRUISE", timed_out), ("BAT_CRIT_THR", timed_out)]
        );
        assert_eq!(
            done.failed().collect::<Vec<_>>(),
            ["MPC_XY_CRUISE", "BAT_CRIT_THR"]
        );
        assert!(r.is_finished() && r.deadline().is_none());
    }

    #[test]
    fn a_value_of_another_type_is_refused() {
        let mut out = Outbox::new();
        let mut r = ParamRead::new(V, &["BAT_CRIT_THR"], 0, &mut out);
        let done = r
            .on_message(
                3,
                V,
                &value("BAT_CRIT_THR", 7.0, MavParamType::MAV_PARAM_TYPE_INT32),
                &mut out,
            )
            .unwrap();
        assert_eq!(
            done.results,
            vec![(
                "BAT_CRIT_THR",
                Err(ParamReadError::WrongType(
                    MavParamType::MAV_PARAM_TYPE_INT32
                ))
            )]
        );
        assert!(
            done.results[0]
                .1
                .unwrap_err()
                .to_string()
                .contains("REAL32")
        );
    }
}

//! The parameter protocol as PX4's `mavlink_parameters.cpp` speaks it:
//! PARAM_REQUEST_READ (by name or index) / _LIST answered with PARAM_VALUE
//! (REAL32); PARAM_SET, addressed to this vehicle, of a known REAL32
//! parameter stores the value and echoes it with PARAM_VALUE; an unknown
//! name or another type changes nothing and gets no PARAM_VALUE (PX4 logs
//! it). A value set is flown from the next step ([`Vehicle::set_param`]).
//! Also home reset at arming, as PX4 does.

use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_VALUE_DATA};

use super::params::{PARAM_COUNT, Param};
use super::{SimTime, Vehicle};
use droneport_model::Speeds;

impl Vehicle {
    fn param_value(&self, p: Param) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.px4_params[p],
            param_count: PARAM_COUNT as u16,
            param_index: p.index() as u16,
            param_id: p.name().into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    /// Answers a parameter request or set; unknown names get no answer.
    pub(super) fn on_param_msg(&mut self, msg: &MavMessage, out: &mut Vec<MavMessage>) {
        match msg {
            MavMessage::PARAM_REQUEST_READ(d) => {
                let p = if d.param_index >= 0 {
                    Param::ALL.get(d.param_index as usize).copied()
                } else {
                    Param::from_name(d.param_id.to_str().unwrap_or_default())
                };
                out.extend(p.map(|p| self.param_value(p)));
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                out.extend(Param::ALL.map(|p| self.param_value(p)));
            }
            // PX4 takes a set only addressed to it (no broadcast).
            MavMessage::PARAM_SET(d)
                if d.target_system == self.sysid
                    && (d.target_component == self.compid || d.target_component == 0) =>
            {
                let name = d.param_id.to_str().unwrap_or_default();
                match Param::from_name(name) {
                    None => tracing::warn!(sysid = self.sysid, name, "PARAM_SET: unknown param"),
                    Some(_) if d.param_type != MavParamType::MAV_PARAM_TYPE_REAL32 => {
                        tracing::warn!(sysid = self.sysid, name, kind = ?d.param_type,
                            "PARAM_SET: param types mismatch")
                    }
                    Some(p) => {
                        self.set_param(p, d.param_value);
                        out.push(self.param_value(p));
                    }
                }
            }
            _ => {}
        }
    }

    /// Sets a parameter; the flight follows from now on. A speed or rate
    /// that a DO_CHANGE_SPEED overrode stays overridden (PX4 flies the
    /// mission's speed over MPC_XY_CRUISE), the others take the new value.
    pub fn set_param(&mut self, p: Param, value: f32) {
        tracing::info!(sysid = self.sysid, name = p.name(), value, "param set");
        let before = self.params.own_speeds();
        self.px4_params[p] = value;
        let px4 = &self.px4_params;
        match p {
            Param::MpcXyCruise => self.params.speed_mps = px4.cruise_mps(),
            Param::MpcZVAutoUp | Param::MpcZVAutoDn | Param::MpcZVelMaxUp | Param::MpcZVelMaxDn
                if self.params.vertical.is_some() =>
            {
                self.params.vertical = Some(px4.mission_rates());
            }
            Param::RtlReturnAlt => self.params.rtl_return_alt_m = px4.get(p),
            // The others are read where they are flown.
            _ => {}
        }
        self.speeds = follow(self.speeds, before, self.params.own_speeds());
    }

    /// PX4 sets home where it arms (after a swap: the station's pad) and
    /// announces it with HOME_POSITION.
    pub(super) fn on_armed(&mut self, now: SimTime, out: &mut Vec<MavMessage>) {
        if self.on_ground() {
            self.home = self.pos;
        }
        out.push(self.home_msg(now));
    }
}

/// The speeds in force after the own speeds changed from `before` to
/// `after`: each one still at its old own value follows.
fn follow(now: Speeds, before: Speeds, after: Speeds) -> Speeds {
    let pick = |x: f64, b: f64, a: f64| if x == b { a } else { x };
    Speeds {
        horizontal_mps: pick(
            now.horizontal_mps,
            before.horizontal_mps,
            after.horizontal_mps,
        ),
        vertical: match (now.vertical, before.vertical, after.vertical) {
            (Some(mut n), Some(b), Some(a)) => {
                n.climb_mps = pick(n.climb_mps, b.climb_mps, a.climb_mps);
                n.descent_mps = pick(n.descent_mps, b.descent_mps, a.descent_mps);
                Some(n)
            }
            _ => now.vertical,
        },
    }
}

#[cfg(test)]
#[path = "param_tests.rs"]
mod tests;

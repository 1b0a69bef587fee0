//! A Droneport battery-swap station, sans IO: slots with charge, reported
//! like the real station (one BATTERY_STATUS per slot per second), and a swap
//! that takes `swap_time_s` once a disarmed UAV sits on the pad.

use crate::vehicle::SimTime;
use droneport_model::Point;
use mavlink::dialects::common::*;

/// What a finished swap does to the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwapDone {
    pub vehicle: u8,
    /// Charge of the pack now in the vehicle.
    pub soc: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Swap {
    vehicle: u8,
    ends: SimTime,
}

/// One station. Slots always hold a pack: a swap puts the old one where the
/// fresh one was, and it charges from there.
#[derive(Debug, Clone)]
pub struct Station {
    pub sysid: u8,
    pub compid: u8,
    /// Pad position in the world's local frame.
    pub position: Point,
    /// Charge of each slot's pack, 0..=1.
    pub slots: Vec<f64>,
    pub swap_time_s: f64,
    /// SoC per second a slot charges (0: no charging, the planner's model of
    /// "batteries" as the number of swaps).
    pub charge_rate_per_s: f64,
    swap: Option<Swap>,
    /// The vehicle that was served and has not left the pad yet.
    served: Option<u8>,
    next_report: SimTime,
    swaps_done: u32,
    /// The `cover` parameter (the real station's lid), echoed on PARAM_SET.
    pub cover: f32,
}

impl Station {
    pub fn new(sysid: u8, position: Point, slots: Vec<f64>, swap_time_s: f64) -> Self {
        Station {
            sysid,
            compid: 1,
            position,
            slots,
            swap_time_s,
            charge_rate_per_s: 0.0,
            swap: None,
            served: None,
            next_report: 0.0,
            swaps_done: 0,
            cover: 0.0,
        }
    }

    /// The vehicle being swapped now, if any.
    pub fn swapping(&self) -> Option<u8> {
        self.swap.map(|s| s.vehicle)
    }

    pub fn swaps_done(&self) -> u32 {
        self.swaps_done
    }

    /// Answers PARAM_SET / PARAM_REQUEST_READ of `cover` with PARAM_VALUE.
    pub fn handle(&mut self, msg: &MavMessage) -> Vec<MavMessage> {
        let is_cover = |id: &mavlink::types::CharArray<16>| id.to_str().is_ok_and(|s| s == "cover");
        match msg {
            MavMessage::PARAM_SET(p) if p.target_system == self.sysid && is_cover(&p.param_id) => {
                self.cover = p.param_value;
                tracing::info!(station = self.sysid, cover = self.cover, "cover set");
                vec![self.cover_msg()]
            }
            MavMessage::PARAM_REQUEST_READ(p)
                if p.target_system == self.sysid && is_cover(&p.param_id) =>
            {
                vec![self.cover_msg()]
            }
            _ => Vec::new(),
        }
    }

    fn cover_msg(&self) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.cover,
            param_count: 1,
            param_index: 0,
            param_id: "cover".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    /// Treats `vehicle` as already served (it started on the pad).
    pub fn mark_served(&mut self, vehicle: u8) {
        self.served = Some(vehicle);
    }

    /// The world tells the station who sits disarmed on its pad (`None`: the
    /// pad is empty or the vehicle armed). A new arrival starts a swap.
    pub fn pad(&mut self, vehicle: Option<u8>, now: SimTime) {
        match (vehicle, self.swap) {
            (None, Some(s)) => {
                tracing::warn!(
                    station = self.sysid,
                    vehicle = s.vehicle,
                    "swap aborted: vehicle left"
                );
                self.swap = None;
                self.served = None;
            }
            (None, None) => self.served = None,
            (Some(v), None) if self.served != Some(v) && !self.slots.is_empty() => {
                tracing::info!(station = self.sysid, vehicle = v, "swap started");
                self.swap = Some(Swap {
                    vehicle: v,
                    ends: now + self.swap_time_s,
                });
            }
            _ => {}
        }
    }

    /// Charges slots, finishes a due swap (handing the vehicle's pack `soc`
    /// over via `vehicle_soc`), and emits the slot reports and a heartbeat.
    pub fn step(
        &mut self,
        dt_s: f64,
        now: SimTime,
        vehicle_soc: impl Fn(u8) -> Option<f64>,
    ) -> (Vec<MavMessage>, Option<SwapDone>) {
        for s in &mut self.slots {
            *s = (*s + self.charge_rate_per_s * dt_s).min(1.0);
        }
        let mut done = None;
        if let Some(sw) = self.swap
            && now + 1e-9 >= sw.ends
        {
            self.swap = None;
            if let Some(old) = vehicle_soc(sw.vehicle) {
                let (i, fresh) = self
                    .slots
                    .iter()
                    .copied()
                    .enumerate()
                    .reduce(|a, b| if b.1 > a.1 { b } else { a })
                    .expect("a swap starts only with slots");
                self.slots[i] = old;
                self.served = Some(sw.vehicle);
                self.swaps_done += 1;
                tracing::info!(
                    station = self.sysid,
                    vehicle = sw.vehicle,
                    slot = i,
                    fresh,
                    old,
                    "swap done"
                );
                done = Some(SwapDone {
                    vehicle: sw.vehicle,
                    soc: fresh,
                });
            }
        }
        let mut out = Vec::new();
        if now + 1e-9 >= self.next_report {
            out.push(self.heartbeat_msg());
            out.extend(self.slot_reports());
            self.next_report = if self.next_report + 1.0 + 1e-9 < now {
                now + 1.0
            } else {
                self.next_report + 1.0
            };
        }
        (out, done)
    }

    pub fn heartbeat_msg(&self) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GENERIC,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: if self.swap.is_some() {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    /// One BATTERY_STATUS per slot: `id` = slot, `battery_remaining` = %.
    /// `battery_function` is slot + 1 on the wire (see
    /// [`crate::mav::encode_station_battery`]); here it holds the closest value
    /// the dialect's enum can.
    pub fn slot_reports(&self) -> Vec<MavMessage> {
        self.slots
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                let function = match i {
                    0 => MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                    1 => MavBatteryFunction::MAV_BATTERY_FUNCTION_PROPULSION,
                    2 => MavBatteryFunction::MAV_BATTERY_FUNCTION_AVIONICS,
                    _ => MavBatteryFunction::MAV_BATTERY_FUNCTION_PAYLOAD,
                };
                let mut voltages = [u16::MAX; 10];
                voltages[0] = (4.0 * (3500.0 + 700.0 * c)).round() as u16;
                MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                    current_consumed: -1,
                    energy_consumed: -1,
                    temperature: i16::MAX,
                    voltages,
                    current_battery: -1,
                    id: i as u8,
                    battery_function: function,
                    mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                    battery_remaining: (c * 100.0).round().clamp(0.0, 100.0) as i8,
                    time_remaining: 0,
                    // Never 0, so MAVLink 2 truncation keeps battery_function.
                    charge_state: if c >= 1.0 {
                        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
                    } else {
                        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CHARGING
                    },
                    ..Default::default()
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn station() -> Station {
        Station::new(
            201,
            Point::zeros(),
            vec![1.0, 0.5, 0.9, 1.0, 0.2, 0.7],
            60.0,
        )
    }

    #[test]
    fn reports_every_slot_each_second() {
        let mut s = station();
        let mut per_slot = vec![0; 6];
        let mut t = 0.0;
        for _ in 0..500 {
            let (out, _) = s.step(0.02, t, |_| None);
            for m in out {
                if let MavMessage::BATTERY_STATUS(b) = m {
                    per_slot[b.id as usize] += 1;
                    assert_eq!(
                        b.battery_remaining,
                        (s.slots[b.id as usize] * 100.0).round() as i8
                    );
                }
            }
            t += 0.02;
        }
        assert_eq!(per_slot, vec![10; 6]);
        // The wire form carries battery_function = slot + 1 for every slot.
        let reports = s.slot_reports();
        let bytes = crate::mav::encode_station_battery(201, 1, 0, &reports[5]);
        assert_eq!(bytes[10 + 33], 6);
    }

    #[test]
    fn swap_takes_swap_time_and_exchanges_the_fullest_pack() {
        let mut s = station();
        let dt = 0.1;
        let mut t = 0.0;
        s.pad(Some(3), t);
        assert_eq!(s.swapping(), Some(3));
        let mut finished = None;
        while t < 100.0 {
            t += dt;
            s.pad(Some(3), t);
            let (_, done) = s.step(dt, t, |v| (v == 3).then_some(0.25));
            if let Some(d) = done {
                finished = Some((t, d));
                break;
            }
        }
        let (at, d) = finished.expect("swap finished");
        assert!((at - 60.0).abs() < dt + 1e-9, "swap ended at {at}");
        assert_eq!(
            d,
            SwapDone {
                vehicle: 3,
                soc: 1.0
            }
        );
        assert_eq!(s.slots[0], 0.25);
        // Staying on the pad does not start another swap; leaving and coming back does.
        s.pad(Some(3), t + 1.0);
        assert_eq!(s.swapping(), None);
        s.pad(None, t + 2.0);
        s.pad(Some(3), t + 3.0);
        assert_eq!(s.swapping(), Some(3));
    }

    #[test]
    fn cover_parameter_is_echoed() {
        let mut s = station();
        let out = s.handle(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 1.0,
            target_system: 201,
            target_component: 1,
            param_id: "cover".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
        assert!(matches!(&out[..], [MavMessage::PARAM_VALUE(v)] if v.param_value == 1.0));
        assert_eq!(s.cover, 1.0);
    }

    #[test]
    fn leaving_aborts_and_charging_fills() {
        let mut s = station();
        s.charge_rate_per_s = 0.01;
        s.pad(Some(1), 0.0);
        s.pad(None, 10.0);
        assert_eq!(s.swapping(), None);
        for i in 0..100 {
            s.step(1.0, i as f64, |_| None);
        }
        assert!(s.slots.iter().all(|&c| c == 1.0));
    }
}

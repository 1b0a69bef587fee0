//! A Droneport battery-swap station, sans IO: slots with charge, reported
//! like the real station (one BATTERY_STATUS per slot per second, nothing
//! for an empty slot: the bridge empties a slot after 1.5 s of silence),
//! and a swap that takes `swap_time_s` once a disarmed UAV sits on the pad
//! and a pack is charged. A pack put in a slot charges linearly from its
//! SoC to full in `charge_time_s`; a UAV landing while no pack is at
//! `charged_soc` or more waits on the pad (disarmed) until one is.

use crate::vehicle::SimTime;
use droneport_model::Point;
use mavlink::dialects::common::*;

/// The SoC from which a pack counts as charged unless told otherwise (the
/// bridge's default `charged_pct`, 95 %).
pub const DEFAULT_CHARGED_SOC: f64 = 0.95;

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
    /// Seconds a pack takes from the SoC it was put in with to full (0: no
    /// charging, the planner's model of "batteries" as the number of swaps).
    charge_time_s: f64,
    /// A pack at this SoC or more is charged: only such a pack is swapped
    /// in (the bridge's `charged_pct`, 95 % by default).
    pub charged_soc: f64,
    /// Per slot: SoC per second it charges (set when a pack is put in).
    charge_rates: Vec<f64>,
    swap: Option<Swap>,
    /// The vehicle waiting on the pad for a charged pack.
    waiting: Option<u8>,
    /// The vehicle that was served and has not left the pad yet.
    served: Option<u8>,
    next_report: SimTime,
    swaps_done: u32,
    /// The `cover` parameter (the real station's lid), echoed on PARAM_SET.
    pub cover: f32,
}

impl Station {
    /// A station with one slot per pack in `slots` (SoC 0..=1 each; no
    /// slots: a station without batteries, which still sends its
    /// heartbeat), no charging, [`DEFAULT_CHARGED_SOC`].
    pub fn new(sysid: u8, position: Point, slots: Vec<f64>, swap_time_s: f64) -> Self {
        let n = slots.len();
        Station {
            sysid,
            compid: 1,
            position,
            slots,
            swap_time_s,
            charge_time_s: 0.0,
            charged_soc: DEFAULT_CHARGED_SOC,
            charge_rates: vec![0.0; n],
            swap: None,
            waiting: None,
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

    /// Swaps finished so far.
    pub fn swaps_done(&self) -> u32 {
        self.swaps_done
    }

    /// Charging: every pack goes from its SoC now (and every pack put in
    /// later from its SoC then) to full linearly in `seconds`; 0 or less:
    /// no charging.
    pub fn set_charge_time_s(&mut self, seconds: f64) {
        self.charge_time_s = seconds.max(0.0);
        for (rate, soc) in self.charge_rates.iter_mut().zip(&self.slots) {
            *rate = if self.charge_time_s > 0.0 {
                (1.0 - soc).max(0.0) / self.charge_time_s
            } else {
                0.0
            };
        }
    }

    /// The charge time in force (0: no charging).
    pub fn charge_time_s(&self) -> f64 {
        self.charge_time_s
    }

    /// The vehicle on the pad waiting for a charged pack, if any.
    pub fn waiting(&self) -> Option<u8> {
        self.waiting
    }

    /// Packs at [`Self::charged_soc`] or more.
    pub fn charged(&self) -> usize {
        self.slots
            .iter()
            .filter(|&&c| c + 1e-9 >= self.charged_soc)
            .count()
    }

    /// The slot with the fullest pack and its SoC.
    fn fullest(&self) -> Option<(usize, f64)> {
        self.slots
            .iter()
            .copied()
            .enumerate()
            .reduce(|a, b| if b.1 > a.1 { b } else { a })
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
            (None, None) => {
                self.served = None;
                self.waiting = None;
            }
            (Some(v), None) if self.served != Some(v) => {
                if self.charged() > 0 {
                    tracing::info!(station = self.sysid, vehicle = v, "swap started");
                    self.waiting = None;
                    self.swap = Some(Swap {
                        vehicle: v,
                        ends: now + self.swap_time_s,
                    });
                } else if self.waiting != Some(v) {
                    tracing::info!(
                        station = self.sysid,
                        vehicle = v,
                        fullest = self.fullest().map(|f| f.1),
                        "no charged pack: vehicle waits on the pad"
                    );
                    self.waiting = Some(v);
                }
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
        for (s, rate) in self.slots.iter_mut().zip(&self.charge_rates) {
            *s = (*s + rate * dt_s).min(1.0);
        }
        let mut done = None;
        if let Some(sw) = self.swap
            && now + 1e-9 >= sw.ends
        {
            self.swap = None;
            if let Some(old) = vehicle_soc(sw.vehicle) {
                let Some((i, fresh)) = self.fullest() else {
                    // A swap starts only with a charged pack; slots do not vanish.
                    return (Vec::new(), None);
                };
                self.slots[i] = old;
                // From its SoC to full in charge_time_s.
                self.charge_rates[i] = if self.charge_time_s > 0.0 {
                    (1.0 - old).max(0.0) / self.charge_time_s
                } else {
                    0.0
                };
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
        s.set_charge_time_s(100.0);
        s.pad(Some(1), 0.0);
        s.pad(None, 10.0);
        assert_eq!(s.swapping(), None);
        for i in 0..100 {
            s.step(1.0, i as f64, |_| None);
        }
        assert!(s.slots.iter().all(|&c| c == 1.0));
    }

    /// A pack charges linearly from the SoC it was put in with to full in
    /// the charge time, and BATTERY_STATUS reports it.
    #[test]
    fn charging_is_linear_from_the_packs_soc_in_charge_time() {
        let mut s = Station::new(201, Point::zeros(), vec![0.2, 1.0], 30.0);
        s.set_charge_time_s(100.0);
        let mut t = 0.0;
        let mut reported = Vec::new();
        while t < 120.0 - 1e-9 {
            t += 0.5;
            let (out, _) = s.step(0.5, t, |_| None);
            for m in out {
                if let MavMessage::BATTERY_STATUS(b) = m
                    && b.id == 0
                {
                    reported.push((t, b.battery_remaining));
                }
            }
            if (t - 50.0).abs() < 1e-9 {
                assert!((s.slots[0] - 0.6).abs() < 1e-9, "{}", s.slots[0]);
            }
        }
        assert_eq!(s.slots, vec![1.0, 1.0]);
        // Reported as it charges: 60 % at 50 s, full from 100 s.
        let at = |x: f64| {
            reported
                .iter()
                .find(|r| (r.0 - x).abs() < 1e-9)
                .map(|r| r.1)
        };
        assert_eq!(at(50.0), Some(60));
        assert_eq!(at(100.0), Some(100));
        assert!(reported.windows(2).all(|w| w[0].1 <= w[1].1));
    }

    /// A UAV landing while no pack is charged waits on the pad until one
    /// is at the threshold, then the swap runs its swap time.
    #[test]
    fn a_uav_waits_on_the_pad_for_a_charged_pack() {
        let mut s = Station::new(201, Point::zeros(), vec![0.5, 0.3], 20.0);
        s.set_charge_time_s(100.0);
        assert_eq!(s.charged_soc, DEFAULT_CHARGED_SOC);
        let dt = 0.1;
        let mut t = 0.0;
        let mut started = None;
        let mut finished = None;
        while t < 200.0 && finished.is_none() {
            s.pad(Some(4), t);
            if started.is_none() {
                if s.swapping().is_some() {
                    started = Some(t);
                } else {
                    assert_eq!(s.waiting(), Some(4));
                }
            }
            t += dt;
            let (_, done) = s.step(dt, t, |v| (v == 4).then_some(0.1));
            if let Some(d) = done {
                finished = Some((t, d));
            }
        }
        // Slot 0 reaches 95 % at 0.45 / (0.5 / 100 s) = 90 s.
        let started = started.expect("swap started");
        assert!((started - 90.0).abs() <= dt + 1e-9, "started at {started}");
        let (at, d) = finished.expect("swap finished");
        assert!((at - started - 20.0).abs() <= dt + 1e-9, "done at {at}");
        assert!(d.soc >= 0.95 && d.soc <= 1.0, "{}", d.soc);
        assert_eq!(s.slots[0], 0.1);
        assert_eq!(s.waiting(), None);
        // A higher threshold makes it wait longer; leaving ends the wait.
        let mut s = Station::new(201, Point::zeros(), vec![0.5], 20.0);
        s.charged_soc = 1.0;
        s.pad(Some(4), 0.0);
        assert_eq!((s.swapping(), s.waiting()), (None, Some(4)));
        s.pad(None, 1.0);
        assert_eq!(s.waiting(), None);
    }

    /// No batteries: heartbeats, no slot reports (the real station is
    /// silent about empty slots), and a UAV on the pad is never swapped.
    #[test]
    fn a_station_without_batteries_still_sends_its_heartbeat() {
        let mut s = Station::new(203, Point::zeros(), Vec::new(), 20.0);
        s.set_charge_time_s(100.0);
        let mut heartbeats = 0;
        let mut t = 0.0;
        while t < 10.0 {
            s.pad(Some(2), t);
            t += 0.1;
            let (out, done) = s.step(0.1, t, |_| Some(0.3));
            assert!(done.is_none());
            for m in out {
                match m {
                    MavMessage::HEARTBEAT(_) => heartbeats += 1,
                    MavMessage::BATTERY_STATUS(_) => panic!("an empty slot reported"),
                    _ => {}
                }
            }
        }
        assert!((10..=11).contains(&heartbeats), "{heartbeats}");
        assert_eq!((s.swapping(), s.waiting(), s.charged()), (None, Some(2), 0));
    }
}

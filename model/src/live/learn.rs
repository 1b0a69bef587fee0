//! What the live model learns about each vehicle from its own telemetry,
//! because the real aircraft is not its configuration: PX4 slows down at
//! corners (a lawn-mower survey took 20 % longer than distance / cruise
//! speed) and a pack may drain 25-30 % faster than the configured flight
//! time says.
//!
//! - Drain: the instants where the reported SoC changes (PX4 reports whole
//!   percent at 0.5 Hz, so a value is only known to fall at its change
//!   instants), fitted with a least-squares line while the vehicle is armed
//!   and in the air. A landing, a disarm or a SoC jump up (a new pack)
//!   starts a new estimate; until it has evidence of its own, the last
//!   flight's estimate stands (the airframe, payload and wind that made
//!   one pack drain fast are still there with the next: forgetting it at
//!   every swap planned each new pack as configured, and it landed below
//!   min SoC).
//! - Progress: the time between successive changes of the current mission
//!   item in AUTO.MISSION against the model's time for the same legs
//!   ([`crate::Speeds::leg_time`] and the holds), summed over the last
//!   [`PROGRESS_WINDOW`] legs (the sum telescopes, so sampling jitter only
//!   counts at its two ends). Kept across swaps: it is the vehicle on its
//!   route.
//!
//! Neither is used before [`MIN_DRAIN_DROP`] / [`MIN_DRAIN_SPAN_S`] or
//! [`MIN_PROGRESS_LEGS`] / [`MIN_PROGRESS_MODEL_S`] of evidence, both are
//! clamped to plausible bounds, and the plan only ever takes the worse of
//! learned and configured ([`Learned::planned_drain`],
//! [`Learned::planned_speed`]): a vehicle doing better than configured is
//! planned as configured.

use std::collections::VecDeque;

use shared_types::MissionItem;
use shared_types::ipc::{LandedState, VehicleState};

use crate::route::{RouteRules, mission_route};
use crate::{LegShape, Point};

/// Least SoC fall (fraction) the drain estimate needs: 5 steps of 1 %.
pub const MIN_DRAIN_DROP: f64 = 0.05;
/// Least time (s) between the first and last SoC change the drain estimate needs.
pub const MIN_DRAIN_SPAN_S: f64 = 60.0;
/// Plausible measured / configured drain: outside this the SoC report is
/// taken as broken, the factor is clamped.
pub const DRAIN_BOUNDS: (f64, f64) = (0.5, 3.0);
/// Least legs the progress estimate needs.
pub const MIN_PROGRESS_LEGS: usize = 3;
/// Least model time (s) of those legs.
pub const MIN_PROGRESS_MODEL_S: f64 = 60.0;
/// Plausible model time / flown time.
pub const PROGRESS_BOUNDS: (f64, f64) = (0.3, 1.5);
/// Legs the progress estimate is taken over (the latest ones).
pub const PROGRESS_WINDOW: usize = 40;
/// A SoC rise of more than this is a new pack.
const SWAP_RISE: f32 = 0.02;

/// What has been learned about one vehicle ([`super::WorldModel::learned`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Learned {
    /// Measured drain over configured drain (1 / `max_flight_time_s`):
    /// 1.25 drains 25 % faster. `None` until there is enough evidence.
    pub drain_factor: Option<f64>,
    /// SoC fall and seconds the drain estimate rests on so far.
    pub drain_evidence: (f64, f64),
    /// Model time over flown time of the legs flown: 0.8 progresses at
    /// 80 % of the model's speed. `None` until there is enough evidence.
    pub progress_factor: Option<f64>,
    /// Legs and their model seconds the progress estimate rests on.
    pub progress_evidence: (usize, f64),
}

impl Learned {
    /// The drain factor the plan uses: never below the configured (1).
    pub fn planned_drain(&self) -> f64 {
        self.drain_factor.unwrap_or(1.0).max(1.0)
    }

    /// The speed factor the plan uses: never above the configured (1).
    pub fn planned_speed(&self) -> f64 {
        self.progress_factor.unwrap_or(1.0).min(1.0)
    }
}

/// One leg between two current-item changes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FlownLeg {
    /// Current item before and after: the vehicle left the route point
    /// before `from` and then the one before `to`.
    from: u16,
    to: u16,
    flown_s: f64,
}

/// The evidence gathered for one vehicle.
#[derive(Debug, Clone, Default)]
pub(super) struct Track {
    /// Last reported SoC of this estimate and the change instants (s, SoC).
    soc: Option<f32>,
    steps: Vec<(f64, f64)>,
    /// SoC use per second measured over the last flight with evidence.
    prior_rate: Option<f64>,
    /// Last current-item change seen in AUTO.MISSION, in the air: (seq, s).
    change: Option<(u16, f64)>,
    legs: VecDeque<FlownLeg>,
}

/// PX4 AUTO.MISSION: main mode 4 (AUTO), sub mode 4 (MISSION).
fn in_mission_mode(custom_mode: u32) -> bool {
    (custom_mode >> 16) & 0xff == 4 && (custom_mode >> 24) == 4
}

/// Armed and not on the ground (a vehicle that does not report its landed
/// state counts as flying while armed).
fn flying(s: &VehicleState) -> bool {
    s.is_armed() && s.landed_state != LandedState::ON_GROUND
}

impl Track {
    /// Takes one sample, `prev` the vehicle's sample before it, `t` its
    /// time in simulated seconds.
    pub(super) fn update(&mut self, prev: Option<&VehicleState>, s: &VehicleState, t: f64) {
        self.update_drain(s, t);
        self.update_progress(prev, s, t);
    }

    fn update_drain(&mut self, s: &VehicleState, t: f64) {
        let soc = s.soc().filter(|x| x.is_finite() && (0.0..=1.0).contains(x));
        let (true, Some(soc)) = (flying(s), soc) else {
            self.reset_drain();
            return;
        };
        match self.soc {
            None => self.soc = Some(soc),
            Some(last) if soc > last + SWAP_RISE => {
                tracing::debug!(
                    sysid = s.sysid,
                    "SoC rose: a new pack, drain estimate reset"
                );
                self.reset_drain();
                self.soc = Some(soc);
            }
            Some(last) if soc < last => {
                self.steps.push((t, f64::from(soc)));
                self.soc = Some(soc);
            }
            Some(_) => {}
        }
    }

    fn reset_drain(&mut self) {
        if let (Some(rate), _, _) = self.drain_per_s() {
            self.prior_rate = Some(rate);
        }
        self.soc = None;
        self.steps.clear();
    }

    fn update_progress(&mut self, prev: Option<&VehicleState>, s: &VehicleState, t: f64) {
        let on_mission = |v: &VehicleState| flying(v) && in_mission_mode(v.custom_mode);
        let Some(p) = prev.filter(|p| on_mission(p) && on_mission(s)) else {
            self.change = None;
            return;
        };
        if p.mission_version != s.mission_version || s.mission_seq < p.mission_seq {
            self.change = None;
            return;
        }
        if s.mission_seq == p.mission_seq {
            return;
        }
        if let Some((from, t0)) = self.change
            && from == p.mission_seq
            && t > t0
        {
            self.legs.push_back(FlownLeg {
                from,
                to: s.mission_seq,
                flown_s: t - t0,
            });
            while self.legs.len() > PROGRESS_WINDOW {
                self.legs.pop_front();
            }
        }
        self.change = Some((s.mission_seq, t));
    }

    /// The SoC use per second the drain estimate stands on now: this
    /// pack's measurement, else the last flight's (what a restarted
    /// process keeps, [`Self::set_prior_rate`]).
    pub(super) fn rate(&self) -> Option<f64> {
        self.drain_per_s().0.or(self.prior_rate)
    }

    /// Starts from a rate measured before (by a process that restarted):
    /// it stands until this pack has evidence of its own.
    pub(super) fn set_prior_rate(&mut self, rate: f64) {
        if rate.is_finite() && rate > 0.0 {
            self.prior_rate = Some(rate);
        }
    }

    /// A new mission was uploaded: legs of another route are no evidence.
    pub(super) fn mission_changed(&mut self) {
        self.legs.clear();
        self.change = None;
    }

    /// Measured SoC use per second (least squares over the change
    /// instants) with the SoC fall and time span it rests on.
    fn drain_per_s(&self) -> (Option<f64>, f64, f64) {
        let (Some(first), Some(last)) = (self.steps.first(), self.steps.last()) else {
            return (None, 0.0, 0.0);
        };
        let (drop, span) = (first.1 - last.1, last.0 - first.0);
        if drop < MIN_DRAIN_DROP - 1e-9 || span < MIN_DRAIN_SPAN_S {
            return (None, drop, span);
        }
        let n = self.steps.len() as f64;
        let (mt, ms) = self
            .steps
            .iter()
            .fold((0.0, 0.0), |(a, b), &(t, s)| (a + t / n, b + s / n));
        let (mut sts, mut stt) = (0.0, 0.0);
        for &(t, s) in &self.steps {
            sts += (t - mt) * (s - ms);
            stt += (t - mt) * (t - mt);
        }
        let rate = (stt > 0.0).then(|| -sts / stt).filter(|r| *r > 0.0);
        (rate, drop, span)
    }

    /// What this evidence says about a vehicle configured with
    /// `max_flight_time_s` flying `items` by `rules`.
    pub(super) fn learned(
        &self,
        max_flight_time_s: f64,
        items: Option<&[MissionItem]>,
        rules: &RouteRules,
        place: impl Fn(&MissionItem) -> Point,
    ) -> Learned {
        let (rate, drop, span) = self.drain_per_s();
        let rate = rate.or(self.prior_rate);
        let drain_factor =
            rate.map(|r| (r * max_flight_time_s).clamp(DRAIN_BOUNDS.0, DRAIN_BOUNDS.1));
        let (mut legs, mut model_s, mut flown_s) = (0, 0.0, 0.0);
        if let Some(items) = items.filter(|_| !self.legs.is_empty()) {
            let departures = departures(items, rules, &place);
            for l in &self.legs {
                let m = departure_at(&departures, l.to) - departure_at(&departures, l.from);
                if m > 0.0 {
                    legs += 1;
                    model_s += m;
                    flown_s += l.flown_s;
                }
            }
        }
        let progress_factor =
            (legs >= MIN_PROGRESS_LEGS && model_s >= MIN_PROGRESS_MODEL_S && flown_s > 0.0)
                .then(|| (model_s / flown_s).clamp(PROGRESS_BOUNDS.0, PROGRESS_BOUNDS.1));
        Learned {
            drain_factor,
            drain_evidence: (drop, span),
            progress_factor,
            progress_evidence: (legs, model_s),
        }
    }
}

/// The model's time from the mission's first route point to leaving each
/// route point (its hold included): (seq, seconds), in route order.
fn departures(
    items: &[MissionItem],
    rules: &RouteRules,
    place: impl Fn(&MissionItem) -> Point,
) -> Vec<(u16, f64)> {
    let Some(first) = items.iter().find(|it| crate::route::is_route_point(it)) else {
        return Vec::new();
    };
    let r = mission_route(items, 0, place(first), rules, &place);
    let mut t = 0.0;
    let mut out = Vec::new();
    for k in 1..r.points.len() {
        t += r.speeds[k].leg_time(&r.points[k - 1], &r.points[k], LegShape::Straight) + r.holds[k];
        if let Some(seq) = r.seqs[k] {
            out.push((seq, t));
        }
    }
    out
}

/// When the current item becomes `seq`: the vehicle left the last route
/// point before it.
fn departure_at(departures: &[(u16, f64)], seq: u16) -> f64 {
    departures
        .iter()
        .rev()
        .find(|(s, _)| *s < seq)
        .map_or(0.0, |&(_, t)| t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flying_state(soc: f32, seq: u16) -> VehicleState {
        let mut s = VehicleState::unknown(1);
        s.armed = 1;
        s.landed_state = LandedState::IN_AIR;
        s.custom_mode = 0x0404_0000;
        s.soc = soc;
        s.mission_seq = seq;
        s.mission_version = 1;
        s
    }

    /// A pack draining `factor` times the configured rate (full in
    /// `max_s`), reported in whole percent (floored) at 0.5 Hz.
    fn drain(track: &mut Track, factor: f64, max_s: f64, from_s: f64, seconds: f64) {
        let mut prev: Option<VehicleState> = None;
        let mut t = from_s;
        while t < from_s + seconds {
            let true_soc = 1.0 - factor * (t - from_s) / max_s;
            let reported = ((true_soc * 100.0).floor() / 100.0) as f32;
            let s = flying_state(reported, 1);
            track.update(prev.as_ref(), &s, t);
            prev = Some(s);
            t += 2.0;
        }
    }

    fn rules() -> RouteRules {
        RouteRules {
            own: crate::Speeds {
                horizontal_mps: 5.0,
                vertical: None,
            },
            home: Point::zeros(),
            rtl_return_alt_m: 60.0,
        }
    }

    #[test]
    fn a_faster_drain_in_whole_percent_is_estimated_within_a_few_percent() {
        let mut track = Track::default();
        drain(&mut track, 1.25, 1200.0, 0.0, 300.0);
        let l = track.learned(1200.0, None, &rules(), |_| Point::zeros());
        let f = l.drain_factor.expect("300 s, 31 % fall: enough evidence");
        assert!((f - 1.25).abs() < 0.03, "{f}");
        assert!((l.planned_drain() - f).abs() < 1e-12);
    }

    #[test]
    fn too_little_evidence_is_not_used() {
        let mut track = Track::default();
        drain(&mut track, 1.25, 1200.0, 0.0, 40.0);
        let l = track.learned(1200.0, None, &rules(), |_| Point::zeros());
        assert_eq!(l.drain_factor, None, "{l:?}");
        assert_eq!(l.planned_drain(), 1.0);
    }

    #[test]
    fn a_new_estimate_starts_on_a_swap_and_on_landing_the_last_one_standing_until_then() {
        let mut track = Track::default();
        drain(&mut track, 1.3, 1200.0, 0.0, 300.0);
        assert!(
            track
                .learned(1200.0, None, &rules(), |_| Point::zeros())
                .drain_factor
                .is_some()
        );
        let learned = |t: &Track| t.learned(1200.0, None, &rules(), |_| Point::zeros());
        let first = learned(&track).drain_factor.unwrap();
        // A fresh pack: SoC jumps up. No evidence of its own yet: the last
        // pack's estimate stands.
        let s = flying_state(0.99, 1);
        track.update(None, &s, 400.0);
        let l = learned(&track);
        assert_eq!(l.drain_evidence, (0.0, 0.0), "a new estimate: {l:?}");
        assert_eq!(l.drain_factor, Some(first));
        // The new pack drains as configured: once it has evidence, that is
        // what is planned.
        drain(&mut track, 1.0, 1200.0, 500.0, 300.0);
        let l = learned(&track).drain_factor.unwrap();
        assert!((l - 1.0).abs() < 0.1, "{l}");
        // Landed and disarmed: this flight's estimate stands for the next.
        let mut s = flying_state(0.5, 1);
        s.landed_state = LandedState::ON_GROUND;
        s.armed = 0;
        track.update(None, &s, 900.0);
        let after = learned(&track);
        assert_eq!(after.drain_evidence, (0.0, 0.0));
        assert_eq!(after.drain_factor, Some(l));
    }

    #[test]
    fn a_better_than_configured_vehicle_is_planned_as_configured() {
        let mut track = Track::default();
        drain(&mut track, 0.8, 1200.0, 0.0, 600.0);
        let l = track.learned(1200.0, None, &rules(), |_| Point::zeros());
        assert!((l.drain_factor.unwrap() - 0.8).abs() < 0.03, "{l:?}");
        assert_eq!(l.planned_drain(), 1.0);
        let fast = Learned {
            progress_factor: Some(1.2),
            ..l
        };
        assert_eq!(fast.planned_speed(), 1.0);
    }

    /// Waypoints 100 m apart in a line along x, seq 0..n.
    fn line(n: u16) -> Vec<MissionItem> {
        (0..n)
            .map(|seq| MissionItem {
                seq,
                current: false,
                frame: 3,
                command: 16,
                params: [0.0, 0.0, 0.0, 0.0, 49.0, 13.0 + f64::from(seq) * 1e-3, 20.0],
                autocontinue: true,
            })
            .collect()
    }

    #[test]
    fn a_slower_vehicles_progress_factor_is_estimated() {
        let items = line(10);
        let place = |it: &MissionItem| Point::new((it.lon() - 13.0) * 1e5, 0.0, 20.0);
        let mut track = Track::default();
        let mut prev: Option<VehicleState> = None;
        // 100 m legs at 5 m/s are 20 s in the model; flown in 25 s.
        let mut t = 0.0;
        for seq in 1..10u16 {
            for _ in 0..25 {
                let s = flying_state(0.9, seq);
                track.update(prev.as_ref(), &s, t);
                prev = Some(s);
                t += 1.0;
            }
        }
        let l = track.learned(1200.0, Some(&items), &rules(), place);
        let f = l.progress_factor.expect("7 legs of 20 s");
        assert!((f - 0.8).abs() < 0.01, "{f} {l:?}");
        assert_eq!(
            l.progress_evidence.0, 7,
            "the first change starts the clock"
        );
        assert!((l.planned_speed() - f).abs() < 1e-12);
        // Out of mission mode the chain breaks; a new mission forgets it.
        track.mission_changed();
        let l = track.learned(1200.0, Some(&items), &rules(), place);
        assert_eq!(l.progress_factor, None);
    }
}

//! How the vehicle moves: the flight rules of the planning model
//! (`droneport_model`, FORMAT.md "The model") flown on a simulated clock,
//! so that a flight takes exactly the time the planner budgeted and a wrong
//! prediction shows as a failure instead of being absorbed by the simulator.
//!
//! Every motion is a queue of [`Leg`]s flown one after another within a
//! step's time budget (a leg that ends mid-step hands the rest of the step
//! to the next one, so step size never changes a flight's duration):
//! - a straight leg flies at constant velocity along the line, each axis
//!   capped ([`Speeds::leg_time`] with [`LegShape::Straight`]): with
//!   vertical rates it takes max(horizontal / v, rise / climb, drop /
//!   descent), without them the 3-D distance / v, as the model's legs;
//! - with vertical rates (PX4-like: MPC_Z_V_AUTO_UP/DN between waypoints)
//!   a start from the ground climbs vertically at MPC_TKO_SPEED to the
//!   item's altitude first and then flies level (the model's leg back from
//!   a station), a NAV_LAND item flies level over its point and descends
//!   vertically, and every landing descends on PX4's landing profile
//!   ([`super::LandingProfile`]); without them (the model's plain rule) a start from the
//!   ground and a NAV_LAND item are straight legs too;
//! - holds (NAV_WAYPOINT / NAV_LOITER_TIME param1 seconds, NAV_LOITER_TURNS
//!   turns * 2 pi |radius| / v, hovering in place) and DO_CHANGE_SPEED as
//!   the model's route rules; NAV_LOITER_UNLIM loiters until told otherwise;
//! - RETURN_TO_LAUNCH (item, mode, failsafe): straight up to max(altitude,
//!   home + `rtl_return_alt_m`), level over home, vertical landing.
//!
//! - horizontal speed as PX4 multicopters fly it in auto modes
//!   ([`Cornering`]): accelerating at MPC_ACC_HOR, braking before a
//!   waypoint along PX4's jerk-limited braking curve
//!   ([`max_speed_from_distance`]) down to the speed PX4 allows at the
//!   waypoint for the turn to the next leg ([`max_speed_in_waypoint`]:
//!   from the turn angle, MPC_XY_TRAJP * MPC_ACC_HOR and NAV_ACC_RAD), full
//!   speed through a straight continuation, a stop at the last waypoint,
//!   before a hold, a landing or a reposition target. The path is the
//!   model's (through each waypoint), only slower: a cornering route takes
//!   longer than the model's distance / speed, as on PX4.

use std::collections::VecDeque;

use droneport_model::route::RTL_RETURN_ALT_M;
use droneport_model::{LegShape, Point, Speeds, Uav, VerticalRates};
use mavlink::dialects::common::*;
use shared_types::{MavCmd as Cmd, MissionItem};

use super::{Landed, Mode, SimTime, Vehicle};
use crate::mav::is_global_frame;

/// DO_CHANGE_SPEED (MAV_CMD 178).
const DO_CHANGE_SPEED: u16 = 178;

/// What a planner on the safe side budgets for a PX4 at its defaults, the
/// slower figure of each pair, since the model has one climb and one
/// descent rate: climb MPC_TKO_SPEED 1.5 m/s (mission climbs are
/// MPC_Z_V_AUTO_UP 3 m/s), descent MPC_LAND_SPEED 0.7 m/s (mission
/// descents are MPC_Z_V_AUTO_DN 1.5 m/s, landings PX4's profile). The
/// simulator flies PX4's figures ([`super::PX4_AUTO_RATES`]), so it is
/// never later than this budget on a vertical leg.
pub const PX4_DEFAULT_RATES: VerticalRates = VerticalRates {
    climb_mps: 1.5,
    descent_mps: 0.7,
};

/// A vehicle's own flight parameters: those of its scenario UAV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightParams {
    /// Horizontal speed (PX4's MPC_XY_CRUISE) until a DO_CHANGE_SPEED.
    pub speed_mps: f64,
    /// Climb and descent rates; `None` (unit tests of the flight rules
    /// only: a scenario vehicle always has rates, [`Self::of_uav`]): every
    /// motion at `speed_mps` in 3-D.
    pub vertical: Option<VerticalRates>,
    /// RTL's return altitude above home (PX4's RTL_RETURN_ALT).
    pub rtl_return_alt_m: f64,
}

impl FlightParams {
    /// `speed_mps` in 3-D, no vertical rates, PX4's RTL altitude (for
    /// tests of the flight rules).
    pub fn at_speed(speed_mps: f64) -> Self {
        FlightParams {
            speed_mps,
            vertical: None,
            rtl_return_alt_m: RTL_RETURN_ALT_M,
        }
    }

    /// The parameters of a scenario UAV: its speed, RTL altitude and
    /// vertical rates, or PX4's mission rates ([`super::PX4_AUTO_RATES`])
    /// when it has none, since PX4 climbs and descends at its own rates
    /// whatever the plan assumed.
    pub fn of_uav(u: &Uav) -> Self {
        FlightParams {
            speed_mps: u.speed_mps,
            vertical: Some(u.vertical.unwrap_or(super::PX4_AUTO_RATES)),
            rtl_return_alt_m: u.rtl_return_alt_m,
        }
    }

    /// The speeds DO_CHANGE_SPEED -2 returns to.
    pub fn own_speeds(&self) -> Speeds {
        Speeds {
            horizontal_mps: self.speed_mps,
            vertical: self.vertical,
        }
    }
}

/// The ground under the vehicle: flat at the altitude it started on, with
/// station pads at their own altitude (a roof-top pad is landed on, not
/// flown through).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Terrain {
    pub flat_z: f64,
    /// Pad centres, and the horizontal radius within which the ground is at
    /// a pad's altitude.
    pub pads: Vec<Point>,
    pub pad_radius_m: f64,
}

impl Terrain {
    /// Ground altitude at horizontal position `p`.
    pub fn z_at(&self, p: &Point) -> f64 {
        self.pads
            .iter()
            .find(|c| (c.xy() - p.xy()).norm() <= self.pad_radius_m)
            .map_or(self.flat_z, |c| c.z)
    }
}

/// PX4's horizontal trajectory limits in auto modes (its defaults in
/// [`super::Px4Params`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cornering {
    /// MPC_ACC_HOR, m/s².
    pub acc_mps2: f64,
    /// MPC_JERK_AUTO, m/s³.
    pub jerk_mps3: f64,
    /// NAV_ACC_RAD, m.
    pub acc_rad_m: f64,
    /// MPC_XY_TRAJ_P: the share of MPC_ACC_HOR used in a turn.
    pub traj_p: f64,
}

/// Slowest horizontal speed on a braking curve (m/s), so that a stop is
/// reached in finite time (PX4 accepts a waypoint within its radius).
const MIN_CREEP_MPS: f64 = 0.5;
/// Longest integration step of the speed profile, s.
const PROFILE_STEP_S: f64 = 0.05;

/// PX4's `computeMaxSpeedFromDistance` (TrajMath.hpp): the highest speed
/// from which `distance` suffices to brake to `final_mps` with `accel`,
/// allowing for the jerk-limited build-up of the deceleration.
pub fn max_speed_from_distance(jerk: f64, accel: f64, distance: f64, final_mps: f64) -> f64 {
    let b = 4.0 * accel * accel / jerk;
    let c = -2.0 * accel * distance.max(0.0) - final_mps * final_mps;
    0.5 * (-b + (b * b - 4.0 * c).sqrt())
}

/// PX4's `computeMaxSpeedInWaypoint` (TrajMath.hpp): the highest speed on
/// the circle tangent to two legs meeting at `alpha` (radians between the
/// incoming leg reversed and the outgoing one: pi is straight on) at
/// `d` from the waypoint, with lateral acceleration `accel`.
pub fn max_speed_in_waypoint(alpha: f64, accel: f64, d: f64) -> f64 {
    (accel * d * (alpha / 2.0).tan()).sqrt()
}

impl Cornering {
    /// The horizontal speed PX4 allows at waypoint `wp` reached from
    /// `from`, when `next` follows (PX4's `computeStartXYSpeedFromWaypoints`
    /// for the last two points, capped at `cruise`): none (`None`: a stop
    /// is due) or one within NAV_ACC_RAD of `wp` stops there.
    pub fn waypoint_speed(&self, from: Point, wp: Point, next: Option<Point>, cruise: f64) -> f64 {
        let Some(next) = next else { return 0.0 };
        let out = next.xy() - wp.xy();
        let back = from.xy() - wp.xy();
        if out.norm() < self.acc_rad_m.max(1e-3) || back.norm() < 1e-3 {
            return 0.0;
        }
        let cos = (back.dot(&out) / (back.norm() * out.norm())).clamp(-1.0, 1.0);
        let alpha = cos.acos().clamp(0.0, std::f64::consts::PI - 1e-6);
        let turn = max_speed_in_waypoint(alpha, self.traj_p * self.acc_mps2, self.acc_rad_m);
        // And able to stop at `next` (PX4 looks that far ahead).
        let stop = max_speed_from_distance(self.jerk_mps3, self.acc_mps2, out.norm(), 0.0);
        turn.min(stop).min(cruise)
    }
}

/// One piece of motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Leg {
    /// A straight line to the point at the speeds in force, arriving at
    /// no more than `exit_mps` horizontally. `takeoff`: a climb off the
    /// ground, reported as landed state TAKEOFF until done.
    To {
        to: Point,
        takeoff: bool,
        exit_mps: f64,
    },
    /// Hover in place this many seconds.
    Hold(f64),
    /// Descend vertically to the ground and touch down.
    Land,
    /// Hover until the motion is replaced (NAV_LOITER_UNLIM, as PX4).
    Forever,
}

/// A leg to `p` that stops there.
pub(super) fn to(p: Point) -> Leg {
    Leg::To {
        to: p,
        takeoff: false,
        exit_mps: 0.0,
    }
}

pub use droneport_model::route::hold_s;

/// DO_CHANGE_SPEED (item or command) applied to `speeds`: the model's rule
/// ([`droneport_model::route::change_speed`]). Returns whether the speed
/// type was understood (a vertical rate without rates is, and is ignored).
pub fn change_speed(speeds: &mut Speeds, own: Speeds, kind: f64, value: f64) -> bool {
    droneport_model::route::change_speed(speeds, own, kind, value)
        != droneport_model::route::SpeedChange::UnknownType
}

impl Vehicle {
    /// Ground altitude under the vehicle.
    pub(super) fn ground_z(&self) -> f64 {
        self.terrain.z_at(&self.pos)
    }

    /// Moves straight toward `target` for at most `*budget` seconds; true
    /// on arrival. Vertical motion is at the rates in force; horizontal
    /// motion follows PX4's speed profile ([`Cornering`]), arriving at no
    /// more than `exit_mps`.
    fn advance(&mut self, target: Point, exit_mps: f64, budget: &mut f64, flown: &mut f64) -> bool {
        let c = self.px4_params.cornering();
        loop {
            let dh = (target.xy() - self.pos.xy()).norm();
            if dh < 1e-6 {
                self.hspeed = 0.0;
                return self.advance_at(target, self.speeds, budget, flown);
            }
            if *budget <= 0.0 {
                return false;
            }
            let h = budget.min(PROFILE_STEP_S);
            let cruise = self.speeds.horizontal_mps;
            let brake = max_speed_from_distance(c.jerk_mps3, c.acc_mps2, dh, exit_mps.min(cruise));
            let v = cruise
                .min(self.hspeed + c.acc_mps2 * h)
                .min(brake)
                .max(MIN_CREEP_MPS.min(cruise));
            let speeds = Speeds {
                horizontal_mps: v,
                ..self.speeds
            };
            let before = self.pos;
            let mut step = h;
            let arrived = self.advance_at(target, speeds, &mut step, flown);
            let used = h - step;
            *budget -= used;
            if used > 0.0 {
                self.hspeed = (self.pos.xy() - before.xy()).norm() / used;
            }
            if arrived {
                return true;
            }
        }
    }

    /// Moves straight toward `target` for at most `*budget` seconds at
    /// constant `speeds`; true on arrival (partial progress leaves exactly
    /// the rest of the leg's time).
    fn advance_at(
        &mut self,
        target: Point,
        speeds: Speeds,
        budget: &mut f64,
        flown: &mut f64,
    ) -> bool {
        let need = speeds.leg_time(&self.pos, &target, LegShape::Straight);
        // Zero (or no) distance: arrived at once.
        let need = if need.is_finite() && need > 0.0 {
            need
        } else {
            0.0
        };
        if need <= *budget {
            self.pos = target;
            *budget -= need;
            *flown += need;
            true
        } else {
            self.pos += (target - self.pos) * (*budget / need);
            *flown += *budget;
            *budget = 0.0;
            false
        }
    }

    /// Flies the queued legs for at most `*budget` seconds; true when the
    /// queue is empty (the motion is complete).
    pub(super) fn fly_legs(&mut self, budget: &mut f64, flown: &mut f64, now: SimTime) -> bool {
        while let Some(leg) = self.legs.front().copied() {
            let done = match leg {
                Leg::To {
                    to,
                    takeoff,
                    exit_mps,
                } => {
                    if self.on_ground() {
                        if to.z <= self.ground_z() + 1e-6 {
                            // Nothing to fly on the ground.
                            self.legs.pop_front();
                            continue;
                        }
                        self.landed = Landed::Takeoff;
                        self.touchdown_at = None;
                    }
                    // PX4 takes off at MPC_TKO_SPEED (mission climbs are
                    // at the rates in force: MPC_Z_V_AUTO_UP).
                    let own = self.speeds;
                    if takeoff && let Some(r) = &mut self.speeds.vertical {
                        r.climb_mps = self.px4_params.takeoff_mps();
                    }
                    let arrived = self.advance(to, exit_mps, budget, flown);
                    self.speeds = own;
                    if arrived && takeoff && self.landed == Landed::Takeoff {
                        self.landed = Landed::InAir;
                    }
                    arrived
                }
                Leg::Hold(left) => {
                    self.hspeed = 0.0;
                    let used = left.min(*budget);
                    *budget -= used;
                    *flown += used;
                    if left - used <= 1e-12 {
                        true
                    } else {
                        self.legs[0] = Leg::Hold(left - used);
                        false
                    }
                }
                Leg::Land => self.on_ground() || self.descend(budget, flown, now),
                Leg::Forever => {
                    self.hspeed = 0.0;
                    *flown += *budget;
                    *budget = 0.0;
                    false
                }
            };
            if !done {
                return false;
            }
            self.legs.pop_front();
        }
        true
    }

    /// Whether the leg being flown is a take-off climb.
    pub(super) fn climbing_takeoff(&self) -> bool {
        matches!(self.legs.front(), Some(Leg::To { takeoff: true, .. }))
    }

    /// Descends vertically to the ground; true on touchdown. With vertical
    /// rates on PX4's landing profile ([`super::LandingProfile`] from its
    /// parameters), without them (flight-rule tests) at its speed.
    fn descend(&mut self, budget: &mut f64, flown: &mut f64, now: SimTime) -> bool {
        self.landed = Landed::Landing;
        let ground = Point::new(self.pos.x, self.pos.y, self.ground_z());
        self.hspeed = 0.0;
        let touched = if self.speeds.vertical.is_some() {
            let (h, used) = self
                .px4_params
                .landing()
                .descend(self.pos.z - ground.z, *budget);
            self.pos = Point::new(ground.x, ground.y, ground.z + h);
            *budget -= used;
            *flown += used;
            h <= 0.0
        } else {
            self.advance_at(ground, self.speeds, budget, flown)
        };
        if touched {
            // Touchdown happens `budget` seconds before the end of the step.
            self.landed = Landed::OnGround;
            self.touchdown_at = Some(now - *budget);
            self.vel = Point::zeros();
            tracing::info!(sysid = self.sysid, "landed");
            true
        } else {
            false
        }
    }

    /// RETURN_TO_LAUNCH from here (the model's `route` rule): straight up
    /// to max(altitude, home + rtl_return_alt_m), level over home, land.
    pub(super) fn rtl_legs(&self) -> VecDeque<Leg> {
        if self.on_ground() {
            return VecDeque::new();
        }
        let z_ret = self.pos.z.max(self.home.z + self.params.rtl_return_alt_m);
        VecDeque::from([
            to(Point::new(self.pos.x, self.pos.y, z_ret)),
            to(Point::new(self.home.x, self.home.y, z_ret)),
            Leg::Land,
        ])
    }

    /// Flies for `dt` seconds in the current mode; returns the airborne time.
    pub(super) fn fly(&mut self, dt: f64, now: SimTime, out: &mut Vec<MavMessage>) -> f64 {
        let mut budget = dt;
        let mut flown = 0.0;
        match self.mode {
            Mode::Hold | Mode::Land | Mode::Rtl => {
                self.fly_legs(&mut budget, &mut flown, now);
            }
            Mode::Mission => self.fly_mission(&mut budget, &mut flown, now, out),
        }
        // Hovering (a hold, a finished reposition or mission) uses the
        // battery too.
        if !self.on_ground() {
            flown += budget;
        }
        flown
    }

    /// The local point a positional item flies to: its lat/lon (the
    /// vehicle's own when not valid) and altitude (AMSL frames: above the
    /// origin; relative and terrain frames: above home, as PX4).
    pub(super) fn item_target(&self, it: &MissionItem) -> Point {
        let g = self.geodetic();
        let (lat, lon) = if droneport_model::geo::valid_position(it.lat(), it.lon(), 0.0) {
            (it.lat(), it.lon())
        } else {
            (g[0], g[1])
        };
        let z = if !it.alt().is_finite() {
            self.pos.z
        } else if shared_types::MavFrame::AMSL.contains(&it.frame) {
            it.alt() - self.origin_alt
        } else {
            self.home.z + it.alt()
        };
        let mut p = self.frame.to_local(lat, lon, 0.0);
        p.z = z;
        p
    }

    /// The motion of a mission item, begun now. DO_CHANGE_SPEED takes
    /// effect here (it is current for no time); other non-positional items
    /// have no motion.
    fn item_legs(&mut self, it: &MissionItem) -> VecDeque<Leg> {
        let global = is_global_frame(it.frame);
        let vertical = self.speeds.vertical.is_some();
        let from_ground = self.on_ground();
        let mut legs = VecDeque::new();
        match it.command {
            DO_CHANGE_SPEED => {
                let own = self.params.own_speeds();
                change_speed(&mut self.speeds, own, it.params[0], it.params[1]);
            }
            Cmd::NAV_RETURN_TO_LAUNCH => legs = self.rtl_legs(),
            Cmd::NAV_LAND | Cmd::NAV_VTOL_LAND if global => {
                let t = self.item_target(it);
                if vertical {
                    legs.push_back(to(Point::new(t.x, t.y, self.pos.z)));
                } else {
                    legs.push_back(to(Point::new(t.x, t.y, t.z.max(self.terrain.z_at(&t)))));
                }
                legs.push_back(Leg::Land);
            }
            Cmd::NAV_LAND | Cmd::NAV_VTOL_LAND => legs.push_back(Leg::Land),
            c if Cmd::ROUTE.contains(&c) && global => {
                let takeoff = matches!(c, Cmd::NAV_TAKEOFF | Cmd::NAV_VTOL_TAKEOFF);
                let mut t = self.item_target(it);
                if takeoff {
                    // A take-off never descends.
                    t.z = t.z.max(self.pos.z);
                }
                if from_ground && vertical && t.z > self.pos.z {
                    // PX4 takes off vertically, then flies to the item.
                    legs.push_back(Leg::To {
                        to: Point::new(self.pos.x, self.pos.y, t.z),
                        takeoff: true,
                        exit_mps: 0.0,
                    });
                    legs.push_back(to(t));
                } else {
                    legs.push_back(Leg::To {
                        to: t,
                        takeoff: takeoff && from_ground,
                        exit_mps: 0.0,
                    });
                }
                let hold = hold_s(it, self.speeds.horizontal_mps);
                if c == Cmd::NAV_LOITER_UNLIM {
                    legs.push_back(Leg::Forever);
                } else if hold > 0.0 {
                    legs.push_back(Leg::Hold(hold));
                } else if let Some(Leg::To { exit_mps, to, .. }) = legs.back_mut() {
                    // Flown through toward the next waypoint, as PX4 does.
                    let from = self.pos;
                    *exit_mps = self.px4_params.cornering().waypoint_speed(
                        from,
                        *to,
                        self.next_waypoint(),
                        self.speeds.horizontal_mps,
                    );
                }
            }
            // DO_* and the like: done the moment they are current.
            _ => {}
        }
        legs
    }

    /// The target of the next item flown through after the current one:
    /// the next positional waypoint, skipping DO_* items; `None` when the
    /// mission ends, lands or returns (PX4 stops before those).
    fn next_waypoint(&self) -> Option<Point> {
        let rest = self.mission.get(self.current as usize + 1..)?;
        let it = rest.iter().find(|it| {
            Cmd::ROUTE.contains(&it.command)
                || is_landing(it.command)
                || it.command == Cmd::NAV_RETURN_TO_LAUNCH
        })?;
        let through = Cmd::ROUTE.contains(&it.command)
            && is_global_frame(it.frame)
            && !matches!(it.command, Cmd::NAV_TAKEOFF | Cmd::NAV_VTOL_TAKEOFF);
        through.then(|| self.item_target(it))
    }

    fn fly_mission(
        &mut self,
        budget: &mut f64,
        flown: &mut f64,
        now: SimTime,
        out: &mut Vec<MavMessage>,
    ) {
        // Several items may complete in one step (DO_* items take no time).
        for _ in 0..2 * self.mission.len() + 2 {
            if self.mission_done || self.current as usize >= self.mission.len() {
                break;
            }
            let it = self.mission[self.current as usize];
            if !self.item_started {
                self.legs = self.item_legs(&it);
                self.item_started = true;
            }
            if !self.fly_legs(budget, flown, now) {
                break;
            }
            out.push(MavMessage::MISSION_ITEM_REACHED(
                MISSION_ITEM_REACHED_DATA { seq: self.current },
            ));
            // Only a landing ends a mission on the ground: a DO_* item taken
            // before take-off does not.
            let landing = matches!(
                it.command,
                Cmd::NAV_LAND | Cmd::NAV_VTOL_LAND | Cmd::NAV_RETURN_TO_LAUNCH
            );
            let ends_on_ground = self.on_ground() && landing;
            if self.current as usize + 1 >= self.mission.len() || ends_on_ground {
                self.mission_done = true;
                if !ends_on_ground {
                    // PX4 holds at the last waypoint when the mission ends in the air.
                    self.set_mode(Mode::Hold);
                }
                break;
            }
            self.set_current(self.current + 1);
        }
    }
}

/// NAV_LAND and NAV_VTOL_LAND.
fn is_landing(command: u16) -> bool {
    matches!(command, Cmd::NAV_LAND | Cmd::NAV_VTOL_LAND)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rates() -> Speeds {
        Speeds {
            horizontal_mps: 5.0,
            vertical: Some(VerticalRates {
                climb_mps: 1.5,
                descent_mps: 1.0,
            }),
        }
    }

    #[test]
    fn change_speed_kinds() {
        let own = rates();
        let mut s = own;
        assert!(change_speed(&mut s, own, 1.0, 8.0));
        assert_eq!(s.horizontal_mps, 8.0);
        change_speed(&mut s, own, f64::NAN, 7.0);
        assert_eq!(s.horizontal_mps, 7.0);
        change_speed(&mut s, own, 2.0, 3.0);
        change_speed(&mut s, own, 3.0, 2.5);
        assert_eq!(
            s.vertical,
            Some(VerticalRates {
                climb_mps: 3.0,
                descent_mps: 2.5
            })
        );
        for nothing in [-1.0, 0.0, f64::NAN, -5.0] {
            let before = s;
            change_speed(&mut s, own, 0.0, nothing);
            assert_eq!(s, before);
        }
        change_speed(&mut s, own, 0.0, -2.0);
        assert_eq!(s, own);
        let flat = Speeds {
            vertical: None,
            ..own
        };
        let mut f = flat;
        change_speed(&mut f, flat, 2.0, 9.0);
        assert_eq!(f, flat, "vertical rates ignored without them");
        assert!(!change_speed(&mut f, flat, 7.0, 9.0));
    }

    #[test]
    fn holds() {
        let item = |command, p1, p3| MissionItem {
            seq: 0,
            current: false,
            frame: 3,
            command,
            params: [p1, 0.0, p3, 0.0, 49.0, 13.0, 10.0],
            autocontinue: true,
        };
        assert_eq!(hold_s(&item(Cmd::NAV_WAYPOINT, 7.0, 0.0), 5.0), 7.0);
        assert_eq!(hold_s(&item(Cmd::NAV_LOITER_TIME, 3.0, 0.0), 5.0), 3.0);
        assert_eq!(hold_s(&item(Cmd::NAV_WAYPOINT, f64::NAN, 0.0), 5.0), 0.0);
        let turns = hold_s(&item(Cmd::NAV_LOITER_TURNS, 2.0, -10.0), 5.0);
        assert!((turns - 2.0 * 2.0 * std::f64::consts::PI * 10.0 / 5.0).abs() < 1e-12);
        assert_eq!(hold_s(&item(Cmd::NAV_LOITER_TURNS, 2.0, 0.0), 5.0), 0.0);
    }

    #[test]
    fn terrain_has_pads() {
        let t = Terrain {
            flat_z: 1.0,
            pads: vec![Point::new(10.0, 0.0, 4.0)],
            pad_radius_m: 3.0,
        };
        assert_eq!(t.z_at(&Point::new(11.0, 1.0, 30.0)), 4.0);
        assert_eq!(t.z_at(&Point::new(20.0, 0.0, 30.0)), 1.0);
    }
}

//! The planning model of FORMAT.md, in one place: every consumer (the
//! offline CLI and the search, the live planner, the bridge's guards and
//! plan checks, the simulator, the tests) builds a [`Scenario`] and asks it
//! the same questions, so their numbers agree.
//!
//! - [`scenario`]: scenario files in, a validated [`Scenario`] out.
//! - [`mission`]: QGC WPL 110 and QGroundControl `.plan` mission files.
//! - [`route`]: a mission's items to the route PX4 flies.
//! - [`geo`]: WGS84 to the local east-north-up frame.
//! - [`simulate`] / [`validate`]: a plan flown by the rules, and checked.
//! - [`deployment`]: the deployment file the bridge and the live planner share.
//! - [`live`]: the scenario of now, from live IPC samples (a typed builder),
//!   with the pads and batteries already taken ([`Station::free_at_s`],
//!   [`live::booked_batteries`]).
//! - [`survey`]: lawn-mower survey missions, and the built-in fleet.

pub mod deployment;
pub mod geo;
pub mod live;
pub mod mission;
pub mod route;
pub mod scenario;
mod simulate;
pub mod survey;

pub use simulate::{Arrival, SwapTiming, Trace, Violation, simulate, validate};

use nalgebra::Vector3;
use shared_types::{MavCmd, MissionItem};

/// Slack on SoC and leg-time limits, and on window overlaps (FORMAT.md).
pub const SOC_EPS: f64 = 1e-9;
/// Windows that touch within this many seconds do not overlap.
pub const TIME_EPS: f64 = 1e-9;

/// A point in the local east-north-up frame, metres.
pub type Point = Vector3<f64>;

/// A planning problem, converted to the local frame and validated.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    /// The geodetic origin `[lat_deg, lon_deg, alt_m]` of the local frame, if
    /// the scenario was geodetic.
    pub origin: Option<[f64; 3]>,
    /// No UAV may ever arrive anywhere below this SoC.
    pub min_soc: f64,
    /// Added before and after every swap's time on a station.
    pub safety_margin_s: f64,
    /// Longest allowed one-way flight to a station, if limited.
    pub max_leg_to_station_s: Option<f64>,
    pub uavs: Vec<Uav>,
    pub stations: Vec<Station>,
}

/// One vehicle with the part of its mission still to fly.
#[derive(Debug, Clone)]
pub struct Uav {
    /// MAVLink system id.
    pub id: u8,
    /// Horizontal speed (PX4's MPC_XY_CRUISE), until a DO_CHANGE_SPEED.
    pub speed_mps: f64,
    /// Climb and descent rates; `None`: legs take their 3-D distance / speed.
    pub vertical: Option<VerticalRates>,
    /// Flight time on one full battery.
    pub max_flight_time_s: f64,
    /// State of charge now, 0..=1.
    pub soc: f64,
    pub route: Route,
    /// Where RETURN_TO_LAUNCH flies (the route already holds its points).
    pub home: Point,
    /// RTL return altitude above home (PX4's RTL_RETURN_ALT), kept so a
    /// deployment generated from the scenario flies the same rule.
    pub rtl_return_alt_m: f64,
    /// The whole mission as loaded (route points and DO_* items alike), kept
    /// because executing a plan must resume with the mission's own items.
    pub mission: Option<Vec<MissionItem>>,
    /// Standing on the ground now (the live model's vehicle not yet in the
    /// air): it leaves for a station only from a route point it has flown
    /// to (k >= 1), never from where it stands (the bridge diverts only an
    /// airborne UAV, and a leg from the ground is no station leg); its
    /// first leg is a take-off, flown up first and then level, as PX4
    /// flies it from a pad. Scenario files leave it false, as FORMAT.md.
    pub grounded: bool,
}

/// Vertical rates of a multicopter: PX4 climbs and descends at its own
/// rates, whatever the horizontal speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalRates {
    pub climb_mps: f64,
    pub descent_mps: f64,
}

/// The speeds in force on one leg: DO_CHANGE_SPEED changes them mid-mission.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speeds {
    pub horizontal_mps: f64,
    pub vertical: Option<VerticalRates>,
}

/// Which way a leg is flown (FORMAT.md, "The model").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegShape {
    /// A mission leg: one straight line, each axis at most its own speed.
    Straight,
    /// To a station: level first, then down onto the pad (PX4 lands vertically).
    LevelThenVertical,
    /// From a station: up first (PX4 takes off vertically), then level.
    VerticalThenLevel,
}

impl Speeds {
    /// Flight time from `a` to `b` flown as `shape`.
    ///
    /// ```
    /// use droneport_model::{LegShape, Point, Speeds, VerticalRates};
    /// let v = Speeds { horizontal_mps: 5.0, vertical: Some(VerticalRates { climb_mps: 1.5, descent_mps: 1.0 }) };
    /// let (pad, over) = (Point::new(0.0, 0.0, 0.0), Point::new(100.0, 0.0, 50.0));
    /// assert_eq!(v.leg_time(&over, &pad, LegShape::LevelThenVertical), 20.0 + 50.0);
    /// assert_eq!(v.leg_time(&pad, &over, LegShape::Straight), 50.0 / 1.5);
    /// let flat = Speeds { vertical: None, ..v };
    /// assert_eq!(flat.leg_time(&pad, &Point::new(30.0, 40.0, 0.0), LegShape::Straight), 10.0);
    /// ```
    /// Flight time from standing at `ground` to landing on `pad`: up to
    /// `cruise_z`, level, down (a take-off to a station, or a hop).
    ///
    /// ```
    /// use droneport_model::{Point, Speeds, VerticalRates};
    /// let v = Speeds { horizontal_mps: 5.0, vertical: Some(VerticalRates { climb_mps: 1.5, descent_mps: 1.0 }) };
    /// let (ground, pad) = (Point::new(25.0, 0.0, 0.0), Point::zeros());
    /// assert_eq!(v.from_ground(&ground, 15.0, &pad), 10.0 + 5.0 + 15.0);
    /// ```
    pub fn from_ground(&self, ground: &Point, cruise_z: f64, pad: &Point) -> f64 {
        let up = Point::new(ground.x, ground.y, cruise_z.max(ground.z));
        self.leg_time(ground, &up, LegShape::VerticalThenLevel)
            + self.leg_time(&up, pad, LegShape::LevelThenVertical)
    }

    pub fn leg_time(&self, a: &Point, b: &Point, shape: LegShape) -> f64 {
        let Some(r) = self.vertical else {
            return (b - a).norm() / self.horizontal_mps;
        };
        let horizontal = (b.xy() - a.xy()).norm() / self.horizontal_mps;
        let dz = b.z - a.z;
        let vertical = if dz > 0.0 {
            dz / r.climb_mps
        } else {
            -dz / r.descent_mps
        };
        match shape {
            LegShape::Straight => horizontal.max(vertical),
            LegShape::LevelThenVertical | LegShape::VerticalThenLevel => horizontal + vertical,
        }
    }
}

/// P0 (where the UAV is now) followed by the route points still to reach,
/// with the speeds and holds PX4 flies them with.
#[derive(Debug, Clone, Default)]
pub struct Route {
    pub points: Vec<Point>,
    /// Mission seq of each point; `None` for P0 and inline waypoints.
    pub seqs: Vec<Option<u16>>,
    /// `speeds[k]`: in force on the leg P(k-1) -> Pk (`speeds[0]`: the UAV's own).
    pub speeds: Vec<Speeds>,
    /// `holds[k]`: seconds spent at Pk before it is left (0 at P0).
    pub holds: Vec<f64>,
    /// What of the mission the route does not budget (see [`route::mission_route`]).
    pub notes: Vec<route::RouteNote>,
}

impl Route {
    /// Points flown one after another at constant speeds, with no holds
    /// (inline waypoints, generated and test routes).
    pub fn straight(points: Vec<Point>, speeds: Speeds) -> Route {
        let n = points.len();
        Route {
            points,
            seqs: vec![None; n],
            speeds: vec![speeds; n],
            holds: vec![0.0; n],
            notes: Vec::new(),
        }
    }

    /// Index of the last route point Pn (0 when nothing is left to fly).
    pub fn last(&self) -> usize {
        self.points.len().saturating_sub(1)
    }

    /// Speeds in force on leaving Pk: those of the leg Pk -> Pk+1, which a
    /// swap from Pk flies to the station and back.
    pub fn departure_speeds(&self, k: usize) -> Speeds {
        self.speeds[(k + 1).min(self.last())]
    }
}

/// A battery-swap station.
#[derive(Debug, Clone)]
pub struct Station {
    /// MAVLink system id (201 and up on real stations).
    pub id: u8,
    pub position: Point,
    /// Charged batteries: the most swaps this station can do.
    pub batteries: u32,
    /// Time on the station for one swap.
    pub swap_time_s: f64,
    /// Seconds from now until the pad is free: no swap's blocking window
    /// may start before it. A live fact only (a UAV on its way in, on the
    /// pad or parked there, see [`live`]): 0.0 (free now) for every
    /// scenario file; `f64::INFINITY`: not usable for now.
    pub free_at_s: f64,
    /// The UAV (id) whose hold sets `free_at_s`. It is planned from this
    /// pad, so its own hold does not block its own swaps here.
    pub held_by: Option<u8>,
}

impl Station {
    /// A station whose pad is free now (scenario files, tests).
    pub fn free(id: u8, position: Point, batteries: u32, swap_time_s: f64) -> Station {
        Station {
            id,
            position,
            batteries,
            swap_time_s,
            free_at_s: 0.0,
            held_by: None,
        }
    }

    /// When a swap arriving at `arrive_s` has the pad to itself, margins
    /// aside: from the landing to the end of the exchange. Two UAVs whose
    /// occupancies overlap ([`windows_overlap`]) would be on the pad at once.
    ///
    /// ```
    /// use droneport_model::{Point, Station, windows_overlap};
    /// let st = Station::free(201, Point::zeros(), 2, 60.0);
    /// assert_eq!(st.occupancy(100.0), [100.0, 160.0]);
    /// assert!(windows_overlap(st.occupancy(100.0), st.occupancy(150.0)));
    /// assert!(!windows_overlap(st.occupancy(100.0), st.occupancy(160.0)));
    /// ```
    pub fn occupancy(&self, arrive_s: f64) -> [f64; 2] {
        [arrive_s, arrive_s + self.swap_time_s]
    }

    /// When the pad is free for UAV `uav`: `free_at_s`, or 0 for its holder.
    pub fn free_at_for(&self, uav: u8) -> f64 {
        if self.held_by == Some(uav) {
            0.0
        } else {
            self.free_at_s
        }
    }

    /// Whether a swap of UAV `uav` with blocking `window` starts at or
    /// after the pad is free (within [`TIME_EPS`]); never for a NaN time.
    ///
    /// ```
    /// use droneport_model::{Point, Station};
    /// let mut st = Station::free(201, Point::zeros(), 1, 60.0);
    /// st.free_at_s = 100.0;
    /// st.held_by = Some(3);
    /// assert!(!st.pad_free_for(1, [99.0, 170.0]));
    /// assert!(st.pad_free_for(1, [100.0, 170.0]));
    /// assert!(st.pad_free_for(3, [0.0, 70.0]), "its own hold");
    /// ```
    pub fn pad_free_for(&self, uav: u8, window: [f64; 2]) -> bool {
        window[0] >= self.free_at_for(uav) - TIME_EPS
    }

    /// Whether the pad is usable at all for UAV `uav` (not held for good).
    pub fn usable_for(&self, uav: u8) -> bool {
        self.free_at_for(uav) < f64::INFINITY
    }
}

impl Uav {
    /// A UAV flying `points` (P0 first) at one speed, no vertical rates,
    /// holds or mission: generated and test scenarios.
    ///
    /// ```
    /// use droneport_model::{Point, Uav};
    /// let u = Uav::on_points(1, 5.0, 600.0, 1.0, vec![Point::zeros(), Point::new(50.0, 0.0, 0.0)]);
    /// assert_eq!(u.leg_time(1), 10.0);
    /// ```
    pub fn on_points(
        id: u8,
        speed_mps: f64,
        max_flight_time_s: f64,
        soc: f64,
        points: Vec<Point>,
    ) -> Uav {
        let home = points.first().copied().unwrap_or_else(Point::zeros);
        Uav {
            id,
            speed_mps,
            vertical: None,
            max_flight_time_s,
            soc,
            route: Route::straight(
                points,
                Speeds {
                    horizontal_mps: speed_mps,
                    vertical: None,
                },
            ),
            home,
            rtl_return_alt_m: route::RTL_RETURN_ALT_M,
            mission: None,
            grounded: false,
        }
    }

    /// The UAV's own speeds, before any DO_CHANGE_SPEED.
    pub fn own_speeds(&self) -> Speeds {
        Speeds {
            horizontal_mps: self.speed_mps,
            vertical: self.vertical,
        }
    }

    /// SoC used by that many seconds in the air (flying or holding).
    pub fn soc_use(&self, seconds: f64) -> f64 {
        seconds / self.max_flight_time_s
    }

    /// Time from leaving P(k-1) to leaving Pk: the leg and the hold at Pk;
    /// 0 for k = 0. A [`Self::grounded`] UAV's first leg climbs first
    /// (PX4 takes off vertically from a pad, then flies to the resume
    /// waypoint: budgeted as one straight leg, a resume from a pad 30 m
    /// below and 170 m away came 20 s short).
    pub fn leg_time(&self, k: usize) -> f64 {
        if k == 0 {
            return 0.0;
        }
        let r = &self.route;
        let shape = if k == 1 && self.grounded {
            LegShape::VerticalThenLevel
        } else {
            LegShape::Straight
        };
        r.speeds[k].leg_time(&r.points[k - 1], &r.points[k], shape) + r.holds[k]
    }

    /// One-way flight time from Pk (after its hold) to a station.
    pub fn time_to_station(&self, k: usize, station: &Station) -> f64 {
        let r = &self.route;
        r.departure_speeds(k)
            .leg_time(&r.points[k], &station.position, LegShape::LevelThenVertical)
    }

    /// Time in the air from leaving Pk to landing on a station whose pad
    /// another UAV holds for `wait_s` more from then: straight there when
    /// the pad is free by the time it arrives, else held
    /// [`live::HOLD_STANDOFF_M`] from it (the bridge's WaitPad, at
    /// [`live::hold_z`]) until it is, and then the approach from there,
    /// level and down onto the pad: a wait counted as "the longer of the
    /// flight and the wait" missed the approach, and UAVs waiting on it ran
    /// short.
    ///
    /// ```
    /// use droneport_model::{Point, Station, Uav, VerticalRates};
    /// let mut u = Uav::on_points(1, 5.0, 600.0, 0.4, vec![Point::new(0.0, 0.0, 30.0), Point::new(0.0, 100.0, 30.0)]);
    /// u.route.speeds.iter_mut().for_each(|s| s.vertical = Some(VerticalRates { climb_mps: 1.5, descent_mps: 1.0 }));
    /// let st = Station::free(201, Point::new(100.0, 0.0, 0.0), 1, 60.0);
    /// // 100 m level (20 s), 30 m down (30 s); from the hold at 10 m:
    /// // 25 m (5 s), down 10 m (10 s).
    /// assert_eq!(u.time_to_held_station(0, &st, 0.0), 50.0);
    /// assert_eq!(u.time_to_held_station(0, &st, 10.0), 50.0);
    /// assert_eq!(u.time_to_held_station(0, &st, 100.0), 100.0 + 15.0);
    /// ```
    pub fn time_to_held_station(&self, k: usize, station: &Station, wait_s: f64) -> f64 {
        let direct = self.time_to_station(k, station);
        if wait_s <= 0.0 {
            return direct;
        }
        let r = &self.route;
        let pk = r.points[k];
        let pad = station.position;
        let standoff = live::HOLD_STANDOFF_M.min((pk.xy() - pad.xy()).norm());
        let hold = Point::new(pad.x + standoff, pad.y, live::hold_z(pad, pk.z));
        let approach = r
            .departure_speeds(k)
            .leg_time(&hold, &pad, LegShape::LevelThenVertical);
        direct.max(wait_s + approach)
    }

    /// One-way flight time from standing at P0 to a station: straight up
    /// to `cruise_z` (PX4's take-off to the resume waypoint's altitude,
    /// where the bridge then turns it to the station), level, down onto
    /// the pad. How a UAV sent home with its mission unfinished goes back
    /// out for a swap.
    ///
    /// ```
    /// use droneport_model::{Point, Station, Uav, VerticalRates};
    /// let mut u = Uav::on_points(1, 5.0, 600.0, 0.4, vec![Point::zeros(), Point::new(0.0, 0.0, 30.0)]);
    /// u.vertical = Some(VerticalRates { climb_mps: 1.5, descent_mps: 1.0 });
    /// u.route.speeds.iter_mut().for_each(|s| s.vertical = u.vertical);
    /// let st = Station::free(201, Point::new(100.0, 0.0, 0.0), 1, 60.0);
    /// assert_eq!(u.time_to_station_from_ground(30.0, &st), 20.0 + 20.0 + 30.0);
    /// ```
    pub fn time_to_station_from_ground(&self, cruise_z: f64, station: &Station) -> f64 {
        let r = &self.route;
        r.departure_speeds(0)
            .from_ground(&r.points[0], cruise_z, &station.position)
    }

    /// Flight time back from a station to Pk after the swap.
    pub fn time_from_station(&self, k: usize, station: &Station) -> f64 {
        let r = &self.route;
        r.departure_speeds(k)
            .leg_time(&station.position, &r.points[k], LegShape::VerticalThenLevel)
    }

    /// "P12 (seq 15)", or "P12" for a point with no mission item.
    pub fn point_label(&self, k: usize) -> String {
        match self.route.seqs.get(k).copied().flatten() {
            Some(seq) => format!("P{k} (seq {seq})"),
            None => format!("P{k}"),
        }
    }

    /// Route points where the UAV lands: NAV_LAND / NAV_VTOL_LAND items and
    /// the landing at home that ends a RETURN_TO_LAUNCH (its last point).
    ///
    /// ```
    /// use droneport_model::{Point, Uav};
    /// use shared_types::MissionItem;
    /// let mut u = Uav::on_points(1, 5.0, 600.0, 1.0, vec![Point::zeros(); 4]);
    /// let rtl = MissionItem { seq: 7, current: false, frame: 2, command: 20,
    ///     params: [0.0; 7], autocontinue: true };
    /// u.mission = Some(vec![rtl]);
    /// u.route.seqs = vec![None, Some(7), Some(7), Some(7)];
    /// assert_eq!(u.landings(), vec![3]);
    /// ```
    pub fn landings(&self) -> Vec<usize> {
        let Some(items) = &self.mission else {
            return Vec::new();
        };
        let seqs = &self.route.seqs;
        let command = |seq: u16| items.iter().find(|it| it.seq == seq).map(|it| it.command);
        (1..seqs.len())
            .filter(|&k| {
                let Some(seq) = seqs[k] else { return false };
                match command(seq) {
                    Some(MavCmd::NAV_LAND | MavCmd::NAV_VTOL_LAND) => true,
                    Some(MavCmd::NAV_RETURN_TO_LAUNCH) => seqs.get(k + 1) != Some(&Some(seq)),
                    _ => false,
                }
            })
            .collect()
    }

    /// Whether Pk is flown by an item that ends the mission on its own
    /// (the points of a RETURN_TO_LAUNCH, a NAV_LAND or NAV_VTOL_LAND): PX4
    /// flies these in its own RTL or landing, which the bridge does not
    /// divert, so a decision to leave the mission must come before.
    ///
    /// ```
    /// use droneport_model::{Point, Uav};
    /// use shared_types::MissionItem;
    /// let mut u = Uav::on_points(1, 5.0, 600.0, 1.0, vec![Point::zeros(); 4]);
    /// let rtl = MissionItem { seq: 7, current: false, frame: 2, command: 20,
    ///     params: [0.0; 7], autocontinue: true };
    /// u.mission = Some(vec![rtl]);
    /// u.route.seqs = vec![None, Some(6), Some(7), Some(7)];
    /// assert!(!u.ends_mission_at(1) && u.ends_mission_at(2) && u.ends_mission_at(3));
    /// ```
    pub fn ends_mission_at(&self, k: usize) -> bool {
        let (Some(items), Some(Some(seq))) = (&self.mission, self.route.seqs.get(k)) else {
            return false;
        };
        items
            .iter()
            .find(|it| it.seq == *seq)
            .is_some_and(route::ends_mission)
    }

    /// Arrival time at Pn without swaps.
    pub fn original_time(&self) -> f64 {
        (1..=self.route.last()).map(|k| self.leg_time(k)).sum()
    }
}

impl Scenario {
    /// Blocking window of a swap that arrives at `station` at `arrive_s`:
    /// its [`Station::occupancy`] widened by the safety margin each side.
    pub fn window(&self, station: &Station, arrive_s: f64) -> [f64; 2] {
        let [from, to] = station.occupancy(arrive_s);
        [from - self.safety_margin_s, to + self.safety_margin_s]
    }

    /// Index of the station with this id.
    pub fn station_index(&self, id: u8) -> Option<usize> {
        self.stations.iter().position(|s| s.id == id)
    }

    /// Index of the UAV with this id.
    pub fn uav_index(&self, id: u8) -> Option<usize> {
        self.uavs.iter().position(|u| u.id == id)
    }
}

/// Two closed windows overlap unless they at most touch (within [`TIME_EPS`]).
///
/// ```
/// use droneport_model::windows_overlap;
/// assert!(!windows_overlap([0.0, 180.0], [180.0, 360.0])); // touching is fine
/// assert!(windows_overlap([0.0, 180.0], [179.0, 360.0]));
/// ```
pub fn windows_overlap(a: [f64; 2], b: [f64; 2]) -> bool {
    a[0] < b[1] - TIME_EPS && b[0] < a[1] - TIME_EPS
}

//! A mission's items to the route PX4 flies (FORMAT.md, "Route of a UAV"):
//! which items are route points, how long each is held, the speeds each
//! leg is flown at, and the climb, return and landing of RETURN_TO_LAUNCH.
//! The one implementation: scenario files, the live planner and the bridge
//! all build routes here.

use shared_types::{MavCmd, MavFrame, MissionItem};

use super::geo::valid_position;
use super::{Point, Route, Speeds};

/// PX4's RTL_RETURN_ALT default: RTL climbs to at least this far above home.
pub const RTL_RETURN_ALT_M: f64 = 60.0;

/// DO_CHANGE_SPEED (MAV_CMD 178).
const DO_CHANGE_SPEED: u16 = 178;

/// Items after which PX4 ends the mission on its own: RETURN_TO_LAUNCH,
/// NAV_LAND, NAV_VTOL_LAND (flown in its own RTL or landing).
pub fn ends_mission(it: &MissionItem) -> bool {
    matches!(
        it.command,
        MavCmd::NAV_LAND | MavCmd::NAV_VTOL_LAND | MavCmd::NAV_RETURN_TO_LAUNCH
    )
}

/// FORMAT.md's route rule, apart from `seq >= mission_current`.
pub fn is_route_point(it: &MissionItem) -> bool {
    MavCmd::ROUTE.contains(&it.command)
        && MavFrame::ROUTE.contains(&it.frame)
        && valid_position(it.lat(), it.lon(), it.alt())
}

/// QGroundControl writes the vehicle's home as the first row of a
/// `.waypoints` file: seq 0, current, NAV_WAYPOINT in frame 0 at a valid
/// position. It is no mission item.
///
/// ```
/// use droneport_model::route::is_home_row;
/// use shared_types::MissionItem;
/// let home = MissionItem { seq: 0, current: true, frame: 0, command: 16,
///     params: [0.0, 0.0, 0.0, 0.0, 49.72, 13.36, 350.0], autocontinue: true };
/// assert!(is_home_row(&[home]));
/// assert!(!is_home_row(&[MissionItem { frame: 3, ..home }]));
/// ```
pub fn is_home_row(items: &[MissionItem]) -> bool {
    items.first().is_some_and(|it| {
        it.seq == 0
            && it.current
            && it.command == MavCmd::NAV_WAYPOINT
            && it.frame == MavFrame::GLOBAL
            && valid_position(it.lat(), it.lon(), it.alt())
    })
}

/// `[lat, lon, alt above the origin]` of a positional item: AMSL frames
/// subtract the origin's altitude; relative and terrain frames are taken as
/// they are (there is no terrain model).
pub fn item_position(it: &MissionItem, origin_alt: f64) -> [f64; 3] {
    let alt = if MavFrame::AMSL.contains(&it.frame) {
        it.alt() - origin_alt
    } else {
        it.alt()
    };
    [it.lat(), it.lon(), alt]
}

/// What a UAV flies a mission with, besides the mission.
#[derive(Debug, Clone, Copy)]
pub struct RouteRules {
    /// The UAV's own speeds (DO_CHANGE_SPEED -2 returns to them).
    pub own: Speeds,
    /// Where RETURN_TO_LAUNCH lands.
    pub home: Point,
    /// RTL's return altitude above home.
    pub rtl_return_alt_m: f64,
}

/// Something of the mission the route does not budget: said to the
/// operator, because the plan is only as right as the route.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteNote {
    /// The item's seq (file numbering).
    pub seq: u16,
    pub what: String,
}

/// The route of a mission from `mission_current` on, starting at `p0`;
/// `place` puts a positional item into the local frame (see
/// [`item_position`]). The route's `notes` say what of the mission it
/// cannot budget.
///
/// ```
/// use droneport_model::route::{RouteRules, mission_route};
/// use droneport_model::{Point, Speeds};
/// use shared_types::MissionItem;
/// let item = |seq, command, params: [f64; 7]| MissionItem {
///     seq, current: false, frame: 3, command, params, autocontinue: true };
/// let items = [
///     item(0, 22, [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 50.0]),  // take-off to 50 m
///     item(1, 16, [10.0, 0.0, 0.0, 0.0, 1.0, 1.0, 50.0]), // hold 10 s
///     item(2, 20, [0.0; 7]),                             // RETURN_TO_LAUNCH
/// ];
/// let rules = RouteRules {
///     own: Speeds { horizontal_mps: 5.0, vertical: None },
///     home: Point::zeros(),
///     rtl_return_alt_m: 60.0,
/// };
/// // Local frame: x = lon, y = lat, for the example.
/// let route = mission_route(&items, 0, Point::zeros(), &rules, |it| {
///     Point::new(it.lon(), it.lat(), it.alt())
/// });
/// assert!(route.notes.is_empty());
/// // P0, take-off, waypoint, then RTL: up to 60 m, over home, land.
/// assert_eq!(route.points.len(), 6);
/// assert_eq!(route.holds[2], 10.0);
/// assert_eq!(route.points[3], Point::new(1.0, 1.0, 60.0));
/// assert_eq!(route.seqs[5], Some(2));
/// ```
pub fn mission_route(
    items: &[MissionItem],
    mission_current: u16,
    p0: Point,
    rules: &RouteRules,
    place: impl Fn(&MissionItem) -> Point,
) -> Route {
    let mut route = Route::straight(vec![p0], rules.own);
    let mut notes = Vec::new();
    let mut speeds = rules.own;
    let skip_home = is_home_row(items);
    let mut rest = items
        .iter()
        .enumerate()
        .filter(|&(i, it)| it.seq >= mission_current && !(skip_home && i == 0))
        .map(|(_, it)| it);
    for it in rest.by_ref() {
        match it.command {
            DO_CHANGE_SPEED => {
                let (kind, value) = (it.params[0], it.params[1]);
                if change_speed(&mut speeds, rules.own, kind, value) == SpeedChange::NeedsRates {
                    notes.push(RouteNote {
                        seq: it.seq,
                        what: "DO_CHANGE_SPEED of a vertical rate is ignored: the UAV has no \
                               climb_mps/descent_mps"
                            .into(),
                    });
                }
            }
            MavCmd::NAV_RETURN_TO_LAUNCH => {
                return_to_launch(&mut route, rules, speeds, it.seq);
                break;
            }
            _ if is_route_point(it) => {
                let hold = hold_s(it, speeds.horizontal_mps);
                push(&mut route, place(it), Some(it.seq), speeds, hold);
                if it.command == MavCmd::NAV_LOITER_UNLIM {
                    notes.push(RouteNote {
                        seq: it.seq,
                        what: "NAV_LOITER_UNLIM: PX4 loiters here until told otherwise; \
                               the route ends at it and the loiter is not budgeted"
                            .into(),
                    });
                    break;
                }
            }
            c if MavCmd::ROUTE.contains(&c) => notes.push(RouteNote {
                seq: it.seq,
                what: format!(
                    "MAV_CMD {c} in frame {} without a valid global position is not a route point",
                    it.frame
                ),
            }),
            c if c < 100 => notes.push(RouteNote {
                seq: it.seq,
                what: format!("navigation command MAV_CMD {c} is flown but not budgeted"),
            }),
            _ => {}
        }
    }
    let after: Vec<u16> = rest.map(|it| it.seq).collect();
    if let (Some(first), Some(last)) = (after.first(), after.last()) {
        notes.push(RouteNote {
            seq: *first,
            what: format!(
                "{} items (seq {first}..={last}) follow the end of the route; PX4 never flies them",
                after.len()
            ),
        });
    }
    route.notes = notes;
    route
}

fn push(route: &mut Route, p: Point, seq: Option<u16>, speeds: Speeds, hold: f64) {
    route.points.push(p);
    route.seqs.push(seq);
    route.speeds.push(speeds);
    route.holds.push(hold);
}

/// Time held at a route point: NAV_WAYPOINT and NAV_LOITER_TIME hold
/// param1 seconds; NAV_LOITER_TURNS flies param1 turns of radius |param3|
/// at the horizontal speed. The simulator holds by this rule too.
///
/// ```
/// use droneport_model::route::hold_s;
/// use shared_types::MissionItem;
/// let turns = MissionItem { seq: 3, current: false, frame: 3, command: 18,
///     params: [2.0, 0.0, -10.0, 0.0, 49.7, 13.3, 50.0], autocontinue: true };
/// assert!((hold_s(&turns, 5.0) - 2.0 * 2.0 * std::f64::consts::PI * 10.0 / 5.0).abs() < 1e-12);
/// ```
pub fn hold_s(it: &MissionItem, horizontal_mps: f64) -> f64 {
    let p1 = it.params[0];
    let positive = |v: f64| v.is_finite() && v > 0.0;
    match it.command {
        MavCmd::NAV_WAYPOINT | MavCmd::NAV_LOITER_TIME if positive(p1) => p1,
        MavCmd::NAV_LOITER_TURNS if positive(p1) && positive(it.params[2].abs()) => {
            p1 * 2.0 * std::f64::consts::PI * it.params[2].abs() / horizontal_mps
        }
        _ => 0.0,
    }
}

/// What a DO_CHANGE_SPEED did to the speeds in force.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedChange {
    /// Understood: applied, or a value that means "no change".
    Applied,
    /// A climb or descent rate for a UAV flying without vertical rates.
    NeedsRates,
    /// A speed type FORMAT.md does not know.
    UnknownType,
}

/// DO_CHANGE_SPEED (mission item or command): param1 `kind` (0 air, 1
/// ground, NaN: the horizontal speed; 2 climb, 3 descent), param2 `value`
/// when > 0; -2 back to `own`; -1, 0, NaN and other negatives change
/// nothing. The one rule for the planner's routes and the simulator's flight.
///
/// ```
/// use droneport_model::route::{SpeedChange, change_speed};
/// use droneport_model::Speeds;
/// let own = Speeds { horizontal_mps: 5.0, vertical: None };
/// let mut v = own;
/// assert_eq!(change_speed(&mut v, own, 1.0, 8.0), SpeedChange::Applied);
/// assert_eq!(v.horizontal_mps, 8.0);
/// assert_eq!(change_speed(&mut v, own, 2.0, 3.0), SpeedChange::NeedsRates);
/// change_speed(&mut v, own, 0.0, -2.0);
/// assert_eq!(v, own);
/// ```
pub fn change_speed(speeds: &mut Speeds, own: Speeds, kind: f64, value: f64) -> SpeedChange {
    if !value.is_finite() || value == -1.0 || value == 0.0 {
        return SpeedChange::Applied;
    }
    if value == -2.0 {
        *speeds = own;
        return SpeedChange::Applied;
    }
    if value < 0.0 {
        return SpeedChange::Applied;
    }
    if kind == 0.0 || kind == 1.0 || !kind.is_finite() {
        speeds.horizontal_mps = value;
        return SpeedChange::Applied;
    }
    if kind != 2.0 && kind != 3.0 {
        return SpeedChange::UnknownType;
    }
    match speeds.vertical.as_mut() {
        Some(r) if kind == 2.0 => r.climb_mps = value,
        Some(r) => r.descent_mps = value,
        None => return SpeedChange::NeedsRates,
    }
    SpeedChange::Applied
}

/// RETURN_TO_LAUNCH as PX4 flies it: straight up to the return altitude
/// (never down), over home at that altitude, then the landing at home.
fn return_to_launch(route: &mut Route, rules: &RouteRules, speeds: Speeds, seq: u16) {
    let before = *route.points.last().unwrap_or(&rules.home);
    let z_ret = before.z.max(rules.home.z + rules.rtl_return_alt_m);
    let h = rules.home;
    for q in [
        Point::new(before.x, before.y, z_ret),
        Point::new(h.x, h.y, z_ret),
        h,
    ] {
        if route
            .points
            .last()
            .is_none_or(|last| (q - last).norm() > 0.0)
        {
            push(route, q, Some(seq), speeds, 0.0);
        }
    }
}

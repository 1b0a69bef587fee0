//! Lawn-mower coverage missions over rectangles, one per UAV, the way
//! QGroundControl's Survey pattern flies them: take off, set the camera
//! trigger distance, fly parallel transects at a fixed spacing, stop
//! triggering, return to launch. Stations stand around the surveyed block
//! ([`StationLayout::Outline`]), or between the rectangles, one per two
//! UAVs ([`StationLayout::Between`]), the layout that scales to large
//! fleets: with every station on the outline an inner UAV of a 32-UAV block
//! reaches none.

use serde::{Deserialize, Serialize};
use shared_types::{MavCmd, MavFrame, MissionItem};

use crate::geo::EnuFrame;
use crate::scenario::{
    FrameKind, LoadError, MissionSource, PlannerSection, ScenarioFile, StationEntry, UavEntry,
    build,
};
use crate::{Point, Scenario};

/// Parameters of a survey fleet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurveyParams {
    pub name: String,
    /// `[lat_deg, lon_deg, alt_m]` of the block's centre.
    pub origin: [f64; 3],
    pub uavs: usize,
    pub stations: usize,
    /// Size of each UAV's rectangle, metres (east-west, north-south).
    pub width_m: f64,
    pub height_m: f64,
    /// Distance between rectangles.
    pub gap_m: f64,
    /// Transect spacing (and camera trigger distance).
    pub spacing_m: f64,
    pub altitude_m: f64,
    pub speed_mps: f64,
    /// Vertical rates of every UAV, m/s (FORMAT.md's `climb_mps` /
    /// `descent_mps`); PX4-like by default (take-off 1.5, descent 1.0, as
    /// `park-px4.toml`), since PX4 takes off and lands vertically and the
    /// plan must budget it. `None` (both): the model's 3-D rule.
    pub climb_mps: Option<f64>,
    pub descent_mps: Option<f64>,
    pub max_flight_time_s: f64,
    pub soc: f64,
    pub batteries: u32,
    pub swap_time_s: f64,
    pub safety_margin_s: f64,
    pub min_soc: f64,
    /// Where the stations stand.
    pub station_layout: StationLayout,
    /// A waypoint every this many metres along each transect (a survey
    /// that triggers the camera by waypoint), else only the transects'
    /// ends: how large fleets get ~500-waypoint missions.
    pub waypoint_every_m: Option<f64>,
}

/// Where a survey's stations stand.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StationLayout {
    /// Evenly along the block's outline, just outside it.
    #[default]
    Outline,
    /// In the gap between the two rectangles of a pair of UAVs (the block
    /// then has an even number of columns), at mid-height: at most one per
    /// two UAVs, spread evenly over the pairs when there are fewer.
    Between,
}

impl Default for SurveyParams {
    fn default() -> Self {
        SurveyParams {
            name: "survey".into(),
            origin: [49.7206839, 13.3680989, 0.0],
            uavs: 4,
            stations: 3,
            width_m: 400.0,
            height_m: 250.0,
            gap_m: 40.0,
            spacing_m: 25.0,
            altitude_m: 50.0,
            speed_mps: 5.0,
            climb_mps: Some(1.5),
            descent_mps: Some(1.0),
            max_flight_time_s: 600.0,
            soc: 1.0,
            batteries: 4,
            swap_time_s: 60.0,
            safety_margin_s: 30.0,
            min_soc: 0.2,
            station_layout: StationLayout::Outline,
            waypoint_every_m: None,
        }
    }
}

/// Most UAVs a survey may have (MAVLink system ids are shared with the
/// stations: 1..=255 for both).
pub const MAX_UAVS: usize = 200;

/// A generated scenario with its mission files' contents.
#[derive(Debug, Clone)]
pub struct Generated {
    pub scenario: ScenarioFile,
    /// `(file name, items)` for each `mission = "..."` of the scenario.
    pub missions: Vec<(String, Vec<MissionItem>)>,
}

/// Generate the fleet.
pub fn survey(p: &SurveyParams) -> Result<Generated, String> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(format!("{name}: expected a number > 0, got {v}"))
        }
    };
    positive("width_m", p.width_m)?;
    positive("height_m", p.height_m)?;
    positive("spacing_m", p.spacing_m)?;
    positive("speed_mps", p.speed_mps)?;
    positive("max_flight_time_s", p.max_flight_time_s)?;
    if !(1..=MAX_UAVS).contains(&p.uavs) {
        return Err(format!("uavs: expected 1..={MAX_UAVS}, got {}", p.uavs));
    }
    if let Some(every) = p.waypoint_every_m {
        positive("waypoint_every_m", every)?;
        if p.width_m / every > 10_000.0 {
            return Err(format!(
                "waypoint_every_m: expected at most 10000 waypoints per transect, got {every} m over {} m",
                p.width_m
            ));
        }
    }
    // MAVLink system ids: UAVs 1..=uavs, stations 201.. as the park's, or
    // right after the UAVs when that would not fit.
    let first_station = if p.uavs <= 200 && p.stations <= 54 {
        201
    } else {
        p.uavs + 1
    };
    if first_station + p.stations > 256 {
        return Err(format!(
            "stations: expected at most {} with {} UAVs (MAVLink system ids 1..=255 for both), got {}",
            255 - p.uavs,
            p.uavs,
            p.stations
        ));
    }
    let pairs = p.uavs.div_ceil(2);
    if p.station_layout == StationLayout::Between && p.stations > pairs {
        return Err(format!(
            "stations: expected at most {pairs} (one per two UAVs) with station_layout = \"between\", got {}",
            p.stations
        ));
    }
    if !(p.gap_m.is_finite() && p.gap_m >= 0.0) {
        return Err(format!("gap_m: expected a number >= 0, got {}", p.gap_m));
    }
    let enu = EnuFrame::new(p.origin);
    let mut cols = (p.uavs as f64).sqrt().ceil() as usize;
    if p.station_layout == StationLayout::Between && p.uavs > 1 {
        cols += cols % 2; // pairs side by side in a row
    }
    let rows = p.uavs.div_ceil(cols);
    let total_w = cols as f64 * p.width_m + (cols - 1) as f64 * p.gap_m;
    let total_h = rows as f64 * p.height_m + (rows - 1) as f64 * p.gap_m;
    let geo = |x: f64, y: f64| enu.to_geodetic(&Point::new(x, y, 0.0));
    let mut uavs = Vec::new();
    let mut missions = Vec::new();
    for i in 0..p.uavs {
        let (c, r) = (i % cols, i / cols);
        let x0 = -total_w / 2.0 + c as f64 * (p.width_m + p.gap_m);
        let y0 = -total_h / 2.0 + r as f64 * (p.height_m + p.gap_m);
        let items = lawn_mower(p, x0, y0, &geo);
        let start = geo(x0, y0);
        let file_name = format!("{}-uav{}.waypoints", p.name, i + 1);
        uavs.push(UavEntry {
            id: i as i64 + 1,
            speed_mps: p.speed_mps,
            climb_mps: p.climb_mps,
            descent_mps: p.descent_mps,
            max_flight_time_s: p.max_flight_time_s,
            soc: p.soc,
            position: vec![start[0], start[1], 0.0],
            mission: Some(file_name.clone()),
            mission_current: Some(0),
            waypoints: None,
            ..UavEntry::default()
        });
        missions.push((file_name, items));
    }
    let station_at = |j: usize, (x, y): (f64, f64)| {
        let g = geo(x, y);
        StationEntry {
            id: (first_station + j) as i64,
            position: vec![g[0], g[1], 0.0],
            batteries: i64::from(p.batteries),
            swap_time_s: p.swap_time_s,
        }
    };
    let stations = match p.station_layout {
        StationLayout::Outline => {
            // Evenly along the block's outline, just outside it.
            let (hw, hh) = (total_w / 2.0 + p.gap_m / 2.0, total_h / 2.0 + p.gap_m / 2.0);
            let perimeter = 4.0 * (hw + hh);
            (0..p.stations)
                .map(|j| {
                    let s = perimeter * (j as f64 + 0.5) / p.stations as f64;
                    station_at(j, along_outline(hw, hh, s))
                })
                .collect()
        }
        StationLayout::Between => (0..p.stations)
            .map(|j| {
                // Pair q: the UAVs 2q and 2q + 1, side by side in one row.
                let q = j * pairs / p.stations;
                let (c, r) = ((2 * q) % cols, (2 * q) / cols);
                let x = -total_w / 2.0 + (c + 1) as f64 * p.width_m + (c as f64 + 0.5) * p.gap_m;
                let y = -total_h / 2.0 + r as f64 * (p.height_m + p.gap_m) + p.height_m / 2.0;
                station_at(j, (x, y))
            })
            .collect(),
    };
    Ok(Generated {
        scenario: ScenarioFile {
            name: Some(p.name.clone()),
            frame: FrameKind::Geodetic,
            origin: Some(p.origin.to_vec()),
            planner: PlannerSection {
                min_soc: p.min_soc,
                safety_margin_s: p.safety_margin_s,
                max_leg_to_station_s: None,
            },
            uavs,
            stations,
        },
        missions,
    })
}

/// Point at arc length `s` along the rectangle [-hw, hw] x [-hh, hh],
/// starting at the south-west corner, counter-clockwise.
fn along_outline(hw: f64, hh: f64, s: f64) -> (f64, f64) {
    let (w, h) = (2.0 * hw, 2.0 * hh);
    if s < w {
        (-hw + s, -hh)
    } else if s < w + h {
        (hw, -hh + (s - w))
    } else if s < 2.0 * w + h {
        (hw - (s - w - h), hh)
    } else {
        (-hw, hh - (s - 2.0 * w - h))
    }
}

fn lawn_mower(
    p: &SurveyParams,
    x0: f64,
    y0: f64,
    geo: &dyn Fn(f64, f64) -> [f64; 3],
) -> Vec<MissionItem> {
    let mut items = Vec::new();
    let mut push = |command: u16, frame: u8, params: [f64; 7]| {
        let seq = items.len() as u16;
        items.push(MissionItem {
            seq,
            current: seq == 0,
            frame,
            command,
            params,
            autocontinue: true,
        });
    };
    let nan = f64::NAN;
    // MAV_CMD_SET_CAMERA_MODE (530): image mode, as QGroundControl starts a survey.
    push(530, MavFrame::MISSION, [0.0, 0.0, nan, nan, nan, nan, nan]);
    let t = geo(x0, y0);
    push(
        MavCmd::NAV_TAKEOFF,
        MavFrame::GLOBAL_RELATIVE_ALT,
        [0.0, 0.0, 0.0, nan, t[0], t[1], p.altitude_m],
    );
    let lines = (p.height_m / p.spacing_m).floor() as usize + 1;
    for l in 0..lines {
        let y = y0 + l as f64 * p.spacing_m;
        let (xa, xb) = if l % 2 == 0 {
            (x0, x0 + p.width_m)
        } else {
            (x0 + p.width_m, x0)
        };
        let a = geo(xa, y);
        push(
            MavCmd::NAV_WAYPOINT,
            MavFrame::GLOBAL_RELATIVE_ALT,
            [0.0, 0.0, 0.0, nan, a[0], a[1], p.altitude_m],
        );
        if l == 0 {
            push(
                MavCmd::DO_SET_CAM_TRIGG_DIST,
                MavFrame::MISSION,
                [p.spacing_m, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
            );
        }
        // Points along the transect, then its far end.
        let steps = p
            .waypoint_every_m
            .map_or(1, |every| (p.width_m / every).ceil().max(1.0) as usize);
        for i in 1..=steps {
            let x = if i == steps {
                xb
            } else {
                xa + (xb - xa) * i as f64 / steps as f64
            };
            let b = geo(x, y);
            push(
                MavCmd::NAV_WAYPOINT,
                MavFrame::GLOBAL_RELATIVE_ALT,
                [0.0, 0.0, 0.0, nan, b[0], b[1], p.altitude_m],
            );
        }
    }
    push(
        MavCmd::DO_SET_CAM_TRIGG_DIST,
        MavFrame::MISSION,
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    );
    // Home as QGroundControl's survey missions end: RETURN_TO_LAUNCH, which
    // the model budgets as PX4 flies it (climb to RTL_RETURN_ALT, return,
    // land where the UAV armed).
    push(MavCmd::NAV_RETURN_TO_LAUNCH, MavFrame::MISSION, [0.0; 7]);
    items
}

/// The survey parameters the built-in scenario uses (`config/survey.toml`).
pub const BUILTIN_SURVEY_TOML: &str = include_str!("../../config/survey.toml");

/// The built-in default scenario: `config/survey.toml`'s survey fleet.
pub fn builtin_survey() -> Result<Scenario, BuiltinError> {
    let params: SurveyParams =
        toml::from_str(BUILTIN_SURVEY_TOML).map_err(|e| BuiltinError::Params(e.to_string()))?;
    survey_scenario(&params)
}

/// The scenario of a survey fleet, missions in memory (as loaded from
/// files): tests and campaigns make fleets of any size this way.
pub fn survey_scenario(params: &SurveyParams) -> Result<Scenario, BuiltinError> {
    let g = survey(params).map_err(BuiltinError::Params)?;
    build(
        &g.scenario,
        "config/survey.toml".as_ref(),
        MissionSource::Memory(&g.missions),
        "survey",
    )
    .map_err(BuiltinError::Load)
}

/// Why the built-in scenario could not be built (a defect of the build).
#[derive(Debug, thiserror::Error)]
pub enum BuiltinError {
    /// `config/survey.toml` does not hold valid survey parameters.
    #[error("config/survey.toml: {0}")]
    Params(String),
    /// The generated scenario does not validate.
    #[error(transparent)]
    Load(#[from] LoadError),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn local(g: &Generated, p: &SurveyParams) -> Vec<Point> {
        let enu = EnuFrame::new(p.origin);
        g.scenario
            .stations
            .iter()
            .map(|s| enu.to_local(s.position[0], s.position[1], s.position[2]))
            .collect()
    }

    #[test]
    fn between_stands_in_the_gap_of_each_pair_at_mid_height() {
        let p = SurveyParams {
            uavs: 12,
            stations: 6,
            station_layout: StationLayout::Between,
            ..SurveyParams::default()
        };
        let g = survey(&p).expect("generates");
        // ceil(sqrt 12) = 4 columns (already even), 3 rows.
        let (w, h, gap) = (p.width_m, p.height_m, p.gap_m);
        let (total_w, total_h) = (4.0 * w + 3.0 * gap, 3.0 * h + 2.0 * gap);
        for (j, s) in local(&g, &p).iter().enumerate() {
            let (c, r) = ((2 * j) % 4, (2 * j) / 4);
            let x = -total_w / 2.0 + (c + 1) as f64 * w + (c as f64 + 0.5) * gap;
            let y = -total_h / 2.0 + r as f64 * (h + gap) + h / 2.0;
            assert!(
                (s.x - x).abs() < 1e-3 && (s.y - y).abs() < 1e-3,
                "{j}: {s:?}"
            );
        }
        let ids: Vec<i64> = g.scenario.stations.iter().map(|s| s.id).collect();
        assert_eq!(ids, (201..207).collect::<Vec<_>>());
    }

    #[test]
    fn large_fleets_get_station_ids_after_the_uavs() {
        let p = SurveyParams {
            uavs: 128,
            stations: 64,
            station_layout: StationLayout::Between,
            ..SurveyParams::default()
        };
        let g = survey(&p).expect("generates");
        assert_eq!(g.scenario.stations.first().map(|s| s.id), Some(129));
        assert_eq!(g.scenario.stations.last().map(|s| s.id), Some(192));
    }

    #[test]
    fn bad_layouts_name_the_field() {
        let too_many = SurveyParams {
            uavs: 8,
            stations: 5,
            station_layout: StationLayout::Between,
            ..SurveyParams::default()
        };
        let e = survey(&too_many).unwrap_err();
        assert!(e.starts_with("stations: expected at most 4"), "{e}");
        let ids = SurveyParams {
            uavs: 200,
            stations: 60,
            ..SurveyParams::default()
        };
        let e = survey(&ids).unwrap_err();
        assert!(e.starts_with("stations: expected at most 55"), "{e}");
        let every = SurveyParams {
            waypoint_every_m: Some(0.0),
            ..SurveyParams::default()
        };
        assert!(survey(&every).unwrap_err().starts_with("waypoint_every_m"));
        let uavs = SurveyParams {
            uavs: 201,
            ..SurveyParams::default()
        };
        assert!(
            survey(&uavs)
                .unwrap_err()
                .starts_with("uavs: expected 1..=200")
        );
    }

    #[test]
    fn waypoints_along_the_transects_keep_the_corners() {
        let plain = SurveyParams::default();
        let dense = SurveyParams {
            waypoint_every_m: Some(100.0),
            ..SurveyParams::default()
        };
        let (a, b) = (survey(&plain).unwrap(), survey(&dense).unwrap());
        let nav = |g: &Generated| -> Vec<[f64; 2]> {
            g.missions[0]
                .1
                .iter()
                .filter(|i| i.command == MavCmd::NAV_WAYPOINT)
                .map(|i| [i.params[4], i.params[5]])
                .collect()
        };
        let (a, b) = (nav(&a), nav(&b));
        // 400 m in 100 m steps: 3 more points per transect, 11 transects.
        assert_eq!(b.len(), a.len() + 3 * 11);
        // Every corner of the plain survey is still flown, bit for bit.
        assert!(a.iter().all(|p| b.contains(p)));
    }
}

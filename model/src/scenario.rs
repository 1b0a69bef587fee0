//! Scenario files (FORMAT.md, "Scenario (TOML)"): the serde shape, the
//! validation that turns one into a [`Scenario`], and writing one back.
//!
//! Every error names the file and the field, and says what was expected.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use shared_types::MissionItem;

use crate::geo::{EnuFrame, valid_position};
use crate::mission::{Mission, MissionFileError, MissionFormat, load_mission};
use crate::route::{
    RTL_RETURN_ALT_M, RouteRules, is_home_row, is_route_point, item_position, mission_route,
};
use crate::{Point, Route, Scenario, Speeds, Station, Uav, VerticalRates};

/// Coordinates of every position in a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameKind {
    /// `[lat_deg, lon_deg, alt_m]`, converted to ENU at `origin`.
    Geodetic,
    /// `[x_east_m, y_north_m, z_up_m]`.
    Local,
}

/// A scenario file as written: only shape is checked at this stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub frame: FrameKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<Vec<f64>>,
    pub planner: PlannerSection,
    #[serde(default, rename = "uav")]
    pub uavs: Vec<UavEntry>,
    #[serde(default, rename = "station")]
    pub stations: Vec<StationEntry>,
}

/// `[planner]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSection {
    pub min_soc: f64,
    pub safety_margin_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_leg_to_station_s: Option<f64>,
}

/// One `[[uav]]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavEntry {
    pub id: i64,
    pub speed_mps: f64,
    pub max_flight_time_s: f64,
    pub soc: f64,
    pub position: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mission: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mission_current: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoints: Option<Vec<Vec<f64>>>,
    /// Vertical rates (both or neither): PX4's MPC_TKO_SPEED / MPC_Z_V_AUTO_UP
    /// and MPC_Z_V_AUTO_DN / MPC_LAND_SPEED.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub climb_mps: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub descent_mps: Option<f64>,
    /// Where RETURN_TO_LAUNCH flies; default: the mission's home, else `position`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub home: Option<Vec<f64>>,
    /// RTL_RETURN_ALT above home; default 60 m, PX4's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtl_return_alt_m: Option<f64>,
}

/// One `[[station]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationEntry {
    pub id: i64,
    pub position: Vec<f64>,
    pub batteries: i64,
    pub swap_time_s: f64,
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The scenario file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not TOML, or a table or key is missing, unknown or of the
    /// wrong type.
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    /// A field holds a value the model cannot use.
    #[error("{path}: {field}: {problem}")]
    Field {
        path: PathBuf,
        field: String,
        problem: String,
    },
    /// A UAV's mission file is unreadable or malformed.
    #[error("{path}: {field}: {source}")]
    Mission {
        path: PathBuf,
        field: String,
        source: Box<MissionFileError>,
    },
}

/// Where a scenario's `mission = "..."` files come from.
#[derive(Debug, Clone, Copy)]
pub enum MissionSource<'a> {
    /// Files relative to this folder (the scenario file's own).
    Dir(&'a Path),
    /// Missions held in memory by name, for generated scenarios.
    Memory(&'a [(String, Vec<MissionItem>)]),
}

impl MissionSource<'_> {
    fn get(&self, name: &str) -> Result<Mission, MissionFileError> {
        match self {
            MissionSource::Dir(dir) => load_mission(&dir.join(name)),
            MissionSource::Memory(list) => list
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, items)| Mission {
                    items: items.clone(),
                    home: None,
                    format: MissionFormat::Wpl,
                })
                .ok_or_else(|| MissionFileError::Read {
                    path: PathBuf::from(name),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "no such generated mission",
                    ),
                }),
        }
    }
}

/// Load and validate a scenario file; mission files are found relative to it.
pub fn load(path: &Path) -> Result<Scenario, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scenario".into());
    let base = path.parent().unwrap_or(Path::new("."));
    from_toml(&text, path, base, &stem)
}

/// Parse scenario TOML text. `path` is only used in error messages.
pub fn from_toml(
    text: &str,
    path: &Path,
    base_dir: &Path,
    stem: &str,
) -> Result<Scenario, LoadError> {
    let file: ScenarioFile = toml::from_str(text).map_err(|e| LoadError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })?;
    build(&file, path, MissionSource::Dir(base_dir), stem)
}

/// Write a scenario file as TOML.
pub fn to_toml(file: &ScenarioFile) -> String {
    // Serialising plain data with finite numbers and string keys cannot fail.
    toml::to_string(file).unwrap_or_default()
}

struct Ctx<'a> {
    path: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, field: impl Into<String>, problem: impl Into<String>) -> LoadError {
        LoadError::Field {
            path: self.path.to_path_buf(),
            field: field.into(),
            problem: problem.into(),
        }
    }

    fn finite(&self, field: &str, v: f64) -> Result<f64, LoadError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(field, format!("expected a finite number, got {v}")))
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64, LoadError> {
        if self.finite(field, v)? > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("expected a number > 0, got {v}")))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64, LoadError> {
        if self.finite(field, v)? >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("expected a number >= 0, got {v}")))
        }
    }

    fn fraction(&self, field: &str, v: f64) -> Result<f64, LoadError> {
        if (0.0..=1.0).contains(&self.finite(field, v)?) {
            Ok(v)
        } else {
            Err(self.err(
                field,
                format!("expected a state of charge in 0..=1, got {v}"),
            ))
        }
    }

    fn system_id(&self, field: &str, v: i64) -> Result<u8, LoadError> {
        u8::try_from(v).ok().filter(|&id| id >= 1).ok_or_else(|| {
            self.err(
                field,
                format!("expected a MAVLink system id in 1..=255, got {v}"),
            )
        })
    }

    fn triple(&self, field: &str, v: &[f64]) -> Result<[f64; 3], LoadError> {
        let arr: [f64; 3] = v.try_into().map_err(|_| {
            self.err(
                field,
                format!("expected an array of 3 numbers, got {} numbers", v.len()),
            )
        })?;
        for (i, x) in arr.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *x)?;
        }
        Ok(arr)
    }

    fn lat_lon(&self, field: &str, p: [f64; 3]) -> Result<[f64; 3], LoadError> {
        if p[0].abs() > 90.0 || p[1].abs() > 180.0 {
            return Err(self.err(
                field,
                format!("expected [lat_deg, lon_deg, alt_m] with |lat| <= 90 and |lon| <= 180, got {p:?}"),
            ));
        }
        Ok(p)
    }
}

enum Frame {
    Geodetic(EnuFrame, [f64; 3]),
    Local,
}

impl Frame {
    fn point(&self, cx: &Ctx, field: &str, v: &[f64]) -> Result<Point, LoadError> {
        let p = cx.triple(field, v)?;
        Ok(match self {
            Frame::Geodetic(enu, _) => {
                let p = cx.lat_lon(field, p)?;
                if p[0] == 0.0 && p[1] == 0.0 {
                    return Err(cx.err(field, "lat = lon = 0 is not a position (it means 'none')"));
                }
                enu.to_local(p[0], p[1], p[2])
            }
            Frame::Local => Point::new(p[0], p[1], p[2]),
        })
    }
}

/// Validate a scenario held in memory. `path` is only used in error
/// messages; `default_name` is the name when the file gives none.
pub fn build(
    file: &ScenarioFile,
    path: &Path,
    missions: MissionSource,
    default_name: &str,
) -> Result<Scenario, LoadError> {
    let cx = Ctx { path };
    let pl = &file.planner;
    let min_soc = cx.fraction("planner.min_soc", pl.min_soc)?;
    let safety_margin_s = cx.non_negative("planner.safety_margin_s", pl.safety_margin_s)?;
    let max_leg_to_station_s = pl
        .max_leg_to_station_s
        .map(|v| cx.positive("planner.max_leg_to_station_s", v))
        .transpose()?;

    let frame = match file.frame {
        FrameKind::Local => {
            if file.origin.is_some() {
                return Err(cx.err("origin", "only allowed with frame = \"geodetic\""));
            }
            Frame::Local
        }
        FrameKind::Geodetic => {
            let origin = match (&file.origin, file.stations.first()) {
                (Some(o), _) => {
                    let o = cx.lat_lon("origin", cx.triple("origin", o)?)?;
                    if o[0] == 0.0 && o[1] == 0.0 {
                        return Err(cx.err(
                            "origin",
                            "lat = lon = 0 is not a position (it means 'none')",
                        ));
                    }
                    o
                }
                (None, Some(st)) => {
                    let p = cx.lat_lon(
                        "station[0].position",
                        cx.triple("station[0].position", &st.position)?,
                    )?;
                    [p[0], p[1], 0.0]
                }
                (None, None) => {
                    return Err(cx.err(
                        "origin",
                        "a geodetic scenario needs an origin or at least one station",
                    ));
                }
            };
            Frame::Geodetic(EnuFrame::new(origin), origin)
        }
    };

    let mut stations = Vec::with_capacity(file.stations.len());
    for (i, st) in file.stations.iter().enumerate() {
        let id = cx.system_id(&format!("station[{i}].id"), st.id)?;
        let what = format!("station[{i}] (id {id})");
        if let Some(j) = stations.iter().position(|s: &Station| s.id == id) {
            return Err(cx.err(
                format!("{what}.id"),
                format!("duplicate id: station[{j}] has id {id} too"),
            ));
        }
        let batteries = u32::try_from(st.batteries).map_err(|_| {
            cx.err(
                format!("{what}.batteries"),
                format!("expected a count in 0..={}, got {}", u32::MAX, st.batteries),
            )
        })?;
        stations.push(Station {
            id,
            position: frame.point(&cx, &format!("{what}.position"), &st.position)?,
            batteries,
            swap_time_s: cx.non_negative(&format!("{what}.swap_time_s"), st.swap_time_s)?,
            // A scenario file describes free pads: holds are live facts.
            free_at_s: 0.0,
            held_by: None,
        });
    }

    if file.uavs.is_empty() {
        return Err(cx.err("uav", "expected at least one [[uav]] table"));
    }
    let mut uavs: Vec<Uav> = Vec::with_capacity(file.uavs.len());
    for (i, u) in file.uavs.iter().enumerate() {
        let id = cx.system_id(&format!("uav[{i}].id"), u.id)?;
        let what = format!("uav[{i}] (id {id})");
        if let Some(j) = uavs.iter().position(|x| x.id == id) {
            return Err(cx.err(
                format!("{what}.id"),
                format!("duplicate id: uav[{j}] has id {id} too"),
            ));
        }
        if let Some(j) = stations.iter().position(|s| s.id == id) {
            return Err(cx.err(
                format!("{what}.id"),
                format!("id {id} is also the id of station[{j}]"),
            ));
        }
        let speed_mps = cx.positive(&format!("{what}.speed_mps"), u.speed_mps)?;
        let max_flight_time_s =
            cx.positive(&format!("{what}.max_flight_time_s"), u.max_flight_time_s)?;
        let soc = cx.fraction(&format!("{what}.soc"), u.soc)?;
        let p0 = frame.point(&cx, &format!("{what}.position"), &u.position)?;
        let vertical = match (u.climb_mps, u.descent_mps) {
            (None, None) => None,
            (Some(climb), Some(descent)) => Some(VerticalRates {
                climb_mps: cx.positive(&format!("{what}.climb_mps"), climb)?,
                descent_mps: cx.positive(&format!("{what}.descent_mps"), descent)?,
            }),
            (Some(_), None) | (None, Some(_)) => {
                return Err(cx.err(what, "give both climb_mps and descent_mps, or neither"));
            }
        };
        let own = Speeds {
            horizontal_mps: speed_mps,
            vertical,
        };
        let rtl_return_alt_m = cx.non_negative(
            &format!("{what}.rtl_return_alt_m"),
            u.rtl_return_alt_m.unwrap_or(RTL_RETURN_ALT_M),
        )?;
        let home = u
            .home
            .as_ref()
            .map(|h| frame.point(&cx, &format!("{what}.home"), h))
            .transpose()?;
        let (route, mission, home) = match (&u.mission, &u.waypoints) {
            (Some(_), Some(_)) | (None, None) => {
                return Err(cx.err(
                    what,
                    "give exactly one of 'mission' (a file) and 'waypoints' (inline)",
                ));
            }
            (None, Some(wps)) => {
                if u.mission_current.is_some() {
                    return Err(cx.err(
                        format!("{what}.mission_current"),
                        "only applies with 'mission', not inline 'waypoints'",
                    ));
                }
                if wps.is_empty() {
                    return Err(cx.err(
                        format!("{what}.waypoints"),
                        "expected at least one position",
                    ));
                }
                let mut points = vec![p0];
                for (j, w) in wps.iter().enumerate() {
                    points.push(frame.point(&cx, &format!("{what}.waypoints[{j}]"), w)?);
                }
                (Route::straight(points, own), None, home.unwrap_or(p0))
            }
            (Some(file_name), None) => {
                let Frame::Geodetic(enu, origin) = &frame else {
                    return Err(cx.err(
                        format!("{what}.mission"),
                        "mission files need frame = \"geodetic\"",
                    ));
                };
                let field = format!("{what}.mission");
                let mission = missions
                    .get(file_name)
                    .map_err(|source| LoadError::Mission {
                        path: path.to_path_buf(),
                        field: field.clone(),
                        source: Box::new(source),
                    })?;
                let items = mission.items;
                if !items.iter().any(is_route_point) {
                    return Err(cx.err(
                        field,
                        format!("{file_name}: the mission has no positional navigation items"),
                    ));
                }
                let cur_field = format!("{what}.mission_current");
                let cur = u.mission_current.unwrap_or(0);
                let last = items.last().map_or(0, |it| i64::from(it.seq));
                if cur < 0 || cur > last {
                    return Err(cx.err(
                        cur_field,
                        format!("expected a mission seq in 0..={last}, got {cur}"),
                    ));
                }
                let place = |it: &MissionItem| {
                    let [lat, lon, alt] = item_position(it, origin[2]);
                    enu.to_local(lat, lon, alt)
                };
                // The mission's own home: QGroundControl's home row in a
                // .waypoints file, plannedHomePosition (AMSL) in a .plan.
                let mission_home = if is_home_row(&items) {
                    Some(place(&items[0]))
                } else {
                    mission
                        .home
                        .filter(|h| valid_position(h[0], h[1], h[2]))
                        .map(|[lat, lon, alt]| enu.to_local(lat, lon, alt - origin[2]))
                };
                let home = home.or(mission_home).unwrap_or(p0);
                let rules = RouteRules {
                    own,
                    home,
                    rtl_return_alt_m,
                };
                let route = mission_route(&items, cur as u16, p0, &rules, place);
                (route, Some(items), home)
            }
        };
        uavs.push(Uav {
            id,
            speed_mps,
            vertical,
            max_flight_time_s,
            soc,
            route,
            home,
            rtl_return_alt_m,
            mission,
            grounded: false,
        });
    }

    let name = file
        .name
        .clone()
        .unwrap_or_else(|| default_name.to_string());
    let origin = match frame {
        Frame::Geodetic(_, o) => Some(o),
        Frame::Local => None,
    };
    Ok(Scenario {
        name,
        origin,
        min_soc,
        safety_margin_s,
        max_leg_to_station_s,
        uavs,
        stations,
    })
}

//! Scenario files (FORMAT.md, "Scenario (TOML)"): the serde shape, the
//! validation that turns one into a [`Scenario`], and writing one back.
//!
//! Every error names the file and the field, and says what was expected.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use shared_types::{MavCmd, MavFrame, MissionItem};

use crate::mission::{MissionFileError, load_mission};
use crate::model::geo::{EnuFrame, valid_position};
use crate::model::{Point, Route, Scenario, Station, Uav};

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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    fn get(&self, name: &str) -> Result<Vec<MissionItem>, MissionFileError> {
        match self {
            MissionSource::Dir(dir) => load_mission(&dir.join(name)).map(|m| m.items),
            MissionSource::Memory(list) => list
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, items)| items.clone())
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
        let (route, mission) = match (&u.mission, &u.waypoints) {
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
                let seqs = vec![None; points.len()];
                (Route { points, seqs }, None)
            }
            (Some(file_name), None) => {
                let Frame::Geodetic(enu, origin) = &frame else {
                    return Err(cx.err(
                        format!("{what}.mission"),
                        "mission files need frame = \"geodetic\"",
                    ));
                };
                let field = format!("{what}.mission");
                let items = missions
                    .get(file_name)
                    .map_err(|source| LoadError::Mission {
                        path: path.to_path_buf(),
                        field: field.clone(),
                        source: Box::new(source),
                    })?;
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
                let mut points = vec![p0];
                let mut seqs = vec![None];
                for (seq, [lat, lon, alt]) in mission_route(&items, cur as u16, origin[2]) {
                    points.push(enu.to_local(lat, lon, alt));
                    seqs.push(Some(seq));
                }
                (Route { points, seqs }, Some(items))
            }
        };
        uavs.push(Uav {
            id,
            speed_mps,
            max_flight_time_s,
            soc,
            route,
            mission,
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

/// FORMAT.md's route rule, apart from `seq >= mission_current`.
pub fn is_route_point(it: &MissionItem) -> bool {
    MavCmd::ROUTE.contains(&it.command)
        && MavFrame::ROUTE.contains(&it.frame)
        && valid_position(it.lat(), it.lon(), it.alt())
}

/// Route points P1..Pn of a mission as `(seq, [lat, lon, alt above origin])`.
/// AMSL frames subtract the origin's altitude; relative and terrain frames
/// are taken as they are (there is no terrain model).
pub fn mission_route(
    items: &[MissionItem],
    mission_current: u16,
    origin_alt: f64,
) -> Vec<(u16, [f64; 3])> {
    items
        .iter()
        .filter(|it| it.seq >= mission_current && is_route_point(it))
        .map(|it| {
            let alt = if MavFrame::AMSL.contains(&it.frame) {
                it.alt() - origin_alt
            } else {
                it.alt()
            };
            (it.seq, [it.lat(), it.lon(), alt])
        })
        .collect()
}

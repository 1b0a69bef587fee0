//! QGroundControl `.plan` JSON: the file QGC saves when a mission is planned
//! rather than downloaded from a vehicle. Read into a small JSON tree of our
//! own so that every error can name the JSON path of the offending value and
//! coordinates come out exactly as written.
//!
//! `plannedHomePosition` is kept (the scenario takes it as the UAV's home,
//! where RETURN_TO_LAUNCH lands). `mission.cruiseSpeed` and
//! `mission.hoverSpeed` are not: to QGroundControl they are only the speeds
//! it assumes to estimate mission time and distance in its editor
//! (fixed-wing and multirotor), never sent to the vehicle, which flies
//! MPC_XY_CRUISE unless a DO_CHANGE_SPEED item says otherwise. The
//! scenario's `speed_mps` is that cruise speed.

use std::collections::BTreeMap;

use serde_json::Value;

use crate::mission::{MissionError, MissionItem};

/// `firmwareType` (MAV_AUTOPILOT) of ArduPilot, which reserves seq 0 for home.
pub const FIRMWARE_ARDUPILOT: u8 = 3;
/// `firmwareType` (MAV_AUTOPILOT) of PX4.
pub const FIRMWARE_PX4: u8 = 12;

/// MAV_CMD_NAV_WAYPOINT, used for the ArduPilot home item.
const NAV_WAYPOINT: u16 = 16;
/// MAV_FRAME_GLOBAL: `plannedHomePosition` altitude is AMSL.
const FRAME_GLOBAL: u8 = 0;

/// What a `.plan` file says about its mission.
#[derive(Debug, Clone, PartialEq)]
pub struct QgcPlan {
    /// Items numbered as the firmware numbers them on upload.
    pub items: Vec<MissionItem>,
    /// `plannedHomePosition` as `[lat, lon, alt]`; `null` entries are NaN.
    pub home: Option<[f64; 3]>,
    /// `firmwareType` (MAV_AUTOPILOT), if the file gives one.
    pub firmware_type: Option<u8>,
}

/// Parses a `.plan` file. Complex items are flattened into the simple items
/// QGC stored for them. Seqs follow the firmware's numbering rather than
/// `doJumpId`, which is QGC's own and not always kept in step.
pub fn parse_plan(text: &str) -> Result<QgcPlan, MissionError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let root = read_json(text)?;
    let root = as_object(&root, "top level", "a JSON object")?;

    match root.get("fileType") {
        None => return Err(missing("fileType")),
        Some(Json::String(s)) if s == "Plan" => {}
        Some(other) => {
            return Err(MissionError::FileType {
                found: describe(other),
            });
        }
    }

    let mission = as_object(get(root, "mission", "mission")?, "mission", "an object")?;

    let firmware_type = match mission.get("firmwareType") {
        None | Some(Json::Null) => None,
        Some(v) => Some(to_u8(v, "mission.firmwareType")?),
    };
    let home = match mission.get("plannedHomePosition") {
        None | Some(Json::Null) => None,
        Some(v) => Some(parse_home(v)?),
    };

    let items = as_array(get(mission, "items", "mission.items")?, "mission.items")?;
    let mut flat: Vec<(String, &Obj)> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let path = format!("mission.items[{i}]");
        let obj = as_object(item, &path, "an object")?;
        match item_type(obj, &path)? {
            "SimpleItem" => flat.push((path, obj)),
            "ComplexItem" => flatten_complex(obj, &path, &mut flat)?,
            other => {
                return Err(MissionError::UnknownItemType {
                    path: format!("{path}.type"),
                    found: quoted(other),
                    expected: "\"SimpleItem\" or \"ComplexItem\"",
                });
            }
        }
    }

    let ardupilot = firmware_type == Some(FIRMWARE_ARDUPILOT);
    let first_seq = usize::from(ardupilot);
    let count = flat.len() + first_seq;
    if count > usize::from(u16::MAX) + 1 {
        return Err(MissionError::TooManyItems { count });
    }
    let mut out = Vec::with_capacity(count);
    if ardupilot {
        let [lat, lon, alt] = home.ok_or(MissionError::MissingHome)?;
        out.push(MissionItem {
            seq: 0,
            current: false,
            frame: FRAME_GLOBAL,
            command: NAV_WAYPOINT,
            params: [0.0, 0.0, 0.0, 0.0, lat, lon, alt],
            autocontinue: true,
        });
    }
    for (k, (path, obj)) in flat.iter().enumerate() {
        // `count` was checked to fit, so this never fails.
        let seq = u16::try_from(k + first_seq).map_err(|_| MissionError::TooManyItems { count })?;
        out.push(simple_item(obj, path, seq)?);
    }

    Ok(QgcPlan {
        items: out,
        home,
        firmware_type,
    })
}

/// Only transect-style items (survey, corridor scan) store their generated
/// items; for the others QGC regenerates them on upload, so refusing is the
/// only honest answer.
fn flatten_complex<'a>(
    obj: &'a Obj,
    path: &str,
    flat: &mut Vec<(String, &'a Obj)>,
) -> Result<(), MissionError> {
    let kind_path = format!("{path}.complexItemType");
    let kind = as_str(get(obj, "complexItemType", &kind_path)?, &kind_path)?;
    if kind != "survey" && kind != "CorridorScan" {
        return Err(MissionError::UnstoredComplexItem {
            path: path.to_string(),
            complex_type: kind.to_string(),
        });
    }
    let ts_path = format!("{path}.TransectStyleComplexItem");
    let ts = as_object(
        get(obj, "TransectStyleComplexItem", &ts_path)?,
        &ts_path,
        "an object",
    )?;
    let items_path = format!("{ts_path}.Items");
    let items = as_array(get(ts, "Items", &items_path)?, &items_path)?;
    for (j, item) in items.iter().enumerate() {
        let item_path = format!("{items_path}[{j}]");
        let item_obj = as_object(item, &item_path, "an object")?;
        let t = item_type(item_obj, &item_path)?;
        if t != "SimpleItem" {
            return Err(MissionError::UnknownItemType {
                path: format!("{item_path}.type"),
                found: quoted(t),
                expected: "\"SimpleItem\" inside a complex item",
            });
        }
        flat.push((item_path, item_obj));
    }
    Ok(())
}

fn simple_item(obj: &Obj, path: &str, seq: u16) -> Result<MissionItem, MissionError> {
    let command_path = format!("{path}.command");
    let command = to_u16(get(obj, "command", &command_path)?, &command_path)?;
    let frame_path = format!("{path}.frame");
    let frame = to_u8(get(obj, "frame", &frame_path)?, &frame_path)?;
    let ac_path = format!("{path}.autoContinue");
    let Json::Bool(autocontinue) = get(obj, "autoContinue", &ac_path)? else {
        return Err(MissionError::WrongType {
            path: ac_path,
            expected: "true or false",
        });
    };
    let params_path = format!("{path}.params");
    let Json::Array(raw) = get(obj, "params", &params_path)? else {
        return Err(MissionError::WrongType {
            path: params_path,
            expected: "7 numbers or null",
        });
    };
    if raw.len() != 7 {
        return Err(MissionError::ParamsLength {
            path: params_path,
            len: raw.len(),
        });
    }
    let mut params = [f64::NAN; 7];
    for (k, (p, v)) in params.iter_mut().zip(raw).enumerate() {
        *p = to_f64_or_nan(v, &format!("{params_path}[{k}]"))?;
    }
    Ok(MissionItem {
        seq,
        // .plan files have no current item; the vehicle starts at the first.
        current: false,
        frame,
        command,
        params,
        autocontinue: *autocontinue,
    })
}

fn parse_home(v: &Json) -> Result<[f64; 3], MissionError> {
    const PATH: &str = "mission.plannedHomePosition";
    let Json::Array(a) = v else {
        return Err(wrong_home());
    };
    let [lat, lon, alt] = a.as_slice() else {
        return Err(wrong_home());
    };
    Ok([
        to_f64_or_nan(lat, &format!("{PATH}[0]"))?,
        to_f64_or_nan(lon, &format!("{PATH}[1]"))?,
        to_f64_or_nan(alt, &format!("{PATH}[2]"))?,
    ])
}

fn wrong_home() -> MissionError {
    MissionError::WrongType {
        path: "mission.plannedHomePosition".to_string(),
        expected: "[latitude, longitude, altitude]",
    }
}

fn item_type<'a>(obj: &'a Obj, path: &str) -> Result<&'a str, MissionError> {
    let type_path = format!("{path}.type");
    as_str(get(obj, "type", &type_path)?, &type_path)
}

fn missing(path: &str) -> MissionError {
    MissionError::Missing {
        path: path.to_string(),
    }
}

fn get<'a>(obj: &'a Obj, key: &str, path: &str) -> Result<&'a Json, MissionError> {
    obj.get(key).ok_or_else(|| missing(path))
}

fn as_object<'a>(v: &'a Json, path: &str, expected: &'static str) -> Result<&'a Obj, MissionError> {
    match v {
        Json::Object(o) => Ok(o),
        _ => Err(MissionError::WrongType {
            path: path.to_string(),
            expected,
        }),
    }
}

fn as_array<'a>(v: &'a Json, path: &str) -> Result<&'a [Json], MissionError> {
    match v {
        Json::Array(a) => Ok(a),
        _ => Err(MissionError::WrongType {
            path: path.to_string(),
            expected: "an array",
        }),
    }
}

fn as_str<'a>(v: &'a Json, path: &str) -> Result<&'a str, MissionError> {
    match v {
        Json::String(s) => Ok(s),
        _ => Err(MissionError::WrongType {
            path: path.to_string(),
            expected: "a string",
        }),
    }
}

/// JSON has no NaN, so QGC writes unset params as `null`.
fn to_f64_or_nan(v: &Json, path: &str) -> Result<f64, MissionError> {
    let wrong = || MissionError::WrongType {
        path: path.to_string(),
        expected: "a number or null",
    };
    match v {
        Json::Null => Ok(f64::NAN),
        Json::Number(text) => text.parse().map_err(|_| wrong()),
        _ => Err(wrong()),
    }
}

fn to_uint(v: &Json, path: &str, max: u64) -> Result<u64, MissionError> {
    match v {
        Json::Number(text) => match text.parse::<u64>() {
            Ok(n) if n <= max => Ok(n),
            _ => Err(MissionError::OutOfRange {
                path: path.to_string(),
                max,
                value: text.clone(),
            }),
        },
        _ => Err(MissionError::WrongType {
            path: path.to_string(),
            expected: "an integer",
        }),
    }
}

fn to_u8(v: &Json, path: &str) -> Result<u8, MissionError> {
    let n = to_uint(v, path, u64::from(u8::MAX))?;
    // In range by the check above; the fallback is unreachable.
    Ok(u8::try_from(n).unwrap_or(u8::MAX))
}

fn to_u16(v: &Json, path: &str) -> Result<u16, MissionError> {
    let n = to_uint(v, path, u64::from(u16::MAX))?;
    // In range by the check above; the fallback is unreachable.
    Ok(u16::try_from(n).unwrap_or(u16::MAX))
}

fn quoted(s: &str) -> String {
    Value::from(s).to_string()
}

/// A value as an error message shows it.
fn describe(v: &Json) -> String {
    match v {
        Json::Null => "null".to_string(),
        Json::Bool(b) => b.to_string(),
        Json::Number(text) => text.clone(),
        Json::String(s) => quoted(s),
        Json::Array(_) => "an array".to_string(),
        Json::Object(_) => "an object".to_string(),
    }
}

type Obj = BTreeMap<String, Json>;

/// A JSON value as the item readers walk it; numbers keep their text so
/// that errors quote them as written. serde_json is built with
/// `float_roundtrip`, so coordinates are read exactly.
#[derive(Debug)]
enum Json {
    Null,
    Bool(bool),
    Number(String),
    String(String),
    Array(Vec<Json>),
    Object(Obj),
}

fn read_json(text: &str) -> Result<Json, MissionError> {
    let v: Value = serde_json::from_str(text).map_err(|e| MissionError::Json {
        message: e.to_string(),
    })?;
    Ok(convert(v))
}

fn convert(v: Value) -> Json {
    match v {
        Value::Null => Json::Null,
        Value::Bool(b) => Json::Bool(b),
        Value::Number(n) => Json::Number(n.to_string()),
        Value::String(s) => Json::String(s),
        Value::Array(a) => Json::Array(a.into_iter().map(convert).collect()),
        Value::Object(o) => Json::Object(o.into_iter().map(|(k, v)| (k, convert(v))).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn fixture(name: &str) -> String {
        let dir = std::env::var("DRONEPORT_SHARED")
            .map(PathBuf::from)
            .unwrap_or_else(|_| {
                PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared"))
            });
        let path = dir.join("fixtures/qgc").join(name);
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    fn parse_fixture(name: &str) -> QgcPlan {
        parse_plan(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    fn json(name: &str) -> Value {
        serde_json::from_str(&fixture(name)).expect("fixture is JSON")
    }

    /// The file's own numbers for one simple item, `null` as NaN.
    fn file_params(item: &Value) -> [f64; 7] {
        let mut out = [f64::NAN; 7];
        for (o, v) in out
            .iter_mut()
            .zip(item["params"].as_array().expect("params"))
        {
            *o = v.as_f64().unwrap_or(f64::NAN);
        }
        out
    }

    /// Within a few ulps: serde_json's default float reading, used here as an
    /// independent reference, may be one ulp off.
    fn close(a: f64, b: f64) -> bool {
        (a.is_nan() && b.is_nan()) || a == b || (a - b).abs() <= 4.0 * f64::EPSILON * a.abs()
    }

    /// Every number token in the file, as written.
    fn number_tokens(text: &str) -> std::collections::HashSet<&str> {
        text.split(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E')))
            .filter(|t| !t.is_empty())
            .collect()
    }

    /// `{}` prints the shortest text that reads back as the same f64, and QGC
    /// writes shortest text too, so an exactly read value prints as in the file.
    fn assert_written_in_file(value: f64, tokens: &std::collections::HashSet<&str>) {
        if !value.is_nan() {
            let shown = value.to_string();
            assert!(tokens.contains(shown.as_str()), "{shown} not in the file");
        }
    }

    fn assert_seqs_from_zero(items: &[MissionItem]) {
        for (i, item) in items.iter().enumerate() {
            assert_eq!(usize::from(item.seq), i);
        }
    }

    fn err(text: &str) -> String {
        match parse_plan(text) {
            Ok(p) => panic!("expected an error, got {p:?}"),
            Err(e) => e.to_string(),
        }
    }

    fn plan_with_items(items: &str) -> String {
        format!(
            r#"{{"fileType":"Plan","version":1,"mission":{{"firmwareType":12,"plannedHomePosition":[1,2,3],"items":[{items}]}}}}"#
        )
    }

    const SIMPLE: &str = r#"{"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"doJumpId":1,"params":[0,0,0,null,49.5,13.25,50]}"#;

    #[test]
    fn survey_ntis() {
        let plan = parse_fixture("survey_ntis.plan");
        assert_eq!(plan.firmware_type, Some(FIRMWARE_PX4));
        let items = &plan.items;
        assert_eq!(items.len(), 40);
        assert_seqs_from_zero(items);
        assert_eq!(items[0].command, 530);
        assert_eq!(items[1].command, 22);
        assert_eq!(items[39].command, 20);
        // Null params are NaN.
        assert_eq!(items[0].params[0], 0.0);
        assert_eq!(items[0].params[1], 2.0);
        assert!(items[0].params[2..].iter().all(|p| p.is_nan()));
        assert!(items[1].params[3].is_nan());
        assert_eq!(items[1].lat(), 49.7264679);
        assert_eq!(items[1].alt(), 50.0);

        let text = fixture("survey_ntis.plan");
        let tokens = number_tokens(&text);
        let doc = json("survey_ntis.plan");
        let generated = doc["mission"]["items"][2]["TransectStyleComplexItem"]["Items"]
            .as_array()
            .expect("survey items");
        assert_eq!(generated.len(), 37);
        for (j, g) in generated.iter().enumerate() {
            let item = items[2 + j];
            assert_eq!(Some(u64::from(item.command)), g["command"].as_u64());
            assert_eq!(Some(u64::from(item.frame)), g["frame"].as_u64());
            let fp = file_params(g);
            assert!(
                item.params.iter().zip(&fp).all(|(a, b)| close(*a, *b)),
                "item {j}"
            );
            for p in item.params {
                assert_written_in_file(p, &tokens);
            }
        }
        let first = items[2];
        assert_eq!(first.command, 16);
        assert_eq!(first.lat(), 49.72610031899578);
        assert_eq!(first.lon(), 13.35129082534155);
        let home = plan.home.expect("home");
        assert_eq!(home, [49.7264679, 13.3508748, 345.0]);
    }

    #[test]
    fn corridor_ntis() {
        let doc = json("corridor_ntis.plan");
        let corridor = doc["mission"]["items"][2]["TransectStyleComplexItem"]["Items"]
            .as_array()
            .expect("corridor items")
            .len();
        assert_eq!(corridor, 22);
        let plan = parse_fixture("corridor_ntis.plan");
        assert_eq!(plan.items.len(), 2 + corridor + 1);
        assert_eq!(plan.items.len(), 25);
        assert_seqs_from_zero(&plan.items);
        assert_eq!(plan.items[24].command, 20);
        let home = plan.home.expect("home");
        assert_eq!(home[0], 49.726722059243656);
        assert_eq!(home[1], 13.350702643878407);
        assert!(home[2].is_nan(), "null home altitude is NaN");
    }

    #[test]
    fn qgroundcontrol_sample() {
        let plan = parse_fixture("qgroundcontrol_sample.plan");
        let items = &plan.items;
        assert_eq!(items.len(), 16);
        assert_seqs_from_zero(items);
        for cmd in [205, 2000, 178] {
            assert!(items.iter().any(|i| i.command == cmd), "command {cmd}");
        }
        assert_eq!(items[0].command, 22);
        assert_eq!(items[10].command, 19);
        assert_eq!(items[10].params[0], 30.0);
        assert_eq!(items[8].params[..4], [1.0, 100.0, -1.0, 0.0]);
        let text = fixture("qgroundcontrol_sample.plan");
        let tokens = number_tokens(&text);
        let doc = json("qgroundcontrol_sample.plan");
        let file_items = doc["mission"]["items"].as_array().expect("items");
        for (item, f) in items.iter().zip(file_items) {
            assert!(
                item.params
                    .iter()
                    .zip(&file_params(f))
                    .all(|(a, b)| close(*a, *b))
            );
            for p in item.params {
                assert_written_in_file(p, &tokens);
            }
        }
        assert_eq!(plan.home, Some([47.3977424, 8.545599, 488.103]));
    }

    #[test]
    fn qgroundcontrol_sample_with_survey() {
        let plan = parse_fixture("qgroundcontrol_sample_with_survey.plan");
        assert_eq!(plan.items.len(), 1 + 24 + 18 + 1);
        assert_seqs_from_zero(&plan.items);
        assert_eq!(plan.items[0].command, 22);
        assert_eq!(plan.items[43].command, 20);
        let doc = json("qgroundcontrol_sample_with_survey.plan");
        let first_corridor = &doc["mission"]["items"][2]["TransectStyleComplexItem"]["Items"][0];
        let lat = first_corridor["params"][4].as_f64().expect("lat");
        assert!(close(plan.items[25].lat(), lat));
        let text = fixture("qgroundcontrol_sample_with_survey.plan");
        let tokens = number_tokens(&text);
        for p in plan.items.iter().flat_map(|i| i.params) {
            assert_written_in_file(p, &tokens);
        }
    }

    #[test]
    fn scan_ntis_is_refused() {
        let e = parse_plan(&fixture("scan_ntis.plan")).expect_err("StructureScan");
        assert_eq!(
            e,
            MissionError::UnstoredComplexItem {
                path: "mission.items[2]".to_string(),
                complex_type: "StructureScan".to_string(),
            }
        );
        let msg = e.to_string();
        assert!(
            msg.starts_with("StructureScan complex item at mission.items[2]: "),
            "{msg}"
        );
        assert!(msg.contains(".waypoints"), "{msg}");
    }

    #[test]
    fn not_json() {
        let msg = err("QGC WPL 110\n");
        assert!(msg.starts_with("not valid JSON: "), "{msg}");
        assert!(msg.contains("line 1"), "{msg}");
        assert!(err("").starts_with("not valid JSON"));
        assert_eq!(err("[1,2]"), "top level: expected a JSON object");
    }

    #[test]
    fn file_type_not_plan() {
        assert_eq!(
            err(r#"{"fileType":"GeoFence","mission":{"items":[]}}"#),
            "fileType: expected \"Plan\", got \"GeoFence\""
        );
        assert_eq!(
            err(r#"{"fileType":1}"#),
            "fileType: expected \"Plan\", got 1"
        );
        assert_eq!(err(r#"{"mission":{"items":[]}}"#), "fileType: missing");
    }

    #[test]
    fn missing_mission_or_items() {
        assert_eq!(err(r#"{"fileType":"Plan"}"#), "mission: missing");
        assert_eq!(
            err(r#"{"fileType":"Plan","mission":{"firmwareType":12}}"#),
            "mission.items: missing"
        );
        assert_eq!(
            err(r#"{"fileType":"Plan","mission":{"items":{}}}"#),
            "mission.items: expected an array"
        );
        assert_eq!(
            err(r#"{"fileType":"Plan","mission":[]}"#),
            "mission: expected an object"
        );
    }

    #[test]
    fn empty_items_is_an_empty_mission() {
        let plan = parse_plan(&plan_with_items("")).expect("valid");
        assert!(plan.items.is_empty());
        assert_eq!(plan.home, Some([1.0, 2.0, 3.0]));
    }

    #[test]
    fn params_of_wrong_length() {
        let six = r#"{"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"params":[0,0,0,null,49.5,13.25]}"#;
        assert_eq!(
            err(&plan_with_items(&format!(
                "{SIMPLE},{SIMPLE},{SIMPLE},{six}"
            ))),
            "mission.items[3].params: expected 7 numbers or null, got 6 values"
        );
        let bad = r#"{"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"params":[0,0,0,"x",49.5,13.25,1]}"#;
        assert_eq!(
            err(&plan_with_items(bad)),
            "mission.items[0].params[3]: expected a number or null"
        );
        let not_array =
            r#"{"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"params":7}"#;
        assert_eq!(
            err(&plan_with_items(not_array)),
            "mission.items[0].params: expected 7 numbers or null"
        );
    }

    #[test]
    fn bad_simple_item_fields() {
        let no_cmd =
            r#"{"type":"SimpleItem","frame":3,"autoContinue":true,"params":[0,0,0,0,0,0,0]}"#;
        assert_eq!(
            err(&plan_with_items(no_cmd)),
            "mission.items[0].command: missing"
        );
        let big = r#"{"type":"SimpleItem","command":70000,"frame":3,"autoContinue":true,"params":[0,0,0,0,0,0,0]}"#;
        assert_eq!(
            err(&plan_with_items(big)),
            "mission.items[0].command: expected an integer in 0..=65535, got 70000"
        );
        let frame = r#"{"type":"SimpleItem","command":16,"frame":-1,"autoContinue":true,"params":[0,0,0,0,0,0,0]}"#;
        assert_eq!(
            err(&plan_with_items(frame)),
            "mission.items[0].frame: expected an integer in 0..=255, got -1"
        );
        let ac = r#"{"type":"SimpleItem","command":16,"frame":3,"autoContinue":1,"params":[0,0,0,0,0,0,0]}"#;
        assert_eq!(
            err(&plan_with_items(ac)),
            "mission.items[0].autoContinue: expected true or false"
        );
        assert_eq!(
            err(&plan_with_items("42")),
            "mission.items[0]: expected an object"
        );
    }

    #[test]
    fn unknown_item_type() {
        let odd = r#"{"type":"FancyItem","command":16}"#;
        assert_eq!(
            err(&plan_with_items(&format!("{SIMPLE},{odd}"))),
            "mission.items[1].type: unknown item type \"FancyItem\"; expected \"SimpleItem\" or \"ComplexItem\""
        );
        let untyped = r#"{"command":16}"#;
        assert_eq!(
            err(&plan_with_items(untyped)),
            "mission.items[0].type: missing"
        );
    }

    #[test]
    fn complex_items() {
        let survey = format!(
            r#"{{"type":"ComplexItem","complexItemType":"survey","TransectStyleComplexItem":{{"Items":[{SIMPLE},{SIMPLE}]}}}}"#
        );
        let plan =
            parse_plan(&plan_with_items(&format!("{SIMPLE},{survey},{SIMPLE}"))).expect("valid");
        assert_eq!(plan.items.len(), 4);
        assert_seqs_from_zero(&plan.items);

        let no_ts = r#"{"type":"ComplexItem","complexItemType":"CorridorScan"}"#;
        assert_eq!(
            err(&plan_with_items(no_ts)),
            "mission.items[0].TransectStyleComplexItem: missing"
        );
        let nested_bad = format!(
            r#"{{"type":"ComplexItem","complexItemType":"survey","TransectStyleComplexItem":{{"Items":[{SIMPLE},{{"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"params":[]}}]}}}}"#
        );
        assert_eq!(
            err(&plan_with_items(&nested_bad)),
            "mission.items[0].TransectStyleComplexItem.Items[1].params: expected 7 numbers or null, got 0 values"
        );
        let fw = r#"{"type":"ComplexItem","complexItemType":"fwLandingPattern"}"#;
        assert!(
            err(&plan_with_items(&format!("{SIMPLE},{fw}")))
                .starts_with("fwLandingPattern complex item at mission.items[1]: ")
        );
    }

    #[test]
    fn ardupilot_numbers_from_one_with_home_at_zero() {
        let text = format!(
            r#"{{"fileType":"Plan","mission":{{"firmwareType":3,"plannedHomePosition":[49.1,13.2,null],"items":[{SIMPLE},{SIMPLE}]}}}}"#
        );
        let plan = parse_plan(&text).expect("valid");
        assert_eq!(plan.firmware_type, Some(FIRMWARE_ARDUPILOT));
        assert_eq!(plan.items.len(), 3);
        assert_seqs_from_zero(&plan.items);
        let home = plan.items[0];
        assert_eq!((home.seq, home.command, home.frame), (0, 16, 0));
        assert_eq!((home.lat(), home.lon()), (49.1, 13.2));
        assert!(home.alt().is_nan());
        assert_eq!(plan.items[1].seq, 1);
        assert_eq!(plan.items[1].lat(), 49.5);
        assert_eq!(plan.items[2].seq, 2);
        let h = plan.home.expect("home");
        assert_eq!((h[0], h[1]), (49.1, 13.2));
        assert!(h[2].is_nan());

        let no_home =
            format!(r#"{{"fileType":"Plan","mission":{{"firmwareType":3,"items":[{SIMPLE}]}}}}"#);
        assert_eq!(parse_plan(&no_home), Err(MissionError::MissingHome));
    }

    #[test]
    fn generic_firmware_numbers_from_zero() {
        let text = format!(
            r#"{{"fileType":"Plan","mission":{{"firmwareType":0,"items":[{SIMPLE},{SIMPLE}]}}}}"#
        );
        let plan = parse_plan(&text).expect("valid");
        assert_eq!(plan.firmware_type, Some(0));
        assert_eq!(plan.home, None);
        assert_seqs_from_zero(&plan.items);
        assert_eq!(plan.items.len(), 2);
        let text = format!(r#"{{"fileType":"Plan","mission":{{"items":[{SIMPLE}]}}}}"#);
        assert_eq!(parse_plan(&text).expect("valid").firmware_type, None);
    }

    #[test]
    fn do_jump_id_mismatch_is_ignored() {
        let renumbered = SIMPLE.replace(r#""doJumpId":1"#, r#""doJumpId":9"#);
        let plan = parse_plan(&plan_with_items(&format!("{SIMPLE},{renumbered}"))).expect("valid");
        assert_eq!(plan.items[1].seq, 1);
    }

    #[test]
    fn bad_home() {
        let text = r#"{"fileType":"Plan","mission":{"plannedHomePosition":[1,2],"items":[]}}"#;
        assert_eq!(
            err(text),
            "mission.plannedHomePosition: expected [latitude, longitude, altitude]"
        );
    }

    #[test]
    fn numbers_are_read_exactly() {
        let text = r#"{"fileType":"Plan","mission":{"firmwareType":12,"items":[
            {"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,
             "params":[-0.5e-3,1E2,0.1,-0,13.350702643878407,2.2250738585072014e-308,1e+2]}]}}"#;
        let p = parse_plan(text).expect("valid").items[0].params;
        assert_eq!(p[0], -0.0005);
        assert_eq!(p[1], 100.0);
        assert_eq!(p[2], 0.1);
        assert_eq!(p[3].to_bits(), (-0.0f64).to_bits());
        assert_eq!(p[4], 13.350702643878407);
        assert_eq!(p[5], f64::MIN_POSITIVE);
        assert_eq!(p[6], 100.0);
    }

    #[test]
    fn strings_that_look_like_numbers_stay_strings() {
        let text = r#"{"fileType":"Plan","n1":"-12","s":"a \"quoted\" 5, \\","mission":
            {"items":[],"firmwareType":12,"note":"nfoo"}}"#;
        assert!(parse_plan(text).expect("valid").items.is_empty());
        let Json::Object(root) = read_json(text).expect("valid") else {
            panic!("not an object")
        };
        assert!(matches!(root.get("n1"), Some(Json::String(s)) if s == "-12"));
        assert!(matches!(root.get("s"), Some(Json::String(s)) if s == "a \"quoted\" 5, \\"));
        let Some(Json::Object(m)) = root.get("mission") else {
            panic!("no mission")
        };
        assert!(matches!(m.get("firmwareType"), Some(Json::Number(t)) if t == "12"));
        assert!(matches!(m.get("note"), Some(Json::String(s)) if s == "nfoo"));
        // A string where a number belongs is still the wrong type.
        let quoted_cmd = r#"{"type":"SimpleItem","command":"16","frame":3,"autoContinue":true,"params":[0,0,0,0,0,0,0]}"#;
        assert_eq!(
            err(&plan_with_items(quoted_cmd)),
            "mission.items[0].command: expected an integer"
        );
    }

    #[test]
    fn json_error_positions_refer_to_the_original_text() {
        let msg = err("{\"fileType\": \"Plan\",\n \"mission\": [1, 2,]}");
        assert!(msg.contains("line 2 column 19"), "{msg}");
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_crash() {
        let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        assert!(err(&deep).starts_with("not valid JSON: recursion limit exceeded"));
    }

    #[test]
    fn bom_is_accepted() {
        let text = format!("\u{feff}{}", plan_with_items(SIMPLE));
        assert_eq!(parse_plan(&text).expect("valid").items.len(), 1);
    }
}

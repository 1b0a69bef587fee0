//! Every way a scenario file can be wrong (FORMAT.md, "Scenario (TOML)"):
//! each test feeds one bad input to `planner::scenario::load` and checks that
//! the error names the file, the field and what was expected. The last tests
//! load the shared scenarios and a minimal one and check FORMAT.md's defaults.

use std::path::{Path, PathBuf};

use planner::scenario::load;

/// A valid local scenario with one UAV (inline waypoints) and one station.
const LOCAL: &str = r#"frame = "local"

[planner]
min_soc = 0.2
safety_margin_s = 60.0

[[uav]]
id = 1
speed_mps = 5.0
max_flight_time_s = 1200.0
soc = 1.0
position = [0.0, 0.0, 0.0]
waypoints = [[100.0, 0.0, 0.0], [100.0, 100.0, 10.0]]

[[station]]
id = 201
position = [50.0, 0.0, 0.0]
batteries = 10
swap_time_s = 60.0
"#;

/// A valid geodetic scenario whose UAV flies the mission file `m.waypoints`.
const GEO: &str = r#"frame = "geodetic"

[planner]
min_soc = 0.2
safety_margin_s = 60.0

[[uav]]
id = 1
speed_mps = 5.0
max_flight_time_s = 1200.0
soc = 1.0
position = [49.7218265, 13.3645348, 0.0]
mission = "m.waypoints"
mission_current = 1

[[station]]
id = 201
position = [49.7216686, 13.3647731, 0.0]
batteries = 10
swap_time_s = 60.0
"#;

/// A second UAV, to be inserted before `[[station]]`.
const UAV2: &str = r#"[[uav]]
id = 2
speed_mps = 5.0
max_flight_time_s = 1200.0
soc = 1.0
position = [0.0, 0.0, 0.0]
waypoints = [[10.0, 0.0, 0.0]]

"#;

/// A second station, appended at the end.
const STATION2: &str = r#"
[[station]]
id = 202
position = [0.0, 50.0, 0.0]
batteries = 10
swap_time_s = 60.0
"#;

/// QGC WPL 110, seq 0..=9: an ArduPilot-style home (NAV_WAYPOINT, AMSL) at
/// seq 0, then takeoff, waypoints, two DO_CHANGE_SPEED items and RTL.
const MISSION: &str = "QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t49.7218265\t13.3645348\t0\t1
1\t0\t3\t22\t0\t0\t0\t0\t49.7218265\t13.3645348\t50\t1
2\t0\t3\t16\t0\t0\t0\t0\t49.7248833\t13.3643339\t50\t1
3\t0\t2\t178\t1\t5\t-1\t0\t0\t0\t0\t1
4\t0\t3\t16\t0\t0\t0\t0\t49.7249309\t13.3644519\t50\t1
5\t0\t3\t16\t0\t0\t0\t0\t49.7253171\t13.3654079\t50\t1
6\t0\t2\t178\t1\t8\t-1\t0\t0\t0\t0\t1
7\t0\t3\t16\t0\t0\t0\t0\t49.7253647\t13.3655258\t50\t1
8\t0\t3\t21\t0\t0\t0\t0\t49.7218265\t13.3645348\t0\t1
9\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1
";

/// `base` with the first `from` replaced by `to`; `from` must occur.
fn with(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "{from:?} not in the base scenario");
    base.replacen(from, to, 1)
}

/// `base` without the line `line`.
fn without(base: &str, line: &str) -> String {
    with(base, &format!("{line}\n"), "")
}

/// Writes `scenario.toml` and the `(name, text)` files into a fresh temporary
/// directory, loads the scenario and returns the error text and the
/// scenario path. Fails the test if loading succeeds or the text does not
/// start with the scenario path.
fn load_err(scenario: &str, files: &[(&str, &str)]) -> (String, String) {
    let dir = tempfile::tempdir().expect("temp dir");
    for (name, text) in files {
        std::fs::write(dir.path().join(name), text).expect("write mission file");
    }
    let path = dir.path().join("scenario.toml");
    std::fs::write(&path, scenario).expect("write scenario");
    let e = match load(&path) {
        Ok(_) => panic!("loading succeeded:\n{scenario}"),
        Err(e) => e,
    };
    let msg = format!("{e}");
    let shown = path.display().to_string();
    assert!(msg.starts_with(&format!("{shown}: ")), "{msg}");
    (msg, dir.path().display().to_string())
}

/// Asserts that `msg` contains every one of `parts`.
#[track_caller]
fn has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "{p:?} not in:\n{msg}");
    }
}

/// Error text for a local scenario.
fn local_err(scenario: &str) -> String {
    load_err(scenario, &[]).0
}

/// Error text for a geodetic scenario with `MISSION` as `m.waypoints`.
fn geo_err(scenario: &str) -> String {
    load_err(scenario, &[("m.waypoints", MISSION)]).0
}

fn shared_dir() -> PathBuf {
    std::env::var("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
}

// ---------------------------------------------------------------- reading

#[test]
fn missing_file_names_path() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("nope.toml");
    let msg = format!("{}", load(&path).expect_err("missing file"));
    assert!(
        msg.starts_with(&format!("{}: cannot read: ", path.display())),
        "{msg}"
    );
}

#[test]
fn directory_as_path_cannot_be_read() {
    let dir = tempfile::tempdir().expect("temp dir");
    let msg = format!("{}", load(dir.path()).expect_err("a directory"));
    assert!(
        msg.starts_with(&format!("{}: cannot read: ", dir.path().display())),
        "{msg}"
    );
}

// ---------------------------------------------------------- TOML and shape

#[test]
fn toml_syntax_error_has_line_number() {
    let msg = local_err(&with(LOCAL, "soc = 1.0", "soc = = 1.0"));
    has(&msg, &["line 11"]);
}

#[test]
fn missing_frame() {
    has(
        &local_err(&without(LOCAL, "frame = \"local\"")),
        &["missing field `frame`"],
    );
}

#[test]
fn missing_min_soc() {
    has(
        &local_err(&without(LOCAL, "min_soc = 0.2")),
        &["missing field `min_soc`", "line 3"],
    );
}

#[test]
fn missing_safety_margin() {
    has(
        &local_err(&without(LOCAL, "safety_margin_s = 60.0")),
        &["missing field `safety_margin_s`", "line 3"],
    );
}

#[test]
fn missing_planner_table() {
    let s = without(
        &without(&without(LOCAL, "[planner]"), "min_soc = 0.2"),
        "safety_margin_s = 60.0",
    );
    has(&local_err(&s), &["missing field `planner`"]);
}

#[test]
fn missing_uav_speed() {
    has(
        &local_err(&without(LOCAL, "speed_mps = 5.0")),
        &["missing field `speed_mps`", "line 7"],
    );
}

#[test]
fn missing_uav_position() {
    has(
        &local_err(&without(LOCAL, "position = [0.0, 0.0, 0.0]")),
        &["missing field `position`", "line 7"],
    );
}

#[test]
fn missing_field_of_second_uav_points_at_its_table() {
    let s = with(
        LOCAL,
        "[[station]]",
        &format!("{}[[station]]", without(UAV2, "speed_mps = 5.0")),
    );
    has(
        &local_err(&s),
        &["missing field `speed_mps`", "line 15", "15 | [[uav]]"],
    );
}

#[test]
fn missing_station_batteries() {
    has(
        &local_err(&without(LOCAL, "batteries = 10")),
        &["missing field `batteries`", "line 15"],
    );
}

#[test]
fn missing_station_swap_time() {
    has(
        &local_err(&without(LOCAL, "swap_time_s = 60.0")),
        &["missing field `swap_time_s`", "line 15"],
    );
}

#[test]
fn unknown_key_typo() {
    let msg = geo_err(&with(GEO, "mission_current = 1", "mission_curent = 1"));
    has(
        &msg,
        &[
            "unknown field `mission_curent`",
            "mission_current",
            "line 14",
        ],
    );
}

#[test]
fn unknown_top_level_key() {
    let msg = local_err(&format!("nmae = \"x\"\n{LOCAL}"));
    has(&msg, &["unknown field `nmae`", "line 1"]);
}

#[test]
fn wrong_type() {
    let msg = local_err(&with(LOCAL, "batteries = 10", "batteries = \"ten\""));
    has(
        &msg,
        &["line 18", "invalid type: string \"ten\", expected i64"],
    );
}

#[test]
fn unknown_frame() {
    let msg = local_err(&with(LOCAL, "frame = \"local\"", "frame = \"utm\""));
    has(
        &msg,
        &["unknown variant `utm`", "`geodetic`", "`local`", "line 1"],
    );
}

// --------------------------------------------------------------- numbers

#[test]
fn nan_speed() {
    let msg = local_err(&with(LOCAL, "speed_mps = 5.0", "speed_mps = nan"));
    has(
        &msg,
        &["uav[0] (id 1).speed_mps: expected a finite number, got NaN"],
    );
}

#[test]
fn negative_speed() {
    let msg = local_err(&with(LOCAL, "speed_mps = 5.0", "speed_mps = -5.0"));
    has(
        &msg,
        &["uav[0] (id 1).speed_mps: expected a number > 0, got -5"],
    );
}

#[test]
fn zero_speed() {
    let msg = local_err(&with(LOCAL, "speed_mps = 5.0", "speed_mps = 0.0"));
    has(
        &msg,
        &["uav[0] (id 1).speed_mps: expected a number > 0, got 0"],
    );
}

#[test]
fn zero_max_flight_time() {
    let msg = local_err(&with(
        LOCAL,
        "max_flight_time_s = 1200.0",
        "max_flight_time_s = 0.0",
    ));
    has(
        &msg,
        &["uav[0] (id 1).max_flight_time_s: expected a number > 0, got 0"],
    );
}

#[test]
fn infinite_max_flight_time() {
    let msg = local_err(&with(
        LOCAL,
        "max_flight_time_s = 1200.0",
        "max_flight_time_s = inf",
    ));
    has(
        &msg,
        &["uav[0] (id 1).max_flight_time_s: expected a finite number, got inf"],
    );
}

#[test]
fn soc_above_one() {
    let msg = local_err(&with(LOCAL, "soc = 1.0", "soc = 1.5"));
    has(
        &msg,
        &["uav[0] (id 1).soc: expected a state of charge in 0..=1, got 1.5"],
    );
}

#[test]
fn soc_negative() {
    let msg = local_err(&with(LOCAL, "soc = 1.0", "soc = -0.1"));
    has(
        &msg,
        &["uav[0] (id 1).soc: expected a state of charge in 0..=1, got -0.1"],
    );
}

#[test]
fn min_soc_two() {
    let msg = local_err(&with(LOCAL, "min_soc = 0.2", "min_soc = 2"));
    // An integer where a float is expected is accepted as 2.0.
    has(
        &msg,
        &["planner.min_soc: expected a state of charge in 0..=1, got 2"],
    );
}

#[test]
fn negative_safety_margin() {
    let msg = local_err(&with(
        LOCAL,
        "safety_margin_s = 60.0",
        "safety_margin_s = -1.0",
    ));
    has(
        &msg,
        &["planner.safety_margin_s: expected a number >= 0, got -1"],
    );
}

#[test]
fn zero_max_leg_to_station() {
    let msg = local_err(&with(
        LOCAL,
        "safety_margin_s = 60.0",
        "safety_margin_s = 60.0\nmax_leg_to_station_s = 0.0",
    ));
    has(
        &msg,
        &["planner.max_leg_to_station_s: expected a number > 0, got 0"],
    );
}

#[test]
fn negative_batteries() {
    let msg = local_err(&with(LOCAL, "batteries = 10", "batteries = -1"));
    has(
        &msg,
        &["station[0] (id 201).batteries: expected a count in 0..=4294967295, got -1"],
    );
}

#[test]
fn too_many_batteries() {
    // Used to say "expected a count >= 0, got 5000000000".
    let msg = local_err(&with(LOCAL, "batteries = 10", "batteries = 5000000000"));
    has(
        &msg,
        &["station[0] (id 201).batteries: expected a count in 0..=4294967295, got 5000000000"],
    );
}

#[test]
fn negative_swap_time() {
    let msg = local_err(&with(LOCAL, "swap_time_s = 60.0", "swap_time_s = -60.0"));
    has(
        &msg,
        &["station[0] (id 201).swap_time_s: expected a number >= 0, got -60"],
    );
}

// -------------------------------------------------------------------- ids

#[test]
fn uav_id_zero() {
    let msg = local_err(&with(LOCAL, "id = 1\n", "id = 0\n"));
    has(
        &msg,
        &["uav[0].id: expected a MAVLink system id in 1..=255, got 0"],
    );
}

#[test]
fn station_id_300() {
    let msg = local_err(&with(LOCAL, "id = 201", "id = 300"));
    has(
        &msg,
        &["station[0].id: expected a MAVLink system id in 1..=255, got 300"],
    );
}

#[test]
fn duplicate_uav_ids() {
    let two = with(LOCAL, "[[station]]", &format!("{UAV2}[[station]]"));
    let msg = local_err(&with(&two, "id = 2\n", "id = 1\n"));
    has(
        &msg,
        &["uav[1] (id 1).id: duplicate id: uav[0] has id 1 too"],
    );
}

#[test]
fn duplicate_station_ids() {
    let msg = local_err(&with(&format!("{LOCAL}{STATION2}"), "id = 202", "id = 201"));
    has(
        &msg,
        &["station[1] (id 201).id: duplicate id: station[0] has id 201 too"],
    );
}

#[test]
fn uav_id_equal_to_station_id() {
    let msg = local_err(&with(
        &format!("{LOCAL}{STATION2}"),
        "id = 1\n",
        "id = 202\n",
    ));
    has(
        &msg,
        &["uav[0] (id 202).id: id 202 is also the id of station[1]"],
    );
}

// --------------------------------------------------------------- frames

#[test]
fn origin_with_frame_local() {
    let msg = local_err(&format!("origin = [49.7, 13.3, 0.0]\n{LOCAL}"));
    has(&msg, &[": origin: only allowed with frame = \"geodetic\""]);
}

#[test]
fn mission_file_with_frame_local() {
    let s = with(
        LOCAL,
        "waypoints = [[100.0, 0.0, 0.0], [100.0, 100.0, 10.0]]",
        "mission = \"m.waypoints\"",
    );
    let msg = load_err(&s, &[("m.waypoints", MISSION)]).0;
    has(
        &msg,
        &["uav[0] (id 1).mission: mission files need frame = \"geodetic\""],
    );
}

#[test]
fn geodetic_without_origin_or_stations() {
    let s = GEO
        .split("[[station]]")
        .next()
        .expect("has a station")
        .to_string();
    let msg = geo_err(&s);
    has(
        &msg,
        &[": origin: a geodetic scenario needs an origin or at least one station"],
    );
}

#[test]
fn no_uav() {
    let s =
        format!("frame = \"local\"\n[planner]\nmin_soc = 0.2\nsafety_margin_s = 60.0\n{STATION2}");
    has(
        &local_err(&s),
        &[": uav: expected at least one [[uav]] table"],
    );
}

// ------------------------------------------------------------ positions

#[test]
fn position_with_two_numbers() {
    let msg = local_err(&with(
        LOCAL,
        "position = [0.0, 0.0, 0.0]",
        "position = [0.0, 0.0]",
    ));
    has(
        &msg,
        &["uav[0] (id 1).position: expected an array of 3 numbers, got 2 numbers"],
    );
}

#[test]
fn position_lat_95() {
    let msg = geo_err(&with(GEO, "position = [49.7218265,", "position = [95.0,"));
    has(
        &msg,
        &[
            "uav[0] (id 1).position: expected [lat_deg, lon_deg, alt_m] with |lat| <= 90 and |lon| <= 180, got [95.0, 13.3645348, 0.0]",
        ],
    );
}

#[test]
fn position_lat_lon_zero() {
    let msg = geo_err(&with(
        GEO,
        "position = [49.7218265, 13.3645348, 0.0]",
        "position = [0.0, 0.0, 10.0]",
    ));
    has(
        &msg,
        &["uav[0] (id 1).position: lat = lon = 0 is not a position"],
    );
}

#[test]
fn station_position_nan() {
    let msg = local_err(&with(
        LOCAL,
        "position = [50.0, 0.0, 0.0]",
        "position = [50.0, nan, 0.0]",
    ));
    has(
        &msg,
        &["station[0] (id 201).position[1]: expected a finite number, got NaN"],
    );
}

#[test]
fn waypoint_with_two_numbers() {
    let msg = local_err(&with(LOCAL, "[100.0, 100.0, 10.0]", "[100.0, 100.0]"));
    has(
        &msg,
        &["uav[0] (id 1).waypoints[1]: expected an array of 3 numbers, got 2 numbers"],
    );
}

// ------------------------------------------------------------- missions

#[test]
fn waypoints_empty() {
    let msg = local_err(&with(
        LOCAL,
        "waypoints = [[100.0, 0.0, 0.0], [100.0, 100.0, 10.0]]",
        "waypoints = []",
    ));
    has(
        &msg,
        &["uav[0] (id 1).waypoints: expected at least one position"],
    );
}

#[test]
fn both_mission_and_waypoints() {
    let msg = geo_err(&with(
        GEO,
        "mission_current = 1",
        "waypoints = [[49.72, 13.36, 50.0]]",
    ));
    has(
        &msg,
        &["uav[0] (id 1): give exactly one of 'mission' (a file) and 'waypoints' (inline)"],
    );
}

#[test]
fn neither_mission_nor_waypoints() {
    let msg = local_err(&without(
        LOCAL,
        "waypoints = [[100.0, 0.0, 0.0], [100.0, 100.0, 10.0]]",
    ));
    has(
        &msg,
        &["uav[0] (id 1): give exactly one of 'mission' (a file) and 'waypoints' (inline)"],
    );
}

#[test]
fn mission_current_with_inline_waypoints() {
    let msg = local_err(&with(LOCAL, "soc = 1.0", "soc = 1.0\nmission_current = 0"));
    has(
        &msg,
        &["uav[0] (id 1).mission_current: only applies with 'mission', not inline 'waypoints'"],
    );
}

#[test]
fn mission_current_past_last_seq() {
    let msg = geo_err(&with(GEO, "mission_current = 1", "mission_current = 500"));
    has(
        &msg,
        &["uav[0] (id 1).mission_current: expected a mission seq in 0..=9, got 500"],
    );
}

#[test]
fn mission_current_negative() {
    let msg = geo_err(&with(GEO, "mission_current = 1", "mission_current = -1"));
    has(
        &msg,
        &["uav[0] (id 1).mission_current: expected a mission seq in 0..=9, got -1"],
    );
}

#[test]
fn mission_without_positional_items() {
    let only_do = "QGC WPL 110\n0\t1\t2\t178\t1\t5\t-1\t0\t0\t0\t0\t1\n1\t0\t2\t206\t25\t0\t1\t0\t0\t0\t0\t1\n";
    let msg = load_err(
        &GEO.replace("mission_current = 1", "mission_current = 0"),
        &[("m.waypoints", only_do)],
    )
    .0;
    has(
        &msg,
        &["uav[0] (id 1).mission: m.waypoints: the mission has no positional navigation items"],
    );
}

#[test]
fn mission_malformed_line() {
    let bad = with(
        MISSION,
        "2\t0\t3\t16\t0\t0\t0\t0\t49.7248833\t13.3643339\t50\t1",
        "2\t0\t3\t16\t0",
    );
    let (msg, dir) = load_err(GEO, &[("m.waypoints", &bad)]);
    let mission_path = Path::new(&dir).join("m.waypoints");
    has(
        &msg,
        &[&format!(
            "uav[0] (id 1).mission: {}: line 4: expected 12 fields, got 5",
            mission_path.display()
        )],
    );
}

#[test]
fn mission_bad_number() {
    let bad = with(MISSION, "49.7248833", "49,7248833");
    let (msg, dir) = load_err(GEO, &[("m.waypoints", &bad)]);
    let mission_path = Path::new(&dir).join("m.waypoints");
    has(
        &msg,
        &[
            &format!(
                "uav[0] (id 1).mission: {}: line 4, field 9",
                mission_path.display()
            ),
            "expected a number, got \"49,7248833\"",
        ],
    );
}

#[test]
fn mission_bad_header() {
    let (msg, dir) = load_err(GEO, &[("m.waypoints", "QGC WPL 120\n")]);
    let mission_path = Path::new(&dir).join("m.waypoints");
    has(
        &msg,
        &[&format!(
            "uav[0] (id 1).mission: {}: line 1: expected the header \"QGC WPL 110\", got \"QGC WPL 120\"",
            mission_path.display()
        )],
    );
}

#[test]
fn mission_file_missing() {
    let (msg, dir) = load_err(GEO, &[]);
    let mission_path = Path::new(&dir).join("m.waypoints");
    has(
        &msg,
        &[&format!(
            "uav[0] (id 1).mission: {}: cannot read: ",
            mission_path.display()
        )],
    );
}

// ------------------------------------------------------------- positive

#[test]
fn park_loads() {
    let path = shared_dir().join("scenarios/park/park.toml");
    let s = load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.name, "park");
    assert_eq!(s.uavs.len(), 7);
    assert_eq!(s.stations.len(), 6);
    assert_eq!(s.origin, Some([49.7206839, 13.3680989, 0.0]));
    for u in &s.uavs {
        assert!(u.mission.is_some(), "uav {}", u.id);
        assert!(u.route.points.len() > 1, "uav {}", u.id);
        assert_eq!(u.route.seqs[0], None);
    }
}

#[test]
fn park_paper_loads() {
    let path = shared_dir().join("scenarios/park-paper/park-paper.toml");
    let s = load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.name, "park-paper");
    assert_eq!(s.uavs.len(), 7);
    assert_eq!(s.stations.len(), 6);
    assert_eq!(s.origin, None);
    for u in &s.uavs {
        assert!(u.mission.is_none(), "uav {}", u.id);
        assert!(u.route.seqs.iter().all(Option::is_none), "uav {}", u.id);
    }
}

#[test]
fn minimal_local_defaults() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("tiny-field.toml");
    std::fs::write(&path, LOCAL).expect("write");
    let s = load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.name, "tiny-field");
    assert_eq!(s.origin, None);
    assert_eq!(s.min_soc, 0.2);
    assert_eq!(s.safety_margin_s, 60.0);
    assert_eq!(s.max_leg_to_station_s, None);
    assert_eq!(s.uavs.len(), 1);
    let u = &s.uavs[0];
    assert_eq!(
        (u.id, u.speed_mps, u.max_flight_time_s, u.soc),
        (1, 5.0, 1200.0, 1.0)
    );
    assert_eq!(u.route.points.len(), 3);
    assert_eq!(
        u.route.points[2],
        planner::model::Point::new(100.0, 100.0, 10.0)
    );
    assert_eq!(u.route.seqs, vec![None; 3]);
    let st = &s.stations[0];
    assert_eq!((st.id, st.batteries, st.swap_time_s), (201, 10, 60.0));
    assert_eq!(st.position, planner::model::Point::new(50.0, 0.0, 0.0));
}

#[test]
fn name_in_file_overrides_stem() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("tiny-field.toml");
    std::fs::write(&path, format!("name = \"other\"\n{LOCAL}")).expect("write");
    assert_eq!(load(&path).unwrap_or_else(|e| panic!("{e}")).name, "other");
}

#[test]
fn mission_current_defaults_to_zero() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("m.waypoints"), MISSION).expect("write");
    let seqs = |scenario: &str| {
        let path = dir.path().join("s.toml");
        std::fs::write(&path, scenario).expect("write");
        load(&path).unwrap_or_else(|e| panic!("{e}")).uavs[0]
            .route
            .seqs
            .clone()
    };
    // Row 0 is QGroundControl's home row, never a route point; the RTL
    // after the landing climbs there and lands at home (two points, seq 9).
    let all = vec![
        None,
        Some(1),
        Some(2),
        Some(4),
        Some(5),
        Some(7),
        Some(8),
        Some(9),
        Some(9),
    ];
    assert_eq!(seqs(&without(GEO, "mission_current = 1")), all);
    assert_eq!(
        seqs(&with(GEO, "mission_current = 1", "mission_current = 0")),
        all
    );
    assert_eq!(seqs(GEO), all);
    assert_eq!(
        seqs(&with(GEO, "mission_current = 1", "mission_current = 2")),
        [&[None], &all[2..]].concat()
    );
}

#[test]
fn geodetic_origin_defaults_to_first_station() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("m.waypoints"), MISSION).expect("write");
    let path = dir.path().join("s.toml");
    for alt in [0.0, 7.0] {
        let s = with(
            GEO,
            "position = [49.7216686, 13.3647731, 0.0]",
            &format!("position = [49.7216686, 13.3647731, {alt:?}]"),
        );
        std::fs::write(&path, s).expect("write");
        let s = load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.origin, Some([49.7216686, 13.3647731, 0.0]));
        let p = s.stations[0].position;
        assert!(
            p.x.abs() < 1e-6 && p.y.abs() < 1e-6 && (p.z - alt).abs() < 1e-6,
            "{p:?}"
        );
    }
}

//! Scenarios whose missions are QGroundControl `.plan` files: the route rule
//! picks the positional items of the flattened plan, and the planner plans
//! over them.

use std::path::Path;

use droneport_tests::shared_dir;
use planner::model::validate;
use planner::search::{Limits, solve};
use shared_types::PlanStatus;

fn scenario_with(
    dir: &Path,
    plan_file: &Path,
    home: [f64; 3],
    flight_time_s: f64,
) -> std::path::PathBuf {
    let text = format!(
        r#"
frame = "geodetic"
origin = [{lat}, {lon}, {alt}]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[uav]]
id = 1
speed_mps = 5.0
max_flight_time_s = {flight_time_s}
soc = 1.0
position = [{lat}, {lon}, 0.0]
mission = "{mission}"
[[station]]
id = 201
position = [{lat}, {lon}, 0.0]
batteries = 5
swap_time_s = 60.0
"#,
        lat = home[0],
        lon = home[1],
        alt = home[2],
        mission = plan_file.display()
    );
    let path = dir.join("qgc.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn survey_plan_file_is_flown_and_planned() {
    let dir = tempfile::tempdir().unwrap();
    let plan = shared_dir().join("fixtures/qgc/survey_ntis.plan");
    // A 3-minute battery cannot fly the whole survey: swaps are needed. The
    // origin is the plan's home, at its AMSL altitude (345 m).
    let path = scenario_with(dir.path(), &plan, [49.7264679, 13.3508748, 345.0], 180.0);
    let scn = planner::scenario::load(&path).unwrap();
    let route = &scn.uavs[0].route;
    // Take-off (seq 1) and the survey's 28 waypoints; its 9 camera-trigger
    // items (DO_SET_CAM_TRIGG_DIST at seqs 3, 5, 10, .., 38), the camera mode
    // item are not route points. The RTL (seq 39) is flown: up to 60 m above
    // home, over home, the landing at plannedHomePosition.
    assert_eq!(route.points.len(), 1 + 1 + 28 + 3);
    assert_eq!(route.seqs[1], Some(1));
    assert_eq!(route.seqs[29], Some(37));
    assert_eq!(route.seqs[30..], [Some(39); 3]);
    let home = scn.uavs[0].home;
    assert!(
        home.norm() < 1e-6,
        "plannedHomePosition is the origin: {home:?}"
    );
    assert!((route.points[31] - planner::model::Point::new(0.0, 0.0, 60.0)).norm() < 1e-6);
    assert_eq!(route.points[32], home);
    for trigger in [3, 5, 10, 15, 20, 25, 30, 35, 38] {
        assert!(
            !route.seqs.contains(&Some(trigger)),
            "seq {trigger} is a DO_ item"
        );
    }
    // Relative-altitude items fly at 50 m.
    assert!(
        (route.points[2].z - 50.0).abs() < 0.5,
        "{:?}",
        route.points[2]
    );
    let sol = solve(&scn, Limits::default());
    assert_eq!(sol.status, PlanStatus::Optimal, "{:?}", sol.reason);
    assert!(!sol.swaps[0].is_empty());
    let (violations, _) = validate(&scn, &sol.swaps);
    assert!(violations.is_empty(), "{violations:?}");
}

#[test]
fn route_rule_on_qgroundcontrols_sample() {
    let dir = tempfile::tempdir().unwrap();
    let plan = shared_dir().join("fixtures/qgc/qgroundcontrol_sample.plan");
    let path = scenario_with(dir.path(), &plan, [47.3977424, 8.545599, 488.103], 1200.0);
    let scn = planner::scenario::load(&path).unwrap();
    let seqs: Vec<u16> = scn.uavs[0].route.seqs.iter().flatten().copied().collect();
    // Items 2, 4, 6, 8, 12, 14, 15 are DO_* / camera / ROI commands in the
    // mission frame, even where they carry coordinates; the rest are takeoff,
    // waypoints and a timed loiter (seq 10).
    assert_eq!(seqs, vec![0, 1, 3, 5, 7, 9, 10, 11, 13]);
    let sol = solve(&scn, Limits::default());
    assert_eq!(sol.status, PlanStatus::Optimal);
    assert!(
        sol.swaps[0].is_empty(),
        "a short mission on a 20-minute battery"
    );
}

#[test]
fn structure_scan_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let plan = shared_dir().join("fixtures/qgc/scan_ntis.plan");
    let path = scenario_with(dir.path(), &plan, [49.7264679, 13.3508748, 345.0], 600.0);
    let err = planner::scenario::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("uav[0] (id 1).mission") && err.contains("StructureScan"),
        "{err}"
    );
}

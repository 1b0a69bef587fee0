//! The state file: round trip, atomic replacement, and the errors a bad
//! file gives.

use super::*;
use shared_types::MissionItem;
use shared_types::ipc::SwapPhase;

fn item(seq: u16, command: u16, params: [f64; 7]) -> MissionItem {
    MissionItem {
        seq,
        current: seq == 0,
        frame: 3,
        command,
        params,
        autocontinue: true,
    }
}

fn sample() -> BridgeRecord {
    let n = f64::NAN;
    let swap = UavSwapRecord {
        phase: SwapPhase::Swapping,
        plan_id: 7,
        planner_epoch: 1_700_000_000_123,
        station: 201,
        pad: [49.7205, 13.3605, 0.0],
        swap_time_s: 60.0,
        mission_seq: Some(3),
        resume_seq: 3,
        cruise_amsl_m: 430.25,
        home: Some([49.72, 13.36, 400.0]),
        soc_landed: Some(0.27),
        soc_left: Some(0.31),
        mission: MissionCopy {
            opaque_id: 0x77,
            items: vec![
                item(0, 22, [0.0, 0.0, 0.0, n, 49.72, 13.36, 30.0]),
                item(1, 16, [0.0, 0.0, 0.0, n, 49.7201, 13.3601, 30.0]),
            ],
        },
        emergency: true,
        wait_for_pack: false,
        land_floor: Some(0.31),
        survey_flown: false,
    };
    let mut uav1 = UavRecord::idle(1);
    uav1.swap = Some(swap);
    uav1.reserved_pad = Some(201);
    uav1.reserved_battery = Some(201);
    uav1.mission_started = true;
    uav1.drain_rate_per_s = Some(1.25 / 600.0);
    BridgeRecord {
        format_version: FORMAT_VERSION,
        saved_at_unix_ms: 1_700_000_000_000,
        uavs: vec![
            uav1,
            UavRecord {
                sent_down: true,
                ..UavRecord::idle(2)
            },
        ],
    }
}

/// Mission items with NaN params compare unequal: compare the JSON.
fn same(a: &BridgeRecord, b: &BridgeRecord) -> bool {
    serde_json::to_string(a).unwrap() == serde_json::to_string(b).unwrap()
}

#[test]
fn round_trip_keeps_every_field_nan_params_too() {
    let dir = tempfile::tempdir().unwrap();
    let (file, none) = StateFile::open(&dir.path().join("state")).unwrap();
    assert!(none.is_none(), "a missing file is no record");
    assert!(
        dir.path().join("state").is_dir(),
        "the directory is created"
    );
    let rec = sample();
    file.save(&rec).unwrap();
    let (_, back) = StateFile::open(&dir.path().join("state")).unwrap();
    let back = back.expect("a record");
    assert!(same(&rec, &back), "{back:#?}");
    let it = &back.uav(1).unwrap().swap.as_ref().unwrap().mission.items[0];
    assert!(it.params[3].is_nan(), "NaN param read back as NaN");
    assert_eq!(it.params[4], 49.72);
    let text = std::fs::read_to_string(file.path()).unwrap();
    assert!(text.contains("\"phase\": \"Swapping\""), "{text}");
    // Saved again with other contents: the new one replaces it.
    let mut rec2 = rec.clone();
    rec2.uavs[0].swap = None;
    file.save(&rec2).unwrap();
    let (_, back) = StateFile::open(&dir.path().join("state")).unwrap();
    assert!(same(&rec2, &back.unwrap()));
}

#[test]
fn a_leftover_temp_file_never_replaces_the_good_one() {
    let dir = tempfile::tempdir().unwrap();
    let (file, _) = StateFile::open(dir.path()).unwrap();
    file.save(&sample()).unwrap();
    // A save that crashed before its rename left a torn temp file.
    let temp = dir.path().join(file::TEMP_NAME);
    std::fs::write(&temp, "{\"format_version\": 1, \"uavs\": [").unwrap();
    let (_, back) = StateFile::open(dir.path()).unwrap();
    assert!(same(&sample(), &back.unwrap()));
    assert!(!temp.exists(), "the torn temp file is removed");
}

#[test]
fn a_failed_write_leaves_the_old_file_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (file, _) = StateFile::open(dir.path()).unwrap();
    file.save(&sample()).unwrap();
    // The temp file cannot be created (a directory is in its way: this
    // fails for root too, unlike a read-only directory).
    let temp = dir.path().join(file::TEMP_NAME);
    std::fs::create_dir(&temp).unwrap();
    let mut other = sample();
    other.uavs.clear();
    let e = file.save(&other).unwrap_err();
    assert!(matches!(e, SaveError::Write { .. }), "{e}");
    assert!(e.to_string().contains(file::TEMP_NAME), "{e}");
    std::fs::remove_dir(&temp).unwrap();
    let (_, back) = StateFile::open(dir.path()).unwrap();
    assert!(same(&sample(), &back.unwrap()), "the old record survives");
}

#[test]
fn a_read_only_directory_fails_the_save_and_keeps_the_old_file() {
    use std::os::unix::fs::PermissionsExt;
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        // Root writes into read-only directories; the test above covers it.
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (file, _) = StateFile::open(dir.path()).unwrap();
    file.save(&sample()).unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o555)).unwrap();
    let r = file.save(&BridgeRecord::new(vec![]));
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    assert!(matches!(r, Err(SaveError::Write { .. })), "{r:?}");
    let (_, back) = StateFile::open(dir.path()).unwrap();
    assert!(same(&sample(), &back.unwrap()));
}

#[test]
fn a_corrupt_file_names_the_file_and_the_position() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(FILE_NAME);
    std::fs::write(
        &path,
        "{\n  \"format_version\": 1,\n  \"uavs\": [ oops ]\n}\n",
    )
    .unwrap();
    let e = StateFile::open(dir.path()).unwrap_err();
    let LoadError::Corrupt { line, column, .. } = &e else {
        panic!("{e:?}")
    };
    assert_eq!((*line, *column), (3, 13));
    let msg = e.to_string();
    assert!(
        msg.starts_with(&format!("{}:3:13: corrupt bridge state", path.display())),
        "{msg}"
    );
    // Valid JSON of the wrong shape: the field is named, with its place.
    let mut text = serde_json::to_string_pretty(&sample()).unwrap();
    text = text.replace("\"plan_id\": 7", "\"plan_id\": \"seven\"");
    std::fs::write(&path, &text).unwrap();
    let msg = StateFile::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert!(msg.contains("invalid type: string \"seven\""), "{msg}");
    let line = text.lines().position(|l| l.contains("seven")).unwrap() + 1;
    assert!(msg.contains(&format!(":{line}:")), "line {line}: {msg}");
    // An unknown phase.
    let text = serde_json::to_string_pretty(&sample())
        .unwrap()
        .replace("\"Swapping\"", "\"Dancing\"");
    std::fs::write(&path, &text).unwrap();
    let msg = StateFile::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("unknown swap phase \"Dancing\""), "{msg}");
}

#[test]
fn another_format_version_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(FILE_NAME);
    let mut rec = sample();
    rec.format_version = FORMAT_VERSION + 1;
    // A newer layout may have fields this one does not know.
    let text = serde_json::to_string(&rec)
        .unwrap()
        .replacen('{', "{\"future_field\": 1, ", 1);
    std::fs::write(&path, text).unwrap();
    let e = StateFile::open(dir.path()).unwrap_err();
    assert!(
        matches!(&e, LoadError::Version { found: Some(v), expected, .. }
            if *v == u64::from(FORMAT_VERSION + 1) && *expected == FORMAT_VERSION),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert!(
        msg.contains(&format!("format_version {}", FORMAT_VERSION + 1)),
        "{msg}"
    );
    std::fs::write(&path, "{\"uavs\": []}").unwrap();
    let msg = StateFile::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("format_version (none)"), "{msg}");
}

#[test]
fn an_uncreatable_directory_is_a_load_error() {
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "").unwrap();
    let e = StateFile::open(&blocker.join("state")).unwrap_err();
    assert!(matches!(e, LoadError::CreateDir { .. }), "{e:?}");
    assert!(e.to_string().contains("file/state"), "{e}");
}

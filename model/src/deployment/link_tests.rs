//! `signing`, `bind` and `peer` of vehicle and station links.

use super::*;
use std::os::unix::fs::PermissionsExt;

const BASE: &str = r#"
name = "t"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[vehicle]]
sysid = 1
endpoint = "udpin:127.0.0.1:14540"
speed_mps = 5.0
max_flight_time_s = 600.0
VEHICLE
[[station]]
sysid = 201
endpoint = "udpout:127.0.0.1:14600"
position = [49.7205, 13.3605, 0.0]
swap_time_s = 60.0
STATION
"#;

/// The deployment with `vehicle` and `station` lines added, in a
/// directory holding `keys` (name, content, mode).
fn load_with(
    vehicle: &str,
    station: &str,
    keys: &[(&str, &str, u32)],
) -> (tempfile::TempDir, Result<Deployment, DeploymentError>) {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, mode) in keys {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(*mode)).unwrap();
    }
    let path = dir.path().join("deployment.toml");
    let text = BASE.replace("VEHICLE", vehicle).replace("STATION", station);
    std::fs::write(&path, text).unwrap();
    let d = Deployment::load(&path);
    (dir, d)
}

fn problems(r: Result<Deployment, DeploymentError>) -> Vec<String> {
    match r {
        Err(DeploymentError::Invalid { problems, .. }) => {
            problems.iter().map(ToString::to_string).collect()
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
}

const KEY: &str = "8f1b2c3d4e5f60718293a4b5c6d7e8f90112233445566778899aabbccddeeff0";

#[test]
fn no_signing_is_the_default_and_round_trips_unchanged() {
    let (_d, r) = load_with("", "", &[]);
    let d = r.unwrap();
    assert!(d.vehicles[0].signing.is_none() && d.stations[0].bind.is_none());
    let text = toml::to_string(&d).unwrap();
    assert!(!text.contains("signing") && !text.contains("bind") && !text.contains("peer"));
    assert!(d.signed_links().is_empty());
}

#[test]
fn a_signed_link_reads_its_key_next_to_the_file() {
    let (dir, r) = load_with(
        "peer = \"127.0.0.1:14580\"\n[vehicle.signing]\nkey_file = \"uav1.key\"\nlink_id = 4",
        "bind = \"127.0.0.1\"\n[station.signing]\nkey_file = \"keys.key\"\nlink_id = 5\nallow_mavlink1 = true",
        &[
            ("uav1.key", &format!("{KEY}\n"), 0o600),
            ("keys.key", KEY, 0o400),
        ],
    );
    let d = r.unwrap();
    let s = d.vehicles[0].signing.as_ref().unwrap();
    assert_eq!((s.link_id, s.allow_mavlink1), (4, false));
    let file = dir.path().join("deployment.toml");
    assert_eq!(s.key_file_in(&file), dir.path().join("uav1.key"));
    assert_eq!(read_key_file(&s.key_file_in(&file)).unwrap()[0], 0x8f);
    let links = d.signed_links();
    assert_eq!(
        links
            .iter()
            .map(|(f, id, _)| (f.as_str(), *id))
            .collect::<Vec<_>>(),
        [("vehicle[0]", 1), ("station[0]", 201)]
    );
    assert!(links[1].2.allow_mavlink1);
    // Written and read again: the same.
    std::fs::write(&file, toml::to_string(&d).unwrap()).unwrap();
    assert_eq!(Deployment::load(&file).unwrap(), d);
}

#[test]
fn every_bad_key_file_and_binding_is_reported_at_once() {
    let (_d, r) = load_with(
        "bind = \"127.0.0.1\"\n[vehicle.signing]\nkey_file = \"missing.key\"\nlink_id = 1",
        "bind = \"localhost\"\npeer = \"1.2.3.4:5\"\n[station.signing]\nkey_file = \"open.key\"\nlink_id = 2",
        &[("open.key", KEY, 0o644)],
    );
    let got = problems(r);
    assert_eq!(got.len(), 5, "{got:#?}");
    assert!(
        got[0].starts_with("vehicle[0].bind: expected only on a udpout link"),
        "{got:#?}"
    );
    assert!(got[1].starts_with("station[0].bind: expected an IP address, got \"localhost\""));
    assert!(got[2].starts_with("station[0].peer: expected only on a udpin link"));
    assert!(
        got[3].starts_with("vehicle[0].signing.key_file: cannot read")
            && got[3].contains("missing.key"),
        "{got:#?}"
    );
    assert!(
        got[4].starts_with("station[0].signing.key_file: expected a key file only its owner")
            && got[4].contains("open.key"),
        "{got:#?}"
    );
    let (_d, r) = load_with(
        "peer = \"nonsense\"\n[vehicle.signing]\nkey_file = \"short.key\"\nlink_id = 1",
        "",
        &[("short.key", "abcd", 0o600)],
    );
    let got = problems(r);
    assert_eq!(got.len(), 2, "{got:#?}");
    assert!(got[0].starts_with("vehicle[0].peer: expected IP:PORT, got \"nonsense\""));
    assert!(got[1].contains("expected 64 hex digits") && got[1].contains("got 4 characters"));
    // The error names the deployment file on every line.
    let (_d, r) = load_with("[vehicle.signing]\nlink_id = 1", "", &[]);
    let e = r.unwrap_err().to_string();
    assert!(e.contains("key_file"), "{e}");
}

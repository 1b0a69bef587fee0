//! The bridge refuses an invalid deployment before it opens any link:
//! every problem on stderr, a non-zero exit, nothing flown.

use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn invalid_deployment_is_refused_with_every_problem() {
    let committed =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/deployment.toml");
    let text = std::fs::read_to_string(committed).unwrap();
    let broken = text
        .replacen("min_soc = 0.2", "min_soc = nan", 1)
        .replacen("sysid = 2\n", "sysid = 1\n", 1)
        .replacen("udpout:127.0.0.1:14601", "udpout:127.0.0.1:70000", 1);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.toml");
    std::fs::write(&path, broken).unwrap();
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("--config")
        .arg(&path)
        .args(["--iox-root"])
        .arg(dir.path().join("iox"))
        .args(["--iox-prefix", "bridgerefuse", "--duration-s", "30"])
        .env("RUST_LOG", "info")
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run the bridge");
    assert!(!out.status.success(), "the bridge accepted it");
    assert!(started.elapsed() < Duration::from_secs(20), "it ran");
    let err = String::from_utf8_lossy(&out.stderr);
    for expected in [
        "broken.toml: planner.min_soc: expected a fraction in (0, 1), got NaN",
        "broken.toml: station[1].endpoint: expected a port in 1..=65535",
        "broken.toml: vehicle[1].sysid: expected a system id of its own, got 1",
    ] {
        assert!(err.contains(expected), "{expected:?} not in\n{err}");
    }
    assert!(!err.contains("link open"), "a link was opened:\n{err}");
}

/// A state file it cannot read stops the bridge before any link opens,
/// naming the file and the position; `--discard-state` starts afresh.
#[test]
fn unreadable_state_file_is_refused_unless_discarded() {
    let committed =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/deployment.toml");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("site.toml");
    // Ports of its own: the --discard-state run opens its links.
    let text = std::fs::read_to_string(committed).unwrap();
    std::fs::write(&path, text.replace("127.0.0.1:14", "127.0.0.1:37")).unwrap();
    let state = dir.path().join("bridge-state");
    std::fs::create_dir_all(&state).unwrap();
    std::fs::write(
        state.join("bridge-state.json"),
        "{\"format_version\": 1,\n  oops",
    )
    .unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_bridge"))
            .arg("--config")
            .arg(&path)
            .arg("--iox-root")
            .arg(dir.path().join("iox"))
            .args(["--iox-prefix", "bridgestate", "--duration-s", "0.3"])
            .args(extra)
            .env("RUST_LOG", "info")
            .env("RUST_BACKTRACE", "0")
            .output()
            .expect("run the bridge")
    };
    let out = run(&[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "it started:\n{err}");
    assert!(
        err.contains("bridge-state.json:2:3: corrupt bridge state"),
        "{err}"
    );
    assert!(err.contains("--discard-state"), "{err}");
    assert!(!err.contains("link open"), "a link was opened:\n{err}");
    let out = run(&["--discard-state"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("previous execution state is ignored"), "{err}");
}

/// Bad key files stop the bridge before any link opens, each named with
/// its field and path, together with the other problems.
#[test]
fn bad_key_files_are_refused_naming_field_and_file() {
    use std::os::unix::fs::PermissionsExt;
    let committed =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/deployment.toml");
    let dir = tempfile::tempdir().unwrap();
    let open_key = dir.path().join("open.key");
    std::fs::write(&open_key, "ab".repeat(32)).unwrap();
    std::fs::set_permissions(&open_key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let signing = |file: &str, after: &str| {
        format!("{after}\n[vehicle.signing]\nkey_file = \"{file}\"\nlink_id = 1\n")
    };
    let text = std::fs::read_to_string(committed).unwrap();
    // Vehicle 1: a missing key file; vehicle 2: one others may read.
    let mut parts: Vec<String> = text.split("[[vehicle]]").map(str::to_string).collect();
    parts[1] = signing("keys/none.key", parts[1].trim_end());
    parts[2] = signing("open.key", parts[2].trim_end());
    let broken = parts
        .join("[[vehicle]]")
        .replacen("min_soc = 0.2", "min_soc = nan", 1);
    let path = dir.path().join("signed.toml");
    std::fs::write(&path, broken).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("--config")
        .arg(&path)
        .args(["--iox-root"])
        .arg(dir.path().join("iox"))
        .args(["--iox-prefix", "bridgekeys", "--duration-s", "5"])
        .env("RUST_LOG", "info")
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run the bridge");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the bridge accepted it:\n{err}");
    for expected in [
        "signed.toml: planner.min_soc: expected a fraction",
        "signed.toml: vehicle[0].signing.key_file: cannot read",
        "keys/none.key",
        "signed.toml: vehicle[1].signing.key_file: expected a key file only its owner may read (chmod 600), got mode 0644",
    ] {
        assert!(err.contains(expected), "{expected:?} not in\n{err}");
    }
    assert!(!err.contains("link open"), "a link was opened:\n{err}");
}

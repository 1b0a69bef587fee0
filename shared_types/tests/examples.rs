//! The crate's examples run as a third party would run them: `fake_bridge`
//! publishes, `monitor` (a separate process) logs what it receives, both in
//! an isolated iceoryx2 domain. `cargo test` builds the examples beside the
//! test executables (`target/<profile>/examples/`).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>/deps/<test>");
    let bin = profile
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} not built: cargo test builds the examples",
        bin.display()
    );
    bin
}

/// Kills the child on drop, so a failed assertion leaves no process.
struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn monitor_logs_what_fake_bridge_publishes() {
    let dir = tempfile::tempdir().unwrap();
    let root = format!("{}/", dir.path().display());
    let iox_prefix = format!("dpt_ex_{}_", std::process::id());
    let run = |name: &str, args: &[&str]| {
        Command::new(example(name))
            .args(args)
            .env("DRONEPORT_IOX_ROOT", &root)
            .env("DRONEPORT_IOX_PREFIX", &iox_prefix)
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start {name}: {e}"))
    };
    let mut monitor = Kill(run("monitor", &["site-x/"]));
    let bridge = run("fake_bridge", &["site-x/", "3"]);
    let out = bridge.wait_with_output().unwrap();
    let bridge_log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "fake_bridge failed:\n{bridge_log}");
    assert!(bridge_log.contains("done"), "{bridge_log}");

    // SIGTERM: the monitor's node sees it and the waitset returns.
    let pid = monitor.0.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(killed.success());
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = monitor.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "monitor did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut log = String::new();
    use std::io::Read;
    monitor
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut log)
        .unwrap();
    assert!(status.success(), "monitor exit {status:?}:\n{log}");
    assert!(log.contains("monitoring site-x/v3/"), "{log}");
    for what in [
        "sysid=1",
        "sysid=2",
        "vehicle",
        "charged=3",
        "station",
        "status=\"optimal\"",
        "plan",
        "phase=Some(WaitPk)",
        "phase=Some(ToStation)",
        "swap",
    ] {
        assert!(log.contains(what), "monitor never logged {what:?}:\n{log}");
    }
    assert!(!log.contains("ERROR"), "{log}");
    // Both processes are gone: remove the domain's management segment, as
    // the other iceoryx2 tests do, so no shared memory is left behind.
    let cfg = shared_types::ipc::domain_config(Some(&root), Some(&iox_prefix)).unwrap();
    // SAFETY: the prefix is unique to this test process, and every node of
    // the domain belonged to the two children, which have exited.
    let _ = unsafe {
        iceoryx2::testing::remove_global_mgmt_segment::<iceoryx2::service::ipc::Service>(&cfg)
    };
}

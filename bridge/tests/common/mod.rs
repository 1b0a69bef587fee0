//! What the bridge's end-to-end tests share: child processes that are
//! stopped however a test ends, and the simulator binary to fly against.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Kills (SIGTERM, then SIGKILL) a child process when dropped, so that a
/// failing assertion leaves nothing running.
pub struct ChildGuard {
    name: &'static str,
    child: Option<Child>,
}

impl ChildGuard {
    pub fn spawn(name: &'static str, cmd: &mut Command) -> Self {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        ChildGuard {
            name,
            child: Some(child),
        }
    }

    pub fn assert_running(&mut self) {
        let c = self.child.as_mut().expect("running");
        if let Some(status) = c.try_wait().unwrap() {
            panic!("{} exited early: {status}", self.name);
        }
    }

    /// SIGTERM and wait up to `timeout`; returns whether it exited cleanly.
    pub fn terminate(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let mut c = self.child.take()?;
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(c.id().to_string())
            .status();
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(status)) = c.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
        None
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.terminate(Duration::from_secs(3));
    }
}

/// The simulator binary, built (a no-op when up to date) into the target
/// dir of our own binary, beside it.
pub fn simulator_binary() -> PathBuf {
    let bridge = PathBuf::from(env!("CARGO_BIN_EXE_bridge"));
    let dir = bridge.parent().expect("profile dir");
    let sim = dir.join(format!("droneport-sim{}", std::env::consts::EXE_SUFFIX));
    let mut cmd = Command::new(env!("CARGO"));
    cmd.args([
        "build",
        "--quiet",
        "-p",
        "simulator",
        "--bin",
        "droneport-sim",
    ]);
    if let Some(target_dir) = dir.parent() {
        cmd.arg("--target-dir").arg(target_dir);
    }
    if !cfg!(debug_assertions) {
        cmd.arg("--release");
    }
    let status = cmd
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("cargo build");
    assert!(status.success(), "building droneport-sim failed");
    assert!(sim.exists(), "{} missing", sim.display());
    sim
}

/// The isolated iceoryx2 domain at `iox_root` with `iox_prefix`, the one
/// the bridge under test is started in.
pub fn test_domain(iox_root: &Path, iox_prefix: &str) -> iceoryx2::config::Config {
    shared_types::ipc::domain_config(Some(&format!("{}/", iox_root.display())), Some(iox_prefix))
        .unwrap()
}

/// The test's own node in that domain; signals stay with the harness.
pub fn test_node(
    cfg: &iceoryx2::config::Config,
) -> iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service> {
    use iceoryx2::prelude::*;
    NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

/// The Python that has `mavsdk` and `pymavlink`: `$DRONEPORT_PYTHON`, else
/// `<repo>/.venv/bin/python` (`scripts/test.sh` installs
/// `tests/requirements.txt` there).
#[allow(dead_code)] // the Python peer tests only
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("DRONEPORT_PYTHON") {
        let p = PathBuf::from(p);
        assert!(
            p.exists(),
            "DRONEPORT_PYTHON={} does not exist; point it at a Python with \
             mavsdk 4 and pymavlink (pip install -r tests/requirements.txt)",
            p.display()
        );
        return p;
    }
    let venv = repo().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "no Python for the MAVSDK peer: set DRONEPORT_PYTHON, or create {} with \
         `python3 -m venv .venv && .venv/bin/pip install -r tests/requirements.txt` \
         (scripts/test.sh does this)",
        venv.display()
    );
    venv
}

/// The workspace root.
#[allow(dead_code)] // the Python peer tests only
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

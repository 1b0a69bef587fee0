//! Helpers for the end-to-end tests in `tests/tests/`: where the shared data
//! and the `planner` binary are, and running the independent checker.

pub mod pair;

/// Whether a UAV standing disarmed `off_m` from a station's pad (not on
/// it), whose last reason from the bridge is `reason`, waits at that
/// station: landed where it held for the pad, within a hop of it
/// (`droneport_model::live::HOP_RADIUS_M`), to be hopped onto it by the
/// bridge once it frees. A pad takes one UAV; the next one waits there.
/// What the fault tests and the campaign accept besides a completed
/// mission and a UAV on a pad.
pub fn waits_by_pad(off_m: f64, reason: &str) -> bool {
    off_m <= droneport_model::live::HOP_RADIUS_M && reason.contains("to hop on once free")
}

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The shared folder: `$DRONEPORT_SHARED`, else `../shared` beside the repo.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("DRONEPORT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

/// Every scenario file under `shared/scenarios/*/`.
pub fn shared_scenarios() -> Vec<PathBuf> {
    let root = shared_dir().join("scenarios");
    let mut out = Vec::new();
    let dirs = std::fs::read_dir(&root).unwrap_or_else(|e| panic!("{}: {e}", root.display()));
    for d in dirs.flatten() {
        if let Ok(files) = std::fs::read_dir(d.path()) {
            for f in files.flatten() {
                if f.path().extension().is_some_and(|x| x == "toml") {
                    out.push(f.path());
                }
            }
        }
    }
    out.sort();
    out
}

/// The workspace's `planner` binary, built by `cargo test --workspace`
/// beside this test executable.
pub fn planner_bin() -> PathBuf {
    workspace_bin("planner")
}

/// The simulator, `droneport-sim`, built like [`planner_bin`].
pub fn simulator_bin() -> PathBuf {
    workspace_bin("droneport-sim")
}

fn workspace_bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let bin = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} not built: run the tests with `cargo test --workspace`",
        bin.display()
    );
    bin
}

/// The venv's Python with the third-party peers of `tests/requirements.txt`
/// (iceoryx2, pymavlink, mavsdk; scripts/test.sh installs them):
/// `$DRONEPORT_PYTHON`, else `.venv/bin/python` at the repository root.
pub fn venv_python() -> PathBuf {
    if let Some(p) = std::env::var_os("DRONEPORT_PYTHON") {
        return p.into();
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        p.exists(),
        "{} not found: run the tests with scripts/test.sh, which installs the venv \
         from tests/requirements.txt",
        p.display()
    );
    p
}

/// Run `planner ARGS...`.
pub fn planner(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(planner_bin())
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run planner")
}

/// Run `check_plan.py SCENARIO PLAN`: (exit code, stdout).
pub fn check_plan(scenario: &Path, plan: &Path) -> (i32, String) {
    let script = shared_dir().join("tools/check_plan.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(scenario)
        .arg(plan)
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", script.display()));
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

/// Python 3.11+ (the checker needs tomllib): `$PYTHON`, else `python3`.
pub fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

/// A child process that is stopped however the test ends: SIGTERM first,
/// so that it removes its shared memory, then SIGKILL after 3 s.
pub struct Reap(pub std::process::Child);

impl Drop for Reap {
    fn drop(&mut self) {
        let pid = self.0.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let until = std::time::Instant::now() + std::time::Duration::from_secs(3);
        while std::time::Instant::now() < until {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

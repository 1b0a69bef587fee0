//! A third-party Python process (PyPI `iceoryx2`, the ctypes layout of the
//! contract) receives the vehicle states this test publishes, and refuses a
//! sample of another schema version.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use droneport_tests::{Reap, venv_python};
use iceoryx2::prelude::*;
use shared_types::ipc::*;

#[test]
fn python_subscriber_reads_vehicle_states() {
    let dir = tempfile::tempdir().unwrap();
    let root = format!("{}/", dir.path().display());
    let prefix = format!("dpt_py_{}_", std::process::id());
    let cfg = domain_config(Some(&root), Some(&prefix)).unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/python/watch_vehicles.py");
    let output = {
        let node = NodeBuilder::new()
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let names = ServiceNames::default();
        let publisher = state_publisher(&vehicle_state_service(&node, &names).unwrap()).unwrap();
        let child = Command::new(venv_python())
            .arg(&script)
            .args([
                "--iox-root",
                &root,
                "--iox-prefix",
                &prefix,
                "--count",
                "5",
                "--timeout",
                "20",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the Python subscriber");
        let mut reap = Reap(child);
        let deadline = Instant::now() + Duration::from_secs(25);
        let mut n = 0u64;
        loop {
            assert!(
                Instant::now() < deadline,
                "the Python subscriber did not finish"
            );
            // Every other sample has a future schema, which the script must refuse.
            let mut s = VehicleState::unknown(9);
            s.schema_version = if n.is_multiple_of(2) {
                VehicleState::SCHEMA_VERSION + 1
            } else {
                VehicleState::SCHEMA_VERSION
            };
            s.soc = 0.5 + 0.01 * n as f32;
            s.lat_deg = 49.72;
            s.lon_deg = 13.36;
            s.rel_alt_m = 50.0;
            s.mission_seq = n as u16;
            s.mission_count = 40;
            s.state_version = n;
            publisher.send_copy(s).unwrap();
            n += 1;
            std::thread::sleep(Duration::from_millis(50));
            if reap.0.try_wait().unwrap().is_some() {
                break;
            }
        }
        let child = std::mem::replace(&mut reap.0, Command::new("true").spawn().unwrap());
        child.wait_with_output().unwrap()
    };
    // SAFETY: the prefix is this test's own and every node of it is gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 5, "{stdout}");
    for line in &lines {
        // Only the odd samples carry the contract's schema.
        let item: u64 = line
            .split(" item ")
            .nth(1)
            .and_then(|x| x.split('/').next())
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(item % 2, 1, "{stdout}");
        let soc = 0.5 + 0.01 * item as f64;
        assert!(
            line.starts_with(&format!(
                "uav 9 soc {soc:.3} item {item}/40 lat 49.7200000 lon 13.3600000 rel_alt 50.0"
            )),
            "{line}"
        );
    }
    let refused = format!(
        "refused: schema version {}",
        VehicleState::SCHEMA_VERSION + 1
    );
    assert!(stderr.contains(&refused), "{stderr}");
}

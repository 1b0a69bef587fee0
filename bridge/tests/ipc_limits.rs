//! The real `bridge` binary meets services that another process created
//! first: with other limits than the contract's it stops before anything
//! is commanded, naming the service and what differs; with a publisher of
//! its own services already there, naming who holds the slot.

use std::process::Command;

use droneport_model::deployment::Deployment;
use iceoryx2::prelude::*;
use shared_types::ipc::*;

#[allow(dead_code)] // the simulator helpers are for the other tests
mod common;
use common::{test_domain, test_node};

/// A deployment of the built-in survey on ports of this test process.
fn deployment(dir: &std::path::Path, offset: u16) -> std::path::PathBuf {
    let scenario = droneport_model::survey::builtin_survey().unwrap();
    let base = 30000 + (std::process::id() % 1000) as u16 * 20 + offset;
    let d = Deployment::for_scenario(&scenario, base, base + 5).unwrap();
    let path = dir.join("deployment.toml");
    std::fs::write(&path, toml::to_string(&d).unwrap()).unwrap();
    path
}

fn run_bridge(config: &std::path::Path, root: &std::path::Path, prefix: &str) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("--config")
        .arg(config)
        .arg("--iox-root")
        .arg(root)
        .args(["--iox-prefix", prefix, "--duration-s", "20", "--no-execute"])
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .output()
        .expect("run the bridge");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_plan_service_created_first_with_more_publishers_stops_the_bridge_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = deployment(dir.path(), 0);
    let root = dir.path().join("iox");
    std::fs::create_dir_all(&root).unwrap();
    let prefix = format!("dplim_{}_", std::process::id());
    let cfg = test_domain(&root, &prefix);
    {
        let rogue = test_node(&cfg);
        let names = ServiceNames::default();
        let _pre = rogue
            .service_builder(names.plan())
            .publish_subscribe::<[u8]>()
            .history_size(PLAN_QOS.history_size)
            .subscriber_max_buffer_size(PLAN_QOS.subscriber_max_buffer_size)
            .max_publishers(4)
            .max_subscribers(PLAN_QOS.max_subscribers)
            .max_nodes(PLAN_QOS.max_nodes)
            .create()
            .unwrap();
        let (ok, err) = run_bridge(&config, &root, &prefix);
        assert!(
            !ok,
            "the bridge ran beside a plan service with 4 publisher slots:\n{err}"
        );
        assert!(
            err.contains("\"droneport/v3/plan\"") && err.contains("max_publishers 4 (contract 1)"),
            "the error names the service and the limit:\n{err}"
        );
        assert!(!err.contains("bridge running"), "{err}");
    }
    // SAFETY: the prefix is unique to this test process; its nodes are gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
}

#[test]
fn a_vehicle_state_publisher_already_there_stops_the_bridge_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = deployment(dir.path(), 10);
    let root = dir.path().join("iox");
    std::fs::create_dir_all(&root).unwrap();
    let prefix = format!("dpocc_{}_", std::process::id());
    let cfg = test_domain(&root, &prefix);
    {
        let rogue = test_node(&cfg);
        let names = ServiceNames::default();
        let _rogue_pub = state_publisher(&vehicle_state_service(&rogue, &names).unwrap()).unwrap();
        let (ok, err) = run_bridge(&config, &root, &prefix);
        assert!(
            !ok,
            "the bridge ran beside another vehicle state publisher:\n{err}"
        );
        let pid = format!("pid {}", std::process::id());
        assert!(
            err.contains("droneport/v3/vehicle_state") && err.contains(&pid),
            "the error names the service and the process holding it:\n{err}"
        );
    }
    // SAFETY: as above.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
}

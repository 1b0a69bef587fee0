//! Who may write on the contract's services, over real iceoryx2 shared
//! memory: one publisher per service, a service created first with other
//! limits refused by name, a killed publisher's slot taken by its
//! successor, a second sender refused by the subscriber's pin, and the
//! domain's files owner-only. Every test has its own iceoryx2 domain.

use std::os::unix::fs::MetadataExt;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use shared_types::ipc::*;

/// An isolated domain (unique root path and prefix); removes its global
/// management segment when dropped (after its nodes).
struct Domain {
    cfg: Config,
    dir: Option<tempfile::TempDir>,
}

impl Domain {
    fn new(test: &str) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let prefix = format!("dpa_{test}_{}_", std::process::id());
        let cfg = domain_config(Some(&dir.path().display().to_string()), Some(&prefix)).unwrap();
        Self {
            cfg,
            dir: Some(dir),
        }
    }

    /// The domain of the parent process (`spec()` there).
    fn join(spec: &str) -> Self {
        let (root, prefix) = spec.split_once('\n').expect("root\\nprefix");
        let cfg = domain_config(Some(root), Some(prefix)).unwrap();
        Self { cfg, dir: None }
    }

    fn spec(&self) -> String {
        format!(
            "{}\n{}",
            self.cfg.global.root_path(),
            self.cfg.global.prefix
        )
    }

    fn node(&self) -> Node<ipc::Service> {
        node_of(&self.cfg)
    }
}

fn node_of(cfg: &Config) -> Node<ipc::Service> {
    NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

impl Drop for Domain {
    fn drop(&mut self) {
        if self.dir.is_some() {
            // SAFETY: the prefix is unique to this test and process, and
            // its nodes are gone.
            let _ =
                unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.cfg) };
        }
    }
}

#[test]
fn every_service_has_one_publisher_and_a_second_is_refused_naming_the_holder() {
    let domain = Domain::new("onepub");
    let names = ServiceNames::default();
    let (bridge, rogue) = (domain.node(), domain.node());
    let svc = vehicle_state_service(&bridge, &names).unwrap();
    let _bridge_pub = state_publisher(&svc).unwrap();
    let e = state_publisher(&vehicle_state_service(&rogue, &names).unwrap())
        .expect_err("a second publisher must be refused");
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            ServiceError::Publisher {
                source:
                    iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers,
                ..
            }
        ),
        "{msg}"
    );
    let pid = std::process::id().to_string();
    assert!(
        msg.contains("droneport/v3/vehicle_state")
            && msg.contains(&format!("{:x}", bridge.id().value()))
            && msg.contains(&format!("pid {pid}")),
        "names the service and the holder: {msg}"
    );
    // Each of the others too.
    for (what, one, two) in [
        (
            "station_state",
            station_state_service(&bridge, &names).and_then(|s| state_publisher(&s).map(drop)),
            station_state_service(&rogue, &names).and_then(|s| state_publisher(&s).map(drop)),
        ),
        (
            "swap_status",
            swap_status_service(&bridge, &names).and_then(|s| state_publisher(&s).map(drop)),
            swap_status_service(&rogue, &names).and_then(|s| state_publisher(&s).map(drop)),
        ),
    ] {
        // The first publisher was dropped at once: its slot is free again.
        assert!(one.is_ok() && two.is_ok(), "{what}: a freed slot is free");
    }
    let plans = plan_service(&bridge, &names).unwrap();
    let _planner = message_publisher(&plans, &PLAN_QOS).unwrap();
    let e = message_publisher(&plan_service(&rogue, &names).unwrap(), &PLAN_QOS)
        .expect_err("a second plan publisher must be refused");
    assert!(e.to_string().contains("droneport/v3/plan"), "{e}");
    let missions = mission_service(&bridge, &names).unwrap();
    let _m = message_publisher(&missions, &MISSION_QOS).unwrap();
    assert!(message_publisher(&mission_service(&rogue, &names).unwrap(), &MISSION_QOS).is_err());
}

#[test]
fn a_service_created_first_with_more_publishers_is_refused_naming_the_limit() {
    let domain = Domain::new("morepub");
    let names = ServiceNames::default();
    let rogue = domain.node();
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
    let bridge = domain.node();
    let e = plan_service(&bridge, &names).expect_err("must be refused");
    let msg = e.to_string();
    assert!(matches!(e, ServiceError::Limits { .. }), "{msg}");
    assert!(
        msg.contains("\"droneport/v3/plan\"") && msg.contains("max_publishers 4 (contract 1)"),
        "{msg}"
    );
    // Exactly the contract's limits open fine.
    let _ok = vehicle_state_service(&bridge, &names).unwrap();
    assert!(vehicle_state_service(&rogue, &names).is_ok());
}

#[test]
fn a_service_created_first_with_smaller_limits_is_refused_naming_what_differs() {
    let domain = Domain::new("smaller");
    let names = ServiceNames::default();
    let rogue = domain.node();
    let _pre = rogue
        .service_builder(names.station_state())
        .publish_subscribe::<StationState>()
        .max_subscribers(2)
        .create()
        .unwrap();
    let _ev = rogue
        .service_builder(names.vehicle_state())
        .event()
        .max_notifiers(64)
        .create()
        .unwrap();
    let planner = domain.node();
    let e = station_state_service(&planner, &names).expect_err("must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("droneport/v3/station_state")
            && msg.contains("fewer subscribers than the contract's 16"),
        "{msg}"
    );
    let e = event_service(&planner, names.vehicle_state()).expect_err("must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("droneport/v3/vehicle_state")
            && msg.contains("(event)")
            && msg.contains("max_notifiers 64 (contract 4)"),
        "{msg}"
    );
}

/// Set in the child process of `a_killed_publishers_slot_is_taken_by_its_successor`.
const CHILD_ENV: &str = "DPA_IPC_TEST_CHILD_DOMAIN";

/// The killed publisher of `a_killed_publishers_slot_is_taken_by_its_successor`;
/// does nothing unless that test spawned this process.
#[test]
fn killed_publisher_child_role() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let domain = Domain::join(&spec);
    let node = domain.node();
    let names = ServiceNames::default();
    let publisher = state_publisher(&vehicle_state_service(&node, &names).unwrap()).unwrap();
    let wake = event_service(&node, names.vehicle_state())
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    publisher.send_copy(VehicleState::unknown(1)).unwrap();
    wake.notify().unwrap();
    // Until killed.
    std::thread::sleep(Duration::from_secs(60));
}

/// A publisher process is SIGKILLed (as the fault tests kill the bridge):
/// its port stays registered until someone cleans up. With iceoryx2's own
/// clean-ups on node creation and service open turned off, the successor's
/// `state_publisher` cleans up the dead node itself and takes the one slot;
/// the subscriber's pin believes the successor once the first is dead, and
/// refused nobody while it lived.
#[test]
fn a_killed_publishers_slot_is_taken_by_its_successor() {
    if std::env::var_os(CHILD_ENV).is_some() {
        return;
    }
    let mut domain = Domain::new("killed");
    domain.cfg.global.node.cleanup_dead_nodes_on_creation = false;
    domain.cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    domain.cfg.global.service.cleanup_dead_nodes_on_open = false;
    let names = ServiceNames::default();
    let planner = domain.node();
    let svc = vehicle_state_service(&planner, &names).unwrap();
    let sub = subscriber(&svc, &VEHICLE_STATE_QOS).unwrap();
    let wake = event_service(&planner, names.vehicle_state())
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "killed_publisher_child_role", "--test-threads=1"])
        .env(CHILD_ENV, domain.spec())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let n = wake.timed_wait(|_| {}, Duration::from_secs(20)).unwrap();
    assert!(n > 0, "no wake-up from the child");
    let mut pin = SenderPin::default();
    let alive = |n| node_is_alive::<ipc::Service>(&domain.cfg, n);
    let mut got = Vec::new();
    drain_state_from(
        &sub,
        |o| pin.admit(o.node, alive).admitted(),
        |v| got.push(v.sysid),
    );
    assert_eq!(got, [1], "the first sender is believed");
    let first = pin.pinned().unwrap();
    assert_ne!(first, planner.id().value());

    // While it lives, its slot is its own.
    let successor = domain.node();
    let svc2 = vehicle_state_service(&successor, &names).unwrap();
    let e = state_publisher(&svc2).expect_err("the slot is taken");
    assert!(
        e.to_string().contains(&format!("pid {}", child.id())),
        "names the holder: {e}"
    );

    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!node_is_alive::<ipc::Service>(&domain.cfg, first));
    let publisher = state_publisher(&svc2).expect("the dead node's slot is taken over");
    let mut s = VehicleState::unknown(2);
    s.state_version = 7;
    publisher.send_copy(s).unwrap();
    let mut got = Vec::new();
    let mut decisions = Vec::new();
    drain_state_from(
        &sub,
        |o| {
            let a = pin.admit(o.node, alive);
            decisions.push(a);
            a.admitted()
        },
        |v| got.push(v.sysid),
    );
    assert_eq!(got, [2]);
    assert_eq!(decisions, [Admission::Replaced { was: first }]);
    assert_eq!(pin.pinned(), Some(successor.id().value()));
    assert_eq!(pin.refusals(), 0);
}

/// A second sender on a service whose limits were loosened (not the
/// contract's: created by hand with two publisher slots) is refused by the
/// pin while the first lives, and believed once the first is gone.
#[test]
fn the_pin_refuses_a_second_sender_while_the_first_lives() {
    let domain = Domain::new("pin");
    let name = ServiceName::new("loose/vehicle_state").unwrap();
    let open = |node: &Node<ipc::Service>| {
        node.service_builder(&name)
            .publish_subscribe::<VehicleState>()
            .max_publishers(2)
            .history_size(0)
            .open_or_create()
            .unwrap()
    };
    let planner = domain.node();
    let sub = open(&planner).subscriber_builder().create().unwrap();
    let bridge = domain.node();
    let rogue = domain.node();
    let bridge_svc = open(&bridge);
    let bridge_pub = bridge_svc.publisher_builder().create().unwrap();
    let rogue_svc = open(&rogue);
    let rogue_pub = rogue_svc.publisher_builder().create().unwrap();
    let alive = |n| node_is_alive::<ipc::Service>(&domain.cfg, n);
    let mut pin = SenderPin::default();
    let take = |pin: &mut SenderPin| {
        let mut got = Vec::new();
        drain_state_from(
            &sub,
            |o| pin.admit(o.node, alive).admitted(),
            |v: VehicleState| got.push(v.sysid),
        );
        got
    };
    bridge_pub.send_copy(VehicleState::unknown(1)).unwrap();
    assert_eq!(take(&mut pin), [1]);
    let mut forged = VehicleState::unknown(1);
    forged.state_version = u64::MAX;
    rogue_pub.send_copy(forged).unwrap();
    bridge_pub.send_copy(VehicleState::unknown(2)).unwrap();
    assert_eq!(take(&mut pin), [2], "the rogue's sample is dropped");
    assert_eq!(pin.refusals(), 1);
    assert_eq!(pin.pinned(), Some(bridge.id().value()));
    drop(bridge_pub);
    drop(bridge_svc);
    drop(bridge);
    rogue_pub.send_copy(VehicleState::unknown(3)).unwrap();
    assert_eq!(take(&mut pin), [3], "the first sender is gone");
    assert_eq!(pin.pinned(), Some(rogue.id().value()));
}

/// Every file and directory of the domain (root path and shared memory),
/// once `restrict_to_owner` ran, with its mode.
fn domain_files(cfg: &Config) -> Vec<(std::path::PathBuf, u32)> {
    fn walk(dir: &std::path::Path, out: &mut Vec<(std::path::PathBuf, u32)>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        out.push((dir.into(), std::fs::metadata(dir).unwrap().mode()));
        for e in rd.flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                walk(&p, out);
            } else if let Ok(m) = std::fs::symlink_metadata(&p) {
                out.push((p, m.mode()));
            }
        }
    }
    let mut out = Vec::new();
    walk(
        std::path::Path::new(&cfg.global.root_path().to_string()),
        &mut out,
    );
    for f in shm_files(cfg).unwrap() {
        let mode = std::fs::metadata(&f).unwrap().mode();
        out.push((f, mode));
    }
    out
}

#[test]
fn the_domains_files_are_owner_only() {
    let domain = Domain::new("owner");
    let names = ServiceNames::default();
    let node = domain.node();
    let _v = state_publisher(&vehicle_state_service(&node, &names).unwrap()).unwrap();
    let _p = message_publisher(&plan_service(&node, &names).unwrap(), &PLAN_QOS).unwrap();
    let _e = event_service(&node, names.plan())
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();
    let before = domain_files(&domain.cfg);
    let mgmt = before
        .iter()
        .find(|(p, _)| p.to_string_lossy().ends_with(".global_mgmt"))
        .expect("the domain has a global management segment");
    assert_eq!(
        mgmt.1 & 0o777,
        0o666,
        "iceoryx2 makes it writable by all (else this test shows nothing)"
    );
    let done = restrict_to_owner(&domain.cfg).unwrap();
    assert!(done.changed.contains(&mgmt.0), "{done:?}");
    let after = domain_files(&domain.cfg);
    assert!(after.len() >= 5, "{after:?}");
    let open: Vec<_> = after.iter().filter(|(_, m)| m & 0o077 != 0).collect();
    assert!(open.is_empty(), "group or other bits left: {open:?}");
    // A second process of the same user finds nothing to change.
    assert!(restrict_to_owner(&domain.cfg).unwrap().changed.is_empty());
}

#[test]
fn a_resource_of_another_user_is_refused_by_name() {
    let domain = Domain::new("foreign");
    let node = domain.node();
    let _v = vehicle_state_service(&node, &ServiceNames::default()).unwrap();
    let mgmt = shm_files(&domain.cfg)
        .unwrap()
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with(".global_mgmt"))
        .unwrap();
    // As another user had created it first (needs root to hand it over).
    if let Err(e) = std::os::unix::fs::chown(&mgmt, Some(65534), Some(65534)) {
        assert_ne!(
            std::fs::metadata("/proc/self").unwrap().uid(),
            0,
            "root cannot chown: {e}"
        );
        eprintln!("skipped: not root, cannot hand a file to another user ({e})");
        return;
    }
    let e = restrict_to_owner(&domain.cfg).expect_err("must be refused");
    let msg = e.to_string();
    assert!(
        matches!(e, OwnerError::Foreign { owner: 65534, .. })
            && msg.contains(&mgmt.display().to_string()),
        "{msg}"
    );
    std::os::unix::fs::chown(&mgmt, Some(0), Some(0)).unwrap();
}

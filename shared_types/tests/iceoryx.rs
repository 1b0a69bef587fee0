//! The contract over real iceoryx2 shared memory. Every test runs in its
//! own iceoryx2 "world" (unique root path and file prefix), so tests run in
//! parallel and never see another process's services.

use iceoryx2::config::Config;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use shared_types::PlanStatus;
use shared_types::ipc::*;

/// An isolated iceoryx2 domain: unique root path and file prefix. Declare
/// it before the node so that it is dropped after it: its `Drop` removes the
/// domain's global management segment, the one file iceoryx2 keeps (by
/// design) after the last node is gone.
struct Domain {
    cfg: Config,
    /// `None` in a child process, which joins the parent's domain and
    /// leaves its removal to the parent.
    dir: Option<tempfile::TempDir>,
}

impl Domain {
    fn new(test: &str) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = Config::default();
        let root = format!("{}/", dir.path().display());
        cfg.global
            .set_root_path(&Path::new(root.as_bytes()).unwrap());
        let prefix = format!("dpt_{test}_{}_", std::process::id());
        cfg.global.prefix = FileName::new(prefix.as_bytes()).unwrap();
        Self {
            cfg,
            dir: Some(dir),
        }
    }

    /// Joins a domain made by another process (`root`, `prefix` as in
    /// `spec()` of that process).
    fn join(spec: &str) -> Self {
        let (root, prefix) = spec.split_once('\n').expect("root\\nprefix");
        let mut cfg = Config::default();
        cfg.global
            .set_root_path(&Path::new(root.as_bytes()).unwrap());
        cfg.global.prefix = FileName::new(prefix.as_bytes()).unwrap();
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
        NodeBuilder::new()
            .config(&self.cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap()
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        if self.dir.is_none() {
            return;
        }
        // SAFETY: the prefix is unique to this test in this process, and
        // every node of the domain has been dropped by now.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.cfg) };
    }
}

fn sample_vehicle() -> VehicleState {
    let mut v = VehicleState::unknown(3);
    v.stamp_us = 123_456_789;
    v.lat_deg = 50.087_451;
    v.lon_deg = 14.420_671;
    v.alt_amsl_m = 320.5;
    v.rel_alt_m = 40.0;
    v.local_enu_m = [12.5, -3.25, 40.0];
    v.vel_ned_mps = [1.0, -2.0, 0.5];
    v.soc = 0.72;
    v.battery_v = 15.9;
    v.armed = 1;
    v.landed_state = LandedState::IN_AIR;
    v.base_mode = 0b1001_1101;
    v.custom_mode = 4 << 16 | 4 << 24;
    v.mission_seq = 7;
    v.mission_count = 40;
    v.mission_opaque_id = 0x1234;
    v.mission_version = 2;
    v.link_ok = 1;
    v.heartbeat_age_ms = 180;
    v.state_version = 99;
    v.home_lat_deg = 50.087_0;
    v.home_lon_deg = 14.420_0;
    v.home_alt_amsl_m = 280.5;
    for (i, name) in VEHICLE_PARAMS.iter().enumerate() {
        *v.param_mut(name).unwrap() = 0.25 * (i + 1) as f32;
    }
    v
}

#[test]
fn vehicle_state_over_shared_memory() {
    let domain = Domain::new("vehicle");
    let node = domain.node();
    let names = ServiceNames::default();
    let service = vehicle_state_service(&node, &names).unwrap();
    let publisher = state_publisher(&service).unwrap();
    let sub = subscriber(&service, &VEHICLE_STATE_QOS).unwrap();

    // The paired event service under the same name opens alongside.
    let events = event_service(&node, names.vehicle_state()).unwrap();
    let notifier = events.notifier_builder().create().unwrap();
    let listener = events.listener_builder().create().unwrap();

    let sent = sample_vehicle();
    let sample = publisher.loan_uninit().unwrap().write_payload(sent);
    assert_eq!(sample.send().unwrap(), 1);
    notifier.notify().unwrap();

    let mut woken = 0;
    listener.try_wait(|_| woken += 1).unwrap();
    assert_eq!(woken, 1);
    let got = receive_state(&sub).unwrap().expect("one sample");
    assert_eq!(got, sent);
    assert!(receive_state(&sub).unwrap().is_none());

    // A second process-side opener with the same functions agrees on QoS.
    let again = vehicle_state_service(&node, &names).unwrap();
    let _sub2 = subscriber(&again, &VEHICLE_STATE_QOS).unwrap();
}

#[test]
fn swap_status_with_history_for_a_late_monitor() {
    let domain = Domain::new("swap");
    let node = domain.node();
    let names = ServiceNames::default();
    let service = swap_status_service(&node, &names).unwrap();
    let publisher = state_publisher(&service).unwrap();
    let mut sent = Vec::new();
    for (i, phase) in [SwapPhase::WaitPk, SwapPhase::ToStation, SwapPhase::Failed]
        .into_iter()
        .enumerate()
    {
        let mut s = SwapStatus::new(3, 202, 17, Some(12));
        s.phase = phase as u8;
        s.stamp_us = i as u64;
        if phase == SwapPhase::Failed {
            s.safe_action = SafeAction::LandInPlace as u8;
            s.set_reason("ToStation: timed out");
        }
        publisher.send_copy(s).unwrap();
        sent.push(s);
    }
    // A monitor that subscribes afterwards still sees the swap's history.
    let sub = subscriber(&service, &SWAP_STATUS_QOS).unwrap();
    publisher.update_connections().unwrap();
    let mut got = Vec::new();
    while let Some(s) = receive_state(&sub).unwrap() {
        got.push(s);
    }
    assert_eq!(got, sent);
    let last = got.last().unwrap();
    assert_eq!(last.phase(), Some(SwapPhase::Failed));
    assert_eq!(last.safe_action(), Some(SafeAction::LandInPlace));
    assert_eq!(last.reason(), "ToStation: timed out");
}

#[test]
fn wrong_schema_version_is_refused_on_receive() {
    let domain = Domain::new("schema");
    let node = domain.node();
    let service = station_state_service(&node, &ServiceNames::default()).unwrap();
    let publisher = state_publisher(&service).unwrap();
    let sub = subscriber(&service, &STATION_STATE_QOS).unwrap();

    let mut bad = StationState::unknown(201);
    bad.schema_version = StationState::SCHEMA_VERSION + 1;
    publisher.send_copy(bad).unwrap();
    let mut good = StationState::unknown(202);
    good.slots = 4;
    good.charged = 2;
    good.slot_charge_pct[..4].copy_from_slice(&[100, 97, 30, 255]);
    publisher.send_copy(good).unwrap();

    match receive_state(&sub) {
        Err(ReceiveMsgError::Schema(e)) => {
            assert_eq!((e.expected, e.found), (1, 2));
        }
        other => panic!("expected a schema refusal, got {other:?}"),
    }
    assert_eq!(receive_state(&sub).unwrap(), Some(good));
}

#[test]
fn plan_over_slice_service() {
    let domain = Domain::new("plan");
    let node = domain.node();
    let names = ServiceNames::new("test/site/").unwrap();
    let service = plan_service(&node, &names).unwrap();
    let publisher = message_publisher(&service, &PLAN_QOS).unwrap();
    let sub = subscriber(&service, &PLAN_QOS).unwrap();

    let swap = PlanSwap {
        uav: 1,
        station: 201,
        after_waypoint: 12,
        mission_seq: Some(14),
        depart_s: 300.0,
        arrive_station_s: 342.5,
        resume_s: 450.0,
    };
    // Big enough to need more than the initial slice: the publisher must
    // grow its segment rather than refuse.
    let big = PlanMsg {
        plan_id: 1,
        planner_epoch: 1,
        based_on_state_version: 77,
        status: PlanStatus::Feasible,
        energy_soc: 0.5,
        bound: 0.4,
        swaps: vec![swap; 2000],
        created_us: 5,
    };
    assert!(encoded_len(&big).unwrap() > PLAN_QOS.initial_max_slice_len);
    let small = PlanMsg {
        plan_id: 2,
        swaps: vec![swap],
        ..big.clone()
    };
    for msg in [&small, &big] {
        assert_eq!(publish_msg(&publisher, msg).unwrap(), 1);
        assert_eq!(receive_msg::<_, PlanMsg>(&sub).unwrap().as_ref(), Some(msg));
    }

    // A mission sent on the plan service is refused by kind, not misread.
    publish_msg(
        &publisher,
        &MissionMsg {
            sysid: 1,
            mission_version: 1,
            opaque_id: 0,
            items: vec![],
        },
    )
    .unwrap();
    assert!(matches!(
        receive_msg::<_, PlanMsg>(&sub),
        Err(ReceiveMsgError::Decode(DecodeError::WrongKind { .. }))
    ));
    assert!(receive_msg::<_, PlanMsg>(&sub).unwrap().is_none());
}

#[test]
fn mission_over_slice_service_with_history() {
    let domain = Domain::new("mission");
    let node = domain.node();
    let names = ServiceNames::default();
    let service = mission_service(&node, &names).unwrap();
    let publisher = message_publisher(&service, &MISSION_QOS).unwrap();
    let msg = MissionMsg {
        sysid: 2,
        mission_version: 3,
        opaque_id: 9,
        items: vec![shared_types::MissionItem {
            seq: 0,
            current: true,
            frame: 3,
            command: 22,
            params: [0.0, 0.0, 0.0, 0.0, 50.0, 14.0, 30.0],
            autocontinue: true,
        }],
    };
    publish_msg(&publisher, &msg).unwrap();

    // A late joiner gets the history once the publisher next updates its
    // connections (it must do so periodically, see the README).
    let late = subscriber(&service, &MISSION_QOS).unwrap();
    publisher.update_connections().unwrap();
    assert_eq!(receive_msg::<_, MissionMsg>(&late).unwrap(), Some(msg));
}

/// A same-layout struct published under an older type name: what a stale
/// service from a previous contract looks like.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("droneport::VehicleState::v1")]
#[repr(C)]
struct OldVehicleState {
    bytes: [u64; 22],
}

/// Right name, wrong size: a hand-made struct that forgot a field.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("droneport::VehicleState::v2")]
#[repr(C)]
struct ShortVehicleState {
    bytes: [u64; 21],
}

#[test]
fn other_payload_type_is_refused() {
    let domain = Domain::new("types");
    let node = domain.node();
    let names = ServiceNames::default();

    // The old layout got there first: our opener must fail, with a hint.
    let _stale = node
        .service_builder(names.vehicle_state())
        .publish_subscribe::<OldVehicleState>()
        .open_or_create()
        .unwrap();
    let e = vehicle_state_service(&node, &names)
        .map(|_| ())
        .unwrap_err();
    let text = e.to_string();
    assert!(text.contains("another contract version"), "{text}");
    assert!(matches!(
        e,
        ServiceError::PubSub {
            source: PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes
            ),
            ..
        }
    ));

    // Our service exists: a wrong-size struct with the right name fails too.
    let station_name = names.station_state();
    let _ok = station_state_service(&node, &names).unwrap();
    let e = node
        .service_builder(station_name)
        .publish_subscribe::<ShortVehicleState>()
        .open_or_create();
    assert!(matches!(
        e.map(|_| ()),
        Err(
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes
            )
        )
    ));
    let _ok = vehicle_state_service(&node, &ServiceNames::new("other/").unwrap()).unwrap();
    let e = node
        .service_builder(ServiceNames::new("other/").unwrap().vehicle_state())
        .publish_subscribe::<ShortVehicleState>()
        .open_or_create();
    assert!(matches!(
        e.map(|_| ()),
        Err(
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes
            )
        )
    ));
}

#[test]
fn opener_asking_for_more_fails() {
    let domain = Domain::new("qos");
    let node = domain.node();
    let names = ServiceNames::default();
    let _svc = vehicle_state_service(&node, &names).unwrap();
    let e = node
        .service_builder(names.vehicle_state())
        .publish_subscribe::<VehicleState>()
        .history_size(VEHICLE_STATE_QOS.history_size + 1)
        .open_or_create();
    assert!(matches!(
        e.map(|_| ()),
        Err(
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::DoesNotSupportRequestedMinHistorySize
            )
        )
    ));
}

#[test]
fn dropping_the_node_removes_its_services() {
    let domain = Domain::new("cleanup");
    let cfg = domain.cfg.clone();
    let node = domain.node();
    let names = ServiceNames::default();
    let count = |cfg: &Config| {
        let mut n = 0;
        ipc::Service::list(cfg, |_| {
            n += 1;
            CallbackProgression::Continue
        })
        .unwrap();
        n
    };
    {
        let _svc = vehicle_state_service(&node, &names).unwrap();
        let _ev = event_service(&node, names.vehicle_state()).unwrap();
        assert_eq!(count(&cfg), 2, "pub-sub and event service under one name");
    }
    drop(node);
    assert_eq!(count(&cfg), 0, "services left behind");
    let prefix = format!("dpt_cleanup_{}_", std::process::id());
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    // The domain's global management segment outlives nodes by design;
    // `Domain::drop` removes it.
    assert!(
        left.iter().all(|n| n.ends_with(".global_mgmt")),
        "shared memory left behind: {left:?}"
    );
}

/// Set in the child process of `vehicle_state_and_plan_across_processes`.
const CHILD_ENV: &str = "DPT_IPC_TEST_CHILD_DOMAIN";

/// The publisher half of `vehicle_state_and_plan_across_processes`; does
/// nothing unless that test spawned this process.
#[test]
fn cross_process_child_role() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let domain = Domain::join(&spec);
    let node = domain.node();
    let names = ServiceNames::new("xproc/").unwrap();
    let vehicles = vehicle_state_service(&node, &names).unwrap();
    let vehicle_pub = state_publisher(&vehicles).unwrap();
    let plans = plan_service(&node, &names).unwrap();
    let plan_pub = message_publisher(&plans, &PLAN_QOS).unwrap();
    let wake = event_service(&node, names.vehicle_state())
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let ack = event_service(&node, names.plan())
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();

    vehicle_pub.send_copy(sample_vehicle()).unwrap();
    publish_msg(&plan_pub, &cross_process_plan()).unwrap();
    wake.notify().unwrap();
    // Stay alive (and keep the samples' segments mapped) until the parent
    // has read them.
    let n = ack
        .timed_wait(|_| {}, core::time::Duration::from_secs(20))
        .unwrap();
    assert!(n > 0, "parent never acknowledged");
}

fn cross_process_plan() -> PlanMsg {
    PlanMsg {
        plan_id: 7,
        planner_epoch: 1,
        based_on_state_version: 99,
        status: PlanStatus::Optimal,
        energy_soc: 0.3,
        bound: 0.3,
        swaps: vec![PlanSwap {
            uav: 3,
            station: 201,
            after_waypoint: 4,
            mission_seq: Some(5),
            depart_s: 10.0,
            arrive_station_s: 40.0,
            resume_s: 130.0,
        }],
        created_us: 1,
    }
}

/// A second OS process (this test binary, re-run as the child role)
/// publishes; this one subscribes first, then receives and compares.
#[test]
fn vehicle_state_and_plan_across_processes() {
    if std::env::var_os(CHILD_ENV).is_some() {
        return;
    }
    let domain = Domain::new("xproc");
    let node = domain.node();
    let names = ServiceNames::new("xproc/").unwrap();
    let vehicles = vehicle_state_service(&node, &names).unwrap();
    let vehicle_sub = subscriber(&vehicles, &VEHICLE_STATE_QOS).unwrap();
    let plans = plan_service(&node, &names).unwrap();
    let plan_sub = subscriber(&plans, &PLAN_QOS).unwrap();
    let wake = event_service(&node, names.vehicle_state())
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();
    let ack = event_service(&node, names.plan())
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();

    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "cross_process_child_role", "--test-threads=1"])
        .env(CHILD_ENV, domain.spec())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();

    let n = wake
        .timed_wait(|_| {}, core::time::Duration::from_secs(20))
        .unwrap();
    let got_vehicle = receive_state(&vehicle_sub).unwrap();
    let got_plan = receive_msg::<_, PlanMsg>(&plan_sub).unwrap();
    ack.notify().unwrap();
    let status = child.wait().unwrap();
    assert!(n > 0, "no wake-up from the child");
    assert_eq!(got_vehicle, Some(sample_vehicle()));
    assert_eq!(got_plan, Some(cross_process_plan()));
    assert!(status.success(), "child failed: {status}");
}

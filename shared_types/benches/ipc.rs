//! Criterion benchmarks of the IPC contract in one process: publish ->
//! receive of a `VehicleState` over iceoryx2 shared memory (with and
//! without the event notification), and `PlanMsg` / `MissionMsg` encode,
//! decode and publish -> receive. `cargo bench -p shared_types --bench ipc`;
//! the cross-process figures of BENCHMARKS.md come from
//! `cargo run --release -p planner -- bench-ipc`.
//!
//! Everything runs in an isolated iceoryx2 domain (a temp root and a
//! prefix of this process's own), removed at the end.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use iceoryx2::prelude::*;
use shared_types::PlanStatus;
use shared_types::ipc::*;
use shared_types::mission::MissionItem;

fn plan(swaps: usize) -> PlanMsg {
    PlanMsg {
        plan_id: 7,
        planner_epoch: 1,
        based_on_state_version: 1234,
        status: PlanStatus::Optimal,
        energy_soc: 0.3631,
        bound: 0.3631,
        swaps: (0..swaps)
            .map(|i| PlanSwap {
                uav: (i % 8) as u8 + 1,
                station: (i % 3) as u8 + 101,
                after_waypoint: i as u32 * 3,
                mission_seq: Some(i as u16 * 3 + 1),
                depart_s: 60.0 * i as f64,
                arrive_station_s: 60.0 * i as f64 + 20.0,
                resume_s: 60.0 * i as f64 + 140.0,
            })
            .collect(),
        created_us: 99,
    }
}

fn mission(items: usize) -> MissionMsg {
    MissionMsg {
        sysid: 1,
        mission_version: 3,
        opaque_id: 0x1234,
        items: (0..items)
            .map(|i| MissionItem {
                seq: i as u16,
                current: i == 0,
                frame: 3,
                command: 16,
                params: [
                    0.0,
                    0.0,
                    0.0,
                    f64::NAN,
                    50.08 + i as f64 * 1e-5,
                    14.42,
                    30.0,
                ],
                autocontinue: true,
            })
            .collect(),
    }
}

fn codec(c: &mut Criterion) {
    for n in [10, 100] {
        let p = plan(n);
        let bytes = encode_to_vec(&p).expect("encode");
        let mut buf = vec![0u8; bytes.len()];
        c.bench_function(
            &format!("PlanMsg {n} swaps encode ({} B)", bytes.len()),
            |b| b.iter(|| encode(black_box(&p), &mut buf).expect("encode").len()),
        );
        c.bench_function(
            &format!("PlanMsg {n} swaps decode ({} B)", bytes.len()),
            |b| b.iter(|| decode::<PlanMsg>(black_box(&bytes)).expect("decode")),
        );
    }
    let m = mission(200);
    let bytes = encode_to_vec(&m).expect("encode");
    c.bench_function(
        &format!("MissionMsg 200 items decode ({} B)", bytes.len()),
        |b| b.iter(|| decode::<MissionMsg>(black_box(&bytes)).expect("decode")),
    );
}

fn transport(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let root = format!("{}/", dir.path().display());
    let prefix = format!("dpbcrit{}_", std::process::id());
    let cfg = domain_config(Some(&root), Some(&prefix)).expect("domain");
    {
        let node = NodeBuilder::new()
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("node");
        let names = ServiceNames::default();
        let vehicles = vehicle_state_service(&node, &names).expect("service");
        let publisher = state_publisher(&vehicles).expect("publisher");
        let sub = subscriber(&vehicles, &VEHICLE_STATE_QOS).expect("subscriber");
        let events = event_service(&node, names.vehicle_state()).expect("event service");
        let notifier = events.notifier_builder().create().expect("notifier");
        let listener = events.listener_builder().create().expect("listener");
        let mut s = VehicleState::unknown(1);
        s.soc = 0.8;

        c.bench_function("VehicleState send_copy -> receive_state", |b| {
            b.iter(|| {
                s.state_version += 1;
                publisher.send_copy(black_box(s)).expect("send");
                receive_state(&sub).expect("receive").expect("a sample")
            })
        });
        c.bench_function(
            "VehicleState send_copy + notify -> try_wait + receive_state",
            |b| {
                b.iter(|| {
                    s.state_version += 1;
                    publisher.send_copy(black_box(s)).expect("send");
                    notifier.notify().expect("notify");
                    listener.try_wait(|_| {}).expect("try_wait");
                    receive_state(&sub).expect("receive").expect("a sample")
                })
            },
        );

        let plans = plan_service(&node, &names).expect("plan service");
        let plan_pub = message_publisher(&plans, &PLAN_QOS).expect("plan publisher");
        let plan_sub = subscriber(&plans, &PLAN_QOS).expect("plan subscriber");
        let p = plan(10);
        c.bench_function("PlanMsg 10 swaps publish_msg -> receive_msg", |b| {
            b.iter(|| {
                publish_msg(&plan_pub, black_box(&p)).expect("publish");
                receive_msg::<_, PlanMsg>(&plan_sub)
                    .expect("receive")
                    .expect("a plan")
            })
        });
    }
    // SAFETY: the prefix is this process's own and its only node is gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
}

criterion_group!(benches, codec, transport);
criterion_main!(benches);

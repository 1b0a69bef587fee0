//! Publishes made-up vehicle and station states (10 Hz), a plan every 2 s
//! and a swap going through its phases (one a second) on the contract's
//! services, to try monitors against without a vehicle:
//! `cargo run -p shared_types --example fake_bridge [PREFIX] [SECONDS]`.
//! `DRONEPORT_IOX_ROOT` / `DRONEPORT_IOX_PREFIX` pick an isolated iceoryx2
//! domain (as the tests do).

use core::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shared_types::PlanStatus;
use shared_types::ipc::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let mut args = std::env::args().skip(1);
    let names = ServiceNames::new(&args.next().unwrap_or_else(|| DEFAULT_PREFIX.into()))?;
    let seconds: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10);

    let env = |k: &str| std::env::var(k).ok();
    let cfg = domain_config(
        env("DRONEPORT_IOX_ROOT").as_deref(),
        env("DRONEPORT_IOX_PREFIX").as_deref(),
    )?;
    let node = NodeBuilder::new().config(&cfg).create::<ipc::Service>()?;
    let vehicles = vehicle_state_service(&node, &names)?;
    let vehicle_pub = state_publisher(&vehicles)?;
    let vehicle_note = event_service(&node, names.vehicle_state())?
        .notifier_builder()
        .create()?;
    let stations = station_state_service(&node, &names)?;
    let station_pub = state_publisher(&stations)?;
    let station_note = event_service(&node, names.station_state())?
        .notifier_builder()
        .create()?;
    let plans = plan_service(&node, &names)?;
    let plan_pub = message_publisher(&plans, &PLAN_QOS)?;
    let plan_note = event_service(&node, names.plan())?
        .notifier_builder()
        .create()?;
    let swaps = swap_status_service(&node, &names)?;
    let swap_pub = state_publisher(&swaps)?;
    let swap_note = event_service(&node, names.swap_status())?
        .notifier_builder()
        .create()?;

    let start = std::time::Instant::now();
    let mut version = 0u64;
    let mut tick = 0u64;
    while start.elapsed() < Duration::from_secs(seconds) {
        let now_us = u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
        for sysid in 1..=2u8 {
            version += 1;
            let mut v = VehicleState::unknown(sysid);
            v.stamp_us = now_us;
            v.soc = 1.0 - (tick as f32) * 0.001;
            v.mission_seq = (tick / 10) as u16;
            v.link_ok = 1;
            v.state_version = version;
            vehicle_pub.send_copy(v)?;
        }
        vehicle_note.notify()?;
        if tick.is_multiple_of(10) {
            let mut s = StationState::unknown(201);
            s.stamp_us = now_us;
            s.slots = 4;
            s.charged = 3;
            s.slot_charge_pct[..4].copy_from_slice(&[100, 99, 98, 20]);
            version += 1;
            s.state_version = version;
            station_pub.send_copy(s)?;
            station_note.notify()?;
        }
        if tick.is_multiple_of(20) {
            let plan = PlanMsg {
                plan_id: tick / 20 + 1,
                planner_epoch: 1,
                based_on_state_version: version,
                status: PlanStatus::Optimal,
                energy_soc: 0.1,
                bound: 0.1,
                swaps: vec![],
                created_us: now_us,
            };
            publish_msg(&plan_pub, &plan)?;
            plan_note.notify()?;
        } else {
            // Late joiners get the last plan only on the next update.
            plan_pub.update_connections()?;
        }
        if tick.is_multiple_of(10) {
            // UAV 1's swap at station 201, one phase a second, round again.
            let mut w = SwapStatus::new(1, 201, 1, Some(5));
            w.phase = ((tick / 10) % 10) as u8; // WaitPk .. Done
            w.stamp_us = now_us;
            w.state_version = version;
            swap_pub.send_copy(w)?;
            swap_note.notify()?;
        }
        tick += 1;
        if node.wait(Duration::from_millis(100)).is_err() {
            break;
        }
    }
    tracing::info!(tick, "done");
    Ok(())
}

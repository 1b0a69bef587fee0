//! Publishes made-up vehicle and station states (10 Hz) and a plan every
//! 2 s on the contract's services, to try monitors against without a
//! vehicle: `cargo run -p shared_types --example fake_bridge [PREFIX] [SECONDS]`.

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

    let node = NodeBuilder::new().create::<ipc::Service>()?;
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
        tick += 1;
        if node.wait(Duration::from_millis(100)).is_err() {
            break;
        }
    }
    tracing::info!(tick, "done");
    Ok(())
}

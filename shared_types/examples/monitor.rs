//! A third-party subscriber of the Droneport contract: logs every vehicle
//! state, station state, swap status and plan it sees. Run beside a bridge
//! and planner: `cargo run -p shared_types --example monitor [PREFIX]`;
//! Ctrl-C stops it. `DRONEPORT_IOX_ROOT` / `DRONEPORT_IOX_PREFIX` pick an
//! isolated iceoryx2 domain (as the tests do).

use iceoryx2::prelude::*;
use shared_types::ipc::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let prefix = std::env::args().nth(1);
    let names = ServiceNames::new(prefix.as_deref().unwrap_or(DEFAULT_PREFIX))?;

    let env = |k: &str| std::env::var(k).ok();
    let cfg = domain_config(
        env("DRONEPORT_IOX_ROOT").as_deref(),
        env("DRONEPORT_IOX_PREFIX").as_deref(),
    )?;
    let node = NodeBuilder::new().config(&cfg).create::<ipc::Service>()?;
    let vehicles = vehicle_state_service(&node, &names)?;
    let vehicle_sub = subscriber(&vehicles, &VEHICLE_STATE_QOS)?;
    let stations = station_state_service(&node, &names)?;
    let station_sub = subscriber(&stations, &STATION_STATE_QOS)?;
    let plans = plan_service(&node, &names)?;
    let plan_sub = subscriber(&plans, &PLAN_QOS)?;
    let swaps = swap_status_service(&node, &names)?;
    let swap_sub = subscriber(&swaps, &SWAP_STATUS_QOS)?;

    let vehicle_wake = event_service(&node, names.vehicle_state())?
        .listener_builder()
        .create()?;
    let station_wake = event_service(&node, names.station_state())?
        .listener_builder()
        .create()?;
    let plan_wake = event_service(&node, names.plan())?
        .listener_builder()
        .create()?;
    let swap_wake = event_service(&node, names.swap_status())?
        .listener_builder()
        .create()?;

    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let _v = waitset.attach_notification(&vehicle_wake)?;
    let _s = waitset.attach_notification(&station_wake)?;
    let _p = waitset.attach_notification(&plan_wake)?;
    let _w = waitset.attach_notification(&swap_wake)?;
    // Wakes on silence too, so history and stray samples are drained.
    let _tick = waitset.attach_interval(core::time::Duration::from_secs(1))?;
    tracing::info!("monitoring {names}");

    waitset.wait_and_process(|_| {
        for l in [&vehicle_wake, &station_wake, &plan_wake, &swap_wake] {
            let _ = l.try_wait(|_| {});
        }
        // A refused sample has been logged already; the drain goes on past it.
        drain_state(&vehicle_sub, |v: VehicleState| {
            tracing::info!(
                sysid = v.sysid,
                soc = v.soc,
                seq = v.mission_seq,
                version = v.state_version,
                "vehicle"
            )
        });
        drain_state(&station_sub, |s: StationState| {
            tracing::info!(
                sysid = s.sysid,
                charged = s.charged,
                busy = s.busy,
                "station"
            )
        });
        drain_state(&swap_sub, |w: SwapStatus| {
            tracing::info!(
                uav = w.uav,
                station = w.station,
                plan = w.plan_id,
                phase = ?w.phase(),
                action = ?w.safe_action(),
                reason = w.reason(),
                "swap"
            )
        });
        while let Some(p) = next_msg::<PlanMsg>(&plan_sub) {
            tracing::info!(
                plan = p.plan_id,
                based_on = p.based_on_state_version,
                status = p.status.as_str(),
                swaps = p.swaps.len(),
                "plan"
            );
        }
        CallbackProgression::Continue
    })?;
    Ok(())
}

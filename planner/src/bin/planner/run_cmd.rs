//! `planner run`: the live planner process. A thin shell around
//! [`LivePlanner`]: iceoryx2 subscribers feed it the bridge's vehicle,
//! mission, station and swap samples, the process sleeps until its next
//! deadline or a sample's notification, and publishes each plan it returns
//! on the plan service. Solves run on a worker thread
//! ([`ThreadedPlanner`]), so samples keep being drained while it thinks.

use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

use anyhow::Context;
use clap::Args;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use planner::live::{Deployment, LivePlanner, ThreadedPlanner};
use planner::search::Limits;
use shared_types::ipc::{
    MISSION_QOS, MissionMsg, Origin, PLAN_QOS, STATION_STATE_QOS, SWAP_STATUS_QOS, SenderPin,
    ServiceNames, VEHICLE_STATE_QOS, domain_config, drain_state_from, event_service,
    message_publisher, mission_service, next_msg_from, node_is_alive, plan_service, publish_msg,
    restrict_to_owner, station_state_service, subscriber, swap_status_service,
    vehicle_state_service,
};

use crate::Outcome;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Deployment file (vehicles, stations, planner limits, IPC prefix).
    #[arg(long)]
    config: PathBuf,
    /// Join an isolated iceoryx2 domain rooted here (tests, side-by-side sites).
    #[arg(long)]
    iox_root: Option<String>,
    /// File prefix of the isolated iceoryx2 domain.
    #[arg(long)]
    iox_prefix: Option<String>,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// The nonzero epoch every plan carries (default: fresh per start,
    /// from the wall clock's nanoseconds).
    #[arg(long)]
    epoch: Option<u64>,
    /// Simulated seconds per wall second of the samples (a simulator's
    /// --speedup): what the world model learns is per simulated second.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
}

/// Longest sleep without a deadline or a sample: the plan publisher's
/// connections (a late subscriber gets the last plan from its history)
/// and `--duration-s` are looked after at least this often.
const UPKEEP: Duration = Duration::from_millis(100);

/// Longest sleep while a solve is out, should the worker's wake-up be
/// missing (its IPC port could not be made): how late a plan may then be
/// published.
const RESULT_POLL: Duration = Duration::from_millis(10);

/// What the solver thread calls after each solve: notify the loop's
/// `solved` listener. Made on that thread (IPC ports stay on the thread
/// that made them); without it the loop still polls every [`RESULT_POLL`].
fn solved_waker(cfg: &iceoryx2::config::Config, name: &ServiceName) -> Box<dyn FnMut()> {
    let made = (|| -> anyhow::Result<_> {
        let node = NodeBuilder::new().config(cfg).create::<ipc::Service>()?;
        let notifier = event_service(&node, name)?.notifier_builder().create()?;
        Ok((node, notifier))
    })();
    match made {
        Ok((node, notifier)) => Box::new(move || {
            let _node = &node;
            notifier.notify().ok();
        }),
        Err(e) => {
            tracing::warn!("no wake-up from the solver thread, polling instead: {e:#}");
            Box::new(|| {})
        }
    }
}

/// A fresh epoch: nanoseconds of the wall clock, never 0. Two starts of
/// the planner are never the same nanosecond.
fn fresh_epoch() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(1, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .max(1)
}

pub fn run(a: RunArgs) -> anyhow::Result<Outcome> {
    // Refused here, before any IPC: an invalid deployment never plans.
    let deployment = Deployment::load(&a.config)?;
    let duration = match a.duration_s {
        Some(d) => Some(Duration::try_from_secs_f64(d).map_err(|_| {
            anyhow::anyhow!("--duration-s: expected a non-negative number of seconds, got {d}")
        })?),
        None => None,
    };
    anyhow::ensure!(
        a.epoch != Some(0),
        "--epoch: expected a nonzero number, got 0"
    );
    let epoch = a.epoch.unwrap_or_else(fresh_epoch);
    anyhow::ensure!(
        a.time_scale.is_finite() && a.time_scale > 0.0,
        "--time-scale: expected a number > 0, got {}",
        a.time_scale
    );
    let names = ServiceNames::new(&deployment.ipc.prefix)?;
    let deployment_name = deployment.name.clone();
    let live = LivePlanner::new(deployment, Limits::default(), epoch)
        .with_context(|| a.config.display().to_string())?
        .with_time_scale(a.time_scale);
    let cfg = domain_config(a.iox_root.as_deref(), a.iox_prefix.as_deref())?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .context("creating the iceoryx2 node")?;
    // This process's own event: the solver thread's "a plan is ready".
    let solved_name = format!("{}planner/solved/{}", names.prefix(), std::process::id());
    let solved_name = ServiceName::new(&solved_name)
        .map_err(|e| anyhow::anyhow!("{solved_name}: not a service name: {e:?}"))?;
    let solved = event_service(&node, &solved_name)?
        .listener_builder()
        .create()
        .with_context(|| format!("creating a listener on {solved_name}"))?;
    let waker_cfg = cfg.clone();
    let mut core =
        ThreadedPlanner::with_waker(live, move || solved_waker(&waker_cfg, &solved_name))?;
    let vehicles = subscriber(&vehicle_state_service(&node, &names)?, &VEHICLE_STATE_QOS)?;
    let stations = subscriber(&station_state_service(&node, &names)?, &STATION_STATE_QOS)?;
    let missions = subscriber(&mission_service(&node, &names)?, &MISSION_QOS)?;
    let swaps = subscriber(&swap_status_service(&node, &names)?, &SWAP_STATUS_QOS)?;
    let plans = message_publisher(&plan_service(&node, &names)?, &PLAN_QOS)?;
    let plan_notifier = event_service(&node, names.plan())?
        .notifier_builder()
        .create()?;
    restrict_to_owner(&cfg).context("making the iceoryx2 resources owner-only")?;
    // The bridge believed: one sender for all its services, the first
    // heard, until it dies (a restarted bridge is believed then).
    let mut bridge = SenderPin::default();
    tracing::info!(deployment = %deployment_name, services = %names, epoch, "planner running");

    // Woken by the bridge's notification after each sample, so a change
    // is seen within microseconds and the subscriber buffers are drained
    // as they fill (a fixed poll lost samples of a 64-vehicle fleet at
    // 50 Hz; BENCHMARKS.md).
    let listeners = [
        names.vehicle_state(),
        names.station_state(),
        names.mission(),
        names.swap_status(),
    ]
    .into_iter()
    .map(|n| -> anyhow::Result<_> {
        event_service(&node, n)?
            .listener_builder()
            .create()
            .with_context(|| format!("creating a listener on {}", n.as_str()))
    })
    .collect::<anyhow::Result<Vec<_>>>()?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .context("creating the waitset")?;
    let _guards = listeners
        .iter()
        .chain([&solved])
        .map(|l| waitset.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .context("attaching the listeners")?;
    let started = Instant::now();
    loop {
        let now = started.elapsed();
        let mut wait = core
            .live()
            .poll_timeout()
            .map_or(UPKEEP, |t| t.saturating_sub(now))
            .min(UPKEEP);
        if core.is_solving() {
            wait = wait.min(RESULT_POLL);
        }
        if let Some(d) = duration {
            wait = wait.min(d.saturating_sub(now));
        }
        match waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait) {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => {
                tracing::info!("termination requested");
                break;
            }
            Ok(_) => {}
            Err(e) => anyhow::bail!("waiting for samples: {e:?}"),
        }
        for l in listeners.iter().chain([&solved]) {
            l.try_wait(|_| {}).ok();
        }
        let now = started.elapsed();
        if duration.is_some_and(|d| now >= d) {
            break;
        }
        let live = core.live_mut();
        live.handle_timeout(now);
        let mut admit = |what: &str, o: Origin| {
            let alive = |n| node_is_alive::<ipc::Service>(&cfg, n);
            bridge.admit_logged::<ipc::Service>(&cfg, what, o, alive)
        };
        drain_state_from(
            &vehicles,
            |o| admit("vehicle state", o),
            |s| live.on_vehicle(now, &s),
        );
        drain_state_from(
            &stations,
            |o| admit("station state", o),
            |s| live.on_station(now, &s),
        );
        drain_state_from(
            &swaps,
            |o| admit("swap status", o),
            |s| live.on_swap(now, &s),
        );
        while let Some(m) = next_msg_from::<MissionMsg>(&missions, |o| admit("mission", o)) {
            live.on_mission(now, m);
        }
        let Some(msg) = core.poll(now)? else {
            plans.update_connections().ok();
            continue;
        };
        match publish_msg(&plans, &msg) {
            Ok(_) => {
                plan_notifier.notify().ok();
            }
            Err(e) => tracing::error!("cannot publish plan {}: {e}", msg.plan_id),
        }
        if let Some(p) = core.live().last_plan() {
            tracing::info!(
                plan_id = p.plan_id,
                epoch,
                reason = ?p.reason,
                status = p.status.as_str(),
                swaps = p.swaps,
                energy = p.energy_soc,
                solve_ms = p.stats.solve_ms,
                timed_out = p.stats.timed_out,
                state_version = p.state_version,
                why_not = p.why_not.as_deref().unwrap_or(""),
                incremental = p.replan.is_some_and(|r| !r.cold),
                churn = p.replan.map_or(0, |r| r.churn),
                frozen = p.replan.map_or(0, |r| r.frozen),
                "plan published"
            );
        }
    }
    if bridge.refusals() > 0 {
        tracing::warn!(
            refused = bridge.refusals(),
            "samples of another process than the bridge believed were refused"
        );
    }
    Ok(Outcome::Done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresh_epochs_are_nonzero_and_differ() {
        let a = fresh_epoch();
        std::thread::sleep(Duration::from_micros(1));
        let b = fresh_epoch();
        assert!(a > 0 && b > 0);
        assert_ne!(a, b, "two starts, two epochs");
    }
}

//! `planner run`: the live planner process. Subscribes to the bridge's
//! vehicle, mission and station services, keeps the world model, plans
//! whenever it changes materially (and at least every `replan_period_s`),
//! and publishes each plan on the plan service.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use planner::live::{Deployment, ReplanReason, WorldModel};
use planner::search::{Limits, Planner};
use shared_types::ipc::{
    MISSION_QOS, MissionMsg, PLAN_QOS, PlanMsg, PlanSwap, STATION_STATE_QOS, SWAP_STATUS_QOS,
    ServiceNames, VEHICLE_STATE_QOS, domain_config, event_service, message_publisher,
    mission_service, plan_service, publish_msg, station_state_service, subscriber,
    swap_status_service, vehicle_state_service,
};

use crate::Outcome;
use shared_types::ipc::{drain_state, next_msg};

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
}

/// Longest sleep when no sample wakes the loop (the periodic replan and
/// `--duration-s` are checked at least this often).
const TICK: Duration = Duration::from_millis(100);
/// At most one plan per this interval: a burst of changes (a fleet coming
/// up, every vehicle's state at once) is planned for once, at its end; a
/// lone change is planned for at once.
const MIN_PLAN_INTERVAL: Duration = Duration::from_millis(200);

pub fn run(a: RunArgs) -> anyhow::Result<Outcome> {
    let deployment = Deployment::load(&a.config)?;
    let names = ServiceNames::new(&deployment.ipc.prefix)?;
    let cfg = domain_config(a.iox_root.as_deref(), a.iox_prefix.as_deref())?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .context("creating the iceoryx2 node")?;
    let vehicles = subscriber(&vehicle_state_service(&node, &names)?, &VEHICLE_STATE_QOS)?;
    let stations = subscriber(&station_state_service(&node, &names)?, &STATION_STATE_QOS)?;
    let missions = subscriber(&mission_service(&node, &names)?, &MISSION_QOS)?;
    let swaps = subscriber(&swap_status_service(&node, &names)?, &SWAP_STATUS_QOS)?;
    let plans = message_publisher(&plan_service(&node, &names)?, &PLAN_QOS)?;
    let plan_notifier = event_service(&node, names.plan())?
        .notifier_builder()
        .create()?;
    tracing::info!(deployment = %deployment.name, services = %names, "planner running");

    let mut limits = Limits::default();
    if let Some(n) = deployment.planner.max_nodes {
        limits.max_nodes = n.max(1);
    }
    let mut planner = Planner::new(limits);
    let mut world = WorldModel::default();
    let mut last: Option<planner::live::Snapshot> = None;
    let mut last_plan_at: Option<Instant> = None;
    let mut plan_id = 0u64;
    let started = Instant::now();
    let period = Duration::from_secs_f64(deployment.planner.replan_period_s.max(0.1));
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
        .map(|l| waitset.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .context("attaching the listeners")?;
    let mut wait = TICK;
    let mut dirty = true;
    let mut versions: std::collections::HashMap<(u8, u8), u64> = Default::default();
    loop {
        match waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait) {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => {
                tracing::info!("termination requested");
                break;
            }
            Ok(_) => {}
            Err(e) => anyhow::bail!("waiting for samples: {e:?}"),
        }
        wait = TICK;
        for l in &listeners {
            l.try_wait(|_| {}).ok();
        }
        if a.duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        // Positions alone keep the bridge's state_version: only a new
        // version, a mission or a swap status can make a new plan due, so
        // the world is judged (a scenario build) only then, not on every
        // 10 Hz sample of a large fleet.
        // (Per sample source, and on any difference: a restarted bridge
        // counts from 0 again.)
        drain_state(&vehicles, |s| {
            dirty |= versions.insert((0, s.sysid), s.state_version) != Some(s.state_version);
            world.update_vehicle(&s);
        });
        drain_state(&stations, |s| {
            dirty |= versions.insert((1, s.sysid), s.state_version) != Some(s.state_version);
            world.update_station(&s);
        });
        drain_state(&swaps, |s| {
            dirty = true;
            world.update_swap(&s);
        });
        while let Some(m) = next_msg::<MissionMsg>(&missions) {
            dirty = true;
            world.update_mission(m);
        }
        let periodic = last_plan_at.is_some_and(|t| t.elapsed() >= period);
        let reason = dirty
            .then(|| world.replan_reason(&deployment, last.as_ref()))
            .flatten()
            .or_else(|| periodic.then_some(ReplanReason::Periodic));
        let Some(reason) = reason else {
            dirty = false;
            plans.update_connections().ok();
            continue;
        };
        if let Some(t) = last_plan_at
            && t.elapsed() < MIN_PLAN_INTERVAL
        {
            wait = MIN_PLAN_INTERVAL - t.elapsed();
            continue;
        }
        dirty = false;
        let (scn, mut snap) = match world.scenario(&deployment) {
            Ok(x) => x,
            Err(e) => {
                tracing::debug!("not planning: {e}");
                continue;
            }
        };
        let sol = planner.solve(&scn);
        snap.set_predictions(&scn, &sol.swaps);
        plan_id += 1;
        let file = planner::report::plan_file(&scn, &sol);
        let msg = PlanMsg {
            plan_id,
            based_on_state_version: snap.state_version,
            status: sol.status,
            energy_soc: file.objective.map_or(f64::INFINITY, |o| o.energy_soc),
            bound: sol.bound,
            swaps: file.swaps.iter().map(PlanSwap::from).collect(),
            created_us: started.elapsed().as_micros() as u64,
        };
        match publish_msg(&plans, &msg) {
            Ok(_) => {
                plan_notifier.notify().ok();
            }
            Err(e) => tracing::error!("cannot publish plan {plan_id}: {e}"),
        }
        tracing::info!(
            plan_id,
            ?reason,
            status = sol.status.as_str(),
            swaps = msg.swaps.len(),
            energy = msg.energy_soc,
            solve_ms = sol.stats.solve_ms,
            state_version = snap.state_version,
            "plan published"
        );
        last = Some(snap);
        last_plan_at = Some(Instant::now());
    }
    Ok(Outcome::Done)
}

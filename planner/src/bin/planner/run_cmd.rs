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
    ServiceNames, VEHICLE_STATE_QOS, VehicleState, domain_config, event_service, message_publisher,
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
    /// Simulated seconds per wall second of the samples (a simulator's
    /// --speedup): what the world model learns is per simulated second.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
}

/// Longest sleep when no sample wakes the loop (the periodic replan and
/// `--duration-s` are checked at least this often).
const TICK: Duration = Duration::from_millis(100);
/// At most one plan per this interval: a burst of changes (a fleet coming
/// up, every vehicle's state at once) is planned for once, at its end; a
/// lone change is planned for at once.
const MIN_PLAN_INTERVAL: Duration = Duration::from_millis(200);

/// PX4's battery thresholds that act on their own, whatever the plan:
/// BAT_CRIT_THR (by default Return) and BAT_EMERGEN_THR (Land).
const FAILSAFE_PARAMS: [&str; 2] = ["BAT_CRIT_THR", "BAT_EMERGEN_THR"];

/// A vehicle whose PX4 battery failsafe acts at or above the planner's
/// reserve: PX4 would return or land before the plan's swap.
#[derive(Debug, Clone, PartialEq)]
struct FailsafeConflict {
    sysid: u8,
    param: &'static str,
    threshold: f32,
}

/// The thresholds of `s` that `min_soc` is not above.
fn failsafe_conflicts(min_soc: f64, s: &VehicleState) -> Vec<FailsafeConflict> {
    FAILSAFE_PARAMS
        .iter()
        .filter_map(|&param| {
            let threshold = s.param(param)?;
            (min_soc <= f64::from(threshold)).then_some(FailsafeConflict {
                sysid: s.sysid,
                param,
                threshold,
            })
        })
        .collect()
}

/// Warns about `s`'s thresholds when they differ from those last seen
/// (so once when they arrive, whether at start-up or later, and again if
/// they change).
fn check_failsafe(
    min_soc: f64,
    s: &VehicleState,
    seen: &mut std::collections::HashMap<u8, [Option<f32>; 2]>,
) {
    let now = FAILSAFE_PARAMS.map(|p| s.param(p));
    if now.iter().all(Option::is_none) || seen.insert(s.sysid, now) == Some(now) {
        return;
    }
    for c in failsafe_conflicts(min_soc, s) {
        tracing::warn!(
            sysid = c.sysid,
            param = c.param,
            threshold = c.threshold,
            min_soc,
            "planner.min_soc {min_soc} is not above vehicle {}'s {} {}: PX4's battery \
             failsafe would act before the plan's reserve",
            c.sysid,
            c.param,
            c.threshold
        );
    }
}

/// The periodic replan interval, at least 0.1 s. An error, not
/// `Duration::from_secs_f64`'s panic, for a value no `Duration` holds
/// (NaN, infinite, beyond u64 seconds): `Deployment::load` refuses those,
/// this guards any other way a deployment is built.
fn replan_period(s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s)
        .map(|d| d.max(Duration::from_millis(100)))
        .map_err(|_| anyhow::anyhow!("expected a finite number of seconds > 0, got {s}"))
}

pub fn run(a: RunArgs) -> anyhow::Result<Outcome> {
    // Refused here, before any IPC: an invalid deployment never plans.
    let deployment = Deployment::load(&a.config)?;
    if let Some(d) = a.duration_s {
        anyhow::ensure!(
            d.is_finite() && d >= 0.0,
            "--duration-s: expected a non-negative number of seconds, got {d}"
        );
    }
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
    anyhow::ensure!(
        a.time_scale.is_finite() && a.time_scale > 0.0,
        "--time-scale: expected a number > 0, got {}",
        a.time_scale
    );
    let mut world = WorldModel::with_time_scale(a.time_scale);
    let mut last: Option<planner::live::Snapshot> = None;
    let mut last_plan_at: Option<Instant> = None;
    let mut plan_id = 0u64;
    let started = Instant::now();
    let period = replan_period(deployment.planner.replan_period_s)
        .with_context(|| format!("{}: planner.replan_period_s", a.config.display()))?;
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
    let mut thresholds = std::collections::HashMap::new();
    let min_soc = deployment.planner.min_soc;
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
            if deployment.vehicles.iter().any(|v| v.sysid == s.sysid) {
                check_failsafe(min_soc, &s, &mut thresholds);
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replan_period_never_panics() {
        assert_eq!(replan_period(30.0).unwrap(), Duration::from_secs(30));
        assert_eq!(replan_period(0.0).unwrap(), Duration::from_millis(100));
        for bad in [f64::INFINITY, f64::NAN, 1e300, -1.0] {
            let e = replan_period(bad).unwrap_err().to_string();
            assert!(
                e.contains("expected a finite number of seconds"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn reserve_not_above_a_px4_threshold_is_a_conflict() {
        let mut s = VehicleState::unknown(3);
        assert!(failsafe_conflicts(0.2, &s).is_empty(), "unknown thresholds");
        s.bat_crit_thr = 0.07;
        s.bat_emergen_thr = 0.05;
        assert!(failsafe_conflicts(0.2, &s).is_empty());
        assert_eq!(
            failsafe_conflicts(0.06, &s),
            vec![FailsafeConflict {
                sysid: 3,
                param: "BAT_CRIT_THR",
                threshold: 0.07
            }]
        );
        let both = failsafe_conflicts(0.05, &s);
        assert_eq!(
            both.iter().map(|c| c.param).collect::<Vec<_>>(),
            ["BAT_CRIT_THR", "BAT_EMERGEN_THR"],
            "equal is not above"
        );
        s.bat_crit_thr = 0.25;
        s.bat_emergen_thr = f32::NAN;
        let c = failsafe_conflicts(0.2, &s);
        assert_eq!(
            (c.len(), c[0].param, c[0].threshold),
            (1, "BAT_CRIT_THR", 0.25)
        );
    }

    /// A writer the test's log goes into.
    #[derive(Clone, Default)]
    struct Buf(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl std::io::Write for Buf {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn thresholds_are_warned_about_when_they_arrive_or_change() {
        let buf = Buf::default();
        let writer = buf.clone();
        let sub = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_writer(move || writer.clone())
            .finish();
        let mut seen = std::collections::HashMap::new();
        tracing::subscriber::with_default(sub, || {
            let mut s = VehicleState::unknown(2);
            check_failsafe(0.2, &s, &mut seen);
            assert!(seen.is_empty(), "nothing known: nothing checked");
            s.bat_crit_thr = 0.25;
            for _ in 0..3 {
                check_failsafe(0.2, &s, &mut seen); // every sample: one warning
            }
            s.bat_emergen_thr = 0.05;
            check_failsafe(0.2, &s, &mut seen); // changed: checked again
            s.bat_crit_thr = 0.07;
            check_failsafe(0.2, &s, &mut seen); // fine now: no warning
        });
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        let warns: Vec<_> = text.lines().filter(|l| l.contains(" WARN ")).collect();
        assert_eq!(warns.len(), 2, "{text}");
        assert!(
            warns[0].contains("planner.min_soc 0.2 is not above vehicle 2's BAT_CRIT_THR 0.25"),
            "{text}"
        );
        assert_eq!(seen[&2], [Some(0.07), Some(0.05)]);
    }
}

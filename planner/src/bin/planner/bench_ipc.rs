//! `planner bench-ipc`: the IPC benchmarks of BENCHMARKS.md, as markdown
//! tables. Every figure is cross-process, on the contract's real services
//! and QoS (`shared_types::ipc`), in an isolated iceoryx2 domain (a temp
//! root and a prefix of this process's own), so it never meets a running
//! deployment:
//!
//! 1. one-way latency bridge -> planner: a publisher process (this binary,
//!    re-executed as the hidden `bench-ipc-peer`) sends `VehicleState`
//!    samples the way the bridge does (`send_copy`, then `notify()` on the
//!    paired event service) and a subscriber receives them the way the
//!    planner does (`drain_state`), either waiting in a `WaitSet` on the
//!    event or busy-polling;
//! 2. fan-in: N vehicles at R Hz from one publisher (the bridge's
//!    architecture) and from two (the QoS maximum), received by an
//!    event-driven subscriber (as `planner run` waits) and by one polling
//!    every 100 ms (a loop without wake-ups); per-vehicle sequence numbers
//!    count lost samples;
//! 3. state change -> published plan: a real `planner run` process, this
//!    process playing the bridge; from the publish of a mission change
//!    until the plan computed from that state version arrives.
//!
//! Timestamps: the publisher writes `CLOCK_MONOTONIC` in **nanoseconds**
//! into `stamp_us` just before `send_copy` (the bridge writes the same
//! clock in microseconds there; one-way latencies are a few microseconds,
//! so the bench needs the finer unit), and the subscriber subtracts it from
//! its own `CLOCK_MONOTONIC` read after `receive`. `state_version` carries
//! the vehicle's sample number (1, 2, ...), so a gap is a lost sample.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail, ensure};
use clap::{Args, ValueEnum};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use planner::generate::{BUILTIN_SURVEY_TOML, SurveyParams, survey};
use planner::live::Deployment;
use planner::scenario::{MissionSource, build};
use shared_types::ipc::{
    MISSION_QOS, MissionMsg, PLAN_QOS, PlanMsg, PubSubQos, ServiceNames, StationState,
    VEHICLE_STATE_QOS, VehicleState, domain_config, event_service, message_publisher,
    mission_service, plan_service, publish_msg, state_publisher, station_state_service, subscriber,
    vehicle_state_service,
};

use crate::Outcome;
use shared_types::ipc::{drain_state, next_msg};

#[derive(Debug, Args)]
pub struct BenchIpcArgs {
    /// A few seconds in all (the CI smoke): 200 samples, 0.5 s fan-ins, 3 plans.
    #[arg(long)]
    quick: bool,
    /// One-way latency: samples per subscriber kind (default 10000, quick 200).
    #[arg(long)]
    samples: Option<u64>,
    /// One-way latency: samples per second.
    #[arg(long, default_value_t = 1000.0)]
    latency_rate_hz: f64,
    /// Fan-in: vehicles (sysids 1..=N).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u8).range(1..=200))]
    vehicles: u8,
    /// Fan-in: samples per second per vehicle.
    #[arg(long, default_value_t = 50.0)]
    rate_hz: f64,
    /// Fan-in: seconds per run (default 10, quick 0.5).
    #[arg(long)]
    fanin_s: Option<f64>,
    /// State change -> plan: changes timed (default 50, quick 3).
    #[arg(long)]
    changes: Option<usize>,
    /// Run only these parts (default all).
    #[arg(long, value_enum, value_delimiter = ',')]
    only: Vec<Part>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Part {
    Latency,
    Fanin,
    Plan,
}

/// The publisher process of parts 1 and 2 (hidden; started by `bench-ipc`).
#[derive(Debug, Args)]
pub struct PeerArgs {
    #[arg(long)]
    iox_root: String,
    #[arg(long)]
    iox_prefix: String,
    /// Service prefix (`ServiceNames::new`).
    #[arg(long)]
    services: String,
    /// First sysid published; vehicles are first..first+vehicles.
    #[arg(long)]
    first_sysid: u8,
    #[arg(long)]
    vehicles: u8,
    /// Samples per second per vehicle.
    #[arg(long)]
    rate_hz: f64,
    /// Samples per vehicle.
    #[arg(long)]
    count: u64,
    /// Send all vehicles back to back once per period instead of spreading them.
    #[arg(long)]
    burst: bool,
    /// Start once this many subscribers are connected.
    #[arg(long)]
    subscribers: usize,
}

/// `state_version` of the hand-shake samples (ignored by the subscribers).
const WARMUP: u64 = 0;
/// `state_version` of the last sample of a publisher.
const SENTINEL: u64 = u64::MAX;
/// Period of the polling subscriber: a loop that sleeps instead of waiting
/// for the bridge's notifications (`planner run` up to contract v1).
const PLANNER_TICK: Duration = Duration::from_millis(100);

/// `CLOCK_MONOTONIC` in nanoseconds: one clock for all processes of the host.
fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec passed to it, and
    // CLOCK_MONOTONIC exists on every platform iceoryx2 supports.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

// ---------------------------------------------------------------- peer ---

pub fn run_peer(a: PeerArgs) -> anyhow::Result<Outcome> {
    ensure!(
        a.rate_hz.is_finite() && a.rate_hz > 0.0,
        "--rate-hz: expected a positive rate"
    );
    ensure!(
        a.vehicles >= 1 && usize::from(a.first_sysid) + usize::from(a.vehicles) <= 255,
        "--first-sysid/--vehicles: sysids must stay within 1..=254"
    );
    let cfg = domain_config(Some(&a.iox_root), Some(&a.iox_prefix))?;
    let names = ServiceNames::new(&a.services)?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .context("creating the iceoryx2 node")?;
    let publisher = state_publisher(&vehicle_state_service(&node, &names)?)?;
    let notifier = event_service(&node, names.vehicle_state())?
        .notifier_builder()
        .create()
        .context("creating the vehicle_state notifier")?;

    // Hand-shake: send until the expected subscribers are connected.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let mut s = VehicleState::unknown(a.first_sysid);
        s.state_version = WARMUP;
        let reached = publisher.send_copy(s).context("hand-shake send")?;
        notifier.notify().ok();
        if reached >= a.subscribers {
            break;
        }
        ensure!(
            Instant::now() < deadline,
            "only {reached} of {} subscribers connected within 20 s",
            a.subscribers
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(Duration::from_millis(50));

    let n = u64::from(a.vehicles);
    let round = Duration::from_secs_f64(1.0 / a.rate_hz);
    let step = round / u32::from(a.vehicles);
    let mut sample = VehicleState::unknown(a.first_sysid);
    sample.armed = 1;
    sample.landed_state = 2;
    sample.link_ok = 1;
    sample.lat_deg = 50.08;
    sample.lon_deg = 14.42;
    sample.rel_alt_m = 30.0;
    sample.soc = 0.8;
    sample.heartbeat_age_ms = 100;
    let start = Instant::now();
    let mut max_lag = Duration::ZERO;
    let mut send_errors = 0u64;
    for r in 0..a.count {
        for v in 0..n {
            let due = if a.burst {
                start + round * (r as u32)
            } else {
                start + round * (r as u32) + step * (v as u32)
            };
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else {
                max_lag = max_lag.max(now - due);
            }
            sample.sysid = a.first_sysid + v as u8;
            sample.state_version = r + 1;
            sample.stamp_us = now_ns();
            if publisher.send_copy(sample).is_err() {
                send_errors += 1;
            }
            notifier.notify().ok();
        }
    }
    let elapsed = start.elapsed();
    // One period of quiet first, so the last sample does not itself overflow
    // a subscriber's buffer behind a burst.
    std::thread::sleep(round);
    let mut s = VehicleState::unknown(a.first_sysid);
    s.state_version = SENTINEL;
    publisher.send_copy(s).context("sending the last sample")?;
    notifier.notify().ok();
    // Stays until the subscribers had their chance to read the last sample.
    std::thread::sleep(Duration::from_millis(150));
    println!(
        "sent={} elapsed_s={:.3} max_lag_us={} send_errors={}",
        a.count * n,
        elapsed.as_secs_f64(),
        max_lag.as_micros(),
        send_errors
    );
    Ok(Outcome::Done)
}

/// What a publisher process reported on exit.
#[derive(Debug, Default, Clone, Copy)]
struct PeerReport {
    sent: u64,
    elapsed_s: f64,
    max_lag_us: u64,
    send_errors: u64,
}

fn parse_peer_report(out: &str) -> anyhow::Result<PeerReport> {
    let line = out
        .lines()
        .find(|l| l.starts_with("sent="))
        .with_context(|| format!("publisher printed no report: {out:?}"))?;
    let mut r = PeerReport::default();
    for kv in line.split_whitespace() {
        let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
        match k {
            "sent" => r.sent = v.parse()?,
            "elapsed_s" => r.elapsed_s = v.parse()?,
            "max_lag_us" => r.max_lag_us = v.parse()?,
            "send_errors" => r.send_errors = v.parse()?,
            _ => {}
        }
    }
    Ok(r)
}

// ---------------------------------------------------------- subscribers ---

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SubKind {
    /// `WaitSet` on the vehicle_state event service, drain on each wake-up.
    Event,
    /// `receive` in a spin loop: the transport alone.
    Spin,
    /// `node.wait(100 ms)` then drain, as `planner run` does.
    Tick,
}

impl SubKind {
    fn label(self) -> &'static str {
        match self {
            SubKind::Event => "event-driven (WaitSet, as `planner run`)",
            SubKind::Spin => "busy-polling (receive in a spin loop)",
            SubKind::Tick => "polling every 100 ms (no wake-ups)",
        }
    }
}

/// A subscriber: its kind, and a buffer other than the contract's.
type SubSpec = (SubKind, Option<usize>);

/// What one subscriber saw.
#[derive(Debug, Default)]
struct SubStats {
    /// Latency of each measured sample, ns.
    lat_ns: Vec<u64>,
    /// Per sysid: (last sample number, samples received, gaps).
    per_sysid: BTreeMap<u8, (u64, u64, u64)>,
    out_of_order: u64,
    sentinels: usize,
}

impl SubStats {
    fn take(&mut self, s: &VehicleState, now: u64) {
        match s.state_version {
            WARMUP => {}
            SENTINEL => self.sentinels += 1,
            seq => {
                self.lat_ns.push(now.saturating_sub(s.stamp_us));
                let e = self.per_sysid.entry(s.sysid).or_insert((0, 0, 0));
                if seq > e.0 {
                    e.2 += seq - e.0 - 1;
                    e.0 = seq;
                } else {
                    self.out_of_order += 1;
                }
                e.1 += 1;
            }
        }
    }

    fn received(&self) -> u64 {
        self.lat_ns.len() as u64
    }

    /// Samples missing before the last one seen of each vehicle.
    fn gaps(&self) -> u64 {
        self.per_sysid.values().map(|e| e.2).sum()
    }
}

/// Receive on `names`' vehicle_state service until `publishers` sentinels
/// arrived or `timeout` passed. `ready` is signalled once the ports exist.
fn subscribe(
    cfg: &Config,
    names: &ServiceNames,
    (kind, buffer): SubSpec,
    publishers: usize,
    timeout: Duration,
    stop: &AtomicBool,
    ready: mpsc::Sender<()>,
) -> anyhow::Result<SubStats> {
    let node = NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .context("creating the subscriber's node")?;
    let q = VEHICLE_STATE_QOS;
    let (service, qos) = match buffer {
        None => (vehicle_state_service(&node, names)?, q),
        // The contract's QoS with a larger buffer (a proposal, measured here).
        Some(b) => (
            node.service_builder(names.vehicle_state())
                .publish_subscribe::<VehicleState>()
                .history_size(q.history_size)
                .subscriber_max_buffer_size(b)
                .max_publishers(q.max_publishers)
                .max_subscribers(q.max_subscribers)
                .max_nodes(q.max_nodes)
                .open_or_create()
                .context("creating vehicle_state with a larger buffer")?,
            PubSubQos {
                subscriber_max_buffer_size: b,
                ..q
            },
        ),
    };
    let sub = subscriber(&service, &qos)?;
    let listener = event_service(&node, names.vehicle_state())?
        .listener_builder()
        .create()
        .context("creating the vehicle_state listener")?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .context("creating the waitset")?;
    let _guard = waitset
        .attach_notification(&listener)
        .context("attaching the listener")?;
    ready.send(()).ok();
    let mut st = SubStats::default();
    let deadline = Instant::now() + timeout;
    while st.sentinels < publishers && Instant::now() < deadline && !stop.load(Ordering::Relaxed) {
        match kind {
            SubKind::Event => {
                waitset
                    .wait_and_process_once_with_timeout(
                        |_| {
                            listener.try_wait(|_| {}).ok();
                            CallbackProgression::Continue
                        },
                        Duration::from_millis(100),
                    )
                    .context("waiting on the waitset")?;
            }
            SubKind::Spin => std::hint::spin_loop(),
            SubKind::Tick => {
                node.wait(PLANNER_TICK).ok();
            }
        }
        drain_state(&sub, |s| st.take(&s, now_ns()));
    }
    Ok(st)
}

// ------------------------------------------------------------- helpers ---

/// A child process stopped (SIGTERM, then SIGKILL) when dropped.
struct Proc(Option<Child>);

impl Proc {
    /// Waits up to `timeout` for a clean exit; returns its stdout.
    fn finish(mut self, timeout: Duration) -> anyhow::Result<String> {
        let mut child = self.0.take().context("process already finished")?;
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = child.try_wait()? {
                let mut out = String::new();
                if let Some(mut o) = child.stdout.take() {
                    o.read_to_string(&mut out)?;
                }
                ensure!(status.success(), "a benchmark process failed: {status}");
                return Ok(out);
            }
            if Instant::now() >= deadline {
                stop(&mut child);
                bail!("a benchmark process did not finish within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            stop(c);
        }
    }
}

/// SIGTERM (iceoryx2 nodes then remove their files), SIGKILL after 3 s.
fn stop(c: &mut Child) {
    if let Ok(pid) = i32::try_from(c.id()) {
        // SAFETY: signals our own child, which we have not reaped yet.
        unsafe { libc::kill(pid, libc::SIGTERM) };
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        if matches!(c.try_wait(), Ok(Some(_))) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    c.kill().ok();
    c.wait().ok();
}

/// The isolated iceoryx2 domain of this run, removed on drop.
struct Domain {
    dir: PathBuf,
    root: String,
    prefix: String,
    cfg: Config,
}

impl Domain {
    fn new() -> anyhow::Result<Domain> {
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("planner-bench-ipc-{pid}"));
        let iox = dir.join("iox");
        std::fs::create_dir_all(&iox).with_context(|| format!("creating {}", iox.display()))?;
        let root = format!("{}/", iox.display());
        let prefix = format!("dpbipc{pid}_");
        let cfg = domain_config(Some(&root), Some(&prefix))?;
        Ok(Domain {
            dir,
            root,
            prefix,
            cfg,
        })
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        // SAFETY: the prefix is this process's own, and every process and
        // node of the domain has ended by now.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.cfg) };
        // Files a killed process may have left under our unique prefix.
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    std::fs::remove_file(e.path()).ok();
                }
            }
        }
        std::fs::remove_dir_all(&self.dir).ok();
    }
}

fn exe() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("finding this program's own executable")
}

/// Nearest-rank percentile of sorted values.
fn pct(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn fmt_ns(ns: u64) -> String {
    if ns < 1_000_000 {
        format!("{:.1} µs", ns as f64 / 1e3)
    } else {
        format!("{:.2} ms", ns as f64 / 1e6)
    }
}

/// p50 | p90 | p99 | max cells.
fn dist(lat: &mut [u64]) -> String {
    lat.sort_unstable();
    if lat.is_empty() {
        return "- | - | - | -".into();
    }
    format!(
        "{} | {} | {} | {}",
        fmt_ns(pct(lat, 0.5)),
        fmt_ns(pct(lat, 0.9)),
        fmt_ns(pct(lat, 0.99)),
        fmt_ns(*lat.last().unwrap_or(&0))
    )
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn machine() -> String {
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpus} CPUs ({model})")
}

/// One run of parts 1 and 2: publisher processes plus subscriber threads.
struct Run<'a> {
    dom: &'a Domain,
    services: &'a str,
    /// (first sysid, vehicles) per publisher process.
    publishers: Vec<(u8, u8)>,
    rate_hz: f64,
    count: u64,
    burst: bool,
    /// Subscriber threads: kind, and a buffer other than the contract's.
    subs: Vec<SubSpec>,
}

/// The publishers' reports and what each subscriber saw.
type RunOutput = (Vec<PeerReport>, Vec<(SubSpec, SubStats)>);

impl Run<'_> {
    fn go(&self) -> anyhow::Result<RunOutput> {
        let names = ServiceNames::new(self.services)?;
        let seconds = self.count as f64 / self.rate_hz;
        let timeout = Duration::from_secs_f64(seconds + 30.0);
        let stop = AtomicBool::new(false);
        std::thread::scope(|scope| {
            let (tx, rx) = mpsc::channel();
            let handles: Vec<_> = self
                .subs
                .iter()
                .map(|&kind| {
                    let tx = tx.clone();
                    let names = &names;
                    let cfg = &self.dom.cfg;
                    let n = self.publishers.len();
                    let stop = &stop;
                    (
                        kind,
                        scope.spawn(move || subscribe(cfg, names, kind, n, timeout, stop, tx)),
                    )
                })
                .collect();
            drop(tx);
            let publish = || -> anyhow::Result<Vec<PeerReport>> {
                for _ in &self.subs {
                    if rx.recv_timeout(Duration::from_secs(20)).is_err() {
                        bail!("a subscriber did not start");
                    }
                }
                self.publish(timeout)
            };
            let published = publish();
            if published.is_err() {
                stop.store(true, Ordering::Relaxed);
            }
            let mut failure = None;
            let mut stats = Vec::new();
            for (kind, h) in handles {
                match h.join() {
                    Ok(Ok(s)) => stats.push((kind, s)),
                    Ok(Err(e)) => failure = failure.or(Some(e)),
                    Err(_) => failure = failure.or(Some(anyhow::anyhow!("a subscriber panicked"))),
                }
            }
            match (published, failure) {
                (Err(e), _) | (Ok(_), Some(e)) => Err(e),
                (Ok(reports), None) => Ok((reports, stats)),
            }
        })
    }

    /// Starts the publisher processes and waits for their reports.
    fn publish(&self, timeout: Duration) -> anyhow::Result<Vec<PeerReport>> {
        let mut procs = Vec::new();
        for &(first, vehicles) in &self.publishers {
            let mut cmd = Command::new(exe()?);
            cmd.arg("bench-ipc-peer")
                .args(["--iox-root", &self.dom.root])
                .args(["--iox-prefix", &self.dom.prefix])
                .args(["--services", self.services])
                .args(["--first-sysid", &first.to_string()])
                .args(["--vehicles", &vehicles.to_string()])
                .args(["--rate-hz", &self.rate_hz.to_string()])
                .args(["--count", &self.count.to_string()])
                .args(["--subscribers", &self.subs.len().to_string()])
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit());
            if self.burst {
                cmd.arg("--burst");
            }
            procs.push(Proc(Some(
                cmd.spawn().context("starting the publisher process")?,
            )));
        }
        let mut reports = Vec::new();
        for p in procs {
            reports.push(p.finish(timeout).and_then(|out| parse_peer_report(&out))?);
        }
        Ok(reports)
    }
}

// ------------------------------------------------------------ the parts ---

fn part_latency(dom: &Domain, samples: u64, rate_hz: f64) -> anyhow::Result<()> {
    println!("### One-way latency bridge -> planner\n");
    println!(
        "`VehicleState` (120 B) from a publisher process to a subscriber process, {samples} samples \
         at {rate_hz} Hz (1 vehicle; `send_copy` + `notify()` as the bridge, `drain_state` as the \
         planner); receive time minus the `CLOCK_MONOTONIC` stamp written just before `send_copy`.\n"
    );
    println!("| subscriber | rate | received | lost | p50 | p90 | p99 | max |");
    println!("|---|---|---|---|---|---|---|---|");
    // The 100 ms poll at a rate whose samples fit its buffer, so none is lost.
    let tick_rate = rate_hz.min(200.0);
    let tick_samples = ((samples as f64 * tick_rate / rate_hz).round() as u64).max(1);
    for (i, (kind, rate, count)) in [
        (SubKind::Event, rate_hz, samples),
        (SubKind::Spin, rate_hz, samples),
        (SubKind::Tick, tick_rate, tick_samples),
    ]
    .into_iter()
    .enumerate()
    {
        let services = format!("lat{i}/");
        let run = Run {
            dom,
            services: &services,
            publishers: vec![(1, 1)],
            rate_hz: rate,
            count,
            burst: false,
            subs: vec![(kind, None)],
        };
        let (reports, mut stats) = run.go()?;
        let sent: u64 = reports.iter().map(|r| r.sent).sum();
        let (_, st) = &mut stats[0];
        let lost = sent.saturating_sub(st.received());
        println!(
            "| {} | {rate} Hz | {} | {} | {} |",
            kind.label(),
            st.received(),
            lost,
            dist(&mut st.lat_ns)
        );
    }
    println!();
    Ok(())
}

fn part_fanin(dom: &Domain, vehicles: u8, rate_hz: f64, seconds: f64) -> anyhow::Result<()> {
    let count = (rate_hz * seconds).round().max(1.0) as u64;
    let total = f64::from(vehicles) * rate_hz;
    println!(
        "### Fan-in: {vehicles} vehicles x {rate_hz} Hz ({total:.0} samples/s) for {seconds} s\n"
    );
    println!(
        "Subscribers of one row group run at once, on the contract's QoS (vehicle_state: buffer {} per \
         publisher connection, history {}, publishers {}: the bridge alone). `lost` = sent - received; \
         `gaps` = holes in a vehicle's sample numbers (a lost sample before its last one seen).\n",
        VEHICLE_STATE_QOS.subscriber_max_buffer_size,
        VEHICLE_STATE_QOS.history_size,
        VEHICLE_STATE_QOS.max_publishers
    );
    println!(
        "| publishers | sending | subscriber | sent | received | lost | gaps | vehicles with loss | p50 | p90 | p99 | max | publisher max lag |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let contract = vec![(SubKind::Event, None), (SubKind::Tick, None)];
    type Layout<'a> = (&'a str, Vec<(u8, u8)>, bool, Vec<SubSpec>);
    let layouts: Vec<Layout> = vec![
        (
            "1 (as the bridge)",
            vec![(1, vehicles)],
            false,
            contract.clone(),
        ),
        (
            "1 (as the bridge)",
            vec![(1, vehicles)],
            true,
            contract.clone(),
        ),
    ];
    for (i, (label, publishers, burst, subs)) in layouts.into_iter().enumerate() {
        let services = format!("fan{i}/");
        let run = Run {
            dom,
            services: &services,
            publishers,
            rate_hz,
            count,
            burst,
            subs,
        };
        let (reports, mut stats) = run.go()?;
        let sent: u64 = reports.iter().map(|r| r.sent).sum();
        let lag = reports.iter().map(|r| r.max_lag_us).max().unwrap_or(0);
        let sending = if burst {
            "each period, all vehicles back to back"
        } else {
            "spread evenly"
        };
        for ((kind, buffer), st) in &mut stats {
            let lost = sent.saturating_sub(st.received());
            let lossy = st.per_sysid.values().filter(|e| e.1 < count).count()
                + (usize::from(vehicles).saturating_sub(st.per_sysid.len()));
            let sub = match buffer {
                None => kind.label().to_string(),
                Some(b) => format!("{}, buffer {b} (proposed QoS)", kind.label()),
            };
            println!(
                "| {label} | {sending} | {sub} | {sent} | {} | {lost} | {} | {lossy} | {} | {} |",
                st.received(),
                st.gaps(),
                dist(&mut st.lat_ns),
                fmt_ns(lag * 1000)
            );
        }
    }
    // More publisher ports than the QoS allows are refused at creation.
    let names = ServiceNames::new("fanports/")?;
    let node = NodeBuilder::new()
        .config(&dom.cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    let svc = vehicle_state_service(&node, &names)?;
    let mut ports = Vec::new();
    let refusal = loop {
        match state_publisher(&svc) {
            Ok(p) => ports.push(p),
            Err(e) => break e.to_string(),
        }
        if ports.len() >= usize::from(vehicles) {
            break "none".into();
        }
    };
    println!(
        "\nOne publisher port per vehicle: port {} of {vehicles} refused: {refusal}.\n",
        ports.len() + 1
    );
    Ok(())
}

/// The `plan published` log lines of `planner run`: plan_id -> solve_ms.
fn parse_plan_log(line: &str) -> Option<(u64, f64)> {
    let mut clean = String::with_capacity(line.len());
    let mut esc = false;
    for c in line.chars() {
        if esc {
            if c.is_ascii_alphabetic() {
                esc = false;
            }
        } else if c == '\u{1b}' {
            esc = true;
        } else {
            clean.push(c);
        }
    }
    if !clean.contains("plan published") {
        return None;
    }
    let field = |k: &str| {
        clean
            .split_whitespace()
            .find_map(|t| t.strip_prefix(k).and_then(|v| v.strip_prefix('=')))
    };
    Some((
        field("plan_id")?.parse().ok()?,
        field("solve_ms")?.parse().ok()?,
    ))
}

type Pub<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
type Notify = iceoryx2::port::notifier::Notifier<ipc::Service>;

/// This process as the bridge of part 3: the bridge's ports and rates.
struct FakeBridge<'a> {
    vehicles: &'a Pub<VehicleState>,
    vehicle_notify: &'a Notify,
    stations: &'a Pub<StationState>,
    station_notify: &'a Notify,
    missions: &'a Pub<[u8]>,
    mission_notify: &'a Notify,
    station_states: &'a [StationState],
    tick: u64,
    next_tick: Instant,
}

impl FakeBridge<'_> {
    fn send_vehicle(&self, s: &VehicleState) -> anyhow::Result<()> {
        let mut s = *s;
        s.stamp_us = now_ns() / 1000;
        self.vehicles.send_copy(s)?;
        self.vehicle_notify.notify().ok();
        Ok(())
    }

    fn send_mission(&self, m: &MissionMsg) -> anyhow::Result<()> {
        publish_msg(self.missions, m)?;
        self.mission_notify.notify().ok();
        Ok(())
    }

    /// Bridge rates: vehicles 10 Hz, stations 1 Hz, missions every 5 s.
    fn tick(&mut self, states: &[VehicleState], missions: &[MissionMsg]) -> anyhow::Result<()> {
        if Instant::now() < self.next_tick {
            return Ok(());
        }
        self.next_tick += Duration::from_millis(100);
        for s in states {
            self.send_vehicle(s)?;
        }
        if self.tick.is_multiple_of(10) {
            for s in self.station_states {
                self.stations.send_copy(*s)?;
                self.station_notify.notify().ok();
            }
        }
        if self.tick.is_multiple_of(50) {
            for m in missions {
                self.send_mission(m)?;
            }
        }
        self.tick += 1;
        Ok(())
    }
}

fn part_plan(dom: &Domain, changes: usize) -> anyhow::Result<()> {
    let params: SurveyParams =
        toml::from_str(BUILTIN_SURVEY_TOML).context("the built-in survey parameters")?;
    let g = survey(&params).map_err(|e| anyhow::anyhow!("built-in survey: {e}"))?;
    let scn = build(
        &g.scenario,
        "survey".as_ref(),
        MissionSource::Memory(&g.missions),
        "survey",
    )?;
    let deployment =
        Deployment::for_scenario(&scn, 14540, 14600).context("the survey has no origin")?;
    let config = dom.dir.join("deployment.toml");
    std::fs::write(&config, toml::to_string(&deployment)?)
        .with_context(|| format!("writing {}", config.display()))?;
    let names = ServiceNames::new(&deployment.ipc.prefix)?;

    let node = NodeBuilder::new()
        .config(&dom.cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    let vehicles = state_publisher(&vehicle_state_service(&node, &names)?)?;
    let stations = state_publisher(&station_state_service(&node, &names)?)?;
    let missions = message_publisher(&mission_service(&node, &names)?, &MISSION_QOS)?;
    let notifier = |name| -> anyhow::Result<_> {
        Ok(event_service(&node, name)?.notifier_builder().create()?)
    };
    let vehicle_notify = notifier(names.vehicle_state())?;
    let station_notify = notifier(names.station_state())?;
    let mission_notify = notifier(names.mission())?;
    let plans = subscriber(&plan_service(&node, &names)?, &PLAN_QOS)?;
    let plan_listener = event_service(&node, names.plan())?
        .listener_builder()
        .create()?;

    let duration = 60.0 + changes as f64 * 2.0;
    let mut child = Command::new(exe()?)
        .args(["run", "--config"])
        .arg(&config)
        .args(["--iox-root", &dom.root, "--iox-prefix", &dom.prefix])
        .args(["--duration-s", &duration.to_string()])
        .env("RUST_LOG", "planner=info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting `planner run`")?;
    let stderr = child.stderr.take().context("planner run's stderr")?;
    let proc = Proc(Some(child));
    let (tx, solve_rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(x) = parse_plan_log(&line) {
                tx.send(x).ok();
            } else if line.contains("ERROR") || line.contains("WARN") || line.starts_with("error") {
                eprintln!("planner run: {line}");
            }
        }
    });

    // The fleet at take-off, as the live planner test publishes it.
    let mut states: Vec<VehicleState> = g
        .scenario
        .uavs
        .iter()
        .enumerate()
        .map(|(i, u)| {
            let mut s = VehicleState::unknown(u.id as u8);
            s.lat_deg = u.position[0];
            s.lon_deg = u.position[1];
            s.rel_alt_m = 0.0;
            s.soc = 1.0;
            s.link_ok = 1;
            s.mission_version = 1;
            s.state_version = 100 + i as u64;
            s
        })
        .collect();
    let mut mission_msgs: Vec<MissionMsg> = g
        .scenario
        .uavs
        .iter()
        .zip(&g.missions)
        .map(|(u, m)| MissionMsg {
            sysid: u.id as u8,
            mission_version: 1,
            opaque_id: 0,
            items: m.1.clone(),
        })
        .collect();
    let station_states: Vec<StationState> = g
        .scenario
        .stations
        .iter()
        .map(|st| {
            let mut s = StationState::unknown(st.id as u8);
            s.charged = st.batteries as u8;
            s.state_version = 7;
            s
        })
        .collect();
    let mut bridge = FakeBridge {
        vehicles: &vehicles,
        vehicle_notify: &vehicle_notify,
        stations: &stations,
        station_notify: &station_notify,
        missions: &missions,
        mission_notify: &mission_notify,
        station_states: &station_states,
        tick: 0,
        next_tick: Instant::now(),
    };
    // Waits for a plan based on at least `version`, playing the bridge meanwhile.
    let wait_plan = |bridge: &mut FakeBridge<'_>,
                     version: u64,
                     timeout: Duration,
                     states: &[VehicleState],
                     missions: &[MissionMsg]|
     -> anyhow::Result<(PlanMsg, u64)> {
        let deadline = Instant::now() + timeout;
        loop {
            bridge.tick(states, missions)?;
            while let Some(p) = next_msg::<PlanMsg>(&plans) {
                if p.based_on_state_version >= version {
                    return Ok((p, now_ns()));
                }
            }
            ensure!(
                Instant::now() < deadline,
                "no plan based on state version {version} within {timeout:?}"
            );
            plan_listener
                .timed_wait(|_| {}, Duration::from_millis(5))
                .ok();
        }
    };

    let (first, _) = wait_plan(
        &mut bridge,
        0,
        Duration::from_secs(30),
        &states,
        &mission_msgs,
    )?;
    let mut version = 200u64.max(first.based_on_state_version + 1);
    let mut e2e = Vec::new();
    let mut plan_ids = Vec::new();
    for i in 0..changes {
        // Changes 250-350 ms apart: `planner run` plans at most every
        // 200 ms (a burst is planned for once), so each one is planned for
        // as it comes; the offset walks through its 100 ms idle tick.
        let settle = Instant::now() + Duration::from_millis(250 + (i as u64 * 37) % 100);
        while Instant::now() < settle {
            bridge.tick(&states, &mission_msgs)?;
            while next_msg::<PlanMsg>(&plans).is_some() {}
            std::thread::sleep(Duration::from_millis(2));
        }
        // The material change: a vehicle's mission changed (new version).
        let j = i % states.len();
        version += 1;
        mission_msgs[j].mission_version += 1;
        states[j].mission_version = mission_msgs[j].mission_version;
        states[j].state_version = version;
        let t0 = now_ns();
        bridge.send_mission(&mission_msgs[j])?;
        bridge.send_vehicle(&states[j])?;
        let (plan, t1) = wait_plan(
            &mut bridge,
            version,
            Duration::from_secs(10),
            &states,
            &mission_msgs,
        )?;
        e2e.push(t1.saturating_sub(t0));
        plan_ids.push(plan.plan_id);
    }
    drop(proc);
    reader.join().ok();
    let solve: BTreeMap<u64, f64> = solve_rx.try_iter().collect();
    let mut solve_ns: Vec<u64> = plan_ids
        .iter()
        .filter_map(|id| solve.get(id))
        .map(|ms| (ms * 1e6) as u64)
        .collect();
    let mut rest: Vec<u64> = e2e
        .iter()
        .zip(&plan_ids)
        .filter_map(|(&t, id)| solve.get(id).map(|ms| t.saturating_sub((ms * 1e6) as u64)))
        .collect();

    println!("### State change -> published plan\n");
    println!(
        "A real `planner run` process on the built-in survey ({} UAVs, {} stations); this process \
         plays the bridge (vehicles 10 Hz, stations 1 Hz, missions every 5 s, each `send` \
         followed by `notify()`). Each of {changes} changes publishes a vehicle's new mission \
         version and its state with a new `state_version`; timed from that publish until a \
         `PlanMsg` with `based_on_state_version` >= it arrives. `solve` is the planner's \
         `solve_ms` from its `plan published` log line.\n",
        states.len(),
        station_states.len()
    );
    println!("| measure | samples | p50 | p90 | p99 | max |");
    println!("|---|---|---|---|---|---|");
    println!(
        "| state change -> plan received | {} | {} |",
        e2e.len(),
        dist(&mut e2e)
    );
    println!(
        "| of which solve | {} | {} |",
        solve_ns.len(),
        dist(&mut solve_ns)
    );
    println!(
        "| the rest (wake-up, change detection, scenario, IPC) | {} | {} |",
        rest.len(),
        dist(&mut rest)
    );
    println!();
    Ok(())
}

pub fn run(a: BenchIpcArgs) -> anyhow::Result<Outcome> {
    ensure!(
        a.rate_hz.is_finite() && a.rate_hz > 0.0 && a.rate_hz <= 10_000.0,
        "--rate-hz: expected a rate in (0, 10000]"
    );
    ensure!(
        a.latency_rate_hz.is_finite() && a.latency_rate_hz > 0.0 && a.latency_rate_hz <= 100_000.0,
        "--latency-rate-hz: expected a rate in (0, 100000]"
    );
    let samples = a
        .samples
        .unwrap_or(if a.quick { 200 } else { 10_000 })
        .max(1);
    let fanin_s = a.fanin_s.unwrap_or(if a.quick { 0.5 } else { 10.0 });
    ensure!(
        fanin_s.is_finite() && fanin_s > 0.0 && fanin_s <= 3600.0,
        "--fanin-s: expected seconds in (0, 3600]"
    );
    let changes = a.changes.unwrap_or(if a.quick { 3 } else { 50 }).max(1);
    let want = |p| a.only.is_empty() || a.only.contains(&p);

    let dom = Domain::new()?;
    println!(
        "## planner bench-ipc{}\n",
        if a.quick { " --quick" } else { "" }
    );
    println!(
        "{}; load average {} at start; iceoryx2 0.10 (ipc::Service), an isolated domain.\n",
        machine(),
        loadavg()
    );
    let started = Instant::now();
    if want(Part::Latency) {
        part_latency(&dom, samples, a.latency_rate_hz)?;
    }
    if want(Part::Fanin) {
        part_fanin(&dom, a.vehicles, a.rate_hz, fanin_s)?;
    }
    if want(Part::Plan) {
        part_plan(&dom, changes)?;
    }
    println!(
        "Load average {} at the end; {:.1} s in all.",
        loadavg(),
        started.elapsed().as_secs_f64()
    );
    Ok(Outcome::Done)
}

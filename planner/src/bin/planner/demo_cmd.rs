//! `planner demo`: the whole live chain in one command. Starts the
//! simulator, the bridge and the live planner as separate processes in an
//! isolated iceoryx2 domain on a generated survey scenario (or a scenario
//! file), shows the fleet's progress once a second, stops every child and
//! removes the domain's shared memory at the end, and prints a summary
//! (optionally as JSON).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use comfy_table::{Table, presets::UTF8_FULL_CONDENSED};
use droneport_mav::px4::AutoMode;
use iceoryx2::prelude::*;
use planner::generate::{BUILTIN_SURVEY_TOML, SurveyParams, survey};
use planner::live::Deployment;
use planner::mission::wpl::write_wpl;
use planner::model::Scenario;
use planner::report;
use planner::scenario::to_toml;
use planner::search::{Limits, Planner};
use shared_types::PlanStatus;
use shared_types::ipc::{
    PLAN_QOS, PlanMsg, STATION_STATE_QOS, SWAP_STATUS_QOS, ServiceNames, StationState, SwapPhase,
    SwapStatus, VEHICLE_STATE_QOS, VehicleState, domain_config, plan_service,
    station_state_service, subscriber, swap_status_service, vehicle_state_service,
};

use crate::Outcome;
use shared_types::ipc::{drain_state, next_msg};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Fleet size of the generated survey (default: the built-in survey's 4).
    #[arg(long, conflicts_with = "scenario")]
    uavs: Option<usize>,
    /// Stations of the generated survey (default: the built-in survey's 3).
    #[arg(long, conflicts_with = "scenario")]
    stations: Option<usize>,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 30.0)]
    speedup: f64,
    /// Fly this scenario (FORMAT.md, geodetic) instead of the generated survey.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Write the summary as JSON to this file.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Give up after this many wall-clock seconds.
    #[arg(long, default_value_t = 600.0)]
    timeout_s: f64,
    /// Keep the run directory (scenario, deployment, logs) at the end even
    /// on success (a failed run always keeps it).
    #[arg(long)]
    keep_run_dir: bool,
    /// Start even when the offline plan of the fleet is infeasible or
    /// unsolved (the demo refuses by default: such a run cannot complete).
    #[arg(long)]
    force: bool,
    /// End the run as stalled when no vehicle has made progress (mission
    /// item, position, swap phase, SoC) for this many simulated seconds
    /// (and at least 15 s of wall time).
    #[arg(long, default_value_t = 300.0, value_name = "S")]
    stall_s: f64,
}

/// Why the run ended, as the summary says it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
enum EndReason {
    #[serde(rename = "completed")]
    Completed,
    #[serde(rename = "stalled")]
    Stalled,
    #[serde(rename = "timeout")]
    Timeout,
    #[serde(rename = "child exited")]
    ChildExited,
    /// Ctrl-C or SIGTERM.
    #[serde(rename = "interrupted")]
    Interrupted,
}

/// What the demo prints at the end and writes with `--summary-json`.
#[derive(Debug, Clone, serde::Serialize)]
struct Summary {
    missions_total: usize,
    missions_completed: usize,
    swaps_planned: usize,
    swaps_done: usize,
    /// Lowest SoC reported while armed; `null` if no UAV ever armed.
    min_soc_seen: Option<f64>,
    min_soc_allowed: f64,
    sim_time_s: f64,
    wall_time_s: f64,
    end_reason: EndReason,
}

/// Telemetry rounds SoC to whole percent.
const SOC_TOLERANCE: f64 = 0.02;
/// A SoC rise this large on the ground is a battery swap (a pack never
/// charges in a vehicle; swaps as early as 0.82 -> 1.0 happen).
const SWAP_JUMP: f32 = 0.05;
/// A run is stalled only after this much wall time without progress too.
const STALL_MIN_WALL: Duration = Duration::from_secs(15);
/// MAV_LANDED_STATE_ON_GROUND.
const ON_GROUND: u8 = 1;
/// Above this speedup the simulator does not require a GCS heartbeat.
const GCS_SPEEDUP_LIMIT: f64 = 4.0;

pub fn run(a: DemoArgs) -> anyhow::Result<Outcome> {
    let started = Instant::now();
    if !(a.speedup.is_finite() && a.speedup > 0.0) {
        bail!("--speedup: expected a number > 0, got {}", a.speedup);
    }
    if !(a.timeout_s.is_finite() && a.timeout_s > 0.0) {
        bail!("--timeout-s: expected a number > 0, got {}", a.timeout_s);
    }
    if !(a.stall_s.is_finite() && a.stall_s > 0.0) {
        bail!("--stall-s: expected a number > 0, got {}", a.stall_s);
    }
    let pid = std::process::id();
    let run_dir = std::env::temp_dir().join(format!(
        "droneport-demo-{pid}-{}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis())
    ));
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("{}: cannot create the run directory", run_dir.display()))?;
    // A failed run's logs are kept to be read; `run_in` says whether it failed.
    let mut keep = false;
    let result = run_in(&a, &run_dir, started, &mut keep);
    let keep = keep || a.keep_run_dir;
    if keep {
        eprintln!("run directory kept: {}", run_dir.display());
    } else {
        let _ = std::fs::remove_dir_all(&run_dir);
    }
    result
}

fn run_in(
    a: &DemoArgs,
    run_dir: &Path,
    started: Instant,
    keep: &mut bool,
) -> anyhow::Result<Outcome> {
    let pid = std::process::id();
    let (scenario_path, scn) = scenario(a, run_dir)?;
    let Some(_) = scn.origin else {
        bail!(
            "{}: the demo flies geodetic scenarios only (FORMAT.md `origin`)",
            scenario_path.display()
        );
    };
    if !go_no_go(a, &scn)? {
        return Ok(Outcome::NoPlan);
    }
    let (sim_bin, bridge_bin) = sibling_binaries()?;
    let bridge_help = bridge_help(&bridge_bin);
    let start_missions = bridge_help.contains("--start-missions");
    if !start_missions {
        eprintln!(
            "warning: {} has no --start-missions: the vehicles will not take off, so no mission \
             will start",
            bridge_bin.display()
        );
    }

    let n_uav = scn.uavs.len();
    let n_station = scn.stations.len();
    let (vehicle_port, station_port) = free_ports(pid, n_uav, n_station)?;
    let deployment = Deployment::for_scenario(&scn, vehicle_port, station_port)
        .context("the scenario has no geodetic origin")?;
    let deployment_path = run_dir.join("deployment.toml");
    std::fs::write(&deployment_path, toml::to_string(&deployment)?)
        .with_context(|| format!("{}: cannot write", deployment_path.display()))?;
    let iox_root = run_dir.join("iox");
    std::fs::create_dir_all(&iox_root)?;
    let iox_root = format!("{}/", iox_root.display());
    let iox_prefix = format!("dpt_demo_{pid}_");
    let cfg = domain_config(Some(&iox_root), Some(&iox_prefix))?;
    let names = ServiceNames::new(&deployment.ipc.prefix)?;

    let log_path = |name: &str| run_dir.join(format!("{name}.log"));
    println!(
        "droneport demo: {} ({} UAVs, {} stations) at {}x",
        scn.name, n_uav, n_station, a.speedup
    );
    println!(
        "  run directory {} (logs: sim.log, bridge.log, planner.log)",
        run_dir.display()
    );
    println!(
        "  iceoryx2 domain {iox_root} prefix {iox_prefix}; UDP ports {vehicle_port}+ (vehicles), \
         {station_port}+ (stations)"
    );

    // From here on a failure (an error included) keeps the logs.
    *keep = true;
    let mut children = Children::default();
    // The monitor's node first: its signal handler turns Ctrl-C into a clean stop.
    let monitored = {
        let node = NodeBuilder::new()
            .config(&cfg)
            .create::<ipc::Service>()
            .context("creating the iceoryx2 node")?;
        let spawned = (|| -> anyhow::Result<()> {
            let mut sim = Command::new(&sim_bin);
            sim.arg("--scenario")
                .arg(&scenario_path)
                .arg("--speedup")
                .arg(a.speedup.to_string())
                // PX4 SITL's API link: the vehicles send to the ports the
                // bridge binds (`udpin`, the deployment's endpoints); their
                // own ports are ephemeral, nobody dials them.
                .arg("--vehicle-remote-port")
                .arg(vehicle_port.to_string())
                .arg("--vehicle-bind-port")
                .arg("0")
                .arg("--station-base-port")
                .arg(station_port.to_string());
            if a.speedup > GCS_SPEEDUP_LIMIT {
                // Above the limit the bridge's 1 Hz GCS heartbeat is seconds
                // of simulated time apart: PX4's 10 s data-link-loss
                // failsafe would fire.
                sim.arg("--no-gcs-required");
            }
            children.spawn("sim", sim, &log_path("sim"))?;
            let mut bridge = Command::new(&bridge_bin);
            bridge.arg("--config").arg(&deployment_path).args([
                "--iox-root",
                &iox_root,
                "--iox-prefix",
                &iox_prefix,
            ]);
            if start_missions {
                bridge.arg("--start-missions");
            }
            if bridge_help.contains("--time-scale") {
                // Its time limits in wall time, for a simulator running faster.
                bridge.arg("--time-scale").arg(a.speedup.to_string());
            }
            children.spawn("bridge", bridge, &log_path("bridge"))?;
            let mut planner = Command::new(std::env::current_exe()?);
            planner
                .arg("run")
                .arg("--config")
                .arg(&deployment_path)
                .args(["--iox-root", &iox_root, "--iox-prefix", &iox_prefix])
                .arg("--time-scale")
                .arg(a.speedup.to_string());
            children.spawn("planner", planner, &log_path("planner"))?;
            Ok(())
        })();
        let sim_started = Instant::now();
        match spawned {
            Ok(()) => monitor(&node, &names, a, &scn, &mut children, run_dir, sim_started),
            Err(e) => Err(e),
        }
    };
    // Every node of the domain is gone once the children are.
    children.stop();
    cleanup_domain(&cfg, &iox_prefix);
    let mut m = monitored?;
    m.summary.wall_time_s = started.elapsed().as_secs_f64();
    print_summary(&m, &scn);
    if let Some(path) = &a.summary_json {
        std::fs::write(path, serde_json::to_string_pretty(&m.summary)? + "\n")
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let s = &m.summary;
    let ok = s.end_reason == EndReason::Completed
        && m.child_failure.is_none()
        && s.missions_completed == s.missions_total
        && s.min_soc_seen
            .is_some_and(|q| q >= s.min_soc_allowed - SOC_TOLERANCE);
    *keep = !ok;
    Ok(if ok { Outcome::Done } else { Outcome::NoPlan })
}

/// Plans the fleet offline as `planner plan` does, with the limits the live
/// planner gets, and says whether to start: a fleet with no plan cannot
/// complete, so flying it only shows UAVs running out of battery. Prints
/// the plan's status, and the planner's reason when there is none.
fn go_no_go(a: &DemoArgs, scn: &Scenario) -> anyhow::Result<bool> {
    let mut limits = Limits::default();
    // What `planner run` reads from the deployment the demo writes, and
    // the reserve it keeps.
    let deployment = Deployment::for_scenario(scn, 0, 0);
    if let Some(n) = deployment.as_ref().and_then(|d| d.planner.max_nodes) {
        limits.max_nodes = n.max(1);
    }
    let live = deployment.map(|d| droneport_model::live::with_live_reserve(scn, &d));
    let scn = live.as_ref().unwrap_or(scn);
    let sol = Planner::new(limits).solve(scn);
    let plan = report::plan_file(scn, &sol);
    match sol.status {
        PlanStatus::Optimal | PlanStatus::Feasible => {
            println!(
                "offline plan: {}, {} swaps ({:.0} ms)",
                sol.status.as_str(),
                plan.objective.as_ref().map_or(0, |o| o.swaps),
                plan.stats.solve_ms
            );
            Ok(true)
        }
        PlanStatus::Infeasible | PlanStatus::Unsolved => {
            print!("offline plan: {}", report::tables(&plan));
            if a.force {
                println!("starting anyway (--force): the missions cannot all complete");
                Ok(true)
            } else {
                println!(
                    "not starting: the fleet has no plan ({}); --force starts it anyway",
                    sol.status.as_str()
                );
                Ok(false)
            }
        }
    }
}

/// The scenario file the simulator loads, and the scenario itself.
fn scenario(a: &DemoArgs, run_dir: &Path) -> anyhow::Result<(PathBuf, Scenario)> {
    if let Some(path) = &a.scenario {
        let path =
            std::path::absolute(path).with_context(|| format!("{}: bad path", path.display()))?;
        let scn = planner::scenario::load(&path)?;
        return Ok((path, scn));
    }
    let mut p: SurveyParams = toml::from_str(BUILTIN_SURVEY_TOML)?;
    if let Some(n) = a.uavs {
        p.uavs = n;
    }
    if let Some(n) = a.stations {
        p.stations = n;
    }
    let g = survey(&p).map_err(|e| anyhow::anyhow!("--uavs/--stations: {e}"))?;
    for (name, items) in &g.missions {
        let path = run_dir.join(name);
        std::fs::write(&path, write_wpl(items))
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let path = run_dir.join(format!("{}.toml", p.name));
    std::fs::write(&path, to_toml(&g.scenario))
        .with_context(|| format!("{}: cannot write", path.display()))?;
    let scn = planner::scenario::load(&path)?;
    Ok((path, scn))
}

/// `droneport-sim` and `bridge` beside this executable; under `cargo run`
/// (`$CARGO` set) they are built when missing.
fn sibling_binaries() -> anyhow::Result<(PathBuf, PathBuf)> {
    let exe = std::env::current_exe().context("finding the planner executable")?;
    let dir = exe
        .parent()
        .context("the planner executable has no directory")?;
    let sim = dir.join(format!("droneport-sim{}", std::env::consts::EXE_SUFFIX));
    let bridge = dir.join(format!("bridge{}", std::env::consts::EXE_SUFFIX));
    if sim.exists() && bridge.exists() {
        return Ok((sim, bridge));
    }
    let release = exe.to_string_lossy().contains("/release/");
    let build_cmd = format!(
        "cargo build{} -p simulator -p bridge",
        if release { " --release" } else { "" }
    );
    let Some(cargo) = std::env::var_os("CARGO") else {
        bail!(
            "{} or {} is missing: build them with `{build_cmd}`",
            sim.display(),
            bridge.display()
        );
    };
    eprintln!("building the simulator and the bridge: {build_cmd}");
    let mut cmd = Command::new(cargo);
    cmd.arg("build");
    if release {
        cmd.arg("--release");
    }
    cmd.args(["-p", "simulator", "-p", "bridge", "--manifest-path"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml"));
    // Into the target directory this executable lives in.
    if let Some(target) = dir.parent() {
        cmd.env("CARGO_TARGET_DIR", target);
    }
    let status = cmd.status().context("running cargo")?;
    if !status.success() || !sim.exists() || !bridge.exists() {
        bail!(
            "could not build {} and {}: run `{build_cmd}`",
            sim.display(),
            bridge.display()
        );
    }
    Ok((sim, bridge))
}

/// `bridge --help`, to see which options this build has.
fn bridge_help(bridge: &Path) -> String {
    Command::new(bridge)
        .arg("--help")
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default()
}

/// A base port for the vehicles and one for the stations, from the pid in
/// steps of 200 (so demos started side by side do not overlap), on ports
/// nobody has bound (checked by binding them for a moment).
fn free_ports(pid: u32, n_uav: usize, n_station: usize) -> anyhow::Result<(u16, u16)> {
    const STRIDE: u32 = 200;
    let span = (n_uav + n_station) as u32;
    if span > STRIDE {
        bail!("{span} vehicles and stations: at most {STRIDE} supported");
    }
    let mut slot = pid % STRIDE;
    for _ in 0..20 {
        let base = 20000 + slot * STRIDE;
        let free = (0..span).all(|i| {
            u16::try_from(base + i)
                .ok()
                .is_some_and(|p| std::net::UdpSocket::bind(("127.0.0.1", p)).is_ok())
        });
        if free {
            return Ok((base as u16, (base + n_uav as u32) as u16));
        }
        slot = (slot + 37) % STRIDE;
    }
    bail!("no {span} free UDP ports found on 127.0.0.1")
}

/// The child processes, stopped in [`Children::stop`].
#[derive(Default)]
struct Children(Vec<(&'static str, Child, PathBuf)>);

impl Children {
    fn spawn(&mut self, name: &'static str, mut cmd: Command, log: &Path) -> anyhow::Result<()> {
        let file = std::fs::File::create(log)
            .with_context(|| format!("{}: cannot create", log.display()))?;
        cmd.stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file);
        if std::env::var_os("RUST_LOG").is_none() {
            cmd.env("RUST_LOG", "info");
        }
        cmd.env("NO_COLOR", "1");
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {name} ({:?})", cmd.get_program()))?;
        self.0.push((name, child, log.to_path_buf()));
        Ok(())
    }

    /// The first child that has exited, with how.
    fn exited(&mut self) -> Option<String> {
        self.0.iter_mut().find_map(|(name, c, log)| {
            c.try_wait()
                .ok()
                .flatten()
                .map(|st| format!("{name} exited early ({st}); see {}", log.display()))
        })
    }

    /// SIGTERM to every child still running, SIGKILL after 3 s.
    fn stop(&mut self) {
        for (_, c, _) in &mut self.0 {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = Command::new("kill")
                    .args(["-TERM", &c.id().to_string()])
                    .stderr(Stdio::null())
                    .status();
            }
        }
        let until = Instant::now() + Duration::from_secs(3);
        for (name, c, _) in &mut self.0 {
            loop {
                match c.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() >= until => {
                        eprintln!("{name} did not stop on SIGTERM: killing it");
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        }
        self.0.clear();
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Remove what the domain left: dead nodes' resources (a child that had to
/// be killed), the global management segment, and any file with the
/// domain's prefix in /dev/shm.
fn cleanup_domain(cfg: &iceoryx2::config::Config, prefix: &str) {
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    for view in dead {
        if let Err(e) = view.blocking_remove_stale_resources(Duration::from_secs(1)) {
            tracing::warn!("removing a dead node's resources: {e:?}");
        }
    }
    // SAFETY: the prefix is this demo's own and every node of it is gone.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(cfg) };
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for f in dir.flatten() {
            if f.file_name().to_string_lossy().starts_with(prefix) {
                tracing::warn!("removing leftover {}", f.path().display());
                let _ = std::fs::remove_file(f.path());
            }
        }
    }
}

/// What the monitor saw of one UAV.
#[derive(Debug, Default)]
struct UavTrack {
    last: Option<VehicleState>,
    /// Flew its mission's last item.
    reached_last: bool,
    completed: bool,
    swaps_done: usize,
    /// The bridge's latest swap status for it.
    swap: Option<SwapStatus>,
    /// Swaps the bridge reported failed: (plan id, Pk, what it did and why).
    failed: Vec<(u64, Option<u16>, String)>,
}

impl UavTrack {
    fn update_swap(&mut self, w: SwapStatus) {
        if w.phase() == Some(SwapPhase::Failed) {
            let key = (w.plan_id, w.pk());
            if !self.failed.iter().any(|f| (f.0, f.1) == key) {
                let what = format!("{:?}: {}", w.safe_action(), w.reason());
                self.failed.push((key.0, key.1, what));
            }
        }
        self.swap = Some(w);
    }

    /// The swap under way: "ToStation 201"; "-" when none (waiting for
    /// Pk counts as none: the UAV is on its mission).
    fn swap_phase(&self) -> String {
        match self.swap.as_ref().and_then(|w| w.phase().map(|p| (w, p))) {
            Some((w, p)) if p.is_started() && !p.is_final() => format!("{p:?} {}", w.station),
            _ => "-".into(),
        }
    }

    fn update(&mut self, s: VehicleState) {
        if let (Some(prev), Some(now)) = (self.last.as_ref().and_then(|p| p.soc()), s.soc())
            && now - prev > SWAP_JUMP
            && (s.landed_state == ON_GROUND || !s.is_armed())
        {
            self.swaps_done += 1;
        }
        let at_last = s.mission_count > 0 && s.mission_seq + 1 >= s.mission_count;
        if s.is_armed() && at_last {
            self.reached_last = true;
        }
        let on_ground = !s.is_armed() && s.landed_state <= ON_GROUND;
        let holding_at_end = s.is_armed()
            && at_last
            && AutoMode::from_custom_mode(s.custom_mode) == Some(AutoMode::Loiter);
        if self.reached_last && (on_ground || holding_at_end) {
            self.completed = true;
        }
        self.last = Some(s);
    }
}

/// What counts as a vehicle making progress: its mission item, its
/// position to within [`PROGRESS_M`], its swap phase, its SoC (whole percent,
/// as telemetry reports it).
#[derive(Debug, Clone, PartialEq)]
struct Progress {
    seq: u16,
    /// Station and phase, not the plan id: a replan is not progress.
    swap: Option<(u8, Option<SwapPhase>)>,
    soc_pct: Option<i32>,
    /// Where it was last seen to move from: `[lat, lon, alt]`.
    at: [f64; 3],
}

/// A position change below this is noise, not progress.
const PROGRESS_M: f64 = 1.0;

impl Progress {
    fn of(t: &UavTrack) -> Option<Progress> {
        let s = t.last.as_ref()?;
        Some(Progress {
            seq: s.mission_seq,
            swap: t.swap.as_ref().map(|w| (w.station, w.phase())),
            soc_pct: s.soc().map(|q| (q * 100.0).round() as i32),
            at: [s.lat_deg, s.lon_deg, s.rel_alt_m],
        })
    }

    /// Whether `now` is progress over `self` (equirectangular distance:
    /// exact enough over a metre).
    fn advanced(&self, now: &Progress) -> bool {
        const M_PER_DEG: f64 = 111_320.0;
        let dn = (now.at[0] - self.at[0]) * M_PER_DEG;
        let de = (now.at[1] - self.at[1]) * M_PER_DEG * self.at[0].to_radians().cos();
        let du = now.at[2] - self.at[2];
        let moved = (dn * dn + de * de + du * du).sqrt() > PROGRESS_M;
        moved || now.seq != self.seq || now.swap != self.swap || now.soc_pct != self.soc_pct
    }
}

struct Monitored {
    summary: Summary,
    child_failure: Option<String>,
    why: String,
    /// Swaps the bridge reported failed: (UAV, plan id, Pk, what and why).
    swaps_failed: Vec<(u8, u64, Option<u16>, String)>,
}

fn monitor(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
    a: &DemoArgs,
    scn: &Scenario,
    children: &mut Children,
    run_dir: &Path,
    sim_started: Instant,
) -> anyhow::Result<Monitored> {
    let vehicles = subscriber(&vehicle_state_service(node, names)?, &VEHICLE_STATE_QOS)?;
    let stations = subscriber(&station_state_service(node, names)?, &STATION_STATE_QOS)?;
    let plans = subscriber(&plan_service(node, names)?, &PLAN_QOS)?;
    let swaps = subscriber(&swap_status_service(node, names)?, &SWAP_STATUS_QOS)?;
    let mut uavs: BTreeMap<u8, UavTrack> = scn
        .uavs
        .iter()
        .map(|u| (u.id, UavTrack::default()))
        .collect();
    let mut st: BTreeMap<u8, StationState> = BTreeMap::new();
    let mut plan: Option<PlanMsg> = None;
    let mut plan_at: Option<Instant> = None;
    let mut progress: BTreeMap<u8, Progress> = BTreeMap::new();
    // Simulated second of the last progress of any vehicle (0: the start),
    // and its wall-clock instant.
    let mut progressed_s = 0.0f64;
    let mut progressed_at = Instant::now();
    let mut done_at_plan = 0usize;
    let mut min_soc: Option<f64> = None;
    let tty = std::io::stdout().is_terminal();
    let mut last_print: Option<Instant> = None;
    let deadline = Instant::now() + Duration::from_secs_f64(a.timeout_s);
    let mut child_failure = None;
    let sim_now = || sim_started.elapsed().as_secs_f64() * a.speedup;
    let (end, why) = loop {
        if node.wait(Duration::from_millis(100)).is_err() {
            break (EndReason::Interrupted, "interrupted".to_string());
        }
        drain_state(&vehicles, |s: VehicleState| {
            if s.is_armed()
                && let Some(q) = s.soc()
            {
                let q = f64::from(q);
                min_soc = Some(min_soc.map_or(q, |m| m.min(q)));
            }
            if let Some(t) = uavs.get_mut(&s.sysid) {
                t.update(s);
            }
        });
        drain_state(&stations, |s: StationState| {
            st.insert(s.sysid, s);
        });
        drain_state(&swaps, |w: SwapStatus| {
            if let Some(t) = uavs.get_mut(&w.uav) {
                t.update_swap(w);
            }
        });
        while let Some(p) = next_msg::<PlanMsg>(&plans) {
            done_at_plan = uavs.values().map(|t| t.swaps_done).sum();
            plan = Some(p);
            plan_at = Some(Instant::now());
        }
        for (id, t) in &uavs {
            let Some(p) = Progress::of(t) else { continue };
            if progress.get(id).is_none_or(|old| old.advanced(&p)) {
                progress.insert(*id, p);
                progressed_s = sim_now();
                progressed_at = Instant::now();
            }
        }
        let now = Instant::now();
        let plan_age = plan_at.map(|t| now - t);
        if last_print.is_none_or(|t| now - t >= Duration::from_secs(1)) {
            last_print = Some(now);
            let sim_s = sim_started.elapsed().as_secs_f64() * a.speedup;
            if tty {
                print!("\x1b[2J\x1b[H");
                println!(
                    "{}",
                    render_table(sim_s, &uavs, &st, plan.as_ref(), plan_age, run_dir)
                );
            } else {
                println!(
                    "{}",
                    render_line(sim_s, &uavs, &st, plan.as_ref(), plan_age)
                );
            }
        }
        if uavs.values().all(|t| t.completed) {
            break (EndReason::Completed, "every mission completed".into());
        }
        let idle_s = sim_now() - progressed_s;
        // Simulated time here is wall time times the speedup: on a loaded
        // machine a slow start-up is no stall, so some wall time must pass
        // too.
        if idle_s >= a.stall_s && progressed_at.elapsed() >= STALL_MIN_WALL {
            break (
                EndReason::Stalled,
                format!("stalled: no vehicle made progress for {idle_s:.0} s simulated"),
            );
        }
        if now >= deadline {
            break (EndReason::Timeout, "timeout".into());
        }
        if let Some(e) = children.exited() {
            child_failure = Some(e);
            break (EndReason::ChildExited, "a child process exited".into());
        }
    };
    let swaps_done: usize = uavs.values().map(|t| t.swaps_done).sum();
    let summary = Summary {
        missions_total: uavs.len(),
        missions_completed: uavs.values().filter(|t| t.completed).count(),
        swaps_planned: plan.as_ref().map_or(0, |p| p.swaps.len()) + done_at_plan,
        swaps_done,
        min_soc_seen: min_soc,
        min_soc_allowed: scn.min_soc,
        sim_time_s: sim_started.elapsed().as_secs_f64() * a.speedup,
        wall_time_s: 0.0,
        end_reason: end,
    };
    let swaps_failed = uavs
        .iter()
        .flat_map(|(id, t)| t.failed.iter().map(|(p, k, w)| (*id, *p, *k, w.clone())))
        .collect();
    Ok(Monitored {
        summary,
        child_failure,
        why,
        swaps_failed,
    })
}

fn pct(q: Option<f32>) -> String {
    q.map_or("-".into(), |q| format!("{:.0} %", q * 100.0))
}

fn next_swap(plan: Option<&PlanMsg>, uav: u8) -> String {
    plan.and_then(|p| p.swaps.iter().find(|s| s.uav == uav))
        .map_or("-".into(), |s| {
            format!(
                "st {} after wp {}{}",
                s.station,
                s.after_waypoint,
                s.mission_seq
                    .map_or(String::new(), |q| format!(" (seq {q})"))
            )
        })
}

/// The live planner's latest status and how long ago (wall clock) it came:
/// "plan optimal 3 s ago", "no plan yet".
fn plan_status(plan: Option<&PlanMsg>, age: Option<Duration>) -> String {
    match (plan, age) {
        (Some(p), Some(age)) => {
            format!("plan {} {:.0} s ago", p.status.as_str(), age.as_secs_f64())
        }
        _ => "no plan yet".into(),
    }
}

fn landed_str(s: &VehicleState) -> &'static str {
    match s.landed_state {
        1 => "ground",
        2 => "air",
        3 => "takeoff",
        4 => "landing",
        _ => "?",
    }
}

fn render_table(
    sim_s: f64,
    uavs: &BTreeMap<u8, UavTrack>,
    st: &BTreeMap<u8, StationState>,
    plan: Option<&PlanMsg>,
    plan_age: Option<Duration>,
    run_dir: &Path,
) -> String {
    let mut out = format!(
        "droneport demo, simulated {:.0}:{:02.0}; logs in {}\n",
        (sim_s / 60.0).floor(),
        sim_s % 60.0,
        run_dir.display()
    );
    let mut vt = Table::new();
    vt.load_preset(UTF8_FULL_CONDENSED).set_header(vec![
        "UAV",
        "link",
        "armed",
        "landed",
        "item",
        "SoC",
        "swaps",
        "swapping",
        "next swap",
        "done",
    ]);
    for (id, t) in uavs {
        let row = match &t.last {
            None => vec![
                id.to_string(),
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                t.swaps_done.to_string(),
                t.swap_phase(),
                next_swap(plan, *id),
                "".into(),
            ],
            Some(s) => vec![
                id.to_string(),
                if s.is_link_ok() { "ok" } else { "lost" }.into(),
                if s.is_armed() { "yes" } else { "no" }.into(),
                landed_str(s).into(),
                format!("{}/{}", s.mission_seq, s.mission_count),
                pct(s.soc()),
                t.swaps_done.to_string(),
                t.swap_phase(),
                next_swap(plan, *id),
                if t.completed { "yes" } else { "" }.into(),
            ],
        };
        vt.add_row(row);
    }
    out.push_str(&format!("{vt}\n"));
    let mut stt = Table::new();
    stt.load_preset(UTF8_FULL_CONDENSED)
        .set_header(vec!["station", "charged/slots", "swapping"]);
    for s in st.values() {
        stt.add_row(vec![
            s.sysid.to_string(),
            format!("{}/{}", s.charged, s.slots),
            if s.swap_in_progress != 0 {
                format!("uav {}", s.swap_uav)
            } else {
                "-".into()
            },
        ]);
    }
    out.push_str(&format!("{stt}\n"));
    out.push_str(&match plan {
        None => "plan: none yet".into(),
        Some(p) => format!(
            "plan {} ({}): {} swaps ahead, energy {:.4} SoC",
            p.plan_id,
            plan_status(Some(p), plan_age),
            p.swaps.len(),
            p.energy_soc
        ),
    });
    out
}

fn render_line(
    sim_s: f64,
    uavs: &BTreeMap<u8, UavTrack>,
    st: &BTreeMap<u8, StationState>,
    plan: Option<&PlanMsg>,
    plan_age: Option<Duration>,
) -> String {
    let mut out = format!("t_sim={sim_s:.0}s | {}", plan_status(plan, plan_age));
    for (id, t) in uavs {
        match &t.last {
            None => out.push_str(&format!(" | uav{id} -")),
            Some(s) => out.push_str(&format!(
                " | uav{id} {} {} {} item {}/{} soc {} swap {} next {}{}",
                if s.is_link_ok() { "ok" } else { "lost" },
                if s.is_armed() { "armed" } else { "disarmed" },
                landed_str(s),
                s.mission_seq,
                s.mission_count,
                pct(s.soc()),
                t.swap_phase(),
                next_swap(plan, *id),
                if t.completed { " done" } else { "" }
            )),
        }
    }
    for s in st.values() {
        out.push_str(&format!(
            " | st{} {}/{}{}",
            s.sysid,
            s.charged,
            s.slots,
            if s.swap_in_progress != 0 {
                format!(" swapping uav{}", s.swap_uav)
            } else {
                String::new()
            }
        ));
    }
    out
}

fn print_summary(m: &Monitored, scn: &Scenario) {
    let s = &m.summary;
    println!();
    println!("demo ended: {}", m.why);
    if let Some(e) = &m.child_failure {
        println!("  {e}");
    }
    println!(
        "  missions completed {}/{}",
        s.missions_completed, s.missions_total
    );
    println!(
        "  swaps planned {}, done {}, failed {}",
        s.swaps_planned,
        s.swaps_done,
        m.swaps_failed.len()
    );
    for (uav, plan_id, pk, what) in &m.swaps_failed {
        let pk = pk.map_or("P0".into(), |k| format!("seq {k}"));
        println!("    uav {uav} (plan {plan_id}, {pk}): {what}");
    }
    match s.min_soc_seen {
        Some(q) => println!(
            "  lowest SoC seen {:.1} % (min SoC {:.1} %){}",
            q * 100.0,
            scn.min_soc * 100.0,
            if q >= scn.min_soc - SOC_TOLERANCE {
                ""
            } else {
                ": BELOW THE MINIMUM"
            }
        ),
        None => println!(
            "  lowest SoC seen: no UAV armed (min SoC {:.1} %)",
            scn.min_soc * 100.0
        ),
    }
    println!(
        "  simulated {:.0} s in {:.1} s wall",
        s.sim_time_s, s.wall_time_s
    );
}

//! The fault tests' rig: the simulator, the bridge and the live planner as
//! separate processes (real UDP on loopback, iceoryx2 in a domain of its
//! own: `--iox-root` / `--iox-prefix`), a monitor in this process on the
//! vehicle, station, swap_status and plan services, and the clean-up and
//! shared-memory check at the end.
//!
//! The deployment (what the bridge and planner believe) is written from
//! the nominal scenario; the simulator may fly another one (a fault: a UAV
//! draining faster, a slower swap, fewer batteries) or get fault options.

pub mod monitor;
pub mod procs;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use planner::generate::{BUILTIN_SURVEY_TOML, SurveyParams, survey};
use planner::live::Deployment;
use planner::scenario::ScenarioFile;
use shared_types::ipc::{
    PLAN_QOS, PlanMsg, STATION_STATE_QOS, SWAP_STATUS_QOS, ServiceNames, StationState, SwapStatus,
    VEHICLE_STATE_QOS, VehicleState, domain_config, drain_state, next_msg, plan_service,
    station_state_service, subscriber, swap_status_service, vehicle_state_service,
};

pub use monitor::{End, Monitor};
use procs::{Proc, bin, free_ports};

/// Simulated seconds per wall second of every fault run.
pub const SPEEDUP: f64 = 60.0;
/// Rigs running at once: 2 cores, three processes each.
const PARALLEL: usize = 2;
/// Once every UAV has ended safely (or every one is down, disarmed), this
/// much simulated time more is watched (a UAV waiting on a pad must stay
/// there, one that landed elsewhere gets no more chances).
const SETTLE_S: f64 = 60.0;

static SLOTS: AtomicU32 = AtomicU32::new(0);
static RUNNING: (Mutex<usize>, Condvar) = (Mutex::new(0), Condvar::new());

/// A place among the [`PARALLEL`] rigs allowed at once.
struct Seat;

impl Seat {
    fn take() -> Seat {
        let (m, cv) = &RUNNING;
        let mut n = m.lock().unwrap_or_else(|e| e.into_inner());
        while *n >= PARALLEL {
            n = cv.wait(n).unwrap_or_else(|e| e.into_inner());
        }
        *n += 1;
        Seat
    }
}

impl Drop for Seat {
    fn drop(&mut self) {
        let (m, cv) = &RUNNING;
        *m.lock().unwrap_or_else(|e| e.into_inner()) -= 1;
        cv.notify_one();
    }
}

/// The survey fleet of `config/survey.toml`, changed by `edit`.
pub fn survey_params(edit: impl FnOnce(&mut SurveyParams)) -> SurveyParams {
    let mut p: SurveyParams = toml::from_str(BUILTIN_SURVEY_TOML).unwrap();
    edit(&mut p);
    p
}

/// A change to the scenario the simulator flies (the fault).
pub type SimEdit = Box<dyn Fn(&mut ScenarioFile)>;

/// How a fault run is set up.
pub struct Setup {
    pub name: String,
    /// The fleet as the deployment (bridge, planner) knows it.
    pub fleet: SurveyParams,
    /// What the simulator flies instead (the same when `None`).
    pub sim_edit: Option<SimEdit>,
    /// Options for the simulator (fault injection).
    pub sim_args: Vec<String>,
    /// Start the live planner.
    pub planner: bool,
    /// Give up after this much wall time.
    pub timeout: Duration,
}

impl Setup {
    /// The built-in survey, nothing changed, with the planner.
    pub fn survey(name: &str) -> Setup {
        Setup {
            name: name.into(),
            fleet: survey_params(|_| {}),
            sim_edit: None,
            sim_args: Vec::new(),
            planner: true,
            timeout: Duration::from_secs(150),
        }
    }
}

/// A running fault run.
pub struct Rig {
    pub name: String,
    pub dir: tempfile::TempDir,
    pub sim: Proc,
    pub bridge: Proc,
    pub planner: Proc,
    pub mon: Monitor,
    cfg: iceoryx2::config::Config,
    iox_root: PathBuf,
    prefix: String,
    node: Option<Node<ipc::Service>>,
    subs: Option<Subs>,
    names: ServiceNames,
    started: Instant,
    deadline: Instant,
    settled_at: Option<f64>,
    _seat: Seat,
}

struct Subs {
    vehicles: iceoryx2::port::subscriber::Subscriber<ipc::Service, VehicleState, ()>,
    stations: iceoryx2::port::subscriber::Subscriber<ipc::Service, StationState, ()>,
    swaps: iceoryx2::port::subscriber::Subscriber<ipc::Service, SwapStatus, ()>,
    plans: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ()>,
}

impl Rig {
    /// Writes the scenarios and the deployment, starts the simulator, the
    /// bridge (`--start-missions`, as the demo) and, if set up, the planner.
    pub fn start(s: Setup) -> Rig {
        let seat = Seat::take();
        let dir = tempfile::tempdir().unwrap();
        let g = survey(&s.fleet).unwrap_or_else(|e| panic!("{}: survey: {e}", s.name));
        for (name, items) in &g.missions {
            std::fs::write(
                dir.path().join(name),
                planner::mission::wpl::write_wpl(items),
            )
            .unwrap();
        }
        let nominal = dir.path().join("nominal.toml");
        std::fs::write(&nominal, planner::scenario::to_toml(&g.scenario)).unwrap();
        let scn = planner::scenario::load(&nominal).unwrap();
        let sim_scn = match &s.sim_edit {
            None => nominal.clone(),
            Some(edit) => {
                let mut f = g.scenario.clone();
                edit(&mut f);
                let p = dir.path().join("simulated.toml");
                std::fs::write(&p, planner::scenario::to_toml(&f)).unwrap();
                planner::scenario::load(&p)
                    .unwrap_or_else(|e| panic!("{}: simulated scenario: {e}", s.name));
                p
            }
        };
        let slot = SLOTS.fetch_add(1, Ordering::Relaxed);
        let (vport, sport) = free_ports(slot, scn.uavs.len(), scn.stations.len());
        let deployment = Deployment::for_scenario(&scn, vport, sport).expect("geodetic");
        let config = dir.path().join("deployment.toml");
        std::fs::write(&config, toml::to_string(&deployment).unwrap()).unwrap();
        let iox_root = dir.path().join("iox");
        std::fs::create_dir_all(&iox_root).unwrap();
        let root = format!("{}/", iox_root.display());
        let prefix = format!("dpf_{}_{slot}_", std::process::id());
        let cfg = domain_config(Some(&root), Some(&prefix)).unwrap();
        let names = ServiceNames::new(&deployment.ipc.prefix).unwrap();
        let speed = SPEEDUP.to_string();
        let log = |n: &str| dir.path().join(format!("{n}.log"));
        let str_of = |p: &Path| p.display().to_string();

        let mut sim_args = vec![
            "--scenario".into(),
            str_of(&sim_scn),
            "--speedup".into(),
            speed.clone(),
            "--vehicle-remote-port".into(),
            vport.to_string(),
            "--vehicle-bind-port".into(),
            "0".into(),
            "--station-base-port".into(),
            sport.to_string(),
            "--no-gcs-required".into(),
        ];
        sim_args.extend(s.sim_args.iter().cloned());
        let iox = [
            "--iox-root".to_string(),
            root.clone(),
            "--iox-prefix".into(),
            prefix.clone(),
        ];
        let mut bridge_args = vec!["--config".into(), str_of(&config)];
        bridge_args.extend(iox.iter().cloned());
        bridge_args.extend([
            "--start-missions".into(),
            "--time-scale".into(),
            speed.clone(),
        ]);
        let mut planner_args = vec!["run".into(), "--config".into(), str_of(&config)];
        planner_args.extend(iox.iter().cloned());
        planner_args.extend(["--time-scale".into(), speed]);

        let mut rig = Rig {
            name: s.name.clone(),
            sim: Proc::new("droneport-sim", bin("droneport-sim"), sim_args, log("sim")),
            bridge: Proc::new("bridge", bin("bridge"), bridge_args, log("bridge")),
            planner: Proc::new("planner", bin("planner"), planner_args, log("planner")),
            mon: Monitor::new(scn),
            dir,
            cfg,
            iox_root,
            prefix,
            node: None,
            subs: None,
            names,
            started: Instant::now(),
            deadline: Instant::now() + s.timeout,
            settled_at: None,
            _seat: seat,
        };
        let node = NodeBuilder::new()
            .config(&rig.cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let n = &rig.names;
        rig.subs = Some(Subs {
            vehicles: subscriber(
                &vehicle_state_service(&node, n).unwrap(),
                &VEHICLE_STATE_QOS,
            )
            .unwrap(),
            stations: subscriber(
                &station_state_service(&node, n).unwrap(),
                &STATION_STATE_QOS,
            )
            .unwrap(),
            swaps: subscriber(&swap_status_service(&node, n).unwrap(), &SWAP_STATUS_QOS).unwrap(),
            plans: subscriber(&plan_service(&node, n).unwrap(), &PLAN_QOS).unwrap(),
        });
        rig.node = Some(node);
        rig.sim.start();
        rig.bridge.start();
        if s.planner {
            rig.planner.start();
        }
        rig.started = Instant::now();
        rig.deadline = rig.started + s.timeout;
        rig
    }

    /// Simulated seconds since the start (wall time times the speedup).
    pub fn t_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64() * SPEEDUP
    }

    /// Takes in every sample waiting, then sleeps 10 ms.
    pub fn step(&mut self) {
        let t = self.t_s();
        let subs = self.subs.as_ref().expect("subscribed");
        let mon = &mut self.mon;
        drain_state(&subs.vehicles, |s: VehicleState| mon.vehicle(t, s));
        drain_state(&subs.stations, |s: StationState| mon.station(t, s));
        drain_state(&subs.swaps, |w: SwapStatus| mon.swap_status(t, w));
        while let Some(p) = next_msg::<PlanMsg>(&subs.plans) {
            mon.plan(t, &p);
        }
        for p in [&mut self.sim, &mut self.bridge, &mut self.planner] {
            if let Some(e) = p.exited() {
                self.mon.violation(t, e);
                p.kill9();
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }

    /// Steps until `f` holds (true), the run is over (false: timeout, or
    /// every UAV ended safely and stayed so for [`SETTLE_S`]).
    pub fn run_until(&mut self, mut f: impl FnMut(&Rig) -> bool) -> bool {
        loop {
            self.step();
            if f(self) {
                return true;
            }
            if self.over() {
                return false;
            }
        }
    }

    /// Steps for `sim_s` simulated seconds (or until the run is over).
    pub fn run_for(&mut self, sim_s: f64) {
        let until = self.t_s() + sim_s;
        self.run_until(|r| r.t_s() >= until);
    }

    /// Steps until the run is over.
    pub fn run_to_end(&mut self) {
        self.run_until(|_| false);
    }

    fn over(&mut self) -> bool {
        if Instant::now() >= self.deadline {
            return true;
        }
        if self.mon.all_settled() || self.mon.all_down() {
            let t = self.t_s();
            let since = *self.settled_at.get_or_insert(t);
            t - since >= SETTLE_S
        } else {
            self.settled_at = None;
            false
        }
    }

    /// SIGKILLs the bridge, removes what its dead node left (as the next
    /// start of any node of the domain may), starts it again after
    /// `down_s` simulated seconds (same command line: `--start-missions`
    /// too). Returns the kill's time.
    pub fn kill_and_restart_bridge(&mut self, down_s: f64) -> f64 {
        let t = self.t_s();
        self.bridge.kill9();
        self.run_for(down_s);
        self.remove_dead_nodes();
        self.mon.bridge_start += 1;
        self.bridge.start();
        t
    }

    /// SIGKILLs the planner and starts it again after `down_s` simulated
    /// seconds. Returns the kill's time.
    pub fn kill_and_restart_planner(&mut self, down_s: f64) -> f64 {
        let t = self.t_s();
        self.planner.kill9();
        self.run_for(down_s);
        self.remove_dead_nodes();
        self.planner.start();
        t
    }

    fn remove_dead_nodes(&self) {
        let mut dead = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.cfg, |state| {
            if let NodeState::Dead(view) = state {
                dead.push(view);
            }
            CallbackProgression::Continue
        });
        for view in dead {
            let _ = view.blocking_remove_stale_resources(Duration::from_secs(1));
        }
    }

    /// Stops every process (SIGTERM: each removes its own shared memory),
    /// checks that none had to be killed and that nothing of the domain is
    /// left, and returns the report.
    pub fn finish(mut self) -> Report {
        let t = self.t_s();
        let mut problems = Vec::new();
        for p in [&mut self.planner, &mut self.bridge, &mut self.sim] {
            if !p.stop() {
                problems.push(format!("{} did not stop on SIGTERM", p.name));
            }
        }
        self.subs = None;
        self.node = None;
        self.remove_dead_nodes();
        // SAFETY: the prefix is this rig's own and every node of it is gone.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.cfg) };
        let mut left: Vec<String> = std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&self.prefix))
                    .collect()
            })
            .unwrap_or_default();
        left.extend(files_under(&self.iox_root));
        if !left.is_empty() {
            problems.push(format!("left in /dev/shm or the iox root: {left:?}"));
        }
        let ends = self
            .mon
            .uavs
            .keys()
            .map(|id| (*id, self.mon.end_of(*id)))
            .collect();
        let logs = format!(
            "--- bridge.log (tail)\n{}\n--- planner.log (tail)\n{}\n--- sim.log (tail)\n{}",
            tail(&self.bridge.log(), 60),
            tail(&self.planner.log(), 30),
            tail(&self.sim.log(), 20)
        );
        Report {
            name: self.name.clone(),
            t_s: t,
            wall_s: self.started.elapsed().as_secs_f64(),
            min_soc: self.mon.fleet_min_soc(),
            ends,
            violations: self.mon.violation_lines(),
            problems,
            logs,
            keep: self.dir.keep(),
        }
    }
}

fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(d) = std::fs::read_dir(dir) {
        for e in d.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else {
                out.push(p.display().to_string());
            }
        }
    }
    out
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// What a fault run showed.
pub struct Report {
    pub name: String,
    pub t_s: f64,
    pub wall_s: f64,
    pub min_soc: Option<f64>,
    pub ends: Vec<(u8, End)>,
    pub violations: Vec<String>,
    pub problems: Vec<String>,
    logs: String,
    /// The run directory (logs, scenarios, deployment), removed when the
    /// run passes.
    pub keep: PathBuf,
}

impl Report {
    /// Prints the result line and asserts every invariant; a failing run
    /// keeps its directory and says where.
    pub fn assert_safe(&self, recovery: &str) {
        let unsafe_ends: Vec<String> = self
            .ends
            .iter()
            .filter_map(|(id, e)| match e {
                End::Unsafe(w) => Some(format!("UAV {id}: {w}")),
                _ => None,
            })
            .collect();
        eprintln!(
            "FAULT {}: lowest SoC {}, recovery {recovery}, ends {:?}, {:.0} s simulated in \
             {:.0} s",
            self.name,
            self.min_soc.map_or("-".into(), |q| format!("{q:.2}")),
            self.ends,
            self.t_s,
            self.wall_s
        );
        let mut all = self.violations.clone();
        all.extend(self.problems.iter().cloned());
        all.extend(unsafe_ends);
        if all.is_empty() {
            let _ = std::fs::remove_dir_all(&self.keep);
            return;
        }
        panic!(
            "{}: {} broken:\n  {}\nrun directory kept: {}\n{}",
            self.name,
            all.len(),
            all.join("\n  "),
            self.keep.display(),
            self.logs
        );
    }
}

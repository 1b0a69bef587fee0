//! `bridge`: the I/O shell around the sans-IO `bridge::core::Bridge`. One link (UDP,
//! TCP or serial)
//! per vehicle and station of the deployment, MAVLink 2 framing, a
//! GCS heartbeat at 1 Hz; vehicle, station and mission state published on
//! the iceoryx2 services of `shared_types::ipc`; plans received and each
//! vehicle's next swap executed by a `bridge::swap::SwapExecutor`.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use bridge::core::{Bridge, BridgeOptions, Publication, Transmit};
use bridge::link::{Endpoint, Frame, Link, LinkGuard, LinkOptions, LocalIds};
use bridge::persist::TimestampFile;
use bridge::protocol::{Millis, Peer};
use clap::Parser;
use droneport_model::deployment::Deployment;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shared_types::ipc::{
    MISSION_QOS, MissionMsg, PLAN_QOS, PlanMsg, ReceiveMsgError, SenderPin, ServiceNames,
    StationState, SwapStatus, VehicleState, domain_config, event_service, message_publisher,
    mission_service, node_is_alive, plan_service, publish_msg, receive_msg_from, restrict_to_owner,
    state_publisher, station_state_service, subscriber, swap_status_service, vehicle_state_service,
};

#[derive(Parser, Debug)]
#[command(
    version,
    about = "MAVLink 2 bridge: PX4 vehicles and Droneport stations to the iceoryx2 services"
)]
struct Args {
    /// Deployment file (droneport_model::deployment::Deployment).
    #[arg(long, default_value = "config/deployment.toml")]
    config: PathBuf,
    /// iceoryx2 root path (isolates a deployment or test; with --iox-prefix).
    #[arg(long)]
    iox_root: Option<String>,
    /// iceoryx2 file prefix (isolates a deployment or test).
    #[arg(long)]
    iox_prefix: Option<String>,
    /// Stop after this many seconds (default: until Ctrl-C / SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Our MAVLink system id (overrides the config's `bridge.sysid`).
    #[arg(long)]
    sysid: Option<u8>,
    /// Our MAVLink component id (overrides `bridge.compid`).
    #[arg(long)]
    compid: Option<u8>,
    /// A station battery at this charge (%) or more counts as charged
    /// (overrides `bridge.charged_pct`).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=100))]
    charged_pct: Option<u8>,
    /// Arm and start every vehicle's mission (MISSION_START 0) once it is
    /// connected, on the ground, with its mission downloaded (once per
    /// vehicle).
    #[arg(long)]
    start_missions: bool,
    /// Divide every swap time limit (and the stations' swap time) by this,
    /// for a simulator running faster than wall time (its --speedup).
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Only log plans, never execute them.
    #[arg(long)]
    no_execute: bool,
    /// Start without the execution state a previous run left in
    /// `[bridge] state_dir` (it is overwritten): a new day of flights, or a
    /// state file that cannot be read.
    #[arg(long)]
    discard_state: bool,
}

const CONNECTIONS_PERIOD_MS: Millis = 1000;
/// The totals of implausible samples dropped are logged this often while
/// they grow (each drop is logged by the core when it happens).
const REJECTIONS_PERIOD_MS: Millis = 30_000;
const CYCLE: Duration = Duration::from_millis(5);

type Svc = ipc::Service;

/// The iceoryx2 side: publishers with their notifiers, the plan subscriber.
struct Ipc {
    vehicle_pub: Publisher<Svc, VehicleState, ()>,
    vehicle_notify: Notifier<Svc>,
    station_pub: Publisher<Svc, StationState, ()>,
    station_notify: Notifier<Svc>,
    mission_pub: Publisher<Svc, [u8], ()>,
    mission_notify: Notifier<Svc>,
    swap_pub: Publisher<Svc, SwapStatus, ()>,
    swap_notify: Notifier<Svc>,
    plan_sub: Subscriber<Svc, [u8], ()>,
    /// The planner believed: the first plan publisher heard, until it dies.
    plan_pin: SenderPin,
}

impl Ipc {
    fn open(node: &Node<Svc>, names: &ServiceNames) -> Result<Ipc> {
        let notifier = |name| -> Result<Notifier<Svc>> {
            event_service(node, name)?
                .notifier_builder()
                .create()
                .context("creating a notifier")
        };
        let vehicles = vehicle_state_service(node, names)?;
        let stations = station_state_service(node, names)?;
        let missions = mission_service(node, names)?;
        let plans = plan_service(node, names)?;
        let swaps = swap_status_service(node, names)?;
        Ok(Ipc {
            vehicle_pub: state_publisher(&vehicles)?,
            vehicle_notify: notifier(names.vehicle_state())?,
            station_pub: state_publisher(&stations)?,
            station_notify: notifier(names.station_state())?,
            mission_pub: message_publisher(&missions, &MISSION_QOS)?,
            mission_notify: notifier(names.mission())?,
            swap_pub: state_publisher(&swaps)?,
            swap_notify: notifier(names.swap_status())?,
            plan_sub: subscriber(&plans, &PLAN_QOS)?,
            plan_pin: SenderPin::default(),
        })
    }

    fn vehicle(&self, s: VehicleState) {
        if let Err(e) = self.vehicle_pub.send_copy(s) {
            tracing::warn!(sysid = s.sysid, "cannot publish vehicle state: {e}");
        } else if let Err(e) = self.vehicle_notify.notify() {
            tracing::debug!("vehicle state notify: {e}");
        }
    }

    fn station(&self, s: StationState) {
        if let Err(e) = self.station_pub.send_copy(s) {
            tracing::warn!(sysid = s.sysid, "cannot publish station state: {e}");
        } else if let Err(e) = self.station_notify.notify() {
            tracing::debug!("station state notify: {e}");
        }
    }

    fn swap(&self, s: SwapStatus) {
        if let Err(e) = self.swap_pub.send_copy(s) {
            tracing::warn!(uav = s.uav, "cannot publish swap status: {e}");
        } else if let Err(e) = self.swap_notify.notify() {
            tracing::debug!("swap status notify: {e}");
        }
    }

    fn mission(&self, m: &MissionMsg) {
        if let Err(e) = publish_msg(&self.mission_pub, m) {
            tracing::warn!(sysid = m.sysid, "cannot publish mission: {e}");
        } else if let Err(e) = self.mission_notify.notify() {
            tracing::debug!("mission notify: {e}");
        }
    }

    /// Delivers history to late subscribers (iceoryx2 does so only on send
    /// or here).
    fn update_connections(&self) {
        for r in [
            self.vehicle_pub.update_connections(),
            self.station_pub.update_connections(),
            self.mission_pub.update_connections(),
            self.swap_pub.update_connections(),
        ] {
            if let Err(e) = r {
                tracing::debug!("update_connections: {e}");
            }
        }
    }

    /// Every plan received since the last call, oldest first, from the
    /// planner believed (plans of any other process are dropped and
    /// logged: [`SenderPin`]).
    fn receive_plans(&mut self, cfg: &iceoryx2::config::Config) -> Vec<PlanMsg> {
        let mut plans = Vec::new();
        loop {
            match receive_msg_from::<_, PlanMsg>(&self.plan_sub) {
                Ok(Some((origin, p))) => {
                    let alive = |n| node_is_alive::<Svc>(cfg, n);
                    if self
                        .plan_pin
                        .admit_logged::<Svc>(cfg, "plan", origin, alive)
                    {
                        plans.push(p);
                    } else {
                        tracing::debug!(
                            plan_id = p.plan_id,
                            epoch = p.planner_epoch,
                            "plan dropped"
                        );
                    }
                }
                Ok(None) => break,
                // Already logged by receive_msg; go on with the next one.
                Err(ReceiveMsgError::Decode(_) | ReceiveMsgError::Schema(_)) => {}
                Err(e) => {
                    tracing::warn!("plan subscriber: {e}");
                    break;
                }
            }
        }
        plans
    }
}

/// One guarded link per vehicle and station of the deployment (read from
/// `config`), signing from above `floor`; and the link of each system.
fn open_links(
    deployment: &Deployment,
    config: &std::path::Path,
    ids: LocalIds,
    floor: u64,
) -> Result<(Vec<Link>, HashMap<u8, usize>)> {
    let mut links = Vec::new();
    let mut route: HashMap<u8, usize> = HashMap::new();
    let vehicles = deployment.vehicles.iter().map(|v| {
        let name = format!("vehicle {}", v.sysid);
        (name, v.sysid, &v.endpoint, &v.bind, &v.peer, &v.signing)
    });
    let stations = deployment.stations.iter().map(|s| {
        let name = format!("station {}", s.sysid);
        (name, s.sysid, &s.endpoint, &s.bind, &s.peer, &s.signing)
    });
    for (name, sysid, endpoint, bind, peer, signing) in vehicles.chain(stations) {
        let at = || format!("{}: {name}", config.display());
        let ep: Endpoint = endpoint.parse().with_context(at)?;
        let bind = bind
            .as_deref()
            .map(str::parse)
            .transpose()
            .with_context(at)?;
        let peer = peer
            .as_deref()
            .map(str::parse)
            .transpose()
            .with_context(at)?;
        let signer = match signing {
            Some(s) => {
                let key = droneport_model::deployment::read_key_file(&s.key_file_in(config))
                    .with_context(|| format!("{}: signing.key_file", at()))?;
                Some(droneport_mav::signing::LinkSigner::new(
                    key,
                    s.link_id,
                    s.allow_mavlink1,
                    floor,
                ))
            }
            None => None,
        };
        let signed = signer.is_some();
        let off_machine = match &ep {
            Endpoint::UdpIn(a) | Endpoint::UdpOut(a) | Endpoint::TcpOut(a) => !a.ip().is_loopback(),
            Endpoint::Serial { .. } => true,
        };
        let link = Link::open_with(&name, ep, ids, LinkOptions { bind })
            .with_context(|| format!("{name}: opening {endpoint}"))?
            .with_guard(LinkGuard {
                sysid,
                signer,
                peer,
            });
        tracing::info!(%name, endpoint = %endpoint, local = ?link.local_addr().ok(), signed, ?peer, "link open");
        if !signed && off_machine {
            tracing::warn!(%name, "link unsigned off this machine: whoever reaches it is believed; turn signing on");
        }
        route.insert(sysid, links.len());
        links.push(link);
    }
    Ok((links, route))
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d >= 0.0)
    {
        bail!("--duration-s must be a non-negative number of seconds");
    }
    let deployment = Deployment::load(&args.config)?;
    let names = ServiceNames::new(&deployment.ipc.prefix)
        .with_context(|| format!("{}: ipc.prefix", args.config.display()))?;
    let ids = LocalIds {
        sysid: args.sysid.unwrap_or(deployment.bridge.sysid),
        compid: args.compid.unwrap_or(deployment.bridge.compid),
    };
    if let Some(clash) = deployment
        .vehicles
        .iter()
        .map(|v| v.sysid)
        .chain(deployment.stations.iter().map(|s| s.sysid))
        .find(|&id| id == ids.sysid)
    {
        bail!("--sysid {clash}: a vehicle or station of the deployment has that system id");
    }
    let charged_pct = args.charged_pct.unwrap_or(deployment.bridge.charged_pct);
    let local = Peer {
        system_id: ids.sysid,
        component_id: ids.compid,
    };
    let opts = BridgeOptions {
        local,
        charged_pct,
        start_missions: args.start_missions,
        time_scale: args.time_scale,
        execute: !args.no_execute,
    };

    // The execution state of a previous run, before any link opens.
    let state_dir = deployment.bridge.state_dir_in(&args.config);
    let (state_file, record) = match bridge::persist::StateFile::open(&state_dir) {
        Ok((f, r)) if args.discard_state => {
            if r.is_some() {
                tracing::warn!(
                    path = %f.path().display(),
                    "--discard-state: the previous execution state is ignored"
                );
            }
            (f, None)
        }
        Ok(x) => x,
        Err(e) if args.discard_state => {
            // Kept beside for whoever looks into it, never read again.
            let path = state_dir.join(bridge::persist::FILE_NAME);
            let aside = state_dir.join(format!("{}.discarded", bridge::persist::FILE_NAME));
            tracing::warn!(path = %path.display(), aside = %aside.display(), "--discard-state: {e}");
            std::fs::rename(&path, &aside)
                .with_context(|| format!("{}: cannot move it aside", path.display()))?;
            let (f, _) = bridge::persist::StateFile::open(&state_dir)?;
            tracing::warn!(path = %f.path().display(), "--discard-state: the previous execution state is ignored");
            (f, None)
        }
        Err(e) => bail!(
            "{e}\n(the bridge commands no vehicle whose execution state it cannot read; \
             fix or move the file, or start with --discard-state)"
        ),
    };
    match &record {
        Some(r) => tracing::warn!(
            path = %state_file.path().display(),
            uavs = r.uavs.len(),
            saved_at_unix_ms = r.saved_at_unix_ms,
            "execution state of a previous run found: each UAV is reconciled with what it \
             reports before anything is commanded to it"
        ),
        None => tracing::info!(path = %state_file.path().display(), "execution state kept in"),
    }
    // The signing timestamp reserved ahead, on disk before anything is signed.
    let mut clock = if deployment.signed_links().is_empty() {
        None
    } else {
        let mut f = TimestampFile::open(&state_dir)?;
        f.keep_ahead_of(f.floor().max(droneport_mav::signing::now_timestamp()))?;
        Some(f)
    };
    // Links, and which link reaches which system: its own, and only it.
    let floor = clock.as_ref().map_or(0, TimestampFile::floor);
    let (mut links, route) = open_links(&deployment, &args.config, ids, floor)?;
    let vehicles = deployment.vehicles.len();
    let stations = deployment.stations.len();
    tracing::info!(heartbeat_type = ?deployment.bridge.heartbeat_type, "own heartbeat");
    let mut core = Bridge::new(deployment, opts)
        .with_context(|| args.config.display().to_string())?
        .with_state_file(state_file, record);

    let cfg = domain_config(args.iox_root.as_deref(), args.iox_prefix.as_deref())?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("cannot create the iceoryx2 node: {e:?}"))?;
    let mut ipc = Ipc::open(&node, &names)?;
    restrict_to_owner(&cfg).context("making the iceoryx2 resources owner-only")?;
    tracing::info!(
        services = %names,
        vehicles,
        stations,
        sysid = ids.sysid,
        compid = ids.compid,
        "bridge running"
    );

    let start = Instant::now();
    let now_ms = || u64::try_from(start.elapsed().as_millis()).unwrap_or(u64::MAX);
    let mut frames: Vec<Frame> = Vec::new();
    let mut next_connections: Millis = 0;
    let mut next_rejections: Millis = REJECTIONS_PERIOD_MS;
    let mut rejections_logged = 0;
    loop {
        // Sleep until the core's next deadline, at most one link poll
        // cycle (the sockets are read between waits).
        let wait = Duration::from_millis(core.poll_timeout().saturating_sub(now_ms()))
            .clamp(Duration::ZERO, CYCLE);
        if let Err(e) = node.wait(wait) {
            tracing::info!("stopping: {e:?}");
            break;
        }
        if args
            .duration_s
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
        {
            tracing::info!("stopping: --duration-s reached");
            break;
        }
        for link in &mut links {
            frames.clear();
            link.poll(&mut frames);
            // The link's guard passed only its own system's frames.
            for f in &frames {
                core.handle_frame(now_ms(), f);
            }
        }
        for p in ipc.receive_plans(&cfg) {
            core.handle_plan(now_ms(), p);
        }
        let now = now_ms();
        if now >= core.poll_timeout() {
            core.handle_timeout(now);
        }
        while let Some(t) = core.poll_transmit() {
            match t {
                Transmit::To { system, msg } => match route.get(&system) {
                    Some(&li) => {
                        if let Err(e) = links[li].send(&msg) {
                            tracing::debug!(link = links[li].name(), "send: {e}");
                        }
                    }
                    None => tracing::debug!(target = system, "no link to the target"),
                },
                Transmit::Broadcast(msg) => {
                    for link in &mut links {
                        if let Err(e) = link.send(&msg) {
                            tracing::debug!(link = link.name(), "heartbeat: {e}");
                        }
                    }
                }
            }
        }
        while let Some(p) = core.poll_publish() {
            match p {
                Publication::Vehicle(s) => ipc.vehicle(s),
                Publication::Station(s) => ipc.station(s),
                Publication::Mission(m) => ipc.mission(&m),
                Publication::Swap(s) => ipc.swap(s),
            }
        }
        if now >= next_rejections {
            next_rejections = now + REJECTIONS_PERIOD_MS;
            rejections_logged = log_rejections(&core, rejections_logged);
        }
        if now >= next_connections {
            next_connections = now + CONNECTIONS_PERIOD_MS;
            ipc.update_connections();
            if let Some(c) = &mut clock {
                let highest = links.iter().filter_map(Link::signing_timestamp).max();
                if let Err(e) = c.keep_ahead_of(highest.unwrap_or(0)) {
                    tracing::error!("{e}: a restart may sign with timestamps already used");
                }
            }
        }
    }
    for link in &links {
        link.log_refusals();
    }
    log_rejections(&core, 0);
    if ipc.plan_pin.refusals() > 0 {
        tracing::warn!(
            refused = ipc.plan_pin.refusals(),
            "plans of another process than the planner believed were refused"
        );
    }
    tracing::info!(state_version = core.state_version(), "bridge stopped");
    Ok(())
}

/// Logs the totals of implausible samples dropped when they grew beyond
/// `logged` (WARN); returns the total now.
fn log_rejections(core: &Bridge, logged: u64) -> u64 {
    let r = core.rejections();
    if r.total() > logged {
        tracing::warn!(
            total = r.total(),
            by_field = %r,
            "plausibility: samples dropped, not believed (totals)"
        );
    }
    r.total()
}

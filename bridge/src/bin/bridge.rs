//! `bridge`: the I/O shell around the bridge's sans-IO parts. One link (UDP,
//! TCP or serial)
//! per vehicle and station of the deployment, MAVLink 2 framing, a
//! GCS heartbeat at 1 Hz; vehicle, station and mission state published on
//! the iceoryx2 services of `shared_types::ipc`; plans received and each
//! vehicle's next swap executed by a `bridge::swap::SwapExecutor`.

use std::collections::{HashMap, HashSet};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use bridge::execution::{
    ExecContext, VehicleExec, VehicleInput, maybe_start, on_start_outcome, pad_use, reserve_guard,
};
use bridge::link::{Endpoint, Frame, Link, LocalIds};
use bridge::protocol::{Millis, Outbox, Peer};
use bridge::swap::{SwapTimeouts, VehicleView};
use bridge::{StateCounter, StationTracker, VehicleTracker};
use clap::Parser;
use droneport_model::deployment::Deployment;
use droneport_model::geo::EnuFrame;
use droneport_model::live::WorldModel;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shared_types::ipc::{
    MISSION_QOS, MissionMsg, PLAN_QOS, PlanMsg, ReceiveMsgError, ServiceNames, StationState,
    SwapStatus, VehicleState, domain_config, event_service, message_publisher, mission_service,
    plan_service, publish_msg, receive_msg, state_publisher, station_state_service, subscriber,
    swap_status_service, vehicle_state_service,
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
}

const HEARTBEAT_PERIOD_MS: Millis = 1000;
const VEHICLE_PERIOD_MS: Millis = 100;
const STATION_PERIOD_MS: Millis = 1000;
const MISSION_PERIOD_MS: Millis = 5000;
const CONNECTIONS_PERIOD_MS: Millis = 1000;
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

    /// Publishes every change of the vehicle's swap since the last call:
    /// called after each thing that can move a swap on (a message, a
    /// tick, a plan), so that no phase is skipped.
    fn swap_changes(&self, ex: &mut VehicleExec, now: Millis, state_version: u64) {
        while let Some(mut st) = ex.take_status_change() {
            st.stamp_us = now.saturating_mul(1000);
            st.state_version = state_version;
            tracing::info!(
                uav = st.uav,
                station = st.station,
                plan_id = st.plan_id,
                phase = ?st.phase(),
                "swap status"
            );
            self.swap(st);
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

    /// Logs every new plan and returns the latest.
    fn receive_plans(&self) -> Option<PlanMsg> {
        let mut latest = None;
        loop {
            match receive_msg::<_, PlanMsg>(&self.plan_sub) {
                Ok(Some(p)) => {
                    tracing::info!(
                        plan_id = p.plan_id,
                        based_on_state_version = p.based_on_state_version,
                        status = ?p.status,
                        swaps = p.swaps.len(),
                        "plan received"
                    );
                    for s in &p.swaps {
                        tracing::info!(
                            plan_id = p.plan_id,
                            uav = s.uav,
                            station = s.station,
                            after_waypoint = s.after_waypoint,
                            mission_seq = ?s.mission_seq,
                            depart_s = s.depart_s,
                            arrive_station_s = s.arrive_station_s,
                            resume_s = s.resume_s,
                            "  swap"
                        );
                    }
                    latest = Some(p);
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
        latest
    }
}

/// Wait between two looks of the reserve guard at one vehicle after it acted.
const GUARD_RETRY_MS: Millis = 5000;

/// The reserve guard (`bridge::execution::reserve_guard`) over the fleet:
/// the live scenario from what the bridge holds, judged with the planning
/// model, for every vehicle flying its mission without a swap taken on.
fn reserve_guard_pass(
    now: Millis,
    ctx: &ExecContext<'_>,
    vehicles: &HashMap<u8, VehicleTracker>,
    stations: &HashMap<u8, StationTracker>,
    execs: &mut HashMap<u8, VehicleExec>,
    order: &[u8],
) {
    let candidates: Vec<u8> = order
        .iter()
        .copied()
        .filter(|id| {
            let v = vehicles[id].current();
            let ex = &execs[id];
            ex.swap.is_none()
                && now >= ex.guard_at
                && v.armed != 0
                && v.landed_state == bridge::swap::LANDED_IN_AIR
                && VehicleView::new(v, None).in_mission_mode()
        })
        .collect();
    if candidates.is_empty() {
        return;
    }
    let mut world = WorldModel::default();
    for v in vehicles.values() {
        world.update_vehicle(v.current());
        if let Some(m) = v.mission() {
            world.update_mission(m.clone());
        }
    }
    for s in stations.values() {
        world.update_station(s.current());
    }
    let Ok((scn, _)) = world.scenario(ctx.deployment) else {
        return;
    };
    let free = |id: u8| stations.get(&id).is_some_and(|s| s.current().busy == 0);
    for id in candidates {
        if let Some(station) = reserve_guard(&scn, id, free) {
            let ex = execs.get_mut(&id).expect("configured");
            ex.guard_at = now.saturating_add(GUARD_RETRY_MS);
            ctx.guard(station, &VehicleInput::of(&vehicles[&id]), ex);
        }
    }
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

    // Links, and which link reaches which system.
    let mut links = Vec::new();
    let mut route: HashMap<u8, usize> = HashMap::new();
    let mut vehicles: HashMap<u8, VehicleTracker> = HashMap::new();
    let mut stations: HashMap<u8, StationTracker> = HashMap::new();
    let endpoints = deployment
        .vehicles
        .iter()
        .map(|v| (format!("vehicle {}", v.sysid), v.sysid, &v.endpoint))
        .chain(
            deployment
                .stations
                .iter()
                .map(|s| (format!("station {}", s.sysid), s.sysid, &s.endpoint)),
        );
    for (name, sysid, endpoint) in endpoints {
        let ep: Endpoint = endpoint
            .parse()
            .with_context(|| format!("{}: {name}", args.config.display()))?;
        let link =
            Link::open(&name, ep, ids).with_context(|| format!("{name}: opening {endpoint}"))?;
        tracing::info!(%name, endpoint = %endpoint, local = ?link.local_addr().ok(), "link open");
        route.insert(sysid, links.len());
        links.push(link);
    }
    for v in &deployment.vehicles {
        vehicles.insert(
            v.sysid,
            VehicleTracker::new(v.sysid, deployment.origin, local),
        );
    }
    for s in &deployment.stations {
        stations.insert(s.sysid, StationTracker::new(s.sysid, charged_pct));
    }

    let cfg = domain_config(args.iox_root.as_deref(), args.iox_prefix.as_deref())?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("cannot create the iceoryx2 node: {e:?}"))?;
    let ipc = Ipc::open(&node, &names)?;
    tracing::info!(
        services = %names,
        vehicles = vehicles.len(),
        stations = stations.len(),
        sysid = ids.sysid,
        compid = ids.compid,
        "bridge running"
    );

    let start = Instant::now();
    let now_ms = || u64::try_from(start.elapsed().as_millis()).unwrap_or(u64::MAX);
    let mut counter = StateCounter::default();
    let mut out = Outbox::new();
    let mut frames: Vec<Frame> = Vec::new();
    let mut unknown: HashSet<u32> = HashSet::new();
    let mut next_heartbeat: Millis = 0;
    let mut next_vehicle: Millis = 0;
    let mut next_station: Millis = 0;
    let mut next_mission: Millis = MISSION_PERIOD_MS;
    let mut next_connections: Millis = 0;
    let heartbeat = bridge::link::own_heartbeat(deployment.bridge.heartbeat_type);
    tracing::info!(heartbeat_type = ?deployment.bridge.heartbeat_type, "own heartbeat");
    let mut sorted_vehicles: Vec<u8> = vehicles.keys().copied().collect();
    sorted_vehicles.sort_unstable();
    let mut sorted_stations: Vec<u8> = stations.keys().copied().collect();
    sorted_stations.sort_unstable();
    if !(args.time_scale.is_finite() && args.time_scale > 0.0) {
        bail!("--time-scale must be a positive number");
    }
    let ctx = ExecContext {
        deployment: &deployment,
        local,
        timeouts: SwapTimeouts::from(&deployment.bridge.timeouts).scaled(args.time_scale),
        time_scale: args.time_scale,
    };
    let mut execs: HashMap<u8, VehicleExec> = sorted_vehicles
        .iter()
        .map(|&id| (id, VehicleExec::default()))
        .collect();
    let mut latest_plan: Option<PlanMsg> = None;
    let enu = EnuFrame::new(deployment.origin);
    let pads: Vec<(u8, [f64; 3])> = deployment
        .stations
        .iter()
        .map(|s| {
            let p = enu.to_local(s.position[0], s.position[1], s.position[2]);
            (s.sysid, [p.x, p.y, p.z])
        })
        .collect();

    loop {
        if let Err(e) = node.wait(CYCLE) {
            tracing::info!("stopping: {e:?}");
            break;
        }
        let now = now_ms();
        if args
            .duration_s
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
        {
            tracing::info!("stopping: --duration-s reached");
            break;
        }

        // Receive.
        for (li, link) in links.iter_mut().enumerate() {
            frames.clear();
            link.poll(&mut frames);
            for f in &frames {
                let Ok(sysid) = u8::try_from(f.header.system_id) else {
                    continue;
                };
                if let Some(v) = vehicles.get_mut(&sysid) {
                    route.insert(sysid, li);
                    if let Some(m) = v.on_frame(now, f, &mut out) {
                        ipc.mission(&m);
                    }
                    let ex = execs.get_mut(&sysid).expect("configured");
                    let Some(from) = Peer::from_header(&f.header) else {
                        continue;
                    };
                    if let Some(c) = &mut ex.start_cmd
                        && let Some(o) = c.on_message(now, from, &f.msg, &mut out)
                    {
                        on_start_outcome(now, sysid, o, ex);
                    }
                    if let Some(s) = &mut ex.swap {
                        let view = VehicleView::new(v.current(), v.home());
                        if let Some(o) = s.on_message(now, from, &f.msg, &view, &mut out) {
                            ex.on_outcome(sysid, o, v.current().mission_version, counter.current());
                        }
                    }
                    ipc.swap_changes(ex, now, counter.current());
                } else if let Some(s) = stations.get_mut(&sysid) {
                    route.insert(sysid, li);
                    s.on_frame(now, f);
                } else if unknown.insert(f.header.system_id) {
                    tracing::info!(
                        sysid,
                        link = link.name(),
                        "frames from a system not in the deployment: ignored"
                    );
                }
            }
        }
        for v in vehicles.values_mut() {
            v.on_tick(now, &mut out);
            let sysid = v.sysid();
            let ex = execs.get_mut(&sysid).expect("configured");
            if let Some(c) = &mut ex.start_cmd
                && let Some(o) = c.on_tick(now, &mut out)
            {
                on_start_outcome(now, sysid, o, ex);
            }
            if args.start_missions && v.is_seen() {
                maybe_start(now, &VehicleInput::of(v), ex, local, &mut out);
            }
            if let Some(s) = &mut ex.swap {
                let view = VehicleView::new(v.current(), v.home());
                if let Some(o) = s.on_tick(now, &view, &mut out) {
                    ex.on_outcome(sysid, o, v.current().mission_version, counter.current());
                }
            }
            ipc.swap_changes(ex, now, counter.current());
        }
        for s in stations.values_mut() {
            s.on_tick(now);
        }

        // Send.
        for o in out.drain() {
            match route.get(&o.target_system) {
                Some(&li) => {
                    if let Err(e) = links[li].send(&o.msg) {
                        tracing::debug!(link = links[li].name(), "send: {e}");
                    }
                }
                None => tracing::debug!(target = o.target_system, "no link to the target"),
            }
        }
        if now >= next_heartbeat {
            next_heartbeat = now + HEARTBEAT_PERIOD_MS;
            for link in &mut links {
                if let Err(e) = link.send(&heartbeat) {
                    tracing::debug!(link = link.name(), "heartbeat: {e}");
                }
            }
        }

        // Publish.
        let vehicle_due = now >= next_vehicle;
        if vehicle_due {
            next_vehicle = now + VEHICLE_PERIOD_MS;
        }
        for id in &sorted_vehicles {
            let v = vehicles.get_mut(id).expect("configured");
            if v.is_seen() && (vehicle_due || v.has_material_change()) {
                let s = v.state(now, &mut counter);
                let ex = execs.get_mut(id).expect("configured");
                if ex.mission_version != Some(s.mission_version) {
                    ex.mission_version = Some(s.mission_version);
                    ex.mission_changed_at = s.state_version;
                }
                ipc.vehicle(s);
            }
        }
        let station_due = now >= next_station;
        if station_due {
            next_station = now + STATION_PERIOD_MS;
        }
        for (id, pad_enu) in &pads {
            let (uav, swapping) = pad_use(
                *id,
                *pad_enu,
                sorted_vehicles
                    .iter()
                    .map(|v| (vehicles[v].current(), &execs[v])),
            );
            stations
                .get_mut(id)
                .expect("configured")
                .set_pad_use(uav, swapping);
        }
        for id in &sorted_stations {
            let s = stations.get_mut(id).expect("configured");
            if s.is_seen() && (station_due || s.has_material_change()) {
                ipc.station(s.state(now, &mut counter));
            }
        }
        if now >= next_mission {
            next_mission = now + MISSION_PERIOD_MS;
            for id in &sorted_vehicles {
                if let Some(m) = vehicles[id].mission() {
                    ipc.mission(m);
                }
            }
        }
        if now >= next_connections {
            next_connections = now + CONNECTIONS_PERIOD_MS;
            ipc.update_connections();
        }
        if let Some(p) = ipc.receive_plans() {
            latest_plan = Some(p);
        }
        if vehicle_due && !args.no_execute {
            reserve_guard_pass(
                now,
                &ctx,
                &vehicles,
                &stations,
                &mut execs,
                &sorted_vehicles,
            );
            for id in &sorted_vehicles {
                ipc.swap_changes(
                    execs.get_mut(id).expect("configured"),
                    now,
                    counter.current(),
                );
            }
        }
        if let Some(plan) = &latest_plan
            && !args.no_execute
        {
            for id in &sorted_vehicles {
                let v = &vehicles[id];
                if v.is_seen() {
                    let ex = execs.get_mut(id).expect("configured");
                    ctx.pick(plan, &VehicleInput::of(v), ex);
                    ipc.swap_changes(ex, now, counter.current());
                }
            }
        }
    }
    tracing::info!(state_version = counter.current(), "bridge stopped");
    Ok(())
}

//! `droneport-sim`: the simulator's UDP shell. Each vehicle has the ports of
//! a PX4 SITL instance's API link: it binds vehicle-bind-port + i (14580 + i)
//! and sends to 127.0.0.1:vehicle-remote-port + i (14540 + i) from boot,
//! then to whoever spoke last. Each station binds station-base-port + j and
//! sends nothing until a client has spoken, then replies to the last sender.
//! Simulated time runs at `--speedup` times wall time; the core steps at a
//! fixed simulated dt.

use anyhow::{Context, Result, bail};
use clap::Parser;
use droneport_mav::signing::LinkSigner;
use mavlink::dialects::common::MavMessage;
use simulator::world::{Node, World, WorldConfig};
use simulator::{Faults, faults, mav, param_flag};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(
    version,
    about = "PX4-like vehicle and Droneport station simulator (MAVLink 2 over UDP)"
)]
struct Args {
    /// Scenario TOML (FORMAT.md); default: the built-in survey.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Port vehicle 0 binds; vehicle i binds vehicle-bind-port + i (PX4
    /// SITL: 14580 + instance). 0: every vehicle binds an ephemeral port
    /// (enough when clients `udpin` on the remote ports).
    #[arg(long, default_value_t = 14580)]
    vehicle_bind_port: u16,
    /// Port vehicle 0 sends to on 127.0.0.1 from boot, until a client
    /// speaks; vehicle i sends to vehicle-remote-port + i (PX4 SITL: 14540 +
    /// instance, where a bridge `udpin`s).
    #[arg(long, default_value_t = 14540)]
    vehicle_remote_port: u16,
    /// UDP port of station 0; station j listens on station-base-port + j.
    #[arg(long, default_value_t = 14600)]
    station_base_port: u16,
    /// Address to bind.
    #[arg(long, default_value = "127.0.0.1")]
    bind: String,
    /// Stop after this many simulated seconds (default: run until killed).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Simulation step, simulated seconds (<= 0.02 keeps 50 Hz positions).
    #[arg(long, default_value_t = 0.02)]
    dt: f64,
    /// A battery swap reboots the flight controller (current item reset).
    #[arg(long)]
    power_cycle: bool,
    /// Time a station takes to charge a pack from its SoC to full
    /// (linearly), simulated seconds, for every station not named by
    /// --station-charge-time; 0 disables charging (the planner's battery
    /// model: packs are the number of swaps).
    #[arg(long, default_value_t = 0.0)]
    charge_time_s: f64,
    /// STATION=S: that station's charge time (repeatable).
    #[arg(long = "station-charge-time", value_name = "STATION=S", value_parser = faults::parse_station_charge_time)]
    station_charge_time: Vec<(u8, f64)>,
    /// A station swaps in only a pack at this % or more (the bridge's
    /// charged_pct); a UAV landing when none is waits on the pad.
    #[arg(long, default_value = "95", value_parser = faults::parse_charged_pct)]
    charged_pct: f64,
    /// Fault: SYSID=F, that vehicle's battery drains F times its
    /// configured rate (repeatable).
    #[arg(long = "drain-factor", value_name = "SYSID=F", value_parser = faults::parse_drain_factor)]
    drain_factor: Vec<(u8, f64)>,
    /// Fault: every station takes F times its swap time.
    #[arg(long, value_name = "F", default_value = "1", value_parser = faults::parse_swap_time_factor)]
    swap_time_factor: f64,
    /// Fault: SYSID=T, that vehicle is powered on only T simulated seconds
    /// after start (no heartbeat, no answer before; repeatable).
    #[arg(long = "join-at", value_name = "SYSID=T", value_parser = faults::parse_join_at)]
    join_at: Vec<(u8, f64)>,
    /// Fault: STATION=N, that station has N charged packs instead of the
    /// scenario's (0 allowed; repeatable).
    #[arg(long = "batteries", value_name = "STATION=N", value_parser = faults::parse_batteries)]
    batteries: Vec<(u8, usize)>,
    /// VEHICLE:NAME=VALUE: set PX4 parameter NAME of vehicle VEHICLE (its
    /// index, scenario order from 0, the SITL instance; or `all`) at start,
    /// as PARAM_SET would (repeatable; in order, the last wins).
    #[arg(long = "param", value_name = "VEHICLE:NAME=VALUE", value_parser = param_flag::parse)]
    param: Vec<param_flag::ParamFlag>,
    /// PX4 SITL start-up timing: first heartbeat at 1.5 s, position and
    /// arming from 3 s (simulated).
    #[arg(long)]
    px4_boot: bool,
    /// Do not require a GCS heartbeat to arm (and no data-link-loss failsafe).
    #[arg(long)]
    no_gcs_required: bool,
    /// Simulate only the scenario's stations (beside real PX4 SITL
    /// vehicles): their slots and batteries are reported, but a swap needs
    /// a simulated vehicle on the pad, so a real one's pack is not changed.
    #[arg(long)]
    stations_only: bool,
    /// MAVLink 2 signing on every vehicle and station link with the key in
    /// FILE (64 hex digits, mode 0600: the deployment's `signing.key_file`
    /// format): frames sent are signed, frames not signed with the key (or
    /// replayed, or MAVLink 1) are dropped and counted.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
    /// Link id in our signatures (with --signing-key).
    #[arg(long, default_value_t = 0, requires = "signing_key")]
    signing_link_id: u8,
    /// With --signing-key: accept MAVLink 1 frames (unsigned by nature).
    #[arg(long, requires = "signing_key")]
    allow_mavlink1: bool,
    /// MAVLink 2 signing as the deployment FILE configures it: each
    /// simulated system whose link there has `signing` uses that key, link
    /// id and `allow_mavlink1` (the others are unsigned); per-vehicle keys.
    #[arg(long, value_name = "FILE", conflicts_with = "signing_key")]
    signing_deployment: Option<PathBuf>,
}

/// One UDP endpoint of a simulated system.
struct Link {
    sock: UdpSocket,
    node: Node,
    /// Where it sends: a vehicle's remote port from boot, then (and a
    /// station's only then) the address that spoke last.
    peer: Option<SocketAddr>,
    seq: u8,
    /// MAVLink 2 signing, with --signing-key.
    signer: Option<LinkSigner>,
    /// Frames the signer refused.
    refused: u64,
}

impl Link {
    fn send(&mut self, ids: (u8, u8), msg: &MavMessage) {
        let Some(peer) = self.peer else {
            return;
        };
        let bytes = match (self.node, msg) {
            (Node::Station(_), MavMessage::BATTERY_STATUS(_)) => {
                mav::encode_station_battery(ids.0, ids.1, self.seq, msg)
            }
            _ => mav::encode(ids.0, ids.1, self.seq, msg),
        };
        self.seq = self.seq.wrapping_add(1);
        let bytes = match &self.signer {
            Some(s) => match s.sign(&bytes) {
                Some(b) => b,
                None => return tracing::debug!(?peer, "frame too long to sign: not sent"),
            },
            None => bytes,
        };
        if let Err(e) = self.sock.send_to(&bytes, peer) {
            tracing::debug!(?peer, "send failed: {e}");
        }
    }
}

/// The signer of each system, from --signing-key (all alike) or
/// --signing-deployment (each its link's `signing`); keys read and checked
/// up front, so a bad one stops the simulator naming it.
fn signing_of(args: &Args) -> Result<impl Fn(u8) -> Option<LinkSigner>> {
    use droneport_model::deployment::{Deployment, read_key_file};
    let mut per_system: Vec<(Option<u8>, [u8; 32], u8, bool)> = Vec::new();
    if let Some(p) = &args.signing_key {
        let key = read_key_file(p).with_context(|| format!("--signing-key {}", p.display()))?;
        per_system.push((None, key, args.signing_link_id, args.allow_mavlink1));
    }
    if let Some(p) = &args.signing_deployment {
        let d =
            Deployment::load(p).with_context(|| format!("--signing-deployment {}", p.display()))?;
        for (_, sysid, s) in d.signed_links() {
            // Deployment::load checked it; read again as the bridge does.
            let key = read_key_file(&s.key_file_in(p))?;
            per_system.push((Some(sysid), key, s.link_id, s.allow_mavlink1));
        }
    }
    Ok(move |sysid: u8| {
        let (_, key, link_id, v1) = per_system
            .iter()
            .find(|(id, ..)| id.is_none_or(|id| id == sysid))?;
        Some(LinkSigner::new(*key, *link_id, *v1, 0))
    })
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    if !(args.speedup > 0.0 && args.speedup.is_finite()) {
        bail!("--speedup must be a positive number");
    }
    if !(args.dt > 0.0 && args.dt <= 1.0) {
        bail!("--dt must be in (0, 1]");
    }
    let scenario = match &args.scenario {
        Some(p) => droneport_model::scenario::load(p)
            .with_context(|| format!("loading {}", p.display()))?,
        None => droneport_model::survey::builtin_survey().context("built-in survey")?,
    };
    if !(args.charge_time_s >= 0.0 && args.charge_time_s.is_finite()) {
        bail!("--charge-time-s must be a number >= 0");
    }
    let faults = Faults {
        drain_factor: args.drain_factor.clone(),
        swap_time_factor: args.swap_time_factor,
        join_at: args.join_at.clone(),
        batteries: args.batteries.clone(),
    };
    let vehicle_ids: Vec<u8> = scenario.uavs.iter().map(|u| u.id).collect();
    let station_ids: Vec<u8> = scenario.stations.iter().map(|s| s.id).collect();
    faults.check(&vehicle_ids, &station_ids)?;
    if let Some((id, _)) = args
        .station_charge_time
        .iter()
        .find(|(id, _)| !station_ids.contains(id))
    {
        bail!("--station-charge-time: no station with sysid {id}");
    }
    let config = WorldConfig {
        charge_time_s: args.charge_time_s,
        station_charge_time_s: args.station_charge_time.clone(),
        charged_soc: args.charged_pct / 100.0,
        faults,
        power_cycle_on_swap: args.power_cycle,
        ..WorldConfig::default()
    };
    let mut world = World::from_scenario(&scenario, config);
    if args.stations_only {
        world.vehicles.clear();
    }
    param_flag::apply(&mut world, &args.param)?;
    for v in &mut world.vehicles {
        if args.no_gcs_required {
            v.config.require_gcs = false;
        }
        if args.px4_boot {
            v.config = v.config.clone().with_px4_boot();
        }
    }

    let signing = signing_of(&args)?;
    let mut links = Vec::new();
    let port = |base: u16, i: usize| -> Result<u16> {
        let p = base as usize + if base == 0 { 0 } else { i };
        u16::try_from(p).context("port out of range")
    };
    let mut nodes = Vec::new();
    for i in 0..world.vehicles.len() {
        let remote = SocketAddr::from(([127, 0, 0, 1], port(args.vehicle_remote_port, i)?));
        nodes.push((
            Node::Vehicle(i),
            port(args.vehicle_bind_port, i)?,
            Some(remote),
        ));
    }
    for j in 0..world.stations.len() {
        nodes.push((Node::Station(j), port(args.station_base_port, j)?, None));
    }
    for (node, port, remote) in nodes {
        let addr = format!("{}:{port}", args.bind);
        let sock = UdpSocket::bind(&addr).with_context(|| format!("binding {addr}"))?;
        sock.set_nonblocking(true)?;
        let ids = world.ids(node);
        let local = sock.local_addr()?;
        match remote {
            Some(r) => tracing::info!(sysid = ids.0, ?node, %local, remote = %r, "listening"),
            None => tracing::info!(sysid = ids.0, ?node, %local, "listening"),
        }
        links.push(Link {
            sock,
            node,
            peer: remote,
            seq: 0,
            signer: signing(ids.0),
            refused: 0,
        });
    }
    tracing::info!(
        scenario = %scenario.name,
        vehicles = world.vehicles.len(),
        stations = world.stations.len(),
        speedup = args.speedup,
        "simulation running"
    );

    let start = Instant::now();
    // Simulated time that wall time 0 maps to; raised when the loop falls behind.
    let mut sim_offset = 0.0;
    let mut buf = [0u8; 65536];
    loop {
        if args.duration_s.is_some_and(|d| world.now() >= d) {
            break;
        }
        let mut busy = false;
        for link in &mut links {
            loop {
                match link.sock.recv_from(&mut buf) {
                    Ok((n, from)) => {
                        busy = true;
                        let frames = match &link.signer {
                            Some(s) => {
                                let (frames, refused) = mav::decode_all_signed(&buf[..n], s);
                                if !refused.is_empty() {
                                    if link.refused == 0 {
                                        tracing::warn!(node = ?link.node, %from, reason = %refused[0], "frame refused by signing (and every later one, counted)");
                                    }
                                    link.refused += refused.len() as u64;
                                }
                                frames
                            }
                            None => mav::decode_all(&buf[..n]),
                        };
                        if frames.is_empty() {
                            continue; // no one to answer
                        }
                        link.peer = Some(from);
                        for (hdr, msg) in frames {
                            let node = link.node;
                            let replies =
                                world.handle(node, &msg, (hdr.system_id as u8, hdr.component_id));
                            let ids = world.ids(node);
                            for r in &replies {
                                link.send(ids, r);
                            }
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) => {
                        // ICMP port unreachable from a vanished peer shows up here.
                        tracing::debug!("recv: {e}");
                        break;
                    }
                }
            }
        }
        let target = sim_offset + start.elapsed().as_secs_f64() * args.speedup;
        if target - world.now() > 1.0 + 50.0 * args.dt {
            tracing::warn!(
                lag_s = target - world.now(),
                "simulation falling behind; dropping time"
            );
            sim_offset -= target - world.now() - args.dt;
        }
        let target = sim_offset + start.elapsed().as_secs_f64() * args.speedup;
        let mut steps = 0;
        while world.now() + args.dt <= target + 1e-9 && steps < 50 {
            for (node, msg) in world.step(args.dt) {
                let ids = world.ids(node);
                let li = match node {
                    Node::Vehicle(i) => i,
                    Node::Station(j) => world.vehicles.len() + j,
                };
                links[li].send(ids, &msg);
            }
            steps += 1;
            busy = true;
        }
        if !busy {
            let until_next = (world.now() + args.dt - target) / args.speedup;
            std::thread::sleep(Duration::from_secs_f64(until_next.clamp(0.0, 0.002)));
        }
    }
    let refused: u64 = links.iter().map(|l| l.refused).sum();
    tracing::info!(sim_s = world.now(), refused, "simulation finished");
    Ok(())
}

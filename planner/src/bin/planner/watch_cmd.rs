//! `planner watch`: a separate local process that subscribes to every
//! service of the contract and prints what it sees, once a second: the
//! example of "other local processes" that only read.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use comfy_table::{Table, presets::UTF8_FULL_CONDENSED};
use iceoryx2::prelude::*;
use shared_types::ipc::{
    MISSION_QOS, MissionMsg, PLAN_QOS, PlanMsg, STATION_STATE_QOS, SWAP_STATUS_QOS, ServiceNames,
    StationState, SwapPhase, SwapStatus, VEHICLE_STATE_QOS, VehicleState, domain_config,
    mission_service, plan_service, station_state_service, subscriber, swap_status_service,
    vehicle_state_service,
};

use crate::Outcome;
use shared_types::ipc::{drain_state, next_msg};

#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Service name prefix.
    #[arg(long, default_value = shared_types::ipc::DEFAULT_PREFIX)]
    prefix: String,
    /// Join an isolated iceoryx2 domain rooted here.
    #[arg(long)]
    iox_root: Option<String>,
    /// File prefix of the isolated iceoryx2 domain.
    #[arg(long)]
    iox_prefix: Option<String>,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
}

pub fn run(a: WatchArgs) -> anyhow::Result<Outcome> {
    let names = ServiceNames::new(&a.prefix)?;
    let cfg = domain_config(a.iox_root.as_deref(), a.iox_prefix.as_deref())?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .context("creating the iceoryx2 node")?;
    let vehicles = subscriber(&vehicle_state_service(&node, &names)?, &VEHICLE_STATE_QOS)?;
    let stations = subscriber(&station_state_service(&node, &names)?, &STATION_STATE_QOS)?;
    let missions = subscriber(&mission_service(&node, &names)?, &MISSION_QOS)?;
    let plans = subscriber(&plan_service(&node, &names)?, &PLAN_QOS)?;
    let swaps = subscriber(&swap_status_service(&node, &names)?, &SWAP_STATUS_QOS)?;
    let mut w: BTreeMap<u8, SwapStatus> = BTreeMap::new();
    let mut v: BTreeMap<u8, VehicleState> = BTreeMap::new();
    let mut s: BTreeMap<u8, StationState> = BTreeMap::new();
    let mut m: BTreeMap<u8, (u32, usize)> = BTreeMap::new();
    let mut plan: Option<PlanMsg> = None;
    let tty = std::io::stdout().is_terminal();
    let started = Instant::now();
    let mut last_print = Instant::now() - Duration::from_secs(1);
    while node.wait(Duration::from_millis(100)).is_ok() {
        drain_state(&vehicles, |x: VehicleState| {
            v.insert(x.sysid, x);
        });
        drain_state(&stations, |x: StationState| {
            s.insert(x.sysid, x);
        });
        drain_state(&swaps, |x: SwapStatus| {
            w.insert(x.uav, x);
        });
        while let Some(x) = next_msg::<MissionMsg>(&missions) {
            m.insert(x.sysid, (x.mission_version, x.items.len()));
        }
        while let Some(x) = next_msg::<PlanMsg>(&plans) {
            plan = Some(x);
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if tty {
                print!("\x1b[2J\x1b[H");
            }
            println!(
                "{}",
                render(started.elapsed(), &names, &v, &s, &m, &w, plan.as_ref())
            );
        }
        if a.duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
    }
    Ok(Outcome::Done)
}

/// "Swapping at 201 (plan 3)", "Failed at 201: RTL", ...
fn swap_cell(x: &SwapStatus) -> String {
    let phase = x
        .phase()
        .map_or_else(|| format!("phase {}", x.phase), |p| format!("{p:?}"));
    let mut cell = format!("{phase} at {} (plan {})", x.station, x.plan_id);
    if x.phase() == Some(SwapPhase::Failed) {
        let action = x
            .safe_action()
            .map_or_else(|| format!("action {}", x.safe_action), |a| format!("{a:?}"));
        cell.push_str(&format!(": {action}, {}", x.reason()));
    }
    cell
}

fn render(
    t: Duration,
    names: &ServiceNames,
    v: &BTreeMap<u8, VehicleState>,
    s: &BTreeMap<u8, StationState>,
    m: &BTreeMap<u8, (u32, usize)>,
    w: &BTreeMap<u8, SwapStatus>,
    plan: Option<&PlanMsg>,
) -> String {
    let mut out = format!("watching {names} for {:.0} s\n", t.as_secs_f64());
    let mut vt = Table::new();
    vt.load_preset(UTF8_FULL_CONDENSED).set_header(vec![
        "UAV", "link", "armed", "landed", "mode", "item", "mission", "SoC", "lat", "lon",
        "rel alt", "version", "swap",
    ]);
    for x in v.values() {
        let mission = m
            .get(&x.sysid)
            .map_or("-".into(), |(ver, n)| format!("v{ver}, {n} items"));
        vt.add_row(vec![
            x.sysid.to_string(),
            if x.is_link_ok() {
                "ok".into()
            } else {
                format!("lost {} ms", x.heartbeat_age_ms)
            },
            if x.is_armed() { "yes" } else { "no" }.into(),
            x.landed_state.to_string(),
            format!("{:#010x}", x.custom_mode),
            format!("{}/{}", x.mission_seq, x.mission_count),
            mission,
            x.soc()
                .map_or("-".into(), |q| format!("{:.1} %", q * 100.0)),
            format!("{:.6}", x.lat_deg),
            format!("{:.6}", x.lon_deg),
            format!("{:.1}", x.rel_alt_m),
            x.state_version.to_string(),
            w.get(&x.sysid).map_or("-".into(), swap_cell),
        ]);
    }
    out.push_str(&format!("vehicles\n{vt}\n"));
    let mut st = Table::new();
    st.load_preset(UTF8_FULL_CONDENSED).set_header(vec![
        "station", "slots", "charged", "busy", "swapping", "version",
    ]);
    for x in s.values() {
        st.add_row(vec![
            x.sysid.to_string(),
            x.slots.to_string(),
            x.charged.to_string(),
            x.busy.to_string(),
            if x.swap_in_progress != 0 {
                format!("uav {}", x.swap_uav)
            } else {
                "-".into()
            },
            x.state_version.to_string(),
        ]);
    }
    out.push_str(&format!("stations\n{st}\n"));
    match plan {
        None => out.push_str("plan: none yet\n"),
        Some(p) => {
            out.push_str(&format!(
                "plan {} ({}, from state version {}): {} swaps, energy {:.4} SoC, bound {:.4}\n",
                p.plan_id,
                p.status.as_str(),
                p.based_on_state_version,
                p.swaps.len(),
                p.energy_soc,
                p.bound
            ));
            for w in &p.swaps {
                out.push_str(&format!(
                    "  uav {} -> station {} after waypoint {} (seq {}), leaves at {:.0} s\n",
                    w.uav,
                    w.station,
                    w.after_waypoint,
                    w.mission_seq.map_or("-".into(), |q| q.to_string()),
                    w.depart_s
                ));
            }
        }
    }
    out
}

//! The paper's randomly generated family: each UAV flies waypoints on an
//! ellipse around its start, with speed 2-6 m/s, flight time 10-20 min and
//! initial SoC 0.6-1.0 drawn uniformly; stations sit evenly on a ring
//! through the fleet's ellipses, each with the same number of batteries.
//!
//! Deterministic per seed on every platform (ChaCha8). A UAV is redrawn
//! until its mission needs 1 to 3 swaps and it can finish alone.

use std::f64::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenario::{
    FrameKind, MissionSource, PlannerSection, ScenarioFile, StationEntry, UavEntry, build,
};
use crate::search::relax::relax_uav;

/// Parameters of one random scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomParams {
    pub seed: u64,
    pub uavs: usize,
    /// Waypoints per mission (P1..Pn).
    pub waypoints: usize,
    pub stations: usize,
    pub batteries: u32,
    pub swap_time_s: f64,
    pub safety_margin_s: f64,
    pub min_soc: f64,
}

impl Default for RandomParams {
    /// The paper's random scenario: 6 UAVs, 50 waypoints, 5 stations of 10
    /// batteries; its schedule shows 3-minute windows (60 s swap, 60 s margins).
    fn default() -> Self {
        RandomParams {
            seed: 1,
            uavs: 6,
            waypoints: 50,
            stations: 5,
            batteries: 10,
            swap_time_s: 60.0,
            safety_margin_s: 60.0,
            min_soc: 0.2,
        }
    }
}

/// Radius of the station ring, metres.
const RING_M: f64 = 350.0;

/// Generate a scenario (local frame, inline waypoints).
pub fn random(p: &RandomParams) -> Result<ScenarioFile, String> {
    if p.uavs == 0 || p.uavs > 200 {
        return Err(format!("uavs: expected 1..=200, got {}", p.uavs));
    }
    if p.waypoints < 2 {
        return Err(format!(
            "waypoints: expected at least 2, got {}",
            p.waypoints
        ));
    }
    if p.stations == 0 || p.stations > 54 {
        return Err(format!("stations: expected 1..=54, got {}", p.stations));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let phase = rng.random_range(0.0..TAU);
    let stations: Vec<StationEntry> = (0..p.stations)
        .map(|j| {
            let a = phase + TAU * j as f64 / p.stations as f64;
            StationEntry {
                id: 201 + j as i64,
                position: vec![RING_M * a.cos(), RING_M * a.sin(), 0.0],
                batteries: i64::from(p.batteries),
                swap_time_s: p.swap_time_s,
            }
        })
        .collect();
    let mut file = ScenarioFile {
        name: Some(format!(
            "random-s{}-u{}-w{}-k{}",
            p.seed, p.uavs, p.waypoints, p.stations
        )),
        frame: FrameKind::Local,
        origin: None,
        planner: PlannerSection {
            min_soc: p.min_soc,
            safety_margin_s: p.safety_margin_s,
            max_leg_to_station_s: None,
        },
        uavs: Vec::new(),
        stations,
    };
    for i in 0..p.uavs {
        let mut accepted = None;
        for _attempt in 0..200 {
            let uav = draw_uav(&mut rng, i, p);
            file.uavs.push(uav);
            let ok = check_uav(&file, i);
            let uav = file.uavs.pop().expect("just pushed");
            if ok {
                accepted = Some(uav);
                break;
            }
        }
        let uav = accepted.ok_or_else(|| {
            format!(
                "uav {}: no mission needing 1-3 feasible swaps in 200 draws",
                i + 1
            )
        })?;
        file.uavs.push(uav);
    }
    Ok(file)
}

fn draw_uav(rng: &mut ChaCha8Rng, i: usize, p: &RandomParams) -> UavEntry {
    let speed = rng.random_range(2.0..=6.0);
    let tmax = rng.random_range(600.0..=1200.0);
    let soc: f64 = rng.random_range(0.6..=1.0);
    let a = rng.random_range(300.0..=500.0);
    let b = a * rng.random_range(0.5..=1.0);
    let rot = rng.random_range(0.0..TAU);
    let (cr, ca) = (rng.random_range(0.0..=150.0), rng.random_range(0.0..TAU));
    let center = [cr * ca.cos(), cr * ca.sin()];
    let swaps: u32 = rng.random_range(1..=3);
    // SoC the mission uses: what the battery has, plus a share of each swap's.
    let usable = 1.0 - p.min_soc;
    let energy = soc - p.min_soc
        + (f64::from(swaps) - 1.0) * usable * 0.9
        + usable * rng.random_range(0.15..=0.75);
    let length = energy * tmax * speed;
    let phi0 = rng.random_range(0.0..TAU);
    let jitter: Vec<f64> = (0..p.waypoints)
        .map(|_| rng.random_range(0.7..=1.3))
        .collect();
    let jsum: f64 = jitter.iter().sum();
    let point = |phi: f64| {
        let (x, y) = (a * phi.cos(), b * phi.sin());
        [
            center[0] + x * rot.cos() - y * rot.sin(),
            center[1] + x * rot.sin() + y * rot.cos(),
        ]
    };
    // Sweep angle so that P0 -> P1 .. Pn has the target length.
    let route = |sweep: f64| -> (Vec<Vec<f64>>, f64) {
        let mut phi = phi0;
        let mut pts = Vec::with_capacity(p.waypoints);
        let mut prev = center;
        let mut len = 0.0;
        for j in &jitter {
            phi += sweep * j / jsum;
            let q = point(phi);
            len += ((q[0] - prev[0]).powi(2) + (q[1] - prev[1]).powi(2)).sqrt();
            prev = q;
            pts.push(vec![q[0], q[1], 0.0]);
        }
        (pts, len)
    };
    let mut sweep = TAU;
    for _ in 0..30 {
        let (_, len) = route(sweep);
        let fixed =
            ((point(phi0)[0] - center[0]).powi(2) + (point(phi0)[1] - center[1]).powi(2)).sqrt();
        let ratio = (length - fixed).max(1.0) / (len - fixed).max(1.0);
        sweep *= ratio;
        if (ratio - 1.0).abs() < 1e-4 {
            break;
        }
    }
    let (waypoints, _) = route(sweep);
    UavEntry {
        id: i as i64 + 1,
        speed_mps: round3(speed),
        max_flight_time_s: round3(tmax),
        soc: round3(soc),
        position: vec![center[0], center[1], 0.0],
        mission: None,
        mission_current: None,
        waypoints: Some(waypoints),
        ..UavEntry::default()
    }
}

/// Does UAV `i` of the file need 1..=3 swaps and manage alone?
fn check_uav(file: &ScenarioFile, i: usize) -> bool {
    let mut one = file.clone();
    one.uavs = vec![file.uavs[i].clone()];
    let Ok(scn) = build(
        &one,
        "random".as_ref(),
        MissionSource::Memory(&[]),
        "random",
    ) else {
        return false;
    };
    let t = relax_uav(&scn, 0);
    t.start_h.is_finite() && (1..=3).contains(&t.start_swaps)
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

//! Seeded randomized fault campaigns on the [`Pair`](super::Pair): each
//! seed draws a small survey fleet, its stations' packs, a drain and swap
//! time fault of the hardware, and faults of the software (planner and
//! bridge killed and restarted, telemetry links lost) at random moments.
//! A seed replays exactly: the whole run is a function of it.

use droneport_model::survey::{SurveyParams, survey_scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use simulator::{Faults, WorldConfig};

use super::{Fault, Outcome, Pair};

/// One seed's draw.
#[derive(Debug, Clone)]
pub struct Case {
    pub seed: u64,
    pub params: SurveyParams,
    pub world_faults: Faults,
    pub charge_time_s: f64,
    pub faults: Vec<Fault>,
    pub with_planner: bool,
}

/// The case of `seed`: the first draw of its generator whose fleet the
/// offline planner can plan with the live reserve (the go / no-go an
/// operator gets from `planner demo`: a fleet with no plan is not flown).
pub fn case(seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    loop {
        let c = draw(seed, &mut rng);
        let Ok(scn) = survey_scenario(&c.params) else {
            continue;
        };
        let Some(d) = droneport_model::deployment::Deployment::for_scenario(&scn, 0, 0) else {
            continue;
        };
        let scn = droneport_model::live::with_live_reserve(&scn, &d);
        let sol = planner::search::Planner::new(planner::search::Limits::default()).solve(&scn);
        if matches!(
            sol.status,
            shared_types::PlanStatus::Optimal | shared_types::PlanStatus::Feasible
        ) {
            return c;
        }
    }
}

fn draw(seed: u64, rng: &mut ChaCha8Rng) -> Case {
    let uavs = rng.random_range(1..=3usize);
    let stations = rng.random_range(1..=2usize);
    let params = SurveyParams {
        name: format!("campaign-{seed}"),
        uavs,
        stations,
        width_m: rng.random_range(120.0..220.0),
        height_m: rng.random_range(60.0..120.0),
        spacing_m: 20.0,
        altitude_m: 30.0,
        max_flight_time_s: rng.random_range(200.0..320.0),
        // Too few packs now and then: someone waits for a charge.
        batteries: rng.random_range(1..=3u32),
        swap_time_s: 30.0,
        safety_margin_s: 10.0,
        ..SurveyParams::default()
    };
    let mut world_faults = Faults::default();
    if rng.random_bool(0.3) {
        // One UAV's pack drains up to 30 % faster than configured.
        world_faults.drain_factor = vec![(1, rng.random_range(1.0..1.3))];
    }
    if rng.random_bool(0.2) {
        world_faults.swap_time_factor = rng.random_range(1.0..3.0);
    }
    let mut faults = Vec::new();
    let horizon = 600.0;
    for _ in 0..rng.random_range(0..=3) {
        let at_s = rng.random_range(5.0..horizon);
        faults.push(match rng.random_range(0..3) {
            0 => Fault::KillPlanner {
                at_s,
                down_s: rng.random_range(1.0..120.0),
            },
            1 => Fault::KillBridge {
                at_s,
                down_s: rng.random_range(0.5..8.0),
            },
            _ => Fault::LinkLoss {
                uav: rng.random_range(1..=uavs as u8),
                at_s,
                for_s: rng.random_range(0.5..4.0),
            },
        });
    }
    Case {
        seed,
        params,
        world_faults,
        charge_time_s: 240.0,
        faults,
        with_planner: rng.random_bool(0.9),
    }
}

/// The fewest of `c`'s UAVs that no plan can spare a down ending: the
/// planning model, flying the drain and swap time the case's hardware
/// faults give (the true flight time), with packs without end at every
/// station (a relaxation: the stations' charging can only give fewer),
/// finds a plan for the rest only once this many are left out (every
/// subset tried, fleets of up to 3). So many UAVs may end down and
/// disarmed with the reason reported (home, or where they stand) without
/// a fault of ours; any more must finish or wait on a pad. The model
/// leaves missions at waypoints only (20 m apart in these surveys): a
/// bound, not an exact proof.
pub fn fewest_left_out(c: &Case) -> usize {
    let Ok(scn) = survey_scenario(&c.params) else {
        return 0;
    };
    let swap_factor = if c.world_faults.swap_time_factor > 0.0 {
        c.world_faults.swap_time_factor
    } else {
        1.0
    };
    let stations: Vec<_> = scn
        .stations
        .iter()
        .map(|st| droneport_model::Station {
            batteries: 1000,
            swap_time_s: st.swap_time_s * swap_factor,
            ..st.clone()
        })
        .collect();
    let uavs: Vec<_> = scn
        .uavs
        .iter()
        .map(|u| {
            let drain = c
                .world_faults
                .drain_factor
                .iter()
                .find(|(id, _)| *id == u.id)
                .map_or(1.0, |(_, f)| *f);
            let mut u = u.clone();
            u.max_flight_time_s /= drain;
            u
        })
        .collect();
    let n = uavs.len();
    let feasible = |kept: u32| {
        let one = droneport_model::Scenario {
            uavs: (0..n)
                .filter(|i| kept & (1 << i) != 0)
                .map(|i| uavs[i].clone())
                .collect(),
            stations: stations.clone(),
            ..scn.clone()
        };
        let sol = planner::search::Planner::new(planner::search::Limits::default()).solve(&one);
        sol.status != shared_types::PlanStatus::Infeasible
    };
    (0..n)
        .find(|&out| {
            (0u32..1 << n)
                .filter(|m| m.count_ones() as usize == n - out)
                .any(feasible)
        })
        .unwrap_or(n)
}

/// Runs `seed`'s case to its end.
pub fn run(seed: u64) -> (Case, Outcome) {
    let (c, mut pair) = pair_of(seed);
    let out = pair.run(LIMIT_S);
    (c, out)
}

/// Simulated time a case may take.
pub const LIMIT_S: f64 = 4000.0;

/// `seed`'s case, set up at time 0.
pub fn pair_of(seed: u64) -> (Case, Pair) {
    let c = case(seed);
    let scn = survey_scenario(&c.params).expect("a valid survey");
    let config = WorldConfig {
        charge_time_s: c.charge_time_s,
        faults: c.world_faults.clone(),
        ..WorldConfig::default()
    };
    let mut pair = Pair::new(&scn, config).with_faults(c.faults.clone());
    if !c.with_planner {
        pair = pair.without_planner();
    }
    (c, pair)
}

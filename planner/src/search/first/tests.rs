//! The first-plan tables against the full relaxation, and the mapping of
//! their plans onto it.

use super::*;
use crate::generate::{RandomParams, random};
use crate::model::validate;
use crate::scenario::{MissionSource, build};
use crate::search::Never;
use crate::search::relax::{relax, relax_nearest_until};

fn fleet(seed: u64, uavs: usize, waypoints: usize, stations: usize) -> Scenario {
    let p = RandomParams {
        seed,
        uavs,
        waypoints,
        stations,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").expect("valid")
}

#[test]
fn every_station_gives_the_full_tables() {
    // Nearest "all of them" is the relaxation itself, bit for bit (but
    // the joint search's order, which the construction does not read).
    for seed in 1..=4 {
        let scn = fleet(seed, 6, 40, 5);
        let all = relax_nearest_until(&scn, usize::MAX, &mut Never).expect("no clock");
        for ((q, f), lower) in all.tables.iter().zip(relax(&scn)).zip(&all.lower) {
            assert_eq!(q.options, f.options, "seed {seed}");
            assert_eq!(q.start_h.to_bits(), f.start_h.to_bits());
            assert_eq!(q.start_swaps, f.start_swaps);
            assert!(q.by_value.is_empty());
            // Every station computed exactly: the virtual option is the
            // least to and back over them, below the table's own bound.
            assert!(*lower <= f.start_h, "seed {seed}: {lower} > {}", f.start_h);
        }
    }
}

#[test]
fn nearest_options_are_full_options_and_never_cheaper() {
    for seed in 1..=6 {
        let scn = fleet(seed, 5, 60, 10);
        let full = relax(&scn);
        for m in [1, 2, 4] {
            let quick = relax_nearest_until(&scn, m, &mut Never).expect("no clock");
            for (u, (q, f)) in quick.tables.iter().zip(&full).enumerate() {
                let mut per_k = std::collections::BTreeMap::new();
                for o in &q.options {
                    *per_k.entry(o.k).or_insert(0usize) += 1;
                    let at = f
                        .options
                        .binary_search_by(|x| (x.k, x.station).cmp(&(o.k, o.station)))
                        .expect("a full option");
                    let g = &f.options[at];
                    // Same static facts; a cost-to-go over fewer options is
                    // never below the true one.
                    assert_eq!((g.to_t, g.back_t, g.energy), (o.to_t, o.back_t, o.energy));
                    assert_eq!((g.need, g.budget), (o.need, o.budget));
                    assert!(o.h >= g.h && o.h_swaps >= g.h_swaps, "seed {seed} uav {u}");
                    // The kept ones are among the m nearest stations there.
                    let p = scn.uavs[u].route.points[o.k as usize].xy();
                    let d2 = |si: usize| (scn.stations[si].position.xy() - p).norm_squared();
                    let mine = d2(o.station as usize);
                    let closer = (0..scn.stations.len()).filter(|&si| d2(si) < mine).count();
                    assert!(closer < m, "seed {seed} uav {u} k {}", o.k);
                }
                assert!(per_k.values().all(|&c| c <= m));
                assert!(q.start_h >= f.start_h);
                let lower = quick.lower[u];
                assert!(
                    lower <= f.start_h,
                    "seed {seed} uav {u}: {lower} > {}",
                    f.start_h
                );
                assert!(lower >= 0.0);
            }
        }
    }
}

#[test]
fn a_quick_plan_is_valid_and_maps_onto_the_full_tables() {
    let mut found = 0;
    for seed in 1..=5 {
        let scn = fleet(seed, 12, 80, 8);
        let first = quick_plan(&scn, &mut Never).expect("no clock");
        assert_eq!(first.lower.len(), scn.uavs.len());
        let Some(swaps) = first.swaps else {
            continue;
        };
        found += 1;
        assert!(validate(&scn, &swaps).0.is_empty(), "seed {seed}");
        let full = relax(&scn);
        let plan = onto(&full, &swaps).expect("a plan of the full problem");
        assert_eq!(swaps_of(&full, &plan), swaps);
        // Its energy there is the model's.
        let (_, traces) = validate(&scn, &swaps);
        let model: f64 = traces
            .iter()
            .flatten()
            .flat_map(|t| t.swaps.iter())
            .map(|s| s.energy_soc)
            .sum();
        let e = crate::search::improve::plan_energy(&full, &plan);
        assert!((e - model).abs() < 1e-9, "seed {seed}: {e} vs {model}");
    }
    assert!(found >= 3, "a first plan on {found} of 5 fleets");
}

#[test]
fn onto_refuses_what_is_not_an_option() {
    let scn = fleet(1, 3, 30, 5);
    let full = relax(&scn);
    let mut swaps = vec![Vec::new(); 3];
    assert!(onto(&full, &swaps).is_some());
    swaps[1].push((full[1].n + 5, 0)); // past the route's end
    assert!(onto(&full, &swaps).is_none());
    assert!(onto(&full, &vec![Vec::new(); 2]).is_none()); // wrong fleet
}

#[test]
fn finished_tables_bound_the_fleet() {
    let scn = fleet(2, 8, 50, 5);
    let full = relax(&scn);
    let lower = relax_nearest_until(&scn, 2, &mut Never)
        .expect("no clock")
        .lower;
    let all = finished_bound(&full, None);
    for m in 0..=full.len() {
        // Each finished table raises it: its start_h is at least the
        // lower bound it replaces.
        let b = finished_bound(&full[..m], Some(&lower));
        assert!(b <= all + 1e-12);
        assert!(b >= finished_bound(&full[..m], None));
        if m > 0 {
            assert!(b >= finished_bound(&full[..m - 1], Some(&lower)) - 1e-12);
        }
    }
    assert_eq!(finished_bound(&[], None), 0.0);
}

/// The lower bound on instances with heights: surveys fly high above the
/// stations' pads, and the virtual option's height must stay below every
/// station's.
#[test]
fn the_lower_bound_holds_with_vertical_rates() {
    use crate::generate::SurveyParams;
    use crate::generate::survey::{StationLayout, survey_scenario};
    for (uavs, every) in [(4, None), (8, Some(20.0))] {
        let p = SurveyParams {
            uavs,
            stations: uavs / 2,
            batteries: 8,
            station_layout: StationLayout::Between,
            waypoint_every_m: every,
            ..SurveyParams::default()
        };
        let scn = survey_scenario(&p).expect("survey");
        let full = relax(&scn);
        for m in [1, 2, 3] {
            let first = relax_nearest_until(&scn, m, &mut Never).expect("no clock");
            for (u, (l, f)) in first.lower.iter().zip(&full).enumerate() {
                assert!(
                    *l <= f.start_h,
                    "{uavs} UAVs, m {m}, uav {u}: {l} > {}",
                    f.start_h
                );
            }
            // Not a trivial bound: most of the relaxation's.
            let (l, f): (f64, f64) = (first.lower.iter().sum(), finished_bound(&full, None));
            assert!(l >= 0.5 * f, "{uavs} UAVs, m {m}: {l} against {f}");
        }
    }
}

//! Per-UAV relaxation tables kept between replans: a table is a value
//! computed from its UAV and the stations, so a UAV whose inputs are bit
//! for bit those of the last replan keeps its table; only UAVs whose state
//! changed are relaxed again.

use crate::model::Scenario;
use crate::search::relax::{UavTable, relax_uav};

/// What [`relax_uav`] reads for UAV `ui`, as bits: equal keys give equal
/// tables. Keep it in step with `relax_uav` (the test
/// `cached_tables_are_fresh_ones` compares the two on random changes).
/// Of a station, what the table reads: its position and swap time,
/// whether it has a pack at all and whether its pad is usable for the UAV
/// (not how many packs or until when the pad is held: the joint search
/// checks those), so a station losing one of several packs relaxes no UAV
/// again.
fn key(scn: &Scenario, ui: usize, out: &mut Vec<u64>) {
    out.clear();
    let u = &scn.uavs[ui];
    let opt = |x: Option<f64>| x.map_or(u64::MAX, f64::to_bits);
    out.extend([
        scn.min_soc.to_bits(),
        opt(scn.max_leg_to_station_s),
        u64::from(u.id),
        u64::from(u.grounded),
        u.soc.to_bits(),
        u.max_flight_time_s.to_bits(),
        u.speed_mps.to_bits(),
        opt(u.vertical.map(|v| v.climb_mps)),
        opt(u.vertical.map(|v| v.descent_mps)),
        u.route.points.len() as u64,
    ]);
    let r = &u.route;
    for k in 0..r.points.len() {
        let p = &r.points[k];
        let sp = &r.speeds[k];
        out.extend([
            p.x.to_bits(),
            p.y.to_bits(),
            p.z.to_bits(),
            sp.horizontal_mps.to_bits(),
            opt(sp.vertical.map(|v| v.climb_mps)),
            opt(sp.vertical.map(|v| v.descent_mps)),
            r.holds[k].to_bits(),
        ]);
    }
    out.push(scn.stations.len() as u64);
    for st in &scn.stations {
        out.extend([
            u64::from(st.id),
            st.position.x.to_bits(),
            st.position.y.to_bits(),
            st.position.z.to_bits(),
            u64::from(st.batteries.min(1)),
            st.swap_time_s.to_bits(),
            u64::from(st.usable_for(u.id)),
        ]);
    }
}

/// The tables of the last scenario, each with the key it was made from.
///
/// ```
/// use planner::generate::{RandomParams, random};
/// use planner::scenario::{MissionSource, build};
/// use planner::search::replan::TableCache;
/// let file = random(&RandomParams { seed: 3, uavs: 4, ..RandomParams::default() }).unwrap();
/// let mut scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
/// let mut cache = TableCache::default();
/// assert_eq!(cache.update(&scn), 4, "all new");
/// scn.uavs[2].soc -= 0.05;
/// assert_eq!(cache.update(&scn), 1, "only the UAV that changed");
/// assert_eq!(cache.tables().len(), 4);
/// ```
#[derive(Debug, Default)]
pub struct TableCache {
    tables: Vec<UavTable>,
    keys: Vec<Vec<u64>>,
    ids: Vec<u8>,
    /// Tables by UAV id, taken out while a new scenario is keyed.
    spare: Vec<(u8, Vec<u64>, UavTable)>,
    scratch: Vec<u64>,
}

impl TableCache {
    /// Make the tables those of `scn` (scenario order), relaxing only the
    /// UAVs whose key changed or that are new; returns how many were
    /// relaxed. UAVs gone are forgotten.
    pub fn update(&mut self, scn: &Scenario) -> usize {
        self.spare.clear();
        for ((t, k), id) in self
            .tables
            .drain(..)
            .zip(self.keys.drain(..))
            .zip(self.ids.drain(..))
        {
            self.spare.push((id, k, t));
        }
        let mut relaxed = 0;
        for ui in 0..scn.uavs.len() {
            key(scn, ui, &mut self.scratch);
            let id = scn.uavs[ui].id;
            let hit = self
                .spare
                .iter()
                .position(|(i, k, _)| *i == id && *k == self.scratch);
            let table = match hit {
                Some(i) => self.spare.swap_remove(i).2,
                None => {
                    relaxed += 1;
                    relax_uav(scn, ui)
                }
            };
            self.tables.push(table);
            self.keys.push(self.scratch.clone());
            self.ids.push(id);
        }
        self.spare.clear();
        relaxed
    }

    /// The tables of the scenario of the last [`TableCache::update`].
    pub fn tables(&self) -> &[UavTable] {
        &self.tables
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{RandomParams, random};
    use crate::scenario::{MissionSource, build};
    use rand::{Rng, SeedableRng};

    /// Random small changes, one at a time: the cached tables are always
    /// exactly what a fresh relaxation gives.
    #[test]
    fn cached_tables_are_fresh_ones() {
        let file = random(&RandomParams {
            seed: 5,
            uavs: 5,
            waypoints: 30,
            ..RandomParams::default()
        })
        .unwrap();
        let mut scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut cache = TableCache::default();
        for step in 0..40 {
            let u = rng.random_range(0..scn.uavs.len());
            match step % 4 {
                0 => scn.uavs[u].soc = (scn.uavs[u].soc - 0.05).max(0.3),
                1 if scn.uavs[u].route.points.len() > 3 => {
                    let r = &mut scn.uavs[u].route;
                    r.points.remove(0);
                    r.seqs.remove(0);
                    r.speeds.remove(0);
                    r.holds.remove(0);
                    r.holds[0] = 0.0;
                }
                2 => {
                    let s = rng.random_range(0..scn.stations.len());
                    scn.stations[s].batteries = scn.stations[s].batteries.saturating_sub(1);
                }
                _ => {
                    let s = rng.random_range(0..scn.stations.len());
                    scn.stations[s].free_at_s = if rng.random_bool(0.3) {
                        f64::INFINITY
                    } else {
                        rng.random_range(0.0..100.0)
                    };
                }
            }
            cache.update(&scn);
            let fresh = crate::search::relax::relax(&scn);
            assert_eq!(
                format!("{:?}", cache.tables()),
                format!("{fresh:?}"),
                "step {step}"
            );
        }
    }
}

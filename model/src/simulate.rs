//! Flying one UAV's route with a set of swaps, and checking a whole plan
//! against the four feasibility rules (rule 3 also against the pads held
//! now: no window starts before its station's `free_at_s`). The arithmetic runs leg after leg,
//! in the order an independent checker does, so reported numbers agree.

use super::{SOC_EPS, Scenario, TIME_EPS, windows_overlap};

/// Times and charges of one swap, recomputed from `(k, station)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwapTiming {
    /// Route index the swap leaves from.
    pub k: usize,
    /// Index of the station in the scenario.
    pub station: usize,
    pub depart_s: f64,
    pub arrive_station_s: f64,
    pub swap_end_s: f64,
    pub resume_s: f64,
    pub soc_at_station: f64,
    /// Round trip Pk -> station -> Pk, in SoC.
    pub energy_soc: f64,
    /// One-way flight time Pk -> station.
    pub to_station_s: f64,
}

/// Where a UAV arrives, and with how much charge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arrival {
    /// Route point Pk on the way out (not after a swap).
    Point { k: usize },
    /// A station, for the swap leaving from Pk.
    Station { k: usize, station: usize },
    /// Back at Pk after the swap.
    Back { k: usize, station: usize },
}

/// A UAV's flight with its swaps.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub swaps: Vec<SwapTiming>,
    /// Every arrival with its time and SoC, in flight order.
    pub arrivals: Vec<(Arrival, f64, f64)>,
    /// Arrival time at Pn.
    pub planned_time_s: f64,
    /// Lowest SoC of the flight: the initial SoC and every arrival.
    pub min_soc: f64,
}

/// Fly UAV `uav` (index) with swaps `(k, station index)` in increasing k.
///
/// ```
/// # let toml = r#"
/// # frame = "local"
/// # [planner]
/// # min_soc = 0.2
/// # safety_margin_s = 10.0
/// # [[uav]]
/// # id = 1
/// # speed_mps = 1.0
/// # max_flight_time_s = 100.0
/// # soc = 1.0
/// # position = [0.0, 0.0, 0.0]
/// # waypoints = [[30.0, 0.0, 0.0], [60.0, 0.0, 0.0], [90.0, 0.0, 0.0]]
/// # [[station]]
/// # id = 201
/// # position = [60.0, 5.0, 0.0]
/// # batteries = 1
/// # swap_time_s = 20.0
/// # "#;
/// // One UAV at 1 m/s on a 100 s battery; a station 5 m from P2.
/// let scn = droneport_model::scenario::from_toml(toml, "s.toml".as_ref(), ".".as_ref(), "s").unwrap();
/// let trace = droneport_model::simulate(&scn, 0, &[(2, 0)]);
/// assert_eq!(trace.swaps[0].arrive_station_s, 65.0);
/// assert_eq!(trace.swaps[0].resume_s, 90.0); // 5 s there, 20 s swap, 5 s back
/// assert_eq!(trace.planned_time_s, 120.0);
/// ```
///
/// The caller guarantees the swaps are well formed (strictly increasing k
/// below the route's last index, known stations); [`validate`] checks that.
pub fn simulate(scn: &Scenario, uav: usize, swaps: &[(usize, usize)]) -> Trace {
    let u = &scn.uavs[uav];
    let (mut t, mut soc) = (0.0_f64, u.soc);
    let mut arrivals = Vec::with_capacity(u.route.points.len() + 2 * swaps.len());
    let mut out = Vec::with_capacity(swaps.len());
    let mut next = swaps.iter().peekable();
    for k in 0..=u.route.last() {
        if k > 0 {
            let leg = u.leg_time(k);
            t += leg;
            soc -= u.soc_use(leg);
            arrivals.push((Arrival::Point { k }, t, soc));
        }
        if let Some(&&(sk, si)) = next.peek()
            && sk == k
        {
            next.next();
            let st = &scn.stations[si];
            let to_t = u.time_to_station(k, st);
            let to_soc = u.soc_use(to_t);
            let back_t = u.time_from_station(k, st);
            let back_soc = u.soc_use(back_t);
            let arrive = t + to_t;
            let soc_st = soc - to_soc;
            arrivals.push((Arrival::Station { k, station: si }, arrive, soc_st));
            let end = arrive + st.swap_time_s;
            let resume = end + back_t;
            out.push(SwapTiming {
                k,
                station: si,
                depart_s: t,
                arrive_station_s: arrive,
                swap_end_s: end,
                resume_s: resume,
                soc_at_station: soc_st,
                energy_soc: to_soc + back_soc,
                to_station_s: to_t,
            });
            t = resume;
            soc = 1.0 - back_soc;
            arrivals.push((Arrival::Back { k, station: si }, t, soc));
        }
    }
    let min_soc = arrivals.iter().map(|a| a.2).fold(u.soc, f64::min);
    Trace {
        swaps: out,
        arrivals,
        planned_time_s: t,
        min_soc,
    }
}

/// A broken rule of a plan.
#[derive(Debug, Clone, PartialEq)]
pub enum Violation {
    /// A swap names a UAV or station index that does not exist, or a k
    /// outside 0..n, or a UAV's ks do not strictly increase.
    Malformed(String),
    /// Rule 1: an arrival below min SoC.
    LowSoc {
        uav: usize,
        arrival: Arrival,
        time_s: f64,
        soc: f64,
    },
    /// Rule 2: more swaps than charged batteries.
    Batteries {
        station: usize,
        swaps: usize,
        batteries: u32,
    },
    /// Rule 3: two blocking windows of one station overlap.
    Windows {
        station: usize,
        a: (usize, usize),
        b: (usize, usize),
    },
    /// Rule 4: a flight to a station longer than allowed.
    LegTooLong { uav: usize, k: usize, seconds: f64 },
    /// Rule 3 against a live hold: a blocking window that starts before
    /// the station's pad is free ([`Station::free_at_for`](crate::Station::free_at_for)).
    PadBusy {
        station: usize,
        uav: usize,
        k: usize,
        window_start_s: f64,
        free_at_s: f64,
    },
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::Malformed(s) => write!(f, "malformed plan: {s}"),
            Violation::LowSoc {
                uav,
                arrival,
                time_s,
                soc,
            } => write!(
                f,
                "rule 1: uav index {uav} arrives at {arrival:?} at {time_s:.3} s with SoC {soc:.6}"
            ),
            Violation::Batteries {
                station,
                swaps,
                batteries,
            } => write!(
                f,
                "rule 2: station index {station} does {swaps} swaps with {batteries} batteries"
            ),
            Violation::Windows { station, a, b } => write!(
                f,
                "rule 3: station index {station}: windows of (uav, k) {a:?} and {b:?} overlap"
            ),
            Violation::LegTooLong { uav, k, seconds } => write!(
                f,
                "rule 4: uav index {uav} k {k}: flight to the station takes {seconds:.3} s"
            ),
            Violation::PadBusy {
                station,
                uav,
                k,
                window_start_s,
                free_at_s,
            } => write!(
                f,
                "rule 3: station index {station} busy until t={free_at_s:.3} s: the window of \
                 (uav, k) ({uav}, {k}) starts at {window_start_s:.3} s"
            ),
        }
    }
}

/// Check a plan, given per UAV (by index) its swaps `(k, station index)`.
/// Returns every violation and, when the plan is well formed, the traces.
pub fn validate(
    scn: &Scenario,
    swaps: &[Vec<(usize, usize)>],
) -> (Vec<Violation>, Option<Vec<Trace>>) {
    let mut v = Vec::new();
    if swaps.len() != scn.uavs.len() {
        v.push(Violation::Malformed(format!(
            "{} swap lists for {} UAVs",
            swaps.len(),
            scn.uavs.len()
        )));
        return (v, None);
    }
    for (ui, list) in swaps.iter().enumerate() {
        let n = scn.uavs[ui].route.last();
        let mut prev: Option<usize> = None;
        for &(k, s) in list {
            if s >= scn.stations.len() || k >= n || prev.is_some_and(|p| k <= p) {
                v.push(Violation::Malformed(format!(
                    "uav index {ui}: swap (k {k}, station index {s}) with route last index {n}"
                )));
            } else if k == 0 && scn.uavs[ui].grounded {
                v.push(Violation::Malformed(format!(
                    "uav index {ui}: swap at k 0 while it stands on the ground"
                )));
            }
            prev = Some(k);
        }
    }
    if !v.is_empty() {
        return (v, None);
    }
    let lim = scn.min_soc - SOC_EPS;
    let traces: Vec<Trace> = (0..scn.uavs.len())
        .map(|ui| simulate(scn, ui, &swaps[ui]))
        .collect();
    let mut per_station: Vec<Vec<([f64; 2], usize, usize)>> = vec![Vec::new(); scn.stations.len()];
    for (ui, tr) in traces.iter().enumerate() {
        for &(arrival, time_s, soc) in &tr.arrivals {
            if soc < lim {
                v.push(Violation::LowSoc {
                    uav: ui,
                    arrival,
                    time_s,
                    soc,
                });
            }
        }
        for sw in &tr.swaps {
            let st = &scn.stations[sw.station];
            let window = scn.window(st, sw.arrive_station_s);
            let id = scn.uavs[ui].id;
            if !st.pad_free_for(id, window) {
                v.push(Violation::PadBusy {
                    station: sw.station,
                    uav: ui,
                    k: sw.k,
                    window_start_s: window[0],
                    free_at_s: st.free_at_for(id),
                });
            }
            per_station[sw.station].push((window, ui, sw.k));
            if let Some(max) = scn.max_leg_to_station_s
                && sw.to_station_s > max + TIME_EPS
            {
                v.push(Violation::LegTooLong {
                    uav: ui,
                    k: sw.k,
                    seconds: sw.to_station_s,
                });
            }
        }
    }
    for (si, ws) in per_station.iter_mut().enumerate() {
        let st = &scn.stations[si];
        if ws.len() > st.batteries as usize {
            v.push(Violation::Batteries {
                station: si,
                swaps: ws.len(),
                batteries: st.batteries,
            });
        }
        ws.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
        for i in 0..ws.len() {
            for j in i + 1..ws.len() {
                if !windows_overlap(ws[i].0, ws[j].0) {
                    if ws[j].0[0] >= ws[i].0[1] - TIME_EPS {
                        break;
                    }
                    continue;
                }
                v.push(Violation::Windows {
                    station: si,
                    a: (ws[i].1, ws[i].2),
                    b: (ws[j].1, ws[j].2),
                });
            }
        }
    }
    (v, Some(traces))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Point, Station, Uav};

    /// One UAV flying east at 1 m/s on a 100 s battery, a station 5 m north
    /// of P2, margins of 10 s.
    fn line() -> Scenario {
        let points = [0.0, 30.0, 60.0, 90.0]
            .iter()
            .map(|&x| Point::new(x, 0.0, 0.0))
            .collect::<Vec<_>>();
        Scenario {
            name: "line".into(),
            origin: None,
            min_soc: 0.2,
            safety_margin_s: 10.0,
            max_leg_to_station_s: None,
            uavs: vec![Uav::on_points(1, 1.0, 100.0, 1.0, points)],
            stations: vec![Station::free(201, Point::new(60.0, 5.0, 0.0), 1, 20.0)],
        }
    }

    #[test]
    fn a_swap_takes_the_times_and_charges_of_the_model() {
        let scn = line();
        let tr = simulate(&scn, 0, &[(2, 0)]);
        let s = tr.swaps[0];
        assert_eq!(
            (s.depart_s, s.arrive_station_s, s.swap_end_s, s.resume_s),
            (60.0, 65.0, 85.0, 90.0)
        );
        assert!((s.soc_at_station - 0.35).abs() < 1e-12);
        assert!((s.energy_soc - 0.1).abs() < 1e-12);
        // Back at P2 with 1 - 0.05, then 30 s to P3.
        assert!((tr.planned_time_s - 120.0).abs() < 1e-12);
        assert!((tr.min_soc - 0.35).abs() < 1e-12);
        assert_eq!(tr.arrivals.len(), 3 + 2);
        let (v, _) = validate(&scn, &[vec![(2, 0)]]);
        assert!(v.is_empty(), "{v:?}");
    }

    #[test]
    fn validate_names_each_broken_rule() {
        let mut scn = line();
        // No swap: P3 reached with SoC 0.1.
        let (v, _) = validate(&scn, &[vec![]]);
        assert!(
            matches!(
                v[..],
                [Violation::LowSoc {
                    arrival: Arrival::Point { k: 3 },
                    ..
                }]
            ),
            "{v:?}"
        );
        // Two swaps on one battery.
        let (v, _) = validate(&scn, &[vec![(1, 0), (2, 0)]]);
        assert!(
            v.iter()
                .any(|x| matches!(x, Violation::Batteries { swaps: 2, .. })),
            "{v:?}"
        );
        // With two batteries and 100 s margins their windows, arriving at
        // 60.4 s and 145.8 s, overlap.
        scn.stations[0].batteries = 2;
        scn.safety_margin_s = 100.0;
        let (v, _) = validate(&scn, &[vec![(1, 0), (2, 0)]]);
        assert!(
            v.iter().any(|x| matches!(x, Violation::Windows { .. })),
            "{v:?}"
        );
        // Rule 4.
        scn.safety_margin_s = 10.0;
        scn.max_leg_to_station_s = Some(4.0);
        let (v, _) = validate(&scn, &[vec![(2, 0)]]);
        assert!(
            v.iter()
                .any(|x| matches!(x, Violation::LegTooLong { k: 2, .. })),
            "{v:?}"
        );
        // A UAV standing on the ground leaves only from the air.
        scn.max_leg_to_station_s = None;
        scn.uavs[0].grounded = true;
        let (v, _) = validate(&scn, &[vec![(0, 0)]]);
        assert!(matches!(v[..], [Violation::Malformed(_)]), "{v:?}");
        let (v, _) = validate(&scn, &[vec![(1, 0)]]);
        assert!(
            !v.iter().any(|x| matches!(x, Violation::Malformed(_))),
            "{v:?}"
        );
        scn.uavs[0].grounded = false;
        // Malformed: k at the last point, and ks not increasing.
        let (v, t) = validate(&scn, &[vec![(3, 0)]]);
        assert!(matches!(v[..], [Violation::Malformed(_)]) && t.is_none());
        let (v, _) = validate(&scn, &[vec![(2, 0), (1, 0)]]);
        assert!(matches!(v[..], [Violation::Malformed(_)]));
    }

    #[test]
    fn a_window_before_the_pad_is_free_is_named() {
        let mut scn = line();
        // The swap from P2 arrives at 65 s: its window starts at 55 s.
        scn.stations[0].free_at_s = 55.5;
        let (v, _) = validate(&scn, &[vec![(2, 0)]]);
        assert!(
            matches!(
                v[..],
                [Violation::PadBusy {
                    station: 0,
                    uav: 0,
                    k: 2,
                    ..
                }]
            ),
            "{v:?}"
        );
        assert!(v[0].to_string().contains("busy until t=55.500"), "{}", v[0]);
        // Exactly at the start is fine; the holder itself is never blocked.
        scn.stations[0].free_at_s = 55.0;
        assert!(validate(&scn, &[vec![(2, 0)]]).0.is_empty());
        scn.stations[0].free_at_s = f64::INFINITY;
        assert!(!validate(&scn, &[vec![(2, 0)]]).0.is_empty());
        scn.stations[0].held_by = Some(1);
        assert!(validate(&scn, &[vec![(2, 0)]]).0.is_empty());
    }

    #[test]
    fn touching_windows_do_not_overlap() {
        assert!(!crate::windows_overlap([0.0, 10.0], [10.0, 20.0]));
        assert!(!crate::windows_overlap([0.0, 10.0], [10.0 - 5e-10, 20.0]));
        assert!(crate::windows_overlap([0.0, 10.0], [9.99, 20.0]));
    }
}

//! The safe action the bridge takes on its own for a UAV no plan covers.
//!
//! Whatever the planner does (no plan, infeasible, refused, stale, a
//! planner that died), every airborne UAV without a swap taken on is
//! judged here with the planning model on the live scenario: while it can
//! still finish its mission above min SoC, or has margin left, nothing
//! happens; near the reserve it is sent, in this order of preference:
//! 1. to the station it reaches with the most charge left among those with
//!    a pack for it ([`SafeChoice::Swap`]); a pad another UAV holds counts
//!    with the wait until the holder has left (the live scenario's
//!    `free_at_s`), held where the UAV is ([`SwapPhase::WaitPad`]);
//! 2. else to the pad it reaches best, to land and wait there for a pack
//!    to charge ([`SafeChoice::WaitForPack`]);
//! 3. else, with `bridge.relaunch`, to hold by a held pad, landing there
//!    when the wait outlasts the charge, to hop onto it once free
//!    ([`SafeChoice::HoldOrLand`], [`super::hold_or_land`]);
//! 4. else home or down ([`SafeChoice::Abort`]: the deployment's
//!    `bridge.on_failure`, RTL when that is "hold"), before the vehicle's own
//!    battery failsafe; sent home or down, a UAV is sent out again once a
//!    pad is in reach ([`super::relaunch`]).
//!
//! The first of these it reaches above the live reserve is taken once the
//! reserve is near (or would be out of reach from its next waypoint); a
//! pad no other UAV's planned swap counts on first. When none is: a pad
//! free now, then a held pad whose counted wait keeps min SoC by the
//! guard's margin (an overrun wait ends down where the UAV is), else the
//! least bad at once, landing where it is among them. A held pad's wait
//! never beats a mission whose end keeps min SoC; a UAV already waiting for
//! one is sent to a free station instead when its wait would end under the
//! reserve ([`better_than_waiting`]).

use droneport_model::deployment::OnFailure;
use droneport_model::{LegShape, Point, Scenario, Station, Uav};
use shared_types::ipc::SafeAction;
#[cfg(doc)]
use shared_types::ipc::SwapPhase;

use super::hold_or_land::{HoldOrLand, hold_or_land};
use super::reservations::PadAvailability;

impl From<HoldOrLand> for SafeChoice {
    fn from(h: HoldOrLand) -> Self {
        SafeChoice::HoldOrLand {
            station: h.station,
            predicted_soc: h.counted_soc,
            land_floor: h.land_floor,
        }
    }
}

/// How close to the reserve a UAV without a swap may come before the
/// guard acts: SoC above min_soc at the pad (or home). Telemetry is whole
/// percent and the live model already plans one step low
/// (`droneport_model::live::SOC_REPORT_STEP`).
pub const RESERVE_MARGIN: f64 = 0.03;

/// What the guard decided for one UAV.
#[derive(Debug, Clone, PartialEq)]
pub enum SafeChoice {
    /// Leave now for this station: a free pad and a pack for the UAV.
    Swap { station: u8, predicted_soc: f64 },
    /// No pack reachable: land on this free pad, wait for one to charge.
    WaitForPack { station: u8, predicted_soc: f64 },
    /// No station keeps the reserve with its wait: hold by this one's
    /// held pad, land there at `land_floor` if the wait outlasts it, and
    /// hop onto the pad once free ([`super::hold_or_land`]).
    /// `predicted_soc`: on the pad if the holder leaves when counted.
    HoldOrLand {
        station: u8,
        predicted_soc: f64,
        land_floor: f64,
    },
    /// No free pad reachable: RTL or land now.
    Abort {
        action: SafeAction,
        predicted_soc: f64,
    },
}

impl SafeChoice {
    /// The SoC predicted where it ends up.
    pub fn predicted_soc(&self) -> f64 {
        match self {
            SafeChoice::Swap { predicted_soc, .. }
            | SafeChoice::WaitForPack { predicted_soc, .. }
            | SafeChoice::HoldOrLand { predicted_soc, .. }
            | SafeChoice::Abort { predicted_soc, .. } => *predicted_soc,
        }
    }

    /// Preference: a swap, then waiting for a pack, then holding by a
    /// held pad (landing there if need be), then abort.
    fn rank(&self) -> u8 {
        match self {
            SafeChoice::Swap { .. } => 0,
            SafeChoice::WaitForPack { .. } => 1,
            SafeChoice::HoldOrLand { .. } => 2,
            SafeChoice::Abort { .. } => 3,
        }
    }

    /// The reason logged and published with the decision; `pad_free`:
    /// the chosen station's pad is free now (else its holder's counted
    /// wait is in the prediction).
    pub fn reason(&self, soc: f64, min_soc: f64, pad_free: bool) -> String {
        let pad = if pad_free {
            "a free pad"
        } else {
            "a pad its holder leaves in time (the wait counted)"
        };
        match self {
            SafeChoice::Swap {
                station,
                predicted_soc,
            } => format!(
                "no plan covers the UAV and the reserve is near, or out of reach from its next \
                 waypoint (SoC {soc:.2}, min {min_soc:.2}): \
                 station {station} has {pad} and a pack, {predicted_soc:.2} SoC on arrival"
            ),
            SafeChoice::WaitForPack {
                station,
                predicted_soc,
            } => format!(
                "no station with a pack is in reach (SoC {soc:.2}): landing on {pad} of \
                 station {station} ({predicted_soc:.2} SoC on arrival) to wait for one to charge"
            ),
            SafeChoice::HoldOrLand {
                station,
                predicted_soc,
                land_floor,
            } => format!(
                "no station keeps the reserve with its wait (SoC {soc:.2}): holding by the held \
                 pad of station {station} ({predicted_soc:.2} SoC on it if its holder leaves \
                 when counted), landing there at {land_floor:.2} to hop onto it once free"
            ),
            SafeChoice::Abort {
                action,
                predicted_soc,
            } => format!(
                "no free pad is in reach (SoC {soc:.2}, min {min_soc:.2}): {action:?} before the \
                 vehicle's failsafe ({predicted_soc:.2} SoC predicted)"
            ),
        }
    }
}

/// The guard's decision for UAV `uav` of `scn` (the live scenario: the
/// UAV at P0 with its mission left), or `None` while it needs none.
/// `in_mission`: the UAV flies its mission (it may finish it without a
/// swap); a UAV holding or flying elsewhere only drains. `avail` says
/// what each station offers this UAV.
pub fn safe_choice(
    scn: &Scenario,
    uav: u8,
    in_mission: bool,
    avail: impl Fn(u8) -> PadAvailability,
    policy: GuardPolicy,
) -> Option<SafeChoice> {
    let u = &scn.uavs[scn.uav_index(uav)?];
    let mission_end = u.soc - u.soc_use(u.original_time());
    if in_mission && mission_end >= scn.min_soc {
        return None; // it finishes its mission without a swap
    }
    let choice = choose(scn, u, in_mission, &avail, policy)?;
    let no_better = in_mission
        && match &choice {
            // Going home or down leaves no more charge than the rest of
            // the mission (its own RTL, say) would, or the rest keeps min
            // SoC anyway: finished instead (never down in a field when
            // the mission ends safely).
            SafeChoice::Abort { predicted_soc, .. } => {
                mission_end >= predicted_soc - ABORT_NO_BETTER || mission_end >= policy.min_soc
            }
            // It leaves the mission on a guess: never when its end keeps
            // min SoC.
            SafeChoice::HoldOrLand { .. } => mission_end >= policy.min_soc,
            // Flying on keeps min SoC (planned one report step low, with
            // the worse of learned and configured drain; only the live
            // reserve's allowance is missing) and a fresh pack would not
            // end the mission better: a swap there only repeats itself
            // (after it the rest is as short of the reserve as before),
            // or it is back from a swap with no waypoint flown since.
            // Or the pad is held by another UAV: the wait for it is a
            // guess (its swap may overrun), the mission's end is not.
            SafeChoice::Swap { station, .. } | SafeChoice::WaitForPack { station, .. } => {
                mission_end >= policy.min_soc
                    && (policy.just_swapped
                        || !avail(*station).pad_free
                        || scn
                            .stations
                            .iter()
                            .find(|st| st.id == *station)
                            .is_some_and(|st| after_swap_end(u, st) < mission_end + SWAP_NO_BETTER))
            }
        };
    (!no_better).then_some(choice)
}

/// For a UAV whose swap at `station` waits for a pad another UAV holds
/// (holding near it, [`SwapPhase::WaitPad`], or not yet left, `WaitPk`):
/// another station to go to now, `(station, SoC predicted there)`, when the
/// wait (the holder's swap and take-off, `free_at_s`) would end under the
/// live reserve by the guard's margin even leaving now, and that one has a
/// free pad and a pack reached above it (a held one is not: two held pads
/// traded for each other every period). Waiting on until the pad here is out
/// of reach too would leave nothing (a UAV landed in a field while a second
/// station stood free; one flew on to its Pk for a pad the guard had given
/// another UAV meanwhile); `None` while waiting is as good.
pub fn better_than_waiting(
    scn: &Scenario,
    uav: u8,
    station: u8,
    avail: impl Fn(u8) -> PadAvailability,
) -> Option<(u8, f64)> {
    let u = &scn.uavs[scn.uav_index(uav)?];
    let here = scn.stations.iter().find(|st| st.id == station)?;
    let waited = left_via(u, 0, 0.0, here, avail(station)).unwrap_or(f64::NEG_INFINITY);
    tracing::debug!(
        uav,
        station,
        waited,
        reserve = scn.min_soc,
        "waiting for a pad: SoC predicted there"
    );
    if waited >= scn.min_soc + RESERVE_MARGIN {
        return None;
    }
    scn.stations
        .iter()
        .filter(|st| st.id != station && avail(st.id).can_swap())
        .filter_map(|st| Some((st.id, left_via(u, 0, 0.0, st, avail(st.id))?)))
        .filter(|(_, left)| *left >= scn.min_soc && *left > waited)
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// SoC left at `st` flying there from Pk, reached `t_k` s from now, or
/// holding near it until its pad is free (`free_at_s` of the live
/// scenario: the holder's swap and take-off, counted from now) and then
/// making the approach ([`Uav::time_to_held_station`]). `None` for a pad
/// held for good.
fn left_via(u: &Uav, k: usize, t_k: f64, st: &Station, a: PadAvailability) -> Option<f64> {
    let wait = if a.pad_free {
        0.0
    } else {
        st.free_at_for(u.id)
    };
    wait.is_finite()
        .then(|| u.soc - u.soc_use(t_k + u.time_to_held_station(k, st, wait - t_k)))
}

/// What the guard goes by besides the live scenario: the deployment's
/// rules and what the bridge knows of the UAV's last swap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardPolicy {
    /// Home or down when no pad is left ([`SafeChoice::Abort`]).
    pub on_failure: OnFailure,
    /// The deployment's min SoC (the live scenario's reserve is higher by
    /// the approach allowance).
    pub min_soc: f64,
    /// Back from a swap with no waypoint flown since: another pack now
    /// would leave the mission just as short (a swap after every swap).
    pub just_swapped: bool,
    /// `bridge.relaunch`: a UAV landed by a held pad is sent onto it
    /// later ([`SafeChoice::HoldOrLand`] is offered only then).
    pub relaunch: bool,
}

/// How much more charge an abort must leave than finishing the mission to
/// be taken instead of it (SoC).
const ABORT_NO_BETTER: f64 = 0.005;

/// How much more charge at the mission's end a swap must promise to be
/// taken when flying on keeps min SoC (SoC).
const SWAP_NO_BETTER: f64 = 0.02;

/// The mission's end after a fresh pack at `st`, leaving now and resuming
/// where the UAV is (the model's swap from P0).
fn after_swap_end(u: &Uav, st: &Station) -> f64 {
    1.0 - u.soc_use(u.time_from_station(0, st) + u.original_time())
}

fn choose(
    scn: &Scenario,
    u: &Uav,
    in_mission: bool,
    avail: &impl Fn(u8) -> PadAvailability,
    policy: GuardPolicy,
) -> Option<SafeChoice> {
    let on_failure = policy.on_failure;
    let near = |left: f64| left <= scn.min_soc + RESERVE_MARGIN;
    let now = options(scn, u, 0, 0.0, avail, on_failure);
    tracing::debug!(uav = u.id, reserve = scn.min_soc, options = ?now, "reserve guard: options now");
    // The first of these the UAV reaches above min SoC, once it is near;
    // none: the least bad at once, landing where it is among them (RTL
    // that cannot make it home drains the pack in the air).
    // A pad free now reached above the deployment's min SoC, though under
    // the live reserve (min SoC and the approach allowance): better than
    // landing in a field or going home with the mission unfinished (a
    // held pad's wait is a guess: never on less than the reserve).
    let free_now = |c: &SafeChoice| match c {
        SafeChoice::Swap { station, .. } | SafeChoice::WaitForPack { station, .. } => {
            avail(*station).pad_free
        }
        SafeChoice::HoldOrLand { .. } | SafeChoice::Abort { .. } => false,
    };
    let pad_now = now
        .iter()
        .find(|c| free_now(c) && c.predicted_soc() >= policy.min_soc);
    let Some(first) = now.iter().find(|c| c.predicted_soc() >= scn.min_soc) else {
        if let Some(pad) = pad_now {
            return Some(pad.clone());
        }
        // Then a held pad whose counted wait keeps min SoC: should the
        // holder overrun, the wait ends down where the UAV is, at about
        // what landing here now would leave; kept to, the mission goes on.
        // The holder leaving on time is a guess: with the guard's margin.
        if let Some(wait) = now.iter().find(|c| {
            !matches!(c, SafeChoice::Abort { .. })
                && c.predicted_soc() >= policy.min_soc + RESERVE_MARGIN
        }) {
            return Some(wait.clone());
        }
        if let Some(h) =
            hold_or_land(scn, policy.min_soc, u, 0, 0.0, avail).filter(|_| policy.relaunch)
        {
            return Some(h.into());
        }
        let p0 = u.route.points[0];
        let below = Station::free(0, Point::new(p0.x, p0.y, u.home.z), 0, 0.0);
        let land = SafeChoice::Abort {
            action: SafeAction::LandInPlace,
            predicted_soc: u.soc - u.soc_use(u.time_to_station(0, &below)),
        };
        return now
            .into_iter()
            .chain([land])
            .max_by(|a, b| a.predicted_soc().total_cmp(&b.predicted_soc()));
    };
    if let (SafeChoice::Abort { .. }, Some(pad)) = (first, pad_now) {
        // Only home or down keeps the reserve: the pad now, unless one as
        // good is still there, with margin, from the next route point.
        let ahead = in_mission && u.route.last() > 0 && !u.ends_mission_at(1);
        let still = ahead
            && options(scn, u, 1, u.leg_time(1), avail, on_failure)
                .iter()
                .any(|c| c.rank() <= pad.rank() && !near(c.predicted_soc()));
        return (!still).then(|| pad.clone());
    }
    if let SafeChoice::Abort { .. } = first
        && policy.relaunch
        && let Some(h) = hold_or_land(scn, policy.min_soc, u, 0, 0.0, avail)
    {
        // Only home or down keeps the reserve: holding by a held pad
        // instead, now, or once it would be out of reach from the next
        // route point (or the abort near).
        let ahead = in_mission && u.route.last() > 0 && !u.ends_mission_at(1);
        let still = ahead
            && !near(first.predicted_soc())
            && hold_or_land(scn, policy.min_soc, u, 1, u.leg_time(1), avail).is_some();
        return (!still).then(|| h.into());
    }
    if near(first.predicted_soc()) || !in_mission {
        return near(first.predicted_soc()).then(|| first.clone());
    }
    // Far from the reserve on its mission: it flies on only while a choice
    // as good is still there, with margin, from its next route point (the
    // mission may lead away from the stations, or into its own RTL, which
    // the bridge no longer diverts). Along one straight leg the charge left
    // at the end of a choice is concave in time, lowest at an end: the two
    // ends are all there is to check.
    if u.route.last() == 0 || u.ends_mission_at(1) {
        return Some(first.clone());
    }
    let later = options(scn, u, 1, u.leg_time(1), avail, on_failure);
    let still = later
        .iter()
        .any(|c| c.rank() <= first.rank() && !near(c.predicted_soc()));
    (!still).then(|| first.clone())
}

/// What the UAV may do from Pk, reached `t_k` s from now, in order of
/// preference, each with the SoC predicted where it ends up.
fn options(
    scn: &Scenario,
    u: &Uav,
    k: usize,
    t_k: f64,
    avail: &impl Fn(u8) -> PadAvailability,
    on_failure: OnFailure,
) -> Vec<SafeChoice> {
    // The most charge left; among those keeping the reserve (a held pad's
    // counted wait with the guard's margin, as `better_than_waiting`
    // judges a wait: else the two traded the UAV between two pads every
    // period), a pad no other UAV's planned swap counts on first (taking
    // that one breaks the other's plan, which may leave it nothing).
    let best = |ok: &dyn Fn(PadAvailability) -> bool| {
        let all = scn.stations.iter().filter_map(|st| {
            let a = avail(st.id);
            let keeps = scn.min_soc + if a.pad_free { 0.0 } else { RESERVE_MARGIN };
            ok(a)
                .then(|| left_via(u, k, t_k, st, a))
                .flatten()
                .map(|l| (st.id, l, !a.expected && l >= keeps))
        });
        let most = |a: &(u8, f64, bool), b: &(u8, f64, bool)| a.1.total_cmp(&b.1);
        all.clone()
            .filter(|(_, _, first)| *first)
            .max_by(most)
            .or_else(|| all.max_by(most))
            .map(|(id, l, _)| (id, l))
    };
    let swap = best(&|a| a.packs > 0).map(|(station, left)| SafeChoice::Swap {
        station,
        predicted_soc: left,
    });
    let wait = best(&|_| true).map(|(station, left)| SafeChoice::WaitForPack {
        station,
        predicted_soc: left,
    });
    let pk = u.route.points[k];
    let (action, flight) = match on_failure {
        OnFailure::Land => {
            let below = Station::free(0, Point::new(pk.x, pk.y, u.home.z), 0, 0.0);
            (SafeAction::LandInPlace, u.time_to_station(k, &below))
        }
        OnFailure::Rtl | OnFailure::Hold => (SafeAction::ReturnToLaunch, rtl_time(u, k)),
    };
    let abort = SafeChoice::Abort {
        action,
        predicted_soc: u.soc - u.soc_use(t_k + flight),
    };
    [swap, wait, Some(abort)].into_iter().flatten().collect()
}

/// PX4's RTL from Pk as FORMAT.md budgets a RETURN_TO_LAUNCH item: up to
/// the return altitude, over home, down (the same flight the mission's own
/// RTL is planned with, so the two compare as equals).
fn rtl_time(u: &Uav, k: usize) -> f64 {
    let pk = u.route.points[k];
    let z_ret = pk.z.max(u.home.z + u.rtl_return_alt_m);
    let up = Point::new(pk.x, pk.y, z_ret);
    let over = Point::new(u.home.x, u.home.y, z_ret);
    let sp = u.route.departure_speeds(k);
    sp.leg_time(&pk, &up, LegShape::Straight)
        + sp.leg_time(&up, &over, LegShape::Straight)
        + sp.leg_time(&over, &u.home, LegShape::Straight)
}

#[cfg(test)]
mod tests {
    use super::*;

    const RTL: GuardPolicy = GuardPolicy {
        on_failure: OnFailure::Rtl,
        min_soc: 0.2,
        just_swapped: false,
        relaunch: false,
    };
    const LAND: GuardPolicy = GuardPolicy {
        on_failure: OnFailure::Land,
        min_soc: 0.2,
        ..RTL
    };

    /// 5 m/s, 600 s a pack: 0.1 SoC per 300 m. A 1500 m mission left
    /// (0.5 SoC) in legs of `step` m; stations 150 m (0.05) and 600 m
    /// (0.2) away; home 300 m behind, 30 m below.
    fn scn_legs(soc: f64, step: f64) -> Scenario {
        let n = (1500.0 / step).round() as usize;
        let points = (0..=n)
            .map(|i| Point::new(i as f64 * step, 0.0, 30.0))
            .collect();
        let mut u = Uav::on_points(1, 5.0, 600.0, soc, points);
        u.route.seqs = (0..=n as u16).map(|i| (i > 0).then_some(i)).collect();
        u.home = Point::new(-300.0, 0.0, 0.0);
        // RTL at the mission's altitude: home is a level flight and a descent.
        u.rtl_return_alt_m = 0.0;
        let st = |id, y| Station::free(id, Point::new(0.0, y, 0.0), 1, 60.0);
        Scenario {
            name: "guard".into(),
            origin: None,
            min_soc: 0.2,
            safety_margin_s: 30.0,
            max_leg_to_station_s: None,
            uavs: vec![u],
            stations: vec![st(201, 150.0), st(202, -600.0)],
        }
    }

    /// Waypoints every 30 m (6 s, 0.01 SoC), as a survey's.
    fn scn(soc: f64) -> Scenario {
        scn_legs(soc, 30.0)
    }

    const ALL: PadAvailability = PadAvailability {
        pad_free: true,
        packs: 1,
        expected: false,
    };
    const NO_PACK: PadAvailability = PadAvailability {
        pad_free: true,
        packs: 0,
        expected: false,
    };
    const BUSY: PadAvailability = PadAvailability {
        pad_free: false,
        packs: 1,
        expected: false,
    };

    /// A station `f` says is busy is held for good (`free_at_s` infinite).
    fn held(mut s: Scenario, f: &impl Fn(u8) -> PadAvailability) -> Scenario {
        for st in &mut s.stations {
            if !f(st.id).pad_free {
                st.free_at_s = f64::INFINITY;
                st.held_by = Some(9);
            }
        }
        s
    }

    fn choice(soc: f64, in_mission: bool, f: impl Fn(u8) -> PadAvailability) -> Option<SafeChoice> {
        safe_choice(&held(scn(soc), &f), 1, in_mission, f, RTL)
    }

    fn station(c: Option<SafeChoice>) -> Option<u8> {
        match c? {
            SafeChoice::Swap { station, .. } => Some(station),
            _ => None,
        }
    }

    #[test]
    fn acts_only_when_the_mission_cannot_finish_and_the_reserve_is_near() {
        assert_eq!(choice(0.75, true, |_| ALL), None, "finishes");
        assert_eq!(choice(0.6, true, |_| ALL), None, "far from the reserve");
        // 0.27 - 0.05 = 0.22 at station 201: within the margin.
        assert_eq!(station(choice(0.27, true, |_| ALL)), Some(201));
        // No pack there, and the other station (0.07 on arrival) is below
        // the reserve: land on 201's free pad and wait for a charge.
        assert!(matches!(
            choice(0.27, true, |id| if id == 201 { NO_PACK } else { ALL }),
            Some(SafeChoice::WaitForPack { station: 201, .. })
        ));
        // 201's pad held for good, 202 below the reserve (0.07), home
        // (0.17) neither: the least bad, at once: down where it is (0.26).
        let c = choice(0.27, true, |id| if id == 201 { BUSY } else { ALL });
        assert!(
            matches!(
                c,
                Some(SafeChoice::Abort {
                    action: SafeAction::LandInPlace,
                    ..
                })
            ),
            "{c:?}"
        );
        // With more charge, 202 is reached above the reserve: it goes there
        // once near (0.45 - 0.2 = 0.25: not yet; 0.42: 0.22, near).
        assert_eq!(
            choice(0.45, true, |id| if id == 201 { BUSY } else { ALL }),
            None
        );
        assert_eq!(
            station(choice(0.42, true, |id| if id == 201 { BUSY } else { ALL })),
            Some(202)
        );
        assert_eq!(safe_choice(&scn(0.27), 9, true, |_| ALL, RTL), None);
    }

    #[test]
    fn a_free_pad_above_min_soc_beats_landing_in_a_field_when_the_reserve_is_out_of_reach() {
        // The live reserve (0.25) is above the deployment's min (0.2): 201
        // is reached at 0.22, under the reserve but above min; landing
        // where it is keeps more (0.26) but ends the mission in a field.
        let mut s = scn(0.27);
        s.min_soc = 0.25;
        let c = safe_choice(&s, 1, true, |_| ALL, RTL);
        assert!(
            matches!(c, Some(SafeChoice::Swap { station: 201, predicted_soc }) if (0.2..0.25).contains(&predicted_soc)),
            "{c:?}"
        );
        // The same pad held for 10 s more (inside the 30 s flight there):
        // a wait counts on the holder leaving on time, so it is taken under
        // the reserve only with the guard's margin over min SoC (0.23);
        // 0.22 is not: the least bad stands (down where it is).
        s.stations[0].free_at_s = 10.0;
        s.stations[0].held_by = Some(2);
        let busy_201 = |id| if id == 201 { BUSY } else { ALL };
        let c = safe_choice(&s, 1, true, busy_201, RTL);
        assert!(
            matches!(
                c,
                Some(SafeChoice::Abort {
                    action: SafeAction::LandInPlace,
                    ..
                })
            ),
            "{c:?}"
        );
        // 0.235 there (reserve 0.30): the wait, over landing in a field;
        // should it overrun, it ends down where the UAV is then.
        let mut s = scn(0.285);
        s.min_soc = 0.30;
        s.stations[0].free_at_s = 10.0;
        s.stations[0].held_by = Some(2);
        let c = safe_choice(&s, 1, true, busy_201, RTL);
        assert!(
            matches!(c, Some(SafeChoice::Swap { station: 201, predicted_soc }) if (0.23..0.24).contains(&predicted_soc)),
            "{c:?}"
        );
        // Below the deployment's min too: the least bad, as before.
        let mut s = scn(0.24);
        s.min_soc = 0.25;
        let c = safe_choice(&s, 1, true, |_| ALL, RTL);
        assert!(matches!(c, Some(SafeChoice::Abort { .. })), "{c:?}");
    }

    #[test]
    fn a_free_pad_above_min_soc_beats_going_home_with_the_mission_unfinished() {
        // Home 50 m away: RTL keeps the live reserve (0.25), 201 is reached
        // at 0.22 (above min): the swap, and the mission goes on.
        let mut s = scn(0.27);
        s.min_soc = 0.25;
        s.uavs[0].home = Point::new(0.0, 50.0, 0.0);
        let c = safe_choice(&s, 1, true, |_| ALL, RTL);
        assert!(
            matches!(c, Some(SafeChoice::Swap { station: 201, .. })),
            "{c:?}"
        );
        // 201's pad held (for 10 s): its wait (0.22) is under min SoC and
        // the guard's margin: home or down, never the wait.
        s.stations[0].free_at_s = 10.0;
        s.stations[0].held_by = Some(2);
        let c = safe_choice(&s, 1, true, |id| if id == 201 { BUSY } else { ALL }, RTL);
        assert!(matches!(c, Some(SafeChoice::Abort { .. })), "{c:?}");
    }

    #[test]
    fn waiting_for_a_near_pad_counts_its_wait() {
        // 201 (150 m, 30 s) is held for another 60 s: waiting 25 m from it
        // (down at 10 m over the pad) and then the approach (25 m level and
        // 10 m down, 3-D: 5.4 s) costs 0.109, still better than 202 (600 m,
        // 0.2).
        let mut s = scn(0.32);
        s.stations[0].free_at_s = 60.0;
        s.stations[0].held_by = Some(2);
        let busy_201 = |id| if id == 201 { BUSY } else { ALL };
        let c = safe_choice(&s, 1, true, busy_201, RTL);
        let approach = 25f64.hypot(10.0) / 5.0;
        let counted = 0.32 - (60.0 + approach) / 600.0;
        assert!(
            matches!(c, Some(SafeChoice::Swap { station: 201, predicted_soc }) if (predicted_soc - counted).abs() < 1e-6),
            "{c:?}"
        );
        // Held for 200 s: 201 would be -0.01, 202 0.12; home (0.22) is the
        // one safe option left.
        s.stations[0].free_at_s = 200.0;
        let c = safe_choice(&s, 1, true, busy_201, RTL);
        assert!(
            matches!(
                c,
                Some(SafeChoice::Abort {
                    action: SafeAction::ReturnToLaunch,
                    ..
                })
            ),
            "{c:?}"
        );
        // With relaunches, from 0.34: holding 25 m from 201 (reached at
        // 0.30) beats home, landing there when the charge is down to what
        // the landing and the hop onto the pad need.
        let relaunch = GuardPolicy {
            relaunch: true,
            ..RTL
        };
        s.uavs[0].soc = 0.29;
        let c = safe_choice(&s, 1, true, busy_201, relaunch);
        assert!(
            matches!(c, Some(SafeChoice::Abort { .. })),
            "0.29: no hover left: {c:?}"
        );
        // (Off its mission: on it, it flies on while the hold is still
        // there from its next waypoint.)
        s.uavs[0].soc = 0.34;
        let c = safe_choice(&s, 1, false, busy_201, relaunch);
        let Some(SafeChoice::HoldOrLand {
            station: 201,
            land_floor,
            ..
        }) = c
        else {
            panic!("{c:?}");
        };
        // Without vertical rates, 3-D legs at 5 m/s: down 10 m from the
        // holding altitude (2 s), the hop up 10 m (2 s), 25 m across and
        // 10 m down (5.4 s).
        let land_and_hop = 2.0 + 2.0 + 25f64.hypot(10.0) / 5.0;
        let floor = 0.2
            + RESERVE_MARGIN
            + land_and_hop / 600.0
            + 3.0 * droneport_model::live::SOC_REPORT_STEP;
        assert!((land_floor - floor).abs() < 1e-9, "{land_floor} vs {floor}");
    }

    #[test]
    fn a_wait_that_ends_under_the_reserve_goes_to_a_free_station_instead() {
        // Waiting near 202 (600 m) whose pad is held for another 150 s:
        // 0.45 - max(120 s, 150 s) = 0.20, under the reserve with margin;
        // 201 (150 m) is free with a pack: 0.40 there.
        let mut s = scn(0.45);
        s.stations[1].free_at_s = 150.0;
        s.stations[1].held_by = Some(2);
        let busy_202 = |id| if id == 202 { BUSY } else { ALL };
        let c = better_than_waiting(&s, 1, 202, busy_202);
        assert!(
            matches!(c, Some((201, predicted_soc)) if (predicted_soc - 0.40).abs() < 0.005),
            "{c:?}"
        );
        // Held for only 30 s: the wait (inside the flight there) costs
        // nothing; it waits on.
        s.stations[1].free_at_s = 30.0;
        assert_eq!(better_than_waiting(&s, 1, 202, busy_202), None);
        // Held for 150 s again, but 201 has no pack (or no free pad):
        // nothing better, it waits (the executor gives up at the reserve).
        s.stations[1].free_at_s = 150.0;
        let no_201 = |id| if id == 202 { BUSY } else { NO_PACK };
        assert_eq!(better_than_waiting(&s, 1, 202, no_201), None);
        // 201 held too, even for a short while: it waits on.
        let both = |_| BUSY;
        s.stations[0].free_at_s = 40.0;
        s.stations[0].held_by = Some(3);
        assert_eq!(better_than_waiting(&s, 1, 202, both), None);
    }

    #[test]
    fn a_pad_another_planned_swap_counts_on_is_taken_only_when_nothing_else_keeps_the_reserve() {
        let expected_201 = |id| PadAvailability {
            expected: id == 201,
            ..ALL
        };
        let first = |soc: f64, f: &dyn Fn(u8) -> PadAvailability| {
            let s = scn(soc);
            options(&s, &s.uavs[0], 0, 0.0, &f, OnFailure::Rtl)
                .into_iter()
                .next()
        };
        // 201 0.40, 202 0.25: 202 keeps the reserve and leaves 201 to the
        // UAV whose plan counts on it.
        assert!(
            matches!(
                first(0.45, &expected_201),
                Some(SafeChoice::Swap { station: 202, .. })
            ),
            "{:?}",
            first(0.45, &expected_201)
        );
        assert!(matches!(
            first(0.45, &|_| ALL),
            Some(SafeChoice::Swap { station: 201, .. })
        ));
        // 202 would be 0.18, under the reserve: 201 it is.
        assert!(matches!(
            first(0.38, &expected_201),
            Some(SafeChoice::Swap { station: 201, .. })
        ));
    }

    #[test]
    fn a_mission_that_ends_above_min_soc_is_flown_on_rather_than_waiting_for_a_held_pad() {
        // One 1500 m leg left (0.5 SoC): from 0.72 it ends at 0.22, above
        // min SoC (0.2) though under the live reserve (0.25); from the far
        // end of the leg nothing is in reach, so the guard decides now.
        let mut s = scn_legs(0.72, 1500.0);
        s.min_soc = 0.25;
        let c = safe_choice(&s, 1, true, |_| ALL, RTL);
        assert!(
            matches!(c, Some(SafeChoice::Swap { station: 201, .. })),
            "{c:?}"
        );
        // 201 held for another 10 s: the wait is a guess, the mission's
        // end is not: it flies on.
        s.stations[0].free_at_s = 10.0;
        s.stations[0].held_by = Some(2);
        let busy_201 = |id| if id == 201 { BUSY } else { ALL };
        assert_eq!(safe_choice(&s, 1, true, busy_201, RTL), None);
        // Ending under min SoC, it takes the wait.
        let mut s = scn_legs(0.68, 1500.0);
        s.min_soc = 0.25;
        s.stations[0].free_at_s = 10.0;
        s.stations[0].held_by = Some(2);
        let c = safe_choice(&s, 1, true, busy_201, RTL);
        assert!(
            matches!(c, Some(SafeChoice::Swap { station: 201, .. })),
            "{c:?}"
        );
    }

    #[test]
    fn it_leaves_before_the_mission_leads_out_of_reach() {
        // Far from the reserve at P0 (0.40: home 0.1 away), but the next
        // waypoint is 1500 m on: from there nothing is in reach. It acts now.
        let busy = |_| BUSY;
        let c = safe_choice(&held(scn_legs(0.40, 1500.0), &busy), 1, true, busy, RTL);
        assert!(matches!(c, Some(SafeChoice::Abort { .. })), "{c:?}");
        assert_eq!(choice(0.40, true, busy), None, "30 m legs: later will do");
        // Its next item is its own RTL (which the bridge does not divert)
        // and the mission does not end above the reserve: it acts now too.
        let mut s = scn(0.40);
        let rtl = shared_types::MissionItem {
            seq: 1,
            current: false,
            frame: 2,
            command: shared_types::MavCmd::NAV_RETURN_TO_LAUNCH,
            params: [0.0; 7],
            autocontinue: true,
        };
        s.uavs[0].mission = Some(vec![rtl]);
        let c = safe_choice(&held(s, &busy), 1, true, busy, RTL);
        assert!(matches!(c, Some(SafeChoice::Abort { .. })), "{c:?}");
    }

    #[test]
    fn an_rtl_is_predicted_as_px4_flies_it() {
        // Return altitude 60 m above home, from 30 m: 30 m up, 300 m over,
        // 60 m down at 5 m/s (no vertical rates): 78 s.
        let mut s = scn(0.5);
        s.uavs[0].rtl_return_alt_m = 60.0;
        assert!((rtl_time(&s.uavs[0], 0) - 78.0).abs() < 1e-9);
        s.uavs[0].rtl_return_alt_m = 0.0;
        assert!((rtl_time(&s.uavs[0], 0) - 66.0).abs() < 1e-9);
    }

    #[test]
    fn a_mission_that_ends_at_home_is_finished_rather_than_aborted() {
        // All that is left is the flight home, as its RTL flies it (over
        // home, then down: 0.11). It ends at 0.2206: under the live reserve
        // (0.25), above min SoC: going home or landing gains nothing, the
        // mission is finished.
        let mut s = scn_legs(0.3306, 1500.0);
        s.min_soc = 0.25;
        let home = s.uavs[0].home;
        let u = &mut s.uavs[0];
        let over = Point::new(home.x, home.y, 30.0);
        u.route.points = vec![u.route.points[0], over, home];
        u.route.seqs = vec![None, Some(1), Some(2)];
        u.route.holds = vec![0.0; 3];
        u.route.speeds = vec![u.route.speeds[0]; 3];
        let busy = |_| BUSY;
        assert_eq!(safe_choice(&held(s, &busy), 1, true, busy, RTL), None);
        // The mission ends elsewhere: home it is.
        let c = safe_choice(&held(scn_legs(0.40, 1500.0), &busy), 1, true, busy, RTL);
        assert!(matches!(c, Some(SafeChoice::Abort { .. })), "{c:?}");
    }

    #[test]
    fn a_swap_that_would_not_end_the_mission_better_is_not_taken() {
        // One 1500 m leg left (0.5 SoC): the mission ends at 0.28, under
        // the live reserve (0.30) but above min SoC with margin. Station
        // 202 is 0.21 away each way: a fresh pack there ends the mission
        // at 0.29, no better: it flies on.
        let mut s = scn_legs(0.78, 1500.0);
        s.min_soc = 0.30;
        s.stations.retain(|st| st.id == 202);
        assert_eq!(safe_choice(&s, 1, true, |_| ALL, RTL), None);
        // Flying on would end below min SoC: the swap.
        let strict = GuardPolicy {
            min_soc: 0.29,
            ..RTL
        };
        assert_eq!(
            station(safe_choice(&s, 1, true, |_| ALL, strict)),
            Some(202)
        );
        // A station close by ends the mission far better: the swap.
        let mut near = scn_legs(0.78, 1500.0);
        near.min_soc = 0.30;
        assert_eq!(
            station(safe_choice(&near, 1, true, |_| ALL, RTL)),
            Some(201)
        );
        // Unless it is back from a swap with no waypoint flown since.
        let back = GuardPolicy {
            just_swapped: true,
            ..RTL
        };
        assert_eq!(safe_choice(&near, 1, true, |_| ALL, back), None);
    }

    #[test]
    fn another_station_as_good_ahead_lets_it_fly_on() {
        // 201 is nearest now, 203 (beside the route) from the next waypoint
        // on: a swap is still there later, so nothing is decided yet.
        let mut s = scn_legs(0.6, 60.0);
        s.stations
            .push(Station::free(203, Point::new(90.0, 150.0, 0.0), 1, 60.0));
        assert_eq!(safe_choice(&s, 1, true, |_| ALL, RTL), None);
    }

    #[test]
    fn a_uav_holding_is_judged_on_its_drain_alone() {
        // 0.75 would finish the mission; holding in the air it does not.
        assert_eq!(choice(0.75, false, |_| ALL), None, "margin left");
        assert_eq!(station(choice(0.27, false, |_| ALL)), Some(201));
    }

    #[test]
    fn without_packs_it_waits_on_a_free_pad_and_without_pads_it_goes_home() {
        assert!(matches!(
            choice(0.27, true, |_| NO_PACK),
            Some(SafeChoice::WaitForPack { station: 201, .. })
        ));
        // No pad free: home is 300 m (0.1 SoC) away: acts at 0.33.
        assert_eq!(choice(0.40, true, |_| BUSY), None);
        let c = choice(0.32, true, |_| BUSY);
        assert!(
            matches!(
                c,
                Some(SafeChoice::Abort {
                    action: SafeAction::ReturnToLaunch,
                    ..
                })
            ),
            "{c:?}"
        );
        let land = safe_choice(&held(scn(0.23), &|_| BUSY), 1, true, |_| BUSY, LAND);
        assert!(
            matches!(
                land,
                Some(SafeChoice::Abort {
                    action: SafeAction::LandInPlace,
                    ..
                })
            ),
            "{land:?}"
        );
        assert!(
            choice(0.32, true, |_| BUSY)
                .unwrap()
                .reason(0.32, 0.2, false)
                .contains("no free pad")
        );
        let held = SafeChoice::Swap {
            station: 201,
            predicted_soc: 0.3,
        };
        assert!(
            held.reason(0.5, 0.2, false)
                .contains("its holder leaves in time")
        );
        assert!(
            held.reason(0.5, 0.2, true)
                .contains("a free pad and a pack")
        );
    }
}

//! The safe action the bridge takes on its own for a UAV no plan covers.
//!
//! Whatever the planner does (no plan, infeasible, refused, stale, a
//! planner that died), every airborne UAV without a swap taken on is
//! judged here with the planning model on the live scenario: while it can
//! still finish its mission above min SoC, or has margin left, nothing
//! happens; near the reserve it is sent, in this order of preference:
//! 1. to the station it reaches with the most charge left among those with
//!    a free pad and a pack for it ([`SafeChoice::Swap`]);
//! 2. else to the free pad it reaches best, to land and wait there for a
//!    pack to charge ([`SafeChoice::WaitForPack`]);
//! 3. else home or down ([`SafeChoice::Abort`]: the deployment's
//!    `bridge.on_failure`, RTL when that is "hold"), before the vehicle's own
//!    battery failsafe.

use droneport_model::deployment::OnFailure;
use droneport_model::{Point, Scenario, Station};
use shared_types::ipc::SafeAction;

use super::reservations::PadAvailability;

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
    /// No free pad reachable: RTL or land now.
    Abort {
        action: SafeAction,
        predicted_soc: f64,
    },
}

impl SafeChoice {
    /// The reason logged and published with the decision.
    pub fn reason(&self, soc: f64, min_soc: f64) -> String {
        match self {
            SafeChoice::Swap {
                station,
                predicted_soc,
            } => format!(
                "no plan covers the UAV and the reserve is near (SoC {soc:.2}, min {min_soc:.2}): \
                 station {station} has a free pad and a pack, {predicted_soc:.2} SoC on arrival"
            ),
            SafeChoice::WaitForPack {
                station,
                predicted_soc,
            } => format!(
                "no station with a pack is in reach (SoC {soc:.2}): landing on the free pad of \
                 station {station} ({predicted_soc:.2} SoC on arrival) to wait for one to charge"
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
    on_failure: OnFailure,
) -> Option<SafeChoice> {
    let u = &scn.uavs[scn.uav_index(uav)?];
    if in_mission && u.soc - u.soc_use(u.original_time()) >= scn.min_soc {
        return None; // it finishes its mission without a swap
    }
    let near = |left: f64| left <= scn.min_soc + RESERVE_MARGIN;
    let left_at = |st: &Station| u.soc - u.soc_use(u.time_to_station(0, st));
    let best = |ok: &dyn Fn(PadAvailability) -> bool| {
        scn.stations
            .iter()
            .filter(|st| ok(avail(st.id)))
            .map(|st| (st.id, left_at(st)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    };
    if let Some((station, left)) = best(&|a| a.can_swap()) {
        return near(left).then_some(SafeChoice::Swap {
            station,
            predicted_soc: left,
        });
    }
    if let Some((station, left)) = best(&|a| a.pad_free) {
        return near(left).then_some(SafeChoice::WaitForPack {
            station,
            predicted_soc: left,
        });
    }
    let p0 = u.route.points[0];
    let (action, target) = match on_failure {
        OnFailure::Land => (SafeAction::LandInPlace, Point::new(p0.x, p0.y, u.home.z)),
        OnFailure::Rtl | OnFailure::Hold => (SafeAction::ReturnToLaunch, u.home),
    };
    let there = Station::free(0, target, 0, 0.0);
    let left = left_at(&there);
    near(left).then_some(SafeChoice::Abort {
        action,
        predicted_soc: left,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use droneport_model::Uav;

    /// 5 m/s, 600 s a pack: 0.1 SoC per 300 m. A 1500 m mission left
    /// (0.5 SoC); stations 150 m (0.05) and 600 m (0.2) away; home at the
    /// start, 30 m below.
    fn scn(soc: f64) -> Scenario {
        let mut u = Uav::on_points(
            1,
            5.0,
            600.0,
            soc,
            vec![Point::new(0.0, 0.0, 30.0), Point::new(1500.0, 0.0, 30.0)],
        );
        u.route.seqs = vec![None, Some(1)];
        u.home = Point::new(-300.0, 0.0, 0.0);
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

    const ALL: PadAvailability = PadAvailability {
        pad_free: true,
        packs: 1,
    };
    const NO_PACK: PadAvailability = PadAvailability {
        pad_free: true,
        packs: 0,
    };
    const BUSY: PadAvailability = PadAvailability {
        pad_free: false,
        packs: 1,
    };

    fn choice(soc: f64, in_mission: bool, f: impl Fn(u8) -> PadAvailability) -> Option<SafeChoice> {
        safe_choice(&scn(soc), 1, in_mission, f, OnFailure::Rtl)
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
        // No pack there: the other one, the best it can do.
        assert_eq!(
            station(choice(0.27, true, |id| if id == 201 {
                NO_PACK
            } else {
                ALL
            })),
            Some(202)
        );
        // A pad held by another UAV is no option either.
        assert_eq!(
            station(choice(0.27, true, |id| if id == 201 { BUSY } else { ALL })),
            Some(202)
        );
        assert_eq!(
            safe_choice(&scn(0.27), 9, true, |_| ALL, OnFailure::Rtl),
            None
        );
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
        let land = safe_choice(&scn(0.23), 1, true, |_| BUSY, OnFailure::Land);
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
                .reason(0.32, 0.2)
                .contains("no free pad")
        );
    }
}

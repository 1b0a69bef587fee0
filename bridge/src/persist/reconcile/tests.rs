//! Every phase against every plausible observation, as a table.

use super::*;
use crate::persist::record::MissionCopy;
use droneport_mav::px4::AutoMode;
use shared_types::MissionItem;

const PAD: [f64; 3] = [49.7205, 13.3605, 0.0];
const STATION: u8 = 201;
const OTHER: u8 = 202;
/// Pk and resume seq.
const PK: u16 = 3;

fn items(n: u16) -> Vec<MissionItem> {
    (0..n)
        .map(|seq| MissionItem {
            seq,
            current: false,
            frame: 3,
            command: 16,
            params: [0.0, 0.0, 0.0, f64::NAN, 49.72, 13.36, 30.0],
            autocontinue: true,
        })
        .collect()
}

fn record(phase: Option<SwapPhase>) -> UavRecord {
    let mut r = UavRecord::idle(1);
    r.swap = phase.map(|phase| UavSwapRecord {
        phase,
        plan_id: 4,
        planner_epoch: 9,
        station: STATION,
        pad: PAD,
        swap_time_s: 60.0,
        mission_seq: Some(PK),
        resume_seq: PK,
        cruise_amsl_m: 430.0,
        home: Some([49.72, 13.36, 400.0]),
        // Recorded from the landing on.
        soc_landed: (phase as u8 >= SwapPhase::Swapping as u8).then_some(0.25),
        soc_left: (phase != SwapPhase::WaitPk).then_some(0.3),
        mission: MissionCopy {
            opaque_id: 0x77,
            items: items(6),
        },
        emergency: false,
        wait_for_pack: false,
        land_floor: None,
        survey_flown: false,
    });
    r
}

/// Flying in `mode` to `seq`, `d` degrees of latitude north of the pad.
fn air(mode: AutoMode, seq: u16, d: f64) -> Observed {
    Observed {
        armed: true,
        landed_state: crate::swap::LANDED_IN_AIR,
        custom_mode: mode.custom_mode(),
        lat_deg: PAD[0] + d,
        lon_deg: PAD[1],
        local_enu_m: [0.0; 3],
        on_pad: None,
        soc: 0.3,
        mission_count: 6,
        mission_opaque_id: 0x77,
        mission_seq: seq,
    }
}

/// On the ground on `pad`, disarmed unless `armed`, at `soc`.
fn ground(pad: Option<u8>, armed: bool, soc: f32) -> Observed {
    Observed {
        armed,
        landed_state: LANDED_ON_GROUND,
        custom_mode: AutoMode::Loiter.custom_mode(),
        on_pad: pad,
        soc,
        mission_seq: 0,
        ..air(AutoMode::Loiter, 0, 0.0)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Want {
    NotYet,
    Nothing,
    Resume(SwapPhase),
    Safe,
    Unplanned,
}

fn kind(r: &Reconciled) -> Want {
    match r {
        Reconciled::NotYet { .. } => Want::NotYet,
        Reconciled::Nothing { .. } => Want::Nothing,
        Reconciled::Resume { at, .. } => Want::Resume(at.phase),
        Reconciled::SafeAction { .. } => Want::Safe,
        Reconciled::Unplanned { .. } => Want::Unplanned,
    }
}

const FAR: f64 = 0.001; // ~110 m
const NEAR: f64 = 0.00001; // ~1 m

#[test]
fn every_phase_against_every_observation() {
    use AutoMode::{Land, Loiter, Mission, Rtl};
    use SwapPhase::*;
    use Want::{Nothing as N, Resume as R, Safe as S, Unplanned as U};
    let manual = Observed {
        custom_mode: 0x0003_0000, // POSCTL
        ..air(Loiter, 2, FAR)
    };
    let unknown_pos = Observed {
        lat_deg: f64::NAN,
        ..air(Loiter, 2, FAR)
    };
    let unknown_soc = Observed {
        soc: f32::NAN,
        ..ground(Some(STATION), false, 0.3)
    };
    let lost_mission = Observed {
        mission_count: 0,
        mission_opaque_id: 0,
        ..ground(Some(STATION), false, 0.97)
    };
    let other_mission = Observed {
        mission_count: 9,
        ..ground(Some(STATION), false, 0.97)
    };
    let reuploaded_in_air = Observed {
        mission_opaque_id: 0x99,
        ..air(Loiter, 2, FAR)
    };
    let new_id_on_pad = Observed {
        mission_opaque_id: 0x99,
        ..ground(Some(STATION), false, 0.97)
    };
    let cases: Vec<(Option<SwapPhase>, &str, Observed, Want)> = vec![
        // Not enough seen yet, whatever the record.
        (Some(ToStation), "no position", unknown_pos, Want::NotYet),
        (Some(Swapping), "no SoC", unknown_soc, Want::NotYet),
        (None, "no position", unknown_pos, Want::NotYet),
        // No swap recorded.
        (None, "flies its mission", air(Mission, 2, FAR), N),
        (None, "holds in the air", air(Loiter, 2, FAR), S),
        (None, "returns", air(Rtl, 2, FAR), N),
        (None, "lands", air(Land, 2, FAR), N),
        (None, "by hand", manual, N),
        (None, "on the ground at home", ground(None, false, 1.0), N),
        (
            None,
            "parked on a pad",
            ground(Some(STATION), false, 0.3),
            N,
        ),
        (
            Some(Done),
            "done, flies its mission",
            air(Mission, 4, FAR),
            N,
        ),
        (Some(Done), "done, holds", air(Loiter, 4, FAR), S),
        // WaitPk: not left the mission yet.
        (Some(WaitPk), "before Pk", air(Mission, 2, FAR), R(WaitPk)),
        (Some(WaitPk), "at Pk", air(Mission, PK, FAR), R(WaitPk)),
        (Some(WaitPk), "past Pk", air(Mission, PK + 1, FAR), U),
        (Some(WaitPk), "holds", air(Loiter, 2, FAR), S),
        (Some(WaitPk), "on the ground", ground(None, false, 1.0), N),
        (Some(WaitPk), "returns", air(Rtl, 2, FAR), N),
        (
            Some(WaitPk),
            "mission changed",
            Observed {
                mission_count: 9,
                ..air(Mission, 2, FAR)
            },
            U,
        ),
        // ToStation.
        (
            Some(ToStation),
            "holds on the way",
            air(Loiter, 2, FAR),
            R(ToStation),
        ),
        (
            Some(ToStation),
            "holds over the pad",
            air(Loiter, 2, NEAR),
            R(ToStation),
        ),
        (
            Some(ToStation),
            "lands over the pad",
            air(Land, 2, NEAR),
            R(Landing),
        ),
        (Some(ToStation), "lands away", air(Land, 2, FAR), U),
        (Some(ToStation), "returns (failsafe)", air(Rtl, 2, FAR), U),
        (
            Some(ToStation),
            "flies its mission again",
            air(Mission, 2, FAR),
            U,
        ),
        (Some(ToStation), "by hand", manual, U),
        (
            Some(ToStation),
            "landed on the pad, armed",
            ground(Some(STATION), true, 0.25),
            R(Landing),
        ),
        (
            Some(ToStation),
            "landed on the pad, disarmed",
            ground(Some(STATION), false, 0.25),
            R(Swapping),
        ),
        (
            Some(ToStation),
            "on the pad with a fresh pack",
            ground(Some(STATION), false, 0.98),
            R(CheckMission),
        ),
        (
            Some(ToStation),
            "on another pad",
            ground(Some(OTHER), false, 0.25),
            U,
        ),
        (
            Some(ToStation),
            "landed at home",
            ground(None, false, 0.25),
            U,
        ),
        (
            Some(ToStation),
            "reuploaded in the air",
            reuploaded_in_air,
            U,
        ),
        // Landing.
        (
            Some(Landing),
            "lands over the pad",
            air(Land, 0, NEAR),
            R(Landing),
        ),
        (
            Some(Landing),
            "holds over the pad",
            air(Loiter, 0, NEAR),
            R(Landing),
        ),
        (
            Some(Landing),
            "holds away from the pad",
            air(Loiter, 0, FAR),
            R(ToStation),
        ),
        (
            Some(Landing),
            "lands away from the pad",
            air(Land, 0, FAR),
            U,
        ),
        (Some(Landing), "returns", air(Rtl, 0, FAR), U),
        (
            Some(Landing),
            "on the pad, armed",
            ground(Some(STATION), true, 0.25),
            R(Landing),
        ),
        (
            Some(Landing),
            "on the pad, disarmed",
            ground(Some(STATION), false, 0.25),
            R(Swapping),
        ),
        (
            Some(Landing),
            "swapped meanwhile",
            ground(Some(STATION), false, 0.97),
            R(CheckMission),
        ),
        (
            Some(Landing),
            "on another pad",
            ground(Some(OTHER), false, 0.25),
            U,
        ),
        (
            Some(Landing),
            "power cycled on the pad",
            lost_mission,
            R(CheckMission),
        ),
        // Swapping.
        (
            Some(Swapping),
            "waiting for the pack",
            ground(Some(STATION), false, 0.26),
            R(Swapping),
        ),
        (
            Some(Swapping),
            "SoC jumped",
            ground(Some(STATION), false, 0.55),
            R(CheckMission),
        ),
        (
            Some(Swapping),
            "armed on the pad",
            ground(Some(STATION), true, 0.25),
            R(Landing),
        ),
        (
            Some(Swapping),
            "on another pad",
            ground(Some(OTHER), false, 0.97),
            U,
        ),
        (
            Some(Swapping),
            "away from the pad",
            ground(None, false, 0.97),
            U,
        ),
        (
            Some(Swapping),
            "power cycled, mission lost",
            lost_mission,
            R(CheckMission),
        ),
        (Some(Swapping), "another mission on board", other_mission, U),
        (
            Some(Swapping),
            "new opaque id on the pad",
            new_id_on_pad,
            R(CheckMission),
        ),
        (
            Some(Swapping),
            "took off without the bridge",
            air(Mission, 1, FAR),
            U,
        ),
        (Some(Swapping), "holds in the air", air(Loiter, 1, NEAR), S),
        // After the swap, on the pad.
        (
            Some(CheckMission),
            "disarmed, fresh",
            ground(Some(STATION), false, 0.97),
            R(CheckMission),
        ),
        (
            Some(CheckMission),
            "disarmed, pack gone again",
            ground(Some(STATION), false, 0.26),
            R(Swapping),
        ),
        (
            Some(Uploading),
            "disarmed, fresh",
            ground(Some(STATION), false, 0.97),
            R(CheckMission),
        ),
        (
            Some(Uploading),
            "mission lost",
            lost_mission,
            R(CheckMission),
        ),
        (
            Some(Starting),
            "MISSION_START not taken yet",
            ground(Some(STATION), false, 0.97),
            R(CheckMission),
        ),
        (
            Some(Starting),
            "armed, not in Mission",
            ground(Some(STATION), true, 0.97),
            R(CheckMission),
        ),
        (
            Some(Starting),
            "taking off in Mission",
            Observed {
                custom_mode: Mission.custom_mode(),
                ..ground(Some(STATION), true, 0.97)
            },
            R(BackToPk),
        ),
        (
            Some(Starting),
            "on another pad",
            ground(Some(OTHER), false, 0.97),
            U,
        ),
        // After the swap, in the air.
        (
            Some(Starting),
            "took off, back to Pk",
            air(Mission, PK, NEAR),
            R(BackToPk),
        ),
        (
            Some(Starting),
            "took off, past Pk",
            air(Mission, PK + 1, FAR),
            R(Restoring),
        ),
        (Some(Starting), "holds", air(Loiter, PK, NEAR), S),
        (
            Some(BackToPk),
            "flies back to Pk",
            air(Mission, PK, FAR),
            R(BackToPk),
        ),
        (
            Some(BackToPk),
            "before Pk (PX4 reset seq)",
            air(Mission, 0, FAR),
            R(BackToPk),
        ),
        (
            Some(BackToPk),
            "past Pk",
            air(Mission, PK + 2, FAR),
            R(Restoring),
        ),
        (Some(BackToPk), "holds", air(Loiter, PK, FAR), S),
        (Some(BackToPk), "returns", air(Rtl, PK, FAR), U),
        (Some(BackToPk), "lands away", air(Land, PK, FAR), U),
        (
            Some(BackToPk),
            "landed again on the pad",
            ground(Some(STATION), false, 0.95),
            R(CheckMission),
        ),
        (
            Some(BackToPk),
            "landed at home",
            ground(None, false, 0.9),
            U,
        ),
        (
            Some(BackToPk),
            "mission changed in the air",
            Observed {
                mission_count: 9,
                ..air(Mission, PK, FAR)
            },
            U,
        ),
        (
            Some(Restoring),
            "flies on",
            air(Mission, PK + 1, FAR),
            R(Restoring),
        ),
        (Some(Restoring), "holds", air(Loiter, PK + 1, FAR), S),
        (
            Some(Restoring),
            "on the ground at home",
            ground(None, false, 0.6),
            U,
        ),
        // Failed.
        (Some(Failed), "its RTL goes on", air(Rtl, 2, FAR), N),
        (Some(Failed), "its landing goes on", air(Land, 2, FAR), N),
        (
            Some(Failed),
            "holds for the operator",
            air(Loiter, 2, FAR),
            S,
        ),
        (
            Some(Failed),
            "flies its mission (refused at Pk)",
            air(Mission, 4, FAR),
            N,
        ),
        (
            Some(Failed),
            "on the pad, fresh pack",
            ground(Some(STATION), false, 0.97),
            R(CheckMission),
        ),
        (
            Some(Failed),
            "on the pad, no pack",
            ground(Some(STATION), false, 0.25),
            U,
        ),
        (Some(Failed), "at home", ground(None, false, 0.25), U),
    ];
    let mut failures = Vec::new();
    for (phase, what, obs, want) in &cases {
        let got = reconcile(&record(*phase), obs);
        if kind(&got) != *want {
            failures.push(format!("{phase:?} / {what}: want {want:?}, got {got:?}"));
        }
        assert!(!got.reason().is_empty(), "{phase:?} / {what}: no reason");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Whatever it sees, reconciling resumes only in phases the executor can
/// take up again, and never directly in Starting (the mission on board is
/// checked first; every start is MISSION_START(resume seq), never seq 0).
#[test]
fn a_mid_swap_uav_resumes_only_where_the_executor_can() {
    for phase in (0..=10).map_while(SwapPhase::from_code) {
        for obs in [
            ground(Some(STATION), false, 0.97),
            ground(Some(STATION), true, 0.97),
            ground(None, false, 0.97),
            air(AutoMode::Mission, 0, FAR),
        ] {
            let rec = record(Some(phase));
            if let Reconciled::Resume { at, .. } = reconcile(&rec, &obs) {
                assert!(
                    !matches!(
                        at.phase,
                        SwapPhase::Starting
                            | SwapPhase::Uploading
                            | SwapPhase::Done
                            | SwapPhase::Failed
                    ),
                    "{phase:?} {obs:?}: {at:?}"
                );
            }
        }
    }
}

#[test]
fn swapping_keeps_the_recorded_soc_and_landing_takes_the_seen_one() {
    let at = |phase, obs: &Observed| match reconcile(&record(Some(phase)), obs) {
        Reconciled::Resume { at, .. } => at,
        other => panic!("{other:?}"),
    };
    let a = at(SwapPhase::Swapping, &ground(Some(STATION), false, 0.26));
    assert_eq!(
        a.soc_landed,
        Some(0.25),
        "judged against the SoC on landing"
    );
    let a = at(SwapPhase::Landing, &ground(Some(STATION), false, 0.22));
    assert_eq!(
        a.soc_landed,
        Some(0.22),
        "no landing recorded: the SoC seen now"
    );
    // No SoC to compare with: only a full pack counts as fresh.
    let mut rec = record(Some(SwapPhase::Landing));
    rec.swap.as_mut().unwrap().soc_left = None;
    let got = reconcile(&rec, &ground(Some(STATION), false, 0.5));
    assert_eq!(kind(&got), Want::Resume(SwapPhase::Swapping), "{got:?}");
    let got = reconcile(&rec, &ground(Some(STATION), false, FRESH_PACK_SOC));
    assert_eq!(kind(&got), Want::Resume(SwapPhase::CheckMission), "{got:?}");
}

#[test]
fn pad_under_needs_the_ground_and_3_m() {
    let mut s = VehicleState {
        landed_state: LANDED_ON_GROUND,
        local_enu_m: [10.0, 20.0, 0.0],
        ..VehicleState::unknown(1)
    };
    let pads = [(STATION, [12.9, 20.0, 0.0]), (OTHER, [10.5, 20.0, 0.0])];
    assert_eq!(pad_under(&s, pads), Some(OTHER), "the nearest within 3 m");
    assert_eq!(pad_under(&s, [(STATION, [13.1, 20.0, 0.0])]), None);
    s.landed_state = crate::swap::LANDED_IN_AIR;
    assert_eq!(pad_under(&s, pads), None, "flying over a pad is not on it");
    let o = Observed::of(&s, Some(STATION));
    assert_eq!((o.on_pad, o.on_ground()), (Some(STATION), false));
}

//! The contract without iceoryx2: codec, layouts, names.

use proptest::prelude::*;
use shared_types::ipc::*;
use shared_types::{MissionItem, PlanStatus};

fn item(seq: u16) -> MissionItem {
    MissionItem {
        seq,
        current: seq == 0,
        frame: 3,
        command: 16,
        params: [
            0.0,
            2.0,
            f64::NAN,
            f64::NAN,
            50.1 + f64::from(seq) * 1e-5,
            14.4,
            30.0,
        ],
        autocontinue: true,
    }
}

fn mission() -> MissionMsg {
    MissionMsg {
        sysid: 3,
        mission_version: 7,
        opaque_id: 0xdead_beef,
        items: (0..20).map(item).collect(),
    }
}

fn plan() -> PlanMsg {
    PlanMsg {
        plan_id: 42,
        planner_epoch: 0x1234_5678_9abc_def0,
        based_on_state_version: 1234,
        status: PlanStatus::Optimal,
        energy_soc: 0.25,
        bound: 0.25,
        swaps: vec![
            PlanSwap {
                uav: 1,
                station: 201,
                after_waypoint: 5,
                mission_seq: Some(7),
                depart_s: 100.0,
                arrive_station_s: 130.0,
                resume_s: 220.5,
            },
            PlanSwap {
                uav: 2,
                station: 202,
                after_waypoint: 0,
                mission_seq: None,
                depart_s: 0.0,
                arrive_station_s: 12.0,
                resume_s: 80.0,
            },
        ],
        created_us: 99,
    }
}

/// NaN != NaN, so compare missions bitwise.
fn same_mission(a: &MissionMsg, b: &MissionMsg) -> bool {
    a.sysid == b.sysid
        && a.mission_version == b.mission_version
        && a.opaque_id == b.opaque_id
        && a.items.len() == b.items.len()
        && a.items.iter().zip(&b.items).all(|(x, y)| {
            x.seq == y.seq
                && x.current == y.current
                && x.frame == y.frame
                && x.command == y.command
                && x.autocontinue == y.autocontinue
                && x.params
                    .iter()
                    .zip(&y.params)
                    .all(|(p, q)| p.to_bits() == q.to_bits())
        })
}

#[test]
fn mission_round_trip() {
    let m = mission();
    let mut buf = vec![0u8; 4096];
    let bytes = encode(&m, &mut buf).unwrap();
    assert_eq!(bytes.len(), encoded_len(&m).unwrap());
    assert_eq!(&bytes[..4], b"DPRT");
    let back: MissionMsg = decode(bytes).unwrap();
    assert!(same_mission(&m, &back));
}

#[test]
fn plan_round_trip() {
    let p = plan();
    let bytes = encode_to_vec(&p).unwrap();
    assert_eq!(decode::<PlanMsg>(&bytes).unwrap(), p);
    let h = peek_header(&bytes).unwrap();
    assert_eq!(h.kind, MsgKind::Plan as u8);
    assert_eq!(h.schema_version, PlanMsg::SCHEMA_VERSION);
}

/// Schema 2 added `planner_epoch` after `plan_id`: a schema-1 publisher's
/// plan is refused by its header, and the epoch sits right after the id.
#[test]
fn plan_schema_2_carries_the_epoch() {
    assert_eq!(PlanMsg::SCHEMA_VERSION, 2);
    let p = plan();
    let bytes = encode_to_vec(&p).unwrap();
    assert_eq!(&bytes[..8], &[b'D', b'P', b'R', b'T', 2, 0, 2, 0]);
    // postcard: plan_id 42 is one varint byte, then the epoch's varint.
    let (epoch, _) = postcard::take_from_bytes::<u64>(&bytes[HEADER_LEN + 1..]).unwrap();
    assert_eq!(epoch, p.planner_epoch);
    let mut old = bytes.clone();
    old[4..6].copy_from_slice(&1u16.to_le_bytes());
    assert_eq!(
        decode::<PlanMsg>(&old).unwrap_err(),
        DecodeError::SchemaMismatch {
            kind: MsgKind::Plan,
            expected: 2,
            found: 1
        }
    );
}

#[test]
fn empty_plan_round_trip() {
    let p = PlanMsg {
        swaps: vec![],
        status: PlanStatus::Infeasible,
        ..plan()
    };
    assert_eq!(decode::<PlanMsg>(&encode_to_vec(&p).unwrap()).unwrap(), p);
}

#[test]
fn encode_buffer_too_small() {
    let p = plan();
    let needed = encoded_len(&p).unwrap();
    for cap in [0, 3, HEADER_LEN, needed - 1] {
        let mut buf = vec![0u8; cap];
        assert_eq!(
            encode(&p, &mut buf),
            Err(EncodeError::BufferTooSmall {
                kind: MsgKind::Plan,
                needed,
                capacity: cap
            })
        );
    }
    let mut buf = vec![0u8; needed];
    assert_eq!(encode(&p, &mut buf).unwrap().len(), needed);
}

#[test]
fn decode_truncated() {
    let bytes = encode_to_vec(&plan()).unwrap();
    for n in [0, 1, HEADER_LEN - 1] {
        assert!(matches!(
            decode::<PlanMsg>(&bytes[..n]),
            Err(DecodeError::Truncated { len, .. }) if len == n
        ));
    }
    for n in [HEADER_LEN, HEADER_LEN + 1, bytes.len() - 1] {
        let e = decode::<PlanMsg>(&bytes[..n]).unwrap_err();
        assert!(matches!(e, DecodeError::Truncated { .. }), "{n}: {e:?}");
    }
}

#[test]
fn decode_bad_magic() {
    let mut bytes = encode_to_vec(&plan()).unwrap();
    bytes[0] = b'X';
    let e = decode::<PlanMsg>(&bytes).unwrap_err();
    assert_eq!(e, DecodeError::BadMagic { found: *b"XPRT" });
    assert!(e.to_string().contains("not a Droneport message"), "{e}");
}

#[test]
fn decode_schema_mismatch() {
    let mut bytes = encode_to_vec(&plan()).unwrap();
    bytes[4..6].copy_from_slice(&(PlanMsg::SCHEMA_VERSION + 1).to_le_bytes());
    let e = decode::<PlanMsg>(&bytes).unwrap_err();
    assert_eq!(
        e,
        DecodeError::SchemaMismatch {
            kind: MsgKind::Plan,
            expected: PlanMsg::SCHEMA_VERSION,
            found: PlanMsg::SCHEMA_VERSION + 1
        }
    );
    let text = e.to_string();
    assert!(
        text.contains("schema mismatch") && text.contains("expected version 2"),
        "{text}"
    );
}

#[test]
fn decode_wrong_kind() {
    let bytes = encode_to_vec(&mission()).unwrap();
    let e = decode::<PlanMsg>(&bytes).unwrap_err();
    assert_eq!(
        e,
        DecodeError::WrongKind {
            expected: MsgKind::Plan,
            found: MsgKind::Mission as u8
        }
    );
    let mut bytes = encode_to_vec(&plan()).unwrap();
    bytes[6] = 200;
    assert!(matches!(
        decode::<PlanMsg>(&bytes),
        Err(DecodeError::WrongKind { found: 200, .. })
    ));
}

#[test]
fn decode_garbage_body() {
    // plan_id 42 and version 1234 are varints of 1 and 2 bytes; the
    // status enum index follows. 9 is no PlanStatus.
    let mut bytes = encode_to_vec(&plan()).unwrap();
    bytes[HEADER_LEN + 3] = 9;
    let e = decode::<PlanMsg>(&bytes).unwrap_err();
    assert!(
        matches!(
            e,
            DecodeError::Malformed {
                kind: MsgKind::Plan,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string().starts_with("malformed plan message body"),
        "{e}"
    );
    // Eleven 0xff bytes: a varint longer than any u64.
    let mut bytes = encode_to_vec(&plan()).unwrap();
    bytes.truncate(HEADER_LEN);
    bytes.extend_from_slice(&[0xff; 11]);
    let e = decode::<PlanMsg>(&bytes).unwrap_err();
    assert!(matches!(e, DecodeError::Malformed { .. }), "{e:?}");
}

#[test]
fn decode_trailing_bytes() {
    let mut bytes = encode_to_vec(&plan()).unwrap();
    bytes.extend_from_slice(&[0, 0, 0]);
    assert_eq!(
        decode::<PlanMsg>(&bytes),
        Err(DecodeError::TrailingBytes {
            kind: MsgKind::Plan,
            extra: 3
        })
    );
}

#[test]
fn header_layout_is_fixed() {
    let bytes = encode_to_vec(&mission()).unwrap();
    assert_eq!(&bytes[..8], &[b'D', b'P', b'R', b'T', 1, 0, 1, 0]);
}

proptest! {
    #[test]
    fn plan_round_trips(
        id in any::<u64>(), epoch in any::<u64>(), v in any::<u64>(), e in -1e6f64..1e6,
        swaps in proptest::collection::vec(
            (any::<u8>(), any::<u8>(), any::<u32>(), proptest::option::of(any::<u16>()),
             -1e6f64..1e6, -1e6f64..1e6, -1e6f64..1e6), 0..50)
    ) {
        let p = PlanMsg {
            plan_id: id,
            planner_epoch: epoch,
            based_on_state_version: v,
            status: PlanStatus::Feasible,
            energy_soc: e,
            bound: e / 2.0,
            swaps: swaps.into_iter().map(|(uav, station, after_waypoint, mission_seq, depart_s, arrive_station_s, resume_s)| PlanSwap {
                uav, station, after_waypoint, mission_seq, depart_s, arrive_station_s, resume_s,
            }).collect(),
            created_us: id ^ v,
        };
        let bytes = encode_to_vec(&p).unwrap();
        prop_assert_eq!(decode::<PlanMsg>(&bytes).unwrap(), p);
    }

    /// Whatever arrives, decode answers with a value or an error, never a panic.
    #[test]
    fn arbitrary_bytes_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..300), kind in 0u8..4) {
        let mut bytes = vec![b'D', b'P', b'R', b'T', 1, 0, kind, 0];
        bytes.extend(tail);
        let _ = decode::<PlanMsg>(&bytes);
        let _ = decode::<MissionMsg>(&bytes);
    }
}

#[test]
fn fixed_layouts() {
    assert_eq!(std::mem::size_of::<VehicleState>(), 176);
    assert_eq!(VehicleState::SIZE, 176);
    assert_eq!(VehicleState::SCHEMA_VERSION, 2);
    assert_eq!(std::mem::offset_of!(VehicleState, home_lat_deg), 120);
    assert_eq!(std::mem::offset_of!(VehicleState, mpc_xy_cruise), 144);
    assert_eq!(std::mem::offset_of!(VehicleState, bat_emergen_thr), 172);
    assert_eq!(std::mem::align_of::<VehicleState>(), 8);
    assert_eq!(std::mem::size_of::<StationState>(), 40);
    assert_eq!(std::mem::align_of::<StationState>(), 8);
    assert_eq!(std::mem::offset_of!(VehicleState, schema_version), 0);
    assert_eq!(std::mem::offset_of!(StationState, schema_version), 0);
    assert_eq!(std::mem::size_of::<SwapStatus>(), 104);
    assert_eq!(std::mem::align_of::<SwapStatus>(), 8);
    assert_eq!(std::mem::offset_of!(SwapStatus, schema_version), 0);
    assert_eq!(std::mem::offset_of!(SwapStatus, reason), 40);
}

#[test]
fn type_names_carry_the_schema_version() {
    use iceoryx2::prelude::ZeroCopySend;
    // SAFETY: type_name only returns the derive's string.
    let v = unsafe { <VehicleState as ZeroCopySend>::type_name() };
    let s = unsafe { <StationState as ZeroCopySend>::type_name() };
    assert_eq!(
        v,
        format!("droneport::VehicleState::v{}", VehicleState::SCHEMA_VERSION)
    );
    assert_eq!(
        s,
        format!("droneport::StationState::v{}", StationState::SCHEMA_VERSION)
    );
    let w = unsafe { <SwapStatus as ZeroCopySend>::type_name() };
    assert_eq!(
        w,
        format!("droneport::SwapStatus::v{}", SwapStatus::SCHEMA_VERSION)
    );
}

#[test]
fn unknown_states() {
    let v = VehicleState::unknown(4);
    assert_eq!(v.schema_version, VehicleState::SCHEMA_VERSION);
    assert_eq!(v.sysid, 4);
    assert!(v.soc().is_none() && v.lat_deg.is_nan());
    assert!(check_schema(&v).is_ok());
    let mut s = StationState::unknown(201);
    assert_eq!(s.batteries().count(), 0);
    s.slots = 3;
    s.slot_charge_pct[..4].copy_from_slice(&[100, 255, 40, 90]);
    assert_eq!(s.batteries().collect::<Vec<_>>(), vec![100, 40]);
}

#[test]
fn check_schema_refuses_other_versions() {
    let mut v = VehicleState::unknown(1);
    v.schema_version = 9;
    let e = check_schema(&v).unwrap_err();
    assert_eq!(
        e,
        SchemaMismatch {
            payload: "VehicleState",
            expected: 2,
            found: 9
        }
    );
    assert!(
        e.to_string()
            .contains("VehicleState sample refused: schema version 9"),
        "{e}"
    );
    let mut s = StationState::unknown(1);
    s.schema_version = 0;
    assert!(check_schema(&s).is_err());
}

#[test]
fn default_names() {
    let n = ServiceNames::default();
    assert_eq!(n.prefix(), "droneport/");
    assert_eq!(n.vehicle_state().as_str(), "droneport/v3/vehicle_state");
    assert_eq!(n.station_state().as_str(), "droneport/v3/station_state");
    assert_eq!(n.mission().as_str(), "droneport/v3/mission");
    assert_eq!(n.plan().as_str(), "droneport/v3/plan");
    assert_eq!(n.swap_status().as_str(), "droneport/v3/swap_status");
    assert_eq!(
        n.to_string(),
        "droneport/v3/{vehicle_state,station_state,mission,plan,swap_status}"
    );
    let custom = ServiceNames::new("site-3/test.a/").unwrap();
    assert_eq!(custom.plan().as_str(), "site-3/test.a/v3/plan");
}

#[test]
fn prefix_validation() {
    assert_eq!(ServiceNames::new(""), Err(PrefixError::Empty));
    assert!(matches!(
        ServiceNames::new("droneport"),
        Err(PrefixError::NoTrailingSlash(_))
    ));
    assert!(matches!(
        ServiceNames::new("/droneport/"),
        Err(PrefixError::EmptySegment(_))
    ));
    assert!(matches!(
        ServiceNames::new("a//b/"),
        Err(PrefixError::EmptySegment(_))
    ));
    assert_eq!(
        ServiceNames::new("drone port/"),
        Err(PrefixError::InvalidChar {
            prefix: "drone port/".into(),
            ch: ' ',
            index: 5
        })
    );
    assert!(matches!(
        ServiceNames::new("iox2://x/"),
        Err(PrefixError::InvalidChar { ch: ':', .. })
    ));
    assert!(matches!(
        ServiceNames::new("dröne/"),
        Err(PrefixError::InvalidChar { ch: 'ö', .. })
    ));
    let long = format!("{}/", "a".repeat(250));
    assert!(matches!(
        ServiceNames::new(&long),
        Err(PrefixError::TooLong { max: 255, .. })
    ));
    let e = ServiceNames::new("droneport").unwrap_err().to_string();
    assert!(e.contains("must end with '/'"), "{e}");
}

#[test]
fn plan_swap_from_record() {
    let r = shared_types::SwapRecord {
        uav: 1,
        station: 201,
        after_waypoint: 4,
        mission_seq: Some(6),
        depart_s: 1.0,
        arrive_station_s: 2.0,
        swap_end_s: 3.0,
        resume_s: 4.0,
        soc_at_station: 0.3,
        energy_soc: 0.1,
    };
    let s = PlanSwap::from(&r);
    assert_eq!(
        (s.uav, s.station, s.after_waypoint, s.mission_seq),
        (1, 201, 4, Some(6))
    );
    assert_eq!(
        (s.depart_s, s.arrive_station_s, s.resume_s),
        (1.0, 2.0, 4.0)
    );
}

/// Collects what a tracing subscriber writes, for asserting on log lines.
#[derive(Clone, Default)]
struct Captured(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn schema_mismatch_logs_one_warning() {
    let out = Captured::default();
    let writer = out.clone();
    let sub = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::DEBUG)
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .finish();
    tracing::subscriber::with_default(sub, || {
        let mut v = VehicleState::unknown(1);
        v.schema_version = 77;
        for _ in 0..5 {
            assert!(check_schema(&v).is_err());
        }
    });
    let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
    let warns: Vec<_> = text.lines().filter(|l| l.contains(" WARN ")).collect();
    assert_eq!(warns.len(), 1, "{text}");
    assert!(
        warns[0]
            .contains("VehicleState sample refused: schema version 77, this process understands 2"),
        "{text}"
    );
    assert_eq!(
        text.lines().filter(|l| l.contains(" DEBUG ")).count(),
        4,
        "{text}"
    );
}

//! Whole transfers through the fake vehicle: a real survey mission up and
//! back down, and random loss/duplication of the vehicle's replies.

use proptest::prelude::*;
use shared_types::MissionItem;

use super::convert::from_mission_item_int;
use super::mission_upload::fix_frames;
use super::testing::{
    FakeVehicle, Fault, GCS, VEHICLE, drive, item, no_faults, parse_wpl, quantised, same_items,
};
use super::{DownloadError, MissionDownload, MissionUpload, Outbox, UploadError};

fn park_uav1() -> Option<Vec<MissionItem>> {
    let shared = std::env::var("DRONEPORT_SHARED")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared").to_string());
    let text = std::fs::read_to_string(format!("{shared}/scenarios/park/uav1.waypoints")).ok()?;
    Some(parse_wpl(&text))
}

#[test]
fn park_mission_round_trip() {
    let items = park_uav1().unwrap_or_else(|| {
        // Without ../shared: a hand-built mission of the same kinds.
        let n = f64::NAN;
        vec![
            item(0, 2, 530, [0.0, 2.0, n, n, 0.0, 0.0, n]),
            item(1, 6, 22, [0.0, 0.0, 0.0, n, 49.7218265, 13.3645348, 50.0]),
            item(2, 2, 206, [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
            item(3, 6, 16, [0.0, 0.0, 0.0, n, 49.7248833, 13.3643339, 50.0]),
            item(4, 2, 20, [0.0; 7]),
        ]
    });
    assert!(items.len() >= 5);
    if park_uav1().is_some() {
        assert_eq!(items.len(), 80, "the whole park survey");
    }
    let mut v = FakeVehicle::new();
    v.chatty = true;
    let mut out = Outbox::new();
    let mut now = 0;
    let mut up = MissionUpload::new(VEHICLE, items.clone(), now, &mut out).unwrap();
    let (r, _) = drive(&mut up, &mut out, &mut v, &mut now, &mut no_faults());
    assert!(r.unwrap().fixed_items.is_empty());
    let mut dl = MissionDownload::new(VEHICLE, now, &mut out);
    let (r, _) = drive(&mut dl, &mut out, &mut v, &mut now, &mut no_faults());
    let got = r.unwrap();
    let want: Vec<_> = items.iter().map(quantised).collect();
    assert!(same_items(&got.items, &want));
    // Quantisation is within 1e-7 deg and f32 of the file's values.
    for (g, w) in got.items.iter().zip(&items) {
        assert!((g.lat() - w.lat()).abs() <= 0.5e-7 + 1e-12);
        assert!((g.lon() - w.lon()).abs() <= 0.5e-7 + 1e-12);
        assert!(g.params[3].is_nan() == w.params[3].is_nan());
    }
    assert_eq!(got.opaque_id, Some(v.opaque_id));
}

fn arb_item() -> impl Strategy<Value = (u8, f64, f64, f32, u8)> {
    (
        0u8..5,
        -89.9f64..89.9,
        -179.9f64..179.9,
        -50f32..500.0,
        0u8..4,
    )
}

fn build(specs: &[(u8, f64, f64, f32, u8)]) -> Vec<MissionItem> {
    let n = f64::NAN;
    specs
        .iter()
        .enumerate()
        .map(|(i, &(kind, lat, lon, alt, f))| {
            let seq = i as u16;
            let alt = f64::from(alt);
            match kind {
                0 => item(seq, 6, 16, [0.0, 0.0, 0.0, n, lat, lon, alt]),
                1 => item(seq, 3, 22, [0.0, 0.0, 0.0, n, lat, lon, alt]),
                2 => item(
                    seq,
                    [2, 0, 3, 6][usize::from(f)],
                    206,
                    [25.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                ),
                3 => item(seq, [2, 3, 2, 6][usize::from(f)], 20, [0.0; 7]),
                _ => item(seq, 5, 19, [n, n, n, n, lat, lon, alt]),
            }
        })
        .collect()
}

/// Fate of each reply in turn: dropped with probability `drop`, duplicated
/// with `dup`; replies beyond the pattern are delivered.
fn faults(pattern: Vec<f64>, drop: f64, dup: f64) -> impl FnMut() -> Fault {
    let mut it = pattern.into_iter();
    move || match it.next() {
        Some(r) if r < drop => Fault::Drop,
        Some(r) if r < drop + dup => Fault::Duplicate,
        _ => Fault::Deliver,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Lost and duplicated vehicle replies: each transfer either ends with
    /// exactly the right items or with a Timeout; never a panic, never a
    /// wrong mission.
    #[test]
    fn lossy_link_gives_right_items_or_timeout(
        specs in proptest::collection::vec(arb_item(), 0..25),
        pattern in proptest::collection::vec(0.0f64..1.0, 0..600),
        drop in 0.0f64..0.9,
        dup in 0.0f64..0.3,
        chatty in any::<bool>(),
    ) {
        let items = build(&specs);
        let mut expected = items.clone();
        fix_frames(&mut expected);
        let expected: Vec<_> = expected.iter().map(quantised).collect();

        let mut v = FakeVehicle::new();
        v.chatty = chatty;
        let mut fault = faults(pattern, drop, dup);
        let mut out = Outbox::new();
        let mut now = 0;
        let mut up = MissionUpload::new(VEHICLE, items, now, &mut out)
            .unwrap()
            .with_local(GCS);
        let (r, _) = drive(&mut up, &mut out, &mut v, &mut now, &mut fault);
        let stored: Vec<_> = v.mission.iter().map(from_mission_item_int).collect();
        match r {
            Ok(_) => prop_assert!(same_items(&stored, &expected), "vehicle holds {stored:?}"),
            Err(UploadError::Timeout { .. }) => {}
            Err(e) => prop_assert!(false, "upload failed with {e:?}"),
        }

        let mut dl = MissionDownload::new(VEHICLE, now, &mut out).with_local(GCS);
        let (r, _) = drive(&mut dl, &mut out, &mut v, &mut now, &mut fault);
        match r {
            Ok(got) => prop_assert!(same_items(&got.items, &stored), "downloaded {:?}", got.items),
            Err(DownloadError::Timeout { .. }) => {}
            Err(e) => prop_assert!(false, "download failed with {e:?}"),
        }
    }
}

#[test]
fn every_third_reply_lost_still_completes_with_retries() {
    let specs: Vec<_> = (0..20)
        .map(|i| (i % 5, 49.7 + f64::from(i) * 1e-4, 13.3, 50.0, i % 4))
        .collect();
    let items = build(&specs);
    let mut expected = items.clone();
    fix_frames(&mut expected);
    let expected: Vec<_> = expected.iter().map(quantised).collect();
    let mut k = 0u32;
    let mut fault = move || {
        k += 1;
        if k.is_multiple_of(3) {
            Fault::Drop
        } else {
            Fault::Deliver
        }
    };
    let mut v = FakeVehicle::new();
    let mut out = Outbox::new();
    let mut now = 0;
    let mut up = MissionUpload::new(VEHICLE, items, now, &mut out).unwrap();
    let (r, sent_up) = drive(&mut up, &mut out, &mut v, &mut now, &mut fault);
    assert!(r.is_ok(), "{r:?}");
    assert!(sent_up > 21, "retries happened: {sent_up}");
    let mut dl = MissionDownload::new(VEHICLE, now, &mut out);
    let (r, sent_down) = drive(&mut dl, &mut out, &mut v, &mut now, &mut fault);
    assert!(same_items(&r.unwrap().items, &expected));
    assert!(sent_down > 22, "retries happened: {sent_down}");
}

#[test]
fn dead_link_times_out_both_ways() {
    let mut v = FakeVehicle::new();
    let mut out = Outbox::new();
    let mut now = 0;
    let mut drop_all = || Fault::Drop;
    let mut up =
        MissionUpload::new(VEHICLE, build(&[(0, 1.0, 2.0, 3.0, 0)]), now, &mut out).unwrap();
    let (r, sent) = drive(&mut up, &mut out, &mut v, &mut now, &mut drop_all);
    assert!(matches!(r, Err(UploadError::Timeout { retries: 5, .. })));
    assert_eq!(sent, 6);
    assert_eq!(now, 6 * 1500);
    let start = now;
    let mut dl = MissionDownload::new(VEHICLE, now, &mut out);
    let (r, sent) = drive(&mut dl, &mut out, &mut v, &mut now, &mut drop_all);
    assert!(matches!(r, Err(DownloadError::Timeout { retries: 5, .. })));
    assert_eq!(sent, 7, "list, 5 retries, cancel");
    assert_eq!(now - start, 6 * 1500);
}

//! Test support for MAVLink conversions, shared by this crate's tests and
//! its users' (feature `testing`): items written tersely, what the wire can
//! carry of an item computed independently of [`crate::convert`], and NaN-aware
//! equality.

use shared_types::MissionItem;

use crate::convert::is_global_frame;

/// A mission item with `current` false and `autocontinue` true.
pub fn item(seq: u16, frame: u8, command: u16, params: [f64; 7]) -> MissionItem {
    MissionItem {
        seq,
        current: false,
        frame,
        command,
        params,
        autocontinue: true,
    }
}

/// What MISSION_ITEM_INT can carry of `it`, computed independently of the
/// converter: float params through f32, x/y rounded to 1e-7 deg (global),
/// 1e-4 m (local) or integers.
pub fn quantised(it: &MissionItem) -> MissionItem {
    let scale = if is_global_frame(it.frame) {
        1e7
    } else if matches!(it.frame, 1 | 4 | 7 | 8 | 9 | 12 | 20 | 21) {
        1e4
    } else {
        1.0
    };
    let mut q = *it;
    for (i, p) in q.params.iter_mut().enumerate() {
        *p = if i == 4 || i == 5 {
            if p.is_nan() {
                f64::NAN
            } else {
                (*p * scale).round() / scale
            }
        } else {
            f64::from(*p as f32)
        };
    }
    q
}

/// Equality with NaN == NaN ([`MissionItem::same_as`]).
pub fn same_item(a: &MissionItem, b: &MissionItem) -> bool {
    a.same_as(b)
}

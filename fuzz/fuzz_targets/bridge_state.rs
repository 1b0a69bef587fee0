//! The bridge's state file (`persist::parse_record`, what `StateFile::open`
//! reads after a restart), and the reconciliation of each UAV's record
//! with what a vehicle may report.
#![no_main]

use std::path::Path;

use bridge::persist::{Observed, parse_record, reconcile};
use libfuzzer_sys::fuzz_target;
use shared_types::ipc::VehicleState;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(rec) = parse_record(Path::new("bridge-state.json"), text) else {
        return;
    };
    for u in &rec.uavs {
        let mut s = VehicleState::unknown(u.sysid);
        let _ = reconcile(u, &Observed::of(&s, None));
        // On a pad, disarmed, a fresh pack; then in the air on its mission.
        (s.lat_deg, s.lon_deg, s.soc, s.landed_state) = (49.72, 13.36, 0.95, 1);
        let _ = reconcile(u, &Observed::of(&s, Some(201)));
        (s.armed, s.landed_state, s.custom_mode, s.mission_count) = (1, 2, 0x0404_0000, 5);
        let _ = reconcile(u, &Observed::of(&s, None));
    }
});

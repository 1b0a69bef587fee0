//! QGroundControl `.plan` JSON.
#![no_main]

use droneport_model::mission::{MissionFormat, parse_mission};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parse_mission(text, MissionFormat::QgcPlan);
    }
});

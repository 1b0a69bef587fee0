//! Scenario TOML (`scenario::from_toml`'s parse and validation), missions
//! by name from memory (`droneport_fuzz::missions`).
#![no_main]

use std::path::Path;

use droneport_model::scenario::{MissionSource, ScenarioFile, build};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = toml::from_str::<ScenarioFile>(text) else {
        return;
    };
    let missions = MissionSource::Memory(droneport_fuzz::missions());
    if let Ok(scn) = build(&file, Path::new("fuzz.toml"), missions, "fuzz") {
        // A valid scenario must also survive what the planner does first.
        for u in &scn.uavs {
            let _ = u.original_time();
            let _ = u.landings();
        }
    }
});

//! Deployment TOML (`Deployment::load`'s parse and validation); a valid
//! one must build a bridge and a live scenario without panicking.
#![no_main]

use std::path::Path;

use droneport_model::deployment::Deployment;
use droneport_model::live::WorldModel;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(d) = Deployment::from_toml(text, Path::new("fuzz.toml")) {
        let _ = d.bridge.state_dir_in(Path::new("/tmp/fuzz.toml"));
        let _ = WorldModel::with_time_scale(1.0).scenario(&d);
        let opts = bridge::core::BridgeOptions {
            local: bridge::protocol::Peer {
                system_id: d.bridge.sysid,
                component_id: d.bridge.compid,
            },
            charged_pct: d.bridge.charged_pct,
            start_missions: false,
            time_scale: 1.0,
            execute: true,
        };
        if let Ok(mut b) = bridge::core::Bridge::new(d, opts) {
            b.handle_timeout(0);
            droneport_fuzz::drain(&mut b);
        }
    }
});

//! The sans-IO bridge core fed with CRC-valid MAVLink 2 frames from any
//! system, plans and the passing of time (format: `droneport_fuzz::Steps`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&flags, data)) = data.split_first() else {
        return;
    };
    let mut b = droneport_fuzz::bridge(flags & 1 != 0);
    let mut now = 0;
    b.handle_timeout(now);
    droneport_fuzz::drain(&mut b);
    for step in droneport_fuzz::Steps::new(data).take(512) {
        droneport_fuzz::feed(&mut b, &mut now, step);
    }
});

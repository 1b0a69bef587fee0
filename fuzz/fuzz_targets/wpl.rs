//! QGC WPL 110 mission text.
#![no_main]

use droneport_model::mission::wpl::{parse_wpl, write_wpl};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(items) = parse_wpl(text) {
        // What we write we read back.
        let again = parse_wpl(&write_wpl(&items)).expect("written WPL parses");
        assert_eq!(again.len(), items.len());
    }
});

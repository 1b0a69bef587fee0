//! The `[u8]` IPC payloads: `MissionMsg` and `PlanMsg` behind their
//! header, as `receive_msg` decodes them.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared_types::ipc::{MissionMsg, PlanMsg, decode, encode_to_vec, peek_header};

fuzz_target!(|data: &[u8]| {
    let _ = peek_header(data);
    if let Ok(m) = decode::<MissionMsg>(data) {
        let bytes = encode_to_vec(&m).expect("a decoded mission encodes");
        decode::<MissionMsg>(&bytes).expect("an encoded mission decodes");
    }
    if let Ok(p) = decode::<PlanMsg>(data) {
        let bytes = encode_to_vec(&p).expect("a decoded plan encodes");
        decode::<PlanMsg>(&bytes).expect("an encoded plan decodes");
    }
});

//! The fixed-size IPC payloads (any bit pattern is a value of these
//! `#[repr(C)]` structs) as the planner takes them: schema check, then
//! into the live world model, which turns them into a scenario. The first
//! byte picks the payload; a mission message may follow.
#![no_main]

use droneport_model::live::WorldModel;
use libfuzzer_sys::fuzz_target;
use shared_types::ipc::{
    MissionMsg, StationState, SwapStatus, VehicleState, Versioned, check_schema, decode,
};

/// Reads a `T` from the front of `data` (schema version forced right
/// every other time so that samples get past the check).
fn take<T: Versioned + Copy>(data: &mut &[u8], force: bool) -> Option<T> {
    let n = size_of::<T>();
    if data.len() < n {
        return None;
    }
    let mut buf = data[..n].to_vec();
    *data = &data[n..];
    if force {
        buf[..2].copy_from_slice(&T::SCHEMA_VERSION.to_le_bytes());
    }
    // SAFETY: T is `#[repr(C)]` of integers and floats only, with explicit
    // padding fields: every bit pattern is a value.
    Some(unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<T>()) })
}

fuzz_target!(|data: &[u8]| {
    let d = droneport_fuzz::deployment();
    let mut w = WorldModel::with_time_scale(1.0);
    let mut data = data;
    while let Some((&tag, rest)) = data.split_first() {
        data = rest;
        let force = tag & 0x80 != 0;
        match tag % 4 {
            0 => match take::<VehicleState>(&mut data, force) {
                Some(s) if check_schema(&s).is_ok() => w.update_vehicle(&s),
                Some(_) => {}
                None => break,
            },
            1 => match take::<StationState>(&mut data, force) {
                Some(s) if check_schema(&s).is_ok() => w.update_station(&s),
                Some(_) => {}
                None => break,
            },
            2 => match take::<SwapStatus>(&mut data, force) {
                Some(s) if check_schema(&s).is_ok() => {
                    let _ = (s.phase(), s.safe_action(), s.pk(), s.reason());
                    w.update_swap(&s);
                }
                Some(_) => {}
                None => break,
            },
            _ => {
                let n = usize::from(data.first().copied().unwrap_or(0)) * 4;
                let (msg, rest) = data
                    .get(1..)
                    .unwrap_or_default()
                    .split_at(n.min(data.len().saturating_sub(1)));
                data = rest;
                if let Ok(m) = decode::<MissionMsg>(msg) {
                    w.update_mission(m);
                }
            }
        }
        if let Ok((scn, snap)) = w.scenario(d) {
            let _ = w.replan_reason(d, Some(&snap));
            let _ = scn.uavs.iter().map(|u| u.original_time()).sum::<f64>();
        }
    }
});

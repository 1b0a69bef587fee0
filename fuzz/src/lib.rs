//! Shared helpers of the fuzz targets: the fixtures they run against and
//! the bridge-core input format (see FUZZING.md).

use std::sync::OnceLock;

use bridge::core::{Bridge, BridgeOptions};
use bridge::link::decode_datagram;
use bridge::protocol::Peer;
use droneport_model::deployment::Deployment;
use mavlink::Message as _;
use mavlink::dialects::common::MavMessage;
use shared_types::ipc::{PlanMsg, PlanSwap};
use shared_types::{MissionItem, PlanStatus};

/// The deployment the IPC and bridge targets run against: the built-in
/// survey (4 UAVs, sysids 1..=4; 2 stations, 201 and 202).
pub fn deployment() -> &'static Deployment {
    static D: OnceLock<Deployment> = OnceLock::new();
    D.get_or_init(|| {
        let scn = droneport_model::survey::builtin_survey().expect("the built-in survey");
        Deployment::for_scenario(&scn, 14540, 14600).expect("a geodetic scenario")
    })
}

/// Missions a fuzzed scenario may name, in memory: every `.waypoints` and
/// `.plan` of `$DRONEPORT_SHARED/scenarios/*/` and
/// `$DRONEPORT_SHARED/fixtures/qgc/` (read once), and `m.waypoints`, a
/// two-item synthetic one.
pub fn missions() -> &'static [(String, Vec<MissionItem>)] {
    static M: OnceLock<Vec<(String, Vec<MissionItem>)>> = OnceLock::new();
    M.get_or_init(|| {
        let mut out = vec![(
            "m.waypoints".to_string(),
            droneport_model::mission::wpl::parse_wpl(
                "QGC WPL 110\n\
                 0\t1\t0\t16\t0\t0\t0\t0\t49.72\t13.36\t0\t1\n\
                 1\t0\t3\t16\t0\t0\t0\t0\t49.721\t13.361\t20\t1\n",
            )
            .expect("the synthetic mission"),
        )];
        let Some(shared) = std::env::var_os("DRONEPORT_SHARED") else {
            return out;
        };
        let shared = std::path::PathBuf::from(shared);
        let mut dirs = vec![shared.join("fixtures/qgc")];
        if let Ok(rd) = std::fs::read_dir(shared.join("scenarios")) {
            dirs.extend(rd.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
        }
        for dir in dirs {
            let Ok(rd) = std::fs::read_dir(&dir) else {
                continue;
            };
            for p in rd.flatten().map(|e| e.path()) {
                let ext = p.extension().and_then(|e| e.to_str()).unwrap_or_default();
                if !matches!(ext, "waypoints" | "plan") {
                    continue;
                }
                if let Ok(m) = droneport_model::mission::load_mission(&p) {
                    let name = p.file_name().unwrap_or_default().to_string_lossy();
                    out.push((name.into_owned(), m.items));
                }
            }
        }
        out
    })
}

/// Systems the bridge target talks as: the deployment's vehicles and
/// stations, the bridge itself (190), a stranger (7) and the broadcast id.
pub const SYSIDS: [u8; 9] = [1, 2, 3, 4, 201, 202, 190, 7, 0];

/// Messages the bridge handles (and a few it ignores), by id.
pub const MSG_IDS: [u32; 24] = [
    0,   // HEARTBEAT
    1,   // SYS_STATUS
    22,  // PARAM_VALUE
    24,  // GPS_RAW_INT
    33,  // GLOBAL_POSITION_INT
    39,  // MISSION_ITEM
    40,  // MISSION_REQUEST
    42,  // MISSION_CURRENT
    43,  // MISSION_REQUEST_LIST
    44,  // MISSION_COUNT
    45,  // MISSION_CLEAR_ALL
    46,  // MISSION_ITEM_REACHED
    47,  // MISSION_ACK
    51,  // MISSION_REQUEST_INT
    73,  // MISSION_ITEM_INT
    75,  // COMMAND_INT
    76,  // COMMAND_LONG
    77,  // COMMAND_ACK
    147, // BATTERY_STATUS
    230, // ESTIMATOR_STATUS
    242, // HOME_POSITION
    245, // EXTENDED_SYS_STATE
    253, // STATUSTEXT
    20,  // PARAM_REQUEST_READ
];

/// A CRC-valid MAVLink 2 frame (unsigned) of message `id` with `payload`
/// (cut to 255 bytes), CRC_EXTRA from the common dialect.
pub fn mav2_frame(seq: u8, sysid: u8, compid: u8, id: u32, payload: &[u8]) -> Vec<u8> {
    let payload = &payload[..payload.len().min(255)];
    let mut f = vec![0xFD, payload.len() as u8, 0, 0, seq, sysid, compid];
    f.extend_from_slice(&id.to_le_bytes()[..3]);
    f.extend_from_slice(payload);
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(id));
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

/// Reads the bridge-core input, a byte string of steps (FUZZING.md):
///
/// - `0 who comp sel len payload[len]`: a frame from `SYSIDS[who % 9]`,
///   message `MSG_IDS[sel]` (or, for `sel >= 24`, the id in the next 3
///   bytes, little-endian);
/// - `1 ms:u16`: time passes, every deadline on the way handled;
/// - `2 epoch id n (uav st after seq:u16 dep:u16 arr:u16 res:u16)*n`: a
///   plan (times in tenths of seconds, `seq = 0xFFFF` for none);
/// - `3 s:u16`: the process stalls for `s` seconds, then one timeout.
pub struct Steps<'a> {
    data: &'a [u8],
    seq: u8,
}

/// One step of the bridge-core input.
pub enum Step {
    Frame(Vec<u8>),
    Advance(u64),
    Plan(u8, u8, Vec<PlanSwap>),
    Stall(u64),
}

impl<'a> Steps<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Steps { data, seq: 0 }
    }

    fn byte(&mut self) -> Option<u8> {
        let (b, rest) = self.data.split_first()?;
        self.data = rest;
        Some(*b)
    }

    fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes([self.byte()?, self.byte()?]))
    }

    fn take(&mut self, n: usize) -> &'a [u8] {
        let (a, b) = self.data.split_at(n.min(self.data.len()));
        self.data = b;
        a
    }
}

impl Iterator for Steps<'_> {
    type Item = Step;

    fn next(&mut self) -> Option<Step> {
        Some(match self.byte()? % 4 {
            0 => {
                let who = SYSIDS[usize::from(self.byte()?) % SYSIDS.len()];
                let comp = self.byte()?;
                let sel = usize::from(self.byte()?);
                let id = match MSG_IDS.get(sel) {
                    Some(id) => *id,
                    None => u32::from_le_bytes([self.byte()?, self.byte()?, self.byte()?, 0]),
                };
                let len = usize::from(self.byte()?);
                let payload = self.take(len);
                self.seq = self.seq.wrapping_add(1);
                Step::Frame(mav2_frame(self.seq, who, comp, id, payload))
            }
            1 => Step::Advance(u64::from(self.u16()?)),
            2 => {
                let (epoch, id, n) = (self.byte()?, self.byte()?, self.byte()?);
                let mut swaps = Vec::new();
                for _ in 0..n.min(16) {
                    let uav = SYSIDS[usize::from(self.byte()?) % SYSIDS.len()];
                    let station = SYSIDS[usize::from(self.byte()?) % SYSIDS.len()];
                    let after = u32::from(self.byte()?);
                    let seq = self.u16()?;
                    let mut t = || self.u16().map(|v| f64::from(v) / 10.0);
                    let (dep, arr, res) = (t()?, t()?, t()?);
                    swaps.push(PlanSwap {
                        uav,
                        station,
                        after_waypoint: after,
                        mission_seq: (seq != 0xFFFF).then_some(seq),
                        depart_s: dep,
                        arrive_station_s: arr,
                        resume_s: res,
                    });
                }
                Step::Plan(epoch, id, swaps)
            }
            _ => Step::Stall(u64::from(self.u16()?)),
        })
    }
}

/// A plan as the planner would publish it.
pub fn plan(epoch: u8, id: u8, swaps: Vec<PlanSwap>, state_version: u64) -> PlanMsg {
    PlanMsg {
        plan_id: u64::from(id),
        planner_epoch: u64::from(epoch) + 1,
        based_on_state_version: state_version,
        status: PlanStatus::Optimal,
        energy_soc: 0.0,
        bound: 0.0,
        swaps,
        created_us: 0,
    }
}

/// A bridge on [`deployment`], executing, starting missions when `start`.
pub fn bridge(start: bool) -> Bridge {
    let opts = BridgeOptions {
        local: Peer {
            system_id: 190,
            component_id: 191,
        },
        charged_pct: 95,
        start_missions: start,
        time_scale: 1.0,
        execute: true,
    };
    Bridge::new(deployment().clone(), opts).expect("a valid bridge")
}

/// Handles every deadline up to `until`, as the binary's loop does; a
/// deadline that does not move on after being handled is a busy loop.
pub fn run_until(b: &mut Bridge, now: &mut u64, until: u64) {
    let mut stuck = 0;
    loop {
        let t = b.poll_timeout();
        if t > until {
            break;
        }
        b.handle_timeout(t);
        drain(b);
        if t == *now {
            stuck += 1;
            assert!(
                stuck < 1000,
                "poll_timeout stays at {t} ms after handle_timeout: {}",
                deadlines(b)
            );
        } else {
            stuck = 0;
        }
        *now = t;
    }
    *now = until;
}

/// Every deadline of the bridge's parts, for a stuck-timer report.
fn deadlines(b: &Bridge) -> String {
    let mut out = Vec::new();
    for id in &deployment().vehicles {
        let id = id.sysid;
        let v = b.vehicle(id).and_then(|v| v.deadline());
        let ex = b.exec(id);
        let swap = ex
            .and_then(|e| e.swap.as_ref())
            .map(|s| (s.phase(), s.deadline()));
        let start = ex.and_then(|e| e.start_cmd.as_ref()).map(|c| c.deadline());
        let safe = ex.and_then(|e| e.safe_cmd.as_ref()).map(|c| c.deadline());
        out.push(format!(
            "uav {id}: tracker {v:?} swap {swap:?} start {start:?} safe {safe:?}"
        ));
    }
    out.join("; ")
}

/// Takes everything the bridge has to send and publish.
pub fn drain(b: &mut Bridge) {
    while b.poll_transmit().is_some() {}
    while b.poll_publish().is_some() {}
}

/// Feeds one step.
pub fn feed(b: &mut Bridge, now: &mut u64, step: Step) {
    match step {
        Step::Frame(bytes) => {
            for f in decode_datagram(&bytes) {
                b.handle_frame(*now, &f);
            }
        }
        Step::Advance(ms) => run_until(b, now, *now + ms),
        Step::Plan(epoch, id, swaps) => {
            let p = plan(epoch, id, swaps, b.state_version());
            b.handle_plan(*now, p);
        }
        Step::Stall(s) => {
            *now += s * 1000;
            b.handle_timeout(*now);
        }
    }
    drain(b);
}

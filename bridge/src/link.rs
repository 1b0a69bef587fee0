//! The link layer: one UDP socket per MAVLink endpoint, MAVLink 2 framing
//! on datagrams, and the station BATTERY_STATUS the dialect cannot decode.
//!
//! Endpoints are written like MAVSDK's and the deployment's URLs:
//!
//! - `udpout:HOST:PORT`: send to that address from an ephemeral port (how
//!   one talks to PX4's API link, which answers the last sender);
//! - `udpin:HOST:PORT`: bind that address and reply to whoever sent the
//!   last datagram (nothing is sent until someone has spoken).
//!
//! Sockets are non-blocking: [`Link::poll`] takes what has arrived and
//! returns. Bytes that are not a CRC-valid frame are skipped with a DEBUG
//! line, never a panic.

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, Message};

pub use droneport_mav::station::{BATTERY_FUNCTION_OFFSET, BATTERY_STATUS_ID, BatteryReport};

/// How an endpoint is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to this address from an ephemeral port.
    UdpOut(SocketAddr),
    /// Bind this address; reply to the last sender.
    UdpIn(SocketAddr),
}

/// Why an endpoint string was refused.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    #[error("endpoint {0:?}: expected udpout:HOST:PORT or udpin:HOST:PORT")]
    Scheme(String),
    #[error("endpoint {0:?}: cannot resolve the address: {1}")]
    Resolve(String, String),
}

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| EndpointError::Scheme(s.to_owned()))?;
        // Also accept MAVSDK's `udpout://`.
        let rest = rest.strip_prefix("//").unwrap_or(rest);
        let resolve = || -> Result<SocketAddr, EndpointError> {
            rest.to_socket_addrs()
                .map_err(|e| EndpointError::Resolve(s.to_owned(), e.to_string()))?
                .next()
                .ok_or_else(|| EndpointError::Resolve(s.to_owned(), "no address".into()))
        };
        match scheme {
            "udpout" => Ok(Endpoint::UdpOut(resolve()?)),
            "udpin" => Ok(Endpoint::UdpIn(resolve()?)),
            _ => Err(EndpointError::Scheme(s.to_owned())),
        }
    }
}

/// One received frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub header: MavHeader,
    pub msg: MavMessage,
    /// For BATTERY_STATUS: the payload read byte by byte.
    pub battery: Option<BatteryReport>,
}

pub use droneport_mav::encode;

/// Every CRC-valid frame of a datagram (MAVLink 1 or 2). Garbage between
/// frames, bad CRCs and unknown messages are skipped with a DEBUG line. A
/// BATTERY_STATUS whose `battery_function` the dialect does not know is
/// decoded with that byte read raw into [`Frame::battery`] (and
/// `MAV_BATTERY_FUNCTION_UNKNOWN` in the message).
pub fn decode_datagram(datagram: &[u8]) -> Vec<Frame> {
    // A stream reader would let a false start marker with a long length
    // swallow the rest of the datagram; here each candidate is tried alone.
    let mut out = Vec::new();
    let mut skipped = 0usize;
    let mut i = 0;
    while i < datagram.len() {
        let total = match datagram[i] {
            0xFD if i + 3 <= datagram.len() => {
                let signed = datagram[i + 2] & 0x01 != 0;
                12 + usize::from(datagram[i + 1]) + if signed { 13 } else { 0 }
            }
            0xFE if i + 2 <= datagram.len() => 8 + usize::from(datagram[i + 1]),
            _ => 0,
        };
        if total > 0
            && i + total <= datagram.len()
            && let Some(frame) = decode_frame(&datagram[i..i + total])
        {
            out.extend(frame);
            i += total;
        } else {
            skipped += 1;
            i += 1;
        }
    }
    if skipped > 0 {
        tracing::debug!(skipped, "skipped bytes that are no valid MAVLink frame");
    }
    out
}

/// Decodes exactly one frame; `None` if the bytes are no CRC-valid frame,
/// `Some(None)` for a valid frame of a message we cannot decode.
fn decode_frame(bytes: &[u8]) -> Option<Option<Frame>> {
    let mut reader = MavlinkReader::new(bytes);
    let raw = reader.read_any_raw_message::<MavMessage>().ok()?;
    let header = MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    };
    let id = raw.message_id();
    let version = raw.version();
    let payload = raw.payload();
    let battery = (id == BATTERY_STATUS_ID).then(|| BatteryReport::from_payload(payload));
    let msg = match MavMessage::parse(version, id, payload) {
        Ok(m) => m,
        Err(e) if id == BATTERY_STATUS_ID && payload.len() > BATTERY_FUNCTION_OFFSET => {
            let mut patched = payload.to_vec();
            patched[BATTERY_FUNCTION_OFFSET] = 0;
            match MavMessage::parse(version, id, &patched) {
                Ok(m) => m,
                Err(e2) => {
                    tracing::debug!(
                        sysid = header.system_id,
                        "undecodable BATTERY_STATUS: {e}; {e2}"
                    );
                    return Some(None);
                }
            }
        }
        Err(e) => {
            tracing::debug!(
                sysid = header.system_id,
                msgid = id,
                "undecodable message: {e}"
            );
            return Some(None);
        }
    };
    Some(Some(Frame {
        header,
        msg,
        battery,
    }))
}

/// Our own MAVLink identity (the notes: component 191,
/// MAV_COMP_ID_ONBOARD_COMPUTER).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalIds {
    pub sysid: u8,
    pub compid: u8,
}

impl Default for LocalIds {
    fn default() -> Self {
        LocalIds {
            sysid: 191,
            compid: 191,
        }
    }
}

/// The bridge's own 1 Hz HEARTBEAT: `kind` GCS (6) by default, since PX4
/// counts only GCS heartbeats for its data-link check and refuses to arm
/// without one; autopilot MAV_AUTOPILOT_INVALID (8), as for any
/// non-autopilot component.
pub fn own_heartbeat(kind: droneport_model::deployment::HeartbeatType) -> MavMessage {
    use droneport_model::deployment::HeartbeatType;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType};
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: match kind {
            HeartbeatType::Gcs => MavType::MAV_TYPE_GCS,
            HeartbeatType::Onboard => MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        },
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// One UDP endpoint.
#[derive(Debug)]
pub struct Link {
    name: String,
    endpoint: Endpoint,
    sock: UdpSocket,
    /// Where we send: the configured address (udpout) or the last sender (udpin).
    peer: Option<SocketAddr>,
    ids: LocalIds,
    seq: u8,
    buf: Vec<u8>,
}

impl Link {
    /// Opens a non-blocking socket for `endpoint`; `name` appears in log lines.
    pub fn open(name: &str, endpoint: Endpoint, ids: LocalIds) -> io::Result<Link> {
        let (sock, peer) = match endpoint {
            Endpoint::UdpOut(addr) => {
                let any: SocketAddr = if addr.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal")
                } else {
                    "[::]:0".parse().expect("literal")
                };
                (UdpSocket::bind(any)?, Some(addr))
            }
            Endpoint::UdpIn(addr) => (UdpSocket::bind(addr)?, None),
        };
        sock.set_nonblocking(true)?;
        Ok(Link {
            name: name.to_owned(),
            endpoint,
            sock,
            peer,
            ids,
            seq: 0,
            buf: vec![0; 65536],
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn endpoint(&self) -> Endpoint {
        self.endpoint
    }

    /// The local address of the socket.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// Sends one frame; `Ok(false)` when there is nobody to send to yet
    /// (`udpin` before the first datagram).
    pub fn send(&mut self, msg: &MavMessage) -> io::Result<bool> {
        let Some(peer) = self.peer else {
            return Ok(false);
        };
        let bytes = encode(self.ids.sysid, self.ids.compid, self.seq, msg);
        self.seq = self.seq.wrapping_add(1);
        self.sock.send_to(&bytes, peer)?;
        Ok(true)
    }

    /// Appends every frame that has arrived to `out`; returns the number
    /// of datagrams read. Never blocks.
    pub fn poll(&mut self, out: &mut Vec<Frame>) -> usize {
        let mut n = 0;
        loop {
            match self.sock.recv_from(&mut self.buf) {
                Ok((len, from)) => {
                    n += 1;
                    if matches!(self.endpoint, Endpoint::UdpIn(_)) {
                        self.peer = Some(from);
                    }
                    out.extend(decode_datagram(&self.buf[..len]));
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) => {
                    // ICMP port unreachable while the peer is not up yet.
                    tracing::debug!(link = %self.name, "recv: {e}");
                    break;
                }
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{BATTERY_STATUS_DATA, HEARTBEAT_DATA, MavBatteryFunction};

    /// A station frame as the simulator writes it: battery_function patched
    /// to `function` and the CRC recomputed.
    pub(crate) fn station_battery_frame(sysid: u8, slot: u8, pct: i8, function: u8) -> Vec<u8> {
        use mavlink::dialects::common::MavBatteryChargeState;
        let d = BATTERY_STATUS_DATA {
            id: slot,
            battery_remaining: pct,
            voltages: [u16::MAX; 10],
            charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
            ..Default::default()
        };
        droneport_mav::station::encode_battery_function(sysid, 1, 0, &d, function)
    }

    #[test]
    fn endpoints_parse() {
        let e: Endpoint = "udpout:127.0.0.1:14540".parse().unwrap();
        assert_eq!(e, Endpoint::UdpOut("127.0.0.1:14540".parse().unwrap()));
        let e: Endpoint = "udpin://0.0.0.0:14550".parse().unwrap();
        assert_eq!(e, Endpoint::UdpIn("0.0.0.0:14550".parse().unwrap()));
        assert!("tcp:1.2.3.4:5".parse::<Endpoint>().is_err());
        assert!("udpout:nonsense".parse::<Endpoint>().is_err());
    }

    #[test]
    fn heartbeat_is_a_gcs_by_default() {
        use droneport_model::deployment::HeartbeatType;
        let MavMessage::HEARTBEAT(h) = own_heartbeat(HeartbeatType::default()) else {
            panic!()
        };
        assert_eq!(h.mavtype as u8, 6, "MAV_TYPE_GCS");
        assert_eq!(h.autopilot as u8, 8, "MAV_AUTOPILOT_INVALID");
        let MavMessage::HEARTBEAT(h) = own_heartbeat(HeartbeatType::Onboard) else {
            panic!()
        };
        assert_eq!(h.mavtype as u8, 18, "MAV_TYPE_ONBOARD_CONTROLLER");
        assert_eq!(h.autopilot as u8, 8);
        // The mav_type number the config documents is the one sent.
        for k in [HeartbeatType::Gcs, HeartbeatType::Onboard] {
            let MavMessage::HEARTBEAT(h) = own_heartbeat(k) else {
                panic!()
            };
            assert_eq!(h.mavtype as u8, k.mav_type());
        }
    }

    #[test]
    fn garbage_is_skipped_and_frames_survive() {
        let mut bytes = vec![0xFD, 0x01, 0x02, 0xFE, 0x55, 0x00];
        bytes.extend(encode(
            1,
            1,
            5,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        ));
        bytes.extend([0x13, 0x37, 0xFD]);
        let mut corrupt = encode(2, 1, 6, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0xFF; // bad CRC
        bytes.extend(corrupt);
        bytes.extend(encode(
            3,
            1,
            7,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        ));
        let frames = decode_datagram(&bytes);
        let ids: Vec<u32> = frames.iter().map(|f| f.header.system_id).collect();
        assert_eq!(ids, vec![1, 3]);
        assert!(decode_datagram(&[]).is_empty());
        assert!(decode_datagram(&[0xFD; 300]).is_empty());
    }

    #[test]
    fn station_battery_function_is_read_raw() {
        for (slot, function) in [(0u8, 1u8), (3, 4), (6, 7), (15, 16)] {
            let frames = decode_datagram(&station_battery_frame(201, slot, 87, function));
            assert_eq!(frames.len(), 1, "slot {slot}");
            let b = frames[0].battery.expect("raw battery");
            assert_eq!(b.function_raw, function);
            assert_eq!(b.id, slot);
            assert_eq!(b.remaining_pct, 87);
            let MavMessage::BATTERY_STATUS(d) = &frames[0].msg else {
                panic!("not a battery status");
            };
            assert_eq!(d.battery_remaining, 87);
            if function > 4 {
                assert_eq!(
                    d.battery_function,
                    MavBatteryFunction::MAV_BATTERY_FUNCTION_UNKNOWN
                );
            }
        }
    }

    #[test]
    fn udp_round_trip_out_and_in() {
        let ids = LocalIds::default();
        let mut server = Link::open("in", "udpin:127.0.0.1:0".parse().unwrap(), ids).unwrap();
        // Nobody to answer yet.
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert!(!server.send(&hb).unwrap());
        let addr = server.local_addr().unwrap();
        let mut client = Link::open(
            "out",
            Endpoint::UdpOut(addr),
            LocalIds {
                sysid: 7,
                compid: 1,
            },
        )
        .unwrap();
        assert!(client.send(&hb).unwrap());
        let mut got = Vec::new();
        for _ in 0..200 {
            server.poll(&mut got);
            if !got.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(got[0].header.system_id, 7);
        // Now the server replies to the last sender.
        assert!(server.send(&hb).unwrap());
        let mut back = Vec::new();
        for _ in 0..200 {
            client.poll(&mut back);
            if !back.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(back[0].header.system_id, 191);
        assert_eq!(back[0].header.component_id, 191);
    }

    proptest::proptest! {
        /// Arbitrary bytes, alone or around a valid frame, never panic, and
        /// the valid frame is still found.
        #[test]
        fn random_bytes_never_panic(
            before in proptest::collection::vec(proptest::num::u8::ANY, 0..300),
            after in proptest::collection::vec(proptest::num::u8::ANY, 0..300),
        ) {
            let _ = decode_datagram(&before);
            let mut bytes = before.clone();
            let hb = encode(9, 1, 0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
            bytes.extend_from_slice(&hb);
            bytes.extend_from_slice(&after);
            let frames = decode_datagram(&bytes);
            proptest::prop_assert!(frames.iter().any(|f| f.header.system_id == 9));
        }
    }
}

//! The link layer: one transport per MAVLink endpoint (UDP socket, TCP
//! client or serial port), MAVLink framing, and the station
//! BATTERY_STATUS the dialect cannot decode.
//!
//! Endpoints are written like the mavlink crate's and MAVSDK's URLs:
//!
//! - `udpout:HOST:PORT`: send to that address from an ephemeral port (how
//!   one talks to PX4's API link, which answers the last sender);
//! - `udpin:HOST:PORT`: bind that address and reply to whoever sent the
//!   last datagram (nothing is sent until someone has spoken);
//! - `tcpout:HOST:PORT`: a TCP client, reconnected when the connection is
//!   lost;
//! - `serial:PATH:BAUD`: a serial port, raw 8N1 (termios through `libc`).
//!
//! Transports are non-blocking: [`Link::poll`] takes what has arrived and
//! returns. Bytes that are not a CRC-valid frame are skipped and counted,
//! never a panic; CRC-valid frames of messages the common dialect cannot
//! decode (PX4 sends development-dialect ones) are counted apart
//! ([`LinkStats`]), and both counts are logged now and then, never as
//! errors.

use std::collections::BTreeSet;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, Message};

pub use droneport_mav::station::{BATTERY_FUNCTION_OFFSET, BATTERY_STATUS_ID, BatteryReport};

/// How an endpoint is reached.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to this address from an ephemeral port.
    UdpOut(SocketAddr),
    /// Bind this address; reply to the last sender.
    UdpIn(SocketAddr),
    /// Connect to this TCP server; reconnect when the connection drops.
    TcpOut(SocketAddr),
    /// A serial device at this baud rate.
    Serial { path: String, baud: u32 },
}

/// Why an endpoint string was refused.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    /// Not one of the four forms.
    #[error(
        "endpoint {0:?}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:PATH:BAUD"
    )]
    Scheme(String),
    /// HOST:PORT does not resolve to an address.
    #[error("endpoint {0:?}: cannot resolve the address: {1}")]
    Resolve(String, String),
    /// serial: no path, or a baud rate the port cannot be set to.
    #[error("endpoint {0:?}: {1}")]
    Serial(String, String),
}

/// Baud rates termios can set (`serial:PATH:BAUD`): the deployment's
/// list, so that a file it accepts opens here.
pub use droneport_model::deployment::BAUD_RATES;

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
            "tcpout" => Ok(Endpoint::TcpOut(resolve()?)),
            "serial" => {
                let bad = |why: String| EndpointError::Serial(s.to_owned(), why);
                let (path, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| bad("expected serial:PATH:BAUD".into()))?;
                if path.is_empty() {
                    return Err(bad("no device path".into()));
                }
                let baud: u32 = baud
                    .parse()
                    .map_err(|_| bad(format!("baud rate {baud:?} is not a number")))?;
                if !BAUD_RATES.contains(&baud) {
                    return Err(bad(format!(
                        "baud rate {baud} not supported (one of {BAUD_RATES:?})"
                    )));
                }
                Ok(Endpoint::Serial {
                    path: path.to_owned(),
                    baud,
                })
            }
            _ => Err(EndpointError::Scheme(s.to_owned())),
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::TcpOut(a) => write!(f, "tcpout:{a}"),
            Endpoint::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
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

/// What the framing saw on one link, counted apart: PX4 sends
/// development-dialect messages, which are no corruption.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames decoded.
    pub frames: u64,
    /// CRC-valid frames of messages the common dialect cannot decode.
    pub unknown_frames: u64,
    /// Their message ids (the first 32 different ones).
    pub unknown_ids: BTreeSet<u32>,
    /// Bytes skipped: no frame start, a bad CRC, or a message of no known
    /// dialect (whose CRC cannot be checked).
    pub corrupt_bytes: u64,
}

/// Every CRC-valid frame of a datagram (MAVLink 1 or 2). Garbage between
/// frames, bad CRCs and unknown messages are skipped. A BATTERY_STATUS
/// whose `battery_function` the dialect does not know is decoded with that
/// byte read raw into [`Frame::battery`] (and
/// `MAV_BATTERY_FUNCTION_UNKNOWN` in the message).
pub fn decode_datagram(datagram: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    decode_bytes(datagram, false, &mut LinkStats::default(), &mut out);
    out
}

/// Decodes the frames in `bytes` into `out`, counting in `stats`; returns
/// how many bytes were used. `stream` (TCP, serial): a frame cut off at the
/// end is left for the next read (the bytes from its start are not used);
/// a datagram is complete, so there such a start is skipped.
pub fn decode_bytes(
    bytes: &[u8],
    stream: bool,
    stats: &mut LinkStats,
    out: &mut Vec<Frame>,
) -> usize {
    // A stream reader would let a false start marker with a long length
    // swallow the rest of the buffer; here each candidate is tried alone.
    let mut skipped = 0u64;
    let mut i = 0;
    while i < bytes.len() {
        let rest = bytes.len() - i;
        let total = match bytes[i] {
            0xFD if rest >= 3 => {
                let signed = bytes[i + 2] & 0x01 != 0;
                Some(12 + usize::from(bytes[i + 1]) + if signed { 13 } else { 0 })
            }
            0xFE if rest >= 2 => Some(8 + usize::from(bytes[i + 1])),
            0xFD | 0xFE => None, // header cut off
            _ => Some(0),
        };
        let Some(total) = total.filter(|&t| t <= rest) else {
            if stream {
                break; // wait for the rest of the frame
            }
            skipped += 1;
            i += 1;
            continue;
        };
        let candidate = &bytes[i..i + total];
        match (total > 0).then(|| decode_frame(candidate)) {
            Some(Some(Some(frame))) => {
                stats.frames += 1;
                out.push(frame);
                i += total;
            }
            Some(Some(None)) => {
                unknown(stats, candidate);
                i += total;
            }
            Some(None) if foreign_crc_ok(candidate) => {
                unknown(stats, candidate);
                i += total;
            }
            _ => {
                skipped += 1;
                i += 1;
            }
        }
    }
    stats.corrupt_bytes += skipped;
    if skipped > 0 {
        tracing::trace!(skipped, "skipped bytes that are no valid MAVLink frame");
    }
    i
}

fn message_id(frame: &[u8]) -> u32 {
    if frame[0] == 0xFD {
        u32::from(frame[7]) | u32::from(frame[8]) << 8 | u32::from(frame[9]) << 16
    } else {
        u32::from(frame[5])
    }
}

fn unknown(stats: &mut LinkStats, frame: &[u8]) {
    stats.unknown_frames += 1;
    if stats.unknown_ids.len() < 32 {
        stats.unknown_ids.insert(message_id(frame));
    }
}

/// Whether `frame` (complete, of the length its header says) is a
/// CRC-valid frame of a development or ardupilotmega message.
fn foreign_crc_ok(frame: &[u8]) -> bool {
    let id = message_id(frame);
    let Some(extra) = droneport_mav::dialects::foreign_extra_crc(id) else {
        return false;
    };
    let len = usize::from(frame[1]);
    let crc_at = if frame[0] == 0xFD { 10 + len } else { 6 + len };
    if frame.len() < crc_at + 2 {
        return false;
    }
    let crc = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
    mavlink::calculate_crc(&frame[1..crc_at], extra) == crc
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
                    tracing::trace!(
                        sysid = header.system_id,
                        "undecodable BATTERY_STATUS: {e}; {e2}"
                    );
                    return Some(None);
                }
            }
        }
        Err(e) => {
            tracing::trace!(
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

/// How often a link logs its [`LinkStats`] when they changed.
pub const STATS_PERIOD: Duration = Duration::from_secs(30);
/// Wait between TCP connection attempts while the server is away.
pub const RECONNECT_PERIOD: Duration = Duration::from_secs(2);
/// Longest a TCP connection attempt may block the loop.
pub const CONNECT_TIMEOUT: Duration = Duration::from_millis(100);
/// Bytes kept for a stream that cannot take them yet; beyond, frames are
/// dropped (a stalled link must not grow without bound).
pub const TX_LIMIT: usize = 64 * 1024;

/// The byte carrier of a link.
#[derive(Debug)]
enum Transport {
    Udp {
        sock: UdpSocket,
        /// The configured address (udpout) or the last sender (udpin).
        peer: Option<SocketAddr>,
    },
    Tcp {
        addr: SocketAddr,
        stream: Option<TcpStream>,
        next_try: Instant,
        /// Whether the last attempt's failure was already logged at WARN.
        warned: bool,
    },
    Serial(std::fs::File),
}

/// One MAVLink endpoint.
#[derive(Debug)]
pub struct Link {
    name: String,
    endpoint: Endpoint,
    transport: Transport,
    ids: LocalIds,
    seq: u8,
    buf: Vec<u8>,
    /// Stream transports: bytes received, a partial frame at the end.
    rx: Vec<u8>,
    /// Stream transports: bytes not yet written.
    tx: Vec<u8>,
    stats: LinkStats,
    logged: LinkStats,
    next_log: Instant,
}

/// Why a link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The socket could not be bound or set up.
    #[error("{0}: {1}")]
    Io(Endpoint, io::Error),
    /// The serial device could not be opened or configured.
    #[error("{endpoint}: serial port: {source}")]
    Serial {
        endpoint: Endpoint,
        source: io::Error,
    },
}

impl Link {
    /// Opens a non-blocking transport for `endpoint`; `name` appears in
    /// log lines. A `tcpout` server that is not up yet is no error: the
    /// link connects when it comes.
    pub fn open(name: &str, endpoint: Endpoint, ids: LocalIds) -> Result<Link, OpenError> {
        let io_err = |e| OpenError::Io(endpoint.clone(), e);
        let transport = match &endpoint {
            Endpoint::UdpOut(addr) => {
                let any: SocketAddr = if addr.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal")
                } else {
                    "[::]:0".parse().expect("literal")
                };
                let sock = UdpSocket::bind(any).map_err(io_err)?;
                sock.set_nonblocking(true).map_err(io_err)?;
                Transport::Udp {
                    sock,
                    peer: Some(*addr),
                }
            }
            Endpoint::UdpIn(addr) => {
                let sock = UdpSocket::bind(addr).map_err(io_err)?;
                sock.set_nonblocking(true).map_err(io_err)?;
                Transport::Udp { sock, peer: None }
            }
            Endpoint::TcpOut(addr) => Transport::Tcp {
                addr: *addr,
                stream: None,
                next_try: Instant::now(),
                warned: false,
            },
            Endpoint::Serial { path, baud } => Transport::Serial(
                open_serial(path, *baud).map_err(|source| OpenError::Serial {
                    endpoint: endpoint.clone(),
                    source,
                })?,
            ),
        };
        let mut link = Link {
            name: name.to_owned(),
            endpoint,
            transport,
            ids,
            seq: 0,
            buf: vec![0; 65536],
            rx: Vec::new(),
            tx: Vec::new(),
            stats: LinkStats::default(),
            logged: LinkStats::default(),
            next_log: Instant::now() + STATS_PERIOD,
        };
        link.connect();
        Ok(link)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn endpoint(&self) -> &Endpoint {
        &self.endpoint
    }

    /// What the framing has seen so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The local address of a UDP socket or a connected TCP stream.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        match &self.transport {
            Transport::Udp { sock, .. } => sock.local_addr(),
            Transport::Tcp {
                stream: Some(s), ..
            } => s.local_addr(),
            _ => Err(io::Error::new(
                io::ErrorKind::NotConnected,
                "no local address",
            )),
        }
    }

    /// Whether a `tcpout` link is connected (always true for the others).
    pub fn is_connected(&self) -> bool {
        !matches!(&self.transport, Transport::Tcp { stream: None, .. })
    }

    /// TCP: a connection attempt when none is up and the last one is
    /// long enough ago.
    fn connect(&mut self) {
        let Transport::Tcp {
            addr,
            stream,
            next_try,
            warned,
        } = &mut self.transport
        else {
            return;
        };
        if stream.is_some() || Instant::now() < *next_try {
            return;
        }
        *next_try = Instant::now() + RECONNECT_PERIOD;
        match TcpStream::connect_timeout(addr, CONNECT_TIMEOUT)
            .and_then(|s| s.set_nonblocking(true).map(|_| s))
        {
            Ok(s) => {
                let _ = s.set_nodelay(true);
                tracing::info!(link = %self.name, %addr, "tcp connected");
                *stream = Some(s);
                *warned = false;
                self.rx.clear();
                self.tx.clear();
            }
            Err(e) if !*warned => {
                tracing::warn!(link = %self.name, %addr, "tcp connect failed: {e}; retrying every {RECONNECT_PERIOD:?}");
                *warned = true;
            }
            Err(e) => tracing::debug!(link = %self.name, %addr, "tcp connect failed: {e}"),
        }
    }

    /// TCP: the connection is gone; reconnect from the next poll on.
    fn lost(&mut self, why: &str) {
        if let Transport::Tcp {
            stream, next_try, ..
        } = &mut self.transport
            && stream.take().is_some()
        {
            tracing::warn!(link = %self.name, "tcp connection lost ({why}): reconnecting");
            *next_try = Instant::now();
            self.rx.clear();
            self.tx.clear();
        }
    }

    /// Sends one frame; `Ok(false)` when there is nobody to send to yet
    /// (`udpin` before the first datagram, `tcpout` not connected).
    pub fn send(&mut self, msg: &MavMessage) -> io::Result<bool> {
        let bytes = encode(self.ids.sysid, self.ids.compid, self.seq, msg);
        match &mut self.transport {
            Transport::Udp { sock, peer } => {
                let Some(peer) = *peer else {
                    return Ok(false);
                };
                self.seq = self.seq.wrapping_add(1);
                sock.send_to(&bytes, peer)?;
                Ok(true)
            }
            Transport::Tcp { stream: None, .. } => {
                self.connect();
                if !self.is_connected() {
                    return Ok(false);
                }
                self.send(msg)
            }
            Transport::Tcp { .. } | Transport::Serial(_) => {
                if self.tx.len() + bytes.len() > TX_LIMIT {
                    tracing::debug!(link = %self.name, "stream stalled: frame dropped");
                    return Ok(false);
                }
                self.seq = self.seq.wrapping_add(1);
                self.tx.extend_from_slice(&bytes);
                self.flush();
                Ok(true)
            }
        }
    }

    /// Writes what a stream can take now.
    fn flush(&mut self) {
        while !self.tx.is_empty() {
            let r = match &mut self.transport {
                Transport::Tcp {
                    stream: Some(s), ..
                } => s.write(&self.tx),
                Transport::Serial(f) => f.write(&self.tx),
                _ => return,
            };
            match r {
                Ok(0) => return self.lost("closed"),
                Ok(n) => {
                    self.tx.drain(..n);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    if matches!(self.transport, Transport::Serial(_)) {
                        tracing::debug!(link = %self.name, "serial write: {e}");
                        return;
                    }
                    return self.lost(&e.to_string());
                }
            }
        }
    }

    /// Appends every frame that has arrived to `out`; returns the number
    /// of reads (datagrams or stream chunks). Never blocks (a `tcpout`
    /// reconnection attempt waits at most [`CONNECT_TIMEOUT`]).
    pub fn poll(&mut self, out: &mut Vec<Frame>) -> usize {
        let mut n = 0;
        self.connect();
        self.flush();
        loop {
            let r = match &mut self.transport {
                Transport::Udp { sock, peer } => match sock.recv_from(&mut self.buf) {
                    Ok((len, from)) => {
                        n += 1;
                        if matches!(self.endpoint, Endpoint::UdpIn(_)) {
                            *peer = Some(from);
                        }
                        decode_bytes(&self.buf[..len], false, &mut self.stats, out);
                        continue;
                    }
                    Err(e) => Err(e),
                },
                Transport::Tcp {
                    stream: Some(s), ..
                } => s.read(&mut self.buf),
                Transport::Tcp { stream: None, .. } => break,
                Transport::Serial(f) => f.read(&mut self.buf),
            };
            match r {
                Ok(0) if matches!(self.transport, Transport::Tcp { .. }) => {
                    self.lost("closed by the peer");
                    break;
                }
                Ok(0) => break,
                Ok(len) => {
                    n += 1;
                    self.rx.extend_from_slice(&self.buf[..len]);
                    let used = decode_bytes(&self.rx, true, &mut self.stats, out);
                    self.rx.drain(..used);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    if matches!(self.transport, Transport::Tcp { .. }) {
                        self.lost(&e.to_string());
                    } else {
                        // ICMP port unreachable while the peer is not up yet.
                        tracing::debug!(link = %self.name, "recv: {e}");
                    }
                    break;
                }
            }
        }
        self.log_stats();
        n
    }

    /// Every [`STATS_PERIOD`]: frames of other dialects and skipped bytes,
    /// when new ones came (INFO: they are expected from PX4, not errors).
    fn log_stats(&mut self) {
        if Instant::now() < self.next_log {
            return;
        }
        self.next_log = Instant::now() + STATS_PERIOD;
        let s = &self.stats;
        if s.unknown_frames != self.logged.unknown_frames
            || s.corrupt_bytes != self.logged.corrupt_bytes
        {
            tracing::info!(
                link = %self.name,
                frames = s.frames,
                unknown_dialect_frames = s.unknown_frames,
                unknown_ids = ?s.unknown_ids,
                corrupt_bytes = s.corrupt_bytes,
                "link: frames of messages outside the common dialect (ignored) and skipped bytes"
            );
        } else {
            tracing::debug!(link = %self.name, frames = s.frames, "link stats");
        }
        self.logged = s.clone();
    }
}

/// Opens `path` raw, 8N1, non-blocking, at `baud` (termios through libc:
/// no system library needed).
fn open_serial(path: &str, baud: u32) -> io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    let speed = match baud {
        1200 => libc::B1200,
        2400 => libc::B2400,
        4800 => libc::B4800,
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        460800 => libc::B460800,
        500000 => libc::B500000,
        576000 => libc::B576000,
        921600 => libc::B921600,
        1000000 => libc::B1000000,
        1500000 => libc::B1500000,
        2000000 => libc::B2000000,
        3000000 => libc::B3000000,
        _ => {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("baud rate {baud} not supported"),
            ));
        }
    };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(path)?;
    use std::os::fd::AsRawFd;
    let fd = file.as_raw_fd();
    // SAFETY: fd is open for the lifetime of `file`; termios is plain data
    // filled by tcgetattr before use.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::cfmakeraw(&mut t);
        t.c_cflag |= libc::CLOCAL | libc::CREAD;
        t.c_cflag &= !(libc::CSTOPB | libc::CRTSCTS);
        if libc::cfsetispeed(&mut t, speed) != 0 || libc::cfsetospeed(&mut t, speed) != 0 {
            return Err(io::Error::last_os_error());
        }
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(file)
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
    fn all_endpoint_forms_parse() {
        let e: Endpoint = "tcpout:127.0.0.1:5760".parse().unwrap();
        assert_eq!(e, Endpoint::TcpOut("127.0.0.1:5760".parse().unwrap()));
        assert_eq!(e.to_string(), "tcpout:127.0.0.1:5760");
        let e: Endpoint = "serial:/dev/ttyUSB0:57600".parse().unwrap();
        assert_eq!(
            e,
            Endpoint::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 57600
            }
        );
        assert_eq!(e.to_string(), "serial:/dev/ttyUSB0:57600");
        // A path with a colon: the baud rate is after the last one.
        let e: Endpoint = "serial:/dev/serial/by-id/usb-PX4:1-if00:921600"
            .parse()
            .unwrap();
        assert!(matches!(e, Endpoint::Serial { ref path, baud: 921600 }
            if path == "/dev/serial/by-id/usb-PX4:1-if00"));
        for (bad, says) in [
            (
                "tcp:1.2.3.4:5",
                "expected udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:PATH:BAUD",
            ),
            ("tcpin:127.0.0.1:5760", "expected udpin"),
            ("nonsense", "expected udpin"),
            ("tcpout:127.0.0.1", "cannot resolve"),
            ("udpin:host.invalid:x", "cannot resolve"),
            ("serial:/dev/ttyUSB0", "expected serial:PATH:BAUD"),
            ("serial::57600", "no device path"),
            (
                "serial:/dev/ttyS0:fast",
                "baud rate \"fast\" is not a number",
            ),
            ("serial:/dev/ttyS0:12345", "baud rate 12345 not supported"),
        ] {
            let e = bad.parse::<Endpoint>().unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    /// A CRC-valid frame of a development-dialect message (id, CRC_EXTRA
    /// from the table) with a payload of `len` bytes.
    fn foreign_frame(id: u32, len: u8) -> Vec<u8> {
        let extra = droneport_mav::dialects::foreign_extra_crc(id).expect("in the table");
        let mut f = vec![
            0xFD,
            len,
            0,
            0,
            3,
            1,
            1,
            id as u8,
            (id >> 8) as u8,
            (id >> 16) as u8,
        ];
        f.extend((0..len).map(|i| i.wrapping_mul(7)));
        let crc = mavlink::calculate_crc(&f[1..], extra);
        f.extend(crc.to_le_bytes());
        f
    }

    #[test]
    fn other_dialects_are_counted_apart_from_corrupt_bytes() {
        let hb = encode(1, 1, 0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let dev = foreign_frame(152, 6); // MEMINFO
        let mut bad = foreign_frame(152, 6);
        bad[12] ^= 0x55; // payload changed: CRC wrong
        let mut bytes = hb.clone();
        bytes.extend(&dev);
        bytes.extend(&hb);
        bytes.extend(&bad);
        bytes.extend(&hb);
        let mut stats = LinkStats::default();
        let mut out = Vec::new();
        let used = decode_bytes(&bytes, false, &mut stats, &mut out);
        assert_eq!(used, bytes.len());
        assert_eq!(out.len(), 3, "all heartbeats survive");
        assert_eq!(stats.frames, 3);
        assert_eq!(stats.unknown_frames, 1, "the valid MEMINFO");
        assert_eq!(
            stats.unknown_ids.iter().copied().collect::<Vec<_>>(),
            vec![152]
        );
        assert_eq!(stats.corrupt_bytes, bad.len() as u64, "the corrupted one");
        // Garbage alone is corrupt, never unknown.
        let mut stats = LinkStats::default();
        decode_bytes(&[0x13, 0x37, 0xFD, 1, 2], false, &mut stats, &mut out);
        assert_eq!((stats.unknown_frames, stats.corrupt_bytes), (0, 5));
    }

    #[test]
    fn stream_keeps_a_partial_frame_for_the_next_read() {
        let hb = encode(4, 1, 0, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let mut all = vec![0x00, 0x42];
        all.extend(&hb);
        all.extend(&hb);
        let mut stats = LinkStats::default();
        // Fed in every possible split: both frames, exactly once.
        for cut in 0..all.len() {
            let mut out = Vec::new();
            let mut rx = all[..cut].to_vec();
            let used = decode_bytes(&rx, true, &mut stats, &mut out);
            rx.drain(..used);
            rx.extend(&all[cut..]);
            let used = decode_bytes(&rx, true, &mut stats, &mut out);
            assert_eq!(used, rx.len(), "cut {cut}");
            assert_eq!(out.len(), 2, "cut {cut}");
        }
        // A datagram is complete: a cut-off frame is skipped, not kept.
        let mut out = Vec::new();
        let used = decode_bytes(&hb[..10], false, &mut stats, &mut out);
        assert_eq!((used, out.len()), (10, 0));
    }

    #[test]
    fn tcp_loopback_and_reconnect() {
        use std::net::TcpListener;
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = server.local_addr().unwrap();
        let mut link = Link::open("tcp", Endpoint::TcpOut(addr), LocalIds::default()).unwrap();
        assert!(link.is_connected());
        let (mut peer, _) = server.accept().unwrap();
        peer.set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .unwrap();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert!(link.send(&hb).unwrap());
        let mut got = [0u8; 64];
        let n = peer.read(&mut got).unwrap();
        let frames = decode_datagram(&got[..n]);
        assert_eq!(frames[0].header.system_id, 191);
        // Two frames from the vehicle, written in odd pieces.
        let mut bytes = encode(1, 1, 0, &hb);
        bytes.extend(encode(1, 1, 1, &hb));
        let mut frames = Vec::new();
        for chunk in bytes.chunks(5) {
            peer.write_all(chunk).unwrap();
            peer.flush().unwrap();
            std::thread::sleep(std::time::Duration::from_millis(2));
            link.poll(&mut frames);
        }
        for _ in 0..200 {
            if frames.len() >= 2 {
                break;
            }
            link.poll(&mut frames);
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(frames.len(), 2);
        assert_eq!(link.stats().corrupt_bytes, 0);
        // The server side closes: the link sees it and connects again.
        drop(peer);
        for _ in 0..200 {
            link.poll(&mut frames);
            if !link.is_connected() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(!link.is_connected(), "loss detected");
        let mut again = false;
        for _ in 0..200 {
            link.poll(&mut frames);
            if link.is_connected() {
                again = true;
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(again, "reconnected");
        let (mut peer, _) = server.accept().unwrap();
        peer.set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .unwrap();
        assert!(link.send(&hb).unwrap());
        let n = peer.read(&mut got).unwrap();
        assert_eq!(decode_datagram(&got[..n]).len(), 1);
    }

    #[test]
    fn tcp_server_not_up_is_no_error() {
        let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = free.local_addr().unwrap();
        drop(free);
        let mut link = Link::open("tcp", Endpoint::TcpOut(addr), LocalIds::default()).unwrap();
        assert!(!link.is_connected());
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert!(!link.send(&hb).unwrap(), "nobody to send to");
        assert_eq!(link.poll(&mut Vec::new()), 0);
    }

    #[test]
    fn serial_over_a_pseudo_terminal() {
        // SAFETY: plain libc pty calls on a descriptor we own.
        let (master, slave) = unsafe {
            let m = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
            assert!(m >= 0);
            assert_eq!(libc::grantpt(m), 0);
            assert_eq!(libc::unlockpt(m), 0);
            let name = std::ffi::CStr::from_ptr(libc::ptsname(m))
                .to_str()
                .unwrap()
                .to_owned();
            use std::os::fd::FromRawFd;
            (std::fs::File::from_raw_fd(m), name)
        };
        let ep: Endpoint = format!("serial:{slave}:57600").parse().unwrap();
        let mut link = Link::open("serial", ep, LocalIds::default()).unwrap();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let mut m = master;
        m.write_all(&encode(1, 1, 0, &hb)).unwrap();
        let mut frames = Vec::new();
        for _ in 0..200 {
            link.poll(&mut frames);
            if !frames.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(frames[0].header.system_id, 1);
        assert!(link.send(&hb).unwrap());
        let mut got = [0u8; 64];
        let n = m.read(&mut got).unwrap();
        assert_eq!(decode_datagram(&got[..n])[0].header.system_id, 191);
        // A missing device: a clear error naming the endpoint.
        let e = Link::open(
            "serial",
            "serial:/dev/does-not-exist:57600".parse().unwrap(),
            LocalIds::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("serial:/dev/does-not-exist:57600"), "{e}");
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

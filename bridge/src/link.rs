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
//!
//! A link with a [`LinkGuard`] believes only its own system, from its own
//! peer address, signed with its key when signing is on ([`guard`]);
//! everything else is dropped and counted, and logged as a warning.

use std::collections::BTreeSet;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use droneport_mav::signing::{LinkSigner, Refusal};
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, Message};

pub mod guard;
pub use guard::{LinkGuard, LinkOptions};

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
    /// Signed link: MAVLink 2 frames without a signature, dropped.
    pub unsigned: u64,
    /// Signed link that does not allow MAVLink 1: MAVLink 1 frames, dropped.
    pub mavlink1: u64,
    /// Signed link: frames whose signature is not the key's, dropped.
    pub bad_signature: u64,
    /// Signed link: frames signed with the key but replayed (timestamp not
    /// newer than the stream's last), dropped.
    pub replayed: u64,
    /// UDP datagrams from an address other than the link's peer, dropped
    /// unread.
    pub foreign_peer: u64,
    /// Frames of a system other than the link's own, dropped.
    pub foreign_sysid: u64,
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
    decode_bytes_signed(bytes, stream, stats, out, None)
}

/// [`decode_bytes`] on a link that checks signatures with `signer`:
/// frames it refuses are counted by reason and not returned.
pub fn decode_bytes_signed(
    bytes: &[u8],
    stream: bool,
    stats: &mut LinkStats,
    out: &mut Vec<Frame>,
    signer: Option<&LinkSigner>,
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
        match (total > 0).then(|| decode_frame(candidate, signer)) {
            Some(Some(Decoded::Frame(frame))) => {
                stats.frames += 1;
                out.push(frame);
                i += total;
            }
            Some(Some(Decoded::Unknown)) => {
                unknown(stats, candidate);
                i += total;
            }
            Some(Some(Decoded::Refused(r))) => {
                guard::count_refusal(stats, r);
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

/// One CRC-valid frame, read.
// Returned and matched at once, never stored: boxing would only allocate.
#[allow(clippy::large_enum_variant)]
enum Decoded {
    Frame(Frame),
    /// A message we cannot decode.
    Unknown,
    /// Refused by the link's signing.
    Refused(Refusal),
}

/// Decodes exactly one frame; `None` if the bytes are no CRC-valid frame.
/// With `signer`, its signature is checked before anything is read.
fn decode_frame(bytes: &[u8], signer: Option<&LinkSigner>) -> Option<Decoded> {
    let mut reader = MavlinkReader::new(bytes);
    let raw = reader.read_any_raw_message::<MavMessage>().ok()?;
    if let Some(Err(r)) = signer.map(|s| s.admit(&raw)) {
        tracing::trace!(sysid = raw.system_id(), "refused: {r}");
        return Some(Decoded::Refused(r));
    }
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
                    return Some(Decoded::Unknown);
                }
            }
        }
        Err(e) => {
            tracing::trace!(
                sysid = header.system_id,
                msgid = id,
                "undecodable message: {e}"
            );
            return Some(Decoded::Unknown);
        }
    };
    Some(Decoded::Frame(Frame {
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
    /// Whom the link believes; `None`: everyone (tests, tools).
    guard: Option<LinkGuard>,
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
    /// A `udpout` peer off this machine with no `bind`: the default
    /// loopback cannot reach it.
    #[error(
        "{0}: the peer is not on this machine; set `bind` to the local interface address to send from (the default is loopback)"
    )]
    NeedsBind(Endpoint),
}

impl Link {
    /// Opens a non-blocking transport for `endpoint`; `name` appears in
    /// log lines. A `tcpout` server that is not up yet is no error: the
    /// link connects when it comes.
    pub fn open(name: &str, endpoint: Endpoint, ids: LocalIds) -> Result<Link, OpenError> {
        Link::open_with(name, endpoint, ids, LinkOptions::default())
    }

    /// [`Link::open`] with the local address options of `opts`.
    pub fn open_with(
        name: &str,
        endpoint: Endpoint,
        ids: LocalIds,
        opts: LinkOptions,
    ) -> Result<Link, OpenError> {
        let io_err = |e| OpenError::Io(endpoint.clone(), e);
        let transport = match &endpoint {
            Endpoint::UdpOut(addr) => {
                if opts.bind.is_none() && !addr.ip().is_loopback() {
                    return Err(OpenError::NeedsBind(endpoint.clone()));
                }
                let local = guard::udpout_local(*addr, opts.bind);
                let sock = UdpSocket::bind(local).map_err(io_err)?;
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
            guard: None,
        };
        link.connect();
        Ok(link)
    }

    /// From now on believe only what `guard` admits. A `udpin` peer it
    /// names is also where replies go before it has spoken.
    pub fn with_guard(mut self, guard: LinkGuard) -> Link {
        if let (Some(p), Transport::Udp { peer, .. }, Endpoint::UdpIn(_)) =
            (guard.peer, &mut self.transport, &self.endpoint)
        {
            *peer = Some(p);
        }
        self.guard = Some(guard);
        self
    }

    /// The highest signing timestamp this link used or accepted, if it
    /// signs: what must be persisted so that it never goes back.
    pub fn signing_timestamp(&self) -> Option<u64> {
        let g = self.guard.as_ref()?;
        g.signer.as_ref().map(LinkSigner::highest_timestamp)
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
        let mut bytes = encode(self.ids.sysid, self.ids.compid, self.seq, msg);
        if let Some(signer) = self.guard.as_ref().and_then(|g| g.signer.as_ref()) {
            bytes = signer.sign(&bytes).ok_or_else(|| {
                io::Error::new(io::ErrorKind::InvalidData, "frame too long to sign")
            })?;
        }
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
                Transport::Udp { sock, .. } => match sock.recv_from(&mut self.buf) {
                    Ok((len, from)) => {
                        n += 1;
                        self.on_datagram(len, from, out);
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
                    let start = out.len();
                    let signer = self.guard.as_ref().and_then(|g| g.signer.as_ref());
                    let used = decode_bytes_signed(&self.rx, true, &mut self.stats, out, signer);
                    self.rx.drain(..used);
                    if let Some(g) = &self.guard {
                        guard::keep_own(out, start, g.sysid, &mut self.stats);
                    }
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
        if self.logged.refused() == 0 && self.stats.refused() > 0 {
            self.next_log = Instant::now(); // the first ones at once
        }
        self.log_stats();
        n
    }

    /// One UDP datagram of `len` bytes in the buffer, from `from`: dropped
    /// unread from anyone but the link's peer; its frames of other systems
    /// (or refused by signing) dropped. A `udpin` link without a peer yet
    /// takes the first sender of an admitted frame of its system as it.
    fn on_datagram(&mut self, len: usize, from: SocketAddr, out: &mut Vec<Frame>) {
        let Transport::Udp { peer, .. } = &mut self.transport else {
            return;
        };
        let udpin = matches!(self.endpoint, Endpoint::UdpIn(_));
        let Some(g) = &self.guard else {
            if udpin {
                *peer = Some(from);
            }
            decode_bytes(&self.buf[..len], false, &mut self.stats, out);
            return;
        };
        // udpout: the configured address; udpin: the configured one or the
        // first sender of an admitted frame (None before).
        if let Some(p) = *peer
            && p != from
        {
            if self.stats.foreign_peer == 0 {
                tracing::warn!(link = %self.name, %from, peer = %p, "datagram from another address than the link's peer: dropped (and every later one, counted)");
            }
            self.stats.foreign_peer += 1;
            return;
        }
        let start = out.len();
        decode_bytes_signed(
            &self.buf[..len],
            false,
            &mut self.stats,
            out,
            g.signer.as_ref(),
        );
        let own = guard::keep_own(out, start, g.sysid, &mut self.stats);
        if udpin && own > 0 && *peer != Some(from) {
            tracing::info!(link = %self.name, peer = %from, signed = g.signer.is_some(), "peer bound: frames from any other address are dropped");
            *peer = Some(from);
        }
    }

    /// At stop: the totals of frames the link did not believe, if any.
    pub fn log_refusals(&self) {
        if self.stats.refused() > 0 {
            self.log_refused(&LinkStats::default());
        }
    }

    /// The refusal totals: WARN when a signing or address refusal is new
    /// since `before` (someone speaks who must not), INFO when only other
    /// systems' frames are (a PX4 link forwards e.g. a GCS's heartbeat).
    fn log_refused(&self, before: &LinkStats) {
        let s = &self.stats;
        let hostile = s.refused() - s.foreign_sysid != before.refused() - before.foreign_sysid;
        macro_rules! totals {
            ($level:ident) => {
                tracing::$level!(
                    link = %self.name,
                    unsigned = s.unsigned,
                    mavlink1 = s.mavlink1,
                    bad_signature = s.bad_signature,
                    replayed = s.replayed,
                    foreign_peer = s.foreign_peer,
                    foreign_sysid = s.foreign_sysid,
                    "link: frames dropped, not believed (totals)"
                )
            };
        }
        if hostile {
            totals!(warn);
        } else {
            totals!(info);
        }
    }

    /// Every [`STATS_PERIOD`]: frames of other dialects and skipped bytes,
    /// when new ones came (INFO: they are expected from PX4, not errors).
    fn log_stats(&mut self) {
        if Instant::now() < self.next_log {
            return;
        }
        self.next_log = Instant::now() + STATS_PERIOD;
        let s = &self.stats;
        if s.refused() != self.logged.refused() {
            self.log_refused(&self.logged);
        }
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
mod tests;

//! Who a link believes: the one system it carries, the one peer address it
//! hears from and, with signing on, only frames signed with its key. A
//! frame that fails any of these is dropped and counted, never routed:
//! the bridge commands aircraft, so it must not obey whoever speaks.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};

use droneport_mav::signing::{LinkSigner, Refusal};

use super::{Frame, LinkStats};

/// What a link accepts, from the deployment.
#[derive(Debug)]
pub struct LinkGuard {
    /// The system this link carries (its vehicle's or station's sysid):
    /// frames of any other are dropped, so another system's frames on
    /// this link never move its route or state.
    pub sysid: u8,
    /// MAVLink 2 signing; `None`: frames are believed unsigned.
    pub signer: Option<LinkSigner>,
    /// `udpin`: the only address accepted from the start; `None`: the
    /// first one a frame of `sysid` is admitted from (then only it).
    pub peer: Option<SocketAddr>,
}

/// Local address options of a link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkOptions {
    /// `udpout`: the address to send from; `None`: loopback, which reaches
    /// only a peer on this machine.
    pub bind: Option<IpAddr>,
}

/// The local address a `udpout` socket binds for a peer at `to`:
/// `bind` (port chosen by the system), else loopback of the same family.
pub fn udpout_local(to: SocketAddr, bind: Option<IpAddr>) -> SocketAddr {
    let ip = bind.unwrap_or(if to.is_ipv4() {
        IpAddr::V4(Ipv4Addr::LOCALHOST)
    } else {
        IpAddr::V6(Ipv6Addr::LOCALHOST)
    });
    SocketAddr::new(ip, 0)
}

/// Counts one signing refusal in `stats`.
pub fn count_refusal(stats: &mut LinkStats, r: Refusal) {
    match r {
        Refusal::Mavlink1 => stats.mavlink1 += 1,
        Refusal::Unsigned => stats.unsigned += 1,
        Refusal::BadSignature => stats.bad_signature += 1,
        Refusal::Replayed => stats.replayed += 1,
    }
}

/// Drops from `out[start..]` every frame of a system other than `sysid`,
/// counting them; returns how many of `sysid` remain.
pub fn keep_own(out: &mut Vec<Frame>, start: usize, sysid: u8, stats: &mut LinkStats) -> usize {
    let before = out.len();
    let mut i = start;
    out.retain(|f| {
        let keep = i < start || f.header.system_id == u32::from(sysid);
        i += 1;
        keep
    });
    let foreign = before - out.len();
    stats.foreign_sysid += foreign as u64;
    before - start - foreign
}

impl LinkStats {
    /// Frames and datagrams dropped because the link does not believe
    /// their sender.
    pub fn refused(&self) -> u64 {
        self.unsigned
            + self.mavlink1
            + self.bad_signature
            + self.replayed
            + self.foreign_peer
            + self.foreign_sysid
    }
}

#[cfg(test)]
mod tests;

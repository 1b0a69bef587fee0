//! `config/deployment.toml`: what the processes of one site agree on.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::geo::EnuFrame;
use crate::route::RTL_RETURN_ALT_M;
use crate::{Scenario, VerticalRates};

pub mod plausibility;
pub mod signing;
pub use plausibility::PlausibilityConfig;
pub use signing::{KeyError, LinkSigningConfig, read_key_file};

/// One site: its vehicles, stations, planner limits and IPC prefix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    pub name: String,
    /// Local frame origin `[lat_deg, lon_deg, alt_amsl_m]`; vehicle altitudes
    /// relative to home are taken as altitudes above it.
    pub origin: [f64; 3],
    #[serde(default)]
    pub ipc: IpcConfig,
    pub planner: PlannerConfig,
    #[serde(default)]
    pub bridge: BridgeConfig,
    /// Defaulted so that none is reported with the other problems.
    #[serde(rename = "vehicle", default)]
    pub vehicles: Vec<VehicleConfig>,
    #[serde(rename = "station", default)]
    pub stations: Vec<StationConfig>,
}

/// `[ipc]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Service name prefix (`shared_types::ipc::ServiceNames`).
    pub prefix: String,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            prefix: shared_types::ipc::DEFAULT_PREFIX.to_string(),
        }
    }
}

/// `[planner]`: the scenario's limits and when to plan again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub min_soc: f64,
    pub safety_margin_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_leg_to_station_s: Option<f64>,
    /// Plan again when a vehicle's SoC falls this far below what the last plan predicted.
    #[serde(default = "default_soc_delta")]
    pub replan_soc_delta: f64,
    /// Plan again at least this often, seconds.
    #[serde(default = "default_replan_period")]
    pub replan_period_s: f64,
    /// Search budget in nodes (default: 64 MiB worth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_nodes: Option<usize>,
    /// Wall time one replan may search, milliseconds: then the best plan
    /// found and its proven bound (default: the node budget alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_ms: Option<f64>,
    /// Seconds ahead within which a replan keeps the last plan's swaps as
    /// they are: a swap leaving this soon is committed (the bridge has
    /// taken it on), so a new plan does not move it at the last moment.
    #[serde(default = "default_commit_horizon")]
    pub commit_horizon_s: f64,
}

/// The longest `planner.time_limit_ms`: ten minutes, far beyond any replan
/// period a fleet in the air can wait for.
pub const MAX_TIME_LIMIT_MS: f64 = 600_000.0;

fn default_soc_delta() -> f64 {
    0.02
}

fn default_replan_period() -> f64 {
    30.0
}

fn default_commit_horizon() -> f64 {
    30.0
}

/// `[bridge]`: the bridge's own MAVLink identity and how it carries out swaps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// Our MAVLink system id; must differ from every vehicle's and station's.
    #[serde(default = "default_bridge_id")]
    pub sysid: u8,
    /// Our MAVLink component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    #[serde(default = "default_bridge_id")]
    pub compid: u8,
    /// A station battery at this charge (%) or more counts as charged.
    #[serde(default = "default_charged_pct")]
    pub charged_pct: u8,
    /// What an airborne UAV is told when a step of its swap fails.
    #[serde(default)]
    pub on_failure: OnFailure,
    /// Limits of each swap step, seconds of vehicle time.
    #[serde(default)]
    pub timeouts: SwapTimeoutsConfig,
    /// HEARTBEAT type the bridge announces itself with: PX4 counts only
    /// a GCS for its data-link check (and refuses to arm without one).
    #[serde(default)]
    pub heartbeat_type: HeartbeatType,
    /// After a swap, set home back to the one before it (DO_SET_HOME):
    /// PX4 moves home to the pad on arming. `false` leaves it there.
    #[serde(default = "default_true")]
    pub restore_home: bool,
    /// Send a UAV the bridge itself sent home or down, with its mission
    /// unfinished, back out once a station it reaches from the ground
    /// with the reserve to spare has a free pad and a pack (or a plan has
    /// a swap for it): take off, swap, resume. `false` leaves it on the
    /// ground for the operator.
    #[serde(default = "default_true")]
    pub relaunch: bool,
    /// Where the bridge keeps its execution state across restarts
    /// (`bridge-state.json`) and, when a link signs, the signing timestamp
    /// reserved ahead (`signing-timestamp`, never to be lowered); a
    /// relative path is relative to the
    /// deployment file's directory ([`BridgeConfig::state_dir_in`]).
    #[serde(default = "default_state_dir")]
    pub state_dir: PathBuf,
    /// What the bridge believes of the telemetry it hears.
    #[serde(default)]
    pub plausibility: PlausibilityConfig,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            sysid: default_bridge_id(),
            compid: default_bridge_id(),
            charged_pct: default_charged_pct(),
            on_failure: OnFailure::default(),
            timeouts: SwapTimeoutsConfig::default(),
            heartbeat_type: HeartbeatType::default(),
            restore_home: true,
            relaunch: true,
            state_dir: default_state_dir(),
            plausibility: PlausibilityConfig::default(),
        }
    }
}

impl BridgeConfig {
    /// `state_dir` resolved for the deployment file at `deployment_file`:
    /// an absolute path as it is, a relative one joined to the file's
    /// directory (so the state stays with its site, whatever the working
    /// directory of the bridge).
    pub fn state_dir_in(&self, deployment_file: &Path) -> PathBuf {
        if self.state_dir.is_absolute() {
            return self.state_dir.clone();
        }
        let base = deployment_file.parent().unwrap_or_else(|| Path::new(""));
        base.join(&self.state_dir)
    }
}

fn default_true() -> bool {
    true
}

/// "bridge-state": next to the deployment file.
fn default_state_dir() -> PathBuf {
    PathBuf::from("bridge-state")
}

/// `bridge.heartbeat_type`: who the bridge says it is in its HEARTBEAT.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum HeartbeatType {
    /// MAV_TYPE_GCS (6): the only type PX4's data-link check counts.
    #[default]
    Gcs,
    /// MAV_TYPE_ONBOARD_CONTROLLER (18): for a bridge beside a real GCS.
    Onboard,
}

impl HeartbeatType {
    /// The MAV_TYPE number.
    pub fn mav_type(self) -> u8 {
        match self {
            HeartbeatType::Gcs => 6,
            HeartbeatType::Onboard => 18,
        }
    }
}

impl TryFrom<String> for HeartbeatType {
    type Error = String;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        match s.as_str() {
            "gcs" => Ok(HeartbeatType::Gcs),
            "onboard" => Ok(HeartbeatType::Onboard),
            _ => Err(format!(
                "bridge.heartbeat_type: expected \"gcs\" or \"onboard\", got {s:?}"
            )),
        }
    }
}

impl From<HeartbeatType> for String {
    fn from(t: HeartbeatType) -> String {
        match t {
            HeartbeatType::Gcs => "gcs".into(),
            HeartbeatType::Onboard => "onboard".into(),
        }
    }
}

fn default_bridge_id() -> u8 {
    191
}

fn default_charged_pct() -> u8 {
    95
}

/// The safe action after a failed swap step while the UAV is in the air
/// (on the ground it always stays there, disarmed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnFailure {
    /// Return to launch (NAV_RETURN_TO_LAUNCH): home is the one place
    /// known to be clear.
    #[default]
    Rtl,
    /// Land where it is (NAV_LAND): for sites where RTL would cross others.
    Land,
    /// Hold position (AUTO.LOITER) for the operator to take over.
    Hold,
}

/// `[bridge.timeouts]`: how long each swap step may take before its
/// failure path runs, seconds of vehicle time (divided by the bridge's
/// `--time-scale` against a faster-than-real simulator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwapTimeoutsConfig {
    /// From leaving Pk to being over the pad.
    pub reposition_s: f64,
    /// From NAV_LAND to landed and disarmed.
    pub land_s: f64,
    /// Added to the station's swap time for the swap itself.
    pub swap_extra_s: f64,
    /// From the swap to armed in mission mode (mission check, re-upload, start).
    pub resume_s: f64,
    /// From MISSION_START to reaching Pk again.
    pub back_s: f64,
}

impl Default for SwapTimeoutsConfig {
    fn default() -> Self {
        SwapTimeoutsConfig {
            reposition_s: 300.0,
            land_s: 120.0,
            swap_extra_s: 120.0,
            resume_s: 60.0,
            back_s: 300.0,
        }
    }
}

/// `[[vehicle]]`: a UAV's MAVLink identity and performance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub sysid: u8,
    /// How the bridge reaches it (e.g. `udpin:127.0.0.1:14540`, where PX4
    /// SITL instance 0 sends from boot).
    pub endpoint: String,
    pub speed_mps: f64,
    pub max_flight_time_s: f64,
    /// Climb rate, m/s (FORMAT.md's `climb_mps`); give both rates or
    /// neither: the planner's fallback when the vehicle does not report
    /// its PX4 rates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub climb_mps: Option<f64>,
    /// Descent rate, m/s; with `climb_mps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub descent_mps: Option<f64>,
    /// RTL return altitude above home, metres (PX4's RTL_RETURN_ALT, used
    /// until the vehicle reports its own).
    #[serde(default = "default_rtl_return_alt")]
    pub rtl_return_alt_m: f64,
    /// `udpout` only: the local address to send from (the radio's
    /// interface); default loopback, so that a link reaches off this
    /// machine only when told to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bind: Option<String>,
    /// `udpin` only: the one `IP:PORT` frames are accepted from; default
    /// the first address a frame of this system (signed, if signing is on)
    /// arrives from. Frames from any other are dropped and counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peer: Option<String>,
    /// MAVLink 2 signing of this link ([`LinkSigningConfig`]); off by
    /// default, which over a radio lets anyone in range command it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signing: Option<LinkSigningConfig>,
}

fn default_rtl_return_alt() -> f64 {
    RTL_RETURN_ALT_M
}

impl VehicleConfig {
    /// The configured vertical rates, if both are given.
    pub fn vertical(&self) -> Option<VerticalRates> {
        Some(VerticalRates {
            climb_mps: self.climb_mps?,
            descent_mps: self.descent_mps?,
        })
    }
}

/// `[[station]]`: a Droneport station's identity, pad and swap time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    pub sysid: u8,
    pub endpoint: String,
    /// Pad position `[lat_deg, lon_deg, alt_m above origin]`.
    pub position: [f64; 3],
    pub swap_time_s: f64,
    /// `udpout` only: the local address to send from (the radio's
    /// interface); default loopback, so that a link reaches off this
    /// machine only when told to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bind: Option<String>,
    /// `udpin` only: the one `IP:PORT` frames are accepted from; default
    /// the first address a frame of this system (signed, if signing is on)
    /// arrives from. Frames from any other are dropped and counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peer: Option<String>,
    /// MAVLink 2 signing of this link ([`LinkSigningConfig`]); off by
    /// default, which over a radio lets anyone in range command it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signing: Option<LinkSigningConfig>,
}

/// Why a deployment file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DeploymentError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Not TOML, or not the shape of a deployment.
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    /// Fields hold values that cannot be used: all of them, one a line.
    #[error("{}", problem_lines(path, problems))]
    Invalid {
        path: PathBuf,
        problems: Vec<Problem>,
    },
}

/// One field of a deployment that cannot be used, and what it should hold.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct Problem {
    /// Where, as in the file: `vehicle[2].endpoint`.
    pub field: String,
    /// What was expected and what was found.
    pub message: String,
}

fn problem_lines(path: &Path, problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| format!("{}: {p}", path.display()))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Baud rates termios can set (`serial:PATH:BAUD`); the bridge opens
/// serial links with these, so the model refuses the others up front.
pub const BAUD_RATES: &[u32] = &[
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
    1000000, 1500000, 2000000, 3000000,
];

/// What two links must not share: the same scheme and address, or the
/// same serial device (whatever its baud rate).
#[derive(Debug, Clone, PartialEq, Eq)]
enum LinkKey {
    Net {
        scheme: String,
        host: String,
        port: u16,
    },
    Serial(String),
}

impl LinkKey {
    /// Whether two links would fight over one socket or device: equal
    /// keys, or two `udpin` binds on one port where one is a wildcard.
    fn clashes(&self, other: &LinkKey) -> bool {
        let wildcard = |h: &str| matches!(h, "0.0.0.0" | "::" | "[::]");
        match (self, other) {
            (
                LinkKey::Net {
                    scheme: a,
                    host: ha,
                    port: pa,
                },
                LinkKey::Net {
                    scheme: b,
                    host: hb,
                    port: pb,
                },
            ) if a == "udpin" && b == "udpin" && pa == pb => {
                ha == hb || wildcard(ha) || wildcard(hb)
            }
            _ => self == other,
        }
    }
}

/// Checks an endpoint as the bridge reads it (`udpin:`, `udpout:`,
/// `tcpout:` HOST:PORT, `serial:PATH:BAUD`, MAVSDK's `//` allowed),
/// short of resolving the host, which only the bridge's machine can.
fn endpoint_key(s: &str) -> Result<LinkKey, String> {
    const FORMS: &str =
        "expected udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:PATH:BAUD";
    let t = s.trim();
    let Some((scheme, rest)) = t.split_once(':') else {
        return Err(format!("{FORMS}, got {s:?}"));
    };
    let rest = rest.strip_prefix("//").unwrap_or(rest);
    match scheme {
        "udpin" | "udpout" | "tcpout" => {
            let Some((host, port)) = rest.rsplit_once(':') else {
                return Err(format!("expected {scheme}:HOST:PORT, got {s:?}"));
            };
            if host.is_empty() {
                return Err(format!("expected {scheme}:HOST:PORT, got no host in {s:?}"));
            }
            match port.parse::<u16>() {
                Ok(p) if p > 0 => Ok(LinkKey::Net {
                    scheme: scheme.to_string(),
                    host: host.to_ascii_lowercase(),
                    port: p,
                }),
                _ => Err(format!(
                    "expected a port in 1..=65535, got {port:?} in {s:?}"
                )),
            }
        }
        "serial" => {
            let Some((path, baud)) = rest.rsplit_once(':') else {
                return Err(format!("expected serial:PATH:BAUD, got {s:?}"));
            };
            if path.is_empty() {
                return Err(format!(
                    "expected serial:PATH:BAUD, got no device path in {s:?}"
                ));
            }
            match baud.parse::<u32>() {
                Ok(b) if BAUD_RATES.contains(&b) => Ok(LinkKey::Serial(path.to_string())),
                _ => Err(format!(
                    "expected a baud rate, one of {BAUD_RATES:?}, got {baud:?} in {s:?}"
                )),
            }
        }
        _ => Err(format!("{FORMS}, got {s:?}")),
    }
}

/// `bridge.state_dir` must name a directory the bridge can own: not empty,
/// no NUL byte (no file system takes one), not a bare root.
fn check_state_dir(p: &Path) -> Result<(), String> {
    let s = p.as_os_str();
    if s.is_empty() {
        return Err("expected a directory path, got \"\"".into());
    }
    if s.as_encoded_bytes().contains(&0) {
        return Err(format!("expected a path without NUL bytes, got {p:?}"));
    }
    if p.parent().is_none() {
        return Err(format!(
            "expected a directory of its own, got the root {p:?}"
        ));
    }
    Ok(())
}

/// Collects every problem of a deployment instead of stopping at the first.
#[derive(Default)]
struct Checker {
    problems: Vec<Problem>,
}

impl Checker {
    fn push(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            field: field.into(),
            message: message.into(),
        });
    }

    /// `ok(v)` must hold; `expected` says what it is in words.
    fn number(&mut self, field: impl Into<String>, v: f64, expected: &str, ok: bool) {
        if !(v.is_finite() && ok) {
            self.push(field, format!("expected {expected}, got {v}"));
        }
    }

    /// `bind` only on `udpout` (an IP address), `peer` only on `udpin`
    /// (an `IP:PORT`): elsewhere the endpoint itself fixes both ends.
    fn link_binding(
        &mut self,
        f: &dyn Fn(&str) -> String,
        endpoint: &str,
        bind: Option<&str>,
        peer: Option<&str>,
    ) {
        let scheme = endpoint.trim().split_once(':').map(|(s, _)| s);
        if let Some(b) = bind {
            if scheme != Some("udpout") {
                self.push(
                    f("bind"),
                    "expected only on a udpout link (udpin binds its endpoint's address; \
                     tcpout and serial have no local address to choose)",
                );
            } else if b.parse::<std::net::IpAddr>().is_err() {
                self.push(f("bind"), format!("expected an IP address, got {b:?}"));
            }
        }
        if let Some(p) = peer {
            if scheme != Some("udpin") {
                self.push(
                    f("peer"),
                    "expected only on a udpin link (udpout, tcpout and serial reach \
                     the peer their endpoint names)",
                );
            } else if p.parse::<std::net::SocketAddr>().is_err() {
                self.push(f("peer"), format!("expected IP:PORT, got {p:?}"));
            }
        }
    }

    fn positive(&mut self, field: impl Into<String>, v: f64) {
        self.number(field, v, "a finite number > 0", v > 0.0);
    }

    fn lat_lon(&mut self, field: &str, lat: f64, lon: f64) {
        self.number(
            format!("{field}[0]"),
            lat,
            "a latitude in -90..=90 degrees",
            (-90.0..=90.0).contains(&lat),
        );
        self.number(
            format!("{field}[1]"),
            lon,
            "a longitude in -180..=180 degrees",
            (-180.0..=180.0).contains(&lon),
        );
    }
}

impl Deployment {
    /// Read and check a deployment file.
    pub fn load(path: &Path) -> Result<Deployment, DeploymentError> {
        let text = std::fs::read_to_string(path).map_err(|source| DeploymentError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Deployment::from_toml(&text, path)
    }

    /// Parse and check deployment TOML text; `path` names the file in
    /// error messages, and relative `signing.key_file`s are read next to
    /// it (every key file is read and checked here).
    pub fn from_toml(text: &str, path: &Path) -> Result<Deployment, DeploymentError> {
        let d: Deployment = toml::from_str(text).map_err(|e| DeploymentError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let mut problems = d.validate().err().unwrap_or_default();
        problems.extend(d.key_problems(path));
        if !problems.is_empty() {
            return Err(DeploymentError::Invalid {
                path: path.to_path_buf(),
                problems,
            });
        }
        Ok(d)
    }

    /// Every link's `signing`, with its field prefix (`vehicle[0]`), in
    /// file order.
    pub fn signed_links(&self) -> Vec<(String, u8, &LinkSigningConfig)> {
        let vehicles = self
            .vehicles
            .iter()
            .enumerate()
            .filter_map(|(i, v)| Some((format!("vehicle[{i}]"), v.sysid, v.signing.as_ref()?)));
        let stations = self
            .stations
            .iter()
            .enumerate()
            .filter_map(|(j, s)| Some((format!("station[{j}]"), s.sysid, s.signing.as_ref()?)));
        vehicles.chain(stations).collect()
    }

    /// The key file of every signed link read as the bridge will read it
    /// (relative to the deployment file at `path`): each one that cannot
    /// be used is a problem of its `signing.key_file`.
    fn key_problems(&self, path: &Path) -> Vec<Problem> {
        self.signed_links()
            .into_iter()
            .filter_map(|(field, _, s)| {
                let e = read_key_file(&s.key_file_in(path)).err()?;
                Some(Problem {
                    field: format!("{field}.signing.key_file"),
                    message: e.to_string(),
                })
            })
            .collect()
    }

    /// Every problem of the deployment at once, in file order, so one
    /// edit fixes them all; nothing flies on a deployment with any.
    pub fn validate(&self) -> Result<(), Vec<Problem>> {
        let mut c = Checker::default();
        let [lat, lon, alt] = self.origin;
        c.lat_lon("origin", lat, lon);
        c.number("origin[2]", alt, "a finite altitude, metres", true);
        if let Err(e) = shared_types::ipc::ServiceNames::new(&self.ipc.prefix) {
            c.push("ipc.prefix", e.to_string());
        }

        let p = &self.planner;
        c.number(
            "planner.min_soc",
            p.min_soc,
            "a fraction in (0, 1)",
            p.min_soc > 0.0 && p.min_soc < 1.0,
        );
        c.number(
            "planner.safety_margin_s",
            p.safety_margin_s,
            "seconds >= 0",
            p.safety_margin_s >= 0.0,
        );
        if let Some(v) = p.max_leg_to_station_s {
            c.positive("planner.max_leg_to_station_s", v);
        }
        c.number(
            "planner.replan_soc_delta",
            p.replan_soc_delta,
            "a fraction in [0, 1)",
            (0.0..1.0).contains(&p.replan_soc_delta),
        );
        c.positive("planner.replan_period_s", p.replan_period_s);
        if p.max_nodes == Some(0) {
            c.push("planner.max_nodes", "expected a search budget >= 1, got 0");
        }
        if let Some(v) = p.time_limit_ms {
            c.number(
                "planner.time_limit_ms",
                v,
                "milliseconds in [1, 600000]",
                (1.0..=MAX_TIME_LIMIT_MS).contains(&v),
            );
        }
        c.number(
            "planner.commit_horizon_s",
            p.commit_horizon_s,
            "seconds >= 0",
            p.commit_horizon_s >= 0.0,
        );

        let b = &self.bridge;
        if !(1..=100).contains(&b.charged_pct) {
            c.push(
                "bridge.charged_pct",
                format!("expected a percentage 1..=100, got {}", b.charged_pct),
            );
        }
        let t = &b.timeouts;
        for (name, v) in [
            ("reposition_s", t.reposition_s),
            ("land_s", t.land_s),
            ("swap_extra_s", t.swap_extra_s),
            ("resume_s", t.resume_s),
            ("back_s", t.back_s),
        ] {
            c.number(format!("bridge.timeouts.{name}"), v, "seconds > 0", v > 0.0);
        }
        if let Err(e) = check_state_dir(&b.state_dir) {
            c.push("bridge.state_dir", e);
        }
        for (field, expected, v) in b.plausibility.problems() {
            c.push(
                format!("bridge.plausibility.{field}"),
                format!("expected {expected}, got {v}"),
            );
        }

        if self.vehicles.is_empty() {
            c.push("vehicle", "expected at least one [[vehicle]], got none");
        }
        if self.stations.is_empty() {
            c.push("station", "expected at least one [[station]], got none");
        }
        let mut ids = vec![("bridge.sysid".to_string(), b.sysid)];
        let mut links: Vec<(String, LinkKey)> = Vec::new();
        let mut endpoint = |c: &mut Checker, field: String, s: &str| match endpoint_key(s) {
            Ok(key) => {
                if let Some((other, _)) = links.iter().find(|(_, k)| k.clashes(&key)) {
                    c.push(
                        field.clone(),
                        format!("expected an endpoint of its own, got {s:?}, as {other} has"),
                    );
                }
                links.push((field, key));
            }
            Err(e) => c.push(field, e),
        };
        for (i, v) in self.vehicles.iter().enumerate() {
            let f = |name: &str| format!("vehicle[{i}].{name}");
            ids.push((f("sysid"), v.sysid));
            endpoint(&mut c, f("endpoint"), &v.endpoint);
            c.link_binding(&f, &v.endpoint, v.bind.as_deref(), v.peer.as_deref());
            c.positive(f("speed_mps"), v.speed_mps);
            c.positive(f("max_flight_time_s"), v.max_flight_time_s);
            match (v.climb_mps, v.descent_mps) {
                (Some(_), None) => c.push(
                    f("descent_mps"),
                    "missing: give climb_mps and descent_mps together",
                ),
                (None, Some(_)) => c.push(
                    f("climb_mps"),
                    "missing: give climb_mps and descent_mps together",
                ),
                _ => {}
            }
            for (name, rate) in [("climb_mps", v.climb_mps), ("descent_mps", v.descent_mps)] {
                if let Some(r) = rate {
                    c.positive(f(name), r);
                }
            }
            c.number(
                f("rtl_return_alt_m"),
                v.rtl_return_alt_m,
                "metres >= 0",
                v.rtl_return_alt_m >= 0.0,
            );
        }
        for (j, s) in self.stations.iter().enumerate() {
            let f = |name: &str| format!("station[{j}].{name}");
            ids.push((f("sysid"), s.sysid));
            endpoint(&mut c, f("endpoint"), &s.endpoint);
            c.link_binding(&f, &s.endpoint, s.bind.as_deref(), s.peer.as_deref());
            let [lat, lon, alt] = s.position;
            c.lat_lon(&f("position"), lat, lon);
            c.number(
                format!("{}[2]", f("position")),
                alt,
                "a finite altitude above the origin, metres",
                true,
            );
            c.positive(f("swap_time_s"), s.swap_time_s);
        }
        for (i, (field, id)) in ids.iter().enumerate() {
            if *id == 0 {
                c.push(
                    field.clone(),
                    "expected a MAVLink system id in 1..=255, got 0",
                );
            } else if let Some((other, _)) = ids[..i].iter().find(|(_, x)| x == id) {
                c.push(
                    field.clone(),
                    format!("expected a system id of its own, got {id}, which is also {other}"),
                );
            }
        }
        if c.problems.is_empty() {
            Ok(())
        } else {
            Err(c.problems)
        }
    }

    /// The deployment that flies a geodetic scenario's fleet: vehicle i
    /// `udpin:127.0.0.1:{vehicle_port + i}` (PX4 SITL's API link sends to
    /// 14540 + i from boot and answers the last sender; so does the
    /// simulator with `--vehicle-remote-port vehicle_port`), station j
    /// `udpout:127.0.0.1:{station_port + j}` (a station answers once
    /// spoken to).
    pub fn for_scenario(
        scn: &Scenario,
        vehicle_port: u16,
        station_port: u16,
    ) -> Option<Deployment> {
        let origin = scn.origin?;
        let enu = EnuFrame::new(origin);
        Some(Deployment {
            name: scn.name.clone(),
            origin,
            ipc: IpcConfig::default(),
            bridge: BridgeConfig::default(),
            planner: PlannerConfig {
                min_soc: scn.min_soc,
                safety_margin_s: scn.safety_margin_s,
                max_leg_to_station_s: scn.max_leg_to_station_s,
                replan_soc_delta: default_soc_delta(),
                replan_period_s: default_replan_period(),
                max_nodes: None,
                time_limit_ms: None,
                commit_horizon_s: default_commit_horizon(),
            },
            vehicles: scn
                .uavs
                .iter()
                .enumerate()
                .map(|(i, u)| VehicleConfig {
                    sysid: u.id,
                    endpoint: format!("udpin:127.0.0.1:{}", vehicle_port as usize + i),
                    speed_mps: u.speed_mps,
                    max_flight_time_s: u.max_flight_time_s,
                    climb_mps: u.vertical.map(|r| r.climb_mps),
                    descent_mps: u.vertical.map(|r| r.descent_mps),
                    rtl_return_alt_m: u.rtl_return_alt_m,
                    bind: None,
                    peer: None,
                    signing: None,
                })
                .collect(),
            stations: scn
                .stations
                .iter()
                .enumerate()
                .map(|(j, s)| StationConfig {
                    sysid: s.id,
                    endpoint: format!("udpout:127.0.0.1:{}", station_port as usize + j),
                    position: enu.to_geodetic(&s.position),
                    swap_time_s: s.swap_time_s,
                    bind: None,
                    peer: None,
                    signing: None,
                })
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "t"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[vehicle]]
sysid = 1
endpoint = "udpout:127.0.0.1:14540"
speed_mps = 5.0
max_flight_time_s = 600.0
[[station]]
sysid = 201
endpoint = "udpout:127.0.0.1:14600"
position = [49.7205, 13.3605, 0.0]
swap_time_s = 60.0
"#;

    fn load(text: &str) -> Result<Deployment, DeploymentError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("deployment.toml");
        std::fs::write(&path, text).unwrap();
        Deployment::load(&path)
    }

    #[test]
    fn state_dir_defaults_next_to_the_file_and_resolves() {
        let d = load(GOOD).unwrap();
        assert_eq!(d.bridge.state_dir, PathBuf::from("bridge-state"));
        let file = Path::new("/site/conf/deployment.toml");
        assert_eq!(
            d.bridge.state_dir_in(file),
            PathBuf::from("/site/conf/bridge-state")
        );
        // A bare file name: relative to the working directory, as the file.
        assert_eq!(
            d.bridge.state_dir_in(Path::new("deployment.toml")),
            PathBuf::from("bridge-state")
        );
        let d = load(&format!("{GOOD}[bridge]\nstate_dir = \"../state\"\n")).unwrap();
        assert_eq!(
            d.bridge.state_dir_in(file),
            PathBuf::from("/site/conf/../state")
        );
        let d = load(&format!(
            "{GOOD}[bridge]\nstate_dir = \"/var/lib/droneport\"\n"
        ))
        .unwrap();
        assert_eq!(
            d.bridge.state_dir_in(file),
            PathBuf::from("/var/lib/droneport")
        );
    }

    #[test]
    fn bridge_section_defaults_and_overrides() {
        let d = load(GOOD).unwrap();
        assert_eq!(d.bridge, BridgeConfig::default());
        assert_eq!((d.bridge.sysid, d.bridge.compid), (191, 191));
        assert_eq!(d.bridge.on_failure, OnFailure::Rtl);
        assert_eq!(d.bridge.heartbeat_type, HeartbeatType::Gcs);
        assert_eq!(d.bridge.heartbeat_type.mav_type(), 6);
        assert!(d.bridge.restore_home);
        let d = load(&format!(
            "{GOOD}[bridge]\nheartbeat_type = \"onboard\"\nrestore_home = false\n"
        ))
        .unwrap();
        assert_eq!(d.bridge.heartbeat_type, HeartbeatType::Onboard);
        assert_eq!(d.bridge.heartbeat_type.mav_type(), 18);
        assert!(!d.bridge.restore_home);
        let d = load(&format!(
            "{GOOD}[bridge]\nsysid = 250\ncompid = 1\ncharged_pct = 90\non_failure = \"hold\"\n\
             [bridge.timeouts]\nland_s = 30.0\n"
        ))
        .unwrap();
        assert_eq!((d.bridge.sysid, d.bridge.compid), (250, 1));
        assert_eq!(d.bridge.charged_pct, 90);
        assert_eq!(d.bridge.on_failure, OnFailure::Hold);
        assert_eq!(d.bridge.timeouts.land_s, 30.0);
        let d = load(&format!(
            "{GOOD}[bridge.plausibility]\nmax_distance_m = 8000.0\nswap_needs_station = false\n"
        ))
        .unwrap();
        assert_eq!(d.bridge.plausibility.max_distance_m, 8000.0);
        assert!(!d.bridge.plausibility.swap_needs_station);
        assert_eq!(d.bridge.plausibility.max_speed_mps, 40.0, "unset: default");
        let d = load(&format!(
            "{GOOD}[bridge]\nsysid = 250\ncompid = 1\ncharged_pct = 90\non_failure = \"hold\"\n\
             [bridge.timeouts]\nland_s = 30.0\n"
        ))
        .unwrap();
        assert_eq!(
            d.bridge.timeouts.reposition_s,
            SwapTimeoutsConfig::default().reposition_s,
            "unset limits keep their default"
        );
    }

    #[test]
    fn bad_fields_are_named() {
        for (extra, expected) in [
            (
                "[bridge]\nsysid = 1\n",
                "vehicle[0].sysid: expected a system id of its own, got 1, which is also bridge.sysid",
            ),
            (
                "[bridge]\ncharged_pct = 120\n",
                "bridge.charged_pct: expected a percentage 1..=100, got 120",
            ),
            (
                "[bridge.timeouts]\nresume_s = 0.0\n",
                "bridge.timeouts.resume_s: expected seconds > 0, got 0",
            ),
            (
                "[bridge]\non_failure = \"panic\"\n",
                "unknown variant `panic`",
            ),
            ("[bridge]\nsysidd = 3\n", "unknown field `sysidd`"),
            (
                "[bridge.plausibility]\nmax_speed_mps = -4.0\n",
                "bridge.plausibility.max_speed_mps: expected m/s > 0, got -4",
            ),
            (
                "[bridge.plausibility]\nmax_alt_m = -600.0\n",
                "bridge.plausibility.max_alt_m: expected metres above min_alt_m, got -600",
            ),
            (
                "[bridge.plausibility]\nmax_distance = 3.0\n",
                "unknown field `max_distance`",
            ),
            (
                "[bridge]\nheartbeat_type = \"quadrotor\"\n",
                "bridge.heartbeat_type: expected \"gcs\" or \"onboard\", got \"quadrotor\"",
            ),
            ("[ipc]\nprefix = \"a b\"\n", "ipc.prefix"),
        ] {
            let e = load(&format!("{GOOD}{extra}")).unwrap_err().to_string();
            assert!(
                e.contains("deployment.toml") && e.contains(expected),
                "{extra:?}: {e}"
            );
        }
        for (from, to, expected) in [
            (
                "speed_mps = 5.0",
                "speed_mps = 0.0",
                "vehicle[0].speed_mps: expected a finite number > 0, got 0",
            ),
            (
                "swap_time_s = 60.0",
                "swap_time_s = -1.0",
                "station[0].swap_time_s",
            ),
            (
                "sysid = 201",
                "sysid = 1",
                "station[0].sysid: expected a system id of its own, got 1, which is also vehicle[0].sysid",
            ),
            (
                "sysid = 201",
                "sysid = 0",
                "station[0].sysid: expected a MAVLink system id",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = 2.0",
                "vehicle[0].descent_mps: missing: give climb_mps and descent_mps together",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\ndescent_mps = 2.0",
                "vehicle[0].climb_mps: missing",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = 0.0\ndescent_mps = 1.0",
                "vehicle[0].climb_mps: expected a finite number > 0, got 0",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = 1.0\ndescent_mps = nan",
                "vehicle[0].descent_mps: expected a finite number > 0, got NaN",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nclimb_mps = inf\ndescent_mps = 1.0",
                "vehicle[0].climb_mps: expected a finite number > 0, got inf",
            ),
            (
                "max_flight_time_s = 600.0",
                "max_flight_time_s = 600.0\nrtl_return_alt_m = -1.0",
                "vehicle[0].rtl_return_alt_m: expected metres >= 0, got -1",
            ),
        ] {
            let e = load(&GOOD.replace(from, to)).unwrap_err().to_string();
            assert!(e.contains(expected), "{to}: {e}");
        }
        let e = load("not toml [").unwrap_err().to_string();
        assert!(e.contains("deployment.toml"), "{e}");
    }

    #[test]
    fn a_time_limit_is_read_and_optional() {
        assert_eq!(load(GOOD).unwrap().planner.time_limit_ms, None);
        let d = load(&GOOD.replace(
            "safety_margin_s = 30.0",
            "safety_margin_s = 30.0\ntime_limit_ms = 250",
        ))
        .unwrap();
        assert_eq!(d.planner.time_limit_ms, Some(250.0));
        let e = load(&GOOD.replace(
            "safety_margin_s = 30.0",
            "safety_margin_s = 30.0\ntime_limit_ms = 0.0",
        ))
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("deployment.toml") && e.contains("planner.time_limit_ms"),
            "{e}"
        );
    }

    /// `GOOD` with `from` replaced by `to`: its problems, one a line.
    fn problems(from: &str, to: &str) -> Vec<String> {
        assert!(GOOD.contains(from), "{from:?} is not in GOOD");
        match load(&GOOD.replacen(from, to, 1)) {
            Err(DeploymentError::Invalid { problems, .. }) => {
                problems.iter().map(ToString::to_string).collect()
            }
            other => panic!("{to:?}: expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn each_rule_names_its_field_and_what_was_expected() {
        let soc = "min_soc = 0.2";
        let margin = "safety_margin_s = 30.0";
        let ft = "max_flight_time_s = 600.0";
        let vep = "endpoint = \"udpout:127.0.0.1:14540\"";
        let sep = "endpoint = \"udpout:127.0.0.1:14600\"";
        for (from, to, expected) in [
            (
                soc,
                "min_soc = nan",
                "planner.min_soc: expected a fraction in (0, 1), got NaN",
            ),
            (
                soc,
                "min_soc = 0.0",
                "planner.min_soc: expected a fraction in (0, 1), got 0",
            ),
            (
                soc,
                "min_soc = 1.0",
                "planner.min_soc: expected a fraction in (0, 1), got 1",
            ),
            (
                margin,
                "safety_margin_s = -1.0",
                "planner.safety_margin_s: expected seconds >= 0, got -1",
            ),
            (
                margin,
                "safety_margin_s = inf",
                "planner.safety_margin_s: expected seconds >= 0, got inf",
            ),
            (
                margin,
                "safety_margin_s = 1.0\nmax_leg_to_station_s = 0.0",
                "planner.max_leg_to_station_s: expected a finite number > 0, got 0",
            ),
            (
                margin,
                "safety_margin_s = 1.0\nreplan_soc_delta = 1.0",
                "planner.replan_soc_delta: expected a fraction in [0, 1), got 1",
            ),
            (
                margin,
                "safety_margin_s = 1.0\nreplan_soc_delta = -0.1",
                "planner.replan_soc_delta: expected a fraction in [0, 1), got -0.1",
            ),
            (
                margin,
                "safety_margin_s = 1.0\nreplan_period_s = inf",
                "planner.replan_period_s: expected a finite number > 0, got inf",
            ),
            (
                margin,
                "safety_margin_s = 1.0\nreplan_period_s = 0.0",
                "planner.replan_period_s: expected a finite number > 0, got 0",
            ),
            (
                margin,
                "safety_margin_s = 1.0\nmax_nodes = 0",
                "planner.max_nodes: expected a search budget >= 1, got 0",
            ),
            (
                margin,
                "safety_margin_s = 1.0\ntime_limit_ms = nan",
                "planner.time_limit_ms: expected milliseconds in [1, 600000], got NaN",
            ),
            (
                margin,
                "safety_margin_s = 1.0\ntime_limit_ms = 0.5",
                "planner.time_limit_ms: expected milliseconds in [1, 600000], got 0.5",
            ),
            (
                margin,
                "safety_margin_s = 1.0\ntime_limit_ms = inf",
                "planner.time_limit_ms: expected milliseconds in [1, 600000], got inf",
            ),
            (
                margin,
                "safety_margin_s = 1.0\ntime_limit_ms = 600001.0",
                "planner.time_limit_ms: expected milliseconds in [1, 600000], got 600001",
            ),
            (
                margin,
                "safety_margin_s = 1.0\ncommit_horizon_s = -1.0",
                "planner.commit_horizon_s: expected seconds >= 0, got -1",
            ),
            (
                margin,
                "safety_margin_s = 1.0\ncommit_horizon_s = nan",
                "planner.commit_horizon_s: expected seconds >= 0, got NaN",
            ),
            (
                "origin = [49.72, 13.36, 0.0]",
                "origin = [91.0, 13.36, 0.0]",
                "origin[0]: expected a latitude in -90..=90 degrees, got 91",
            ),
            (
                "origin = [49.72, 13.36, 0.0]",
                "origin = [49.72, nan, 0.0]",
                "origin[1]: expected a longitude in -180..=180 degrees, got NaN",
            ),
            (
                "origin = [49.72, 13.36, 0.0]",
                "origin = [49.72, 13.36, inf]",
                "origin[2]: expected a finite altitude",
            ),
            (
                "position = [49.7205, 13.3605, 0.0]",
                "position = [49.7205, 181.0, 0.0]",
                "station[0].position[1]: expected a longitude",
            ),
            (
                "swap_time_s = 60.0",
                "swap_time_s = 0.0",
                "station[0].swap_time_s: expected a finite number > 0, got 0",
            ),
            (
                ft,
                "max_flight_time_s = inf",
                "vehicle[0].max_flight_time_s: expected a finite number > 0, got inf",
            ),
            (
                ft,
                "max_flight_time_s = 600.0\nrtl_return_alt_m = nan",
                "vehicle[0].rtl_return_alt_m: expected metres >= 0, got NaN",
            ),
            (
                vep,
                "endpoint = \"tcpin:127.0.0.1:5760\"",
                "vehicle[0].endpoint: expected udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:PATH:BAUD, got \"tcpin:127.0.0.1:5760\"",
            ),
            (
                vep,
                "endpoint = \"nonsense\"",
                "vehicle[0].endpoint: expected udpin:HOST:PORT",
            ),
            (
                vep,
                "endpoint = \"udpin:127.0.0.1:0\"",
                "vehicle[0].endpoint: expected a port in 1..=65535, got \"0\"",
            ),
            (
                vep,
                "endpoint = \"udpin:127.0.0.1:70000\"",
                "vehicle[0].endpoint: expected a port in 1..=65535, got \"70000\"",
            ),
            (
                vep,
                "endpoint = \"tcpout:127.0.0.1\"",
                "vehicle[0].endpoint: expected tcpout:HOST:PORT",
            ),
            (
                vep,
                "endpoint = \"udpout::14540\"",
                "vehicle[0].endpoint: expected udpout:HOST:PORT, got no host",
            ),
            (
                vep,
                "endpoint = \"serial:/dev/ttyUSB0\"",
                "vehicle[0].endpoint: expected serial:PATH:BAUD",
            ),
            (
                vep,
                "endpoint = \"serial::57600\"",
                "vehicle[0].endpoint: expected serial:PATH:BAUD, got no device path",
            ),
            (
                vep,
                "endpoint = \"serial:/dev/ttyUSB0:57601\"",
                "vehicle[0].endpoint: expected a baud rate",
            ),
            (
                sep,
                "endpoint = \"udpout:127.0.0.1:14540\"",
                "station[0].endpoint: expected an endpoint of its own, got \"udpout:127.0.0.1:14540\", as vehicle[0].endpoint has",
            ),
            (
                sep,
                "endpoint = \"udpout://127.0.0.1:14540\"",
                "station[0].endpoint: expected an endpoint of its own",
            ),
            (
                "[planner]",
                "[bridge]\ncharged_pct = 0\n[planner]",
                "bridge.charged_pct: expected a percentage 1..=100, got 0",
            ),
            (
                "[planner]",
                "[bridge]\nsysid = 0\n[planner]",
                "bridge.sysid: expected a MAVLink system id in 1..=255, got 0",
            ),
            (
                "[planner]",
                "[bridge.timeouts]\nback_s = inf\n[planner]",
                "bridge.timeouts.back_s: expected seconds > 0, got inf",
            ),
            (
                "[planner]",
                "[bridge]\nstate_dir = \"\"\n[planner]",
                "bridge.state_dir: expected a directory path, got \"\"",
            ),
            (
                "[planner]",
                "[bridge]\nstate_dir = \"/\"\n[planner]",
                "bridge.state_dir: expected a directory of its own, got the root \"/\"",
            ),
            (
                "[planner]",
                "[bridge]\nstate_dir = \"a\\u0000b\"\n[planner]",
                "bridge.state_dir: expected a path without NUL bytes",
            ),
        ] {
            let got = problems(from, to);
            assert!(
                got.len() == 1 && got[0].starts_with(expected),
                "{to:?}: expected one problem {expected:?}, got {got:#?}"
            );
        }
        // Two udpin binds of one port clash when one is a wildcard;
        // different addresses or directions do not.
        let two = |a: &str, b: &str| {
            let text = GOOD
                .replace(vep, &format!("endpoint = \"{a}\""))
                .replace(sep, &format!("endpoint = \"{b}\""));
            load(&text).map(|_| ()).map_err(|e| e.to_string())
        };
        assert!(two("udpin:0.0.0.0:14550", "udpin://127.0.0.1:14550").is_err());
        assert!(two("serial:/dev/ttyACM0:57600", "serial:/dev/ttyACM0:115200").is_err());
        for (a, b) in [
            ("udpin:127.0.0.1:14550", "udpin:192.168.1.5:14550"),
            ("udpin:127.0.0.1:14550", "udpout:127.0.0.1:14550"),
            ("tcpout:[::1]:5760", "udpout://sim.local:14600"),
            (
                "serial:/dev/serial/by-id/usb-PX4:1-if00:921600",
                "serial:/dev/ttyUSB0:57600",
            ),
        ] {
            assert_eq!(two(a, b), Ok(()), "{a} and {b}");
        }
    }

    #[test]
    fn no_vehicle_or_station_is_a_problem() {
        let mut d = load(GOOD).unwrap();
        d.vehicles.clear();
        d.stations.clear();
        let got: Vec<String> = d
            .validate()
            .unwrap_err()
            .iter()
            .map(ToString::to_string)
            .collect();
        assert_eq!(
            got,
            [
                "vehicle: expected at least one [[vehicle]], got none",
                "station: expected at least one [[station]], got none"
            ]
        );
        let start = GOOD.find("[[vehicle]]").unwrap();
        let e = load(&GOOD[..start]).unwrap_err().to_string();
        assert!(
            e.contains("deployment.toml: vehicle: expected at least one"),
            "{e}"
        );
    }

    #[test]
    fn every_problem_is_reported_at_once_one_a_line() {
        let text = GOOD
            .replace("min_soc = 0.2", "min_soc = nan\nreplan_period_s = inf")
            .replace("sysid = 201", "sysid = 1")
            .replace("udpout:127.0.0.1:14600", "udpout:127.0.0.1:99999")
            .replace("speed_mps = 5.0", "speed_mps = -5.0");
        let e = load(&text).unwrap_err();
        let DeploymentError::Invalid { problems, .. } = &e else {
            panic!("expected Invalid, got {e:?}");
        };
        let fields: Vec<&str> = problems.iter().map(|p| p.field.as_str()).collect();
        assert_eq!(
            fields,
            [
                "planner.min_soc",
                "planner.replan_period_s",
                "vehicle[0].speed_mps",
                "station[0].endpoint",
                "station[0].sysid",
            ]
        );
        let shown = e.to_string();
        let lines: Vec<&str> = shown.lines().collect();
        assert_eq!(lines.len(), 5, "{shown}");
        assert!(
            lines
                .iter()
                .all(|l| l.contains("deployment.toml: ") && l.contains("expected")),
            "{shown}"
        );
        assert!(
            lines[4].ends_with("got 1, which is also vehicle[0].sysid"),
            "{shown}"
        );
    }

    #[test]
    fn vertical_rates_and_rtl_altitude_default_and_round_trip() {
        let d = load(GOOD).unwrap();
        let v = &d.vehicles[0];
        assert_eq!(
            (v.climb_mps, v.descent_mps, v.vertical()),
            (None, None, None)
        );
        assert_eq!(v.rtl_return_alt_m, 60.0, "PX4's default");
        let text = GOOD.replace(
            "max_flight_time_s = 600.0",
            "max_flight_time_s = 600.0\nclimb_mps = 3.0\ndescent_mps = 1.5\nrtl_return_alt_m = 0.0",
        );
        let d = load(&text).unwrap();
        let v = &d.vehicles[0];
        assert_eq!(
            v.vertical(),
            Some(VerticalRates {
                climb_mps: 3.0,
                descent_mps: 1.5
            })
        );
        assert_eq!(v.rtl_return_alt_m, 0.0);
        // Written and read again: the same deployment.
        let again = load(&toml::to_string(&d).unwrap()).unwrap();
        assert_eq!(again, d);
        let flat = load(&toml::to_string(&load(GOOD).unwrap()).unwrap()).unwrap();
        assert_eq!(flat.vehicles[0].vertical(), None);
    }

    #[test]
    fn for_scenario_copies_vertical_rates_and_rtl_altitude() {
        let text = r#"
frame = "geodetic"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[uav]]
id = 1
position = [49.72, 13.36, 0.0]
speed_mps = 5.0
max_flight_time_s = 600.0
soc = 1.0
waypoints = [[49.721, 13.36, 20.0]]
climb_mps = 2.5
descent_mps = 1.25
rtl_return_alt_m = 35.0
[[uav]]
id = 2
position = [49.72, 13.361, 0.0]
speed_mps = 5.0
max_flight_time_s = 600.0
soc = 1.0
waypoints = [[49.721, 13.361, 20.0]]
[[station]]
id = 201
position = [49.7205, 13.3605, 0.0]
batteries = 2
swap_time_s = 60.0
"#;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, text).unwrap();
        let scn = crate::scenario::load(&path).unwrap();
        let d = Deployment::for_scenario(&scn, 14540, 14600).unwrap();
        let (a, b) = (&d.vehicles[0], &d.vehicles[1]);
        // PX4's API link: the bridge binds 14540 + i; stations are spoken to.
        assert_eq!(a.endpoint, "udpin:127.0.0.1:14540");
        assert_eq!(b.endpoint, "udpin:127.0.0.1:14541");
        assert_eq!((a.climb_mps, a.descent_mps), (Some(2.5), Some(1.25)));
        assert_eq!(a.rtl_return_alt_m, 35.0);
        assert_eq!((b.vertical(), b.rtl_return_alt_m), (None, 60.0));
        let out = dir.path().join("deployment.toml");
        std::fs::write(&out, toml::to_string(&d).unwrap()).unwrap();
        assert_eq!(Deployment::load(&out).unwrap(), d);
    }
}

#[cfg(test)]
mod link_tests;

//! Service names: `<prefix>v<CONTRACT_VERSION>/<service>`.

use core::fmt;

use iceoryx2::prelude::ServiceName;

use super::CONTRACT_VERSION;

/// Prefix used when the deployment configures none.
pub const DEFAULT_PREFIX: &str = "droneport/";

/// Why a prefix was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PrefixError {
    /// The prefix is the empty string.
    #[error("service prefix is empty (use e.g. \"{DEFAULT_PREFIX}\")")]
    Empty,
    /// The prefix does not end with '/', so names would run into it.
    #[error("service prefix {0:?} must end with '/'")]
    NoTrailingSlash(String),
    /// The prefix starts with '/' or contains "//".
    #[error("service prefix {0:?} has an empty path segment")]
    EmptySegment(String),
    /// A character outside `[A-Za-z0-9_.-/]`.
    #[error(
        "service prefix {prefix:?} has {ch:?} at byte {index}; allowed are ASCII letters, digits, '_', '-', '.', '/'"
    )]
    InvalidChar {
        prefix: String,
        ch: char,
        index: usize,
    },
    /// The longest service name would exceed iceoryx2's limit.
    #[error(
        "service prefix {prefix:?} is too long: names would have {len} bytes, iceoryx2 allows {max}"
    )]
    TooLong {
        prefix: String,
        len: usize,
        max: usize,
    },
}

/// Every service name of the contract, built once from a prefix so that
/// all processes of a deployment derive the same names the same way.
///
/// Each pub-sub service has an event service of the same name for
/// wake-ups: iceoryx2 keys services by (name, messaging pattern), so the
/// two do not collide.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
    vehicle_state: ServiceName,
    station_state: ServiceName,
    mission: ServiceName,
    plan: ServiceName,
    swap_status: ServiceName,
}

/// Last path segment of each service, after `<prefix>v3/`.
const LEAVES: [&str; 5] = [
    "vehicle_state",
    "station_state",
    "mission",
    "plan",
    "swap_status",
];

impl ServiceNames {
    /// Names under `prefix`, which must be non-empty, end with '/', have
    /// no empty segment and use only `[A-Za-z0-9_.-/]` (a subset of what
    /// iceoryx2 accepts that is also safe in file names and shells).
    pub fn new(prefix: &str) -> Result<Self, PrefixError> {
        validate_prefix(prefix)?;
        let make = |leaf: &str| -> Result<ServiceName, PrefixError> {
            let name = format!("{prefix}v{CONTRACT_VERSION}/{leaf}");
            ServiceName::new(&name).map_err(|_| PrefixError::TooLong {
                prefix: prefix.to_owned(),
                len: name.len(),
                max: ServiceName::max_len(),
            })
        };
        Ok(Self {
            prefix: prefix.to_owned(),
            vehicle_state: make(LEAVES[0])?,
            station_state: make(LEAVES[1])?,
            mission: make(LEAVES[2])?,
            plan: make(LEAVES[3])?,
            swap_status: make(LEAVES[4])?,
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Pub-sub `VehicleState` and its event service.
    pub fn vehicle_state(&self) -> &ServiceName {
        &self.vehicle_state
    }

    /// Pub-sub `StationState` and its event service.
    pub fn station_state(&self) -> &ServiceName {
        &self.station_state
    }

    /// Pub-sub `[u8]` carrying [`MissionMsg`](super::MissionMsg), and its event service.
    pub fn mission(&self) -> &ServiceName {
        &self.mission
    }

    /// Pub-sub `[u8]` carrying [`PlanMsg`](super::PlanMsg), and its event service.
    pub fn plan(&self) -> &ServiceName {
        &self.plan
    }

    /// Pub-sub [`SwapStatus`](super::SwapStatus) and its event service.
    pub fn swap_status(&self) -> &ServiceName {
        &self.swap_status
    }

    /// All names, in catalogue order.
    pub fn all(&self) -> [&ServiceName; 5] {
        [
            &self.vehicle_state,
            &self.station_state,
            &self.mission,
            &self.plan,
            &self.swap_status,
        ]
    }
}

impl Default for ServiceNames {
    fn default() -> Self {
        Self::new(DEFAULT_PREFIX).expect("the default prefix is valid")
    }
}

impl fmt::Display for ServiceNames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}v{CONTRACT_VERSION}/{{{}}}",
            self.prefix,
            LEAVES.join(",")
        )
    }
}

fn validate_prefix(prefix: &str) -> Result<(), PrefixError> {
    if prefix.is_empty() {
        return Err(PrefixError::Empty);
    }
    if let Some((index, ch)) = prefix
        .char_indices()
        .find(|&(_, c)| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/')))
    {
        return Err(PrefixError::InvalidChar {
            prefix: prefix.to_owned(),
            ch,
            index,
        });
    }
    if !prefix.ends_with('/') {
        return Err(PrefixError::NoTrailingSlash(prefix.to_owned()));
    }
    if prefix.starts_with('/') || prefix.contains("//") {
        return Err(PrefixError::EmptySegment(prefix.to_owned()));
    }
    Ok(())
}

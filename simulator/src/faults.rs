//! Fault injection for the fault tests (`droneport-sim --drain-factor`,
//! `--swap-time-factor`, `--join-at`, `--batteries`): a world that
//! departs from its scenario the way real fleets do, so the planner and
//! the bridge can be tested against a battery that drains faster than
//! configured, a slow station, a UAV that appears mid-mission or a
//! station short of packs. Parsing here, applied in [`crate::World`].

use std::fmt;

/// What the world does differently from its scenario; the default is
/// nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct Faults {
    /// (vehicle sysid, factor): its battery drains factor times its
    /// configured rate.
    pub drain_factor: Vec<(u8, f64)>,
    /// Every station takes this many times its swap time.
    pub swap_time_factor: f64,
    /// (vehicle sysid, simulated s): powered on only then (no heartbeat,
    /// no answer before).
    pub join_at: Vec<(u8, f64)>,
    /// (station sysid, packs): its charged packs instead of the scenario's.
    pub batteries: Vec<(u8, usize)>,
}

impl Default for Faults {
    fn default() -> Self {
        Faults {
            drain_factor: Vec::new(),
            swap_time_factor: 1.0,
            join_at: Vec::new(),
            batteries: Vec::new(),
        }
    }
}

/// A fault option that cannot be used; names the option.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FaultError {
    pub option: &'static str,
    pub message: String,
}

impl fmt::Display for FaultError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.option, self.message)
    }
}

impl std::error::Error for FaultError {}

fn err(option: &'static str, message: String) -> FaultError {
    FaultError { option, message }
}

/// `ID=VALUE`, the id a system id 1..=255.
fn split<'a>(option: &'static str, s: &'a str) -> Result<(u8, &'a str), FaultError> {
    let (id, value) = s
        .split_once('=')
        .ok_or_else(|| err(option, format!("expected SYSID=VALUE, got {s:?}")))?;
    let id = id
        .trim()
        .parse::<u8>()
        .ok()
        .filter(|&i| i > 0)
        .ok_or_else(|| err(option, format!("expected a system id 1..=255, got {id:?}")))?;
    Ok((id, value.trim()))
}

/// A finite number >= 0 (> 0 if `positive`).
fn number(option: &'static str, s: &str, positive: bool) -> Result<f64, FaultError> {
    let x: f64 = s
        .parse()
        .map_err(|_| err(option, format!("expected a number, got {s:?}")))?;
    let ok = x.is_finite() && if positive { x > 0.0 } else { x >= 0.0 };
    if !ok {
        let want = if positive { "> 0" } else { ">= 0" };
        return Err(err(option, format!("expected a number {want}, got {s}")));
    }
    Ok(x)
}

/// `--drain-factor SYSID=F` (F > 0).
pub fn parse_drain_factor(s: &str) -> Result<(u8, f64), FaultError> {
    let (id, v) = split("--drain-factor", s)?;
    Ok((id, number("--drain-factor", v, true)?))
}

/// `--swap-time-factor F` (F > 0).
pub fn parse_swap_time_factor(s: &str) -> Result<f64, FaultError> {
    number("--swap-time-factor", s.trim(), true)
}

/// `--join-at SYSID=T` (T >= 0 simulated seconds).
pub fn parse_join_at(s: &str) -> Result<(u8, f64), FaultError> {
    let (id, v) = split("--join-at", s)?;
    Ok((id, number("--join-at", v, false)?))
}

/// `--batteries STATION=N` (N >= 0 packs).
pub fn parse_batteries(s: &str) -> Result<(u8, usize), FaultError> {
    let (id, v) = split("--batteries", s)?;
    let n = v
        .parse::<usize>()
        .map_err(|_| err("--batteries", format!("expected a count >= 0, got {v:?}")))?;
    Ok((id, n))
}

/// `--station-charge-time STATION=S` (S >= 0 simulated seconds).
pub fn parse_station_charge_time(s: &str) -> Result<(u8, f64), FaultError> {
    let (id, v) = split("--station-charge-time", s)?;
    Ok((id, number("--station-charge-time", v, false)?))
}

/// `--charged-pct P` (1..=100).
pub fn parse_charged_pct(s: &str) -> Result<f64, FaultError> {
    let x = number("--charged-pct", s.trim(), true)?;
    if x > 100.0 {
        return Err(err("--charged-pct", format!("expected 1..=100, got {s}")));
    }
    Ok(x)
}

impl Faults {
    /// Every sysid named must exist: `vehicles` and `stations` are the
    /// world's; an unknown one is an error naming its option.
    pub fn check(&self, vehicles: &[u8], stations: &[u8]) -> Result<(), FaultError> {
        let unknown = |option, id: u8, what| err(option, format!("no {what} with sysid {id}"));
        for &(id, _) in &self.drain_factor {
            if !vehicles.contains(&id) {
                return Err(unknown("--drain-factor", id, "vehicle"));
            }
        }
        for &(id, _) in &self.join_at {
            if !vehicles.contains(&id) {
                return Err(unknown("--join-at", id, "vehicle"));
            }
        }
        for &(id, _) in &self.batteries {
            if !stations.contains(&id) {
                return Err(unknown("--batteries", id, "station"));
            }
        }
        Ok(())
    }

    /// The last value given for `id` in `list` (a repeated option wins).
    pub fn of<T: Copy>(list: &[(u8, T)], id: u8) -> Option<T> {
        list.iter().rev().find(|(i, _)| *i == id).map(|(_, v)| *v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_each_option() {
        assert_eq!(parse_drain_factor("3=1.5"), Ok((3, 1.5)));
        assert_eq!(parse_drain_factor(" 3 = 2 "), Ok((3, 2.0)));
        assert_eq!(parse_swap_time_factor("2.5"), Ok(2.5));
        assert_eq!(parse_join_at("4=120"), Ok((4, 120.0)));
        assert_eq!(parse_join_at("4=0"), Ok((4, 0.0)));
        assert_eq!(parse_batteries("202=0"), Ok((202, 0)));
        assert_eq!(parse_batteries("201=7"), Ok((201, 7)));
        assert_eq!(parse_station_charge_time("201=600"), Ok((201, 600.0)));
        assert_eq!(parse_charged_pct("90"), Ok(90.0));
    }

    #[test]
    fn errors_name_the_option() {
        let cases: [(Result<(), FaultError>, &str); 10] = [
            (
                parse_drain_factor("3").map(drop),
                "--drain-factor: expected SYSID=VALUE",
            ),
            (
                parse_drain_factor("0=2").map(drop),
                "--drain-factor: expected a system id",
            ),
            (
                parse_drain_factor("x=2").map(drop),
                "--drain-factor: expected a system id",
            ),
            (
                parse_drain_factor("3=0").map(drop),
                "--drain-factor: expected a number > 0",
            ),
            (
                parse_drain_factor("3=abc").map(drop),
                "--drain-factor: expected a number",
            ),
            (
                parse_swap_time_factor("-1").map(drop),
                "--swap-time-factor: expected a number > 0",
            ),
            (
                parse_join_at("2=-5").map(drop),
                "--join-at: expected a number >= 0",
            ),
            (
                parse_join_at("2=inf").map(drop),
                "--join-at: expected a number >= 0",
            ),
            (
                parse_batteries("201=-1").map(drop),
                "--batteries: expected a count >= 0",
            ),
            (
                parse_charged_pct("101").map(drop),
                "--charged-pct: expected 1..=100",
            ),
        ];
        for (got, want) in cases {
            let e = got.expect_err(want).to_string();
            assert!(e.starts_with(want), "{e:?} should start with {want:?}");
        }
    }

    #[test]
    fn unknown_systems_are_refused_and_the_last_value_wins() {
        let f = Faults {
            drain_factor: vec![(1, 2.0), (1, 3.0)],
            batteries: vec![(201, 0)],
            ..Faults::default()
        };
        assert_eq!(f.check(&[1, 2], &[201]), Ok(()));
        assert_eq!(Faults::of(&f.drain_factor, 1), Some(3.0));
        assert_eq!(Faults::of(&f.drain_factor, 2), None);
        let e = f.check(&[2], &[201]).unwrap_err();
        assert_eq!(e.to_string(), "--drain-factor: no vehicle with sysid 1");
        let e = f.check(&[1], &[202]).unwrap_err();
        assert_eq!(e.to_string(), "--batteries: no station with sysid 201");
        let j = Faults {
            join_at: vec![(9, 1.0)],
            ..Faults::default()
        };
        assert_eq!(
            j.check(&[1], &[]).unwrap_err().to_string(),
            "--join-at: no vehicle with sysid 9"
        );
    }
}

//! Plausibility before belief, sans IO: every position, altitude, SoC,
//! mission seq and station slot charge a tracker hears is range- and
//! rate-checked here before it is applied. A sample that fails is dropped
//! (the whole frame: nothing publishes it, no swap or download acts on
//! it), counted in [`Rejections`] and logged ([`RejectLog`]: a WARN with
//! the system, the field, the value and the reason, at once and then at
//! most every [`WARN_PERIOD_MS`] per system and field).
//!
//! The limits ([`Limits`], from `[bridge.plausibility]` of the
//! deployment, rates multiplied by the bridge's time scale):
//!
//! | what | believed when |
//! |---|---|
//! | position (GLOBAL_POSITION_INT, HOME_POSITION) | latitude in -90..=90, longitude in -180..=180, within `max_distance_m` (50 km) of the origin or a station |
//! | altitude | AMSL minus the origin's, and the altitude above home, in `min_alt_m..=max_alt_m` (-500..=2000 m) |
//! | movement | from the last position believed (when younger than [`POSITION_STALE_MS`]): at most `max_speed_mps` (40) horizontally and `max_vertical_speed_mps` (20), plus [`POSITION_JITTER_M`] |
//! | SoC | `battery_remaining` in 0..=100 (-1: unknown); while armed or in the air not above the lowest since arming plus `soc_rise_jitter` (1 %); no faster drop than `soc_drop_step` (10 %) plus `max_soc_drop_per_s` (2 %/s) from the last SoC believed (when younger than [`SOC_STALE_MS`]) |
//! | mission seq | MISSION_CURRENT seq below its count (0 without a mission; below the held mission's count when the count is not reported), a new mission (id, count) believed once two reports in a row say so; MISSION_ITEM_REACHED below the count |
//! | station slot | slot index below 16, charge in 0..=100 (-1: unknown), no drop of more than [`SLOT_JITTER_PCT`] while no UAV is on the pad, no rise faster than `max_slot_charge_per_s` |
//!
//! A stale reference (no position believed for [`POSITION_STALE_MS`], no
//! SoC for [`SOC_STALE_MS`], a slot silent past its timeout) lapses: the
//! next sample in range is believed, so a real jump (a link down for a
//! while, a depleted pack put in) is believed after that long at most,
//! while a spoofer interleaving with the real vehicle never is. A SoC
//! rise while armed never lapses: the SoC stays the lower one.
//!
//! A SoC that rises on the pad is a swap only with the station's own
//! evidence: see [`crate::swap`] (`Swapping`).

use droneport_model::deployment::{Deployment, PlausibilityConfig};
use droneport_model::geo::EnuFrame;

use crate::protocol::Millis;

/// Slack on the distance allowed between two positions (estimator jitter,
/// frames read in one burst), metres; the same on altitude.
pub const POSITION_JITTER_M: f64 = 5.0;
/// A position reference older than this (ms of vehicle time) lapses.
pub const POSITION_STALE_MS: Millis = 5000;
/// A SoC reference older than this (ms of vehicle time) lapses.
pub const SOC_STALE_MS: Millis = 10_000;
/// Station slot charge change believed whatever the pad (the report's
/// 1 % step and charger wobble), percent.
pub const SLOT_JITTER_PCT: u8 = 2;
/// One WARN per system and field at most this often (wall ms); the
/// rejections in between are counted and said with the next.
pub const WARN_PERIOD_MS: Millis = 10_000;

/// What a rejected sample was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Field {
    /// Latitude / longitude out of range or too far from the site.
    Position,
    /// Altitude out of the band.
    Altitude,
    /// A move faster than the vehicle can fly.
    Speed,
    /// HOME_POSITION out of range or too far from the site.
    Home,
    /// SoC out of range, rising in flight, or dropping too fast.
    Soc,
    /// MISSION_CURRENT / MISSION_ITEM_REACHED seq out of the mission.
    MissionSeq,
    /// A new mission (id, count) said by one report only (not yet
    /// believed; the next report that says it too is).
    MissionChange,
    /// A station slot's index or charge out of range, or a change no
    /// station makes.
    SlotCharge,
}

impl Field {
    /// Every field, in [`Rejections`] order.
    pub const ALL: [Field; 8] = [
        Field::Position,
        Field::Altitude,
        Field::Speed,
        Field::Home,
        Field::Soc,
        Field::MissionSeq,
        Field::MissionChange,
        Field::SlotCharge,
    ];

    /// The name in logs.
    pub fn name(self) -> &'static str {
        match self {
            Field::Position => "position",
            Field::Altitude => "altitude",
            Field::Speed => "speed",
            Field::Home => "home",
            Field::Soc => "soc",
            Field::MissionSeq => "mission_seq",
            Field::MissionChange => "mission_change",
            Field::SlotCharge => "slot_charge",
        }
    }
}

/// Why one sample is not believed.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub field: Field,
    /// The value refused (degrees, metres, m/s, SoC fraction, seq, %).
    pub value: f64,
    /// The limit it broke, in words.
    pub reason: String,
}

impl Rejection {
    fn new(field: Field, value: f64, reason: impl Into<String>) -> Self {
        Rejection {
            field,
            value,
            reason: reason.into(),
        }
    }
}

/// Samples dropped, per field.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Rejections([u64; Field::ALL.len()]);

impl Rejections {
    /// Those of `field`.
    pub fn get(&self, field: Field) -> u64 {
        self.0[field as usize]
    }

    /// All of them.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }

    /// Adds `other`'s counts (the bridge's totals over its trackers).
    pub fn add(&mut self, other: &Rejections) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }

    fn count(&mut self, field: Field) {
        self.0[field as usize] += 1;
    }
}

impl std::fmt::Display for Rejections {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut first = true;
        for field in Field::ALL {
            if !first {
                f.write_str(" ")?;
            }
            first = false;
            write!(f, "{}={}", field.name(), self.get(field))?;
        }
        Ok(())
    }
}

/// Counts and logs one system's rejections, rate-limited.
#[derive(Debug, Default, Clone)]
pub struct RejectLog {
    counts: Rejections,
    warned_at: [Option<Millis>; Field::ALL.len()],
    unsaid: [u64; Field::ALL.len()],
}

/// Who a [`RejectLog`] speaks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Uav(u8),
    Station(u8),
}

impl RejectLog {
    /// Counts `r` and logs it: a WARN at once the first time and then at
    /// most every [`WARN_PERIOD_MS`] per field (with how many were not
    /// said since), DEBUG in between. A mission change said once is
    /// normal (the next report confirms it): logged at DEBUG only.
    pub fn record(&mut self, now: Millis, who: Source, r: &Rejection) {
        let i = r.field as usize;
        self.counts.count(r.field);
        let due = self.warned_at[i].is_none_or(|t| now.saturating_sub(t) >= WARN_PERIOD_MS);
        let field = r.field.name();
        let not_said = self.unsaid[i];
        macro_rules! say {
            ($level:ident) => {
                match who {
                    Source::Uav(id) => tracing::$level!(
                        uav = id,
                        field,
                        value = r.value,
                        reason = %r.reason,
                        dropped_since_last_warning = not_said,
                        "implausible sample dropped, not believed"
                    ),
                    Source::Station(id) => tracing::$level!(
                        station = id,
                        field,
                        value = r.value,
                        reason = %r.reason,
                        dropped_since_last_warning = not_said,
                        "implausible sample dropped, not believed"
                    ),
                }
            };
        }
        if r.field == Field::MissionChange || !due {
            say!(debug);
            self.unsaid[i] += 1;
        } else {
            say!(warn);
            self.warned_at[i] = Some(now);
            self.unsaid[i] = 0;
        }
    }

    /// What was dropped so far.
    pub fn counts(&self) -> &Rejections {
        &self.counts
    }
}

/// The limits in force, in the deployment's terms (see the module doc).
#[derive(Debug, Clone)]
pub struct Limits {
    frame: EnuFrame,
    origin_alt_m: f64,
    /// The origin and every station, in the local frame (x, y).
    sites: Vec<[f64; 2]>,
    max_distance_m: f64,
    min_alt_m: f64,
    max_alt_m: f64,
    /// Per ms of wall time (the time scale applied).
    max_speed_m_per_ms: f64,
    max_vertical_m_per_ms: f64,
    soc_rise_jitter: f32,
    soc_drop_step: f32,
    max_soc_drop_per_ms: f64,
    max_slot_pct_per_ms: f64,
    position_stale_ms: Millis,
    soc_stale_ms: Millis,
}

impl Limits {
    /// The default limits around `origin` (`[lat, lon, alt AMSL]`), at
    /// time scale 1: for a tracker made on its own (tests, tools).
    pub fn around(origin: [f64; 3]) -> Self {
        Self::build(origin, &[], &PlausibilityConfig::default(), 1.0)
    }

    /// `deployment`'s limits (`[bridge.plausibility]`, its origin and
    /// stations), rates multiplied by `time_scale` (a simulator running
    /// that much faster than wall time).
    pub fn of(deployment: &Deployment, time_scale: f64) -> Self {
        let stations: Vec<[f64; 2]> = deployment
            .stations
            .iter()
            .map(|s| [s.position[0], s.position[1]])
            .collect();
        Self::build(
            deployment.origin,
            &stations,
            &deployment.bridge.plausibility,
            time_scale,
        )
    }

    fn build(origin: [f64; 3], stations: &[[f64; 2]], c: &PlausibilityConfig, scale: f64) -> Self {
        let frame = EnuFrame::new(origin);
        let mut sites = vec![[0.0, 0.0]];
        sites.extend(stations.iter().map(|s| {
            let p = frame.to_local(s[0], s[1], 0.0);
            [p.x, p.y]
        }));
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        let per_ms = |v: f64| v * scale / 1000.0;
        let stale = |ms: Millis| ((ms as f64 / scale).round() as Millis).max(1);
        Limits {
            frame,
            origin_alt_m: origin[2],
            sites,
            max_distance_m: c.max_distance_m,
            min_alt_m: c.min_alt_m,
            max_alt_m: c.max_alt_m,
            max_speed_m_per_ms: per_ms(c.max_speed_mps),
            max_vertical_m_per_ms: per_ms(c.max_vertical_speed_mps),
            soc_rise_jitter: c.soc_rise_jitter as f32,
            soc_drop_step: c.soc_drop_step as f32,
            max_soc_drop_per_ms: per_ms(c.max_soc_drop_per_s),
            max_slot_pct_per_ms: per_ms(c.max_slot_charge_per_s * 100.0),
            position_stale_ms: stale(POSITION_STALE_MS),
            soc_stale_ms: stale(SOC_STALE_MS),
        }
    }

    /// Range, site radius and altitude band of a geodetic position
    /// (`alt_amsl_m`; `rel_alt_m` above home when reported); `field` is
    /// what a failure is counted as. Returns the local (x, y).
    fn place(
        &self,
        field: Field,
        lat: f64,
        lon: f64,
        alt_amsl_m: f64,
        rel_alt_m: Option<f64>,
    ) -> Result<[f64; 2], Rejection> {
        if !(-90.0..=90.0).contains(&lat) {
            return Err(Rejection::new(
                field,
                lat,
                "latitude outside -90..=90 degrees",
            ));
        }
        if !(-180.0..=180.0).contains(&lon) {
            return Err(Rejection::new(
                field,
                lon,
                "longitude outside -180..=180 degrees",
            ));
        }
        let p = self.frame.to_local(lat, lon, 0.0);
        let d = self
            .sites
            .iter()
            .map(|s| (p.x - s[0]).hypot(p.y - s[1]))
            .fold(f64::INFINITY, f64::min);
        // NaN (a position no frame can hold) is refused too.
        if d.is_nan() || d > self.max_distance_m {
            return Err(Rejection::new(
                field,
                d,
                format!(
                    "{d:.0} m from the origin and every station, beyond max_distance_m {}",
                    self.max_distance_m
                ),
            ));
        }
        let band = self.min_alt_m..=self.max_alt_m;
        let above_origin = alt_amsl_m - self.origin_alt_m;
        let alt_field = if field == Field::Home {
            Field::Home
        } else {
            Field::Altitude
        };
        if !band.contains(&above_origin) {
            return Err(Rejection::new(
                alt_field,
                alt_amsl_m,
                format!(
                    "{above_origin:.1} m above the origin, outside {}..={} m",
                    self.min_alt_m, self.max_alt_m
                ),
            ));
        }
        if let Some(rel) = rel_alt_m
            && !band.contains(&rel)
        {
            return Err(Rejection::new(
                alt_field,
                rel,
                format!(
                    "{rel:.1} m above home, outside {}..={} m",
                    self.min_alt_m, self.max_alt_m
                ),
            ));
        }
        Ok([p.x, p.y])
    }
}

/// A position believed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fix {
    xy: [f64; 2],
    alt_m: f64,
    at: Millis,
}

/// What a vehicle's tracker checks its samples against: the limits and
/// the last samples it believed.
#[derive(Debug, Clone)]
pub struct VehicleGate {
    limits: Limits,
    fix: Option<Fix>,
    soc: Option<(f32, Millis)>,
    /// Lowest SoC believed since the vehicle armed (or took off).
    soc_low: Option<f32>,
    /// A mission (id, count) said by one MISSION_CURRENT, not yet believed.
    pending_key: Option<(u32, u16)>,
}

impl VehicleGate {
    /// A gate with `limits` and nothing believed yet.
    pub fn new(limits: Limits) -> Self {
        VehicleGate {
            limits,
            fix: None,
            soc: None,
            soc_low: None,
            pending_key: None,
        }
    }

    /// GLOBAL_POSITION_INT: range, site, altitude band, and the speed
    /// implied from the last position believed.
    pub fn position(
        &mut self,
        now: Millis,
        lat: f64,
        lon: f64,
        alt_amsl_m: f64,
        rel_alt_m: f64,
    ) -> Result<(), Rejection> {
        let l = &self.limits;
        let xy = l.place(Field::Position, lat, lon, alt_amsl_m, Some(rel_alt_m))?;
        if let Some(f) = self.fix
            && now.saturating_sub(f.at) <= l.position_stale_ms
        {
            let dt = now.saturating_sub(f.at) as f64;
            let d = (xy[0] - f.xy[0]).hypot(xy[1] - f.xy[1]);
            let allowed = l.max_speed_m_per_ms * dt + POSITION_JITTER_M;
            if d > allowed {
                return Err(Rejection::new(
                    Field::Speed,
                    d,
                    format!(
                        "moved {d:.1} m in {dt:.0} ms from the last position, more than {allowed:.1} m \
                         (max_speed_mps)"
                    ),
                ));
            }
            let dz = (alt_amsl_m - f.alt_m).abs();
            let allowed = l.max_vertical_m_per_ms * dt + POSITION_JITTER_M;
            if dz > allowed {
                return Err(Rejection::new(
                    Field::Speed,
                    dz,
                    format!(
                        "climbed or sank {dz:.1} m in {dt:.0} ms, more than {allowed:.1} m \
                         (max_vertical_speed_mps)"
                    ),
                ));
            }
        }
        self.fix = Some(Fix {
            xy,
            alt_m: alt_amsl_m,
            at: now,
        });
        Ok(())
    }

    /// HOME_POSITION: range, site and altitude band.
    pub fn home(&self, lat: f64, lon: f64, alt_amsl_m: f64) -> Result<(), Rejection> {
        self.limits
            .place(Field::Home, lat, lon, alt_amsl_m, None)
            .map(drop)
    }

    /// A SoC report (`battery_remaining`, % or -1 unknown) of a vehicle
    /// `flying` (armed or in the air).
    pub fn soc(&mut self, now: Millis, remaining: i8, flying: bool) -> Result<(), Rejection> {
        if remaining == -1 {
            return Ok(());
        }
        if !(0..=100).contains(&remaining) {
            return Err(Rejection::new(
                Field::Soc,
                f64::from(remaining),
                "battery_remaining outside 0..=100 % (and not -1, unknown)",
            ));
        }
        let l = &self.limits;
        let soc = f32::from(remaining) / 100.0;
        if !flying {
            self.soc_low = None;
        } else if let Some(low) = self.soc_low.or(self.soc.map(|s| s.0))
            && soc > low + l.soc_rise_jitter + 1e-4
        {
            return Err(Rejection::new(
                Field::Soc,
                f64::from(soc),
                format!(
                    "rose above {low:.2}, the lowest since arming, while armed or in the air \
                     (a pack is changed only on the ground, disarmed)"
                ),
            ));
        }
        if let Some((last, at)) = self.soc
            && now.saturating_sub(at) <= l.soc_stale_ms
        {
            let dt = now.saturating_sub(at) as f64;
            let allowed = l.soc_drop_step + (l.max_soc_drop_per_ms * dt) as f32;
            if last - soc > allowed + 1e-4 {
                return Err(Rejection::new(
                    Field::Soc,
                    f64::from(soc),
                    format!(
                        "dropped from {last:.2} in {dt:.0} ms, more than {allowed:.2} \
                         (soc_drop_step, max_soc_drop_per_s)"
                    ),
                ));
            }
        }
        self.soc = Some((soc, now));
        if flying {
            self.soc_low = Some(self.soc_low.map_or(soc, |l| l.min(soc)));
        }
        Ok(())
    }

    /// MISSION_CURRENT (`seq`, `total`, `mission_id`) given the mission
    /// (id, count) believed now (`current`) and the count of the mission
    /// held (`held`, for a vehicle that reports no count).
    pub fn mission_current(
        &mut self,
        seq: u16,
        total: u16,
        mission_id: u32,
        current: Option<(u32, u16)>,
        held: Option<u16>,
    ) -> Result<(), Rejection> {
        let value = f64::from(seq);
        match total {
            0 => {
                if let Some(n) = held.filter(|&n| n > 0)
                    && seq >= n
                {
                    return Err(Rejection::new(
                        Field::MissionSeq,
                        value,
                        format!("seq beyond the held mission's {n} items"),
                    ));
                }
                return Ok(());
            }
            u16::MAX if seq != 0 => {
                return Err(Rejection::new(
                    Field::MissionSeq,
                    value,
                    "seq other than 0 with no mission (total 65535)",
                ));
            }
            u16::MAX => {}
            n if seq >= n => {
                return Err(Rejection::new(
                    Field::MissionSeq,
                    value,
                    format!("seq not below the mission's count {n}"),
                ));
            }
            _ => {}
        }
        let key = (mission_id, total);
        if current.is_none() || current == Some(key) {
            self.pending_key = None;
            return Ok(());
        }
        if self.pending_key == Some(key) {
            self.pending_key = None;
            return Ok(());
        }
        self.pending_key = Some(key);
        Err(Rejection::new(
            Field::MissionChange,
            f64::from(mission_id),
            format!(
                "a new mission (opaque id {mission_id}, {total} items) said by one report: \
                 believed when the next says it too"
            ),
        ))
    }

    /// MISSION_ITEM_REACHED `seq` against the mission's count, if known.
    pub fn reached(&self, seq: u16, count: Option<u16>) -> Result<(), Rejection> {
        match count {
            Some(n) if n > 0 && n < u16::MAX && seq >= n => Err(Rejection::new(
                Field::MissionSeq,
                f64::from(seq),
                format!("item reached beyond the mission's {n} items"),
            )),
            _ => Ok(()),
        }
    }
}

/// A station slot's last believed charge (`pct`) at `at`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlotSample {
    pub pct: u8,
    pub at: Millis,
}

impl Limits {
    /// A station slot report: `slot` index (below `max_slots`), charge
    /// `remaining` (% or -1 unknown, believed as 0), against the slot's
    /// live sample `last` (`None`: empty or silent), with a UAV on the
    /// pad or not (`pad_in_use`: only then may a pack leave a slot).
    /// Returns the charge to believe.
    pub fn slot(
        &self,
        now: Millis,
        slot: usize,
        max_slots: usize,
        remaining: i8,
        last: Option<SlotSample>,
        pad_in_use: bool,
    ) -> Result<u8, Rejection> {
        if slot >= max_slots {
            return Err(Rejection::new(
                Field::SlotCharge,
                slot as f64,
                format!("slot index beyond the {max_slots} a station has"),
            ));
        }
        let pct = match remaining {
            -1 => 0,
            0..=100 => remaining as u8,
            _ => {
                return Err(Rejection::new(
                    Field::SlotCharge,
                    f64::from(remaining),
                    "charge outside 0..=100 % (and not -1, unknown)",
                ));
            }
        };
        let Some(last) = last else {
            return Ok(pct);
        };
        if pct + SLOT_JITTER_PCT < last.pct && !pad_in_use {
            return Err(Rejection::new(
                Field::SlotCharge,
                f64::from(pct),
                format!(
                    "slot {slot} dropped from {} % with no UAV on the pad (a pack leaves a slot \
                     only in a swap)",
                    last.pct
                ),
            ));
        }
        let dt = now.saturating_sub(last.at) as f64;
        let allowed = f64::from(SLOT_JITTER_PCT) + self.max_slot_pct_per_ms * dt;
        if f64::from(pct) > f64::from(last.pct) + allowed {
            return Err(Rejection::new(
                Field::SlotCharge,
                f64::from(pct),
                format!(
                    "slot {slot} rose from {} % in {dt:.0} ms, faster than a charger \
                     (max_slot_charge_per_s)",
                    last.pct
                ),
            ));
        }
        Ok(pct)
    }
}

#[cfg(test)]
mod tests;

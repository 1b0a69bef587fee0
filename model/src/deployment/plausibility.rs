//! `[bridge.plausibility]`: the limits within which the bridge believes
//! what a vehicle or station reports. Telemetry outside them (a position
//! 1000 km away, a latitude of 175 degrees, a SoC that rises in flight, a
//! mission seq beyond the mission, a station slot that empties while no
//! UAV is on its pad) is dropped and logged, never published or acted on.
//! The defaults suit a multicopter survey site; a deployment tunes them
//! here. Rates are per second of vehicle time (the bridge multiplies them
//! by its `--time-scale` against a faster-than-real simulator).

use serde::{Deserialize, Serialize};

/// `[bridge.plausibility]`. See the module doc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlausibilityConfig {
    /// A position (GLOBAL_POSITION_INT, HOME_POSITION) farther than this
    /// horizontally from the deployment origin and from every station is
    /// not believed, metres.
    pub max_distance_m: f64,
    /// Lowest altitude believed, metres above the deployment origin (AMSL
    /// altitude minus the origin's; the altitude above home likewise).
    pub min_alt_m: f64,
    /// Highest altitude believed, metres above the deployment origin.
    pub max_alt_m: f64,
    /// Horizontal speed implied by two successive positions above which
    /// the second is not believed, m/s (PX4 multicopters cruise at 5-12).
    pub max_speed_mps: f64,
    /// Vertical speed implied by two successive positions above which the
    /// second is not believed, m/s.
    pub max_vertical_speed_mps: f64,
    /// SoC rise believed while the vehicle is armed or in the air, above
    /// the lowest SoC reported since it armed (the 1 % report step), as a
    /// fraction. A pack is changed only on the ground, disarmed.
    pub soc_rise_jitter: f64,
    /// SoC drop believed at once (voltage sag under load), as a fraction.
    pub soc_drop_step: f64,
    /// SoC drop per second believed beyond `soc_drop_step`, fraction / s
    /// (a full pack in 50 s at the default: far beyond any multicopter).
    pub max_soc_drop_per_s: f64,
    /// Station slot charge rise per second believed, fraction / s (a full
    /// charge in 100 s at the default; real chargers take tens of minutes).
    pub max_slot_charge_per_s: f64,
    /// A swap counts as done only when the station's own slot reports
    /// show a charged pack taken (a slot dropping by the swap's SoC jump,
    /// or emptied) while the UAV sits disarmed on its pad. `false` only
    /// for stations that cannot show it (the simulator's `--stations-only`
    /// beside PX4 SITL, whose battery refills on disarm).
    pub swap_needs_station: bool,
}

impl Default for PlausibilityConfig {
    fn default() -> Self {
        PlausibilityConfig {
            max_distance_m: 50_000.0,
            min_alt_m: -500.0,
            max_alt_m: 2000.0,
            max_speed_mps: 40.0,
            max_vertical_speed_mps: 20.0,
            soc_rise_jitter: 0.01,
            soc_drop_step: 0.10,
            max_soc_drop_per_s: 0.02,
            max_slot_charge_per_s: 0.01,
            swap_needs_station: true,
        }
    }
}

impl PlausibilityConfig {
    /// Every field that cannot be used: (field under `bridge.plausibility`,
    /// what was expected, the value), in declaration order.
    pub fn problems(&self) -> Vec<(&'static str, &'static str, f64)> {
        let mut out = Vec::new();
        let mut check = |field, expected, v: f64, ok: bool| {
            if !(v.is_finite() && ok) {
                out.push((field, expected, v));
            }
        };
        check(
            "max_distance_m",
            "metres > 0",
            self.max_distance_m,
            self.max_distance_m > 0.0,
        );
        check("min_alt_m", "metres, finite", self.min_alt_m, true);
        check(
            "max_alt_m",
            "metres above min_alt_m",
            self.max_alt_m,
            self.max_alt_m > self.min_alt_m,
        );
        check(
            "max_speed_mps",
            "m/s > 0",
            self.max_speed_mps,
            self.max_speed_mps > 0.0,
        );
        check(
            "max_vertical_speed_mps",
            "m/s > 0",
            self.max_vertical_speed_mps,
            self.max_vertical_speed_mps > 0.0,
        );
        for (field, v) in [
            ("soc_rise_jitter", self.soc_rise_jitter),
            ("soc_drop_step", self.soc_drop_step),
        ] {
            check(field, "a fraction in [0, 1)", v, (0.0..1.0).contains(&v));
        }
        for (field, v) in [
            ("max_soc_drop_per_s", self.max_soc_drop_per_s),
            ("max_slot_charge_per_s", self.max_slot_charge_per_s),
        ] {
            check(field, "a fraction per second > 0", v, v > 0.0);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_named() {
        assert!(PlausibilityConfig::default().problems().is_empty());
        let c = PlausibilityConfig {
            max_distance_m: 0.0,
            max_alt_m: -600.0,
            soc_rise_jitter: 1.5,
            max_slot_charge_per_s: f64::NAN,
            ..Default::default()
        };
        let fields: Vec<_> = c.problems().iter().map(|p| p.0).collect();
        assert_eq!(
            fields,
            [
                "max_distance_m",
                "max_alt_m",
                "soc_rise_jitter",
                "max_slot_charge_per_s"
            ]
        );
    }
}

//! The PX4 parameters a simulated vehicle has: one table, indexed by
//! [`Param`], that it reports (PARAM_VALUE, REAL32), that PARAM_SET and
//! `droneport-sim --param` change, and that its flight reads (speeds,
//! vertical rates, cornering, landing, RTL altitude, battery failsafe), so a
//! value set is a value flown. Defaults and their effect are PX4's
//! (`FlightTaskAuto`, `mc_pos_control` parameter files).

use std::ops::{Index, IndexMut};

use droneport_model::VerticalRates;
use shared_types::ipc::VEHICLE_PARAMS;

use super::FlightParams;

/// What a value must be to be used as given; otherwise the flight uses
/// PX4's default (and `--param` refuses it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    /// A speed, rate or gain: > 0.
    Positive,
    /// A height: >= 0.
    NonNegative,
    /// A battery fraction: 0..=1.
    Fraction,
}

impl Range {
    pub fn admits(self, x: f32) -> bool {
        x.is_finite()
            && match self {
                Range::Positive => x > 0.0,
                Range::NonNegative => x >= 0.0,
                Range::Fraction => (0.0..=1.0).contains(&x),
            }
    }

    pub fn describe(self) -> &'static str {
        match self {
            Range::Positive => "a number > 0",
            Range::NonNegative => "a number >= 0",
            Range::Fraction => "a fraction 0..=1",
        }
    }
}

macro_rules! params {
    ($($variant:ident = $name:literal, $default:expr, $range:ident;)*) => {
        /// A parameter the simulated vehicle has, in PARAM_VALUE index order.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Param { $($variant),* }

        impl Param {
            /// Every parameter, by index.
            pub const ALL: [Param; PARAM_COUNT] = [$(Param::$variant),*];

            /// Its PX4 name.
            pub const fn name(self) -> &'static str {
                match self { $(Param::$variant => $name),* }
            }

            /// PX4's default.
            pub const fn default_value(self) -> f32 {
                match self { $(Param::$variant => $default),* }
            }

            pub const fn range(self) -> Range {
                match self { $(Param::$variant => Range::$range),* }
            }
        }
    };
}

/// How many parameters a simulated vehicle has.
pub const PARAM_COUNT: usize = 19;

params! {
    // The contract's VEHICLE_PARAMS first, in its order: what the bridge reads.
    MpcXyCruise = "MPC_XY_CRUISE", 5.0, Positive;
    MpcTkoSpeed = "MPC_TKO_SPEED", 1.5, Positive;
    MpcZVAutoUp = "MPC_Z_V_AUTO_UP", 3.0, Positive;
    MpcZVAutoDn = "MPC_Z_V_AUTO_DN", 1.5, Positive;
    MpcLandSpeed = "MPC_LAND_SPEED", 0.7, Positive;
    RtlReturnAlt = "RTL_RETURN_ALT", 60.0, NonNegative;
    BatCritThr = "BAT_CRIT_THR", 0.07, Fraction;
    BatEmergenThr = "BAT_EMERGEN_THR", 0.05, Fraction;
    // Cornering ([`super::flight::Cornering`]).
    MpcAccHor = "MPC_ACC_HOR", 3.0, Positive;
    MpcJerkAuto = "MPC_JERK_AUTO", 4.0, Positive;
    NavAccRad = "NAV_ACC_RAD", 10.0, Positive;
    MpcXyTrajP = "MPC_XY_TRAJ_P", 0.5, Positive;
    // Landing ([`super::landing::LandingProfile`]).
    MpcLandAlt1 = "MPC_LAND_ALT1", 10.0, NonNegative;
    MpcLandAlt2 = "MPC_LAND_ALT2", 5.0, NonNegative;
    // Vertical limits: every climb and descent is capped by them.
    MpcZVelMaxUp = "MPC_Z_VEL_MAX_UP", 3.0, Positive;
    MpcZVelMaxDn = "MPC_Z_VEL_MAX_DN", 1.5, Positive;
    // Crawl below ALT3 needs a distance sensor, which SITL's SIH has not:
    // reported and settable, not flown (as on SIH).
    MpcLandCrwl = "MPC_LAND_CRWL", 0.3, Positive;
    MpcLandAlt3 = "MPC_LAND_ALT3", 1.0, NonNegative;
    BatLowThr = "BAT_LOW_THR", 0.15, Fraction;
}

/// The table starts with the contract's names, so an index the bridge
/// learns is the simulator's too.
const _: () = {
    const fn same(a: &str, b: &str) -> bool {
        let (a, b) = (a.as_bytes(), b.as_bytes());
        if a.len() != b.len() {
            return false;
        }
        let mut i = 0;
        while i < a.len() {
            if a[i] != b[i] {
                return false;
            }
            i += 1;
        }
        true
    }
    let mut i = 0;
    while i < VEHICLE_PARAMS.len() {
        assert!(same(Param::ALL[i].name(), VEHICLE_PARAMS[i]));
        i += 1;
    }
};

impl Param {
    /// The parameter called `name` (PX4's names are exact).
    pub fn from_name(name: &str) -> Option<Param> {
        Param::ALL.into_iter().find(|p| p.name() == name)
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// Every name, comma-separated (for error messages).
    pub fn names() -> String {
        Param::ALL.map(Param::name).join(", ")
    }
}

/// The vertical rates a vehicle without its own (a scenario UAV without
/// `climb_mps` / `descent_mps`) flies between waypoints: PX4's
/// MPC_Z_V_AUTO_UP 3 m/s and MPC_Z_V_AUTO_DN 1.5 m/s. Take-off and landing
/// have their own ([`Px4Params::takeoff_mps`], [`Px4Params::landing`]).
pub const PX4_AUTO_RATES: VerticalRates = VerticalRates {
    climb_mps: 3.0,
    descent_mps: 1.5,
};

/// The parameter values of one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Px4Params {
    values: [f32; PARAM_COUNT],
}

impl Default for Px4Params {
    fn default() -> Self {
        Px4Params {
            values: Param::ALL.map(Param::default_value),
        }
    }
}

impl Index<Param> for Px4Params {
    type Output = f32;
    fn index(&self, p: Param) -> &f32 {
        &self.values[p.index()]
    }
}

impl IndexMut<Param> for Px4Params {
    fn index_mut(&mut self, p: Param) -> &mut f32 {
        &mut self.values[p.index()]
    }
}

impl Px4Params {
    /// A vehicle configured to fly `f`: its speed, its own vertical rates
    /// for take-off, mission and landing alike (limits raised to them if
    /// PX4's are lower), its RTL altitude; PX4's defaults otherwise.
    /// Without rates (flight-rule tests: every motion in 3-D) it climbs and
    /// descends at its speed and says so.
    pub fn of(f: &FlightParams) -> Self {
        let (climb, descent) = f
            .vertical
            .map_or((f.speed_mps, f.speed_mps), |r| (r.climb_mps, r.descent_mps));
        let (climb, descent) = (climb as f32, descent as f32);
        let mut p = Px4Params::default();
        p[Param::MpcXyCruise] = f.speed_mps as f32;
        p[Param::MpcTkoSpeed] = climb;
        p[Param::MpcZVAutoUp] = climb;
        p[Param::MpcZVelMaxUp] = climb.max(p[Param::MpcZVelMaxUp]);
        p[Param::MpcZVAutoDn] = descent;
        p[Param::MpcLandSpeed] = descent;
        p[Param::MpcZVelMaxDn] = descent.max(p[Param::MpcZVelMaxDn]);
        p[Param::RtlReturnAlt] = f.rtl_return_alt_m as f32;
        p
    }

    /// A scenario UAV: with vertical rates of its own, a PX4 set to fly
    /// them ([`Self::of`]); without, a PX4 at its defaults (take-off at
    /// MPC_TKO_SPEED, mission climbs and descents at MPC_Z_V_AUTO_UP/DN,
    /// landing on PX4's profile) with the UAV's speed and RTL altitude.
    pub fn of_uav(u: &droneport_model::Uav) -> Self {
        if u.vertical.is_some() {
            return Px4Params::of(&FlightParams::of_uav(u));
        }
        let mut p = Px4Params::default();
        p[Param::MpcXyCruise] = u.speed_mps as f32;
        p[Param::RtlReturnAlt] = u.rtl_return_alt_m as f32;
        p
    }

    /// The value of `p` if its range admits it, else PX4's default.
    pub fn get(&self, p: Param) -> f64 {
        let x = self[p];
        f64::from(if p.range().admits(x) {
            x
        } else {
            p.default_value()
        })
    }

    /// (name, value) of every parameter, by index.
    pub fn table(&self) -> [(&'static str, f32); PARAM_COUNT] {
        Param::ALL.map(|p| (p.name(), self[p]))
    }

    /// Horizontal speed in auto modes (MPC_XY_CRUISE).
    pub fn cruise_mps(&self) -> f64 {
        self.get(Param::MpcXyCruise)
    }

    /// Climb and descent between waypoints (and in RTL, to a reposition):
    /// MPC_Z_V_AUTO_UP/DN, capped by MPC_Z_VEL_MAX_UP/DN as PX4's position
    /// controller does.
    pub fn mission_rates(&self) -> VerticalRates {
        VerticalRates {
            climb_mps: self
                .get(Param::MpcZVAutoUp)
                .min(self.get(Param::MpcZVelMaxUp)),
            descent_mps: self
                .get(Param::MpcZVAutoDn)
                .min(self.get(Param::MpcZVelMaxDn)),
        }
    }

    /// The take-off climb rate: MPC_TKO_SPEED, capped by MPC_Z_VEL_MAX_UP.
    pub fn takeoff_mps(&self) -> f64 {
        self.get(Param::MpcTkoSpeed)
            .min(self.get(Param::MpcZVelMaxUp))
    }

    /// The landing descent: PX4's profile from the auto descent rate (PX4
    /// main reads MPC_Z_VEL_MAX_DN there, older ones MPC_Z_V_AUTO_DN; the
    /// trajectory is capped at MPC_Z_V_AUTO_DN in both, so the lower) to
    /// MPC_LAND_SPEED between MPC_LAND_ALT1 and MPC_LAND_ALT2.
    pub fn landing(&self) -> super::landing::LandingProfile {
        let fast = self.mission_rates().descent_mps;
        super::landing::LandingProfile {
            fast_mps: fast,
            land_mps: self.get(Param::MpcLandSpeed).min(fast),
            alt1_m: self.get(Param::MpcLandAlt1),
            alt2_m: self.get(Param::MpcLandAlt2),
        }
    }

    /// The cornering limits it flies.
    pub fn cornering(&self) -> super::flight::Cornering {
        super::flight::Cornering {
            acc_mps2: self.get(Param::MpcAccHor),
            jerk_mps3: self.get(Param::MpcJerkAuto),
            acc_rad_m: self.get(Param::NavAccRad),
            traj_p: self.get(Param::MpcXyTrajP),
        }
    }

    /// Battery failsafe thresholds (SoC): warning, Return, Land.
    pub fn battery_thresholds(&self) -> [f64; 3] {
        [Param::BatLowThr, Param::BatCritThr, Param::BatEmergenThr].map(|p| self.get(p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use droneport_model::Point;

    #[test]
    fn names_indices_and_defaults_are_px4s() {
        assert_eq!(Param::ALL.len(), PARAM_COUNT);
        for (i, p) in Param::ALL.into_iter().enumerate() {
            assert_eq!(p.index(), i);
            assert_eq!(Param::from_name(p.name()), Some(p));
        }
        assert_eq!(Param::from_name("NAV_DLL_ACT"), None);
        assert_eq!(Param::from_name("mpc_tko_speed"), None, "exact, as PX4");
        let d = Px4Params::default();
        assert_eq!(d.mission_rates(), PX4_AUTO_RATES);
        assert_eq!(d.takeoff_mps(), 1.5);
        let l = d.landing();
        assert_eq!(
            (l.fast_mps, l.land_mps, l.alt1_m, l.alt2_m),
            (1.5, f64::from(0.7f32), 10.0, 5.0)
        );
        assert_eq!(d.battery_thresholds()[0], f64::from(0.15f32));
        assert_eq!(d[Param::MpcLandCrwl], 0.3);
    }

    /// Nonsense (NaN, a zero speed, a negative height) flies PX4's default.
    #[test]
    fn values_outside_their_range_fly_the_default() {
        let mut p = Px4Params::default();
        p[Param::MpcZVAutoUp] = 0.0;
        p[Param::MpcLandAlt1] = -3.0;
        p[Param::MpcAccHor] = f32::NAN;
        assert_eq!(p.mission_rates().climb_mps, 3.0);
        assert_eq!(p.landing().alt1_m, 10.0);
        assert_eq!(p.cornering().acc_mps2, 3.0);
        assert!(p[Param::MpcAccHor].is_nan(), "kept as set");
    }

    /// The limits cap the auto rates and the take-off.
    #[test]
    fn max_velocities_cap_every_climb_and_descent() {
        let mut p = Px4Params::default();
        p[Param::MpcZVelMaxUp] = 1.0;
        p[Param::MpcZVelMaxDn] = 0.5;
        assert_eq!(
            p.mission_rates(),
            VerticalRates {
                climb_mps: 1.0,
                descent_mps: 0.5
            }
        );
        assert_eq!(p.takeoff_mps(), 1.0);
        let l = p.landing();
        assert_eq!((l.fast_mps, l.land_mps), (0.5, 0.5));
    }

    #[test]
    fn a_vehicle_with_rates_is_set_to_fly_them() {
        let f = FlightParams {
            speed_mps: 7.0,
            vertical: Some(VerticalRates {
                climb_mps: 4.0,
                descent_mps: 2.0,
            }),
            rtl_return_alt_m: 35.0,
        };
        let p = Px4Params::of(&f);
        assert_eq!(p.cruise_mps(), 7.0);
        assert_eq!(p.takeoff_mps(), 4.0);
        assert_eq!(p.mission_rates(), f.vertical.unwrap());
        assert!((p.landing().time_to_ground(20.0) - 10.0).abs() < 1e-9);
        assert_eq!(p.get(Param::RtlReturnAlt), 35.0);
        // A UAV without: PX4's defaults, its own speed.
        let mut u = droneport_model::Uav::on_points(
            1,
            6.0,
            600.0,
            1.0,
            vec![Point::zeros(), Point::new(10.0, 0.0, 10.0)],
        );
        u.vertical = None;
        let p = Px4Params::of_uav(&u);
        assert_eq!(p.cruise_mps(), 6.0);
        assert_eq!(p.mission_rates(), PX4_AUTO_RATES);
        assert_eq!(p.takeoff_mps(), 1.5);
    }
}

//! PX4's landing descent (NAV_LAND, AUTO.LAND, RTL's final descent), as
//! `FlightTaskAuto::_prepareLandSetpoints` flies it: the vertical speed is
//! `math::interpolate(dist_to_ground, MPC_LAND_ALT2, MPC_LAND_ALT1,
//! MPC_LAND_SPEED, <fast descent>)`, i.e. the fast rate above
//! MPC_LAND_ALT1 (10 m), slowing linearly with height to MPC_LAND_SPEED
//! (0.7 m/s) at MPC_LAND_ALT2 (5 m), and MPC_LAND_SPEED down to touchdown.
//! The fast rate is the lower of MPC_Z_V_AUTO_DN and MPC_Z_VEL_MAX_DN
//! (PX4 main reads the latter there, older PX4 the former, and the
//! trajectory is capped at the former; both default to 1.5 m/s). PX4's crawl below
//! MPC_LAND_ALT3 needs a distance sensor, which SITL's SIH has not: not
//! simulated. Vertical acceleration is not simulated either.
//!
//! The descent is integrated exactly (constant above ALT1 and below ALT2,
//! exponential in between, where the speed is linear in height), so the
//! step size never changes a landing's duration.

/// The speeds and heights of PX4's landing descent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandingProfile {
    /// Descent rate above `alt1_m` (MPC_Z_V_AUTO_DN), m/s.
    pub fast_mps: f64,
    /// Descent rate below `alt2_m` (MPC_LAND_SPEED), m/s.
    pub land_mps: f64,
    /// MPC_LAND_ALT1: where the slow-down starts, m above ground.
    pub alt1_m: f64,
    /// MPC_LAND_ALT2: where it reaches `land_mps`, m above ground.
    pub alt2_m: f64,
}

impl LandingProfile {
    /// One rate all the way down (a vehicle whose only descent rate is
    /// the scenario's `descent_mps`).
    pub fn constant(mps: f64) -> Self {
        LandingProfile {
            fast_mps: mps,
            land_mps: mps,
            alt1_m: 0.0,
            alt2_m: 0.0,
        }
    }

    /// PX4's vertical speed at `height` m above ground (its
    /// `math::interpolate`: `land_mps` at or below ALT2, `fast_mps` at or
    /// above ALT1, linear in between).
    pub fn speed_at(&self, height: f64) -> f64 {
        if height <= self.alt2_m {
            self.land_mps
        } else if height >= self.alt1_m {
            self.fast_mps
        } else {
            let f = (height - self.alt2_m) / (self.alt1_m - self.alt2_m);
            self.land_mps + f * (self.fast_mps - self.land_mps)
        }
    }

    /// Descends from `height` for at most `budget` s; returns the new
    /// height (0: touched down) and the time used.
    pub fn descend(&self, height: f64, budget: f64) -> (f64, f64) {
        let mut h = height.max(0.0);
        let mut left = budget.max(0.0);
        // Summed apart from `left`: `budget` may be huge (time_to_ground).
        let mut used = 0.0;
        let top = self.alt1_m.max(self.alt2_m);
        while h > 1e-12 && left > 0.0 {
            if h > top || h <= self.alt2_m {
                // Constant speed down to the next breakpoint.
                let (floor, v) = if h > top {
                    (top, self.fast_mps)
                } else {
                    (0.0, self.land_mps)
                };
                let need = (h - floor) / v;
                if need <= left {
                    h = floor;
                    left -= need;
                    used += need;
                } else {
                    h -= v * left;
                    used += left;
                    left = 0.0;
                }
            } else {
                // Between ALT2 and ALT1: v = land + k (h - alt2), so dv/dt
                // = -k v and v(t) = v0 e^(-k t).
                let k = (self.fast_mps - self.land_mps) / (self.alt1_m - self.alt2_m);
                let v0 = self.speed_at(h);
                let need = if k.abs() < 1e-12 {
                    (h - self.alt2_m) / v0
                } else {
                    (v0 / self.land_mps).ln() / k
                };
                if need <= left {
                    h = self.alt2_m;
                    left -= need;
                    used += need;
                } else {
                    h = if k.abs() < 1e-12 {
                        h - v0 * left
                    } else {
                        self.alt2_m + (v0 * (-k * left).exp() - self.land_mps) / k
                    };
                    used += left;
                    left = 0.0;
                }
            }
        }
        if h <= 1e-12 {
            h = 0.0;
        }
        (h, used)
    }

    /// Time to touchdown from `height`.
    pub fn time_to_ground(&self, height: f64) -> f64 {
        self.descend(height, f64::MAX / 4.0).1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px4() -> LandingProfile {
        LandingProfile {
            fast_mps: 1.5,
            land_mps: 0.7,
            alt1_m: 10.0,
            alt2_m: 5.0,
        }
    }

    #[test]
    fn speed_follows_px4s_interpolation() {
        let p = px4();
        assert_eq!(p.speed_at(30.0), 1.5);
        assert_eq!(p.speed_at(10.0), 1.5);
        assert!((p.speed_at(7.5) - 1.1).abs() < 1e-12);
        assert_eq!(p.speed_at(5.0), 0.7);
        assert_eq!(p.speed_at(0.3), 0.7);
    }

    /// 20 m: 10 m at 1.5 m/s, the slow-down zone (ln(1.5 / 0.7) / 0.16 s),
    /// 5 m at 0.7 m/s; integrating the speed in small steps agrees.
    #[test]
    fn time_to_ground_is_exact_and_step_independent() {
        let p = px4();
        let expect = 10.0 / 1.5 + (1.5f64 / 0.7).ln() / 0.16 + 5.0 / 0.7;
        assert!((p.time_to_ground(20.0) - expect).abs() < 1e-9);
        // Euler integration of dh/dt = -speed_at(h).
        let (mut h, mut t, dt) = (20.0, 0.0, 1e-5);
        while h > 0.0 {
            h -= p.speed_at(h) * dt;
            t += dt;
        }
        assert!((t - expect).abs() < 1e-3, "{t} vs {expect}");
        // Any split of the descent into steps lands at the same time.
        for step in [0.013, 0.1, 1.0, 7.0] {
            let (mut h, mut t) = (20.0, 0.0);
            while h > 0.0 {
                let (nh, used) = p.descend(h, step);
                assert!(used <= step + 1e-12 && nh < h);
                h = nh;
                t += used;
            }
            assert!((t - expect).abs() < 1e-9, "step {step}: {t}");
        }
        // Faster than MPC_LAND_SPEED all the way, slower than the fast rate.
        assert!(expect < 20.0 / 0.7 && expect > 20.0 / 1.5);
        // Below ALT2 only MPC_LAND_SPEED.
        assert!((p.time_to_ground(3.0) - 3.0 / 0.7).abs() < 1e-9);
    }

    #[test]
    fn constant_and_degenerate_profiles() {
        let c = LandingProfile::constant(1.0);
        assert!((c.time_to_ground(26.0) - 26.0).abs() < 1e-9);
        // ALT1 below ALT2: a step at ALT2, as PX4's interpolate.
        let step = LandingProfile {
            alt1_m: 2.0,
            ..px4()
        };
        assert!((step.time_to_ground(15.0) - (10.0 / 1.5 + 5.0 / 0.7)).abs() < 1e-9);
        // A fast rate slower than the landing speed speeds up near ground.
        let odd = LandingProfile {
            fast_mps: 0.5,
            ..px4()
        };
        let t = odd.time_to_ground(20.0);
        assert!(t > 5.0 / 0.7 + 10.0 / 0.7 && t < 20.0 / 0.5, "{t}");
        assert_eq!(px4().descend(0.0, 1.0), (0.0, 0.0));
    }
}

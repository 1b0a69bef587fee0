//! WGS84 geodetic coordinates to the scenario's local east-north-up frame.

use super::Point;
use map_3d::Ellipsoid;

/// The local frame tangent to the WGS84 ellipsoid at a geodetic origin.
#[derive(Debug, Clone, Copy)]
pub struct EnuFrame {
    lat0: f64,
    lon0: f64,
    h0: f64,
}

impl EnuFrame {
    /// Frame at `[lat_deg, lon_deg, h_m]` (ellipsoidal height).
    pub fn new(origin: [f64; 3]) -> Self {
        EnuFrame {
            lat0: origin[0],
            lon0: origin[1],
            h0: origin[2],
        }
    }

    /// A position whose altitude is metres above the origin's altitude, as
    /// FORMAT.md defines scenario and mission altitudes.
    ///
    /// ```
    /// use droneport_model::geo::EnuFrame;
    /// let park = EnuFrame::new([49.7206839, 13.3680989, 0.0]);
    /// let p = park.to_local(49.7206839, 13.3680989, 50.0);
    /// assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9 && (p.z - 50.0).abs() < 1e-9);
    /// ```
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64, alt_m: f64) -> Point {
        let (e, n, u) = map_3d::geodetic2enu(
            lat_deg.to_radians(),
            lon_deg.to_radians(),
            self.h0 + alt_m,
            self.lat0.to_radians(),
            self.lon0.to_radians(),
            self.h0,
            Ellipsoid::WGS84,
        );
        Point::new(e, n, u)
    }

    /// Inverse of [`EnuFrame::to_local`]: `[lat_deg, lon_deg, alt_m]`.
    pub fn to_geodetic(&self, p: &Point) -> [f64; 3] {
        let (lat, lon, h) = map_3d::enu2geodetic(
            p.x,
            p.y,
            p.z,
            self.lat0.to_radians(),
            self.lon0.to_radians(),
            self.h0,
            Ellipsoid::WGS84,
        );
        [lat.to_degrees(), lon.to_degrees(), h - self.h0]
    }
}

/// FORMAT.md's "valid position": finite, |lat| <= 90, |lon| <= 180 and not
/// lat = lon = 0 (how mission tools write "no position").
pub fn valid_position(lat: f64, lon: f64, alt: f64) -> bool {
    lat.is_finite()
        && lon.is_finite()
        && alt.is_finite()
        && lat.abs() <= 90.0
        && lon.abs() <= 180.0
        && !(lat == 0.0 && lon == 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An exact ECEF -> ENU conversion written out, to hold the crate to.
    fn enu_exact(o: [f64; 3], lat: f64, lon: f64, h: f64) -> [f64; 3] {
        let a = 6378137.0_f64;
        let f = 1.0 / 298.257223563;
        let e2 = f * (2.0 - f);
        let ecef = |lat: f64, lon: f64, h: f64| {
            let (la, lo) = (lat.to_radians(), lon.to_radians());
            let n = a / (1.0 - e2 * la.sin().powi(2)).sqrt();
            [
                (n + h) * la.cos() * lo.cos(),
                (n + h) * la.cos() * lo.sin(),
                (n * (1.0 - e2) + h) * la.sin(),
            ]
        };
        let p = ecef(lat, lon, h);
        let q = ecef(o[0], o[1], o[2]);
        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
        let (la, lo) = (o[0].to_radians(), o[1].to_radians());
        [
            -lo.sin() * d[0] + lo.cos() * d[1],
            -la.sin() * lo.cos() * d[0] - la.sin() * lo.sin() * d[1] + la.cos() * d[2],
            la.cos() * lo.cos() * d[0] + la.cos() * lo.sin() * d[1] + la.sin() * d[2],
        ]
    }

    #[test]
    fn matches_exact_conversion_within_a_nanometre_scale() {
        let o = [49.7206839, 13.3680989, 310.0];
        let f = EnuFrame::new(o);
        for &(lat, lon, alt) in &[
            (49.7218178, 13.3645208, 0.0),
            (49.7248833, 13.3643339, 50.0),
            (49.9, 13.9, 120.0),
        ] {
            let p = f.to_local(lat, lon, alt);
            let q = enu_exact(o, lat, lon, o[2] + alt);
            for i in 0..3 {
                assert!((p[i] - q[i]).abs() < 1e-6, "{p:?} vs {q:?}");
            }
        }
    }

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let f = EnuFrame::new([49.0, 13.0, 0.0]);
        let p = f.to_local(50.0, 13.0, 0.0);
        assert!((p.y - 111_200.0).abs() < 300.0, "{p:?}");
        assert!(p.x.abs() < 1e-6);
        // The ellipsoid curves away: a point 111 km north lies below the plane.
        assert!(p.z < -900.0);
    }

    #[test]
    fn round_trips() {
        let f = EnuFrame::new([49.72, 13.36, 0.0]);
        let p = f.to_local(49.73, 13.37, 50.0);
        let g = f.to_geodetic(&p);
        assert!((g[0] - 49.73).abs() < 1e-9 && (g[1] - 13.37).abs() < 1e-9);
        assert!((g[2] - 50.0).abs() < 1e-6);
    }

    #[test]
    fn valid_positions() {
        assert!(valid_position(49.7, 13.3, 50.0));
        assert!(!valid_position(0.0, 0.0, 50.0));
        assert!(!valid_position(f64::NAN, 13.3, 50.0));
        assert!(!valid_position(49.7, 13.3, f64::NAN));
        assert!(!valid_position(91.0, 13.3, 0.0));
        assert!(!valid_position(49.0, 181.0, 0.0));
    }
}

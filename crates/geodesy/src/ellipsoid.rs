//! The WGS-84 ellipsoid and exact geodetic <-> ECEF conversion.

use nalgebra::Vector3;

/// Semi-major axis (NIMA TR8350.2, table 3.1).
/// # Units
/// metres
pub const WGS84_A_M: f64 = 6_378_137.0;
/// Flattening (TR8350.2, table 3.1).
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// Semi-minor axis, derived.
/// # Units
/// metres
pub const WGS84_B_M: f64 = WGS84_A_M * (1.0 - WGS84_F);
/// First eccentricity squared, derived: f (2 - f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
/// Earth's gravitational constant, atmosphere included (TR8350.2, table 3.1).
/// # Units
/// m^3 s^-2
pub const WGS84_GM_M3PS2: f64 = 3.986_004_418e14;
/// Earth's rotation rate with respect to inertial space (TR8350.2, table 3.1).
/// # Units
/// rad s^-1
pub const EARTH_RATE_RADPS: f64 = 7.292_115e-5;

/// A point given by WGS-84 geodetic coordinates.
///
/// # Units
/// `lat_rad`, `lon_rad` in radians; `h_m` in metres above the WGS-84 ellipsoid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geodetic {
    /// Geodetic latitude, positive north.
    pub lat_rad: f64,
    /// Longitude, positive east.
    pub lon_rad: f64,
    /// Ellipsoidal height.
    pub h_m: f64,
}

impl Geodetic {
    /// A point from latitude and longitude in degrees and ellipsoidal height in metres.
    pub fn from_degrees(lat_deg: f64, lon_deg: f64, h_m: f64) -> Self {
        Self {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            h_m,
        }
    }

    /// Latitude in degrees.
    pub fn lat_deg(&self) -> f64 {
        self.lat_rad.to_degrees()
    }

    /// Longitude in degrees.
    pub fn lon_deg(&self) -> f64 {
        self.lon_rad.to_degrees()
    }

    /// The point's Earth-centred Earth-fixed position, metres.
    pub fn to_ecef(&self) -> Vector3<f64> {
        let (sin_lat, cos_lat) = self.lat_rad.sin_cos();
        let (sin_lon, cos_lon) = self.lon_rad.sin_cos();
        let r_e = prime_vertical_radius_m(self.lat_rad);
        Vector3::new(
            (r_e + self.h_m) * cos_lat * cos_lon,
            (r_e + self.h_m) * cos_lat * sin_lon,
            (r_e * (1.0 - WGS84_E2) + self.h_m) * sin_lat,
        )
    }

    /// The geodetic coordinates of an ECEF position, exact to well under a micrometre for any
    /// point outside a 50 km sphere about the Earth's centre.
    ///
    /// Bowring's iteration on the parametric latitude: each step gains about three orders of
    /// magnitude, and it stops at convergence. The height uses the formula that stays exact
    /// at the poles.
    pub fn from_ecef(p_in_e: &Vector3<f64>) -> Self {
        let (x, y, z) = (p_in_e.x, p_in_e.y, p_in_e.z);
        let lon_rad = y.atan2(x);
        let rho = x.hypot(y);
        let ep2 = WGS84_E2 / (1.0 - WGS84_E2);
        let mut beta = (WGS84_A_M * z).atan2(WGS84_B_M * rho);
        let mut lat_rad = 0.0;
        for _ in 0..10 {
            let (sb, cb) = beta.sin_cos();
            let new_lat =
                (z + ep2 * WGS84_B_M * sb.powi(3)).atan2(rho - WGS84_E2 * WGS84_A_M * cb.powi(3));
            let converged = (new_lat - lat_rad).abs() < 1e-15;
            lat_rad = new_lat;
            beta = ((1.0 - WGS84_F) * lat_rad.sin()).atan2(lat_rad.cos());
            if converged {
                break;
            }
        }
        let (sin_lat, cos_lat) = lat_rad.sin_cos();
        let r_e = prime_vertical_radius_m(lat_rad);
        let h_m = rho * cos_lat + z * sin_lat - WGS84_A_M * WGS84_A_M / r_e;
        Self {
            lat_rad,
            lon_rad,
            h_m,
        }
    }
}

/// Radius of curvature in the meridian (north-south), R_N = a (1 - e^2) / (1 - e^2 sin^2 lat)^1.5.
/// # Units
/// metres
pub fn meridian_radius_m(lat_rad: f64) -> f64 {
    let w2 = 1.0 - WGS84_E2 * lat_rad.sin().powi(2);
    WGS84_A_M * (1.0 - WGS84_E2) / (w2 * w2.sqrt())
}

/// Radius of curvature in the prime vertical (east-west), R_E = a / sqrt(1 - e^2 sin^2 lat).
/// # Units
/// metres
pub fn prime_vertical_radius_m(lat_rad: f64) -> f64 {
    WGS84_A_M / (1.0 - WGS84_E2 * lat_rad.sin().powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    // GeographicLib's CartConvert documentation example, confirmed with PROJ 9.1
    // (`echo 33.3 44.4 6000 | cs2cs -d 6 EPSG:4979 EPSG:4978`).
    #[test]
    fn geodetic_to_ecef_matches_published_example() {
        let p = Geodetic::from_degrees(33.3, 44.4, 6000.0).to_ecef();
        assert!((p.x - 3_816_209.604_493).abs() < 1e-5, "{p:?}");
        assert!((p.y - 3_737_108.550_254).abs() < 1e-5, "{p:?}");
        assert!((p.z - 3_485_109.572_568).abs() < 1e-5, "{p:?}");
    }

    #[test]
    fn ellipsoid_axes_land_on_the_axes() {
        let equator = Geodetic::from_degrees(0.0, 0.0, 0.0).to_ecef();
        assert!((equator - Vector3::new(WGS84_A_M, 0.0, 0.0)).norm() < 1e-9);
        let pole = Geodetic::from_degrees(90.0, 0.0, 0.0).to_ecef();
        assert!((pole.z - 6_356_752.314_245).abs() < 1e-6, "{pole:?}");
        assert!(pole.x.abs() < 1e-9);
    }

    #[test]
    fn ecef_round_trip_is_exact_everywhere_we_fly() {
        for lat in (-90i32..=90).step_by(5) {
            for h in [-430.0, 0.0, 1_250.0, 12_000.0, 400_000.0] {
                let g = Geodetic::from_degrees(lat as f64, 37.0 * lat as f64 / 9.0, h);
                let back = Geodetic::from_ecef(&g.to_ecef());
                assert!((back.lat_rad - g.lat_rad).abs() < 1e-13, "lat {lat} h {h}");
                assert!(
                    (back.h_m - g.h_m).abs() < 1e-6,
                    "lat {lat} h {h}: {}",
                    back.h_m
                );
                if lat.abs() < 90 {
                    let dlon = (back.lon_rad - g.lon_rad + std::f64::consts::PI)
                        .rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI;
                    assert!(dlon.abs() < 1e-13);
                }
            }
        }
    }

    #[test]
    fn radii_match_their_closed_forms_at_equator_and_pole() {
        // At the equator R_N = b^2 / a and R_E = a; at the pole both are a^2 / b.
        assert!((meridian_radius_m(0.0) - WGS84_B_M * WGS84_B_M / WGS84_A_M).abs() < 1e-6);
        assert!((prime_vertical_radius_m(0.0) - WGS84_A_M).abs() < 1e-9);
        let polar = WGS84_A_M * WGS84_A_M / WGS84_B_M;
        let half_pi = std::f64::consts::FRAC_PI_2;
        assert!((meridian_radius_m(half_pi) - polar).abs() < 1e-6);
        assert!((prime_vertical_radius_m(half_pi) - polar).abs() < 1e-6);
        // Published values: R_N(0) = 6,335,439.327 m, polar radius of curvature 6,399,593.626 m.
        assert!((meridian_radius_m(0.0) - 6_335_439.327).abs() < 1e-3);
        assert!((polar - 6_399_593.626).abs() < 1e-3);
    }
}

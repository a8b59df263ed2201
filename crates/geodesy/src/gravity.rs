//! WGS-84 normal gravity: Somigliana's closed formula on the ellipsoid, with the second-order
//! height correction of NIMA TR8350.2 (eq. 4-3).
//!
//! The normal gravity vector above the ellipsoid also tilts north by about
//! 8e-9 h sin(2 lat) m/s^2 (8 ug at 1 km): far below an HG1700's bias, so the vector here is
//! taken along the ellipsoidal normal. The simulator and the mechanization share this one
//! function, which the tests below pin to published values, so a mistake in it cannot hide
//! behind agreement between the two.

use nalgebra::Vector3;

use crate::ellipsoid::{EARTH_RATE_RADPS, WGS84_A_M, WGS84_B_M, WGS84_E2, WGS84_F, WGS84_GM_M3PS2};

/// Normal gravity at the equator (TR8350.2, table 3.4).
const GAMMA_EQUATOR_MPS2: f64 = 9.780_325_335_9;
/// Normal gravity at the poles (TR8350.2, table 3.4).
const GAMMA_POLE_MPS2: f64 = 9.832_184_937_8;

/// Magnitude of WGS-84 normal gravity (gravitation plus centrifugal) at a geodetic latitude and
/// ellipsoidal height.
///
/// # Units
/// `lat_rad` radians, `h_m` metres, result m s^-2.
pub fn normal_gravity_mps2(lat_rad: f64, h_m: f64) -> f64 {
    let sin2 = lat_rad.sin().powi(2);
    let k = WGS84_B_M * GAMMA_POLE_MPS2 / (WGS84_A_M * GAMMA_EQUATOR_MPS2) - 1.0;
    let on_ellipsoid = GAMMA_EQUATOR_MPS2 * (1.0 + k * sin2) / (1.0 - WGS84_E2 * sin2).sqrt();
    let m = EARTH_RATE_RADPS.powi(2) * WGS84_A_M.powi(2) * WGS84_B_M / WGS84_GM_M3PS2;
    let linear = 2.0 / WGS84_A_M * (1.0 + WGS84_F + m - 2.0 * WGS84_F * sin2) * h_m;
    let quadratic = 3.0 * h_m * h_m / (WGS84_A_M * WGS84_A_M);
    on_ellipsoid * (1.0 - linear + quadratic)
}

/// Normal gravity as a vector in the local NED frame: `[0, 0, g]`, pointing down.
///
/// # Units
/// m s^-2
pub fn gravity_ned_mps2(lat_rad: f64, h_m: f64) -> Vector3<f64> {
    Vector3::new(0.0, 0.0, normal_gravity_mps2(lat_rad, h_m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn somigliana_hits_published_equator_pole_and_mid_latitude_values() {
        assert!((normal_gravity_mps2(0.0, 0.0) - 9.780_325_335_9).abs() < 1e-10);
        let pole = normal_gravity_mps2(std::f64::consts::FRAC_PI_2, 0.0);
        assert!((pole - 9.832_184_937_8).abs() < 1e-9, "{pole}");
        // Between them, Somigliana's original form (a ge cos^2 + b gp sin^2) / sqrt(a^2 cos^2 +
        // b^2 sin^2), written independently of the k-form the code uses.
        for lat_deg in [15.0f64, 35.0, 45.0, 60.0, 80.0] {
            let (s, c) = lat_deg.to_radians().sin_cos();
            let (a, b) = (WGS84_A_M, WGS84_B_M);
            let original = (a * GAMMA_EQUATOR_MPS2 * c * c + b * GAMMA_POLE_MPS2 * s * s)
                / (a * a * c * c + b * b * s * s).sqrt();
            let ours = normal_gravity_mps2(lat_deg.to_radians(), 0.0);
            assert!(
                (ours - original).abs() < 1e-12,
                "{lat_deg}: {ours} vs {original}"
            );
        }
    }

    #[test]
    fn height_correction_gives_the_free_air_gradient() {
        // The classical free-air gradient, about 0.3086 mGal per metre at mid latitudes.
        let lat = 45f64.to_radians();
        let gradient = (normal_gravity_mps2(lat, 0.0) - normal_gravity_mps2(lat, 100.0)) / 100.0;
        assert!((gradient / 1e-5 - 0.3086).abs() < 0.0005, "{gradient}");
        // The second-order term is 3 h^2 / a^2 g0: about 7.2e-5 m/s^2 at 10 km.
        let h = 10_000.0;
        let g0 = normal_gravity_mps2(lat, 0.0);
        let curvature = normal_gravity_mps2(lat, h) + normal_gravity_mps2(lat, -h) - 2.0 * g0;
        let expected = 2.0 * 3.0 * h * h / (WGS84_A_M * WGS84_A_M) * g0;
        assert!(
            (curvature - expected).abs() < 1e-12,
            "{curvature} vs {expected}"
        );
    }

    #[test]
    fn gravity_points_down() {
        let g = gravity_ned_mps2(0.6, 1000.0);
        assert_eq!(g.x, 0.0);
        assert_eq!(g.y, 0.0);
        assert!(g.z > 9.7);
    }
}

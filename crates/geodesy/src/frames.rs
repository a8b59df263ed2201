//! Local North-East-Down frames, rotation rates, and geodesics.

use geographiclib_rs::{Geodesic, InverseGeodesic};
use nalgebra::{Matrix3, Vector3};

use crate::ellipsoid::{meridian_radius_m, prime_vertical_radius_m, Geodetic, EARTH_RATE_RADPS};

/// The rotation C_e^n that takes ECEF vectors into the NED frame at a latitude and longitude:
/// v_in_n = C_e^n v_in_e.
pub fn rot_ecef_to_ned(lat_rad: f64, lon_rad: f64) -> Matrix3<f64> {
    let (sl, cl) = lat_rad.sin_cos();
    let (so, co) = lon_rad.sin_cos();
    Matrix3::new(
        -sl * co,
        -sl * so,
        cl, //
        -so,
        co,
        0.0, //
        -cl * co,
        -cl * so,
        -sl,
    )
}

/// Earth's rotation with respect to inertial space, in the NED frame at a latitude:
/// ω_ie^n = Ω [cos lat, 0, -sin lat].
///
/// # Units
/// rad s^-1
pub fn earth_rate_ned_radps(lat_rad: f64) -> Vector3<f64> {
    Vector3::new(
        EARTH_RATE_RADPS * lat_rad.cos(),
        0.0,
        -EARTH_RATE_RADPS * lat_rad.sin(),
    )
}

/// The transport rate ω_en^n: how fast the NED frame turns as the vehicle moves over the
/// curved ellipsoid at velocity `v_ned_mps`.
///
/// # Units
/// `lat_rad` radians, `h_m` metres, `v_ned_mps` m s^-1, result rad s^-1.
pub fn transport_rate_ned_radps(lat_rad: f64, h_m: f64, v_ned_mps: &Vector3<f64>) -> Vector3<f64> {
    let r_n = meridian_radius_m(lat_rad) + h_m;
    let r_e = prime_vertical_radius_m(lat_rad) + h_m;
    Vector3::new(
        v_ned_mps.y / r_e,
        -v_ned_mps.x / r_n,
        -v_ned_mps.y * lat_rad.tan() / r_e,
    )
}

/// A fixed local tangent (NED) frame anchored at an origin on WGS-84: the package's local
/// frame and the n' frame of the thesis. Exact in both directions (it goes through ECEF).
#[derive(Clone, Copy, Debug)]
pub struct LocalTangentFrame {
    origin: Geodetic,
    origin_in_e: Vector3<f64>,
    rot_e_to_n: Matrix3<f64>,
}

impl LocalTangentFrame {
    /// The NED frame whose origin is `origin`.
    pub fn new(origin: Geodetic) -> Self {
        Self {
            origin,
            origin_in_e: origin.to_ecef(),
            rot_e_to_n: rot_ecef_to_ned(origin.lat_rad, origin.lon_rad),
        }
    }

    /// The frame's origin.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// The rotation C_e^n of this frame.
    pub fn rot_ecef_to_ned(&self) -> Matrix3<f64> {
        self.rot_e_to_n
    }

    /// A geodetic point's position in this frame, metres north, east and down of the origin.
    pub fn ned_of(&self, point: &Geodetic) -> Vector3<f64> {
        self.rot_e_to_n * (point.to_ecef() - self.origin_in_e)
    }

    /// The rotation from the NED frame at `point` to this frame: the two differ by the
    /// meridian convergence and the change in the vertical between them.
    pub fn rot_ned_at_to_local(&self, point: &Geodetic) -> Matrix3<f64> {
        self.rot_e_to_n * rot_ecef_to_ned(point.lat_rad, point.lon_rad).transpose()
    }

    /// The geodetic coordinates of a position given in this frame (metres NED).
    pub fn geodetic_of(&self, p_in_ned_m: &Vector3<f64>) -> Geodetic {
        Geodetic::from_ecef(&(self.origin_in_e + self.rot_e_to_n.transpose() * p_in_ned_m))
    }
}

/// The solution of the inverse geodesic problem between two points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeodesicInverse {
    /// Length of the shortest path on the ellipsoid, metres.
    pub distance_m: f64,
    /// Azimuth of the path at the first point, degrees clockwise from north.
    pub azimuth1_deg: f64,
    /// Azimuth of the path at the second point (forward), degrees clockwise from north.
    pub azimuth2_deg: f64,
}

/// Distance and azimuths of the geodesic between two points on the WGS-84 ellipsoid (heights
/// are ignored), accurate to nanometres (Karney, "Algorithms for geodesics", 2013).
pub fn geodesic_inverse(from: &Geodetic, to: &Geodetic) -> GeodesicInverse {
    let (distance_m, azimuth1_deg, azimuth2_deg, _arc_deg): (f64, f64, f64, f64) =
        Geodesic::wgs84().inverse(from.lat_deg(), from.lon_deg(), to.lat_deg(), to.lon_deg());
    GeodesicInverse {
        distance_m,
        azimuth1_deg,
        azimuth2_deg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ned_rotation_is_orthonormal_and_points_the_right_way() {
        let c = rot_ecef_to_ned(0.0, 0.0);
        // At (0, 0): north is +Z, east is +Y, down is -X in ECEF.
        assert_eq!(c * Vector3::z(), Vector3::new(1.0, 0.0, 0.0));
        assert_eq!(c * Vector3::y(), Vector3::new(0.0, 1.0, 0.0));
        assert_eq!(c * Vector3::x(), Vector3::new(0.0, 0.0, -1.0));
        let c = rot_ecef_to_ned(0.7, -2.1);
        assert!((c * c.transpose() - Matrix3::identity()).norm() < 1e-15);
        assert!((c.determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn earth_rate_has_the_right_magnitude_and_sign() {
        let w = earth_rate_ned_radps(35f64.to_radians());
        assert!((w.norm() - 7.292_115e-5).abs() < 1e-18);
        assert!(
            w.x > 0.0 && w.z < 0.0,
            "north and up in the northern hemisphere"
        );
    }

    #[test]
    fn transport_rate_of_eastward_flight_on_the_equator_is_v_over_r() {
        let w = transport_rate_ned_radps(0.0, 0.0, &Vector3::new(0.0, 100.0, 0.0));
        assert!((w.x - 100.0 / 6_378_137.0).abs() < 1e-18);
        assert!(w.y.abs() < 1e-20 && w.z.abs() < 1e-20);
        let w = transport_rate_ned_radps(0.0, 0.0, &Vector3::new(100.0, 0.0, 0.0));
        assert!((w.y + 100.0 / 6_335_439.327).abs() < 1e-14);
    }

    #[test]
    fn local_frame_places_offsets_where_the_radii_say() {
        let origin = Geodetic::from_degrees(34.9, -117.9, 700.0);
        let frame = LocalTangentFrame::new(origin);
        // One arc-second north is R_N * (1/3600 deg) to first order.
        let north = Geodetic::from_degrees(34.9 + 1.0 / 3600.0, -117.9, 700.0);
        let p = frame.ned_of(&north);
        let expected = (meridian_radius_m(origin.lat_rad) + 700.0) * (1.0f64 / 3600.0).to_radians();
        assert!((p.x - expected).abs() < 1e-3, "{p:?} vs {expected}");
        assert!(p.y.abs() < 1e-9);
        // 1 km straight up is -1000 m down.
        let up = frame.ned_of(&Geodetic {
            h_m: 1700.0,
            ..origin
        });
        assert!((up - Vector3::new(0.0, 0.0, -1000.0)).norm() < 1e-9);
        let round = frame.geodetic_of(&Vector3::new(5000.0, -3000.0, 200.0));
        assert!((frame.ned_of(&round) - Vector3::new(5000.0, -3000.0, 200.0)).norm() < 1e-8);
    }

    #[test]
    fn ned_at_a_point_turns_into_the_local_frame_by_the_convergence() {
        let frame = LocalTangentFrame::new(Geodetic::from_degrees(34.9, -117.9, 700.0));
        assert!((frame.rot_ned_at_to_local(&frame.origin()) - Matrix3::identity()).norm() < 1e-15);
        // 10 km east, down points back toward the origin's side by 10 km / R, and north has
        // turned west by sin(lat) times the longitude change (meridians converge poleward).
        let east = frame.geodetic_of(&Vector3::new(0.0, 10_000.0, 0.0));
        let c = frame.rot_ned_at_to_local(&east);
        let down_there = c * Vector3::z();
        let tilt = down_there.y.atan2(down_there.z);
        let expected_tilt = 10_000.0 / (prime_vertical_radius_m(34.9f64.to_radians()) + 700.0);
        assert!(
            (tilt + expected_tilt).abs() < 2e-7,
            "{tilt} vs {expected_tilt}"
        );
        let north_there = c * Vector3::x();
        let convergence = north_there.y.atan2(north_there.x);
        let dlon = (east.lon_deg() + 117.9).to_radians();
        assert!(
            (convergence + dlon * 34.9f64.to_radians().sin()).abs() < 1e-6,
            "{convergence}"
        );
    }

    // The inverse-problem example of GeographicLib's documentation: Wellington to Salamanca.
    #[test]
    fn geodesic_inverse_matches_karneys_worked_example() {
        let inv = geodesic_inverse(
            &Geodetic::from_degrees(-41.32, 174.81, 0.0),
            &Geodetic::from_degrees(40.96, -5.50, 0.0),
        );
        assert!((inv.distance_m - 19_959_679.267).abs() < 1e-3, "{inv:?}");
        assert!((inv.azimuth1_deg - 161.067_669_986).abs() < 1e-8, "{inv:?}");
        assert!((inv.azimuth2_deg - 18.825_195_123).abs() < 1e-8, "{inv:?}");
    }
}

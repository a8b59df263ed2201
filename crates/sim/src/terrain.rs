//! A synthetic terrain with a known answer: rolling hills from a few plane waves, with exact
//! ray casting. Stands in for a DEM until the world compiler supplies one.

use nalgebra::Vector3;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vanspr_geodesy::{meridian_radius_m, prime_vertical_radius_m, Geodetic};

/// Terrain height above the WGS-84 ellipsoid as a sum of plane waves over a site.
///
/// # Units
/// Heights metres (WGS-84 ellipsoidal); wave numbers rad/m over local north/east metres.
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticTerrain {
    origin: Geodetic,
    metres_per_rad_lat: f64,
    metres_per_rad_lon: f64,
    waves: Vec<(f64, f64, f64, f64)>,
}

impl SyntheticTerrain {
    /// Rolling terrain about `base_h_m` at the site: six waves of 5 to 40 m amplitude and
    /// 0.8 to 6 km wavelength, drawn from `seed`.
    pub fn rolling(site_lat_deg: f64, site_lon_deg: f64, base_h_m: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform =
            || rand_distr::Distribution::<f64>::sample(&rand_distr::StandardUniform, &mut rng);
        let waves = (0..6)
            .map(|i| {
                let amplitude = 40.0 / (1.0 + i as f64) + 5.0 * uniform();
                let wavelength = 6000.0 / (1.0 + i as f64 * 0.9) + 300.0 * uniform();
                let direction = std::f64::consts::TAU * uniform();
                let k = std::f64::consts::TAU / wavelength;
                (
                    amplitude,
                    k * direction.cos(),
                    k * direction.sin(),
                    std::f64::consts::TAU * uniform(),
                )
            })
            .collect();
        Self::from_waves(site_lat_deg, site_lon_deg, base_h_m, waves)
    }

    /// Flat terrain at `h_m`.
    pub fn flat(site_lat_deg: f64, site_lon_deg: f64, h_m: f64) -> Self {
        Self::from_waves(site_lat_deg, site_lon_deg, h_m, vec![])
    }

    fn from_waves(
        lat_deg: f64,
        lon_deg: f64,
        base_h_m: f64,
        waves: Vec<(f64, f64, f64, f64)>,
    ) -> Self {
        let origin = Geodetic::from_degrees(lat_deg, lon_deg, base_h_m);
        Self {
            origin,
            metres_per_rad_lat: meridian_radius_m(origin.lat_rad),
            metres_per_rad_lon: prime_vertical_radius_m(origin.lat_rad) * origin.lat_rad.cos(),
            waves,
        }
    }

    /// Local north and east coordinates of a latitude and longitude (the terrain's own map
    /// projection: plate carrée scaled at the site).
    pub fn north_east_m(&self, lat_rad: f64, lon_rad: f64) -> (f64, f64) {
        (
            (lat_rad - self.origin.lat_rad) * self.metres_per_rad_lat,
            (lon_rad - self.origin.lon_rad) * self.metres_per_rad_lon,
        )
    }

    /// Terrain height at a latitude and longitude, metres above the ellipsoid.
    pub fn height_m(&self, lat_rad: f64, lon_rad: f64) -> f64 {
        let (n, e) = self.north_east_m(lat_rad, lon_rad);
        self.origin.h_m
            + self
                .waves
                .iter()
                .map(|(a, kn, ke, phase)| a * (kn * n + ke * e + phase).sin())
                .sum::<f64>()
    }

    /// The first point where the ray from `origin_e` along `dir_e` (ECEF) meets the terrain,
    /// within `max_range_m`: marched in steps of 1 % of the range (at least 5 m), then bisected
    /// to a millimetre.
    pub fn intersect(
        &self,
        origin_e: &Vector3<f64>,
        dir_e: &Vector3<f64>,
        max_range_m: f64,
    ) -> Option<Vector3<f64>> {
        let dir = dir_e.normalize();
        let above = |s: f64| {
            let p = Geodetic::from_ecef(&(origin_e + dir * s));
            p.h_m - self.height_m(p.lat_rad, p.lon_rad)
        };
        if above(0.0) <= 0.0 {
            return None;
        }
        let mut far = 0.0;
        while far < max_range_m {
            let mut near = far;
            far += (far * 0.01).max(5.0);
            if above(far) <= 0.0 {
                for _ in 0..40 {
                    let mid = 0.5 * (near + far);
                    if above(mid) > 0.0 {
                        near = mid
                    } else {
                        far = mid
                    }
                }
                return Some(origin_e + dir * far);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ray_straight_down_meets_the_terrain_under_it() {
        let terrain = SyntheticTerrain::rolling(35.0, -117.0, 700.0, 4);
        let above = Geodetic::from_degrees(35.01, -117.02, 3000.0);
        let down = -above.to_ecef().normalize();
        let hit = Geodetic::from_ecef(
            &terrain
                .intersect(&above.to_ecef(), &down, 10_000.0)
                .expect("hits"),
        );
        assert!((hit.h_m - terrain.height_m(hit.lat_rad, hit.lon_rad)).abs() < 0.01);
        assert!((hit.lat_deg() - 35.01).abs() < 1e-4);
        assert!(
            terrain
                .intersect(&above.to_ecef(), &(-down), 10_000.0)
                .is_none(),
            "a ray to the sky"
        );
    }

    #[test]
    fn flat_terrain_has_its_height_everywhere() {
        let t = SyntheticTerrain::flat(10.0, 10.0, 123.0);
        assert_eq!(t.height_m(0.2, 0.1), 123.0);
    }
}

//! Errors of a world model's point positions, shared and individual: the tight update's test data.

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use vanspr_runlog::LandmarkAccuracy;

use crate::standard_normal;

/// One draw of a map's errors: a site-wide horizontal shift, a smooth vertical bias field,
/// and each point's own error.
///
/// The vertical field is a random Fourier sum with a squared-exponential covariance of the
/// stated correlation length (Rahimi and Recht 2007): 64 waves with wave vectors drawn from
/// N(0, 1/L^2) per axis.
#[derive(Clone, Debug)]
pub struct MapErrors {
    /// The shift, north and east, metres: map = true - shift (true = map + shift).
    pub shift_ne_m: [f64; 2],
    waves: Vec<(f64, f64, f64)>,
    vertical_sigma_m: f64,
    point_sigma_m: f64,
}

impl MapErrors {
    /// Draw a map's errors with the stated accuracy.
    pub fn draw(accuracy: &LandmarkAccuracy, rng: &mut ChaCha8Rng) -> Self {
        let shift_ne_m = [
            accuracy.horizontal_shift_sigma_m * standard_normal(rng),
            accuracy.horizontal_shift_sigma_m * standard_normal(rng),
        ];
        let length = accuracy.vertical_bias_correlation_m.max(1.0);
        let waves = (0..64)
            .map(|_| {
                let phase = std::f64::consts::TAU
                    * rand_distr::Distribution::<f64>::sample(&rand_distr::StandardUniform, rng);
                (
                    standard_normal(rng) / length,
                    standard_normal(rng) / length,
                    phase,
                )
            })
            .collect();
        Self {
            shift_ne_m,
            waves,
            vertical_sigma_m: accuracy.vertical_bias_sigma_m,
            point_sigma_m: accuracy.point_sigma_m,
        }
    }

    /// The smooth vertical bias at local north/east metres: map height minus true height.
    pub fn vertical_bias_m(&self, north_m: f64, east_m: f64) -> f64 {
        let scale = self.vertical_sigma_m * (2.0 / self.waves.len() as f64).sqrt();
        scale
            * self
                .waves
                .iter()
                .map(|(kn, ke, phase)| (kn * north_m + ke * east_m + phase).cos())
                .sum::<f64>()
    }

    /// Map position minus true position, NED metres, for a point at local north/east: the
    /// shared errors plus a fresh draw of the point's own.
    pub fn point_error_ned(&self, north_m: f64, east_m: f64, rng: &mut ChaCha8Rng) -> Vector3<f64> {
        let own = Vector3::from_fn(|_, _| self.point_sigma_m * standard_normal(rng));
        Vector3::new(
            -self.shift_ne_m[0],
            -self.shift_ne_m[1],
            -self.vertical_bias_m(north_m, east_m),
        ) + own
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::SeedableRng;

    #[test]
    fn the_vertical_field_has_its_sigma_and_correlation_length() {
        let accuracy = LandmarkAccuracy {
            pixel_sigma_px: 1.0,
            horizontal_shift_sigma_m: 2.0,
            vertical_bias_sigma_m: 1.5,
            vertical_bias_correlation_m: 300.0,
            point_sigma_m: 0.3,
        };
        let (mut var, mut cov_near, mut cov_far, mut n) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..200 {
            let map = MapErrors::draw(&accuracy, &mut ChaCha8Rng::seed_from_u64(seed));
            let (a, b, c) = (
                map.vertical_bias_m(0.0, 0.0),
                map.vertical_bias_m(300.0, 0.0),
                map.vertical_bias_m(3000.0, 0.0),
            );
            var += a * a;
            cov_near += a * b;
            cov_far += a * c;
            n += 1.0;
        }
        let sigma = (var / n).sqrt();
        assert!((sigma - 1.5).abs() < 0.2, "{sigma}");
        // Squared-exponential: correlation exp(-1/2) = 0.61 at one length, ~0 at ten.
        assert!(((cov_near / var) - 0.61).abs() < 0.15, "{}", cov_near / var);
        assert!((cov_far / var).abs() < 0.2, "{}", cov_far / var);
    }
}

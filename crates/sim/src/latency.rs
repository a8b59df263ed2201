//! Frame time-stamp latency (thesis 4.3.3): stamps come late by a skewed, per-frame delay.

use rand_chacha::ChaCha8Rng;

use crate::standard_normal;

/// Per-frame latency: a flight-wide mean plus skewed jitter.
///
/// The thesis measured, on the ground, 0.077 s mean, 0.044 s standard deviation, 0.036 s
/// minimum and 0.561 s maximum over 163 frames, and found the in-flight mean "different
/// (shorter)" without measuring it. So each flight draws its own mean about the ground value
/// (sigma `flight_mean_sigma_s`), and each frame adds a shifted-lognormal jitter with the
/// ground distribution's spread and floor, clipped at its maximum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatencyModel {
    /// Ground-measured mean, s.
    pub ground_mean_s: f64,
    /// Sigma of a flight's mean about it, s.
    pub flight_mean_sigma_s: f64,
    /// Per-frame standard deviation, s.
    pub jitter_sd_s: f64,
    /// Smallest latency above a flight's mean minus its jitter's mean, s.
    pub floor_s: f64,
    /// Largest latency, s.
    pub max_s: f64,
}

impl LatencyModel {
    /// The thesis's numbers.
    pub fn thesis() -> Self {
        Self {
            ground_mean_s: 0.077,
            flight_mean_sigma_s: 0.015,
            jitter_sd_s: 0.044,
            floor_s: 0.036,
            max_s: 0.561,
        }
    }

    /// A flight's mean latency.
    pub fn draw_flight_mean(&self, rng: &mut ChaCha8Rng) -> f64 {
        (self.ground_mean_s + self.flight_mean_sigma_s * standard_normal(rng))
            .max(self.floor_s + 0.005)
    }

    /// One frame's latency for a flight whose mean is `flight_mean_s`.
    pub fn draw_frame(&self, flight_mean_s: f64, rng: &mut ChaCha8Rng) -> f64 {
        if self.jitter_sd_s == 0.0 {
            return flight_mean_s;
        }
        // Lognormal X with the jitter's mean m and sd s: sigma^2 = ln(1 + s^2/m^2).
        let m = self.ground_mean_s - self.floor_s;
        let sigma2 = (1.0 + (self.jitter_sd_s / m).powi(2)).ln();
        let x = (m.ln() - sigma2 / 2.0 + sigma2.sqrt() * standard_normal(rng)).exp();
        (flight_mean_s - m + x).clamp(0.0, self.max_s)
    }
}

/// The stamp a logger writes for a frame captured `capture_s` after `t0_ns` and delivered
/// `latency_s` later: frames are stamped in arrival order, so a stamp never goes backwards
/// (at least 1 ms after `last_stamp_ns`).
pub fn logged_stamp_ns(t0_ns: i64, capture_s: f64, latency_s: f64, last_stamp_ns: i64) -> i64 {
    (t0_ns + ((capture_s + latency_s) * 1e9).round() as i64).max(last_stamp_ns + 1_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::SeedableRng;

    #[test]
    fn frames_reproduce_the_ground_statistics() {
        let model = LatencyModel::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let draws: Vec<f64> = (0..20_000)
            .map(|_| model.draw_frame(0.077, &mut rng))
            .collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let sd =
            (draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / draws.len() as f64).sqrt();
        let min = draws.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!((mean - 0.077).abs() < 0.002, "{mean}");
        assert!((sd - 0.044).abs() < 0.004, "{sd}");
        assert!(min > 0.036, "{min}");
        // Skewed: the median sits below the mean.
        let mut sorted = draws.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(sorted[sorted.len() / 2] < mean - 0.005);
    }
}

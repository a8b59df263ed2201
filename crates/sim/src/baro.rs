//! A barometer as a real one reads: pressure altitude that stands off the ellipsoidal height by
//! the geoid and the day's pressure, scales height changes by the air's departure from the
//! standard temperature, drifts with the weather, and is noisy.

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;
use vanspr_runlog::{BaroBiasSample, BaroMeasurement, BaroSample, BaroSensor, BaroStream};

use crate::profile::FlightProfile;
use crate::run::truth_at;

/// What the simulated barometer is, and what its sensor file states (the same values: the
/// file is honest).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaroSimSpec {
    /// Samples per second.
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// White noise of one sample, metres.
    #[serde(default = "default_noise_m")]
    pub noise_m: f64,
    /// The offset's Gauss-Markov drift: sigma, metres, and time constant, seconds.
    #[serde(default = "default_bias_sigma_m")]
    pub bias_sigma_m: f64,
    /// See `bias_sigma_m`.
    #[serde(default = "default_bias_tau_s")]
    pub bias_tau_s: f64,
    /// The sigma of the scale error (a ratio), drawn once per run.
    #[serde(default = "default_scale_sigma")]
    pub scale_sigma: f64,
    /// The sigma of the offset at the start (the geoid's height and the day's pressure),
    /// metres, drawn once per run; the filter finds it from the first sample.
    #[serde(default = "default_offset_sigma_m")]
    pub offset_sigma_m: f64,
}

fn default_rate_hz() -> f64 {
    20.0
}
fn default_noise_m() -> f64 {
    1.0
}
fn default_bias_sigma_m() -> f64 {
    10.0
}
fn default_bias_tau_s() -> f64 {
    1800.0
}
fn default_scale_sigma() -> f64 {
    vanspr_runlog::DEFAULT_BARO_SCALE_SIGMA
}
fn default_offset_sigma_m() -> f64 {
    30.0
}

impl Default for BaroSimSpec {
    /// A MEMS barometer on a light aircraft's static port: 20 Hz, 1 m of noise (the port's
    /// airflow as much as the sensor), 10 m of weather drift over half an hour, a day 10 K off
    /// the standard temperature, and 30 m of offset at the start.
    fn default() -> Self {
        Self {
            rate_hz: default_rate_hz(),
            noise_m: default_noise_m(),
            bias_sigma_m: default_bias_sigma_m(),
            bias_tau_s: default_bias_tau_s(),
            scale_sigma: default_scale_sigma(),
            offset_sigma_m: default_offset_sigma_m(),
        }
    }
}

/// The barometer's stream over `profile` from `t0_ns`, drawn from `seed`; the handoff's stated
/// height `handoff_h_m` fixes what the filter's bias state means. Also the true bias at each
/// sample and the true scale error.
pub fn simulate_baro(
    profile: &FlightProfile,
    t0_ns: i64,
    spec: &BaroSimSpec,
    handoff_h_m: f64,
    seed: u64,
) -> (BaroStream, Vec<BaroBiasSample>, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xBA40_5EED);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let offset_m = spec.offset_sigma_m * normal();
    let scale = spec.scale_sigma * normal();
    let period_s = 1.0 / spec.rate_hz;
    let decay = (-period_s / spec.bias_tau_s).exp();
    let mut drift_m = spec.bias_sigma_m * normal();
    let start_h_m = truth_at(profile, t0_ns, 0.0).h_m;
    let count = (profile.duration_s / period_s).floor() as usize;
    let mut samples = Vec::with_capacity(count + 1);
    let mut truth = Vec::with_capacity(count + 1);
    for k in 0..=count {
        let t_s = k as f64 * period_s;
        let pose = truth_at(profile, t0_ns, t_s);
        let clean_m = start_h_m + offset_m + drift_m + (1.0 + scale) * (pose.h_m - start_h_m);
        samples.push(BaroSample {
            t_ns: pose.t_ns,
            pressure_altitude_m: clean_m + spec.noise_m * normal(),
        });
        // The filter's bias: z = h + b + k (h - h_handoff), noise aside.
        truth.push(BaroBiasSample {
            t_ns: pose.t_ns,
            bias_m: clean_m - pose.h_m - scale * (pose.h_m - handoff_h_m),
        });
        drift_m = drift_m * decay + spec.bias_sigma_m * (1.0 - decay * decay).sqrt() * normal();
    }
    let stream = BaroStream {
        sensor: BaroSensor {
            rate_hz: spec.rate_hz,
            measurement: BaroMeasurement::PressureAltitude,
            altitude_noise_m: spec.noise_m,
            bias_sigma_m: spec.bias_sigma_m,
            bias_tau_s: spec.bias_tau_s,
            scale_sigma: Some(spec.scale_sigma),
        },
        samples,
    };
    (stream, truth, scale)
}

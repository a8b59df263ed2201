//! The barometer as a measurement: each sample's pressure altitude against the state's height
//! plus the barometer's bias and its scale error times the height gained since the handoff,
//! both states of their own (z = h + b + k (h - h_handoff) + n).
//!
//! The bias (pressure altitude minus ellipsoidal height) is found from the sample nearest the
//! handoff, so its error starts as the handoff's height error, and that sample is spent. It
//! then drifts as a random walk with the increments of the Gauss-Markov process
//! `baro0/sensor.yaml` states (2 sigma^2 / tau per second): a flight is short beside the
//! weather's hours, and a decay toward zero would pull a real offset of tens of metres away.
//! A sample lands between filter steps; its height is the state's moved back along the
//! vertical velocity to the sample's time.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use vanspr_runlog::{BaroSample, RunLog};
use vanspr_ukf::{chi_square_quantile, BaroBiasPrior, Measurement, Ukf};

use crate::options::RunOptions;

/// The furthest the sample that fixes the bias may lie from the handoff, ns.
const MOST_START_SAMPLE_OFFSET_NS: i64 = 1_000_000_000;
/// The NIS gate's probability: a sample beyond it is refused as an outlier (a gust on the
/// static port, a pressure step as the gear comes down).
const NIS_GATE_PROBABILITY: f64 = 0.999;

/// Whether a run with `options` uses `log`'s barometer: asked for, and a sample lies within
/// 1 s of the handoff to fix its bias.
pub fn uses_baro(log: &RunLog, options: &RunOptions) -> bool {
    options.baro && start_sample(log).is_some()
}

/// The sample nearest the handoff, within [`MOST_START_SAMPLE_OFFSET_NS`].
fn start_sample(log: &RunLog) -> Option<(usize, BaroSample)> {
    let samples = &log.baro.as_ref()?.samples;
    let handoff_ns = log.run.init.timestamp_ns;
    let after = samples.partition_point(|s| s.t_ns < handoff_ns);
    [after.checked_sub(1), Some(after)]
        .into_iter()
        .flatten()
        .filter_map(|i| samples.get(i).map(|s| (i, *s)))
        .min_by_key(|(_, s)| (s.t_ns - handoff_ns).abs())
        .filter(|(_, s)| (s.t_ns - handoff_ns).abs() <= MOST_START_SAMPLE_OFFSET_NS)
}

/// What the barometer did in a run, for `summary.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BaroSummary {
    /// Samples applied.
    pub accepted: usize,
    /// Samples refused by the NIS gate.
    pub rejected: usize,
    /// The bias at the handoff and at the end, metres, and its final sigma.
    pub bias_start_m: f64,
    /// See `bias_start_m`.
    pub bias_end_m: f64,
    /// See `bias_start_m`.
    pub bias_end_sigma_m: f64,
    /// The scale error at the end (a ratio), and its sigma.
    pub scale_end: f64,
    /// See `scale_end`.
    pub scale_end_sigma: f64,
}

/// The barometer's samples after the one spent on the bias, applied as the filter reaches them.
pub struct BaroAiding<'a> {
    samples: &'a [BaroSample],
    /// The height the scale error is reckoned from: the handoff's.
    reference_height_m: f64,
    next: usize,
    noise_m: f64,
    drift_variance_per_s: f64,
    gate: f64,
    summary: BaroSummary,
}

impl<'a> BaroAiding<'a> {
    /// The bias's prior and the samples after it, where [`uses_baro`] holds.
    pub fn start(log: &'a RunLog) -> Option<(BaroBiasPrior, Self)> {
        let baro = log.baro.as_ref()?;
        let (index, sample) = start_sample(log)?;
        let init = &log.run.init;
        // The handoff's height at the sample's time, moved along its vertical velocity.
        let dt_s = (init.timestamp_ns - sample.t_ns) as f64 * 1e-9;
        let height_then_m = init.h_m + init.vel_ned_mps[2] * dt_s;
        let mean_m = sample.pressure_altitude_m - height_then_m;
        let sensor = &baro.sensor;
        let prior = BaroBiasPrior {
            mean_m,
            sample_noise_m: sensor.altitude_noise_m,
            scale_sigma: sensor.scale_sigma(),
        };
        let aiding = Self {
            samples: &baro.samples,
            reference_height_m: init.h_m,
            next: index + 1,
            noise_m: sensor.altitude_noise_m,
            drift_variance_per_s: 2.0 * sensor.bias_sigma_m.powi(2) / sensor.bias_tau_s,
            gate: chi_square_quantile(NIS_GATE_PROBABILITY, 1.0),
            summary: BaroSummary {
                bias_start_m: mean_m,
                ..BaroSummary::default()
            },
        };
        Some((prior, aiding))
    }

    /// After a propagation step of `dt_s`: the bias's drift over it, then every sample the
    /// filter has reached.
    pub fn after_step(&mut self, filter: &mut Ukf, dt_s: f64) {
        let Some(index) = filter.layout().baro_bias_index() else {
            return;
        };
        filter.add_variance(index, self.drift_variance_per_s * dt_s);
        let now_ns = filter.mean().nav.t_ns;
        let first_extra = filter.layout().dim() - filter.layout().extra_len();
        while let Some(sample) = self.samples.get(self.next).filter(|s| s.t_ns <= now_ns) {
            self.next += 1;
            let back_s = (now_ns - sample.t_ns) as f64 * 1e-9;
            let reference_m = self.reference_height_m;
            let h = |state: &vanspr_ukf::FilterState| {
                let height_then_m = state.nav.pos.h_m + state.nav.v_ned_mps.z * back_s;
                let bias_m = state.extra[index - first_extra];
                let scale = state.extra[index + 1 - first_extra];
                let pressure_altitude_m =
                    height_then_m + bias_m + scale * (height_then_m - reference_m);
                Some(DVector::from_element(1, pressure_altitude_m))
            };
            let outcome = filter.update(&Measurement {
                z: DVector::from_element(1, sample.pressure_altitude_m),
                r: DMatrix::from_element(1, 1, self.noise_m.powi(2)),
                h: &h,
                nis_gate: Some(self.gate),
            });
            match outcome.accepted {
                true => self.summary.accepted += 1,
                false => self.summary.rejected += 1,
            }
        }
    }

    /// What it did, with the bias where the filter ended.
    pub fn summary(&self, filter: &Ukf) -> BaroSummary {
        let mut summary = self.summary.clone();
        if let Some(index) = filter.layout().baro_bias_index() {
            let first_extra = filter.layout().dim() - filter.layout().extra_len();
            summary.bias_end_m = filter.mean().extra[index - first_extra];
            summary.bias_end_sigma_m = filter.covariance()[(index, index)].sqrt();
            summary.scale_end = filter.mean().extra[index + 1 - first_extra];
            summary.scale_end_sigma = filter.covariance()[(index + 1, index + 1)].sqrt();
        }
        summary
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly_baro_inertial;
    use crate::NoProgress;
    use nalgebra::{Matrix3, Vector3};
    use vanspr_geodesy::{Geodetic, LocalTangentFrame};
    use vanspr_sim::{simulate_run, BaroSimSpec, FlightProfile, RunSpec};
    use vanspr_ukf::anees_band_95;

    /// One run's end: its error in height, barometer bias and scale (true minus estimate),
    /// the filter's covariance of the three, and free inertial's height error.
    struct End {
        error: Vector3<f64>,
        covariance: Matrix3<f64>,
        free_down_m: f64,
    }

    /// A 90 s approach with the default barometer, descending some 600 m, HG1700, seed `seed`.
    fn end_of(seed: u64) -> End {
        let mut profile = FlightProfile::approach(
            35.0,
            -117.5,
            700.0,
            (seed * 37 % 360) as f64,
            6.0 + (seed % 5) as f64,
            8.0,
        );
        profile.duration_s = 90.0;
        profile.rebuild();
        let mut spec = RunSpec::hg1700("baro", profile, seed);
        spec.baro = Some(BaroSimSpec::default());
        let log = simulate_run(&spec).log;
        let options = RunOptions::default();
        let aided = fly_baro_inertial(&log, &options, &NoProgress, None).expect("flies");
        let free = crate::fly_free(&log, &options).expect("flies");
        let truth = log.truth.as_ref().expect("truth");
        let down_error = |filter: &Ukf| {
            let nav = &filter.mean().nav;
            let at = truth.at(nav.t_ns).expect("inside the truth");
            let true_pos = Geodetic::from_degrees(at.lat_deg, at.lon_deg, at.h_m);
            LocalTangentFrame::new(nav.pos).ned_of(&true_pos).z
        };
        let filter = &aided.filter;
        let index = filter
            .layout()
            .baro_bias_index()
            .expect("the bias is carried");
        let first_extra = filter.layout().dim() - filter.layout().extra_len();
        let t_ns = filter.mean().nav.t_ns;
        let calibration = truth.calibration.as_ref().expect("calibration");
        let error = Vector3::new(
            down_error(filter),
            truth.baro_bias_at(t_ns).expect("bias truth")
                - filter.mean().extra[index - first_extra],
            calibration.baro_scale.expect("scale truth")
                - filter.mean().extra[index + 1 - first_extra],
        );
        let rows = [2, index, index + 1];
        let covariance = Matrix3::from_fn(|r, c| filter.covariance()[(rows[r], rows[c])]);
        End {
            error,
            covariance,
            free_down_m: down_error(&free.filter),
        }
    }

    /// Over 16 approaches, the barometer holds the height that free inertial loses, and the
    /// filter's covariance of height, bias and scale covers their errors (ANEES in its 95 %
    /// band); the scale error is learned from the descent, not left at its prior.
    #[test]
    fn the_barometer_holds_the_height_with_consistent_bias_and_scale() {
        let seeds: Vec<u64> = (0..16).collect();
        let ends: Vec<End> = std::thread::scope(|scope| {
            let handles: Vec<_> = seeds
                .chunks(8)
                .map(|chunk| {
                    scope.spawn(move || chunk.iter().map(|&s| end_of(s)).collect::<Vec<_>>())
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().expect("thread"))
                .collect()
        });
        let rms = |values: &mut dyn Iterator<Item = f64>| {
            let v: Vec<f64> = values.collect();
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        let aided_rms = rms(&mut ends.iter().map(|e| e.error.x));
        let free_rms = rms(&mut ends.iter().map(|e| e.free_down_m));
        // The scale error, learned only as well as the descent and the inertial height allow,
        // leaves a few metres (docs/run-log.md, "baro0/", gives the figures).
        assert!(
            aided_rms < free_rms / 3.0,
            "height error RMS {aided_rms} m with the barometer, {free_rms} m without"
        );
        let anees = ends
            .iter()
            .map(|e| {
                let inverse = e.covariance.try_inverse().expect("positive definite");
                (e.error.transpose() * inverse * e.error)[0]
            })
            .sum::<f64>()
            / ends.len() as f64;
        let (low, high) = anees_band_95(3, ends.len());
        assert!(
            (low..=high).contains(&anees),
            "ANEES {anees} outside [{low}, {high}]"
        );
        let scale_sigma =
            (ends.iter().map(|e| e.covariance[(2, 2)]).sum::<f64>() / ends.len() as f64).sqrt();
        assert!(
            scale_sigma < 0.5 * vanspr_runlog::DEFAULT_BARO_SCALE_SIGMA,
            "scale sigma {scale_sigma}"
        );
    }
}

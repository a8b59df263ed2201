//! The filter's start from the handoff and its propagation over the IMU rows.

use nalgebra::Vector3;
use vanspr_geodesy::earth_rate_ned_radps;
use vanspr_inertial::ImuErrorModel;
use vanspr_runlog::RunLog;
use vanspr_ukf::{initial_estimate, AugmentedPriors, StateLayout, Ukf, UkfOptions};

use crate::imu_feed::ImuRows;
use crate::solution::SolutionRecorder;
use crate::FlightError;

/// Half-width of the window of IMU rows averaged for the body rate that moves each sigma
/// point to its capture time.
pub const RATE_WINDOW_HALF_S: f64 = 0.15;

/// The inertial states a log's IMU calls for, with the barometer's bias where `baro`.
pub fn imu_layout(model: &ImuErrorModel, baro: bool) -> StateLayout {
    // Scale factors are carried when the sensor file states them: at HG1700 grade, 300 ppm
    // of 1 g is a third of the accelerometer bias.
    StateLayout {
        scale_factors: model.gyro_scale_factor_sigma > 0.0 || model.accel_scale_factor_sigma > 0.0,
        baro_bias: baro,
        ..StateLayout::core()
    }
}

/// The filter at the handoff, with `layout`'s states and their `priors`.
pub fn start_filter(
    log: &RunLog,
    layout: &StateLayout,
    priors: &AugmentedPriors,
) -> Result<Ukf, FlightError> {
    let model = log.imu.sensor.error_model();
    let (mean, cov) =
        initial_estimate(&log.run.init, &model, layout, priors).map_err(FlightError::Filter)?;
    Ukf::new(
        mean,
        cov,
        UkfOptions {
            weights: Default::default(),
            layout: layout.clone(),
        },
        model,
        log.imu.sensor.t_bs,
    )
    .map_err(FlightError::Filter)
}

/// Propagates the filter over the IMU rows in steps of at least one filter period, stopping
/// at requested times, and records the solution after each step.
pub struct Propagator<'a> {
    rows: &'a dyn ImuRows,
    next: usize,
    period_ns: i64,
}

impl<'a> Propagator<'a> {
    /// Over `rows`, in steps of `1 / filter_hz`.
    pub fn new(rows: &'a dyn ImuRows, filter_hz: f64) -> Self {
        Self {
            rows,
            next: 0,
            period_ns: (1e9 / filter_hz).round() as i64,
        }
    }

    /// Propagate through every row ending at or before `until_ns`, calling
    /// `after_step(filter, step seconds)` after each step. An estimate that leaves the physical
    /// envelope stops the run rather than being written (or hanging a conversion downstream).
    pub fn run_until(
        &mut self,
        until_ns: i64,
        ukf: &mut Ukf,
        solution: &mut SolutionRecorder,
        after_step: impl FnMut(&mut Ukf, f64),
    ) -> Result<(), FlightError> {
        self.run_until_paced(until_ns, ukf, solution, |_| {}, after_step)
    }

    /// As [`Self::run_until`], calling `before_step(last row's stamp)` before each step: a
    /// live run waits there for the step's last row to arrive. The steps are the same as
    /// without waiting, so a paced run propagates exactly as a replay does.
    pub fn run_until_paced(
        &mut self,
        until_ns: i64,
        ukf: &mut Ukf,
        solution: &mut SolutionRecorder,
        mut before_step: impl FnMut(i64),
        mut after_step: impl FnMut(&mut Ukf, f64),
    ) -> Result<(), FlightError> {
        while let Some(first) = self.rows.row(self.next).filter(|r| r.t_ns <= until_ns) {
            let start = self.next;
            let end = self.step_end(start, first.interval_start_ns, until_ns);
            let step = self.rows.rows(start, end);
            before_step(step[step.len() - 1].t_ns);
            self.next = end;
            ukf.propagate(&step);
            after_step(
                ukf,
                (step[step.len() - 1].t_ns - step[0].interval_start_ns) as f64 * 1e-9,
            );
            if let Some(what) = outside_envelope(ukf) {
                return Err(FlightError::Diverged {
                    t_ns: step[step.len() - 1].t_ns,
                    what,
                });
            }
            solution.record(ukf);
        }
        Ok(())
    }

    /// The stamp of the last row of the next step towards `until_ns` (waiting for a live
    /// stream's rows); None where no row is left before it.
    pub fn next_step_end_ns(&self, until_ns: i64) -> Option<i64> {
        let first = self.rows.row(self.next).filter(|r| r.t_ns <= until_ns)?;
        let end = self.step_end(self.next, first.interval_start_ns, until_ns);
        self.rows.row(end - 1).map(|r| r.t_ns)
    }

    /// One past the last row of the step that starts at row `start`, whose interval begins at
    /// `step_start_ns`: at least one filter period of rows, none ending after `until_ns`.
    fn step_end(&self, start: usize, step_start_ns: i64, until_ns: i64) -> usize {
        let mut end = start;
        while let Some(row) = self.rows.row(end).filter(|r| r.t_ns <= until_ns) {
            end += 1;
            if row.t_ns - step_start_ns >= self.period_ns {
                break;
            }
        }
        end
    }
}

/// Bounds no aircraft's estimate can leave while its filter still means anything: far beyond
/// any flight (a height of 1,000 km, 10 km/s), close enough that the diverged estimate of
/// a corrupt log is caught before its numbers overflow.
const ENVELOPE_HEIGHT_M: f64 = 1.0e6;
const ENVELOPE_SPEED_MPS: f64 = 1.0e4;

/// What about the estimate is outside the envelope, if anything.
fn outside_envelope(ukf: &Ukf) -> Option<String> {
    let nav = &ukf.mean().nav;
    let finite = [nav.pos.lat_rad, nav.pos.lon_rad, nav.pos.h_m]
        .into_iter()
        .chain(nav.v_ned_mps.iter().copied())
        .chain(nav.q_b_to_n.coords.iter().copied())
        .all(f64::is_finite)
        && ukf.covariance().iter().all(|c| c.is_finite());
    if !finite {
        return Some("the estimate or its covariance is not finite".into());
    }
    if nav.pos.h_m.abs() > ENVELOPE_HEIGHT_M {
        return Some(format!("the height is {:.3e} m", nav.pos.h_m));
    }
    let speed = nav.v_ned_mps.norm();
    (speed > ENVELOPE_SPEED_MPS).then(|| format!("the speed is {speed:.3e} m/s"))
}

/// The body's angular rate relative to the Earth at `t_ns` (body axes, bias removed): the
/// mean of the rows within ±0.15 s, centred on the capture time, less the Earth's rotation,
/// each axis shrunk by its noise (below).
///
/// The time-offset state learns mostly from image rotation, so the rate that carries each
/// sigma point to its capture time must be the body's true rate, not its noise. One row's rate
/// carries 8.7e-4 rad/s of HG1700 noise; with 150 points that coherent "rotation" becomes
/// false information about the time offset, and the row's noise is correlated with the
/// attitude error it already caused (the last row's rate biased the offset by about one row
/// interval) or will cause (rows only ahead biased it the other way). A centred window of 30
/// rows cuts the noise by 5.5 and balances the two correlations; its lag on a 4 s wing rock is
/// under 1 % of the rate. The update therefore waits 0.15 s for the rows ahead. Measured in
/// `tests/tight_update.rs`.
///
/// The camera's pose is carried in the Earth's frame, so the rate is the body's relative to
/// the Earth: the gyros also sense the Earth's 7.3e-5 rad/s, a rotation no frame shows.
///
/// What is left of the noise, 1.6e-4 rad/s at HG1700 grade, still matters where the body does
/// not turn. The image rotation a time offset τ predicts is rate x τ, and a rate
/// that is only noise is an errors-in-variables regressor: the frames show no rotation, so
/// each one says τ = 0, with a confidence the noise does not deserve. On 20 calm straight
/// cruises at 100 m/s this pulled the offset about a third of the way from the truth towards
/// zero (docs/tight-update.md gives the Monte Carlo). Each axis is therefore
/// soft-thresholded at three times its noise σ (Donoho and Johnstone 1994): a rate the rows
/// cannot tell from noise counts as none,
/// and a larger one, a wing rock's or turbulence's, loses 3σ. That costs at most 3σ |τ| of
/// attitude, 4e-5 rad (0.05 px for the thesis camera) at HG1700 grade and 80 ms.
pub fn smoothed_body_rate(
    log: &RunLog,
    rows: &dyn ImuRows,
    t_ns: i64,
    filter: &Ukf,
) -> Vector3<f64> {
    let window = rows.around(t_ns, (RATE_WINDOW_HALF_S * 1e9) as i64);
    let mean_rate =
        window.iter().map(|r| r.w_radps).sum::<Vector3<f64>>() / window.len().max(1) as f64;
    let nav = &filter.mean().nav;
    let earth_rate_b = nav.q_b_to_n.inverse() * earth_rate_ned_radps(nav.pos.lat_rad);
    let sensor = &log.imu.sensor;
    let rate_b =
        sensor.t_bs.rot_s_to_b * (mean_rate - filter.mean().imu.gyro_bias_radps) - earth_rate_b;
    let span_s = window.len().max(1) as f64 / sensor.rate_hz.max(f64::MIN_POSITIVE);
    let bias_variance = (0..3)
        .map(|a| filter.covariance()[(StateLayout::GYRO_BIAS + a, StateLayout::GYRO_BIAS + a)])
        .fold(0.0f64, f64::max);
    let noise_variance = sensor.gyroscope_noise_density.powi(2) / span_s + bias_variance.max(0.0);
    let threshold = RATE_NOISE_THRESHOLD * noise_variance.sqrt();
    rate_b.map(|w| soft_threshold(w, threshold))
}

/// How many of its noise sigmas a rate must exceed to count as a rotation.
const RATE_NOISE_THRESHOLD: f64 = 3.0;

/// `value` moved `threshold` towards zero, and zero within it.
fn soft_threshold(value: f64, threshold: f64) -> f64 {
    value.signum() * (value.abs() - threshold).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vanspr_sim::{simulate_run, FlightProfile, Oscillation, RunSpec};
    use vanspr_ukf::AugmentedPriors;

    /// The smoothed rate and the true rate relative to the Earth over the same rows (the mean
    /// at the middles of the 10 ms intervals the rows within ±0.15 s end), every half second of
    /// a 20 s HG1700 flight of `profile`.
    fn smoothed_and_true_rates(profile: &FlightProfile) -> (Vec<[Vector3<f64>; 2]>, f64) {
        let spec = RunSpec::hg1700("rate", profile.clone(), 11);
        let run = simulate_run(&spec);
        let layout = imu_layout(&run.log.imu.sensor.error_model(), false);
        let filter = start_filter(&run.log, &layout, &AugmentedPriors::default()).expect("filter");
        let noise_radps =
            run.log.imu.sensor.gyroscope_noise_density / (2.0 * RATE_WINDOW_HALF_S).sqrt();
        let rates = (1..40)
            .map(|k| {
                let t_s = 0.5 * k as f64;
                let t_ns = spec.t0_ns + (t_s * 1e9) as i64;
                let middles: Vec<f64> = (-15..=15).map(|r| t_s + 0.01 * r as f64 - 0.005).collect();
                let truth = middles
                    .iter()
                    .map(|m| profile.kinematics(*m).w_eb_in_b)
                    .sum::<Vector3<f64>>()
                    / middles.len() as f64;
                [
                    smoothed_body_rate(&run.log, &run.log.imu.samples, t_ns, &filter),
                    truth,
                ]
            })
            .collect();
        (rates, noise_radps)
    }

    /// In calm straight flight the body does not turn, and the gyros' noise and the
    /// Earth's rotation must not read as a rotation, or each frame would pull the time offset
    /// towards zero. It fails without the Earth's rate removed, and without the threshold.
    #[test]
    fn a_body_that_does_not_turn_has_no_rate() {
        let mut profile = FlightProfile::cruise(35.68, -120.75, 250.0, 500.0, 240.0, 22.0);
        profile.rebuild();
        let (rates, noise_radps) = smoothed_and_true_rates(&profile);
        for [smoothed, truth] in &rates {
            assert!(truth.norm() < 1e-9, "the profile turns: {truth}");
            assert_eq!(*smoothed, Vector3::zeros(), "noise {noise_radps:.1e} rad/s");
        }
    }

    /// A wing rock's rate (up to 0.27 rad/s) comes through within the threshold, 3 noise
    /// sigmas (5e-4 rad/s at HG1700 grade) per axis.
    #[test]
    fn a_wing_rocks_rate_is_kept() {
        let mut profile = FlightProfile::cruise(35.68, -120.75, 250.0, 500.0, 240.0, 22.0);
        profile.wing_rock = Some(Oscillation {
            amplitude_deg: 10.0,
            period_s: 4.0,
            cycles: 4.0,
        });
        profile.rebuild();
        let (rates, noise_radps) = smoothed_and_true_rates(&profile);
        let peak = rates.iter().map(|[_, t]| t.norm()).fold(0.0, f64::max);
        assert!(peak > 0.2, "the rock's peak rate {peak} rad/s");
        for [smoothed, truth] in &rates {
            assert!(
                (smoothed - truth).norm() < 2.0 * 3.0 * 3f64.sqrt() * noise_radps,
                "smoothed {smoothed} against true {truth}"
            );
        }
    }

    #[test]
    fn a_soft_threshold_zeroes_within_and_moves_beyond() {
        assert_eq!(soft_threshold(0.5, 1.0), 0.0);
        assert_eq!(soft_threshold(-0.99, 1.0), 0.0);
        assert_eq!(soft_threshold(3.0, 1.0), 2.0);
        assert_eq!(soft_threshold(-3.0, 1.0), -2.0);
    }
}

//! The IMU error model (thesis 2.6.2, table 3.1) and compensation of raw rows.

use crate::sensor::{ImuSample, RigidTransform};
use nalgebra::Vector3;

use crate::strapdown::ImuIncrement;

/// Stochastic model of an IMU's errors, per axis, in the sensor frame.
///
/// Measured = (1 + scale factor) * true + bias + white noise; each bias is a first-order
/// Gauss-Markov process of standard deviation sigma and time constant tau, driven by white
/// noise of PSD 2 sigma^2 / tau (ERRATA, eq. 3.11).
///
/// # Units
/// Noise densities in rad/s/sqrt(Hz) and m/s^2/sqrt(Hz) (that is rad/sqrt(s), m/s/sqrt(s));
/// bias sigmas rad/s and m/s^2; taus seconds; scale factors as ratios (1 ppm = 1e-6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuErrorModel {
    /// Angle random walk.
    pub gyro_noise_density: f64,
    /// Velocity random walk.
    pub accel_noise_density: f64,
    /// Gyro bias standard deviation.
    pub gyro_bias_sigma_radps: f64,
    /// Gyro bias correlation time (f64::INFINITY: a random walk).
    pub gyro_bias_tau_s: f64,
    /// Accelerometer bias standard deviation.
    pub accel_bias_sigma_mps2: f64,
    /// Accelerometer bias correlation time.
    pub accel_bias_tau_s: f64,
    /// Gyro scale-factor standard deviation.
    pub gyro_scale_factor_sigma: f64,
    /// Accelerometer scale-factor standard deviation.
    pub accel_scale_factor_sigma: f64,
}

/// Seconds in an hour, for the datasheet units of table 3.1.
const HOUR_S: f64 = 3600.0;

impl ImuErrorModel {
    /// Honeywell HG1700, thesis table 3.1: gyro bias 1 deg/h (tau 2 h), ARW 0.3 deg/sqrt(h),
    /// gyro SF 150 ppm; accelerometer bias 0.0098 m/s^2 (tau 2 h), VRW 0.57 m/s/sqrt(h),
    /// accelerometer SF 300 ppm.
    pub fn hg1700() -> Self {
        Self {
            gyro_noise_density: 0.3f64.to_radians() / HOUR_S.sqrt(),
            accel_noise_density: 0.57 / HOUR_S.sqrt(),
            gyro_bias_sigma_radps: 1f64.to_radians() / HOUR_S,
            gyro_bias_tau_s: 2.0 * HOUR_S,
            accel_bias_sigma_mps2: 0.0098,
            accel_bias_tau_s: 2.0 * HOUR_S,
            gyro_scale_factor_sigma: 150e-6,
            accel_scale_factor_sigma: 300e-6,
        }
    }

    /// A representative tactical MEMS unit, for studies beyond the thesis's HG1700: gyro bias
    /// 10 deg/h (tau 1 h), ARW 0.3 deg/sqrt(h), gyro SF 1000 ppm; accelerometer bias 2 mg
    /// (tau 1 h), VRW 0.6 m/s/sqrt(h), accelerometer SF 1000 ppm. These are this project's
    /// round choices (ten times the HG1700's gyro bias, twice its accelerometer bias), not one
    /// datasheet's; a real unit's figures belong in its `imu0/sensor.yaml`.
    pub fn mems() -> Self {
        Self {
            gyro_noise_density: 0.3f64.to_radians() / HOUR_S.sqrt(),
            accel_noise_density: 0.6 / HOUR_S.sqrt(),
            gyro_bias_sigma_radps: 10f64.to_radians() / HOUR_S,
            gyro_bias_tau_s: HOUR_S,
            accel_bias_sigma_mps2: 2e-3 * 9.80665,
            accel_bias_tau_s: HOUR_S,
            gyro_scale_factor_sigma: 1000e-6,
            accel_scale_factor_sigma: 1000e-6,
        }
    }

    /// The sigma a random walk of `random_walk` (per sqrt(s)) reaches in one hour: what a
    /// bias stated only as a random walk is taken to be, with no time constant.
    pub fn sigma_after_one_hour(random_walk: f64) -> f64 {
        random_walk * HOUR_S.sqrt()
    }

    /// PSD of the white noise driving a Gauss-Markov bias: 2 sigma^2 / tau. For a random walk
    /// (tau infinite) the PSD that reaches sigma in one hour.
    pub fn bias_driving_psd(sigma: f64, tau_s: f64) -> f64 {
        if tau_s.is_finite() {
            2.0 * sigma * sigma / tau_s
        } else {
            sigma * sigma / HOUR_S
        }
    }
}

/// The current estimates of the sensor errors, removed from each raw row.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuCorrections {
    /// Gyro bias, sensor frame, rad/s.
    pub gyro_bias_radps: Vector3<f64>,
    /// Accelerometer bias, sensor frame, m/s^2.
    pub accel_bias_mps2: Vector3<f64>,
    /// Gyro scale-factor error per axis (ratio).
    pub gyro_scale_factor: Vector3<f64>,
    /// Accelerometer scale-factor error per axis (ratio).
    pub accel_scale_factor: Vector3<f64>,
}

impl ImuCorrections {
    fn angular_rate_in_body(&self, row: &ImuSample, mount: &RigidTransform) -> Vector3<f64> {
        let w_s = (row.w_radps - self.gyro_bias_radps)
            .component_div(&self.gyro_scale_factor.add_scalar(1.0));
        mount.rot_s_to_b * w_s
    }
}

/// The raw rows just before the one being compensated, for the lever arm's angular
/// acceleration: `last` is the row before it, `before_last` the one before that.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RowHistory {
    /// The previous row.
    pub last: Option<ImuSample>,
    /// The row before the previous one.
    pub before_last: Option<ImuSample>,
}

impl RowHistory {
    /// The history after `row` has been processed.
    pub fn push(&self, row: ImuSample) -> Self {
        Self {
            last: Some(row),
            before_last: self.last,
        }
    }
}

/// The mean angular acceleration over `row`'s interval from the mean rates of the rows.
///
/// For a rate that is quadratic in time, the mean rates of consecutive equal intervals are a
/// quadratic of the interval centres, so the second-order backward difference
/// (3 ω_k − 4 ω_{k−1} + ω_{k−2}) / 2Δt is exact for the mean angular acceleration of interval k.
/// Unequal intervals (gaps) fall back to the first-order difference between centres.
fn angular_acceleration(
    w_b: &Vector3<f64>,
    row: &ImuSample,
    history: &RowHistory,
    corrections: &ImuCorrections,
    mount: &RigidTransform,
) -> Vector3<f64> {
    let Some(last) = history.last else {
        return Vector3::zeros();
    };
    let w_last = corrections.angular_rate_in_body(&last, mount);
    let (dt, dt_last) = (row.dt_s(), last.dt_s());
    match history.before_last {
        Some(before) if (dt - dt_last).abs() < 1e-9 && (before.dt_s() - dt).abs() < 1e-9 => {
            let w_before = corrections.angular_rate_in_body(&before, mount);
            (3.0 * w_b - 4.0 * w_last + w_before) / (2.0 * dt)
        }
        _ => (w_b - w_last) / (0.5 * (dt + dt_last)),
    }
}

/// Compensated body-frame increments for `row`: biases and scale factors removed, rotated from
/// the sensor into the body frame through `T_BS`, and the specific force moved from the
/// sensor's position to the body origin (the lever arm's tangential and centripetal terms,
/// with the angular acceleration from the rows in `history`).
pub fn compensate(
    row: &ImuSample,
    history: &RowHistory,
    corrections: &ImuCorrections,
    mount: &RigidTransform,
) -> ImuIncrement {
    let dt_s = row.dt_s();
    let w_b = corrections.angular_rate_in_body(row, mount);
    let f_s = (row.f_mps2 - corrections.accel_bias_mps2)
        .component_div(&corrections.accel_scale_factor.add_scalar(1.0));
    let mut f_b = mount.rot_s_to_b * f_s;
    let lever_m = mount.translation_m;
    if lever_m != Vector3::zeros() {
        let alpha = angular_acceleration(&w_b, row, history, corrections, mount);
        f_b -= alpha.cross(&lever_m) + w_b.cross(&w_b.cross(&lever_m));
    }
    ImuIncrement {
        t_ns: row.t_ns,
        dt_s,
        dtheta_rad: w_b * dt_s,
        dv_mps: f_b * dt_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hg1700_matches_table_3_1_in_si() {
        let m = ImuErrorModel::hg1700();
        assert!((m.gyro_noise_density - 8.726_646e-5).abs() < 1e-10);
        assert!((m.accel_noise_density - 0.0095).abs() < 1e-12);
        assert!((m.gyro_bias_sigma_radps - 4.848_137e-6).abs() < 1e-12);
        assert_eq!(m.accel_bias_tau_s, 7200.0);
        // ERRATA eq. 3.11: the Gauss-Markov driving PSD is 2 sigma^2 / tau.
        let psd = ImuErrorModel::bias_driving_psd(m.accel_bias_sigma_mps2, m.accel_bias_tau_s);
        assert!((psd - 2.0 * 0.0098f64.powi(2) / 7200.0).abs() < 1e-20);
    }

    #[test]
    fn compensation_removes_bias_and_scale_factor_then_rotates() {
        let mount = RigidTransform {
            rot_s_to_b: *nalgebra::Rotation3::from_euler_angles(
                0.0,
                0.0,
                std::f64::consts::FRAC_PI_2,
            )
            .matrix(),
            translation_m: Vector3::zeros(),
        };
        let corr = ImuCorrections {
            gyro_bias_radps: Vector3::new(1e-3, 0.0, 0.0),
            accel_bias_mps2: Vector3::new(0.0, 0.1, 0.0),
            gyro_scale_factor: Vector3::new(0.5, 0.0, 0.0),
            accel_scale_factor: Vector3::zeros(),
        };
        let row = ImuSample {
            t_ns: 10_000_000,
            interval_start_ns: 0,
            w_radps: Vector3::new(1.5e-3 + 1e-3, 0.0, 0.0),
            f_mps2: Vector3::new(0.0, 2.1, 0.0),
        };
        let inc = compensate(&row, &RowHistory::default(), &corr, &mount);
        // Sensor x is body y after a 90-degree yaw of the mount; sensor y is body -x.
        assert!((inc.dtheta_rad - Vector3::new(0.0, 1e-3 * 0.01, 0.0)).norm() < 1e-15);
        assert!((inc.dv_mps - Vector3::new(-2.0 * 0.01, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn lever_arm_centripetal_term_is_removed() {
        // Spinning at 1 rad/s about z with the IMU 1 m ahead of the origin: the IMU feels
        // 1 m/s^2 towards the axis (-x), the origin feels nothing.
        let mount = RigidTransform {
            rot_s_to_b: nalgebra::Matrix3::identity(),
            translation_m: Vector3::new(1.0, 0.0, 0.0),
        };
        let row = ImuSample {
            t_ns: 10_000_000,
            interval_start_ns: 0,
            w_radps: Vector3::new(0.0, 0.0, 1.0),
            f_mps2: Vector3::new(-1.0, 0.0, 0.0),
        };
        let inc = compensate(
            &row,
            &RowHistory::default().push(row),
            &ImuCorrections::default(),
            &mount,
        );
        assert!(inc.dv_mps.norm() < 1e-15, "{}", inc.dv_mps);
    }
}

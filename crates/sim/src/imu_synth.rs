//! Exact inertial signals from a trajectory, and seeded sensor errors.
//!
//! In ECEF, a point's acceleration obeys a = f + γ - 2 Ω x v, with γ the normal gravity
//! (gravitation plus centrifugal). So the specific force the IMU senses at its own position
//! p_s = p_b + C_b^e r is f = a_s - γ(p_s) + 2 Ω x v_s, and its angular rate is
//! ω_is = ω_eb + C_e^b Ω. Both are resolved in the sensor frame through `T_BS` and integrated
//! over each sample interval by 4-point Gauss-Legendre quadrature, as an IMU's increments are.

use nalgebra::{Rotation3, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vanspr_geodesy::{normal_gravity_mps2, rot_ecef_to_ned, Geodetic, EARTH_RATE_RADPS};
use vanspr_inertial::ImuErrorModel;
use vanspr_runlog::{ImuErrorSample, ImuSample, RigidTransform};

use crate::profile::FlightProfile;

/// An error-free IMU row with the time it covers.
pub type TrueImuSample = ImuSample;

/// Angular rate and specific force at the sensor, in the sensor frame, at `t_s`.
fn sensor_signals(
    profile: &FlightProfile,
    mount: &RigidTransform,
    t_s: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let k = profile.kinematics(t_s);
    let rot_b_to_e = k.q_b_to_e.to_rotation_matrix();
    let lever = mount.translation_m;
    let w = k.w_eb_in_b;
    let (mut p_s, mut v_s, mut a_s) = (k.p_b_in_e, k.v_b_in_e, k.a_b_in_e);
    if lever != Vector3::zeros() {
        let h = 1e-3;
        let w_at = |dt: f64| profile.kinematics(t_s + dt).w_eb_in_b;
        let w_dot = (w_at(-2.0 * h) - 8.0 * w_at(-h) + 8.0 * w_at(h) - w_at(2.0 * h)) / (12.0 * h);
        p_s += rot_b_to_e * lever;
        v_s += rot_b_to_e * w.cross(&lever);
        a_s += rot_b_to_e * (w_dot.cross(&lever) + w.cross(&w.cross(&lever)));
    }
    let at = Geodetic::from_ecef(&p_s);
    let gravity_e = rot_ecef_to_ned(at.lat_rad, at.lon_rad).transpose()
        * Vector3::new(0.0, 0.0, normal_gravity_mps2(at.lat_rad, at.h_m));
    let earth_rate_e = Vector3::new(0.0, 0.0, EARTH_RATE_RADPS);
    let f_e = a_s - gravity_e + 2.0 * earth_rate_e.cross(&v_s);
    let rot_e_to_s = mount.rot_s_to_b.transpose() * rot_b_to_e.inverse();
    let w_ib_b = w + rot_b_to_e.inverse() * earth_rate_e;
    (mount.rot_s_to_b.transpose() * w_ib_b, rot_e_to_s * f_e)
}

/// Error-free IMU rows at `rate_hz` over the whole profile, the first interval starting at
/// `t0_ns` (the profile's time zero).
pub fn synthesize_imu(
    profile: &FlightProfile,
    mount: &RigidTransform,
    t0_ns: i64,
    rate_hz: f64,
) -> Vec<TrueImuSample> {
    const GAUSS4: [(f64, f64); 4] = [
        (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
        (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
        (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
        (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
    ];
    let period_ns = (1e9 / rate_hz).round() as i64;
    let count = (profile.duration_s * 1e9 / period_ns as f64).floor() as i64;
    (1..=count)
        .map(|k| {
            let (start_s, end_s) = (
                ((k - 1) * period_ns) as f64 * 1e-9,
                (k * period_ns) as f64 * 1e-9,
            );
            let (half, mid) = (0.5 * (end_s - start_s), 0.5 * (end_s + start_s));
            let (mut w, mut f) = (Vector3::zeros(), Vector3::zeros());
            for (x, weight) in GAUSS4 {
                let (ws, fs) = sensor_signals(profile, mount, mid + half * x);
                w += ws * (0.5 * weight);
                f += fs * (0.5 * weight);
            }
            ImuSample {
                t_ns: t0_ns + k * period_ns,
                interval_start_ns: t0_ns + (k - 1) * period_ns,
                w_radps: w,
                f_mps2: f,
            }
        })
        .collect()
}

/// One draw of an IMU's errors: constant scale factors, Gauss-Markov biases and white noise,
/// applied as measured = (1 + s) true + b + n (per axis, sensor frame).
pub struct ImuErrorRealization {
    model: ImuErrorModel,
    rng: ChaCha8Rng,
    gyro_bias_radps: Vector3<f64>,
    accel_bias_mps2: Vector3<f64>,
    gyro_scale_factor: Vector3<f64>,
    accel_scale_factor: Vector3<f64>,
}

impl ImuErrorRealization {
    /// Draw the initial biases and the scale factors from `model`'s sigmas, with `seed`.
    pub fn new(model: ImuErrorModel, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut gauss3 =
            |sigma: f64| Vector3::from_fn(|_, _| sigma * crate::standard_normal(&mut rng));
        let gyro_bias_radps = gauss3(model.gyro_bias_sigma_radps);
        let accel_bias_mps2 = gauss3(model.accel_bias_sigma_mps2);
        let gyro_scale_factor = gauss3(model.gyro_scale_factor_sigma);
        let accel_scale_factor = gauss3(model.accel_scale_factor_sigma);
        Self {
            model,
            rng,
            gyro_bias_radps,
            accel_bias_mps2,
            gyro_scale_factor,
            accel_scale_factor,
        }
    }

    /// The scale-factor errors drawn (gyro, accelerometer).
    pub fn scale_factors(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.gyro_scale_factor, self.accel_scale_factor)
    }

    fn gauss3(&mut self) -> Vector3<f64> {
        Vector3::from_fn(|_, _| crate::standard_normal(&mut self.rng))
    }

    /// Advance a Gauss-Markov bias over `dt_s` by its exact discrete form.
    fn step_bias(&mut self, bias: Vector3<f64>, sigma: f64, tau_s: f64, dt_s: f64) -> Vector3<f64> {
        let decay = if tau_s.is_finite() {
            (-dt_s / tau_s).exp()
        } else {
            1.0
        };
        let drive_sigma = if tau_s.is_finite() {
            sigma * (1.0 - decay * decay).sqrt()
        } else {
            (ImuErrorModel::bias_driving_psd(sigma, tau_s) * dt_s).sqrt()
        };
        bias * decay + self.gauss3() * drive_sigma
    }

    /// The measured rows for `truth`, and the true bias at each row.
    pub fn corrupt(&mut self, truth: &[TrueImuSample]) -> (Vec<ImuSample>, Vec<ImuErrorSample>) {
        let m = self.model;
        let mut measured = Vec::with_capacity(truth.len());
        let mut biases = Vec::with_capacity(truth.len());
        for row in truth {
            let dt = row.dt_s();
            self.gyro_bias_radps = self.step_bias(
                self.gyro_bias_radps,
                m.gyro_bias_sigma_radps,
                m.gyro_bias_tau_s,
                dt,
            );
            self.accel_bias_mps2 = self.step_bias(
                self.accel_bias_mps2,
                m.accel_bias_sigma_mps2,
                m.accel_bias_tau_s,
                dt,
            );
            let w_noise = self.gauss3() * (m.gyro_noise_density / dt.sqrt());
            let f_noise = self.gauss3() * (m.accel_noise_density / dt.sqrt());
            measured.push(ImuSample {
                w_radps: row.w_radps
                    + self.gyro_scale_factor.component_mul(&row.w_radps)
                    + self.gyro_bias_radps
                    + w_noise,
                f_mps2: row.f_mps2
                    + self.accel_scale_factor.component_mul(&row.f_mps2)
                    + self.accel_bias_mps2
                    + f_noise,
                ..*row
            });
            biases.push(ImuErrorSample {
                t_ns: row.t_ns,
                bg_radps: self.gyro_bias_radps,
                ba_mps2: self.accel_bias_mps2,
            });
        }
        (measured, biases)
    }
}

/// A mounting for tests and examples: the IMU rotated by roll/pitch/yaw (radians) relative to
/// the body, at `lever_m` from the body origin.
pub fn imu_mount(roll: f64, pitch: f64, yaw: f64, lever_m: Vector3<f64>) -> RigidTransform {
    RigidTransform {
        rot_s_to_b: *Rotation3::from_euler_angles(roll, pitch, yaw).matrix(),
        translation_m: lever_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_body_at_rest_senses_gravity_up_and_earth_rate() {
        let at = Geodetic::from_degrees(35.0, -117.0, 300.0);
        let p = FlightProfile::stationary(at, 0.0, 1.0);
        let rows = synthesize_imu(&p, &RigidTransform::identity(), 0, 100.0);
        assert_eq!(rows.len(), 100);
        let g = normal_gravity_mps2(at.lat_rad, at.h_m);
        let lat = at.lat_rad;
        for row in rows {
            assert!(
                (row.f_mps2 - Vector3::new(0.0, 0.0, -g)).norm() < 1e-9,
                "{}",
                row.f_mps2
            );
            let w_ie_n = Vector3::new(
                EARTH_RATE_RADPS * lat.cos(),
                0.0,
                -EARTH_RATE_RADPS * lat.sin(),
            );
            assert!((row.w_radps - w_ie_n).norm() < 1e-15);
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_errors() {
        let p = FlightProfile::stationary(Geodetic::from_degrees(0.0, 0.0, 0.0), 0.0, 0.5);
        let rows = synthesize_imu(&p, &RigidTransform::identity(), 0, 100.0);
        let a = ImuErrorRealization::new(ImuErrorModel::hg1700(), 7).corrupt(&rows);
        let b = ImuErrorRealization::new(ImuErrorModel::hg1700(), 7).corrupt(&rows);
        let c = ImuErrorRealization::new(ImuErrorModel::hg1700(), 8).corrupt(&rows);
        assert_eq!(a, b);
        assert_ne!(a.0, c.0);
    }

    #[test]
    fn white_noise_has_the_stated_density() {
        let model = ImuErrorModel {
            gyro_bias_sigma_radps: 0.0,
            accel_bias_sigma_mps2: 0.0,
            gyro_scale_factor_sigma: 0.0,
            accel_scale_factor_sigma: 0.0,
            ..ImuErrorModel::hg1700()
        };
        let p = FlightProfile::stationary(Geodetic::from_degrees(0.0, 0.0, 0.0), 0.0, 200.0);
        let rows = synthesize_imu(&p, &RigidTransform::identity(), 0, 100.0);
        let (measured, _) = ImuErrorRealization::new(model, 1).corrupt(&rows);
        let n = measured.len() as f64;
        let var: f64 = measured
            .iter()
            .zip(&rows)
            .map(|(m, t)| (m.f_mps2.x - t.f_mps2.x).powi(2))
            .sum::<f64>()
            / n;
        // VRW 0.0095 m/s/sqrt(s) at 100 Hz: sigma 0.095 m/s^2 per sample; 20,000 samples give 1 %.
        assert!((var.sqrt() / 0.095 - 1.0).abs() < 0.03, "{}", var.sqrt());
    }
}

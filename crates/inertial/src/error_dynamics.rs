//! The linear error model of the strapdown solution (thesis 2.7, 3.1.2 eq. 3.9-3.11) and its
//! discretization over one filter step.
//!
//! Error state, true minus estimate: δp (NED metres), δv (NED m/s), ψ (rotation vector, NED,
//! C_true = Exp(ψ) C_est), δb_a and δb_g (sensor frame), and optionally the scale-factor errors
//! δs_a, δs_g (ratios). With these signs:
//!
//! ```text
//! δṗ = δv
//! δv̇ = Γ δp − ((2 ω_ie + ω_en) ×) δv − (f^n ×) ψ − C_s^n δb_a − C_s^n diag(f^s) δs_a − C_s^n n_a
//! ψ̇  = −(ω_in ×) ψ − C_s^n δb_g − C_s^n diag(ω^s) δs_g − C_s^n n_g
//! δḃ = −δb / τ + w,   PSD 2σ² / τ (ERRATA eq. 3.11)
//! ```
//! with Γ = diag(−g/R, −g/R, 2g/R), the gravity gradient that gives the Schuler oscillation
//! and the unstable vertical channel. The thesis's n'-frame form drops ω_en; it is kept here.
//! The filter propagates its sigma points through the full mechanization; this linear model
//! only sizes the process noise Q_d that each step adds.

use nalgebra::{DMatrix, Matrix3, Vector3};

use crate::attitude::skew;
use crate::imu_model::ImuErrorModel;

/// Index of δp in the error state.
pub const POS: usize = 0;
/// Index of δv.
pub const VEL: usize = 3;
/// Index of ψ.
pub const ATT: usize = 6;
/// Index of δb_a.
pub const ACCEL_BIAS: usize = 9;
/// Index of δb_g.
pub const GYRO_BIAS: usize = 12;
/// Size of the core error state.
pub const CORE_STATES: usize = 15;
/// Index of δs_a, when scale factors are carried.
pub const ACCEL_SCALE: usize = 15;
/// Index of δs_g, when scale factors are carried.
pub const GYRO_SCALE: usize = 18;
/// Size of the error state with scale factors.
pub const WITH_SCALE_STATES: usize = 21;

/// The navigation quantities the error model is linearized about.
///
/// # Units
/// SI; rates rad/s, forces m/s^2.
#[derive(Clone, Copy, Debug)]
pub struct Linearization {
    /// Specific force in NED.
    pub f_n: Vector3<f64>,
    /// Specific force in the sensor frame.
    pub f_s: Vector3<f64>,
    /// Angular rate of the sensor in the sensor frame.
    pub w_s: Vector3<f64>,
    /// ω_ie^n.
    pub w_ie_n: Vector3<f64>,
    /// ω_en^n.
    pub w_en_n: Vector3<f64>,
    /// C_s^n = C_b^n C_s^b.
    pub rot_s_to_n: Matrix3<f64>,
    /// Local gravity magnitude.
    pub gravity_mps2: f64,
    /// Geometric-mean radius of curvature plus height, metres.
    pub radius_m: f64,
}

/// Continuous F and G Q G^T of the error state (`CORE_STATES`, or `WITH_SCALE_STATES` when
/// `scale_factors` is set).
pub fn continuous_model(
    lin: &Linearization,
    model: &ImuErrorModel,
    scale_factors: bool,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = if scale_factors {
        WITH_SCALE_STATES
    } else {
        CORE_STATES
    };
    let mut f = DMatrix::zeros(n, n);
    let mut gqg = DMatrix::zeros(n, n);
    let c = lin.rot_s_to_n;
    let g_over_r = lin.gravity_mps2 / lin.radius_m;
    let gradient = Matrix3::from_diagonal(&Vector3::new(-g_over_r, -g_over_r, 2.0 * g_over_r));
    let w_in = lin.w_ie_n + lin.w_en_n;

    f.fixed_view_mut::<3, 3>(POS, VEL)
        .copy_from(&Matrix3::identity());
    f.fixed_view_mut::<3, 3>(VEL, POS).copy_from(&gradient);
    f.fixed_view_mut::<3, 3>(VEL, VEL)
        .copy_from(&(-skew(&(2.0 * lin.w_ie_n + lin.w_en_n))));
    f.fixed_view_mut::<3, 3>(VEL, ATT)
        .copy_from(&(-skew(&lin.f_n)));
    f.fixed_view_mut::<3, 3>(VEL, ACCEL_BIAS).copy_from(&(-c));
    f.fixed_view_mut::<3, 3>(ATT, ATT)
        .copy_from(&(-skew(&w_in)));
    f.fixed_view_mut::<3, 3>(ATT, GYRO_BIAS).copy_from(&(-c));
    for i in 0..3 {
        f[(ACCEL_BIAS + i, ACCEL_BIAS + i)] = gauss_markov_pole(model.accel_bias_tau_s);
        f[(GYRO_BIAS + i, GYRO_BIAS + i)] = gauss_markov_pole(model.gyro_bias_tau_s);
    }
    if scale_factors {
        f.fixed_view_mut::<3, 3>(VEL, ACCEL_SCALE)
            .copy_from(&(-c * Matrix3::from_diagonal(&lin.f_s)));
        f.fixed_view_mut::<3, 3>(ATT, GYRO_SCALE)
            .copy_from(&(-c * Matrix3::from_diagonal(&lin.w_s)));
    }

    // White noises are isotropic per sensor triad, so C Q C^T = Q.
    let vrw2 = model.accel_noise_density.powi(2);
    let arw2 = model.gyro_noise_density.powi(2);
    let q_ba = ImuErrorModel::bias_driving_psd(model.accel_bias_sigma_mps2, model.accel_bias_tau_s);
    let q_bg = ImuErrorModel::bias_driving_psd(model.gyro_bias_sigma_radps, model.gyro_bias_tau_s);
    for i in 0..3 {
        gqg[(VEL + i, VEL + i)] = vrw2;
        gqg[(ATT + i, ATT + i)] = arw2;
        gqg[(ACCEL_BIAS + i, ACCEL_BIAS + i)] = q_ba;
        gqg[(GYRO_BIAS + i, GYRO_BIAS + i)] = q_bg;
    }
    (f, gqg)
}

fn gauss_markov_pole(tau_s: f64) -> f64 {
    if tau_s.is_finite() {
        -1.0 / tau_s
    } else {
        0.0
    }
}

/// Φ = exp(F Δt) to third order, exact for the nilpotent chain b_g -> ψ -> δv -> δp that
/// dominates over a filter step; the neglected terms are (Schuler rate x Δt)^4.
pub fn transition(f: &DMatrix<f64>, dt_s: f64) -> DMatrix<f64> {
    let n = f.nrows();
    let fdt = f * dt_s;
    let fdt2 = &fdt * &fdt;
    let fdt3 = &fdt2 * &fdt;
    DMatrix::identity(n, n) + &fdt + fdt2 / 2.0 + fdt3 / 6.0
}

/// Φ and Q_d = ∫_0^Δt Φ(s) G Q G^T Φ(s)^T ds (3-point Gauss-Legendre, exact to degree 5 in s).
pub fn discretize(f: &DMatrix<f64>, gqg: &DMatrix<f64>, dt_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let nodes = [
        (-(0.6f64).sqrt(), 5.0 / 9.0),
        (0.0, 8.0 / 9.0),
        ((0.6f64).sqrt(), 5.0 / 9.0),
    ];
    let mut qd = DMatrix::zeros(f.nrows(), f.ncols());
    for (x, w) in nodes {
        let s = 0.5 * dt_s * (x + 1.0);
        let phi_s = transition(f, s);
        qd += (&phi_s * gqg * phi_s.transpose()) * (0.5 * dt_s * w);
    }
    (transition(f, dt_s), qd)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level_linearization() -> Linearization {
        Linearization {
            f_n: Vector3::new(0.0, 0.0, -9.8),
            f_s: Vector3::new(0.0, 0.0, -9.8),
            w_s: Vector3::zeros(),
            w_ie_n: Vector3::zeros(),
            w_en_n: Vector3::zeros(),
            rot_s_to_n: Matrix3::identity(),
            gravity_mps2: 9.8,
            radius_m: 6.371e6,
        }
    }

    #[test]
    fn discrete_noise_of_a_random_walk_grows_linearly_and_its_integral_cubically() {
        // Velocity random walk alone: var(δv) = q t, var(δp) = q t^3 / 3, cov = q t^2 / 2.
        let model = ImuErrorModel {
            accel_noise_density: 0.1,
            gyro_noise_density: 0.0,
            gyro_bias_sigma_radps: 0.0,
            accel_bias_sigma_mps2: 0.0,
            ..ImuErrorModel::hg1700()
        };
        let (f, gqg) = continuous_model(&level_linearization(), &model, false);
        let mut f_no_schuler = f.clone();
        f_no_schuler.fixed_view_mut::<3, 3>(VEL, POS).fill(0.0);
        let dt = 2.0;
        let (_, qd) = discretize(&f_no_schuler, &gqg, dt);
        let q = 0.01;
        assert!((qd[(VEL, VEL)] - q * dt).abs() < 1e-15);
        assert!((qd[(POS, POS)] - q * dt.powi(3) / 3.0).abs() < 1e-15);
        assert!((qd[(POS, VEL)] - q * dt * dt / 2.0).abs() < 1e-15);
    }

    #[test]
    fn a_tilt_error_accelerates_the_horizontal_channel_by_g() {
        // ψ_N = +1 mrad (true frame rotated about north from the estimate): with f^n = -g down,
        // δv̇ = -(f×)ψ gives δv̇_E = -g ψ_N ... signs checked against C_true f = (I + ψ×) C_est f.
        let (f, _) = continuous_model(&level_linearization(), &ImuErrorModel::hg1700(), false);
        let mut x = nalgebra::DVector::zeros(CORE_STATES);
        x[ATT] = 1e-3;
        let rate = &f * &x;
        let psi = Vector3::new(1e-3, 0.0, 0.0);
        let expected = psi.cross(&Vector3::new(0.0, 0.0, -9.8));
        assert!(
            (rate.fixed_rows::<3>(VEL) - expected).norm() < 1e-15,
            "{}",
            rate.fixed_rows::<3>(VEL)
        );
    }

    #[test]
    fn transition_matches_exact_chain_integration() {
        // A gyro bias error b integrates to ψ = -b t, then δv = (f×) b t^2 / 2, δp = (f×) b t^3 / 6.
        let model = ImuErrorModel {
            gyro_bias_tau_s: f64::INFINITY,
            accel_bias_tau_s: f64::INFINITY,
            ..ImuErrorModel::hg1700()
        };
        let mut lin = level_linearization();
        lin.gravity_mps2 = 0.0;
        let (f, _) = continuous_model(&lin, &model, false);
        let t = 10.0;
        let phi = transition(&f, t);
        let mut b = nalgebra::DVector::zeros(CORE_STATES);
        b[GYRO_BIAS] = 1e-5;
        let x = &phi * &b;
        assert!((x[ATT] + 1e-5 * t).abs() < 1e-18);
        // -(f×)ψ with ψ_N = -b t and f = -g down: δv̇_E = -g b t ... integrate.
        let fxb = Vector3::new(0.0, 0.0, -9.8).cross(&Vector3::new(1e-5, 0.0, 0.0));
        assert!(
            (x[VEL + 1] - fxb.y * t * t / 2.0).abs() < 1e-15,
            "{}",
            x[VEL + 1]
        );
        assert!(
            (x[POS + 1] - fxb.y * t.powi(3) / 6.0).abs() < 1e-13,
            "{}",
            x[POS + 1]
        );
    }
}

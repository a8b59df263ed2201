//! The filter: propagation of sigma points through the mechanization, and the generic update.

use nalgebra::{DMatrix, DVector, Matrix3};
use vanspr_geodesy::{earth_rate_ned_radps, meridian_radius_m, normal_gravity_mps2, prime_vertical_radius_m, transport_rate_ned_radps};
use vanspr_inertial::error_dynamics::{self, Linearization};
use vanspr_inertial::{ImuErrorModel, RowHistory, Strapdown};
use vanspr_runlog::{ImuSample, RigidTransform};

use crate::layout::StateLayout;
use crate::sigma::{robust_cholesky, SigmaWeights};
use crate::state::FilterState;

/// Options of the filter, logged at start-up.
#[derive(Clone, Debug, PartialEq)]
pub struct UkfOptions {
    /// Unscented-transform parameters.
    pub weights: SigmaWeights,
    /// The error states carried.
    pub layout: StateLayout,
}

/// A measurement for [`Ukf::update`]: z = h(x) + v, v ~ N(0, R).
pub struct Measurement<'a> {
    /// The measured values.
    pub z: DVector<f64>,
    /// Their noise covariance.
    pub r: DMatrix<f64>,
    /// The predicted measurement at a full state; None where it is undefined there (a point
    /// behind the camera, say), which rejects the update.
    pub h: &'a dyn Fn(&FilterState) -> Option<DVector<f64>>,
    /// Reject the update when its NIS exceeds this (a chi-square quantile for z's size).
    pub nis_gate: Option<f64>,
}

/// What an update did.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateOutcome {
    /// Normalized innovation squared, ν^T P_zz^-1 ν.
    pub nis: f64,
    /// Size of the measurement.
    pub dof: usize,
    /// Whether the state was corrected.
    pub accepted: bool,
    /// Why not, when it was not.
    pub rejection: Option<String>,
    /// The error-state correction applied (zero when rejected).
    pub correction: DVector<f64>,
}

/// The Unscented Kalman Filter over the strapdown solution.
#[derive(Clone, Debug)]
pub struct Ukf {
    mean: FilterState,
    cov: DMatrix<f64>,
    options: UkfOptions,
    model: ImuErrorModel,
    mount: RigidTransform,
    history: RowHistory,
    cholesky_fallbacks: usize,
}

impl Ukf {
    /// A filter at `mean` with covariance `cov` (of the layout's size), for an IMU with error
    /// model `model` mounted by `mount`.
    pub fn new(mean: FilterState, cov: DMatrix<f64>, options: UkfOptions, model: ImuErrorModel, mount: RigidTransform) -> Result<Self, String> {
        let n = options.layout.dim();
        if cov.shape() != (n, n) || mean.extra.len() != options.layout.extra_len() {
            return Err(format!("covariance is {:?} and extra state {} long; the layout needs {n}x{n} and {}", cov.shape(), mean.extra.len(), options.layout.extra_len()));
        }
        if cov.iter().any(|v| !v.is_finite()) {
            return Err("initial covariance holds NaN or infinite values".into());
        }
        Ok(Self { mean, cov, options, model, mount, history: RowHistory::default(), cholesky_fallbacks: 0 })
    }

    /// The current estimate.
    pub fn mean(&self) -> &FilterState {
        &self.mean
    }

    /// The error-state covariance.
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// The layout of the error state.
    pub fn layout(&self) -> &StateLayout {
        &self.options.layout
    }

    /// How often the Cholesky fallback repaired the covariance.
    pub fn cholesky_fallbacks(&self) -> usize {
        self.cholesky_fallbacks
    }

    fn sigma_points(&mut self) -> Vec<FilterState> {
        let n = self.options.layout.dim();
        let (l, fallback) = robust_cholesky(&self.cov);
        self.cholesky_fallbacks += fallback as usize;
        let spread = self.options.weights.spread(n);
        let mut points = Vec::with_capacity(2 * n + 1);
        points.push(self.mean.clone());
        for i in 0..n {
            let column = l.column(i) * spread;
            points.push(self.mean.boxplus(&self.options.layout, column.as_view()));
            points.push(self.mean.boxplus(&self.options.layout, (-column).as_view()));
        }
        points
    }

    /// Weighted mean and covariance of propagated or updated sigma points.
    fn recombine(&self, points: &[FilterState]) -> (FilterState, DMatrix<f64>) {
        let layout = &self.options.layout;
        let (wm, wc) = self.options.weights.weights(layout.dim());
        let reference = &points[0];
        let mean_error: DVector<f64> = points.iter().zip(&wm).map(|(p, w)| p.boxminus(layout, reference) * *w).sum();
        let mean = reference.boxplus(layout, mean_error.as_view());
        let mut cov = DMatrix::zeros(layout.dim(), layout.dim());
        for (p, w) in points.iter().zip(&wc) {
            let d = p.boxminus(layout, &mean);
            cov.ger(*w, &d, &d, 1.0);
        }
        (mean, cov)
    }

    /// One filter step over consecutive raw IMU rows: every sigma point runs through the full
    /// mechanization with its own sensor corrections, biases decay as their Gauss-Markov
    /// model says, and the discrete process noise Q_d of the error model is added.
    pub fn propagate(&mut self, rows: &[ImuSample]) {
        let (Some(first), Some(last)) = (rows.first(), rows.last()) else { return };
        let dt_s = (last.t_ns - first.interval_start_ns) as f64 * 1e-9;
        let decay_a = bias_decay(self.model.accel_bias_tau_s, dt_s);
        let decay_g = bias_decay(self.model.gyro_bias_tau_s, dt_s);
        let mut points = self.sigma_points();
        for point in &mut points {
            let mut ins = Strapdown::resume(point.nav, self.mount, point.imu, self.history);
            for row in rows {
                ins.step(row);
            }
            point.nav = *ins.state();
            point.imu.accel_bias_mps2 *= decay_a;
            point.imu.gyro_bias_radps *= decay_g;
        }
        let (mean, cov) = self.recombine(&points);
        let qd = self.process_noise(rows, dt_s);
        self.mean = mean;
        self.cov = symmetrize(cov + qd);
        self.history = rows.iter().fold(self.history, |h, row| h.push(*row));
    }

    fn process_noise(&self, rows: &[ImuSample], dt_s: f64) -> DMatrix<f64> {
        let layout = &self.options.layout;
        let n = rows.len() as f64;
        let f_s = rows.iter().map(|r| r.f_mps2).sum::<nalgebra::Vector3<f64>>() / n - self.mean.imu.accel_bias_mps2;
        let w_s = rows.iter().map(|r| r.w_radps).sum::<nalgebra::Vector3<f64>>() / n - self.mean.imu.gyro_bias_radps;
        let nav = &self.mean.nav;
        let rot_s_to_n: Matrix3<f64> = nav.q_b_to_n.to_rotation_matrix().matrix() * self.mount.rot_s_to_b;
        let lat = nav.pos.lat_rad;
        let lin = Linearization {
            f_n: rot_s_to_n * f_s,
            f_s,
            w_s,
            w_ie_n: earth_rate_ned_radps(lat),
            w_en_n: transport_rate_ned_radps(lat, nav.pos.h_m, &nav.v_ned_mps),
            rot_s_to_n,
            gravity_mps2: normal_gravity_mps2(lat, nav.pos.h_m),
            radius_m: (meridian_radius_m(lat) * prime_vertical_radius_m(lat)).sqrt() + nav.pos.h_m,
        };
        let (f, gqg) = error_dynamics::continuous_model(&lin, &self.model, layout.scale_factors);
        let (_, qd_inertial) = error_dynamics::discretize(&f, &gqg, dt_s);
        let mut qd = DMatrix::zeros(layout.dim(), layout.dim());
        let k = qd_inertial.nrows();
        qd.view_mut((0, 0), (k, k)).copy_from(&qd_inertial);
        qd
    }

    /// Update with a measurement: sigma points through h, innovation covariance, NIS gate,
    /// gain with the consider states' rows zeroed (Schmidt), and the covariance update in the
    /// form that stays right for that suboptimal gain.
    pub fn update(&mut self, m: &Measurement<'_>) -> UpdateOutcome {
        let layout = self.options.layout.clone();
        let n = layout.dim();
        let dof = m.z.len();
        let rejected = |nis: f64, why: String| UpdateOutcome { nis, dof, accepted: false, rejection: Some(why), correction: DVector::zeros(n) };
        let points = self.sigma_points();
        let Some(predicted) = points.iter().map(|p| (m.h)(p)).collect::<Option<Vec<DVector<f64>>>>() else {
            return rejected(f64::NAN, "the measurement is undefined at a sigma point".into());
        };
        if predicted.iter().any(|z| z.len() != dof || z.iter().any(|v| !v.is_finite())) {
            return rejected(f64::NAN, "the predicted measurement has the wrong size or is not finite".into());
        }
        let (wm, wc) = self.options.weights.weights(n);
        let z_mean: DVector<f64> = predicted.iter().zip(&wm).map(|(z, w)| z * *w).sum();
        let mut p_zz = m.r.clone();
        let mut p_xz = DMatrix::zeros(n, dof);
        for ((point, z), w) in points.iter().zip(&predicted).zip(&wc) {
            let dz = z - &z_mean;
            p_zz.ger(*w, &dz, &dz, 1.0);
            p_xz.ger(*w, &point.boxminus(&layout, &self.mean), &dz, 1.0);
        }
        let innovation = &m.z - &z_mean;
        let Some(chol) = symmetrize(p_zz.clone()).cholesky() else {
            return rejected(f64::NAN, "the innovation covariance is not positive definite".into());
        };
        let nis = innovation.dot(&chol.solve(&innovation));
        if let Some(gate) = m.nis_gate.filter(|g| nis > *g) {
            return rejected(nis, format!("NIS {nis:.1} above the gate {gate:.1}"));
        }
        let mut gain = chol.solve(&p_xz.transpose()).transpose();
        for i in (0..n).filter(|i| layout.is_consider(*i)) {
            gain.row_mut(i).fill(0.0);
        }
        let correction = &gain * &innovation;
        self.mean = self.mean.boxplus(&layout, correction.as_view());
        let k_pxz = &gain * p_xz.transpose();
        let cov = &self.cov - &k_pxz - k_pxz.transpose() + &gain * &p_zz * gain.transpose();
        self.cov = symmetrize(cov);
        UpdateOutcome { nis, dof, accepted: true, rejection: None, correction }
    }
}

fn bias_decay(tau_s: f64, dt_s: f64) -> f64 {
    if tau_s.is_finite() { (-dt_s / tau_s).exp() } else { 1.0 }
}

fn symmetrize(m: DMatrix<f64>) -> DMatrix<f64> {
    (&m + m.transpose()) * 0.5
}

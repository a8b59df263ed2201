//! The filter: propagation of sigma points through the mechanization, and the generic update.

use nalgebra::{DMatrix, DVector, Matrix3};
use vanspr_geodesy::{
    earth_rate_ned_radps, meridian_radius_m, normal_gravity_mps2, prime_vertical_radius_m,
    transport_rate_ned_radps,
};
use vanspr_inertial::error_dynamics::{self, Linearization};
use vanspr_inertial::{ImuErrorModel, RowHistory, Strapdown};
use vanspr_inertial::{ImuSample, RigidTransform};

use crate::layout::StateLayout;
use crate::sigma::{robust_cholesky, SigmaWeights};
use crate::state::FilterState;
use crate::UkfError;

/// Options of the filter (`summary.json` carries its weights and states).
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
    generation: u64,
}

impl Ukf {
    /// A filter at `mean` with covariance `cov` (of the layout's size), for an IMU with error
    /// model `model` mounted by `mount`.
    pub fn new(
        mean: FilterState,
        cov: DMatrix<f64>,
        options: UkfOptions,
        model: ImuErrorModel,
        mount: RigidTransform,
    ) -> Result<Self, UkfError> {
        let n = options.layout.dim();
        if cov.shape() != (n, n) || mean.extra.len() != options.layout.extra_len() {
            return Err(UkfError::Shape {
                covariance_shape: cov.shape(),
                extra_len: mean.extra.len(),
                dim: n,
                layout_extra_len: options.layout.extra_len(),
            });
        }
        if cov.iter().any(|v| !v.is_finite()) {
            return Err(UkfError::NonFiniteCovariance);
        }
        Ok(Self {
            mean,
            cov,
            options,
            model,
            mount,
            history: RowHistory::default(),
            cholesky_fallbacks: 0,
            generation: 0,
        })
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

    /// The unscented transform's parameters.
    pub fn weights(&self) -> &SigmaWeights {
        &self.options.weights
    }

    /// How the IMU is mounted in the body.
    pub fn mount(&self) -> &RigidTransform {
        &self.mount
    }

    /// The last raw rows propagated, which the next row's coning, sculling and lever-arm
    /// terms need: a strapdown resumed from the mean with them continues as the filter would.
    pub fn history(&self) -> RowHistory {
        self.history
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
        let mean_error: DVector<f64> = points
            .iter()
            .zip(&wm)
            .map(|(p, w)| p.boxminus(layout, reference) * *w)
            .sum();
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
        let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
            return;
        };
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
        self.generation += 1;
        self.history = rows.iter().fold(self.history, |h, row| h.push(*row));
    }

    fn process_noise(&self, rows: &[ImuSample], dt_s: f64) -> DMatrix<f64> {
        let layout = &self.options.layout;
        let n = rows.len() as f64;
        let f_s = rows
            .iter()
            .map(|r| r.f_mps2)
            .sum::<nalgebra::Vector3<f64>>()
            / n
            - self.mean.imu.accel_bias_mps2;
        let w_s = rows
            .iter()
            .map(|r| r.w_radps)
            .sum::<nalgebra::Vector3<f64>>()
            / n
            - self.mean.imu.gyro_bias_radps;
        let nav = &self.mean.nav;
        let rot_s_to_n: Matrix3<f64> =
            nav.q_b_to_n.to_rotation_matrix().matrix() * self.mount.rot_s_to_b;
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

    /// Draw the sigma points of the current state, for a caller that evaluates its own
    /// measurement function on them (and may drop measurements first) before
    /// [`Ukf::update_with_sigma`].
    pub fn draw_sigma_points(&mut self) -> SigmaSet {
        let points = self.sigma_points();
        let (wm, wc) = self.options.weights.weights(self.options.layout.dim());
        SigmaSet {
            points,
            wm,
            wc,
            generation: self.generation,
        }
    }

    /// Update with a measurement: sigma points through h, then [`Ukf::update_with_sigma`] with
    /// a dense R.
    pub fn update(&mut self, m: &Measurement<'_>) -> UpdateOutcome {
        let sigma = self.draw_sigma_points();
        let n = self.options.layout.dim();
        let dof = m.z.len();
        let rejected = |why: &str| UpdateOutcome {
            nis: f64::NAN,
            dof,
            accepted: false,
            rejection: Some(why.into()),
            correction: DVector::zeros(n),
        };
        let Some(predicted) = sigma
            .points
            .iter()
            .map(|p| (m.h)(p))
            .collect::<Option<Vec<DVector<f64>>>>()
        else {
            return rejected("the measurement is undefined at a sigma point");
        };
        if predicted.iter().any(|z| z.len() != dof) {
            return rejected("the predicted measurement has the wrong size");
        }
        let predicted = DMatrix::from_columns(&predicted);
        self.update_with_sigma(
            &sigma,
            &predicted,
            &m.z,
            &Noise::Dense(m.r.clone()),
            m.nis_gate,
        )
    }

    /// For a structured noise whose shared term is one column u (an error every point of a
    /// frame shares: the stamp's jitter), the quadratic forms a = uᵀP1⁻¹u and b = uᵀP1⁻¹ν, ν
    /// the innovation and P1 = D W Dᵀ + B its covariance without u. The marginal likelihood of
    /// ν under P1 + s u uᵀ peaks at s = (b² − a) / a² (where that is positive, else at 0).
    /// None where the shapes disagree or P1 is not positive definite.
    pub fn shared_column_forms(
        &self,
        sigma: &SigmaSet,
        predicted: &DMatrix<f64>,
        z: &DVector<f64>,
        blocks: &[DMatrix<f64>],
        shared: &DVector<f64>,
    ) -> Option<(f64, f64)> {
        let dof = z.len();
        if predicted.nrows() != dof
            || predicted.ncols() != sigma.points.len()
            || shared.len() != dof
        {
            return None;
        }
        let PredictedSpread {
            z_mean,
            deviations,
            weights,
            ..
        } = PredictedSpread::of(sigma, predicted);
        let noise = Noise::Structured {
            blocks: blocks.to_vec(),
            low_rank: DMatrix::zeros(dof, 0),
        };
        let innovation = z - &z_mean;
        let a = solve_innovation(&deviations, &weights, &noise, shared)?.nis;
        // u^T P1^-1 ν from the quadratic forms of u + ν and u - ν.
        let plus = solve_innovation(&deviations, &weights, &noise, &(shared + &innovation))?.nis;
        let minus = solve_innovation(&deviations, &weights, &noise, &(shared - &innovation))?.nis;
        let b = (plus - minus) / 4.0;
        if !(a > 0.0 && a.is_finite() && b.is_finite()) {
            return None;
        }
        Some((a, b))
    }

    /// The update proper, from sigma points drawn by [`Ukf::draw_sigma_points`] on this state
    /// and the measurement predicted at each (column i of `predicted` is h(χ_i)): innovation
    /// covariance, NIS gate, gain with the consider states' rows zeroed (Schmidt), and the
    /// covariance update P − S G − G S + S G S (G = P_xz P_zz^-1 P_xz^T, S the mask of corrected
    /// states), which is P − K P_xz^T − P_xz K^T + K P_zz K^T for that gain.
    ///
    /// With [`Noise::Structured`] the m x m innovation covariance is never formed: Woodbury's
    /// identity over the sigma-point deviations makes the cost linear in m.
    pub fn update_with_sigma(
        &mut self,
        sigma: &SigmaSet,
        predicted: &DMatrix<f64>,
        z: &DVector<f64>,
        noise: &Noise,
        nis_gate: Option<f64>,
    ) -> UpdateOutcome {
        let layout = self.options.layout.clone();
        let n = layout.dim();
        let dof = z.len();
        let rejected = |nis: f64, why: String| UpdateOutcome {
            nis,
            dof,
            accepted: false,
            rejection: Some(why),
            correction: DVector::zeros(n),
        };
        if sigma.generation != self.generation {
            return rejected(
                f64::NAN,
                "the sigma points were drawn from an earlier state".into(),
            );
        }
        if predicted.nrows() != dof
            || predicted.ncols() != sigma.points.len()
            || predicted.iter().any(|v| !v.is_finite())
        {
            return rejected(
                f64::NAN,
                "the predicted measurement has the wrong shape or is not finite".into(),
            );
        }
        let PredictedSpread {
            used,
            z_mean,
            deviations,
            weights,
        } = PredictedSpread::of(sigma, predicted);
        let innovation = z - &z_mean;
        let Some(solved) = solve_innovation(&deviations, &weights, noise, &innovation) else {
            return rejected(
                f64::NAN,
                "the innovation covariance is not positive definite".into(),
            );
        };
        if let Some(gate) = nis_gate.filter(|g| solved.nis > *g) {
            return rejected(
                solved.nis,
                format!("NIS {:.1} above the gate {gate:.1}", solved.nis),
            );
        }
        let mut state_dev = DMatrix::zeros(n, used.len());
        for (c, i) in used.iter().enumerate() {
            state_dev.set_column(c, &sigma.points[*i].boxminus(&layout, &self.mean));
        }
        let weighted = DMatrix::from_fn(n, used.len(), |r, c| state_dev[(r, c)] * weights[c]);
        let mask = DVector::from_fn(n, |i, _| if layout.is_consider(i) { 0.0 } else { 1.0 });
        let correction = (&weighted * &solved.dev_t_solve_innovation).component_mul(&mask);
        let g = &weighted * &solved.dev_t_solve_dev * weighted.transpose();
        let sg = DMatrix::from_fn(n, n, |r, c| g[(r, c)] * mask[r]);
        let sgs = DMatrix::from_fn(n, n, |r, c| sg[(r, c)] * mask[c]);
        self.mean = self.mean.boxplus(&layout, correction.as_view());
        self.cov = symmetrize(&self.cov - &sg - sg.transpose() + sgs);
        self.generation += 1;
        UpdateOutcome {
            nis: solved.nis,
            dof,
            accepted: true,
            rejection: None,
            correction,
        }
    }

    /// Let state `index` decorrelate over `dt_s` as a first-order Gauss-Markov process of
    /// standard deviation `sigma` and correlation time `tau_s`: its mean and its covariances
    /// shrink by exp(−dt/τ) and its variance is topped up to keep sigma in steady state.
    /// For consider states that stand for a slowly changing error (a map bias seen through a
    /// moving view), which the propagation leaves untouched otherwise.
    pub fn decorrelate(&mut self, index: usize, sigma: f64, tau_s: f64, dt_s: f64) {
        let decay = (-dt_s / tau_s.max(1e-9)).exp();
        let first_extra = self.options.layout.dim() - self.options.layout.extra_len();
        if index >= first_extra {
            self.mean.extra[index - first_extra] *= decay;
        }
        for j in 0..self.cov.ncols() {
            self.cov[(index, j)] *= decay;
            self.cov[(j, index)] *= decay;
        }
        self.cov[(index, index)] += sigma * sigma * (1.0 - decay * decay);
        self.generation += 1;
    }

    /// Add `variance` to state `index`'s: the process noise of a state that drifts as a random
    /// walk between propagation steps (the barometer's bias), which the IMU's model does not
    /// carry.
    pub fn add_variance(&mut self, index: usize, variance: f64) {
        self.cov[(index, index)] += variance;
        self.generation += 1;
    }

    /// Multiply the variances of the states `indices` by `factor` (and their covariances by
    /// its square root): the recovery step after a divergence, which reopens the gates.
    pub fn inflate(&mut self, indices: &[usize], factor: f64) {
        let root = factor.sqrt();
        for &i in indices {
            for j in 0..self.cov.ncols() {
                self.cov[(i, j)] *= root;
                self.cov[(j, i)] *= root;
            }
        }
        self.generation += 1;
    }
}

/// Sigma points drawn for an update, with their weights; valid only for the state they were
/// drawn from.
#[derive(Clone, Debug)]
pub struct SigmaSet {
    /// The points; the first is the mean.
    pub points: Vec<FilterState>,
    /// Mean weights.
    pub wm: Vec<f64>,
    /// Covariance weights.
    pub wc: Vec<f64>,
    generation: u64,
}

/// Measurement noise covariance R.
#[derive(Clone, Debug)]
pub enum Noise {
    /// A full m x m covariance.
    Dense(DMatrix<f64>),
    /// Square blocks along the diagonal (in measurement order) plus a low-rank term U U^T
    /// (U is m x r; r may be 0): per-point pixel and map noise, plus errors all points of a
    /// frame share, such as its time-stamp jitter.
    Structured {
        /// The diagonal blocks.
        blocks: Vec<DMatrix<f64>>,
        /// U.
        low_rank: DMatrix<f64>,
    },
}

/// The predicted measurement's mean and its deviations at the sigma points that carry weight
/// (only weighted deviations matter, so zero-weight points drop out here).
struct PredictedSpread {
    used: Vec<usize>,
    z_mean: DVector<f64>,
    deviations: DMatrix<f64>,
    weights: Vec<f64>,
}

impl PredictedSpread {
    fn of(sigma: &SigmaSet, predicted: &DMatrix<f64>) -> Self {
        let used: Vec<usize> = (0..sigma.points.len())
            .filter(|i| sigma.wc[*i] != 0.0)
            .collect();
        let z_mean: DVector<f64> = predicted
            .column_iter()
            .zip(&sigma.wm)
            .map(|(c, w)| c * *w)
            .sum();
        let deviations = DMatrix::from_fn(predicted.nrows(), used.len(), |r, c| {
            predicted[(r, used[c])] - z_mean[r]
        });
        let weights = used.iter().map(|i| sigma.wc[*i]).collect();
        Self {
            used,
            z_mean,
            deviations,
            weights,
        }
    }
}

/// What the update needs of P_zz^-1, with D the weighted-point deviations of the prediction.
struct Solved {
    nis: f64,
    dev_t_solve_innovation: DVector<f64>,
    dev_t_solve_dev: DMatrix<f64>,
}

/// ν^T P_zz^-1 ν, D^T P_zz^-1 ν and D^T P_zz^-1 D for P_zz = D diag(w) D^T + R.
fn solve_innovation(
    dev: &DMatrix<f64>,
    weights: &[f64],
    noise: &Noise,
    innovation: &DVector<f64>,
) -> Option<Solved> {
    match noise {
        Noise::Dense(r) => {
            let mut p_zz = r.clone();
            for (c, w) in weights.iter().enumerate() {
                p_zz.ger(*w, &dev.column(c), &dev.column(c), 1.0);
            }
            let chol = symmetrize(p_zz).cholesky()?;
            let solved_innovation = chol.solve(innovation);
            Some(Solved {
                nis: innovation.dot(&solved_innovation),
                dev_t_solve_innovation: dev.transpose() * solved_innovation,
                dev_t_solve_dev: dev.transpose() * chol.solve(dev),
            })
        }
        Noise::Structured { blocks, low_rank } => {
            let m = innovation.len();
            if blocks.iter().map(|b| b.nrows()).sum::<usize>() != m
                || low_rank.nrows() != m && low_rank.ncols() > 0
            {
                return None;
            }
            // E = [D, U], C = diag(w, 1); P_zz = B + E C E^T; Woodbury with M = C^-1 + E^T B^-1 E.
            let k = dev.ncols();
            let r = low_rank.ncols();
            let mut e = DMatrix::zeros(m, k + r);
            e.columns_mut(0, k).copy_from(dev);
            if r > 0 {
                e.columns_mut(k, r).copy_from(low_rank);
            }
            let mut b_inv_e = DMatrix::zeros(m, k + r);
            let mut b_inv_nu = DVector::zeros(m);
            let mut row = 0;
            for block in blocks {
                let size = block.nrows();
                let chol = symmetrize(block.clone()).cholesky()?;
                b_inv_e
                    .rows_mut(row, size)
                    .copy_from(&chol.solve(&e.rows(row, size).into_owned()));
                b_inv_nu
                    .rows_mut(row, size)
                    .copy_from(&chol.solve(&innovation.rows(row, size).into_owned()));
                row += size;
            }
            let gram = e.transpose() * &b_inv_e;
            let g = e.transpose() * &b_inv_nu;
            let mut inner = gram.clone();
            for (c, w) in weights.iter().enumerate() {
                inner[(c, c)] += 1.0 / w;
            }
            for c in k..k + r {
                inner[(c, c)] += 1.0;
            }
            let lu = inner.lu();
            let inner_g = lu.solve(&g)?;
            let inner_gram_d = lu.solve(&gram.columns(0, k).into_owned())?;
            let nis = innovation.dot(&b_inv_nu) - g.dot(&inner_g);
            let gram_d = gram.rows(0, k);
            Some(Solved {
                nis,
                dev_t_solve_innovation: g.rows(0, k) - gram_d * &inner_g,
                dev_t_solve_dev: gram.view((0, 0), (k, k)) - gram_d * inner_gram_d,
            })
        }
    }
}

fn bias_decay(tau_s: f64, dt_s: f64) -> f64 {
    if tau_s.is_finite() {
        (-dt_s / tau_s).exp()
    } else {
        1.0
    }
}

fn symmetrize(m: DMatrix<f64>) -> DMatrix<f64> {
    (&m + m.transpose()) * 0.5
}

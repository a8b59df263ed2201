//! The filter's starting point: the handoff and the sensors' priors.

use nalgebra::{DMatrix, DVector, Vector3};
use vanspr_geodesy::Geodetic;
use vanspr_inertial::attitude::quat_from_rpy;
use vanspr_inertial::{ImuCorrections, ImuErrorModel, NavState};

use crate::handoff::Handoff;
use crate::layout::StateLayout;
use crate::state::FilterState;
use crate::UkfError;

/// Priors of the augmented states that the handoff does not give.
#[derive(Clone, Debug, PartialEq)]
pub struct AugmentedPriors {
    /// Time offset: prior mean and sigma, seconds.
    pub time_offset_s: (f64, f64),
    /// Mount rotation sigma of each body axis, radians (prior mean zero: `T_BS` is the best
    /// guess).
    pub mount_sigma_rad: [f64; 3],
    /// The barometer's bias, found from its first sample and the handoff's height.
    pub baro_bias: Option<BaroBiasPrior>,
    /// Consider states: prior mean and sigma each, in the layout's order.
    pub consider: Vec<(f64, f64)>,
}

/// The barometer's bias at the handoff: its first sample's pressure altitude minus the
/// handoff's height, so that its error is the handoff's height error less that sample's noise
/// (δb = δp_d − n, with true = estimate ⊞ error), and the sample is spent. Its scale error
/// starts at zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaroBiasPrior {
    /// Pressure altitude minus ellipsoidal height, metres.
    pub mean_m: f64,
    /// The noise of the sample it came from, metres (1 sigma).
    pub sample_noise_m: f64,
    /// The scale error's sigma (a ratio).
    pub scale_sigma: f64,
}

impl Default for AugmentedPriors {
    fn default() -> Self {
        Self {
            time_offset_s: (0.0, 0.05),
            mount_sigma_rad: [1f64.to_radians(); 3],
            baro_bias: None,
            consider: vec![],
        }
    }
}

/// The mean state and covariance at the handoff: position, velocity and attitude from
/// `run.toml` with its sigmas, zero sensor-error estimates with the model's sigmas.
pub fn initial_estimate(
    handoff: &Handoff,
    model: &ImuErrorModel,
    layout: &StateLayout,
    priors: &AugmentedPriors,
) -> Result<(FilterState, DMatrix<f64>), UkfError> {
    if priors.consider.len() != layout.consider.len() {
        return Err(UkfError::ConsiderPriors {
            states: layout.consider.len(),
            priors: priors.consider.len(),
        });
    }
    let rpy = Vector3::from(handoff.rpy_deg).map(f64::to_radians);
    let nav = NavState {
        t_ns: handoff.timestamp_ns,
        pos: Geodetic::from_degrees(handoff.lat_deg, handoff.lon_deg, handoff.h_m),
        v_ned_mps: Vector3::from(handoff.vel_ned_mps),
        q_b_to_n: quat_from_rpy(rpy.x, rpy.y, rpy.z),
    };
    let mut extra = Vec::new();
    let mut sigmas: Vec<f64> = Vec::new();
    sigmas.extend(handoff.sigma_pos_ned_m);
    sigmas.extend(handoff.sigma_vel_ned_mps);
    sigmas.extend(handoff.sigma_rpy_deg.map(f64::to_radians));
    sigmas.extend([model.accel_bias_sigma_mps2; 3]);
    sigmas.extend([model.gyro_bias_sigma_radps; 3]);
    if layout.scale_factors {
        sigmas.extend([model.accel_scale_factor_sigma; 3]);
        sigmas.extend([model.gyro_scale_factor_sigma; 3]);
    }
    if layout.time_offset {
        extra.push(priors.time_offset_s.0);
        sigmas.push(priors.time_offset_s.1);
    }
    if layout.mount_rotation {
        extra.extend([0.0; 3]);
        sigmas.extend(priors.mount_sigma_rad);
    }
    let baro = match (layout.baro_bias_index(), priors.baro_bias) {
        (Some(index), Some(prior)) => {
            extra.extend([prior.mean_m, 0.0]);
            // The bias's variance and its covariance with the height are set below.
            sigmas.extend([0.0, prior.scale_sigma]);
            Some((index, prior))
        }
        (Some(_), None) => return Err(UkfError::BaroPrior),
        (None, _) => None,
    };
    for (mean, sigma) in &priors.consider {
        extra.push(*mean);
        sigmas.push(*sigma);
    }
    // A zero sigma (a perfect simulated IMU) is allowed: the Cholesky fallback floors it.
    if let Some(bad) = sigmas.iter().position(|s| !s.is_finite() || *s < 0.0) {
        return Err(UkfError::PriorSigma {
            index: bad,
            sigma: sigmas[bad],
        });
    }
    let mut cov = DMatrix::from_diagonal(&DVector::from_iterator(
        sigmas.len(),
        sigmas.iter().map(|s| s * s),
    ));
    if let Some((index, prior)) = baro {
        let down = StateLayout::POS + 2;
        let height_variance = cov[(down, down)];
        cov[(index, index)] = height_variance + prior.sample_noise_m.powi(2);
        cov[(index, down)] = height_variance;
        cov[(down, index)] = height_variance;
    }
    Ok((
        FilterState {
            nav,
            imu: ImuCorrections::default(),
            extra: DVector::from_vec(extra),
        },
        cov,
    ))
}

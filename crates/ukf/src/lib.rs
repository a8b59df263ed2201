//! The Unscented Kalman Filter of VANSPR (thesis 2.8.2, 3.2.3-3.2.8), built like OpenVINS:
//! the state and its layout, the propagator and the updater are separate parts.
//!
//! - [`StateLayout`]: which error states are carried: the 15 core states (position, velocity,
//!   attitude, accelerometer and gyro biases), optional scale factors, camera-IMU time offset,
//!   camera mount rotation, the barometer's bias, and consider (Schmidt) states such as map
//!   offsets.
//! - [`FilterState`]: one full state (a sigma point or the mean) and its ⊞ / ⊟ operations;
//!   attitude errors are rotation vectors in NED applied on the left (`docs/conventions.md`).
//! - [`SigmaWeights`]: the scaled unscented transform (α, β, κ; defaults α = 1, β = 2, κ = 0,
//!   which keep every weight non-negative).
//! - [`Ukf`]: [`Ukf::propagate`] runs every sigma point through the full strapdown
//!   mechanization with its own sensor corrections, then adds the Q_d of the error model;
//!   [`Ukf::update`] takes any nonlinear measurement function h(χ) and its noise R.
//! - [`robust_cholesky`]: the square root with its documented fallback.
#![deny(missing_docs)]

mod consistency;
mod error;
mod filter;
mod handoff;
mod init;
mod layout;
mod sigma;
mod state;

pub use consistency::{anees_band_95, anees_over_runs, chi_square_quantile, nees, AneesOverRuns};
pub use error::UkfError;
pub use filter::{Measurement, Noise, SigmaSet, Ukf, UkfOptions, UpdateOutcome};
pub use handoff::Handoff;
pub use init::{initial_estimate, AugmentedPriors, BaroBiasPrior};
pub use layout::{StateDescription, StateLayout};
pub use sigma::{robust_cholesky, SigmaWeights};
pub use state::FilterState;

#[cfg(test)]
mod tests;

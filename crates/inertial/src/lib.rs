//! Strapdown inertial navigation on WGS-84 (thesis 2.6, 3.2.5; Savage, "Strapdown Analytics").
//!
//! - [`NavState`]: position (geodetic), NED velocity and the body-to-NED quaternion.
//! - [`ImuIncrement`] and [`propagate`]: one step of the local-level mechanization with
//!   coning, sculling, Earth-rate and transport-rate compensation, second-order in time.
//! - [`ImuErrorModel`] ([`ImuErrorModel::hg1700`] is the thesis's table 3.1) and
//!   [`ImuCorrections`]: turn raw sensor rows into compensated body-frame increments, with
//!   bias, scale factor, mounting rotation and lever arm applied ([`compensate`]).
//! - [`error_dynamics`]: the continuous error model F, G, Q of thesis 3.9-3.11 (with the
//!   Gauss-Markov PSD corrected per ERRATA) and its discretization Φ, Q_d.
//! - [`BaroLoop`]: a third-order baro-damped height channel.
//! - [`ImuSample`] and [`RigidTransform`]: the plain IMU row and sensor mounting it consumes
//!   (the run-log crate reads them from files).
//!
//! Conventions: `docs/conventions.md`. Attitude errors are rotation vectors ψ in NED with
//! C_b^n(true) = Exp(ψ) C_b^n(estimate).
#![deny(missing_docs)]

pub mod attitude;
mod baro;
pub mod error_dynamics;
mod imu_model;
mod sensor;
mod strapdown;

pub use baro::BaroLoop;
pub use imu_model::{compensate, ImuCorrections, ImuErrorModel, RowHistory};
pub use sensor::{ImuSample, MountError, RigidTransform};
pub use strapdown::{propagate, ImuIncrement, NavState, Strapdown};

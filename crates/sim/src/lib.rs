//! Synthesis of inertial run logs: the physics a simulated flight obeys, written independently
//! of the mechanization that navigates it.
//!
//! - [`FlightProfile`]: smooth trajectories like the thesis's 4.3 profiles
//!   ([`FlightProfile::approach`], [`FlightProfile::cruise`], [`FlightProfile::stationary`]),
//!   with exact position, velocity, acceleration, attitude and body rate at any time
//!   ([`Kinematics`]).
//! - [`synthesize_imu`]: exact sensor-frame angular rate and specific force (increments over
//!   each interval, by Gauss-Legendre quadrature) from the trajectory in ECEF, through a
//!   mounting `T_BS` with lever arm; then [`ImuErrorRealization`] seeds the sensor errors.
//! - [`HandoffSigmas`] and [`draw_handoff`]: the handoff with honest errors.
//! - [`simulate_landmarks`]: known world points observed through the true camera rig
//!   ([`CameraRig`]) at latency-stamped frames ([`LatencyModel`]), with shared and individual
//!   map errors ([`MapErrors`]) over a [`SyntheticTerrain`].
//! - [`simulate_run`]: a whole run log (IMU, handoff, truth, optionally landmarks);
//!   [`Scenario`] reads the TOML that `vanspr sim` takes.
//!
//! The simulator shares with the mechanization only the WGS-84 conversions and normal gravity
//! of `vanspr-geodesy`, each pinned there to published values, so a shared mistake cannot
//! cancel out. Its equations of motion are in ECEF; the mechanization's are in NED.
#![deny(missing_docs)]

pub mod appearance;
mod baro;
mod error;
mod frames;
mod handoff;
mod imu_synth;
mod landmarks;
mod latency;
mod map_errors;
mod profile;
pub mod relief;
mod rig;
mod run;
mod scenario;
pub mod shadows;
mod suite;
mod terrain;
mod truth_terrain;
pub mod turbulence;

pub use baro::{simulate_baro, BaroSimSpec};
pub use error::SimError;
pub use frames::{
    simulate_frames, true_camera_pose, truth_world, FrameRun, FrameSimSpec, ImageDefects,
    TruthDraw, WorldErrors,
};
pub use handoff::{draw_handoff, HandoffSigmas};
pub use imu_synth::{imu_mount, synthesize_imu, ImuErrorRealization, TrueImuSample};
pub use landmarks::{simulate_landmarks, LandmarkRun, LandmarkSimSpec};
pub use latency::LatencyModel;
pub use map_errors::MapErrors;
pub use profile::{true_airspeed_mps, Descent, FlightProfile, Kinematics, Oscillation, Wind};
pub use rig::{forward_camera_rotation, CameraRig};
pub use run::{simulate_run, truth_at, RunSpec, SimulatedRun};
pub use scenario::{Scenario, SCENARIO_FORMAT};
pub use suite::{
    simulate_run_with_frames, ApproachSpec, CruiseSpec, SiteSpec, Suite, SuiteRun, SUITE_FORMAT,
};
pub use terrain::SyntheticTerrain;

/// One uniform draw in [0, 1).
pub(crate) fn uniform(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    rand_distr::Distribution::<f64>::sample(&rand_distr::StandardUniform, rng)
}

/// One standard normal draw.
pub(crate) fn standard_normal(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, rng)
}

//! Measurement updates for the UKF (the "updater" of an OpenVINS-style estimator).
//!
//! - [`LandmarkUpdater`]: the tight update. Known world points observed at pixels update the
//!   full state: h(χ) projects each point through sigma point χ's camera pose at its own
//!   capture time (the stamp shifted by χ's time-offset state), through `T_BS` corrected by
//!   χ's mount-rotation state, with the map offsets of χ's consider states. Per-point gating,
//!   then a joint NIS gate; divergence is flagged after a run of failed frames, and the
//!   navigation covariance is inflated until good data is accepted again.
//!
//! - [`MapStates`]: the map's errors as consider states (a site-wide north/east shift, the
//!   vertical bias and its slopes): their names, priors, place in the layout and decorrelation
//!   as the view moves over the ground.
//!
//! - [`grid`]: the thesis's nine-render grid measurement (3.2.8.2-3.2.8.6), a horizontal
//!   position from mean pixel shifts, for reproduction and comparison.
//!
//! The model, Jacobian and noise are derived in `docs/tight-update.md`.
#![deny(missing_docs)]

mod error;
pub mod grid;
mod landmark;
mod map_states;
mod observations;

pub use error::UpdaterError;
pub use landmark::{CameraRig, FrameReport, LandmarkUpdateOptions, LandmarkUpdater};
pub use map_states::MapStates;
pub use observations::{LandmarkAccuracy, LandmarkObservation};

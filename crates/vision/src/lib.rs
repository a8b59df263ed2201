//! Features and matching for VANSPR: which features of a real frame correspond to a render
//! of the world, reliably enough to drive the filter.
//!
//! - [`correlate`]: normalized cross-correlation of masked images, to find a rectified frame
//!   in a coarse orthoimage by its structure.
//! - [`diagnostics`]: the side-by-side real | render picture of a matched frame.
//! - [`features`]: OpenCV SIFT and ratio-test matching.
//! - [`image_io`]: frames from PNG/JPEG files as 8-bit gray.
//! - [`pnp`]: RANSAC PnP, to choose geometric inliers (and to solve a pose).
//! - [`rectify`]: a frame resampled onto the ground plane, north up, to match orthoimagery.
//! - [`tracking`]: pyramidal Lucas-Kanade, to carry a keyframe's keypoints into the frames
//!   after it.
//! - [`frame`]: a frame against a render: support-region filtering on the render's labels and
//!   depth, starvation fallbacks, back-projection into world points, and the reasons for
//!   "no update".
//!
//! OpenCV through the `opencv` crate because its SIFT, matchers and PnP are the reference
//! implementations the thesis's results came from, and its pyramidal Lucas-Kanade the
//! reference tracker; only core, imgproc, features2d, calib3d, flann and video (with dnn,
//! which the crate's video bindings need) are linked.
#![deny(missing_docs)]

pub mod correlate;
pub mod diagnostics;
pub mod features;
pub mod frame;
pub mod image_io;
pub mod pnp;
pub mod rectify;
pub mod tracking;
pub mod video;

pub use features::{match_ratio, nearest_k, Features, Keypoint, Match, NearestTwo, Sift};
pub use frame::{
    lacks_contrast, support_is_clean, Correspondence, FrameMatcher, FrameMatches, MatchOptions,
    NoUpdate,
};
pub use pnp::{refine_pnp, solve_pnp_ransac, PnpSolution};

/// OpenCV or input failures.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// OpenCV reported an error.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    /// The input was malformed.
    #[error("{0}")]
    Input(String),
}

//! The contract between the tight update and where its points come from: what a frame gives
//! ([`FrameObservations`]), the source that gives it ([`ObservationSource`]), and the filter's
//! prediction as the vision front end and global capture read it ([`prediction_of`]).

use vanspr_capture::Prediction;
use vanspr_render::BodyPose;
use vanspr_runlog::LandmarkObservation;
use vanspr_ukf::{StateLayout, Ukf};

/// What a frame gave the tight update.
pub enum FrameObservations {
    /// Points with their measured pixels; `matches` is how many candidates there were.
    Points {
        /// The observations.
        observations: Vec<LandmarkObservation>,
        /// Each observation's pixel sigma, where the front end knows it.
        pixel_sigmas_px: Option<Vec<f64>>,
        /// Candidate matches before geometric rejection.
        matches: usize,
        /// How the points were found, when not the usual way (for `updates.csv`).
        note: Option<String>,
    },
    /// A global capture's fix of the camera's position.
    Fix {
        /// The fix.
        fix: vanspr_capture::Fix,
        /// Putative matches against the map index.
        matches: usize,
        /// The accepted hypothesis's PnP inliers.
        inliers: usize,
        /// Every hypothesis considered and its verdict.
        report: vanspr_capture::Report,
    },
    /// The frame gives no update, for this reason.
    NoUpdate(String),
}

/// Where the tight update's points come from, frame by frame.
pub trait ObservationSource {
    /// The stamps of the frames it offers, in time order.
    fn stamps(&self) -> &[i64];
    /// The points of the frame stamped `stamp_ns`, with the filter propagated to its capture.
    fn observe(&mut self, stamp_ns: i64, filter: &Ukf) -> FrameObservations;
    /// Pass over the frame stamped `stamp_ns` unobserved (a live run dropped it).
    fn skip(&mut self, _stamp_ns: i64) {}
    /// What of the world it holds in memory and on the device, for `summary.json` (null
    /// where it renders nothing).
    fn world_memory(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// The filter's mean pose, position covariance and largest attitude sigma.
pub fn prediction_of(filter: &Ukf) -> Prediction {
    let nav = &filter.mean().nav;
    let p = filter.covariance();
    Prediction {
        body: BodyPose {
            position: nav.pos,
            rpy_rad: vanspr_inertial::attitude::rpy_from_quat(&nav.q_b_to_n),
        },
        cov_ned_m2: p
            .fixed_view::<3, 3>(StateLayout::POS, StateLayout::POS)
            .into_owned(),
        sigma_att_rad: (0..3)
            .map(|k| p[(StateLayout::ATT + k, StateLayout::ATT + k)])
            .fold(0.0, f64::max)
            .sqrt(),
    }
}

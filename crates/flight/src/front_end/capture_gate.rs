//! The capture gate: where the world has a map index, a lost prediction (its 3-sigma region
//! wider than the view) is searched for by global capture instead of rendered; and a prior
//! that comes from a capture's fix is matched at the strict ratio only until it is
//! confirmed.

use vanspr_capture::{GlobalCapture, Prediction};
use vanspr_render::ViewPose;
use vanspr_stages::StageClock;
use vanspr_vision::FrameMatcher;

use crate::observation::FrameObservations;

/// After a capture's fix the prior takes matches at the strict ratio only, until its larger
/// horizontal sigma is below this: the fix is one measurement, and a wide prior over coarse
/// imagery is where a loose ratio's few inliers lock falsely (docs/capture.md).
const CAPTURED_CONFIRMED_SIGMA_M: f64 = 5.0;

/// Global capture and the starved ratios it holds aside.
pub(super) struct CaptureGate<'a> {
    capture: GlobalCapture<'a>,
    /// The starved ratios put aside while the prior comes from a capture's fix and is still
    /// wider than `CAPTURED_CONFIRMED_SIGMA_M`.
    held_starved_ratios: Option<Vec<f64>>,
}

impl<'a> CaptureGate<'a> {
    pub fn new(capture: GlobalCapture<'a>) -> Self {
        Self {
            capture,
            held_starved_ratios: None,
        }
    }

    /// Whether the prediction is lost (global capture's word).
    pub fn is_lost(&mut self, pose: &ViewPose, prediction: &Prediction) -> bool {
        self.capture.is_lost(pose, prediction)
    }

    /// A lost frame: an attempt where one is due, its fix or why none. A fix holds the
    /// `matchers`' starved ratios aside.
    pub fn attempt<'m>(
        &mut self,
        gray: &[u8],
        stamp_ns: i64,
        pose: &ViewPose,
        prediction: &Prediction,
        clock: &StageClock,
        matchers: impl Iterator<Item = &'m mut FrameMatcher>,
    ) -> FrameObservations {
        if !self.capture.due() {
            return FrameObservations::NoUpdate(
                "lost (3-sigma wider than the view): global capture attempts every other frame (every eighth where its last search region held no imagery)".into(),
            );
        }
        let attempt = clock.time("global capture", || {
            self.capture
                .attempt(gray, stamp_ns, pose, prediction, clock)
        });
        let (matches, inliers) = (attempt.matches(), attempt.inliers());
        match attempt.fix {
            Some(fix) => {
                hold_starved_ratios(matchers, &mut self.held_starved_ratios, true);
                FrameObservations::Fix {
                    fix,
                    matches,
                    inliers,
                    report: attempt.report,
                }
            }
            None => FrameObservations::NoUpdate(attempt.report.to_string()),
        }
    }

    /// A frame that is not lost: the held ratios given back to the `matchers` once the
    /// prior is confirmed.
    pub fn confirm<'m>(
        &mut self,
        prediction: &Prediction,
        matchers: impl Iterator<Item = &'m mut FrameMatcher>,
    ) {
        if self.held_starved_ratios.is_some() {
            let [n, e] = prediction.sigma_ne_m();
            if n.max(e) <= CAPTURED_CONFIRMED_SIGMA_M {
                hold_starved_ratios(matchers, &mut self.held_starved_ratios, false);
            }
        }
    }
}

/// The `matchers`' starved ratios put aside into `held` (`hold`), or given back from it;
/// holding twice or giving back what is not held changes nothing.
pub(super) fn hold_starved_ratios<'m>(
    matchers: impl Iterator<Item = &'m mut FrameMatcher>,
    held: &mut Option<Vec<f64>>,
    hold: bool,
) {
    match (hold, held.take()) {
        (true, None) => {
            for matcher in matchers {
                *held = Some(std::mem::take(&mut matcher.options.starved_ratios));
            }
        }
        (false, Some(ratios)) => {
            for matcher in matchers {
                matcher.options.starved_ratios.clone_from(&ratios);
            }
        }
        (_, unchanged) => *held = unchanged,
    }
}

//! The up-sampled retry: distant terrain's features can be finer than the native pyramid's
//! finest scale, so a starved frame is described again, with its render, from the
//! up-sampled octave (about four times the native work), under a backoff.

use vanspr_camera::Camera;
use vanspr_render::ViewPose;
use vanspr_stages::StageClock;
use vanspr_vision::{Features, FrameMatcher, FrameMatches, MatchOptions};

use super::render_cache::CachedRender;
use crate::FlightError;

/// How often a starved frame is described again from the up-sampled octave: after each
/// retry that fails, the next 2, 4, then at most 8 starved frames go without, so that a
/// stretch of frames past the imagery (starved at any octave) does not pay for it at every
/// frame; a retry that matches resets it.
#[derive(Debug, Default)]
struct Backoff {
    skip: usize,
    next_skip: usize,
}

impl Backoff {
    const LONGEST: usize = 8;

    /// Whether to retry this starved frame (counting it as skipped when not).
    fn ready(&mut self) -> bool {
        if self.skip == 0 {
            return true;
        }
        self.skip -= 1;
        false
    }

    fn record(&mut self, matched: bool) {
        if matched {
            self.next_skip = 0;
        } else {
            self.next_skip = (self.next_skip * 2).clamp(2, Self::LONGEST);
            self.skip = self.next_skip;
        }
    }
}

/// The up-sampled octave's detectors, one for the render and one for the frame, so that a
/// retry describes the two at once, one a thread; and the backoff.
pub(super) struct FineRetry {
    /// The render's detector (its starved ratios are held with the native matcher's).
    pub render: FrameMatcher,
    frame: FrameMatcher,
    backoff: Backoff,
}

impl FineRetry {
    /// The detectors of `native`'s options from the up-sampled octave.
    pub fn new(native: &MatchOptions) -> Result<Self, FlightError> {
        let fine = || {
            FrameMatcher::new(MatchOptions {
                finest_octave: -1,
                ..native.clone()
            })
            .map_err(FlightError::Matcher)
        };
        Ok(Self {
            render: fine()?,
            frame: fine()?,
            backoff: Backoff::default(),
        })
    }

    /// Whether a starved frame is retried now (counting it as skipped when not).
    pub fn ready(&mut self) -> bool {
        self.backoff.ready()
    }

    /// The frame `gray` described from the up-sampled octave and matched against `cached`'s
    /// render, described so once; None where it still does not match.
    pub fn retry(
        &mut self,
        gray: &[u8],
        camera: &Camera,
        cached: &mut CachedRender,
        pose: &ViewPose,
        clock: &StageClock,
    ) -> Option<FrameMatches> {
        let retried = clock.time("up-sampled retry", || {
            let (render_sift, frame_sift) = (&mut self.render, &mut self.frame);
            // The frame on a second thread while this one describes the render (once a
            // render): a retry's two descriptions were its whole cost.
            let real: Features = std::thread::scope(|scope| {
                let real = scope.spawn(|| frame_sift.frame_features(gray, camera).ok());
                if cached.fine.is_none() {
                    cached.fine = render_sift.render_features(&cached.view).ok();
                }
                real.join().ok().flatten()
            })?;
            let synthetic = cached.fine.as_ref()?;
            render_sift
                .match_features(&real, camera, synthetic, &cached.view, pose)
                .ok()
        });
        self.backoff.record(retried.is_some());
        retried
    }
}

//! The vision front end: given a frame's features and the filter's prediction, track the last
//! matched frame's inliers into it (between keyframes), else render the world at the predicted
//! camera pose (or reuse the last render), match the frame against it, retry a starved frame
//! from the up-sampled octave, search a grid of renders after a coast, and back-project the
//! matches into world points for the tight update. A lost prediction goes to global capture.
//!
//! Its policies, each owning its state: [`render_cache`], [`fine_retry`], [`wide_search`],
//! [`capture_gate`]; the set-up of what it renders and matches with in [`setup`].

mod capture_gate;
mod diagnostics;
mod fine_retry;
mod render_cache;
mod setup;
#[cfg(test)]
pub(crate) mod tests;
mod wide_search;

use std::collections::BTreeSet;

use nalgebra::Vector3;
use vanspr_capture::{GlobalCapture, Prediction};
use vanspr_render::{View, ViewPose};
use vanspr_runlog::LandmarkObservation;
use vanspr_stages::StageClock;
use vanspr_vision::tracking::Pyramid;
use vanspr_vision::{Correspondence, Features, FrameMatcher, FrameMatches, NoUpdate};

pub use self::diagnostics::Diagnostics;
pub use self::setup::{poses_on_grid, world_accuracy, Viewer, VisionSetup};

use self::capture_gate::CaptureGate;
use self::fine_retry::FineRetry;
use self::render_cache::RenderCache;
use self::wide_search::WideSearch;
use crate::frames::ReadFrame;
use crate::observation::FrameObservations;
use crate::options::{FrontEndPath, RunOptions, SiftOctave};
use crate::tracks::TrackSource;
use crate::FlightError;

/// Pixel sigma of a real-to-render match, beside its real keypoint's own localization sigma
/// (1 px at the native pyramid's finest octave, doubling per octave): the render's difference
/// from a real frame (resampling, texture blur, shading); measured in docs/tight-update.md.
const MATCH_RENDER_SIGMA_PX: f64 = 1.1;
/// World points within this many metres of each other are taken as one map point across
/// frames, so the updater sees a re-observed feature as the same point (and its map error as
/// shared between the frames that see it).
const POINT_CELL_M: f64 = 2.0;
/// One frame in this many gets a side-by-side diagnostic picture.
const DIAGNOSTIC_EVERY: usize = 25;

/// The pixel sigma of a match whose real keypoint localizes to `keypoint_sigma_px`.
///
/// A tracked frame carries its match's error whole: the real keypoint's misplacement and the
/// render's difference from the frame are the same in every frame of the chain, where SIFT
/// again on each frame would have drawn the real keypoint's error afresh. Counted as
/// independent, a chain of T frames would weigh that one error T times. So where the frames
/// between keyframes are tracked, every observation of a chain (the keyframe's too) carries
/// the match's variance times the chain's length, which makes the chain's T observations
/// worth one of the match, beside each track's own growing sigma, which is independent from
/// step to step.
fn match_pixel_sigma_px(keypoint_sigma_px: f64) -> f64 {
    MATCH_RENDER_SIGMA_PX.hypot(keypoint_sigma_px)
}

fn point_id(p: &Vector3<f64>) -> u64 {
    let cell = |x: f64| ((x / POINT_CELL_M).round() as i64 as u64) & 0x1F_FFFF;
    (cell(p.x) << 42) | (cell(p.y) << 21) | cell(p.z)
}

/// A described frame against a render.
enum Matched {
    /// Matches, and how they were found when not the usual way (for `updates.csv`).
    Found {
        matches: FrameMatches,
        via: Option<String>,
    },
    /// Matched, but not enough.
    Failed(NoUpdate),
    /// No render to match against, and why.
    NoRender(String),
}

/// What the front end does with a frame, as the run's options set it.
struct Policy {
    render_every: usize,
    object_points: bool,
    /// Whether the frames between keyframes are tracked.
    tracking: bool,
}

/// The vision front end of the tight update.
pub struct FrontEnd<'a> {
    viewer: Viewer,
    policy: Policy,
    cache: RenderCache,
    /// For a starved frame in the adaptive mode: SIFT again from the up-sampled octave.
    fine: Option<FineRetry>,
    wide_search: WideSearch,
    /// Global capture, where the world has a map index.
    capture: Option<CaptureGate<'a>>,
    /// What the next frame tracks, when the last frame matched.
    tracks: Option<TrackSource>,
    diagnostics: Option<Diagnostics<'a>>,
    frames_observed: usize,
    clock: StageClock,
}

impl<'a> FrontEnd<'a> {
    /// From a vision set-up's viewer, pictures to `diagnostics` (if any) and global capture
    /// (where the world has an index).
    pub fn new(
        viewer: Viewer,
        options: &RunOptions,
        diagnostics: Option<Diagnostics<'a>>,
        clock: StageClock,
        capture: Option<GlobalCapture<'a>>,
    ) -> Result<Self, FlightError> {
        let fine = match options.sift_octave {
            SiftOctave::Adaptive => Some(FineRetry::new(&viewer.matcher.options)?),
            SiftOctave::Native | SiftOctave::Upsampled => None,
        };
        let policy = Policy {
            render_every: options.render_every.max(1),
            object_points: options.object_points,
            tracking: options.front_end == FrontEndPath::Tracking,
        };
        Ok(Self {
            viewer,
            cache: RenderCache::new(policy.render_every, policy.tracking),
            policy,
            fine,
            wide_search: WideSearch::default(),
            capture: capture.map(CaptureGate::new),
            tracks: None,
            diagnostics,
            frames_observed: 0,
            clock,
        })
    }

    /// The matchers whose starved ratios a captured prior holds aside: the native one and
    /// the up-sampled render's.
    fn ratio_matchers<'m>(
        matcher: &'m mut FrameMatcher,
        fine: &'m mut Option<FineRetry>,
    ) -> impl Iterator<Item = &'m mut FrameMatcher> {
        std::iter::once(matcher).chain(fine.as_mut().map(|f| &mut f.render))
    }

    /// The frame stamped `stamp_ns`, seen from `prediction`: its world points, or why none.
    pub fn observe(
        &mut self,
        frame: ReadFrame,
        stamp_ns: i64,
        prediction: &Prediction,
    ) -> FrameObservations {
        let pose = self.viewer.camera_pose(&prediction.body);
        let clock = self.clock.clone();
        if let Some(lost) = self.observe_lost(&frame, stamp_ns, &pose, prediction) {
            return lost;
        }
        let ReadFrame {
            features,
            pyramid,
            keyframe,
            pixels,
        } = frame;
        if self.policy.tracking && !keyframe {
            let tracked = clock.time("track", || self.match_tracked(pyramid.as_ref(), &pose));
            if let Some(Ok(matches)) = tracked {
                self.tracks = TrackSource::after(&matches, pyramid);
                return self.conclude(Ok(matches), stamp_ns, None);
            }
        }
        // A keyframe, or a frame with nothing to track from (or too few tracks holding): its
        // features from the reader, or described here, matched as without tracking.
        let real = match features {
            Some(real) => real,
            None => {
                let Some(gray) = pixels.as_ref() else {
                    return FrameObservations::NoUpdate(
                        "a frame to track came without its pixels".into(),
                    );
                };
                let viewer = &mut self.viewer;
                match clock.time("describe frame (main thread)", || {
                    viewer.matcher.frame_features(gray, &viewer.camera)
                }) {
                    Ok(real) => real,
                    Err(no_update) => return FrameObservations::NoUpdate(no_update.to_string()),
                }
            }
        };
        if keyframe {
            // A keyframe is matched against a fresh render at its own prediction.
            self.cache.clear();
        }
        let gray = pixels.as_deref().map(Vec::as_slice);
        let (result, via) = match self.match_described(&real, gray, stamp_ns, prediction, &pose) {
            Matched::Found { matches, via } => (Ok(matches), via),
            Matched::Failed(no_update) => (Err(no_update), None),
            Matched::NoRender(reason) => return FrameObservations::NoUpdate(reason),
        };
        self.tracks = result
            .as_ref()
            .ok()
            .and_then(|m| TrackSource::after(m, pyramid));
        self.conclude(result, stamp_ns, via)
    }

    /// Lost: a render at the prior may not overlap the frame at all, so the map index is
    /// searched instead (where the world has one and the frame its pixels). None where the
    /// prediction is not lost: a captured prior's held ratios are then given back once it is
    /// confirmed.
    fn observe_lost(
        &mut self,
        frame: &ReadFrame,
        stamp_ns: i64,
        pose: &ViewPose,
        prediction: &Prediction,
    ) -> Option<FrameObservations> {
        let gate = self.capture.as_mut()?;
        let matchers = Self::ratio_matchers(&mut self.viewer.matcher, &mut self.fine);
        match frame.pixels.as_ref() {
            Some(gray) if gate.is_lost(pose, prediction) => {
                self.tracks = None;
                self.cache.clear();
                Some(gate.attempt(gray, stamp_ns, pose, prediction, &self.clock, matchers))
            }
            _ => {
                gate.confirm(prediction, matchers);
                None
            }
        }
    }

    /// A described frame against the render at `pose` (fresh or reused): its matches, or why
    /// none, after the up-sampled retry of a starved frame and, after a coast, the wide
    /// search; or why no render was had.
    fn match_described(
        &mut self,
        real: &Features,
        gray: Option<&[u8]>,
        stamp_ns: i64,
        prediction: &Prediction,
        pose: &ViewPose,
    ) -> Matched {
        let fresh = match self
            .cache
            .render_or_reuse(&mut self.viewer, pose, &self.clock)
        {
            Ok(fresh) => fresh,
            Err(reason) => return Matched::NoRender(reason),
        };
        let Some(cached) = self.cache.entry.as_mut() else {
            return Matched::NoRender("no render".into());
        };
        let viewer = &mut self.viewer;
        let mut result = self.clock.time("match", || {
            viewer.matcher.match_features(
                real,
                &viewer.camera,
                &cached.features,
                &cached.view,
                pose,
            )
        });
        let mut via = None;
        // The backoff counts every described frame, starved or not.
        let retry_ready = self.fine.as_mut().map(FineRetry::ready);
        if let (Err(NoUpdate::Starved(first)), Some(fine), Some(gray), Some(true)) =
            (&result, self.fine.as_mut(), gray, retry_ready)
        {
            if let Some(matches) = fine.retry(gray, &viewer.camera, cached, pose, &self.clock) {
                via = Some(format!("up-sampled SIFT octave ({first})"));
                result = Ok(matches);
            }
        }
        if fresh
            && self.wide_search.due(stamp_ns)
            && real.keypoints.len() >= viewer.matcher.options.min_inliers
        {
            if let Err(first) = &result {
                let searched = self.clock.time("wide search", || {
                    self.wide_search
                        .search(viewer, real, prediction, pose, stamp_ns, first)
                });
                result = match searched {
                    Ok((matches, render, note)) => {
                        self.cache.entry = Some(render);
                        via = Some(note);
                        Ok(matches)
                    }
                    Err(no_update) => Err(no_update),
                };
            }
        }
        match result {
            Ok(matches) => Matched::Found { matches, via },
            Err(no_update) => Matched::Failed(no_update),
        }
    }

    /// Over how many frames one match's error recurs (see `match_pixel_sigma_px`): the keyframe
    /// interval where the frames between are tracked, else 1.
    fn frames_per_match(&self) -> f64 {
        match self.policy.tracking {
            true => self.policy.render_every as f64,
            false => 1.0,
        }
    }

    /// The imagery its renderer holds on the device.
    pub fn imagery_on_device(&self) -> vanspr_render::ImageryOnDevice {
        self.viewer.renderer.imagery_on_device()
    }

    /// What the renderer holds of the terrain on its device.
    pub fn terrain_on_device(&self) -> vanspr_render::TerrainOnDevice {
        self.viewer.renderer.terrain_on_device()
    }

    /// Whether the next frame can be tracked from this one (it matched).
    pub fn has_track_source(&self) -> bool {
        self.tracks.is_some()
    }

    /// A frame's matches tracked from the last matched frame into `pyramid`; None where
    /// there is nothing to track from (no matched frame, or its render is gone).
    fn match_tracked(
        &self,
        pyramid: Option<&Pyramid>,
        pose: &ViewPose,
    ) -> Option<Result<FrameMatches, NoUpdate>> {
        let (source, to) = (self.tracks.as_ref()?, pyramid?);
        self.cache.entry.as_ref()?;
        Some(source.track_into(to, &self.viewer.camera, pose, &self.viewer.matcher.options))
    }

    /// The frame's outcome against the cached render: its points (and, for one frame in
    /// `DIAGNOSTIC_EVERY`, a picture), or why none, which drops the render.
    fn conclude(
        &mut self,
        result: Result<FrameMatches, NoUpdate>,
        stamp_ns: i64,
        via: Option<String>,
    ) -> FrameObservations {
        let Some(cached) = self.cache.entry.as_ref() else {
            return FrameObservations::NoUpdate("no render".into());
        };
        let view = &cached.view;
        self.frames_observed += 1;
        if let (Ok(m), Some(diagnostics)) = (&result, self.diagnostics.as_mut()) {
            if (self.frames_observed - 1) % DIAGNOSTIC_EVERY == DIAGNOSTIC_EVERY / 2 {
                diagnostics.write(stamp_ns, view, m);
            }
        }
        match result {
            Ok(m) => {
                self.wide_search.matched(stamp_ns);
                self.points_of(&m, view, stamp_ns, via)
            }
            Err(no_update) => {
                // Without tracking the next frame renders afresh. With it, the next keyframe
                // does, and the frames before it try this render again: in a stretch of
                // starved frames a render (and its up-sampled features) per frame is what
                // cost the most.
                if !self.policy.tracking {
                    self.cache.clear();
                }
                FrameObservations::NoUpdate(no_update.to_string())
            }
        }
    }

    /// The matches' world points, one per map cell, as observations with their pixel sigmas;
    /// points on objects only when the run uses them.
    fn points_of(
        &self,
        m: &FrameMatches,
        view: &View,
        stamp_ns: i64,
        via: Option<String>,
    ) -> FrameObservations {
        let mut seen = BTreeSet::new();
        let [w, _] = view.size();
        let on_object = |c: &&Correspondence| {
            let (u, v) = (
                c.synthetic_px.x.round() as u32,
                c.synthetic_px.y.round() as u32,
            );
            view.label
                .get((v * w + u) as usize)
                .is_some_and(|l| *l >= vanspr_render::view::LABEL_FIRST_OBJECT)
        };
        let (observations, pixel_sigmas_px): (Vec<_>, Vec<_>) = m
            .inliers
            .iter()
            .filter(|c| self.policy.object_points || !on_object(c))
            .filter(|c| seen.insert(point_id(&c.point_local_m)))
            .map(|c| {
                let g = self.viewer.local.geodetic_of(&c.point_local_m);
                let observation = LandmarkObservation {
                    t_ns: stamp_ns,
                    id: point_id(&c.point_local_m),
                    lat_deg: g.lat_deg(),
                    lon_deg: g.lon_deg(),
                    h_m: g.h_m,
                    u_px: c.real_px.x,
                    v_px: c.real_px.y,
                };
                let matched = match_pixel_sigma_px(c.pixel_sigma_px);
                let sigma =
                    (self.frames_per_match() * matched.powi(2) + c.track_sigma_px.powi(2)).sqrt();
                (observation, sigma)
            })
            .unzip();
        FrameObservations::Points {
            observations,
            pixel_sigmas_px: Some(pixel_sigmas_px),
            matches: m.putative,
            note: via,
        }
    }
}

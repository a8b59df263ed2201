//! The vision front end: given a frame's features and the filter's prediction, render the
//! world at the predicted camera pose (or reuse the last render), match the frame against it,
//! retry a starved frame from the up-sampled octave, search a grid of renders after a coast,
//! and back-project the matches into world points for the tight update.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use vanspr_camera::Camera;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{BodyPose, RenderOptions, Renderer, View, ViewPose};
use vanspr_runlog::{CameraStream, LandmarkAccuracy, LandmarkObservation, RigidTransform, RunLog};
use vanspr_vision::image_io::{read_gray, GrayImage};
use vanspr_vision::tracking::Pyramid;
use vanspr_vision::{Correspondence, Features, FrameMatcher, FrameMatches, MatchOptions, NoUpdate};
use vanspr_world::World;

use crate::frames::{FrameReader, ReadFrame, ReaderPlan};
use crate::observation::FrameObservations;
use crate::options::{FrontEndPath, RunOptions, SiftOctave};
use crate::schedule::select_frames;
use crate::tracks::TrackSource;
use crate::FlightError;
use vanspr_capture::{GlobalCapture, Prediction};
use vanspr_stages::StageClock;

/// Pixel sigma of a real-to-render match, beside its real keypoint's own localization sigma
/// (1 px at the native pyramid's finest octave, doubling per octave): the render's difference
/// from a real frame (resampling, texture blur, shading). Measured on the 15 seed-replica runs
/// (`make bench`'s suite, tight): one fixed 1.5 px per match gave mean spherical 4.28 m,
/// horizontal 2.09 m, ANEES 25.9 for 25 states; 1.1 px beside each keypoint's sigma, 4.17 m,
/// 1.96 m and 24.3.
const MATCH_RENDER_SIGMA_PX: f64 = 1.1;
/// Over what ground distance the elevation error stays correlated, metres. It sets both how
/// fast the vertical map state forgets (distance over ground speed) and the slope states'
/// sigma (vertical sigma over it). Measured on the seed-replica suite, whose truth worlds vary
/// their bias over a 1.5 km wavelength: ANEES 49 at 10 km (slopes too tight: the mount roll
/// absorbed the tilt), 29.6 at 3 km, 28.4 at 2 km (58 % of epochs in band), 28.8 at 1.5 km;
/// 1 km let the map's bias leak into the altitude (vertical error grew to the bias).
const VERTICAL_CORRELATION_M: f64 = 2000.0;
/// World points within this many metres of each other are taken as one map point across
/// frames, so the updater sees a re-observed feature as the same point (and its map error as
/// shared between the frames that see it).
const POINT_CELL_M: f64 = 2.0;
/// One frame in this many gets a side-by-side diagnostic picture.
const DIAGNOSTIC_EVERY: usize = 25;
/// The wide search's grid spacing: this many sigmas of the prior's horizontal position, and
/// at least `WIDE_SEARCH_MIN_M` (a render a few metres off fails as the first did).
const WIDE_SEARCH_SIGMAS: f64 = 2.0;
const WIDE_SEARCH_MIN_M: f64 = 25.0;
/// The wide search runs only after this long without a matched frame (a coast), and at most
/// once in this long: a frame that is merely starved (a view past the imagery, a bland field)
/// is not helped by eight more renders, and each search costs about eight frames' work.
const WIDE_SEARCH_AFTER_NS: i64 = 3_000_000_000;
/// Each search that finds nothing doubles the wait before the next, up to this.
const WIDE_SEARCH_LONGEST_INTERVAL_NS: i64 = 12_000_000_000;

/// The map accuracy of a world's back-projected points, from its sources' stated accuracy and
/// its finest terrain bound: CE90 = 2.146 sigma, LE90 = 1.645 sigma, a uniform TIN error of
/// bound b has sigma b / sqrt(3).
pub fn world_accuracy(world: &World) -> LandmarkAccuracy {
    let m = &world.metadata;
    // The points' horizontal positions come from the orthoimagery (5 m: NAIP's specification);
    // a point may come from any layer, so the least accurate source speaks for all.
    let ce90 = m
        .imagery_layers
        .iter()
        .flat_map(|l| &l.sources)
        .map(|s| s.source.ce90_m.unwrap_or(5.0))
        .fold(None, |worst: Option<f64>, c| {
            Some(worst.map_or(c, |w| w.max(c)))
        })
        .unwrap_or(5.0);
    let le90 = m.sources.iter().map(|s| s.le90_m).fold(0.0, f64::max);
    let tin = m
        .terrain
        .iter()
        .map(|t| t.max_error_m)
        .fold(f64::INFINITY, f64::min);
    let tin = if tin.is_finite() { tin } else { 0.0 };
    LandmarkAccuracy {
        // Each match carries its own sigma; this is one at the native finest octave.
        pixel_sigma_px: match_pixel_sigma_px(1.0),
        horizontal_shift_sigma_m: ce90 / 2.146,
        vertical_bias_sigma_m: le90 / 1.645,
        vertical_bias_correlation_m: VERTICAL_CORRELATION_M,
        point_sigma_m: (tin / 3f64.sqrt()).max(0.1),
    }
}

/// The pixel sigma of a match whose real keypoint localizes to `keypoint_sigma_px`.
///
/// A tracked frame carries its match's error whole: the real keypoint's misplacement and the
/// render's difference from the frame are the same in every frame of the chain, where SIFT
/// again on each frame would have drawn the real keypoint's error afresh. Counted as
/// independent, a chain of T frames would weigh that one error T times (on the 15 seed-replica
/// runs: mean spherical 4.28 m and p90 5.80 m against 4.13 m and 5.54 m without tracking;
/// counted once a chain, 4.11 m and 5.13 m, ANEES 24.5 against 25.5 for 25 states). So where
/// the frames between keyframes are tracked, every observation of a chain (the keyframe's
/// too) carries the match's variance times the chain's length, which makes the chain's T
/// observations worth one of the match, beside each track's own growing sigma, which is
/// independent from step to step.
fn match_pixel_sigma_px(keypoint_sigma_px: f64) -> f64 {
    MATCH_RENDER_SIGMA_PX.hypot(keypoint_sigma_px)
}

fn point_id(p: &Vector3<f64>) -> u64 {
    let cell = |x: f64| ((x / POINT_CELL_M).round() as i64 as u64) & 0x1F_FFFF;
    (cell(p.x) << 42) | (cell(p.y) << 21) | cell(p.z)
}

/// Camera poses of `body` moved by cell (n, e) x `spacing_ne_m` north and east (in the NED
/// frame at the body), attitude and height kept: the grid update's renders and the wide
/// search's.
pub fn poses_on_grid(
    local: &LocalTangentFrame,
    body: &BodyPose,
    mount: &RigidTransform,
    cells: &[[i8; 2]],
    spacing_ne_m: [f64; 2],
) -> Vec<ViewPose> {
    let at_body = LocalTangentFrame::new(body.position);
    cells
        .iter()
        .map(|[n, e]| {
            let position = at_body.geodetic_of(&Vector3::new(
                *n as f64 * spacing_ne_m[0],
                *e as f64 * spacing_ne_m[1],
                0.0,
            ));
            ViewPose::from_body(
                local,
                &BodyPose { position, ..*body },
                &mount.rot_s_to_b,
                &mount.translation_m,
            )
        })
        .collect()
}

/// What every vision mode starts from: the camera, its mount, the world's local frame, a
/// renderer, a matcher, and the scheduled frames being read ahead.
pub struct VisionSetup<'a> {
    /// The log's camera.
    pub camera_stream: &'a CameraStream,
    /// Its model (with distortion).
    pub camera: Camera,
    /// Its `T_BS`.
    pub mount: RigidTransform,
    /// The world's origin.
    pub origin: Geodetic,
    /// The world's local frame.
    pub local: LocalTangentFrame,
    /// The renderer, with the ideal (undistorted) camera.
    pub renderer: Renderer,
    /// The matcher for renders.
    pub matcher: FrameMatcher,
    /// The stamps of the scheduled frames.
    pub stamps: Vec<i64>,
    /// Their features, read ahead.
    pub frames: FrameReader,
}

impl<'a> VisionSetup<'a> {
    /// Set up for flying `log` against `world` with `options`.
    /// `keep_pixels`: whether the loop describes starved frames again (the adaptive octave),
    /// so the reader must hand over each frame's pixels too; `tracking`: whether the loop
    /// takes tracked frames (the tight update does, the grid does not). The reader's stages
    /// are timed on `clock`.
    pub fn new(
        log: &'a RunLog,
        world: &World,
        options: &RunOptions,
        keep_pixels: bool,
        tracking: bool,
        clock: &StageClock,
    ) -> Result<Self, FlightError> {
        let camera_stream = log.camera.as_ref().ok_or_else(|| FlightError::NoCamera {
            log: log.dir.clone(),
        })?;
        let camera = camera_stream.sensor.camera();
        let o = world.metadata.origin;
        let origin = Geodetic::from_degrees(o[0], o[1], o[2]);
        let renderer = clock
            .time("start renderer", || {
                Renderer::new(world, &camera.ideal(), RenderOptions::default())
            })
            .map_err(FlightError::Renderer)?;
        let match_options = MatchOptions {
            ratio: options.ratio,
            starved_ratios: [0.7, 0.8]
                .into_iter()
                .filter(|r| *r > options.ratio)
                .collect(),
            thesis_window: options.thesis_window,
            finest_octave: options.sift_octave.first_octave(),
            ..MatchOptions::default()
        };
        let matcher = FrameMatcher::new(match_options.clone()).map_err(FlightError::Matcher)?;
        // Tracking needs each frame's pixels too: a frame whose keyframe gave no matches is
        // described here instead.
        let track_every = (tracking && options.front_end == FrontEndPath::Tracking)
            .then_some(options.render_every.max(1));
        let keep_pixels = keep_pixels || track_every.is_some();
        let all_stamps: Vec<i64> = camera_stream.frames.iter().map(|f| f.t_ns).collect();
        let scheduled = select_frames(&all_stamps, options.schedule, options.rate_hz);
        Ok(Self {
            camera_stream,
            camera,
            mount: camera_stream.sensor.t_bs,
            origin,
            local: LocalTangentFrame::new(origin),
            renderer,
            matcher,
            stamps: scheduled.iter().map(|&i| all_stamps[i]).collect(),
            frames: FrameReader::spawn(
                log,
                &scheduled,
                &camera,
                ReaderPlan {
                    options: match_options,
                    keep_pixels,
                    track_every,
                },
                clock.clone(),
            ),
        })
    }
}

/// After a capture's fix the prior takes matches at the strict ratio only, until its larger
/// horizontal sigma is below this: the fix is one measurement, and a wide prior over coarse
/// imagery is where a loose ratio's few inliers lock falsely (tower-45-lost500: a fix 1.1
/// sigma off, then a keyframe of 10 inliers at ratio 0.8, tracked, moved the state 45 m at a
/// sigma of 4 m; strict until 5 m, it ends 2.9 m off instead of 3.9 m).
const CAPTURED_CONFIRMED_SIGMA_M: f64 = 5.0;

/// The `matchers`' starved ratios put aside into `held` (`hold`), or given back from it;
/// holding twice or giving back what is not held changes nothing.
fn hold_starved_ratios<'m>(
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

/// With tracking, how often frames with nothing to track from (a starved stretch) render
/// afresh: every keyframe alone (5 frames) kept the seed-replica tower approach starved for 17
/// frames where a render every 3rd frame, as before keyframes were 5 apart, gave up after 7.
const STARVED_RENDER_EVERY: usize = 3;

/// How often a starved frame is described again from the up-sampled octave (about four times
/// the native work): after each retry that fails, the next
/// 2, 4, then at most 8 starved frames go without, so that a stretch of frames past the
/// imagery (starved at any octave) does not pay for it at every frame; a retry that matches
/// resets it. On the seed-replica suite's tower-30, 17 of 28 retries failed, mostly in such
/// stretches.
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

/// The last render and its features, reused for `render_every - 1` frames after it.
struct CachedRender {
    view: View,
    features: Features,
    /// Its features from the up-sampled octave, once a starved frame has needed them.
    fine: Option<Features>,
    /// Frames matched against it since it was rendered.
    age: usize,
}

/// When the wide search may run next.
#[derive(Debug)]
struct WideSearchClock {
    last_match_ns: Option<i64>,
    last_search_ns: Option<i64>,
    interval_ns: i64,
}

impl WideSearchClock {
    fn due(&self, stamp_ns: i64) -> bool {
        let coasting = self
            .last_match_ns
            .is_none_or(|t| stamp_ns - t >= WIDE_SEARCH_AFTER_NS);
        let rested = self
            .last_search_ns
            .is_none_or(|t| stamp_ns - t >= self.interval_ns);
        coasting && rested
    }
}

/// Where one frame in `DIAGNOSTIC_EVERY` gets its side-by-side picture.
struct Diagnostics<'a> {
    dir: PathBuf,
    log_dir: &'a Path,
    camera_stream: &'a CameraStream,
    /// Pictures being written, each on its own thread: decoding the frame again and encoding
    /// the picture were 1 % of a run's CPU time on the main thread. They finish before the
    /// front end is dropped, so before the run's output is committed.
    writers: Vec<std::thread::JoinHandle<()>>,
}

impl Diagnostics<'_> {
    /// Write `diagnostics/<stamp>.png`: the frame | the render, with the matches. Best effort:
    /// a picture that cannot be written is skipped, it never stops the run.
    fn write(&mut self, stamp_ns: i64, view: &View, matches: &FrameMatches) {
        let Some(name) = self
            .camera_stream
            .frames
            .iter()
            .find(|f| f.t_ns == stamp_ns)
            .map(|f| f.filename.clone())
        else {
            return;
        };
        let frame = self.log_dir.join("cam0/data").join(name);
        let dir = self.dir.clone();
        // The picture needs the render's intensity alone, not its depth and labels.
        let [width, height] = view.size();
        let render = GrayImage {
            width,
            height,
            pixels: view.gray.clone(),
        };
        let matches = matches.clone();
        let spawned = std::thread::Builder::new()
            .name("diagnostics".into())
            .spawn(move || write_picture(&frame, &dir, stamp_ns, &render, &matches));
        // Where no thread can be had, the picture is skipped, as any that cannot be written is.
        if let Ok(writer) = spawned {
            self.writers.push(writer);
        }
    }
}

impl Drop for Diagnostics<'_> {
    fn drop(&mut self) {
        for writer in self.writers.drain(..) {
            // A writer that panicked wrote no picture; the run does not depend on it.
            let _ = writer.join();
        }
    }
}

/// The side-by-side picture of `frame` and `render` as `dir/<stamp>.png`, written
/// atomically; nothing where the frame cannot be read or the picture written.
fn write_picture(
    frame: &Path,
    dir: &Path,
    stamp_ns: i64,
    render: &GrayImage,
    matches: &FrameMatches,
) {
    let Ok(real) = read_gray(frame, 1) else {
        return;
    };
    let Some(picture) = vanspr_vision::diagnostics::side_by_side(&real, render, matches) else {
        return;
    };
    if std::fs::create_dir_all(dir).is_ok() {
        let path = dir.join(format!("{stamp_ns}.png"));
        let tmp = dir.join(format!("{stamp_ns}.png.partial"));
        if picture
            .save_with_format(&tmp, image::ImageFormat::Png)
            .is_ok()
        {
            let _ = std::fs::rename(&tmp, &path);
        }
    }
}

/// The vision front end of the tight update.
pub struct FrontEnd<'a> {
    renderer: Renderer,
    matcher: FrameMatcher,
    /// For a starved frame in the adaptive mode: SIFT again from the up-sampled octave.
    fine_matcher: Option<FineMatchers>,
    camera: Camera,
    mount: RigidTransform,
    local: LocalTangentFrame,
    render_every: usize,
    object_points: bool,
    cache: Option<CachedRender>,
    fine_backoff: Backoff,
    wide_search: WideSearchClock,
    frames_observed: usize,
    diagnostics: Option<Diagnostics<'a>>,
    clock: StageClock,
    /// Whether the frames between keyframes are tracked.
    tracking: bool,
    /// What the next frame tracks, when the last frame matched.
    tracks: Option<TrackSource>,
    /// Global capture, where the world has a map index.
    capture: Option<GlobalCapture<'a>>,
    /// The starved ratios put aside while the prior comes from a capture's fix and is still
    /// wider than `CAPTURED_CONFIRMED_SIGMA_M`: it is matched at the strict ratio only.
    held_starved_ratios: Option<Vec<f64>>,
}

/// A frame as described: its native features, and its pixels (to describe it up-sampled
/// where it starves).
struct Described<'a> {
    native: &'a Features,
    gray: Option<&'a [u8]>,
}

/// The up-sampled octave's detectors: one for the render, one for the frame, so that a
/// retry describes the two at once, one a thread.
struct FineMatchers {
    render: FrameMatcher,
    frame: FrameMatcher,
}

impl<'a> FrontEnd<'a> {
    /// From a vision setup's renderer and matcher; pictures into `diagnostics_dir`, if given.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        renderer: Renderer,
        matcher: FrameMatcher,
        camera: Camera,
        mount: RigidTransform,
        local: LocalTangentFrame,
        options: &RunOptions,
        log: &'a RunLog,
        camera_stream: &'a CameraStream,
        diagnostics_dir: Option<&Path>,
        clock: StageClock,
        capture: Option<GlobalCapture<'a>>,
    ) -> Result<Self, FlightError> {
        let fine_matcher = match options.sift_octave {
            SiftOctave::Adaptive => {
                let fine = || {
                    FrameMatcher::new(MatchOptions {
                        finest_octave: -1,
                        ..matcher.options.clone()
                    })
                    .map_err(FlightError::Matcher)
                };
                Some(FineMatchers {
                    render: fine()?,
                    frame: fine()?,
                })
            }
            SiftOctave::Native | SiftOctave::Upsampled => None,
        };
        Ok(Self {
            renderer,
            matcher,
            fine_matcher,
            camera,
            mount,
            local,
            render_every: options.render_every.max(1),
            object_points: options.object_points,
            cache: None,
            fine_backoff: Backoff::default(),
            wide_search: WideSearchClock {
                last_match_ns: None,
                last_search_ns: None,
                interval_ns: WIDE_SEARCH_AFTER_NS,
            },
            frames_observed: 0,
            diagnostics: diagnostics_dir.map(|dir| Diagnostics {
                dir: dir.to_path_buf(),
                log_dir: &log.dir,
                camera_stream,
                writers: Vec::new(),
            }),
            clock,
            tracking: options.front_end == FrontEndPath::Tracking,
            tracks: None,
            capture,
            held_starved_ratios: None,
        })
    }

    /// The frame stamped `stamp_ns`, seen from `prediction`: its world points, or why none.
    pub fn observe(
        &mut self,
        frame: ReadFrame,
        stamp_ns: i64,
        prediction: &Prediction,
    ) -> FrameObservations {
        let ReadFrame {
            features,
            pyramid,
            keyframe,
            pixels,
        } = frame;
        let pose = ViewPose::from_body(
            &self.local,
            &prediction.body,
            &self.mount.rot_s_to_b,
            &self.mount.translation_m,
        );
        let clock = self.clock.clone();
        // Lost: a render at the prior may not overlap the frame at all. Search the map index
        // instead of rendering.
        if let (Some(capture), Some(gray)) = (self.capture.as_mut(), pixels.as_ref()) {
            if capture.is_lost(&pose, prediction) {
                self.tracks = None;
                self.cache = None;
                if !capture.due() {
                    return FrameObservations::NoUpdate(
                        "lost (3-sigma wider than the view): global capture attempts every other frame (every eighth where its last search region held no imagery)".into(),
                    );
                }
                let attempt = clock.time("global capture", || {
                    capture.attempt(gray, stamp_ns, &pose, prediction, &clock)
                });
                if attempt.fix.is_some() {
                    self.hold_starved_ratios(true);
                }
                return match attempt.fix {
                    Some(fix) => FrameObservations::Fix {
                        fix,
                        matches: attempt.matches,
                        inliers: attempt.inliers,
                        report: attempt.report,
                    },
                    None => FrameObservations::NoUpdate(attempt.report.to_string()),
                };
            }
        }
        if self.held_starved_ratios.is_some() {
            let [n, e] = prediction.sigma_ne_m();
            if n.max(e) <= CAPTURED_CONFIRMED_SIGMA_M {
                self.hold_starved_ratios(false);
            }
        }
        if self.tracking && !keyframe {
            let tracked = clock.time("track", || self.match_tracked(pyramid.as_ref(), &pose));
            if let Some(Ok(m)) = tracked {
                self.tracks = TrackSource::after(&m, pyramid);
                return self.conclude(Ok(m), stamp_ns, None);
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
                match clock.time("describe frame (main thread)", || {
                    self.matcher.frame_features(gray, &self.camera)
                }) {
                    Ok(real) => real,
                    Err(no_update) => return FrameObservations::NoUpdate(no_update.to_string()),
                }
            }
        };
        if keyframe {
            // A keyframe is matched against a fresh render at its own prediction.
            self.cache = None;
        }
        let described = Described {
            native: &real,
            gray: pixels.as_deref().map(Vec::as_slice),
        };
        let (result, via) = match self.match_described(described, stamp_ns, prediction, &pose) {
            Ok(matched) => matched,
            Err(reason) => return FrameObservations::NoUpdate(reason),
        };
        self.tracks = result
            .as_ref()
            .ok()
            .and_then(|m| TrackSource::after(m, pyramid));
        self.conclude(result, stamp_ns, via)
    }

    /// Put the matchers' starved ratios aside (`hold`), or give them back: a captured prior
    /// is matched at the strict ratio only until it is confirmed.
    fn hold_starved_ratios(&mut self, hold: bool) {
        let matchers = std::iter::once(&mut self.matcher)
            .chain(self.fine_matcher.as_mut().map(|fine| &mut fine.render));
        hold_starved_ratios(matchers, &mut self.held_starved_ratios, hold);
    }

    /// A described frame against the render at `pose` (fresh or reused): its matches, or why
    /// none, after the up-sampled retry of a starved frame and, after a coast, the wide
    /// search; with how they were found, for `updates.csv`. An error where no render is had.
    fn match_described(
        &mut self,
        frame: Described,
        stamp_ns: i64,
        prediction: &Prediction,
        pose: &ViewPose,
    ) -> Result<(Result<FrameMatches, NoUpdate>, Option<String>), String> {
        let Described { native: real, gray } = frame;
        let fresh = self.render_or_reuse(pose)?;
        let cached = self.cache.as_mut().ok_or("no render")?;
        let mut result = self.clock.time("match", || {
            self.matcher
                .match_features(real, &self.camera, &cached.features, &cached.view, pose)
        });
        let mut via = None;
        // Distant terrain's features can be finer than the native pyramid's finest scale: a
        // starved frame is described again, with its render, from the up-sampled octave.
        if let (Err(NoUpdate::Starved(first)), Some(fine), Some(gray), true) = (
            &result,
            self.fine_matcher.as_mut(),
            gray,
            self.fine_backoff.ready(),
        ) {
            let camera = &self.camera;
            let retried = self.clock.time("up-sampled retry", || {
                let FineMatchers {
                    render: render_sift,
                    frame: frame_sift,
                } = fine;
                // The frame on a second thread while this one describes the render (once a
                // render): a retry's two descriptions were its whole cost.
                let real = std::thread::scope(|scope| {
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
            self.fine_backoff.record(retried.is_some());
            if let Some(matches) = retried {
                via = Some(format!("up-sampled SIFT octave ({first})"));
                result = Ok(matches);
            }
        }
        // After a coast, a render at the prior that cannot be matched although the frame has
        // features: the prior may be too far off for its view to overlap the frame (a long
        // coast, a poor handoff). Search a coarse grid of renders around it before giving up.
        if fresh
            && self.wide_search.due(stamp_ns)
            && real.keypoints.len() >= self.matcher.options.min_inliers
        {
            if let Err(first) = &result {
                let clock = self.clock.clone();
                let (searched, note) = clock.time("wide search", || {
                    self.search_wide(real, prediction, pose, stamp_ns, first)
                });
                via = note.or(via);
                result = searched;
            }
        }
        Ok((result, via))
    }

    /// Over how many frames one match's error recurs (see `match_pixel_sigma_px`): the keyframe
    /// interval where the frames between are tracked, else 1.
    fn frames_per_match(&self) -> f64 {
        match self.tracking {
            true => self.render_every as f64,
            false => 1.0,
        }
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
        self.cache.as_ref()?;
        Some(source.track_into(to, &self.camera, pose, &self.matcher.options))
    }

    /// The frame's outcome against the cached render: its points (and, for one frame in
    /// `DIAGNOSTIC_EVERY`, a picture), or why none, which drops the render.
    fn conclude(
        &mut self,
        result: Result<FrameMatches, NoUpdate>,
        stamp_ns: i64,
        via: Option<String>,
    ) -> FrameObservations {
        let Some(CachedRender { view, .. }) = self.cache.as_ref() else {
            return FrameObservations::NoUpdate("no render".into());
        };
        self.frames_observed += 1;
        if let (Ok(m), Some(diagnostics)) = (&result, self.diagnostics.as_mut()) {
            if (self.frames_observed - 1) % DIAGNOSTIC_EVERY == DIAGNOSTIC_EVERY / 2 {
                diagnostics.write(stamp_ns, view, m);
            }
        }
        match result {
            Ok(m) => {
                self.wide_search.last_match_ns = Some(stamp_ns);
                self.points_of(&m, view, stamp_ns, via)
            }
            Err(no_update) => {
                // Without tracking the next frame renders afresh. With it, the next keyframe
                // does, and the frames before it try this render again: in a stretch of
                // starved frames a render (and its up-sampled features) per frame is what
                // cost the most.
                if !self.tracking {
                    self.cache = None;
                }
                FrameObservations::NoUpdate(no_update.to_string())
            }
        }
    }

    /// Reuse the last render's features for `render_every - 1` frames after it (at most
    /// `STARVED_RENDER_EVERY - 1` with tracking, where only frames with nothing to track from
    /// come here), while matching against it keeps succeeding; else render and describe the
    /// view at `pose`. Whether the render is fresh.
    fn render_or_reuse(&mut self, pose: &ViewPose) -> Result<bool, String> {
        let every = match self.tracking {
            true => self.render_every.min(STARVED_RENDER_EVERY),
            false => self.render_every,
        };
        let stale = self.cache.as_ref().is_none_or(|c| c.age + 1 >= every);
        if !stale {
            if let Some(entry) = self.cache.as_mut() {
                entry.age += 1;
            }
            return Ok(false);
        }
        self.cache = None;
        let view = match self.clock.time("render", || self.renderer.render(&[*pose])) {
            Ok(mut views) => views.remove(0),
            Err(e) => return Err(format!("render failed: {e}")),
        };
        if !view.sees_textured_world() {
            return Err(NoUpdate::NothingRendered.to_string());
        }
        let features = self
            .clock
            .time("describe render", || self.matcher.render_features(&view))
            .map_err(|e| e.to_string())?;
        self.cache = Some(CachedRender {
            view,
            features,
            fine: None,
            age: 0,
        });
        Ok(true)
    }

    /// The wide search after a failed fresh render: the matches of the best of eight renders
    /// around the prior (which becomes the cached render), or why none matched; and how the
    /// points were found, for `updates.csv`.
    fn search_wide(
        &mut self,
        real: &Features,
        prediction: &Prediction,
        pose: &ViewPose,
        stamp_ns: i64,
        first: &NoUpdate,
    ) -> (Result<FrameMatches, NoUpdate>, Option<String>) {
        self.wide_search.last_search_ns = Some(stamp_ns);
        let spacing_ne_m = prediction
            .sigma_ne_m()
            .map(|sigma| (WIDE_SEARCH_SIGMAS * sigma).max(WIDE_SEARCH_MIN_M));
        match wide_search(
            &mut self.renderer,
            &mut self.matcher,
            real,
            &self.camera,
            &self.local,
            &prediction.body,
            &self.mount,
            pose,
            spacing_ne_m,
        ) {
            Some((found, features, matches, cell)) => {
                self.wide_search.interval_ns = WIDE_SEARCH_AFTER_NS;
                let note = format!(
                    "wide search: the render at {:+.0} m north, {:+.0} m east of the prior matched ({first})",
                    cell[0] as f64 * spacing_ne_m[0],
                    cell[1] as f64 * spacing_ne_m[1]
                );
                self.cache = Some(CachedRender {
                    view: found,
                    features,
                    fine: None,
                    age: 0,
                });
                (Ok(matches), Some(note))
            }
            None => {
                self.wide_search.interval_ns =
                    (2 * self.wide_search.interval_ns).min(WIDE_SEARCH_LONGEST_INTERVAL_NS);
                let first = match first {
                    NoUpdate::Starved(why) => why.clone(),
                    other => other.to_string(),
                };
                let why = format!(
                    "{first}; no render of the wide search ({:.0} m x {:.0} m grid) matched either",
                    spacing_ne_m[0], spacing_ne_m[1]
                );
                (Err(NoUpdate::Starved(why)), None)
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
            .filter(|c| self.object_points || !on_object(c))
            .filter(|c| seen.insert(point_id(&c.point_local_m)))
            .map(|c| {
                let g = self.local.geodetic_of(&c.point_local_m);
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

/// Render the eight cells of a grid around the prior pose (north/east steps of
/// `spacing_ne_m`, the prior's attitude and height) in one submission and match the frame
/// against each; the cell with the most inliers, if any matched.
#[allow(clippy::too_many_arguments)]
fn wide_search(
    renderer: &mut Renderer,
    matcher: &mut FrameMatcher,
    real: &Features,
    camera: &Camera,
    local: &LocalTangentFrame,
    body: &BodyPose,
    mount: &RigidTransform,
    prior: &ViewPose,
    spacing_ne_m: [f64; 2],
) -> Option<(View, Features, FrameMatches, [i8; 2])> {
    let cells: Vec<[i8; 2]> = vanspr_updater::grid::GRID_CELLS[1..].to_vec();
    let poses = poses_on_grid(local, body, mount, &cells, spacing_ne_m);
    let views = renderer.render(&poses).ok()?;
    views
        .into_iter()
        .zip(cells)
        .filter(|(view, _)| view.sees_textured_world())
        .filter_map(|(view, cell)| {
            let features = matcher.render_features(&view).ok()?;
            let matches = matcher
                .match_features(real, camera, &features, &view, prior)
                .ok()?;
            Some((view, features, matches, cell))
        })
        .max_by_key(|(_, _, m, _)| m.inliers.len())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Vector2;
    use vanspr_vision::tracking::track;

    /// The sample range world with the thesis camera (ideal) and mount, a renderer, and the
    /// world's local frame.
    pub(crate) fn range_scene() -> (World, Camera, RigidTransform, Renderer, LocalTangentFrame) {
        let rig = vanspr_sim::CameraRig::thesis();
        let camera = rig.camera.ideal();
        let scene = vanspr_fixtures::rendered_world("worlds/range/range.toml", &camera);
        (
            scene.world,
            camera,
            rig.nominal_mount,
            scene.renderer,
            scene.local,
        )
    }

    /// Held, both matchers lose their starved ratios and keep the strict one; held again,
    /// nothing more is taken; given back, both have them again, and giving back twice does
    /// nothing.
    #[test]
    fn a_captured_prior_holds_the_starved_ratios_aside_until_given_back() {
        let options = MatchOptions::default();
        let mut matchers = [
            FrameMatcher::new(options.clone()).expect("SIFT"),
            FrameMatcher::new(options.clone()).expect("SIFT"),
        ];
        let mut held = None;
        hold_starved_ratios(matchers.iter_mut(), &mut held, true);
        assert!(matchers.iter().all(|m| m.options.starved_ratios.is_empty()));
        assert!(matchers.iter().all(|m| m.options.ratio == options.ratio));
        assert_eq!(held, Some(options.starved_ratios.clone()));
        hold_starved_ratios(matchers.iter_mut(), &mut held, true);
        assert_eq!(held, Some(options.starved_ratios.clone()));
        hold_starved_ratios(matchers.iter_mut(), &mut held, false);
        assert!(matchers
            .iter()
            .all(|m| m.options.starved_ratios == options.starved_ratios));
        assert_eq!(held, None);
        hold_starved_ratios(matchers.iter_mut(), &mut held, false);
        assert!(matchers
            .iter()
            .all(|m| m.options.starved_ratios == options.starved_ratios));
    }

    /// A keyframe's matches carried by Lucas-Kanade into the next frame land where that
    /// frame's pose projects their world points. Both frames are the model's own renders, a
    /// third of a second apart at 80 m/s with a degree of yaw between them, so the answer is
    /// known exactly; the tracks must hold it to a pixel.
    #[test]
    fn tracked_matches_land_where_the_next_pose_sees_their_points() {
        let (world, camera, mount, mut renderer, local) = range_scene();
        let pose_at = |north_m: f64, yaw_deg: f64| {
            let ground = world.terrain_down_at(north_m, 0.0).expect("on the terrain");
            let body = BodyPose {
                position: local.geodetic_of(&Vector3::new(north_m, 0.0, ground - 450.0)),
                rpy_rad: Vector3::new(0.0, (-5f64).to_radians(), yaw_deg.to_radians()),
            };
            ViewPose::from_body(&local, &body, &mount.rot_s_to_b, &mount.translation_m)
        };
        let (first, second) = (pose_at(-900.0, 0.0), pose_at(-873.3, 1.0));
        let views = renderer.render(&[first, second]).expect("render");
        let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
        let real = matcher
            .frame_features(&views[0].gray, &camera)
            .expect("features");
        let synthetic = matcher.render_features(&views[0]).expect("render features");
        let matched = matcher
            .match_features(&real, &camera, &synthetic, &views[0], &first)
            .expect("the keyframe matches its own render");
        let [w, h] = camera.size;
        let from = Pyramid::new(&views[0].gray, w, h).expect("pyramid");
        let to = Pyramid::new(&views[1].gray, w, h).expect("pyramid");
        let from_px: Vec<Vector2<f64>> = matched.inliers.iter().map(|c| c.real_px).collect();
        let steps = track(&from, &to, &from_px).expect("tracks");
        let mut errors: Vec<f64> = matched
            .inliers
            .iter()
            .zip(&steps)
            .filter_map(|(c, step)| {
                let seen = camera.project(&second.to_camera(&c.point_local_m))?;
                Some((step.as_ref()?.px - seen).norm())
            })
            .collect();
        errors.sort_by(f64::total_cmp);
        let (n, median, p90) = (
            errors.len(),
            errors[errors.len() / 2],
            errors[errors.len() * 9 / 10],
        );
        eprintln!(
            "{n} of {} matches tracked; error median {median:.2} px, p90 {p90:.2} px",
            matched.inliers.len()
        );
        assert!(
            n * 10 >= matched.inliers.len() * 8,
            "{n} of {}",
            matched.inliers.len()
        );
        assert!(
            median < 0.5 && p90 < 1.0,
            "median {median:.2} px, p90 {p90:.2} px"
        );
    }

    /// The frame is the model's own render at the true pose; the prior is 300 m east of it.
    /// Of the wide search's eight renders (300 m steps) the one 300 m west of the prior sees
    /// exactly what the frame does, so it must win.
    #[test]
    fn the_wide_search_picks_the_render_that_sees_what_the_frame_sees() {
        let (world, camera, mount, mut renderer, local) = range_scene();
        let body_at = |north_m: f64, east_m: f64| {
            let ground = world
                .terrain_down_at(north_m, east_m)
                .expect("on the terrain");
            BodyPose {
                position: local.geodetic_of(&Vector3::new(north_m, east_m, ground - 450.0)),
                rpy_rad: Vector3::new(0.0, (-5f64).to_radians(), 0.0),
            }
        };
        let pose_of = |body: &BodyPose| {
            ViewPose::from_body(&local, body, &mount.rot_s_to_b, &mount.translation_m)
        };
        let truth = body_at(-900.0, 0.0);
        let real_view = renderer
            .render(&[pose_of(&truth)])
            .expect("render")
            .remove(0);
        let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
        let real = matcher
            .frame_features(&real_view.gray, &camera)
            .expect("features");
        // The prior keeps the truth's height: the grid moves only north and east.
        let mut prior = truth;
        prior.position =
            LocalTangentFrame::new(truth.position).geodetic_of(&Vector3::new(0.0, 300.0, 0.0));
        let (_, _, matches, cell) = wide_search(
            &mut renderer,
            &mut matcher,
            &real,
            &camera,
            &local,
            &prior,
            &mount,
            &pose_of(&prior),
            [300.0, 300.0],
        )
        .expect("a render of the grid matches");
        eprintln!("best cell {cell:?}: {} inliers", matches.inliers.len());
        assert_eq!(cell, [0, -1]);
        assert!(matches.inliers.len() > 100, "{}", matches.inliers.len());
    }
}

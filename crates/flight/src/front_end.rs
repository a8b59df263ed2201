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
use vanspr_ukf::Ukf;
use vanspr_vision::image_io::read_gray;
use vanspr_vision::{Correspondence, Features, FrameMatcher, FrameMatches, MatchOptions, NoUpdate};
use vanspr_world::World;

use crate::frames::{FrameReader, ReadFrame};
use crate::options::{RunOptions, SiftOctave};
use crate::schedule::select_frames;
use crate::tight::FrameObservations;
use crate::FlightError;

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
    /// so the reader must hand over each frame's pixels too.
    pub fn new(
        log: &'a RunLog,
        world: &World,
        options: &RunOptions,
        keep_pixels: bool,
    ) -> Result<Self, FlightError> {
        let camera_stream = log.camera.as_ref().ok_or_else(|| FlightError::NoCamera {
            log: log.dir.clone(),
        })?;
        let camera = Camera::from_sensor(&camera_stream.sensor);
        let o = world.metadata.origin;
        let origin = Geodetic::from_degrees(o[0], o[1], o[2]);
        let renderer = Renderer::new(world, &camera.ideal(), RenderOptions::default())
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
            frames: FrameReader::spawn(log, &scheduled, &camera, match_options, keep_pixels),
        })
    }
}

/// What the front end needs of the filter's prediction at a frame's capture time.
#[derive(Clone, Copy, Debug)]
pub struct Prediction {
    /// The body's predicted pose.
    pub body: BodyPose,
    /// Its north and east position sigmas, metres.
    pub sigma_ne_m: [f64; 2],
}

impl Prediction {
    /// The filter's mean pose and horizontal sigmas.
    pub fn of(filter: &Ukf) -> Self {
        let nav = &filter.mean().nav;
        let p = filter.covariance();
        Self {
            body: BodyPose {
                position: nav.pos,
                rpy_rad: vanspr_inertial::attitude::rpy_from_quat(&nav.q_b_to_n),
            },
            sigma_ne_m: [0, 1].map(|k| p[(k, k)].max(0.0).sqrt()),
        }
    }
}

/// How often a starved frame is described again from the up-sampled octave (about four times
/// the native work, in the main thread): after each retry that fails, the next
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
}

impl Diagnostics<'_> {
    /// Write `diagnostics/<stamp>.png`: the frame | the render, with the matches. Best effort:
    /// a picture that cannot be written is skipped, it never stops the run.
    fn write(&self, stamp_ns: i64, view: &View, matches: &FrameMatches) {
        let Some(name) = self
            .camera_stream
            .frames
            .iter()
            .find(|f| f.t_ns == stamp_ns)
            .map(|f| f.filename.clone())
        else {
            return;
        };
        let Ok(real) = read_gray(&self.log_dir.join("cam0/data").join(name), 1) else {
            return;
        };
        let Some(picture) = vanspr_vision::diagnostics::side_by_side(&real, view, matches) else {
            return;
        };
        if std::fs::create_dir_all(&self.dir).is_ok() {
            let path = self.dir.join(format!("{stamp_ns}.png"));
            let tmp = self.dir.join(format!("{stamp_ns}.png.partial"));
            if picture
                .save_with_format(&tmp, image::ImageFormat::Png)
                .is_ok()
            {
                let _ = std::fs::rename(&tmp, &path);
            }
        }
    }
}

/// The vision front end of the tight update.
pub struct FrontEnd<'a> {
    renderer: Renderer,
    matcher: FrameMatcher,
    /// For a starved frame in the adaptive mode: SIFT again from the up-sampled octave.
    fine_matcher: Option<FrameMatcher>,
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
    ) -> Result<Self, FlightError> {
        let fine_matcher = match options.sift_octave {
            SiftOctave::Adaptive => Some(
                FrameMatcher::new(MatchOptions {
                    finest_octave: -1,
                    ..matcher.options.clone()
                })
                .map_err(FlightError::Matcher)?,
            ),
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
            }),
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
            features: real,
            pixels,
        } = frame;
        let body = prediction.body;
        let pose = ViewPose::from_body(
            &self.local,
            &body,
            &self.mount.rot_s_to_b,
            &self.mount.translation_m,
        );
        let fresh = match self.render_or_reuse(&pose) {
            Ok(fresh) => fresh,
            Err(reason) => return FrameObservations::NoUpdate(reason),
        };
        let Some(cached) = self.cache.as_mut() else {
            return FrameObservations::NoUpdate("no render".into());
        };
        let mut result =
            self.matcher
                .match_features(&real, &self.camera, &cached.features, &cached.view, &pose);
        let mut via = None;
        // Distant terrain's features can be finer than the native pyramid's finest scale: a
        // starved frame is described again, with its render, from the up-sampled octave.
        if let (Err(NoUpdate::Starved(first)), Some(fine), Some(gray), true) = (
            &result,
            self.fine_matcher.as_mut(),
            pixels.as_ref(),
            self.fine_backoff.ready(),
        ) {
            if cached.fine.is_none() {
                cached.fine = fine.render_features(&cached.view).ok();
            }
            let retried = cached.fine.as_ref().and_then(|synthetic| {
                let real = fine.frame_features(gray, &self.camera).ok()?;
                fine.match_features(&real, &self.camera, synthetic, &cached.view, &pose)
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
                let (searched, note) = self.search_wide(&real, prediction, &pose, stamp_ns, first);
                via = note.or(via);
                result = searched;
            }
        }
        self.conclude(result, stamp_ns, via)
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
        if let (Ok(m), Some(diagnostics)) = (&result, self.diagnostics.as_ref()) {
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
                self.cache = None;
                FrameObservations::NoUpdate(no_update.to_string())
            }
        }
    }

    /// Reuse the last render's features for `render_every - 1` frames after it, while
    /// matching against it keeps succeeding; else render and describe the view at `pose`.
    /// Whether the render is fresh.
    fn render_or_reuse(&mut self, pose: &ViewPose) -> Result<bool, String> {
        let stale = self
            .cache
            .as_ref()
            .is_none_or(|c| c.age + 1 >= self.render_every);
        if !stale {
            if let Some(entry) = self.cache.as_mut() {
                entry.age += 1;
            }
            return Ok(false);
        }
        self.cache = None;
        let view = match self.renderer.render(&[*pose]) {
            Ok(mut views) => views.remove(0),
            Err(e) => return Err(format!("render failed: {e}")),
        };
        if !view.sees_textured_world() {
            return Err(NoUpdate::NothingRendered.to_string());
        }
        let features = self
            .matcher
            .render_features(&view)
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
            .sigma_ne_m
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
                (observation, match_pixel_sigma_px(c.pixel_sigma_px))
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
mod tests {
    use super::*;

    /// The frame is the model's own render at the true pose; the prior is 300 m east of it.
    /// Of the wide search's eight renders (300 m steps) the one 300 m west of the prior sees
    /// exactly what the frame does, so it must win.
    #[test]
    fn the_wide_search_picks_the_render_that_sees_what_the_frame_sees() {
        let dir = tempfile::tempdir().expect("dir");
        let manifest =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../worlds/range/range.toml");
        let path = dir.path().join("range.vw");
        vworld::build::build_package(&manifest, &path).expect("the range world builds");
        let world = World::open(&path).expect("opens");
        let rig = vanspr_sim::CameraRig::thesis();
        let camera = rig.camera.ideal();
        let mount = rig.nominal_mount;
        let mut renderer =
            Renderer::new(&world, &camera, RenderOptions::default()).expect("renderer");
        let o = world.metadata.origin;
        let local = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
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

//! The vision loop: at each frame, render the world at the filter's predicted camera pose,
//! match the frame against the render, back-project the matches into world points, and hand
//! them to the tight landmark update.
//!
//! The frame's SIFT features do not depend on the filter, so a worker thread
//! ([`FrameReader`]) reads and describes frames ahead of the filter while the main thread
//! renders and describes the renders: the two halves of the vision step run on both cores.

use std::path::PathBuf;
use std::sync::mpsc;

use anyhow::{Context, Result};
use vanspr_camera::Camera;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{BodyPose, RenderOptions, Renderer, ViewPose};
use vanspr_runlog::{LandmarkAccuracy, LandmarkObservation, RunLog};
use vanspr_vision::image_io::read_gray;
use vanspr_vision::{Features, FrameMatcher, MatchOptions, NoUpdate};
use vanspr_world::World;

use crate::flags::SiftOctave;
use crate::pipeline::{fly_tight, FrameObservations, RunOptions, RunOutput};
use crate::schedule::select_frames;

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

fn point_id(p: &nalgebra::Vector3<f64>) -> u64 {
    let cell = |x: f64| ((x / POINT_CELL_M).round() as i64 as u64) & 0x1F_FFFF;
    (cell(p.x) << 42) | (cell(p.y) << 21) | cell(p.z)
}

/// One frame in this many gets a side-by-side diagnostic picture.
const DIAGNOSTIC_EVERY: usize = 25;

/// Write `diagnostics/<stamp>.png`: the frame | the render, with the matches. Best effort: a
/// picture that cannot be written is skipped, it never stops the run.
fn write_diagnostic(
    dir: &std::path::Path,
    stamp_ns: i64,
    log_dir: &std::path::Path,
    camera: &vanspr_runlog::CameraStream,
    view: &vanspr_render::View,
    matches: &vanspr_vision::FrameMatches,
) {
    let Some(name) = camera
        .frames
        .iter()
        .find(|f| f.t_ns == stamp_ns)
        .map(|f| f.filename.clone())
    else {
        return;
    };
    let Ok(real) = read_gray(&log_dir.join("cam0/data").join(name), 1) else {
        return;
    };
    let Some(picture) = vanspr_vision::diagnostics::side_by_side(&real, view, matches) else {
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

/// Camera poses of `body` moved by cell (n, e) x `spacing_ne_m` north and east (in the NED
/// frame at the body), attitude and height kept: the grid update's renders and the wide
/// search's.
pub fn poses_on_grid(
    local: &LocalTangentFrame,
    body: &BodyPose,
    mount: &vanspr_runlog::RigidTransform,
    cells: &[[i8; 2]],
    spacing_ne_m: [f64; 2],
) -> Vec<ViewPose> {
    let at_body = LocalTangentFrame::new(body.position);
    cells
        .iter()
        .map(|[n, e]| {
            let position = at_body.geodetic_of(&nalgebra::Vector3::new(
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
    mount: &vanspr_runlog::RigidTransform,
    prior: &ViewPose,
    spacing_ne_m: [f64; 2],
) -> Option<(
    vanspr_render::View,
    Features,
    vanspr_vision::FrameMatches,
    [i8; 2],
)> {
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
    view: vanspr_render::View,
    features: Features,
    /// Its features from the up-sampled octave, once a starved frame has needed them.
    fine: Option<Features>,
    /// Frames matched against it since it was rendered.
    age: usize,
}

/// A frame read and described by the worker: its features and, when asked for, its pixels
/// (for describing it again at another octave).
pub struct ReadFrame {
    /// The frame's features.
    pub features: Features,
    /// The frame's gray pixels, row-major.
    pub pixels: Option<Vec<u8>>,
}

type FrameFeatures = std::result::Result<ReadFrame, NoUpdate>;

/// Reads and describes the scheduled frames on a worker thread, ahead of the filter: a
/// frame's features do not depend on the filter, so this half of the vision step runs on the
/// second core.
pub struct FrameReader {
    receiver: Option<mpsc::Receiver<FrameFeatures>>,
    worker: Option<std::thread::JoinHandle<()>>,
}

impl FrameReader {
    /// Start reading the frames at `indices` of the log's camera stream, in order, keeping
    /// each frame's pixels beside its features if `keep_pixels`.
    pub fn spawn(
        log: &RunLog,
        indices: &[usize],
        camera: &Camera,
        options: MatchOptions,
        keep_pixels: bool,
    ) -> Self {
        let files: Vec<PathBuf> = log.camera.as_ref().map_or_else(Vec::new, |c| {
            indices
                .iter()
                .map(|&i| log.dir.join("cam0/data").join(&c.frames[i].filename))
                .collect()
        });
        let (sender, receiver) = mpsc::sync_channel::<FrameFeatures>(4);
        let camera = *camera;
        let worker = std::thread::spawn(move || {
            let Ok(mut sift) = FrameMatcher::new(options) else {
                return;
            };
            for path in files {
                let features = match read_gray(&path, 1) {
                    Ok(image) if [image.width, image.height] == camera.size => sift
                        .frame_features(&image.pixels, &camera)
                        .map(|features| ReadFrame {
                            features,
                            pixels: keep_pixels.then_some(image.pixels),
                        }),
                    Ok(image) => Err(NoUpdate::Frame(format!(
                        "{} is {}x{}; cam0/sensor.yaml says {}x{}",
                        path.display(),
                        image.width,
                        image.height,
                        camera.size[0],
                        camera.size[1]
                    ))),
                    Err(e) => Err(NoUpdate::Frame(e.to_string())),
                };
                if sender.send(features).is_err() {
                    return;
                }
            }
        });
        Self {
            receiver: Some(receiver),
            worker: Some(worker),
        }
    }

    /// The next frame, or why it gives none.
    pub fn next(&self, stamp_ns: i64) -> std::result::Result<ReadFrame, String> {
        match self.receiver.as_ref().map(|r| r.recv()) {
            Some(Ok(Ok(frame))) => Ok(frame),
            Some(Ok(Err(no_update))) => Err(no_update.to_string()),
            _ => Err(format!("frame at {stamp_ns} ns: the frame reader stopped")),
        }
    }
}

impl Drop for FrameReader {
    fn drop(&mut self) {
        // Closing the channel first lets a worker blocked on a full channel finish.
        self.receiver = None;
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// What every vision mode starts from: the camera, its mount, the world's local frame, a
/// renderer, a matcher, and the scheduled frames being read ahead.
pub struct VisionSetup<'a> {
    /// The log's camera.
    pub camera_stream: &'a vanspr_runlog::CameraStream,
    /// Its model (with distortion).
    pub camera: Camera,
    /// Its `T_BS`.
    pub mount: vanspr_runlog::RigidTransform,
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
    ) -> Result<Self> {
        let camera_stream = log
            .camera
            .as_ref()
            .with_context(|| format!("{}: the log has no cam0/ to see with", log.dir.display()))?;
        let camera = Camera::from_sensor(&camera_stream.sensor);
        let o = world.metadata.origin;
        let origin = Geodetic::from_degrees(o[0], o[1], o[2]);
        let renderer = Renderer::new(world, &camera.ideal(), RenderOptions::default())
            .context("cannot start the renderer")?;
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
        let matcher = FrameMatcher::new(match_options.clone())?;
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

/// Fly `log` with vision against `world`.
pub fn fly_vision(
    log: &RunLog,
    world: &World,
    options: &RunOptions,
    diagnostics_dir: Option<&std::path::Path>,
) -> Result<RunOutput> {
    let VisionSetup {
        camera_stream,
        camera,
        mount,
        origin,
        local: frame,
        mut renderer,
        mut matcher,
        stamps,
        frames,
    } = VisionSetup::new(
        log,
        world,
        options,
        options.sift_octave == SiftOctave::Adaptive,
    )?;

    let accuracy = world_accuracy(world);
    // For a starved frame in the adaptive mode: SIFT again from the up-sampled octave.
    let mut fine_matcher = match options.sift_octave {
        SiftOctave::Adaptive => Some(FrameMatcher::new(MatchOptions {
            finest_octave: -1,
            ..matcher.options.clone()
        })?),
        SiftOctave::Native | SiftOctave::Upsampled => None,
    };
    let mut cache: Option<CachedRender> = None;
    let mut fine_backoff = Backoff::default();
    let mut frame_index = 0usize;
    let (mut last_match_ns, mut last_wide_search_ns): (Option<i64>, Option<i64>) = (None, None);
    let mut wide_search_interval_ns = WIDE_SEARCH_AFTER_NS;
    let mut observe = |stamp_ns: i64, filter: &vanspr_ukf::Ukf| -> FrameObservations {
        let ReadFrame {
            features: real,
            pixels,
        } = match frames.next(stamp_ns) {
            Ok(frame) => frame,
            Err(reason) => return FrameObservations::NoUpdate(reason),
        };
        let nav = &filter.mean().nav;
        let body = BodyPose {
            position: nav.pos,
            rpy_rad: vanspr_inertial::attitude::rpy_from_quat(&nav.q_b_to_n),
        };
        let pose = ViewPose::from_body(&frame, &body, &mount.rot_s_to_b, &mount.translation_m);
        // Reuse the last render's features for `render_every - 1` frames after it, while
        // matching against it keeps succeeding.
        let stale = cache
            .as_ref()
            .is_none_or(|c| c.age + 1 >= options.render_every.max(1));
        if stale {
            cache = None;
            let view = match renderer.render(&[pose]) {
                Ok(mut views) => views.remove(0),
                Err(e) => return FrameObservations::NoUpdate(format!("render failed: {e}")),
            };
            if !view.sees_textured_world() {
                return FrameObservations::NoUpdate(NoUpdate::NothingRendered.to_string());
            }
            match matcher.render_features(&view) {
                Ok(features) => {
                    cache = Some(CachedRender {
                        view,
                        features,
                        fine: None,
                        age: 0,
                    })
                }
                Err(e) => return FrameObservations::NoUpdate(e.to_string()),
            }
        } else if let Some(entry) = cache.as_mut() {
            entry.age += 1;
        }
        let fresh = stale;
        let Some(CachedRender {
            view,
            features: synthetic,
            fine: fine_synthetic,
            ..
        }) = cache.as_mut()
        else {
            return FrameObservations::NoUpdate("no render".into());
        };
        let mut result = matcher.match_features(&real, &camera, synthetic, view, &pose);
        let mut via = None;
        // Distant terrain's features can be finer than the native pyramid's finest scale: a
        // starved frame is described again, with its render, from the up-sampled octave.
        if let (Err(NoUpdate::Starved(first)), Some(fine), Some(gray), true) = (
            &result,
            fine_matcher.as_mut(),
            pixels.as_ref(),
            fine_backoff.ready(),
        ) {
            if fine_synthetic.is_none() {
                *fine_synthetic = fine.render_features(view).ok();
            }
            let retried = fine_synthetic.as_ref().and_then(|synthetic| {
                let real = fine.frame_features(gray, &camera).ok()?;
                fine.match_features(&real, &camera, synthetic, view, &pose)
                    .ok()
            });
            fine_backoff.record(retried.is_some());
            if let Some(matches) = retried {
                via = Some(format!("up-sampled SIFT octave ({first})"));
                result = Ok(matches);
            }
        }
        // After a coast, a render at the prior that cannot be matched although the frame has
        // features: the prior may be too far off for its view to overlap the frame (a long
        // coast, a poor handoff). Search a coarse grid of renders around it before giving up.
        let coasting = last_match_ns.is_none_or(|t| stamp_ns - t >= WIDE_SEARCH_AFTER_NS);
        let rested = last_wide_search_ns.is_none_or(|t| stamp_ns - t >= wide_search_interval_ns);
        if fresh && coasting && rested && real.keypoints.len() >= matcher.options.min_inliers {
            if let Err(first) = &result {
                last_wide_search_ns = Some(stamp_ns);
                let sigma = filter.covariance();
                let spacing_ne_m = [0, 1].map(|k| {
                    (WIDE_SEARCH_SIGMAS * sigma[(k, k)].max(0.0).sqrt()).max(WIDE_SEARCH_MIN_M)
                });
                match wide_search(
                    &mut renderer,
                    &mut matcher,
                    &real,
                    &camera,
                    &frame,
                    &body,
                    &mount,
                    &pose,
                    spacing_ne_m,
                ) {
                    Some((found, features, matches, cell)) => {
                        wide_search_interval_ns = WIDE_SEARCH_AFTER_NS;
                        via = Some(format!(
                            "wide search: the render at {:+.0} m north, {:+.0} m east of the prior matched ({first})",
                            cell[0] as f64 * spacing_ne_m[0],
                            cell[1] as f64 * spacing_ne_m[1]
                        ));
                        cache = Some(CachedRender {
                            view: found,
                            features,
                            fine: None,
                            age: 0,
                        });
                        result = Ok(matches);
                    }
                    None => {
                        wide_search_interval_ns =
                            (2 * wide_search_interval_ns).min(WIDE_SEARCH_LONGEST_INTERVAL_NS);
                        let first = match first {
                            NoUpdate::Starved(why) => why.clone(),
                            other => other.to_string(),
                        };
                        result = Err(NoUpdate::Starved(format!(
                            "{first}; no render of the wide search ({:.0} m x {:.0} m grid) matched either",
                            spacing_ne_m[0], spacing_ne_m[1]
                        )))
                    }
                }
            }
        }
        let Some(CachedRender { view, .. }) = cache.as_ref() else {
            return FrameObservations::NoUpdate("no render".into());
        };
        frame_index += 1;
        if let (Ok(m), Some(dir)) = (&result, diagnostics_dir) {
            if (frame_index - 1) % DIAGNOSTIC_EVERY == DIAGNOSTIC_EVERY / 2 {
                write_diagnostic(dir, stamp_ns, &log.dir, camera_stream, view, m);
            }
        }
        let failed = result.is_err();
        if !failed {
            last_match_ns = Some(stamp_ns);
        }
        let observed = match result {
            Ok(m) => {
                let mut seen = std::collections::BTreeSet::new();
                let [w, _] = view.size();
                let on_object = |c: &&vanspr_vision::Correspondence| {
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
                    .filter(|c| options.object_points || !on_object(c))
                    .filter(|c| seen.insert(point_id(&c.point_local_m)))
                    .map(|c| {
                        let g = frame.geodetic_of(&c.point_local_m);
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
            Err(no_update) => FrameObservations::NoUpdate(no_update.to_string()),
        };
        if failed {
            cache = None;
        }
        observed
    };
    let output = fly_tight(
        log,
        options,
        accuracy,
        origin,
        &stamps,
        "tight",
        &mut observe,
    );
    drop(frames);
    output
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// The frame is the model's own render at the true pose; the prior is 300 m east of it.
    /// Of the wide search's eight renders (300 m steps) the one 300 m west of the prior sees
    /// exactly what the frame does, so it must win.
    #[test]
    fn the_wide_search_picks_the_render_that_sees_what_the_frame_sees() {
        let dir = tempfile::tempdir().expect("dir");
        let manifest =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/range/range.toml");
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

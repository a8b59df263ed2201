//! What every vision mode starts from: the camera and its mount, the world's local frame, a
//! renderer and a matcher ([`Viewer`]), the scheduled frames being read ahead; and the map
//! accuracy of the world's back-projected points.

use nalgebra::Vector3;
use vanspr_camera::Camera;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{BodyPose, RenderOptions, Renderer, ViewPose};
use vanspr_runlog::{CameraStream, LandmarkAccuracy, RigidTransform, RunLog};
use vanspr_stages::StageClock;
use vanspr_vision::{FrameMatcher, MatchOptions};
use vanspr_world::World;

use super::match_pixel_sigma_px;
use crate::frames::{FrameReader, ReaderPlan};
use crate::options::{FrontEndPath, RunOptions};
use crate::schedule::select_frames;
use crate::FlightError;

/// Over what ground distance the elevation error stays correlated, metres. It sets both how
/// fast the vertical map state forgets (distance over ground speed) and the slope states'
/// sigma (vertical sigma over it). Measured on the seed-replica suite, whose truth worlds vary
/// their bias over a 1.5 km wavelength (docs/tight-update.md): 10 km left the slopes too tight
/// (the mount roll absorbed the tilt), 1 km let the map's bias leak into the altitude.
const VERTICAL_CORRELATION_M: f64 = 2000.0;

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

/// What the frames are rendered and matched with: the renderer (of the ideal camera), the
/// matcher for renders, the log's camera (with distortion), its `T_BS` and the world's local
/// frame.
pub struct Viewer {
    /// The renderer, with the ideal (undistorted) camera.
    pub renderer: Renderer,
    /// The matcher for renders.
    pub matcher: FrameMatcher,
    /// The log's camera model (with distortion).
    pub camera: Camera,
    /// Its `T_BS`.
    pub mount: RigidTransform,
    /// The world's local frame.
    pub local: LocalTangentFrame,
}

impl Viewer {
    /// The camera pose of a body pose.
    pub fn camera_pose(&self, body: &BodyPose) -> ViewPose {
        ViewPose::from_body(
            &self.local,
            body,
            &self.mount.rot_s_to_b,
            &self.mount.translation_m,
        )
    }
}

/// What every vision mode starts from.
pub struct VisionSetup<'a> {
    /// The log's camera.
    pub camera_stream: &'a CameraStream,
    /// The renderer, matcher, camera, mount and local frame.
    pub viewer: Viewer,
    /// The world's origin.
    pub origin: Geodetic,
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
                // The device holds the imagery within the budget the world was opened with,
                // and the terrain beyond the views' tiles within an eighth of it (64 MiB of
                // the default 512).
                let budget = world
                    .imagery
                    .budget_bytes()
                    .unwrap_or(RenderOptions::default().imagery_budget_bytes);
                let options = RenderOptions {
                    imagery_budget_bytes: budget,
                    terrain_budget_bytes: budget / 8,
                    ..RenderOptions::default()
                };
                Renderer::new(world, &camera.ideal(), options)
            })
            .map_err(FlightError::Renderer)?;
        let match_options = match_options(options);
        let matcher = FrameMatcher::new(match_options.clone()).map_err(FlightError::Matcher)?;
        // Tracking needs each frame's pixels too: a frame whose keyframe gave no matches is
        // described here instead.
        let track_every = (tracking && options.front_end == FrontEndPath::Tracking)
            .then_some(options.render_every.max(1));
        let keep_pixels = keep_pixels || track_every.is_some();
        let all_stamps: Vec<i64> = camera_stream.frames.iter().map(|f| f.t_ns).collect();
        let scheduled = select_frames(&all_stamps, options.schedule, options.rate_hz);
        let plan = ReaderPlan {
            options: match_options,
            keep_pixels,
            track_every,
            realtime: options.realtime.clone(),
            live_frames: options.frame_feed.clone(),
        };
        Ok(Self {
            camera_stream,
            viewer: Viewer {
                renderer,
                matcher,
                camera,
                mount: camera_stream.sensor.t_bs,
                local: LocalTangentFrame::new(origin),
            },
            origin,
            stamps: scheduled.iter().map(|&i| all_stamps[i]).collect(),
            frames: FrameReader::spawn(log, &scheduled, &camera, plan, clock.clone()),
        })
    }
}

/// The matcher's options from the run's: a starved frame retries at the looser ratios only.
fn match_options(options: &RunOptions) -> MatchOptions {
    MatchOptions {
        ratio: options.ratio,
        starved_ratios: [0.7, 0.8]
            .into_iter()
            .filter(|r| *r > options.ratio)
            .collect(),
        thesis_window: options.thesis_window,
        finest_octave: options.sift_octave.first_octave(),
        ..MatchOptions::default()
    }
}

//! What a run is asked to do, as the command line (or a caller) sets it. `summary.json` carries
//! it whole.

use serde::Serialize;

use crate::schedule::Schedule;

/// Where SIFT's pyramid starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum SiftOctave {
    /// The image's own resolution (octave 0), then up-sampled for a starved frame.
    Adaptive,
    /// The image's own resolution (octave 0).
    Native,
    /// The image up-sampled twofold (octave -1).
    Upsampled,
}

impl SiftOctave {
    /// The octave the pyramid starts at first.
    pub fn first_octave(self) -> i32 {
        match self {
            SiftOctave::Upsampled => -1,
            SiftOctave::Native | SiftOctave::Adaptive => 0,
        }
    }
}

/// How the frames between renders are matched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum FrontEndPath {
    /// SIFT and a match against a fresh render only at keyframes (every `render_every`
    /// frames); the frames between carry the keyframe's matches by Lucas-Kanade tracking.
    Tracking,
    /// SIFT on every frame, each matched against the last render (the path before tracking,
    /// kept to compare against).
    Classic,
}

impl FrontEndPath {
    /// Frames from one render to the next where `--render-every` is not given. Tracking
    /// keyframes every 5th frame: on the seed-replica suite 3 and 5 gave the same accuracy
    /// for less work a run (`docs/vision.md`, "Speed"). Classic keeps the 3 it was measured with, as the comparison it is
    /// kept for.
    pub fn default_render_every(self) -> usize {
        match self {
            FrontEndPath::Tracking => 5,
            FrontEndPath::Classic => 3,
        }
    }
}

/// Options of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunOptions {
    /// Filter steps per second.
    pub filter_hz: f64,
    /// Carry the map offsets as consider states.
    pub consider_map: bool,
    /// Lowe's ratio for vision matching.
    pub ratio: f64,
    /// Render (and describe the render) every this many frames; frames between match the
    /// last render's features.
    pub render_every: usize,
    /// Where SIFT's pyramid starts.
    pub sift_octave: SiftOctave,
    /// Use only the middle half of each frame's rows (the thesis's windowing).
    pub thesis_window: bool,
    /// Which frames update the filter.
    pub schedule: Schedule,
    /// At most this many updates per second (None: as the schedule gives).
    pub rate_hz: Option<f64>,
    /// Update with points on the world's objects too, not only on its terrain.
    pub object_points: bool,
    /// How the frames between renders are matched.
    pub front_end: FrontEndPath,
    /// Update with the log's barometer (`baro0/`) where it has one, in every run but the free
    /// inertial flown alongside.
    pub baro: bool,
    /// Fly at the log's pace and serve the solution as it goes (None: as fast as it can).
    pub realtime: Option<crate::realtime::Realtime>,
    /// The IMU rows from a live stream instead of the log's `imu0/data.csv`.
    #[serde(skip)]
    pub imu_feed: Option<crate::imu_feed::ImuFeed>,
    /// Frames that arrive in the log's `cam0/data/` as the run flies, instead of those
    /// `cam0/data.csv` lists.
    #[serde(skip)]
    pub frame_feed: Option<crate::frame_feed::FrameFeed>,
}

impl Default for RunOptions {
    /// The options `vanspr fly` runs with when given none (its flags' defaults; a test in the
    /// binary keeps the two equal).
    fn default() -> Self {
        Self {
            filter_hz: 10.0,
            consider_map: true,
            ratio: 0.6,
            render_every: FrontEndPath::Tracking.default_render_every(),
            sift_octave: SiftOctave::Adaptive,
            thesis_window: false,
            schedule: Schedule::EveryFrame,
            rate_hz: None,
            object_points: true,
            front_end: FrontEndPath::Tracking,
            baro: true,
            realtime: None,
            imu_feed: None,
            frame_feed: None,
        }
    }
}

/// Told as the run flies: after each scheduled frame, how many frames the run schedules and
/// how far into the log it is (the command line draws a progress bar from it); in a live run
/// also the clock's start and every estimate, for whoever serves the solution live.
pub trait Progress: Sync {
    /// One more scheduled frame of `frames` done, `log_s` seconds after the handoff.
    fn frame_done(&self, frames: usize, log_s: f64);
    /// A live run's clock has started: `log`'s IMU rows (or `feed`'s, as they come) arrive
    /// from now at their stamps on `realtime`'s clock; the solution's local frame is anchored
    /// at `site`.
    fn live_begin(
        &self,
        _log: &vanspr_runlog::RunLog,
        _feed: Option<&crate::imu_feed::ImuFeed>,
        _realtime: &crate::realtime::Realtime,
        _site: vanspr_geodesy::Geodetic,
    ) {
    }
    /// A live run's estimate after a propagation step or an update, and its health.
    fn live_estimate(&self, _filter: &vanspr_ukf::Ukf, _health: crate::realtime::Health) {}
    /// A live run is over: what was served is recorded into the solution folder `out`; its
    /// summary for `summary.json`'s `live`.
    fn live_end(&self, _out: &std::path::Path) -> Result<Option<serde_json::Value>, String> {
        Ok(None)
    }
}

/// No progress shown.
pub struct NoProgress;

impl Progress for NoProgress {
    fn frame_done(&self, _frames: usize, _log_s: f64) {}
}

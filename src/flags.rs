//! Command-line flags.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use vanspr_flight::{FrontEndPath, SiftOctave};

/// GPS-denied aircraft navigation by statistical predictive rendering.
#[derive(Parser, Debug)]
#[command(name = "vanspr", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Validate a run log and report what it holds: spans, rates, gaps, frames, mountings
    /// and every problem found. Run it before anything else.
    CheckLog(CheckLogArgs),
    /// Fly a logged run: propagate the handoff through the IMU stream with the UKF and write
    /// the solution (nav.csv, states.csv, summary.json, trajectory.tum).
    Fly(FlyArgs),
    /// Simulate a run log from a scenario: trajectory, IMU with seeded errors, handoff, truth.
    Sim(SimArgs),
    /// Estimate the camera's time offset and mount rotation from a run with manoeuvres and
    /// write them, with their sigmas, as a Kalibr-style cam0/sensor.yaml for `vanspr fly`.
    Calibrate(CalibrateArgs),
    /// Monte Carlo campaigns: scenarios and suites, seeds and modes expanded into independent
    /// jobs (simulate, fly, score), run on this machine's cores or as a Slurm job array, and
    /// collected into tables (`docs/campaign.md`).
    #[command(subcommand)]
    Campaign(CampaignCommand),
    /// Make a run log from what an aircraft recorded: a PX4 ULog with its frames or video, or a
    /// ROS 2 bag. The log is written whole (or not at all), passes check-log, and says in
    /// imported.toml what it came from and what was assumed (docs/import.md).
    #[command(subcommand)]
    Import(ImportCommand),
}

#[derive(Subcommand, Debug)]
pub enum ImportCommand {
    /// A PX4 ULog: the IMU from sensor_combined (or vehicle_imu), the barometer from
    /// vehicle_air_data (or, in logs before it, sensor_combined), the handoff from the log's
    /// estimator, its solution and the GNSS fixes as truth/ (never read by the filter), and
    /// frames stamped by camera_capture or camera_trigger events. Stamps stay in the flight
    /// controller's clock (epoch "relative").
    #[command(group(clap::ArgGroup::new("handoff_source").required(true).args(["handoff_at", "handoff"])))]
    Ulog(ImportUlogArgs),
    /// A ROS 2 bag (a rosbag2 folder, or one .mcap or .db3 file): sensor_msgs/msg/Imu as the
    /// IMU, Image (mono8, mono16, bgr8, rgb8) or CompressedImage (JPEG, PNG) as the frames,
    /// CameraInfo (plumb_bob) or --camera as the camera, NavSatFix as truth/gnss.csv and the
    /// handoff, FluidPressure as the barometer. Stamps are the messages' header stamps, as they
    /// are.
    #[command(group(clap::ArgGroup::new("handoff_source").required(true).args(["handoff_at", "handoff"])))]
    Rosbag(ImportRosbagArgs),
}

#[derive(Args, Debug)]
pub struct ImportRosbagArgs {
    /// The bag: a rosbag2 folder (metadata.yaml and its .mcap or .db3 files) or one file.
    pub bag: PathBuf,
    /// The IMU's topic (sensor_msgs/msg/Imu).
    #[arg(long, value_name = "TOPIC")]
    pub imu: String,
    /// The camera's topic (sensor_msgs/msg/Image or CompressedImage). Without it, the log is
    /// IMU-only.
    #[arg(long, value_name = "TOPIC")]
    pub image: Option<String>,
    /// The camera's sensor_msgs/msg/CameraInfo topic: its intrinsics and plumb_bob distortion,
    /// with a mount assumed (looking straight down, the image's top toward the nose) where
    /// --camera is not given.
    #[arg(long, value_name = "TOPIC")]
    pub camera_info: Option<String>,
    /// The GNSS receiver's sensor_msgs/msg/NavSatFix topic: truth/gnss.csv, and the handoff
    /// with --handoff-at.
    #[arg(long, value_name = "TOPIC")]
    pub fix: Option<String>,
    /// The barometer's sensor_msgs/msg/FluidPressure topic (static pressure): baro0/.
    #[arg(long, value_name = "TOPIC")]
    pub pressure: Option<String>,
    /// The camera file a bag does not carry: a run log's sensor.yaml, a Kalibr camchain or a
    /// ROS camera_info YAML.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// The IMU's sensor.yaml (noise, T_BS). Without it: PX4's default EKF2 noise and
    /// REP-103's body frame (x forward, y left, z up) for the IMU's axes; imported.toml says so.
    #[arg(long)]
    pub imu_sensor: Option<PathBuf>,
    /// Hand off from the GNSS fix (--fix) and the IMU's orientation this many seconds after the
    /// bag's first message; epoch "unix".
    #[arg(long, value_name = "SECONDS")]
    pub handoff_at: Option<f64>,
    /// Hand off from this run.toml's [init] instead, stamped in the bag's header clock.
    #[arg(long, value_name = "RUN.toml")]
    pub handoff: Option<PathBuf>,
    /// The run log to write (a new folder, or one an earlier import wrote).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ImuTopic {
    /// Rates and specific forces averaged over each sample (the full rate).
    SensorCombined,
    /// Integrated angle and velocity increments (logged at a lower rate by default).
    VehicleImu,
}

#[derive(Args, Debug)]
pub struct ImportUlogArgs {
    /// The ULog (`.ulg`).
    pub ulog: PathBuf,
    /// A folder of frames (PNG or JPEG), one per camera event, in the order their names sort
    /// (digits read as numbers), or a video file (MP4, MKV, ... through FFmpeg), its n-th frame
    /// at the n-th event. Without it, the log is IMU-only (for free inertial).
    #[arg(long, requires = "camera")]
    pub frames: Option<PathBuf>,
    /// Stamp a video's frames by its container's time stamps plus this: the log's time of the
    /// video's first instant, seconds after logging began (for a log without camera events).
    #[arg(long, value_name = "SECONDS", requires = "frames")]
    pub video_offset: Option<f64>,
    /// The camera, which a ULog does not hold: a run log's sensor.yaml, a Kalibr camchain
    /// (cam0's intrinsics, radtan distortion, T_cam_imu or OpenVINS's T_imu_cam, and
    /// timeshift_cam_imu; its rate from the camera events), or a ROS camera_info YAML (its
    /// mount assumed: looking straight down, the image's top toward the nose). Needed with
    /// --frames.
    #[arg(long, requires = "frames")]
    pub camera: Option<PathBuf>,
    /// The IMU's sensor.yaml (EuRoC/Kalibr noise, T_BS). Without it: the noise the log's own
    /// estimator was tuned with (EKF2_*_NOISE), identity mount; imported.toml says so.
    #[arg(long)]
    pub imu_sensor: Option<PathBuf>,
    /// Which topic holds the IMU (default: sensor_combined where the log has it).
    #[arg(long, value_enum)]
    pub imu_topic: Option<ImuTopic>,
    /// Hand off from the log's estimator this many seconds after logging began, with the
    /// accuracy it states.
    #[arg(long, value_name = "SECONDS")]
    pub handoff_at: Option<f64>,
    /// Hand off from this run.toml's [init] instead, stamped in the log's clock (microseconds
    /// since boot, as nanoseconds).
    #[arg(long, value_name = "RUN.toml")]
    pub handoff: Option<PathBuf>,
    /// Import a ULog that ends inside a message (cut while it was written) from the whole
    /// messages before the cut, rather than refuse it.
    #[arg(long)]
    pub accept_truncated: bool,
    /// The run log to write (a new folder, or one an earlier import wrote).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Subcommand, Debug)]
pub enum CampaignCommand {
    /// Expand a campaign file into its numbered jobs and write them to DIR/plan.json.
    Plan(CampaignPlanArgs),
    /// Plan the campaign into DIR (as `plan`), run the jobs not yet done on an engine, and
    /// collect. Re-running skips what is done.
    Run(CampaignRunArgs),
    /// Run one job of a planned campaign (what each Slurm array task runs).
    RunOne(CampaignRunOneArgs),
    /// The tables, results.json and timings.json of whatever jobs have finished, and which
    /// are missing or failed.
    Collect(CampaignDirArgs),
    /// How many jobs are done, failed and not run; what Slurm says of the last submission.
    Status(CampaignDirArgs),
}

#[derive(Args, Debug)]
pub struct CampaignPlanArgs {
    /// The campaign file (TOML, `vanspr-campaign/1`).
    pub campaign: PathBuf,
    /// The campaign folder: plan, logs, jobs and results.
    #[arg(long)]
    pub dir: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Engine {
    /// This machine's cores.
    Local,
    /// A Slurm job array (`sbatch`); the folder must be on a file system the nodes share.
    Slurm,
}

#[derive(Args, Debug)]
pub struct CampaignRunArgs {
    /// The campaign file (TOML, `vanspr-campaign/1`).
    pub campaign: PathBuf,
    /// The campaign folder: plan, logs, jobs and results.
    #[arg(long)]
    pub dir: PathBuf,
    /// Where the jobs run.
    #[arg(long, value_enum, default_value_t = Engine::Local)]
    pub engine: Engine,
    /// Local: jobs at once (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Slurm: array tasks running at once.
    #[arg(long, default_value_t = 8)]
    pub slurm_limit: usize,
    /// Slurm: CPUs per task.
    #[arg(long, default_value_t = 2)]
    pub slurm_cpus: u32,
    /// Slurm: consecutive jobs each array task runs. Every task costs the scheduler an
    /// allocation (seconds each on a busy controller): give jobs of a few seconds several to a
    /// task; the time limit is per task.
    #[arg(long, default_value_t = 1)]
    pub slurm_jobs_per_task: usize,
    /// Slurm: memory per task, as sbatch --mem takes it.
    #[arg(long, default_value = "4G")]
    pub slurm_mem: String,
    /// Slurm: time limit per task, as sbatch --time takes it.
    #[arg(long, default_value = "1:00:00")]
    pub slurm_time: String,
    /// Slurm: the partition (default: the cluster's default).
    #[arg(long)]
    pub slurm_partition: Option<String>,
    /// Slurm: a further sbatch argument for every submission (`--account=nav`); repeatable.
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// Slurm: wait until the array and its collect job have ended.
    #[arg(long)]
    pub wait: bool,
}

#[derive(Args, Debug)]
pub struct CampaignRunOneArgs {
    /// The campaign folder.
    pub dir: PathBuf,
    /// The job's index in plan.json.
    pub index: usize,
    /// Run this many consecutive jobs from INDEX (an array task that carries several).
    #[arg(long, default_value_t = 1)]
    pub count: usize,
}

#[derive(Args, Debug)]
pub struct CampaignDirArgs {
    /// The campaign folder.
    pub dir: PathBuf,
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The run-log folder: a run with rotations (a wing rock, pitch raps), which separate the
    /// time offset from position.
    #[arg(long)]
    pub log: PathBuf,
    /// The world package to fly it with vision against; without it, the log's known landmarks
    /// (cam0/landmarks.csv).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Where to write the calibrated camera file: the log's cam0/sensor.yaml with
    /// `timeshift_cam_imu` and `T_BS` estimated, and their sigmas as `timeshift_cam_imu_sigma_s`
    /// and `T_BS_rotation_sigma_deg`.
    #[arg(long)]
    pub out: PathBuf,
    /// How much the camera's mean latency varies from one flight to the next, seconds: added
    /// (root-sum-square) to the written offset sigma, since a calibration from one flight
    /// knows its own offset only. The thesis found the in-flight mean "different (shorter)"
    /// from the ground's without measuring by how much; the simulator draws it with 0.015 s.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub between_flights_sigma_s: f64,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct CheckLogArgs {
    /// The run-log folder (EuRoC/ASL layout plus run.toml).
    pub dir: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Fail (exit status 2) when the log has problems that do not stop it being used.
    #[arg(long)]
    pub strict: bool,
}

/// Whether `vanspr fly` aids the inertial solution.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Free inertial: the UKF propagates the handoff and its covariance with no aiding.
    Ins,
    /// Aided by the measurements `--measurements` names.
    Aided,
}

/// How the camera aids the solution in `--mode aided`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    /// Render the world (`--world`) at the predicted pose, match each frame against it, and
    /// update with the matched 3D points: VANSPR.
    Tight,
    /// Known 3D points observed in the frames (`cam0/landmarks.csv`): the tight update on
    /// known correspondences, no vision.
    Landmarks,
    /// The thesis's update (3.2.8): nine renders on the north/east sigma grid, mean pixel
    /// shift scoring and the shift ratio, a horizontal position with R from `--grid-r`; no
    /// altitude update. For reproduction and comparison (needs `--world`).
    Grid,
}

/// The grid update's measurement noise.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum GridR {
    /// 20 m per axis (thesis eq 3.83, its final choice).
    Constant,
    /// The thesis's empirical formula (eqs 3.74-3.82).
    Empirical,
}

#[derive(Args, Debug)]
pub struct FlyArgs {
    /// The run-log folder.
    #[arg(long)]
    pub log: PathBuf,
    /// Aiding mode.
    #[arg(long, value_enum, default_value = "aided")]
    pub mode: Mode,
    /// The world package the frames are matched against (`vworld build`).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// The most memory the world's imagery tiles, map-index chunks and terrain meshes take at
    /// once, MiB (and the renderer's imagery on the device, with its terrain within an eighth
    /// more): they are read from the package as the views and searches need them, the least
    /// recently used dropped first. The default suits a 2 GiB companion computer.
    #[arg(long, value_name = "MB", default_value_t = (vanspr_world::page_cache::DEFAULT_WORLD_MEMORY_BYTES >> 20) as u64, value_parser = clap::value_parser!(u64).range(1..=1 << 24))]
    pub world_memory_mb: u64,
    /// How the camera aids the solution (with `--mode aided`). Default: `tight` with
    /// `--world`, `landmarks` without.
    #[arg(long, value_enum)]
    pub update: Option<Update>,
    /// Lowe's ratio for matching frames to renders (the thesis used 0.6 without geometric
    /// rejection; RANSAC PnP follows it here).
    #[arg(long, default_value_t = 0.6)]
    pub ratio: f64,
    /// Render and describe a view every K frames (a keyframe); the frames between are
    /// tracked from it (`tracking`) or matched against its features (`classic`). Default: 5
    /// for `tracking`, 3 for `classic` (the interval each was measured with, `docs/vision.md`).
    #[arg(long, value_name = "K")]
    pub render_every: Option<usize>,
    /// Where SIFT's pyramid starts, in frames and renders alike: `native` at the image's own
    /// resolution, `upsampled` on the image doubled first (Lowe's and OpenCV's choice, four
    /// times the work), `adaptive` native, and up-sampled again for a frame that starves
    /// (distant terrain, whose features are smaller than native's finest scale).
    #[arg(long, value_enum, default_value = "adaptive")]
    pub sift_octave: SiftOctave,
    /// How the frames between renders are matched: `tracking` describes only each render's
    /// frame (a keyframe) and carries its matches into the frames after it by Lucas-Kanade
    /// tracking; `classic` describes every frame and matches it against the last render (the
    /// path before tracking, kept for comparison: `make bench` flies both).
    #[arg(long, value_enum, default_value = "tracking")]
    pub front_end: FrontEndPath,
    /// Leave the log's barometer (`baro0/`) out. By default it updates the height in every
    /// mode, `--mode ins` included (whose free/ folder and the free inertial alongside stay
    /// unaided).
    #[arg(long)]
    pub no_baro: bool,
    /// The thesis's windowing: look for features in the middle half of each frame's rows only.
    #[arg(long)]
    pub thesis_window: bool,
    /// The thesis's world: the package's imagery on flat ground at the terrain's elevation at
    /// the world's origin, without its objects (the constant-elevation error the elevation
    /// data remove), for comparison with the thesis.
    #[arg(long)]
    pub thesis_flat: bool,
    /// Which frames update the filter: every frame, or the thesis's end-of-run pattern
    /// (5.4.1: 9 s apart, then 3, 1.5 and 0.3 s apart before the end).
    #[arg(long, value_enum, default_value = "every-frame")]
    pub schedule: vanspr_flight::Schedule,
    /// At most this many updates per second (thins the schedule).
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Update with terrain points only: leave out matches on the world's objects (where the
    /// objects may have moved since they were measured).
    #[arg(long)]
    pub terrain_points_only: bool,
    /// Measurement noise of `--update grid`.
    #[arg(long, value_enum, default_value = "constant")]
    pub grid_r: GridR,
    /// Do not carry the map offsets (site shift, vertical bias) as consider states: every
    /// point's map error is then treated as independent (for comparison only).
    #[arg(long)]
    pub no_consider: bool,
    /// Output folder (created; files are replaced atomically). Default: `out/<run name>`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Filter steps per second: sigma points are redrawn and the output written this often.
    #[arg(long, default_value_t = 10.0)]
    pub filter_hz: f64,
    /// Fly at the log's pace, as on the aircraft: each IMU row at its stamp, each frame at
    /// its stamp plus --frame-delay-ms; the solution served at --output-hz as it goes (to
    /// --mavlink and --nmea where given) and recorded in live.csv, with the frames'
    /// latencies in latency.csv and summary.json's "live".
    #[arg(long)]
    pub realtime: bool,
    /// Solutions served per second with --realtime (1 to 50).
    #[arg(long, value_name = "HZ", default_value_t = 10.0, requires = "realtime")]
    pub output_hz: f64,
    /// From a frame's stamp to its delivery, milliseconds, with --realtime (0: stamped as it
    /// arrived, as EuRoC and ROS drivers stamp).
    #[arg(long, value_name = "MS", default_value_t = 0.0, requires = "realtime")]
    pub frame_delay_ms: f64,
    /// Send the solution to an autopilot as MAVLink 2 over UDP: HEARTBEAT at 1 Hz, ODOMETRY
    /// and GPS_INPUT at --output-hz (udp:HOST:PORT; needs --realtime).
    #[arg(long, value_name = "udp:HOST:PORT", requires = "realtime")]
    pub mavlink: Option<String>,
    /// The MAVLink system id to send as: the autopilot's own, for a companion computer.
    #[arg(long, value_name = "ID", default_value_t = 1, requires = "mavlink")]
    pub mavlink_system: u8,
    /// Serve the solution as NMEA 0183 (GGA, RMC, VTG, GST) to every client that connects
    /// (tcp:HOST:PORT; needs --realtime).
    #[arg(long, value_name = "tcp:HOST:PORT", requires = "realtime")]
    pub nmea: Option<String>,
    /// Take the IMU live from an autopilot over MAVLink (HIGHRES_IMU or SCALED_IMU, stamped
    /// by their time_usec or time_boot_ms) instead of imu0/data.csv, which need not exist;
    /// run.toml's handoff is stamped in the autopilot's clock. The run ends when the IMU has
    /// been silent for 2 s (udp:HOST:PORT to listen on; needs --realtime).
    #[arg(long, value_name = "udp:HOST:PORT", requires = "realtime")]
    pub imu_mavlink: Option<String>,
    /// Take the frames as they appear in the log's cam0/data/, each named by its stamp in
    /// ns (`<stamp>.png` or `.jpg`, written under another name and renamed, so that it appears
    /// whole), instead of those cam0/data.csv lists; the filter runs 0.5 s behind the IMU so
    /// that a late frame is still ahead of it (needs --realtime; every frame is scheduled).
    #[arg(long, requires = "realtime")]
    pub frames_live: bool,
    /// Take the frames live from a camera OpenCV opens (its index, as 0 for /dev/video0:
    /// each frame stamped by the run's clock as it is grabbed) or from a video played at its
    /// own pace (a path: each frame stamped the handoff plus its container time plus
    /// --video-offset); they are recorded into the output's frames/ (needs --realtime).
    #[arg(
        long,
        value_name = "INDEX|VIDEO",
        requires = "realtime",
        conflicts_with = "frames_live"
    )]
    pub frames_device: Option<String>,
    /// Seconds after the handoff that a --frames-device video's start stands at.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 0.0,
        requires = "frames_device",
        allow_negative_numbers = true
    )]
    pub video_offset: f64,
    /// How long --imu-mavlink waits for the first IMU message, seconds.
    #[arg(long, value_name = "S", default_value_t = vanspr_live::mavlink_in::FIRST_ROW_WITHIN_S, requires = "imu_mavlink")]
    pub imu_wait_s: f64,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct SimArgs {
    /// The scenario (TOML, `docs/scenario.md`).
    pub scenario: PathBuf,
    /// Output run-log folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Suites: simulate only these runs (by name, e.g. tower-30); repeatable.
    #[arg(long)]
    pub run: Option<Vec<String>>,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
}

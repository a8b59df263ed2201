//! Flight records that VANSPR did not write, made into run logs (`docs/run-log.md`) that
//! `vanspr check-log` passes and `vanspr fly` flies.
//!
//! - [`ulog`] reads a PX4 ULog's topics; [`px4`] reads them as streams (IMU, barometer,
//!   GNSS, the estimator's solution, camera events).
//! - [`frames`] pairs a folder of frames with the camera's events.
//! - [`bag`] reads a ROS 2 bag (MCAP or sqlite3) and imports it as [`bag::import_bag`].
//! - [`import_ulog`] writes the run log whole: staged beside its folder, read back through
//!   the run-log reader, then moved into place, with `imported.toml` saying what it came from
//!   and what was assumed.
#![deny(missing_docs)]

pub mod bag;
pub mod camera_file;
pub mod frames;
pub mod px4;
pub mod ulog;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;
use vanspr_runlog::{
    BaroMeasurement, BaroSensor, BaroStream, CameraStream, Epoch, FrameRef, Handoff, ImuSensor,
    ImuStream, RigidTransform, RunLog, RunToml, Truth, RUN_FORMAT,
};

use crate::px4::{EstimatedPose, GnssFix, ImuSource};

/// The file only an imported log holds, which says what it came from; an import replaces a
/// folder only where this file is in it.
pub const IMPORT_MARK: &str = "imported.toml";

/// Where the handoff comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum HandoffSource {
    /// The log's own estimator, this many seconds after logging began.
    EstimatorAt {
        /// Seconds from the ULog's start.
        seconds: f64,
    },
    /// A `run.toml`'s `[init]`, stamped in the log's clock.
    RunToml(PathBuf),
}

/// What `vanspr import ulog` was asked.
#[derive(Clone, Debug, PartialEq)]
pub struct UlogImport {
    /// The ULog.
    pub ulog: PathBuf,
    /// A folder of frames, or a video file, to pair with the camera's events.
    pub frames: Option<PathBuf>,
    /// Stamp a video's frames by its container's time stamps plus this many seconds after
    /// logging began, instead of by the camera's events.
    pub video_offset_s: Option<f64>,
    /// The camera's `sensor.yaml` (needed with frames).
    pub camera: Option<PathBuf>,
    /// The IMU's `sensor.yaml`; without it, the noise the log's estimator was tuned with.
    pub imu_sensor: Option<PathBuf>,
    /// Which topic holds the IMU; without it, `sensor_combined` where the log has it.
    pub imu_source: Option<ImuSource>,
    /// Where the handoff comes from.
    pub handoff: HandoffSource,
    /// Import a ULog that ends inside a message (cut while it was written) from its whole
    /// messages, rather than refuse it.
    pub accept_truncated: bool,
    /// The run log to write.
    pub out: PathBuf,
}

/// What an import found and assumed: written as `imported.toml`, and printed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImportReport {
    /// Always `vanspr-import/1`.
    pub format: String,
    /// The ULog's file name.
    pub source: String,
    /// Its size, bytes, and CRC-32: which file this is.
    pub source_bytes: u64,
    /// See `source_bytes`.
    pub source_crc32: String,
    /// The flight controller: `sys_name`, `ver_hw` and `ver_sw` of the log.
    pub system: String,
    /// The clock of every stamp in the log.
    pub clock: String,
    /// UTC minus the log's clock, nanoseconds, from the GNSS receiver's time (where it gave one).
    pub utc_minus_log_clock_ns: Option<i64>,
    /// The IMU's topic and its rows.
    pub imu: String,
    /// The IMU's noise model, and where it came from.
    pub imu_noise: String,
    /// The barometer's topic and its samples, or why there is none.
    pub baro: String,
    /// Where the handoff came from, and how its sigmas were found.
    pub handoff: String,
    /// What `truth/` holds.
    pub truth: String,
    /// The frames and the events that stamped them.
    pub frames: String,
    /// Where the logger dropped data.
    pub dropouts: String,
    /// Anything else a user should know.
    pub notes: Vec<String>,
}

impl ImportReport {
    /// The report as `imported.toml` holds it.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).context("cannot write the import's report as TOML")
    }
}

/// The IMU noise PX4's estimator (EKF2) assumes by default, where the log's parameters are
/// missing: `EKF2_GYR_NOISE` rad/s, `EKF2_ACC_NOISE` m/s^2, `EKF2_GYR_B_NOISE` rad/s^2,
/// `EKF2_ACC_B_NOISE` m/s^3.
const EKF2_IMU_NOISE_DEFAULTS: [(&str, f64); 4] = [
    ("EKF2_GYR_NOISE", 0.015),
    ("EKF2_ACC_NOISE", 0.35),
    ("EKF2_GYR_B_NOISE", 0.001),
    ("EKF2_ACC_B_NOISE", 0.003),
];

/// The turn-on bias left after a flight controller's calibration, assumed where no IMU file is
/// given: 0.1 deg/s and 0.1 m/s^2, drifting over an hour. EKF2's own bias noises are process
/// noises of a random walk, and read as an hour's drift they would give a prior of 3 deg/s,
/// whose sigma points spin the attitude and carry the unaided solution off in seconds.
const ASSUMED_GYRO_BIAS_SIGMA_RADPS: f64 = 0.1 * std::f64::consts::PI / 180.0;
const ASSUMED_ACCEL_BIAS_SIGMA_MPS2: f64 = 0.1;
const ASSUMED_BIAS_TAU_S: f64 = 3600.0;

/// The rate EKF2 runs at, Hz, at which its per-step noise reads as a density.
const EKF2_RATE_HZ: f64 = 100.0;

/// The barometer noise EKF2 assumes by default (`EKF2_BARO_NOISE`), metres.
pub(crate) const EKF2_BARO_NOISE_DEFAULT_M: f64 = 3.5;

/// The barometer's offset from ellipsoidal height drifts as a Gauss-Markov process of this
/// sigma, metres, and time constant, seconds: the weather's pressure changes by about a hPa
/// (8 m) an hour, and a gust or the craft's own airflow on the static port adds more.
pub(crate) const BARO_BIAS_SIGMA_M: f64 = 10.0;
pub(crate) const BARO_BIAS_TAU_S: f64 = 1800.0;

/// The attitude sigmas assumed where the log states no tilt or heading variance, degrees.
const ASSUMED_ATTITUDE_SIGMA_DEG: [f64; 3] = [1.0, 1.0, 3.0];
/// The velocity sigma assumed where the log states no velocity accuracy, m/s.
const ASSUMED_VELOCITY_SIGMA_MPS: f64 = 0.5;

/// Import a ULog into a run log at `request.out`, written whole or not at all.
pub fn import_ulog(request: &UlogImport) -> Result<ImportReport> {
    let mut inputs: Vec<&Path> = vec![&request.ulog];
    inputs.extend(request.frames.as_deref());
    inputs.extend(request.camera.as_deref());
    inputs.extend(request.imu_sensor.as_deref());
    if let HandoffSource::RunToml(path) = &request.handoff {
        inputs.push(path);
    }
    if request.frames.is_some() != request.camera.is_some() {
        bail!("--frames and --camera go together: frames need the camera's sensor.yaml (intrinsics, distortion, mount), and a camera file needs frames");
    }
    // Everything is read and checked before the output folder is claimed.
    let ulog = ulog::read(&request.ulog, &px4::TOPICS)?;
    let mut notes = Vec::new();
    if let Some(cut) = ulog.cut_at_byte {
        let size = std::fs::metadata(&request.ulog)
            .map(|m| m.len())
            .unwrap_or(0);
        let what = format!(
            "the ULog ends inside a message at byte {cut} of {size}: it was cut while written (power lost, or a copy that stopped)"
        );
        if !request.accept_truncated {
            bail!(
                "{}: {what}; --accept-truncated imports its {} whole data messages before the cut",
                request.ulog.display(),
                ulog.data_messages
            );
        }
        notes.push(format!("{what}; the data messages before it are imported"));
    }
    let imu_rows = px4::imu(&ulog, request.imu_source).map_err(|e| in_file(&request.ulog, e))?;
    if imu_rows.samples.len() < 2 {
        bail!(
            "{}: {} has {} usable rows; a run needs an IMU stream",
            request.ulog.display(),
            imu_rows.source.topic(),
            imu_rows.samples.len()
        );
    }
    let gnss = px4::gnss(&ulog).map_err(|e| in_file(&request.ulog, e))?;
    let (solution, height_source) = match px4::estimator_solution(&ulog, &gnss) {
        Ok(found) => found,
        // A handoff given by hand needs no estimator; only the reference is lost.
        Err(e) if matches!(request.handoff, HandoffSource::RunToml(_)) => {
            notes.push(format!("no truth/tspi.csv: {e}"));
            (Vec::new(), None)
        }
        Err(e) => return Err(in_file(&request.ulog, e)),
    };
    let baro = px4::baro(&ulog).map_err(|e| in_file(&request.ulog, e))?;

    let (run_name, handoff, handoff_note) = handoff(request, &ulog, &solution)?;
    let (first_imu, last_imu) = (
        imu_rows.samples[0].t_ns,
        imu_rows.samples[imu_rows.samples.len() - 1].t_ns,
    );
    if !handoff_within_imu(handoff.timestamp_ns, first_imu, last_imu) {
        bail!(
            "the handoff at {} ns is outside the IMU's rows, {first_imu} to {last_imu} ns ({:.3} to {:.3} s into the log; stamps are the flight controller's microseconds since boot, as nanoseconds)",
            handoff.timestamp_ns,
            (first_imu as f64 * 1e-3 - ulog.start_us as f64) * 1e-6,
            (last_imu as f64 * 1e-3 - ulog.start_us as f64) * 1e-6
        );
    }
    let imu_rate_hz = median_rate_hz(imu_rows.samples.iter().map(|s| s.t_ns))
        .context("the IMU's stamps give no rate")?;
    let (imu_sensor, imu_noise) = match &request.imu_sensor {
        Some(path) => (ImuSensor::read(path)?, format!("from {}", path.display())),
        None => ekf2_imu_sensor(&ulog.parameters, imu_rate_hz),
    };
    let events = px4::camera_events(&ulog);
    let video = request.frames.as_ref().filter(|p| p.is_file());
    let folder = request.frames.as_ref().filter(|p| !p.is_file());
    let frame_files = match folder {
        Some(dir) => frames::list(dir)?,
        None => Vec::new(),
    };
    let pairs = match (folder, &events) {
        (Some(dir), Some((topic, events))) => frames::pair(&frame_files, events, topic, dir)?,
        (Some(dir), None) => bail!(
            "{}: the log has no camera_capture or camera_trigger events to stamp the frames of {} with",
            request.ulog.display(),
            dir.display()
        ),
        _ => Vec::new(),
    };
    let video_stamping = match (video, request.video_offset_s, &events) {
        (None, Some(_), _) => bail!("--video-offset stamps a video's frames; --frames names a folder"),
        (None, None, _) => None,
        (Some(_), Some(offset_s), _) => Some(frames::VideoStamps::ContainerPlus {
            log_ns: log_time_ns(ulog.start_us, offset_s),
        }),
        (Some(_), None, Some((topic, events))) => Some(frames::VideoStamps::Events {
            topic,
            stamps: events.iter().map(|e| e.t_ns).collect(),
        }),
        (Some(path), None, None) => bail!(
            "{}: the log has no camera_capture or camera_trigger events to stamp the video {} with; give --video-offset",
            request.ulog.display(),
            path.display()
        ),
    };
    let camera = match &request.camera {
        Some(path) => {
            // A camchain states no rate: the events or the video give it.
            let rate_hz = match (&video_stamping, video) {
                (Some(frames::VideoStamps::ContainerPlus { .. }), Some(video)) => {
                    vanspr_vision::video::video_frame_rate_hz(video)?
                }
                (Some(frames::VideoStamps::Events { stamps, .. }), _) => {
                    median_rate_hz(stamps.iter().copied()).unwrap_or(1.0)
                }
                _ => median_rate_hz(pairs.iter().map(|(t_ns, _)| *t_ns)).unwrap_or(1.0),
            };
            let (sensor, kind) = camera_file::read(path, &imu_sensor.t_bs, rate_hz)?;
            match kind {
                camera_file::CameraFileKind::KalibrCamchain => notes.push(format!(
                    "the camera from the Kalibr camchain {} (cam0; T_BS = the IMU's T_BS x T_imu_cam; rate {rate_hz:.3} Hz)",
                    path.display()
                )),
                camera_file::CameraFileKind::RosCameraInfo => notes.push(format!(
                    "the camera from the ROS camera_info file {}; its mount, which such a file does not hold, is assumed: looking straight down, the image's top toward the nose (rate {rate_hz:.3} Hz)",
                    path.display()
                )),
                camera_file::CameraFileKind::SensorYaml => {}
            }
            Some(sensor)
        }
        None => None,
    };

    let staged = vanspr_files::StagedOutput::begin_marked(
        &request.out,
        &inputs,
        IMPORT_MARK,
        "a log vanspr import wrote",
    )?;
    let dir = staged.dir().to_path_buf();
    let written = (|| -> Result<ImportReport> {
        let camera_stream = match &camera {
            Some(sensor) => {
                std::fs::create_dir_all(dir.join("cam0/data"))
                    .context("cannot create cam0/data")?;
                let refs = match (video, &video_stamping) {
                    (Some(video), Some(stamping)) => frames::write_video(
                        video,
                        stamping,
                        &dir.join("cam0/data"),
                        sensor.resolution,
                    )?,
                    _ => {
                        let mut refs = Vec::with_capacity(pairs.len());
                        for (t_ns, from) in &pairs {
                            let filename = format!("{t_ns}.png");
                            frames::write_grayscale(
                                from,
                                &dir.join("cam0/data").join(&filename),
                                sensor.resolution,
                            )?;
                            refs.push(FrameRef {
                                t_ns: *t_ns,
                                filename,
                            });
                        }
                        refs
                    }
                };
                Some(CameraStream {
                    sensor: sensor.clone(),
                    frames: refs,
                    landmarks: None,
                    landmark_accuracy: None,
                })
            }
            None => None,
        };
        let baro_stream = baro.as_ref().and_then(|(_, samples)| {
            let rate_hz = median_rate_hz(samples.iter().map(|s| s.t_ns))?;
            let noise = ulog.parameters.get("EKF2_BARO_NOISE").copied();
            Some(BaroStream {
                sensor: BaroSensor {
                    rate_hz,
                    measurement: BaroMeasurement::PressureAltitude,
                    altitude_noise_m: noise.unwrap_or(EKF2_BARO_NOISE_DEFAULT_M),
                    bias_sigma_m: BARO_BIAS_SIGMA_M,
                    bias_tau_s: BARO_BIAS_TAU_S,
                    scale_sigma: None,
                },
                samples: samples.clone(),
            })
        });
        let frame_count = camera_stream.as_ref().map_or(0, |c| c.frames.len());
        let truth = (!solution.is_empty()).then(|| Truth {
            tspi: solution.iter().map(|p| p.pose).collect(),
            imu_errors: None,
            calibration: None,
            map_vertical: None,
            baro_bias: None,
        });
        let log = RunLog {
            dir: dir.clone(),
            run: RunToml {
                format: RUN_FORMAT.into(),
                name: run_name,
                epoch: Epoch::Relative,
                init: handoff,
            },
            imu: ImuStream {
                sensor: imu_sensor,
                samples: imu_rows.samples.clone(),
                gaps: Vec::new(),
            },
            camera: camera_stream,
            baro: baro_stream,
            truth,
            problems: Vec::new(),
        };
        log.write(&dir)?;
        if !gnss.is_empty() {
            write_gnss(&dir.join("truth/gnss.csv"), &gnss)?;
        }

        let report = ImportReport {
        format: "vanspr-import/1".into(),
        source: request
            .ulog
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        source_bytes: std::fs::metadata(&request.ulog).map(|m| m.len()).unwrap_or(0),
        source_crc32: format!("{:08x}", crc32_of(&request.ulog)?),
        system: ["sys_name", "ver_hw", "ver_sw"]
            .iter()
            .filter_map(|k| ulog.info.get(*k).map(|v| format!("{k} {v}")))
            .collect::<Vec<_>>()
            .join(", "),
        clock: "relative: the flight controller's microseconds since boot, as nanoseconds".into(),
        utc_minus_log_clock_ns: utc_offset_ns(&gnss),
        imu: format!(
            "{}: {} rows of {} messages ({} out of order dropped), {:.1} Hz; accelerometer stamps up to {} us from the gyro's",
            imu_rows.source.topic(),
            imu_rows.samples.len(),
            imu_rows.messages,
            imu_rows.out_of_order,
            imu_rate_hz,
            imu_rows.largest_accel_offset_us
        ),
        imu_noise,
        baro: match &baro {
            Some((source, samples)) => format!("{}: {} samples", source.describe(), samples.len()),
            None => "none: the log has no barometer topic".into(),
        },
        handoff: handoff_note,
        truth: match (solution.is_empty(), height_source) {
            (false, Some(h)) => format!(
                "tspi.csv: the log's estimator (vehicle_global_position, vehicle_local_position, vehicle_attitude), {} samples, heights {}; gnss.csv: {} fixes",
                solution.len(),
                match h {
                    px4::HeightSource::Ellipsoidal => "ellipsoidal as logged",
                    px4::HeightSource::MslPlusReceiverGeoid => "above mean sea level plus the receiver's geoid height",
                },
                gnss.len()
            ),
            _ => format!("no estimator solution with global position; gnss.csv: {} fixes", gnss.len()),
        },
        frames: match (frame_count, &video_stamping) {
            (0, _) => "none: an IMU-only log".into(),
            (n, Some(frames::VideoStamps::ContainerPlus { .. })) => format!(
                "{n} frames of the video, stamped by its container's times plus --video-offset {} s",
                request.video_offset_s.unwrap_or_default()
            ),
            (n, Some(frames::VideoStamps::Events { topic, .. })) => {
                format!("{n} frames of the video, stamped by {topic} events in order")
            }
            (n, None) => format!(
                "{n} frames stamped by {} events, in name order",
                events.as_ref().map_or("camera", |(topic, _)| topic)
            ),
        },
        dropouts: format!(
            "{} dropouts, {} ms in all",
            ulog.dropouts.len(),
            ulog.dropouts.iter().map(|d| u64::from(d.duration_ms)).sum::<u64>()
        ),
        notes,
    };
        let text = report.to_toml()?;
        vanspr_files::write_atomically(&dir.join(IMPORT_MARK), text.as_bytes())
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // What was written must read back as a valid log before it takes the output's place.
        RunLog::read(&dir).context("the imported log does not read back")?;
        Ok(report)
    })();
    match written {
        Ok(report) => {
            staged.commit()?;
            Ok(report)
        }
        Err(e) => {
            // The frames written so far go with the rest: nothing is left half written.
            let _ = std::fs::remove_dir_all(&dir);
            Err(e)
        }
    }
}

/// Whether a handoff at `handoff_ns` can start a run over IMU rows from `first_ns` to
/// `last_ns`: before the last, and at most the longest bridged gap before the first (whose
/// interval begins at the handoff).
pub(crate) fn handoff_within_imu(handoff_ns: i64, first_ns: i64, last_ns: i64) -> bool {
    let most_gap_ns = (vanspr_runlog::MAX_BRIDGED_GAP_S * 1e9) as i64;
    handoff_ns < last_ns && handoff_ns >= first_ns - most_gap_ns
}

/// The log's time `seconds` after logging began at `start_us`, ns: in integers, since a
/// stamp of our era is past what a double holds to the nanosecond.
fn log_time_ns(start_us: u64, seconds: f64) -> i64 {
    (start_us as i64).saturating_mul(1000) + (seconds * 1e9).round() as i64
}

fn in_file(path: &Path, message: String) -> anyhow::Error {
    anyhow::anyhow!("{}: {message}", path.display())
}

/// The rate of a stream from its median interval.
pub(crate) fn median_rate_hz(stamps: impl Iterator<Item = i64>) -> Option<f64> {
    let stamps: Vec<i64> = stamps.collect();
    let mut intervals: Vec<i64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if intervals.is_empty() {
        return None;
    }
    intervals.sort_unstable();
    let median = intervals[intervals.len() / 2];
    (median > 0).then(|| 1e9 / median as f64)
}

/// The IMU's sensor file from the noise the log's estimator was tuned with: EKF2's per-step
/// noise read as a density at its 100 Hz rate, and its bias noises as random walks.
pub(crate) fn ekf2_imu_sensor(
    parameters: &std::collections::BTreeMap<String, f64>,
    rate_hz: f64,
) -> (ImuSensor, String) {
    let mut from_log = Vec::new();
    let mut assumed = Vec::new();
    let [gyro, accel, gyro_bias, accel_bias] =
        EKF2_IMU_NOISE_DEFAULTS.map(|(name, default)| match parameters.get(name) {
            Some(v) if v.is_finite() && *v > 0.0 => {
                from_log.push(format!("{name} {v}"));
                *v
            }
            _ => {
                assumed.push(format!("{name} {default} (PX4's default)"));
                default
            }
        });
    let per_root_hz = 1.0 / EKF2_RATE_HZ.sqrt();
    let sensor = ImuSensor {
        rate_hz,
        t_bs: RigidTransform::identity(),
        gyroscope_noise_density: gyro * per_root_hz,
        gyroscope_random_walk: gyro_bias,
        accelerometer_noise_density: accel * per_root_hz,
        accelerometer_random_walk: accel_bias,
        gyroscope_bias_sigma: Some(ASSUMED_GYRO_BIAS_SIGMA_RADPS),
        gyroscope_bias_tau: Some(ASSUMED_BIAS_TAU_S),
        accelerometer_bias_sigma: Some(ASSUMED_ACCEL_BIAS_SIGMA_MPS2),
        accelerometer_bias_tau: Some(ASSUMED_BIAS_TAU_S),
        gyroscope_scale_factor_ppm: None,
        accelerometer_scale_factor_ppm: None,
        gyroscope_range: None,
        accelerometer_range: None,
    };
    let mut note = format!(
        "white noise: the log's estimator tuning read as densities at EKF2's 100 Hz; biases: assumed {ASSUMED_GYRO_BIAS_SIGMA_RADPS:.5} rad/s and {ASSUMED_ACCEL_BIAS_SIGMA_MPS2} m/s^2 (a calibrated consumer IMU), time constant {ASSUMED_BIAS_TAU_S} s"
    );
    if !from_log.is_empty() {
        note.push_str(&format!("; from the log: {}", from_log.join(", ")));
    }
    if !assumed.is_empty() {
        note.push_str(&format!("; assumed: {}", assumed.join(", ")));
    }
    note.push_str("; mount identity (PX4 logs the IMU in the body frame); pass --imu-sensor for a calibrated model");
    (sensor, note)
}

/// The run's name, its handoff, and how it was found.
fn handoff(
    request: &UlogImport,
    ulog: &ulog::Ulog,
    solution: &[EstimatedPose],
) -> Result<(String, Handoff, String)> {
    let stem = request
        .ulog
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "imported".into());
    match &request.handoff {
        HandoffSource::RunToml(path) => {
            let run = RunToml::read(path)?;
            if run.epoch != Epoch::Relative {
                bail!(
                    "{}: epoch is {:?}, but the imported log keeps the flight controller's clock (epoch \"relative\": microseconds since boot, as nanoseconds); state the handoff in that clock",
                    path.display(),
                    run.epoch
                );
            }
            let note = format!("[init] of {}", path.display());
            Ok((run.name, run.init, note))
        }
        HandoffSource::EstimatorAt { seconds } => {
            if solution.is_empty() {
                bail!(
                    "{}: the log has no estimator solution with a global position (vehicle_global_position) to hand off from; give the handoff with --handoff RUN.toml instead",
                    request.ulog.display()
                );
            }
            if !seconds.is_finite() || *seconds < 0.0 {
                bail!("--handoff-at {seconds}: a time in seconds from the log's start is needed");
            }
            let t_ns = log_time_ns(ulog.start_us, *seconds);
            let (first, last) = (
                solution[0].pose.t_ns,
                solution[solution.len() - 1].pose.t_ns,
            );
            let at = solution.partition_point(|p| p.pose.t_ns < t_ns);
            let pose = [at.checked_sub(1), Some(at)]
                .into_iter()
                .flatten()
                .filter_map(|i| solution.get(i))
                .min_by_key(|p| (p.pose.t_ns - t_ns).abs())
                .filter(|p| (p.pose.t_ns - t_ns).abs() <= 1_000_000_000)
                .with_context(|| {
                    format!(
                        "--handoff-at {seconds}: the estimator's solution spans {:.3} s to {:.3} s of the log, with no sample within 1 s of {seconds} s",
                        (first as f64 * 1e-3 - ulog.start_us as f64) * 1e-6,
                        (last as f64 * 1e-3 - ulog.start_us as f64) * 1e-6
                    )
                })?;
            Ok((
                format!("{stem}-at-{seconds}s"),
                estimator_handoff(pose),
                handoff_note(pose, *seconds),
            ))
        }
    }
}

/// The estimator's pose as a handoff: its horizontal accuracies (eph, evh: the root sum of
/// the north and east variances) split evenly between north and east.
fn estimator_handoff(p: &EstimatedPose) -> Handoff {
    let horizontal = |sigma: f64| sigma / std::f64::consts::SQRT_2;
    let (evh, evv) = (
        p.evh_mps
            .unwrap_or(ASSUMED_VELOCITY_SIGMA_MPS * std::f64::consts::SQRT_2),
        p.evv_mps.unwrap_or(ASSUMED_VELOCITY_SIGMA_MPS),
    );
    let sigma_rpy_deg = match (p.tilt_var_rad2, p.heading_var_rad2) {
        (Some(tilt), Some(heading)) if tilt > 0.0 && heading > 0.0 => {
            let tilt_deg = (tilt / 2.0).sqrt().to_degrees();
            [tilt_deg, tilt_deg, heading.sqrt().to_degrees()]
        }
        _ => ASSUMED_ATTITUDE_SIGMA_DEG,
    };
    Handoff {
        timestamp_ns: p.pose.t_ns,
        lat_deg: p.pose.lat_deg,
        lon_deg: p.pose.lon_deg,
        h_m: p.pose.h_m,
        vel_ned_mps: p.pose.v_ned_mps.into(),
        rpy_deg: p.pose.rpy_deg.into(),
        sigma_pos_ned_m: [horizontal(p.eph_m), horizontal(p.eph_m), p.epv_m],
        sigma_vel_ned_mps: [horizontal(evh), horizontal(evh), evv],
        sigma_rpy_deg,
    }
}

fn handoff_note(p: &EstimatedPose, seconds: f64) -> String {
    let mut note = format!(
        "the log's estimator {seconds} s into the log; position sigmas from eph {} m and epv {} m",
        p.eph_m, p.epv_m
    );
    match (p.evh_mps, p.evv_mps) {
        (Some(h), Some(v)) => note.push_str(&format!(", velocity from evh {h} and evv {v} m/s")),
        _ => note.push_str(&format!(
            ", velocity assumed {ASSUMED_VELOCITY_SIGMA_MPS} m/s (the log states none)"
        )),
    }
    match (p.tilt_var_rad2, p.heading_var_rad2) {
        (Some(t), Some(h)) if t > 0.0 && h > 0.0 => note.push_str(&format!(
            ", attitude from tilt_var {t} and heading_var {h} rad^2"
        )),
        _ => note.push_str(&format!(
            ", attitude assumed {ASSUMED_ATTITUDE_SIGMA_DEG:?} deg (the log states none)"
        )),
    }
    note
}

/// `truth/gnss.csv`: the receiver's fixes as it reported them, for comparison only.
pub(crate) fn write_gnss(path: &Path, fixes: &[GnssFix]) -> Result<()> {
    let mut text = String::from(
        "#timestamp [ns],lat [deg],lon [deg],h [m],v_n [m s^-1],v_e [m s^-1],v_d [m s^-1],eph [m],epv [m],fix_type\n",
    );
    for g in fixes {
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            g.t_ns,
            g.lat_deg,
            g.lon_deg,
            g.h_m,
            g.v_ned_mps.x,
            g.v_ned_mps.y,
            g.v_ned_mps.z,
            g.eph_m,
            g.epv_m,
            g.fix_type
        ));
    }
    vanspr_files::write_atomically(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("{e}"))
}

/// UTC minus the log's clock, from the median over the fixes that carry UTC time.
fn utc_offset_ns(fixes: &[GnssFix]) -> Option<i64> {
    let mut offsets: Vec<i64> = fixes
        .iter()
        .filter(|f| f.time_utc_us > 0.0)
        .map(|f| (f.time_utc_us * 1e3) as i64 - f.t_ns)
        .collect();
    offsets.sort_unstable();
    offsets.get(offsets.len() / 2).copied()
}

pub(crate) fn crc32_of(path: &Path) -> Result<u32> {
    use std::io::Read;
    let mut file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file
            .read(&mut buf)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            return Ok(hasher.finalize());
        }
        hasher.update(&buf[..n]);
    }
}

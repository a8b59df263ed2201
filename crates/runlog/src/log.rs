//! A whole run-log folder.

use std::path::{Path, PathBuf};

use crate::baro::{self, BaroStream};
use crate::error::{Error, ErrorKind};
use crate::problem::Problem;
use crate::run_toml::RunToml;
use crate::sensors::{CameraSensor, ImuSensor};
use crate::streams::{self, CameraStream, ImuStream, Truth};

/// A validated run log.
#[derive(Clone, Debug, PartialEq)]
pub struct RunLog {
    /// The folder it was read from.
    pub dir: PathBuf,
    /// `run.toml`.
    pub run: RunToml,
    /// `imu0/`.
    pub imu: ImuStream,
    /// `cam0/`, when the log has a camera.
    pub camera: Option<CameraStream>,
    /// `baro0/`, when the log has a barometer.
    pub baro: Option<BaroStream>,
    /// `truth/`, when present.
    pub truth: Option<Truth>,
    /// Problems found while reading that did not stop it.
    pub problems: Vec<Problem>,
}

impl RunLog {
    /// Read and validate the log in `dir`. `run.toml` and `imu0/` are required; `cam0/`,
    /// `baro0/` and `truth/` are optional, but a `cam0/data.csv` needs its `cam0/sensor.yaml`
    /// and a `baro0/data.csv` its `baro0/sensor.yaml`.
    pub fn read(dir: &Path) -> Result<Self, Error> {
        Self::read_with(dir, LiveParts::default())
    }

    /// A log whose IMU rows or frames arrive live (`vanspr fly --imu-mavlink`,
    /// `--frames-live`): read as [`Self::read`] reads one, but for what arrives live, whose
    /// files are not read and need not be there. A live IMU stream has its sensor and no rows;
    /// a live camera has its sensor (`cam0/sensor.yaml`, which must be there) and no frames.
    pub fn read_live(dir: &Path, live: LiveParts) -> Result<Self, Error> {
        Self::read_with(dir, live)
    }

    fn read_with(dir: &Path, live: LiveParts) -> Result<Self, Error> {
        let imu_rows = !live.imu;
        if !dir.is_dir() {
            return Err(Error::new(
                ErrorKind::MissingFile,
                dir,
                None,
                "run-log folder not found",
            ));
        }
        let mut problems = Vec::new();
        let run = RunToml::read(&dir.join("run.toml"))?;
        let imu_sensor = ImuSensor::read(&dir.join("imu0/sensor.yaml"))?;
        let imu = match imu_rows {
            true => streams::read_imu(
                &dir.join("imu0/data.csv"),
                imu_sensor,
                run.init.timestamp_ns,
                &mut problems,
            )?,
            false => ImuStream {
                sensor: imu_sensor,
                samples: Vec::new(),
                gaps: Vec::new(),
            },
        };
        let camera = match live.frames {
            true => Some(CameraStream {
                sensor: CameraSensor::read(&dir.join("cam0/sensor.yaml"))?,
                frames: Vec::new(),
                landmarks: None,
                landmark_accuracy: None,
            }),
            false => read_camera(dir, &mut problems)?,
        };
        if let (Some(camera), Some(last)) = (&camera, imu.samples.last()) {
            // In the IMU's clock, where the filter is: t_imu = t_cam + timeshift.
            let shift_ns = (camera.sensor.timeshift_cam_imu_s.unwrap_or(0.0) * 1e9).round() as i64;
            let late = camera
                .frames
                .iter()
                .filter(|f| f.t_ns.saturating_add(shift_ns) > last.t_ns)
                .count();
            if late > 0 {
                problems.push(Problem::file(
                    &dir.join("cam0/data.csv"),
                    format!(
                        "{late} frames are stamped after the IMU stream's last row ({} ns), the stated timeshift_cam_imu of {} s applied; the filter cannot propagate to them, so they give no update",
                        last.t_ns,
                        camera.sensor.timeshift_cam_imu_s.unwrap_or(0.0)
                    ),
                ));
            }
        }
        let baro = baro::read_baro(dir, &mut problems)?;
        let truth = read_truth(dir, &mut problems)?;
        let problems = crate::problem::summarized(problems);
        Ok(Self {
            dir: dir.to_path_buf(),
            run,
            imu,
            camera,
            baro,
            truth,
            problems,
        })
    }

    /// Write this log's files into `dir` (frames' image files are the writer's business).
    pub fn write(&self, dir: &Path) -> Result<(), Error> {
        self.run.write(&dir.join("run.toml"))?;
        self.imu.sensor.write(&dir.join("imu0/sensor.yaml"))?;
        streams::write_imu(&dir.join("imu0/data.csv"), &self.imu.samples)?;
        if let Some(camera) = &self.camera {
            camera.sensor.write(&dir.join("cam0/sensor.yaml"))?;
            streams::write_frames(&dir.join("cam0/data.csv"), &camera.frames)?;
            std::fs::create_dir_all(dir.join("cam0/data"))
                .map_err(|e| Error::io(&dir.join("cam0/data"), e))?;
            if let Some(landmarks) = &camera.landmarks {
                streams::write_landmarks(&dir.join("cam0/landmarks.csv"), landmarks)?;
            }
            if let Some(accuracy) = &camera.landmark_accuracy {
                crate::write_landmark_accuracy(accuracy, &dir.join("cam0/landmarks.yaml"))?;
            }
        }
        if let Some(baro) = &self.baro {
            baro.sensor.write(&dir.join("baro0/sensor.yaml"))?;
            baro::write_baro(&dir.join("baro0/data.csv"), &baro.samples)?;
        }
        if let Some(truth) = &self.truth {
            streams::write_tspi(&dir.join("truth/tspi.csv"), &truth.tspi)?;
            if let Some(errors) = &truth.imu_errors {
                streams::write_imu_errors(&dir.join("truth/imu_errors.csv"), errors)?;
            }
            if let Some(samples) = &truth.map_vertical {
                streams::write_map_vertical(&dir.join("truth/map_vertical.csv"), samples)?;
            }
            if let Some(samples) = &truth.baro_bias {
                baro::write_baro_bias(&dir.join("truth/baro_bias.csv"), samples)?;
            }
            if let Some(calibration) = &truth.calibration {
                let path = dir.join("truth/calibration.toml");
                let text = toml::to_string(calibration)
                    .map_err(|e| Error::new(ErrorKind::Invalid, &path, None, e.to_string()))?;
                crate::write_atomically(&path, text.as_bytes())?;
            }
        }
        Ok(())
    }
}

/// Which streams of a log arrive live rather than from its files.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LiveParts {
    /// The IMU rows (`imu0/data.csv` unread).
    pub imu: bool,
    /// The frames (`cam0/data.csv` and `cam0/data/` read as they appear, not at the start).
    pub frames: bool,
}

/// Whether a simulated log may be written to `dir`: it does not exist, is an empty folder,
/// or holds a log the simulator wrote before (its `truth/calibration.toml`, which only the
/// simulator writes). A real flight's log, or any other folder of the user's, is never
/// replaced by a simulation; the error says so, naming the folder.
pub fn may_simulate_into(dir: &Path) -> Result<(), String> {
    let empty_or_absent = match std::fs::read_dir(dir) {
        Ok(mut entries) => entries.next().is_none(),
        Err(e) => e.kind() == std::io::ErrorKind::NotFound,
    };
    if empty_or_absent || dir.join("truth/calibration.toml").is_file() {
        return Ok(());
    }
    Err(format!(
        "{} exists and is not a log the simulator wrote (no truth/calibration.toml): a simulation never replaces a flight's log or a folder of yours; choose another --out",
        dir.display()
    ))
}

fn read_camera(dir: &Path, problems: &mut Vec<Problem>) -> Result<Option<CameraStream>, Error> {
    let index = dir.join("cam0/data.csv");
    if !index.exists() {
        return Ok(None);
    }
    let sensor = CameraSensor::read(&dir.join("cam0/sensor.yaml"))?;
    let landmarks_path = dir.join("cam0/landmarks.csv");
    let landmarks = if landmarks_path.exists() {
        Some(streams::read_landmarks(&landmarks_path, problems)?)
    } else {
        None
    };
    let frames = streams::read_frames(&index, landmarks.is_some(), problems)?;
    if let Some(problem) = frame_rate_problem(&index, &frames, sensor.rate_hz) {
        problems.push(problem);
    }
    let accuracy_path = dir.join("cam0/landmarks.yaml");
    let landmark_accuracy = if accuracy_path.exists() {
        Some(crate::read_landmark_accuracy(&accuracy_path)?)
    } else {
        None
    };
    Ok(Some(CameraStream {
        sensor,
        frames,
        landmarks,
        landmark_accuracy,
    }))
}

/// The frames' median interval against the period `rate_hz` states. Only a problem: the
/// runtime uses each frame's stamp, not the rate, but stamps in another unit (microseconds
/// read as nanoseconds put every frame within a few milliseconds of the first) or a misstated
/// rate are worth knowing before a flight.
fn frame_rate_problem(index: &Path, frames: &[streams::FrameRef], rate_hz: f64) -> Option<Problem> {
    let median_ns = streams::median_interval_ns(frames.iter().map(|f| f.t_ns), 5)?;
    let ratio = median_ns * rate_hz / 1e9;
    ((ratio - 1.0).abs() > 0.5).then(|| {
        Problem::file(
            index,
            format!(
                "frames are a median {:.3} ms apart, a rate of {:.3} Hz, but cam0/sensor.yaml states rate_hz {rate_hz}; are the stamps in nanoseconds?",
                median_ns * 1e-6,
                1e9 / median_ns
            ),
        )
    })
}

fn read_truth(dir: &Path, problems: &mut Vec<Problem>) -> Result<Option<Truth>, Error> {
    let tspi = dir.join("truth/tspi.csv");
    if !tspi.exists() {
        return Ok(None);
    }
    let imu_errors = read_if_present(&dir.join("truth/imu_errors.csv"), |path| {
        streams::read_imu_errors(path, problems)
    })?;
    let map_vertical = read_if_present(&dir.join("truth/map_vertical.csv"), |path| {
        streams::read_map_vertical(path, problems)
    })?;
    let baro_bias = read_if_present(&dir.join("truth/baro_bias.csv"), |path| {
        baro::read_baro_bias(path, problems)
    })?;
    let calibration = read_if_present(&dir.join("truth/calibration.toml"), |path| {
        let text = vanspr_files::read_regular_to_string(path).map_err(|e| Error::io(path, e))?;
        toml::from_str(&text).map_err(|e: toml::de::Error| {
            Error::new(ErrorKind::Parse, path, None, e.message().to_string())
        })
    })?;
    Ok(Some(Truth {
        tspi: streams::read_tspi(&tspi, problems)?,
        imu_errors,
        calibration,
        map_vertical,
        baro_bias,
    }))
}

/// `read` of the file at `path` where there is one; the truth's optional files.
fn read_if_present<T>(
    path: &Path,
    read: impl FnOnce(&Path) -> Result<T, Error>,
) -> Result<Option<T>, Error> {
    path.exists().then(|| read(path)).transpose()
}

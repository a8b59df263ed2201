//! The time series of a log: IMU samples, frames, landmark observations and truth.

use std::path::Path;

use nalgebra::Vector3;

use crate::csvio::{f, read_rows, write_csv};
use crate::error::{Error, ErrorKind};
use crate::log::Problem;
use crate::sensors::{CameraSensor, ImuSensor};

pub(crate) const IMU_COLUMNS: [&str; 7] = [
    "#timestamp [ns]",
    "w_RS_S_x [rad s^-1]",
    "w_RS_S_y [rad s^-1]",
    "w_RS_S_z [rad s^-1]",
    "a_RS_S_x [m s^-2]",
    "a_RS_S_y [m s^-2]",
    "a_RS_S_z [m s^-2]",
];
pub(crate) const FRAME_COLUMNS: [&str; 2] = ["#timestamp [ns]", "filename"];
pub(crate) const LANDMARK_COLUMNS: [&str; 7] = [
    "#timestamp [ns]",
    "id",
    "lat [deg]",
    "lon [deg]",
    "h [m]",
    "u [px]",
    "v [px]",
];
pub(crate) const TSPI_COLUMNS: [&str; 10] = [
    "#timestamp [ns]",
    "lat [deg]",
    "lon [deg]",
    "h [m]",
    "v_n [m s^-1]",
    "v_e [m s^-1]",
    "v_d [m s^-1]",
    "roll [deg]",
    "pitch [deg]",
    "yaw [deg]",
];
pub(crate) const IMU_ERROR_COLUMNS: [&str; 7] = [
    "#timestamp [ns]",
    "bg_x [rad s^-1]",
    "bg_y [rad s^-1]",
    "bg_z [rad s^-1]",
    "ba_x [m s^-2]",
    "ba_y [m s^-2]",
    "ba_z [m s^-2]",
];

pub use vanspr_inertial::ImuSample;

/// The IMU stream of a log with its sensor description.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuStream {
    /// `imu0/sensor.yaml`.
    pub sensor: ImuSensor,
    /// Samples after the handoff, strictly increasing in time.
    pub samples: Vec<ImuSample>,
    /// Intervals longer than 1.5 nominal periods: (start, end) in ns.
    pub gaps: Vec<(i64, i64)>,
}

/// One entry of `cam0/data.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRef {
    /// Time stamp of the frame (before any time-offset correction).
    pub t_ns: i64,
    /// File name under `cam0/data/`.
    pub filename: String,
}

/// The camera stream: sensor plus frame index (frames are read on demand).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraStream {
    /// `cam0/sensor.yaml`.
    pub sensor: CameraSensor,
    /// Frames in time order.
    pub frames: Vec<FrameRef>,
    /// Observations of known points, from `cam0/landmarks.csv` when present.
    pub landmarks: Option<Vec<LandmarkObservation>>,
    /// Their stated accuracy, from `cam0/landmarks.yaml` when present.
    pub landmark_accuracy: Option<crate::LandmarkAccuracy>,
}

/// A known world point observed at a (distorted) pixel in a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkObservation {
    /// The frame's time stamp.
    pub t_ns: i64,
    /// Point identifier, stable across frames.
    pub id: u64,
    /// The point's latitude, degrees (as the world model gives it).
    pub lat_deg: f64,
    /// The point's longitude, degrees.
    pub lon_deg: f64,
    /// The point's WGS-84 ellipsoidal height, metres.
    pub h_m: f64,
    /// Measured pixel column (OpenCV convention).
    pub u_px: f64,
    /// Measured pixel row.
    pub v_px: f64,
}

/// A reference pose of the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthSample {
    /// Time.
    pub t_ns: i64,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// WGS-84 ellipsoidal height, metres.
    pub h_m: f64,
    /// Velocity, north east down, m/s.
    pub v_ned_mps: Vector3<f64>,
    /// Roll, pitch, yaw, degrees.
    pub rpy_deg: Vector3<f64>,
}

/// The true sensor biases at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuErrorSample {
    /// Time.
    pub t_ns: i64,
    /// Gyro bias, rad/s.
    pub bg_radps: Vector3<f64>,
    /// Accelerometer bias, m/s^2.
    pub ba_mps2: Vector3<f64>,
}

/// Reference data, never read by the filter.
#[derive(Clone, Debug, PartialEq)]
pub struct Truth {
    /// `truth/tspi.csv`.
    pub tspi: Vec<TruthSample>,
    /// `truth/imu_errors.csv`, when present.
    pub imu_errors: Option<Vec<ImuErrorSample>>,
    /// `truth/calibration.toml`, when present.
    pub calibration: Option<TruthCalibration>,
}

/// `truth/calibration.toml` (VANSPR extension): the true values of the states a log's files
/// have no column for, so that every filter state can be scored.
///
/// # Units
/// As the field names say; rotations are rotation vectors in the body frame with
/// R_true = Exp(r) R_nominal.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthCalibration {
    /// The true mean camera-IMU time shift (Kalibr's sign: t_imu = t_cam + shift).
    pub timeshift_cam_imu_s: Option<f64>,
    /// The true camera mount correction to `T_BS`'s rotation, degrees.
    pub camera_mount_rotation_deg: Option<[f64; 3]>,
    /// The true horizontal shift of the landmark map, north and east, metres (true = map + shift).
    pub map_shift_ne_m: Option<[f64; 2]>,
    /// The terrain bias of the world the frames were rendered from (truth = map + bias, up
    /// positive), metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dem_bias_m: Option<f64>,
    /// The true IMU scale-factor errors (ratios), gyro then accelerometer, sensor axes.
    pub gyro_scale_factor: Option<[f64; 3]>,
    /// See `gyro_scale_factor`.
    pub accel_scale_factor: Option<[f64; 3]>,
}

/// Read `imu0/data.csv` against the handoff time. Rows at or before the handoff are skipped
/// (the first kept row's interval is clipped to begin at the handoff); a repeated row is
/// dropped; gaps are recorded. Problems that do not stop the run go to `problems`.
pub(crate) fn read_imu(
    path: &Path,
    sensor: ImuSensor,
    handoff_ns: i64,
    problems: &mut Vec<Problem>,
) -> Result<ImuStream, Error> {
    let nominal_ns = 1e9 / sensor.rate_hz;
    let mut samples: Vec<ImuSample> = Vec::new();
    let mut gaps = Vec::new();
    let mut previous: Option<(i64, Vector3<f64>, Vector3<f64>)> = None;
    let mut skipped_before_handoff = 0usize;
    read_rows(path, &IMU_COLUMNS, |row| {
        let t_ns = row.ns(0)?;
        let (w_radps, f_mps2) = (row.vec3(1)?, row.vec3(4)?);
        if let Some((t_prev, w_prev, f_prev)) = previous {
            if t_ns < t_prev {
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!("timestamp goes backwards ({t_ns} ns after {t_prev} ns)"),
                ));
            }
            if t_ns == t_prev {
                if (w_radps, f_mps2) == (w_prev, f_prev) {
                    problems.push(Problem::at(row.path, row.line, "duplicate row dropped"));
                    return Ok(());
                }
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!("timestamp {t_ns} repeats with different data"),
                ));
            }
        }
        previous = Some((t_ns, w_radps, f_mps2));
        if t_ns <= handoff_ns {
            skipped_before_handoff += 1;
            return Ok(());
        }
        let interval_start_ns = samples.last().map_or(handoff_ns, |s| s.t_ns);
        if (t_ns - interval_start_ns) as f64 > 1.5 * nominal_ns {
            gaps.push((interval_start_ns, t_ns));
            let msg = format!(
                "gap of {:.1} ms before this sample (nominal {:.1} ms); the row is taken as the mean over the whole gap",
                (t_ns - interval_start_ns) as f64 * 1e-6,
                nominal_ns * 1e-6
            );
            problems.push(Problem::at(row.path, row.line, msg));
        }
        samples.push(ImuSample {
            t_ns,
            interval_start_ns,
            w_radps,
            f_mps2,
        });
        Ok(())
    })?;
    if skipped_before_handoff > 0 {
        let msg = format!("{skipped_before_handoff} rows at or before the handoff time ({handoff_ns} ns) were skipped");
        problems.push(Problem::file(path, msg));
    }
    if samples.is_empty() {
        return Err(Error::new(
            ErrorKind::Invalid,
            path,
            None,
            format!("no IMU samples after the handoff time {handoff_ns} ns"),
        ));
    }
    Ok(ImuStream {
        sensor,
        samples,
        gaps,
    })
}

pub(crate) fn write_imu(path: &Path, samples: &[ImuSample]) -> Result<(), Error> {
    write_csv(
        path,
        &IMU_COLUMNS,
        samples
            .iter()
            .map(|s| two_vectors_row(s.t_ns, &s.w_radps, &s.f_mps2)),
    )
}

/// Read `cam0/data.csv`. A repeated row is dropped; a repeated stamp with another file, or a
/// stamp that goes backwards, is an error; a listed file that does not exist is a problem (the
/// runtime treats it as a dropped frame), except in a landmark-only log (`landmarks_only`:
/// `landmarks.csv` is present and no listed image exists), where frames are just stamps.
pub(crate) fn read_frames(
    path: &Path,
    landmarks_only_allowed: bool,
    problems: &mut Vec<Problem>,
) -> Result<Vec<FrameRef>, Error> {
    let data_dir = path.with_file_name("data");
    let mut frames: Vec<FrameRef> = Vec::new();
    let mut missing = Vec::new();
    read_rows(path, &FRAME_COLUMNS, |row| {
        let frame = FrameRef {
            t_ns: row.ns(0)?,
            filename: row.text(1)?,
        };
        if let Some(last) = frames.last() {
            if frame.t_ns < last.t_ns {
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!(
                        "timestamp goes backwards ({} ns after {} ns)",
                        frame.t_ns, last.t_ns
                    ),
                ));
            }
            if frame.t_ns == last.t_ns {
                if frame == *last {
                    problems.push(Problem::at(row.path, row.line, "duplicate row dropped"));
                    return Ok(());
                }
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!("timestamp {} repeats with another file", frame.t_ns),
                ));
            }
        }
        if !data_dir.join(&frame.filename).is_file() {
            missing.push(frame.filename.clone());
        }
        frames.push(frame);
        Ok(())
    })?;
    let landmarks_only = landmarks_only_allowed && missing.len() == frames.len();
    if !missing.is_empty() && !landmarks_only {
        let msg = format!(
            "{} listed frames are missing from {} (first: {}); they count as dropped frames",
            missing.len(),
            data_dir.display(),
            missing[0]
        );
        problems.push(Problem::file(path, msg));
    }
    Ok(frames)
}

pub(crate) fn write_frames(path: &Path, frames: &[FrameRef]) -> Result<(), Error> {
    write_csv(
        path,
        &FRAME_COLUMNS,
        frames
            .iter()
            .map(|fr| format!("{},{}", fr.t_ns, fr.filename)),
    )
}

/// Read `cam0/landmarks.csv`: stamps may repeat (many points per frame) but not go backwards.
pub(crate) fn read_landmarks(path: &Path) -> Result<Vec<LandmarkObservation>, Error> {
    let mut observations: Vec<LandmarkObservation> = Vec::new();
    read_rows(path, &LANDMARK_COLUMNS, |row| {
        let id = row
            .text(1)?
            .parse::<u64>()
            .map_err(|_| row.error(ErrorKind::Parse, "field `id`: not a non-negative integer"))?;
        let obs = LandmarkObservation {
            t_ns: row.ns(0)?,
            id,
            lat_deg: row.f64(2)?,
            lon_deg: row.f64(3)?,
            h_m: row.f64(4)?,
            u_px: row.f64(5)?,
            v_px: row.f64(6)?,
        };
        if let Some(last) = observations.last() {
            if obs.t_ns < last.t_ns {
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!(
                        "timestamp goes backwards ({} ns after {} ns)",
                        obs.t_ns, last.t_ns
                    ),
                ));
            }
        }
        observations.push(obs);
        Ok(())
    })?;
    Ok(observations)
}

pub(crate) fn write_landmarks(
    path: &Path,
    observations: &[LandmarkObservation],
) -> Result<(), Error> {
    let rows = observations.iter().map(|o| {
        format!(
            "{},{},{},{},{},{},{}",
            o.t_ns,
            o.id,
            f(o.lat_deg),
            f(o.lon_deg),
            f(o.h_m),
            f(o.u_px),
            f(o.v_px)
        )
    });
    write_csv(path, &LANDMARK_COLUMNS, rows)
}

/// Read a strictly increasing time series with the given columns.
fn read_series<T>(
    path: &Path,
    columns: &[&str],
    parse: impl Fn(&crate::csvio::Row<'_>, i64) -> Result<T, Error>,
) -> Result<Vec<T>, Error> {
    let mut out = Vec::new();
    let mut last_t: Option<i64> = None;
    read_rows(path, columns, |row| {
        let t_ns = row.ns(0)?;
        if let Some(prev) = last_t.filter(|prev| t_ns <= *prev) {
            return Err(row.error(
                ErrorKind::Timestamp,
                format!("timestamp must increase ({t_ns} ns after {prev} ns)"),
            ));
        }
        last_t = Some(t_ns);
        out.push(parse(&row, t_ns)?);
        Ok(())
    })?;
    Ok(out)
}

pub(crate) fn read_tspi(path: &Path) -> Result<Vec<TruthSample>, Error> {
    read_series(path, &TSPI_COLUMNS, |row, t_ns| {
        Ok(TruthSample {
            t_ns,
            lat_deg: row.f64(1)?,
            lon_deg: row.f64(2)?,
            h_m: row.f64(3)?,
            v_ned_mps: row.vec3(4)?,
            rpy_deg: row.vec3(7)?,
        })
    })
}

/// The fields of a `tspi.csv` row after its timestamp (shared with `nav.csv`).
pub(crate) fn tspi_fields(s: &TruthSample) -> String {
    let (v, r) = (s.v_ned_mps, s.rpy_deg);
    [s.lat_deg, s.lon_deg, s.h_m, v.x, v.y, v.z, r.x, r.y, r.z]
        .map(f)
        .join(",")
}

pub(crate) fn write_tspi(path: &Path, samples: &[TruthSample]) -> Result<(), Error> {
    write_csv(
        path,
        &TSPI_COLUMNS,
        samples
            .iter()
            .map(|s| format!("{},{}", s.t_ns, tspi_fields(s))),
    )
}

pub(crate) fn read_imu_errors(path: &Path) -> Result<Vec<ImuErrorSample>, Error> {
    read_series(path, &IMU_ERROR_COLUMNS, |row, t_ns| {
        Ok(ImuErrorSample {
            t_ns,
            bg_radps: row.vec3(1)?,
            ba_mps2: row.vec3(4)?,
        })
    })
}

pub(crate) fn write_imu_errors(path: &Path, samples: &[ImuErrorSample]) -> Result<(), Error> {
    write_csv(
        path,
        &IMU_ERROR_COLUMNS,
        samples
            .iter()
            .map(|s| two_vectors_row(s.t_ns, &s.bg_radps, &s.ba_mps2)),
    )
}

/// `t,a_x,a_y,a_z,b_x,b_y,b_z`: the row shape of the IMU and IMU-error files.
fn two_vectors_row(t_ns: i64, a: &Vector3<f64>, b: &Vector3<f64>) -> String {
    format!(
        "{t_ns},{}",
        a.iter()
            .chain(b.iter())
            .map(|v| f(*v))
            .collect::<Vec<_>>()
            .join(",")
    )
}

impl Truth {
    /// The reference pose at `t_ns`, linearly interpolated between samples (angles along the
    /// shorter way round); None outside the reference's span.
    pub fn at(&self, t_ns: i64) -> Option<TruthSample> {
        let i = self.tspi.partition_point(|s| s.t_ns <= t_ns);
        let before = self.tspi.get(i.checked_sub(1)?)?;
        if before.t_ns == t_ns {
            return Some(*before);
        }
        let after = self.tspi.get(i)?;
        let w = (t_ns - before.t_ns) as f64 / (after.t_ns - before.t_ns) as f64;
        let lerp = |a: f64, b: f64| a + (b - a) * w;
        let angle = |a: f64, b: f64| a + ((b - a + 540.0).rem_euclid(360.0) - 180.0) * w;
        Some(TruthSample {
            t_ns,
            lat_deg: lerp(before.lat_deg, after.lat_deg),
            lon_deg: lerp(before.lon_deg, after.lon_deg),
            h_m: lerp(before.h_m, after.h_m),
            v_ned_mps: before.v_ned_mps.lerp(&after.v_ned_mps, w),
            rpy_deg: Vector3::new(
                angle(before.rpy_deg.x, after.rpy_deg.x),
                lerp(before.rpy_deg.y, after.rpy_deg.y),
                angle(before.rpy_deg.z, after.rpy_deg.z),
            ),
        })
    }

    /// The true sensor biases in force at `t_ns`: those of the first IMU row ending at or
    /// after it.
    pub fn imu_errors_at(&self, t_ns: i64) -> Option<ImuErrorSample> {
        let errors = self.imu_errors.as_ref()?;
        errors
            .get(errors.partition_point(|e| e.t_ns < t_ns))
            .copied()
    }
}

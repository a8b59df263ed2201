//! The time series of a log: IMU samples, frames, landmark observations and truth.

use std::path::Path;

use nalgebra::Vector3;

use crate::csvio::{f, parse_rows, write_csv};
use crate::error::{Error, ErrorKind};
use crate::problem::Problem;
use crate::sensors::{CameraSensor, ImuSensor};
use crate::{LandmarkAccuracy, LandmarkObservation};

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

pub(crate) const MAP_VERTICAL_COLUMNS: [&str; 2] = ["#timestamp [ns]", "map_vertical [m]"];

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
    pub landmark_accuracy: Option<LandmarkAccuracy>,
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

/// The landmark map's true vertical offset at a frame (VANSPR extension): how far the map
/// stands above the truth, averaged over the frame's points (true = map + this, down), which is
/// the filter's `map_vertical` state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapVerticalSample {
    /// The frame's stamp.
    pub t_ns: i64,
    /// Map height minus true height, metres.
    pub down_m: f64,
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
    /// `truth/map_vertical.csv`, when present.
    pub map_vertical: Option<Vec<MapVerticalSample>>,
    /// `truth/baro_bias.csv`, when present.
    pub baro_bias: Option<Vec<crate::baro::BaroBiasSample>>,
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
    /// The barometer's true scale error (a ratio: its height changes over the true ones, less
    /// one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baro_scale: Option<f64>,
}

fn read_file(path: &Path) -> Result<Vec<u8>, Error> {
    vanspr_files::read_regular(path).map_err(|e| Error::io(path, e))
}

/// The longest interval one IMU row may be taken to span. A row after a longer silence is a
/// clock jump or a restarted recorder, not a sample: the mean of its rate over seconds means
/// nothing, so the stream is cut there.
pub const MAX_BRIDGED_GAP_S: f64 = 1.0;

/// How far the median interval between IMU stamps may stray from `rate_hz`'s period before the
/// stamps are taken to be in another unit or the rate to be misstated.
const RATE_TOLERANCE: f64 = 0.25;

/// How many out-of-range rows are reported one by one before the rest are only counted.
const ROWS_REPORTED: usize = 5;

/// Read `imu0/data.csv` against the handoff time. Rows at or before the handoff are skipped
/// (the first kept row's interval is clipped to begin at the handoff); a repeated row is
/// dropped; gaps are recorded. A row beyond the sensor's range is dropped (its interval joins
/// the next row's gap); the stream is cut at a silence longer than [`MAX_BRIDGED_GAP_S`]; and
/// stamps whose spacing contradicts `rate_hz` are an error. Problems that do not stop the run
/// go to `problems`.
pub(crate) fn read_imu(
    path: &Path,
    sensor: ImuSensor,
    handoff_ns: i64,
    problems: &mut Vec<Problem>,
) -> Result<ImuStream, Error> {
    parse_imu(path, &read_file(path)?, sensor, handoff_ns, problems)
}

/// [`read_imu`] on the bytes of an `imu0/data.csv` read from `path` (named in errors).
pub fn parse_imu(
    path: &Path,
    bytes: &[u8],
    sensor: ImuSensor,
    handoff_ns: i64,
    problems: &mut Vec<Problem>,
) -> Result<ImuStream, Error> {
    let mut rows = ImuRows::new(&sensor, handoff_ns, problems);
    let unterminated = parse_rows(path, bytes, &IMU_COLUMNS, |row| rows.take(&row))?;
    rows.finish(path, unterminated, sensor)
}

/// The IMU rows as they are read: what is kept, and what was dropped, skipped or cut.
struct ImuRows<'p> {
    nominal_ns: f64,
    gyro_range: f64,
    accel_range: f64,
    handoff_ns: i64,
    problems: &'p mut Vec<Problem>,
    samples: Vec<ImuSample>,
    gaps: Vec<(i64, i64)>,
    previous: Option<(i64, Vector3<f64>, Vector3<f64>)>,
    skipped_before_handoff: usize,
    out_of_range: usize,
    /// The line of the first row after a jump too long to bridge, and the rows from it on.
    cut: Option<(u64, usize)>,
}

impl<'p> ImuRows<'p> {
    fn new(sensor: &ImuSensor, handoff_ns: i64, problems: &'p mut Vec<Problem>) -> Self {
        Self {
            nominal_ns: 1e9 / sensor.rate_hz,
            gyro_range: sensor.gyroscope_range(),
            accel_range: sensor.accelerometer_range(),
            handoff_ns,
            problems,
            samples: Vec::new(),
            gaps: Vec::new(),
            previous: None,
            skipped_before_handoff: 0,
            out_of_range: 0,
            cut: None,
        }
    }

    fn take(&mut self, row: &crate::csvio::Row<'_>) -> Result<(), Error> {
        if let Some((_, after)) = self.cut.as_mut() {
            *after += 1;
            return Ok(());
        }
        let t_ns = row.ns(0)?;
        let (w_radps, f_mps2) = (row.vec3(1)?, row.vec3(4)?);
        if let Some((t_prev, w_prev, f_prev)) = self.previous {
            if t_ns < t_prev {
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!("timestamp goes backwards ({t_ns} ns after {t_prev} ns)"),
                ));
            }
            if t_ns == t_prev {
                if (w_radps, f_mps2) == (w_prev, f_prev) {
                    self.problems
                        .push(Problem::at(row.path, row.line, "duplicate row dropped"));
                    return Ok(());
                }
                return Err(row.error(
                    ErrorKind::Timestamp,
                    format!("timestamp {t_ns} repeats with different data"),
                ));
            }
        }
        self.previous = Some((t_ns, w_radps, f_mps2));
        if t_ns <= self.handoff_ns {
            self.skipped_before_handoff += 1;
            return Ok(());
        }
        if let Some(message) = beyond_range(&w_radps, &f_mps2, self.gyro_range, self.accel_range) {
            self.out_of_range += 1;
            if self.out_of_range <= ROWS_REPORTED {
                let msg = format!(
                    "{message}: the row is dropped and its interval joins the next row's gap"
                );
                self.problems.push(Problem::at(row.path, row.line, msg));
            }
            return Ok(());
        }
        let interval_start_ns = self.samples.last().map_or(self.handoff_ns, |s| s.t_ns);
        let interval_ns = t_ns.saturating_sub(interval_start_ns) as f64;
        if interval_ns > MAX_BRIDGED_GAP_S * 1e9 {
            self.cut = Some((row.line, 1));
            return Ok(());
        }
        if interval_ns > 1.5 * self.nominal_ns {
            self.gaps.push((interval_start_ns, t_ns));
            let msg = format!(
                "gap of {:.1} ms before this sample (nominal {:.1} ms); the row is taken as the mean over the whole gap",
                interval_ns * 1e-6,
                self.nominal_ns * 1e-6
            );
            self.problems.push(Problem::at(row.path, row.line, msg));
        }
        self.samples.push(ImuSample {
            t_ns,
            interval_start_ns,
            w_radps,
            f_mps2,
        });
        Ok(())
    }

    /// The stream of the kept samples and gaps, with the problems of the whole file reported
    /// and the stamps' spacing checked against `sensor`'s rate.
    fn finish(
        self,
        path: &Path,
        unterminated: Option<u64>,
        sensor: ImuSensor,
    ) -> Result<ImuStream, Error> {
        let handoff_ns = self.handoff_ns;
        if let Some(line) = unterminated {
            self.problems
                .push(crate::csvio::unterminated_problem(path, line));
        }
        if self.out_of_range > ROWS_REPORTED {
            let msg = format!(
                "{} rows in all were beyond the sensor's range and dropped",
                self.out_of_range
            );
            self.problems.push(Problem::file(path, msg));
        }
        if self.skipped_before_handoff > 0 {
            let msg = format!(
                "{} rows at or before the handoff time ({handoff_ns} ns) were skipped",
                self.skipped_before_handoff
            );
            self.problems.push(Problem::file(path, msg));
        }
        let Some(last) = self.samples.last() else {
            let why = match self.cut {
                Some((line, _)) => {
                    format!(" (line {line} comes more than {MAX_BRIDGED_GAP_S} s after it)")
                }
                None => String::new(),
            };
            return Err(Error::new(
                ErrorKind::Invalid,
                path,
                None,
                format!("no IMU samples after the handoff time {handoff_ns} ns{why}"),
            ));
        };
        if let Some((line, rows)) = self.cut {
            let msg = format!(
                "the stamps jump by more than {MAX_BRIDGED_GAP_S} s after {} ns (a clock jump or a restarted recorder, too long to bridge): the stream ends there, and these {rows} rows are not used",
                last.t_ns
            );
            self.problems.push(Problem::at(path, line, msg));
        }
        check_rate(path, &self.samples, sensor.rate_hz)?;
        Ok(ImuStream {
            sensor,
            samples: self.samples,
            gaps: self.gaps,
        })
    }
}

/// Why a row's rates or specific forces cannot be a measurement of this sensor, if they cannot.
fn beyond_range(
    w_radps: &Vector3<f64>,
    f_mps2: &Vector3<f64>,
    gyro_range_radps: f64,
    accel_range_mps2: f64,
) -> Option<String> {
    let axes = ["x", "y", "z"];
    if let Some(i) = (0..3).find(|i| w_radps[*i].abs() > gyro_range_radps) {
        return Some(format!(
            "w_RS_S_{} = {} rad/s is beyond the gyroscope's range of {gyro_range_radps} rad/s",
            axes[i], w_radps[i]
        ));
    }
    (0..3)
        .find(|i| f_mps2[*i].abs() > accel_range_mps2)
        .map(|i| {
            format!(
            "a_RS_S_{} = {} m/s^2 is beyond the accelerometer's range of {accel_range_mps2} m/s^2",
            axes[i], f_mps2[i]
        )
        })
}

/// The median interval between consecutive `stamps`, ns; None with fewer than `least`
/// intervals, too few to say.
pub(crate) fn median_interval_ns(stamps: impl Iterator<Item = i64>, least: usize) -> Option<f64> {
    let stamps: Vec<i64> = stamps.collect();
    let mut intervals: Vec<i64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if intervals.len() < least {
        return None;
    }
    let middle = intervals.len() / 2;
    Some(*intervals.select_nth_unstable(middle).1 as f64)
}

/// The median interval between stamps against the period `rate_hz` states: stamps in
/// microseconds read as a 100,000 Hz stream, and every rate-dependent step (noise, gaps,
/// propagation) would then be wrong by that factor.
fn check_rate(path: &Path, samples: &[ImuSample], rate_hz: f64) -> Result<(), Error> {
    let Some(median_ns) = median_interval_ns(samples.iter().map(|s| s.t_ns), 10) else {
        return Ok(());
    };
    let ratio = median_ns * rate_hz / 1e9;
    if (ratio - 1.0).abs() <= RATE_TOLERANCE {
        return Ok(());
    }
    let unit = [
        (1e-3, "microseconds"),
        (1e-6, "milliseconds"),
        (1e-9, "seconds"),
    ]
    .into_iter()
    .find(|(factor, _)| (ratio / factor - 1.0).abs() <= RATE_TOLERANCE)
    .map(|(_, unit)| format!("; the stamps look like {unit}, and the format's are nanoseconds"))
    .unwrap_or_default();
    Err(Error::new(
        ErrorKind::Invalid,
        path,
        None,
        format!(
            "the stamps are {median_ns} ns apart (median), a rate of {:.6} Hz, but imu0/sensor.yaml states rate_hz {rate_hz}{unit}",
            1e9 / median_ns
        ),
    ))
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
    parse_frames(path, &read_file(path)?, landmarks_only_allowed, problems)
}

/// Whether `name` is one plain file name (a single normal path component).
pub fn is_plain_file_name(name: &str) -> bool {
    let mut parts = Path::new(name).components();
    matches!(
        (parts.next(), parts.next()),
        (Some(std::path::Component::Normal(_)), None)
    )
}

/// [`read_frames`] on the bytes of a `cam0/data.csv` read from `path` (named in errors; the
/// frames are looked for beside it).
pub fn parse_frames(
    path: &Path,
    bytes: &[u8],
    landmarks_only_allowed: bool,
    problems: &mut Vec<Problem>,
) -> Result<Vec<FrameRef>, Error> {
    let data_dir = path.with_file_name("data");
    let mut frames: Vec<FrameRef> = Vec::new();
    let mut missing = Vec::new();
    let mut special = Vec::new();
    let unterminated = parse_rows(path, bytes, &FRAME_COLUMNS, |row| {
        let frame = FrameRef {
            t_ns: row.ns(0)?,
            filename: row.text(1)?,
        };
        // A frame is read from cam0/data/ and nowhere else: a listed absolute path, or one
        // that climbs out with `..`, would be opened and decoded from outside the log.
        if !is_plain_file_name(&frame.filename) {
            return Err(row.error(
                ErrorKind::Invalid,
                format!(
                    "frame file {} is not a file name inside cam0/data/ (no folders, no '..', not absolute)",
                    crate::problem::quoted(&frame.filename)
                ),
            ));
        }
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
        let file = data_dir.join(&frame.filename);
        if file.exists() && !file.is_file() {
            // A FIFO would block its reader, a link to /dev/zero never end.
            let what = vanspr_files::require_regular(&file)
                .err()
                .map_or_else(|| "not a regular file".to_string(), |e| e.to_string());
            special.push(format!("{}: {what}", frame.filename));
        } else if !file.is_file() {
            missing.push(frame.filename.clone());
        }
        frames.push(frame);
        Ok(())
    })?;
    if let Some(line) = unterminated {
        problems.push(crate::csvio::unterminated_problem(path, line));
    }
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
    if let Some(first) = special.first() {
        let msg = format!(
            "{} listed frames are not regular files (first: {first}); they are never opened and count as dropped frames",
            special.len()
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
pub(crate) fn read_landmarks(
    path: &Path,
    problems: &mut Vec<Problem>,
) -> Result<Vec<LandmarkObservation>, Error> {
    parse_landmarks(path, &read_file(path)?, problems)
}

/// [`read_landmarks`] on the bytes of a `cam0/landmarks.csv` read from `path`.
pub fn parse_landmarks(
    path: &Path,
    bytes: &[u8],
    problems: &mut Vec<Problem>,
) -> Result<Vec<LandmarkObservation>, Error> {
    let mut observations: Vec<LandmarkObservation> = Vec::new();
    let unterminated = parse_rows(path, bytes, &LANDMARK_COLUMNS, |row| {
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
    if let Some(line) = unterminated {
        problems.push(crate::csvio::unterminated_problem(path, line));
    }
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
pub(crate) fn parse_series<T>(
    path: &Path,
    bytes: &[u8],
    columns: &[&str],
    problems: &mut Vec<Problem>,
    parse: impl Fn(&crate::csvio::Row<'_>, i64) -> Result<T, Error>,
) -> Result<Vec<T>, Error> {
    let mut out = Vec::new();
    let mut last_t: Option<i64> = None;
    let unterminated = parse_rows(path, bytes, columns, |row| {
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
    if let Some(line) = unterminated {
        problems.push(crate::csvio::unterminated_problem(path, line));
    }
    Ok(out)
}

pub(crate) fn read_tspi(
    path: &Path,
    problems: &mut Vec<Problem>,
) -> Result<Vec<TruthSample>, Error> {
    parse_tspi(path, &read_file(path)?, problems)
}

/// [`read_tspi`] on the bytes of a `truth/tspi.csv` read from `path`.
pub fn parse_tspi(
    path: &Path,
    bytes: &[u8],
    problems: &mut Vec<Problem>,
) -> Result<Vec<TruthSample>, Error> {
    parse_series(path, bytes, &TSPI_COLUMNS, problems, |row, t_ns| {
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

pub(crate) fn read_imu_errors(
    path: &Path,
    problems: &mut Vec<Problem>,
) -> Result<Vec<ImuErrorSample>, Error> {
    parse_series(
        path,
        &read_file(path)?,
        &IMU_ERROR_COLUMNS,
        problems,
        |row, t_ns| {
            Ok(ImuErrorSample {
                t_ns,
                bg_radps: row.vec3(1)?,
                ba_mps2: row.vec3(4)?,
            })
        },
    )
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

pub(crate) fn read_map_vertical(
    path: &Path,
    problems: &mut Vec<Problem>,
) -> Result<Vec<MapVerticalSample>, Error> {
    parse_series(
        path,
        &read_file(path)?,
        &MAP_VERTICAL_COLUMNS,
        problems,
        |row, t_ns| {
            Ok(MapVerticalSample {
                t_ns,
                down_m: row.f64(1)?,
            })
        },
    )
}

pub(crate) fn write_map_vertical(path: &Path, samples: &[MapVerticalSample]) -> Result<(), Error> {
    write_csv(
        path,
        &MAP_VERTICAL_COLUMNS,
        samples
            .iter()
            .map(|s| format!("{},{}", s.t_ns, f(s.down_m))),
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

    /// The barometer's true bias at the last sample at or before `t_ns`.
    pub fn baro_bias_at(&self, t_ns: i64) -> Option<f64> {
        let samples = self.baro_bias.as_ref()?;
        samples
            .get(samples.partition_point(|s| s.t_ns <= t_ns).checked_sub(1)?)
            .map(|s| s.bias_m)
    }

    /// The map's true vertical offset at the last frame stamped at or before `t_ns`.
    pub fn map_vertical_at(&self, t_ns: i64) -> Option<MapVerticalSample> {
        let samples = self.map_vertical.as_ref()?;
        samples
            .get(samples.partition_point(|s| s.t_ns <= t_ns).checked_sub(1)?)
            .copied()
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

//! `imu0/sensor.yaml` and `cam0/sensor.yaml` in the EuRoC / Kalibr form.

use std::path::Path;

use nalgebra::Matrix4;
use serde::Deserialize;

use crate::bounds;
use crate::error::{Error, ErrorKind};

use vanspr_camera::Camera;
use vanspr_inertial::ImuErrorModel;
pub use vanspr_inertial::RigidTransform;
use vanspr_updater::LandmarkAccuracy;

/// `T_BS` as EuRoC writes it.
fn t_bs_yaml(t: RigidTransform) -> String {
    let m = t.to_matrix();
    let rows: Vec<String> = (0..4)
        .map(|r| {
            (0..4)
                .map(|c| crate::csvio::f(m[(r, c)]))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    format!(
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n",
        rows.join(",\n         ")
    )
}

/// EuRoC writes `T_BS` as `{cols, rows, data}`; Kalibr-style files write a list of rows.
#[derive(Deserialize)]
#[serde(untagged)]
enum RawTransform {
    Euroc {
        cols: usize,
        rows: usize,
        data: Vec<f64>,
    },
    Rows(Vec<Vec<f64>>),
}

impl RawTransform {
    fn into_transform(self) -> Result<RigidTransform, String> {
        let data: Vec<f64> = match self {
            RawTransform::Euroc {
                cols: 4,
                rows: 4,
                data,
            } if data.len() == 16 => data,
            RawTransform::Euroc { cols, rows, data } => {
                return Err(format!(
                    "T_BS must be 4x4 with 16 values, got {rows}x{cols} with {}",
                    data.len()
                ))
            }
            RawTransform::Rows(rows) if rows.len() == 4 && rows.iter().all(|r| r.len() == 4) => {
                rows.concat()
            }
            RawTransform::Rows(_) => return Err("T_BS must be a list of 4 rows of 4 values".into()),
        };
        RigidTransform::from_matrix(&Matrix4::from_row_slice(&data)).map_err(|e| e.to_string())
    }
}

/// `imu0/sensor.yaml`: the IMU's rate, mounting and noise model.
///
/// # Units
/// As the spec: noise densities per sqrt(Hz), biases in rad/s and m/s^2, times in seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuSensor {
    /// Nominal sample rate.
    pub rate_hz: f64,
    /// Mounting of the IMU in the body frame.
    pub t_bs: RigidTransform,
    /// Gyro white noise (angle random walk), rad/s/sqrt(Hz).
    pub gyroscope_noise_density: f64,
    /// Gyro bias random walk, rad/s^2/sqrt(Hz).
    pub gyroscope_random_walk: f64,
    /// Accelerometer white noise (velocity random walk), m/s^2/sqrt(Hz).
    pub accelerometer_noise_density: f64,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub accelerometer_random_walk: f64,
    /// Gauss-Markov gyro bias sigma, rad/s (absent in plain EuRoC files).
    pub gyroscope_bias_sigma: Option<f64>,
    /// Gauss-Markov gyro bias time constant, s.
    pub gyroscope_bias_tau: Option<f64>,
    /// Gauss-Markov accelerometer bias sigma, m/s^2.
    pub accelerometer_bias_sigma: Option<f64>,
    /// Gauss-Markov accelerometer bias time constant, s.
    pub accelerometer_bias_tau: Option<f64>,
    /// Gyro scale-factor sigma, ppm.
    pub gyroscope_scale_factor_ppm: Option<f64>,
    /// Accelerometer scale-factor sigma, ppm.
    pub accelerometer_scale_factor_ppm: Option<f64>,
    /// The largest rate the gyroscopes measure, rad/s (VANSPR extension; absent: 4,000 deg/s,
    /// above any tactical or consumer IMU's range).
    pub gyroscope_range: Option<f64>,
    /// The largest specific force the accelerometers measure, m/s^2 (VANSPR extension; absent:
    /// 100 g, twice the HG1700's range).
    pub accelerometer_range: Option<f64>,
}

/// The gyroscope range assumed when `sensor.yaml` states none, rad/s (4,000 deg/s).
pub const DEFAULT_GYROSCOPE_RANGE_RADPS: f64 = 4000.0 * std::f64::consts::PI / 180.0;
/// The accelerometer range assumed when `sensor.yaml` states none, m/s^2 (100 g).
pub const DEFAULT_ACCELEROMETER_RANGE_MPS2: f64 = 100.0 * 9.80665;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawImu {
    sensor_type: String,
    /// EuRoC's and Kalibr's keys that say nothing VANSPR uses.
    #[serde(default, rename = "comment")]
    _comment: Option<serde::de::IgnoredAny>,
    #[serde(default, rename = "rostopic")]
    _rostopic: Option<serde::de::IgnoredAny>,
    rate_hz: f64,
    #[serde(rename = "T_BS")]
    t_bs: RawTransform,
    gyroscope_noise_density: f64,
    gyroscope_random_walk: f64,
    accelerometer_noise_density: f64,
    accelerometer_random_walk: f64,
    gyroscope_bias_sigma: Option<f64>,
    gyroscope_bias_tau: Option<f64>,
    accelerometer_bias_sigma: Option<f64>,
    accelerometer_bias_tau: Option<f64>,
    gyroscope_scale_factor_ppm: Option<f64>,
    accelerometer_scale_factor_ppm: Option<f64>,
    gyroscope_range: Option<f64>,
    accelerometer_range: Option<f64>,
}

impl ImuSensor {
    /// The largest plausible gyro reading, rad/s: the stated range or the default.
    pub fn gyroscope_range(&self) -> f64 {
        self.gyroscope_range
            .unwrap_or(DEFAULT_GYROSCOPE_RANGE_RADPS)
    }

    /// The largest plausible accelerometer reading, m/s^2: the stated range or the default.
    pub fn accelerometer_range(&self) -> f64 {
        self.accelerometer_range
            .unwrap_or(DEFAULT_ACCELEROMETER_RANGE_MPS2)
    }

    /// The error model this `imu0/sensor.yaml` states. A plain EuRoC file has no Gauss-Markov
    /// terms: its biases are then random walks (tau infinite) with the sigma they reach in one
    /// hour, and scale factors are taken as calibrated out (sigma 0).
    pub fn error_model(&self) -> ImuErrorModel {
        let sensor = self;
        let one_hour = ImuErrorModel::sigma_after_one_hour;
        ImuErrorModel {
            gyro_noise_density: sensor.gyroscope_noise_density,
            accel_noise_density: sensor.accelerometer_noise_density,
            gyro_bias_sigma_radps: sensor
                .gyroscope_bias_sigma
                .unwrap_or(one_hour(sensor.gyroscope_random_walk)),
            gyro_bias_tau_s: sensor.gyroscope_bias_tau.unwrap_or(f64::INFINITY),
            accel_bias_sigma_mps2: sensor
                .accelerometer_bias_sigma
                .unwrap_or(one_hour(sensor.accelerometer_random_walk)),
            accel_bias_tau_s: sensor.accelerometer_bias_tau.unwrap_or(f64::INFINITY),
            gyro_scale_factor_sigma: sensor.gyroscope_scale_factor_ppm.unwrap_or(0.0) * 1e-6,
            accel_scale_factor_sigma: sensor.accelerometer_scale_factor_ppm.unwrap_or(0.0) * 1e-6,
        }
    }

    /// Read and validate an IMU `sensor.yaml`.
    pub fn read(path: &Path) -> Result<Self, Error> {
        Self::parse(path, &read_text(path)?)
    }

    /// Validate the text of an IMU `sensor.yaml` read from `path` (named in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, Error> {
        let raw: RawImu = parse_yaml(path, text)?;
        let invalid = |msg: String| Error::new(ErrorKind::Invalid, path, None, msg);
        if raw.sensor_type != "imu" {
            return Err(invalid(format!(
                "sensor_type is {:?}, expected \"imu\"",
                raw.sensor_type
            )));
        }
        let t_bs = raw.t_bs.into_transform().map_err(invalid)?;
        let sensor = ImuSensor {
            rate_hz: raw.rate_hz,
            t_bs,
            gyroscope_noise_density: raw.gyroscope_noise_density,
            gyroscope_random_walk: raw.gyroscope_random_walk,
            accelerometer_noise_density: raw.accelerometer_noise_density,
            accelerometer_random_walk: raw.accelerometer_random_walk,
            gyroscope_bias_sigma: raw.gyroscope_bias_sigma,
            gyroscope_bias_tau: raw.gyroscope_bias_tau,
            accelerometer_bias_sigma: raw.accelerometer_bias_sigma,
            accelerometer_bias_tau: raw.accelerometer_bias_tau,
            gyroscope_scale_factor_ppm: raw.gyroscope_scale_factor_ppm,
            accelerometer_scale_factor_ppm: raw.accelerometer_scale_factor_ppm,
            gyroscope_range: raw.gyroscope_range,
            accelerometer_range: raw.accelerometer_range,
        };
        let required = [
            ("rate_hz", sensor.rate_hz),
            ("gyroscope_noise_density", sensor.gyroscope_noise_density),
            ("gyroscope_random_walk", sensor.gyroscope_random_walk),
            (
                "accelerometer_noise_density",
                sensor.accelerometer_noise_density,
            ),
            (
                "accelerometer_random_walk",
                sensor.accelerometer_random_walk,
            ),
        ];
        let optional = [
            ("gyroscope_bias_sigma", sensor.gyroscope_bias_sigma),
            ("gyroscope_bias_tau", sensor.gyroscope_bias_tau),
            ("accelerometer_bias_sigma", sensor.accelerometer_bias_sigma),
            ("accelerometer_bias_tau", sensor.accelerometer_bias_tau),
            (
                "gyroscope_scale_factor_ppm",
                sensor.gyroscope_scale_factor_ppm,
            ),
            (
                "accelerometer_scale_factor_ppm",
                sensor.accelerometer_scale_factor_ppm,
            ),
            ("gyroscope_range", sensor.gyroscope_range),
            ("accelerometer_range", sensor.accelerometer_range),
        ];
        let values = required.iter().map(|(n, v)| (*n, Some(*v))).chain(optional);
        for (name, value) in values {
            if let Some(v) = value {
                if !v.is_finite() || v < 0.0 {
                    return Err(invalid(format!(
                        "{name} must be finite and non-negative, got {v}"
                    )));
                }
            }
        }
        if sensor.rate_hz <= 0.0 {
            return Err(invalid("rate_hz must be positive".into()));
        }
        if sensor.accelerometer_range() < bounds::LEAST_ACCELEROMETER_RANGE_MPS2 {
            return Err(invalid(format!(
                "accelerometer_range {} m/s^2 is below gravity ({} m/s^2): such an accelerometer cannot measure a craft at rest, and every row would be clipped",
                sensor.accelerometer_range(),
                bounds::LEAST_ACCELEROMETER_RANGE_MPS2
            )));
        }
        if sensor.gyroscope_range() < bounds::LEAST_GYROSCOPE_RANGE_RADPS {
            return Err(invalid(format!(
                "gyroscope_range {} rad/s is below {} rad/s (10 deg/s): an aircraft turns faster, and its rows would be clipped",
                sensor.gyroscope_range(),
                bounds::LEAST_GYROSCOPE_RANGE_RADPS
            )));
        }
        bounds::lever_arm(&sensor.t_bs).map_err(invalid)?;
        Ok(sensor)
    }

    /// Write the sensor file atomically in EuRoC layout.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        use crate::csvio::f;
        let mut text = format!(
            "sensor_type: imu\nrate_hz: {}\n{}",
            f(self.rate_hz),
            t_bs_yaml(self.t_bs)
        );
        let fields = [
            (
                "gyroscope_noise_density",
                Some(self.gyroscope_noise_density),
            ),
            ("gyroscope_random_walk", Some(self.gyroscope_random_walk)),
            (
                "accelerometer_noise_density",
                Some(self.accelerometer_noise_density),
            ),
            (
                "accelerometer_random_walk",
                Some(self.accelerometer_random_walk),
            ),
            ("gyroscope_bias_sigma", self.gyroscope_bias_sigma),
            ("gyroscope_bias_tau", self.gyroscope_bias_tau),
            ("accelerometer_bias_sigma", self.accelerometer_bias_sigma),
            ("accelerometer_bias_tau", self.accelerometer_bias_tau),
            (
                "gyroscope_scale_factor_ppm",
                self.gyroscope_scale_factor_ppm,
            ),
            (
                "accelerometer_scale_factor_ppm",
                self.accelerometer_scale_factor_ppm,
            ),
            ("gyroscope_range", self.gyroscope_range),
            ("accelerometer_range", self.accelerometer_range),
        ];
        for (name, value) in fields {
            if let Some(v) = value {
                text.push_str(&format!("{name}: {}\n", f(v)));
            }
        }
        crate::write_atomically(path, text.as_bytes())
    }
}

/// `cam0/sensor.yaml`: a pinhole camera with radial-tangential distortion.
///
/// # Units
/// `intrinsics` [fu, fv, cu, cv] in pixels; `timeshift_cam_imu_s` in seconds with Kalibr's
/// sign (t_imu = t_cam + timeshift).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSensor {
    /// Nominal frame rate.
    pub rate_hz: f64,
    /// Image width and height, pixels.
    pub resolution: [u32; 2],
    /// fu, fv, cu, cv.
    pub intrinsics: [f64; 4],
    /// k1 k2 p1 p2 [k3] (radtan, OpenCV order).
    pub distortion_coefficients: Vec<f64>,
    /// Mounting of the camera (OpenCV frame) in the body frame.
    pub t_bs: RigidTransform,
    /// Prior for the frame time-stamp offset, when known.
    pub timeshift_cam_imu_s: Option<f64>,
    /// Standard deviation of each frame's stamp about that offset (VANSPR extension key
    /// `timestamp_jitter_s`), when known.
    pub timestamp_jitter_s: Option<f64>,
    /// The uncertainty of `timeshift_cam_imu`, seconds (VANSPR extension key
    /// `timeshift_cam_imu_sigma_s`, as `vanspr calibrate` writes it); absent: the runtime's
    /// default for a stated or an unknown shift.
    pub timeshift_cam_imu_sigma_s: Option<f64>,
    /// The uncertainty of `T_BS`'s rotation, per body axis, degrees (VANSPR extension key
    /// `T_BS_rotation_sigma_deg`); absent: the runtime's default.
    pub t_bs_rotation_sigma_deg: Option<[f64; 3]>,
}

/// The camera model of `intrinsics` [fu, fv, cu, cv], `resolution` and OpenCV's
/// `distortion_coefficients` k1, k2, p1, p2[, k3] (four or five, checked by the caller).
pub(crate) fn camera_model(intrinsics: [f64; 4], resolution: [u32; 2], distortion: &[f64]) -> Camera {
    let [fu, fv, cu, cv] = intrinsics;
    Camera {
        fu,
        fv,
        cu,
        cv,
        k: [
            distortion[0],
            distortion[1],
            distortion.get(4).copied().unwrap_or(0.0),
        ],
        p: [distortion[2], distortion[3]],
        size: resolution,
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    sensor_type: String,
    /// EuRoC's and Kalibr's keys that say nothing VANSPR uses.
    #[serde(default, rename = "comment")]
    _comment: Option<serde::de::IgnoredAny>,
    #[serde(default, rename = "rostopic")]
    _rostopic: Option<serde::de::IgnoredAny>,
    #[serde(default, rename = "cam_overlaps")]
    _cam_overlaps: Option<serde::de::IgnoredAny>,
    rate_hz: f64,
    resolution: [u32; 2],
    camera_model: String,
    intrinsics: [f64; 4],
    distortion_model: String,
    distortion_coefficients: Vec<f64>,
    #[serde(rename = "T_BS")]
    t_bs: RawTransform,
    timeshift_cam_imu: Option<f64>,
    timestamp_jitter_s: Option<f64>,
    timeshift_cam_imu_sigma_s: Option<f64>,
    #[serde(rename = "T_BS_rotation_sigma_deg")]
    t_bs_rotation_sigma_deg: Option<[f64; 3]>,
}

impl CameraSensor {
    /// The camera model this sensor file describes (its `distortion_coefficients` are
    /// OpenCV's k1, k2, p1, p2[, k3]).
    pub fn camera(&self) -> Camera {
        camera_model(
            self.intrinsics,
            self.resolution,
            &self.distortion_coefficients,
        )
    }

    /// Read and validate a camera `sensor.yaml`.
    pub fn read(path: &Path) -> Result<Self, Error> {
        Self::parse(path, &read_text(path)?)
    }

    /// Validate the text of a camera `sensor.yaml` read from `path` (named in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, Error> {
        let raw: RawCamera = parse_yaml(path, text)?;
        let invalid = |msg: String| Error::new(ErrorKind::Invalid, path, None, msg);
        if raw.sensor_type != "camera" {
            return Err(invalid(format!(
                "sensor_type is {:?}, expected \"camera\"",
                raw.sensor_type
            )));
        }
        if raw.camera_model != "pinhole" || raw.distortion_model != "radtan" {
            return Err(invalid(format!(
                "camera_model {:?} with distortion_model {:?} is not supported; use pinhole with radtan",
                raw.camera_model, raw.distortion_model
            )));
        }
        if !matches!(raw.distortion_coefficients.len(), 4 | 5) {
            return Err(invalid(format!(
                "distortion_coefficients must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3], got {} values",
                raw.distortion_coefficients.len()
            )));
        }
        let [fu, fv, _, _] = raw.intrinsics;
        let all_finite = raw
            .intrinsics
            .iter()
            .chain(&raw.distortion_coefficients)
            .all(|v| v.is_finite());
        if !all_finite
            || fu <= 0.0
            || fv <= 0.0
            || raw.resolution.contains(&0)
            || !(raw.rate_hz.is_finite() && raw.rate_hz > 0.0)
        {
            return Err(invalid(format!(
                "intrinsics, resolution and rate_hz must be finite and positive, got intrinsics {:?}, resolution {:?}, rate_hz {}",
                raw.intrinsics, raw.resolution, raw.rate_hz
            )));
        }
        bounds::principal_point(raw.intrinsics, raw.resolution).map_err(invalid)?;
        bounds::distortion(
            &camera_model(raw.intrinsics, raw.resolution, &raw.distortion_coefficients),
            &raw.distortion_coefficients,
        )
        .map_err(invalid)?;
        if let Some(shift) = raw.timeshift_cam_imu {
            bounds::timeshift(shift).map_err(invalid)?;
        }
        let sigmas = raw
            .timeshift_cam_imu_sigma_s
            .iter()
            .chain(raw.t_bs_rotation_sigma_deg.iter().flatten());
        if let Some(bad) = sigmas.copied().find(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(invalid(format!(
                "timeshift_cam_imu_sigma_s and T_BS_rotation_sigma_deg must be finite and positive, got {bad}"
            )));
        }
        if let Some(bad) = raw
            .t_bs_rotation_sigma_deg
            .iter()
            .flatten()
            .find(|s| **s > bounds::MOST_ANGLE_SIGMA_DEG)
        {
            return Err(invalid(format!(
                "T_BS_rotation_sigma_deg {bad} is over {} deg: an angle's sigma that wide says nothing, and the filter's sigma points would wrap",
                bounds::MOST_ANGLE_SIGMA_DEG
            )));
        }
        if let Some(sigma) = raw
            .timeshift_cam_imu_sigma_s
            .filter(|s| *s > bounds::MOST_TIMESHIFT_S)
        {
            return Err(invalid(format!(
                "timeshift_cam_imu_sigma_s {sigma} s is over {} s: no camera's clock is that far from its IMU's",
                bounds::MOST_TIMESHIFT_S
            )));
        }
        if raw.timeshift_cam_imu_sigma_s.is_some() && raw.timeshift_cam_imu.is_none() {
            return Err(invalid(
                "timeshift_cam_imu_sigma_s is stated without timeshift_cam_imu".into(),
            ));
        }
        let t_bs = raw.t_bs.into_transform().map_err(invalid)?;
        bounds::lever_arm(&t_bs).map_err(invalid)?;
        Ok(CameraSensor {
            timeshift_cam_imu_sigma_s: raw.timeshift_cam_imu_sigma_s,
            t_bs_rotation_sigma_deg: raw.t_bs_rotation_sigma_deg,
            rate_hz: raw.rate_hz,
            resolution: raw.resolution,
            intrinsics: raw.intrinsics,
            distortion_coefficients: raw.distortion_coefficients,
            t_bs,
            timeshift_cam_imu_s: raw.timeshift_cam_imu,
            timestamp_jitter_s: match raw.timestamp_jitter_s {
                Some(j) if !(j.is_finite() && j >= 0.0) => {
                    return Err(invalid(format!(
                        "timestamp_jitter_s must be finite and non-negative, got {j}"
                    )))
                }
                j => j,
            },
        })
    }

    /// Write the sensor file atomically in EuRoC layout.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        use crate::csvio::f;
        let list = |v: &[f64]| v.iter().map(|x| f(*x)).collect::<Vec<_>>().join(", ");
        let mut text = format!(
            "sensor_type: camera\nrate_hz: {}\nresolution: [{}, {}]\ncamera_model: pinhole\nintrinsics: [{}]\ndistortion_model: radtan\ndistortion_coefficients: [{}]\n{}",
            f(self.rate_hz),
            self.resolution[0],
            self.resolution[1],
            list(&self.intrinsics),
            list(&self.distortion_coefficients),
            t_bs_yaml(self.t_bs)
        );
        if let Some(t) = self.timeshift_cam_imu_s {
            text.push_str(&format!("timeshift_cam_imu: {}\n", f(t)));
        }
        if let Some(j) = self.timestamp_jitter_s {
            text.push_str(&format!("timestamp_jitter_s: {}\n", f(j)));
        }
        if let Some(s) = self.timeshift_cam_imu_sigma_s {
            text.push_str(&format!("timeshift_cam_imu_sigma_s: {}\n", f(s)));
        }
        if let Some(s) = self.t_bs_rotation_sigma_deg {
            text.push_str(&format!("T_BS_rotation_sigma_deg: [{}]\n", list(&s)));
        }
        crate::write_atomically(path, text.as_bytes())
    }
}

/// Read and validate `cam0/landmarks.yaml`.
pub fn read_landmark_accuracy(path: &Path) -> Result<LandmarkAccuracy, Error> {
    parse_landmark_accuracy(path, &read_text(path)?)
}

/// Validate the text of a `landmarks.yaml` read from `path` (named in errors).
pub fn parse_landmark_accuracy(path: &Path, text: &str) -> Result<LandmarkAccuracy, Error> {
    let acc: LandmarkAccuracy = parse_yaml(path, text)?;
    let values = [
        acc.pixel_sigma_px,
        acc.horizontal_shift_sigma_m,
        acc.vertical_bias_sigma_m,
        acc.vertical_bias_correlation_m,
        acc.point_sigma_m,
    ];
    if !values.iter().all(|v| v.is_finite() && *v >= 0.0) || acc.pixel_sigma_px <= 0.0 {
        return Err(Error::new(
            ErrorKind::Invalid,
            path,
            None,
            "every accuracy must be finite and non-negative, and pixel_sigma_px positive",
        ));
    }
    Ok(acc)
}

/// Write `landmarks.yaml` atomically.
pub fn write_landmark_accuracy(accuracy: &LandmarkAccuracy, path: &Path) -> Result<(), Error> {
    let text = serde_norway::to_string(accuracy)
        .map_err(|e| Error::new(ErrorKind::Invalid, path, None, e.to_string()))?;
    crate::write_atomically(path, text.as_bytes())
}

/// The most a sensor file holds, bytes: a few kB in practice.
const MOST_YAML_BYTES: u64 = 1 << 20;
/// The deepest a sensor file nests its brackets (`T_BS` as rows nests two).
const MOST_YAML_NESTING: usize = 16;

pub(crate) fn read_text(path: &Path) -> Result<String, Error> {
    let bytes = vanspr_files::read_regular_at_most(path, MOST_YAML_BYTES)
        .map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes)
        .map_err(|_| Error::new(ErrorKind::Parse, path, None, "not UTF-8 text"))
}

/// The line where `text`'s flow brackets (`[`, `{`, outside quotes and comments) first nest
/// deeper than [`MOST_YAML_NESTING`].
fn too_deeply_nested(text: &str) -> Option<u64> {
    let (mut depth, mut line, mut quote, mut comment) = (0usize, 1u64, None, false);
    for c in text.chars() {
        match (c, quote) {
            ('\n', _) => {
                line += 1;
                comment = false;
            }
            _ if comment => {}
            (_, Some(q)) if c == q => quote = None,
            (_, Some(_)) => {}
            ('"' | '\'', None) => quote = Some(c),
            ('#', None) => comment = true,
            ('[' | '{', None) => {
                depth += 1;
                if depth > MOST_YAML_NESTING {
                    return Some(line);
                }
            }
            (']' | '}', None) => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    None
}

/// Parse YAML, skipping the `%YAML:1.0` directive OpenCV-written files begin with. Nesting is
/// bounded before the parser sees the text: its time grows with the square of the depth
/// (100,000 nested brackets took 36 s).
pub(crate) fn parse_yaml<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T, Error> {
    if let Some(line) = too_deeply_nested(text) {
        return Err(Error::new(
            ErrorKind::Parse,
            path,
            Some(line),
            format!("brackets nested deeper than {MOST_YAML_NESTING}: no sensor file nests so; refused before parsing"),
        ));
    }
    let body: String = text
        .lines()
        .map(|l| if l.starts_with("%YAML") { "" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    serde_norway::from_str(&body).map_err(|e| {
        let line = e.location().map(|l| l.line() as u64);
        Error::new(ErrorKind::Parse, path, line, e.to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigid_transform_rejects_scaled_or_reflected_rotations() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = 1.01;
        assert!(RigidTransform::from_matrix(&m)
            .expect_err("should be rejected")
            .to_string()
            .contains("proper rotation"));
        let mut m = Matrix4::identity();
        m[(2, 2)] = -1.0;
        assert!(RigidTransform::from_matrix(&m).is_err());
        let mut m = Matrix4::identity();
        m[(3, 0)] = 0.5;
        assert!(RigidTransform::from_matrix(&m)
            .expect_err("should be rejected")
            .to_string()
            .contains("last row"));
    }
}

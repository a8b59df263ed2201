//! The camera's description, from a run log's own `sensor.yaml` or from a Kalibr camchain
//! (`cam0`'s intrinsics, distortion, `T_cam_imu` and `timeshift_cam_imu`; OpenVINS writes the
//! same file with `T_imu_cam`, the inverse).
//!
//! A camchain is written out as a `sensor.yaml` and read through the run log's own reader, so
//! a converted camera passes every check a log's camera does.

use std::path::Path;

use anyhow::{bail, Context, Result};
use nalgebra::Matrix4;
use serde_norway::Value;
use vanspr_runlog::{CameraSensor, RigidTransform};

/// The most a camera file holds, bytes: a few hundred in practice.
const MOST_CAMERA_FILE_BYTES: u64 = 1 << 20;

/// Which form a camera file was in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraFileKind {
    /// A run log's `cam0/sensor.yaml` (EuRoC form).
    SensorYaml,
    /// A Kalibr camchain's `cam0`.
    KalibrCamchain,
    /// A ROS `camera_info` YAML (camera_calibration's output), which holds no mount: the
    /// camera is assumed to look straight down, the image's top toward the nose.
    RosCameraInfo,
}

/// The camera mount assumed where a file states none: looking straight down, the image's top
/// toward the nose (camera x = body right, camera y = body aft, z = down).
pub(crate) const ASSUMED_NADIR_CAMERA_T_BS: &str =
    "[[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]";

/// The camera of the file at `path`. A camchain's mount is composed with the IMU's
/// (`imu_t_bs`, the IMU's in the body frame) and its rate, which a camchain does not hold, is
/// `rate_hz` (the camera events' rate).
pub fn read(
    path: &Path,
    imu_t_bs: &RigidTransform,
    rate_hz: f64,
) -> Result<(CameraSensor, CameraFileKind)> {
    let bytes = vanspr_files::read_regular_at_most(path, MOST_CAMERA_FILE_BYTES)
        .with_context(|| format!("cannot read the camera file {}", path.display()))?;
    let text =
        String::from_utf8(bytes).with_context(|| format!("{}: not UTF-8 text", path.display()))?;
    // OpenCV's and OpenVINS's files begin with a %YAML:1.0 directive the parser refuses.
    let body: String = text
        .lines()
        .map(|l| if l.starts_with("%YAML") { "" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    let document: Value =
        serde_norway::from_str(&body).with_context(|| format!("{}: not YAML", path.display()))?;
    if document.get("sensor_type").is_some() {
        return Ok((
            CameraSensor::parse(path, &text)?,
            CameraFileKind::SensorYaml,
        ));
    }
    let Some(cam0) = document.get("cam0") else {
        if document.get("camera_matrix").is_some() {
            let sensor_yaml = camera_info_as_sensor_yaml(&document, rate_hz)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            let sensor = CameraSensor::parse(path, &sensor_yaml)?;
            return Ok((sensor, CameraFileKind::RosCameraInfo));
        }
        bail!(
            "{}: neither a sensor.yaml (sensor_type: camera) nor a Kalibr camchain (cam0:)",
            path.display()
        );
    };
    let sensor_yaml = camchain_as_sensor_yaml(cam0, imu_t_bs, rate_hz)
        .map_err(|e| anyhow::anyhow!("{}: cam0: {e}", path.display()))?;
    let sensor = CameraSensor::parse(path, &sensor_yaml)?;
    Ok((sensor, CameraFileKind::KalibrCamchain))
}

fn numbers(
    value: Option<&Value>,
    key: &str,
    count: std::ops::RangeInclusive<usize>,
) -> Result<Vec<f64>, String> {
    let list = value
        .and_then(Value::as_sequence)
        .ok_or_else(|| format!("{key} is missing or not a list"))?;
    let values: Option<Vec<f64>> = list.iter().map(Value::as_f64).collect();
    let values = values.ok_or_else(|| format!("{key} holds something other than numbers"))?;
    if !count.contains(&values.len()) {
        return Err(format!(
            "{key} holds {} numbers, not {count:?}",
            values.len()
        ));
    }
    Ok(values)
}

/// A rigid transform's inverse: [R^T, -R^T t].
fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let rotation_t = m.fixed_view::<3, 3>(0, 0).transpose();
    let translation = -(rotation_t * m.fixed_view::<3, 1>(0, 3));
    let mut inverse = Matrix4::identity();
    inverse.fixed_view_mut::<3, 3>(0, 0).copy_from(&rotation_t);
    inverse.fixed_view_mut::<3, 1>(0, 3).copy_from(&translation);
    inverse
}

/// A 4x4 list of rows that is a rigid transform.
fn transform(value: &Value, key: &str) -> Result<Matrix4<f64>, String> {
    let rows = value
        .as_sequence()
        .ok_or_else(|| format!("{key} is not a list of 4 rows"))?;
    if rows.len() != 4 {
        return Err(format!("{key} has {} rows, not 4", rows.len()));
    }
    let mut data = Vec::with_capacity(16);
    for row in rows {
        data.extend(numbers(Some(row), key, 4..=4)?);
    }
    let matrix = Matrix4::from_row_slice(&data);
    RigidTransform::from_matrix(&matrix).map_err(|e| format!("{key}: {e}"))?;
    Ok(matrix)
}

/// A ROS `camera_info` YAML as a `sensor.yaml`: `camera_matrix`'s fu, fv, cu, cv and plumb_bob's
/// coefficients as radtan, the nadir mount assumed.
fn camera_info_as_sensor_yaml(document: &Value, rate_hz: f64) -> Result<String, String> {
    let number = |key: &str| {
        document
            .get(key)
            .and_then(Value::as_u64)
            .ok_or_else(|| format!("{key} is missing or not a number"))
    };
    let (width, height) = (number("image_width")?, number("image_height")?);
    let model = document
        .get("distortion_model")
        .and_then(Value::as_str)
        .unwrap_or("");
    if !matches!(model, "plumb_bob" | "radtan") {
        return Err(format!(
            "distortion_model {model:?}: only plumb_bob (radtan) is read"
        ));
    }
    let k = numbers(
        document.get("camera_matrix").and_then(|m| m.get("data")),
        "camera_matrix.data",
        9..=9,
    )?;
    let d = numbers(
        document
            .get("distortion_coefficients")
            .and_then(|m| m.get("data")),
        "distortion_coefficients.data",
        4..=8,
    )?;
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    Ok(format!(
        "sensor_type: camera\nrate_hz: {rate_hz:?}\nresolution: [{width}, {height}]\ncamera_model: pinhole\nintrinsics: [{}]\ndistortion_model: radtan\ndistortion_coefficients: [{}]\nT_BS: {ASSUMED_NADIR_CAMERA_T_BS}\n",
        join(&[k[0], k[4], k[2], k[5]]),
        join(&d[..d.len().min(5)])
    ))
}

/// A camchain's `cam0` as a `sensor.yaml`: `T_BS` = `imu_t_bs` * `T_imu_cam`.
fn camchain_as_sensor_yaml(
    cam0: &Value,
    imu_t_bs: &RigidTransform,
    rate_hz: f64,
) -> Result<String, String> {
    let text = |key: &str| cam0.get(key).and_then(Value::as_str).map(str::to_string);
    match (text("camera_model").as_deref(), text("distortion_model").as_deref()) {
        (Some("pinhole"), Some("radtan")) => {}
        (model, distortion) => {
            return Err(format!(
                "camera_model {model:?} with distortion_model {distortion:?}: only pinhole with radtan is read"
            ))
        }
    }
    let intrinsics = numbers(cam0.get("intrinsics"), "intrinsics", 4..=4)?;
    let distortion = numbers(cam0.get("distortion_coeffs"), "distortion_coeffs", 4..=5)?;
    let resolution = numbers(cam0.get("resolution"), "resolution", 2..=2)?;
    let imu_cam = match (cam0.get("T_cam_imu"), cam0.get("T_imu_cam")) {
        (Some(cam_imu), None) => rigid_inverse(&transform(cam_imu, "T_cam_imu")?),
        (None, Some(imu_cam)) => transform(imu_cam, "T_imu_cam")?,
        (Some(_), Some(_)) => return Err("both T_cam_imu and T_imu_cam: say the mount once".into()),
        (None, None) => {
            return Err("no T_cam_imu (Kalibr's camera-IMU calibration writes it)".into())
        }
    };
    let t_bs = imu_t_bs.to_matrix() * imu_cam;
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let rows: Vec<String> = (0..4)
        .map(|r| {
            format!(
                "[{}]",
                join(&(0..4).map(|c| t_bs[(r, c)]).collect::<Vec<_>>())
            )
        })
        .collect();
    let mut yaml = format!(
        "sensor_type: camera\nrate_hz: {rate_hz:?}\nresolution: [{}, {}]\ncamera_model: pinhole\nintrinsics: [{}]\ndistortion_model: radtan\ndistortion_coefficients: [{}]\nT_BS: [{}]\n",
        resolution[0] as u32,
        resolution[1] as u32,
        join(&intrinsics),
        join(&distortion),
        rows.join(", ")
    );
    if let Some(shift) = cam0.get("timeshift_cam_imu") {
        let shift = shift.as_f64().ok_or("timeshift_cam_imu is not a number")?;
        yaml.push_str(&format!("timeshift_cam_imu: {shift:?}\n"));
    }
    Ok(yaml)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// EuRoC MAV's cam0 as its dataset states it (`cam0/sensor.yaml`, T_BS row-major), with
    /// OpenVINS's camchain for it (`config/euroc_mav/kalibr_imucam_chain.yaml`), which writes
    /// the same mount as `T_imu_cam`.
    const EUROC_CAM0_T_BS: [f64; 16] = [
        0.0148655429818,
        -0.999880929698,
        0.00414029679422,
        -0.0216401454975,
        0.999557249008,
        0.0149672133247,
        0.025715529948,
        -0.064676986768,
        -0.0257744366974,
        0.00375618835797,
        0.999660727178,
        0.00981073058949,
        0.0,
        0.0,
        0.0,
        1.0,
    ];

    fn camchain(mount_key: &str, mount: &Matrix4<f64>) -> String {
        let rows: Vec<String> = (0..4)
            .map(|r| {
                format!(
                    "    - [{}]",
                    (0..4)
                        .map(|c| format!("{:?}", mount[(r, c)]))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
            .collect();
        format!(
            "%YAML:1.0\n\ncam0:\n  {mount_key}:\n{}\n  cam_overlaps: [1]\n  camera_model: pinhole\n  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n  distortion_model: radtan\n  intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\n  resolution: [752, 480]\n  rostopic: /cam0/image_raw\n  timeshift_cam_imu: -0.0021\n",
            rows.join("\n")
        )
    }

    fn read_text(text: &str) -> Result<(CameraSensor, CameraFileKind)> {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("camchain.yaml");
        std::fs::write(&path, text).expect("write");
        read(&path, &RigidTransform::identity(), 20.0)
    }

    #[test]
    fn a_kalibr_camchain_gives_the_mount_euroc_states() {
        let t_bs = Matrix4::from_row_slice(&EUROC_CAM0_T_BS);
        for (key, mount) in [("T_imu_cam", t_bs), ("T_cam_imu", rigid_inverse(&t_bs))] {
            let (camera, kind) = read_text(&camchain(key, &mount)).expect("a camchain");
            assert_eq!(kind, CameraFileKind::KalibrCamchain);
            let error = (camera.t_bs.to_matrix() - t_bs).abs().max();
            assert!(error < 1e-9, "{key}: T_BS off by {error}");
            assert_eq!(camera.intrinsics, [458.654, 457.296, 367.215, 248.375]);
            assert_eq!(camera.resolution, [752, 480]);
            assert_eq!(camera.timeshift_cam_imu_s, Some(-0.0021));
            assert_eq!(camera.rate_hz, 20.0);
        }
    }

    /// camera_calibration's output for EuRoC's cam0 (its intrinsics and distortion), as ROS
    /// writes it: the values come through, and the mount is the assumed nadir one.
    #[test]
    fn a_ros_camera_info_file_gives_its_intrinsics_and_the_assumed_mount() {
        let text = "image_width: 752\nimage_height: 480\ncamera_name: cam0\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [458.654, 0.0, 367.215, 0.0, 457.296, 248.375, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: [458.654, 0, 367.215, 0, 0, 457.296, 248.375, 0, 0, 0, 1, 0]\n";
        let (camera, kind) = read_text(text).expect("camera_info");
        assert_eq!(kind, CameraFileKind::RosCameraInfo);
        assert_eq!(camera.intrinsics, [458.654, 457.296, 367.215, 248.375]);
        assert_eq!(camera.resolution, [752, 480]);
        let optical_axis = camera
            .t_bs
            .to_matrix()
            .fixed_view::<3, 1>(0, 2)
            .into_owned();
        assert_eq!(
            optical_axis,
            nalgebra::Vector3::new(0.0, 0.0, 1.0),
            "looking down"
        );
    }

    #[test]
    fn camera_files_that_cannot_be_read_say_why() {
        let t_bs = Matrix4::from_row_slice(&EUROC_CAM0_T_BS);
        let fisheye = camchain("T_imu_cam", &t_bs).replace("radtan", "equidistant");
        let err = read_text(&fisheye).expect_err("equidistant").to_string();
        assert!(err.contains("only pinhole with radtan"), "{err}");
        let ros = "image_width: 752\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [458.6, 0, 367.2, 0, 457.3, 248.4, 0, 0, 1]\n";
        let err = read_text(ros)
            .expect_err("camera_info without distortion")
            .to_string();
        assert!(err.contains("only plumb_bob"), "{err}");
        let mut scaled = t_bs;
        scaled[(0, 0)] *= 2.0;
        let err = read_text(&camchain("T_imu_cam", &scaled))
            .expect_err("scaled")
            .to_string();
        assert!(err.contains("T_imu_cam"), "{err}");
    }
}

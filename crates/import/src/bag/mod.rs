//! A ROS 2 bag (MCAP or sqlite3) made into a run log: `sensor_msgs/msg/Imu` as the IMU,
//! `Image` or `CompressedImage` as the frames, `CameraInfo` or a camera file as the camera,
//! `NavSatFix` as GNSS for the handoff and for `truth/gnss.csv`.
//!
//! Stamps are the messages' header stamps (when the sensor sampled), kept as they are: ROS
//! time is Unix time unless the bag was recorded in simulated time, so a handoff taken from the
//! bag says epoch "unix", and a `run.toml` given with `--handoff` keeps its own.

pub mod cdr;
pub mod ros;
pub mod storage;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use vanspr_runlog::{
    CameraSensor, CameraStream, Epoch, FrameRef, Handoff, ImuSample, ImuStream, RigidTransform,
    RunLog, RunToml, RUN_FORMAT,
};

use crate::px4::GnssFix;
use crate::{HandoffSource, ImportReport, IMPORT_MARK};

/// What `vanspr import rosbag` was asked.
#[derive(Clone, Debug, PartialEq)]
pub struct BagImport {
    /// The bag: a rosbag2 folder, or one `.mcap` or `.db3` file.
    pub bag: PathBuf,
    /// The IMU's topic.
    pub imu_topic: String,
    /// The camera's image topic, if frames are wanted.
    pub image_topic: Option<String>,
    /// The camera's `CameraInfo` topic.
    pub camera_info_topic: Option<String>,
    /// The GNSS receiver's `NavSatFix` topic.
    pub fix_topic: Option<String>,
    /// The barometer's `FluidPressure` topic (static pressure).
    pub pressure_topic: Option<String>,
    /// The camera's file (sensor.yaml or Kalibr camchain), which a bag does not carry.
    pub camera: Option<PathBuf>,
    /// The IMU's sensor.yaml.
    pub imu_sensor: Option<PathBuf>,
    /// Where the handoff comes from (`EstimatorAt`: the GNSS fix and the IMU's orientation
    /// that many seconds after the bag's first message).
    pub handoff: HandoffSource,
    /// The run log to write.
    pub out: PathBuf,
}

/// REP-103's body frame (x forward, y left, z up) in the run log's (x forward, y right, z
/// down): the mount of an IMU whose messages follow it.
fn flu_in_frd() -> RigidTransform {
    let mut m = nalgebra::Matrix4::identity();
    m[(1, 1)] = -1.0;
    m[(2, 2)] = -1.0;
    RigidTransform::from_matrix(&m).unwrap_or_else(|_| RigidTransform::identity())
}

use crate::camera_file::ASSUMED_NADIR_CAMERA_T_BS;

/// What the bag held of the topics asked for.
#[derive(Default)]
struct Read {
    imu: Vec<ImuSample>,
    imu_out_of_order: usize,
    orientations: Vec<(i64, UnitQuaternion<f64>)>,
    frames: Vec<FrameRef>,
    camera_info: Option<ros::CameraInfo>,
    fixes: Vec<GnssFix>,
    pressures: Vec<ros::FluidPressure>,
    first_log_ns: Option<i64>,
    topics: BTreeMap<String, (String, usize)>,
}

/// Import a ROS 2 bag into a run log at `request.out`, written whole or not at all.
pub fn import_bag(request: &BagImport) -> Result<ImportReport> {
    let mut inputs: Vec<&Path> = vec![&request.bag];
    inputs.extend(request.camera.as_deref());
    inputs.extend(request.imu_sensor.as_deref());
    if let HandoffSource::RunToml(path) = &request.handoff {
        inputs.push(path);
    }
    let files = storage::bag_files(&request.bag)?;
    let staged = vanspr_files::StagedOutput::begin_marked(
        &request.out,
        &inputs,
        IMPORT_MARK,
        "a log vanspr import wrote",
    )?;
    let dir = staged.dir().to_path_buf();
    match import_into(request, &files, &dir) {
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

fn import_into(
    request: &BagImport,
    files: &[(PathBuf, storage::Storage)],
    dir: &Path,
) -> Result<ImportReport> {
    let mut read = Read::default();
    if request.image_topic.is_some() {
        std::fs::create_dir_all(dir.join("cam0/data")).context("cannot create cam0/data")?;
    }
    for (file, storage) in files {
        let mut index = 0usize;
        storage::for_each_message(file, *storage, &mut |m| {
            index += 1;
            read.first_log_ns.get_or_insert(m.log_time_ns);
            let entry = read
                .topics
                .entry(m.topic.to_string())
                .or_insert((m.msgtype.to_string(), 0));
            entry.1 += 1;
            let wanted = [
                Some(request.imu_topic.as_str()),
                request.image_topic.as_deref(),
                request.camera_info_topic.as_deref(),
                request.fix_topic.as_deref(),
                request.pressure_topic.as_deref(),
            ];
            if !wanted.contains(&Some(m.topic)) {
                return Ok(());
            }
            if m.encoding != "cdr" {
                bail!(
                    "{}: topic {} is serialized as {:?}, not CDR",
                    file.display(),
                    m.topic,
                    m.encoding
                );
            }
            take(request, &mut read, dir, &m).map_err(|e| {
                anyhow::anyhow!(
                    "{}: message {index} (topic {}, {}): {e}",
                    file.display(),
                    m.topic,
                    m.msgtype
                )
            })
        })?;
    }
    let listed = || {
        read.topics
            .iter()
            .map(|(t, (ty, n))| format!("{t} ({ty}, {n})"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if read.imu.len() < 2 {
        bail!(
            "{}: topic {} gives {} IMU messages; the bag holds {}",
            request.bag.display(),
            request.imu_topic,
            read.imu.len(),
            listed()
        );
    }
    if let Some(topic) = &request.image_topic {
        if read.frames.is_empty() {
            bail!(
                "{}: topic {topic} gives no frames; the bag holds {}",
                request.bag.display(),
                listed()
            );
        }
    }
    let mut notes = Vec::new();
    let rate_hz = crate::median_rate_hz(read.imu.iter().map(|s| s.t_ns))
        .context("the IMU's stamps give no rate")?;
    let (imu_sensor, imu_noise) = match &request.imu_sensor {
        Some(path) => (
            vanspr_runlog::ImuSensor::read(path)?,
            format!("from {}", path.display()),
        ),
        None => {
            let (mut sensor, note) = crate::ekf2_imu_sensor(&BTreeMap::new(), rate_hz);
            sensor.t_bs = flu_in_frd();
            (sensor, format!("{note}; here the mount is REP-103's body frame (x forward, y left, z up) turned into the log's (T_BS diag(1, -1, -1))"))
        }
    };
    let camera = match (&request.camera, &read.camera_info, read.frames.is_empty()) {
        (_, _, true) => None,
        (Some(path), _, false) => {
            let frame_rate = crate::median_rate_hz(read.frames.iter().map(|f| f.t_ns)).unwrap_or(1.0);
            let (sensor, kind) = crate::camera_file::read(path, &imu_sensor.t_bs, frame_rate)?;
            if kind == crate::camera_file::CameraFileKind::RosCameraInfo {
                notes.push(format!(
                    "the camera from the ROS camera_info file {}; its mount is assumed: looking straight down, the image's top toward the nose",
                    path.display()
                ));
            }
            Some(sensor)
        }
        (None, Some(info), false) => {
            notes.push(format!(
                "the camera from {}'s CameraInfo; its mount, which a bag does not carry, is assumed: looking straight down, the image's top toward the nose (give --camera for the real one)",
                request.camera_info_topic.as_deref().unwrap_or("")
            ));
            Some(camera_from_info(info, &read.frames)?)
        }
        (None, None, false) => bail!(
            "{}: frames but no camera: give --camera (a sensor.yaml or Kalibr camchain) or --camera-info TOPIC",
            request.bag.display()
        ),
    };
    let (run, handoff_note) = handoff(request, &read)?;
    let (first, last) = (read.imu[0].t_ns, read.imu[read.imu.len() - 1].t_ns);
    if !crate::handoff_within_imu(run.init.timestamp_ns, first, last) {
        bail!(
            "the handoff at {} ns is outside the IMU's messages, {first} to {last} ns",
            run.init.timestamp_ns
        );
    }
    let frames_note = match read.frames.len() {
        0 => "none: an IMU-only log".to_string(),
        n => format!(
            "{n} frames from {}, stamped by their headers",
            request.image_topic.as_deref().unwrap_or("")
        ),
    };
    let log = RunLog {
        dir: dir.to_path_buf(),
        run,
        imu: ImuStream {
            sensor: imu_sensor,
            samples: std::mem::take(&mut read.imu),
            gaps: Vec::new(),
        },
        camera: camera.map(|sensor| CameraStream {
            sensor,
            frames: std::mem::take(&mut read.frames),
            landmarks: None,
            landmark_accuracy: None,
        }),
        baro: baro_stream(&read.pressures),
        truth: None,
        problems: Vec::new(),
    };
    log.write(dir)?;
    if !read.fixes.is_empty() {
        crate::write_gnss(&dir.join("truth/gnss.csv"), &read.fixes)?;
    }
    let imu_rows = log.imu.samples.len();
    let report = ImportReport {
        format: "vanspr-import/1".into(),
        source: request
            .bag
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        source_bytes: files
            .iter()
            .filter_map(|(f, _)| std::fs::metadata(f).ok())
            .map(|m| m.len())
            .sum(),
        source_crc32: files
            .iter()
            .map(|(f, _)| crate::crc32_of(f).map(|c| format!("{c:08x}")))
            .collect::<Result<Vec<_>>>()?
            .join(" "),
        system: format!(
            "ROS 2 bag ({})",
            files
                .iter()
                .map(|(_, s)| match s {
                    storage::Storage::Mcap => "MCAP",
                    storage::Storage::Sqlite3 => "sqlite3",
                })
                .collect::<Vec<_>>()
                .join(", ")
        ),
        clock: "the messages' header stamps, as they are".into(),
        utc_minus_log_clock_ns: None,
        imu: format!(
            "{}: {imu_rows} rows ({} out of order dropped), {rate_hz:.1} Hz",
            request.imu_topic, read.imu_out_of_order
        ),
        imu_noise,
        baro: match (&request.pressure_topic, read.pressures.len()) {
            (Some(topic), n) => format!(
                "{topic}: {n} FluidPressure samples, as standard-atmosphere pressure altitude"
            ),
            (None, _) => "none: no --pressure topic".into(),
        },
        handoff: handoff_note,
        truth: format!(
            "gnss.csv: {} fixes from {}",
            read.fixes.len(),
            request.fix_topic.as_deref().unwrap_or("no fix topic")
        ),
        frames: frames_note,
        dropouts: "not recorded by bags".into(),
        notes,
    };
    vanspr_files::write_atomically(&dir.join(IMPORT_MARK), report.to_toml()?.as_bytes())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    RunLog::read(dir).context("the imported log does not read back")?;
    Ok(report)
}

/// One message of a wanted topic into what was read.
fn take(
    request: &BagImport,
    read: &mut Read,
    dir: &Path,
    m: &storage::BagMessage<'_>,
) -> Result<(), String> {
    let expect = |types: &[&str]| match types.contains(&m.msgtype) {
        true => Ok(()),
        false => Err(format!("the topic's type is not {}", types.join(" or "))),
    };
    if m.topic == request.imu_topic {
        expect(&["sensor_msgs/msg/Imu"])?;
        let imu = ros::imu(m.data)?;
        let last = read.imu.last().map(|s| s.t_ns);
        if last.is_some_and(|t| imu.t_ns <= t) {
            read.imu_out_of_order += 1;
            return Ok(());
        }
        if let Some([x, y, z, w]) = imu.orientation_xyzw {
            read.orientations.push((
                imu.t_ns,
                UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
            ));
        }
        read.imu.push(ImuSample {
            t_ns: imu.t_ns,
            interval_start_ns: last.unwrap_or(imu.t_ns),
            w_radps: Vector3::from(imu.angular_velocity),
            f_mps2: Vector3::from(imu.linear_acceleration),
        });
    } else if Some(m.topic) == request.image_topic.as_deref() {
        expect(&["sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"])?;
        let picture = match m.msgtype {
            "sensor_msgs/msg/Image" => ros::image(m.data)?,
            _ => ros::compressed_image(m.data)?,
        };
        if read.frames.last().is_some_and(|f| picture.t_ns <= f.t_ns) {
            return Ok(());
        }
        let filename = format!("{}.png", picture.t_ns);
        let mut png = Vec::new();
        picture
            .image
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| format!("cannot encode the frame as PNG: {e}"))?;
        vanspr_files::write_atomically(&dir.join("cam0/data").join(&filename), &png)
            .map_err(|e| e.to_string())?;
        read.frames.push(FrameRef {
            t_ns: picture.t_ns,
            filename,
        });
    } else if Some(m.topic) == request.camera_info_topic.as_deref() {
        expect(&["sensor_msgs/msg/CameraInfo"])?;
        if read.camera_info.is_none() {
            read.camera_info = Some(ros::camera_info(m.data)?);
        }
    } else if Some(m.topic) == request.pressure_topic.as_deref() {
        expect(&["sensor_msgs/msg/FluidPressure"])?;
        let sample = ros::fluid_pressure(m.data)?;
        if read.pressures.last().is_none_or(|p| sample.t_ns > p.t_ns) {
            read.pressures.push(sample);
        }
    } else if Some(m.topic) == request.fix_topic.as_deref() {
        expect(&["sensor_msgs/msg/NavSatFix"])?;
        let fix = ros::nav_sat_fix(m.data)?;
        if read.fixes.last().is_some_and(|f| fix.t_ns <= f.t_ns) {
            return Ok(());
        }
        let [east, north, up] = fix.variance_enu_m2;
        read.fixes.push(GnssFix {
            t_ns: fix.t_ns,
            lat_deg: fix.latitude_deg,
            lon_deg: fix.longitude_deg,
            h_m: fix.altitude_m,
            msl_m: f64::NAN,
            v_ned_mps: Vector3::zeros(),
            eph_m: (east + north).sqrt(),
            epv_m: up.sqrt(),
            fix_type: if fix.status >= 0 { 3 } else { 0 },
            time_utc_us: 0.0,
        });
    }
    Ok(())
}

/// The barometer's stream from `FluidPressure` samples: pressure altitude through the standard
/// atmosphere, the noise from their median variance (metres of pressure altitude per pascal at
/// their median pressure), or EKF2's default where they state none.
fn baro_stream(pressures: &[ros::FluidPressure]) -> Option<vanspr_runlog::BaroStream> {
    let rate_hz = crate::median_rate_hz(pressures.iter().map(|p| p.t_ns))?;
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let pressure_pa = median(pressures.iter().map(|p| p.pressure_pa).collect());
    let variance_pa2 = median(pressures.iter().map(|p| p.variance_pa2).collect());
    let metres_per_pa = (vanspr_runlog::pressure_altitude_m(pressure_pa - 0.5)
        - vanspr_runlog::pressure_altitude_m(pressure_pa + 0.5))
    .abs();
    let noise_m = match variance_pa2 > 0.0 {
        true => variance_pa2.sqrt() * metres_per_pa,
        false => crate::EKF2_BARO_NOISE_DEFAULT_M,
    };
    Some(vanspr_runlog::BaroStream {
        sensor: vanspr_runlog::BaroSensor {
            rate_hz,
            measurement: vanspr_runlog::BaroMeasurement::PressureAltitude,
            altitude_noise_m: noise_m,
            bias_sigma_m: crate::BARO_BIAS_SIGMA_M,
            bias_tau_s: crate::BARO_BIAS_TAU_S,
            scale_sigma: None,
        },
        samples: pressures
            .iter()
            .map(|p| vanspr_runlog::BaroSample {
                t_ns: p.t_ns,
                pressure_altitude_m: vanspr_runlog::pressure_altitude_m(p.pressure_pa),
            })
            .collect(),
    })
}

/// A `CameraInfo`'s plumb_bob camera as a sensor.yaml, read through the run log's checks.
fn camera_from_info(info: &ros::CameraInfo, frames: &[FrameRef]) -> Result<CameraSensor> {
    if !matches!(info.distortion_model.as_str(), "plumb_bob" | "radtan") {
        bail!(
            "CameraInfo's distortion model {:?} is not read (plumb_bob is, as radtan)",
            info.distortion_model
        );
    }
    let d: Vec<f64> = info.d.iter().copied().take(5).collect();
    let rate_hz = crate::median_rate_hz(frames.iter().map(|f| f.t_ns)).unwrap_or(1.0);
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let text = format!(
        "sensor_type: camera\nrate_hz: {rate_hz:?}\nresolution: [{}, {}]\ncamera_model: pinhole\nintrinsics: [{}]\ndistortion_model: radtan\ndistortion_coefficients: [{}]\nT_BS: {ASSUMED_NADIR_CAMERA_T_BS}\n",
        info.width,
        info.height,
        join(&[info.k[0], info.k[4], info.k[2], info.k[5]]),
        join(&d)
    );
    Ok(CameraSensor::parse(Path::new("CameraInfo"), &text)?)
}

/// The run's handoff: a given run.toml, or the GNSS fix and the IMU's orientation.
fn handoff(request: &BagImport, read: &Read) -> Result<(RunToml, String)> {
    match &request.handoff {
        HandoffSource::RunToml(path) => {
            let run = RunToml::read(path)?;
            Ok((run, format!("[init] of {}", path.display())))
        }
        HandoffSource::EstimatorAt { seconds } => {
            let start = read.first_log_ns.unwrap_or(0);
            let t_ns = start + (seconds * 1e9).round() as i64;
            let nearest = |stamps: &[i64]| {
                (0..stamps.len())
                    .min_by_key(|&i| (stamps[i] - t_ns).abs())
                    .filter(|&i| (stamps[i] - t_ns).abs() <= 1_000_000_000)
            };
            let fix_stamps: Vec<i64> = read.fixes.iter().map(|f| f.t_ns).collect();
            let Some(i) = nearest(&fix_stamps) else {
                bail!(
                    "--handoff-at {seconds}: no GNSS fix within 1 s of it (--fix TOPIC gives {} fixes); give --handoff RUN.toml",
                    read.fixes.len()
                );
            };
            let fix = read.fixes[i];
            if !(fix.eph_m > 0.0 && fix.epv_m > 0.0) {
                bail!("--handoff-at {seconds}: the fix states no position covariance to hand off with; give --handoff RUN.toml");
            }
            let orientation_stamps: Vec<i64> = read.orientations.iter().map(|(t, _)| *t).collect();
            let Some(j) = nearest(&orientation_stamps) else {
                bail!("--handoff-at {seconds}: the IMU messages carry no orientation (covariance[0] is -1) to hand off the attitude from; give --handoff RUN.toml");
            };
            // Velocity from the fixes a second either side.
            let around = |dt: i64| nearest_fix(&read.fixes, fix.t_ns + dt);
            let (before, after) = (around(-1_000_000_000), around(1_000_000_000));
            let frame = vanspr_geodesy::LocalTangentFrame::new(
                vanspr_geodesy::Geodetic::from_degrees(fix.lat_deg, fix.lon_deg, fix.h_m),
            );
            let ned = |f: &GnssFix| {
                frame.ned_of(&vanspr_geodesy::Geodetic::from_degrees(
                    f.lat_deg, f.lon_deg, f.h_m,
                ))
            };
            let span_s = (after.t_ns - before.t_ns) as f64 * 1e-9;
            if span_s <= 0.0 {
                bail!("--handoff-at {seconds}: one GNSS fix alone gives no velocity; give --handoff RUN.toml");
            }
            let velocity = (ned(after) - ned(before)) / span_s;
            let horizontal_sigma = fix.eph_m / std::f64::consts::SQRT_2;
            let velocity_sigma = |sigma: f64| std::f64::consts::SQRT_2 * sigma / span_s;
            let rpy = attitude_in_ned_frd(&read.orientations[j].1);
            let init = Handoff {
                timestamp_ns: fix.t_ns,
                lat_deg: fix.lat_deg,
                lon_deg: fix.lon_deg,
                h_m: fix.h_m,
                vel_ned_mps: velocity.into(),
                rpy_deg: rpy,
                sigma_pos_ned_m: [horizontal_sigma, horizontal_sigma, fix.epv_m],
                sigma_vel_ned_mps: [
                    velocity_sigma(horizontal_sigma),
                    velocity_sigma(horizontal_sigma),
                    velocity_sigma(fix.epv_m),
                ],
                sigma_rpy_deg: ASSUMED_ATTITUDE_SIGMA_DEG,
            };
            let stem = request
                .bag
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "bag".into());
            let run = RunToml {
                format: RUN_FORMAT.into(),
                name: format!("{stem}-at-{seconds}s"),
                epoch: Epoch::Unix,
                init,
            };
            let note = format!(
                "the GNSS fix {seconds} s after the bag's first message (position sigmas from its covariance), velocity from the fixes a second either side, attitude from the IMU's orientation (sigmas assumed {ASSUMED_ATTITUDE_SIGMA_DEG:?} deg); epoch unix (ROS time)"
            );
            Ok((run, note))
        }
    }
}

/// The attitude sigmas assumed for an orientation taken from IMU messages, degrees.
const ASSUMED_ATTITUDE_SIGMA_DEG: [f64; 3] = [2.0, 2.0, 5.0];

fn nearest_fix(fixes: &[GnssFix], t_ns: i64) -> &GnssFix {
    let mut best = &fixes[0];
    for f in fixes {
        if (f.t_ns - t_ns).abs() < (best.t_ns - t_ns).abs() {
            best = f;
        }
    }
    best
}

/// A ROS orientation (the FLU body in ENU) as roll, pitch, yaw of the FRD body in NED, degrees.
fn attitude_in_ned_frd(q_enu_flu: &UnitQuaternion<f64>) -> [f64; 3] {
    let ned_from_enu = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
    let flu_from_frd = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let r = ned_from_enu * q_enu_flu.to_rotation_matrix().into_inner() * flu_from_frd;
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(r).euler_angles();
    [
        roll.to_degrees(),
        pitch.to_degrees(),
        yaw.to_degrees().rem_euclid(360.0),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ros_orientation_turns_into_ned_and_frd() {
        // Level, nose to the east in ENU (yaw 0 about up): in NED that is a heading of 90 deg.
        let east = UnitQuaternion::identity();
        let [roll, pitch, yaw] = attitude_in_ned_frd(&east);
        assert!(
            roll.abs() < 1e-9 && pitch.abs() < 1e-9 && (yaw - 90.0).abs() < 1e-9,
            "{roll} {pitch} {yaw}"
        );
        // Nose north in ENU: 90 deg counter-clockwise about up; NED heading 0.
        let north =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let [_, _, yaw] = attitude_in_ned_frd(&north);
        assert!(yaw.abs() < 1e-9 || (yaw - 360.0).abs() < 1e-9, "{yaw}");
        // Nose up 10 deg in FLU (a negative rotation about y-left) is pitch up 10 in FRD.
        let up = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -10f64.to_radians());
        let [_, pitch, _] = attitude_in_ned_frd(&up);
        assert!((pitch - 10.0).abs() < 1e-9, "{pitch}");
    }
}

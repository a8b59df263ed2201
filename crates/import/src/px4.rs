//! PX4's topics read as a run log's streams: the IMU, the barometer, the estimator's solution
//! (the reference), GNSS, and the camera's trigger events.
//!
//! Every PX4 stamp is microseconds of the flight controller's clock since boot; a run log's
//! are nanoseconds of the same clock (epoch "relative"). PX4 publishes inertial and
//! barometric data in the body frame, forward-right-down, which is the run log's body frame:
//! the IMU's `T_BS` is the identity.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use vanspr_runlog::{BaroSample, ImuSample, TruthSample};

use crate::ulog::{Topic, Ulog};

/// The topics an import reads.
pub const TOPICS: [&str; 11] = [
    "sensor_combined",
    "vehicle_imu",
    "vehicle_air_data",
    "vehicle_global_position",
    "vehicle_local_position",
    "vehicle_attitude",
    "vehicle_gps_position",
    "sensor_gps",
    "camera_capture",
    "camera_trigger",
    "estimator_status",
];

/// PX4's mark for a relative stamp with no sample behind it (`RELATIVE_TIMESTAMP_INVALID`).
const RELATIVE_TIMESTAMP_INVALID: f64 = 2_147_483_647.0;

fn ns(us: f64) -> i64 {
    (us as i64).saturating_mul(1000)
}

/// When a message's data was sampled: its `timestamp_sample` where the topic has one and it
/// is set, else when it was published.
fn sample_stamp_us(topic: &Topic, row: &[f64]) -> f64 {
    match topic.column("timestamp_sample").map(|i| row[i]) {
        Some(sampled) if sampled > 0.0 => sampled,
        _ => row[0],
    }
}

/// A topic's column, or an error naming the topic and the field.
fn column(topic: &Topic, name: &str) -> Result<usize, String> {
    topic.column(name).ok_or_else(|| {
        format!(
            "topic {} has no field {name} (its fields: {})",
            topic.name,
            topic.columns.join(", ")
        )
    })
}

fn vec3(topic: &Topic, row: &[f64], name: &str) -> Result<Vector3<f64>, String> {
    let i = column(topic, &format!("{name}[0]"))?;
    Ok(Vector3::new(row[i], row[i + 1], row[i + 2]))
}

/// Which topic the IMU came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImuSource {
    /// `sensor_combined`: the rates and specific forces averaged over each sample's interval.
    SensorCombined,
    /// `vehicle_imu`: integrated angle and velocity increments, divided by their intervals.
    VehicleImu,
}

impl ImuSource {
    /// The topic's name.
    pub fn topic(self) -> &'static str {
        match self {
            Self::SensorCombined => "sensor_combined",
            Self::VehicleImu => "vehicle_imu",
        }
    }
}

/// The IMU rows of a ULog, and what reading them found.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuRows {
    /// Where they came from.
    pub source: ImuSource,
    /// The rows, stamps strictly increasing.
    pub samples: Vec<ImuSample>,
    /// Messages of the topic read.
    pub messages: usize,
    /// Messages dropped because their stamp did not follow the one before.
    pub out_of_order: usize,
    /// The largest offset of an accelerometer sample's stamp from its gyro's, microseconds:
    /// a row takes the gyro's stamp.
    pub largest_accel_offset_us: f64,
}

/// The IMU rows of `sensor_combined` (or of `vehicle_imu` where `source` says, or where the log
/// has no `sensor_combined`).
pub fn imu(ulog: &Ulog, source: Option<ImuSource>) -> Result<ImuRows, String> {
    let source = match source {
        Some(s) => s,
        None if ulog.topic("sensor_combined", 0).is_some() => ImuSource::SensorCombined,
        None => ImuSource::VehicleImu,
    };
    let topic = ulog.topic(source.topic(), 0).ok_or_else(|| {
        format!(
            "the log has no {} topic, where the IMU is (topics read: {})",
            source.topic(),
            present_topics(ulog)
        )
    })?;
    let mut rows = ImuRows {
        source,
        samples: Vec::with_capacity(topic.rows.len()),
        messages: topic.rows.len(),
        out_of_order: 0,
        largest_accel_offset_us: 0.0,
    };
    let accel_offset = topic.column("accelerometer_timestamp_relative");
    let mut last_ns = i64::MIN;
    for row in &topic.rows {
        // sensor_combined's stamp is its gyro sample's.
        let t_ns = ns(sample_stamp_us(topic, row));
        if t_ns <= last_ns {
            rows.out_of_order += 1;
            continue;
        }
        let (w_radps, f_mps2) = match source {
            ImuSource::SensorCombined => {
                if let Some(i) = accel_offset.filter(|i| row[*i] != RELATIVE_TIMESTAMP_INVALID) {
                    rows.largest_accel_offset_us = rows.largest_accel_offset_us.max(row[i].abs());
                }
                (
                    vec3(topic, row, "gyro_rad")?,
                    vec3(topic, row, "accelerometer_m_s2")?,
                )
            }
            ImuSource::VehicleImu => {
                let angle_dt_s = row[column(topic, "delta_angle_dt")?] * 1e-6;
                let velocity_dt_s = row[column(topic, "delta_velocity_dt")?] * 1e-6;
                if angle_dt_s <= 0.0 || velocity_dt_s <= 0.0 {
                    rows.out_of_order += 1;
                    continue;
                }
                (
                    vec3(topic, row, "delta_angle")? / angle_dt_s,
                    vec3(topic, row, "delta_velocity")? / velocity_dt_s,
                )
            }
        };
        rows.samples.push(ImuSample {
            t_ns,
            interval_start_ns: if last_ns == i64::MIN { t_ns } else { last_ns },
            w_radps,
            f_mps2,
        });
        last_ns = t_ns;
    }
    Ok(rows)
}

/// Which topic the barometer came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaroSource {
    /// `vehicle_air_data`'s static pressure (PX4 1.11 and later).
    AirDataPressure,
    /// `vehicle_air_data`'s pressure altitude, where it has no pressure field.
    AirDataAltitude,
    /// `sensor_combined`'s pressure altitude (before `vehicle_air_data`).
    SensorCombined,
}

impl BaroSource {
    /// Where the samples came from, for the report.
    pub fn describe(self) -> &'static str {
        match self {
            Self::AirDataPressure => {
                "vehicle_air_data.baro_pressure_pa, as standard-atmosphere pressure altitude"
            }
            Self::AirDataAltitude => "vehicle_air_data.baro_alt_meter",
            Self::SensorCombined => {
                "sensor_combined.baro_alt_meter (a log from before vehicle_air_data)"
            }
        }
    }
}

/// The barometer's samples, one per sample it took, and where they came from; `None` where the
/// log has no barometer, or its barometer fields never held a sample.
pub fn baro(ulog: &Ulog) -> Result<Option<(BaroSource, Vec<BaroSample>)>, String> {
    let mut samples = Vec::new();
    let source = if let Some(topic) = ulog.topic("vehicle_air_data", 0) {
        let (source, value) = match topic.column("baro_pressure_pa") {
            Some(i) => (BaroSource::AirDataPressure, i),
            None => (
                BaroSource::AirDataAltitude,
                column(topic, "baro_alt_meter")?,
            ),
        };
        for row in &topic.rows {
            let pressure_altitude_m = match source {
                BaroSource::AirDataPressure => vanspr_runlog::pressure_altitude_m(row[value]),
                _ => row[value],
            };
            push_new(
                &mut samples,
                ns(sample_stamp_us(topic, row)),
                pressure_altitude_m,
            );
        }
        source
    } else if let Some(topic) = ulog.topic("sensor_combined", 0) {
        let (Some(relative), Some(value)) = (
            topic.column("baro_timestamp_relative"),
            topic.column("baro_alt_meter"),
        ) else {
            return Ok(None);
        };
        // Each row repeats the latest barometer sample; a new one has a new stamp.
        for row in &topic.rows {
            if row[relative] == RELATIVE_TIMESTAMP_INVALID {
                continue;
            }
            push_new(&mut samples, ns(row[0] + row[relative]), row[value]);
        }
        BaroSource::SensorCombined
    } else {
        return Ok(None);
    };
    Ok((!samples.is_empty()).then_some((source, samples)))
}

/// Append a sample whose stamp is later than the last one's; a repeated or earlier stamp is
/// the same sample published again.
fn push_new(samples: &mut Vec<BaroSample>, t_ns: i64, pressure_altitude_m: f64) {
    if samples.last().is_none_or(|last| t_ns > last.t_ns) && pressure_altitude_m.is_finite() {
        samples.push(BaroSample {
            t_ns,
            pressure_altitude_m,
        });
    }
}

/// One GNSS fix, as the receiver reported it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GnssFix {
    /// When it was received.
    pub t_ns: i64,
    /// Latitude and longitude, degrees.
    pub lat_deg: f64,
    /// See `lat_deg`.
    pub lon_deg: f64,
    /// WGS-84 ellipsoidal height, metres.
    pub h_m: f64,
    /// Height above mean sea level, metres.
    pub msl_m: f64,
    /// Velocity north, east, down, m/s.
    pub v_ned_mps: Vector3<f64>,
    /// Horizontal and vertical accuracy (the receiver's eph and epv), metres.
    pub eph_m: f64,
    /// See `eph_m`.
    pub epv_m: f64,
    /// 0-1 none, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed.
    pub fix_type: u8,
    /// The receiver's UTC time, microseconds since 1970 (0 where it has none).
    pub time_utc_us: f64,
}

/// The GNSS fixes of `vehicle_gps_position` (or `sensor_gps`), in either field layout.
pub fn gnss(ulog: &Ulog) -> Result<Vec<GnssFix>, String> {
    let Some(topic) = ulog
        .topic("vehicle_gps_position", 0)
        .or_else(|| ulog.topic("sensor_gps", 0))
    else {
        return Ok(Vec::new());
    };
    // PX4 1.14 wrote degrees and metres as floats; before, integers of 1e-7 degree and mm.
    let (lat, lon, msl, ellipsoid, scale_deg, scale_m) = match topic.column("latitude_deg") {
        Some(lat) => (
            lat,
            column(topic, "longitude_deg")?,
            column(topic, "altitude_msl_m")?,
            column(topic, "altitude_ellipsoid_m")?,
            1.0,
            1.0,
        ),
        None => (
            column(topic, "lat")?,
            column(topic, "lon")?,
            column(topic, "alt")?,
            column(topic, "alt_ellipsoid")?,
            1e-7,
            1e-3,
        ),
    };
    let (vn, ve, vd) = (
        column(topic, "vel_n_m_s")?,
        column(topic, "vel_e_m_s")?,
        column(topic, "vel_d_m_s")?,
    );
    let (eph, epv, fix) = (
        column(topic, "eph")?,
        column(topic, "epv")?,
        column(topic, "fix_type")?,
    );
    let utc = topic.column("time_utc_usec");
    let mut fixes: Vec<GnssFix> = Vec::with_capacity(topic.rows.len());
    for row in &topic.rows {
        let t_ns = ns(sample_stamp_us(topic, row));
        if fixes.last().is_some_and(|last| t_ns <= last.t_ns) {
            continue;
        }
        fixes.push(GnssFix {
            t_ns,
            lat_deg: row[lat] * scale_deg,
            lon_deg: row[lon] * scale_deg,
            h_m: row[ellipsoid] * scale_m,
            msl_m: row[msl] * scale_m,
            v_ned_mps: Vector3::new(row[vn], row[ve], row[vd]),
            eph_m: row[eph],
            epv_m: row[epv],
            fix_type: row[fix] as u8,
            time_utc_us: utc.map_or(0.0, |i| row[i]),
        });
    }
    Ok(fixes)
}

/// The estimator's solution at one time, with the accuracy it states.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatedPose {
    /// The pose, as a reference sample.
    pub pose: TruthSample,
    /// Horizontal and vertical position accuracy (eph, epv), metres.
    pub eph_m: f64,
    /// See `eph_m`.
    pub epv_m: f64,
    /// Horizontal and vertical velocity accuracy (evh, evv), m/s, where the log states them.
    pub evh_mps: Option<f64>,
    /// See `evh_mps`.
    pub evv_mps: Option<f64>,
    /// The variances of tilt and of heading, rad^2, where the log states them.
    pub tilt_var_rad2: Option<f64>,
    /// See `tilt_var_rad2`.
    pub heading_var_rad2: Option<f64>,
}

/// Where the estimator's heights came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeightSource {
    /// `vehicle_global_position.alt_ellipsoid`.
    Ellipsoidal,
    /// `vehicle_global_position.alt` (above mean sea level) plus the geoid's height that the
    /// GNSS receiver reported beside its fix, nearest in time.
    MslPlusReceiverGeoid,
}

/// The estimator's solution (`vehicle_global_position`, with `vehicle_local_position`'s velocity
/// and `vehicle_attitude`'s attitude) at each global position message; empty where the log has
/// no global position. Heights are ellipsoidal; where the estimator gives only heights above
/// mean sea level, the geoid height the receiver reported is added.
pub fn estimator_solution(
    ulog: &Ulog,
    gnss: &[GnssFix],
) -> Result<(Vec<EstimatedPose>, Option<HeightSource>), String> {
    let Some(global) = ulog.topic("vehicle_global_position", 0) else {
        return Ok((Vec::new(), None));
    };
    let local = ulog.topic("vehicle_local_position", 0).ok_or(
        "the log has vehicle_global_position but no vehicle_local_position, where the estimator's velocity is",
    )?;
    let attitude = ulog.topic("vehicle_attitude", 0).ok_or(
        "the log has vehicle_global_position but no vehicle_attitude, where the estimator's attitude is",
    )?;
    let (lat, lon, alt) = (
        column(global, "lat")?,
        column(global, "lon")?,
        column(global, "alt")?,
    );
    let (eph, epv) = (column(global, "eph")?, column(global, "epv")?);
    let ellipsoid = global.column("alt_ellipsoid");
    let height_source = match ellipsoid {
        Some(_) => HeightSource::Ellipsoidal,
        None if !gnss.is_empty() => HeightSource::MslPlusReceiverGeoid,
        None => return Err(
            "vehicle_global_position has no alt_ellipsoid and the log has no GNSS fix to give the geoid's height: the estimator's heights cannot be made ellipsoidal".into(),
        ),
    };
    let (vx, vy, vz) = (
        column(local, "vx")?,
        column(local, "vy")?,
        column(local, "vz")?,
    );
    let (evh, evv) = (local.column("evh"), local.column("evv"));
    let (tilt_var, heading_var) = (local.column("tilt_var"), local.column("heading_var"));
    let q = column(attitude, "q[0]")?;
    let mut poses: Vec<EstimatedPose> = Vec::with_capacity(global.rows.len());
    for row in &global.rows {
        // The estimator's states hold at the IMU sample they were propagated to.
        let t_us = sample_stamp_us(global, row);
        let t_ns = ns(t_us);
        if poses.last().is_some_and(|last| t_ns <= last.pose.t_ns) {
            continue;
        }
        let (Some(l), Some(a)) = (nearest(local, t_us), nearest(attitude, t_us)) else {
            continue;
        };
        let h_m = match ellipsoid {
            Some(i) => row[i],
            None => {
                let fix = nearest_fix(gnss, t_ns).ok_or("no GNSS fix")?;
                row[alt] + (fix.h_m - fix.msl_m)
            }
        };
        let rotation =
            UnitQuaternion::from_quaternion(Quaternion::new(a[q], a[q + 1], a[q + 2], a[q + 3]));
        let (roll, pitch, yaw) = rotation.euler_angles();
        poses.push(EstimatedPose {
            pose: TruthSample {
                t_ns,
                lat_deg: row[lat],
                lon_deg: row[lon],
                h_m,
                v_ned_mps: Vector3::new(l[vx], l[vy], l[vz]),
                rpy_deg: Vector3::new(roll, pitch, yaw).map(f64::to_degrees),
            },
            eph_m: row[eph],
            epv_m: row[epv],
            evh_mps: evh.map(|i| l[i]),
            evv_mps: evv.map(|i| l[i]),
            tilt_var_rad2: tilt_var.map(|i| l[i]),
            heading_var_rad2: heading_var.map(|i| l[i]),
        });
    }
    Ok((poses, Some(height_source)))
}

/// The row of `topic` nearest in time to `t_us`, where one lies within 0.5 s.
fn nearest(topic: &Topic, t_us: f64) -> Option<&[f64]> {
    let stamp = |row: &Vec<f64>| sample_stamp_us(topic, row);
    let after = topic.rows.partition_point(|r| stamp(r) < t_us);
    [after.checked_sub(1), Some(after)]
        .into_iter()
        .flatten()
        .filter_map(|i| topic.rows.get(i))
        .min_by(|a, b| (stamp(a) - t_us).abs().total_cmp(&(stamp(b) - t_us).abs()))
        .filter(|r| (stamp(r) - t_us).abs() <= 0.5e6)
        .map(Vec::as_slice)
}

fn nearest_fix(fixes: &[GnssFix], t_ns: i64) -> Option<&GnssFix> {
    let after = fixes.partition_point(|f| f.t_ns < t_ns);
    [after.checked_sub(1), Some(after)]
        .into_iter()
        .flatten()
        .filter_map(|i| fixes.get(i))
        .min_by_key(|f| (f.t_ns - t_ns).abs())
}

/// A camera's trigger or capture event.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraEvent {
    /// When the exposure was triggered (or captured), ns.
    pub t_ns: i64,
    /// The event's sequence number.
    pub seq: u32,
}

/// The camera events of `camera_capture`, or of `camera_trigger` where the log has no captures;
/// with the topic's name.
pub fn camera_events(ulog: &Ulog) -> Option<(&'static str, Vec<CameraEvent>)> {
    let (name, topic) = [("camera_capture", 0u8), ("camera_trigger", 0)]
        .into_iter()
        .find_map(|(name, id)| ulog.topic(name, id).map(|t| (name, t)))?;
    let seq = topic.column("seq");
    let mut events: Vec<CameraEvent> = Vec::new();
    for row in &topic.rows {
        let event = CameraEvent {
            t_ns: ns(row[0]),
            seq: seq.map_or(events.len() as u32, |i| row[i] as u32),
        };
        if events.last().is_none_or(|last| event.t_ns > last.t_ns) {
            events.push(event);
        }
    }
    Some((name, events))
}

fn present_topics(ulog: &Ulog) -> String {
    match ulog.topics.is_empty() {
        true => "none of those an import reads".into(),
        false => ulog
            .topics
            .iter()
            .map(|t| t.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
    }
}

//! The standard ROS 2 messages an import reads, decoded from CDR: `sensor_msgs/msg/Imu`,
//! `Image`, `CompressedImage`, `CameraInfo` and `NavSatFix`, each with its `std_msgs/Header`.

use super::cdr::{CdrError, CdrReader};

/// `std_msgs/msg/Header`'s stamp, nanoseconds.
fn header_stamp_ns(reader: &mut CdrReader<'_>) -> Result<i64, CdrError> {
    let sec = reader.i32("header.stamp.sec")?;
    let nanosec = reader.u32("header.stamp.nanosec")?;
    if nanosec >= 1_000_000_000 {
        return Err(format!(
            "header.stamp.nanosec is {nanosec}, not under a second"
        ));
    }
    reader.string("header.frame_id")?;
    Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
}

/// `sensor_msgs/msg/Imu`, in its frame (REP-103: x forward, y left, z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Imu {
    /// The header's stamp, ns.
    pub t_ns: i64,
    /// Orientation (x, y, z, w) and whether it is given (covariance[0] is not -1).
    pub orientation_xyzw: Option<[f64; 4]>,
    /// Angular velocity, rad/s.
    pub angular_velocity: [f64; 3],
    /// Linear acceleration (specific force), m/s^2.
    pub linear_acceleration: [f64; 3],
}

/// Decode a `sensor_msgs/msg/Imu`.
pub fn imu(message: &[u8]) -> Result<Imu, CdrError> {
    let mut r = CdrReader::new(message)?;
    let t_ns = header_stamp_ns(&mut r)?;
    let orientation: [f64; 4] = r.f64s("orientation")?;
    let orientation_covariance: [f64; 9] = r.f64s("orientation_covariance")?;
    let angular_velocity = r.f64s("angular_velocity")?;
    let _: [f64; 9] = r.f64s("angular_velocity_covariance")?;
    let linear_acceleration = r.f64s("linear_acceleration")?;
    let _: [f64; 9] = r.f64s("linear_acceleration_covariance")?;
    Ok(Imu {
        t_ns,
        orientation_xyzw: (orientation_covariance[0] != -1.0).then_some(orientation),
        angular_velocity,
        linear_acceleration,
    })
}

/// A frame's pixels as the message carried them.
#[derive(Clone, Debug, PartialEq)]
pub struct Picture {
    /// The header's stamp, ns.
    pub t_ns: i64,
    /// The pixels, 8-bit or 16-bit gray.
    pub image: image::DynamicImage,
}

/// Decode a `sensor_msgs/msg/Image` (mono8, mono16, bgr8, rgb8, bgra8, rgba8) to gray.
pub fn image(message: &[u8]) -> Result<Picture, CdrError> {
    let mut r = CdrReader::new(message)?;
    let t_ns = header_stamp_ns(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string("encoding")?;
    let big_endian = r.u8("is_bigendian")? != 0;
    let step = r.u32("step")? as usize;
    let data = r.bytes("data")?;
    let channels = match encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "bgr8" | "rgb8" | "8UC3" => 3,
        "bgra8" | "rgba8" | "8UC4" => 4,
        other => {
            return Err(format!(
                "image encoding {other:?} is not read (mono8, mono16, bgr8, rgb8, bgra8, rgba8 are)"
            ))
        }
    };
    let row_bytes = width as usize * channels;
    if step < row_bytes || data.len() < step * height as usize {
        return Err(format!(
            "a {width}x{height} {encoding} image needs {row_bytes}-byte rows, but step is {step} and data {} bytes",
            data.len()
        ));
    }
    let rows = (0..height as usize).map(|y| &data[y * step..y * step + row_bytes]);
    let packed: Vec<u8> = rows.flatten().copied().collect();
    let bad = || format!("a {width}x{height} {encoding} image's pixels do not fit its size");
    let image = match encoding.as_str() {
        "mono8" | "8UC1" => image::DynamicImage::ImageLuma8(
            image::GrayImage::from_raw(width, height, packed).ok_or_else(bad)?,
        ),
        "mono16" | "16UC1" => {
            let values: Vec<u16> = packed
                .chunks_exact(2)
                .map(|b| match big_endian {
                    true => u16::from_be_bytes([b[0], b[1]]),
                    false => u16::from_le_bytes([b[0], b[1]]),
                })
                .collect();
            image::DynamicImage::ImageLuma16(
                image::ImageBuffer::from_raw(width, height, values).ok_or_else(bad)?,
            )
        }
        _ => {
            // Colour to RGB first (OpenCV's bgr order turned around), then to gray.
            let rgb: Vec<u8> = packed
                .chunks_exact(channels)
                .flat_map(|p| match encoding.starts_with("bgr") {
                    true => [p[2], p[1], p[0]],
                    false => [p[0], p[1], p[2]],
                })
                .collect();
            let rgb = image::RgbImage::from_raw(width, height, rgb).ok_or_else(bad)?;
            image::DynamicImage::ImageLuma8(image::DynamicImage::ImageRgb8(rgb).into_luma8())
        }
    };
    Ok(Picture { t_ns, image })
}

/// Decode a `sensor_msgs/msg/CompressedImage` (JPEG or PNG) to gray.
pub fn compressed_image(message: &[u8]) -> Result<Picture, CdrError> {
    let mut r = CdrReader::new(message)?;
    let t_ns = header_stamp_ns(&mut r)?;
    let format = r.string("format")?;
    let data = r.bytes("data")?;
    let decoded = image::load_from_memory(data)
        .map_err(|e| format!("its {format:?} image does not decode: {e}"))?;
    let image = match decoded {
        image::DynamicImage::ImageLuma16(_) => decoded,
        other => image::DynamicImage::ImageLuma8(other.into_luma8()),
    };
    Ok(Picture { t_ns, image })
}

/// `sensor_msgs/msg/CameraInfo`'s intrinsics and distortion.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    /// Image size, pixels.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// The distortion model's name.
    pub distortion_model: String,
    /// Its coefficients.
    pub d: Vec<f64>,
    /// The camera matrix, row-major.
    pub k: [f64; 9],
}

/// Decode a `sensor_msgs/msg/CameraInfo`.
pub fn camera_info(message: &[u8]) -> Result<CameraInfo, CdrError> {
    let mut r = CdrReader::new(message)?;
    header_stamp_ns(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let distortion_model = r.string("distortion_model")?;
    let d = r.f64_sequence("d")?;
    let k = r.f64s("k")?;
    Ok(CameraInfo {
        width,
        height,
        distortion_model,
        d,
        k,
    })
}

/// `sensor_msgs/msg/NavSatFix`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavSatFix {
    /// The header's stamp, ns.
    pub t_ns: i64,
    /// -1 no fix, 0 fix, 1 SBAS, 2 ground-based augmentation.
    pub status: i8,
    /// Degrees.
    pub latitude_deg: f64,
    /// Degrees.
    pub longitude_deg: f64,
    /// Metres above the WGS-84 ellipsoid (the message's definition).
    pub altitude_m: f64,
    /// The position covariance's diagonal, east, north, up, m^2 (0 where unknown).
    pub variance_enu_m2: [f64; 3],
}

/// Decode a `sensor_msgs/msg/NavSatFix`.
pub fn nav_sat_fix(message: &[u8]) -> Result<NavSatFix, CdrError> {
    let mut r = CdrReader::new(message)?;
    let t_ns = header_stamp_ns(&mut r)?;
    let status = r.u8("status.status")? as i8;
    r.u16("status.service")?;
    let latitude_deg = r.f64("latitude")?;
    let longitude_deg = r.f64("longitude")?;
    let altitude_m = r.f64("altitude")?;
    let covariance: [f64; 9] = r.f64s("position_covariance")?;
    let covariance_type = r.u8("position_covariance_type")?;
    Ok(NavSatFix {
        t_ns,
        status,
        latitude_deg,
        longitude_deg,
        altitude_m,
        variance_enu_m2: match covariance_type {
            0 => [0.0; 3],
            _ => [covariance[0], covariance[4], covariance[8]],
        },
    })
}

/// `sensor_msgs/msg/FluidPressure`: a static pressure, Pa, and its variance, Pa^2 (0: unknown).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FluidPressure {
    /// The header's stamp, ns.
    pub t_ns: i64,
    /// Pa.
    pub pressure_pa: f64,
    /// Pa^2.
    pub variance_pa2: f64,
}

/// Decode a `sensor_msgs/msg/FluidPressure`.
pub fn fluid_pressure(message: &[u8]) -> Result<FluidPressure, CdrError> {
    let mut r = CdrReader::new(message)?;
    let t_ns = header_stamp_ns(&mut r)?;
    Ok(FluidPressure {
        t_ns,
        pressure_pa: r.f64("fluid_pressure")?,
        variance_pa2: r.f64("variance")?,
    })
}

//! What a plausible log holds, each bound stated once: values outside them are not an
//! aircraft's, and the filter would fly them into a wrong answer (or a NaN) without a word.
//! `check-log` and `fly` refuse them, naming the file and the field; `docs/run-log.md` lists
//! them.

use vanspr_camera::Camera;
use vanspr_inertial::RigidTransform;
use vanspr_ukf::Handoff;

/// The least accelerometer range, m/s^2: gravity, which it must measure at rest.
pub const LEAST_ACCELEROMETER_RANGE_MPS2: f64 = 9.80665;
/// The least gyroscope range, rad/s (10 deg/s).
pub const LEAST_GYROSCOPE_RANGE_RADPS: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// The longest lever arm from the body origin to a sensor, metres: larger than any aircraft.
pub const MOST_LEVER_ARM_M: f64 = 100.0;
/// The widest sigma of an angle, degrees: wider says nothing, and the filter's sigma points
/// would wrap around.
pub const MOST_ANGLE_SIGMA_DEG: f64 = 180.0;
/// The largest camera-to-IMU time shift, seconds, and its largest sigma: clocks further apart
/// are not synchronized, and their stamps must be aligned before a flight.
pub const MOST_TIMESHIFT_S: f64 = 60.0;
/// The widest handoff position sigma, metres.
pub const MOST_POSITION_SIGMA_M: f64 = 100_000.0;
/// The widest handoff velocity sigma, m/s.
pub const MOST_VELOCITY_SIGMA_MPS: f64 = 100.0;
/// The furthest handoff latitude from the equator, degrees: the NED mechanization's heading
/// is undefined at the poles.
pub const MOST_HANDOFF_LATITUDE_DEG: f64 = 89.0;
/// The handoff's WGS-84 ellipsoidal height range, metres: from below the Dead Sea's shore to
/// above any aircraft's ceiling.
pub const HANDOFF_HEIGHT_RANGE_M: (f64, f64) = (-1_000.0, 50_000.0);
/// The fastest handoff, m/s (about Mach 3).
pub const MOST_HANDOFF_SPEED_MPS: f64 = 1_000.0;
/// The most a lens's distortion scales a point's distance from the principal point, either
/// way, inside the image.
pub const MOST_DISTORTION_SCALE: f64 = 4.0;

/// The pressure altitudes an aircraft's barometer reads, metres: from below the Dead Sea to
/// 20 km, the top of the standard atmosphere's two lowest layers.
pub const PRESSURE_ALTITUDE_RANGE_M: (f64, f64) = (-1_000.0, 20_000.0);
/// The static pressures of that range, pascals (the standard atmosphere's, rounded outward).
pub const STATIC_PRESSURE_RANGE_PA: (f64, f64) = (5_000.0, 115_000.0);
/// The largest barometer noise or bias sigma, metres: a barometer worse says nothing of height.
pub const MOST_BARO_SIGMA_M: f64 = 1_000.0;
/// The largest barometer scale-error sigma (a ratio): 0.3 is 85 K off the standard.
pub const MOST_BARO_SCALE_SIGMA: f64 = 0.3;

/// `value` as a person reads it: 1e300 rather than three hundred digits.
fn shown(value: f64) -> String {
    match value.abs() {
        v if v != 0.0 && !(1e-3..1e6).contains(&v) => format!("{value:e}"),
        _ => format!("{value}"),
    }
}

/// A sensor's mounting holds a lever arm an aircraft can have.
pub(crate) fn lever_arm(t_bs: &RigidTransform) -> Result<(), String> {
    let arm_m = t_bs.translation_m.norm();
    match arm_m <= MOST_LEVER_ARM_M {
        true => Ok(()),
        false => Err(format!(
            "T_BS places the sensor {} m from the body origin, more than the {MOST_LEVER_ARM_M} m of any aircraft (the translation is metres, in the body frame)",
            shown(arm_m)
        )),
    }
}

/// The principal point lies inside the image.
pub(crate) fn principal_point(
    [_, _, cu, cv]: [f64; 4],
    [width, height]: [u32; 2],
) -> Result<(), String> {
    let inside = (0.0..=f64::from(width)).contains(&cu) && (0.0..=f64::from(height)).contains(&cv);
    match inside {
        true => Ok(()),
        false => Err(format!(
            "the principal point ({cu}, {cv}) px lies outside the {width}x{height} image (intrinsics are [fu, fv, cu, cv] in pixels)"
        )),
    }
}

/// The radial-tangential distortion describes a lens across the image: from the principal
/// point out to each corner, a point's distorted distance grows (the model can be inverted)
/// and stays within [`MOST_DISTORTION_SCALE`] of the undistorted one.
pub(crate) fn distortion(camera: &Camera, coefficients: &[f64]) -> Result<(), String> {
    let [width, height] = camera.size;
    let (fu, fv, cu, cv) = (camera.fu, camera.fv, camera.cu, camera.cv);
    const STEPS: usize = 200;
    for (u, v) in [
        (0.0, 0.0),
        (width as f64, 0.0),
        (0.0, height as f64),
        (width as f64, height as f64),
    ] {
        let corner = nalgebra::Vector2::new((u - cu) / fu, (v - cv) / fv);
        let mut last_radius = 0.0;
        for step in 1..=STEPS {
            let point = corner * (step as f64 / STEPS as f64);
            let radius = camera.distort_normalized(&point).norm();
            let scale = radius / point.norm();
            let lens_like = radius > last_radius
                && (1.0 / MOST_DISTORTION_SCALE..=MOST_DISTORTION_SCALE).contains(&scale);
            if !lens_like {
                return Err(format!(
                    "distortion_coefficients {coefficients:?} do not describe a lens across the image: toward the corner ({u}, {v}) px they {} (the radtan model must grow outward and scale distances by at most {MOST_DISTORTION_SCALE}x)",
                    match radius > last_radius {
                        true => format!("scale a point's distance by {scale:.3}"),
                        false => "fold back on themselves".to_string(),
                    }
                ));
            }
            last_radius = radius;
        }
    }
    Ok(())
}

/// A camera-to-IMU time shift is finite and within [`MOST_TIMESHIFT_S`].
pub(crate) fn timeshift(shift_s: f64) -> Result<(), String> {
    match shift_s.is_finite() && shift_s.abs() <= MOST_TIMESHIFT_S {
        true => Ok(()),
        false => Err(format!(
            "timeshift_cam_imu {shift_s} s is not a time shift within {MOST_TIMESHIFT_S} s: clocks further apart are not synchronized (align the stamps before the flight)"
        )),
    }
}

/// The handoff is an aircraft's: where, how fast and how well known it can be.
pub(crate) fn handoff(init: &Handoff) -> Result<(), String> {
    let (low, high) = HANDOFF_HEIGHT_RANGE_M;
    if init.lat_deg.abs() > MOST_HANDOFF_LATITUDE_DEG {
        return Err(format!(
            "[init] lat_deg {} is within {:.0} deg of a pole, where the NED mechanization's heading is undefined (flights within {MOST_HANDOFF_LATITUDE_DEG} deg of the equator)",
            init.lat_deg,
            90.0 - MOST_HANDOFF_LATITUDE_DEG
        ));
    }
    if !(low..=high).contains(&init.h_m) {
        return Err(format!(
            "[init] h_m {} m is not an aircraft's height ({low} to {high} m, WGS-84 ellipsoidal)",
            shown(init.h_m)
        ));
    }
    let speed = nalgebra::Vector3::from(init.vel_ned_mps).norm();
    if speed > MOST_HANDOFF_SPEED_MPS {
        return Err(format!(
            "[init] vel_ned_mps [{}] is {} m/s, faster than the {MOST_HANDOFF_SPEED_MPS} m/s of any aircraft",
            init.vel_ned_mps.map(shown).join(", "),
            shown(speed)
        ));
    }
    let [roll, pitch, yaw] = init.rpy_deg;
    if roll.abs() > 180.0 || pitch.abs() > 90.0 || yaw.abs() > 360.0 {
        return Err(format!(
            "[init] rpy_deg {:?} is not an attitude (roll within 180, pitch within 90, yaw within 360 deg)",
            init.rpy_deg
        ));
    }
    for (name, sigmas, most, unit) in [
        (
            "sigma_pos_ned_m",
            init.sigma_pos_ned_m,
            MOST_POSITION_SIGMA_M,
            "m",
        ),
        (
            "sigma_vel_ned_mps",
            init.sigma_vel_ned_mps,
            MOST_VELOCITY_SIGMA_MPS,
            "m/s",
        ),
        (
            "sigma_rpy_deg",
            init.sigma_rpy_deg,
            MOST_ANGLE_SIGMA_DEG,
            "deg",
        ),
    ] {
        if let Some(wide) = sigmas.iter().find(|s| **s > most) {
            return Err(format!(
                "[init] {name} {} {unit} is wider than {most} {unit}: a handoff that uncertain says nothing, and the filter cannot start from it",
                shown(*wide)
            ));
        }
    }
    Ok(())
}

/// A pressure altitude lies in [`PRESSURE_ALTITUDE_RANGE_M`].
pub(crate) fn pressure_altitude(h_m: f64) -> Result<(), String> {
    let (low, high) = PRESSURE_ALTITUDE_RANGE_M;
    match (low..=high).contains(&h_m) {
        true => Ok(()),
        false => Err(format!(
            "pressure altitude {} m is not an aircraft's ({low} to {high} m)",
            shown(h_m)
        )),
    }
}

/// A static pressure lies in [`STATIC_PRESSURE_RANGE_PA`].
pub(crate) fn static_pressure(p_pa: f64) -> Result<(), String> {
    let (low, high) = STATIC_PRESSURE_RANGE_PA;
    match (low..=high).contains(&p_pa) {
        true => Ok(()),
        false => Err(format!(
            "static pressure {} Pa is not the air an aircraft flies in ({low} to {high} Pa; is it in hPa or kPa?)",
            shown(p_pa)
        )),
    }
}

/// A barometer's scale-error sigma is a ratio below [`MOST_BARO_SCALE_SIGMA`].
pub(crate) fn baro_scale_sigma(sigma: f64) -> Result<(), String> {
    match sigma.is_finite() && (0.0..=MOST_BARO_SCALE_SIGMA).contains(&sigma) {
        true => Ok(()),
        false => Err(format!(
            "scale_sigma {} is not a ratio from 0 to {MOST_BARO_SCALE_SIGMA} (0.035 is a day 10 K off the standard atmosphere)",
            shown(sigma)
        )),
    }
}

/// A barometer's noise and bias sigmas are within [`MOST_BARO_SIGMA_M`].
pub(crate) fn baro_sensor(noise_m: f64, bias_sigma_m: f64) -> Result<(), String> {
    for (name, sigma) in [
        ("altitude_noise_m", noise_m),
        ("bias_sigma_m", bias_sigma_m),
    ] {
        if sigma > MOST_BARO_SIGMA_M {
            return Err(format!(
                "{name} {} m is wider than {MOST_BARO_SIGMA_M} m: such a barometer says nothing of height",
                shown(sigma)
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_real_lens_passes_and_a_hostile_one_is_named() {
        let (intrinsics, size) = ([1110.0, 1110.0, 400.0, 266.5], [800, 533]);
        let distortion = |intrinsics: [f64; 4], size: [u32; 2], d: &[f64]| {
            super::distortion(&crate::sensors::camera_model(intrinsics, size, d), d)
        };
        // The thesis's camera (table 4.4).
        assert!(distortion(intrinsics, size, &[-0.17362, 0.20613, 0.0, 0.0]).is_ok());
        assert!(distortion(intrinsics, size, &[0.0; 4]).is_ok());
        let err = distortion(intrinsics, size, &[1e12, 0.0, 0.0, 0.0]).expect_err("1e12");
        assert!(err.contains("scale a point's distance"), "{err}");
        let err = distortion(intrinsics, size, &[-3.0, 0.0, 0.0, 0.0]).expect_err("folds");
        assert!(err.contains("fold back"), "{err}");
        assert!(principal_point(intrinsics, size).is_ok());
        assert!(principal_point([1110.0, 1110.0, 900.0, 266.5], size).is_err());
        assert!(timeshift(0.012).is_ok() && timeshift(-10.0).is_ok());
        assert!(timeshift(f64::NAN).is_err() && timeshift(3600.0).is_err());
    }
}

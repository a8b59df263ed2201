//! The camera as mounted: its lens, its nominal mounting `T_BS`, and how the true mounting
//! differs from the nominal one.

use nalgebra::{Matrix3, Rotation3, Vector3};
use vanspr_camera::Camera;
use vanspr_runlog::{CameraSensor, RigidTransform};

/// A camera rig: the true lens, the nominal mount the log states, and the true misalignment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraRig {
    /// Lens and sensor (distortion included).
    pub camera: Camera,
    /// The mount written into `cam0/sensor.yaml`.
    pub nominal_mount: RigidTransform,
    /// The true mount's rotation relative to the nominal one, a body-frame rotation vector
    /// (R_true = Exp(r) R_nominal), radians.
    pub misalignment_rad: Vector3<f64>,
    /// Frame rate, Hz.
    pub rate_hz: f64,
}

/// Camera axes (OpenCV: x right, y down, z forward) in body axes for a camera looking along
/// the nose, depressed `depression_deg` below it.
pub fn forward_camera_rotation(depression_deg: f64) -> Matrix3<f64> {
    let level = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    Rotation3::from_euler_angles(0.0, -depression_deg.to_radians(), 0.0).matrix() * level
}

impl CameraRig {
    /// The thesis's flight camera (2.9, 4.2.2, tables 4.4, 5.2.1): 800 x 533 px over a 38 x
    /// 26 degree field, plumb-bob distortion of table 4.4, 3 fps, mounted 12.5 degrees nose
    /// down 2 m ahead of and 0.5 m below the IMU, misaligned by -0.3 / -0.1 / -0.7 degrees in
    /// yaw / pitch / roll.
    pub fn thesis() -> Self {
        let fu = 400.0 / 19f64.to_radians().tan();
        let camera = Camera {
            fu,
            fv: fu,
            cu: 399.5,
            cv: 266.0,
            k: [-0.173_620, 0.206_130, 0.0],
            p: [0.001_160, 0.000_014],
            size: [800, 533],
        };
        let misalignment = Rotation3::from_euler_angles(
            (-0.7f64).to_radians(),
            (-0.1f64).to_radians(),
            (-0.3f64).to_radians(),
        );
        Self {
            camera,
            nominal_mount: RigidTransform {
                rot_s_to_b: forward_camera_rotation(12.5),
                translation_m: Vector3::new(2.0, 0.0, 0.5),
            },
            misalignment_rad: misalignment.scaled_axis(),
            rate_hz: 3.0,
        }
    }

    /// The true camera-to-body rotation.
    pub fn true_rot_c_to_b(&self) -> Matrix3<f64> {
        Rotation3::new(self.misalignment_rad).matrix() * self.nominal_mount.rot_s_to_b
    }

    /// `cam0/sensor.yaml` for this rig, with the time-shift prior and stamp jitter stated.
    pub fn sensor(&self, timeshift_prior_s: f64, jitter_s: f64) -> CameraSensor {
        let c = &self.camera;
        CameraSensor {
            rate_hz: self.rate_hz,
            resolution: c.size,
            intrinsics: [c.fu, c.fv, c.cu, c.cv],
            distortion_coefficients: vec![c.k[0], c.k[1], c.p[0], c.p[1], c.k[2]],
            t_bs: self.nominal_mount,
            timeshift_cam_imu_s: Some(timeshift_prior_s),
            timestamp_jitter_s: Some(jitter_s),
            timeshift_cam_imu_sigma_s: None,
            t_bs_rotation_sigma_deg: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_forward_camera_looks_along_the_nose_and_down() {
        let r = forward_camera_rotation(12.5);
        let axis = r * Vector3::z();
        assert!(
            (axis - Vector3::new(12.5f64.to_radians().cos(), 0.0, 12.5f64.to_radians().sin()))
                .norm()
                < 1e-15
        );
        assert!(
            (r * Vector3::x() - Vector3::y()).norm() < 1e-15,
            "image right is the right wing"
        );
        assert!((r.determinant() - 1.0).abs() < 1e-15);
    }
}

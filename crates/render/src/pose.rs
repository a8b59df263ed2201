//! Where the camera is and how it is turned, in the package's local frame.

use nalgebra::{Matrix3, Rotation3, Vector3};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};

/// A camera pose in a world's local NED frame: the eye in f64 metres (so that precision holds
/// kilometres from the origin) and the rotation from the OpenCV camera frame to the local frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewPose {
    /// The camera centre, local NED metres.
    pub eye_local_m: Vector3<f64>,
    /// C_local_cam: camera-frame vectors into the local frame.
    pub rot_cam_to_local: Matrix3<f64>,
}

/// A body pose in the run-log conventions: WGS-84 position (ellipsoidal height) and the
/// roll, pitch, yaw of the body (x forward, y right, z down) in the NED frame at the body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyPose {
    /// Position.
    pub position: Geodetic,
    /// Roll, pitch, yaw, radians (Z-Y-X order: C_n_b = Rz(yaw) Ry(pitch) Rx(roll)).
    pub rpy_rad: Vector3<f64>,
}

impl ViewPose {
    /// The pose of a camera mounted on a body: `rot_cam_to_body` and `lever_body_m` are the
    /// camera's `T_BS` (rotation and camera centre in the body frame).
    pub fn from_body(
        frame: &LocalTangentFrame,
        body: &BodyPose,
        rot_cam_to_body: &Matrix3<f64>,
        lever_body_m: &Vector3<f64>,
    ) -> Self {
        let rot_body_to_ned =
            *Rotation3::from_euler_angles(body.rpy_rad.x, body.rpy_rad.y, body.rpy_rad.z).matrix();
        let rot_ned_to_local = frame.rot_ned_at_to_local(&body.position);
        let rot_body_to_local = rot_ned_to_local * rot_body_to_ned;
        Self {
            eye_local_m: frame.ned_of(&body.position) + rot_body_to_local * lever_body_m,
            rot_cam_to_local: rot_body_to_local * rot_cam_to_body,
        }
    }

    /// A camera at `eye_local_m` looking along `forward` (local NED), rolled so that image
    /// right is horizontal (image down then points as far down as the view allows).
    pub fn looking_along(eye_local_m: Vector3<f64>, forward: Vector3<f64>) -> Self {
        let z = forward.normalize();
        let x = Vector3::z().cross(&z).normalize();
        Self {
            eye_local_m,
            rot_cam_to_local: Matrix3::from_columns(&[x, z.cross(&x), z]),
        }
    }

    /// A local-frame point in the camera frame.
    pub fn to_camera(&self, p_local_m: &Vector3<f64>) -> Vector3<f64> {
        self.rot_cam_to_local.transpose() * (p_local_m - self.eye_local_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_body_with_a_forward_camera_looks_north_with_image_down_toward_the_ground() {
        let origin = Geodetic::from_degrees(35.0, -120.0, 100.0);
        let frame = LocalTangentFrame::new(origin);
        // Camera z forward = body x, camera x right = body y, camera y down = body z.
        let rot_cam_to_body = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let body = BodyPose {
            position: origin,
            rpy_rad: Vector3::zeros(),
        };
        let pose = ViewPose::from_body(
            &frame,
            &body,
            &rot_cam_to_body,
            &Vector3::new(2.0, 0.0, 0.0),
        );
        assert!((pose.eye_local_m - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-9);
        assert!(
            (pose.rot_cam_to_local * Vector3::z() - Vector3::x()).norm() < 1e-12,
            "optical axis north"
        );
        assert!(
            (pose.rot_cam_to_local * Vector3::y() - Vector3::z()).norm() < 1e-12,
            "image down is down"
        );
        // Yawed 90 degrees right, the camera looks east.
        let body = BodyPose {
            position: origin,
            rpy_rad: Vector3::new(0.0, 0.0, 90f64.to_radians()),
        };
        let pose = ViewPose::from_body(&frame, &body, &rot_cam_to_body, &Vector3::zeros());
        assert!((pose.rot_cam_to_local * Vector3::z() - Vector3::y()).norm() < 1e-12);
        let ahead = pose.to_camera(&Vector3::new(0.0, 50.0, 0.0));
        assert!((ahead - Vector3::new(0.0, 0.0, 50.0)).norm() < 1e-9);
        // The same view built by looking east from the same eye.
        let east = ViewPose::looking_along(pose.eye_local_m, Vector3::y());
        assert!((east.rot_cam_to_local - pose.rot_cam_to_local).norm() < 1e-12);
    }
}

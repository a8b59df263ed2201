//! Euler angles, skew matrices and the rotation-vector map.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The cross-product matrix: skew(a) b = a x b.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// C_b^n from roll, pitch, yaw (radians): Rz(yaw) Ry(pitch) Rx(roll), thesis 3.12-3.15.
pub fn rot_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    Rotation3::from_euler_angles(roll, pitch, yaw)
}

/// Quaternion form of [`rot_from_rpy`].
pub fn quat_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// Roll, pitch, yaw (radians) of a body-to-NED rotation; yaw in [0, 2π).
pub fn rpy_from_quat(q_b_to_n: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (roll, pitch, yaw) = q_b_to_n.euler_angles();
    Vector3::new(roll, pitch, yaw.rem_euclid(std::f64::consts::TAU))
}

/// Roll, pitch, yaw in degrees, yaw in [0, 360), as run logs write them.
pub fn rpy_deg_from_quat(q_b_to_n: &UnitQuaternion<f64>) -> Vector3<f64> {
    rpy_from_quat(q_b_to_n).map(f64::to_degrees)
}

/// The body rates produced by Euler-angle rates (ZYX order).
///
/// # Units
/// angles radians, rates rad/s; result is ω_nb^b.
pub fn body_rate_from_euler_rates(rpy: &Vector3<f64>, rpy_rate: &Vector3<f64>) -> Vector3<f64> {
    let (sr, cr) = rpy.x.sin_cos();
    let (sp, cp) = rpy.y.sin_cos();
    let (droll, dpitch, dyaw) = (rpy_rate.x, rpy_rate.y, rpy_rate.z);
    Vector3::new(
        droll - dyaw * sp,
        dpitch * cr + dyaw * sr * cp,
        -dpitch * sr + dyaw * cr * cp,
    )
}

/// The attitude error ψ (rotation vector in NED) with C_true = Exp(ψ) C_estimate.
pub fn attitude_error(
    q_true: &UnitQuaternion<f64>,
    q_estimate: &UnitQuaternion<f64>,
) -> Vector3<f64> {
    (q_true * q_estimate.inverse()).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_order_is_yaw_then_pitch_then_roll() {
        let (r, p, y) = (0.3f64, -0.2f64, 2.5f64);
        let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, r.cos(), -r.sin(), 0.0, r.sin(), r.cos());
        let ry = Matrix3::new(p.cos(), 0.0, p.sin(), 0.0, 1.0, 0.0, -p.sin(), 0.0, p.cos());
        let rz = Matrix3::new(y.cos(), -y.sin(), 0.0, y.sin(), y.cos(), 0.0, 0.0, 0.0, 1.0);
        assert!((rot_from_rpy(r, p, y).matrix() - rz * ry * rx).norm() < 1e-15);
        let back = rpy_from_quat(&quat_from_rpy(r, p, y));
        assert!((back - Vector3::new(r, p, y)).norm() < 1e-14);
    }

    #[test]
    fn nose_points_along_yaw_and_pitch() {
        // Body x (the nose) at yaw 90 deg, pitch +10 deg points east and up (negative down).
        let nose = rot_from_rpy(0.0, 10f64.to_radians(), 90f64.to_radians()) * Vector3::x();
        assert!(
            (nose - Vector3::new(0.0, 10f64.to_radians().cos(), -10f64.to_radians().sin())).norm()
                < 1e-15
        );
    }

    #[test]
    fn euler_rates_match_a_numerical_derivative_of_the_rotation() {
        let angles = |t: f64| Vector3::new(0.2 * t.sin(), -0.1 + 0.05 * t, 1.0 + 0.3 * t * t);
        let rates = |t: f64| Vector3::new(0.2 * t.cos(), 0.05, 0.6 * t);
        let t = 0.7;
        let h = 1e-5;
        // Quaternions, not matrices: a rotation matrix's angle comes from acos of its trace,
        // which keeps only half the digits of a small angle.
        let rot = |t: f64| {
            let a = angles(t);
            quat_from_rpy(a.x, a.y, a.z)
        };
        // ω_nb^b from C(t - h)^T C(t + h) ≈ Exp(2 h ω), central form.
        let numeric = (rot(t - h).inverse() * rot(t + h)).scaled_axis() / (2.0 * h);
        let analytic = body_rate_from_euler_rates(&angles(t), &rates(t));
        assert!(
            (numeric - analytic).norm() < 1e-8,
            "{numeric} vs {analytic}"
        );
    }

    #[test]
    fn attitude_error_follows_the_stated_convention() {
        let est = quat_from_rpy(0.1, 0.2, 0.3);
        let psi = Vector3::new(1e-3, -2e-3, 5e-3);
        let truth = UnitQuaternion::from_scaled_axis(psi) * est;
        assert!((attitude_error(&truth, &est) - psi).norm() < 1e-15);
    }
}

//! Plain sensor types the mechanization consumes: an IMU row and a sensor's mounting. The
//! run-log crate reads them from files; nothing here knows a file format.

use nalgebra::{Matrix3, Matrix4, Vector3};

/// Why a 4x4 matrix is not a sensor mounting.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MountError {
    /// A value is NaN or infinite.
    #[error("T_BS holds a NaN or infinite value")]
    NonFinite,
    /// The last row is not 0 0 0 1.
    #[error("T_BS's last row must be 0 0 0 1")]
    LastRow,
    /// The rotation block is scaled, sheared or reflected.
    #[error("T_BS's rotation is not a proper rotation (|R^T R - I| = {orthogonality:.2e}, det = {determinant:.6})")]
    NotARotation {
        /// Largest element of |R^T R - I|.
        orthogonality: f64,
        /// det R.
        determinant: f64,
    },
}

/// A sensor's mounting: p_B = R p_S + t, from EuRoC's `T_BS`.
///
/// # Units
/// `translation_m` is the sensor's lever arm in the body frame, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidTransform {
    /// Rotation from the sensor frame to the body frame, C_s^b.
    pub rot_s_to_b: Matrix3<f64>,
    /// Position of the sensor's origin in the body frame.
    pub translation_m: Vector3<f64>,
}

impl RigidTransform {
    /// The identity mounting.
    pub fn identity() -> Self {
        Self {
            rot_s_to_b: Matrix3::identity(),
            translation_m: Vector3::zeros(),
        }
    }

    /// Validate a 4x4 homogeneous matrix as a rigid transform: orthonormal rotation with
    /// determinant +1 (to 1e-6) and a last row of 0 0 0 1.
    pub fn from_matrix(m: &Matrix4<f64>) -> Result<Self, MountError> {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(MountError::NonFinite);
        }
        let last_row_ok =
            (m[(3, 0)].abs() + m[(3, 1)].abs() + m[(3, 2)].abs() + (m[(3, 3)] - 1.0).abs()) < 1e-9;
        if !last_row_ok {
            return Err(MountError::LastRow);
        }
        let rot: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let orthogonality = (rot.transpose() * rot - Matrix3::identity()).abs().max();
        if orthogonality > 1e-6 || (rot.determinant() - 1.0).abs() > 1e-6 {
            return Err(MountError::NotARotation {
                orthogonality,
                determinant: rot.determinant(),
            });
        }
        Ok(Self {
            rot_s_to_b: rot,
            translation_m: m.fixed_view::<3, 1>(0, 3).into_owned(),
        })
    }

    /// The 4x4 homogeneous matrix.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rot_s_to_b);
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&self.translation_m);
        m
    }

    /// Whether the mounting is exactly the identity.
    pub fn is_identity(&self) -> bool {
        *self == Self::identity()
    }
}

/// One IMU row: the mean angular rate and mean specific force over the interval
/// `[interval_start_ns, t_ns]`, in the sensor frame (increments divided by the interval).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    /// End of the interval: the row's timestamp.
    pub t_ns: i64,
    /// Start of the interval: the previous row's timestamp, or the handoff for the first row.
    pub interval_start_ns: i64,
    /// Angular rate of the sensor with respect to inertial space, rad/s.
    pub w_radps: Vector3<f64>,
    /// Specific force, m/s^2.
    pub f_mps2: Vector3<f64>,
}

impl ImuSample {
    /// The interval the row integrates over, seconds.
    pub fn dt_s(&self) -> f64 {
        (self.t_ns - self.interval_start_ns) as f64 * 1e-9
    }
}

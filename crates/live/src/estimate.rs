//! The filter's estimate as a live output serves it: taken from the filter after a step or an
//! update, and carried forward along the IMU rows that arrived since (the filter may be busy
//! with a frame), by the same strapdown mechanization the filter's sigma points run.

use nalgebra::{Matrix3, Matrix6, SMatrix, UnitQuaternion, Vector3};
use vanspr_flight::realtime::Health;
use vanspr_geodesy::Geodetic;
use vanspr_inertial::{ImuCorrections, ImuSample, NavState, RigidTransform, RowHistory, Strapdown};
use vanspr_ukf::{StateLayout, Ukf};

/// What the output needs of the filter at one instant.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// The mean navigation state (its time is the last IMU row propagated).
    pub nav: NavState,
    /// The mean sensor corrections.
    pub imu: ImuCorrections,
    /// The IMU's mount.
    pub mount: RigidTransform,
    /// The last rows propagated.
    pub history: RowHistory,
    /// Covariance of position (NED, m), velocity (NED, m/s) and attitude error (a rotation
    /// vector in NED, rad).
    pub cov_nav: SMatrix<f64, 9, 9>,
    /// Variance of the gyro bias per sensor axis, (rad/s)^2.
    pub gyro_bias_var: Vector3<f64>,
    /// How far it can be trusted.
    pub health: Health,
}

impl Snapshot {
    /// The filter's estimate now.
    pub fn of(filter: &Ukf, health: Health) -> Self {
        let p = filter.covariance();
        let cov_nav =
            SMatrix::<f64, 9, 9>::from_fn(|i, j| p[(StateLayout::POS + i, StateLayout::POS + j)]);
        let g = StateLayout::GYRO_BIAS;
        let mean = filter.mean();
        Self {
            nav: mean.nav,
            imu: mean.imu,
            mount: *filter.mount(),
            history: filter.history(),
            cov_nav,
            gyro_bias_var: Vector3::new(p[(g, g)], p[(g + 1, g + 1)], p[(g + 2, g + 2)]),
            health,
        }
    }
}

/// One solution as served: where, how fast, which way, how well known, and how old its
/// filter estimate is.
#[derive(Clone, Debug)]
pub struct LiveFix {
    /// Its time, ns, on the run's clock.
    pub t_ns: i64,
    /// Position, WGS-84 ellipsoidal height.
    pub pos: Geodetic,
    /// Velocity, NED, m/s.
    pub v_ned_mps: Vector3<f64>,
    /// Body (FRD) to NED.
    pub q_b_to_n: UnitQuaternion<f64>,
    /// Angular rate of the body, body axes, rad/s (the last row's, bias removed).
    pub w_body_radps: Vector3<f64>,
    /// Covariance of velocity, NED, (m/s)^2.
    pub cov_vel_ned: Matrix3<f64>,
    /// Covariance of position (NED) and attitude error in body axes (for small roll and
    /// pitch, the errors of roll, pitch and yaw), m and rad.
    pub cov_pose: Matrix6<f64>,
    /// Variance of the body rates, (rad/s)^2: the gyro bias's.
    pub rate_var: Vector3<f64>,
    /// How far it can be trusted.
    pub health: Health,
    /// How far past the filter's estimate it was carried along the IMU, s (0: the filter's).
    pub carried_s: f64,
}

/// The fix at the last of `rows` (in time order): `snapshot` carried forward through every row
/// after its time
/// (none: the filter's own estimate). The covariance is the filter's at the snapshot: over the
/// fraction of a second a frame takes, the inertial error grows by far less than it.
pub fn carry_forward(snapshot: &Snapshot, rows: &[ImuSample]) -> LiveFix {
    // The rows are in time order: those after the snapshot are found, not scanned for.
    let after = &rows[rows.partition_point(|r| r.t_ns <= snapshot.nav.t_ns)..];
    let mut ins = Strapdown::resume(snapshot.nav, snapshot.mount, snapshot.imu, snapshot.history);
    for row in after {
        ins.step(row);
    }
    let nav = *ins.state();
    let last = after.last().or(snapshot.history.last.as_ref());
    let w_body_radps = last.map_or_else(Vector3::zeros, |row| {
        snapshot.mount.rot_s_to_b * (row.w_radps - snapshot.imu.gyro_bias_radps)
    });
    let rot_n_to_b: Matrix3<f64> = *nav.q_b_to_n.inverse().to_rotation_matrix().matrix();
    let p = &snapshot.cov_nav;
    let mut transform = SMatrix::<f64, 6, 9>::zeros();
    transform
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    transform
        .fixed_view_mut::<3, 3>(3, 6)
        .copy_from(&rot_n_to_b);
    let cov_pose = transform * p * transform.transpose();
    let rot_s_to_b = snapshot.mount.rot_s_to_b;
    let rate_cov =
        rot_s_to_b * Matrix3::from_diagonal(&snapshot.gyro_bias_var) * rot_s_to_b.transpose();
    LiveFix {
        t_ns: nav.t_ns,
        pos: nav.pos,
        v_ned_mps: nav.v_ned_mps,
        q_b_to_n: nav.q_b_to_n,
        w_body_radps,
        cov_vel_ned: p.fixed_view::<3, 3>(3, 3).into_owned(),
        cov_pose,
        rate_var: rate_cov.diagonal(),
        health: snapshot.health,
        carried_s: (nav.t_ns - snapshot.nav.t_ns) as f64 * 1e-9,
    }
}

impl LiveFix {
    /// Covariance of position, NED, m^2: `cov_pose`'s first block.
    pub fn cov_pos_ned_m2(&self) -> Matrix3<f64> {
        self.cov_pose.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// 1-sigma north, east and down, m.
    pub fn sigma_ned_m(&self) -> Vector3<f64> {
        self.cov_pos_ned_m2().diagonal().map(|v| v.max(0.0).sqrt())
    }

    /// Horizontal accuracy, m: the root of the horizontal covariance's larger eigenvalue
    /// (the 1-sigma semi-major axis).
    pub fn horizontal_sigma_m(&self) -> f64 {
        let (major, _, _) = self.error_ellipse();
        major
    }

    /// Vertical accuracy, m (1 sigma).
    pub fn vertical_sigma_m(&self) -> f64 {
        self.cov_pose[(2, 2)].max(0.0).sqrt()
    }

    /// Speed accuracy, m/s: the 1-sigma of the ground speed along the velocity (the
    /// horizontal velocity sigma's larger axis when standing still).
    pub fn speed_sigma_mps(&self) -> f64 {
        let v = self.v_ned_mps.xy();
        let c = self.cov_vel_ned.fixed_view::<2, 2>(0, 0).into_owned();
        if v.norm() > 0.1 {
            let u = v / v.norm();
            u.dot(&(c * u)).max(0.0).sqrt()
        } else {
            c.symmetric_eigenvalues().max().max(0.0).sqrt()
        }
    }

    /// The horizontal 1-sigma error ellipse: semi-major and semi-minor axes (m) and the
    /// semi-major axis's bearing from true north, degrees in [0, 180).
    pub fn error_ellipse(&self) -> (f64, f64, f64) {
        let (a, b, c) = (
            self.cov_pose[(0, 0)],
            self.cov_pose[(1, 1)],
            self.cov_pose[(0, 1)],
        );
        let mean = 0.5 * (a + b);
        let half_diff = (0.25 * (a - b) * (a - b) + c * c).sqrt();
        let major = (mean + half_diff).max(0.0).sqrt();
        let minor = (mean - half_diff).max(0.0).sqrt();
        let bearing = (0.5 * (2.0 * c).atan2(a - b))
            .to_degrees()
            .rem_euclid(180.0);
        (major, minor, bearing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix_with(cov_pos: Matrix3<f64>) -> LiveFix {
        LiveFix {
            t_ns: 0,
            pos: Geodetic::from_degrees(35.0, -120.0, 100.0),
            v_ned_mps: Vector3::new(30.0, 40.0, 0.0),
            q_b_to_n: UnitQuaternion::identity(),
            w_body_radps: Vector3::zeros(),
            cov_vel_ned: Matrix3::from_diagonal(&Vector3::new(0.09, 0.16, 0.01)),
            cov_pose: {
                let mut pose = Matrix6::identity();
                pose.fixed_view_mut::<3, 3>(0, 0).copy_from(&cov_pos);
                pose
            },
            rate_var: Vector3::zeros(),
            health: Health::Aided,
            carried_s: 0.0,
        }
    }

    #[test]
    fn the_error_ellipse_of_a_covariance_along_northeast_lies_at_45_degrees() {
        // Variance 5 along the north-east diagonal, 1 across it.
        let cov = Matrix3::new(3.0, 2.0, 0.0, 2.0, 3.0, 0.0, 0.0, 0.0, 4.0);
        let (major, minor, bearing) = fix_with(cov).error_ellipse();
        assert!((major - 5f64.sqrt()).abs() < 1e-12);
        assert!((minor - 1.0).abs() < 1e-12);
        assert!((bearing - 45.0).abs() < 1e-9);
        assert!((fix_with(cov).vertical_sigma_m() - 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_speed_sigma_is_the_velocity_covariance_along_the_track() {
        // Track along (0.6, 0.8): 0.36 * 0.09 + 0.64 * 0.16 = 0.1348.
        let fix = fix_with(Matrix3::identity());
        assert!((fix.speed_sigma_mps() - 0.1348f64.sqrt()).abs() < 1e-12);
    }
}

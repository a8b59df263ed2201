//! What capture needs of the filter's prediction at a frame's capture time.

use nalgebra::Matrix3;
use vanspr_render::BodyPose;

/// The filter's predicted body pose, its position covariance and its largest attitude sigma.
#[derive(Clone, Copy, Debug)]
pub struct Prediction {
    /// The body's predicted pose.
    pub body: BodyPose,
    /// Its position covariance, north east down, m².
    pub cov_ned_m2: Matrix3<f64>,
    /// Its largest attitude sigma, radians.
    pub sigma_att_rad: f64,
}

impl Prediction {
    /// Its north and east position sigmas, metres.
    pub fn sigma_ne_m(&self) -> [f64; 2] {
        [0, 1].map(|k| self.cov_ned_m2[(k, k)].max(0.0).sqrt())
    }

    /// Its down position sigma, metres.
    pub fn sigma_down_m(&self) -> f64 {
        self.cov_ned_m2[(2, 2)].max(0.0).sqrt()
    }
}

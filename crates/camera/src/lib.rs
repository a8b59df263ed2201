//! The camera model of VANSPR: an OpenCV pinhole camera with radial-tangential ("radtan",
//! plumb-bob) distortion, as `cam0/sensor.yaml` states it.
//!
//! - [`Camera`]: intrinsics fu, fv, cu, cv and distortion k1 k2 p1 p2 k3 in OpenCV's order and
//!   formulas; [`Camera::project`] (camera frame to distorted pixel), [`Camera::project_ideal`]
//!   (to the undistorted pixel of the same camera without distortion, which renders use),
//!   [`Camera::undistort`] (distorted to ideal pixel, by Newton's method) and
//!   [`Camera::ray`] (a pixel's viewing direction).
//! - [`Camera::rescaled`]: intrinsics of a resampled image, by the spec's pixel-centre rule
//!   c' = (c + 0.5) s − 0.5.
//!
//! Frame: OpenCV, x right, y down, z along the optical axis; (0, 0) is the centre of the
//! top-left pixel (`docs/conventions.md`).
#![deny(missing_docs)]

use nalgebra::{Matrix2, Vector2, Vector3};

/// A pinhole camera with radial-tangential distortion.
///
/// # Units
/// Focal lengths and principal point in pixels; distortion coefficients are dimensionless
/// (on normalized image coordinates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length along u.
    pub fu: f64,
    /// Focal length along v.
    pub fv: f64,
    /// Principal point u.
    pub cu: f64,
    /// Principal point v.
    pub cv: f64,
    /// Radial k1, k2, k3.
    pub k: [f64; 3],
    /// Tangential p1, p2.
    pub p: [f64; 2],
    /// Image width and height, pixels.
    pub size: [u32; 2],
}

impl Camera {
    /// The same camera without distortion.
    pub fn ideal(&self) -> Self {
        Self {
            k: [0.0; 3],
            p: [0.0; 2],
            ..*self
        }
    }

    /// Distortion of normalized coordinates (OpenCV's formula).
    pub fn distort_normalized(&self, xn: &Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (xn.x, xn.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k[0] + r2 * (self.k[1] + r2 * self.k[2]));
        let [p1, p2] = self.p;
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of [`Camera::distort_normalized`].
    fn distortion_jacobian(&self, xn: &Vector2<f64>) -> Matrix2<f64> {
        let (x, y) = (xn.x, xn.y);
        let r2 = x * x + y * y;
        let [k1, k2, k3] = self.k;
        let [p1, p2] = self.p;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let d_radial_d_r2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        Matrix2::new(
            radial + 2.0 * x * x * d_radial_d_r2 + 2.0 * p1 * y + 6.0 * p2 * x,
            2.0 * x * y * d_radial_d_r2 + 2.0 * p1 * x + 2.0 * p2 * y,
            2.0 * x * y * d_radial_d_r2 + 2.0 * p1 * x + 2.0 * p2 * y,
            radial + 2.0 * y * y * d_radial_d_r2 + 6.0 * p1 * y + 2.0 * p2 * x,
        )
    }

    fn pixel_of(&self, xn: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.fu * xn.x + self.cu, self.fv * xn.y + self.cv)
    }

    fn normalized_of(&self, px: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((px.x - self.cu) / self.fu, (px.y - self.cv) / self.fv)
    }

    /// The distorted pixel of a point in the camera frame; None behind the camera.
    pub fn project(&self, p_in_c: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p_in_c.z > 0.0).then(|| self.pixel_of(&self.distort_normalized(&(p_in_c.xy() / p_in_c.z))))
    }

    /// The ideal (undistorted) pixel of a point in the camera frame; None behind the camera.
    pub fn project_ideal(&self, p_in_c: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p_in_c.z > 0.0).then(|| self.pixel_of(&(p_in_c.xy() / p_in_c.z)))
    }

    /// d(ideal pixel) / d(point in the camera frame), 2x3, for projecting a point's position
    /// uncertainty into the image.
    pub fn ideal_jacobian(&self, p_in_c: &Vector3<f64>) -> nalgebra::Matrix2x3<f64> {
        let z = p_in_c.z;
        nalgebra::Matrix2x3::new(
            self.fu / z,
            0.0,
            -self.fu * p_in_c.x / (z * z),
            0.0,
            self.fv / z,
            -self.fv * p_in_c.y / (z * z),
        )
    }

    /// The ideal pixel whose distorted image is `distorted_px`: Newton's method on the
    /// distortion, converged to 1e-12 in normalized coordinates (about 1e-9 px). None when it
    /// does not converge (far outside the calibrated field).
    pub fn undistort(&self, distorted_px: &Vector2<f64>) -> Option<Vector2<f64>> {
        let target = self.normalized_of(distorted_px);
        let mut xn = target;
        for _ in 0..30 {
            let residual = self.distort_normalized(&xn) - target;
            if residual.norm() < 1e-12 {
                return Some(self.pixel_of(&xn));
            }
            xn -= self.distortion_jacobian(&xn).try_inverse()? * residual;
        }
        None
    }

    /// The unit viewing direction, camera frame, of a distorted pixel.
    pub fn ray(&self, distorted_px: &Vector2<f64>) -> Option<Vector3<f64>> {
        let ideal = self.normalized_of(&self.undistort(distorted_px)?);
        Some(Vector3::new(ideal.x, ideal.y, 1.0).normalize())
    }

    /// Whether a pixel lies inside the image (pixel centres from 0 to size − 1, plus half a
    /// pixel of border).
    pub fn contains(&self, px: &Vector2<f64>) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < self.size[0] as f64 - 0.5
            && px.y < self.size[1] as f64 - 0.5
    }

    /// The camera of the same lens for an image resampled by `scale` (0.5 halves it): focal
    /// lengths scale, and the principal point follows the pixel-centre rule
    /// c' = (c + 0.5) scale − 0.5. Distortion, on normalized coordinates, is unchanged.
    pub fn rescaled(&self, scale: f64) -> Self {
        Self {
            fu: self.fu * scale,
            fv: self.fv * scale,
            cu: (self.cu + 0.5) * scale - 0.5,
            cv: (self.cv + 0.5) * scale - 0.5,
            size: [
                (self.size[0] as f64 * scale).round() as u32,
                (self.size[1] as f64 * scale).round() as u32,
            ],
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thesis's flight camera: 800 px across its 38-degree field, distortion of table 4.4.
    fn thesis_camera() -> Camera {
        let fu = 400.0 / 19f64.to_radians().tan();
        Camera {
            fu,
            fv: fu,
            cu: 399.5,
            cv: 266.0,
            k: [-0.173_620, 0.206_130, 0.0],
            p: [0.001_160, 0.000_014],
            size: [800, 533],
        }
    }

    #[test]
    fn undistort_inverts_distort_over_the_whole_image() {
        let cam = thesis_camera();
        let ideal = cam.ideal();
        let mut worst: f64 = 0.0;
        for v in (0..533).step_by(13) {
            for u in (0..800).step_by(13) {
                let px = Vector2::new(u as f64, v as f64);
                let undistorted = cam.undistort(&px).expect("converges inside the image");
                // Back through the ideal camera's ray and the distorted projection.
                let ray = Vector3::new(
                    (undistorted.x - ideal.cu) / ideal.fu,
                    (undistorted.y - ideal.cv) / ideal.fv,
                    1.0,
                );
                worst = worst.max((cam.project(&ray).expect("in front") - px).norm());
            }
        }
        assert!(worst < 1e-4, "worst round trip {worst} px");
    }

    #[test]
    fn the_optical_axis_hits_the_principal_point_with_no_half_pixel_offset() {
        let cam = thesis_camera();
        assert_eq!(
            cam.project(&Vector3::new(0.0, 0.0, 10.0)),
            Some(Vector2::new(399.5, 266.0))
        );
        // x right and y down: a point right of and below the axis lands right and below.
        let px = cam
            .project_ideal(&Vector3::new(1.0, 1.0, 10.0))
            .expect("in front");
        assert!(px.x > 399.5 && px.y > 266.0);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn rescaling_follows_the_pixel_centre_rule() {
        let cam = thesis_camera();
        let half = cam.rescaled(0.5);
        assert_eq!(half.cu, 199.5);
        assert_eq!(half.cv, 132.75);
        assert_eq!(half.size, [400, 267]);
        // A ray lands at (c + 0.5) s - 0.5 of where it landed before.
        let p = Vector3::new(0.3, -0.2, 2.0);
        let full = cam.project(&p).expect("in front");
        let scaled = half.project(&p).expect("in front");
        assert!((scaled - (full.add_scalar(0.5) * 0.5).add_scalar(-0.5)).norm() < 1e-12);
    }

    // OpenCV's own projection, cv::projectPoints (Debian's OpenCV 4.6), through rotations
    // and translations and over the whole field: the distortion model must be OpenCV's.
    #[test]
    fn projection_agrees_with_opencv_project_points() {
        use opencv::core::{Mat, Point2d, Point3d, Vector};
        use opencv::prelude::*;
        let cam = thesis_camera();
        let k = Mat::from_slice_2d(&[
            [cam.fu, 0.0, cam.cu],
            [0.0, cam.fv, cam.cv],
            [0.0, 0.0, 1.0],
        ])
        .expect("K");
        let d = Mat::from_slice(&[cam.k[0], cam.k[1], cam.p[0], cam.p[1], cam.k[2]])
            .expect("D")
            .try_clone()
            .expect("D");
        let mut worst: f64 = 0.0;
        for (rx, ry, rz, tz) in [
            (0.0, 0.0, 0.0, 0.0),
            (0.1, -0.2, 0.05, 3.0),
            (-0.3, 0.1, 1.2, 10.0),
        ] {
            let rotation = nalgebra::Rotation3::from_scaled_axis(Vector3::new(rx, ry, rz));
            let t = Vector3::new(0.5, -0.25, tz);
            let points: Vec<Vector3<f64>> = (0..60)
                .map(|i| {
                    let (u, v) = ((i % 10) as f64 * 88.0 + 3.0, (i / 10) as f64 * 88.0 + 5.0);
                    let ray = cam.ray(&Vector2::new(u, v)).expect("ray");
                    rotation.inverse() * (ray * (20.0 + i as f64) - t)
                })
                .collect();
            let object: Vector<Point3d> =
                points.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
            let rvec = Mat::from_slice(&[rx, ry, rz])
                .expect("r")
                .try_clone()
                .expect("r");
            let tvec = Mat::from_slice(&[t.x, t.y, t.z])
                .expect("t")
                .try_clone()
                .expect("t");
            let mut image: Vector<Point2d> = Vector::new();
            opencv::calib3d::project_points_def(&object, &rvec, &tvec, &k, &d, &mut image)
                .expect("projectPoints");
            for (p, cv) in points.iter().zip(image.iter()) {
                let ours = cam.project(&(rotation * p + t)).expect("in front");
                worst = worst.max((ours - Vector2::new(cv.x, cv.y)).norm());
            }
        }
        assert!(
            worst < 1e-6,
            "largest difference from cv::projectPoints: {worst} px"
        );
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let cam = thesis_camera();
        let p = Vector3::new(30.0, -12.0, 900.0);
        let j = cam.ideal_jacobian(&p);
        for axis in 0..3 {
            let mut dp = Vector3::zeros();
            dp[axis] = 1e-3;
            let numeric = (cam.project_ideal(&(p + dp)).expect("front")
                - cam.project_ideal(&(p - dp)).expect("front"))
                / 2e-3;
            assert!((numeric - j.column(axis)).norm() < 1e-7);
        }
    }
}

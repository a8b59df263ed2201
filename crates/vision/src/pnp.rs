//! Camera pose from 2D-3D correspondences: OpenCV's RANSAC PnP, used to choose inliers and,
//! in the renderer's acceptance checks, to solve a frame's pose outright.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Vector};
use opencv::prelude::*;
use vanspr_camera::Camera;

use crate::VisionError;

/// A pose solved by PnP, with its inliers.
#[derive(Clone, Debug, PartialEq)]
pub struct PnpSolution {
    /// Camera centre, local frame metres.
    pub eye_local_m: Vector3<f64>,
    /// C_local_cam.
    pub rot_cam_to_local: Matrix3<f64>,
    /// Indices of the inlying correspondences.
    pub inliers: Vec<usize>,
    /// RMS reprojection error of the inliers, ideal pixels.
    pub reprojection_rms_px: f64,
}

/// RANSAC PnP of ideal (undistorted) pixels against local-frame points, seeded with a prior
/// pose. `threshold_px` is the inlier reprojection bound. The points are taken relative to the
/// prior eye so that the solver's single precision is not spent on kilometres of offset.
pub fn solve_pnp_ransac(
    camera: &Camera,
    ideal_px: &[Vector2<f64>],
    points_local_m: &[Vector3<f64>],
    prior_eye_local_m: &Vector3<f64>,
    prior_rot_cam_to_local: &Matrix3<f64>,
    threshold_px: f64,
) -> Result<Option<PnpSolution>, VisionError> {
    if ideal_px.len() != points_local_m.len() {
        return Err(VisionError::Input(format!(
            "{} pixels for {} points",
            ideal_px.len(),
            points_local_m.len()
        )));
    }
    if ideal_px.len() < 6 {
        return Ok(None);
    }
    let object: Vector<Point3f> = points_local_m
        .iter()
        .map(|p| {
            let d = p - prior_eye_local_m;
            Point3f::new(d.x as f32, d.y as f32, d.z as f32)
        })
        .collect();
    let image: Vector<Point2f> = ideal_px
        .iter()
        .map(|p| Point2f::new(p.x as f32, p.y as f32))
        .collect();
    let k = [
        camera.fu, 0.0, camera.cu, 0.0, camera.fv, camera.cv, 0.0, 0.0, 1.0,
    ];
    let camera_matrix = Mat::new_rows_cols_with_data(3, 3, &k)?;
    let no_distortion = Mat::new_rows_cols_with_data(1, 4, &[0.0f64; 4])?;
    // The prior as OpenCV's world-to-camera rotation vector and translation (eye at the origin).
    let rot_local_to_cam = prior_rot_cam_to_local.transpose();
    let rvec0 = Rotation3::from_matrix_unchecked(rot_local_to_cam).scaled_axis();
    let mut rvec = Mat::new_rows_cols_with_data(3, 1, rvec0.as_slice())?.try_clone()?;
    let mut tvec = Mat::new_rows_cols_with_data(3, 1, &[0.0f64; 3])?.try_clone()?;
    let mut inliers: Vector<i32> = Vector::new();
    let found = calib3d::solve_pnp_ransac(
        &object,
        &image,
        &camera_matrix,
        &no_distortion,
        &mut rvec,
        &mut tvec,
        true,
        500,
        threshold_px as f32,
        0.999,
        &mut inliers,
        calib3d::SOLVEPNP_ITERATIVE,
    )?;
    if !found || inliers.len() < 6 {
        return Ok(None);
    }
    let r = Vector3::new(
        *rvec.at::<f64>(0)?,
        *rvec.at::<f64>(1)?,
        *rvec.at::<f64>(2)?,
    );
    let t = Vector3::new(
        *tvec.at::<f64>(0)?,
        *tvec.at::<f64>(1)?,
        *tvec.at::<f64>(2)?,
    );
    let rot_local_to_cam = *Rotation3::from_scaled_axis(r).matrix();
    let rot_cam_to_local = rot_local_to_cam.transpose();
    let eye_rel = -(rot_cam_to_local * t);
    let inliers: Vec<usize> = inliers.iter().map(|i| i as usize).collect();
    let sq: f64 = inliers
        .iter()
        .map(|&i| {
            let p_cam = rot_local_to_cam * (points_local_m[i] - prior_eye_local_m) + t;
            camera
                .project_ideal(&p_cam)
                .map_or(f64::INFINITY, |px| (px - ideal_px[i]).norm_squared())
        })
        .sum();
    let reprojection_rms_px = (sq / inliers.len() as f64).sqrt();
    Ok(Some(PnpSolution {
        eye_local_m: prior_eye_local_m + eye_rel,
        rot_cam_to_local,
        inliers,
        reprojection_rms_px,
    }))
}

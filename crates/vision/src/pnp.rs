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

/// A 3 x 1 OpenCV matrix of f64 as a vector.
fn vector3(m: &Mat) -> Result<Vector3<f64>, VisionError> {
    Ok(Vector3::new(
        *m.at::<f64>(0)?,
        *m.at::<f64>(1)?,
        *m.at::<f64>(2)?,
    ))
}

/// OpenCV's camera matrix of `camera` and its (zero) distortion: the pixels given are ideal.
fn opencv_camera(camera: &Camera) -> Result<(Mat, Mat), VisionError> {
    let k = [
        camera.fu, 0.0, camera.cu, 0.0, camera.fv, camera.cv, 0.0, 0.0, 1.0,
    ];
    Ok((
        Mat::new_rows_cols_with_data(3, 3, &k)?.try_clone()?,
        Mat::new_rows_cols_with_data(1, 4, &[0.0f64; 4])?.try_clone()?,
    ))
}

/// A prior pose as OpenCV's world-to-camera rotation vector and translation, the points being
/// taken relative to the prior eye (so the eye is at the origin).
fn prior_vectors(prior_rot_cam_to_local: &Matrix3<f64>) -> Result<(Mat, Mat), VisionError> {
    let rot_local_to_cam = prior_rot_cam_to_local.transpose();
    let rvec0 = Rotation3::from_matrix_unchecked(rot_local_to_cam).scaled_axis();
    Ok((
        Mat::new_rows_cols_with_data(3, 1, rvec0.as_slice())?.try_clone()?,
        Mat::new_rows_cols_with_data(3, 1, &[0.0f64; 3])?.try_clone()?,
    ))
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
    solve_pnp_ransac_with(
        camera,
        ideal_px,
        points_local_m,
        prior_eye_local_m,
        prior_rot_cam_to_local,
        threshold_px,
        500,
    )
}

/// [`solve_pnp_ransac`] with at most `iterations` RANSAC samples.
pub fn solve_pnp_ransac_with(
    camera: &Camera,
    ideal_px: &[Vector2<f64>],
    points_local_m: &[Vector3<f64>],
    prior_eye_local_m: &Vector3<f64>,
    prior_rot_cam_to_local: &Matrix3<f64>,
    threshold_px: f64,
    iterations: usize,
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
    let (camera_matrix, no_distortion) = opencv_camera(camera)?;
    let (mut rvec, mut tvec) = prior_vectors(prior_rot_cam_to_local)?;
    let mut inliers: Vector<i32> = Vector::new();
    let found = calib3d::solve_pnp_ransac(
        &object,
        &image,
        &camera_matrix,
        &no_distortion,
        &mut rvec,
        &mut tvec,
        true,
        iterations as i32,
        threshold_px as f32,
        0.999,
        &mut inliers,
        calib3d::SOLVEPNP_ITERATIVE,
    )?;
    if !found || inliers.len() < 6 {
        return Ok(None);
    }
    let (r, t) = (vector3(&rvec)?, vector3(&tvec)?);
    let rot_local_to_cam = *Rotation3::from_scaled_axis(r).matrix();
    let rot_cam_to_local = rot_local_to_cam.transpose();
    let eye_rel = -(rot_cam_to_local * t);
    let inliers: Vec<usize> = inliers.iter().map(|i| i as usize).collect();
    let reprojection_rms_px = (inliers
        .iter()
        .map(|&i| {
            let p_cam = rot_local_to_cam * (points_local_m[i] - prior_eye_local_m) + t;
            camera
                .project_ideal(&p_cam)
                .map_or(f64::INFINITY, |px| (px - ideal_px[i]).norm_squared())
        })
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt();
    Ok(Some(PnpSolution {
        eye_local_m: prior_eye_local_m + eye_rel,
        rot_cam_to_local,
        inliers,
        reprojection_rms_px,
    }))
}

/// Levenberg-Marquardt PnP (OpenCV's iterative solver) of ideal pixels against local-frame
/// points, from a prior pose, twice: on all the correspondences given, then on those within
/// `threshold_px` of the first solution. For near-planar points seen from afar, where RANSAC's
/// minimal solutions can land on the mirrored pose, a prior that is known to be close (an
/// attitude the filter knows to a degree) picks the right one. None where it fails or fewer
/// than 6 fit.
pub fn refine_pnp(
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
    let (camera_matrix, no_distortion) = opencv_camera(camera)?;
    let origin = *prior_eye_local_m;
    let (mut rvec, mut tvec) = prior_vectors(prior_rot_cam_to_local)?;
    let mut chosen: Vec<usize> = (0..ideal_px.len()).collect();
    for _ in 0..2 {
        if chosen.len() < 6 {
            return Ok(None);
        }
        let object: Vector<Point3f> = chosen
            .iter()
            .map(|&i| {
                let d = points_local_m[i] - origin;
                Point3f::new(d.x as f32, d.y as f32, d.z as f32)
            })
            .collect();
        let image: Vector<Point2f> = chosen
            .iter()
            .map(|&i| Point2f::new(ideal_px[i].x as f32, ideal_px[i].y as f32))
            .collect();
        if !calib3d::solve_pnp(
            &object,
            &image,
            &camera_matrix,
            &no_distortion,
            &mut rvec,
            &mut tvec,
            true,
            calib3d::SOLVEPNP_ITERATIVE,
        )? {
            return Ok(None);
        }
        let (r, t) = (vector3(&rvec)?, vector3(&tvec)?);
        let rot = *Rotation3::from_scaled_axis(r).matrix();
        chosen = (0..ideal_px.len())
            .filter(|&i| {
                camera
                    .project_ideal(&(rot * (points_local_m[i] - origin) + t))
                    .is_some_and(|px| (px - ideal_px[i]).norm() <= threshold_px)
            })
            .collect();
    }
    if chosen.len() < 6 {
        return Ok(None);
    }
    let (r, t) = (vector3(&rvec)?, vector3(&tvec)?);
    let rot_local_to_cam = *Rotation3::from_scaled_axis(r).matrix();
    let rot_cam_to_local = rot_local_to_cam.transpose();
    let reprojection_rms_px = (chosen
        .iter()
        .map(|&i| {
            camera
                .project_ideal(&(rot_local_to_cam * (points_local_m[i] - origin) + t))
                .map_or(f64::INFINITY, |px| (px - ideal_px[i]).norm_squared())
        })
        .sum::<f64>()
        / chosen.len() as f64)
        .sqrt();
    Ok(Some(PnpSolution {
        eye_local_m: origin - rot_cam_to_local * t,
        rot_cam_to_local,
        inliers: chosen,
        reprojection_rms_px,
    }))
}

/// Whether points are close to one plane as seen from `eye`: the RMS distance from their
/// best-fit plane is under `fraction` of their mean range. Distant terrain is, and a
/// homography then describes the image motion as well as a pose does.
pub fn is_near_planar(
    points_local_m: &[Vector3<f64>],
    eye_local_m: &Vector3<f64>,
    fraction: f64,
) -> bool {
    if points_local_m.len() < 4 {
        return false;
    }
    let n = points_local_m.len() as f64;
    let mean = points_local_m.iter().sum::<Vector3<f64>>() / n;
    let scatter = points_local_m
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let smallest = scatter.symmetric_eigenvalues().min().max(0.0);
    let range = points_local_m
        .iter()
        .map(|p| (p - eye_local_m).norm())
        .sum::<f64>()
        / n;
    smallest.sqrt() < fraction * range
}

/// Inliers of a RANSAC homography from `from_px` to `to_px` within `threshold_px`.
pub fn homography_inliers(
    from_px: &[Vector2<f64>],
    to_px: &[Vector2<f64>],
    threshold_px: f64,
) -> Result<Vec<usize>, VisionError> {
    if from_px.len() != to_px.len() {
        return Err(VisionError::Input(format!(
            "{} points to {}",
            from_px.len(),
            to_px.len()
        )));
    }
    if from_px.len() < 4 {
        return Ok(Vec::new());
    }
    let a: Vector<Point2f> = from_px
        .iter()
        .map(|p| Point2f::new(p.x as f32, p.y as f32))
        .collect();
    let b: Vector<Point2f> = to_px
        .iter()
        .map(|p| Point2f::new(p.x as f32, p.y as f32))
        .collect();
    let mut mask = Mat::default();
    let h = calib3d::find_homography(&a, &b, &mut mask, calib3d::RANSAC, threshold_px)?;
    if h.empty() || mask.empty() {
        return Ok(Vec::new());
    }
    Ok((0..from_px.len())
        .filter(|&i| mask.at::<u8>(i as i32).is_ok_and(|m| *m != 0))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_homography_finds_the_points_that_move_together_and_planarity_is_judged_by_range() {
        // A rotation and shift of 40 points, then 10 of them moved away at random.
        let from: Vec<Vector2<f64>> = (0..50)
            .map(|k| Vector2::new((k * 37 % 700) as f64, (k * 53 % 500) as f64))
            .collect();
        let (c, s) = (0.1f64.cos(), 0.1f64.sin());
        let mut to: Vec<Vector2<f64>> = from
            .iter()
            .map(|p| Vector2::new(c * p.x - s * p.y + 20.0, s * p.x + c * p.y - 5.0))
            .collect();
        for (k, p) in to.iter_mut().enumerate().skip(40) {
            *p += Vector2::new(30.0 + k as f64, -25.0);
        }
        let inliers = homography_inliers(&from, &to, 2.0).expect("homography");
        assert_eq!(inliers, (0..40).collect::<Vec<_>>());
        // Ground points 1 km away with 2 m of relief are near-planar; a 300 m tower at 1 km is not.
        let ground: Vec<Vector3<f64>> = (0..30)
            .map(|k| {
                Vector3::new(
                    1000.0 + (k % 6) as f64 * 40.0,
                    (k / 6) as f64 * 40.0,
                    (k % 3) as f64,
                )
            })
            .collect();
        let eye = Vector3::new(0.0, 0.0, -300.0);
        assert!(is_near_planar(&ground, &eye, 0.01));
        let mut tower = ground.clone();
        tower.extend((0..10).map(|k| Vector3::new(1100.0, 100.0, -30.0 * k as f64)));
        assert!(!is_near_planar(&tower, &eye, 0.01));
    }
}

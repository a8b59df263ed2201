//! Stage four, verification: a candidate's correspondences (undistorted frame pixel, map
//! point) through RANSAC PnP from the prior, refined, and checked against what the filter
//! does know (its attitude, its height, the prior's region); a verified pose's covariance
//! from its inliers, each point's ground error beside a pixel's floor, and the map's own
//! systematic error.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector2, Vector3, Vector6};
use vanspr_camera::Camera;
use vanspr_render::ViewPose;
use vanspr_ukf::chi_square_quantile;
use vanspr_vision::pnp::solve_pnp_ransac_with;
use vanspr_vision::refine_pnp;

use crate::report::Refusal;
use crate::{Fix, Prediction, ATTITUDE_ALLOWANCE_DEG, LOST_SIGMAS, MIN_INLIERS};

/// PnP's inlier bound, ideal pixels.
const PNP_THRESHOLD_PX: f64 = 5.0;
/// RANSAC iterations of a hypothesis's PnP: a true cluster is about half inliers, which 100
/// samples of 4 find with 99.8 % odds; a false one is refused after as many (PnP was 60 % of
/// an attempt's time at OpenCV's 500 for every hypothesis).
const PNP_ITERATIONS: usize = 100;
/// The per-point pixel sigma's floor: RANSAC keeps residuals up to `PNP_THRESHOLD_PX`, so
/// the inliers' own scatter (truncated there) understates their error; the floor is the
/// threshold as 2.5 sigmas. At 1 px, one fix of the 15 lost approaches (tower-00, 24
/// inliers at 1.3 km) was 3.07 sigmas off across the track.
const PIXEL_FLOOR_PX: f64 = PNP_THRESHOLD_PX / 2.5;
/// A hypothesis's pose must lie inside this quantile of the prior's region (3 dof).
const PRIOR_QUANTILE: f64 = 0.9999;
/// Allowance beyond 3 sigmas of the height for the map's and the fix's own, metres.
const HEIGHT_ALLOWANCE_M: f64 = 5.0;

/// A hypothesis's correspondences: the undistorted frame pixels, the map points (local NED
/// metres) and their ground sigmas; and the map's systematic error where they come from
/// (horizontal, vertical sigmas, metres).
#[derive(Clone, Debug, Default)]
pub(crate) struct Correspondences {
    pub ideal_px: Vec<Vector2<f64>>,
    pub points_m: Vec<Vector3<f64>>,
    pub sigmas_m: Vec<f64>,
    pub systematic_m: (f64, f64),
}

/// RANSAC PnP of one hypothesis's correspondences, from the prediction moved by its
/// `offset_ne_m`, and its checks against what the filter knows; its inliers and fix, or its
/// inliers and why it is refused.
pub(crate) fn verify(
    camera: &Camera,
    c: &Correspondences,
    offset_ne_m: [f64; 2],
    pose: &ViewPose,
    prediction: &Prediction,
) -> (usize, Result<Fix, Refusal>) {
    let prior_eye = pose.eye_local_m + Vector3::new(offset_ne_m[0], offset_ne_m[1], 0.0);
    let solved = solve_pnp_ransac_with(
        camera,
        &c.ideal_px,
        &c.points_m,
        &prior_eye,
        &pose.rot_cam_to_local,
        PNP_THRESHOLD_PX,
        PNP_ITERATIONS,
    );
    let Ok(Some(found)) = solved else {
        return (0, Err(Refusal::NoPose));
    };
    if found.inliers.len() < MIN_INLIERS {
        return (
            found.inliers.len(),
            Err(Refusal::FewInliers(found.inliers.len())),
        );
    }
    // RANSAC's inliers, refined from the prior (and so on its side of a near-planar
    // scene's mirror ambiguity), then re-chosen among all the hypothesis's matches.
    let inlying_px: Vec<Vector2<f64>> = found.inliers.iter().map(|&i| c.ideal_px[i]).collect();
    let inlying_points: Vec<Vector3<f64>> = found.inliers.iter().map(|&i| c.points_m[i]).collect();
    let refined = refine_pnp(
        camera,
        &inlying_px,
        &inlying_points,
        &prior_eye,
        &pose.rot_cam_to_local,
        PNP_THRESHOLD_PX,
    );
    let Ok(Some(mut pnp)) = refined else {
        return (found.inliers.len(), Err(Refusal::NotConverged));
    };
    pnp.inliers = pnp.inliers.iter().map(|&k| found.inliers[k]).collect();
    let inliers = pnp.inliers.len();
    if inliers < MIN_INLIERS {
        return (inliers, Err(Refusal::FewInliers(inliers)));
    }
    let checked = check_attitude(&pnp.rot_cam_to_local, pose, prediction).and_then(|()| {
        let cov = pose_covariance(
            camera,
            &pnp.eye_local_m,
            &pnp.rot_cam_to_local,
            c,
            &pnp.inliers,
        )
        .ok_or(Refusal::Undetermined)?;
        let mut cov_m2 = cov.fixed_view::<3, 3>(0, 0).into_owned();
        cov_m2[(0, 0)] += c.systematic_m.0.powi(2);
        cov_m2[(1, 1)] += c.systematic_m.0.powi(2);
        cov_m2[(2, 2)] += c.systematic_m.1.powi(2);
        let fix = Fix {
            eye_local_m: pnp.eye_local_m,
            cov_m2,
        };
        check_place(&fix, pose, prediction).map(|()| fix)
    });
    (inliers, checked)
}

/// A pose turned from the filter's attitude by more than its 3 sigmas and the mount's
/// allowance is refused.
fn check_attitude(
    rot_cam_to_local: &Matrix3<f64>,
    pose: &ViewPose,
    prediction: &Prediction,
) -> Result<(), Refusal> {
    let turn =
        Rotation3::from_matrix_unchecked(rot_cam_to_local * pose.rot_cam_to_local.transpose())
            .angle();
    let bound = LOST_SIGMAS * prediction.sigma_att_rad + ATTITUDE_ALLOWANCE_DEG.to_radians();
    match turn > bound {
        true => Err(Refusal::Attitude {
            turn_deg: turn.to_degrees(),
            bound_deg: bound.to_degrees(),
        }),
        false => Ok(()),
    }
}

/// A fix whose height contradicts the filter's, or that lies outside the prior's region,
/// is refused.
fn check_place(fix: &Fix, pose: &ViewPose, prediction: &Prediction) -> Result<(), Refusal> {
    let offset = fix.eye_local_m - pose.eye_local_m;
    let height_sigma = (prediction.cov_ned_m2[(2, 2)] + fix.cov_m2[(2, 2)]).sqrt();
    if offset.z.abs() > LOST_SIGMAS * height_sigma + HEIGHT_ALLOWANCE_M {
        return Err(Refusal::Height {
            above_m: -offset.z,
            bound_m: LOST_SIGMAS * height_sigma,
        });
    }
    let s = prediction.cov_ned_m2 + fix.cov_m2;
    let distance2 = s.try_inverse().map_or(f64::INFINITY, |inv| {
        (offset.transpose() * inv * offset)[(0, 0)]
    });
    let gate = chi_square_quantile(PRIOR_QUANTILE, 3.0);
    match distance2 > gate {
        true => Err(Refusal::OutsidePrior { distance2, gate }),
        false => Ok(()),
    }
}

/// The covariance of a PnP pose (eye, then a small rotation of the camera in the local
/// frame) from its inliers, each point's ground error projected into its pixel beside a
/// pixel's floor, scaled up by the residuals where they exceed their model (Gauss-Newton at
/// the solution, numerical Jacobian).
fn pose_covariance(
    camera: &Camera,
    eye: &Vector3<f64>,
    rot_cam_to_local: &Matrix3<f64>,
    c: &Correspondences,
    inliers: &[usize],
) -> Option<Matrix6<f64>> {
    let project = |x: &Vector6<f64>, p: &Vector3<f64>| {
        let rot = Rotation3::new(Vector3::new(x[3], x[4], x[5])).matrix() * rot_cam_to_local;
        let e = eye + Vector3::new(x[0], x[1], x[2]);
        camera.project_ideal(&(rot.transpose() * (p - e)))
    };
    let zero = Vector6::zeros();
    let mut info = Matrix6::zeros();
    let mut chi2 = 0.0;
    for &i in inliers {
        let p = &c.points_m[i];
        let at = project(&zero, p)?;
        let range = (p - eye).norm();
        let sigma = PIXEL_FLOOR_PX.hypot(camera.fu * c.sigmas_m[i] / range);
        let mut j = nalgebra::Matrix2x6::zeros();
        for k in 0..6 {
            let step = if k < 3 { 0.01 } else { 1e-5 };
            let mut plus = zero;
            plus[k] = step;
            let mut minus = zero;
            minus[k] = -step;
            let d = (project(&plus, p)? - project(&minus, p)?) / (2.0 * step);
            j.set_column(k, &d);
        }
        info += j.transpose() * j / (sigma * sigma);
        chi2 += ((at - c.ideal_px[i]) / sigma).norm_squared();
    }
    let dof = (2 * inliers.len()).saturating_sub(6).max(1) as f64;
    let cov = info.try_inverse()? * (chi2 / dof).max(1.0);
    (cov.iter().all(|v| v.is_finite()) && (0..6).all(|k| cov[(k, k)] > 0.0)).then_some(cov)
}

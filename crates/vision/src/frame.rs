//! One frame against one render: features in both, matches, geometric inliers, and the
//! matched synthetic keypoints back-projected into world points.

use nalgebra::{Matrix3, Vector2, Vector3};
use vanspr_camera::Camera;
use vanspr_render::view::{View, LABEL_NOTHING, LABEL_NO_IMAGERY};
use vanspr_render::ViewPose;

use crate::features::{Features, Keypoint, NearestTwo, Sift};
use crate::pnp::{homography_inliers, is_near_planar, solve_pnp_ransac, PnpSolution};
use crate::VisionError;

/// A ratio-test match before RANSAC: the frame keypoint, its undistorted pixel, the render's
/// pixel, the render's 3D point, and the frame keypoint's index.
type Candidate = (Keypoint, Vector2<f64>, Vector2<f64>, Vector3<f64>, usize);

/// How frames are matched.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchOptions {
    /// Lowe's ratio (the thesis used 0.6).
    pub ratio: f64,
    /// Looser ratios tried in turn when matches run short (the thesis's "SIFT starvation").
    pub starved_ratios: Vec<f64>,
    /// Fewest inliers for an update (the thesis used 10 matches).
    pub min_inliers: usize,
    /// RANSAC PnP inlier bound, ideal pixels.
    pub pnp_threshold_px: f64,
    /// Localization sigma at SIFT's finest octave, pixels; it doubles per octave.
    pub finest_sigma_px: f64,
    /// Keep at most this many keypoints per image (0: all).
    pub max_features: usize,
    /// SIFT's finest octave: 0 starts at the image's own resolution; -1 up-samples each image
    /// twofold first (Lowe's and OpenCV's choice) for four times the work and, on the
    /// seed-replica suite, no better accuracy (`vanspr fly --sift-octave`).
    pub finest_octave: i32,
    /// The thesis's windowing: use only the middle half of the real frame's rows.
    pub thesis_window: bool,
}

impl Default for MatchOptions {
    fn default() -> Self {
        Self {
            ratio: 0.6,
            starved_ratios: vec![0.7, 0.8],
            min_inliers: 10,
            pnp_threshold_px: 3.0,
            finest_sigma_px: 0.5,
            max_features: 2000,
            finest_octave: 0,
            thesis_window: false,
        }
    }
}

/// A matched point: where the real frame saw it and where the world puts it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// The real keypoint as measured (distorted pixels).
    pub real_px: Vector2<f64>,
    /// The same, undistorted (ideal pixels).
    pub real_ideal_px: Vector2<f64>,
    /// The synthetic keypoint in the render.
    pub synthetic_px: Vector2<f64>,
    /// The world point behind the synthetic keypoint, local frame metres.
    pub point_local_m: Vector3<f64>,
    /// Localization sigma of the real keypoint, pixels (from its octave).
    pub pixel_sigma_px: f64,
    /// SIFT octave of the real keypoint.
    pub octave: i32,
    /// Index of the real keypoint among the frame's features.
    pub real_keypoint: usize,
    /// The sigma that tracking added since the match was made, pixels (0 for a match made in
    /// this frame).
    pub track_sigma_px: f64,
}

/// What matching a frame gave.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameMatches {
    /// Inlying correspondences.
    pub inliers: Vec<Correspondence>,
    /// Putative matches rejected by RANSAC: (real px, synthetic px), for diagnostics.
    pub outliers: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// Putative matches (after the ratio test and back-projection).
    pub putative: usize,
    /// Keypoints in the real frame and (after support filtering) in the render.
    pub keypoints: [usize; 2],
    /// The ratio that was used; 0 for matches carried by tracking, which no ratio chose.
    pub ratio_used: f64,
    /// The PnP pose.
    pub pnp: PnpSolution,
}

/// Why a frame gives no update.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NoUpdate {
    /// The frame is not usable as an image.
    #[error("unusable frame: {0}")]
    Frame(String),
    /// The render shows no imagery or objects.
    #[error("the render sees no textured world (pose outside the world, or looking at the sky)")]
    NothingRendered,
    /// Too few features or matches survived.
    #[error("starved: {0}")]
    Starved(String),
    /// OpenCV failed.
    #[error("{0}")]
    Vision(String),
}

impl From<VisionError> for NoUpdate {
    fn from(e: VisionError) -> Self {
        NoUpdate::Vision(e.to_string())
    }
}

/// Whether a keypoint's support region in a render lies on one clean surface: every sample
/// on the same kind of surface (imagery terrain, or one object), with depth, and no depth
/// discontinuity. A plane's inverse depth is affine in pixel coordinates, so the samples'
/// inverse depths must fit one affine function to within 2 %.
pub fn support_is_clean(view: &View, px: &Vector2<f64>, radius_px: f64) -> bool {
    let [w, h] = view.size();
    let mut samples = vec![*px];
    for ring in [0.5, 1.0] {
        for k in 0..8 {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            samples.push(px + ring * radius_px * Vector2::new(a.cos(), a.sin()));
        }
    }
    let mut label = None;
    let mut rows = Vec::with_capacity(samples.len());
    for s in &samples {
        let (u, v) = (s.x.round(), s.y.round());
        if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
            return false;
        }
        let i = (v as u32 * w + u as u32) as usize;
        let l = view.label[i];
        if l == LABEL_NOTHING || l == LABEL_NO_IMAGERY || label.is_some_and(|first| first != l) {
            return false;
        }
        label = Some(l);
        let z = view.depth_m[i] as f64;
        if !(z.is_finite() && z > 0.0) {
            return false;
        }
        rows.push((u, v, 1.0 / z));
    }
    // Least squares of 1/z = a + b u + c v.
    let mut normal = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for (u, v, q) in &rows {
        let x = Vector3::new(1.0, u - px.x, v - px.y);
        normal += x * x.transpose();
        rhs += x * *q;
    }
    let Some(coef) = normal.try_inverse().map(|n| n * rhs) else {
        return false;
    };
    rows.iter().all(|(u, v, q)| {
        ((coef.x + coef.y * (u - px.x) + coef.z * (v - px.y)) - q).abs() <= 0.02 * q
    })
}

/// Why an 8-bit gray image holds nothing to match, if it does not: a standard deviation under
/// 2 grey levels (blank, black or saturated).
pub fn lacks_contrast(gray: &[u8]) -> Option<String> {
    // Over a histogram: every frame is checked, and two passes in f64 over its pixels were 2 %
    // of a run's CPU time.
    let mut histogram = [0u64; 256];
    for g in gray {
        histogram[*g as usize] += 1;
    }
    let n = gray.len().max(1) as f64;
    let levels = || (0..256).map(|g| (g as f64, histogram[g] as f64));
    let mean = levels().map(|(g, count)| g * count).sum::<f64>() / n;
    let sd = (levels()
        .map(|(g, count)| count * (g - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    (sd < 2.0)
        .then(|| format!("no contrast (mean {mean:.0}, sd {sd:.1}): blank, black or saturated"))
}

/// The matcher: a SIFT detector and the options, reused frame to frame.
pub struct FrameMatcher {
    sift: Sift,
    /// The options.
    pub options: MatchOptions,
}

impl FrameMatcher {
    /// A matcher with `options`.
    pub fn new(options: MatchOptions) -> Result<Self, VisionError> {
        Ok(Self {
            sift: Sift::new(options.max_features, options.finest_octave)?,
            options,
        })
    }

    /// Features of a render, from imagery and objects only, each with a clean support region.
    pub fn render_features(&mut self, view: &View) -> Result<Features, VisionError> {
        let [w, h] = view.size();
        let mask: Vec<u8> = view
            .label
            .iter()
            .map(|l| {
                if *l == LABEL_NOTHING || *l == LABEL_NO_IMAGERY {
                    0
                } else {
                    255
                }
            })
            .collect();
        let all = self.sift.detect(&view.gray, w, h, Some(&mask))?;
        all.retain(|kp| support_is_clean(view, &kp.px, kp.size_px.max(4.0) / 2.0))
    }

    /// Features of a real frame (8-bit gray, distorted, `camera`'s size).
    pub fn frame_features(&mut self, gray: &[u8], camera: &Camera) -> Result<Features, NoUpdate> {
        let [w, h] = camera.size;
        if gray.len() != (w * h) as usize {
            return Err(NoUpdate::Frame(format!(
                "{} bytes for a {w}x{h} frame",
                gray.len()
            )));
        }
        if let Some(why) = lacks_contrast(gray) {
            return Err(NoUpdate::Frame(why));
        }
        let window = self.options.thesis_window.then(|| {
            (0..h)
                .flat_map(|v| {
                    (0..w).map(move |_| {
                        if v >= h / 4 && v < h - h / 4 {
                            255u8
                        } else {
                            0
                        }
                    })
                })
                .collect::<Vec<u8>>()
        });
        Ok(self.sift.detect(gray, w, h, window.as_deref())?)
    }

    /// Match a real frame, seen through `camera` (with its distortion), against a render.
    pub fn match_frame(
        &mut self,
        gray: &[u8],
        camera: &Camera,
        view: &View,
    ) -> Result<FrameMatches, NoUpdate> {
        if !view.sees_textured_world() {
            return Err(NoUpdate::NothingRendered);
        }
        let real = self.frame_features(gray, camera)?;
        let synthetic = self.render_features(view)?;
        self.match_features(&real, camera, &synthetic, view, &view.pose)
    }

    /// Match features already found, so that a render's features can be reused for later
    /// frames: the points come from `view`, RANSAC starts from `prior` (the frame's predicted
    /// pose).
    pub fn match_features(
        &self,
        real: &Features,
        camera: &Camera,
        synthetic: &Features,
        view: &View,
        prior: &ViewPose,
    ) -> Result<FrameMatches, NoUpdate> {
        let keypoints = [real.keypoints.len(), synthetic.keypoints.len()];
        let min = self.options.min_inliers;
        if keypoints[0] < min || keypoints[1] < min {
            return Err(NoUpdate::Starved(format!(
                "{} keypoints in the frame and {} in the render; at least {min} each",
                keypoints[0], keypoints[1]
            )));
        }
        let mut last = String::new();
        let nearest = NearestTwo::find(real, synthetic)?;
        let scene = Scene {
            real,
            camera,
            synthetic,
            view,
            prior,
        };
        for ratio in
            std::iter::once(self.options.ratio).chain(self.options.starved_ratios.iter().copied())
        {
            match self.match_at_ratio(&nearest, ratio, &scene)? {
                Ok(mut matches) => {
                    matches.keypoints = keypoints;
                    return Ok(matches);
                }
                Err(why) => last = why,
            }
        }
        Err(NoUpdate::Starved(last))
    }

    /// The matches passing Lowe's `ratio` that one geometry explains: back-projected into the
    /// render's 3D points, kept to one homography for a near-planar scene, then RANSAC PnP
    /// from the prior pose. Or why too few survive (the inner error).
    fn match_at_ratio(
        &self,
        nearest: &NearestTwo,
        ratio: f64,
        scene: &Scene,
    ) -> Result<Result<FrameMatches, String>, NoUpdate> {
        let min = self.options.min_inliers;
        let (real, synthetic) = (scene.real, scene.synthetic);
        let candidates: Vec<Candidate> = nearest
            .passing(ratio)
            .iter()
            .filter_map(|m| {
                let (r, s) = (real.keypoints[m.query], synthetic.keypoints[m.train]);
                Some((
                    r,
                    scene.camera.undistort(&r.px)?,
                    s.px,
                    scene.view.back_project(s.px.x, s.px.y)?,
                    m.query,
                ))
            })
            .collect();
        if candidates.len() < min {
            return Ok(Err(format!(
                "{} matches at ratio {ratio}",
                candidates.len()
            )));
        }
        let ideal: Vec<Vector2<f64>> = candidates.iter().map(|c| c.1).collect();
        let points: Vec<Vector3<f64>> = candidates.iter().map(|c| c.3).collect();
        // Near-planar scenes (distant terrain): a homography between the render's and the
        // frame's pixels chooses the inliers, and PnP runs on those alone.
        let subset: Vec<usize> = if is_near_planar(&points, &scene.prior.eye_local_m, 0.01) {
            let synthetic_px: Vec<Vector2<f64>> = candidates.iter().map(|c| c.2).collect();
            homography_inliers(&synthetic_px, &ideal, self.options.pnp_threshold_px)?
        } else {
            (0..candidates.len()).collect()
        };
        if subset.len() < min {
            return Ok(Err(format!(
                "{} of {} matches fit one homography at ratio {ratio}",
                subset.len(),
                candidates.len()
            )));
        }
        let sub_ideal: Vec<Vector2<f64>> = subset.iter().map(|&i| ideal[i]).collect();
        let sub_points: Vec<Vector3<f64>> = subset.iter().map(|&i| points[i]).collect();
        let Some(mut pnp) = solve_pnp_ransac(
            &scene.camera.ideal(),
            &sub_ideal,
            &sub_points,
            &scene.prior.eye_local_m,
            &scene.prior.rot_cam_to_local,
            self.options.pnp_threshold_px,
        )?
        else {
            return Ok(Err(format!(
                "{} matches at ratio {ratio}, no consistent pose",
                candidates.len()
            )));
        };
        pnp.inliers = pnp.inliers.iter().map(|&k| subset[k]).collect();
        if pnp.inliers.len() < min {
            return Ok(Err(format!(
                "{} of {} matches inlying at ratio {ratio}",
                pnp.inliers.len(),
                candidates.len()
            )));
        }
        Ok(Ok(self.frame_matches(&candidates, pnp, ratio)))
    }

    /// The PnP inliers as correspondences with their pixel sigmas, and the rest as outliers.
    fn frame_matches(
        &self,
        candidates: &[Candidate],
        pnp: PnpSolution,
        ratio: f64,
    ) -> FrameMatches {
        let is_inlier: std::collections::BTreeSet<usize> = pnp.inliers.iter().copied().collect();
        let inliers = pnp
            .inliers
            .iter()
            .map(|&i| {
                let (r, ideal, s, p, real_keypoint) = candidates[i];
                Correspondence {
                    real_px: r.px,
                    real_ideal_px: ideal,
                    synthetic_px: s,
                    point_local_m: p,
                    pixel_sigma_px: r.pixel_sigma_px(self.options.finest_sigma_px),
                    octave: r.octave,
                    real_keypoint,
                    track_sigma_px: 0.0,
                }
            })
            .collect();
        let outliers = candidates
            .iter()
            .enumerate()
            .filter(|(i, _)| !is_inlier.contains(i))
            .map(|(_, c)| (c.0.px, c.2))
            .collect();
        FrameMatches {
            inliers,
            outliers,
            putative: candidates.len(),
            keypoints: [0, 0],
            ratio_used: ratio,
            pnp,
        }
    }
}

/// What one match is made against: the frame's and the render's features, the frame's
/// camera, the render's view and the prior pose RANSAC starts from.
struct Scene<'a> {
    real: &'a Features,
    camera: &'a Camera,
    synthetic: &'a Features,
    view: &'a View,
    prior: &'a ViewPose,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels half at one level and half at another have a standard deviation of half the
    /// levels' difference: 3 apart (sd 1.5) hold no contrast, 5 apart (sd 2.5) do; the
    /// message gives the mean and the spread.
    #[test]
    fn contrast_is_the_pixels_standard_deviation_against_two_levels() {
        let halves = |a: u8, b: u8| [vec![a; 5000], vec![b; 5000]].concat();
        assert_eq!(
            lacks_contrast(&halves(100, 103)).as_deref(),
            Some("no contrast (mean 102, sd 1.5): blank, black or saturated")
        );
        assert_eq!(lacks_contrast(&halves(100, 105)), None);
        assert!(lacks_contrast(&[255; 64]).is_some());
        assert!(lacks_contrast(&[]).is_some());
    }

    /// Texture only in the top quarter of the rows: the thesis's window sees none of it.
    #[test]
    fn the_thesis_window_looks_only_at_the_middle_half_of_the_rows() {
        let camera = Camera {
            fu: 500.0,
            fv: 500.0,
            cu: 199.5,
            cv: 149.5,
            k: [0.0; 3],
            p: [0.0; 2],
            size: [400, 300],
        };
        // Dark discs of 3-6 px radius scattered over rows 0-69 of a plain grey frame.
        let discs: Vec<(f64, f64, f64)> = (0..40u32)
            .map(|k| {
                (
                    ((k * 97) % 380 + 10) as f64,
                    ((k * 53) % 50 + 10) as f64,
                    3.0 + (k % 4) as f64,
                )
            })
            .collect();
        let gray: Vec<u8> = (0..400 * 300u32)
            .map(|i| {
                let (u, v) = ((i % 400) as f64, (i / 400) as f64);
                if discs.iter().any(|(cu, cv, r)| (u - cu).hypot(v - cv) < *r) {
                    30
                } else {
                    180
                }
            })
            .collect();
        let mut full = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
        let mut windowed = FrameMatcher::new(MatchOptions {
            thesis_window: true,
            ..MatchOptions::default()
        })
        .expect("SIFT");
        let all = full.frame_features(&gray, &camera).expect("features");
        let middle = windowed.frame_features(&gray, &camera).expect("features");
        assert!(all.keypoints.len() > 20, "{}", all.keypoints.len());
        assert!(middle
            .keypoints
            .iter()
            .all(|k| k.px.y >= 75.0 && k.px.y < 225.0));
        assert!(
            middle.keypoints.len() < all.keypoints.len() / 4,
            "{} of {}",
            middle.keypoints.len(),
            all.keypoints.len()
        );
    }
}

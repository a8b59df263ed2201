//! The frames between keyframes: the last matched frame's inliers carried into the next
//! frame by Lucas-Kanade (`vanspr_vision::tracking`), each with its render's world point,
//! and kept to one pose by RANSAC PnP from the frame's prediction.

use std::collections::BTreeSet;

use nalgebra::{Vector2, Vector3};
use vanspr_camera::Camera;
use vanspr_render::ViewPose;
use vanspr_vision::tracking::{track, Pyramid};
use vanspr_vision::{solve_pnp_ransac, Correspondence, FrameMatches, MatchOptions, NoUpdate};

/// The last matched frame: its pyramid and its inliers, where it saw them.
pub struct TrackSource {
    /// The frame's pyramid.
    pub pyramid: Pyramid,
    /// Its inlying matches, with the sigma tracking has added to each so far.
    pub inliers: Vec<Correspondence>,
}

impl TrackSource {
    /// What the frame after one matched in `m` tracks, where that frame has a pyramid.
    pub fn after(m: &FrameMatches, pyramid: Option<Pyramid>) -> Option<Self> {
        pyramid.map(|pyramid| Self {
            pyramid,
            inliers: m.inliers.clone(),
        })
    }

    /// The inliers carried into the frame of pyramid `to`, seen through `camera` (with its
    /// distortion) and predicted at `pose`: each where Lucas-Kanade carried it, its track
    /// sigma grown by the step's, those one pose explains (RANSAC PnP at `options`' bound);
    /// or why too few hold (fewer than `options.min_inliers`).
    pub fn track_into(
        &self,
        to: &Pyramid,
        camera: &Camera,
        pose: &ViewPose,
        options: &MatchOptions,
    ) -> Result<FrameMatches, NoUpdate> {
        let from_px: Vec<Vector2<f64>> = self.inliers.iter().map(|c| c.real_px).collect();
        let steps = track(&self.pyramid, to, &from_px)?;
        let carried: Vec<Correspondence> = self
            .inliers
            .iter()
            .zip(steps)
            .filter_map(|(c, step)| {
                let step = step?;
                Some(Correspondence {
                    real_px: step.px,
                    real_ideal_px: camera.undistort(&step.px)?,
                    track_sigma_px: c.track_sigma_px.hypot(step.sigma_px),
                    ..*c
                })
            })
            .collect();
        let min = options.min_inliers;
        if carried.len() < min {
            return Err(NoUpdate::Starved(format!(
                "{} of the last frame's {} matches tracked",
                carried.len(),
                self.inliers.len()
            )));
        }
        let ideal: Vec<Vector2<f64>> = carried.iter().map(|c| c.real_ideal_px).collect();
        let points: Vec<Vector3<f64>> = carried.iter().map(|c| c.point_local_m).collect();
        let pnp = match solve_pnp_ransac(
            &camera.ideal(),
            &ideal,
            &points,
            &pose.eye_local_m,
            &pose.rot_cam_to_local,
            options.pnp_threshold_px,
        )? {
            Some(pnp) if pnp.inliers.len() >= min => pnp,
            _ => {
                return Err(NoUpdate::Starved(format!(
                    "{} tracked matches, no consistent pose",
                    carried.len()
                )))
            }
        };
        let inlying: BTreeSet<usize> = pnp.inliers.iter().copied().collect();
        let (inliers, outliers): (Vec<_>, Vec<_>) = carried
            .iter()
            .enumerate()
            .partition(|(k, _)| inlying.contains(k));
        Ok(FrameMatches {
            inliers: inliers.into_iter().map(|(_, c)| *c).collect(),
            outliers: outliers
                .into_iter()
                .map(|(_, c)| (c.real_px, c.synthetic_px))
                .collect(),
            putative: carried.len(),
            keypoints: [carried.len(), self.inliers.len()],
            ratio_used: 0.0,
            pnp,
        })
    }
}

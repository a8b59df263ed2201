//! Global capture: a lost aircraft (its position sigma wider than its view) finds itself in
//! the world's map index. An attempt is a pipeline of five stages, each returning typed
//! hypotheses or refusals ([`report`]):
//! 1. [`region`]: the ground plane and texel the frame is rectified at (through the
//!    predicted attitude and height, still well known when position is not), the index
//!    levels near that scale, and the search region: the view's ground box grown by the
//!    prior's 3 sigmas.
//! 2. [`votes`]: the rectified view described with SIFT and matched against the index's
//!    features in the region; each match votes for the position error, and each strong
//!    cluster of votes is a candidate.
//! 3. [`structure`]: where no vote's hypothesis holds, the view's correlation with the
//!    imagery layers coarser than it, whose SIFT features the view's fine detail cannot find.
//! 4. [`verify`]: each candidate's correspondences through RANSAC PnP, refused where its
//!    pose contradicts the attitude and height the filter does know.
//! 5. [`agreement`]: the best verified hypothesis, if distinct, becomes a fix only when the
//!    next attempt's agrees with it (a wrong fix is worse than none).
//!
//! A fix enters the filter as a camera position with the covariance of its PnP solution and
//! the map's own error.
#![deny(missing_docs)]

mod agreement;
mod prediction;
mod region;
pub mod report;
mod structure;
mod verify;
mod votes;

use nalgebra::{Matrix3, Vector3};
use vanspr_camera::Camera;
use vanspr_render::ViewPose;
use vanspr_stages::StageClock;
use vanspr_vision::Sift;
use vanspr_world::World;

pub use prediction::Prediction;
pub use report::Report;

use crate::agreement::Agreement;
use crate::report::{Hypothesis, Searched, Unsearched};
use crate::votes::VoteStage;

/// Sigmas of the prior's horizontal radius that a search covers.
const LOST_SIGMAS: f64 = 3.0;
/// The view is lost when the prior's 3-sigma radius exceeds this fraction of the view's
/// half-width on the ground: a render that far off overlaps the frame by less than half.
const LOST_FRACTION_OF_VIEW: f64 = 0.5;
/// Features of the rectified frame described, and of its copy averaged to a coarse layer's
/// scale.
const MAX_FRAME_FEATURES: usize = 1500;
const MAX_COARSE_FEATURES: usize = 500;
/// Hypotheses taken to PnP per frame.
const MAX_HYPOTHESES: usize = 8;
/// The fewest PnP inliers a hypothesis needs.
const MIN_INLIERS: usize = 12;
/// Allowance beyond the filter's 3-sigma attitude for the mount's error, degrees.
const ATTITUDE_ALLOWANCE_DEG: f64 = 1.0;
/// With no imagery under the search region, this many frames wait before the next attempt;
/// after an attempt that leaves nothing waiting, this many.
const NO_IMAGERY_SKIP: usize = 8;
const SEARCH_SKIP: usize = 1;

/// A capture's fix: the camera position, local frame, and its covariance.
#[derive(Clone, Debug, PartialEq)]
pub struct Fix {
    /// The camera centre, local NED metres.
    pub eye_local_m: Vector3<f64>,
    /// Its covariance, m².
    pub cov_m2: Matrix3<f64>,
}

/// What an attempt gave: a fix, or none; with the report of every hypothesis considered.
#[derive(Clone, Debug, PartialEq)]
pub struct Attempt {
    /// The fix, when one was accepted.
    pub fix: Option<Fix>,
    /// Every hypothesis, its score and verdict; or why none was made.
    pub report: Report,
}

impl Attempt {
    fn unsearched(why: Unsearched) -> Self {
        Self {
            fix: None,
            report: Report::Unsearched(why),
        }
    }

    /// Putative matches against the index (none where it did not search).
    pub fn matches(&self) -> usize {
        match &self.report {
            Report::Searched(searched) => searched.matches,
            Report::Unsearched(_) => 0,
        }
    }

    /// The best verified hypothesis's PnP inliers (they are ranked first), or 0.
    pub fn inliers(&self) -> usize {
        match &self.report {
            Report::Searched(searched) => searched
                .hypotheses
                .first()
                .filter(|(h, _)| h.outcome.is_ok())
                .map_or(0, |(h, _)| h.inliers),
            Report::Unsearched(_) => 0,
        }
    }
}

/// What every stage reads: the world and the log's camera (distorted).
pub(crate) struct Scene<'a> {
    pub world: &'a World,
    pub camera: &'a Camera,
}

impl Scene<'_> {
    /// The terrain's local down under a point, or the origin's where off the terrain.
    fn terrain_down_or_origin_m(&self, at_local_m: &Vector3<f64>) -> f64 {
        self.world
            .terrain_down_at(at_local_m.x, at_local_m.y)
            .or_else(|| self.world.terrain_down_at(0.0, 0.0))
            .unwrap_or(0.0)
    }
}

/// Global capture against a world's map index.
pub struct GlobalCapture<'a> {
    world: &'a World,
    camera: Camera,
    votes: VoteStage,
    agreement: Agreement,
    skip: usize,
    /// The sigma at which the prediction was found lost, while it is.
    lost_sigma_m: Option<f64>,
}

impl<'a> GlobalCapture<'a> {
    /// Capture against `world`'s map index with the log's `camera` (distorted); None where the
    /// world has no index.
    pub fn new(world: &'a World, camera: &Camera) -> Option<Self> {
        if world.map_index.is_empty() {
            return None;
        }
        Some(Self {
            world,
            camera: *camera,
            votes: VoteStage {
                fine: Sift::new(MAX_FRAME_FEATURES, 0).ok()?,
                coarse: Sift::new(MAX_COARSE_FEATURES, 0).ok()?,
                enabled: true,
            },
            agreement: Agreement::default(),
            skip: 0,
            lost_sigma_m: None,
        })
    }

    fn scene(&self) -> Scene<'_> {
        Scene {
            world: self.world,
            camera: &self.camera,
        }
    }

    /// Whether the prediction is lost: its 3-sigma horizontal radius wider than half the
    /// view's half-width on the ground. Once lost it stays so until the sigma has shrunk
    /// (a fix): the view's width swings with the attitude, and a render matched across a wide
    /// prior (the wide search's) is a landmark update from sigma points kilometres apart.
    pub fn is_lost(&mut self, pose: &ViewPose, prediction: &Prediction) -> bool {
        // Asked at every frame of every run: the terrain under the prediction alone (one
        // look-up), which errs toward lost where the prediction is kilometres off.
        let scene = self.scene();
        let down = scene.terrain_down_or_origin_m(&pose.eye_local_m);
        let [sigma_n, sigma_e] = prediction.sigma_ne_m();
        let sigma = sigma_n.max(sigma_e);
        let lost = match region::view_scale(&scene, pose, down) {
            None => true,
            Some((half_width, _)) => LOST_SIGMAS * sigma > LOST_FRACTION_OF_VIEW * half_width,
        };
        self.lost_sigma_m = match (lost, self.lost_sigma_m) {
            (true, _) => Some(self.lost_sigma_m.map_or(sigma, |s| s.max(sigma))),
            // Found again only once a fix has brought the sigma well below where it was lost.
            (false, Some(at)) if sigma > 0.5 * at => Some(at),
            (false, _) => None,
        };
        self.lost_sigma_m.is_some()
    }

    /// Whether this frame is attempted: the next frame after a hypothesis that waits for
    /// agreement, else every other frame (every eighth after an attempt that found no imagery
    /// to search).
    pub fn due(&mut self) -> bool {
        if self.skip == 0 || self.agreement.is_waiting() {
            return true;
        }
        self.skip -= 1;
        false
    }

    /// An attempt on the frame `gray` stamped `stamp_ns`, predicted at `pose` (camera) with
    /// the filter's `prediction`: the five stages in turn.
    pub fn attempt(
        &mut self,
        gray: &[u8],
        stamp_ns: i64,
        pose: &ViewPose,
        prediction: &Prediction,
        clock: &StageClock,
    ) -> Attempt {
        let scene = Scene {
            world: self.world,
            camera: &self.camera,
        };
        let votes = &mut self.votes;
        let searched = region::region(&scene, gray, pose, prediction, clock).and_then(|region| {
            let levels = region::search_levels(&scene, region.texel_m, region.coarse_scale);
            let index = region::index_features(&levels, &region)?;
            let (matches, candidates) =
                votes::candidates(&scene, votes, &region, &index, pose, prediction, clock)?;
            let hypotheses = verified(&scene, &region, candidates, pose, prediction, clock);
            Ok((region, matches, hypotheses))
        });
        let (region, matches, hypotheses) = match searched {
            Ok(searched) => searched,
            Err(why) => {
                if matches!(why, Unsearched::NoImagery { .. }) {
                    self.skip = NO_IMAGERY_SKIP;
                }
                return Attempt::unsearched(why);
            }
        };
        let (hypotheses, fix) = self
            .agreement
            .conclude(stamp_ns, &pose.eye_local_m, hypotheses);
        // A hypothesis waiting for agreement is checked at the very next frame; otherwise
        // every other frame is attempted (an attempt costs about a frame's time on two cores:
        // at every frame a run lost for 20 s of a 36 s log flew at 2x real time).
        self.skip = match self.agreement.is_waiting() {
            true => 0,
            false => SEARCH_SKIP,
        };
        let view = &region.view;
        Attempt {
            fix,
            report: Report::Searched(Searched {
                texel_m: view.texel_m,
                size: view.size,
                plane_below_m: view.ground_down_m - pose.eye_local_m.z,
                matches,
                predicted_eye_m: pose.eye_local_m,
                hypotheses,
            }),
        }
    }
}

/// The votes' candidates verified; where none holds, the structure's hypotheses too.
fn verified(
    scene: &Scene,
    region: &region::Region,
    candidates: Vec<votes::Candidate>,
    pose: &ViewPose,
    prediction: &Prediction,
    clock: &StageClock,
) -> Vec<Hypothesis> {
    let mut hypotheses: Vec<Hypothesis> = candidates
        .into_iter()
        .map(|c| {
            let (inliers, outcome) = clock.time("capture: verify", || {
                verify::verify(
                    scene.camera,
                    &c.correspondences,
                    c.offset_ne_m,
                    pose,
                    prediction,
                )
            });
            Hypothesis {
                evidence: c.evidence,
                offset_ne_m: c.offset_ne_m,
                outcome,
                inliers,
            }
        })
        .collect();
    // Where no index feature's hypothesis holds, the view's structure may: over a coarse
    // layer the frame's keypoints are its own fine detail and the layer's are alike.
    if !hypotheses.iter().any(|h| h.outcome.is_ok()) {
        hypotheses.extend(clock.time("capture: structure", || {
            structure::hypotheses(scene, region, pose, prediction)
        }));
    }
    hypotheses
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use vanspr_geodesy::LocalTangentFrame;
    use vanspr_inertial::RigidTransform;
    use vanspr_render::{BodyPose, Renderer};
    use vanspr_ukf::chi_square_quantile;

    /// The sample range world with the thesis camera (ideal) and mount, a renderer, and the
    /// world's local frame.
    fn range_scene() -> (World, Camera, RigidTransform, Renderer, LocalTangentFrame) {
        let rig = vanspr_sim::CameraRig::thesis();
        let camera = rig.camera.ideal();
        let scene = vanspr_fixtures::rendered_world("worlds/range/range.toml", &camera);
        (
            scene.world,
            camera,
            rig.nominal_mount,
            scene.renderer,
            scene.local,
        )
    }

    /// A fix within `within_m` and 3 of its sigmas of the true eye.
    fn assert_fix_within(fix: &Fix, true_eye_m: &Vector3<f64>, within_m: f64) {
        let error = fix.eye_local_m - true_eye_m;
        let nees =
            (error.transpose() * fix.cov_m2.try_inverse().expect("invertible") * error)[(0, 0)];
        eprintln!(
            "fix error {error:?} m, sigma {:.1} m, NEES {nees:.2}",
            fix.cov_m2.trace().sqrt()
        );
        assert!(
            error.norm() < within_m && nees < chi_square_quantile(0.9973, 3.0),
            "{error:?}, NEES {nees}"
        );
    }

    /// A lost capture's known answer: the range world's own render at a true pose (450 m over
    /// `truth_ne_m`, heading `yaw_deg`, 12 degrees nose down) offered twice to a prediction
    /// `offset_ne_m` off (sigma 600 m, a degree of heading), the index's votes on or off. The
    /// first attempt waits; the second accepts a fix within `within_m` and 3 of its sigmas of
    /// the true eye. The same frame offered where the search region holds none of it (the
    /// prediction 9 km to the `far_north_m` side, sigma 300 m) accepts nothing. The two
    /// attempts' reports.
    pub(super) fn captures_where_it_is_and_only_there(
        truth_ne_m: [f64; 2],
        yaw_deg: f64,
        offset_ne_m: [f64; 2],
        far_north_m: f64,
        index_votes: bool,
        within_m: f64,
    ) -> (String, String) {
        let (world, camera, mount, mut renderer, local) = range_scene();
        assert!(!world.map_index.is_empty());
        let body_at = |north_m: f64, east_m: f64, yaw_deg: f64| {
            let ground = world
                .terrain_down_at(north_m, east_m)
                .expect("on the terrain");
            BodyPose {
                position: local.geodetic_of(&Vector3::new(north_m, east_m, ground - 450.0)),
                rpy_rad: Vector3::new(0.0, (-12f64).to_radians(), yaw_deg.to_radians()),
            }
        };
        let truth = ViewPose::from_body(
            &local,
            &body_at(truth_ne_m[0], truth_ne_m[1], yaw_deg),
            &mount.rot_s_to_b,
            &mount.translation_m,
        );
        let frame = renderer.render(&[truth]).expect("render").remove(0);
        let prediction = |sigma_m: f64| Prediction {
            body: body_at(0.0, 0.0, 0.0),
            cov_ned_m2: Matrix3::from_diagonal(&Vector3::new(
                sigma_m.powi(2),
                sigma_m.powi(2),
                400.0,
            )),
            sigma_att_rad: 1f64.to_radians(),
        };
        let attempt_at = |capture: &mut GlobalCapture, predicted: &ViewPose, k: i64, sigma: f64| {
            let attempt = capture.attempt(
                &frame.gray,
                1_000_000_000 + k * 333_000_000,
                predicted,
                &prediction(sigma),
                &StageClock::default(),
            );
            eprintln!("{}", attempt.report);
            attempt
        };
        let mut capture = GlobalCapture::new(&world, &camera).expect("an index");
        capture.votes.enabled = index_votes;
        let mut predicted = truth;
        predicted.eye_local_m += Vector3::new(offset_ne_m[0], offset_ne_m[1], 0.0);
        predicted.rot_cam_to_local =
            *Rotation3::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians()).matrix()
                * truth.rot_cam_to_local;
        assert!(capture.is_lost(&predicted, &prediction(600.0)));
        let first = attempt_at(&mut capture, &predicted, 0, 600.0);
        let first_report = first.report.to_string();
        assert!(
            first.fix.is_none() && first_report.contains("waiting"),
            "{first_report}"
        );
        let second = attempt_at(&mut capture, &predicted, 1, 600.0);
        let fix = second.fix.expect("the second attempt agrees");
        assert_fix_within(&fix, &truth.eye_local_m, within_m);

        let mut elsewhere = GlobalCapture::new(&world, &camera).expect("an index");
        elsewhere.votes.enabled = index_votes;
        let mut far = truth;
        far.eye_local_m += Vector3::new(far_north_m, 0.0, 0.0);
        for k in 0..3 {
            assert!(attempt_at(&mut elsewhere, &far, k, 300.0).fix.is_none());
        }
        (first_report, second.report.to_string())
    }

    /// Over the 1 m inset, 800 m off (480 m north, 640 m east), by the index's votes.
    #[test]
    fn a_lost_prediction_is_captured_from_the_map_index_and_only_where_it_is() {
        let (_, accepted) = captures_where_it_is_and_only_there(
            [-700.0, -100.0],
            10.0,
            [480.0, 640.0],
            9000.0,
            true,
            30.0,
        );
        assert!(accepted.contains("votes at"), "{accepted}");
    }
}

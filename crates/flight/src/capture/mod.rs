//! Global capture: a lost aircraft (its position sigma wider than its view) finds itself in
//! the world's map index. The frame is rectified to the ground through the predicted attitude
//! and height (still well known when position is not), described with SIFT, matched against
//! the index's features within the prior's 3-sigma region, and the matches vote for the
//! position error. Each of the strongest votes is a hypothesis, verified by RANSAC PnP against
//! the features' 3D points and refused when its pose contradicts the attitude and height the
//! filter does know. Where no vote's hypothesis holds, `structure` correlates the view with
//! the imagery layers coarser than it, whose SIFT features the view's fine detail cannot
//! find. A hypothesis becomes a fix only when the next attempt's agrees with it (a wrong fix
//! is worse than none), and enters the filter as a camera position with the covariance of its
//! PnP solution and the map's own error.

use std::collections::BTreeSet;

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector2, Vector3, Vector6};
use vanspr_camera::Camera;
use vanspr_geodesy::LocalTangentFrame;
use vanspr_render::ViewPose;
use vanspr_ukf::chi_square_quantile;
use vanspr_vision::pnp::solve_pnp_ransac_with;
use vanspr_vision::rectify::{ground_point, ray_meets_plane, rectify, GroundView};
use vanspr_vision::{nearest_k, refine_pnp, Features, Keypoint, Match, Sift};
use vanspr_world::imagery::{downsample, Raster};
use vanspr_world::map_index::MapLevel;
use vanspr_world::World;

use crate::front_end::Prediction;
use crate::stages::StageClock;

mod structure;

/// Sigmas of the prior's horizontal radius that a search covers.
const LOST_SIGMAS: f64 = 3.0;
/// The view is lost when the prior's 3-sigma radius exceeds this fraction of the view's
/// half-width on the ground: a render that far off overlaps the frame by less than half.
const LOST_FRACTION_OF_VIEW: f64 = 0.5;
/// Largest rectified image, texels a side.
const MAX_RECTIFIED_SIDE: usize = 1024;
/// Features of the rectified frame described, and of its copy averaged to a coarse layer's
/// scale.
const MAX_FRAME_FEATURES: usize = 1500;
const MAX_COARSE_FEATURES: usize = 500;
/// Index levels within this factor of the rectified texel are searched.
const SCALE_SPAN: f64 = 2.5;
/// Each rectified feature votes with its this many nearest index features: among thousands of
/// similar candidates the right one is often not the nearest, and a ratio test would drop it;
/// the wrong votes scatter over the region while the right ones pile up.
const VOTES_PER_FEATURE: usize = 3;
/// Sigmas of the attitude's and height's errors a cluster of true votes is taken to span: a
/// wider cluster gathers more wrong votes (they crowd where the index is dense), a narrower
/// one splits the true votes (whose parts PnP then finds to be the same place).
const VOTE_SIGMAS: f64 = 1.5;
/// Hypotheses taken to PnP per frame, and the fewest votes that makes one.
const MAX_HYPOTHESES: usize = 8;
const MIN_VOTES: usize = 8;
/// PnP's inlier bound, ideal pixels, and the fewest inliers a hypothesis needs.
const PNP_THRESHOLD_PX: f64 = 5.0;
const MIN_INLIERS: usize = 12;
/// RANSAC iterations of a hypothesis's PnP: a true cluster is about half inliers, which 100
/// samples of 4 find with 99.8 % odds; a false one is refused after as many (PnP was 60 % of
/// an attempt's time at OpenCV's 500 for every hypothesis).
const PNP_ITERATIONS: usize = 100;
/// The best hypothesis must have this many times the inliers of the next one that passed.
const DISTINCT_RATIO: f64 = 2.0;
/// Allowance beyond the filter's 3-sigma attitude for the mount's error, degrees.
const ATTITUDE_ALLOWANCE_DEG: f64 = 1.0;
/// The per-point pixel sigma's floor: RANSAC keeps residuals up to `PNP_THRESHOLD_PX`, so
/// the inliers' own scatter (truncated there) understates their error; the floor is the
/// threshold as 2.5 sigmas. At 1 px, one fix of the 15 lost approaches (tower-00, 24
/// inliers at 1.3 km) was 3.07 sigmas off across the track.
const PIXEL_FLOOR_PX: f64 = PNP_THRESHOLD_PX / 2.5;
/// Two hypotheses of consecutive attempts agree when their difference is inside this
/// quantile of its covariance (3 dof), and are consecutive within this long.
const AGREEMENT_QUANTILE: f64 = 0.999;
const AGREEMENT_WINDOW_NS: i64 = 2_500_000_000;
/// The prediction's own drift between two attempts, m/s (a lost INS's velocity error).
const DRIFT_MPS: f64 = 3.0;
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
    /// Putative matches against the index.
    pub matches: usize,
    /// The best hypothesis's PnP inliers.
    pub inliers: usize,
    /// Every hypothesis, its score and verdict; or why none was made.
    pub report: String,
}

/// A verified hypothesis waiting for the next attempt's to agree.
#[derive(Clone, Debug)]
struct Pending {
    stamp_ns: i64,
    /// PnP eye minus predicted eye, metres.
    offset_m: Vector3<f64>,
    cov_m2: Matrix3<f64>,
}

/// Global capture against a world's map index.
pub struct GlobalCapture<'a> {
    world: &'a World,
    camera: Camera,
    sift: Sift,
    /// SIFT of the view averaged to a coarse layer's scale.
    coarse_sift: Sift,
    pending: Option<Pending>,
    skip: usize,
    /// The sigma at which the prediction was found lost, while it is.
    lost_sigma_m: Option<f64>,
    /// Whether the index's votes are searched: always, but in the tests of the structure's
    /// search alone.
    index_votes: bool,
}

/// One hypothesis as checked.
struct Hypothesis {
    /// What made it: its votes, or its correlation.
    evidence: String,
    offset_ne_m: [f64; 2],
    outcome: Result<Fix, String>,
    inliers: usize,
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
            sift: Sift::new(MAX_FRAME_FEATURES, 0).ok()?,
            coarse_sift: Sift::new(MAX_COARSE_FEATURES, 0).ok()?,
            pending: None,
            skip: 0,
            lost_sigma_m: None,
            index_votes: true,
        })
    }

    /// How many 2x2 box-averagings of the rectified view (of `texel_m`) bring it near the
    /// native texel of the next imagery layer at least 2.5 times coarser, if any: the fine
    /// view's strongest features are its own fine texture (the ground's detail that a coarse
    /// orthoimage never had), and a coarse layer's features are found only in a view averaged
    /// to its scale.
    fn coarse_scale(&self, texel_m: f64) -> Option<u32> {
        let native = |l: &MapLevel| {
            self.world
                .map_index
                .iter()
                .filter(|o| o.info.layer == l.info.layer)
                .all(|o| o.info.texel_m >= l.info.texel_m)
        };
        let coarse = self
            .world
            .map_index
            .iter()
            .filter(|l| native(l) && l.info.texel_m >= SCALE_SPAN * texel_m)
            .map(|l| l.info.texel_m)
            .fold(f64::INFINITY, f64::min);
        coarse
            .is_finite()
            .then(|| (coarse / texel_m).log2().round().clamp(1.0, 4.0) as u32)
    }

    /// The ground plane a lost prediction rectifies onto: low terrain of its 3-sigma region
    /// (the 90th percentile of down on a 7 x 7 grid of it, on the terrain). The ground under
    /// the unknown true position may be anywhere in the region's range: a plane too low only
    /// scales the view (and each vote is taken at its feature's own height), a plane too high
    /// shrinks it to nothing (on the lost cruise at 500 ft over the range's slope, the
    /// terrain under the prediction and the region's median both left the plane 11 m below
    /// the eye and a view of 33 x 40 texels). The origin's terrain where the region holds none.
    /// With it, the range of down over the grid (highest ground, lowest ground).
    fn ground_down_m(
        &self,
        eye_local_m: &Vector3<f64>,
        prediction: &Prediction,
    ) -> (f64, [f64; 2]) {
        let [sn, se] = prediction.sigma_ne_m().map(|s| LOST_SIGMAS * s);
        let mut downs: Vec<f64> = (0..49)
            .filter_map(|k| {
                let (i, j) = ((k / 7) as f64 / 3.0 - 1.0, (k % 7) as f64 / 3.0 - 1.0);
                self.world
                    .terrain_down_at(eye_local_m.x + i * sn, eye_local_m.y + j * se)
            })
            .collect();
        downs.sort_by(f64::total_cmp);
        match (downs.get(downs.len() * 9 / 10), downs.first(), downs.last()) {
            (Some(plane), Some(highest), Some(lowest)) => (*plane, [*highest, *lowest]),
            _ => {
                let origin = self.terrain_down_or_origin_m(eye_local_m);
                (origin, [origin; 2])
            }
        }
    }

    /// The terrain's local down under a point, or the origin's where off the terrain.
    fn terrain_down_or_origin_m(&self, at_local_m: &Vector3<f64>) -> f64 {
        self.world
            .terrain_down_at(at_local_m.x, at_local_m.y)
            .or_else(|| self.world.terrain_down_at(0.0, 0.0))
            .unwrap_or(0.0)
    }

    /// The half-width of the view on the ground (from the principal point's ground point to
    /// the left edge's) and the ground texel of its near part; None where the principal ray
    /// misses the ground.
    fn view_scale(&self, pose: &ViewPose, ground_down_m: f64) -> Option<(f64, f64)> {
        let h = f64::from(self.camera.size[1]);
        let centre_px = Vector2::new(self.camera.cu, self.camera.cv);
        let far = 1e7;
        let point = |px: &Vector2<f64>| {
            ground_point(
                &self.camera,
                &pose.eye_local_m,
                &pose.rot_cam_to_local,
                ground_down_m,
                px,
                far,
            )
        };
        let centre = point(&centre_px)?;
        let left =
            point(&Vector2::new(0.0, h / 2.0)).or_else(|| point(&Vector2::new(0.0, h - 1.0)))?;
        let half_width = (centre[0] - left[0]).hypot(centre[1] - left[1]);
        // The texel of the view's near part (three quarters down the frame), where most of
        // what is rectified lies: across the view range / f, along it stretched by the
        // depression; their geometric mean.
        let near = point(&Vector2::new(self.camera.cu, 0.75 * h)).unwrap_or(centre);
        let ground = Vector3::new(near[0], near[1], ground_down_m);
        let range = (ground - pose.eye_local_m).norm();
        let depression = ((ground_down_m - pose.eye_local_m.z) / range).clamp(0.05, 1.0);
        let across = range / self.camera.fu;
        Some((half_width, across / depression.sqrt()))
    }

    /// Whether the prediction is lost: its 3-sigma horizontal radius wider than half the
    /// view's half-width on the ground. Once lost it stays so until the sigma has shrunk
    /// (a fix): the view's width swings with the attitude, and a render matched across a wide
    /// prior (the wide search's) is a landmark update from sigma points kilometres apart.
    pub fn is_lost(&mut self, pose: &ViewPose, prediction: &Prediction) -> bool {
        // Asked at every frame of every run: the terrain under the prediction alone (one
        // look-up), which errs toward lost where the prediction is kilometres off.
        let down = self.terrain_down_or_origin_m(&pose.eye_local_m);
        let [sigma_n, sigma_e] = prediction.sigma_ne_m();
        let sigma = sigma_n.max(sigma_e);
        let lost = match self.view_scale(pose, down) {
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
        if self.skip == 0 || self.pending.is_some() {
            return true;
        }
        self.skip -= 1;
        false
    }

    /// An attempt on the frame `gray` stamped `stamp_ns`, predicted at `pose` (camera) with
    /// the filter's `prediction`.
    pub fn attempt(
        &mut self,
        gray: &[u8],
        stamp_ns: i64,
        pose: &ViewPose,
        prediction: &Prediction,
        clock: &StageClock,
    ) -> Attempt {
        let none = |report: String| Attempt {
            fix: None,
            matches: 0,
            inliers: 0,
            report,
        };
        let (down, region_downs) = self.ground_down_m(&pose.eye_local_m, prediction);
        let Some((_, texel_m)) = self.view_scale(pose, down) else {
            return none("global capture: the view does not reach the ground".into());
        };
        let finest = self
            .world
            .map_index
            .iter()
            .map(|l| l.info.texel_m)
            .fold(f64::INFINITY, f64::min);
        let texel_m = texel_m.max(finest / 1.5);
        let coarse_scale = self.coarse_scale(texel_m);
        let near = |l: &MapLevel, t: f64| {
            l.info.texel_m <= SCALE_SPAN * t && l.info.texel_m * SCALE_SPAN >= t
        };
        let levels: Vec<&MapLevel> = self
            .world
            .map_index
            .iter()
            .filter(|l| {
                near(l, texel_m)
                    || coarse_scale.is_some_and(|k| near(l, texel_m * f64::from(1u32 << k)))
            })
            .collect();
        let levels = if levels.is_empty() {
            // Higher or lower than any level's scale: the nearest one.
            let nearest = self.world.map_index.iter().min_by(|a, b| {
                (a.info.texel_m / texel_m)
                    .ln()
                    .abs()
                    .total_cmp(&(b.info.texel_m / texel_m).ln().abs())
            });
            nearest.into_iter().collect()
        } else {
            levels
        };
        let rectified = clock.time("capture: rectify", || {
            rectify(
                gray,
                &self.camera,
                &pose.eye_local_m,
                &pose.rot_cam_to_local,
                down,
                texel_m,
                MAX_RECTIFIED_SIDE,
            )
        });
        let Some(view) = rectified else {
            return none("global capture: the view does not reach the ground".into());
        };
        // The search region: the view's ground box grown by the prior's 3 sigmas.
        let [sn, se] = prediction.sigma_ne_m().map(|s| LOST_SIGMAS * s);
        let top = view.north_m;
        let bottom = view.north_m - view.size[1] as f64 * view.texel_m;
        let right = view.west_m + view.size[0] as f64 * view.texel_m;
        let area = [bottom - sn, view.west_m - se, top + sn, right + se];
        let mut keypoints = Vec::new();
        let mut bytes = Vec::new();
        let mut points = Vec::new();
        let mut point_sigma_m = Vec::new();
        let mut systematic = (0.0f64, 0.0f64);
        for level in &levels {
            let ids = level.in_area(area);
            let localization = 0.5 * level.info.texel_m;
            let sys_h = (level.info.sigma_h_m.powi(2) - localization.powi(2))
                .max(0.0)
                .sqrt();
            if !ids.is_empty() {
                systematic = (
                    systematic.0.max(sys_h),
                    systematic.1.max(level.info.sigma_v_m),
                );
            }
            for i in ids {
                let f = &level.features[i];
                keypoints.push(Keypoint {
                    px: Vector2::new(f64::from(f.point_ned_m[1]), f64::from(f.point_ned_m[0])),
                    octave: 0,
                    size_px: f64::from(f.size_m),
                    response: f64::from(f.response),
                });
                bytes.extend_from_slice(level.descriptor(i));
                points.push(Vector3::from(f.point_ned_m.map(f64::from)));
                point_sigma_m.push(localization.max(0.1 * f64::from(f.size_m)));
            }
        }
        if keypoints.len() < MIN_INLIERS {
            self.skip = NO_IMAGERY_SKIP;
            return none(format!(
                "global capture: no imagery under the search region ({:.0} m x {:.0} m around the prior; the index has {} features there at {texel_m:.1} m)",
                area[2] - area[0],
                area[3] - area[1],
                keypoints.len()
            ));
        }
        let Ok(train) = Features::from_descriptor_bytes(keypoints, &bytes) else {
            return none("global capture: the index's descriptors do not load".into());
        };
        let [w, h] = view.size;
        let described = clock.time("capture: describe", || {
            let fine = self
                .sift
                .detect(&view.gray, w as u32, h as u32, Some(&view.mask))?;
            match coarse_scale {
                Some(k) => {
                    let mut coarse = Raster {
                        width: w,
                        height: h,
                        gray: view.gray.clone(),
                        coverage: view.mask.clone(),
                    };
                    for _ in 0..k {
                        coarse = downsample(&coarse);
                    }
                    let features = self.coarse_sift.detect(
                        &coarse.gray,
                        coarse.width as u32,
                        coarse.height as u32,
                        Some(&coarse.coverage),
                    )?;
                    fine.with_coarser(features, 1 << k)
                }
                None => Ok(fine),
            }
        });
        let Ok(real) = described else {
            return none("global capture: SIFT failed on the rectified frame".into());
        };
        let matches: Vec<Match> = match clock.time("capture: match", || {
            nearest_k(&real, &train, VOTES_PER_FEATURE)
        }) {
            Ok(nearest) => nearest.into_iter().flatten().collect(),
            Err(e) => return none(format!("global capture: matching failed: {e}")),
        };
        // Each rectified feature's frame pixel, undistorted, and its ray in the local frame,
        // once: it votes with several matches and may stand in several hypotheses.
        let seen: Vec<Option<(Vector2<f64>, Vector3<f64>)>> = real
            .keypoints
            .iter()
            .map(|k| {
                let px = view.frame_px_of(&k.px)?;
                Some((
                    self.camera.undistort(&px)?,
                    pose.rot_cam_to_local * self.camera.ray(&px)?,
                ))
            })
            .collect();
        // Each match votes for the position error: where the index has the feature minus
        // where the prediction's ray through it meets the ground at the feature's own height
        // (the DEM's, known; the terrain under a prediction kilometres off is another height,
        // and a plane there would shift every vote along the view).
        let votes: Vec<([f64; 2], usize, usize)> = matches
            .iter()
            .filter_map(|m| {
                let p = &points[m.train];
                let (_, ray) = seen[m.query]?;
                let at = ray_meets_plane(&pose.eye_local_m, &ray, p.z, f64::INFINITY)?;
                Some(([p.x - at[0], p.y - at[1]], m.query, m.train))
            })
            .collect();
        // A true match's vote is off by its features' localization (a few texels); and, for
        // the view as a whole, by the attitude's error turning it about the eye and the
        // height's error scaling it about the nadir: their common part shifts every vote alike,
        // their spread is the error times the view's half-diagonal (VOTE_SIGMAS of each, the
        // mount's allowance beside the attitude's).
        let sigma_turn = prediction.sigma_att_rad + ATTITUDE_ALLOWANCE_DEG.to_radians() / 3.0;
        let height_m = (down - pose.eye_local_m.z).max(1.0);
        let half_diagonal_m = 0.5 * view.texel_m * (view.size[0] as f64).hypot(view.size[1] as f64);
        let radius_m = 8.0 * texel_m
            + VOTE_SIGMAS
                * (sigma_turn + prediction.cov_ned_m2[(2, 2)].max(0.0).sqrt() / height_m)
                * half_diagonal_m;
        let peaks = match self.index_votes {
            true => clock.time("capture: vote", || {
                vote_peaks(&votes.iter().map(|v| v.0).collect::<Vec<_>>(), radius_m)
            }),
            false => vec![],
        };
        let mut hypotheses = Vec::new();
        for members in peaks {
            if members.len() < MIN_VOTES {
                break;
            }
            // The cluster's dense core: within a third of the radius of its densest vote. The
            // radius bounds the true votes' spread; the wrong ones fill it evenly, the true
            // ones crowd where the realized errors put them.
            let core_m = (radius_m / 3.0).max(4.0 * texel_m);
            let near_core = |a: usize, b: usize| {
                (votes[a].0[0] - votes[b].0[0]).hypot(votes[a].0[1] - votes[b].0[1]) <= core_m
            };
            let densest = members
                .iter()
                .copied()
                .max_by_key(|&a| {
                    (
                        members.iter().filter(|&&b| near_core(a, b)).count(),
                        std::cmp::Reverse(a),
                    )
                })
                .unwrap_or(members[0]);
            let core: Vec<usize> = members
                .iter()
                .copied()
                .filter(|&b| near_core(densest, b))
                .collect();
            let centre = [0, 1]
                .map(|i| core.iter().map(|&k| votes[k].0[i]).sum::<f64>() / core.len() as f64);
            // One correspondence per rectified feature and per index feature: the vote
            // nearest the core's centre (a feature votes with its several nearest candidates,
            // at most one of them right; RANSAC's odds fall with the fourth power of the wrong
            // share).
            let distance = |k: usize| (votes[k].0[0] - centre[0]).hypot(votes[k].0[1] - centre[1]);
            let mut by_distance = core.clone();
            by_distance.sort_by(|&a, &b| distance(a).total_cmp(&distance(b)).then(a.cmp(&b)));
            let (mut queries, mut trains) = (BTreeSet::new(), BTreeSet::new());
            let chosen: Vec<usize> = by_distance
                .into_iter()
                .filter(|&k| queries.insert(votes[k].1) & trains.insert(votes[k].2))
                .collect();
            let mut ideal = Vec::new();
            let mut world_points = Vec::new();
            let mut sigmas = Vec::new();
            for &k in &chosen {
                let (_, query, train_id) = votes[k];
                let Some((ideal_px, _)) = seen[query] else {
                    continue;
                };
                ideal.push(ideal_px);
                world_points.push(points[train_id]);
                // The rectified keypoint's own localization on the ground (half a texel at its
                // octave, doubling per octave) beside the index point's.
                let located = view.texel_m * real.keypoints[query].pixel_sigma_px(0.5);
                sigmas.push(point_sigma_m[train_id].hypot(located));
            }
            let (inliers, outcome) = clock.time("capture: verify", || {
                self.verify(
                    &ideal,
                    &world_points,
                    &sigmas,
                    systematic,
                    centre,
                    pose,
                    prediction,
                )
            });
            hypotheses.push(Hypothesis {
                evidence: format!("{} votes", members.len()),
                offset_ne_m: centre,
                outcome,
                inliers,
            });
        }
        // Where no index feature's hypothesis holds, the view's structure may: over a coarse
        // layer the frame's keypoints are its own fine detail and the layer's are alike.
        if !hypotheses.iter().any(|h| h.outcome.is_ok()) {
            let by_structure = clock.time("capture: structure", || {
                self.structure_hypotheses(&view, area, pose, prediction, region_downs)
            });
            hypotheses.extend(by_structure);
        }
        self.conclude(stamp_ns, pose, matches.len(), hypotheses, &view)
    }

    /// RANSAC PnP of one hypothesis's correspondences and its checks against what the filter
    /// knows; its inliers and fix, or its inliers and why it is refused.
    #[allow(clippy::too_many_arguments)]
    fn verify(
        &self,
        ideal: &[Vector2<f64>],
        points: &[Vector3<f64>],
        sigmas_m: &[f64],
        systematic: (f64, f64),
        offset_ne_m: [f64; 2],
        pose: &ViewPose,
        prediction: &Prediction,
    ) -> (usize, Result<Fix, String>) {
        let prior_eye = pose.eye_local_m + Vector3::new(offset_ne_m[0], offset_ne_m[1], 0.0);
        let solved = solve_pnp_ransac_with(
            &self.camera,
            ideal,
            points,
            &prior_eye,
            &pose.rot_cam_to_local,
            PNP_THRESHOLD_PX,
            PNP_ITERATIONS,
        );
        let Ok(Some(found)) = solved else {
            return (0, Err("PnP found no pose".into()));
        };
        if found.inliers.len() < MIN_INLIERS {
            let n = found.inliers.len();
            return (n, Err(format!("{n} PnP inliers, fewer than {MIN_INLIERS}")));
        }
        // RANSAC's inliers, refined from the prior (and so on its side of a near-planar
        // scene's mirror ambiguity), then re-chosen among all the hypothesis's matches.
        let inlying_px: Vec<Vector2<f64>> = found.inliers.iter().map(|&i| ideal[i]).collect();
        let inlying_points: Vec<Vector3<f64>> = found.inliers.iter().map(|&i| points[i]).collect();
        let refined = refine_pnp(
            &self.camera,
            &inlying_px,
            &inlying_points,
            &prior_eye,
            &pose.rot_cam_to_local,
            PNP_THRESHOLD_PX,
        );
        let Ok(Some(mut pnp)) = refined else {
            return (
                found.inliers.len(),
                Err("PnP from the prior did not converge".into()),
            );
        };
        pnp.inliers = pnp.inliers.iter().map(|&k| found.inliers[k]).collect();
        let inliers = pnp.inliers.len();
        if inliers < MIN_INLIERS {
            return (
                inliers,
                Err(format!("{inliers} PnP inliers, fewer than {MIN_INLIERS}")),
            );
        }
        let turn = Rotation3::from_matrix_unchecked(
            pnp.rot_cam_to_local * pose.rot_cam_to_local.transpose(),
        )
        .angle();
        let attitude_bound =
            LOST_SIGMAS * prediction.sigma_att_rad + ATTITUDE_ALLOWANCE_DEG.to_radians();
        if turn > attitude_bound {
            return (
                inliers,
                Err(format!(
                "its attitude is {:.2} deg from the filter's (3 sigma and the mount allow {:.2})",
                turn.to_degrees(),
                attitude_bound.to_degrees()
            )),
            );
        }
        let cov = pose_covariance(
            &self.camera,
            &pnp.eye_local_m,
            &pnp.rot_cam_to_local,
            ideal,
            points,
            sigmas_m,
            &pnp.inliers,
        );
        let Some(cov) = cov else {
            return (
                inliers,
                Err("its pose is not determined by its points".into()),
            );
        };
        let mut cov_m2 = cov.fixed_view::<3, 3>(0, 0).into_owned();
        cov_m2[(0, 0)] += systematic.0.powi(2);
        cov_m2[(1, 1)] += systematic.0.powi(2);
        cov_m2[(2, 2)] += systematic.1.powi(2);
        let offset = pnp.eye_local_m - pose.eye_local_m;
        let height_sigma = (prediction.cov_ned_m2[(2, 2)] + cov_m2[(2, 2)]).sqrt();
        if offset.z.abs() > LOST_SIGMAS * height_sigma + 5.0 {
            return (
                inliers,
                Err(format!(
                    "its height is {:+.0} m from the filter's (3 sigma is {:.0} m)",
                    -offset.z,
                    LOST_SIGMAS * height_sigma
                )),
            );
        }
        let s = prediction.cov_ned_m2 + cov_m2;
        let distance2 = s.try_inverse().map_or(f64::INFINITY, |inv| {
            (offset.transpose() * inv * offset)[(0, 0)]
        });
        let gate = chi_square_quantile(0.9999, 3.0);
        if distance2 > gate {
            return (
                inliers,
                Err(format!(
                "it is outside the prior's region (squared distance {distance2:.1} > {gate:.1})"
            )),
            );
        }
        (
            inliers,
            Ok(Fix {
                eye_local_m: pnp.eye_local_m,
                cov_m2,
            }),
        )
    }

    /// The hypotheses' verdicts: the best verified one, if distinct, agrees with the previous
    /// attempt's (a fix) or waits for the next.
    fn conclude(
        &mut self,
        stamp_ns: i64,
        pose: &ViewPose,
        matches: usize,
        mut hypotheses: Vec<Hypothesis>,
        view: &GroundView,
    ) -> Attempt {
        hypotheses.sort_by_key(|h| std::cmp::Reverse(h.outcome.as_ref().map_or(0, |_| h.inliers)));
        let passed: Vec<usize> = (0..hypotheses.len())
            .filter(|&i| hypotheses[i].outcome.is_ok())
            .collect();
        let mut verdicts: Vec<String> = hypotheses
            .iter()
            .map(|h| match &h.outcome {
                Ok(_) => String::new(),
                Err(why) => format!("refused: {why}"),
            })
            .collect();
        let mut fix = None;
        if let Some(&best) = passed.first() {
            let candidate = hypotheses[best].outcome.clone().expect("passed");
            // A verified hypothesis whose pose is the best's (their difference inside their
            // summed covariance) is the same place, its votes split off by the attitude's or
            // height's error: it is no rival.
            let same_place = |i: usize| {
                hypotheses[i].outcome.as_ref().is_ok_and(|other| {
                    let d = other.eye_local_m - candidate.eye_local_m;
                    (other.cov_m2 + candidate.cov_m2)
                        .try_inverse()
                        .is_some_and(|inv| {
                            (d.transpose() * inv * d)[(0, 0)] <= chi_square_quantile(0.999, 3.0)
                        })
                })
            };
            let mut second = 0;
            for &i in passed.iter().skip(1) {
                if same_place(i) {
                    verdicts[i] = format!("the same place as h{}", best + 1);
                } else {
                    second = second.max(hypotheses[i].inliers);
                }
            }
            if (hypotheses[best].inliers as f64) < DISTINCT_RATIO * second as f64 {
                verdicts[best] = format!(
                    "refused: not distinct ({} inliers against {second})",
                    hypotheses[best].inliers
                );
                self.pending = None;
            } else {
                let offset = candidate.eye_local_m - pose.eye_local_m;
                let agreed = self
                    .pending
                    .as_ref()
                    .filter(|p| stamp_ns - p.stamp_ns <= AGREEMENT_WINDOW_NS)
                    .map(|p| {
                        let dt = (stamp_ns - p.stamp_ns) as f64 * 1e-9;
                        let s = p.cov_m2
                            + candidate.cov_m2
                            + Matrix3::identity() * (DRIFT_MPS * dt).powi(2);
                        let d = offset - p.offset_m;
                        let d2 = s
                            .try_inverse()
                            .map_or(f64::INFINITY, |inv| (d.transpose() * inv * d)[(0, 0)]);
                        (d.norm(), d2)
                    });
                let gate = chi_square_quantile(AGREEMENT_QUANTILE, 3.0);
                verdicts[best] = match agreed {
                    Some((metres, d2)) if d2 <= gate => {
                        fix = Some(candidate.clone());
                        format!("accepted: agrees with the previous frame's within {metres:.1} m (squared distance {d2:.1} <= {gate:.1})")
                    }
                    Some((metres, d2)) => format!("waiting: {metres:.0} m from the previous frame's (squared distance {d2:.1} > {gate:.1})"),
                    None => "waiting: the next frame must agree".into(),
                };
                self.pending = match fix {
                    Some(_) => None,
                    None => Some(Pending {
                        stamp_ns,
                        offset_m: offset,
                        cov_m2: candidate.cov_m2,
                    }),
                };
            }
        } else {
            self.pending = None;
        }
        // A hypothesis waiting for agreement is checked at the very next frame; otherwise
        // every other frame is attempted (an attempt costs about a frame's time on two cores:
        // at every frame a run lost for 20 s of a 36 s log flew at 2x real time).
        self.skip = match self.pending {
            Some(_) => 0,
            None => SEARCH_SKIP,
        };
        let inliers = passed.first().map_or(0, |&i| hypotheses[i].inliers);
        let listed: Vec<String> = hypotheses
            .iter()
            .zip(&verdicts)
            .enumerate()
            .map(|(k, (h, verdict))| {
                let at = match &h.outcome {
                    Ok(f) => {
                        let d = f.eye_local_m - pose.eye_local_m;
                        format!(
                            " PnP {:+.0} N {:+.0} E {:+.0} D, sigma {:.1} m",
                            d.x,
                            d.y,
                            d.z,
                            f.cov_m2.trace().sqrt()
                        )
                    }
                    Err(_) => String::new(),
                };
                format!(
                    "h{} {} at {:+.0} N {:+.0} E, {} inliers{at}: {verdict}",
                    k + 1,
                    h.evidence,
                    h.offset_ne_m[0],
                    h.offset_ne_m[1],
                    h.inliers
                )
            })
            .collect();
        let report = format!(
            "global capture at {:.1} m texels ({}x{}, the plane {:.0} m below), {matches} index matches: {}",
            view.texel_m,
            view.size[0],
            view.size[1],
            view.ground_down_m - pose.eye_local_m.z,
            if listed.is_empty() {
                "no hypothesis".to_string()
            } else {
                listed.join(" | ")
            }
        );
        Attempt {
            fix,
            matches,
            inliers,
            report,
        }
    }
}

/// Peaks of 2D votes: repeatedly the vote with the most others within `radius_m`, and their
/// indices, those removed; strongest first.
fn vote_peaks(votes: &[[f64; 2]], radius_m: f64) -> Vec<Vec<usize>> {
    use std::collections::HashMap;
    let r2 = radius_m * radius_m;
    let near = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) <= r2;
    // Votes binned by cells of the radius: a vote's neighbours lie in its 3 x 3 cells.
    let cell_of = |v: &[f64; 2]| {
        (
            (v[0] / radius_m).floor() as i64,
            (v[1] / radius_m).floor() as i64,
        )
    };
    let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, v) in votes.iter().enumerate() {
        cells.entry(cell_of(v)).or_default().push(i);
    }
    let mut taken = vec![false; votes.len()];
    let neighbours = |i: usize, taken: &[bool], cells: &HashMap<(i64, i64), Vec<usize>>| {
        let (r, c) = cell_of(&votes[i]);
        let mut out = Vec::new();
        for dr in -1..=1 {
            for dc in -1..=1 {
                if let Some(members) = cells.get(&(r + dr, c + dc)) {
                    out.extend(
                        members
                            .iter()
                            .copied()
                            .filter(|&j| !taken[j] && near(&votes[i], &votes[j])),
                    );
                }
            }
        }
        out.sort_unstable();
        out
    };
    let mut peaks = Vec::new();
    while peaks.len() < MAX_HYPOTHESES {
        let best = (0..votes.len())
            .filter(|&i| !taken[i])
            .map(|i| (i, neighbours(i, &taken, &cells).len()))
            .max_by_key(|&(i, n)| (n, std::cmp::Reverse(i)));
        let Some((best, _)) = best else { break };
        let members = neighbours(best, &taken, &cells);
        for &j in &members {
            taken[j] = true;
        }
        peaks.push(members);
    }
    peaks
}

/// The covariance of a PnP pose (eye, then a small rotation of the camera in the local
/// frame) from its inliers, each point's ground error projected into its pixel beside a
/// pixel's floor, scaled up by the residuals where they exceed their model (Gauss-Newton at
/// the solution, numerical Jacobian).
fn pose_covariance(
    camera: &Camera,
    eye: &Vector3<f64>,
    rot_cam_to_local: &Matrix3<f64>,
    ideal: &[Vector2<f64>],
    points: &[Vector3<f64>],
    sigmas_m: &[f64],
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
        let p = &points[i];
        let at = project(&zero, p)?;
        let range = (p - eye).norm();
        let sigma = PIXEL_FLOOR_PX.hypot(camera.fu * sigmas_m[i] / range);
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
        chi2 += ((at - ideal[i]) / sigma).norm_squared();
    }
    let dof = (2 * inliers.len()).saturating_sub(6).max(1) as f64;
    let cov = info.try_inverse()? * (chi2 / dof).max(1.0);
    (cov.iter().all(|v| v.is_finite()) && (0..6).all(|k| cov[(k, k)] > 0.0)).then_some(cov)
}

/// The camera centre of a filter state in the world's local frame: its body position, the
/// lever through its attitude, and its velocity over `time_shift_s` (the time offset's
/// deviation from the mean the filter was propagated with), for the fix's measurement.
pub fn eye_of_state(
    local: &LocalTangentFrame,
    state: &vanspr_ukf::FilterState,
    lever_body_m: &Vector3<f64>,
    time_shift_s: f64,
) -> Vector3<f64> {
    let rot_ned_to_local = local.rot_ned_at_to_local(&state.nav.pos);
    local.ned_of(&state.nav.pos)
        + rot_ned_to_local
            * (state.nav.q_b_to_n * lever_body_m + state.nav.v_ned_mps * time_shift_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vanspr_render::BodyPose;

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
        let (world, camera, mount, mut renderer, local) = crate::front_end::tests::range_scene();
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
        capture.index_votes = index_votes;
        let mut predicted = truth;
        predicted.eye_local_m += Vector3::new(offset_ne_m[0], offset_ne_m[1], 0.0);
        predicted.rot_cam_to_local =
            *Rotation3::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians()).matrix()
                * truth.rot_cam_to_local;
        assert!(capture.is_lost(&predicted, &prediction(600.0)));
        let first = attempt_at(&mut capture, &predicted, 0, 600.0);
        assert!(
            first.fix.is_none() && first.report.contains("waiting"),
            "{}",
            first.report
        );
        let second = attempt_at(&mut capture, &predicted, 1, 600.0);
        let fix = second.fix.expect("the second attempt agrees");
        let error = fix.eye_local_m - truth.eye_local_m;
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

        let mut elsewhere = GlobalCapture::new(&world, &camera).expect("an index");
        elsewhere.index_votes = index_votes;
        let mut far = truth;
        far.eye_local_m += Vector3::new(far_north_m, 0.0, 0.0);
        for k in 0..3 {
            assert!(attempt_at(&mut elsewhere, &far, k, 300.0).fix.is_none());
        }
        (first.report, second.report)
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

    /// Votes around two true offsets and a scatter of outliers: the larger cluster comes first
    /// with its members' mean, the smaller second, and no outlier makes a peak of its own
    /// before them.
    #[test]
    fn the_strongest_cluster_of_votes_is_the_first_hypothesis() {
        let mut votes = Vec::new();
        for k in 0..30 {
            let d = (k as f64 * 0.7).sin() * 10.0;
            votes.push([500.0 + d, -640.0 - d]);
        }
        for k in 0..12 {
            votes.push([-1200.0 + k as f64, 300.0]);
        }
        for k in 0..20 {
            votes.push([
                (k as f64 * 397.0) % 3000.0 - 1500.0,
                (k as f64 * 911.0) % 3000.0 - 1500.0,
            ]);
        }
        let peaks = vote_peaks(&votes, 40.0);
        let mean = |members: &[usize], k: usize| {
            members.iter().map(|&j| votes[j][k]).sum::<f64>() / members.len() as f64
        };
        assert_eq!(peaks[0].len(), 30);
        assert!(
            (mean(&peaks[0], 0) - 500.0).abs() < 3.0 && (mean(&peaks[0], 1) + 640.0).abs() < 3.0
        );
        assert_eq!(peaks[1].len(), 12);
        assert!(peaks[2].len() < 5);
    }
}

//! Stage two, the index's votes: the rectified view described with SIFT (and, averaged to a
//! coarse layer's scale, again), matched against the index's features under the region, and
//! each match's vote for the position error clustered; each strong cluster's dense core is a
//! candidate with one correspondence per feature, for verification.

use std::collections::{BTreeSet, HashMap};

use nalgebra::{Vector2, Vector3};
use vanspr_render::ViewPose;
use vanspr_stages::StageClock;
use vanspr_vision::rectify::ray_meets_plane;
use vanspr_vision::{nearest_k, Features, Match, Sift};
use vanspr_world::imagery::{downsample, Raster};

use crate::region::{IndexFeatures, Region};
use crate::report::{Evidence, Unsearched};
use crate::verify::Correspondences;
use crate::{Prediction, Scene, ATTITUDE_ALLOWANCE_DEG, MAX_HYPOTHESES};

/// Each rectified feature votes with its this many nearest index features: among thousands of
/// similar candidates the right one is often not the nearest, and a ratio test would drop it;
/// the wrong votes scatter over the region while the right ones pile up.
const VOTES_PER_FEATURE: usize = 3;
/// Sigmas of the attitude's and height's errors a cluster of true votes is taken to span: a
/// wider cluster gathers more wrong votes (they crowd where the index is dense), a narrower
/// one splits the true votes (whose parts PnP then finds to be the same place).
const VOTE_SIGMAS: f64 = 1.5;
/// The fewest votes that makes a candidate.
const MIN_VOTES: usize = 8;

/// A cluster of votes as a hypothesis to verify: what made it, the position error it
/// implies, and its correspondences.
pub(crate) struct Candidate {
    pub evidence: Evidence,
    pub offset_ne_m: [f64; 2],
    pub correspondences: Correspondences,
}

/// The stage's detectors: SIFT of the view and of its copy averaged to a coarse layer's
/// scale; and whether its clusters are made (always, but in the tests of the structure's
/// search alone).
pub(crate) struct VoteStage {
    pub fine: Sift,
    pub coarse: Sift,
    pub enabled: bool,
}

/// One match's vote: the position error it implies (north, east), and its rectified and
/// index features.
struct Vote {
    offset_ne_m: [f64; 2],
    query: usize,
    train: usize,
}

/// The view's features: at its own texel, and where a coarse layer is, averaged to its scale.
fn describe(
    stage: &mut VoteStage,
    region: &Region,
    clock: &StageClock,
) -> Result<Features, Unsearched> {
    let view = &region.view;
    let [w, h] = view.size;
    let described = clock.time("capture: describe", || {
        let fine = stage
            .fine
            .detect(&view.gray, w as u32, h as u32, Some(&view.mask))?;
        match region.coarse_scale {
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
                let features = stage.coarse.detect(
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
    described.map_err(|_| Unsearched::SiftFailed)
}

/// The votes' clusters and their candidates; with the index matches made.
pub(crate) fn candidates(
    scene: &Scene,
    stage: &mut VoteStage,
    region: &Region,
    index: &IndexFeatures,
    pose: &ViewPose,
    prediction: &Prediction,
    clock: &StageClock,
) -> Result<(usize, Vec<Candidate>), Unsearched> {
    let real = describe(stage, region, clock)?;
    let matches: Vec<Match> = clock
        .time("capture: match", || {
            nearest_k(&real, &index.train, VOTES_PER_FEATURE)
        })
        .map_err(|e| Unsearched::MatchingFailed(e.to_string()))?
        .into_iter()
        .flatten()
        .collect();
    let seen = rays_of_features(scene, region, &real, pose);
    let votes = votes(&matches, &seen, index, pose);
    let radius_m = vote_radius_m(region, pose, prediction);
    let peaks = match stage.enabled {
        true => clock.time("capture: vote", || {
            vote_peaks(
                &votes.iter().map(|v| v.offset_ne_m).collect::<Vec<_>>(),
                radius_m,
            )
        }),
        false => vec![],
    };
    let candidates = peaks
        .into_iter()
        .take_while(|members| members.len() >= MIN_VOTES)
        .map(|members| {
            let (centre, chosen) = cluster_core(&votes, &members, radius_m, region.texel_m);
            Candidate {
                evidence: Evidence::Votes {
                    count: members.len(),
                },
                offset_ne_m: centre,
                correspondences: correspondences(&chosen, &votes, &seen, &real, index, region),
            }
        })
        .collect();
    Ok((matches.len(), candidates))
}

/// Each rectified feature's frame pixel, undistorted, and its ray in the local frame,
/// once: it votes with several matches and may stand in several hypotheses.
fn rays_of_features(
    scene: &Scene,
    region: &Region,
    real: &Features,
    pose: &ViewPose,
) -> Vec<Option<(Vector2<f64>, Vector3<f64>)>> {
    real.keypoints
        .iter()
        .map(|k| {
            let px = region.view.frame_px_of(&k.px)?;
            Some((
                scene.camera.undistort(&px)?,
                pose.rot_cam_to_local * scene.camera.ray(&px)?,
            ))
        })
        .collect()
}

/// Each match votes for the position error: where the index has the feature minus
/// where the prediction's ray through it meets the ground at the feature's own height
/// (the DEM's, known; the terrain under a prediction kilometres off is another height,
/// and a plane there would shift every vote along the view).
fn votes(
    matches: &[Match],
    seen: &[Option<(Vector2<f64>, Vector3<f64>)>],
    index: &IndexFeatures,
    pose: &ViewPose,
) -> Vec<Vote> {
    matches
        .iter()
        .filter_map(|m| {
            let p = &index.points[m.train];
            let (_, ray) = seen[m.query]?;
            let at = ray_meets_plane(&pose.eye_local_m, &ray, p.z, f64::INFINITY)?;
            Some(Vote {
                offset_ne_m: [p.x - at[0], p.y - at[1]],
                query: m.query,
                train: m.train,
            })
        })
        .collect()
}

/// A true match's vote is off by its features' localization (a few texels); and, for
/// the view as a whole, by the attitude's error turning it about the eye and the
/// height's error scaling it about the nadir: their common part shifts every vote alike,
/// their spread is the error times the view's half-diagonal (VOTE_SIGMAS of each, the
/// mount's allowance beside the attitude's).
fn vote_radius_m(region: &Region, pose: &ViewPose, prediction: &Prediction) -> f64 {
    let view = &region.view;
    let sigma_turn = prediction.sigma_att_rad + ATTITUDE_ALLOWANCE_DEG.to_radians() / 3.0;
    let height_m = (region.ground_down_m - pose.eye_local_m.z).max(1.0);
    let half_diagonal_m = 0.5 * view.texel_m * (view.size[0] as f64).hypot(view.size[1] as f64);
    8.0 * region.texel_m
        + VOTE_SIGMAS * (sigma_turn + prediction.sigma_down_m() / height_m) * half_diagonal_m
}

/// A cluster's dense core: within a third of the radius of its densest vote (the radius
/// bounds the true votes' spread; the wrong ones fill it evenly, the true ones crowd where
/// the realized errors put them). Its centre, and one vote per rectified feature and per
/// index feature, the one nearest the centre (a feature votes with its several nearest
/// candidates, at most one of them right; RANSAC's odds fall with the fourth power of the
/// wrong share).
fn cluster_core(
    votes: &[Vote],
    members: &[usize],
    radius_m: f64,
    texel_m: f64,
) -> ([f64; 2], Vec<usize>) {
    let core_m = (radius_m / 3.0).max(4.0 * texel_m);
    let at = |k: usize| votes[k].offset_ne_m;
    let near_core = |a: usize, b: usize| (at(a)[0] - at(b)[0]).hypot(at(a)[1] - at(b)[1]) <= core_m;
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
    let centre = [0, 1].map(|i| core.iter().map(|&k| at(k)[i]).sum::<f64>() / core.len() as f64);
    let distance = |k: usize| (at(k)[0] - centre[0]).hypot(at(k)[1] - centre[1]);
    let mut by_distance = core;
    by_distance.sort_by(|&a, &b| distance(a).total_cmp(&distance(b)).then(a.cmp(&b)));
    let (mut queries, mut trains) = (BTreeSet::new(), BTreeSet::new());
    let chosen = by_distance
        .into_iter()
        .filter(|&k| queries.insert(votes[k].query) & trains.insert(votes[k].train))
        .collect();
    (centre, chosen)
}

/// The chosen votes' correspondences: the undistorted frame pixel, the index's point, and
/// its sigma: the rectified keypoint's own localization on the ground (half a texel at its
/// octave, doubling per octave) beside the index point's.
fn correspondences(
    chosen: &[usize],
    votes: &[Vote],
    seen: &[Option<(Vector2<f64>, Vector3<f64>)>],
    real: &Features,
    index: &IndexFeatures,
    region: &Region,
) -> Correspondences {
    let mut out = Correspondences {
        systematic_m: index.systematic_m,
        ..Correspondences::default()
    };
    for &k in chosen {
        let Vote { query, train, .. } = votes[k];
        let Some((ideal_px, _)) = seen[query] else {
            continue;
        };
        out.ideal_px.push(ideal_px);
        out.points_m.push(index.points[train]);
        let located = region.view.texel_m * real.keypoints[query].pixel_sigma_px(0.5);
        out.sigmas_m.push(index.point_sigma_m[train].hypot(located));
    }
    out
}

/// Peaks of 2D votes: repeatedly the vote with the most others within `radius_m`, and their
/// indices, those removed; strongest first.
pub(crate) fn vote_peaks(votes: &[[f64; 2]], radius_m: f64) -> Vec<Vec<usize>> {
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
    let mut peaks = Vec::new();
    while peaks.len() < MAX_HYPOTHESES {
        let best = (0..votes.len())
            .filter(|&i| !taken[i])
            .map(|i| {
                (
                    i,
                    neighbours(votes, i, radius_m, &taken, &cells, cell_of).len(),
                )
            })
            .max_by_key(|&(i, n)| (n, std::cmp::Reverse(i)));
        let Some((best, _)) = best else { break };
        let members = neighbours(votes, best, radius_m, &taken, &cells, cell_of);
        for &j in &members {
            taken[j] = true;
        }
        peaks.push(members);
    }
    peaks
}

/// The votes not yet taken within `radius_m` of vote `i`, ascending.
fn neighbours(
    votes: &[[f64; 2]],
    i: usize,
    radius_m: f64,
    taken: &[bool],
    cells: &HashMap<(i64, i64), Vec<usize>>,
    cell_of: impl Fn(&[f64; 2]) -> (i64, i64),
) -> Vec<usize> {
    let r2 = radius_m * radius_m;
    let near = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) <= r2;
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
}

#[cfg(test)]
mod tests {
    use super::*;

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

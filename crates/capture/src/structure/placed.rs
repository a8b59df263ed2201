//! A correlation peak verified: the eye it implies, the view's textured patches found again
//! near where that eye puts them at the layer's fine level, those that one affine map
//! carries (a true peak's), and their PnP.

use nalgebra::{Vector2, Vector3};

use super::geometry::{affine_inliers, localization_m, textured_patches, Scaled, Window};
use super::{
    LayerSearch, Placed, ViewSearch, AFFINE_TOLERANCE_TEXELS, MIN_PATCH_SCORE, PATCH_RADIUS,
    SCALE_STEP,
};
use crate::report::{Evidence, Hypothesis, Patches, Refusal};
use crate::verify::{verify, Correspondences};
use crate::{ATTITUDE_ALLOWANCE_DEG, LOST_SIGMAS, MIN_INLIERS};
use vanspr_vision::correlate::locate_patch;
use vanspr_vision::rectify::ray_meets_plane;

/// A view patch to find again: its texel in the fine view, its frame pixel, its ray in the
/// local frame, and where the implied eye puts it on the terrain (north, east).
type Patch = (usize, usize, Vector2<f64>, Vector3<f64>, [f64; 2]);

/// A peak's patches found again at the fine level (in `view_fine`, the view at the
/// peak's scale there), and their PnP; `centre` is where the peak puts the view's centre
/// (local north and east) and the terrain's down there.
pub(super) fn verify_placed(
    s: &ViewSearch,
    search: &LayerSearch,
    placed: &Placed,
    centre: ([f64; 2], f64),
    view_fine: Option<&Scaled>,
) -> Hypothesis {
    let mut evidence = Evidence::Correlation {
        score: placed.peak.score,
        layer: search.index,
        texel_m: search.window.texel_m,
        scale: placed.scale,
        patches: None,
    };
    let refused = |evidence: &Evidence, why: Refusal, offset_ne_m: [f64; 2]| Hypothesis {
        evidence: evidence.clone(),
        offset_ne_m,
        outcome: Err(why),
        inliers: 0,
    };
    let Some(eye) = implied_eye(s, placed, centre) else {
        return refused(&evidence, Refusal::CentreOffFrame, [0.0; 2]);
    };
    let rough = [eye.x - s.pose.eye_local_m.x, eye.y - s.pose.eye_local_m.y];
    let Some(view_fine) = view_fine else {
        return refused(&evidence, Refusal::NoResample, rough);
    };
    let fine_texel = search.layer.level_texel_m(search.fine);
    let patches = patches_on_terrain(s, view_fine, &eye, centre.1);
    if patches.len() < MIN_INLIERS {
        return refused(&evidence, Refusal::FewPatches(patches.len()), rough);
    }
    let radius = patch_search_radius(s, search, view_fine, fine_texel);
    let Some(found) = find_patches(s, search, view_fine, &patches, &eye, radius) else {
        return refused(&evidence, Refusal::OffLayer, rough);
    };
    // A wrong peak's patches are found anywhere in their searches, a true one's where
    // one smooth map puts them: their expected places already follow the terrain, and
    // what remains of a true peak's error (its shift, the eye's height and heading) is
    // near affine. Only the patches that one affine map carries to within a texel of where
    // they were found stand for the hypothesis.
    let (from, to): (Vec<[f64; 2]>, Vec<[f64; 2]>) = found.expected_found.iter().copied().unzip();
    let agreeing = affine_inliers(&from, &to, AFFINE_TOLERANCE_TEXELS);
    if let Evidence::Correlation { patches: p, .. } = &mut evidence {
        *p = Some(Patches {
            found: from.len(),
            looked_for: patches.len(),
            fine_texel_m: fine_texel,
            agreeing: agreeing.len(),
        });
    }
    if agreeing.len() < MIN_INLIERS {
        return refused(&evidence, Refusal::FewAgreeing(agreeing.len()), rough);
    }
    let (correspondences, offset_ne_m) = found.agreeing(&agreeing, search.systematic);
    let (inliers, outcome) = verify(
        s.scene.camera,
        &correspondences,
        offset_ne_m,
        s.pose,
        s.prediction,
    );
    Hypothesis {
        evidence,
        offset_ne_m,
        outcome,
        inliers,
    }
}

/// A view pixel's frame pixel and its ray in the local frame, from the predicted attitude.
fn ray_of(s: &ViewSearch, q: &Vector2<f64>) -> Option<(Vector2<f64>, Vector3<f64>)> {
    let frame_px = s.view.frame_px_of(q)?;
    Some((
        frame_px,
        s.pose.rot_cam_to_local * s.scene.camera.ray(&frame_px)?,
    ))
}

/// The eye the peak implies: the view's centre on the ground where the peak puts it,
/// seen from the height above that ground the peak's scale gives (the plane's height
/// times the scale), along the centre's ray.
fn implied_eye(s: &ViewSearch, placed: &Placed, centre: ([f64; 2], f64)) -> Option<Vector3<f64>> {
    let view = s.view;
    let centre_px = Vector2::new(view.size[0] as f64 / 2.0, view.size[1] as f64 / 2.0);
    let (centre_ne, centre_down) = centre;
    let (_, centre_ray) = ray_of(s, &centre_px)?;
    let height_m = placed.scale * (view.ground_down_m - s.pose.eye_local_m.z);
    let along = height_m / centre_ray.z.max(1e-6);
    Some(Vector3::new(
        centre_ne[0] - along * centre_ray.x,
        centre_ne[1] - along * centre_ray.y,
        centre_down - height_m,
    ))
}

/// The fine view's textured patches whose rays from `eye` meet the terrain, with where
/// (the plane's point, then the terrain's height there, three times: the view was
/// rectified onto a plane, and the ground's relief displaces its far parts by their height
/// over the plane times their range over the height).
fn patches_on_terrain(
    s: &ViewSearch,
    view_fine: &Scaled,
    eye: &Vector3<f64>,
    centre_down: f64,
) -> Vec<Patch> {
    let on_terrain = |ray: &Vector3<f64>| {
        let mut down = centre_down;
        let mut at = None;
        for _ in 0..3 {
            let p = ray_meets_plane(eye, ray, down, f64::INFINITY)?;
            down = s.scene.world.terrain_down_at(p[0], p[1])?;
            at = Some(p);
        }
        at.map(|p| (p, down))
    };
    textured_patches(&view_fine.image)
        .into_iter()
        .filter_map(|(_, u, v)| {
            let q = view_fine.view_px(u as f64, v as f64);
            let (frame_px, ray) = ray_of(s, &q)?;
            let (ne, _) = on_terrain(&ray)?;
            Some((u, v, frame_px, ray, ne))
        })
        .collect()
}

/// Patches are searched where the eye puts them, within the coarse texel's rounding,
/// half a scale step and the attitude's error over the view's half-diagonal: fine texels.
fn patch_search_radius(
    s: &ViewSearch,
    search: &LayerSearch,
    view_fine: &Scaled,
    fine_texel: f64,
) -> usize {
    let [fw, fh] = view_fine.image.size;
    let half_diagonal = 0.5 * (fw as f64).hypot(fh as f64);
    let sigma_turn = s.prediction.sigma_att_rad + ATTITUDE_ALLOWANCE_DEG.to_radians() / 3.0;
    (search.window.texel_m / fine_texel
        + 0.5 * (SCALE_STEP - 1.0) * half_diagonal
        + LOST_SIGMAS * sigma_turn * half_diagonal)
        .ceil()
        .clamp(2.0, 16.0) as usize
}

/// The patches found again at the fine level: each one's undistorted frame pixel, its
/// point on the terrain, its vote (its place minus where the predicted ray meets the
/// ground there), where it was expected and found (fine texels), and its ground sigma.
#[derive(Default)]
struct FoundPatches {
    ideal_px: Vec<Vector2<f64>>,
    points_m: Vec<Vector3<f64>>,
    offsets: Vec<[f64; 2]>,
    expected_found: Vec<([f64; 2], [f64; 2])>,
    sigmas_m: Vec<f64>,
}

impl FoundPatches {
    /// The `agreeing` patches as correspondences (with the layer's `systematic` error), and
    /// the position error their votes' median implies.
    fn agreeing(&self, agreeing: &[usize], systematic: (f64, f64)) -> (Correspondences, [f64; 2]) {
        let correspondences = Correspondences {
            ideal_px: agreeing.iter().map(|&i| self.ideal_px[i]).collect(),
            points_m: agreeing.iter().map(|&i| self.points_m[i]).collect(),
            sigmas_m: agreeing.iter().map(|&i| self.sigmas_m[i]).collect(),
            systematic_m: systematic,
        };
        let offsets: Vec<[f64; 2]> = agreeing.iter().map(|&i| self.offsets[i]).collect();
        let median = |i: usize| {
            let mut v: Vec<f64> = offsets.iter().map(|o| o[i]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        (correspondences, [median(0), median(1)])
    }
}

/// The patches located in the fine level's window around their expected places (within
/// `radius` texels); None where that window is off the layer.
fn find_patches(
    s: &ViewSearch,
    search: &LayerSearch,
    view_fine: &Scaled,
    patches: &[Patch],
    eye: &Vector3<f64>,
    radius: usize,
) -> Option<FoundPatches> {
    let fine_texel = search.layer.level_texel_m(search.fine);
    // The fine window: the patches' expected places, with the search's margin.
    let margin = (radius + PATCH_RADIUS + 2) as f64 * fine_texel;
    let extreme = |i: usize, pick: fn(f64, f64) -> f64, from: f64| {
        patches.iter().map(|p| p.4[i]).fold(from, pick)
    };
    let box_ne = [
        extreme(0, f64::min, f64::INFINITY) - margin,
        extreme(1, f64::min, f64::INFINITY) - margin,
        extreme(0, f64::max, f64::NEG_INFINITY) + margin,
        extreme(1, f64::max, f64::NEG_INFINITY) + margin,
    ];
    let fine_window = Window::of(s.scene.world, search.index, search.fine, box_ne, 0)?;
    let mut found = FoundPatches::default();
    for &(u, v, frame_px, ray, expected_ne) in patches {
        let expected = fine_window.texel_of(expected_ne);
        let Some((at, score)) = locate_patch(
            &fine_window.image,
            &view_fine.image,
            [u, v],
            PATCH_RADIUS,
            expected,
            radius,
        ) else {
            continue;
        };
        if score < MIN_PATCH_SCORE {
            continue;
        }
        let ne = fine_window.ne_of(at);
        let Some(down) = s.scene.world.terrain_down_at(ne[0], ne[1]) else {
            continue;
        };
        let Some(ideal_px) = s.scene.camera.undistort(&frame_px) else {
            continue;
        };
        let Some(meets) = ray_meets_plane(&s.pose.eye_local_m, &ray, down, f64::INFINITY) else {
            continue;
        };
        let point = Vector3::new(ne[0], ne[1], down);
        found.ideal_px.push(ideal_px);
        found.points_m.push(point);
        found.offsets.push([ne[0] - meets[0], ne[1] - meets[1]]);
        found.expected_found.push((expected, at));
        found.sigmas_m.push(localization_m(
            fine_texel,
            &(point - eye),
            s.scene.camera.fu,
        ));
    }
    Some(found)
}

//! Stage one, the search region and levels: the ground plane the frame is rectified onto,
//! the rectified view's texel, the index levels near that scale (and a coarse layer's, where
//! one is coarser than the view), the frame rectified, and the index's features under the
//! view's ground box grown by the prior's 3 sigmas.

use nalgebra::{Vector2, Vector3};
use vanspr_render::ViewPose;
use vanspr_stages::StageClock;
use vanspr_vision::rectify::{ground_point, rectify, GroundView};
use vanspr_vision::{Features, Keypoint};
use vanspr_world::map_index::MapLevel;

use crate::report::Unsearched;
use crate::{Prediction, Scene, LOST_SIGMAS, MIN_INLIERS};

/// Largest rectified image, texels a side.
const MAX_RECTIFIED_SIDE: usize = 1024;
/// Index levels within this factor of the rectified texel are searched.
pub(crate) const SCALE_SPAN: f64 = 2.5;

/// The frame rectified onto the region's ground, and where it is searched.
pub(crate) struct Region {
    /// The plane's down, local metres, and the range of the region's ground (highest,
    /// lowest).
    pub ground_down_m: f64,
    pub region_downs_m: [f64; 2],
    /// The texel the view was rectified at, and the box-averagings that bring it to a
    /// coarser layer's scale, if one is.
    pub texel_m: f64,
    pub coarse_scale: Option<u32>,
    pub view: GroundView,
    /// South, west, north, east, local metres.
    pub area_m: [f64; 4],
}

/// The index's features under a region, as matching takes them: descriptors and keypoints
/// (the keypoint's pixel is the feature's east and north), their 3D points and sigmas, and
/// the searched levels' largest systematic error (horizontal, vertical).
pub(crate) struct IndexFeatures {
    pub train: Features,
    pub points: Vec<Vector3<f64>>,
    pub point_sigma_m: Vec<f64>,
    pub systematic_m: (f64, f64),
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
    scene: &Scene,
    eye_local_m: &Vector3<f64>,
    prediction: &Prediction,
) -> (f64, [f64; 2]) {
    let [sn, se] = prediction.sigma_ne_m().map(|s| LOST_SIGMAS * s);
    let mut downs: Vec<f64> = (0..49)
        .filter_map(|k| {
            let (i, j) = ((k / 7) as f64 / 3.0 - 1.0, (k % 7) as f64 / 3.0 - 1.0);
            scene
                .world
                .terrain_down_at(eye_local_m.x + i * sn, eye_local_m.y + j * se)
        })
        .collect();
    downs.sort_by(f64::total_cmp);
    match (downs.get(downs.len() * 9 / 10), downs.first(), downs.last()) {
        (Some(plane), Some(highest), Some(lowest)) => (*plane, [*highest, *lowest]),
        _ => {
            let origin = scene.terrain_down_or_origin_m(eye_local_m);
            (origin, [origin; 2])
        }
    }
}

/// The half-width of the view on the ground (from the principal point's ground point to
/// the left edge's) and the ground texel of its near part; None where the principal ray
/// misses the ground.
pub(crate) fn view_scale(scene: &Scene, pose: &ViewPose, ground_down_m: f64) -> Option<(f64, f64)> {
    let camera = scene.camera;
    let h = f64::from(camera.size[1]);
    let centre_px = Vector2::new(camera.cu, camera.cv);
    let far = 1e7;
    let point = |px: &Vector2<f64>| {
        ground_point(
            camera,
            &pose.eye_local_m,
            &pose.rot_cam_to_local,
            ground_down_m,
            px,
            far,
        )
    };
    let centre = point(&centre_px)?;
    let left = point(&Vector2::new(0.0, h / 2.0)).or_else(|| point(&Vector2::new(0.0, h - 1.0)))?;
    let half_width = (centre[0] - left[0]).hypot(centre[1] - left[1]);
    // The texel of the view's near part (three quarters down the frame), where most of
    // what is rectified lies: across the view range / f, along it stretched by the
    // depression; their geometric mean.
    let near = point(&Vector2::new(camera.cu, 0.75 * h)).unwrap_or(centre);
    let ground = Vector3::new(near[0], near[1], ground_down_m);
    let range = (ground - pose.eye_local_m).norm();
    let depression = ((ground_down_m - pose.eye_local_m.z) / range).clamp(0.05, 1.0);
    let across = range / camera.fu;
    Some((half_width, across / depression.sqrt()))
}

/// How many 2x2 box-averagings of the rectified view (of `texel_m`) bring it near the
/// native texel of the next imagery layer at least 2.5 times coarser, if any: the fine
/// view's strongest features are its own fine texture (the ground's detail that a coarse
/// orthoimage never had), and a coarse layer's features are found only in a view averaged
/// to its scale.
fn coarse_scale(scene: &Scene, texel_m: f64) -> Option<u32> {
    let index = &scene.world.map_index;
    let native = |l: &MapLevel| {
        index
            .iter()
            .filter(|o| o.info.layer == l.info.layer)
            .all(|o| o.info.texel_m >= l.info.texel_m)
    };
    let coarse = index
        .iter()
        .filter(|l| native(l) && l.info.texel_m >= SCALE_SPAN * texel_m)
        .map(|l| l.info.texel_m)
        .fold(f64::INFINITY, f64::min);
    coarse
        .is_finite()
        .then(|| (coarse / texel_m).log2().round().clamp(1.0, 4.0) as u32)
}

/// The index levels searched at `texel_m`: those near it or near its coarse scale, else the
/// nearest one (a view higher or lower than any level's scale).
pub(crate) fn search_levels<'w>(
    scene: &Scene<'w>,
    texel_m: f64,
    coarse_scale: Option<u32>,
) -> Vec<&'w MapLevel> {
    let index = &scene.world.map_index;
    let near =
        |l: &MapLevel, t: f64| l.info.texel_m <= SCALE_SPAN * t && l.info.texel_m * SCALE_SPAN >= t;
    let levels: Vec<&MapLevel> = index
        .iter()
        .filter(|l| {
            near(l, texel_m)
                || coarse_scale.is_some_and(|k| near(l, texel_m * f64::from(1u32 << k)))
        })
        .collect();
    if !levels.is_empty() {
        return levels;
    }
    let nearest = index.iter().min_by(|a, b| {
        (a.info.texel_m / texel_m)
            .ln()
            .abs()
            .total_cmp(&(b.info.texel_m / texel_m).ln().abs())
    });
    nearest.into_iter().collect()
}

/// The frame `gray` rectified from the predicted `pose` onto the region's ground, and the
/// region searched.
pub(crate) fn region(
    scene: &Scene,
    gray: &[u8],
    pose: &ViewPose,
    prediction: &Prediction,
    clock: &StageClock,
) -> Result<Region, Unsearched> {
    let (down, region_downs) = ground_down_m(scene, &pose.eye_local_m, prediction);
    let (_, texel_m) = view_scale(scene, pose, down).ok_or(Unsearched::ViewMissesGround)?;
    let finest = scene
        .world
        .map_index
        .iter()
        .map(|l| l.info.texel_m)
        .fold(f64::INFINITY, f64::min);
    let texel_m = texel_m.max(finest / 1.5);
    let coarse_scale = coarse_scale(scene, texel_m);
    let view = clock
        .time("capture: rectify", || {
            rectify(
                gray,
                scene.camera,
                &pose.eye_local_m,
                &pose.rot_cam_to_local,
                down,
                texel_m,
                MAX_RECTIFIED_SIDE,
            )
        })
        .ok_or(Unsearched::ViewMissesGround)?;
    // The search region: the view's ground box grown by the prior's 3 sigmas.
    let [sn, se] = prediction.sigma_ne_m().map(|s| LOST_SIGMAS * s);
    let top = view.north_m;
    let bottom = view.north_m - view.size[1] as f64 * view.texel_m;
    let right = view.west_m + view.size[0] as f64 * view.texel_m;
    let area_m = [bottom - sn, view.west_m - se, top + sn, right + se];
    Ok(Region {
        ground_down_m: down,
        region_downs_m: region_downs,
        texel_m,
        coarse_scale,
        view,
        area_m,
    })
}

/// The features of `levels` under the region: too few is no imagery under it.
pub(crate) fn index_features(
    levels: &[&MapLevel],
    region: &Region,
) -> Result<IndexFeatures, Unsearched> {
    let area = region.area_m;
    let mut keypoints = Vec::new();
    let mut bytes = Vec::new();
    let mut points = Vec::new();
    let mut point_sigma_m = Vec::new();
    let mut systematic = (0.0f64, 0.0f64);
    for level in levels {
        let found = level
            .in_area(area)
            .map_err(|e| Unsearched::IndexUnreadable(e.to_string()))?;
        let localization = 0.5 * level.info.texel_m;
        let sys_h = (level.info.sigma_h_m.powi(2) - localization.powi(2))
            .max(0.0)
            .sqrt();
        if !found.is_empty() {
            systematic = (
                systematic.0.max(sys_h),
                systematic.1.max(level.info.sigma_v_m),
            );
        }
        for (chunk, i) in found
            .iter()
            .flat_map(|(chunk, ids)| ids.iter().map(move |&i| (chunk, i)))
        {
            let f = &chunk.features[i];
            keypoints.push(Keypoint {
                px: Vector2::new(f64::from(f.point_ned_m[1]), f64::from(f.point_ned_m[0])),
                octave: 0,
                size_px: f64::from(f.size_m),
                response: f64::from(f.response),
            });
            bytes.extend_from_slice(chunk.descriptor(i));
            points.push(Vector3::from(f.point_ned_m.map(f64::from)));
            point_sigma_m.push(localization.max(0.1 * f64::from(f.size_m)));
        }
    }
    if keypoints.len() < MIN_INLIERS {
        return Err(Unsearched::NoImagery {
            extent_m: [area[2] - area[0], area[3] - area[1]],
            features: keypoints.len(),
            texel_m: region.texel_m,
        });
    }
    let train = Features::from_descriptor_bytes(keypoints, &bytes)
        .map_err(|_| Unsearched::DescriptorsUnreadable)?;
    Ok(IndexFeatures {
        train,
        points,
        point_sigma_m,
        systematic_m: systematic,
    })
}

//! The structure search's geometry: a view resampled to a level's texel, a level's window
//! on the ground, the patches worth correlating, a patch's ground error, and the affine map
//! that a true placement's patches share.

use nalgebra::Vector2;
use vanspr_vision::correlate::MaskedImage;
use vanspr_world::imagery::seen_window;

use super::{
    AFFINE_SAMPLES, MAX_PATCHES, MIN_PATCH_SD, MIN_TEXTURE_SD, PATCH_RADIUS, PATCH_SPACING,
    TEXTURE_RADIUS,
};

/// A view resampled to a layer level's texel, its textured part cut out: the cut's
/// top-left texel in the resampled view and the ratio of the resampled size to the view's.
pub(super) struct Scaled {
    pub image: MaskedImage,
    origin: [usize; 2],
    ratio: [f64; 2],
}

impl Scaled {
    pub fn of(view: &MaskedImage, factor: f64) -> Option<Self> {
        let resized = view.resized(factor).ok()?;
        let ratio = [0, 1].map(|i| resized.size[i] as f64 / view.size[i] as f64);
        let (image, origin) = resized
            .textured(TEXTURE_RADIUS, MIN_TEXTURE_SD)
            .cropped_to_data()?;
        Some(Self {
            image,
            origin,
            ratio,
        })
    }

    /// The view pixel its texel `(u, v)` is centred on (OpenCV's area-resize convention).
    pub fn view_px(&self, u: f64, v: f64) -> Vector2<f64> {
        Vector2::new(
            (u + self.origin[0] as f64 + 0.5) / self.ratio[0] - 0.5,
            (v + self.origin[1] as f64 + 0.5) / self.ratio[1] - 0.5,
        )
    }

    /// Its texel at a view pixel.
    pub fn texel_of(&self, q: &Vector2<f64>) -> [f64; 2] {
        [
            (q.x + 0.5) * self.ratio[0] - 0.5 - self.origin[0] as f64,
            (q.y + 0.5) * self.ratio[1] - 0.5 - self.origin[1] as f64,
        ]
    }
}

/// A level's window: its image, top edge's north and left edge's east, and texel.
pub(super) struct Window {
    pub image: MaskedImage,
    north_m: f64,
    west_m: f64,
    pub texel_m: f64,
}

impl Window {
    /// Layer `index`'s level `level` over `area_ne_m` as the world's renders show that ground
    /// (where a finer layer covers it, the finer layer), bordered by `pad` texels.
    pub fn of(
        world: &vanspr_world::World,
        index: usize,
        level: usize,
        area_ne_m: [f64; 4],
        pad: usize,
    ) -> Option<Self> {
        let layers = &world.metadata.imagery_layers;
        let (raster, north_m, west_m) =
            seen_window(layers, &world.imagery, index, level, area_ne_m)?;
        let texel_m = layers.get(index)?.level_texel_m(level);
        let image = MaskedImage::new(raster.gray, raster.coverage, [raster.width, raster.height])
            .ok()?
            .padded(pad);
        Some(Self {
            image,
            north_m: north_m + pad as f64 * texel_m,
            west_m: west_m - pad as f64 * texel_m,
            texel_m,
        })
    }

    /// The (fractional) texel of a local north and east.
    pub fn texel_of(&self, ne_m: [f64; 2]) -> [f64; 2] {
        [
            (ne_m[1] - self.west_m) / self.texel_m - 0.5,
            (self.north_m - ne_m[0]) / self.texel_m - 0.5,
        ]
    }

    /// The local north and east of a (fractional) texel.
    pub fn ne_of(&self, xy: [f64; 2]) -> [f64; 2] {
        [
            self.north_m - (xy[1] + 0.5) * self.texel_m,
            self.west_m + (xy[0] + 0.5) * self.texel_m,
        ]
    }
}

/// The centres of the view's patches with contrast enough to be found by correlation, on a
/// grid, the most contrasted first, at most `MAX_PATCHES`.
pub(super) fn textured_patches(view: &MaskedImage) -> Vec<(f64, usize, usize)> {
    let [w, h] = view.size;
    let mut patches: Vec<(f64, usize, usize)> = (PATCH_RADIUS..h.saturating_sub(PATCH_RADIUS))
        .step_by(PATCH_SPACING)
        .flat_map(|v| {
            (PATCH_RADIUS..w.saturating_sub(PATCH_RADIUS))
                .step_by(PATCH_SPACING)
                .map(move |u| (u, v))
        })
        .filter_map(|(u, v)| {
            let sd = view.patch_sd(u, v, PATCH_RADIUS)?;
            (sd >= MIN_PATCH_SD).then_some((sd, u, v))
        })
        .collect();
    patches.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    patches.truncate(MAX_PATCHES);
    patches
}

/// A patch correspondence's ground error, seen from `eye_to_point_m` away by a camera of
/// focal length `focal_px`: half a texel where the layer has it, and half of what the view
/// resolves there, a texel or the frame's pixel on the ground stretched along the view by the
/// depression (at 2 km and 13 degrees a pixel spans 7.6 m along the view).
pub(super) fn localization_m(
    texel_m: f64,
    eye_to_point_m: &nalgebra::Vector3<f64>,
    focal_px: f64,
) -> f64 {
    let range = eye_to_point_m.norm();
    let sin_depression = (eye_to_point_m.z / range).clamp(0.05, 1.0);
    let footprint = range / (focal_px * sin_depression);
    (0.5 * texel_m).hypot(0.5 * texel_m.max(footprint))
}

/// The largest set of pairs `from[i] -> to[i]` that one affine map carries to within
/// `tolerance` (RANSAC over 3-pair samples drawn by a fixed sequence, so a run repeats; the
/// best sample's map refitted to its inliers by least squares and its inliers taken again).
pub(super) fn affine_inliers(from: &[[f64; 2]], to: &[[f64; 2]], tolerance: f64) -> Vec<usize> {
    let n = from.len();
    if n < 3 {
        return vec![];
    }
    let inliers_of = |map: &nalgebra::Matrix2x3<f64>| -> Vec<usize> {
        (0..n)
            .filter(|&i| {
                let p = map * nalgebra::Vector3::new(from[i][0], from[i][1], 1.0);
                (p.x - to[i][0]).hypot(p.y - to[i][1]) <= tolerance
            })
            .collect()
    };
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = |bound: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % bound as u64) as usize
    };
    let mut best: Vec<usize> = Vec::new();
    for _ in 0..AFFINE_SAMPLES {
        let sample = [next(n), next(n), next(n)];
        if sample[0] == sample[1] || sample[1] == sample[2] || sample[0] == sample[2] {
            continue;
        }
        let Some(map) = fit_affine(from, to, &sample) else {
            continue;
        };
        let inliers = inliers_of(&map);
        if inliers.len() > best.len() {
            best = inliers;
        }
    }
    match fit_affine(from, to, &best) {
        Some(map) if best.len() >= 3 => inliers_of(&map),
        _ => best,
    }
}

/// The least-squares affine map carrying `from[i]` to `to[i]` over `chosen`; None where the
/// points are collinear.
fn fit_affine(
    from: &[[f64; 2]],
    to: &[[f64; 2]],
    chosen: &[usize],
) -> Option<nalgebra::Matrix2x3<f64>> {
    let mut normal = nalgebra::Matrix3::zeros();
    let mut right = nalgebra::Matrix3x2::zeros();
    for &i in chosen {
        let x = nalgebra::Vector3::new(from[i][0], from[i][1], 1.0);
        normal += x * x.transpose();
        right += x * nalgebra::RowVector2::new(to[i][0], to[i][1]);
    }
    let solved = normal.lu().solve(&right)?;
    let map = solved.transpose();
    (map.iter().all(|v| v.is_finite()) && map.fixed_view::<2, 2>(0, 0).determinant().abs() > 1e-9)
        .then_some(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Forty pairs on one affine map (a turn of 3 degrees, 5 % of scale, a shift) with a
    /// tenth of a texel of noise, and twenty scattered at random within 16 texels of it: the
    /// forty are the inliers and none of the twenty; pairs with no common map have no
    /// consensus beyond chance.
    #[test]
    fn the_pairs_of_one_affine_map_are_found_among_scattered_ones() {
        let map = |p: [f64; 2]| {
            let (c, s) = (
                3f64.to_radians().cos() * 1.05,
                3f64.to_radians().sin() * 1.05,
            );
            [c * p[0] - s * p[1] + 12.5, s * p[0] + c * p[1] - 7.0]
        };
        let mut state = 7u64;
        let mut uniform = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut from, mut to) = (Vec::new(), Vec::new());
        for i in 0..60 {
            let p = [uniform() * 150.0, uniform() * 100.0];
            let q = map(p);
            let noise = if i < 40 { 0.1 } else { 16.0 };
            let scatter = |u: f64| (2.0 * u - 1.0) * noise;
            from.push(p);
            to.push([q[0] + scatter(uniform()), q[1] + scatter(uniform())]);
        }
        let inliers = affine_inliers(&from, &to, 1.0);
        assert!(
            inliers.iter().filter(|&&i| i < 40).count() == 40,
            "{inliers:?}"
        );
        assert!(
            inliers.iter().filter(|&&i| i >= 40).count() <= 1,
            "{inliers:?}"
        );

        let scattered: Vec<[f64; 2]> = from
            .iter()
            .map(|p| {
                [
                    p[0] + 32.0 * (uniform() - 0.5),
                    p[1] + 32.0 * (uniform() - 0.5),
                ]
            })
            .collect();
        assert!(affine_inliers(&from, &scattered, 1.0).len() < 8);
    }
}

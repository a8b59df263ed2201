//! Stage three, capture by structure: the rectified frame, averaged to an imagery layer's
//! scale, correlated with the layer's own texels over the search region. Over a coarse layer
//! (the range world's 5 m base) the frame's SIFT keypoints are its fine detail, which the
//! layer never had, and the layer's features are few and alike; the layout of a whole view's
//! worth of fields is distinctive. Each correlation peak is a hypothesis: patches of the
//! view are found again near it at the layer's finest level the view resolves
//! ([`placed`]), and those correspondences (frame pixel, layer texel on the terrain) go to
//! the same PnP verification as the index's votes.

mod geometry;
mod placed;

use std::cell::OnceCell;

use nalgebra::Vector2;
use vanspr_render::ViewPose;
use vanspr_vision::correlate::{correlation_peaks, MaskedImage, Peak};
use vanspr_vision::rectify::GroundView;
use vanspr_world::imagery::levels_per_tile;
use vanspr_world::metadata::ImageryLayer;

use self::geometry::{textured_patches, Scaled, Window};
use crate::region::Region;
use crate::report::Hypothesis;
use crate::{Prediction, Scene, LOST_SIGMAS, MIN_INLIERS};

/// The coarse search's image, texels a side at most: the layer's pyramid is climbed until the
/// search region fits (a 3 km sigma's region is 20 km across).
const MAX_SEARCH_TEXELS: f64 = 640.0;
/// The view must span this many of a level's texels on its shorter side to be correlated
/// there: fewer hold too little structure to be told from elsewhere.
const MIN_TEMPLATE_TEXELS: f64 = 24.0;
/// The coarse search climbs the pyramid only while the view, at its smallest scale, still
/// spans this many texels on its shorter side: a view of fewer is found as well in wrong
/// places (the 500 ft cruise's view, 40 x 28 texels at 10 m, never ranked its true place
/// among the best four; at 5 m it spans twice that).
const MIN_SEARCH_TEMPLATE_TEXELS: f64 = 48.0;
/// Peaks taken at each scale, those kept over all scales (whose scale fits the terrain
/// under them), and the share of the view's data that must fall on imagery.
const PEAKS_PER_SCALE: usize = 8;
const PEAKS: usize = 4;
const MIN_OVERLAP: f64 = 0.9;
/// The window's terrain is sampled on this many cells a side to bound each scale's search.
const TERRAIN_CELLS: usize = 16;
/// The view's scale is unknown as the height above the ground under the true position is:
/// it is searched in steps of this ratio (half a step misaligns the view's edge by 4 % of
/// its half-width), at most this many.
const SCALE_STEP: f64 = 1.08;
const MAX_SCALES: usize = 7;
/// Layers are correlated only where their texel is this many times the view's: at the view's
/// own scale the index's SIFT features are the view's own (the range world's 1 m inset under
/// a 1.3-2.4 m view), and the votes find them; structure is for a layer coarser than the
/// detail the view resolves.
const COARSER_THAN_VIEW: f64 = 1.5;
/// Patches: their radius and spacing (texels of the fine level), the most per hypothesis,
/// the least contrast one needs (gray levels, standard deviation) and the least correlation
/// at which one is found.
const PATCH_RADIUS: usize = 5;
const PATCH_SPACING: usize = 4;
const MAX_PATCHES: usize = 150;
const MIN_PATCH_SD: f64 = 4.0;
const MIN_PATCH_SCORE: f64 = 0.6;
/// A view's texel is correlated only where the square of this radius around it varies by
/// this many gray levels (standard deviation): the simulated ground beyond the imagery is
/// flat, and so is a hazed far field; either would hold the true placement off the imagery.
const TEXTURE_RADIUS: usize = 2;
const MIN_TEXTURE_SD: f64 = 1.5;
/// How far (fine texels) a patch may be from where the hypothesis's affine map puts it, and
/// the RANSAC samples that find the map.
const AFFINE_TOLERANCE_TEXELS: f64 = 1.0;
const AFFINE_SAMPLES: usize = 300;

/// A correlation peak over all scales: the scale, the scaled view and the peak.
struct Placed<'v> {
    scale: f64,
    /// Its scale's place in the layer's list of scaled views.
    scale_index: usize,
    view: &'v Scaled,
    peak: Peak,
}

impl Placed<'_> {
    /// Where the peak puts a view pixel's ground, local north and east, through the coarse
    /// window it was found in.
    fn ne_of_view_px(&self, window: &Window, q: &Vector2<f64>) -> [f64; 2] {
        let [u, v] = self.view.texel_of(q);
        window.ne_of([self.peak.xy[0] + u, self.peak.xy[1] + v])
    }
}

/// What one layer's hypotheses are verified against: the layer, the finest level the view
/// resolves (where patches are found), the coarse search's window and the layer's systematic
/// error (horizontal and vertical sigmas).
struct LayerSearch<'l> {
    index: usize,
    layer: &'l ImageryLayer,
    fine: usize,
    window: Window,
    systematic: (f64, f64),
}

/// A layer's coarse search, before its peaks: the search, the level searched and the view
/// at each of its scales there.
struct CoarseSearch<'l> {
    search: LayerSearch<'l>,
    coarse: usize,
    scaled: Vec<(f64, Scaled)>,
}

/// The heights a peak's scale must fit: the ground under it is known, the eye's height
/// within its 3 sigmas, the scale within a step.
#[derive(Clone, Copy)]
struct HeightBand {
    eye_down: f64,
    plane_height: f64,
    sigma_height: f64,
    step: f64,
}

impl HeightBand {
    fn fits(&self, scale: f64, down: f64) -> bool {
        let lowest = (down - self.eye_down - self.sigma_height) / self.plane_height;
        let highest = (down - self.eye_down + self.sigma_height) / self.plane_height;
        scale * self.step >= lowest && scale <= highest * self.step
    }
}

/// What every layer's search shares: the scene, the view (and its masked image), its scales,
/// the region and the prediction.
struct ViewSearch<'a> {
    scene: &'a Scene<'a>,
    view: &'a GroundView,
    masked: MaskedImage,
    scales: Vec<f64>,
    area: [f64; 4],
    pose: &'a ViewPose,
    prediction: &'a Prediction,
}

/// Hypotheses from the view's correlation with each imagery layer over the region.
pub(crate) fn hypotheses(
    scene: &Scene,
    region: &Region,
    pose: &ViewPose,
    prediction: &Prediction,
) -> Vec<Hypothesis> {
    let view = &region.view;
    let Ok(masked) = MaskedImage::new(view.gray.clone(), view.mask.clone(), view.size) else {
        return vec![];
    };
    let search = ViewSearch {
        scene,
        view,
        masked,
        scales: view_scales(view, pose, prediction, region.region_downs_m),
        area: region.area_m,
        pose,
        prediction,
    };
    let layers = scene.world.metadata.imagery_layers.iter();
    layers
        .enumerate()
        .flat_map(|(index, layer)| layer_hypotheses(&search, index, layer))
        .collect()
}

/// The scales at which the view is correlated: the true ground is at any height of the
/// region's terrain, and the eye within 3 sigmas of its predicted height; the view,
/// rectified onto the plane, shows ground at height H above the eye's foot on the plane
/// magnified by (plane's height) / H.
fn view_scales(
    view: &GroundView,
    pose: &ViewPose,
    prediction: &Prediction,
    region_downs: [f64; 2],
) -> Vec<f64> {
    let eye_down = pose.eye_local_m.z;
    let plane_height = (view.ground_down_m - eye_down).max(1.0);
    let sigma_height = LOST_SIGMAS * prediction.sigma_down_m();
    let lowest = ((region_downs[0] - eye_down - sigma_height) / plane_height).max(0.5);
    let highest = ((region_downs[1] - eye_down + sigma_height) / plane_height).clamp(lowest, 2.0);
    let span = (highest / lowest).ln();
    let steps = ((span / SCALE_STEP.ln()).ceil() as usize).clamp(0, MAX_SCALES - 1);
    (0..=steps)
        .map(|k| match steps {
            0 => (lowest * highest).sqrt(),
            _ => lowest * (span * k as f64 / steps as f64).exp(),
        })
        .collect()
}

/// One layer's hypotheses: the coarse search, then each peak's patches and PnP.
fn layer_hypotheses(s: &ViewSearch, index: usize, layer: &ImageryLayer) -> Vec<Hypothesis> {
    let Some(coarse) = coarse_search(s, index, layer) else {
        return vec![];
    };
    let eye_down = s.pose.eye_local_m.z;
    let band = HeightBand {
        eye_down,
        plane_height: (s.view.ground_down_m - eye_down).max(1.0),
        sigma_height: LOST_SIGMAS * s.prediction.sigma_down_m(),
        step: s
            .scales
            .windows(2)
            .map(|w| w[1] / w[0])
            .fold(SCALE_STEP, f64::max),
    };
    let mut placed = search_scales(s.scene, &coarse, band);
    // The best peaks over all scales, one per place (a place is where the view's centre
    // falls, within a quarter of its shorter side).
    placed.sort_by(|a, b| b.peak.score.total_cmp(&a.peak.score));
    verify_best_places(s, &coarse, &placed, band)
}

/// The layer's search where the view can be correlated with it: its systematic error from
/// its index level, the finest level the view resolves, the level whose window holds the
/// region, the view at each scale there, and the window; None where the layer is not
/// coarser than the view, the view holds no texture at its scale, or the region is off it.
fn coarse_search<'l>(
    s: &ViewSearch,
    index: usize,
    layer: &'l ImageryLayer,
) -> Option<CoarseSearch<'l>> {
    let view = s.view;
    // The layer's own systematic error, from its index level (which states it).
    let stated = s
        .scene
        .world
        .map_index
        .iter()
        .filter(|l| l.info.layer == index)
        .min_by(|a, b| a.info.texel_m.total_cmp(&b.info.texel_m))?;
    let localization = 0.5 * stated.info.texel_m;
    let systematic = (
        (stated.info.sigma_h_m.powi(2) - localization.powi(2))
            .max(0.0)
            .sqrt(),
        stated.info.sigma_v_m,
    );
    let levels = levels_per_tile(layer.tile_texels);
    let shorter_m = view.size[0].min(view.size[1]) as f64 * view.texel_m;
    let fine = (0..levels).find(|&k| layer.level_texel_m(k) >= 0.999 * view.texel_m)?;
    if layer.texel_m < COARSER_THAN_VIEW * view.texel_m
        || shorter_m / layer.level_texel_m(fine) < MIN_TEMPLATE_TEXELS
    {
        return None;
    }
    // A view without texture at the layer's scale (ground beyond the imagery, haze) has no
    // structure to place: its correlation peaks are noise.
    let textured = Scaled::of(&s.masked, view.texel_m / layer.level_texel_m(fine))
        .map_or(0, |v| textured_patches(&v.image).len());
    if textured < MIN_INLIERS {
        return None;
    }
    let clipped = clipped_to_layer(s.area, layer)?;
    let region_m = (clipped[2] - clipped[0]).max(clipped[3] - clipped[1]);
    let least_scale = s.scales.first().copied().unwrap_or(1.0);
    let mut coarse = fine;
    while coarse + 1 < levels
        && region_m / layer.level_texel_m(coarse) > MAX_SEARCH_TEXELS
        && shorter_m * least_scale / layer.level_texel_m(coarse + 1) >= MIN_SEARCH_TEMPLATE_TEXELS
    {
        coarse += 1;
    }
    let scaled: Vec<(f64, Scaled)> = s
        .scales
        .iter()
        .filter_map(|&scale| {
            let factor = view.texel_m * scale / layer.level_texel_m(coarse);
            Some((scale, Scaled::of(&s.masked, factor)?))
        })
        .filter(|(_, v)| v.image.size[0].min(v.image.size[1]) as f64 >= MIN_TEMPLATE_TEXELS)
        .collect();
    // The window is bordered by half the largest view, which may overhang the imagery's
    // edge where its textured part does not.
    let pad = scaled
        .iter()
        .map(|(_, v)| v.image.size[0].max(v.image.size[1]) / 2)
        .max()
        .unwrap_or(0);
    let window = Window::of(s.scene.world, index, coarse, clipped, pad)?;
    Some(CoarseSearch {
        search: LayerSearch {
            index,
            layer,
            fine,
            window,
            systematic,
        },
        coarse,
        scaled,
    })
}

/// The search region (south, west, north, east) clipped to the layer's extent; None where
/// they do not meet.
fn clipped_to_layer(area: [f64; 4], layer: &ImageryLayer) -> Option<[f64; 4]> {
    let extent = [
        layer.north_m - layer.size[1] as f64 * layer.texel_m,
        layer.west_m,
        layer.north_m,
        layer.west_m + layer.size[0] as f64 * layer.texel_m,
    ];
    let clipped = [
        area[0].max(extent[0]),
        area[1].max(extent[1]),
        area[2].min(extent[2]),
        area[3].min(extent[3]),
    ];
    (clipped[0] < clipped[2] && clipped[1] < clipped[3]).then_some(clipped)
}

/// The window's terrain on a grid of `TERRAIN_CELLS` a side: each cell's column, row and
/// down at its centre, where it is on the terrain; with the cell's size in texels.
fn cell_downs(scene: &Scene, window: &Window) -> (Vec<(usize, usize, f64)>, [usize; 2]) {
    let [ww, wh] = window.image.size;
    let cell = [ww.div_ceil(TERRAIN_CELLS), wh.div_ceil(TERRAIN_CELLS)];
    let downs = (0..TERRAIN_CELLS * TERRAIN_CELLS)
        .filter_map(|k| {
            let (cx, cy) = (k % TERRAIN_CELLS, k / TERRAIN_CELLS);
            let centre = [
                (cx as f64 + 0.5) * cell[0] as f64,
                (cy as f64 + 0.5) * cell[1] as f64,
            ];
            let at = window.ne_of(centre);
            let down = scene.world.terrain_down_at(at[0], at[1])?;
            Some((cx, cy, down))
        })
        .collect();
    (downs, cell)
}

/// A peak's scale must be the one the terrain under it gives (within the eye's height
/// sigmas and a scale step): the ground there is known, only the position is not. Each
/// scale is searched only over the part of the window whose terrain allows it (a
/// 16 x 16 grid of it): over the 500 ft cruise's region the terrain and the eye's
/// height allow scales from 0.5 to 1.3, each over about half of it. The scales are searched
/// on two threads (the frame reader's core is nearly idle while the prediction is lost; the
/// search is most of a lost frame's time), and their peaks gathered in scale order, so the
/// ranking does not depend on which thread finished first.
fn search_scales<'c>(scene: &Scene, coarse: &'c CoarseSearch, band: HeightBand) -> Vec<Placed<'c>> {
    let window = &coarse.search.window;
    let (downs, cell) = cell_downs(scene, window);
    let search_scale =
        |scale_index: usize| search_one_scale(coarse, scale_index, &downs, cell, band);
    let scaled = &coarse.scaled;
    std::thread::scope(|scope| {
        let odd = scope.spawn(|| {
            (1..scaled.len())
                .step_by(2)
                .map(search_scale)
                .collect::<Vec<_>>()
        });
        let even: Vec<Vec<Placed>> = (0..scaled.len()).step_by(2).map(search_scale).collect();
        let mut odd = odd
            .join()
            .unwrap_or_else(|e| std::panic::resume_unwind(e))
            .into_iter();
        even.into_iter()
            .flat_map(|e| std::iter::once(e).chain(odd.next()))
            .flatten()
            .collect()
    })
}

/// One scale's correlation peaks over the part of the window whose terrain allows it.
fn search_one_scale<'c>(
    coarse: &'c CoarseSearch,
    scale_index: usize,
    downs: &[(usize, usize, f64)],
    cell: [usize; 2],
    band: HeightBand,
) -> Vec<Placed<'c>> {
    let window = &coarse.search.window;
    let [ww, wh] = window.image.size;
    let (scale, view_at) = &coarse.scaled[scale_index];
    let [tw, th] = view_at.image.size;
    let allowed: Vec<_> = downs.iter().filter(|c| band.fits(*scale, c.2)).collect();
    if allowed.is_empty() {
        return vec![];
    }
    // The allowed cells' box, grown by the view on every side (the view's centre, not
    // its corner, is what lies over the allowed ground).
    let x0 = (allowed.iter().map(|c| c.0).min().unwrap_or(0) * cell[0]).saturating_sub(tw);
    let y0 = (allowed.iter().map(|c| c.1).min().unwrap_or(0) * cell[1]).saturating_sub(th);
    let x1 = ((allowed.iter().map(|c| c.0).max().unwrap_or(0) + 1) * cell[0] + tw).min(ww);
    let y1 = ((allowed.iter().map(|c| c.1).max().unwrap_or(0) + 1) * cell[1] + th).min(wh);
    if x1 - x0 < tw || y1 - y0 < th {
        return vec![];
    }
    let part = window.image.crop(x0, y0, x1 - x0, y1 - y0);
    let suppress = tw.min(th) / 2;
    let Ok(peaks) = correlation_peaks(
        &part,
        &view_at.image,
        MIN_OVERLAP,
        PEAKS_PER_SCALE,
        suppress,
    ) else {
        return vec![];
    };
    peaks
        .into_iter()
        .map(|mut peak| {
            peak.xy = [peak.xy[0] + x0 as f64, peak.xy[1] + y0 as f64];
            Placed {
                scale: *scale,
                scale_index,
                view: view_at,
                peak,
            }
        })
        .collect()
}

/// The best `PEAKS` places among the ranked peaks (one per place, its scale fitting the
/// terrain under it), each verified at the fine level.
fn verify_best_places(
    s: &ViewSearch,
    coarse: &CoarseSearch,
    placed: &[Placed],
    band: HeightBand,
) -> Vec<Hypothesis> {
    let view = s.view;
    let layer = coarse.search.layer;
    let fine = coarse.search.fine;
    let shorter_m = view.size[0].min(view.size[1]) as f64 * view.texel_m;
    let centre_px = Vector2::new(view.size[0] as f64 / 2.0, view.size[1] as f64 / 2.0);
    let mut places: Vec<[f64; 2]> = Vec::new();
    let mut hypotheses = Vec::new();
    // A scale's view at the fine level, made once for however many of its peaks are
    // verified: the coarse search's own where the fine level is the search's.
    let fine_views: Vec<OnceCell<Option<Scaled>>> =
        coarse.scaled.iter().map(|_| OnceCell::new()).collect();
    for p in placed {
        if hypotheses.len() == PEAKS {
            break;
        }
        let at = p.ne_of_view_px(&coarse.search.window, &centre_px);
        let Some(at_down) = s.scene.world.terrain_down_at(at[0], at[1]) else {
            continue;
        };
        if !band.fits(p.scale, at_down) {
            continue;
        }
        if places
            .iter()
            .any(|q| (q[0] - at[0]).hypot(q[1] - at[1]) < shorter_m / 4.0)
        {
            continue;
        }
        places.push(at);
        let view_fine = match coarse.coarse == fine {
            true => Some(p.view),
            false => fine_views[p.scale_index]
                .get_or_init(|| {
                    Scaled::of(
                        &s.masked,
                        view.texel_m * p.scale / layer.level_texel_m(fine),
                    )
                })
                .as_ref(),
        };
        hypotheses.push(placed::verify_placed(
            s,
            &coarse.search,
            p,
            (at, at_down),
            view_fine,
        ));
    }
    hypotheses
}
#[cfg(test)]
mod tests {

    /// Over the 5 m base only (1.5 km north of the 1 m inset's edge, heading south-west),
    /// 800 m off (480 m south, 640 m east), with the index's votes off: the structure's search
    /// alone waits, then accepts a fix by its correlation with the base.
    #[test]
    fn a_lost_prediction_over_the_coarse_base_is_captured_by_its_structure() {
        let (waiting, accepted) = crate::tests::captures_where_it_is_and_only_there(
            [1700.0, -1500.0],
            200.0,
            [-480.0, 640.0],
            -9000.0,
            false,
            60.0,
        );
        assert!(waiting.contains("with layer 1"), "{waiting}");
        assert!(accepted.contains("correlation"), "{accepted}");
    }

    /// Over the 5 m base and the edge of the 1 m inset (1.3 km north of its centre heading
    /// south, the view's far part on the inset), 800 m off, with the index's votes off: the
    /// base is correlated as the frame shows that ground, the inset's texels where the inset
    /// covers it, and the structure's search accepts a fix (0.3 m off, NEES 0.01). Against
    /// the base's own texels there (North Dakota under a Californian inset) the true place
    /// scored 0.28 and 7 patches agreed.
    #[test]
    fn a_view_across_the_inset_edge_is_captured_by_the_ground_it_shows() {
        let (waiting, accepted) = crate::tests::captures_where_it_is_and_only_there(
            [1300.0, 0.0],
            180.0,
            [-480.0, 640.0],
            -9000.0,
            false,
            60.0,
        );
        assert!(waiting.contains("with layer 1"), "{waiting}");
        assert!(accepted.contains("correlation"), "{accepted}");
    }
}

//! Capture by structure: the rectified frame, averaged to an imagery layer's scale, correlated
//! with the layer's own texels over the search region. Over a coarse layer (the range world's
//! 5 m base) the frame's SIFT keypoints are its fine detail, which the layer never had, and
//! the layer's features are few and alike; the layout of a whole view's worth of fields is
//! distinctive. Each correlation peak is a hypothesis: patches of the view are found again
//! near it at the layer's finest level the view resolves, and those correspondences (frame
//! pixel, layer texel on the terrain) go to the same PnP verification as the index's votes.

use std::cell::OnceCell;

use nalgebra::Vector2;
use vanspr_vision::correlate::{correlation_peaks, locate_patch, MaskedImage, Peak};
use vanspr_vision::rectify::{ray_meets_plane, GroundView};
use vanspr_world::imagery::{levels_per_tile, seen_window};
use vanspr_world::metadata::ImageryLayer;

use super::{GlobalCapture, Hypothesis, ATTITUDE_ALLOWANCE_DEG, LOST_SIGMAS, MIN_INLIERS};
use crate::front_end::Prediction;
use vanspr_render::ViewPose;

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

/// A view resampled to a layer level's texel, its textured part cut out: the cut's
/// top-left texel in the resampled view and the ratio of the resampled size to the view's.
struct Scaled {
    image: MaskedImage,
    origin: [usize; 2],
    ratio: [f64; 2],
}

impl Scaled {
    fn of(view: &MaskedImage, factor: f64) -> Option<Self> {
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
    fn view_px(&self, u: f64, v: f64) -> Vector2<f64> {
        Vector2::new(
            (u + self.origin[0] as f64 + 0.5) / self.ratio[0] - 0.5,
            (v + self.origin[1] as f64 + 0.5) / self.ratio[1] - 0.5,
        )
    }

    /// Its texel at a view pixel.
    fn texel_of(&self, q: &Vector2<f64>) -> [f64; 2] {
        [
            (q.x + 0.5) * self.ratio[0] - 0.5 - self.origin[0] as f64,
            (q.y + 0.5) * self.ratio[1] - 0.5 - self.origin[1] as f64,
        ]
    }
}

/// A level's window: its image, top edge's north and left edge's east, and texel.
struct Window {
    image: MaskedImage,
    north_m: f64,
    west_m: f64,
    texel_m: f64,
}

impl Window {
    /// Layer `index`'s level `level` over `area_ne_m` as the world's renders show that ground
    /// (where a finer layer covers it, the finer layer), bordered by `pad` texels.
    fn of(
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
    fn texel_of(&self, ne_m: [f64; 2]) -> [f64; 2] {
        [
            (ne_m[1] - self.west_m) / self.texel_m - 0.5,
            (self.north_m - ne_m[0]) / self.texel_m - 0.5,
        ]
    }

    /// The local north and east of a (fractional) texel.
    fn ne_of(&self, xy: [f64; 2]) -> [f64; 2] {
        [
            self.north_m - (xy[1] + 0.5) * self.texel_m,
            self.west_m + (xy[0] + 0.5) * self.texel_m,
        ]
    }
}

/// A correlation peak over all scales: the scale, the scaled view and the peak.
struct Placed<'v> {
    scale: f64,
    /// Its scale's place in the layer's list of scaled views.
    scale_index: usize,
    view: &'v Scaled,
    peak: Peak,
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

impl<'v> Placed<'v> {
    /// Where the peak puts a view pixel's ground, local north and east, through the coarse
    /// window it was found in.
    fn ne_of_view_px(&self, window: &Window, q: &Vector2<f64>) -> [f64; 2] {
        let [u, v] = self.view.texel_of(q);
        window.ne_of([self.peak.xy[0] + u, self.peak.xy[1] + v])
    }
}

impl GlobalCapture<'_> {
    /// Hypotheses from the view's correlation with each imagery layer over the search region
    /// `area` (south, west, north, east), the terrain's down there ranging over
    /// `region_downs` (highest ground, lowest).
    pub(super) fn structure_hypotheses(
        &self,
        view: &GroundView,
        area: [f64; 4],
        pose: &ViewPose,
        prediction: &Prediction,
        region_downs: [f64; 2],
    ) -> Vec<Hypothesis> {
        let Ok(masked) = MaskedImage::new(view.gray.clone(), view.mask.clone(), view.size) else {
            return vec![];
        };
        let scales = self.view_scales(view, pose, prediction, region_downs);
        let layers = self.world.metadata.imagery_layers.iter();
        let mut hypotheses = Vec::new();
        for (index, layer) in layers.enumerate() {
            hypotheses.extend(
                self.layer_hypotheses(index, layer, view, &masked, &scales, area, pose, prediction),
            );
        }
        hypotheses
    }

    /// The scales at which the view is correlated: the true ground is at any height of the
    /// region's terrain, and the eye within 3 sigmas of its predicted height; the view,
    /// rectified onto the plane, shows ground at height H above the eye's foot on the plane
    /// magnified by (plane's height) / H.
    fn view_scales(
        &self,
        view: &GroundView,
        pose: &ViewPose,
        prediction: &Prediction,
        region_downs: [f64; 2],
    ) -> Vec<f64> {
        let eye_down = pose.eye_local_m.z;
        let plane_height = (view.ground_down_m - eye_down).max(1.0);
        let sigma_height = LOST_SIGMAS * prediction.cov_ned_m2[(2, 2)].max(0.0).sqrt();
        let lowest = ((region_downs[0] - eye_down - sigma_height) / plane_height).max(0.5);
        let highest =
            ((region_downs[1] - eye_down + sigma_height) / plane_height).clamp(lowest, 2.0);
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
    #[allow(clippy::too_many_arguments)]
    fn layer_hypotheses(
        &self,
        index: usize,
        layer: &ImageryLayer,
        view: &GroundView,
        masked: &MaskedImage,
        scales: &[f64],
        area: [f64; 4],
        pose: &ViewPose,
        prediction: &Prediction,
    ) -> Vec<Hypothesis> {
        // The layer's own systematic error, from its index level (which states it).
        let Some(stated) = self
            .world
            .map_index
            .iter()
            .filter(|l| l.info.layer == index)
            .min_by(|a, b| a.info.texel_m.total_cmp(&b.info.texel_m))
        else {
            return vec![];
        };
        let localization = 0.5 * stated.info.texel_m;
        let systematic = (
            (stated.info.sigma_h_m.powi(2) - localization.powi(2))
                .max(0.0)
                .sqrt(),
            stated.info.sigma_v_m,
        );
        let levels = levels_per_tile(layer.tile_texels);
        let shorter_m = view.size[0].min(view.size[1]) as f64 * view.texel_m;
        let Some(fine) = (0..levels).find(|&k| layer.level_texel_m(k) >= 0.999 * view.texel_m)
        else {
            return vec![];
        };
        if layer.texel_m < COARSER_THAN_VIEW * view.texel_m
            || shorter_m / layer.level_texel_m(fine) < MIN_TEMPLATE_TEXELS
        {
            return vec![];
        }
        // A view without texture at the layer's scale (ground beyond the imagery, haze) has no
        // structure to place: its correlation peaks are noise.
        let textured = Scaled::of(masked, view.texel_m / layer.level_texel_m(fine))
            .map_or(0, |v| textured_patches(&v.image).len());
        if textured < MIN_INLIERS {
            return vec![];
        }
        // The search region on the layer: the region clipped to the layer's extent.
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
        if clipped[0] >= clipped[2] || clipped[1] >= clipped[3] {
            return vec![];
        }
        let region_m = (clipped[2] - clipped[0]).max(clipped[3] - clipped[1]);
        let least_scale = scales.first().copied().unwrap_or(1.0);
        let mut coarse = fine;
        while coarse + 1 < levels
            && region_m / layer.level_texel_m(coarse) > MAX_SEARCH_TEXELS
            && shorter_m * least_scale / layer.level_texel_m(coarse + 1)
                >= MIN_SEARCH_TEMPLATE_TEXELS
        {
            coarse += 1;
        }
        let scaled: Vec<(f64, Scaled)> = scales
            .iter()
            .filter_map(|&s| {
                Some((
                    s,
                    Scaled::of(masked, view.texel_m * s / layer.level_texel_m(coarse))?,
                ))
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
        let Some(window) = Window::of(self.world, index, coarse, clipped, pad) else {
            return vec![];
        };
        // A peak's scale must be the one the terrain under it gives (within the eye's height
        // sigmas and a scale step): the ground there is known, only the position is not. Each
        // scale is searched only over the part of the window whose terrain allows it (a
        // 16 x 16 grid of it): over the 500 ft cruise's region the terrain and the eye's
        // height allow scales from 0.5 to 1.3, each over about half of it.
        let eye_down = pose.eye_local_m.z;
        let plane_height = (view.ground_down_m - eye_down).max(1.0);
        let sigma_height = LOST_SIGMAS * prediction.cov_ned_m2[(2, 2)].max(0.0).sqrt();
        let step = scales
            .windows(2)
            .map(|w| w[1] / w[0])
            .fold(SCALE_STEP, f64::max);
        let fits = |scale: f64, down: f64| {
            let lowest = (down - eye_down - sigma_height) / plane_height;
            let highest = (down - eye_down + sigma_height) / plane_height;
            scale * step >= lowest && scale <= highest * step
        };
        let [ww, wh] = window.image.size;
        let cell = [ww.div_ceil(TERRAIN_CELLS), wh.div_ceil(TERRAIN_CELLS)];
        let cell_downs: Vec<(usize, usize, f64)> = (0..TERRAIN_CELLS * TERRAIN_CELLS)
            .filter_map(|k| {
                let (cx, cy) = (k % TERRAIN_CELLS, k / TERRAIN_CELLS);
                let centre = [
                    (cx as f64 + 0.5) * cell[0] as f64,
                    (cy as f64 + 0.5) * cell[1] as f64,
                ];
                let at = window.ne_of(centre);
                let down = self.world.terrain_down_at(at[0], at[1])?;
                Some((cx, cy, down))
            })
            .collect();
        let search_scale = |scale_index: usize| -> Vec<Placed> {
            let (scale, view_at) = &scaled[scale_index];
            let [tw, th] = view_at.image.size;
            let allowed: Vec<_> = cell_downs.iter().filter(|c| fits(*scale, c.2)).collect();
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
        };
        // The scales are searched on two threads (the frame reader's core is nearly idle
        // while the prediction is lost; the search is most of a lost frame's time), and
        // their peaks gathered in scale order, so the ranking does not depend on which
        // thread finished first.
        let mut placed: Vec<Placed> = std::thread::scope(|scope| {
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
        });
        // The best peaks over all scales, one per place (a place is where the view's centre
        // falls, within a quarter of its shorter side).
        placed.sort_by(|a, b| b.peak.score.total_cmp(&a.peak.score));
        let centre_px = Vector2::new(view.size[0] as f64 / 2.0, view.size[1] as f64 / 2.0);
        let mut places: Vec<[f64; 2]> = Vec::new();
        let mut hypotheses = Vec::new();
        // A scale's view at the fine level, made once for however many of its peaks are
        // verified: the coarse search's own where the fine level is the search's.
        let fine_views: Vec<OnceCell<Option<Scaled>>> =
            scaled.iter().map(|_| OnceCell::new()).collect();
        let search = LayerSearch {
            index,
            layer,
            fine,
            window,
            systematic,
        };
        for p in &placed {
            if hypotheses.len() == PEAKS {
                break;
            }
            let at = p.ne_of_view_px(&search.window, &centre_px);
            let Some(at_down) = self.world.terrain_down_at(at[0], at[1]) else {
                continue;
            };
            if !fits(p.scale, at_down) {
                continue;
            }
            if places
                .iter()
                .any(|q| (q[0] - at[0]).hypot(q[1] - at[1]) < shorter_m / 4.0)
            {
                continue;
            }
            places.push(at);
            let view_fine = match coarse == fine {
                true => Some(p.view),
                false => fine_views[p.scale_index]
                    .get_or_init(|| {
                        Scaled::of(masked, view.texel_m * p.scale / layer.level_texel_m(fine))
                    })
                    .as_ref(),
            };
            hypotheses.push(self.verify_placed(
                &search,
                p,
                (at, at_down),
                view_fine,
                view,
                pose,
                prediction,
            ));
        }
        hypotheses
    }

    /// A peak's patches found again at the fine level (in `view_fine`, the view at the
    /// peak's scale there), and their PnP; `centre` is where the peak puts the view's centre
    /// (local north and east) and the terrain's down there.
    #[allow(clippy::too_many_arguments)]
    fn verify_placed(
        &self,
        search: &LayerSearch,
        placed: &Placed,
        centre: ([f64; 2], f64),
        view_fine: Option<&Scaled>,
        view: &GroundView,
        pose: &ViewPose,
        prediction: &Prediction,
    ) -> Hypothesis {
        let LayerSearch {
            index,
            layer,
            fine,
            ref window,
            systematic,
        } = *search;
        let evidence = format!(
            "correlation {:.2} with layer {index} at {:.0} m (scale {:.2})",
            placed.peak.score, window.texel_m, placed.scale
        );
        let refused = |why: String, offset_ne_m: [f64; 2]| Hypothesis {
            evidence: evidence.clone(),
            offset_ne_m,
            outcome: Err(why),
            inliers: 0,
        };
        // The eye the peak implies: the view's centre on the ground where the peak puts it,
        // seen from the height above that ground the peak's scale gives (the plane's height
        // times the scale), along the centre's ray.
        let centre_px = Vector2::new(view.size[0] as f64 / 2.0, view.size[1] as f64 / 2.0);
        let (centre_ne, centre_down) = centre;
        let ray_of = |q: &Vector2<f64>| {
            let frame_px = view.frame_px_of(q)?;
            Some((
                frame_px,
                pose.rot_cam_to_local * self.camera.ray(&frame_px)?,
            ))
        };
        let Some((_, centre_ray)) = ray_of(&centre_px) else {
            return refused("the view's centre is not in the frame".into(), [0.0; 2]);
        };
        let height_m = placed.scale * (view.ground_down_m - pose.eye_local_m.z);
        let along = height_m / centre_ray.z.max(1e-6);
        let eye = nalgebra::Vector3::new(
            centre_ne[0] - along * centre_ray.x,
            centre_ne[1] - along * centre_ray.y,
            centre_down - height_m,
        );
        let rough = [eye.x - pose.eye_local_m.x, eye.y - pose.eye_local_m.y];
        // Where a ray from that eye meets the terrain (the plane's point, then the terrain's
        // height there, three times): the view was rectified onto a plane, and the ground's
        // relief displaces its far parts by their height over the plane times their range
        // over the height.
        let on_terrain = |ray: &nalgebra::Vector3<f64>| {
            let mut down = centre_down;
            let mut at = None;
            for _ in 0..3 {
                let p = ray_meets_plane(&eye, ray, down, f64::INFINITY)?;
                down = self.world.terrain_down_at(p[0], p[1])?;
                at = Some(p);
            }
            at.map(|p| (p, down))
        };
        let fine_texel = layer.level_texel_m(fine);
        let Some(view_fine) = view_fine else {
            return refused("the view does not resample".into(), rough);
        };
        // Patches are searched where the eye puts them, within the coarse texel's rounding,
        // half a scale step and the attitude's error over the view's half-diagonal.
        let [fw, fh] = view_fine.image.size;
        let half_diagonal = 0.5 * (fw as f64).hypot(fh as f64);
        let sigma_turn = prediction.sigma_att_rad + ATTITUDE_ALLOWANCE_DEG.to_radians() / 3.0;
        let search = (window.texel_m / fine_texel
            + 0.5 * (SCALE_STEP - 1.0) * half_diagonal
            + LOST_SIGMAS * sigma_turn * half_diagonal)
            .ceil()
            .clamp(2.0, 16.0) as usize;
        let patches: Vec<_> = textured_patches(&view_fine.image)
            .into_iter()
            .filter_map(|(_, u, v)| {
                let q = view_fine.view_px(u as f64, v as f64);
                let (frame_px, ray) = ray_of(&q)?;
                let (ne, _) = on_terrain(&ray)?;
                Some((u, v, frame_px, ray, ne))
            })
            .collect();
        if patches.len() < MIN_INLIERS {
            return refused(
                format!(
                    "{} patches see the terrain, fewer than {MIN_INLIERS}",
                    patches.len()
                ),
                rough,
            );
        }
        // The fine window: the patches' expected places, with the search's margin.
        let margin = (search + PATCH_RADIUS + 2) as f64 * fine_texel;
        let extreme = |i: usize, pick: fn(f64, f64) -> f64, from: f64| {
            patches.iter().map(|p| p.4[i]).fold(from, pick)
        };
        let box_ne = [
            extreme(0, f64::min, f64::INFINITY) - margin,
            extreme(1, f64::min, f64::INFINITY) - margin,
            extreme(0, f64::max, f64::NEG_INFINITY) + margin,
            extreme(1, f64::max, f64::NEG_INFINITY) + margin,
        ];
        let Some(fine_window) = Window::of(self.world, index, fine, box_ne, 0) else {
            return refused("its place is off the layer".into(), rough);
        };
        let (mut ideal, mut points, mut offsets) = (Vec::new(), Vec::new(), Vec::new());
        let (mut expected_found, mut sigmas) = (Vec::new(), Vec::new());
        for &(u, v, frame_px, ray, expected_ne) in &patches {
            let expected = fine_window.texel_of(expected_ne);
            let Some((found, score)) = locate_patch(
                &fine_window.image,
                &view_fine.image,
                [u, v],
                PATCH_RADIUS,
                expected,
                search,
            ) else {
                continue;
            };
            if score < MIN_PATCH_SCORE {
                continue;
            }
            let ne = fine_window.ne_of(found);
            let Some(down) = self.world.terrain_down_at(ne[0], ne[1]) else {
                continue;
            };
            let Some(ideal_px) = self.camera.undistort(&frame_px) else {
                continue;
            };
            let Some(meets) = ray_meets_plane(&pose.eye_local_m, &ray, down, f64::INFINITY) else {
                continue;
            };
            let point = nalgebra::Vector3::new(ne[0], ne[1], down);
            ideal.push(ideal_px);
            points.push(point);
            offsets.push([ne[0] - meets[0], ne[1] - meets[1]]);
            expected_found.push((expected, found));
            sigmas.push(localization_m(fine_texel, &(point - eye), self.camera.fu));
        }
        // A wrong peak's patches are found anywhere in their searches, a true one's where
        // one smooth map puts them: their expected places already follow the terrain, and
        // what remains of a true peak's error (its shift, the eye's height and heading) is
        // near affine. Only the patches that one affine map carries to within a texel of where
        // they were found stand for the hypothesis.
        let (from, to): (Vec<[f64; 2]>, Vec<[f64; 2]>) = expected_found.into_iter().unzip();
        let agreeing = affine_inliers(&from, &to, AFFINE_TOLERANCE_TEXELS);
        let evidence = format!(
            "{evidence}, {} of {} patches found at {fine_texel:.0} m, {} of them on one affine map",
            from.len(),
            patches.len(),
            agreeing.len()
        );
        if agreeing.len() < MIN_INLIERS {
            return Hypothesis {
                evidence,
                offset_ne_m: rough,
                outcome: Err(format!(
                    "{} patches agree, fewer than {MIN_INLIERS}",
                    agreeing.len()
                )),
                inliers: 0,
            };
        }
        let ideal: Vec<Vector2<f64>> = agreeing.iter().map(|&i| ideal[i]).collect();
        let points: Vec<nalgebra::Vector3<f64>> = agreeing.iter().map(|&i| points[i]).collect();
        let offsets: Vec<[f64; 2]> = agreeing.iter().map(|&i| offsets[i]).collect();
        let sigmas: Vec<f64> = agreeing.iter().map(|&i| sigmas[i]).collect();
        let median = |i: usize| {
            let mut v: Vec<f64> = offsets.iter().map(|o| o[i]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let offset_ne_m = [median(0), median(1)];
        let (inliers, outcome) = self.verify(
            &ideal,
            &points,
            &sigmas,
            systematic,
            offset_ne_m,
            pose,
            prediction,
        );
        Hypothesis {
            evidence,
            offset_ne_m,
            outcome,
            inliers,
        }
    }
}

/// The centres of the view's patches with contrast enough to be found by correlation, on a
/// grid, the most contrasted first, at most `MAX_PATCHES`.
fn textured_patches(view: &MaskedImage) -> Vec<(f64, usize, usize)> {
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
fn localization_m(texel_m: f64, eye_to_point_m: &nalgebra::Vector3<f64>, focal_px: f64) -> f64 {
    let range = eye_to_point_m.norm();
    let sin_depression = (eye_to_point_m.z / range).clamp(0.05, 1.0);
    let footprint = range / (focal_px * sin_depression);
    (0.5 * texel_m).hypot(0.5 * texel_m.max(footprint))
}

/// The largest set of pairs `from[i] -> to[i]` that one affine map carries to within
/// `tolerance` (RANSAC over 3-pair samples drawn by a fixed sequence, so a run repeats; the
/// best sample's map refitted to its inliers by least squares and its inliers taken again).
fn affine_inliers(from: &[[f64; 2]], to: &[[f64; 2]], tolerance: f64) -> Vec<usize> {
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

    /// Over the 5 m base only (1.5 km north of the 1 m inset's edge, heading south-west),
    /// 800 m off (480 m south, 640 m east), with the index's votes off: the structure's search
    /// alone waits, then accepts a fix by its correlation with the base.
    #[test]
    fn a_lost_prediction_over_the_coarse_base_is_captured_by_its_structure() {
        let (waiting, accepted) = crate::capture::tests::captures_where_it_is_and_only_there(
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
        let (waiting, accepted) = crate::capture::tests::captures_where_it_is_and_only_there(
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

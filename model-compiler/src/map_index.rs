//! The map index a lost aircraft searches (`vanspr_world::map_index`): SIFT features of each
//! imagery layer at its finest texel and a few coarser ones (the scales a camera sees from a
//! few hundred metres to a few kilometres), each placed on the terrain.
//!
//! SIFT through `vanspr-vision` (OpenCV), the runtime's own detector, so that the index's
//! descriptors and a rectified frame's are computed the same way.

use serde::{Deserialize, Serialize};
use vanspr_geodesy::LocalTangentFrame;
use vanspr_vision::rectify::square_eroded;
use vanspr_vision::Sift;
use vanspr_world::imagery::{downsample, Raster};
use vanspr_world::map_index::{MapFeature, MapIndexLevel, MapLevel, DESCRIPTOR_BYTES};
use vanspr_world::metadata::ImageryLayer;

use crate::error::BuildError;
use crate::ingest::Heightfield;

/// The manifest's `[map_index]` table.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MapIndexOptions {
    /// Pyramid levels of each imagery layer to describe, finest first (0: no index).
    #[serde(default = "default_levels")]
    pub levels: usize,
}

impl Default for MapIndexOptions {
    fn default() -> Self {
        Self {
            levels: default_levels(),
        }
    }
}

fn default_levels() -> usize {
    3
}

/// The feature grid's bucket, texels: at most `PER_BUCKET` of the strongest features in each,
/// so that a bland field keeps a few and a busy town does not crowd it out.
const BUCKET_TEXELS: usize = 32;
const PER_BUCKET: usize = 6;
/// Coverage is eroded by this much before describing: a descriptor straddling the edge of
/// the imagery would describe the edge.
const EDGE_TEXELS: usize = 8;
/// A cell of the search grid, in texels of its level.
const CELL_TEXELS: f64 = 64.0;
/// The smallest image worth describing, texels a side.
const MIN_SIDE: usize = 64;
/// CE90 to 1-sigma per axis of a circular normal, and LE90 to 1 sigma.
const CE90_PER_SIGMA: f64 = 2.146;
const LE90_PER_SIGMA: f64 = 1.645;

/// The index levels of one imagery layer (`layer_index`, its finest mosaic `image`): SIFT at
/// `options.levels` pyramid levels, each feature's point on `field`'s terrain in `frame`.
/// `ce90_m` is the layer's worst stated source accuracy, `le90_m` the elevation's.
#[allow(clippy::too_many_arguments)]
pub fn describe_layer(
    layer_index: usize,
    layer: &ImageryLayer,
    image: &Raster,
    field: &Heightfield,
    frame: &LocalTangentFrame,
    ce90_m: f64,
    le90_m: f64,
    options: &MapIndexOptions,
    on_step: &mut dyn FnMut(&str),
) -> Result<Vec<MapLevel>, BuildError> {
    let mut sift =
        Sift::new(0, 0).map_err(|e| BuildError::Invalid(format!("the map index's SIFT: {e}")))?;
    let mut level_image = image.clone();
    let mut levels = Vec::new();
    for k in 0..options.levels {
        if k > 0 {
            level_image = downsample(&level_image);
        }
        let (w, h) = (level_image.width, level_image.height);
        if w < MIN_SIDE || h < MIN_SIDE {
            break;
        }
        let texel_m = layer.level_texel_m(k);
        on_step(&format!(
            "map index: SIFT of layer {layer_index} at {texel_m} m"
        ));
        let covered: Vec<bool> = level_image.coverage.iter().map(|c| *c == 255).collect();
        let mask = square_eroded(&covered, w, h, EDGE_TEXELS);
        let found = sift
            .detect(&level_image.gray, w as u32, h as u32, Some(&mask))
            .map_err(|e| BuildError::Invalid(format!("the map index's SIFT: {e}")))?;
        let bytes = found
            .descriptor_bytes()
            .map_err(|e| BuildError::Invalid(format!("the map index's SIFT: {e}")))?;
        // The strongest few of each bucket, in a deterministic order.
        let mut order: Vec<usize> = (0..found.keypoints.len()).collect();
        let bucket = |i: usize| {
            let px = found.keypoints[i].px;
            let (bx, by) = (
                (px.x.max(0.0) as usize) / BUCKET_TEXELS,
                (px.y.max(0.0) as usize) / BUCKET_TEXELS,
            );
            by * w.div_ceil(BUCKET_TEXELS) + bx
        };
        order.sort_by(|&a, &b| {
            let (ka, kb) = (&found.keypoints[a], &found.keypoints[b]);
            bucket(a)
                .cmp(&bucket(b))
                .then(kb.response.total_cmp(&ka.response))
                .then(ka.px.x.total_cmp(&kb.px.x))
                .then(ka.px.y.total_cmp(&kb.px.y))
        });
        let mut kept = Vec::new();
        let mut last = (usize::MAX, 0);
        for i in order {
            let b = bucket(i);
            last = if b == last.0 { (b, last.1 + 1) } else { (b, 1) };
            if last.1 > PER_BUCKET {
                continue;
            }
            let kp = &found.keypoints[i];
            // Pixel centres are at integer coordinates; texel x spans [x - 0.5, x + 0.5].
            let north = layer.north_m - (kp.px.y + 0.5) * texel_m;
            let east = layer.west_m + (kp.px.x + 0.5) * texel_m;
            let on_ground = frame.geodetic_of(&nalgebra::Vector3::new(north, east, 0.0));
            let Some(h) = field.height_at(on_ground.lat_deg(), on_ground.lon_deg()) else {
                continue;
            };
            let point = frame.ned_of(&vanspr_geodesy::Geodetic::from_degrees(
                on_ground.lat_deg(),
                on_ground.lon_deg(),
                h,
            ));
            let mut descriptor = [0u8; DESCRIPTOR_BYTES];
            descriptor.copy_from_slice(&bytes[i * DESCRIPTOR_BYTES..(i + 1) * DESCRIPTOR_BYTES]);
            kept.push((
                MapFeature {
                    point_ned_m: [point.x as f32, point.y as f32, point.z as f32],
                    size_m: (kp.size_px * texel_m) as f32,
                    response: kp.response as f32,
                },
                descriptor,
            ));
        }
        let cell_m = CELL_TEXELS * texel_m;
        let info = MapIndexLevel {
            layer: layer_index,
            texel_m,
            features: 0,
            north_m: layer.north_m,
            west_m: layer.west_m,
            cell_m,
            cells: [
                ((w as f64 * texel_m) / cell_m).ceil() as usize,
                ((h as f64 * texel_m) / cell_m).ceil() as usize,
            ],
            sigma_h_m: (0.5 * texel_m).hypot(ce90_m / CE90_PER_SIGMA),
            sigma_v_m: le90_m / LE90_PER_SIGMA,
        };
        levels.push(MapLevel::new(info, kept));
    }
    Ok(levels)
}

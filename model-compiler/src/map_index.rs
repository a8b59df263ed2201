//! The map index a lost aircraft searches (`vanspr_world::map_index`): SIFT features of each
//! imagery layer at its finest texel and a few coarser ones (the scales a camera sees from a
//! few hundred metres to a few kilometres), each placed on the terrain. Each imagery tile is
//! described on its own, from its texels and a margin around them, so that a tile job
//! describes its own tiles and no job needs a layer whole.
//!
//! SIFT through `vanspr-vision` (OpenCV), the runtime's own detector, so that the index's
//! descriptors and a rectified frame's are computed the same way.

use serde::{Deserialize, Serialize};
use vanspr_geodesy::LocalTangentFrame;
use vanspr_vision::rectify::square_eroded;
use vanspr_vision::Sift;
use vanspr_world::imagery::{downsample, Raster};
use vanspr_world::map_index::{MapChunk, MapFeature, MapIndexLevel, DESCRIPTOR_BYTES};
use vanspr_world::metadata::ImageryLayer;
use vanspr_world::package::Section;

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

/// How far a chunk's image reaches beyond its imagery tile, level-0 texels: SIFT's support at
/// the index's coarsest levels (a multiple of every level's 2 x 2 block, so that the box
/// downsamples on the whole layer's blocks).
pub const MARGIN_TEXELS: usize = 128;

/// The levels one imagery layer (`layer_index`) is described at: each its pyramid level and its
/// entry, counts zero. `ce90_m` is the layer's worst stated source accuracy, `le90_m` the
/// elevation's. A level is described in chunks, one per imagery tile.
pub fn level_entries(
    layer_index: usize,
    layer: &ImageryLayer,
    ce90_m: f64,
    le90_m: f64,
    options: &MapIndexOptions,
) -> Vec<(usize, MapIndexLevel)> {
    let side = layer.tile_texels;
    let chunked = layer.tiles[0] * layer.tiles[1] > 1;
    let mut entries = Vec::new();
    for k in 0..options.levels {
        let (w, h) = (level_side(layer.size[0], k), level_side(layer.size[1], k));
        if w < MIN_SIDE || h < MIN_SIDE || (side >> k) == 0 {
            break;
        }
        let texel_m = layer.level_texel_m(k);
        // A cell lies in one chunk: at most a chunk's side.
        let cell_texels = (CELL_TEXELS as usize).min(side >> k);
        let cell_m = cell_texels as f64 * texel_m;
        entries.push((
            k,
            MapIndexLevel {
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
                chunks: if chunked { layer.tiles } else { [1, 1] },
                chunk_cells: if chunked {
                    (side >> k) / cell_texels
                } else {
                    0
                },
                chunk_features: if chunked {
                    vec![0; layer.tiles[0] * layer.tiles[1]]
                } else {
                    vec![]
                },
            },
        ));
    }
    entries
}

/// The side of pyramid level `k` of an image `side` texels a side (as `downsample` halves).
fn level_side(side: usize, k: usize) -> usize {
    (0..k).fold(side, |s, _| (s / 2).max(1))
}

/// The level-0 texels, rows then columns, that chunk `tile` of `layer` is described from: its
/// imagery tile and `MARGIN_TEXELS` around it, within the layer.
pub fn chunk_box(layer: &ImageryLayer, tile: usize) -> [std::ops::Range<usize>; 2] {
    let side = layer.tile_texels;
    let (row0, col0) = (
        (tile / layer.tiles[0]) * side,
        (tile % layer.tiles[0]) * side,
    );
    let span = |start: usize, n: usize| {
        start.saturating_sub(MARGIN_TEXELS)..(start + side + MARGIN_TEXELS).min(n)
    };
    [span(row0, layer.size[1]), span(col0, layer.size[0])]
}

/// The box [south, west, north, east] metres of `chunk_box(layer, tile)`.
fn chunk_box_ne_m(layer: &ImageryLayer, tile: usize) -> [f64; 4] {
    let [rows, columns] = chunk_box(layer, tile);
    let texel_m = layer.level_texel_m(0);
    [
        layer.north_m - rows.end as f64 * texel_m,
        layer.west_m + columns.start as f64 * texel_m,
        layer.north_m - rows.start as f64 * texel_m,
        layer.west_m + columns.end as f64 * texel_m,
    ]
}

/// Chunk `tile` of each level in `entries` of one imagery layer, described from `image`, the
/// layer's texels over `chunk_box(layer, tile)`: SIFT at each level's pyramid level over the
/// box, the strongest few of each bucket of the layer's grid kept where they fall in the
/// chunk's cells, each placed on `field`'s terrain in `frame`.
#[allow(clippy::too_many_arguments)]
pub fn describe_chunk(
    layer: &ImageryLayer,
    entries: &[(usize, MapIndexLevel)],
    tile: usize,
    image: &Raster,
    field: &Heightfield,
    frame: &LocalTangentFrame,
    sift: &mut Sift,
    on_step: &mut dyn FnMut(&str),
) -> Result<Vec<MapChunk>, BuildError> {
    let [rows, columns] = chunk_box(layer, tile);
    if image.width != columns.len() || image.height != rows.len() {
        return Err(BuildError::Invalid(format!(
            "the map index's chunk {tile}: an image of {}x{} texels for a box of {}x{}",
            image.width,
            image.height,
            columns.len(),
            rows.len()
        )));
    }
    let mut level_image = image.clone();
    let mut chunks = Vec::new();
    let mut at = 0;
    for (k, info) in entries {
        while at < *k {
            level_image = downsample(&level_image);
            at += 1;
        }
        let (w, h) = (level_image.width, level_image.height);
        // The box's north-west texel on the level's grid (the box starts on a 2^k block).
        let (top, left) = (rows.start >> k, columns.start >> k);
        let texel_m = layer.level_texel_m(*k);
        on_step(&format!(
            "map index: SIFT of layer {} tile {tile} at {texel_m} m",
            info.layer
        ));
        let covered: Vec<bool> = level_image.coverage.iter().map(|c| *c == 255).collect();
        let mask = square_eroded(&covered, w, h, EDGE_TEXELS);
        let found = sift
            .detect(&level_image.gray, w as u32, h as u32, Some(&mask))
            .map_err(|e| BuildError::Invalid(format!("the map index's SIFT: {e}")))?;
        let bytes = found
            .descriptor_bytes()
            .map_err(|e| BuildError::Invalid(format!("the map index's SIFT: {e}")))?;
        // The strongest few of each bucket of the layer's grid, in a deterministic order.
        let mut order: Vec<usize> = (0..found.keypoints.len()).collect();
        let bucket = |i: usize| {
            let px = found.keypoints[i].px;
            (
                (top as f64 + px.y).max(0.0) as usize / BUCKET_TEXELS,
                (left as f64 + px.x).max(0.0) as usize / BUCKET_TEXELS,
            )
        };
        order.sort_by(|&a, &b| {
            let (ka, kb) = (&found.keypoints[a], &found.keypoints[b]);
            bucket(a)
                .cmp(&bucket(b))
                .then(kb.response.total_cmp(&ka.response))
                .then(ka.px.x.total_cmp(&kb.px.x))
                .then(ka.px.y.total_cmp(&kb.px.y))
        });
        let grid = info.chunk_grid(if info.chunk_count() == 1 { 0 } else { tile });
        let mut kept = Vec::new();
        let mut last = ((usize::MAX, usize::MAX), 0);
        for i in order {
            let b = bucket(i);
            last = if b == last.0 { (b, last.1 + 1) } else { (b, 1) };
            if last.1 > PER_BUCKET {
                continue;
            }
            let kp = &found.keypoints[i];
            // Pixel centres are at integer coordinates; texel x spans [x - 0.5, x + 0.5].
            let north = layer.north_m - (top as f64 + kp.px.y + 0.5) * texel_m;
            let east = layer.west_m + (left as f64 + kp.px.x + 0.5) * texel_m;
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
        // Features of the margin fall outside the chunk's cells and are dropped here: they
        // are the neighbouring chunk's.
        chunks.push(MapChunk::new(grid, kept));
    }
    Ok(chunks)
}

/// The SIFT the map index describes with.
pub fn sift() -> Result<Sift, BuildError> {
    Sift::new(0, 0).map_err(|e| BuildError::Invalid(format!("the map index's SIFT: {e}")))
}

/// The map index of a build, described chunk by chunk as its imagery tiles are made: every
/// chunk of a whole build, a tile job's own.
pub struct IndexDescription<'a> {
    ground: &'a crate::ground::Ground,
    frame: &'a LocalTangentFrame,
    le90_m: f64,
    options: MapIndexOptions,
    sift: Option<Sift>,
    /// Each layer's levels, and the chunks described of each (tile, chunk).
    layers: Vec<LayerDescription>,
}

/// A layer's described levels (level, entry), and each level's chunks (tile, chunk).
type LayerDescription = (Vec<(usize, MapIndexLevel)>, Vec<Vec<(usize, MapChunk)>>);

impl<'a> IndexDescription<'a> {
    /// An index of `ground`'s terrain in `frame` (its stated LE90 `le90_m`), at `options`.
    pub fn new(
        ground: &'a crate::ground::Ground,
        frame: &'a LocalTangentFrame,
        le90_m: f64,
        options: MapIndexOptions,
    ) -> Self {
        Self {
            ground,
            frame,
            le90_m,
            options,
            sift: None,
            layers: Vec::new(),
        }
    }

    /// Start imagery layer `layer_index` (the next one): its levels from its metadata, `ce90_m`
    /// its worst stated source accuracy. Whether it is described at all.
    pub fn start_layer(&mut self, layer_index: usize, layer: &ImageryLayer, ce90_m: f64) -> bool {
        let entries = level_entries(layer_index, layer, ce90_m, self.le90_m, &self.options);
        let chunks = vec![Vec::new(); entries.len()];
        self.layers.push((entries, chunks));
        !self.layers[layer_index].0.is_empty()
    }

    /// Describe chunk `tile` of the current layer from `image`, its texels over
    /// `chunk_box(layer, tile)`.
    pub fn describe(
        &mut self,
        layer: &ImageryLayer,
        tile: usize,
        image: &Raster,
        on_step: &mut dyn FnMut(&str),
    ) -> Result<(), BuildError> {
        let Some((entries, chunks)) = self.layers.last_mut() else {
            return Err(BuildError::Invalid(
                "the map index: a chunk before its layer".into(),
            ));
        };
        if entries.is_empty() {
            return Ok(());
        }
        if self.sift.is_none() {
            self.sift = Some(sift()?);
        }
        let Some(sift) = self.sift.as_mut() else {
            return Err(BuildError::Invalid("the map index's SIFT".into()));
        };
        let heights = self
            .ground
            .under_box(self.frame, chunk_box_ne_m(layer, tile))?;
        let described = describe_chunk(
            layer, entries, tile, image, &heights, self.frame, sift, on_step,
        )?;
        for (level, chunk) in chunks.iter_mut().zip(described) {
            level.push((tile, chunk));
        }
        Ok(())
    }

    /// The levels in the package's order (layer by layer, finest first), each entry's counts
    /// over the chunks described, and those chunks' sections.
    pub fn finish(self) -> (Vec<MapIndexLevel>, Vec<Section>) {
        let (mut levels, mut sections) = (Vec::new(), Vec::new());
        for (entries, chunks) in self.layers {
            for ((_, mut info), described) in entries.into_iter().zip(chunks) {
                let k = levels.len();
                for (tile, chunk) in &described {
                    info.features += chunk.features.len();
                    if let Some(count) = info.chunk_features.get_mut(*tile) {
                        *count = chunk.features.len();
                    }
                }
                for (tile, chunk) in &described {
                    sections.extend(chunk.sections(&info, k, *tile));
                }
                levels.push(info);
            }
        }
        (levels, sections)
    }
}

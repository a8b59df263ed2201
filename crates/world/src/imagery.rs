//! Imagery layers as tiles: a layer's image is cut into square tiles of a power-of-two side
//! on one grid, each tile with its own grayscale pyramid and coverage mask, so a layer is
//! not limited by the largest texture a device takes, and the renderer holds a layer as one
//! array of equal tiles. `vworld` tiles what it resampled; a version-1 package's single
//! pyramid is re-tiled from its finest level on load; the simulator re-tiles the imagery it
//! changed. All use the same 2 x 2 box filter.

use crate::imagery_store::Imagery;
use crate::metadata::ImageryLayer;

/// The largest tile side, texels (a layer of more tiles than one is cut on this grid).
pub const MAX_TILE_TEXELS: usize = 2048;
/// The most tiles a layer takes: 64 x 64 of the largest side (the renderer holds a layer larger
/// than its budget as a window over a coarser whole, so no texture grows with it).
pub const MAX_TILES_PER_LAYER: usize = 4096;
/// Pyramids stop at this side, texels.
pub const SMALLEST_LEVEL_TEXELS: usize = 16;

/// One image level: luma and coverage (255 where real imagery exists), row-major from the
/// north-west.
#[derive(Clone, Debug, PartialEq)]
pub struct Raster {
    /// Texels across.
    pub width: usize,
    /// Texels down.
    pub height: usize,
    /// Luma.
    pub gray: Vec<u8>,
    /// Coverage, 0 or 255.
    pub coverage: Vec<u8>,
}

/// A layer's tiles (row-major over the grid), each its levels finest first as (luma,
/// coverage), level k of side `tile_texels >> k`.
pub type LayerTiles = Vec<Vec<(Vec<u8>, Vec<u8>)>>;

/// The tiling of an image of `width` x `height` texels: the tile side (the smallest power of
/// two that holds the image, at most [`MAX_TILE_TEXELS`], at least the smallest level) and
/// the grid's columns and rows. None when it would take more than [`MAX_TILES_PER_LAYER`].
pub fn tiling(width: usize, height: usize) -> Option<(usize, [usize; 2])> {
    let side = width
        .max(height)
        .max(SMALLEST_LEVEL_TEXELS)
        .next_power_of_two()
        .min(MAX_TILE_TEXELS);
    let grid = [width.div_ceil(side), height.div_ceil(side)];
    (grid[0] * grid[1] <= MAX_TILES_PER_LAYER).then_some((side, grid))
}

/// Levels per tile of side `side`: down to [`SMALLEST_LEVEL_TEXELS`].
pub fn levels_per_tile(side: usize) -> usize {
    (side / SMALLEST_LEVEL_TEXELS).max(1).ilog2() as usize + 1
}

/// The next coarser level: each 2 x 2 block's rounded mean, covered where all four are.
pub fn downsample(level: &Raster) -> Raster {
    let (w, h) = ((level.width / 2).max(1), (level.height / 2).max(1));
    let mut gray = Vec::with_capacity(w * h);
    let mut coverage = Vec::with_capacity(w * h);
    for r in 0..h {
        for c in 0..w {
            let at = |dr: usize, dc: usize| {
                (2 * r + dr).min(level.height - 1) * level.width + (2 * c + dc).min(level.width - 1)
            };
            let idx = [at(0, 0), at(0, 1), at(1, 0), at(1, 1)];
            gray.push(((idx.iter().map(|i| level.gray[*i] as u32).sum::<u32>() + 2) / 4) as u8);
            coverage.push(if idx.iter().all(|i| level.coverage[*i] == 255) {
                255
            } else {
                0
            });
        }
    }
    Raster {
        width: w,
        height: h,
        gray,
        coverage,
    }
}

/// The `width` x `height` texels of `image` from its texel (`row0`, `column0`) on; texels
/// beyond the image are uncovered.
pub fn cut(image: &Raster, [row0, column0]: [usize; 2], [width, height]: [usize; 2]) -> Raster {
    let mut out = Raster {
        width,
        height,
        gray: vec![0; width * height],
        coverage: vec![0; width * height],
    };
    let n = width.min(image.width.saturating_sub(column0));
    for r in 0..height.min(image.height.saturating_sub(row0)) {
        let (from, to) = ((row0 + r) * image.width + column0, r * width);
        out.gray[to..to + n].copy_from_slice(&image.gray[from..from + n]);
        out.coverage[to..to + n].copy_from_slice(&image.coverage[from..from + n]);
    }
    out
}

/// Cut `image` into the tiles of [`tiling`] (texels beyond the image uncovered) and give each
/// its pyramid. Returns the tile side, the grid and the tiles; None when too many tiles.
pub fn tile_layer(image: &Raster) -> Option<(usize, [usize; 2], LayerTiles)> {
    let (side, [columns, rows]) = tiling(image.width, image.height)?;
    let tiles = (0..rows * columns)
        .map(|t| {
            let at = [(t / columns) * side, (t % columns) * side];
            tile_pyramid(cut(image, at, [side, side]))
        })
        .collect();
    Some((side, [columns, rows], tiles))
}

/// A tile's levels, finest first as (luma, coverage), from its finest level (square, of a
/// power-of-two side) down to [`SMALLEST_LEVEL_TEXELS`].
pub fn tile_pyramid(finest: Raster) -> Vec<(Vec<u8>, Vec<u8>)> {
    let levels = levels_per_tile(finest.width);
    let mut pyramid = Vec::with_capacity(levels);
    let mut level = finest;
    while pyramid.len() + 1 < levels {
        let next = downsample(&level);
        pyramid.push((level.gray, level.coverage));
        level = next;
    }
    pyramid.push((level.gray, level.coverage));
    pyramid
}

/// The finest level of a tiled layer as one image of `width` x `height` texels.
pub fn untile(
    tiles: &LayerTiles,
    side: usize,
    columns: usize,
    width: usize,
    height: usize,
) -> Raster {
    let mut image = Raster {
        width,
        height,
        gray: vec![0; width * height],
        coverage: vec![0; width * height],
    };
    for y in 0..height {
        for x0 in (0..width).step_by(side) {
            let tile = &tiles[(y / side) * columns + x0 / side][0];
            let n = side.min(width - x0);
            let (from, to) = ((y % side) * side, y * width + x0);
            image.gray[to..to + n].copy_from_slice(&tile.0[from..from + n]);
            image.coverage[to..to + n].copy_from_slice(&tile.1[from..from + n]);
        }
    }
    image
}

/// A north-up window of level `level` of tiled layer `index` (`layer`'s metadata, its texels
/// in `imagery`): the texels inside the local-frame box `area_ne_m` (south, west, north, east,
/// metres), clipped to the layer's grid, with the local north of its top edge and east of its
/// left edge. None where the box misses the grid, the layer has no such level, or a tile it
/// needs cannot be read (the renderer, which reads every tile, names the damage).
pub fn layer_window(
    layer: &ImageryLayer,
    imagery: &Imagery,
    index: usize,
    level: usize,
    area_ne_m: [f64; 4],
) -> Option<(Raster, f64, f64)> {
    if level >= levels_per_tile(layer.tile_texels)
        || imagery.tile_count(index) != layer.tiles[0] * layer.tiles[1]
    {
        return None;
    }
    let side = layer.tile_texels >> level;
    let texel_m = layer.level_texel_m(level);
    let [columns, rows] = [layer.tiles[0] * side, layer.tiles[1] * side];
    let clip = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
    let x0 = clip(((area_ne_m[1] - layer.west_m) / texel_m).floor(), columns);
    let x1 = clip(((area_ne_m[3] - layer.west_m) / texel_m).ceil(), columns);
    let y0 = clip(((layer.north_m - area_ne_m[2]) / texel_m).floor(), rows);
    let y1 = clip(((layer.north_m - area_ne_m[0]) / texel_m).ceil(), rows);
    if x1 <= x0 || y1 <= y0 {
        return None;
    }
    let (width, height) = (x1 - x0, y1 - y0);
    let mut window = Raster {
        width,
        height,
        gray: vec![0; width * height],
        coverage: vec![0; width * height],
    };
    for y in y0..y1 {
        let mut x = x0;
        while x < x1 {
            let tile = imagery
                .tile(index, (y / side) * layer.tiles[0] + x / side)
                .ok()
                .flatten()?;
            let (gray, coverage) = tile.get(level)?;
            let n = (side - x % side).min(x1 - x);
            let from = (y % side) * side + x % side;
            let to = (y - y0) * width + (x - x0);
            window.gray[to..to + n].copy_from_slice(gray.get(from..from + n)?);
            window.coverage[to..to + n].copy_from_slice(coverage.get(from..from + n)?);
            x += n;
        }
    }
    Some((
        window,
        layer.north_m - y0 as f64 * texel_m,
        layer.west_m + x0 as f64 * texel_m,
    ))
}

/// A window of layer `index`'s level `level` (as [`layer_window`] gives it) as a render shows
/// that ground: where a finer layer (`layers` and `tiles` are the world's, finest first)
/// covers a texel's centre, the finer layer shows there, sampled bilinearly at its level
/// nearest the window's texel from below. A coarse base's own texels under a fine inset are
/// other imagery (the range world's base is North Dakota around a Californian inset), which
/// no frame ever shows.
pub fn seen_window(
    layers: &[ImageryLayer],
    imagery: &Imagery,
    index: usize,
    level: usize,
    area_ne_m: [f64; 4],
) -> Option<(Raster, f64, f64)> {
    let layer = layers.get(index)?;
    let (mut window, north_m, west_m) = layer_window(layer, imagery, index, level, area_ne_m)?;
    let texel_m = layer.level_texel_m(level);
    // Coarsest finer layer first, so that the finest one that covers a texel is the last
    // written there.
    for finer in (0..index).rev() {
        let f_layer = &layers[finer];
        let levels = levels_per_tile(f_layer.tile_texels);
        let Some(f_level) = (0..levels)
            .rev()
            .find(|&k| f_layer.level_texel_m(k) <= 1.001 * texel_m)
        else {
            continue;
        };
        let f_texel = f_layer.level_texel_m(f_level);
        let grown = [
            area_ne_m[0] - 2.0 * f_texel,
            area_ne_m[1] - 2.0 * f_texel,
            area_ne_m[2] + 2.0 * f_texel,
            area_ne_m[3] + 2.0 * f_texel,
        ];
        let Some((f_window, f_north, f_west)) =
            layer_window(f_layer, imagery, finer, f_level, grown)
        else {
            continue;
        };
        overlay(
            &mut window,
            [north_m, west_m, texel_m],
            &f_window,
            [f_north, f_west, f_texel],
        );
    }
    Some((window, north_m, west_m))
}

/// `finer` (its top edge's north, left edge's east and texel, metres, in `finer_at`) drawn
/// over `target` (likewise `target_at`), sampled bilinearly at each target texel's centre
/// wherever all four of the finer texels around it are covered.
fn overlay(target: &mut Raster, target_at: [f64; 3], finer: &Raster, finer_at: [f64; 3]) {
    let [north_m, west_m, texel_m] = target_at;
    let [f_north, f_west, f_texel] = finer_at;
    let (fw, fh) = (finer.width, finer.height);
    if fw < 2 || fh < 2 {
        return;
    }
    for y in 0..target.height {
        let north = north_m - (y as f64 + 0.5) * texel_m;
        let fy = (f_north - north) / f_texel - 0.5;
        if fy < 0.0 || fy >= (fh - 1) as f64 {
            continue;
        }
        for x in 0..target.width {
            let east = west_m + (x as f64 + 0.5) * texel_m;
            let fx = (east - f_west) / f_texel - 0.5;
            if fx < 0.0 || fx >= (fw - 1) as f64 {
                continue;
            }
            let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
            let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
            let corners = [
                (y0 * fw + x0, (1.0 - ax) * (1.0 - ay)),
                (y0 * fw + x0 + 1, ax * (1.0 - ay)),
                ((y0 + 1) * fw + x0, (1.0 - ax) * ay),
                ((y0 + 1) * fw + x0 + 1, ax * ay),
            ];
            if corners.iter().any(|&(i, _)| finer.coverage[i] != 255) {
                continue;
            }
            let value: f64 = corners
                .iter()
                .map(|&(i, w)| w * f64::from(finer.gray[i]))
                .sum();
            let to = y * target.width + x;
            target.gray[to] = value.round().clamp(0.0, 255.0) as u8;
            target.coverage[to] = 255;
        }
    }
}

/// The fraction of an image of `width` x `height` texels (at the finest level) that `covered`
/// texels of level `level` cover: a level's area is a quarter of the one finer.
pub fn covered_fraction(covered: usize, width: usize, height: usize, level: usize) -> f64 {
    let area = ((width * height) as f64 / 4f64.powi(level as i32)).max(1.0);
    (covered as f64 / area).min(1.0)
}

/// Each level's covered fraction of the image's area (`width` x `height` texels at the finest
/// level, a quarter of it a level coarser).
fn covered_fractions(tiles: &LayerTiles, width: usize, height: usize) -> Vec<f64> {
    let levels = tiles.first().map_or(0, Vec::len);
    (0..levels)
        .map(|k| {
            let covered: usize = tiles
                .iter()
                .map(|t| t[k].1.iter().filter(|c| **c == 255).count())
                .sum();
            covered_fraction(covered, width, height, k)
        })
        .collect()
}

/// A tiled layer's `levels` as the metadata records them: each level's texel size (the finest
/// `texel_m`, doubling) and covered fraction of the image.
pub fn layer_levels(
    tiles: &LayerTiles,
    width: usize,
    height: usize,
    texel_m: f64,
) -> Vec<(f64, f64)> {
    covered_fractions(tiles, width, height)
        .into_iter()
        .enumerate()
        .map(|(k, f)| (texel_m * 2f64.powi(k as i32), f))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downsampling_averages_and_is_covered_only_where_all_children_are() {
        let level = Raster {
            width: 2,
            height: 2,
            gray: vec![10, 20, 30, 41],
            coverage: vec![255, 255, 255, 0],
        };
        let coarse = downsample(&level);
        assert_eq!((coarse.width, coarse.height), (1, 1));
        assert_eq!(coarse.gray, vec![25], "(10 + 20 + 30 + 41) / 4 = 25.25");
        assert_eq!(coarse.coverage, vec![0]);
    }

    #[test]
    fn tiles_hold_the_image_on_a_power_of_two_grid() {
        assert_eq!(tiling(185, 212), Some((256, [1, 1])));
        assert_eq!(tiling(1705, 2000), Some((2048, [1, 1])));
        assert_eq!(tiling(5000, 2049), Some((2048, [3, 2])));
        assert_eq!(tiling(3, 2), Some((16, [1, 1])));
        assert_eq!(
            tiling(96_000, 2_000),
            Some((2048, [47, 1])),
            "a corridor of 96 km at 1 m"
        );
        assert_eq!(tiling(2048 * 64, 2048 * 64), Some((2048, [64, 64])));
        assert_eq!(tiling(2048 * 65, 2048 * 64), None, "4,160 tiles");
        assert_eq!(levels_per_tile(2048), 8, "2048 down to 16");
        assert_eq!(levels_per_tile(16), 1);
    }

    /// A 40 x 20 image on 32-texel tiles: 2 x 1 tiles, untiling gives it back, the texels
    /// beyond it are uncovered, and each tile's coarser levels are its own box averages.
    #[test]
    fn tiling_and_untiling_give_the_image_back() {
        let (w, h) = (40, 20);
        let image = Raster {
            width: w,
            height: h,
            gray: (0..w * h).map(|i| (i % 251) as u8).collect(),
            coverage: (0..w * h)
                .map(|i| if i % 7 == 0 { 0 } else { 255 })
                .collect(),
        };
        let (side, grid, tiles) = tile_layer(&image).expect("tiles");
        assert_eq!((side, grid), (64, [1, 1]));
        assert_eq!(untile(&tiles, side, grid[0], w, h), image);
        let beyond = &tiles[0][0].1;
        assert!((0..64 * 64)
            .filter(|i| i % 64 >= w || i / 64 >= h)
            .all(|i| beyond[i] == 0));
        assert_eq!(tiles[0].len(), levels_per_tile(64));
        let level1 = downsample(&Raster {
            width: 64,
            height: 64,
            gray: tiles[0][0].0.clone(),
            coverage: tiles[0][0].1.clone(),
        });
        assert_eq!(tiles[0][1], (level1.gray, level1.coverage));

        let wide = Raster {
            width: 2100,
            height: 30,
            gray: (0..2100 * 30).map(|i| (i % 13) as u8).collect(),
            coverage: vec![255; 2100 * 30],
        };
        let (side, grid, tiles) = tile_layer(&wide).expect("tiles");
        assert_eq!((side, grid, tiles.len()), (2048, [2, 1], 2));
        assert_eq!(untile(&tiles, side, grid[0], 2100, 30), wide);
    }

    /// A 2100 x 30 image on two 2048-texel tiles, cut by a window that straddles the tile
    /// seam: its texels are the image's own at level 0 and its tiles' box averages at level
    /// 1, and its edges are where the box says, clipped to the grid.
    #[test]
    fn a_window_across_tiles_holds_the_texels_of_its_box() {
        let (w, h) = (2100, 30);
        let image = Raster {
            width: w,
            height: h,
            gray: (0..w * h).map(|i| ((i * 7) % 251) as u8).collect(),
            coverage: vec![255; w * h],
        };
        let (side, grid, tiles) = tile_layer(&image).expect("tiles");
        let layer = ImageryLayer {
            north_m: 100.0,
            west_m: -50.0,
            texel_m: 2.0,
            size: [w, h],
            tile_texels: side,
            tiles: grid,
            levels: layer_levels(&tiles, w, h, 2.0),
            sources: vec![],
        };
        let imagery = Imagery::resident(vec![tiles.clone()]);
        // Columns 2040..2060 and rows 5..15 of level 0: east from -50 + 2 x 2040.
        let area = [100.0 - 30.0, -50.0 + 4080.0, 100.0 - 10.0, -50.0 + 4120.0];
        let (window, north, west) = layer_window(&layer, &imagery, 0, 0, area).expect("inside");
        assert_eq!((window.width, window.height), (20, 10));
        assert_eq!((north, west), (90.0, 4030.0));
        for y in 0..10 {
            for x in 0..20 {
                assert_eq!(window.gray[y * 20 + x], image.gray[(5 + y) * w + 2040 + x]);
            }
        }
        let (coarse, north, west) = layer_window(&layer, &imagery, 0, 1, area).expect("inside");
        // At 4 m the box's north edge (90 m) falls inside row 2, its south (70 m) inside row 7.
        assert_eq!(
            (coarse.width, coarse.height, north, west),
            (10, 6, 92.0, 4030.0)
        );
        let second_tile = downsample(&Raster {
            width: side,
            height: side,
            gray: tiles[1][0].0.clone(),
            coverage: tiles[1][0].1.clone(),
        });
        assert_eq!(
            coarse.gray[9],
            second_tile.gray[2 * 1024 + 5],
            "row 2, column 1029"
        );
        // A box reaching past the grid is clipped to it; one beside it misses.
        let past = [-1e4, -1e4, 1e4, -50.0 + 20.0];
        let (edge, north, west) = layer_window(&layer, &imagery, 0, 0, past).expect("overlaps");
        assert_eq!(
            (edge.width, edge.height, north, west),
            (10, side, 100.0, -50.0)
        );
        assert!(layer_window(&layer, &imagery, 0, 0, [0.0, -1e4, 10.0, -60.0]).is_none());
        assert!(
            layer_window(&layer, &imagery, 0, 12, area).is_none(),
            "no such level"
        );
    }

    /// A 1 m inset of a gradient over a uniform 5 m base: the base's window as a render shows
    /// it holds the inset's texels where the inset covers the texel's centre (sampled at the
    /// inset's 4 m level, the nearest below 5 m) and the base's own elsewhere.
    #[test]
    fn a_coarse_window_shows_the_finer_layer_where_it_covers() {
        let layer_of = |image: &Raster, north_m: f64, west_m: f64, texel_m: f64| {
            let (side, grid, tiles) = tile_layer(image).expect("tiles");
            let layer = ImageryLayer {
                north_m,
                west_m,
                texel_m,
                size: [image.width, image.height],
                tile_texels: side,
                tiles: grid,
                levels: layer_levels(&tiles, image.width, image.height, texel_m),
                sources: vec![],
            };
            (layer, tiles)
        };
        // The inset: 200 x 200 m at 1 m, its luma the east coordinate's tenth (a ramp that
        // averages to itself), from 0 m to 200 m east and 0 m to -200 m north.
        let inset = Raster {
            width: 200,
            height: 200,
            gray: (0..200 * 200)
                .map(|i| ((i % 200) / 10 + 50) as u8)
                .collect(),
            coverage: vec![255; 200 * 200],
        };
        let base = Raster {
            width: 100,
            height: 100,
            gray: vec![7; 100 * 100],
            coverage: vec![255; 100 * 100],
        };
        let (fine, fine_tiles) = layer_of(&inset, 0.0, 0.0, 1.0);
        let (coarse, coarse_tiles) = layer_of(&base, 250.0, -250.0, 5.0);
        let layers = [fine, coarse];
        let tiles = Imagery::resident(vec![fine_tiles, coarse_tiles]);
        let area = [-250.0, -250.0, 250.0, 250.0];
        let (seen, north, west) = seen_window(&layers, &tiles, 1, 0, area).expect("inside");
        let (own, ..) = layer_window(&layers[1], &tiles, 1, 0, area).expect("inside");
        assert_eq!(
            (seen.width, seen.height, north, west),
            (100, 100, 250.0, -250.0)
        );
        let at = |east_m: f64, north_m: f64| {
            let (x, y) = (
                ((east_m + 250.0) / 5.0) as usize,
                ((250.0 - north_m) / 5.0) as usize,
            );
            seen.gray[y * 100 + x]
        };
        // Inside the inset, 102.5 m east: the ramp's 50 + 10 (4 m texels averaging 100-104 m
        // to 60.x, sampled between two of them).
        assert!(
            (i32::from(at(102.5, -102.5)) - 60).abs() <= 1,
            "{}",
            at(102.5, -102.5)
        );
        assert_eq!(at(-100.0, 100.0), 7, "the base's own beyond the inset");
        assert_eq!(at(230.0, -100.0), 7, "east of the inset");
        assert!(
            own.gray.iter().all(|&g| g == 7),
            "the layer's own window is unchanged"
        );
        assert!(seen.coverage.iter().all(|&c| c == 255));
        assert_eq!(
            seen_window(&layers, &tiles, 0, 0, [-50.0, 50.0, -10.0, 60.0]).map(|w| w.0.gray[0]),
            layer_window(&layers[0], &tiles, 0, 0, [-50.0, 50.0, -10.0, 60.0]).map(|w| w.0.gray[0]),
            "the finest layer shows itself"
        );
    }
}

//! Where a world's grids lie: its imagery texels and tiles, and its terrain tiles.
//!
//! By default they are the world's own: texels and imagery tiles start at the terrain's
//! north-west corner and terrain level k cuts the elevation grid into 2^k x 2^k tiles, so two
//! worlds of different extents resample and mesh the same ground differently. With `[grid]
//! anchor = "origin"` they lie on lattices fixed to the origin instead: texels and imagery
//! tiles at whole multiples of their size north and east of it, terrain tiles at whole blocks
//! of posts from the post nearest it, each level's blocks twice the next finer level's. Worlds
//! of any extent around one origin then hold the same texels, tiles and meshes wherever both
//! have whole tiles, and render the same pixels there.

use serde::{Deserialize, Serialize};

use crate::BuildError;

/// The finest terrain level's tiles on the origin's lattice, post intervals a side, by default.
pub const DEFAULT_TERRAIN_TILE_INTERVALS: usize = 32;

/// What a world's grids are anchored to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GridAnchor {
    /// The terrain's north-west corner, and terrain levels of 2^k x 2^k tiles.
    #[default]
    Terrain,
    /// Lattices through the origin (which the manifest must state).
    Origin,
}

/// The manifest's `[grid]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GridOptions {
    /// What the grids are anchored to.
    #[serde(default)]
    pub anchor: GridAnchor,
    /// With the origin's anchor: the finest terrain level's tiles, post intervals a side
    /// (default [`DEFAULT_TERRAIN_TILE_INTERVALS`]).
    pub terrain_tile_intervals: Option<usize>,
}

impl GridOptions {
    /// The options as a manifest with or without an `[origin]` may take them.
    pub fn check(&self, has_origin: bool) -> Result<(), BuildError> {
        let invalid = |m: &str| Err(BuildError::Invalid(m.into()));
        match (self.anchor, self.terrain_tile_intervals) {
            (GridAnchor::Origin, _) if !has_origin => invalid("grid.anchor = \"origin\" needs an [origin]: worlds share their grids only around one stated origin, and the default origin moves with the elevation's extent"),
            (GridAnchor::Terrain, Some(_)) => invalid("grid.terrain_tile_intervals takes grid.anchor = \"origin\""),
            (_, Some(n)) if !(2..=4096).contains(&n) => invalid(&format!("grid.terrain_tile_intervals is {n}; it takes 2 to 4096 post intervals")),
            _ => Ok(()),
        }
    }
}

/// A terrain level's tiles: the posts where they are cut, first and last post included
/// (neighbours share their border posts).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LevelTiling {
    /// Rows where tiles are cut, north first.
    pub row_cuts: Vec<usize>,
    /// Columns where tiles are cut, west first.
    pub column_cuts: Vec<usize>,
}

impl LevelTiling {
    /// Tiles [across, down].
    pub fn tiles(&self) -> [usize; 2] {
        [self.column_cuts.len() - 1, self.row_cuts.len() - 1]
    }

    /// The posts of tile (`row`, `column`): first row, first column, rows, columns.
    pub fn posts(&self, row: usize, column: usize) -> [usize; 4] {
        let (r0, r1) = (self.row_cuts[row], self.row_cuts[row + 1]);
        let (c0, c1) = (self.column_cuts[column], self.column_cuts[column + 1]);
        [r0, c0, r1 - r0 + 1, c1 - c0 + 1]
    }
}

/// Where terrain tiles are cut: by the world's own grid, or by blocks of posts from a post.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TerrainTiling {
    /// Level k in 2^k x 2^k tiles, none narrower than 33 posts.
    Halving,
    /// The finest level in blocks of `finest_intervals` post intervals from post `anchor`
    /// (row, column; it may lie outside the grid), each coarser level's blocks twice as wide.
    Lattice {
        /// The lattice's post (row, column).
        anchor: [i64; 2],
        /// The finest level's block, post intervals a side.
        finest_intervals: usize,
    },
}

impl TerrainTiling {
    /// The tiling `options` asks of a grid whose post nearest the origin `origin_post` gives
    /// (row, column; outside the grid where the origin is), asked only for the lattice.
    pub fn new(
        options: &GridOptions,
        origin_post: impl FnOnce() -> Result<[i64; 2], BuildError>,
    ) -> Result<Self, BuildError> {
        Ok(match options.anchor {
            GridAnchor::Terrain => Self::Halving,
            GridAnchor::Origin => Self::Lattice {
                anchor: origin_post()?,
                finest_intervals: options
                    .terrain_tile_intervals
                    .unwrap_or(DEFAULT_TERRAIN_TILE_INTERVALS),
            },
        })
    }

    /// Level `level`'s tiles (of `levels`, 0 the coarsest) over a grid of `[width, height]`
    /// posts.
    pub fn level(&self, [width, height]: [usize; 2], level: usize, levels: usize) -> LevelTiling {
        match *self {
            Self::Halving => {
                let per_side = (1usize << level.min(16))
                    .min((width.min(height) - 1) / 32)
                    .max(1);
                let cuts = |n: usize| (0..=per_side).map(|i| i * (n - 1) / per_side).collect();
                LevelTiling {
                    row_cuts: cuts(height),
                    column_cuts: cuts(width),
                }
            }
            Self::Lattice {
                anchor,
                finest_intervals,
            } => {
                let doublings = (levels - 1 - level.min(levels - 1)).min(20) as u32;
                let block = finest_intervals as i64 * 2i64.pow(doublings);
                LevelTiling {
                    row_cuts: lattice_cuts(height, anchor[0], block),
                    column_cuts: lattice_cuts(width, anchor[1], block),
                }
            }
        }
    }
}

/// Cuts of posts 0 to `posts - 1` at every `anchor + k * block` inside, and at both ends.
fn lattice_cuts(posts: usize, anchor: i64, block: i64) -> Vec<usize> {
    let last = posts as i64 - 1;
    let mut cuts = vec![0usize];
    let mut at = anchor - anchor.div_euclid(block) * block;
    while at < last {
        if at > 0 {
            cuts.push(at as usize);
        }
        at += block;
    }
    cuts.push(last.max(1) as usize);
    cuts
}

/// Where one imagery layer's texels lie: the box its sources are resampled within, and how
/// the union of what they cover is grown to the layer's box, both as the anchor says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerGrid {
    anchor: GridAnchor,
    texel_m: f64,
    extent_ne_m: [f64; 4],
}

impl LayerGrid {
    /// The grid of a layer of `texel_m` texels over the terrain's `extent_ne_m`.
    pub fn new(anchor: GridAnchor, extent_ne_m: [f64; 4], texel_m: f64) -> Self {
        Self {
            anchor,
            texel_m,
            extent_ne_m: imagery_extent(anchor, extent_ne_m, texel_m),
        }
    }

    /// The box its sources are resampled within, its north-west corner on its texel grid.
    pub fn extent_ne_m(&self) -> [f64; 4] {
        self.extent_ne_m
    }

    /// The layer's box from the union of its sources' boxes (`layer_box`, tiles of the most
    /// texels a tile takes).
    pub fn grow(&self, covered_ne_m: [f64; 4]) -> [f64; 4] {
        layer_box(
            self.anchor,
            covered_ne_m,
            self.texel_m,
            vanspr_world::imagery::MAX_TILE_TEXELS,
        )
    }
}

/// The box [min north, min east, max north, max east] imagery of `texel_m` may take within
/// `extent_ne_m`, its north-west corner on the lattice its anchor gives: the extent's own
/// corner, or whole texels north and east of the origin (outward, so the box still holds the
/// extent).
fn imagery_extent(anchor: GridAnchor, extent_ne_m: [f64; 4], texel_m: f64) -> [f64; 4] {
    match anchor {
        GridAnchor::Terrain => extent_ne_m,
        GridAnchor::Origin => {
            let [s, w, n, e] = extent_ne_m;
            [
                s,
                (w / texel_m).floor() * texel_m,
                (n / texel_m).ceil() * texel_m,
                e,
            ]
        }
    }
}

/// A layer's box of `texel_m` texels as its anchor places its tiles: as it is (tiles from its
/// own north-west corner), or grown to whole tiles of `tile_texels` on the origin's lattice.
fn layer_box(
    anchor: GridAnchor,
    covered_ne_m: [f64; 4],
    texel_m: f64,
    tile_texels: usize,
) -> [f64; 4] {
    match anchor {
        GridAnchor::Terrain => covered_ne_m,
        GridAnchor::Origin => {
            let tile_m = texel_m * tile_texels as f64;
            // The box is whole texels of the origin's grid: rounding removes float noise.
            let tiles = |v: f64, up: bool| {
                let t = (v / texel_m).round() / tile_texels as f64;
                (if up { t.ceil() } else { t.floor() }) * tile_m
            };
            let [s, w, n, e] = covered_ne_m;
            [
                tiles(s, false),
                tiles(w, false),
                tiles(n, true),
                tiles(e, true),
            ]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ingest::{Heightfield, VerticalDatum};

    fn field(width: usize, height: usize) -> Heightfield {
        Heightfield {
            width,
            height,
            heights_m: vec![0.0; width * height],
            north_lat_deg: 1.0,
            west_lon_deg: 7.0,
            lat_spacing_deg: 0.001,
            lon_spacing_deg: 0.001,
            datum: VerticalDatum::Wgs84Ellipsoid,
            voids_filled: 0,
            positions_deg: None,
            first_post: [0, 0],
            grid_posts: [width, height],
        }
    }

    #[test]
    fn lattice_cuts_fall_on_whole_blocks_from_the_anchor_and_at_both_ends() {
        assert_eq!(
            lattice_cuts(101, 50, 16),
            vec![0, 2, 18, 34, 50, 66, 82, 98, 100]
        );
        assert_eq!(lattice_cuts(101, -30, 64), vec![0, 34, 98, 100]);
        assert_eq!(lattice_cuts(101, 500, 64), vec![0, 52, 100]);
        assert_eq!(lattice_cuts(33, 0, 32), vec![0, 32]);
        assert_eq!(lattice_cuts(2, 7, 16), vec![0, 1]);
    }

    #[test]
    fn a_larger_grid_around_the_same_post_has_the_smaller_ones_whole_tiles() {
        // Posts 0.001 degrees apart; the anchor at 0.95 N 7.05 E.
        let origin = [0.95, 7.05];
        let options = GridOptions {
            anchor: GridAnchor::Origin,
            terrain_tile_intervals: Some(8),
        };
        let small = field(41, 41); // rows from 1.0 N, columns from 7.0 E: anchor (50, 50)
        let mut large = field(121, 121);
        large.north_lat_deg = 1.03;
        large.west_lon_deg = 6.97; // anchor (80, 80)
        let tiling = |f: &Heightfield| {
            let [row, col] = f.grid_post_of(origin[0], origin[1]);
            TerrainTiling::new(&options, || Ok([row.round() as i64, col.round() as i64]))
                .expect("a tiling")
        };
        assert_eq!(
            tiling(&small),
            TerrainTiling::Lattice {
                anchor: [50, 50],
                finest_intervals: 8
            }
        );
        for level in 0..3 {
            let (a, b) = (
                tiling(&small).level(small.grid_posts, level, 3),
                tiling(&large).level(large.grid_posts, level, 3),
            );
            let block = 8 << (2 - level);
            // Every whole block of the small grid is a block of the large one, 30 posts on.
            for w in a.row_cuts.windows(2).filter(|w| w[1] - w[0] == block) {
                assert!(b.row_cuts.windows(2).any(|v| v == [w[0] + 30, w[1] + 30]));
            }
        }
        assert_eq!(
            tiling(&small).level(small.grid_posts, 2, 3).row_cuts,
            vec![0, 2, 10, 18, 26, 34, 40]
        );
    }

    #[test]
    fn halving_tiles_are_todays_two_to_the_k_a_side() {
        let f = field(129, 129).grid_posts;
        let t = TerrainTiling::Halving;
        assert_eq!(t.level(f, 0, 3).row_cuts, vec![0, 128]);
        assert_eq!(t.level(f, 2, 3).column_cuts, vec![0, 32, 64, 96, 128]);
        assert_eq!(
            t.level(f, 3, 4).tiles(),
            [4, 4],
            "none narrower than 33 posts"
        );
        assert_eq!(t.level(f, 2, 3).posts(1, 2), [32, 64, 33, 33]);
    }

    #[test]
    fn origin_anchored_boxes_are_whole_texels_and_tiles_from_the_origin() {
        let extent = [-1040.3, -1012.7, 998.2, 1003.9];
        assert_eq!(imagery_extent(GridAnchor::Terrain, extent, 1.0), extent);
        assert_eq!(
            imagery_extent(GridAnchor::Origin, extent, 0.5),
            [-1040.3, -1013.0, 998.5, 1003.9]
        );
        let covered = [-1040.0, -1013.0, 999.0, 1004.0];
        assert_eq!(
            layer_box(GridAnchor::Origin, covered, 1.0, 2048),
            [-2048.0, -2048.0, 2048.0, 2048.0]
        );
        assert_eq!(
            layer_box(GridAnchor::Origin, [0.0, 0.0, 2048.0, 2049.0], 1.0, 2048),
            [0.0, 0.0, 2048.0, 4096.0]
        );
        assert_eq!(layer_box(GridAnchor::Terrain, covered, 1.0, 2048), covered);
    }

    #[test]
    fn the_origin_anchor_needs_a_stated_origin() {
        let origin = GridOptions {
            anchor: GridAnchor::Origin,
            terrain_tile_intervals: None,
        };
        assert!(origin.check(true).is_ok());
        assert!(matches!(origin.check(false), Err(e) if e.to_string().contains("[origin]")));
        let stray = GridOptions {
            anchor: GridAnchor::Terrain,
            terrain_tile_intervals: Some(16),
        };
        assert!(stray.check(true).is_err());
        let tiny = GridOptions {
            terrain_tile_intervals: Some(1),
            ..origin
        };
        assert!(tiny.check(true).is_err());
    }
}

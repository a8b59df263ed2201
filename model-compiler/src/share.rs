//! One tile job's share of a world: which terrain tiles, imagery tiles (and the map-index
//! chunks over them) and objects it builds and keeps (`crate::tiles` writes and indexes the
//! tiles).

use crate::lattice::TerrainTiling;
use crate::BuildError;

/// The most tile jobs a side: one job an imagery tile for the largest layer (64 x 64 tiles).
pub const MAX_GRID: usize = 64;

/// One tile job's share of a world.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Share {
    /// Tiles a side.
    pub grid: usize,
    /// This job's tile, row-major from the north-west: 0 to grid^2 - 1.
    pub tile: usize,
}

impl Share {
    /// Tile `tile` of a `grid` x `grid` split, or why not.
    pub fn new(grid: usize, tile: usize) -> Result<Self, BuildError> {
        if grid == 0 || grid > MAX_GRID || tile >= grid * grid {
            return Err(BuildError::Invalid(format!(
                "tile {tile} of a {grid} x {grid} grid: the grid takes 1 to {MAX_GRID} tiles a side, and tiles 0 to grid^2 - 1"
            )));
        }
        Ok(Self { grid, tile })
    }

    /// The cell, along one axis, of tile `k` of `tiles` along it.
    fn axis_cell(&self, k: usize, tiles: usize) -> usize {
        (k * self.grid / tiles.max(1)).min(self.grid - 1)
    }

    fn cell(&self, per_side: [usize; 2], at: [usize; 2]) -> usize {
        self.axis_cell(at[1], per_side[1]) * self.grid + self.axis_cell(at[0], per_side[0])
    }

    /// Whether this share builds terrain tile (`row`, `col`) of a level of `tiles` [columns,
    /// rows].
    pub fn owns_terrain(&self, tiles: [usize; 2], row: usize, col: usize) -> bool {
        self.cell(tiles, [col, row]) == self.tile
    }

    /// The posts [first row, first column, rows, columns] that hold every terrain tile this
    /// share builds, at each of `levels` levels `tiling` cuts a grid of `grid_posts` [across,
    /// down] into; None when it builds none.
    pub fn terrain_posts(
        &self,
        tiling: &TerrainTiling,
        grid_posts: [usize; 2],
        levels: usize,
    ) -> Option<[usize; 4]> {
        let mut bounds: Option<[usize; 4]> = None;
        for level in 0..levels {
            let cuts = tiling.level(grid_posts, level, levels);
            let [columns, rows] = cuts.tiles();
            for (row, col) in (0..rows).flat_map(|r| (0..columns).map(move |c| (r, c))) {
                if !self.owns_terrain([columns, rows], row, col) {
                    continue;
                }
                let [r0, c0, h, w] = cuts.posts(row, col);
                let [r1, c1] = [r0 + h, c0 + w];
                bounds = Some(match bounds {
                    None => [r0, c0, r1, c1],
                    Some(b) => [b[0].min(r0), b[1].min(c0), b[2].max(r1), b[3].max(c1)],
                });
            }
        }
        bounds.map(|[r0, c0, r1, c1]| [r0, c0, r1 - r0, c1 - c0])
    }

    /// The posts this share counts as its own: those of the finest-level terrain tiles it
    /// builds, each tile holding its north and west border posts (and the grid's last row
    /// and column, its south and east ones), so the shares' posts partition the grid. A
    /// rectangle [first row, first column, rows, columns]; None when it builds no such tile.
    pub fn finest_posts_owned(
        &self,
        tiling: &TerrainTiling,
        grid_posts: [usize; 2],
        levels: usize,
    ) -> Option<[usize; 4]> {
        let levels = levels.max(1);
        let cuts = tiling.level(grid_posts, levels - 1, levels);
        let [columns, rows] = cuts.tiles();
        // The tiles of this share's cell along one axis, then their posts.
        let posts = |cuts: &[usize], tiles: usize, cell: usize| {
            let mut mine = (0..tiles).filter(|&k| self.axis_cell(k, tiles) == cell);
            let first = mine.next()?;
            let last = mine.next_back().unwrap_or(first);
            let end = cuts[last + 1] + usize::from(last + 1 == tiles);
            Some((cuts[first], end - cuts[first]))
        };
        let (r0, h) = posts(&cuts.row_cuts, rows, self.tile / self.grid)?;
        let (c0, w) = posts(&cuts.column_cuts, columns, self.tile % self.grid)?;
        Some([r0, c0, h, w])
    }

    /// Whether this share keeps imagery tile `index` (row-major) of a layer of `tiles`
    /// [columns, rows]: the tiles in row-major order, shared out evenly over the jobs in theirs
    /// (a square layer of as many tiles a side as the grid gives job k tile k; a corridor's
    /// single row of tiles is spread over every job, not one row of them).
    pub fn owns_imagery(&self, tiles: [usize; 2], index: usize) -> bool {
        let count = (tiles[0] * tiles[1]).max(1);
        index * self.grid * self.grid / count == self.tile
    }

    /// Whether this share keeps object `index`.
    pub fn owns_object(&self, index: usize) -> bool {
        index % (self.grid * self.grid) == self.tile
    }
}

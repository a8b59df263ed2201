//! One tile job's share of a world: which terrain tiles, imagery tiles (and the map-index
//! chunks over them) and objects it builds and keeps (`crate::tiles` writes and indexes the
//! tiles).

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

    fn cell(&self, per_side: [usize; 2], at: [usize; 2]) -> usize {
        let row = at[1] * self.grid / per_side[1].max(1);
        let col = at[0] * self.grid / per_side[0].max(1);
        row.min(self.grid - 1) * self.grid + col.min(self.grid - 1)
    }

    /// Whether this share builds terrain tile (`row`, `col`) of a level of `tiles` [columns,
    /// rows].
    pub fn owns_terrain(&self, tiles: [usize; 2], row: usize, col: usize) -> bool {
        self.cell(tiles, [col, row]) == self.tile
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

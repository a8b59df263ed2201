//! An elevation source as the grid a world reads: its size and georeference, and its posts by
//! window. A raster GDAL reads is read by window from the file (a tile job's time and memory
//! then follow its windows, not the source); a DTED, SRTM .hgt or EXR grid is read whole at
//! open, since one such file is bounded by its format (DTED and .hgt at most 3,601 x 3,601
//! posts, 26 MB) or, for EXR, by what its reader can window (the whole image).

use std::path::Path;

use super::raster::RasterElevation;
use super::{Heightfield, IngestError};

/// The grid of posts a world is built from (the manifest's crop of its elevation source).
pub enum ElevationGrid {
    /// Read whole at open; its voids as the file held them.
    Held {
        /// The grid, its voids filled.
        field: Heightfield,
        /// The source file's posts (read whole).
        file_posts: usize,
    },
    /// Read by window.
    Raster(RasterElevation),
}

/// A grid read whole: its field, the raster it was read from (which places points on it), and
/// how many of the source's posts the reading took.
pub struct WholeGrid {
    /// The grid, its voids filled.
    pub field: Heightfield,
    /// The raster, for a grid GDAL read; None for one read whole at open.
    pub raster: Option<RasterElevation>,
    /// The source's posts read, margins included.
    pub posts_read: usize,
}

impl WholeGrid {
    /// Where (`lat_deg`, `lon_deg`) falls on the grid: fractional (row, column), outside
    /// 0..posts where it lies outside.
    pub fn post_of(&self, lat_deg: f64, lon_deg: f64) -> Result<[f64; 2], IngestError> {
        match &self.raster {
            Some(raster) => raster.post_of(lat_deg, lon_deg),
            None => Ok(self.field.grid_post_of(lat_deg, lon_deg)),
        }
    }
}

/// Why posts `window` [first row, first column, rows, columns] are not in the grid of
/// `[width, height]` posts of the source at `path`.
pub(crate) fn outside_the_grid(
    path: &Path,
    window: [usize; 4],
    [width, height]: [usize; 2],
) -> IngestError {
    IngestError::format(
        path,
        format!("posts {window:?} lie outside its {height}x{width} grid"),
    )
}

impl ElevationGrid {
    /// A grid read whole, the `file_posts` posts of its file.
    pub fn held(field: Heightfield, file_posts: usize) -> Self {
        Self::Held { field, file_posts }
    }

    /// The grid's posts [across, down].
    pub fn grid_posts(&self) -> [usize; 2] {
        match self {
            Self::Held { field, .. } => [field.width, field.height],
            Self::Raster(raster) => raster.grid_posts(),
        }
    }

    /// How many of the source's posts have been read so far.
    pub fn posts_read(&self) -> usize {
        match self {
            Self::Held { file_posts, .. } => *file_posts,
            Self::Raster(raster) => raster.posts_read(),
        }
    }

    /// Posts (row0, col0) on, `rows` x `cols`, as a window of the grid
    /// (`Heightfield::first_post`), its heights in the source's datum.
    pub fn window(&self, path: &Path, window: [usize; 4]) -> Result<Heightfield, IngestError> {
        match self {
            Self::Held { field, .. } => {
                let [row0, col0, rows, cols] = window;
                field
                    .window(row0, col0, rows, cols)
                    .ok_or_else(|| outside_the_grid(path, window, field.grid_posts))
            }
            Self::Raster(raster) => raster.window(window),
        }
    }

    /// The whole grid, its voids filled.
    pub fn into_whole(self) -> Result<WholeGrid, IngestError> {
        match self {
            Self::Held { field, file_posts } => Ok(WholeGrid {
                field,
                raster: None,
                posts_read: file_posts,
            }),
            Self::Raster(raster) => {
                let [width, height] = raster.grid_posts();
                let field = raster.window([0, 0, height, width])?;
                Ok(WholeGrid {
                    field,
                    posts_read: raster.posts_read(),
                    raster: Some(raster),
                })
            }
        }
    }

    /// The latitude and longitude of posts `[row0, col0, rows, cols]`, row-major, read from
    /// the georeference alone.
    pub fn positions_deg(
        &self,
        path: &Path,
        window: [usize; 4],
    ) -> Result<Vec<[f64; 2]>, IngestError> {
        match self {
            Self::Held { field, .. } => field
                .positions_in(window)
                .ok_or_else(|| outside_the_grid(path, window, field.grid_posts)),
            Self::Raster(raster) => raster.window_positions_deg(window),
        }
    }

    /// Where (`lat_deg`, `lon_deg`) falls on the grid: fractional (row, column), outside
    /// 0..posts where it lies outside.
    pub fn post_of(&self, lat_deg: f64, lon_deg: f64) -> Result<[f64; 2], IngestError> {
        match self {
            Self::Held { field, .. } => Ok(field.grid_post_of(lat_deg, lon_deg)),
            Self::Raster(raster) => raster.post_of(lat_deg, lon_deg),
        }
    }

    /// How many posts of `[row0, col0, rows, cols]` were voids, for a grid read by window;
    /// None for one read whole (its voids are counted over its file).
    pub fn void_count(&self, window: [usize; 4]) -> Result<Option<usize>, IngestError> {
        match self {
            Self::Held { .. } => Ok(None),
            Self::Raster(raster) => raster.void_count(window).map(Some),
        }
    }

    /// The datum the source's heights are in.
    pub fn datum(&self) -> super::VerticalDatum {
        match self {
            Self::Held { field, .. } => field.datum,
            Self::Raster(raster) => raster.datum(),
        }
    }

    /// The voids of a grid read whole, over its file.
    pub fn held_voids(&self) -> Option<usize> {
        match self {
            Self::Held { field, .. } => Some(field.voids_filled),
            Self::Raster(_) => None,
        }
    }
}

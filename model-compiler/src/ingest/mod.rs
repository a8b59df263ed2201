//! Elevation sources into heightfields.

mod datum;
mod dted;
mod elevation;
mod exr_grid;
mod gdal_io;
pub(crate) mod geoid;
mod hgt;
mod imagery;
mod raster;

use std::path::{Path, PathBuf};

pub use datum::raster_operation_to_wgs84;
pub use dted::read_dted;
pub(crate) use elevation::outside_the_grid;
pub use elevation::{ElevationGrid, WholeGrid};
pub use exr_grid::{read_exr_elevation, GridGeoreference};
pub use geoid::GeoidGrid;
pub use hgt::read_hgt;
pub use imagery::{
    mosaic, paste_uncovered, place_on_grid, resample_imagery, union_grid, ImagerySource,
    MAX_TEXELS_PER_SIDE, MAX_WHOLE_TEXELS_PER_SIDE,
};
pub use raster::{read_geotiff_elevation, RasterElevation};

/// The vertical datum an input's heights are given in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VerticalDatum {
    /// Heights above the EGM96 geoid (DTED, SRTM).
    Egm96,
    /// Heights above the EGM2008 geoid.
    Egm2008,
    /// Heights above the WGS-84 ellipsoid.
    Wgs84Ellipsoid,
}

/// A regular grid of heights on latitude and longitude.
///
/// Row 0 is the northernmost row of posts, column 0 the westernmost; post (row, col) lies at
/// (`north_lat_deg` − row · `lat_spacing_deg`, `west_lon_deg` + col · `lon_spacing_deg`)
/// (posts are points, not cells).
///
/// A field may be a window of a larger grid (`first_post` and `grid_posts`): its post (row,
/// col) is then the grid's (first row + row, first column + col), placed by the grid's
/// corner and spacing, so a window's positions and interpolated heights are the whole
/// grid's, to the bit.
///
/// # Units
/// Heights metres in `datum`; angles degrees.
#[derive(Clone, Debug, PartialEq)]
pub struct Heightfield {
    /// Posts per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Heights, row-major from the north-west post.
    pub heights_m: Vec<f32>,
    /// Latitude of the grid's row 0.
    pub north_lat_deg: f64,
    /// Longitude of the grid's column 0.
    pub west_lon_deg: f64,
    /// Spacing between rows; on a projected grid, the angular distance between the grid's
    /// first two posts (how far the nearest post may lie).
    pub lat_spacing_deg: f64,
    /// Spacing between columns.
    pub lon_spacing_deg: f64,
    /// Vertical datum of the heights.
    pub datum: VerticalDatum,
    /// How many posts were voids, filled by interpolation.
    pub voids_filled: usize,
    /// Latitude and longitude of every post, degrees, row-major, when the grid is not regular
    /// in latitude and longitude (a projected CRS); the corner and `lon_spacing_deg` are then
    /// unused.
    pub positions_deg: Option<Vec<[f64; 2]>>,
    /// The grid post (row, column) this field's post (0, 0) is: [0, 0] unless a window.
    pub first_post: [usize; 2],
    /// The whole grid's posts [across, down]: the field's own unless a window.
    pub grid_posts: [usize; 2],
}

impl Heightfield {
    /// Height of post (row, col).
    pub fn at(&self, row: usize, col: usize) -> f32 {
        self.heights_m[row * self.width + col]
    }

    /// Latitude and longitude of post (row, col), degrees.
    pub fn post_position_deg(&self, row: usize, col: usize) -> (f64, f64) {
        match &self.positions_deg {
            Some(p) => {
                let [lat, lon] = p[row * self.width + col];
                (lat, lon)
            }
            None => (
                self.north_lat_deg - (self.first_post[0] + row) as f64 * self.lat_spacing_deg,
                self.west_lon_deg + (self.first_post[1] + col) as f64 * self.lon_spacing_deg,
            ),
        }
    }

    /// Convert geoid heights (EGM96 or EGM2008) to WGS-84 ellipsoidal ones, h = H + N, with
    /// `geoid`'s N at each post; `geoid` must be the grid of the field's datum. Ellipsoidal
    /// heights are left as they are.
    pub fn to_ellipsoidal(&mut self, geoid: &GeoidGrid) {
        if self.datum == VerticalDatum::Wgs84Ellipsoid {
            return;
        }
        // Rows are independent and the spline is the build's costliest arithmetic: split the
        // rows over the cores.
        let width = self.width;
        let workers = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, self.height);
        let rows_per_worker = self.height.div_ceil(workers);
        let this = &*self;
        let undulations: Vec<f32> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|w| {
                    scope.spawn(move || {
                        let rows =
                            (w * rows_per_worker)..((w + 1) * rows_per_worker).min(this.height);
                        rows.flat_map(|row| (0..width).map(move |col| (row, col)))
                            .map(|(row, col)| {
                                let (lat, lon) = this.post_position_deg(row, col);
                                geoid.undulation_m(lat, lon) as f32
                            })
                            .collect::<Vec<f32>>()
                    })
                })
                .collect();
            // A worker's panic (a bug, not bad input) is raised here as it was.
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        for (h, n) in self.heights_m.iter_mut().zip(undulations) {
            *h += n;
        }
        self.datum = VerticalDatum::Wgs84Ellipsoid;
    }

    /// The terrain height at a latitude and longitude: bilinear between the four surrounding
    /// posts on a latitude-longitude grid, the nearest post's on a projected one; None outside
    /// the grid, or outside this window of it.
    pub fn height_at(&self, lat_deg: f64, lon_deg: f64) -> Option<f64> {
        match &self.positions_deg {
            None => {
                let [grid_width, grid_height] = self.grid_posts;
                let [row, col] = self.grid_post_of(lat_deg, lon_deg);
                if !(0.0..=(grid_height - 1) as f64).contains(&row)
                    || !(0.0..=(grid_width - 1) as f64).contains(&col)
                {
                    return None;
                }
                let (r0, c0) = (
                    (row.floor() as usize).min(grid_height - 2),
                    (col.floor() as usize).min(grid_width - 2),
                );
                let (fr, fc) = (row - r0 as f64, col - c0 as f64);
                let [first_row, first_col] = self.first_post;
                let (r, c) = (r0.checked_sub(first_row)?, c0.checked_sub(first_col)?);
                if r + 1 >= self.height || c + 1 >= self.width {
                    return None;
                }
                let h = |r: usize, c: usize| self.at(r, c) as f64;
                Some(
                    (h(r, c) * (1.0 - fc) + h(r, c + 1) * fc) * (1.0 - fr)
                        + (h(r + 1, c) * (1.0 - fc) + h(r + 1, c + 1) * fc) * fr,
                )
            }
            Some(positions) => {
                let (i, d) = nearest_projected_post(positions, self.width, [lat_deg, lon_deg])?;
                (d <= 1.5 * self.lat_spacing_deg).then(|| self.heights_m[i] as f64)
            }
        }
    }

    /// Whether posts `[row0, col0, rows, cols]` (at least one) are all this field's.
    fn holds(&self, [row0, col0, rows, cols]: [usize; 4]) -> bool {
        rows > 0 && cols > 0 && row0 + rows <= self.height && col0 + cols <= self.width
    }

    /// Where (`lat_deg`, `lon_deg`) falls on a latitude-longitude grid: fractional (row,
    /// column) of the whole grid, outside 0..posts where it lies outside. (A projected grid's
    /// points are placed by its raster, `RasterElevation::post_of`.)
    pub fn grid_post_of(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        [
            (self.north_lat_deg - lat_deg) / self.lat_spacing_deg,
            (lon_deg - self.west_lon_deg) / self.lon_spacing_deg,
        ]
    }

    /// The latitude and longitude of this field's posts `[row0, col0, rows, cols]`,
    /// row-major; None where they are not all in it.
    pub fn positions_in(&self, window: [usize; 4]) -> Option<Vec<[f64; 2]>> {
        if !self.holds(window) {
            return None;
        }
        let [row0, col0, rows, cols] = window;
        let posts = (row0..row0 + rows).flat_map(|r| (col0..col0 + cols).map(move |c| (r, c)));
        Some(
            posts
                .map(|(r, c)| {
                    let (lat, lon) = self.post_position_deg(r, c);
                    [lat, lon]
                })
                .collect(),
        )
    }

    /// The window of `rows` x `cols` posts from this field's (row0, col0), placed as this
    /// field's posts are: the same positions and heights, the grid's corner kept. One row or
    /// column is a window too (a border strip).
    pub fn window(
        &self,
        row0: usize,
        col0: usize,
        rows: usize,
        cols: usize,
    ) -> Option<Heightfield> {
        if !self.holds([row0, col0, rows, cols]) {
            return None;
        }
        let posts =
            || (row0..row0 + rows).flat_map(move |r| (col0..col0 + cols).map(move |c| (r, c)));
        Some(Heightfield {
            width: cols,
            height: rows,
            heights_m: posts().map(|(r, c)| self.at(r, c)).collect(),
            north_lat_deg: self.north_lat_deg,
            west_lon_deg: self.west_lon_deg,
            lat_spacing_deg: self.lat_spacing_deg,
            lon_spacing_deg: self.lon_spacing_deg,
            datum: self.datum,
            voids_filled: self.voids_filled,
            positions_deg: self
                .positions_deg
                .as_ref()
                .map(|p| posts().map(|(r, c)| p[r * self.width + c]).collect()),
            first_post: [self.first_post[0] + row0, self.first_post[1] + col0],
            grid_posts: self.grid_posts,
        })
    }

    /// The sub-grid of `rows` x `cols` posts from (row0, col0), as a grid of its own.
    pub fn crop(&self, row0: usize, col0: usize, rows: usize, cols: usize) -> Option<Heightfield> {
        if rows < 2 || cols < 2 {
            return None;
        }
        let mut piece = self.window(row0, col0, rows, cols)?;
        piece.north_lat_deg =
            self.north_lat_deg - (self.first_post[0] + row0) as f64 * self.lat_spacing_deg;
        piece.west_lon_deg =
            self.west_lon_deg + (self.first_post[1] + col0) as f64 * self.lon_spacing_deg;
        piece.first_post = [0, 0];
        piece.grid_posts = [cols, rows];
        Some(piece)
    }
}

/// The distance by angle (longitude shrunk by the cosine of `at`'s latitude) from `at` to
/// each of `positions`, the nearest (the first in their order among equals) and its
/// distance; None for no positions.
pub(crate) fn nearest_by_search(positions: &[[f64; 2]], at: [f64; 2]) -> Option<(usize, f64)> {
    let cos = at[0].to_radians().cos();
    positions
        .iter()
        .enumerate()
        .map(|(i, p)| (i, angular_distance(*p, at, cos)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The distance by angle from `p` to `at`, degrees, longitude shrunk by `cos` (the cosine of
/// `at`'s latitude).
fn angular_distance(p: [f64; 2], at: [f64; 2], cos: f64) -> f64 {
    ((p[0] - at[0]).powi(2) + ((p[1] - at[1]) * cos).powi(2)).sqrt()
}

/// `nearest_by_search` over a projected grid's posts (`width` a row), without visiting them
/// all where `walked_nearest` finds it; every post is searched where it does not.
fn nearest_projected_post(
    positions: &[[f64; 2]],
    width: usize,
    at: [f64; 2],
) -> Option<(usize, f64)> {
    walked_nearest(positions, width, at).or_else(|| nearest_by_search(positions, at))
}

/// The nearest of a projected grid's posts to `at` as `nearest_by_search` finds it, found by
/// walking: the posts are a smooth image of a regular grid, so Newton steps on the local grid
/// directions walk to the post under `at` (clamped to the grid), and the nearest lies among
/// the posts around it. None where the walk does not settle, or the nearest found lies on
/// the rim of the posts searched (a nearer one may lie beyond).
pub(crate) fn walked_nearest(
    positions: &[[f64; 2]],
    width: usize,
    at: [f64; 2],
) -> Option<(usize, f64)> {
    const AROUND: usize = 3;
    let height = positions.len() / width.max(1);
    if width < 2 || height < 2 {
        return None;
    }
    let cos = at[0].to_radians().cos();
    let post = |r: usize, c: usize| positions[r * width + c];
    let (mut row, mut col) = (height / 2, width / 2);
    let mut settled = false;
    for _ in 0..64 {
        let (r, c) = (row.min(height - 2), col.min(width - 2));
        let (p, east, south) = (post(r, c), post(r, c + 1), post(r + 1, c));
        let along = [east[0] - p[0], (east[1] - p[1]) * cos];
        let down = [south[0] - p[0], (south[1] - p[1]) * cos];
        let to = [at[0] - p[0], (at[1] - p[1]) * cos];
        let det = along[0] * down[1] - along[1] * down[0];
        if det == 0.0 || !det.is_finite() {
            break;
        }
        let dc = (to[0] * down[1] - to[1] * down[0]) / det;
        let dr = (along[0] * to[1] - along[1] * to[0]) / det;
        let next = |from: usize, step: f64, n: usize| {
            (from as f64 + step).round().clamp(0.0, (n - 1) as f64) as usize
        };
        let (next_row, next_col) = (next(r, dr, height), next(c, dc, width));
        if (next_row, next_col) == (row, col) {
            settled = true;
            break;
        }
        (row, col) = (next_row, next_col);
    }
    if !settled {
        return None;
    }
    let rows = row.saturating_sub(AROUND)..(row + AROUND + 1).min(height);
    let cols = col.saturating_sub(AROUND)..(col + AROUND + 1).min(width);
    let (mut best, mut best_d) = (usize::MAX, f64::INFINITY);
    for r in rows.clone() {
        for c in cols.clone() {
            let i = r * width + c;
            let d = angular_distance(positions[i], at, cos);
            if d < best_d || (d == best_d && i < best) {
                (best, best_d) = (i, d);
            }
        }
    }
    let (r, c) = (best / width, best % width);
    let on_rim = (r == rows.start && r > 0)
        || (r + 1 == rows.end && r + 1 < height)
        || (c == cols.start && c > 0)
        || (c + 1 == cols.end && c + 1 < width);
    (!on_rim).then_some((best, best_d))
}

/// Why an elevation file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The operating system refused the read.
    #[error("{path}: cannot read it")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not what its name says, or is damaged.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        message: String,
    },
}

impl IngestError {
    pub(crate) fn format(path: &Path, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Fill voids (None) by repeated averaging of their known 8-neighbours, working inwards from
/// the edges of each void: every filled post is the mean of the posts already known around
/// it. Returns the heights and the number filled, or None when every post is a void.
pub(crate) fn fill_voids(
    width: usize,
    height: usize,
    posts: Vec<Option<f32>>,
) -> Option<(Vec<f32>, usize)> {
    fill_voids_in_passes(width, height, posts).map(|f| (f.heights_m, f.voids))
}

/// Posts with their voids filled, and the pass that filled each.
pub(crate) struct Filled {
    /// The heights, row-major.
    pub heights_m: Vec<f32>,
    /// How many posts were voids.
    pub voids: usize,
    /// The pass of `fill_voids` that filled each post: 0 for a post that was known. A post
    /// filled at pass k depends on no post further than k posts from it, which is what lets
    /// a window of a grid be filled as the whole grid fills it.
    pub passes: Vec<u32>,
}

/// `fill_voids`, saying which pass filled each post.
pub(crate) fn fill_voids_in_passes(
    width: usize,
    height: usize,
    posts: Vec<Option<f32>>,
) -> Option<Filled> {
    let voids = posts.iter().filter(|p| p.is_none()).count();
    if voids == posts.len() {
        return None;
    }
    let mut known = posts;
    let mut passes = vec![0u32; known.len()];
    let mut remaining = voids;
    let mut pass = 0;
    while remaining > 0 {
        pass += 1;
        let snapshot = known.clone();
        for row in 0..height {
            for col in 0..width {
                if snapshot[row * width + col].is_some() {
                    continue;
                }
                let (mut sum, mut n) = (0.0f64, 0usize);
                for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (r, c) = (row as i64 + dr, col as i64 + dc);
                        if (dr, dc) != (0, 0)
                            && r >= 0
                            && c >= 0
                            && (r as usize) < height
                            && (c as usize) < width
                        {
                            if let Some(h) = snapshot[r as usize * width + c as usize] {
                                sum += h as f64;
                                n += 1;
                            }
                        }
                    }
                }
                if n > 0 {
                    known[row * width + col] = Some((sum / n as f64) as f32);
                    passes[row * width + col] = pass;
                    remaining -= 1;
                }
            }
        }
    }
    Some(Filled {
        heights_m: known.into_iter().map(|h| h.unwrap_or(0.0)).collect(),
        voids,
        passes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_void_is_filled_from_its_neighbours() {
        let posts = vec![
            Some(1.0),
            Some(1.0),
            Some(1.0),
            Some(1.0),
            None,
            Some(3.0),
            Some(1.0),
            Some(1.0),
            Some(1.0),
        ];
        let (filled, count) = fill_voids(3, 3, posts).expect("fills");
        assert_eq!(count, 1);
        assert!((filled[4] - 10.0 / 8.0).abs() < 1e-6);
        assert!(fill_voids(2, 1, vec![None, None]).is_none());
    }
}

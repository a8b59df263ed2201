//! Elevation sources into heightfields.

mod datum;
mod dted;
mod exr_grid;
mod gdal_io;
pub(crate) mod geoid;
mod hgt;
mod imagery;
mod raster;

use std::path::{Path, PathBuf};

pub use datum::raster_operation_to_wgs84;
pub use dted::read_dted;
pub use exr_grid::{read_exr_elevation, GridGeoreference};
pub use geoid::GeoidGrid;
pub use hgt::read_hgt;
pub use imagery::{
    mosaic, paste_uncovered, place_on_grid, resample_imagery, union_grid, ImagerySource,
    MAX_TEXELS_PER_SIDE, MAX_WHOLE_TEXELS_PER_SIDE,
};
pub use raster::read_geotiff_elevation;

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
    /// Latitude of row 0.
    pub north_lat_deg: f64,
    /// Longitude of column 0.
    pub west_lon_deg: f64,
    /// Spacing between rows.
    pub lat_spacing_deg: f64,
    /// Spacing between columns.
    pub lon_spacing_deg: f64,
    /// Vertical datum of the heights.
    pub datum: VerticalDatum,
    /// How many posts were voids, filled by interpolation.
    pub voids_filled: usize,
    /// Latitude and longitude of every post, degrees, row-major, when the grid is not regular
    /// in latitude and longitude (a projected CRS); the spacing fields are then unused.
    pub positions_deg: Option<Vec<[f64; 2]>>,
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
                self.north_lat_deg - row as f64 * self.lat_spacing_deg,
                self.west_lon_deg + col as f64 * self.lon_spacing_deg,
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
    /// posts on a latitude-longitude grid, the nearest post's on a projected one; None outside.
    pub fn height_at(&self, lat_deg: f64, lon_deg: f64) -> Option<f64> {
        match &self.positions_deg {
            None => {
                let row = (self.north_lat_deg - lat_deg) / self.lat_spacing_deg;
                let col = (lon_deg - self.west_lon_deg) / self.lon_spacing_deg;
                if !(0.0..=(self.height - 1) as f64).contains(&row)
                    || !(0.0..=(self.width - 1) as f64).contains(&col)
                {
                    return None;
                }
                let (r0, c0) = (
                    (row.floor() as usize).min(self.height - 2),
                    (col.floor() as usize).min(self.width - 2),
                );
                let (fr, fc) = (row - r0 as f64, col - c0 as f64);
                let h = |r: usize, c: usize| self.at(r, c) as f64;
                Some(
                    (h(r0, c0) * (1.0 - fc) + h(r0, c0 + 1) * fc) * (1.0 - fr)
                        + (h(r0 + 1, c0) * (1.0 - fc) + h(r0 + 1, c0 + 1) * fc) * fr,
                )
            }
            Some(positions) => {
                let spacing = {
                    let [a, b] = [positions[0], positions[1]];
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                };
                let (i, d) = positions
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        (
                            i,
                            ((p[0] - lat_deg).powi(2)
                                + ((p[1] - lon_deg) * lat_deg.to_radians().cos()).powi(2))
                            .sqrt(),
                        )
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1))?;
                (d <= 1.5 * spacing).then(|| self.heights_m[i] as f64)
            }
        }
    }

    /// The sub-grid of `rows` x `cols` posts from (row0, col0).
    pub fn crop(&self, row0: usize, col0: usize, rows: usize, cols: usize) -> Option<Heightfield> {
        if row0 + rows > self.height || col0 + cols > self.width || rows < 2 || cols < 2 {
            return None;
        }
        let posts: Vec<(usize, usize)> = (row0..row0 + rows)
            .flat_map(|r| (col0..col0 + cols).map(move |c| (r, c)))
            .collect();
        let heights_m = posts.iter().map(|(r, c)| self.at(*r, *c)).collect();
        let positions_deg = self
            .positions_deg
            .as_ref()
            .map(|p| posts.iter().map(|(r, c)| p[r * self.width + c]).collect());
        Some(Heightfield {
            width: cols,
            height: rows,
            heights_m,
            positions_deg,
            north_lat_deg: self.north_lat_deg - row0 as f64 * self.lat_spacing_deg,
            west_lon_deg: self.west_lon_deg + col0 as f64 * self.lon_spacing_deg,
            ..self.clone()
        })
    }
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
    let voids = posts.iter().filter(|p| p.is_none()).count();
    if voids == posts.len() {
        return None;
    }
    let mut known = posts;
    let mut remaining = voids;
    while remaining > 0 {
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
                    remaining -= 1;
                }
            }
        }
    }
    Some((known.into_iter().map(|h| h.unwrap_or(0.0)).collect(), voids))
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

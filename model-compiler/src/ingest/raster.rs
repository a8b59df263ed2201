//! Elevation rasters in any format GDAL reads (GeoTIFF first), in any CRS PROJ knows, read
//! whole or by window.
//!
//! Posts are pixel centres (GDAL's geotransform gives pixel corners, so centre = corner + half a
//! pixel). Every post goes to WGS-84 latitude and longitude through GDAL's coordinate
//! transformation with PROJ's best available operation and ballpark operations refused; the
//! heights keep the datum the manifest states.
//!
//! A window is read with a margin, and its voids filled as the whole raster fills them: a void
//! filled at pass k of `fill_voids` depends on no post further than k from it, so a window
//! whose every void lies at least its pass from each edge the margin cuts is exact; one that
//! is not is read again with the margin grown by the shortfall (twice the margin where a
//! window holds no known post at all), up to the whole raster.

use std::cell::Cell;
use std::path::{Path, PathBuf};

use gdal::spatial_ref::CoordTransform;
use gdal::{Dataset, GeoTransform};

use super::gdal_io::{gdal_error, open_north_up, wgs84_transform, CrsFrom};
use super::{fill_voids_in_passes, Heightfield, IngestError, VerticalDatum};

/// The margin a window is first read with, posts on each side.
const FIRST_MARGIN_POSTS: usize = 16;

/// A georeferenced elevation raster, open for reading by window.
pub struct RasterElevation {
    path: PathBuf,
    dataset: Dataset,
    geotransform: GeoTransform,
    to_wgs84: CoordTransform,
    from_wgs84: CoordTransform,
    nodata: Option<f64>,
    datum: VerticalDatum,
    /// The raster's pixels [across, down].
    file_posts: [usize; 2],
    /// The grid the world reads (the manifest's crop, or the raster): its first post in the
    /// raster (row, column) and its posts [across, down].
    grid_first: [usize; 2],
    grid_posts: [usize; 2],
    /// The grid's first post (latitude, longitude) and the angle to its second.
    grid_corner_deg: [f64; 2],
    spacing_deg: f64,
    posts_read: Cell<usize>,
}

/// Read band 1 of a georeferenced raster whole as heights in `datum`; nodata posts are voids.
pub fn read_geotiff_elevation(
    path: &Path,
    datum: VerticalDatum,
) -> Result<Heightfield, IngestError> {
    let raster = RasterElevation::open(path, datum)?;
    let [width, height] = raster.grid_posts;
    raster.window([0, 0, height, width])
}

impl RasterElevation {
    /// Open band 1 of the raster at `path`, its heights in `datum`, reading no pixel.
    pub fn open(path: &Path, datum: VerticalDatum) -> Result<Self, IngestError> {
        let raster = open_north_up(path, CrsFrom::Raster)?;
        let to_wgs84 = wgs84_transform(path, &raster.srs, true)?;
        let from_wgs84 = wgs84_transform(path, &raster.srs, false)?;
        let (dataset, geotransform) = (raster.dataset, raster.geotransform);
        let nodata = dataset
            .rasterband(1)
            .map_err(|e| gdal_error(path, "no band 1", e))?
            .no_data_value();
        let (width, height) = dataset.raster_size();
        if width < 2 || height < 2 {
            return Err(IngestError::format(
                path,
                format!("{width}x{height} posts: at least 2x2 are needed"),
            ));
        }
        let mut raster = Self {
            path: path.to_path_buf(),
            dataset,
            geotransform,
            to_wgs84,
            from_wgs84,
            nodata,
            datum,
            file_posts: [width, height],
            grid_first: [0, 0],
            grid_posts: [width, height],
            grid_corner_deg: [0.0; 2],
            spacing_deg: 0.0,
            posts_read: Cell::new(0),
        };
        raster.place_grid()?;
        Ok(raster)
    }

    /// Read only the `rows` x `cols` posts from raster post (row, col) from now on: the
    /// manifest's crop.
    pub fn crop(&mut self, [row, col, rows, cols]: [usize; 4]) -> Result<(), IngestError> {
        let [width, height] = self.file_posts;
        if row + rows > height || col + cols > width || rows < 2 || cols < 2 {
            return Err(IngestError::format(
                &self.path,
                format!(
                    "crop {:?} does not fit the {height}x{width} grid",
                    [row, col, rows, cols]
                ),
            ));
        }
        self.grid_first = [row, col];
        self.grid_posts = [cols, rows];
        self.place_grid()
    }

    fn place_grid(&mut self) -> Result<(), IngestError> {
        let corner = self.positions_deg([0, 0, 1, 2])?;
        let [a, b] = [corner[0], corner[1]];
        self.grid_corner_deg = a;
        self.spacing_deg = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        Ok(())
    }

    /// The grid's posts [across, down].
    pub fn grid_posts(&self) -> [usize; 2] {
        self.grid_posts
    }

    /// The datum its heights are in.
    pub fn datum(&self) -> VerticalDatum {
        self.datum
    }

    /// How many of the raster's posts have been read, margins and rereads included.
    pub fn posts_read(&self) -> usize {
        self.posts_read.get()
    }

    /// The latitude and longitude of the grid's posts in `[row0, col0, rows, cols]`,
    /// row-major.
    fn positions_deg(
        &self,
        [row0, col0, rows, cols]: [usize; 4],
    ) -> Result<Vec<[f64; 2]>, IngestError> {
        let gt = self.geotransform;
        let [first_row, first_col] = self.grid_first;
        let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = (row0..row0 + rows)
            .flat_map(|r| (col0..col0 + cols).map(move |c| (r, c)))
            .map(|(r, c)| {
                (
                    gt[0] + ((first_col + c) as f64 + 0.5) * gt[1],
                    gt[3] + ((first_row + r) as f64 + 0.5) * gt[5],
                )
            })
            .unzip();
        let mut zs = vec![0.0; xs.len()];
        self.to_wgs84
            .transform_coords(&mut xs, &mut ys, &mut zs)
            .map_err(|e| {
                gdal_error(
                    &self.path,
                    "PROJ could not transform its posts to WGS-84",
                    e,
                )
            })?;
        Ok(xs.iter().zip(&ys).map(|(lon, lat)| [*lat, *lon]).collect())
    }

    /// Where (`lat_deg`, `lon_deg`) falls on the grid: fractional (row, column), outside
    /// 0..posts where it lies outside.
    pub fn post_of(&self, lat_deg: f64, lon_deg: f64) -> Result<[f64; 2], IngestError> {
        let (mut xs, mut ys, mut zs) = (vec![lon_deg], vec![lat_deg], vec![0.0]);
        self.from_wgs84
            .transform_coords(&mut xs, &mut ys, &mut zs)
            .map_err(|e| gdal_error(&self.path, "PROJ could not place a point on it", e))?;
        let gt = self.geotransform;
        Ok([
            (ys[0] - gt[3]) / gt[5] - 0.5 - self.grid_first[0] as f64,
            (xs[0] - gt[0]) / gt[1] - 0.5 - self.grid_first[1] as f64,
        ])
    }

    /// Band 1 over the raster's pixels from (top, left), `rows` x `cols`; None at nodata.
    fn read_posts(
        &self,
        [top, left, rows, cols]: [usize; 4],
    ) -> Result<Vec<Option<f32>>, IngestError> {
        let values = self
            .dataset
            .rasterband(1)
            .and_then(|band| {
                band.read_as::<f64>(
                    (left as isize, top as isize),
                    (cols, rows),
                    (cols, rows),
                    None,
                )
            })
            .map_err(|e| gdal_error(&self.path, "cannot read band 1", e))?
            .into_shape_and_vec()
            .1;
        self.posts_read.set(self.posts_read.get() + values.len());
        Ok(values
            .iter()
            .map(|v| (v.is_finite() && Some(*v) != self.nodata).then_some(*v as f32))
            .collect())
    }

    fn check_window(&self, [row0, col0, rows, cols]: [usize; 4]) -> Result<(), IngestError> {
        let [width, height] = self.grid_posts;
        if rows == 0 || cols == 0 || row0 + rows > height || col0 + cols > width {
            return Err(IngestError::format(
                &self.path,
                format!(
                    "posts {:?} lie outside its {height}x{width} grid",
                    [row0, col0, rows, cols]
                ),
            ));
        }
        Ok(())
    }

    /// The latitude and longitude of the grid's posts `[row0, col0, rows, cols]`, row-major,
    /// from the georeference alone (no pixel is read).
    pub fn window_positions_deg(&self, window: [usize; 4]) -> Result<Vec<[f64; 2]>, IngestError> {
        self.check_window(window)?;
        self.positions_deg(window)
    }

    /// How many posts of the grid's `[row0, col0, rows, cols]` are voids.
    pub fn void_count(&self, window: [usize; 4]) -> Result<usize, IngestError> {
        self.check_window(window)?;
        let [row0, col0, rows, cols] = window;
        let [first_row, first_col] = self.grid_first;
        let posts = self.read_posts([first_row + row0, first_col + col0, rows, cols])?;
        Ok(posts.iter().filter(|p| p.is_none()).count())
    }

    /// The grid's `rows` x `cols` posts from (row0, col0), its voids filled as the whole
    /// raster fills them: a window of the grid (`Heightfield::first_post`), its
    /// `voids_filled` those inside it.
    pub fn window(&self, window: [usize; 4]) -> Result<Heightfield, IngestError> {
        self.check_window(window)?;
        let [row0, col0, rows, cols] = window;
        let [file_width, file_height] = self.file_posts;
        let (top0, left0) = (self.grid_first[0] + row0, self.grid_first[1] + col0);
        let mut margin = FIRST_MARGIN_POSTS;
        let (filled, [top, left, _, read_cols]) = loop {
            let (top, left) = (top0.saturating_sub(margin), left0.saturating_sub(margin));
            let (bottom, right) = (
                (top0 + rows + margin).min(file_height),
                (left0 + cols + margin).min(file_width),
            );
            let whole = top == 0 && left == 0 && bottom == file_height && right == file_width;
            let read = [top, left, bottom - top, right - left];
            let posts = self.read_posts(read)?;
            let Some(filled) = fill_voids_in_passes(read[3], read[2], posts) else {
                if whole {
                    return Err(IngestError::format(&self.path, "every post is nodata"));
                }
                margin *= 2;
                continue;
            };
            // The pass that fills a void is its distance (in posts, diagonals counting one)
            // to the nearest known post of what was read. It is the whole raster's when no
            // edge the margin cut is nearer; otherwise the margin grows by the shortfall,
            // after which it is (more posts read can only bring a known post nearer).
            let mut shortfall = 0;
            for r in top0..top0 + rows {
                for c in left0..left0 + cols {
                    let k = filled.passes[(r - top) * read[3] + (c - left)] as usize;
                    if k == 0 {
                        continue;
                    }
                    let cut = [
                        (top > 0).then(|| r - top),
                        (bottom < file_height).then(|| bottom - 1 - r),
                        (left > 0).then(|| c - left),
                        (right < file_width).then(|| right - 1 - c),
                    ];
                    if let Some(nearest) = cut.into_iter().flatten().min() {
                        shortfall = shortfall.max(k.saturating_sub(nearest));
                    }
                }
            }
            if shortfall == 0 || whole {
                break (filled, read);
            }
            margin += shortfall;
        };
        let inner = |r: usize, c: usize| (top0 - top + r) * read_cols + (left0 - left + c);
        let heights_m = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (r, c)))
            .map(|(r, c)| filled.heights_m[inner(r, c)])
            .collect();
        let voids_filled = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (r, c)))
            .filter(|&(r, c)| filled.passes[inner(r, c)] > 0)
            .count();
        let [lat, lon] = self.grid_corner_deg;
        Ok(Heightfield {
            width: cols,
            height: rows,
            heights_m,
            north_lat_deg: lat,
            west_lon_deg: lon,
            lat_spacing_deg: self.spacing_deg,
            lon_spacing_deg: 0.0,
            datum: self.datum,
            voids_filled,
            positions_deg: Some(self.positions_deg(window)?),
            first_post: [row0, col0],
            grid_posts: self.grid_posts,
        })
    }
}

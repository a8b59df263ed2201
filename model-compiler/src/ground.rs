//! The elevation posts a build reads, in WGS-84 ellipsoidal heights: the whole grid, or for a
//! tile job on the origin's lattice only the windows its own terrain tiles, map-index chunks
//! and objects need (the grid's border, the terrain's extent there, takes its georeference
//! alone). Every window is placed and filled as the whole grid is (`Heightfield::first_post`,
//! `RasterElevation::window`), so what a job computes from its windows is what the whole build
//! computes there.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use vanspr_geodesy::{Geodetic, LocalTangentFrame};

use crate::ingest::{outside_the_grid, ElevationGrid, GeoidGrid, Heightfield, WholeGrid};
use crate::BuildError;

/// Posts around a point its height is read from: bilinear interpolation takes the posts on
/// either side; a projected grid's nearest post may lie 1.5 spacings away, in latitude and
/// cos-latitude-shrunk longitude.
fn reach_posts(field_is_projected: bool, lat_deg: f64) -> usize {
    match field_is_projected {
        false => 2,
        true => 2 + (1.5 / lat_deg.to_radians().cos().max(0.05)).ceil() as usize,
    }
}

/// The posts of one build.
pub struct Ground {
    path: PathBuf,
    projected: bool,
    reading: Reading,
}

enum Reading {
    /// The whole grid, read once (and, for a raster, the raster, which places points on it).
    Whole(WholeGrid),
    /// Windows of `grid` read when asked for, each converted with the geoid of the source's
    /// datum.
    Windows {
        grid: ElevationGrid,
        geoid: Option<GeoidGrid>,
    },
}

impl Ground {
    /// The whole grid (the source at `path`), its field already ellipsoidal.
    pub fn whole(path: &Path, whole: WholeGrid) -> Self {
        Self {
            path: path.to_path_buf(),
            projected: whole.field.positions_deg.is_some(),
            reading: Reading::Whole(whole),
        }
    }

    /// `grid` (the source at `path`) read by window, with `geoid` for a geoid datum.
    pub fn windows(path: &Path, grid: ElevationGrid, geoid: Option<GeoidGrid>) -> Self {
        Self {
            path: path.to_path_buf(),
            projected: matches!(grid, ElevationGrid::Raster(_)),
            reading: Reading::Windows { grid, geoid },
        }
    }

    /// The grid's posts [across, down].
    pub fn grid_posts(&self) -> [usize; 2] {
        match &self.reading {
            Reading::Whole(whole) => [whole.field.width, whole.field.height],
            Reading::Windows { grid, .. } => grid.grid_posts(),
        }
    }

    /// The grid read by window (rather than whole).
    pub fn by_window(&self) -> bool {
        matches!(self.reading, Reading::Windows { .. })
    }

    /// How many of the source's posts were read.
    pub fn posts_read(&self) -> usize {
        match &self.reading {
            Reading::Whole(whole) => whole.posts_read,
            Reading::Windows { grid, .. } => grid.posts_read(),
        }
    }

    /// Where (`lat_deg`, `lon_deg`) falls on the grid: fractional (row, column).
    fn post_of(&self, lat_deg: f64, lon_deg: f64) -> Result<[f64; 2], BuildError> {
        Ok(match &self.reading {
            Reading::Whole(whole) => whole.post_of(lat_deg, lon_deg)?,
            Reading::Windows { grid, .. } => grid.post_of(lat_deg, lon_deg)?,
        })
    }

    /// The posts `[row0, col0, rows, cols]` of the grid, as a window of it.
    pub fn window(&self, window: [usize; 4]) -> Result<Cow<'_, Heightfield>, BuildError> {
        let [row0, col0, rows, cols] = window;
        match &self.reading {
            Reading::Whole(WholeGrid { field, .. })
                if [row0, col0, rows, cols] == [0, 0, field.height, field.width] =>
            {
                Ok(Cow::Borrowed(field))
            }
            Reading::Whole(WholeGrid { field, .. }) => field
                .window(row0, col0, rows, cols)
                .map(Cow::Owned)
                .ok_or_else(|| outside_the_grid(&self.path, window, field.grid_posts).into()),
            Reading::Windows { grid, geoid } => {
                let mut field = grid.window(&self.path, window)?;
                if let Some(geoid) = geoid {
                    field.to_ellipsoidal(geoid);
                }
                Ok(Cow::Owned(field))
            }
        }
    }

    /// The posts within `reach` of the grid's fractional posts `[row, col]` from `first` to
    /// `last` (the corners of a box), clamped to the grid; None where none is left.
    fn posts_around(&self, first: [f64; 2], last: [f64; 2], reach: usize) -> Option<[usize; 4]> {
        let [width, height] = self.grid_posts();
        let span = |a: f64, b: f64, n: usize| {
            let low = (a.min(b).floor() - reach as f64).max(0.0);
            let high = (a.max(b).ceil() + reach as f64).min((n - 1) as f64);
            (low <= high && high.is_finite())
                .then(|| (low as usize, high as usize - low as usize + 1))
        };
        let (row0, rows) = span(first[0], last[0], height)?;
        let (col0, cols) = span(first[1], last[1], width)?;
        Some([row0, col0, rows, cols])
    }

    /// The terrain height at a latitude and longitude, as `Heightfield::height_at` gives it
    /// over the whole grid; None outside it.
    pub fn height_at(&self, lat_deg: f64, lon_deg: f64) -> Result<Option<f64>, BuildError> {
        match &self.reading {
            Reading::Whole(whole) => Ok(whole.field.height_at(lat_deg, lon_deg)),
            Reading::Windows { .. } => {
                let at = self.post_of(lat_deg, lon_deg)?;
                let reach = reach_posts(self.projected, lat_deg);
                match self.posts_around(at, at, reach) {
                    Some(window) => Ok(self.window(window)?.height_at(lat_deg, lon_deg)),
                    None => Ok(None),
                }
            }
        }
    }

    /// The posts under the box `[south, west, north, east]` metres of `frame` (at its
    /// origin's height), and the reach of a height read there: the whole grid, or a window.
    pub fn under_box(
        &self,
        frame: &LocalTangentFrame,
        box_ne_m: [f64; 4],
    ) -> Result<Cow<'_, Heightfield>, BuildError> {
        if let Reading::Whole(whole) = &self.reading {
            return Ok(Cow::Borrowed(&whole.field));
        }
        let [south, west, north, east] = box_ne_m;
        // The box's edges are curves on the grid: sampled densely enough that the bow between
        // samples stays far inside the reach.
        const SAMPLES: usize = 32;
        let (mut low, mut high) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for k in 0..=SAMPLES {
            let t = k as f64 / SAMPLES as f64;
            for (n, e) in [
                (south + t * (north - south), west),
                (south + t * (north - south), east),
                (south, west + t * (east - west)),
                (north, west + t * (east - west)),
            ] {
                let p = frame.geodetic_of(&nalgebra::Vector3::new(n, e, 0.0));
                let at = self.post_of(p.lat_deg(), p.lon_deg())?;
                for i in 0..2 {
                    low[i] = low[i].min(at[i]);
                    high[i] = high[i].max(at[i]);
                }
            }
        }
        let centre = frame.geodetic_of(&nalgebra::Vector3::new(
            (south + north) / 2.0,
            (west + east) / 2.0,
            0.0,
        ));
        let reach = reach_posts(self.projected, centre.lat_deg()) + 1;
        match self.posts_around(low, high, reach) {
            Some(window) => self.window(window),
            // The box lies off the grid: one post, whose heights answer None there.
            None => self.window([0, 0, 1, 1]),
        }
    }

    /// The WGS-84 position and height of the grid's middle post (row height / 2, column
    /// width / 2): the default origin.
    pub fn middle_post(&self) -> Result<Geodetic, BuildError> {
        let [width, height] = self.grid_posts();
        let post = self.window([height / 2, width / 2, 1, 1])?;
        let (lat, lon) = post.post_position_deg(0, 0);
        Ok(Geodetic::from_degrees(lat, lon, post.at(0, 0) as f64))
    }

    /// The grid's post nearest (`lat_deg`, `lon_deg`): (row, column), outside the grid where
    /// the point is.
    pub fn nearest_post(&self, lat_deg: f64, lon_deg: f64) -> Result<[i64; 2], BuildError> {
        let [row, col] = self.post_of(lat_deg, lon_deg)?;
        Ok([row.round() as i64, col.round() as i64])
    }

    /// The box [min north, min east, max north, max east] metres in `frame` of the grid's
    /// border posts at the frame origin's height: the terrain's extent, from the posts'
    /// positions alone (no height is read, so a job's cost does not grow with the grid's
    /// border).
    pub fn border_extent_ne_m(&self, frame: &LocalTangentFrame) -> Result<[f64; 4], BuildError> {
        let [width, height] = self.grid_posts();
        let h_m = frame.origin().h_m;
        let mut extent = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for strip in [
            [0, 0, 1, width],
            [height - 1, 0, 1, width],
            [0, 0, height, 1],
            [0, width - 1, height, 1],
        ] {
            let positions = match &self.reading {
                Reading::Whole(whole) => whole
                    .field
                    .positions_in(strip)
                    .ok_or_else(|| outside_the_grid(&self.path, strip, [width, height]))?,
                Reading::Windows { grid, .. } => grid.positions_deg(&self.path, strip)?,
            };
            for [lat, lon] in positions {
                let p = frame.ned_of(&Geodetic::from_degrees(lat, lon, h_m));
                extent = [
                    extent[0].min(p.x),
                    extent[1].min(p.y),
                    extent[2].max(p.x),
                    extent[3].max(p.y),
                ];
            }
        }
        Ok(extent)
    }

    /// How many of the grid's posts `[row0, col0, rows, cols]` were voids, for a raster
    /// read by window (a grid read whole counts its voids once, `whole_voids`: zero here).
    pub fn void_count(&self, window: [usize; 4]) -> Result<usize, BuildError> {
        match &self.reading {
            Reading::Windows { grid, .. } => Ok(grid.void_count(window)?.unwrap_or(0)),
            Reading::Whole(_) => Ok(0),
        }
    }

    /// The voids the whole grid's reading filled: over the file for a source read whole,
    /// over the grid for a raster read whole; None for a raster read by window.
    pub fn whole_voids(&self) -> Option<usize> {
        match &self.reading {
            Reading::Whole(whole) => Some(whole.field.voids_filled),
            Reading::Windows { grid, .. } => grid.held_voids(),
        }
    }
}

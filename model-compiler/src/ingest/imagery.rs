//! Orthoimagery onto the package's local north/east grid: grayscale, with a coverage mask.
//!
//! For each output texel the centre's position (local north/east at the origin's tangent
//! plane) goes to WGS-84 and then to the image's CRS through GDAL and PROJ (ballpark refused),
//! and the image is sampled bilinearly between pixel centres. Colour becomes luma (Rec. 601:
//! 0.299 R + 0.587 G + 0.114 B); a texel any of whose four source pixels is nodata or outside
//! the image is uncovered. The package cuts each layer into tiles with their own pyramids
//! (`vanspr_world::imagery`).

use std::path::Path;

use vanspr_geodesy::LocalTangentFrame;
use vanspr_world::imagery::Raster;
use vanspr_world::metadata::DatumOperation;

use super::datum::operation_of;

use super::gdal_io::{gdal_error, open_north_up, wgs84_transform, CrsFrom};
use super::IngestError;

/// The largest image a layer takes, texels a side (64 tiles of the largest side, 131 km at
/// 1 m: a corridor flight's map; the tile count is checked when the layer is tiled).
pub const MAX_TEXELS_PER_SIDE: usize = 131_072;
/// The largest layer a whole build resamples at once, texels a side: the resampler holds
/// about 34 bytes a texel, so 32,768 x 32,768 takes 35 GB. A larger layer is built as tile
/// jobs, each resampling its own tiles.
pub const MAX_WHOLE_TEXELS_PER_SIDE: usize = 32_768;

/// The image's Rec. 601 luma (band 1 alone when it has fewer than three), None at nodata, over
/// the pixel window at `(x0, y0)` of `(w, h)`, row-major.
fn read_luma(
    path: &Path,
    dataset: &gdal::Dataset,
    (x0, y0): (usize, usize),
    (w, h): (usize, usize),
) -> Result<Vec<Option<f64>>, IngestError> {
    let bands = dataset.raster_count();
    let read = |b: usize, what: &str| -> Result<Vec<f64>, IngestError> {
        Ok(dataset
            .rasterband(b)
            .and_then(|band| band.read_as::<f64>((x0 as isize, y0 as isize), (w, h), (w, h), None))
            .map_err(|e| gdal_error(path, what, e))?
            .into_shape_and_vec()
            .1)
    };
    let nodata = dataset
        .rasterband(1)
        .map_err(|e| gdal_error(path, "no band 1", e))?
        .no_data_value();
    let first = read(1, "cannot read band 1")?;
    Ok(if bands >= 3 {
        let rgb = [
            first,
            read(2, "cannot read a colour band")?,
            read(3, "cannot read a colour band")?,
        ];
        (0..w * h)
            .map(|i| {
                (Some(rgb[0][i]) != nodata)
                    .then(|| 0.299 * rgb[0][i] + 0.587 * rgb[1][i] + 0.114 * rgb[2][i])
            })
            .collect()
    } else {
        first
            .iter()
            .map(|v| (Some(*v) != nodata && v.is_finite()).then_some(*v))
            .collect()
    })
}

/// Resample the image at `path` (in `crs` when it carries none) onto texels of `gsd_m` over
/// the part of the local north/east box `extent_ne_m` [min north, min east, max north, max
/// east] of `frame` that the image covers. Returns the level and the box it covers, on the
/// texel grid anchored at the extent's north-west corner (so every source of one texel size
/// lands on one grid, and sources mosaic texel for texel), and the operation its coordinates
/// took to WGS-84.
pub fn resample_imagery(
    path: &Path,
    crs: Option<&str>,
    frame: &LocalTangentFrame,
    extent_ne_m: [f64; 4],
    gsd_m: f64,
) -> Result<(Raster, [f64; 4], DatumOperation), IngestError> {
    let source = ImagerySource::open(path, crs, frame, extent_ne_m, gsd_m)?;
    let [width, height] = source.size;
    if width > MAX_WHOLE_TEXELS_PER_SIDE || height > MAX_WHOLE_TEXELS_PER_SIDE {
        return Err(IngestError::format(path, format!("{width}x{height} texels at {gsd_m} m: more than the {MAX_WHOLE_TEXELS_PER_SIDE} a side a whole build resamples at once; build the world as tile jobs (vworld build --tiles), or choose a larger gsd_m")));
    }
    let image = source.resample(frame, 0..height, 0..width)?;
    if image.coverage.iter().all(|c| *c == 0) {
        return Err(IngestError::format(
            path,
            "the image does not overlap the terrain",
        ));
    }
    Ok((image, source.covered_ne_m, source.operation))
}

/// An image opened for resampling onto the local grid: the box of texels it can cover, and
/// any box of them resampled on demand, reading only the pixels those texels need, so a tile
/// job reads its own window of a source, and its texels are those the whole image gives.
pub struct ImagerySource {
    path: std::path::PathBuf,
    raster: super::gdal_io::GeoRaster,
    to_image: gdal::spatial_ref::CoordTransform,
    gsd_m: f64,
    /// The box it covers [min north, min east, max north, max east], on the grid anchored at
    /// the extent's north-west corner.
    pub covered_ne_m: [f64; 4],
    /// That box's texels [across, down].
    pub size: [usize; 2],
    /// The operation its coordinates take to WGS-84.
    pub operation: DatumOperation,
}

impl ImagerySource {
    /// Open the image at `path` (in `crs` when it carries none) for texels of `gsd_m` over the
    /// part of `extent_ne_m` of `frame` it covers; refused, naming it, where that is more than
    /// [`MAX_TEXELS_PER_SIDE`] a side or nothing.
    pub fn open(
        path: &Path,
        crs: Option<&str>,
        frame: &LocalTangentFrame,
        extent_ne_m: [f64; 4],
        gsd_m: f64,
    ) -> Result<Self, IngestError> {
        let raster = open_north_up(path, CrsFrom::RasterOrManifest(crs))?;
        let to_image = wgs84_transform(path, &raster.srs, false)?;
        let to_wgs84 = wgs84_transform(path, &raster.srs, true)?;
        let covered_ne_m = clip_to_footprint(
            path,
            frame,
            &to_wgs84,
            &raster.geotransform,
            raster.dataset.raster_size(),
            extent_ne_m,
            gsd_m,
        )?;
        let [n0, e0, n1, e1] = covered_ne_m;
        let width = ((e1 - e0) / gsd_m).round().max(1.0) as usize;
        let height = ((n1 - n0) / gsd_m).round().max(1.0) as usize;
        if width > MAX_TEXELS_PER_SIDE || height > MAX_TEXELS_PER_SIDE {
            return Err(IngestError::format(path, format!("{width}x{height} texels at {gsd_m} m: more than {MAX_TEXELS_PER_SIDE} a side; choose a larger gsd_m")));
        }
        let operation = operation_of(&raster, &to_wgs84);
        Ok(Self {
            path: path.to_path_buf(),
            raster,
            to_image,
            gsd_m,
            covered_ne_m,
            size: [width, height],
            operation,
        })
    }

    /// Texels `rows` x `columns` of its box (row 0 north) resampled: each texel centre taken
    /// into the image (bilinear between pixel centres), uncovered where any of its four pixels
    /// is nodata or outside the image.
    pub fn resample(
        &self,
        frame: &LocalTangentFrame,
        rows: std::ops::Range<usize>,
        columns: std::ops::Range<usize>,
    ) -> Result<Raster, IngestError> {
        let path = self.path.as_path();
        let (dataset, gt) = (&self.raster.dataset, self.raster.geotransform);
        let (iw, ih) = dataset.raster_size();
        let [_, e0, n1, _] = self.covered_ne_m;
        let (width, height) = (columns.len(), rows.len());
        let (xs, ys) = image_coordinates(
            path,
            frame,
            &self.to_image,
            [n1, e0],
            self.gsd_m,
            self.size,
            rows,
            columns,
        )?;
        let pixel = |x: f64, y: f64| ((x - gt[0]) / gt[1] - 0.5, (y - gt[3]) / gt[5] - 0.5);
        // The pixels the texels' bilinear samples need, and only those.
        let (mut c_lo, mut r_lo, mut c_hi, mut r_hi) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for (x, y) in xs.iter().zip(&ys) {
            let (px, py) = pixel(*x, *y);
            (c_lo, c_hi, r_lo, r_hi) = (c_lo.min(px), c_hi.max(px), r_lo.min(py), r_hi.max(py));
        }
        let clamp = |v: f64, n: usize| v.clamp(0.0, n.saturating_sub(1) as f64) as usize;
        let (wx0, wy0) = (clamp(c_lo.floor(), iw), clamp(r_lo.floor(), ih));
        let (wx1, wy1) = (clamp(c_hi.floor() + 1.0, iw), clamp(r_hi.floor() + 1.0, ih));
        let (ww, wh) = (wx1 - wx0 + 1, wy1 - wy0 + 1);
        let luma = if xs.is_empty() || c_lo > c_hi {
            Vec::new()
        } else {
            read_luma(path, dataset, (wx0, wy0), (ww, wh))?
        };
        let sample = |x: f64, y: f64| -> Option<f64> {
            let (px, py) = pixel(x, y);
            let (c0, r0) = (px.floor(), py.floor());
            if !(c0.is_finite() && r0.is_finite())
                || c0 < 0.0
                || r0 < 0.0
                || c0 + 1.0 >= iw as f64
                || r0 + 1.0 >= ih as f64
            {
                return None;
            }
            let (c0, r0, fx, fy) = (c0 as usize, r0 as usize, px - c0, py - r0);
            let at = |r: usize, c: usize| luma[(r - wy0) * ww + (c - wx0)];
            let (a, b, c, d) = (
                at(r0, c0)?,
                at(r0, c0 + 1)?,
                at(r0 + 1, c0)?,
                at(r0 + 1, c0 + 1)?,
            );
            Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
        };
        let samples: Vec<Option<f64>> = xs.iter().zip(&ys).map(|(x, y)| sample(*x, *y)).collect();
        Ok(Raster {
            width,
            height,
            gray: samples
                .iter()
                .map(|s| s.map_or(0, |v| v.round().clamp(0.0, 255.0) as u8))
                .collect(),
            coverage: samples
                .iter()
                .map(|s| if s.is_some() { 255 } else { 0 })
                .collect(),
        })
    }
}

/// The union of boxes [min north, min east, max north, max east] on one texel grid of
/// `gsd_m`, as `grow` places it (`crate::lattice::LayerGrid::grow`), and its texels [across,
/// down]; its size instead where it is wider than `max_side` texels.
pub fn union_grid(
    boxes: &[[f64; 4]],
    gsd_m: f64,
    max_side: usize,
    grow: &dyn Fn([f64; 4]) -> [f64; 4],
) -> Result<([f64; 4], [usize; 2]), (usize, usize)> {
    let union = boxes.iter().fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |u, b| {
            [
                u[0].min(b[0]),
                u[1].min(b[1]),
                u[2].max(b[2]),
                u[3].max(b[3]),
            ]
        },
    );
    let union = grow(union);
    let width = ((union[3] - union[1]) / gsd_m).round().max(1.0) as usize;
    let height = ((union[2] - union[0]) / gsd_m).round().max(1.0) as usize;
    if width > max_side || height > max_side {
        return Err((width, height));
    }
    Ok((union, [width, height]))
}

/// Where box `b` starts on the grid of `union` (row, column of its north-west texel).
pub fn place_on_grid(union: [f64; 4], b: [f64; 4], gsd_m: f64) -> (usize, usize) {
    // Boxes are whole texels of one grid; rounding only removes float noise.
    (
        ((union[2] - b[2]) / gsd_m).round() as usize,
        ((b[1] - union[1]) / gsd_m).round() as usize,
    )
}

/// A mosaic, the box it covers, and the texels each source gave.
pub type Mosaic = (Raster, [f64; 4], Vec<usize>);

/// Sources of one texel size, each resampled onto the same grid with the box it covers
/// [min north, min east, max north, max east], pasted onto the union of their boxes (as
/// `grow` places it; texels it adds uncovered): where
/// two overlap the earlier one's covered texels are kept. Returns the mosaic, its box, and
/// how many texels each source gave; None when the union is wider than a whole build takes,
/// [`MAX_WHOLE_TEXELS_PER_SIDE`] (its size is returned instead).
pub fn mosaic(
    pieces: &[(Raster, [f64; 4])],
    gsd_m: f64,
    grow: &dyn Fn([f64; 4]) -> [f64; 4],
) -> Result<Mosaic, (usize, usize)> {
    let boxes: Vec<[f64; 4]> = pieces.iter().map(|(_, b)| *b).collect();
    let (union, [width, height]) = union_grid(&boxes, gsd_m, MAX_WHOLE_TEXELS_PER_SIDE, grow)?;
    let mut image = Raster {
        width,
        height,
        gray: vec![0; width * height],
        coverage: vec![0; width * height],
    };
    let given = pieces
        .iter()
        .map(|(piece, b)| paste_uncovered(&mut image, place_on_grid(union, *b, gsd_m), piece))
        .collect();
    Ok((image, union, given))
}

/// Paste `piece` onto `target` with its north-west texel at (`row0`, `col0`), clipped to
/// `target`: its covered texels where `target` has none yet (an earlier source wins). How
/// many it gave.
pub fn paste_uncovered(target: &mut Raster, (row0, col0): (usize, usize), piece: &Raster) -> usize {
    let mut count = 0;
    for r in 0..piece.height.min(target.height.saturating_sub(row0)) {
        for c in 0..piece.width.min(target.width.saturating_sub(col0)) {
            let (from, to) = (r * piece.width + c, (row0 + r) * target.width + col0 + c);
            if piece.coverage[from] == 255 && target.coverage[to] == 0 {
                target.gray[to] = piece.gray[from];
                target.coverage[to] = 255;
                count += 1;
            }
        }
    }
    count
}

/// Texels between lattice points whose image coordinates are interpolated rather than
/// transformed: over 8 texels a map projection is linear to far below a millimetre.
const LATTICE: usize = 8;

/// Each texel centre's coordinates in the image's CRS, for texels `rows` x `columns` of a box
/// of `[width, height]` texels from `north_west_m`. PROJ transforms a lattice of every 8th
/// texel of the whole box (and its last row and column); the texels between are bilinear in
/// it. Only the lattice points the asked texels lie between are transformed, so any part of
/// the box gets the coordinates the whole box gives it.
#[allow(clippy::too_many_arguments)]
fn image_coordinates(
    path: &Path,
    frame: &LocalTangentFrame,
    to_image: &gdal::spatial_ref::CoordTransform,
    north_west_m: [f64; 2],
    gsd_m: f64,
    [width, height]: [usize; 2],
    rows: std::ops::Range<usize>,
    columns: std::ops::Range<usize>,
) -> Result<(Vec<f64>, Vec<f64>), IngestError> {
    if rows.is_empty() || columns.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let knots = |n: usize| -> Vec<usize> {
        let mut k: Vec<usize> = (0..n).step_by(LATTICE).collect();
        if k.last() != Some(&(n - 1)) {
            k.push(n - 1);
        }
        k
    };
    let segment = |knots: &[usize], i: usize| -> (usize, f64) {
        let k = knots
            .partition_point(|&x| x <= i)
            .saturating_sub(1)
            .min(knots.len().saturating_sub(2));
        let (a, b) = (knots[k], knots[(k + 1).min(knots.len() - 1)]);
        (
            k,
            if b > a {
                (i - a) as f64 / (b - a) as f64
            } else {
                0.0
            },
        )
    };
    let (row_knots, col_knots) = (knots(height), knots(width));
    // The lattice's rows and columns the asked texels lie between.
    let span = |knots: &[usize], range: &std::ops::Range<usize>| {
        let first = segment(knots, range.start).0;
        let last = (segment(knots, range.end - 1).0 + 1).min(knots.len() - 1);
        first..last + 1
    };
    let (kr_span, kc_span) = (span(&row_knots, &rows), span(&col_knots, &columns));
    let (mut lx, mut ly): (Vec<f64>, Vec<f64>) = row_knots[kr_span.clone()]
        .iter()
        .flat_map(|&r| col_knots[kc_span.clone()].iter().map(move |&c| (r, c)))
        .map(|(r, c)| {
            let g = frame.geodetic_of(&nalgebra::Vector3::new(
                north_west_m[0] - (r as f64 + 0.5) * gsd_m,
                north_west_m[1] + (c as f64 + 0.5) * gsd_m,
                0.0,
            ));
            (g.lon_deg(), g.lat_deg())
        })
        .unzip();
    let mut zs = vec![0.0; lx.len()];
    to_image
        .transform_coords(&mut lx, &mut ly, &mut zs)
        .map_err(|e| gdal_error(path, "PROJ could not transform the texels into its CRS", e))?;
    let nc = kc_span.len();
    let mut xs = Vec::with_capacity(rows.len() * columns.len());
    let mut ys = Vec::with_capacity(rows.len() * columns.len());
    for r in rows {
        let (kr, fr) = segment(&row_knots, r);
        let kr1 = (kr + 1).min(row_knots.len() - 1);
        let (kr, kr1) = (kr - kr_span.start, kr1 - kr_span.start);
        for c in columns.clone() {
            let (kc, fc) = segment(&col_knots, c);
            let kc1 = (kc + 1).min(col_knots.len() - 1);
            let (kc, kc1) = (kc - kc_span.start, kc1 - kc_span.start);
            let blend = |v: &[f64]| {
                let top = v[kr * nc + kc] * (1.0 - fc) + v[kr * nc + kc1] * fc;
                let bottom = v[kr1 * nc + kc] * (1.0 - fc) + v[kr1 * nc + kc1] * fc;
                top * (1.0 - fr) + bottom * fr
            };
            xs.push(blend(&lx));
            ys.push(blend(&ly));
        }
    }
    Ok((xs, ys))
}

/// The part of `extent_ne_m` the image can cover: the local north/east box around its
/// border (64 points a side taken to WGS-84 and into the frame), a texel wider each way,
/// snapped to the texel grid anchored at the extent's north-west corner.
fn clip_to_footprint(
    path: &Path,
    frame: &LocalTangentFrame,
    to_wgs84: &gdal::spatial_ref::CoordTransform,
    gt: &[f64; 6],
    (iw, ih): (usize, usize),
    extent_ne_m: [f64; 4],
    gsd_m: f64,
) -> Result<[f64; 4], IngestError> {
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for k in 0..=64 {
        let t = k as f64 / 64.0;
        for (px, py) in [
            (t * iw as f64, 0.0),
            (t * iw as f64, ih as f64),
            (0.0, t * ih as f64),
            (iw as f64, t * ih as f64),
        ] {
            xs.push(gt[0] + px * gt[1] + py * gt[2]);
            ys.push(gt[3] + px * gt[4] + py * gt[5]);
        }
    }
    let mut zs = vec![0.0; xs.len()];
    to_wgs84
        .transform_coords(&mut xs, &mut ys, &mut zs)
        .map_err(|e| gdal_error(path, "PROJ could not take the image's border to WGS-84", e))?;
    let (mut n_min, mut e_min, mut n_max, mut e_max) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for (lon, lat) in xs.iter().zip(&ys) {
        let p = frame.ned_of(&vanspr_geodesy::Geodetic::from_degrees(
            *lat,
            *lon,
            frame.origin().h_m,
        ));
        (n_min, n_max, e_min, e_max) = (
            n_min.min(p.x),
            n_max.max(p.x),
            e_min.min(p.y),
            e_max.max(p.y),
        );
    }
    let [n0, e0, n1, e1] = extent_ne_m;
    // Whole texels from the extent's north-west corner, so the grid is the same as unclipped.
    let west = e0 + ((e_min - gsd_m - e0) / gsd_m).floor().max(0.0) * gsd_m;
    let north = n1 - ((n1 - n_max - gsd_m) / gsd_m).floor().max(0.0) * gsd_m;
    let east = e0
        + ((e_max + gsd_m - e0) / gsd_m)
            .ceil()
            .min(((e1 - e0) / gsd_m).ceil())
            * gsd_m;
    let south = n1
        - ((n1 - n_min + gsd_m) / gsd_m)
            .ceil()
            .min(((n1 - n0) / gsd_m).ceil())
            * gsd_m;
    if !(east > west && north > south) {
        return Err(IngestError::format(
            path,
            "the image does not overlap the terrain",
        ));
    }
    Ok([south, west, north, east])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level(width: usize, height: usize, gray: u8, covered: &[bool]) -> Raster {
        Raster {
            width,
            height,
            gray: vec![gray; width * height],
            coverage: covered.iter().map(|c| if *c { 255 } else { 0 }).collect(),
        }
    }

    /// Two 2 x 2 pieces on one 2 m grid, the second one texel south-east of the first: the
    /// union is 3 x 3, the first piece keeps the texel they share, and the second fills only
    /// what the first left uncovered (its uncovered texel stays a hole).
    #[test]
    fn mosaic_pastes_on_the_union_and_the_earlier_source_wins() {
        let first = (level(2, 2, 10, &[true; 4]), [2.0, 0.0, 6.0, 4.0]);
        let second = (
            level(2, 2, 20, &[true, true, true, false]),
            [0.0, 2.0, 4.0, 6.0],
        );
        let (m, union, given) = mosaic(&[first, second], 2.0, &|b| b).expect("small");
        assert_eq!(union, [0.0, 0.0, 6.0, 6.0]);
        assert_eq!((m.width, m.height), (3, 3));
        assert_eq!(m.gray, vec![10, 10, 0, 10, 10, 20, 0, 20, 0]);
        assert_eq!(m.coverage, vec![255, 255, 0, 255, 255, 255, 0, 255, 0]);
        assert_eq!(
            given,
            vec![4, 2],
            "the shared texel is the first's; one of the second's is a hole"
        );
    }

    #[test]
    fn a_mosaic_wider_than_a_package_takes_is_refused_with_its_size() {
        let far = MAX_WHOLE_TEXELS_PER_SIDE as f64 * 2.0;
        let pieces = [
            (level(1, 1, 0, &[true]), [0.0, 0.0, 2.0, 2.0]),
            (level(1, 1, 0, &[true]), [0.0, far, 2.0, far + 2.0]),
        ];
        assert_eq!(
            mosaic(&pieces, 2.0, &|b| b).map(|_| ()),
            Err((MAX_WHOLE_TEXELS_PER_SIDE + 1, 1))
        );
    }
}

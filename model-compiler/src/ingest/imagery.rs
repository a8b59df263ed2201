//! Orthoimagery onto the package's local north/east grid: grayscale, with a coverage mask.
//!
//! For each output texel the centre's position (local north/east at the origin's tangent
//! plane) goes to WGS-84 and then to the image's CRS through GDAL and PROJ (ballpark refused),
//! and the image is sampled bilinearly between pixel centres. Colour becomes luma (Rec. 601:
//! 0.299 R + 0.587 G + 0.114 B); a texel any of whose four source pixels is nodata or outside
//! the image is uncovered. Coarser levels average 2 x 2 texels (a box filter) and are covered
//! only where all four are.

use std::path::Path;

use vanspr_geodesy::LocalTangentFrame;

use super::gdal_io::{gdal_error, open_north_up, wgs84_transform};
use super::IngestError;

/// One level of an image pyramid: luma and coverage (0 or 255), row-major from the north-west.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageLevel {
    /// Texels across (east).
    pub width: usize,
    /// Texels down (south).
    pub height: usize,
    /// Texel size, metres.
    pub gsd_m: f64,
    /// Luma, 0-255.
    pub gray: Vec<u8>,
    /// 255 where real imagery exists, 0 elsewhere.
    pub coverage: Vec<u8>,
}

/// The largest image a package takes, texels a side.
pub const MAX_TEXELS_PER_SIDE: usize = 16_384;

/// Resample the image at `path` (in `crs` when it carries none) onto texels of `gsd_m` covering the local north/east box
/// `extent_ne_m` [min north, min east, max north, max east] of `frame`, then build the pyramid
/// down to 16 texels a side.
pub fn resample_imagery(
    path: &Path,
    crs: Option<&str>,
    frame: &LocalTangentFrame,
    extent_ne_m: [f64; 4],
    gsd_m: f64,
) -> Result<Vec<ImageLevel>, IngestError> {
    let [n0, e0, n1, e1] = extent_ne_m;
    let width = ((e1 - e0) / gsd_m).ceil().max(1.0) as usize;
    let height = ((n1 - n0) / gsd_m).ceil().max(1.0) as usize;
    if width > MAX_TEXELS_PER_SIDE || height > MAX_TEXELS_PER_SIDE {
        return Err(IngestError::format(path, format!("{width}x{height} texels at {gsd_m} m: more than {MAX_TEXELS_PER_SIDE} a side; choose a larger gsd_m")));
    }
    let raster = open_north_up(path, crs)?;
    let (dataset, gt) = (&raster.dataset, raster.geotransform);
    let to_image = wgs84_transform(path, &raster.srs, false)?;

    let bands = dataset.raster_count();
    let band1 = dataset
        .rasterband(1)
        .map_err(|e| gdal_error(path, "no band 1", e))?;
    let nodata = band1.no_data_value();
    let ((iw, ih), first) = band1
        .read_band_as::<f64>()
        .map_err(|e| gdal_error(path, "cannot read band 1", e))?
        .into_shape_and_vec();
    let luma: Vec<Option<f64>> = if bands >= 3 {
        let mut rgb = vec![first];
        for b in 2..=3 {
            rgb.push(
                dataset
                    .rasterband(b)
                    .and_then(|band| band.read_band_as::<f64>())
                    .map_err(|e| gdal_error(path, "cannot read a colour band", e))?
                    .into_shape_and_vec()
                    .1,
            );
        }
        (0..iw * ih)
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
    };

    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = (0..height)
        .flat_map(|r| (0..width).map(move |c| (r, c)))
        .map(|(r, c)| {
            let g = frame.geodetic_of(&nalgebra::Vector3::new(
                n1 - (r as f64 + 0.5) * gsd_m,
                e0 + (c as f64 + 0.5) * gsd_m,
                0.0,
            ));
            (g.lon_deg(), g.lat_deg())
        })
        .unzip();
    let mut zs = vec![0.0; xs.len()];
    to_image
        .transform_coords(&mut xs, &mut ys, &mut zs)
        .map_err(|e| gdal_error(path, "PROJ could not transform the texels into its CRS", e))?;
    let sample = |x: f64, y: f64| -> Option<f64> {
        let (px, py) = ((x - gt[0]) / gt[1] - 0.5, (y - gt[3]) / gt[5] - 0.5);
        let (c0, r0) = (px.floor(), py.floor());
        if c0 < 0.0 || r0 < 0.0 || c0 + 1.0 >= iw as f64 || r0 + 1.0 >= ih as f64 {
            return None;
        }
        let (c0, r0, fx, fy) = (c0 as usize, r0 as usize, px - c0, py - r0);
        let at = |r: usize, c: usize| luma[r * iw + c];
        let (a, b, c, d) = (
            at(r0, c0)?,
            at(r0, c0 + 1)?,
            at(r0 + 1, c0)?,
            at(r0 + 1, c0 + 1)?,
        );
        Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
    };
    let samples: Vec<Option<f64>> = xs.iter().zip(&ys).map(|(x, y)| sample(*x, *y)).collect();
    if samples.iter().all(|s| s.is_none()) {
        return Err(IngestError::format(
            path,
            "the image does not overlap the terrain",
        ));
    }
    let gray = samples
        .iter()
        .map(|s| s.map_or(0, |v| v.round().clamp(0.0, 255.0) as u8))
        .collect();
    let coverage = samples
        .iter()
        .map(|s| if s.is_some() { 255 } else { 0 })
        .collect();
    let mut levels = vec![ImageLevel {
        width,
        height,
        gsd_m,
        gray,
        coverage,
    }];
    while let Some(last) = levels.last().filter(|l| l.width.min(l.height) >= 32) {
        levels.push(downsample(last));
    }
    Ok(levels)
}

/// The next coarser level: 2 x 2 box average, covered where all four texels are.
fn downsample(level: &ImageLevel) -> ImageLevel {
    let (w, h) = (level.width / 2, level.height / 2);
    let mut gray = Vec::with_capacity(w * h);
    let mut coverage = Vec::with_capacity(w * h);
    for r in 0..h {
        for c in 0..w {
            let idx = [
                (2 * r) * level.width + 2 * c,
                (2 * r) * level.width + 2 * c + 1,
                (2 * r + 1) * level.width + 2 * c,
                (2 * r + 1) * level.width + 2 * c + 1,
            ];
            gray.push(((idx.iter().map(|i| level.gray[*i] as u32).sum::<u32>() + 2) / 4) as u8);
            coverage.push(if idx.iter().all(|i| level.coverage[*i] == 255) {
                255
            } else {
                0
            });
        }
    }
    ImageLevel {
        width: w,
        height: h,
        gsd_m: level.gsd_m * 2.0,
        gray,
        coverage,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downsampling_averages_and_is_covered_only_where_all_children_are() {
        let level = ImageLevel {
            width: 2,
            height: 2,
            gsd_m: 1.0,
            gray: vec![10, 20, 30, 41],
            coverage: vec![255, 255, 255, 0],
        };
        let coarse = downsample(&level);
        assert_eq!((coarse.width, coarse.height, coarse.gsd_m), (1, 1, 2.0));
        assert_eq!(coarse.gray, vec![25], "(10 + 20 + 30 + 41) / 4 = 25.25");
        assert_eq!(coarse.coverage, vec![0]);
    }
}

//! Elevation rasters in any format GDAL reads (GeoTIFF first), in any CRS PROJ knows.
//!
//! Posts are pixel centres (GDAL's geotransform gives pixel corners, so centre = corner + half a
//! pixel). Every post goes to WGS-84 latitude and longitude through GDAL's coordinate
//! transformation with PROJ's best available operation and ballpark operations refused; the
//! heights keep the datum the manifest states.

use std::path::Path;

use super::gdal_io::{gdal_error, open_north_up, wgs84_transform, CrsFrom};
use super::{fill_voids, Heightfield, IngestError, VerticalDatum};

/// Read band 1 of a georeferenced raster as heights in `datum`; nodata posts are voids.
pub fn read_geotiff_elevation(
    path: &Path,
    datum: VerticalDatum,
) -> Result<Heightfield, IngestError> {
    let raster = open_north_up(path, CrsFrom::Raster)?;
    let (dataset, gt) = (&raster.dataset, raster.geotransform);
    let to_wgs84 = wgs84_transform(path, &raster.srs, true)?;
    let band = dataset
        .rasterband(1)
        .map_err(|e| gdal_error(path, "no band 1", e))?;
    let nodata = band.no_data_value();
    let ((width, height), values) = band
        .read_band_as::<f64>()
        .map_err(|e| gdal_error(path, "cannot read band 1", e))?
        .into_shape_and_vec();
    if width < 2 || height < 2 {
        return Err(IngestError::format(
            path,
            format!("{width}x{height} posts: at least 2x2 are needed"),
        ));
    }
    let posts: Vec<Option<f32>> = values
        .iter()
        .map(|v| (v.is_finite() && Some(*v) != nodata).then_some(*v as f32))
        .collect();
    let (heights_m, voids_filled) = fill_voids(width, height, posts)
        .ok_or_else(|| IngestError::format(path, "every post is nodata"))?;
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = (0..height)
        .flat_map(|r| (0..width).map(move |c| (r, c)))
        .map(|(r, c)| {
            (
                gt[0] + (c as f64 + 0.5) * gt[1],
                gt[3] + (r as f64 + 0.5) * gt[5],
            )
        })
        .unzip();
    let mut zs = vec![0.0; xs.len()];
    to_wgs84
        .transform_coords(&mut xs, &mut ys, &mut zs)
        .map_err(|e| gdal_error(path, "PROJ could not transform its posts to WGS-84", e))?;
    let positions_deg: Vec<[f64; 2]> = xs.iter().zip(&ys).map(|(lon, lat)| [*lat, *lon]).collect();
    let [nw_lat, nw_lon] = positions_deg[0];
    Ok(Heightfield {
        width,
        height,
        heights_m,
        north_lat_deg: nw_lat,
        west_lon_deg: nw_lon,
        lat_spacing_deg: 0.0,
        lon_spacing_deg: 0.0,
        datum,
        voids_filled,
        positions_deg: Some(positions_deg),
    })
}

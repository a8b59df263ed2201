//! Elevation rasters in any format GDAL reads (GeoTIFF first), in any CRS PROJ knows.
//!
//! Posts are pixel centres (GDAL's geotransform gives pixel corners, so centre = corner + half a
//! pixel). Every post goes to WGS-84 latitude and longitude through GDAL's coordinate
//! transformation with PROJ's best available operation and ballpark operations refused; the
//! heights keep the datum the manifest states.

use std::path::Path;

use gdal::spatial_ref::{AxisMappingStrategy, CoordTransform, CoordTransformOptions, SpatialRef};
use gdal::Dataset;

use super::{fill_voids, Heightfield, IngestError, VerticalDatum};

fn gdal_error(path: &Path, what: &str, e: gdal::errors::GdalError) -> IngestError {
    IngestError::format(path, format!("{what}: {e}"))
}

/// Read band 1 of a georeferenced raster as heights in `datum`; nodata posts are voids.
pub fn read_geotiff_elevation(path: &Path, datum: VerticalDatum) -> Result<Heightfield, IngestError> {
    if !path.is_file() {
        return Err(IngestError::Io { path: path.to_path_buf(), source: std::io::Error::from(std::io::ErrorKind::NotFound) });
    }
    let dataset = Dataset::open(path).map_err(|e| gdal_error(path, "GDAL cannot read it", e))?;
    let gt = dataset.geo_transform().map_err(|e| gdal_error(path, "no georeference (geotransform)", e))?;
    if gt[2] != 0.0 || gt[4] != 0.0 {
        return Err(IngestError::format(path, "rotated rasters are not supported; warp it north-up first (gdalwarp)"));
    }
    let mut source = dataset.spatial_ref().map_err(|e| gdal_error(path, "no coordinate reference system", e))?;
    let mut wgs84 = SpatialRef::from_epsg(4326).map_err(|e| gdal_error(path, "EPSG:4326", e))?;
    source.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    wgs84.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    let mut options = CoordTransformOptions::new().map_err(|e| gdal_error(path, "transformation options", e))?;
    options.set_ballpark_allowed(false).map_err(|e| gdal_error(path, "transformation options", e))?;
    let to_wgs84 = CoordTransform::new_with_options(&source, &wgs84, &options).map_err(|e| gdal_error(path, "PROJ has no transformation from its CRS to WGS-84", e))?;
    let band = dataset.rasterband(1).map_err(|e| gdal_error(path, "no band 1", e))?;
    let nodata = band.no_data_value();
    let ((width, height), values) = band.read_band_as::<f64>().map_err(|e| gdal_error(path, "cannot read band 1", e))?.into_shape_and_vec();
    if width < 2 || height < 2 {
        return Err(IngestError::format(path, format!("{width}x{height} posts: at least 2x2 are needed")));
    }
    let posts: Vec<Option<f32>> = values.iter().map(|v| (v.is_finite() && Some(*v) != nodata).then_some(*v as f32)).collect();
    let (heights_m, voids_filled) = fill_voids(width, height, posts).ok_or_else(|| IngestError::format(path, "every post is nodata"))?;
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = (0..height)
        .flat_map(|r| (0..width).map(move |c| (r, c)))
        .map(|(r, c)| (gt[0] + (c as f64 + 0.5) * gt[1], gt[3] + (r as f64 + 0.5) * gt[5]))
        .unzip();
    let mut zs = vec![0.0; xs.len()];
    to_wgs84.transform_coords(&mut xs, &mut ys, &mut zs).map_err(|e| gdal_error(path, "PROJ could not transform its posts to WGS-84", e))?;
    let positions_deg: Vec<[f64; 2]> = xs.iter().zip(&ys).map(|(lon, lat)| [*lat, *lon]).collect();
    let [nw_lat, nw_lon] = positions_deg[0];
    Ok(Heightfield { width, height, heights_m, north_lat_deg: nw_lat, west_lon_deg: nw_lon, lat_spacing_deg: 0.0, lon_spacing_deg: 0.0, datum, voids_filled, positions_deg: Some(positions_deg) })
}

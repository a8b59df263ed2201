//! What the GDAL-read inputs share: opening a north-up georeferenced raster, and PROJ
//! transformations to and from WGS-84 with ballpark operations refused.

use std::path::Path;

use gdal::spatial_ref::{AxisMappingStrategy, CoordTransform, CoordTransformOptions, SpatialRef};
use gdal::{Dataset, GeoTransform};

use super::IngestError;

pub(crate) fn gdal_error(path: &Path, what: &str, e: gdal::errors::GdalError) -> IngestError {
    IngestError::format(path, format!("{what}: {e}"))
}

/// A raster with its geotransform and CRS (axes in x/east, y/north order).
pub(crate) struct GeoRaster {
    pub dataset: Dataset,
    pub geotransform: GeoTransform,
    pub srs: SpatialRef,
}

/// Where a raster's CRS may come from.
#[derive(Clone, Copy)]
pub(crate) enum CrsFrom<'a> {
    /// The raster itself, or the manifest's `crs` for one that carries none (imagery: a PNG or
    /// JPEG with a world file); a raster that carries one must agree with it.
    RasterOrManifest(Option<&'a str>),
    /// The raster only: `[[elevation]]` has no `crs` key.
    Raster,
}

/// The GDAL formats a manifest's raster may be in: those whose file holds its own pixels
/// (with at most sidecars of its own name). A VRT can read any file on the machine as raw
/// pixels, WMS and the like fetch from the network, PDS labels point anywhere: a source
/// brings in its own pixels, and only those.
const SELF_CONTAINED_RASTER_FORMATS: [&str; 24] = [
    "GTiff",
    "COG",
    "PNG",
    "JPEG",
    "JP2OpenJPEG",
    "JPEG2000",
    "JP2ECW",
    "ECW",
    "MrSID",
    "JP2MrSID",
    "DTED",
    "SRTMHGT",
    "HFA",
    "NITF",
    "AAIGrid",
    "USGSDEM",
    "GPKG",
    "WEBP",
    "BMP",
    "GIF",
    "BT",
    "GSBG",
    "GS7BG",
    "EHdr",
];

/// Open `path` as a north-up georeferenced raster, or say why it is not one.
pub(crate) fn open_north_up(path: &Path, crs_from: CrsFrom<'_>) -> Result<GeoRaster, IngestError> {
    let crs = match crs_from {
        CrsFrom::RasterOrManifest(crs) => crs,
        CrsFrom::Raster => None,
    };
    vanspr_files::require_regular(path).map_err(|source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let options = gdal::DatasetOptions {
        open_flags: gdal::GdalOpenFlags::GDAL_OF_RASTER | gdal::GdalOpenFlags::GDAL_OF_READONLY,
        allowed_drivers: Some(&SELF_CONTAINED_RASTER_FORMATS),
        ..Default::default()
    };
    let dataset = Dataset::open_ex(path, options).map_err(|e| {
        // Said from the file's first bytes: opening it with any other driver is what must
        // not happen.
        let xml = std::fs::File::open(path).is_ok_and(|mut file| {
            let mut start = [0u8; 256];
            let n = std::io::Read::read(&mut file, &mut start).unwrap_or(0);
            start[..n].trim_ascii_start().starts_with(b"<")
        });
        match xml {
            true => IngestError::format(
                path,
                "an XML raster (a VRT, WMS or the like), which names other files or addresses: a manifest's source holds its own pixels; convert it (gdal_translate -of GTiff)",
            ),
            false => gdal_error(
                path,
                "not a raster in a format a manifest may name (GeoTIFF, PNG or JPEG with a world file, JPEG 2000, DTED, HFA, NITF, GeoPackage and the like, whose file holds its own pixels)",
                e,
            ),
        }
    })?;
    let geotransform = dataset
        .geo_transform()
        .map_err(|e| gdal_error(path, "no georeference (geotransform)", e))?;
    if geotransform[2] != 0.0 || geotransform[4] != 0.0 {
        return Err(IngestError::format(
            path,
            "rotated rasters are not supported; warp it north-up first (gdalwarp)",
        ));
    }
    let stated = crs
        .map(|c| {
            SpatialRef::from_definition(c).map_err(|e| {
                gdal_error(
                    path,
                    &format!("the manifest's crs {c:?} is not a CRS PROJ knows"),
                    e,
                )
            })
        })
        .transpose()?;
    let carried = dataset
        .spatial_ref()
        .ok()
        .filter(|s| s.to_wkt().is_ok_and(|w| !w.is_empty()));
    let mut srs =
        match (carried, stated) {
            (Some(carried), Some(stated)) if carried != stated => {
                return Err(IngestError::format(
                    path,
                    format!(
                        "the raster's CRS ({}) differs from the manifest's crs",
                        carried.name().unwrap_or_default()
                    ),
                ))
            }
            (Some(srs), _) | (None, Some(srs)) => srs,
            (None, None) => return Err(IngestError::format(
                path,
                match crs_from {
                    CrsFrom::RasterOrManifest(_) => "no coordinate reference system: name one with crs = \"EPSG:...\" in the manifest's [[imagery]] entry",
                    CrsFrom::Raster => "no coordinate reference system: an elevation grid must carry its own (a GeoTIFF with its CRS, or DTED, SRTM .hgt, EXR); assign one with gdal_translate -a_srs EPSG:..., and list a photo (JPEG, PNG) under [[imagery]], not [[elevation]]",
                },
            )),
        };
    srs.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    Ok(GeoRaster {
        dataset,
        geotransform,
        srs,
    })
}

/// PROJ's best available transformation between a raster's CRS and WGS-84 (longitude,
/// latitude order), `to_wgs84` or back; ballpark operations, which would silently ignore a
/// datum shift, are refused.
pub(crate) fn wgs84_transform(
    path: &Path,
    srs: &SpatialRef,
    to_wgs84: bool,
) -> Result<CoordTransform, IngestError> {
    let mut wgs84 = SpatialRef::from_epsg(4326).map_err(|e| gdal_error(path, "EPSG:4326", e))?;
    wgs84.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    let mut options =
        CoordTransformOptions::new().map_err(|e| gdal_error(path, "transformation options", e))?;
    options
        .set_ballpark_allowed(false)
        .map_err(|e| gdal_error(path, "transformation options", e))?;
    let (from, to) = if to_wgs84 {
        (srs, &wgs84)
    } else {
        (&wgs84, srs)
    };
    CoordTransform::new_with_options(from, to, &options).map_err(|e| {
        gdal_error(
            path,
            "PROJ has no transformation between its CRS and WGS-84",
            e,
        )
    })
}

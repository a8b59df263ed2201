//! The horizontal datum operation a source's coordinates take to WGS-84, and the accuracy PROJ
//! reports for it (NAD83 to WGS 84 (1) is good to 4 m; a projection within WGS 84 to 0 m).
//!
//! GDAL's transformation does not say which operation it chose or how accurate it is, and
//! this workspace forbids the unsafe code a direct PROJ binding would need, so PROJ's own
//! `projinfo` (from `proj-bin`, which `scripts/setup.sh` installs) is asked for the candidate
//! operations over the source's footprint. Operations that need a grid PROJ does not have are
//! skipped, as GDAL skips them; the first remaining one is PROJ's best, the one GDAL uses.

use std::path::Path;
use std::process::Command;

use gdal::spatial_ref::{CoordTransform, SpatialRef};
use vanspr_world::metadata::DatumOperation;

use super::gdal_io::{open_north_up, wgs84_transform, CrsFrom, GeoRaster};
use super::IngestError;

/// The operation the elevation raster at `path` (which must carry its CRS) takes to WGS-84
/// over its footprint.
pub fn raster_operation_to_wgs84(path: &Path) -> Result<DatumOperation, IngestError> {
    let raster = open_north_up(path, CrsFrom::Raster)?;
    let to_wgs84 = wgs84_transform(path, &raster.srs, true)?;
    Ok(operation_of(&raster, &to_wgs84))
}

/// The operation an open raster takes to WGS-84 over its footprint, `to_wgs84` being GDAL's
/// transformation of its CRS.
pub(crate) fn operation_of(raster: &GeoRaster, to_wgs84: &CoordTransform) -> DatumOperation {
    let gt = raster.geotransform;
    let (w, h) = raster.dataset.raster_size();
    let corners: Vec<(f64, f64)> = [
        (0.0, 0.0),
        (w as f64, 0.0),
        (0.0, h as f64),
        (w as f64, h as f64),
    ]
    .iter()
    .map(|(px, py)| (gt[0] + px * gt[1], gt[3] + py * gt[5]))
    .collect();
    operation_to_wgs84(&raster.srs, to_wgs84, &corners)
}

/// PROJ's best operation from `srs` to WGS-84 (EPSG:4326) over the footprint `corners` (image
/// x/y in `srs`), taken to longitude/latitude with `to_wgs84`. Never fails a build: a
/// missing `projinfo` or an answer it cannot read is recorded as such, with no accuracy.
fn operation_to_wgs84(
    srs: &SpatialRef,
    to_wgs84: &CoordTransform,
    corners: &[(f64, f64)],
) -> DatumOperation {
    let crs = srs.name().unwrap_or_default();
    let unknown = |why: String| DatumOperation {
        crs: crs.clone(),
        name: why,
        accuracy_m: None,
    };
    let source = match (srs.auth_name(), srs.auth_code()) {
        (Some(name), Ok(code)) => format!("{name}:{code}"),
        _ => match srs.to_wkt() {
            Ok(wkt) => wkt,
            Err(e) => return unknown(format!("unknown (no WKT for the CRS: {e})")),
        },
    };
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = corners.iter().copied().unzip();
    let mut zs = vec![0.0; xs.len()];
    if to_wgs84
        .transform_coords(&mut xs, &mut ys, &mut zs)
        .is_err()
    {
        return unknown("unknown (the footprint does not reach WGS-84)".into());
    }
    let bound = |v: &[f64], f: fn(f64, f64) -> f64| v.iter().copied().fold(v[0], f);
    let bbox = format!(
        "{},{},{},{}",
        bound(&xs, f64::min),
        bound(&ys, f64::min),
        bound(&xs, f64::max),
        bound(&ys, f64::max)
    );
    let output = Command::new("projinfo")
        .args(["-s", &source, "-t", "EPSG:4326", "--summary"])
        .args(["--spatial-test", "intersects", "--bbox", &bbox])
        .output();
    match output {
        Ok(out) if out.status.success() => {
            match best_listed(&String::from_utf8_lossy(&out.stdout)) {
                Some((name, accuracy_m)) => DatumOperation {
                    crs: crs.clone(),
                    name,
                    accuracy_m,
                },
                None => unknown("unknown (projinfo listed no usable operation)".into()),
            }
        }
        Ok(out) => unknown(format!(
            "unknown (projinfo: {})",
            String::from_utf8_lossy(&out.stderr).trim()
        )),
        Err(e) => unknown(format!("unknown (projinfo not run: {e}; install proj-bin)")),
    }
}

/// The first operation of `projinfo --summary` whose grids are all present: lines of
/// `id, name, accuracy, area[, at least one grid missing]`. Its name and accuracy (None where
/// PROJ states none).
fn best_listed(summary: &str) -> Option<(String, Option<f64>)> {
    summary
        .lines()
        .filter(|l| !l.starts_with("Candidate operations found"))
        .filter(|l| !l.trim_end().ends_with("at least one grid missing"))
        .find_map(|line| {
            let fields: Vec<&str> = line.splitn(4, ", ").collect();
            let [_, name, accuracy, _] = fields.as_slice() else {
                return None;
            };
            Some((
                name.to_string(),
                accuracy
                    .strip_suffix(" m")
                    .and_then(|a| a.trim().parse().ok()),
            ))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_operation_with_its_grids_is_taken_with_its_accuracy() {
        let summary = "Candidate operations found: 3\n\
            unknown id, Inverse of UTM zone 10N + NAD83 to WGS 84 (43), 2 m, California, at least one grid missing\n\
            unknown id, Inverse of UTM zone 10N + NAD83 to WGS 84 (1), 4 m, North America - onshore\n\
            unknown id, Ballpark geographic offset, unknown, World\n";
        assert_eq!(
            best_listed(summary),
            Some((
                "Inverse of UTM zone 10N + NAD83 to WGS 84 (1)".to_string(),
                Some(4.0)
            ))
        );
        let unstated = "Candidate operations found: 1\nx, Some operation, unknown, World\n";
        assert_eq!(
            best_listed(unstated).and_then(|(_, accuracy)| accuracy),
            None
        );
        assert_eq!(best_listed("Candidate operations found: 0\n"), None);
    }
}

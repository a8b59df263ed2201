//! Elevation grids in OpenEXR: one float channel of heights (`Y`, `Z` or the only one), as
//! terrain tools and renderers write them. EXR carries no georeference, so the manifest states
//! the grid's: the north-west post and the post spacing in latitude and longitude. Samples
//! that are not finite are voids, filled by interpolation and counted.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{fill_voids, Heightfield, IngestError, VerticalDatum};

/// Where an EXR grid's posts are (`[elevation.grid]` in the manifest).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GridGeoreference {
    /// Latitude of the first (northernmost) row of posts, degrees.
    pub north_lat_deg: f64,
    /// Longitude of the first (westernmost) column, degrees.
    pub west_lon_deg: f64,
    /// Spacing between rows, degrees (positive: rows run south).
    pub lat_spacing_deg: f64,
    /// Spacing between columns, degrees.
    pub lon_spacing_deg: f64,
}

/// Read an EXR elevation grid placed by `grid`, heights in `datum`.
pub fn read_exr_elevation(
    path: &Path,
    grid: &GridGeoreference,
    datum: VerticalDatum,
) -> Result<Heightfield, IngestError> {
    let valid = |v: f64| v.is_finite();
    if !(valid(grid.north_lat_deg)
        && valid(grid.west_lon_deg)
        && grid.lat_spacing_deg > 0.0
        && grid.lon_spacing_deg > 0.0
        && grid.north_lat_deg.abs() <= 90.0)
    {
        return Err(IngestError::format(
            path,
            "elevation.grid needs a latitude within ±90 degrees, a longitude and positive spacings",
        ));
    }
    let image = exr::prelude::read_first_flat_layer_from_file(path)
        .map_err(|e| IngestError::format(path, format!("not a readable EXR image: {e}")))?;
    let layer = &image.layer_data;
    let (width, height) = (layer.size.x(), layer.size.y());
    let channels = &layer.channel_data.list;
    let channel = channels
        .iter()
        .find(|c| ["Y", "Z"].contains(&c.name.to_string().as_str()))
        .or_else(|| (channels.len() == 1).then(|| &channels[0]))
        .ok_or_else(|| {
            IngestError::format(
                path,
                format!(
                    "{} channels and none named Y or Z: which one holds the heights?",
                    channels.len()
                ),
            )
        })?;
    if width < 2 || height < 2 {
        return Err(IngestError::format(
            path,
            format!("{width} x {height} posts: a grid needs at least 2 x 2"),
        ));
    }
    let posts: Vec<Option<f32>> = channel
        .sample_data
        .values_as_f32()
        .map(|h| h.is_finite().then_some(h))
        .collect();
    let (heights_m, voids_filled) = fill_voids(width, height, posts)
        .ok_or_else(|| IngestError::format(path, "every post is a void"))?;
    Ok(Heightfield {
        width,
        height,
        heights_m,
        north_lat_deg: grid.north_lat_deg,
        west_lon_deg: grid.west_lon_deg,
        lat_spacing_deg: grid.lat_spacing_deg,
        lon_spacing_deg: grid.lon_spacing_deg,
        datum,
        voids_filled,
        positions_deg: None,
        first_post: [0, 0],
        grid_posts: [width, height],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use exr::prelude::*;

    fn write_grid(path: &Path, w: usize, h: usize, height: impl Fn(usize, usize) -> f32 + Sync) {
        let channels = SpecificChannels::build()
            .with_channel("Y")
            .with_pixel_fn(|p: Vec2<usize>| (height(p.y(), p.x()),));
        Image::from_channels((w, h), channels)
            .write()
            .to_file(path)
            .expect("write EXR");
    }

    #[test]
    fn an_exr_grid_is_read_on_its_stated_posts_with_voids_filled() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("dem.exr");
        // A plane rising 2 m per column and 1 m per row southward, with one void.
        write_grid(&path, 6, 5, |r, c| {
            if (r, c) == (2, 3) {
                f32::NAN
            } else {
                100.0 + 2.0 * c as f32 + r as f32
            }
        });
        let grid = GridGeoreference {
            north_lat_deg: 35.01,
            west_lon_deg: -120.02,
            lat_spacing_deg: 0.001,
            lon_spacing_deg: 0.002,
        };
        let field = read_exr_elevation(&path, &grid, VerticalDatum::Wgs84Ellipsoid).expect("reads");
        assert_eq!((field.width, field.height, field.voids_filled), (6, 5, 1));
        assert_eq!(field.at(4, 5), 114.0);
        // The void is filled from its neighbours: on a plane, the plane.
        assert!((field.at(2, 3) - 108.0).abs() < 1e-4, "{}", field.at(2, 3));
        let (lat, lon) = field.post_position_deg(4, 5);
        assert!((lat - 35.006).abs() < 1e-12 && (lon - -120.01).abs() < 1e-12);
        let bad = GridGeoreference {
            lat_spacing_deg: 0.0,
            ..grid
        };
        assert!(read_exr_elevation(&path, &bad, VerticalDatum::Egm96)
            .expect_err("no spacing")
            .to_string()
            .contains("spacings"));
        std::fs::write(dir.path().join("not.exr"), b"not an image").expect("write");
        let err = read_exr_elevation(&dir.path().join("not.exr"), &grid, VerticalDatum::Egm96)
            .expect_err("garbage");
        assert!(err.to_string().contains("not.exr") && err.to_string().contains("EXR"));
    }
}

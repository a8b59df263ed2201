//! SRTM `.hgt`: a square grid of big-endian 16-bit heights, rows from north to south, named
//! by its south-west corner (`N00E006.hgt`); 1201 posts a side for 3 arc-seconds, 3601 for 1.
//! Heights are EGM96; −32768 marks a void.

use std::path::Path;

use super::{fill_voids, Heightfield, IngestError, VerticalDatum};

fn corner_from_name(name: &str) -> Option<(f64, f64)> {
    let upper = name.to_ascii_uppercase();
    let stem = upper.strip_suffix(".HGT")?;
    if stem.len() != 7 {
        return None;
    }
    let lat: f64 = stem[1..3].parse().ok()?;
    let lon: f64 = stem[4..7].parse().ok()?;
    let lat = match &stem[0..1] {
        "N" => lat,
        "S" => -lat,
        _ => return None,
    };
    let lon = match &stem[3..4] {
        "E" => lon,
        "W" => -lon,
        _ => return None,
    };
    Some((lat, lon))
}

/// Read an SRTM `.hgt` file; voids are filled by interpolation and counted.
pub fn read_hgt(path: &Path) -> Result<Heightfield, IngestError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (south, west) = corner_from_name(&name).ok_or_else(|| {
        IngestError::format(
            path,
            "an .hgt file is named by its south-west corner, like N00E006.hgt",
        )
    })?;
    let bytes = vanspr_files::read_regular(path).map_err(|source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let side = match bytes.len() {
        n if n == 1201 * 1201 * 2 => 1201,
        n if n == 3601 * 3601 * 2 => 3601,
        n => return Err(IngestError::format(path, format!("{n} bytes: an .hgt grid is 1201 or 3601 posts square (2,884,802 or 25,934,402 bytes)"))),
    };
    let posts: Vec<Option<f32>> = bytes
        .chunks_exact(2)
        .map(|b| i16::from_be_bytes([b[0], b[1]]))
        .map(|h| (h != -32768).then_some(h as f32))
        .collect();
    let (heights_m, voids_filled) = fill_voids(side, side, posts)
        .ok_or_else(|| IngestError::format(path, "every post is a void"))?;
    let spacing = 1.0 / (side - 1) as f64;
    Ok(Heightfield {
        width: side,
        height: side,
        heights_m,
        north_lat_deg: south + 1.0,
        west_lon_deg: west,
        lat_spacing_deg: spacing,
        lon_spacing_deg: spacing,
        datum: VerticalDatum::Egm96,
        voids_filled,
        positions_deg: None,
        first_post: [0, 0],
        grid_posts: [side, side],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_give_the_south_west_corner() {
        assert_eq!(corner_from_name("N00E006.hgt"), Some((0.0, 6.0)));
        assert_eq!(corner_from_name("s33w117.HGT"), Some((-33.0, -117.0)));
        assert_eq!(corner_from_name("dem.hgt"), None);
    }
}

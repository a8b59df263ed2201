//! A package's metadata validated in meaning, after its bytes: a package whose checksums hold
//! can still describe an impossible world (origin latitude 200, no terrain, a texel of 0 m),
//! which would otherwise surface as a blank render or a panic far from its cause.

use crate::metadata::{ImageryLayer, LodInfo, Metadata, ObjectInfo};
use crate::package::FORMAT_VERSION;

/// Heights of a world's origin that no terrain on Earth has (WGS-84 ellipsoidal, metres).
const ORIGIN_HEIGHT_RANGE_M: (f64, f64) = (-1_000.0, 10_000.0);

/// The first thing that makes `metadata` impossible, if any.
pub(crate) fn check(metadata: &Metadata) -> Result<(), String> {
    if metadata.format_version == 0 || metadata.format_version > FORMAT_VERSION {
        return Err(format!(
            "the metadata's format_version is {}; this program reads 1 to {FORMAT_VERSION}",
            metadata.format_version
        ));
    }
    check_origin(metadata.origin)?;
    check_terrain(&metadata.terrain)?;
    for (index, layer) in metadata.imagery_layers.iter().enumerate() {
        check_layer(layer).map_err(|why| format!("imagery layer {index}: {why}"))?;
    }
    for (index, object) in metadata.objects.iter().enumerate() {
        check_object(object).map_err(|why| format!("object {index}: {why}"))?;
    }
    Ok(())
}

fn check_origin([lat, lon, h]: [f64; 3]) -> Result<(), String> {
    let (low, high) = ORIGIN_HEIGHT_RANGE_M;
    if !(-90.0..=90.0).contains(&lat)
        || !(-180.0..=180.0).contains(&lon)
        || !(low..=high).contains(&h)
    {
        return Err(format!(
            "the origin ({lat}°, {lon}°, {h} m) is not a place on Earth's terrain (latitude within ±90°, longitude within ±180°, height {low} to {high} m)"
        ));
    }
    Ok(())
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn check_terrain(terrain: &[LodInfo]) -> Result<(), String> {
    if terrain.is_empty() {
        return Err("the package has no terrain tiles".into());
    }
    let finest = terrain.iter().map(|t| t.level).max().unwrap_or(0);
    for level in 0..=finest {
        if !terrain.iter().any(|t| t.level == level) {
            return Err(format!(
                "terrain level {level} has no tiles (levels run 0 to {finest})"
            ));
        }
    }
    for (index, tile) in terrain.iter().enumerate() {
        let [s, w, n, e] = tile.extent_ne_m;
        let numbers = [
            tile.max_error_m,
            tile.skirt_depth_m,
            tile.measured_error_m,
            s,
            w,
            n,
            e,
        ];
        let sound = all_finite(&numbers)
            && all_finite(&tile.center_ned_m)
            && s < n
            && w < e
            && tile.max_error_m >= 0.0
            && tile.skirt_triangles <= tile.triangles;
        if !sound {
            return Err(format!(
                "terrain tile {index} (level {}) has an impossible extent, error bound or skirt: {:?}",
                tile.level, tile
            ));
        }
    }
    Ok(())
}

fn check_layer(layer: &ImageryLayer) -> Result<(), String> {
    if !(layer.texel_m.is_finite() && layer.texel_m > 0.0) {
        return Err(format!("its texel size is {} m", layer.texel_m));
    }
    if !all_finite(&[layer.north_m, layer.west_m]) {
        return Err("its georeference is not finite".into());
    }
    let [width, height] = layer.size;
    let fits = |texels: usize, tiles: usize| {
        texels > 0
            && tiles
                .checked_mul(layer.tile_texels)
                .is_some_and(|t| t >= texels)
    };
    if !fits(width, layer.tiles[0]) || !fits(height, layer.tiles[1]) {
        return Err(format!(
            "{width}x{height} texels do not fit its {}x{} tiles of {}",
            layer.tiles[0], layer.tiles[1], layer.tile_texels
        ));
    }
    if let Some((texel_m, covered)) = layer.levels.iter().find(|(texel_m, covered)| {
        !(texel_m.is_finite() && *texel_m > 0.0 && (0.0..=1.0).contains(covered))
    }) {
        return Err(format!(
            "a level of {texel_m} m texels is {covered} covered"
        ));
    }
    Ok(())
}

fn check_object(object: &ObjectInfo) -> Result<(), String> {
    if !(object.base_h_m.is_finite() && all_finite(&object.center_ned_m)) {
        return Err(format!(
            "{:?} has a base that is not finite",
            object.spec.name
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tile() -> LodInfo {
        LodInfo {
            level: 0,
            tile: [0, 0],
            max_error_m: 1.0,
            skirt_depth_m: 2.0,
            skirt_triangles: 4,
            measured_error_m: 0.5,
            vertices: 4,
            triangles: 6,
            center_ned_m: [0.0; 3],
            extent_ne_m: [-10.0, -10.0, 10.0, 10.0],
        }
    }

    fn world() -> Metadata {
        Metadata {
            origin: [38.0, -122.0, 20.0],
            terrain: vec![tile()],
            ..Metadata::empty("w")
        }
    }

    fn layer() -> ImageryLayer {
        ImageryLayer {
            north_m: 0.0,
            west_m: 0.0,
            texel_m: 1.0,
            size: [20, 16],
            tile_texels: 16,
            tiles: [2, 1],
            levels: vec![(1.0, 1.0)],
            sources: vec![],
        }
    }

    #[test]
    fn a_sound_world_passes_and_each_impossibility_is_named() {
        assert_eq!(check(&world()), Ok(()));
        let mut with_layer = world();
        with_layer.imagery_layers = vec![layer()];
        assert_eq!(check(&with_layer), Ok(()));
        type Damage = Box<dyn Fn(&mut Metadata)>;
        let cases: Vec<(Damage, &str)> = vec![
            (Box::new(|m| m.origin[0] = 200.0), "not a place on Earth"),
            (Box::new(|m| m.origin[2] = f64::NAN), "not a place on Earth"),
            (Box::new(|m| m.terrain.clear()), "no terrain tiles"),
            (Box::new(|m| m.terrain[0].level = 1), "level 0 has no tiles"),
            (
                Box::new(|m| m.terrain[0].extent_ne_m[2] = -20.0),
                "impossible extent",
            ),
            (
                Box::new(|m| m.terrain[0].skirt_triangles = 7),
                "impossible extent",
            ),
            (Box::new(|m| m.format_version = 99), "format_version is 99"),
            (Box::new(|m| m.format_version = 0), "format_version is 0"),
            (
                Box::new(|m| {
                    m.imagery_layers = vec![ImageryLayer {
                        texel_m: 0.0,
                        ..layer()
                    }]
                }),
                "texel size is 0 m",
            ),
            (
                Box::new(|m| {
                    m.imagery_layers = vec![ImageryLayer {
                        tiles: [1, 1],
                        ..layer()
                    }]
                }),
                "do not fit",
            ),
            (
                Box::new(|m| {
                    m.imagery_layers = vec![ImageryLayer {
                        levels: vec![(1.0, 1.5)],
                        ..layer()
                    }]
                }),
                "1.5 covered",
            ),
        ];
        for (damage, expected) in cases {
            let mut m = world();
            damage(&mut m);
            let err = check(&m).expect_err(expected);
            assert!(err.contains(expected), "{err}");
        }
    }
}

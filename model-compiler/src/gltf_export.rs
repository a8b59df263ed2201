//! `vworld export PKG --gltf OUT.glb [--lod N]`: one terrain level as a binary glTF 2.0 file,
//! for Blender or any glTF viewer.
//!
//! glTF is right-handed with Y up, so the package's local NED metres map to x = east,
//! y = up, z = south (a proper rotation: triangles stay counter-clockwise seen from above,
//! which is glTF's front face from there). The level's centre goes into the node's translation
//! and the vertices stay f32 offsets, as in the package.

use vanspr_world::World;

use crate::BuildError;

/// Encode level `lod` of `world` (all its tiles, skirts included) as GLB bytes.
pub fn export_glb(world: &World, lod: usize) -> Result<Vec<u8>, BuildError> {
    let tiles = world.level(lod)?;
    if tiles.is_empty() {
        let levels = world
            .metadata
            .terrain
            .iter()
            .map(|t| t.level + 1)
            .max()
            .unwrap_or(0);
        return Err(BuildError::Invalid(format!(
            "level {lod} does not exist; the package has {levels} levels"
        )));
    }
    // One mesh: each tile's offsets moved to the level's first tile centre, in f64 first.
    let origin = tiles[0].0.center_ned_m;
    let gl = |v: [f64; 3]| [v[1] as f32, -v[2] as f32, -v[0] as f32];
    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    for (info, mesh) in &tiles {
        let base = positions.len() as u32;
        let shift = [0, 1, 2].map(|k| info.center_ned_m[k] - origin[k]);
        positions.extend(mesh.vertices.iter().map(|v| {
            gl([
                v[0] as f64 + shift[0],
                v[1] as f64 + shift[1],
                v[2] as f64 + shift[2],
            ])
        }));
        indices.extend(mesh.triangles.iter().flatten().map(|i| base + i));
    }
    let (mut min, mut max) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &positions {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    let mut bin: Vec<u8> = positions
        .iter()
        .flatten()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    let index_offset = bin.len();
    bin.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    let c = origin;
    let json = serde_json::json!({
        "asset": { "version": "2.0", "generator": concat!("vworld ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0, "name": format!("{} terrain level {lod}", world.metadata.name), "translation": [c[1], -c[2], -c[0]] }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1, "mode": 4 }] }],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": positions.len(), "type": "VEC3", "min": min, "max": max },
            { "bufferView": 1, "componentType": 5125, "count": indices.len(), "type": "SCALAR" }
        ],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": index_offset, "target": 34962 },
            { "buffer": 0, "byteOffset": index_offset, "byteLength": bin.len() - index_offset, "target": 34963 }
        ],
        "buffers": [{ "byteLength": bin.len() }]
    });
    let json_bytes = serde_json::to_vec(&json)
        .map_err(|e| BuildError::Invalid(format!("the glTF JSON cannot be written: {e}")))?;
    Ok(glb(json_bytes, bin))
}

/// The binary glTF container: a 12-byte header, then the JSON chunk (space-padded) and the
/// binary chunk (zero-padded), each to 4 bytes.
fn glb(mut json_bytes: Vec<u8>, mut bin: Vec<u8>) -> Vec<u8> {
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

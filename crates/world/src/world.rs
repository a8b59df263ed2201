//! Reading a package back as a world: the metadata and each level's mesh, validated.

use std::path::Path;

use crate::metadata::{LodInfo, Metadata};
use crate::package::{self, PackageError, Section};

/// One level of the terrain: f32 NED offsets from the level's centre, and counter-clockwise
/// triangles.
#[derive(Clone, Debug, PartialEq)]
pub struct TerrainMesh {
    /// Vertex positions.
    pub vertices: Vec<[f32; 3]>,
    /// Vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

/// A loaded world package.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// The metadata section.
    pub metadata: Metadata,
    /// Each terrain tile's mesh, in the order of `metadata.terrain`.
    pub tiles: Vec<TerrainMesh>,
    /// Each imagery level's luma and coverage, finest first.
    pub imagery: Vec<(Vec<u8>, Vec<u8>)>,
    /// Each object's mesh (f32 NED offsets from its base centre, triangles outward).
    pub objects: Vec<TerrainMesh>,
}

fn section<'a>(sections: &'a [Section], name: &str) -> Option<&'a [u8]> {
    sections
        .iter()
        .find(|s| s.name == name)
        .map(|s| s.bytes.as_slice())
}

impl World {
    /// The tiles of one level: (metadata, mesh) pairs.
    pub fn level(&self, level: usize) -> impl Iterator<Item = (&LodInfo, &TerrainMesh)> {
        self.metadata
            .terrain
            .iter()
            .zip(&self.tiles)
            .filter(move |(info, _)| info.level == level)
    }

    /// The terrain's local down coordinate at local north/east (metres), from the finest level
    /// (skirts excluded); None off the terrain.
    pub fn terrain_down_at(&self, north_m: f64, east_m: f64) -> Option<f64> {
        let finest = self.metadata.terrain.iter().map(|t| t.level).max()?;
        for (info, mesh) in self.level(finest) {
            let [n0, e0, n1, e1] = info.extent_ne_m;
            if !(n0..=n1).contains(&north_m) || !(e0..=e1).contains(&east_m) {
                continue;
            }
            let (pn, pe) = (
                north_m - info.center_ned_m[0],
                east_m - info.center_ned_m[1],
            );
            let surface = mesh.triangles.len() - info.skirt_triangles;
            for t in &mesh.triangles[..surface] {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize].map(f64::from));
                let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
                if det.abs() < 1e-12 {
                    continue;
                }
                let l1 = ((pn - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (pe - a[1])) / det;
                let l2 = ((b[0] - a[0]) * (pe - a[1]) - (pn - a[0]) * (b[1] - a[1])) / det;
                let l0 = 1.0 - l1 - l2;
                if l0 >= -1e-9 && l1 >= -1e-9 && l2 >= -1e-9 {
                    return Some(info.center_ned_m[2] + l0 * a[2] + l1 * b[2] + l2 * c[2]);
                }
            }
        }
        None
    }

    /// Open and validate a package: checksums, metadata, and every mesh's sizes and indices.
    pub fn open(path: &Path) -> Result<Self, PackageError> {
        let sections = package::read(path)?;
        let corrupt = |m: String| PackageError::Corrupt {
            path: path.to_path_buf(),
            message: m,
        };
        let meta_bytes =
            section(&sections, "metadata").ok_or_else(|| corrupt("no metadata section".into()))?;
        let metadata: Metadata =
            serde_json::from_slice(meta_bytes).map_err(|e| corrupt(format!("metadata: {e}")))?;
        let mut tiles = Vec::new();
        let meshes = metadata
            .terrain
            .iter()
            .map(|t| ("terrain", t.vertices, t.triangles))
            .chain(
                metadata
                    .objects
                    .iter()
                    .map(|o| ("object", o.vertices, o.triangles)),
            );
        let mut counters = std::collections::BTreeMap::new();
        for (kind, vertex_count, triangle_count) in meshes {
            let counter = counters.entry(kind).or_insert(0usize);
            let level = *counter;
            *counter += 1;
            let v = section(&sections, &format!("{kind}/{level}/vertices"))
                .ok_or_else(|| corrupt(format!("{kind} {level} has no vertices")))?;
            let t = section(&sections, &format!("{kind}/{level}/triangles"))
                .ok_or_else(|| corrupt(format!("{kind} {level} has no triangles")))?;
            if v.len() != vertex_count * 12 || t.len() != triangle_count * 12 {
                return Err(corrupt(format!("{kind} {level}: {} vertex and {} triangle bytes for {vertex_count} vertices and {triangle_count} triangles", v.len(), t.len())));
            }
            let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            let u = |c: &[u8]| u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            let vertices: Vec<[f32; 3]> = v
                .chunks_exact(12)
                .map(|c| [f(&c[0..4]), f(&c[4..8]), f(&c[8..12])])
                .collect();
            let triangles: Vec<[u32; 3]> = t
                .chunks_exact(12)
                .map(|c| [u(&c[0..4]), u(&c[4..8]), u(&c[8..12])])
                .collect();
            if let Some(bad) = triangles
                .iter()
                .flatten()
                .find(|i| **i as usize >= vertices.len())
            {
                return Err(corrupt(format!(
                    "{kind} {level}: triangle index {bad} beyond {} vertices",
                    vertices.len()
                )));
            }
            if vertices.iter().flatten().any(|x| !x.is_finite()) {
                return Err(corrupt(format!("{kind} {level}: a vertex is not finite")));
            }
            tiles.push(TerrainMesh {
                vertices,
                triangles,
            });
        }
        let mut imagery = Vec::new();
        for (k, (w, h, _, _)) in metadata
            .imagery
            .iter()
            .flat_map(|i| i.levels.iter())
            .enumerate()
        {
            let gray = section(&sections, &format!("imagery/{k}/gray"))
                .ok_or_else(|| corrupt(format!("imagery level {k} has no gray section")))?;
            let coverage = section(&sections, &format!("imagery/{k}/coverage"))
                .ok_or_else(|| corrupt(format!("imagery level {k} has no coverage section")))?;
            if gray.len() != w * h || coverage.len() != w * h {
                return Err(corrupt(format!(
                    "imagery level {k}: {} and {} bytes for {w}x{h} texels",
                    gray.len(),
                    coverage.len()
                )));
            }
            imagery.push((gray.to_vec(), coverage.to_vec()));
        }
        let objects = tiles.split_off(metadata.terrain.len());
        Ok(Self {
            metadata,
            tiles,
            imagery,
            objects,
        })
    }
}

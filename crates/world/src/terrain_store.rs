//! A world's terrain meshes: in memory (a world built or changed in memory, a package read
//! from bytes), or paged in from the package's files as the views and the flight need them,
//! kept in the world's page cache with its imagery and map index, within one memory budget.
//! A paged mesh is checked when it is read: its sections against their CRC-32s, its counts
//! against the metadata, its indices in range and its vertices finite and on its tile.

use std::sync::Arc;

use crate::metadata::LodInfo;
use crate::package::PackageError;
use crate::page_cache::{PageCache, PageKey};
use crate::section_files::{SectionAt, SectionFiles};
use crate::world::TerrainMesh;

/// How far a terrain vertex may lie above or below its tile's centre, metres: more than
/// Earth's relief from the Mariana Trench to Everest.
const MOST_RELIEF_M: f32 = 20_000.0;
/// How far an object's vertex may lie from its base, metres.
const MOST_OBJECT_REACH_M: f32 = 5_000.0;
/// How far outside its tile's extent a terrain vertex may lie, metres: f32 rounding of the
/// offsets, with room to spare.
const EXTENT_SLACK_M: f64 = 1.0;

/// A world's terrain tiles' meshes, in the order of `metadata.terrain`: held in memory, or
/// paged (`pager`) with none held here.
#[derive(Clone, Debug)]
pub struct TerrainTiles {
    resident: Vec<Arc<TerrainMesh>>,
    pager: Option<Arc<Pager>>,
}

/// Paged meshes: each tile's vertex and triangle sections, its metadata entry, and the
/// world's page cache.
#[derive(Debug)]
struct Pager {
    files: Arc<SectionFiles>,
    sections: Vec<[SectionAt; 2]>,
    infos: Vec<LodInfo>,
    cache: Arc<PageCache>,
}

impl TerrainTiles {
    /// Meshes held in memory.
    pub fn resident(meshes: Vec<TerrainMesh>) -> Self {
        Self {
            resident: meshes.into_iter().map(Arc::new).collect(),
            pager: None,
        }
    }

    /// The meshes of `tiles` paged from `files` into `cache`. Refuses, naming `files`'
    /// package, a tile whose sections are missing or not of the sizes its entry states; `find`
    /// gives a paged section's place by name.
    pub(crate) fn paged(
        files: Arc<SectionFiles>,
        tiles: &[LodInfo],
        cache: Arc<PageCache>,
        find: &dyn Fn(&str) -> Option<SectionAt>,
        corrupt: impl Fn(String) -> PackageError,
    ) -> Result<Self, PackageError> {
        let mut sections = Vec::with_capacity(tiles.len());
        for (k, info) in tiles.iter().enumerate() {
            let mut at = Vec::with_capacity(2);
            for (part, count) in [("vertices", info.vertices), ("triangles", info.triangles)] {
                let name = format!("terrain/{k}/{part}");
                let place =
                    find(&name).ok_or_else(|| corrupt(format!("terrain {k} has no {part}")))?;
                if files.len_of(place) != count as u64 * 12 {
                    return Err(corrupt(format!(
                        "{name}: {} bytes for {count} {part}",
                        files.len_of(place)
                    )));
                }
                at.push(place);
            }
            sections.push([at[0], at[1]]);
        }
        Ok(Self {
            resident: Vec::new(),
            pager: Some(Arc::new(Pager {
                files,
                sections,
                infos: tiles.to_vec(),
                cache,
            })),
        })
    }

    /// How many tiles.
    pub fn len(&self) -> usize {
        match &self.pager {
            Some(pager) => pager.sections.len(),
            None => self.resident.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Tile `index`'s mesh, read from the files if it is not held (and pages least recently
    /// used dropped where the budget needs it). None where there is no such tile; an error,
    /// naming the file and the section, where its bytes are damaged.
    pub fn mesh(&self, index: usize) -> Result<Option<Arc<TerrainMesh>>, PackageError> {
        match &self.pager {
            Some(pager) => pager.mesh(index),
            None => Ok(self.resident.get(index).cloned()),
        }
    }

    /// Every mesh, read (for the simulator and tools that change or export the whole terrain;
    /// a flight reads the tiles its views need).
    pub fn all(&self) -> Result<Vec<Arc<TerrainMesh>>, PackageError> {
        (0..self.len())
            .map(|k| Ok(self.mesh(k)?.unwrap_or_default()))
            .collect()
    }

    /// The meshes held in memory, to change (paged ones read first, and held from then on).
    pub fn make_resident(&mut self) -> Result<&mut Vec<Arc<TerrainMesh>>, PackageError> {
        if self.pager.is_some() {
            self.resident = self.all()?;
            self.pager = None;
        }
        Ok(&mut self.resident)
    }
}

impl PartialEq for TerrainTiles {
    /// The same meshes (paged ones read to compare; unreadable ones differ).
    fn eq(&self, other: &Self) -> bool {
        matches!((self.all(), other.all()), (Ok(a), Ok(b)) if a == b)
    }
}

impl Pager {
    fn mesh(&self, index: usize) -> Result<Option<Arc<TerrainMesh>>, PackageError> {
        let (Some(places), Some(info)) = (self.sections.get(index), self.infos.get(index)) else {
            return Ok(None);
        };
        self.cache
            .get(PageKey::TerrainTile(index), || {
                let bytes = self.files.read(places)?;
                let mesh = decode_mesh(
                    ("terrain", index),
                    [bytes.get(0), bytes.get(1)],
                    [info.vertices, info.triangles],
                    Some(info),
                )
                .map_err(|why| self.files.corrupt(places[0], why))?;
                let size = mesh.vertices.len() * 12 + mesh.triangles.len() * 12;
                Ok((mesh, size))
            })
            .map(Some)
    }
}

/// A mesh from its vertex and triangle sections (`kind` and index name it in errors): the
/// byte counts those of `counts` (vertices, triangles), every index in range, every vertex
/// finite and where its mesh can be: inside its terrain tile's extent (and within
/// [`MOST_RELIEF_M`] vertically), or within [`MOST_OBJECT_REACH_M`] of its object's base.
pub(crate) fn decode_mesh(
    (kind, index): (&str, usize),
    [v, t]: [&[u8]; 2],
    [vertex_count, triangle_count]: [usize; 2],
    tile: Option<&LodInfo>,
) -> Result<TerrainMesh, String> {
    if v.len() != vertex_count * 12 || t.len() != triangle_count * 12 {
        return Err(format!("{kind} {index}: {} vertex and {} triangle bytes for {vertex_count} vertices and {triangle_count} triangles", v.len(), t.len()));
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
        return Err(format!(
            "{kind} {index}: triangle index {bad} beyond {} vertices",
            vertices.len()
        ));
    }
    if vertices.iter().flatten().any(|x| !x.is_finite()) {
        return Err(format!("{kind} {index}: a vertex is not finite"));
    }
    if let Some(far) = vertices.iter().find(|v| !within_bounds(v, tile)) {
        return Err(format!(
            "{kind} {index}: the vertex {far:?} m (from its centre) lies {}: the mesh is damaged or not this world's",
            match tile {
                Some(t) => format!(
                    "outside its tile's extent {:?} m or further than {MOST_RELIEF_M} m up or down",
                    t.extent_ne_m
                ),
                None => format!("further than {MOST_OBJECT_REACH_M} m from the object's base"),
            }
        ));
    }
    Ok(TerrainMesh {
        vertices,
        triangles,
    })
}

/// Whether an offset vertex lies where its mesh can (`decode_mesh`).
fn within_bounds(vertex: &[f32; 3], tile: Option<&LodInfo>) -> bool {
    match tile {
        Some(info) => {
            let [s, w, n, e] = info.extent_ne_m;
            let north = info.center_ned_m[0] + f64::from(vertex[0]);
            let east = info.center_ned_m[1] + f64::from(vertex[1]);
            (s - EXTENT_SLACK_M..=n + EXTENT_SLACK_M).contains(&north)
                && (w - EXTENT_SLACK_M..=e + EXTENT_SLACK_M).contains(&east)
                && vertex[2].abs() <= MOST_RELIEF_M
        }
        None => vertex.iter().all(|x| x.abs() <= MOST_OBJECT_REACH_M),
    }
}

//! A world's terrain on the device, by need: a tile's mesh is uploaded the first time a view
//! draws it (read from the world, which pages it from the package), and the tiles least
//! recently drawn are dropped when the device holds more than its budget, never one the
//! views being drawn need. So the device holds the terrain the views see, not the world's.

use std::sync::Arc;

use nalgebra::Vector3;
use vanspr_world::metadata::LodInfo;
use vanspr_world::{TerrainMesh, TerrainTiles};
use wgpu::util::DeviceExt;

use crate::RenderError;

/// A mesh on the device: vertex and index buffers, and its centre in the local frame.
pub(crate) struct GpuMesh {
    pub vertices: wgpu::Buffer,
    pub indices: wgpu::Buffer,
    pub index_count: u32,
    pub center_local_m: Vector3<f64>,
}

impl GpuMesh {
    /// `mesh` (offsets from `center`) uploaded, named `label`.
    pub fn upload(
        device: &wgpu::Device,
        label: &str,
        mesh: &TerrainMesh,
        center: [f64; 3],
    ) -> Self {
        Self {
            vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(&mesh.vertices),
                usage: wgpu::BufferUsages::VERTEX,
            }),
            indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(&mesh.triangles),
                usage: wgpu::BufferUsages::INDEX,
            }),
            index_count: (mesh.triangles.len() * 3) as u32,
            center_local_m: Vector3::from(center),
        }
    }
}

/// What the device holds of the terrain, for reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TerrainOnDevice {
    /// Bytes of meshes held now.
    pub bytes: usize,
    /// The most bytes held at once.
    pub peak_bytes: usize,
    /// Tiles uploaded since the start (again after being dropped).
    pub uploads: usize,
}

/// The terrain's tiles on the device.
pub(crate) struct DeviceTerrain {
    tiles: TerrainTiles,
    centers: Vec<[f64; 3]>,
    /// Each tile's mesh on the device, its bytes and when a view last drew it.
    held: Vec<Option<(GpuMesh, usize, u64)>>,
    budget_bytes: usize,
    clock: u64,
    stats: TerrainOnDevice,
}

fn mesh_bytes(mesh: &TerrainMesh) -> usize {
    (mesh.vertices.len() + mesh.triangles.len()) * 12
}

impl DeviceTerrain {
    /// The terrain of `tiles` (entries `infos`), none on the device yet, within
    /// `budget_bytes`.
    pub fn new(tiles: TerrainTiles, infos: &[LodInfo], budget_bytes: usize) -> Self {
        Self {
            held: (0..tiles.len()).map(|_| None).collect(),
            tiles,
            centers: infos.iter().map(|i| i.center_ned_m).collect(),
            budget_bytes,
            clock: 0,
            stats: TerrainOnDevice::default(),
        }
    }

    /// The world's meshes the views read from.
    pub fn tiles(&self) -> &TerrainTiles {
        &self.tiles
    }

    /// Put every tile of `needed` on the device (reading those it does not hold), mark them
    /// drawn now, then drop the least recently drawn others while over the budget.
    pub fn hold(&mut self, device: &wgpu::Device, needed: &[usize]) -> Result<(), RenderError> {
        self.clock += 1;
        for &i in needed {
            let (Some(slot), Some(&center)) = (self.held.get_mut(i), self.centers.get(i)) else {
                continue;
            };
            match slot {
                Some((_, _, used)) => *used = self.clock,
                None => {
                    let mesh: Arc<TerrainMesh> = self.tiles.mesh(i)?.unwrap_or_default();
                    let bytes = mesh_bytes(&mesh);
                    *slot = Some((
                        GpuMesh::upload(device, "tile", &mesh, center),
                        bytes,
                        self.clock,
                    ));
                    self.stats.bytes += bytes;
                    self.stats.uploads += 1;
                }
            }
        }
        self.stats.peak_bytes = self.stats.peak_bytes.max(self.stats.bytes);
        while self.stats.bytes > self.budget_bytes {
            let oldest = self
                .held
                .iter()
                .enumerate()
                .filter_map(|(k, h)| h.as_ref().map(|(_, b, used)| (k, *b, *used)))
                .filter(|(_, _, used)| *used < self.clock)
                .min_by_key(|(_, _, used)| *used);
            let Some((k, bytes, _)) = oldest else { break };
            self.held[k] = None;
            self.stats.bytes -= bytes;
        }
        Ok(())
    }

    /// Tile `i` on the device, where [`DeviceTerrain::hold`] put it.
    pub fn get(&self, i: usize) -> Option<&GpuMesh> {
        self.held.get(i)?.as_ref().map(|(mesh, _, _)| mesh)
    }

    /// What the device holds, for reports.
    pub fn on_device(&self) -> TerrainOnDevice {
        self.stats
    }
}

//! Which terrain tiles to draw for a view: frustum culling and level-of-detail selection by
//! screen-space error, over the package's quadtree of tiles (as 3D Tiles refines: a tile is
//! replaced by its children while its geometric error would span more than the allowed pixels).

use std::sync::OnceLock;

use nalgebra::Vector3;
use vanspr_camera::Camera;
use vanspr_world::metadata::LodInfo;
use vanspr_world::{PackageError, TerrainMesh, TerrainTiles};

use crate::pose::ViewPose;

/// A tile's place in the quadtree.
#[derive(Clone, Debug, PartialEq)]
pub struct TileNode {
    /// Level of detail, 0 the coarsest.
    pub level: usize,
    /// Geometric error (the level's stated bound), metres.
    pub error_m: f64,
    /// Tiles of the next level inside this one.
    pub children: Vec<usize>,
}

/// The quadtree of a world's tiles: one node per tile, in the package's tile order, and the
/// roots (the coarsest level's tiles). Each tile's box is found from its mesh the first time
/// a view reaches it, so that a world's meshes are read as its views need them.
#[derive(Debug)]
pub struct TileTree {
    /// Every tile.
    pub nodes: Vec<TileNode>,
    /// The coarsest tiles.
    pub roots: Vec<usize>,
    /// Each tile's centre, local NED metres (its mesh's offsets are from it).
    centers: Vec<Vector3<f64>>,
    /// Each tile's axis-aligned box (skirts included), local NED min and max, once found.
    boxes: Vec<OnceLock<(Vector3<f64>, Vector3<f64>)>>,
}

/// A mesh's axis-aligned box in the local frame (min and max corners), its offsets taken from
/// `center`; the centre alone for an empty mesh.
pub fn mesh_box(center: &Vector3<f64>, mesh: &TerrainMesh) -> (Vector3<f64>, Vector3<f64>) {
    if mesh.vertices.is_empty() {
        return (*center, *center);
    }
    let mut min_m = Vector3::repeat(f64::INFINITY);
    let mut max_m = Vector3::repeat(f64::NEG_INFINITY);
    for v in &mesh.vertices {
        let p = center + Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        min_m = min_m.inf(&p);
        max_m = max_m.sup(&p);
    }
    (min_m, max_m)
}

impl TileTree {
    /// The tree of a package's tiles. A child belongs to the coarser tile whose north/east
    /// extent holds its centre, so any tiling that nests works.
    pub fn new(infos: &[LodInfo]) -> Self {
        let mut nodes: Vec<TileNode> = infos
            .iter()
            .map(|info| TileNode {
                level: info.level,
                error_m: info.max_error_m,
                children: Vec::new(),
            })
            .collect();
        let finest = infos.iter().map(|i| i.level).max().unwrap_or(0);
        for level in 1..=finest {
            for child in (0..infos.len()).filter(|&i| infos[i].level == level) {
                let [n0, e0, n1, e1] = infos[child].extent_ne_m;
                let (n, e) = ((n0 + n1) / 2.0, (e0 + e1) / 2.0);
                let parent = (0..infos.len()).find(|&p| {
                    let [pn0, pe0, pn1, pe1] = infos[p].extent_ne_m;
                    infos[p].level == level - 1
                        && (pn0..=pn1).contains(&n)
                        && (pe0..=pe1).contains(&e)
                });
                if let Some(parent) = parent {
                    nodes[parent].children.push(child);
                }
            }
        }
        let roots = (0..infos.len()).filter(|&i| infos[i].level == 0).collect();
        Self {
            nodes,
            roots,
            centers: infos
                .iter()
                .map(|i| Vector3::from(i.center_ned_m))
                .collect(),
            boxes: (0..infos.len()).map(|_| OnceLock::new()).collect(),
        }
    }

    /// Tile `i`'s box, from its mesh in `terrain` the first time.
    fn tile_box(
        &self,
        i: usize,
        terrain: &TerrainTiles,
    ) -> Result<(Vector3<f64>, Vector3<f64>), PackageError> {
        if let Some(b) = self.boxes[i].get() {
            return Ok(*b);
        }
        let mesh = terrain.mesh(i)?.unwrap_or_default();
        Ok(*self.boxes[i].get_or_init(|| mesh_box(&self.centers[i], &mesh)))
    }

    /// The tiles of `terrain` to draw from `pose`: every visible part of the world once, each
    /// at the coarsest level whose error spans at most `max_error_px` pixels at the box's
    /// nearest point. Reads (for their boxes) the meshes of the tiles it reaches that no view
    /// reached before; an error names a damaged one.
    pub fn select(
        &self,
        pose: &ViewPose,
        camera: &Camera,
        max_error_px: f64,
        terrain: &TerrainTiles,
    ) -> Result<Vec<usize>, PackageError> {
        let mut chosen = Vec::new();
        let mut stack: Vec<usize> = self.roots.clone();
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i];
            let (min_m, max_m) = self.tile_box(i, terrain)?;
            if !box_may_be_visible(pose, camera, &min_m, &max_m) {
                continue;
            }
            let distance_m = distance_to_box(&pose.eye_local_m, &min_m, &max_m).max(1e-3);
            let error_px = node.error_m * camera.fu.max(camera.fv) / distance_m;
            if error_px > max_error_px && !node.children.is_empty() {
                stack.extend(&node.children);
            } else {
                chosen.push(i);
            }
        }
        chosen.sort_unstable();
        Ok(chosen)
    }
}

fn distance_to_box(p: &Vector3<f64>, min_m: &Vector3<f64>, max_m: &Vector3<f64>) -> f64 {
    let nearest = p.sup(min_m).inf(max_m);
    (p - nearest).norm()
}

/// False only when the box is certainly outside the view: all eight corners behind the
/// camera, or all beyond one side of the image.
pub fn box_may_be_visible(
    pose: &ViewPose,
    camera: &Camera,
    min_m: &Vector3<f64>,
    max_m: &Vector3<f64>,
) -> bool {
    let [w, h] = [camera.size[0] as f64, camera.size[1] as f64];
    // Image bounds as slopes x/z and y/z, with half a pixel of margin.
    let (left, right) = (
        (-0.5 - camera.cu) / camera.fu,
        (w - 0.5 - camera.cu) / camera.fu,
    );
    let (top, bottom) = (
        (-0.5 - camera.cv) / camera.fv,
        (h - 0.5 - camera.cv) / camera.fv,
    );
    let corners: Vec<Vector3<f64>> = (0..8)
        .map(|k| {
            let p = Vector3::new(
                if k & 1 == 0 { min_m.x } else { max_m.x },
                if k & 2 == 0 { min_m.y } else { max_m.y },
                if k & 4 == 0 { min_m.z } else { max_m.z },
            );
            pose.to_camera(&p)
        })
        .collect();
    let all = |f: &dyn Fn(&Vector3<f64>) -> bool| corners.iter().all(f);
    !(all(&|c| c.z <= 0.0)
        || all(&|c| c.x < left * c.z)
        || all(&|c| c.x > right * c.z)
        || all(&|c| c.y < top * c.z)
        || all(&|c| c.y > bottom * c.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn tile(level: usize, extent: [f64; 4], error_m: f64) -> (LodInfo, TerrainMesh) {
        let center = [
            (extent[0] + extent[2]) / 2.0,
            (extent[1] + extent[3]) / 2.0,
            0.0,
        ];
        let (hn, he) = (
            ((extent[2] - extent[0]) / 2.0) as f32,
            ((extent[3] - extent[1]) / 2.0) as f32,
        );
        let mesh = TerrainMesh {
            vertices: vec![[-hn, -he, 0.0], [hn, he, 0.0]],
            triangles: vec![],
        };
        let info = LodInfo {
            level,
            tile: [0, 0],
            max_error_m: error_m,
            skirt_depth_m: 0.0,
            skirt_triangles: 0,
            measured_error_m: 0.0,
            vertices: 2,
            triangles: 0,
            center_ned_m: center,
            extent_ne_m: extent,
        };
        (info, mesh)
    }

    /// A 2 km square: one coarse tile (8 m error) over four fine ones (1 m).
    fn tree() -> (TileTree, TerrainTiles) {
        let mut tiles = vec![tile(0, [0.0, 0.0, 2000.0, 2000.0], 8.0)];
        for (n, e) in [(0.0, 0.0), (0.0, 1000.0), (1000.0, 0.0), (1000.0, 1000.0)] {
            tiles.push(tile(1, [n, e, n + 1000.0, e + 1000.0], 1.0));
        }
        let (infos, meshes): (Vec<_>, Vec<_>) = tiles.into_iter().unzip();
        (TileTree::new(&infos), TerrainTiles::resident(meshes))
    }

    fn nadir(eye: Vector3<f64>) -> ViewPose {
        // Camera z down, x east, y south: looking straight down, image up is north.
        ViewPose {
            eye_local_m: eye,
            rot_cam_to_local: Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        }
    }

    fn camera() -> Camera {
        Camera {
            fu: 1000.0,
            fv: 1000.0,
            cu: 399.5,
            cv: 299.5,
            k: [0.0; 3],
            p: [0.0; 2],
            size: [800, 600],
        }
    }

    #[test]
    fn the_tree_nests_the_fine_tiles_under_the_coarse_one() {
        let (t, _) = tree();
        assert_eq!(t.roots, vec![0]);
        assert_eq!(t.nodes[0].children, vec![1, 2, 3, 4]);
    }

    #[test]
    fn high_views_take_the_coarse_tile_and_low_views_refine_only_what_they_see() {
        let (t, terrain) = tree();
        let select = |pose: &ViewPose| t.select(pose, &camera(), 1.0, &terrain).expect("resident");
        // 20 km up, 8 m of error is 0.4 px: the coarse tile.
        assert_eq!(
            select(&nadir(Vector3::new(1000.0, 1000.0, -20_000.0))),
            vec![0]
        );
        // 300 m over the south-west quarter's centre: the footprint (240 m x 180 m) lies in
        // that quarter alone, so only it is drawn, at the fine level.
        assert_eq!(select(&nadir(Vector3::new(500.0, 500.0, -300.0))), vec![1]);
        // Looking up at the sky, the ground is behind the camera.
        let up = ViewPose {
            eye_local_m: Vector3::new(500.0, 500.0, -300.0),
            rot_cam_to_local: Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0),
        };
        assert!(select(&up).is_empty());
    }
}

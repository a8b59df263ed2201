//! The truth world's finest terrain: two levels below the model's finest, of regular grids
//! that carry the relief the model's grid averages away (`crate::relief`).
//!
//! Each finest model tile is cut into grids of about 600 m: first at eight lattice steps
//! without relief, then, where the world has imagery, at the relief's own lattice with it.
//! Heights are the model tile's surface, interpolated in its triangles, plus the relief. The
//! model's levels keep their meshes; their stated bounds grow by the largest relief, and a
//! coarse grid's bound is its dense grid's largest relief, so that the renderer's level
//! selection draws the relief wherever it would span a pixel and not beyond.

use vanspr_world::metadata::LodInfo;
use vanspr_world::{barycentric_ne, TerrainMesh, World};

use crate::relief::ReliefField;

/// Where the truth grid is coarse, its spacing in relief lattice steps.
const COARSE_STEPS: f64 = 8.0;

/// Grid lines from `lo` to `hi`: both ends and every lattice line `origin + k * step` between
/// them, less those within a quarter step of an end (no sliver cells).
fn grid_lines(lo: f64, hi: f64, origin: f64, step: f64) -> Vec<f64> {
    let mut lines = vec![lo];
    let mut k = ((lo - origin) / step).floor() + 1.0;
    loop {
        let x = origin + k * step;
        if x > hi - 0.25 * step {
            break;
        }
        if x > lo + 0.25 * step {
            lines.push(x);
        }
        k += 1.0;
    }
    lines.push(hi);
    lines
}

/// The first index with `lines[i] >= x`.
fn first_at_or_after(lines: &[f64], x: f64) -> usize {
    lines.partition_point(|l| *l < x)
}

/// Local down coordinates of the model tile's surface at every node of the grid `norths` x
/// `easts` (row-major, rows north), by barycentric interpolation in its triangles. A node
/// that no triangle holds (rounding on the border) takes the triangle it is least outside.
fn surface_down(info: &LodInfo, mesh: &TerrainMesh, norths: &[f64], easts: &[f64]) -> Vec<f64> {
    let surface = &mesh.triangles[..mesh.triangles.len() - info.skirt_triangles];
    let corner = |i: u32| {
        let v = mesh.vertices[i as usize];
        [
            info.center_ned_m[0] + v[0] as f64,
            info.center_ned_m[1] + v[1] as f64,
            info.center_ned_m[2] + v[2] as f64,
        ]
    };
    let barycentric = |t: &[u32; 3], n: f64, e: f64| {
        let [a, b, c] = t.map(corner);
        let l = barycentric_ne(&a, &b, &c, n, e)?;
        Some((l, l[0] * a[2] + l[1] * b[2] + l[2] * c[2]))
    };
    let cols = easts.len();
    let mut down = vec![f64::NAN; norths.len() * cols];
    for t in surface {
        let [a, b, c] = t.map(corner);
        let (n_lo, n_hi) = (a[0].min(b[0]).min(c[0]), a[0].max(b[0]).max(c[0]));
        let (e_lo, e_hi) = (a[1].min(b[1]).min(c[1]), a[1].max(b[1]).max(c[1]));
        let (r0, r1) = (
            first_at_or_after(norths, n_lo - 1e-6),
            first_at_or_after(norths, n_hi + 1e-6),
        );
        let (c0, c1) = (
            first_at_or_after(easts, e_lo - 1e-6),
            first_at_or_after(easts, e_hi + 1e-6),
        );
        for (r, n) in norths.iter().enumerate().take(r1).skip(r0) {
            for (c, e) in easts.iter().enumerate().take(c1).skip(c0) {
                let i = r * cols + c;
                if !down[i].is_nan() {
                    continue;
                }
                if let Some((l, d)) = barycentric(t, *n, *e) {
                    if l.iter().all(|x| *x >= -1e-9) {
                        down[i] = d;
                    }
                }
            }
        }
    }
    for (i, d) in down.iter_mut().enumerate().filter(|(_, d)| d.is_nan()) {
        let (n, e) = (norths[i / cols], easts[i % cols]);
        *d = surface
            .iter()
            .filter_map(|t| barycentric(t, n, e))
            .max_by(|x, y| {
                let least = |l: &[f64; 3]| l.iter().copied().fold(f64::INFINITY, f64::min);
                least(&x.0).total_cmp(&least(&y.0))
            })
            .map(|(_, d)| d)
            .unwrap_or(info.center_ned_m[2]);
    }
    down
}

/// Where a truth tile's relief comes from: the field, and its weight at a north/east (0
/// under objects, 1 in the open).
pub struct Relief<'a> {
    /// The relief.
    pub field: &'a ReliefField,
    /// Its weight.
    pub weight: &'a dyn Fn(f64, f64) -> f64,
}

/// Two triangles a cell of a `rows` x `cols` vertex grid, then a skirt `skirt_depth_m` deep
/// down every border edge (its lowered vertices appended to `vertices`); the triangles, and
/// how many of them are the surface's.
fn grid_triangles_with_skirts(
    vertices: &mut Vec<[f32; 3]>,
    rows: usize,
    cols: usize,
    skirt_depth_m: f64,
) -> (Vec<[u32; 3]>, usize) {
    let at = |r: usize, c: usize| (r * cols + c) as u32;
    let last_row = rows - 1;
    let mut triangles = Vec::with_capacity(2 * last_row * (cols - 1));
    for r in 0..last_row {
        for c in 0..cols - 1 {
            triangles.push([at(r, c), at(r, c + 1), at(r + 1, c + 1)]);
            triangles.push([at(r, c), at(r + 1, c + 1), at(r + 1, c)]);
        }
    }
    let border: Vec<(u32, u32)> = (0..cols - 1)
        .map(|c| (at(0, c), at(0, c + 1)))
        .chain((0..cols - 1).map(|c| (at(last_row, c + 1), at(last_row, c))))
        .chain((0..last_row).map(|r| (at(r + 1, 0), at(r, 0))))
        .chain((0..last_row).map(|r| (at(r, cols - 1), at(r + 1, cols - 1))))
        .collect();
    let surface_triangles = triangles.len();
    for (i, j) in border {
        let lowered = |v: [f32; 3]| [v[0], v[1], v[2] + skirt_depth_m as f32];
        let (vi, vj) = (vertices[i as usize], vertices[j as usize]);
        let (i2, j2) = (vertices.len() as u32, vertices.len() as u32 + 1);
        vertices.push(lowered(vi));
        vertices.push(lowered(vj));
        triangles.push([i, j2, j]);
        triangles.push([i, i2, j2]);
    }
    (triangles, surface_triangles)
}

/// A regular grid over `extent` ([min north, min east, max north, max east]) at `step`
/// (lines on the relief's lattice), heights from the model tile `parent` plus `relief`, with
/// skirts hung deep enough for any neighbour (`largest_relief_m`, the lattice's largest); and the
/// largest relief it carries.
fn grid_tile(
    parent: (&LodInfo, &TerrainMesh),
    extent: [f64; 4],
    step: f64,
    lattice: &ReliefField,
    relief: Option<&Relief>,
    largest_relief_m: f64,
) -> (LodInfo, TerrainMesh, f64) {
    let (info, mesh) = parent;
    let [n0, e0, n1, e1] = extent;
    let norths = grid_lines(n0, n1, lattice.north0_m, step);
    let easts = grid_lines(e0, e1, lattice.east0_m, step);
    let cols = easts.len();
    let mut down = surface_down(info, mesh, &norths, &easts);
    let mut relief_m: f64 = 0.0;
    if let Some(relief) = relief {
        for (i, d) in down.iter_mut().enumerate() {
            let (n, e) = (norths[i / cols], easts[i % cols]);
            let up = relief.field.up_at(n, e) * (relief.weight)(n, e);
            *d -= up;
            relief_m = relief_m.max(up.abs());
        }
    }
    let center = [
        0.5 * (n0 + n1),
        0.5 * (e0 + e1),
        down.iter().sum::<f64>() / down.len() as f64,
    ];
    let mut vertices: Vec<[f32; 3]> = down
        .iter()
        .enumerate()
        .map(|(i, d)| {
            [
                (norths[i / cols] - center[0]) as f32,
                (easts[i % cols] - center[1]) as f32,
                (d - center[2]) as f32,
            ]
        })
        .collect();
    // Deep enough for the crack to a neighbour with or without relief, or to the model's tile.
    let skirt_depth_m = info.skirt_depth_m + largest_relief_m + 0.5;
    let (triangles, surface_triangles) =
        grid_triangles_with_skirts(&mut vertices, norths.len(), cols, skirt_depth_m);
    let tile = LodInfo {
        level: 0,
        tile: [0, 0],
        max_error_m: 0.0,
        skirt_depth_m,
        skirt_triangles: triangles.len() - surface_triangles,
        measured_error_m: 0.0,
        vertices: vertices.len(),
        triangles: triangles.len(),
        center_ned_m: center,
        extent_ne_m: extent,
    };
    (
        tile,
        TerrainMesh {
            vertices,
            triangles,
        },
        relief_m,
    )
}

/// Add the truth's two levels to `world`, below its finest: every finest tile split into
/// `split` x `split` grids at eight lattice steps without relief, and under each of those that
/// meets `dense_extent_ne_m` a grid at the lattice with `relief`. A coarse grid's stated error
/// is the largest relief of its dense one, so the renderer draws the relief only where it
/// would span a pixel. Returns the largest relief drawn, metres.
pub fn add_relief_levels(
    world: &mut World,
    relief: &Relief,
    dense_extent_ne_m: [f64; 4],
    split: usize,
) -> Result<f64, vanspr_world::PackageError> {
    let Some(finest) = world.metadata.terrain.iter().map(|t| t.level).max() else {
        return Ok(0.0);
    };
    let meshes = world.tiles.make_resident()?;
    let parents: Vec<usize> = (0..world.metadata.terrain.len())
        .filter(|&i| world.metadata.terrain[i].level == finest)
        .collect();
    let lattice = relief.field;
    let largest = lattice.largest_m();
    let mut largest_relief_m: f64 = 0.0;
    let mut added = Vec::new();
    for &p in &parents {
        let parent = (&world.metadata.terrain[p], &*meshes[p]);
        let [n0, e0, n1, e1] = parent.0.extent_ne_m;
        for a in 0..split {
            for b in 0..split {
                let fraction = |k: usize| k as f64 / split as f64;
                let extent = [
                    n0 + (n1 - n0) * fraction(a),
                    e0 + (e1 - e0) * fraction(b),
                    n0 + (n1 - n0) * fraction(a + 1),
                    e0 + (e1 - e0) * fraction(b + 1),
                ];
                // Column east and row south, as the model's tiles count them.
                let index = [
                    parent.0.tile[0] * split + b,
                    parent.0.tile[1] * split + (split - 1 - a),
                ];
                let coarse_step = lattice.spacing_m * COARSE_STEPS;
                let (mut coarse, coarse_mesh, _) =
                    grid_tile(parent, extent, coarse_step, lattice, None, largest);
                coarse.level = finest + 1;
                coarse.tile = index;
                let [dn0, de0, dn1, de1] = dense_extent_ne_m;
                if extent[0] < dn1 && extent[2] > dn0 && extent[1] < de1 && extent[3] > de0 {
                    let (mut dense, dense_mesh, relief_m) = grid_tile(
                        parent,
                        extent,
                        lattice.spacing_m,
                        lattice,
                        Some(relief),
                        largest,
                    );
                    dense.level = finest + 2;
                    dense.tile = index;
                    coarse.max_error_m = relief_m;
                    largest_relief_m = largest_relief_m.max(relief_m);
                    added.push((dense, dense_mesh));
                }
                added.push((coarse, coarse_mesh));
            }
        }
    }
    // Against the truth, every model level is off by its own bound and the relief.
    for info in &mut world.metadata.terrain {
        info.max_error_m += largest_relief_m;
    }
    for (info, mesh) in added {
        world.metadata.terrain.push(info);
        meshes.push(std::sync::Arc::new(mesh));
    }
    Ok(largest_relief_m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::relief::SubGridRelief;
    use vanspr_render::lod::TileTree;

    #[test]
    fn grid_lines_keep_both_ends_and_the_lattice_between() {
        assert_eq!(
            grid_lines(0.0, 20.0, 0.0, 6.0),
            vec![0.0, 6.0, 12.0, 18.0, 20.0]
        );
        // A lattice line within a quarter step of an end is dropped.
        assert_eq!(grid_lines(1.0, 13.0, 0.0, 6.0), vec![1.0, 6.0, 13.0]);
        assert_eq!(grid_lines(0.0, 4.0, 0.0, 6.0), vec![0.0, 4.0]);
    }

    /// Down of the model's plane, local metres.
    fn plane_down(n: f64, e: f64) -> f64 {
        5.0 + 0.01 * n - 0.02 * e
    }

    /// One model tile, 1200 m square, of two triangles on a tilted plane.
    fn plane_world() -> World {
        let extent = [-600.0, -600.0, 600.0, 600.0];
        let corners = [
            [-600.0, -600.0],
            [-600.0, 600.0],
            [600.0, 600.0],
            [600.0, -600.0],
        ];
        let center_down = plane_down(0.0, 0.0);
        let info = LodInfo {
            level: 0,
            tile: [0, 0],
            max_error_m: 0.5,
            skirt_depth_m: 1.0,
            skirt_triangles: 0,
            measured_error_m: 0.0,
            vertices: 4,
            triangles: 2,
            center_ned_m: [0.0, 0.0, center_down],
            extent_ne_m: extent,
        };
        let mesh = TerrainMesh {
            vertices: corners
                .iter()
                .map(|[n, e]| {
                    [
                        *n as f32,
                        *e as f32,
                        (plane_down(*n, *e) - center_down) as f32,
                    ]
                })
                .collect(),
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        World {
            metadata: vanspr_world::Metadata {
                terrain: vec![info],
                ..vanspr_world::Metadata::empty("plane")
            },
            tiles: vanspr_world::TerrainTiles::resident(vec![mesh]),
            imagery: vanspr_world::Imagery::resident(vec![]),
            objects: vec![],
            object_textures: vec![],
            map_index: vec![],
        }
    }

    #[test]
    fn the_truth_grids_are_the_model_plus_the_relief_nest_under_it_and_meet_without_cracks() {
        let mut world = plane_world();
        let field = ReliefField::generate(
            &SubGridRelief::measured(),
            [-600.0, -600.0, 600.0, 600.0],
            5,
        );
        // A graded site of 40 m radius at (300, 300).
        let weight = |n: f64, e: f64| {
            if (n - 300.0).hypot(e - 300.0) < 40.0 {
                0.0
            } else {
                1.0
            }
        };
        let relief = Relief {
            field: &field,
            weight: &weight,
        };
        // Imagery over the east half only.
        let largest = add_relief_levels(&mut world, &relief, [-100.0, 10.0, 700.0, 700.0], 2)
            .expect("resident");
        let meshes = world.tiles.all().expect("resident");
        let level = |l: usize| {
            world
                .metadata
                .terrain
                .iter()
                .zip(&meshes)
                .filter(move |(i, _)| i.level == l)
        };
        assert_eq!(level(1).count(), 4, "coarse grids");
        assert_eq!(level(2).count(), 2, "dense grids where there is imagery");
        assert!(largest > 1.0, "the relief's largest is {largest} m");
        assert_eq!(world.metadata.terrain[0].max_error_m, 0.5 + largest);

        let mut border_vertices: Vec<[i64; 3]> = Vec::new();
        for (info, mesh) in level(2) {
            let surface_vertices = mesh.triangles[..mesh.triangles.len() - info.skirt_triangles]
                .iter()
                .flatten()
                .max()
                .map_or(0, |m| *m as usize + 1);
            for v in &mesh.vertices[..surface_vertices] {
                let (n, e) = (
                    info.center_ned_m[0] + v[0] as f64,
                    info.center_ned_m[1] + v[1] as f64,
                );
                let down = info.center_ned_m[2] + v[2] as f64;
                let expected = plane_down(n, e) - field.up_at(n, e) * weight(n, e);
                assert!(
                    (down - expected).abs() < 1e-3,
                    "at ({n}, {e}): {down} against {expected}"
                );
                if (n - 300.0).hypot(e - 300.0) < 40.0 {
                    assert!((down - plane_down(n, e)).abs() < 1e-3, "the site is graded");
                }
                if n.abs() < 1e-6 || e.abs() < 1e-6 {
                    let mm = |x: f64| (x * 1e3).round() as i64;
                    border_vertices.push([mm(n), mm(e), mm(down)]);
                }
            }
            // The coarse grid of the same extent states the relief it leaves out.
            let coarse = level(1)
                .find(|(c, _)| c.extent_ne_m == info.extent_ne_m)
                .expect("coarse");
            assert!(coarse.0.max_error_m > 0.0 && coarse.0.max_error_m <= largest);
        }
        // Where two dense grids meet, each border vertex of one is a vertex of the other.
        border_vertices.sort();
        let shared = border_vertices
            .chunk_by(|a, b| a[..2] == b[..2])
            .filter(|g| g.len() >= 2);
        assert!(
            shared.clone().count() > 50,
            "{} shared",
            shared.clone().count()
        );
        for group in shared {
            assert!(
                group.iter().all(|v| (v[2] - group[0][2]).abs() <= 1),
                "{group:?}"
            );
        }

        // The renderer's tree puts each dense grid under its coarse one, and those under the
        // model's tile.
        let tree = TileTree::new(&world.metadata.terrain);
        assert_eq!(tree.nodes[0].children.len(), 4);
        for (i, info) in world
            .metadata
            .terrain
            .iter()
            .enumerate()
            .filter(|(_, t)| t.level == 1)
        {
            let dense = tree.nodes[i].children.len();
            assert_eq!(dense, usize::from(info.extent_ne_m[1] >= 0.0));
        }
    }
}

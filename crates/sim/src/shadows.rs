//! Cast shadows of a world's objects on the terrain, for truth frames (thesis 6.2.1): the
//! runtime's renders have none, so a real frame's shadow edges are features no render has.
//!
//! The objects are convex (boxes and cylinders), so a point is in an object's shadow exactly
//! when its ray toward the sun meets the object: slid along that ray onto the horizontal plane
//! through the object's lowest point, it lands inside the object's parallel projection onto
//! that plane (the convex hull of its projected vertices). The shadowed ground keeps only the
//! renderer's ambient term of its Lambert shading.

use nalgebra::{Vector2, Vector3};
use vanspr_world::World;

/// Grid cell of the lookup from ground position to candidate objects, metres.
const CELL_M: f64 = 25.0;

struct Shadow {
    /// Down coordinate of the object's lowest point, local metres.
    plane_down_m: f64,
    /// The projection's hull (north, east), counter-clockwise.
    hull: Vec<Vector2<f64>>,
}

/// The objects' shadows under one sun.
pub struct CastShadows {
    sun_toward_ned: Vector3<f64>,
    shadows: Vec<Shadow>,
    /// Candidate shadows per grid cell (row-major from `cell_origin`, `cell_columns` wide),
    /// by where a point slid onto the reference plane lands.
    cells: Vec<Vec<usize>>,
    cell_origin: (i64, i64),
    cell_columns: i64,
    reference_down_m: f64,
    ambient_fraction: f64,
}

/// Andrew's monotone chain: the convex hull, counter-clockwise in (north, east).
fn convex_hull(mut points: Vec<Vector2<f64>>) -> Vec<Vector2<f64>> {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(points.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let ordered: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for p in ordered {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

fn inside_convex(hull: &[Vector2<f64>], p: &Vector2<f64>) -> bool {
    hull.len() >= 3
        && hull
            .iter()
            .zip(hull.iter().cycle().skip(1))
            .all(|(a, b)| (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x) >= 0.0)
}

impl CastShadows {
    /// The shadows of `world`'s objects with the sun toward `sun_toward_ned` (unit, local
    /// NED); none when the sun is at or below the horizon.
    pub fn new(world: &World, sun_toward_ned: [f64; 3]) -> Self {
        let sun = Vector3::from(sun_toward_ned).normalize();
        let elevation_sin = (-sun.z).max(0.0);
        let mut out = Self {
            sun_toward_ned: sun,
            shadows: Vec::new(),
            cells: Vec::new(),
            cell_origin: (0, 0),
            cell_columns: 0,
            reference_down_m: 0.0,
            // The renderer's terrain shade is (0.45 + 0.55 cos(incidence)) over flat ground's;
            // in shadow only the 0.45 remains.
            ambient_fraction: 0.45 / (0.45 + 0.55 * elevation_sin),
        };
        if sun.z > -0.05 {
            return out;
        }
        for (info, mesh) in world.metadata.objects.iter().zip(&world.objects) {
            let c = Vector3::from(info.center_ned_m);
            let points: Vec<Vector3<f64>> = mesh
                .vertices
                .iter()
                .map(|v| c + Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64))
                .collect();
            let Some(plane_down_m) = points.iter().map(|p| p.z).reduce(f64::max) else {
                continue;
            };
            let hull = convex_hull(
                points
                    .iter()
                    .map(|p| {
                        let t = (plane_down_m - p.z) / sun.z;
                        (p + sun * t).xy()
                    })
                    .collect(),
            );
            out.shadows.push(Shadow { plane_down_m, hull });
        }
        out.reference_down_m = out.shadows.iter().map(|s| s.plane_down_m).sum::<f64>()
            / out.shadows.len().max(1) as f64;
        let cell = |x: f64| (x / CELL_M).floor() as i64;
        let ranges: Vec<((i64, i64), (i64, i64))> = out
            .shadows
            .iter()
            .map(|s| {
                // A point slid onto the reference plane sits this far from where it meets the
                // shadow's own plane.
                let offset = (sun * ((out.reference_down_m - s.plane_down_m) / sun.z)).xy();
                let (lo, hi) = s.hull.iter().fold(
                    (
                        Vector2::repeat(f64::INFINITY),
                        Vector2::repeat(f64::NEG_INFINITY),
                    ),
                    |(lo, hi), p| (lo.inf(&(p + offset)), hi.sup(&(p + offset))),
                );
                ((cell(lo.x), cell(lo.y)), (cell(hi.x), cell(hi.y)))
            })
            .collect();
        let (Some(i0), Some(j0), Some(i1), Some(j1)) = (
            ranges.iter().map(|r| r.0 .0).min(),
            ranges.iter().map(|r| r.0 .1).min(),
            ranges.iter().map(|r| r.1 .0).max(),
            ranges.iter().map(|r| r.1 .1).max(),
        ) else {
            return out;
        };
        out.cell_origin = (i0, j0);
        out.cell_columns = j1 - j0 + 1;
        out.cells = vec![Vec::new(); ((i1 - i0 + 1) * out.cell_columns) as usize];
        for (k, ((a0, b0), (a1, b1))) in ranges.into_iter().enumerate() {
            for i in a0..=a1 {
                for j in b0..=b1 {
                    out.cells[((i - i0) * out.cell_columns + (j - j0)) as usize].push(k);
                }
            }
        }
        out
    }

    /// What shadowed ground keeps of its lit brightness.
    pub fn ambient_fraction(&self) -> f64 {
        self.ambient_fraction
    }

    /// Whether the local-frame point `p` (on the terrain) lies in an object's shadow.
    pub fn shadowed(&self, p: &Vector3<f64>) -> bool {
        if self.shadows.is_empty() {
            return false;
        }
        let sun = &self.sun_toward_ned;
        let on_reference = (p + sun * ((self.reference_down_m - p.z) / sun.z)).xy();
        let (i, j) = (
            (on_reference.x / CELL_M).floor() as i64 - self.cell_origin.0,
            (on_reference.y / CELL_M).floor() as i64 - self.cell_origin.1,
        );
        if i < 0 || j < 0 || j >= self.cell_columns {
            return false;
        }
        self.cells
            .get((i * self.cell_columns + j) as usize)
            .is_some_and(|candidates| {
                candidates.iter().any(|&k| {
                    let s = &self.shadows[k];
                    // A point above the object's base cannot be shadowed by it from below.
                    p.z >= s.plane_down_m - 0.05 && {
                        let slid = (p + sun * ((s.plane_down_m - p.z) / sun.z)).xy();
                        inside_convex(&s.hull, &slid)
                    }
                })
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vanspr_world::metadata::{ObjectInfo, ObjectSpec};

    /// A 10 m cube on flat ground at the origin (its base at down 0).
    fn cube_world() -> World {
        let mut world = World {
            metadata: vanspr_world::Metadata::empty("cube"),
            tiles: vanspr_world::TerrainTiles::resident(vec![]),
            imagery: vanspr_world::Imagery::resident(vec![]),
            objects: vec![],
            object_textures: vec![],
            map_index: vec![],
        };
        let s = 5.0f32;
        let vertices: Vec<[f32; 3]> = (0..8)
            .map(|k| {
                [
                    if k & 1 == 0 { -s } else { s },
                    if k & 2 == 0 { -s } else { s },
                    if k & 4 == 0 { 0.0 } else { -10.0 },
                ]
            })
            .collect();
        world.objects.push(vanspr_world::TerrainMesh {
            vertices,
            triangles: vec![[0, 1, 2]],
        });
        world.metadata.objects.push(ObjectInfo {
            spec: ObjectSpec {
                name: "cube".into(),
                shape: "box".into(),
                mesh: None,
                size_m: Some([10.0, 10.0, 10.0]),
                diameter_m: None,
                height_m: None,
                lat_deg: 0.0,
                lon_deg: 0.0,
                heading_deg: 0.0,
                base_h_m: None,
                above_terrain_m: None,
                gray: None,
                texture: None,
                texture_px: None,
                photo_camera: None,
            },
            base_h_m: 0.0,
            center_ned_m: [0.0, 0.0, 0.0],
            vertices: 8,
            triangles: 1,
            mesh_crc32: None,
            texture_size: None,
            texture_crc32: None,
        });
        world.object_textures.push(None);
        world
    }

    #[test]
    fn a_cube_casts_its_height_over_the_tangent_of_the_sun_away_from_it() {
        // Sun in the south at 45 degrees: the shadow reaches 10 m north of the cube's north face.
        let e = 45f64.to_radians();
        let shadows = CastShadows::new(&cube_world(), [-e.cos(), 0.0, -e.sin()]);
        let ground = |n: f64, east: f64| Vector3::new(n, east, 0.0);
        assert!(shadows.shadowed(&ground(5.5, 0.0)));
        assert!(shadows.shadowed(&ground(14.5, 4.5)));
        assert!(!shadows.shadowed(&ground(15.5, 0.0)));
        assert!(!shadows.shadowed(&ground(10.0, 5.5)));
        assert!(!shadows.shadowed(&ground(-6.0, 0.0)));
        // Ground 2 m lower, 2 m further north along the sun's ray, is still in the shadow.
        assert!(shadows.shadowed(&Vector3::new(16.5, 0.0, 2.0)));
        assert!((shadows.ambient_fraction() - 0.45 / (0.45 + 0.55 * e.sin())).abs() < 1e-12);
        // A sun on the horizon casts nothing.
        assert!(!CastShadows::new(&cube_world(), [1.0, 0.0, 0.0]).shadowed(&ground(-8.0, 0.0)));
    }
}

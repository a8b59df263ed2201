//! Measured objects as closed meshes: parametric boxes and cylinders from their measured
//! dimensions (the thesis's 20 ft ISO container is a 6.06 x 2.44 x 2.59 m box).
//!
//! Meshes are built in the object's own frame (x forward along the heading, y right, z down,
//! origin at the centre of the base) and rotated into local NED by the heading. Triangles are
//! counter-clockwise seen from outside, so the signed volume is positive.

use serde::{Deserialize, Serialize};

use crate::BuildError;

/// A shape with its measured size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "lowercase")]
pub enum Shape {
    /// Length along the heading, width across it, height.
    Box {
        /// Length, width, height, metres.
        size_m: [f64; 3],
    },
    /// Upright cylinder.
    Cylinder {
        /// Diameter, metres.
        diameter_m: f64,
        /// Height, metres.
        height_m: f64,
    },
}

/// Segments around a cylinder: 24 keeps a 2.5 m drum within 1 cm of round.
const CYLINDER_SEGMENTS: usize = 24;

impl Shape {
    /// Refuse sizes that would make a degenerate mesh.
    pub fn check(&self) -> Result<(), BuildError> {
        let dims: Vec<f64> = match self {
            Shape::Box { size_m } => size_m.to_vec(),
            Shape::Cylinder {
                diameter_m,
                height_m,
            } => vec![*diameter_m, *height_m],
        };
        if dims.iter().all(|d| d.is_finite() && *d >= 0.01) {
            Ok(())
        } else {
            Err(BuildError::Invalid(format!(
                "every dimension must be at least 1 cm, got {dims:?}: the mesh would be degenerate"
            )))
        }
    }

    /// Height of the shape, metres.
    pub fn height_m(&self) -> f64 {
        match self {
            Shape::Box { size_m } => size_m[2],
            Shape::Cylinder { height_m, .. } => *height_m,
        }
    }

    /// Vertices (object frame, metres) and triangles of the closed mesh.
    pub fn mesh(&self) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        match self {
            Shape::Box { size_m: [l, w, h] } => {
                let (x, y) = (l / 2.0, w / 2.0);
                // z down: the base at 0, the top at -h.
                let v: Vec<[f64; 3]> = [(-x, -y), (x, -y), (x, y), (-x, y)]
                    .iter()
                    .flat_map(|(a, b)| [[*a, *b, 0.0], [*a, *b, -h]])
                    .collect();
                // Base 0 2 4 6, top 1 3 5 7 (corners in order around, counter-clockwise seen
                // from above in (x, y) = (north-ish, east-ish) with z down).
                let t = vec![
                    [0, 2, 4],
                    [0, 4, 6],
                    [1, 5, 3],
                    [1, 7, 5],
                    [0, 1, 3],
                    [0, 3, 2],
                    [2, 3, 5],
                    [2, 5, 4],
                    [4, 5, 7],
                    [4, 7, 6],
                    [6, 7, 1],
                    [6, 1, 0],
                ];
                (v, t)
            }
            Shape::Cylinder {
                diameter_m,
                height_m,
            } => {
                let r = diameter_m / 2.0;
                let n = CYLINDER_SEGMENTS;
                let mut v = vec![[0.0, 0.0, 0.0], [0.0, 0.0, -height_m]];
                for k in 0..n {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    v.push([r * a.cos(), r * a.sin(), 0.0]);
                    v.push([r * a.cos(), r * a.sin(), -height_m]);
                }
                let mut t = Vec::new();
                for k in 0..n {
                    let (b0, t0) = (2 + 2 * k as u32, 3 + 2 * k as u32);
                    let (b1, t1) = (2 + 2 * ((k + 1) % n) as u32, 3 + 2 * ((k + 1) % n) as u32);
                    t.push([0, b0, b1]);
                    t.push([1, t1, t0]);
                    t.push([b0, t1, b1]);
                    t.push([b0, t0, t1]);
                }
                (v, t)
            }
        }
    }
}

/// Signed volume of a closed mesh in a right-handed frame (the object's x forward, y right,
/// z down): positive when every triangle faces outwards.
pub fn signed_volume(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> f64 {
    let v = |i: u32| nalgebra::Vector3::from(vertices[i as usize]);
    triangles
        .iter()
        .map(|t| v(t[0]).dot(&v(t[1]).cross(&v(t[2]))) / 6.0)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed(triangles: &[[u32; 3]]) -> bool {
        let mut edges = std::collections::BTreeMap::new();
        for t in triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        edges
            .iter()
            .all(|((a, b), n)| *n == 1 && edges.get(&(*b, *a)) == Some(&1))
    }

    #[test]
    fn a_container_is_a_closed_outward_box_of_its_volume() {
        let conex = Shape::Box {
            size_m: [6.06, 2.44, 2.59],
        };
        let (v, t) = conex.mesh();
        assert!(closed(&t), "every edge once each way");
        let volume = signed_volume(&v, &t);
        assert!((volume - 6.06 * 2.44 * 2.59).abs() < 1e-9, "{volume}");
    }

    #[test]
    fn a_cylinder_is_closed_and_nearly_round() {
        let drum = Shape::Cylinder {
            diameter_m: 2.5,
            height_m: 4.0,
        };
        let (v, t) = drum.mesh();
        assert!(closed(&t));
        let exact = std::f64::consts::PI * 1.25f64.powi(2) * 4.0;
        let volume = signed_volume(&v, &t);
        assert!(
            volume > 0.0 && (volume / exact - 1.0).abs() < 0.012,
            "{volume} vs {exact}"
        );
    }

    #[test]
    fn degenerate_sizes_are_refused() {
        assert!(Shape::Box {
            size_m: [6.0, 0.0, 2.0]
        }
        .check()
        .expect_err("flat")
        .to_string()
        .contains("degenerate"));
        assert!(Shape::Cylinder {
            diameter_m: f64::NAN,
            height_m: 1.0
        }
        .check()
        .is_err());
        assert!(Shape::Box {
            size_m: [1.0, 1.0, 1.0]
        }
        .check()
        .is_ok());
    }
}

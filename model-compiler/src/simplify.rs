//! Heightfield to an error-bounded TIN: greedy insertion (Garland and Heckbert, "Fast
//! polygonal approximation of terrains and height fields", 1995), the algorithm of Mapbox's
//! Delatin, on spade's incremental Delaunay triangulation.
//!
//! Start from the two triangles of the grid's corners. Every triangle knows the grid post
//! inside it where the mesh is furthest from the heights; the worst post over all triangles is
//! inserted, which re-triangulates only the star of the new vertex, and those triangles are
//! rescanned. Stop when the worst error is at most the bound, so the bound holds at every post.
//! A queue entry whose triangle no longer exists is recognized by locating its post and is
//! skipped.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use spade::handles::FixedVertexHandle;
use spade::{DelaunayTriangulation, LastUsedVertexHintGenerator, Point2, Triangulation};

use crate::ingest::Heightfield;

// With a hint for every insertion (a vertex of the triangle being split), the cheapest hint
// generator is the plain one.
type Delaunay = DelaunayTriangulation<Point2<f64>, (), (), (), LastUsedVertexHintGenerator>;

/// A triangulated irregular network over a heightfield's grid.
///
/// # Units
/// Vertices are (column, row, height m): grid coordinates of posts, row 0 north.
#[derive(Clone, Debug, PartialEq)]
pub struct Tin {
    /// Vertex positions.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as vertex indices, counter-clockwise in (column, row).
    pub triangles: Vec<[u32; 3]>,
    /// The largest error left at any post, as the simplifier measured it, metres.
    pub max_error_m: f64,
}

#[derive(Debug)]
struct Candidate {
    error: f64,
    post: (u32, u32),
    vertices: [usize; 3],
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        // Ties go to the lower post, so the mesh is the same on every run.
        self.error
            .total_cmp(&other.error)
            .then_with(|| other.post.cmp(&self.post))
    }
}

fn sorted(mut v: [usize; 3]) -> [usize; 3] {
    v.sort_unstable();
    v
}

/// The post inside triangle (a, b, c) (grid coordinates) where the plane through them is
/// furthest from the heights, with that distance. Scans each row only between the triangle's
/// edges, with the plane evaluated incrementally along the row.
fn worst_post(field: &Heightfield, tri: [[f64; 3]; 3]) -> Option<(f64, (u32, u32))> {
    let [a, b, c] = tri;
    let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
    if det.abs() < 1e-12 {
        return None;
    }
    // z = gx x + gy y + z0 through the three vertices.
    let gx = ((b[2] - a[2]) * (c[1] - a[1]) - (c[2] - a[2]) * (b[1] - a[1])) / det;
    let gy = ((c[2] - a[2]) * (b[0] - a[0]) - (b[2] - a[2]) * (c[0] - a[0])) / det;
    let z0 = a[2] - gx * a[0] - gy * a[1];
    let min_y = a[1].min(b[1]).min(c[1]).ceil() as usize;
    let max_y = a[1].max(b[1]).max(c[1]).floor() as usize;
    let edges = [(a, b), (b, c), (c, a)];
    let mut best: Option<(f64, (u32, u32))> = None;
    for y in min_y..=max_y {
        let yf = y as f64;
        let (mut left, mut right) = (f64::INFINITY, f64::NEG_INFINITY);
        for (p, q) in edges {
            if (p[1] - yf) * (q[1] - yf) > 0.0 {
                continue;
            }
            if p[1] == q[1] {
                left = left.min(p[0].min(q[0]));
                right = right.max(p[0].max(q[0]));
            } else {
                let x = p[0] + (yf - p[1]) * (q[0] - p[0]) / (q[1] - p[1]);
                left = left.min(x);
                right = right.max(x);
            }
        }
        if left > right {
            continue;
        }
        let (x0, x1) = (
            (left - 1e-9).ceil().max(0.0) as usize,
            ((right + 1e-9).floor() as usize).min(field.width - 1),
        );
        let row = &field.heights_m[y * field.width..(y + 1) * field.width];
        let mut z = gx * x0 as f64 + gy * yf + z0;
        for (x, h) in row.iter().enumerate().take(x1 + 1).skip(x0) {
            let error = (*h as f64 - z).abs();
            if best.is_none_or(|(e, _)| error > e) {
                best = Some((error, (x as u32, y as u32)));
            }
            z += gx;
        }
    }
    best
}

struct Mesher<'a> {
    field: &'a Heightfield,
    max_error_m: f64,
    delaunay: Delaunay,
    heights: Vec<f64>,
    queue: BinaryHeap<Candidate>,
}

impl<'a> Mesher<'a> {
    fn insert(
        &mut self,
        x: u32,
        y: u32,
        hint: Option<FixedVertexHandle>,
    ) -> Option<FixedVertexHandle> {
        let point = Point2::new(x as f64, y as f64);
        let handle = match hint {
            Some(h) => self.delaunay.insert_with_hint(point, h).ok()?,
            None => self.delaunay.insert(point).ok()?,
        };
        if handle.index() >= self.heights.len() {
            self.heights.resize(handle.index() + 1, 0.0);
        }
        self.heights[handle.index()] = self.field.at(y as usize, x as usize) as f64;
        Some(handle)
    }

    fn corners(&self, face: [FixedVertexHandle; 3]) -> [[f64; 3]; 3] {
        face.map(|v| {
            let p = self.delaunay.vertex(v).position();
            [p.x, p.y, self.heights[v.index()]]
        })
    }

    fn queue_faces_around(&mut self, vertex: FixedVertexHandle) {
        let faces: Vec<[FixedVertexHandle; 3]> = self
            .delaunay
            .vertex(vertex)
            .out_edges()
            .filter_map(|e| e.face().as_inner())
            .map(|f| f.vertices().map(|v| v.fix()))
            .collect();
        for face in faces {
            self.queue_face(face);
        }
    }

    /// Queue a triangle's worst post, unless the triangle already meets the bound: it then
    /// never needs refining, and every queue entry left is work.
    fn queue_face(&mut self, face: [FixedVertexHandle; 3]) {
        if let Some((error, post)) =
            worst_post(self.field, self.corners(face)).filter(|(e, _)| *e > self.max_error_m)
        {
            self.queue.push(Candidate {
                error,
                post,
                vertices: sorted(face.map(|v| v.index())),
            });
        }
    }

    /// Whether the triangle a candidate was computed for still exists: vertices are never
    /// removed, so it does when one of its first vertex's edges leads to the second vertex
    /// with the third across it.
    fn is_current(&self, candidate: &Candidate) -> bool {
        let [a, b, c] = candidate.vertices;
        let vertex = self.delaunay.vertex(FixedVertexHandle::from_index(a));
        vertex
            .out_edges()
            .filter(|e| e.to().fix().index() == b)
            .any(|e| {
                [e.face(), e.rev().face()]
                    .iter()
                    .filter_map(|f| f.as_inner())
                    .any(|f| f.vertices().iter().any(|v| v.fix().index() == c))
            })
    }
}

/// Triangulate `field` so that the mesh is within `max_error_m` of every post.
pub fn simplify(field: &Heightfield, max_error_m: f64) -> Tin {
    let (w, h) = (field.width as u32 - 1, field.height as u32 - 1);
    let mut mesher = Mesher {
        field,
        max_error_m,
        delaunay: Delaunay::new(),
        heights: Vec::new(),
        queue: BinaryHeap::new(),
    };
    for (x, y) in [(0, 0), (w, 0), (w, h), (0, h)] {
        mesher.insert(x, y, None);
    }
    let faces: Vec<[FixedVertexHandle; 3]> = mesher
        .delaunay
        .inner_faces()
        .map(|f| f.vertices().map(|v| v.fix()))
        .collect();
    for face in faces {
        mesher.queue_face(face);
    }
    while let Some(top) = mesher.queue.pop() {
        if !mesher.is_current(&top) {
            continue;
        }
        if let Some(v) = mesher.insert(
            top.post.0,
            top.post.1,
            Some(FixedVertexHandle::from_index(top.vertices[0])),
        ) {
            mesher.queue_faces_around(v);
        }
    }
    let delaunay = &mesher.delaunay;
    let vertices = delaunay
        .vertices()
        .map(|v| {
            [
                v.position().x,
                v.position().y,
                mesher.heights[v.fix().index()],
            ]
        })
        .collect();
    let faces: Vec<[FixedVertexHandle; 3]> = delaunay
        .inner_faces()
        .map(|f| f.vertices().map(|v| v.fix()))
        .collect();
    let max_error_m_left = faces
        .iter()
        .filter_map(|f| worst_post(field, mesher.corners(*f)))
        .map(|(e, _)| e)
        .fold(0.0, f64::max);
    let triangles = faces.iter().map(|f| f.map(|v| v.index() as u32)).collect();
    Tin {
        vertices,
        triangles,
        max_error_m: max_error_m_left,
    }
}

/// The mesh's largest |mesh − height| over every post of `field`, and whether every post lies
/// in some triangle: the check of the bound, written apart from the mesher's own scan (exact
/// integer inside tests over each triangle's box), for tests and benchmarks.
pub fn verify_at_every_post(field: &Heightfield, tin: &Tin) -> (f64, bool) {
    let mut covered = vec![false; field.width * field.height];
    let mut worst: f64 = 0.0;
    for t in &tin.triangles {
        let v = t.map(|i| tin.vertices[i as usize]);
        let p = v.map(|q| (q[0] as i64, q[1] as i64));
        let edge = |a: (i64, i64), b: (i64, i64), x: i64, y: i64| {
            (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0)
        };
        let area = edge(p[0], p[1], p[2].0, p[2].1);
        if area == 0 {
            return (f64::INFINITY, false);
        }
        let (xs, ys) = (p.map(|q| q.0), p.map(|q| q.1));
        for y in *ys.iter().min().unwrap_or(&0)..=*ys.iter().max().unwrap_or(&0) {
            for x in *xs.iter().min().unwrap_or(&0)..=*xs.iter().max().unwrap_or(&0) {
                let e = [
                    edge(p[1], p[2], x, y),
                    edge(p[2], p[0], x, y),
                    edge(p[0], p[1], x, y),
                ];
                if e.iter().all(|w| w.signum() * area.signum() >= 0) {
                    let z: f64 = (0..3).map(|k| v[k][2] * e[k] as f64 / area as f64).sum();
                    worst = worst.max((z - field.at(y as usize, x as usize) as f64).abs());
                    covered[y as usize * field.width + x as usize] = true;
                }
            }
        }
    }
    (worst, covered.iter().all(|c| *c))
}

/// Hang a skirt of `depth_m` below every boundary edge of `tin` (an edge of only one
/// triangle): two triangles down to a copy of the edge lowered by the depth.
///
/// Neighbouring tiles are meshed independently, so their shared border does not match; each
/// side is within its bound of the heights at every border post, so the gap between them is
/// at most the sum of their bounds. A skirt as deep as twice the coarser tile's bound closes
/// it from any view, between tiles of the same or of different levels. Skirt triangles are
/// vertical and face outwards on one side only: draw them without back-face culling.
pub fn add_skirts(tin: &mut Tin, depth_m: f64) -> usize {
    let mut edge_uses: std::collections::BTreeMap<(u32, u32), (u32, u32, usize)> =
        std::collections::BTreeMap::new();
    for t in &tin.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let entry = edge_uses.entry((a.min(b), a.max(b))).or_insert((a, b, 0));
            entry.2 += 1;
        }
    }
    let mut added = 0;
    for (a, b, uses) in edge_uses.into_values() {
        if uses != 1 {
            continue;
        }
        let (va, vb) = (tin.vertices[a as usize], tin.vertices[b as usize]);
        let (a2, b2) = (tin.vertices.len() as u32, tin.vertices.len() as u32 + 1);
        tin.vertices.push([va[0], va[1], va[2] - depth_m]);
        tin.vertices.push([vb[0], vb[1], vb[2] - depth_m]);
        tin.triangles.push([a, b2, b]);
        tin.triangles.push([a, a2, b2]);
        added += 2;
    }
    added
}

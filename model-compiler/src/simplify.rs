//! Heightfield to an error-bounded TIN: greedy insertion (Garland and Heckbert, "Fast
//! polygonal approximation of terrains and height fields", 1995) as Michael Fogleman's hmm
//! does it, on a half-edge Delaunay triangulation of the grid's posts.
//!
//! Start from the two triangles of the grid's corners. Every triangle knows the post inside it
//! where the mesh is furthest from the heights; the worst post over all triangles is inserted,
//! splitting its triangle in three (or, on an edge, the two beside it in four), and the new
//! triangles are made Delaunay by edge flips. Only the triangles made or flipped are rescanned.
//! Stop when the worst error is at most the bound. The search ranks errors in f32, as hmm
//! does, so it makes hmm's mesh; the triangles whose f32 error could hide one over the bound
//! are then checked in f64 and refined further where it does, so the bound holds at every post.
//!
//! Why not a general triangulation such as spade's: posts are integers, so the in-circle and
//! collinearity tests are exact in integer arithmetic and need no robust predicates, the
//! triangle being split is known and needs no point location, and an indexed priority queue
//! drops a flipped triangle's entry at once instead of leaving a stale entry to recognize
//! later. The tests check the triangulation against spade's Delaunay triangulation of the same
//! vertices, and the triangle count against hmm's own (`make bench` runs hmm beside it).

use crate::ingest::Heightfield;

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

/// No half-edge: the triangle's side lies on the grid's border.
const NONE: usize = usize::MAX;
/// How far over the bound an f64 error may read from f64's own rounding of exact heights
/// (a micrometre, against 1e-13 m of rounding at Earth's heights).
const F64_SLACK_M: f64 = 1e-6;
/// A triangle's heap slot while it is not in the heap.
const NOT_QUEUED: u32 = u32::MAX;

/// The integer type of the exact geometry: i32 where every edge function and in-circle
/// determinant of the grid fits it (and its wide type), as in hmm, i64 beyond that.
/// The four operations over an ordered number type.
trait Arithmetic:
    Copy
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
}

impl<T> Arithmetic for T where
    T: Copy
        + PartialOrd
        + std::ops::Add<Output = T>
        + std::ops::Sub<Output = T>
        + std::ops::Mul<Output = T>
        + std::ops::Div<Output = T>
{
}

trait Coord: Arithmetic + std::ops::Neg<Output = Self> + std::ops::AddAssign {
    const ZERO: Self;
    /// Twice the width, for the in-circle determinant.
    type Wide: Copy
        + PartialOrd
        + std::ops::Add<Output = Self::Wide>
        + std::ops::Sub<Output = Self::Wide>
        + std::ops::Mul<Output = Self::Wide>;
    fn of(v: i32) -> Self;
    fn wide(self) -> Self::Wide;
    fn wide_zero() -> Self::Wide;
    fn to_i64(self) -> i64;
    fn index(self) -> usize;
}

macro_rules! coord {
    ($t:ty, $wide:ty) => {
        impl Coord for $t {
            const ZERO: Self = 0;
            type Wide = $wide;
            fn of(v: i32) -> Self {
                v.into()
            }
            fn wide(self) -> $wide {
                self.into()
            }
            fn wide_zero() -> $wide {
                0
            }
            fn to_i64(self) -> i64 {
                self as i64
            }
            fn index(self) -> usize {
                self as usize
            }
        }
    };
}
coord!(i32, i64);
coord!(i64, i128);

/// The widest grid side whose geometry i32 (and i64 in-circle tests) hold exactly: edge
/// functions reach 2 x 32767^2 < 2^31, in-circle determinants 6 x 32767^4 < 2^63.
const NARROW_SIDE_LIMIT: usize = 32_768;

/// The float type the mesh's heights are computed in.
trait Height: Arithmetic {
    const ZERO: Self;
    fn of_height(h: f32) -> Self;
    fn of_i64(v: i64) -> Self;
    fn abs(self) -> Self;
}

impl Height for f32 {
    const ZERO: Self = 0.0;
    fn of_height(h: f32) -> Self {
        h
    }
    fn of_i64(v: i64) -> Self {
        v as f32
    }
    fn abs(self) -> Self {
        f32::abs(self)
    }
}

impl Height for f64 {
    const ZERO: Self = 0.0;
    fn of_height(h: f32) -> Self {
        f64::from(h)
    }
    fn of_i64(v: i64) -> Self {
        v as f64
    }
    fn abs(self) -> Self {
        f64::abs(self)
    }
}

/// The edge function of post `c` against the directed edge a -> b: twice the signed area of
/// (a, b, c), positive when c is on b's clockwise side in (column, row).
fn edge<C: Coord>(a: [C; 2], b: [C; 2], c: [C; 2]) -> C {
    (b[0] - c[0]) * (a[1] - c[1]) - (b[1] - c[1]) * (a[0] - c[0])
}

fn collinear<C: Coord>(a: [C; 2], b: [C; 2], c: [C; 2]) -> bool {
    (b[1] - a[1]) * (c[0] - b[0]) == (c[1] - b[1]) * (b[0] - a[0])
}

/// Whether `p` lies strictly inside the circle through a, b and c (in hmm's orientation).
fn in_circle<C: Coord>(a: [C; 2], b: [C; 2], c: [C; 2], p: [C; 2]) -> bool {
    let (dx, dy) = ((a[0] - p[0]).wide(), (a[1] - p[1]).wide());
    let (ex, ey) = ((b[0] - p[0]).wide(), (b[1] - p[1]).wide());
    let (fx, fy) = ((c[0] - p[0]).wide(), (c[1] - p[1]).wide());
    let (ap, bp, cp) = (dx * dx + dy * dy, ex * ex + ey * ey, fx * fx + fy * fy);
    dx * (ey * cp - bp * fy) - dy * (ex * cp - bp * fx) + ap * (ex * fy - ey * fx) < C::wide_zero()
}

/// The post inside triangle (p0, p1, p2) where the plane through their heights is furthest
/// from the field, with that distance (zero where the worst is a vertex). Rasterizes the
/// triangle's box with integer edge functions stepped along each row, starting each row at the
/// first post that can be inside and stopping after the last that is. The search computes the
/// mesh's heights in f32, as hmm does (and as fast); the check of the bound, in f64.
fn worst_post<C: Coord, F: Height>(field: &Heightfield, p: [[i32; 2]; 3]) -> ([i32; 2], F) {
    let at = |q: [C; 2]| field.heights_m[q[1].index() * field.width + q[0].index()];
    let [p0, p1, p2] = p.map(|q| q.map(C::of));
    let lesser = |a: C, b: C| if b < a { b } else { a };
    let greater = |a: C, b: C| if b > a { b } else { a };
    let min = [0, 1].map(|k| lesser(lesser(p0[k], p1[k]), p2[k]));
    let max = [0, 1].map(|k| greater(greater(p0[k], p1[k]), p2[k]));
    let (mut w00, mut w01, mut w02) = (edge(p1, p2, min), edge(p2, p0, min), edge(p0, p1, min));
    let (a01, b01) = (p1[1] - p0[1], p0[0] - p1[0]);
    let (a12, b12) = (p2[1] - p1[1], p1[0] - p2[0]);
    let (a20, b20) = (p0[1] - p2[1], p2[0] - p0[0]);
    let area = F::of_i64(edge(p0, p1, p2).to_i64());
    let (z0, z1, z2) = (
        F::of_height(at(p0)) / area,
        F::of_height(at(p1)) / area,
        F::of_height(at(p2)) / area,
    );
    let zero = C::ZERO;
    let mut worst = F::ZERO;
    let mut worst_at = [0usize, 0];
    let columns = max[0] - min[0];
    let mut y = min[1];
    while y <= max[1] {
        // The posts of this row inside the triangle (all three edge functions at least zero)
        // are one run, k = kmin..=kmax steps from the box's west side: the same posts, in the
        // same order, as hmm's test of every post finds.
        let mut kmin = zero;
        let mut kmax = columns;
        for (w, a) in [(w00, a12), (w01, a20), (w02, a01)] {
            if a > zero {
                if w < zero {
                    // ceil(-w / a) for -w > 0.
                    kmin = greater(kmin, (-w + a - C::of(1)) / a);
                }
            } else if a < zero {
                kmax = lesser(kmax, if w < zero { -C::of(1) } else { w / -a });
            } else if w < zero {
                kmax = -C::of(1);
            }
        }
        if kmin <= kmax {
            let row = &field.heights_m[y.index() * field.width..(y.index() + 1) * field.width];
            let (mut w0, mut w1, mut w2) = (w00 + a12 * kmin, w01 + a20 * kmin, w02 + a01 * kmin);
            let first = (min[0] + kmin).index();
            for (k, h) in row[first..=(min[0] + kmax).index()].iter().enumerate() {
                let z = z0 * F::of_i64(w0.to_i64())
                    + z1 * F::of_i64(w1.to_i64())
                    + z2 * F::of_i64(w2.to_i64());
                let error = (z - F::of_height(*h)).abs();
                if error > worst {
                    worst = error;
                    worst_at = [first + k, y.index()];
                }
                w0 += a12;
                w1 += a20;
                w2 += a01;
            }
        }
        w00 += b12;
        w01 += b20;
        w02 += b01;
        y += C::of(1);
    }
    let worst_at = worst_at.map(|v| v as i32);
    if p.contains(&worst_at) {
        worst = F::ZERO;
    }
    (worst_at, worst)
}

/// The triangulation being refined: triangle t is half-edges 3t, 3t+1, 3t+2 (its vertices in
/// `corners`, the opposite half-edge of each in `twins`), and a max-heap of triangles by their
/// worst post's error that knows where each triangle sits in it.
struct Mesher<'a> {
    field: &'a Heightfield,
    /// Whether the grid is narrow enough for i32 geometry.
    narrow: bool,
    posts: Vec<[i32; 2]>,
    corners: Vec<u32>,
    twins: Vec<u32>,
    worst_at: Vec<[i32; 2]>,
    /// The heap: (a triangle's worst error, the triangle), the worst first.
    heap: Vec<(f32, u32)>,
    /// Where each triangle sits in the heap, or [`NOT_QUEUED`].
    heap_slot: Vec<u32>,
    /// Triangles made or changed since the last scan, to be scanned and queued.
    pending: Vec<usize>,
    /// The half-edges still to legalize (kept to reuse its allocation).
    flips: Vec<usize>,
}

impl Mesher<'_> {
    fn add_post(&mut self, post: [i32; 2]) -> usize {
        self.posts.push(post);
        self.posts.len() - 1
    }

    /// Set triangle (a, b, c) with opposite half-edges (ab, bc, ca) at half-edge `at` (or a
    /// new one), link its neighbours back, and mark it pending; its first half-edge.
    fn set_triangle(
        &mut self,
        [a, b, c]: [usize; 3],
        [ab, bc, ca]: [usize; 3],
        at: Option<usize>,
    ) -> usize {
        let id = |v: usize| v as u32;
        let e = match at {
            Some(e) => {
                self.corners[e..e + 3].copy_from_slice(&[a, b, c].map(id));
                self.twins[e..e + 3].copy_from_slice(&[ab, bc, ca].map(id));
                e
            }
            None => {
                let e = self.corners.len();
                self.corners.extend([a, b, c].map(id));
                self.twins.extend([ab, bc, ca].map(id));
                self.worst_at.push([0, 0]);
                self.heap_slot.push(NOT_QUEUED);
                e
            }
        };
        for (k, twin) in [ab, bc, ca].into_iter().enumerate() {
            if twin != NONE {
                self.twins[twin] = id(e + k);
            }
        }
        self.pending.push(e / 3);
        e
    }

    fn corner(&self, e: usize) -> usize {
        self.corners[e] as usize
    }

    fn twin(&self, e: usize) -> usize {
        match self.twins[e] {
            u32::MAX => NONE,
            twin => twin as usize,
        }
    }

    fn scan_pending(&mut self) {
        for k in 0..self.pending.len() {
            let t = self.pending[k];
            let p = [0, 1, 2].map(|i| self.posts[self.corner(3 * t + i)]);
            let (at, error) = if self.narrow {
                worst_post::<i32, f32>(self.field, p)
            } else {
                worst_post::<i64, f32>(self.field, p)
            };
            self.worst_at[t] = at;
            self.heap_push(t, error);
        }
        self.pending.clear();
    }

    /// Insert the worst post of the triangle at the heap's top.
    fn step(&mut self) {
        let t = self.heap_pop();
        let (e0, e1, e2) = (3 * t, 3 * t + 1, 3 * t + 2);
        let (p0, p1, p2) = (self.corner(e0), self.corner(e1), self.corner(e2));
        let wide = |q: [i32; 2]| q.map(i64::from);
        let (a, b, c) = (
            wide(self.posts[p0]),
            wide(self.posts[p1]),
            wide(self.posts[p2]),
        );
        let post = self.worst_at[t];
        let pn = self.add_post(post);
        let post = wide(post);
        if collinear(a, b, post) {
            self.split_edge(pn, e0);
        } else if collinear(b, c, post) {
            self.split_edge(pn, e1);
        } else if collinear(c, a, post) {
            self.split_edge(pn, e2);
        } else {
            let (h0, h1, h2) = (self.twin(e0), self.twin(e1), self.twin(e2));
            let t0 = self.set_triangle([p0, p1, pn], [h0, NONE, NONE], Some(e0));
            let t1 = self.set_triangle([p1, p2, pn], [h1, NONE, t0 + 1], None);
            let t2 = self.set_triangle([p2, p0, pn], [h2, t0 + 2, t1 + 1], None);
            self.legalize(t0);
            self.legalize(t1);
            self.legalize(t2);
        }
        self.scan_pending();
    }

    /// Insert post `pn`, which lies on half-edge `a`: split its triangle, and the one across
    /// it unless `a` is on the border.
    fn split_edge(&mut self, pn: usize, a: usize) {
        let a0 = a - a % 3;
        let (al, ar) = (a0 + (a + 1) % 3, a0 + (a + 2) % 3);
        let (p0, pr, pl) = (self.corner(ar), self.corner(a), self.corner(al));
        let (hal, har) = (self.twin(al), self.twin(ar));
        let b = self.twin(a);
        if b == NONE {
            let t0 = self.set_triangle([pn, p0, pr], [NONE, har, NONE], Some(a0));
            let t1 = self.set_triangle([p0, pn, pl], [t0, NONE, hal], None);
            self.legalize(t0 + 1);
            self.legalize(t1 + 2);
            return;
        }
        let b0 = b - b % 3;
        let (bl, br) = (b0 + (b + 2) % 3, b0 + (b + 1) % 3);
        let p1 = self.corner(bl);
        let (hbl, hbr) = (self.twin(bl), self.twin(br));
        self.remove_from_queue(b / 3);
        let t0 = self.set_triangle([p0, pr, pn], [har, NONE, NONE], Some(a0));
        let t1 = self.set_triangle([pr, p1, pn], [hbr, NONE, t0 + 1], Some(b0));
        let t2 = self.set_triangle([p1, pl, pn], [hbl, NONE, t1 + 1], None);
        let t3 = self.set_triangle([pl, p0, pn], [hal, t0 + 2, t2 + 1], None);
        self.legalize(t0);
        self.legalize(t1);
        self.legalize(t2);
        self.legalize(t3);
    }

    /// Flip half-edge `a` and its twin where the post across it lies inside the circle of
    /// `a`'s triangle, and go on flipping outwards.
    fn legalize(&mut self, a: usize) {
        let mut stack = std::mem::take(&mut self.flips);
        stack.push(a);
        while let Some(a) = stack.pop() {
            let b = self.twin(a);
            if b == NONE {
                continue;
            }
            let (a0, b0) = (a - a % 3, b - b % 3);
            let (al, ar) = (a0 + (a + 1) % 3, a0 + (a + 2) % 3);
            let (bl, br) = (b0 + (b + 2) % 3, b0 + (b + 1) % 3);
            let (p0, pr, pl, p1) = (
                self.corner(ar),
                self.corner(a),
                self.corner(al),
                self.corner(bl),
            );
            let q = |i: usize| self.posts[i];
            let inside = if self.narrow {
                in_circle(q(p0), q(pr), q(pl), q(p1))
            } else {
                let w = |i: usize| q(i).map(i64::from);
                in_circle(w(p0), w(pr), w(pl), w(p1))
            };
            if !inside {
                continue;
            }
            let (hal, har, hbl, hbr) = (self.twin(al), self.twin(ar), self.twin(bl), self.twin(br));
            self.remove_from_queue(a / 3);
            self.remove_from_queue(b / 3);
            let t0 = self.set_triangle([p0, p1, pl], [NONE, hbl, hal], Some(a0));
            let t1 = self.set_triangle([p1, p0, pr], [t0, har, hbr], Some(b0));
            // hmm recurses on t0 + 1 first, then t1 + 2: pushed in reverse to pop in order.
            stack.push(t1 + 2);
            stack.push(t0 + 1);
        }
        self.flips = stack;
    }

    fn heap_less(&self, i: usize, j: usize) -> bool {
        self.heap[i].0 > self.heap[j].0
    }

    fn heap_swap(&mut self, i: usize, j: usize) {
        self.heap.swap(i, j);
        self.heap_slot[self.heap[i].1 as usize] = i as u32;
        self.heap_slot[self.heap[j].1 as usize] = j as u32;
    }

    fn heap_up(&mut self, mut j: usize) {
        while j > 0 {
            let i = (j - 1) / 2;
            if !self.heap_less(j, i) {
                break;
            }
            self.heap_swap(i, j);
            j = i;
        }
    }

    /// Sift the entry at `i0` down within the first `n` entries; whether it moved.
    fn heap_down(&mut self, i0: usize, n: usize) -> bool {
        let mut i = i0;
        loop {
            let j1 = 2 * i + 1;
            if j1 >= n {
                break;
            }
            let j2 = j1 + 1;
            let j = if j2 < n && self.heap_less(j2, j1) {
                j2
            } else {
                j1
            };
            if !self.heap_less(j, i) {
                break;
            }
            self.heap_swap(i, j);
            i = j;
        }
        i > i0
    }

    fn heap_push(&mut self, t: usize, error: f32) {
        let i = self.heap.len();
        self.heap_slot[t] = i as u32;
        self.heap.push((error, t as u32));
        self.heap_up(i);
    }

    fn heap_pop_back(&mut self) -> usize {
        match self.heap.pop() {
            Some((_, t)) => {
                self.heap_slot[t as usize] = NOT_QUEUED;
                t as usize
            }
            None => NONE,
        }
    }

    fn heap_pop(&mut self) -> usize {
        let n = self.heap.len() - 1;
        self.heap_swap(0, n);
        self.heap_down(0, n);
        self.heap_pop_back()
    }

    /// Take triangle `t`, about to be replaced, out of the heap (or out of the pending list
    /// when it was made in this step and not yet scanned).
    fn remove_from_queue(&mut self, t: usize) {
        let i = self.heap_slot[t];
        if i == NOT_QUEUED {
            if let Some(k) = self.pending.iter().position(|&p| p == t) {
                self.pending.swap_remove(k);
            }
            return;
        }
        let (i, n) = (i as usize, self.heap.len() - 1);
        if n != i {
            self.heap_swap(i, n);
            if !self.heap_down(i, n) {
                self.heap_up(i);
            }
        }
        self.heap_pop_back();
    }

    /// The worst error over every triangle in f64: the f32 errors rank the triangles to
    /// within their doubt, so only those within twice it of the worst need computing again.
    fn worst_error_in_f64(&self, f32_doubt_m: f64) -> f64 {
        let top = self.worst_error();
        self.heap
            .iter()
            .filter(|(error, _)| f64::from(*error) >= top - 2.0 * f32_doubt_m)
            .map(|&(_, t)| self.worst_post_in_f64(t as usize).1)
            .fold(0.0, f64::max)
    }

    fn worst_post_in_f64(&self, t: usize) -> ([i32; 2], f64) {
        let p = [0, 1, 2].map(|i| self.posts[self.corner(3 * t + i)]);
        if self.narrow {
            worst_post::<i32, f64>(self.field, p)
        } else {
            worst_post::<i64, f64>(self.field, p)
        }
    }

    /// How far an f32 error may be from the f64 one: the f32 mesh height is a barycentric
    /// sum of the vertices' heights, good to a few units in the last place of the largest
    /// height.
    fn f32_doubt_m(&self, max_error_m: f64) -> f64 {
        let largest_height = self
            .field
            .heights_m
            .iter()
            .fold(0.0f32, |m, h| m.max(h.abs()));
        4.0 * f64::from(f32::EPSILON) * (f64::from(largest_height) + max_error_m)
    }

    /// Check in f64 each triangle whose f32 error could hide an error over the bound (within
    /// `f32_doubt_m` of it). Each over the bound (beyond f64's own rounding, [`F64_SLACK_M`])
    /// goes to the heap's top at its worst post in f64. Whether the bound holds.
    fn bound_holds_in_f64(&mut self, max_error_m: f64, f32_doubt_m: f64) -> bool {
        let doubtful: Vec<usize> = self
            .heap
            .iter()
            .filter(|(error, _)| f64::from(*error) > max_error_m - f32_doubt_m)
            .map(|&(_, t)| t as usize)
            .collect();
        let mut holds = true;
        for t in doubtful {
            let (at, error) = self.worst_post_in_f64(t);
            if error > max_error_m + F64_SLACK_M {
                holds = false;
                self.remove_from_queue(t);
                self.worst_at[t] = at;
                self.heap_push(t, f32::INFINITY);
            }
        }
        holds
    }

    fn worst_error(&self) -> f64 {
        self.heap.first().map_or(0.0, |&(e, _)| f64::from(e))
    }
}

/// Triangulate `field` so that the mesh is within `max_error_m` of every post.
pub fn simplify(field: &Heightfield, max_error_m: f64) -> Tin {
    if field.width < 2 || field.height < 2 {
        return Tin {
            vertices: Vec::new(),
            triangles: Vec::new(),
            max_error_m: 0.0,
        };
    }
    let (x1, y1) = (field.width as i32 - 1, field.height as i32 - 1);
    let mut mesher = Mesher {
        field,
        narrow: field.width.max(field.height) <= NARROW_SIDE_LIMIT,
        posts: Vec::new(),
        corners: Vec::new(),
        twins: Vec::new(),
        worst_at: Vec::new(),
        heap: Vec::new(),
        heap_slot: Vec::new(),
        pending: Vec::new(),
        flips: Vec::new(),
    };
    let p0 = mesher.add_post([0, 0]);
    let p1 = mesher.add_post([x1, 0]);
    let p2 = mesher.add_post([0, y1]);
    let p3 = mesher.add_post([x1, y1]);
    let t0 = mesher.set_triangle([p3, p0, p2], [NONE; 3], None);
    mesher.set_triangle([p0, p3, p1], [t0, NONE, NONE], None);
    mesher.scan_pending();
    let f32_doubt_m = mesher.f32_doubt_m(max_error_m);
    loop {
        while mesher.worst_error() > max_error_m {
            mesher.step();
        }
        if mesher.bound_holds_in_f64(max_error_m, f32_doubt_m) {
            break;
        }
    }
    let vertices = mesher
        .posts
        .iter()
        .map(|&[x, y]| {
            [
                f64::from(x),
                f64::from(y),
                f64::from(field.heights_m[y as usize * field.width + x as usize]),
            ]
        })
        .collect();
    // hmm's triangles turn clockwise in (column, row); reversed to counter-clockwise.
    let triangles = mesher
        .corners
        .chunks_exact(3)
        .map(|t| [t[0], t[2], t[1]])
        .collect();
    Tin {
        vertices,
        triangles,
        max_error_m: mesher.worst_error_in_f64(f32_doubt_m),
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

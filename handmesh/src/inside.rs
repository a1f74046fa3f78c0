//! Inside tests, winding numbers and nearest points on a closed surface.
//!
//! [`Solid`] turns a [`TriMesh`] into a closed, oriented surface with a BVH
//! over its triangles. Everything that asks "is this point inside a hand?"
//! goes through it, or, where only that is asked many times of a mesh that changes every
//! frame, through the cheaper [`WindingGrid`] of the same capped surface.
//!
//! # Inside means: winding number ≥ 1
//!
//! The winding number `w(x)` of a closed oriented surface counts how many
//! times the surface wraps around `x`: 0 outside, 1 inside an ordinary solid,
//! 2 where two parts of one self-intersecting surface overlap (a fingertip
//! pushed into the palm). Along a ray from `x` to infinity, `w(x)` is the
//! number of exits minus the number of entries (a crossing is an exit when
//! the ray runs along the outward normal), because `w` is 0 at infinity and
//! changes by one at each crossing. For a surface that does not intersect
//! itself this is the classic parity rule (an odd number of crossings means
//! inside); unlike parity it stays right where parts overlap, where parity
//! would call a doubly covered point "outside".
//!
//! A ray that grazes an edge or a vertex may count one crossing twice or not
//! at all. Each query therefore casts several rays in different directions
//! and takes the median of their winding numbers (a majority vote): a wrong
//! count needs most rays to graze at once.
//!
//! # Open meshes: each boundary loop gets a cap
//!
//! The hand meshes are open at the forearm cut, so "inside" is not defined by
//! the surface alone. [`Solid::new`] closes every boundary loop with a cap: a
//! fan from a new vertex at the loop's centroid, wound against the loop so
//! that the cap's normals point out of the solid. The cap belongs to the
//! solid for every query (inside tests, nearest points, volumes); for a
//! forearm cut it is the flat-ish disc where the arm was sawn off. The added
//! vertices come after the mesh's own, so vertex indices of the mesh stay
//! valid.
//!
//! # Precision
//!
//! The narrow phase (ray–triangle and point–triangle) runs in f64. The BVH
//! (from `parry3d`, which stores f32 boxes) is only the broad phase: its
//! boxes are grown by a margin that covers f32 rounding, so it never drops a
//! triangle that the f64 test would hit.

use nalgebra::Vector3;
use parry3d::bounding_volume::Aabb;
use parry3d::math::Vector as PVec;
use parry3d::partitioning::{Bvh, BvhBuildStrategy, BvhNode};
use parry3d::query::{PointQuery, Ray};
use thiserror::Error;

use crate::{Topology, TriMesh};

type V3 = Vector3<f64>;

/// Why a mesh cannot become a [`Solid`].
#[derive(Debug, Error, PartialEq)]
pub enum SolidError {
    /// There is no surface to be inside of.
    #[error("the mesh has no triangles")]
    NoTriangles,
    /// A triangle refers past the end of the vertex list.
    #[error("triangle {triangle} uses vertex {vertex}, but the mesh has only {vertices} vertices")]
    VertexOutOfRange {
        /// Index of the first such triangle.
        triangle: usize,
        /// The vertex index it uses.
        vertex: u32,
        /// Number of vertices the mesh has.
        vertices: usize,
    },
    /// A vertex position holds a NaN or an infinity, which no BVH box or ray test can use.
    #[error("vertex {vertex} has a non-finite position {position:?}")]
    NonFinite {
        /// Index of the first such vertex.
        vertex: usize,
        /// Its position (metres).
        position: [f32; 3],
    },
}

/// Ray directions for point queries (normalised where used): five
/// directions spread over the sphere, none along an axis or a diagonal, so that they do not line up with
/// the axis-aligned grids and shapes that tests and voxelisation use.
const POINT_RAYS: [[f64; 3]; 5] =
    [[0.5317, 0.6204, 0.5766], [-0.7103, 0.2183, 0.6693], [0.1312, -0.8845, 0.4476], [-0.3390, -0.4057, -0.8487], [0.8203, -0.1148, -0.5604]];

/// Half-angle (radians) of the cone of rays that [`Solid::vertex_winding`]
/// casts around a vertex normal: wide enough that the rays are independent,
/// narrow enough that they leave the surface on its outer side even at
/// moderately concave vertices.
const VERTEX_CONE: f64 = 0.45;

/// A closed oriented triangle surface with a BVH, made from a [`TriMesh`]
/// whose boundary loops are capped (see the module docs).
#[derive(Clone)]
pub struct Solid {
    positions: Vec<V3>,
    triangles: Vec<[u32; 3]>,
    /// Unit face normals (zero for a degenerate triangle).
    face_normals: Vec<V3>,
    /// Angle-weighted unit vertex normals of the closed surface.
    vertex_normals: Vec<V3>,
    /// Number of vertices of the mesh itself; cap centres come after.
    mesh_vertices: usize,
    /// Triangles around each vertex, in CSR form.
    ring_start: Vec<u32>,
    ring: Vec<u32>,
    bvh: Bvh,
}

/// The cap that closes boundary loop `lp`: its centroid, and each edge `a → b` of the loop as
/// `(b, a)`. The loop runs the way its own triangles walk it; a cap triangle `(b, a, centre)`
/// walks the edge the other way, so the capped surface is consistently oriented.
fn cap(lp: &[u32], position: impl Fn(u32) -> V3) -> (V3, impl Iterator<Item = (u32, u32)> + '_) {
    let centre = lp.iter().map(|&v| position(v)).sum::<V3>() / lp.len() as f64;
    (centre, (0..lp.len()).map(move |k| (lp[(k + 1) % lp.len()], lp[k])))
}

/// The nearest point of a [`Solid`] to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// The nearest point on the closed surface (caps included), in the mesh's frame (metres).
    pub point: V3,
    /// Euclidean distance from the query point to `point` (metres, never negative).
    pub distance: f64,
    /// Index into the capped triangle list ([`Solid::triangle_count`]).
    pub triangle: u32,
}

impl Solid {
    /// Caps the mesh's boundary loops and builds the BVH.
    pub fn new(mesh: &TriMesh) -> Result<Self, SolidError> {
        if mesh.triangles.is_empty() {
            return Err(SolidError::NoTriangles);
        }
        let n = mesh.positions.len();
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if let Some(&v) = tri.iter().find(|&&v| v as usize >= n) {
                return Err(SolidError::VertexOutOfRange { triangle: t, vertex: v, vertices: n });
            }
        }
        if let Some((vertex, p)) = mesh.positions.iter().enumerate().find(|(_, p)| p.iter().any(|x| !x.is_finite())) {
            return Err(SolidError::NonFinite { vertex, position: *p });
        }

        let mut positions: Vec<V3> = (0..n as u32).map(|v| mesh.vertex(v)).collect();
        let mut triangles = mesh.triangles.clone();
        for lp in Topology::new(mesh).boundary_loops() {
            let (centre, edges) = cap(&lp, |v| positions[v as usize]);
            let c = positions.len() as u32;
            triangles.extend(edges.map(|(b, a)| [b, a, c]));
            positions.push(centre);
        }

        let face_normals: Vec<V3> = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| positions[v as usize]);
                (b - a).cross(&(c - a)).try_normalize(0.0).unwrap_or_else(V3::zeros)
            })
            .collect();

        let mut vertex_normals = vec![V3::zeros(); positions.len()];
        let mut ring_count = vec![0u32; positions.len() + 1];
        for (t, tri) in triangles.iter().enumerate() {
            for k in 0..3 {
                let p = positions[tri[k] as usize];
                let e1 = positions[tri[(k + 1) % 3] as usize] - p;
                let e2 = positions[tri[(k + 2) % 3] as usize] - p;
                let angle = e1.angle(&e2);
                if angle.is_finite() {
                    vertex_normals[tri[k] as usize] += face_normals[t] * angle;
                }
                ring_count[tri[k] as usize + 1] += 1;
            }
        }
        for nrm in &mut vertex_normals {
            *nrm = nrm.try_normalize(0.0).unwrap_or_else(V3::zeros);
        }
        let mut ring_start = ring_count;
        for v in 0..positions.len() {
            ring_start[v + 1] += ring_start[v];
        }
        let mut fill = ring_start.clone();
        let mut ring = vec![0u32; ring_start[positions.len()] as usize];
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                ring[fill[v as usize] as usize] = t as u32;
                fill[v as usize] += 1;
            }
        }

        let bvh = build_bvh(&positions, &triangles);
        Ok(Self { positions, triangles, face_normals, vertex_normals, mesh_vertices: n, ring_start, ring, bvh })
    }

    /// Number of vertices of the original mesh (cap centres excluded).
    pub fn mesh_vertex_count(&self) -> usize {
        self.mesh_vertices
    }

    /// Number of triangles of the closed surface, caps included.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Position of vertex `v` of the closed surface (metres); indices from
    /// [`mesh_vertex_count`](Self::mesh_vertex_count) on are the cap centres.
    pub fn position(&self, v: u32) -> V3 {
        self.positions[v as usize]
    }

    /// The outward unit normal at vertex `v` of the closed surface
    /// (angle-weighted, so the large cap triangles do not dominate at the rim).
    pub fn vertex_normal(&self, v: u32) -> V3 {
        self.vertex_normals[v as usize]
    }

    /// The outward unit normal of triangle `t` of the closed surface (caps included);
    /// zero for a degenerate triangle.
    pub fn face_normal(&self, t: u32) -> V3 {
        self.face_normals[t as usize]
    }

    /// The triangles that use vertex `v` (its one-ring).
    pub fn vertex_triangles(&self, v: u32) -> &[u32] {
        &self.ring[self.ring_start[v as usize] as usize..self.ring_start[v as usize + 1] as usize]
    }

    /// Whether triangle `t` of the closed surface has `v` as a corner, used to leave a
    /// vertex's own triangles out of a ray or nearest-point query about it.
    pub fn triangle_has_vertex(&self, t: u32, v: u32) -> bool {
        self.triangles[t as usize].contains(&v)
    }

    /// Axis-aligned bounds `(min, max)` of the closed surface.
    pub fn bounds(&self) -> (V3, V3) {
        self.positions.iter().fold((V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.inf(p), hi.sup(p)))
    }

    /// Calls `hit(t, exit)` for every crossing of the ray `origin + t·dir`,
    /// `t > 0`, with the surface, in no particular order; `exit` tells
    /// whether the ray leaves the solid there. Triangles for which `skip`
    /// returns true are ignored.
    pub fn for_each_crossing(&self, origin: V3, dir: V3, skip: impl Fn(u32) -> bool, mut hit: impl FnMut(f64, bool)) {
        let ray = Ray::new(to_pvec(origin), to_pvec(dir));
        for t in self.bvh.leaves(|node: &BvhNode| node.cast_ray(&ray, f32::MAX) < f32::MAX) {
            if skip(t) {
                continue;
            }
            let [a, b, c] = self.triangles[t as usize].map(|v| self.positions[v as usize]);
            if let Some(s) = ray_triangle(origin, dir, a, b, c) {
                hit(s, dir.dot(&self.face_normals[t as usize]) > 0.0);
            }
        }
    }

    /// The winding number along one ray: exits minus entries beyond `origin`.
    fn ray_winding(&self, origin: V3, dir: V3, skip: impl Fn(u32) -> bool) -> i32 {
        let mut w = 0;
        self.for_each_crossing(origin, dir, skip, |_, exit| w += if exit { 1 } else { -1 });
        w
    }

    /// The winding number of the surface around `p` (median over
    /// the five fixed ray directions of `POINT_RAYS`); for a point not on the surface.
    pub fn winding_number(&self, p: V3) -> i32 {
        let (lo, hi) = self.bounds();
        if (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k]) {
            return 0;
        }
        median(POINT_RAYS.map(|d| self.ray_winding(p, V3::from(d).normalize(), |_| false)))
    }

    /// Whether `p` lies inside the solid (winding number ≥ 1).
    pub fn contains(&self, p: V3) -> bool {
        self.winding_number(p) >= 1
    }

    /// The winding number just outside the surface at mesh vertex `v`, i.e.
    /// how many *other* parts of the surface enclose the vertex.
    ///
    /// Rays start at the vertex itself, inside a cone around its outward
    /// normal, and ignore the vertex's one-ring: a ray from a corner of a
    /// triangle can meet that triangle's plane only at the corner, so the
    /// one-ring contributes nothing beyond `t = 0`, and what remains counts
    /// the surface as seen from the point just outside the vertex. A vertex
    /// of a surface that does not intersect itself gets 0; a fingertip vertex
    /// pushed into the palm gets 1.
    pub fn vertex_winding(&self, v: u32) -> i32 {
        let n = self.vertex_normals[v as usize];
        let origin = self.positions[v as usize];
        let (t1, t2) = orthonormal_basis(n);
        let skip = |t: u32| self.triangle_has_vertex(t, v);
        let (cos, sin) = (VERTEX_CONE.cos(), VERTEX_CONE.sin());
        let mut votes = [0; 5];
        votes[0] = self.ray_winding(origin, n, skip);
        for (k, vote) in votes.iter_mut().enumerate().skip(1) {
            let phi = std::f64::consts::FRAC_PI_4 + (k - 1) as f64 * std::f64::consts::FRAC_PI_2;
            let d = n * cos + (t1 * phi.cos() + t2 * phi.sin()) * sin;
            *vote = self.ray_winding(origin, d, skip);
        }
        median(votes)
    }

    /// The nearest point of the surface to `p` among the triangles that
    /// `accept` lets through; `None` when it accepts none.
    pub fn nearest(&self, p: V3, accept: impl Fn(u32) -> bool) -> Option<Nearest> {
        let query = to_pvec(p);
        self.bvh
            .find_best(
                f32::MAX,
                |node: &BvhNode, _| node.aabb().distance_to_local_point(query, true),
                |t, _| {
                    if !accept(t) {
                        return None;
                    }
                    let [a, b, c] = self.triangles[t as usize].map(|v| self.positions[v as usize]);
                    let q = closest_point_on_triangle(p, a, b, c);
                    let d = (q - p).norm();
                    Some((d as f32, Nearest { point: q, distance: d, triangle: t }))
                },
            )
            .map(|(_, (_, nearest))| nearest)
    }
}

fn to_pvec(v: V3) -> PVec {
    PVec::new(v.x as f32, v.y as f32, v.z as f32)
}

fn build_bvh(positions: &[V3], triangles: &[[u32; 3]]) -> Bvh {
    let scale = positions.iter().fold(0.0f64, |m, p| m.max(p.amax()));
    // f32 keeps ~7 digits: grow every box by well over the rounding of the
    // largest coordinate, and by an absolute floor for meshes near the origin.
    let pad = (scale * 1e-5).max(1e-9);
    let leaves: Vec<Aabb> = triangles
        .iter()
        .map(|t| {
            let ps = t.map(|v| positions[v as usize]);
            let lo = ps[0].inf(&ps[1]).inf(&ps[2]).add_scalar(-pad);
            let hi = ps[0].sup(&ps[1]).sup(&ps[2]).add_scalar(pad);
            Aabb::new(to_pvec(lo), to_pvec(hi))
        })
        .collect();
    Bvh::from_leaves(BvhBuildStrategy::default(), &leaves)
}

/// Median of an odd number of votes.
fn median<const N: usize>(mut votes: [i32; N]) -> i32 {
    votes.sort_unstable();
    votes[N / 2]
}

/// Two unit vectors that complete `n` to a right-handed orthonormal frame
/// (Duff et al. 2017, "Building an orthonormal basis, revisited").
pub(crate) fn orthonormal_basis(n: V3) -> (V3, V3) {
    let sign = 1.0f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (V3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), V3::new(b, sign + n.y * n.y * a, -n.y))
}

/// Möller–Trumbore: the ray parameter `t > 0` where `origin + t·dir` meets
/// triangle `abc`, if it does. Written out (rather than parry3d's
/// `Triangle::cast_ray`) because parry3d here is f32 and the hit test decides
/// parity, where f64 matters.
fn ray_triangle(origin: V3, dir: V3, a: V3, b: V3, c: V3) -> Option<f64> {
    let e1 = b - a;
    let e2 = c - a;
    let pvec = dir.cross(&e2);
    let det = e1.dot(&pvec);
    if det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - a;
    let u = s.dot(&pvec) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(&e1);
    let v = dir.dot(&q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&q) * inv;
    (t > 0.0).then_some(t)
}

/// The point of triangle `abc` nearest to `p` (Ericson, "Real-Time Collision
/// Detection", 5.1.5), in f64 for the same reason as [`ray_triangle`].
fn closest_point_on_triangle(p: V3, a: V3, b: V3, c: V3) -> V3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Cells per side of a [`WindingGrid`].
const CELLS: usize = 48;

/// A mesh's triangles (boundary loops capped as by [`Solid`]) binned by their footprint across
/// one coordinate axis, for exact winding numbers along lines parallel to that axis.
///
/// The cheap inside test: building it is one pass over the triangles (no topology, normals
/// or BVH), and the top-left fill rule counts a line through a shared edge or vertex exactly
/// once, so one ray is enough where [`Solid`] takes a vote of several. [`Solid`] stays the
/// test for everything else (nearest points, arbitrary rays, volumes).
///
/// A grid works in its own coordinates `(u, v, height)`: the world's axes turned cyclically so
/// that `height` is the grid's axis (`(x, y, z)` for z, `(y, z, x)` for x, `(z, x, y)` for y).
/// A cyclic turn keeps the frame right-handed, so every triangle keeps its orientation.
pub struct WindingGrid<'m> {
    /// The axis (0 x, 1 y, 2 z) the lines run along.
    axis: usize,
    lo: [f64; 2],
    cell: [f64; 2],
    start: Vec<u32>,
    items: Vec<u32>,
    /// The mesh's vertices in the grid's coordinates, then the caps' centres.
    positions: Vec<V3>,
    /// The mesh's triangles: borrowed, as building runs once per posed mesh and query.
    triangles: &'m [[u32; 3]],
    /// The caps' triangles, numbered after the mesh's.
    caps: Vec<[u32; 3]>,
}

/// Twice the signed area of (a, b, p) in the grid's plane: > 0 when p is left of a → b.
fn edge(a: &V3, b: &V3, p: &V3) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Whether a point exactly on edge a → b of a counter-clockwise (in the grid's plane)
/// triangle belongs to it: the top-left rule, so that of two triangles sharing the edge
/// exactly one owns it.
fn owns_edge(a: &V3, b: &V3) -> bool {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    dy < 0.0 || (dy == 0.0 && dx > 0.0)
}

impl<'m> WindingGrid<'m> {
    /// The grid along `axis` (0 x, 1 y, 2 z) of a mesh with these positions and triangles,
    /// and these boundary loops (as [`Topology::boundary_loops`] gives them; passed in because
    /// a posed mesh keeps its template's loops).
    pub fn new(axis: usize, positions: &[[f32; 3]], triangles: &'m [[u32; 3]], boundary_loops: &[Vec<u32>]) -> Self {
        assert!(axis < 3, "axis {axis}: expected 0 (x), 1 (y) or 2 (z)");
        let mut turned: Vec<V3> = positions.iter().map(|p| turn(axis, V3::from(p.map(f64::from)))).collect();
        let mut caps = Vec::new();
        for lp in boundary_loops {
            let (centre, edges) = cap(lp, |v| turned[v as usize]);
            let c = turned.len() as u32;
            caps.extend(edges.map(|(b, a)| [b, a, c]));
            turned.push(centre);
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &turned {
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let cell = [(hi[0] - lo[0]).max(1e-9) / CELLS as f64, (hi[1] - lo[1]).max(1e-9) / CELLS as f64];
        let mut grid = WindingGrid { axis, lo, cell, start: vec![0; CELLS * CELLS + 1], items: Vec::new(), positions: turned, triangles, caps };
        // A triangle's cells span those of its corners (`index` is monotonic), so each vertex's
        // cell is found once rather than once per triangle around it.
        let cells: Vec<[usize; 2]> = grid.positions.iter().map(|p| [grid.index(p.x, 0), grid.index(p.y, 1)]).collect();
        let rect = |t: &[u32; 3]| {
            let [a, b, d] = t.map(|v| cells[v as usize]);
            let r = |i: usize| (a[i].min(b[i]).min(d[i]), a[i].max(b[i]).max(d[i]));
            (r(0), r(1))
        };
        let rects: Vec<_> = grid.triangles.iter().chain(&grid.caps).map(rect).collect();
        for &((x0, x1), (y0, y1)) in &rects {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    grid.start[y * CELLS + x + 1] += 1;
                }
            }
        }
        for i in 0..CELLS * CELLS {
            grid.start[i + 1] += grid.start[i];
        }
        let mut fill = grid.start.clone();
        grid.items = vec![0; grid.start[CELLS * CELLS] as usize];
        for (t, &((x0, x1), (y0, y1))) in rects.iter().enumerate() {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    grid.items[fill[y * CELLS + x] as usize] = t as u32;
                    fill[y * CELLS + x] += 1;
                }
            }
        }
        grid
    }

    /// The axis (0 x, 1 y, 2 z) the grid's lines run along.
    pub fn axis(&self) -> usize {
        self.axis
    }

    fn index(&self, v: f64, axis: usize) -> usize {
        // Truncation is floor once clamped at 0, and much cheaper (x86-64's baseline has no
        // rounding instruction, so `floor` is a call).
        (((v - self.lo[axis]) / self.cell[axis]).max(0.0) as usize).min(CELLS - 1)
    }

    /// Every crossing of the surface with the line through `p` along the grid's axis, as
    /// `(coordinate, exit)`: the coordinate along the axis where the line crosses, and +1
    /// where the line, run towards +axis, leaves the solid there (−1 where it enters). In no
    /// particular order. The winding number of a point `q` on the line is the sum of the
    /// signs of the crossings beyond it ([`WindingGrid::winding_on_line`]).
    pub fn crossings(&self, p: V3, mut each: impl FnMut(f64, i32)) {
        let p = turn(self.axis, p);
        if p.x < self.lo[0] || p.y < self.lo[1] || p.x > self.lo[0] + self.cell[0] * CELLS as f64 || p.y > self.lo[1] + self.cell[1] * CELLS as f64 {
            return;
        }
        let c = self.index(p.y, 1) * CELLS + self.index(p.x, 0);
        for &t in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
            let corners = match self.triangles.get(t as usize) {
                Some(triangle) => triangle,
                None => &self.caps[t as usize - self.triangles.len()],
            };
            let [a, b, d] = corners.map(|v| &self.positions[v as usize]);
            let area = edge(a, b, d);
            if area == 0.0 {
                continue; // Edge-on in the grid's plane: the line runs along it, not through it.
            }
            // Counter-clockwise corners in the plane; a clockwise triangle faces −height.
            let (a, b, d, facing) = if area > 0.0 { (a, b, d, 1) } else { (a, d, b, -1) };
            let inside = |u: &V3, v: &V3| {
                let e = edge(u, v, &p);
                e > 0.0 || (e == 0.0 && owns_edge(u, v))
            };
            if !(inside(a, b) && inside(b, d) && inside(d, a)) {
                continue;
            }
            // Height of the triangle's plane at p, by barycentric weights. A counter-clockwise
            // (in the plane) outward triangle has its normal along +height: the line exits there.
            let (wa, wb, wd) = (edge(b, d, &p), edge(d, a, &p), edge(a, b, &p));
            each((wa * a.z + wb * b.z + wd * d.z) / (wa + wb + wd), facing);
        }
    }

    /// The winding number of the surface around `p`: exits minus entries of the ray from `p`
    /// along +axis.
    pub fn winding(&self, p: V3) -> i32 {
        let mut w = 0;
        self.crossings(p, |height, exit| w += if height > p[self.axis] { exit } else { 0 });
        w
    }

    /// The winding number at coordinate `at` (along the axis) of the line whose
    /// [`WindingGrid::crossings`] these are: the same as [`WindingGrid::winding`] of that point.
    pub fn winding_on_line(crossings: &[(f64, i32)], at: f64) -> i32 {
        crossings.iter().map(|&(height, exit)| if height > at { exit } else { 0 }).sum()
    }
}

/// `p` in the coordinates of a grid along `axis`: turned cyclically so that the axis is the third.
fn turn(axis: usize, p: V3) -> V3 {
    V3::new(p[(axis + 1) % 3], p[(axis + 2) % 3], p[axis])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> [V3; 3] {
        [V3::new(0.0, 0.0, 0.0), V3::new(1.0, 0.0, 0.0), V3::new(0.0, 1.0, 0.0)]
    }

    #[test]
    fn ray_meets_a_triangle_only_ahead_and_inside() {
        let [a, b, c] = tri();
        let down = -V3::z();
        assert_eq!(ray_triangle(V3::new(0.2, 0.2, 2.0), down, a, b, c), Some(2.0));
        assert_eq!(ray_triangle(V3::new(0.2, 0.2, -2.0), down, a, b, c), None, "behind the origin");
        assert_eq!(ray_triangle(V3::new(0.8, 0.8, 2.0), down, a, b, c), None, "past the hypotenuse");
        assert_eq!(ray_triangle(V3::new(0.2, 0.2, 2.0), V3::x(), a, b, c), None, "parallel");
    }

    #[test]
    fn closest_point_covers_face_edge_and_corner_regions() {
        let [a, b, c] = tri();
        let near = |p: V3, want: V3| assert!((closest_point_on_triangle(p, a, b, c) - want).norm() < 1e-15, "{p:?}");
        near(V3::new(0.2, 0.3, 5.0), V3::new(0.2, 0.3, 0.0));
        near(V3::new(0.5, -1.0, 1.0), V3::new(0.5, 0.0, 0.0));
        near(V3::new(1.0, 1.0, 0.0), V3::new(0.5, 0.5, 0.0));
        near(V3::new(-1.0, -1.0, 0.0), a);
        near(V3::new(3.0, -0.5, 0.0), b);
        near(V3::new(-0.5, 3.0, 0.0), c);
    }

    #[test]
    fn invalid_meshes_are_refused_with_the_culprit_named() {
        assert_eq!(Solid::new(&TriMesh::default()).err(), Some(SolidError::NoTriangles));
        let mesh = TriMesh::new(vec![[0.0; 3]; 3], vec![[0, 1, 7]]);
        assert_eq!(Solid::new(&mesh).err(), Some(SolidError::VertexOutOfRange { triangle: 0, vertex: 7, vertices: 3 }));
        let mesh = TriMesh::new(vec![[0.0; 3], [f32::NAN, 0.0, 0.0], [0.0; 3]], vec![[0, 1, 2]]);
        assert!(matches!(Solid::new(&mesh), Err(SolidError::NonFinite { vertex: 1, .. })));
    }
}

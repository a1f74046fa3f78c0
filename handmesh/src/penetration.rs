//! Which vertices penetrate, how deep, and where they would have to go.
//!
//! Two kinds of penetration, both decided by winding numbers on a
//! [`Solid`] (see [`crate::inside`]):
//!
//! * **Hand–hand**: vertex `v` of mesh A penetrates mesh B when B's winding
//!   number at `v` is at least 1 ([`Solid::contains`]).
//! * **Self**: vertex `v` of a mesh penetrates itself when the point just
//!   outside the surface at `v` is still enclosed by the surface
//!   ([`Solid::vertex_winding`] ≥ 1): other parts of the same hand wrap
//!   around it, as when a fingertip is pushed into the palm. Equivalently,
//!   `v` lies on the boundary of the region the surface covers twice, which
//!   is the region [`crate::volume`] measures as self-intersection volume. A
//!   surface that does not pass through itself has no such vertex, however
//!   tightly it is folded. Rays from a vertex can pass under its own
//!   one-ring where the surface is crumpled to a sharp ridge (a skinning
//!   crease), so a vertex also needs the point a hair out along its normal
//!   to be inside ([`self_penetrating`]).
//!
//! # Depth and target
//!
//! The paper's collision loss moves each penetrating vertex to the nearest
//! surface point "whose normal disagrees" with the vertex's. Here that is the
//! nearest point on a triangle whose unit normal has a negative dot product
//! with the vertex normal, and not in the vertex's one-ring. For
//! self-penetration this is also how deep the vertex is: the normal rule is
//! what tells the surface the vertex is inside (the palm, facing the
//! fingertip) from the vertex's own neighbourhood (facing the same way).
//! For hand–hand, the depth is the plain distance to the other solid's
//! surface (how far the vertex is from getting out), and the target still
//! follows the normal rule, so that a vertex past the middle of a thin part
//! is pushed back the way it came rather than through.
//!
//! Known limit of the normal rule, as in the paper: a vertex whose normal is
//! perpendicular to the surface it is inside (the side of a finger sunk
//! deeper than its own radius) finds its target on a farther part.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::Serialize;
use thiserror::Error;

use crate::arap::ArapError;
use crate::inside::{Nearest, Solid, SolidError};
use crate::TriMesh;

type V3 = Vector3<f64>;

/// One penetrating vertex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Penetration {
    /// Index of the vertex in its own mesh (never a cap centre).
    pub vertex: u32,
    /// Distance (m) to the surface it is inside.
    pub depth: f64,
    /// The surface point the collision loss pulls the vertex to.
    pub target: V3,
}

/// How far off the surface (m) the second opinion of [`self_penetrating`]
/// looks: well above f64 rounding at hand scale, well below any penetration
/// worth the name.
pub const OFFSET_CHECK: f64 = 2e-5;

/// Whether mesh vertex `v` penetrates the rest of its own surface: other
/// parts enclose it as seen from the vertex ([`Solid::vertex_winding`]) and
/// the point [`OFFSET_CHECK`] out along its normal is inside the solid. The
/// second test removes false positives at crumpled vertices (a skinning
/// crease folded to a sharp ridge), where rays from the vertex itself can
/// pass under its own one-ring and count the exit through the next ring.
pub fn self_penetrating(solid: &Solid, v: u32) -> bool {
    solid.vertex_winding(v) >= 1 && solid.winding_number(solid.position(v) + OFFSET_CHECK * solid.vertex_normal(v)) >= 1
}

/// The vertices of `solid`'s own mesh that penetrate its surface elsewhere.
pub fn self_penetrations(solid: &Solid) -> Vec<Penetration> {
    (0..solid.mesh_vertex_count() as u32)
        .filter(|&v| self_penetrating(solid, v))
        .filter_map(|v| {
            // Every closed surface has triangles facing any way, so the
            // fallback (anything outside the one-ring) is for degenerate meshes.
            let hit = disagreeing_nearest(solid, v, solid).or_else(|| solid.nearest(solid.position(v), |t| !solid.triangle_has_vertex(t, v)))?;
            Some(Penetration { vertex: v, depth: hit.distance, target: hit.point })
        })
        .collect()
}

/// The vertices of `mesh`'s own mesh that lie inside `other`.
pub fn penetrations_into(mesh: &Solid, other: &Solid) -> Vec<Penetration> {
    let (lo, hi) = other.bounds();
    (0..mesh.mesh_vertex_count() as u32)
        .filter(|&v| {
            let p = mesh.position(v);
            (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]) && other.contains(p)
        })
        .filter_map(|v| {
            let p = mesh.position(v);
            let plain = other.nearest(p, |_| true)?;
            let target = disagreeing_nearest(mesh, v, other).unwrap_or(plain);
            Some(Penetration { vertex: v, depth: plain.distance, target: target.point })
        })
        .collect()
}

/// The nearest point of `surface` to vertex `v` of `mesh` on a triangle
/// facing against the vertex normal and outside the vertex's one-ring (which
/// only matters when `surface` is `mesh`'s own).
fn disagreeing_nearest(mesh: &Solid, v: u32, surface: &Solid) -> Option<Nearest> {
    let n = mesh.vertex_normal(v);
    let own = std::ptr::eq(mesh, surface);
    surface.nearest(mesh.position(v), |t| surface.face_normal(t).dot(&n) < 0.0 && !(own && surface.triangle_has_vertex(t, v)))
}

/// Penetration figures of a set of vertices, as reported.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DepthSummary {
    /// Number of penetrations summarised; each vertex appears at most once per kind
    /// (self, or into one other mesh).
    pub penetrating_vertices: usize,
    /// Largest depth, in millimetres (0 when nothing penetrates).
    pub max_depth_mm: f64,
}

impl DepthSummary {
    /// The count and largest depth of `penetrations` (depths converted from metres to mm).
    pub fn of(penetrations: &[Penetration]) -> Self {
        Self { penetrating_vertices: penetrations.len(), max_depth_mm: penetrations.iter().map(|p| p.depth * 1e3).fold(0.0, f64::max) }
    }
}

/// Why collision queries cannot run on a set of meshes.
#[derive(Debug, Error)]
pub enum CollisionError {
    /// A mesh cannot be made a [`Solid`].
    #[error("mesh {index}")]
    Mesh {
        /// Index of the mesh in the input.
        index: usize,
        /// Why it cannot.
        #[source]
        source: SolidError,
    },
    /// Deforming a mesh during [`refine`](crate::refine()) failed.
    #[error("mesh {index}")]
    Arap {
        /// Index of the mesh in the input.
        index: usize,
        /// Why the ARAP solve failed.
        #[source]
        source: ArapError,
    },
}

impl CollisionError {
    /// Index of the mesh the error is about.
    pub fn mesh(&self) -> usize {
        match self {
            Self::Mesh { index, .. } | Self::Arap { index, .. } => *index,
        }
    }
}

/// Builds the [`Solid`] of every mesh, naming the mesh that fails.
pub fn solids(meshes: &[TriMesh]) -> Result<Vec<Solid>, CollisionError> {
    meshes.iter().enumerate().map(|(index, m)| Solid::new(m).map_err(|source| CollisionError::Mesh { index, source })).collect()
}

/// Every penetration among a set of solids.
#[derive(Clone, Debug, Default)]
pub struct Detection {
    /// Per mesh, its self-penetrating vertices (empty when not asked for).
    pub self_penetrations: Vec<Vec<Penetration>>,
    /// For each ordered pair `(a, b)`, `a ≠ b`, the vertices of `a` inside `b`.
    pub into: Vec<((usize, usize), Vec<Penetration>)>,
}

impl Detection {
    /// Runs the self test (when `self_collisions`) and every pairwise test.
    pub fn run(solids: &[Solid], self_collisions: bool) -> Self {
        let self_penetrations = solids.iter().map(|s| if self_collisions { self_penetrations(s) } else { Vec::new() }).collect();
        let mut into = Vec::new();
        for a in 0..solids.len() {
            for b in (0..solids.len()).filter(|&b| b != a) {
                into.push(((a, b), penetrations_into(&solids[a], &solids[b])));
            }
        }
        Self { self_penetrations, into }
    }

    /// Whether no vertex penetrates anything.
    pub fn is_empty(&self) -> bool {
        self.self_penetrations.iter().all(Vec::is_empty) && self.into.iter().all(|(_, p)| p.is_empty())
    }

    /// For mesh `m`, each penetrating vertex once, with its deepest
    /// penetration, in vertex order.
    pub fn deepest_per_vertex(&self, m: usize) -> Vec<Penetration> {
        let mut best: BTreeMap<u32, Penetration> = BTreeMap::new();
        let own = self.self_penetrations.get(m).into_iter().flatten();
        let others = self.into.iter().filter(|((a, _), _)| *a == m).flat_map(|(_, p)| p);
        for p in own.chain(others) {
            best.entry(p.vertex)
                .and_modify(|q| {
                    if p.depth > q.depth {
                        *q = *p
                    }
                })
                .or_insert(*p);
        }
        best.into_values().collect()
    }
}

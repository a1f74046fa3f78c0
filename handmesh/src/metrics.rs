//! The physical-plausibility metrics of the paper's supplementary table:
//! maximum penetration depth (mm) and intersection volume (cm³), for each
//! mesh against itself and for each pair of meshes.

use std::fmt;

use serde::Serialize;

use crate::penetration::{solids, CollisionError, DepthSummary, Detection};
use crate::volume::{intersection_volume, self_intersection_volume};
use crate::{Topology, TriMesh};

/// The paper's voxel size (0.5 cm) and a finer one (0.1 cm), in metres:
/// 0.5 cm voxels are coarse next to a finger.
pub const DEFAULT_VOXEL_SIZES: [f64; 2] = [0.005, 0.001];

/// An intersection volume measured with one voxel size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoxelVolume {
    /// Side of the voxels, in centimetres.
    pub voxel_cm: f64,
    /// The volume counted, in cm³.
    pub volume_cm3: f64,
}

/// One mesh against itself.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SelfMetrics {
    /// Vertices of the mesh that penetrate its own surface elsewhere.
    pub penetration: DepthSummary,
    /// Self-intersection volume (covered twice by the surface), one per voxel size asked for.
    pub volumes: Vec<VoxelVolume>,
}

/// One pair of meshes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairMetrics {
    /// Index of the first mesh, in input order.
    pub a: usize,
    /// Index of the second mesh; always greater than `a`.
    pub b: usize,
    /// Vertices of `a` inside `b`.
    pub a_in_b: DepthSummary,
    /// Vertices of `b` inside `a`.
    pub b_in_a: DepthSummary,
    /// Volume inside both meshes, one per voxel size asked for.
    pub volumes: Vec<VoxelVolume>,
}

/// Penetration depth and intersection volume of a set of meshes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollisionMetrics {
    /// Per mesh, in input order.
    pub meshes: Vec<SelfMetrics>,
    /// Every unordered pair `a < b`.
    pub pairs: Vec<PairMetrics>,
}

impl CollisionMetrics {
    /// Measures `meshes`, with a volume for each of `voxel_sizes` (m).
    pub fn measure(meshes: &[TriMesh], voxel_sizes: &[f64]) -> Result<Self, CollisionError> {
        let solids = solids(meshes)?;
        let detection = Detection::run(&solids, true);
        let volumes =
            |f: &dyn Fn(f64) -> f64| voxel_sizes.iter().map(|&s| VoxelVolume { voxel_cm: s * 1e2, volume_cm3: f(s) * 1e6 }).collect::<Vec<_>>();
        let meshes_out = solids
            .iter()
            .zip(&detection.self_penetrations)
            .map(|(s, p)| SelfMetrics { penetration: DepthSummary::of(p), volumes: volumes(&|size| self_intersection_volume(s, size)) })
            .collect();
        let into = |a: usize, b: usize| {
            detection.into.iter().find(|(pair, _)| *pair == (a, b)).map_or(DepthSummary::default(), |(_, p)| DepthSummary::of(p))
        };
        let mut pairs = Vec::new();
        for a in 0..solids.len() {
            for b in a + 1..solids.len() {
                pairs.push(PairMetrics {
                    a,
                    b,
                    a_in_b: into(a, b),
                    b_in_a: into(b, a),
                    volumes: volumes(&|size| intersection_volume(&solids[a], &solids[b], size)),
                });
            }
        }
        Ok(Self { meshes: meshes_out, pairs })
    }

    /// The largest penetration depth of any kind (mm).
    pub fn max_depth_mm(&self) -> f64 {
        self.summaries().map(|s| s.max_depth_mm).fold(0.0, f64::max)
    }

    /// Penetrating vertices of any kind, counted once per kind.
    pub fn penetrating_vertices(&self) -> usize {
        self.summaries().map(|s| s.penetrating_vertices).sum()
    }

    fn summaries(&self) -> impl Iterator<Item = &DepthSummary> {
        self.meshes.iter().map(|m| &m.penetration).chain(self.pairs.iter().flat_map(|p| [&p.a_in_b, &p.b_in_a]))
    }
}

/// A mesh's edges with their lengths in a reference pose, to measure how much another pose
/// of the same mesh (same vertex order) stretches each edge.
pub struct EdgeLengths {
    edges: Vec<((u32, u32), f64)>,
}

impl EdgeLengths {
    /// Every edge of `mesh` (once, as `(lo, hi)`) of non-zero length.
    pub fn new(mesh: &TriMesh) -> Self {
        let length = |(a, b): (u32, u32)| (mesh.vertex(a) - mesh.vertex(b)).norm();
        EdgeLengths { edges: Topology::new(mesh).edge_faces.into_keys().map(|e| (e, length(e))).filter(|&(_, l)| l > 0.0).collect() }
    }

    /// `(l₁ / l₀, edge)` of every edge, `l₁` its length with the vertices at `positions`.
    pub fn ratios<'a>(&'a self, positions: &'a [[f32; 3]]) -> impl Iterator<Item = (f64, (u32, u32))> + 'a {
        let at = |v: u32| nalgebra::Vector3::from(positions[v as usize].map(f64::from));
        self.edges.iter().map(move |&((a, b), l0)| ((at(a) - at(b)).norm() / l0, (a, b)))
    }
}

/// Relative length change `|l₁ − l₀| / l₀` of every edge between two poses of one mesh
/// (`after` has `before`'s triangles): how much a deformation such as [`crate::refine()`]
/// changed the shape.
pub fn edge_strains(before: &TriMesh, after: &TriMesh) -> Vec<f64> {
    EdgeLengths::new(before).ratios(&after.positions).map(|(ratio, _)| (ratio - 1.0).abs()).collect()
}

/// How far a deformation took a mesh from a reference pose of it (same vertices).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Distortion {
    /// Mean relative edge-length change `|l₁ − l₀| / l₀`.
    pub mean_edge_change: f64,
    /// Largest relative edge-length change.
    pub max_edge_change: f64,
    /// Largest distance (mm) a vertex moved.
    pub max_displacement_mm: f64,
}

impl Distortion {
    /// `after` against `before`, `edges` being [`EdgeLengths::new`] of `before`.
    pub fn between(edges: &EdgeLengths, before: &[[f32; 3]], after: &[[f32; 3]]) -> Self {
        let (sum, count, max_edge_change) =
            edges.ratios(after).map(|(r, _)| (r - 1.0).abs()).fold((0.0, 0usize, 0.0f64), |(s, n, m), e| (s + e, n + 1, m.max(e)));
        let distance = |(p, q): (&[f32; 3], &[f32; 3])| (0..3).map(|k| f64::from(p[k] - q[k]).powi(2)).sum::<f64>().sqrt();
        Self {
            mean_edge_change: sum / count.max(1) as f64,
            max_edge_change,
            max_displacement_mm: 1e3 * before.iter().zip(after).map(distance).fold(0.0, f64::max),
        }
    }
}

fn write_volumes(f: &mut fmt::Formatter<'_>, volumes: &[VoxelVolume]) -> fmt::Result {
    for v in volumes {
        write!(f, ", volume {:.3} cm³ @ {} cm", v.volume_cm3, v.voxel_cm)?;
    }
    Ok(())
}

impl fmt::Display for CollisionMetrics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, m) in self.meshes.iter().enumerate() {
            write!(f, "mesh {i} self: {} penetrating vertices, max depth {:.3} mm", m.penetration.penetrating_vertices, m.penetration.max_depth_mm)?;
            write_volumes(f, &m.volumes)?;
            writeln!(f)?;
        }
        for p in &self.pairs {
            write!(
                f,
                "meshes {}–{}: {} + {} penetrating vertices, max depth {:.3} mm",
                p.a,
                p.b,
                p.a_in_b.penetrating_vertices,
                p.b_in_a.penetrating_vertices,
                p.a_in_b.max_depth_mm.max(p.b_in_a.max_depth_mm)
            )?;
            write_volumes(f, &p.volumes)?;
            writeln!(f)?;
        }
        Ok(())
    }
}

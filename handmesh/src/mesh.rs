use std::collections::HashMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A triangle mesh: positions (metres) and counter-clockwise triangles, so
/// that `(b - a) × (c - a)` points out of the surface.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriMesh {
    /// Vertex positions in metres.
    pub positions: Vec<[f32; 3]>,
    /// Vertex-index triples into `positions`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The mesh with these positions (metres) and triangles; nothing is checked (see
    /// [`Topology`](crate::Topology) for that).
    pub fn new(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> Self {
        Self { positions, triangles }
    }

    /// Position of vertex `i`, widened to f64 for the geometry that builds on it.
    pub fn vertex(&self, i: u32) -> Vector3<f64> {
        let p = self.positions[i as usize];
        Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    /// The three corners of triangle `t`, in f64.
    pub fn corners(&self, t: usize) -> [Vector3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [self.vertex(a), self.vertex(b), self.vertex(c)]
    }

    /// Unnormalised face normal; its length is twice the triangle's area.
    pub fn face_normal(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(t);
        (b - a).cross(&(c - a))
    }

    /// Area-weighted vertex normals, normalised.
    pub fn vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut normals = vec![Vector3::zeros(); self.positions.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let n = self.face_normal(t);
            for &v in tri {
                normals[v as usize] += n;
            }
        }
        for n in &mut normals {
            let len = n.norm();
            if len > 0.0 {
                *n /= len;
            }
        }
        normals
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for an empty mesh.
    pub fn bounding_box(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(mut lo, mut hi), p| {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
            (lo, hi)
        }))
    }

    /// Triangles whose area is below `min_area` (m²) or that repeat a vertex.
    pub fn degenerate_triangles(&self, min_area: f64) -> Vec<usize> {
        (0..self.triangles.len())
            .filter(|&t| {
                let [a, b, c] = self.triangles[t];
                a == b || b == c || a == c || self.face_normal(t).norm() * 0.5 < min_area
            })
            .collect()
    }

    /// The same surface seen from the other side: every triangle reversed.
    pub fn flipped(&self) -> TriMesh {
        TriMesh { positions: self.positions.clone(), triangles: self.triangles.iter().map(|&[a, b, c]| [a, c, b]).collect() }
    }
}

/// Merges vertices that share a position exactly (after rounding to
/// `tolerance` metres), as glTF and OBJ files split vertices at UV seams.
///
/// Returns the welded mesh and, for each input vertex, its welded index. The
/// welded order is the order of first appearance, so welding is deterministic.
pub fn weld_by_position(positions: &[[f32; 3]], triangles: &[[u32; 3]], tolerance: f32) -> (TriMesh, Vec<u32>) {
    let key = |p: &[f32; 3]| p.map(|x| (x / tolerance).round() as i64);
    let mut index_of: HashMap<[i64; 3], u32> = HashMap::new();
    let mut welded = Vec::new();
    let remap: Vec<u32> = positions
        .iter()
        .map(|p| {
            *index_of.entry(key(p)).or_insert_with(|| {
                welded.push(*p);
                (welded.len() - 1) as u32
            })
        })
        .collect();
    let triangles = triangles.iter().map(|t| t.map(|v| remap[v as usize])).collect();
    (TriMesh::new(welded, triangles), remap)
}

//! One step of Catmull–Clark subdivision of a quad mesh, with the stencil of
//! every new vertex kept, so that any per-vertex attribute of the input
//! (skin weights, shape targets) can be carried through exactly.

use std::collections::{BTreeMap, HashMap};

use nalgebra::Vector3;

/// A sparse linear combination of input vertices: `(input index, coefficient)`.
pub type Stencil = Vec<(u32, f64)>;

/// A quad mesh with face-varying UVs (one UV per face corner, as UV seams need).
#[derive(Clone, Debug, Default)]
pub struct QuadMesh {
    /// Vertex positions (the caller's units; subdivision is linear in them).
    pub positions: Vec<Vector3<f64>>,
    /// Counter-clockwise quads.
    pub quads: Vec<[u32; 4]>,
    /// UV of each corner of each quad, in the order of its `quads` entry
    /// ([`catmull_clark`] reads a missing entry as four (0, 0) corners).
    pub corner_uvs: Vec<[[f64; 2]; 4]>,
}

/// The result of one subdivision step.
#[derive(Clone, Debug)]
pub struct Subdivided {
    /// The subdivided mesh: four quads per input quad, each with its UVs.
    pub mesh: QuadMesh,
    /// For each output vertex, its combination of input vertices.
    pub stencils: Vec<Stencil>,
}

fn edge_key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

fn add(acc: &mut BTreeMap<u32, f64>, stencil: &[(u32, f64)], scale: f64) {
    for &(i, c) in stencil {
        *acc.entry(i).or_default() += c * scale;
    }
}

/// Catmull–Clark with the boundary treated as a crease: boundary edge points
/// are edge midpoints and boundary vertices follow the cubic B-spline rule
/// `(a + 6v + b) / 8`, so the boundary stays a curve of the boundary alone.
/// UVs are subdivided linearly per face, which keeps seams where they are.
///
/// Output vertices: first one per input vertex (same order), then one per
/// edge (sorted by vertex pair), then one per face (input order).
pub fn catmull_clark(input: &QuadMesh) -> Subdivided {
    let n = input.positions.len();
    let mut edge_faces: BTreeMap<(u32, u32), Vec<usize>> = BTreeMap::new();
    for (f, q) in input.quads.iter().enumerate() {
        for k in 0..4 {
            edge_faces.entry(edge_key(q[k], q[(k + 1) % 4])).or_default().push(f);
        }
    }
    let edge_index: HashMap<(u32, u32), u32> = edge_faces.keys().enumerate().map(|(i, &e)| (e, (n + i) as u32)).collect();
    let face_base = n + edge_faces.len();

    let face_stencils: Vec<Stencil> = input.quads.iter().map(|q| q.iter().map(|&v| (v, 0.25)).collect()).collect();

    let mut stencils: Vec<Stencil> = vec![Vec::new(); face_base + input.quads.len()];
    // Edge points, and per-vertex sums for the vertex rule.
    let mut boundary_neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut edge_midpoint_sum: Vec<BTreeMap<u32, f64>> = vec![BTreeMap::new(); n];
    let mut valence = vec![0usize; n];
    for (&(a, b), faces) in &edge_faces {
        let mut acc = BTreeMap::new();
        if faces.len() == 1 {
            add(&mut acc, &[(a, 0.5), (b, 0.5)], 1.0);
            boundary_neighbours[a as usize].push(b);
            boundary_neighbours[b as usize].push(a);
        } else {
            add(&mut acc, &[(a, 1.0), (b, 1.0)], 0.25);
            for &f in faces {
                add(&mut acc, &face_stencils[f], 0.25);
            }
        }
        stencils[edge_index[&(a, b)] as usize] = acc.into_iter().collect();
        for (v, w) in [(a, b), (b, a)] {
            valence[v as usize] += 1;
            add(&mut edge_midpoint_sum[v as usize], &[(v, 0.5), (w, 0.5)], 1.0);
        }
    }
    let mut face_point_sum: Vec<BTreeMap<u32, f64>> = vec![BTreeMap::new(); n];
    let mut face_count = vec![0usize; n];
    for (f, q) in input.quads.iter().enumerate() {
        for &v in q {
            add(&mut face_point_sum[v as usize], &face_stencils[f], 1.0);
            face_count[v as usize] += 1;
        }
    }
    for v in 0..n {
        let mut acc = BTreeMap::new();
        if let [a, b] = boundary_neighbours[v][..] {
            add(&mut acc, &[(a, 0.125), (v as u32, 0.75), (b, 0.125)], 1.0);
        } else if valence[v] > 0 {
            let k = valence[v] as f64;
            let q: Stencil = face_point_sum[v].iter().map(|(&i, &c)| (i, c / face_count[v] as f64)).collect();
            let r: Stencil = edge_midpoint_sum[v].iter().map(|(&i, &c)| (i, c / k)).collect();
            add(&mut acc, &q, 1.0 / k);
            add(&mut acc, &r, 2.0 / k);
            add(&mut acc, &[(v as u32, 1.0)], (k - 3.0) / k);
        }
        stencils[v] = acc.into_iter().collect();
    }
    for (f, s) in face_stencils.into_iter().enumerate() {
        stencils[face_base + f] = s;
    }

    let positions = stencils.iter().map(|s| s.iter().fold(Vector3::zeros(), |p, &(i, c)| p + input.positions[i as usize] * c)).collect();
    let mut quads = Vec::with_capacity(input.quads.len() * 4);
    let mut corner_uvs = Vec::with_capacity(input.quads.len() * 4);
    for (f, q) in input.quads.iter().enumerate() {
        let uv = input.corner_uvs.get(f).copied().unwrap_or([[0.0; 2]; 4]);
        let mid = |i: usize, j: usize| [(uv[i][0] + uv[j][0]) * 0.5, (uv[i][1] + uv[j][1]) * 0.5];
        let centre = [uv.iter().map(|t| t[0]).sum::<f64>() / 4.0, uv.iter().map(|t| t[1]).sum::<f64>() / 4.0];
        let face_point = (face_base + f) as u32;
        for k in 0..4 {
            let (prev, next) = ((k + 3) % 4, (k + 1) % 4);
            quads.push([q[k], edge_index[&edge_key(q[k], q[next])], face_point, edge_index[&edge_key(q[prev], q[k])]]);
            corner_uvs.push([uv[k], mid(k, next), centre, mid(prev, k)]);
        }
    }
    Subdivided { mesh: QuadMesh { positions, quads, corner_uvs }, stencils }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> QuadMesh {
        let idx = |i: usize, j: usize| (i * (n + 1) + j) as u32;
        let mut mesh = QuadMesh::default();
        for i in 0..=n {
            for j in 0..=n {
                mesh.positions.push(Vector3::new(j as f64, i as f64, 0.0));
            }
        }
        for i in 0..n {
            for j in 0..n {
                mesh.quads.push([idx(i, j), idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j)]);
                mesh.corner_uvs.push([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
            }
        }
        mesh
    }

    #[test]
    fn counts_and_partition_of_unity() {
        let input = grid(3);
        let out = catmull_clark(&input);
        let edges = 2 * 3 * 4;
        assert_eq!(out.mesh.positions.len(), 16 + edges + 9);
        assert_eq!(out.mesh.quads.len(), 36);
        for s in &out.stencils {
            let sum: f64 = s.iter().map(|&(_, c)| c).sum();
            assert!((sum - 1.0).abs() < 1e-12, "stencil sums to {sum}");
        }
    }

    #[test]
    fn flat_grid_stays_flat_and_interior_vertices_stay_put() {
        let out = catmull_clark(&grid(4));
        assert!(out.mesh.positions.iter().all(|p| p.z == 0.0));
        // The centre vertex of a regular flat grid is a fixed point.
        let centre = 2 * 5 + 2;
        assert!((out.mesh.positions[centre] - Vector3::new(2.0, 2.0, 0.0)).norm() < 1e-12);
    }
}

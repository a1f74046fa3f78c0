use std::collections::{BTreeMap, HashMap};

use serde::Serialize;

use crate::TriMesh;

/// The edge structure of a triangle mesh, derived once.
#[derive(Clone, Debug)]
pub struct Topology {
    /// Every undirected edge `(lo, hi)` with the triangles that use it.
    pub edge_faces: BTreeMap<(u32, u32), Vec<u32>>,
    vertex_count: usize,
    triangles: Vec<[u32; 3]>,
}

/// What [`Topology::report`] finds, in a form that prints and serialises.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopologyReport {
    /// Vertices of the mesh, used or not.
    pub vertices: usize,
    /// Triangles of the mesh.
    pub triangles: usize,
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edge count of each boundary loop, longest first.
    pub boundary_loops: Vec<usize>,
    /// Every edge has one or two triangles.
    pub edge_manifold: bool,
    /// Every interior edge is used once in each direction.
    pub consistently_oriented: bool,
    /// Vertices used by no triangle.
    pub unused_vertices: usize,
    /// Pieces of the mesh connected through edges, counting used vertices only.
    pub connected_components: usize,
}

impl Topology {
    /// Collects the edges of `mesh` and the triangles on each; the mesh is copied, so
    /// the topology outlives it.
    pub fn new(mesh: &TriMesh) -> Self {
        let mut edge_faces: BTreeMap<(u32, u32), Vec<u32>> = BTreeMap::new();
        for (t, tri) in mesh.triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                edge_faces.entry((a.min(b), a.max(b))).or_default().push(t as u32);
            }
        }
        Self { edge_faces, vertex_count: mesh.positions.len(), triangles: mesh.triangles.clone() }
    }

    /// Whether no edge is shared by more than two triangles (a boundary edge has one).
    pub fn is_edge_manifold(&self) -> bool {
        self.edge_faces.values().all(|f| f.len() <= 2)
    }

    /// Whether every edge shared by two triangles is traversed in opposite
    /// directions by them, i.e. the winding (and so the normals) agree.
    pub fn is_consistently_oriented(&self) -> bool {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for tri in &self.triangles {
            for k in 0..3 {
                *directed.entry((tri[k], tri[(k + 1) % 3])).or_default() += 1;
            }
        }
        directed.iter().all(|(&(a, b), &n)| n == 1 && directed.get(&(b, a)).is_none_or(|&m| m == 1))
    }

    /// Directed boundary edges, oriented as their one triangle walks them.
    fn boundary_edges(&self) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for (&(lo, hi), faces) in &self.edge_faces {
            if let [t] = faces[..] {
                let tri = self.triangles[t as usize];
                let forward = (0..3).any(|k| tri[k] == lo && tri[(k + 1) % 3] == hi);
                out.push(if forward { (lo, hi) } else { (hi, lo) });
            }
        }
        out
    }

    /// The boundary as closed loops of vertex indices, each in the direction
    /// its triangles walk it, starting at its smallest index; longest first.
    ///
    /// Assumes each boundary vertex starts at most one boundary edge, which
    /// holds for manifold meshes; a vertex shared by two loops splits them
    /// at the first edge found.
    pub fn boundary_loops(&self) -> Vec<Vec<u32>> {
        let mut next: BTreeMap<u32, u32> = self.boundary_edges().into_iter().collect();
        let mut loops = Vec::new();
        while let Some((&start, _)) = next.iter().next() {
            let mut lp = vec![start];
            let mut v = next.remove(&start).expect("start is a key");
            while v != start {
                lp.push(v);
                match next.remove(&v) {
                    Some(w) => v = w,
                    None => break,
                }
            }
            loops.push(lp);
        }
        loops.sort_by(|a, b| b.len().cmp(&a.len()).then(a.cmp(b)));
        loops
    }

    /// Vertex adjacency lists, each sorted.
    pub fn neighbours(&self) -> Vec<Vec<u32>> {
        let mut adj = vec![Vec::new(); self.vertex_count];
        for &(a, b) in self.edge_faces.keys() {
            adj[a as usize].push(b);
            adj[b as usize].push(a);
        }
        for list in &mut adj {
            list.sort_unstable();
        }
        adj
    }

    /// Number of connected components over the used vertices.
    pub fn connected_components(&self) -> usize {
        let adj = self.neighbours();
        let mut seen = vec![false; self.vertex_count];
        let mut components = 0;
        for s in 0..self.vertex_count {
            if seen[s] || adj[s].is_empty() {
                continue;
            }
            components += 1;
            let mut stack = vec![s];
            seen[s] = true;
            while let Some(v) = stack.pop() {
                for &w in &adj[v] {
                    if !seen[w as usize] {
                        seen[w as usize] = true;
                        stack.push(w as usize);
                    }
                }
            }
        }
        components
    }

    /// Every check at once, as a [`TopologyReport`].
    pub fn report(&self) -> TopologyReport {
        let mut used = vec![false; self.vertex_count];
        for tri in &self.triangles {
            for &v in tri {
                used[v as usize] = true;
            }
        }
        TopologyReport {
            vertices: self.vertex_count,
            triangles: self.triangles.len(),
            edges: self.edge_faces.len(),
            boundary_loops: self.boundary_loops().iter().map(Vec::len).collect(),
            edge_manifold: self.is_edge_manifold(),
            consistently_oriented: self.is_consistently_oriented(),
            unused_vertices: used.iter().filter(|u| !**u).count(),
            connected_components: self.connected_components(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square split into two triangles, counter-clockwise seen from +z.
    fn square() -> TriMesh {
        TriMesh::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]], vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn square_has_one_boundary_loop_of_four_edges() {
        let report = Topology::new(&square()).report();
        assert_eq!(report.boundary_loops, vec![4]);
        assert!(report.edge_manifold && report.consistently_oriented);
        assert_eq!(report.edges, 5);
        assert_eq!(Topology::new(&square()).boundary_loops(), vec![vec![0, 1, 2, 3]]);
    }

    #[test]
    fn one_flipped_triangle_breaks_orientation() {
        let mut mesh = square();
        mesh.triangles[1] = [0, 3, 2];
        assert!(!Topology::new(&mesh).is_consistently_oriented());
    }

    #[test]
    fn three_triangles_on_one_edge_are_not_manifold() {
        let mut mesh = square();
        mesh.positions.push([0.5, 0.5, 1.0]);
        mesh.triangles.push([0, 2, 4]);
        assert!(!Topology::new(&mesh).is_edge_manifold());
    }
}

//! Weighted undirected graphs of template meshes, their Laplacians and Graclus-style
//! coarsening.

use std::collections::BTreeMap;

use faer::{Mat, Side};
use handmesh::TriMesh;
use serde::{Deserialize, Serialize};

use super::TemplateError;

/// A weighted undirected graph without self-loops; each edge is stored once with `a < b`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Graph {
    /// Number of vertices.
    pub size: usize,
    /// Edges `(a, b, weight)` with `a < b`, sorted.
    pub edges: Vec<(u32, u32, f64)>,
}

impl Graph {
    /// The vertex-adjacency graph of a triangle mesh, every edge with weight 1
    /// (the paper's A of the graph Laplacian L = D − A).
    pub fn from_mesh(mesh: &TriMesh) -> Result<Self, TemplateError> {
        let size = mesh.positions.len();
        let mut edges = BTreeMap::new();
        for (t, tri) in mesh.triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if a as usize >= size || b as usize >= size {
                    return Err(TemplateError::BadTriangle { triangle: t, vertices: size });
                }
                if a != b {
                    edges.insert((a.min(b), a.max(b)), 1.0);
                }
            }
        }
        Ok(Self { size, edges: edges.into_iter().map(|((a, b), w)| (a, b, w)).collect() })
    }

    /// Weighted degree of every vertex (row sums of A).
    pub fn degrees(&self) -> Vec<f64> {
        let mut d = vec![0.0; self.size];
        for &(a, b, w) in &self.edges {
            d[a as usize] += w;
            d[b as usize] += w;
        }
        d
    }

    /// Neighbour lists `(neighbour, weight)`.
    fn adjacency(&self) -> Vec<Vec<(u32, f64)>> {
        let mut adj = vec![Vec::new(); self.size];
        for &(a, b, w) in &self.edges {
            adj[a as usize].push((b, w));
            adj[b as usize].push((a, w));
        }
        adj
    }

    /// Number of connected components (each isolated vertex counts as one).
    pub fn connected_components(&self) -> usize {
        let adj = self.adjacency();
        let mut seen = vec![false; self.size];
        let mut components = 0;
        for start in 0..self.size {
            if seen[start] {
                continue;
            }
            components += 1;
            seen[start] = true;
            let mut stack = vec![start];
            while let Some(v) = stack.pop() {
                for &(n, _) in &adj[v] {
                    if !seen[n as usize] {
                        seen[n as usize] = true;
                        stack.push(n as usize);
                    }
                }
            }
        }
        components
    }

    /// The combinatorial Laplacian L = D − A as a dense symmetric matrix.
    pub fn laplacian(&self) -> Mat<f64> {
        let mut l = Mat::<f64>::zeros(self.size, self.size);
        for &(a, b, w) in &self.edges {
            let (a, b) = (a as usize, b as usize);
            l[(a, b)] -= w;
            l[(b, a)] -= w;
            l[(a, a)] += w;
            l[(b, b)] += w;
        }
        l
    }

    /// Largest eigenvalue of the Laplacian, which the Chebyshev filter needs to rescale the
    /// spectrum into [−1, 1].
    pub fn lambda_max(&self) -> Result<f64, TemplateError> {
        let eig =
            self.laplacian().self_adjoint_eigenvalues(Side::Lower).map_err(|e| TemplateError::Eigen { size: self.size, reason: format!("{e:?}") })?;
        Ok(eig.last().copied().unwrap_or(0.0))
    }

    /// Contracts the graph along a vertex → cluster assignment; weights of merged edges add up
    /// and edges inside a cluster vanish.
    fn contract(&self, assignment: &[u32], clusters: usize) -> Graph {
        let mut edges: BTreeMap<(u32, u32), f64> = BTreeMap::new();
        for &(a, b, w) in &self.edges {
            let (ca, cb) = (assignment[a as usize], assignment[b as usize]);
            if ca != cb {
                *edges.entry((ca.min(cb), ca.max(cb))).or_insert(0.0) += w;
            }
        }
        Graph { size: clusters, edges: edges.into_iter().map(|((a, b), w)| (a, b, w)).collect() }
    }

    /// Coarsens the graph to exactly `target` vertices.
    ///
    /// Graclus-style greedy matching (Dhillon et al. 2007, as used by Defferrard et al. 2016):
    /// vertices are visited in order of increasing degree (ties by index, so the result is
    /// deterministic), and each unmatched vertex is merged with the unmatched neighbour that
    /// maximises the normalised-cut gain `w_ij (1/d_i + 1/d_j)`. One pass of matching removes at
    /// most half of the vertices and stops as soon as the target is reached; passes repeat on the
    /// contracted graph until the size is exact, which is how sizes that are not powers of two
    /// of the input (4023 → 2468, or a perfect halving 2468 → 1234 where greedy matching leaves
    /// singletons) are hit exactly.
    ///
    /// Returns the coarse graph and, for every vertex of `self`, its coarse vertex.
    pub fn coarsen(&self, target: usize) -> Result<(Graph, Vec<u32>), TemplateError> {
        if target == 0 || target > self.size {
            return Err(TemplateError::BadLevelSize { size: target, from: self.size });
        }
        let mut graph = self.clone();
        let mut total: Vec<u32> = (0..self.size as u32).collect();
        while graph.size > target {
            let (assignment, clusters) = graph.match_pass(graph.size - target);
            if clusters == graph.size {
                // No edge left between distinct vertices: the remaining graph is a set of
                // isolated vertices and cannot be coarsened by matching.
                return Err(TemplateError::CannotCoarsen { size: graph.size, target });
            }
            for t in total.iter_mut() {
                *t = assignment[*t as usize];
            }
            graph = graph.contract(&assignment, clusters);
        }
        Ok((graph, total))
    }

    /// One pass of greedy heavy-edge matching with at most `max_merges` merges; returns the
    /// vertex → cluster assignment (clusters numbered in order of first vertex) and the count.
    fn match_pass(&self, max_merges: usize) -> (Vec<u32>, usize) {
        let degree = self.degrees();
        let adj = self.adjacency();
        let mut order: Vec<usize> = (0..self.size).collect();
        order.sort_by(|&a, &b| degree[a].total_cmp(&degree[b]).then(a.cmp(&b)));
        let mut partner: Vec<Option<usize>> = vec![None; self.size];
        let mut matched = vec![false; self.size];
        let mut merges = 0;
        for &v in &order {
            if merges == max_merges {
                break;
            }
            if matched[v] {
                continue;
            }
            let best = adj[v]
                .iter()
                .filter(|(n, _)| !matched[*n as usize])
                .map(|&(n, w)| {
                    let n = n as usize;
                    (n, w * (1.0 / degree[v] + 1.0 / degree[n]))
                })
                .max_by(|x, y| x.1.total_cmp(&y.1).then(y.0.cmp(&x.0)));
            if let Some((n, _)) = best {
                matched[v] = true;
                matched[n] = true;
                partner[v] = Some(n);
                partner[n] = Some(v);
                merges += 1;
            }
        }
        let mut assignment = vec![u32::MAX; self.size];
        let mut clusters = 0u32;
        for v in 0..self.size {
            if assignment[v] != u32::MAX {
                continue;
            }
            assignment[v] = clusters;
            if let Some(p) = partner[v] {
                assignment[p] = clusters;
            }
            clusters += 1;
        }
        (assignment, clusters as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::template::testmesh::grid;

    #[test]
    fn grid_laplacian_rows_sum_to_zero_and_degrees_match() {
        let g = Graph::from_mesh(&grid(4, 3)).unwrap();
        let l = g.laplacian();
        for i in 0..g.size {
            let row: f64 = (0..g.size).map(|j| l[(i, j)]).sum();
            assert!(row.abs() < 1e-12);
        }
        // Triangulated 4×3 grid: 3·3 horizontal + 4·2 vertical + 3·2 diagonal edges.
        assert_eq!(g.edges.len(), 9 + 8 + 6);
        assert_eq!(g.connected_components(), 1);
    }

    #[test]
    fn coarsening_hits_exact_sizes_and_covers_every_vertex() {
        let g = Graph::from_mesh(&grid(13, 11)).unwrap();
        for target in [100, 71, 50, 13, 1] {
            let (coarse, assignment) = g.coarsen(target).unwrap();
            assert_eq!(coarse.size, target);
            assert_eq!(assignment.len(), g.size);
            let mut used = vec![false; target];
            for &a in &assignment {
                used[a as usize] = true;
            }
            assert!(used.iter().all(|&u| u), "every coarse vertex has a fine vertex");
            assert_eq!(coarse.connected_components(), 1, "contraction keeps connectivity");
        }
    }

    #[test]
    fn coarsening_of_isolated_vertices_is_an_error() {
        let g = Graph { size: 5, edges: vec![(0, 1, 1.0)] };
        assert!(g.coarsen(4).is_ok());
        assert!(matches!(g.coarsen(3), Err(TemplateError::CannotCoarsen { .. })));
    }
}

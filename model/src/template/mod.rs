//! Template precomputation: everything the network derives from the two template meshes
//! before training, computed once and cached.
//!
//! From each hand's template mesh (given as plain data, because at train time it comes from
//! the dataset itself) [`TemplateSet::compute`] derives
//!
//! - the graph Laplacian L = D − A and its eigen-decomposition (dense, `faer`), and from its
//!   smallest non-trivial eigenvectors a **spectral clustering** into K regions (k-means);
//! - the **coarse token template**: the mesh uniformly subsampled by a stride (10 → 402
//!   vertices per hand for the 4023-vertex templates);
//! - the **decoder hierarchy**: coarsened graphs of the configured sizes (617, 1234, 2468),
//!   obtained by Graclus-style matching ([`Graph::coarsen`]), each with the operator of the
//!   configured [`SpectralFilter`].
//!
//! [`TemplateSet::load_or_compute`] keeps the result in a cache file named by a SHA-256 of the
//! meshes and the configuration, so changing either recomputes.

mod graph;
mod kmeans;
pub mod testmesh;

use std::path::{Path, PathBuf};

use faer::Side;
use handmesh::TriMesh;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub use graph::Graph;
pub use kmeans::KMeans;

/// Errors of the template precomputation.
#[derive(Debug, thiserror::Error)]
pub enum TemplateError {
    /// A template triangle that names a vertex past the mesh's vertices.
    #[error("triangle {triangle} names a vertex outside the mesh's {vertices} vertices")]
    BadTriangle {
        /// Index of the triangle.
        triangle: usize,
        /// Vertices of the mesh.
        vertices: usize,
    },
    /// A decoder level asked to be empty or larger than the graph it coarsens.
    #[error("cannot coarsen a graph of {from} vertices to {size}: expected 0 < size ≤ {from}")]
    BadLevelSize {
        /// The level size asked for.
        size: usize,
        /// Vertices of the graph it is coarsened from.
        from: usize,
    },
    /// Matching ran out of edges before the level size: the graph has more connected pieces
    /// than the level has vertices.
    #[error("graph of {size} vertices has no edges left to merge on the way to {target} vertices")]
    CannotCoarsen {
        /// Vertices the graph was left with.
        size: usize,
        /// The level size asked for.
        target: usize,
    },
    /// The dense eigensolver failed on a graph Laplacian.
    #[error("eigen-decomposition of a {size}×{size} Laplacian failed: {reason}")]
    Eigen {
        /// Vertices of the graph.
        size: usize,
        /// The solver's error.
        reason: String,
    },
    /// A [`TemplateConfig`] value the precomputation cannot use.
    #[error("template config field `{field}` = {value}: expected {expected}")]
    BadConfig {
        /// The field (`filter.order` for a nested one).
        field: &'static str,
        /// The value given.
        value: String,
        /// What the field accepts.
        expected: String,
    },
    /// Reading a template file (a cache entry, or a run's `templates.bin`).
    #[error("template cache {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A template set postcard cannot encode, or a file it cannot decode (e.g. of another
    /// layout).
    #[error("template cache {path} cannot be encoded or decoded")]
    Codec {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: postcard::Error,
    },
    /// Writing a template file atomically.
    #[error(transparent)]
    Write(dataset_spec::Error),
}

/// The filter applied to the vertex signal after each upsampling step of the decoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SpectralFilter {
    /// Learnable Chebyshev polynomial of the rescaled Laplacian L̃ = 2L/λ_max − I with `order`
    /// terms T_0 … T_{order−1} (Defferrard et al.'s K; the paper's "third order" is 3), so each
    /// filter has `order · F · F + F` parameters.
    Chebyshev {
        /// Polynomial terms (at least 1).
        order: usize,
    },
    /// Fixed g(λ) = exp(−λ² / 2σ²).
    Gaussian {
        /// σ, in the Laplacian's eigenvalue units (> 0).
        sigma: f64,
    },
    /// Fixed g(λ) = max(λ, tolerance)^(−1/2); the tolerance keeps the zero (and round-off
    /// negative) eigenvalues finite instead of NaN.
    Laplacian {
        /// The smallest eigenvalue the response is taken at (> 0).
        tolerance: f64,
    },
    /// No filtering: FC upsampling only (the "without graph decoder" ablation).
    None,
}

impl Default for SpectralFilter {
    fn default() -> Self {
        SpectralFilter::Chebyshev { order: 3 }
    }
}

impl SpectralFilter {
    /// The spectral response g(λ) of the fixed filters; `None` for those that are not a fixed
    /// function of λ.
    pub fn response(&self, lambda: f64) -> Option<f64> {
        match *self {
            SpectralFilter::Gaussian { sigma } => Some((-lambda * lambda / (2.0 * sigma * sigma)).exp()),
            SpectralFilter::Laplacian { tolerance } => Some(lambda.max(tolerance).powf(-0.5)),
            SpectralFilter::Chebyshev { .. } | SpectralFilter::None => None,
        }
    }
}

/// Settings of the precomputation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TemplateConfig {
    /// K, the number of spectral clusters (regions, tokens features).
    pub clusters: usize,
    /// Uniform subsampling stride of the token template (every `stride`-th vertex).
    pub subsample_stride: usize,
    /// Sizes of the decoder's coarsened graphs per hand, coarse to fine.
    pub level_sizes: Vec<usize>,
    /// Filter after each upsampling step.
    pub filter: SpectralFilter,
    /// Seed of the k-means++ initialisation.
    pub kmeans_seed: u64,
    /// k-means restarts; the lowest inertia wins.
    pub kmeans_restarts: usize,
}

impl Default for TemplateConfig {
    fn default() -> Self {
        Self {
            clusters: 7,
            subsample_stride: 10,
            level_sizes: vec![617, 1234, 2468],
            filter: SpectralFilter::default(),
            kmeans_seed: 0x5EED,
            kmeans_restarts: 10,
        }
    }
}

/// The filter operator of one decoder level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum FilterOperator {
    /// The Chebyshev filter is learnable; the level keeps λ_max to build L̃ from its graph.
    Chebyshev {
        /// The largest eigenvalue of the level graph's Laplacian.
        lambda_max: f64,
    },
    /// A fixed filter U g(Λ) Uᵀ as a dense row-major `size × size` matrix.
    Dense {
        /// `[size, size]`, row-major.
        matrix: Vec<f32>,
    },
    /// No filtering.
    Identity,
}

/// One graph of the decoder hierarchy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Level {
    /// The coarsened graph (weights are the summed fine edge weights).
    pub graph: Graph,
    /// For every vertex of the full template, its vertex in this level.
    pub assignment: Vec<u32>,
    /// What the decoder filters this level with (from [`TemplateConfig::filter`]).
    pub operator: FilterOperator,
}

impl Level {
    /// Number of vertices of the level.
    pub fn size(&self) -> usize {
        self.graph.size
    }

    /// The rescaled Laplacian L̃ = 2L/λ_max − I (spectrum in [−1, 1]) as a dense row-major
    /// matrix, for the Chebyshev recurrence; `None` for other operators.
    pub fn rescaled_laplacian(&self) -> Option<Vec<f32>> {
        let FilterOperator::Chebyshev { lambda_max } = self.operator else { return None };
        let n = self.size();
        let l = self.graph.laplacian();
        let scale = if lambda_max > 0.0 { 2.0 / lambda_max } else { 0.0 };
        Some(
            (0..n * n)
                .map(|k| {
                    let (i, j) = (k / n, k % n);
                    (l[(i, j)] * scale - if i == j { 1.0 } else { 0.0 }) as f32
                })
                .collect(),
        )
    }
}

/// Everything precomputed for one hand.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandTemplate {
    /// Template vertex positions (metres).
    pub positions: Vec<[f32; 3]>,
    /// Template triangles, for writing and refining predicted meshes.
    pub triangles: Vec<[u32; 3]>,
    /// Mesh edges (a < b), for the edge-length loss.
    pub edges: Vec<[u32; 2]>,
    /// Spectral cluster of every template vertex, in `0..K`.
    pub clusters: Vec<u32>,
    /// Template vertices kept for the coarse token template.
    pub coarse_indices: Vec<u32>,
    /// Decoder graphs, coarse to fine (sizes = `TemplateConfig::level_sizes`).
    pub levels: Vec<Level>,
}

impl HandTemplate {
    /// Number of template vertices V.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Positions of the coarse token template.
    pub fn coarse_positions(&self) -> Vec<[f32; 3]> {
        self.coarse_indices.iter().map(|&i| self.positions[i as usize]).collect()
    }

    /// Cluster of every coarse template vertex.
    pub fn coarse_clusters(&self) -> Vec<u32> {
        self.coarse_indices.iter().map(|&i| self.clusters[i as usize]).collect()
    }

    /// Where each vertex of decoder level `level` sits on the template: the centroid of the
    /// template vertices it stands for.
    pub fn level_positions(&self, level: usize) -> Vec<[f32; 3]> {
        let level = &self.levels[level];
        let mut sums = vec![([0f64; 3], 0usize); level.size()];
        for (p, &v) in self.positions.iter().zip(&level.assignment) {
            let (sum, count) = &mut sums[v as usize];
            (0..3).for_each(|k| sum[k] += f64::from(p[k]));
            *count += 1;
        }
        sums.into_iter().map(|(sum, count)| sum.map(|c| (c / count.max(1) as f64) as f32)).collect()
    }

    /// Template positions of every stage of the decoder, coarse to fine: the token template,
    /// each level, the full template.
    pub fn stage_positions(&self) -> Vec<Vec<[f32; 3]>> {
        let mut stages = vec![self.coarse_positions()];
        stages.extend((0..self.levels.len()).map(|l| self.level_positions(l)));
        stages.push(self.positions.clone());
        stages
    }
}

/// Sources each interpolated point takes its value from.
pub const INTERPOLATION_NEIGHBOURS: usize = 4;

/// Interpolation from points `from` to points `to` on the same template: each target gets the
/// inverse-distance weights (summing to one) of its [`INTERPOLATION_NEIGHBOURS`] nearest
/// sources, or weight one on a source it coincides with. As a matrix `[from, to]` it maps any
/// signal sampled at `from` (the template itself, or a smooth displacement of it) to `to`, so a
/// decoder initialised with it starts as up-sampling along the template hierarchy instead of
/// random mixing. A brute-force search: a few thousand points, once per network.
pub fn interpolation_weights(from: &[[f32; 3]], to: &[[f32; 3]]) -> Vec<Vec<(u32, f32)>> {
    let k = INTERPOLATION_NEIGHBOURS.min(from.len());
    to.iter()
        .map(|t| {
            let mut nearest: Vec<(u32, f64)> =
                from.iter().enumerate().map(|(i, f)| (i as u32, (0..3).map(|c| f64::from(f[c] - t[c]).powi(2)).sum::<f64>().sqrt())).collect();
            nearest.select_nth_unstable_by(k - 1, |a, b| a.1.total_cmp(&b.1));
            nearest.truncate(k);
            if let Some(&(i, _)) = nearest.iter().find(|(_, d)| *d < 1e-9) {
                return vec![(i, 1.0)];
            }
            let total: f64 = nearest.iter().map(|(_, d)| 1.0 / d).sum();
            nearest.into_iter().map(|(i, d)| (i, (1.0 / d / total) as f32)).collect()
        })
        .collect()
}

/// The precomputation for both hands (index 0 = left, 1 = right).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TemplateSet {
    /// What the set was computed with (JSON text inside the binary form).
    #[serde(with = "config_as_json")]
    pub config: TemplateConfig,
    /// SHA-256 (hex) of the meshes and the config; names the cache file.
    pub key: String,
    /// The left hand's precomputation, then the right hand's.
    pub hands: [HandTemplate; 2],
}

/// The config as JSON text inside the binary form: postcard cannot read serde's internally
/// tagged enums ([`SpectralFilter`]), and JSON keeps the config's one spelling.
mod config_as_json {
    use serde::{de::Error as _, ser::Error as _, Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(config: &super::TemplateConfig, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&serde_json::to_string(config).map_err(S::Error::custom)?)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<super::TemplateConfig, D::Error> {
        serde_json::from_str(&String::deserialize(d)?).map_err(D::Error::custom)
    }
}

/// What depends only on a hand's graph (shared by mirrored templates).
struct TopologyResult {
    clusters: Vec<u32>,
    levels: Vec<Level>,
}

/// Bumped whenever the cached layout or the algorithms change.
const CACHE_FORMAT: u32 = 2;

impl TemplateSet {
    /// Vertices of both hands (e.g. predicted) as meshes with the template triangles.
    pub fn meshes(&self, hands: [Vec<[f32; 3]>; 2]) -> [TriMesh; 2] {
        let [left, right] = hands;
        [TriMesh::new(left, self.hands[0].triangles.clone()), TriMesh::new(right, self.hands[1].triangles.clone())]
    }

    /// The cache key of `meshes` under `config`.
    pub fn cache_key(meshes: [&TriMesh; 2], config: &TemplateConfig) -> String {
        let mut h = Sha256::new();
        h.update(CACHE_FORMAT.to_le_bytes());
        h.update(serde_json::to_vec(config).expect("config serialises"));
        for mesh in meshes {
            h.update((mesh.positions.len() as u64).to_le_bytes());
            for p in &mesh.positions {
                for c in p {
                    h.update(c.to_le_bytes());
                }
            }
            h.update((mesh.triangles.len() as u64).to_le_bytes());
            for t in &mesh.triangles {
                for c in t {
                    h.update(c.to_le_bytes());
                }
            }
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    fn validate(meshes: [&TriMesh; 2], config: &TemplateConfig) -> Result<(), TemplateError> {
        let bad = |field, value: String, expected: String| Err(TemplateError::BadConfig { field, value, expected });
        let v = meshes[0].positions.len().min(meshes[1].positions.len());
        if config.clusters < 1 {
            return bad("clusters", config.clusters.to_string(), "at least 1".into());
        }
        if config.subsample_stride < 1 || config.subsample_stride > v {
            return bad("subsample_stride", config.subsample_stride.to_string(), format!("1..={v}"));
        }
        let ascending = config.level_sizes.windows(2).all(|w| w[0] < w[1]);
        if !ascending || config.level_sizes.first() == Some(&0) || config.level_sizes.last().is_some_and(|&s| s >= v) {
            // The defaults are the paper's, for its (and synthgen's default) 4023 vertices; the
            // same ratios suit other meshes.
            let paper = dataset_spec::DEFAULT_VERTS_PER_HAND;
            let scaled: Vec<usize> = TemplateConfig::default().level_sizes.iter().map(|&s| (s * v).div_ceil(paper).max(1)).collect();
            return bad(
                "level_sizes",
                format!("{:?}", config.level_sizes),
                format!("strictly increasing sizes between 1 and the template's {v} vertices, e.g. {scaled:?} (the paper's ratios)"),
            );
        }
        match config.filter {
            SpectralFilter::Chebyshev { order } if order < 1 => bad("filter.order", order.to_string(), "at least 1".into()),
            SpectralFilter::Gaussian { sigma } if !(sigma > 0.0) => bad("filter.sigma", sigma.to_string(), "> 0".into()),
            SpectralFilter::Laplacian { tolerance } if !(tolerance > 0.0) => bad("filter.tolerance", tolerance.to_string(), "> 0".into()),
            _ => Ok(()),
        }
    }

    /// Runs the whole precomputation.
    pub fn compute(meshes: [&TriMesh; 2], config: &TemplateConfig) -> Result<Self, TemplateError> {
        Self::validate(meshes, config)?;
        let graphs = [Graph::from_mesh(meshes[0])?, Graph::from_mesh(meshes[1])?];
        let first = Self::compute_topology(&graphs[0], config)?;
        let second = if graphs[1] == graphs[0] {
            TopologyResult { clusters: first.clusters.clone(), levels: first.levels.clone() }
        } else {
            Self::compute_topology(&graphs[1], config)?
        };
        let hand = |mesh: &TriMesh, graph: &Graph, topo: TopologyResult| {
            let stride = config.subsample_stride;
            HandTemplate {
                positions: mesh.positions.clone(),
                triangles: mesh.triangles.clone(),
                edges: graph.edges.iter().map(|&(a, b, _)| [a, b]).collect(),
                clusters: topo.clusters,
                coarse_indices: (0..mesh.positions.len() / stride).map(|i| (i * stride) as u32).collect(),
                levels: topo.levels,
            }
        };
        Ok(Self {
            config: config.clone(),
            key: Self::cache_key(meshes, config),
            hands: [hand(meshes[0], &graphs[0], first), hand(meshes[1], &graphs[1], second)],
        })
    }

    fn compute_topology(graph: &Graph, config: &TemplateConfig) -> Result<TopologyResult, TemplateError> {
        let clusters = spectral_clustering(graph, config)?;
        let mut levels = Vec::with_capacity(config.level_sizes.len());
        let mut current = graph.clone();
        let mut to_current: Vec<u32> = (0..graph.size as u32).collect();
        for &size in config.level_sizes.iter().rev() {
            let (coarse, assignment) = current.coarsen(size)?;
            to_current = to_current.iter().map(|&c| assignment[c as usize]).collect();
            let operator = filter_operator(&coarse, &config.filter)?;
            levels.push(Level { graph: coarse.clone(), assignment: to_current.clone(), operator });
            current = coarse;
        }
        levels.reverse();
        Ok(TopologyResult { clusters, levels })
    }

    /// Writes the set to `path` (postcard), atomically: concurrent runs share the cache.
    pub fn save(&self, path: &Path) -> Result<(), TemplateError> {
        let bytes = postcard::to_stdvec(self).map_err(|source| TemplateError::Codec { path: path.into(), source })?;
        dataset_spec::write_atomic(path, &bytes).map_err(TemplateError::Write)
    }

    /// Reads a set written by [`TemplateSet::save`].
    pub fn load(path: &Path) -> Result<Self, TemplateError> {
        let bytes = std::fs::read(path).map_err(|source| TemplateError::Io { path: path.into(), source })?;
        postcard::from_bytes(&bytes).map_err(|source| TemplateError::Codec { path: path.into(), source })
    }

    /// The cached precomputation for these meshes and config from `cache_dir`, computed and
    /// stored there first if it is missing (or stale, i.e. its recorded key differs).
    pub fn load_or_compute(meshes: [&TriMesh; 2], config: &TemplateConfig, cache_dir: &Path) -> Result<Self, TemplateError> {
        let key = Self::cache_key(meshes, config);
        let path = cache_dir.join(format!("template-{}.bin", &key[..16]));
        if path.exists() {
            if let Ok(set) = Self::load(&path) {
                if set.key == key {
                    return Ok(set);
                }
            }
        }
        let set = Self::compute(meshes, config)?;
        set.save(&path)?;
        Ok(set)
    }
}

/// Spectral clustering of the mesh graph: k-means on the rows of the K − 1 smallest
/// eigenvectors of L after the trivial ones (one constant eigenvector per connected component).
fn spectral_clustering(graph: &Graph, config: &TemplateConfig) -> Result<Vec<u32>, TemplateError> {
    let k = config.clusters;
    if k == 1 {
        return Ok(vec![0; graph.size]);
    }
    let eig = graph.laplacian().self_adjoint_eigen(Side::Lower).map_err(|e| TemplateError::Eigen { size: graph.size, reason: format!("{e:?}") })?;
    let u = eig.U();
    let skip = graph.connected_components();
    let dims = (k - 1).min(graph.size.saturating_sub(skip)).max(1);
    let mut points = Vec::with_capacity(graph.size * dims);
    for i in 0..graph.size {
        for d in 0..dims {
            points.push(u[(i, skip + d)]);
        }
    }
    // Fix each eigenvector's sign (largest-magnitude entry positive) so the embedding does not
    // depend on the solver's arbitrary sign choice.
    for d in 0..dims {
        let col: Vec<f64> = (0..graph.size).map(|i| points[i * dims + d]).collect();
        let peak = col.iter().copied().max_by(|a, b| a.abs().total_cmp(&b.abs())).unwrap_or(1.0);
        if peak < 0.0 {
            for i in 0..graph.size {
                points[i * dims + d] = -points[i * dims + d];
            }
        }
    }
    let km = KMeans { clusters: k.min(graph.size), seed: config.kmeans_seed, restarts: config.kmeans_restarts, max_iterations: 300 };
    Ok(km.fit(&points, dims))
}

fn filter_operator(graph: &Graph, filter: &SpectralFilter) -> Result<FilterOperator, TemplateError> {
    Ok(match filter {
        SpectralFilter::None => FilterOperator::Identity,
        SpectralFilter::Chebyshev { .. } => FilterOperator::Chebyshev { lambda_max: graph.lambda_max()? },
        fixed => {
            let eig =
                graph.laplacian().self_adjoint_eigen(Side::Lower).map_err(|e| TemplateError::Eigen { size: graph.size, reason: format!("{e:?}") })?;
            let (u, s) = (eig.U(), eig.S().column_vector());
            let n = graph.size;
            let g: Vec<f64> = (0..n).map(|j| fixed.response(s[j]).unwrap_or(1.0)).collect();
            let ug = faer::Mat::<f64>::from_fn(n, n, |i, j| u[(i, j)] * g[j]);
            let m = &ug * u.transpose();
            FilterOperator::Dense { matrix: (0..n * n).map(|k| m[(k / n, k % n)] as f32).collect() }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::testmesh::{grid, mirrored, tube};
    use super::*;

    fn small_config() -> TemplateConfig {
        TemplateConfig { clusters: 4, subsample_stride: 5, level_sizes: vec![20, 45, 90], ..Default::default() }
    }

    #[test]
    fn sizes_are_exact_and_mirrored_hands_share_topology() {
        let right = tube(12, 12); // 144 vertices
        let left = mirrored(&right);
        let set = TemplateSet::compute([&left, &right], &small_config()).unwrap();
        for hand in &set.hands {
            assert_eq!(hand.vertex_count(), 144);
            assert_eq!(hand.coarse_indices.len(), 144 / 5);
            let sizes: Vec<usize> = hand.levels.iter().map(Level::size).collect();
            assert_eq!(sizes, vec![20, 45, 90]);
            assert!(hand.clusters.iter().all(|&c| c < 4));
            let mut seen = [false; 4];
            hand.clusters.iter().for_each(|&c| seen[c as usize] = true);
            assert!(seen.iter().all(|&s| s), "every cluster is used");
        }
        assert_eq!(set.hands[0].clusters, set.hands[1].clusters);
    }

    #[test]
    fn interpolation_reproduces_the_template_at_every_stage() {
        let right = tube(12, 12);
        let set = TemplateSet::compute([&mirrored(&right), &right], &small_config()).unwrap();
        let stages = set.hands[1].stage_positions();
        assert_eq!(stages.iter().map(Vec::len).collect::<Vec<_>>(), [144 / 5, 20, 45, 90, 144]);
        let distance = |a: &[f32; 3], b: &[f32; 3]| (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f32>().sqrt();
        for pair in stages.windows(2) {
            let weights = interpolation_weights(&pair[0], &pair[1]);
            let (mut error, mut nearest) = (0.0, 0.0);
            for (t, w) in pair[1].iter().zip(&weights) {
                // Weights sum to one: a constant offset of the mesh is reproduced exactly.
                assert!((w.iter().map(|(_, w)| w).sum::<f32>() - 1.0).abs() < 1e-5);
                let p: [f32; 3] = std::array::from_fn(|c| w.iter().map(|&(i, w)| w * pair[0][i as usize][c]).sum());
                error += distance(&p, t);
                nearest += pair[0].iter().map(|s| distance(s, t)).fold(f32::INFINITY, f32::min);
            }
            // Better on average than copying the nearest source point.
            assert!(error < nearest, "interpolation error {error} vs nearest-source distance {nearest}");
        }
        // A point that is a source takes exactly its value.
        assert_eq!(interpolation_weights(&stages[3], &stages[3][..1]), vec![vec![(0, 1.0)]]);
    }

    #[test]
    fn clustering_is_deterministic() {
        let mesh = grid(15, 9);
        let cfg = small_config();
        let a = TemplateSet::compute([&mesh, &mesh], &cfg).unwrap();
        let b = TemplateSet::compute([&mesh, &mesh], &cfg).unwrap();
        assert_eq!(a.hands[0].clusters, b.hands[0].clusters);
        // Spectral clusters of a grid are contiguous: most edges stay inside a cluster.
        let h = &a.hands[0];
        let inside = h.edges.iter().filter(|e| h.clusters[e[0] as usize] == h.clusters[e[1] as usize]).count();
        assert!(inside as f64 > 0.8 * h.edges.len() as f64, "{inside} of {}", h.edges.len());
    }

    #[test]
    fn fixed_filters_equal_their_spectral_definition() {
        let mesh = grid(6, 5);
        let cfg = TemplateConfig { level_sizes: vec![8, 16], filter: SpectralFilter::Gaussian { sigma: 0.5 }, ..small_config() };
        let set = TemplateSet::compute([&mesh, &mesh], &cfg).unwrap();
        let level = &set.hands[0].levels[1];
        let FilterOperator::Dense { matrix } = &level.operator else { panic!("dense operator expected") };
        // The Gaussian filter keeps constants (g(0) = 1) and is symmetric.
        let n = level.size();
        for i in 0..n {
            let row: f32 = (0..n).map(|j| matrix[i * n + j]).sum();
            assert!((row - 1.0).abs() < 1e-4, "row {i} sums to {row}");
            for j in 0..n {
                assert!((matrix[i * n + j] - matrix[j * n + i]).abs() < 1e-5);
            }
        }
        let lap = SpectralFilter::Laplacian { tolerance: 1e-3 };
        assert!((lap.response(0.0).unwrap() - 1e-3f64.powf(-0.5)).abs() < 1e-9);
        assert!((lap.response(-1e-12).unwrap()).is_finite());
        assert!((lap.response(4.0).unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn cache_round_trips_and_is_keyed_by_meshes() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = grid(10, 10);
        let cfg = small_config();
        let a = TemplateSet::load_or_compute([&mesh, &mesh], &cfg, dir.path()).unwrap();
        let entries: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
        assert_eq!(entries.len(), 1);
        assert_eq!(TemplateSet::load(&entries[0]).unwrap(), a, "the cache file reads back");
        let b = TemplateSet::load_or_compute([&mesh, &mesh], &cfg, dir.path()).unwrap();
        assert_eq!(a, b);
        let mut moved = mesh.clone();
        moved.positions[0][0] += 0.001;
        let c = TemplateSet::load_or_compute([&moved, &mesh], &cfg, dir.path()).unwrap();
        assert_ne!(c.key, a.key);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn bad_level_sizes_are_rejected_naming_the_field() {
        let mesh = grid(5, 5);
        let cfg = TemplateConfig { level_sizes: vec![10, 30], ..small_config() };
        let err = TemplateSet::compute([&mesh, &mesh], &cfg).unwrap_err();
        // The paper's sizes scaled from 4023 vertices to the grid's 25.
        assert!(err.to_string().contains("level_sizes") && err.to_string().contains("[4, 8, 16]"), "{err}");
    }
}

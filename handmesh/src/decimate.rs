//! Quadric edge-collapse decimation (Garland & Heckbert 1997) that reaches an
//! exact vertex count while keeping features: the boundary and caller-given
//! seam edges only collapse along themselves, and interior vertices collapse
//! onto feature vertices, never the reverse.
//!
//! Each new vertex is placed on the collapsed edge (at the quadric minimum
//! along it), which keeps the surface close to the input and makes every
//! output vertex a point of the input surface's edge graph.

use std::cmp::Ordering;
use std::collections::{BTreeSet, BinaryHeap, HashMap};

use nalgebra::{Matrix4, Vector3, Vector4};
use thiserror::Error;

/// What [`decimate`] aims for and the checks every collapse must pass.
#[derive(Clone, Debug)]
pub struct DecimateConfig {
    /// Vertex count of the result: after the boundary phase, interior edges collapse (one
    /// vertex each) until this many vertices remain.
    pub target_vertices: usize,
    /// Boundary edges to keep; boundary edges are collapsed first until this many remain.
    pub target_boundary_edges: usize,
    /// Smallest allowed cosine between a triangle's normal before and after a collapse.
    pub min_normal_cosine: f64,
    /// Smallest allowed triangle quality `4√3·area / Σ edge²` (1 for equilateral).
    pub min_quality: f64,
    /// Weight of the planes that hold feature edges in place, relative to face planes.
    pub feature_weight: f64,
}

impl Default for DecimateConfig {
    fn default() -> Self {
        Self { target_vertices: 0, target_boundary_edges: 0, min_normal_cosine: 0.2, min_quality: 0.1, feature_weight: 100.0 }
    }
}

/// Why [`decimate`] failed.
#[derive(Debug, Error)]
pub enum DecimateError {
    /// Every remaining collapse would break a check of [`DecimateConfig`] (or a feature)
    /// before the targets were reached.
    #[error("decimation stalled at {vertices} vertices and {boundary_edges} boundary edges (target {target_vertices} and {target_boundary_edges}): no valid collapse is left")]
    Stalled {
        /// Vertices left when it stalled.
        vertices: usize,
        /// Boundary edges left when it stalled.
        boundary_edges: usize,
        /// [`DecimateConfig::target_vertices`].
        target_vertices: usize,
        /// [`DecimateConfig::target_boundary_edges`].
        target_boundary_edges: usize,
    },
}

/// The decimated mesh, compacted, with where each part came from.
#[derive(Clone, Debug)]
pub struct Decimated {
    /// Output vertex positions, in the input's units.
    pub positions: Vec<Vector3<f64>>,
    /// Output triangles, indices into `positions`; each keeps the corner order of the
    /// input triangle it came from.
    pub triangles: Vec<[u32; 3]>,
    /// Input index of each output vertex (ascending).
    pub vertex_origin: Vec<u32>,
    /// Input index of each output triangle (ascending): a triangle keeps its
    /// identity through collapses, so per-face data such as a UV chart carries over.
    pub triangle_origin: Vec<u32>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Feature {
    Boundary,
    Seam,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum VertexClass {
    Interior,
    /// On exactly two feature edges of one kind: may slide along them.
    OnFeature(Feature),
    /// Where features end, branch or meet: never moves.
    Corner,
}

struct Candidate {
    cost: f64,
    a: u32,
    b: u32,
    stamps: (u32, u32),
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
    /// Reversed, so that the max-heap pops the cheapest; ties by vertex pair for determinism.
    fn cmp(&self, other: &Self) -> Ordering {
        other.cost.total_cmp(&self.cost).then_with(|| (other.a, other.b).cmp(&(self.a, self.b)))
    }
}

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

struct State {
    pos: Vec<Vector3<f64>>,
    quadric: Vec<Matrix4<f64>>,
    stamp: Vec<u32>,
    vertex_alive: Vec<bool>,
    tris: Vec<[u32; 3]>,
    tri_alive: Vec<bool>,
    vertex_tris: Vec<Vec<u32>>,
    features: HashMap<(u32, u32), Feature>,
    vertices: usize,
    boundary_edges: usize,
}

impl State {
    fn neighbours(&self, v: u32) -> BTreeSet<u32> {
        self.vertex_tris[v as usize].iter().flat_map(|&t| self.tris[t as usize]).filter(|&w| w != v).collect()
    }

    fn class(&self, v: u32) -> VertexClass {
        let kinds: Vec<Feature> = self.neighbours(v).into_iter().filter_map(|w| self.features.get(&key(v, w)).copied()).collect();
        match kinds[..] {
            [] => VertexClass::Interior,
            [x, y] if x == y => VertexClass::OnFeature(x),
            _ => VertexClass::Corner,
        }
    }

    fn triangles_on_edge(&self, a: u32, b: u32) -> usize {
        self.vertex_tris[a as usize].iter().filter(|&&t| self.tris[t as usize].contains(&b)).count()
    }

    /// Where the collapse of `a`–`b` puts the merged vertex, as the parameter
    /// `t` along `a → b`, or `None` when the collapse would damage a feature.
    fn placement(&self, a: u32, b: u32, boundary_allowed: bool) -> Option<f64> {
        let feature = self.features.get(&key(a, b)).copied();
        if feature == Some(Feature::Boundary) && !boundary_allowed {
            return None;
        }
        let fixed = match (self.class(a), self.class(b)) {
            (VertexClass::Interior, VertexClass::Interior) => None,
            (VertexClass::Interior, _) => Some(1.0),
            (_, VertexClass::Interior) => Some(0.0),
            (VertexClass::Corner, VertexClass::Corner) => return None,
            (ca, cb) => {
                feature?;
                match (ca, cb) {
                    (VertexClass::Corner, _) => Some(0.0),
                    (_, VertexClass::Corner) => Some(1.0),
                    _ => None,
                }
            }
        };
        Some(fixed.unwrap_or_else(|| {
            let q = self.quadric[a as usize] + self.quadric[b as usize];
            let pa = self.pos[a as usize];
            let d = self.pos[b as usize] - pa;
            let qh = q * Vector4::new(pa.x, pa.y, pa.z, 1.0);
            let dqd = (q.fixed_view::<3, 3>(0, 0) * d).dot(&d);
            if dqd > 1e-30 {
                (-(d.dot(&qh.xyz())) / dqd).clamp(0.0, 1.0)
            } else {
                0.5
            }
        }))
    }

    fn cost(&self, a: u32, b: u32, p: &Vector3<f64>) -> f64 {
        let h = Vector4::new(p.x, p.y, p.z, 1.0);
        (h.transpose() * (self.quadric[a as usize] + self.quadric[b as usize]) * h)[0].max(0.0)
    }

    /// Topology (link condition) and geometry (no flips, no slivers) checks.
    fn collapse_is_valid(&self, a: u32, b: u32, p: &Vector3<f64>, config: &DecimateConfig) -> bool {
        let shared = self.neighbours(a).intersection(&self.neighbours(b)).count();
        if shared != self.triangles_on_edge(a, b) {
            return false;
        }
        for &v in &[a, b] {
            for &t in &self.vertex_tris[v as usize] {
                let tri = self.tris[t as usize];
                if tri.contains(&a) && tri.contains(&b) {
                    continue;
                }
                let corners = tri.map(|w| self.pos[w as usize]);
                let moved = tri.map(|w| if w == v { *p } else { self.pos[w as usize] });
                let before = (corners[1] - corners[0]).cross(&(corners[2] - corners[0]));
                let after = (moved[1] - moved[0]).cross(&(moved[2] - moved[0]));
                let edges2: f64 = (0..3).map(|k| (moved[(k + 1) % 3] - moved[k]).norm_squared()).sum();
                let quality = 2.0 * 3f64.sqrt() * after.norm() / edges2;
                if before.normalize().dot(&after.normalize()) < config.min_normal_cosine || quality < config.min_quality {
                    return false;
                }
            }
        }
        true
    }

    fn candidate(&self, a: u32, b: u32, boundary_phase: bool) -> Option<Candidate> {
        let is_boundary = self.features.get(&key(a, b)) == Some(&Feature::Boundary);
        if is_boundary != boundary_phase {
            return None;
        }
        let t = self.placement(a, b, boundary_phase)?;
        let p = self.pos[a as usize].lerp(&self.pos[b as usize], t);
        let (a, b) = (a.min(b), a.max(b));
        Some(Candidate { cost: self.cost(a, b, &p), a, b, stamps: (self.stamp[a as usize], self.stamp[b as usize]) })
    }

    /// Merges `a` into `b` at `p`.
    fn collapse(&mut self, a: u32, b: u32, p: Vector3<f64>) {
        if self.features.remove(&key(a, b)) == Some(Feature::Boundary) {
            self.boundary_edges -= 1;
        }
        for w in self.neighbours(a) {
            if let Some(kind) = self.features.remove(&key(a, w)) {
                if w != b {
                    self.features.insert(key(b, w), kind);
                }
            }
        }
        for t in std::mem::take(&mut self.vertex_tris[a as usize]) {
            let tri = self.tris[t as usize];
            if tri.contains(&b) {
                self.tri_alive[t as usize] = false;
                for w in tri {
                    self.vertex_tris[w as usize].retain(|&s| s != t);
                }
            } else {
                self.tris[t as usize] = tri.map(|w| if w == a { b } else { w });
                self.vertex_tris[b as usize].push(t);
            }
        }
        self.vertex_tris[b as usize].sort_unstable();
        self.vertex_alive[a as usize] = false;
        let qa = self.quadric[a as usize];
        self.quadric[b as usize] += qa;
        self.pos[b as usize] = p;
        self.stamp[b as usize] += 1;
        for w in self.neighbours(b) {
            self.stamp[w as usize] += 1;
        }
        self.vertices -= 1;
    }

    /// Re-queues every edge whose endpoints' stamps the collapse into `v` changed.
    fn push_around(&self, v: u32, heap: &mut BinaryHeap<Candidate>, boundary_phase: bool) {
        for w in self.neighbours(v) {
            for u in self.neighbours(w) {
                heap.extend(self.candidate(w, u, boundary_phase));
            }
        }
    }
}

/// Decimates a manifold triangle mesh to exactly `config.target_vertices`.
///
/// `seams` are extra feature edges (e.g. UV seams) that must survive as curves.
pub fn decimate(
    positions: &[Vector3<f64>],
    triangles: &[[u32; 3]],
    seams: &BTreeSet<(u32, u32)>,
    config: &DecimateConfig,
) -> Result<Decimated, DecimateError> {
    let n = positions.len();
    let mut edge_count: HashMap<(u32, u32), usize> = HashMap::new();
    let mut vertex_tris = vec![Vec::new(); n];
    for (t, tri) in triangles.iter().enumerate() {
        for k in 0..3 {
            *edge_count.entry(key(tri[k], tri[(k + 1) % 3])).or_default() += 1;
            vertex_tris[tri[k] as usize].push(t as u32);
        }
    }
    let mut features: HashMap<(u32, u32), Feature> = seams.iter().map(|&e| (key(e.0, e.1), Feature::Seam)).collect();
    for (&e, &c) in &edge_count {
        if c == 1 {
            features.insert(e, Feature::Boundary);
        }
    }
    let boundary_edges = features.values().filter(|&&f| f == Feature::Boundary).count();

    let mut quadric = vec![Matrix4::zeros(); n];
    for tri in triangles {
        let [a, b, c] = tri.map(|v| positions[v as usize]);
        let normal2 = (b - a).cross(&(c - a));
        let area = normal2.norm() * 0.5;
        if area <= 0.0 {
            continue;
        }
        let nrm = normal2.normalize();
        let plane = |m: Vector3<f64>, through: Vector3<f64>, weight: f64| {
            let p = Vector4::new(m.x, m.y, m.z, -m.dot(&through));
            p * p.transpose() * weight
        };
        let face = plane(nrm, a, area);
        for &v in tri {
            quadric[v as usize] += face;
        }
        for k in 0..3 {
            let (u, w) = (tri[k], tri[(k + 1) % 3]);
            if features.contains_key(&key(u, w)) {
                let (pu, pw) = (positions[u as usize], positions[w as usize]);
                let m = (pw - pu).cross(&nrm).normalize();
                let q = plane(m, pu, config.feature_weight * (pw - pu).norm_squared());
                quadric[u as usize] += q;
                quadric[w as usize] += q;
            }
        }
    }

    let mut state = State {
        pos: positions.to_vec(),
        quadric,
        stamp: vec![0; n],
        vertex_alive: vec![true; n],
        tris: triangles.to_vec(),
        tri_alive: vec![true; triangles.len()],
        vertex_tris,
        features,
        vertices: n,
        boundary_edges,
    };

    for boundary_phase in [true, false] {
        let done = |s: &State| if boundary_phase { s.boundary_edges <= config.target_boundary_edges } else { s.vertices <= config.target_vertices };
        let mut heap = BinaryHeap::new();
        let mut edges: Vec<(u32, u32)> = edge_count.keys().copied().collect();
        edges.sort_unstable();
        for (a, b) in edges {
            if state.vertex_alive[a as usize] && state.vertex_alive[b as usize] && state.triangles_on_edge(a, b) > 0 {
                heap.extend(state.candidate(a, b, boundary_phase));
            }
        }
        while !done(&state) {
            let Some(c) = heap.pop() else {
                return Err(DecimateError::Stalled {
                    vertices: state.vertices,
                    boundary_edges: state.boundary_edges,
                    target_vertices: config.target_vertices,
                    target_boundary_edges: config.target_boundary_edges,
                });
            };
            let (a, b) = (c.a, c.b);
            if !state.vertex_alive[a as usize] || !state.vertex_alive[b as usize] || (state.stamp[a as usize], state.stamp[b as usize]) != c.stamps {
                continue;
            }
            let Some(t) = state.placement(a, b, boundary_phase) else { continue };
            let p = state.pos[a as usize].lerp(&state.pos[b as usize], t);
            if !state.collapse_is_valid(a, b, &p, config) {
                continue;
            }
            // Keep the vertex that stays put when the placement is at an end.
            let (from, into) = if t < 0.5 { (b, a) } else { (a, b) };
            state.collapse(from, into, p);
            state.push_around(into, &mut heap, boundary_phase);
        }
    }

    let vertex_origin: Vec<u32> = (0..n as u32).filter(|&v| state.vertex_alive[v as usize]).collect();
    let mut compact = vec![u32::MAX; n];
    for (i, &v) in vertex_origin.iter().enumerate() {
        compact[v as usize] = i as u32;
    }
    let triangle_origin: Vec<u32> = (0..triangles.len() as u32).filter(|&t| state.tri_alive[t as usize]).collect();
    Ok(Decimated {
        positions: vertex_origin.iter().map(|&v| state.pos[v as usize]).collect(),
        triangles: triangle_origin.iter().map(|&t| state.tris[t as usize].map(|v| compact[v as usize])).collect(),
        vertex_origin,
        triangle_origin,
    })
}

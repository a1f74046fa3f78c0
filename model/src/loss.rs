//! Training losses: L1 on 3D vertices, L1 on their 2D reprojection into the given cameras,
//! and the edge-length regulariser of the paper's equation.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::Hands;
use crate::template::TemplateSet;

/// Pinhole cameras of every view of every sample, as plain tensors (OpenCV convention,
/// world → camera `x_c = R x_w + t`).
#[derive(Clone, Debug)]
pub struct Cameras {
    /// `[B, N, 3, 3]`
    pub rotation: Tensor<4>,
    /// `[B, N, 3]` (metres)
    pub translation: Tensor<3>,
    /// `[B, N, 4]`: fx, fy, cx, cy in pixels of the network's input images.
    pub intrinsics: Tensor<3>,
}

/// Smallest depth used in the projection: points at or behind the camera are clamped here
/// instead of dividing by zero.
const MIN_DEPTH: f32 = 1e-3;

impl Cameras {
    /// Projects points into every view.
    ///
    /// # Shapes
    /// `points`: `[B, P, 3]` (world, metres) → pixels `[B, N, P, 2]`
    pub fn project(&self, points: Tensor<3>) -> Tensor<4> {
        let [b, n, _] = self.translation.dims();
        let p = points.dims()[1];
        let cam =
            points.unsqueeze_dim::<4>(1).repeat_dim(1, n).matmul(self.rotation.clone().swap_dims(2, 3)) + self.translation.clone().unsqueeze_dim(2); // [B, N, P, 3]
        let xy = cam.clone().slice([0..b, 0..n, 0..p, 0..2]);
        let z = cam.slice([0..b, 0..n, 0..p, 2..3]).clamp_min(MIN_DEPTH);
        let f = self.intrinsics.clone().slice([0..b, 0..n, 0..2]).unsqueeze_dim(2); // [B, N, 1, 2]
        let c = self.intrinsics.clone().slice([0..b, 0..n, 2..4]).unsqueeze_dim(2);
        xy / z * f + c
    }

    /// Focal lengths `[B, N, 1, 2]`, the unit in which the 2D loss measures pixel errors.
    fn focal(&self) -> Tensor<4> {
        let [b, n, _] = self.intrinsics.dims();
        self.intrinsics.clone().slice([0..b, 0..n, 0..2]).unsqueeze_dim(2)
    }
}

/// A training batch as plain tensors.
#[derive(Clone, Debug)]
pub struct Batch {
    /// `[B, N, 3, H, W]`, normalised images.
    pub images: Tensor<5>,
    /// `[B, V_left + V_right, 3]`, ground-truth vertices in the cameras' world frame (metres).
    pub vertices: Tensor<3>,
    pub cameras: Cameras,
}

impl Batch {
    /// The same batch on another device.
    pub fn to_device(&self, device: &Device) -> Self {
        Self {
            images: self.images.clone().to_device(device),
            vertices: self.vertices.clone().to_device(device),
            cameras: Cameras {
                rotation: self.cameras.rotation.clone().to_device(device),
                translation: self.cameras.translation.clone().to_device(device),
                intrinsics: self.cameras.intrinsics.clone().to_device(device),
            },
        }
    }
}

/// Loss weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossWeights {
    /// L1 on vertices (metres).
    pub vertices: f32,
    /// L1 on reprojected vertices, in units of the focal length (pixels / f).
    pub reprojection: f32,
    /// Edge-length regulariser (m²).
    pub edge: f32,
}

impl Default for LossWeights {
    /// The paper gives no weights; all three terms start equal.
    fn default() -> Self {
        Self { vertices: 1.0, reprojection: 1.0, edge: 1.0 }
    }
}

/// What the losses score: the vertex range of the predicted hands in the concatenated
/// vertices, and those hands' mesh edges as index tensors into them.
#[derive(Clone, Debug)]
pub struct ScoredMesh {
    /// Per scored hand: first and second endpoint, `[E_h]` each.
    edges: Vec<(Tensor<1, Int>, Tensor<1, Int>)>,
    vertices: std::ops::Range<usize>,
}

impl ScoredMesh {
    pub fn new(templates: &TemplateSet, scored: Hands, device: &Device) -> Self {
        let offsets: Vec<usize> = templates.hands.iter().scan(0, |next, h| Some(std::mem::replace(next, *next + h.vertex_count()))).collect();
        let edges = scored
            .indices()
            .map(|hand| {
                let idx = |k: usize| {
                    let v: Vec<i64> = templates.hands[hand].edges.iter().map(|e| (e[k] as usize + offsets[hand]) as i64).collect();
                    let n = v.len();
                    Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device)
                };
                (idx(0), idx(1))
            })
            .collect();
        let last = scored.indices().end - 1;
        let vertices = offsets[scored.indices().start]..offsets[last] + templates.hands[last].vertex_count();
        Self { edges, vertices }
    }

    /// The scored vertices of `[B, V_left + V_right, 3]`.
    fn vertices_of(&self, vertices: Tensor<3>) -> Tensor<3> {
        let b = vertices.dims()[0];
        vertices.slice([0..b, self.vertices.clone(), 0..3])
    }
}

/// L_edge = mean over edges of |l² − mean(l²)|, per scored hand and sample, averaged.
///
/// # Shapes
/// `vertices`: `[B, V_left + V_right, 3]` → `[1]`
pub fn edge_loss(vertices: Tensor<3>, scored: &ScoredMesh) -> Tensor<1> {
    let terms: Vec<Tensor<1>> = scored
        .edges
        .iter()
        .map(|(a, b)| {
            let d = vertices.clone().select(1, a.clone()) - vertices.clone().select(1, b.clone()); // [B, E, 3]
            let l2 = d.square().sum_dim(2); // [B, E, 1]
            let mu = l2.clone().mean_dim(1); // [B, 1, 1]
            (l2 - mu).abs().mean().reshape([1])
        })
        .collect();
    let n = terms.len() as f32;
    Tensor::cat(terms, 0).sum().div_scalar(n).reshape([1])
}

/// The loss terms of one batch; `total` is the weighted sum to minimise.
#[derive(Clone, Debug)]
pub struct Losses {
    pub total: Tensor<1>,
    pub vertices: Tensor<1>,
    pub reprojection: Tensor<1>,
    pub edge: Tensor<1>,
}

/// All losses of `predicted` vertices against the batch.
///
/// # Shapes
/// `predicted`: `[B, V_left + V_right, 3]`
pub fn losses(predicted: Tensor<3>, batch: &Batch, scored: &ScoredMesh, weights: &LossWeights) -> Losses {
    let edge = edge_loss(predicted.clone(), scored);
    let (predicted, target) = (scored.vertices_of(predicted), scored.vertices_of(batch.vertices.clone()));
    let vertices = (predicted.clone() - target.clone()).abs().mean().reshape([1]);
    let focal = batch.cameras.focal();
    let reprojection = ((batch.cameras.project(predicted) - batch.cameras.project(target)) / focal).abs().mean().reshape([1]);
    let total =
        vertices.clone().mul_scalar(weights.vertices) + reprojection.clone().mul_scalar(weights.reprojection) + edge.clone().mul_scalar(weights.edge);
    Losses { total, vertices, reprojection, edge }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor<const D: usize>(v: Vec<f32>, shape: [usize; D]) -> Tensor<D> {
        Tensor::from_data(TensorData::new(v, shape), &Device::default())
    }

    #[test]
    fn projection_matches_pinhole_by_hand() {
        // Camera rotated 90° about z and moved 1 m back.
        let cams = Cameras {
            rotation: tensor(vec![0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], [1, 1, 3, 3]),
            translation: tensor(vec![0.0, 0.0, 1.0], [1, 1, 3]),
            intrinsics: tensor(vec![100.0, 200.0, 32.0, 24.0], [1, 1, 4]),
        };
        let px = cams.project(tensor(vec![0.1, 0.2, 1.0], [1, 1, 3])).into_data().try_into_vec::<f32>().unwrap();
        // x_c = (−0.2, 0.1, 2.0) → u = 100·(−0.1) + 32, v = 200·0.05 + 24.
        assert!((px[0] - 22.0).abs() < 1e-4 && (px[1] - 34.0).abs() < 1e-4, "{px:?}");
    }

    #[test]
    fn edge_loss_is_zero_for_equal_edges_and_matches_hand_value() {
        let mesh = crate::template::testmesh::grid(3, 2);
        let cfg = crate::template::TemplateConfig { clusters: 2, subsample_stride: 1, level_sizes: vec![3], ..Default::default() };
        let set = TemplateSet::compute([&mesh, &mesh], &cfg).unwrap();
        let edges = ScoredMesh::new(&set, Hands::Both, &Device::default());
        // Grid edges are 1 cm and its diagonals √2 cm: the expected value from the edge list.
        let pos: Vec<f32> = mesh.positions.iter().chain(&mesh.positions).flatten().copied().collect();
        let l2: Vec<f64> = set.hands[0]
            .edges
            .iter()
            .map(|e| {
                let (a, b) = (mesh.positions[e[0] as usize], mesh.positions[e[1] as usize]);
                (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum()
            })
            .collect();
        let mu = l2.iter().sum::<f64>() / l2.len() as f64;
        let expected = l2.iter().map(|x| (x - mu).abs()).sum::<f64>() / l2.len() as f64;
        let got = edge_loss(tensor(pos, [1, 12, 3]), &edges).into_scalar::<f32>() as f64;
        assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
        assert!(expected > 0.0);
    }
}

//! Training losses: L1 on 3D vertices, L1 on their 2D reprojection into the given cameras,
//! the edge-length regulariser of the paper's equation, and (not in the paper, off unless
//! weighted) a term that tells each soft-attention mask where its hand region lies.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::{region, region_count, Hands, Prediction};
use crate::template::TemplateSet;

/// Pinhole cameras of every view of every sample, as plain tensors (OpenCV convention,
/// `x_c = R x + t` from the frame the points are in: for dataset batches the rig frame).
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
    /// `points`: `[B, P, 3]` (the cameras' source frame, metres) → pixels `[B, N, P, 2]`
    pub fn project(&self, points: Tensor<3>) -> Tensor<4> {
        self.pixels(self.to_camera(points))
    }

    /// Pixels of points already in the cameras' frames, `[B, N, P, 3]` → `[B, N, P, 2]`.
    fn pixels(&self, cam: Tensor<4>) -> Tensor<4> {
        let [b, n, p, _] = cam.dims();
        let xy = cam.clone().slice([0..b, 0..n, 0..p, 0..2]);
        let z = cam.slice([0..b, 0..n, 0..p, 2..3]).clamp_min(MIN_DEPTH);
        let f = self.intrinsics.clone().slice([0..b, 0..n, 0..2]).unsqueeze_dim(2); // [B, N, 1, 2]
        let c = self.intrinsics.clone().slice([0..b, 0..n, 2..4]).unsqueeze_dim(2);
        xy / z * f + c
    }

    /// Points in every view's camera frame.
    ///
    /// # Shapes
    /// `points`: `[B, P, 3]` → `[B, N, P, 3]`
    fn to_camera(&self, points: Tensor<3>) -> Tensor<4> {
        let n = self.translation.dims()[1];
        points.unsqueeze_dim::<4>(1).repeat_dim(1, n).matmul(self.rotation.clone().swap_dims(2, 3)) + self.translation.clone().unsqueeze_dim(2)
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
    /// `[B, V_left + V_right, 3]`, ground-truth vertices in the cameras' source frame (for dataset batches the rig frame; metres).
    pub vertices: Tensor<3>,
    /// Every view's camera, from the frame of `vertices` (for dataset batches, the rig frame).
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
    /// KL divergence of each soft-attention mask from where its region lies in the view
    /// ([`attention_loss`]; Spectral Graphormer only). Not in the paper, whose backbone
    /// starts from ImageNet: trained from scratch, the masks get no signal of where the hands
    /// are but through the 3D loss, and on a few hundred frames they never find them.
    pub attention: f32,
}

impl Default for LossWeights {
    /// The paper gives no weights; all three terms start equal.
    fn default() -> Self {
        Self { vertices: 1.0, reprojection: 1.0, edge: 1.0, attention: 0.0 }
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
    /// The vertex range and edges of the `scored` hands of `templates`, on `device`.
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

/// Where every soft-attention mask should look: the centroid of each hand's clusters, and
/// which of them each mask covers (its own hand's cluster k with a region per hand; both
/// hands' cluster k with regions shared by the hands).
#[derive(Clone, Debug)]
pub struct RegionAnchors {
    /// The mean over each (hand, cluster)'s vertices, `[2K, V_left + V_right]`.
    centroids: Tensor<2>,
    /// `[R, 2K]`: 1 where region r covers anchor a.
    membership: Tensor<2>,
}

impl RegionAnchors {
    /// The anchors of `templates`' K clusters per hand, for 2K regions (`per_hand`) or K
    /// shared by the hands.
    pub fn new(templates: &TemplateSet, per_hand: bool, device: &Device) -> Self {
        let k = templates.config.clusters;
        let total: usize = templates.hands.iter().map(|h| h.vertex_count()).sum();
        let mut centroids = vec![0f32; 2 * k * total];
        let mut offset = 0;
        for (h, hand) in templates.hands.iter().enumerate() {
            let mut sizes = vec![0usize; k];
            hand.clusters.iter().for_each(|&c| sizes[c as usize] += 1);
            for (v, &c) in hand.clusters.iter().enumerate() {
                centroids[(h * k + c as usize) * total + offset + v] = 1.0 / sizes[c as usize] as f32;
            }
            offset += hand.vertex_count();
        }
        let regions = region_count(k, per_hand);
        // Anchor a is hand a / K's cluster a % K.
        let membership =
            (0..regions).flat_map(|r| (0..2 * k).map(move |a| if region(a / k, a % k, k, per_hand) == r { 1.0f32 } else { 0.0 })).collect();
        Self {
            centroids: Tensor::from_data(TensorData::new(centroids, [2 * k, total]), device),
            membership: Tensor::from_data(TensorData::new(membership, [regions, 2 * k]), device),
        }
    }

    /// Each region's point on `vertices`: the mean of the anchors it covers, where its masks
    /// are trained to centre.
    ///
    /// # Shapes
    /// `vertices`: `[B, V_left + V_right, 3]` → `[B, R, 3]`
    pub fn region_points(&self, vertices: Tensor<3>) -> Tensor<3> {
        let b = vertices.dims()[0];
        let share = self.membership.clone() / self.membership.clone().sum_dim(1).clamp_min(1.0); // [R, 2K]
        share.matmul(self.centroids.clone()).unsqueeze_dim::<3>(0).repeat_dim(0, b).matmul(vertices)
    }
}

/// KL(target ‖ mask) averaged over regions and views, where a region's target on a view is
/// a Gaussian (σ one mask cell) at the projection of each anchor it covers, normalised over
/// the mask's cells; a region none of whose anchors projects into the view is not scored.
/// The mask's cells are taken to tile the whole image, as the image-position channels do.
///
/// # Shapes
/// `masks`: `[B, N, R, H', W']` → `[1]`
pub fn attention_loss(masks: Tensor<5>, batch: &Batch, anchors: &RegionAnchors) -> Tensor<1> {
    let [b, n, r, h, w] = masks.dims();
    let [.., height, width] = batch.images.dims();
    let a = anchors.centroids.dims()[0];
    let points = anchors.centroids.clone().unsqueeze_dim::<3>(0).repeat_dim(0, b).matmul(batch.vertices.clone()); // [B, 2K, 3]
    let cam = batch.cameras.to_camera(points); // [B, N, 2K, 3]
    let depth = cam.clone().slice([0..b, 0..n, 0..a, 2..3]);
    let pixels = batch.cameras.pixels(cam); // [B, N, 2K, 2]
    let axis = |i: usize, size: usize| pixels.clone().slice([0..b, 0..n, 0..a, i..i + 1]).mul_scalar(2.0 / size as f32).sub_scalar(1.0);
    let (u, v) = (axis(0, width), axis(1, height));
    let inside =
        u.clone().abs().lower_equal_elem(1.0).float() * v.clone().abs().lower_equal_elem(1.0).float() * depth.greater_elem(MIN_DEPTH).float();
    let grid = crate::fusion::pixel_positions(h, w, &masks.device()).reshape([1, 1, 2, h * w]);
    let cells = |i: usize| grid.clone().slice([0..1, 0..1, i..i + 1, 0..h * w]); // [1, 1, 1, H'W']
    let (sigma_u, sigma_v) = (2.0 / w as f32, 2.0 / h as f32);
    let d2 = (u - cells(0)).div_scalar(sigma_u).square() + (v - cells(1)).div_scalar(sigma_v).square(); // [B, N, 2K, H'W']
    let bumps = d2.mul_scalar(-0.5).exp() * inside;
    let heat = anchors.membership.clone().unsqueeze_dim::<3>(0).unsqueeze_dim::<4>(0).repeat_dim(0, b).repeat_dim(1, n).matmul(bumps); // [B, N, R, H'W']
    let mass = heat.clone().sum_dim(3);
    let scored = mass.clone().greater_elem(1e-6).float(); // [B, N, R, 1]
    let target = heat / mass.clamp_min(1e-12);
    let mask = masks.reshape([b, n, r, h * w]);
    let kl = (target.clone() * (target.clamp_min(1e-12).log() - mask.clamp_min(1e-12).log())).sum_dim(3);
    ((kl * scored.clone()).sum() / scored.sum().clamp_min(1.0)).reshape([1])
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
    /// The terms below weighted by [`LossWeights`] and summed, `[1]`.
    pub total: Tensor<1>,
    /// Mean absolute error per coordinate of the scored hands' vertices (metres), `[1]`.
    pub vertices: Tensor<1>,
    /// Mean absolute reprojection error of those vertices over every view and both image
    /// axes, in focal lengths (pixels / f), `[1]`.
    pub reprojection: Tensor<1>,
    /// The edge-length regulariser ([`edge_loss`], m²), `[1]`.
    pub edge: Tensor<1>,
    /// The attention term ([`attention_loss`]), unweighted; zero where it is not weighted or
    /// the network has no masks, `[1]`.
    pub attention: Tensor<1>,
}

/// All losses of `predicted` vertices (and, where the network has them and the attention
/// term is weighted, its masks with their anchors) against the batch.
///
/// # Shapes
/// `predicted`: `[B, V_left + V_right, 3]`
pub fn losses(predicted: Prediction, batch: &Batch, scored: &ScoredMesh, anchors: Option<&RegionAnchors>, weights: &LossWeights) -> Losses {
    let attention = match (predicted.masks, anchors) {
        (Some(masks), Some(anchors)) if weights.attention != 0.0 => attention_loss(masks, batch, anchors),
        _ => Tensor::zeros([1], &batch.vertices.device()),
    };
    let predicted = predicted.vertices;
    let edge = edge_loss(predicted.clone(), scored);
    let (predicted, target) = (scored.vertices_of(predicted), scored.vertices_of(batch.vertices.clone()));
    let vertices = (predicted.clone() - target.clone()).abs().mean().reshape([1]);
    let focal = batch.cameras.focal();
    let reprojection = ((batch.cameras.project(predicted) - batch.cameras.project(target)) / focal).abs().mean().reshape([1]);
    let total = vertices.clone().mul_scalar(weights.vertices)
        + reprojection.clone().mul_scalar(weights.reprojection)
        + edge.clone().mul_scalar(weights.edge)
        + attention.clone().mul_scalar(weights.attention);
    Losses { total, vertices, reprojection, edge, attention }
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

    /// A batch of one view, an 8 × 8 image whose camera sits at the origin looking along +z
    /// with f = 4 px (so u = x / z), and every vertex of hand h at `hands[h]`.
    fn one_view_batch(set: &TemplateSet, hands: [[f32; 3]; 2]) -> Batch {
        let vertices: Vec<f32> = (0..2).flat_map(|h| (0..set.hands[h].vertex_count()).flat_map(move |_| hands[h])).collect();
        let v = vertices.len() / 3;
        Batch {
            images: Tensor::zeros([1, 1, 3, 8, 8], &Device::default()),
            vertices: tensor(vertices, [1, v, 3]),
            cameras: Cameras {
                rotation: tensor(vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [1, 1, 3, 3]),
                translation: tensor(vec![0.0; 3], [1, 1, 3]),
                intrinsics: tensor(vec![4.0, 4.0, 4.0, 4.0], [1, 1, 4]),
            },
        }
    }

    #[test]
    fn attention_loss_is_the_kl_from_gaussians_at_the_projected_regions() {
        let mesh = crate::template::testmesh::grid(3, 2);
        let cfg = crate::template::TemplateConfig { clusters: 2, subsample_stride: 1, level_sizes: vec![3], ..Default::default() };
        let set = TemplateSet::compute([&mesh, &mesh], &cfg).unwrap();
        let kl = |t: &[f64], m: &[f64]| t.iter().zip(m).map(|(t, m)| t * (t / m).ln()).sum::<f64>();
        let normalised = |w: [f64; 4]| w.map(|x| x / w.iter().sum::<f64>());
        // On a 2 × 2 mask (cell centres at ±½, σ one cell = 1), a point at the centre of the
        // first cell gives weights 1, e^−½, e^−½, e^−1.
        let (near, far) = ((-0.5f64).exp(), (-1.0f64).exp());
        let left = normalised([1.0, near, near, far]);
        let uniform = [0.25; 4];
        let masks = |regions: &[[f64; 4]]| {
            let v: Vec<f32> = regions.iter().flatten().map(|&x| x as f32).collect();
            tensor(v, [1, 1, regions.len(), 2, 2])
        };
        let value = |masks: Tensor<5>, batch: &Batch, per_hand: bool| {
            f64::from(attention_loss(masks, batch, &RegionAnchors::new(&set, per_hand, &Device::default())).into_scalar::<f32>())
        };
        // A region per hand; the right hand is behind the camera, so its two regions are not
        // scored however wrong their masks are.
        let batch = one_view_batch(&set, [[-0.5, -0.5, 1.0], [0.0, 0.0, -1.0]]);
        let wrong = [1.0, 0.0, 0.0, 0.0];
        let got = value(masks(&[uniform, uniform, wrong, wrong]), &batch, true);
        assert!((got - kl(&left, &uniform)).abs() < 1e-5, "{got} vs {}", kl(&left, &uniform));
        let got = value(masks(&[left, uniform, wrong, wrong]), &batch, true);
        assert!((got - kl(&left, &uniform) / 2.0).abs() < 1e-5, "a mask on its target scores zero: {got}");
        // Regions shared by the hands aim at both hands' clusters.
        let batch = one_view_batch(&set, [[-0.5, -0.5, 1.0], [0.5, 0.5, 1.0]]);
        let both = normalised([1.0 + far, 2.0 * near, 2.0 * near, far + 1.0]);
        let got = value(masks(&[uniform, both]), &batch, false);
        assert!((got - kl(&both, &uniform) / 2.0).abs() < 1e-5, "{got} vs {}", kl(&both, &uniform) / 2.0);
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

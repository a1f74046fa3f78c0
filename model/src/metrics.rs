//! Evaluation metrics in millimetres: MPVE (both hands and each hand), PA-MPVPE (after a
//! similarity Procrustes alignment per hand), the split of MPVE into where each hand is (its
//! centroid's error along each axis) and its shape about that centroid, and MPJPE, accumulated sample by sample on the
//! host in a [`MetricSums`]; and the physical-plausibility metrics of refinement (penetration
//! depth, intersection volume) in a [`PlausibilitySums`]. Their reports are the JSON that
//! `eval` prints.

use burn::prelude::*;
use handmesh::CollisionMetrics;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::model::Hands;

/// The points of every sample of a `[B, P, 3]` tensor, on the host.
pub fn host_points(t: Tensor<3>) -> Vec<Vec<[f32; 3]>> {
    let [b, p, _] = t.dims();
    let v = t.into_data().convert::<f32>().try_into_vec::<f32>().expect("float tensor");
    (0..b).map(|s| (0..p).map(|i| std::array::from_fn(|k| v[(s * p + i) * 3 + k])).collect()).collect()
}

fn vectors(points: &[[f32; 3]]) -> Vec<Vector3<f64>> {
    points.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect()
}

fn mean_distance(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).norm()).sum::<f64>() / a.len().max(1) as f64
}

/// `source` aligned to `target` by the similarity (scale, rotation, translation) that minimises
/// the squared distances (Umeyama 1991).
pub fn procrustes_align(source: &[Vector3<f64>], target: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let n = source.len().max(1) as f64;
    let ms = source.iter().sum::<Vector3<f64>>() / n;
    let mt = target.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (s, t) in source.iter().zip(target) {
        cov += (t - mt) * (s - ms).transpose();
        var += (s - ms).norm_squared();
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let scale = if var > 0.0 { (svd.singular_values.component_mul(&d.diagonal())).sum() / var } else { 1.0 };
    source.iter().map(|s| scale * r * (s - ms) + mt).collect()
}

/// Sums of per-sample errors (metres) over batches.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetricSums {
    /// The hands the averages are over.
    hands: Hands,
    samples: usize,
    mpve: [f64; 2],
    pa_mpvpe: [f64; 2],
    centred_mpve: [f64; 2],
    centroid_error: [[f64; 3]; 2],
    mpjpe: f64,
    joint_samples: usize,
}

/// Mesh errors of one predictor over an evaluation, in millimetres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeshMetrics {
    /// Mean per-vertex error over the scored hands ([`EvalReport::hands`]).
    pub mpve_mm: f64,
    /// Absent when the left hand is not scored.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub mpve_left_mm: Option<f64>,
    /// Mean per-vertex error of the right hand.
    pub mpve_right_mm: f64,
    /// MPVE after aligning each hand by a similarity transform.
    pub pa_mpvpe_mm: f64,
    /// MPVE after moving each predicted hand's centroid onto the true one: the error of the
    /// hand's shape and orientation, without its placement.
    pub centred_mpve_mm: f64,
    /// Mean absolute error of each hand's centroid along x, y and z of the rig frame (right,
    /// down, forward: z is the depth from the headset).
    pub centroid_error_mm: [f64; 3],
    /// Mean per-joint error of the scored hands, when joints were given.
    pub mpjpe_mm: Option<f64>,
}

/// The frame every 3D metric and prediction is in: the rig (headset) frame of each frame.
pub const FRAME: &str = "rig";

/// Metrics of a whole evaluation: the network's, and beside them the trivial predictor's
/// (the training split's mean mesh for every sample), measured by the same code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// [`FRAME`].
    pub frame: String,
    /// The hands every metric is over: both, or the right hand alone (the parametric
    /// baseline).
    pub hands: Hands,
    /// Samples evaluated.
    pub samples: usize,
    /// The network's errors (at the report's top level in the JSON).
    #[serde(flatten)]
    pub network: MeshMetrics,
    /// The errors of predicting the training split's mean mesh for every sample.
    pub mean_mesh: MeshMetrics,
    /// The same after refinement, with the plausibility metrics before and after
    /// (`eval --refine`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub refined: Option<RefinedReport>,
}

/// Evaluation of refined predictions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefinedReport {
    /// Errors of the refined predictions, the skipped samples left out (at this object's top
    /// level in the JSON).
    #[serde(flatten)]
    pub metrics: MeshMetrics,
    /// Of the predictions as the network made them.
    pub before: PlausibilityReport,
    /// Of the refined predictions.
    pub after: PlausibilityReport,
    /// Samples left with no penetrating vertex.
    pub resolved: usize,
    /// Samples not refined because a predicted hand was far larger than a hand
    /// ([`crate::evaluate::refine_prediction`]); the refined metrics leave them out.
    pub skipped: usize,
    /// Wall time of refinement over every evaluated sample, skipped ones included (seconds).
    pub seconds_per_sample: f64,
}

impl MetricSums {
    /// Empty sums over `hands`.
    pub fn new(hands: Hands) -> Self {
        Self { hands, ..Self::default() }
    }

    /// Adds one sample's vertices of both hands, the left hand's `split` first.
    pub fn add_vertices(&mut self, predicted: &[[f32; 3]], target: &[[f32; 3]], split: usize) {
        let (p, g) = (vectors(predicted), vectors(target));
        for (h, range) in [0..split, split..p.len()].into_iter().enumerate() {
            let (ph, gh) = (&p[range.clone()], &g[range]);
            self.mpve[h] += mean_distance(ph, gh);
            self.pa_mpvpe[h] += mean_distance(&procrustes_align(ph, gh), gh);
            let n = ph.len().max(1) as f64;
            let shift = gh.iter().sum::<Vector3<f64>>() / n - ph.iter().sum::<Vector3<f64>>() / n;
            self.centred_mpve[h] += mean_distance(&ph.iter().map(|p| p + shift).collect::<Vec<_>>(), gh);
            (0..3).for_each(|k| self.centroid_error[h][k] += shift[k].abs());
        }
        self.samples += 1;
    }

    /// Adds one sample's joints (both hands, the left hand's first; the scored ones count).
    pub fn add_joints(&mut self, predicted: &[[f32; 3]], target: &[[f32; 3]]) {
        let per_hand = predicted.len() / 2;
        let scored = self.hands.indices().start * per_hand..predicted.len();
        self.mpjpe += mean_distance(&vectors(&predicted[scored.clone()]), &vectors(&target[scored]));
        self.joint_samples += 1;
    }

    /// Samples added.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The averages in millimetres. Both-hand MPVE is the mean of the two hands' MPVE (equal to
    /// the plain per-vertex mean when both templates have the same vertex count).
    pub fn metrics(&self) -> MeshMetrics {
        let s = self.samples.max(1) as f64;
        let mm = |x: f64| x / s * 1000.0;
        let scored = self.hands.indices();
        let over_scored = |sums: &[f64; 2]| mm(sums[scored.clone()].iter().sum::<f64>() / scored.len() as f64);
        MeshMetrics {
            mpve_mm: over_scored(&self.mpve),
            mpve_left_mm: (self.hands == Hands::Both).then(|| mm(self.mpve[0])),
            mpve_right_mm: mm(self.mpve[1]),
            pa_mpvpe_mm: over_scored(&self.pa_mpvpe),
            centred_mpve_mm: over_scored(&self.centred_mpve),
            centroid_error_mm: std::array::from_fn(|k| over_scored(&self.centroid_error.map(|hand| hand[k]))),
            mpjpe_mm: (self.joint_samples > 0).then(|| self.mpjpe / self.joint_samples as f64 * 1000.0),
        }
    }
}

/// Physical plausibility of a set of two-hand predictions: means over samples of each
/// sample's largest penetration depth and its intersection volumes, and the worst sample.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlausibilityReport {
    /// Largest depth of a vertex inside its own hand (either hand).
    pub self_max_penetration_mm: f64,
    /// Largest depth of a vertex of one hand inside the other.
    pub hand_hand_max_penetration_mm: f64,
    /// The worst sample's largest depth of either kind.
    pub worst_max_penetration_mm: f64,
    /// Per voxel size (cm): both hands' self-intersection volumes plus the hands' common volume.
    pub volume_cm3: Vec<(f64, f64)>,
    /// Samples with at least one penetrating vertex.
    pub penetrating_samples: usize,
}

/// Accumulates [`PlausibilityReport`]s sample by sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlausibilitySums {
    samples: usize,
    sums: PlausibilityReport,
}

impl PlausibilitySums {
    /// Adds the metrics of one sample's two hands.
    pub fn add(&mut self, metrics: &CollisionMetrics) {
        let s = &mut self.sums;
        s.self_max_penetration_mm += metrics.meshes.iter().map(|m| m.penetration.max_depth_mm).fold(0.0, f64::max);
        s.hand_hand_max_penetration_mm += metrics.pairs.iter().flat_map(|p| [p.a_in_b.max_depth_mm, p.b_in_a.max_depth_mm]).fold(0.0, f64::max);
        s.worst_max_penetration_mm = s.worst_max_penetration_mm.max(metrics.max_depth_mm());
        let volumes = metrics.meshes.iter().map(|m| &m.volumes).chain(metrics.pairs.iter().map(|p| &p.volumes));
        for list in volumes {
            for (i, v) in list.iter().enumerate() {
                if s.volume_cm3.len() <= i {
                    s.volume_cm3.push((v.voxel_cm, 0.0));
                }
                s.volume_cm3[i].1 += v.volume_cm3;
            }
        }
        s.penetrating_samples += usize::from(metrics.penetrating_vertices() > 0);
        self.samples += 1;
    }

    /// The means.
    pub fn report(&self) -> PlausibilityReport {
        let n = self.samples.max(1) as f64;
        let s = &self.sums;
        PlausibilityReport {
            self_max_penetration_mm: s.self_max_penetration_mm / n,
            hand_hand_max_penetration_mm: s.hand_hand_max_penetration_mm / n,
            worst_max_penetration_mm: s.worst_max_penetration_mm,
            volume_cm3: s.volume_cm3.iter().map(|&(size, v)| (size, v / n)).collect(),
            penetrating_samples: s.penetrating_samples,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mpve_equals_hand_computation() {
        // One sample, 2 vertices per hand. Left errors: 3 mm (0.003 along x) and 4 mm;
        // right errors: 0 and 5 mm (3-4-5 triangle in y, z).
        let gt = [[0.0; 3]; 4];
        let pred = [[0.003, 0.0, 0.0], [0.0, 0.004, 0.0], [0.0, 0.0, 0.0], [0.0, 0.003, 0.004]];
        let mut sums = MetricSums::default();
        sums.add_vertices(&pred, &gt, 2);
        let r = sums.metrics();
        assert!(r.mpve_left_mm.is_some_and(|l| (l - 3.5).abs() < 1e-4), "{r:?}");
        assert!((r.mpve_right_mm - 2.5).abs() < 1e-4);
        assert!((r.mpve_mm - 3.0).abs() < 1e-4);
        // Centroids: left off by (1.5, 2, 0) mm, right by (0, 1.5, 2); about them the left
        // hand's vertices are off by |(1.5, −2, 0)| = 2.5 mm, the right hand's by 2.5 mm.
        assert!((r.centred_mpve_mm - 2.5).abs() < 1e-4, "{r:?}");
        let expected = [0.75, 1.75, 1.0];
        assert!(r.centroid_error_mm.iter().zip(expected).all(|(e, x)| (e - x).abs() < 1e-4), "{r:?}");
        assert_eq!(sums.samples(), 1);
        assert_eq!(r.mpjpe_mm, None);

        // The right hand alone: its MPVE is the total, the left hand is not reported, and only
        // the right hand's joints count.
        let mut right = MetricSums::new(Hands::Right);
        right.add_vertices(&pred, &gt, 2);
        right.add_joints(&pred, &gt);
        let r = right.metrics();
        assert!((r.mpve_mm - 2.5).abs() < 1e-4 && r.mpve_left_mm.is_none(), "{r:?}");
        assert!((r.mpjpe_mm.unwrap() - 2.5).abs() < 1e-4, "{r:?}");
    }

    #[test]
    fn procrustes_removes_similarity_transforms() {
        let target: Vec<Vector3<f64>> =
            (0..10).map(|i| Vector3::new(i as f64 * 0.01, ((i * 3) % 7) as f64 * 0.01, ((i * i) % 5) as f64 * 0.01)).collect();
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let source: Vec<Vector3<f64>> = target.iter().map(|p| 1.7 * (r * p) + Vector3::new(0.1, -0.2, 0.3)).collect();
        let aligned = procrustes_align(&source, &target);
        assert!(mean_distance(&aligned, &target) < 1e-9);
        assert!(mean_distance(&source, &target) > 0.1);
    }
}

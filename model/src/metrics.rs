//! Evaluation metrics in millimetres: MPVE (both hands and each hand), PA-MPVPE (after a
//! similarity Procrustes alignment per hand) and MPJPE.
//!
//! They work on plain tensors of a batch, in f64 on the host, and accumulate over batches in a
//! [`MetricSums`] whose [`MetricSums::report`] is the JSON that `eval` prints.

use burn::prelude::*;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Rows of `[B, P, 3]` as f64 points, sample by sample.
fn points(t: Tensor<3>) -> (Vec<Vec<Vector3<f64>>>, usize) {
    let [b, p, _] = t.dims();
    let v = t.into_data().convert::<f32>().try_into_vec::<f32>().expect("float tensor");
    let samples = (0..b)
        .map(|s| (0..p).map(|i| {
            let o = (s * p + i) * 3;
            Vector3::new(v[o] as f64, v[o + 1] as f64, v[o + 2] as f64)
        }).collect())
        .collect();
    (samples, p)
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
    samples: usize,
    mpve: [f64; 2],
    pa_mpvpe: [f64; 2],
    mpjpe: f64,
    joint_samples: usize,
}

/// Metrics of a whole evaluation, in millimetres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub samples: usize,
    /// Mean per-vertex error over both hands.
    pub mpve_mm: f64,
    pub mpve_left_mm: f64,
    pub mpve_right_mm: f64,
    /// MPVE after aligning each hand by a similarity transform.
    pub pa_mpvpe_mm: f64,
    /// Mean per-joint error, when joints were given.
    pub mpjpe_mm: Option<f64>,
}

impl MetricSums {
    /// Adds a batch of vertex predictions.
    ///
    /// # Shapes
    /// `predicted`, `target`: `[B, V_left + V_right, 3]`; `split` = V_left
    pub fn add_vertices(&mut self, predicted: Tensor<3>, target: Tensor<3>, split: usize) {
        let (pred, _) = points(predicted);
        let (gt, _) = points(target);
        for (p, g) in pred.iter().zip(&gt) {
            for (h, range) in [0..split, split..p.len()].into_iter().enumerate() {
                let (ph, gh) = (&p[range.clone()], &g[range]);
                self.mpve[h] += mean_distance(ph, gh);
                self.pa_mpvpe[h] += mean_distance(&procrustes_align(ph, gh), gh);
            }
        }
        self.samples += pred.len();
    }

    /// Adds a batch of joint predictions (21 per hand, both hands).
    ///
    /// # Shapes
    /// `predicted`, `target`: `[B, J, 3]`
    pub fn add_joints(&mut self, predicted: Tensor<3>, target: Tensor<3>) {
        let (pred, _) = points(predicted);
        let (gt, _) = points(target);
        for (p, g) in pred.iter().zip(&gt) {
            self.mpjpe += mean_distance(p, g);
        }
        self.joint_samples += pred.len();
    }

    /// The averages in millimetres. Both-hand MPVE is the mean of the two hands' MPVE (equal to
    /// the plain per-vertex mean when both templates have the same vertex count).
    pub fn report(&self) -> EvalReport {
        let s = self.samples.max(1) as f64;
        let mm = |x: f64| x / s * 1000.0;
        EvalReport {
            samples: self.samples,
            mpve_mm: mm((self.mpve[0] + self.mpve[1]) / 2.0),
            mpve_left_mm: mm(self.mpve[0]),
            mpve_right_mm: mm(self.mpve[1]),
            pa_mpvpe_mm: mm((self.pa_mpvpe[0] + self.pa_mpvpe[1]) / 2.0),
            mpjpe_mm: (self.joint_samples > 0).then(|| self.mpjpe / self.joint_samples as f64 * 1000.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(v: Vec<f32>, shape: [usize; 3]) -> Tensor<3> {
        Tensor::from_data(TensorData::new(v, shape), &Device::default())
    }

    #[test]
    fn mpve_equals_hand_computation() {
        // One sample, 2 vertices per hand. Left errors: 3 mm (0.003 along x) and 4 mm;
        // right errors: 0 and 5 mm (3-4-5 triangle in y, z).
        let gt = vec![0.0; 12];
        let pred = vec![0.003, 0.0, 0.0, 0.0, 0.004, 0.0, 0.0, 0.0, 0.0, 0.0, 0.003, 0.004];
        let mut sums = MetricSums::default();
        sums.add_vertices(tensor(pred, [1, 4, 3]), tensor(gt, [1, 4, 3]), 2);
        let r = sums.report();
        assert!((r.mpve_left_mm - 3.5).abs() < 1e-4, "{r:?}");
        assert!((r.mpve_right_mm - 2.5).abs() < 1e-4);
        assert!((r.mpve_mm - 3.0).abs() < 1e-4);
        assert_eq!(r.samples, 1);
        assert_eq!(r.mpjpe_mm, None);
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

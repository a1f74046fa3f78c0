//! A linear joint regressor: the 21 keypoints of each hand as weighted sums of its vertices,
//! for MPJPE on predicted meshes (the network predicts vertices only).
//!
//! The dataset's keypoints are the skeleton's joints (inside the hand) and surface vertices
//! (fingertips), so they are not a fixed function of the mesh. As MANO's regressor, each
//! joint is fitted as a combination of the vertices around it, here by least squares over
//! training labels: for joint `j`, the [`NEIGHBOURS`] vertices nearest to it in the first
//! labelled mesh, with weights summing to one (so the regressor commutes with translations,
//! and with any affine map of the mesh) and a small ridge term that keeps them smooth.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Vertices each joint is regressed from.
pub const NEIGHBOURS: usize = 32;
/// Ridge weight, relative to the mean diagonal of the normal equations.
const RIDGE: f64 = 1e-4;

/// Per hand and joint, `(vertex, weight)` pairs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointRegressor {
    /// `hands[h][j]`: the vertices of hand `h` (0 left, 1 right) that joint `j` is a weighted
    /// sum of, with their weights (summing to one).
    pub hands: [Vec<Vec<(u32, f32)>>; 2],
}

/// One labelled mesh of one hand: vertices and keypoints, metres.
pub struct HandLabels<'a> {
    /// The mesh's vertices, in the template's order.
    pub vertices: &'a [[f32; 3]],
    /// The hand's keypoints in the dataset's order, in the same frame as `vertices`.
    pub joints: &'a [[f32; 3]],
}

impl JointRegressor {
    /// Fits both hands' regressors; `samples[h]` are labelled meshes of hand `h` (at least
    /// one; each joint has [`NEIGHBOURS`] unknowns and three equations per sample, so
    /// eleven or more make the fit determined even without the ridge).
    pub fn fit(samples: [&[HandLabels]; 2]) -> Result<Self, ModelError> {
        let hand = |labels: &[HandLabels]| -> Result<Vec<Vec<(u32, f32)>>, ModelError> {
            let first = labels.first().ok_or(ModelError::JointSamples)?;
            (0..first.joints.len()).map(|j| fit_joint(labels, j)).collect()
        };
        Ok(Self { hands: [hand(samples[0])?, hand(samples[1])?] })
    }

    /// The joints of hand `h` from its vertices.
    pub fn joints(&self, hand: usize, vertices: &[[f32; 3]]) -> Vec<[f32; 3]> {
        self.hands[hand]
            .iter()
            .map(|weights| {
                let mut p = [0f32; 3];
                for &(v, w) in weights {
                    for k in 0..3 {
                        p[k] += w * vertices[v as usize][k];
                    }
                }
                p
            })
            .collect()
    }
}

fn distance2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// Least squares with Σw = 1 through the KKT system `[AᵀA + λI, 1; 1ᵀ, 0] [w; μ] = [Aᵀb; 1]`.
fn fit_joint(labels: &[HandLabels], j: usize) -> Result<Vec<(u32, f32)>, ModelError> {
    let first = &labels[0];
    let mut order: Vec<u32> = (0..first.vertices.len() as u32).collect();
    order.sort_by(|&a, &b| {
        distance2(&first.vertices[a as usize], &first.joints[j]).total_cmp(&distance2(&first.vertices[b as usize], &first.joints[j]))
    });
    let near = &order[..NEIGHBOURS.min(order.len())];
    let n = near.len();
    let mut ata = DMatrix::<f64>::zeros(n, n);
    let mut atb = DVector::<f64>::zeros(n);
    for sample in labels {
        for k in 0..3 {
            let row: Vec<f64> = near.iter().map(|&v| f64::from(sample.vertices[v as usize][k])).collect();
            let target = f64::from(sample.joints[j][k]);
            for a in 0..n {
                atb[a] += row[a] * target;
                for b in 0..n {
                    ata[(a, b)] += row[a] * row[b];
                }
            }
        }
    }
    let ridge = RIDGE * ata.trace() / n as f64;
    let mut kkt = DMatrix::<f64>::zeros(n + 1, n + 1);
    kkt.view_mut((0, 0), (n, n)).copy_from(&ata);
    let mut rhs = DVector::<f64>::zeros(n + 1);
    for a in 0..n {
        kkt[(a, a)] += ridge;
        kkt[(a, n)] = 1.0;
        kkt[(n, a)] = 1.0;
        rhs[a] = atb[a];
    }
    rhs[n] = 1.0;
    let solution = kkt.lu().solve(&rhs).ok_or(ModelError::JointFit { joint: j })?;
    Ok(near.iter().zip(solution.iter()).map(|(&v, &w)| (v, w as f32)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A joint that is an exact affine combination of vertices is recovered from randomly
    /// deformed copies of the mesh (all its vertices are neighbours), the weights sum to one,
    /// and the regressor follows an affine map of the mesh.
    #[test]
    fn recovers_a_joint_that_is_a_combination_of_vertices() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let base: Vec<[f32; 3]> = (0..NEIGHBOURS).map(|_| [rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()]).collect();
        let joint_of = |v: &[[f32; 3]]| -> [f32; 3] { std::array::from_fn(|k| 0.25 * v[3][k] + 0.75 * v[7][k]) };
        let meshes: Vec<Vec<[f32; 3]>> =
            (0..20).map(|_| base.iter().map(|p| std::array::from_fn(|k| p[k] + 0.2 * (rng.random::<f32>() - 0.5))).collect()).collect();
        let joints: Vec<Vec<[f32; 3]>> = meshes.iter().map(|m| vec![joint_of(m)]).collect();
        let labels: Vec<HandLabels> = meshes.iter().zip(&joints).map(|(v, j)| HandLabels { vertices: v, joints: j }).collect();
        let regressor = JointRegressor::fit([&labels, &labels]).unwrap();
        let sum: f32 = regressor.hands[0][0].iter().map(|&(_, w)| w).sum();
        assert!((sum - 1.0).abs() < 1e-4, "weights sum to {sum}");
        let test: Vec<[f32; 3]> = base.iter().map(|p| [p[0] * 1.3 + 0.1, p[1] - 0.4, p[2] * 0.7]).collect();
        let got = regressor.joints(1, &test)[0];
        let want = joint_of(&test);
        assert!(distance2(&got, &want).sqrt() < 2e-3, "{got:?} vs {want:?}");
    }
}

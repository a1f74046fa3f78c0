//! As-rigid-as-possible deformation (Sorkine & Alexa 2007, "As-Rigid-As-
//! Possible Surface Modeling") with soft positional targets.
//!
//! The energy of deformed positions `p'` against the rest shape `p` is
//!
//! ```text
//! E(p') = ½ Σᵢ Σⱼ∈N(i) wᵢⱼ ‖(p'ᵢ − p'ⱼ) − Rᵢ (pᵢ − pⱼ)‖²  +  Σᵢ cᵢ ‖p'ᵢ − tᵢ‖²
//! ```
//!
//! where each one-ring's best rotation `Rᵢ` comes from the SVD of its
//! covariance `Sᵢ = Σⱼ wᵢⱼ eᵢⱼ e'ᵢⱼᵀ` (the local step), and, with the
//! rotations fixed, `p'` solves the sparse linear system
//! `(L + diag c) p' = b + c·t` (the global step; `L` the weighted graph
//! Laplacian, symmetric positive definite once any `cᵢ > 0` per connected
//! component). The soft targets `(cᵢ, tᵢ)` are how callers pin vertices:
//! a large weight for a vertex that must reach a point, a small one that
//! keeps the rest near where they were.
//!
//! The system matrix depends only on the weights, so [`Arap::deform`]
//! factors it once (sparse Cholesky from `faer`, with its fill-reducing
//! ordering, which matters for meshes whose vertex order is arbitrary) and
//! reuses the factor for every local/global round.

use std::collections::HashMap;

use faer::prelude::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::TriMesh;

type V3 = Vector3<f64>;

/// Edge weights of the ARAP energy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ArapWeights {
    /// `wᵢⱼ = 1`: ignores triangle shapes; cheap and never degenerate.
    Uniform,
    /// The cotangent weights `wᵢⱼ = ½(cot αᵢⱼ + cot βᵢⱼ)` of the paper, which
    /// make the energy independent of how the surface is triangulated.
    /// Negative weights (from obtuse triangles) would break positive
    /// definiteness and are raised to [`MIN_COTANGENT_WEIGHT`].
    #[default]
    Cotangent,
}

/// Floor for cotangent weights (see [`ArapWeights::Cotangent`]).
pub const MIN_COTANGENT_WEIGHT: f64 = 1e-3;

/// Why [`Arap::deform`] failed.
#[derive(Debug, Error)]
pub enum ArapError {
    /// The sparse Cholesky factorisation of `L + diag c` failed (the text is `faer`'s
    /// error): some connected component has no vertex with a positive target weight.
    #[error("the ARAP system is not positive definite ({0}); every connected component needs a vertex with a positive target weight")]
    NotPositiveDefinite(String),
    /// A per-vertex argument does not have one entry per rest vertex.
    #[error("expected {expected} {what}, got {got}")]
    Length {
        /// Which argument (`"current positions"`, `"target weights"` or `"targets"`).
        what: &'static str,
        /// The number of rest vertices.
        expected: usize,
        /// The argument's length.
        got: usize,
    },
}

/// The rest shape and edge weights of an ARAP deformation.
#[derive(Clone, Debug)]
pub struct Arap {
    rest: Vec<V3>,
    /// Neighbours of each vertex with the edge weight, CSR form.
    start: Vec<usize>,
    adjacency: Vec<(u32, f64)>,
}

impl Arap {
    /// Takes `mesh` as the rest shape.
    pub fn new(mesh: &TriMesh, weights: ArapWeights) -> Self {
        let rest: Vec<V3> = (0..mesh.positions.len() as u32).map(|v| mesh.vertex(v)).collect();
        let mut edge: HashMap<(u32, u32), f64> = HashMap::new();
        for tri in &mesh.triangles {
            for k in 0..3 {
                let (i, j, o) = (tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]);
                let w = match weights {
                    ArapWeights::Uniform => 0.0,
                    ArapWeights::Cotangent => {
                        let a = rest[i as usize] - rest[o as usize];
                        let b = rest[j as usize] - rest[o as usize];
                        let sin = a.cross(&b).norm();
                        if sin > 0.0 {
                            0.5 * a.dot(&b) / sin
                        } else {
                            0.0
                        }
                    }
                };
                *edge.entry((i.min(j), i.max(j))).or_insert(0.0) += w;
            }
        }
        let mut lists = vec![Vec::new(); rest.len()];
        for (&(i, j), &w) in &edge {
            let w = match weights {
                ArapWeights::Uniform => 1.0,
                ArapWeights::Cotangent => w.max(MIN_COTANGENT_WEIGHT),
            };
            lists[i as usize].push((j, w));
            lists[j as usize].push((i, w));
        }
        let mut start = vec![0];
        let mut adjacency = Vec::new();
        for mut list in lists {
            list.sort_by_key(|&(j, _)| j);
            adjacency.extend(list);
            start.push(adjacency.len());
        }
        Self { rest, start, adjacency }
    }

    fn neighbours(&self, i: usize) -> &[(u32, f64)] {
        &self.adjacency[self.start[i]..self.start[i + 1]]
    }

    /// The rest position of every vertex.
    pub fn rest(&self) -> &[V3] {
        &self.rest
    }

    /// The local step: each one-ring's best rotation from rest to `current`.
    pub fn rotations(&self, current: &[V3]) -> Vec<Matrix3<f64>> {
        (0..self.rest.len())
            .map(|i| {
                let mut s = Matrix3::zeros();
                for &(j, w) in self.neighbours(i) {
                    let e = self.rest[i] - self.rest[j as usize];
                    let e2 = current[i] - current[j as usize];
                    s += w * e * e2.transpose();
                }
                best_rotation(s)
            })
            .collect()
    }

    /// Minimises the energy (module docs) from `current` by `rounds`
    /// local/global alternations, with soft targets `targets[i]` of weight
    /// `target_weights[i]` (zero for none), writing the result to `current`.
    pub fn deform(&self, current: &mut [V3], target_weights: &[f64], targets: &[V3], rounds: usize) -> Result<(), ArapError> {
        let n = self.rest.len();
        for (what, got) in [("current positions", current.len()), ("target weights", target_weights.len()), ("targets", targets.len())] {
            if got != n {
                return Err(ArapError::Length { what, expected: n, got });
            }
        }
        // Lower triangle of L + diag(c): only that side is read.
        let mut entries = Vec::with_capacity(n + self.adjacency.len() / 2);
        for (i, &c) in target_weights.iter().enumerate() {
            let row_sum: f64 = self.neighbours(i).iter().map(|&(_, w)| w).sum();
            entries.push(Triplet::new(i, i, row_sum + c));
            for &(j, w) in self.neighbours(i) {
                if (j as usize) > i {
                    entries.push(Triplet::new(j as usize, i, -w));
                }
            }
        }
        let matrix =
            SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &entries).map_err(|e| ArapError::NotPositiveDefinite(format!("{e:?}")))?;
        let llt = matrix.sp_cholesky(Side::Lower).map_err(|e| ArapError::NotPositiveDefinite(format!("{e:?}")))?;

        let mut rhs = Mat::<f64>::zeros(n, 3);
        for _ in 0..rounds {
            let rotations = self.rotations(current);
            for i in 0..n {
                let mut b = target_weights[i] * targets[i];
                for &(j, w) in self.neighbours(i) {
                    let j = j as usize;
                    b += 0.5 * w * (rotations[i] + rotations[j]) * (self.rest[i] - self.rest[j]);
                }
                for k in 0..3 {
                    rhs[(i, k)] = b[k];
                }
            }
            llt.solve_in_place(rhs.as_mut());
            for (i, p) in current.iter_mut().enumerate() {
                *p = V3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)]);
            }
        }
        Ok(())
    }
}

/// The rotation `R` maximising `tr(R S)`: `V Uᵀ` from `S = U Σ Vᵀ`, with the
/// column of `U` for the smallest singular value negated when that would be
/// a reflection (Sorkine & Alexa, section 3).
fn best_rotation(s: Matrix3<f64>) -> Matrix3<f64> {
    let svd = s.svd(true, true);
    let (mut u, v) = (svd.u.expect("requested"), svd.v_t.expect("requested").transpose());
    let r = v * u.transpose();
    if r.determinant() >= 0.0 {
        return r;
    }
    let smallest = svd.singular_values.imin();
    u.column_mut(smallest).neg_mut();
    v * u.transpose()
}

#[cfg(test)]
mod tests {
    use nalgebra::Rotation3;

    use super::*;
    use crate::shapes::icosphere;

    #[test]
    fn best_rotation_recovers_a_rotation_from_its_covariance() {
        let r = Rotation3::from_euler_angles(0.3, -1.1, 2.0).into_inner();
        let edges = [V3::new(1.0, 0.2, 0.0), V3::new(-0.3, 1.0, 0.5), V3::new(0.1, -0.4, 1.0)];
        let s: Matrix3<f64> = edges.iter().map(|e| e * (r * e).transpose()).sum();
        assert!((best_rotation(s) - r).norm() < 1e-12);
        // A reflection's covariance still yields a proper rotation.
        assert!(best_rotation(-Matrix3::identity()).determinant() > 0.0);
    }

    #[test]
    fn rigidly_moved_targets_are_reached_exactly() {
        let mesh = icosphere([0.0; 3], 0.05, 2);
        let arap = Arap::new(&mesh, ArapWeights::Cotangent);
        let r = Rotation3::from_euler_angles(0.4, 0.2, -0.7);
        let moved: Vec<V3> = arap.rest().iter().map(|p| r * p + V3::new(0.01, -0.02, 0.03)).collect();
        let mut current = arap.rest().to_vec();
        arap.deform(&mut current, &vec![1.0; moved.len()], &moved, 30).unwrap();
        let err = current.iter().zip(&moved).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        assert!(err < 1e-6, "largest error {err} m");
    }

    #[test]
    fn pulling_one_vertex_bends_the_rest_along_without_stretching() {
        let mesh = icosphere([0.0; 3], 0.05, 2);
        let arap = Arap::new(&mesh, ArapWeights::Uniform);
        let mut weights = vec![0.0; mesh.positions.len()];
        let mut targets = arap.rest().to_vec();
        // Hold vertex 2 and pull the opposite vertex 1 outwards by 1 cm.
        weights[1] = 100.0;
        weights[2] = 100.0;
        targets[1] *= 1.2;
        let mut current = arap.rest().to_vec();
        arap.deform(&mut current, &weights, &targets, 20).unwrap();
        assert!((current[1] - targets[1]).norm() < 2e-3);
        let (i, j) = (0usize, mesh.triangles[0][1] as usize);
        let before = (arap.rest()[i] - arap.rest()[j]).norm();
        assert!(((current[i] - current[j]).norm() - before).abs() / before < 0.1);
    }

    #[test]
    fn mismatched_lengths_are_an_error() {
        let mesh = icosphere([0.0; 3], 0.05, 0);
        let arap = Arap::new(&mesh, ArapWeights::Uniform);
        let mut current = arap.rest().to_vec();
        let err = arap.deform(&mut current, &[1.0; 3], arap.rest(), 1).unwrap_err();
        assert!(matches!(err, ArapError::Length { what: "target weights", expected: 12, got: 3 }));
    }
}

//! Deterministic k-means (k-means++ seeding, Lloyd iterations, best of several restarts).
//!
//! Written here rather than taken from a crate because it is 80 lines and the spectral
//! clustering needs exact reproducibility from a fixed seed, which the Rust k-means crates
//! (linfa-clustering pulls ndarray and its own RNG plumbing) make heavier than it is worth.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// k-means settings.
#[derive(Clone, Copy, Debug)]
pub struct KMeans {
    /// k; labels are in `0..clusters`.
    pub clusters: usize,
    /// Seed of the k-means++ centre draws (one generator runs through all restarts).
    pub seed: u64,
    /// Seeded runs; the lowest inertia wins (0 runs once).
    pub restarts: usize,
    /// Lloyd iterations of a run at most; it stops earlier once no label changes.
    pub max_iterations: usize,
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl KMeans {
    /// Labels in `0..clusters` for each point (row of `points`, `dims` values each), relabelled
    /// so that clusters are numbered by their first point; the restart with the lowest inertia
    /// wins.
    pub fn fit(&self, points: &[f64], dims: usize) -> Vec<u32> {
        let n = points.len() / dims;
        let row = |i: usize| &points[i * dims..(i + 1) * dims];
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut best: Option<(f64, Vec<u32>)> = None;
        for _ in 0..self.restarts.max(1) {
            // k-means++ seeding: each next centre drawn with probability ∝ squared distance.
            let mut centres: Vec<f64> = row(rng.random_range(0..n)).to_vec();
            let mut d2: Vec<f64> = (0..n).map(|i| dist2(row(i), &centres[..dims])).collect();
            while centres.len() / dims < self.clusters {
                let total: f64 = d2.iter().sum();
                let pick = if total > 0.0 {
                    let mut r = rng.random::<f64>() * total;
                    d2.iter()
                        .position(|&d| {
                            r -= d;
                            r <= 0.0
                        })
                        .unwrap_or(n - 1)
                } else {
                    rng.random_range(0..n)
                };
                let c = row(pick).to_vec();
                for i in 0..n {
                    d2[i] = d2[i].min(dist2(row(i), &c));
                }
                centres.extend(c);
            }
            let mut labels = vec![0u32; n];
            for _ in 0..self.max_iterations {
                let mut changed = false;
                for (i, label) in labels.iter_mut().enumerate() {
                    let nearest = (0..self.clusters)
                        .min_by(|&a, &b| {
                            dist2(row(i), &centres[a * dims..(a + 1) * dims]).total_cmp(&dist2(row(i), &centres[b * dims..(b + 1) * dims]))
                        })
                        .unwrap_or(0) as u32;
                    changed |= nearest != *label;
                    *label = nearest;
                }
                let mut sums = vec![0.0; self.clusters * dims];
                let mut counts = vec![0usize; self.clusters];
                for (i, &l) in labels.iter().enumerate() {
                    counts[l as usize] += 1;
                    for (s, x) in sums[l as usize * dims..].iter_mut().zip(row(i)) {
                        *s += x;
                    }
                }
                for c in 0..self.clusters {
                    // An emptied cluster keeps its old centre.
                    if counts[c] > 0 {
                        for d in 0..dims {
                            centres[c * dims + d] = sums[c * dims + d] / counts[c] as f64;
                        }
                    }
                }
                if !changed {
                    break;
                }
            }
            let inertia: f64 = labels.iter().enumerate().map(|(i, &l)| dist2(row(i), &centres[l as usize * dims..(l as usize + 1) * dims])).sum();
            if best.as_ref().is_none_or(|(b, _)| inertia < *b) {
                best = Some((inertia, labels));
            }
        }
        let labels = best.map(|(_, l)| l).unwrap_or_default();
        // Canonical numbering: by first occurrence.
        let mut map = vec![u32::MAX; self.clusters];
        let mut next = 0;
        labels
            .iter()
            .map(|&l| {
                if map[l as usize] == u32::MAX {
                    map[l as usize] = next;
                    next += 1;
                }
                map[l as usize]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_well_separated_blobs_deterministically() {
        let mut points = Vec::new();
        for (cx, cy) in [(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)] {
            for k in 0..20 {
                let t = k as f64 * 0.3;
                points.extend([cx + t.cos() * 0.5, cy + t.sin() * 0.5]);
            }
        }
        let km = KMeans { clusters: 3, seed: 7, restarts: 4, max_iterations: 100 };
        let labels = km.fit(&points, 2);
        let expected: Vec<u32> = (0..60).map(|i| i / 20).collect();
        assert_eq!(labels, expected);
        assert_eq!(km.fit(&points, 2), labels);
    }
}

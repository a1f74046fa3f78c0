//! Rigid separation of grossly overlapping meshes, before [`crate::refine()`]
//! deforms them.
//!
//! Local refinement pushes each penetrating vertex to the nearest way out.
//! When two meshes share much of their volume (two predictions of one hand a
//! centimetre apart share 427 cm³), the nearest ways out of neighbouring
//! vertices point through opposite sides, the pushes fight, and ARAP mangles
//! both hands without separating them. A translation costs no shape, so a
//! pair sharing more than [`SeparationConfig::gross_overlap_cm3`] is first
//! moved apart by the shortest translation that leaves at most
//! [`SeparationConfig::residual_fraction`] of the shared volume; what is left
//! is a contact like any other, for the local refinement.
//!
//! # The search
//!
//! `V(t)`, the volume shared when `b` moves by `t` relative to `a`, is a count
//! of voxels ([`Occupancy`]: each solid voxelised once, a trial translation
//! rounded to whole voxels, so no rays are cast per trial). Along a unit
//! direction `d`, the distance is the smallest `s` with `V(s·d)` at most the
//! target, by bisection between 0 and the distance at which the meshes'
//! extents along `d` stop overlapping (where `V` is 0). That assumes `V`
//! falls as `s` grows, as it does for convex solids and nearly so for hands;
//! under the same assumption a direction whose `V` at the best distance so
//! far is above the target cannot beat it, which one count tells.
//!
//! Directions tried: the line between the two solids' centroids, the
//! principal axes of the shared region (both ways),
//! [`SeparationConfig::directions`] spread over the sphere, and then tilts of
//! the best by halving angles while that shortens the distance.
//!
//! Each mesh of a pair moves half the translation, the two in opposite
//! directions: neither prediction is trusted more, and the pair's midpoint
//! stays where the network put it. With more than two meshes the pairs are
//! taken in order, each seeing the moves before it.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use crate::inside::orthonormal_basis;
use crate::penetration::{solids, CollisionError};
use crate::volume::{intersection_volume, Occupancy};
use crate::{Solid, TriMesh};

type V3 = Vector3<f64>;

/// When and how [`separate`] moves meshes apart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SeparationConfig {
    /// Shared volume (cm³) above which a pair is moved apart rigidly. Contacts
    /// stay well below it: two flat hands pushed 6 mm into each other palm to
    /// palm share 0.3 cm³, two 3 cm spheres 1 cm into each other 4.4 cm³.
    pub gross_overlap_cm3: f64,
    /// Fraction of the shared volume the translation may leave, for the local
    /// refinement: on two right hands 1 cm apart, 0.5 % is gone in 8 of its
    /// iterations with vertices moved 4 mm, 2 % takes 28 and 9 mm.
    pub residual_fraction: f64,
    /// Side (m) of the voxels the shared volume is counted on.
    pub voxel_size: f64,
    /// Directions spread evenly over the sphere.
    pub directions: usize,
}

impl Default for SeparationConfig {
    fn default() -> Self {
        Self { gross_overlap_cm3: 20.0, residual_fraction: 0.005, voxel_size: 0.002, directions: 128 }
    }
}

/// One pair of meshes moved apart.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Separation {
    /// Index of the first mesh of the pair, in input order.
    pub a: usize,
    /// Index of the second mesh; always greater than `a`.
    pub b: usize,
    /// Volume (cm³) the pair shared before.
    pub shared_cm3: f64,
    /// Volume (cm³) left shared after the translation, as the search counted it.
    pub residual_cm3: f64,
    /// Translation (m) of `b` relative to `a`; `a` moved by −½ of it, `b` by +½.
    pub translation: [f64; 3],
}

/// Moves every pair of `meshes` that shares more than
/// [`SeparationConfig::gross_overlap_cm3`] apart (module docs). Returns the
/// pairs moved and each mesh's total translation (m).
pub fn separate(meshes: &mut [TriMesh], config: &SeparationConfig) -> Result<(Vec<Separation>, Vec<V3>), CollisionError> {
    let mut moved = vec![V3::zeros(); meshes.len()];
    let mut separations = Vec::new();
    if meshes.len() < 2 {
        return Ok((separations, moved));
    }
    let mut solids = solids(meshes)?;
    for a in 0..meshes.len() {
        for b in a + 1..meshes.len() {
            let shared = intersection_volume(&solids[a], &solids[b], config.voxel_size);
            if shared * 1e6 <= config.gross_overlap_cm3 {
                continue;
            }
            let (Some(oa), Some(ob)) = (Occupancy::of(&solids[a], config.voxel_size), Occupancy::of(&solids[b], config.voxel_size)) else {
                continue;
            };
            let (t, residual) =
                Search { a: &meshes[a], b: &meshes[b], oa: &oa, ob: &ob, target: config.residual_fraction * shared }.run(config.directions);
            for (m, sign) in [(a, -0.5), (b, 0.5)] {
                translate(&mut meshes[m], sign * t);
                moved[m] += sign * t;
                solids[m] = Solid::new(&meshes[m]).map_err(|source| CollisionError::Mesh { index: m, source })?;
            }
            separations.push(Separation { a, b, shared_cm3: shared * 1e6, residual_cm3: residual * 1e6, translation: t.into() });
        }
    }
    Ok((separations, moved))
}

fn translate(mesh: &mut TriMesh, t: V3) {
    for p in &mut mesh.positions {
        *p = std::array::from_fn(|k| (f64::from(p[k]) + t[k]) as f32);
    }
}

/// The shortest translation of `b` relative to `a` leaving at most `target` m³ shared.
struct Search<'a> {
    a: &'a TriMesh,
    b: &'a TriMesh,
    oa: &'a Occupancy,
    ob: &'a Occupancy,
    target: f64,
}

impl Search<'_> {
    /// The translation and the volume it leaves (m³).
    fn run(&self, directions: usize) -> (V3, f64) {
        let centroid = |o: &Occupancy| {
            let (sum, n) = o.centres().fold((V3::zeros(), 0usize), |(s, n), c| (s + c, n + 1));
            sum / n.max(1) as f64
        };
        let mut candidates = vec![centroid(self.ob) - centroid(self.oa)];
        let shared = self.oa.shared_centres(self.ob);
        let mean = shared.iter().sum::<V3>() / shared.len().max(1) as f64;
        let covariance: Matrix3<f64> = shared.iter().map(|c| (c - mean) * (c - mean).transpose()).sum();
        for axis in SymmetricEigen::new(covariance).eigenvectors.column_iter() {
            candidates.extend([axis.into_owned(), -axis.into_owned()]);
        }
        candidates.extend(fibonacci_sphere(directions));

        // (direction, distance) of the best so far; the extents' clearance always works.
        let mut best: Option<(V3, f64)> = None;
        for d in candidates.into_iter().filter_map(|d| d.try_normalize(1e-12)) {
            self.improve(d, &mut best);
        }
        let (mut d, _) = best.expect("the centroid line or the sphere gives a direction");
        // Tilt the best direction, from half the sphere's spacing down to about a degree.
        let mut angle = (4.0 * std::f64::consts::PI / directions.max(1) as f64).sqrt() / 2.0;
        for _ in 0..40 {
            if angle < 0.02 {
                break;
            }
            let (u, v) = orthonormal_basis(d);
            let tilts = [u, -u, v, -v].map(|w| (d + angle.tan() * w).normalize());
            let mut improved = false;
            for t in tilts {
                improved |= self.improve(t, &mut best);
            }
            if !improved {
                angle /= 2.0;
            }
            d = best.expect("set above").0;
        }
        let (d, s) = best.expect("set above");
        (s * d, self.volume(s * d))
    }

    /// Shared volume (m³) with `b` moved by `t`, rounded to whole voxels.
    fn volume(&self, t: V3) -> f64 {
        let h = self.oa.voxel_size();
        self.oa.shared_volume(self.ob, std::array::from_fn(|k| (t[k] / h).round() as i64))
    }

    /// Replaces `best` when `d` reaches the target in a shorter distance; says whether it did.
    fn improve(&self, d: V3, best: &mut Option<(V3, f64)>) -> bool {
        let along = |m: &TriMesh, sign: f64| m.positions.iter().map(|p| sign * d.dot(&V3::from(p.map(f64::from)))).fold(f64::MIN, f64::max);
        // Past this, every point of b is beyond every point of a along d.
        let clear = along(self.a, 1.0) + along(self.b, -1.0) + self.oa.voxel_size();
        let mut hi = match *best {
            Some((_, s)) if s < clear => {
                if self.volume(s * d) > self.target {
                    return false;
                }
                s
            }
            _ => clear,
        };
        let mut lo = 0.0;
        while hi - lo > self.oa.voxel_size() / 4.0 {
            let mid = 0.5 * (lo + hi);
            if self.volume(mid * d) <= self.target {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let better = best.is_none_or(|(_, s)| hi < s);
        if better {
            *best = Some((d, hi));
        }
        better
    }
}

/// `n` unit vectors spread evenly over the sphere (a Fibonacci lattice).
fn fibonacci_sphere(n: usize) -> impl Iterator<Item = V3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n).map(move |i| {
        let z = 1.0 - (2 * i + 1) as f64 / n as f64;
        let r = (1.0 - z * z).sqrt();
        let phi = golden * i as f64;
        V3::new(r * phi.cos(), r * phi.sin(), z)
    })
}

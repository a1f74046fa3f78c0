//! Hand–hand collision: detect interpenetration of the two posed meshes and
//! resolve it by pushing the hands apart.
//!
//! **Detection** is exact in the sense of [`handmesh::penetration`]: the hands
//! interpenetrate when a vertex of one lies inside the other's capped solid
//! (winding number ≥ 1, [`handmesh::Solid::contains`]). A cheap prefilter runs
//! first: bounding spheres of each bone's vertices (centre and radius from the
//! posed mesh, grown by [`SPHERE_MARGIN`]). Only vertices of one hand inside an
//! overlapping sphere of the other are tested, and when no spheres overlap the
//! solids are never built. Most frames stop there.
//!
//! **Resolution** moves both hands rigidly, each by half the separation, along
//! the line between the centroids of their keypoints (the hands without their
//! forearms), in opposite directions. The separation is the smallest found by
//! doubling from [`MIN_STEP`] and then bisecting to [`RESOLUTION`]; the value
//! returned is always one that was tested clear. The solids are built once,
//! for the unmoved meshes, and the query points are shifted instead, so a
//! search costs a few rounds of inside tests. Everything is a function of the
//! two meshes alone, hence deterministic per frame.

use handmesh::{Solid, TriMesh};
use nalgebra::Vector3;

/// Added to every bone sphere's radius (m), so the spheres bound the skin
/// between the vertices and the solid just inside it.
pub const SPHERE_MARGIN: f64 = 0.01;
/// First separation tried (m).
pub const MIN_STEP: f64 = 0.002;
/// Bisection stops when the bracket is this narrow (m).
pub const RESOLUTION: f64 = 0.0005;
/// Separations beyond this (m) mean something else is wrong.
pub const MAX_SEPARATION: f64 = 0.5;

type V3 = Vector3<f64>;

/// Bounding spheres of the vertices of each bone (by largest skin weight).
#[derive(Clone, Debug, PartialEq)]
pub struct BoneClusters {
    /// Cluster of each vertex.
    cluster_of: Vec<u16>,
    clusters: usize,
}

impl BoneClusters {
    /// Clusters from the dominant bone of each vertex.
    pub fn new(dominant_bone: Vec<u16>) -> Self {
        let clusters = dominant_bone.iter().map(|&b| b as usize + 1).max().unwrap_or(0);
        BoneClusters { cluster_of: dominant_bone, clusters }
    }

    /// `(centre, radius)` of every cluster for these vertices, displaced by `shift`.
    fn spheres(&self, vertices: &[[f32; 3]], shift: V3) -> Vec<(V3, f64)> {
        let mut sum = vec![(V3::zeros(), 0usize); self.clusters];
        for (p, &c) in vertices.iter().zip(&self.cluster_of) {
            sum[c as usize].0 += point(p);
            sum[c as usize].1 += 1;
        }
        let centres: Vec<V3> = sum.iter().map(|(s, n)| if *n > 0 { s / *n as f64 } else { V3::repeat(f64::NAN) }).collect();
        let mut radius = vec![0f64; self.clusters];
        for (p, &c) in vertices.iter().zip(&self.cluster_of) {
            radius[c as usize] = radius[c as usize].max((point(p) - centres[c as usize]).norm());
        }
        centres.into_iter().zip(radius).filter(|(c, _)| c.x.is_finite()).map(|(c, r)| (c + shift, r + SPHERE_MARGIN)).collect()
    }
}

fn point(p: &[f32; 3]) -> V3 {
    V3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// One hand for collision handling.
pub struct CollisionHand<'a> {
    pub vertices: &'a [[f32; 3]],
    pub triangles: &'a [[u32; 3]],
    pub clusters: &'a BoneClusters,
    pub keypoints: &'a [[f32; 3]; 21],
}

/// How a collision was resolved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolution {
    /// Displacement (m, world) of hand 0; hand 1 moves by its negative.
    pub shift: V3,
    /// Whether the unmoved meshes interpenetrated.
    pub collided: bool,
}

/// Why a collision could not be resolved.
#[derive(Debug, thiserror::Error)]
pub enum CollisionError {
    #[error("hand {hand}'s posed mesh is not a valid solid: {source}")]
    Solid { hand: usize, source: handmesh::inside::SolidError },
    #[error("the hands still interpenetrate when pushed MAX_SEPARATION (0.5 m) apart; the posed meshes are broken")]
    Unresolvable,
}

/// The pairs of spheres (one per hand) that overlap when hand 0 is moved by `shift` and hand 1 by `-shift`.
fn candidates(hands: &[CollisionHand; 2], shift: V3) -> [Vec<usize>; 2] {
    let a = hands[0].clusters.spheres(hands[0].vertices, shift);
    let b = hands[1].clusters.spheres(hands[1].vertices, -shift);
    let mut near = [vec![false; a.len()], vec![false; b.len()]];
    for (i, (ca, ra)) in a.iter().enumerate() {
        for (j, (cb, rb)) in b.iter().enumerate() {
            if (ca - cb).norm() < ra + rb {
                near[0][i] = true;
                near[1][j] = true;
            }
        }
    }
    let spheres = [a, b];
    // Vertices of hand h inside any overlapping sphere of the other hand.
    std::array::from_fn(|h| {
        let sign = if h == 0 { 1.0 } else { -1.0 };
        let other = 1 - h;
        let hits: Vec<&(V3, f64)> = spheres[other].iter().zip(&near[other]).filter(|(_, n)| **n).map(|(s, _)| s).collect();
        if hits.is_empty() {
            return Vec::new();
        }
        hands[h]
            .vertices
            .iter()
            .enumerate()
            .filter(|(_, p)| {
                let q = point(p) + shift * sign;
                hits.iter().any(|(c, r)| (q - c).norm_squared() < r * r)
            })
            .map(|(v, _)| v)
            .collect()
    })
}

/// Whether any candidate vertex of one hand, moved by its shift, lies inside the other (unmoved) solid.
fn penetrates(hands: &[CollisionHand; 2], solids: &[Solid; 2], shift: V3) -> bool {
    let cand = candidates(hands, shift);
    (0..2).any(|h| {
        let sign = if h == 0 { 1.0 } else { -1.0 };
        // Hand h moves by sign·shift and the other by −sign·shift: relative to the other, 2·sign·shift.
        cand[h].iter().any(|&v| solids[1 - h].contains(point(&hands[h].vertices[v]) + shift * (2.0 * sign)))
    })
}

/// Finds the smallest push (to [`RESOLUTION`]) that separates the hands; zero when they do not touch.
pub fn resolve(hands: &[CollisionHand; 2]) -> Result<Resolution, CollisionError> {
    let none = Resolution { shift: V3::zeros(), collided: false };
    if candidates(hands, V3::zeros()).iter().all(Vec::is_empty) {
        return Ok(none);
    }
    let solid = |h: usize| {
        Solid::new(&TriMesh::new(hands[h].vertices.to_vec(), hands[h].triangles.to_vec())).map_err(|source| CollisionError::Solid { hand: h, source })
    };
    let solids = [solid(0)?, solid(1)?];
    if !penetrates(hands, &solids, V3::zeros()) {
        return Ok(none);
    }
    let centroid = |h: usize| hands[h].keypoints.iter().map(point).sum::<V3>() / 21.0;
    // Unit direction from hand 1 to hand 0; each hand moves half the separation.
    let dir = (centroid(0) - centroid(1)).try_normalize(1e-9).unwrap_or_else(V3::x);
    let shift = |separation: f64| dir * (0.5 * separation);
    let (mut lo, mut hi) = (0.0, MIN_STEP);
    while penetrates(hands, &solids, shift(hi)) {
        lo = hi;
        hi *= 2.0;
        if hi > MAX_SEPARATION {
            return Err(CollisionError::Unresolvable);
        }
    }
    while hi - lo > RESOLUTION {
        let mid = 0.5 * (lo + hi);
        if penetrates(hands, &solids, shift(mid)) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Resolution { shift: shift(hi), collided: true })
}

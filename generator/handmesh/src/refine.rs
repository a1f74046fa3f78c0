//! Mesh refinement at inference: push penetrating vertices out while an
//! as-rigid-as-possible term keeps each mesh's shape (the paper's "Mesh
//! Refinement at Inference", extended to hand–hand interpenetration).
//!
//! # The optimiser
//!
//! Each iteration
//!
//! 1. detects every penetrating vertex of every mesh
//!    ([`Detection`]: self-penetration and each other mesh) and, for each,
//!    the surface point the collision loss pulls it to (the nearest point
//!    whose normal disagrees, see [`crate::penetration`]);
//! 2. turns the collision loss into soft targets: a penetrating vertex `p`
//!    with target `q` gets `p + f·(q + m·û − p)` (`û` the unit push direction,
//!    `f` = [`RefineConfig::push_fraction`], `m` = [`RefineConfig::margin`])
//!    with weight [`RefineConfig::collision_weight`]. Where two surfaces
//!    interpenetrate, vertices of both are pushed, so `f = ½` lets them meet
//!    halfway instead of swapping sides;
//! 3. runs [`RefineConfig::arap_rounds`] local/global ARAP rounds
//!    ([`Arap::deform`]) with those targets, the input mesh as rest shape, and
//!    every other vertex held to its input position by
//!    [`RefineConfig::anchor_weight`] (so the mesh does not drift away from
//!    the network's prediction).
//!
//! It stops when no vertex penetrates or after
//! [`RefineConfig::max_iterations`]. A vertex once pushed keeps a target
//! (where it is now, once it is out), otherwise the ARAP term would pull it
//! straight back into the collision it just left.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::arap::{Arap, ArapWeights};
use crate::metrics::{CollisionMetrics, DEFAULT_VOXEL_SIZES};
use crate::penetration::{solids, CollisionError, Detection};
use crate::TriMesh;

type V3 = Vector3<f64>;

/// How [`refine`] trades collision removal against shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineConfig {
    /// Outer iterations (detect, then deform) at most.
    pub max_iterations: usize,
    /// Local/global ARAP rounds per iteration.
    pub arap_rounds: usize,
    pub weights: ArapWeights,
    /// Weight of a penetrating vertex's target, relative to the ARAP edge
    /// weights (which are about 1).
    pub collision_weight: f64,
    /// Weight pulling every other vertex to its input position.
    pub anchor_weight: f64,
    /// Fraction of the way to its target a penetrating vertex is asked to go
    /// per iteration.
    pub push_fraction: f64,
    /// How far past the surface (m) a vertex is pushed, so that it ends
    /// clearly outside rather than on the surface.
    pub margin: f64,
    /// Whether to resolve self-penetration (hand–hand is always resolved).
    pub self_collisions: bool,
    /// Voxel sizes (m) for the volumes in the report; empty for none (faster).
    pub voxel_sizes: Vec<f64>,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            arap_rounds: 2,
            weights: ArapWeights::Cotangent,
            collision_weight: 3.0,
            anchor_weight: 0.01,
            push_fraction: 0.5,
            margin: 5e-4,
            self_collisions: true,
            voxel_sizes: DEFAULT_VOXEL_SIZES.to_vec(),
        }
    }
}

/// What [`refine`] did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RefineReport {
    pub before: CollisionMetrics,
    pub after: CollisionMetrics,
    /// Deform steps taken.
    pub iterations: usize,
    /// No vertex penetrates any more.
    pub converged: bool,
}

/// Removes self- and mutual penetration of `meshes` in place (see the module
/// docs); returns the metrics before and after.
pub fn refine(meshes: &mut [TriMesh], config: &RefineConfig) -> Result<RefineReport, CollisionError> {
    let before = CollisionMetrics::measure(meshes, &config.voxel_sizes)?;
    let arap: Vec<Arap> = meshes.iter().map(|m| Arap::new(m, config.weights)).collect();
    let mut current: Vec<Vec<V3>> = arap.iter().map(|a| a.rest().to_vec()).collect();
    let mut handles: Vec<BTreeMap<u32, V3>> = vec![BTreeMap::new(); meshes.len()];
    let mut iterations = 0;
    let mut converged = false;
    while !converged && iterations < config.max_iterations {
        let detection = Detection::run(&solids(meshes)?, config.self_collisions);
        converged = detection.is_empty();
        if converged {
            break;
        }
        for (m, mesh) in meshes.iter_mut().enumerate() {
            let pos = &current[m];
            let pushed = detection.deepest_per_vertex(m);
            // Vertices pushed before but out now stay where they are.
            for (&v, target) in handles[m].iter_mut() {
                *target = pos[v as usize];
            }
            for p in &pushed {
                let from = pos[p.vertex as usize];
                let dir = (p.target - from).try_normalize(0.0).unwrap_or_else(V3::zeros);
                handles[m].insert(p.vertex, from + config.push_fraction * (p.target + config.margin * dir - from));
            }
            if handles[m].is_empty() {
                continue;
            }
            let mut weights = vec![config.anchor_weight; pos.len()];
            let mut targets = arap[m].rest().to_vec();
            for (&v, &t) in &handles[m] {
                weights[v as usize] = config.collision_weight;
                targets[v as usize] = t;
            }
            arap[m]
                .deform(&mut current[m], &weights, &targets, config.arap_rounds)
                .map_err(|source| CollisionError::Arap { index: m, source })?;
            for (p, q) in mesh.positions.iter_mut().zip(&current[m]) {
                *p = [q.x as f32, q.y as f32, q.z as f32];
            }
        }
        iterations += 1;
    }
    if !converged {
        converged = Detection::run(&solids(meshes)?, config.self_collisions).is_empty();
    }
    let after = CollisionMetrics::measure(meshes, &config.voxel_sizes)?;
    Ok(RefineReport { before, after, iterations, converged })
}

//! Mesh refinement at inference: push penetrating vertices out while an
//! as-rigid-as-possible term keeps each mesh's shape (the paper's "Mesh
//! Refinement at Inference", extended to hand–hand interpenetration).
//!
//! # Gross overlaps first, rigidly
//!
//! Pushing vertices out works for contacts, where the way out is short and
//! neighbouring vertices agree on it. Two meshes that share much of their
//! volume (two right hands 1 cm apart share 427 cm³) have no short way out:
//! the pushes fight, and the run ends with both hands mangled (12 % mean edge
//! change, vertices moved 75 mm) and still penetrating. So a pair sharing
//! more than [`SeparationConfig::gross_overlap_cm3`] is first moved apart by
//! the shortest translation that leaves a small part of that volume
//! ([`crate::separate`]); the optimiser below then starts from the moved
//! meshes, which are its rest shapes and anchors.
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
//!    `m` = [`RefineConfig::margin`]) with weight
//!    [`RefineConfig::collision_weight`]. Where two surfaces interpenetrate,
//!    vertices of both are pushed, so `f` is [`RefineConfig::push_fraction`]
//!    = ½, letting them meet halfway instead of swapping sides;
//! 3. runs [`RefineConfig::arap_rounds`] local/global ARAP rounds
//!    ([`Arap::deform`]) with those targets, the input mesh as rest shape, and
//!    every other vertex held to its input position by
//!    [`RefineConfig::anchor_weight`] (so the mesh does not drift away from
//!    the network's prediction).
//!
//! A vertex once pushed keeps a target with the same weight, otherwise the
//! ARAP term would pull it straight back into the collision it just left;
//! while it is out, that target follows it.
//!
//! # Stubborn vertices
//!
//! The ARAP term pulls every push back part of the way: on the real hand a
//! vertex achieves a tenth to a third of what it is asked. A vertex that is
//! still in after [`RefineConfig::stubborn_after`] pushes in a row (a
//! fingertip pressed into the palm by the joint's rest shape, rather than a
//! clean overlap, which goes in a few pushes) is treated differently from
//! then on:
//!
//! * each further push in a row asks for more, `f = ½·(1 + g·k)` after `k`
//!   extra pushes (`g` = [`RefineConfig::push_growth`]), up to
//!   [`RefineConfig::max_push_fraction`];
//! * its target is a ratchet: once out, the target follows the vertex when
//!   it moves on in the direction it was last pushed, and stays put when it
//!   is dragged back. Following it both ways lets the rest shape creep a
//!   contact back in by the part of each step that ARAP undoes; the posed
//!   hand then settles into a cycle with dozens of vertices always a few
//!   tenths of a millimetre in.
//!
//! Both cost shape (a vertex asked past its target, or held where a
//! neighbour pushed it, strains the edges around it), which is why they wait
//! for the vertices that need them.
//!
//! It stops when no vertex penetrates or after
//! [`RefineConfig::max_iterations`]. The pushes need not settle (a contact
//! can cycle through a few states), so an unconverged run returns the
//! iterate with the smallest maximum penetration depth, not the last one.
//!
//! # Bounded distortion
//!
//! A hand that is still a hand but touches the other is a better answer
//! than one pushed apart into another shape. The iterate returned is the
//! least penetrating one whose every mesh keeps its mean edge-length change
//! within [`RefineConfig::max_mean_edge_change`] and every vertex within
//! [`RefineConfig::max_displacement`] of its rigidly moved input (the input
//! itself always qualifies); [`RefineReport::bounded`] says when the bound
//! decided it.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::arap::{Arap, ArapWeights};
use crate::metrics::{CollisionMetrics, Distortion, EdgeLengths, DEFAULT_VOXEL_SIZES};
use crate::penetration::{solids, CollisionError, Detection};
use crate::separate::{separate, Separation, SeparationConfig};
use crate::TriMesh;

type V3 = Vector3<f64>;

/// How [`refine`] trades collision removal against shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineConfig {
    /// Outer iterations (detect, then deform) at most.
    pub max_iterations: usize,
    /// Local/global ARAP rounds per iteration.
    pub arap_rounds: usize,
    /// Edge weights of the ARAP energy that keeps each mesh's shape.
    pub weights: ArapWeights,
    /// Weight of a penetrating vertex's target, relative to the ARAP edge
    /// weights (which are about 1).
    pub collision_weight: f64,
    /// Weight pulling every other vertex to its input position.
    pub anchor_weight: f64,
    /// Fraction of the way to its target a penetrating vertex is asked to go
    /// on its first push.
    pub push_fraction: f64,
    /// Pushes in a row after which a vertex counts as stubborn: its push
    /// grows and its target becomes a ratchet (see the module docs).
    pub stubborn_after: u32,
    /// How much the fraction grows, relative to `push_fraction`, with each
    /// further push in a row of a stubborn vertex.
    pub push_growth: f64,
    /// Largest fraction a vertex is asked for; above 1 it is asked past its
    /// target, which ARAP's pull-back takes back.
    pub max_push_fraction: f64,
    /// How far past the surface (m) a vertex is pushed, so that it ends
    /// clearly outside rather than on the surface.
    pub margin: f64,
    /// Whether to resolve self-penetration (hand–hand is always resolved).
    pub self_collisions: bool,
    /// Voxel sizes (m) for the volumes in the report; empty for none (faster).
    pub voxel_sizes: Vec<f64>,
    /// When grossly overlapping meshes are first moved apart rigidly.
    pub separation: SeparationConfig,
    /// Largest mean relative edge-length change of any mesh in the iterate returned.
    pub max_mean_edge_change: f64,
    /// Largest distance (m) a vertex of the iterate returned may have moved,
    /// beyond its mesh's rigid translation.
    pub max_displacement: f64,
    /// Iterates in a row over the distortion bound after which refinement
    /// stops: pushed vertices keep their targets, so a mesh strained past the
    /// bound does not come back within it.
    pub bound_patience: usize,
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
            stubborn_after: 6,
            push_growth: 0.5,
            max_push_fraction: 2.0,
            margin: 5e-4,
            self_collisions: true,
            voxel_sizes: DEFAULT_VOXEL_SIZES.to_vec(),
            separation: SeparationConfig::default(),
            max_mean_edge_change: 0.02,
            max_displacement: 0.015,
            bound_patience: 10,
        }
    }
}

/// What [`refine`] did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RefineReport {
    /// Metrics of the meshes as given, before the rigid separation.
    pub before: CollisionMetrics,
    /// Metrics of the meshes as returned.
    pub after: CollisionMetrics,
    /// Deform steps taken.
    pub iterations: usize,
    /// No vertex penetrates any more.
    pub converged: bool,
    /// The pairs moved apart rigidly before the local refinement.
    pub separations: Vec<Separation>,
    /// Per mesh, its rigid translation (m).
    pub translations: Vec<[f64; 3]>,
    /// Per mesh, the shape change of the iterate returned against the rigidly moved input.
    pub distortion: Vec<Distortion>,
    /// The distortion bound decided the result: it turned away an iterate
    /// that penetrated less than the one returned, or ended the run.
    pub bounded: bool,
}

/// A penetrating vertex's soft target and how it got there.
#[derive(Clone, Copy, Debug)]
struct Handle {
    target: V3,
    /// Unit direction of the vertex's last push.
    push: V3,
    /// Pushes in a row (0 once the vertex is out).
    streak: u32,
    /// Pushed more than [`RefineConfig::stubborn_after`] times in a row at
    /// some point: its target is a ratchet from then on.
    stubborn: bool,
}

/// Removes self- and mutual penetration of `meshes` in place (see the module
/// docs); returns the metrics before and after.
pub fn refine(meshes: &mut [TriMesh], config: &RefineConfig) -> Result<RefineReport, CollisionError> {
    let before = CollisionMetrics::measure(meshes, &config.voxel_sizes)?;
    let (separations, translations) = separate(meshes, &config.separation)?;
    let moved: Vec<Vec<[f32; 3]>> = meshes.iter().map(|m| m.positions.clone()).collect();
    let edges: Vec<EdgeLengths> = meshes.iter().map(EdgeLengths::new).collect();
    let arap: Vec<Arap> = meshes.iter().map(|m| Arap::new(m, config.weights)).collect();
    let mut current: Vec<Vec<V3>> = arap.iter().map(|a| a.rest().to_vec()).collect();
    let mut handles: Vec<BTreeMap<u32, Handle>> = vec![BTreeMap::new(); meshes.len()];
    // The least penetrating iterate within the distortion bound so far.
    let mut best: Option<Iterate> = None;
    // The smallest maximum depth (m) of an iterate the bound turned away.
    let mut refused = f64::INFINITY;
    // Iterates in a row over the bound.
    let mut over_bound = 0;
    let mut iterations = 0;
    loop {
        let detection = Detection::run(&solids(meshes)?, config.self_collisions);
        let depth = (0..meshes.len()).flat_map(|m| detection.deepest_per_vertex(m)).map(|p| p.depth).fold(0.0, f64::max);
        let distortion: Vec<Distortion> = (0..meshes.len()).map(|m| Distortion::between(&edges[m], &moved[m], &meshes[m].positions)).collect();
        let within = iterations == 0 || distortion.iter().all(|d| config.allows(d));
        over_bound = if within { 0 } else { over_bound + 1 };
        if best.as_ref().is_none_or(|b| depth < b.depth) {
            if within {
                best = Some(Iterate { depth, clean: detection.is_empty(), positions: current.clone(), distortion });
            } else {
                refused = refused.min(depth);
            }
        }
        if detection.is_empty() || iterations == config.max_iterations || over_bound > config.bound_patience {
            break;
        }
        for (m, pos) in current.iter_mut().enumerate() {
            let pushed = detection.deepest_per_vertex(m);
            for (&v, h) in handles[m].iter_mut() {
                if !h.stubborn || (pos[v as usize] - h.target).dot(&h.push) > 0.0 {
                    h.target = pos[v as usize];
                }
                if pushed.binary_search_by_key(&v, |p| p.vertex).is_err() {
                    h.streak = 0;
                }
            }
            for p in &pushed {
                let from = pos[p.vertex as usize];
                let push = (p.target - from).try_normalize(0.0).unwrap_or_else(V3::zeros);
                let old = handles[m].get(&p.vertex);
                let streak = old.map_or(0, |h| h.streak) + 1;
                let stubborn = old.is_some_and(|h| h.stubborn) || streak > config.stubborn_after;
                let extra = streak.saturating_sub(config.stubborn_after + 1);
                let f = (config.push_fraction * (1.0 + config.push_growth * f64::from(extra))).min(config.max_push_fraction);
                let target = from + f * (p.target + config.margin * push - from);
                handles[m].insert(p.vertex, Handle { target, push, streak, stubborn });
            }
            if handles[m].is_empty() {
                continue;
            }
            let mut weights = vec![config.anchor_weight; pos.len()];
            let mut targets = arap[m].rest().to_vec();
            for (&v, h) in &handles[m] {
                weights[v as usize] = config.collision_weight;
                targets[v as usize] = h.target;
            }
            arap[m].deform(pos, &weights, &targets, config.arap_rounds).map_err(|source| CollisionError::Arap { index: m, source })?;
            write_positions(&mut meshes[m], pos);
        }
        iterations += 1;
    }
    let best = best.expect("the first iterate is always kept");
    for (mesh, pos) in meshes.iter_mut().zip(&best.positions) {
        write_positions(mesh, pos);
    }
    let after = CollisionMetrics::measure(meshes, &config.voxel_sizes)?;
    Ok(RefineReport {
        before,
        after,
        iterations,
        converged: best.clean,
        separations,
        translations: translations.iter().map(|&t| t.into()).collect(),
        distortion: best.distortion,
        bounded: refused < best.depth || over_bound > config.bound_patience,
    })
}

impl RefineConfig {
    /// Whether `d` is within the distortion bound.
    pub fn allows(&self, d: &Distortion) -> bool {
        d.mean_edge_change <= self.max_mean_edge_change && d.max_displacement_mm <= 1e3 * self.max_displacement
    }
}

/// One iterate of [`refine`], as kept to be returned.
struct Iterate {
    /// Largest penetration depth (m).
    depth: f64,
    /// No vertex penetrates.
    clean: bool,
    positions: Vec<Vec<V3>>,
    distortion: Vec<Distortion>,
}

fn write_positions(mesh: &mut TriMesh, positions: &[V3]) {
    for (p, q) in mesh.positions.iter_mut().zip(positions) {
        *p = [q.x as f32, q.y as f32, q.z as f32];
    }
}

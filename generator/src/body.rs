//! The body beyond the labelled hands: each arm from the forearm's cut to the shoulder, and
//! the torso between the shoulders ([`Torso`]).
//!
//! A hand mesh ends below the elbow in an open cut, which in the images would end the arm in
//! mid-air. For each hand the renderer also draws an [`ArmMesh`]: a tube that starts at
//! exactly the cut's posed vertices (so there is neither gap nor step), runs on along the
//! forearm's axis to the elbow, bends there on a circular arc and follows the upper arm to
//! just short of the shoulder of [`crate::motion::arm`], where a dome closes it inside the
//! torso's stub of that arm. Hand and tube together are a closed surface. Neither the tube nor
//! the torso is labelled (they are not in `verts.npy`): they have mask values of their own,
//! and they hide hand vertices and joints in the visibility labels where they lie in front of
//! them.
//!
//! Like the hands, they are pure functions of the frame: of the posed hands (the cut, the
//! wrist and elbow joints) and the shoulders.
//!
//! The tube's cross-section starts as the cut's own outline and turns round along the
//! forearm; its girth grows toward the shoulder in multiples of the cut's
//! ([`ELBOW_GIRTH`] …), which keeps a thin or thick hand's arm in proportion. At a tightly
//! bent elbow the arc's radius is smaller than the arm's, so the inner side of each ring
//! in the bend is drawn in to [`INNER_LIMIT`] of the arc's radius (the flesh of forearm and
//! biceps pressed together) instead of folding through the centre of the arc.

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};

use crate::assets::skinning::PosedHand;
use crate::assets::{torso, HandAsset, HandSide};
use crate::motion::arm::{SHOULDER, UPPER_ARM};

type V3 = Vector3<f64>;

/// Rings after the cut along the rest of the forearm, through the elbow's bend, along the
/// upper arm, and in the dome over the shoulder (then one pole vertex).
const FOREARM_RINGS: usize = 4;
const BEND_RINGS: usize = 8;
const UPPER_ARM_RINGS: usize = 8;
const DOME_RINGS: usize = 3;
const RINGS: usize = 1 + FOREARM_RINGS + BEND_RINGS + UPPER_ARM_RINGS + DOME_RINGS;

/// The arm's radius at the elbow, at the start of the upper arm and at the shoulder, as
/// multiples of the cut's mean radius: chosen by eye against typical adult girths (the
/// forearm widest just below the elbow, the upper arm a little wider, the deltoid wider
/// still), not measured.
pub const ELBOW_GIRTH: f64 = 1.1;
/// See [`ELBOW_GIRTH`].
pub const UPPER_ARM_GIRTH: f64 = 1.15;
/// See [`ELBOW_GIRTH`].
pub const SHOULDER_GIRTH: f64 = 1.3;
/// How far (m) before and after the elbow the tube bends, at most (half of the forearm's
/// rest beyond the cut or of the upper arm, where that is shorter).
const BEND_REACH: f64 = 0.07;
/// How near to the centre of the elbow's arc (as a share of its radius) the inner side of a
/// ring in the bend may come.
pub const INNER_LIMIT: f64 = 0.85;

/// How far (m) short of the shoulder joint the tube ends: inside the torso's stub of the arm,
/// so that its dome never shows through the top of the shoulder (the joint lies about as
/// deep under the deltoid's skin as the dome is high).
pub const SHOULDER_INSET: f64 = 0.02;

/// How far from the forearm's axis, in multiples of the cut's mean radius, the upper arm is
/// kept where it lies alongside the labelled forearm (the forearm is at most as wide as at
/// its cut, with a margin).
pub const FOREARM_CLEARANCE: f64 = 1.15;

/// The render-only continuation of one hand's forearm to its shoulder: topology and rest
/// geometry, with [`ArmMesh::posed`] giving its vertices in a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmMesh {
    /// The hand's vertices on the cut, in the order its triangles walk the cut: the tube's
    /// first ring, one column each.
    cut: Vec<u32>,
    /// Per cut vertex, its neighbours on the hand off the cut: where the hand's surface runs
    /// into the cut from, which the tube's first rings continue (so that the two meshes'
    /// smooth normals agree at the cut and no shading edge marks it).
    inner: Vec<Vec<u32>>,
    /// The bones whose heads are the elbow and the wrist.
    elbow_bone: usize,
    wrist_bone: usize,
    /// Ring `k`, column `i` is vertex `k · columns + i`; the pole is the last vertex.
    triangles: Vec<[u32; 3]>,
    /// The tube of the rest pose with the arm straight, in the asset's model space (m).
    rest: Vec<[f32; 3]>,
    /// Per vertex, the rest distance (m) from the cut along the arm.
    from_cut: Vec<f32>,
}

impl ArmMesh {
    /// The tube of `asset`'s forearm, or `None` when the asset has no forearm (`forearm` and
    /// `wrist` joints) or no open cut beyond its wrist to continue (a closed or capped mesh).
    /// Of several boundary loops it continues the one farthest along the forearm.
    pub fn new(asset: &HandAsset) -> Option<ArmMesh> {
        let elbow_bone = asset.joints.bone("forearm")?;
        let wrist_bone = asset.joints.bone("wrist")?;
        let (elbow, wrist) = (asset.skeleton.bones[elbow_bone].head, asset.skeleton.bones[wrist_bone].head);
        let axis = (elbow - wrist).normalize();
        let point = |v: &u32| V3::from(asset.mesh.positions[*v as usize].map(f64::from));
        let along = |ring: &[u32]| ring.iter().map(|v| (point(v) - wrist).dot(&axis)).sum::<f64>() / ring.len() as f64;
        let topology = handmesh::Topology::new(&asset.mesh);
        let cut =
            topology.boundary_loops().into_iter().filter(|ring| ring.len() >= 3 && along(ring) > 0.0).max_by(|a, b| along(a).total_cmp(&along(b)))?;
        let neighbours = topology.neighbours();
        let inner: Vec<Vec<u32>> = cut.iter().map(|&v| neighbours[v as usize].iter().copied().filter(|w| !cut.contains(w)).collect()).collect();
        let columns = cut.len() as u32;
        let mut triangles = Vec::with_capacity(2 * RINGS * cut.len());
        // The hand's triangles walk the cut from column i to i + 1, so the tube's walk it back.
        for k in 0..RINGS as u32 - 1 {
            for i in 0..columns {
                let j = (i + 1) % columns;
                let (a, b, c, d) = (k * columns + i, k * columns + j, (k + 1) * columns + i, (k + 1) * columns + j);
                triangles.push([b, a, c]);
                triangles.push([c, d, b]);
            }
        }
        let pole = RINGS as u32 * columns;
        let last = (RINGS as u32 - 1) * columns;
        triangles.extend((0..columns).map(|i| [last + (i + 1) % columns, last + i, pole]));

        let rest = tube_on(&cut, &inner, |v| point(&v), elbow, wrist, elbow + axis * UPPER_ARM);
        let start = rest.centres[0];
        let from_cut = (0..rest.points.len()).map(|v| (rest.centres[(v / cut.len()).min(RINGS)] - start).dot(&axis) as f32).collect();
        Some(ArmMesh { cut, inner, elbow_bone, wrist_bone, triangles, rest: to_f32(&rest.points), from_cut })
    }

    /// The tube's triangles, counter-clockwise seen from outside like the hand's.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The tube in the rest pose with the arm held straight, in the asset's model space: the
    /// skin's texture coordinates, continuing the hand's across the cut.
    pub fn rest_positions(&self) -> &[[f32; 3]] {
        &self.rest
    }

    /// For each tube vertex, the hand vertex of the cut whose column it lies on: the tube
    /// takes that vertex's surface values (UV, skin regions) along its whole length.
    pub fn column_vertices(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.rest.len()).map(|v| self.cut[v % self.cut.len()])
    }

    /// For each tube vertex, its rest distance (m) from the cut along the arm.
    pub fn distance_from_cut(&self) -> &[f32] {
        &self.from_cut
    }

    /// The elbow joint (world, m) of `hand` posed in a frame.
    pub fn elbow(&self, hand: &PosedHand) -> V3 {
        (hand.bones[self.elbow_bone] * Point3::origin()).coords
    }

    /// The tube's vertices (world, m) for `hand` posed in a frame, with the shoulder at
    /// `shoulder`: its first ring is exactly the hand's cut.
    pub fn posed(&self, hand: &PosedHand, shoulder: &V3) -> Vec<[f32; 3]> {
        let joint = |b: usize| (hand.bones[b] * Point3::origin()).coords;
        let vertex = |v: u32| V3::from(hand.vertices[v as usize].map(f64::from));
        // The cut goes through f64 and back unchanged: the first ring is the hand's vertices.
        to_f32(&tube_on(&self.cut, &self.inner, vertex, joint(self.elbow_bone), joint(self.wrist_bone), *shoulder).points)
    }
}

/// The tube on the cut `cut` of the hand whose vertex `v` is at `vertex(v)` (world or model
/// space), continuing the hand's surface from each cut vertex's `inner` neighbours, with the
/// elbow, wrist and shoulder joints there.
fn tube_on(cut: &[u32], inner: &[Vec<u32>], vertex: impl Fn(u32) -> V3, elbow: V3, wrist: V3, shoulder: V3) -> Tube {
    let rim: Vec<V3> = cut.iter().map(|&v| vertex(v)).collect();
    let slopes = rim
        .iter()
        .zip(inner)
        .map(|(p, inner)| (p - inner.iter().map(|&w| vertex(w)).sum::<V3>() / inner.len().max(1) as f64).normalize())
        .collect::<Vec<_>>();
    tube(&rim, &slopes, elbow, wrist, shoulder)
}

/// The shoulder joint of `side` (world, m) with its arm moved by `push` (the collision push
/// moves a whole arm, [`crate::motion::SequencePlan::hands_at`]).
pub fn shoulder(side: HandSide, push: &V3) -> V3 {
    let right = V3::from(SHOULDER);
    let at = match side {
        HandSide::Right => right,
        HandSide::Left => V3::new(-right.x, right.y, right.z),
    };
    at + push
}

/// The torso between the shoulders ([`crate::assets::torso`]), in the world: its trunk stays
/// where the arm model puts the shoulders, while the head turns and moves above it; the stub
/// of each upper arm turns about its shoulder joint onto the frame's arm (blended by the
/// skin weights, as a rig's linear blend skinning does) and follows the shoulder's collision
/// push, so that it runs on into the arm tube. Like the arms, it is drawn and hides the
/// hands, but it is not labelled.
#[derive(Clone, Debug, PartialEq)]
pub struct Torso {
    /// The asset, placed: its shoulder joints on [`shoulder`]'s.
    rest: Vec<V3>,
    triangles: Vec<[u32; 3]>,
    arm_weights: Vec<[f32; 2]>,
    /// Per side (left first), the rest shoulder joint and the rest pose's unit direction to the elbow.
    joints: [V3; 2],
    arm_axes: [V3; 2],
}

impl Torso {
    /// The embedded torso where both hands continue into arms (`arms`, left first), else
    /// `None`: a torso without its arms would end in open stubs.
    pub fn between(arms: [bool; 2]) -> Option<Torso> {
        if !arms.iter().all(|&arm| arm) {
            return None;
        }
        let asset = torso::TorsoAsset::default_torso().expect("the embedded torso is valid (its unit test reads it)");
        let at = V3::new(0.0, SHOULDER[1], SHOULDER[2]);
        let point = |p: &[f32; 3]| V3::from(p.map(f64::from));
        Some(Torso {
            rest: asset.positions.iter().map(|p| point(p) + at).collect(),
            triangles: asset.triangles,
            arm_weights: asset.arm_weights,
            joints: asset.shoulders.map(|p| point(&p) + at),
            arm_axes: asset.arm_axes.map(|a| point(&a).normalize()),
        })
    }

    /// Its triangles, counter-clockwise seen from outside.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Its vertices (world, m) with the arms as the asset has them.
    pub fn rest_positions(&self) -> Vec<[f32; 3]> {
        to_f32(&self.rest)
    }

    /// Its vertices (world, m) with each arm's shoulder joint at `arms[side].0` and its elbow
    /// at `arms[side].1` (left first).
    pub fn posed(&self, arms: [(V3, V3); 2]) -> Vec<[f32; 3]> {
        // Per side: the turn of the rest upper arm onto the frame's, and where the joint goes.
        let moves: [(UnitQuaternion<f64>, V3); 2] = std::array::from_fn(|s| {
            let (shoulder, elbow) = arms[s];
            let turn = UnitQuaternion::rotation_between(&self.arm_axes[s], &(elbow - shoulder)).unwrap_or_else(UnitQuaternion::identity);
            (turn, shoulder)
        });
        let points: Vec<V3> = self
            .rest
            .iter()
            .zip(&self.arm_weights)
            .map(|(p, w)| {
                (0..2).fold(*p, |q, s| {
                    let (turn, shoulder) = &moves[s];
                    q + (shoulder + turn * (p - self.joints[s]) - p) * f64::from(w[s])
                })
            })
            .collect();
        to_f32(&points)
    }
}

/// `point` of the bend or the upper arm moved out of the labelled forearm: at a tightly bent
/// elbow the upper arm reaches back alongside the forearm, and where it would pass through
/// the forearm's skin (a cylinder of [`FOREARM_CLEARANCE`] × the cut's radius about the
/// forearm's axis, up to the cut) it is pressed flat against it instead, as the flesh of
/// the two is, so that no tube shows through the labelled hand.
fn off_the_forearm(point: V3, cut_centre: V3, f: V3, r_cut: f64) -> V3 {
    let from_cut = point - cut_centre;
    let along = from_cut.dot(&f);
    let across = from_cut - f * along;
    let distance = across.norm();
    let clear = FOREARM_CLEARANCE * r_cut;
    if along > 0.0 || distance >= clear || distance < 1e-9 {
        return point;
    }
    cut_centre + f * along + across * (clear / distance)
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn to_f32(points: &[V3]) -> Vec<[f32; 3]> {
    points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect()
}

/// A tube's vertices, ring by ring, and the centre of each ring (the pole's last).
struct Tube {
    points: Vec<V3>,
    centres: Vec<V3>,
}

/// The tube from the ring `cut` on a forearm whose joints are `elbow` and `wrist`, to
/// `shoulder`; `slopes` are the directions the hand's surface runs into each cut vertex in.
fn tube(cut: &[V3], slopes: &[V3], elbow: V3, wrist: V3, shoulder: V3) -> Tube {
    let shoulder = shoulder - (shoulder - elbow).normalize() * SHOULDER_INSET;
    let f = (elbow - wrist).normalize();
    let c0 = cut.iter().sum::<V3>() / cut.len() as f64;
    // The cut's outline: each vertex's offset along the axis and across it.
    let axial: Vec<f64> = cut.iter().map(|p| (p - c0).dot(&f)).collect();
    let across: Vec<V3> = cut.iter().zip(&axial).map(|(p, a)| p - c0 - f * *a).collect();
    let r_cut = across.iter().map(|q| q.norm()).sum::<f64>() / cut.len() as f64;

    let rest_of_forearm = (elbow - c0).dot(&f).max(0.01);
    let elbow_on_axis = c0 + f * rest_of_forearm;
    let upper = shoulder - elbow_on_axis;
    let u = upper.normalize();
    let reach = BEND_REACH.min(0.5 * rest_of_forearm).min(0.5 * upper.norm());
    let bend_start = elbow_on_axis - f * reach;
    // The bend turns f into u about `hinge` by `turn` on an arc of radius `radius` tangent to
    // both axes (a fillet); straight when the arm is.
    let turn = f.angle(&u);
    let hinge = Unit::try_new(f.cross(&u), 1e-9);
    let radius = reach / (0.5 * turn).tan();

    // Per ring: centre, rotation of the forearm's frame onto the ring's, girth (× r_cut),
    // roundness (0 the cut's outline, 1 a circle), the axial offsets kept, and in the bend
    // the direction and distance of the arc's centre.
    struct Ring {
        centre: V3,
        rotation: UnitQuaternion<f64>,
        girth: f64,
        round: f64,
        axial: f64,
        inner: Option<(V3, f64)>,
    }
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let mut rings = Vec::with_capacity(RINGS);
    rings.push(Ring { centre: c0, rotation: UnitQuaternion::identity(), girth: 1.0, round: 0.0, axial: 1.0, inner: None });
    let round_rings = (FOREARM_RINGS + BEND_RINGS) as f64;
    for j in 1..=FOREARM_RINGS {
        let t = j as f64 / FOREARM_RINGS as f64;
        let s = (rest_of_forearm - reach) * t;
        let girth = lerp(1.0, ELBOW_GIRTH, s / rest_of_forearm);
        let axial = (1.0 - j as f64 / 2.0).max(0.0);
        rings.push(Ring { centre: c0 + f * s, rotation: UnitQuaternion::identity(), girth, round: j as f64 / round_rings, axial, inner: None });
    }
    let bend_end = elbow_on_axis + u * reach;
    for j in 1..=BEND_RINGS {
        let t = j as f64 / BEND_RINGS as f64;
        let girth = lerp(ELBOW_GIRTH, UPPER_ARM_GIRTH, t);
        let round = (FOREARM_RINGS + j) as f64 / round_rings;
        let ring = match hinge {
            Some(hinge) if radius.is_finite() => {
                let rotation = UnitQuaternion::from_axis_angle(&hinge, turn * t);
                let inward = hinge.cross(&f);
                let centre_of_arc = bend_start + inward * radius;
                let centre = centre_of_arc + rotation * (bend_start - centre_of_arc);
                Ring { centre, rotation, girth, round, axial: 0.0, inner: Some((rotation * inward, radius)) }
            }
            _ => Ring { centre: bend_start.lerp(&bend_end, t), rotation: UnitQuaternion::identity(), girth, round, axial: 0.0, inner: None },
        };
        rings.push(ring);
    }
    let to_upper = UnitQuaternion::rotation_between(&f, &u).unwrap_or_else(UnitQuaternion::identity);
    for j in 1..=UPPER_ARM_RINGS {
        let t = j as f64 / UPPER_ARM_RINGS as f64;
        let centre = bend_end.lerp(&shoulder, t);
        rings.push(Ring { centre, rotation: to_upper, girth: lerp(UPPER_ARM_GIRTH, SHOULDER_GIRTH, t), round: 1.0, axial: 0.0, inner: None });
    }
    let dome = SHOULDER_GIRTH * r_cut;
    for j in 1..=DOME_RINGS {
        let angle = std::f64::consts::FRAC_PI_2 * j as f64 / (DOME_RINGS + 1) as f64;
        let centre = shoulder + u * (dome * angle.sin());
        rings.push(Ring { centre, rotation: to_upper, girth: SHOULDER_GIRTH * angle.cos(), round: 1.0, axial: 0.0, inner: None });
    }

    let mut points = Vec::with_capacity(RINGS * cut.len() + 1);
    points.extend_from_slice(cut);
    for (k, ring) in rings.iter().enumerate().skip(1) {
        // Along the forearm the rings start on the hand's own slope and turn into the tube.
        let own_slope = if k <= FOREARM_RINGS { 1.0 - smoothstep((k - 1) as f64 / (FOREARM_RINGS - 1) as f64) } else { 0.0 };
        for (((q, &a), p), slope) in across.iter().zip(&axial).zip(cut).zip(slopes) {
            let length = q.norm();
            let direction = if length > 0.0 { q / length } else { V3::zeros() };
            let radial = direction * (ring.girth * lerp(length, r_cut, ring.round));
            let mut offset = ring.rotation * (radial + f * (a * ring.axial));
            if let Some((inward, radius)) = ring.inner {
                let depth = offset.dot(&inward);
                let limit = INNER_LIMIT * radius;
                if depth > limit {
                    offset -= inward * (depth - limit);
                }
            }
            let designed = ring.centre + offset;
            let forward = slope.dot(&f);
            let point = if own_slope > 0.0 && forward > 0.3 {
                // Where the hand's surface would reach this ring's distance along the axis.
                let continued = p + slope * ((designed - p).dot(&f) / forward);
                continued.lerp(&designed, 1.0 - own_slope)
            } else {
                designed
            };
            points.push(if k > FOREARM_RINGS { off_the_forearm(point, c0, f, r_cut) } else { point });
        }
    }
    let pole = shoulder + u * dome;
    points.push(pole);
    let mut centres: Vec<V3> = rings.iter().map(|r| r.centre).collect();
    centres.push(pole);
    Tube { points, centres }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::skinning::{Pose, Shape};
    use crate::assets::HandAsset;

    fn arm(side: HandSide) -> (HandAsset, ArmMesh) {
        let asset = HandAsset::default_hand(side).unwrap();
        let arm = ArmMesh::new(&asset).expect("the default hands end in a cut");
        (asset, arm)
    }

    #[test]
    fn hand_and_arm_close_into_one_consistently_oriented_surface() {
        for side in HandSide::BOTH {
            let (asset, arm) = arm(side);
            let n = asset.mesh.positions.len() as u32;
            // Glue the tube's first ring onto the cut: one mesh, hand vertices first.
            let glued = |v: u32| if (v as usize) < arm.cut.len() { arm.cut[v as usize] } else { n + v };
            let mut directed = std::collections::BTreeMap::new();
            let all = asset.mesh.triangles.iter().copied().chain(arm.triangles().iter().map(|t| t.map(glued)));
            for t in all {
                for k in 0..3 {
                    *directed.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
                }
            }
            for (&(a, b), &count) in &directed {
                assert_eq!(count, 1, "{side:?}: edge {a}→{b} walked {count} times (orientation)");
                assert!(directed.contains_key(&(b, a)), "{side:?}: edge {a}→{b} has no twin: the surface is open there");
            }
        }
    }

    #[test]
    fn the_tube_starts_on_the_cut_reaches_the_shoulder_and_faces_out() {
        let (asset, arm) = arm(HandSide::Right);
        let posed = asset.pose(&Pose::rest(asset.skeleton.bones.len()), &Shape::default());
        let shoulder = V3::new(0.0, 0.3, 0.2) + (posed.bones[arm.elbow_bone] * Point3::origin()).coords;
        let points = arm.posed(&posed, &shoulder);
        for (i, &v) in arm.cut.iter().enumerate() {
            assert_eq!(points[i], posed.vertices[v as usize]);
        }
        let pole = V3::from(points.last().unwrap().map(f64::from));
        let dome = (pole - shoulder).norm();
        assert!(dome > 0.02 && dome < 0.08, "the dome over the shoulder is {dome} m high");
        // Every triangle's normal points away from its ring's axis point (outward), except
        // where the elbow's inner side is drawn in.
        let centre = |k: usize| {
            let ring = &points[k * arm.cut.len()..(k + 1) * arm.cut.len()];
            ring.iter().map(|p| V3::from(p.map(f64::from))).sum::<V3>() / ring.len() as f64
        };
        let p = |v: u32| V3::from(points[v as usize].map(f64::from));
        let mut outward = 0;
        let quads = &arm.triangles()[..2 * arm.cut.len() * (RINGS - 1)];
        for (t, tri) in quads.iter().enumerate() {
            let normal = (p(tri[1]) - p(tri[0])).cross(&(p(tri[2]) - p(tri[0])));
            let k = t / (2 * arm.cut.len());
            outward += usize::from(normal.dot(&(p(tri[0]) - centre(k))) > 0.0);
        }
        assert!(outward as f64 > 0.97 * quads.len() as f64, "{outward} of {} triangles face out", quads.len());
    }

    #[test]
    fn each_arm_stub_of_the_torso_turns_onto_its_arm_about_its_shoulder() {
        let torso = Torso::between([true, true]).unwrap();
        assert!(Torso::between([true, false]).is_none(), "a torso needs both arms");
        let point = |p: &[f32; 3]| V3::from(p.map(f64::from));
        // Both arms straight forward and level, the left shoulder pushed 1 cm out.
        let shoulders = [torso.joints[0] - V3::x() * 0.01, torso.joints[1]];
        let arms = std::array::from_fn(|s| (shoulders[s], shoulders[s] + V3::z() * UPPER_ARM));
        let (rest, posed) = (torso.rest_positions(), torso.posed(arms));
        let (mut caps, mut stubs, mut trunk) = (0, 0, 0);
        for (v, w) in torso.arm_weights.iter().enumerate() {
            let (before, after) = (point(&rest[v]), point(&posed[v]));
            if w == &[0.0, 0.0] {
                trunk += 1;
                assert_eq!(before, after, "vertex {v} of the trunk moved");
            }
            for s in (0..2).filter(|&s| w[s] > 0.95) {
                // Moved (nearly: 5 % left with the trunk) wholly with the arm: the same offset from the joint, along the
                // arm as far as it lay along the rest arm; exactly so at the stub's cap.
                let (from, to) = (before - torso.joints[s], after - shoulders[s]);
                let (tolerance, count) = if w[s] == 1.0 { (1e-5, &mut caps) } else { (0.01, &mut stubs) };
                *count += 1;
                assert!((from.norm() - to.norm()).abs() < tolerance, "vertex {v}: {} m from the joint, now {}", from.norm(), to.norm());
                assert!((from.dot(&torso.arm_axes[s]) - to.z).abs() < tolerance, "vertex {v} is not as far along the arm");
            }
        }
        assert!(caps == 2 && stubs > 30 && trunk > 400, "{caps} caps, {stubs} vertices of the stubs, {trunk} of the trunk");
    }

    #[test]
    fn a_bent_elbow_keeps_the_inner_side_off_the_centre_of_its_arc() {
        let (asset, arm) = arm(HandSide::Right);
        let posed = asset.pose(&Pose::rest(asset.skeleton.bones.len()), &Shape::default());
        let joint = |b: usize| (posed.bones[b] * Point3::origin()).coords;
        let (elbow, wrist) = (joint(arm.elbow_bone), joint(arm.wrist_bone));
        let f = (elbow - wrist).normalize();
        // The upper arm folded back 150° from the forearm's direction.
        let side = f.cross(&V3::x()).normalize();
        let u = UnitQuaternion::from_axis_angle(&Unit::new_normalize(side), 150f64.to_radians()) * f;
        let points = arm.posed(&posed, &(elbow + u * UPPER_ARM));
        assert!(points.iter().all(|p| p.iter().all(|x| x.is_finite())));
        // The bend's rings lie within the reach of the elbow.
        let bend = &points[(1 + FOREARM_RINGS) * arm.cut.len()..(1 + FOREARM_RINGS + BEND_RINGS) * arm.cut.len()];
        let far = bend.iter().map(|p| (V3::from(p.map(f64::from)) - elbow).norm()).fold(0.0, f64::max);
        assert!(far < 0.15, "a vertex of the bend is {far} m from the elbow");
    }
}

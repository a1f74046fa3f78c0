//! The render-only torso between the arms: baked from the same CC0 MakeHuman body as the
//! hands, embedded like them.
//!
//! The baker cuts the body's skin along four of its edge loops: round the neck at the neck
//! joint, round the waist at the height of the `spine03` joint (the top of the hips), and
//! round each upper arm [`ARM_STUB`] beyond the shoulder joint. What lies between them (chest,
//! back, shoulders and the tops of the upper arms) is triangulated (each quad along its
//! shorter diagonal) and its four holes closed by fans to their centres, each arm's sunk into
//! its stub ([`ARM_CAP_DEPTH`]). MakeHuman's skin weights say how much each vertex moves with
//! an upper arm (`upperarm01` and `upperarm02`), the rest with the trunk:
//! [`crate::body::Torso`] turns each arm's stub about its shoulder joint onto the arm of the
//! frame, so that the stub runs on into the arm tube ([`crate::body::ArmMesh`]) whatever the
//! arm's pose.
//!
//! Stored as JSON ([`TorsoAsset`]) in synthgen's world axes (x right, y down, z forward: the
//! head at rest looks along +z), in metres, with the origin midway between the two shoulder
//! joints (the `upperarm01` heads), scaled about that point so that the joints lie
//! [`SHOULDER`]`[0]` to either side of it, where the arm model puts the shoulders (MakeHuman's
//! average body has 17.0 cm: a scale of about 1.12).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use handmesh::{Topology, TriMesh};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::bake::{body_quads, ekey, QuadTopology};
use super::makehuman::MakeHumanSource;
use super::AssetError;
use crate::motion::arm::SHOULDER;

type V3 = Vector3<f64>;

/// How far beyond the shoulder joint, along the upper arm, the stub of each arm ends: the
/// first edge loop round the arm at least this far (m, of MakeHuman's body) from the joint.
/// There the arm is a little thicker than the arm tube that leaves it (about 5 cm in radius
/// against 4.3).
pub const ARM_STUB: f64 = 0.06;

/// How deep the cap of each arm's stub reaches back into the stub, as a multiple of the
/// stub's radius at its end: a cone, so that the stub ends open like a sleeve round the
/// (thinner) arm tube instead of in a lit flat ring.
pub const ARM_CAP_DEPTH: f64 = 1.0;

/// The mean radius (m) of MakeHuman's loops round the neck and round the waist, to tell them
/// from the other loops across the midline.
const NECK_RADIUS: (f64, f64) = (0.03, 0.08);
const WAIST_RADIUS: (f64, f64) = (0.08, 0.16);

/// MakeHuman's OBJ unit is the decimetre.
const OBJ_UNITS_PER_METRE: f64 = 10.0;

/// The torso as stored (see the module docs for its frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TorsoAsset {
    /// Where it comes from, and its frame, in words.
    pub source: String,
    /// The shoulder joints, left first: `(∓SHOULDER[0], 0, 0)`.
    pub shoulders: [[f32; 3]; 2],
    /// The unit direction from each shoulder joint to its elbow in MakeHuman's rest pose (the
    /// arms hang down and out), left first.
    pub arm_axes: [[f32; 3]; 2],
    /// Vertex positions (m).
    pub positions: Vec<[f32; 3]>,
    /// Triangles, counter-clockwise seen from outside; the mesh is closed.
    pub triangles: Vec<[u32; 3]>,
    /// Per vertex, how much it moves with the left and with the right upper arm; the rest of
    /// its weight stays with the trunk.
    pub arm_weights: Vec<[f32; 2]>,
}

/// The embedded torso's file, as [`bake`] and [`TorsoAsset::to_json`] write it.
pub fn default_json() -> &'static [u8] {
    include_bytes!("../../assets/hands/torso.json")
}

impl TorsoAsset {
    /// The embedded torso.
    pub fn default_torso() -> Result<TorsoAsset, AssetError> {
        let path = Path::new("<embedded torso.json>");
        let torso: TorsoAsset = serde_json::from_slice(default_json()).map_err(|e| AssetError::cause(path.display().to_string(), e))?;
        torso.check(path)?;
        Ok(torso)
    }

    /// The file's bytes: compact JSON, one line.
    pub fn to_json(&self) -> Vec<u8> {
        let mut bytes = serde_json::to_vec(self).expect("a torso serialises");
        bytes.push(b'\n');
        bytes
    }

    /// The mesh alone.
    pub fn mesh(&self) -> TriMesh {
        TriMesh::new(self.positions.clone(), self.triangles.clone())
    }

    fn check(&self, path: &Path) -> Result<(), AssetError> {
        let invalid = |problem: String| AssetError::Invalid { path: path.to_path_buf(), problem };
        let n = self.positions.len();
        if self.arm_weights.len() != n {
            return Err(invalid(format!("{} arm weights for {n} vertices", self.arm_weights.len())));
        }
        if let Some(t) = self.triangles.iter().find(|t| t.iter().any(|&v| v as usize >= n)) {
            return Err(invalid(format!("triangle {t:?} names a vertex beyond the {n}")));
        }
        Ok(())
    }
}

/// An edge loop (of the body, or a hole of the cut): its centre, the unit normal of its plane
/// (Newell's) and its mean radius.
struct Ring<'a> {
    vertices: &'a [u32],
    centre: V3,
    normal: V3,
    radius: f64,
}

impl<'a> Ring<'a> {
    fn of(vertices: &'a [u32], position: impl Fn(u32) -> V3) -> Ring<'a> {
        let points: Vec<V3> = vertices.iter().map(|&v| position(v)).collect();
        let centre = points.iter().sum::<V3>() / points.len() as f64;
        let normal = (0..points.len()).map(|k| points[k].cross(&points[(k + 1) % points.len()])).sum::<V3>().normalize();
        let radius = points.iter().map(|p| (p - centre).norm()).sum::<f64>() / points.len() as f64;
        Ring { vertices, centre, normal, radius }
    }
}

/// Cuts the torso out of the MakeHuman body and closes it (see the module docs); `attribution`
/// says where the data comes from, for the file's own record.
pub fn bake(source: &MakeHumanSource, attribution: &str) -> Result<TorsoAsset, AssetError> {
    let bad = |msg: String| AssetError::Bake(format!("the torso: {msg}"));
    let quads = body_quads(source)?;
    let topology = QuadTopology::new(&quads);
    let position = |v: u32| source.positions[v as usize];
    let joint = |name: &str| {
        let bone = source.rig.get(name).ok_or_else(|| bad(format!("rig.default.json has no bone {name}")))?;
        source.joint_position(&bone.head, None)
    };
    let shoulders = [joint("upperarm01.L")?, joint("upperarm01.R")?];
    let elbows = [joint("lowerarm01.L")?, joint("lowerarm01.R")?];
    let (neck, hips) = (joint("neck01")?, joint("spine03")?);

    // The four loops of the cut.
    let loops = topology.closed_loops();
    let rings: Vec<Ring> = loops.iter().map(|l| Ring::of(l, position)).collect();
    let nearest = |what: &str, score: &dyn Fn(&Ring) -> Option<f64>| {
        rings
            .iter()
            .filter_map(|r| score(r).map(|s| (s, r)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, r)| r)
            .ok_or_else(|| bad(format!("no edge loop of the body goes round the {what}")))
    };
    let units = |range: (f64, f64)| (range.0 * OBJ_UNITS_PER_METRE)..(range.1 * OBJ_UNITS_PER_METRE);
    let level_on_midline = |r: &Ring, radius: (f64, f64)| r.normal.y.abs() > 0.85 && r.centre.x.abs() < 0.05 && units(radius).contains(&r.radius);
    let mut cut_rings = vec![
        nearest("neck", &|r| level_on_midline(r, NECK_RADIUS).then(|| (r.centre - neck).norm()))?,
        nearest("waist", &|r| level_on_midline(r, WAIST_RADIUS).then(|| (r.centre.y - hips.y).abs()))?,
    ];
    for (shoulder, elbow) in shoulders.iter().zip(&elbows) {
        let axis = (elbow - shoulder).normalize();
        cut_rings.push(nearest("upper arm", &|r| {
            let along = (r.centre - shoulder).dot(&axis);
            let off_axis = ((r.centre - shoulder) - axis * along).norm();
            (r.normal.dot(&axis).abs() > 0.8 && off_axis < r.radius / 2.0 && along >= ARM_STUB * OBJ_UNITS_PER_METRE).then_some(along)
        })?);
    }
    let cut: BTreeSet<(u32, u32)> =
        cut_rings.iter().flat_map(|r| (0..r.vertices.len()).map(|k| ekey(r.vertices[k], r.vertices[(k + 1) % r.vertices.len()]))).collect();
    // From the face below the neck loop's first edge.
    let neck_ring = &cut_rings[0];
    let (a, b) = (neck_ring.vertices[0], neck_ring.vertices[1]);
    let height = |f: &[u32; 4]| f.iter().map(|&v| position(v).y).sum::<f64>() / 4.0;
    let seed = quads
        .iter()
        .position(|q| q.contains(&a) && q.contains(&b) && height(q) < neck_ring.centre.y)
        .expect("an edge of a loop of quads lies on a quad on either side");
    let region = topology.flood(seed, &cut);

    // World axes from MakeHuman's (x to the body's left, y up, z forward, decimetres) about the
    // midpoint of the shoulder joints, scaled to metres at the arm model's shoulders; (−x, −y, z)
    // is a half turn about z, so faces keep their winding.
    let centre = (shoulders[0] + shoulders[1]) / 2.0;
    let scale = SHOULDER[0] / (shoulders[1] - centre).norm();
    let turn = |d: V3| V3::new(-d.x, -d.y, d.z);
    let to_world = |p: V3| turn((p - centre) * scale);

    let mut used: Vec<u32> = region.iter().flat_map(|&f| quads[f]).collect();
    used.sort_unstable();
    used.dedup();
    let index: BTreeMap<u32, u32> = used.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
    let mut positions: Vec<V3> = used.iter().map(|&v| to_world(position(v))).collect();
    let mut triangles = Vec::with_capacity(2 * region.len());
    for &f in &region {
        let [a, b, c, d] = quads[f].map(|v| index[&v]);
        let diagonal = |p: u32, q: u32| (positions[p as usize] - positions[q as usize]).norm();
        triangles.extend(if diagonal(a, c) <= diagonal(b, d) { [[a, b, c], [a, c, d]] } else { [[a, b, d], [b, c, d]] });
    }

    // Each vertex's share of the upper arms' weights, left (MakeHuman's .L) first.
    let mut total: BTreeMap<u32, f64> = BTreeMap::new();
    let mut arm: [BTreeMap<u32, f64>; 2] = Default::default();
    for (bone, weights) in &source.weights {
        let side = ["upperarm01.L", "upperarm02.L", "upperarm01.R", "upperarm02.R"].iter().position(|b| b == bone).map(|k| k / 2);
        for &(v, w) in weights {
            *total.entry(v).or_default() += w;
            if let Some(side) = side {
                *arm[side].entry(v).or_default() += w;
            }
        }
    }
    let share = |side: usize, v: u32| (arm[side].get(&v).copied().unwrap_or(0.0) / total.get(&v).copied().unwrap_or(1.0)) as f32;
    let mut arm_weights: Vec<[f32; 2]> = used.iter().map(|&v| [share(0, v), share(1, v)]).collect();

    let open = TriMesh::new(to_f32(&positions), triangles.clone());
    let holes = Topology::new(&open).boundary_loops();
    if holes.len() != cut_rings.len() {
        return Err(bad(format!("the cut along {} loops leaves {} holes: a loop does not close off its part", cut_rings.len(), holes.len())));
    }
    let arm_axes: [V3; 2] = std::array::from_fn(|s| turn(elbows[s] - shoulders[s]).normalize());
    for hole in &holes {
        let rim = Ring::of(hole, |v| positions[v as usize]);
        // An arm's cap (off to its side: the left's at −x) moves with that arm and is a cone
        // into the stub, the inside of a sleeve, round the arm tube that leaves it; neck and
        // waist caps, on the midline, are flat and stay with the trunk.
        let side = (rim.centre.x.abs() > SHOULDER[0] / 2.0).then_some(usize::from(rim.centre.x > 0.0));
        let centre = match side {
            Some(s) => rim.centre - arm_axes[s] * (ARM_CAP_DEPTH * rim.radius),
            None => rim.centre,
        };
        let c = positions.len() as u32;
        positions.push(centre);
        arm_weights.push(std::array::from_fn(|s| if Some(s) == side { 1.0 } else { 0.0 }));
        // The mesh walks its boundary edge a → b; the cap walks it back.
        triangles.extend((0..hole.len()).map(|k| [hole[(k + 1) % hole.len()], hole[k], c]));
    }
    Ok(TorsoAsset {
        source: description(attribution),
        shoulders: shoulders.map(to_world).map(|p| p.map(|x| x as f32).into()),
        arm_axes: arm_axes.map(|a| a.map(|x| x as f32).into()),
        positions: to_f32(&positions),
        triangles,
        arm_weights,
    })
}

fn to_f32(points: &[V3]) -> Vec<[f32; 3]> {
    points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect()
}

/// What the baked file says of itself: where it comes from and its frame.
fn description(attribution: &str) -> String {
    format!(
        "synthgen's render-only torso (generator/src/assets/torso.rs): world axes (x right, y down, z forward), metres, origin midway \
         between the shoulder joints, which lie {} m to either side. {attribution}",
        SHOULDER[0]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_torso_is_closed_faces_out_and_spans_the_arm_models_shoulders() {
        let torso = TorsoAsset::default_torso().unwrap();
        let mesh = torso.mesh();
        assert!(Topology::new(&mesh).boundary_loops().is_empty(), "the torso has holes");
        let p = |v: u32| V3::from(mesh.positions[v as usize].map(f64::from));
        // A closed surface that faces outward encloses a positive volume (divergence theorem).
        let volume: f64 = mesh.triangles.iter().map(|t| p(t[0]).dot(&p(t[1]).cross(&p(t[2]))) / 6.0).sum();
        assert!(volume > 0.01 && volume < 0.05, "encloses {volume} m³ (a trunk from waist to neck is some 0.02)");
        let (lo, hi) = mesh.bounding_box().unwrap();
        // Below the shoulders lie the chest and the waist; above them the neck.
        assert!(lo[1] > -0.2 && hi[1] > 0.25 && hi[1] < 0.5, "from {} m above to {} m below the shoulders", -lo[1], hi[1]);
        // The stubs of the arms reach past the joints, and the cut mirrors about x = 0.
        assert!(hi[0] > SHOULDER[0] as f32 && hi[0] < 0.3, "reaches {} m to the side", hi[0]);
        assert!((lo[0] + hi[0]).abs() < 0.005, "from x = {} to {}", lo[0], hi[0]);
        // The chest is in front of the shoulder joints and the back behind them.
        assert!(hi[2] > 0.08 && lo[2] < -0.06, "from z = {} to {}", lo[2], hi[2]);
        // The shoulder joints are the arm model's; each arm hangs down and out of its own side.
        for (s, sign) in [(0, -1.0f32), (1, 1.0)] {
            assert!((torso.shoulders[s][0] - sign * SHOULDER[0] as f32).abs() < 1e-5 && torso.shoulders[s][1].abs() < 1e-5);
            assert!(torso.arm_axes[s][0] * sign > 0.3 && torso.arm_axes[s][1] > 0.3, "arm {s} hangs along {:?}", torso.arm_axes[s]);
        }
        // The stubs move with their own arm, the neck and waist with the trunk.
        for (v, w) in torso.arm_weights.iter().enumerate() {
            let x = mesh.positions[v][0];
            assert!(w[0] == 0.0 || x < 0.01, "vertex {v} at x = {x} moves with the left arm");
            assert!(w[1] == 0.0 || x > -0.01, "vertex {v} at x = {x} moves with the right arm");
            if x.abs() < 0.05 {
                assert!(w[0] < 0.05 && w[1] < 0.05, "vertex {v} near the midline moves with an arm by {w:?}");
            }
        }
    }
}

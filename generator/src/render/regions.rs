//! Regions of a hand's surface that get their own material, computed from the asset's rest
//! pose and skeleton (geometry stays in Rust; the worker only reads per-vertex values).
//!
//! Values that vary slowly over the skin (where the palm is, how red, where the nail is) are
//! weights the worker blends across triangles. Lines finer than a triangle (flexion creases,
//! the lunula's edge) are drawn by the worker from the digit coordinate
//! ([`SurfaceRegions::digit`]), which varies linearly along each bone, so that interpolating it
//! across a triangle stays exact.

use std::f64::consts::TAU;

use nalgebra::{Vector2, Vector3};

use super::protocol::{PalmLine, SurfaceRegions};
use crate::assets::{Bone, HandAsset};

/// Share of the distal phalanx, from its head, where the nail begins.
const NAIL_START: f64 = 0.4;
/// Where the lunula, the pale root of the nail, fades into the nail, in digit coordinate
/// ([`SurfaceRegions::digit`]: every distal phalanx spans 2–3): from 0.08 to 0.12 of the
/// phalanx past where the nail begins.
pub const LUNULA_FADE: [f32; 2] = [2.0 + NAIL_START as f32 + 0.08, 2.0 + NAIL_START as f32 + 0.12];
/// Half the angle around the finger's dorsal direction that the nail covers (degrees).
const NAIL_HALF_ANGLE_DEG: f64 = 50.0;

fn position(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Per vertex, the rest-pose distance (m) from the wrist joint toward the elbow (the head of
/// the bone playing the `forearm` role) along the forearm, negative on the hand; `-∞`
/// everywhere for a hand without a forearm bone.
fn arm_coordinate(asset: &HandAsset) -> Vec<f32> {
    let bone = |role: &str| asset.joints.bone(role).map(|b| asset.skeleton.bones[b].head);
    match (bone("wrist"), bone("forearm")) {
        (Some(wrist), Some(elbow)) => {
            let axis = (elbow - wrist).normalize();
            asset.mesh.positions.iter().map(|p| (position(p) - wrist).dot(&axis) as f32).collect()
        }
        _ => vec![f32::NEG_INFINITY; asset.mesh.positions.len()],
    }
}

/// Per vertex, 1 on a fingernail and 0 elsewhere: vertices skinned mostly to a distal
/// phalanx (the bones of the thumb's IP and the fingers' DIP joints, MakeHuman's `finger1-3`
/// … `finger5-3`), past `NAIL_START` of its length, within
/// `NAIL_HALF_ANGLE_DEG` of its dorsal direction. Flexion about a bone's x axis curls the
/// finger toward the palm, i.e. toward the bone's +z, so the back of the finger is −z (for
/// the mirrored left hand too, whose bone frames are the mirrored ones).
fn nail_weight(asset: &HandAsset) -> Vec<f32> {
    let distal: Vec<Option<usize>> = ["thumb_ip", "index_dip", "middle_dip", "ring_dip", "little_dip"].map(|role| asset.joints.bone(role)).into();
    let cos_limit = NAIL_HALF_ANGLE_DEG.to_radians().cos();
    asset
        .mesh
        .positions
        .iter()
        .zip(&asset.skin)
        .map(|(p, skin)| {
            let k = (0..4).max_by(|&a, &b| skin.weights[a].total_cmp(&skin.weights[b])).expect("four slots");
            let bone = usize::from(skin.bones[k]);
            if !distal.contains(&Some(bone)) {
                return 0.0;
            }
            let b = &asset.skeleton.bones[bone];
            let (axis, length) = ((b.tail - b.head).normalize(), (b.tail - b.head).norm());
            let along = (position(p) - b.head).dot(&axis);
            let radial = position(p) - b.head - axis * along;
            let dorsal = -(b.frame * Vector3::z());
            let on_back = radial.try_normalize(1e-9).is_some_and(|r| r.dot(&dorsal) > cos_limit);
            f32::from(u8::from(along > NAIL_START * length && on_back))
        })
        .collect()
}

/// What lies at one end of a bone, for the lines the skin draws there.
#[derive(Clone, Copy, PartialEq)]
enum JointKind {
    /// No crease (a carpometacarpal joint, a fingertip, the middle of the forearm).
    Plain,
    /// The wrist: a flexion crease on the palm side.
    Wrist,
    /// A finger or thumb joint: a flexion crease on the palm side, a knuckle on the back.
    Digit,
}

/// Each bone role of a hand along its digit: the digit coordinate of its head (its tail is
/// one more) and what lies at its head and tail. Every digit's distal phalanx spans 2–3, so a
/// nail is the same stretch of coordinate on all five; the fingers' metacarpals span −1–0 and
/// the thumb's first bone 0–1, the wrist bone −2–−1 and the forearm −4–−2.
fn digit_bones() -> Vec<(String, f32, JointKind, JointKind)> {
    use JointKind::{Digit, Plain, Wrist};
    let mut bones: Vec<_> = [
        ("forearm", -4.0, Plain, Plain),
        ("forearm_twist", -3.0, Plain, Wrist),
        ("wrist", -2.0, Wrist, Plain),
        ("thumb_cmc", 0.0, Plain, Digit),
        ("thumb_mcp", 1.0, Digit, Digit),
        ("thumb_ip", 2.0, Digit, Plain),
    ]
    .map(|(role, at, head, tail)| (role.to_owned(), at, head, tail))
    .into();
    for finger in ["index", "middle", "ring", "little"] {
        let bone = [("metacarpal", -1.0, Plain, Digit), ("mcp", 0.0, Digit, Digit), ("pip", 1.0, Digit, Digit), ("dip", 2.0, Digit, Plain)];
        bones.extend(bone.map(|(joint, at, head, tail)| (format!("{finger}_{joint}"), at, head, tail)));
    }
    bones
}

/// The digit coordinate given to vertices skinned to no bone of [`digit_bones`] (a rig
/// without those roles): far from every joint, so they get no lines.
const NO_DIGIT: f32 = -10.0;
/// Half-width, in digit coordinate, of the stretch around a joint where its knuckle (dorsal
/// wrinkles, redness) fades out.
const KNUCKLE_REACH: [f32; 2] = [0.1, 0.3];
/// Where fingertip redness starts and is full, in digit coordinate (the distal pad).
const FINGERTIP: [f32; 2] = [2.5, 2.9];
/// Redness of the palm relative to the knuckles and fingertips.
const PALM_FLUSH: f32 = 0.6;
/// The palm weight's ramp over the cosine between a vertex's direction from its bones and
/// their palmward direction: the palmar skin ends at the digits' sides.
const PALM_RAMP: [f32; 2] = [-0.25, 0.25];
/// Where the palmar skin ends toward the forearm, in metres of [`arm_coordinate`] (the
/// distal wrist crease lies at the wrist joint).
const PALM_END: [f32; 2] = [-0.005, 0.005];

/// Every per-vertex value the skin material reads.
pub fn surface_regions(asset: &HandAsset) -> SurfaceRegions {
    let arm = arm_coordinate(asset);
    let nail = nail_weight(asset);
    let per_bone = bone_places(asset);
    let digit: Vec<f32> = per_bone.iter().map(|p| p.map_or(NO_DIGIT, |p| p.coordinate)).collect();
    let palm = palm_weight(asset, &arm);
    let near_joint = |d: f32| 1.0 - smoothstep(KNUCKLE_REACH, (d - d.round()).abs());
    let crease = per_bone.iter().zip(&palm).map(|(p, &palm)| p.map_or(0.0, |p| palm * p.crease)).collect();
    let knuckle: Vec<f32> =
        per_bone.iter().zip(&palm).map(|(p, &palm)| p.map_or(0.0, |p| (1.0 - palm) * p.knuckle * near_joint(p.coordinate))).collect();
    let flush =
        digit.iter().zip(&palm).zip(&knuckle).map(|((&d, &palm), &knuckle)| smoothstep(FINGERTIP, d).max(knuckle).max(PALM_FLUSH * palm)).collect();
    let palm_lines = palm_lines(asset, &palm);
    SurfaceRegions { arm, nail, palm, digit, crease, flush, knuckle, palm_lines }
}

/// The palm's plane, from the rest pose's joints: the origin at the wrist joint, `along`
/// toward the middle finger's MCP joint and `across` from the index's MCP toward the little
/// finger's (radial to ulnar), so that distances in it are the same for both hands.
struct PalmFrame {
    origin: Vector3<f64>,
    along: Vector3<f64>,
    across: Vector3<f64>,
    /// The MCP joints of the index, middle, ring and little fingers, in the plane.
    mcp: [Vector2<f64>; 4],
}

impl PalmFrame {
    fn new(asset: &HandAsset) -> Option<PalmFrame> {
        let head = |role: &str| asset.joints.bone(role).map(|b| asset.skeleton.bones[b].head);
        let origin = head("wrist")?;
        let [index, middle, ring, little] = ["index_mcp", "middle_mcp", "ring_mcp", "little_mcp"].map(head);
        let (index, middle, ring, little) = (index?, middle?, ring?, little?);
        let along = (middle - origin).try_normalize(1e-9)?;
        let across = ((little - index) - along * (little - index).dot(&along)).try_normalize(1e-9)?;
        let mut frame = PalmFrame { origin, along, across, mcp: [Vector2::zeros(); 4] };
        frame.mcp = [index, middle, ring, little].map(|p| frame.in_plane(p));
        Some(frame)
    }

    fn in_plane(&self, p: Vector3<f64>) -> Vector2<f64> {
        let d = p - self.origin;
        Vector2::new(d.dot(&self.across), d.dot(&self.along))
    }

    /// The thenar, proximal and distal palmar creases. The transverse creases lie behind the
    /// MCP joints by the distances Bugbee and Botte measured on radiographs of 53 hands (Clin.
    /// Orthop. 296:122, 1993): the distal crease 6.8–10.3 mm behind the MCP joints it spans,
    /// the proximal 9.1–22.1 mm (here the range's ends, at the index and at the ring finger,
    /// so it runs obliquely). The distal crease starts at the ulnar border and ends between
    /// the index and middle fingers; the proximal starts at the radial border together with
    /// the thenar crease, which curves around the thumb's eminence to the wrist.
    fn creases(&self) -> [PalmCrease; 3] {
        let [index, middle, ring, little] = self.mcp;
        let behind = |p: Vector2<f64>, d: f64| p - Vector2::new(0.0, d);
        let radial_start = behind(index, PROXIMAL_BEHIND_MCP[0]) - Vector2::new(BORDER_BEYOND_MCP, 0.0);
        let wrist = Vector2::new(0.0, THENAR_END_PAST_WRIST);
        let chord = wrist - radial_start;
        // The thenar crease bows toward the palm's middle (+across) by THENAR_BOW of its chord.
        let bow = Vector2::new(chord.y, -chord.x) * THENAR_BOW;
        let bow = if bow.x > 0.0 { bow } else { -bow };
        [
            PalmCrease { start: radial_start, through: (radial_start + wrist) / 2.0 + bow, end: wrist },
            PalmCrease {
                start: radial_start,
                through: behind(middle, PROXIMAL_BEHIND_MCP.iter().sum::<f64>() / 2.0),
                end: behind(ring, PROXIMAL_BEHIND_MCP[1]),
            },
            PalmCrease {
                start: behind(little, DISTAL_BEHIND_MCP) + Vector2::new(BORDER_BEYOND_MCP, 0.0),
                through: behind(ring, DISTAL_BEHIND_MCP),
                end: (index + middle) / 2.0,
            },
        ]
    }
}

/// The distal palmar crease's distance behind the MCP joints (m): the middle of Bugbee and
/// Botte's 6.8–10.3 mm.
const DISTAL_BEHIND_MCP: f64 = 0.0085;
/// The proximal palmar crease's distance behind the index's and the ring finger's MCP joints
/// (m): the ends of Bugbee and Botte's 9.1–22.1 mm.
const PROXIMAL_BEHIND_MCP: [f64; 2] = [0.0091, 0.0221];
/// How far beyond the outer fingers' MCP joints (m) the palm's border lies, where the distal
/// and the proximal crease start (about half a metacarpal's spacing; by eye).
const BORDER_BEYOND_MCP: f64 = 0.012;
/// Where the thenar crease meets the wrist crease, past the wrist joint (m).
const THENAR_END_PAST_WRIST: f64 = 0.005;
/// How far the thenar crease bows from its chord, as a share of the chord (a quarter
/// circle's is 0.21; by eye).
const THENAR_BOW: f64 = 0.2;
/// The gap (m) of a crease where it does not run: beyond any [`SkinParams::palm_line_width`].
///
/// [`SkinParams::palm_line_width`]: super::protocol::SkinParams::palm_line_width
const PALM_LINE_GAP: f32 = 0.002;
/// Where each crease fades in before its start and out before its end, as shares of its arc:
/// the start lies at the palm's border, which the palm weight ends anyway.
const CREASE_START: [f32; 2] = [-0.5, -0.3];
const CREASE_END: [f32; 2] = [0.85, 1.0];

/// A palmar crease: the arc from `start` through `through` to `end` of the circle through
/// the three (a straight line where they are collinear), in [`PalmFrame`] coordinates.
struct PalmCrease {
    start: Vector2<f64>,
    through: Vector2<f64>,
    end: Vector2<f64>,
}

impl PalmCrease {
    /// The signed distance of `q` from the crease's circle, and where along the arc it lies:
    /// 0 at the start, 1 at the end, negative before the start.
    fn place(&self, q: Vector2<f64>) -> (f64, f64) {
        let Some((centre, radius)) = circle_through(self.start, self.through, self.end) else {
            let chord = self.end - self.start;
            let normal = Vector2::new(-chord.y, chord.x).normalize();
            return ((q - self.start).dot(&normal), (q - self.start).dot(&chord) / chord.norm_squared());
        };
        let angle = |p: Vector2<f64>| (p - centre).y.atan2((p - centre).x);
        let turn = |p: Vector2<f64>, sense: f64| (sense * (angle(p) - angle(self.start))).rem_euclid(TAU);
        // The sense in which the arc runs from the start through `through` to the end.
        let sense = if turn(self.through, 1.0) < turn(self.end, 1.0) { 1.0 } else { -1.0 };
        let (end, at) = (turn(self.end, sense), turn(q, sense));
        // Past the arc's end on the circle's far side, halfway round, is before its start.
        let along = if at > end + (TAU - end) / 2.0 { (at - TAU) / end } else { at / end };
        ((q - centre).norm() - radius, along)
    }
}

/// The centre and radius of the circle through `a`, `b` and `c`; `None` where they are
/// (nearly) collinear.
fn circle_through(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>) -> Option<(Vector2<f64>, f64)> {
    let (b, c) = (b - a, c - a);
    let d = 2.0 * (b.x * c.y - b.y * c.x);
    if d.abs() < 1e-12 {
        return None;
    }
    let centre = Vector2::new(c.y * b.norm_squared() - b.y * c.norm_squared(), b.x * c.norm_squared() - c.x * b.norm_squared()) / d;
    Some((a + centre, centre.norm()))
}

/// Per vertex, each palmar crease's [`PalmLine`]: its distance in the palm's plane, and a
/// gap that closes where the crease runs on palmar skin. A hand without the joints of
/// [`PalmFrame`] gets no creases.
fn palm_lines(asset: &HandAsset, palm: &[f32]) -> [PalmLine; 3] {
    let n = asset.mesh.positions.len();
    let Some(frame) = PalmFrame::new(asset) else {
        return std::array::from_fn(|_| PalmLine { distance: vec![1.0; n], gap: vec![PALM_LINE_GAP; n] });
    };
    frame.creases().map(|crease| {
        let (distance, gap) = asset
            .mesh
            .positions
            .iter()
            .zip(palm)
            .map(|(p, &palm)| {
                let (distance, along) = crease.place(frame.in_plane(position(p)));
                let reach = smoothstep(CREASE_START, along as f32) * (1.0 - smoothstep(CREASE_END, along as f32));
                (distance as f32, PALM_LINE_GAP * (1.0 - reach * palm))
            })
            .unzip();
        PalmLine { distance, gap }
    })
}

/// Where a vertex lies along its digit, blended over its skin weights.
#[derive(Clone, Copy)]
struct BonePlace {
    /// See [`SurfaceRegions::digit`].
    coordinate: f32,
    /// Share of the vertex's weight on bones whose nearer end has a flexion crease.
    crease: f32,
    /// Share of the vertex's weight on bones whose nearer end is a digit joint.
    knuckle: f32,
}

/// Per vertex, its place along the digits from its skin weights; `None` for a vertex on no
/// bone of [`digit_bones`].
fn bone_places(asset: &HandAsset) -> Vec<Option<BonePlace>> {
    let roles: Vec<Option<(usize, f32, JointKind, JointKind)>> =
        digit_bones().into_iter().map(|(role, head, at_head, at_tail)| asset.joints.bone(&role).map(|b| (b, head, at_head, at_tail))).collect();
    asset
        .mesh
        .positions
        .iter()
        .zip(&asset.skin)
        .map(|(p, skin)| {
            let (mut total, mut coordinate, mut crease, mut knuckle) = (0.0, 0.0, 0.0, 0.0);
            for (&bone, &w) in skin.bones.iter().zip(&skin.weights) {
                let Some(&(_, at_head_coordinate, at_head, at_tail)) = roles.iter().flatten().find(|r| r.0 == usize::from(bone)) else { continue };
                let b = &asset.skeleton.bones[usize::from(bone)];
                let along = share_along(b, position(p)) as f32;
                let end = if along < 0.5 { at_head } else { at_tail };
                total += w;
                coordinate += w * (at_head_coordinate + along);
                crease += w * f32::from(u8::from(end != JointKind::Plain));
                knuckle += w * f32::from(u8::from(end == JointKind::Digit));
            }
            (total > 0.0).then(|| BonePlace { coordinate: coordinate / total, crease: crease / total, knuckle: knuckle / total })
        })
        .collect()
}

/// Per vertex, 1 on the palmar skin of the hand and digits and 0 on the back: which side of
/// its bones it lies on (the direction from the nearest point of each bone's axis, against the
/// bone's +z, toward which flexion curls it, as in [`nail_weight`]), blended over its skin
/// weights and ending at the wrist. Palmar skin carries a fifth of the melanocytes of the back
/// of the hand (Yamaguchi et al., J. Cell Biol. 165:275, 2004), hence its own tone.
fn palm_weight(asset: &HandAsset, arm: &[f32]) -> Vec<f32> {
    let forearm: Vec<Option<usize>> = ["forearm", "forearm_twist"].map(|role| asset.joints.bone(role)).into();
    asset
        .mesh
        .positions
        .iter()
        .zip(&asset.skin)
        .zip(arm)
        .map(|((p, skin), &arm)| {
            let (mut total, mut facing) = (0.0, 0.0);
            for (&bone, &w) in skin.bones.iter().zip(&skin.weights) {
                if w == 0.0 || forearm.contains(&Some(usize::from(bone))) {
                    continue;
                }
                let b = &asset.skeleton.bones[usize::from(bone)];
                let nearest = b.head + (b.tail - b.head) * share_along(b, position(p));
                if let Some(out) = (position(p) - nearest).try_normalize(1e-9) {
                    total += w;
                    facing += w * out.dot(&(b.frame * Vector3::z())) as f32;
                }
            }
            let facing = if total > 0.0 { facing / total } else { -1.0 };
            smoothstep(PALM_RAMP, facing) * (1.0 - smoothstep(PALM_END, arm))
        })
        .collect()
}

/// How far along `bone` the point nearest `p` on its axis lies: 0 at the head, 1 at the tail.
fn share_along(bone: &Bone, p: Vector3<f64>) -> f64 {
    let axis = bone.tail - bone.head;
    ((p - bone.head).dot(&axis) / axis.norm_squared()).clamp(0.0, 1.0)
}

/// 0 below `edges[0]`, 1 above `edges[1]`, Hermite in between (GLSL's `smoothstep`).
fn smoothstep(edges: [f32; 2], x: f32) -> f32 {
    let t = ((x - edges[0]) / (edges[1] - edges[0])).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::skinning::{Pose, Shape};
    use crate::assets::{HandSide, Keypoint};

    #[test]
    fn every_finger_has_a_nail_on_its_back_mirrored_between_the_hands() {
        let [left, right] = [HandSide::Left, HandSide::Right].map(|s| HandAsset::default_hand(s).unwrap());
        let (l, r) = (nail_weight(&left), nail_weight(&right));
        // The left hand is the exact mirror of the right, vertex for vertex.
        assert_eq!(l, r);
        for f in 1..=5 {
            let bone = right.skeleton.index_of(&format!("finger{f}-3")).unwrap() as u16;
            let nail = (0..r.len()).filter(|&v| r[v] > 0.0 && right.skin[v].bones.contains(&bone)).count();
            assert!((5..150).contains(&nail), "finger {f}: {nail} nail vertices");
        }
        // The back of the fingers: making a fist moves the fingertips toward the palm side,
        // away from where the nails' outward normals point.
        let fist = crate::poses::default_key_poses().poses.into_iter().find(|p| p.name == "fist").unwrap();
        let curled = right.pose(&fist.pose(&right), &Shape::default());
        let rest = right.pose(&Pose::rest(right.skeleton.bones.len()), &Shape::default());
        let palmward: Vector3<f64> = [4, 8, 12, 16, 20].iter().map(|&k| position(&curled.keypoints[k]) - position(&rest.keypoints[k])).sum();
        let normals = right.mesh.vertex_normals();
        let mean: Vector3<f64> = (0..r.len()).filter(|&v| r[v] > 0.0).map(|v| normals[v]).sum();
        assert!(mean.normalize().dot(&palmward.normalize()) < -0.5, "nail normals {mean} against the fist's palmward motion {palmward}");
    }

    #[test]
    fn the_palm_faces_where_a_fist_closes_and_creases_lie_on_it() {
        let [left, right] = [HandSide::Left, HandSide::Right].map(|s| HandAsset::default_hand(s).unwrap());
        let r = surface_regions(&right);
        assert_eq!(surface_regions(&left), r, "the left hand is the right's mirror, vertex for vertex");
        let n = right.mesh.positions.len();
        for (name, values) in r.attributes() {
            assert_eq!(values.len(), n, "{name}");
        }
        // The palm: the hand's vertices whose normals face where a fist moves the fingertips.
        let fist = crate::poses::default_key_poses().poses.into_iter().find(|p| p.name == "fist").unwrap();
        let curled = right.pose(&fist.pose(&right), &Shape::default());
        let rest = right.pose(&Pose::rest(right.skeleton.bones.len()), &Shape::default());
        let palmward: Vector3<f64> = [4, 8, 12, 16, 20].iter().map(|&k| position(&curled.keypoints[k]) - position(&rest.keypoints[k])).sum();
        let normals = right.mesh.vertex_normals();
        let facing = |v: usize| normals[v].dot(&palmward.normalize());
        let on_hand: Vec<usize> = (0..n).filter(|&v| r.arm[v] < -0.02).collect();
        let palm: Vec<usize> = on_hand.iter().copied().filter(|&v| r.palm[v] > 0.9).collect();
        let back: Vec<usize> = on_hand.iter().copied().filter(|&v| r.palm[v] < 0.1).collect();
        assert!(
            palm.len() > on_hand.len() / 4 && back.len() > on_hand.len() / 4,
            "{} palm and {} back of {} hand vertices",
            palm.len(),
            back.len(),
            on_hand.len()
        );
        let mean = |set: &[usize]| set.iter().map(|&v| facing(v)).sum::<f64>() / set.len() as f64;
        // (A curling fingertip also moves toward the wrist, so neither side faces it squarely.)
        assert!(
            mean(&palm) > 0.25 && mean(&back) < -0.25,
            "palm vertices face the fist's motion by {:.2}, back vertices by {:.2}",
            mean(&palm),
            mean(&back)
        );
        assert!((0..n).filter(|&v| r.nail[v] > 0.0).all(|v| r.palm[v] < 0.5), "a nail on palmar skin");
        assert!((0..n).filter(|&v| r.arm[v] > 0.01).all(|v| r.palm[v] == 0.0), "palmar skin past the wrist");
        // The digit coordinate: a fingertip vertex at the end of its distal phalanx, each PIP
        // joint's nearest vertex at 1 (the thumb's IP joint at 2).
        for (k, expected) in [(4, 3.0), (8, 3.0), (20, 3.0), (3, 2.0), (6, 1.0), (10, 1.0), (18, 1.0)] {
            let at = match right.keypoints[k] {
                Keypoint::Vertex(v) => v as usize,
                Keypoint::BoneHead(b) => {
                    let head = right.skeleton.bones[b].head;
                    (0..n)
                        .min_by(|&a, &b| {
                            (position(&right.mesh.positions[a]) - head).norm().total_cmp(&(position(&right.mesh.positions[b]) - head).norm())
                        })
                        .unwrap()
                }
            };
            assert!((r.digit[at] - expected).abs() < 0.2, "keypoint {k}: digit coordinate {} at vertex {at}, expected about {expected}", r.digit[at]);
        }
        // Creases only on palmar skin; redness fullest at the fingertips; knuckles on the back.
        assert!((0..n).all(|v| r.crease[v] <= r.palm[v] + 1e-6 && r.knuckle[v] <= 1.0 - r.palm[v] + 1e-6));
        assert!((0..n).filter(|&v| r.digit[v] > 2.9).all(|v| r.flush[v] > 0.95), "fingertips not flushed");
        assert!((0..n).any(|v| r.crease[v] > 0.9) && (0..n).any(|v| r.knuckle[v] > 0.9));
    }

    #[test]
    fn the_palm_lines_run_where_the_measured_creases_lie() {
        let right = HandAsset::default_hand(HandSide::Right).unwrap();
        let r = surface_regions(&right);
        let frame = PalmFrame::new(&right).unwrap();
        let width = crate::render::SkinParams::default().palm_line_width;
        // Where each crease is drawn: the points of triangle edges where its distance crosses
        // 0 with the gap closed to under the line's width, in the palm's plane.
        let drawn = |line: &PalmLine| -> Vec<Vector2<f64>> {
            let mut points = Vec::new();
            for t in &right.mesh.triangles {
                for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])].map(|(a, b)| (a as usize, b as usize)) {
                    let (da, db) = (line.distance[a], line.distance[b]);
                    if da < 0.0 && db >= 0.0 {
                        let s = da / (da - db);
                        let gap = line.gap[a] + s * (line.gap[b] - line.gap[a]);
                        let p = position(&right.mesh.positions[a]) * f64::from(1.0 - s) + position(&right.mesh.positions[b]) * f64::from(s);
                        if gap < width && r.palm[a].min(r.palm[b]) > 0.5 {
                            points.push(frame.in_plane(p));
                        }
                    }
                }
            }
            points
        };
        let [thenar, proximal, distal] = r.palm_lines.each_ref().map(drawn);
        let span = |points: &[Vector2<f64>]| points.iter().flat_map(|a| points.iter().map(move |b| (a - b).norm())).fold(0.0, f64::max);
        for (name, points) in [("thenar", &thenar), ("proximal", &proximal), ("distal", &distal)] {
            assert!(span(points) > 0.025, "the {name} crease is drawn over {:.1} mm of the palm", 1e3 * span(points));
        }
        let [index, middle, ring, little] = frame.mcp;
        // The distal crease behind the ring and little fingers' MCP joints by about Bugbee
        // and Botte's distances, the proximal crease behind it, both ahead of the wrist.
        let crossing = |points: &[Vector2<f64>], across: f64| {
            points.iter().min_by(|a, b| (a.x - across).abs().total_cmp(&(b.x - across).abs())).map(|p| p.y).unwrap()
        };
        for mcp in [ring, little] {
            let behind = mcp.y - crossing(&distal, mcp.x);
            assert!((0.004..0.014).contains(&behind), "the distal crease {:.1} mm behind the MCP joint at {mcp}", 1e3 * behind);
        }
        assert!(crossing(&proximal, ring.x) < crossing(&distal, ring.x) - 0.005, "the proximal crease is not behind the distal one");
        assert!(proximal.iter().chain(&distal).all(|p| p.y > 0.0 && p.y < index.y.max(middle.y) + 0.005), "a transverse crease off the palm");
        // The thenar crease: radial of the middle finger's axis, from the index's level to the wrist.
        assert!(thenar.iter().all(|p| p.x < middle.x + 0.005), "the thenar crease crosses to the ulnar side");
        let reach = thenar.iter().map(|p| p.y);
        let (low, high) = (reach.clone().fold(f64::INFINITY, f64::min), reach.fold(f64::NEG_INFINITY, f64::max));
        assert!(low < 0.02 && high > index.y - 0.03, "the thenar crease spans {:.1}–{:.1} mm from the wrist", 1e3 * low, 1e3 * high);
    }
}

//! Key poses of the hand skeleton, in anatomical joint angles with limits.
//!
//! A [`KeyPose`] gives every bone of the hand its [`JointAngles`] (flexion,
//! abduction, twist; the type of the labels, whose docs give the signs). [`JOINT_LIMITS`] is the one place where the anatomical
//! range of each degree of freedom is written down, with its sources.
//! [`KeyPose::pose`] turns angles into the local bone rotations that
//! [`crate::assets::skinning`] poses a mesh with, for either hand. The default
//! set of 100 key poses (named everyday and grasp poses plus samples spread
//! over the joint space) is made by [`generate`] and embedded from `poses/`.

pub mod generate;

use dataset_spec::JointAngles;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::assets::skinning::Pose;
use crate::assets::{HandAsset, HandSide, BONE_NAMES};

/// Bone `bone`'s local rotation in the right hand for `angles`: `R_x(±flexion) ·
/// R_z(±abduction) · R_y(twist)`, the signs those of the rig's axes (`axis_signs`).
pub fn right_hand_rotation(bone: usize, angles: &JointAngles) -> UnitQuaternion<f64> {
    let (sx, sz) = axis_signs(bone);
    compose((sx * angles.flexion).to_radians(), (sz * angles.abduction).to_radians(), angles.twist.to_radians())
}

/// The angles of bone `bone`'s right-hand local rotation `q`: the inverse of
/// [`right_hand_rotation`] for `|abduction| < 90°` (every limit is far inside).
pub fn right_hand_angles(bone: usize, q: &UnitQuaternion<f64>) -> JointAngles {
    let (sx, sz) = axis_signs(bone);
    let (alpha, beta, gamma) = decompose(q);
    JointAngles { flexion: sx * alpha.to_degrees(), abduction: sz * beta.to_degrees(), twist: gamma.to_degrees() }
}

/// The angles `(α, β, γ)` (radians) with `q = R_x(α) · R_z(β) · R_y(γ)`, for `|β| < 90°`.
fn decompose(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    let m = q.to_rotation_matrix();
    let m = m.matrix();
    // R = Rx(α)Rz(β)Ry(γ) has R01 = −sin β, R21/R11 = tan α, R02/R00 = tan γ.
    let beta = (-m[(0, 1)]).clamp(-1.0, 1.0).asin();
    let alpha = m[(2, 1)].atan2(m[(1, 1)]);
    let gamma = m[(0, 2)].atan2(m[(0, 0)]);
    (alpha, beta, gamma)
}

/// The rotation of angles `(α, β, γ)`, the inverse of [`decompose`].
fn compose(alpha: f64, beta: f64, gamma: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), beta)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), gamma)
}

/// Range of each degree of freedom of one bone, in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// `(min, max)` flexion; negative is extension.
    pub flexion: (f64, f64),
    /// `(min, max)` abduction, with the signs of [`JointAngles::abduction`].
    pub abduction: (f64, f64),
    /// `(min, max)` twist about the bone's long axis.
    pub twist: (f64, f64),
}

impl JointLimits {
    /// `angles`, each clamped into its range.
    pub fn clamp(&self, angles: &JointAngles) -> JointAngles {
        let clamp = |v: f64, (lo, hi): (f64, f64)| v.clamp(lo, hi);
        JointAngles {
            flexion: clamp(angles.flexion, self.flexion),
            abduction: clamp(angles.abduction, self.abduction),
            twist: clamp(angles.twist, self.twist),
        }
    }
}

const fn lim(flexion: (f64, f64), abduction: (f64, f64), twist: (f64, f64)) -> JointLimits {
    JointLimits { flexion, abduction, twist }
}
const FIXED: JointLimits = lim((0.0, 0.0), (0.0, 0.0), (0.0, 0.0));
const MCP: JointLimits = lim((-25.0, 90.0), (-20.0, 20.0), (-5.0, 5.0));
const PIP: JointLimits = lim((0.0, 105.0), (0.0, 0.0), (0.0, 0.0));
const DIP: JointLimits = lim((-5.0, 80.0), (0.0, 0.0), (0.0, 0.0));

/// Anatomical range of motion per bone, in the order of [`BONE_NAMES`].
///
/// Sources: active range-of-motion norms of the American Academy of
/// Orthopaedic Surgeons (*Joint Motion: Method of Measuring and Recording*,
/// 1965) for the wrist, MCP, PIP, DIP and thumb joints; Hume et al., *Functional
/// range of motion of the joints of the hand*, J. Hand Surg. 15A (1990) for
/// the thumb MCP/IP; Cobos et al., *Efficient human hand kinematics for
/// manipulation tasks*, IROS 2008 for the abduction and thumb CMC ranges and
/// the small CMC flexion of the ring and little metacarpals. The forearm bones
/// are fixed here: the forearm's orientation is global motion.
pub const JOINT_LIMITS: [JointLimits; 22] = [
    FIXED,                                            // lowerarm01
    FIXED,                                            // lowerarm02
    lim((-70.0, 75.0), (-30.0, 20.0), (0.0, 0.0)),    // wrist: flexion/extension, radial/ulnar deviation
    lim((0.0, 3.0), (0.0, 0.0), (0.0, 0.0)),          // metacarpal1 (index)
    lim((0.0, 3.0), (0.0, 0.0), (0.0, 0.0)),          // metacarpal2 (middle)
    lim((0.0, 10.0), (0.0, 0.0), (0.0, 0.0)),         // metacarpal3 (ring): palm arching
    lim((0.0, 15.0), (0.0, 0.0), (0.0, 0.0)),         // metacarpal4 (little): palm arching
    lim((-20.0, 45.0), (-10.0, 50.0), (-20.0, 30.0)), // finger1-1: thumb CMC
    lim((-10.0, 60.0), (-5.0, 5.0), (0.0, 0.0)),      // finger1-2: thumb MCP
    lim((-20.0, 80.0), (0.0, 0.0), (0.0, 0.0)),       // finger1-3: thumb IP
    MCP,
    PIP,
    DIP, // index
    lim((-25.0, 90.0), (-15.0, 15.0), (-5.0, 5.0)),
    PIP,
    DIP, // middle
    MCP,
    PIP,
    DIP, // ring
    lim((-25.0, 90.0), (-20.0, 30.0), (-5.0, 5.0)),
    PIP,
    DIP, // little
];

/// How each anatomical angle maps onto the bone's local axes in the MakeHuman
/// rig of the right hand: `(flexion about x, abduction about z)` signs.
/// Measured on the baked rig (see the `poses` tests): positive x curls every
/// finger and the thumb toward the palm but extends the wrist; positive z
/// moves every finger toward the little finger, moves the thumb dorsally and
/// deviates the wrist radially.
fn axis_signs(bone: usize) -> (f64, f64) {
    match BONE_NAMES[bone] {
        "wrist" => (-1.0, 1.0),
        "finger1-1" | "finger1-2" | "finger1-3" => (1.0, -1.0),
        // Spread away from the middle finger: index and middle toward the thumb, ring and little toward the little finger.
        n if n.starts_with("finger2") || n.starts_with("finger3") => (1.0, -1.0),
        _ => (1.0, 1.0),
    }
}

/// One key pose: angles for every bone of the skeleton.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyPose {
    /// Identifies the pose in the set, e.g. `fist` or `sample_42`; [`KeyPoseSet::get`] looks it up.
    pub name: String,
    /// Per bone, in the order of [`BONE_NAMES`].
    pub joints: Vec<JointAngles>,
}

impl KeyPose {
    /// The rest pose (all angles zero) under a name.
    pub fn flat(name: &str) -> Self {
        Self { name: name.to_string(), joints: vec![JointAngles::default(); BONE_NAMES.len()] }
    }

    /// Local bone rotations of the right hand ([`right_hand_rotation`]).
    pub fn right_hand_rotations(&self) -> Vec<UnitQuaternion<f64>> {
        self.joints.iter().enumerate().map(|(bone, angles)| right_hand_rotation(bone, angles)).collect()
    }

    /// The pose for `asset`'s side, with the root at the identity.
    pub fn pose(&self, asset: &HandAsset) -> Pose {
        let right = Pose { rotations: self.right_hand_rotations(), root: nalgebra::Isometry3::identity() };
        match asset.side {
            HandSide::Right => right,
            HandSide::Left => right.mirrored(),
        }
    }

    /// The first degree of freedom outside [`JOINT_LIMITS`], as `(bone, dof, value)`.
    pub fn limit_violation(&self) -> Option<(&'static str, &'static str, f64)> {
        const EPS: f64 = 1e-9;
        self.joints.iter().zip(JOINT_LIMITS.iter()).zip(BONE_NAMES).find_map(|((a, l), bone)| {
            [("flexion", a.flexion, l.flexion), ("abduction", a.abduction, l.abduction), ("twist", a.twist, l.twist)]
                .into_iter()
                .find(|&(_, v, (lo, hi))| v < lo - EPS || v > hi + EPS || !v.is_finite())
                .map(|(dof, v, _)| (bone, dof, v))
        })
    }
}

/// The key poses as stored in `poses/key_poses.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyPoseSet {
    /// How the set was made, so `poses generate` can reproduce it.
    pub seed: u64,
    /// Number of poses asked for, the named ones included.
    pub count: usize,
    /// The program and version that made the set (`synthgen VERSION poses generate`).
    pub generator: String,
    /// The named poses first, then the sampled ones.
    pub poses: Vec<KeyPose>,
}

/// Why a key pose file cannot be used or a pose cannot be found in it.
#[derive(Debug, Error)]
pub enum PoseError {
    /// A key pose file is not valid JSON of a [`KeyPoseSet`], has a pose without 22 bones,
    /// or has an angle outside [`JOINT_LIMITS`].
    #[error("{path}: {problem}")]
    Invalid {
        /// The file, as given to [`KeyPoseSet::from_json`].
        path: String,
        /// What is wrong, in words.
        problem: String,
    },
    /// No pose of the set has the name asked for.
    #[error("no key pose named {name:?}{}", suggestion.as_ref().map(|s| format!("; did you mean {s:?}?")).unwrap_or_default())]
    Unknown {
        /// The name asked for.
        name: String,
        /// The set's closest name by edit distance, if the set has any pose.
        suggestion: Option<String>,
    },
}

impl KeyPoseSet {
    /// Parses and checks a key pose file: 22 bones each, every angle within its limits.
    pub fn from_json(text: &str, path: &str) -> Result<Self, PoseError> {
        let invalid = |problem: String| PoseError::Invalid { path: path.to_string(), problem };
        let set: KeyPoseSet = serde_json::from_str(text).map_err(|e| invalid(e.to_string()))?;
        for p in &set.poses {
            if p.joints.len() != BONE_NAMES.len() {
                return Err(invalid(format!("pose {:?} has {} joints, expected {}", p.name, p.joints.len(), BONE_NAMES.len())));
            }
            if let Some((bone, dof, v)) = p.limit_violation() {
                return Err(invalid(format!("pose {:?}: {bone} {dof} {v}° is outside its limits", p.name)));
            }
        }
        Ok(set)
    }

    /// The set as pretty-printed JSON with a final newline, the form of `poses/key_poses.json`.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("poses serialise") + "\n"
    }

    /// The pose named `name`, or [`PoseError::Unknown`] with the nearest name as a suggestion.
    pub fn get(&self, name: &str) -> Result<&KeyPose, PoseError> {
        self.poses.iter().find(|p| p.name == name).ok_or_else(|| PoseError::Unknown {
            name: name.to_string(),
            suggestion: self.poses.iter().map(|p| &p.name).min_by_key(|n| strsim::levenshtein(n, name)).cloned(),
        })
    }
}

/// The default key poses, embedded from `poses/key_poses.json`.
pub fn default_key_poses() -> KeyPoseSet {
    KeyPoseSet::from_json(include_str!("../../poses/key_poses.json"), "poses/key_poses.json").expect("the committed key poses are valid")
}

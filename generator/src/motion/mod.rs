//! Motion: how the two hands and the head move over a sequence.
//!
//! Everything here is a pure function of `(seed, sequence, frame)`:
//! [`SequencePlan::new`] draws a sequence's parameters (shape of each hand,
//! wrist trajectories, forearm roll, elbow swivel, how much the hands come
//! together, head motion) from counter-based streams ([`crate::random`]), and
//! [`SequencePlan::hands_at`] / [`SequencePlan::head_at`] evaluate them at a
//! frame in O(1). Nothing carries state from one frame to the next, so a frame
//! computed alone is bitwise what it is inside its sequence.
//!
//! * **Key poses** ([`keyframes`]): every `segment_frames` frames (10, as in the
//!   paper) each hand starts toward a new key pose drawn uniformly from the
//!   set; within a segment every bone is slerped between the two with
//!   smoothstep easing, then projected onto the joint limits.
//! * **Arms** ([`arm`]): the wrist follows sums of sinusoids ([`wave`]) around
//!   a rest point in front of the body, clamped to the reach of the arm and
//!   to 0.2–0.7 m from the eyes. The elbow comes from two-bone inverse
//!   kinematics from a shoulder below and beside the head, swung down and out;
//!   the forearm points from the wrist to it, so it enters the view as a
//!   person's does.
//! * **Contact**: the push that keeps the two hands apart moves each arm
//!   rigidly; it is an input of [`SequencePlan::hands_at`], planned over the
//!   whole sequence by [`crate::labels::contact`].
//! * **Head**: small smooth rotations and translations of the headset.
//!
//! # Frames
//!
//! The world frame is the head frame at rest (see [`crate::rig`]): x right,
//! y down, z forward, origin at the headset's front plate at eye height. The
//! body (shoulders, hence the hands' workspace) is fixed in it; the head moves.

pub mod arm;
pub mod keyframes;
pub mod wave;

use dataset_spec::KeyPoseBlend;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::assets::skinning::{Pose, Shape};
use crate::assets::{HandAsset, HandSide};
use crate::random::{stream, Tag};
use arm::{ArmModel, ArmPlan};
use keyframes::KeyPoseLibrary;
use wave::Wave;

/// The knobs of motion generation; part of the dataset's recorded config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// Frames per sequence (one shard each).
    pub sequence_length: u32,
    /// Frames between two key-pose draws of a hand.
    pub segment_frames: u32,
    /// Largest head rotation about each axis (degrees) around its mean.
    pub head_rotation_deg: f64,
    /// Largest head translation along each axis (m).
    pub head_translation_m: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig { sequence_length: 1000, segment_frames: 10, head_rotation_deg: 6.0, head_translation_m: 0.02 }
    }
}

/// The five shape parameters of a hand, each in [−1, 1]; negative values
/// weight the `-decr` target and positive the `-incr` target of the same name.
pub const SHAPE_PARAMETERS: [&str; 5] = ["scale", "finger_length", "finger_thickness", "palm_width", "wrist_girth"];

/// Shape parameters of a hand, in the order of [`SHAPE_PARAMETERS`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapeParams(pub [f64; 5]);

impl ShapeParams {
    /// The per-target weights of `asset` for these parameters.
    ///
    /// # Panics
    /// If the asset lacks one of the `NAME-decr`/`NAME-incr` targets; the
    /// default assets have all of them, and [`MotionError`] reports a custom asset that does not.
    pub fn to_shape(&self, asset: &HandAsset) -> Shape {
        let mut target_weights = vec![0f32; asset.shape_targets.len()];
        for (name, &v) in SHAPE_PARAMETERS.iter().zip(&self.0) {
            let target = format!("{name}-{}", if v < 0.0 { "decr" } else { "incr" });
            let i = asset.shape_targets.iter().position(|t| t.name == target).expect("asset checked by check_asset");
            target_weights[i] = v.abs() as f32;
        }
        Shape { target_weights }
    }
}

/// Why motion cannot be generated for an asset or configuration.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// A hand asset lacks the `-decr` or `-incr` target of a shape parameter ([`check_asset`]).
    #[error("{side} hand asset has no shape target `{target}`; expected NAME-decr and NAME-incr for each of {SHAPE_PARAMETERS:?}")]
    MissingShapeTarget {
        /// Which hand, `left` or `right`.
        side: &'static str,
        /// The missing target, e.g. `scale-incr`.
        target: String,
    },
    /// A hand asset lacks `lowerarm01` or `wrist`, which [`arm::ArmModel`] measures the forearm between.
    #[error("{side} hand asset has no bone `{bone}`, which the arm model needs")]
    MissingBone {
        /// Which hand, `left` or `right`.
        side: &'static str,
        /// The missing bone's name.
        bone: &'static str,
    },
    /// A [`MotionConfig`] field is out of range ([`MotionConfig::validate`]).
    #[error("motion config: {field} = {value}: {expected}")]
    Config {
        /// The field's name as in the config file.
        field: &'static str,
        /// The value given, formatted.
        value: String,
        /// The range it must lie in, in words.
        expected: &'static str,
    },
    /// The key pose set has no poses to draw from.
    #[error("the key pose set is empty")]
    NoKeyPoses,
}

/// Checks that an asset has what motion uses.
pub fn check_asset(asset: &HandAsset) -> Result<(), MotionError> {
    for name in SHAPE_PARAMETERS {
        for dir in ["decr", "incr"] {
            let target = format!("{name}-{dir}");
            if !asset.shape_targets.iter().any(|t| t.name == target) {
                return Err(MotionError::MissingShapeTarget { side: asset.side.name(), target });
            }
        }
    }
    Ok(())
}

impl MotionConfig {
    /// Checks that both frame counts are at least 1, the head rotation is within 0–30° and the
    /// head translation within 0–0.2 m.
    pub fn validate(&self) -> Result<(), MotionError> {
        let bad = |field, value: String, expected| Err(MotionError::Config { field, value, expected });
        if self.sequence_length == 0 {
            return bad("sequence_length", self.sequence_length.to_string(), "at least 1 frame");
        }
        if self.segment_frames == 0 {
            return bad("segment_frames", self.segment_frames.to_string(), "at least 1 frame");
        }
        if !(0.0..=30.0).contains(&self.head_rotation_deg) {
            return bad("head_rotation_deg", self.head_rotation_deg.to_string(), "0 to 30 degrees");
        }
        if !(0.0..=0.2).contains(&self.head_translation_m) {
            return bad("head_translation_m", self.head_translation_m.to_string(), "0 to 0.2 m");
        }
        Ok(())
    }
}

/// A hand's state at one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct HandState {
    /// Local rotations and root (model → world) for the asset's side.
    pub pose: Pose,
    /// The hand's shape parameters, fixed over the sequence.
    pub shape: ShapeParams,
    /// The key poses the hand is between and how far along, as recorded in the labels.
    pub blend: KeyPoseBlend,
}

/// Head motion of one sequence: a mean pitch and waves per axis.
#[derive(Clone, Debug, PartialEq)]
struct HeadPlan {
    mean_pitch_deg: f64,
    rotation: [Wave; 3],
    translation: [Wave; 3],
}

/// Everything random about one sequence, drawn once from `(seed, sequence)`.
#[derive(Clone, Debug, PartialEq)]
pub struct SequencePlan {
    /// The dataset's seed.
    pub seed: u64,
    /// Index of the sequence in the dataset.
    pub sequence: u32,
    shapes: [ShapeParams; 2],
    arms: [ArmPlan; 2],
    head: HeadPlan,
    /// In [0, 1] over time: how strongly the wrists are drawn together.
    interaction: (Wave, f64),
}

/// Frame-independent data of a generator: the config, both assets' arm geometry, the key poses.
pub struct MotionContext<'a> {
    /// The motion config, already validated.
    pub config: &'a MotionConfig,
    /// The key poses the hands move between.
    pub key_poses: &'a KeyPoseLibrary,
    /// Arm geometry of each hand asset, index 0 left, 1 right.
    pub arms: [ArmModel; 2],
}

impl<'a> MotionContext<'a> {
    /// Validates `config`, checks both assets (index 0 left, 1 right) and measures their arms.
    pub fn new(config: &'a MotionConfig, key_poses: &'a KeyPoseLibrary, assets: [&HandAsset; 2]) -> Result<Self, MotionError> {
        config.validate()?;
        for asset in assets {
            check_asset(asset)?;
        }
        Ok(MotionContext { config, key_poses, arms: [ArmModel::new(assets[0])?, ArmModel::new(assets[1])?] })
    }
}

impl SequencePlan {
    /// Draws the plan of sequence `sequence` of the dataset with `seed`; the same pair
    /// always gives the same plan.
    pub fn new(seed: u64, sequence: u32) -> Self {
        let seq = u64::from(sequence);
        // One person per sequence: a shared shape with a little difference between the hands.
        let mut rng = stream(seed, Tag::Hand, &[seq]);
        let base: [f64; 5] = std::array::from_fn(|_| rng.random_range(-0.9..0.9));
        let shapes = std::array::from_fn(|h| {
            let mut rng = stream(seed, Tag::Hand, &[seq, h as u64]);
            ShapeParams(std::array::from_fn(|i| (base[i] + rng.random_range(-0.1..0.1)).clamp(-1.0, 1.0)))
        });
        let arms = std::array::from_fn(|h| ArmPlan::sample(&mut stream(seed, Tag::Hand, &[seq, h as u64, 1])));
        let mut rng = stream(seed, Tag::Head, &[seq]);
        let head = HeadPlan {
            mean_pitch_deg: rng.random_range(0.0..10.0),
            rotation: std::array::from_fn(|_| Wave::sample(&mut rng, 3, (60.0, 400.0))),
            translation: std::array::from_fn(|_| Wave::sample(&mut rng, 3, (60.0, 400.0))),
        };
        let mut rng = stream(seed, Tag::Interaction, &[seq]);
        let interaction = (Wave::sample(&mut rng, 2, (150.0, 600.0)), rng.random_range(-0.6..0.4));
        SequencePlan { seed, sequence, shapes, arms, head, interaction }
    }

    /// How strongly the wrists are drawn together at frame `t`, in [0, 1].
    fn interaction_at(&self, t: f64) -> f64 {
        let (wave, bias) = &self.interaction;
        (1.5 * (wave.at(t) + bias)).clamp(0.0, 1.0)
    }

    /// The headset pose (world ← head) at frame `t`.
    pub fn head_at(&self, config: &MotionConfig, t: f64) -> Isometry3<f64> {
        let h = &self.head;
        let r = config.head_rotation_deg.to_radians();
        // Pitching down turns +z toward +y (down), a negative rotation about x.
        let pitch = -(h.mean_pitch_deg.to_radians() + r * h.rotation[0].at(t));
        let yaw = r * h.rotation[1].at(t);
        let roll = 0.5 * r * h.rotation[2].at(t);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
        let m = config.head_translation_m;
        let translation = Translation3::new(m * h.translation[0].at(t), m * h.translation[1].at(t), m * h.translation[2].at(t));
        Isometry3::from_parts(translation, rotation)
    }

    /// Both hands at frame `frame` (index 0 left, 1 right), the left arm moved by
    /// `push` (m, world) and the right one by `−push`: the collision push planned by
    /// [`crate::labels::contact`], zero for the free motion.
    ///
    /// The push moves a whole arm rigidly, shoulder included (the torso leaning or
    /// shrugging a few centimetres), so the forearm keeps pointing at an elbow that
    /// the upper arm still reaches from the shoulder, and the hands' geometry moves
    /// exactly as the collision measurement assumed.
    pub fn hands_at(&self, ctx: &MotionContext, frame: u32, push: &Vector3<f64>) -> [HandState; 2] {
        let t = f64::from(frame);
        let pull = self.interaction_at(t);
        std::array::from_fn(|h| {
            let side = HandSide::BOTH[h];
            let blend = ctx.key_poses.blend_at(self.seed, self.sequence, h, frame, ctx.config.segment_frames);
            let rotations = ctx.key_poses.right_hand_rotations(&blend);
            let root = ctx.arms[h].root(&self.arms[h], t, pull);
            let right = Pose { rotations, root };
            let mut pose = match side {
                HandSide::Right => right,
                HandSide::Left => right.mirrored(),
            };
            pose.root.append_translation_mut(&Translation3::from(arm_push(side, push)));
            HandState { pose, shape: self.shapes[h], blend }
        })
    }
}

/// How far the collision push `push` of a frame moves the arm of `side`: the left by `push`,
/// the right by `−push` ([`SequencePlan::hands_at`]).
pub fn arm_push(side: HandSide, push: &Vector3<f64>) -> Vector3<f64> {
    match side {
        HandSide::Left => *push,
        HandSide::Right => -push,
    }
}

//! Where a hand is: the wrist trajectory, the elbow, and the forearm's roll.
//!
//! Computed for the **right** hand in the world frame (x right, y down, z
//! forward, origin between the eyes); the left hand is its mirror image
//! (`x → −x`), so both arms use the same code and the same numbers.
//!
//! * The shoulder sits at [`SHOULDER`], 19 cm to the side of, 24 cm below
//!   and 7 cm behind the eyes, and the upper arm is [`UPPER_ARM`] long
//!   (adult anthropometry, e.g. the NASA Man-Systems Integration Standards,
//!   vol. I, table 3.3.1; rounded).
//! * The wrist moves around a rest point with a wave per axis, is drawn
//!   toward a meeting point near the midline when the hands interact, and is
//!   then clamped to what the arm reaches (30–96 % of its length from the
//!   shoulder) and to 0.2–0.7 m from the eyes, in front of the face.
//! * The elbow closes the triangle shoulder–elbow–wrist (two-bone inverse
//!   kinematics), swung about the shoulder–wrist line toward down-and-out by a
//!   small random angle, as a relaxed arm hangs. The forearm of the mesh runs
//!   from the wrist toward that elbow.
//! * The palm faces down at roll 0; the roll (pronation/supination about the
//!   forearm) turns it toward the midline, up to facing up.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use super::wave::Wave;
use super::MotionError;
use crate::assets::skinning::{Pose, Shape};
use crate::assets::{HandAsset, HandSide};

type V3 = Vector3<f64>;

/// Right shoulder joint in the world frame (m).
pub const SHOULDER: [f64; 3] = [0.19, 0.24, -0.07];
/// Shoulder to elbow (m).
pub const UPPER_ARM: f64 = 0.29;
/// Nearest and farthest the wrist may be from the eyes (m).
pub const EYE_DISTANCE: (f64, f64) = (0.2, 0.7);
/// Nearest the wrist may be to the plane of the face (m).
const MIN_FORWARD: f64 = 0.12;

/// Geometry of one hand asset that placing it needs, in right-hand form.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmModel {
    /// Unit vector from the wrist joint toward the elbow, model space.
    forearm_axis: V3,
    /// Unit palmar normal (out of the palm), perpendicular to `forearm_axis`, model space.
    palmar: V3,
    /// The wrist joint in model space.
    wrist: V3,
    /// Elbow to wrist joint (m): the forearm bones' length.
    forearm_length: f64,
}

impl ArmModel {
    /// Measures `asset` at rest: forearm axis and length, palm normal, wrist joint. Fails
    /// with [`MotionError::MissingBone`] if it has no `lowerarm01` or `wrist` bone.
    pub fn new(asset: &HandAsset) -> Result<Self, MotionError> {
        let side = asset.side.name();
        let bone = |name: &'static str| asset.skeleton.index_of(name).ok_or(MotionError::MissingBone { side, bone: name });
        let (elbow, wrist) = (bone("lowerarm01")?, bone("wrist")?);
        // The right-hand form of the left asset is its mirror image.
        let mirror = |v: V3| if asset.side == HandSide::Left { V3::new(-v.x, v.y, v.z) } else { v };
        let heads = |b: usize| mirror(asset.skeleton.bones[b].head);
        let rest = asset.pose(&Pose::rest(asset.skeleton.bones.len()), &Shape::default());
        let kp = |k: usize| mirror(V3::from(rest.keypoints[k].map(f64::from)));
        let forearm = heads(elbow) - heads(wrist);
        let forearm_axis = forearm.normalize();
        // Right hand: thumb side × finger direction points out of the palm.
        let radial = kp(5) - kp(17);
        let fingers = kp(9) - kp(0);
        let palmar = radial.cross(&fingers);
        let palmar = (palmar - forearm_axis * palmar.dot(&forearm_axis)).normalize();
        Ok(ArmModel { forearm_axis, palmar, wrist: heads(wrist), forearm_length: forearm.norm() })
    }

    /// The root (model → world) of the right-hand form at frame `t`, with the
    /// wrists drawn toward their meeting point by `pull` ∈ [0, 1].
    pub fn root(&self, plan: &ArmPlan, t: f64, pull: f64) -> Isometry3<f64> {
        let shoulder = V3::from(SHOULDER);
        let free = plan.centre + plan.amplitude.component_mul(&V3::new(plan.waves[0].at(t), plan.waves[1].at(t), plan.waves[2].at(t)));
        let mut wrist = free.lerp(&plan.meet, 0.85 * pull);
        let reach = UPPER_ARM + self.forearm_length;
        let from_shoulder = wrist - shoulder;
        wrist = shoulder + from_shoulder.normalize() * from_shoulder.norm().clamp(0.3 * reach, 0.96 * reach);
        wrist.z = wrist.z.max(MIN_FORWARD);
        wrist = wrist.normalize() * wrist.norm().clamp(EYE_DISTANCE.0, EYE_DISTANCE.1);

        let elbow = elbow_position(shoulder, wrist, UPPER_ARM, self.forearm_length, plan.swivel_deg.to_radians() * plan.swivel.at(t));
        let f = (elbow - wrist).normalize();
        let down = (V3::y() - f * f.y).normalize();
        let medial = f.cross(&down);
        let medial = if medial.x < 0.0 { medial } else { -medial };
        let roll = (plan.roll_mean_deg + plan.roll_amplitude_deg * plan.roll.at(t)).to_radians();
        let palmar = down * roll.cos() + medial * roll.sin();
        let world = Matrix3::from_columns(&[f, palmar, f.cross(&palmar)]);
        let model = Matrix3::from_columns(&[self.forearm_axis, self.palmar, self.forearm_axis.cross(&self.palmar)]);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(world * model.transpose()));
        let translation = wrist - rotation * self.wrist;
        Isometry3::from_parts(Translation3::from(translation), rotation)
    }
}

/// The elbow that joins upper arm and forearm between `shoulder` and `wrist`,
/// turned by `swivel` (radians) about the shoulder–wrist line from the
/// down-and-outward direction.
fn elbow_position(shoulder: V3, wrist: V3, upper: f64, fore: f64, swivel: f64) -> V3 {
    let axis = wrist - shoulder;
    let d = axis.norm();
    let u = axis / d;
    // Distance from the shoulder along u to the circle of possible elbows, and its radius.
    let a = (upper * upper - fore * fore + d * d) / (2.0 * d);
    let r = (upper * upper - a * a).max(0.0).sqrt();
    let preferred = V3::new(0.5, 1.0, -0.2);
    let e1 = (preferred - u * preferred.dot(&u)).normalize();
    let e2 = u.cross(&e1);
    shoulder + u * a + (e1 * swivel.cos() + e2 * swivel.sin()) * r
}

/// One hand's motion parameters for a sequence (right-hand form).
#[derive(Clone, Debug, PartialEq)]
pub struct ArmPlan {
    centre: V3,
    amplitude: V3,
    waves: [Wave; 3],
    /// Where the wrist goes when the hands come together.
    meet: V3,
    swivel_deg: f64,
    swivel: Wave,
    roll_mean_deg: f64,
    roll_amplitude_deg: f64,
    roll: Wave,
}

impl ArmPlan {
    /// Draws one hand's parameters for a sequence: the wrist's rest point and amplitudes,
    /// its meeting point, and the elbow swivel and forearm roll with their waves.
    pub fn sample<R: Rng>(rng: &mut R) -> Self {
        let centre = V3::new(rng.random_range(0.09..0.17), rng.random_range(0.20..0.30), rng.random_range(0.28..0.40));
        let amplitude = V3::new(rng.random_range(0.05..0.11), rng.random_range(0.04..0.09), rng.random_range(0.05..0.10));
        let waves = std::array::from_fn(|_| Wave::sample(rng, 3, (45.0, 300.0)));
        let meet = V3::new(rng.random_range(0.03..0.07), centre.y + rng.random_range(-0.04..0.04), centre.z + rng.random_range(-0.05..0.03));
        ArmPlan {
            centre,
            amplitude,
            waves,
            meet,
            swivel_deg: rng.random_range(5.0..25.0),
            swivel: Wave::sample(rng, 2, (90.0, 400.0)),
            roll_mean_deg: rng.random_range(10.0..80.0),
            roll_amplitude_deg: rng.random_range(15.0..45.0),
            roll: Wave::sample(rng, 3, (60.0, 300.0)),
        }
    }
}

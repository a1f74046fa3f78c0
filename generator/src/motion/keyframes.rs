//! Key-pose interpolation: which two key poses a hand is between at a frame,
//! and the eased per-bone slerp between them, kept within the joint limits.
//!
//! Segment `s` of a sequence covers frames `s·P … s·P + P − 1` (`P` =
//! `segment_frames`); in it a hand moves from key pose `key(s)` to
//! `key(s + 1)`, where `key(s)` is drawn uniformly from the set by the stream
//! `(seed, KeyPose, sequence, hand, s)`. The blend weight is the smoothstep
//! `3x² − 2x³` of `x = (frame − s·P) / P`, so a hand reaches each key pose
//! with zero speed (no jumps in velocity either) and the largest change of
//! any bone between frames is at most `1.5 / P` of the angle between the two
//! key poses (smoothstep's largest slope is 1.5).
//!
//! Slerp of two rotations inside the joint limits can leave them slightly for
//! bones with two or three degrees of freedom (the limits are boxes in
//! flexion/abduction/twist angles, not in rotation space), so the result is
//! decomposed into those angles ([`right_hand_angles`]) and clamped to
//! [`JOINT_LIMITS`].

use dataset_spec::{JointAngles, KeyPoseBlend};
use nalgebra::UnitQuaternion;
use rand::Rng;

use crate::poses::{right_hand_angles, right_hand_rotation, KeyPose, KeyPoseSet, JOINT_LIMITS};
use crate::random::{stream, Tag};

/// The key poses, as right-hand local rotations, ready to interpolate.
#[derive(Clone, Debug)]
pub struct KeyPoseLibrary {
    /// Name of each key pose, indexed by [`KeyPoseBlend`]'s `from` and `to`.
    pub names: Vec<String>,
    rotations: Vec<Vec<UnitQuaternion<f64>>>,
}

/// Smoothstep easing: 0 → 0, 1 → 1, zero slope at both ends.
pub fn ease(x: f64) -> f64 {
    x * x * (3.0 - 2.0 * x)
}

impl KeyPoseLibrary {
    /// Prepares a key pose set.
    pub fn new(set: &KeyPoseSet) -> Result<Self, super::MotionError> {
        if set.poses.is_empty() {
            return Err(super::MotionError::NoKeyPoses);
        }
        Ok(KeyPoseLibrary {
            names: set.poses.iter().map(|p| p.name.clone()).collect(),
            rotations: set.poses.iter().map(KeyPose::right_hand_rotations).collect(),
        })
    }

    /// Number of key poses.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no key poses; never true for a library made by [`KeyPoseLibrary::new`].
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The key pose of `hand` at the start of `segment`.
    fn key(&self, seed: u64, sequence: u32, hand: usize, segment: u32) -> u32 {
        let mut rng = stream(seed, Tag::KeyPose, &[u64::from(sequence), hand as u64, u64::from(segment)]);
        rng.random_range(0..self.names.len() as u32)
    }

    /// Where `hand` is in the key-pose schedule at `frame`.
    pub fn blend_at(&self, seed: u64, sequence: u32, hand: usize, frame: u32, segment_frames: u32) -> KeyPoseBlend {
        let segment = frame / segment_frames;
        let x = f64::from(frame % segment_frames) / f64::from(segment_frames);
        KeyPoseBlend { from: self.key(seed, sequence, hand, segment), to: self.key(seed, sequence, hand, segment + 1), weight: ease(x) }
    }

    /// The joint angles (degrees, anatomical signs) of right-hand local rotations.
    pub fn joint_angles(&self, rotations: &[UnitQuaternion<f64>]) -> Vec<JointAngles> {
        rotations.iter().enumerate().map(|(bone, q)| right_hand_angles(bone, q)).collect()
    }

    /// Right-hand local rotations of a blend: per-bone slerp, clamped to the joint limits.
    pub fn right_hand_rotations(&self, blend: &KeyPoseBlend) -> Vec<UnitQuaternion<f64>> {
        let (a, b) = (&self.rotations[blend.from as usize], &self.rotations[blend.to as usize]);
        a.iter()
            .zip(b)
            .zip(&JOINT_LIMITS)
            .enumerate()
            .map(|(bone, ((qa, qb), limits))| {
                let q = qa.try_slerp(qb, blend.weight, 1e-12).unwrap_or(*qa);
                let angles = right_hand_angles(bone, &q);
                let clamped = limits.clamp(&angles);
                if clamped == angles {
                    q
                } else {
                    right_hand_rotation(bone, &clamped)
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poses::default_key_poses;

    #[test]
    fn decomposition_recovers_every_key_pose() {
        let set = default_key_poses();
        let lib = KeyPoseLibrary::new(&set).unwrap();
        for (pose, rotations) in set.poses.iter().zip(&lib.rotations) {
            for (b, (want, got)) in pose.joints.iter().zip(lib.joint_angles(rotations)).enumerate() {
                let err = (want.flexion - got.flexion).abs().max((want.abduction - got.abduction).abs()).max((want.twist - got.twist).abs());
                assert!(err < 1e-9, "{} bone {b}: {want:?} vs {got:?}", pose.name);
            }
        }
    }

    #[test]
    fn segments_start_at_their_key_pose_and_end_at_the_next() {
        let lib = KeyPoseLibrary::new(&default_key_poses()).unwrap();
        let start = lib.blend_at(3, 5, 1, 40, 10);
        assert_eq!(start.weight, 0.0);
        let previous = lib.blend_at(3, 5, 1, 39, 10);
        assert_eq!(previous.to, start.from, "a segment ends where the next begins");
        assert!(previous.weight > 0.97 && previous.weight < 1.0);
        for (q, key) in lib.right_hand_rotations(&start).iter().zip(&lib.rotations[start.from as usize]) {
            assert!(q.angle_to(key) < 1e-9, "weight 0 is the key pose itself");
        }
    }
}

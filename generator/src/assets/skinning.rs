//! Linear blend skinning of a hand asset, in f32 for speed: posing both hands
//! is 2 × 4023 vertices × 4 influences, a few microseconds.

use nalgebra::{Isometry3, Matrix3x4, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{HandAsset, Keypoint};

/// A pose: one local rotation per bone, in the bone's rest frame, applied
/// after its rest transform (identity = rest pose), plus where the root bone goes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Local rotation of each bone, in the order of [`super::Skeleton::bones`].
    pub rotations: Vec<UnitQuaternion<f64>>,
    /// Model space → world for the whole hand (applied above the root bone).
    pub root: Isometry3<f64>,
}

impl Pose {
    /// The rest pose of a skeleton of `bones` bones, with the root at the identity.
    pub fn rest(bones: usize) -> Self {
        Self { rotations: vec![UnitQuaternion::identity(); bones], root: Isometry3::identity() }
    }

    /// The same pose for the mirrored hand (the left hand is the right mirrored in x).
    ///
    /// Mirrored frames are `M F M` with `M = diag(−1, 1, 1)`, so a local rotation
    /// `q` becomes `M q M`: flexion about the bone's x axis is unchanged, twist
    /// (y) and abduction (z) change sign. The root is mirrored in the world x as well.
    pub fn mirrored(&self) -> Self {
        let m = |q: &UnitQuaternion<f64>| UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(q.w, q.i, -q.j, -q.k));
        let t = self.root.translation.vector;
        Self {
            rotations: self.rotations.iter().map(m).collect(),
            root: Isometry3::from_parts(Translation3::new(-t.x, t.y, t.z), m(&self.root.rotation)),
        }
    }
}

/// Rest-pose shape: a weight per shape target (0 = the template as baked).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Shape {
    /// Weight of each of the asset's shape targets, in their order; missing ones count as 0.
    pub target_weights: Vec<f32>,
}

/// A hand after posing: world-space vertices and keypoints, and bone frames.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedHand {
    /// World position of each mesh vertex (metres), in the asset's vertex order.
    pub vertices: Vec<[f32; 3]>,
    /// World position of each keypoint (metres), in the order of [`super::KEYPOINT_NAMES`].
    pub keypoints: [[f32; 3]; 21],
    /// World transform of each bone frame.
    pub bones: Vec<Isometry3<f64>>,
}

impl HandAsset {
    /// Rest vertices and bone heads with the shape applied.
    fn shaped_rest(&self, shape: &Shape) -> (Vec<[f32; 3]>, Vec<Vector3<f64>>) {
        let mut verts = self.mesh.positions.clone();
        let mut heads: Vec<Vector3<f64>> = self.skeleton.bones.iter().map(|b| b.head).collect();
        for (target, &w) in self.shape_targets.iter().zip(&shape.target_weights) {
            if w == 0.0 {
                continue;
            }
            for (v, d) in verts.iter_mut().zip(&target.vertex_offsets) {
                for k in 0..3 {
                    v[k] += w * d[k];
                }
            }
            for (h, d) in heads.iter_mut().zip(&target.head_offsets) {
                *h += Vector3::new(d[0] as f64, d[1] as f64, d[2] as f64) * w as f64;
            }
        }
        (verts, heads)
    }

    /// World transform of every bone frame under `pose`, with bone heads at `heads`.
    fn bone_transforms(&self, pose: &Pose, heads: &[Vector3<f64>]) -> Vec<Isometry3<f64>> {
        let bones = &self.skeleton.bones;
        let mut world: Vec<Isometry3<f64>> = Vec::with_capacity(bones.len());
        for (j, bone) in bones.iter().enumerate() {
            let rest = Isometry3::from_parts(Translation3::from(heads[j]), bone.frame);
            let local_rotation = Isometry3::from_parts(Translation3::identity(), pose.rotations[j]);
            let placed = match bone.parent {
                Some(p) => {
                    let parent_rest = Isometry3::from_parts(Translation3::from(heads[p]), bones[p].frame);
                    world[p] * (parent_rest.inverse() * rest)
                }
                None => pose.root * rest,
            };
            world.push(placed * local_rotation);
        }
        world
    }

    /// Poses the hand: shape, then linear blend skinning.
    pub fn pose(&self, pose: &Pose, shape: &Shape) -> PosedHand {
        let (rest_verts, heads) = self.shaped_rest(shape);
        let bones = self.bone_transforms(pose, &heads);
        let skinning: Vec<Matrix3x4<f32>> = bones
            .iter()
            .zip(&heads)
            .zip(&self.skeleton.bones)
            .map(|((world, head), bone)| {
                let rest = Isometry3::from_parts(Translation3::from(*head), bone.frame);
                (world * rest.inverse()).to_homogeneous().fixed_view::<3, 4>(0, 0).map(|x| x as f32)
            })
            .collect();
        let vertices: Vec<[f32; 3]> = rest_verts
            .iter()
            .zip(&self.skin)
            .map(|(v, s)| {
                let mut m = Matrix3x4::<f32>::zeros();
                for k in 0..4 {
                    if s.weights[k] != 0.0 {
                        m += skinning[s.bones[k] as usize] * s.weights[k];
                    }
                }
                let p = m * nalgebra::Vector4::new(v[0], v[1], v[2], 1.0);
                [p.x, p.y, p.z]
            })
            .collect();
        let keypoints = self.keypoints.map(|k| match k {
            Keypoint::BoneHead(b) => {
                let p = bones[b] * Point3::origin();
                [p.x as f32, p.y as f32, p.z as f32]
            }
            Keypoint::Vertex(v) => vertices[v as usize],
        });
        PosedHand { vertices, keypoints, bones }
    }
}

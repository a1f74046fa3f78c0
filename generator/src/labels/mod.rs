//! Every label of a frame, computed in Rust: [`LabelledFrame`].
//!
//! [`LabelGenerator`] holds what does not change between frames (the two hand
//! assets, the key poses, the rig, the configs) and makes a frame as a pure
//! function of `(seed, sequence, frame)`:
//!
//! 1. [`crate::motion`] gives each hand's pose and shape and the head pose,
//!    with the arms pushed apart by the sequence's contact plan
//!    ([`contact::plan`], made once per sequence from the free motion of all
//!    its frames with [`collision`]'s measurements, so that the hands never
//!    interpenetrate and move smoothly through their contacts);
//! 2. both hands are skinned;
//! 3. for every camera, [`visibility::camera_view`] projects the vertices
//!    and keypoints and ray-casts their visibility against both meshes;
//! 4. the scene parameters of the sequence ([`crate::scene`]) are attached.
//!
//! [`LabelGenerator::frame`] computes one frame alone; [`LabelGenerator::sequence_frames`]
//! iterates a sequence (sharing the per-sequence plans). Both give identical frames.
//! A frame's `json` member is its [`FrameLabels`], the record `dataset_spec` defines (and
//! `dataset_spec/SPEC.md` documents); the rest of a [`LabelledFrame`] goes to the arrays or
//! stays in memory.

pub mod collision;
pub mod contact;
pub mod visibility;

use dataset_spec::{CameraLabels, FrameLabels, HandLabels, Matrix4Rows, SceneParams};
use nalgebra::{Isometry3, Matrix4, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::assets::skinning::{PosedHand, Shape};
use crate::assets::{HandAsset, HandSide, Keypoint};
use crate::body::{self, ArmMesh, Torso};
use crate::motion::keyframes::KeyPoseLibrary;
use crate::motion::{arm_push, HandState, MotionConfig, MotionContext, MotionError, SequencePlan};
use crate::rig::{CameraModel, Rig};
use crate::scene::{SceneConfig, SceneError};
use collision::{BoneClusters, CollisionHand};
use visibility::{HandGeometry, Keypoints, OneRing, Surface};

/// The whole label-stage configuration; recorded in `dataset.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelConfig {
    /// How the hands and head move: sequence length, key pose segments, head motion.
    pub motion: MotionConfig,
    /// What each sequence's scene draws from: HDRIs, sleeves, plates.
    pub scene: SceneConfig,
}

/// Why a label generator cannot be built or a frame not made.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// The motion config is out of range, or a hand asset lacks a bone or shape target that
    /// motion needs, or the key pose set is empty.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// The scene config has a sleeve probability outside [0, 1], or an empty or repeated id.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The contact plan of a sequence ([`contact::plan`]) cannot keep its hands apart: a frame
    /// stays interpenetrating however far the hands are pushed.
    #[error("planning where the hands of sequence {sequence} touch")]
    Collision {
        /// The sequence being planned.
        sequence: u32,
        /// Why the frame's collision cannot be resolved.
        source: collision::CollisionError,
    },
    /// The hand assets were not given as `[left, right]`.
    #[error("the hand assets must be [left, right]")]
    Sides,
    /// [`LabelGenerator::frame`] was asked for a frame at or past the sequence length.
    #[error("frame {frame} is beyond the {length} frames of a sequence")]
    Frame {
        /// The frame asked for, from 0.
        frame: u32,
        /// Frames per sequence (`motion.sequence_length`).
        length: u32,
    },
}

/// A pose as the labels record it: its 4×4 matrix, row by row.
fn rows(m: &Isometry3<f64>) -> Matrix4Rows {
    let h: Matrix4<f64> = m.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| h[(r, c)]))
}

/// A pixel in the dataset convention: origin at the top-left *corner* of the
/// image, so the centre of the top-left pixel is (0.5, 0.5) (SPEC.md). The rig
/// module puts pixel centres at integers; this adds the half pixel.
fn spec_pixel(p: &Point2<f64>) -> [f64; 2] {
    [p.x + 0.5, p.y + 0.5]
}

/// One frame as the label stage makes it: the labels of its `json` member, and what the
/// JSON leaves to the arrays, leaves out, or rounds.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledFrame {
    /// The `json` member.
    pub labels: FrameLabels,
    /// The headset pose, world ← head, that `labels.head` and every camera's `T_cam_world`
    /// were computed from, kept exact so that the renderer places its cameras with exactly
    /// the poses of the labels ([`Rig::world_from_camera`] on this value) and never re-fits a
    /// rotation to the rounded matrix: nalgebra's `Rotation3::from_matrix` is an iterative
    /// fit from the identity that returns the identity for an exact 180° rotation, which
    /// rendered such a camera silently wrong (issue 17).
    pub head: Isometry3<f64>,
    /// World vertices `[hand][vertex]` (m): `verts.npy`.
    pub vertices: [Vec<[f32; 3]>; 2],
    /// World keypoints `[hand][keypoint]` (m): `joints.npy`.
    pub keypoints: [[[f32; 3]; 21]; 2],
    /// World vertices `[hand][vertex]` (m) of each arm beyond its hand's cut ([`ArmMesh`]),
    /// empty for a hand without one: drawn and hiding the hands, but not in the shards.
    pub arms: [Vec<[f32; 3]>; 2],
    /// World vertices (m) of the torso between the arms ([`Torso`]), where there is one:
    /// likewise drawn and hiding, not in the shards.
    pub torso: Option<Vec<[f32; 3]>>,
    /// Per camera of `labels.cameras`, the pixel of every vertex `[hand][vertex]`, `None`
    /// where the camera has no image of it. Not in the JSON (it would triple its size); a
    /// reader recomputes it from `verts.npy`.
    pub verts_2d: Vec<[Vec<Option<[f64; 2]>>; 2]>,
}

/// Everything about one hand asset that every frame uses.
struct HandData<'a> {
    asset: &'a HandAsset,
    one_ring: OneRing,
    clusters: BoneClusters,
    keypoint_vertex: [Option<u32>; 21],
    boundary_loops: Vec<Vec<u32>>,
    arm: Option<ArmMesh>,
}

impl<'a> HandData<'a> {
    fn new(asset: &'a HandAsset) -> Self {
        let dominant = asset
            .skin
            .iter()
            .map(|s| {
                let k = (0..4).max_by(|&a, &b| s.weights[a].total_cmp(&s.weights[b])).expect("four slots");
                s.bones[k]
            })
            .collect();
        let keypoint_vertex = std::array::from_fn(|k| match asset.keypoints[k] {
            Keypoint::Vertex(v) => Some(v),
            Keypoint::BoneHead(_) => None,
        });
        HandData {
            asset,
            one_ring: OneRing::new(asset.mesh.positions.len(), &asset.mesh.triangles),
            clusters: BoneClusters::new(dominant),
            keypoint_vertex,
            boundary_loops: handmesh::Topology::new(&asset.mesh).boundary_loops(),
            arm: ArmMesh::new(asset),
        }
    }
}

/// Makes the labels of any frame of a dataset.
pub struct LabelGenerator<'a> {
    seed: u64,
    config: &'a LabelConfig,
    rig: &'a Rig,
    hands: [HandData<'a>; 2],
    torso: Option<Torso>,
    key_pose_names: Vec<String>,
    motion: MotionContext<'a>,
}

impl<'a> LabelGenerator<'a> {
    /// `assets` are `[left, right]`; `library` is made from the key pose set with [`KeyPoseLibrary::new`].
    pub fn new(
        seed: u64,
        config: &'a LabelConfig,
        rig: &'a Rig,
        assets: [&'a HandAsset; 2],
        library: &'a KeyPoseLibrary,
    ) -> Result<Self, LabelError> {
        if assets[0].side != crate::assets::HandSide::Left || assets[1].side != crate::assets::HandSide::Right {
            return Err(LabelError::Sides);
        }
        config.scene.validate()?;
        let hands = assets.map(HandData::new);
        Ok(LabelGenerator {
            seed,
            config,
            rig,
            torso: Torso::between(hands.each_ref().map(|hand| hand.arm.is_some())),
            hands,
            key_pose_names: library.names.clone(),
            motion: MotionContext::new(&config.motion, library, assets)?,
        })
    }

    /// The labels of frame `frame` of `sequence`, computed alone. Its hands' push is planned
    /// over the whole sequence ([`contact`]), so this costs about as much as the collision
    /// handling of every frame of the sequence; [`Self::sequence_frames`] plans it once.
    pub fn frame(&self, sequence: u32, frame: u32) -> Result<LabelledFrame, LabelError> {
        let length = self.config.motion.sequence_length;
        if frame >= length {
            return Err(LabelError::Frame { frame, length });
        }
        let plan = SequencePlan::new(self.seed, sequence);
        let pushes = self.pushes(&plan)?;
        self.frame_of(&plan, &pushes, &self.config.scene.sample(self.seed, sequence), frame)
    }

    /// Every frame of `sequence`, in order (after planning the sequence's pushes).
    pub fn sequence_frames(&self, sequence: u32) -> impl Iterator<Item = Result<LabelledFrame, LabelError>> + '_ {
        let plan = SequencePlan::new(self.seed, sequence);
        let scene = self.config.scene.sample(self.seed, sequence);
        let (pushes, failure) = match self.pushes(&plan) {
            Ok(pushes) => (pushes, None),
            Err(e) => (Vec::new(), Some(e)),
        };
        let frames = if failure.is_some() { 0 } else { self.config.motion.sequence_length };
        failure.map(Err).into_iter().chain((0..frames).map(move |k| self.frame_of(&plan, &pushes, &scene, k)))
    }

    /// Both hands of frame `frame` with the left arm pushed by `push` (the right by `−push`):
    /// their motion states, shapes and posed meshes.
    fn posed(&self, plan: &SequencePlan, frame: u32, push: &Vector3<f64>) -> ([HandState; 2], [Shape; 2], [PosedHand; 2]) {
        let states = plan.hands_at(&self.motion, frame, push);
        let shapes = std::array::from_fn(|h| states[h].shape.to_shape(self.hands[h].asset));
        let posed = std::array::from_fn(|h| self.hands[h].asset.pose(&states[h].pose, &shapes[h]));
        (states, shapes, posed)
    }

    fn collision_hands<'p>(&'p self, posed: &'p [PosedHand; 2]) -> [CollisionHand<'p>; 2] {
        std::array::from_fn(|h| CollisionHand {
            vertices: &posed[h].vertices,
            triangles: &self.hands[h].asset.mesh.triangles,
            clusters: &self.hands[h].clusters,
            boundary_loops: &self.hands[h].boundary_loops,
        })
    }

    /// The push of the left arm at every frame of the sequence ([`contact::plan`]).
    fn pushes(&self, plan: &SequencePlan) -> Result<Vec<Vector3<f64>>, LabelError> {
        let free = |k: usize| self.posed(plan, u32::try_from(k).expect("frame indices are u32"), &Vector3::zeros()).2;
        let measure = |k: usize| collision::separations(&self.collision_hands(&free(k)));
        let extra = |k: usize, shift: &Vector3<f64>, push_axis: usize| collision::extra_separation(&self.collision_hands(&free(k)), shift, push_axis);
        contact::plan(self.config.motion.sequence_length as usize, measure, extra)
            .map_err(|source| LabelError::Collision { sequence: plan.sequence, source })
    }

    fn frame_of(&self, plan: &SequencePlan, pushes: &[Vector3<f64>], scene: &SceneParams, frame: u32) -> Result<LabelledFrame, LabelError> {
        let push = pushes[frame as usize];
        let (states, shapes, posed) = self.posed(plan, frame, &push);

        let head = plan.head_at(&self.config.motion, f64::from(frame));
        let geometry: [HandGeometry; 2] = std::array::from_fn(|h| HandGeometry {
            vertices: &posed[h].vertices,
            triangles: &self.hands[h].asset.mesh.triangles,
            one_ring: &self.hands[h].one_ring,
        });
        // The push moves a whole arm, shoulder included (`hands_at`).
        let shoulders = HandSide::BOTH.map(|side| body::shoulder(side, &arm_push(side, &push)));
        let arms: [Vec<[f32; 3]>; 2] =
            std::array::from_fn(|h| self.hands[h].arm.as_ref().map_or_else(Vec::new, |arm| arm.posed(&posed[h], &shoulders[h])));
        let torso_vertices = self.torso.as_ref().map(|torso| {
            let elbow = |h: usize| self.hands[h].arm.as_ref().expect("a torso stands between two arms").elbow(&posed[h]);
            torso.posed([(shoulders[0], elbow(0)), (shoulders[1], elbow(1))])
        });
        let torso = self.torso.as_ref().zip(torso_vertices.as_ref()).map(|(torso, vertices)| Surface { vertices, triangles: torso.triangles() });
        let occluders: Vec<Surface> = (0..2)
            .filter_map(|h| self.hands[h].arm.as_ref().map(|arm| Surface { vertices: &arms[h], triangles: arm.triangles() }))
            .chain(torso)
            .collect();
        let keypoints = Keypoints {
            positions: [&posed[0].keypoints, &posed[1].keypoints],
            vertex: [&self.hands[0].keypoint_vertex, &self.hands[1].keypoint_vertex],
        };
        let (cameras, verts_2d) = self
            .rig
            .cameras()
            .iter()
            .map(|camera| {
                let camera_from_world = self.rig.world_from_camera(camera, &head).inverse();
                let view = visibility::camera_view(camera, &camera_from_world, &geometry, &occluders, &keypoints);
                let i = camera.intrinsics();
                let (width, height) = (i.width, i.height);
                let bbox = std::array::from_fn(|h| {
                    let mut b: Option<[f64; 4]> = None;
                    for px in view.vertex_pixels[h].iter().flatten().filter(|p| i.contains(p)) {
                        let [x, y] = spec_pixel(px);
                        let e = b.get_or_insert([x, y, x, y]);
                        *e = [e[0].min(x), e[1].min(y), e[2].max(x), e[3].max(y)];
                    }
                    b
                });
                let labels = CameraLabels {
                    name: camera.name().to_string(),
                    width,
                    height,
                    k: i.spec_k(),
                    distortion: camera.model().name().to_string(),
                    fov_max_deg: match camera.model() {
                        CameraModel::Pinhole => None,
                        CameraModel::FisheyeEquidistant { fov_max_deg } => Some(fov_max_deg),
                    },
                    t_cam_world: rows(&camera_from_world),
                    keypoints_2d: view.keypoint_pixels.map(|hand| hand.map(|p| p.as_ref().map(spec_pixel))),
                    keypoints_visible: view.keypoint_visible,
                    verts_visible: view.vertex_visible,
                    bbox,
                };
                (labels, view.vertex_pixels.map(|hand| hand.iter().map(|p| p.as_ref().map(spec_pixel)).collect()))
            })
            .unzip();

        let hands = std::array::from_fn(|h| {
            let state = &states[h];
            // Joint angles are the same numbers for both sides; the left pose is the mirrored right one.
            let right = match self.hands[h].asset.side {
                crate::assets::HandSide::Right => state.pose.clone(),
                crate::assets::HandSide::Left => state.pose.mirrored(),
            };
            HandLabels {
                rotations: state.pose.rotations.iter().map(|q| [q.w, q.i, q.j, q.k]).collect(),
                joint_angles: self.motion.key_poses.joint_angles(&right.rotations),
                root: rows(&state.pose.root),
                shape: state.shape.0,
                shape_target_weights: shapes[h].target_weights.clone(),
                key_poses: state.blend.clone(),
                key_pose_names: [self.key_pose_names[state.blend.from as usize].clone(), self.key_pose_names[state.blend.to as usize].clone()],
            }
        });
        let [left, right] = posed;
        Ok(LabelledFrame {
            labels: FrameLabels {
                sequence: plan.sequence,
                frame,
                head: rows(&head),
                cameras,
                hands,
                collision_push_m: 2.0 * push.norm(),
                scene: scene.clone(),
            },
            head,
            vertices: [left.vertices, right.vertices],
            keypoints: [left.keypoints, right.keypoints],
            arms,
            torso: torso_vertices,
            verts_2d,
        })
    }
}

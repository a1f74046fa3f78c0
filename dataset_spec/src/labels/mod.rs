//! The `json` member of a sample: [`FrameLabels`], every label of a frame that is not a 3D
//! point array (SPEC.md, "The `json` member", describes each field).
//!
//! These types are the schema: the generator fills them to write a sample and every reader
//! parses them, so a field renamed or retyped on one side fails to compile on the other
//! instead of failing a run. They are plain data as the file holds it (poses and intrinsics
//! as row-major arrays, not matrices) so that the format needs no linear algebra and a reader
//! gets exactly what is stored. A test holds SPEC.md's field tables and these types in step.

mod bits;
mod scene;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

use crate::codec::{HANDS, JOINTS_PER_HAND};

pub use scene::{Environment, Ground, Lighting, SceneParams, Sensor, Shirt, Skin, Sky, Sleeve, WhiteBalance};

/// A 4×4 transform as the JSON writes it: an array of its four rows.
pub type Matrix4Rows = [[f64; 4]; 4];

/// Every label of one frame besides its vertices and keypoints (`verts.npy`, `joints.npy`).
///
/// `Default` is an empty record (no cameras, zero matrices), a start for test samples.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameLabels {
    /// The sequence of the sample's key.
    pub sequence: u32,
    /// The frame of the sample's key.
    pub frame: u32,
    /// Headset pose, `world ← head`; the world frame is the head frame at rest.
    pub head: Matrix4Rows,
    /// What each camera sees, in the rig's camera order.
    pub cameras: Vec<CameraLabels>,
    /// Pose and shape of `[left, right]`.
    pub hands: [HandLabels; HANDS],
    /// Distance (m) the two arms are pushed apart at this frame by the sequence's contact plan,
    /// which keeps the hands from interpenetrating (0 away from contacts).
    pub collision_push_m: f64,
    /// Renderer parameters of the sequence (the same in each of its frames).
    pub scene: SceneParams,
}

/// What one camera sees in one frame. Every pixel is in the dataset convention: origin at the
/// top-left corner of the image, so the centre of the top-left pixel is (0.5, 0.5).
///
/// The vertices' pixels are not stored (they would triple the JSON): a reader projects
/// `verts.npy` with `K`, `T_cam_world` and `distortion`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraLabels {
    /// The rig camera's name.
    pub name: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Intrinsics `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, row-major, in the dataset pixel convention.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// `"pinhole"` or `"fisheye_equidistant"` (r = f·θ).
    pub distortion: String,
    /// Full opening angle of a fisheye's image circle (degrees); `None` for pinhole.
    pub fov_max_deg: Option<f64>,
    /// World → camera (OpenCV: x right, y down, z forward).
    #[serde(rename = "T_cam_world")]
    pub t_cam_world: Matrix4Rows,
    /// Pixel of each keypoint `[hand][keypoint]`, `None` where the camera has no image of it.
    pub keypoints_2d: [[Option<[f64; 2]>; JOINTS_PER_HAND]; HANDS],
    /// Per keypoint: inside the image and seen.
    pub keypoints_visible: [[bool; JOINTS_PER_HAND]; HANDS],
    /// Per hand, one flag per vertex: in the image and not occluded by either hand.
    #[serde(with = "bits")]
    pub verts_visible: [Vec<bool>; HANDS],
    /// Per hand `[x_min, y_min, x_max, y_max]` of its vertices' pixels, clipped to the image; `None` if none is in it.
    pub bbox: [Option<[f64; 4]>; HANDS],
}

/// Pose and shape of one hand in one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HandLabels {
    /// Local rotation of each bone (skeleton order), quaternions `[w, x, y, z]`, for this hand's asset.
    pub rotations: Vec<[f64; 4]>,
    /// The same pose as anatomical joint angles per bone, identical for both sides.
    pub joint_angles: Vec<JointAngles>,
    /// Model → world of the hand, collision push included.
    pub root: Matrix4Rows,
    /// The five shape parameters in [−1, 1]: scale, finger length, finger thickness, palm
    /// width, wrist girth (negative: toward the `-decr` shape target).
    pub shape: [f64; 5],
    /// Weights of the asset's shape targets that the parameters give.
    pub shape_target_weights: Vec<f32>,
    /// Key poses being interpolated and the weight of `to`.
    pub key_poses: KeyPoseBlend,
    /// Names of `key_poses.from` and `.to`.
    pub key_pose_names: [String; 2],
}

/// Angles of one joint, in degrees, signed anatomically so that the same numbers mean the
/// same motion on both hands:
///
/// * `flexion`: curling toward the palm is positive (extension negative).
///   For the wrist: palmar flexion positive, dorsiflexion negative.
/// * `abduction`: for fingers, spreading away from the middle finger is
///   positive (for the middle finger itself, toward the thumb); for the
///   thumb CMC, palmar abduction (out of the palm's plane) is positive; for
///   the wrist, radial deviation is positive.
/// * `twist`: rotation about the bone; for the thumb CMC, pronation into
///   opposition is positive.
///
/// The generator's key pose files hold the same triples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointAngles {
    /// Flexion (+) or extension (−), degrees.
    pub flexion: f64,
    /// Abduction, degrees (see the type's sign rules).
    pub abduction: f64,
    /// Rotation about the bone, degrees.
    pub twist: f64,
}

/// Which key poses a hand is between and how far along.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyPoseBlend {
    /// Index into the key pose set of the pose the segment starts from.
    pub from: u32,
    /// Index of the pose it moves to.
    pub to: u32,
    /// Eased weight of `to`, in [0, 1).
    pub weight: f64,
}

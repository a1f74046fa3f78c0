//! The skinned hand templates that every label is made of.
//!
//! A [`HandAsset`] is one hand: a welded triangle mesh (the vertex index is
//! the label index), per-corner UVs, up to four skin influences per vertex, a
//! [`Skeleton`] of forearm, wrist, metacarpal and finger bones with rest
//! frames, the 21 keypoints, and shape targets. The defaults are baked from
//! the CC0 MakeHuman base mesh ([`bake`]), stored as glTF 2.0 binaries
//! ([`gltf_io`]) and posed by linear blend skinning ([`skinning`]). Which bone of
//! a file is which keypoint comes from its joint names: MakeHuman's, or another
//! rig's that [`joint_map`] recognises or a joint map file spells out.

pub mod bake;
pub mod gltf_io;
pub mod joint_map;
pub mod makehuman;
pub mod obj_io;
pub mod skinning;
pub mod torso;
mod validate;

use std::path::{Path, PathBuf};

use handmesh::TriMesh;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use joint_map::{JointMap, JointMapping, JointNames};
pub use validate::validate;

/// Which hand; index 0 is the left hand and 1 the right, everywhere.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum HandSide {
    /// The left hand (index 0); the default one is the right mirrored in x.
    Left,
    /// The right hand (index 1), the side the default hands are baked as.
    Right,
}

impl HandSide {
    /// Both sides in index order, left first.
    pub const BOTH: [HandSide; 2] = [HandSide::Left, HandSide::Right];

    /// 0 for the left hand and 1 for the right: the index into per-hand arrays.
    pub fn index(self) -> usize {
        match self {
            HandSide::Left => 0,
            HandSide::Right => 1,
        }
    }

    /// The other hand.
    pub fn other(self) -> HandSide {
        match self {
            HandSide::Left => HandSide::Right,
            HandSide::Right => HandSide::Left,
        }
    }

    /// `"left"` or `"right"`, as in file names, messages and the serialised form.
    pub fn name(self) -> &'static str {
        match self {
            HandSide::Left => "left",
            HandSide::Right => "right",
        }
    }
}

/// The bones of a hand asset, parents before children, as the MakeHuman
/// rig names them (without its `.L`/`.R` suffix).
pub const BONE_NAMES: [&str; 22] = [
    "lowerarm01",
    "lowerarm02",
    "wrist",
    "metacarpal1",
    "metacarpal2",
    "metacarpal3",
    "metacarpal4",
    "finger1-1",
    "finger1-2",
    "finger1-3",
    "finger2-1",
    "finger2-2",
    "finger2-3",
    "finger3-1",
    "finger3-2",
    "finger3-3",
    "finger4-1",
    "finger4-2",
    "finger4-3",
    "finger5-1",
    "finger5-2",
    "finger5-3",
];

/// The 21 keypoints in the common order.
pub const KEYPOINT_NAMES: [&str; 21] = [
    "wrist",
    "thumb_cmc",
    "thumb_mcp",
    "thumb_ip",
    "thumb_tip",
    "index_mcp",
    "index_pip",
    "index_dip",
    "index_tip",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "middle_tip",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "ring_tip",
    "little_mcp",
    "little_pip",
    "little_dip",
    "little_tip",
];

/// The bone whose head each non-tip keypoint is, and for tips the bone whose
/// far end the tip vertex caps. Finger `n` of MakeHuman is digit `n` (thumb = 1).
pub fn keypoint_bone(keypoint: usize) -> &'static str {
    const BY_KEYPOINT: [&str; 21] = [
        "wrist",
        "finger1-1",
        "finger1-2",
        "finger1-3",
        "finger1-3",
        "finger2-1",
        "finger2-2",
        "finger2-3",
        "finger2-3",
        "finger3-1",
        "finger3-2",
        "finger3-3",
        "finger3-3",
        "finger4-1",
        "finger4-2",
        "finger4-3",
        "finger4-3",
        "finger5-1",
        "finger5-2",
        "finger5-3",
        "finger5-3",
    ];
    BY_KEYPOINT[keypoint]
}

/// Whether keypoint `k` is a fingertip (a surface vertex rather than a joint).
pub fn is_fingertip(keypoint: usize) -> bool {
    keypoint > 0 && keypoint % 4 == 0
}

/// What a keypoint is made of, so that it moves with the skeleton or the skin.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Keypoint {
    /// The head (joint centre) of a bone.
    BoneHead(usize),
    /// A surface vertex, for fingertips.
    Vertex(u32),
}

/// One bone at rest, in the asset's model space (metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bone {
    /// The joint's name in its source, without a side suffix (`.L`, `_r`, …); the
    /// default assets use [`BONE_NAMES`].
    pub name: String,
    /// Index of the parent bone in [`Skeleton::bones`]; `None` for a root.
    pub parent: Option<usize>,
    /// The joint centre the bone rotates about.
    pub head: Vector3<f64>,
    /// The far end of the bone (the next joint, or the end of a fingertip bone).
    pub tail: Vector3<f64>,
    /// Bone frame → model space: the bone's y axis runs head → tail and x is
    /// the flexion axis, as in Blender's armatures.
    pub frame: UnitQuaternion<f64>,
}

/// The bones of a hand asset at rest.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Skeleton {
    /// The bones; a bone's index is what skin influences and [`Keypoint::BoneHead`] refer to.
    pub bones: Vec<Bone>,
}

impl Skeleton {
    /// Index of the bone named `name` (exact match), if there is one.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.bones.iter().position(|b| b.name == name)
    }
}

/// Up to four skin influences of one vertex; unused slots have weight 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SkinInfluences {
    /// Indices into [`Skeleton::bones`], largest weight first.
    pub bones: [u16; 4],
    /// Weight of each slot's bone; the weights sum to 1.
    pub weights: [f32; 4],
}

/// A rest-pose offset of the mesh and of the bone heads, scaled by one shape parameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapeTarget {
    /// Shape parameter and end of its range, e.g. `scale-incr`; motion looks targets up by it.
    pub name: String,
    /// Offset of each mesh vertex at full weight (metres, model space).
    pub vertex_offsets: Vec<[f32; 3]>,
    /// Offset of each bone head at full weight, in the order of [`Skeleton::bones`] (metres).
    pub head_offsets: Vec<[f32; 3]>,
}

/// One skinned hand template.
#[derive(Clone, Debug, PartialEq)]
pub struct HandAsset {
    /// Which hand the template is.
    pub side: HandSide,
    /// Welded mesh, metres, counter-clockwise (normals point out).
    pub mesh: TriMesh,
    /// UV of each triangle corner (UV seams split UVs, not vertices).
    pub corner_uvs: Vec<[[f32; 2]; 3]>,
    /// Skin influences of each mesh vertex.
    pub skin: Vec<SkinInfluences>,
    /// The bones at rest, which the skin and the keypoints refer to.
    pub skeleton: Skeleton,
    /// What each of the 21 keypoints is, in the order of [`KEYPOINT_NAMES`].
    pub keypoints: [Keypoint; 21],
    /// Which bone plays which keypoint or bone role, and the naming that said so.
    pub joints: JointMapping,
    /// Rest-pose offsets for the shape parameters; empty for files that bring none.
    pub shape_targets: Vec<ShapeTarget>,
    /// Provenance and licence, carried into every file written from it.
    pub attribution: String,
}

/// Where a hand comes from on the command line: a default asset or a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HandSource {
    /// The embedded default hand of a side (`left` or `right` on the command line).
    Default(HandSide),
    /// A hand file: `.glb`, `.gltf`, or `.obj` with a `.skin.json` beside it.
    File(PathBuf),
}

impl std::str::FromStr for HandSource {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "left" => HandSource::Default(HandSide::Left),
            "right" => HandSource::Default(HandSide::Right),
            path => HandSource::File(PathBuf::from(path)),
        })
    }
}

/// The default hand assets, embedded in the binary so nothing else is needed at run time.
pub fn default_glb(side: HandSide) -> &'static [u8] {
    match side {
        HandSide::Left => include_bytes!("../../assets/hands/left.glb"),
        HandSide::Right => include_bytes!("../../assets/hands/right.glb"),
    }
}

impl HandAsset {
    /// The embedded default hand of `side`.
    pub fn default_hand(side: HandSide) -> Result<Self, AssetError> {
        Self::embedded(side, None)
    }

    fn embedded(side: HandSide, joint_map: Option<&JointMap>) -> Result<Self, AssetError> {
        gltf_io::read_glb_with(default_glb(side), Path::new(&format!("<embedded {}.glb>", side.name())), Some(side), joint_map)
    }

    /// A default hand or any skinned glTF / OBJ + skin file.
    pub fn load(source: &HandSource) -> Result<Self, AssetError> {
        Self::load_with(source, None)
    }

    /// Like [`HandAsset::load`], with the bones' roles from `joint_map` instead of the
    /// built-in naming schemes (for rigs they do not recognise).
    pub fn load_with(source: &HandSource, joint_map: Option<&JointMap>) -> Result<Self, AssetError> {
        match source {
            HandSource::Default(side) => Self::embedded(*side, joint_map),
            HandSource::File(path) => load_file_with(path, joint_map),
        }
    }
}

/// Loads a hand from `.glb`/`.gltf`, or from `.obj` with a `<name>.skin.json` beside it.
pub fn load_file(path: &Path) -> Result<HandAsset, AssetError> {
    load_file_with(path, None)
}

/// Like [`load_file`], with the bones' roles from `joint_map` when one is given.
pub fn load_file_with(path: &Path, joint_map: Option<&JointMap>) -> Result<HandAsset, AssetError> {
    load_file_for(path, None, joint_map)
}

/// A hand file given as the hand of `side`: a glTF file that does not say which hand it is
/// is taken as that one; one that says the other is refused (its bone names would then name
/// the wrong side's joints).
pub fn load_file_as(path: &Path, side: HandSide, joint_map: Option<&JointMap>) -> Result<HandAsset, AssetError> {
    let hand = load_file_for(path, Some(side), joint_map)?;
    if hand.side != side {
        return Err(AssetError::Invalid {
            path: path.to_path_buf(),
            problem: format!("the file is a {} hand (by its skin file, extras or name), given as the {}", hand.side.name(), side.name()),
        });
    }
    Ok(hand)
}

fn load_file_for(path: &Path, side: Option<HandSide>, joint_map: Option<&JointMap>) -> Result<HandAsset, AssetError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "glb" | "gltf" => gltf_io::read_file(path, side, joint_map),
        "obj" => obj_io::read_obj_with_skin(path, joint_map),
        _ => Err(AssetError::Invalid {
            path: path.to_path_buf(),
            problem: format!("unknown hand file type {ext:?}: expected .glb, .gltf or .obj (with a .skin.json beside it)"),
        }),
    }
}

/// The two hands of a dataset, `[left, right]`, from the files given per side: the embedded
/// defaults where none is given, and where one is, the other side its mirror image
/// ([`bake::mirror`], as the default left hand is the right one's). Both hands must have the
/// same vertex and triangle counts: every array of a dataset holds them side by side.
pub fn hand_pair(files: [Option<&Path>; 2], joint_map: Option<&JointMap>) -> Result<[HandAsset; 2], AssetError> {
    let [left, right] = [HandSide::Left, HandSide::Right].map(|side| files[side.index()].map(|path| load_file_as(path, side, joint_map)));
    match (left.transpose()?, right.transpose()?) {
        (None, None) => Ok([HandAsset::default_hand(HandSide::Left)?, HandAsset::default_hand(HandSide::Right)?]),
        (Some(left), None) => {
            let right = bake::mirror(&left);
            Ok([left, right])
        }
        (None, Some(right)) => Ok([bake::mirror(&right), right]),
        // A mirror has its file's counts; two files need not.
        (Some(left), Some(right)) => {
            let counts = |h: &HandAsset| (h.mesh.positions.len(), h.mesh.triangles.len());
            let [(lv, lt), (rv, rt)] = [counts(&left), counts(&right)];
            if (lv, lt) != (rv, rt) {
                let [left_file, right_file] = files.map(|f| f.expect("both files given").to_path_buf());
                return Err(AssetError::Pair {
                    left: left_file,
                    right: right_file,
                    problem: format!("the left hand has {lv} vertices and {lt} triangles, the right {rv} and {rt}: both hands need one topology"),
                });
            }
            Ok([left, right])
        }
    }
}

/// Everything that can be wrong with a hand asset or its sources.
#[derive(Debug, Error)]
pub enum AssetError {
    /// Reading, writing or creating a file or directory failed.
    #[error("{path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A file was read but its content is not a usable hand or mesh.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it, in words.
        problem: String,
    },
    /// Two hand files that cannot be a dataset's pair.
    #[error("{left} and {right}: {problem}")]
    Pair {
        /// The left hand's file.
        left: PathBuf,
        /// The right hand's file.
        right: PathBuf,
        /// What does not match, in words.
        problem: String,
    },
    /// The MakeHuman wheel could not be fetched or lacks data the baker needs.
    #[error("MakeHuman wheel {path}: {detail}")]
    Wheel {
        /// The wheel file, or the directory it was to be downloaded into.
        path: PathBuf,
        /// What went wrong, in words.
        detail: String,
    },
    /// The MakeHuman data does not bake into a hand (a missing bone or group, no forearm cut).
    #[error("baking the hands: {0}")]
    Bake(String),
    /// No built-in naming scheme finds a bone for every keypoint; the message carries a
    /// joint map to start from, so the fix is a copy and an edit away.
    #[error("{path}: the joints do not map to the 21 keypoints: {}", joint_map::unmapped_message(.unmapped_by_all, .closest, *.mapped, .missing, .snippet))]
    UnmappedJoints {
        /// The hand file.
        path: PathBuf,
        /// Keypoints that no scheme finds a bone for.
        unmapped_by_all: Vec<&'static str>,
        /// The scheme that maps the most keypoints.
        closest: &'static str,
        /// How many keypoints it maps.
        mapped: usize,
        /// The keypoints it lacks, each with what that scheme would call its bone.
        missing: Vec<String>,
        /// Joint map TOML pre-filled with the closest scheme's matches.
        snippet: String,
    },
    /// A joint map names bones the hand file does not have.
    #[error("joint map {map}: {hand} has no bone {}; its bones are {}", .missing.join(", "), .bones.join(", "))]
    JointMapBones {
        /// The joint map file.
        map: PathBuf,
        /// The hand file.
        hand: PathBuf,
        /// Each missing name with its role (and a near miss, if any).
        missing: Vec<String>,
        /// The bones the file has.
        bones: Vec<String>,
    },
    /// A joint map file that is not a usable table of role = "bone name".
    #[error("joint map {path}: {problem}")]
    JointMap {
        /// The joint map file.
        path: PathBuf,
        /// What is wrong with it, in words.
        problem: String,
    },
    /// Another library's error, with what was being done when it happened.
    #[error("{context}")]
    Cause {
        /// What was being done, with the file involved.
        context: String,
        /// The library's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl AssetError {
    pub(crate) fn cause(context: impl Into<String>, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        AssetError::Cause { context: context.into(), source: Box::new(source) }
    }
}

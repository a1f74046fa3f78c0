//! `dataset.json`: what a dataset is (spec and generator versions, the full config and
//! seed, the camera rig, the member list, the template meshes, the counts), so that a
//! dataset describes itself and the trainer needs nothing else.
//!
//! The config and the rig are stored as JSON values: their types belong to the generator
//! (which serialises its validated config and rig into them) and the format must not
//! depend on the generator. The template meshes live beside it in `templates/` as `.npy`
//! files, referenced by path and MD5.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::codec::{self, HandPoints, HandTriangles, DEFAULT_VERTS_PER_HAND};
use crate::error::{Error, ErrorKind};
use crate::{fsutil, Member, SampleKey};

/// The version of the format this crate writes (see `SPEC.md`).
pub const SPEC_VERSION: u32 = 8;
/// The oldest version this crate reads: version 4 only lets the vertex count differ from
/// 4023, so a version-3 dataset reads as a version-4 one with 4023 vertices per hand.
pub const OLDEST_READABLE_SPEC_VERSION: u32 = 3;
/// The manifest file at the dataset root.
pub const MANIFEST_FILE: &str = "dataset.json";
/// Template vertices, relative to the dataset root: float32 `[2, V, 3]`.
pub const TEMPLATE_VERTS_FILE: &str = "templates/verts.npy";
/// Template triangles, relative to the dataset root: int32 `[2, F, 3]`.
pub const TEMPLATE_FACES_FILE: &str = "templates/faces.npy";

/// The program that wrote the dataset.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GeneratorInfo {
    /// Program name, `"synthgen"`.
    pub name: String,
    /// Its version (`CARGO_PKG_VERSION`).
    pub version: String,
    /// Git commit it was built from, when known.
    pub git_revision: Option<String>,
}

/// The Blender that made the pixels. Cycles' output changes between Blender releases, so a
/// dataset records the build, and a render resumes only with the same one.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RendererInfo {
    /// `bpy.app.version_string`, e.g. `"4.5.17 LTS"`.
    pub blender_version: String,
    /// `bpy.app.build_hash`, the commit of the build, e.g. `"2f5ec98689b8"`.
    pub blender_build_hash: String,
    /// The OpenImageDenoise that denoised the RGB images, e.g. `"OpenImageDenoise 2.3.3"`
    /// (the version read from the library the build ships; `"OpenImageDenoise"` alone where
    /// it cannot be found); `None` when denoising is off.
    pub denoiser: Option<String>,
}

/// How many frames and sequences the dataset has. One sequence is one shard; every
/// sequence has `frames_per_sequence` frames except the last, which may be shorter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Total frames (samples) of the dataset.
    pub frames: u64,
    /// Frames of every sequence but the last.
    pub frames_per_sequence: u32,
    /// Number of sequences (and shards): `ceil(frames / frames_per_sequence)`.
    pub sequences: u32,
}

impl Counts {
    /// Counts for `frames` frames cut into sequences of `frames_per_sequence`; errors when
    /// either is 0 or the numbers do not fit the key and shard name digits.
    pub fn new(frames: u64, frames_per_sequence: u32) -> Result<Self, Error> {
        let bad = |detail: String| Error::from(ErrorKind::BadManifest { detail });
        if frames == 0 {
            return Err(bad("the dataset must have at least one frame".to_owned()));
        }
        if frames_per_sequence == 0 || frames_per_sequence > SampleKey::MAX_FRAME + 1 {
            let max = SampleKey::MAX_FRAME + 1;
            return Err(bad(format!("frames per sequence is {frames_per_sequence}, expected 1..={max}")));
        }
        let sequences = frames.div_ceil(u64::from(frames_per_sequence));
        if sequences > u64::from(SampleKey::MAX_SEQUENCE) + 1 {
            let max = SampleKey::MAX_SEQUENCE + 1;
            return Err(bad(format!("{frames} frames make {sequences} sequences, more than the {max} six digits can number")));
        }
        Ok(Counts { frames, frames_per_sequence, sequences: sequences as u32 })
    }

    /// Frames of `sequence`, or `None` when the dataset has no such sequence.
    pub fn frames_in_sequence(&self, sequence: u32) -> Option<u32> {
        let start = u64::from(sequence) * u64::from(self.frames_per_sequence);
        (sequence < self.sequences).then(|| (self.frames - start).min(u64::from(self.frames_per_sequence)) as u32)
    }
}

/// Where the template meshes are, relative to the dataset root, and their MD5s.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TemplateFiles {
    /// [`TEMPLATE_VERTS_FILE`].
    pub verts: String,
    /// MD5 of the vertices file, lowercase hex.
    pub verts_md5: String,
    /// [`TEMPLATE_FACES_FILE`].
    pub faces: String,
    /// MD5 of the triangles file, lowercase hex.
    pub faces_md5: String,
    /// V, the vertices of each hand, which every sample's `verts.npy` has too (absent before
    /// spec version 4, whose meshes all had 4023).
    #[serde(default = "default_vertices_per_hand")]
    pub vertices_per_hand: usize,
}

fn default_vertices_per_hand() -> usize {
    DEFAULT_VERTS_PER_HAND
}

/// The two template meshes, `[left, right]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Templates {
    /// Rest-pose vertices, the same count per hand, metres.
    pub verts: HandPoints,
    /// Triangles per hand (counter-clockwise seen from outside), indices into that hand's vertices.
    pub faces: HandTriangles,
}

fn md5_hex(bytes: &[u8]) -> String {
    use md5::{Digest, Md5};
    format!("{:x}", Md5::digest(bytes))
}

impl Templates {
    /// Writes `templates/verts.npy` and `templates/faces.npy` under `root` atomically and
    /// returns their references for the manifest.
    pub fn write(&self, root: &Path) -> Result<TemplateFiles, Error> {
        let verts_path = root.join(TEMPLATE_VERTS_FILE);
        let faces_path = root.join(TEMPLATE_FACES_FILE);
        let vertices_per_hand = self.verts[0].len();
        let verts = codec::encode_points(&self.verts, vertices_per_hand).map_err(|e| e.in_file(&verts_path))?;
        let faces = codec::encode_triangles(&self.faces, vertices_per_hand).map_err(|e| e.in_file(&faces_path))?;
        fsutil::write_atomic(&verts_path, &verts)?;
        fsutil::write_atomic(&faces_path, &faces)?;
        Ok(TemplateFiles {
            verts: TEMPLATE_VERTS_FILE.to_owned(),
            verts_md5: md5_hex(&verts),
            faces: TEMPLATE_FACES_FILE.to_owned(),
            faces_md5: md5_hex(&faces),
            vertices_per_hand,
        })
    }

    /// Reads the templates that `files` references under `root`, checking MD5s, dtypes,
    /// shapes, finiteness and index bounds.
    pub fn read(root: &Path, files: &TemplateFiles) -> Result<Self, Error> {
        let load = |name: &str, md5: &str| -> Result<(Vec<u8>, std::path::PathBuf), Error> {
            let path = root.join(name);
            let bytes = fsutil::read(&path)?;
            let found = md5_hex(&bytes);
            if found != md5 {
                return Err(Error::from(ErrorKind::Checksum { expected: md5.to_owned(), found }).in_file(&path));
            }
            Ok((bytes, path))
        };
        let (verts, verts_path) = load(&files.verts, &files.verts_md5)?;
        let (faces, faces_path) = load(&files.faces, &files.faces_md5)?;
        Ok(Templates {
            verts: codec::decode_points(&verts, Some(files.vertices_per_hand)).map_err(|e| e.in_file(&verts_path))?,
            faces: codec::decode_triangles(&faces, files.vertices_per_hand).map_err(|e| e.in_file(&faces_path))?,
        })
    }
}

/// The content of `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetManifest {
    /// [`SPEC_VERSION`] of the format the dataset follows.
    pub spec_version: u32,
    /// The program that wrote it.
    pub generator: GeneratorInfo,
    /// The master seed every frame's randomness derives from.
    pub seed: u64,
    /// The full generator configuration, as the generator serialises it.
    pub config: serde_json::Value,
    /// The camera rig (cameras, intrinsics, extrinsics to the headset), as the generator
    /// serialises it.
    pub rig: serde_json::Value,
    /// The renderer; `None` for a labels-only dataset (and in datasets written before it was
    /// recorded). The Cycles device and whether it denoised are in `config.render`.
    #[serde(default)]
    pub renderer: Option<RendererInfo>,
    /// The members every sample has, sorted by name.
    pub members: Vec<Member>,
    /// The two template meshes.
    pub templates: TemplateFiles,
    /// Frame and sequence counts.
    pub counts: Counts,
}

impl DatasetManifest {
    /// Reads `root/dataset.json`, checking the spec version, the counts and the member list.
    pub fn read(root: &Path) -> Result<Self, Error> {
        let path = root.join(MANIFEST_FILE);
        let bytes = fsutil::read(&path)?;
        let manifest: DatasetManifest = serde_json::from_slice(&bytes).map_err(|e| Error::from(ErrorKind::Json(e)).in_file(&path))?;
        manifest.validate(OLDEST_READABLE_SPEC_VERSION).map_err(|e| e.in_file(&path))?;
        Ok(manifest)
    }

    /// Writes `root/dataset.json` as pretty JSON, atomically, after the same checks as
    /// [`read`](Self::read), of [`SPEC_VERSION`] only.
    pub fn write(&self, root: &Path) -> Result<(), Error> {
        let path = root.join(MANIFEST_FILE);
        self.validate(SPEC_VERSION).map_err(|e| e.in_file(&path))?;
        let mut bytes = serde_json::to_vec_pretty(self).map_err(|e| Error::from(ErrorKind::Json(e)).in_file(&path))?;
        bytes.push(b'\n');
        fsutil::write_atomic(&path, &bytes)
    }

    fn validate(&self, oldest: u32) -> Result<(), Error> {
        if !(oldest..=SPEC_VERSION).contains(&self.spec_version) {
            return Err(ErrorKind::SpecVersion { oldest, newest: SPEC_VERSION, found: self.spec_version }.into());
        }
        let counts = Counts::new(self.counts.frames, self.counts.frames_per_sequence)?;
        if counts != self.counts {
            let detail = format!("counts say {} sequences, {} frames make {}", self.counts.sequences, counts.frames, counts.sequences);
            return Err(ErrorKind::BadManifest { detail }.into());
        }
        let sorted_unique = self.members.windows(2).all(|w| w[0] < w[1]);
        let has_core = [Member::Verts, Member::Joints, Member::Labels].iter().all(|m| self.members.contains(m));
        if !sorted_unique || !has_core {
            let names: Vec<String> = self.members.iter().map(Member::name).collect();
            let detail = format!("member list {names:?} must be sorted, without repeats, and include verts.npy, joints.npy and json");
            return Err(ErrorKind::BadManifest { detail }.into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_cut_the_last_sequence_short() {
        let c = Counts::new(2500, 1000).unwrap();
        assert_eq!(c.sequences, 3);
        assert_eq!([0, 1, 2, 3].map(|s| c.frames_in_sequence(s)), [Some(1000), Some(1000), Some(500), None]);
        assert_eq!(Counts::new(1_000_000, 1000).unwrap().sequences, 1000);
        assert!(Counts::new(0, 1000).is_err());
        assert!(Counts::new(10, 0).is_err());
        assert!(Counts::new(10, 10_001).is_err());
        assert!(Counts::new(1_000_001, 1).is_err());
    }
}

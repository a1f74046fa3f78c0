//! The on-disk format of a synthgen dataset; `SPEC.md` beside this crate describes it for
//! readers in any language. Nothing else in the project parses shards: the generator
//! writes through this crate and the model reads through it.
//!
//! A dataset directory holds:
//!
//! - `dataset.json` — [`DatasetManifest`]: spec and generator versions, config, seed,
//!   rig, the member list every sample has, [`Counts`], and references to
//! - `templates/verts.npy`, `templates/faces.npy` — the two template meshes ([`Templates`]);
//! - `shards/seq-NNNNNN.tar` — one WebDataset tar shard per sequence, written by
//!   [`ShardWriter`] (atomic, byte-reproducible) and read by [`ShardReader`], which yields
//!   [`Sample`]s: a [`SampleKey`] (`s000123f0042`) and named [`Member`] payloads with typed
//!   accessors (RGB, depth, mask, vertices, keypoints, JSON labels) built on [`codec`];
//!   the JSON labels are a [`FrameLabels`] record, the schema the generator writes and
//!   readers parse;
//! - `shardindex.json` — a wids shard index ([`ShardIndex`]) made by [`build_index`], and
//!   `splits/*.json` in the same layout ([`write_split`]).
//!
//! [`verify`] holds the low-level checks (checksums, completeness, decodability, shapes,
//! finiteness). Every fallible function returns [`Error`]: a [`Location`] (file, key,
//! member) and an [`ErrorKind`].

mod card;
pub mod codec;
mod error;
mod fsutil;
mod index;
mod key;
mod labels;
mod manifest;
mod member;
mod sample;
mod shard;
pub mod verify;

pub use card::{write_card, CARD_FILE};
pub use codec::{DepthMap, HandPoints, HandTriangles, DEFAULT_VERTS_PER_HAND, HANDS, JOINTS_PER_HAND};
pub use error::{Error, ErrorKind, Location, Result};
pub use fsutil::{rename_durably, write_atomic};
pub use index::{
    build_index, check_sample_count, list_shards, listing_path, read_shard, write_split, IndexReport, ShardEntry, ShardIndex, ShardListing,
    INDEX_FILE, SPLITS_DIR, WIDS_KIND, WIDS_VERSION,
};
pub use key::{parse_shard_file_name, shard_file_name, SampleKey, SHARDS_DIR};
pub use labels::{
    CameraLabels, Environment, FrameLabels, Ground, HandLabels, JointAngles, KeyPoseBlend, Lighting, Matrix4Rows, SceneParams, Sensor, Shirt, Skin,
    Sky, Sleeve, WhiteBalance,
};
pub use manifest::{
    Counts, DatasetManifest, GeneratorInfo, RendererInfo, TemplateFiles, Templates, MANIFEST_FILE, OLDEST_READABLE_SPEC_VERSION, SPEC_VERSION,
    TEMPLATE_FACES_FILE, TEMPLATE_VERTS_FILE,
};
pub use member::{Member, RgbFormat};
pub use sample::Sample;
pub use shard::{remove_temporaries, shard_path, ShardInfo, ShardReader, ShardWriter};

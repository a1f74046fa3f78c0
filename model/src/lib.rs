//! The Spectral Graphormer: two-hand mesh regression from multi-view images, in burn, with
//! the paper's baselines, losses, training pieces and metrics.
//!
//! - [`template`]: precomputation from the two template meshes (spectral clustering, coarse
//!   token template, decoder graph hierarchy and spectral filters), cached by mesh hash.
//! - [`backbone`] (ResNet-18/34/50; [`pretrained`] loads torchvision's ImageNet weights),
//!   [`fusion`] (soft attention → K region features), [`transformer`] (METRO-style encoder
//!   259 → 130 → 65 → 3), [`decoder`] (vertex-axis FC upsampling with spectral filtering),
//!   assembled in [`model::SpectralGraphormer`];
//!   [`baselines`] holds multi-view METRO and the PCA baseline; [`model::HandNet`] is any of
//!   the three, selected by [`model::ModelConfig`].
//! - [`loss`] (L1 3D, L1 2D reprojection, edge length, attention), [`train`] (the training
//!   configuration and Adam steps), [`run_dir`] (checkpoints, the JSON-lines log, a run loaded
//!   back), [`evaluate`], [`curve`] (the loss plot), [`metrics`] (MPVE, PA-MPVPE, MPJPE in mm),
//!   [`joints`] (the keypoint regressor behind MPJPE), [`summary`] (parameters per part
//!   against the paper's numbers).
//! - [`data`]: examples from shards and the shuffling, multi-threaded [`data::Loader`].
//! - [`run`]: whole runs as a library user starts them (train or resume on a dataset,
//!   evaluate a run on a split, infer from image files); the CLI is a thin layer over it.
//!
//! The backend is chosen at run time by the [`burn::prelude::Device`] passed in; the crate's
//! `flex` (default), `cuda` and `wgpu` features make backends available.

pub mod backbone;
pub mod baselines;
pub mod curve;
pub mod data;
pub mod decoder;
pub mod device;
pub mod evaluate;
pub mod fusion;
pub mod joints;
pub mod label_models;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod norm;
pub mod pretrained;
pub mod run;
pub mod run_dir;
pub mod summary;
pub mod template;
pub mod train;
pub mod transformer;

use std::path::PathBuf;

/// Another library's error kept as the source (its type survives for `downcast_ref`).
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Errors of building, training, saving and loading models. A variant's message says where
/// and what; an underlying error is its `source()`, never repeated in the message.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Template(#[from] template::TemplateError),
    #[error(transparent)]
    Heads(#[from] transformer::HeadsError),
    #[error("the model's template config {model} differs from the templates' {templates}")]
    TemplateMismatch { model: String, templates: String },
    #[error("{field} = {value}: expected {expected}")]
    Config { field: &'static str, value: String, expected: &'static str },
    #[error("shared_decoder needs both hands to have the same vertex count and decoder graphs")]
    SharedDecoder,
    #[error("the mean mesh has {len} vertices: expected {expected} (both hands' templates)")]
    MeanMesh { len: usize, expected: usize },
    #[error("the parametric baseline needs a PCA model fitted on training meshes")]
    MissingPca,
    #[error(
        "PCA of {samples} meshes cannot give {components} components: expected more meshes than components (the PCA reads every {}th training sample)",
        crate::label_models::PCA_SAMPLE_EVERY
    )]
    PcaSamples { samples: usize, components: usize },
    #[error("PCA mesh {index} has {len} values: expected {expected} (the right hand's vertices × 3)")]
    PcaShape { index: usize, len: usize, expected: usize },
    #[error("PCA's SVD failed: {0}")]
    Pca(String),
    #[error("a joint regressor needs at least one labelled mesh per hand")]
    JointSamples,
    #[error("joint {joint}: the regressor's least-squares system is singular")]
    JointFit { joint: usize },
    #[error("{path}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: invalid JSON{}", path.display(), line.map_or(String::new(), |l| format!(" on line {l}")))]
    Json { path: PathBuf, line: Option<usize>, source: serde_json::Error },
    #[error("{path}: cannot plot the loss curve")]
    Plot { path: PathBuf, source: Cause },
    #[error("refinement")]
    Refine(#[from] handmesh::penetration::CollisionError),
    #[error(
        "{}: written by run format {found}, this synthgen reads format {expected} (targets and predictions in the rig frame of each frame, offsets from the training mean mesh, a right-hand PCA for the parametric baseline); train a new run with `synthgen model train --out NEW_DIR`",
        dir.display()
    )]
    RunFormat { dir: PathBuf, found: u32, expected: u32 },
    #[error("{path}: cannot save or load weights")]
    Record { path: PathBuf, source: Cause },
    #[error(transparent)]
    Write(#[from] dataset_spec::Error),
}

//! The Spectral Graphormer: two-hand mesh regression from multi-view images, in burn, with
//! the paper's baselines, losses, training pieces and metrics.
//!
//! - [`template`]: precomputation from the two template meshes (spectral clustering, coarse
//!   token template, decoder graph hierarchy and spectral filters), cached by mesh hash.
//! - [`backbone`] (ResNet-18/34/50; [`pretrained`] loads torchvision's ImageNet weights),
//!   [`fusion`] (soft attention → K region features), [`transformer`] (METRO-style encoder
//!   (261 →) 259 → 130 → 65 → 3), [`decoder`] (vertex-axis FC upsampling with spectral filtering),
//!   assembled in [`model::SpectralGraphormer`];
//!   [`baselines`] holds multi-view METRO and the PCA baseline; [`model::HandNet`] is any of
//!   the three, selected by [`model::ModelConfig`].
//! - [`loss`] (L1 3D, L1 2D reprojection, edge length, attention), [`train`] (the training
//!   configuration and Adam steps), [`run_dir`] (checkpoints, the JSON-lines log, a run loaded
//!   back), [`evaluate`], [`curve`] (the loss plot), [`metrics`] (MPVE, PA-MPVPE, MPJPE in mm),
//!   [`joints`] (the keypoint regressor behind MPJPE), [`summary`] (parameters per part
//!   against the paper's numbers).
//! - [`data`]: examples from shards and the shuffling, multi-threaded [`data::Loader`];
//!   [`augment`]: the photometric augmentation it applies to training images.
//! - [`run`]: whole runs as a library user starts them (train or resume on a dataset,
//!   evaluate a run on a split, infer from image files); the CLI is a thin layer over it.
//!
//! The backend is chosen at run time by the [`burn::prelude::Device`] passed in; the crate's
//! `flex` (default), `cuda` and `wgpu` features make backends available.

pub mod augment;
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
pub mod triangulation;

use std::path::PathBuf;

/// Another library's error kept as the source (its type survives for `downcast_ref`).
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Errors of building, training, saving and loading models. A variant's message says where
/// and what; an underlying error is its `source()`, never repeated in the message.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The template precomputation.
    #[error(transparent)]
    Template(#[from] template::TemplateError),
    /// Transformer widths that the attention heads do not divide.
    #[error(transparent)]
    Heads(#[from] transformer::HeadsError),
    /// A network configured for other templates than the ones it is built on.
    #[error("the model's template config {model} differs from the templates' {templates}")]
    TemplateMismatch {
        /// The model's template configuration.
        model: String,
        /// The templates' configuration.
        templates: String,
    },
    /// A configuration value no run can use.
    #[error("{field} = {value}: expected {expected}")]
    Config {
        /// The field, as the TOML names it.
        field: &'static str,
        /// The value given.
        value: String,
        /// What the field accepts.
        expected: &'static str,
    },
    /// `shared_decoder` on hands of different topology.
    #[error("shared_decoder needs both hands to have the same vertex count and decoder graphs")]
    SharedDecoder,
    /// A mean mesh of another size than the templates.
    #[error("the mean mesh has {len} vertices: expected {expected} (both hands' templates)")]
    MeanMesh {
        /// Vertices of the mean mesh.
        len: usize,
        /// Vertices of both templates.
        expected: usize,
    },
    /// A triangulating network built without the training split's cameras.
    #[error(
        "a triangulating network (`fusion.triangulate`) needs the training split's cameras in the rig frame: build it from a dataset (`--data`)"
    )]
    MissingRig,
    /// `fusion.triangulate` without the image positions it triangulates.
    #[error("`fusion.triangulate` needs `fusion.image_position = true`: it triangulates the image positions")]
    TriangulateWithoutPositions,
    /// A triangulating network on a rig of another camera count than its image positions.
    #[error("`fusion.views` is {views}, the training split's rig has {cameras} cameras")]
    RigViews {
        /// `fusion.views`.
        views: usize,
        /// Cameras of the training split's rig.
        cameras: usize,
    },
    /// The parametric baseline built without its PCA shape space.
    #[error("the parametric baseline needs a PCA model fitted on training meshes")]
    MissingPca,
    /// Too few training meshes for the PCA components asked for.
    #[error(
        "PCA of {samples} meshes cannot give {components} components: expected more meshes than components (the PCA reads every {}th training sample)",
        crate::label_models::PCA_SAMPLE_EVERY
    )]
    PcaSamples {
        /// Meshes the PCA read.
        samples: usize,
        /// Components asked for.
        components: usize,
    },
    /// A PCA input mesh of the wrong size.
    #[error("PCA mesh {index} has {len} values: expected {expected} (the right hand's vertices × 3)")]
    PcaShape {
        /// Which mesh.
        index: usize,
        /// Its values.
        len: usize,
        /// The right hand's vertices × 3.
        expected: usize,
    },
    /// A parametric network configured for another number of components than its PCA has.
    #[error("the parametric baseline has {model} PCA components, its PCA model {pca}")]
    PcaComponents {
        /// `components` of the network's configuration.
        model: usize,
        /// Components of the PCA model.
        pca: usize,
    },
    /// The PCA's singular value decomposition did not converge.
    #[error("PCA's SVD failed: {0}")]
    Pca(String),
    /// A joint regressor asked for with no labelled meshes.
    #[error("a joint regressor needs at least one labelled mesh per hand")]
    JointSamples,
    /// A keypoint whose nearby vertices do not determine it.
    #[error("joint {joint}: the regressor's least-squares system is singular")]
    JointFit {
        /// The keypoint index.
        joint: usize,
    },
    /// Reading or writing a file of a run.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A JSON file of a run (or a line of `metrics.jsonl`) that does not parse.
    #[error("{}: invalid JSON{}", path.display(), line.map_or(String::new(), |l| format!(" on line {l}")))]
    Json {
        /// The file.
        path: PathBuf,
        /// The line, for JSON-lines files.
        line: Option<usize>,
        /// What failed.
        source: serde_json::Error,
    },
    /// Drawing `loss.png`.
    #[error("{path}: cannot plot the loss curve")]
    Plot {
        /// The image file.
        path: PathBuf,
        /// What failed.
        source: Cause,
    },
    /// Refining a predicted mesh.
    #[error("refinement")]
    Refine(#[from] handmesh::penetration::CollisionError),
    /// A run directory written by another run format.
    #[error(
        "{}: written by run format {found}, this synthgen reads format {expected} (targets and predictions in the rig frame of each frame, offsets from the training mean mesh, a right-hand PCA for the parametric baseline, each view's image position in the region features, the training split's rig in `rig.json`); train a new run with `synthgen model train --out NEW_DIR`",
        dir.display()
    )]
    RunFormat {
        /// The run directory.
        dir: PathBuf,
        /// Its format (`state.json`).
        found: u32,
        /// [`run_dir::RUN_FORMAT`].
        expected: u32,
    },
    /// Saving or loading weights or optimiser state.
    #[error("{path}: cannot save or load weights")]
    Record {
        /// The record file.
        path: PathBuf,
        /// What failed.
        source: Cause,
    },
    /// Writing a file atomically.
    #[error(transparent)]
    Write(#[from] dataset_spec::Error),
}

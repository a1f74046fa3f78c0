//! The dataset stage: how many frames, which task renders what, resuming safely in a
//! shared output directory, and the commands over a finished dataset (index, verify,
//! split). The on-disk format itself is the `dataset_spec` crate; this module decides what
//! goes where.
//!
//! - [`plan`]: [`parse_frames`] (`200`, `10k`, `1M`), [`DatasetPlan`] (frames cut into
//!   sequences; one sequence = one shard) and [`TaskAssignment`] (task `I` of `N` owns the
//!   sequences `s % N == I`; from flags, Slurm arrays or Kubernetes Indexed Jobs).
//! - [`args`]: [`DatasetArgs`], the clap flags `synthgen render` flattens.
//! - [`output`]: [`open_output`] creates `dataset.json` or refuses a directory that holds
//!   a different dataset, atomically even with many tasks at once; [`plan_work`] lists the
//!   shards to skip and to (re)render.
//! - [`index`]: the shard index of what is present, read in parallel.
//! - [`verify`]: format checks plus label sanity against the templates.
//! - [`split`]: deterministic train/test split by whole sequences.
//! - [`stats`]: counts over every frame's labels (joint angles, visibility, contact, scene)
//!   and their figure.

pub mod args;
mod error;
pub mod index;
pub mod output;
pub mod plan;
pub mod split;
pub mod stats;
pub mod verify;
mod work;

pub use args::DatasetArgs;
pub use error::{DatasetError, FieldDifference};
pub use output::{open_output, plan_work, DatasetDescription, OutputState, ResumeCheck, WorkPlan};
pub use plan::{parse_frames, DatasetPlan, TaskAssignment, TaskSource};
pub use split::{split_shards, Split, TestSize};
pub use verify::{verify_dataset, VerifyReport};
pub use work::{default_threads, map_parallel};

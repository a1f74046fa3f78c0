//! Tests of the dataset stage (`synthgen::dataset` and the index, verify, split and stats
//! commands) on tiny datasets written with `dataset_spec`'s writer, or by `render
//! --labels-only` where real labels are needed.

mod cli;
mod plan;
mod resume;
mod split;
mod stats;
mod util;

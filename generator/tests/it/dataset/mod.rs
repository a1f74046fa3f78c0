//! Tests of the dataset stage (`synthgen::dataset` and the index, verify and split
//! commands) on tiny datasets written with `dataset_spec`'s writer.

mod cli;
mod plan;
mod resume;
mod split;
mod util;

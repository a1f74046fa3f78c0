//! Writes a tiny but complete dataset (2 cameras, 16×12 PNG, 5 frames in 2 sequences of 3
//! and 2 frames, `splits/train.json` = sequence 0 and `splits/test.json` = sequence 1)
//! for readers in other languages to check against, e.g. the Python check:
//!
//! ```text
//! cargo run -p dataset_spec --example write_tiny_dataset -- /tmp/tiny
//! python tests/python/read_webdataset.py /tmp/tiny
//! ```
//!
//! The samples are the deterministic synthetic ones of `tests/common`; running it twice
//! gives byte-identical files.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::PathBuf;

use dataset_spec::{write_split, Counts};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root: PathBuf = std::env::args_os().nth(1).ok_or("usage: write_tiny_dataset OUTPUT_DIR")?.into();
    if root.join(dataset_spec::MANIFEST_FILE).exists() {
        return Err(format!("{} already holds a dataset; pass an empty or new directory", root.display()).into());
    }
    let (_, index) = common::write_dataset(&root, Counts::new(5, 3)?, common::TINY);
    write_split(&root, "train", &index.shardlist[..1])?;
    write_split(&root, "test", &index.shardlist[1..])?;
    println!("wrote {} samples in {} shards to {}", index.total_samples(), index.shardlist.len(), root.display());
    Ok(())
}

//! `synthgen split DIR --test 0.25 [--seed S]`: whole sequences to train and test.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use dataset_spec::{write_card, write_split, DatasetManifest, ShardEntry, ShardIndex, INDEX_FILE};
use synthgen::dataset::index::format_ranges;
use synthgen::dataset::{split_shards, DatasetError, TestSize};

/// Split the indexed shards into splits/train.json and splits/test.json (wids shard
/// lists, loadable with wids.ShardListDataset), assigning whole sequences, so no frame of
/// a test sequence is in train. The same seed and shards always give the same split.
#[derive(Debug, Args)]
pub struct SplitArgs {
    /// The dataset directory (holding dataset.json and shardindex.json).
    dir: PathBuf,
    /// Test share: a fraction in (0, 1) of the sequences (rounded to whole sequences),
    /// e.g. 0.25, or a whole number of sequences, e.g. 3.
    #[arg(long, value_parser = test_size)]
    test: TestSize,
    /// Seed of the assignment (default: the dataset's seed from dataset.json).
    #[arg(long)]
    seed: Option<u64>,
}

fn test_size(text: &str) -> Result<TestSize, String> {
    text.parse().map_err(|e: DatasetError| e.to_string())
}

pub fn run(args: SplitArgs) -> Result<()> {
    let root = &args.dir;
    let manifest = DatasetManifest::read(root).with_context(|| format!("{} is not a synthgen dataset", root.display()))?;
    let index_path = root.join(INDEX_FILE);
    if !index_path.exists() {
        return Err(DatasetError::NoIndex { root: root.clone() }.into());
    }
    let index = ShardIndex::read(&index_path)?;
    let missing = index.missing_sequences(&manifest.counts)?;
    let seed = args.seed.unwrap_or(manifest.seed);
    let split = split_shards(&index.shardlist, args.test, seed)?;
    let train = write_split(root, "train", &split.train)?;
    let test = write_split(root, "test", &split.test)?;
    let card = write_card(root)?;
    let describe = |entries: &[ShardEntry]| {
        let frames: u64 = entries.iter().map(|e| e.nsamples).sum();
        format!("{} sequences, {frames} frames", entries.len())
    };
    println!("seed {seed}");
    println!("train: {} -> {}", describe(&split.train), train.display());
    println!("test:  {} -> {}", describe(&split.test), test.display());
    println!("the dataset card names both: {}", card.display());
    if !missing.is_empty() {
        println!("not in the index, so in neither split ({}): {}", missing.len(), format_ranges(&missing));
    }
    Ok(())
}

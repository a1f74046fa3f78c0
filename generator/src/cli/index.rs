//! `synthgen index DIR`: read every shard present, write `shardindex.json` and the dataset
//! card (`README.md`, for Hugging Face `datasets`), report the dataset's totals and what is
//! missing.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;

use dataset_spec::{list_shards, write_card, Counts, DatasetManifest, IndexReport, ShardInfo, ShardListing, CARD_FILE, INDEX_FILE};
use synthgen::dataset::default_threads;
use synthgen::dataset::index::{format_ranges, index_shards};

use super::progress::bytes_bar;

/// Build shardindex.json (and the dataset card README.md) from the shards present and
/// report what is missing.
///
/// Reads every shard whole (MD5, sample count, tar framing), so the index lists only
/// complete, valid shards. Run it after all render tasks have finished; run it again
/// after re-rendering missing shards.
#[derive(Debug, Args)]
pub struct IndexArgs {
    /// The dataset directory (holding dataset.json).
    dir: PathBuf,
    /// Threads reading shards (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Exit with an error when any planned shard is missing or invalid (the index is
    /// written either way).
    #[arg(long)]
    require_complete: bool,
}

pub fn run(args: IndexArgs) -> Result<()> {
    let root = &args.dir;
    let manifest = DatasetManifest::read(root).with_context(|| format!("{} is not a synthgen dataset", root.display()))?;
    let counts = manifest.counts;
    let report = write_index(root, &counts, list_shards(root, &counts)?, &[], args.threads.unwrap_or_else(default_threads))?;

    let shards = report.index.shardlist.len();
    let frames = report.index.total_samples();
    let bytes: u64 = report.index.shardlist.iter().map(|e| e.filesize).sum();
    println!("wrote {} and {}", root.join(INDEX_FILE).display(), root.join(CARD_FILE).display());
    println!("shards: {shards} of {} ({frames} of {} frames, {:.1} MB)", counts.sequences, counts.frames, bytes as f64 / 1e6);
    if !report.missing.is_empty() {
        println!("missing sequences ({}): {}", report.missing.len(), format_ranges(&report.missing));
    }
    for error in &report.invalid {
        println!("invalid (will be re-rendered by a resumed run): {error}");
    }
    if !report.temporaries.is_empty() {
        println!("{} temporary files of interrupted writes (ignored; a resumed run removes them)", report.temporaries.len());
    }
    for path in &report.unexpected {
        println!("unexpected file: {}", path.display());
    }
    if args.require_complete && !report.is_complete() {
        bail!("{} of {} shards are missing or invalid", report.missing.len(), counts.sequences);
    }
    Ok(())
}

/// Reads every shard of `listing` but those `written` describes (with a progress bar) and
/// writes `shardindex.json` of the valid ones, then the dataset card that names them.
pub(super) fn write_index(root: &Path, counts: &Counts, listing: ShardListing, written: &[ShardInfo], threads: usize) -> Result<IndexReport> {
    let bar = bytes_bar(listing.bytes(), "indexing");
    let report = index_shards(root, counts, listing, written, threads, &|bytes: u64| bar.inc(bytes))?;
    bar.finish_and_clear();
    report.index.write(&root.join(INDEX_FILE))?;
    write_card(root)?;
    Ok(report)
}

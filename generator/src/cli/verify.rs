//! `synthgen verify DIR`: check a dataset against its index, its format and its templates.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args;

use synthgen::dataset::{default_threads, verify_dataset};

use super::progress::bytes_bar;

/// Verify every shard: checksums and sizes against shardindex.json, every sample
/// complete, images decodable, arrays of the right shape and finite, labels plausible
/// against the templates (hand size, edge stretch, keypoints near their hand, key numbers).
///
/// Prints a summary; exits non-zero naming each bad shard and sample.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The dataset directory (holding dataset.json and shardindex.json).
    dir: PathBuf,
    /// Threads checking shards (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(args: VerifyArgs) -> Result<()> {
    let start = Instant::now();
    let total: u64 = dataset_spec::ShardIndex::read(&args.dir.join(dataset_spec::INDEX_FILE))
        .map(|index| index.shardlist.iter().map(|e| e.filesize).sum())
        .unwrap_or(0);
    let bar = bytes_bar(total, "verifying");
    let report = verify_dataset(&args.dir, args.threads.unwrap_or_else(default_threads), &|bytes: u64| bar.inc(bytes))?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "checked {} shards, {} samples, {:.1} MB in {seconds:.1} s ({:.1} MB/s)",
        report.shards_checked,
        report.samples_checked,
        report.bytes as f64 / 1e6,
        report.bytes as f64 / 1e6 / seconds.max(1e-9)
    );
    if report.is_ok() {
        println!("OK");
        return Ok(());
    }
    for problem in &report.problems {
        println!("problem: {}", problem.message);
    }
    if report.problems_omitted > 0 {
        println!("… and {} more problems in the same shards", report.problems_omitted);
    }
    let bad = report.bad_shards();
    if !bad.is_empty() {
        println!("bad shards ({}): {}", bad.len(), bad.join(", "));
    }
    bail!("verification failed: {} problems, {} bad shards", report.problems.len() + report.problems_omitted, bad.len())
}

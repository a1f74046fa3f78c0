//! Indexing the shards present in a dataset directory, in parallel, with progress.
//!
//! The pieces are `dataset_spec`'s ([`list_shards`](dataset_spec::list_shards), [`read_shard`],
//! [`IndexReport::from_reads`]; its `build_index` reads one shard after another and reports
//! nothing while it works): at the paper's scale (1000 shards of hundreds of MB) reading is
//! the whole cost, so this reads shards on several threads and reports each one as it is done,
//! and does not read again the shards whose writers' facts it is given (the render that has
//! just written them: reading them back was a twentieth of a labels-only run).

use std::collections::HashMap;
use std::path::Path;

use dataset_spec::{check_sample_count, read_shard, Counts, IndexReport, ShardInfo, ShardListing};

use super::{map_parallel, DatasetError};

/// Reads every shard of `listing` whole on `threads` threads, calling `on_shard(bytes)` as
/// each finishes, and returns the report: the index of the valid shards, the missing
/// sequences, the invalid shards. A shard of `written` (what its writer returned) whose file
/// still has that size is taken as written, not read.
pub fn index_shards(
    root: &Path,
    counts: &Counts,
    listing: ShardListing,
    written: &[ShardInfo],
    threads: usize,
    on_shard: &(dyn Fn(u64) + Sync),
) -> Result<IndexReport, DatasetError> {
    // By sequence: a render of a million one-frame sequences would otherwise scan them all per shard.
    let written: HashMap<u32, &ShardInfo> = written.iter().map(|info| (info.sequence, info)).collect();
    let reads = map_parallel(&listing.shards, threads, |&(sequence, size)| {
        let read = match written.get(&sequence).filter(|info| info.size == size) {
            Some(&info) => check_sample_count(root, counts, info.clone()),
            None => read_shard(root, counts, sequence),
        };
        on_shard(size);
        read
    });
    Ok(IndexReport::from_reads(counts, listing, reads)?)
}

/// Formats sorted sequence numbers compactly: `0-3, 7, 9-10`.
pub fn format_ranges(sequences: &[u32]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sequences.len() {
        let start = sequences[i];
        let mut end = start;
        while i + 1 < sequences.len() && sequences[i + 1] == end + 1 {
            i += 1;
            end = sequences[i];
        }
        parts.push(if start == end { start.to_string() } else { format!("{start}-{end}") });
        i += 1;
    }
    parts.join(", ")
}

//! Indexing the shards present in a dataset directory, in parallel, with progress.
//!
//! The result is `dataset_spec`'s [`IndexReport`] with the same meaning as its
//! `build_index` (which reads the shards one after another and reports nothing while it
//! works): at the paper's scale (1000 shards of hundreds of MB) reading is the whole cost,
//! so this reads shards on several threads and reports each one as it is done.

use std::path::Path;

use dataset_spec::{
    parse_shard_file_name, shard_path, Counts, Error, ErrorKind, IndexReport, ShardIndex, ShardInfo, ShardReader,
    SHARDS_DIR,
};

use super::{map_parallel, DatasetError};

/// The shards under `root/shards/` sorted into candidates (shard names of planned
/// sequences, with their sizes), temporaries and unexpected files.
pub struct ShardListing {
    /// `(sequence, file size)` of files named like a shard of a planned sequence, ascending.
    pub shards: Vec<(u32, u64)>,
    /// Temporary files of interrupted writes (`.NAME.XXXXXX.partial`, see SPEC.md).
    pub temporaries: Vec<std::path::PathBuf>,
    /// Everything else, including shards of sequences beyond the counts.
    pub unexpected: Vec<std::path::PathBuf>,
}

impl ShardListing {
    /// Total bytes of the candidate shards.
    pub fn bytes(&self) -> u64 {
        self.shards.iter().map(|&(_, size)| size).sum()
    }
}

/// Lists `root/shards/` (an absent directory is empty).
pub fn list_shards(root: &Path, counts: &Counts) -> Result<ShardListing, DatasetError> {
    let dir = root.join(SHARDS_DIR);
    let mut listing = ShardListing { shards: Vec::new(), temporaries: Vec::new(), unexpected: Vec::new() };
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(listing),
        Err(e) => return Err(DatasetError::io(&dir, "cannot list the shards", e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(&dir, "cannot list the shards", e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        match parse_shard_file_name(&name).filter(|&s| counts.frames_in_sequence(s).is_some()) {
            Some(sequence) => {
                let size = entry.metadata().map_err(|e| DatasetError::io(&path, "cannot inspect the shard", e))?.len();
                listing.shards.push((sequence, size));
            }
            // SPEC.md: temporary files start with '.' and end with ".partial".
            None if name.starts_with('.') && name.ends_with(".partial") => listing.temporaries.push(path),
            None => listing.unexpected.push(path),
        }
    }
    listing.shards.sort_unstable();
    listing.temporaries.sort();
    listing.unexpected.sort();
    Ok(listing)
}

/// Reads every shard of `listing` whole on `threads` threads (MD5, sample count, tar
/// framing, keys), calling `on_shard(bytes)` as each finishes, and returns the report:
/// the index of the valid shards, the missing sequences, the invalid shards.
pub fn index_shards(
    root: &Path,
    counts: &Counts,
    listing: ShardListing,
    threads: usize,
    on_shard: &(dyn Fn(u64) + Sync),
) -> Result<IndexReport, DatasetError> {
    let read = |&(sequence, size): &(u32, u64)| -> Result<ShardInfo, Error> {
        let path = shard_path(root, sequence);
        let result = ShardReader::open(&path).and_then(ShardReader::finish);
        on_shard(size);
        let info = result?;
        let frames = counts.frames_in_sequence(sequence).expect("listed shards are of planned sequences");
        if info.nsamples != u64::from(frames) {
            let kind = ErrorKind::SampleCount { expected: frames.into(), found: info.nsamples, source_of_truth: "dataset.json counts" };
            return Err(Error::from(kind).in_file(&path));
        }
        Ok(info)
    };
    let mut index = ShardIndex::new("synthgen", Vec::new());
    let mut invalid = Vec::new();
    for result in map_parallel(&listing.shards, threads, read) {
        match result {
            Ok(info) => index.shardlist.push(info.index_entry()),
            Err(e) => invalid.push(e),
        }
    }
    let missing = index.missing_sequences(counts)?;
    Ok(IndexReport { index, missing, invalid, temporaries: listing.temporaries, unexpected: listing.unexpected })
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

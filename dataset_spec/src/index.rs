//! `shardindex.json` and split files, in the layout of webdataset's `wids` shard index
//! (`{"__kind__": "wids-shard-index-v1", "wids_version": 1, "shardlist": [...]}`), so
//! that `wids.ShardListDataset("data/shardindex.json")` loads a dataset or a split as is.
//!
//! wids resolves each `url` against the directory of the JSON file that lists it: the
//! index at the dataset root lists `shards/seq-NNNNNN.tar`, a split in `splits/` lists
//! `../shards/seq-NNNNNN.tar`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind};
use crate::fsutil;
use crate::key::{parse_shard_file_name, SHARDS_DIR};
use crate::manifest::Counts;
use crate::shard::{shard_path, ShardInfo, ShardReader};

/// The index file at the dataset root.
pub const INDEX_FILE: &str = "shardindex.json";
/// The directory, relative to the dataset root, of split files (`splits/train.json`).
pub const SPLITS_DIR: &str = "splits";
/// The `__kind__` of a wids shard index.
pub const WIDS_KIND: &str = "wids-shard-index-v1";
/// The `wids_version` of a wids shard index.
pub const WIDS_VERSION: u32 = 1;

/// One shard in a shard list.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// Path of the shard relative to the directory of the JSON file listing it.
    pub url: String,
    /// Number of samples in the shard.
    pub nsamples: u64,
    /// Size of the shard file in bytes.
    pub filesize: u64,
    /// MD5 of the shard file, lowercase hex.
    pub md5sum: String,
}

impl ShardEntry {
    /// The sequence of the shard, checking that `url` is `shards/seq-NNNNNN.tar` (in the
    /// index) or `../shards/seq-NNNNNN.tar` (in a split).
    pub fn sequence(&self) -> Result<u32, Error> {
        let bad = || ErrorKind::BadShardUrl {
            url: self.url.clone(),
            expected: format!("{SHARDS_DIR}/seq-<6 digits>.tar or ../{SHARDS_DIR}/seq-<6 digits>.tar"),
        };
        let rest = self.url.strip_prefix("../").unwrap_or(&self.url);
        let name = rest.strip_prefix(SHARDS_DIR).and_then(|r| r.strip_prefix('/')).ok_or_else(bad)?;
        Ok(parse_shard_file_name(name).ok_or_else(bad)?)
    }

    /// The shard's path, given the directory of the JSON file that lists it.
    pub fn path(&self, listing_dir: &Path) -> PathBuf {
        listing_dir.join(&self.url)
    }
}

/// A wids shard index: the dataset's `shardindex.json` or a split file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardIndex {
    /// Always [`WIDS_KIND`].
    #[serde(rename = "__kind__")]
    pub kind: String,
    /// Always [`WIDS_VERSION`].
    pub wids_version: u32,
    /// `"synthgen"` for the index, the split name for a split.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The shards, in sequence order.
    pub shardlist: Vec<ShardEntry>,
}

impl ShardIndex {
    /// An index named `name` over `shardlist`.
    pub fn new(name: &str, shardlist: Vec<ShardEntry>) -> Self {
        ShardIndex { kind: WIDS_KIND.to_owned(), wids_version: WIDS_VERSION, name: Some(name.to_owned()), shardlist }
    }

    /// Reads and checks an index or split file.
    pub fn read(path: &Path) -> Result<Self, Error> {
        let bytes = fsutil::read(path)?;
        let index: ShardIndex = serde_json::from_slice(&bytes).map_err(|e| Error::from(ErrorKind::Json(e)).in_file(path))?;
        let not_index = |detail: String| Error::from(ErrorKind::NotAShardIndex { detail }).in_file(path);
        if index.kind != WIDS_KIND {
            return Err(not_index(format!("__kind__ is {:?}, expected {WIDS_KIND:?}", index.kind)));
        }
        if index.wids_version != WIDS_VERSION {
            return Err(not_index(format!("wids_version is {}, expected {WIDS_VERSION}", index.wids_version)));
        }
        for entry in &index.shardlist {
            entry.sequence().map_err(|e| e.in_file(path))?;
        }
        Ok(index)
    }

    /// Writes the index as pretty JSON, atomically.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let mut bytes = serde_json::to_vec_pretty(self).map_err(|e| Error::from(ErrorKind::Json(e)).in_file(path))?;
        bytes.push(b'\n');
        fsutil::write_atomic(path, &bytes)
    }

    /// Total samples over all shards.
    pub fn total_samples(&self) -> u64 {
        self.shardlist.iter().map(|e| e.nsamples).sum()
    }

    /// The sequences of `counts` that no entry lists, in order.
    pub fn missing_sequences(&self, counts: &Counts) -> Result<Vec<u32>, Error> {
        let listed = self.shardlist.iter().map(ShardEntry::sequence).collect::<Result<std::collections::BTreeSet<_>, _>>()?;
        Ok((0..counts.sequences).filter(|s| !listed.contains(s)).collect())
    }
}

/// What [`build_index`] found in `shards/`.
#[derive(Debug)]
pub struct IndexReport {
    /// The shards that are present, readable and of the expected sample count, in
    /// sequence order, ready to be written as `shardindex.json`.
    pub index: ShardIndex,
    /// Expected sequences without a valid shard (absent or listed in `invalid`): the ones
    /// a resumed run must (re)render.
    pub missing: Vec<u32>,
    /// Shards that could not be read to the end or hold the wrong number of samples.
    pub invalid: Vec<Error>,
    /// Temporary files of interrupted writes (`.seq-NNNNNN.tar.XXXXXX.partial`); ignored.
    pub temporaries: Vec<PathBuf>,
    /// Other files in `shards/`, including shards of sequences beyond `counts`.
    pub unexpected: Vec<PathBuf>,
}

impl IndexReport {
    /// Whether every expected shard is present and valid.
    pub fn is_complete(&self) -> bool {
        self.missing.is_empty()
    }
}

/// The files under `root/shards/` sorted into candidates (shard names of sequences of
/// `counts`, with their sizes), temporaries and unexpected files.
#[derive(Debug, Default)]
pub struct ShardListing {
    /// `(sequence, file size)` of files named like a shard of a planned sequence, ascending.
    pub shards: Vec<(u32, u64)>,
    /// Temporary files of interrupted writes (`.NAME.XXXXXX.partial`).
    pub temporaries: Vec<PathBuf>,
    /// Everything else, including shards of sequences beyond the counts.
    pub unexpected: Vec<PathBuf>,
}

impl ShardListing {
    /// Total bytes of the candidate shards.
    pub fn bytes(&self) -> u64 {
        self.shards.iter().map(|&(_, size)| size).sum()
    }
}

/// Lists `root/shards/` (an absent directory is empty).
pub fn list_shards(root: &Path, counts: &Counts) -> Result<ShardListing, Error> {
    let dir = root.join(SHARDS_DIR);
    let mut listing = ShardListing::default();
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(listing),
        Err(e) => return Err(Error::io(&dir, e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(&dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        match parse_shard_file_name(&name).filter(|&s| counts.frames_in_sequence(s).is_some()) {
            Some(sequence) => listing.shards.push((sequence, entry.metadata().map_err(|e| Error::io(&path, e))?.len())),
            None if fsutil::is_temp_name(&name) => listing.temporaries.push(path),
            None => listing.unexpected.push(path),
        }
    }
    listing.shards.sort_unstable();
    listing.temporaries.sort();
    listing.unexpected.sort();
    Ok(listing)
}

/// Reads the shard of `sequence` whole (MD5, sample count, tar framing, keys) and checks its
/// sample count against `counts`.
pub fn read_shard(root: &Path, counts: &Counts, sequence: u32) -> Result<ShardInfo, Error> {
    let info = ShardReader::open(&shard_path(root, sequence)).and_then(ShardReader::finish)?;
    check_sample_count(root, counts, info)
}

/// `info`, the facts of a shard under `root` (read, or kept by the [`ShardWriter`](crate::ShardWriter)
/// that wrote it), if its sample count is the one `counts` gives its sequence.
pub fn check_sample_count(root: &Path, counts: &Counts, info: ShardInfo) -> Result<ShardInfo, Error> {
    // A sequence beyond the counts should have no shard at all.
    let frames = counts.frames_in_sequence(info.sequence).unwrap_or(0);
    if info.nsamples != u64::from(frames) {
        let kind = ErrorKind::SampleCount { expected: frames.into(), found: info.nsamples, source_of_truth: "dataset.json counts" };
        return Err(Error::from(kind).in_file(&shard_path(root, info.sequence)));
    }
    Ok(info)
}

impl IndexReport {
    /// The report of `listing` from the [`read_shard`] result of each of its shards, in order.
    pub fn from_reads(counts: &Counts, listing: ShardListing, reads: impl IntoIterator<Item = Result<ShardInfo, Error>>) -> Result<Self, Error> {
        let mut index = ShardIndex::new("synthgen", Vec::new());
        let mut invalid = Vec::new();
        for read in reads {
            match read {
                Ok(info) => index.shardlist.push(info.index_entry()),
                Err(e) => invalid.push(e),
            }
        }
        let missing = index.missing_sequences(counts)?;
        Ok(IndexReport { index, missing, invalid, temporaries: listing.temporaries, unexpected: listing.unexpected })
    }
}

/// Builds the index from the shards present under `root/shards/`, reading them one after
/// another with [`read_shard`]. Writes nothing; write `report.index` to
/// `root/shardindex.json` to publish it. (synthgen's `index` reads shards in parallel, from
/// the same pieces.)
pub fn build_index(root: &Path, counts: &Counts) -> Result<IndexReport, Error> {
    let listing = list_shards(root, counts)?;
    let reads: Vec<_> = listing.shards.iter().map(|&(sequence, _)| read_shard(root, counts, sequence)).collect();
    IndexReport::from_reads(counts, listing, reads)
}

/// The wids shard list of the dataset at `root`: `splits/{name}.json` for a split, else
/// `shardindex.json` (every shard). Its entries' urls are relative to its own directory.
pub fn listing_path(root: &Path, split: Option<&str>) -> PathBuf {
    match split {
        Some(name) => root.join(SPLITS_DIR).join(format!("{name}.json")),
        None => root.join(INDEX_FILE),
    }
}

/// Writes `root/splits/{name}.json`, a wids shard list of `entries` (index entries, urls
/// relative to the root) rebased to the `splits/` directory. Returns the file's path.
pub fn write_split(root: &Path, name: &str, entries: &[ShardEntry]) -> Result<PathBuf, Error> {
    let valid = !name.is_empty() && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if !valid {
        return Err(ErrorKind::BadSplitName { name: name.to_owned() }.into());
    }
    let shardlist = entries
        .iter()
        .map(|entry| {
            entry.sequence()?;
            let url = match entry.url.strip_prefix("../") {
                Some(_) => entry.url.clone(),
                None => format!("../{}", entry.url),
            };
            Ok(ShardEntry { url, ..entry.clone() })
        })
        .collect::<Result<Vec<_>, Error>>()?;
    let path = listing_path(root, Some(name));
    ShardIndex::new(name, shardlist).write(&path)?;
    Ok(path)
}

//! Environment maps from Poly Haven's public API (every asset CC0): which maps there are, the
//! file of each at a resolution and format, and a record of where every fetched map came from.
//!
//! The API answers `GET /assets?t=hdris[&c=CATEGORY]` with an object of maps by id (name,
//! authors, categories, …) and `GET /files/{id}` with, under `hdri`, every resolution's
//! formats (URL, MD5, size). Downloads go through [`crate::download`] (verified, resumable,
//! retried); this module only says what to fetch and writes the record.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::download::{Checksum, Download, DownloadError, Downloader};

/// Poly Haven's API.
pub const API: &str = "https://api.polyhaven.com";

/// The record of fetched maps, beside them in the output directory.
pub const RECORD: &str = "polyhaven.json";

/// Why the maps cannot be listed.
#[derive(Debug, thiserror::Error)]
pub enum PolyHavenError {
    /// A request to the API failed (an HTTP error status, or a transport error after the
    /// retries), or the record could not be read or written.
    #[error(transparent)]
    Download(#[from] DownloadError),
    /// An API answer that does not parse as the expected JSON, or lists a map id that is not a
    /// plain file name.
    #[error("{url}: the answer is not what Poly Haven's API returns ({problem})")]
    Answer {
        /// The API URL that gave the answer.
        url: String,
        /// The JSON parse error, or which map id is refused.
        problem: String,
    },
    /// The map has no file at the resolution and format asked for.
    #[error("{url}: map `{id}` has no {resolution} {format} file (it has: {available})")]
    NoFile {
        /// The `/files/{id}` URL that was asked.
        url: String,
        /// The map's Poly Haven id.
        id: String,
        /// The resolution asked for, e.g. `4k`.
        resolution: String,
        /// The format asked for, `hdr` or `exr`.
        format: String,
        /// Every `resolution format` pair the map does have, comma-separated.
        available: String,
    },
    /// The listing is empty: no maps at all, or none in the category.
    #[error("no map{} is listed by {url}", category.as_ref().map(|c| format!(" of category `{c}`")).unwrap_or_default())]
    NoMaps {
        /// The `/assets` URL that was asked.
        url: String,
        /// The category asked for, if any.
        category: Option<String>,
    },
    /// The record file in the output directory exists but is not a record of fetched maps.
    #[error("{}: not a record of fetched maps ({problem}); move it away to start a new one", path.display())]
    Record {
        /// The record file, [`RECORD`] in the output directory.
        path: PathBuf,
        /// The JSON parse error.
        problem: String,
    },
}

/// What `GET /assets` says of one map.
#[derive(Clone, Debug, Deserialize)]
pub struct ListedMap {
    /// The map's display name (e.g. "Abandoned Bakery"); empty where the API gives none.
    #[serde(default)]
    pub name: String,
    /// Author name → what they did.
    #[serde(default)]
    pub authors: BTreeMap<String, String>,
}

/// One map to fetch: its id, listing and file.
#[derive(Clone, Debug)]
pub struct MapFile {
    /// Poly Haven's id of the map, a plain lowercase name such as `abandoned_bakery`.
    pub id: String,
    /// What the listing said of the map, kept for the record.
    pub listed: ListedMap,
    /// The name in the output directory: `{id}_{resolution}.{format}`, as Poly Haven names
    /// its files.
    pub file_name: String,
    /// The file's download URL.
    pub url: String,
    /// The file's MD5 as the API lists it, hex; the download is checked against it.
    pub md5: String,
    /// The file's size in bytes as the API lists it.
    pub size: u64,
}

impl MapFile {
    /// The verified download of this file into `dir`.
    pub fn download(&self, dir: &Path) -> Download {
        Download { url: self.url.clone(), dest: dir.join(&self.file_name), checksum: Checksum::Md5(self.md5.clone()), size: Some(self.size) }
    }
}

#[derive(Deserialize)]
struct FileEntry {
    url: String,
    md5: String,
    size: u64,
}

/// The ids of the listed maps, sorted (so that `--count N` takes the same N on every run),
/// with their listings: every map, or those of `category`.
pub fn list(downloader: &Downloader, api: &str, category: Option<&str>) -> Result<Vec<(String, ListedMap)>, PolyHavenError> {
    let mut url = format!("{}/assets?t=hdris", api.trim_end_matches('/'));
    if let Some(c) = category {
        url.push_str(&format!("&c={c}"));
    }
    let maps: BTreeMap<String, ListedMap> = parse(&url, &downloader.get_text(&url)?)?;
    if maps.is_empty() {
        return Err(PolyHavenError::NoMaps { url, category: category.map(str::to_owned) });
    }
    for id in maps.keys() {
        check_id(&url, id)?;
    }
    Ok(maps.into_iter().collect())
}

/// The file of map `id` at `resolution` (`1k` …) in `format` (`hdr` or `exr`).
pub fn file(downloader: &Downloader, api: &str, id: &str, listed: ListedMap, resolution: &str, format: &str) -> Result<MapFile, PolyHavenError> {
    let url = format!("{}/files/{id}", api.trim_end_matches('/'));
    #[derive(Deserialize)]
    struct Files {
        hdri: BTreeMap<String, BTreeMap<String, FileEntry>>,
    }
    let files: Files = parse(&url, &downloader.get_text(&url)?)?;
    let Some(entry) = files.hdri.get(resolution).and_then(|formats| formats.get(format)) else {
        let available = files.hdri.iter().flat_map(|(r, formats)| formats.keys().map(move |f| format!("{r} {f}"))).collect::<Vec<_>>().join(", ");
        return Err(PolyHavenError::NoFile { url, id: id.to_owned(), resolution: resolution.to_owned(), format: format.to_owned(), available });
    };
    Ok(MapFile {
        id: id.to_owned(),
        listed,
        file_name: format!("{id}_{resolution}.{format}"),
        url: entry.url.clone(),
        md5: entry.md5.clone(),
        size: entry.size,
    })
}

fn parse<T: for<'de> Deserialize<'de>>(url: &str, text: &str) -> Result<T, PolyHavenError> {
    serde_json::from_str(text).map_err(|e| PolyHavenError::Answer { url: url.to_owned(), problem: e.to_string() })
}

/// Ids become file names: anything but lowercase ASCII letters, digits, `_` and `-` is refused
/// rather than written as a path.
fn check_id(url: &str, id: &str) -> Result<(), PolyHavenError> {
    let fine = !id.is_empty() && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    match fine {
        true => Ok(()),
        false => Err(PolyHavenError::Answer { url: url.to_owned(), problem: format!("map id {id:?} is not a plain name") }),
    }
}

/// Where one fetched map came from, as the record keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordEntry {
    /// Poly Haven's id of the map.
    pub id: String,
    /// The map's display name.
    pub name: String,
    /// The map's page.
    pub source: String,
    /// The file's download URL.
    pub url: String,
    /// The file's MD5, hex, as listed and verified.
    pub md5: String,
    /// The file's size in bytes.
    pub size: u64,
    /// Author name → what they did, as listed, for attribution.
    pub authors: BTreeMap<String, String>,
    /// SPDX identifier of the licence: always `CC0-1.0`, Poly Haven's licence for every asset.
    pub licence: String,
}

impl RecordEntry {
    /// The entry of a fetched map: its listing, file and page, under CC0.
    pub fn new(map: &MapFile) -> Self {
        Self {
            id: map.id.clone(),
            name: map.listed.name.clone(),
            source: format!("https://polyhaven.com/a/{}", map.id),
            url: map.url.clone(),
            md5: map.md5.clone(),
            size: map.size,
            authors: map.listed.authors.clone(),
            licence: "CC0-1.0".into(),
        }
    }
}

/// The record of `dir` (file name → entry): what earlier fetches wrote, empty if none.
pub fn read_record(dir: &Path) -> Result<BTreeMap<String, RecordEntry>, PolyHavenError> {
    let path = dir.join(RECORD);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| PolyHavenError::Record { path, problem: e.to_string() }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(BTreeMap::new()),
        Err(source) => Err(DownloadError::Io { path, source }.into()),
    }
}

/// Writes the record of `dir` atomically.
pub fn write_record(dir: &Path, record: &BTreeMap<String, RecordEntry>) -> Result<PathBuf, PolyHavenError> {
    let path = dir.join(RECORD);
    let text = serde_json::to_string_pretty(record).expect("the record serialises");
    dataset_spec::write_atomic(&path, text.as_bytes()).map_err(DownloadError::from)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_that_are_not_plain_names_are_refused() {
        for id in ["abandoned_bakery", "8k-test"] {
            check_id("u", id).unwrap();
        }
        for id in ["", "../etc", "a/b", "Caps", "dot.hdr"] {
            assert!(check_id("u", id).is_err(), "{id:?}");
        }
    }
}

//! One error type for the whole format: *where* ([`Location`]: file, sample key, member)
//! plus *what* ([`ErrorKind`]).
//!
//! Keeping the place apart from the kind lets the low-level codecs (which only know the
//! bytes) report a kind, the [`Sample`](crate::Sample) accessors add the key and member,
//! and the shard reader or `verify` add the shard path, without a variant per combination.
//! `Display` prints the place and the kind; the underlying cause (an `io::Error`, an image
//! decoder error, …) is the `source()`, so `anyhow`'s `{:#}` prints the whole chain.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::{Member, SampleKey};

/// Where an [`Error`] happened. Every part is optional: a bad `dataset.json` has only a
/// file, a NaN in `verts.npy` found while verifying has all three.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Location {
    /// The shard, index, manifest or template file.
    pub file: Option<PathBuf>,
    /// The sample, when the error concerns one.
    pub key: Option<SampleKey>,
    /// The member of that sample, when the error concerns one.
    pub member: Option<Member>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::with_capacity(3);
        if let Some(file) = &self.file {
            parts.push(file.display().to_string());
        }
        if let Some(key) = &self.key {
            parts.push(format!("sample {key}"));
        }
        if let Some(member) = &self.member {
            parts.push(format!("member {member}"));
        }
        f.write_str(&parts.join(", "))
    }
}

/// What went wrong. Messages say what was found and what the format expects.
#[derive(Debug, thiserror::Error)]
pub enum ErrorKind {
    /// Reading or writing a file failed.
    #[error("I/O error")]
    Io(#[source] std::io::Error),
    /// A sample key does not have the form `sNNNNNNfNNNN`.
    #[error("bad sample key {text:?}: {reason} (expected s<6 digits>f<4 digits>, e.g. s000123f0042)")]
    BadKey {
        /// The text that was parsed as a key.
        text: String,
        /// Which part of the form it breaks.
        reason: &'static str,
    },
    /// A member name (the part of a tar entry name after the key's dot) is not one the
    /// format defines.
    #[error("bad member name {name:?}: {reason}")]
    BadMemberName {
        /// The member name as found (the whole entry name when it has no dot).
        name: String,
        /// Why it is not a member name, and what the format allows there.
        reason: String,
    },
    /// A shard file name is not `seq-NNNNNN.tar`.
    #[error("bad shard file name {name:?} (expected seq-<6 digits>.tar)")]
    BadShardName {
        /// The file name (without its directory).
        name: String,
    },
    /// A tar header is damaged (bad checksum, unparsable field).
    #[error("corrupt tar header at byte {offset}{}: {detail}", after_text(.after))]
    CorruptTar {
        /// Byte offset of the damaged 512-byte header block from the start of the shard.
        offset: u64,
        /// Name of the last entry read intact before it; `None` when the first header is damaged.
        after: Option<String>,
        /// What is wrong with the header.
        detail: String,
    },
    /// A tar entry that is not a regular file, or whose name has a directory part.
    #[error("unsupported tar entry {name:?} at byte {offset}: {detail}")]
    UnsupportedEntry {
        /// The entry's name as stored in its header.
        name: String,
        /// Byte offset of the entry's header block from the start of the shard.
        offset: u64,
        /// Why the entry is not allowed (its type, or the directory part of its name).
        detail: String,
    },
    /// The shard ends before its data or its end-of-archive blocks do.
    #[error("truncated shard: {detail} at byte {offset}")]
    Truncated {
        /// Byte offset from the start of the shard where the file ends early (or where
        /// reading stopped).
        offset: u64,
        /// What was being read when the data ran out.
        detail: String,
    },
    /// The shard's tar stream continues with non-zero bytes after the end-of-archive marker.
    #[error("non-zero data after the end-of-archive marker at byte {offset}")]
    TrailingData {
        /// Byte offset of the first non-zero byte from the start of the shard.
        offset: u64,
    },
    /// Samples are out of order, repeated, or from another sequence.
    #[error("unexpected sample {found}: expected {expected} next (a shard holds frames 0, 1, 2, … of its own sequence, in order)")]
    UnexpectedKey {
        /// The key the next sample must have: the shard's sequence and the next frame number.
        expected: SampleKey,
        /// The key the sample has.
        found: SampleKey,
    },
    /// The same member appears twice in one sample.
    #[error("member appears twice in the sample")]
    DuplicateMember,
    /// A member that every sample of this dataset must have is absent.
    #[error("member is missing")]
    MissingMember,
    /// A member that the dataset's member list does not contain.
    #[error("member is not in the dataset's member list {expected:?}")]
    UnexpectedMember {
        /// The member names every sample of the dataset has (the member list, by name).
        expected: Vec<String>,
    },
    /// A `.npy` payload could not be parsed.
    #[error("cannot parse .npy data")]
    Npy(#[source] std::io::Error),
    /// An array has the wrong element type.
    #[error("array dtype is {found:?}, expected {expected:?}")]
    ArrayDtype {
        /// The NumPy type string the member needs (`<f4` or `<i4`).
        expected: &'static str,
        /// The type string in the `.npy` header.
        found: String,
    },
    /// An array has the wrong shape.
    #[error("array shape is {found:?}, expected {expected}")]
    ArrayShape {
        /// The shape the array needs, written like `[2, 4023, 3]` (`*` for an axis of any length).
        expected: String,
        /// The shape it has (for a depth map: the number of values, as one axis).
        found: Vec<u64>,
    },
    /// An array is stored in Fortran order.
    #[error("array is in Fortran order, expected C order")]
    ArrayOrder,
    /// An array holds a NaN or an infinity.
    #[error("array element {index} (flat, C order) is {value}, expected a finite number")]
    NonFinite {
        /// Position of the first such element in the flattened array (C order).
        index: usize,
        /// The element's value.
        value: f32,
    },
    /// An index array refers past the end of what it indexes.
    #[error("array element {index} (flat, C order) is {value}, expected 0 <= value < {bound}")]
    IndexOutOfRange {
        /// Position of the first bad element in the flattened array (C order).
        index: usize,
        /// The element's value (negative values are out of range too).
        value: i64,
        /// How many items it may index: valid values are `0..bound`.
        bound: usize,
    },
    /// Encoding or decoding a PNG/JPEG failed.
    #[error("PNG/JPEG codec error")]
    Image(#[source] image::ImageError),
    /// An image decoded, but with the wrong pixel type.
    #[error("image has pixel type {found}, expected {expected}")]
    ImageType {
        /// The pixel type the member needs (`Rgb8` or `L8`).
        expected: &'static str,
        /// The pixel type the decoder produced.
        found: String,
    },
    /// Images of one camera (RGB, depth, mask) disagree in size. (A [`DepthMap`](crate::DepthMap)
    /// whose values do not fill its stated size is an [`ArrayShape`](ErrorKind::ArrayShape) error.)
    #[error("image is {found_width}x{found_height}, expected {width}x{height}")]
    ImageSize {
        /// Width in pixels of the camera's first image (in member name order).
        width: u32,
        /// Height in pixels of the camera's first image.
        height: u32,
        /// Width in pixels of this image.
        found_width: u32,
        /// Height in pixels of this image.
        found_height: u32,
    },
    /// A mask pixel other than 0 (background), 1 (left hand), 2 (right hand), 3 (left arm),
    /// 4 (right arm), 5 (torso).
    #[error("mask pixel ({x}, {y}) is {value}, expected 0 (background), 1 (left hand), 2 (right hand), 3 (left arm), 4 (right arm) or 5 (torso)")]
    MaskValue {
        /// Column of the first such pixel, in pixels from the left.
        x: u32,
        /// Row of that pixel, in pixels from the top.
        y: u32,
        /// Its value.
        value: u8,
    },
    /// Encoding or decoding an OpenEXR file failed.
    #[error("OpenEXR codec error")]
    Exr(#[source] exr::error::Error),
    /// A depth EXR does not have exactly one float32 channel named `Z`.
    #[error("depth EXR has channels {found:?}, expected exactly one float32 channel \"Z\"")]
    DepthChannels {
        /// The names of the file's channels.
        found: Vec<String>,
    },
    /// A depth pixel that is negative, NaN or infinite.
    #[error("depth pixel ({x}, {y}) is {value}, expected a finite depth >= 0 m (0 = no surface)")]
    DepthValue {
        /// Column of the first such pixel, in pixels from the left.
        x: u32,
        /// Row of that pixel, in pixels from the top.
        y: u32,
        /// Its depth, in metres.
        value: f32,
    },
    /// JSON could not be parsed or produced.
    #[error("JSON error")]
    Json(#[source] serde_json::Error),
    /// The `json` member is valid JSON but not an object.
    #[error("labels are a JSON {found}, expected a JSON object")]
    LabelsNotObject {
        /// The JSON type it has instead (`array`, `string`, …).
        found: &'static str,
    },
    /// The shard's MD5 differs from the index.
    #[error("md5 is {found}, the index says {expected}")]
    Checksum {
        /// The MD5 the index (or the manifest, for a template) records, lowercase hex.
        expected: String,
        /// The MD5 of the file's bytes, lowercase hex.
        found: String,
    },
    /// The shard's size differs from the index.
    #[error("file size is {found} bytes, the index says {expected}")]
    FileSize {
        /// The size the index records, in bytes.
        expected: u64,
        /// The file's size on disk, in bytes.
        found: u64,
    },
    /// A shard holds a different number of samples than the index or the manifest says.
    #[error("shard holds {found} samples, expected {expected} ({source_of_truth})")]
    SampleCount {
        /// The sample count the index or the manifest gives.
        expected: u64,
        /// The number of samples read from the shard.
        found: u64,
        /// Which of the two gave `expected` (`"the index"` or `"dataset.json counts"`).
        source_of_truth: &'static str,
    },
    /// A JSON index is not a wids shard index.
    #[error("not a wids shard index: {detail}")]
    NotAShardIndex {
        /// Which field is wrong and what it should be.
        detail: String,
    },
    /// A shard list entry whose url is not `shards/seq-NNNNNN.tar` (or `../shards/…` in a split).
    #[error("shard url {url:?} is not {expected}")]
    BadShardUrl {
        /// The entry's url as found.
        url: String,
        /// The forms a url may take.
        expected: String,
    },
    /// The two template meshes do not have the same number of triangles.
    #[error("template meshes have {left} (left) and {right} (right) triangles; both hands must have the same count")]
    TemplateFaces {
        /// Triangles of the left hand (hand 0).
        left: usize,
        /// Triangles of the right hand (hand 1).
        right: usize,
    },
    /// The manifest's spec version is not one this crate reads (or, writing, not the one it
    /// writes).
    #[error("dataset spec version is {found}, expected {oldest} to {newest}")]
    SpecVersion {
        /// The oldest acceptable version ([`OLDEST_READABLE_SPEC_VERSION`](crate::OLDEST_READABLE_SPEC_VERSION)
        /// when reading, [`SPEC_VERSION`](crate::SPEC_VERSION) when writing).
        oldest: u32,
        /// [`SPEC_VERSION`](crate::SPEC_VERSION), the version this crate writes.
        newest: u32,
        /// The manifest's `spec_version`.
        found: u32,
    },
    /// Counts or member list of a manifest that cannot describe a dataset.
    #[error("invalid dataset description: {detail}")]
    BadManifest {
        /// Which count or list is wrong, and why.
        detail: String,
    },
    /// A split name that is not a plain file stem.
    #[error("bad split name {name:?} (expected letters, digits, '_' or '-')")]
    BadSplitName {
        /// The split name as given.
        name: String,
    },
}

fn after_text(after: &Option<String>) -> String {
    match after {
        Some(name) => format!(" (after entry {name:?})"),
        None => " (first entry)".to_owned(),
    }
}

/// An error of the dataset format: where it happened and what went wrong.
#[derive(Debug)]
pub struct Error {
    /// Where: file, sample key, member (each where known).
    pub location: Location,
    /// What went wrong.
    pub kind: ErrorKind,
}

impl Error {
    /// The error with `file` as its file, unless it already names one.
    pub fn in_file(mut self, file: &Path) -> Self {
        self.location.file.get_or_insert_with(|| file.to_owned());
        self
    }

    /// The error with `key` as its sample, unless it already names one.
    pub fn for_key(mut self, key: SampleKey) -> Self {
        self.location.key.get_or_insert(key);
        self
    }

    /// The error with `member` as its member, unless it already names one.
    pub fn for_member(mut self, member: Member) -> Self {
        self.location.member.get_or_insert(member);
        self
    }

    /// An I/O error on `path`.
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Error::from(ErrorKind::Io(source)).in_file(path)
    }
}

impl From<ErrorKind> for Error {
    fn from(kind: ErrorKind) -> Self {
        Error { location: Location::default(), kind }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.location == Location::default() {
            write!(f, "{}", self.kind)
        } else {
            write!(f, "{}: {}", self.location, self.kind)
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        std::error::Error::source(&self.kind)
    }
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

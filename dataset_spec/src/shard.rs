//! WebDataset shards: [`ShardWriter`] writes one sequence's samples into
//! `shards/seq-NNNNNN.tar` atomically and reproducibly; [`ShardReader`] iterates them back.
//!
//! **Atomic.** The writer streams into a temporary file in the same directory
//! (`.seq-NNNNNN.tar.XXXXXX.partial`, a name no reader or index takes for a shard), then
//! flushes, fsyncs, renames it to its final name and fsyncs the directory. A process
//! killed at any point leaves either no shard or a complete one; dropping an unfinished
//! writer deletes its temporary file.
//!
//! **Reproducible.** Every tar header is ustar with mtime 0, mode 0644, uid/gid 0 and no
//! user or group name; members are written in name order; so the same samples give the
//! same bytes and the same MD5 on any machine.
//!
//! **Strict.** A shard holds frames 0, 1, 2, … of its own sequence in order, and every
//! sample has exactly the dataset's member list. The writer refuses anything else, and the
//! reader reports any departure (with the shard, key, member and byte offset) instead of
//! guessing, so that a damaged shard cannot pass for a shorter valid one.
//!
//! The reader frames the tar stream itself (512-byte header blocks, padded data, two zero
//! blocks at the end) and leaves the header fields to [`tar::Header`]: `tar::Archive`'s
//! entry iterator borrows the archive, so an owning sample iterator (what a data loader
//! thread wants) cannot be built on it, and it also ends silently on a file truncated at
//! a block boundary, which this format must report.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use md5::{Digest, Md5};

use crate::error::{Error, ErrorKind};
use crate::fsutil;
use crate::index::ShardEntry;
use crate::key::{parse_shard_file_name, shard_file_name, SHARDS_DIR};
use crate::{Member, Sample, SampleKey};

const BLOCK: usize = 512;

/// The path of sequence `sequence`'s shard under dataset root `root`.
pub fn shard_path(root: &Path, sequence: u32) -> PathBuf {
    root.join(SHARDS_DIR).join(shard_file_name(sequence))
}

/// Deletes the temporary files that interrupted writes of `sequence`'s shard left under
/// `root/shards/` (`.seq-NNNNNN.tar.XXXXXX.partial`) and returns their paths.
///
/// Call it only where no other process is writing that sequence: under the one-owner-per-
/// sequence rule of sharded rendering, the task that owns a sequence, before redoing it.
pub fn remove_temporaries(root: &Path, sequence: u32) -> Result<Vec<PathBuf>, Error> {
    let dir = root.join(SHARDS_DIR);
    let prefix = format!(".{}.", shard_file_name(sequence));
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(&dir, e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let name = entry.map_err(|e| Error::io(&dir, e))?.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(&prefix) && fsutil::is_temp_name(&name) {
            let path = dir.join(&*name);
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
            removed.push(path);
        }
    }
    removed.sort();
    Ok(removed)
}

/// What a finished (or fully read) shard is: the figures the index records.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShardInfo {
    /// The shard's sequence.
    pub sequence: u32,
    /// Number of samples (frames).
    pub nsamples: u64,
    /// File size in bytes.
    pub size: u64,
    /// MD5 of the whole file, lowercase hex.
    pub md5: String,
}

impl ShardInfo {
    /// The shard's entry in `shardindex.json` (url relative to the dataset root).
    pub fn index_entry(&self) -> ShardEntry {
        ShardEntry {
            url: format!("{SHARDS_DIR}/{}", shard_file_name(self.sequence)),
            nsamples: self.nsamples,
            filesize: self.size,
            md5sum: self.md5.clone(),
        }
    }
}

/// A reader or writer that hashes (MD5) and counts every byte passing through it.
struct Digesting<T> {
    inner: T,
    md5: Md5,
    len: u64,
}

impl<T> Digesting<T> {
    fn new(inner: T) -> Self {
        Digesting { inner, md5: Md5::new(), len: 0 }
    }

    fn md5_hex(&self) -> String {
        format!("{:x}", self.md5.clone().finalize())
    }
}

impl<T: Read> Read for Digesting<T> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.md5.update(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }
}

impl<T: Write> Write for Digesting<T> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.md5.update(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// Writes one sequence's shard. See the module docs for the guarantees.
pub struct ShardWriter {
    builder: tar::Builder<Digesting<BufWriter<tempfile::NamedTempFile>>>,
    temp_path: PathBuf,
    final_path: PathBuf,
    sequence: u32,
    members: Vec<Member>,
    nsamples: u64,
}

impl ShardWriter {
    /// Starts the shard of `sequence` under `root/shards/` (created if missing). Every
    /// sample written must have exactly `members` (the dataset's member list).
    pub fn create(root: &Path, sequence: u32, members: &[Member]) -> Result<Self, Error> {
        let final_path = shard_path(root, sequence);
        let temp = fsutil::temp_file_in(&root.join(SHARDS_DIR), &shard_file_name(sequence))?;
        let temp_path = temp.path().to_owned();
        let mut members = members.to_vec();
        members.sort();
        members.dedup();
        Ok(ShardWriter {
            builder: tar::Builder::new(Digesting::new(BufWriter::with_capacity(1 << 20, temp))),
            temp_path,
            final_path,
            sequence,
            members,
            nsamples: 0,
        })
    }

    /// The path the shard will have once finished.
    pub fn path(&self) -> &Path {
        &self.final_path
    }

    /// Samples written so far.
    pub fn nsamples(&self) -> u64 {
        self.nsamples
    }

    /// Appends `sample`, which must be the next frame of this sequence and have exactly
    /// the dataset's members.
    pub fn write_sample(&mut self, sample: &Sample) -> Result<(), Error> {
        let key = sample.key();
        let expected = SampleKey::new(self.sequence, self.nsamples as u32).map_err(|e| e.in_file(&self.final_path))?;
        let here = |kind: ErrorKind| Error::from(kind).in_file(&self.final_path).for_key(key);
        if key != expected {
            return Err(here(ErrorKind::UnexpectedKey { expected, found: key }));
        }
        if let Some(missing) = self.members.iter().find(|m| sample.get(**m).is_none()) {
            return Err(here(ErrorKind::MissingMember).for_member(*missing));
        }
        if let Some((extra, _)) = sample.members().find(|(m, _)| self.members.binary_search(m).is_err()) {
            let expected = self.members.iter().map(Member::name).collect();
            return Err(here(ErrorKind::UnexpectedMember { expected }).for_member(extra));
        }
        for (member, bytes) in sample.members() {
            let mut header = tar::Header::new_ustar();
            header.set_entry_type(tar::EntryType::Regular);
            header.set_mode(0o644);
            header.set_uid(0);
            header.set_gid(0);
            header.set_mtime(0);
            header.set_size(bytes.len() as u64);
            self.builder
                .append_data(&mut header, format!("{key}.{member}"), bytes)
                .map_err(|e| Error::io(&self.temp_path, e).for_key(key).for_member(member))?;
        }
        self.nsamples += 1;
        Ok(())
    }

    /// Completes the shard: end-of-archive blocks, flush, fsync, rename to
    /// `shards/seq-NNNNNN.tar` (replacing any file of that name), fsync the directory.
    pub fn finish(self) -> Result<ShardInfo, Error> {
        let temp_err = |e| Error::io(&self.temp_path, e);
        let digesting = self.builder.into_inner().map_err(temp_err)?;
        let md5 = digesting.md5_hex();
        let size = digesting.len;
        let temp = digesting.inner.into_inner().map_err(|e| temp_err(e.into_error()))?;
        fsutil::persist(temp, &self.final_path)?;
        Ok(ShardInfo { sequence: self.sequence, nsamples: self.nsamples, size, md5 })
    }
}

/// One member read from the tar stream, not yet grouped into its sample.
struct RawMember {
    key: SampleKey,
    member: Member,
    bytes: Vec<u8>,
}

enum ReadState {
    Reading,
    Done(ShardInfo),
    Failed,
}

/// Iterates the samples of one shard, in order, checking the tar framing, the keys and
/// the member names as it goes and hashing every byte. Member payloads are not decoded.
///
/// ```no_run
/// # fn main() -> Result<(), dataset_spec::Error> {
/// let mut reader = dataset_spec::ShardReader::open("data/shards/seq-000000.tar".as_ref())?;
/// for sample in reader.by_ref() {
///     let sample = sample?;
///     let joints = sample.joints()?;
/// }
/// let info = reader.finish()?; // md5, size and sample count of the whole file
/// # Ok(()) }
/// ```
pub struct ShardReader {
    path: PathBuf,
    sequence: u32,
    input: Digesting<BufReader<File>>,
    pending: Option<RawMember>,
    last_entry: Option<String>,
    /// Whether the end-of-archive marker has been read.
    at_end: bool,
    nsamples: u64,
    state: ReadState,
}

/// Reads until `buf` is full or the input ends; returns how many bytes were read.
fn read_full(input: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match input.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

impl ShardReader {
    /// Opens the shard at `path`, whose file name must be `seq-NNNNNN.tar`.
    pub fn open(path: &Path) -> Result<Self, Error> {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let sequence = parse_shard_file_name(name).ok_or_else(|| Error::from(ErrorKind::BadShardName { name: name.to_owned() }).in_file(path))?;
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(ShardReader {
            path: path.to_owned(),
            sequence,
            input: Digesting::new(BufReader::with_capacity(1 << 20, file)),
            pending: None,
            last_entry: None,
            at_end: false,
            nsamples: 0,
            state: ReadState::Reading,
        })
    }

    /// The shard's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The shard's sequence (from its file name).
    pub fn sequence(&self) -> u32 {
        self.sequence
    }

    /// Reads whatever samples are left, checks the end of the archive, and returns the
    /// shard's sample count, size and MD5.
    pub fn finish(mut self) -> Result<ShardInfo, Error> {
        for sample in self.by_ref() {
            sample?;
        }
        match self.state {
            ReadState::Done(info) => Ok(info),
            ReadState::Reading | ReadState::Failed => {
                Err(Error::from(ErrorKind::Truncated { offset: self.input.len, detail: "reading stopped at the error reported before".to_owned() })
                    .in_file(&self.path))
            }
        }
    }

    fn truncated(&self, offset: u64, detail: &str) -> Error {
        ErrorKind::Truncated { offset, detail: detail.to_owned() }.into()
    }

    fn read_io(&mut self, buf: &mut [u8]) -> Result<usize, Error> {
        read_full(&mut self.input, buf).map_err(|e| Error::io(&self.path, e))
    }

    /// The next tar entry (name, data), or `None` after a valid end-of-archive marker.
    fn next_entry(&mut self) -> Result<Option<(String, Vec<u8>)>, Error> {
        if self.at_end {
            return Ok(None);
        }
        let offset = self.input.len;
        let mut block = [0u8; BLOCK];
        match self.read_io(&mut block)? {
            BLOCK => {}
            0 => return Err(self.truncated(offset, "no end-of-archive marker: the file ends where a tar header was expected")),
            _ => return Err(self.truncated(offset, "the file ends inside a tar header")),
        }
        if block.iter().all(|&b| b == 0) {
            self.read_trailer(offset)?;
            self.at_end = true;
            return Ok(None);
        }
        let corrupt = |detail: String| ErrorKind::CorruptTar { offset, after: self.last_entry.clone(), detail };
        let header = tar::Header::from_byte_slice(&block);
        let stored = header.cksum().map_err(|e| corrupt(e.to_string()))?;
        let mut recomputed = header.clone();
        recomputed.set_cksum();
        if recomputed.cksum().ok() != Some(stored) {
            return Err(corrupt("header checksum mismatch".to_owned()).into());
        }
        let name = String::from_utf8(header.path_bytes().into_owned()).map_err(|_| corrupt("entry name is not UTF-8".to_owned()))?;
        let unsupported = |detail: String| ErrorKind::UnsupportedEntry { name: name.clone(), offset, detail };
        if header.entry_type() != tar::EntryType::Regular {
            let detail = format!("entry type {:?}; a shard holds only regular files", header.entry_type());
            return Err(unsupported(detail).into());
        }
        if name.contains('/') {
            return Err(unsupported("entry name has a directory part".to_owned()).into());
        }
        let size = header.entry_size().map_err(|e| corrupt(e.to_string()))?;
        // The size field is not trusted for allocation: a damaged one must not exhaust memory.
        let mut data = Vec::with_capacity(size.min(1 << 26) as usize);
        (&mut self.input).take(size).read_to_end(&mut data).map_err(|e| Error::io(&self.path, e))?;
        let data_offset = offset + BLOCK as u64;
        if (data.len() as u64) < size {
            let detail = format!("entry {name:?} has {} of its {size} data bytes", data.len());
            return Err(self.truncated(data_offset + data.len() as u64, &detail));
        }
        let padding = (BLOCK - (size as usize % BLOCK)) % BLOCK;
        if self.read_io(&mut block[..padding])? < padding {
            return Err(self.truncated(self.input.len, &format!("the file ends inside the padding of entry {name:?}")));
        }
        self.last_entry = Some(name.clone());
        Ok(Some((name, data)))
    }

    /// Checks that after the first zero block (at `offset`) come at least one more zero
    /// block and nothing but zeros, to the end of the file.
    fn read_trailer(&mut self, offset: u64) -> Result<(), Error> {
        let mut buf = vec![0u8; 64 * 1024];
        let mut zeros = 0u64;
        loop {
            let n = self.read_io(&mut buf)?;
            if n == 0 {
                break;
            }
            if let Some(i) = buf[..n].iter().position(|&b| b != 0) {
                return Err(ErrorKind::TrailingData { offset: self.input.len - (n - i) as u64 }.into());
            }
            zeros += n as u64;
        }
        if zeros < BLOCK as u64 {
            return Err(self.truncated(offset + BLOCK as u64, "end-of-archive marker has one zero block, expected two"));
        }
        Ok(())
    }

    fn next_member(&mut self) -> Result<Option<RawMember>, Error> {
        let Some((name, bytes)) = self.next_entry()? else { return Ok(None) };
        let (key, member) = name
            .split_once('.')
            .ok_or_else(|| Error::from(ErrorKind::BadMemberName { name: name.clone(), reason: "no '.' after the sample key".to_owned() }))?;
        let key: SampleKey = key.parse()?;
        let member = member.parse::<Member>().map_err(|e| e.for_key(key))?;
        Ok(Some(RawMember { key, member, bytes }))
    }

    fn next_sample(&mut self) -> Result<Option<Sample>, Error> {
        let first = match self.pending.take() {
            Some(first) => first,
            None => match self.next_member()? {
                Some(first) => first,
                None => return Ok(None),
            },
        };
        let expected = SampleKey::new(self.sequence, self.nsamples as u32)?;
        if first.key != expected {
            return Err(Error::from(ErrorKind::UnexpectedKey { expected, found: first.key }).for_key(first.key));
        }
        let mut sample = Sample::new(first.key);
        sample.insert(first.member, first.bytes);
        while let Some(next) = self.next_member()? {
            if next.key != first.key {
                self.pending = Some(next);
                break;
            }
            if sample.insert(next.member, next.bytes).is_some() {
                return Err(Error::from(ErrorKind::DuplicateMember).for_key(next.key).for_member(next.member));
            }
        }
        self.nsamples += 1;
        Ok(Some(sample))
    }
}

impl Iterator for ShardReader {
    type Item = Result<Sample, Error>;

    fn next(&mut self) -> Option<Self::Item> {
        if !matches!(self.state, ReadState::Reading) {
            return None;
        }
        match self.next_sample() {
            Ok(Some(sample)) => Some(Ok(sample)),
            Ok(None) => {
                let info = ShardInfo { sequence: self.sequence, nsamples: self.nsamples, size: self.input.len, md5: self.input.md5_hex() };
                self.state = ReadState::Done(info);
                None
            }
            Err(e) => {
                self.state = ReadState::Failed;
                Some(Err(e.in_file(&self.path)))
            }
        }
    }
}

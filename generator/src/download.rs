//! Verified, resumable, crash-safe downloads of large files (pretrained weights, HDRIs).
//!
//! A file is fetched into `.<name>.download` beside its destination; an interrupted fetch
//! resumes from there with an HTTP range request. Only a file whose checksum (and size, where
//! known) matches is renamed to its final name (fsync, rename, fsync of the directory), so a
//! corrupt or partial download never looks complete. Transient failures (connection errors,
//! timeouts, 5xx, 429) are retried with exponential backoff; other HTTP errors are not.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use indicatif::ProgressBar;
use md5::{Digest as _, Md5};
use sha2::Sha256;

/// What a downloaded file must hash to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Checksum {
    /// The first hex digits of its SHA-256 (torchvision's `name-<sha256 prefix>.pth`).
    Sha256Prefix(String),
    /// Its whole MD5, hex (Poly Haven's file listings).
    Md5(String),
}

impl Checksum {
    fn hasher(&self) -> Hasher {
        match self {
            Checksum::Sha256Prefix(_) => Hasher::Sha256(Sha256::new()),
            Checksum::Md5(_) => Hasher::Md5(Md5::new()),
        }
    }

    fn matches(&self, hex: &str) -> bool {
        match self {
            Checksum::Sha256Prefix(prefix) => !prefix.is_empty() && hex.starts_with(&prefix.to_ascii_lowercase()),
            Checksum::Md5(md5) => hex == md5.to_ascii_lowercase(),
        }
    }

    fn expected(&self) -> String {
        match self {
            Checksum::Sha256Prefix(prefix) => format!("SHA-256 starting {prefix}"),
            Checksum::Md5(md5) => format!("MD5 {md5}"),
        }
    }
}

enum Hasher {
    Sha256(Sha256),
    Md5(Md5),
}

impl Hasher {
    fn update(&mut self, bytes: &[u8]) {
        match self {
            Hasher::Sha256(h) => h.update(bytes),
            Hasher::Md5(h) => h.update(bytes),
        }
    }

    fn hex(self) -> String {
        let bytes: Vec<u8> = match self {
            Hasher::Sha256(h) => h.finalize().to_vec(),
            Hasher::Md5(h) => h.finalize().to_vec(),
        };
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// One file to fetch.
#[derive(Clone, Debug)]
pub struct Download {
    /// Where to fetch it from (HTTP or HTTPS).
    pub url: String,
    /// The file's final path; the partial download is kept beside it ([`partial_path`]).
    pub dest: PathBuf,
    /// What the whole file must hash to before it is given its final name.
    pub checksum: Checksum,
    /// Bytes, where the source states them.
    pub size: Option<u64>,
}

/// How a download ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fetched {
    /// The destination already held a verified copy: nothing was downloaded.
    Present,
    /// Downloaded: `bytes` fetched in this run, `resumed` from a partial file of an earlier one.
    Downloaded {
        /// Bytes received in this run; less than the file's size when it was resumed.
        bytes: u64,
        /// Whether a partial file left by an earlier run was continued.
        resumed: bool,
    },
}

/// Why a download failed.
#[derive(Debug, thiserror::Error)]
pub enum DownloadError {
    /// The server answered with a status other than 200 (or 206 to a range request). 5xx and
    /// 429 are retried first; any other status fails at once.
    #[error("{url}: HTTP {status}")]
    Status {
        /// The URL requested.
        url: String,
        /// The HTTP status code of the last answer.
        status: u16,
    },
    /// No answer or body could be received (connection refused or reset, DNS, TLS, timeout),
    /// on the last of the attempts.
    #[error("fetching {url}")]
    Transport {
        /// The URL requested.
        url: String,
        /// The client's error.
        source: Box<ureq::Error>,
    },
    /// A local file or directory could not be created, read, written or removed.
    #[error("{}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The body ended before the length the server stated, on the last of the attempts; the
    /// partial file is kept for the next run to resume.
    #[error("{url}: the connection ended after {received} of {expected} bytes")]
    Incomplete {
        /// The URL requested.
        url: String,
        /// Bytes received in that attempt.
        received: u64,
        /// Bytes the server's `Content-Length` announced for that attempt.
        expected: u64,
    },
    /// The verified file could not be renamed into place durably, or a small file (the Poly
    /// Haven record) not written atomically.
    #[error(transparent)]
    Persist(#[from] dataset_spec::Error),
    /// The downloaded file does not hash to its [`Checksum`]; it was deleted.
    #[error("{url}: the download hashes to {actual}, expected {expected}; it was deleted, not kept as {}", dest.display())]
    Checksum {
        /// The URL it was fetched from.
        url: String,
        /// The final path it would have been kept as.
        dest: PathBuf,
        /// The checksum expected, in words (`MD5 …`, `SHA-256 starting …`).
        expected: String,
        /// The file's actual digest, hex.
        actual: String,
    },
    /// The downloaded file hashes correctly but its size differs from the listed one; it was
    /// deleted.
    #[error("{url}: {actual} bytes downloaded, the source lists {expected}; deleted, not kept as {}", dest.display())]
    Size {
        /// The URL it was fetched from.
        url: String,
        /// The final path it would have been kept as.
        dest: PathBuf,
        /// The size in bytes the source lists ([`Download::size`]).
        expected: u64,
        /// The size in bytes of the downloaded file.
        actual: u64,
    },
}

impl DownloadError {
    /// Worth another attempt: the server or the network may do better next time.
    fn is_transient(&self) -> bool {
        match self {
            DownloadError::Status { status, .. } => *status >= 500 || *status == 429,
            DownloadError::Transport { .. } | DownloadError::Incomplete { .. } => true,
            _ => false,
        }
    }
}

/// An HTTP client for [`Download`]s.
pub struct Downloader {
    agent: ureq::Agent,
    /// Attempts per file, the first included.
    pub attempts: u32,
    /// Wait before the second attempt; doubled for each further one.
    pub backoff: Duration,
}

/// The User-Agent every request sends, naming synthgen and its version (Poly Haven's API terms
/// ask each client for a unique one).
pub fn user_agent() -> String {
    format!("synthgen/{} (+https://github.com/synthgen/synthgen)", env!("CARGO_PKG_VERSION"))
}

impl Default for Downloader {
    fn default() -> Self {
        Self::new(Duration::from_secs(30), Duration::from_secs(600))
    }
}

impl Downloader {
    /// A client that gives up on connecting or waiting for an answer after `timeout`, and on
    /// a body after `body_timeout` (a stalled transfer is retried from where it stopped).
    pub fn new(timeout: Duration, body_timeout: Duration) -> Self {
        let agent = ureq::Agent::config_builder()
            .user_agent(user_agent())
            .timeout_connect(Some(timeout))
            .timeout_recv_response(Some(timeout))
            .timeout_recv_body(Some(body_timeout))
            .http_status_as_error(false)
            .build()
            .into();
        Self { agent, attempts: 5, backoff: Duration::from_millis(500) }
    }

    /// The same client waiting `backoff` before its second attempt (doubling after).
    pub fn with_backoff(self, backoff: Duration) -> Self {
        Self { backoff, ..self }
    }

    /// GETs `url` as text (small API answers), with the same retries.
    pub fn get_text(&self, url: &str) -> Result<String, DownloadError> {
        self.retrying(|| {
            let mut response = self.agent.get(url).call().map_err(|e| transport(url, e))?;
            let status = response.status().as_u16();
            if status != 200 {
                return Err(DownloadError::Status { url: url.to_owned(), status });
            }
            response.body_mut().read_to_string().map_err(|e| transport(url, e))
        })
    }

    /// Fetches `download` unless its destination already holds a verified copy; `progress`
    /// counts its bytes.
    pub fn fetch(&self, download: &Download, progress: &ProgressBar) -> Result<Fetched, DownloadError> {
        if download.dest.exists() {
            if verify(&download.dest, &download.checksum)?.is_ok() {
                return Ok(Fetched::Present);
            }
            // A damaged file under the final name (copied in by hand, say) is replaced.
            std::fs::remove_file(&download.dest).map_err(io(&download.dest))?;
        }
        let part = partial_path(&download.dest);
        let kept = std::fs::metadata(&part).map_or(0, |m| m.len());
        self.retrying(|| self.transfer(download, &part, progress))?;
        let actual = verify(&part, &download.checksum)?;
        let size = std::fs::metadata(&part).map_err(io(&part))?.len();
        if let Err(actual) = actual {
            std::fs::remove_file(&part).map_err(io(&part))?;
            return Err(DownloadError::Checksum {
                url: download.url.clone(),
                dest: download.dest.clone(),
                expected: download.checksum.expected(),
                actual,
            });
        }
        if let Some(expected) = download.size.filter(|&s| s != size) {
            std::fs::remove_file(&part).map_err(io(&part))?;
            return Err(DownloadError::Size { url: download.url.clone(), dest: download.dest.clone(), expected, actual: size });
        }
        dataset_spec::rename_durably(&part, &download.dest)?;
        Ok(Fetched::Downloaded { bytes: size - kept, resumed: kept > 0 })
    }

    fn retrying<T>(&self, mut attempt: impl FnMut() -> Result<T, DownloadError>) -> Result<T, DownloadError> {
        let mut wait = self.backoff;
        for _ in 1..self.attempts.max(1) {
            match attempt() {
                Err(e) if e.is_transient() => {
                    std::thread::sleep(wait);
                    wait *= 2;
                }
                done => return done,
            }
        }
        attempt()
    }

    /// One attempt: appends to `part` from its current length (a range request), or starts it
    /// afresh when the server ignores the range. Returns the bytes received.
    fn transfer(&self, download: &Download, part: &Path, progress: &ProgressBar) -> Result<u64, DownloadError> {
        let url = &download.url;
        if let Some(dir) = part.parent() {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
        }
        let offset = std::fs::metadata(part).map(|m| m.len()).unwrap_or(0);
        let mut request = self.agent.get(url);
        if offset > 0 {
            request = request.header("Range", format!("bytes={offset}-"));
        }
        let response = request.call().map_err(|e| transport(url, e))?;
        let status = response.status().as_u16();
        let (mut file, start) = match status {
            206 => (OpenOptions::new().append(true).open(part).map_err(io(part))?, offset),
            200 => (File::create(part).map_err(io(part))?, 0),
            // The partial file is already whole: the range starts at its end.
            416 if download.size == Some(offset) => return Ok(0),
            _ => return Err(DownloadError::Status { url: url.clone(), status }),
        };
        let stated = response.body().content_length();
        let total = download.size.or_else(|| stated.map(|n| n + start));
        if let Some(total) = total {
            progress.set_length(progress.length().unwrap_or(0).max(total));
        }
        progress.set_position(start);
        let mut body = response.into_body().into_reader();
        let mut buffer = vec![0u8; 1 << 16];
        let mut received = 0u64;
        loop {
            let n = body.read(&mut buffer).map_err(|e| DownloadError::Transport { url: url.clone(), source: Box::new(ureq::Error::Io(e)) })?;
            if n == 0 {
                break;
            }
            file.write_all(&buffer[..n]).map_err(io(part))?;
            received += n as u64;
            progress.inc(n as u64);
        }
        file.sync_all().map_err(io(part))?;
        // A dropped connection can look like a short body: the partial file stays to resume.
        if let Some(expected) = stated.filter(|&n| received < n) {
            return Err(DownloadError::Incomplete { url: url.clone(), received, expected });
        }
        Ok(received)
    }
}

/// Where a download in progress is kept, so that a second run resumes it.
pub fn partial_path(dest: &Path) -> PathBuf {
    let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    dest.with_file_name(format!(".{name}.download"))
}

/// `Ok(())` when `path` hashes to `checksum`, else `Err(actual hex)`.
pub fn verify(path: &Path, checksum: &Checksum) -> Result<Result<(), String>, DownloadError> {
    let mut file = File::open(path).map_err(io(path))?;
    let mut hasher = checksum.hasher();
    let mut buffer = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buffer).map_err(io(path))?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
    }
    let hex = hasher.hex();
    Ok(if checksum.matches(&hex) { Ok(()) } else { Err(hex) })
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DownloadError + '_ {
    move |source| DownloadError::Io { path: path.to_path_buf(), source }
}

fn transport(url: &str, e: ureq::Error) -> DownloadError {
    DownloadError::Transport { url: url.to_owned(), source: Box::new(e) }
}

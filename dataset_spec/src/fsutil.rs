//! Crash-safe file creation: write to a temporary file in the target's directory, fsync
//! it, rename it over the target, fsync the directory. A reader sees the old file or the
//! complete new one, never a partial file under the final name.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use tempfile::NamedTempFile;

use crate::error::Error;

/// A temporary file in `dir` (created if missing) named `.{stem}.XXXXXX.partial`, so that
/// nothing that looks for `{stem}` takes it for the finished file.
pub(crate) fn temp_file_in(dir: &Path, stem: &str) -> Result<NamedTempFile, Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let prefix = format!(".{stem}.");
    let mut options = tempfile::Builder::new();
    options.prefix(&prefix).suffix(".partial");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // Dataset files are shared data: rw-r--r-- (less the umask), not tempfile's 0600.
        options.permissions(std::fs::Permissions::from_mode(0o644));
    }
    options.tempfile_in(dir).map_err(|e| Error::io(dir, e))
}

/// The directory of `path`, `.` for a bare file name.
fn parent_dir(path: &Path) -> &Path {
    path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Whether `name` is a temporary file left by an interrupted [`temp_file_in`] user.
pub(crate) fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.ends_with(".partial")
}

/// Fsyncs `temp`, renames it to `path` (replacing any file there) and fsyncs the directory.
pub(crate) fn persist(temp: NamedTempFile, path: &Path) -> Result<(), Error> {
    temp.as_file().sync_all().map_err(|e| Error::io(temp.path(), e))?;
    temp.persist(path).map_err(|e| Error::io(path, e.error))?;
    sync_dir(path)
}

/// Fsyncs the finished file `from` and renames it to `to` durably: for files written in
/// place under a name of their own (a resumable download's partial file) rather than through
/// [`write_atomic`].
pub fn rename_durably(from: &Path, to: &Path) -> Result<(), Error> {
    File::open(from).and_then(|f| f.sync_all()).map_err(|e| Error::io(from, e))?;
    std::fs::rename(from, to).map_err(|e| Error::io(to, e))?;
    sync_dir(to)
}

/// Makes a rename into `path`'s directory durable: it is only once the directory entry is on
/// disk.
fn sync_dir(path: &Path) -> Result<(), Error> {
    #[cfg(unix)]
    {
        let dir = parent_dir(path);
        File::open(dir).and_then(|d| d.sync_all()).map_err(|e| Error::io(dir, e))?;
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}

/// Writes `bytes` to `path` atomically (see the module docs): the one crash-safe writer of
/// the workspace's small files (manifests, configs, meshes, reports).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let dir = parent_dir(path);
    let stem = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let mut temp = temp_file_in(dir, stem)?;
    temp.write_all(bytes).map_err(|e| Error::io(temp.path(), e))?;
    persist(temp, path)
}

/// Reads a whole file, naming it in the error.
pub(crate) fn read(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

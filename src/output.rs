//! Writing result files without leaving half-written output behind.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// An output file that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// The operating-system error.
    pub source: std::io::Error,
}

/// Writes `bytes` to `path` atomically: into a temporary file beside it, then
/// renamed over it, so a reader never sees a partial file and a failure
/// leaves any earlier file untouched. Creates the parent directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let fail = |source| WriteError {
        path: path.to_owned(),
        source,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(fail)?;
    if path.file_name().is_none() {
        return Err(fail(std::io::Error::other("the path names no file")));
    }
    let tmp = temp_path(path);
    let _guard = TempGuard::new(&tmp);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail(e));
    }
    Ok(())
}

/// A temporary name beside `path`, unique to this process and call
/// (`.<stem>.<pid>-<n>.partial.<ext>`), keeping the extension last so
/// writers that choose a format by extension (PNG) still do. Two runs
/// writing the same file never share a temporary; the last rename wins
/// with a complete file.
pub fn temp_path(path: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let stem = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
    path.with_file_name(format!(".{stem}.{}-{n}.partial{ext}", std::process::id()))
}

/// Temporary files being written now, removed by [`remove_pending`] when the
/// process is interrupted (SIGINT or SIGTERM) so no `.partial` file stays.
static PENDING: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Registers a temporary file for the life of the guard.
pub struct TempGuard(PathBuf);

impl TempGuard {
    /// Registers `path` as being written.
    pub fn new(path: &Path) -> TempGuard {
        if let Ok(mut p) = PENDING.lock() {
            p.push(path.to_owned());
        }
        TempGuard(path.to_owned())
    }
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if let Ok(mut p) = PENDING.lock() {
            p.retain(|x| x != &self.0);
        }
    }
}

/// Removes every temporary file still being written (for an interrupt
/// handler: the finished outputs stay, the unfinished ones go).
pub fn remove_pending() {
    if let Ok(p) = PENDING.lock() {
        for f in p.iter() {
            let _ = std::fs::remove_file(f);
        }
    }
}

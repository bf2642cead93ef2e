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
    let n = next_serial();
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

/// Directories made for a run that has not finished, each with whether
/// its parent was made for it too: removed by [`remove_pending`] if they
/// are still empty.
static EMPTY_DIRS: std::sync::Mutex<Vec<(PathBuf, bool)>> = std::sync::Mutex::new(Vec::new());

/// Registers a directory made for a run, for the life of the guard, so an
/// interrupt removes it if nothing was published into it.
#[derive(Debug)]
pub struct DirGuard(PathBuf);

impl DirGuard {
    /// Registers `dir` (and its parent, when `parent_too`: made for it).
    pub fn new(dir: &Path, parent_too: bool) -> DirGuard {
        if let Ok(mut d) = EMPTY_DIRS.lock() {
            d.push((dir.to_owned(), parent_too));
        }
        DirGuard(dir.to_owned())
    }
}

impl Drop for DirGuard {
    fn drop(&mut self) {
        if let Ok(mut d) = EMPTY_DIRS.lock() {
            d.retain(|(x, _)| x != &self.0);
        }
    }
}

/// Removes `dir` if it holds nothing but empty subdirectories, and then its
/// parent if `parent_too` and it is empty (`remove_dir` refuses any
/// directory with something in it, so nothing written is lost).
pub fn remove_if_empty(dir: &Path, parent_too: bool) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let _ = std::fs::remove_dir(e.path());
        }
    }
    let _ = std::fs::remove_dir(dir);
    if parent_too && let Some(parent) = dir.parent() {
        let _ = std::fs::remove_dir(parent);
    }
}

/// Removes every temporary file, staging directory and lock file still
/// held, then the directories made for unfinished runs if they are empty
/// (for an interrupt handler: the finished outputs stay, the unfinished
/// ones go).
pub fn remove_pending() {
    if let Ok(p) = PENDING.lock() {
        for f in p.iter() {
            if f.is_dir() {
                let _ = std::fs::remove_dir_all(f);
            } else {
                let _ = std::fs::remove_file(f);
            }
        }
    }
    if let Ok(d) = EMPTY_DIRS.lock() {
        for (dir, parent_too) in d.iter().rev() {
            remove_if_empty(dir, *parent_too);
        }
    }
}

/// A unique number for this process's temporary names.
fn next_serial() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    SERIAL.fetch_add(1, Ordering::Relaxed)
}

/// The set of files one command writes, published together at its end.
///
/// Each file is written under its final name into a staging directory
/// (`.armbond-staging.<pid>-<n>/`) inside its destination directory, so a
/// failure or an interrupt before [`Staging::publish`] leaves every earlier
/// output untouched and no new one: never a mixed set. Publishing takes each
/// destination directory's [`DirLock`] and renames the files into place
/// (a rename within one file system, so each file appears whole). Two runs
/// publishing into one directory take turns, and the directory then holds
/// one run's set entire, the later one's.
#[derive(Debug, Default)]
pub struct Staging {
    /// Destination directory and its staging directory.
    dirs: Vec<(PathBuf, PathBuf)>,
    /// Staged path, final path (canonical directory) and the path as given.
    files: Vec<(PathBuf, PathBuf, PathBuf)>,
}

impl Staging {
    /// An empty set.
    pub fn new() -> Staging {
        Staging::default()
    }

    /// Where to write the file that is to end up at `path`: the same name
    /// in the staging directory beside it (created here, as is the
    /// destination directory). A destination that is a directory is refused
    /// now, not at publication.
    pub fn path(&mut self, path: &Path) -> Result<PathBuf, WriteError> {
        let fail = |source| WriteError {
            path: path.to_owned(),
            source,
        };
        let Some(name) = path.file_name() else {
            return Err(fail(std::io::Error::other("the path names no file")));
        };
        if path.is_dir() {
            return Err(fail(std::io::Error::other("it is a directory")));
        }
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(fail)?;
        // One directory however it is spelt (`viz`, `./viz`, a symlink): one
        // staging directory and one lock for it, one entry per file.
        let dir = std::fs::canonicalize(dir).map_err(fail)?;
        let fin = dir.join(name);
        if let Some((staged, _, _)) = self.files.iter().find(|(_, f, _)| *f == fin) {
            return Ok(staged.clone());
        }
        let staging = match self.dirs.iter().find(|(d, _)| *d == dir) {
            Some((_, s)) => s.clone(),
            None => {
                let s = dir.join(format!(
                    ".armbond-staging.{}-{}",
                    std::process::id(),
                    next_serial()
                ));
                std::fs::create_dir(&s).map_err(fail)?;
                if let Ok(mut p) = PENDING.lock() {
                    p.push(s.clone());
                }
                self.dirs.push((dir, s.clone()));
                s
            }
        };
        let staged = staging.join(name);
        self.files.push((staged.clone(), fin, path.to_owned()));
        Ok(staged)
    }

    /// Writes `bytes` as the file that is to end up at `path`.
    pub fn write(&mut self, path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
        let staged = self.path(path)?;
        write_atomic(&staged, bytes).map_err(|e| WriteError {
            path: path.to_owned(),
            source: e.source,
        })
    }

    /// The final paths as given, in the order they were staged.
    pub fn finals(&self) -> impl Iterator<Item = &Path> {
        self.files.iter().map(|(_, _, given)| given.as_path())
    }

    /// Moves every staged file into place, under the lock of each
    /// destination directory. A file staged but never written is an error
    /// before anything moves.
    pub fn publish(self) -> Result<(), WriteError> {
        for (staged, _, given) in &self.files {
            if !staged.is_file() {
                return Err(WriteError {
                    path: given.clone(),
                    source: std::io::Error::other("it was staged but never written"),
                });
            }
        }
        let mut dirs: Vec<&Path> = self.dirs.iter().map(|(d, _)| d.as_path()).collect();
        // One order for every run, so two runs never wait on each other's
        // second lock.
        dirs.sort();
        let _locks = dirs
            .iter()
            .map(|d| DirLock::acquire(d, LOCK_WAIT))
            .collect::<Result<Vec<_>, _>>()?;
        for (staged, fin, given) in &self.files {
            std::fs::rename(staged, fin).map_err(|source| WriteError {
                path: given.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        for (_, s) in &self.dirs {
            let _ = std::fs::remove_dir_all(s);
            if let Ok(mut p) = PENDING.lock() {
                p.retain(|x| x != s);
            }
        }
    }
}

/// How long [`Staging::publish`] waits for another run to finish publishing
/// into the same directory (publishing is renames: milliseconds).
pub const LOCK_WAIT: std::time::Duration = std::time::Duration::from_secs(60);

/// Name of a directory's lock file.
pub const LOCK_FILE: &str = ".armbond.lock";

/// A directory's lock: the file `.armbond.lock` in it, created exclusively
/// and holding the owner's process id, removed on drop (and by
/// [`remove_pending`] on an interrupt). A lock whose owner no longer runs
/// (a killed run) is taken over.
#[derive(Debug)]
pub struct DirLock(PathBuf);

impl DirLock {
    /// Takes the lock of `dir`, waiting up to `wait` for a running owner;
    /// then an error naming the owner's process id and the lock file.
    pub fn acquire(dir: &Path, wait: std::time::Duration) -> Result<DirLock, WriteError> {
        let path = dir.join(LOCK_FILE);
        let start = std::time::Instant::now();
        loop {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    if let Ok(mut p) = PENDING.lock() {
                        p.push(path.clone());
                    }
                    let lock = DirLock(path);
                    f.write_all(format!("{}\n", std::process::id()).as_bytes())
                        .map_err(|source| WriteError {
                            path: lock.0.clone(),
                            source,
                        })?;
                    return Ok(lock);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let owner = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|s| s.trim().parse::<u32>().ok());
                    // Empty: the owner is between creating and writing it.
                    if owner.is_some_and(|pid| !Path::new(&format!("/proc/{pid}")).exists()) {
                        let _ = std::fs::remove_file(&path);
                        continue;
                    }
                    if start.elapsed() >= wait {
                        return Err(WriteError {
                            path: path.clone(),
                            source: std::io::Error::other(format!(
                                "another armbond run (process {}) has been publishing into {} for over {} s; if no such run is alive, remove the lock file",
                                owner.map_or("unknown".into(), |p| p.to_string()),
                                dir.display(),
                                wait.as_secs()
                            )),
                        });
                    }
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                Err(source) => return Err(WriteError { path, source }),
            }
        }
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
        if let Ok(mut p) = PENDING.lock() {
            p.retain(|x| x != &self.0);
        }
    }
}

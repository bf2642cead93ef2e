//! Writing result files without leaving half-written output behind.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::process::Owner;

/// A number for a message, as a reader would write it: plain where that
/// is short (`2.3`, `0.0054`, `150`), in exponent form outside 1e-4 to 1e6
/// (`1e308`, `1e-30`); every digit of the value kept either way.
pub fn number(x: f64) -> String {
    let a = x.abs();
    if a == 0.0 || !a.is_finite() || (1e-4..1e6).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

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
/// leaves any earlier file untouched. Creates the parent directory. The
/// commands write into a [`Staging`] directory, which an interrupt removes
/// whole ([`Cleanup`]), so the temporary needs no registration of its own.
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
    let (tmp, mut f) = create_temp(path).map_err(fail)?;
    let result = (|| {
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

/// A temporary name beside `path` for attempt `n` of this process
/// (`.<stem>.<pid>-<n>.partial.<ext>`), keeping the extension last so
/// writers that choose a format by extension (PNG) still do.
fn temp_name(path: &Path, n: u64) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
    path.with_file_name(format!(".{stem}.{}-{n}.partial{ext}", std::process::id()))
}

/// Creates a new temporary file beside `path` ([`temp_name`], the first
/// number not taken: `create_new` makes the choice atomic, so two writers
/// of one file, in one process or two, never share a temporary and the
/// last rename wins with a complete file).
fn create_temp(path: &Path) -> std::io::Result<(PathBuf, std::fs::File)> {
    for n in 0.. {
        let tmp = temp_name(path, n);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
        {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    unreachable!("u64 attempts")
}

/// A temporary path beside `path` that no other writer holds, for writers
/// that open the file themselves (the rerun SDK, the PNG encoder): the file
/// is created empty here, for the writer to replace.
pub fn temp_path(path: &Path) -> std::io::Result<PathBuf> {
    create_temp(path).map(|(p, _)| p)
}

/// What a run has made that an interrupt must undo: temporary files,
/// staging directories and lock files (removed whole), and the directories
/// made for the run (removed only while empty). One registry per run,
/// passed in the run context and shared with the interrupt handler; each
/// entry is held by a guard for as long as it is unfinished.
#[derive(Debug, Clone, Default)]
pub struct Cleanup(std::sync::Arc<CleanupLists>);

#[derive(Debug, Default)]
struct CleanupLists {
    /// Removed whole.
    held: std::sync::Mutex<Vec<PathBuf>>,
    /// Directories the run made, in the order made: removed if empty,
    /// the last made first.
    empty_dirs: std::sync::Mutex<Vec<PathBuf>>,
    /// What was removed on the run's behalf (another run's leftovers), for
    /// the run to say.
    notes: std::sync::Mutex<Vec<String>>,
    /// Publications renaming files into place now: an interrupt waits for
    /// them, so a destination holds a whole set or none of it.
    publishing: std::sync::atomic::AtomicUsize,
}

/// Removes its path from the [`Cleanup`] registry when dropped (the file or
/// directory is finished, or removed by its owner).
#[derive(Debug)]
pub struct Held {
    cleanup: Cleanup,
    paths: Vec<PathBuf>,
    whole: bool,
}

impl Drop for Held {
    fn drop(&mut self) {
        let lists = &self.cleanup.0;
        let list = if self.whole {
            &lists.held
        } else {
            &lists.empty_dirs
        };
        if let Ok(mut p) = list.lock() {
            p.retain(|x| !self.paths.contains(x));
        }
    }
}

impl Cleanup {
    /// An empty registry.
    pub fn new() -> Cleanup {
        Cleanup::default()
    }

    /// Registers a file or directory to remove whole on an interrupt, for
    /// the life of the guard.
    pub fn hold(&self, path: &Path) -> Held {
        if let Ok(mut p) = self.0.held.lock() {
            p.push(path.to_owned());
        }
        Held {
            cleanup: self.clone(),
            paths: vec![path.to_owned()],
            whole: true,
        }
    }

    /// Registers directories made for a run, outermost first, to remove on
    /// an interrupt (innermost first) where nothing was published into
    /// them, for the life of the guard. Only directories the run made are
    /// ever registered: a user's directory, empty or not, is never removed.
    pub fn hold_made_dirs(&self, dirs: &[PathBuf]) -> Held {
        if let Ok(mut d) = self.0.empty_dirs.lock() {
            d.extend(dirs.iter().cloned());
        }
        Held {
            cleanup: self.clone(),
            paths: dirs.to_vec(),
            whole: false,
        }
    }

    /// Removes everything still held, then the directories made for
    /// unfinished runs if they are empty (for an interrupt handler: the
    /// finished outputs stay, the unfinished ones go). A publication
    /// renaming files into place is waited for first (renames take
    /// milliseconds; at most [`PUBLISH_WAIT`]), so a destination never
    /// holds part of a set.
    pub fn remove_all(&self) {
        let start = std::time::Instant::now();
        while self.0.publishing.load(std::sync::atomic::Ordering::SeqCst) > 0
            && start.elapsed() < PUBLISH_WAIT
        {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        if let Ok(p) = self.0.held.lock() {
            for f in p.iter() {
                if f.is_dir() {
                    let _ = std::fs::remove_dir_all(f);
                } else {
                    let _ = std::fs::remove_file(f);
                }
            }
        }
        if let Ok(d) = self.0.empty_dirs.lock() {
            for dir in d.iter().rev() {
                let _ = std::fs::remove_dir(dir);
            }
        }
    }

    /// Records that something was removed on the run's behalf.
    pub fn note(&self, text: String) {
        if let Ok(mut n) = self.0.notes.lock() {
            n.push(text);
        }
    }

    /// What was removed on the run's behalf since the last call.
    pub fn take_notes(&self) -> Vec<String> {
        self.0
            .notes
            .lock()
            .map(|mut n| std::mem::take(&mut *n))
            .unwrap_or_default()
    }

    /// Removes what dead runs left in `dir`: staging directories and lock
    /// temporaries whose owner ([`Owner`] in the name) no longer runs, each
    /// with a note. What a live run holds, and anything not named as
    /// armbond names its own, is left. `O(entries of dir)`.
    pub fn sweep_stale(&self, dir: &Path) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            let Some(name) = name.to_str() else { continue };
            // Both are named `<prefix><owner>-<n>`.
            let Some((owner, what)) = [
                (STAGING_PREFIX, "staging directory"),
                (LOCK_TEMP_PREFIX, "lock being taken"),
            ]
            .into_iter()
            .find_map(|(prefix, what)| {
                let (owner, _) = name.strip_prefix(prefix)?.rsplit_once('-')?;
                Some((Owner::parse(owner)?, what))
            }) else {
                continue;
            };
            if owner.is_alive() {
                continue;
            }
            let path = e.path();
            let removed = if path.is_dir() && !path.is_symlink() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            if removed.is_ok() {
                self.note(format!(
                    "removed {}: the {what} of process {}, which no longer runs (a run killed before it finished)",
                    path.display(),
                    owner.pid
                ));
            }
        }
    }
}

/// The path a staged file is published at: `dir/.armbond-staging.*/name`
/// is `dir/name`; any other path is itself. For messages, which should
/// name the file the user asked for, not where it waited.
pub fn as_published(path: &Path) -> PathBuf {
    let staged = path
        .parent()
        .and_then(Path::file_name)
        .is_some_and(|d| d.to_string_lossy().starts_with(STAGING_PREFIX));
    match (
        staged,
        path.parent().and_then(Path::parent),
        path.file_name(),
    ) {
        (true, Some(dir), Some(name)) => dir.join(name),
        _ => path.to_owned(),
    }
}

/// How long an interrupt waits for a publication in progress, at most.
pub const PUBLISH_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// How a staging directory's name begins: `.armbond-staging.<owner>-<n>`.
pub const STAGING_PREFIX: &str = ".armbond-staging.";

/// How a lock's temporary begins: `.armbond.lock.<owner>-<n>`, written whole and
/// then linked as [`LOCK_FILE`], so a lock file is never seen empty.
pub const LOCK_TEMP_PREFIX: &str = ".armbond.lock.";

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
#[derive(Debug)]
pub struct Staging {
    /// The run's registry, holding the staging directories until they go.
    cleanup: Cleanup,
    /// Destination directory, its staging directory and the registration.
    dirs: Vec<(PathBuf, PathBuf, Held)>,
    /// Staged path, final path (canonical directory) and the path as given.
    files: Vec<(PathBuf, PathBuf, PathBuf)>,
    /// Each final path's index in `files`: a lookup per output, so a set
    /// of `n` files costs `O(n)` to stage and claim, not `O(n^2)`.
    by_final: std::collections::HashMap<PathBuf, usize>,
    /// Destination directories this set created, outermost first: removed
    /// again (where still empty) when the set is dropped unpublished, so a
    /// refused command leaves no empty directory behind; each registered
    /// for an interrupt to remove the same way.
    created: Vec<(PathBuf, Held)>,
    /// Whether [`Staging::publish`] finished.
    published: bool,
    /// Final paths claimed by an output, with what claimed them.
    claims: std::collections::HashMap<PathBuf, String>,
    /// Paths no output may take (the run's inputs), with their role.
    protected: std::collections::HashMap<PathBuf, String>,
}

impl Staging {
    /// An empty set, whose staging directories `cleanup` removes on an
    /// interrupt.
    pub fn new(cleanup: &Cleanup) -> Staging {
        Staging {
            cleanup: cleanup.clone(),
            dirs: Vec::new(),
            files: Vec::new(),
            created: Vec::new(),
            published: false,
            claims: std::collections::HashMap::new(),
            protected: std::collections::HashMap::new(),
            by_final: std::collections::HashMap::new(),
        }
    }

    /// Protects the run's input files from its outputs: a later
    /// [`Staging::claim`] of one is refused. Each is kept both as the file
    /// it resolves to and as the name it was given by (its directory
    /// resolved), so neither the file nor a symlink the user reads it
    /// through is replaced. An input that cannot be resolved (it was read,
    /// so it existed) is kept as given.
    /// `inputs` are (role, path) pairs, as [`crate::run::RunContext::input_files`]
    /// gives them.
    pub fn protect(&mut self, inputs: &[(String, PathBuf)]) {
        for (role, path) in inputs {
            let as_named = path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .map_or_else(|| std::fs::canonicalize("."), std::fs::canonicalize)
                .ok()
                .zip(path.file_name())
                .map(|(d, n)| d.join(n));
            for p in [
                std::fs::canonicalize(path).ok(),
                as_named,
                Some(path.to_owned()),
            ]
            .into_iter()
            .flatten()
            {
                self.protected.entry(p).or_insert_with(|| role.to_owned());
            }
        }
    }

    /// As [`Staging::path`], for the output `what` (a flag such as
    /// `--json`, or a case's recording): refused when another output of
    /// this set claimed the same file (one would silently replace the
    /// other) or the file is one of the run's inputs (it would be destroyed).
    /// Paths are compared with their directories resolved: `out.json`,
    /// `./out.json` and a path through a symlinked directory are one file.
    pub fn claim(&mut self, path: &Path, what: &str) -> Result<PathBuf, WriteError> {
        let k = self.stage(path)?;
        let (staged, fin) = (self.files[k].0.clone(), self.files[k].1.clone());
        let refuse = |message: String| WriteError {
            path: path.to_owned(),
            source: std::io::Error::other(message),
        };
        if let Some(role) = self.protected.get(&fin) {
            return Err(refuse(format!(
                "it is this run's {role} input; writing {what} there would destroy it"
            )));
        }
        if let Some(other) = self.claims.get(&fin) {
            return Err(refuse(format!(
                "it is given for both {other} and {what}; one would replace the other"
            )));
        }
        self.claims.insert(fin, what.to_owned());
        Ok(staged)
    }

    /// Where to write the file that is to end up at `path`: the same name
    /// in the staging directory beside it (created here, as is the
    /// destination directory). A destination that is a directory is refused
    /// now, not at publication.
    pub fn path(&mut self, path: &Path) -> Result<PathBuf, WriteError> {
        let k = self.stage(path)?;
        Ok(self.files[k].0.clone())
    }

    /// [`Staging::path`]'s work: the index of `path`'s entry in `files`,
    /// made if new.
    fn stage(&mut self, path: &Path) -> Result<usize, WriteError> {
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
        let missing: Vec<PathBuf> = dir
            .ancestors()
            .take_while(|a| !a.as_os_str().is_empty() && !a.exists())
            .map(Path::to_path_buf)
            .collect();
        std::fs::create_dir_all(dir).map_err(fail)?;
        for d in missing.into_iter().rev() {
            let held = self.cleanup.hold_made_dirs(std::slice::from_ref(&d));
            self.created.push((d, held));
        }
        // One directory however it is spelt (`viz`, `./viz`, a symlink): one
        // staging directory and one lock for it, one entry per file.
        let dir = std::fs::canonicalize(dir).map_err(fail)?;
        let fin = dir.join(name);
        if let Some(&k) = self.by_final.get(&fin) {
            return Ok(k);
        }
        let staging = match self.dirs.iter().find(|(d, _, _)| *d == dir) {
            Some((_, s, _)) => s.clone(),
            None => {
                self.cleanup.sweep_stale(&dir);
                let s = create_staging_dir(&dir).map_err(fail)?;
                let held = self.cleanup.hold(&s);
                self.dirs.push((dir, s.clone(), held));
                s
            }
        };
        let staged = staging.join(name);
        self.by_final.insert(fin.clone(), self.files.len());
        self.files.push((staged, fin, path.to_owned()));
        Ok(self.files.len() - 1)
    }

    /// Gives up every staged file that was never written (the outputs of
    /// an interrupted run's unfinished cases), so [`Staging::publish`]
    /// publishes the rest instead of refusing the set; the paths as given.
    /// `O(files)`.
    pub fn release_unwritten(&mut self) -> Vec<PathBuf> {
        let (kept, gone): (Vec<_>, Vec<_>) = std::mem::take(&mut self.files)
            .into_iter()
            .partition(|(staged, _, _)| staged.is_file());
        self.files = kept;
        self.by_final = self
            .files
            .iter()
            .enumerate()
            .map(|(k, (_, fin, _))| (fin.clone(), k))
            .collect();
        gone.into_iter()
            .map(|(_, fin, given)| {
                self.claims.remove(&fin);
                given
            })
            .collect()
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
    pub fn publish(mut self) -> Result<(), WriteError> {
        for (staged, _, given) in &self.files {
            if !staged.is_file() {
                return Err(WriteError {
                    path: given.clone(),
                    source: std::io::Error::other("it was staged but never written"),
                });
            }
        }
        let mut dirs: Vec<&Path> = self.dirs.iter().map(|(d, _, _)| d.as_path()).collect();
        // One order for every run, so two runs never wait on each other's
        // second lock.
        dirs.sort();
        let _locks = dirs
            .iter()
            .map(|d| DirLock::acquire(d, LOCK_WAIT, &self.cleanup))
            .collect::<Result<Vec<_>, _>>()?;
        let publishing = &self.cleanup.0.publishing;
        publishing.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let renamed = self.files.iter().try_for_each(|(staged, fin, given)| {
            std::fs::rename(staged, fin).map_err(|source| WriteError {
                path: given.clone(),
                source,
            })
        });
        publishing.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
        renamed?;
        self.published = true;
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        // Each registration goes with its directory.
        for (_, s, _) in self.dirs.drain(..) {
            let _ = std::fs::remove_dir_all(s);
        }
        if !self.published {
            // Innermost first; `remove_dir` leaves a directory that holds
            // anything (another run's files, the user's).
            for (d, _) in self.created.drain(..).rev() {
                let _ = std::fs::remove_dir(d);
            }
        }
    }
}

/// Makes a new staging directory in `dir`: `.armbond-staging.<owner>-<n>`
/// ([`Owner::token`]: process id and start time, so the next run can tell
/// a dead owner's from a live one's), the first `n` not taken (`create_dir` makes the choice atomic, so two
/// runs, or two sets in one process, never share one).
fn create_staging_dir(dir: &Path) -> std::io::Result<PathBuf> {
    let owner = Owner::this().token();
    for n in 0.. {
        let s = dir.join(format!("{STAGING_PREFIX}{owner}-{n}"));
        match std::fs::create_dir(&s) {
            Ok(()) => return Ok(s),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    unreachable!("u64 attempts")
}

/// How long [`Staging::publish`] waits for another run to finish publishing
/// into the same directory (publishing is renames: milliseconds).
pub const LOCK_WAIT: std::time::Duration = std::time::Duration::from_secs(60);

/// Name of a directory's lock file.
pub const LOCK_FILE: &str = ".armbond.lock";

/// A directory's lock: the file `.armbond.lock` in it, holding the owner
/// ([`Owner::token`]: process id and start time), removed on drop (and by
/// the run's [`Cleanup`] on an interrupt). The owner is written into a
/// temporary first and the temporary linked as the lock, so a lock file is
/// never seen empty. A lock whose owner no longer runs (a killed run, or a
/// process id since reused: the start time differs) is taken over; one
/// that is not a regular file, or holds no owner, is not armbond's and is
/// refused at once with its path.
#[derive(Debug)]
pub struct DirLock(PathBuf, #[allow(dead_code)] Held);

impl DirLock {
    /// Takes the lock of `dir`, waiting up to `wait` for a running owner;
    /// then an error naming the owner's process id and the lock file.
    pub fn acquire(
        dir: &Path,
        wait: std::time::Duration,
        cleanup: &Cleanup,
    ) -> Result<DirLock, WriteError> {
        let path = dir.join(LOCK_FILE);
        let fail = |source: std::io::Error| WriteError {
            path: path.clone(),
            source,
        };
        let refuse = |m: String| fail(std::io::Error::other(m));
        let me = Owner::this();
        static ATTEMPT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = ATTEMPT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let tmp = dir.join(format!("{LOCK_TEMP_PREFIX}{}-{n}", me.token()));
        let tmp_held = cleanup.hold(&tmp);
        std::fs::write(&tmp, format!("{}\n", me.token())).map_err(|e| WriteError {
            path: tmp.clone(),
            source: e,
        })?;
        // Linking the written temporary makes the lock appear whole; a file
        // system without hard links gets the lock created and then written.
        let take = || match std::fs::hard_link(&tmp, &path) {
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::Unsupported | std::io::ErrorKind::PermissionDenied
                ) =>
            {
                let mut f = std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&path)?;
                f.write_all(format!("{}\n", me.token()).as_bytes())
            }
            other => other,
        };
        let start = std::time::Instant::now();
        let result = loop {
            match take() {
                Ok(()) => break Ok(DirLock(path.clone(), cleanup.hold(&path))),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let meta = match std::fs::symlink_metadata(&path) {
                        Ok(m) => m,
                        // Released between the link and the look: try again.
                        Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                        Err(e) => break Err(fail(e)),
                    };
                    if !meta.is_file() {
                        break Err(refuse(format!(
                            "it is not a lock file armbond made (a {}); remove it to publish into {}",
                            if meta.is_dir() {
                                "directory"
                            } else {
                                "symlink or special file"
                            },
                            dir.display()
                        )));
                    }
                    let mut text = std::fs::read_to_string(&path).unwrap_or_default();
                    if Owner::parse(&text).is_none() {
                        // Where locks are created then written (no hard
                        // links), the owner follows within microseconds.
                        std::thread::sleep(std::time::Duration::from_millis(50));
                        text = std::fs::read_to_string(&path).unwrap_or_default();
                    }
                    let Some(owner) = Owner::parse(&text) else {
                        break Err(refuse(format!(
                            "it holds no owner ({:?}), and armbond writes its owner before its lock appears: it is not armbond's; remove it to publish into {}",
                            text.chars().take(40).collect::<String>(),
                            dir.display()
                        )));
                    };
                    if !owner.is_alive() {
                        // Remove that lock, not one a third run has just
                        // taken in its place.
                        if std::fs::read_to_string(&path).ok().as_deref() == Some(text.as_str()) {
                            let _ = std::fs::remove_file(&path);
                        }
                        continue;
                    }
                    if start.elapsed() >= wait {
                        break Err(refuse(format!(
                            "process {}, which took this lock, is still running and has been publishing into {} for over {} s",
                            owner.pid,
                            dir.display(),
                            wait.as_secs()
                        )));
                    }
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                Err(e) => break Err(fail(e)),
            }
        };
        let _ = std::fs::remove_file(&tmp);
        drop(tmp_held);
        result
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// One CSV record as a line without its terminator, each field quoted by
/// the `csv` crate's rules (RFC 4180: a field holding a comma, a quote or
/// a line break is quoted, its quotes doubled). Column names come from
/// input files (joint and element names): a name is data, and a comma or a
/// newline in it must not make extra columns or rows.
pub fn csv_record<I, S>(fields: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<[u8]>,
{
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    // Writing into a Vec cannot fail, and a record of any bytes is valid.
    let _ = w.write_record(fields);
    let mut bytes = w.into_inner().unwrap_or_default();
    if bytes.last() == Some(&b'\n') {
        bytes.pop();
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;

    #[test]
    fn an_interrupt_waits_for_the_renames_in_progress() {
        // A signal during publication ran the cleanup at once, so the
        // destination kept some of the new files beside the old set's
        // others while the run said its unfinished outputs were removed.
        let cleanup = Cleanup::new();
        cleanup.0.publishing.fetch_add(1, Ordering::SeqCst);
        let handler = {
            let c = cleanup.clone();
            std::thread::spawn(move || c.remove_all())
        };
        std::thread::sleep(std::time::Duration::from_millis(200));
        assert!(!handler.is_finished(), "the cleanup did not wait");
        cleanup.0.publishing.fetch_sub(1, Ordering::SeqCst);
        handler.join().unwrap();
    }
}

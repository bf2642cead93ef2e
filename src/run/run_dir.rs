//! One directory per run: a command's report, plots, recordings and CSVs go
//! into `results/<command>-<UTC time>/` (or `--out DIR`), beside a
//! `run.json` that says what made them: the command line, armbond's version
//! and the source tree's git revision, the MuJoCo library, every input file
//! with its SHA-256, and the machine. A second run never writes into the
//! first's directory: default names are new for every run, and an `--out`
//! directory that holds files is refused unless the command is told
//! `--force`. `results/latest` points at the newest run.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::provenance::Provenance;
use crate::process::Owner;

/// Why a run directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The directory already holds files.
    #[error("run directory {0} already holds files: give another, or allow writing into it")]
    NotEmpty(PathBuf),
    /// The path given for the directory is something else.
    #[error("run directory {0} is {1}: give a directory, or a new name")]
    NotADirectory(PathBuf, String),
    /// A running armbond process is using the directory.
    #[error(
        "run directory {0} is in use by armbond process {1}, which is still running: give another"
    )]
    Live(PathBuf, u32),
    /// The directory is a file, or cannot be made or read.
    #[error("run directory {path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// A run's directory. Dropped without [`RunDir::keep`] (the run failed),
/// the directories the run made for it are removed where still empty; a
/// directory the user gave that already existed is never removed.
///
/// While the run lasts, the directory holds a marker, [`OWNER_FILE`],
/// naming the owner ([`Owner::token`]) and whether the run made the
/// directory. A run killed before it finished leaves the marker, and the
/// next run that creates a run directory beside it (or is given it with
/// `--out`) removes what the dead owner left, with a note: the whole
/// directory when the dead run made it and wrote no `run.json`, else only
/// the marker and the dead run's staging.
#[derive(Debug)]
pub struct RunDir {
    dir: PathBuf,
    started: String,
    kept: bool,
    /// The directories this run made, outermost first (`results/`, its
    /// run directory; an `--out` path's missing ancestors and itself).
    made: Vec<PathBuf>,
    /// Removes the made directories, if still empty, and the marker, when
    /// the run is interrupted.
    guard: Option<(crate::output::Held, crate::output::Held)>,
}

/// The marker a run keeps in its directory while it runs: its owner and
/// whether it made the directory (`<pid>-<start> made` or `... given`).
pub const OWNER_FILE: &str = ".armbond-run";

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(self.dir.join(OWNER_FILE));
        if !self.kept {
            // Innermost first; `remove_dir` leaves a directory holding
            // anything (outputs of an earlier run, the user's files).
            for d in self.made.iter().rev() {
                let _ = std::fs::remove_dir(d);
            }
        }
    }
}

/// What a dead run left in `dir`, a run directory holding its marker:
/// removed (with a note) unless its owner still runs. Only what armbond
/// itself leaves goes: the staging directories and lock temporaries of dead
/// owners, in `dir` and (when the dead run made `dir` and wrote no
/// `run.json`) in its subdirectories, then those subdirectories and `dir`
/// where they are left empty, and the marker. A file anyone put there
/// stays. Returns whether the directory is gone; a live owner's directory
/// is left and reported as `Err` with its process id.
fn sweep_dead_run(dir: &Path, cleanup: &crate::output::Cleanup) -> Result<bool, u32> {
    let marker = dir.join(OWNER_FILE);
    let Ok(text) = std::fs::read_to_string(&marker) else {
        return Ok(false);
    };
    let mut words = text.split_whitespace();
    let Some(owner) = words.next().and_then(Owner::parse) else {
        return Ok(false);
    };
    if owner.is_alive() {
        return Err(owner.pid);
    }
    let made = words.next() == Some("made");
    cleanup.sweep_stale(dir);
    let _ = std::fs::remove_file(&marker);
    if !made || dir.join("run.json").exists() {
        return Ok(false);
    }
    // The dead run's own output directories (`rrd/`, `plots/`): one level.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                cleanup.sweep_stale(&e.path());
                let _ = std::fs::remove_dir(e.path());
            }
        }
    }
    if std::fs::remove_dir(dir).is_ok() {
        cleanup.note(format!(
            "removed {}: the unfinished run directory of process {}, which no longer runs (a run killed before it finished)",
            dir.display(),
            owner.pid
        ));
        return Ok(true);
    }
    Ok(false)
}

/// The machine a run ran on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// Host name.
    pub hostname: String,
    /// Operating system and kernel release.
    pub os: String,
    /// CPU architecture.
    pub arch: &'static str,
    /// CPU model, from `/proc/cpuinfo` where there is one.
    pub cpu: String,
    /// Hardware threads available to the process.
    pub threads: usize,
}

impl Machine {
    /// This machine.
    pub fn this() -> Machine {
        let read = |p: &str| {
            std::fs::read_to_string(p)
                .map(|s| s.trim().to_owned())
                .unwrap_or_default()
        };
        let cpu = read("/proc/cpuinfo")
            .lines()
            .find_map(|l| {
                l.strip_prefix("model name")
                    .map(|r| r.trim_start_matches([' ', '\t', ':']).to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        let kernel = read("/proc/sys/kernel/osrelease");
        Machine {
            hostname: read("/proc/sys/kernel/hostname"),
            os: if kernel.is_empty() {
                std::env::consts::OS.to_owned()
            } else {
                format!("{} {kernel}", std::env::consts::OS)
            },
            arch: std::env::consts::ARCH,
            cpu,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// What `run.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest<'a> {
    /// The command line, program name first (an argument that is not
    /// UTF-8 shown with replacement characters; its bytes are in
    /// `command_line_bytes`).
    pub command_line: Vec<String>,
    /// Every argument that is not UTF-8, by its index in `command_line`, as
    /// hexadecimal bytes: the command line lossless.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub command_line_bytes: std::collections::BTreeMap<usize, String>,
    /// The working directory.
    pub working_directory: String,
    /// When the run started and when it wrote this, UTC, ISO 8601.
    pub started: String,
    /// When the run finished.
    pub finished: String,
    /// The source tree's git revision (with `-dirty` when it has
    /// uncommitted changes), or `unknown` outside a git checkout.
    pub git_revision: String,
    /// Versions and input files with their SHA-256.
    pub provenance: &'a Provenance,
    /// The tolerances used, when the command compares.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tolerances: Option<serde_json::Value>,
    /// The settings the run simulated with (per scenario: time step,
    /// integrator, gravity), when the command simulates robots.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settings: Option<serde_json::Value>,
    /// The machine.
    pub machine: Machine,
    /// The files the run wrote, relative to the run directory where inside it.
    pub outputs: Vec<String>,
    /// Whether the run's checks passed (for commands that check).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pass: Option<bool>,
}

impl RunDir {
    /// The directory `out` (refused when it holds files, unless `force`),
    /// or a new `results/<command>-<UTC time>` (with `-2`, `-3`, ... when a
    /// run of the same second has it). Created here, and registered with
    /// `cleanup` so an interrupt removes it while nothing was published.
    pub fn create(
        out: Option<&Path>,
        command: &str,
        force: bool,
        cleanup: &crate::output::Cleanup,
    ) -> Result<RunDir, RunDirError> {
        let started = utc_now();
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| RunDirError::Io { path, source }
        };
        // The directories about to be made for `d`, outermost first.
        let missing = |d: &Path| -> Vec<PathBuf> {
            let mut v: Vec<PathBuf> = d
                .ancestors()
                .take_while(|a| !a.as_os_str().is_empty() && !a.exists())
                .map(Path::to_path_buf)
                .collect();
            v.reverse();
            v
        };
        let mut made;
        let dir = match out {
            Some(d) => {
                if let Ok(meta) = std::fs::symlink_metadata(d) {
                    let what = if meta.file_type().is_symlink() && !d.exists() {
                        Some(format!(
                            "a symlink to {}, which does not exist",
                            std::fs::read_link(d)
                                .map(|t| t.display().to_string())
                                .unwrap_or_default()
                        ))
                    } else if d.exists() && !d.is_dir() {
                        Some("a file, not a directory".to_owned())
                    } else {
                        None
                    };
                    if let Some(what) = what {
                        return Err(RunDirError::NotADirectory(d.to_owned(), what));
                    }
                }
                if d.is_dir()
                    && let Err(pid) = sweep_dead_run(d, cleanup)
                {
                    return Err(RunDirError::Live(d.to_owned(), pid));
                }
                made = missing(d);
                if d.exists() {
                    let mut entries = std::fs::read_dir(d).map_err(io(d))?;
                    if entries.next().is_some() && !force {
                        return Err(RunDirError::NotEmpty(d.to_owned()));
                    }
                } else {
                    std::fs::create_dir_all(d).map_err(io(d))?;
                }
                d.to_owned()
            }
            None => {
                let stamp = started.replace([':', '-'], "").replace('T', "-");
                let stamp = stamp.trim_end_matches('Z');
                let base = Path::new("results");
                made = missing(base);
                std::fs::create_dir_all(base).map_err(io(base))?;
                // What runs killed before they finished left beside us.
                if let Ok(entries) = std::fs::read_dir(base) {
                    for e in entries.flatten() {
                        if e.file_type().is_ok_and(|t| t.is_dir()) {
                            let _ = sweep_dead_run(&e.path(), cleanup);
                        }
                    }
                }
                let mut n = 1;
                loop {
                    let name = if n == 1 {
                        format!("{command}-{stamp}")
                    } else {
                        format!("{command}-{stamp}-{n}")
                    };
                    let d = base.join(name);
                    // create_dir (not _all) fails if another run took it.
                    match std::fs::create_dir(&d) {
                        Ok(()) => {
                            made.push(d.clone());
                            break d;
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => n += 1,
                        Err(e) => return Err(io(&d)(e)),
                    }
                }
            }
        };
        let marker = dir.join(OWNER_FILE);
        let made_it = if made.last() == Some(&dir) {
            "made"
        } else {
            "given"
        };
        let guard = (cleanup.hold_made_dirs(&made), cleanup.hold(&marker));
        let run = RunDir {
            guard: Some(guard),
            dir,
            started,
            kept: false,
            made,
        };
        std::fs::write(&marker, format!("{} {made_it}\n", Owner::this().token()))
            .map_err(io(&marker))?;
        Ok(run)
    }

    /// Keeps the directory (the run wrote its results) and points
    /// `results/latest` at it; a sentence when `results/latest` is not
    /// armbond's to change (a file, a directory or a symlink to elsewhere,
    /// left as it is).
    pub fn keep(mut self) -> Option<String> {
        self.kept = true;
        self.guard = None;
        self.mark_latest()
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A file in the directory.
    pub fn join(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The manifest of this run, finished now: `command_line` as the
    /// operating system gave it (an argument that is not UTF-8 is written
    /// with its invalid bytes replaced, and its bytes kept in
    /// `command_line_bytes`; never a panic).
    pub fn manifest<'a>(
        &self,
        command_line: &[std::ffi::OsString],
        provenance: &'a Provenance,
        tolerances: Option<serde_json::Value>,
        settings: Option<serde_json::Value>,
        outputs: &[PathBuf],
        pass: Option<bool>,
    ) -> Manifest<'a> {
        Manifest {
            command_line: command_line
                .iter()
                .map(|a| a.to_string_lossy().into_owned())
                .collect(),
            command_line_bytes: command_line
                .iter()
                .enumerate()
                .filter(|(_, a)| a.to_str().is_none())
                .map(|(k, a)| (k, hex(a.as_encoded_bytes())))
                .collect(),
            working_directory: std::env::current_dir()
                .map(|d| d.display().to_string())
                .unwrap_or_default(),
            started: self.started.clone(),
            finished: utc_now(),
            git_revision: git_revision(),
            provenance,
            tolerances,
            settings,
            machine: Machine::this(),
            outputs: outputs
                .iter()
                .map(|p| p.strip_prefix(&self.dir).unwrap_or(p).display().to_string())
                .collect(),
            pass,
        }
    }

    /// Points `results/latest` at this directory when it is a default run
    /// directory under `results/` (best effort: a file system without
    /// symlinks keeps no pointer). Only a symlink armbond made is replaced:
    /// one whose target is a single name, a run directory beside it. A
    /// regular file, a directory or a symlink to elsewhere at
    /// `results/latest` is the user's and is left, with a sentence saying so.
    fn mark_latest(&self) -> Option<String> {
        let results = Path::new("results");
        if self.dir.parent() != Some(results) {
            return None;
        }
        let name = self.dir.file_name()?;
        let link = results.join("latest");
        if let Ok(meta) = std::fs::symlink_metadata(&link) {
            let ours = meta.file_type().is_symlink()
                && std::fs::read_link(&link).is_ok_and(|t| {
                    let mut c = t.components();
                    matches!(c.next(), Some(std::path::Component::Normal(_))) && c.next().is_none()
                });
            if !ours {
                return Some(format!(
                    "{} is not a link armbond made (a {}); left as it is, so it does not point at this run",
                    link.display(),
                    if meta.is_dir() {
                        "directory"
                    } else if meta.file_type().is_symlink() {
                        "symlink to elsewhere"
                    } else {
                        "file"
                    }
                ));
            }
        }
        let tmp = results.join(format!(".latest.{}", Owner::this().token()));
        #[cfg(unix)]
        {
            let _ = std::fs::remove_file(&tmp);
            if std::os::unix::fs::symlink(name, &tmp).is_ok()
                && std::fs::rename(&tmp, &link).is_err()
            {
                let _ = std::fs::remove_file(&tmp);
            }
        }
        #[cfg(not(unix))]
        let _ = (name, link, tmp);
        None
    }
}

/// Bytes as lower-case hexadecimal digits.
fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The source tree's git revision at run time: `git rev-parse HEAD` in the
/// crate's directory, `-dirty` appended when tracked files have changes;
/// `unknown` without git or outside a checkout.
pub fn git_revision() -> String {
    let dir = env!("CARGO_MANIFEST_DIR");
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(rev) if !rev.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        _ => "unknown".into(),
    }
}

/// Now, UTC, as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    utc_from_unix(secs)
}

/// A Unix time, UTC, as `YYYY-MM-DDTHH:MM:SSZ` (the proleptic Gregorian
/// calendar, by Howard Hinnant's days-from-civil inverse).
pub fn utc_from_unix(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

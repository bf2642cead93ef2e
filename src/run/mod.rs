//! The run context and what hangs off it, below the harness: the work
//! budgets, the progress and message sink, the verbosity, the registry of
//! unfinished outputs an interrupt removes, the command line, the
//! provenance of the inputs and the run directories. A [`RunContext`] is
//! made once per run (by the command line, a test or an embedding) and
//! passed explicitly to everything that runs engines or writes results; the
//! library keeps no run state in globals.

pub mod budget;
pub mod progress;
pub mod provenance;
pub mod run_dir;

use std::collections::HashSet;
use std::ffi::OsString;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

pub use budget::Budget;
pub use progress::{Level, Silent, Sink};

use crate::input::{InputError, Source};
use crate::output::Cleanup;
use provenance::Provenance;

/// How much a run says besides errors and results.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum Verbosity {
    /// No warnings or notes.
    Quiet,
    /// Warnings and notes, once each.
    #[default]
    Normal,
    /// Also which files are read and how each scenario is set up.
    Verbose,
}

/// Everything a run needs besides its inputs, passed explicitly.
pub struct RunContext {
    /// The work budgets.
    pub budget: Budget,
    /// How much to say.
    pub verbosity: Verbosity,
    /// Unfinished outputs, for an interrupt to remove.
    pub cleanup: Cleanup,
    /// The command line as given, program first (kept as the operating
    /// system gave it: an argument need not be UTF-8), for `run.json`.
    pub command_line: Vec<OsString>,
    /// Set to stop the run: engines stop at their next progress report
    /// ([`REPORT_EVERY`](progress::REPORT_EVERY) steps) with
    /// [`Interrupted`], and no new case starts. The command line ends the
    /// process on a signal instead, unless [`RunContext::stops_cleanly`];
    /// an embedding (the Python package) sets this on `KeyboardInterrupt`.
    pub interrupt: Arc<AtomicBool>,
    /// Set while the command can stop cleanly on a signal and keep what it
    /// finished (`verify`'s cases): the binary's signal handler then sets
    /// [`RunContext::interrupt`] at the first signal instead of ending the
    /// process, and ends it at the second.
    pub stops_cleanly: Arc<AtomicBool>,
    sink: Arc<dyn Sink>,
    /// Warnings and notes already given.
    said: Mutex<HashSet<String>>,
    /// The inputs read, in order, each once, with its role.
    inputs: Mutex<Vec<(String, Arc<Source>)>>,
    /// The MuJoCo versions models were compiled in.
    mujoco: Mutex<std::collections::BTreeSet<crate::mujoco::Version>>,
}

impl Default for RunContext {
    fn default() -> Self {
        RunContext::new(Arc::new(Silent))
    }
}

impl std::fmt::Debug for RunContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunContext")
            .field("budget", &self.budget)
            .field("verbosity", &self.verbosity)
            .field("command_line", &self.command_line)
            .finish_non_exhaustive()
    }
}

impl RunContext {
    /// Default budgets, normal verbosity, a new cleanup registry and no
    /// command line, reporting to `sink`.
    pub fn new(sink: Arc<dyn Sink>) -> RunContext {
        RunContext {
            budget: Budget::default(),
            verbosity: Verbosity::Normal,
            cleanup: Cleanup::new(),
            command_line: Vec::new(),
            interrupt: Arc::new(AtomicBool::new(false)),
            stops_cleanly: Arc::new(AtomicBool::new(false)),
            sink,
            said: Mutex::new(HashSet::new()),
            inputs: Mutex::new(Vec::new()),
            mujoco: Mutex::new(Default::default()),
        }
    }

    /// The command line as text, for a human (an argument that is not
    /// UTF-8 shown with replacement characters; `armbond` when none was
    /// given).
    pub fn command_line_text(&self) -> String {
        if self.command_line.is_empty() {
            return "armbond".into();
        }
        self.command_line
            .iter()
            .map(|a| a.to_string_lossy())
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Reads the input `path` (at most `limit` bytes) once, as `role`, and
    /// records it for the provenance.
    pub fn read(&self, role: &str, path: &Path, limit: u64) -> Result<Arc<Source>, InputError> {
        self.verbose(&format!("reading {role} from {}", path.display()));
        let s = Arc::new(Source::read(path, limit)?);
        self.record(role, &s);
        Ok(s)
    }

    /// Reads the input a command uses as `role` once ([`Source::resolve`]:
    /// `given`, else `default` in the working directory, else the built-in
    /// copy `builtin`, with a note saying so), and records it for the
    /// provenance.
    pub fn input(
        &self,
        role: &str,
        given: Option<&Path>,
        default: &'static str,
        builtin: &str,
        limit: u64,
    ) -> Result<Arc<Source>, InputError> {
        let s = Arc::new(Source::resolve(given, default, builtin, limit)?);
        if s.is_builtin() {
            self.note(&format!(
                "{default} is not in the working directory; using the copy built into armbond (pass the file to choose one)"
            ));
        } else {
            self.verbose(&format!("reading {role} from {}", s.path().display()));
        }
        self.record(role, &s);
        Ok(s)
    }

    /// Records an input read elsewhere (e.g. a built-in copy used as it is).
    pub fn record(&self, role: &str, source: &Arc<Source>) {
        if let Ok(mut i) = self.inputs.lock() {
            i.push((role.to_owned(), Arc::clone(source)));
        }
    }

    /// The input last read as `role`, if any.
    pub fn source_of(&self, role: &str) -> Option<Arc<Source>> {
        self.inputs
            .lock()
            .ok()?
            .iter()
            .rev()
            .find(|(r, _)| r == role)
            .map(|(_, s)| Arc::clone(s))
    }

    /// The inputs read from files so far (built-in copies left out), each
    /// with its role: what no output of the run may replace
    /// ([`crate::output::Staging::protect`]).
    pub fn input_files(&self) -> Vec<(String, std::path::PathBuf)> {
        self.inputs
            .lock()
            .map(|i| {
                i.iter()
                    .filter(|(_, s)| !s.is_builtin())
                    .map(|(role, s)| (role.clone(), s.path().to_owned()))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The versions and every input recorded so far, in the order read.
    pub fn provenance(&self) -> Provenance {
        let mut p = Provenance::new();
        if let Ok(i) = self.inputs.lock() {
            for (role, s) in i.iter() {
                p.source(role, s);
            }
        }
        if let Ok(m) = self.mujoco.lock()
            && !m.is_empty()
        {
            p.mujoco(&m.iter().copied().collect::<Vec<_>>());
        }
        p
    }

    /// Records that the run compares against MuJoCo `version`, for the
    /// provenance (which names the default version when none is recorded).
    pub fn used_mujoco(&self, version: crate::mujoco::Version) {
        if let Ok(mut m) = self.mujoco.lock() {
            m.insert(version);
        }
    }

    /// [`Interrupted`] once [`RunContext::interrupt`] is set.
    pub fn check_interrupt(&self) -> Result<(), Interrupted> {
        if self.interrupt.load(Ordering::Relaxed) {
            Err(Interrupted)
        } else {
            Ok(())
        }
    }

    /// The sink.
    pub fn sink(&self) -> &dyn Sink {
        self.sink.as_ref()
    }

    /// A result line, for standard output.
    pub fn out(&self, text: &str) {
        self.sink.message(Level::Out, text);
    }

    /// A result line for standard error (standard output carries a report).
    pub fn info(&self, text: &str) {
        self.sink.message(Level::Info, text);
    }

    /// A result line: to standard error when `report_on_stdout` (standard
    /// output carries a report, `-`), else to standard output.
    pub fn human(&self, report_on_stdout: bool, text: &str) {
        if report_on_stdout {
            self.info(text);
        } else {
            self.out(text);
        }
    }

    /// A warning, once per run whatever the number of times it is met;
    /// nothing when quiet.
    pub fn warn(&self, text: &str) {
        self.once(Level::Warning, text);
    }

    /// A note, once per run; nothing when quiet.
    pub fn note(&self, text: &str) {
        self.once(Level::Note, text);
    }

    /// Detail, when verbose.
    pub fn verbose(&self, text: &str) {
        if self.verbosity == Verbosity::Verbose {
            self.sink.message(Level::Verbose, text);
        }
    }

    fn once(&self, level: Level, text: &str) {
        if self.verbosity == Verbosity::Quiet {
            return;
        }
        let first = self
            .said
            .lock()
            .map(|mut s| s.insert(text.to_owned()))
            .unwrap_or(true);
        if first {
            self.sink.message(level, text);
        }
    }

    /// Work of `items` units begins (see [`Sink::begin`]); it ends when
    /// the returned guard is dropped.
    pub fn begin(&self, what: &str, items: Option<u64>) -> Work<'_> {
        self.sink.begin(what, items);
        Work { ctx: self }
    }

    /// One unit of the work begun is done.
    pub fn item_done(&self) {
        self.sink.item_done();
    }

    /// One unit of the work begun is done, `line` saying which and how it
    /// went ([`Sink::item_finished`]); quiet drops the line, not the count.
    pub fn item_finished(&self, line: &str) {
        if self.verbosity == Verbosity::Quiet {
            self.sink.item_done();
        } else {
            self.sink.item_finished(line);
        }
    }

    /// An engine run advanced by `simulated` seconds.
    pub fn advance(&self, simulated: f64) {
        self.sink.advance(simulated);
    }

    /// An engine run finished.
    pub fn run_done(&self) {
        self.sink.run_done();
    }

    /// A model was compiled.
    pub fn compiled(&self, what: &str) {
        self.sink.compiled(what);
    }
}

/// The run was stopped by its caller ([`RunContext::interrupt`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

/// Work begun with [`RunContext::begin`]; ends it when dropped.
#[must_use = "the work ends when this is dropped"]
pub struct Work<'a> {
    ctx: &'a RunContext,
}

impl Drop for Work<'_> {
    fn drop(&mut self) {
        self.ctx.sink.end();
    }
}

//! What a run tells its caller while it works: how far it has got (runs
//! done, simulated seconds, items of a known count), which models it
//! compiled, and its messages (warnings, notes, result lines). All of it
//! goes to one [`Sink`] held by the run context; the command line draws a
//! progress bar and prints the messages, a library caller collects them or
//! drops them ([`Silent`]). Engines report every [`REPORT_EVERY`] steps.

/// Steps between two reports of one run.
pub const REPORT_EVERY: usize = 1000;

/// What kind of message, which decides where the command line puts it and
/// whether `--quiet` or `--verbose` shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Level {
    /// A result line (a table row, "wrote ..."): standard output.
    Out,
    /// A result line for standard error, because standard output carries a
    /// report (`--json -`); shown at every verbosity.
    Info,
    /// A warning: shown unless quiet.
    Warning,
    /// A note (a built-in file used, a choice made): shown unless quiet.
    Note,
    /// Detail shown only when verbose.
    Verbose,
}

/// Where a run's progress and messages go. Every method has a default that
/// drops what it is given, so a sink implements what it shows.
pub trait Sink: Send + Sync {
    /// A message (already filtered by verbosity and, for warnings and
    /// notes, given once per run).
    fn message(&self, _level: Level, _text: &str) {}
    /// Work of `items` units (cases, points; `None`: not counted) begins.
    fn begin(&self, _what: &str, _items: Option<u64>) {}
    /// One unit of the work begun is done.
    fn item_done(&self) {}
    /// One unit of the work begun is done, and `line` says which and how
    /// it went (a case, its verdict and its time): for a log, where no bar
    /// shows the count. By default, [`Sink::item_done`].
    fn item_finished(&self, _line: &str) {
        self.item_done();
    }
    /// The work begun is over.
    fn end(&self) {}
    /// An engine run advanced by `simulated` seconds.
    fn advance(&self, _simulated: f64) {}
    /// An engine run finished.
    fn run_done(&self) {}
    /// A model was compiled (`what`: e.g. "MuJoCo model ur5", "bond graph
    /// ur5"): a scenario compiles each of its models once.
    fn compiled(&self, _what: &str) {}
}

/// A sink that drops everything: a library caller's default.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Sink for Silent {}

//! How far long work has got: every engine run reports the simulated time
//! it advances to one process-wide sink, which the command line draws as a
//! progress bar (runs done, simulated seconds, rate). Without a sink the
//! reports cost one lock read per [`REPORT_EVERY`] steps.
//!
//! A sink, not an argument threaded through every study: the studies
//! (`verify`, `paper`, `identify`, `sweep`, `converge`) run engines from
//! many layers down, and what they report is the same everywhere.

use std::sync::{Arc, RwLock};

/// Steps between two reports of one run.
pub const REPORT_EVERY: usize = 1000;

/// Where progress goes.
pub trait Sink: Send + Sync {
    /// A run advanced by `simulated` seconds.
    fn advance(&self, simulated: f64);
    /// A run finished.
    fn run_done(&self);
}

static SINK: RwLock<Option<Arc<dyn Sink>>> = RwLock::new(None);

/// Sets the process's sink (`None`: report nowhere).
pub fn set_sink(sink: Option<Arc<dyn Sink>>) {
    if let Ok(mut s) = SINK.write() {
        *s = sink;
    }
}

fn with(f: impl FnOnce(&dyn Sink)) {
    if let Ok(s) = SINK.read()
        && let Some(sink) = s.as_ref()
    {
        f(sink.as_ref());
    }
}

/// Reports `simulated` seconds of a run.
pub fn advance(simulated: f64) {
    with(|s| s.advance(simulated));
}

/// Reports a finished run.
pub fn run_done() {
    with(|s| s.run_done());
}

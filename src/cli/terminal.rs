//! The command line's sink: result lines to standard output, everything
//! else to standard error, and a progress bar on standard error while work
//! of a known size runs, hidden when standard error is not a terminal
//! (nothing in a pipe or a log). Its message counts the engine runs, the
//! simulated seconds and the rate against the wall clock.

use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use crate::run::{Level, Sink};

/// Progress and messages on a terminal.
#[derive(Default)]
pub struct TerminalSink {
    bar: Mutex<Option<Bar>>,
}

struct Bar {
    bar: ProgressBar,
    runs: u64,
    simulated: f64,
    start: Instant,
}

impl Bar {
    fn show(&self) {
        let wall = self.start.elapsed().as_secs_f64().max(1e-9);
        self.bar.set_message(format!(
            "{} runs, {:.0} s simulated, {:.0}x real time",
            self.runs,
            self.simulated,
            self.simulated / wall
        ));
    }
}

impl TerminalSink {
    /// No work begun.
    pub fn new() -> TerminalSink {
        TerminalSink::default()
    }

    fn with_bar(&self, f: impl FnOnce(&mut Bar)) {
        if let Ok(mut b) = self.bar.lock()
            && let Some(bar) = b.as_mut()
        {
            f(bar);
        }
    }
}

/// Writes `line` and a newline, dropping it when the reader has gone (a
/// closed pipe, `armbond verify | head -1`): a closed standard output must
/// not cost the run its files, so SIGPIPE stays ignored (Rust's default)
/// and the failed write is not an error. `println!` would panic there.
pub fn write_line(to: &mut dyn std::io::Write, line: &str) {
    let _ = writeln!(to, "{line}").and_then(|()| to.flush());
}

impl Sink for TerminalSink {
    fn message(&self, level: Level, text: &str) {
        let line = match level {
            Level::Out | Level::Info | Level::Verbose => text.to_owned(),
            Level::Warning => format!("warning: {text}"),
            Level::Note => format!("note: {text}"),
        };
        // Above a visible bar (which is on standard error); plainly when
        // the bar is hidden, so logs and pipes see every line.
        let bar = self
            .bar
            .lock()
            .ok()
            .and_then(|b| b.as_ref().map(|b| b.bar.clone()))
            .filter(|b| !b.is_hidden());
        match (bar, level) {
            (Some(b), _) => b.println(line),
            (None, Level::Out) => write_line(&mut std::io::stdout().lock(), &line),
            (None, _) => write_line(&mut std::io::stderr().lock(), &line),
        }
    }

    fn begin(&self, what: &str, items: Option<u64>) {
        let bar = match items {
            Some(n) => ProgressBar::new(n).with_style(
                ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} (eta {eta})")
                    .expect("valid template"),
            ),
            None => {
                let b = ProgressBar::new_spinner().with_style(
                    ProgressStyle::with_template("{spinner} {prefix}: {msg} ({elapsed})")
                        .expect("valid template"),
                );
                b.enable_steady_tick(std::time::Duration::from_millis(200));
                b
            }
        };
        bar.set_prefix(what.to_owned());
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(Bar {
                bar,
                runs: 0,
                simulated: 0.0,
                start: Instant::now(),
            });
        }
    }

    fn item_done(&self) {
        self.with_bar(|b| b.bar.inc(1));
    }

    /// On a terminal the bar counts it; where the bar is hidden (standard
    /// error is a pipe or a log), the line is printed instead, so a long
    /// run says what it has finished.
    fn item_finished(&self, line: &str) {
        let mut shown = false;
        self.with_bar(|b| {
            b.bar.inc(1);
            shown = !b.bar.is_hidden();
        });
        if !shown {
            write_line(&mut std::io::stderr().lock(), line);
        }
    }

    fn end(&self) {
        if let Ok(mut b) = self.bar.lock()
            && let Some(bar) = b.take()
        {
            bar.bar.finish_and_clear();
        }
    }

    fn advance(&self, simulated: f64) {
        self.with_bar(|b| {
            b.simulated += simulated;
            b.show();
        });
    }

    fn run_done(&self) {
        self.with_bar(|b| {
            b.runs += 1;
            b.show();
        });
    }
}

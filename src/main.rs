//! The `armbond` binary: signal handling, parsing, the run context, the
//! command ([`armbond::cli`]) and the exit code (0 pass, 1 a check failed,
//! 2 an error, 130 interrupted).

use std::process::ExitCode;
use std::sync::Arc;

use armbond::cli::{self, Cli, EXIT_ERROR, EXIT_INTERRUPTED, TerminalSink};

/// Rust ignores SIGPIPE, so writing to a closed pipe (`armbond graph ... |
/// head`) fails and `println!` panics. Restore the default action, as
/// command-line tools have it: the process ends quietly when its reader
/// goes away.
fn restore_sigpipe() {
    const SIGPIPE: i32 = 13;
    const SIG_DFL: usize = 0;
    unsafe extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    // SAFETY: setting a signal to its default action before any thread starts.
    unsafe {
        signal(SIGPIPE, SIG_DFL);
    }
}

fn main() -> ExitCode {
    use clap::{CommandFactory as _, FromArgMatches as _};
    restore_sigpipe();
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let matches = Cli::command()
        .long_version(cli::long_version())
        .get_matches_from(&args);
    let parsed = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let fail = |e: anyhow::Error| {
        eprintln!("error: {}", cli::error_text(&e));
        ExitCode::from(EXIT_ERROR)
    };
    let ctx = match cli::context(&parsed, Arc::new(TerminalSink::new()), args) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    // On SIGINT or SIGTERM: remove what this run has not finished (every
    // output goes to a staging directory first), keep the finished ones,
    // exit 130.
    let cleanup = ctx.cleanup.clone();
    let _ = ctrlc::set_handler(move || {
        cleanup.remove_all();
        eprintln!("armbond: interrupted; unfinished outputs removed");
        // `_exit`, not `exit`: the worker threads may be inside MuJoCo or
        // rerun's writer, and `exit` would run the C libraries' exit
        // handlers and static destructors under them (a SIGTERM during the
        // parallel cases of `verify` ended in SIGSEGV once in CI). Nothing
        // is left to flush: the unfinished outputs are gone, and standard
        // error is unbuffered.
        unsafe extern "C" {
            fn _exit(status: i32) -> !;
        }
        // SAFETY: `_exit` ends the process at once; it reads no Rust state.
        unsafe { _exit(i32::from(EXIT_INTERRUPTED)) }
    });
    match cli::exec(&parsed.command, &ctx) {
        Ok(outcome) => ExitCode::from(outcome.code()),
        Err(e) => fail(e),
    }
}

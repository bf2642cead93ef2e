//! The `armbond` binary: signal handling, parsing, the run context, the
//! command ([`armbond::cli`]) and the exit code (0 pass, 1 a check failed,
//! 2 an error, 130 interrupted).

use std::process::ExitCode;
use std::sync::Arc;

use armbond::cli::{self, Cli, EXIT_ERROR, EXIT_INTERRUPTED, TerminalSink};

fn main() -> ExitCode {
    use clap::FromArgMatches as _;
    // SIGPIPE stays ignored (Rust's default): a reader that goes away
    // (`armbond verify | head -1`) makes a write fail, which the sink
    // drops, and the run still publishes its files.
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let matches = cli::command(&args).get_matches_from(&args);
    let parsed = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let fail = |e: anyhow::Error| {
        cli::write_line(
            &mut std::io::stderr().lock(),
            &format!("error: {}", cli::error_text(&e)),
        );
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
        cli::write_line(
            &mut std::io::stderr().lock(),
            "armbond: interrupted; unfinished outputs removed",
        );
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

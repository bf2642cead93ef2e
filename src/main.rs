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
    // exit 130. While a command stops cleanly (`verify`'s cases), the first
    // signal only asks it to stop: it keeps the cases it finished in a
    // report marked incomplete and exits 130 itself; a second signal ends
    // the process as above.
    let cleanup = ctx.cleanup.clone();
    let (interrupt, stops_cleanly) = (ctx.interrupt.clone(), ctx.stops_cleanly.clone());
    let _ = ctrlc::set_handler(move || {
        use std::sync::atomic::Ordering;
        if stops_cleanly.load(Ordering::SeqCst) && !interrupt.swap(true, Ordering::SeqCst) {
            cli::write_line(
                &mut std::io::stderr().lock(),
                "armbond: interrupted; stopping the cases in progress and keeping the finished ones in a report marked incomplete (interrupt again to stop at once and keep nothing)",
            );
            return;
        }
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
        // Stopped cleanly with nothing finished to keep (its staged
        // outputs are gone with the command's state).
        Err(e) if e.chain().any(|c| c.is::<armbond::run::Interrupted>()) => {
            cli::write_line(
                &mut std::io::stderr().lock(),
                "armbond: interrupted before anything finished; nothing kept",
            );
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Err(e) => fail(e),
    }
}

//! The command line, one module per command: each has its clap arguments
//! (`Args`), turns them into validated options, and runs them with
//! `exec(&options, &RunContext) -> Outcome` over library functions. This is
//! the only part of armbond that uses `anyhow`, and the only part that
//! knows the flags: it maps library errors to messages that name them
//! ([`error_text`]). `main.rs` parses, builds the run context
//! ([`context`]), calls [`exec`] and turns the outcome into the exit code.

pub mod bench;
pub mod common;
pub mod converge;
pub mod diagnose;
pub mod fit;
pub mod graph;
pub mod identify;
pub mod inverse;
pub mod merge;
pub mod mjcf;
pub mod paper;
pub mod simulate;
pub mod sweep;
mod terminal;
pub mod urdf;
pub mod verify;

use std::ffi::OsString;
use std::sync::Arc;

use clap::{Parser, Subcommand};

pub use terminal::{TerminalSink, write_line};

use crate::run::budget::{BadScale, Budget, Exceeded};
use crate::run::{RunContext, Sink, Verbosity};

/// Verification harness for bond-graph models of manipulator joints against MuJoCo 2.2.
#[derive(Parser, Debug)]
#[command(name = "armbond", version, about, long_about = None)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub command: Command,
    /// Multiply every work budget (steps per run, values per recording,
    /// sweep points, convergence halvings) by this factor; a request above
    /// a budget is refused before any work.
    #[arg(long, global = true, default_value_t = 1.0)]
    pub budget_scale: f64,
    /// Print no warnings or notes (errors still go to standard error).
    #[arg(long, global = true, conflicts_with = "verbose")]
    pub quiet: bool,
    /// Say more: which files each command reads, and each scenario's step
    /// and integrator.
    #[arg(long, global = true)]
    pub verbose: bool,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Generate the arm's URDF for each load mode and its drive file from the
    /// parameter file, and the same for the whole 6-DOF arm.
    Urdf(urdf::Args),
    /// Convert URDF to MJCF: DC-motor actuators where the drive file gives a
    /// drive, torque motors elsewhere, armature and options.
    Mjcf(mjcf::Args),
    /// Run the paper's constant-speed motions and write one CSV per case.
    Simulate(simulate::Args),
    /// Run the case matrix through MuJoCo and the bond graph and compare every
    /// signal at every step. Exit 0 when every case passes, 1 when any fails, 2 on error.
    Verify(verify::Args),
    /// Which term of which joint departs: along MuJoCo's motion, the link
    /// torques the bond graph needs, split into inertial, velocity-product,
    /// gravity and dissipative parts against MuJoCo's, with both energies.
    Diagnose(diagnose::Args),
    /// Fit named parameters of your model to the rigid-body truth: least
    /// squares against MuJoCo's inverse dynamics (or a measured CSV), with
    /// standard errors, indistinguishable pairs and the fitted model file.
    Fit(fit::Args),
    /// MuJoCo's error against the bond graph's adaptive reference for dt, dt/2,
    /// dt/4, dt/8, with the observed order of convergence.
    Converge(converge::Args),
    /// Joint torques along a trajectory from the bond graph and from
    /// `mj_inverse`, written as CSV; exits 1 if they differ by more than the
    /// tolerance file's `[inverse]` bound.
    Inverse(inverse::Args),
    /// The paper's results beside ours: Table 5 recomputed, Table 6 with our
    /// model, energy per cycle, sensitivity to the assumed values, Figure 6.
    Paper(paper::Args),
    /// Fit joint friction and joint V's stroke start to the measured effective
    /// power of two load modes, test on the third, and write the fitted parameters.
    Identify(identify::Args),
    /// Sweep the end-effector mass, citrus mass, citrus offset and gear ratio
    /// (one at a time), printing energy per cycle and peak torque and current.
    Sweep(sweep::Args),
    /// Time MuJoCo and the bond graph side by side, in one run: the bare
    /// step and evaluate+step (RK4 and Euler) on the arm, the 6-DOF arm and
    /// any URDF given; the arm's whole 12 s case; serial chains of n links
    /// (RK4) with each engine's fitted cost exponent.
    Bench(bench::Args),
    /// Join the run directories of a sharded verify (`verify --shard i/n`)
    /// into one report, checking that every shard is there once and that
    /// all came from the same inputs, versions and settings.
    Merge(merge::Args),
    /// Show a bond-graph model file: elements, bonds, causality, states; write
    /// Graphviz DOT; optionally simulate it and print its energy ledger.
    Graph(graph::Args),
}

/// How a command ended, when it ran to its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Every check passed (or the command checks nothing): exit 0.
    Pass,
    /// A check failed: exit 1.
    Fail,
    /// Interrupted by a signal, with what finished kept: exit 130
    /// ([`EXIT_INTERRUPTED`]).
    Interrupted,
}

impl Outcome {
    /// The outcome of a check.
    pub fn of(pass: bool) -> Outcome {
        if pass { Outcome::Pass } else { Outcome::Fail }
    }

    /// The process exit code.
    pub fn code(self) -> u8 {
        match self {
            Outcome::Pass => 0,
            Outcome::Fail => 1,
            Outcome::Interrupted => EXIT_INTERRUPTED,
        }
    }
}

/// Exit code of an error (bad input, a failed run).
pub const EXIT_ERROR: u8 = 2;

/// Exit code of a run interrupted by SIGINT or SIGTERM.
pub const EXIT_INTERRUPTED: u8 = 130;

/// The run context of a parsed command line: its budget scale and
/// verbosity, reporting to `sink`, with the command line kept as given.
pub fn context(
    cli: &Cli,
    sink: Arc<dyn Sink>,
    command_line: Vec<OsString>,
) -> anyhow::Result<RunContext> {
    let mut ctx = RunContext::new(sink);
    ctx.budget = Budget::scaled(cli.budget_scale)?;
    ctx.verbosity = if cli.quiet {
        Verbosity::Quiet
    } else if cli.verbose {
        Verbosity::Verbose
    } else {
        Verbosity::Normal
    };
    ctx.command_line = command_line;
    Ok(ctx)
}

/// Runs a command.
pub fn exec(command: &Command, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let outcome = exec_command(command, ctx);
    // What was removed on the run's behalf: another run's leftovers.
    for note in ctx.cleanup.take_notes() {
        ctx.note(&note);
    }
    outcome
}

fn exec_command(command: &Command, ctx: &RunContext) -> anyhow::Result<Outcome> {
    match command {
        Command::Urdf(a) => urdf::exec(a.options()?, ctx),
        Command::Mjcf(a) => mjcf::exec(a.options()?, ctx),
        Command::Simulate(a) => simulate::exec(&a.options()?, ctx),
        Command::Verify(a) => verify::exec(&a.options()?, ctx),
        Command::Converge(a) => converge::exec(a.options()?, ctx),
        Command::Diagnose(a) => diagnose::exec(&a.options()?, ctx),
        Command::Fit(a) => fit::exec(a.options()?, ctx),
        Command::Inverse(a) => inverse::exec(&a.options()?, ctx),
        Command::Paper(a) => paper::exec(a.options()?, ctx),
        Command::Identify(a) => identify::exec(a.options()?, ctx),
        Command::Sweep(a) => sweep::exec(a.options(ctx)?, ctx),
        Command::Bench(a) => bench::exec(a.options()?, ctx),
        Command::Graph(a) => graph::exec(&a.options()?, ctx),
        Command::Merge(a) => merge::exec(a, ctx),
    }
}

/// Parses `args` (program name first) and runs the command in this
/// process, reporting to `sink`: the exit code, with an error's text given
/// to the sink as `error: ...`. What `main` does, without the signal
/// handling, for tests and embeddings.
pub fn run(args: Vec<OsString>, sink: Arc<dyn Sink>) -> u8 {
    use clap::FromArgMatches as _;
    let matches = match command(&args).try_get_matches_from(&args) {
        Ok(m) => m,
        Err(e) => {
            sink.message(crate::run::Level::Info, e.render().to_string().trim_end());
            return if e.use_stderr() { EXIT_ERROR } else { 0 };
        }
    };
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => {
            sink.message(crate::run::Level::Info, e.render().to_string().trim_end());
            return EXIT_ERROR;
        }
    };
    let result = context(&cli, sink.clone(), args).and_then(|ctx| exec(&cli.command, &ctx));
    match result {
        Ok(o) => o.code(),
        Err(e) => {
            sink.message(
                crate::run::Level::Info,
                &format!("error: {}", error_text(&e)),
            );
            EXIT_ERROR
        }
    }
}

/// The command line's parser for `args`: with `--version` among them, its
/// long version names each MuJoCo library and whether it loads (which opens
/// them); without, nothing is opened before a command asks.
pub fn command(args: &[OsString]) -> clap::Command {
    use clap::CommandFactory as _;
    let cmd = Cli::command();
    if args.iter().skip(1).any(|a| a == "--version") {
        cmd.long_version(long_version())
    } else {
        cmd
    }
}

/// `--version`: armbond's version and each MuJoCo library, whether it loads (made
/// once per process: clap takes a static string).
pub fn long_version() -> &'static str {
    static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TEXT.get_or_init(version_text)
}

fn version_text() -> String {
    use crate::mujoco::Version;
    let mut text = env!("CARGO_PKG_VERSION").to_owned();
    for v in Version::ALL {
        let default = if v == Version::default() {
            ", the default"
        } else {
            ""
        };
        let state = match v.available() {
            Ok(()) => format!("loads (mj_version() = {})", v.code()),
            Err(e) => format!("not available: {e}"),
        };
        text.push_str(&format!("\nMuJoCo {v}{default}: {state}"));
    }
    text
}

/// The error and its causes on one line, `a: b: c`, leaving out a cause
/// whose text the message before it already ends with (library errors name
/// their operating-system cause in their own text and also return it as
/// their source, so `{:#}` would print it twice); then what the user can do
/// about it where a flag does it (a budget: `--budget-scale`).
pub fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    let mut hint = None;
    for cause in e.chain() {
        if cause.downcast_ref::<Exceeded>().is_some() {
            hint = Some("pass --budget-scale to raise it");
        }
        if cause.downcast_ref::<BadScale>().is_some() {
            hint = Some("give --budget-scale a positive number");
        }
        let c = cause.to_string();
        if text.is_empty() {
            text = c;
        } else if !text.ends_with(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    if let Some(h) = hint {
        text.push_str("; ");
        text.push_str(h);
    }
    text
}

//! The `armbond` command line: the only place that uses `anyhow`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self, six_dof, urdf};
use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use armbond::harness::engine;
use armbond::harness::graph_run;
use armbond::harness::mujoco_engine::MujocoEngine;
use armbond::harness::scenario::Scenario;
use armbond::harness::trajectory::Motion;
use armbond::mujoco::Model;
use armbond::output::{Staging, write_atomic};
use armbond::robot::{DriveFile, Integrator, Robot};

/// Verification harness for bond-graph models of manipulator joints against MuJoCo 2.2.
#[derive(Parser)]
#[command(name = "armbond", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Multiply every work budget (steps per run, values per recording,
    /// sweep points, convergence halvings) by this factor; a request above
    /// a budget is refused before any work.
    #[arg(long, global = true, default_value_t = 1.0)]
    budget_scale: f64,
    /// Print no warnings or notes (errors still go to standard error).
    #[arg(long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Say more: which files each command reads, and each scenario's step
    /// and integrator.
    #[arg(long, global = true)]
    verbose: bool,
}

/// How much the commands say on standard error besides errors.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Verbosity {
    Quiet,
    Normal,
    Verbose,
}

static VERBOSITY: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(1);

fn verbosity() -> Verbosity {
    match VERBOSITY.load(std::sync::atomic::Ordering::Relaxed) {
        0 => Verbosity::Quiet,
        1 => Verbosity::Normal,
        _ => Verbosity::Verbose,
    }
}

/// Prints `message` on standard error with `--verbose` only.
fn say_verbose(message: &str) {
    if verbosity() == Verbosity::Verbose {
        eprintln!("{message}");
    }
}

/// `--version`: armbond's version and the MuJoCo library it loads.
fn long_version() -> String {
    let mj = armbond::mujoco::version();
    format!(
        "{} (MuJoCo library {}.{}.{}, mj_version() = {mj}; bindings for {})",
        env!("CARGO_PKG_VERSION"),
        mj / 100,
        mj / 10 % 10,
        mj % 10,
        armbond::mujoco::REQUIRED_VERSION
    )
}

#[derive(Subcommand)]
enum Command {
    /// Generate the arm's URDF for each load mode and its drive file from the
    /// parameter file, and the same for the whole 6-DOF arm.
    Urdf {
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Joints I to IV of the whole arm (default: urdf/picking_arm_6dof.toml in the working directory, else the built-in copy).
        #[arg(long)]
        six_dof: Option<PathBuf>,
        /// Directory to write `<name>_<mode>.urdf` into.
        #[arg(long, default_value = "urdf")]
        out_dir: PathBuf,
    },
    /// Convert URDF to MJCF: DC-motor actuators where the drive file gives a
    /// drive, torque motors elsewhere, armature and options.
    Mjcf {
        /// Parameter file of the arm, for its options (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long, conflicts_with = "urdf")]
        params: Option<PathBuf>,
        /// Any fixed-base URDF to convert (default: the arm's
        /// `<urdf-dir>/<name>_<mode>.urdf` for every mode, with its drive file).
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Drive file for `--urdf` (default: no drives: torque motors on every joint).
        #[arg(long, requires = "urdf")]
        drives: Option<PathBuf>,
        /// Time step for `--urdf`, s (default: 1 ms, or finer for fast drive modes).
        #[arg(long, requires = "urdf")]
        dt: Option<f64>,
        /// Where the arm's per-mode URDFs and drive file are read from when `--urdf` is not given.
        #[arg(long, default_value = "urdf")]
        urdf_dir: PathBuf,
        /// Directory to write the MJCF into (`<urdf stem>.xml`).
        #[arg(long, default_value = "mjcf")]
        out_dir: PathBuf,
    },
    /// Run the paper's constant-speed motions and write one CSV per case.
    Simulate {
        /// Which engine simulates.
        #[arg(long, value_enum, default_value_t = EngineArg::Mujoco)]
        engine: EngineArg,
        /// Load mode.
        #[arg(long, value_enum, default_value_t = ModeArg::All)]
        mode: ModeArg,
        /// Which joints move.
        #[arg(long, value_enum, default_value_t = MotionArg::All)]
        motion: MotionArg,
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Simulate this MJCF instead of the one made from the parameters
        /// (needs `--mode` other than `all`; the mode picks the trajectory only).
        #[arg(long)]
        mjcf: Option<PathBuf>,
        /// Directory for `sim_<engine>_<mode>_<motion>.csv` (default: the run directory).
        #[arg(long)]
        out_dir: Option<PathBuf>,
        /// Log every N-th time step (1 logs every step).
        #[arg(long, default_value_t = 10)]
        log_every: usize,
        #[command(flatten)]
        run: RunOut,
    },
    /// Run the case matrix through MuJoCo and the bond graph and compare every
    /// signal at every step. Exit 0 when every case passes, 1 when any fails, 2 on error.
    Verify {
        /// Verify any fixed-base URDF instead of the built-in arm: its default
        /// sweeps (each joint alone, then `all_joints`) under the default controller.
        #[arg(long, conflicts_with_all = ["params", "bondgraph_params", "six_dof"])]
        urdf: Option<PathBuf>,
        /// Drive file for `--urdf` (default: torque sources on every joint).
        #[arg(long, requires = "urdf")]
        drives: Option<PathBuf>,
        /// Motions for `--urdf` from a TOML file (default: the sweeps; format in
        /// the docs of `harness::trajectory::load_motions`).
        #[arg(long, requires = "urdf")]
        trajectory: Option<PathBuf>,
        /// Time step for `--urdf`, s (default: 1 ms, or finer for fast drive modes).
        #[arg(long, requires = "urdf")]
        dt: Option<f64>,
        /// Integrator for `--urdf`.
        #[arg(long, value_enum, default_value_t = FixedArg::Rk4, requires = "urdf")]
        integrator: FixedArg,
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy); MuJoCo, the motion and the controller use it.
        #[arg(long)]
        params: Option<PathBuf>,
        /// A different parameter file for the bond-graph side (to check a modified model
        /// against the trusted one; default: the same as --params).
        #[arg(long)]
        bondgraph_params: Option<PathBuf>,
        /// Tolerance file (default: tolerances.toml in the working directory, else the built-in copy).
        #[arg(long)]
        tolerances: Option<PathBuf>,
        /// Verify the whole 6-DOF arm (joints I to IV from this file, or the
        /// built-in urdf/picking_arm_6dof.toml with `--six-dof default`) in front of
        /// the parameter file's V and VI; motions v, vi, both and all.
        #[arg(long, conflicts_with = "bondgraph_params")]
        six_dof: Option<String>,
        /// Load mode(s) of the built-in arm.
        #[arg(long, value_enum, default_value_t = ModeArg::All)]
        mode: ModeArg,
        /// Motion: `all`, or one by name (the arm: v, vi, both; a URDF: a
        /// joint's name or all_joints).
        #[arg(long, default_value = "all")]
        motion: String,
        /// Drive(s): closed loop, open loop (MuJoCo's voltages replayed), or both.
        #[arg(long, value_enum, default_value_t = DriveArg::All)]
        drive: DriveArg,
        /// Also run the reference comparison (bond graph with the adaptive solver).
        #[arg(long)]
        reference: bool,
        /// Write the report as JSON here (default: report.json in the run directory; `-`: standard output).
        #[arg(long)]
        json: Option<PathBuf>,
        /// Directory for one rerun recording per case (default: rrd/ in the run directory).
        #[arg(long)]
        rrd_dir: Option<PathBuf>,
        /// Do not write rerun recordings.
        #[arg(long)]
        no_rrd: bool,
        /// Logging rate of the recordings, Hz of simulated time.
        #[arg(long, default_value_t = 50.0)]
        log_hz: f64,
        /// Directory for the per-case PNG plots (default: plots/ in the run directory).
        #[arg(long)]
        plots_dir: Option<PathBuf>,
        /// Do not write plots.
        #[arg(long)]
        no_plots: bool,
        #[command(flatten)]
        run: RunOut,
    },
    /// MuJoCo's error against the bond graph's adaptive reference for dt, dt/2,
    /// dt/4, dt/8, with the observed order of convergence.
    Converge {
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Load mode.
        #[arg(long, value_enum, default_value_t = OneMode::Harvest)]
        mode: OneMode,
        /// Which joints move.
        #[arg(long, value_enum, default_value_t = OneMotion::Both)]
        motion: OneMotion,
        /// MuJoCo's integrator (default: the parameter file's).
        #[arg(long, value_enum)]
        integrator: Option<FixedArg>,
        /// The largest step, s (default: 1.6e-3 for RK4, where dt*w_n = 1.9 is
        /// inside RK4's stability region and the finest level's error stays
        /// above round-off; 1e-4 for Euler, inside its stability limit of 3.2e-4 s).
        #[arg(long)]
        dt: Option<f64>,
        /// Number of halvings.
        #[arg(long, default_value_t = 3)]
        levels: usize,
        /// Relative tolerance of the reference solution.
        #[arg(long, default_value_t = 1e-12)]
        rtol: f64,
    },
    /// Joint torques along a trajectory from the bond graph and from
    /// `mj_inverse`, written as CSV; exits 1 if they differ by more than 1e-9 relative.
    Inverse {
        /// Any fixed-base URDF instead of the built-in arm.
        #[arg(long, conflicts_with = "params")]
        urdf: Option<PathBuf>,
        /// Drive file for `--urdf`.
        #[arg(long, requires = "urdf")]
        drives: Option<PathBuf>,
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Load mode of the built-in arm.
        #[arg(long, value_enum, default_value_t = OneMode::Harvest)]
        mode: OneMode,
        /// The motion by name (default: `both` for the arm, `all_joints` for a URDF).
        #[arg(long)]
        motion: Option<String>,
        /// Output CSV (default: results/inverse_<model>_<motion>.csv).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write every N-th step.
        #[arg(long, default_value_t = 10)]
        every: usize,
    },
    /// The paper's results beside ours: Table 5 recomputed, Table 6 with our
    /// model, energy per cycle, sensitivity to the assumed values, Figure 6.
    Paper {
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Markdown report (default: paper.md in the run directory).
        #[arg(long)]
        markdown: Option<PathBuf>,
        /// JSON report (default: paper.json in the run directory).
        #[arg(long)]
        json: Option<PathBuf>,
        /// Figure 6 from our model, PNG (default: figure6.png in the run directory).
        #[arg(long)]
        figure: Option<PathBuf>,
        /// Relative change for the sensitivity study (0 skips it).
        #[arg(long, default_value_t = 0.2)]
        sensitivity: f64,
        #[command(flatten)]
        run: RunOut,
    },
    /// Fit joint friction and joint V's stroke start to the measured effective
    /// power of two load modes, test on the third, and write the fitted parameters.
    Identify {
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// The mode held out for the test (the other two are fitted).
        #[arg(long, value_enum, default_value_t = OneMode::Harvest)]
        test: OneMode,
        /// Where to write the parameter file with the fitted values.
        #[arg(long, default_value = "results/identified.toml")]
        out: PathBuf,
    },
    /// Sweep the end-effector mass, citrus mass, citrus offset and gear ratio
    /// (one at a time), printing energy per cycle and peak torque and current.
    Sweep {
        /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Points per axis.
        #[arg(long, default_value_t = 7)]
        points: usize,
        /// CSV output (default: sweep.csv in the run directory).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// PNG output (default: sweep.png in the run directory).
        #[arg(long)]
        png: Option<PathBuf>,
        #[command(flatten)]
        run: RunOut,
    },
    /// Time MuJoCo and the bond graph side by side, in one run: the bare
    /// step and evaluate+step (RK4 and Euler) on the arm, the 6-DOF arm and
    /// any URDF given; the arm's whole 12 s case; serial chains of n links
    /// (RK4) with each engine's fitted cost exponent.
    Bench {
        /// Another robot to time (repeatable), e.g. a published arm.
        #[arg(long)]
        urdf: Vec<PathBuf>,
        /// Chain lengths of the scaling study.
        #[arg(long, value_delimiter = ',', default_value = "2,4,8,16,32")]
        chains: Vec<usize>,
        /// Time step of the chains, s (MuJoCo's C benchmark in the issue used 1e-4).
        #[arg(long, default_value_t = 1e-4)]
        chain_dt: f64,
        /// Short batches (about 0.05 s per measurement): for smoke tests, not for figures.
        #[arg(long)]
        quick: bool,
        /// JSON report.
        #[arg(long, default_value = "results/bench/bench.json")]
        json: PathBuf,
        /// Scaling plot.
        #[arg(long, default_value = "results/bench/scaling.png")]
        png: PathBuf,
    },
    /// Show a bond-graph model file: elements, bonds, causality, states; write
    /// Graphviz DOT; optionally simulate it and print its energy ledger.
    Graph {
        /// The model file (TOML); or give `--arm MODE` for the arm's own graph.
        file: Option<PathBuf>,
        /// Show the bond graph of the built-in arm (parameter file: --params) in this load mode.
        #[arg(long, value_enum, conflicts_with_all = ["file", "urdf"])]
        arm: Option<OneMode>,
        /// Show the bond graph generated for any fixed-base URDF.
        #[arg(long, conflicts_with = "file")]
        urdf: Option<PathBuf>,
        /// Drive file for `--urdf`.
        #[arg(long, requires = "urdf")]
        drives: Option<PathBuf>,
        /// Parameter file for `--arm` (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
        #[arg(long, requires = "arm")]
        params: Option<PathBuf>,
        /// Where to write the DOT (default: `results/<file stem>.dot`).
        #[arg(long)]
        dot: Option<PathBuf>,
        /// Simulate from the file's initial state for this many seconds.
        #[arg(long)]
        simulate: Option<f64>,
        /// Integrator for `--simulate`.
        #[arg(long, value_enum, default_value_t = IntegratorArg::Dopri5)]
        integrator: IntegratorArg,
        /// Fixed step for RK4 and Euler, s.
        #[arg(long, default_value_t = 1e-4)]
        dt: f64,
        /// Relative tolerance for DOPRI5.
        #[arg(long, default_value_t = 1e-10)]
        rtol: f64,
        /// Most integration steps `--simulate` may take: fixed-step runs
        /// above it are refused up front, DOPRI5 stops when it is used up.
        #[arg(long, default_value_t = armbond::bondgraph::integrate::DEFAULT_MAX_STEPS)]
        max_steps: u64,
        /// Input values, `name=value`, repeatable.
        #[arg(long = "input", value_parser = parse_input)]
        inputs: Vec<(String, f64)>,
        /// Sample intervals of `--simulate` (the series has one more row, t = 0 included).
        #[arg(long, default_value_t = 1000)]
        samples: usize,
        /// Write the run of `--simulate` as CSV: time, every state, every bond's effort and flow, and the ledger, with SI units in the header.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the run of `--simulate` as a rerun recording (one time series per column).
        #[arg(long)]
        rrd: Option<PathBuf>,
    },
}

/// Where a run's results go.
#[derive(clap::Args, Debug, Clone)]
struct RunOut {
    /// The run directory: report, plots, recordings and run.json (what made them: command line,
    /// versions, git revision, input files with SHA-256, machine). Default: a new
    /// results/<command>-<UTC time>/, and results/latest points at it.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write into an --out directory that already holds files.
    #[arg(long)]
    force: bool,
}

fn parse_input(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("expected name=value, got {s:?}"))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|e| format!("input {name}: {e}"))?;
    Ok((name.trim().to_owned(), v))
}

#[derive(Clone, Copy, ValueEnum)]
enum IntegratorArg {
    /// Classic RK4, fixed step `--dt`.
    Rk4,
    /// Semi-implicit Euler, fixed step `--dt`.
    Euler,
    /// Adaptive Dormand-Prince 5(4) at `--rtol`.
    Dopri5,
}

#[derive(Clone, Copy, ValueEnum)]
enum EngineArg {
    /// MuJoCo 2.2.2 with DC-motor user dynamics.
    Mujoco,
    /// The bond graph of the arm, with MuJoCo's integrator and step.
    Bondgraph,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Idle,
    Unload,
    Harvest,
    All,
}

impl ModeArg {
    fn modes(self) -> Vec<LoadMode> {
        match self {
            ModeArg::Idle => vec![LoadMode::Idle],
            ModeArg::Unload => vec![LoadMode::Unload],
            ModeArg::Harvest => vec![LoadMode::Harvest],
            ModeArg::All => LoadMode::ALL.to_vec(),
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum OneMode {
    Idle,
    Unload,
    Harvest,
}

impl OneMode {
    fn mode(self) -> LoadMode {
        match self {
            OneMode::Idle => LoadMode::Idle,
            OneMode::Unload => LoadMode::Unload,
            OneMode::Harvest => LoadMode::Harvest,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum OneMotion {
    V,
    Vi,
    Both,
}

impl OneMotion {
    fn motion(self) -> Motion {
        match self {
            OneMotion::V => Motion::V,
            OneMotion::Vi => Motion::Vi,
            OneMotion::Both => Motion::Both,
        }
    }
}

impl FixedArg {
    fn integrator(self) -> Integrator {
        match self {
            FixedArg::Rk4 => Integrator::Rk4,
            FixedArg::Euler => Integrator::Euler,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum FixedArg {
    Rk4,
    Euler,
}

#[derive(Clone, Copy, ValueEnum)]
enum DriveArg {
    Closed,
    Open,
    All,
}

#[derive(Clone, Copy, ValueEnum)]
enum MotionArg {
    V,
    Vi,
    Both,
    All,
}

impl MotionArg {
    fn motions(self) -> Vec<Motion> {
        match self {
            MotionArg::V => vec![Motion::V],
            MotionArg::Vi => vec![Motion::Vi],
            MotionArg::Both => vec![Motion::Both],
            MotionArg::All => Motion::ALL.to_vec(),
        }
    }
}

/// Says, once per file, that a default file is not in the working
/// directory and its built-in copy is used.
fn note_builtin(file: &str) {
    use std::sync::Mutex;
    if verbosity() == Verbosity::Quiet {
        return;
    }
    static SAID: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
    if !said.iter().any(|f| f == file) {
        eprintln!(
            "note: {file} is not in the working directory; using the copy built into armbond (pass the file to choose one)"
        );
        said.push(file.to_owned());
    }
}

/// Prints a warning, once per run whatever the number of times it is met.
fn warn_once(message: &str) {
    use std::sync::Mutex;
    if verbosity() == Verbosity::Quiet {
        return;
    }
    static SAID: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
    if !said.iter().any(|m| m == message) {
        eprintln!("warning: {message}");
        said.push(message.to_owned());
    }
}

/// Warns where a scenario's model cannot follow its motions
/// ([`Scenario::implausibilities`]).
fn warn_implausible(scenarios: &[Scenario]) {
    for s in scenarios {
        say_verbose(&format!(
            "scenario `{}`: {} joints from {}, step {} s, {}, {} motion(s); the step passed the stability check",
            s.name,
            s.trusted.joints.len(),
            s.trusted.source.display(),
            s.options.timestep,
            s.options.integrator.mjcf_name(),
            s.motions.len()
        ));
        for w in s.implausibilities() {
            warn_once(&w);
        }
    }
}

fn load_params(path: Option<&Path>) -> anyhow::Result<ArmParams> {
    let params = match path {
        Some(p) => {
            say_verbose(&format!("reading parameters from {}", p.display()));
            ArmParams::load(p)?
        }
        None => {
            let (p, from) = ArmParams::load_default()?;
            match from {
                None => note_builtin(armbond::arm::params::BUILTIN_PATH),
                Some(f) => say_verbose(&format!("reading parameters from {}", f.display())),
            }
            p
        }
    };
    for w in &params.warnings {
        warn_once(w);
    }
    Ok(params)
}

fn load_six_dof(path: Option<&Path>) -> anyhow::Result<six_dof::SixDofParams> {
    Ok(match path {
        Some(p) => six_dof::SixDofParams::load(p)?,
        None => {
            let (p, from) = six_dof::SixDofParams::load_default()?;
            if from.is_none() {
                note_builtin(six_dof::BUILTIN_PATH);
            }
            p
        }
    })
}

fn cmd_urdf(params: Option<&Path>, six_dof: Option<&Path>, out_dir: &Path) -> anyhow::Result<()> {
    let params = load_params(params)?;
    let mut out = Staging::new();
    for mode in LoadMode::ALL {
        let path = out_dir.join(urdf::file_name(&params, mode));
        let text = urdf::generate(&params, mode);
        // Read back as a robot before writing: never write a URDF we cannot read.
        Robot::from_urdf_str(&text, &path, None)
            .with_context(|| format!("generated URDF for mode {mode} does not read back"))?;
        out.write(&path, text.as_bytes())?;
    }
    let path = out_dir.join(arm::drives_file_name(&params));
    let text = arm::drives_toml(&params);
    DriveFile::from_toml_str(&text, &path)
        .context("the generated drive file does not read back")?;
    out.write(&path, text.as_bytes())?;
    // The whole 6-DOF arm: joints I to IV in front of the same V and VI.
    let six = load_six_dof(six_dof)?;
    let drives_path = out_dir.join(six_dof::drives_file_name(&six));
    let drives_text = six_dof::drives_toml(&params, &six);
    let drives = DriveFile::from_toml_str(&drives_text, &drives_path)
        .context("the generated 6-DOF drive file does not read back")?;
    for mode in LoadMode::ALL {
        let path = out_dir.join(six_dof::file_name(&six, mode));
        let text = six_dof::generate(&params, &six, mode, false);
        Robot::from_urdf_str(&text, &path, Some(&drives))
            .with_context(|| format!("generated 6-DOF URDF for mode {mode} does not read back"))?;
        out.write(&path, text.as_bytes())?;
    }
    out.write(&drives_path, drives_text.as_bytes())?;
    let written: Vec<PathBuf> = out.finals().map(Path::to_owned).collect();
    out.publish()?;
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn cmd_mjcf(
    params: Option<&Path>,
    urdf_file: Option<&Path>,
    drives: Option<&Path>,
    dt: Option<f64>,
    urdf_dir: &Path,
    out_dir: &Path,
) -> anyhow::Result<()> {
    // (robot, options) for each MJCF to write.
    let mut jobs = Vec::new();
    match urdf_file {
        Some(f) => {
            let s = Scenario::from_urdf(f, drives, dt, Integrator::Rk4)?;
            jobs.push((s.trusted, s.options));
        }
        None => {
            let p = load_params(params)?;
            let drives = DriveFile::load(&urdf_dir.join(arm::drives_file_name(&p)))?;
            for mode in LoadMode::ALL {
                let input = urdf_dir.join(urdf::file_name(&p, mode));
                let robot = Robot::from_urdf_file(&input, Some(&drives))?;
                jobs.push((robot, arm::sim_options(&p, mode)));
            }
        }
    }
    for (robot, options) in jobs {
        let stem = robot
            .source
            .file_stem()
            .with_context(|| format!("{} names no file", robot.source.display()))?
            .to_string_lossy()
            .into_owned();
        let xml = armbond::robot::mjcf::write(&robot, &options);
        // Load it in MuJoCo before writing: never write an MJCF MuJoCo rejects.
        Model::from_xml_str(&xml, &format!("{stem}.xml")).with_context(|| {
            format!(
                "MuJoCo rejects the MJCF converted from {}",
                robot.source.display()
            )
        })?;
        let path = out_dir.join(armbond::names::file_name(&stem, "xml"));
        write_atomic(&path, xml.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn cmd_simulate(
    engine_arg: EngineArg,
    mode: ModeArg,
    motion: MotionArg,
    params: Option<&Path>,
    mjcf_file: Option<&Path>,
    out_dir: Option<&Path>,
    log_every: usize,
    run_out: &RunOut,
) -> anyhow::Result<()> {
    let params_path = params;
    let params = load_params(params)?;
    let run = armbond::harness::run_dir::RunDir::create(
        run_out.out.as_deref(),
        "simulate",
        run_out.force,
    )?;
    let out_dir = out_dir.map_or_else(|| run.dir().to_owned(), Path::to_owned);
    let out_dir = out_dir.as_path();
    if log_every == 0 {
        bail!("--log-every must be at least 1");
    }
    if mjcf_file.is_some() && matches!(mode, ModeArg::All) {
        bail!("--mjcf simulates one model: give --mode idle, unload or harvest too");
    }
    let cases: Vec<(LoadMode, Motion)> = mode
        .modes()
        .into_iter()
        .flat_map(|m| motion.motions().into_iter().map(move |mo| (m, mo)))
        .collect();
    // Every target checked before the first run: a failure never leaves a
    // mixed set of new and old CSVs.
    let engine_name = match engine_arg {
        EngineArg::Mujoco => "mujoco",
        EngineArg::Bondgraph => "bondgraph",
    };
    for (mode, motion) in &cases {
        check_output_path(&out_dir.join(format!("sim_{engine_name}_{mode}_{motion}.csv")))?;
    }
    // Published together at the end: a failure in a later case leaves the
    // earlier CSVs of a previous run as they were.
    let mut out = Staging::new();
    let progress = Progress::new("simulate: cases", Some(cases.len() as u64));
    let bar = &progress.bar;
    for (mode, motion) in cases {
        let scenario = arm::scenario(&params, &params, mode)?;
        warn_implausible(std::slice::from_ref(&scenario));
        let traj = scenario.motion(motion.name()).expect("the arm's motions");
        let controller = &scenario.controller;
        let joints = scenario.trusted.joint_names();
        let (name, samples, ledger) = match engine_arg {
            EngineArg::Mujoco => {
                let model = match mjcf_file {
                    Some(f) => {
                        let m = Model::from_file(f)?;
                        scenario
                            .check_model_step(&m)
                            .with_context(|| format!("the time step of {}", f.display()))?;
                        m
                    }
                    None => scenario.mujoco_model()?,
                };
                let mut eng = MujocoEngine::new(&model, &scenario.trusted).with_context(|| {
                    format!("the MJCF does not carry the arm's joints and motors (mode {mode})")
                })?;
                let samples = engine::run(&mut eng, traj, controller, log_every, |_| {})
                    .with_context(|| format!("simulating mode {mode}, motion {motion}"))?;
                ("mujoco", samples, None)
            }
            EngineArg::Bondgraph => {
                if mjcf_file.is_some() {
                    bail!("--mjcf applies to --engine mujoco only");
                }
                let arm_graph = scenario.bond_graph()?;
                let mut eng = BondGraphEngine::new(
                    &arm_graph,
                    Scheme::Fixed(params.simulation.integrator),
                    params.simulation.timestep,
                )?;
                let samples = engine::run(&mut eng, traj, controller, log_every, |_| {})
                    .with_context(|| format!("simulating mode {mode}, motion {motion}"))?;
                let ledger = arm_graph.summarize(&eng.ledger()?);
                ("bondgraph", samples, Some(ledger))
            }
        };
        bar.inc(1);
        let path = out_dir.join(format!("sim_{name}_{mode}_{motion}.csv"));
        out.write(&path, engine::to_csv(&samples, &joints).as_bytes())?;
        let last = samples.last().expect("a run logs at least one sample");
        say(
            bar,
            format!(
                "{} ({} rows; final q = {:.2}, {:.2} deg; E = {:.3} J)",
                path.display(),
                samples.len(),
                last.q[0].to_degrees(),
                last.q[1].to_degrees(),
                last.e
            ),
        );
        if let Some(ledger) = ledger {
            say(bar, ledger.to_string());
        }
    }
    drop(progress);
    let n = out.finals().count();
    let mut provenance = params_provenance(params_path)?;
    if let Some(m) = mjcf_file {
        provenance.file("mjcf", m)?;
    }
    let dir = publish_run(run, out, &provenance, None, None)?;
    println!(
        "wrote {n} CSV file(s) into {}; run directory {}",
        out_dir.display(),
        dir.display()
    );
    Ok(())
}

/// What `graph --simulate` writes besides its summary.
struct GraphOutputs<'a> {
    csv: Option<&'a Path>,
    rrd: Option<&'a Path>,
}

#[allow(clippy::too_many_arguments)]
fn cmd_graph(
    file: Option<&Path>,
    arm: Option<(OneMode, Option<&Path>)>,
    robot_urdf: Option<(&Path, Option<&Path>)>,
    dot: Option<&Path>,
    request: Option<graph_run::Request>,
    inputs: &[(String, f64)],
    outputs: GraphOutputs<'_>,
) -> anyhow::Result<()> {
    use armbond::bondgraph::{dot, file as model_file, simulate::System};
    use std::io::Write as _;
    if request.is_none() && (outputs.csv.is_some() || outputs.rrd.is_some()) {
        bail!("--csv and --rrd write the run of --simulate: give --simulate SECONDS too");
    }
    // Every destination checked before the work.
    // `--csv -` sends the series to standard output and everything else
    // printed here to standard error.
    let csv_stdout = is_stdout(outputs.csv);
    let mut info: Box<dyn std::io::Write> = if csv_stdout {
        Box::new(std::io::stderr())
    } else {
        Box::new(std::io::stdout())
    };
    let mut out = Staging::new();
    let csv_path = match outputs.csv {
        Some(p) if !csv_stdout => Some(out.path(p)?),
        _ => None,
    };
    let rrd_path = outputs.rrd.map(|p| out.path(p)).transpose()?;
    let arm_graph;
    let mf = file.map(model_file::load).transpose()?;
    let (model, initial, label): (&armbond::bondgraph::Model, Vec<f64>, String) =
        match (file, &mf, arm, robot_urdf) {
            (Some(f), Some(mf), None, None) => {
                (&mf.model, mf.initial.clone(), f.display().to_string())
            }
            (None, None, Some((mode, params)), None) => {
                let p = load_params(params)?;
                arm_graph = arm::bondgraph::for_mode(&p, mode.mode())?;
                let x0 = arm_graph.rest_state(&[p.joint5.start, p.joint6.start]);
                write!(info, "{}", arm_graph.describe())?;
                (
                    &arm_graph.model,
                    x0,
                    format!("arm {} ({})", p.name, mode.mode()),
                )
            }
            (None, None, None, Some((u, drives))) => {
                let sc = Scenario::from_urdf(u, drives, None, Integrator::Rk4)?;
                let x0 = sc.motions[0].1.start();
                arm_graph = sc.bond_graph()?;
                write!(info, "{}", arm_graph.describe())?;
                (
                    &arm_graph.model,
                    arm_graph.rest_state(&x0),
                    format!("robot {}", u.display()),
                )
            }
            _ => bail!("give a model file, --arm MODE or --urdf FILE"),
        };
    write!(info, "{}", graph_run::describe(model, &label, &initial))?;
    let dot_path = match dot {
        Some(p) => p.to_owned(),
        None => Path::new("results").join(match (file, arm, robot_urdf) {
            (Some(f), _, _) | (None, None, Some((f, _))) => armbond::names::file_name(
                &f.file_stem()
                    .map_or("model".into(), |s| s.to_string_lossy()),
                "dot",
            ),
            (None, Some((mode, _)), _) => format!("arm_{}.dot", mode.mode()),
            _ => "model.dot".into(),
        }),
    };
    write_atomic(&dot_path, dot::to_dot(model).as_bytes())?;
    writeln!(info, "wrote {}", dot_path.display())?;

    let Some(req) = request else {
        return Ok(());
    };
    let mut sys = match &mf {
        Some(mf) => mf.system(),
        None => System::new(model),
    };
    graph_run::set_inputs(&mut sys, inputs)?;
    let domain_of =
        |b: armbond::bondgraph::graph::BondId| mf.as_ref().and_then(|mf| mf.domains[b.index()]);
    let run = graph_run::run(&mut sys, &initial, &req, &domain_of)?;
    let last = run.series.rows.last().expect("at least two samples");
    writeln!(
        info,
        "simulated {} s with {} ({} samples):",
        req.t_end,
        run.scheme,
        run.series.rows.len()
    )?;
    for (k, c) in run.series.columns.iter().enumerate() {
        if let Some(name) = c.name.strip_prefix("state.") {
            writeln!(info, "  {name:<16} {:>16.9e} {}", last[k], c.unit)?;
        }
    }
    write!(info, "{}", run.ledger)?;
    if csv_stdout {
        use std::io::Write as _;
        std::io::stdout().write_all(run.series.to_csv().as_bytes())?;
    }
    if let Some(p) = &csv_path {
        write_atomic(p, run.series.to_csv().as_bytes())?;
    }
    if let Some(p) = &rrd_path {
        armbond::harness::record::record_series(&run.series, &label, p)?;
    }
    let written: Vec<String> = out.finals().map(|p| p.display().to_string()).collect();
    out.publish()?;
    for p in written {
        writeln!(info, "wrote {p}")?;
    }
    Ok(())
}

/// The robot a command works on: any URDF (with an optional drive file),
/// or the built-in arm from its parameter file.
enum Target<'a> {
    Urdf {
        urdf: &'a Path,
        drives: Option<&'a Path>,
        trajectory: Option<&'a Path>,
        dt: Option<f64>,
        integrator: Integrator,
    },
    Arm {
        params: Option<&'a Path>,
        bondgraph_params: Option<&'a Path>,
        modes: Vec<LoadMode>,
    },
    SixDof {
        params: Option<&'a Path>,
        six_dof: Option<&'a Path>,
        modes: Vec<LoadMode>,
    },
}

impl Target<'_> {
    /// The scenarios, with a warning for each that cannot follow its
    /// motions.
    fn scenarios(&self) -> anyhow::Result<Vec<Scenario>> {
        let s = self.build()?;
        warn_implausible(&s);
        Ok(s)
    }

    /// The files this target reads, with the tolerance file, for the
    /// report's provenance.
    fn provenance(
        &self,
        tolerances: Option<&Path>,
    ) -> anyhow::Result<armbond::harness::provenance::Provenance> {
        use armbond::arm::params::{BUILTIN_PATH, BUILTIN_TOML};
        let mut p = armbond::harness::provenance::Provenance::new();
        match self {
            Target::Urdf {
                urdf,
                drives,
                trajectory,
                ..
            } => {
                p.file("urdf", urdf)?;
                if let Some(d) = drives {
                    p.file("drives", d)?;
                }
                if let Some(t) = trajectory {
                    p.file("trajectory", t)?;
                }
            }
            Target::Arm {
                params,
                bondgraph_params,
                ..
            } => {
                p.file_or_default("parameters", *params, BUILTIN_PATH, BUILTIN_TOML)?;
                if let Some(b) = bondgraph_params {
                    p.file("bond-graph parameters", b)?;
                }
            }
            Target::SixDof {
                params, six_dof, ..
            } => {
                p.file_or_default("parameters", *params, BUILTIN_PATH, BUILTIN_TOML)?;
                p.file_or_default(
                    "6-DOF parameters",
                    *six_dof,
                    six_dof::BUILTIN_PATH,
                    six_dof::BUILTIN_TOML,
                )?;
            }
        }
        p.file_or_default(
            "tolerances",
            tolerances,
            "tolerances.toml",
            armbond::harness::compare::BUILTIN_TOLERANCES,
        )?;
        Ok(p)
    }

    fn build(&self) -> anyhow::Result<Vec<Scenario>> {
        Ok(match self {
            Target::Urdf {
                urdf,
                drives,
                trajectory,
                dt,
                integrator,
            } => vec![Scenario::from_urdf_with(
                urdf,
                *drives,
                *trajectory,
                *dt,
                *integrator,
            )?],
            Target::Arm {
                params,
                bondgraph_params,
                modes,
            } => {
                let trusted = load_params(*params)?;
                let candidate = match bondgraph_params {
                    Some(p) => load_params(Some(p))?,
                    None => trusted.clone(),
                };
                modes
                    .iter()
                    .map(|&m| arm::scenario(&trusted, &candidate, m))
                    .collect::<Result<_, _>>()?
            }
            Target::SixDof {
                params,
                six_dof,
                modes,
            } => {
                let p = load_params(*params)?;
                let six = load_six_dof(*six_dof)?;
                modes
                    .iter()
                    .map(|&m| six_dof::scenario(&p, &six, m))
                    .collect::<Result<_, _>>()?
            }
        })
    }
}

/// The versions and the parameter file a command read (`params`, else the
/// working directory's `urdf/picking_arm.toml`, else the built-in copy).
fn params_provenance(
    params: Option<&Path>,
) -> anyhow::Result<armbond::harness::provenance::Provenance> {
    let mut provenance = armbond::harness::provenance::Provenance::new();
    provenance.file_or_default(
        "parameters",
        params,
        armbond::arm::params::BUILTIN_PATH,
        armbond::arm::params::BUILTIN_TOML,
    )?;
    Ok(provenance)
}

/// Publishes a run's staged files with its `run.json` (listing them) and
/// keeps its directory; returns the directory for the closing message.
fn publish_run(
    run: armbond::harness::run_dir::RunDir,
    mut out: Staging,
    provenance: &armbond::harness::provenance::Provenance,
    tolerances: Option<&armbond::harness::compare::Tolerances>,
    pass: Option<bool>,
) -> anyhow::Result<PathBuf> {
    let mut written: Vec<PathBuf> = out.finals().map(Path::to_owned).collect();
    let manifest_path = run.join("run.json");
    written.push(manifest_path.clone());
    let manifest = run.manifest(provenance, tolerances, &written, pass);
    out.write(
        &manifest_path,
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    out.publish()?;
    let dir = run.dir().to_owned();
    run.keep();
    Ok(dir)
}

/// Where `verify` writes: each `None` inside an `Option` is the run
/// directory's default; an outer `None` writes nothing of that kind.
struct VerifyOutputs<'a> {
    json: Option<&'a Path>,
    rrd_dir: Option<Option<&'a Path>>,
    log_hz: f64,
    plots_dir: Option<Option<&'a Path>>,
    run: &'a RunOut,
}

fn cmd_verify(
    target: Target<'_>,
    tolerances: Option<&Path>,
    motion: &str,
    drive: DriveArg,
    reference: bool,
    outputs: VerifyOutputs<'_>,
) -> anyhow::Result<bool> {
    use armbond::harness::compare::Tolerances;
    use armbond::harness::run_dir::RunDir;
    use armbond::harness::verify::{self, Comparison, DriveKind};
    use rayon::prelude::*;
    let log_hz = outputs.log_hz;
    let tol = match tolerances {
        Some(p) => Tolerances::load(p)?,
        None => {
            let (t, from) = Tolerances::load_default()?;
            if from.is_none() {
                note_builtin("tolerances.toml");
            }
            t
        }
    };
    if !(log_hz.is_finite() && log_hz > 0.0) {
        bail!("--log-hz must be positive, got {log_hz}");
    }
    // Fail early on an unwritable report path, before minutes of simulation.
    // `-` means standard output.
    let run = RunDir::create(outputs.run.out.as_deref(), "verify", outputs.run.force)?;
    let json_path = report_file(outputs.json, || run.join("report.json"));
    let json_stdout = json_path.is_none();
    let json = json_path.as_deref();
    let rrd_path = outputs
        .rrd_dir
        .map(|d| d.map_or_else(|| run.join("rrd"), Path::to_owned));
    let plots_path = outputs
        .plots_dir
        .map(|d| d.map_or_else(|| run.join("plots"), Path::to_owned));
    let (rrd_dir, plots_dir) = (rrd_path.as_deref(), plots_path.as_deref());
    if let Some(j) = json {
        check_output_path(j).context("--json")?;
    }
    for (flag, dir) in [("--rrd-dir", rrd_dir), ("--plots-dir", plots_dir)] {
        if let Some(d) = dir {
            check_output_path(&d.join("case")).context(flag)?;
        }
    }
    let scenarios = target.scenarios()?;
    let provenance = target.provenance(tolerances)?;
    if rrd_dir.is_some() {
        for sc in &scenarios {
            armbond::harness::record::check_rate(sc, log_hz).map_err(anyhow::Error::msg)?;
        }
    }
    let comparisons: Vec<Comparison> = if reference {
        vec![Comparison::Matched, Comparison::Reference]
    } else {
        vec![Comparison::Matched]
    };
    let mut cases: Vec<(usize, verify::Case)> = Vec::new();
    for (k, sc) in scenarios.iter().enumerate() {
        if motion != "all" && sc.motion(motion).is_none() {
            let names: Vec<&str> = sc.motions.iter().map(|m| m.0.as_str()).collect();
            bail!(
                "--motion {motion}: scenario `{}` has the motions {}",
                sc.name,
                names.join(", ")
            );
        }
        for c in verify::matrix(sc, &comparisons) {
            let drive_ok = match drive {
                DriveArg::Closed => c.drive == DriveKind::Closed,
                DriveArg::Open => c.drive == DriveKind::Open,
                DriveArg::All => true,
            };
            if drive_ok && (motion == "all" || c.motion == motion) {
                cases.push((k, c));
            }
        }
    }
    // Each case's files staged up front, so the cases write them in
    // parallel as they finish (and drop their samples), and publish together.
    // A case's name holds joint and motion names from the input files:
    // data, never a path (armbond::names).
    let mut out = Staging::new();
    let mut names = armbond::names::FileNames::new();
    let staged: Vec<(Option<PathBuf>, Option<PathBuf>)> = cases
        .iter()
        .map(|(_, case)| -> anyhow::Result<_> {
            let case = case.to_string();
            let mut at = |dir: Option<&Path>, ext: &str| {
                dir.map(|d| out.path(&d.join(names.file_name(&case, ext))))
                    .transpose()
            };
            Ok((at(rrd_dir, "rrd")?, at(plots_dir, "png")?))
        })
        .collect::<anyhow::Result<_>>()?;
    let progress = Progress::new("verify: cases", Some(cases.len() as u64));
    let results: Vec<(usize, verify::CaseResult)> = cases
        .par_iter()
        .zip(&staged)
        .map(|((k, case), (rrd, png))| -> anyhow::Result<_> {
            let mut r = verify::run_case(&scenarios[*k], case, &tol)
                .with_context(|| format!("case {case}"))?;
            armbond::harness::record::write_case_files(
                &scenarios[*k],
                &r,
                rrd.as_deref(),
                png.as_deref(),
                log_hz,
            )
            .with_context(|| format!("case {case}"))?;
            // Written: the summary needs the reports only.
            r.mujoco = Vec::new();
            r.bondgraph = Vec::new();
            progress.bar.inc(1);
            Ok((*k, r))
        })
        .collect::<anyhow::Result<_>>()?;
    drop(progress);
    let results: Vec<verify::CaseResult> = results.into_iter().map(|x| x.1).collect();
    // With `--json -` standard output carries the JSON alone; the table goes
    // to standard error.
    let say = |line: String| human(json_stdout, &line);
    say(verify::table(&results).trim_end().to_owned());
    let failed: Vec<&verify::CaseResult> = results.iter().filter(|r| !r.pass).collect();
    for r in &failed {
        for line in verify::failure_lines(r) {
            say(line);
        }
    }
    for r in &results {
        if let Some(v) = &r.limit_violation {
            say(format!("note {}: {v}", r.name));
        }
        if let Some(v) = &r.diverged {
            let h = r.horizon.map_or("none".to_owned(), |h| format!("{h} s"));
            say(format!(
                "note {}: the bond graph's open-loop replay stopped: {v} (predictability horizon {h})",
                r.name
            ));
        }
    }
    say(format!(
        "{} of {} cases pass",
        results.len() - failed.len(),
        results.len()
    ));
    if let Some(j) = json {
        let report = verify::report_json(&scenarios, &tol, &results, &provenance);
        out.write(j, serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    let pass = failed.is_empty();
    let dir = publish_run(run, out, &provenance, Some(&tol), Some(pass))?;
    if let Some(j) = json {
        say(format!("wrote {}", j.display()));
    }
    say(format!(
        "run directory {} (run.json: what made these results)",
        dir.display()
    ));
    if json_stdout {
        let report = verify::report_json(&scenarios, &tol, &results, &provenance);
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(pass)
}

fn cmd_converge(
    params: Option<&Path>,
    mode: OneMode,
    motion: OneMotion,
    integrator: Option<FixedArg>,
    dt: Option<f64>,
    levels: usize,
    rtol: f64,
) -> anyhow::Result<bool> {
    let mut p = load_params(params)?;
    if let Some(i) = integrator {
        p.simulation.integrator = match i {
            FixedArg::Rk4 => Integrator::Rk4,
            FixedArg::Euler => Integrator::Euler,
        };
    }
    let expected = match p.simulation.integrator {
        Integrator::Rk4 => 4.0,
        Integrator::Euler => 1.0,
    };
    let dt = dt.unwrap_or(if expected == 4.0 { 1.6e-3 } else { 1e-4 });
    if !(dt.is_finite() && dt > 0.0) || levels == 0 {
        bail!("--dt must be positive and --levels at least 1");
    }
    let scenario = arm::scenario(&p, &p, mode.mode())?;
    let progress = Progress::new("converge", None);
    let rows = armbond::harness::analysis::convergence(
        &scenario,
        motion.motion().name(),
        dt,
        levels,
        rtol,
    )?;
    drop(progress);
    println!(
        "MuJoCo {} against the bond graph's DOPRI5 reference (rtol {rtol:e}), {} {}, same piecewise-constant voltages:",
        p.simulation.integrator,
        mode.mode(),
        motion.motion()
    );
    println!(
        "{:>10}  {:>12} {:>8}  {:>12} {:>8}",
        "dt (s)", "max|dq| rad", "order", "max|di| A", "order"
    );
    for r in &rows {
        let o = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{v:.2}"));
        println!(
            "{:>10.3e}  {:>12.3e} {:>8}  {:>12.3e} {:>8}",
            r.dt,
            r.error_q,
            o(r.order_q),
            r.error_i,
            o(r.order_i)
        );
    }
    // The median over every halving, of q and i, so one level touched by
    // round-off (errors near 1e-12 rad after 60 000 steps) does not decide.
    let mut orders: Vec<f64> = rows
        .iter()
        .flat_map(|r| [r.order_q, r.order_i])
        .flatten()
        .collect();
    orders.sort_by(f64::total_cmp);
    let median = orders.get(orders.len() / 2).copied().unwrap_or(f64::NAN);
    let ok = (median - expected).abs() <= 0.5;
    println!(
        "median observed order {median:.2}; {} expects {expected}: {}",
        p.simulation.integrator,
        if ok { "agrees" } else { "DISAGREES" }
    );
    Ok(ok)
}

fn cmd_inverse(
    target: Target<'_>,
    motion: Option<&str>,
    out: Option<&Path>,
    every: usize,
) -> anyhow::Result<bool> {
    use armbond::harness::analysis;
    if every == 0 {
        bail!("--every must be at least 1");
    }
    let default_motion = match target {
        Target::Urdf { .. } => "all_joints",
        Target::Arm { .. } => "both",
        Target::SixDof { .. } => "all",
    };
    let scenario = target
        .scenarios()?
        .into_iter()
        .next()
        .context("no scenario")?;
    let motion = motion.unwrap_or(default_motion);
    let path = out.map(Path::to_owned).unwrap_or_else(|| {
        Path::new("results").join(armbond::names::file_name(
            &format!("inverse_{}_{motion}", scenario.name),
            "csv",
        ))
    });
    check_output_path(&path)?;
    let rows = analysis::inverse_dynamics(&scenario, motion, every)?;
    let joints = scenario.trusted.joint_names();
    write_atomic(&path, analysis::inverse_csv(&rows, &joints).as_bytes())?;
    let rel = analysis::inverse_max_relative(&rows);
    println!(
        "wrote {} ({} rows); max |tau_bondgraph - tau_mujoco| = {rel:.3e} of the largest torque",
        path.display(),
        rows.len()
    );
    Ok(rel <= 1e-9)
}

fn cmd_paper(
    params: Option<&Path>,
    paths: [Option<&Path>; 3],
    delta: f64,
    run_out: &RunOut,
) -> anyhow::Result<()> {
    use armbond::harness::paper_report as pr;
    let p = load_params(params)?;
    let run =
        armbond::harness::run_dir::RunDir::create(run_out.out.as_deref(), "paper", run_out.force)?;
    // `-` sends a text report to standard output (and the summary to
    // standard error).
    let markdown = report_file(paths[0], || run.join("paper.md"));
    let json = report_file(paths[1], || run.join("paper.json"));
    let figure = paths[2].map_or_else(|| run.join("figure6.png"), Path::to_owned);
    for path in markdown.iter().chain(&json).chain([&figure]) {
        check_output_path(path)?;
    }
    let (md_stdout, json_stdout) = (markdown.is_none(), json.is_none());
    let progress = Progress::new("paper", None);
    let report = pr::Report::compute(&p, delta, &figure)?;
    drop(progress);
    let mut out = Staging::new();
    report.figure6_at(&out.path(&figure)?)?;
    let provenance = params_provenance(params)?;
    let md = report.markdown(&provenance);
    let js = serde_json::to_string_pretty(&report.json(&provenance))?;
    if let Some(path) = &markdown {
        out.write(path, md.as_bytes())?;
    }
    if let Some(path) = &json {
        out.write(path, js.as_bytes())?;
    }
    let written: Vec<String> = out.finals().map(|p| p.display().to_string()).collect();
    let dir = publish_run(run, out, &provenance, None, None)?;
    let summary = format!(
        "{}wrote {}; run directory {}",
        report.summary(),
        written.join(", "),
        dir.display()
    );
    if md_stdout || json_stdout {
        eprintln!("{summary}");
        if md_stdout {
            print!("{md}");
        }
        if json_stdout {
            println!("{js}");
        }
    } else {
        println!("{summary}");
    }
    Ok(())
}

fn cmd_identify(params: Option<&Path>, test: OneMode, out: &Path) -> anyhow::Result<()> {
    use armbond::harness::compare::Tolerances;
    use armbond::harness::identify;
    use armbond::harness::verify::{self, Case, Comparison, DriveKind};
    check_output_path(out)?;
    let text = match params {
        Some(p) => armbond::input::read_limited(p, armbond::input::MAX_TOML_BYTES)
            .with_context(|| format!("reading {}", p.display()))?,
        None => armbond::arm::params::BUILTIN_TOML.to_owned(),
    };
    let p = load_params(params)?;
    let t = LoadMode::ALL
        .iter()
        .position(|m| *m == test.mode())
        .expect("a mode");
    let fit_modes: Vec<usize> = (0..3).filter(|m| *m != t).collect();
    let progress = Progress::new("identify", None);
    let id = identify::identify(&p, [fit_modes[0], fit_modes[1]])?;
    drop(progress);
    println!(
        "fitted on {} modes, tested on {}:",
        id.fitted_on.join(" and "),
        id.tested_on
    );
    let (lo, hi) = id.range;
    println!(
        "  joint V  viscous friction b5 = {:.5} N m s/rad (range over the measurement groups {:.5} .. {:.5})",
        id.fit.b5, lo.b5, hi.b5
    );
    println!(
        "  joint V  stroke start        = {:.2} deg (range {:.2} .. {:.2}; the default assumes -90)",
        id.fit.start5.to_degrees(),
        lo.start5.to_degrees(),
        hi.start5.to_degrees()
    );
    println!(
        "  joint VI viscous friction b6 = {:.5} N m s/rad (range {:.5} .. {:.5})",
        id.fit.b6, lo.b6, hi.b6
    );
    for (mode, joint, meas, model) in &id.residuals {
        println!("  fit  {mode:<8} joint {joint:<2}: measured Pea {meas:.4} W, model {model:.4} W");
    }
    for (joint, meas, pred, err, paper_err) in &id.held_out {
        println!(
            "  test {:<8} joint {joint:<2}: measured Pea {meas:.4} W, predicted {pred:.4} W, error {err:+.3} % (the paper's model: {paper_err} %)",
            id.tested_on
        );
    }
    let new_text = identify::write_into(&text, &id.fit, &id.fitted_on)
        .context("the parameter file lacks [joint5]/[joint6] damping or start lines")?;
    let fitted = ArmParams::from_toml_str(&new_text, out)?;
    write_atomic(out, new_text.as_bytes())?;
    println!("wrote {}", out.display());
    let case = Case {
        model: test.mode().name().to_owned(),
        motion: Motion::Both.name().to_owned(),
        drive: DriveKind::Closed,
        comparison: Comparison::Matched,
    };
    let scenario = arm::scenario(&fitted, &fitted, test.mode())?;
    let r = verify::run_case(&scenario, &case, &Tolerances::builtin())?;
    println!(
        "verify with the fitted friction in both engines ({case}): {}",
        if r.pass { "pass" } else { "FAIL" }
    );
    if !r.pass {
        bail!(
            "verification with the fitted parameters failed: {:?}",
            r.failures()
        );
    }
    Ok(())
}

fn cmd_bench(
    urdfs: &[PathBuf],
    chains: &[usize],
    chain_dt: f64,
    quick: bool,
    json: &Path,
    png: &Path,
) -> anyhow::Result<()> {
    use armbond::harness::bench;
    if let Some(&n) = chains.iter().find(|&&n| !(1..=64).contains(&n)) {
        bail!("--chains: chain lengths must be from 1 to 64, got {n}");
    }
    if chains.len() == 1 {
        bail!("--chains: give at least two lengths to fit an exponent");
    }
    if !(chain_dt.is_finite() && chain_dt > 0.0 && chain_dt <= 0.01) {
        bail!("--chain-dt must be positive and at most 0.01 s, got {chain_dt}");
    }
    check_output_path(json)?;
    check_output_path(png)?;
    let p = ArmParams::builtin();
    let six = six_dof::SixDofParams::builtin();
    let (subjects, arm) = bench::standard_subjects(&p, &six, urdfs)?;
    let budget = if quick {
        bench::Budget::QUICK
    } else {
        bench::Budget::DEFAULT
    };
    let mut report = bench::run(
        &subjects,
        Some((&arm, "both")),
        chains,
        chain_dt,
        budget,
        |what| eprintln!("timing {what}"),
    )?;
    eprintln!("timing verify and sweep");
    let verify = bench::time_verify(
        &bench::verify_scenarios(&p, quick)?,
        &armbond::harness::compare::Tolerances::builtin(),
    )?;
    let sweep = bench::time_sweep(&p, if quick { 2 } else { 8 })?;
    print!("{}", bench::table(&report));
    print!("{}", bench::parallel_table(&verify, &sweep));
    report.verify = Some(verify);
    report.sweep = Some(sweep);
    let mut out = Staging::new();
    out.write(json, serde_json::to_string_pretty(&report)?.as_bytes())?;
    if !report.scaling.is_empty() {
        let rows: Vec<(usize, f64, f64)> = report
            .scaling
            .iter()
            .map(|r| (r.n, r.mujoco_us, r.bondgraph_us))
            .collect();
        armbond::harness::plot::scaling_plot(
            &out.path(png)?,
            "Serial chains: RK4 step of MuJoCo 2.2 and of the bond graph",
            &rows,
            (report.exponents.mujoco, report.exponents.bondgraph),
        )?;
    }
    let written: Vec<PathBuf> = out.finals().map(Path::to_owned).collect();
    out.publish()?;
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn cmd_sweep(
    params: Option<&Path>,
    points: usize,
    csv: Option<&Path>,
    png: Option<&Path>,
    run_out: &RunOut,
) -> anyhow::Result<()> {
    use armbond::harness::sweep;
    use rayon::prelude::*;
    let most = armbond::harness::budget::sweep_points();
    if !(2..=most).contains(&points) {
        bail!(
            "--points must be from 2 to {most} (each point is a 12 s run; {}), got {points}",
            armbond::harness::budget::how_to_raise()
        );
    }
    let p = load_params(params)?;
    let run =
        armbond::harness::run_dir::RunDir::create(run_out.out.as_deref(), "sweep", run_out.force)?;
    let csv = report_file(csv, || run.join("sweep.csv"));
    let csv_stdout = csv.is_none();
    let png = png.map_or_else(|| run.join("sweep.png"), Path::to_owned);
    for path in csv.iter().chain([&png]) {
        check_output_path(path)?;
    }
    let axes = sweep::axes();
    let jobs: Vec<(usize, f64)> = axes
        .iter()
        .enumerate()
        .flat_map(|(k, a)| {
            (0..points).map(move |i| (k, a.from + (a.to - a.from) * i as f64 / (points - 1) as f64))
        })
        .collect();
    let progress = Progress::new("sweep: points", Some(jobs.len() as u64));
    let out: Vec<sweep::Point> = jobs
        .par_iter()
        .map(|&(k, v)| {
            let r =
                sweep::point(&p, &axes[k], v).with_context(|| format!("{} = {v}", axes[k].name));
            progress.bar.inc(1);
            r
        })
        .collect::<anyhow::Result<_>>()?;
    drop(progress);
    // With `--csv -` the CSV alone goes to standard output, the table to
    // standard error.
    let say = |line: String| human(csv_stdout, &line);
    say(format!(
        "{:<38} {:>9} {:>10} {:>10} {:>10} {:>9} {:>9} {:>8} {:>8}",
        "parameter", "value", "E5 (J)", "E6 (J)", "E (J)", "T5max", "T6max", "i5max", "i6max"
    ));
    for q in &out {
        say(format!(
            "{:<38} {:>9.4} {:>10.4} {:>10.4} {:>10.4} {:>9.4} {:>9.4} {:>8.4} {:>8.4}",
            q.parameter,
            q.value,
            q.energy[0],
            q.energy[1],
            q.energy[0] + q.energy[1],
            q.peak_torque[0],
            q.peak_torque[1],
            q.peak_current[0],
            q.peak_current[1]
        ));
    }
    let mut files = Staging::new();
    match &csv {
        Some(path) => files.write(path, sweep::to_csv(&out).as_bytes())?,
        None => print!("{}", sweep::to_csv(&out)),
    }
    sweep::plot(&files.path(&png)?, &out)?;
    let provenance = params_provenance(params)?;
    let written: Vec<String> = files.finals().map(|p| p.display().to_string()).collect();
    let dir = publish_run(run, files, &provenance, None, None)?;
    say(format!(
        "wrote {}; run directory {}",
        written.join(" and "),
        dir.display()
    ));
    Ok(())
}

/// A text report's file: the path given, else `default`; `None` for `-`,
/// which sends the report to standard output (and the human text to
/// standard error, see [`human`]).
fn report_file(given: Option<&Path>, default: impl FnOnce() -> PathBuf) -> Option<PathBuf> {
    (!is_stdout(given)).then(|| given.map_or_else(default, Path::to_owned))
}

/// Whether an output path is `-`, standard output.
fn is_stdout(given: Option<&Path>) -> bool {
    given == Some(Path::new("-"))
}

/// Prints a line of the human text: to standard error when standard output
/// carries a report (`-`), else to standard output.
fn human(report_on_stdout: bool, line: &str) {
    if report_on_stdout {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
}

/// Fails early when an output file cannot be written where asked: the path
/// is a directory, or an ancestor that exists is not a directory.
fn check_output_path(path: &Path) -> anyhow::Result<()> {
    if path.starts_with("-") {
        bail!(
            "`{}`: `-` (standard output) is taken only for text reports (verify --json, paper --markdown and --json, sweep --csv, graph --csv); give a file name here",
            path.display()
        );
    }
    if path.is_dir() {
        bail!("{} is a directory, not a file", path.display());
    }
    let mut ancestor = path.parent();
    while let Some(a) = ancestor.filter(|a| !a.as_os_str().is_empty()) {
        if a.exists() {
            if !a.is_dir() {
                bail!(
                    "cannot write {}: {} is not a directory",
                    path.display(),
                    a.display()
                );
            }
            break;
        }
        ancestor = a.parent();
    }
    Ok(())
}

/// A progress bar on standard error, hidden when that is not a terminal:
/// `len` units when the count is known (cases, points), else a spinner;
/// its message counts the engine runs, the simulated seconds and the rate
/// against the wall clock, fed by the harness's progress sink while the
/// bar lives.
struct Progress {
    bar: ProgressBar,
}

/// The sink behind a [`Progress`]: runs and simulated seconds so far.
struct BarSink {
    bar: ProgressBar,
    done: std::sync::Mutex<(u64, f64)>,
    start: std::time::Instant,
}

impl BarSink {
    fn show(&self, runs: u64, simulated: f64) {
        let wall = self.start.elapsed().as_secs_f64().max(1e-9);
        self.bar.set_message(format!(
            "{runs} runs, {simulated:.0} s simulated, {:.0}x real time",
            simulated / wall
        ));
    }
}

impl armbond::harness::progress::Sink for BarSink {
    fn advance(&self, simulated: f64) {
        if let Ok(mut d) = self.done.lock() {
            d.1 += simulated;
            self.show(d.0, d.1);
        }
    }
    fn run_done(&self) {
        if let Ok(mut d) = self.done.lock() {
            d.0 += 1;
            self.show(d.0, d.1);
        }
    }
}

impl Progress {
    fn new(what: &str, len: Option<u64>) -> Progress {
        let bar = match len {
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
        armbond::harness::progress::set_sink(Some(std::sync::Arc::new(BarSink {
            bar: bar.clone(),
            done: std::sync::Mutex::new((0, 0.0)),
            start: std::time::Instant::now(),
        })));
        Progress { bar }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        armbond::harness::progress::set_sink(None);
        self.bar.finish_and_clear();
    }
}

/// Prints a line above a progress bar, or plainly when the bar is hidden
/// (output not a terminal), so logs and pipes see it too.
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        println!("{line}");
    } else {
        bar.println(line);
    }
}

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

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let ok = ExitCode::SUCCESS;
    armbond::harness::budget::set_scale(cli.budget_scale).map_err(anyhow::Error::msg)?;
    Ok(match cli.command {
        Command::Urdf {
            params,
            six_dof,
            out_dir,
        } => cmd_urdf(params.as_deref(), six_dof.as_deref(), &out_dir).map(|()| ok)?,
        Command::Mjcf {
            params,
            urdf,
            drives,
            dt,
            urdf_dir,
            out_dir,
        } => cmd_mjcf(
            params.as_deref(),
            urdf.as_deref(),
            drives.as_deref(),
            dt,
            &urdf_dir,
            &out_dir,
        )
        .map(|()| ok)?,
        Command::Simulate {
            engine,
            mode,
            motion,
            params,
            mjcf,
            out_dir,
            log_every,
            run,
        } => cmd_simulate(
            engine,
            mode,
            motion,
            params.as_deref(),
            mjcf.as_deref(),
            out_dir.as_deref(),
            log_every,
            &run,
        )
        .map(|()| ok)?,
        Command::Verify {
            urdf,
            drives,
            trajectory,
            dt,
            integrator,
            six_dof,
            params,
            bondgraph_params,
            tolerances,
            mode,
            motion,
            drive,
            reference,
            json,
            rrd_dir,
            no_rrd,
            log_hz,
            plots_dir,
            no_plots,
            run,
        } => {
            let target = match (urdf.as_deref(), six_dof.as_deref()) {
                (Some(u), _) => Target::Urdf {
                    urdf: u,
                    drives: drives.as_deref(),
                    trajectory: trajectory.as_deref(),
                    dt,
                    integrator: integrator.integrator(),
                },
                (None, Some(f)) => Target::SixDof {
                    params: params.as_deref(),
                    six_dof: (f != "default").then(|| Path::new(f)),
                    modes: mode.modes(),
                },
                (None, None) => Target::Arm {
                    params: params.as_deref(),
                    bondgraph_params: bondgraph_params.as_deref(),
                    modes: mode.modes(),
                },
            };
            let pass = cmd_verify(
                target,
                tolerances.as_deref(),
                &motion,
                drive,
                reference,
                VerifyOutputs {
                    json: json.as_deref(),
                    rrd_dir: (!no_rrd).then_some(rrd_dir.as_deref()),
                    log_hz,
                    plots_dir: (!no_plots).then_some(plots_dir.as_deref()),
                    run: &run,
                },
            )?;
            if pass { ok } else { ExitCode::from(1) }
        }
        Command::Sweep {
            params,
            points,
            csv,
            png,
            run,
        } => cmd_sweep(
            params.as_deref(),
            points,
            csv.as_deref(),
            png.as_deref(),
            &run,
        )
        .map(|()| ok)?,
        Command::Bench {
            urdf,
            chains,
            chain_dt,
            quick,
            json,
            png,
        } => cmd_bench(&urdf, &chains, chain_dt, quick, &json, &png).map(|()| ok)?,
        Command::Identify { params, test, out } => {
            cmd_identify(params.as_deref(), test, &out).map(|()| ok)?
        }
        Command::Paper {
            params,
            markdown,
            json,
            figure,
            sensitivity,
            run,
        } => cmd_paper(
            params.as_deref(),
            [markdown.as_deref(), json.as_deref(), figure.as_deref()],
            sensitivity,
            &run,
        )
        .map(|()| ok)?,
        Command::Converge {
            params,
            mode,
            motion,
            integrator,
            dt,
            levels,
            rtol,
        } => {
            if cmd_converge(
                params.as_deref(),
                mode,
                motion,
                integrator,
                dt,
                levels,
                rtol,
            )? {
                ok
            } else {
                ExitCode::from(1)
            }
        }
        Command::Inverse {
            urdf,
            drives,
            params,
            mode,
            motion,
            out,
            every,
        } => {
            let target = match urdf.as_deref() {
                Some(u) => Target::Urdf {
                    urdf: u,
                    drives: drives.as_deref(),
                    trajectory: None,
                    dt: None,
                    integrator: Integrator::Rk4,
                },
                None => Target::Arm {
                    params: params.as_deref(),
                    bondgraph_params: None,
                    modes: vec![mode.mode()],
                },
            };
            if cmd_inverse(target, motion.as_deref(), out.as_deref(), every)? {
                ok
            } else {
                ExitCode::from(1)
            }
        }
        Command::Graph {
            file,
            arm,
            urdf,
            drives,
            params,
            dot,
            simulate,
            integrator,
            dt,
            rtol,
            max_steps,
            inputs,
            samples,
            csv,
            rrd,
        } => cmd_graph(
            file.as_deref(),
            arm.map(|m| (m, params.as_deref())),
            urdf.as_deref().map(|u| (u, drives.as_deref())),
            dot.as_deref(),
            simulate.map(|t_end| graph_run::Request {
                t_end,
                samples,
                stepping: match integrator {
                    IntegratorArg::Rk4 => graph_run::Stepping::Fixed {
                        kind: Integrator::Rk4,
                        dt,
                    },
                    IntegratorArg::Euler => graph_run::Stepping::Fixed {
                        kind: Integrator::Euler,
                        dt,
                    },
                    IntegratorArg::Dopri5 => graph_run::Stepping::Adaptive { rtol },
                },
                max_steps,
            }),
            &inputs,
            GraphOutputs {
                csv: csv.as_deref(),
                rrd: rrd.as_deref(),
            },
        )
        .map(|()| ok)?,
    })
}

/// The error and its causes on one line, `a: b: c`, leaving out a cause
/// whose text the message before it already ends with (library errors name
/// their operating-system cause in their own text and also return it as
/// their source, so `{:#}` would print it twice).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if text.is_empty() {
            text = c;
        } else if !text.ends_with(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

fn main() -> ExitCode {
    restore_sigpipe();
    // On SIGINT or SIGTERM: remove the outputs still being written (every
    // output goes to a temporary first), keep the finished ones, exit 130.
    let _ = ctrlc::set_handler(|| {
        armbond::output::remove_pending();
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
        unsafe { _exit(130) }
    });
    use clap::{CommandFactory as _, FromArgMatches as _};
    // Leaked once: clap takes a static string here.
    let version: &'static str = long_version().leak();
    let matches = Cli::command().long_version(version).get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    VERBOSITY.store(
        if cli.quiet {
            0
        } else if cli.verbose {
            2
        } else {
            1
        },
        std::sync::atomic::Ordering::Relaxed,
    );
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::from(2)
        }
    }
}

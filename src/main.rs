//! The `armbond` command line: the only place that uses `anyhow`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self, mjcf, urdf};
use armbond::harness::controller::VoltageController;
use armbond::harness::engine::{self, Engine as _};
use armbond::harness::mujoco_engine::MujocoEngine;
use armbond::harness::trajectory::{Motion, Trajectory};
use armbond::mujoco::Model;
use armbond::output::write_atomic;

/// Verification harness for bond-graph models of manipulator joints against MuJoCo 2.2.
#[derive(Parser)]
#[command(name = "armbond", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate the arm's URDF for each load mode from the parameter file.
    Urdf {
        /// Parameter file (default: the built-in arm, urdf/picking_arm.toml).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Directory to write `<name>_<mode>.urdf` into.
        #[arg(long, default_value = "urdf")]
        out_dir: PathBuf,
    },
    /// Convert URDF to MJCF, adding DC-motor actuators, armature and options.
    Mjcf {
        /// Parameter file for the motors and simulation options (default: built-in).
        #[arg(long)]
        params: Option<PathBuf>,
        /// One URDF to convert (default: `<urdf-dir>/<name>_<mode>.urdf` for every mode).
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Where the per-mode URDFs are read from when `--urdf` is not given.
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
        /// Parameter file (default: built-in).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Simulate this MJCF instead of the one made from the parameters
        /// (needs `--mode` other than `all`; the mode picks the trajectory only).
        #[arg(long)]
        mjcf: Option<PathBuf>,
        /// Directory for `sim_<engine>_<mode>_<motion>.csv`.
        #[arg(long, default_value = "results")]
        out_dir: PathBuf,
        /// Log every N-th time step (1 logs every step).
        #[arg(long, default_value_t = 10)]
        log_every: usize,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum EngineArg {
    /// MuJoCo 2.2.2 with DC-motor user dynamics.
    Mujoco,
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

fn load_params(path: Option<&Path>) -> anyhow::Result<ArmParams> {
    let params = match path {
        Some(p) => ArmParams::load(p)?,
        None => ArmParams::builtin(),
    };
    for w in &params.warnings {
        eprintln!("warning: {w}");
    }
    Ok(params)
}

fn cmd_urdf(params: Option<&Path>, out_dir: &Path) -> anyhow::Result<()> {
    let params = load_params(params)?;
    for mode in LoadMode::ALL {
        let path = out_dir.join(urdf::file_name(&params, mode));
        let text = urdf::generate(&params, mode);
        // Parse back with urdf-rs before writing: never write a URDF we cannot read.
        urdf_rs::read_from_string(&text)
            .with_context(|| format!("generated URDF for mode {mode} does not parse"))?;
        write_atomic(&path, text.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn cmd_mjcf(
    params: Option<&Path>,
    urdf_file: Option<&Path>,
    urdf_dir: &Path,
    out_dir: &Path,
) -> anyhow::Result<()> {
    let params = load_params(params)?;
    let inputs: Vec<PathBuf> = match urdf_file {
        Some(f) => vec![f.to_owned()],
        None => LoadMode::ALL
            .iter()
            .map(|m| urdf_dir.join(urdf::file_name(&params, *m)))
            .collect(),
    };
    for input in inputs {
        let stem = input
            .file_stem()
            .with_context(|| format!("{} names no file", input.display()))?
            .to_string_lossy()
            .into_owned();
        let options = mjcf::MjcfOptions::for_arm(&params, &stem);
        let xml = mjcf::convert_file(&input, &options)?;
        // Load it in MuJoCo before writing: never write an MJCF MuJoCo rejects.
        Model::from_xml_str(&xml, &format!("{stem}.xml")).with_context(|| {
            format!("MuJoCo rejects the MJCF converted from {}", input.display())
        })?;
        let path = out_dir.join(format!("{stem}.xml"));
        write_atomic(&path, xml.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn cmd_simulate(
    _engine: EngineArg,
    mode: ModeArg,
    motion: MotionArg,
    params: Option<&Path>,
    mjcf_file: Option<&Path>,
    out_dir: &Path,
    log_every: usize,
) -> anyhow::Result<()> {
    let params = load_params(params)?;
    if log_every == 0 {
        bail!("--log-every must be at least 1");
    }
    if mjcf_file.is_some() && matches!(mode, ModeArg::All) {
        bail!("--mjcf simulates one model: give --mode idle, unload or harvest too");
    }
    let controller = VoltageController::from_params(&params);
    let cases: Vec<(LoadMode, Motion)> = mode
        .modes()
        .into_iter()
        .flat_map(|m| motion.motions().into_iter().map(move |mo| (m, mo)))
        .collect();
    let steps = (params.motion.duration / params.simulation.timestep).round() as u64 + 1;
    let bar = ProgressBar::new(steps * cases.len() as u64).with_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {percent:>3}% {eta}")
            .expect("valid template"),
    );
    for (mode, motion) in cases {
        let model = match mjcf_file {
            Some(f) => Model::from_file(f)?,
            None => {
                let xml = arm::mjcf_for_mode(&params, mode)?;
                Model::from_xml_str(&xml, &arm::mjcf_file_name(&params, mode))?
            }
        };
        let mut eng = MujocoEngine::new(&model)?;
        let traj = Trajectory::paper(&params, motion);
        bar.set_message(format!("{} {mode} {motion}", eng.name()));
        let base = bar.position();
        let samples = engine::run(&mut eng, &traj, &controller, log_every, |k| {
            if k % 256 == 0 {
                bar.set_position(base + k);
            }
        })
        .with_context(|| format!("simulating mode {mode}, motion {motion}"))?;
        bar.set_position(base + steps);
        let path = out_dir.join(format!("sim_{}_{mode}_{motion}.csv", eng.name()));
        write_atomic(&path, engine::to_csv(&samples).as_bytes())?;
        let last = samples.last().expect("a run logs at least one sample");
        say(
            &bar,
            format!(
                "wrote {} ({} rows; final q = {:.2}, {:.2} deg; E = {:.3} J)",
                path.display(),
                samples.len(),
                last.q[0].to_degrees(),
                last.q[1].to_degrees(),
                last.e
            ),
        );
    }
    bar.finish_and_clear();
    Ok(())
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

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Urdf { params, out_dir } => cmd_urdf(params.as_deref(), &out_dir),
        Command::Mjcf {
            params,
            urdf,
            urdf_dir,
            out_dir,
        } => cmd_mjcf(params.as_deref(), urdf.as_deref(), &urdf_dir, &out_dir),
        Command::Simulate {
            engine,
            mode,
            motion,
            params,
            mjcf,
            out_dir,
            log_every,
        } => cmd_simulate(
            engine,
            mode,
            motion,
            params.as_deref(),
            mjcf.as_deref(),
            &out_dir,
            log_every,
        ),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

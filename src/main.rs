//! The `armbond` command line: the only place that uses `anyhow`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use armbond::arm::bondgraph::ArmGraph;
use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self, mjcf, urdf};
use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use armbond::harness::controller::VoltageController;
use armbond::harness::engine;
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
    /// Show a bond-graph model file: elements, bonds, causality, states; write
    /// Graphviz DOT; optionally simulate it and print its energy ledger.
    Graph {
        /// The model file (TOML).
        file: PathBuf,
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
        /// Input values, `name=value`, repeatable.
        #[arg(long = "input", value_parser = parse_input)]
        inputs: Vec<(String, f64)>,
    },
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
    engine_arg: EngineArg,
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
    for (case, (mode, motion)) in cases.into_iter().enumerate() {
        let base = case as u64 * steps;
        let traj = Trajectory::paper(&params, motion);
        let progress = |base: u64| {
            let bar = bar.clone();
            move |k: u64| {
                if k.is_multiple_of(256) {
                    bar.set_position(base + k);
                }
            }
        };
        let (name, samples, ledger) = match engine_arg {
            EngineArg::Mujoco => {
                let model = match mjcf_file {
                    Some(f) => Model::from_file(f)?,
                    None => {
                        let xml = arm::mjcf_for_mode(&params, mode)?;
                        Model::from_xml_str(&xml, &arm::mjcf_file_name(&params, mode))?
                    }
                };
                let mut eng = MujocoEngine::new(&model)?;
                bar.set_message(format!("mujoco {mode} {motion}"));
                let samples = engine::run(&mut eng, &traj, &controller, log_every, progress(base))
                    .with_context(|| format!("simulating mode {mode}, motion {motion}"))?;
                ("mujoco", samples, None)
            }
            EngineArg::Bondgraph => {
                if mjcf_file.is_some() {
                    bail!("--mjcf applies to --engine mujoco only");
                }
                let arm_graph = ArmGraph::for_mode(&params, mode)?;
                let mut eng = BondGraphEngine::new(
                    &arm_graph,
                    Scheme::Fixed(params.simulation.integrator),
                    params.simulation.timestep,
                )?;
                bar.set_message(format!("bondgraph {mode} {motion}"));
                let samples = engine::run(&mut eng, &traj, &controller, log_every, progress(base))
                    .with_context(|| format!("simulating mode {mode}, motion {motion}"))?;
                let ledger = eng.ledger()?;
                ("bondgraph", samples, Some(ledger))
            }
        };
        bar.set_position(base + steps);
        let path = out_dir.join(format!("sim_{name}_{mode}_{motion}.csv"));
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
        if let Some(ledger) = ledger {
            say(
                &bar,
                armbond::arm::bondgraph::summarize(&ledger).to_string(),
            );
        }
    }
    bar.finish_and_clear();
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn cmd_graph(
    file: &Path,
    dot: Option<&Path>,
    simulate: Option<f64>,
    integrator: IntegratorArg,
    dt: f64,
    rtol: f64,
    inputs: &[(String, f64)],
) -> anyhow::Result<()> {
    use armbond::bondgraph::integrate::{Dopri5, Integrator, Rk4, SemiImplicitEuler};
    use armbond::bondgraph::{causality::End, dot, file as model_file, simulate as bgsim};
    let mf = model_file::load(file)?;
    let model = &mf.model;
    let g = model.graph();
    println!("model {}", file.display());
    println!("elements ({}):", g.elements().len());
    for el in g.elements() {
        println!("  {:<4} {}", el.kind.short(), el.name);
    }
    println!(
        "bonds ({}), half-arrow from -> to, [effort set by]:",
        g.bonds().len()
    );
    for (b, c) in g.bonds().iter().zip(&model.causality().effort_by) {
        let name =
            |p: armbond::bondgraph::graph::Port| g.elements()[p.element.index()].name.clone();
        let setter = match c {
            End::From => name(b.from),
            End::To => name(b.to),
        };
        println!(
            "  {:<8} {} -> {}   [effort by {setter}]",
            b.name,
            name(b.from),
            name(b.to)
        );
    }
    let names = |ids: &[armbond::bondgraph::ElementId]| -> String {
        if ids.is_empty() {
            "none".into()
        } else {
            ids.iter()
                .map(|e| g.elements()[e.index()].name.clone())
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    println!(
        "derivative causality: {}",
        names(&model.causality().derivative)
    );
    if model.algebraic_loops().is_empty() {
        println!("algebraic loops: none");
    }
    for l in model.algebraic_loops() {
        println!("{l}");
    }
    println!(
        "state vector ({}), {} implicit unknown(s) per evaluation:",
        model.n_states(),
        model.n_unknowns()
    );
    for (k, st) in model.states().iter().enumerate() {
        println!(
            "  x[{k}] {:<16} {:?}  initial {}",
            st.name, st.kind, mf.initial[k]
        );
    }
    let dot_path = match dot {
        Some(p) => p.to_owned(),
        None => Path::new("results").join(format!(
            "{}.dot",
            file.file_stem()
                .map_or("model".into(), |s| s.to_string_lossy())
        )),
    };
    write_atomic(&dot_path, dot::to_dot(model).as_bytes())?;
    println!("wrote {}", dot_path.display());

    let Some(t_end) = simulate else {
        return Ok(());
    };
    if !(t_end.is_finite() && t_end > 0.0) {
        bail!("--simulate needs a positive duration, got {t_end}");
    }
    let mut u = vec![0.0; model.n_inputs()];
    for (name, v) in inputs {
        let id = g.input_id(name).with_context(|| {
            format!(
                "the model has no input `{name}` (inputs: {})",
                g.inputs().join(", ")
            )
        })?;
        u[id.index()] = *v;
    }
    let mut integ: Box<dyn Integrator> = match integrator {
        IntegratorArg::Rk4 => Box::new(Rk4::new(dt)?),
        IntegratorArg::Euler => Box::new(SemiImplicitEuler::new(dt)?),
        IntegratorArg::Dopri5 => Box::new(Dopri5::new(rtol, rtol * 1e-3)?),
    };
    let mut sys = bgsim::System::new(model);
    sys.set_inputs(&u);
    let out = bgsim::sample(&mut sys, integ.as_mut(), 0.0, &mf.initial, &[0.0, t_end])?;
    println!("simulated {t_end} s with {}:", integ.name());
    for (k, st) in model.states().iter().enumerate() {
        println!("  {:<16} {:>16.9e}", st.name, out[1][k]);
    }
    print!("{}", sys.ledger(0.0, &out[0], t_end, &out[1])?);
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
        Command::Graph {
            file,
            dot,
            simulate,
            integrator,
            dt,
            rtol,
            inputs,
        } => cmd_graph(
            &file,
            dot.as_deref(),
            simulate,
            integrator,
            dt,
            rtol,
            &inputs,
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

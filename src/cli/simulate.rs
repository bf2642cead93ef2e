//! `armbond simulate`: the paper's constant-speed motions on one engine,
//! one CSV per case, published together into the run directory.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use clap::ValueEnum;

use super::Outcome;
use super::common::{ModeArg, RunOut, check_output_path, params, publish_run};
use crate::arm::motions::Motion;
use crate::arm::params::LoadMode;
use crate::harness::bondgraph_engine::Scheme;
use crate::harness::engine;
use crate::harness::mujoco_engine::MujocoEngine;
use crate::mujoco::Model;
use crate::output::Staging;
use crate::run::RunContext;

/// The engine that simulates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum EngineArg {
    /// MuJoCo 2.2.2 with DC-motor user dynamics.
    Mujoco,
    /// The bond graph of the arm, with MuJoCo's integrator and step.
    Bondgraph,
}

/// One motion or all three.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MotionArg {
    /// Joint V alone.
    V,
    /// Joint VI alone.
    Vi,
    /// Both joints.
    Both,
    /// All three.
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

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which engine simulates.
    #[arg(long, value_enum, default_value_t = EngineArg::Mujoco)]
    pub engine: EngineArg,
    /// Load mode.
    #[arg(long, value_enum, default_value_t = ModeArg::All)]
    pub mode: ModeArg,
    /// Which joints move.
    #[arg(long, value_enum, default_value_t = MotionArg::All)]
    pub motion: MotionArg,
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Simulate this MJCF instead of the one made from the parameters
    /// (needs `--mode` other than `all`; the mode picks the trajectory only).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// Directory for `sim_<engine>_<mode>_<motion>.csv` (default: the run directory).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Log every N-th time step (1 logs every step).
    #[arg(long, default_value_t = 10)]
    pub log_every: usize,
    /// The MuJoCo version: 2.2 (2.2.2, Debian's, the default) or 4.1
    /// (4.1.0, PyPI's mujoco-core).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1", value_parser = super::common::parse_mujoco_version)]
    pub mujoco: crate::mujoco::Version,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub run: RunOut,
}

/// The validated options.
#[derive(Debug)]
pub struct Options {
    /// The engine.
    pub engine: EngineArg,
    /// The cases, mode by motion.
    pub cases: Vec<(LoadMode, Motion)>,
    /// The parameter file.
    pub params: Option<PathBuf>,
    /// An MJCF to simulate instead.
    pub mjcf: Option<PathBuf>,
    /// Where the CSVs go (default: the run directory).
    pub out_dir: Option<PathBuf>,
    /// Every how many steps a row is logged.
    pub log_every: usize,
    /// The run directory.
    pub run: RunOut,
    /// The MuJoCo version.
    pub mujoco: crate::mujoco::Version,
}

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<Options> {
        if self.log_every == 0 {
            bail!("--log-every must be at least 1");
        }
        if self.mjcf.is_some() && matches!(self.mode, ModeArg::All) {
            bail!("--mjcf simulates one model: give --mode idle, unload or harvest too");
        }
        if self.mjcf.is_some() && self.engine == EngineArg::Bondgraph {
            bail!("--mjcf applies to --engine mujoco only");
        }
        Ok(Options {
            engine: self.engine,
            cases: self
                .mode
                .modes()
                .into_iter()
                .flat_map(|m| self.motion.motions().into_iter().map(move |mo| (m, mo)))
                .collect(),
            params: self.params.clone(),
            mjcf: self.mjcf.clone(),
            out_dir: self.out_dir.clone(),
            log_every: self.log_every,
            run: self.run.clone(),
            mujoco: self.mujoco,
        })
    }
}

/// Runs every case and publishes the CSVs with the run's `run.json`.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let params = params(ctx, o.params.as_deref())?;
    if o.engine == EngineArg::Mujoco {
        super::common::use_mujoco(ctx, o.mujoco)?;
    }
    let run = o.run.create("simulate", ctx)?;
    let out_dir = o.out_dir.clone().unwrap_or_else(|| run.dir().to_owned());
    let engine_name = match o.engine {
        EngineArg::Mujoco => "mujoco",
        EngineArg::Bondgraph => "bondgraph",
    };
    // Every target checked before the first run: a failure never leaves a
    // mixed set of new and old CSVs.
    for (mode, motion) in &o.cases {
        check_output_path(&out_dir.join(format!("sim_{engine_name}_{mode}_{motion}.csv")))?;
    }
    // An MJCF given is read by MuJoCo itself; hashed for the provenance.
    let given_model = o
        .mjcf
        .as_deref()
        .map(|f| -> anyhow::Result<Model> {
            let m = Model::from_file_with(f, o.mujoco)?;
            ctx.read("mjcf", f, crate::input::MAX_MJCF_BYTES)?;
            Ok(m)
        })
        .transpose()?;
    // Published together at the end: a failure in a later case leaves the
    // earlier CSVs of a previous run as they were.
    let mut out = Staging::new(&ctx.cleanup);
    let work = ctx.begin("simulate: cases", Some(o.cases.len() as u64));
    for &(mode, motion) in &o.cases {
        let scenario = crate::arm::scenario(&params, &params, mode, ctx)?;
        let scenario = match o.engine {
            EngineArg::Mujoco if given_model.is_none() => {
                super::common::in_versions(vec![scenario], &[o.mujoco], ctx)?
                    .pop()
                    .context("a scenario")?
            }
            _ => scenario,
        };
        super::common::describe(&scenario, ctx);
        let traj = scenario.motion(motion.name()).expect("the arm's motions");
        let controller = scenario.controller();
        let joints = scenario.trusted().joint_names();
        let context = || format!("simulating mode {mode}, motion {motion}");
        let (samples, ledger) = match o.engine {
            EngineArg::Mujoco => {
                let mut eng = match &given_model {
                    Some(m) => {
                        let f = o.mjcf.as_deref().expect("an MJCF given");
                        scenario
                            .check_model_step(m)
                            .with_context(|| format!("the time step of {}", f.display()))?;
                        MujocoEngine::new(m, scenario.trusted()).with_context(|| {
                            format!(
                                "the MJCF does not carry the arm's joints and motors (mode {mode})"
                            )
                        })?
                    }
                    None => scenario.mujoco_engine()?,
                };
                let samples = engine::run(&mut eng, traj, controller, o.log_every, ctx)
                    .with_context(context)?;
                (samples, None)
            }
            EngineArg::Bondgraph => {
                let mut eng =
                    scenario.bondgraph_engine(Scheme::Fixed(params.simulation.integrator))?;
                let samples = engine::run(&mut eng, traj, controller, o.log_every, ctx)
                    .with_context(context)?;
                let ledger = scenario.bond_graph().summarize(&eng.ledger()?);
                (samples, Some(ledger))
            }
        };
        ctx.item_done();
        let path = out_dir.join(format!("sim_{engine_name}_{mode}_{motion}.csv"));
        out.write(&path, engine::to_csv(&samples, &joints).as_bytes())?;
        let last = samples.last().expect("a run logs at least one sample");
        ctx.out(&format!(
            "{} ({} rows; final q = {:.2}, {:.2} deg; E = {:.3} J)",
            path.display(),
            samples.len(),
            last.q[0].to_degrees(),
            last.q[1].to_degrees(),
            last.e
        ));
        if let Some(ledger) = ledger {
            ctx.out(ledger.to_string().trim_end());
        }
    }
    drop(work);
    let n = out.finals().count();
    let dir = publish_run(run, out, ctx, Default::default())?;
    ctx.out(&format!(
        "wrote {n} CSV file(s) into {}; run directory {}",
        out_dir.display(),
        dir.display()
    ));
    Ok(Outcome::Pass)
}

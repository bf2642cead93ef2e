//! `armbond diagnose`: which term of which joint departs. Along MuJoCo's
//! run of a motion, the link torques the bond graph (a user's model, or the
//! generated graph) needs to follow MuJoCo's motion, split into inertial,
//! velocity-product, gravity and dissipative parts against MuJoCo's, with
//! the energies of both; the table on the terminal, the JSON in the run
//! directory. Exit 0 when every part agrees, 1 when one departs.

use std::path::PathBuf;

use anyhow::bail;

use super::Outcome;
use super::common::{Checks, FixedArg, RunOut, Target, publish_run, report_file, settings};
use crate::harness::diagnose;
use crate::harness::scenario::{STANDARD_GRAVITY, UrdfSettings};
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The robot (any fixed-base URDF).
    #[arg(long)]
    pub urdf: PathBuf,
    /// Its drive file.
    #[arg(long)]
    pub drives: Option<PathBuf>,
    /// Your bond-graph model of the robot (default: the generated graph).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Motions from a TOML file (default: the sweeps).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// The motion (default: all_joints).
    #[arg(long, default_value = "all_joints")]
    pub motion: String,
    /// Time step, s (default: 1 ms, or finer for fast drive modes).
    #[arg(long)]
    pub dt: Option<f64>,
    /// Integrator.
    #[arg(long, value_enum, default_value_t = FixedArg::Rk4)]
    pub integrator: FixedArg,
    /// Gravity, m/s^2 (default: standard gravity, 9.80665).
    #[arg(long, value_parser = super::common::parse_gravity)]
    pub gravity: Option<f64>,
    /// Weld a joint where it stands, as if the file made it fixed
    /// (`JOINT`: at its rest, 0 or the middle of its limits; `JOINT=Q`: at
    /// Q rad or m); a mimic joint's followers are welded with it.
    /// Repeatable: `--lock finger --lock wrist=0.3` verifies the arm
    /// without its gripper.
    #[arg(long = "lock", value_name = "JOINT[=Q]", value_parser = super::common::parse_lock)]
    pub locks: Vec<(String, Option<f64>)>,
    /// Compare every N-th step of MuJoCo's run.
    #[arg(long, default_value_t = 10)]
    pub every: usize,
    /// The diagnosis as JSON (default: diagnosis.json in the run directory; `-`: standard output).
    #[arg(long)]
    pub json: Option<PathBuf>,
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
    /// The robot and the model.
    pub target: Target,
    /// The motion.
    pub motion: String,
    /// Every how many steps.
    pub every: usize,
    /// The JSON report.
    pub json: Option<PathBuf>,
    /// The run directory.
    pub run: RunOut,
    /// The MuJoCo version.
    pub mujoco: crate::mujoco::Version,
}

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<Options> {
        if self.every == 0 {
            bail!("--every must be at least 1");
        }
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            bail!("--dt must be a positive number of seconds, got {dt}");
        }
        Ok(Options {
            target: Target::Urdf {
                urdf: self.urdf.clone(),
                drives: self.drives.clone(),
                trajectory: self.trajectory.clone(),
                model: self.model.clone(),
                settings: UrdfSettings {
                    mjcf: false,
                    file_gravity: false,
                    dt: self.dt,
                    integrator: self.integrator.integrator(),
                    gravity: self.gravity.unwrap_or(STANDARD_GRAVITY),
                    locks: self.locks.clone(),
                },
            },
            motion: self.motion.clone(),
            every: self.every,
            json: self.json.clone(),
            run: self.run.clone(),
            mujoco: self.mujoco,
        })
    }
}

/// Diagnoses and publishes.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let run = o.run.create("diagnose", ctx)?;
    let json = report_file(o.json.as_deref(), || run.join("diagnosis.json"));
    let scenarios = o.target.scenarios_in(ctx, o.mujoco)?;
    let sc = &scenarios[0];
    if sc.motion(&o.motion).is_none() {
        let names: Vec<&str> = sc.motions().iter().map(|m| m.0.as_str()).collect();
        bail!(
            "--motion {}: the robot has the motions {}",
            o.motion,
            names.join(", ")
        );
    }
    let work = ctx.begin("diagnose", None);
    let d = diagnose::diagnose(sc, &o.motion, o.every, ctx)?;
    drop(work);
    let text = serde_json::to_string_pretty(&d)?;
    let on_stdout = json.is_none();
    ctx.human(on_stdout, d.table().trim_end());
    let mut out = Staging::new(&ctx.cleanup);
    if let Some(j) = &json {
        out.write(j, text.as_bytes())?;
    }
    let pass = d.worst.is_none();
    let dir = publish_run(
        run,
        out,
        ctx,
        Checks {
            tolerances: None,
            settings: Some(settings(&scenarios)),
            pass: Some(pass),
        },
    )?;
    ctx.human(on_stdout, &format!("run directory {}", dir.display()));
    if on_stdout {
        ctx.out(&text);
    }
    Ok(Outcome::of(pass))
}

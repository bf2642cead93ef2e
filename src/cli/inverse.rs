//! `armbond inverse`: the joint torques a motion needs, from the bond graph
//! and from `mj_inverse`, as CSV; passes when they agree within the
//! tolerance file's `[inverse]` bound.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};

use super::Outcome;
use super::common::{Target, check_output_path, tolerances};
use crate::arm::params::LoadMode;
use crate::harness::analysis;
use crate::harness::scenario::{STANDARD_GRAVITY, UrdfSettings};
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("robot").args(["urdf", "mjcf"])))]
pub struct Args {
    /// Any fixed-base URDF instead of the built-in arm.
    #[arg(long, conflicts_with = "params")]
    pub urdf: Option<PathBuf>,
    /// A robot given as MJCF instead, read from MuJoCo's compiled model (as
    /// `verify --mjcf`).
    #[arg(long, conflicts_with_all = ["urdf", "params"])]
    pub mjcf: Option<PathBuf>,
    /// Drive file for `--urdf`.
    #[arg(long, requires = "robot")]
    pub drives: Option<PathBuf>,
    /// Gravity for `--urdf`, m/s^2 (default: standard gravity, 9.80665).
    #[arg(long, requires = "robot", value_parser = super::common::parse_gravity)]
    pub gravity: Option<f64>,
    /// Weld a joint where it stands, as if the file made it fixed
    /// (`JOINT`: at its rest, 0 or the middle of its limits; `JOINT=Q`: at
    /// Q rad or m); a mimic joint's followers are welded with it.
    /// Repeatable: `--lock finger --lock wrist=0.3` verifies the arm
    /// without its gripper.
    #[arg(long = "lock", requires = "robot", value_name = "JOINT[=Q]", value_parser = super::common::parse_lock)]
    pub locks: Vec<(String, Option<f64>)>,
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Tolerance file, for the pass criterion (default: tolerances.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub tolerances: Option<PathBuf>,
    /// Load mode of the built-in arm.
    #[arg(long, value_enum, default_value_t = LoadMode::Harvest)]
    pub mode: LoadMode,
    /// The motion by name (default: `both` for the arm, `all_joints` for a URDF).
    #[arg(long)]
    pub motion: Option<String>,
    /// Output CSV (default: `results/inverse_<model>_<motion>.csv`).
    #[arg(
        long,
        help = "Output CSV (default: results/inverse_<model>_<motion>.csv)"
    )]
    pub out: Option<PathBuf>,
    /// Write every N-th step.
    #[arg(long, default_value_t = 10)]
    pub every: usize,
    /// The MuJoCo version: 2.2 (2.2.2, Debian's, the default) or 4.1
    /// (4.1.0, PyPI's mujoco-core).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1", value_parser = super::common::parse_mujoco_version)]
    pub mujoco: crate::mujoco::Version,
}

/// The validated options.
#[derive(Debug)]
pub struct Options {
    /// The robot.
    pub target: Target,
    /// The tolerance file.
    pub tolerances: Option<PathBuf>,
    /// The motion (default: the target's).
    pub motion: Option<String>,
    /// The CSV.
    pub out: Option<PathBuf>,
    /// Every how many steps a row is written.
    pub every: usize,
    /// The MuJoCo version.
    pub mujoco: crate::mujoco::Version,
}

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<Options> {
        if self.every == 0 {
            bail!("--every must be at least 1");
        }
        let target = match self.urdf.as_ref().or(self.mjcf.as_ref()) {
            Some(u) => Target::Urdf {
                urdf: u.clone(),
                drives: self.drives.clone(),
                trajectory: None,
                model: None,
                settings: UrdfSettings {
                    mjcf: self.mjcf.is_some(),
                    file_gravity: self.mjcf.is_some() && self.gravity.is_none(),
                    gravity: self.gravity.unwrap_or(STANDARD_GRAVITY),
                    locks: self.locks.clone(),
                    ..Default::default()
                },
            },
            None => Target::Arm {
                params: self.params.clone(),
                bondgraph_params: None,
                modes: vec![self.mode],
            },
        };
        Ok(Options {
            target,
            tolerances: self.tolerances.clone(),
            motion: self.motion.clone(),
            out: self.out.clone(),
            every: self.every,
            mujoco: self.mujoco,
        })
    }
}

/// Computes and writes the torques; the verdict.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let scenario = o
        .target
        .scenarios_in(ctx, o.mujoco)?
        .into_iter()
        .next()
        .context("no scenario")?;
    let criterion = tolerances(ctx, o.tolerances.as_deref())?.inverse;
    let motion = o.motion.as_deref().unwrap_or(o.target.default_motion());
    let path = o.out.clone().unwrap_or_else(|| {
        Path::new("results").join(crate::names::file_name(
            &format!("inverse_{}_{motion}", scenario.name()),
            "csv",
        ))
    });
    check_output_path(&path)?;
    // The output may not replace an input: refused before the work.
    let mut out = Staging::new(&ctx.cleanup);
    out.protect(&ctx.input_files());
    out.claim(&path, "--out")?;
    let rows = analysis::inverse_dynamics(&scenario, motion, o.every, ctx)?;
    let joints = scenario.trusted().joint_names();
    out.write(&path, analysis::inverse_csv(&rows, &joints).as_bytes())?;
    out.publish()?;
    let rel = analysis::inverse_max_relative(&rows);
    ctx.out(&format!(
        "wrote {} ({} rows); max |tau_bondgraph - tau_mujoco| = {rel:.3e} of the largest torque (at most {:e})",
        path.display(),
        rows.len(),
        criterion.relative.max
    ));
    Ok(Outcome::of(rel <= criterion.relative.max))
}

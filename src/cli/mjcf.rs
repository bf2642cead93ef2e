//! `armbond mjcf`: URDF to MJCF, with DC-motor actuators where the drive
//! file gives a drive, torque motors elsewhere, armature and options. Each
//! MJCF is loaded in MuJoCo before it is written; no dynamics is run.

use std::path::PathBuf;

use anyhow::{Context as _, bail};

use super::Outcome;
use super::common::{params, publish, read_robot};
use crate::arm::params::LoadMode;
use crate::arm::{self, urdf};
use crate::harness::scenario::{STANDARD_GRAVITY, default_timestep};
use crate::harness::trajectory::default_sweeps;
use crate::output::Staging;
use crate::robot::drives::MAX_DRIVE_BYTES;
use crate::robot::{DriveFile, Integrator, MAX_URDF_BYTES, Robot, SimOptions};
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file of the arm, for its options (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long, conflicts_with = "urdf")]
    pub params: Option<PathBuf>,
    /// Any fixed-base URDF to convert (default: the arm's
    /// `<urdf-dir>/<name>_<mode>.urdf` for every mode, with its drive file).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// Drive file for `--urdf` (default: no drives: torque motors on every joint).
    #[arg(long, requires = "urdf")]
    pub drives: Option<PathBuf>,
    /// Time step for `--urdf`, s (default: 1 ms, or finer for fast drive modes).
    #[arg(long, requires = "urdf")]
    pub dt: Option<f64>,
    /// Where the arm's per-mode URDFs and drive file are read from when `--urdf` is not given.
    #[arg(long, default_value = "urdf")]
    pub urdf_dir: PathBuf,
    /// Directory to write the MJCF into (`<urdf stem>.xml`).
    #[arg(long, default_value = "mjcf")]
    pub out_dir: PathBuf,
    /// The MuJoCo version that must load each file before it is written:
    /// 2.2 (2.2.2, Debian's, the default) or 4.1 (4.1.0, PyPI's mujoco-core).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1", value_parser = super::common::parse_mujoco_version)]
    pub mujoco: crate::mujoco::Version,
}

/// The options: the arguments, checked.
pub type Options = Args;

impl Args {
    /// The validated options: a step, when given, positive and finite.
    pub fn options(&self) -> anyhow::Result<&Options> {
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            bail!("--dt must be a positive number of seconds, got {dt}");
        }
        Ok(self)
    }
}

/// Converts and writes, all or none.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    // (robot, options) for each MJCF to write.
    let mut jobs = Vec::new();
    match &o.urdf {
        Some(f) => {
            let robot = read_robot(ctx, f, o.drives.as_deref())?;
            // Before anything is computed: MuJoCo would refuse the file.
            crate::robot::mjcf::check_depth(&robot)?;
            let stem = f
                .file_stem()
                .map_or_else(|| robot.name.clone(), |s| s.to_string_lossy().into_owned());
            let q0 = default_sweeps(&robot)[0].1.start();
            let options = SimOptions {
                model_name: stem,
                timestep: match o.dt {
                    Some(dt) => dt,
                    None => default_timestep(&robot, &q0)?,
                },
                integrator: Integrator::Rk4,
                gravity: STANDARD_GRAVITY,
                implicit: Vec::new(),
            };
            jobs.push((robot, options));
        }
        None => {
            let p = params(ctx, o.params.as_deref())?;
            let d = ctx.read(
                "drives",
                &o.urdf_dir.join(arm::drives_file_name(&p)),
                MAX_DRIVE_BYTES,
            )?;
            let drives = DriveFile::from_toml_str(&d.text, d.path())?;
            for mode in LoadMode::ALL {
                let s = ctx.read(
                    "urdf",
                    &o.urdf_dir.join(urdf::file_name(&p, mode)),
                    MAX_URDF_BYTES,
                )?;
                let robot = Robot::from_urdf_str(&s.text, s.path(), Some(&drives))?;
                jobs.push((robot, arm::sim_options(&p, mode)));
            }
        }
    }
    let mut out = Staging::new(&ctx.cleanup);
    out.protect(&ctx.input_files());
    for (robot, options) in jobs {
        let stem = robot
            .source
            .file_stem()
            .with_context(|| format!("{} names no file", robot.source.display()))?
            .to_string_lossy()
            .into_owned();
        let xml = crate::robot::mjcf::write(&robot, &options);
        // Load it in MuJoCo before writing: never write an MJCF MuJoCo rejects.
        crate::robot::mjcf::load(&robot, &xml, &format!("{stem}.xml"), o.mujoco).with_context(
            || {
                format!(
                    "MuJoCo rejects the MJCF converted from {}",
                    robot.source.display()
                )
            },
        )?;
        let path = o.out_dir.join(crate::names::file_name(&stem, "xml"));
        out.claim(&path, &format!("the MJCF of {}", robot.source.display()))?;
        out.write(&path, xml.as_bytes())?;
    }
    publish(out, ctx)?;
    Ok(Outcome::Pass)
}

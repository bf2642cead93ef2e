//! `armbond urdf`: the arm's URDF for each load mode and its drive file
//! from the parameter file, and the same for the whole 6-DOF arm, each read
//! back before it is written.

use std::path::PathBuf;

use anyhow::Context as _;

use super::Outcome;
use super::common::{params, publish, six_dof_params};
use crate::arm::params::LoadMode;
use crate::arm::{self, six_dof, urdf};
use crate::output::Staging;
use crate::robot::{DriveFile, Robot};
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Joints I to IV of the whole arm (default: urdf/picking_arm_6dof.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub six_dof: Option<PathBuf>,
    /// Directory to write `<name>_<mode>.urdf` into.
    #[arg(long, default_value = "urdf")]
    pub out_dir: PathBuf,
}

/// The options: the arguments as they are.
pub type Options = Args;

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<&Options> {
        Ok(self)
    }
}

/// Generates and writes the files, all or none.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let params = params(ctx, o.params.as_deref())?;
    let mut out = Staging::new(&ctx.cleanup);
    for mode in LoadMode::ALL {
        let path = o.out_dir.join(urdf::file_name(&params, mode));
        let text = urdf::generate(&params, mode);
        // Read back as a robot before writing: never write a URDF we cannot read.
        Robot::from_urdf_str(&text, &path, None)
            .with_context(|| format!("generated URDF for mode {mode} does not read back"))?;
        out.write(&path, text.as_bytes())?;
    }
    let path = o.out_dir.join(arm::drives_file_name(&params));
    let text = arm::drives_toml(&params);
    DriveFile::from_toml_str(&text, &path)
        .context("the generated drive file does not read back")?;
    out.write(&path, text.as_bytes())?;
    // The whole 6-DOF arm: joints I to IV in front of the same V and VI.
    let six = six_dof_params(ctx, o.six_dof.as_deref())?;
    let drives_path = o.out_dir.join(six_dof::drives_file_name(&six));
    let drives_text = six_dof::drives_toml(&params, &six);
    let drives = DriveFile::from_toml_str(&drives_text, &drives_path)
        .context("the generated 6-DOF drive file does not read back")?;
    for mode in LoadMode::ALL {
        let path = o.out_dir.join(six_dof::file_name(&six, mode));
        let text = six_dof::generate(&params, &six, mode, false);
        Robot::from_urdf_str(&text, &path, Some(&drives))
            .with_context(|| format!("generated 6-DOF URDF for mode {mode} does not read back"))?;
        out.write(&path, text.as_bytes())?;
    }
    out.write(&drives_path, drives_text.as_bytes())?;
    publish(out, ctx)?;
    Ok(Outcome::Pass)
}

//! `armbond fit`: named parameters of a user's model chosen by least squares
//! so its inverse dynamics matches the truth (MuJoCo's `mj_inverse` along
//! its run of a motion, or a measured CSV); the values with their standard
//! errors, the pairs the data cannot tell apart, the residual before and
//! after, and the fitted model file with its comments and layout kept.

use std::path::PathBuf;

use anyhow::{Context as _, bail};

use super::Outcome;
use super::common::{Checks, FixedArg, RunOut, Target, publish_run, settings};
use crate::harness::fit;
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
    /// Your bond-graph model of the robot (a model file with a `[robot]` section).
    #[arg(long)]
    pub model: PathBuf,
    /// The parameters to fit, by name (numbers in the file's `[parameters]`).
    #[arg(
        long,
        value_delimiter = ',',
        required = true,
        help = "The parameters to fit, by name (numbers in the file's [parameters])"
    )]
    pub free: Vec<String>,
    /// Fit to this CSV instead of MuJoCo's inverse dynamics.
    #[arg(
        long,
        help = "Fit to this CSV (columns t, q.<joint>, qd.<joint>, qdd.<joint>, tau.<joint> or tau_mujoco.<joint>, as `armbond inverse` writes) instead of MuJoCo's inverse dynamics along the motion"
    )]
    pub data: Option<PathBuf>,
    /// Motions from a TOML file (default: the sweeps).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// The motion MuJoCo runs for the truth (default: all_joints).
    #[arg(long, default_value = "all_joints")]
    pub motion: String,
    /// Use every N-th step of MuJoCo's run.
    #[arg(long, default_value_t = 20)]
    pub every: usize,
    /// Time step, s (default: 1 ms, or finer for fast drive modes).
    #[arg(long)]
    pub dt: Option<f64>,
    /// Integrator of MuJoCo's run.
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
    /// Where the fitted model file goes (default: in the run directory).
    #[arg(
        long,
        help = "Where the fitted model file goes (default: <model stem>.fitted.toml in the run directory)"
    )]
    pub fitted: Option<PathBuf>,
    /// The MuJoCo version: 2.2 (2.2.2, Debian's, the default) or 4.1
    /// (4.1.0, PyPI's mujoco-core).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1", value_parser = super::common::parse_mujoco_version)]
    pub mujoco: crate::mujoco::Version,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub run: RunOut,
}

/// The options: the arguments, checked.
pub type Options = Args;

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<&Options> {
        if self.every == 0 {
            bail!("--every must be at least 1");
        }
        let mut seen = std::collections::HashSet::new();
        if let Some(n) = self.free.iter().find(|n| !seen.insert(n.as_str())) {
            bail!("--free names `{n}` twice");
        }
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            bail!("--dt must be a positive number of seconds, got {dt}");
        }
        Ok(self)
    }
}

/// Fits and publishes the report and the fitted file.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let run = o.run.create("fit", ctx)?;
    let target = Target::Urdf {
        urdf: o.urdf.clone(),
        drives: o.drives.clone(),
        trajectory: o.trajectory.clone(),
        model: Some(o.model.clone()),
        settings: UrdfSettings {
            mjcf: false,
            file_gravity: false,
            dt: o.dt,
            integrator: o.integrator.integrator(),
            gravity: o.gravity.unwrap_or(STANDARD_GRAVITY),
            locks: o.locks.clone(),
        },
    };
    let scenarios = target.scenarios_in(ctx, o.mujoco)?;
    let sc = &scenarios[0];
    // The model's text as the scenario read it.
    let source = ctx.source_of("model").context("the model file was read")?;
    let truth = match &o.data {
        Some(d) => {
            let s = ctx.read("data", d, 64 << 20)?;
            fit::csv_truth(&s.text, s.path(), &sc.trusted().joint_names())?
        }
        None => {
            if sc.motion(&o.motion).is_none() {
                let names: Vec<&str> = sc.motions().iter().map(|m| m.0.as_str()).collect();
                bail!(
                    "--motion {}: the robot has the motions {}",
                    o.motion,
                    names.join(", ")
                );
            }
            fit::mujoco_truth(sc, &o.motion, o.every, ctx)?
        }
    };
    let work = ctx.begin("fit", None);
    let report = fit::fit(sc, &source, &o.free, &truth)?;
    drop(work);
    let fitted_text = fit::write_into(&source.text, &report)
        .map_err(|e| anyhow::anyhow!("{}: {e}", source.path().display()))?;
    let fitted_path = o.fitted.clone().unwrap_or_else(|| {
        let stem = o
            .model
            .file_stem()
            .map_or("model".into(), |s| s.to_string_lossy().into_owned());
        run.join(&crate::names::file_name(&format!("{stem}.fitted"), "toml"))
    });
    ctx.out(&format!(
        "fitted {} parameter(s) of {} on {} samples ({}, {} evaluations):",
        report.parameters.len(),
        o.model.display(),
        report.samples,
        report.termination,
        report.evaluations
    ));
    ctx.out(&format!(
        "  {:<16} {:>16} {:>16} {:>14}",
        "parameter", "before", "after", "std. error"
    ));
    for p in &report.parameters {
        ctx.out(&format!(
            "  {:<16} {:>16.10e} {:>16.10e} {:>14}",
            p.name,
            p.before,
            p.after,
            p.standard_error
                .map_or("undetermined".into(), |s| format!("{s:.3e}"))
        ));
    }
    for name in &report.without_effect {
        ctx.out(&format!(
            "  the torques do not depend on `{name}`: the data cannot determine it; kept at its value"
        ));
    }
    for (a, b, why) in &report.indistinguishable {
        ctx.out(&format!("  cannot tell `{a}` and `{b}` apart: {why}"));
    }
    if let Some(first) = &report.rejected_first {
        ctx.out(&format!(
            "  {} trial step(s) left the model's domain and were rejected; the first {first}",
            report.rejected_steps
        ));
    }
    ctx.out(&format!(
        "  torque residual (RMS over joints and samples): {:.6e} before, {:.6e} after",
        report.rms_before, report.rms_after
    ));
    let mut out = Staging::new(&ctx.cleanup);
    out.write(&fitted_path, fitted_text.as_bytes())?;
    out.write(
        &run.join("fit.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    let dir = publish_run(
        run,
        out,
        ctx,
        Checks {
            tolerances: None,
            settings: Some(settings(&scenarios)),
            pass: None,
        },
    )?;
    ctx.out(&format!(
        "wrote {}; run directory {}",
        fitted_path.display(),
        dir.display()
    ));
    Ok(Outcome::Pass)
}

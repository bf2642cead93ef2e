//! `armbond identify`: joint friction and joint V's stroke start fitted to
//! the measured effective power of two load modes, tested on the third,
//! written into a copy of the parameter file that was read, and verified.

use std::path::PathBuf;

use anyhow::{Context as _, bail};

use super::Outcome;
use super::common::{check_output_path, tolerances};
use crate::arm::identify;
use crate::arm::motions::Motion;
use crate::arm::params::{ArmParams, BUILTIN_PATH, BUILTIN_TOML, LoadMode};
use crate::harness::verify::{self, Case, Comparison, DriveKind};
use crate::input::MAX_TOML_BYTES;
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// The mode held out for the test (the other two are fitted).
    #[arg(long, value_enum, default_value_t = LoadMode::Harvest)]
    pub test: LoadMode,
    /// Where to write the parameter file with the fitted values.
    #[arg(long, default_value = "results/identified.toml")]
    pub out: PathBuf,
}

/// The options: the arguments as they are.
pub type Options = Args;

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<&Options> {
        Ok(self)
    }
}

/// Fits, tests, writes the fitted file and verifies it.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    check_output_path(&o.out)?;
    // One read: the fit runs on this text and the fitted file is this text
    // with the fitted values written in (before, a working file that
    // differed from the built-in copy was fitted but the built-in copy's
    // text was written out, dropping the user's edits).
    let source = ctx.input(
        "parameters",
        o.params.as_deref(),
        BUILTIN_PATH,
        BUILTIN_TOML,
        MAX_TOML_BYTES,
    )?;
    let p = ArmParams::from_toml_str(&source.text, source.path())?;
    for w in &p.warnings {
        ctx.warn(w);
    }
    let t = LoadMode::ALL
        .iter()
        .position(|m| *m == o.test)
        .expect("a mode");
    let fit_modes: Vec<usize> = (0..3).filter(|m| *m != t).collect();
    let work = ctx.begin("identify", None);
    let id = identify::identify(&p, [fit_modes[0], fit_modes[1]], ctx)?;
    drop(work);
    ctx.out(&format!(
        "fitted on {} modes, tested on {}:",
        id.fitted_on.join(" and "),
        id.tested_on
    ));
    let (lo, hi) = id.range;
    ctx.out(&format!(
        "  joint V  viscous friction b5 = {:.5} N m s/rad (range over the measurement groups {:.5} .. {:.5})",
        id.fit.b5, lo.b5, hi.b5
    ));
    ctx.out(&format!(
        "  joint V  stroke start        = {:.2} deg (range {:.2} .. {:.2}; the default assumes -90)",
        id.fit.start5.to_degrees(),
        lo.start5.to_degrees(),
        hi.start5.to_degrees()
    ));
    ctx.out(&format!(
        "  joint VI viscous friction b6 = {:.5} N m s/rad (range {:.5} .. {:.5})",
        id.fit.b6, lo.b6, hi.b6
    ));
    for (mode, joint, meas, model) in &id.residuals {
        ctx.out(&format!(
            "  fit  {mode:<8} joint {joint:<2}: measured Pea {meas:.4} W, model {model:.4} W"
        ));
    }
    for (joint, meas, pred, err, paper_err) in &id.held_out {
        ctx.out(&format!(
            "  test {:<8} joint {joint:<2}: measured Pea {meas:.4} W, predicted {pred:.4} W, error {err:+.3} % (the paper's model: {paper_err} %)",
            id.tested_on
        ));
    }
    let new_text = identify::write_into(&source.text, &id.fit, &id.fitted_on)
        .context("the parameter file lacks [joint5]/[joint6] damping or start lines")?;
    let fitted = ArmParams::from_toml_str(&new_text, &o.out)?;
    let mut out = Staging::new(&ctx.cleanup);
    out.write(&o.out, new_text.as_bytes())?;
    out.publish()?;
    ctx.out(&format!("wrote {}", o.out.display()));
    let case = Case {
        model: o.test.name().to_owned(),
        motion: Motion::Both.name().to_owned(),
        drive: DriveKind::Closed,
        comparison: Comparison::Matched,
    };
    let scenario = crate::arm::scenario(&fitted, &fitted, o.test, ctx)?;
    let tol = tolerances(ctx, None)?;
    let (r, _) = verify::run_case(&scenario, &case, &tol, ctx)?;
    ctx.out(&format!(
        "verify with the fitted friction in both engines ({case}): {}",
        if r.pass { "pass" } else { "FAIL" }
    ));
    if !r.pass {
        bail!(
            "verification with the fitted parameters failed: {:?}",
            r.failures()
        );
    }
    Ok(Outcome::Pass)
}

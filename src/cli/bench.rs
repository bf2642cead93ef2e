//! `armbond bench`: MuJoCo and the bond graph timed side by side in one
//! run (the bare step, evaluate+step, the arm's whole case, serial chains
//! with fitted exponents, verify's phases and the sweep's throughput).

use std::path::PathBuf;

use anyhow::{Context as _, bail};

use super::Outcome;
use super::common::{check_extension, check_output_path, publish};
use crate::arm::params::ArmParams;
use crate::arm::six_dof::SixDofParams;
use crate::harness::bench;
use crate::harness::compare::Tolerances;
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Another robot to time (repeatable), e.g. a published arm.
    #[arg(long)]
    pub urdf: Vec<PathBuf>,
    /// Chain lengths of the scaling study.
    #[arg(long, value_delimiter = ',', default_value = "2,4,8,16,32,64")]
    pub chains: Vec<usize>,
    /// Time step of the chains, s (MuJoCo's C benchmark in the issue used 1e-4).
    #[arg(long, default_value_t = 1e-4)]
    pub chain_dt: f64,
    /// Short batches (about 0.05 s per measurement): for smoke tests, not for figures.
    #[arg(long)]
    pub quick: bool,
    /// JSON report.
    #[arg(long, default_value = "results/bench/bench.json")]
    pub json: PathBuf,
    /// Scaling plot.
    #[arg(long, default_value = "results/bench/scaling.png")]
    pub png: PathBuf,
    /// The MuJoCo version timed: 2.2 (2.2.2, Debian's, the default) or 4.1
    /// (4.1.0, PyPI's mujoco-core).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1", value_parser = super::common::parse_mujoco_version)]
    pub mujoco: crate::mujoco::Version,
}

/// The options: the arguments, checked.
pub type Options = Args;

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<&Options> {
        if let Some(&n) = self.chains.iter().find(|&&n| !(1..=64).contains(&n)) {
            bail!("--chains: chain lengths must be from 1 to 64, got {n}");
        }
        let mut distinct = self.chains.clone();
        distinct.sort_unstable();
        distinct.dedup();
        if distinct.len() != self.chains.len() {
            bail!("--chains: each length once (a repeated length times the same chain again)");
        }
        if distinct.len() < 2 {
            bail!("--chains: give at least two lengths to fit an exponent");
        }
        let dt = self.chain_dt;
        if !(dt.is_finite() && dt > 0.0 && dt <= 0.01) {
            bail!("--chain-dt must be positive and at most 0.01 s, got {dt}");
        }
        check_output_path(&self.json)?;
        check_output_path(&self.png)?;
        check_extension(&self.png, "--png", "png")?;
        Ok(self)
    }
}

/// Times everything and writes the report and the plot.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let p = ArmParams::builtin();
    let six = SixDofParams::builtin();
    let urdfs = o
        .urdf
        .iter()
        .map(|u| ctx.read("urdf", u, crate::robot::MAX_URDF_BYTES))
        .collect::<Result<Vec<_>, _>>()?;
    let urdfs: Vec<_> = urdfs.iter().map(|s| s.as_ref().clone()).collect();
    super::common::use_mujoco(ctx, o.mujoco)?;
    let (mut subjects, arm) = crate::arm::bench::standard_subjects(&p, &six, &urdfs, ctx)?;
    for s in &mut subjects {
        s.mujoco = o.mujoco;
    }
    let in_version = |scenarios| super::common::in_versions(scenarios, &[o.mujoco], ctx);
    let arm = in_version(vec![arm])?.pop().context("the arm's scenario")?;
    let budget = if o.quick {
        bench::Budget::QUICK
    } else {
        bench::Budget::DEFAULT
    };
    let mut report = bench::run(
        &subjects,
        Some((&arm, "both")),
        &o.chains,
        o.chain_dt,
        o.mujoco,
        budget,
        ctx,
    )?;
    ctx.info("timing verify and sweep");
    let verify = bench::time_verify(
        &in_version(crate::arm::bench::verify_scenarios(&p, o.quick, ctx)?)?,
        &Tolerances::builtin(),
        ctx,
    )?;
    let sweep = crate::arm::bench::time_sweep(&p, if o.quick { 2 } else { 16 }, ctx)?;
    ctx.out(bench::table(&report).trim_end());
    ctx.out(bench::parallel_table(&verify, &sweep).trim_end());
    report.verify = Some(verify);
    report.sweep = Some(sweep);
    let mut out = Staging::new(&ctx.cleanup);
    out.write(&o.json, serde_json::to_string_pretty(&report)?.as_bytes())?;
    if !report.scaling.is_empty() {
        let e = &report.exponents;
        let series = |f: fn(&crate::harness::bench::ScalingRow) -> f64| -> Vec<(usize, f64)> {
            report.scaling.iter().map(|r| (r.n, f(r))).collect()
        };
        let lines = [
            (
                format!("MuJoCo {} mj_step, t ~ n^{:.2}", report.mujoco, e.mujoco),
                series(|r| r.mujoco_us),
            ),
            (
                format!("bond graph, dense form, t ~ n^{:.2}", e.dense),
                series(|r| r.dense_us),
            ),
            (
                format!("bond graph, sparse form, t ~ n^{:.2}", e.sparse),
                series(|r| r.sparse_us),
            ),
        ];
        crate::harness::plot::scaling_plot(
            &out.path(&o.png)?,
            &format!(
                "Serial chains: RK4 step of MuJoCo {} and of the bond graph's two forms",
                report.mujoco
            ),
            &lines,
        )?;
    }
    publish(out, ctx)?;
    Ok(Outcome::Pass)
}

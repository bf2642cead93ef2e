//! `armbond sweep`: energy per cycle and peak torque and current as the
//! end-effector mass, the citrus mass, its offset and the gear ratio vary
//! one at a time; the points in parallel, CSV and plot into the run
//! directory.

use std::path::PathBuf;

use anyhow::bail;

use super::Outcome;
use super::common::{RunOut, check_output_path, params, publish_run, report_file};
use crate::arm::sweep;
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Points per axis.
    #[arg(long, default_value_t = 7)]
    pub points: usize,
    /// CSV output (default: sweep.csv in the run directory).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// PNG output (default: sweep.png in the run directory).
    #[arg(long)]
    pub png: Option<PathBuf>,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub run: RunOut,
}

/// The options: the arguments, checked.
pub type Options = Args;

impl Args {
    /// The validated options: from 2 points per axis to the budget's.
    pub fn options(&self, ctx: &RunContext) -> anyhow::Result<&Options> {
        let most = ctx.budget.sweep_points();
        if !(2..=most).contains(&self.points) {
            bail!(
                "--points must be from 2 to {most} (each point is a 12 s run; budget scale {}; pass --budget-scale to raise it), got {}",
                ctx.budget.scale(),
                self.points
            );
        }
        Ok(self)
    }
}

/// Runs the points and publishes the CSV and the plot.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let p = params(ctx, o.params.as_deref())?;
    let run = o.run.create("sweep", ctx)?;
    let csv = report_file(o.csv.as_deref(), || run.join("sweep.csv"));
    let csv_stdout = csv.is_none();
    let png = o.png.clone().unwrap_or_else(|| run.join("sweep.png"));
    for path in csv.iter().chain([&png]) {
        check_output_path(path)?;
    }
    let axes = sweep::axes();
    let points = o.points;
    let jobs: Vec<(usize, f64)> = axes
        .iter()
        .enumerate()
        .flat_map(|(k, a)| {
            (0..points).map(move |i| (k, a.from + (a.to - a.from) * i as f64 / (points - 1) as f64))
        })
        .collect();
    let work = ctx.begin("sweep: points", Some(jobs.len() as u64));
    // Up to `sweep::LANES` points of one structure stepped side by side,
    // the batches in parallel.
    let points: Vec<(&sweep::Axis, f64)> = jobs.iter().map(|&(k, v)| (&axes[k], v)).collect();
    let out = sweep::points(&p, &points, ctx, &|| ctx.item_done()).map_err(|failed| {
        let (i, e) = *failed;
        let (k, v) = jobs[i];
        anyhow::Error::from(e).context(format!("{} = {v}", axes[k].name))
    })?;
    drop(work);
    // With `--csv -` the CSV alone goes to standard output, the table to
    // standard error.
    let say = |line: &str| ctx.human(csv_stdout, line);
    say(&format!(
        "{:<38} {:>9} {:>10} {:>10} {:>10} {:>9} {:>9} {:>8} {:>8}",
        "parameter", "value", "E5 (J)", "E6 (J)", "E (J)", "T5max", "T6max", "i5max", "i6max"
    ));
    for q in &out {
        say(&format!(
            "{:<38} {:>9.4} {:>10.4} {:>10.4} {:>10.4} {:>9.4} {:>9.4} {:>8.4} {:>8.4}",
            q.parameter,
            q.value,
            q.energy[0],
            q.energy[1],
            q.energy[0] + q.energy[1],
            q.peak_torque[0],
            q.peak_torque[1],
            q.peak_current[0],
            q.peak_current[1]
        ));
    }
    let mut files = Staging::new(&ctx.cleanup);
    match &csv {
        Some(path) => files.write(path, sweep::to_csv(&out).as_bytes())?,
        None => ctx.out(sweep::to_csv(&out).trim_end_matches('\n')),
    }
    sweep::plot(&files.path(&png)?, &out)?;
    let written: Vec<String> = files.finals().map(|p| p.display().to_string()).collect();
    let dir = publish_run(run, files, ctx, Default::default())?;
    say(&format!(
        "wrote {}; run directory {}",
        written.join(" and "),
        dir.display()
    ));
    Ok(Outcome::Pass)
}

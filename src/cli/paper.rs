//! `armbond paper`: the paper's results beside ours (Table 5 recomputed,
//! Table 6 with our model, energy per cycle, sensitivity, Figure 6), into
//! the run directory; a few lines of summary on the terminal.

use std::path::PathBuf;

use anyhow::bail;

use super::Outcome;
use super::common::{RunOut, check_extension, check_output_path, params, publish_run, report_file};
use crate::arm::report::Report;
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Markdown report (default: paper.md in the run directory).
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// JSON report (default: paper.json in the run directory).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Figure 6 from our model, PNG (default: figure6.png in the run directory).
    #[arg(long)]
    pub figure: Option<PathBuf>,
    /// Relative change for the sensitivity study (0 skips it).
    #[arg(long, default_value_t = 0.2)]
    pub sensitivity: f64,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub run: RunOut,
}

/// The options: the arguments, checked.
pub type Options = Args;

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<&Options> {
        // The study scales assumed values by 1 - delta: they must stay positive.
        let d = self.sensitivity;
        if !(d.is_finite() && (0.0..1.0).contains(&d)) {
            bail!(
                "--sensitivity must be in [0, 1) (it scales the gear ratio and lengths by 1 - delta), got {d}"
            );
        }
        Ok(self)
    }
}

/// Computes the report and publishes it.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let p = params(ctx, o.params.as_deref())?;
    let run = o.run.create("paper", ctx)?;
    // `-` sends a text report to standard output (and the summary to
    // standard error).
    let markdown = report_file(o.markdown.as_deref(), || run.join("paper.md"));
    let json = report_file(o.json.as_deref(), || run.join("paper.json"));
    let figure = o.figure.clone().unwrap_or_else(|| run.join("figure6.png"));
    for path in markdown.iter().chain(&json).chain([&figure]) {
        check_output_path(path)?;
    }
    check_extension(&figure, "--figure", "png")?;
    let (md_stdout, json_stdout) = (markdown.is_none(), json.is_none());
    let work = ctx.begin("paper", None);
    let report = Report::compute(&p, o.sensitivity, &figure, ctx)?;
    drop(work);
    let mut out = Staging::new(&ctx.cleanup);
    report.figure6_at(&out.path(&figure)?)?;
    let provenance = ctx.provenance();
    let md = report.markdown(&provenance);
    let js = serde_json::to_string_pretty(&report.json(&provenance))?;
    if let Some(path) = &markdown {
        out.write(path, md.as_bytes())?;
    }
    if let Some(path) = &json {
        out.write(path, js.as_bytes())?;
    }
    let written: Vec<String> = out.finals().map(|p| p.display().to_string()).collect();
    let dir = publish_run(run, out, ctx, Default::default())?;
    let summary = format!(
        "{}wrote {}; run directory {}",
        report.summary(),
        written.join(", "),
        dir.display()
    );
    let on_stdout = md_stdout || json_stdout;
    ctx.human(on_stdout, summary.trim_end());
    if md_stdout {
        ctx.out(md.trim_end_matches('\n'));
    }
    if json_stdout {
        ctx.out(&js);
    }
    Ok(Outcome::Pass)
}

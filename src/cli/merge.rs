//! `armbond merge`: the run directories of a sharded verify (`verify
//! --shard i/n` on any number of machines) joined into one report, equal to
//! the one a single machine writes for the whole matrix, after checking
//! that every shard is there once, complete, and made from the same inputs
//! (by SHA-256), versions and settings. Exit 0 when every case passed, 1
//! when one failed, 2 when the shards do not join.

use std::path::PathBuf;

use anyhow::Context as _;

use super::Outcome;
use super::common::{Checks, RunOut, check_output_path, publish_run, report_file};
use crate::harness::shard::{self, MAX_REPORT_BYTES};
use crate::output::Staging;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The shards' run directories (each with its report.json and run.json).
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Write the merged report here (default: report.json in the run directory; `-`: standard output).
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub run: RunOut,
}

/// The options: the arguments.
pub type Options = Args;

/// Reads the shards, merges them and publishes the merged report.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let mut reports = Vec::with_capacity(o.runs.len());
    for dir in &o.runs {
        // A run killed before it published has no manifest: its report is
        // not to be trusted.
        if !dir.join("run.json").is_file() {
            anyhow::bail!(
                "{}: no run.json, so not a finished run directory (a verify --shard run writes one when it completes)",
                dir.display()
            );
        }
        let path = dir.join("report.json");
        let s = ctx.read("shard report", &path, MAX_REPORT_BYTES)?;
        let v: serde_json::Value = serde_json::from_str(&s.text)
            .with_context(|| format!("{}: not JSON", path.display()))?;
        if let Some(i) = v.get("incomplete") {
            anyhow::bail!(
                "{}: the run was interrupted after {} of its {} cases (its report is marked incomplete): run the shard again",
                path.display(),
                i["finished"],
                i["cases"]
            );
        }
        reports.push((dir.display().to_string(), v));
    }
    let merged = shard::merge(&reports)?;
    let pass = merged["pass"] == serde_json::Value::Bool(true);
    let n = merged["cases"].as_array().map_or(0, Vec::len);
    let failed = merged["cases"]
        .as_array()
        .map_or(0, |c| c.iter().filter(|c| c["pass"] != true).count());
    let text = serde_json::to_string_pretty(&merged)?;
    let run = o.run.create("merge", ctx)?;
    let json = report_file(o.json.as_deref(), || run.join("report.json"));
    let json_stdout = json.is_none();
    let mut out = Staging::new(&ctx.cleanup);
    if let Some(j) = &json {
        check_output_path(j).context("--json")?;
        out.write(j, text.as_bytes())?;
    }
    let dir = publish_run(
        run,
        out,
        ctx,
        Checks {
            pass: Some(pass),
            ..Default::default()
        },
    )?;
    let say = |line: &str| ctx.human(json_stdout, line);
    say(&format!(
        "merged {} shards: {} of {n} cases pass",
        reports.len(),
        n - failed
    ));
    if let Some(j) = &json {
        say(&format!("wrote {}", j.display()));
    }
    say(&format!(
        "run directory {} (run.json: the shards' reports read, with their SHA-256)",
        dir.display()
    ));
    if json_stdout {
        ctx.out(&text);
    }
    Ok(Outcome::of(pass))
}

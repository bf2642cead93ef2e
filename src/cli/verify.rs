//! `armbond verify`: the case matrix through MuJoCo and the bond graph,
//! every signal compared at every step; the report, recordings and plots
//! published together into the run directory. Exit 0 when every case
//! passes, 1 when any fails.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use clap::ValueEnum;
use rayon::prelude::*;

use super::Outcome;
use super::common::{
    Checks, FixedArg, ModeArg, MujocoArg, RunOut, Target, check_output_path, in_versions_with,
    is_stdout, publish_run, tolerances,
};
use crate::harness::record::{self, RateError};
use crate::harness::scenario::{STANDARD_GRAVITY, Scenario, UrdfSettings};
use crate::harness::shard::Shard;
use crate::harness::verify::{self, CaseResult, Comparison, DriveKind};
use crate::output::Staging;
use crate::run::RunContext;

/// Poses per motion at which `--mujoco all` compares the versions (evenly
/// spaced from the motion's start to its end).
pub const VERSION_POSES: usize = 5;

/// Which drives to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DriveArg {
    /// The shared controller on each engine's own state.
    Closed,
    /// MuJoCo's voltages replayed into the bond graph.
    Open,
    /// Both.
    All,
}

/// The arguments.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("robot").args(["urdf", "mjcf"])))]
pub struct Args {
    /// Verify any fixed-base URDF instead of the built-in arm: its default
    /// sweeps (each joint alone, then `all_joints`) under the default controller.
    #[arg(long, conflicts_with_all = ["params", "bondgraph_params", "six_dof"])]
    pub urdf: Option<PathBuf>,
    /// Verify a robot given as MJCF, read from MuJoCo's compiled model (the
    /// newest version that loads it): as `--urdf` does, with what the bond
    /// graph does not model refused by name or switched off with a note.
    #[arg(long, conflicts_with_all = ["urdf", "params", "bondgraph_params", "six_dof"])]
    pub mjcf: Option<PathBuf>,
    /// Drive file for `--urdf` (default: torque sources on every joint).
    #[arg(long, requires = "robot")]
    pub drives: Option<PathBuf>,
    /// Motions for `--urdf` from a TOML file (default: the sweeps; format in
    /// the docs of `harness::trajectory::load_motions`).
    #[arg(long, requires = "robot")]
    pub trajectory: Option<PathBuf>,
    /// Time step for `--urdf`, s (default: 1 ms, or finer for fast drive modes).
    #[arg(long, requires = "robot")]
    pub dt: Option<f64>,
    /// Integrator for `--urdf`.
    #[arg(long, value_enum, default_value_t = FixedArg::Rk4, requires = "robot")]
    pub integrator: FixedArg,
    /// Your bond-graph model of the `--urdf` robot (a model file with a
    /// `[robot]` section), verified in place of the generated graph.
    #[arg(long, requires = "robot")]
    pub model: Option<PathBuf>,
    /// Gravity for `--urdf`, m/s^2 along world -z (default: standard
    /// gravity, 9.80665, ISO 80000-3; Pinocchio's default is 9.81).
    #[arg(long, requires = "robot", value_parser = super::common::parse_gravity)]
    pub gravity: Option<f64>,
    /// Weld a joint where it stands, as if the file made it fixed
    /// (`JOINT`: at its rest, 0 or the middle of its limits; `JOINT=Q`: at
    /// Q rad or m); a mimic joint's followers are welded with it.
    /// Repeatable: `--lock finger --lock wrist=0.3` verifies the arm
    /// without its gripper.
    #[arg(long = "lock", requires = "robot", value_name = "JOINT[=Q]", value_parser = super::common::parse_lock)]
    pub locks: Vec<(String, Option<f64>)>,
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy); MuJoCo, the motion and the controller use it.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// A different parameter file for the bond-graph side (to check a modified model
    /// against the trusted one; default: the same as --params).
    #[arg(long)]
    pub bondgraph_params: Option<PathBuf>,
    /// Tolerance file (default: tolerances.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub tolerances: Option<PathBuf>,
    /// Verify the whole 6-DOF arm (joints I to IV from this file, or the
    /// built-in urdf/picking_arm_6dof.toml with `--six-dof default`) in front of
    /// the parameter file's V and VI; motions v, vi, both and all.
    #[arg(long, conflicts_with = "bondgraph_params")]
    pub six_dof: Option<String>,
    /// Load mode(s) of the built-in arm.
    #[arg(long, value_enum, default_value_t = ModeArg::All)]
    pub mode: ModeArg,
    /// Motion: `all`, or one by name (the arm: v, vi, both; a URDF: a
    /// joint's name or all_joints).
    #[arg(long, default_value = "all")]
    pub motion: String,
    /// Drive(s): closed loop, open loop (MuJoCo's voltages replayed), or both.
    #[arg(long, value_enum, default_value_t = DriveArg::All)]
    pub drive: DriveArg,
    /// Also run the reference comparison (bond graph with the adaptive solver).
    #[arg(long)]
    pub reference: bool,
    /// Write the report as JSON here (default: report.json in the run directory; `-`: standard output).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Directory for one rerun recording per case (default: rrd/ in the run directory).
    #[arg(long)]
    pub rrd_dir: Option<PathBuf>,
    /// Do not write rerun recordings.
    #[arg(long)]
    pub no_rrd: bool,
    /// Logging rate of the recordings, Hz of simulated time.
    #[arg(long, default_value_t = 50.0)]
    pub log_hz: f64,
    /// Directory for the per-case PNG plots (default: plots/ in the run directory).
    #[arg(long)]
    pub plots_dir: Option<PathBuf>,
    /// Do not write plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Run only shard i of n of the case matrix (i from 0: case k is shard
    /// k mod n's); `armbond merge` joins the shards' run directories into
    /// one report. Slurm: `--shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// The MuJoCo version to compare against: 2.2 (2.2.2, Debian's, the
    /// default), 4.1 (4.1.0, PyPI's mujoco-core), or all: every case in each
    /// version that loads (cases named NAME-mujoco-RELEASE-...), then the
    /// versions compared with each other on the robot's poses (mass matrix,
    /// bias forces, body frames).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1|all", value_parser = super::common::parse_mujoco)]
    pub mujoco: MujocoArg,
    /// How MuJoCo's DC motors are built: `user` (armbond's user dynamics,
    /// the default) or `dcmotor` (MuJoCo's own actuator, with --mujoco
    /// 4.1: its current advanced by its own first-order scheme, so matched
    /// mode is no longer the same discrete equations; `converge --motor
    /// dcmotor` measures the order).
    #[arg(long, value_enum, default_value_t = super::converge::MotorArg::User)]
    pub motor: super::converge::MotorArg,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub run: RunOut,
}

/// The validated options.
#[derive(Debug)]
pub struct Options {
    /// The robot.
    pub target: Target,
    /// The tolerance file.
    pub tolerances: Option<PathBuf>,
    /// `all`, or one motion by name.
    pub motion: String,
    /// Which drives.
    pub drive: DriveArg,
    /// Matched, and reference too when asked.
    pub comparisons: Vec<Comparison>,
    /// The JSON report (default: the run directory's; `-`: standard output).
    pub json: Option<PathBuf>,
    /// Recordings: none, or the directory (default: the run directory's).
    pub rrd_dir: Option<Option<PathBuf>>,
    /// The recordings' rate, Hz.
    pub log_hz: f64,
    /// Plots: none, or the directory (default: the run directory's).
    pub plots_dir: Option<Option<PathBuf>>,
    /// Only this shard of the case matrix.
    pub shard: Option<Shard>,
    /// The MuJoCo versions.
    pub mujoco: MujocoArg,
    /// How MuJoCo's DC motors are built.
    pub motors: crate::robot::mjcf::MotorForm,
    /// The run directory: `None` writes nothing but the files named
    /// explicitly (a library caller's choice; the command line always has
    /// one).
    pub run: Option<RunOut>,
}

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<Options> {
        if !(self.log_hz.is_finite() && self.log_hz > 0.0) {
            bail!("--log-hz must be positive, got {}", self.log_hz);
        }
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            bail!("--dt must be a positive number of seconds, got {dt}");
        }
        if self.motor == super::converge::MotorArg::Dcmotor
            && self.mujoco.versions != [crate::mujoco::Version::V4_1]
        {
            bail!("--motor dcmotor is MuJoCo's own DC motor, added in 3.7: give --mujoco 4.1 too");
        }
        let target = match (self.urdf.as_ref().or(self.mjcf.as_ref()), &self.six_dof) {
            (Some(u), _) => Target::Urdf {
                urdf: u.clone(),
                drives: self.drives.clone(),
                trajectory: self.trajectory.clone(),
                model: self.model.clone(),
                settings: UrdfSettings {
                    mjcf: self.mjcf.is_some(),
                    file_gravity: self.mjcf.is_some() && self.gravity.is_none(),
                    dt: self.dt,
                    integrator: self.integrator.integrator(),
                    gravity: self.gravity.unwrap_or(STANDARD_GRAVITY),
                    locks: self.locks.clone(),
                },
            },
            (None, Some(f)) => Target::SixDof {
                params: self.params.clone(),
                six_dof: (f != "default").then(|| PathBuf::from(f)),
                modes: self.mode.modes(),
            },
            (None, None) => Target::Arm {
                params: self.params.clone(),
                bondgraph_params: self.bondgraph_params.clone(),
                modes: self.mode.modes(),
            },
        };
        Ok(Options {
            target,
            tolerances: self.tolerances.clone(),
            motion: self.motion.clone(),
            drive: self.drive,
            comparisons: if self.reference {
                vec![Comparison::Matched, Comparison::Reference]
            } else {
                vec![Comparison::Matched]
            },
            json: self.json.clone(),
            rrd_dir: (!self.no_rrd).then(|| self.rrd_dir.clone()),
            log_hz: self.log_hz,
            plots_dir: (!self.no_plots).then(|| self.plots_dir.clone()),
            shard: self.shard,
            mujoco: self.mujoco.clone(),
            motors: self.motor.form(),
            run: Some(self.run.clone()),
        })
    }
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.to_string())
}

/// The cases of `scenarios` that `o` selects, each with its scenario's
/// index; an unknown motion is an error naming the motions there are.
/// With a shard, the whole selection is the matrix it partitions.
pub fn cases(o: &Options, scenarios: &[Scenario]) -> anyhow::Result<Vec<(usize, verify::Case)>> {
    let mut cases = Vec::new();
    for (k, sc) in scenarios.iter().enumerate() {
        if o.motion != "all" && sc.motion(&o.motion).is_none() {
            let names: Vec<&str> = sc.motions().iter().map(|m| m.0.as_str()).collect();
            bail!(
                "--motion {}: scenario `{}` has the motions {}",
                o.motion,
                sc.name(),
                names.join(", ")
            );
        }
        for c in verify::matrix(sc, &o.comparisons) {
            let drive_ok = match o.drive {
                DriveArg::Closed => c.drive == DriveKind::Closed,
                DriveArg::Open => c.drive == DriveKind::Open,
                DriveArg::All => true,
            };
            if drive_ok && (o.motion == "all" || c.motion == o.motion) {
                cases.push((k, c));
            }
        }
    }
    Ok(cases)
}

/// The message of a recording rate the scenario cannot take, with the
/// flags that change it.
fn rate_error(e: RateError, log_hz: f64) -> anyhow::Error {
    match e {
        RateError::NotPositive(_) => anyhow::anyhow!("--log-hz must be positive, got {log_hz}"),
        RateError::AboveSimulation { rate, .. } => anyhow::anyhow!(
            "--log-hz {log_hz} is above the simulation rate of {rate} Hz (one sample per step is the most a recording holds)"
        ),
        RateError::Budget(b) => anyhow::Error::new(b).context(format!(
            "--log-hz {log_hz}: lower --log-hz or pass --no-rrd"
        )),
    }
}

/// A finished verify: the scenarios, the tolerances, every case with its
/// result (and both engines' samples when kept), the report and where the
/// run went.
pub struct Verified {
    /// The scenarios, each compiled once.
    pub scenarios: Vec<Scenario>,
    /// The tolerances the cases were judged by.
    pub tolerances: crate::harness::compare::Tolerances,
    /// The cases run, each with its scenario's index.
    pub cases: Vec<(usize, verify::Case)>,
    /// Their results, in case order.
    pub results: Vec<CaseResult>,
    /// Both engines' samples per case, in case order, when asked for
    /// (empty otherwise: the command line drops them as each case ends).
    pub traces: Vec<verify::Traces>,
    /// The JSON report, as written to `report.json`.
    pub report: String,
    /// The published run directory, if there is one.
    pub run_dir: Option<PathBuf>,
    /// Pass, or a case failed.
    pub outcome: Outcome,
}

/// Runs the cases in parallel, each writing its recording and plot as it
/// finishes, then the table and the report; publishes the run.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    run(o, ctx, false).map(|v| v.outcome)
}

/// [`exec`], returning everything it computed; `keep_traces` keeps both
/// engines' samples of every case (memory: steps x signals x 2 per case).
/// Stops with [`crate::run::Interrupted`] in its chain once `ctx`'s
/// interrupt is set, removing what it had not published.
pub fn run(o: &Options, ctx: &RunContext, keep_traces: bool) -> anyhow::Result<Verified> {
    // Fail early on an unwritable report path, before minutes of simulation.
    let run = o
        .run
        .as_ref()
        .map(|r| r.create("verify", ctx))
        .transpose()?;
    let in_run = |name: &str| run.as_ref().map(|r| r.join(name));
    let json_stdout = is_stdout(o.json.as_deref());
    let json_path = match &o.json {
        Some(_) if json_stdout => None,
        Some(j) => Some(j.clone()),
        None => in_run("report.json"),
    };
    let json = json_path.as_deref();
    let rrd_path = o
        .rrd_dir
        .as_ref()
        .and_then(|d| d.clone().or_else(|| in_run("rrd")));
    let plots_path = o
        .plots_dir
        .as_ref()
        .and_then(|d| d.clone().or_else(|| in_run("plots")));
    let (rrd_dir, plots_dir) = (rrd_path.as_deref(), plots_path.as_deref());
    if let Some(j) = json {
        check_output_path(j).context("--json")?;
    }
    for (flag, dir) in [("--rrd-dir", rrd_dir), ("--plots-dir", plots_dir)] {
        if let Some(d) = dir {
            check_output_path(&d.join("case")).context(flag)?;
        }
    }
    let versions = o.mujoco.resolve(ctx)?;
    let base = o.target.scenarios(ctx)?;
    let base_names: Vec<String> = base.iter().map(|s| s.name().to_owned()).collect();
    let scenarios = in_versions_with(base, &versions, o.motors, ctx)?;
    let mut tol = tolerances(ctx, o.tolerances.as_deref())?;
    // A user's model may say how far it may depart.
    for sc in &scenarios {
        if let Some(u) = sc.user_model()
            && let Some(table) = &u.file.tolerance
        {
            tol = tol.with_table(table, &u.file.path)?;
            ctx.note(&format!(
                "tolerances of {} from its [tolerance] section: {}",
                u.file.path.display(),
                table.keys().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
    }
    if rrd_dir.is_some() {
        for sc in &scenarios {
            record::check_rate(sc, o.log_hz, &ctx.budget).map_err(|e| rate_error(e, o.log_hz))?;
        }
    }
    let mut cases = cases(o, &scenarios)?;
    let all_cases: Vec<String> = cases.iter().map(|(_, c)| c.to_string()).collect();
    if let Some(shard) = o.shard {
        cases = cases
            .into_iter()
            .enumerate()
            .filter(|(k, _)| shard.takes(*k))
            .map(|(_, c)| c)
            .collect();
        ctx.note(&format!(
            "shard {shard}: {} of the matrix's {} cases",
            cases.len(),
            all_cases.len()
        ));
    }
    // Each case's files staged up front, so the cases write them in
    // parallel as they finish (and drop their samples), and publish
    // together. A case's name holds joint and motion names from the input
    // files: data, never a path (crate::names).
    let mut out = Staging::new(&ctx.cleanup);
    // No output may replace an input or another output (the inputs are all
    // read by now): the report, the manifest and every case's files are
    // claimed before any case runs.
    out.protect(&ctx.input_files());
    if let Some(r) = &run {
        out.claim(&r.join("run.json"), "the run's manifest run.json")?;
    }
    if let Some(j) = json {
        out.claim(j, "--json")?;
    }
    let mut names = crate::names::FileNames::new();
    let staged: Vec<(Option<PathBuf>, Option<PathBuf>)> = cases
        .iter()
        .map(|(_, case)| -> anyhow::Result<_> {
            let case = case.to_string();
            let mut at = |dir: Option<&Path>, ext: &str, what: &str| {
                dir.map(|d| {
                    out.claim(
                        &d.join(names.file_name(&case, ext)),
                        &format!("the {what} of case {case}"),
                    )
                })
                .transpose()
            };
            Ok((
                at(rrd_dir, "rrd", "recording")?,
                at(plots_dir, "png", "plot")?,
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    let work = ctx.begin("verify: cases", Some(cases.len() as u64));
    // A signal now stops the cases in progress (at their next progress
    // check) and starts no new one; the finished ones are kept below. An
    // error in a case starts no new one either.
    let cleanly = StopsCleanly::new(ctx);
    let failed_case = std::sync::atomic::AtomicBool::new(false);
    let shared = verify::SharedRuns::new(&cases);
    let run_one = |k: usize,
                   case: &verify::Case,
                   rrd: &Option<PathBuf>,
                   png: &Option<PathBuf>|
     -> anyhow::Result<(CaseResult, Option<verify::Traces>)> {
        ctx.check_interrupt()?;
        if failed_case.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(NotRun.into());
        }
        let started = std::time::Instant::now();
        let (r, traces) = verify::run_case_shared(&scenarios[k], k, case, &tol, ctx, &shared)
            .with_context(|| format!("case {case}"))?;
        record::write_case_files(
            &scenarios[k],
            &r,
            &traces,
            rrd.as_deref(),
            png.as_deref(),
            o.log_hz,
        )
        .with_context(|| format!("case {case}"))?;
        ctx.item_finished(&format!(
            "case {}: {} in {:.1} s",
            r.name,
            r.verdict(),
            started.elapsed().as_secs_f64()
        ));
        Ok((r, keep_traces.then_some(traces)))
    };
    // Each thread takes the next case in the schedule's order as it comes
    // free (`par_bridge` pulls from one iterator); the outcomes are put
    // back in case order.
    let mut outcomes: Vec<(usize, anyhow::Result<_>)> =
        verify::schedule(&scenarios, &cases, rayon::current_num_threads())
            .into_iter()
            .par_bridge()
            .map(|i| {
                let ((k, case), (rrd, png)) = (&cases[i], &staged[i]);
                (i, run_one(*k, case, rrd, png))
            })
            .inspect(|(_, r)| {
                if r.as_ref()
                    .is_err_and(|e| !is_interrupted(e) && e.downcast_ref::<NotRun>().is_none())
                {
                    failed_case.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .collect();
    outcomes.sort_by_key(|(i, _)| *i);
    let outcomes: Vec<_> = outcomes.into_iter().map(|(_, r)| r).collect();
    drop(cleanly);
    drop(work);
    // Interrupted: the finished cases stay (in case order), the others are
    // listed; any other error is the run's.
    let interrupted = ctx.check_interrupt().is_err();
    let mut done = Vec::with_capacity(outcomes.len());
    let mut unfinished = Vec::new();
    let mut first_error = None;
    for (r, (_, case)) in outcomes.into_iter().zip(&cases) {
        match r {
            Ok(x) => done.push(x),
            Err(e) if is_interrupted(&e) => unfinished.push(case.to_string()),
            Err(e) => {
                if first_error.is_none() && e.downcast_ref::<NotRun>().is_none() {
                    first_error = Some(e);
                }
            }
        }
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    if interrupted && done.is_empty() {
        // Nothing finished: nothing to keep.
        return Err(crate::run::Interrupted.into());
    }
    let incomplete = (!unfinished.is_empty()).then(|| {
        out.release_unwritten();
        serde_json::json!({
            "reason": "interrupted by a signal",
            "finished": done.len(),
            "cases": done.len() + unfinished.len(),
            "not_finished": unfinished,
        })
    });
    let (results, traces): (Vec<CaseResult>, Vec<Option<verify::Traces>>) =
        done.into_iter().unzip();
    let traces: Vec<verify::Traces> = traces.into_iter().flatten().collect();
    // With `--json -` standard output carries the JSON alone; the table goes
    // to standard error.
    let say = |line: &str| ctx.human(json_stdout, line);
    say(verify::table(&results).trim_end());
    let failed: Vec<&CaseResult> = results.iter().filter(|r| !r.pass).collect();
    for r in &failed {
        for line in verify::failure_lines(r) {
            say(&line);
        }
    }
    for r in &results {
        if let Some(v) = &r.limit_violation {
            say(&format!("note {}: {v}", r.name));
        }
        if let Some(v) = &r.diverged {
            let h = r.horizon.map_or("none".to_owned(), |h| format!("{h} s"));
            say(&format!(
                "note {}: the bond graph's open-loop replay stopped: {v} (predictability horizon {h})",
                r.name
            ));
        }
    }
    say(&format!(
        "{} of {} cases pass",
        results.len() - failed.len(),
        results.len()
    ));
    if let Some(i) = &incomplete {
        say(&format!(
            "INCOMPLETE: interrupted after {} of {} cases; the report keeps the finished ones, marked incomplete (\"incomplete\" in report.json), and the version comparison and the diagnosis are not run",
            i["finished"], i["cases"]
        ));
    }
    // The versions against each other: scenario b of version k is
    // scenarios[k * nb + b] (in_versions' order).
    let nb = base_names.len();
    let mut differences = Vec::new();
    for (k, _) in versions
        .iter()
        .enumerate()
        .skip(1)
        .filter(|_| incomplete.is_none())
    {
        for (b, name) in base_names.iter().enumerate() {
            let d = crate::harness::versions::compare(
                name,
                &scenarios[b],
                &scenarios[k * nb + b],
                VERSION_POSES,
                tol.versions.relative.max,
            )
            .with_context(|| format!("comparing the MuJoCo versions on {name}"))?;
            for line in d.lines() {
                say(&line);
            }
            differences.push(d);
        }
    }
    // A user's model that fails: which term of which joint departs, along
    // the motion of the first failing case.
    if let Some(r) = failed.first().filter(|_| incomplete.is_none()) {
        let (k, _) = cases
            .iter()
            .find(|(_, c)| c.to_string() == r.name)
            .expect("a failed case ran");
        let sc = &scenarios[*k];
        if sc.user_model().is_some() {
            match crate::harness::diagnose::diagnose(sc, &r.case.motion, 10, ctx) {
                Ok(d) => {
                    say(&format!(
                        "diagnosis along motion `{}` (armbond diagnose prints the parts and energies):",
                        r.case.motion
                    ));
                    for line in &d.summary {
                        say(&format!("  {line}"));
                    }
                }
                Err(e) => say(&format!("no diagnosis: {e}")),
            }
        }
    }
    let provenance = ctx.provenance();
    let mut report = verify::report_json(&scenarios, &tol, &results, &provenance);
    if !differences.is_empty() {
        report["mujoco_versions"] = serde_json::to_value(&differences)?;
    }
    if let Some(shard) = o.shard {
        report["shard"] = crate::harness::shard::report_entry(shard, &all_cases);
    }
    if let Some(i) = &incomplete {
        report["incomplete"] = i.clone();
        report["pass"] = serde_json::Value::Bool(false);
    }
    let report = serde_json::to_string_pretty(&report)?;
    if let Some(j) = json {
        out.write(j, report.as_bytes())?;
    }
    let pass = failed.is_empty() && differences.iter().all(|d| d.pass) && incomplete.is_none();
    let run_dir = match run {
        Some(run) => {
            let dir = publish_run(
                run,
                out,
                ctx,
                Checks {
                    tolerances: Some(&tol),
                    settings: Some(super::common::settings(&scenarios)),
                    pass: Some(pass),
                },
            )?;
            Some(dir)
        }
        None => {
            out.publish()?;
            None
        }
    };
    if let Some(j) = json {
        say(&format!("wrote {}", j.display()));
    }
    if let Some(dir) = &run_dir {
        say(&format!(
            "run directory {} (run.json: what made these results)",
            dir.display()
        ));
    }
    if json_stdout {
        ctx.out(&report);
    }
    Ok(Verified {
        scenarios,
        tolerances: tol,
        cases,
        results,
        traces,
        report,
        run_dir,
        outcome: if incomplete.is_some() {
            Outcome::Interrupted
        } else {
            Outcome::of(pass)
        },
    })
}

/// A case not started because another failed with an error (the run
/// stops with that error).
#[derive(Debug, thiserror::Error)]
#[error("not run: another case failed with an error")]
struct NotRun;

/// Whether `e` is an interruption ([`crate::run::Interrupted`] in its chain).
/// The engines' and the case's errors carry it transparently, so it is
/// looked for as each of them too.
fn is_interrupted(e: &anyhow::Error) -> bool {
    use crate::harness::{engine::EngineError, verify::VerifyError};
    e.chain().any(|c| {
        c.is::<crate::run::Interrupted>()
            || matches!(
                c.downcast_ref::<EngineError>(),
                Some(EngineError::Interrupted(_))
            )
            || matches!(
                c.downcast_ref::<VerifyError>(),
                Some(VerifyError::Engine(EngineError::Interrupted(_)))
            )
    })
}

/// [`RunContext::stops_cleanly`] set for as long as it lives.
struct StopsCleanly<'a>(&'a RunContext);

impl<'a> StopsCleanly<'a> {
    fn new(ctx: &'a RunContext) -> Self {
        ctx.stops_cleanly
            .store(true, std::sync::atomic::Ordering::SeqCst);
        StopsCleanly(ctx)
    }
}

impl Drop for StopsCleanly<'_> {
    fn drop(&mut self) {
        self.0
            .stops_cleanly
            .store(false, std::sync::atomic::Ordering::SeqCst);
    }
}

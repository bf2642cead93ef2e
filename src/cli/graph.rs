//! `armbond graph`: a bond-graph model file (or the arm's or a URDF's
//! generated graph) shown: elements, bonds with causality, states; its
//! Graphviz DOT; optionally a simulation with its energy ledger, written as
//! CSV and as a rerun recording. Every destination and the run's request
//! are checked before anything is written, and all files are published
//! together at the end.

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::ValueEnum;

use super::Outcome;
use super::common::{check_extension, is_stdout, params, read_robot};
use crate::arm::params::LoadMode;
use crate::bondgraph::run::{self as graph_run, GraphRunError, Request, Stepping};
use crate::bondgraph::{dot, file as model_file, simulate::System};
use crate::harness::scenario::STANDARD_GRAVITY;
use crate::harness::trajectory::default_sweeps;
use crate::output::Staging;
use crate::robot::Integrator;
use crate::robot::bondgraph::RobotGraph;
use crate::run::RunContext;

/// The integrator of `--simulate`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum IntegratorArg {
    /// Classic RK4, fixed step `--dt`.
    Rk4,
    /// Semi-implicit Euler, fixed step `--dt`.
    Euler,
    /// Adaptive Dormand-Prince 5(4) at `--rtol`.
    Dopri5,
}

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file (TOML); or give `--arm MODE` for the arm's own graph.
    pub file: Option<PathBuf>,
    /// Show the bond graph of the built-in arm (parameter file: --params) in this load mode.
    #[arg(long, value_enum, conflicts_with_all = ["file", "urdf"])]
    pub arm: Option<LoadMode>,
    /// Show the bond graph generated for any fixed-base URDF.
    #[arg(long, conflicts_with = "file")]
    pub urdf: Option<PathBuf>,
    /// Drive file for `--urdf`.
    #[arg(long, requires = "urdf")]
    pub drives: Option<PathBuf>,
    /// Parameter file for `--arm` (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long, requires = "arm")]
    pub params: Option<PathBuf>,
    /// Where to write the DOT (default: `results/<file stem>.dot`).
    #[arg(long)]
    pub dot: Option<PathBuf>,
    /// Write the generated graph (--urdf or --arm) as an editable model file with its `[robot]` map: verify it with `verify --urdf R --model FILE`.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Simulate from the file's initial state for this many seconds.
    #[arg(long)]
    pub simulate: Option<f64>,
    /// Integrator for `--simulate`.
    #[arg(long, value_enum, default_value_t = IntegratorArg::Dopri5)]
    pub integrator: IntegratorArg,
    /// Fixed step for RK4 and Euler, s.
    #[arg(long, default_value_t = 1e-4)]
    pub dt: f64,
    /// Relative tolerance for DOPRI5.
    #[arg(long, default_value_t = 1e-10)]
    pub rtol: f64,
    /// Most integration steps `--simulate` may take: fixed-step runs
    /// above it are refused up front, DOPRI5 stops when it is used up.
    #[arg(long, default_value_t = crate::bondgraph::integrate::DEFAULT_MAX_STEPS)]
    pub max_steps: u64,
    /// Input values, `name=value`, repeatable.
    #[arg(long = "input", value_parser = parse_input)]
    pub inputs: Vec<(String, f64)>,
    /// Sample intervals of `--simulate` (the series has one more row, t = 0 included).
    #[arg(long, default_value_t = 1000)]
    pub samples: usize,
    /// Write the run of `--simulate` as CSV: time, every state, every bond's effort and flow, and the ledger, with SI units in the header.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the run of `--simulate` as a rerun recording (one time series per column).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
}

fn parse_input(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("expected name=value, got {s:?}"))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|e| format!("input {name}: {e}"))?;
    Ok((name.trim().to_owned(), v))
}

/// Which graph.
#[derive(Debug, Clone)]
pub enum Subject {
    /// A model file.
    File(PathBuf),
    /// The arm's graph in a mode, from a parameter file.
    Arm(LoadMode, Option<PathBuf>),
    /// A URDF's generated graph, with an optional drive file.
    Urdf(PathBuf, Option<PathBuf>),
}

/// The validated options.
#[derive(Debug)]
pub struct Options {
    /// The graph.
    pub subject: Subject,
    /// The DOT (default: under `results/`).
    pub dot: Option<PathBuf>,
    /// The generated graph as a model file.
    pub export: Option<PathBuf>,
    /// The run, when asked (its limits filled in by [`exec`]).
    pub request: Option<Request>,
    /// Constant inputs, each named once.
    pub inputs: Vec<(String, f64)>,
    /// The run as CSV (`-`: standard output).
    pub csv: Option<PathBuf>,
    /// The run as a recording.
    pub rrd: Option<PathBuf>,
}

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<Options> {
        let subject = match (&self.file, self.arm, &self.urdf) {
            (Some(f), None, None) => Subject::File(f.clone()),
            (None, Some(m), None) => Subject::Arm(m, self.params.clone()),
            (None, None, Some(u)) => Subject::Urdf(u.clone(), self.drives.clone()),
            _ => bail!("give a model file, --arm MODE or --urdf FILE"),
        };
        if self.export.is_some() && matches!(subject, Subject::File(_)) {
            bail!(
                "--export writes a generated graph (--urdf FILE or --arm MODE); a model file is one already"
            );
        }
        if self.simulate.is_none() && (self.csv.is_some() || self.rrd.is_some()) {
            bail!("--csv and --rrd write the run of --simulate: give --simulate SECONDS too");
        }
        if let Some(r) = &self.rrd {
            check_extension(r, "--rrd", "rrd")?;
        }
        let mut seen = std::collections::HashSet::new();
        if let Some((n, _)) = self.inputs.iter().find(|(n, _)| !seen.insert(n.as_str())) {
            bail!("--input {n} is given twice: give each input once");
        }
        let request = self.simulate.map(|t_end| Request {
            t_end,
            samples: self.samples,
            stepping: match self.integrator {
                IntegratorArg::Rk4 => Stepping::Fixed {
                    kind: Integrator::Rk4,
                    dt: self.dt,
                },
                IntegratorArg::Euler => Stepping::Fixed {
                    kind: Integrator::Euler,
                    dt: self.dt,
                },
                IntegratorArg::Dopri5 => Stepping::Adaptive { rtol: self.rtol },
            },
            max_steps: self.max_steps,
            max_values: f64::NAN,
        });
        Ok(Options {
            subject,
            dot: self.dot.clone(),
            export: self.export.clone(),
            request,
            inputs: self.inputs.clone(),
            csv: self.csv.clone(),
            rrd: self.rrd.clone(),
        })
    }
}

/// A run's refusal in the flags' words.
fn run_error(e: GraphRunError) -> anyhow::Error {
    use GraphRunError as E;
    match e {
        E::Duration(t) => anyhow::anyhow!("--simulate needs a positive duration, got {t}"),
        E::NoSamples => anyhow::anyhow!("--samples must be at least 1"),
        E::TooManyValues {
            samples,
            columns,
            values,
            allowed,
        } => anyhow::anyhow!(
            "--samples {samples} with about {columns} columns is {values:.3e} values, above the budget of {allowed:.3e}: take fewer samples, or pass --budget-scale to raise it"
        ),
        E::Step(dt) => anyhow::anyhow!("--dt must be a positive number of seconds, got {dt}"),
        E::TooManySteps {
            t_end,
            dt,
            steps,
            max_steps,
        } => anyhow::anyhow!(
            "--simulate {t_end} at --dt {dt} is {steps:.3e} steps, above the budget of {max_steps} (--max-steps): shorten the run, lengthen the step, or raise the budget"
        ),
        E::Unstable { check, scheme } => anyhow::anyhow!(
            "{} (at the initial state; or use --integrator dopri5)",
            check.explain(scheme)
        ),
        E::Integrate(i @ crate::bondgraph::integrate::IntegrateError::StepBudget { .. }) => {
            anyhow::Error::new(i).context("--max-steps")
        }
        other => other.into(),
    }
}

/// The comment at the top of an exported model file: what wrote it and how
/// to verify it.
fn export_header(o: &Options, ctx: &RunContext) -> Vec<String> {
    let verify = match &o.subject {
        Subject::Urdf(u, d) => format!(
            "armbond verify --urdf {}{} --model <this file>",
            u.display(),
            d.as_ref()
                .map_or(String::new(), |d| format!(" --drives {}", d.display()))
        ),
        Subject::Arm(mode, _) => format!(
            "armbond verify --urdf urdf/picking_arm_{mode}.urdf --drives urdf/picking_arm_drives.toml --model <this file>"
        ),
        Subject::File(_) => String::new(),
    };
    vec![
        format!(
            "The bond graph armbond {} generates for this robot, written as a model file",
            env!("CARGO_PKG_VERSION")
        ),
        format!("by: {}", ctx.command_line_text()),
        "Elements, bonds and displacements are the generated graph's, in its order; the numbers".into(),
        "are named parameters (masses, principal moments, motor constants, gear ratios, damping, g);".into(),
        "the kinematic moduli are the joint angles' expressions with the geometry as numbers,".into(),
        "each body's world rotation a definition R_<body>_<row><column>, other shared terms k<n>.".into(),
        "Docs: docs/model-file.md. Verify it (it agrees to round-off as written):".into(),
        format!("  {verify}"),
    ]
}

/// Shows the graph, writes its DOT, and runs it when asked.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    // `--csv -` sends the series to standard output and everything else
    // printed here to standard error.
    let csv_stdout = is_stdout(o.csv.as_deref());
    let info = |text: &str| ctx.human(csv_stdout, text.trim_end_matches('\n'));
    let mut out = Staging::new(&ctx.cleanup);
    let csv_path = match &o.csv {
        Some(p) if !csv_stdout => Some(out.path(p)?),
        _ => None,
    };
    let rrd_path = o.rrd.as_deref().map(|p| out.path(p)).transpose()?;
    let export_path = o.export.as_deref().map(|p| out.path(p)).transpose()?;
    let robot_graph: RobotGraph;
    let mf;
    let (model, initial, label, domains, generated): (
        &crate::bondgraph::Model,
        Vec<f64>,
        String,
        _,
        Option<&RobotGraph>,
    ) = match &o.subject {
        Subject::File(f) => {
            let s = ctx.read("model", f, model_file::MAX_FILE_BYTES)?;
            mf = model_file::parse(&s.text, s.path())?;
            (
                &mf.model,
                mf.initial.clone(),
                f.display().to_string(),
                Some(&mf),
                None,
            )
        }
        Subject::Arm(mode, params_path) => {
            let p = params(ctx, params_path.as_deref())?;
            robot_graph = crate::arm::bondgraph::for_mode(&p, *mode)?;
            let x0 = robot_graph.rest_state(&[p.joint5.start, p.joint6.start]);
            info(&robot_graph.describe());
            (
                &robot_graph.model,
                x0,
                format!("arm {} ({mode})", p.name),
                None,
                Some(&robot_graph),
            )
        }
        Subject::Urdf(u, drives) => {
            // The generated graph alone: no MuJoCo model, no controller and
            // no verify step check (the run below checks its own step).
            let robot = read_robot(ctx, u, drives.as_deref())?;
            let x0 = default_sweeps(&robot)[0].1.start();
            robot_graph = RobotGraph::build(robot, STANDARD_GRAVITY)?;
            ctx.compiled(&format!("bond graph {}", u.display()));
            info(&robot_graph.describe());
            (
                &robot_graph.model,
                robot_graph.rest_state(&x0),
                format!("robot {}", u.display()),
                None,
                Some(&robot_graph),
            )
        }
    };
    info(&graph_run::describe(model, &label, &initial));
    // No output may replace an input or another output.
    out.protect(&ctx.input_files());
    let outputs = [
        (o.csv.as_deref().filter(|_| !csv_stdout), "--csv"),
        (o.rrd.as_deref(), "--rrd"),
        (o.export.as_deref(), "--export"),
    ];
    for (path, flag) in outputs {
        if let Some(p) = path {
            out.claim(p, flag)?;
        }
    }
    if let (Some(p), Some(generated)) = (&export_path, generated) {
        let text = crate::robot::export::export(generated, &export_header(o, ctx))?;
        crate::output::write_atomic(p, text.as_bytes())?;
    }
    let dot_path = match &o.dot {
        Some(p) => p.to_owned(),
        None => Path::new("results").join(match &o.subject {
            Subject::File(f) | Subject::Urdf(f, _) => crate::names::file_name(
                &f.file_stem()
                    .map_or("model".into(), |s| s.to_string_lossy()),
                "dot",
            ),
            Subject::Arm(mode, _) => format!("arm_{mode}.dot"),
        }),
    };
    out.claim(&dot_path, "--dot")?;
    out.write(&dot_path, dot::to_dot(model).as_bytes())?;
    if let Some(req) = &o.request {
        let req = Request {
            max_values: ctx.budget.recorded_values(),
            ..req.clone()
        };
        let mut sys = match domains {
            Some(mf) => mf.system(),
            None => System::new(model),
        };
        graph_run::set_inputs(&mut sys, &o.inputs).map_err(run_error)?;
        // A declared input neither given nor driven by a waveform is held
        // at 0: say so, it is rarely what was meant.
        for (k, name) in model.graph().inputs().iter().enumerate() {
            if !sys.is_driven(k) && !o.inputs.iter().any(|(n, _)| n == name) {
                ctx.warn(&format!(
                    "input `{name}` is not given: held at 0 for the whole run (pass --input {name}=VALUE)"
                ));
            }
        }
        let domain_of = |b: crate::bondgraph::graph::BondId| {
            domains.and_then(|mf| mf.domains.get(b.index()).copied().flatten())
        };
        let run = graph_run::run(&mut sys, &initial, &req, &domain_of).map_err(run_error)?;
        let last = run.series.rows.last().expect("at least two samples");
        info(&format!(
            "simulated {} s with {} ({} samples):",
            req.t_end,
            run.scheme,
            run.series.rows.len()
        ));
        for (k, c) in run.series.columns.iter().enumerate() {
            if let Some(name) = c.name.strip_prefix("state.") {
                info(&format!("  {name:<16} {:>16.9e} {}", last[k], c.unit));
            }
        }
        info(&run.ledger.to_string());
        if csv_stdout {
            ctx.out(run.series.to_csv().trim_end_matches('\n'));
        }
        if let Some(p) = &csv_path {
            crate::output::write_atomic(p, run.series.to_csv().as_bytes())?;
        }
        if let Some(p) = &rrd_path {
            crate::harness::record::record_series(&run.series, &label, p)?;
        }
    } else if !o.inputs.is_empty() {
        bail!("--input sets an input of the run of --simulate: give --simulate SECONDS too");
    }
    let written: Vec<String> = out.finals().map(|p| p.display().to_string()).collect();
    out.publish()?;
    for p in written {
        info(&format!("wrote {p}"));
    }
    Ok(Outcome::Pass)
}

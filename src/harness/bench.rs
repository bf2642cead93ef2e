//! Side-by-side timing of MuJoCo and the bond graph on the same robots, in
//! one run, so the ratios mean something on a shared machine.
//!
//! Every figure is the median over batches of the time per call, the two
//! engines measured in alternating batches (drift on a noisy machine then
//! hits both alike), each batch at most 1000 steps from the same pose
//! under the same held commands. Measured:
//!
//! - the bare step (`mj_step` against the bond graph's integrator step),
//!   RK4 and semi-implicit Euler: the figure a sceptic picks;
//! - evaluate + step, what the harness pays per logged step;
//! - a whole closed-loop case (the arm's 12 s `both` motion);
//! - serial chains of `n` identical links, RK4, and the exponent of a
//!   least-squares fit `t ~ n^k` for each engine.

use std::time::{Duration, Instant};

use serde::Serialize;

use super::bondgraph_engine::{BondGraphEngine, Scheme, robot_dissipators};
use super::engine::{self, Drive, Engine, EngineError};
use super::mujoco_engine::MujocoEngine;
use super::scenario::Scenario;
use crate::bondgraph::Execution;
use crate::robot::bondgraph::RobotGraph;
use crate::robot::{Integrator, Robot, SimOptions};
use crate::run::RunContext;

/// Any error a model's set-up gives, kept as the source.
pub type BuildError = Box<dyn std::error::Error + Send + Sync>;

/// An error while benchmarking.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// An engine failed.
    #[error("{model}: {source}")]
    Engine {
        /// The model.
        model: String,
        /// What failed.
        source: EngineError,
    },
    /// A model could not be built.
    #[error("{model}: {source}")]
    Build {
        /// The model.
        model: String,
        /// Why.
        source: BuildError,
    },
    /// A thread pool for a one-thread timing could not be made.
    #[error("a one-thread pool for the timing: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
    /// A scenario has no motion of that name.
    #[error("{model}: no motion `{motion}`")]
    NoMotion {
        /// The case.
        model: String,
        /// The motion asked for.
        motion: String,
    },
}

impl BenchError {
    /// A build failure of `model`.
    fn build(model: &str) -> impl Fn(BuildError) -> BenchError + Copy + '_ {
        move |source| BenchError::Build {
            model: model.to_owned(),
            source,
        }
    }

    /// An engine failure on `model`.
    fn engine(model: &str) -> impl Fn(EngineError) -> BenchError + Copy + '_ {
        move |source| BenchError::Engine {
            model: model.to_owned(),
            source,
        }
    }
}

/// One timing of both engines on one model.
#[derive(Debug, Clone, Serialize)]
pub struct StepTiming {
    /// The model.
    pub model: String,
    /// Its joints.
    pub joints: usize,
    /// `rk4` or `euler`.
    pub integrator: &'static str,
    /// MuJoCo, microseconds per call.
    pub mujoco_us: f64,
    /// The bond graph, microseconds per call.
    pub bondgraph_us: f64,
    /// `bondgraph_us / mujoco_us`.
    pub ratio: f64,
    /// The bond graph's instructions run by the interpreter instead of
    /// native code (the same bits), microseconds per call: bare steps only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interpreted_us: Option<f64>,
}

/// One row of the scaling study (RK4 bare step).
#[derive(Debug, Clone, Serialize)]
pub struct ScalingRow {
    /// Links in the chain.
    pub n: usize,
    /// MuJoCo, microseconds per step.
    pub mujoco_us: f64,
    /// The bond graph, microseconds per step (the form the compiler keeps).
    pub bondgraph_us: f64,
    /// `bondgraph_us / mujoco_us`.
    pub ratio: f64,
    /// The form the compiler kept: `dense` or `sparse`.
    pub form: &'static str,
    /// The bond graph with its implicit system dense, microseconds per
    /// step (timed against the sparse form, alternating).
    pub dense_us: f64,
    /// The same, sparse.
    pub sparse_us: f64,
}

/// Fitted exponents `k` of `t ~ n^k`.
#[derive(Debug, Clone, Serialize)]
pub struct Exponents {
    /// MuJoCo.
    pub mujoco: f64,
    /// The bond graph, in the form the compiler keeps.
    pub bondgraph: f64,
    /// The bond graph, dense form.
    pub dense: f64,
    /// The bond graph, sparse form.
    pub sparse: f64,
}

/// A whole case, each engine alone.
#[derive(Debug, Clone, Serialize)]
pub struct CaseTiming {
    /// The scenario and motion.
    pub case: String,
    /// Steps of the case.
    pub steps: usize,
    /// MuJoCo, seconds.
    pub mujoco_s: f64,
    /// The bond graph, seconds.
    pub bondgraph_s: f64,
    /// `bondgraph_s / mujoco_s`.
    pub ratio: f64,
}

/// A scheme that is not a robot's own (RK4's companion, the semi-implicit
/// Euler) and failed from the held pose, so it was not timed.
#[derive(Debug, Clone, Serialize)]
pub struct Untimed {
    /// The robot.
    pub model: String,
    /// The scheme, as in [`StepTiming::integrator`].
    pub integrator: &'static str,
    /// The engine's error.
    pub reason: String,
}

/// Everything one `bench` run measured.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Bare steps.
    pub steps: Vec<StepTiming>,
    /// Evaluate (log a sample), then step.
    pub evaluate_step: Vec<StepTiming>,
    /// Schemes tried beside a robot's own and not timed, with why.
    pub untimed: Vec<Untimed>,
    /// Whole cases.
    pub cases: Vec<CaseTiming>,
    /// Serial chains, RK4 bare step.
    pub scaling: Vec<ScalingRow>,
    /// Fitted exponents over the chains.
    pub exponents: Exponents,
    /// `verify` on the arm's matrix, with its phases and parallel speed-up.
    pub verify: Option<VerifyTiming>,
    /// Sweep throughput.
    pub sweep: Option<SweepTiming>,
    /// Logical CPUs of the machine.
    pub cpus: usize,
    /// The MuJoCo version timed, e.g. `2.2.2`.
    pub mujoco: String,
}

/// A robot to time: a name, the robot and its simulation options.
pub struct Subject {
    /// Name in the report.
    pub name: String,
    /// The robot (both engines are built from it).
    pub robot: Robot,
    /// Step, integrator (replaced per measurement), gravity.
    pub options: SimOptions,
    /// The MuJoCo version timed.
    pub mujoco: crate::mujoco::Version,
}

/// How long each engine is timed per measurement.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Batches per engine (the median is reported).
    pub batches: usize,
    /// Duration of one batch.
    pub batch: Duration,
}

impl Budget {
    /// About 0.4 s per engine and measurement.
    pub const DEFAULT: Budget = Budget {
        batches: 11,
        batch: Duration::from_millis(35),
    };
    /// About 0.05 s: for tests.
    pub const QUICK: Budget = Budget {
        batches: 3,
        batch: Duration::from_millis(5),
    };
}

/// Serial chains of `n` identical links: hinges alternating about z and y,
/// 0.1 m apart, 0.5 kg links with their centre of mass mid-link (the
/// scaling study's robot).
pub fn chain_urdf(n: usize) -> String {
    let mut s = format!(r#"<robot name="chain{n}"><link name="l0"/>"#);
    for k in 1..=n {
        let axis = if k % 2 == 0 { "0 1 0" } else { "0 0 1" };
        let origin = if k == 1 { "0 0 0" } else { "0.1 0 0" };
        s.push_str(&format!(
            r#"<joint name="j{k}" type="revolute"><parent link="l{}"/><child link="l{k}"/><origin xyz="{origin}"/><axis xyz="{axis}"/><limit lower="-3" upper="3" effort="100" velocity="10"/></joint><link name="l{k}"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/><inertia ixx="1e-3" iyy="2e-3" izz="2e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>"#,
            k - 1
        ));
    }
    s.push_str("</robot>");
    s
}

/// Median time per call, in microseconds, of each of `fs` timed in
/// alternating batches (one of each in turn); `reset` runs before each
/// batch, outside the timing.
fn alternating<const N: usize>(
    budget: Budget,
    mut fs: [&mut dyn FnMut() -> Result<(), EngineError>; N],
    reset: &mut dyn FnMut() -> Result<(), EngineError>,
) -> Result<[f64; N], EngineError> {
    // Calls per batch, from a short trial of each.
    let mut calls = [0u64; N];
    for (f, c) in fs.iter_mut().zip(&mut calls) {
        reset()?;
        let t0 = Instant::now();
        let mut k = 0u64;
        while t0.elapsed() < budget.batch / 4 {
            f()?;
            k += 1;
        }
        *c = (4 * k).max(10);
    }
    // A batch is at most MAX_BATCH_STEPS steps from the reset pose, so the
    // motion stays bounded (a torque held for a long time spins an arm up
    // until a step goes unstable); more, shorter batches fill the budget.
    let most = calls.iter().copied().max().unwrap_or(10);
    let batches = budget.batches * (most.div_ceil(MAX_BATCH_STEPS) as usize).clamp(1, 20);
    let mut times = [(); N].map(|_| Vec::with_capacity(batches));
    for _ in 0..batches {
        for ((f, &n), t) in fs.iter_mut().zip(&calls).zip(&mut times) {
            let n = n.min(MAX_BATCH_STEPS);
            reset()?;
            let t0 = Instant::now();
            for _ in 0..n {
                f()?;
            }
            t.push(t0.elapsed().as_secs_f64() * 1e6 / n as f64);
        }
    }
    Ok(times.map(|mut t| median(&mut t)))
}

/// Steps per timed batch, at most: 1 s of motion at the default step.
const MAX_BATCH_STEPS: u64 = 1000;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A scheme's name in the report.
fn scheme_name(integrator: Integrator) -> &'static str {
    match integrator {
        Integrator::Rk4 => "rk4",
        Integrator::Euler => "euler",
        Integrator::LinearlyImplicitEuler => "linearly-implicit-euler",
    }
}

/// Times the bare step and evaluate+step of both engines on one robot,
/// `implicit` (joint indices) taken implicitly by the linearly implicit
/// Euler.
pub fn time_subject(
    s: &Subject,
    integrator: Integrator,
    implicit: &[usize],
    budget: Budget,
) -> Result<(StepTiming, StepTiming), BenchError> {
    let fail = BenchError::build(&s.name);
    let engine_err = BenchError::engine(&s.name);
    let options = SimOptions {
        integrator,
        implicit: implicit.to_vec(),
        ..s.options.clone()
    };
    let xml = crate::robot::mjcf::write(&s.robot, &options);
    let model = crate::robot::mjcf::load(&s.robot, &xml, &format!("{}.xml", s.name), s.mujoco)
        .map_err(|e| fail(e.into()))?;
    let mut graph =
        RobotGraph::build(s.robot.clone(), options.gravity).map_err(|e| fail(e.into()))?;
    // Native code from the first run (what a long run settles into; made
    // by the default only after NATIVE_AFTER runs, which a batch of a
    // large robot's steps may not reach), and the same graph run by the
    // interpreter, the reference the native code reproduces bit for bit.
    graph.model.set_execution(Execution::Native { after: 0 });
    let mut by_interpreter = graph.clone();
    by_interpreter.model.set_execution(Execution::Interpreted);
    let mut mj = MujocoEngine::new(&model, &s.robot).map_err(engine_err)?;
    fn bond_graph<'g>(
        graph: &'g RobotGraph,
        options: &SimOptions,
    ) -> Result<BondGraphEngine<'g>, EngineError> {
        let e = BondGraphEngine::new(graph, Scheme::Fixed(options.integrator), options.timestep)?;
        match options.implicit.is_empty() {
            true => Ok(e),
            false => e.implicit(robot_dissipators(graph, &options.implicit)?),
        }
    }
    let mut bg = bond_graph(&graph, &options).map_err(engine_err)?;
    let mut interpreted = bond_graph(&by_interpreter, &options).map_err(engine_err)?;
    if !implicit.is_empty() {
        mj = mj.stepping_implicit(implicit).map_err(engine_err)?;
    }
    let (q0, u) = held_pose(&s.robot);
    let name = scheme_name(integrator);
    let timing = |(m, b): (f64, f64)| StepTiming {
        model: s.name.clone(),
        joints: s.robot.joints.len(),
        integrator: name,
        mujoco_us: m,
        bondgraph_us: b,
        ratio: b / m,
        interpreted_us: None,
    };
    let mj_cell = std::cell::RefCell::new(&mut mj);
    let bg_cell = std::cell::RefCell::new(&mut bg);
    let interp_cell = std::cell::RefCell::new(&mut interpreted);
    let mut reset = || -> Result<(), EngineError> {
        mj_cell.borrow_mut().reset(&q0)?;
        bg_cell.borrow_mut().reset(&q0)?;
        interp_cell.borrow_mut().reset(&q0)
    };
    let [mj_us, bg_us, interpreted_us] = alternating(
        budget,
        [
            &mut || mj_cell.borrow_mut().step(&u),
            &mut || bg_cell.borrow_mut().step(&u),
            &mut || interp_cell.borrow_mut().step(&u),
        ],
        &mut reset,
    )
    .map_err(engine_err)?;
    let [mj_logged, bg_logged] = alternating(
        budget,
        [
            &mut || {
                let mut e = mj_cell.borrow_mut();
                e.evaluate(&u)?;
                e.step(&u)
            },
            &mut || {
                let mut e = bg_cell.borrow_mut();
                e.evaluate(&u)?;
                e.step(&u)
            },
        ],
        &mut reset,
    )
    .map_err(engine_err)?;
    let bare = StepTiming {
        interpreted_us: Some(interpreted_us),
        ..timing((mj_us, bg_us))
    };
    Ok((bare, timing((mj_logged, bg_logged))))
}

/// Times one whole closed-loop case of a scenario, each engine alone
/// (median of three runs), on the scenario's compiled models.
pub fn time_case(
    scenario: &Scenario,
    motion: &str,
    ctx: &RunContext,
) -> Result<CaseTiming, BenchError> {
    let name = format!("{}-{motion}-closed", scenario.name());
    let engine_err = BenchError::engine(&name);
    let trajectory = scenario
        .motion(motion)
        .ok_or_else(|| BenchError::NoMotion {
            model: name.clone(),
            motion: motion.to_owned(),
        })?;
    let steps = scenario.steps(trajectory);
    let drive = Drive::Closed {
        trajectory,
        controller: scenario.controller(),
    };
    let mut mj = scenario.mujoco_engine().map_err(engine_err)?;
    let mut bg = scenario
        .bondgraph_engine(Scheme::Fixed(scenario.options().integrator))
        .map_err(engine_err)?;
    let run = |e: &mut dyn Engine| -> Result<f64, EngineError> {
        let t0 = Instant::now();
        engine::run_drive(e, &drive, steps, 1, ctx)?;
        Ok(t0.elapsed().as_secs_f64())
    };
    let (mut tm, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        tm.push(run(&mut mj).map_err(engine_err)?);
        tb.push(run(&mut bg).map_err(engine_err)?);
    }
    let (m, b) = (median(&mut tm), median(&mut tb));
    Ok(CaseTiming {
        case: name.clone(),
        steps,
        mujoco_s: m,
        bondgraph_s: b,
        ratio: b / m,
    })
}

/// The exponent `k` of a least-squares fit `ln t = c + k ln n`.
pub fn fit_exponent(points: &[(f64, f64)]) -> f64 {
    let m = points.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for &(n, t) in points {
        let (x, y) = (n.ln(), t.ln());
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    (m * sxy - sx * sy) / (m * sxx - sx * sx)
}

/// The pose and held commands every bare-step timing starts from: each joint
/// at 0.2 (clamped to its limits), a twentieth of its effort limit held (or
/// 1 V for a drive, 0 with no limit): a moving arm.
fn held_pose(robot: &Robot) -> (Vec<f64>, Vec<f64>) {
    let q0: Vec<f64> = robot
        .joints
        .iter()
        .map(|j| j.limits.map_or(0.2, |(lo, hi)| (0.2f64).clamp(lo, hi)))
        .collect();
    let u: Vec<f64> = robot
        .joints
        .iter()
        .map(|j| match (&j.drive, j.effort) {
            (Some(_), _) => 1.0,
            (None, Some(e)) => 0.05 * e,
            (None, None) => 0.0,
        })
        .collect();
    (q0, u)
}

/// The bond graph's RK4 bare step with its implicit system dense against
/// sparse, alternating, from the same pose under the same held torques:
/// which form the compiler keeps, and each one's microseconds.
fn time_forms(s: &Subject, budget: Budget) -> Result<(&'static str, f64, f64), BenchError> {
    use crate::bondgraph::SystemForm;
    let fail = BenchError::build(&s.name);
    let engine_err = BenchError::engine(&s.name);
    let graph =
        RobotGraph::build(s.robot.clone(), s.options.gravity).map_err(|e| fail(e.into()))?;
    let kept = if graph.model.program_stats().sparse {
        "sparse"
    } else {
        "dense"
    };
    // Native from the first run, as in `time_subject`.
    let compile = |form| {
        let mut g = graph.with_system_form(form).map_err(|e| fail(e.into()))?;
        g.model.set_execution(Execution::Native { after: 0 });
        Ok::<_, BenchError>(g)
    };
    let (dense, sparse) = (compile(SystemForm::Dense)?, compile(SystemForm::Sparse)?);
    let scheme = Scheme::Fixed(Integrator::Rk4);
    let mut a = BondGraphEngine::new(&dense, scheme, s.options.timestep).map_err(engine_err)?;
    let mut b = BondGraphEngine::new(&sparse, scheme, s.options.timestep).map_err(engine_err)?;
    let (q0, u) = held_pose(&s.robot);
    let a_cell = std::cell::RefCell::new(&mut a);
    let b_cell = std::cell::RefCell::new(&mut b);
    let [d, sp] = alternating(
        budget,
        [&mut || a_cell.borrow_mut().step(&u), &mut || {
            b_cell.borrow_mut().step(&u)
        }],
        &mut || {
            a_cell.borrow_mut().reset(&q0)?;
            b_cell.borrow_mut().reset(&q0)
        },
    )
    .map_err(engine_err)?;
    Ok((kept, d, sp))
}

/// Times the subjects (both integrators), the case, and the chains (in
/// MuJoCo `mujoco`), saying what it times as a note to `ctx`.
pub fn run(
    subjects: &[Subject],
    case: Option<(&Scenario, &str)>,
    chains: &[usize],
    chain_step: f64,
    mujoco: crate::mujoco::Version,
    budget: Budget,
    ctx: &RunContext,
) -> Result<BenchReport, BenchError> {
    let mut steps = Vec::new();
    let mut evaluate_step = Vec::new();
    let mut untimed = Vec::new();
    for s in subjects {
        // The robot's own scheme (its scenario's choice, as `verify` steps
        // it) is timed, and a failure is the bench's; where that is RK4,
        // the semi-implicit Euler is timed beside it if it holds from the
        // held pose at the step (a light finger may not), else noted.
        // Where the scenario chose the linearly implicit Euler (RK4
        // unstable at the step), that scheme alone, with its joints.
        let own = s.options.integrator;
        let schemes: &[Integrator] = match own {
            Integrator::Rk4 => &[Integrator::Rk4, Integrator::Euler],
            _ => std::slice::from_ref(&s.options.integrator),
        };
        for &integrator in schemes {
            let implicit = match integrator {
                Integrator::LinearlyImplicitEuler => &s.options.implicit[..],
                _ => &[],
            };
            ctx.info(&format!("timing {} {integrator}", s.name));
            match time_subject(s, integrator, implicit, budget) {
                Ok((bare, logged)) => {
                    steps.push(bare);
                    evaluate_step.push(logged);
                }
                Err(BenchError::Engine { source, .. }) if integrator != own => {
                    untimed.push(Untimed {
                        model: s.name.clone(),
                        integrator: scheme_name(integrator),
                        reason: source.to_string(),
                    });
                }
                Err(e) => return Err(e),
            }
        }
    }
    let mut cases = Vec::new();
    if let Some((scenario, motion)) = case {
        ctx.info(&format!("timing {} {motion} case", scenario.name()));
        cases.push(time_case(scenario, motion, ctx)?);
    }
    let mut scaling = Vec::new();
    for &n in chains {
        ctx.info(&format!("timing chain{n}"));
        let text = chain_urdf(n);
        let robot =
            Robot::from_urdf_str(&text, std::path::Path::new("chain.urdf"), None).map_err(|e| {
                BenchError::Build {
                    model: format!("chain{n}"),
                    source: e.into(),
                }
            })?;
        let subject = Subject {
            mujoco,
            name: format!("chain{n}"),
            options: SimOptions {
                model_name: format!("chain{n}"),
                timestep: chain_step,
                integrator: Integrator::Rk4,
                gravity: super::scenario::STANDARD_GRAVITY,
                implicit: Vec::new(),
            },
            robot,
        };
        let (bare, _) = time_subject(&subject, Integrator::Rk4, &[], budget)?;
        let (form, dense_us, sparse_us) = time_forms(&subject, budget)?;
        scaling.push(ScalingRow {
            n,
            mujoco_us: bare.mujoco_us,
            bondgraph_us: bare.bondgraph_us,
            ratio: bare.ratio,
            form,
            dense_us,
            sparse_us,
        });
    }
    let fit = |f: fn(&ScalingRow) -> f64| {
        fit_exponent(
            &scaling
                .iter()
                .map(|r| (r.n as f64, f(r)))
                .collect::<Vec<_>>(),
        )
    };
    let exponents = Exponents {
        mujoco: fit(|r| r.mujoco_us),
        bondgraph: fit(|r| r.bondgraph_us),
        dense: fit(|r| r.dense_us),
        sparse: fit(|r| r.sparse_us),
    };
    Ok(BenchReport {
        steps,
        evaluate_step,
        untimed,
        cases,
        scaling,
        exponents,
        verify: None,
        sweep: None,
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        mujoco: mujoco.to_string(),
    })
}

/// The report as text tables.
pub fn table(r: &BenchReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    for (title, rows) in [
        (
            "bare step (bond graph: native code; interpreter: the same bits)",
            &r.steps,
        ),
        (
            "evaluate + step (what the harness pays per logged step)",
            &r.evaluate_step,
        ),
    ] {
        let _ = writeln!(s, "{title}, microseconds per call:");
        // The name columns as wide as their longest entry.
        let wide = |f: fn(&StepTiming) -> usize, head: &str| {
            rows.iter().map(f).max().unwrap_or(0).max(head.len())
        };
        let m = wide(|t| t.model.chars().count(), "model");
        let i = wide(|t| t.integrator.len(), "step");
        // The interpreter's column where the rows have it (bare steps).
        let interp = rows.iter().any(|t| t.interpreted_us.is_some());
        let head = if interp { " interpreter" } else { "" };
        let _ = writeln!(
            s,
            "  {:<m$} {:>6} {:<i$} {:>10} {:>11} {:>7}{head}",
            "model", "joints", "step", "MuJoCo", "bond graph", "ratio"
        );
        for t in rows.iter() {
            let extra = match t.interpreted_us {
                Some(v) if interp => format!(" {v:>11.3}"),
                _ => String::new(),
            };
            let _ = writeln!(
                s,
                "  {:<m$} {:>6} {:<i$} {:>10.3} {:>11.3} {:>7.3}{extra}",
                t.model, t.joints, t.integrator, t.mujoco_us, t.bondgraph_us, t.ratio
            );
        }
    }
    for u in &r.untimed {
        let _ = writeln!(s, "{} {}: not timed ({})", u.model, u.integrator, u.reason);
    }
    for c in &r.cases {
        let _ = writeln!(
            s,
            "whole case {} ({} steps): MuJoCo {:.3} s, bond graph {:.3} s, ratio {:.3}",
            c.case, c.steps, c.mujoco_s, c.bondgraph_s, c.ratio
        );
    }
    if !r.scaling.is_empty() {
        let _ = writeln!(s, "serial chains, RK4 bare step, microseconds:");
        let _ = writeln!(
            s,
            "  {:>4} {:>10} {:>11} {:>7} {:>6} {:>10} {:>10}",
            "n", "MuJoCo", "bond graph", "ratio", "kept", "dense", "sparse"
        );
        for row in &r.scaling {
            let _ = writeln!(
                s,
                "  {:>4} {:>10.3} {:>11.3} {:>7.3} {:>6} {:>10.3} {:>10.3}",
                row.n,
                row.mujoco_us,
                row.bondgraph_us,
                row.ratio,
                row.form,
                row.dense_us,
                row.sparse_us
            );
        }
        let _ = writeln!(
            s,
            "  fitted exponent t ~ n^k: MuJoCo {:.2}, bond graph {:.2} (dense form {:.2}, sparse form {:.2})",
            r.exponents.mujoco, r.exponents.bondgraph, r.exponents.dense, r.exponents.sparse
        );
    }
    s
}

/// `verify` on a case matrix, timed: each phase summed over the cases run
/// one after the other, then the whole matrix again on every core.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyTiming {
    /// Cases in the matrix.
    pub cases: usize,
    /// MuJoCo's runs, s (serial sum).
    pub mujoco_s: f64,
    /// The bond graph's runs, s.
    pub bondgraph_s: f64,
    /// Comparison and round-off classification, s.
    pub compare_s: f64,
    /// Writing the recordings at 50 Hz, s.
    pub record_s: f64,
    /// Drawing the plots, s.
    pub plot_s: f64,
    /// `(compare + record) / (mujoco + bondgraph)`: what verification adds
    /// to the engines' own time at the default recording rate (plots apart).
    pub overhead: f64,
    /// Wall time of the matrix on one thread, s.
    pub serial_s: f64,
    /// Wall time on every core, s.
    pub parallel_s: f64,
    /// Threads of the parallel run.
    pub threads: usize,
    /// `serial_s / parallel_s`.
    pub speedup: f64,
}

/// A sweep's throughput: configurations (each a 12 s run of the bond
/// graph) per second, on one thread and on every core.
#[derive(Debug, Clone, Serialize)]
pub struct SweepTiming {
    /// Configurations.
    pub configurations: usize,
    /// Per second on one thread.
    pub serial_per_s: f64,
    /// Per second on every core.
    pub parallel_per_s: f64,
    /// Threads of the parallel run.
    pub threads: usize,
    /// `parallel_per_s / serial_per_s`.
    pub speedup: f64,
    /// Lanes of the batched runs: configurations stepped side by side.
    pub lanes: usize,
    /// Per second on one thread, batched (`armbond sweep`'s way).
    pub batched_serial_per_s: f64,
    /// Per second on every core, batched.
    pub batched_parallel_per_s: f64,
    /// `batched_serial_per_s / serial_per_s`: what batching gains per core.
    pub batched_gain: f64,
}

/// Times `verify` on every matched case of `scenarios` (recordings at
/// 50 Hz and plots into a temporary directory, removed after).
pub fn time_verify(
    scenarios: &[Scenario],
    tolerances: &super::compare::Tolerances,
    ctx: &RunContext,
) -> Result<VerifyTiming, BenchError> {
    use super::verify::{self, Comparison};
    use rayon::prelude::*;
    let fail = BenchError::build("verify matrix");
    let dir = std::env::temp_dir().join(format!("armbond-bench-verify-{}", std::process::id()));
    let cases: Vec<(usize, verify::Case)> = scenarios
        .iter()
        .enumerate()
        .flat_map(|(k, s)| {
            verify::matrix(s, &[Comparison::Matched])
                .into_iter()
                .map(move |c| (k, c))
        })
        .collect();
    // One case as `verify` runs it: the case, its recording, its plot.
    // MuJoCo's closed-loop run of a motion shared by its cases, as verify
    // shares it.
    let one = |k: usize,
               case: &verify::Case,
               shared: &verify::SharedRuns|
     -> Result<(super::verify::Phases, f64, f64), BuildError> {
        let s = &scenarios[k];
        let (r, traces) = verify::run_case_shared(s, k, case, tolerances, ctx, shared)?;
        let every = ((1.0 / 50.0) / s.options().timestep).round().max(1.0) as usize;
        let specs = super::compare::signals(s.trusted());
        let t0 = Instant::now();
        super::record::write_case(
            &dir.join(crate::names::file_name(&r.name, "rrd")),
            &super::record::CaseSummary::of(&r, &specs, s.options(), s.setup().mujoco),
            &super::record::RobotShape { robot: s.trusted() },
            &specs,
            &traces.mujoco,
            &traces.bondgraph,
            every,
        )?;
        let record = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        super::plot::case_plot(
            &dir.join(crate::names::file_name(&r.name, "png")),
            &r.name,
            &s.trusted().joint_names(),
            &traces.mujoco,
            &traces.bondgraph,
            [r.band("tau"), r.band("p")],
        )?;
        Ok((r.phases, record, t0.elapsed().as_secs_f64()))
    };
    let t0 = Instant::now();
    let mut sum = (super::verify::Phases::default(), 0.0, 0.0);
    let shared = verify::SharedRuns::new(&cases);
    for (k, c) in &cases {
        let (p, r, pl) = one(*k, c, &shared).map_err(fail)?;
        sum.0.mujoco_s += p.mujoco_s;
        sum.0.bondgraph_s += p.bondgraph_s;
        sum.0.compare_s += p.compare_s;
        sum.1 += r;
        sum.2 += pl;
    }
    let serial_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let shared = verify::SharedRuns::new(&cases);
    // As `verify` runs them: each thread takes the next case of the
    // schedule as it comes free.
    verify::schedule(scenarios, &cases, rayon::current_num_threads())
        .into_iter()
        .par_bridge()
        .map(|i| one(cases[i].0, &cases[i].1, &shared).map(|_| ()))
        .collect::<Result<Vec<()>, BuildError>>()
        .map_err(fail)?;
    let parallel_s = t0.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    let (p, record_s, plot_s) = sum;
    Ok(VerifyTiming {
        cases: cases.len(),
        mujoco_s: p.mujoco_s,
        bondgraph_s: p.bondgraph_s,
        compare_s: p.compare_s,
        record_s,
        plot_s,
        overhead: (p.compare_s + record_s) / (p.mujoco_s + p.bondgraph_s),
        serial_s,
        parallel_s,
        threads: rayon::current_num_threads(),
        speedup: serial_s / parallel_s,
    })
}

/// The verify and sweep timings as text.
pub fn parallel_table(v: &VerifyTiming, s: &SweepTiming) -> String {
    format!(
        "verify, {} matched cases: MuJoCo {:.2} s, bond graph {:.2} s, comparison {:.2} s, recordings (50 Hz) {:.2} s, plots {:.2} s; verification adds {:.0} % to the engines' time (plots apart); wall {:.2} s on 1 thread, {:.2} s on {} (speed-up {:.2})\nsweep, {} configurations: {:.2} per s on 1 thread, {:.2} per s on {} (speed-up {:.2}); batched in {} lanes: {:.2} per s on 1 thread ({:.2}x the scalar), {:.2} per s on {}\n",
        v.cases,
        v.mujoco_s,
        v.bondgraph_s,
        v.compare_s,
        v.record_s,
        v.plot_s,
        100.0 * v.overhead,
        v.serial_s,
        v.parallel_s,
        v.threads,
        v.speedup,
        s.configurations,
        s.serial_per_s,
        s.parallel_per_s,
        s.threads,
        s.speedup,
        s.lanes,
        s.batched_serial_per_s,
        s.batched_gain,
        s.batched_parallel_per_s,
        s.threads
    )
}

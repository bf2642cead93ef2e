//! The verification matrix: the same motions through MuJoCo and the bond
//! graph at the same time step, compared step by step.

use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, Mutex};

use serde::Serialize;

use super::bondgraph_engine::Scheme;
use super::compare::{
    GROWTH_FACTOR, GROWTH_SEED, GROWTH_STEP_SEED, SOFTNESS_FACTOR, SignalReport, Tolerances,
    classify_growth, classify_softness, compare, signals,
};
use super::engine::{self, Drive, EngineError, Sample};
use super::scenario::Scenario;
use crate::robot::bondgraph::RobotGraphError;
use crate::run::RunContext;

/// How the voltages are made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DriveKind {
    /// The shared controller runs on each engine's own state.
    Closed,
    /// MuJoCo's closed-loop voltages replayed into the bond graph.
    Open,
}

/// How the bond graph is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Comparison {
    /// MuJoCo's scheme and step: agreement to round-off expected.
    Matched,
    /// Adaptive DOPRI5 at rtol 1e-10: the gap is MuJoCo's discretization error.
    Reference,
}

/// One case of the matrix.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
pub struct Case {
    /// The scenario (for the built-in arm, its load mode).
    pub model: String,
    /// The motion's name.
    pub motion: String,
    /// Closed or open loop.
    pub drive: DriveKind,
    /// Matched or reference integration.
    pub comparison: Comparison,
}

impl fmt::Display for Case {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = match self.drive {
            DriveKind::Closed => "closed",
            DriveKind::Open => "open",
        };
        let c = match self.comparison {
            Comparison::Matched => "matched",
            Comparison::Reference => "reference",
        };
        write!(f, "{}-{}-{d}-{c}", self.model, self.motion)
    }
}

/// The full matrix of one scenario: motions x drives, for the given comparisons.
pub fn matrix(scenario: &Scenario, comparisons: &[Comparison]) -> Vec<Case> {
    let mut v = Vec::new();
    for &comparison in comparisons {
        for (motion, _) in scenario.motions() {
            for drive in [DriveKind::Closed, DriveKind::Open] {
                v.push(Case {
                    model: scenario.name().to_owned(),
                    motion: motion.clone(),
                    drive,
                    comparison,
                });
            }
        }
    }
    v
}

/// An error running a case (not a failed comparison).
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// An engine failed.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The bond graph could not be built.
    #[error(transparent)]
    Graph(#[from] RobotGraphError),
    /// A scenario could not be made (a study's variant of one).
    #[error(transparent)]
    Scenario(#[from] super::scenario::ScenarioError),
    /// A study's setting outside its range.
    #[error("{what} must be in {range}, got {value}")]
    OutOfRange {
        /// The setting.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The range allowed.
        range: &'static str,
    },
    /// The case names a motion the scenario does not have.
    #[error("scenario `{scenario}` has no motion `{motion}`")]
    NoMotion {
        /// The scenario.
        scenario: String,
        /// The motion asked for.
        motion: String,
    },
}

/// The result of one case.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case.
    pub case: Case,
    /// Its name, e.g. `harvest-both-closed-matched`.
    pub name: String,
    /// Whether every signal stayed within tolerance, or (open loop) beyond
    /// it only within the growth of round-off.
    pub pass: bool,
    /// Per signal.
    pub signals: Vec<SignalReport>,
    /// The bond graph's energy ledger for the run.
    pub energy: super::scenario::CaseEnergy,
    /// Samples of either engine outside a joint's limits (limits are
    /// checked, not enforced): the first such, as a message.
    pub limit_violation: Option<String>,
    /// A breach: the predictability horizon, s: when MuJoCo's own run (the
    /// same replay, or the same closed loop) from a start perturbed at
    /// round-off size departs from it by a tolerance (see
    /// [`classify_growth`]); breaches after it are not judged. A closed
    /// loop reaches one only where the controller loses the motion.
    pub horizon: Option<f64>,
    /// Open loop: the bond graph's replay stopped with this error (an
    /// unstable motion diverging); its samples end there. It passes only
    /// past the horizon, as round-off grown by the motion.
    pub diverged: Option<String>,
    /// Where the case's time went (not in the JSON, which stays the same
    /// from run to run).
    #[serde(skip)]
    pub phases: Phases,
}

/// Both engines' samples of a case, every step: returned beside its
/// [`CaseResult`] for the caller to record, plot or drop.
#[derive(Debug, Clone, Default)]
pub struct Traces {
    /// MuJoCo's samples.
    pub mujoco: Vec<Sample>,
    /// The bond graph's samples (fewer when an open-loop replay stopped).
    pub bondgraph: Vec<Sample>,
}

impl CaseResult {
    /// Passed with a breach that stays within the growth of round-off
    /// (open loop).
    pub fn within_growth(&self) -> bool {
        self.pass
            && self
                .signals
                .iter()
                .any(|s| !s.pass && s.within_roundoff_growth == Some(true))
    }

    /// Passed with a breach of MuJoCo's own, unextrapolated run that
    /// vanishes once MuJoCo is extrapolated to exact mimic constraints.
    pub fn within_softness(&self) -> bool {
        self.pass && !self.within_growth() && self.signals.iter().any(|s| !s.pass)
    }

    /// The table's verdict: `pass`, `pass~` (within round-off growth),
    /// `pass*` (against MuJoCo extrapolated to exact mimic constraints) or
    /// `FAIL`.
    pub fn verdict(&self) -> &'static str {
        match (self.pass, self.within_growth(), self.within_softness()) {
            (true, true, _) => "pass~",
            (true, false, true) => "pass*",
            (true, false, false) => "pass",
            _ => "FAIL",
        }
    }

    /// The tolerance of a signal kind (`tau`, `p`, ...) in this case, as a
    /// plot's band: the first signal of that kind's (every joint of a kind
    /// has the same).
    pub fn band(&self, kind: &str) -> super::plot::Band {
        self.signals
            .iter()
            .find(|s| s.signal.split('.').next() == Some(kind))
            .map_or(
                super::plot::Band {
                    abs: f64::NAN,
                    rel: 0.0,
                },
                |s| super::plot::Band {
                    abs: s.tolerance,
                    rel: s.tolerance_rel,
                },
            )
    }

    /// The signals that failed beyond what round-off growth explains, with
    /// the time each first exceeded its tolerance, earliest first.
    pub fn failures(&self) -> Vec<(&str, f64)> {
        let mut v: Vec<(&str, f64)> = self
            .signals
            .iter()
            .filter(|s| !s.explained())
            .map(|s| (s.signal.as_str(), s.first_exceeded.unwrap_or(f64::NAN)))
            .collect();
        v.sort_by(|a, b| a.1.total_cmp(&b.1));
        v
    }
}

/// Wall-clock seconds of a case's phases.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Phases {
    /// MuJoCo's runs this case made (making its data, the closed-loop run,
    /// the perturbed run of a case with a breach); the model is compiled once per
    /// scenario, before. A motion's closed-loop run is made once, by the
    /// first of its cases to need it ([`SharedRuns`]), and counts there
    /// (the other's count includes any wait for it).
    pub mujoco_s: f64,
    /// The bond graph's run (making its workspace, the case, the ledger);
    /// the graph is compiled once per scenario, before.
    pub bondgraph_s: f64,
    /// Comparing the runs, classifying round-off growth, checking limits.
    pub compare_s: f64,
}

/// MuJoCo's closed-loop runs of a set of cases, one per scenario and
/// motion, shared by the cases that need it: a motion's closed-loop case
/// and its open-loop case both compare against MuJoCo's run under the
/// controller (the open one replays its commands), which is deterministic,
/// so it is computed once. A run is kept until its last user has it, then
/// dropped (memory: one run per motion in progress). Thread-safe: a case
/// that needs a run another case is computing waits for it.
#[derive(Debug, Default)]
pub struct SharedRuns {
    slots: HashMap<(usize, String), Slot>,
}

#[derive(Debug, Default)]
struct Slot {
    /// The run, once computed, and how many users have yet to take it.
    run: Mutex<(Option<Arc<Vec<Sample>>>, usize)>,
}

impl SharedRuns {
    /// The slots for `cases`, each `(scenario index, case)`: one per
    /// scenario and motion, counting its users. `O(cases)`.
    pub fn new<'a>(cases: impl IntoIterator<Item = &'a (usize, Case)>) -> SharedRuns {
        let mut slots: HashMap<(usize, String), Slot> = HashMap::new();
        for (k, case) in cases {
            let slot = slots.entry((*k, case.motion.clone())).or_default();
            slot.run.get_mut().expect("not shared yet").1 += 1;
        }
        SharedRuns { slots }
    }

    /// MuJoCo's closed-loop run of motion `motion` of scenario `k`: the
    /// shared one, or `compute`'s (then kept for the other users); and
    /// whether it was computed here. A failed `compute` keeps nothing (the
    /// next user computes again). Unknown `(k, motion)`: computed, not kept.
    fn take(
        &self,
        k: usize,
        motion: &str,
        compute: impl FnOnce() -> Result<Vec<Sample>, VerifyError>,
    ) -> Result<(Arc<Vec<Sample>>, bool), VerifyError> {
        let Some(slot) = self.slots.get(&(k, motion.to_owned())) else {
            return Ok((Arc::new(compute()?), true));
        };
        let mut g = slot.run.lock().unwrap_or_else(|p| p.into_inner());
        let (run, computed) = match &g.0 {
            Some(r) => (r.clone(), false),
            None => (Arc::new(compute()?), true),
        };
        g.1 = g.1.saturating_sub(1);
        g.0 = (g.1 > 0).then(|| run.clone());
        Ok((run, computed))
    }
}

/// How many cases per thread [`schedule`] puts between a motion's first
/// case and its others: four, so that the first has started about four
/// case-times before even where cases differ fourfold in length (the arm's
/// closed-loop cases take about 1.9 s, its open-loop replays 0.5 s).
pub const SCHEDULE_LAG: usize = 4;

/// The order in which a pool of `threads` threads takes `cases` (each
/// `(scenario index, case)`), as indices into `cases`. The cases of one
/// motion share MuJoCo's closed-loop run ([`SharedRuns`]): the first to
/// start computes it while holding its slot, and another that starts
/// meanwhile waits, its thread idle. So each motion's first case (in
/// `cases`' order) is taken [`SCHEDULE_LAG`] x `threads` places before the
/// motion's other cases, by when it has long made MuJoCo's run (its first
/// work). Motions go longest first (by steps, a stable sort), so the
/// shortest cases fill the end. A shared run is kept only until its last
/// user takes it, so about `(SCHEDULE_LAG + 1) threads` are held at a
/// time, not one per motion. Measured on the arm's 18 cases on 2 threads
/// (one thread: 23.7 s): 13.6 and 13.8 s in `cases`' order, 12.7 and 12.6 s
/// in this one (speed-up 1.74 to 1.88). `O(cases log cases + motions^2)`
/// (a motion's steps are looked up by name once per motion).
pub fn schedule(scenarios: &[Scenario], cases: &[(usize, Case)], threads: usize) -> Vec<usize> {
    let steps = |&(k, ref case): &(usize, Case)| {
        scenarios
            .get(k)
            .and_then(|s| s.motion(&case.motion).map(|t| s.steps(t)))
            .unwrap_or(0)
    };
    // The cases of each motion, in `cases`' order, motions as first met.
    let mut group_of: HashMap<(usize, &str), usize> = HashMap::new();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, (k, case)) in cases.iter().enumerate() {
        let g = *group_of
            .entry((*k, case.motion.as_str()))
            .or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            });
        groups[g].push(i);
    }
    groups.sort_by_cached_key(|g| std::cmp::Reverse(steps(&cases[g[0]])));
    let lag = SCHEDULE_LAG * threads.max(1);
    let mut order = Vec::with_capacity(cases.len());
    for (g, group) in groups.iter().enumerate() {
        order.push(group[0]);
        if g >= lag {
            order.extend(&groups[g - lag][1..]);
        }
    }
    for group in &groups[groups.len().saturating_sub(lag)..] {
        order.extend(&group[1..]);
    }
    order
}

/// Runs one case: MuJoCo on the scenario's trusted robot, the bond graph on
/// its candidate, both under the scenario's controller (closed loop) or the
/// bond graph under MuJoCo's commands (open loop). Both engines are data
/// on the scenario's compiled models. Returns the verdict and both traces.
pub fn run_case(
    scenario: &Scenario,
    case: &Case,
    tolerances: &Tolerances,
    ctx: &RunContext,
) -> Result<(CaseResult, Traces), VerifyError> {
    run_case_shared(scenario, 0, case, tolerances, ctx, &SharedRuns::default())
}

/// [`run_case`] for case `case` of scenario `k`, taking MuJoCo's
/// closed-loop run from `shared` when another case of the same motion has
/// computed it (its time is then that case's: this case's `mujoco_s`
/// counts only the MuJoCo runs it made itself). The results are the same
/// bits as [`run_case`]'s.
pub fn run_case_shared(
    scenario: &Scenario,
    k: usize,
    case: &Case,
    tolerances: &Tolerances,
    ctx: &RunContext,
    shared: &SharedRuns,
) -> Result<(CaseResult, Traces), VerifyError> {
    let trajectory = scenario
        .motion(&case.motion)
        .ok_or_else(|| VerifyError::NoMotion {
            scenario: scenario.name().to_owned(),
            motion: case.motion.clone(),
        })?;
    let steps = scenario.steps(trajectory);
    let clock = std::time::Instant::now();
    let closed = Drive::Closed {
        trajectory,
        controller: scenario.controller(),
    };
    let (mujoco, _) = shared.take(k, &case.motion, || {
        let mut mj = scenario.mujoco_engine()?;
        Ok(engine::run_drive(&mut mj, &closed, steps, 1, ctx)?)
    })?;
    let mut phases = Phases {
        mujoco_s: clock.elapsed().as_secs_f64(),
        ..Phases::default()
    };
    let clock = std::time::Instant::now();
    let scheme = match case.comparison {
        Comparison::Matched => Scheme::Fixed(scenario.options().integrator),
        Comparison::Reference => Scheme::Adaptive(1e-10),
    };
    let mut bg = scenario.bondgraph_engine(scheme)?;
    let commands: Vec<Vec<f64>> = mujoco.iter().map(|s| s.u.clone()).collect();
    let start = trajectory.start();
    let drive = match case.drive {
        DriveKind::Closed => closed,
        DriveKind::Open => Drive::Open {
            start: &start,
            commands: &commands,
        },
    };
    let mut bondgraph = Vec::new();
    let replay = engine::run_drive_into(&mut bg, &drive, steps, 1, ctx, &mut bondgraph);
    // An open-loop replay of an unstable motion may diverge once round-off
    // has grown past the tolerance: judged below against the horizon. Any
    // other failure is an error.
    let diverged = match replay {
        Ok(()) => None,
        Err(e)
            if case.drive == DriveKind::Open
                && !bondgraph.is_empty()
                && !matches!(e, EngineError::Interrupted(_)) =>
        {
            Some(e.to_string())
        }
        Err(e) => return Err(e.into()),
    };
    let energy = match &diverged {
        None => scenario.summarize(&bg.ledger()?),
        // The diverged state has no meaningful ledger: what it gives (NaN
        // where the state is gone, written as null in JSON), or none.
        Some(_) => scenario.summarize(&bg.ledger().unwrap_or_default()),
    };
    let n = bondgraph.len();
    phases.bondgraph_s = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    let table = match case.comparison {
        Comparison::Matched => &tolerances.matched,
        Comparison::Reference => &tolerances.reference,
    };
    let specs = signals(scenario.trusted());
    let mut signals = compare(&mujoco[..n], &bondgraph, &specs, table);
    let mut horizon = None;
    let mut perturbed_run = None;
    // How far does round-off grow in this run? MuJoCo's own run from a
    // start perturbed at round-off size, under the same commands (a
    // replay) or the same controller (a closed loop), each command
    // perturbed at round-off size too: round-off enters at every step,
    // and a motion that is stable early and unstable late amplifies what
    // enters late, which a start perturbation alone, damped out by then,
    // does not show. A closed loop the controller holds keeps the
    // perturbed run at round-off size, so a model error still fails; one
    // it loses (a limb it cannot hold up) amplifies it as an open replay
    // does.
    let perturbed: Vec<f64> = start
        .iter()
        .map(|q| q + GROWTH_SEED * q.abs().max(1.0))
        .collect();
    // The run, and the breaches of `signals` it explains ([`classify_growth`]):
    // the horizon, if MuJoCo's own run reaches one, and the run.
    let grow = |phases: &mut Phases,
                signals: &mut Vec<SignalReport>|
     -> Result<(Option<f64>, Vec<Sample>), VerifyError> {
        let nudged;
        let growth = match case.drive {
            DriveKind::Open => {
                nudged = perturb_commands(&commands);
                Drive::Open {
                    start: &perturbed,
                    commands: &nudged,
                }
            }
            DriveKind::Closed => Drive::ClosedPerturbed {
                trajectory,
                controller: scenario.controller(),
                start: &perturbed,
                nudge: GROWTH_STEP_SEED,
            },
        };
        let replay = std::time::Instant::now();
        let mut mj = scenario.mujoco_engine()?;
        let mut c = Vec::new();
        // MuJoCo's own run may go unstable (a motion unstable in open
        // loop): that is the growth this run measures, so the run up to
        // MuJoCo's warning is kept, and the horizon is at most where it
        // stopped ([`classify_growth`]).
        match engine::run_drive_into(&mut mj, &growth, steps, 1, ctx, &mut c) {
            Ok(()) => {}
            Err(EngineError::Mujoco(crate::mujoco::MujocoError::Simulation { .. }))
                if !c.is_empty() => {}
            Err(e) => return Err(e.into()),
        }
        // MuJoCo's second run counts as MuJoCo's time, not the comparison's.
        phases.mujoco_s += replay.elapsed().as_secs_f64();
        phases.compare_s -= replay.elapsed().as_secs_f64();
        let horizon = classify_growth(
            signals,
            &mujoco[..n],
            &bondgraph,
            &c[..n.min(c.len())],
            &specs,
        );
        Ok((horizon, c))
    };
    // An open replay's growth first: the mimic check below judges its
    // breaches past the horizon too.
    if case.drive == DriveKind::Open && (diverged.is_some() || signals.iter().any(|s| !s.pass)) {
        let (h, c) = grow(&mut phases, &mut signals)?;
        horizon = h;
        perturbed_run = Some(c);
    }
    // A robot with mimic joints: MuJoCo holds them by soft constraints,
    // the bond graph exactly. Two more MuJoCo runs, with the constraints
    // yielding 2 and 4 times as much, extrapolate MuJoCo to the exact
    // constraint (under the bond graph's drive: the controller, or the
    // replayed commands).
    // Only where a signal is over tolerance against MuJoCo's own run: there
    // is nothing to explain otherwise.
    let softened = if signals.iter().any(|s| !s.pass) {
        scenario.softened_mujoco_engines()?
    } else {
        Vec::new()
    };
    if !softened.is_empty() {
        let replay = std::time::Instant::now();
        let mut checks = Vec::with_capacity(softened.len());
        for mut soft in softened {
            checks.push(engine::run_drive(&mut soft, &drive, steps, 1, ctx)?);
        }
        phases.mujoco_s += replay.elapsed().as_secs_f64();
        phases.compare_s -= replay.elapsed().as_secs_f64();
        classify_softness(
            &mut signals,
            &mujoco[..n],
            &bondgraph,
            [&checks[0], &checks[1]],
            perturbed_run
                .as_deref()
                .map(|c| (&c[..n.min(c.len())], horizon)),
            &specs,
        );
    }
    // A closed loop's growth last, only for what MuJoCo's soft mimic
    // constraints leave unexplained (a mimic robot's closed loops breach
    // against MuJoCo's own run by the softness alone, and the run would
    // be a fourth MuJoCo run of the motion for nothing).
    if case.drive == DriveKind::Closed && signals.iter().any(|s| !s.explained()) {
        horizon = grow(&mut phases, &mut signals)?.0;
    }
    // A divergence counts as round-off growth only past the horizon.
    let diverged_early =
        diverged.is_some() && !horizon.is_some_and(|h| bondgraph.last().is_some_and(|s| s.t >= h));
    let limit_violation = [("mujoco", &mujoco[..]), ("bondgraph", &bondgraph[..])]
        .iter()
        .find_map(|(engine, run)| {
            run.iter().find_map(|s| {
                scenario
                    .trusted()
                    .check_limits_with(&s.q, || format!("{engine} at t = {} s", s.t))
                    .err()
                    .map(|e| e.to_string())
            })
        });
    phases.compare_s += clock.elapsed().as_secs_f64();
    let result = CaseResult {
        phases,
        name: case.to_string(),
        case: case.clone(),
        pass: !diverged_early && signals.iter().all(SignalReport::explained),
        signals,
        diverged,
        energy,
        limit_violation,
        horizon,
    };
    // The last user takes the run itself; the others copy it.
    let mujoco = Arc::try_unwrap(mujoco).unwrap_or_else(|shared| (*shared).clone());
    Ok((result, Traces { mujoco, bondgraph }))
}

/// The commands with a round-off-sized nudge on each ([`engine::Nudge`]
/// of [`GROWTH_STEP_SEED`]).
fn perturb_commands(commands: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut nudge = engine::Nudge::default();
    commands
        .iter()
        .map(|u| {
            let mut u = u.clone();
            nudge.apply(GROWTH_STEP_SEED, &mut u);
            u
        })
        .collect()
}

/// One line per signal of a failed case that is beyond its tolerance and
/// beyond round-off: the tolerance, when and how far, and why round-off
/// cannot explain it.
pub fn failure_lines(r: &CaseResult) -> Vec<String> {
    r.failures()
        .into_iter()
        .map(|(sig, t)| {
            let s = r.signals.iter().find(|x| x.signal == sig).expect("listed");
            let tol = if s.tolerance_rel > 0.0 {
                format!("{:e} {} + {:e} x |MuJoCo|", s.tolerance, s.unit, s.tolerance_rel)
            } else {
                format!("{:e} {}", s.tolerance, s.unit)
            };
            let why = match (s.within_roundoff_growth, s.constraint_softness) {
                (_, Some(soft)) => format!(
                    "beyond what round-off and MuJoCo's soft mimic constraints can explain: MuJoCo extrapolated to exact constraints (its own departure from them up to {soft:.3e} {}) differs by {:.3e} {}, more than the tolerance plus {SOFTNESS_FACTOR} times what the extrapolation leaves",
                    s.unit,
                    s.softness_residual.unwrap_or(f64::NAN),
                    s.unit
                ),
                (Some(_), None) => format!(
                    "beyond what round-off can explain: MuJoCo's own run, started {GROWTH_SEED:e} away and nudged by {GROWTH_STEP_SEED:e} at every step, stays more than {GROWTH_FACTOR} times closer"
                ),
                (None, None) => "beyond what round-off can explain".to_owned(),
            };
            format!(
                "FAIL {}: {sig} first exceeds its tolerance {tol} at t = {t:.4} s (max |diff| {:.3e} {} at t = {:.4} s), {why}",
                r.name, s.max_abs, s.unit, s.t_max
            )
        })
        .collect()
}

/// A human table of results: one line per case with its worst signals.
/// `pass~` marks a case whose signals exceed their tolerance only within
/// the round-off growth of the motion (see [`classify_growth`]), `pass*`
/// one that passes against MuJoCo extrapolated to exact mimic constraints
/// (see [`classify_softness`]).
pub fn table(results: &[CaseResult]) -> String {
    use std::fmt::Write as _;
    let w = results
        .iter()
        .map(|r| r.name.len())
        .max()
        .unwrap_or(0)
        .max(34);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<w$} {:>6}  {:>10} {:>10} {:>10} {:>10}  first breach",
        "case", "result", "max|dq|", "max|di|", "max|dtau|", "max|de|"
    );
    let (mut any_growth, mut any_soft) = (false, false);
    for r in results {
        let get = |kind: &str| {
            r.signals
                .iter()
                .filter(|x| x.signal.split('.').next() == Some(kind))
                .map(|x| x.max_abs)
                .fold(0.0, f64::max)
        };
        let (growth, soft) = (r.within_growth(), r.within_softness());
        any_growth |= growth;
        any_soft |= soft;
        let breach = match (r.failures().first(), growth || soft) {
            (Some((sig, t)), _) => format!("{sig} at t = {t:.4} s"),
            (None, true) => {
                let first = r
                    .signals
                    .iter()
                    .filter_map(|x| x.first_exceeded.map(|t| (x.signal.as_str(), t)))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .expect("a signal over tolerance");
                format!(
                    "{} at t = {:.4} s, within {}",
                    first.0,
                    first.1,
                    if growth {
                        "round-off growth"
                    } else {
                        "MuJoCo's constraint softness"
                    }
                )
            }
            (None, false) => "-".into(),
        };
        let _ = writeln!(
            s,
            "{:<w$} {:>6}  {:>10.2e} {:>10.2e} {:>10.2e} {:>10.2e}  {breach}",
            r.name,
            r.verdict(),
            get("q"),
            get("i"),
            get("tau"),
            get("e"),
        );
    }
    if any_growth {
        let _ = writeln!(
            s,
            "pass~: over tolerance only where MuJoCo itself, started {GROWTH_SEED:e} away and nudged by {GROWTH_STEP_SEED:e} at every step, departs as far (within a factor {GROWTH_FACTOR}), \
             or past the horizon where that perturbation reaches the tolerance: round-off grown by an unstable motion (an open-loop replay, or a closed loop the controller loses), not a model mismatch"
        );
    }
    if any_soft {
        let _ = writeln!(
            s,
            "pass*: over tolerance against MuJoCo's own run, whose mimic constraints are soft, but within it against MuJoCo extrapolated to exact constraints (from two more runs whose constraints yield 2 and 4 times as much), allowing {SOFTNESS_FACTOR} times what the extrapolation leaves"
        );
    }
    s
}

/// The JSON report of a verification: the verdict, where it came from
/// (versions and input files with their SHA-256), each scenario's robot
/// (source, joints, step, integrator), the tolerances and every case with
/// named fields.
pub fn report_json(
    scenarios: &[Scenario],
    tolerances: &Tolerances,
    results: &[CaseResult],
    provenance: &crate::run::provenance::Provenance,
) -> serde_json::Value {
    let models: Vec<serde_json::Value> = scenarios
        .iter()
        .map(|sc| {
            let mut m = serde_json::json!({
                "name": sc.name(),
                "source": sc.trusted().source.display().to_string(),
                "joints": sc.trusted().joint_names(),
                "timestep": sc.options().timestep,
                "integrator": sc.options().integrator.name(),
                "gravity": sc.options().gravity,
            });
            if !sc.options().implicit.is_empty() {
                // The joints whose damping and friction both engines take
                // implicitly (the linearly implicit Euler).
                m["implicit_joints"] = sc
                    .options()
                    .implicit
                    .iter()
                    .map(|&k| sc.candidate().joints[k].name.clone())
                    .collect::<Vec<_>>()
                    .into();
            }
            if let Some(u) = sc.user_model() {
                m["bond_graph"] = serde_json::json!({
                    "model_file": u.file.path.display().to_string(),
                    "joints": u.choices,
                    "gravity": u.gravity.as_ref().map(|g| serde_json::json!({
                        "parameter": g.parameter,
                        "file_value": g.file_value,
                        "bound": g.bound,
                    })),
                });
            }
            m
        })
        .collect();
    serde_json::json!({
        "pass": results.iter().all(|r| r.pass),
        "provenance": provenance,
        "timestep": scenarios.first().map(|s| s.options().timestep),
        "integrator": scenarios.first().map(|s| s.options().integrator.name()),
        "models": models,
        "tolerances": tolerances,
        "cases": results,
    })
}

//! The verification matrix: the same motions through MuJoCo and the bond
//! graph at the same time step, compared step by step.

use std::fmt;

use serde::Serialize;

use super::bondgraph_engine::{BondGraphEngine, Scheme};
use super::compare::{SignalReport, Tolerances, compare};
use super::controller::VoltageController;
use super::engine::{self, Drive, EngineError, Sample};
use super::mujoco_engine::MujocoEngine;
use super::trajectory::{Motion, Trajectory};
use crate::arm::bondgraph::{ArmEnergy, ArmGraph, ArmGraphError, summarize};
use crate::arm::mjcf::MjcfError;
use crate::arm::params::{ArmParams, LoadMode};
use crate::mujoco::Model;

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct Case {
    /// Load mode.
    pub mode: LoadMode,
    /// Which joints move.
    pub motion: Motion,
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
        write!(f, "{}-{}-{d}-{c}", self.mode, self.motion)
    }
}

/// The full matrix: modes x motions x drives, for the given comparisons.
pub fn matrix(comparisons: &[Comparison]) -> Vec<Case> {
    let mut v = Vec::new();
    for &comparison in comparisons {
        for mode in LoadMode::ALL {
            for motion in Motion::ALL {
                for drive in [DriveKind::Closed, DriveKind::Open] {
                    v.push(Case {
                        mode,
                        motion,
                        drive,
                        comparison,
                    });
                }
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
    Graph(#[from] ArmGraphError),
    /// The MJCF could not be made.
    #[error(transparent)]
    Mjcf(#[from] MjcfError),
}

/// The result of one case.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case.
    pub case: Case,
    /// Its name, e.g. `harvest-both-closed-matched`.
    pub name: String,
    /// Whether every signal stayed within tolerance.
    pub pass: bool,
    /// Per signal.
    pub signals: Vec<SignalReport>,
    /// The bond graph's energy ledger for the run.
    pub energy: ArmEnergy,
    /// MuJoCo's samples (every step).
    #[serde(skip)]
    pub mujoco: Vec<Sample>,
    /// The bond graph's samples (every step).
    #[serde(skip)]
    pub bondgraph: Vec<Sample>,
}

impl CaseResult {
    /// The signals that failed, with the time each first exceeded its
    /// tolerance, earliest first.
    pub fn failures(&self) -> Vec<(&str, f64)> {
        let mut v: Vec<(&str, f64)> = self
            .signals
            .iter()
            .filter(|s| !s.pass)
            .map(|s| (s.signal.as_str(), s.first_exceeded.unwrap_or(f64::NAN)))
            .collect();
        v.sort_by(|a, b| a.1.total_cmp(&b.1));
        v
    }
}

/// Runs one case: MuJoCo from `trusted` (which also gives the motion, the
/// controller and the step), the bond graph from `candidate` (normally the
/// same parameters).
pub fn run_case(
    trusted: &ArmParams,
    candidate: &ArmParams,
    case: Case,
    tolerances: &Tolerances,
) -> Result<CaseResult, VerifyError> {
    let dt = trusted.simulation.timestep;
    let controller = VoltageController::from_params(trusted);
    let trajectory = Trajectory::paper(trusted, case.motion);
    let steps = (trajectory.duration() / dt).round() as usize;
    let xml = crate::arm::mjcf_for_mode(trusted, case.mode)?;
    let model = Model::from_xml_str(&xml, &crate::arm::mjcf_file_name(trusted, case.mode))
        .map_err(EngineError::from)?;
    let mut mj = MujocoEngine::new(&model)?;
    let closed = Drive::Closed {
        trajectory: &trajectory,
        controller: &controller,
    };
    let mujoco = engine::run_drive(&mut mj, &closed, steps, 1, |_| {})?;
    let arm = ArmGraph::for_mode(candidate, case.mode)?;
    let scheme = match case.comparison {
        Comparison::Matched => Scheme::Fixed(trusted.simulation.integrator),
        Comparison::Reference => Scheme::Adaptive(1e-10),
    };
    let mut bg = BondGraphEngine::new(&arm, scheme, dt)?;
    let voltages: Vec<[f64; 2]> = mujoco.iter().map(|s| s.u).collect();
    let drive = match case.drive {
        DriveKind::Closed => closed,
        DriveKind::Open => Drive::Open {
            start: trajectory.start(),
            voltages: &voltages,
        },
    };
    let bondgraph = engine::run_drive(&mut bg, &drive, steps, 1, |_| {})?;
    let energy = summarize(&bg.ledger()?);
    let table = match case.comparison {
        Comparison::Matched => &tolerances.matched,
        Comparison::Reference => &tolerances.reference,
    };
    let signals = compare(&mujoco, &bondgraph, table);
    Ok(CaseResult {
        case,
        name: case.to_string(),
        pass: signals.iter().all(|s| s.pass),
        signals,
        energy,
        mujoco,
        bondgraph,
    })
}

/// A human table of results: one line per case with its worst signal.
pub fn table(results: &[CaseResult]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<34} {:>6}  {:>10} {:>10} {:>10} {:>10}  first breach",
        "case", "result", "max|dq|", "max|di|", "max|dtau|", "max|de|"
    );
    for r in results {
        let get = |names: [&str; 2]| {
            r.signals
                .iter()
                .filter(|x| names.contains(&x.signal.as_str()))
                .map(|x| x.max_abs)
                .fold(0.0, f64::max)
        };
        let breach = r
            .failures()
            .first()
            .map(|(sig, t)| format!("{sig} at t = {t:.4} s"))
            .unwrap_or_else(|| "-".into());
        let _ = writeln!(
            s,
            "{:<34} {:>6}  {:>10.2e} {:>10.2e} {:>10.2e} {:>10.2e}  {breach}",
            r.name,
            if r.pass { "pass" } else { "FAIL" },
            get(["q5", "q6"]),
            get(["i5", "i6"]),
            get(["tau5", "tau6"]),
            get(["e", "e"]),
        );
    }
    s
}

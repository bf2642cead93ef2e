//! The interface every simulation engine offers the harness, and the loop
//! that drives one through a trajectory with the shared controller.

use super::controller::VoltageController;
use super::trajectory::Trajectory;

/// Everything logged at one instant, in SI units (angles in rad). The state
/// (`q`, `qd`, `i`) is at time `t`; the rates and efforts are evaluated at
/// that state with the voltage `u` applied over the step that starts at `t`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Joint angles (V, VI), rad.
    pub q: [f64; 2],
    /// Joint speeds, rad/s.
    pub qd: [f64; 2],
    /// Joint accelerations, rad/s^2.
    pub qdd: [f64; 2],
    /// Winding currents, A.
    pub i: [f64; 2],
    /// Motor voltages (after the supply clamp), V.
    pub u: [f64; 2],
    /// Gearbox output torque on the link, `N Kt i - Je N^2 qdd` (rotor
    /// inertia excluded), N m.
    pub tau: [f64; 2],
    /// Motor output power `tau * qd` (paper Eq. 29), W.
    pub p: [f64; 2],
    /// Energy `integral of (p5 + p6) dt` since the start (trapezoidal), J.
    pub e: f64,
}

/// An error from an engine or the run loop.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// MuJoCo failed (load, lookup or a simulation warning).
    #[error(transparent)]
    Mujoco(#[from] crate::mujoco::MujocoError),
    /// The model does not have what the harness needs.
    #[error("{0}")]
    Model(String),
    /// A bad argument to the run loop.
    #[error("{0}")]
    Invalid(String),
}

impl Sample {
    /// A sample from an engine's state and what it evaluated there; the power
    /// `tau * qd` is derived, the energy is filled in by the run loop.
    pub fn new(s: JointState, qdd: [f64; 2], u: [f64; 2], tau: [f64; 2]) -> Sample {
        Sample {
            t: s.t,
            q: s.q,
            qd: s.qd,
            qdd,
            i: s.i,
            u,
            tau,
            p: std::array::from_fn(|k| tau[k] * s.qd[k]),
            e: 0.0,
        }
    }
}

/// The state an engine is in between steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// Time, s.
    pub t: f64,
    /// Joint angles, rad.
    pub q: [f64; 2],
    /// Joint speeds, rad/s.
    pub qd: [f64; 2],
    /// Winding currents, A.
    pub i: [f64; 2],
}

/// A simulation engine for the two-joint arm.
pub trait Engine {
    /// Short name, e.g. "mujoco", for files and reports.
    fn name(&self) -> &'static str;
    /// Puts the arm at rest at angles `q` with zero current, at time 0.
    fn reset(&mut self, q: [f64; 2]) -> Result<(), EngineError>;
    /// The current state.
    fn state(&self) -> JointState;
    /// Rates and efforts at the current state with voltages `u` (does not step).
    fn evaluate(&mut self, u: [f64; 2]) -> Result<Sample, EngineError>;
    /// Advances one time step with voltages `u` held.
    fn step(&mut self, u: [f64; 2]) -> Result<(), EngineError>;
    /// The fixed time step, s.
    fn timestep(&self) -> f64;
}

/// Where each step's voltages come from.
pub enum Drive<'a> {
    /// The shared controller on the engine's own state, tracking a trajectory.
    Closed {
        /// The reference motion.
        trajectory: &'a Trajectory,
        /// The controller.
        controller: &'a VoltageController,
    },
    /// Voltages given for every step (e.g. replayed from another engine's
    /// closed-loop run), starting at rest at `start`.
    Open {
        /// Start angles, rad.
        start: [f64; 2],
        /// One voltage pair per step, V.
        voltages: &'a [[f64; 2]],
    },
}

/// Runs `engine` through `trajectory` under `controller`, logging every
/// `every`-th step (and the last). `progress` is called with the step count.
pub fn run(
    engine: &mut dyn Engine,
    trajectory: &Trajectory,
    controller: &VoltageController,
    every: usize,
    progress: impl FnMut(u64),
) -> Result<Vec<Sample>, EngineError> {
    let steps = (trajectory.duration() / engine.timestep()).round() as usize;
    run_drive(
        engine,
        &Drive::Closed {
            trajectory,
            controller,
        },
        steps,
        every,
        progress,
    )
}

/// Runs `engine` for `steps` steps under `drive`, logging every `every`-th
/// step (and the last).
pub fn run_drive(
    engine: &mut dyn Engine,
    drive: &Drive<'_>,
    steps: usize,
    every: usize,
    mut progress: impl FnMut(u64),
) -> Result<Vec<Sample>, EngineError> {
    if every == 0 {
        return Err(EngineError::Invalid(
            "the logging interval must be at least one step".into(),
        ));
    }
    let dt = engine.timestep();
    let start = match drive {
        Drive::Closed { trajectory, .. } => trajectory.start(),
        Drive::Open { start, voltages } => {
            if voltages.len() < steps + 1 {
                return Err(EngineError::Invalid(format!(
                    "open-loop drive has {} voltage samples for {} steps",
                    voltages.len(),
                    steps + 1
                )));
            }
            *start
        }
    };
    engine.reset(start)?;
    let mut out = Vec::with_capacity(steps / every + 2);
    let mut e = 0.0;
    let mut last_power: Option<f64> = None;
    for k in 0..=steps {
        let s = engine.state();
        // Time from the step count, not accumulated, so both engines agree exactly.
        let t = k as f64 * dt;
        let u = match drive {
            Drive::Closed {
                trajectory,
                controller,
            } => controller.voltages(&trajectory.at(t), s.q, s.qd),
            Drive::Open { voltages, .. } => voltages[k],
        };
        let mut sample = engine.evaluate(u)?;
        sample.t = t;
        let power = sample.p[0] + sample.p[1];
        if let Some(prev) = last_power {
            e += 0.5 * (prev + power) * dt;
        }
        last_power = Some(power);
        sample.e = e;
        if k % every == 0 || k == steps {
            out.push(sample);
        }
        if k < steps {
            engine.step(u)?;
        }
        progress(k as u64);
    }
    Ok(out)
}

/// The CSV header of a run.
pub const CSV_HEADER: &str = "t,q5,q6,qd5,qd6,qdd5,qdd6,i5,i6,u5,u6,tau5,tau6,p5,p6,e";

/// Appends a number with full round-trip precision, in exponent form when
/// plain decimals would be long (below 1e-4 or from 1e15 in magnitude).
pub fn push_number(s: &mut String, v: f64) {
    use std::fmt::Write as _;
    let a = v.abs();
    if a == 0.0 || (1e-4..1e15).contains(&a) {
        let _ = write!(s, "{v}");
    } else {
        let _ = write!(s, "{v:e}");
    }
}

/// Writes samples as CSV text (full round-trip precision).
pub fn to_csv(samples: &[Sample]) -> String {
    let mut s = String::with_capacity(samples.len() * 200);
    s.push_str(CSV_HEADER);
    s.push('\n');
    for x in samples {
        let row = [
            x.t, x.q[0], x.q[1], x.qd[0], x.qd[1], x.qdd[0], x.qdd[1], x.i[0], x.i[1], x.u[0],
            x.u[1], x.tau[0], x.tau[1], x.p[0], x.p[1], x.e,
        ];
        for (k, v) in row.iter().enumerate() {
            if k > 0 {
                s.push(',');
            }
            push_number(&mut s, *v);
        }
        s.push('\n');
    }
    s
}

//! The interface every simulation engine offers the harness, and the loop
//! that drives one through a trajectory with the shared controller.

use super::controller::Controller;
use super::trajectory::Trajectory;
use crate::run::RunContext;
use crate::run::budget::{Exceeded, Kind};
use crate::run::progress::REPORT_EVERY;

/// Everything logged at one instant, in SI units (angles in rad, lengths in
/// m), one entry per joint in the robot's order. The state (`q`, `qd`, `i`)
/// is at time `t`; the rates and efforts are evaluated at that state with
/// the command `u` applied over the step that starts at `t`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Joint coordinates, rad or m.
    pub q: Vec<f64>,
    /// Joint speeds, rad/s or m/s.
    pub qd: Vec<f64>,
    /// Joint accelerations, rad/s^2 or m/s^2.
    pub qdd: Vec<f64>,
    /// Winding currents, A (0 for a joint without a drive).
    pub i: Vec<f64>,
    /// Commands: motor voltage (after the supply clamp), V, for a joint with
    /// a drive; torque or force, N m or N, for one without.
    pub u: Vec<f64>,
    /// Torque (force) on the link: the gearbox output `N Kt i - Je N^2 qdd`
    /// (rotor inertia excluded) with a drive, the source's without.
    pub tau: Vec<f64>,
    /// Joint output power `tau * qd` (paper Eq. 29), W.
    pub p: Vec<f64>,
    /// Energy `integral of sum(p) dt` since the start (trapezoidal), J.
    pub e: f64,
}

/// An error from an engine or the run loop.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// MuJoCo failed (load, lookup or a simulation warning).
    #[error(transparent)]
    Mujoco(#[from] crate::mujoco::MujocoError),
    /// The MuJoCo model does not carry the robot as the harness needs it.
    #[error(transparent)]
    Mismatch(#[from] Mismatch),
    /// The bond graph's evaluation or integrator failed.
    #[error(transparent)]
    BondGraph(#[from] crate::bondgraph::integrate::IntegrateError),
    /// The bond graph's run became non-finite: unstable, or the solver gave up.
    #[error("bond graph at t = {t} s: {what}; {hint}")]
    Diverged {
        /// Time, s.
        t: f64,
        /// What became non-finite, or the solver's error.
        what: String,
        /// What to do about it.
        hint: String,
    },
    /// The implicit system has no solution at a sample of an inverse-dynamics run.
    #[error(transparent)]
    Singular(#[from] crate::bondgraph::compile::SingularSystem),
    /// The caller stopped the run.
    #[error(transparent)]
    Interrupted(#[from] crate::run::Interrupted),
    /// The time step is not a positive number.
    #[error("the time step must be positive and finite, got {0} s")]
    Step(f64),
    /// No step is logged.
    #[error("the logging interval must be at least one step")]
    LogInterval,
    /// The trajectory, the controller and the engine disagree on the joints.
    #[error(
        "the trajectory has {trajectory} joints and the controller {controller}, the engine {engine}"
    )]
    Joints {
        /// The trajectory's.
        trajectory: usize,
        /// The controller's.
        controller: usize,
        /// The engine's.
        engine: usize,
    },
    /// An open-loop drive with fewer commands than steps.
    #[error("open-loop drive has {have} command samples for {need} steps")]
    Commands {
        /// Commands given.
        have: usize,
        /// Commands needed (steps + 1).
        need: usize,
    },
    /// An open-loop command of the wrong width.
    #[error("open-loop drive: every command needs {0} values")]
    CommandWidth(usize),
    /// The run would take more steps than the budget allows.
    #[error("{0}")]
    Budget(#[source] Exceeded),
    /// The joints the linearly implicit Euler takes implicitly do not fit
    /// the engine's model.
    #[error("linearly implicit Euler: {0}")]
    Implicit(String),
}

/// Where a MuJoCo model does not carry a robot's joints and actuators.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Mismatch {
    /// A hinge where the robot has a slider, or the other way.
    #[error("joint `{joint}` is a {mjcf} in the MJCF but {robot:?} in the robot")]
    JointKind {
        /// The joint.
        joint: String,
        /// `hinge` or `slide`.
        mjcf: &'static str,
        /// The robot's kind.
        robot: crate::robot::JointKind,
    },
    /// The joint's actuator acts elsewhere.
    #[error("actuator `{actuator}` does not act on joint `{joint}`")]
    Actuator {
        /// The actuator.
        actuator: String,
        /// The joint it should act on.
        joint: String,
    },
    /// A drive in the robot, no DC motor in the MJCF.
    #[error(
        "actuator `{actuator}` on joint `{joint}` is not a user-dynamics DC motor (dyntype=\"user\"), but the robot has a drive there"
    )]
    NotMotor {
        /// The actuator.
        actuator: String,
        /// The joint.
        joint: String,
    },
    /// Dynamics in the MJCF, no drive in the robot.
    #[error(
        "actuator `{actuator}` on joint `{joint}` has dynamics, but the robot has no drive there"
    )]
    Dynamics {
        /// The actuator.
        actuator: String,
        /// The joint.
        joint: String,
    },
}

/// Replaces `v`'s values with `values`, keeping its allocation: an
/// engine's evaluation refills the run loop's sample in place each step.
pub fn refill(v: &mut Vec<f64>, values: impl Iterator<Item = f64>) {
    v.clear();
    v.extend(values);
}

impl Sample {
    /// The last part of an engine's evaluation in place: with the state,
    /// `qdd` and `tau` filled in, copies the commands `u`, derives the power
    /// `tau * qd` and clears the energy (the run loop fills it in).
    pub fn finish(&mut self, u: &[f64]) {
        refill(&mut self.u, u.iter().copied());
        refill(
            &mut self.p,
            self.tau.iter().zip(&self.qd).map(|(t, w)| t * w),
        );
        self.e = 0.0;
    }

    /// A sample from an engine's state and what it evaluated there; the power
    /// `tau * qd` is derived, the energy is filled in by the run loop.
    pub fn new(s: JointState, qdd: Vec<f64>, u: &[f64], tau: Vec<f64>) -> Sample {
        let mut sample = Sample {
            t: s.t,
            q: s.q,
            qd: s.qd,
            qdd,
            i: s.i,
            tau,
            ..Sample::default()
        };
        sample.finish(u);
        sample
    }
}

/// The state an engine is in between steps.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Time, s.
    pub t: f64,
    /// Joint coordinates, rad or m.
    pub q: Vec<f64>,
    /// Joint speeds, rad/s or m/s.
    pub qd: Vec<f64>,
    /// Winding currents, A (0 without a drive).
    pub i: Vec<f64>,
}

/// A simulation engine for a robot with any number of joints.
pub trait Engine {
    /// Short name, e.g. "mujoco", for files and reports.
    fn name(&self) -> &'static str;
    /// Number of joints.
    fn n_joints(&self) -> usize;
    /// Puts the robot at rest at coordinates `q` with zero current, at time 0.
    fn reset(&mut self, q: &[f64]) -> Result<(), EngineError>;
    /// The current state, into `out` (its vectors reused).
    fn state_into(&self, out: &mut JointState);
    /// Rates and efforts at the current state with commands `u` (does not
    /// step), into `out`: every field refilled in place (its vectors
    /// reused, so the run loop's evaluation allocates nothing), the energy
    /// 0.
    fn evaluate_into(&mut self, u: &[f64], out: &mut Sample) -> Result<(), EngineError>;
    /// The current state.
    fn state(&self) -> JointState {
        let mut s = JointState::default();
        self.state_into(&mut s);
        s
    }
    /// Rates and efforts at the current state with commands `u` (does not step).
    fn evaluate(&mut self, u: &[f64]) -> Result<Sample, EngineError> {
        let mut s = Sample::default();
        self.evaluate_into(u, &mut s)?;
        Ok(s)
    }
    /// Advances one time step with commands `u` held.
    fn step(&mut self, u: &[f64]) -> Result<(), EngineError>;
    /// The fixed time step, s.
    fn timestep(&self) -> f64;
}

/// Where each step's commands come from.
pub enum Drive<'a> {
    /// The shared controller on the engine's own state, tracking a trajectory.
    Closed {
        /// The reference motion.
        trajectory: &'a Trajectory,
        /// The controller.
        controller: &'a Controller,
    },
    /// The shared controller as in [`Drive::Closed`], from a start of its
    /// own, each command nudged by a [`Nudge`] of relative size `nudge`
    /// after the controller gives it: the trusted engine's round-off
    /// growth estimate for a closed loop (does the loop itself hold a
    /// round-off departure, or amplify it?).
    ClosedPerturbed {
        /// The reference motion.
        trajectory: &'a Trajectory,
        /// The controller.
        controller: &'a Controller,
        /// Start coordinates (the trajectory's, perturbed).
        start: &'a [f64],
        /// Relative size of each command's nudge.
        nudge: f64,
    },
    /// Commands given for every step (e.g. replayed from another engine's
    /// closed-loop run), starting at rest at `start`.
    Open {
        /// Start coordinates.
        start: &'a [f64],
        /// One command vector per step.
        commands: &'a [Vec<f64>],
    },
}

/// Round-off-sized nudges of commands: `u (1 + s size)` with a floor of 1
/// in the command's unit, `s` a pseudo-random sign per command from a fixed
/// xorshift64 sequence, so runs repeat bit for bit.
#[derive(Debug, Clone)]
pub struct Nudge {
    state: u64,
}

impl Default for Nudge {
    fn default() -> Self {
        Nudge {
            state: 0x9E37_79B9_7F4A_7C15,
        }
    }
}

impl Nudge {
    /// Nudges every command of `u` by `size` (relative).
    pub fn apply(&mut self, size: f64, u: &mut [f64]) {
        for v in u {
            self.state ^= self.state << 13;
            self.state ^= self.state >> 7;
            self.state ^= self.state << 17;
            let sign = if self.state & 1 == 0 { 1.0 } else { -1.0 };
            *v += sign * size * v.abs().max(1.0);
        }
    }
}

/// Runs `engine` through `trajectory` under `controller`, logging every
/// `every`-th step (and the last), reporting progress to `ctx`.
pub fn run(
    engine: &mut dyn Engine,
    trajectory: &Trajectory,
    controller: &Controller,
    every: usize,
    ctx: &RunContext,
) -> Result<Vec<Sample>, EngineError> {
    let steps = closed_steps(engine.timestep(), trajectory, ctx)?;
    run_drive(
        engine,
        &Drive::Closed {
            trajectory,
            controller,
        },
        steps,
        every,
        ctx,
    )
}

/// As [`run`], handing every sample to `each` as it is taken instead of
/// keeping any: a caller that needs only summaries of the run (peaks, a
/// last value) pays no memory per step and no allocation.
pub fn run_each(
    engine: &mut dyn Engine,
    trajectory: &Trajectory,
    controller: &Controller,
    ctx: &RunContext,
    each: &mut dyn FnMut(&Sample),
) -> Result<(), EngineError> {
    let steps = closed_steps(engine.timestep(), trajectory, ctx)?;
    run_drive_each(
        engine,
        &Drive::Closed {
            trajectory,
            controller,
        },
        steps,
        ctx,
        &mut |_, s| each(s),
    )
}

/// The steps of a closed-loop run through `trajectory` at the engine's
/// step, refused when the step is not positive or the count is over the
/// budget.
fn closed_steps(dt: f64, trajectory: &Trajectory, ctx: &RunContext) -> Result<usize, EngineError> {
    let steps = trajectory.duration() / dt;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(EngineError::Step(dt));
    }
    // A run asking for more steps than the budget is refused up front
    // rather than allocating or running for hours.
    ctx.budget
        .check(Kind::Steps, steps, || {
            format!("a {} s motion at a {dt} s step", trajectory.duration())
        })
        .map_err(EngineError::Budget)?;
    Ok(steps.round() as usize)
}

/// Runs `engine` for `steps` steps under `drive`, logging every `every`-th
/// step (and the last).
pub fn run_drive(
    engine: &mut dyn Engine,
    drive: &Drive<'_>,
    steps: usize,
    every: usize,
    ctx: &RunContext,
) -> Result<Vec<Sample>, EngineError> {
    let mut out = Vec::new();
    run_drive_into(engine, drive, steps, every, ctx, &mut out)?;
    Ok(out)
}

/// As [`run_drive`], appending the samples to `out` as they are taken, so
/// a run that fails part way keeps what it logged before the failure.
pub fn run_drive_into(
    engine: &mut dyn Engine,
    drive: &Drive<'_>,
    steps: usize,
    every: usize,
    ctx: &RunContext,
    out: &mut Vec<Sample>,
) -> Result<(), EngineError> {
    if every == 0 {
        return Err(EngineError::LogInterval);
    }
    run_drive_each(engine, drive, steps, ctx, &mut |k, s| {
        if k == 0 {
            // Reserve for the samples kept, at most a million up front, once
            // the loop has checked the steps against the budget.
            out.reserve((steps / every + 2).min(1 << 20));
        }
        if k % every == 0 || k == steps {
            out.push(s.clone());
        }
    })
}

/// Runs `engine` for `steps` steps under `drive`, handing each step's
/// sample (step `k` from 0 to `steps`) to `each`. The loop reuses one
/// sample, one state and one reference vector, so it allocates nothing
/// per step of its own (what `each` keeps is its business).
pub fn run_drive_each(
    engine: &mut dyn Engine,
    drive: &Drive<'_>,
    steps: usize,
    ctx: &RunContext,
    each: &mut dyn FnMut(usize, &Sample),
) -> Result<(), EngineError> {
    let n = engine.n_joints();
    let dt = engine.timestep();
    ctx.budget
        .check(Kind::Steps, steps as f64, || {
            format!("a run of {steps} steps")
        })
        .map_err(EngineError::Budget)?;
    let start: Vec<f64> = match drive {
        Drive::Closed {
            trajectory,
            controller,
        }
        | Drive::ClosedPerturbed {
            trajectory,
            controller,
            ..
        } => {
            let start = match drive {
                Drive::ClosedPerturbed { start, .. } => start.to_vec(),
                _ => trajectory.start(),
            };
            if trajectory.joints.len() != n || controller.joints.len() != n || start.len() != n {
                return Err(EngineError::Joints {
                    trajectory: trajectory.joints.len(),
                    controller: controller.joints.len(),
                    engine: n,
                });
            }
            start
        }
        Drive::Open { start, commands } => {
            if commands.len() < steps + 1 {
                return Err(EngineError::Commands {
                    have: commands.len(),
                    need: steps + 1,
                });
            }
            if start.len() != n || commands.iter().any(|c| c.len() != n) {
                return Err(EngineError::CommandWidth(n));
            }
            start.to_vec()
        }
    };
    engine.reset(&start)?;
    let mut energy = Energy::default();
    let mut u = vec![0.0; n];
    let mut nudge = Nudge::default();
    let mut sample = Sample::default();
    let mut state = JointState::default();
    let mut references = Vec::with_capacity(n);
    for k in 0..=steps {
        // Time from the step count, not accumulated, so both engines agree exactly.
        let t = k as f64 * dt;
        match drive {
            Drive::Closed {
                trajectory,
                controller,
            }
            | Drive::ClosedPerturbed {
                trajectory,
                controller,
                ..
            } => {
                engine.state_into(&mut state);
                trajectory.at_into(t, &mut references);
                controller.command_into(&references, &state.q, &state.qd, &mut u);
                if let Drive::ClosedPerturbed { nudge: size, .. } = drive {
                    nudge.apply(*size, &mut u);
                }
            }
            Drive::Open { commands, .. } => u.copy_from_slice(&commands[k]),
        }
        engine.evaluate_into(&u, &mut sample)?;
        energy.take(t, dt, &mut sample);
        each(k, &sample);
        if k < steps {
            engine.step(&u)?;
        }
        if k < steps && (k + 1) % REPORT_EVERY == 0 {
            ctx.advance(REPORT_EVERY as f64 * dt);
            ctx.check_interrupt()?;
        }
    }
    ctx.advance((steps % REPORT_EVERY) as f64 * dt);
    ctx.run_done();
    Ok(())
}

/// The run loop's energy: `integral of sum(p) dt` by the trapezoidal rule
/// over the samples taken so far.
#[derive(Debug, Clone, Copy, Default)]
struct Energy {
    e: f64,
    last_power: Option<f64>,
}

impl Energy {
    /// Stamps `sample`, evaluated at step time `t`, with its time and the
    /// energy up to it.
    fn take(&mut self, t: f64, dt: f64, sample: &mut Sample) {
        sample.t = t;
        let power: f64 = sample.p.iter().sum();
        if let Some(prev) = self.last_power {
            self.e += 0.5 * (prev + power) * dt;
        }
        self.last_power = Some(power);
        sample.e = self.e;
    }
}

/// Engines of one robot run side by side, in lanes, at one time and one
/// step: one evaluation and one step serve every lane (a batched sweep:
/// one parameter set per lane). Each lane's samples are the bits its own
/// [`Engine`] gives.
pub trait LaneEngine {
    /// The lanes.
    fn lanes(&self) -> usize;
    /// Joints per lane.
    fn n_joints(&self) -> usize;
    /// The step, s (every lane's).
    fn timestep(&self) -> f64;
    /// [`Engine::reset`] in every lane.
    fn reset(&mut self, q: &[f64]) -> Result<(), EngineError>;
    /// [`Engine::state_into`] of lane `lane`.
    fn state_into(&self, lane: usize, out: &mut JointState);
    /// [`Engine::evaluate_into`] in every lane, lane `l` under `us[l]`.
    fn evaluate_into(&mut self, us: &[Vec<f64>], out: &mut [Sample]) -> Result<(), EngineError>;
    /// [`Engine::step`] in every lane, lane `l` under `us[l]`.
    fn step(&mut self, us: &[Vec<f64>]) -> Result<(), EngineError>;
}

/// [`run_each`] in every lane of `engine` at once, lane `l` under
/// `controllers[l]`: `each(l, sample)` gets lane `l`'s samples in order, the
/// bits [`run_each`] of the lane's own engine hands out. Fails where any
/// lane fails (the lanes then stand where they stopped).
pub fn run_lanes_each(
    engine: &mut dyn LaneEngine,
    trajectory: &Trajectory,
    controllers: &[Controller],
    ctx: &RunContext,
    each: &mut dyn FnMut(usize, &Sample),
) -> Result<(), EngineError> {
    let (lanes, n, dt) = (engine.lanes(), engine.n_joints(), engine.timestep());
    let steps = closed_steps(dt, trajectory, ctx)?;
    ctx.budget
        .check(Kind::Steps, steps as f64, || {
            format!("a run of {steps} steps")
        })
        .map_err(EngineError::Budget)?;
    let odd = controllers.iter().find(|c| c.joints.len() != n);
    if trajectory.joints.len() != n || controllers.len() != lanes || odd.is_some() {
        return Err(EngineError::Joints {
            trajectory: trajectory.joints.len(),
            controller: odd.or(controllers.first()).map_or(0, |c| c.joints.len()),
            engine: n,
        });
    }
    engine.reset(&trajectory.start())?;
    let mut energy = vec![Energy::default(); lanes];
    let mut us = vec![vec![0.0; n]; lanes];
    let mut samples = vec![Sample::default(); lanes];
    let mut state = JointState::default();
    let mut references = Vec::with_capacity(n);
    for k in 0..=steps {
        let t = k as f64 * dt;
        trajectory.at_into(t, &mut references);
        for (l, (u, c)) in us.iter_mut().zip(controllers).enumerate() {
            engine.state_into(l, &mut state);
            c.command_into(&references, &state.q, &state.qd, u);
        }
        engine.evaluate_into(&us, &mut samples)?;
        for (l, (sample, energy)) in samples.iter_mut().zip(&mut energy).enumerate() {
            energy.take(t, dt, sample);
            each(l, sample);
        }
        if k < steps {
            engine.step(&us)?;
        }
        if k < steps && (k + 1) % REPORT_EVERY == 0 {
            ctx.advance(lanes as f64 * REPORT_EVERY as f64 * dt);
            ctx.check_interrupt()?;
        }
    }
    ctx.advance(lanes as f64 * (steps % REPORT_EVERY) as f64 * dt);
    for _ in 0..lanes {
        ctx.run_done();
    }
    Ok(())
}

/// The CSV header of a run for joints with these names: `t`, then for each
/// kind of signal one column per joint (`q.<joint>`, ...), then `e`.
/// Names are quoted where CSV needs it ([`crate::output::csv_record`]).
pub fn csv_header(joints: &[String]) -> String {
    let mut fields = vec!["t".to_owned()];
    for kind in ["q", "qd", "qdd", "i", "u", "tau", "p"] {
        fields.extend(joints.iter().map(|j| format!("{kind}.{j}")));
    }
    fields.push("e".into());
    crate::output::csv_record(&fields)
}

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

/// Writes samples as CSV text (full round-trip precision), with the header
/// of [`csv_header`].
pub fn to_csv(samples: &[Sample], joints: &[String]) -> String {
    let mut s = String::with_capacity(samples.len() * (20 + 140 * joints.len()));
    s.push_str(&csv_header(joints));
    s.push('\n');
    for x in samples {
        push_number(&mut s, x.t);
        for v in [&x.q, &x.qd, &x.qdd, &x.i, &x.u, &x.tau, &x.p] {
            for v in v.iter() {
                s.push(',');
                push_number(&mut s, *v);
            }
        }
        s.push(',');
        push_number(&mut s, x.e);
        s.push('\n');
    }
    s
}

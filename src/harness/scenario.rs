//! One scenario: the robot both engines simulate (a trusted copy for MuJoCo
//! and a candidate for the bond graph, normally the same), the simulation
//! options, the shared controller and the motions, compiled once: the MJCF,
//! the MuJoCo model and the candidate's bond graph are made when the
//! scenario is, and every case, check and study gets engines (the data) for
//! those models, as MuJoCo and Pinocchio hand out data for one model.

use std::path::Path;
use std::sync::Arc;

use super::bondgraph_engine::{BondGraphEngine, Scheme, robot_dissipators};
use super::controller::Controller;
use super::engine::EngineError;
use super::mujoco_engine::MujocoEngine;
use super::trajectory::{Trajectory, TrajectoryError, default_sweeps, load_motions};
use super::user_model::{AttachError, UserModel};
use crate::input::Source;
use crate::mujoco::{Model, MujocoError, Version};
use crate::robot::bondgraph::{RobotGraph, RobotGraphError};
use crate::robot::{DriveFile, Integrator, Robot, RobotError, SimOptions};
use crate::run::RunContext;

/// Standard gravity, m/s^2 (ISO 80000-3): the default for robots read from
/// a URDF (a URDF gives none; Pinocchio's default is 9.81, which differs by
/// 3e-4 of every gravity torque).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The largest default time step for a robot from a URDF, s: 1 ms, a
/// common control period, refined where a drive's modes need it.
pub const MAX_DEFAULT_TIMESTEP: f64 = 1e-3;

/// An error setting a scenario up.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The robot or its drive file is unusable.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The trajectory file is unusable.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// MuJoCo refuses the robot's MJCF.
    #[error("MuJoCo rejects the MJCF of `{name}`: {source}")]
    Mujoco {
        /// The scenario.
        name: String,
        /// MuJoCo's error.
        #[source]
        source: MujocoError,
    },
    /// The bond graph of the robot cannot be built.
    #[error(transparent)]
    Graph(#[from] RobotGraphError),
    /// The user's model does not attach to the robot.
    #[error(transparent)]
    Attach(#[from] AttachError),
    /// A user's model on a robot with mimic joints: not handled yet.
    #[error(
        "a model file cannot be attached to `{robot}` yet: its joint `{joint}` mimics `{leader}`, and a user's model has no port for a mimic joint (verify and inverse take the robot itself)"
    )]
    MimicModel {
        /// The robot.
        robot: String,
        /// The mimic joint.
        joint: String,
        /// Its leader.
        leader: String,
    },
    /// The robot nests deeper than MuJoCo reads.
    #[error(transparent)]
    TooDeep(#[from] crate::robot::mjcf::TooDeep),
    /// No default step resolves a drive's fastest mode.
    #[error(transparent)]
    FastDrive(#[from] FastDrive),
    /// The mass matrix is too ill-conditioned for double precision.
    #[error(transparent)]
    IllConditioned(#[from] IllConditioned),
    /// The time step is above the scheme's stability limit.
    #[error(
        "{explanation}{cause} (robot `{name}` at rest at the start of its first motion, {conditions})"
    )]
    UnstableStep {
        /// The scenario.
        name: String,
        /// The limit and a step to use.
        explanation: String,
        /// Where the fastest mode comes from, when one joint's own
        /// dissipation explains it (`; ...`), or empty.
        cause: String,
        /// Under what inputs: zero commands (the open model, as an
        /// open-loop replay runs it) or the controller's loop closed.
        conditions: &'static str,
        /// A step to use, when the limit was found.
        suggested: Option<f64>,
    },
    /// A motion does not fit the robot.
    #[error("motion `{motion}`: {source}")]
    Motion {
        /// The motion.
        motion: String,
        /// How it does not fit.
        #[source]
        source: super::trajectory::MotionError,
    },
    /// The step check could not linearise the model.
    #[error("checking the time step: {0}")]
    StepCheck(#[source] crate::bondgraph::integrate::IntegrateError),
    /// The time step is not a positive number.
    #[error("the time step must be positive and finite, got {0} s")]
    Step(f64),
    /// An MJCF given with a time step that is not a positive number.
    #[error("the MJCF's time step must be positive and finite, got {0} s")]
    MjcfStep(f64),
    /// Gravity that is not a number.
    #[error("gravity must be finite, got {0}")]
    Gravity(f64),
    /// The two robots do not have the same joints.
    #[error("the two robots have different joints: {trusted:?} and {candidate:?}")]
    Joints {
        /// MuJoCo's robot's.
        trusted: Vec<String>,
        /// The bond graph's robot's.
        candidate: Vec<String>,
    },
    /// A controller loop per joint is needed.
    #[error("the controller has {loops} loops for {joints} joints")]
    Loops {
        /// Loops.
        loops: usize,
        /// Joints.
        joints: usize,
    },
    /// Two motions of one name.
    #[error(
        "two motions are named `{0}` (a joint of that name and the motion of all joints, or a trajectory file's [[motion]] twice): every motion needs a name of its own"
    )]
    DuplicateMotion(String),
    /// A motion shorter than one step.
    #[error(
        "motion `{motion}` lasts {duration} s, less than one {step} s step: nothing would be compared"
    )]
    ShortMotion {
        /// The motion.
        motion: String,
        /// Its duration, s.
        duration: f64,
        /// The step, s.
        step: f64,
    },
    /// Joints taken implicitly that the robot does not have, or with a
    /// scheme other than the linearly implicit Euler.
    #[error("{0}")]
    Implicit(String),
    /// A user's model under the linearly implicit Euler with joints taken
    /// implicitly: its resistors are not known to belong to joints.
    #[error(
        "the linearly implicit Euler takes joint {joints}'s damping and friction implicitly, but the model {model} is a user's bond graph, whose resistors armbond does not map to joints: give --integrator rk4 with --dt at a stable step"
    )]
    ImplicitUserModel {
        /// The joints, named.
        joints: String,
        /// The model file.
        model: String,
    },
    /// Damping under Euler, which the two engines integrate differently.
    #[error(
        "joint `{0}` has damping and the integrator is Euler: MuJoCo 2.2's Euler integrates damping implicitly, the bond graph's semi-implicit Euler explicitly, so the matched comparison would differ by design; use RK4"
    )]
    EulerWithDamping(String),
}

/// How a robot read from a URDF is simulated: the time step (default:
/// [`default_timestep`]), the scheme, gravity and the joints locked.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfSettings {
    /// The robot file is MJCF, read through MuJoCo's compiled model
    /// ([`crate::harness::mjcf_input`]).
    pub mjcf: bool,
    /// With `mjcf`: simulate the file's own gravity (along -z) in place of
    /// `gravity` (the command line's choice when `--gravity` is not given).
    pub file_gravity: bool,
    /// The time step, s (`None`: the robot's default).
    pub dt: Option<f64>,
    /// The fixed-step scheme.
    pub integrator: Integrator,
    /// The magnitude of gravity along world -z, m/s^2.
    pub gravity: f64,
    /// Joints welded where they stand, each at a position or at its rest
    /// (see [`Robot::lock`]), in order.
    pub locks: Vec<(String, Option<f64>)>,
}

impl Default for UrdfSettings {
    /// The robot's default step, RK4, standard gravity.
    fn default() -> Self {
        UrdfSettings {
            mjcf: false,
            file_gravity: false,
            dt: None,
            integrator: Integrator::Rk4,
            gravity: STANDARD_GRAVITY,
            locks: Vec::new(),
        }
    }
}

/// What a scenario is made of: robots, options, controller and motions.
#[derive(Debug, Clone)]
pub struct Setup {
    /// A label for case names and files, e.g. `harvest` or `ur5`.
    pub name: String,
    /// The robot MuJoCo simulates.
    pub trusted: Robot,
    /// The robot the bond graph is generated from.
    pub candidate: Robot,
    /// Time step, integrator, gravity.
    pub options: SimOptions,
    /// The shared controller.
    pub controller: Controller,
    /// Named motions.
    pub motions: Vec<(String, Trajectory)>,
    /// The MuJoCo version the trusted robot runs in.
    pub mujoco: Version,
    /// How its drives' DC motors are written in the MJCF.
    pub motors: crate::robot::mjcf::MotorForm,
}

/// The energy of a bond-graph run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum CaseEnergy {
    /// The generated graph's, by joint and body.
    Robot(crate::robot::bondgraph::RobotEnergy),
    /// A user's model's, per element.
    Model(ModelEnergy),
}

/// A user's model's energy over a run, per element, J.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModelEnergy {
    /// Energy each source delivered.
    pub supplied: Vec<(String, f64)>,
    /// Energy each resistor dissipated.
    pub dissipated: Vec<(String, f64)>,
    /// Change of the energy each storage element holds.
    pub stored_change: Vec<(String, f64)>,
    /// `supplied - dissipated - change in stored`.
    pub residual: f64,
    /// The residual relative to the largest flow of energy.
    pub relative_residual: f64,
}

impl ModelEnergy {
    /// The ledger's totals per element.
    pub fn of(l: &crate::bondgraph::ledger::Ledger) -> ModelEnergy {
        ModelEnergy {
            supplied: l.supplied.clone(),
            dissipated: l.dissipated.clone(),
            stored_change: l
                .stored_start
                .iter()
                .zip(&l.stored_end)
                .map(|((n, a), (_, b))| (n.clone(), b - a))
                .collect(),
            residual: l.residual(),
            relative_residual: l.residual() / l.scale().max(f64::MIN_POSITIVE),
        }
    }
}

/// Robots, options, controller and motions of one verification, with the
/// models compiled from them. Immutable once made: what changes a model
/// makes a new scenario ([`Scenario::with_timestep`]). Cloning shares the
/// compiled models.
#[derive(Clone)]
pub struct Scenario {
    setup: Setup,
    mjcf: Arc<str>,
    mujoco: Arc<Model>,
    /// For a robot with mimic joints: the MuJoCo models whose constraints
    /// yield [`crate::robot::mjcf::MIMIC_CHECK_FACTORS`] times as much, the
    /// check runs that measure their softness (empty without).
    softened: Vec<Arc<Model>>,
    graph: Arc<RobotGraph>,
    /// The model under test, when the user brings one: it takes the
    /// generated graph's place on the bond-graph side.
    user: Option<Arc<UserModel>>,
}

impl std::fmt::Debug for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scenario")
            .field("setup", &self.setup)
            .finish_non_exhaustive()
    }
}

impl Scenario {
    /// A scenario, checked and compiled: a positive finite time step, every
    /// motion named once, at least one step long and inside the joint
    /// limits, a controller loop per joint, the two robots with the same
    /// joints; then the MJCF and the MuJoCo model of the trusted robot and
    /// the bond graph of the candidate, each compiled once (reported to
    /// `ctx` as compiled), and the step checked against the scheme's
    /// stability limit.
    pub fn new(setup: Setup, ctx: &RunContext) -> Result<Scenario, ScenarioError> {
        setup.check()?;
        let (mjcf, mujoco, softened) = setup.compile_mujoco_models(ctx, "")?;
        let graph = RobotGraph::build(setup.candidate.clone(), setup.options.gravity)?;
        ctx.compiled(&format!("bond graph {}", setup.name));
        let scenario = Scenario {
            setup,
            mjcf,
            mujoco: Arc::new(mujoco),
            softened,
            graph: Arc::new(graph),
            user: None,
        };
        scenario.check_timestep(ctx)?;
        Ok(scenario)
    }

    /// The same scenario with the user's model file `source` on the
    /// bond-graph side, attached to the candidate robot
    /// ([`UserModel::attach`], gravity bound to the scenario's), compiled
    /// once (reported to `ctx`) and its step checked like the robot's.
    pub fn with_model(&self, source: &Source, ctx: &RunContext) -> Result<Scenario, ScenarioError> {
        let robot = &self.setup.candidate;
        if let Some(f) = robot.followers.first() {
            return Err(ScenarioError::MimicModel {
                robot: robot.name.clone(),
                joint: f.joint.name.clone(),
                leader: robot.joints[f.leader].name.clone(),
            });
        }
        let q0 = self.setup.start();
        let user = UserModel::attach(
            source,
            &self.setup.candidate,
            self.setup.options.gravity,
            &q0,
        )?;
        ctx.compiled(&format!("user model {}", source.path().display()));
        self.check_step_both(
            &mut user.file.system(),
            &user.ports,
            &user.rest_state(&q0),
            format!(
                "{} (the model {})",
                self.setup.name,
                source.path().display()
            ),
        )?;
        Ok(Scenario {
            user: Some(Arc::new(user)),
            ..self.clone()
        })
    }

    /// The model under test, when the user brought one.
    pub fn user_model(&self) -> Option<&UserModel> {
        self.user.as_deref()
    }

    /// The same scenario at another time step: the MJCF and the MuJoCo
    /// model are compiled again (the step is part of them), the bond graph
    /// is shared (it does not depend on the step).
    pub fn with_timestep(&self, dt: f64, ctx: &RunContext) -> Result<Scenario, ScenarioError> {
        let mut setup = self.setup.clone();
        setup.options.timestep = dt;
        setup.check()?;
        self.recompiled(setup, &format!(" at {dt} s"), ctx)
    }

    /// This scenario with `setup`'s MuJoCo models compiled (`label` says
    /// what changed) and the same bond graph.
    fn recompiled(
        &self,
        setup: Setup,
        label: &str,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        let (mjcf, mujoco, softened) = setup.compile_mujoco_models(ctx, label)?;
        Ok(Scenario {
            setup,
            mjcf,
            mujoco: Arc::new(mujoco),
            softened,
            graph: self.graph.clone(),
            user: self.user.clone(),
        })
    }

    /// The same scenario with its trusted robot in another MuJoCo version,
    /// named `NAME-mujoco-RELEASE` when `rename`; the bond graph is shared,
    /// only the MuJoCo models are compiled again.
    pub fn with_mujoco(
        &self,
        version: Version,
        rename: bool,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        self.with_mujoco_motors(version, self.setup.motors, rename, ctx)
    }

    /// [`Scenario::with_mujoco`] with the drives' motors written as `motors`
    /// says (MuJoCo's own `dcmotor` needs 4.1).
    pub fn with_mujoco_motors(
        &self,
        version: Version,
        motors: crate::robot::mjcf::MotorForm,
        rename: bool,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        let mut setup = self.setup.clone();
        setup.mujoco = version;
        setup.motors = motors;
        if rename {
            setup.name = format!("{}-mujoco-{version}", setup.name);
        }
        self.recompiled(setup, &format!(" in MuJoCo {version}"), ctx)
    }

    /// The joints taken implicitly, named and joined (`a`, `b`).
    pub fn implicit_names(&self) -> String {
        implicit_names(&self.setup.candidate, &self.setup.options.implicit)
    }

    /// What the scenario is made of.
    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    /// Its label.
    pub fn name(&self) -> &str {
        &self.setup.name
    }

    /// The robot MuJoCo simulates.
    pub fn trusted(&self) -> &Robot {
        &self.setup.trusted
    }

    /// The robot the bond graph is generated from.
    pub fn candidate(&self) -> &Robot {
        &self.setup.candidate
    }

    /// Time step, integrator, gravity.
    pub fn options(&self) -> &SimOptions {
        &self.setup.options
    }

    /// The shared controller.
    pub fn controller(&self) -> &Controller {
        &self.setup.controller
    }

    /// Named motions.
    pub fn motions(&self) -> &[(String, Trajectory)] {
        &self.setup.motions
    }

    /// The MJCF of the trusted robot.
    pub fn mjcf(&self) -> &str {
        &self.mjcf
    }

    /// The trusted robot in MuJoCo.
    pub fn mujoco_model(&self) -> &Model {
        &self.mujoco
    }

    /// The candidate robot's bond graph.
    pub fn bond_graph(&self) -> &RobotGraph {
        &self.graph
    }

    /// A MuJoCo engine (new data) on the scenario's model.
    pub fn mujoco_engine(&self) -> Result<MujocoEngine<'_>, EngineError> {
        self.stepping(MujocoEngine::new(&self.mujoco, &self.setup.trusted)?)
    }

    /// `engine` stepping as the options say: MuJoCo's own step, or the
    /// linearly implicit Euler over its forward dynamics.
    fn stepping<'s>(&self, engine: MujocoEngine<'s>) -> Result<MujocoEngine<'s>, EngineError> {
        match self.setup.options.integrator {
            Integrator::LinearlyImplicitEuler => {
                engine.stepping_implicit(&self.setup.options.implicit)
            }
            _ => Ok(engine),
        }
    }

    /// For a robot with mimic joints, MuJoCo engines on the models whose
    /// constraints yield [`crate::robot::mjcf::MIMIC_CHECK_FACTORS`] times
    /// as much; empty without mimic joints.
    pub fn softened_mujoco_engines(&self) -> Result<Vec<MujocoEngine<'_>>, EngineError> {
        self.softened
            .iter()
            .map(|m| self.stepping(MujocoEngine::new(m, &self.setup.trusted)?))
            .collect()
    }

    /// A bond-graph engine (new workspace and state) on the scenario's
    /// bond graph (the user's model when there is one, else the generated
    /// graph), stepping by the scenario's time step with `scheme`.
    pub fn bondgraph_engine(&self, scheme: Scheme) -> Result<BondGraphEngine<'_>, EngineError> {
        let dt = self.setup.options.timestep;
        let implicit = match scheme {
            Scheme::Fixed(Integrator::LinearlyImplicitEuler) => &self.setup.options.implicit[..],
            _ => &[],
        };
        match &self.user {
            Some(_) if !implicit.is_empty() => Err(EngineError::Implicit(
                "a user's model names no joint resistors to take implicitly".into(),
            )),
            Some(u) => Ok(BondGraphEngine::on(
                u.file.system(),
                u.ports.clone(),
                u.rest.clone(),
                scheme,
                dt,
            )?
            .explaining(Box::new(move |t, x1, x2, inputs| {
                u.explain_nonfinite(t, dt, x1, x2, inputs)
            }))),
            None => BondGraphEngine::new(&self.graph, scheme, dt)?
                .implicit(robot_dissipators(&self.graph, implicit)?),
        }
    }

    /// The energy of a bond-graph run, grouped: by joint and body for the
    /// generated graph, per element for a user's model.
    pub fn summarize(&self, ledger: &crate::bondgraph::ledger::Ledger) -> CaseEnergy {
        match &self.user {
            Some(_) => CaseEnergy::Model(ModelEnergy::of(ledger)),
            None => CaseEnergy::Robot(self.graph.summarize(ledger)),
        }
    }

    /// The step check of [`Scenario::new`] at the time step and integrator of a
    /// MuJoCo model given for this scenario's robot (`simulate --mjcf`),
    /// whose step the scenario did not choose. MuJoCo's implicit integrator
    /// has no explicit limit and is not checked.
    pub fn check_model_step(&self, model: &Model) -> Result<(), ScenarioError> {
        let integrator = match model.integrator() {
            crate::mujoco::Integrator::Euler => Integrator::Euler,
            crate::mujoco::Integrator::Rk4 => Integrator::Rk4,
            crate::mujoco::Integrator::Other(_) => return Ok(()),
        };
        let dt = model.timestep();
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ScenarioError::MjcfStep(dt));
        }
        self.check_step_of(&self.graph, integrator, dt)
    }

    /// Refuses a time step above the stability limit of the scheme on the
    /// trusted robot, at the start of the first motion with zero commands
    /// (see [`crate::bondgraph::stability`]): the error names the limit and
    /// a step to use. MuJoCo's step and the bond graph's are the same
    /// scheme in matched mode, so one check serves both engines. The
    /// compiled graph serves when the two robots are the same; a different
    /// trusted robot gets a graph of its own for the check.
    fn check_timestep(&self, ctx: &RunContext) -> Result<(), ScenarioError> {
        let (kind, dt) = (self.setup.options.integrator, self.setup.options.timestep);
        if self.setup.trusted == self.setup.candidate {
            return self.check_step_of(&self.graph, kind, dt);
        }
        let trusted = RobotGraph::build(self.setup.trusted.clone(), self.setup.options.gravity)?;
        ctx.compiled(&format!(
            "bond graph {} (MuJoCo's robot, for the step check)",
            self.setup.name
        ));
        self.check_step_of(&trusted, kind, dt)
    }

    fn check_step_of(
        &self,
        graph: &RobotGraph,
        kind: Integrator,
        dt: f64,
    ) -> Result<(), ScenarioError> {
        let q0 = self.setup.start();
        let mut system = crate::bondgraph::simulate::System::new(&graph.model);
        if kind == Integrator::LinearlyImplicitEuler {
            let dissipators = robot_dissipators(graph, &self.setup.options.implicit)
                .map_err(|e| ScenarioError::Implicit(e.to_string()))?;
            system
                .set_implicit(dissipators)
                .map_err(|e| ScenarioError::Implicit(e.to_string()))?;
        }
        self.check_step_at(
            &mut system,
            &super::bondgraph_engine::robot_ports(graph),
            &graph.rest_state(&q0),
            self.setup.name.clone(),
            kind,
            dt,
            Some(&graph.robot),
        )
    }

    /// [`Scenario::check_step_at`] at the scenario's own scheme and step.
    fn check_step_both(
        &self,
        system: &mut crate::bondgraph::simulate::System<'_>,
        ports: &[super::bondgraph_engine::JointPorts],
        x0: &[f64],
        name: String,
    ) -> Result<(), ScenarioError> {
        let (kind, dt) = (self.setup.options.integrator, self.setup.options.timestep);
        if kind == Integrator::LinearlyImplicitEuler && !self.setup.options.implicit.is_empty() {
            return Err(ScenarioError::ImplicitUserModel {
                joints: self.implicit_names(),
                model: name,
            });
        }
        self.check_step_at(system, ports, x0, name, kind, dt, None)
    }

    /// The step check of one bond graph (`system`, its joints at `ports`,
    /// from state `x0`), twice: the open model under zero commands, which
    /// an open-loop replay runs, then the loop closed by the scenario's
    /// controller (sampled and held over each step) at the reference of the
    /// first motion's start, which every closed-loop case runs. The second
    /// catches a controller whose gains make a mode faster than the step
    /// allows though the open model is slow (the default PD on a coupled
    /// chain: each joint's derivative gain is tuned on its own inertia,
    /// but acts on the far smaller inertia it sees with the joints beyond
    /// it free).
    #[allow(clippy::too_many_arguments)]
    fn check_step_at(
        &self,
        system: &mut crate::bondgraph::simulate::System<'_>,
        ports: &[super::bondgraph_engine::JointPorts],
        x0: &[f64],
        name: String,
        kind: Integrator,
        dt: f64,
        robot: Option<&Robot>,
    ) -> Result<(), ScenarioError> {
        use super::bondgraph_engine::combine;
        use crate::bondgraph::stability::{check_step_with, suggested_step};
        let make = |h: f64| kind.integrator(h);
        let references = self.setup.motions[0].1.at(0.0);
        let controller = &self.setup.controller;
        let base = system.inputs().to_vec();
        let closed = |x: &[f64], u: &mut [f64]| {
            u.copy_from_slice(&base);
            let q: Vec<f64> = ports.iter().map(|p| x[p.angle_state]).collect();
            let qd: Vec<f64> = ports.iter().map(|p| combine(&p.speed, x)).collect();
            for (p, c) in ports.iter().zip(controller.command(&references, &q, &qd)) {
                u[p.command.index()] = c;
            }
        };
        let cases: [(
            Option<&crate::bondgraph::stability::Feedback<'_>>,
            &'static str,
        ); 2] = [
            (None, "commands zero"),
            (
                Some(&closed),
                "under its controller: the PD loops and gravity compensation closed, each command held over a step",
            ),
        ];
        for (feedback, conditions) in cases {
            let check = check_step_with(system, &make, 0.0, x0, dt, feedback)
                .map_err(ScenarioError::StepCheck)?;
            system.set_inputs(&base);
            if !check.is_stable() {
                let cause = robot.map_or_else(String::new, |r| {
                    let kd: Vec<f64> = match feedback {
                        // A torque source's derivative gain damps as the
                        // joint's own damping does (a drive's is a voltage).
                        Some(_) => r
                            .joints
                            .iter()
                            .zip(&controller.joints)
                            .map(|(j, g)| if j.drive.is_none() { g.kd } else { 0.0 })
                            .collect(),
                        None => Vec::new(),
                    };
                    dissipation_cause(
                        r,
                        &self.setup.start(),
                        &kd,
                        &self.setup.options.implicit,
                        check.fastest_rate,
                    )
                });
                return Err(ScenarioError::UnstableStep {
                    name,
                    explanation: check.explain(kind.name()),
                    cause,
                    conditions,
                    suggested: check.limit.map(suggested_step),
                });
            }
        }
        Ok(())
    }

    /// A robot from a URDF (and an optional drive file and trajectory
    /// file), each read once as a [`Source`], with the default sweeps (or
    /// the file's motions) and controller, simulated as `settings` say.
    pub fn from_sources(
        urdf: &Source,
        drives: Option<&Source>,
        trajectory: Option<&Source>,
        settings: &UrdfSettings,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        let drives = drives
            .map(|d| DriveFile::from_toml_str(&d.text, d.path()))
            .transpose()?;
        let mut robot = Robot::from_urdf_str(&urdf.text, urdf.path(), drives.as_ref())?;
        for (joint, at) in &settings.locks {
            robot.lock(joint, *at)?;
        }
        for n in &robot.notes {
            ctx.note(&format!("{}: {n}", urdf.path().display()));
        }
        let name = urdf
            .path()
            .file_stem()
            .map_or_else(|| robot.name.clone(), |s| s.to_string_lossy().into_owned());
        let motions = match trajectory {
            Some(t) => Some(load_motions(&t.text, t.path(), &robot)?),
            None => None,
        };
        Self::from_robot(name, robot, motions, settings, ctx)
    }

    /// [`Scenario::from_sources`] from paths: the URDF and the optional
    /// drive and trajectory files read here.
    pub fn from_files(
        urdf: &Path,
        drives: Option<&Path>,
        trajectory: Option<&Path>,
        settings: &UrdfSettings,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        let read = |p: &Path, limit| Source::read(p, limit).map_err(RobotError::from);
        let urdf = read(urdf, crate::robot::MAX_URDF_BYTES)?;
        let drives = drives
            .map(|d| read(d, crate::robot::drives::MAX_DRIVE_BYTES))
            .transpose()?;
        let trajectory = trajectory
            .map(|t| read(t, super::trajectory::MAX_TRAJECTORY_BYTES))
            .transpose()?;
        Self::from_sources(&urdf, drives.as_ref(), trajectory.as_ref(), settings, ctx)
    }

    /// [`Scenario::from_files`] without a trajectory file: the default
    /// sweeps.
    pub fn from_urdf(
        urdf: &Path,
        drives: Option<&Path>,
        settings: &UrdfSettings,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        Self::from_files(urdf, drives, None, settings, ctx)
    }

    /// A scenario for a robot already read: `motions` (or the default
    /// sweeps), the default controller (its gravity compensation at the
    /// settings' gravity), simulated as `settings` say. Every way a URDF
    /// robot enters (`--urdf`, the fuzz targets) goes through here.
    pub fn from_robot(
        name: String,
        robot: Robot,
        motions: Option<Vec<(String, Trajectory)>>,
        settings: &UrdfSettings,
        ctx: &RunContext,
    ) -> Result<Scenario, ScenarioError> {
        let (dt, integrator, gravity) = (settings.dt, settings.integrator, settings.gravity);
        if let (Integrator::Euler, Some(j)) =
            (integrator, robot.joints.iter().find(|j| j.damping > 0.0))
        {
            return Err(ScenarioError::EulerWithDamping(j.name.clone()));
        }
        let motions = motions.unwrap_or_else(|| default_sweeps(&robot));
        let q0 = motions[0].1.start();
        if let Some(ill) = ill_conditioned(&robot, &q0) {
            return Err(ill.into());
        }
        let controller = Controller::default_for(&robot, &q0, gravity);
        let timestep = match dt {
            Some(dt) => dt,
            None => default_timestep(&robot, &q0)?,
        };
        let options = SimOptions {
            model_name: name.clone(),
            timestep,
            integrator,
            gravity,
            implicit: match integrator {
                Integrator::LinearlyImplicitEuler => stiff_joints(&robot, &q0, timestep),
                _ => Vec::new(),
            },
        };
        let mut setup = Setup {
            name,
            trusted: robot.clone(),
            candidate: robot,
            options,
            controller,
            motions,
            mujoco: Default::default(),
            motors: Default::default(),
        };
        // The default step is a rule of thumb on the drives' modes; where
        // the step check finds RK4 unstable there because of joints' own
        // damping and friction, those joints are taken implicitly by the
        // linearly implicit Euler at the same step, with a note; where it
        // is still unstable (or the cause is elsewhere: a fast loop), the
        // step the check names is taken, with a note, down to
        // MIN_CHOSEN_TIMESTEP. A step the user gave is never changed, nor
        // the scheme at it: it is refused with the step to use.
        let mut switched = false;
        for _ in 0..MAX_STEP_CHOICES + 1 {
            let result = Scenario::new(setup.clone(), ctx);
            // The joints to take implicitly, when RK4 at the default step
            // is unstable from their own dissipation (found once: the
            // search is O(joints^3 log joints)).
            let stiff = match &result {
                Err(ScenarioError::UnstableStep { cause, .. })
                    if dt.is_none()
                        && !switched
                        && setup.options.integrator == Integrator::Rk4
                        && !cause.is_empty() =>
                {
                    Some(stiff_joints(&setup.candidate, &q0, setup.options.timestep))
                        .filter(|s| !s.is_empty())
                }
                _ => None,
            };
            match (result, stiff) {
                (
                    Err(ScenarioError::UnstableStep {
                        conditions, cause, ..
                    }),
                    Some(stiff),
                ) => {
                    switched = true;
                    ctx.note(&format!(
                        "{}: RK4 at the default step of {:e} s is unstable for this robot ({conditions}{cause}); taking the damping and friction of joint {} implicitly instead, by the linearly implicit Euler in both engines (armbond steps MuJoCo's forward dynamics), at the same step (pass --dt to keep RK4 at a step of your choice)",
                        setup.name,
                        setup.options.timestep,
                        implicit_names(&setup.candidate, &stiff)
                    ));
                    setup.options.integrator = Integrator::LinearlyImplicitEuler;
                    setup.options.implicit = stiff;
                }
                (
                    Err(ScenarioError::UnstableStep {
                        suggested: Some(h),
                        conditions,
                        cause,
                        ..
                    }),
                    None,
                ) if dt.is_none() && h < setup.options.timestep && h >= MIN_CHOSEN_TIMESTEP => {
                    ctx.note(&format!(
                        "{}: the default step of {:e} s is unstable for this robot ({conditions}{cause}); using {h:e} s, the step the check names (pass --dt to choose one)",
                        setup.name, setup.options.timestep
                    ));
                    setup.options.timestep = h;
                }
                (other, _) => return other,
            }
        }
        Scenario::new(setup, ctx)
    }

    /// Where a finite, valid model makes no physical sense for its motions,
    /// one sentence each (empty: plausible). For every motion, sampled at
    /// [`PLAUSIBILITY_SAMPLES`] points, each joint's reference needs the
    /// effort `M(q) qdd + b qd + g(q)` (Coriolis terms left out: a lower
    /// bound); a drive gives at most `N Kt (V - Ke N |qd|) / R` at speed
    /// `qd` from its supply `V` (the DC motor's torque-speed line), a torque
    /// source at most its URDF effort limit. A joint past that line cannot
    /// follow the motion: it is held by gravity, or the gearbox is too slow
    /// for the stroke. Checked on both robots when they differ.
    pub fn implausibilities(&self) -> Vec<String> {
        use rayon::prelude::*;
        let s = &self.setup;
        let robots: &[(&Robot, &str)] = if s.trusted == s.candidate {
            &[(&s.trusted, "")]
        } else {
            &[
                (&s.trusted, " (MuJoCo's robot)"),
                (&s.candidate, " (the bond graph's robot)"),
            ]
        };
        // Each motion's check is independent (O(samples x bodies x
        // joints)); on a 102-motion robot they were 6.8 s of one thread
        // before any case could start, so they run on the pool, the
        // warnings kept in motion order.
        let checks: Vec<(&Robot, &str, &str, &Trajectory)> = robots
            .iter()
            .flat_map(|&(robot, which)| {
                s.motions
                    .iter()
                    .map(move |(name, traj)| (robot, which, name.as_str(), traj))
            })
            .collect();
        checks
            .par_iter()
            .filter_map(|&(robot, which, name, traj)| {
                effort_shortfall(robot, s.options.gravity, traj)
                    .map(|w| format!("scenario `{}`{which}, motion `{name}`: {w}", s.name))
            })
            .collect()
    }

    /// A motion by name.
    pub fn motion(&self, name: &str) -> Option<&Trajectory> {
        self.setup
            .motions
            .iter()
            .find(|(n, _)| n == name)
            .map(|x| &x.1)
    }

    /// Number of steps of a motion.
    pub fn steps(&self, trajectory: &Trajectory) -> usize {
        (trajectory.duration() / self.setup.options.timestep).round() as usize
    }
}

impl Setup {
    /// The trusted robot's MJCF and MuJoCo's compilation of it.
    /// The MJCF and MuJoCo's model of the trusted robot and, with mimic
    /// joints, the models whose constraints yield more (the check runs),
    /// each reported to `ctx` as compiled (`label` added to the name).
    #[allow(clippy::type_complexity)]
    fn compile_mujoco_models(
        &self,
        ctx: &RunContext,
        label: &str,
    ) -> Result<(Arc<str>, Model, Vec<Arc<Model>>), ScenarioError> {
        use crate::robot::mjcf::{MIMIC_CHECK_FACTORS, MIMIC_IMPEDANCE, mimic_impedance};
        let (mjcf, mujoco) = self.compile_mujoco(MIMIC_IMPEDANCE)?;
        ctx.compiled(&format!("MuJoCo model {}{label}", self.name));
        let mut softened = Vec::new();
        if !self.trusted.followers.is_empty() {
            for k in MIMIC_CHECK_FACTORS {
                let (_, m) = self.compile_mujoco(mimic_impedance(k))?;
                ctx.compiled(&format!(
                    "MuJoCo model {}{label} (its mimic constraints yielding {k} times as much)",
                    self.name
                ));
                softened.push(Arc::new(m));
            }
        }
        Ok((mjcf, mujoco, softened))
    }

    /// Its mimic constraints at impedance `impedance`.
    fn compile_mujoco(&self, impedance: f64) -> Result<(Arc<str>, Model), ScenarioError> {
        crate::robot::mjcf::check_depth(&self.trusted)?;
        let mjcf: Arc<str> = crate::robot::mjcf::write_with_impedance(
            &self.trusted,
            &self.options,
            impedance,
            self.motors,
        )
        .into();
        let name = format!("{}.xml", self.options.model_name);
        let mujoco = crate::robot::mjcf::load(&self.trusted, &mjcf, &name, self.mujoco).map_err(
            |source| ScenarioError::Mujoco {
                name: self.name.clone(),
                source,
            },
        )?;
        Ok((mjcf, mujoco))
    }

    /// The joints at the start of the first motion (all zero without one).
    pub fn start(&self) -> Vec<f64> {
        self.motions
            .first()
            .map_or_else(|| vec![0.0; self.trusted.joints.len()], |m| m.1.start())
    }

    /// The checks of [`Scenario::new`] that need no model.
    fn check(&self) -> Result<(), ScenarioError> {
        let options = &self.options;
        if !(options.timestep.is_finite() && options.timestep > 0.0) {
            return Err(ScenarioError::Step(options.timestep));
        }
        if !options.implicit.is_empty() && options.integrator != Integrator::LinearlyImplicitEuler {
            return Err(ScenarioError::Implicit(format!(
                "joints are taken implicitly only by the linearly implicit Euler, and the integrator is {}",
                options.integrator.name()
            )));
        }
        if let Some(k) = options
            .implicit
            .iter()
            .find(|&&k| k >= self.candidate.joints.len())
        {
            return Err(ScenarioError::Implicit(format!(
                "joint #{k} is to be taken implicitly, but the robot has {} joints",
                self.candidate.joints.len()
            )));
        }
        if !options.gravity.is_finite() {
            return Err(ScenarioError::Gravity(options.gravity));
        }
        if self.trusted.joint_names() != self.candidate.joint_names() {
            return Err(ScenarioError::Joints {
                trusted: self.trusted.joint_names(),
                candidate: self.candidate.joint_names(),
            });
        }
        if self.controller.joints.len() != self.trusted.joints.len() {
            return Err(ScenarioError::Loops {
                loops: self.controller.joints.len(),
                joints: self.trusted.joints.len(),
            });
        }
        let mut seen = std::collections::HashSet::new();
        for (m, t) in &self.motions {
            // A case is named by its motion: two motions of one name would
            // report one motion's results twice and never run the other.
            if !seen.insert(m.as_str()) {
                return Err(ScenarioError::DuplicateMotion(m.clone()));
            }
            if t.duration().is_nan() || t.duration() < options.timestep {
                return Err(ScenarioError::ShortMotion {
                    motion: m.clone(),
                    duration: t.duration(),
                    step: options.timestep,
                });
            }
            t.check_limits(&self.trusted)
                .map_err(|source| ScenarioError::Motion {
                    motion: m.clone(),
                    source,
                })?;
        }
        Ok(())
    }
}

/// The default step for a robot at `q0`: [`MAX_DEFAULT_TIMESTEP`], or a
/// quarter of `1 / w` for the fastest drive mode `w` (the electromechanical
/// frequency on the joint's inertia there, and the winding's `R / L`), well
/// inside explicit Euler's and RK4's stability limits of 2 and 2.8. A
/// drive whose mode asks for a step below [`MIN_CHOSEN_TIMESTEP`] (an
/// inductance of 1e-30 H is finite and positive) is refused as a
/// [`FastDrive`] naming the joint and constants, before any step count is
/// formed from it.
pub fn default_timestep(robot: &Robot, q0: &[f64]) -> Result<f64, FastDrive> {
    let f_ = crate::output::number;
    if robot.joints.iter().all(|j| j.drive.is_none()) {
        return Ok(MAX_DEFAULT_TIMESTEP);
    }
    let m = robot.mass_matrix_diagonal(q0);
    let mut fastest: Option<FastDrive> = None;
    for (k, j) in robot.joints.iter().enumerate() {
        let Some(d) = &j.drive else { continue };
        let (l, r, kt, ke, n) = (
            d.motor.inductance,
            d.motor.resistance,
            d.motor.torque_constant,
            d.motor.back_emf_constant,
            d.gear_ratio,
        );
        for (mode, rate, fields) in [
            (
                "electromechanical frequency gear_ratio sqrt(torque_constant back_emf_constant / (inductance J))",
                d.electromechanical_frequency(m[k]),
                format!(
                    "gear_ratio {}, torque_constant {} N m/A, back_emf_constant {} V s/rad, inductance {} H, J {} kg m^2 with the rotor",
                    f_(n),
                    f_(kt),
                    f_(ke),
                    f_(l),
                    f_(m[k])
                ),
            ),
            (
                "electrical rate resistance / inductance",
                d.electrical_rate(),
                format!("resistance {} ohm, inductance {} H", f_(r), f_(l)),
            ),
        ] {
            if fastest
                .as_ref()
                .is_none_or(|f| rate > f.rate || rate.is_nan())
            {
                fastest = Some(FastDrive {
                    joint: j.name.clone(),
                    mode,
                    rate,
                    fields,
                });
            }
        }
    }
    let Some(f) = fastest.filter(|f| f.rate > 0.0 || f.rate.is_nan()) else {
        return Ok(MAX_DEFAULT_TIMESTEP);
    };
    let h = 0.25 / f.rate;
    if f.rate.is_finite() && h >= MIN_CHOSEN_TIMESTEP {
        Ok(MAX_DEFAULT_TIMESTEP.min(h))
    } else {
        Err(f)
    }
}

/// The least a joint may move with the other joints free, `1 / (M^-1)_kk`,
/// as a share of the most any joint of its kind (hinges, or sliders)
/// moves alone, `M_jj`. That ratio bounds the mass matrix's condition
/// number from below (`cond >= M_jj (M^-1)_kk`), and a factorization in
/// double precision (MuJoCo's or the bond graph's) resolves the light
/// joint's dynamics to about `cond x 1.1e-16`: at 1e-12, four significant
/// digits are left. Of example-robot-data's 65 robots with joints, icub is
/// the one below (6.7e-18: its neck's links are point masses, and
/// `neck_yaw` moves 3.6e-18 kg m^2 with the others free); the next are
/// tiago_no_hand (2.2e-7) and tiago_dual (3.4e-7).
pub const MIN_FREE_INERTIA_RATIO: f64 = 1e-12;

/// A robot whose mass matrix double precision cannot resolve at its start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "`{robot}`: joint `{joint}` moves {free:.3e} {unit} with the other joints free at the start pose, {ratio:.1e} of the {largest:.3e} {unit} that `{heaviest}` moves alone, so the mass matrix's condition number is at least {cond:.1e}: below {MIN_FREE_INERTIA_RATIO:e} of it no factorization in double precision (MuJoCo's or the bond graph's) keeps the light joint's dynamics. The links it moves carry (almost) no rotational inertia in the file: a data error, to fix there",
    cond = 1.0 / ratio
)]
pub struct IllConditioned {
    /// The robot.
    pub robot: String,
    /// The light joint.
    pub joint: String,
    /// What it moves with the others free, kg m^2 or kg.
    pub free: f64,
    /// The joint of the same kind that moves the most alone.
    pub heaviest: String,
    /// What that joint moves alone, the same unit.
    pub largest: f64,
    /// `free / largest`.
    pub ratio: f64,
    /// The unit of both.
    pub unit: &'static str,
}

/// The joint that makes `robot`'s mass matrix at `q` too ill-conditioned
/// ([`MIN_FREE_INERTIA_RATIO`]), if one does; `None` also where the
/// matrix cannot be inverted at all (the step check names that).
/// `O(bodies x joints^2 + joints^3)`.
fn ill_conditioned(robot: &Robot, q: &[f64]) -> Option<IllConditioned> {
    let m = robot.mass_matrix(q);
    let inv = m.clone().try_inverse()?;
    let n = robot.joints.len();
    let rotational = |j: usize| robot.joints[j].kind.is_rotational();
    // The joint of each kind (sliders, hinges) that moves the most alone.
    let heaviest_of = |kind: bool| {
        (0..n)
            .filter(|&j| rotational(j) == kind)
            .map(|j| (j, m[(j, j)]))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    };
    let heaviest_by_kind = [heaviest_of(false), heaviest_of(true)];
    let (k, free, ratio, heaviest, largest) = (0..n)
        .filter_map(|k| {
            let (heaviest, largest) = heaviest_by_kind[usize::from(rotational(k))]?;
            let free = 1.0 / inv[(k, k)];
            Some((k, free, free / largest, heaviest, largest))
        })
        .min_by(|a, b| a.2.total_cmp(&b.2))?;
    (ratio < MIN_FREE_INERTIA_RATIO).then(|| IllConditioned {
        robot: robot.name.clone(),
        joint: robot.joints[k].name.clone(),
        free,
        heaviest: robot.joints[heaviest].name.clone(),
        largest,
        ratio,
        unit: if rotational(k) { "kg m^2" } else { "kg" },
    })
}

/// The most `h x lambda_max` the joints whose own dissipation the linearly
/// implicit Euler leaves explicit may reach, `lambda_max` the fastest mode
/// of their dissipation: the largest eigenvalue of `M^-1 D` with `D` their
/// damping and Coulomb friction's slope at rest ([`Robot::dissipation_at`])
/// and the taken joints' slopes zero. A quarter of explicit Euler's limit
/// of 2, the margin [`default_timestep`] keeps. Each joint taken costs both
/// engines a column of inverse inertias at every refresh and a row and
/// column of the `k x k` solve of every step, so no more are taken than
/// that needs (the trace of `M^-1 D`, the sum of the joints' own rates,
/// bounds the same eigenvalue but by far too much: 90 against 12.5 on
/// tiago_dual, where the bound took 84 of its 101 joints and the
/// eigenvalue takes 70).
pub const EXPLICIT_DISSIPATION_STEP: f64 = 0.5;

/// Sweeps allowed to the symmetric eigenvalue iteration of
/// [`stiff_joints`]: it converges in a few per eigenvalue, so this only
/// bounds a matrix it cannot converge on (then taken as too fast).
const EIGEN_ITERATIONS: usize = 10_000;

/// The joints (indices, fastest first) the linearly implicit Euler takes
/// implicitly at step `h` from `q`: the fewest fastest-decaying joints
/// (by `c_k (M^-1)_kk`) whose removal leaves `h x lambda_max` of the rest
/// at most [`EXPLICIT_DISSIPATION_STEP`]. The eigenvalue is that of the
/// symmetric `D^1/2 M^-1 D^1/2` over the joints left; it only falls as
/// joints are taken (a principal submatrix's largest eigenvalue is at
/// most the matrix's), so the count is found by bisection. Empty when the
/// mass matrix is singular (the step check then names the problem).
/// `O(bodies x joints^2 + joints^3 log joints)`.
pub fn stiff_joints(robot: &Robot, q: &[f64], h: f64) -> Vec<usize> {
    let Some(inv) = robot.mass_matrix(q).try_inverse() else {
        return Vec::new();
    };
    let slope = robot.dissipation_slopes(&[]);
    let mut order: Vec<(usize, f64)> = (0..robot.joints.len())
        .filter(|&k| slope[k] > 0.0 && inv[(k, k)] > 0.0)
        .map(|k| (k, slope[k] * inv[(k, k)]))
        .filter(|(_, r)| r.is_finite())
        .collect();
    order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let fastest_left = |taken: usize| -> f64 {
        let rest = &order[taken..];
        if rest.is_empty() {
            return 0.0;
        }
        let a = nalgebra::DMatrix::from_fn(rest.len(), rest.len(), |i, j| {
            let (p, r) = (rest[i].0, rest[j].0);
            slope[p].sqrt() * inv[(p, r)] * slope[r].sqrt()
        });
        // A non-finite entry (an inertia at the edge of singular) has no
        // eigenvalue to find, and the iteration is bounded: either way
        // the joints left count as too fast.
        if !a.iter().all(|v| v.is_finite()) {
            return f64::INFINITY;
        }
        nalgebra::SymmetricEigen::try_new(a, f64::EPSILON, EIGEN_ITERATIONS)
            .map_or(f64::INFINITY, |e| e.eigenvalues.max())
    };
    let ok = |taken: usize| h * fastest_left(taken) <= EXPLICIT_DISSIPATION_STEP;
    // The fewest `taken` with `ok(taken)`: `ok(order.len())` holds.
    let (mut lo, mut hi) = (0, order.len());
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if ok(mid) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    order[..lo].iter().map(|&(k, _)| k).collect()
}

/// `a`, `b` and `c`: the robot's joints `joints`, named.
fn implicit_names(robot: &Robot, joints: &[usize]) -> String {
    let names: Vec<String> = joints
        .iter()
        .filter_map(|&k| robot.joints.get(k).map(|j| format!("`{}`", j.name)))
        .collect();
    match names.split_last() {
        None => "(none)".into(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
    }
}

/// The share of the fastest mode's rate a joint's own dissipation must
/// reach to be named as its cause: the diagonal estimate `c_k (M^-1)_kk`
/// is exact for a decoupled joint and within a small factor of the mode
/// where joints couple, so a joint at a third of the rate or more is the
/// mode's source, and below that the cause lies elsewhere (a drive's
/// winding, a controller's gain on a coupled chain) and is not guessed.
pub const CAUSE_SHARE: f64 = 1.0 / 3.0;

/// `; ...` naming the joint whose own dissipation (its URDF damping and
/// Coulomb friction's slope at rest, plus `kd`) on the inertia it moves
/// with the other joints free is the fastest, when that rate is at least
/// [`CAUSE_SHARE`] of `fastest` (1/s); empty otherwise. Joints in
/// `implicit` (their dissipation taken implicitly) are not candidates:
/// their own decay no longer limits the step.
/// `O(bodies x joints^2 + joints^3)`, on the error's path only.
fn dissipation_cause(
    robot: &Robot,
    q: &[f64],
    kd: &[f64],
    implicit: &[usize],
    fastest: f64,
) -> String {
    let Some(parts) = robot.dissipation_at(q, kd) else {
        return String::new();
    };
    let Some((k, (slope, inertia))) = parts
        .iter()
        .copied()
        .enumerate()
        .filter(|(k, (c, m))| c.is_finite() && *m > 0.0 && !implicit.contains(k))
        .max_by(|a, b| (a.1.0 / a.1.1).total_cmp(&(b.1.0 / b.1.1)))
    else {
        return String::new();
    };
    let rate = slope / inertia;
    if slope <= 0.0 || rate.is_nan() || rate < CAUSE_SHARE * fastest {
        return String::new();
    }
    let j = &robot.joints[k];
    let (force, speed, inertia_unit) = if j.kind.is_rotational() {
        ("N m s/rad", "rad/s", "kg m^2")
    } else {
        ("N s/m", "m/s", "kg")
    };
    let mut terms = Vec::new();
    if j.damping > 0.0 {
        terms.push(format!("damping {:e} {force}", j.damping));
    }
    if let Some(f) = j.friction {
        terms.push(format!(
            "Coulomb friction {:e} {} smoothed over {:e} {speed} (slope {:.3e} {force} at rest)",
            f.force,
            j.kind.effort_unit(),
            f.speed,
            f.force / f.speed
        ));
    }
    if let Some(g) = kd.get(k).filter(|g| **g > 0.0) {
        terms.push(format!("the controller's derivative gain {g:.3e} {force}"));
    }
    // Where friction's slope is most of it, the smoothing speed (an
    // assumption, not the file's) is the lever.
    let hint = match j.friction {
        Some(f) if f.force / f.speed >= 0.5 * slope => format!(
            " (the smoothing speed is an assumption: a drive file's [friction] {}smoothing_speed sets it)",
            if j.kind.is_rotational() {
                ""
            } else {
                "linear_"
            }
        ),
        _ => String::new(),
    };
    format!(
        "; its source: joint `{}`'s {} on the {inertia:.3e} {inertia_unit} it moves with the other joints free decays at {rate:.3e} 1/s{hint}",
        j.name,
        terms.join(" and ")
    )
}

/// A drive whose fastest mode needs a step finer than
/// [`MIN_CHOSEN_TIMESTEP`] (or is not a finite rate): the joint, the mode
/// and the drive-file constants it is made of.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "joint `{joint}`: its drive's {mode} is {rate:.3e} 1/s ({fields}), so the default step (a quarter of its time constant) would be {:.3e} s, below the finest step chosen without --dt ({MIN_CHOSEN_TIMESTEP:e} s); check the drive file's values and units, or pass --dt to take the cost",
    0.25 / rate
)]
pub struct FastDrive {
    /// The joint.
    pub joint: String,
    /// Which mode: the formula.
    pub mode: &'static str,
    /// Its rate, 1/s.
    pub rate: f64,
    /// The constants it is made of, with their values.
    pub fields: String,
}

/// The finest step chosen without `--dt`, s: a hundredth of the default
/// 1 ms, so a run costs at most 100 times its default. A robot that needs a
/// finer step is refused with the step to use (a run at 1e-6 s takes
/// hours for the default sweeps): the cost is the user's choice.
pub const MIN_CHOSEN_TIMESTEP: f64 = 1e-5;

/// How many times a scenario without a given step takes the step its
/// check names before the check's verdict stands: the open model's
/// limit, then the closed loop's, then one for luck (each is half the
/// limit found, so a second refusal at the same point means the limit
/// moved with the step, which a third try does not fix).
pub const MAX_STEP_CHOICES: usize = 3;

/// Samples per motion in [`Scenario::implausibilities`].
pub const PLAUSIBILITY_SAMPLES: usize = 400;

/// The first joint (by the largest shortfall) whose needed effort exceeds
/// what its drive or effort limit gives along `traj`, as a sentence.
/// `O(samples x bodies x joints)` per motion: `M qdd` is a product, never
/// the matrix.
fn effort_shortfall(robot: &Robot, gravity: f64, traj: &Trajectory) -> Option<String> {
    let n = robot.joints.len();
    let mut g = vec![0.0; n];
    // (ratio needed / available, joint, t, needed, available, speed)
    let mut worst: Option<(f64, usize, f64, f64, f64, f64)> = None;
    for i in 0..=PLAUSIBILITY_SAMPLES {
        let t = traj.duration() * i as f64 / PLAUSIBILITY_SAMPLES as f64;
        let r = traj.at(t);
        let q: Vec<f64> = r.iter().map(|x| x.q).collect();
        let qdd: Vec<f64> = r.iter().map(|x| x.qdd).collect();
        let inertial = robot.mass_matrix_times(&q, &qdd);
        robot.gravity_torques(&q, gravity, &mut g);
        for (k, j) in robot.joints.iter().enumerate() {
            let inertial = inertial[k];
            let coulomb = j.friction.map_or(0.0, |f| -f.torque(r[k].qd));
            let needed = (inertial + j.damping * r[k].qd + coulomb + g[k]).abs();
            let available = match (&j.drive, j.effort) {
                (Some(d), _) => {
                    let mo = &d.motor;
                    let back_emf = mo.back_emf_constant * d.gear_ratio * r[k].qd.abs();
                    d.gear_ratio * mo.torque_constant * (d.voltage_limit - back_emf) / mo.resistance
                }
                (None, Some(limit)) => limit,
                (None, None) => continue,
            };
            let ratio = if available > 0.0 {
                needed / available
            } else {
                f64::INFINITY
            };
            if needed > available && worst.is_none_or(|w| ratio > w.0) {
                worst = Some((ratio, k, t, needed, available, r[k].qd));
            }
        }
    }
    let (_, k, t, needed, available, qd) = worst?;
    let j = &robot.joints[k];
    let (eu, su) = (j.kind.effort_unit(), j.kind.unit());
    Some(match &j.drive {
        Some(d) => {
            let mo = &d.motor;
            let stall = d.gear_ratio * mo.torque_constant * d.voltage_limit / mo.resistance;
            let no_load = d.voltage_limit / (mo.back_emf_constant * d.gear_ratio);
            format!(
                "joint `{}` needs {needed:.4e} {eu} at {qd:.4e} {su}/s (t = {t:.3} s) but its drive gives at most {available:.4e} {eu} there at {} V (stall {stall:.4e} {eu}, no-load speed {no_load:.4e} {su}/s): it cannot follow the motion ({})",
                j.name,
                d.voltage_limit,
                if stall < needed {
                    "too weak for the load"
                } else {
                    "too slow for the stroke"
                }
            )
        }
        None => format!(
            "joint `{}` needs {needed:.4e} {eu} (t = {t:.3} s), above its effort limit {available:.4e} {eu}: it cannot follow the motion",
            j.name
        ),
    })
}

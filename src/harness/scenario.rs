//! One scenario: the robot both engines simulate (a trusted copy for MuJoCo
//! and a candidate for the bond graph, normally the same), the simulation
//! options, the shared controller and the motions. It hands out the MJCF,
//! the MuJoCo model and the bond graph, so the set-up is written once.

use std::path::Path;

use super::controller::Controller;
use super::trajectory::{Trajectory, TrajectoryError, default_sweeps, load_motions};
use crate::mujoco::{Model, MujocoError};
use crate::robot::bondgraph::{RobotGraph, RobotGraphError};
use crate::robot::{DriveFile, Integrator, Robot, RobotError, SimOptions};

/// Standard gravity, m/s^2 (ISO 80000-3), for robots read from a URDF.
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
    /// A setting is out of range or inconsistent.
    #[error("{0}")]
    Invalid(String),
}

/// Robots, options, controller and motions of one verification.
#[derive(Debug, Clone)]
pub struct Scenario {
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
}

impl Scenario {
    /// A scenario, checked: a positive finite time step, every motion with
    /// one move per joint and inside the joint limits, a controller loop
    /// per joint, the two robots with the same joints.
    pub fn new(
        name: String,
        trusted: Robot,
        candidate: Robot,
        options: SimOptions,
        controller: Controller,
        motions: Vec<(String, Trajectory)>,
    ) -> Result<Scenario, ScenarioError> {
        let bad = |m: String| Err(ScenarioError::Invalid(m));
        if !(options.timestep.is_finite() && options.timestep > 0.0) {
            return bad(format!(
                "the time step must be positive and finite, got {} s",
                options.timestep
            ));
        }
        if !options.gravity.is_finite() {
            return bad(format!("gravity must be finite, got {}", options.gravity));
        }
        if trusted.joint_names() != candidate.joint_names() {
            return bad(format!(
                "the two robots have different joints: {:?} and {:?}",
                trusted.joint_names(),
                candidate.joint_names()
            ));
        }
        if controller.joints.len() != trusted.joints.len() {
            return bad(format!(
                "the controller has {} loops for {} joints",
                controller.joints.len(),
                trusted.joints.len()
            ));
        }
        let mut seen = std::collections::HashSet::new();
        for (m, t) in &motions {
            // A case is named by its motion: two motions of one name would
            // report one motion's results twice and never run the other.
            if !seen.insert(m.as_str()) {
                return bad(format!(
                    "two motions are named `{m}` (a joint of that name and the motion of all joints, or a trajectory file's [[motion]] twice): every motion needs a name of its own"
                ));
            }
            if !(t.duration() >= options.timestep) {
                return bad(format!(
                    "motion `{m}` lasts {} s, less than one {} s step: nothing would be compared",
                    t.duration(),
                    options.timestep
                ));
            }
            t.check_limits(&trusted)
                .map_err(|e| ScenarioError::Invalid(format!("motion `{m}`: {e}")))?;
        }
        let scenario = Scenario {
            name,
            trusted,
            candidate,
            options,
            controller,
            motions,
        };
        scenario.check_timestep()?;
        Ok(scenario)
    }

    /// [`Scenario::check_timestep`] at the time step and integrator of a
    /// MuJoCo model given for this scenario's robot (`simulate --mjcf`),
    /// whose step the scenario did not choose. MuJoCo's implicit integrator
    /// has no explicit limit and is not checked.
    pub fn check_model_step(&self, model: &Model) -> Result<(), ScenarioError> {
        use crate::mujoco::ffi;
        let integrator = match model.integrator() as u32 {
            x if x == ffi::mjtIntegrator__mjINT_EULER => Integrator::Euler,
            x if x == ffi::mjtIntegrator__mjINT_RK4 => Integrator::Rk4,
            _ => return Ok(()),
        };
        let mut at = self.clone();
        at.options.timestep = model.timestep();
        at.options.integrator = integrator;
        if !(at.options.timestep.is_finite() && at.options.timestep > 0.0) {
            return Err(ScenarioError::Invalid(format!(
                "the MJCF's time step must be positive and finite, got {} s",
                at.options.timestep
            )));
        }
        at.check_timestep()
    }

    /// Refuses a time step above the stability limit of the scheme on the
    /// trusted robot, at the start of the first motion with zero commands
    /// (see [`crate::bondgraph::stability`]): the error names the limit and
    /// a step to use. MuJoCo's step and the bond graph's are the same
    /// scheme in matched mode, so one check serves both engines. A robot
    /// whose graph cannot be built is left to the error of the build.
    pub fn check_timestep(&self) -> Result<(), ScenarioError> {
        let Ok(graph) = RobotGraph::build(self.trusted.clone(), self.options.gravity) else {
            return Ok(());
        };
        let q0 = self
            .motions
            .first()
            .map_or_else(|| vec![0.0; self.trusted.joints.len()], |m| m.1.start());
        let kind = self.options.integrator;
        let make = |h: f64| super::bondgraph_engine::fixed_integrator(kind, h);
        let mut system = crate::bondgraph::simulate::System::new(&graph.model);
        let check = crate::bondgraph::stability::check_step(
            &mut system,
            &make,
            0.0,
            &graph.rest_state(&q0),
            self.options.timestep,
        )
        .map_err(|e| ScenarioError::Invalid(format!("checking the time step: {e}")))?;
        if check.is_stable() {
            return Ok(());
        }
        Err(ScenarioError::Invalid(format!(
            "{} (robot `{}` at rest at the start of its first motion, commands zero)",
            check.explain(match kind {
                Integrator::Rk4 => "RK4",
                Integrator::Euler => "Euler",
            }),
            self.name
        )))
    }

    /// A robot from a URDF (and an optional drive file) with the default
    /// sweeps and controller, RK4, standard gravity, and the time step
    /// `dt` or the default of [`default_timestep`].
    pub fn from_urdf(
        urdf: &Path,
        drives: Option<&Path>,
        dt: Option<f64>,
        integrator: Integrator,
    ) -> Result<Scenario, ScenarioError> {
        Self::from_urdf_with(urdf, drives, None, dt, integrator)
    }

    /// As [`Scenario::from_urdf`], with the motions of a trajectory file
    /// (see [`load_motions`]) instead of the default sweeps when given.
    pub fn from_urdf_with(
        urdf: &Path,
        drives: Option<&Path>,
        trajectory: Option<&Path>,
        dt: Option<f64>,
        integrator: Integrator,
    ) -> Result<Scenario, ScenarioError> {
        let drives = drives.map(DriveFile::load).transpose()?;
        let robot = Robot::from_urdf_file(urdf, drives.as_ref())?;
        let name = urdf
            .file_stem()
            .map_or_else(|| robot.name.clone(), |s| s.to_string_lossy().into_owned());
        let motions = match trajectory {
            Some(t) => Some(load_motions(t, &robot)?),
            None => None,
        };
        Self::from_robot(name, robot, motions, dt, integrator)
    }

    /// A scenario for a robot already read: `motions` (or the default
    /// sweeps), the default controller, RK4 or Euler, standard gravity, and
    /// the time step `dt` or the default of [`default_timestep`]. Every way
    /// a URDF robot enters (`--urdf`, the fuzz targets) goes through here.
    pub fn from_robot(
        name: String,
        robot: Robot,
        motions: Option<Vec<(String, Trajectory)>>,
        dt: Option<f64>,
        integrator: Integrator,
    ) -> Result<Scenario, ScenarioError> {
        if let (Integrator::Euler, Some(j)) =
            (integrator, robot.joints.iter().find(|j| j.damping > 0.0))
        {
            return Err(ScenarioError::Invalid(format!(
                "joint `{}` has damping and the integrator is Euler: MuJoCo 2.2's Euler integrates damping implicitly, the bond graph's semi-implicit Euler explicitly, so the matched comparison would differ by design; use RK4",
                j.name
            )));
        }
        let motions = motions.unwrap_or_else(|| default_sweeps(&robot));
        let q0 = motions[0].1.start();
        let controller = Controller::default_for(&robot, &q0, STANDARD_GRAVITY);
        let options = SimOptions {
            model_name: name.clone(),
            timestep: dt.unwrap_or_else(|| default_timestep(&robot, &q0)),
            integrator,
            gravity: STANDARD_GRAVITY,
        };
        Scenario::new(name, robot.clone(), robot, options, controller, motions)
    }

    /// The MJCF of the trusted robot.
    pub fn mjcf(&self) -> String {
        crate::robot::mjcf::write(&self.trusted, &self.options)
    }

    /// The trusted robot in MuJoCo.
    pub fn mujoco_model(&self) -> Result<Model, MujocoError> {
        Model::from_xml_str(&self.mjcf(), &format!("{}.xml", self.options.model_name))
    }

    /// The candidate robot's bond graph.
    pub fn bond_graph(&self) -> Result<RobotGraph, RobotGraphError> {
        RobotGraph::build(self.candidate.clone(), self.options.gravity)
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
        let mut out = Vec::new();
        let robots: &[(&Robot, &str)] = if self.trusted == self.candidate {
            &[(&self.trusted, "")]
        } else {
            &[
                (&self.trusted, " (MuJoCo's robot)"),
                (&self.candidate, " (the bond graph's robot)"),
            ]
        };
        for (robot, which) in robots {
            for (name, traj) in &self.motions {
                if let Some(w) = effort_shortfall(robot, self.options.gravity, traj) {
                    out.push(format!(
                        "scenario `{}`{which}, motion `{name}`: {w}",
                        self.name
                    ));
                }
            }
        }
        out
    }

    /// A motion by name.
    pub fn motion(&self, name: &str) -> Option<&Trajectory> {
        self.motions.iter().find(|(n, _)| n == name).map(|x| &x.1)
    }

    /// Number of steps of a motion.
    pub fn steps(&self, trajectory: &Trajectory) -> usize {
        (trajectory.duration() / self.options.timestep).round() as usize
    }
}

/// The default step for a robot at `q0`: [`MAX_DEFAULT_TIMESTEP`], or a
/// quarter of `1 / w` for the fastest drive mode `w` (the electromechanical
/// frequency on the joint's inertia there, and the winding's `R / L`), well
/// inside explicit Euler's and RK4's stability limits of 2 and 2.8.
pub fn default_timestep(robot: &Robot, q0: &[f64]) -> f64 {
    let m = robot.mass_matrix(q0);
    let fastest = robot
        .joints
        .iter()
        .enumerate()
        .filter_map(|(k, j)| {
            j.drive.as_ref().map(|d| {
                d.electromechanical_frequency(m[(k, k)])
                    .max(d.electrical_rate())
            })
        })
        .fold(0.0f64, f64::max);
    if fastest > 0.0 {
        MAX_DEFAULT_TIMESTEP.min(0.25 / fastest)
    } else {
        MAX_DEFAULT_TIMESTEP
    }
}

/// Samples per motion in [`Scenario::implausibilities`].
pub const PLAUSIBILITY_SAMPLES: usize = 400;

/// The first joint (by the largest shortfall) whose needed effort exceeds
/// what its drive or effort limit gives along `traj`, as a sentence.
fn effort_shortfall(robot: &Robot, gravity: f64, traj: &Trajectory) -> Option<String> {
    let n = robot.joints.len();
    let mut g = vec![0.0; n];
    // (ratio needed / available, joint, t, needed, available, speed)
    let mut worst: Option<(f64, usize, f64, f64, f64, f64)> = None;
    for i in 0..=PLAUSIBILITY_SAMPLES {
        let t = traj.duration() * i as f64 / PLAUSIBILITY_SAMPLES as f64;
        let r = traj.at(t);
        let q: Vec<f64> = r.iter().map(|x| x.q).collect();
        let m = robot.mass_matrix(&q);
        robot.gravity_torques(&q, gravity, &mut g);
        for (k, j) in robot.joints.iter().enumerate() {
            let inertial: f64 = (0..n).map(|c| m[(k, c)] * r[c].qdd).sum();
            let needed = (inertial + j.damping * r[k].qd + g[k]).abs();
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

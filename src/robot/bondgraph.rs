//! The bond graph of any [`Robot`], generated on the general engine.
//!
//! Per joint j with a drive: `Se(u_j) -> 1(i_j) [I: winding, R: copper] ->
//! GY(Kt) -> 1(w_motor) [I: rotor Je] -> TF(1/N) -> 1(qdot_j)`; without a
//! drive the joint junction gets the commanded torque (or force) as an Se.
//! Every joint junction also has an external-torque Se (zero in normal runs:
//! inverse dynamics drives it) and, with damping, an R.
//!
//! Per rigid body: 1-junctions for the three world components of its
//! centre-of-mass velocity (each with I = m, gravity Se on z) and the three
//! components of its angular velocity in its principal axes (each with
//! I = principal moment), the Euler junction structure as a ring of MGYs
//! with moduli `h_k = I_k w_k`, and MTFs from every joint whose Jacobian
//! column reaches that component (moduli from [`Robot::jacobians`] over dual
//! numbers, one shared modulus group), summed at 0-junctions where several
//! joints reach it. A component that is structurally zero gets no element.
//!
//! **Which storage is a state (the rule).** Matched verification needs
//! states that are constant maps of MuJoCo's `(qpos, qvel, act)`. Per joint,
//! the first that applies of:
//!
//! 1. a body component whose Jacobian row is exactly that joint's speed
//!    (found by sampling the Jacobian at seven fixed poses): its inertia sits
//!    on the joint junction, state `I q_dot` (the paper's `p1 = I5zz q5_dot`);
//! 2. the drive's rotor: state `Je N q_dot`;
//! 3. a unit pair on the joint junction, `+1` (integral) and `-1`
//!    (derivative), which cancel exactly in the dynamics and the energy:
//!    state `q_dot` itself.
//!
//! Windings are always integral (state `L i`), angles are declared
//! displacements. The designated elements are added to the graph first, so
//! SCAP gives them integral causality, and the generator checks after
//! compiling that it did; every other inertia is in derivative causality,
//! resolved by the engine.
//!
//! The rotor's gyroscopic coupling is left out, as MuJoCo's armature has none.

use std::collections::HashMap;
use std::sync::Arc;

use serde::Serialize;

use super::{Robot, RobotError};
use crate::bondgraph::compile::{CompileError, SingularSystem};
use crate::bondgraph::graph::{
    BondGraph, BondId, DisplacementId, ElementId, GraphError, InputId, Kind, Law, Modulus, Signal,
    Source, Variable,
};
use crate::bondgraph::ledger::Ledger;
use crate::bondgraph::{Dual, Model, Sym, Workspace};

/// An error building a robot's bond graph.
#[derive(Debug, thiserror::Error)]
pub enum RobotGraphError {
    /// The robot is not usable.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The graph could not be built.
    #[error("building the bond graph: {0}")]
    Graph(#[from] GraphError),
    /// The graph could not be compiled.
    #[error("compiling the bond graph: {0}")]
    Compile(#[from] CompileError),
    /// A drive whose motor the graph's gyrator cannot carry.
    #[error(
        "joint `{joint}`: the bond graph's motor is a power-conserving gyrator, so the back-EMF constant ({back_emf} V s/rad) must equal the torque constant ({torque} N m/A)"
    )]
    MotorConstants {
        /// The joint.
        joint: String,
        /// Back-EMF constant, V s/rad.
        back_emf: f64,
        /// Torque constant, N m/A.
        torque: f64,
    },
    /// The storage chosen for a joint's speed is in derivative causality.
    #[error(
        "joint `{joint}`: the storage chosen to carry its speed ({storage:?}) did not get integral causality"
    )]
    SpeedStorage {
        /// The joint.
        joint: String,
        /// The rule that chose it.
        storage: JointStorage,
    },
    /// A joint's winding is in derivative causality.
    #[error("joint `{0}`: its winding did not get integral causality")]
    Winding(String),
}

/// How the body velocities are built from the joint speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GraphForm {
    /// Recursive, parent to child, in each body's principal frame: each
    /// body's six velocity components are MTF sums of its parent's six and
    /// its own joint speed, every modulus depending on that joint's
    /// coordinate alone (gravity on the ancestors'), with the Euler ring and
    /// the `w x (m v)` ring. The graph grows linearly with the bodies.
    #[default]
    Recursive,
    /// World-frame body Jacobians: every body component gets an MTF from
    /// every ancestor joint whose Jacobian entry is not structurally zero;
    /// about `6 n^2` bonds for a chain of n joints. Kept as an independent
    /// construction to check the recursive one against.
    Jacobian,
}

/// Which storage element carries a joint's speed as a state (see the rule
/// in the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointStorage {
    /// A body inertia whose flow is exactly the joint speed.
    Body,
    /// The drive's rotor inertia.
    Rotor,
    /// The unit `+1`/`-1` pair on the joint junction.
    UnitPair,
}

/// Handles into the graph for one joint.
#[derive(Debug, Clone)]
pub struct JointHandles {
    /// Joint name.
    pub name: String,
    /// Voltage input, for a joint with a drive.
    pub voltage: Option<InputId>,
    /// Torque input on the joint junction: the command of a joint without a
    /// drive, an external torque (zero in normal runs) on one with a drive.
    pub torque: InputId,
    /// The joint coordinate.
    pub angle: DisplacementId,
    /// State index of the joint coordinate.
    pub angle_state: usize,
    /// State index of the winding's flux linkage `L i`, with a drive.
    pub current_state: Option<usize>,
    /// Winding inductance, H (current = state / inductance); 1 without a drive.
    pub inductance: f64,
    /// State index of the momentum that carries the joint speed.
    pub momentum_state: usize,
    /// `qdot = that momentum * factor`, `qdd = its rate * factor`.
    pub momentum_factor: f64,
    /// Which rule chose that momentum.
    pub storage: JointStorage,
    /// The bond whose effort is the torque on the link (the gearbox output
    /// with a drive, the torque source without) and whose flow is the speed.
    pub effort_bond: BondId,
    /// The joint's own damping and Coulomb friction R's, on its junction
    /// (none without either; a mimic follower's are on the follower's).
    pub resistors: Vec<ElementId>,
}

/// What an element is for: its account in the energy ledger, and what its
/// number is when the graph is written as a model file. Joints and bodies
/// by index; a body component as `body * 6 + component` (0..3 the centre of
/// mass's velocity, 3..6 the principal angular velocity).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Role {
    Supply(usize),
    Copper(usize),
    Winding(usize),
    Rotor(usize),
    Emf(usize),
    Gearbox(usize),
    Friction(usize),
    /// A joint's smoothed Coulomb friction (a nonlinear R).
    Coulomb(usize),
    Torque(usize),
    External(usize),
    Pair(usize),
    Component(usize),
    Gravity(usize),
    /// A gyroscopic ring's MGY of a body about principal axis `axis`:
    /// Euler's (`I_k w_k`) or, `transport`, the `w x (m v)` one (`-m w_k`).
    Ring {
        body: usize,
        axis: usize,
        transport: bool,
    },
}

/// A joint's smoothed Coulomb friction as an R law, `e = F tanh(f / v_s)`
/// (the effort it takes from the joint's 1-junction; the torque on the
/// link is its negative, [`super::Friction::torque`]).
struct CoulombLaw(super::Friction);

impl crate::bondgraph::graph::NonlinearLaw for CoulombLaw {
    fn value(&self, f: f64) -> f64 {
        -self.0.torque(f)
    }
    fn derivative(&self, f: f64) -> f64 {
        let t = (f / self.0.speed).tanh();
        self.0.force / self.0.speed * (1.0 - t * t)
    }
    fn energy(&self, _: f64) -> f64 {
        0.0
    }
    fn inverse(&self, e: f64) -> Option<f64> {
        let r = e / self.0.force;
        (r.abs() < 1.0).then(|| self.0.speed * r.atanh())
    }
}

/// The compiled bond graph of a robot and where to find things in it.
#[derive(Clone)]
pub struct RobotGraph {
    /// The compiled model.
    pub model: Model,
    /// Per joint, in the robot's order.
    pub joints: Vec<JointHandles>,
    /// The robot it was generated from.
    pub robot: Robot,
    /// The gravity it was generated under, m/s^2 along world -z.
    pub gravity: f64,
    /// How it was built.
    pub form: GraphForm,
    pub(super) roles: HashMap<String, Role>,
}

/// A body component: which element gets an I and how the joints reach it.
#[derive(Clone, PartialEq)]
enum Reach {
    /// Never moves: no element.
    None,
    /// Exactly joint j's speed: the inertia sits on the joint junction.
    Joint(usize),
    /// Through MTFs from these joints.
    Mtf(Vec<usize>),
}

/// `f` (filling `n` values from joint coordinates) at seven fixed
/// pseudo-random poses, and the largest magnitude seen (at least 1): the
/// samples that tell structural zeros and unit entries from the rest.
fn sampled(robot: &Robot, n: usize, f: impl Fn(&[f64], &mut [f64])) -> (Vec<Vec<f64>>, f64) {
    let nj = robot.joints.len();
    let vals: Vec<Vec<f64>> = (0..7)
        .map(|s| {
            let q: Vec<f64> = (0..nj)
                .map(|j| ((s * 7 + j * 3) as f64 * 0.731).sin() * 3.0)
                .collect();
            let mut out = vec![0.0; n];
            f(&q, &mut out);
            out
        })
        .collect();
    let scale = vals
        .iter()
        .flatten()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(1.0);
    (vals, scale)
}

fn classify(robot: &Robot, form: GraphForm) -> Vec<Reach> {
    // An entry below 1e-12 (relative) at every sampled pose is structurally
    // zero, one that is 1 at all of them is the joint's own speed.
    let nj = robot.joints.len();
    let (vals, scale) = sampled(robot, robot.n_jacobian_entries(), |q, out| match form {
        GraphForm::Jacobian => robot.jacobians(q, out),
        GraphForm::Recursive => robot.principal_jacobians(q, out),
    });
    // Whether a body or anything below it has mass (bodies come parents
    // first, so one backward pass sums the subtrees).
    let mut carries = vec![false; robot.bodies.len()];
    for (b, body) in robot.bodies.iter().enumerate().rev() {
        carries[b] |= body.mass > 0.0;
        if let (true, Some(p)) = (carries[b], body.parent) {
            carries[p] = true;
        }
    }
    let mut reach = Vec::with_capacity(robot.bodies.len() * 6);
    for (b, body) in robot.bodies.iter().enumerate() {
        for c in 0..6 {
            // A massless body needs no element in the Jacobian form; in the
            // recursive form its velocities still carry its children's,
            // unless nothing below it has mass either (a hand locked with
            // its massless finger frames).
            if (body.mass == 0.0 && form == GraphForm::Jacobian) || !carries[b] {
                reach.push(Reach::None);
                continue;
            }
            let nonzero: Vec<usize> = (0..nj)
                .filter(|&j| {
                    vals.iter()
                        .any(|v| v[robot.jacobian_entry(b, c, j)].abs() > 1e-12 * scale)
                })
                .collect();
            let unit = nonzero.len() == 1
                && vals
                    .iter()
                    .all(|v| (v[robot.jacobian_entry(b, c, nonzero[0])] - 1.0).abs() < 1e-12);
            reach.push(match (nonzero.is_empty(), unit) {
                (true, _) => Reach::None,
                (false, true) => Reach::Joint(nonzero[0]),
                _ => Reach::Mtf(nonzero),
            });
        }
    }
    reach
}

const COMPONENTS: [&str; 6] = ["m_vx", "m_vy", "m_vz", "I1", "I2", "I3"];

fn comp_value(robot: &Robot, idx: usize) -> f64 {
    let body = &robot.bodies[idx / 6];
    let c = idx % 6;
    if c < 3 {
        body.mass
    } else {
        body.principal[c - 3]
    }
}

impl RobotGraph {
    /// Generates and compiles the bond graph of a robot under gravity
    /// `gravity` (m/s^2 along world -z).
    pub fn build(robot: Robot, gravity: f64) -> Result<RobotGraph, RobotGraphError> {
        Self::build_form(robot, gravity, GraphForm::default())
    }

    /// The same graph compiled with its implicit system in `system` form
    /// (dense or sparse; the states, and so every handle, are the same).
    pub fn with_system_form(
        &self,
        system: crate::bondgraph::SystemForm,
    ) -> Result<RobotGraph, crate::bondgraph::compile::CompileError> {
        Ok(RobotGraph {
            model: Model::compile_form(self.model.graph().clone(), system)?,
            joints: self.joints.clone(),
            robot: self.robot.clone(),
            gravity: self.gravity,
            form: self.form,
            roles: self.roles.clone(),
        })
    }

    /// As [`RobotGraph::build`], in the given form.
    pub fn build_form(
        robot: Robot,
        gravity: f64,
        form: GraphForm,
    ) -> Result<RobotGraph, RobotGraphError> {
        for j in &robot.joints {
            if let Some(d) = &j.drive {
                let m = &d.motor;
                if (m.torque_constant - m.back_emf_constant).abs() > 1e-12 * m.torque_constant {
                    return Err(RobotGraphError::MotorConstants {
                        joint: j.name.clone(),
                        back_emf: m.back_emf_constant,
                        torque: m.torque_constant,
                    });
                }
            }
        }
        Generator::new(&robot, form).build(robot, gravity)
    }

    /// Fills the input vector: `commands` are voltages for joints with a
    /// drive and torques (forces) for joints without; `external` adds a
    /// torque on every joint junction (empty: none).
    pub fn inputs_into(&self, commands: &[f64], external: &[f64], u: &mut [f64]) {
        for (k, j) in self.joints.iter().enumerate() {
            let ext = external.get(k).copied().unwrap_or(0.0);
            match j.voltage {
                Some(v) => {
                    u[v.index()] = commands[k];
                    u[j.torque.index()] = ext;
                }
                None => u[j.torque.index()] = commands[k] + ext,
            }
        }
    }

    /// The state at rest at coordinates `q` with zero currents.
    pub fn rest_state(&self, q: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.model.n_states()];
        for (k, j) in self.joints.iter().enumerate() {
            x[j.angle_state] = q[k];
        }
        x
    }

    /// Number of bonds of the graph.
    pub fn n_bonds(&self) -> usize {
        self.model.graph().bonds().len()
    }

    /// Number of elements of the graph.
    pub fn n_elements(&self) -> usize {
        self.model.graph().elements().len()
    }

    /// Groups a ledger of this graph by joint and body, by each element's
    /// role (recorded when the graph was generated, not read from names).
    pub fn summarize(&self, ledger: &Ledger) -> RobotEnergy {
        let mut joints: Vec<JointEnergy> = self
            .robot
            .joints
            .iter()
            .map(|j| JointEnergy {
                joint: j.name.clone(),
                ..JointEnergy::default()
            })
            .collect();
        let mut bodies: Vec<BodyEnergy> = self
            .robot
            .bodies
            .iter()
            .map(|b| BodyEnergy {
                body: b.name.clone(),
                kinetic: 0.0,
            })
            .collect();
        let mut gravity_work = 0.0;
        for (name, e) in &ledger.supplied {
            match self.roles.get(name) {
                Some(Role::Supply(k)) => joints[*k].electrical_in += e,
                Some(Role::Torque(k)) => joints[*k].torque_work += e,
                Some(Role::External(k)) => joints[*k].external_work += e,
                Some(Role::Gravity(_)) => gravity_work -= e,
                _ => {}
            }
        }
        for (name, e) in &ledger.dissipated {
            match self.roles.get(name) {
                Some(Role::Copper(k)) => joints[*k].copper_loss += e,
                Some(Role::Friction(k) | Role::Coulomb(k)) => joints[*k].friction_loss += e,
                _ => {}
            }
        }
        for ((name, a), (_, b)) in ledger.stored_start.iter().zip(&ledger.stored_end) {
            let d = b - a;
            match self.roles.get(name) {
                Some(Role::Winding(k)) => joints[*k].magnetic += d,
                Some(Role::Rotor(k)) => joints[*k].rotor_kinetic += d,
                Some(Role::Pair(k)) => joints[*k].unit_pair += d,
                Some(Role::Component(idx)) => bodies[*idx / 6].kinetic += d,
                _ => {}
            }
        }
        RobotEnergy {
            joints,
            bodies,
            gravity_work,
            residual: ledger.residual(),
            relative_residual: ledger.residual() / ledger.scale().max(f64::MIN_POSITIVE),
        }
    }

    /// Inverse dynamics from the bond graph: the torque on each link (rotor
    /// inertia excluded) that gives accelerations `qdd` at coordinates `q`
    /// and speeds `qd`. With the windings unpowered, the graph's joint
    /// accelerations are `M^-1 (tau_ext - b)` (M with the rotors); one
    /// evaluation per joint plus one gives M and b exactly, and then
    /// `tau = M qdd + b - Je N^2 qdd`.
    pub fn inverse_dynamics(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<Vec<f64>, SingularSystem> {
        let nj = self.joints.len();
        let mut x = self.rest_state(q);
        for (k, j) in self.joints.iter().enumerate() {
            x[j.momentum_state] = qd[k] / j.momentum_factor;
        }
        let mut dx = vec![0.0; x.len()];
        let mut u = vec![0.0; self.model.n_inputs()];
        let zero = vec![0.0; nj];
        let mut accel = |tau: &[f64]| -> Result<nalgebra::DVector<f64>, SingularSystem> {
            self.inputs_into(&zero, tau, &mut u);
            self.model.evaluate(ws, 0.0, &x, &u, &mut dx)?;
            Ok(nalgebra::DVector::from_fn(nj, |k, _| {
                dx[self.joints[k].momentum_state] * self.joints[k].momentum_factor
            }))
        };
        let free = accel(&zero)?;
        let mut minv = nalgebra::DMatrix::zeros(nj, nj);
        for c in 0..nj {
            let mut tau = zero.clone();
            tau[c] = 1.0;
            let col = accel(&tau)? - &free;
            minv.set_column(c, &col);
        }
        let m = minv.try_inverse().ok_or(SingularSystem { t: 0.0 })?;
        let a = nalgebra::DVector::from_column_slice(qdd);
        let tau = &m * (&a - &free);
        Ok((0..nj)
            .map(|k| tau[k] - self.robot.reflected_rotor_inertia(k) * qdd[k])
            .collect())
    }

    /// A short description: sizes and the storage rule's choice per joint.
    pub fn describe(&self) -> String {
        use std::fmt::Write as _;
        let mut s = format!(
            "{}: {} joints, {} bodies, {} elements, {} bonds, {} states\n",
            self.robot.name,
            self.joints.len(),
            self.robot.bodies.len(),
            self.n_elements(),
            self.n_bonds(),
            self.model.n_states()
        );
        let p = self.model.program_stats();
        let _ = writeln!(
            s,
            "  evaluation: {} unknowns, {} registers, {} sums, {} products, {} sin-cos pairs, {} calls, {} additions and multiplications in {} runs ({} in an integrator's stage), {} nonzeros in the implicit system{}",
            self.model.n_unknowns(),
            p.registers,
            p.sums,
            p.products,
            p.trig,
            p.calls,
            p.flops,
            p.runs,
            p.stage_flops,
            p.implicit_entries,
            if p.symmetric {
                ", symmetric by construction (one triangle, Cholesky)".to_owned()
            } else if p.sparse {
                format!(
                    ", sparse: {} forms cut into unknowns, {} unknowns eliminated in a fixed order",
                    p.cuts, p.unknowns
                )
            } else {
                String::new()
            }
        );
        let _ = writeln!(
            s,
            "  implicit system: {} additions, multiplications and divisions to assemble and solve",
            p.solve_flops
        );
        for j in &self.joints {
            let st = &self.model.states()[j.momentum_state].name;
            let _ = writeln!(
                s,
                "  {}: speed state `{st}` ({:?}), {}",
                j.name,
                j.storage,
                if j.voltage.is_some() {
                    "DC-motor drive"
                } else {
                    "torque source"
                }
            );
        }
        s
    }
}

/// Energy of one joint over a run, J.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct JointEnergy {
    /// Joint name.
    pub joint: String,
    /// Supplied by the voltage source (0 without a drive).
    pub electrical_in: f64,
    /// Dissipated in the winding's resistance.
    pub copper_loss: f64,
    /// Change in the winding's magnetic energy.
    pub magnetic: f64,
    /// Change in the rotor's kinetic energy.
    pub rotor_kinetic: f64,
    /// Dissipated by joint damping.
    pub friction_loss: f64,
    /// Work of the commanded torque (joints without a drive).
    pub torque_work: f64,
    /// Work of the external torque (zero in normal runs).
    pub external_work: f64,
    /// Net change in the unit pair's energy (exactly cancelling: ~0).
    pub unit_pair: f64,
}

/// Change in one body's kinetic energy over a run, J.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodyEnergy {
    /// Link name.
    pub body: String,
    /// Change in kinetic energy.
    pub kinetic: f64,
}

/// A robot's energy ledger grouped by joint and body.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotEnergy {
    /// Per joint.
    pub joints: Vec<JointEnergy>,
    /// Per body.
    pub bodies: Vec<BodyEnergy>,
    /// Work done against gravity (the rise in potential energy), J.
    pub gravity_work: f64,
    /// The ledger's residual (supplied - dissipated - change in stored), J.
    pub residual: f64,
    /// The residual relative to the largest flow of energy.
    pub relative_residual: f64,
}

impl std::fmt::Display for RobotEnergy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "  energy ledger of the bond graph (J):")?;
        for j in &self.joints {
            write!(f, "    {}:", j.joint)?;
            if j.electrical_in != 0.0 || j.copper_loss != 0.0 {
                write!(
                    f,
                    " supplied {:.6}, copper loss {:.6}, magnetic {:+.3e}, rotor kinetic {:+.3e}",
                    j.electrical_in, j.copper_loss, j.magnetic, j.rotor_kinetic
                )?;
            }
            if j.torque_work != 0.0 {
                write!(f, " torque work {:.6}", j.torque_work)?;
            }
            if j.friction_loss != 0.0 {
                write!(f, ", joint friction loss {:.6}", j.friction_loss)?;
            }
            writeln!(f)?;
        }
        for b in &self.bodies {
            writeln!(f, "    {}: kinetic {:+.6e}", b.body, b.kinetic)?;
        }
        writeln!(f, "    work against gravity {:.6}", self.gravity_work)?;
        write!(
            f,
            "    residual (supplied - dissipated - stored) {:.3e} ({:.2e} of the largest flow)",
            self.residual, self.relative_residual
        )
    }
}

struct Generator {
    form: GraphForm,
    reach: Vec<Reach>,
    /// Per joint, the designated body component (rule 1).
    designated: Vec<Option<usize>>,
}

impl Generator {
    fn new(robot: &Robot, form: GraphForm) -> Generator {
        let reach = classify(robot, form);
        // A component with no inertia (a point mass's rotation, a rod's
        // spin) carries no state.
        let designated = (0..robot.joints.len())
            .map(|k| {
                reach
                    .iter()
                    .enumerate()
                    .position(|(idx, r)| *r == Reach::Joint(k) && comp_value(robot, idx) > 0.0)
            })
            .collect();
        Generator {
            form,
            reach,
            designated,
        }
    }

    fn build(self, robot: Robot, gravity: f64) -> Result<RobotGraph, RobotGraphError> {
        let Generator {
            form,
            reach,
            designated,
        } = self;
        let nj = robot.joints.len();
        let mut g = BondGraph::new();
        let mut roles: HashMap<String, Role> = HashMap::new();
        let mut add = |g: &mut BondGraph, name: String, kind: Kind, role: Option<Role>| {
            if let Some(r) = role {
                roles.insert(name.clone(), r);
            }
            g.add(&name, kind)
        };
        let comp_name =
            |idx: usize| format!("{}.{}", robot.bodies[idx / 6].name, COMPONENTS[idx % 6]);
        let storage: Vec<JointStorage> = (0..nj)
            .map(|k| match (designated[k], &robot.joints[k].drive) {
                (Some(_), _) => JointStorage::Body,
                (None, Some(_)) => JointStorage::Rotor,
                (None, None) => JointStorage::UnitPair,
            })
            .collect();

        let mut voltage_in = vec![None; nj];
        let mut torque_in = Vec::with_capacity(nj);
        for (k, j) in robot.joints.iter().enumerate() {
            if j.drive.is_some() {
                voltage_in[k] = Some(g.add_input(&format!("u_{}", j.name))?);
            }
            torque_in.push(g.add_input(&format!("tau_{}", j.name))?);
        }

        // Storage elements first, in SCAP's order of preference: windings,
        // then each joint's designated storage, then everything else.
        let mut windings = vec![None; nj];
        for (k, j) in robot.joints.iter().enumerate() {
            if let Some(d) = &j.drive {
                windings[k] = Some(add(
                    &mut g,
                    format!("{}.winding", j.name),
                    Kind::I(Law::Linear(d.motor.inductance)),
                    Some(Role::Winding(k)),
                )?);
            }
        }
        let mut comp_i: Vec<Option<ElementId>> = vec![None; reach.len()];
        let mut rotors = vec![None; nj];
        let mut pairs = vec![None; nj];
        let mut designated_el = Vec::with_capacity(nj);
        for (k, j) in robot.joints.iter().enumerate() {
            let el = match storage[k] {
                JointStorage::Body => {
                    let idx = designated[k].expect("rule 1");
                    let e = add(
                        &mut g,
                        comp_name(idx),
                        Kind::I(Law::Linear(comp_value(&robot, idx))),
                        Some(Role::Component(idx)),
                    )?;
                    comp_i[idx] = Some(e);
                    e
                }
                JointStorage::Rotor => {
                    let d = j.drive.as_ref().expect("rule 2");
                    let e = add(
                        &mut g,
                        format!("{}.rotor", j.name),
                        Kind::I(Law::Linear(d.rotor_inertia)),
                        Some(Role::Rotor(k)),
                    )?;
                    rotors[k] = Some(e);
                    e
                }
                JointStorage::UnitPair => {
                    let e = add(
                        &mut g,
                        format!("{}.unit_pair", j.name),
                        Kind::I(Law::Linear(1.0)),
                        Some(Role::Pair(k)),
                    )?;
                    pairs[k] = Some(e);
                    e
                }
            };
            designated_el.push(el);
        }
        for (k, j) in robot.joints.iter().enumerate() {
            if let (Some(d), None) = (&j.drive, rotors[k]) {
                rotors[k] = Some(add(
                    &mut g,
                    format!("{}.rotor", j.name),
                    Kind::I(Law::Linear(d.rotor_inertia)),
                    Some(Role::Rotor(k)),
                )?);
            }
        }
        for (idx, r) in reach.iter().enumerate() {
            if *r != Reach::None && comp_i[idx].is_none() && comp_value(&robot, idx) > 0.0 {
                comp_i[idx] = Some(add(
                    &mut g,
                    comp_name(idx),
                    Kind::I(Law::Linear(comp_value(&robot, idx))),
                    Some(Role::Component(idx)),
                )?);
            }
        }
        let mut cancels = vec![None; nj];
        for (k, j) in robot.joints.iter().enumerate() {
            if pairs[k].is_some() {
                cancels[k] = Some(add(
                    &mut g,
                    format!("{}.unit_pair_cancel", j.name),
                    Kind::I(Law::Linear(-1.0)),
                    Some(Role::Pair(k)),
                )?);
            }
        }

        // The joint junctions and drive trains.
        let mut speed = Vec::with_capacity(nj);
        let mut effort_bonds = Vec::with_capacity(nj);
        let mut angles = Vec::with_capacity(nj);
        let mut losses = Vec::with_capacity(nj);
        for (k, j) in robot.joints.iter().enumerate() {
            let n = &j.name;
            let joint = g.add(&format!("{n}.speed"), Kind::One)?;
            let effort_bond = match &j.drive {
                Some(d) => {
                    let supply = add(
                        &mut g,
                        format!("{n}.supply"),
                        Kind::Se(Source::Input(voltage_in[k].expect("driven"))),
                        Some(Role::Supply(k)),
                    )?;
                    let current = g.add(&format!("{n}.current"), Kind::One)?;
                    let copper = add(
                        &mut g,
                        format!("{n}.copper"),
                        Kind::R(Law::Linear(d.motor.resistance)),
                        Some(Role::Copper(k)),
                    )?;
                    let emf = add(
                        &mut g,
                        format!("{n}.emf"),
                        Kind::Gy(Modulus::Constant(d.motor.torque_constant)),
                        Some(Role::Emf(k)),
                    )?;
                    let motor = g.add(&format!("{n}.motor_speed"), Kind::One)?;
                    let gearbox = add(
                        &mut g,
                        format!("{n}.gearbox"),
                        Kind::Tf(Modulus::Constant(1.0 / d.gear_ratio)),
                        Some(Role::Gearbox(k)),
                    )?;
                    let winding = windings[k].expect("driven");
                    let rotor = rotors[k].expect("driven");
                    g.bond(&format!("{n}.b_supply"), supply.port(), current.port())?;
                    g.bond(&format!("{n}.b_winding"), current.port(), winding.port())?;
                    g.bond(&format!("{n}.b_copper"), current.port(), copper.port())?;
                    g.bond(&format!("{n}.b_emf_in"), current.port(), emf.p1())?;
                    g.bond(&format!("{n}.b_emf_out"), emf.p2(), motor.port())?;
                    g.bond(&format!("{n}.b_rotor"), motor.port(), rotor.port())?;
                    g.bond(&format!("{n}.b_gear_in"), motor.port(), gearbox.p1())?;
                    g.bond(&format!("{n}.b_gear_out"), gearbox.p2(), joint.port())?
                }
                None => {
                    let src = add(
                        &mut g,
                        format!("{n}.torque"),
                        Kind::Se(Source::Input(torque_in[k])),
                        Some(Role::Torque(k)),
                    )?;
                    g.bond(&format!("{n}.b_torque"), src.port(), joint.port())?
                }
            };
            if j.drive.is_some() {
                let torque = add(
                    &mut g,
                    format!("{n}.external_torque"),
                    Kind::Se(Source::Input(torque_in[k])),
                    Some(Role::External(k)),
                )?;
                g.bond(&format!("{n}.b_external"), torque.port(), joint.port())?;
            }
            if let (Some(p), Some(c)) = (pairs[k], cancels[k]) {
                g.bond(&format!("{n}.b_unit_pair"), joint.port(), p.port())?;
                g.bond(&format!("{n}.b_unit_pair_cancel"), joint.port(), c.port())?;
            }
            losses.push(joint_losses(&mut g, &mut add, j, joint, k)?);
            angles.push(g.add_displacement(&format!("q_{n}"), effort_bond)?);
            speed.push(joint);
            effort_bonds.push(effort_bond);
        }
        // Mimic joints: a 1-junction whose flow is the leader's through a
        // TF (the multiplier), no storage and no state of its own (its
        // coordinate is computed from the leader's in the kinematics), its
        // damping and friction as R's, booked to the leader's account.
        let mut follower_speed = Vec::with_capacity(robot.followers.len());
        for f in &robot.followers {
            let n = &f.joint.name;
            let junction = g.add(&format!("{n}.speed"), Kind::One)?;
            let tf = g.add(
                &format!("{n}.mimic"),
                Kind::Tf(Modulus::Constant(f.multiplier)),
            )?;
            g.bond(&format!("{n}.b_mimic_in"), speed[f.leader].port(), tf.p1())?;
            g.bond(&format!("{n}.b_mimic_out"), tf.p2(), junction.port())?;
            joint_losses(&mut g, &mut add, &f.joint, junction, f.leader)?;
            follower_speed.push(junction);
        }

        let mut comp_junction: Vec<Option<ElementId>> = vec![None; reach.len()];
        let mut comp_bond: Vec<Option<BondId>> = vec![None; reach.len()];
        let mut comp_flow: Vec<Option<BondId>> = vec![None; reach.len()];
        match form {
            GraphForm::Jacobian => {
                // One modulus group: every Jacobian entry, from one forward-kinematics pass.
                let kin = Arc::new(robot.clone());
                let traced = Arc::clone(&kin);
                let group = g.add_traced_modulus_group(
                    "jacobians",
                    angles.clone(),
                    robot.n_jacobian_entries(),
                    Arc::new(move |q: &[Dual], _t: Dual, out: &mut [Dual]| kin.jacobians(q, out)),
                    Arc::new(move |q: &[Sym], _t: Sym, out: &mut [Sym]| traced.jacobians(q, out)),
                )?;

                for (idx, r) in reach.iter().enumerate() {
                    let (b, c) = (idx / 6, idx % 6);
                    let base = comp_name(idx);
                    let Some(i_el) = comp_i[idx] else { continue };
                    let junction = match r {
                        Reach::None => continue,
                        Reach::Joint(j) => speed[*j],
                        Reach::Mtf(js) => {
                            let inputs: Vec<(ElementId, usize, String)> = js
                                .iter()
                                .map(|&j| {
                                    (
                                        speed[j],
                                        robot.jacobian_entry(b, c, j),
                                        robot.joints[j].name.clone(),
                                    )
                                })
                                .collect();
                            flow_sum(&mut g, &base, &inputs, group)?
                                .expect("Mtf has inputs")
                                .0
                        }
                    };
                    comp_junction[idx] = Some(junction);
                    comp_bond[idx] =
                        Some(g.bond(&format!("{base}.b_inertia"), junction.port(), i_el.port())?);
                    if c == 2 && gravity != 0.0 {
                        let body = &robot.bodies[b];
                        let se = add(
                            &mut g,
                            format!("{}.gravity", body.name),
                            Kind::Se(Source::Constant(-body.mass * gravity)),
                            Some(Role::Gravity(b)),
                        )?;
                        g.bond(
                            &format!("{}.b_gravity", body.name),
                            se.port(),
                            junction.port(),
                        )?;
                    }
                }
            }
            GraphForm::Recursive => {
                let mut ctx = BodyCtx {
                    g: &mut g,
                    roles: &mut roles,
                    robot: &robot,
                    reach: &reach,
                    comp_i: &comp_i,
                    speed: &speed,
                    follower_speed: &follower_speed,
                    joint_bonds: &effort_bonds,
                    comp_junction: &mut comp_junction,
                    comp_bond: &mut comp_bond,
                    comp_flow: &mut comp_flow,
                };
                ctx.recursive(&angles, gravity)?;
            }
        }
        // The gyroscopic rings of each body, in its principal frame: the
        // Euler ring MGY(h_k = I_k w_k) from w_a to w_b, and in the recursive
        // form the w x (m v) ring MGY(-m w_k) from v_a to v_b, for
        // (a, b) = (k+1, k+2) mod 3. Each reads the flow of the third
        // angular component's inertia bond and does no work.
        for (b, body) in robot.bodies.iter().enumerate() {
            for k in 0..3 {
                let (a, bb) = ((k + 1) % 3, (k + 2) % 3);
                let mut rings = vec![("euler", 3, body.principal[k])];
                if form == GraphForm::Recursive && body.mass > 0.0 {
                    rings.push(("transport", 0, -body.mass));
                }
                for (ring, offset, coefficient) in rings {
                    // Euler's ring reads w_k where I_k is (none: h_k = 0);
                    // the transport ring reads w_k wherever it flows.
                    let wk = if ring == "euler" {
                        comp_bond[b * 6 + 3 + k]
                    } else {
                        comp_flow[b * 6 + 3 + k]
                    };
                    let (Some(ja), Some(jb), Some(wk_bond)) = (
                        comp_junction[b * 6 + offset + a],
                        comp_junction[b * 6 + offset + bb],
                        wk,
                    ) else {
                        continue;
                    };
                    let modulus = Modulus::Modulated {
                        f: Arc::new(move |inp| Dual::constant(coefficient * inp.signals[0])),
                        traced: Some(Arc::new(move |inp| Sym::from(coefficient) * inp.signals[0])),
                        displacements: vec![],
                        signals: vec![Signal {
                            bond: wk_bond,
                            var: Variable::Flow,
                        }],
                    };
                    let name = format!("{}.{ring}{}", body.name, k + 1);
                    roles.insert(
                        name.clone(),
                        Role::Ring {
                            body: b,
                            axis: k,
                            transport: ring == "transport",
                        },
                    );
                    let mgy = g.add(&name, Kind::Gy(modulus))?;
                    g.bond(&format!("{name}.b_in"), ja.port(), mgy.p1())?;
                    g.bond(&format!("{name}.b_out"), mgy.p2(), jb.port())?;
                }
            }
        }

        // A component without storage whose flow nothing else takes (the
        // rotation of a point mass at the end of a chain, whose rings have
        // no inertia to turn): its junction has the one bond that sets its
        // flow. No storage means no effort: a zero effort source closes it,
        // exactly, doing no work. O(bonds).
        let mut bonds_at = vec![0usize; g.elements().len()];
        for bond in g.bonds() {
            bonds_at[bond.from.element.index()] += 1;
            bonds_at[bond.to.element.index()] += 1;
        }
        for (idx, junction) in comp_junction.iter().enumerate() {
            if let Some(j) = junction.filter(|j| bonds_at[j.index()] == 1) {
                let name = format!(
                    "{}.{}.no_storage",
                    robot.bodies[idx / 6].name,
                    COMPONENTS[idx % 6]
                );
                let se = g.add(&name, Kind::Se(Source::Constant(0.0)))?;
                g.bond(&format!("{name}.b"), se.port(), j.port())?;
            }
        }
        let model = Model::compile(g)?;
        let state_of = |e: ElementId| model.states().iter().position(|s| s.element == Some(e));
        let mut joints = Vec::with_capacity(nj);
        for (k, j) in robot.joints.iter().enumerate() {
            let momentum_state =
                state_of(designated_el[k]).ok_or_else(|| RobotGraphError::SpeedStorage {
                    joint: j.name.clone(),
                    storage: storage[k],
                })?;
            let momentum_factor = match storage[k] {
                JointStorage::Body => 1.0 / comp_value(&robot, designated[k].expect("rule 1")),
                JointStorage::Rotor => {
                    let d = j.drive.as_ref().expect("rule 2");
                    1.0 / (d.rotor_inertia * d.gear_ratio)
                }
                JointStorage::UnitPair => 1.0,
            };
            let current_state = match windings[k] {
                Some(w) => {
                    Some(state_of(w).ok_or_else(|| RobotGraphError::Winding(j.name.clone()))?)
                }
                None => None,
            };
            joints.push(JointHandles {
                name: j.name.clone(),
                voltage: voltage_in[k],
                torque: torque_in[k],
                angle: angles[k],
                angle_state: model
                    .state_index(&format!("q_{}", j.name))
                    .expect("declared"),
                current_state,
                inductance: j.drive.as_ref().map_or(1.0, |d| d.motor.inductance),
                momentum_state,
                momentum_factor,
                storage: storage[k],
                effort_bond: effort_bonds[k],
                resistors: losses[k].clone(),
            });
        }
        Ok(RobotGraph {
            model,
            joints,
            robot,
            gravity,
            form,
            roles,
        })
    }
}

/// What the recursive body section writes into.
struct BodyCtx<'a> {
    g: &'a mut BondGraph,
    roles: &'a mut HashMap<String, Role>,
    robot: &'a Robot,
    reach: &'a [Reach],
    comp_i: &'a [Option<ElementId>],
    speed: &'a [ElementId],
    follower_speed: &'a [ElementId],
    /// Per joint, a bond whose flow is its speed.
    joint_bonds: &'a [BondId],
    comp_junction: &'a mut [Option<ElementId>],
    comp_bond: &'a mut [Option<BondId>],
    /// Per component, a bond whose flow is the component's: its inertia's
    /// where it has one, else the one into its junction (a point mass's
    /// rotation, a rod's spin: no inertia, but a flow the transport ring
    /// reads).
    comp_flow: &'a mut [Option<BondId>],
}

impl BodyCtx<'_> {
    /// The recursive form's bodies: per component a 1-junction fed through a
    /// 0-junction sum by MTFs from the parent's components and the joint
    /// junction (moduli from [`Robot::recursive_moduli`]), its inertia, and
    /// gravity through the world-z row of the principal frame.
    fn recursive(&mut self, angles: &[DisplacementId], gravity: f64) -> Result<(), GraphError> {
        use crate::robot::kinematics::RECURSIVE_PER_BODY;
        let robot = self.robot;
        let n_mod = robot.bodies.len() * RECURSIVE_PER_BODY;
        // Structural zeros of the moduli, at the poses classify samples.
        let (samples, scale) = sampled(robot, n_mod, |q, out| robot.recursive_moduli(q, out));
        let mut nonzero = vec![false; n_mod];
        for v in &samples {
            for (k, x) in v.iter().enumerate() {
                nonzero[k] |= x.abs() > 1e-12 * scale;
            }
        }
        let kin = Arc::new(robot.clone());
        let traced = Arc::clone(&kin);
        let group = self.g.add_traced_modulus_group(
            "kinematics",
            angles.to_vec(),
            n_mod,
            Arc::new(move |q: &[Dual], _t: Dual, out: &mut [Dual]| kin.recursive_moduli(q, out)),
            Arc::new(move |q: &[Sym], _t: Sym, out: &mut [Sym]| traced.recursive_moduli(q, out)),
        )?;
        let comp = |idx: usize| format!("{}.{}", robot.bodies[idx / 6].name, COMPONENTS[idx % 6]);
        for (b, body) in robot.bodies.iter().enumerate() {
            for c in 0..6 {
                let idx = b * 6 + c;
                let base = comp(idx);
                let junction = match &self.reach[idx] {
                    Reach::None => None,
                    Reach::Joint(j) => Some((self.speed[*j], self.joint_bonds[*j])),
                    Reach::Mtf(_) => {
                        // (source junction, modulus index, source name)
                        let mut inputs: Vec<(ElementId, usize, String)> = Vec::new();
                        if let Some(p) = body.parent {
                            for col in 0..6 {
                                let src = if col < 3 {
                                    p * 6 + 3 + col
                                } else {
                                    p * 6 + col - 3
                                };
                                let entry = robot.recursive_entry(b, c, col);
                                if let (true, Some(jn)) = (nonzero[entry], self.comp_junction[src])
                                {
                                    inputs.push((jn, entry, comp(src)));
                                }
                            }
                        }
                        let own = match (body.joint, body.follower) {
                            (Some(j), _) => Some((self.speed[j], &robot.joints[j].name)),
                            (None, Some(f)) => {
                                Some((self.follower_speed[f], &robot.followers[f].joint.name))
                            }
                            (None, None) => None,
                        };
                        if let Some((junction, name)) = own {
                            let entry = robot.recursive_entry(b, c, 6);
                            if nonzero[entry] {
                                inputs.push((junction, entry, name.clone()));
                            }
                        }
                        flow_sum(self.g, &base, &inputs, group)?
                    }
                };
                self.comp_junction[idx] = junction.map(|j| j.0);
                self.comp_flow[idx] = junction.map(|j| j.1);
                if let (Some((jn, _)), Some(i_el)) = (junction, self.comp_i[idx]) {
                    let b = self
                        .g
                        .bond(&format!("{base}.b_inertia"), jn.port(), i_el.port())?;
                    self.comp_bond[idx] = Some(b);
                    self.comp_flow[idx] = Some(b);
                }
            }
            if body.mass > 0.0 && gravity != 0.0 {
                let inputs: Vec<(ElementId, usize, String)> = (0..3)
                    .filter_map(|k| {
                        let entry = robot.gravity_entry(b, k);
                        let jn = self.comp_junction[b * 6 + k]?;
                        nonzero[entry].then(|| (jn, entry, comp(b * 6 + k)))
                    })
                    .collect();
                if let Some((height, _)) =
                    flow_sum(self.g, &format!("{}.height", body.name), &inputs, group)?
                {
                    let name = format!("{}.gravity", body.name);
                    self.roles.insert(name.clone(), Role::Gravity(b));
                    let se = self
                        .g
                        .add(&name, Kind::Se(Source::Constant(-body.mass * gravity)))?;
                    self.g.bond(
                        &format!("{}.b_gravity", body.name),
                        se.port(),
                        height.port(),
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// A joint's damping and smoothed Coulomb friction as R's on its junction
/// `junction` (named after the joint), booked to joint `account`'s ledger
/// (a mimic joint's to its leader's), and the R's added; nothing for a
/// joint without either.
fn joint_losses(
    g: &mut BondGraph,
    add: &mut impl FnMut(&mut BondGraph, String, Kind, Option<Role>) -> Result<ElementId, GraphError>,
    joint: &super::Joint,
    junction: ElementId,
    account: usize,
) -> Result<Vec<ElementId>, GraphError> {
    let mut added = Vec::new();
    let n = &joint.name;
    if joint.damping > 0.0 {
        let friction = add(
            g,
            format!("{n}.friction"),
            Kind::R(Law::Linear(joint.damping)),
            Some(Role::Friction(account)),
        )?;
        g.bond(&format!("{n}.b_friction"), junction.port(), friction.port())?;
        added.push(friction);
    }
    if let Some(f) = joint.friction {
        let coulomb = add(
            g,
            format!("{n}.coulomb"),
            Kind::R(Law::Nonlinear(Arc::new(CoulombLaw(f)))),
            Some(Role::Coulomb(account)),
        )?;
        g.bond(&format!("{n}.b_coulomb"), junction.port(), coulomb.port())?;
        added.push(coulomb);
    }
    Ok(added)
}

/// A 1-junction whose flow is the sum of `modulus * source flow` over
/// `inputs` (source junction, index in the modulus group, source name),
/// through a 0-junction when there are several, and the bond into it (whose
/// flow is the junction's); `None` when there are none (the flow is
/// structurally zero).
fn flow_sum(
    g: &mut BondGraph,
    base: &str,
    inputs: &[(ElementId, usize, String)],
    group: crate::bondgraph::graph::GroupId,
) -> Result<Option<(ElementId, BondId)>, GraphError> {
    if inputs.is_empty() {
        return Ok(None);
    }
    let jn = g.add(&format!("{base}.flow"), Kind::One)?;
    let (target, mut into) = if inputs.len() == 1 {
        (jn, None)
    } else {
        let sum = g.add(&format!("{base}.sum"), Kind::Zero)?;
        let b = g.bond(&format!("{base}.b_sum"), sum.port(), jn.port())?;
        (sum, Some(b))
    };
    for (src, index, from) in inputs {
        let mtf = g.add(
            &format!("{base}.mtf_{from}"),
            Kind::Tf(Modulus::Group {
                group,
                index: *index,
            }),
        )?;
        g.bond(&format!("{base}.b_{from}_in"), src.port(), mtf.p1())?;
        let out = g.bond(&format!("{base}.b_{from}_out"), mtf.p2(), target.port())?;
        into.get_or_insert(out);
    }
    Ok(into.map(|b| (jn, b)))
}

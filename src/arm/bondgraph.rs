//! The bond graph of joints V and VI (the paper's Figure 3), built on the
//! general engine from the same URDF and motor constants as the MJCF.
//!
//! Per joint j: `Se(u_j) -> 1(i_j) [I: winding, R: copper] -> GY(Kt) ->
//! 1(w_motor) [I: rotor Je] -> TF(1/N) -> 1(qdot_j) [Se: external torque]`.
//! Per rigid body: 1-junctions for the three world components of its
//! centre-of-mass velocity (each with I = m, gravity Se on z) and the three
//! components of its angular velocity in its principal axes (each with
//! I = principal moment), the Euler junction structure as a ring of MGYs
//! with moduli `h_k = I_k w_k`, and MTFs from every joint whose Jacobian
//! column reaches that component (moduli from [`super::kinematics`], one
//! shared modulus group), summed at 0-junctions where several joints reach it.
//!
//! An angular-velocity component that is exactly one joint's speed (rod 5's
//! z about joint V, rod 6's z about joint VI) puts its inertia straight on
//! that joint's 1-junction. Those inertias are added first, so SCAP gives
//! them integral causality: the states are the paper's
//! `p1 = I5zz q5_dot`, `p5 = I6zz q6_dot` with `p65 = Le i5`, `p74 = Le i6`
//! and the angles. Every other body inertia and the rotors end in
//! derivative causality, resolved by the engine.

use std::path::Path;
use std::sync::Arc;

use super::kinematics::Chain;
use super::mjcf::{MjcfError, MjcfOptions};
use super::params::{ArmParams, LoadMode};
use crate::bondgraph::compile::CompileError;
use crate::bondgraph::graph::{
    BondGraph, BondId, DisplacementId, ElementId, GraphError, InputId, Kind, Law, Modulus, Signal,
    Source, Variable,
};
use crate::bondgraph::{Dual, Model};

/// An error building the arm's bond graph.
#[derive(Debug, thiserror::Error)]
pub enum ArmGraphError {
    /// The URDF or the motor list is not usable.
    #[error(transparent)]
    Urdf(#[from] MjcfError),
    /// The graph could not be built.
    #[error("building the arm's bond graph: {0}")]
    Graph(#[from] GraphError),
    /// The graph could not be compiled.
    #[error("compiling the arm's bond graph: {0}")]
    Compile(#[from] CompileError),
    /// Something the model does not support.
    #[error("{0}")]
    Unsupported(String),
}

/// Handles into the arm's graph for one joint.
#[derive(Debug, Clone)]
pub struct JointHandles {
    /// Joint name.
    pub name: String,
    /// Voltage input.
    pub voltage: InputId,
    /// External joint torque input (zero in normal runs).
    pub torque: InputId,
    /// The joint angle.
    pub angle: DisplacementId,
    /// State index of the joint angle.
    pub angle_state: usize,
    /// State index of the winding's flux linkage `Le i`.
    pub current_state: usize,
    /// Winding inductance, H (current = state / inductance).
    pub inductance: f64,
    /// State index of the momentum whose rate gives the joint acceleration.
    pub momentum_state: usize,
    /// `qdd = rate of that momentum * factor`.
    pub momentum_factor: f64,
    /// The bond from the gearbox to the joint: its effort is the gearbox
    /// output torque on the link, its flow the joint speed.
    pub gearbox_bond: BondId,
}

/// The compiled bond graph of the arm and where to find things in it.
pub struct ArmGraph {
    /// The compiled model.
    pub model: Model,
    /// Per joint, in the chain's order (V, VI).
    pub joints: Vec<JointHandles>,
    /// Names of the paper's states (`p1`, `p5`, `p65`, `p74`) with their indices.
    pub paper_states: Vec<(&'static str, usize)>,
    /// The chain the graph was built from.
    pub chain: Chain,
    /// Per joint, the rotor inertia reflected to the joint, `Je N^2`, kg m^2.
    pub rotor_reflected: Vec<f64>,
}

impl ArmGraph {
    /// The arm of the parameter file in one load mode.
    pub fn for_mode(params: &ArmParams, mode: LoadMode) -> Result<ArmGraph, ArmGraphError> {
        let urdf = super::urdf::generate(params, mode);
        let name = super::urdf::file_name(params, mode);
        let options = MjcfOptions::for_arm(params, &name);
        let chain = Chain::from_urdf_str(&urdf, Path::new(&name))?;
        build(chain, &options, params.gravity)
    }

    /// Index of a state by the paper's name (`p1`, `p5`, `p65`, `p74`) or the model's.
    pub fn state(&self, name: &str) -> Option<usize> {
        self.paper_states
            .iter()
            .find(|(n, _)| *n == name)
            .map(|x| x.1)
            .or_else(|| self.model.state_index(name))
    }

    /// Number of inputs: a voltage and an external torque per joint.
    pub fn input_vector(&self, voltages: &[f64], torques: &[f64]) -> Vec<f64> {
        let mut u = vec![0.0; self.model.n_inputs()];
        for (k, j) in self.joints.iter().enumerate() {
            u[j.voltage.index()] = voltages[k];
            u[j.torque.index()] = torques.get(k).copied().unwrap_or(0.0);
        }
        u
    }

    /// The state at rest at angles `q` with zero currents.
    pub fn rest_state(&self, q: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.model.n_states()];
        for (k, j) in self.joints.iter().enumerate() {
            x[j.angle_state] = q[k];
        }
        x
    }
}

/// A component: which element gets an I and how the joints reach it.
#[derive(Clone)]
enum Reach {
    /// Never moves: no element.
    None,
    /// Exactly joint j's speed: the inertia sits on the joint junction.
    Joint(usize),
    /// Through MTFs from these joints.
    Mtf(Vec<usize>),
}

fn classify(chain: &Chain) -> Vec<Reach> {
    // Sample the Jacobian at fixed pseudo-random poses: an entry that is
    // below 1e-12 (relative) at all of them is structurally zero, one that
    // is 1 at all of them is the joint's own speed.
    let nj = chain.joints.len();
    let samples: Vec<Vec<f64>> = (0..7)
        .map(|s| {
            (0..nj)
                .map(|j| ((s * 7 + j * 3) as f64 * 0.731).sin() * 3.0)
                .collect()
        })
        .collect();
    let mut vals = vec![vec![0.0; chain.n_entries()]; samples.len()];
    for (s, q) in samples.iter().enumerate() {
        let qd: Vec<Dual> = q.iter().map(|&x| Dual::constant(x)).collect();
        let mut out = vec![Dual::default(); chain.n_entries()];
        chain.jacobians(&qd, &mut out);
        vals[s] = out.iter().map(|d| d.v).collect();
    }
    let scale = vals
        .iter()
        .flatten()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(1.0);
    let mut reach = Vec::new();
    for b in 0..chain.bodies.len() {
        for c in 0..6 {
            let nonzero: Vec<usize> = (0..nj)
                .filter(|&j| {
                    vals.iter()
                        .any(|v| v[chain.entry(b, c, j)].abs() > 1e-12 * scale)
                })
                .collect();
            let unit = c >= 3
                && nonzero.len() == 1
                && vals
                    .iter()
                    .all(|v| (v[chain.entry(b, c, nonzero[0])] - 1.0).abs() < 1e-12);
            reach.push(match (nonzero.is_empty(), unit) {
                (true, _) => Reach::None,
                (false, true) => Reach::Joint(nonzero[0]),
                _ => Reach::Mtf(nonzero),
            });
        }
    }
    reach
}

/// Builds and compiles the graph of a chain with the options' motors.
pub fn build(chain: Chain, options: &MjcfOptions, gravity: f64) -> Result<ArmGraph, ArmGraphError> {
    let nj = chain.joints.len();
    let mut motors = Vec::with_capacity(nj);
    for j in &chain.joints {
        let m = options
            .motors
            .iter()
            .find(|m| m.joint == j.name)
            .ok_or_else(|| {
                ArmGraphError::Unsupported(format!("no motor for joint `{}`", j.name))
            })?;
        if (m.motor.torque_constant - m.motor.back_emf_constant).abs()
            > 1e-12 * m.motor.torque_constant
        {
            return Err(ArmGraphError::Unsupported(format!(
                "motor `{}`: the bond graph's motor is a power-conserving gyrator, so the back-EMF \
                 constant ({}) must equal the torque constant ({})",
                m.name, m.motor.back_emf_constant, m.motor.torque_constant
            )));
        }
        motors.push(m.clone());
    }
    let reach = classify(&chain);
    let mut g = BondGraph::new();
    let inputs: Vec<(InputId, InputId)> = chain
        .joints
        .iter()
        .map(|j| {
            Ok((
                g.add_input(&format!("u_{}", j.name))?,
                g.add_input(&format!("tau_ext_{}", j.name))?,
            ))
        })
        .collect::<Result<_, GraphError>>()?;

    // Storage elements first, in SCAP's order of preference: windings,
    // inertias on joint junctions, rotors, then the dependent body inertias.
    let comp_name = |b: usize, c: usize| {
        let n = &chain.bodies[b].name;
        ["m_vx", "m_vy", "m_vz", "I1", "I2", "I3"].map(|s| format!("{n}.{s}"))[c].clone()
    };
    let comp_value = |b: usize, c: usize| {
        let body = &chain.bodies[b];
        if c < 3 {
            body.mass
        } else {
            body.principal[c - 3]
        }
    };
    let windings: Vec<ElementId> = chain
        .joints
        .iter()
        .zip(&motors)
        .map(|(j, m)| {
            g.add(
                &format!("{}.winding", j.name),
                Kind::I(Law::Linear(m.motor.inductance)),
            )
        })
        .collect::<Result<_, _>>()?;
    let mut comp_i: Vec<Option<ElementId>> = vec![None; reach.len()];
    for (idx, r) in reach.iter().enumerate() {
        if matches!(r, Reach::Joint(_)) {
            let (b, c) = (idx / 6, idx % 6);
            comp_i[idx] = Some(g.add(&comp_name(b, c), Kind::I(Law::Linear(comp_value(b, c))))?);
        }
    }
    let rotors: Vec<ElementId> = chain
        .joints
        .iter()
        .zip(&motors)
        .map(|(j, m)| {
            g.add(
                &format!("{}.rotor", j.name),
                Kind::I(Law::Linear(m.rotor_inertia)),
            )
        })
        .collect::<Result<_, _>>()?;
    for (idx, r) in reach.iter().enumerate() {
        if matches!(r, Reach::Mtf(_)) {
            let (b, c) = (idx / 6, idx % 6);
            comp_i[idx] = Some(g.add(&comp_name(b, c), Kind::I(Law::Linear(comp_value(b, c))))?);
        }
    }

    // The motor chain of each joint.
    let mut speed = Vec::with_capacity(nj);
    let mut gearbox_bonds = Vec::with_capacity(nj);
    let mut angles = Vec::with_capacity(nj);
    for (k, j) in chain.joints.iter().enumerate() {
        let (m, n, (v, t)) = (&motors[k], &j.name, inputs[k]);
        let supply = g.add(&format!("{n}.supply"), Kind::Se(Source::Input(v)))?;
        let current = g.add(&format!("{n}.current"), Kind::One)?;
        let copper = g.add(
            &format!("{n}.copper"),
            Kind::R(Law::Linear(m.motor.resistance)),
        )?;
        let emf = g.add(
            &format!("{n}.emf"),
            Kind::Gy(Modulus::Constant(m.motor.torque_constant)),
        )?;
        let motor = g.add(&format!("{n}.motor_speed"), Kind::One)?;
        let gearbox = g.add(
            &format!("{n}.gearbox"),
            Kind::Tf(Modulus::Constant(1.0 / m.gear_ratio)),
        )?;
        let joint = g.add(&format!("{n}.speed"), Kind::One)?;
        let torque = g.add(&format!("{n}.external_torque"), Kind::Se(Source::Input(t)))?;
        g.bond(&format!("{n}.b_supply"), supply.port(), current.port())?;
        g.bond(
            &format!("{n}.b_winding"),
            current.port(),
            windings[k].port(),
        )?;
        g.bond(&format!("{n}.b_copper"), current.port(), copper.port())?;
        g.bond(&format!("{n}.b_emf_in"), current.port(), emf.p1())?;
        g.bond(&format!("{n}.b_emf_out"), emf.p2(), motor.port())?;
        g.bond(&format!("{n}.b_rotor"), motor.port(), rotors[k].port())?;
        g.bond(&format!("{n}.b_gear_in"), motor.port(), gearbox.p1())?;
        let gb = g.bond(&format!("{n}.b_gear_out"), gearbox.p2(), joint.port())?;
        g.bond(&format!("{n}.b_external"), torque.port(), joint.port())?;
        if j.damping > 0.0 {
            let friction = g.add(&format!("{n}.friction"), Kind::R(Law::Linear(j.damping)))?;
            g.bond(&format!("{n}.b_friction"), joint.port(), friction.port())?;
        }
        angles.push(g.add_displacement(&format!("q_{n}"), gb)?);
        speed.push(joint);
        gearbox_bonds.push(gb);
    }

    // One modulus group: every Jacobian entry, from one forward-kinematics pass.
    let ch = chain.clone();
    let group = g.add_modulus_group(
        "jacobians",
        angles.clone(),
        chain.n_entries(),
        Arc::new(move |q: &[Dual], _t: Dual, out: &mut [Dual]| ch.jacobians(q, out)),
    )?;

    // Bodies: component junctions, MTFs, gravity, the MGY ring.
    let mut comp_junction: Vec<Option<ElementId>> = vec![None; reach.len()];
    let mut comp_bond: Vec<Option<BondId>> = vec![None; reach.len()];
    for (idx, r) in reach.iter().enumerate() {
        let (b, c) = (idx / 6, idx % 6);
        let base = comp_name(b, c);
        let i_el = match comp_i[idx] {
            Some(e) => e,
            None => continue,
        };
        let junction = match r {
            Reach::None => continue,
            Reach::Joint(j) => speed[*j],
            Reach::Mtf(js) => {
                let jn = g.add(&format!("{base}.flow"), Kind::One)?;
                let target = if js.len() == 1 {
                    jn
                } else {
                    let sum = g.add(&format!("{base}.sum"), Kind::Zero)?;
                    g.bond(&format!("{base}.b_sum"), sum.port(), jn.port())?;
                    sum
                };
                for &j in js {
                    let jname = &chain.joints[j].name;
                    let mtf = g.add(
                        &format!("{base}.mtf_{jname}"),
                        Kind::Tf(Modulus::Group {
                            group,
                            index: chain.entry(b, c, j),
                        }),
                    )?;
                    g.bond(&format!("{base}.b_{jname}_in"), speed[j].port(), mtf.p1())?;
                    g.bond(&format!("{base}.b_{jname}_out"), mtf.p2(), target.port())?;
                }
                jn
            }
        };
        comp_junction[idx] = Some(junction);
        comp_bond[idx] =
            Some(g.bond(&format!("{base}.b_inertia"), junction.port(), i_el.port())?);
        if c == 2 && gravity != 0.0 {
            let mass = chain.bodies[b].mass;
            let se = g.add(
                &format!("{}.gravity", chain.bodies[b].name),
                Kind::Se(Source::Constant(-mass * gravity)),
            )?;
            g.bond(
                &format!("{}.b_gravity", chain.bodies[b].name),
                se.port(),
                junction.port(),
            )?;
        }
    }
    for (b, body) in chain.bodies.iter().enumerate() {
        // MGY(h_k) from w_a to w_b, (a, b) = (k+1, k+2) mod 3, h_k = I_k w_k.
        for k in 0..3 {
            let (a, bb) = ((k + 1) % 3, (k + 2) % 3);
            let at = |c: usize| b * 6 + 3 + c;
            let (Some(ja), Some(jb), Some(hk_bond)) = (
                comp_junction[at(a)],
                comp_junction[at(bb)],
                comp_bond[at(k)],
            ) else {
                continue;
            };
            let ik = body.principal[k];
            let m = Modulus::Modulated {
                f: Arc::new(move |inp| Dual::constant(ik * inp.signals[0])),
                displacements: vec![],
                signals: vec![Signal {
                    bond: hk_bond,
                    var: Variable::Flow,
                }],
            };
            let name = format!("{}.euler{}", body.name, k + 1);
            let mgy = g.add(&name, Kind::Gy(m))?;
            g.bond(&format!("{name}.b_in"), ja.port(), mgy.p1())?;
            g.bond(&format!("{name}.b_out"), mgy.p2(), jb.port())?;
        }
    }

    let model = Model::compile(g)?;
    let state_of = |e: ElementId| model.states().iter().position(|s| s.element == Some(e));
    let mut joints = Vec::with_capacity(nj);
    for (k, j) in chain.joints.iter().enumerate() {
        // The integral inertia that carries this joint's speed.
        let on_joint = reach
            .iter()
            .enumerate()
            .filter(|(_, r)| matches!(r, Reach::Joint(jj) if *jj == k))
            .find_map(|(idx, _)| {
                comp_i[idx]
                    .and_then(|e| state_of(e).map(|s| (s, 1.0 / comp_value(idx / 6, idx % 6))))
            });
        let (momentum_state, momentum_factor) = match on_joint {
            Some(x) => x,
            None => {
                let s = state_of(rotors[k]).ok_or_else(|| {
                    ArmGraphError::Unsupported(format!(
                        "joint `{}`: no inertia in integral causality carries its speed",
                        j.name
                    ))
                })?;
                (s, 1.0 / (motors[k].rotor_inertia * motors[k].gear_ratio))
            }
        };
        joints.push(JointHandles {
            name: j.name.clone(),
            voltage: inputs[k].0,
            torque: inputs[k].1,
            angle: angles[k],
            angle_state: model
                .state_index(&format!("q_{}", j.name))
                .expect("declared"),
            current_state: state_of(windings[k]).expect("windings are integral"),
            inductance: motors[k].motor.inductance,
            momentum_state,
            momentum_factor,
            gearbox_bond: gearbox_bonds[k],
        });
    }
    let mut paper_states = Vec::new();
    if nj == 2 {
        paper_states = vec![
            ("p1", joints[0].momentum_state),
            ("p5", joints[1].momentum_state),
            ("p65", joints[0].current_state),
            ("p74", joints[1].current_state),
        ];
    }
    let rotor_reflected = motors
        .iter()
        .map(|m| m.rotor_inertia * m.gear_ratio * m.gear_ratio)
        .collect();
    Ok(ArmGraph {
        model,
        joints,
        paper_states,
        chain,
        rotor_reflected,
    })
}

/// The arm's energy ledger grouped as the paper's energy model reads it:
/// per joint, electrical energy in, copper loss, magnetic and rotor energy;
/// per body, kinetic energy; and the work done against gravity.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ArmEnergy {
    /// Per joint: (name, supplied by the voltage source, copper loss,
    /// change in magnetic energy, change in rotor kinetic energy), J.
    pub joints: Vec<(String, f64, f64, f64, f64)>,
    /// Per joint: (name, energy dissipated by joint friction), J.
    pub friction: Vec<(String, f64)>,
    /// Per body: (name, change in kinetic energy), J.
    pub bodies: Vec<(String, f64)>,
    /// Work done against gravity (the rise in potential energy), J.
    pub gravity_work: f64,
    /// Work done by the external joint torques, J (zero in normal runs).
    pub external_work: f64,
    /// The ledger's residual, J.
    pub residual: f64,
    /// The residual relative to the largest flow of energy.
    pub relative_residual: f64,
}

/// Groups a ledger of the arm's graph by joint and body.
pub fn summarize(ledger: &crate::bondgraph::ledger::Ledger) -> ArmEnergy {
    let sum = |v: &[(String, f64)], f: &dyn Fn(&str) -> bool| {
        v.iter().filter(|(n, _)| f(n)).map(|x| x.1).sum::<f64>()
    };
    let change =
        |f: &dyn Fn(&str) -> bool| sum(&ledger.stored_end, f) - sum(&ledger.stored_start, f);
    let mut joints: Vec<String> = ledger
        .supplied
        .iter()
        .filter_map(|(n, _)| n.strip_suffix(".supply").map(str::to_owned))
        .collect();
    joints.sort();
    let mut bodies: Vec<String> = ledger
        .stored_end
        .iter()
        .filter_map(|(n, _)| n.split_once('.').map(|x| x.0.to_owned()))
        .filter(|b| !joints.contains(b))
        .collect();
    bodies.sort();
    bodies.dedup();
    ArmEnergy {
        joints: joints
            .iter()
            .map(|j| {
                (
                    j.clone(),
                    sum(&ledger.supplied, &|n| n == format!("{j}.supply")),
                    sum(&ledger.dissipated, &|n| n == format!("{j}.copper")),
                    change(&|n| n == format!("{j}.winding")),
                    change(&|n| n == format!("{j}.rotor")),
                )
            })
            .collect(),
        friction: joints
            .iter()
            .map(|j| {
                (
                    j.clone(),
                    sum(&ledger.dissipated, &|n| n == format!("{j}.friction")),
                )
            })
            .collect(),
        bodies: bodies
            .iter()
            .map(|b| (b.clone(), change(&|n| n.starts_with(&format!("{b}.")))))
            .collect(),
        gravity_work: -sum(&ledger.supplied, &|n| n.ends_with(".gravity")),
        external_work: sum(&ledger.supplied, &|n| n.ends_with(".external_torque")),
        residual: ledger.residual(),
        relative_residual: ledger.residual() / ledger.scale().max(f64::MIN_POSITIVE),
    }
}

impl std::fmt::Display for ArmEnergy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "  energy ledger of the bond graph (J):")?;
        for (j, supplied, copper, magnetic, rotor) in &self.joints {
            writeln!(
                f,
                "    {j}: supplied {supplied:.6}, copper loss {copper:.6}, magnetic {magnetic:+.3e}, rotor kinetic {rotor:+.3e}"
            )?;
        }
        for (j, loss) in &self.friction {
            if *loss != 0.0 {
                writeln!(f, "    {j}: joint friction loss {loss:.6}")?;
            }
        }
        for (b, ke) in &self.bodies {
            writeln!(f, "    {b}: kinetic {ke:+.6e}")?;
        }
        writeln!(f, "    work against gravity {:.6}", self.gravity_work)?;
        write!(
            f,
            "    residual (supplied - dissipated - stored) {:.3e} ({:.2e} of the largest flow)",
            self.residual, self.relative_residual
        )
    }
}

impl ArmGraph {
    /// Inverse dynamics from the bond graph: the gearbox output torque on each
    /// link (rotor inertia excluded) that gives accelerations `qdd` at angles
    /// `q` and speeds `qd`. With the windings unpowered, the graph's joint
    /// accelerations are `M^-1 (tau_ext - b)` (M with the rotors); one
    /// evaluation per joint plus one gives M and b exactly, and then
    /// `tau = M qdd + b - Je N^2 qdd`.
    pub fn inverse_dynamics(
        &self,
        ws: &mut crate::bondgraph::Workspace,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<Vec<f64>, crate::bondgraph::compile::SingularSystem> {
        let nj = self.joints.len();
        let mut x = self.rest_state(q);
        for (k, j) in self.joints.iter().enumerate() {
            x[j.momentum_state] = qd[k] / j.momentum_factor;
        }
        let mut dx = vec![0.0; x.len()];
        let zero = vec![0.0; nj];
        let mut accel = |tau: &[f64]| -> Result<
            nalgebra::DVector<f64>,
            crate::bondgraph::compile::SingularSystem,
        > {
            let u = self.input_vector(&zero, tau);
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
        let m = minv
            .try_inverse()
            .ok_or(crate::bondgraph::compile::SingularSystem { t: 0.0 })?;
        let a = nalgebra::DVector::from_column_slice(qdd);
        let tau = &m * (&a - &free);
        Ok((0..nj)
            .map(|k| tau[k] - self.rotor_inertia_at_joint(k) * qdd[k])
            .collect())
    }

    /// The rotor inertia reflected to joint `k`, `Je N^2`, kg m^2.
    pub fn rotor_inertia_at_joint(&self, k: usize) -> f64 {
        self.rotor_reflected[k]
    }
}

//! A robot's generated bond graph written as an editable model file: the
//! place a modeller starts from, simplifies, and verifies again.
//!
//! The file has the generated graph's elements, bonds and displacements in
//! its order (so it compiles to the same causality and states), its numbers
//! as named parameters (per body its mass and principal moments, per drive
//! its motor constants and gear ratio, per joint its damping, and `g`), the
//! gyroscopic rings as `I_k * flow(bond)` and `-m * flow(bond)`, and the
//! kinematic moduli as expressions of the joint angles, produced by running
//! the generator's own kinematics over symbolic numbers: the rotations and
//! lever arms of the URDF's geometry are numbers inside them, each body's
//! world rotation a named definition (`R_<body>_<row><column>`), and every
//! other shared subexpression a definition `k<n>`. Written this way the
//! expressions perform the generator's operations in its order, so the file
//! reproduces the generated graph's state rates to round-off (checked here
//! on every export, at three states, before the text is returned).
//!
//! Cost: linear in the graph (the recursive form's kinematics are linear in
//! the bodies).

use std::collections::HashMap;

use super::bondgraph::{GraphForm, RobotGraph, Role};
use crate::bondgraph::file;
use crate::bondgraph::graph::{ElementId, Kind, Modulus};
use crate::bondgraph::symbolic::{self, Term};
use crate::bondgraph::write::{self, Annotations, JointSection, Naming};

/// Why a robot's graph could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The graph has something the file cannot say.
    #[error(transparent)]
    Write(#[from] write::WriteError),
    /// The graph was generated without gravity, so it has no gravity
    /// elements to write.
    #[error(
        "the graph was generated without gravity: its gravity sources are missing, so a file written from it could not take the scenario's gravity"
    )]
    NoGravity,
    /// The written file does not reproduce the graph (a defect of armbond,
    /// reported rather than written).
    #[error("the exported model file does not reproduce the generated graph: {0}")]
    Mismatch(String),
    /// A joint has Coulomb friction, whose law a model file cannot write.
    #[error(
        "joint `{0}` has Coulomb friction, whose law (-F tanh(qd / v_s)) a model file cannot write: its nonlinear laws are polynomials"
    )]
    Coulomb(String),
    /// The file would exceed what armbond reads as a model file.
    #[error(
        "the exported model file would be {bytes} bytes, above the {limit} a model file may have: the robot is too large to export"
    )]
    TooLarge {
        /// Its size.
        bytes: usize,
        /// The limit ([`file::MAX_FILE_BYTES`]).
        limit: u64,
    },
}

/// The model file of `rg`, with `header` lines at its top (what made it).
pub fn export(rg: &RobotGraph, header: &[String]) -> Result<String, ExportError> {
    if rg.gravity == 0.0 {
        return Err(ExportError::NoGravity);
    }
    if let Some(j) = rg.robot.joints.iter().find(|j| j.friction.is_some()) {
        return Err(ExportError::Coulomb(j.name.clone()));
    }
    let g = rg.model.graph();
    let robot = &rg.robot;
    let mut naming = Naming::of(g);
    let mut a = Annotations {
        header: header.to_vec(),
        ..Annotations::default()
    };

    // Parameters: one per number with a meaning, named after its body or
    // joint.
    let gravity = naming.fresh("g");
    a.parameters.push((
        gravity.clone(),
        rg.gravity,
        "m/s^2, gravity along world -z; [robot] binds it to the scenario's".into(),
    ));
    let mut body_params: Vec<Option<[String; 4]>> = vec![None; robot.bodies.len()];
    let mut joint_params: HashMap<(usize, &str), String> = HashMap::new();
    let mut body_param = |b: usize, k: usize, naming: &mut Naming, a: &mut Annotations| {
        if body_params[b].is_none() {
            let body = &robot.bodies[b];
            let names = [
                naming.fresh(&format!("m_{}", body.name)),
                naming.fresh(&format!("I1_{}", body.name)),
                naming.fresh(&format!("I2_{}", body.name)),
                naming.fresh(&format!("I3_{}", body.name)),
            ];
            a.parameters.push((
                names[0].clone(),
                body.mass,
                format!("kg, mass of link `{}`", body.name),
            ));
            for i in 0..3 {
                a.parameters.push((
                    names[i + 1].clone(),
                    body.principal[i],
                    format!(
                        "kg m^2, principal moment {} of `{}` about its centre of mass",
                        i + 1,
                        body.name
                    ),
                ));
            }
            body_params[b] = Some(names);
        }
        body_params[b].as_ref().expect("set above")[k].clone()
    };
    let mut joint_param = |j: usize,
                           what: &'static str,
                           v: f64,
                           unit: &str,
                           naming: &mut Naming,
                           a: &mut Annotations| {
        joint_params
            .entry((j, what))
            .or_insert_with(|| {
                let name = naming.fresh(&format!("{what}_{}", robot.joints[j].name));
                a.parameters.push((
                    name.clone(),
                    v,
                    format!("{unit} of joint `{}`", robot.joints[j].name),
                ));
                name
            })
            .clone()
    };
    for (k, el) in g.elements().iter().enumerate() {
        let id = ElementId(k as u32);
        let Some(role) = rg.roles.get(&el.name) else {
            continue;
        };
        let drive = |j: usize| robot.joints[j].drive.as_ref();
        let text = match *role {
            Role::Component(idx) => {
                let (b, c) = (idx / 6, idx % 6);
                Some(body_param(
                    b,
                    if c < 3 { 0 } else { c - 2 },
                    &mut naming,
                    &mut a,
                ))
            }
            Role::Gravity(b) => {
                let m = body_param(b, 0, &mut naming, &mut a);
                Some(format!("-{m} * {gravity}"))
            }
            Role::Winding(j) => drive(j).map(|d| {
                joint_param(
                    j,
                    "L",
                    d.motor.inductance,
                    "H, winding inductance",
                    &mut naming,
                    &mut a,
                )
            }),
            Role::Copper(j) => drive(j).map(|d| {
                joint_param(
                    j,
                    "R",
                    d.motor.resistance,
                    "ohm, winding resistance",
                    &mut naming,
                    &mut a,
                )
            }),
            Role::Emf(j) => drive(j).map(|d| {
                joint_param(
                    j,
                    "Kt",
                    d.motor.torque_constant,
                    "N m/A (= V s/rad), torque and back-EMF constant",
                    &mut naming,
                    &mut a,
                )
            }),
            Role::Gearbox(j) => drive(j).map(|d| {
                let n = joint_param(
                    j,
                    "N",
                    d.gear_ratio,
                    "gear ratio (motor turns per joint turn)",
                    &mut naming,
                    &mut a,
                );
                format!("1 / {n}")
            }),
            Role::Rotor(j) => drive(j).map(|d| {
                joint_param(
                    j,
                    "Jm",
                    d.rotor_inertia,
                    "kg m^2, rotor inertia on the motor side",
                    &mut naming,
                    &mut a,
                )
            }),
            Role::Friction(j) => Some(joint_param(
                j,
                "damping",
                robot.joints[j].damping,
                "N m s/rad (N s/m), viscous damping (URDF)",
                &mut naming,
                &mut a,
            )),
            Role::Ring {
                body,
                axis,
                transport,
            } => {
                let Kind::Gy(Modulus::Modulated { signals, .. }) = &el.kind else {
                    continue;
                };
                let bond = naming.bond(signals[0].bond).to_owned();
                let m = if transport {
                    format!("-{}", body_param(body, 0, &mut naming, &mut a))
                } else {
                    body_param(body, axis + 1, &mut naming, &mut a)
                };
                a.moduli.insert(id, format!("{m} * flow({bond})"));
                None
            }
            Role::Supply(_)
            | Role::Torque(_)
            | Role::External(_)
            | Role::Pair(_)
            | Role::Coulomb(_) => None,
        };
        if let Some(t) = text {
            a.values.insert(id, t);
        }
    }

    // The kinematic moduli: the generator's modulus group run over terms.
    let grouped: Vec<(ElementId, usize)> = g
        .elements()
        .iter()
        .enumerate()
        .filter_map(|(k, el)| match el.kind {
            Kind::Tf(Modulus::Group { index, .. }) | Kind::Gy(Modulus::Group { index, .. }) => {
                Some((ElementId(k as u32), index))
            }
            _ => None,
        })
        .collect();
    if !grouped.is_empty() {
        let angles: Vec<String> = rg
            .joints
            .iter()
            .map(|j| naming.displacement(j.angle).to_owned())
            .collect();
        let rendered = symbolic::session(|| {
            let q: Vec<Term> = angles.iter().map(|n| Term::name(n)).collect();
            let mut out = vec![Term::from(0.0); group_outputs(rg)];
            match rg.form {
                GraphForm::Recursive => robot.recursive_moduli(&q, &mut out),
                GraphForm::Jacobian => robot.jacobians(&q, &mut out),
            }
            let wanted: Vec<Term> = grouped.iter().map(|&(_, i)| out[i]).collect();
            let mut next = 0;
            symbolic::render(&wanted, &mut |label| match label {
                Some(l) => naming.fresh(l),
                None => {
                    next += 1;
                    naming.fresh(&format!("k{next}"))
                }
            })
        });
        a.definitions = rendered.definitions;
        for (&(id, _), text) in grouped.iter().zip(rendered.outputs) {
            a.moduli.insert(id, text);
        }
    }

    // The [robot] map: each joint's angle, speed bond, command and current.
    let joints = rg
        .joints
        .iter()
        .map(|j| JointSection {
            joint: j.name.clone(),
            angle: naming.displacement(j.angle).to_owned(),
            speed: naming.bond(j.effort_bond).to_owned(),
            command: naming.input(j.voltage.unwrap_or(j.torque)).to_owned(),
            current: j.current_state.and_then(|s| {
                let winding = rg.model.states()[s].element?;
                g.bonds()
                    .iter()
                    .position(|b| b.to.element == winding || b.from.element == winding)
                    .map(|b| naming.bond(crate::bondgraph::BondId(b as u32)).to_owned())
            }),
        })
        .collect();
    a.robot = Some((Some(gravity), joints));
    let text = write::write(g, &naming, &a)?;
    if text.len() as u64 > file::MAX_FILE_BYTES {
        return Err(ExportError::TooLarge {
            bytes: text.len(),
            limit: file::MAX_FILE_BYTES,
        });
    }
    check(rg, &text)?;
    Ok(text)
}

/// Outputs of the graph's modulus group (the generator makes one).
fn group_outputs(rg: &RobotGraph) -> usize {
    rg.model.graph().groups().first().map_or(0, |g| g.outputs)
}

/// The exported text compiles to the generated graph's states and gives its
/// state rates to round-off at three states with every input set.
fn check(rg: &RobotGraph, text: &str) -> Result<(), ExportError> {
    let mismatch = |m: String| ExportError::Mismatch(m);
    let mf = file::parse(text, std::path::Path::new("exported model"))
        .map_err(|e| mismatch(e.to_string()))?;
    let (a, b) = (&rg.model, &mf.model);
    if a.n_states() != b.n_states() || a.n_unknowns() != b.n_unknowns() {
        return Err(mismatch(format!(
            "{} states and {} unknowns, the graph has {} and {}",
            b.n_states(),
            b.n_unknowns(),
            a.n_states(),
            a.n_unknowns()
        )));
    }
    let n = a.n_states();
    let nu = a.graph().inputs().len();
    let (mut wa, mut wb) = (a.workspace(), b.workspace());
    for s in 0..3 {
        let x: Vec<f64> = (0..n)
            .map(|k| ((s * 11 + k * 5) as f64 * 0.613).sin() * 0.7)
            .collect();
        let u: Vec<f64> = (0..nu).map(|k| ((s + k * 3) as f64 * 0.37).cos()).collect();
        let (mut da, mut db) = (vec![0.0; n], vec![0.0; n]);
        a.evaluate(&mut wa, 0.0, &x, &u, &mut da)
            .map_err(|e| mismatch(e.to_string()))?;
        b.evaluate(&mut wb, 0.0, &x, &u, &mut db)
            .map_err(|e| mismatch(e.to_string()))?;
        let scale = da.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for k in 0..n {
            if (da[k] - db[k]).abs() > 1e-11 * scale {
                return Err(mismatch(format!(
                    "the rate of state `{}` is {:e} in the file, {:e} in the graph",
                    a.states()[k].name,
                    db[k],
                    da[k]
                )));
            }
        }
    }
    Ok(())
}

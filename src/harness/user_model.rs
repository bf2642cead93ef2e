//! A user's bond graph attached to a robot: the model file's `[robot]`
//! section says, per URDF joint, which displacement is the joint's angle,
//! which bond's flow is its speed (and effort the torque on the link), which
//! input carries its command, and for a joint with a drive which bond's flow
//! is the motor current; and which parameter is gravity.
//!
//! Attaching checks the map against the robot (every moving joint mapped
//! once, every name in the model, domains that fit the joint) and finds,
//! per joint, how the harness reads it from the model's states: the joint
//! speed as a constant combination of momentum states (probed on the
//! compiled model, one evaluation per momentum at each of three poses, and
//! refused where the combination changes with the pose), and the current
//! from the winding's flux linkage. Every joint signal is then a constant
//! linear map of the state, which is what matched integration needs (a
//! textbook arm whose second link's inertia sits on `q1' + q2'` reads
//! `q2' = p2 / I2 - p1 / I1`). Gravity is bound: the named parameter is set
//! to the scenario's value before the file's expressions are evaluated. The
//! model file is read once; attaching parses it at most twice (a second
//! time to bind gravity).

use std::path::PathBuf;

use crate::bondgraph::compile::StateKind;
use crate::bondgraph::file::{self, FileError, Located, ModelFile, Options};
use crate::bondgraph::graph::{BondId, Kind, Law};
use crate::bondgraph::simulate::Domain;
use crate::input::Source;
use crate::robot::{JointKind, Robot};

use super::bondgraph_engine::JointPorts;

/// Why a model cannot be attached to a robot.
#[derive(Debug, thiserror::Error)]
pub enum AttachError {
    /// The file does not read or compile.
    #[error(transparent)]
    File(#[from] FileError),
    /// The file has no `[robot]` section.
    #[error(
        "{path}: the model has no [robot] section: say for each joint of the robot its `angle` (a displacement), `speed` (a bond), `command` (an input) and, with a drive, `current` (a bond); see docs/model-file.md"
    )]
    NoMap {
        /// The model file.
        path: PathBuf,
    },
    /// A moving joint of the robot that the map does not name.
    #[error(
        "{path}:{line}: [robot] does not map joint `{joint}` of the robot (its joints: {joints}): every moving joint needs its angle, speed and command"
    )]
    Unmapped {
        /// The model file.
        path: PathBuf,
        /// Where the section starts.
        line: usize,
        /// The joint.
        joint: String,
        /// The robot's joints.
        joints: String,
    },
    /// A name of the map that does not fit the model or the robot.
    #[error("{path}:{}:{}: joint `{joint}`: {message}", .at.line, .at.column)]
    At {
        /// The model file.
        path: PathBuf,
        /// The joint.
        joint: String,
        /// The name and where it stands.
        at: Located,
        /// What is wrong.
        message: String,
    },
    /// The parameter named as gravity is not one.
    #[error("{path}:{}:{}: [robot] gravity: `{}` is not a parameter of the model (its parameters: {known})", .at.line, .at.column, .at.name)]
    Gravity {
        /// The model file.
        path: PathBuf,
        /// The name and where it stands.
        at: Located,
        /// The file's parameters.
        known: String,
    },
}

/// How the model's gravity was bound to the scenario's.
#[derive(Debug, Clone, PartialEq)]
pub struct GravityBinding {
    /// The parameter.
    pub parameter: String,
    /// Its value in the file, m/s^2.
    pub file_value: f64,
    /// The scenario's, which the model runs with, m/s^2.
    pub bound: f64,
}

/// A user's model attached to a robot.
pub struct UserModel {
    /// The model, compiled with gravity bound and any unit pairs added.
    pub file: ModelFile,
    /// Per joint, in the robot's order, where the harness reads and drives it.
    pub ports: Vec<JointPorts>,
    /// The model at rest (every momentum zero), joint coordinates aside.
    pub rest: Vec<f64>,
    /// Per joint, a sentence on which states carry its speed and current.
    pub choices: Vec<String>,
    /// Gravity, when the map names it.
    pub gravity: Option<GravityBinding>,
}

impl std::fmt::Debug for UserModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UserModel")
            .field("path", &self.file.path)
            .field("ports", &self.ports)
            .field("choices", &self.choices)
            .finish_non_exhaustive()
    }
}

/// A state that carries a flow: its index and `flow = state * factor`.
fn storage_on(model: &crate::bondgraph::Model, bond: BondId) -> Option<(usize, f64, String)> {
    let g = model.graph();
    let b = &g.bonds()[bond.index()];
    let integral_inertia = |e: crate::bondgraph::ElementId| -> Option<(usize, f64, String)> {
        let el = &g.elements()[e.index()];
        match el.kind {
            Kind::I(Law::Linear(i)) if i != 0.0 => model
                .states()
                .iter()
                .position(|s| s.element == Some(e) && s.kind == StateKind::Momentum)
                .map(|k| (k, 1.0 / i, el.name.clone())),
            _ => None,
        }
    };
    for end in [b.from.element, b.to.element] {
        if let Some(s) = integral_inertia(end) {
            return Some(s);
        }
    }
    for end in [b.from.element, b.to.element] {
        if matches!(g.elements()[end.index()].kind, Kind::One) {
            for (other, _) in g.bonds_at(end) {
                let ob = &g.bonds()[other.index()];
                let far = if ob.from.element == end {
                    ob.to.element
                } else {
                    ob.from.element
                };
                if let Some(s) = integral_inertia(far) {
                    return Some(s);
                }
            }
        }
    }
    None
}

/// A flow as a combination of states: `(state, coefficient)`.
type FlowMap = Vec<(usize, f64)>;

/// The poses the flow maps are probed at: joint `j` at its start plus
/// `offset (1 + 0.3 j)` rad (or m), every other displacement at its initial
/// value.
const PROBE_OFFSETS: [f64; 3] = [0.0, 0.13, -0.11];

/// The flow of each of `bonds` as a constant combination of the model's
/// momentum states (`(state, coefficient)`, coefficients below 1e-13 of the
/// largest dropped): with every input zero, one evaluation per momentum at
/// unit value and the rest zero, at each of [`PROBE_OFFSETS`] from `start`
/// (the model's state at the start pose: its joint angles at `angles`).
/// Refused, with
/// the index of the bond and why, where a flow is not zero at zero momenta
/// (a flow source sets it), or its combination changes with the pose (a
/// modulated transformer between it and the inertias), or no momentum
/// reaches it. Cost: three times (momenta + 1) evaluations.
fn flow_maps(
    model: &crate::bondgraph::Model,
    bonds: &[BondId],
    start: &[f64],
    angles: &[usize],
) -> Result<Vec<FlowMap>, (usize, String)> {
    let states = model.states();
    let momenta: Vec<usize> = (0..states.len())
        .filter(|&k| states[k].kind == StateKind::Momentum)
        .collect();
    let mut ws = model.workspace();
    let u = vec![0.0; model.n_inputs()];
    let mut dx = vec![0.0; states.len()];
    let mut maps: Vec<Vec<f64>> = Vec::new();
    for (p, offset) in PROBE_OFFSETS.iter().enumerate() {
        let mut x = start.to_vec();
        for (k, s) in states.iter().enumerate() {
            if s.kind != StateKind::Displacement {
                x[k] = 0.0;
            }
        }
        for (j, &a) in angles.iter().enumerate() {
            x[a] += offset * (1.0 + 0.3 * j as f64);
        }
        let eval = |x: &[f64], ws: &mut crate::bondgraph::Workspace, dx: &mut [f64]| {
            model
                .evaluate(ws, 0.0, x, &u, dx)
                .map(|()| bonds.iter().map(|b| ws.flow(*b)).collect::<Vec<f64>>())
        };
        let pose: Vec<f64> = angles.iter().map(|&a| x[a]).collect();
        let probe_err = |e: crate::bondgraph::compile::SingularSystem| {
            (
                0,
                format!("probing the model near the start pose (joint coordinates {pose:?}): {e}"),
            )
        };
        let zero = eval(&x, &mut ws, &mut dx).map_err(probe_err)?;
        if let Some(b) = zero.iter().position(|f| *f != 0.0) {
            return Err((
                b,
                "its speed is not zero with every momentum zero: a flow source sets it, so it is not a state of the model".into(),
            ));
        }
        let mut columns: Vec<Vec<f64>> = Vec::with_capacity(momenta.len());
        for &k in &momenta {
            x[k] = 1.0;
            let c = eval(&x, &mut ws, &mut dx).map_err(probe_err)?;
            columns.push(c);
            x[k] = 0.0;
        }
        let at_pose: Vec<f64> = (0..bonds.len())
            .flat_map(|b| columns.iter().map(move |c| c[b]))
            .collect();
        if p == 0 {
            maps.push(at_pose);
        } else {
            let first = &maps[0];
            let n = momenta.len();
            for b in 0..bonds.len() {
                let row = |v: &[f64]| v[b * n..(b + 1) * n].to_vec();
                let (a, c) = (row(first), row(&at_pose));
                let scale = a.iter().chain(&c).fold(0.0f64, |m, v| m.max(v.abs()));
                if a.iter()
                    .zip(&c)
                    .any(|(x, y)| (x - y).abs() > 1e-12 * scale.max(f64::MIN_POSITIVE))
                {
                    return Err((
                        b,
                        "its speed is a combination of momenta that changes with the pose (a modulated transformer lies between the joint and the inertias that carry its speed): put an inertia whose flow is the joint speed, or a constant combination of joint speeds, on the joint's junction".into(),
                    ));
                }
            }
        }
    }
    let n = momenta.len();
    let first = &maps[0];
    (0..bonds.len())
        .map(|b| {
            let row = &first[b * n..(b + 1) * n];
            let scale = row.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let terms: Vec<(usize, f64)> = row
                .iter()
                .zip(&momenta)
                .filter(|(c, _)| c.abs() > 1e-13 * scale)
                .map(|(c, k)| (*k, *c))
                .collect();
            if terms.is_empty() {
                Err((
                    b,
                    "no momentum state of the model reaches its speed bond: the joint would not move".into(),
                ))
            } else {
                Ok(terms)
            }
        })
        .collect()
}

/// The first joint whose speed combination depends linearly on the
/// earlier ones (rank test, relative 1e-9), if any.
fn dependent(maps: &[FlowMap], n_states: usize) -> Option<usize> {
    let mut rows: Vec<nalgebra::DVector<f64>> = Vec::new();
    for (k, m) in maps.iter().enumerate() {
        let mut v = nalgebra::DVector::zeros(n_states);
        for &(s, c) in m {
            v[s] = c;
        }
        rows.push(v);
        let a = nalgebra::DMatrix::from_columns(&rows);
        let sv = a.singular_values();
        let max = sv.iter().fold(0.0f64, |m, x| m.max(*x));
        if sv.iter().any(|x| *x <= 1e-9 * max) {
            return Some(k);
        }
    }
    None
}

/// Whether two bonds carry one flow: the same bond, or both on one 1-junction.
fn same_flow(g: &crate::bondgraph::BondGraph, a: BondId, b: BondId) -> bool {
    if a == b {
        return true;
    }
    let ends = |x: BondId| {
        let bx = &g.bonds()[x.index()];
        [bx.from.element, bx.to.element]
    };
    ends(a)
        .iter()
        .any(|e| matches!(g.elements()[e.index()].kind, Kind::One) && ends(b).contains(e))
}

impl UserModel {
    /// Attaches the model file `source` to `robot`, its gravity parameter
    /// (if the map names one) set to `gravity`, m/s^2, its speeds probed
    /// near the joint coordinates `start`.
    pub fn attach(
        source: &Source,
        robot: &Robot,
        gravity: f64,
        start: &[f64],
    ) -> Result<UserModel, AttachError> {
        UserModel::attach_with(source, robot, gravity, start, &[])
    }

    /// [`UserModel::attach`] with some of the model's parameters set to
    /// other values (`overrides`: name and value), as a fit tries them.
    pub fn attach_with(
        source: &Source,
        robot: &Robot,
        gravity: f64,
        start: &[f64],
        overrides: &[(&str, f64)],
    ) -> Result<UserModel, AttachError> {
        let path = source.path().to_owned();
        let first = file::parse_with(&source.text, &path, &Options { overrides })?;
        let map = first
            .robot
            .clone()
            .ok_or_else(|| AttachError::NoMap { path: path.clone() })?;
        let at = |joint: &str, l: &Located, message: String| AttachError::At {
            path: path.clone(),
            joint: joint.to_owned(),
            at: l.clone(),
            message,
        };
        // The gravity parameter.
        let gravity_binding = match &map.gravity {
            None => None,
            Some(g) => {
                let value = first
                    .parameters
                    .iter()
                    .find(|(n, _)| *n == g.name)
                    .map(|p| p.1)
                    .ok_or_else(|| AttachError::Gravity {
                        path: path.clone(),
                        at: g.clone(),
                        known: first
                            .parameters
                            .iter()
                            .map(|p| p.0.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                    })?;
                Some(GravityBinding {
                    parameter: g.name.clone(),
                    file_value: value,
                    bound: gravity,
                })
            }
        };
        // Every moving joint mapped once, every entry a joint of the robot.
        for m in &map.joints {
            if robot.joint_index(&m.joint.name).is_none() {
                return Err(at(
                    &m.joint.name,
                    &m.joint,
                    format!(
                        "the robot has no moving joint of that name (its joints: {})",
                        robot.joint_names().join(", ")
                    ),
                ));
            }
        }
        let entry = |j: &str| map.joints.iter().find(|m| m.joint.name == j);
        if let Some(j) = robot.joints.iter().find(|j| entry(&j.name).is_none()) {
            return Err(AttachError::Unmapped {
                path: path.clone(),
                line: map.line,
                joint: j.name.clone(),
                joints: robot.joint_names().join(", "),
            });
        }
        // Names against the model, and which speeds need a unit pair.
        let g = first.model.graph();
        for j in &robot.joints {
            let m = entry(&j.name).expect("checked");
            let name = &j.name;
            let bond = |l: &Located, what: &str| -> Result<BondId, AttachError> {
                g.bond_id(&l.name).ok_or_else(|| {
                    at(
                        name,
                        l,
                        format!("{what} `{}` is not a bond of the model", l.name),
                    )
                })
            };
            let speed = bond(&m.speed, "speed")?;
            let angle = g
                .displacements()
                .iter()
                .position(|d| d.name == m.angle.name)
                .ok_or_else(|| {
                    at(
                        name,
                        &m.angle,
                        format!(
                            "angle `{}` is not a displacement of the model",
                            m.angle.name
                        ),
                    )
                })?;
            let d_bond = g.displacements()[angle].bond;
            if !same_flow(g, d_bond, speed) {
                return Err(at(
                    name,
                    &m.angle,
                    format!(
                        "angle `{}` integrates the flow of bond `{}`, which is not the joint's speed (bond `{}` or its 1-junction)",
                        m.angle.name,
                        g.bonds()[d_bond.index()].name,
                        m.speed.name
                    ),
                ));
            }
            let want = if j.kind == JointKind::Prismatic {
                Domain::Translational
            } else {
                Domain::Rotational
            };
            if let Some(d) = first.domains.get(speed.index()).copied().flatten()
                && d != want
            {
                return Err(at(
                    name,
                    &m.speed,
                    format!(
                        "speed bond `{}` is in the {} domain, but the joint is {:?}: its speed is {}",
                        m.speed.name,
                        domain_name(d),
                        j.kind,
                        domain_name(want)
                    ),
                ));
            }
            let input = g.input_id(&m.command.name).ok_or_else(|| {
                at(
                    name,
                    &m.command,
                    format!(
                        "command `{}` is not an input of the model (its inputs: {})",
                        m.command.name,
                        if g.inputs().is_empty() {
                            "none".to_owned()
                        } else {
                            g.inputs().join(", ")
                        }
                    ),
                )
            })?;
            let drives_a_source = g.elements().iter().any(|e| {
                matches!(&e.kind, Kind::Se(crate::bondgraph::Source::Input(i))
                    | Kind::Sf(crate::bondgraph::Source::Input(i)) if *i == input)
            });
            if !drives_a_source {
                return Err(at(
                    name,
                    &m.command,
                    format!(
                        "command `{}` drives no source of the model: the joint's command would do nothing",
                        m.command.name
                    ),
                ));
            }
            match (&j.drive, &m.current) {
                (Some(_), None) => {
                    return Err(at(
                        name,
                        &m.joint,
                        "the joint has a drive: give `current`, the bond whose flow is its motor current".into(),
                    ));
                }
                (None, Some(c)) => {
                    return Err(at(
                        name,
                        c,
                        "the joint has no drive (a torque command): it takes no `current`".into(),
                    ));
                }
                (Some(_), Some(c)) => {
                    let b = bond(c, "current")?;
                    if storage_on(&first.model, b).is_none() {
                        return Err(at(
                            name,
                            c,
                            format!(
                                "no inductance in integral causality on the junction of bond `{}`: the harness reads the current from the winding's flux linkage",
                                c.name
                            ),
                        ));
                    }
                }
                (None, None) => {}
            }
        }
        // Compile again where gravity is bound.
        let model_file = match &gravity_binding {
            None => first,
            Some(b) => {
                let mut all = overrides.to_vec();
                all.retain(|(n, _)| *n != b.parameter);
                all.push((b.parameter.as_str(), b.bound));
                file::parse_with(&source.text, &path, &Options { overrides: &all })?
            }
        };
        let model = &model_file.model;
        let g = model.graph();
        let speeds: Vec<BondId> = robot
            .joints
            .iter()
            .map(|j| {
                let m = entry(&j.name).expect("checked");
                g.bond_id(&m.speed.name).expect("checked")
            })
            .collect();
        let angle_states: Vec<usize> = robot
            .joints
            .iter()
            .map(|j| {
                let m = entry(&j.name).expect("checked");
                model
                    .state_index(&m.angle.name)
                    .expect("a displacement is a state")
            })
            .collect();
        let mut start_state = model_file.initial.clone();
        for (k, &a) in angle_states.iter().enumerate() {
            start_state[a] = start.get(k).copied().unwrap_or(0.0);
        }
        let maps =
            flow_maps(model, &speeds, &start_state, &angle_states).map_err(|(k, message)| {
                let j = &robot.joints[k];
                at(&j.name, &entry(&j.name).expect("checked").speed, message)
            })?;
        if let Some(k) = dependent(&maps, model.n_states()) {
            let j = &robot.joints[k];
            return Err(at(
                &j.name,
                &entry(&j.name).expect("checked").speed,
                "its speed is a combination of the other joints' speeds in the model: the model has fewer independent storage elements than the robot has joints".into(),
            ));
        }
        let mut ports = Vec::with_capacity(robot.joints.len());
        let mut choices = Vec::with_capacity(robot.joints.len());
        for (k, j) in robot.joints.iter().enumerate() {
            let m = entry(&j.name).expect("checked");
            let angle_state = model
                .state_index(&m.angle.name)
                .expect("a displacement is a state");
            let (current_state, inductance, current_carrier) = match &m.current {
                Some(c) => {
                    let b = g.bond_id(&c.name).expect("checked");
                    let (s, f, name) = storage_on(model, b).expect("checked");
                    (Some(s), 1.0 / f, Some(name))
                }
                None => (None, 1.0, None),
            };
            let command = g.input_id(&m.command.name).expect("checked");
            let speed_text = maps[k]
                .iter()
                .map(|&(s, c)| format!("{c:e} p(`{}`)", model.states()[s].name))
                .collect::<Vec<_>>()
                .join(" + ");
            choices.push(format!(
                "joint `{}`: angle `{}`, speed = {speed_text}{}, command `{}`",
                j.name,
                m.angle.name,
                current_carrier.map_or(String::new(), |c| format!(
                    ", current from the flux linkage of `{c}` (i = p / {inductance:e})"
                )),
                m.command.name
            ));
            ports.push(JointPorts {
                command,
                angle_state,
                speed: maps[k].clone(),
                current_state,
                inductance,
                effort_bond: speeds[k],
            });
        }
        let mut rest = model_file.initial.clone();
        for (k, s) in model.states().iter().enumerate() {
            if s.kind == StateKind::Momentum {
                rest[k] = 0.0;
            }
        }
        Ok(UserModel {
            file: model_file,
            ports,
            rest,
            choices,
            gravity: gravity_binding,
        })
    }

    /// What went out of its domain where a run stopped at time `t` after
    /// states `x1` (the last finite one, at `t - dt`) and `x2` (one step
    /// before it), under `inputs`: each of the model's expressions checked
    /// ([`crate::bondgraph::expr::Expr::eval_checked`]) at `x1` and along
    /// the last step's motion carried on by up to one and a half steps; the
    /// first that fails named with its element, what failed and about when.
    pub fn explain_nonfinite(
        &self,
        t: f64,
        dt: f64,
        x1: &[f64],
        x2: &[f64],
        inputs: &[f64],
    ) -> Option<String> {
        use crate::bondgraph::expr::Symbol;
        let model = &self.file.model;
        let n = model.n_states();
        let g = model.graph();
        let disp_state: Vec<Option<usize>> = g
            .displacements()
            .iter()
            .map(|d| model.state_index(&d.name))
            .collect();
        let mut ws = model.workspace();
        let mut dx = vec![0.0; n];
        for theta in [0.0, 0.25, 0.5, 0.75, 1.0, 1.5] {
            let x: Vec<f64> = (0..n).map(|k| x1[k] + theta * (x1[k] - x2[k])).collect();
            if x.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let tt = t - dt + theta * dt;
            let signals = model.evaluate(&mut ws, tt, &x, inputs, &mut dx).is_ok();
            let found = self.file.domain_error(&|s| match s {
                Symbol::Parameter(k) => self.file.parameter_values[k],
                Symbol::Time => tt,
                Symbol::Displacement(d) => disp_state[d].map_or(f64::NAN, |k| x[k]),
                Symbol::Flow(b) if signals => ws.flow(crate::bondgraph::BondId(b as u32)),
                Symbol::Effort(b) if signals => ws.effort(crate::bondgraph::BondId(b as u32)),
                _ => f64::NAN,
            });
            if let Some((what, d)) = found {
                return Some(format!(
                    "{what} in {}: {d}, at about t = {tt:.6} s",
                    self.file.path.display()
                ));
            }
        }
        None
    }

    /// The model at rest at joint coordinates `q`.
    pub fn rest_state(&self, q: &[f64]) -> Vec<f64> {
        let mut x = self.rest.clone();
        for (p, v) in self.ports.iter().zip(q) {
            x[p.angle_state] = *v;
        }
        x
    }

    /// What a user reads about the attachment: the choices per joint, the
    /// unit pairs added and how gravity was bound.
    pub fn describe(&self) -> String {
        let mut s = String::new();
        for c in &self.choices {
            s.push_str(c);
            s.push('\n');
        }
        match &self.gravity {
            Some(g) if g.file_value != g.bound => s.push_str(&format!(
                "gravity: the model's `{}` = {} m/s^2 is set to the scenario's {} m/s^2\n",
                g.parameter, g.file_value, g.bound
            )),
            Some(g) => s.push_str(&format!(
                "gravity: the model's `{}` = {} m/s^2, the scenario's\n",
                g.parameter, g.bound
            )),
            None => s.push_str(
                "gravity: [robot] names no gravity parameter: the model keeps whatever gravity it wrote\n",
            ),
        }
        s
    }
}

fn domain_name(d: Domain) -> &'static str {
    Domain::ALL
        .iter()
        .find(|(_, x)| *x == d)
        .map_or("?", |(n, _)| n)
}

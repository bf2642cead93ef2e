//! Which term departs. Along MuJoCo's closed-loop run of a motion, the
//! torque (force) on each link that the bond graph needs to follow MuJoCo's
//! motion exactly is compared with MuJoCo's own, split into parts:
//!
//! - **inertial**, `M(q) qdd`: `tau(q, 0, qdd) - tau(q, 0, 0)`;
//! - **velocity-product** (Coriolis and centrifugal), even in `qd`:
//!   the even part of `tau(q, qd, 0) - tau(q, 0, 0)`;
//! - **dissipative** (friction), odd in `qd`: its odd part;
//! - **static** (gravity, and springs where a model has them):
//!   `tau(q, 0, 0)`.
//!
//! MuJoCo's parts come from its mass matrix (armature removed: the rotor
//! is the drive's, as the bond graph's link torque excludes it), its bias
//! forces at `qd` and at rest, and its passive forces. The bond graph's
//! `tau(q, qd, qdd)` is its inverse dynamics: the state is set to the pose
//! and the speeds (the speed states solved from the joint speeds), each
//! joint's torque knob (its command torque, or with a drive its winding
//! current, whose effect on the link is immediate) is solved so the graph's
//! accelerations are `qdd`, and the link torque is read from the speed
//! bond's effort. Affine in the knobs, so `n + 1` evaluations give it
//! exactly; `4 (n + 2)` evaluations per sample in all.
//!
//! Each part of each joint gets its largest departure, where and when, and
//! a verdict ("agrees", "12.3 % low", "missing", "present in the bond graph
//! only"); the part with the largest departure relative to its joint's
//! torques is named. Beside it, MuJoCo's energies over the motion (work of
//! the actuators, change of kinetic and potential energy, dissipated) and
//! the bond graph's ledger over its own closed-loop run of the motion.

use serde::Serialize;

use super::bondgraph_engine::{JointPorts, Scheme, combine};
use super::engine::{self, EngineError};
use super::scenario::{CaseEnergy, Scenario};
use super::verify::VerifyError;
use crate::bondgraph::Model;
use crate::mujoco::Data;
use crate::run::RunContext;

/// The parts of a joint torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Part {
    /// `M(q) qdd`.
    Inertial,
    /// Coriolis and centrifugal: even in the speeds.
    VelocityProduct,
    /// Gravity (and springs): at rest.
    Static,
    /// Friction: odd in the speeds.
    Dissipative,
}

impl Part {
    /// Every part, in the order reported.
    pub const ALL: [Part; 4] = [
        Part::Inertial,
        Part::VelocityProduct,
        Part::Static,
        Part::Dissipative,
    ];

    /// The part's name in sentences.
    pub fn name(self) -> &'static str {
        match self {
            Part::Inertial => "inertial",
            Part::VelocityProduct => "velocity-product",
            Part::Static => "gravity",
            Part::Dissipative => "dissipative",
        }
    }
}

/// One part of one joint over the motion.
#[derive(Debug, Clone, Serialize)]
pub struct PartReport {
    /// The part.
    pub part: Part,
    /// Largest |MuJoCo's part|, N m or N.
    pub mujoco_max: f64,
    /// Largest |the bond graph's part|.
    pub model_max: f64,
    /// Largest |bond graph - MuJoCo|.
    pub max_diff: f64,
    /// `max_diff` relative to the joint's largest total torque.
    pub relative: f64,
    /// Least-squares scale of the bond graph's part on MuJoCo's (1: the
    /// same size; `None` where MuJoCo's part is zero).
    pub ratio: Option<f64>,
    /// When the largest departure is, s.
    pub t_worst: f64,
    /// The pose there, rad or m.
    pub q_worst: Vec<f64>,
    /// In words: "agrees", "12.3 % low", "missing", ...
    pub verdict: String,
}

/// One joint's parts.
#[derive(Debug, Clone, Serialize)]
pub struct JointDiagnosis {
    /// The joint.
    pub joint: String,
    /// Largest |MuJoCo's total torque| over the motion, the scale.
    pub scale: f64,
    /// Per part, in [`Part::ALL`]'s order.
    pub parts: Vec<PartReport>,
}

/// MuJoCo's energies over its closed-loop run of the motion, J.
#[derive(Debug, Clone, Serialize)]
pub struct MujocoEnergy {
    /// Work of the actuators on the links and the rotors: a held torque's
    /// `tau (q_(k+1) - q_k)` summed exactly over the steps; a drive's motor
    /// torque (the link torque plus the armature's `a qdd`) times the speed
    /// by the trapezoid rule.
    pub actuator_work: f64,
    /// Change of kinetic energy, armature included (MuJoCo's own).
    pub kinetic_change: f64,
    /// Change of potential energy (MuJoCo's own).
    pub potential_change: f64,
    /// Energy dissipated by joint damping (the trapezoid rule over steps).
    pub dissipated: f64,
    /// `actuator - kinetic - potential - dissipated`: the error of the
    /// integrals over the steps.
    pub residual: f64,
}

/// The diagnosis of a bond graph against MuJoCo along one motion.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// The motion.
    pub motion: String,
    /// Samples compared.
    pub samples: usize,
    /// Per joint.
    pub joints: Vec<JointDiagnosis>,
    /// The joint and part with the largest relative departure, where one
    /// departs beyond round-off.
    pub worst: Option<(String, Part)>,
    /// One sentence per joint that departs.
    pub summary: Vec<String>,
    /// MuJoCo's energies.
    pub mujoco_energy: MujocoEnergy,
    /// The bond graph's ledger over its own closed-loop run of the motion.
    pub bondgraph_energy: CaseEnergy,
}

/// A departure relative to the joint's torques below this is round-off.
pub const AGREE: f64 = 1e-9;

/// The bond graph's inverse dynamics: link torques for `(q, qd, qdd)`.
pub(crate) struct Inverse<'a> {
    model: &'a Model,
    ports: &'a [JointPorts],
    rest: Vec<f64>,
    /// The momentum states that carry the joint speeds.
    momenta: Vec<usize>,
    /// Joint speeds from those momenta, inverted: momenta = inv * qd.
    from_speeds: nalgebra::DMatrix<f64>,
    ws: crate::bondgraph::Workspace,
    dx: Vec<f64>,
    u: Vec<f64>,
}

impl<'a> Inverse<'a> {
    pub(crate) fn new(
        model: &'a Model,
        ports: &'a [JointPorts],
        rest: Vec<f64>,
    ) -> Result<Self, String> {
        let mut momenta: Vec<usize> = Vec::new();
        for p in ports {
            for &(k, _) in &p.speed {
                if !momenta.contains(&k) {
                    momenta.push(k);
                }
            }
        }
        let n = ports.len();
        if momenta.len() != n {
            return Err(format!(
                "{} momentum states carry the speeds of {n} joints: the bond graph's inverse dynamics is not set by the joint motion alone",
                momenta.len()
            ));
        }
        let c = nalgebra::DMatrix::from_fn(n, n, |j, m| {
            ports[j]
                .speed
                .iter()
                .find(|t| t.0 == momenta[m])
                .map_or(0.0, |t| t.1)
        });
        let from_speeds = c
            .try_inverse()
            .ok_or("the joint speeds do not determine the speed states")?;
        Ok(Inverse {
            model,
            ports,
            rest,
            momenta,
            from_speeds,
            ws: model.workspace(),
            dx: vec![0.0; model.n_states()],
            u: vec![0.0; model.n_inputs()],
        })
    }

    /// Evaluates at `(q, qd)` with knobs `k` (torques, or currents with a
    /// drive): the joint accelerations, and the link torques into `tau`.
    fn accel(
        &mut self,
        q: &[f64],
        qd: &[f64],
        k: &[f64],
        tau: &mut [f64],
    ) -> Result<Vec<f64>, EngineError> {
        let mut x = self.rest.clone();
        let p = &self.from_speeds * nalgebra::DVector::from_column_slice(qd);
        for (m, &s) in self.momenta.iter().enumerate() {
            x[s] = p[m];
        }
        self.u.iter_mut().for_each(|v| *v = 0.0);
        for (j, port) in self.ports.iter().enumerate() {
            x[port.angle_state] = q[j];
            match port.current_state {
                Some(s) => x[s] = k[j] * port.inductance,
                None => self.u[port.command.index()] = k[j],
            }
        }
        self.model
            .evaluate(&mut self.ws, 0.0, &x, &self.u, &mut self.dx)?;
        for (j, port) in self.ports.iter().enumerate() {
            tau[j] = self.ws.effort(port.effort_bond);
        }
        Ok(self
            .ports
            .iter()
            .map(|p| combine(&p.speed, &self.dx))
            .collect())
    }

    /// The link torques that give accelerations `qdd` at `(q, qd)`.
    pub(crate) fn tau(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<Vec<f64>, EngineError> {
        let n = self.ports.len();
        let mut tau = vec![0.0; n];
        let zero = vec![0.0; n];
        let a0 = self.accel(q, qd, &zero, &mut tau)?;
        let mut b = nalgebra::DMatrix::zeros(n, n);
        for j in 0..n {
            let mut k = zero.clone();
            k[j] = 1.0;
            let a = self.accel(q, qd, &k, &mut tau)?;
            for i in 0..n {
                b[(i, j)] = a[i] - a0[i];
            }
        }
        let rhs = nalgebra::DVector::from_fn(n, |i, _| qdd[i] - a0[i]);
        let k = b
            .lu()
            .solve(&rhs)
            .ok_or(crate::bondgraph::compile::SingularSystem { t: 0.0 })?;
        self.accel(q, qd, k.as_slice(), &mut tau)?;
        Ok(tau)
    }
}

/// Why a diagnosis cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    /// A run or an evaluation failed.
    #[error(transparent)]
    Verify(#[from] VerifyError),
    /// The bond graph's inverse dynamics is not defined by the joints.
    #[error("the diagnosis needs the bond graph's inverse dynamics: {0}")]
    Inverse(String),
    /// The robot has what the diagnosis does not handle.
    #[error("{0}")]
    Unsupported(String),
}

impl From<EngineError> for DiagnoseError {
    fn from(e: EngineError) -> Self {
        DiagnoseError::Verify(e.into())
    }
}

/// Diagnoses the scenario's bond graph (the user's model where there is
/// one) against MuJoCo along `motion`, every `every` steps.
pub fn diagnose(
    scenario: &Scenario,
    motion: &str,
    every: usize,
    ctx: &RunContext,
) -> Result<Diagnosis, DiagnoseError> {
    let trajectory = scenario
        .motion(motion)
        .ok_or_else(|| VerifyError::NoMotion {
            scenario: scenario.name().to_owned(),
            motion: motion.to_owned(),
        })?;
    let robot = scenario.trusted();
    if let Some(f) = robot.followers.first() {
        return Err(DiagnoseError::Unsupported(format!(
            "diagnose does not split the terms of a robot with mimic joints yet (joint `{}` mimics `{}`); verify and inverse take it",
            f.joint.name, robot.joints[f.leader].name
        )));
    }
    // Every step, for MuJoCo's energy integrals; the parts every `every`.
    let run = engine::run(
        &mut scenario.mujoco_engine()?,
        trajectory,
        scenario.controller(),
        1,
        ctx,
    )?;
    // The bond graph side: its model, ports and rest state.
    let graph_ports;
    let (model, ports, rest): (&Model, &[JointPorts], Vec<f64>) = match scenario.user_model() {
        Some(u) => (&u.file.model, &u.ports, u.rest.clone()),
        None => {
            let g = scenario.bond_graph();
            graph_ports = super::bondgraph_engine::robot_ports(g);
            (&g.model, &graph_ports, vec![0.0; g.model.n_states()])
        }
    };
    let mut inv = Inverse::new(model, ports, rest).map_err(DiagnoseError::Inverse)?;
    let robot = scenario.trusted();
    let n = robot.joints.len();
    let mj = scenario.mujoco_model();
    let mut data = Data::new(mj);
    let ids: Vec<usize> = robot
        .joints
        .iter()
        .map(|j| mj.joint_id(&j.name))
        .collect::<Result<_, _>>()
        .map_err(EngineError::from)?;
    let nv = mj.nv();
    // series[joint][part] over samples: (mujoco, model).
    let mut series: Vec<Vec<Vec<(f64, f64)>>> = vec![vec![Vec::new(); 4]; n];
    let mut totals = vec![0.0f64; n];
    let (mut work, mut dissipated) = (0.0, 0.0);
    let mut energies: Vec<[f64; 2]> = Vec::with_capacity(2);
    let drive: Vec<bool> = robot.joints.iter().map(|j| j.drive.is_some()).collect();
    let mut last: Option<&super::engine::Sample> = None;
    let zero = vec![0.0; n];
    // The dissipative forces at the last sample, for the trapezoid.
    let mut last_diss: Vec<f64> = Vec::new();
    let mut compared: Vec<&super::engine::Sample> = Vec::new();
    for (idx, s) in run.iter().enumerate() {
        // MuJoCo's parts.
        let set = |data: &mut Data<'_>, qd: &[f64]| {
            for (k, &j) in ids.iter().enumerate() {
                data.qpos_mut()[mj.joint_qpos_adr(j)] = s.q[k];
                data.qvel_mut()[mj.joint_dof_adr(j)] = qd[k];
            }
        };
        set(&mut data, &zero);
        data.forward().map_err(EngineError::from)?;
        let dof = |k: usize| mj.joint_dof_adr(ids[k]);
        let g_mj: Vec<f64> = (0..n).map(|k| data.qfrc_bias()[dof(k)]).collect();
        let full = data.full_mass_matrix();
        let inertial_mj: Vec<f64> = (0..n)
            .map(|k| {
                let r = dof(k);
                (0..n)
                    .map(|c| full[r * nv + dof(c)] * s.qdd[c])
                    .sum::<f64>()
                    - mj.dof_armature()[r] * s.qdd[k]
            })
            .collect();
        set(&mut data, &s.qd);
        data.forward().map_err(EngineError::from)?;
        let vel_mj: Vec<f64> = (0..n).map(|k| data.qfrc_bias()[dof(k)] - g_mj[k]).collect();
        let diss_mj: Vec<f64> = (0..n).map(|k| -data.qfrc_passive()[dof(k)]).collect();
        // MuJoCo's energies over every step.
        if let Some(p) = last {
            let h = s.t - p.t;
            for k in 0..n {
                dissipated += 0.5 * h * (last_diss[k] * p.qd[k] + diss_mj[k] * s.qd[k]);
                work += if drive[k] {
                    let a = mj.dof_armature()[dof(k)];
                    0.5 * h
                        * ((p.tau[k] + a * p.qdd[k]) * p.qd[k]
                            + (s.tau[k] + a * s.qdd[k]) * s.qd[k])
                } else {
                    p.tau[k] * (s.q[k] - p.q[k])
                };
            }
        }
        last = Some(s);
        if energies.is_empty() || idx + 1 == run.len() {
            energies.push(data.energy());
        }
        if idx % every != 0 && idx + 1 != run.len() {
            last_diss = diss_mj;
            continue;
        }
        compared.push(s);
        // The bond graph's parts.
        let st = inv.tau(&s.q, &zero, &zero)?;
        let inertial = inv.tau(&s.q, &zero, &s.qdd)?;
        let plus = inv.tau(&s.q, &s.qd, &zero)?;
        let minus_qd: Vec<f64> = s.qd.iter().map(|v| -v).collect();
        let minus = inv.tau(&s.q, &minus_qd, &zero)?;
        for k in 0..n {
            let vp = plus[k] - st[k];
            let vm = minus[k] - st[k];
            let parts = [
                (inertial_mj[k], inertial[k] - st[k]),
                (vel_mj[k], 0.5 * (vp + vm)),
                (g_mj[k], st[k]),
                (diss_mj[k], 0.5 * (vp - vm)),
            ];
            let total: f64 = parts.iter().map(|p| p.0).sum();
            totals[k] = totals[k].max(total.abs());
            for (p, v) in parts.iter().enumerate() {
                series[k][p].push(*v);
            }
        }
        last_diss = diss_mj;
    }
    let (first, end) = (energies[0], energies[energies.len() - 1]);
    let (potential_change, kinetic_change) = (end[0] - first[0], end[1] - first[1]);
    let mujoco_energy = MujocoEnergy {
        actuator_work: work,
        kinetic_change,
        potential_change,
        dissipated,
        residual: work - kinetic_change - potential_change - dissipated,
    };
    // The bond graph's ledger over its own run.
    let mut bg = scenario.bondgraph_engine(Scheme::Fixed(scenario.options().integrator))?;
    engine::run(&mut bg, trajectory, scenario.controller(), usize::MAX, ctx)?;
    let bondgraph_energy = scenario.summarize(&bg.ledger()?);
    let joints: Vec<JointDiagnosis> = (0..n)
        .map(|k| {
            let scale = totals[k].max(f64::MIN_POSITIVE);
            JointDiagnosis {
                joint: robot.joints[k].name.clone(),
                scale: totals[k],
                parts: Part::ALL
                    .iter()
                    .enumerate()
                    .map(|(p, &part)| part_report(part, &series[k][p], &compared, scale))
                    .collect(),
            }
        })
        .collect();
    let mut worst: Option<(String, Part, f64)> = None;
    let mut summary = Vec::new();
    for j in &joints {
        let departing: Vec<&PartReport> = j.parts.iter().filter(|p| p.relative > AGREE).collect();
        if departing.is_empty() {
            continue;
        }
        let mut sorted = departing.clone();
        sorted.sort_by(|a, b| b.relative.total_cmp(&a.relative));
        let phrases: Vec<String> = sorted
            .iter()
            .map(|p| {
                let at = p
                    .q_worst
                    .iter()
                    .map(|v| format!("{v:.3}"))
                    .collect::<Vec<_>>()
                    .join(", ");
                format!(
                    "{} part {} (worst at t = {:.3} s, q = [{at}]: {:.3e} of the joint's largest torque)",
                    p.part.name(),
                    p.verdict,
                    p.t_worst,
                    p.relative
                )
            })
            .collect();
        summary.push(format!("joint {}: {}", j.joint, phrases.join("; ")));
        let top = sorted[0];
        if worst.as_ref().is_none_or(|w| top.relative > w.2) {
            worst = Some((j.joint.clone(), top.part, top.relative));
        }
    }
    Ok(Diagnosis {
        motion: motion.to_owned(),
        samples: compared.len(),
        joints,
        worst: worst.map(|w| (w.0, w.1)),
        summary,
        mujoco_energy,
        bondgraph_energy,
    })
}

/// One part's comparison over the samples: `pairs[s] = (MuJoCo, bond
/// graph)`, judged against the joint's largest torque `scale`.
fn part_report(
    part: Part,
    pairs: &[(f64, f64)],
    run: &[&super::engine::Sample],
    scale: f64,
) -> PartReport {
    let mujoco_max = pairs.iter().fold(0.0f64, |m, p| m.max(p.0.abs()));
    let model_max = pairs.iter().fold(0.0f64, |m, p| m.max(p.1.abs()));
    let (mut max_diff, mut at) = (0.0f64, 0);
    for (s, p) in pairs.iter().enumerate() {
        let d = (p.1 - p.0).abs();
        if d > max_diff {
            (max_diff, at) = (d, s);
        }
    }
    let mm: f64 = pairs.iter().map(|p| p.0 * p.0).sum();
    let ratio = (mm > 0.0).then(|| pairs.iter().map(|p| p.0 * p.1).sum::<f64>() / mm);
    let relative = max_diff / scale;
    let verdict = if relative <= AGREE {
        "agrees".to_owned()
    } else if mujoco_max <= AGREE * scale {
        format!("present in the bond graph only (up to {model_max:.3e})")
    } else if model_max <= 1e-3 * mujoco_max {
        "missing".to_owned()
    } else {
        match ratio {
            Some(r) if r < 0.0 => format!("opposite in sign (scale {r:.3})"),
            Some(r) if (r - 1.0).abs() >= 1e-4 => format!(
                "{:.2} % {}",
                100.0 * (r - 1.0).abs(),
                if r < 1.0 { "low" } else { "high" }
            ),
            _ => format!(
                "of the right size but another shape (departs by up to {max_diff:.3e}, {:.2} % of the part)",
                100.0 * max_diff / mujoco_max
            ),
        }
    };
    PartReport {
        part,
        mujoco_max,
        model_max,
        max_diff,
        relative,
        ratio,
        t_worst: run.get(at).map_or(0.0, |s| s.t),
        q_worst: run.get(at).map_or_else(Vec::new, |s| s.q.clone()),
        verdict,
    }
}

impl Diagnosis {
    /// The diagnosis as a table and sentences.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = format!(
            "diagnosis along motion `{}` ({} samples): link torques the bond graph needs to follow MuJoCo's motion, against MuJoCo's\n",
            self.motion, self.samples
        );
        let _ = writeln!(
            s,
            "{:<20} {:<18} {:>12} {:>12} {:>12}  verdict",
            "joint", "part", "MuJoCo max", "model max", "max |diff|"
        );
        for j in &self.joints {
            for p in &j.parts {
                let _ = writeln!(
                    s,
                    "{:<20} {:<18} {:>12.4e} {:>12.4e} {:>12.4e}  {}",
                    j.joint,
                    p.part.name(),
                    p.mujoco_max,
                    p.model_max,
                    p.max_diff,
                    p.verdict
                );
            }
        }
        if self.summary.is_empty() {
            let _ = writeln!(
                s,
                "every part of every joint agrees to {AGREE:e} of its torques"
            );
        }
        for line in &self.summary {
            let _ = writeln!(s, "{line}");
        }
        let e = &self.mujoco_energy;
        let _ = writeln!(
            s,
            "MuJoCo's energy over the motion (J): actuators' work {:.6e}, kinetic change {:.6e}, potential change {:.6e}, dissipated {:.6e} (residual {:.3e})",
            e.actuator_work, e.kinetic_change, e.potential_change, e.dissipated, e.residual
        );
        if let CaseEnergy::Model(m) = &self.bondgraph_energy {
            let total = |v: &[(String, f64)]| v.iter().map(|x| x.1).sum::<f64>();
            let _ = writeln!(
                s,
                "the bond graph's ledger over its own run (J): supplied {:.6e}, dissipated {:.6e}, stored change {:.6e} (residual {:.3e})",
                total(&m.supplied),
                total(&m.dissipated),
                total(&m.stored_change),
                m.residual
            );
            for (n, v) in m
                .supplied
                .iter()
                .chain(&m.dissipated)
                .chain(&m.stored_change)
            {
                let _ = writeln!(s, "  {n:<28} {v:>14.6e}");
            }
        }
        s
    }
}

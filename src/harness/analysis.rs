//! Convergence of MuJoCo's integrator against the bond graph's reference
//! solution, and inverse dynamics along a trajectory from both engines.

use serde::Serialize;

use super::bondgraph_engine::{BondGraphEngine, Scheme};
use super::controller::VoltageController;
use super::engine::{self, Drive, EngineError, Sample};
use super::mujoco_engine::MujocoEngine;
use super::trajectory::{Motion, Trajectory};
use super::verify::VerifyError;
use crate::arm::bondgraph::ArmGraph;
use crate::arm::params::{ArmParams, LoadMode};
use crate::mujoco::{Data, Model};

/// One row of a convergence study.
#[derive(Debug, Clone, Serialize)]
pub struct ConvergenceRow {
    /// MuJoCo's time step, s.
    pub dt: f64,
    /// Largest |q_mujoco - q_reference| over the run, rad.
    pub error_q: f64,
    /// Largest |i_mujoco - i_reference| over the run, A.
    pub error_i: f64,
    /// log2 of the error ratio to the previous (twice larger) step, for q.
    pub order_q: Option<f64>,
    /// The same for i.
    pub order_i: Option<f64>,
}

fn max_diff(a: &[Sample], b: &[Sample], f: impl Fn(&Sample) -> [f64; 2]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| {
            let (fx, fy) = (f(x), f(y));
            [(fx[0] - fy[0]).abs(), (fx[1] - fy[1]).abs()]
        })
        .fold(0.0, f64::max)
}

/// MuJoCo at `base_dt / 2^k` (k = 0..levels) against the bond graph with its
/// adaptive solver at `rtol`, all driven open-loop by the same voltages: the
/// closed-loop voltages of a MuJoCo run at `base_dt`, held over each `base_dt`
/// interval, so every run solves the same continuous problem.
pub fn convergence(
    params: &ArmParams,
    mode: LoadMode,
    motion: Motion,
    base_dt: f64,
    levels: usize,
    rtol: f64,
) -> Result<Vec<ConvergenceRow>, VerifyError> {
    let trajectory = Trajectory::paper(params, motion);
    let controller = VoltageController::from_params(params);
    let steps = (trajectory.duration() / base_dt).round() as usize;
    let mut p = params.clone();
    p.simulation.timestep = base_dt;
    let model_for = |p: &ArmParams| -> Result<Model, VerifyError> {
        let xml = crate::arm::mjcf_for_mode(p, mode)?;
        Ok(Model::from_xml_str(&xml, "converge.xml").map_err(EngineError::from)?)
    };
    let model = model_for(&p)?;
    let closed = engine::run_drive(
        &mut MujocoEngine::new(&model)?,
        &Drive::Closed {
            trajectory: &trajectory,
            controller: &controller,
        },
        steps,
        1,
        |_| {},
    )?;
    let voltages: Vec<[f64; 2]> = closed.iter().map(|s| s.u).collect();
    let arm = ArmGraph::for_mode(params, mode)?;
    let mut reference_engine = BondGraphEngine::new(&arm, Scheme::Adaptive(rtol), base_dt)?;
    let reference = engine::run_drive(
        &mut reference_engine,
        &Drive::Open {
            start: trajectory.start(),
            voltages: &voltages,
        },
        steps,
        1,
        |_| {},
    )?;
    let mut rows: Vec<ConvergenceRow> = Vec::new();
    for level in 0..=levels {
        let factor = 1usize << level;
        p.simulation.timestep = base_dt / factor as f64;
        let model = model_for(&p)?;
        let fine: Vec<[f64; 2]> = (0..=steps * factor)
            .map(|m| voltages[(m / factor).min(steps)])
            .collect();
        let run = engine::run_drive(
            &mut MujocoEngine::new(&model)?,
            &Drive::Open {
                start: trajectory.start(),
                voltages: &fine,
            },
            steps * factor,
            factor,
            |_| {},
        )?;
        let error_q = max_diff(&run, &reference, |s| s.q);
        let error_i = max_diff(&run, &reference, |s| s.i);
        let (order_q, order_i) = match rows.last() {
            Some(prev) => (
                Some((prev.error_q / error_q).log2()),
                Some((prev.error_i / error_i).log2()),
            ),
            None => (None, None),
        };
        rows.push(ConvergenceRow {
            dt: p.simulation.timestep,
            error_q,
            error_i,
            order_q,
            order_i,
        });
    }
    Ok(rows)
}

/// One row of the inverse-dynamics comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InverseRow {
    /// Time, s.
    pub t: f64,
    /// Angles, rad.
    pub q: [f64; 2],
    /// Speeds, rad/s.
    pub qd: [f64; 2],
    /// Accelerations, rad/s^2.
    pub qdd: [f64; 2],
    /// Link torques from the bond graph (rotor inertia excluded), N m.
    pub tau_bondgraph: [f64; 2],
    /// Link torques from `mj_inverse` (armature term removed), N m.
    pub tau_mujoco: [f64; 2],
}

/// The CSV header of [`inverse_dynamics`] rows.
pub const INVERSE_CSV_HEADER: &str =
    "t,q5,q6,qd5,qd6,qdd5,qdd6,tau5_bondgraph,tau6_bondgraph,tau5_mujoco,tau6_mujoco";

/// Along MuJoCo's closed-loop run of `motion`, the link torques that give the
/// recorded accelerations, from the bond graph and from `mj_inverse`, every
/// `every` steps.
pub fn inverse_dynamics(
    params: &ArmParams,
    mode: LoadMode,
    motion: Motion,
    every: usize,
) -> Result<Vec<InverseRow>, VerifyError> {
    let trajectory = Trajectory::paper(params, motion);
    let controller = VoltageController::from_params(params);
    let xml = crate::arm::mjcf_for_mode(params, mode)?;
    let model = Model::from_xml_str(&xml, "inverse.xml").map_err(EngineError::from)?;
    let run = engine::run(
        &mut MujocoEngine::new(&model)?,
        &trajectory,
        &controller,
        every,
        |_| {},
    )?;
    let arm = ArmGraph::for_mode(params, mode)?;
    let mut ws = arm.model.workspace();
    let mut data = Data::new(&model);
    let joints: Vec<usize> = ["joint5", "joint6"]
        .iter()
        .map(|n| model.joint_id(n))
        .collect::<Result<_, _>>()
        .map_err(EngineError::from)?;
    let mut rows = Vec::with_capacity(run.len());
    for s in &run {
        let tau_bg = arm
            .inverse_dynamics(&mut ws, &s.q, &s.qd, &s.qdd)
            .map_err(|e| EngineError::Invalid(e.to_string()))?;
        for (k, &j) in joints.iter().enumerate() {
            let (a, v) = (model.joint_qpos_adr(j), model.joint_dof_adr(j));
            data.qpos_mut()[a] = s.q[k];
            data.qvel_mut()[v] = s.qd[k];
            data.qacc_mut()[v] = s.qdd[k];
        }
        data.inverse().map_err(EngineError::from)?;
        let tau_mj: [f64; 2] = std::array::from_fn(|k| {
            let v = model.joint_dof_adr(joints[k]);
            data.qfrc_inverse()[v] - model.dof_armature()[v] * s.qdd[k]
        });
        rows.push(InverseRow {
            t: s.t,
            q: s.q,
            qd: s.qd,
            qdd: s.qdd,
            tau_bondgraph: [tau_bg[0], tau_bg[1]],
            tau_mujoco: tau_mj,
        });
    }
    Ok(rows)
}

/// The rows as CSV text.
pub fn inverse_csv(rows: &[InverseRow]) -> String {
    let mut s = String::from(INVERSE_CSV_HEADER);
    s.push('\n');
    for r in rows {
        let v = [
            r.t,
            r.q[0],
            r.q[1],
            r.qd[0],
            r.qd[1],
            r.qdd[0],
            r.qdd[1],
            r.tau_bondgraph[0],
            r.tau_bondgraph[1],
            r.tau_mujoco[0],
            r.tau_mujoco[1],
        ];
        for (k, x) in v.iter().enumerate() {
            if k > 0 {
                s.push(',');
            }
            engine::push_number(&mut s, *x);
        }
        s.push('\n');
    }
    s
}

/// Largest |tau_bondgraph - tau_mujoco| relative to the largest |tau_mujoco|.
pub fn inverse_max_relative(rows: &[InverseRow]) -> f64 {
    let scale = rows
        .iter()
        .flat_map(|r| r.tau_mujoco)
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(f64::MIN_POSITIVE);
    rows.iter()
        .flat_map(|r| {
            [
                (r.tau_bondgraph[0] - r.tau_mujoco[0]).abs(),
                (r.tau_bondgraph[1] - r.tau_mujoco[1]).abs(),
            ]
        })
        .fold(0.0, f64::max)
        / scale
}

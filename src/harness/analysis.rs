//! Convergence of MuJoCo's integrator against the bond graph's reference
//! solution, and inverse dynamics along a trajectory from both engines, for
//! any scenario.

use serde::Serialize;

use super::bondgraph_engine::Scheme;
use super::engine::{self, Drive, EngineError, Sample};
use super::scenario::Scenario;
use super::trajectory::Trajectory;
use super::verify::VerifyError;
use crate::mujoco::Data;
use crate::run::RunContext;
use crate::run::budget::Kind;

/// One row of a convergence study.
#[derive(Debug, Clone, Serialize)]
pub struct ConvergenceRow {
    /// MuJoCo's time step, s.
    pub dt: f64,
    /// Largest |q_mujoco - q_reference| over the run and the joints, rad or m.
    pub error_q: f64,
    /// Largest |i_mujoco - i_reference|, A (0 without drives).
    pub error_i: f64,
    /// log2 of the error ratio to the previous (twice larger) step, for q.
    pub order_q: Option<f64>,
    /// The same for i.
    pub order_i: Option<f64>,
}

fn max_diff(a: &[Sample], b: &[Sample], f: impl Fn(&Sample) -> &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| {
            f(x).iter()
                .zip(f(y))
                .map(|(p, q)| (p - q).abs())
                .collect::<Vec<_>>()
        })
        .fold(0.0, f64::max)
}

fn trajectory<'s>(scenario: &'s Scenario, motion: &str) -> Result<&'s Trajectory, VerifyError> {
    scenario
        .motion(motion)
        .ok_or_else(|| VerifyError::NoMotion {
            scenario: scenario.name().to_owned(),
            motion: motion.to_owned(),
        })
}

/// MuJoCo at `base_dt / 2^k` (k = 0..levels) against the bond graph with its
/// adaptive solver at `rtol`, all driven open-loop by the same commands: the
/// closed-loop commands of a MuJoCo run at `base_dt`, held over each `base_dt`
/// interval, so every run solves the same continuous problem. Each level
/// is the scenario at its step ([`Scenario::with_timestep`]: MuJoCo's model
/// compiled again, the bond graph shared).
pub fn convergence(
    scenario: &Scenario,
    motion: &str,
    base_dt: f64,
    levels: usize,
    rtol: f64,
    ctx: &RunContext,
) -> Result<Vec<ConvergenceRow>, VerifyError> {
    ctx.budget
        .check(Kind::ConvergenceLevels, levels as f64, || {
            format!(
                "{levels} halvings (MuJoCo at {}x the steps)",
                1u64 << levels.min(63)
            )
        })
        .map_err(EngineError::Budget)?;
    if !(rtol.is_finite() && rtol > 0.0 && rtol < 1.0) {
        return Err(VerifyError::OutOfRange {
            what: "the reference tolerance",
            value: rtol,
            range: "(0, 1)",
        });
    }
    let trajectory = trajectory(scenario, motion)?;
    let s = scenario.with_timestep(base_dt, ctx)?;
    let steps = s.steps(trajectory);
    let closed = engine::run_drive(
        &mut s.mujoco_engine()?,
        &Drive::Closed {
            trajectory,
            controller: s.controller(),
        },
        steps,
        1,
        ctx,
    )?;
    let commands: Vec<Vec<f64>> = closed.iter().map(|x| x.u.clone()).collect();
    let start = trajectory.start();
    let mut reference_engine = s.bondgraph_engine(Scheme::Adaptive(rtol))?;
    let reference = engine::run_drive(
        &mut reference_engine,
        &Drive::Open {
            start: &start,
            commands: &commands,
        },
        steps,
        1,
        ctx,
    )?;
    let mut rows: Vec<ConvergenceRow> = Vec::new();
    for level in 0..=levels {
        let factor = 1usize << level;
        let at = s.with_timestep(base_dt / factor as f64, ctx)?;
        let fine: Vec<Vec<f64>> = (0..=steps * factor)
            .map(|m| commands[(m / factor).min(steps)].clone())
            .collect();
        let run = engine::run_drive(
            &mut at.mujoco_engine()?,
            &Drive::Open {
                start: &start,
                commands: &fine,
            },
            steps * factor,
            factor,
            ctx,
        )?;
        let error_q = max_diff(&run, &reference, |x| &x.q);
        let error_i = max_diff(&run, &reference, |x| &x.i);
        let (order_q, order_i) = match rows.last() {
            Some(prev) => (
                Some((prev.error_q / error_q).log2()),
                Some((prev.error_i / error_i).log2()),
            ),
            None => (None, None),
        };
        rows.push(ConvergenceRow {
            dt: at.options().timestep,
            error_q,
            error_i,
            order_q,
            order_i,
        });
    }
    Ok(rows)
}

/// One row of the inverse-dynamics comparison, one entry per joint.
#[derive(Debug, Clone, PartialEq)]
pub struct InverseRow {
    /// Time, s.
    pub t: f64,
    /// Coordinates, rad or m.
    pub q: Vec<f64>,
    /// Speeds.
    pub qd: Vec<f64>,
    /// Accelerations.
    pub qdd: Vec<f64>,
    /// Link torques (forces) from the bond graph (rotor inertia excluded).
    pub tau_bondgraph: Vec<f64>,
    /// Link torques from `mj_inverse` (armature term removed).
    pub tau_mujoco: Vec<f64>,
}

/// The CSV header of inverse-dynamics rows: `t`, then for each joint
/// `q.<joint>`, `qd.<joint>`, `qdd.<joint>`, `tau_bondgraph.<joint>`,
/// `tau_mujoco.<joint>`.
/// Names are quoted where CSV needs it ([`crate::output::csv_record`]).
pub fn inverse_csv_header(joints: &[String]) -> String {
    let mut fields = vec!["t".to_owned()];
    for j in joints {
        for kind in ["q", "qd", "qdd", "tau_bondgraph", "tau_mujoco"] {
            fields.push(format!("{kind}.{j}"));
        }
    }
    crate::output::csv_record(&fields)
}

/// Along MuJoCo's closed-loop run of `motion`, the link torques that give the
/// recorded accelerations, from the bond graph and from `mj_inverse`, every
/// `every` steps.
pub fn inverse_dynamics(
    scenario: &Scenario,
    motion: &str,
    every: usize,
    ctx: &RunContext,
) -> Result<Vec<InverseRow>, VerifyError> {
    let trajectory = trajectory(scenario, motion)?;
    let run = engine::run(
        &mut scenario.mujoco_engine()?,
        trajectory,
        scenario.controller(),
        every,
        ctx,
    )?;
    let graph = scenario.bond_graph();
    let model = scenario.mujoco_model();
    let mut ws = graph.model.workspace();
    let mut data = Data::new(model);
    let joints: Vec<usize> = scenario
        .trusted()
        .joints
        .iter()
        .map(|j| model.joint_id(&j.name))
        .collect::<Result<_, _>>()
        .map_err(EngineError::from)?;
    // Mimic joints are joints of their own in MuJoCo: each is put where its
    // constraint holds it (coordinate, speed and acceleration from its
    // leader's), and the force mj_inverse finds on it acts on the leader
    // through the multiplier (the virtual work of `qdot_f = m qdot_l`).
    let followers: Vec<(usize, &crate::robot::Follower)> = scenario
        .trusted()
        .followers
        .iter()
        .map(|f| model.joint_id(&f.joint.name).map(|id| (id, f)))
        .collect::<Result<_, _>>()
        .map_err(EngineError::from)?;
    let mut rows = Vec::with_capacity(run.len());
    for s in &run {
        let tau_bg = graph
            .inverse_dynamics(&mut ws, &s.q, &s.qd, &s.qdd)
            .map_err(EngineError::from)?;
        for (k, &j) in joints.iter().enumerate() {
            let (a, v) = (model.joint_qpos_adr(j), model.joint_dof_adr(j));
            data.qpos_mut()[a] = s.q[k];
            data.qvel_mut()[v] = s.qd[k];
            data.qacc_mut()[v] = s.qdd[k];
        }
        for &(id, f) in &followers {
            let (a, v) = (model.joint_qpos_adr(id), model.joint_dof_adr(id));
            let l = f.leader;
            data.qpos_mut()[a] = f.coordinate(s.q[l]);
            data.qvel_mut()[v] = f.multiplier * s.qd[l];
            data.qacc_mut()[v] = f.multiplier * s.qdd[l];
        }
        data.inverse().map_err(EngineError::from)?;
        let mut tau_mj: Vec<f64> = joints
            .iter()
            .zip(&s.qdd)
            .map(|(&j, a)| {
                let v = model.joint_dof_adr(j);
                data.qfrc_inverse()[v] - model.dof_armature()[v] * a
            })
            .collect();
        for &(id, f) in &followers {
            tau_mj[f.leader] += f.multiplier * data.qfrc_inverse()[model.joint_dof_adr(id)];
        }
        rows.push(InverseRow {
            t: s.t,
            q: s.q.clone(),
            qd: s.qd.clone(),
            qdd: s.qdd.clone(),
            tau_bondgraph: tau_bg,
            tau_mujoco: tau_mj,
        });
    }
    Ok(rows)
}

/// The rows as CSV text, with the header of [`inverse_csv_header`].
pub fn inverse_csv(rows: &[InverseRow], joints: &[String]) -> String {
    let mut s = inverse_csv_header(joints);
    s.push('\n');
    for r in rows {
        engine::push_number(&mut s, r.t);
        for k in 0..joints.len() {
            for x in [
                r.q[k],
                r.qd[k],
                r.qdd[k],
                r.tau_bondgraph[k],
                r.tau_mujoco[k],
            ] {
                s.push(',');
                engine::push_number(&mut s, x);
            }
        }
        s.push('\n');
    }
    s
}

/// Largest |tau_bondgraph - tau_mujoco| relative to the largest |tau_mujoco|.
pub fn inverse_max_relative(rows: &[InverseRow]) -> f64 {
    let scale = rows
        .iter()
        .flat_map(|r| r.tau_mujoco.iter().copied())
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(f64::MIN_POSITIVE);
    rows.iter()
        .flat_map(|r| {
            r.tau_bondgraph
                .iter()
                .zip(&r.tau_mujoco)
                .map(|(a, b)| (a - b).abs())
                .collect::<Vec<_>>()
        })
        .fold(0.0, f64::max)
        / scale
}

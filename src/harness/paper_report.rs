//! `armbond paper`: Table 6 with our model's columns, the energy of one
//! cycle, the sensitivity of our numbers to the assumed values, and the
//! paper's Figure 6 drawn from our model.

use rayon::prelude::*;
use serde::Serialize;

use super::bondgraph_engine::{BondGraphEngine, Scheme};
use super::engine::{self, EngineError, Sample};
use super::mujoco_engine::MujocoEngine;
use super::trajectory::{Motion, Trajectory};
use super::verify::VerifyError;
use crate::arm::paper::{self, NE_RPM, TABLE6, relative_error, steady_window};
use crate::arm::params::{ArmParams, LoadMode};
use crate::robot::bondgraph::RobotEnergy;

/// A run of one motion in one mode on both engines.
pub struct Run {
    /// Load mode.
    pub mode: LoadMode,
    /// Motion.
    pub motion: Motion,
    /// Bond graph samples (every step).
    pub bondgraph: Vec<Sample>,
    /// MuJoCo samples (every step).
    pub mujoco: Vec<Sample>,
    /// The bond graph's ledger.
    pub energy: RobotEnergy,
}

/// Runs `motion` in `mode` on both engines (matched integration).
pub fn run(
    params: &ArmParams,
    mode: LoadMode,
    motion: Motion,
    with_mujoco: bool,
) -> Result<Run, VerifyError> {
    let traj = Trajectory::paper(params, motion);
    let scenario = crate::arm::scenario(params, params, mode)
        .map_err(|e| EngineError::Invalid(e.to_string()))?;
    let c = &scenario.controller;
    let arm = scenario.bond_graph()?;
    let mut bg = BondGraphEngine::new(
        &arm,
        Scheme::Fixed(params.simulation.integrator),
        params.simulation.timestep,
    )?;
    let bondgraph = engine::run(&mut bg, &traj, c, 1, |_| {})?;
    let energy = arm.summarize(&bg.ledger()?);
    let mujoco = if with_mujoco {
        let model = scenario.mujoco_model().map_err(EngineError::from)?;
        engine::run(
            &mut MujocoEngine::new(&model, &scenario.trusted)?,
            &traj,
            c,
            1,
            |_| {},
        )?
    } else {
        Vec::new()
    };
    Ok(Run {
        mode,
        motion,
        bondgraph,
        mujoco,
        energy,
    })
}

/// Mean of `f` over the samples inside `window` (inclusive), s.
pub fn mean_in(s: &[Sample], window: (f64, f64), f: impl Fn(&Sample) -> f64) -> f64 {
    let v: Vec<f64> = s
        .iter()
        .filter(|x| x.t >= window.0 && x.t <= window.1)
        .map(f)
        .collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// One row of Table 6 with our columns.
#[derive(Debug, Clone, Serialize)]
pub struct Table6Row {
    /// Load mode.
    pub mode: String,
    /// "V" or "VI".
    pub joint: String,
    /// Mean gearbox output torque on the link over the steady window, bond graph, N m.
    pub torque_bondgraph: f64,
    /// The same from MuJoCo, N m.
    pub torque_mujoco: f64,
    /// Largest torque over the steady window, bond graph, N m.
    pub torque_peak: f64,
    /// Mean motor output power (tau * qd) over the steady window, bond graph, W.
    pub power_bondgraph: f64,
    /// The same from MuJoCo, W.
    pub power_mujoco: f64,
    /// Mean electrical input power u * i over the steady window, bond graph, W.
    pub electrical_power: f64,
    /// Our power referred to the paper's speed `ne` by Eq. 32, N m (the paper's Tea construction).
    pub torque_at_ne: f64,
    /// The paper's Tmodel, N m.
    pub paper_tmodel: f64,
    /// Measured torque (Table 5 / 6), N m.
    pub measured_torque: f64,
    /// The paper's Pmodel, W.
    pub paper_pmodel: f64,
    /// Measured effective power, W.
    pub measured_power: f64,
    /// Eq. 33: our mean power against the measured, %.
    pub error_power: f64,
    /// Eq. 33: our torque referred to ne against the measured, %.
    pub error_torque: f64,
}

/// Table 6 with our columns: each joint moving alone through its stroke in
/// each mode, averaged over the steady window (constant speed, transients
/// settled).
pub fn table6(params: &ArmParams, runs: &[Run]) -> Vec<Table6Row> {
    let window = steady_window(params);
    let mut rows = Vec::new();
    for (m, mode) in LoadMode::ALL.iter().enumerate() {
        for (k, (joint, motion)) in [("V", Motion::V), ("VI", Motion::Vi)].iter().enumerate() {
            let Some(r) = runs.iter().find(|r| r.mode == *mode && r.motion == *motion) else {
                continue;
            };
            let pb = mean_in(&r.bondgraph, window, |s| s.p[k]);
            let tb = mean_in(&r.bondgraph, window, |s| s.tau[k]);
            let [tm, tmeas, pm, pmeas] = TABLE6[m][k];
            let t_ne = paper::tea(pb, NE_RPM[k]);
            rows.push(Table6Row {
                mode: mode.name().into(),
                joint: (*joint).into(),
                torque_bondgraph: tb,
                torque_mujoco: mean_in(&r.mujoco, window, |s| s.tau[k]),
                torque_peak: r
                    .bondgraph
                    .iter()
                    .filter(|s| s.t >= window.0 && s.t <= window.1)
                    .map(|s| s.tau[k].abs())
                    .fold(0.0, f64::max),
                power_bondgraph: pb,
                power_mujoco: mean_in(&r.mujoco, window, |s| s.p[k]),
                electrical_power: mean_in(&r.bondgraph, window, |s| s.u[k] * s.i[k]),
                torque_at_ne: t_ne,
                paper_tmodel: tm,
                measured_torque: tmeas,
                paper_pmodel: pm,
                measured_power: pmeas,
                error_power: relative_error(pb, pmeas),
                error_torque: relative_error(t_ne, tmeas),
            });
        }
    }
    rows
}

/// Energy of one 12 s cycle, per mode and motion.
#[derive(Debug, Clone, Serialize)]
pub struct CycleEnergy {
    /// Load mode.
    pub mode: String,
    /// Motion.
    pub motion: String,
    /// Electrical energy drawn by each joint's motor (V, VI), J.
    pub electrical: [f64; 2],
    /// Copper loss per joint, J.
    pub copper: [f64; 2],
    /// Work against gravity, J.
    pub gravity_work: f64,
    /// Change in kinetic energy of the links and rotors, J.
    pub kinetic: f64,
    /// Standby energy over the cycle at the measured standby power (Section 3.5), J.
    pub standby: f64,
    /// The ledger's residual, J.
    pub residual: f64,
}

/// Energy per cycle from the bond graph's ledger of each run.
pub fn energy_per_cycle(params: &ArmParams, runs: &[Run]) -> Vec<CycleEnergy> {
    runs.iter()
        .map(|r| {
            let e = &r.energy;
            let m = LoadMode::ALL.iter().position(|x| *x == r.mode).unwrap_or(0);
            CycleEnergy {
                mode: r.mode.name().into(),
                motion: r.motion.name().into(),
                electrical: [e.joints[0].electrical_in, e.joints[1].electrical_in],
                copper: [e.joints[0].copper_loss, e.joints[1].copper_loss],
                gravity_work: e.gravity_work,
                kinetic: e.bodies.iter().map(|b| b.kinetic).sum::<f64>()
                    + e.joints.iter().map(|j| j.rotor_kinetic).sum::<f64>(),
                standby: paper::MEASURED.standby[m] * params.motion.duration,
                residual: e.residual,
            }
        })
        .collect()
}

/// One line of the sensitivity study.
#[derive(Debug, Clone, Serialize)]
pub struct Sensitivity {
    /// The assumed value varied.
    pub parameter: String,
    /// Relative change applied (e.g. +0.2).
    pub change: f64,
    /// Joint whose steady numbers are reported.
    pub joint: String,
    /// Relative change of the mean torque.
    pub torque_change: f64,
    /// Relative change of the mean output power.
    pub power_change: f64,
    /// Relative change of the mean electrical power.
    pub electrical_change: f64,
}

/// Sensitivity of the harvest-mode steady numbers to each assumed value, +-`delta`.
pub fn sensitivity(params: &ArmParams, delta: f64) -> Result<Vec<Sensitivity>, VerifyError> {
    type Tweak = fn(&mut ArmParams, f64);
    let tweaks: [(&str, Tweak); 5] = [
        ("rod5.com_distance (Ls5)", |p, f| p.rod5.com_distance *= f),
        ("rod6.com_distance (Ls6)", |p, f| p.rod6.com_distance *= f),
        ("end_effector.com_xyz[0]", |p, f| {
            p.end_effector.com_xyz[0] *= f
        }),
        ("gear ratio (both joints)", |p, f| {
            p.joint5.gear_ratio *= f;
            p.joint6.gear_ratio *= f;
        }),
        ("controller.kp", |p, f| p.controller.kp *= f),
    ];
    let window = steady_window(params);
    let steady = |p: &ArmParams, k: usize| -> Result<[f64; 3], VerifyError> {
        let motion = if k == 0 { Motion::V } else { Motion::Vi };
        let r = run(p, LoadMode::Harvest, motion, false)?;
        Ok([
            mean_in(&r.bondgraph, window, |s| s.tau[k]),
            mean_in(&r.bondgraph, window, |s| s.p[k]),
            mean_in(&r.bondgraph, window, |s| s.u[k] * s.i[k]),
        ])
    };
    let base: Vec<[f64; 3]> = (0..2)
        .into_par_iter()
        .map(|k| steady(params, k))
        .collect::<Result<_, _>>()?;
    let jobs: Vec<(usize, f64, usize)> = (0..tweaks.len())
        .flat_map(|t| {
            [-delta, delta]
                .into_iter()
                .flat_map(move |d| (0..2).map(move |k| (t, d, k)))
        })
        .collect();
    jobs.par_iter()
        .map(|&(t, d, k)| {
            let mut p = params.clone();
            (tweaks[t].1)(&mut p, 1.0 + d);
            let v = steady(&p, k)?;
            let rel = |i: usize| (v[i] - base[k][i]) / base[k][i].abs().max(1e-300);
            Ok(Sensitivity {
                parameter: tweaks[t].0.into(),
                change: d,
                joint: ["V", "VI"][k].into(),
                torque_change: rel(0),
                power_change: rel(1),
                electrical_change: rel(2),
            })
        })
        .collect()
}

/// Draws the paper's Figure 6 from our model: output torque and power of
/// both joints in all three modes (each joint moving alone).
pub fn figure6(path: &std::path::Path, runs: &[Run]) -> Result<(), super::plot::PlotError> {
    use super::plot::{Panel, draw};
    use plotters::style::RGBColor;
    let colors = [
        RGBColor(40, 120, 230),
        RGBColor(230, 120, 30),
        RGBColor(30, 160, 60),
    ];
    let mut torque = Vec::new();
    let mut power = Vec::new();
    for (k, (joint, motion)) in [("V", Motion::V), ("VI", Motion::Vi)].iter().enumerate() {
        for (m, mode) in LoadMode::ALL.iter().enumerate() {
            if let Some(r) = runs.iter().find(|r| r.mode == *mode && r.motion == *motion) {
                let c = if k == 0 {
                    colors[m]
                } else {
                    RGBColor(colors[m].0 / 2, colors[m].1 / 2, colors[m].2 / 2)
                };
                let every = (r.bondgraph.len() / 2000).max(1);
                torque.push((
                    format!("joint {joint}, {mode}"),
                    c,
                    r.bondgraph
                        .iter()
                        .step_by(every)
                        .map(|s| (s.t, s.tau[k]))
                        .collect(),
                ));
                power.push((
                    format!("joint {joint}, {mode}"),
                    c,
                    r.bondgraph
                        .iter()
                        .step_by(every)
                        .map(|s| (s.t, s.p[k]))
                        .collect(),
                ));
            }
        }
    }
    draw(
        path,
        "Figure 6 from our model: output torque and power (each joint moving alone, bond graph)",
        &[
            Panel {
                title: "gearbox output torque on the link".into(),
                x_label: "t (s)",
                y_label: "T (N m)",
                series: torque,
            },
            Panel {
                title: "motor output power T * qdot".into(),
                x_label: "t (s)",
                y_label: "P (W)",
                series: power,
            },
        ],
    )
}

//! `armbond paper`: Table 6 with our model's columns, the energy of one
//! cycle, the sensitivity of our numbers to the assumed values, and the
//! paper's Figure 6 drawn from our model.

use rayon::prelude::*;
use serde::Serialize;

use super::motions::Motion;
use super::paper::{self, NE_RPM, TABLE6, relative_error, steady_window};
use super::params::{ArmParams, LoadMode};
use crate::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use crate::harness::engine::{self, Sample};
use crate::harness::plot::PlotError;
use crate::harness::scenario::Scenario;
use crate::harness::verify::VerifyError;
use crate::robot::bondgraph::RobotEnergy;
use crate::run::RunContext;
use crate::run::provenance::Provenance;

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

/// Runs `motion` on the bond graph of the arm in `mode` (matched
/// integration: the parameter file's scheme and step), without MuJoCo; the
/// graph is built here, once.
pub fn run(
    params: &ArmParams,
    mode: LoadMode,
    motion: Motion,
    ctx: &RunContext,
) -> Result<Run, VerifyError> {
    let graph = super::bondgraph::for_mode(params, mode)?;
    ctx.compiled(&format!("bond graph {mode}"));
    let mut bg = BondGraphEngine::new(
        &graph,
        Scheme::Fixed(params.simulation.integrator),
        params.simulation.timestep,
    )?;
    let traj = motion.trajectory(params);
    let bondgraph = engine::run(&mut bg, &traj, &super::controller(params), 1, ctx)?;
    let energy = graph.summarize(&bg.ledger()?);
    Ok(Run {
        mode,
        motion,
        bondgraph,
        mujoco: Vec::new(),
        energy,
    })
}

/// Runs `motion` on both engines of the arm's `scenario` in `mode`
/// (matched integration), on its compiled models.
pub fn run_both(
    scenario: &Scenario,
    params: &ArmParams,
    mode: LoadMode,
    motion: Motion,
    ctx: &RunContext,
) -> Result<Run, VerifyError> {
    let traj = motion.trajectory(params);
    let c = scenario.controller();
    let mut bg = scenario.bondgraph_engine(Scheme::Fixed(params.simulation.integrator))?;
    let bondgraph = engine::run(&mut bg, &traj, c, 1, ctx)?;
    let energy = scenario.bond_graph().summarize(&bg.ledger()?);
    let mujoco = engine::run(&mut scenario.mujoco_engine()?, &traj, c, 1, ctx)?;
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
pub fn sensitivity(
    params: &ArmParams,
    delta: f64,
    ctx: &RunContext,
) -> Result<Vec<Sensitivity>, VerifyError> {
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
        let r = run(p, LoadMode::Harvest, motion, ctx)?;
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
pub fn figure6(path: &std::path::Path, runs: &[Run]) -> Result<(), PlotError> {
    use crate::harness::plot::{Panel, Series, draw};
    use plotters::style::RGBColor;
    // A hue per joint (V blue, VI orange), a shade per load mode (idle
    // light, unload middle, harvest dark).
    let colors = [
        [
            RGBColor(120, 180, 250),
            RGBColor(40, 120, 230),
            RGBColor(10, 50, 140),
        ],
        [
            RGBColor(250, 180, 110),
            RGBColor(230, 120, 30),
            RGBColor(150, 60, 0),
        ],
    ];
    let mut torque = Vec::new();
    let mut power = Vec::new();
    for (k, (joint, motion)) in [("V", Motion::V), ("VI", Motion::Vi)].iter().enumerate() {
        for (m, mode) in LoadMode::ALL.iter().enumerate() {
            if let Some(r) = runs.iter().find(|r| r.mode == *mode && r.motion == *motion) {
                let c = colors[k][m];
                let every = (r.bondgraph.len() / 2000).max(1);
                torque.push(Series::line(
                    format!("joint {joint}, {mode}"),
                    c,
                    r.bondgraph
                        .iter()
                        .step_by(every)
                        .map(|s| (s.t, s.tau[k]))
                        .collect(),
                ));
                power.push(Series::line(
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
                x_label: "t (s)".into(),
                y_label: "T (N m)".into(),
                series: torque,
                log_y: false,
            },
            Panel {
                title: "motor output power T * qdot".into(),
                x_label: "t (s)".into(),
                y_label: "P (W)".into(),
                series: power,
                log_y: false,
            },
        ],
    )
}

/// Everything `armbond paper` reports: Table 5 recomputed, Table 6 with our
/// model, the energy of one cycle, the sensitivity study and Figure 6.
pub struct Report {
    /// The parameters it was computed with.
    pub params: ArmParams,
    /// The relative change of the sensitivity study (0: none).
    pub delta: f64,
    /// Where Figure 6 goes.
    pub figure: std::path::PathBuf,
    /// The runs (3 modes x 3 motions).
    pub runs: Vec<Run>,
    /// Table 5 recomputed.
    pub table5: Vec<paper::Table5Entry>,
    /// Table 6 with our columns.
    pub table6: Vec<Table6Row>,
    /// Energy of one cycle.
    pub cycle: Vec<CycleEnergy>,
    /// Sensitivity to the assumed values.
    pub sensitivity: Vec<Sensitivity>,
}

impl Report {
    /// Runs every mode and motion (in parallel) and computes the tables:
    /// each mode's scenario compiled once for its three motions (both
    /// engines where a joint moves alone, Table 6's runs; the bond graph
    /// alone for both joints together).
    pub fn compute(
        params: &ArmParams,
        delta: f64,
        figure: &std::path::Path,
        ctx: &RunContext,
    ) -> Result<Report, VerifyError> {
        // The study scales assumed values by 1 - delta: they must stay positive.
        if !(delta.is_finite() && (0.0..1.0).contains(&delta)) {
            return Err(VerifyError::OutOfRange {
                what: "the sensitivity change (it scales the gear ratio and lengths by 1 - delta)",
                value: delta,
                range: "[0, 1)",
            });
        }
        let scenarios: Vec<Scenario> = LoadMode::ALL
            .par_iter()
            .map(|&m| super::scenario(params, params, m, ctx))
            .collect::<Result<_, _>>()?;
        let jobs: Vec<(usize, Motion)> = (0..LoadMode::ALL.len())
            .flat_map(|m| [Motion::V, Motion::Vi, Motion::Both].map(|mo| (m, mo)))
            .collect();
        let runs: Vec<Run> = jobs
            .par_iter()
            .map(|&(k, mo)| {
                let mode = LoadMode::ALL[k];
                if mo == Motion::Both {
                    run(params, mode, mo, ctx)
                } else {
                    run_both(&scenarios[k], params, mode, mo, ctx)
                }
            })
            .collect::<Result<_, _>>()?;
        Ok(Report {
            table5: paper::table5(),
            table6: table6(params, &runs),
            cycle: energy_per_cycle(params, &runs),
            sensitivity: if delta > 0.0 {
                sensitivity(params, delta, ctx)?
            } else {
                vec![]
            },
            params: params.clone(),
            delta,
            figure: figure.to_owned(),
            runs,
        })
    }

    /// Draws Figure 6 from our runs at `path` (the report names
    /// [`Report::figure`]; a command stages the file elsewhere first).
    pub fn figure6_at(&self, path: &std::path::Path) -> Result<(), PlotError> {
        figure6(path, &self.runs)
    }

    /// The JSON report.
    pub fn json(&self, provenance: &Provenance) -> serde_json::Value {
        serde_json::json!({
            "provenance": provenance,
            "table5": self.table5,
            "table6": self.table6,
            "energy_per_cycle": self.cycle,
            "sensitivity": self.sensitivity,
            "figure6": self.figure,
        })
    }

    /// A few lines for the terminal: how much of Table 5 reproduces, how
    /// far our Table 6 is from the measurements and the paper's own model,
    /// and how far the two engines part on it. The report has the rest.
    pub fn summary(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let ok = self.table5.iter().filter(|e| e.reproduces).count();
        let _ = writeln!(
            s,
            "Table 5: {ok} of {} printed values reproduce from Section 3.5's averages",
            self.table5.len()
        );
        let worst = |f: fn(&Table6Row) -> f64| {
            self.table6
                .iter()
                .map(|r| (f(r).abs(), r))
                .max_by(|a, b| a.0.total_cmp(&b.0))
        };
        if let Some((e, r)) = worst(|r| r.error_power) {
            let _ = writeln!(
                s,
                "Table 6: our mean power is within {e:.1} % of the measured in every row (worst: {} joint {})",
                r.mode, r.joint
            );
        }
        if let Some((e, r)) = worst(|r| r.error_torque) {
            let _ = writeln!(
                s,
                "Table 6: our torque referred to ne is within {e:.1} % of the measured (worst: {} joint {})",
                r.mode, r.joint
            );
        }
        let engines = self
            .table6
            .iter()
            .map(|r| {
                (r.torque_bondgraph - r.torque_mujoco).abs() / r.torque_mujoco.abs().max(1e-300)
            })
            .fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "Table 6: bond graph and MuJoCo mean torques agree to {engines:.1e} (relative, worst row)"
        );
        if !self.sensitivity.is_empty() {
            let _ = writeln!(
                s,
                "sensitivity: {} results of moving each assumed value by {} % either way",
                self.sensitivity.len(),
                self.delta * 100.0
            );
        }
        s
    }

    /// The Markdown report; its head names the parameter file it was
    /// computed from, by path and SHA-256 (`provenance`'s first input).
    pub fn markdown(&self, provenance: &Provenance) -> String {
        use std::fmt::Write as _;
        let p = &self.params;
        let mut md = String::new();
        let _ = writeln!(md, "# The paper's results beside armbond's\n");
        let source = provenance.inputs.first().map_or_else(
            || format!("`{}`", p.name),
            |i| format!("`{}` (SHA-256 {})", i.path, &i.sha256[..16]),
        );
        let _ = writeln!(
            md,
            "Xie et al., Agriculture 2026, 16(1), 14. Parameters: {source}, model `{}` (time step {} s, {}); armbond {}, MuJoCo {}.\n",
            p.name,
            p.simulation.timestep,
            p.simulation.integrator,
            provenance.armbond,
            provenance.mujoco
        );
        let _ = writeln!(
            md,
            "## Table 5 recomputed from the measured averages of Section 3.5\n"
        );
        let _ = writeln!(
            md,
            "Rotational power = working - standby; Pea = 0.9 x rotational; Tea = 60 Pea / (2 pi ne), ne = 12.5 r/min (V), 5 r/min (VI).\n"
        );
        let _ = writeln!(
            md,
            "| mode | joint | quantity | printed | recomputed | reproduces | note |\n|---|---|---|---|---|---|---|"
        );
        for e in &self.table5 {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.5} | {} | {} |",
                e.mode,
                e.joint,
                e.quantity,
                e.printed,
                e.recomputed,
                if e.reproduces { "yes" } else { "**no**" },
                e.note
            );
        }
        let n_ok = self.table5.iter().filter(|e| e.reproduces).count();
        let _ = writeln!(
            md,
            "\n{n_ok} of {} entries reproduce at the printed precision.\n",
            self.table5.len()
        );
        let _ = writeln!(md, "## Table 6 with our model\n");
        let (w0, w1) = paper::steady_window(p);
        let _ = writeln!(
            md,
            "Each joint moves alone through its stroke (V: {:.0} deg, VI: {:.0} deg in {} s); our values are means over the steady window t = {w0}..{w1} s \
            (constant speed, start-up transients settled). T is the gearbox output torque on the link (rotor inertia excluded), P = T qdot. \
            `T at ne` refers our P to the paper's speed ne by its Eq. 32, as Table 5 does for the measurements (ne = 12.5 r/min for joint V is five times \
            the joint's own 2.6 r/min). Errors by Eq. 33 against the measured values.\n",
            p.joint5.stroke.to_degrees(),
            p.joint6.stroke.to_degrees(),
            p.motion.duration
        );
        let _ = writeln!(
            md,
            "| mode | joint | T bond graph | T MuJoCo | peak T | P bond graph | P MuJoCo | P electrical | T at ne | Tmodel (paper) | T measured | Pmodel (paper) | P measured | error P | error T at ne |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for r in &self.table6 {
            let _ = writeln!(
                md,
                "| {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {} | {} | {} | {:.1} % | {:.1} % |",
                r.mode,
                r.joint,
                r.torque_bondgraph,
                r.torque_mujoco,
                r.torque_peak,
                r.power_bondgraph,
                r.power_mujoco,
                r.electrical_power,
                r.torque_at_ne,
                r.paper_tmodel,
                r.measured_torque,
                r.paper_pmodel,
                r.measured_power,
                r.error_power,
                r.error_torque
            );
        }
        let _ = writeln!(
            md,
            "\nWhat these numbers depend on: the link-side torque and power depend on the masses (Table 2, Section 3.3), the centre-of-mass distances \
            Ls5 and Ls6 and the load offsets (assumed), the joint frames (assumed, consistent with the paper's remarks) and the motion; not on the gear ratio, \
            which moves only the motor-side torque, the current and the copper loss. Table 2's rod inertias matter only during the ramps. The paper's model \
            torques (6.9 to 9.1 N m) are far above what gravity on these loads can give at these joints (our peak harvest-mode torque is in the `peak T` column), \
            and the paper's Tmodel tracks Tmeasured within 3 % although Tmeasured is derived from electrical power with an assumed 90 % efficiency: \
            the paper's model must carry losses or torque components that its text and tables do not state.\n"
        );
        if !self.sensitivity.is_empty() {
            let _ = writeln!(
                md,
                "### Sensitivity (harvest mode, each joint alone), +-{:.0} %\n",
                self.delta * 100.0
            );
            let _ = writeln!(
                md,
                "| assumed value | change | joint | mean T | mean P | mean electrical P |\n|---|---|---|---|---|---|"
            );
            for s in &self.sensitivity {
                let _ = writeln!(
                    md,
                    "| {} | {:+.0} % | {} | {:+.2} % | {:+.2} % | {:+.2} % |",
                    s.parameter,
                    s.change * 100.0,
                    s.joint,
                    s.torque_change * 100.0,
                    s.power_change * 100.0,
                    s.electrical_change * 100.0
                );
            }
            md.push('\n');
        }
        let _ = writeln!(md, "## Energy of one 12 s cycle (bond-graph ledger)\n");
        let _ = writeln!(
            md,
            "| mode | motion | electrical V (J) | electrical VI (J) | copper V (J) | copper VI (J) | work against gravity (J) | kinetic change (J) | standby at measured power (J) | ledger residual (J) |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for c in &self.cycle {
            let _ = writeln!(
                md,
                "| {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2e} | {:.2} | {:.1e} |",
                c.mode,
                c.motion,
                c.electrical[0],
                c.electrical[1],
                c.copper[0],
                c.copper[1],
                c.gravity_work,
                c.kinetic,
                c.standby,
                c.residual
            );
        }
        let _ = writeln!(
            md,
            "\nThe standby share dominates: 5.3 W over 12 s is about 64 J, against a few J drawn by the motors for the motion itself in our model.\n"
        );
        let _ = writeln!(md, "Figure 6 from our model: `{}`.", self.figure.display());
        md
    }
}

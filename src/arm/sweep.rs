//! The load-parameter sweep (the paper's stated purpose): energy per cycle
//! and peak torque and current per joint as the end-effector mass, the
//! citrus mass, the citrus's centre-of-mass offset and the gear ratio vary,
//! one at a time around the parameter file's values.

use serde::Serialize;

use super::motions::Motion;
use super::params::{ArmParams, LoadMode};
use crate::bondgraph::ModelBatch;
use crate::harness::bondgraph_engine::{BondGraphEngine, BondGraphLanes, Scheme};
use crate::harness::engine::{self, EngineError, Sample};
use crate::harness::plot::PlotError;
use crate::harness::trajectory::Trajectory;
use crate::harness::verify::VerifyError;
use crate::robot::Integrator;
use crate::robot::bondgraph::RobotGraph;
use crate::run::RunContext;

/// Points stepped side by side: [`ModelBatch::LANES`].
pub const LANES: usize = ModelBatch::LANES;

/// A swept parameter: name, unit, range and how to set it.
pub struct Axis {
    /// Name, e.g. "end_effector.mass".
    pub name: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Smallest value.
    pub from: f64,
    /// Largest value.
    pub to: f64,
    /// Sets the value in a parameter set.
    pub set: fn(&mut ArmParams, f64),
}

/// The four axes of the sweep.
pub fn axes() -> Vec<Axis> {
    vec![
        Axis {
            name: "end_effector.mass",
            unit: "kg",
            from: 0.5,
            to: 2.0,
            set: |p, v| p.end_effector.mass = v,
        },
        Axis {
            name: "citrus.mass",
            unit: "kg",
            from: 0.1,
            to: 0.5,
            set: |p, v| p.citrus.mass = v,
        },
        Axis {
            name: "citrus.com offset from rod 6's axis",
            unit: "m",
            from: 0.0,
            to: 0.05,
            set: |p, v| p.citrus.com_xyz[1] = v,
        },
        Axis {
            name: "gear ratio (both joints)",
            unit: "1",
            from: 10.0,
            to: 40.0,
            set: |p, v| {
                p.joint5.gear_ratio = v;
                p.joint6.gear_ratio = v;
            },
        },
    ]
}

/// One point of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    /// The axis.
    pub parameter: String,
    /// Its value.
    pub value: f64,
    /// Electrical energy drawn per joint over the cycle, J.
    pub energy: [f64; 2],
    /// Copper loss per joint, J.
    pub copper: [f64; 2],
    /// Largest |gearbox output torque| per joint, N m.
    pub peak_torque: [f64; 2],
    /// Largest |current| per joint, A.
    pub peak_current: [f64; 2],
}

/// Runs one point: harvest mode, both joints moving, the bond graph. The
/// swept value changes the robot (a mass, an offset, a gear ratio), so the
/// point's graph is built for it: the one model the point runs; MuJoCo's
/// is not compiled at all.
pub fn point(
    base: &ArmParams,
    axis: &Axis,
    value: f64,
    ctx: &RunContext,
) -> Result<Point, VerifyError> {
    let (p, arm, traj) = build(base, axis, value, ctx)?;
    run_point(&arm, &p, &traj, axis, value, ctx)
}

/// A point's parameter set, its graph (compiled) and its trajectory.
fn build(
    base: &ArmParams,
    axis: &Axis,
    value: f64,
    ctx: &RunContext,
) -> Result<(ArmParams, RobotGraph, Trajectory), VerifyError> {
    let mut p = base.clone();
    (axis.set)(&mut p, value);
    let arm = super::bondgraph::for_mode(&p, LoadMode::Harvest)?;
    ctx.compiled(&format!("bond graph {} = {value}", axis.name));
    let traj = Motion::Both.trajectory(&p);
    Ok((p, arm, traj))
}

/// The largest |gearbox output torque| and |current| per joint so far.
#[derive(Debug, Clone, Copy, Default)]
struct Peaks {
    torque: [f64; 2],
    current: [f64; 2],
}

impl Peaks {
    /// Takes `s` into the peaks.
    fn take(&mut self, s: &Sample) {
        for k in 0..2 {
            self.torque[k] = self.torque[k].max(s.tau[k].abs());
            self.current[k] = self.current[k].max(s.i[k].abs());
        }
    }

    /// The point of `axis = value` whose run had these peaks and ended
    /// with the energy summary `e`.
    fn point(self, axis: &Axis, value: f64, e: &crate::robot::bondgraph::RobotEnergy) -> Point {
        Point {
            parameter: axis.name.into(),
            value,
            energy: [e.joints[0].electrical_in, e.joints[1].electrical_in],
            copper: [e.joints[0].copper_loss, e.joints[1].copper_loss],
            peak_torque: self.torque,
            peak_current: self.current,
        }
    }
}

/// [`point`] on its graph `arm` and trajectory `traj`, built from the
/// parameter set `p`.
fn run_point(
    arm: &RobotGraph,
    p: &ArmParams,
    traj: &Trajectory,
    axis: &Axis,
    value: f64,
    ctx: &RunContext,
) -> Result<Point, VerifyError> {
    let mut bg = BondGraphEngine::new(
        arm,
        Scheme::Fixed(p.simulation.integrator),
        p.simulation.timestep,
    )?;
    // Only the peaks are kept: no sample outlives its step.
    let mut peaks = Peaks::default();
    engine::run_each(&mut bg, traj, &super::controller(p), ctx, &mut |s| {
        peaks.take(s)
    })?;
    Ok(peaks.point(axis, value, &arm.summarize(&bg.ledger()?)))
}

/// A point of [`points`] that failed: its job's index and the error.
pub type Failed = Box<(usize, VerifyError)>;

/// The points of a sweep: [`point`] for each of `jobs` (an axis and a
/// value), in order, with the same bits, the graphs of up to [`LANES`]
/// points stepped side by side where they are one batch
/// ([`BondGraphLanes`]: graphs that differ only in their parameters'
/// values, the scheme RK4, one trajectory), in as many batches as keep
/// rayon's threads busy ([`batches`]). A point whose graph folds
/// differently (a value of exactly zero or one, say) joins a batch of its
/// own kind or runs alone; a batch a lane of which fails runs again point
/// by point, so an error is [`point`]'s, with the index of its job. The
/// graphs are built, and the batches run, in parallel on rayon's pool;
/// `done` is called as each point is done. Cost: each point's graph
/// built and compiled, the grouping O(points x structures) comparisons of
/// compiled code, then one stepping per batch.
pub fn points(
    base: &ArmParams,
    jobs: &[(&Axis, f64)],
    ctx: &RunContext,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<Point>, Failed> {
    use rayon::prelude::*;
    let built: Vec<(ArmParams, RobotGraph, Trajectory)> = jobs
        .par_iter()
        .enumerate()
        .map(|(k, &(axis, value))| build(base, axis, value, ctx).map_err(|e| Box::new((k, e))))
        .collect::<Result<_, Failed>>()?;
    // Classes of one structure, each split into batches of at most
    // LANES, as many as keep every thread busy.
    let mut classes: Vec<Vec<usize>> = Vec::new();
    for (k, (b, arm, traj)) in built.iter().enumerate() {
        let fits = |g: &Vec<usize>| {
            let (a, first, first_traj) = &built[g[0]];
            a.simulation.integrator == Integrator::Rk4
                && (a.simulation.timestep, a.simulation.integrator)
                    == (b.simulation.timestep, b.simulation.integrator)
                && first_traj == traj
                && ModelBatch::fits(&first.model, &arm.model)
        };
        match classes.iter_mut().find(|g| fits(g)) {
            Some(g) => g.push(k),
            None => classes.push(vec![k]),
        }
    }
    // Largest batches first, so a thread that finishes early takes the
    // next (the points that run alone last).
    let mut groups = batches(&classes, rayon::current_num_threads());
    groups.sort_by_key(|g| std::cmp::Reverse(g.len()));
    let run = |g: &Vec<usize>| -> Result<Vec<(usize, Point)>, Failed> {
        let batched = if g.len() > 1 {
            let lanes: Vec<(&ArmParams, &RobotGraph)> =
                g.iter().map(|&k| (&built[k].0, &built[k].1)).collect();
            let names: Vec<(&Axis, f64)> = g.iter().map(|&k| jobs[k]).collect();
            lane_points(&lanes, &built[g[0]].2, &names, ctx).map_err(|e| Box::new((g[0], e)))?
        } else {
            None
        };
        let out = match batched {
            Some(points) => g.iter().copied().zip(points).collect(),
            None => {
                let mut out = Vec::with_capacity(g.len());
                for &k in g {
                    let (p, arm, traj) = &built[k];
                    let q = run_point(arm, p, traj, jobs[k].0, jobs[k].1, ctx)
                        .map_err(|e| Box::new((k, e)))?;
                    out.push((k, q));
                }
                out
            }
        };
        g.iter().for_each(|_| done());
        Ok(out)
    };
    // Each thread takes the next batch as it comes free.
    let results: Vec<_> = groups.iter().par_bridge().map(run).collect();
    let mut out: Vec<Option<Point>> = vec![None; jobs.len()];
    let mut failed: Option<Failed> = None;
    for r in results {
        match r {
            Ok(points) => {
                for (k, q) in points {
                    out[k] = Some(q);
                }
            }
            // The failure of the first job, whichever thread met it first.
            Err(f) if failed.as_ref().is_none_or(|g| f.0 < g.0) => failed = Some(f),
            Err(_) => {}
        }
    }
    if let Some(f) = failed {
        return Err(f);
    }
    Ok(out
        .into_iter()
        .map(|q| q.expect("every point run"))
        .collect())
}

/// `classes` (points of one structure each) split into batches of at
/// most [`LANES`]: a class of `m` into `nb = threads * ceil(m / (threads
/// * LANES))` batches (at most `m`) of sizes differing by at most one, so
/// the batches of a class keep `threads` threads equally busy.
pub fn batches(classes: &[Vec<usize>], threads: usize) -> Vec<Vec<usize>> {
    let t = threads.max(1);
    let mut out = Vec::new();
    for class in classes {
        let m = class.len();
        let nb = (t * m.div_ceil(t * LANES)).min(m);
        let mut rest = &class[..];
        for b in 0..nb {
            let size = m / nb + usize::from(b < m % nb);
            let (head, tail) = rest.split_at(size);
            out.push(head.to_vec());
            rest = tail;
        }
    }
    out
}

/// The points `names` (each an axis and its value) of the graphs and
/// parameter sets `lanes`, stepped side by side along `traj`, or `None`
/// when they are not one batch or a lane failed (the caller runs them one
/// by one).
fn lane_points(
    lanes: &[(&ArmParams, &RobotGraph)],
    traj: &Trajectory,
    names: &[(&Axis, f64)],
    ctx: &RunContext,
) -> Result<Option<Vec<Point>>, VerifyError> {
    let arms: Vec<&RobotGraph> = lanes.iter().map(|&(_, a)| a).collect();
    let dt = lanes[0].0.simulation.timestep;
    let Some(mut engine) = BondGraphLanes::new(&arms, dt)? else {
        return Ok(None);
    };
    let controllers: Vec<_> = lanes.iter().map(|&(p, _)| super::controller(p)).collect();
    let mut peaks = vec![Peaks::default(); lanes.len()];
    let run = engine::run_lanes_each(&mut engine, traj, &controllers, ctx, &mut |l, s| {
        peaks[l].take(s)
    });
    match run {
        Ok(()) => {}
        Err(e @ EngineError::Interrupted(_)) => return Err(e.into()),
        Err(_) => return Ok(None),
    }
    let mut out = Vec::with_capacity(lanes.len());
    for (l, ((arm, peaks), &(axis, value))) in arms.iter().zip(peaks).zip(names).enumerate() {
        out.push(peaks.point(axis, value, &arm.summarize(&engine.ledger(l)?)));
    }
    Ok(Some(out))
}

/// The CSV header of the sweep.
pub const CSV_HEADER: &str = "parameter,value,energy5,energy6,energy_total,copper5,copper6,peak_tau5,peak_tau6,peak_i5,peak_i6";

/// The points as CSV.
pub fn to_csv(points: &[Point]) -> String {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for p in points {
        s.push_str(&format!("\"{}\"", p.parameter));
        for v in [
            p.value,
            p.energy[0],
            p.energy[1],
            p.energy[0] + p.energy[1],
            p.copper[0],
            p.copper[1],
            p.peak_torque[0],
            p.peak_torque[1],
            p.peak_current[0],
            p.peak_current[1],
        ] {
            s.push(',');
            engine::push_number(&mut s, v);
        }
        s.push('\n');
    }
    s
}

/// One panel per axis: energy per joint and in total against the value.
pub fn plot(path: &std::path::Path, points: &[Point]) -> Result<(), PlotError> {
    use crate::harness::plot::{Panel, Series, Style, draw};
    use plotters::style::RGBColor;
    let panels: Vec<Panel> = axes()
        .iter()
        .map(|a| {
            let pts: Vec<&Point> = points.iter().filter(|p| p.parameter == a.name).collect();
            let line =
                |f: &dyn Fn(&Point) -> f64| pts.iter().map(|p| (p.value, f(p))).collect::<Vec<_>>();
            let series = |label: &str, color, f: &dyn Fn(&Point) -> f64| {
                Series::line(label, color, line(f)).styled(Style::Markers)
            };
            let named = if a.unit == "1" {
                format!("{} (dimensionless)", a.name)
            } else {
                format!("{} ({})", a.name, a.unit)
            };
            Panel {
                title: named.clone(),
                x_label: named,
                y_label: "energy per cycle (J)".into(),
                series: vec![
                    series("joint V", RGBColor(40, 120, 230), &|p| p.energy[0]),
                    series("joint VI", RGBColor(230, 120, 30), &|p| p.energy[1]),
                    series("total", RGBColor(30, 30, 30), &|p| {
                        p.energy[0] + p.energy[1]
                    }),
                ],
                log_y: false,
            }
        })
        .collect();
    draw(
        path,
        "Load-parameter sweep: electrical energy per 12 s cycle (harvest mode, both joints, bond graph)",
        &panels,
    )
}

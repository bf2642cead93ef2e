//! Rerun recordings (.rrd) of a verification case: both engines' signals as
//! time series under `/mujoco/<kind>.<joint>` and `/bondgraph/...`, the
//! magnitudes of their differences as `log10` under `/log_error/...` with
//! the tolerance's under `/log_tolerance/<signal>` and the first breach
//! under `/breach/<signal>`, both robots overlaid in 3D under `/world/...`
//! (MuJoCo's solid, the bond graph's a ghost, over a floor grid and the
//! world axes), and
//! the verdict and provenance as a text document at `/verdict`, all on the
//! `sim_time` timeline, decimated to a rate the user sets. A blueprint lays
//! them out: per joint a tab, per signal both engines over their difference.

use std::path::Path;

use nalgebra::Vector3;

use super::compare::SignalSpec;
use super::engine::Sample;
use crate::robot::Robot;

/// An error writing a recording.
#[derive(Debug, thiserror::Error)]
#[error("cannot write recording {path}: {message}")]
pub struct RecordError {
    /// The file.
    pub path: std::path::PathBuf,
    /// Why.
    pub message: String,
}

/// Rotation (x, y, z, w) that takes +z onto the unit vector `d`.
fn quat_z_to(d: Vector3<f64>) -> [f32; 4] {
    let z = Vector3::z();
    let c = z.cross(&d);
    let w = 1.0 + z.dot(&d);
    if w < 1e-9 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let n = (c.norm_squared() + w * w).sqrt();
    [
        (c.x / n) as f32,
        (c.y / n) as f32,
        (c.z / n) as f32,
        (w / n) as f32,
    ]
}

fn capsules(
    segments: &[(Vector3<f64>, Vector3<f64>, f32)],
    color: rerun::Color,
) -> rerun::Capsules3D {
    let lengths: Vec<f32> = segments
        .iter()
        .map(|(a, b, _)| (b - a).norm() as f32)
        .collect();
    let radii: Vec<f32> = segments.iter().map(|s| s.2).collect();
    let translations: Vec<[f32; 3]> = segments
        .iter()
        .map(|(a, _, _)| [a.x as f32, a.y as f32, a.z as f32])
        .collect();
    let quats: Vec<rerun::Quaternion> = segments
        .iter()
        .map(|(a, b, _)| {
            let d = b - a;
            let n = d.norm();
            rerun::Quaternion::from_xyzw(if n > 0.0 {
                quat_z_to(d / n)
            } else {
                [0.0, 0.0, 0.0, 1.0]
            })
        })
        .collect();
    rerun::Capsules3D::from_lengths_and_radii(lengths, radii)
        .with_translations(translations)
        .with_quaternions(quats)
        .with_colors(vec![color; segments.len()])
}

/// A capsule from one point to another, with its radius.
type Segment = (Vector3<f64>, Vector3<f64>, f32);

/// What to draw of a robot: for each moving body a capsule from its joint
/// to its first moving child's joint (a leaf body: to twice its centre of
/// mass, the far end of a uniform link), and a sphere at the centre of mass
/// of every welded body (the loads).
pub struct RobotShape<'a> {
    /// The robot.
    pub robot: &'a Robot,
}

impl RobotShape<'_> {
    fn segments(&self, q: &[f64]) -> (Vec<Segment>, Vec<[f32; 3]>) {
        let frames = self.robot.body_frames(q);
        let mut segs = Vec::new();
        let mut loads = Vec::new();
        for (i, b) in self.robot.bodies.iter().enumerate() {
            // A body a joint moves, its own or a mimic one, is a segment.
            let moved = |b: &crate::robot::Body| self.robot.joint_of(b).is_some();
            if moved(b) {
                let child = self
                    .robot
                    .bodies
                    .iter()
                    .position(|c| c.parent == Some(i) && moved(c));
                let end = match child {
                    Some(c) => frames[c].0,
                    None => frames[i].0 + frames[i].1 * (2.0 * b.com),
                };
                segs.push((frames[i].0, end, 0.015));
            } else if b.mass > 0.0 {
                let c = frames[i].0 + frames[i].1 * b.com;
                loads.push([c.x as f32, c.y as f32, c.z as f32]);
            }
        }
        (segs, loads)
    }
}

/// `text` as Markdown that shows it as written: every character Markdown
/// reads as markup escaped. The case name and the verdict carry names from
/// the robot's file and verdicts such as `pass*`, which would otherwise
/// open emphasis.
fn markdown_literal(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if matches!(
            c,
            '\\' | '*' | '_' | '`' | '[' | ']' | '<' | '>' | '#' | '|' | '~'
        ) {
            out.push('\\');
        }
        out.push(c);
    }
    out
}

/// What a recording says about its case: verdict, signals' tolerances and
/// first breaches, and provenance, as the text panel and the error views show.
pub struct CaseSummary<'a> {
    /// The case's name.
    pub name: &'a str,
    /// The verdict line, e.g. `pass` or `FAIL: q.joint5 at t = 1.2 s`.
    pub verdict: String,
    /// Per signal, in the order of the specs: its tolerance and its first
    /// breach time, if any.
    pub tolerances: Vec<(f64, f64, Option<f64>)>,
    /// Free text: versions, files, options.
    pub provenance: String,
}

impl<'a> CaseSummary<'a> {
    /// The summary of a verified case, for the signals `specs` (matched to
    /// its reports by name), with the scenario's options and MuJoCo version
    /// as provenance.
    pub fn of(
        r: &'a super::verify::CaseResult,
        specs: &[SignalSpec],
        options: &crate::robot::SimOptions,
        mujoco: crate::mujoco::Version,
    ) -> CaseSummary<'a> {
        let failures = r.failures();
        let verdict = if !r.pass {
            let list: Vec<String> = failures
                .iter()
                .take(5)
                .map(|(s, t)| format!("{s} at t = {t:.4} s"))
                .collect();
            format!("FAIL: first beyond tolerance {}", list.join(", "))
        } else if r.signals.iter().all(|s| s.pass) {
            "pass: every signal within its tolerance".to_owned()
        } else if r.within_softness() {
            "pass*: over tolerance only against MuJoCo's soft mimic constraints, within it against MuJoCo extrapolated to exact ones"
                .to_owned()
        } else {
            "pass~: over tolerance only within the round-off growth of an unstable motion (an open-loop replay, or a closed loop the controller loses)"
                .to_owned()
        };
        let tolerances = specs
            .iter()
            .map(|spec| {
                r.signals
                    .iter()
                    .find(|s| s.signal == spec.name)
                    .map_or((f64::NAN, 0.0, None), |s| {
                        (s.tolerance, s.tolerance_rel, s.first_exceeded)
                    })
            })
            .collect();
        let mut provenance = format!(
            "armbond {}, MuJoCo {}; model `{}`, step {} s, {}, gravity {} m/s^2",
            env!("CARGO_PKG_VERSION"),
            mujoco,
            options.model_name,
            options.timestep,
            options.integrator,
            options.gravity
        );
        if let Some(h) = r.horizon {
            provenance.push_str(&format!("; predictability horizon {h} s"));
        }
        if let Some(d) = &r.diverged {
            provenance.push_str(&format!("; the bond graph's replay stopped: {d}"));
        }
        if let Some(v) = &r.limit_violation {
            provenance.push_str(&format!("; {v}"));
        }
        CaseSummary {
            name: &r.name,
            verdict,
            tolerances,
            provenance,
        }
    }
}

/// The entity paths of one signal in a recording: each engine's value,
/// then `log10 |bond graph - MuJoCo|` and `log10` of the tolerance.
fn paths(sig: &SignalSpec) -> [String; 4] {
    [
        format!("mujoco/{}", sig.name),
        format!("bondgraph/{}", sig.name),
        format!("log_error/{}", sig.name),
        format!("log_tolerance/{}", sig.name),
    ]
}

/// Where a difference of exactly zero is drawn on the log10 axis (rerun
/// 0.36 has no log-scale axis, so the magnitudes are logged as `log10`):
/// 1e-20 in the signal's unit, below every round-off the engines leave on
/// the signals armbond compares (1e-16 relative of values above 1e-4).
pub const LOG_ZERO: f64 = -20.0;

/// `log10 |x|`, [`LOG_ZERO`] at most below (and for zero); NaN stays NaN
/// (a diverged run shows as a gap, not as agreement).
fn log_magnitude(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    x.abs().log10().max(LOG_ZERO)
}

/// The layout the viewer opens on: per joint a tab; in it, per kind of
/// signal, both engines overlaid (MuJoCo thin orange over the bond graph's
/// wide blue) above the log10 magnitude of their difference (red) under
/// the tolerance's (grey); beside them the 3D view of both robots and the
/// verdict. With it, the blueprint paths of its time-series views, whose
/// legends [`send_blueprint`] switches off: the titles say which line is
/// which, the series names show on hover, and no legend covers the data.
fn blueprint(
    signals: &[SignalSpec],
    joints: &[String],
) -> (rerun::blueprint::Blueprint, Vec<rerun::EntityPath>) {
    use rerun::blueprint::{
        Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial3DView, Tabs,
        TextDocumentView, TimePanel, TimeSeriesView, Vertical, components::PanelState,
    };
    let mut tabs: Vec<ContainerLike> = Vec::new();
    let mut plots = Vec::new();
    let mut group = |filter: &dyn Fn(&SignalSpec) -> bool, name: String| -> Option<ContainerLike> {
        let mut rows: Vec<ContainerLike> = Vec::new();
        for sig in signals.iter().filter(|s| filter(s)) {
            let [mj, bg, err, tol] = paths(sig);
            let views: [ContainerLike; 2] = [
                TimeSeriesView::new(format!(
                    "{} ({}): MuJoCo thin orange, bond graph wide blue",
                    sig.name, sig.unit
                ))
                .with_origin("/")
                .with_contents([format!("/{mj}"), format!("/{bg}")])
                .into(),
                TimeSeriesView::new(format!(
                    "{}: log10 |bond graph - MuJoCo| ({}) red, log10 tolerance grey; exact zero at {LOG_ZERO}",
                    sig.name, sig.unit
                ))
                .with_origin("/")
                .with_contents([
                    format!("/{err}"),
                    format!("/{tol}"),
                    format!("/breach/{}", sig.name),
                ])
                .into(),
            ];
            for v in &views {
                if let ContainerLike::View(v) = v {
                    plots.push(v.blueprint_path());
                }
            }
            rows.push(Vertical::new(views).with_name(sig.name.clone()).into());
        }
        (!rows.is_empty()).then(|| Tabs::new(rows).with_name(name).into())
    };
    for (k, j) in joints.iter().enumerate() {
        if let Some(c) = group(&|s: &SignalSpec| s.joint == Some(k), j.clone()) {
            tabs.push(c);
        }
    }
    if let Some(c) = group(&|s: &SignalSpec| s.joint.is_none(), "whole robot".into()) {
        tabs.push(c);
    }
    let side = Vertical::new([
        Spatial3DView::new(
            "both robots: MuJoCo solid orange, bond graph blue ghost; grey: the box both sweep; floor grid 0.1 m at z = 0; axes x red, y green, z blue",
        )
        .with_origin("/world")
        .into(),
        TextDocumentView::new("verdict and provenance")
            .with_origin("/verdict")
            .into(),
    ]);
    // The side and time panels start collapsed (a click opens them; the
    // collapsed time panel keeps the play bar): the plots get the room.
    let bp = Blueprint::new(
        Horizontal::new([Tabs::new(tabs).with_name("joints").into(), side.into()])
            .with_column_shares([3.0, 2.0]),
    )
    .with_auto_views(false)
    .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
    .with_time_panel(TimePanel::new().with_state(PanelState::Collapsed));
    (bp, plots)
}

/// Sends `bp` to `rec` with the legend of each view in `hidden_legends`
/// switched off. Rerun 0.36's Rust blueprint API sets no view property of
/// a time-series view (its Python API does: `PlotLegend`), so the
/// blueprint is sent to a scratch stream first, and the properties are
/// logged in a blueprint stream of their own and moved into the
/// blueprint's store (`LogMsg::set_store_id`), at the path the viewer
/// reads them from (`<view>/PlotLegend`, as rerun's own property writer
/// logs them), before the command that activates it.
fn send_blueprint(
    rec: &rerun::RecordingStream,
    bp: rerun::blueprint::Blueprint,
    hidden_legends: &[rerun::EntityPath],
) -> Result<(), Box<dyn std::error::Error>> {
    use rerun::external::re_sdk_types::blueprint::archetypes::PlotLegend;
    use rerun::log::LogMsg;
    let (scratch, storage) = rerun::RecordingStreamBuilder::new("armbond").memory()?;
    bp.send(&scratch, rerun::blueprint::BlueprintActivation::default())?;
    let mut blueprint = Vec::new();
    let mut activation = None;
    for m in storage.take() {
        match m {
            LogMsg::BlueprintActivationCommand(c) => activation = Some(c),
            m if m.store_id().kind() == rerun::StoreKind::Blueprint => blueprint.push(m),
            _ => {}
        }
    }
    let activation = activation.ok_or("rerun sent a blueprint without its activation")?;
    let (props, prop_storage) = rerun::RecordingStreamBuilder::new("armbond")
        .blueprint()
        .memory()?;
    props.set_time_sequence("blueprint", 0);
    for view in hidden_legends {
        props.log(
            format!("{view}/PlotLegend"),
            &PlotLegend::new().with_visible(false),
        )?;
    }
    for mut m in prop_storage.take() {
        if let LogMsg::ArrowMsg(..) = m {
            m.set_store_id(activation.blueprint_id.clone());
            blueprint.push(m);
        }
    }
    rec.send_blueprint(blueprint, activation);
    Ok(())
}

/// A recording rate that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RateError {
    /// Not a positive number.
    #[error("the recording rate must be positive, got {0} Hz")]
    NotPositive(f64),
    /// Above one sample per step.
    #[error(
        "the recording rate {log_hz} Hz is above the simulation rate of {rate} Hz (one sample per step is the most a recording holds)"
    )]
    AboveSimulation {
        /// The rate asked for, Hz.
        log_hz: f64,
        /// The simulation's, Hz.
        rate: f64,
    },
    /// A motion's recording would hold more values than the budget.
    #[error("{0}")]
    Budget(#[source] crate::run::budget::Exceeded),
}

/// Refuses a recording rate `log_hz` above the scenario's simulation rate
/// (a recording holds at most one sample per step) or one whose longest
/// motion would record more values than the budget, with the numbers.
pub fn check_rate(
    scenario: &super::scenario::Scenario,
    log_hz: f64,
    budget: &crate::run::Budget,
) -> Result<(), RateError> {
    if !(log_hz.is_finite() && log_hz > 0.0) {
        return Err(RateError::NotPositive(log_hz));
    }
    let rate = 1.0 / scenario.options().timestep;
    if log_hz > rate * (1.0 + 1e-9) {
        return Err(RateError::AboveSimulation { log_hz, rate });
    }
    let signals = super::compare::signals(scenario.trusted()).len();
    for (name, t) in scenario.motions() {
        let values = t.duration() * log_hz * 3.0 * signals as f64;
        budget
            .check(crate::run::budget::Kind::RecordedValues, values, || {
                format!(
                    "recording motion `{name}` of {} ({} s x {log_hz} Hz x 3 x {signals} signals)",
                    scenario.name(),
                    t.duration()
                )
            })
            .map_err(RateError::Budget)?;
    }
    Ok(())
}

/// Writes one case's recording: signals every `every` samples, with the
/// blueprint the viewer opens on.
pub fn write_case(
    path: &Path,
    summary: &CaseSummary<'_>,
    shape: &RobotShape<'_>,
    signals: &[SignalSpec],
    mujoco: &[Sample],
    bondgraph: &[Sample],
    every: usize,
) -> Result<(), RecordError> {
    let fail = |message: String| RecordError {
        path: crate::output::as_published(path),
        message,
    };
    if summary.tolerances.len() != signals.len() {
        return Err(fail(format!(
            "{} tolerances for {} signals",
            summary.tolerances.len(),
            signals.len()
        )));
    }
    let joints = shape.robot.joint_names();
    recording(path, summary.name, |rec| {
        let (bp, plots) = blueprint(signals, &joints);
        send_blueprint(rec, bp, &plots)?;
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        rec.log_static(
            "verdict",
            &rerun::TextDocument::from_markdown(format!(
                "# {}\n\n**{}**\n\n{}",
                markdown_literal(summary.name),
                markdown_literal(&summary.verdict),
                summary.provenance
            )),
        )?;
        for (engine, color) in [("mujoco", [230, 120, 30]), ("bondgraph", [40, 120, 230])] {
            for sig in signals {
                rec.log_static(
                    format!("{engine}/{}", sig.name),
                    &rerun::SeriesLines::new()
                        .with_colors([color])
                        // The viewer draws `/mujoco` over `/bondgraph`: a thin
                        // MuJoCo line on a wide bond-graph one, so identical
                        // curves both show.
                        .with_widths([if engine == "mujoco" { 1.5 } else { 4.0 }])
                        .with_names([format!("{engine} {} ({})", sig.name, sig.unit)]),
                )?;
            }
        }
        for (sig, &(tol, rel, breach)) in signals.iter().zip(&summary.tolerances) {
            let [_, _, err, up] = paths(sig);
            rec.log_static(
                err,
                &rerun::SeriesLines::new()
                    .with_colors([[200, 30, 30]])
                    .with_names([format!("log10 |bond graph - MuJoCo| ({})", sig.unit)]),
            )?;
            let band = if rel > 0.0 {
                format!("{tol:e} {} + {rel:e} x |MuJoCo|", sig.unit)
            } else {
                format!("{tol:e} {}", sig.unit)
            };
            rec.log_static(
                up.as_str(),
                &rerun::SeriesLines::new()
                    .with_colors([[120, 120, 120]])
                    .with_names([format!("log10 tolerance {band}")]),
            )?;
            let at = |run: &'_ [Sample], t: f64| run.iter().find(|s| s.t >= t).cloned();
            if let Some(t) = breach
                && let (Some(a), Some(b)) = (at(mujoco, t), at(bondgraph, t))
            {
                rec.set_duration_secs("sim_time", a.t);
                rec.log(
                    format!("breach/{}", sig.name),
                    &rerun::SeriesPoints::new()
                        .with_colors([[200, 30, 30]])
                        .with_marker_sizes([6.0])
                        .with_names([format!("first breach of {}", sig.name)]),
                )?;
                rec.log(
                    format!("breach/{}", sig.name),
                    &rerun::Scalars::new([log_magnitude(sig.value(&b) - sig.value(&a))]),
                )?;
            }
        }
        let n = mujoco.len().min(bondgraph.len());
        let logged: Vec<usize> = (0..n).filter(|&k| k % every == 0 || k + 1 == n).collect();
        // The series go as columns, one chunk per entity, not a message per
        // value.
        let times = || {
            rerun::TimeColumn::new_duration_secs("sim_time", logged.iter().map(|&k| mujoco[k].t))
        };
        for (sig, &(tol, rel, _)) in signals.iter().zip(&summary.tolerances) {
            let value = sig.getter();
            let [mj, bg, err, up] = paths(sig);
            let va: Vec<f64> = logged.iter().map(|&k| value(&mujoco[k])).collect();
            let vb: Vec<f64> = logged.iter().map(|&k| value(&bondgraph[k])).collect();
            let diff: Vec<f64> = va
                .iter()
                .zip(&vb)
                .map(|(a, b)| log_magnitude(b - a))
                .collect();
            // The tolerance follows the trusted value where it has a
            // relative part.
            let upper: Vec<f64> = va
                .iter()
                .map(|&a| log_magnitude(super::compare::allowed(tol, rel, a)))
                .collect();
            for (path, values) in [(mj, va), (bg, vb), (err, diff), (up, upper)] {
                rec.send_columns(
                    path,
                    [times()],
                    rerun::Scalars::new(values).columns_of_unit_batches()?,
                )?;
            }
        }
        // The box swept by both robots over the run, drawn faint and
        // static: the viewer's default eye frames the scene's bounds, so the
        // 3D view opens on the whole motion, not on the first pose only.
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for &k in &logged {
            for s in [&mujoco[k], &bondgraph[k]] {
                let (segs, loads) = shape.segments(&s.q);
                let points = segs
                    .iter()
                    .flat_map(|(a, b, _)| [a, b])
                    .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                    .chain(loads);
                for p in points.filter(|p| p.iter().all(|v| v.is_finite())) {
                    for i in 0..3 {
                        lo[i] = lo[i].min(p[i]);
                        hi[i] = hi[i].max(p[i]);
                    }
                }
            }
        }
        if lo.iter().zip(&hi).all(|(l, h)| l <= h) {
            // A margin of a capsule's radius and a load's sphere.
            let margin = 0.05;
            rec.log_static(
                "world/swept_box",
                &rerun::Boxes3D::from_mins_and_sizes(
                    [[lo[0] - margin, lo[1] - margin, lo[2] - margin]],
                    [[
                        hi[0] - lo[0] + 2.0 * margin,
                        hi[1] - lo[1] + 2.0 * margin,
                        hi[2] - lo[2] + 2.0 * margin,
                    ]],
                )
                .with_colors([rerun::Color::from_unmultiplied_rgba(120, 120, 120, 90)])
                .with_radii([0.002]),
            )?;
            ground(rec, lo, hi, margin)?;
        }
        for &k in &logged {
            let (a, b) = (&mujoco[k], &bondgraph[k]);
            rec.set_duration_secs("sim_time", a.t);
            // Both robots in one place: MuJoCo's solid and thin, the bond
            // graph's a wider translucent ghost around it, so where they
            // coincide both show (an orange core in a blue sleeve), and
            // where they part, the engines disagree.
            for (engine, s, color, scale) in [
                ("mujoco", a, rerun::Color::from_rgb(230, 120, 30), 1.0),
                (
                    "bondgraph",
                    b,
                    rerun::Color::from_unmultiplied_rgba(40, 120, 230, 90),
                    GHOST_SCALE,
                ),
            ] {
                let (mut segs, loads) = shape.segments(&s.q);
                for seg in &mut segs {
                    seg.2 *= scale;
                }
                rec.log(format!("world/{engine}/links"), &capsules(&segs, color))?;
                if !loads.is_empty() {
                    // Spheres as meshes (points are drawn opaque), so the
                    // ghost's stay translucent.
                    let radii = vec![0.03 * scale; loads.len()];
                    rec.log(
                        format!("world/{engine}/loads"),
                        &rerun::Ellipsoids3D::from_centers_and_radii(loads, radii)
                            .with_fill_mode(rerun::FillMode::Solid)
                            .with_colors([color]),
                    )?;
                }
            }
        }
        Ok(())
    })
}

/// How much wider the bond graph's translucent robot is drawn than
/// MuJoCo's solid one.
const GHOST_SCALE: f32 = 1.8;

/// Spacing of the floor grid, m.
const GRID_SPACING: f32 = 0.1;

/// A floor grid at z = 0 under the box `lo`..`hi` both robots sweep (grown
/// by `margin`, and to the world origin), and the world axes at the
/// origin (x red, y green, z blue, 0.2 m): static, so the 3D view shows
/// where the robot stands and which way is up. At most about 2,000 grid
/// lines: the spacing grows for a robot tens of metres across.
fn ground(
    rec: &rerun::RecordingStream,
    lo: [f32; 3],
    hi: [f32; 3],
    margin: f32,
) -> rerun::RecordingStreamResult<()> {
    rec.log_static(
        "world/floor",
        &rerun::LineStrips3D::new(grid_lines(lo, hi, margin).1)
            .with_colors([rerun::Color::from_unmultiplied_rgba(90, 90, 90, 140)])
            .with_radii([0.001]),
    )?;
    rec.log_static(
        "world/axes",
        &rerun::Arrows3D::from_vectors([[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.2]])
            .with_colors([
                rerun::Color::from_rgb(220, 40, 40),
                rerun::Color::from_rgb(40, 180, 40),
                rerun::Color::from_rgb(40, 80, 220),
            ])
            .with_radii([0.004]),
    )
}

/// Most grid cells along one side of the floor before the spacing grows
/// tenfold.
const MAX_GRID_CELLS: f32 = 1000.0;

/// The floor grid of [`ground`]: its spacing and its lines (each a
/// two-point strip at z = 0), `O(cells along x + along y)`, at most
/// `2 (MAX_GRID_CELLS + 2)` lines.
fn grid_lines(lo: [f32; 3], hi: [f32; 3], margin: f32) -> (f32, Vec<[[f32; 3]; 2]>) {
    let (x0, x1) = ((lo[0] - margin).min(0.0), (hi[0] + margin).max(0.0));
    let (y0, y1) = ((lo[1] - margin).min(0.0), (hi[1] + margin).max(0.0));
    let mut step = GRID_SPACING;
    while ((x1 - x0) / step).max((y1 - y0) / step) > MAX_GRID_CELLS {
        step *= 10.0;
    }
    let (i0, i1) = ((x0 / step).floor() as i64, (x1 / step).ceil() as i64);
    let (j0, j1) = ((y0 / step).floor() as i64, (y1 / step).ceil() as i64);
    let (xa, xb) = (i0 as f32 * step, i1 as f32 * step);
    let (ya, yb) = (j0 as f32 * step, j1 as f32 * step);
    let strips: Vec<[[f32; 3]; 2]> = (i0..=i1)
        .map(|i| [[i as f32 * step, ya, 0.0], [i as f32 * step, yb, 0.0]])
        .chain((j0..=j1).map(|j| [[xa, j as f32 * step, 0.0], [xb, j as f32 * step, 0.0]]))
        .collect();
    (step, strips)
}

/// Records `name` in memory, lets `log` write it, and writes the file at
/// `path` only when `log` succeeded ([`crate::output::write_atomic`]: a
/// temporary beside it, renamed into place), so no half-written recording
/// is ever under the final name. The bytes are those rerun's file sink
/// writes (one encoder, the same blueprint messages); writing them here
/// makes a failed write the operating system's error with the file's name
/// ("No space left on device"), where rerun's writer thread reported only
/// that it "shut down prematurely". A recording is held whole until it is
/// written: its size, megabytes for a case.
fn recording(
    path: &Path,
    name: &str,
    log: impl FnOnce(&rerun::RecordingStream) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), RecordError> {
    let fail = |message: String| RecordError {
        path: crate::output::as_published(path),
        message,
    };
    let (rec, storage) = rerun::RecordingStreamBuilder::new("armbond")
        .recording_name(name)
        .memory()
        .map_err(|e| fail(e.to_string()))?;
    let bytes = log(&rec)
        .and_then(|()| Ok(rec.flush_blocking()?))
        .and_then(|()| Ok(storage.drain_as_bytes()?))
        .map_err(|e| fail(e.to_string()))?;
    drop(rec);
    crate::output::write_atomic(path, &bytes).map_err(|e| fail(e.source.to_string()))
}

/// Writes a bond graph's run on its own (`armbond graph --simulate --rrd`)
/// as a recording: one time series per column of `series` (named with its
/// unit) under `/state`, `/effort`, `/flow` and `/energy`, and a blueprint
/// with one view per group.
pub fn record_series(
    series: &crate::bondgraph::simulate::Series,
    name: &str,
    path: &Path,
) -> Result<(), RecordError> {
    use rerun::blueprint::{Blueprint, Tabs, TimeSeriesView};
    // Each column's entity: its group and its name within it.
    let entity = |c: &crate::bondgraph::simulate::Column| -> Option<String> {
        let (prefix, rest) = c.name.split_once('.')?;
        let group = match prefix {
            "state" => "state",
            "e" => "effort",
            "f" => "flow",
            _ => "energy",
        };
        Some(match group {
            "energy" => format!("energy/{prefix}/{rest}"),
            _ => format!("{group}/{rest}"),
        })
    };
    recording(path, name, |rec| {
        let views = ["state", "effort", "flow", "energy"].map(|g| {
            TimeSeriesView::new(match g {
                "state" => "states",
                "effort" => "efforts",
                "flow" => "flows",
                _ => "energy: supplied, dissipated, stored (J)",
            })
            .with_origin(format!("/{g}"))
            .into()
        });
        Blueprint::new(Tabs::new(views))
            .with_auto_views(false)
            .send(rec, rerun::blueprint::BlueprintActivation::default())?;
        let times =
            || rerun::TimeColumn::new_duration_secs("sim_time", series.rows.iter().map(|r| r[0]));
        for (k, c) in series.columns.iter().enumerate() {
            let Some(path) = entity(c) else { continue };
            rec.log_static(
                path.as_str(),
                &rerun::SeriesLines::new().with_names([format!("{} ({})", c.name, c.unit)]),
            )?;
            let values: Vec<f64> = series.rows.iter().map(|r| r[k]).collect();
            rec.send_columns(
                path.as_str(),
                [times()],
                rerun::Scalars::new(values).columns_of_unit_batches()?,
            )?;
        }
        Ok(())
    })
}

/// Why a case's files could not be written.
#[derive(Debug, thiserror::Error)]
pub enum CaseFilesError {
    /// The recording.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The plot.
    #[error(transparent)]
    Plot(#[from] super::plot::PlotError),
}

/// Writes a verified case's files: its recording at `rrd` logged at
/// `log_hz`, and its torque and power plot at `png`; `None` writes nothing
/// of that kind. The paths are a run's staged ones, so cases can write in
/// parallel and publish together.
pub fn write_case_files(
    scenario: &super::scenario::Scenario,
    r: &super::verify::CaseResult,
    traces: &super::verify::Traces,
    rrd: Option<&Path>,
    png: Option<&Path>,
    log_hz: f64,
) -> Result<(), CaseFilesError> {
    if let Some(path) = rrd {
        let every = ((1.0 / log_hz) / scenario.options().timestep)
            .round()
            .max(1.0) as usize;
        let shape = RobotShape {
            robot: scenario.trusted(),
        };
        let specs = super::compare::signals(scenario.trusted());
        write_case(
            path,
            &CaseSummary::of(r, &specs, scenario.options(), scenario.setup().mujoco),
            &shape,
            &specs,
            &traces.mujoco,
            &traces.bondgraph,
            every,
        )?;
    }
    if let Some(path) = png {
        super::plot::case_plot(
            path,
            &r.name,
            &scenario.trusted().joint_names(),
            &traces.mujoco,
            &traces.bondgraph,
            [r.band("tau"), r.band("p")],
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{
        GRID_SPACING, LOG_ZERO, MAX_GRID_CELLS, grid_lines, log_magnitude, markdown_literal,
    };

    #[test]
    fn the_floor_grid_coarsens_past_its_cell_limit_at_the_limit() {
        // 0.1 m spacing up to 1,000 cells a side (100 m here, the box from
        // the origin); one cell more and it is 1 m.
        let (step, lines) = grid_lines([0.0; 3], [100.0, 1.0, 1.0], 0.0);
        assert_eq!(step, GRID_SPACING);
        assert!(
            lines.len() <= 2 * (MAX_GRID_CELLS as usize + 2),
            "{}",
            lines.len()
        );
        let (step, lines) = grid_lines([0.0; 3], [100.2, 1.0, 1.0], 0.0);
        assert_eq!(step, 10.0 * GRID_SPACING);
        assert!(
            lines.len() <= 2 * (MAX_GRID_CELLS as usize + 2),
            "{}",
            lines.len()
        );
        // A robot 1e6 m across still gets at most that many lines.
        let (_, lines) = grid_lines([-5e5, -5e5, 0.0], [5e5, 5e5, 1.0], 0.05);
        assert!(
            lines.len() <= 2 * (MAX_GRID_CELLS as usize + 2),
            "{}",
            lines.len()
        );
        // The grid covers the box and the origin.
        let (_, lines) = grid_lines([0.3, 0.4, 0.0], [0.6, 0.9, 0.5], 0.05);
        let xs: Vec<f32> = lines.iter().flat_map(|l| [l[0][0], l[1][0]]).collect();
        let ys: Vec<f32> = lines.iter().flat_map(|l| [l[0][1], l[1][1]]).collect();
        let (xmin, xmax) = xs
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let (ymin, ymax) = ys
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &y| (a.min(y), b.max(y)));
        assert!(
            xmin <= 0.0 && xmax >= 0.65 && ymin <= 0.0 && ymax >= 0.95,
            "{xmin} {xmax} {ymin} {ymax}"
        );
    }

    #[test]
    fn log_magnitudes_floor_zero_and_keep_nan() {
        assert_eq!(log_magnitude(0.0), LOG_ZERO);
        assert_eq!(log_magnitude(-1e-30), LOG_ZERO);
        assert_eq!(log_magnitude(-1e-3), -3.0);
        assert!(log_magnitude(f64::NAN).is_nan());
    }

    #[test]
    fn a_verdict_and_a_name_are_escaped_so_markdown_shows_them_as_written() {
        assert_eq!(
            markdown_literal("pass*: q.panda_finger_joint1 `x` [1] <b> #2 a|b ~c \\"),
            "pass\\*: q.panda\\_finger\\_joint1 \\`x\\` \\[1\\] \\<b\\> \\#2 a\\|b \\~c \\\\"
        );
        assert_eq!(markdown_literal("plain text, 1.5 s"), "plain text, 1.5 s");
    }
}

//! PNG plots: output torque and power of both joints against time for both
//! engines (as in the paper's Figure 6), and their differences.
//!
//! Text needs a TrueType font: DejaVu Sans from Debian's `fonts-dejavu-core`
//! (`scripts/setup.sh` installs it), read once per process.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::combinators::BindKeyPoints;
use plotters::prelude::*;

use super::engine::Sample;

/// Where the font is read from.
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// An error drawing or writing a plot.
#[derive(Debug, thiserror::Error)]
#[error("cannot write plot {path}: {message}")]
pub struct PlotError {
    /// The file.
    pub path: std::path::PathBuf,
    /// Why.
    pub message: String,
}

fn font_ready() -> Result<(), String> {
    static READY: OnceLock<Result<(), String>> = OnceLock::new();
    READY
        .get_or_init(|| {
            let bytes = std::fs::read(FONT_PATH).map_err(|e| {
                format!("font {FONT_PATH}: {e} (install fonts-dejavu-core; scripts/setup.sh does)")
            })?;
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| format!("font {FONT_PATH} is not a usable TrueType font"))
        })
        .clone()
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A 2-pixel line.
    Line,
    /// A 6-pixel pale band, for a reference another series is drawn over
    /// (the bond graph under MuJoCo's thin line: both stay visible where
    /// they agree).
    Band,
    /// A 1-pixel line, drawn over a band.
    Thin,
    /// A 2-pixel line with a dot at every point (few points, e.g. a sweep).
    Markers,
}

/// A named, coloured series of (x, value) points.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// How it is drawn.
    pub style: Style,
}

impl Series {
    /// A series drawn as a line.
    pub fn line(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.into(),
            color,
            points,
            style: Style::Line,
        }
    }

    /// The same series in another style.
    pub fn styled(self, style: Style) -> Series {
        Series { style, ..self }
    }
}

/// One panel: named series of (x, value).
pub struct Panel {
    /// Title.
    pub title: String,
    /// X-axis label, with its unit.
    pub x_label: String,
    /// Y-axis label, with its unit.
    pub y_label: String,
    /// The series, drawn in order (later ones on top).
    pub series: Vec<Series>,
    /// Draw `|value|` on a log axis (floored at [`LOG_FLOOR`]): for
    /// differences beside their tolerance, orders of magnitude apart.
    pub log_y: bool,
}

/// The smallest magnitude a log panel shows; exact zeros sit on it.
pub const LOG_FLOOR: f64 = 1e-18;

/// A y-axis tick: plain decimals from 1e-3 to 1e4 (at most 4 significant
/// digits, trailing zeros dropped), scientific notation outside, `0` for 0.
pub fn tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || a < 1e-300 {
        return "0".into();
    }
    if (1e-3..1e4).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s
        };
        if s == "-0" { "0".into() } else { s }
    } else {
        format!("{v:.2e}")
    }
}

/// Draws a PNG with `paint` into a temporary file beside `path` and renames
/// it into place: no half-written plot under the final name.
fn write_png(
    path: &Path,
    paint: impl FnOnce(&Path) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), PlotError> {
    let fail = |message: String| PlotError {
        path: crate::output::as_published(path),
        message,
    };
    font_ready().map_err(fail)?;
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| fail(e.to_string()))?;
    }
    let tmp = crate::output::temp_path(path).map_err(|e| fail(e.to_string()))?;
    match paint(&tmp) {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| fail(e.to_string())),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(fail(e.to_string()))
        }
    }
}

/// Draws panels stacked vertically into a PNG (written atomically).
pub fn draw(path: &Path, caption: &str, panels: &[Panel]) -> Result<(), PlotError> {
    write_png(path, |tmp| {
        let height = 60 + 300 * panels.len() as u32;
        let root = BitMapBackend::new(tmp, (1100, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(caption, ("sans-serif", 22))?;
        for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
            let (mut t0, mut t1, mut y0, mut y1) = (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
            let map = |y: f64| {
                if panel.log_y {
                    y.abs().max(LOG_FLOOR).log10()
                } else {
                    y
                }
            };
            for series in &panel.series {
                for &(t, y) in &series.points {
                    let y = map(y);
                    if y.is_finite() {
                        t0 = t0.min(t);
                        t1 = t1.max(t);
                        y0 = y0.min(y);
                        y1 = y1.max(y);
                    }
                }
            }
            if t1.partial_cmp(&t0) != Some(std::cmp::Ordering::Greater) {
                (t0, t1) = (0.0, 1.0);
            }
            let pad = ((y1 - y0).abs() * 0.05).max(1e-15);
            if y1.partial_cmp(&y0) != Some(std::cmp::Ordering::Greater) {
                (y0, y1) = (y0 - 1.0, y0 + 1.0);
            }
            // The legend sits right of the data, in a margin of its own,
            // not over the curves.
            let legend_room = (t1 - t0) * 0.28;
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(80)
                .build_cartesian_2d(t0..t1 + legend_room, (y0 - pad)..(y1 + pad))?;
            chart
                .configure_mesh()
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .x_label_formatter(&|v| if *v <= t1 { tick(*v) } else { String::new() })
                .y_label_formatter(&|v| {
                    if !panel.log_y {
                        tick(*v)
                    } else if (v - v.round()).abs() < 1e-6 {
                        // Decades only: 1e-12, not 3.16e-12.
                        format!("1e{}", v.round())
                    } else {
                        String::new()
                    }
                })
                .draw()?;
            for series in &panel.series {
                let c = series.color;
                let (style, legend) = match series.style {
                    Style::Line | Style::Markers => (c.stroke_width(2), c.stroke_width(2)),
                    Style::Band => (c.mix(0.45).stroke_width(6), c.mix(0.45).stroke_width(6)),
                    Style::Thin => (c.stroke_width(1), c.stroke_width(2)),
                };
                let points: Vec<(f64, f64)> =
                    series.points.iter().map(|&(t, y)| (t, map(y))).collect();
                chart
                    .draw_series(LineSeries::new(points.iter().copied(), style))?
                    .label(series.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], legend));
                if series.style == Style::Markers {
                    chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
                }
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .draw()?;
        }
        root.present()?;
        Ok(())
    })
}

/// Per joint: (MuJoCo, bond graph) colours, cycling.
const PALETTE: [(RGBColor, RGBColor); 6] = [
    (RGBColor(230, 120, 30), RGBColor(40, 120, 230)),
    (RGBColor(160, 60, 0), RGBColor(0, 50, 140)),
    (RGBColor(200, 40, 120), RGBColor(20, 150, 90)),
    (RGBColor(120, 20, 80), RGBColor(0, 90, 50)),
    (RGBColor(200, 170, 0), RGBColor(110, 60, 190)),
    (RGBColor(130, 110, 0), RGBColor(60, 20, 120)),
];

fn colours(k: usize) -> (RGBColor, RGBColor) {
    PALETTE[k % PALETTE.len()]
}

/// Per joint in a difference panel: one distinct hue each, cycling.
const DISTINCT: [RGBColor; 6] = [
    RGBColor(40, 120, 230),
    RGBColor(230, 120, 30),
    RGBColor(20, 150, 90),
    RGBColor(200, 40, 120),
    RGBColor(110, 60, 190),
    RGBColor(150, 130, 0),
];

/// Every joint of one quantity from both engines.
fn both_engines(
    joints: &[String],
    mujoco: &[Sample],
    bondgraph: &[Sample],
    every: usize,
    f: fn(&Sample, usize) -> f64,
) -> Vec<Series> {
    let line = |s: &[Sample], k: usize| {
        s.iter()
            .step_by(every.max(1))
            .map(|x| (x.t, f(x, k)))
            .collect()
    };
    // The bond graph as a pale band, MuJoCo as a thin line over it: where
    // they agree (to round-off) both stay visible.
    let mut v = Vec::with_capacity(2 * joints.len());
    for (k, j) in joints.iter().enumerate() {
        let (mj, bg) = colours(k);
        v.push(Series::line(format!("bond graph {j}"), bg, line(bondgraph, k)).styled(Style::Band));
        v.push(Series::line(format!("MuJoCo {j}"), mj, line(mujoco, k)).styled(Style::Thin));
    }
    v
}

/// A tolerance drawn under a difference panel: `abs + rel x |MuJoCo|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Absolute floor.
    pub abs: f64,
    /// Relative part.
    pub rel: f64,
}

/// The torque / power / difference plot of one verification case, for
/// joints with these names: both engines overlaid, and each joint's
/// `|bond graph - MuJoCo|` on a log axis under its tolerance (`tau`,
/// `p`), so the margin reads in orders of magnitude.
pub fn case_plot(
    path: &Path,
    case_name: &str,
    joints: &[String],
    mujoco: &[Sample],
    bondgraph: &[Sample],
    tolerance: [Band; 2],
) -> Result<(), PlotError> {
    let every = (mujoco.len() / 2000).max(1);
    let diff = |k: usize, f: fn(&Sample, usize) -> f64| -> Vec<(f64, f64)> {
        mujoco
            .iter()
            .zip(bondgraph)
            .step_by(every)
            .map(|(a, b)| (a.t, f(b, k) - f(a, k)))
            .collect()
    };
    // The tolerance at each sample, at the largest trusted value over the
    // joints (the loosest of the joints' own bands).
    let band = |b: Band, f: fn(&Sample, usize) -> f64| -> Vec<(f64, f64)> {
        mujoco
            .iter()
            .step_by(every)
            .map(|a| {
                let m = (0..joints.len()).map(|k| f(a, k).abs()).fold(0.0, f64::max);
                (a.t, super::compare::allowed(b.abs, b.rel, m))
            })
            .collect()
    };
    let label = |b: Band, unit: &str| {
        if b.rel > 0.0 {
            format!("tolerance {} {unit} + {:e} |MuJoCo|", tick(b.abs), b.rel)
        } else {
            format!("tolerance {} {unit}", tick(b.abs))
        }
    };
    let grey = RGBColor(120, 120, 120);
    let [tol_tau, tol_p] = tolerance;
    let mut d_tau = vec![
        Series::line(label(tol_tau, "N m"), grey, band(tol_tau, |s, k| s.tau[k]))
            .styled(Style::Band),
    ];
    let mut d_p =
        vec![Series::line(label(tol_p, "W"), grey, band(tol_p, |s, k| s.p[k])).styled(Style::Band)];
    for (k, j) in joints.iter().enumerate() {
        let c = DISTINCT[k % DISTINCT.len()];
        // Round-off zigzags over decades: 1-pixel lines (a wide line's
        // miter joins spike far past the data at each reversal).
        d_tau.push(Series::line(j.clone(), c, diff(k, |s, k| s.tau[k])).styled(Style::Thin));
        d_p.push(Series::line(j.clone(), c, diff(k, |s, k| s.p[k])).styled(Style::Thin));
    }
    let panels = [
        Panel {
            title: "torque on the link".into(),
            x_label: "t (s)".into(),
            y_label: "tau (N m)".into(),
            series: both_engines(joints, mujoco, bondgraph, every, |s, k| s.tau[k]),
            log_y: false,
        },
        Panel {
            title: "torque difference |bond graph - MuJoCo| and its tolerance".into(),
            x_label: "t (s)".into(),
            y_label: "|d tau| (N m, log)".into(),
            series: d_tau,
            log_y: true,
        },
        Panel {
            title: "joint output power (tau * qd)".into(),
            x_label: "t (s)".into(),
            y_label: "P (W)".into(),
            series: both_engines(joints, mujoco, bondgraph, every, |s, k| s.p[k]),
            log_y: false,
        },
        Panel {
            title: "power difference |bond graph - MuJoCo| and its tolerance".into(),
            x_label: "t (s)".into(),
            y_label: "|d P| (W, log)".into(),
            series: d_p,
            log_y: true,
        },
    ];
    draw(path, case_name, &panels)
}

/// The scaling study: time per step against the number of links, one line
/// per engine or form (its label carrying its fitted exponent), log-log.
pub fn scaling_plot(
    path: &Path,
    caption: &str,
    lines: &[(String, Vec<(usize, f64)>)],
) -> Result<(), PlotError> {
    let points = || lines.iter().flat_map(|(_, pts)| pts.iter().copied());
    if points().next().is_none() {
        return Err(PlotError {
            path: crate::output::as_published(path),
            message: "no rows to plot".into(),
        });
    }
    write_png(path, |tmp| {
        let root = BitMapBackend::new(tmp, (900, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let n0 = points().map(|r| r.0).min().unwrap_or(1) as f64;
        let n1 = points().map(|r| r.0).max().unwrap_or(2) as f64;
        let (t0, t1) = points().fold((f64::INFINITY, 0.0f64), |(a, b), (_, t)| {
            (a.min(t), b.max(t))
        });
        let mut ns: Vec<f64> = points().map(|r| r.0 as f64).collect();
        ns.sort_by(f64::total_cmp);
        ns.dedup();
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(
                // A tick at each chain length measured.
                (n0 / 1.2..n1 * 1.2).log_scale().with_key_points(ns),
                (t0 / 1.5..t1 * 1.5).log_scale(),
            )?;
        chart
            .configure_mesh()
            .x_desc("links in the chain, n")
            .y_desc("time per RK4 step, us")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v}"))
            .draw()?;
        let colors = [
            RGBColor(230, 120, 30),
            RGBColor(40, 120, 230),
            RGBColor(30, 160, 80),
            RGBColor(150, 60, 170),
        ];
        for (k, (label, pts)) in lines.iter().enumerate() {
            let c = colors[k % colors.len()];
            let pts: Vec<(f64, f64)> = pts.iter().map(|&(n, t)| (n as f64, t)).collect();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    })
}

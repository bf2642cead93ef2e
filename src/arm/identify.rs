//! Parameter identification against the paper's measurements (its stated
//! future work): the joint friction the paper neglects, and the start angle
//! of joint V's stroke that the paper does not give, fitted to the measured
//! effective output power of two load modes and tested on the third.
//!
//! The model of the measurement: each joint moves alone through its stroke;
//! the measured effective power (Table 5's Pea, Section 3.5) is compared with
//! the bond graph's mean output power `tau * qdot` over the steady window.
//! Joint V's mean power depends on where its 180 degree stroke starts (the
//! work against gravity over the stroke) and on viscous friction `b5`;
//! joint VI's full turn does no net work against gravity, so only `b6` is
//! fitted there. Viscous friction is a joint damping in both engines
//! (MuJoCo `damping`, bond-graph R on the joint junction), so `verify` runs
//! with it.

use rayon::prelude::*;
use serde::Serialize;

use super::motions::Motion;
use super::paper::{EFFICIENCY, MEASURED, relative_error, steady_window};
use super::params::{ArmParams, Integrator, LoadMode};
use super::report::mean_in;
use crate::harness::verify::VerifyError;
use crate::run::RunContext;

/// Section 3.5's ranges over the measurement groups (min, max), W: standby
/// per mode; working power per mode and joint.
pub const STANDBY_RANGE: [(f64, f64); 3] = [(5.295, 5.326), (5.355, 5.37), (5.345, 5.435)];
/// Working power ranges per mode (rows) and joint (V, VI).
pub const WORKING_RANGE: [[(f64, f64); 2]; 3] = [
    [(15.428, 15.474), (10.432, 10.492)],
    [(15.674, 15.749), (10.587, 10.645)],
    [(15.867, 15.950), (10.681, 11.004)],
];

/// The measured effective power and its range over the groups, W.
pub fn measured_pea(mode: usize, joint: usize) -> (f64, f64, f64) {
    let w = MEASURED.working[mode][joint];
    let s = MEASURED.standby[mode];
    let (wl, wh) = WORKING_RANGE[mode][joint];
    let (sl, sh) = STANDBY_RANGE[mode];
    (
        EFFICIENCY * (w - s),
        EFFICIENCY * (wl - sh),
        EFFICIENCY * (wh - sl),
    )
}

/// Mean output power of `joint` moving alone, and mean `qdot^2`, over the steady window.
fn steady_power(
    p: &ArmParams,
    mode: LoadMode,
    joint: usize,
    ctx: &RunContext,
) -> Result<(f64, f64), VerifyError> {
    let motion = if joint == 0 { Motion::V } else { Motion::Vi };
    let r = super::report::run(p, mode, motion, ctx)?;
    let w = steady_window(p);
    Ok((
        mean_in(&r.bondgraph, w, |s| s.p[joint]),
        mean_in(&r.bondgraph, w, |s| s.qd[joint] * s.qd[joint]),
    ))
}

/// The fitted values for one set of measurements.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Fit {
    /// Joint V viscous friction, N m s/rad.
    pub b5: f64,
    /// Joint V stroke start, rad.
    pub start5: f64,
    /// Joint VI viscous friction, N m s/rad.
    pub b6: f64,
}

/// The identification's result.
#[derive(Debug, Clone, Serialize)]
pub struct Identification {
    /// Modes fitted.
    pub fitted_on: Vec<String>,
    /// Mode held out.
    pub tested_on: String,
    /// The fit to the average measurements.
    pub fit: Fit,
    /// Smallest and largest values over the measurement groups' ranges.
    pub range: (Fit, Fit),
    /// Held-out mode: (joint, measured Pea, predicted, Eq. 33 error %, the paper's error %).
    pub held_out: Vec<(String, f64, f64, f64, f64)>,
    /// Fitted modes: (mode, joint, measured, model after the fit).
    pub residuals: Vec<(String, String, f64, f64)>,
}

/// Parameters for identification runs: RK4 at a coarser step (4e-4 s,
/// dt*w_n = 0.46) than the default, since only means over seconds are used.
fn fast(p: &ArmParams) -> ArmParams {
    let mut q = p.clone();
    q.simulation.integrator = Integrator::Rk4;
    q.simulation.timestep = 4e-4;
    q
}

fn with(p: &ArmParams, f: &Fit) -> ArmParams {
    let mut q = p.clone();
    q.joint5.damping = f.b5;
    q.joint5.start = f.start5;
    q.joint6.damping = f.b6;
    q
}

/// Fits (b5, start5) and b6 to the effective powers `pea[mode][joint]` of two modes.
fn fit(
    p: &ArmParams,
    modes: [usize; 2],
    pea: &dyn Fn(usize, usize) -> f64,
    ctx: &RunContext,
) -> Result<Fit, VerifyError> {
    let base = fast(p);
    let lm = |m: usize| LoadMode::ALL[m];
    // Joint V: the difference between the two modes depends on the start
    // angle only (friction cancels); bisect it, then b5 from the first mode.
    let gap = |s: f64| -> Result<(f64, [(f64, f64); 2]), VerifyError> {
        let mut q = base.clone();
        q.joint5.start = s;
        q.joint5.damping = 0.0;
        let r: Vec<(f64, f64)> = modes
            .par_iter()
            .map(|&m| steady_power(&q, lm(m), 0, ctx))
            .collect::<Result<_, _>>()?;
        Ok((
            (r[1].0 - r[0].0) - (pea(modes[1], 0) - pea(modes[0], 0)),
            [r[0], r[1]],
        ))
    };
    // The model's gap is largest at a start of -90 deg (the whole lift
    // against gravity) and zero at 0 deg (a stroke symmetric about the
    // horizontal); the measured gap lies between for these data.
    let (mut lo, mut hi) = (-std::f64::consts::FRAC_PI_2, 0.0);
    let (g_lo, _) = gap(lo)?;
    let (g_hi, _) = gap(hi)?;
    let start5 = if g_lo.signum() == g_hi.signum() {
        // No root in the range: take the end that fits best.
        if g_lo.abs() < g_hi.abs() { lo } else { hi }
    } else {
        for _ in 0..30 {
            let mid = 0.5 * (lo + hi);
            let (g, _) = gap(mid)?;
            if g.signum() == g_lo.signum() {
                lo = mid
            } else {
                hi = mid
            }
        }
        0.5 * (lo + hi)
    };
    let (_, r) = gap(start5)?;
    // Mean power is P0 + b <qd^2> (the friction torque b qd times qd).
    let b5 = ((pea(modes[0], 0) - r[0].0) / r[0].1 + (pea(modes[1], 0) - r[1].0) / r[1].1) / 2.0;
    // Joint VI: least squares of P0 + b6 <qd^2> over the two modes.
    let r6: Vec<(f64, f64)> = modes
        .par_iter()
        .map(|&m| steady_power(&base, lm(m), 1, ctx))
        .collect::<Result<_, _>>()?;
    let (num, den) = modes
        .iter()
        .zip(&r6)
        .fold((0.0, 0.0), |(n, d), (&m, (p0, q2))| {
            (n + (pea(m, 1) - p0) * q2, d + q2 * q2)
        });
    Ok(Fit {
        b5: b5.max(0.0),
        start5,
        b6: (num / den).max(0.0),
    })
}

/// Fits on `fit_modes`, tests on the remaining mode.
pub fn identify(
    p: &ArmParams,
    fit_modes: [usize; 2],
    ctx: &RunContext,
) -> Result<Identification, VerifyError> {
    let test = (0..3)
        .find(|m| !fit_modes.contains(m))
        .expect("three modes");
    let central = fit(p, fit_modes, &|m, j| measured_pea(m, j).0, ctx)?;
    // Uncertainty: the fit at the corners of the measurement ranges.
    let corners: Vec<Fit> = [(1, 1), (1, 2), (2, 1), (2, 2)]
        .iter()
        .map(|&(a, b)| {
            fit(
                p,
                fit_modes,
                &|m, j| {
                    let r = measured_pea(m, j);
                    let pick = if m == fit_modes[0] { a } else { b };
                    if pick == 1 { r.1 } else { r.2 }
                },
                ctx,
            )
        })
        .collect::<Result<_, _>>()?;
    let min = |f: fn(&Fit) -> f64| corners.iter().map(f).fold(f64::INFINITY, f64::min);
    let max = |f: fn(&Fit) -> f64| corners.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let range = (
        Fit {
            b5: min(|f| f.b5),
            start5: min(|f| f.start5),
            b6: min(|f| f.b6),
        },
        Fit {
            b5: max(|f| f.b5),
            start5: max(|f| f.start5),
            b6: max(|f| f.b6),
        },
    );
    let fitted = fast(&with(p, &central));
    let paper_errors = [[1.126, 0.331], [1.258, 0.861], [2.002, 2.218]];
    let mut held_out = Vec::new();
    for j in 0..2 {
        let (pred, _) = steady_power(&fitted, LoadMode::ALL[test], j, ctx)?;
        let meas = measured_pea(test, j).0;
        held_out.push((
            ["V", "VI"][j].to_owned(),
            meas,
            pred,
            relative_error(pred, meas),
            paper_errors[test][j],
        ));
    }
    let mut residuals = Vec::new();
    for &m in &fit_modes {
        for j in 0..2 {
            let (pred, _) = steady_power(&fitted, LoadMode::ALL[m], j, ctx)?;
            residuals.push((
                LoadMode::ALL[m].name().to_owned(),
                ["V", "VI"][j].to_owned(),
                measured_pea(m, j).0,
                pred,
            ));
        }
    }
    Ok(Identification {
        fitted_on: fit_modes
            .iter()
            .map(|&m| LoadMode::ALL[m].name().to_owned())
            .collect(),
        tested_on: LoadMode::ALL[test].name().to_owned(),
        fit: central,
        range,
        held_out,
        residuals,
    })
}

/// The parameter text with the fitted values written in (damping of both
/// joints, joint V's start), each with its source.
pub fn write_into(text: &str, f: &Fit, fitted_on: &[String]) -> Option<String> {
    let modes = fitted_on.join(" and ");
    let mut out = text.to_owned();
    for (section, key, value, unit) in [
        ("[joint5]", "damping", f.b5, "N m s/rad"),
        ("[joint5]", "start", f.start5.to_degrees(), "deg"),
        ("[joint6]", "damping", f.b6, "N m s/rad"),
    ] {
        let at = out.find(section)?;
        let rel = out[at..].find(&format!("\n{key} = {{"))? + 1;
        let line_start = at + rel;
        let line_end = line_start + out[line_start..].find('\n')?;
        let line = format!(
            "{key} = {{ value = {value}, unit = \"{unit}\", source = \"fitted by armbond identify to the measured effective power of Section 3.5 ({modes} modes)\" }}"
        );
        out.replace_range(line_start..line_end, &line);
    }
    Some(out)
}

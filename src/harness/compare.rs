//! Step-by-step comparison of two runs: per signal, the largest absolute and
//! RMS difference, the largest difference relative to the signal's range, and
//! the first time the tolerance is exceeded.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::engine::Sample;
use crate::robot::Robot;

/// The kinds of compared signal, as the tolerance file names them.
pub const KINDS: [&str; 8] = ["q", "qd", "qdd", "i", "u", "tau", "p", "e"];

/// One compared signal: a kind (`q`, `qd`, ...) of one joint, or the energy.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SignalSpec {
    /// Its name: `<kind>.<joint>`, or `e`.
    pub name: String,
    /// The kind (the tolerance file's key).
    pub kind: &'static str,
    /// The joint, `None` for the energy.
    pub joint: Option<usize>,
    /// Its SI unit.
    pub unit: &'static str,
}

impl SignalSpec {
    /// Its value in a sample.
    pub fn value(&self, s: &Sample) -> f64 {
        self.getter()(s)
    }

    /// Its value in a sample, as a function chosen once: for loops over
    /// many samples.
    pub fn getter(&self) -> impl Fn(&Sample) -> f64 + use<> {
        let f: fn(&Sample, usize) -> f64 = match (self.joint, self.kind) {
            (None, _) => |s, _| s.e,
            (Some(_), "q") => |s, k| s.q[k],
            (Some(_), "qd") => |s, k| s.qd[k],
            (Some(_), "qdd") => |s, k| s.qdd[k],
            (Some(_), "i") => |s, k| s.i[k],
            (Some(_), "u") => |s, k| s.u[k],
            (Some(_), "tau") => |s, k| s.tau[k],
            (Some(_), _) => |s, k| s.p[k],
        };
        let k = self.joint.unwrap_or(0);
        move |s| f(s, k)
    }
}

/// The compared signals of a robot, kind by kind and joint by joint, then
/// the energy: `q`, `qd`, `qdd`, `tau`, `p` for every joint, `i` and `u`
/// (the voltage) for joints with a drive (for a joint without, the command
/// is the torque itself).
pub fn signals(robot: &Robot) -> Vec<SignalSpec> {
    let mut v = Vec::new();
    for kind in ["q", "qd", "qdd", "i", "u", "tau", "p"] {
        for (k, j) in robot.joints.iter().enumerate() {
            let rot = j.kind.is_rotational();
            let unit = match kind {
                "q" => {
                    if rot {
                        "rad"
                    } else {
                        "m"
                    }
                }
                "qd" => {
                    if rot {
                        "rad/s"
                    } else {
                        "m/s"
                    }
                }
                "qdd" => {
                    if rot {
                        "rad/s^2"
                    } else {
                        "m/s^2"
                    }
                }
                "i" => "A",
                "u" => "V",
                "tau" => {
                    if rot {
                        "N m"
                    } else {
                        "N"
                    }
                }
                _ => "W",
            };
            if matches!(kind, "i" | "u") && j.drive.is_none() {
                continue;
            }
            v.push(SignalSpec {
                name: format!("{kind}.{}", j.name),
                kind: KINDS.iter().find(|x| **x == kind).expect("listed"),
                joint: Some(k),
                unit,
            });
        }
    }
    v.push(SignalSpec {
        name: "e".into(),
        kind: "e",
        joint: None,
        unit: "J",
    });
    v
}

/// One tolerance with its reason: at each sample the difference may be
/// `abs + rel * |trusted value|`, an absolute floor plus a part that
/// scales with the signal (round-off is relative to the numbers it rounds,
/// so a heavier robot or a larger gear ratio moves it up with them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    /// Absolute floor, in the signal's unit.
    pub abs: f64,
    /// Relative part, dimensionless (0 when the file gives none).
    #[serde(default)]
    pub rel: f64,
    /// Why it is that size.
    pub why: String,
}

/// The tolerance rule, in one place: the difference allowed where the
/// trusted value is `value`, for an absolute floor `abs` and a relative
/// part `rel`.
pub fn allowed(abs: f64, rel: f64, value: f64) -> f64 {
    abs + rel * value.abs()
}

impl Tolerance {
    /// The allowed difference where the trusted value is `value`.
    pub fn at(&self, value: f64) -> f64 {
        allowed(self.abs, self.rel, value)
    }
}

/// Tolerances per comparison mode and signal kind, and the pass criteria of
/// the convergence study and the inverse-dynamics comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerances {
    /// Same scheme and step on both sides.
    pub matched: BTreeMap<String, Tolerance>,
    /// Bond graph with the adaptive solver.
    pub reference: BTreeMap<String, Tolerance>,
    /// `armbond converge` (default: the built-in file's).
    #[serde(default = "builtin_converge")]
    pub converge: ConvergeCriterion,
    /// `armbond inverse` (default: the built-in file's).
    #[serde(default = "builtin_inverse")]
    pub inverse: InverseCriterion,
    /// `verify --mujoco all`'s comparison of the versions (default: the
    /// built-in file's).
    #[serde(default = "builtin_versions")]
    pub versions: VersionCriterion,
}

/// A largest allowed value with its reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bound {
    /// The largest value that passes.
    pub max: f64,
    /// Why it is that size.
    pub why: String,
}

/// When a convergence study passes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvergeCriterion {
    /// Largest |median observed order - the scheme's order|.
    pub order: Bound,
}

/// When the inverse-dynamics comparison passes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InverseCriterion {
    /// Largest |tau_bondgraph - tau_mujoco| relative to the largest
    /// |tau_mujoco| along the motion.
    pub relative: Bound,
}

/// When two MuJoCo versions agree on a robot ([`crate::harness::versions`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VersionCriterion {
    /// Largest difference of the mass matrix, the bias forces, the body
    /// positions or orientations, relative to the quantity's largest entry
    /// at the pose.
    pub relative: Bound,
}

fn builtin_versions() -> VersionCriterion {
    Tolerances::builtin().versions
}

fn builtin_converge() -> ConvergeCriterion {
    Tolerances::builtin().converge
}

fn builtin_inverse() -> InverseCriterion {
    Tolerances::builtin().inverse
}

/// A tolerance file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("tolerance file {path}: {message}")]
pub struct ToleranceError {
    /// The file.
    pub path: std::path::PathBuf,
    /// What is wrong.
    pub message: String,
}

/// The checked-in tolerance file, compiled in.
pub const BUILTIN_TOLERANCES: &str = include_str!("../../tolerances.toml");

impl Tolerances {
    /// Parses tolerance text; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Tolerances, ToleranceError> {
        let err = |message: String| ToleranceError {
            path: path.to_owned(),
            message,
        };
        let t: Tolerances = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        for (mode, table) in [("matched", &t.matched), ("reference", &t.reference)] {
            for kind in KINDS {
                let tol = table
                    .get(kind)
                    .ok_or_else(|| err(format!("[{mode}] has no tolerance for `{kind}`")))?;
                if !(tol.abs.is_finite() && tol.abs > 0.0) {
                    return Err(err(format!(
                        "[{mode}].{kind}: abs must be positive, got {}",
                        tol.abs
                    )));
                }
                // A relative part of 1 or more would pass a signal against
                // its own negative.
                if !(tol.rel.is_finite() && (0.0..1.0).contains(&tol.rel)) {
                    return Err(err(format!(
                        "[{mode}].{kind}: rel must be at least 0 and below 1, got {}",
                        tol.rel
                    )));
                }
                if tol.why.trim().is_empty() {
                    return Err(err(format!("[{mode}].{kind}: say why (`why`)")));
                }
            }
            if let Some(extra) = table.keys().find(|k| !KINDS.contains(&k.as_str())) {
                return Err(err(format!(
                    "[{mode}] has an unknown signal kind `{extra}`"
                )));
            }
        }
        for (field, bound) in [
            ("converge.order", &t.converge.order),
            ("inverse.relative", &t.inverse.relative),
        ] {
            if !(bound.max.is_finite() && bound.max > 0.0) {
                return Err(err(format!(
                    "[{field}]: max must be positive, got {}",
                    bound.max
                )));
            }
            if bound.why.trim().is_empty() {
                return Err(err(format!("[{field}]: say why (`why`)")));
            }
        }
        Ok(t)
    }

    /// Loads a tolerance file.
    pub fn load(path: &Path) -> Result<Tolerances, ToleranceError> {
        let text = crate::input::read_limited(path, crate::input::MAX_TOML_BYTES).map_err(|e| {
            ToleranceError {
                path: path.to_owned(),
                message: e.to_string(),
            }
        })?;
        Self::from_toml_str(&text, path)
    }

    /// The tolerance file a command reads when none is given:
    /// `tolerances.toml` in the working directory if there is one, else the
    /// copy built into the binary. Returns where it came from (`None`: the
    /// built-in copy).
    pub fn load_default() -> Result<(Tolerances, Option<std::path::PathBuf>), ToleranceError> {
        let path = Path::new("tolerances.toml");
        if path.is_file() {
            Ok((Self::load(path)?, Some(path.to_owned())))
        } else {
            Ok((Self::builtin(), None))
        }
    }

    /// These tolerances with some signal kinds' replaced by a model file's
    /// `[tolerance]` table (`kind = { abs, rel, why }`, for matched and
    /// reference comparisons alike): a user's model is a model, and how far
    /// it may depart is the modeller's call. `path` names the file in errors.
    pub fn with_table(
        &self,
        table: &toml::Table,
        path: &Path,
    ) -> Result<Tolerances, ToleranceError> {
        let err = |message: String| ToleranceError {
            path: path.to_owned(),
            message: format!("[tolerance] {message}"),
        };
        let mut t = self.clone();
        for (kind, v) in table {
            if !KINDS.contains(&kind.as_str()) {
                return Err(err(format!(
                    "has an unknown signal kind `{kind}` (kinds: {})",
                    KINDS.join(", ")
                )));
            }
            let tol: Tolerance = v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| err(format!("{kind}: {}", e.message())))?;
            if !(tol.abs.is_finite() && tol.abs > 0.0) {
                return Err(err(format!(
                    "{kind}: abs must be positive, got {}",
                    tol.abs
                )));
            }
            if !(tol.rel.is_finite() && (0.0..1.0).contains(&tol.rel)) {
                return Err(err(format!(
                    "{kind}: rel must be at least 0 and below 1, got {}",
                    tol.rel
                )));
            }
            if tol.why.trim().is_empty() {
                return Err(err(format!("{kind}: say why (`why`)")));
            }
            t.matched.insert(kind.clone(), tol.clone());
            t.reference.insert(kind.clone(), tol);
        }
        Ok(t)
    }

    /// The checked-in tolerances.
    pub fn builtin() -> Tolerances {
        Self::from_toml_str(BUILTIN_TOLERANCES, Path::new("tolerances.toml"))
            .expect("the checked-in tolerances are tested")
    }
}

/// The comparison of one signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SignalReport {
    /// Signal name, e.g. `q.joint5`.
    pub signal: String,
    /// Its SI unit.
    pub unit: String,
    /// Largest absolute difference.
    pub max_abs: f64,
    /// Root-mean-square difference.
    pub rms: f64,
    /// Largest difference relative to the signal's range (its largest magnitude in the first run).
    pub max_rel: f64,
    /// Time of the largest difference, s.
    pub t_max: f64,
    /// First time the tolerance is exceeded, s.
    pub first_exceeded: Option<f64>,
    /// The tolerance's absolute floor, in the signal's unit.
    pub tolerance: f64,
    /// The tolerance's relative part: at each sample the allowed
    /// difference is `tolerance + tolerance_rel * |trusted value|`.
    pub tolerance_rel: f64,
    /// The largest allowed difference over the run (at the largest trusted
    /// value).
    pub tolerance_max: f64,
    /// Whether the signal stays within its tolerance.
    pub pass: bool,
    /// For a signal over tolerance in an open-loop case: whether every
    /// breach lies within the growth of a round-off-sized perturbation of
    /// the trusted engine's own run (see [`classify_growth`]).
    pub within_roundoff_growth: Option<bool>,
    /// For a robot with mimic joints: the largest departure of MuJoCo's run
    /// from the exact constraint (its soft constraints yield), estimated
    /// from its check runs, in the signal's unit (see [`classify_softness`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constraint_softness: Option<f64>,
    /// For a robot with mimic joints: the largest difference between the
    /// bond graph and MuJoCo extrapolated to the exact constraint.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub softness_residual: Option<f64>,
    /// For a signal over tolerance on a robot with mimic joints: whether
    /// it is within tolerance of MuJoCo extrapolated to the exact
    /// constraint, allowing [`SOFTNESS_FACTOR`] times what the
    /// extrapolation leaves.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub within_constraint_softness: Option<bool>,
}

impl SignalReport {
    /// Whether the signal passes: within its tolerance, or beyond it only
    /// where round-off growth or MuJoCo's constraint softness explains it.
    pub fn explained(&self) -> bool {
        self.pass
            || self.within_roundoff_growth == Some(true)
            || self.within_constraint_softness == Some(true)
    }

    /// The allowed difference where the trusted value is `value`.
    pub fn allowed(&self, value: f64) -> f64 {
        allowed(self.tolerance, self.tolerance_rel, value)
    }
}

/// Compares two runs sample by sample (they must share their time grid).
pub fn compare(
    a: &[Sample],
    b: &[Sample],
    signals: &[SignalSpec],
    tolerances: &BTreeMap<String, Tolerance>,
) -> Vec<SignalReport> {
    let n = a.len().min(b.len());
    signals
        .iter()
        .map(|spec| {
            let (abs, rel) = tolerances
                .get(spec.kind)
                .map_or((f64::INFINITY, 0.0), |t| (t.abs, t.rel));
            let (mut max_abs, mut sq, mut range, mut t_max) = (0.0f64, 0.0f64, 0.0f64, 0.0);
            let mut first = None;
            let value = spec.getter();
            for (x, y) in a[..n].iter().zip(&b[..n]) {
                let (va, vb) = (value(x), value(y));
                let d = (va - vb).abs();
                range = range.max(va.abs());
                if d > max_abs || d.is_nan() {
                    max_abs = if d.is_nan() { f64::INFINITY } else { d };
                    t_max = x.t;
                }
                sq += d * d;
                // NaN differences count as exceeding.
                if first.is_none() && (d.is_nan() || d > allowed(abs, rel, va)) {
                    first = Some(x.t);
                }
            }
            let length_ok = a.len() == b.len();
            SignalReport {
                signal: spec.name.clone(),
                unit: spec.unit.to_owned(),
                max_abs,
                rms: (sq / n.max(1) as f64).sqrt(),
                max_rel: if range > 0.0 { max_abs / range } else { 0.0 },
                t_max,
                first_exceeded: first,
                tolerance: abs,
                tolerance_rel: rel,
                tolerance_max: allowed(abs, rel, range),
                pass: first.is_none() && length_ok,
                within_roundoff_growth: None,
                constraint_softness: None,
                softness_residual: None,
                within_constraint_softness: None,
            }
        })
        .collect()
}

/// How far beyond a perturbed run's growth a difference may be and still
/// count as round-off growth: the bond graph's own seed is its per-step
/// round-off, below the perturbation [`GROWTH_SEED`], so a factor of 10 is
/// slack, not a loophole: a model error of 1e-6 relative or more breaches
/// where the perturbation is still near its seed, far below a tenth.
pub const GROWTH_FACTOR: f64 = 10.0;

/// Size of the perturbation of the start coordinates (relative, with a
/// floor of 1 in the coordinate's unit) for the round-off growth estimate:
/// about the difference the two engines accumulate by round-off in a
/// matched closed-loop run of 1e5 steps.
pub const GROWTH_SEED: f64 = 1e-14;

/// Size of the nudge on every command of the perturbed run (relative, with
/// a floor of 1 in the command's unit, a pseudo-random sign per step): the
/// two engines' forces differ by about this much at every evaluation
/// (`armbond inverse` on the arm: mean |tau_bondgraph - tau_mujoco| 1e-15
/// to 2.4e-15 of the largest torque, mean signed 1e-16, largest 4e-14).
pub const GROWTH_STEP_SEED: f64 = 1e-15;

/// For each failed signal of `reports` (trusted run `a`, candidate `b`):
/// whether every sample where `|b - a|` exceeds the tolerance is explained
/// by round-off growth, judged against `c`, the trusted engine's own run
/// from a start perturbed by [`GROWTH_SEED`]: the sample lies past the
/// predictability horizon (the first time any signal of `c` departs from
/// `a` by more than its tolerance: after it, a replay says nothing about the
/// model), or `|b - a|` is at most [`GROWTH_FACTOR`] times the running
/// maximum of `|c - a|` for that signal. Returns the horizon, if `c` reaches
/// one; a `c` shorter than `a` (the trusted engine's perturbed run went
/// unstable and stopped) reaches it where it stopped, at the latest. True
/// means the difference is what round-off grows to in this motion
/// (an unstable or chaotic one, typically an open-loop replay without
/// damping), not evidence of a model mismatch.
pub fn classify_growth(
    reports: &mut [SignalReport],
    a: &[Sample],
    b: &[Sample],
    c: &[Sample],
    signals: &[SignalSpec],
) -> Option<f64> {
    let getters: Vec<_> = signals.iter().map(SignalSpec::getter).collect();
    let horizon = a
        .iter()
        .zip(c)
        .find(|(x, z)| {
            reports
                .iter()
                .zip(&getters)
                .any(|(r, value)| (value(z) - value(x)).abs() > r.allowed(value(x)))
        })
        .map(|(x, _)| x.t)
        // A perturbed run that stopped early (MuJoCo went unstable) has
        // grown without bound where it stopped.
        .or_else(|| a.get(c.len()).filter(|_| c.len() < a.len()).map(|x| x.t));
    for (r, value) in reports.iter_mut().zip(&getters) {
        if r.pass {
            continue;
        }
        let mut envelope = 0.0f64;
        let mut explained = a.len() == b.len() && (a.len() == c.len() || horizon.is_some());
        for ((x, y), z) in a.iter().zip(b).zip(c) {
            if horizon.is_some_and(|h| x.t >= h) {
                break;
            }
            let va = value(x);
            envelope = envelope.max((value(z) - va).abs());
            let d = (value(y) - va).abs();
            if !(d <= r.allowed(va) || d <= GROWTH_FACTOR * envelope) {
                explained = false;
                break;
            }
        }
        r.within_roundoff_growth = Some(explained);
    }
    horizon
}

/// How many times the estimated error of the extrapolation to exact mimic
/// constraints a difference may exceed the tolerance by and still count as
/// agreement (see [`classify_softness`]): the estimate is the leading term
/// of that error itself, so 1 would do where the series is regular; 2
/// leaves room for the next term and for an estimate that passes through
/// zero between samples.
pub const SOFTNESS_FACTOR: f64 = 2.0;

/// For a robot with mimic joints, whose constraints MuJoCo keeps softly and
/// the bond graph exactly. `a` is MuJoCo's run, `c2` and `c4` its runs
/// with the constraints yielding 2 and 4 times as much
/// ([`crate::robot::mjcf::mimic_impedance`]). MuJoCo's departure from the
/// exact constraint is `e(k) = E1 k + E2 k^2 + ...` in the yielding factor
/// `k`, so `2 a - c2` is MuJoCo extrapolated to `k = 0` up to `-2 E2`, and
/// `((c4 - c2) - 2 (c2 - a)) / 3 = 2 E2` estimates that remainder.
///
/// Sets each signal's [`SignalReport::constraint_softness`] (the largest
/// `|c2 - a|`, MuJoCo's first-order departure) and
/// [`SignalReport::softness_residual`] (the largest `|b - (2 a - c2)|`),
/// and, for a signal over tolerance, whether every sample has `|b - (2 a -
/// c2)|` within the tolerance plus [`SOFTNESS_FACTOR`] times the running
/// maximum of the remainder's estimate. Measured on the Panda's fingers
/// (open loop, 1 ms RK4): `b - a` = -2.677e-9 m where `c2 - a` = 2.677e-9
/// m, and `b - (2 a - c2)` = -5.4e-13 m.
///
/// An open-loop replay that also ran [`classify_growth`] passes its
/// perturbed run and horizon as `growth`: round-off grows there as well, so
/// [`GROWTH_FACTOR`] times its running departure is allowed on top, and
/// samples past the horizon are not judged (as there). O(samples x signals).
pub fn classify_softness(
    reports: &mut [SignalReport],
    a: &[Sample],
    b: &[Sample],
    checks: [&[Sample]; 2],
    growth: Option<(&[Sample], Option<f64>)>,
    signals: &[SignalSpec],
) {
    let [c2, c4] = checks;
    let n = a.len().min(b.len()).min(c2.len()).min(c4.len());
    let (perturbed, horizon) = growth.unwrap_or((&[], None));
    for (r, spec) in reports.iter_mut().zip(signals) {
        let value = spec.getter();
        let (mut first, mut residual, mut envelope) = (0.0f64, 0.0f64, 0.0f64);
        let mut grown = 0.0f64;
        let mut explained = a.len() == b.len() && n == a.len();
        for i in 0..n {
            let (va, vb, v2, v4) = (value(&a[i]), value(&b[i]), value(&c2[i]), value(&c4[i]));
            first = first.max((v2 - va).abs());
            let extrapolated = 2.0 * va - v2;
            envelope = envelope.max(((v4 - v2) - 2.0 * (v2 - va)).abs() / 3.0);
            if let Some(p) = perturbed.get(i) {
                grown = grown.max((value(p) - va).abs());
            }
            let d = (vb - extrapolated).abs();
            residual = residual.max(d);
            let judged = !horizon.is_some_and(|h| a[i].t >= h);
            // A NaN difference is never within.
            let within = d <= r.allowed(va) + SOFTNESS_FACTOR * envelope + GROWTH_FACTOR * grown;
            if judged && !within {
                explained = false;
            }
        }
        r.constraint_softness = Some(first);
        r.softness_residual = Some(residual);
        if !r.pass {
            r.within_constraint_softness = Some(explained);
        }
    }
}

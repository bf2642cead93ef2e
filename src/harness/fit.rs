//! Fitting a user's model to the rigid-body truth: named parameters of the
//! model file chosen by least squares so the model's inverse dynamics (the
//! link torques it needs to follow a motion, see [`super::diagnose`]) match
//! the torques of the truth along the same motion: MuJoCo's `mj_inverse`
//! along its closed-loop run, or a measured CSV with the columns
//! `armbond inverse` writes.
//!
//! The solver is the `levenberg-marquardt` crate (MINPACK's algorithm on
//! nalgebra); the Jacobian of the residuals with respect to the parameters
//! is by central differences of whole model compilations (the parameters
//! are constants of the compiled model). Residuals are each joint's torque
//! error divided by that joint's largest target torque, so joints of
//! different sizes weigh alike. The report gives the values before and
//! after, their standard errors from the Jacobian at the solution (`s^2
//! (J^T J)^-1`, `s^2` the residual variance), the correlation of every
//! pair, and the pairs the data cannot tell apart (correlation of the
//! estimates beyond [`INDISTINGUISHABLE`], or Jacobian columns that are
//! parallel). Cost: per residual evaluation one compilation and `4 (n +
//! 2)` evaluations per sample; per iteration `2k + 1` residual evaluations
//! for `k` parameters.

use std::path::Path;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use serde::Serialize;

use super::diagnose::Inverse;
use super::engine::EngineError;
use super::scenario::Scenario;
use super::user_model::{AttachError, UserModel};
use super::verify::VerifyError;
use crate::input::Source;
use crate::run::RunContext;

/// A pair whose estimates correlate beyond this cannot be told apart.
pub const INDISTINGUISHABLE: f64 = 0.99;

/// Why a fit cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// The model does not attach, or a run failed.
    #[error(transparent)]
    Verify(#[from] VerifyError),
    /// The model does not attach at some parameter values.
    #[error(transparent)]
    Attach(#[from] AttachError),
    /// A parameter to free that the model does not have as a number.
    #[error("{path}: cannot free `{name}`: {why}")]
    Parameter {
        /// The model file.
        path: std::path::PathBuf,
        /// The parameter.
        name: String,
        /// Why not.
        why: String,
    },
    /// The measured data do not fit the robot.
    #[error("{path}: {message}")]
    Data {
        /// The CSV.
        path: std::path::PathBuf,
        /// What is wrong, naming the column or the row.
        message: String,
    },
    /// The inverse dynamics is not defined by the joints.
    #[error("the fit needs the model's inverse dynamics: {0}")]
    Inverse(String),
    /// The solver stopped without a solution.
    #[error("the least-squares solver stopped: {0}")]
    Solver(String),
}

impl From<EngineError> for FitError {
    fn from(e: EngineError) -> Self {
        FitError::Verify(e.into())
    }
}

/// One sample of the truth: a pose, speeds, accelerations and torques.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Coordinates, rad or m.
    pub q: Vec<f64>,
    /// Speeds.
    pub qd: Vec<f64>,
    /// Accelerations.
    pub qdd: Vec<f64>,
    /// Link torques (forces), rotor inertia excluded.
    pub tau: Vec<f64>,
}

/// The truth along `motion`: MuJoCo's closed-loop run, every `every`
/// steps, with `mj_inverse`'s link torques (armature removed).
pub fn mujoco_truth(
    scenario: &Scenario,
    motion: &str,
    every: usize,
    ctx: &RunContext,
) -> Result<Vec<Sample>, FitError> {
    let rows = super::analysis::inverse_dynamics(scenario, motion, every, ctx)?;
    Ok(rows
        .into_iter()
        .map(|r| Sample {
            q: r.q,
            qd: r.qd,
            qdd: r.qdd,
            tau: r.tau_mujoco,
        })
        .collect())
}

/// The truth from a CSV (the columns `armbond inverse` writes, or a
/// measurement's): per joint `q.<joint>`, `qd.<joint>`, `qdd.<joint>` and
/// the torque `tau.<joint>` (or `tau_mujoco.<joint>`), SI units.
pub fn csv_truth(text: &str, path: &Path, joints: &[String]) -> Result<Vec<Sample>, FitError> {
    let err = |message: String| FitError::Data {
        path: path.to_owned(),
        message,
    };
    // Read by CSV's rules (quoted fields: names with commas or line
    // breaks, as armbond writes them), blank lines skipped.
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut records = reader.records().filter(|r| {
        r.as_ref()
            .map_or(true, |r| !(r.len() == 1 && r[0].is_empty()))
    });
    let header_record = records
        .next()
        .ok_or_else(|| err("is empty".into()))?
        .map_err(|e| err(format!("is not CSV: {e}")))?;
    let header: Vec<&str> = header_record.iter().collect();
    let column = |name: &str| header.iter().position(|h| *h == name);
    let mut cols = Vec::with_capacity(joints.len());
    for j in joints {
        let need = |kind: &str| {
            column(&format!("{kind}.{j}")).ok_or_else(|| err(format!("has no column `{kind}.{j}`")))
        };
        let (q, qd, qdd) = (need("q")?, need("qd")?, need("qdd")?);
        let tau = column(&format!("tau.{j}"))
            .or_else(|| column(&format!("tau_mujoco.{j}")))
            .ok_or_else(|| err(format!("has no column `tau.{j}` (or `tau_mujoco.{j}`)")))?;
        cols.push([q, qd, qdd, tau]);
    }
    let mut out = Vec::new();
    for record in records {
        let record = record.map_err(|e| err(format!("is not CSV: {e}")))?;
        // The row as the file's line number.
        let r = record
            .position()
            .map_or(0, |p| p.line() as usize)
            .saturating_sub(2);
        let cells: Vec<&str> = record.iter().collect();
        if cells.len() != header.len() {
            return Err(err(format!(
                "row {} has {} values for {} columns",
                r + 2,
                cells.len(),
                header.len()
            )));
        }
        let value = |c: usize| -> Result<f64, FitError> {
            let v: f64 = cells[c].parse().map_err(|_| {
                err(format!(
                    "row {}, column `{}`: `{}` is not a number",
                    r + 2,
                    header[c],
                    cells[c]
                ))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!(
                    "row {}, column `{}`: {v} is not finite",
                    r + 2,
                    header[c]
                )))
            }
        };
        let mut s = Sample {
            q: vec![],
            qd: vec![],
            qdd: vec![],
            tau: vec![],
        };
        for c in &cols {
            s.q.push(value(c[0])?);
            s.qd.push(value(c[1])?);
            s.qdd.push(value(c[2])?);
            s.tau.push(value(c[3])?);
        }
        out.push(s);
    }
    if out.is_empty() {
        return Err(err("has a header but no rows".into()));
    }
    Ok(out)
}

/// One fitted parameter.
#[derive(Debug, Clone, Serialize)]
pub struct Fitted {
    /// The parameter.
    pub name: String,
    /// Its value in the file.
    pub before: f64,
    /// The fitted value.
    pub after: f64,
    /// Its standard error (`None` where the data do not determine it).
    pub standard_error: Option<f64>,
    /// How much the torques depend on it at the fitted values: the RMS
    /// change of the residual, each joint's scaled by its largest torque,
    /// per relative change of the parameter (1), by a secant of 1 %.
    pub sensitivity: f64,
}

/// What a fit found.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport {
    /// The parameters.
    pub parameters: Vec<Fitted>,
    /// Correlation of the estimates, row by row (NaN where undetermined).
    pub correlation: Vec<Vec<f64>>,
    /// Pairs the data cannot tell apart, with the reason.
    pub indistinguishable: Vec<(String, String, String)>,
    /// Parameters the torques do not depend on (a rotor's inertia, say,
    /// which the link torques exclude): the data cannot determine them, and
    /// they keep their values.
    pub without_effect: Vec<String>,
    /// RMS of the torque error before, N m or N (all joints together).
    pub rms_before: f64,
    /// RMS of the torque error after.
    pub rms_after: f64,
    /// Samples used.
    pub samples: usize,
    /// The solver's word on how it stopped.
    pub termination: String,
    /// Residual evaluations the solver made.
    pub evaluations: usize,
    /// Trial steps the solver took outside the model's domain (where it
    /// does not compile or has no inverse dynamics), each rejected.
    pub rejected_steps: usize,
    /// The first of them: the parameter values and why.
    pub rejected_first: Option<String>,
}

/// The residual entry of a trial step outside the model's domain: its norm
/// (times the square root of the sample count, finite up to 1e100 samples)
/// exceeds any real residual's, so the step is rejected.
const REJECTED_RESIDUAL: f64 = 1e100;

/// The sensitivity below which a parameter has no effect on the torques:
/// the RMS change of the scaled residual (torque over its joint's largest)
/// per relative change of the parameter. Round-off leaves about 1e-12 (a
/// rotor's inertia, which the link torques exclude, on the UR5: 5e-12); a
/// parameter that matters leaves orders more (a link mass there about
/// 1e-1).
const WITHOUT_EFFECT: f64 = 1e-9;

struct Problem<'a> {
    source: &'a Source,
    scenario: &'a Scenario,
    start: Vec<f64>,
    names: Vec<String>,
    truth: &'a [Sample],
    scale: Vec<f64>,
    p: DVector<f64>,
    /// The first error met (the solver sees only `None`).
    error: std::cell::RefCell<Option<FitError>>,
    /// Trial steps that left the model's domain: how many, and the first
    /// one's values and reason.
    rejected: std::cell::RefCell<(usize, Option<String>)>,
}

impl Problem<'_> {
    /// The model's link torques at parameter values `p`, sample by sample.
    fn torques(&self, p: &DVector<f64>) -> Result<Vec<Vec<f64>>, FitError> {
        let o = self.scenario.options();
        let overrides: Vec<(&str, f64)> = self
            .names
            .iter()
            .map(String::as_str)
            .zip(p.iter().copied())
            .collect();
        let user = UserModel::attach_with(
            self.source,
            self.scenario.candidate(),
            o.gravity,
            &self.start,
            &overrides,
        )?;
        let mut inv = Inverse::new(&user.file.model, &user.ports, user.rest.clone())
            .map_err(FitError::Inverse)?;
        self.truth
            .iter()
            .map(|s| Ok(inv.tau(&s.q, &s.qd, &s.qdd)?))
            .collect()
    }

    fn residual_vector(&self, p: &DVector<f64>) -> Result<DVector<f64>, FitError> {
        let tau = self.torques(p)?;
        let n = self.scale.len();
        let mut r = DVector::zeros(self.truth.len() * n);
        for (s, (m, t)) in tau.iter().zip(self.truth).enumerate() {
            for j in 0..n {
                r[s * n + j] = (m[j] - t.tau[j]) / self.scale[j];
            }
        }
        Ok(r)
    }

    fn keep<T>(&self, r: Result<T, FitError>) -> Option<T> {
        match r {
            Ok(v) => Some(v),
            Err(e) => {
                self.error.borrow_mut().get_or_insert(e);
                None
            }
        }
    }

    /// How much the residual `r` at `p` depends on parameter `k`: the RMS
    /// change of the scaled residual per relative change of the parameter,
    /// by a secant of 1 % (where the central differences' step of 1e-6
    /// leaves round-off of order 1e-8 in a column of a parameter without
    /// effect, this one leaves about 1e-12). The step is taken up, or down
    /// where up leaves the model's domain.
    fn sensitivity(&self, p: &DVector<f64>, r: &DVector<f64>, k: usize) -> Result<f64, FitError> {
        let scale = p[k].abs().max(1e-6);
        let mut q = p.clone();
        q[k] = p[k] + 1e-2 * scale;
        let moved = match self.residual_vector(&q) {
            Ok(v) => v,
            Err(_) => {
                q[k] = p[k] - 1e-2 * scale;
                self.residual_vector(&q)?
            }
        };
        Ok((moved - r).norm() / (r.len() as f64).sqrt() / 1e-2)
    }

    /// The Jacobian by central differences, step `1e-6 max(|p|, 1e-6)`;
    /// one-sided where one side leaves the model's domain (a parameter at
    /// the edge of it, where the data pushed it).
    fn jacobian_at(&self, p: &DVector<f64>) -> Result<DMatrix<f64>, FitError> {
        let m = self.truth.len() * self.scale.len();
        let mut jac = DMatrix::zeros(m, p.len());
        let mut centre = None;
        for k in 0..p.len() {
            let h = 1e-6 * p[k].abs().max(1e-6);
            let (mut a, mut b) = (p.clone(), p.clone());
            a[k] += h;
            b[k] -= h;
            let (one_sided, sign) = match (self.residual_vector(&a), self.residual_vector(&b)) {
                (Ok(ra), Ok(rb)) => {
                    jac.set_column(k, &((ra - rb) / (2.0 * h)));
                    continue;
                }
                (Ok(ra), Err(e)) if is_domain(&e) => (ra, 1.0),
                (Err(e), Ok(rb)) if is_domain(&e) => (rb, -1.0),
                (Err(e), _) | (_, Err(e)) => return Err(e),
            };
            if centre.is_none() {
                centre = Some(self.residual_vector(p)?);
            }
            let d = (one_sided - centre.as_ref().expect("just set")) * (sign / h);
            jac.set_column(k, &d);
        }
        Ok(jac)
    }
}

/// Whether `e` says the model is outside its domain at those values (does
/// not compile, or has no inverse dynamics) rather than that a run failed.
fn is_domain(e: &FitError) -> bool {
    matches!(e, FitError::Attach(_) | FitError::Inverse(_))
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.p.copy_from(x);
    }
    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        match self.residual_vector(&self.p) {
            // A trial step at which the model does not compile (a storage
            // parameter gone negative, say) or has no inverse dynamics is
            // outside the model's domain: a residual far above any the
            // solver has seen makes it reject the step and shrink its trust
            // region, as it does for a step that fails to reduce the error.
            Err(e) if is_domain(&e) => {
                let mut r = self.rejected.borrow_mut();
                r.0 += 1;
                if r.1.is_none() {
                    let at: Vec<String> = self
                        .names
                        .iter()
                        .zip(self.p.iter())
                        .map(|(n, v)| format!("{n} = {v:e}"))
                        .collect();
                    r.1 = Some(format!("at {}: {e}", at.join(", ")));
                }
                Some(DVector::from_element(
                    self.truth.len() * self.scale.len(),
                    REJECTED_RESIDUAL,
                ))
            }
            r => self.keep(r),
        }
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        self.keep(self.jacobian_at(&self.p))
    }
}

/// Fits the parameters `free` of the user's model of `scenario` (read from
/// `source`) to `truth`.
pub fn fit(
    scenario: &Scenario,
    source: &Source,
    free: &[String],
    truth: &[Sample],
) -> Result<FitReport, FitError> {
    let user = scenario
        .user_model()
        .ok_or_else(|| FitError::Inverse("the scenario has no user's model".into()))?;
    let mut p0 = Vec::with_capacity(free.len());
    for name in free {
        let why = |why: &str| FitError::Parameter {
            path: user.file.path.clone(),
            name: name.clone(),
            why: why.to_owned(),
        };
        let (_, v) = user
            .file
            .parameters
            .iter()
            .find(|(n, _)| n == name)
            .ok_or_else(|| why("no parameter of that name"))?;
        if user.gravity.as_ref().is_some_and(|g| g.parameter == *name) {
            return Err(why("it is gravity, bound to the scenario's"));
        }
        if !user.file.number_parameters.contains(name) {
            return Err(why(
                "it is an expression of other parameters in the file: free those",
            ));
        }
        p0.push(*v);
    }
    let n = scenario.trusted().joints.len();
    let scale: Vec<f64> = (0..n)
        .map(|j| {
            truth
                .iter()
                .fold(0.0f64, |m, s| m.max(s.tau[j].abs()))
                .max(1e-9)
        })
        .collect();
    let start = scenario.setup().start();
    let problem = Problem {
        source,
        scenario,
        start,
        names: free.to_vec(),
        truth,
        scale: scale.clone(),
        p: DVector::from_vec(p0.clone()),
        error: std::cell::RefCell::new(None),
        rejected: std::cell::RefCell::new((0, None)),
    };
    let rms = |r: &DVector<f64>| -> f64 {
        let mut sum = 0.0;
        for (i, v) in r.iter().enumerate() {
            let t = v * scale[i % n];
            sum += t * t;
        }
        (sum / r.len() as f64).sqrt()
    };
    let r0 = problem.residual_vector(&problem.p)?;
    let (problem, report) = LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(problem);
    if let Some(e) = problem.error.borrow_mut().take() {
        return Err(e);
    }
    if report.termination.was_usage_issue() {
        return Err(FitError::Solver(format!("{:?}", report.termination)));
    }
    let (rejected_steps, rejected_first) = problem.rejected.borrow().clone();
    let mut p = problem.p.clone();
    let k = p.len();
    // A parameter the torques do not depend on (its sensitivity below what
    // round-off leaves): the solver's moves of it are noise, so it keeps
    // its value in the file.
    let r = problem.residual_vector(&p)?;
    let sensitivity = (0..k)
        .map(|i| problem.sensitivity(&p, &r, i))
        .collect::<Result<Vec<f64>, FitError>>()?;
    let without_effect: Vec<String> = (0..k)
        .filter(|&i| sensitivity[i] < WITHOUT_EFFECT)
        .map(|i| free[i].clone())
        .collect();
    for i in (0..k).filter(|&i| sensitivity[i] < WITHOUT_EFFECT) {
        p[i] = p0[i];
    }
    let r = problem.residual_vector(&p)?;
    let jac = problem.jacobian_at(&p)?;
    let dof = (r.len() as f64 - k as f64).max(1.0);
    let s2 = r.norm_squared() / dof;
    let jtj = jac.transpose() * &jac;
    // Rank on the column-normalised Jacobian (the cosines of its columns),
    // so parameters of very different sizes do not look dependent: below
    // 1e-9 the finite differences cannot tell a dependence from noise.
    let norms: Vec<f64> = (0..k).map(|i| jac.column(i).norm()).collect();
    let cosines = DMatrix::from_fn(k, k, |i, j| {
        jtj[(i, j)] / (norms[i] * norms[j]).max(f64::MIN_POSITIVE)
    });
    let smallest = cosines
        .clone()
        .symmetric_eigenvalues()
        .iter()
        .fold(f64::INFINITY, |m, v| m.min(*v));
    let determined = smallest > 1e-9 && without_effect.is_empty();
    let cov = if determined {
        jtj.clone().try_inverse().map(|inv| inv * s2)
    } else {
        None
    };
    let se: Vec<Option<f64>> = (0..k)
        .map(|i| cov.as_ref().map(|c| c[(i, i)].max(0.0).sqrt()))
        .collect();
    let correlation: Vec<Vec<f64>> = (0..k)
        .map(|i| {
            (0..k)
                .map(|j| match (&cov, se[i], se[j]) {
                    (Some(c), Some(a), Some(b)) if a > 0.0 && b > 0.0 => c[(i, j)] / (a * b),
                    _ => f64::NAN,
                })
                .collect()
        })
        .collect();
    let mut indistinguishable = Vec::new();
    for i in 0..k {
        for j in i + 1..k {
            if without_effect.contains(&free[i]) || without_effect.contains(&free[j]) {
                continue;
            }
            let cos = cosines[(i, j)];
            let rho = correlation[i][j];
            if cos.abs() > 1.0 - 1e-9 {
                indistinguishable.push((
                    free[i].clone(),
                    free[j].clone(),
                    format!(
                        "their effects on every torque are proportional (cosine {cos:.12}): the data fix only a combination, e.g. their sum"
                    ),
                ));
            } else if rho.abs() > INDISTINGUISHABLE {
                indistinguishable.push((
                    free[i].clone(),
                    free[j].clone(),
                    format!("their estimates correlate at {rho:.4}"),
                ));
            }
        }
    }
    Ok(FitReport {
        parameters: (0..k)
            .map(|i| Fitted {
                name: free[i].clone(),
                before: p0[i],
                after: p[i],
                standard_error: se[i],
                sensitivity: sensitivity[i],
            })
            .collect(),
        correlation,
        indistinguishable,
        without_effect,
        rms_before: rms(&r0),
        rms_after: rms(&r),
        samples: truth.len(),
        termination: format!("{:?}", report.termination),
        evaluations: report.number_of_evaluations,
        rejected_steps,
        rejected_first,
    })
}

/// The model file's text with the fitted values written into its
/// `[parameters]`, every comment and the layout kept (`toml_edit`); each
/// changed line gets a comment saying it was fitted.
pub fn write_into(text: &str, report: &FitReport) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    let params = doc
        .get_mut("parameters")
        .and_then(|p| p.as_table_like_mut())
        .ok_or("the file has no [parameters] table")?;
    for f in &report.parameters {
        let item = params
            .get_mut(&f.name)
            .ok_or_else(|| format!("[parameters] has no `{}`", f.name))?;
        let suffix = item
            .as_value()
            .and_then(|v| v.decor().suffix())
            .and_then(|s| s.as_str())
            .unwrap_or("")
            .to_owned();
        let note = match f.standard_error {
            Some(se) => format!(
                "fitted by armbond (was {}, standard error {se:.3e})",
                f.before
            ),
            None => format!("fitted by armbond (was {}, not determined alone)", f.before),
        };
        let mut v = toml_edit::Value::from(f.after);
        let kept = suffix.trim_start();
        v.decor_mut().set_suffix(if kept.starts_with('#') {
            format!("  # {note}; {}", kept.trim_start_matches('#').trim())
        } else {
            format!("  # {note}")
        });
        *item = toml_edit::Item::Value(v);
    }
    Ok(doc.to_string())
}

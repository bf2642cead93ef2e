//! A bond graph run on its own, as `armbond graph --simulate` runs it: a
//! model file, or the graph generated for the arm or a URDF. The request is
//! checked before any work (duration, step, the step budget, the size of
//! the series, the step's stability at the start), then the run is sampled
//! into a [`Series`] of every state, bond effort and flow and ledger
//! account, with its [`Ledger`].

use super::bondgraph_engine::fixed_integrator;
use super::budget;
use crate::bondgraph::Model;
use crate::bondgraph::graph::BondId;
use crate::bondgraph::integrate::{Dopri5, Integrator};
use crate::bondgraph::ledger::Ledger;
use crate::bondgraph::simulate::{Domain, Series, System, series};
use crate::bondgraph::stability::check_step;
use crate::robot::Integrator as FixedKind;

/// Why a run was refused or stopped.
#[derive(Debug, thiserror::Error)]
pub enum GraphRunError {
    /// The request is outside what can run (named field, the numbers).
    #[error("{0}")]
    Refused(String),
    /// The integrator or the model failed before any sample.
    #[error(transparent)]
    Integrate(#[from] crate::bondgraph::integrate::IntegrateError),
    /// A sample was not finite, or the run stopped part way.
    #[error(transparent)]
    Series(#[from] crate::bondgraph::simulate::SeriesError),
}

/// Refuses with a formatted message.
macro_rules! refuse {
    ($($arg:tt)*) => {
        return Err(GraphRunError::Refused(format!($($arg)*)))
    };
}

/// How the run steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stepping {
    /// A fixed-step scheme at step `dt`, s.
    Fixed {
        /// RK4 or semi-implicit Euler.
        kind: FixedKind,
        /// The step, s.
        dt: f64,
    },
    /// DOPRI5 at this relative tolerance (absolute: a thousandth of it).
    Adaptive {
        /// Relative tolerance.
        rtol: f64,
    },
}

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Duration, s, from t = 0.
    pub t_end: f64,
    /// Sample intervals: the series has `samples + 1` rows, t = 0 included.
    pub samples: usize,
    /// The integrator.
    pub stepping: Stepping,
    /// Most steps the run may take.
    pub max_steps: u64,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Output {
    /// Every sample.
    pub series: Series,
    /// The ledger from t = 0 to the end.
    pub ledger: Ledger,
    /// The integrator's name.
    pub scheme: &'static str,
}

/// Sets constant inputs by name on `system`, or names the inputs there are.
pub fn set_inputs(system: &mut System<'_>, inputs: &[(String, f64)]) -> Result<(), GraphRunError> {
    let g = system.model().graph();
    let mut u = system.inputs().to_vec();
    for (name, v) in inputs {
        let Some(id) = g.input_id(name) else {
            refuse!(
                "the model has no input `{name}` (inputs: {})",
                if g.inputs().is_empty() {
                    "none".to_owned()
                } else {
                    g.inputs().join(", ")
                }
            );
        };
        if !v.is_finite() {
            refuse!("input `{name}` = {v} is not a finite number");
        }
        if system.is_driven(id.index()) {
            refuse!(
                "input `{name}` is driven by its source's `signal` in the model file; change the signal there"
            );
        }
        u[id.index()] = *v;
    }
    system.set_inputs(&u);
    Ok(())
}

/// Runs `system` from model state `x0` as `req` asks; `domain_of` names
/// each bond's domain for the units. Errors before any work when the
/// request is outside its budgets or its fixed step is unstable at the
/// start, and during the run when a sample is not finite (naming the
/// column, the time and a step to use).
pub fn run(
    system: &mut System<'_>,
    x0: &[f64],
    req: &Request,
    domain_of: &dyn Fn(BondId) -> Option<Domain>,
) -> Result<Output, GraphRunError> {
    let t_end = req.t_end;
    if !(t_end.is_finite() && t_end > 0.0) {
        refuse!("--simulate needs a positive duration, got {t_end}");
    }
    if req.samples == 0 {
        refuse!("--samples must be at least 1");
    }
    let model: &Model = system.model();
    let columns =
        1 + model.n_states() + 2 * model.graph().bonds().len() + 3 * model.graph().elements().len();
    let values = (req.samples as f64 + 1.0) * columns as f64;
    if values > budget::recorded_values() {
        refuse!(
            "--samples {} with about {columns} columns is {values:.3e} values, above the budget of {:.3e} ({}): take fewer samples",
            req.samples,
            budget::recorded_values(),
            budget::how_to_raise()
        );
    }
    let mut integ: Box<dyn Integrator> = match req.stepping {
        Stepping::Fixed { kind, dt } => {
            if !(dt.is_finite() && dt > 0.0) {
                refuse!("--dt must be a positive number of seconds, got {dt}");
            }
            // t_end and dt are finite and positive here, so the ratio is a number.
            if t_end / dt > req.max_steps as f64 {
                refuse!(
                    "--simulate {t_end} at --dt {dt} is {:.3e} steps, above the budget of {} (--max-steps): shorten the run, lengthen the step, or raise the budget",
                    t_end / dt,
                    req.max_steps
                );
            }
            fixed_integrator(kind, dt)?
        }
        Stepping::Adaptive { rtol } => {
            let mut d = Dopri5::new(rtol, rtol * 1e-3)?;
            d.max_steps = req.max_steps;
            Box::new(d)
        }
    };
    let scheme = integ.name();
    // The step check's integrator builder: the fixed scheme's (only a
    // fixed step is checked).
    let kind = match req.stepping {
        Stepping::Fixed { kind, .. } => kind,
        Stepping::Adaptive { .. } => FixedKind::Rk4,
    };
    let make = move |h: f64| fixed_integrator(kind, h);
    let fixed = match req.stepping {
        Stepping::Fixed { dt, .. } => {
            let check = check_step(system, &make, 0.0, x0, dt)?;
            if !check.is_stable() {
                refuse!(
                    "{} (at the initial state; or use --integrator dopri5)",
                    check.explain(scheme)
                );
            }
            Some((dt, &make as &dyn Fn(f64) -> _))
        }
        Stepping::Adaptive { .. } => None,
    };
    let times: Vec<f64> = (0..=req.samples)
        .map(|k| t_end * k as f64 / req.samples as f64)
        .collect();
    let s = series(system, integ.as_mut(), 0.0, x0, &times, domain_of, fixed)?;
    let ledger = s.ledger();
    Ok(Output {
        series: s,
        ledger,
        scheme,
    })
}

/// Runs a model file from its initial state with its waveforms and bond
/// domains, every other input zero (see [`run`]).
pub fn run_file(
    mf: &crate::bondgraph::file::ModelFile,
    req: &Request,
) -> Result<Output, GraphRunError> {
    let mut sys = mf.system();
    run(&mut sys, &mf.initial, req, &|b| {
        mf.domains.get(b.index()).copied().flatten()
    })
}

/// The model's structure as text: elements, bonds with their causality,
/// derivative causality, algebraic loops and the state vector with its
/// initial values (what `armbond graph` prints).
pub fn describe(model: &Model, label: &str, initial: &[f64]) -> String {
    use crate::bondgraph::causality::End;
    use std::fmt::Write as _;
    let g = model.graph();
    let mut s = String::new();
    let name = |e: crate::bondgraph::ElementId| g.elements()[e.index()].name.clone();
    let _ = writeln!(s, "model {label}");
    let _ = writeln!(s, "elements ({}):", g.elements().len());
    for el in g.elements() {
        let _ = writeln!(s, "  {:<4} {}", el.kind.short(), el.name);
    }
    let _ = writeln!(
        s,
        "bonds ({}), half-arrow from -> to, [effort set by]:",
        g.bonds().len()
    );
    for (b, c) in g.bonds().iter().zip(&model.causality().effort_by) {
        let setter = match c {
            End::From => name(b.from.element),
            End::To => name(b.to.element),
        };
        let _ = writeln!(
            s,
            "  {:<8} {} -> {}   [effort by {setter}]",
            b.name,
            name(b.from.element),
            name(b.to.element)
        );
    }
    let derivative = &model.causality().derivative;
    let _ = writeln!(
        s,
        "derivative causality: {}",
        if derivative.is_empty() {
            "none".to_owned()
        } else {
            derivative
                .iter()
                .map(|e| name(*e))
                .collect::<Vec<_>>()
                .join(", ")
        }
    );
    if model.algebraic_loops().is_empty() {
        let _ = writeln!(s, "algebraic loops: none");
    }
    for l in model.algebraic_loops() {
        let _ = writeln!(s, "{l}");
    }
    let _ = writeln!(
        s,
        "state vector ({}), {} implicit unknown(s) per evaluation:",
        model.n_states(),
        model.n_unknowns()
    );
    for (k, st) in model.states().iter().enumerate() {
        let _ = writeln!(
            s,
            "  x[{k}] {:<16} {:?}  initial {}",
            st.name, st.kind, initial[k]
        );
    }
    s
}

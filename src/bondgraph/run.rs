//! A bond graph run on its own, as `armbond graph --simulate` runs it: a
//! model file, or any model with its initial state. The request is checked
//! before any work (duration, step, the step budget, the size of the
//! series, the step's stability at the start), then the run is sampled into
//! a [`Series`] of every state, bond effort and flow and ledger account,
//! with its [`Ledger`].

use super::Model;
use super::graph::BondId;
use super::integrate::{Dopri5, FixedScheme, Integrator};
use super::ledger::Ledger;
use super::simulate::{Domain, Series, System, series};
use super::stability::check_step;

/// Why a run was refused or stopped. Each refusal names the quantity and
/// the numbers; the command line adds the flag that sets it.
#[derive(Debug, thiserror::Error)]
pub enum GraphRunError {
    /// The duration is not a positive number of seconds.
    #[error("the duration must be a positive number of seconds, got {0}")]
    Duration(f64),
    /// No sample interval.
    #[error("the series needs at least one sample interval")]
    NoSamples,
    /// The series would hold more values than allowed.
    #[error(
        "{samples} samples with about {columns} columns is {values:.3e} values, above the budget of {allowed:.3e}: take fewer samples"
    )]
    TooManyValues {
        /// Sample intervals asked for.
        samples: usize,
        /// Columns of the series.
        columns: usize,
        /// Values the series would hold.
        values: f64,
        /// The most allowed.
        allowed: f64,
    },
    /// The sample times do not fit in memory (a budget scaled past it).
    #[error(
        "{samples} samples do not fit in memory ({bytes:.2e} bytes for their times alone): ask for fewer samples"
    )]
    NoMemory {
        /// Sample intervals asked for.
        samples: usize,
        /// Bytes the times need.
        bytes: f64,
    },
    /// The fixed step is not a positive number of seconds.
    #[error("the step must be a positive number of seconds, got {0}")]
    Step(f64),
    /// A fixed-step run would take more steps than allowed.
    #[error(
        "{t_end} s at a {dt} s step is {steps:.3e} steps, above the step budget of {max_steps}: shorten the run, lengthen the step, or raise the budget"
    )]
    TooManySteps {
        /// Duration, s.
        t_end: f64,
        /// Step, s.
        dt: f64,
        /// Steps the run would take.
        steps: f64,
        /// The budget.
        max_steps: u64,
    },
    /// The fixed step is above the scheme's stability limit at the start.
    #[error("{} (at the initial state)", .check.explain(.scheme))]
    Unstable {
        /// What the step does there.
        check: super::stability::StepStability,
        /// The scheme's name.
        scheme: &'static str,
    },
    /// An input named that the model does not have.
    #[error("the model has no input `{name}` (inputs: {known})")]
    UnknownInput {
        /// The name given.
        name: String,
        /// The model's inputs, or `none`.
        known: String,
    },
    /// An input value that is not finite.
    #[error("input `{name}` = {value} is not a finite number")]
    InputValue {
        /// The input.
        name: String,
        /// The value given.
        value: f64,
    },
    /// An input set by its source's waveform in the model file.
    #[error(
        "input `{0}` is driven by its source's `signal` in the model file; change the signal there"
    )]
    DrivenInput(String),
    /// The integrator or the model failed before any sample.
    #[error(transparent)]
    Integrate(#[from] super::integrate::IntegrateError),
    /// A sample was not finite, or the run stopped part way.
    #[error(transparent)]
    Series(#[from] super::simulate::SeriesError),
}

/// How the run steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stepping {
    /// A fixed-step scheme at step `dt`, s.
    Fixed {
        /// RK4 or semi-implicit Euler.
        kind: FixedScheme,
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
    /// Most values the series may hold (rows times columns).
    pub max_values: f64,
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
            return Err(GraphRunError::UnknownInput {
                name: name.clone(),
                known: if g.inputs().is_empty() {
                    "none".to_owned()
                } else {
                    g.inputs().join(", ")
                },
            });
        };
        if !v.is_finite() {
            return Err(GraphRunError::InputValue {
                name: name.clone(),
                value: *v,
            });
        }
        if system.is_driven(id.index()) {
            return Err(GraphRunError::DrivenInput(name.clone()));
        }
        u[id.index()] = *v;
    }
    system.set_inputs(&u);
    Ok(())
}

/// Checks `req` against `model` before any work: a positive duration, at
/// least one sample, a series within its budget, a positive step and a run
/// within its step budget.
pub fn check_request(model: &Model, req: &Request) -> Result<(), GraphRunError> {
    let t_end = req.t_end;
    if !(t_end.is_finite() && t_end > 0.0) {
        return Err(GraphRunError::Duration(t_end));
    }
    if req.samples == 0 {
        return Err(GraphRunError::NoSamples);
    }
    let columns =
        1 + model.n_states() + 2 * model.graph().bonds().len() + 3 * model.graph().elements().len();
    let values = (req.samples as f64 + 1.0) * columns as f64;
    if req.max_values.is_nan() || values > req.max_values {
        return Err(GraphRunError::TooManyValues {
            samples: req.samples,
            columns,
            values,
            allowed: req.max_values,
        });
    }
    if let Stepping::Fixed { dt, .. } = req.stepping {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(GraphRunError::Step(dt));
        }
        // t_end and dt are finite and positive here, so the ratio is a number.
        if t_end / dt > req.max_steps as f64 {
            return Err(GraphRunError::TooManySteps {
                t_end,
                dt,
                steps: t_end / dt,
                max_steps: req.max_steps,
            });
        }
    }
    Ok(())
}

/// Runs `system` from model state `x0` as `req` asks; `domain_of` names
/// each bond's domain for the units. Errors before any work when the
/// request fails [`check_request`] or its fixed step is unstable at the
/// start, and during the run when a sample is not finite (naming the
/// column, the time and a step to use).
pub fn run(
    system: &mut System<'_>,
    x0: &[f64],
    req: &Request,
    domain_of: &dyn Fn(BondId) -> Option<Domain>,
) -> Result<Output, GraphRunError> {
    check_request(system.model(), req)?;
    let mut integ: Box<dyn Integrator> = match req.stepping {
        Stepping::Fixed { kind, dt } => kind.integrator(dt)?,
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
        Stepping::Adaptive { .. } => FixedScheme::Rk4,
    };
    let make = move |h: f64| kind.integrator(h);
    let fixed = match req.stepping {
        Stepping::Fixed { dt, .. } => {
            let check = check_step(system, &make, 0.0, x0, dt)?;
            if !check.is_stable() {
                return Err(GraphRunError::Unstable { check, scheme });
            }
            Some((dt, &make as &dyn Fn(f64) -> _))
        }
        Stepping::Adaptive { .. } => None,
    };
    // Reserved fallibly: a budget scaled far past the machine (`--budget-
    // scale 1e300`) lets a request through that no memory holds, and an
    // infallible allocation would abort the process.
    let mut times: Vec<f64> = Vec::new();
    times
        .try_reserve_exact(req.samples.saturating_add(1))
        .map_err(|_| GraphRunError::NoMemory {
            samples: req.samples,
            bytes: (req.samples as f64 + 1.0) * 8.0,
        })?;
    times.extend((0..=req.samples).map(|k| req.t_end * k as f64 / req.samples as f64));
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
pub fn run_file(mf: &super::file::ModelFile, req: &Request) -> Result<Output, GraphRunError> {
    let mut sys = mf.system();
    run(&mut sys, &mf.initial, req, &|b| {
        mf.domains.get(b.index()).copied().flatten()
    })
}

/// The model's structure as text: elements, bonds with their causality,
/// derivative causality, algebraic loops and the state vector with its
/// initial values (what `armbond graph` prints).
pub fn describe(model: &Model, label: &str, initial: &[f64]) -> String {
    use super::causality::End;
    use std::fmt::Write as _;
    let g = model.graph();
    let mut s = String::new();
    let name = |e: super::ElementId| g.elements()[e.index()].name.clone();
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
    let c = model.form_costs();
    if let (Some(dense), Some(sparse)) = (c.dense, c.sparse) {
        let _ = writeln!(
            s,
            "implicit system: the {} form kept; counted operations per integrator stage and solution: dense {dense}, sparse {sparse}",
            if model.program_stats().sparse {
                "sparse"
            } else {
                "dense"
            }
        );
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

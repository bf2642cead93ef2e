//! A compiled model as an ODE system for the integrators, with the energy
//! ledger's supplied and dissipated energies integrated alongside the state
//! (by the same integrator, so they are as accurate as the state itself).

use super::compile::{Model, ModelBatch, Workspace};
use super::graph::{ElementId, InputId, Kind, Law};
use super::integrate::{IntegrateError, Integrator, LaneSystem, OdeSystem};
use super::ledger::{Accounts, Ledger};
use super::waveform::Waveform;
use crate::linalg::DampingSolver;

/// Dissipation that [`super::integrate::LinearlyImplicitEuler`] takes
/// implicitly: the resistors on one 1-junction, that junction's flow as a
/// constant combination of momentum-like states, and an effort input on
/// the same junction through which the correction acts. The rates must be
/// affine in that input, as they are in an effort source's value; the
/// resistors must take the junction's flow in (their effort out).
#[derive(Debug, Clone, PartialEq)]
pub struct ImplicitDissipator {
    /// The resistors, each an R element whose effort its flow sets.
    pub resistors: Vec<ElementId>,
    /// The junction's flow: `sum of x[k] * c` over `(k, c)`.
    pub flow: Vec<(usize, f64)>,
    /// An effort input on the junction.
    pub input: InputId,
}

/// Why a set of implicit dissipators does not fit a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImplicitError {
    /// An element that is not a resistor.
    #[error("element `{0}` is not a resistor (R), so it cannot be taken implicitly")]
    NotResistor(String),
    /// A resistor in the causality that computes its flow from its effort.
    #[error(
        "resistor `{0}` takes an effort and gives a flow, so its slope in its flow cannot be taken implicitly"
    )]
    Causality(String),
    /// A flow term that is not a momentum-like state.
    #[error("state {0} is not a momentum-like state of the model")]
    FlowState(usize),
    /// An input out of range.
    #[error("input {0} is not an input of the model")]
    Input(usize),
    /// A dissipator with no flow or no resistor.
    #[error("an implicit dissipator needs at least one resistor and one flow term")]
    Empty,
}

/// A checked [`ImplicitDissipator`]: its resistors with their ledger
/// accounts, and scratch for the step.
#[derive(Debug, Clone)]
struct Implicit {
    d: ImplicitDissipator,
    /// Per resistor: its index in the ledger's resistor accounts.
    accounts: Vec<usize>,
}

/// A model, its workspace and inputs, as an [`OdeSystem`] over
/// `[x, energy supplied per source, energy dissipated per resistor]`.
pub struct System<'m> {
    model: &'m Model,
    ws: Workspace,
    accounts: Accounts,
    u: Vec<f64>,
    signals: Vec<(usize, Waveform)>,
    n: usize,
    implicit: Vec<Implicit>,
    /// Scratch of the implicit rates: the responses, `k x n`.
    responses: Vec<f64>,
    /// The implicit rates' `k x k` solve.
    solver: DampingSolver,
}

impl<'m> System<'m> {
    /// The system of a model with all inputs zero.
    pub fn new(model: &'m Model) -> System<'m> {
        let accounts = Accounts::of(model);
        System {
            ws: model.workspace(),
            u: vec![0.0; model.n_inputs()],
            signals: Vec::new(),
            n: model.n_states(),
            model,
            accounts,
            implicit: Vec::new(),
            responses: Vec::new(),
            solver: DampingSolver::new(),
        }
    }

    /// Names the dissipators [`OdeSystem::implicit_rates`] takes implicitly
    /// (none by default), each checked against the model: its resistors
    /// are R elements that take their flow in, its flow terms momentum-like
    /// states, its input the model's. Replaces an earlier set.
    pub fn set_implicit(
        &mut self,
        dissipators: Vec<ImplicitDissipator>,
    ) -> Result<(), ImplicitError> {
        let g = self.model.graph();
        let causality = self.model.causality();
        let mut checked = Vec::with_capacity(dissipators.len());
        for d in dissipators {
            if d.resistors.is_empty() || d.flow.is_empty() {
                return Err(ImplicitError::Empty);
            }
            if d.input.index() >= self.u.len() {
                return Err(ImplicitError::Input(d.input.index()));
            }
            if let Some(&(k, _)) = d
                .flow
                .iter()
                .find(|&&(k, _)| k >= self.n || self.model.states()[k].is_position())
            {
                return Err(ImplicitError::FlowState(k));
            }
            let mut accounts = Vec::with_capacity(d.resistors.len());
            for &r in &d.resistors {
                let el = &g.elements()[r.index()];
                let name = || el.name.clone();
                if !matches!(el.kind, Kind::R(_)) {
                    return Err(ImplicitError::NotResistor(name()));
                }
                let Some(k) = self.accounts.resistors.iter().position(|e| e.element == r) else {
                    return Err(ImplicitError::NotResistor(name()));
                };
                if !causality.sets_effort(g, r, self.accounts.resistors[k].bond) {
                    return Err(ImplicitError::Causality(name()));
                }
                accounts.push(k);
            }
            checked.push(Implicit { d, accounts });
        }
        self.implicit = checked;
        self.responses.clear();
        Ok(())
    }

    /// The responses `r_j` of the model's rates at `(t, x)` to a unit
    /// effort on each implicit dissipator's input, `dx` the rates at the
    /// inputs as set, the workspace holding that evaluation: exact
    /// differences, because the rates are affine in an effort source's
    /// value, each at the cost of what its input reaches
    /// ([`Model::input_response`]) rather than of an evaluation.
    fn refresh_responses(&mut self, t: f64, x: &[f64], dx: &[f64]) -> Result<(), IntegrateError> {
        let (k, n) = (self.implicit.len(), self.n);
        self.responses.resize(k * n, 0.0);
        for (j, imp) in self.implicit.iter().enumerate() {
            let r = &mut self.responses[j * n..(j + 1) * n];
            self.model
                .input_response(
                    &mut self.ws,
                    t,
                    &x[..n],
                    &self.u,
                    &dx[..n],
                    imp.d.input.index(),
                    r,
                )
                .map_err(IntegrateError::from)?;
        }
        Ok(())
    }
    /// The model.
    pub fn model(&self) -> &'m Model {
        self.model
    }
    /// Sets the inputs, held until changed (an input driven by a waveform
    /// takes the waveform's value at each evaluation instead).
    pub fn set_inputs(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
    }
    /// Drives input `index` by a waveform of time, evaluated at every stage
    /// of the integrator; replaces an earlier waveform on the same input.
    pub fn drive_input(&mut self, index: usize, w: Waveform) {
        assert!(index < self.u.len(), "input {index} of {}", self.u.len());
        self.signals.retain(|(k, _)| *k != index);
        self.signals.push((index, w));
    }
    /// Whether input `index` is driven by a waveform.
    pub fn is_driven(&self, index: usize) -> bool {
        self.signals.iter().any(|(k, _)| *k == index)
    }
    fn apply_signals(&mut self, t: f64) {
        for (k, w) in &self.signals {
            self.u[*k] = w.at(t);
        }
    }
    /// The inputs.
    pub fn inputs(&self) -> &[f64] {
        &self.u
    }
    /// The workspace of the last evaluation.
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }
    /// The ledger's accounts.
    pub fn accounts(&self) -> &Accounts {
        &self.accounts
    }
    /// Evaluates the model at `(t, x)` (the first `n_states` entries of an
    /// augmented state are used), writing the state rates into `dx`.
    pub fn evaluate(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        self.apply_signals(t);
        let n = self.n;
        self.model
            .evaluate(&mut self.ws, t, &x[..n], &self.u, &mut dx[..n])
            .map_err(IntegrateError::from)
    }
    /// An augmented initial state: the model state `x0` with zero energies.
    pub fn initial_state(&self, x0: &[f64]) -> Vec<f64> {
        let mut x = x0.to_vec();
        x.resize(self.dim(), 0.0);
        x
    }
    /// Energy stored in each storage element at `(t, x)`, by name.
    fn stored_at(&mut self, t: f64, x: &[f64]) -> Result<Vec<(String, f64)>, IntegrateError> {
        let mut dx = vec![0.0; self.dim()];
        self.evaluate(t, x, &mut dx)?;
        let mut stored = vec![0.0; self.accounts.storages.len()];
        self.accounts
            .stored(self.model, &self.ws, &x[..self.n], &mut stored);
        let g = self.model.graph();
        Ok(self
            .accounts
            .storages
            .iter()
            .zip(stored)
            .map(|(e, v)| (g.elements()[e.element.index()].name.clone(), v))
            .collect())
    }

    /// The ledger between an augmented start state and an end state.
    pub fn ledger(
        &mut self,
        t0: f64,
        x_start: &[f64],
        t1: f64,
        x_end: &[f64],
    ) -> Result<Ledger, IntegrateError> {
        let stored_start = self.stored_at(t0, x_start)?;
        let stored_end = self.stored_at(t1, x_end)?;
        let g = self.model.graph();
        let name = |e: super::graph::ElementId| g.elements()[e.index()].name.clone();
        let n = self.n;
        let ns = self.accounts.sources.len();
        let diff = |k: usize| x_end[k] - x_start[k];
        Ok(Ledger {
            supplied: self
                .accounts
                .sources
                .iter()
                .enumerate()
                .map(|(k, e)| (name(e.element), diff(n + k)))
                .collect(),
            dissipated: self
                .accounts
                .resistors
                .iter()
                .enumerate()
                .map(|(k, e)| (name(e.element), diff(n + ns + k)))
                .collect(),
            stored_start,
            stored_end,
        })
    }
}

impl OdeSystem for System<'_> {
    fn dim(&self) -> usize {
        self.n + self.accounts.sources.len() + self.accounts.resistors.len()
    }
    fn is_position(&self, k: usize) -> bool {
        k < self.n && self.model.states()[k].is_position()
    }
    fn position_rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        self.apply_signals(t);
        let n = self.n;
        self.model
            .evaluate_positions(&mut self.ws, t, &x[..n], &self.u, &mut dx[..n])
            .map_err(IntegrateError::from)
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        self.apply_signals(t);
        let n = self.n;
        self.model
            .evaluate_rates(&mut self.ws, t, &x[..n], &self.u, &mut dx[..n])
            .map_err(IntegrateError::from)?;
        self.account_powers(dx);
        Ok(())
    }

    /// `f(t, x)`, then for each implicit dissipator `j` (slope `D_j`, the
    /// sum of its resistors' law derivatives at their flows; flow rate
    /// `a_j`; response `r_j` of the rates to a unit effort on its input,
    /// exact because the rates are affine in it) the flow changes `y`
    /// over the step solving `(I + h G D) y = h a` with `G_ij` the response
    /// of flow `i` in `r_j`, and the rates plus `sum r_j tau_j` for the
    /// correction efforts `tau = -D y`. The correction's power is booked to
    /// the dissipators' resistors (by their shares of `D_j`), not to the
    /// input's source. The responses are those of the last refresh unless
    /// `refresh` (or there are none yet): one evaluation (none when
    /// `first` is given), then `k` input responses for `k` dissipators
    /// ([`Model::input_response`]: each the cost of what its input reaches
    /// and a substitution, not an evaluation), and a `k x k` solve; the
    /// workspace holds `f(t, x)`'s evaluation afterwards.
    fn implicit_rates(
        &mut self,
        t: f64,
        x: &[f64],
        h: f64,
        refresh: bool,
        first: Option<&[f64]>,
        dx: &mut [f64],
    ) -> Result<(), IntegrateError> {
        match first {
            // The last evaluation's rates, ledger included (`rhs_all` and
            // `rhs` book the same powers), and its workspace is current.
            Some(f) => dx.copy_from_slice(f),
            None => self.rhs(t, x, dx)?,
        }
        let k = self.implicit.len();
        if k == 0 {
            return Ok(());
        }
        let n = self.n;
        let g = self.model.graph();
        let mut slopes = Vec::with_capacity(self.implicit.iter().map(|d| d.accounts.len()).sum());
        let mut d_total = vec![0.0; k];
        let mut flow = vec![0.0; k];
        let mut rate = vec![0.0; k];
        for (j, imp) in self.implicit.iter().enumerate() {
            for (&r, &acc) in imp.d.resistors.iter().zip(&imp.accounts) {
                let f = self.ws.flow(self.accounts.resistors[acc].bond);
                let s = match &g.elements()[r.index()].kind {
                    Kind::R(Law::Linear(c)) => *c,
                    Kind::R(Law::Nonlinear(l)) => l.derivative(f),
                    _ => 0.0,
                };
                slopes.push(s);
                d_total[j] += s;
            }
            flow[j] = combine(&imp.d.flow, x);
            rate[j] = combine(&imp.d.flow, dx);
        }
        if refresh || self.responses.len() != k * n {
            self.refresh_responses(t, x, dx)?;
        }
        let mut g = vec![0.0; k * k];
        for (i, imp) in self.implicit.iter().enumerate() {
            for j in 0..k {
                g[i * k + j] = combine(&imp.d.flow, &self.responses[j * n..(j + 1) * n]);
            }
        }
        let b: Vec<f64> = rate.iter().map(|a| h * a).collect();
        let mut taus = vec![0.0; k];
        if !self
            .solver
            .solve(h, |i, j| g[i * k + j], &d_total, &b, &mut taus)
        {
            return Err(IntegrateError::NonFiniteRates(t));
        }
        let ns = self.accounts.sources.len();
        let mut at = 0;
        for (j, imp) in self.implicit.iter().enumerate() {
            let tau = taus[j];
            for (v, r) in dx[..n].iter_mut().zip(&self.responses[j * n..(j + 1) * n]) {
                *v += r * tau;
            }
            for &acc in &imp.accounts {
                let share = if d_total[j] != 0.0 {
                    slopes[at] / d_total[j]
                } else {
                    0.0
                };
                dx[n + ns + acc] -= tau * flow[j] * share;
                at += 1;
            }
        }
        Ok(())
    }
}

impl System<'_> {
    /// The augmented rates, as [`OdeSystem::rhs`] (the same bits), with
    /// every bond signal current afterwards in [`System::workspace`]: a
    /// stage computes only what the rates and the ledger need.
    pub fn rhs_all(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        self.evaluate(t, x, dx)?;
        self.account_powers(dx);
        Ok(())
    }

    /// The ledger's rates: each source's power in and each resistor's
    /// power dissipated, once the model's rates are in `dx`.
    fn account_powers(&self, dx: &mut [f64]) {
        let (n, ns) = (self.n, self.accounts.sources.len());
        let (src, res) = dx[n..].split_at_mut(ns);
        self.accounts.source_powers(&self.ws, src);
        self.accounts.resistor_powers(&self.ws, res);
    }
}

/// Systems whose models are one [`ModelBatch`], evaluated side by side:
/// each lane's rates, ledger rates and bond signals are the bits of its
/// own [`System`]'s. For sweeps: one graph per parameter set, run in
/// lanes.
pub struct SystemBatch<'m> {
    systems: Vec<System<'m>>,
    batch: ModelBatch,
    /// Whether the last evaluation was solved side by side (its signals
    /// are then read from the batch, not the lanes' workspaces).
    in_lanes: bool,
}

impl<'m> SystemBatch<'m> {
    /// `systems` side by side, or `systems` back when their models are not
    /// one batch ([`ModelBatch::new`]) or one of them takes dissipators
    /// implicitly (which a batch does not).
    pub fn new(systems: Vec<System<'m>>) -> Result<SystemBatch<'m>, Vec<System<'m>>> {
        let models: Vec<&Model> = systems.iter().map(|s| s.model).collect();
        let accounts = |s: &System<'_>| {
            let a = &s.accounts;
            let key = |v: &[super::ledger::Entry]| -> Vec<(usize, u64)> {
                v.iter()
                    .map(|e| (e.bond.index(), e.sign.to_bits()))
                    .collect()
            };
            (key(&a.sources), key(&a.resistors))
        };
        let same = systems.iter().all(|s| accounts(s) == accounts(&systems[0]));
        match ModelBatch::new(&models) {
            Some(batch) if same && systems.iter().all(|s| s.implicit.is_empty()) => {
                Ok(SystemBatch {
                    systems,
                    batch,
                    in_lanes: false,
                })
            }
            _ => Err(systems),
        }
    }

    /// The lanes' systems.
    pub fn systems(&self) -> &[System<'m>] {
        &self.systems
    }

    /// Lane `lane`'s system (its inputs, its ledger).
    pub fn system_mut(&mut self, lane: usize) -> &mut System<'m> {
        &mut self.systems[lane]
    }

    /// Each lane's [`OdeSystem::rhs`] at `(t, xs[l])` into `dxs[l]` (the
    /// augmented state), or its [`System::rhs_all`] when `full`; an error
    /// names the first lane whose implicit system was singular. Read its
    /// bond signals with [`SystemBatch::effort`]: a lane's
    /// [`System::workspace`] holds the evaluation only where the batch
    /// could not solve it side by side ([`ModelBatch::solve_lanes`]).
    pub fn rhs(
        &mut self,
        full: bool,
        t: f64,
        xs: &[Vec<f64>],
        dxs: &mut [Vec<f64>],
    ) -> Result<(), (usize, IntegrateError)> {
        assert_eq!(xs.len(), self.systems.len(), "one state per lane");
        assert_eq!(dxs.len(), self.systems.len(), "one rate per lane");
        for (l, (s, x)) in self.systems.iter_mut().zip(xs).enumerate() {
            s.apply_signals(t);
            self.batch.load(l, t, &x[..s.n], &s.u);
        }
        self.batch.exec(full, t);
        self.in_lanes = self.batch.solve_lanes();
        if self.in_lanes {
            // Solved side by side: the rates and the ledger's powers read
            // in lanes.
            let (n, a) = (self.systems[0].n, &self.systems[0].accounts);
            for k in 0..n {
                let v = self.batch.rate_lanes(k);
                dxs.iter_mut().zip(v).for_each(|(dx, v)| dx[k] = v);
            }
            let entries = a.sources.iter().chain(&a.resistors);
            for (i, e) in entries.enumerate() {
                let (ef, fl) = (
                    self.batch.effort_lanes(e.bond),
                    self.batch.flow_lanes(e.bond),
                );
                for (l, dx) in dxs.iter_mut().enumerate() {
                    dx[n + i] = e.power(ef[l], fl[l]);
                }
            }
            return Ok(());
        }
        for (l, (s, dx)) in self.systems.iter_mut().zip(dxs).enumerate() {
            self.batch
                .finish(l, t, &mut s.ws, &mut dx[..s.n])
                .map_err(|e| (l, IntegrateError::from(e)))?;
            s.account_powers(dx);
        }
        Ok(())
    }

    /// The effort on bond `b` in lane `lane` after [`SystemBatch::rhs`]
    /// (after a stage, only a source's or resistor's bond).
    pub fn effort(&self, lane: usize, b: super::graph::BondId) -> f64 {
        if self.in_lanes {
            self.batch.effort_lanes(b)[lane]
        } else {
            self.systems[lane].ws.effort(b)
        }
    }
}

impl LaneSystem for SystemBatch<'_> {
    fn rhs_lanes(
        &mut self,
        t: f64,
        xs: &[Vec<f64>],
        dxs: &mut [Vec<f64>],
    ) -> Result<(), (usize, IntegrateError)> {
        self.rhs(false, t, xs, dxs)
    }
}

/// `sum of x[k] * c` over `terms`, in order (one term: `x[k] * c`, exactly).
pub fn combine(terms: &[(usize, f64)], x: &[f64]) -> f64 {
    terms
        .iter()
        .map(|&(k, c)| x[k] * c)
        .reduce(|a, b| a + b)
        .unwrap_or(0.0)
}

/// Rows reserved up front for a series or a sampling; more are grown as
/// they come.
const PREALLOCATED_ROWS: usize = 1 << 16;

/// Integrates `system` from `x0` at `t0`, sampling the augmented state at
/// each of `times` (increasing, from `t0`), with inputs held constant.
pub fn sample(
    system: &mut System<'_>,
    integrator: &mut dyn Integrator,
    t0: f64,
    x0: &[f64],
    times: &[f64],
) -> Result<Vec<Vec<f64>>, IntegrateError> {
    let mut x = system.initial_state(x0);
    let mut t = t0;
    // Grown as samples are taken, from a bounded start: a request's size is
    // checked against its budget, not against the machine's memory.
    let mut out = Vec::with_capacity(times.len().min(PREALLOCATED_ROWS));
    for &ts in times {
        if ts < t {
            return Err(IntegrateError::SampleOrder { sample: ts, t });
        }
        integrator.advance(system, &mut t, &mut x, ts)?;
        out.push(x.clone());
    }
    Ok(out)
}

/// The physical domain of a bond, for the units of its effort and flow and
/// of the states integrated from them. The engine computes the same in any
/// domain; the domain only names units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Domain {
    /// Voltage (V) and current (A).
    Electrical,
    /// Torque (N m) and angular speed (rad/s).
    Rotational,
    /// Force (N) and speed (m/s).
    Translational,
    /// Pressure (Pa) and volume flow (m^3/s).
    Hydraulic,
}

impl Domain {
    /// Every domain with its name in a model file.
    pub const ALL: [(&'static str, Domain); 4] = [
        ("electrical", Domain::Electrical),
        ("rotational", Domain::Rotational),
        ("translational", Domain::Translational),
        ("hydraulic", Domain::Hydraulic),
    ];
    /// SI units of effort, flow, momentum (the effort's integral) and
    /// displacement (the flow's integral).
    pub fn units(self) -> [&'static str; 4] {
        match self {
            Domain::Electrical => ["V", "A", "V s", "C"],
            Domain::Rotational => ["N m", "rad/s", "N m s", "rad"],
            Domain::Translational => ["N", "m/s", "N s", "m"],
            Domain::Hydraulic => ["Pa", "m^3/s", "Pa s", "m^3"],
        }
    }
}

/// Units where no domain is given: named by what they are.
const GENERIC_UNITS: [&str; 4] = ["effort", "flow", "effort s", "flow s"];

/// One column of a [`Series`].
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Name, e.g. `e.b1` (effort on bond b1) or `state.L`.
    pub name: String,
    /// Unit, SI where the bond's domain is known.
    pub unit: String,
}

/// A run sampled over time: the time, every state, every bond's effort and
/// flow, and the energy ledger (supplied per source, dissipated per
/// resistor, stored per storage element, and the balance's residual).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The columns, `t` first.
    pub columns: Vec<Column>,
    /// One row per sample, in column order.
    pub rows: Vec<Vec<f64>>,
}

impl Series {
    /// The series as CSV: a header of `name (unit)`, then one line per
    /// sample, every number with 17 significant digits (round-trips f64).
    pub fn to_csv(&self) -> String {
        // Element and bond names are the file's: quoted where CSV needs it.
        let mut s = crate::output::csv_record(
            self.columns
                .iter()
                .map(|c| format!("{} ({})", c.name, c.unit)),
        );
        s.push('\n');
        for row in &self.rows {
            let line: Vec<String> = row.iter().map(|v| format!("{v:.16e}")).collect();
            s.push_str(&line.join(","));
            s.push('\n');
        }
        s
    }
    /// The column index of `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c.name == name)
    }

    /// The ledger between the first and the last sample, from the
    /// series' own `supplied.`, `dissipated.` and `stored.` columns.
    pub fn ledger(&self) -> Ledger {
        let (Some(first), Some(last)) = (self.rows.first(), self.rows.last()) else {
            return Ledger::default();
        };
        let accounts = |prefix: &str, row: &dyn Fn(usize) -> f64| -> Vec<(String, f64)> {
            self.columns
                .iter()
                .enumerate()
                .filter_map(|(k, c)| c.name.strip_prefix(prefix).map(|n| (n.to_owned(), row(k))))
                .collect()
        };
        Ledger {
            supplied: accounts("supplied.", &|k| last[k] - first[k]),
            dissipated: accounts("dissipated.", &|k| last[k] - first[k]),
            stored_start: accounts("stored.", &|k| first[k]),
            stored_end: accounts("stored.", &|k| last[k]),
        }
    }
}

/// Why [`series`] stopped.
#[derive(Debug, thiserror::Error)]
pub enum SeriesError {
    /// The integrator or the model failed.
    #[error(transparent)]
    Integrate(#[from] IntegrateError),
    /// A sample holds a value that is not finite.
    #[error(
        "the run diverged: {column} is {value} at t = {t} s (the last finite sample is at t = {last_finite} s); {hint}"
    )]
    Diverged {
        /// The first non-finite column, with its unit.
        column: String,
        /// Its value.
        value: f64,
        /// The sample's time, s.
        t: f64,
        /// The previous sample's time, s.
        last_finite: f64,
        /// What to do about it.
        hint: String,
    },
}

/// A fixed step and how to build its integrator, for [`series`] to say
/// which step would be stable when a run diverges.
pub type StepCheck<'a> = (
    f64,
    &'a dyn Fn(f64) -> Result<Box<dyn Integrator>, IntegrateError>,
);

/// Integrates `system` from model state `x0` at `t0` and samples every
/// state, bond signal and ledger account at each of `times` (increasing,
/// from `t0`). `domain_of` gives a bond's domain for the units (`None`:
/// generic). A sample that is not finite stops the run with
/// [`SeriesError::Diverged`]; for a fixed-step run (`fixed`), the error
/// says whether the step is stable at the last finite sample and, if not,
/// which step is.
pub fn series(
    system: &mut System<'_>,
    integrator: &mut dyn Integrator,
    t0: f64,
    x0: &[f64],
    times: &[f64],
    domain_of: &dyn Fn(super::graph::BondId) -> Option<Domain>,
    fixed: Option<StepCheck<'_>>,
) -> Result<Series, SeriesError> {
    let model = system.model;
    let g = model.graph();
    let units = |b: super::graph::BondId| domain_of(b).map_or(GENERIC_UNITS, Domain::units);
    let col = |name: String, unit: &str| Column {
        name,
        unit: unit.to_owned(),
    };
    let mut columns = vec![col("t".into(), "s")];
    for st in model.states() {
        let u = units(st.bond);
        let unit = match st.kind {
            super::compile::StateKind::Momentum => u[2],
            _ => u[3],
        };
        columns.push(col(format!("state.{}", st.name), unit));
    }
    for (k, b) in g.bonds().iter().enumerate() {
        let u = units(super::graph::BondId(k as u32));
        columns.push(col(format!("e.{}", b.name), u[0]));
        columns.push(col(format!("f.{}", b.name), u[1]));
    }
    let element = |e: super::graph::ElementId| g.elements()[e.index()].name.clone();
    let accounts = system.accounts.clone();
    for e in &accounts.sources {
        columns.push(col(format!("supplied.{}", element(e.element)), "J"));
    }
    for e in &accounts.resistors {
        columns.push(col(format!("dissipated.{}", element(e.element)), "J"));
    }
    for e in &accounts.storages {
        columns.push(col(format!("stored.{}", element(e.element)), "J"));
    }
    columns.push(col("residual".into(), "J"));

    let (n, ns, nr) = (system.n, accounts.sources.len(), accounts.resistors.len());
    let mut x = system.initial_state(x0);
    let mut dx = vec![0.0; x.len()];
    let mut stored = vec![0.0; accounts.storages.len()];
    system.evaluate(t0, &x, &mut dx)?;
    accounts.stored(model, &system.ws, &x[..n], &mut stored);
    let stored0: f64 = stored.iter().sum();
    let mut t = t0;
    let mut rows = Vec::with_capacity(times.len().min(PREALLOCATED_ROWS));
    let mut x_before = x.clone();
    for &ts in times {
        if ts < t {
            return Err(IntegrateError::SampleOrder { sample: ts, t }.into());
        }
        let last_finite = t;
        x_before.copy_from_slice(&x);
        integrator.advance(system, &mut t, &mut x, ts)?;
        let mut row = Vec::with_capacity(columns.len());
        row.push(ts);
        row.extend_from_slice(&x[..n]);
        // A state that is already not finite makes the evaluation
        // meaningless; the row is judged below.
        if x[..n].iter().all(|v| v.is_finite()) {
            system.evaluate(ts, &x, &mut dx)?;
            for k in 0..g.bonds().len() {
                let b = super::graph::BondId(k as u32);
                row.push(system.ws.effort(b));
                row.push(system.ws.flow(b));
            }
            accounts.stored(model, &system.ws, &x[..n], &mut stored);
        } else {
            row.resize(1 + n + 2 * g.bonds().len(), f64::NAN);
            stored.fill(f64::NAN);
        }
        row.extend_from_slice(&x[n..n + ns + nr]);
        row.extend_from_slice(&stored);
        let supplied: f64 = x[n..n + ns].iter().sum();
        let dissipated: f64 = x[n + ns..n + ns + nr].iter().sum();
        row.push(supplied - dissipated - (stored.iter().sum::<f64>() - stored0));
        if let Some(k) = row.iter().position(|v| !v.is_finite()) {
            let c = &columns[k];
            let hint = divergence_hint(system, fixed, last_finite, &x_before[..n]);
            return Err(SeriesError::Diverged {
                column: format!("{} ({})", c.name, c.unit),
                value: row[k],
                t: ts,
                last_finite,
                hint,
            });
        }
        rows.push(row);
    }
    Ok(Series { columns, rows })
}

/// What to do about a divergence after `t`, from state `x`: for a fixed
/// step, whether that step is stable there and which one is.
fn divergence_hint(
    system: &mut System<'_>,
    fixed: Option<StepCheck<'_>>,
    t: f64,
    x: &[f64],
) -> String {
    let Some((h, make)) = fixed else {
        return "the adaptive integrator kept its error bound, so the model itself diverges (a source or a negative parameter feeding energy in)".into();
    };
    let scheme = make(h).map_or_else(|_| "the integrator".to_owned(), |i| i.name().to_owned());
    match super::stability::check_step(system, make, t, x, h) {
        Ok(c) if !c.is_stable() => format!(
            "{} (at the last finite sample); or use an adaptive integrator",
            c.explain(&scheme)
        ),
        Ok(c) if c.allowed > 1.0 + super::stability::GROWTH_TOLERANCE => format!(
            "the model itself grows there: its fastest growing mode multiplies a departure by {:.3e} per step of {h:e} s ({:.3e} 1/s), and {scheme} follows it stably; check the signs of the parameters and sources",
            c.allowed,
            c.allowed.ln() / h
        ),
        Ok(_) => format!(
            "{scheme} at a step of {h:e} s is stable at the last finite sample, so the growth came later in the interval: try a step of {:e} s or an adaptive integrator",
            super::stability::suggested_step(h / 2.0)
        ),
        Err(e) => format!(
            "the rates are not usable at the last finite sample ({e}): try a smaller step or an adaptive integrator"
        ),
    }
}

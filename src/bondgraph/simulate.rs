//! A compiled model as an ODE system for the integrators, with the energy
//! ledger's supplied and dissipated energies integrated alongside the state
//! (by the same integrator, so they are as accurate as the state itself).

use super::compile::{Model, Workspace};
use super::integrate::{IntegrateError, Integrator, OdeSystem};
use super::ledger::{Accounts, Ledger};

/// A model, its workspace and inputs, as an [`OdeSystem`] over
/// `[x, energy supplied per source, energy dissipated per resistor]`.
pub struct System<'m> {
    model: &'m Model,
    ws: Workspace,
    accounts: Accounts,
    u: Vec<f64>,
    n: usize,
}

impl<'m> System<'m> {
    /// The system of a model with all inputs zero.
    pub fn new(model: &'m Model) -> System<'m> {
        let accounts = Accounts::of(model);
        System {
            ws: model.workspace(),
            u: vec![0.0; model.n_inputs()],
            n: model.n_states(),
            model,
            accounts,
        }
    }
    /// The model.
    pub fn model(&self) -> &'m Model {
        self.model
    }
    /// Sets the inputs, held until changed.
    pub fn set_inputs(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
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
        let n = self.n;
        self.model
            .evaluate(&mut self.ws, t, &x[..n], &self.u, &mut dx[..n])
            .map_err(|e| IntegrateError::Rhs(e.to_string()))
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
        let n = self.n;
        self.model
            .evaluate_positions(&mut self.ws, t, &x[..n], &self.u, &mut dx[..n])
            .map_err(|e| IntegrateError::Rhs(e.to_string()))
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        self.evaluate(t, x, dx)?;
        let (n, ns) = (self.n, self.accounts.sources.len());
        let (src, res) = dx[n..].split_at_mut(ns);
        self.accounts.source_powers(&self.ws, src);
        self.accounts.resistor_powers(&self.ws, res);
        Ok(())
    }
}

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
    let mut out = Vec::with_capacity(times.len());
    for &ts in times {
        if ts < t {
            return Err(IntegrateError::Invalid(format!(
                "sample time {ts} is before {t}"
            )));
        }
        integrator.advance(system, &mut t, &mut x, ts)?;
        out.push(x.clone());
    }
    Ok(out)
}

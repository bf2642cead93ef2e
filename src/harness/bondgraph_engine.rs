//! The bond-graph side of the harness: a robot's generated bond graph on
//! the engine, stepped with the integrator the options name (RK4 or MuJoCo's
//! semi-implicit Euler) or with the adaptive reference solver, behind the
//! [`Engine`] trait.

use super::engine::{Engine, EngineError, JointState, Sample};
use crate::bondgraph::integrate::{Dopri5, Integrator, OdeSystem};
use crate::bondgraph::ledger::Ledger;
use crate::bondgraph::simulate::System;
use crate::robot::Integrator as IntegratorKind;
use crate::robot::bondgraph::RobotGraph;

/// How the bond graph is integrated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scheme {
    /// The same fixed-step scheme as MuJoCo.
    Fixed(IntegratorKind),
    /// Adaptive DOPRI5 at this relative tolerance (absolute: 1e-3 of it).
    Adaptive(f64),
}

/// A robot's bond graph and its state.
pub struct BondGraphEngine<'a> {
    arm: &'a RobotGraph,
    inputs: Vec<f64>,
    system: System<'a>,
    integrator: Box<dyn Integrator>,
    x: Vec<f64>,
    x_start: Vec<f64>,
    dx: Vec<f64>,
    t: f64,
    steps: u64,
    dt: f64,
    /// Whether `dx` holds the rates at the current state and inputs (set by
    /// `evaluate`), so `step` can start from them.
    dx_current: bool,
    scheme: Scheme,
}

impl<'a> BondGraphEngine<'a> {
    /// An engine stepping `arm` by `dt` with `scheme`.
    pub fn new(arm: &'a RobotGraph, scheme: Scheme, dt: f64) -> Result<Self, EngineError> {
        let integrator: Box<dyn Integrator> = match scheme {
            Scheme::Fixed(kind) => kind.integrator(dt)?,
            Scheme::Adaptive(rtol) => Box::new(Dopri5::new(rtol, rtol * 1e-3)?),
        };
        let system = System::new(&arm.model);
        let n = system.dim();
        Ok(BondGraphEngine {
            arm,
            inputs: vec![0.0; arm.model.n_inputs()],
            system,
            integrator,
            x: vec![0.0; n],
            x_start: vec![0.0; n],
            dx: vec![0.0; n],
            t: 0.0,
            steps: 0,
            dt,
            dx_current: false,
            scheme,
        })
    }

    /// The energy ledger from the last reset to now.
    pub fn ledger(&mut self) -> Result<Ledger, EngineError> {
        self.system
            .ledger(0.0, &self.x_start, self.t, &self.x)
            .map_err(EngineError::from)
    }

    /// The robot's graph.
    pub fn graph(&self) -> &'a RobotGraph {
        self.arm
    }

    fn set_u(&mut self, u: &[f64]) {
        self.arm.inputs_into(u, &[], &mut self.inputs);
        if self.inputs != self.system.inputs() {
            self.dx_current = false;
        }
        self.system.set_inputs(&self.inputs);
    }
}

impl Engine for BondGraphEngine<'_> {
    fn name(&self) -> &'static str {
        "bondgraph"
    }

    fn n_joints(&self) -> usize {
        self.arm.joints.len()
    }

    fn reset(&mut self, q: &[f64]) -> Result<(), EngineError> {
        self.x = self.system.initial_state(&self.arm.rest_state(q));
        self.x_start = self.x.clone();
        self.t = 0.0;
        self.steps = 0;
        self.dx_current = false;
        Ok(())
    }

    fn state(&self) -> JointState {
        let j = &self.arm.joints;
        JointState {
            t: self.t,
            q: j.iter().map(|h| self.x[h.angle_state]).collect(),
            qd: j
                .iter()
                .map(|h| self.x[h.momentum_state] * h.momentum_factor)
                .collect(),
            i: j.iter()
                .map(|h| h.current_state.map_or(0.0, |s| self.x[s] / h.inductance))
                .collect(),
        }
    }

    fn evaluate(&mut self, u: &[f64]) -> Result<Sample, EngineError> {
        self.set_u(u);
        self.system.rhs_all(self.t, &self.x, &mut self.dx)?;
        self.dx_current = true;
        let s = self.state();
        let j = &self.arm.joints;
        let ws = self.system.workspace();
        let tau = j.iter().map(|h| ws.effort(h.effort_bond)).collect();
        let qdd = j
            .iter()
            .map(|h| self.dx[h.momentum_state] * h.momentum_factor)
            .collect();
        Ok(Sample::new(s, qdd, u, tau))
    }

    fn step(&mut self, u: &[f64]) -> Result<(), EngineError> {
        self.set_u(u);
        let t_end = self.t + self.dt;
        let mut t = self.t;
        let result = if self.dx_current {
            // The rates `evaluate` just computed are the first stage.
            self.integrator
                .advance_from(&mut self.system, &mut t, &mut self.x, t_end, &self.dx)
        } else {
            self.integrator
                .advance(&mut self.system, &mut t, &mut self.x, t_end)
        };
        self.dx_current = false;
        // A diverging fixed-step run shows as a singular implicit system (the
        // moduli turn NaN) or a non-finite state: name it as instability.
        let bad_state = self.x.iter().position(|v| !v.is_finite());
        if result.is_err() || bad_state.is_some() {
            let states = self.arm.model.states();
            let what = match (bad_state, &result) {
                // The augmented state: the model's states, then the energy
                // ledger's accounts.
                (Some(k), _) if k < states.len() => {
                    format!("state `{}` became {}", states[k].name, self.x[k])
                }
                (Some(k), _) => format!(
                    "energy account {} of the ledger became {}",
                    k - states.len(),
                    self.x[k]
                ),
                (None, Err(e)) => e.to_string(),
                (None, Ok(())) => unreachable!("checked above"),
            };
            let hint = match self.scheme {
                Scheme::Fixed(_) => format!(
                    "the run is unstable: the step {} s is probably above the scheme's stability limit for the fastest mode (an electromechanical or stiff one); try a step four times smaller",
                    self.dt
                ),
                Scheme::Adaptive(_) => "the adaptive solver failed".to_owned(),
            };
            return Err(EngineError::Diverged {
                t: self.t,
                what,
                hint,
            });
        }
        // Time from the step count, as the run loop and MuJoCo keep it.
        self.steps += 1;
        self.t = self.steps as f64 * self.dt;
        Ok(())
    }

    fn timestep(&self) -> f64 {
        self.dt
    }
}

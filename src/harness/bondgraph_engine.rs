//! The bond-graph side of the harness: the arm's bond graph on the engine,
//! stepped with the integrator the parameter file names (RK4 or MuJoCo's
//! semi-implicit Euler) or with the adaptive reference solver, behind the
//! [`Engine`] trait.

use super::engine::{Engine, EngineError, JointState, Sample};
use crate::arm::bondgraph::ArmGraph;
use crate::arm::params::Integrator as IntegratorKind;
use crate::bondgraph::integrate::{Dopri5, Integrator, OdeSystem, Rk4, SemiImplicitEuler};
use crate::bondgraph::ledger::Ledger;
use crate::bondgraph::simulate::System;

/// How the bond graph is integrated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scheme {
    /// The same fixed-step scheme as MuJoCo.
    Fixed(IntegratorKind),
    /// Adaptive DOPRI5 at this relative tolerance (absolute: 1e-3 of it).
    Adaptive(f64),
}

/// The arm's bond graph and its state.
pub struct BondGraphEngine<'a> {
    arm: &'a ArmGraph,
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
}

impl<'a> BondGraphEngine<'a> {
    /// An engine stepping `arm` by `dt` with `scheme`.
    pub fn new(arm: &'a ArmGraph, scheme: Scheme, dt: f64) -> Result<Self, EngineError> {
        let bad =
            |e: crate::bondgraph::integrate::IntegrateError| EngineError::Invalid(e.to_string());
        let integrator: Box<dyn Integrator> = match scheme {
            Scheme::Fixed(IntegratorKind::Rk4) => Box::new(Rk4::new(dt).map_err(bad)?),
            Scheme::Fixed(IntegratorKind::Euler) => {
                Box::new(SemiImplicitEuler::new(dt).map_err(bad)?)
            }
            Scheme::Adaptive(rtol) => Box::new(Dopri5::new(rtol, rtol * 1e-3).map_err(bad)?),
        };
        let system = System::new(&arm.model);
        let n = system.dim();
        Ok(BondGraphEngine {
            arm,
            system,
            integrator,
            x: vec![0.0; n],
            x_start: vec![0.0; n],
            dx: vec![0.0; n],
            t: 0.0,
            steps: 0,
            dt,
            dx_current: false,
        })
    }

    /// The energy ledger from the last reset to now.
    pub fn ledger(&mut self) -> Result<Ledger, EngineError> {
        self.system
            .ledger(0.0, &self.x_start, self.t, &self.x)
            .map_err(|e| EngineError::Invalid(e.to_string()))
    }

    /// The arm's graph.
    pub fn arm(&self) -> &'a ArmGraph {
        self.arm
    }

    fn set_u(&mut self, u: [f64; 2]) {
        let inputs = self.arm.input_vector(&u, &[0.0, 0.0]);
        if inputs != self.system.inputs() {
            self.dx_current = false;
        }
        self.system.set_inputs(&inputs);
    }
}

impl Engine for BondGraphEngine<'_> {
    fn name(&self) -> &'static str {
        "bondgraph"
    }

    fn reset(&mut self, q: [f64; 2]) -> Result<(), EngineError> {
        self.x = self.system.initial_state(&self.arm.rest_state(&q));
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
            q: std::array::from_fn(|k| self.x[j[k].angle_state]),
            qd: std::array::from_fn(|k| self.x[j[k].momentum_state] * j[k].momentum_factor),
            i: std::array::from_fn(|k| self.x[j[k].current_state] / j[k].inductance),
        }
    }

    fn evaluate(&mut self, u: [f64; 2]) -> Result<Sample, EngineError> {
        self.set_u(u);
        self.system
            .rhs(self.t, &self.x, &mut self.dx)
            .map_err(|e| EngineError::Invalid(e.to_string()))?;
        self.dx_current = true;
        let s = self.state();
        let j = &self.arm.joints;
        let ws = self.system.workspace();
        let tau: [f64; 2] = std::array::from_fn(|k| ws.effort(j[k].gearbox_bond));
        let qdd = std::array::from_fn(|k| self.dx[j[k].momentum_state] * j[k].momentum_factor);
        Ok(Sample::new(s, qdd, u, tau))
    }

    fn step(&mut self, u: [f64; 2]) -> Result<(), EngineError> {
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
        result.map_err(|e| EngineError::Invalid(format!("bond graph at t = {} s: {e}", self.t)))?;
        // Time from the step count, as the run loop and MuJoCo keep it.
        self.steps += 1;
        self.t = self.steps as f64 * self.dt;
        Ok(())
    }

    fn timestep(&self) -> f64 {
        self.dt
    }
}

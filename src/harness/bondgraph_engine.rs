//! The bond-graph side of the harness: a bond graph attached to a robot's
//! joints ([`JointPorts`]) on the engine, stepped with the integrator the
//! options name (RK4 or MuJoCo's semi-implicit Euler) or with the adaptive
//! reference solver, behind the [`Engine`] trait. The graph is a robot's
//! generated one, or a user's model file attached to the robot
//! ([`super::user_model`]).

use super::engine::{Engine, EngineError, JointState, LaneEngine, Sample, refill};
use crate::bondgraph::graph::{BondId, InputId};
use crate::bondgraph::integrate::{Dopri5, IntegrateError, Integrator, OdeSystem, Rk4Lanes};
use crate::bondgraph::ledger::Ledger;
use crate::bondgraph::simulate::{ImplicitDissipator, System, SystemBatch};
use crate::robot::Integrator as IntegratorKind;
use crate::robot::bondgraph::RobotGraph;

/// Where the harness reads and drives one joint of a bond graph: every
/// joint signal a state read (no evaluation), as matched integration needs.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPorts {
    /// The input that carries the joint's command (a supply voltage with a
    /// drive, else a torque or force).
    pub command: InputId,
    /// State index of the joint coordinate (a displacement).
    pub angle_state: usize,
    /// The joint speed as a constant combination of momentum states:
    /// `qd = sum of x[k] * c` over `(k, c)`, `qdd` the same of their rates.
    /// One term for the generated graph (the storage rule's state).
    pub speed: Vec<(usize, f64)>,
    /// State index of the winding's flux linkage, with a drive.
    pub current_state: Option<usize>,
    /// The winding's inductance, H: `i = x[current_state] / inductance`.
    pub inductance: f64,
    /// The bond whose effort is the torque (force) on the link.
    pub effort_bond: BondId,
}

pub use crate::bondgraph::simulate::combine;

/// The dissipators of a generated graph's joints `joints` (indices into
/// its joints) for the linearly implicit Euler: each joint's damping and
/// Coulomb friction R's, its speed's momentum state, and its torque input
/// (on the same junction). A joint with neither R gives none.
pub fn robot_dissipators(
    g: &RobotGraph,
    joints: &[usize],
) -> Result<Vec<ImplicitDissipator>, EngineError> {
    joints
        .iter()
        .map(|&k| {
            g.joints.get(k).ok_or_else(|| {
                EngineError::Implicit(format!(
                    "joint #{k} is to be taken implicitly, but the graph has {} joints",
                    g.joints.len()
                ))
            })
        })
        .filter(|j| j.as_ref().map_or(true, |j| !j.resistors.is_empty()))
        .map(|j| {
            j.map(|j| ImplicitDissipator {
                resistors: j.resistors.clone(),
                flow: vec![(j.momentum_state, j.momentum_factor)],
                input: j.torque,
            })
        })
        .collect()
}

/// The ports of a generated graph's joints.
pub fn robot_ports(g: &RobotGraph) -> Vec<JointPorts> {
    g.joints
        .iter()
        .map(|j| JointPorts {
            command: j.voltage.unwrap_or(j.torque),
            angle_state: j.angle_state,
            speed: vec![(j.momentum_state, j.momentum_factor)],
            current_state: j.current_state,
            inductance: j.inductance,
            effort_bond: j.effort_bond,
        })
        .collect()
}

/// How the bond graph is integrated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scheme {
    /// The same fixed-step scheme as MuJoCo.
    Fixed(IntegratorKind),
    /// Adaptive DOPRI5 at this relative tolerance (absolute: 1e-3 of it).
    Adaptive(f64),
}

/// Names what went out of its domain when a run stops: given the time and
/// the last two finite states (the latest first) and the inputs, a sentence
/// (e.g. "`arm`'s modulus: log of -0.2 at t = 0.31 s"), or `None`.
pub type Explain<'a> = Box<dyn Fn(f64, &[f64], &[f64], &[f64]) -> Option<String> + 'a>;

/// A bond graph attached to a robot's joints, and its state.
pub struct BondGraphEngine<'a> {
    ports: Vec<JointPorts>,
    /// Names a domain error when the run stops (a user's expressions).
    explain: Option<Explain<'a>>,
    /// The last two states before the current one, for `explain`.
    history: [Vec<f64>; 2],
    /// The state at rest, joint coordinates aside.
    rest: Vec<f64>,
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
    /// An engine stepping a robot's generated graph `arm` by `dt` with `scheme`.
    pub fn new(arm: &'a RobotGraph, scheme: Scheme, dt: f64) -> Result<Self, EngineError> {
        BondGraphEngine::on(
            System::new(&arm.model),
            robot_ports(arm),
            vec![0.0; arm.model.n_states()],
            scheme,
            dt,
        )
    }

    /// An engine stepping `system` by `dt` with `scheme`, its joints at
    /// `ports`, at rest in `rest` (the model's state, joint coordinates
    /// aside; they are set at each reset).
    pub fn on(
        system: System<'a>,
        ports: Vec<JointPorts>,
        rest: Vec<f64>,
        scheme: Scheme,
        dt: f64,
    ) -> Result<Self, EngineError> {
        let integrator: Box<dyn Integrator> = match scheme {
            Scheme::Fixed(kind) => kind.integrator(dt)?,
            Scheme::Adaptive(rtol) => Box::new(Dopri5::new(rtol, rtol * 1e-3)?),
        };
        let n = system.dim();
        let inputs = system.inputs().to_vec();
        Ok(BondGraphEngine {
            explain: None,
            history: [vec![0.0; n], vec![0.0; n]],
            ports,
            rest,
            inputs,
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

    /// The same engine with `dissipators` taken implicitly by the linearly
    /// implicit Euler ([`System::set_implicit`]); an error names what does
    /// not fit the model.
    pub fn implicit(mut self, dissipators: Vec<ImplicitDissipator>) -> Result<Self, EngineError> {
        self.system
            .set_implicit(dissipators)
            .map_err(|e| EngineError::Implicit(e.to_string()))?;
        Ok(self)
    }

    /// Has `explain` name what went out of its domain when a run stops.
    pub fn explaining(mut self, explain: Explain<'a>) -> Self {
        self.explain = Some(explain);
        self
    }

    /// The joints' ports.
    pub fn ports(&self) -> &[JointPorts] {
        &self.ports
    }

    /// The joints' coordinates, speeds and currents into `q`, `qd`, `i`.
    fn joint_state(&self, q: &mut Vec<f64>, qd: &mut Vec<f64>, i: &mut Vec<f64>) {
        joint_state(&self.ports, &self.x, q, qd, i)
    }

    fn set_u(&mut self, u: &[f64]) {
        for (p, v) in self.ports.iter().zip(u) {
            self.inputs[p.command.index()] = *v;
        }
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
        self.ports.len()
    }

    fn reset(&mut self, q: &[f64]) -> Result<(), EngineError> {
        let mut x0 = self.rest.clone();
        for (p, v) in self.ports.iter().zip(q) {
            x0[p.angle_state] = *v;
        }
        self.x = self.system.initial_state(&x0);
        self.x_start = self.x.clone();
        self.t = 0.0;
        self.steps = 0;
        self.dx_current = false;
        self.integrator.restart();
        Ok(())
    }

    fn state_into(&self, out: &mut JointState) {
        out.t = self.t;
        self.joint_state(&mut out.q, &mut out.qd, &mut out.i);
    }

    fn evaluate_into(&mut self, u: &[f64], out: &mut Sample) -> Result<(), EngineError> {
        self.set_u(u);
        self.system.rhs_all(self.t, &self.x, &mut self.dx)?;
        self.dx_current = true;
        let ws = self.system.workspace();
        evaluated(
            &self.ports,
            |b| ws.effort(b),
            self.t,
            &self.x,
            &self.dx,
            u,
            out,
        );
        Ok(())
    }

    fn step(&mut self, u: &[f64]) -> Result<(), EngineError> {
        self.set_u(u);
        if self.explain.is_some() {
            self.history.swap(0, 1);
            self.history[0].copy_from_slice(&self.x);
        }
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
        if let Some(what) = failure(&self.system, &self.x, &result) {
            let domain = self
                .explain
                .as_ref()
                .and_then(|f| f(self.t, &self.history[0], &self.history[1], &self.inputs));
            if let Some(d) = domain {
                return Err(EngineError::Diverged {
                    t: self.t,
                    what: format!("{what}: {d}"),
                    hint: "the model's expression is outside its domain there".into(),
                });
            }
            return Err(diverged(self.scheme, self.dt, self.t, what));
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

/// What went wrong in a step that left `x` (the augmented state) with
/// `result`, if anything: a diverging fixed-step run shows as a singular
/// implicit system (the moduli turn NaN) or a non-finite state.
fn failure(system: &System<'_>, x: &[f64], result: &Result<(), IntegrateError>) -> Option<String> {
    let bad_state = x.iter().position(|v| !v.is_finite());
    let states = system.model().states();
    match (bad_state, result) {
        (None, Ok(())) => None,
        // The augmented state: the model's states, then the energy
        // ledger's accounts.
        (Some(k), _) if k < states.len() => {
            Some(format!("state `{}` became {}", states[k].name, x[k]))
        }
        (Some(k), _) => Some(format!(
            "energy account {} of the ledger became {}",
            k - states.len(),
            x[k]
        )),
        (None, Err(e)) => Some(e.to_string()),
    }
}

/// The error of a run that diverged at `t` (`what` as [`failure`] names
/// it), with the hint for its scheme.
fn diverged(scheme: Scheme, dt: f64, t: f64, what: String) -> EngineError {
    let hint = match scheme {
        Scheme::Fixed(_) => format!(
            "the run is unstable: the step {dt} s is probably above the scheme's stability limit for the fastest mode (an electromechanical or stiff one); try a step four times smaller"
        ),
        Scheme::Adaptive(_) => "the adaptive solver failed".to_owned(),
    };
    EngineError::Diverged { t, what, hint }
}

/// The joints' coordinates, speeds and currents at the augmented state `x`
/// into `q`, `qd`, `i`.
fn joint_state(
    ports: &[JointPorts],
    x: &[f64],
    q: &mut Vec<f64>,
    qd: &mut Vec<f64>,
    i: &mut Vec<f64>,
) {
    refill(q, ports.iter().map(|h| x[h.angle_state]));
    refill(qd, ports.iter().map(|h| combine(&h.speed, x)));
    refill(
        i,
        ports
            .iter()
            .map(|h| h.current_state.map_or(0.0, |s| x[s] / h.inductance)),
    );
}

/// The sample of a full evaluation of `system` at `(t, x)` under `u`, its
/// rates `dx`.
fn evaluated(
    ports: &[JointPorts],
    effort: impl Fn(BondId) -> f64,
    t: f64,
    x: &[f64],
    dx: &[f64],
    u: &[f64],
    out: &mut Sample,
) {
    out.t = t;
    joint_state(ports, x, &mut out.q, &mut out.qd, &mut out.i);
    refill(&mut out.tau, ports.iter().map(|h| effort(h.effort_bond)));
    refill(&mut out.qdd, ports.iter().map(|h| combine(&h.speed, dx)));
    out.finish(u);
}

/// Robot graphs of one structure (one per parameter set of a sweep)
/// stepped side by side by RK4 ([`SystemBatch`], [`Rk4Lanes`]): each
/// lane's samples and ledger are the bits of its own [`BondGraphEngine`]
/// with `Scheme::Fixed(Rk4)`.
pub struct BondGraphLanes<'a> {
    ports: Vec<Vec<JointPorts>>,
    inputs: Vec<Vec<f64>>,
    systems: SystemBatch<'a>,
    rk4: Rk4Lanes,
    x: Vec<Vec<f64>>,
    x_start: Vec<Vec<f64>>,
    dx: Vec<Vec<f64>>,
    t: f64,
    steps: u64,
    dt: f64,
    dx_current: bool,
}

impl<'a> BondGraphLanes<'a> {
    /// Lanes for `arms` at step `dt`, or `None` when their graphs are not
    /// one batch ([`SystemBatch::new`]: the same instructions on the same
    /// registers), their joints differ, or there are more than
    /// [`crate::bondgraph::ModelBatch::LANES`].
    pub fn new(arms: &[&'a RobotGraph], dt: f64) -> Result<Option<Self>, EngineError> {
        let rk4 = Rk4Lanes::new(dt).map_err(EngineError::from)?;
        let ports: Vec<Vec<JointPorts>> = arms.iter().map(|a| robot_ports(a)).collect();
        // The same joints on the same states, inputs and bonds (each lane
        // reads its own ports; their values, inductances and speed
        // coefficients, may differ).
        let joints = |p: &Vec<JointPorts>| {
            let key = |h: &JointPorts| {
                let speed: Vec<usize> = h.speed.iter().map(|&(k, _)| k).collect();
                (
                    h.angle_state,
                    h.command,
                    h.effort_bond,
                    h.current_state,
                    speed,
                )
            };
            p.iter().map(key).collect::<Vec<_>>()
        };
        if ports.iter().any(|p| joints(p) != joints(&ports[0])) {
            return Ok(None);
        }
        let Ok(systems) = SystemBatch::new(arms.iter().map(|a| System::new(&a.model)).collect())
        else {
            return Ok(None);
        };
        let dims: Vec<usize> = systems.systems().iter().map(|s| s.dim()).collect();
        Ok(Some(BondGraphLanes {
            inputs: systems
                .systems()
                .iter()
                .map(|s| s.inputs().to_vec())
                .collect(),
            x: dims.iter().map(|&n| vec![0.0; n]).collect(),
            x_start: dims.iter().map(|&n| vec![0.0; n]).collect(),
            dx: dims.iter().map(|&n| vec![0.0; n]).collect(),
            ports,
            systems,
            rk4,
            t: 0.0,
            steps: 0,
            dt,
            dx_current: false,
        }))
    }

    /// Lane `lane`'s energy ledger from the last reset to now.
    pub fn ledger(&mut self, lane: usize) -> Result<Ledger, EngineError> {
        self.systems
            .system_mut(lane)
            .ledger(0.0, &self.x_start[lane], self.t, &self.x[lane])
            .map_err(EngineError::from)
    }

    fn set_u(&mut self, us: &[Vec<f64>]) {
        for (l, u) in us.iter().enumerate() {
            let inputs = &mut self.inputs[l];
            for (p, v) in self.ports[l].iter().zip(u) {
                inputs[p.command.index()] = *v;
            }
            let system = self.systems.system_mut(l);
            if inputs[..] != *system.inputs() {
                self.dx_current = false;
            }
            system.set_inputs(inputs);
        }
    }
}

impl LaneEngine for BondGraphLanes<'_> {
    fn lanes(&self) -> usize {
        self.ports.len()
    }

    fn n_joints(&self) -> usize {
        self.ports[0].len()
    }

    fn timestep(&self) -> f64 {
        self.dt
    }

    fn reset(&mut self, q: &[f64]) -> Result<(), EngineError> {
        for (l, ports) in self.ports.iter().enumerate() {
            let system = &self.systems.systems()[l];
            let mut x0 = vec![0.0; system.model().n_states()];
            for (p, v) in ports.iter().zip(q) {
                x0[p.angle_state] = *v;
            }
            self.x[l] = system.initial_state(&x0);
            self.x_start[l].clone_from(&self.x[l]);
        }
        self.t = 0.0;
        self.steps = 0;
        self.dx_current = false;
        Ok(())
    }

    fn state_into(&self, lane: usize, out: &mut JointState) {
        out.t = self.t;
        joint_state(
            &self.ports[lane],
            &self.x[lane],
            &mut out.q,
            &mut out.qd,
            &mut out.i,
        );
    }

    fn evaluate_into(&mut self, us: &[Vec<f64>], out: &mut [Sample]) -> Result<(), EngineError> {
        self.set_u(us);
        self.systems
            .rhs(true, self.t, &self.x, &mut self.dx)
            .map_err(|(_, e)| EngineError::from(e))?;
        self.dx_current = true;
        for (l, o) in out.iter_mut().enumerate() {
            let effort = |b| self.systems.effort(l, b);
            evaluated(
                &self.ports[l],
                effort,
                self.t,
                &self.x[l],
                &self.dx[l],
                &us[l],
                o,
            );
        }
        Ok(())
    }

    fn step(&mut self, us: &[Vec<f64>]) -> Result<(), EngineError> {
        self.set_u(us);
        let t_end = self.t + self.dt;
        let mut t = self.t;
        if !self.dx_current {
            // The stage's rates, the bits of the full evaluation's.
            self.systems
                .rhs(false, self.t, &self.x, &mut self.dx)
                .map_err(|(_, e)| EngineError::from(e))?;
        }
        let result = self
            .rk4
            .advance_from(&mut self.systems, &mut t, &mut self.x, t_end, &self.dx);
        self.dx_current = false;
        for (l, x) in self.x.iter().enumerate() {
            let r = match &result {
                Err((k, e)) if *k == l => Err(e.clone()),
                _ => Ok(()),
            };
            if let Some(what) = failure(&self.systems.systems()[l], x, &r) {
                let scheme = Scheme::Fixed(IntegratorKind::Rk4);
                return Err(diverged(scheme, self.dt, self.t, what));
            }
        }
        result.map_err(|(_, e)| EngineError::from(e))?;
        self.steps += 1;
        self.t = self.steps as f64 * self.dt;
        Ok(())
    }
}

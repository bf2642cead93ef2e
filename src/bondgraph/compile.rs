//! Compilation of a causal bond graph into a flat evaluation order, and the
//! evaluation of `x_dot = f(x, u, t)` with every bond's effort and flow.
//!
//! Each bond has two signals, its effort and its flow. Causality gives every
//! signal exactly one producing equation; the equations are put in an order
//! where each one's inputs come first. Two things make the system implicit:
//!
//! - **Derivative causality.** A storage element in derivative causality
//!   produces `e = I d/dt(f)` (or `f = C d/dt(e)`). The rate of `f` is found by
//!   differentiating the flow equations along the motion: the rates of the
//!   integral-causality states it depends on are unknowns `z`, and modulus
//!   rates come exact from dual numbers. Every signal is then affine in `z`.
//! - **Algebraic loops.** Where no order exists, a signal of the loop is torn:
//!   it becomes an unknown `z` too, closed by its own equation.
//!
//! Each evaluation carries affine forms `c0 + c . z` through the order, then
//! solves the small linear system `z = c0 + C z` and substitutes. A graph
//! with neither has no unknowns and evaluates explicitly. The compiled
//! [`Model`] is immutable; a [`Workspace`] holds everything an evaluation
//! writes, allocated once.

use std::sync::Arc;

use super::causality::{self, Causality, CausalityError};
use super::dual::Dual;
use super::graph::{
    BondGraph, BondId, ElementId, GroupFn, Kind, Law, Modulus, ModulusFn, ModulusInput,
    NonlinearLaw, Source, TimeFn, Variable,
};

/// An error compiling a graph.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompileError {
    /// Causality could not be assigned.
    #[error(transparent)]
    Causality(#[from] CausalityError),
    /// A structure the engine does not solve, naming the element.
    #[error("element `{element}`: {message}")]
    Unsupported {
        /// The element.
        element: String,
        /// Why.
        message: String,
    },
}

/// What kind of state a state variable is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateKind {
    /// Momentum `p` of an I element in integral causality.
    Momentum,
    /// Displacement `q` of a C element in integral causality.
    Charge,
    /// A declared displacement: the integral of a bond's flow (e.g. an angle).
    Displacement,
}

/// One state variable.
#[derive(Debug, Clone, PartialEq)]
pub struct StateInfo {
    /// Its name: the element's name, or the displacement's.
    pub name: String,
    /// Its kind.
    pub kind: StateKind,
    /// The element (for storage) it belongs to.
    pub element: Option<ElementId>,
    /// The bond whose signal gives its rate.
    pub bond: BondId,
}

impl StateInfo {
    /// Position-like states (C displacements, declared displacements) are
    /// advanced with the new rates in semi-implicit Euler; momenta with the old.
    pub fn is_position(&self) -> bool {
        !matches!(self.kind, StateKind::Momentum)
    }
}

#[derive(Clone)]
enum Src {
    Const(f64),
    Time(TimeFn),
    Input(usize),
}

#[derive(Clone)]
enum OpKind {
    Source(Src),
    /// out = law(state); with `z` the index of the state's rate among the unknowns.
    Storage {
        state: usize,
        law: Law,
        z: Option<usize>,
    },
    /// out = sum of coef * input.
    Sum(Vec<(usize, f64)>),
    /// out = k * input.
    Scale {
        input: usize,
        k: f64,
    },
    /// out = m * input, or input / m.
    Modulated {
        input: usize,
        modulus: usize,
        invert: bool,
    },
    /// out = k * d/dt(input) (derivative causality).
    Derivative {
        input: usize,
        k: f64,
    },
    /// out = phi(input) or phi^-1(input) (nonlinear R).
    Nonlinear {
        input: usize,
        law: Arc<dyn NonlinearLaw>,
        inverse: bool,
    },
    /// out = the unknown `z` itself (a torn signal).
    Unknown {
        z: usize,
    },
}

#[derive(Clone)]
struct Op {
    out: usize,
    kind: OpKind,
    element: ElementId,
}

impl Op {
    fn inputs(&self) -> Vec<usize> {
        match &self.kind {
            OpKind::Source(_) | OpKind::Storage { .. } | OpKind::Unknown { .. } => vec![],
            OpKind::Sum(t) => t.iter().map(|x| x.0).collect(),
            OpKind::Scale { input, .. }
            | OpKind::Modulated { input, .. }
            | OpKind::Derivative { input, .. }
            | OpKind::Nonlinear { input, .. } => vec![*input],
        }
    }
}

#[derive(Clone)]
enum ModSource {
    Own { f: ModulusFn },
    Group { group: usize, index: usize },
}

#[derive(Clone)]
struct ModulusSpec {
    src: ModSource,
    displacements: Vec<usize>,
    signals: Vec<usize>,
    need_rate: bool,
    element: ElementId,
}

#[derive(Clone)]
struct GroupSpec {
    f: GroupFn,
    displacements: Vec<usize>,
    offset: usize,
    outputs: usize,
    need_rate: bool,
}

/// One step of the evaluation order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Step {
    Op(usize),
    Modulus(usize),
    Group(usize),
}

/// An unknown of the implicit part: a state's rate or a torn signal.
#[derive(Clone, Debug, PartialEq)]
enum Unknown {
    /// The rate of state `state`, given by signal `signal` times `sign`.
    StateRate {
        state: usize,
        signal: usize,
        sign: f64,
    },
    /// A torn signal: its value is the unknown, its equation writes `slot`.
    Tear { signal: usize, slot: usize },
}

/// A compiled bond graph: immutable, shareable across threads.
#[derive(Clone)]
pub struct Model {
    graph: BondGraph,
    causality: Causality,
    ops: Vec<Op>,
    moduli: Vec<ModulusSpec>,
    groups: Vec<GroupSpec>,
    order: Vec<Step>,
    unknowns: Vec<Unknown>,
    need_der: Vec<bool>,
    states: Vec<StateInfo>,
    /// For each state: (signal giving its rate, sign).
    rate_of: Vec<(usize, f64)>,
    n_signals: usize,
    loops: Vec<String>,
}

/// Everything one evaluation writes; make one per thread with [`Model::workspace`].
#[derive(Clone, Debug)]
pub struct Workspace {
    width: usize,
    val: Vec<f64>,
    der: Vec<f64>,
    mod_value: Vec<f64>,
    mod_rate: Vec<f64>,
    disp_duals: Vec<Dual>,
    sig_args: Vec<f64>,
    group_out: Vec<Dual>,
    matrix: Vec<f64>,
    z: Vec<f64>,
    /// Final effort and flow of every bond: `[e0, f0, e1, f1, ...]`.
    values: Vec<f64>,
}

impl Workspace {
    /// The effort on a bond after the last evaluation.
    pub fn effort(&self, b: BondId) -> f64 {
        self.values[2 * b.index()]
    }
    /// The flow on a bond after the last evaluation.
    pub fn flow(&self, b: BondId) -> f64 {
        self.values[2 * b.index() + 1]
    }
    /// All efforts and flows, `[e0, f0, e1, f1, ...]`.
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

fn sig(b: BondId, v: Variable) -> usize {
    2 * b.index() + usize::from(v == Variable::Flow)
}

impl Model {
    /// Assigns causality and compiles a complete graph.
    pub fn compile(graph: BondGraph) -> Result<Model, CompileError> {
        let causality = causality::assign(&graph)?;
        Builder::new(graph, causality).build()
    }

    /// The graph it was compiled from.
    pub fn graph(&self) -> &BondGraph {
        &self.graph
    }
    /// The causality assigned.
    pub fn causality(&self) -> &Causality {
        &self.causality
    }
    /// The state variables, in state-vector order.
    pub fn states(&self) -> &[StateInfo] {
        &self.states
    }
    /// Index of a state by name.
    pub fn state_index(&self, name: &str) -> Option<usize> {
        self.states.iter().position(|s| s.name == name)
    }
    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.states.len()
    }
    /// Number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.graph.inputs.len()
    }
    /// Number of unknowns solved at each evaluation (state rates coupled
    /// through derivative causality, plus torn loop signals).
    pub fn n_unknowns(&self) -> usize {
        self.unknowns.len()
    }
    /// A description of each algebraic loop that was torn.
    pub fn algebraic_loops(&self) -> &[String] {
        &self.loops
    }

    /// A workspace for evaluations.
    pub fn workspace(&self) -> Workspace {
        let width = 1 + self.unknowns.len();
        let nz = self.unknowns.len();
        let max_d = self
            .moduli
            .iter()
            .map(|m| m.displacements.len())
            .chain(self.groups.iter().map(|g| g.displacements.len()))
            .max()
            .unwrap_or(0);
        let n_group_out = self.groups.iter().map(|g| g.outputs).sum();
        let max_s = self
            .moduli
            .iter()
            .map(|m| m.signals.len())
            .max()
            .unwrap_or(0);
        Workspace {
            width,
            val: vec![0.0; self.n_signals * width],
            der: vec![0.0; self.n_signals * width],
            mod_value: vec![0.0; self.moduli.len()],
            mod_rate: vec![0.0; self.moduli.len()],
            disp_duals: vec![Dual::default(); max_d],
            sig_args: vec![0.0; max_s],
            group_out: vec![Dual::default(); n_group_out],
            matrix: vec![0.0; nz * (nz + 1)],
            z: vec![0.0; nz],
            values: vec![0.0; 2 * self.graph.bonds.len()],
        }
    }

    /// Evaluates the model at state `x`, inputs `u` and time `t`: writes the
    /// state derivative into `dx` and every bond's effort and flow into the
    /// workspace. Allocates nothing.
    ///
    /// Returns an error only when the implicit system is singular there.
    pub fn evaluate(
        &self,
        ws: &mut Workspace,
        t: f64,
        x: &[f64],
        u: &[f64],
        dx: &mut [f64],
    ) -> Result<(), SingularSystem> {
        assert_eq!(x.len(), self.states.len(), "state vector length");
        assert_eq!(dx.len(), self.states.len(), "derivative vector length");
        assert_eq!(u.len(), self.graph.inputs.len(), "input vector length");
        let w = ws.width;
        for step in &self.order {
            match *step {
                Step::Modulus(m) => self.eval_modulus(ws, m, t, x),
                Step::Group(gi) => self.eval_group(ws, gi, t, x),
                Step::Op(i) => self.eval_op(ws, i, t, x, u),
            }
        }
        // Solve z = c0 + C z.
        let nz = self.unknowns.len();
        if nz > 0 {
            let a = &mut ws.matrix;
            for (r, unk) in self.unknowns.iter().enumerate() {
                let (s, sign) = match *unk {
                    Unknown::StateRate { signal, sign, .. } => (signal, sign),
                    Unknown::Tear { slot, .. } => (slot, 1.0),
                };
                let row = &ws.val[s * w..(s + 1) * w];
                for c in 0..nz {
                    a[r * (nz + 1) + c] = f64::from(u8::from(r == c)) - sign * row[1 + c];
                }
                a[r * (nz + 1) + nz] = sign * row[0];
            }
            solve_in_place(a, nz, &mut ws.z).map_err(|_| SingularSystem { t })?;
        }
        for (k, v) in ws.values.iter_mut().enumerate() {
            let row = &ws.val[k * w..(k + 1) * w];
            *v = row[0] + row[1..].iter().zip(&ws.z).map(|(c, z)| c * z).sum::<f64>();
        }
        for (d, &(s, sign)) in dx.iter_mut().zip(&self.rate_of) {
            *d = sign * ws.values[s];
        }
        Ok(())
    }

    /// Writes the displacement states `states` into the workspace as duals:
    /// value, and rate (the flow of the displacement's bond) when `need_rate`.
    fn displacement_duals(&self, ws: &mut Workspace, states: &[usize], need_rate: bool, x: &[f64]) {
        let w = ws.width;
        for (k, &state) in states.iter().enumerate() {
            let rate = if need_rate {
                let (s, sign) = self.rate_of[state];
                sign * ws.val[s * w]
            } else {
                0.0
            };
            ws.disp_duals[k] = Dual::new(x[state], rate);
        }
    }

    fn eval_group(&self, ws: &mut Workspace, gi: usize, t: f64, x: &[f64]) {
        let spec = &self.groups[gi];
        self.displacement_duals(ws, &spec.displacements, spec.need_rate, x);
        let time = Dual::new(t, if spec.need_rate { 1.0 } else { 0.0 });
        (spec.f)(
            &ws.disp_duals[..spec.displacements.len()],
            time,
            &mut ws.group_out[spec.offset..spec.offset + spec.outputs],
        );
    }

    fn eval_modulus(&self, ws: &mut Workspace, m: usize, t: f64, x: &[f64]) {
        let spec = &self.moduli[m];
        let f = match &spec.src {
            ModSource::Group { group, index } => {
                let r = ws.group_out[self.groups[*group].offset + index];
                ws.mod_value[m] = r.v;
                ws.mod_rate[m] = r.d;
                return;
            }
            ModSource::Own { f } => f,
        };
        self.displacement_duals(ws, &spec.displacements, spec.need_rate, x);
        let w = ws.width;
        for (k, &s) in spec.signals.iter().enumerate() {
            ws.sig_args[k] = ws.val[s * w];
        }
        let input = ModulusInput {
            displacements: &ws.disp_duals[..spec.displacements.len()],
            signals: &ws.sig_args[..spec.signals.len()],
            time: Dual::new(t, if spec.need_rate { 1.0 } else { 0.0 }),
        };
        let r = f(&input);
        ws.mod_value[m] = r.v;
        ws.mod_rate[m] = r.d;
    }

    fn eval_op(&self, ws: &mut Workspace, i: usize, t: f64, x: &[f64], u: &[f64]) {
        let op = &self.ops[i];
        let w = ws.width;
        let out = op.out;
        let need = self.need_der[out];
        // Split borrows: read inputs by index, then write the output row.
        macro_rules! row {
            ($v:expr, $s:expr) => {
                $s * w..($s + 1) * w
            };
        }
        match &op.kind {
            OpKind::Source(src) => {
                let v = match src {
                    Src::Const(c) => *c,
                    Src::Time(f) => f(t),
                    Src::Input(k) => u[*k],
                };
                ws.val[row!(val, out)].fill(0.0);
                ws.val[out * w] = v;
                if need {
                    ws.der[row!(der, out)].fill(0.0);
                }
            }
            OpKind::Storage { state, law, z } => {
                let s = x[*state];
                let (v, slope) = match law {
                    Law::Linear(k) => (s / k, 1.0 / k),
                    Law::Nonlinear(l) => (l.value(s), l.derivative(s)),
                };
                ws.val[row!(val, out)].fill(0.0);
                ws.val[out * w] = v;
                if need {
                    ws.der[row!(der, out)].fill(0.0);
                    let z = z.expect("compiler put the state among the unknowns");
                    ws.der[out * w + 1 + z] = slope;
                }
            }
            OpKind::Sum(terms) => {
                for c in 0..w {
                    let mut acc = 0.0;
                    for &(s, k) in terms {
                        acc += k * ws.val[s * w + c];
                    }
                    ws.val[out * w + c] = acc;
                }
                if need {
                    for c in 0..w {
                        let mut acc = 0.0;
                        for &(s, k) in terms {
                            acc += k * ws.der[s * w + c];
                        }
                        ws.der[out * w + c] = acc;
                    }
                }
            }
            OpKind::Scale { input, k } => {
                for c in 0..w {
                    ws.val[out * w + c] = k * ws.val[input * w + c];
                }
                if need {
                    for c in 0..w {
                        ws.der[out * w + c] = k * ws.der[input * w + c];
                    }
                }
            }
            OpKind::Modulated {
                input,
                modulus,
                invert,
            } => {
                let m = ws.mod_value[*modulus];
                let k = if *invert { 1.0 / m } else { m };
                for c in 0..w {
                    ws.val[out * w + c] = k * ws.val[input * w + c];
                }
                if need {
                    let md = ws.mod_rate[*modulus];
                    let kd = if *invert { -md / (m * m) } else { md };
                    // The input is free of unknowns (checked at compile time).
                    let xin = ws.val[input * w];
                    for c in 0..w {
                        ws.der[out * w + c] = k * ws.der[input * w + c];
                    }
                    ws.der[out * w] += kd * xin;
                }
            }
            OpKind::Unknown { z } => {
                ws.val[row!(val, out)].fill(0.0);
                ws.val[out * w + 1 + z] = 1.0;
            }
            OpKind::Derivative { input, k } => {
                for c in 0..w {
                    ws.val[out * w + c] = k * ws.der[input * w + c];
                }
            }
            OpKind::Nonlinear {
                input,
                law,
                inverse,
            } => {
                let xin = ws.val[input * w];
                let (v, slope) = if *inverse {
                    let y = law.inverse(xin).unwrap_or(f64::NAN);
                    (y, 1.0 / law.derivative(y))
                } else {
                    (law.value(xin), law.derivative(xin))
                };
                ws.val[row!(val, out)].fill(0.0);
                ws.val[out * w] = v;
                if need {
                    for c in 0..w {
                        ws.der[out * w + c] = slope * ws.der[input * w + c];
                    }
                }
            }
        }
    }
}

/// The implicit linear system of an evaluation is singular (e.g. a
/// configuration where the dependent inertias lose rank).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the implicit system of derivative-causality and loop unknowns is singular at t = {t} s")]
pub struct SingularSystem {
    /// Time of the evaluation, s.
    pub t: f64,
}

/// Gaussian elimination with partial pivoting on an `n x (n+1)` augmented
/// matrix, writing the solution into `z`.
fn solve_in_place(a: &mut [f64], n: usize, z: &mut [f64]) -> Result<(), ()> {
    let w = n + 1;
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&i, &j| a[i * w + col].abs().total_cmp(&a[j * w + col].abs()))
            .expect("non-empty range");
        if a[piv * w + col].abs() <= 1e-14 * scale {
            return Err(());
        }
        if piv != col {
            for c in 0..w {
                a.swap(piv * w + c, col * w + c);
            }
        }
        let d = a[col * w + col];
        for r in col + 1..n {
            let f = a[r * w + col] / d;
            if f != 0.0 {
                for c in col..w {
                    a[r * w + c] -= f * a[col * w + c];
                }
            }
        }
    }
    for r in (0..n).rev() {
        let mut s = a[r * w + n];
        for c in r + 1..n {
            s -= a[r * w + c] * z[c];
        }
        z[r] = s / a[r * w + r];
    }
    Ok(())
}

struct Builder {
    g: BondGraph,
    c: Causality,
    ops: Vec<Op>,
    moduli: Vec<ModulusSpec>,
    groups: Vec<GroupSpec>,
    producer: Vec<Option<usize>>,
    states: Vec<StateInfo>,
    rate_of: Vec<(usize, f64)>,
}

impl Builder {
    fn new(g: BondGraph, c: Causality) -> Builder {
        let n = 2 * g.bonds.len();
        Builder {
            g,
            c,
            ops: Vec::new(),
            moduli: Vec::new(),
            groups: Vec::new(),
            producer: vec![None; n],
            states: Vec::new(),
            rate_of: Vec::new(),
        }
    }

    fn name(&self, e: ElementId) -> String {
        self.g.elements[e.index()].name.clone()
    }

    fn unsupported(&self, e: ElementId, message: impl Into<String>) -> CompileError {
        CompileError::Unsupported {
            element: self.name(e),
            message: message.into(),
        }
    }

    fn push(&mut self, e: ElementId, out: usize, kind: OpKind) -> Result<(), CompileError> {
        if let Some(prev) = self.producer[out] {
            let other = self.ops[prev].element;
            return Err(self.unsupported(
                e,
                format!(
                    "signal {out} is produced twice (also by `{}`)",
                    self.name(other)
                ),
            ));
        }
        self.producer[out] = Some(self.ops.len());
        self.ops.push(Op {
            out,
            kind,
            element: e,
        });
        Ok(())
    }

    fn modulus(&mut self, e: ElementId, m: &Modulus) -> Option<usize> {
        match m {
            Modulus::Constant(_) => None,
            Modulus::Group { group, index } => {
                self.moduli.push(ModulusSpec {
                    src: ModSource::Group {
                        group: group.0 as usize,
                        index: *index,
                    },
                    displacements: vec![],
                    signals: vec![],
                    need_rate: false,
                    element: e,
                });
                Some(self.moduli.len() - 1)
            }
            Modulus::Modulated {
                f,
                displacements,
                signals,
            } => {
                self.moduli.push(ModulusSpec {
                    src: ModSource::Own { f: f.clone() },
                    // Filled with state indices once states are numbered.
                    displacements: displacements.iter().map(|d| d.index()).collect(),
                    signals: signals.iter().map(|s| sig(s.bond, s.var)).collect(),
                    need_rate: false,
                    element: e,
                });
                Some(self.moduli.len() - 1)
            }
        }
    }

    fn build(mut self) -> Result<Model, CompileError> {
        // States: integral I momenta, integral C charges, then declared displacements.
        let n_el = self.g.elements.len();
        let mut state_of = vec![None; n_el];
        for pass in [StateKind::Momentum, StateKind::Charge] {
            for e in 0..n_el {
                let id = ElementId(e as u32);
                let (b, inward) = self.g.bonds_at(id)[0..]
                    .first()
                    .copied()
                    .unwrap_or((BondId(0), true));
                let is = match (&self.g.elements[e].kind, pass) {
                    (Kind::I(_), StateKind::Momentum) => !self.c.sets_effort(&self.g, id, b),
                    (Kind::C(_), StateKind::Charge) => self.c.sets_effort(&self.g, id, b),
                    _ => false,
                };
                if is {
                    let var = if pass == StateKind::Momentum {
                        Variable::Effort
                    } else {
                        Variable::Flow
                    };
                    state_of[e] = Some(self.states.len());
                    self.states.push(StateInfo {
                        name: self.g.elements[e].name.clone(),
                        kind: pass,
                        element: Some(id),
                        bond: b,
                    });
                    self.rate_of
                        .push((sig(b, var), if inward { 1.0 } else { -1.0 }));
                }
            }
        }
        let first_disp = self.states.len();
        for d in &self.g.displacements {
            self.states.push(StateInfo {
                name: d.name.clone(),
                kind: StateKind::Displacement,
                element: None,
                bond: d.bond,
            });
            self.rate_of.push((sig(d.bond, Variable::Flow), 1.0));
        }

        // Equations, element by element.
        for e in 0..n_el {
            let id = ElementId(e as u32);
            let at = self.g.bonds_at(id);
            let kind = self.g.elements[e].kind.clone();
            let sets: Vec<bool> = at
                .iter()
                .map(|(b, _)| self.c.sets_effort(&self.g, id, *b))
                .collect();
            let sgn = |inward: bool| if inward { 1.0 } else { -1.0 };
            match kind {
                Kind::Se(src) | Kind::Sf(src) => {
                    let var = if matches!(self.g.elements[e].kind, Kind::Se(_)) {
                        Variable::Effort
                    } else {
                        Variable::Flow
                    };
                    let src = match src {
                        Source::Constant(v) => Src::Const(v),
                        Source::Time(f) => Src::Time(f),
                        Source::Input(i) => Src::Input(i.index()),
                    };
                    self.push(id, sig(at[0].0, var), OpKind::Source(src))?;
                }
                Kind::I(law) | Kind::C(law) => {
                    let is_i = matches!(self.g.elements[e].kind, Kind::I(_));
                    let (b, inward) = at[0];
                    let integral = sets[0] != is_i;
                    let (out_var, in_var) = if is_i {
                        (Variable::Flow, Variable::Effort)
                    } else {
                        (Variable::Effort, Variable::Flow)
                    };
                    if integral {
                        if matches!(law, Law::Linear(k) if k < 0.0) {
                            return Err(self.unsupported(
                                id,
                                "a negative storage parameter is allowed only in derivative causality (where it cancels a positive twin), but SCAP gave it integral causality",
                            ));
                        }
                        let state = state_of[e].expect("numbered above");
                        self.push(
                            id,
                            sig(b, out_var),
                            OpKind::Storage {
                                state,
                                law,
                                z: None,
                            },
                        )?;
                    } else {
                        let k = match law {
                            Law::Linear(k) => k,
                            Law::Nonlinear(_) => {
                                return Err(self.unsupported(
                                    id,
                                    "a nonlinear storage element cannot be in derivative causality",
                                ));
                            }
                        };
                        // I: e = +-I df/dt ; C: f = +-C de/dt (sign by bond direction).
                        self.push(
                            id,
                            sig(b, in_var),
                            OpKind::Derivative {
                                input: sig(b, out_var),
                                k: sgn(inward) * k,
                            },
                        )?;
                    }
                }
                Kind::R(law) => {
                    let (b, inward) = at[0];
                    let (out, input, inverse) = if sets[0] {
                        (sig(b, Variable::Effort), sig(b, Variable::Flow), false)
                    } else {
                        (sig(b, Variable::Flow), sig(b, Variable::Effort), true)
                    };
                    let s = sgn(inward);
                    let kind = match law {
                        Law::Linear(r) => {
                            if inverse {
                                if r == 0.0 {
                                    return Err(self.unsupported(id, "a zero resistance cannot set a flow (conductance causality)"));
                                }
                                OpKind::Scale { input, k: s / r }
                            } else {
                                OpKind::Scale { input, k: s * r }
                            }
                        }
                        Law::Nonlinear(l) => {
                            if !inward {
                                return Err(self.unsupported(
                                    id,
                                    "a nonlinear R needs its bond pointing into it",
                                ));
                            }
                            if inverse && l.inverse(0.0).is_none() {
                                return Err(self.unsupported(
                                    id,
                                    "this causality needs the inverse of the nonlinear law",
                                ));
                            }
                            OpKind::Nonlinear {
                                input,
                                law: l,
                                inverse,
                            }
                        }
                    };
                    self.push(id, out, kind)?;
                }
                Kind::Tf(m) | Kind::Gy(m) => {
                    let is_tf = matches!(self.g.elements[e].kind, Kind::Tf(_));
                    let (b1, b2) = (at[0].0, at[1].0);
                    let mi = self.modulus(id, &m);
                    let mk = |input: usize, invert: bool| match (&m, mi) {
                        (Modulus::Constant(v), _) => OpKind::Scale {
                            input,
                            k: if invert { 1.0 / v } else { *v },
                        },
                        (_, Some(modulus)) => OpKind::Modulated {
                            input,
                            modulus,
                            invert,
                        },
                        _ => unreachable!("modulated modulus has an index"),
                    };
                    use Variable::{Effort as E, Flow as F};
                    if is_tf {
                        if sets[0] {
                            self.push(id, sig(b1, E), mk(sig(b2, E), false))?;
                            self.push(id, sig(b2, F), mk(sig(b1, F), false))?;
                        } else {
                            self.push(id, sig(b2, E), mk(sig(b1, E), true))?;
                            self.push(id, sig(b1, F), mk(sig(b2, F), true))?;
                        }
                    } else if sets[0] {
                        self.push(id, sig(b1, E), mk(sig(b2, F), false))?;
                        self.push(id, sig(b2, E), mk(sig(b1, F), false))?;
                    } else {
                        self.push(id, sig(b2, F), mk(sig(b1, E), true))?;
                        self.push(id, sig(b1, F), mk(sig(b2, E), true))?;
                    }
                }
                Kind::Zero | Kind::One => {
                    let zero = matches!(self.g.elements[e].kind, Kind::Zero);
                    // The bond carrying the common variable in.
                    let k = sets
                        .iter()
                        .position(|s| *s != zero)
                        .expect("causality checked");
                    let (common, summed) = if zero {
                        (Variable::Effort, Variable::Flow)
                    } else {
                        (Variable::Flow, Variable::Effort)
                    };
                    let (bk, ink) = at[k];
                    for (j, &(bj, _)) in at.iter().enumerate() {
                        if j != k {
                            self.push(
                                id,
                                sig(bj, common),
                                OpKind::Sum(vec![(sig(bk, common), 1.0)]),
                            )?;
                        }
                    }
                    let terms = at
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| *j != k)
                        .map(|(_, &(bj, inj))| (sig(bj, summed), -sgn(ink) * sgn(inj)))
                        .collect();
                    self.push(id, sig(bk, summed), OpKind::Sum(terms))?;
                }
            }
        }
        // Moduli read displacement states by state index.
        for m in &mut self.moduli {
            for d in &mut m.displacements {
                *d += first_disp;
            }
        }
        let mut offset = 0;
        for grp in &self.g.groups {
            self.groups.push(GroupSpec {
                f: grp.f.clone(),
                displacements: grp
                    .displacements
                    .iter()
                    .map(|d| d.index() + first_disp)
                    .collect(),
                offset,
                outputs: grp.outputs,
                need_rate: false,
            });
            offset += grp.outputs;
        }
        self.finish()
    }

    fn finish(self) -> Result<Model, CompileError> {
        let n_sig = 2 * self.g.bonds.len();
        // Which signals need their time derivative, and which moduli their rate.
        let mut need_der = vec![false; n_sig];
        let mut moduli = self.moduli;
        let mut groups = self.groups;
        let mut stack: Vec<usize> = self
            .ops
            .iter()
            .filter_map(|op| match op.kind {
                OpKind::Derivative { input, .. } => Some(input),
                _ => None,
            })
            .collect();
        let mut z_states: Vec<usize> = Vec::new();
        while let Some(s) = stack.pop() {
            if need_der[s] {
                continue;
            }
            need_der[s] = true;
            let op = &self.ops[self.producer[s].expect("every signal has a producer")];
            match &op.kind {
                OpKind::Source(Src::Time(_)) => {
                    return Err(CompileError::Unsupported {
                        element: self.g.elements[op.element.index()].name.clone(),
                        message: "a time-function source feeds a derivative-causality element: its rate is not known".into(),
                    });
                }
                OpKind::Storage { state, .. } if !z_states.contains(state) => {
                    z_states.push(*state);
                }
                OpKind::Derivative { .. } => {
                    return Err(CompileError::Unsupported {
                        element: self.g.elements[op.element.index()].name.clone(),
                        message:
                            "two derivative-causality elements in series need a second derivative"
                                .into(),
                    });
                }
                OpKind::Modulated { modulus, .. } => {
                    let m = &mut moduli[*modulus];
                    if !m.signals.is_empty() {
                        return Err(CompileError::Unsupported {
                            element: self.g.elements[m.element.index()].name.clone(),
                            message: "the rate of a modulus that reads bond signals is needed (derivative causality through it)".into(),
                        });
                    }
                    m.need_rate = true;
                    if let ModSource::Group { group, .. } = m.src {
                        groups[group].need_rate = true;
                    }
                }
                _ => {}
            }
            stack.extend(op.inputs());
        }
        z_states.sort_unstable();
        let mut ops = self.ops;
        let mut unknowns: Vec<Unknown> = z_states
            .iter()
            .map(|&state| Unknown::StateRate {
                state,
                signal: self.rate_of[state].0,
                sign: self.rate_of[state].1,
            })
            .collect();
        for op in &mut ops {
            if let OpKind::Storage { state, z, .. } = &mut op.kind {
                *z = z_states.iter().position(|s| s == state);
            }
        }

        // Dependencies of each step.
        let mod_deps = |m: &ModulusSpec, rate_of: &[(usize, f64)]| -> Vec<usize> {
            let mut d = m.signals.clone();
            if m.need_rate {
                d.extend(m.displacements.iter().map(|&s| rate_of[s].0));
            }
            d
        };
        let mut available = vec![false; n_sig];
        let mut done_op = vec![false; ops.len()];
        let mut done_mod = vec![false; moduli.len()];
        let mut done_group = vec![false; groups.len()];
        let mut order = Vec::new();
        let mut loops = Vec::new();
        let mut extra_slots = 0usize;
        loop {
            let mut progressed = false;
            for (gi, spec) in groups.iter().enumerate() {
                let ready = !spec.need_rate
                    || spec
                        .displacements
                        .iter()
                        .all(|&d| available[self.rate_of[d].0]);
                if !done_group[gi] && ready {
                    done_group[gi] = true;
                    order.push(Step::Group(gi));
                    progressed = true;
                }
            }
            for (m, spec) in moduli.iter().enumerate() {
                let group_ready = match spec.src {
                    ModSource::Group { group, .. } => done_group[group],
                    ModSource::Own { .. } => true,
                };
                if !done_mod[m]
                    && group_ready
                    && mod_deps(spec, &self.rate_of).iter().all(|s| available[*s])
                {
                    done_mod[m] = true;
                    order.push(Step::Modulus(m));
                    progressed = true;
                }
            }
            for (i, op) in ops.iter().enumerate() {
                if done_op[i] {
                    continue;
                }
                let mod_ready = match op.kind {
                    OpKind::Modulated { modulus, .. } => done_mod[modulus],
                    _ => true,
                };
                if mod_ready && op.inputs().iter().all(|s| available[*s]) {
                    done_op[i] = true;
                    order.push(Step::Op(i));
                    available[op.out] = true;
                    progressed = true;
                }
            }
            if done_op.iter().all(|d| *d) && done_mod.iter().all(|d| *d) {
                break;
            }
            if !progressed {
                // An algebraic loop: tear the first missing input of a blocked op.
                let s = ops
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !done_op[*i])
                    .find_map(|(_, op)| op.inputs().into_iter().find(|s| !available[*s]))
                    .ok_or_else(|| CompileError::Unsupported {
                        element: "(graph)".into(),
                        message:
                            "the evaluation order is blocked on a modulus that depends on itself"
                                .into(),
                    })?;
                let bond = &self.g.bonds[s / 2];
                let var = if s % 2 == 0 { "effort" } else { "flow" };
                let producer = ops[self.producer[s].expect("producer")].element;
                loops.push(format!(
                    "algebraic loop through `{}`: torn at the {var} of bond `{}`",
                    self.g.elements[producer.index()].name,
                    bond.name
                ));
                let slot = n_sig + extra_slots;
                extra_slots += 1;
                available[s] = true;
                unknowns.push(Unknown::Tear { signal: s, slot });
            }
        }
        // The producers of torn signals write their slots; the torn signals
        // themselves are the unknowns, set first.
        let mut tear_units = Vec::new();
        for (zi, unk) in unknowns.iter().enumerate() {
            if let Unknown::Tear { signal, slot } = *unk {
                let p = self.producer[signal].expect("producer");
                ops[p].out = slot;
                tear_units.push((signal, zi));
            }
        }
        let n_total = n_sig + extra_slots;
        let mut need_der_all = need_der;
        need_der_all.resize(n_total, false);
        // Which signals depend on the unknowns, and the checks that need it.
        let mut zdep = vec![false; n_total];
        for &(s, _) in &tear_units {
            zdep[s] = true;
        }
        for step in &order {
            if let Step::Op(i) = *step {
                let op = &ops[i];
                let dep = match op.kind {
                    OpKind::Derivative { .. } => !z_states.is_empty(),
                    _ => op.inputs().iter().any(|s| zdep[*s]),
                };
                let fail = |message: &str| CompileError::Unsupported {
                    element: self.g.elements[op.element.index()].name.clone(),
                    message: message.into(),
                };
                match op.kind {
                    OpKind::Derivative { input, .. } if zdep[input] => {
                        return Err(fail("its rate depends on an unknown of an algebraic loop"));
                    }
                    OpKind::Nonlinear { input, .. } if zdep[input] => {
                        return Err(fail(
                            "a nonlinear R inside an algebraic loop or a derivative-causality coupling is not solved",
                        ));
                    }
                    _ => {}
                }
                if need_der_all[op.out] && dep {
                    return Err(fail("a signal whose rate is needed depends on an unknown"));
                }
                zdep[op.out] = dep;
            }
        }
        for spec in &moduli {
            if spec.signals.iter().any(|s| zdep[*s]) {
                return Err(CompileError::Unsupported {
                    element: self.g.elements[spec.element.index()].name.clone(),
                    message: "its modulus reads a signal that depends on an unknown".into(),
                });
            }
        }
        let mut final_order = Vec::with_capacity(order.len() + tear_units.len());
        for &(s, z) in &tear_units {
            let element = ops[self.producer[s].expect("producer")].element;
            ops.push(Op {
                out: s,
                kind: OpKind::Unknown { z },
                element,
            });
            final_order.push(Step::Op(ops.len() - 1));
        }
        final_order.extend(order);
        Ok(Model {
            graph: self.g,
            causality: self.c,
            ops,
            moduli,
            groups,
            order: final_order,
            unknowns,
            need_der: need_der_all,
            states: self.states,
            rate_of: self.rate_of,
            n_signals: n_total,
            loops,
        })
    }
}

//! Compilation of a causal bond graph into an evaluation of
//! `x_dot = f(x, u, t)` with every bond's effort and flow.
//!
//! Each bond has two signals, its effort and its flow. Causality gives every
//! signal exactly one producing equation. Compilation runs in named stages:
//!
//! 1. `number_states`: integral-causality I
//!    momenta, C charges, then declared displacements;
//! 2. `emit_equations`: one equation per signal,
//!    element by element;
//! 3. `propagate_rates`: which signals need their time derivative (those
//!    feeding derivative-causality elements), which moduli their rate, and
//!    which state rates become unknowns;
//! 4. `order_equations`: an order where each equation's inputs come first,
//!    tearing algebraic loops where none exists;
//! 5. `check_unknowns`: the structures the engine does not solve;
//! 6. `lower`: the ordered equations become a flat program over f64
//!    registers ([`super::program`]).
//!
//! Two things make the system implicit:
//!
//! - **Derivative causality.** A storage element in derivative causality
//!   produces `e = I d/dt(f)` (or `f = C d/dt(e)`). The rate of `f` is found by
//!   differentiating the flow equations along the motion: the rates of the
//!   integral-causality states it depends on are unknowns `z`, and modulus
//!   rates come exact from dual numbers. Every signal is then affine in `z`.
//! - **Algebraic loops.** Where no order exists, a signal of the loop is torn:
//!   it becomes an unknown `z` too, closed by its own equation.
//!
//! Each evaluation computes the affine forms, solves the small linear system
//! for `z` (Cholesky for a mass matrix, LU otherwise) and forms the state
//! rates. A graph with neither has no unknowns and evaluates explicitly. The
//! compiled [`Model`] is immutable; a [`Workspace`] holds everything an
//! evaluation writes, allocated once.
//!
//! The implicit system has two forms ([`SystemForm`]). Dense: every form
//! carries a coefficient on each unknown it depends on, which on a chain of
//! bodies is forming the mass matrix (`n^2`), then factoring it (`n^3 / 3`).
//! Sparse: a form wider than [`CUT_WIDTH`] is cut into a fresh unknown, and
//! the resulting sparse system is eliminated in an order found at compile
//! time (module `program::sparse`): on a chain, counted operations grow as
//! `n^1.16` over 16 to 128 links (`tests/compiled_program.rs`). The
//! compiler lowers both above [`SPARSE_MIN_UNKNOWNS`] unknowns and keeps the
//! cheaper by counted operations of an integrator's stage; the two agree to
//! round-off (2e-13 of the largest rate or signal in the tests), not to the
//! bit, since the arithmetic differs.

use std::sync::Arc;

use super::causality::{self, Causality, CausalityError};
use super::graph::{
    BondGraph, BondId, ElementId, GroupFn, Kind, Law, Modulus, ModulusFn, NonlinearLaw, Source,
    TimeFn, Variable,
};
use super::program::{
    Batch, Execution, Factorization, Form, LANES, Lowering, Part, Program, ProgramStats, Registers,
};
use super::trace::{Sym, TracedGroupFn, TracedInput, TracedModulusFn, traced};

/// An error compiling a graph.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompileError {
    /// Causality could not be assigned.
    #[error(transparent)]
    Causality(#[from] CausalityError),
    /// More implicit unknowns than one dense solve per evaluation takes.
    #[error(
        "the model needs more than {MAX_IMPLICIT_UNKNOWNS} implicit unknowns ({what}; the last at bond `{bond}`): they are solved as one dense system per evaluation, {:.1e} operations at the limit, so a larger one is refused; give the loops storage (a small C or I), or split the model",
        (MAX_IMPLICIT_UNKNOWNS as f64).powi(3) / 3.0
    )]
    TooManyUnknowns {
        /// Which kind pushed the count over: algebraic-loop tears or
        /// derivative-causality rates.
        what: &'static str,
        /// The bond of the unknown past the limit.
        bond: String,
    },
    /// A structure the engine does not solve, naming the element.
    #[error("element `{element}`: {message}")]
    Unsupported {
        /// The element.
        element: String,
        /// Why.
        message: String,
    },
}

/// Every displacement a modulus or a modulus group reads exists.
fn check_displacements(g: &BondGraph) -> Result<(), CompileError> {
    let n = g.displacements().len();
    let missing = |element: &str| CompileError::Unsupported {
        element: element.to_owned(),
        message: "its modulus reads a displacement that does not exist".into(),
    };
    for grp in g.groups() {
        if grp.displacements.iter().any(|d| d.index() >= n) {
            return Err(missing(&grp.name));
        }
    }
    for el in g.elements() {
        if let Kind::Tf(Modulus::Modulated { displacements, .. })
        | Kind::Gy(Modulus::Modulated { displacements, .. }) = &el.kind
            && displacements.iter().any(|d| d.index() >= n)
        {
            return Err(missing(&el.name));
        }
    }
    Ok(())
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
    Own {
        f: ModulusFn,
        traced: Option<TracedModulusFn>,
    },
    Group {
        group: usize,
        index: usize,
    },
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
    traced: Option<TracedGroupFn>,
    displacements: Vec<usize>,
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
    states: Vec<StateInfo>,
    n_unknowns: usize,
    loops: Vec<String>,
    program: Arc<Program>,
    costs: FormCosts,
}

/// Everything one evaluation writes; make one per thread with [`Model::workspace`].
#[derive(Clone)]
pub struct Workspace {
    program: Arc<Program>,
    regs: Registers,
}

impl Workspace {
    /// The effort on a bond after the last evaluation.
    pub fn effort(&self, b: BondId) -> f64 {
        self.program.signal(&self.regs, sig(b, Variable::Effort))
    }
    /// The flow on a bond after the last evaluation.
    pub fn flow(&self, b: BondId) -> f64 {
        self.program.signal(&self.regs, sig(b, Variable::Flow))
    }
    /// The matrix of the last evaluation's implicit system, row-major
    /// `n x n` with `n` the number of unknowns: for a mechanical graph in
    /// the dense form, the mass matrix of the independent momenta (for
    /// diagnostics: its condition number bounds the round-off of the
    /// solve); in the sparse form, the larger system with the cuts'
    /// unknowns, `1 - C`, unscaled.
    pub fn implicit_matrix(&self) -> (usize, Vec<f64>) {
        self.program.implicit_matrix(&self.regs)
    }
    /// How the last evaluation solved its implicit system.
    pub fn factorization(&self) -> Factorization {
        self.regs.factorization
    }
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workspace")
            .field("registers", &self.regs.r.len())
            .finish()
    }
}

fn sig(b: BondId, v: Variable) -> usize {
    2 * b.index() + usize::from(v == Variable::Flow)
}

impl Model {
    /// Assigns causality and compiles a complete graph.
    pub fn compile(graph: BondGraph) -> Result<Model, CompileError> {
        Model::compile_with(graph, true, true)
    }

    /// As [`Model::compile`], but calling every modulus through its
    /// dual-number closure, as if none had a traced version: the reference
    /// that traced programs are tested against.
    pub fn compile_opaque(graph: BondGraph) -> Result<Model, CompileError> {
        Model::compile_with(graph, false, true)
    }

    /// As [`Model::compile`], but running the instructions in the order the
    /// lowering emits them, not scheduled into runs of one kind: the
    /// reference that the schedule is tested against (it must not move a
    /// bit).
    pub fn compile_unscheduled(graph: BondGraph) -> Result<Model, CompileError> {
        Model::compile_with(graph, true, false)
    }

    /// As [`Model::compile`], with the implicit system in the form given
    /// (the dense form is the oracle of the sparse one).
    pub fn compile_form(graph: BondGraph, form: SystemForm) -> Result<Model, CompileError> {
        Model::compile_with_form(graph, true, true, form)
    }

    fn compile_with(graph: BondGraph, trace: bool, schedule: bool) -> Result<Model, CompileError> {
        Model::compile_with_form(graph, trace, schedule, SystemForm::Auto)
    }

    fn compile_with_form(
        graph: BondGraph,
        trace: bool,
        schedule: bool,
        form: SystemForm,
    ) -> Result<Model, CompileError> {
        check_displacements(&graph)?;
        let causality = causality::assign(&graph)?;
        let mut b = Builder::new(graph, causality, trace);
        b.schedule = schedule;
        b.form = form;
        let state_of = b.number_states();
        b.emit_equations(&state_of)?;
        b.number_groups();
        b.finish()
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
        self.n_unknowns
    }
    /// A description of each algebraic loop that was torn.
    pub fn algebraic_loops(&self) -> &[String] {
        &self.loops
    }
    /// What the dense and sparse forms counted when the compiler chose
    /// between them (both `None` for a form given explicitly).
    pub fn form_costs(&self) -> FormCosts {
        self.costs
    }

    /// What one evaluation runs: registers, sums, products, calls.
    pub fn program_stats(&self) -> ProgramStats {
        self.program.stats()
    }

    /// Sets how the model's instructions run ([`Execution`]: native code
    /// by default, the same bits as the interpreter). Workspaces made
    /// before belong to the model as it was: make them after.
    pub fn set_execution(&mut self, execution: Execution) {
        Arc::make_mut(&mut self.program).set_execution(execution);
    }

    /// Bytes of native code the model's runs have made so far (0 before
    /// [`NATIVE_AFTER`](super::NATIVE_AFTER) runs of a code, interpreted,
    /// or for codes too large to gain), and why a code has none where its
    /// making failed.
    pub fn native_code(&self) -> (usize, Option<String>) {
        self.program.native()
    }

    /// A workspace for evaluations.
    pub fn workspace(&self) -> Workspace {
        Workspace {
            program: Arc::clone(&self.program),
            regs: self.program.registers(),
        }
    }

    /// Evaluates the model at state `x`, inputs `u` and time `t`: writes the
    /// state derivative into `dx`; every bond's effort and flow can then be
    /// read from the workspace. Allocates nothing.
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
        self.run(Part::All, ws, t, x, u, dx)
    }

    /// As [`Model::evaluate`], with only the effort and flow of each source
    /// and resistor current afterwards (what the energy ledger integrates):
    /// an integrator's stage, which needs no other bond signal, runs only
    /// what it needs. The state rates are those of [`Model::evaluate`], bit
    /// for bit. Reading another bond signal from the workspace before a
    /// full evaluation panics.
    pub fn evaluate_rates(
        &self,
        ws: &mut Workspace,
        t: f64,
        x: &[f64],
        u: &[f64],
        dx: &mut [f64],
    ) -> Result<(), SingularSystem> {
        self.run(Part::Stage, ws, t, x, u, dx)
    }

    /// The state rates' response to input `input` raised by one,
    /// `rates(t, x, u + e_input) - rates(t, x, u)`, into `out`, where `ws`
    /// holds an evaluation at `(t, x, u)` (by [`Model::evaluate`] or
    /// [`Model::evaluate_rates`]) whose rates were `dx`; `ws` holds that
    /// evaluation again afterwards. The same bits as the two evaluations
    /// (the difference is exact for an input the rates are affine in, an
    /// effort or flow source's value), at the cost of what the input
    /// changes: the instructions it reaches, run up and back, and a
    /// substitution with the factors the evaluation left, where a full
    /// evaluation runs every instruction and factors the implicit system
    /// again. Where those factors cannot be reused (the input reaches the
    /// implicit matrix, or a pivoting LU solved it) it makes the two
    /// evaluations, and then a full one at `(t, x, u)` to restore `ws`
    /// (every bond signal readable after, whichever evaluation it held).
    /// `Ok(true)` when the factors were reused, `Ok(false)` when it
    /// evaluated.
    #[allow(clippy::too_many_arguments)]
    pub fn input_response(
        &self,
        ws: &mut Workspace,
        t: f64,
        x: &[f64],
        u: &[f64],
        dx: &[f64],
        input: usize,
        out: &mut [f64],
    ) -> Result<bool, SingularSystem> {
        assert!(input < u.len(), "input {input} of {}", u.len());
        assert_eq!(out.len(), self.states.len(), "response vector length");
        assert!(
            Arc::ptr_eq(&ws.program, &self.program),
            "a workspace of another model"
        );
        if self.program.input_response(&mut ws.regs, t, input, dx, out) {
            return Ok(true);
        }
        let mut raised = u.to_vec();
        raised[input] += 1.0;
        self.evaluate_rates(ws, t, x, &raised, out)?;
        for (o, d) in out.iter_mut().zip(dx) {
            *o -= d;
        }
        let mut again = vec![0.0; dx.len()];
        self.evaluate(ws, t, x, u, &mut again)?;
        Ok(false)
    }

    /// As [`Model::evaluate`], for the rates of the position-like states
    /// only ([`StateInfo::is_position`]): the other entries of `dx` are left
    /// as they are, and no bond signal is current afterwards (reading one
    /// before a full evaluation panics). Semi-implicit Euler's second stage
    /// needs no more, and runs only what it needs.
    pub fn evaluate_positions(
        &self,
        ws: &mut Workspace,
        t: f64,
        x: &[f64],
        u: &[f64],
        dx: &mut [f64],
    ) -> Result<(), SingularSystem> {
        self.run(Part::Positions, ws, t, x, u, dx)
    }

    fn run(
        &self,
        part: Part,
        ws: &mut Workspace,
        t: f64,
        x: &[f64],
        u: &[f64],
        dx: &mut [f64],
    ) -> Result<(), SingularSystem> {
        // Programming errors, not bad input: vectors of the wrong length, a
        // workspace made by another model.
        assert_eq!(x.len(), self.states.len(), "state vector length");
        assert_eq!(dx.len(), self.states.len(), "derivative vector length");
        assert_eq!(u.len(), self.graph.inputs.len(), "input vector length");
        assert!(
            Arc::ptr_eq(&ws.program, &self.program),
            "a workspace of another model"
        );
        self.program
            .run(part, &mut ws.regs, t, x, u, dx)
            .map_err(|_| SingularSystem { t })
    }
}

/// Up to [`ModelBatch::LANES`] models of one structure (compiled from
/// graphs that differ only in parameter values), evaluated side by side:
/// each instruction runs once for every lane (module `program::batch`),
/// and each lane's rates and bond signals are the bits of its own
/// [`Model::evaluate`] or [`Model::evaluate_rates`]. An evaluation is
/// [`ModelBatch::load`] for each lane, [`ModelBatch::exec`], then
/// [`ModelBatch::finish`] for each lane.
pub struct ModelBatch {
    batch: Batch,
    n_states: usize,
    n_inputs: usize,
    part: Part,
}

impl ModelBatch {
    /// The most models a batch holds.
    pub const LANES: usize = LANES;

    /// A batch of `models`, or `None` when they are not one to
    /// [`ModelBatch::LANES`] models of one structure: the same
    /// instructions on the same registers, which models whose parameters
    /// fold differently (an exact zero or one, two constants equal in one
    /// set and not in another) do not share.
    pub fn new(models: &[&Model]) -> Option<ModelBatch> {
        let first = models.first()?;
        let programs = models.iter().map(|m| Arc::clone(&m.program)).collect();
        Some(ModelBatch {
            batch: Batch::new(programs).ok()?,
            n_states: first.states.len(),
            n_inputs: first.graph.inputs.len(),
            part: Part::All,
        })
    }

    /// Whether `a` and `b` can share a batch: the test [`ModelBatch::new`]
    /// makes of each pair, without building one (a comparison of their
    /// compiled instructions, linear in their length).
    pub fn fits(a: &Model, b: &Model) -> bool {
        Batch::fits(&a.program, &b.program)
    }

    /// The lanes (models) of the batch.
    pub fn lanes(&self) -> usize {
        self.batch.lanes()
    }

    /// Loads lane `lane`'s time, state and inputs.
    pub fn load(&mut self, lane: usize, t: f64, x: &[f64], u: &[f64]) {
        // Programming errors, as in `Model::run`.
        assert_eq!(x.len(), self.n_states, "state vector length");
        assert_eq!(u.len(), self.n_inputs, "input vector length");
        self.batch.load(lane, t, x, u);
    }

    /// Runs every lane's instructions: those of a full evaluation
    /// ([`Model::evaluate`]) when `full`, else an integrator's stage's
    /// ([`Model::evaluate_rates`]).
    pub fn exec(&mut self, full: bool, t: f64) {
        self.part = if full { Part::All } else { Part::Stage };
        self.batch.exec(self.part, t);
    }

    /// After [`ModelBatch::exec`]: every lane's implicit system solved
    /// side by side, so that [`ModelBatch::rate_lanes`],
    /// [`ModelBatch::effort_lanes`] and [`ModelBatch::flow_lanes`] read
    /// each lane's rates and bond signals (after a stage, those a stage
    /// computes), the bits of its own [`Model::evaluate`] or
    /// [`Model::evaluate_rates`]; the lanes' workspaces are not written.
    /// False where that cannot be done (a sparse or non-symmetric system,
    /// a pivot a lane's Cholesky refuses): then [`ModelBatch::finish`]
    /// each lane.
    pub fn solve_lanes(&mut self) -> bool {
        self.batch.solve_lanes()
    }

    /// State `k`'s rate in every lane, after [`ModelBatch::solve_lanes`]
    /// (lanes past [`ModelBatch::lanes`] hold nothing of use).
    pub fn rate_lanes(&self, k: usize) -> [f64; LANES] {
        self.batch.rate_lanes(k)
    }

    /// The effort on bond `b` in every lane, after
    /// [`ModelBatch::solve_lanes`]; after a stage, only a bond of a source
    /// or resistor (what a stage computes; another panics).
    pub fn effort_lanes(&self, b: BondId) -> [f64; LANES] {
        self.batch.signal_lanes(sig(b, Variable::Effort))
    }

    /// The flow on bond `b` in every lane (as [`ModelBatch::effort_lanes`]).
    pub fn flow_lanes(&self, b: BondId) -> [f64; LANES] {
        self.batch.signal_lanes(sig(b, Variable::Flow))
    }

    /// Lane `lane`'s evaluation after [`ModelBatch::exec`]: its state rates
    /// into `dx`, its bond signals readable from `ws`, a workspace of the
    /// lane's model.
    pub fn finish(
        &self,
        lane: usize,
        t: f64,
        ws: &mut Workspace,
        dx: &mut [f64],
    ) -> Result<(), SingularSystem> {
        assert_eq!(dx.len(), self.n_states, "derivative vector length");
        assert!(
            Arc::ptr_eq(&ws.program, self.batch.program(lane)),
            "a workspace of another model"
        );
        self.batch
            .finish(lane, self.part, &mut ws.regs, dx)
            .map_err(|_| SingularSystem { t })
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

struct Builder {
    g: BondGraph,
    c: Causality,
    ops: Vec<Op>,
    moduli: Vec<ModulusSpec>,
    groups: Vec<GroupSpec>,
    producer: Vec<Option<usize>>,
    states: Vec<StateInfo>,
    rate_of: Vec<(usize, f64)>,
    first_disp: usize,
    /// Whether moduli with a traced version are traced into the program.
    trace: bool,
    /// Whether the program's instructions are scheduled into runs.
    schedule: bool,
    /// Which form of the implicit system to lower.
    form: SystemForm,
}

/// How the implicit system is lowered and solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SystemForm {
    /// The cheaper of the two by counted operations (an integrator's stage
    /// and the solution), the dense form unless the model has at least
    /// [`SPARSE_MIN_UNKNOWNS`] unknowns.
    #[default]
    Auto,
    /// Every signal a form over all the unknowns it depends on, the system
    /// assembled dense and factored (Cholesky, or LU): `n^2` to assemble,
    /// `n^3 / 3` to factor. The oracle the sparse form is tested against.
    Dense,
    /// Forms wider than [`CUT_WIDTH`] cut into fresh unknowns, the sparse
    /// system eliminated in a minimum-degree order fixed at compile time
    /// (module `program::sparse`): on chains of 16 to 128 links its counted
    /// operations grow as `n^1.16`.
    Sparse,
}

/// What each form of the implicit system counted when [`SystemForm::Auto`]
/// compared them: additions, multiplications and divisions of an
/// integrator's stage and its solution (`None`: not lowered).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FormCosts {
    /// The dense form.
    pub dense: Option<usize>,
    /// The sparse form.
    pub sparse: Option<usize>,
}

/// A form with more unknowns than this is cut into a fresh unknown in the
/// sparse form. Six, a body's six flow rates, chosen by counted operations
/// (stage and solution) on chains: at 32 links widths 4, 6 and 12 gave 58k,
/// 46k and 53k; at 64 links widths 2, 4, 6 and 12 gave 150k, 122k, 133k
/// and 143k (measured before the order tried three tie-breaks).
pub const CUT_WIDTH: usize = 6;

/// Below this many unknowns [`SystemForm::Auto`] lowers the dense form only:
/// a small system is cheaper dense, and a second lowering costs compile time.
pub const SPARSE_MIN_UNKNOWNS: usize = 6;

impl Builder {
    fn new(g: BondGraph, c: Causality, trace: bool) -> Builder {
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
            first_disp: 0,
            trace,
            schedule: true,
            form: SystemForm::Auto,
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
                traced,
            } => {
                self.moduli.push(ModulusSpec {
                    src: ModSource::Own {
                        f: f.clone(),
                        traced: traced.clone().filter(|_| self.trace),
                    },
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

    /// Stage 1: the state vector. Integral-causality I momenta, then C
    /// charges, then the declared displacements. Returns each element's state.
    fn number_states(&mut self) -> Vec<Option<usize>> {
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
        self.first_disp = first_disp;
        state_of
    }

    /// Stage 2: one equation for every signal, element by element.
    fn emit_equations(&mut self, state_of: &[Option<usize>]) -> Result<(), CompileError> {
        let n_el = self.g.elements.len();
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
                *d += self.first_disp;
            }
        }
        Ok(())
    }

    /// The modulus groups, with the state indices of their displacements.
    fn number_groups(&mut self) {
        let first_disp = self.first_disp;
        for grp in &self.g.groups {
            self.groups.push(GroupSpec {
                f: grp.f.clone(),
                traced: grp.traced.clone().filter(|_| self.trace),
                displacements: grp
                    .displacements
                    .iter()
                    .map(|d| d.index() + first_disp)
                    .collect(),
                outputs: grp.outputs,
                need_rate: false,
            });
        }
    }

    /// Stages 3 to 6 on the emitted equations.
    fn finish(self) -> Result<Model, CompileError> {
        let Builder {
            g,
            c,
            mut ops,
            mut moduli,
            mut groups,
            producer,
            states,
            rate_of,
            schedule,
            form,
            ..
        } = self;
        let eq = Equations {
            g: &g,
            producer: &producer,
            rate_of: &rate_of,
        };
        let rates = propagate_rates(&eq, &mut ops, &mut moduli, &mut groups)?;
        let ordered = order_equations(&eq, &mut ops, &moduli, &groups, rates.z_states.clone())?;
        check_unknowns(&eq, &ops, &moduli, &ordered, &rates)?;
        let positions: Vec<bool> = states.iter().map(StateInfo::is_position).collect();
        let emitted = Emitted {
            ops: &ops,
            moduli: &moduli,
            groups: &groups,
        };
        let lower_as = |cut_width: Option<usize>| {
            lower(
                &eq,
                &emitted,
                &ordered,
                &rates,
                &positions,
                g.inputs.len(),
                How {
                    schedule,
                    cut_width,
                },
            )
        };
        let mut costs = FormCosts::default();
        let program = match form {
            SystemForm::Dense => lower_as(None)?,
            SystemForm::Sparse => lower_as(Some(CUT_WIDTH))?,
            SystemForm::Auto => {
                let dense = lower_as(None)?;
                costs.dense = Some(dense.stage_cost());
                if ordered.unknowns.len() < SPARSE_MIN_UNKNOWNS {
                    dense
                } else {
                    let sparse = lower_as(Some(CUT_WIDTH))?;
                    costs.sparse = Some(sparse.stage_cost());
                    if sparse.stage_cost() < dense.stage_cost() {
                        sparse
                    } else {
                        dense
                    }
                }
            }
        };
        Ok(Model {
            costs,
            n_unknowns: ordered.unknowns.len(),
            loops: ordered.loops,
            graph: g,
            causality: c,
            states,
            program: Arc::new(program),
        })
    }
}

/// The ops, moduli and groups as emitted and marked by stages 3 to 5: what
/// the lowering reads.
struct Emitted<'a> {
    ops: &'a [Op],
    moduli: &'a [ModulusSpec],
    groups: &'a [GroupSpec],
}

/// What the later stages read of the graph and the emitted equations.
struct Equations<'a> {
    g: &'a BondGraph,
    /// The op producing each signal.
    producer: &'a [Option<usize>],
    /// For each state: (signal giving its rate, sign).
    rate_of: &'a [(usize, f64)],
}

impl Equations<'_> {
    fn fail(&self, e: ElementId, message: &str) -> CompileError {
        CompileError::Unsupported {
            element: self.g.elements[e.index()].name.clone(),
            message: message.into(),
        }
    }
}

/// Which signals need their time derivative, and which states' rates are
/// unknowns.
struct Rates {
    need_der: Vec<bool>,
    /// States whose rates are unknowns, in increasing order.
    z_states: Vec<usize>,
}

/// Stage 3: walks back from every derivative-causality element through the
/// equations it depends on, marking the signals whose rate is needed and the
/// moduli (and groups) whose rate must come with their value.
fn propagate_rates(
    eq: &Equations<'_>,
    ops: &mut [Op],
    moduli: &mut [ModulusSpec],
    groups: &mut [GroupSpec],
) -> Result<Rates, CompileError> {
    let n_sig = 2 * eq.g.bonds.len();
    let mut need_der = vec![false; n_sig];
    let mut stack: Vec<usize> = ops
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
        let op = &ops[eq.producer[s].expect("every signal has a producer")];
        match &op.kind {
            OpKind::Source(Src::Time(_)) => {
                return Err(eq.fail(
                    op.element,
                    "a time-function source feeds a derivative-causality element: its rate is not known",
                ));
            }
            OpKind::Storage { state, .. } if !z_states.contains(state) => {
                z_states.push(*state);
            }
            OpKind::Derivative { .. } => {
                return Err(eq.fail(
                    op.element,
                    "two derivative-causality elements in series need a second derivative",
                ));
            }
            OpKind::Modulated { modulus, .. } => {
                let m = &mut moduli[*modulus];
                if !m.signals.is_empty() {
                    return Err(eq.fail(
                        m.element,
                        "the rate of a modulus that reads bond signals is needed (derivative causality through it)",
                    ));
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
    for op in ops.iter_mut() {
        if let OpKind::Storage { state, z, .. } = &mut op.kind {
            *z = z_states.iter().position(|s| s == state);
        }
    }
    Ok(Rates { need_der, z_states })
}

/// The evaluation order and the unknowns.
/// The most implicit unknowns (derivative-causality rates and torn loop
/// signals) a model may have. Each evaluation solves them as one dense
/// system: at 1,024, an LU of 3.6e8 operations and 8 MB, and the step
/// check linearises over every state (10 ms of RK4 on 1,024 inertia pairs
/// took 40 s here): the limit bounds the cost, it does not make it small.
/// The deepest robot armbond reads (1,000 links in a chain, one unknown
/// each) fits. A resistive ladder tears about two signals per section, so
/// it is refused past about 512 sections, during ordering and before any
/// form is built: 2,000 sections in 0.7 s (they compiled for 7 s into
/// 236 MB), the largest under the 4 MiB file cap in 4 to 6 s and 183 MB.
pub const MAX_IMPLICIT_UNKNOWNS: usize = 1024;

struct Ordered {
    /// Steps, torn signals' unknowns first.
    order: Vec<Step>,
    unknowns: Vec<Unknown>,
    loops: Vec<String>,
    /// Signals plus one slot per torn signal (its producer's output).
    n_total: usize,
}

/// Stage 4: an order where every step's inputs come first. Where none
/// exists (an algebraic loop), the first missing input of a blocked equation
/// is torn: it becomes an unknown, and its producer writes a new slot whose
/// value closes the loop.
fn order_equations(
    eq: &Equations<'_>,
    ops: &mut Vec<Op>,
    moduli: &[ModulusSpec],
    groups: &[GroupSpec],
    z_states: Vec<usize>,
) -> Result<Ordered, CompileError> {
    let n_sig = 2 * eq.g.bonds.len();
    if let Some(&state) = z_states.get(MAX_IMPLICIT_UNKNOWNS) {
        return Err(CompileError::TooManyUnknowns {
            what: "rates of storage elements in derivative causality",
            bond: eq.g.bonds[eq.rate_of[state].0 / 2].name.clone(),
        });
    }
    let mut unknowns: Vec<Unknown> = z_states
        .iter()
        .map(|&state| Unknown::StateRate {
            state,
            signal: eq.rate_of[state].0,
            sign: eq.rate_of[state].1,
        })
        .collect();
    let mod_deps = |m: &ModulusSpec| -> Vec<usize> {
        let mut d = m.signals.clone();
        if m.need_rate {
            d.extend(m.displacements.iter().map(|&s| eq.rate_of[s].0));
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
                    .all(|&d| available[eq.rate_of[d].0]);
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
            if !done_mod[m] && group_ready && mod_deps(spec).iter().all(|s| available[*s]) {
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
            let s = ops
                .iter()
                .enumerate()
                .filter(|(i, _)| !done_op[*i])
                .find_map(|(_, op)| op.inputs().into_iter().find(|s| !available[*s]))
                .ok_or_else(|| CompileError::Unsupported {
                    element: "(graph)".into(),
                    message: "the evaluation order is blocked on a modulus that depends on itself"
                        .into(),
                })?;
            let bond = &eq.g.bonds[s / 2];
            let var = if s % 2 == 0 { "effort" } else { "flow" };
            let producer = ops[eq.producer[s].expect("producer")].element;
            loops.push(format!(
                "algebraic loop through `{}`: torn at the {var} of bond `{}`",
                eq.g.elements[producer.index()].name,
                bond.name
            ));
            if unknowns.len() >= MAX_IMPLICIT_UNKNOWNS {
                return Err(CompileError::TooManyUnknowns {
                    what: "algebraic-loop tears and derivative-causality rates",
                    bond: bond.name.clone(),
                });
            }
            let slot = n_sig + extra_slots;
            extra_slots += 1;
            available[s] = true;
            unknowns.push(Unknown::Tear { signal: s, slot });
        }
    }
    // The producers of torn signals write their slots; the torn signals
    // themselves are the unknowns, set first.
    let mut first = Vec::new();
    for (zi, unk) in unknowns.iter().enumerate() {
        if let Unknown::Tear { signal, slot } = *unk {
            let p = eq.producer[signal].expect("producer");
            ops[p].out = slot;
            let element = ops[p].element;
            ops.push(Op {
                out: signal,
                kind: OpKind::Unknown { z: zi },
                element,
            });
            first.push(Step::Op(ops.len() - 1));
        }
    }
    first.extend(order);
    Ok(Ordered {
        order: first,
        unknowns,
        loops,
        n_total: n_sig + extra_slots,
    })
}

/// Stage 5: refuses what the linear solve of the unknowns cannot handle: a
/// rate, a nonlinear law or a modulus that would depend on an unknown.
fn check_unknowns(
    eq: &Equations<'_>,
    ops: &[Op],
    moduli: &[ModulusSpec],
    ordered: &Ordered,
    rates: &Rates,
) -> Result<(), CompileError> {
    let n_total = ordered.n_total;
    let need_der = |s: usize| s < rates.need_der.len() && rates.need_der[s];
    let mut zdep = vec![false; n_total];
    for step in &ordered.order {
        let Step::Op(i) = *step else { continue };
        let op = &ops[i];
        let dep = match op.kind {
            OpKind::Unknown { .. } => true,
            OpKind::Derivative { .. } => !rates.z_states.is_empty(),
            _ => op.inputs().iter().any(|s| zdep[*s]),
        };
        match op.kind {
            OpKind::Derivative { input, .. } if zdep[input] => {
                return Err(eq.fail(
                    op.element,
                    "its rate depends on an unknown of an algebraic loop",
                ));
            }
            OpKind::Nonlinear { input, .. } if zdep[input] => {
                return Err(eq.fail(
                    op.element,
                    "a nonlinear R inside an algebraic loop or a derivative-causality coupling is not solved",
                ));
            }
            _ => {}
        }
        if need_der(op.out) && dep {
            return Err(eq.fail(
                op.element,
                "a signal whose rate is needed depends on an unknown",
            ));
        }
        zdep[op.out] = dep;
    }
    for spec in moduli {
        if spec.signals.iter().any(|s| zdep[*s]) {
            return Err(eq.fail(
                spec.element,
                "its modulus reads a signal that depends on an unknown",
            ));
        }
        if spec.need_rate && spec.displacements.iter().any(|&d| zdep[eq.rate_of[d].0]) {
            return Err(eq.fail(
                spec.element,
                "the rate of a displacement its modulus reads depends on an unknown",
            ));
        }
    }
    Ok(())
}

/// Stage 6: the ordered equations as a flat program. Every signal becomes
/// an affine form over the unknowns with only its structural nonzeros;
/// junction copies and sign flips are aliases.
/// How to lower: whether to schedule the instructions into runs, and the
/// cut width of the sparse form (`None`: dense).
#[derive(Clone, Copy)]
struct How {
    schedule: bool,
    cut_width: Option<usize>,
}

fn lower(
    eq: &Equations<'_>,
    emitted: &Emitted<'_>,
    ordered: &Ordered,
    rates: &Rates,
    positions: &[bool],
    n_inputs: usize,
    how: How,
) -> Result<Program, CompileError> {
    let How {
        schedule,
        cut_width,
    } = how;
    let Emitted {
        ops,
        moduli,
        groups,
    } = *emitted;
    let n_states = positions.len();
    let mut l = Lowering::new(n_states, n_inputs, ordered.unknowns.len());
    l.schedule = schedule;
    l.cut_width = cut_width;
    let n_total = ordered.n_total;
    let mut val: Vec<Form> = vec![Form::default(); n_total];
    let mut der: Vec<Form> = vec![Form::default(); n_total];
    let mut group_out: Vec<Vec<(Val, Val)>> = vec![Vec::new(); groups.len()];
    let mut mod_out: Vec<(Val, Val)> = vec![(None, None); moduli.len()];
    let need_der = |s: usize| s < rates.need_der.len() && rates.need_der[s];
    // A displacement's state register and, when wanted, its rate.
    let displacement = |val: &[Form], d: usize, rate: bool| -> (usize, Val) {
        let (s, sign) = eq.rate_of[d];
        let r = val[s].c0();
        (
            d,
            if !rate {
                None
            } else if sign < 0.0 {
                r.map(|t| t.negated())
            } else {
                r
            },
        )
    };
    // Whether the implicit system is symmetric by construction (see
    // `carries_unknowns_reciprocally` and `symmetric_unknowns`): cleared by
    // any op that carries the unknowns through anything but junctions,
    // transformers and inertias.
    let mut reciprocal = true;
    for step in &ordered.order {
        if let Step::Op(i) = *step {
            reciprocal &= carries_unknowns_reciprocally(eq, &ops[i], &val, &der);
        }
        match *step {
            Step::Group(gi) => {
                let spec = &groups[gi];
                let disp: Vec<(usize, Val)> = spec
                    .displacements
                    .iter()
                    .map(|&d| displacement(&val, d, spec.need_rate))
                    .collect();
                group_out[gi] = match &spec.traced {
                    Some(f) => {
                        let q: Vec<Sym> =
                            disp.iter().map(|&(s, r)| Sym::new(l.state(s), r)).collect();
                        let time = time_sym(&mut l, spec.need_rate);
                        let mut out = vec![Sym::new(None, None); spec.outputs];
                        traced(&mut l, || f(&q, time, &mut out));
                        out.iter().map(|o| (o.value(), o.rate())).collect()
                    }
                    None => l.group(spec.f.clone(), disp, spec.outputs, spec.need_rate),
                };
            }
            Step::Modulus(m) => {
                let spec = &moduli[m];
                mod_out[m] = match &spec.src {
                    ModSource::Group { group, index } => group_out[*group][*index],
                    ModSource::Own { f, traced: tf } => {
                        let disp: Vec<(usize, Val)> = spec
                            .displacements
                            .iter()
                            .map(|&d| displacement(&val, d, spec.need_rate))
                            .collect();
                        let sigs: Vec<Val> = spec.signals.iter().map(|&s| val[s].c0()).collect();
                        match tf {
                            Some(tf) => {
                                let q: Vec<Sym> =
                                    disp.iter().map(|&(s, r)| Sym::new(l.state(s), r)).collect();
                                let sv: Vec<Sym> =
                                    sigs.iter().map(|&v| Sym::new(v, None)).collect();
                                let time = time_sym(&mut l, spec.need_rate);
                                let o = traced(&mut l, || {
                                    tf(&TracedInput {
                                        displacements: &q,
                                        signals: &sv,
                                        time,
                                    })
                                });
                                (o.value(), o.rate())
                            }
                            None => l.modulus(f.clone(), disp, sigs, spec.need_rate),
                        }
                    }
                };
            }
            Step::Op(i) => {
                let op = &ops[i];
                let need = need_der(op.out);
                let (v, d) = match &op.kind {
                    OpKind::Source(src) => {
                        let v = match src {
                            Src::Const(c) => l.constant(*c),
                            Src::Time(f) => l.time(f.clone()),
                            Src::Input(k) => l.input(*k),
                        };
                        (Form::value(v), Form::default())
                    }
                    OpKind::Storage { state, law, z } => {
                        let x = l.state(*state);
                        let (v, slope) = match law {
                            Law::Linear(k) => {
                                let k = *k;
                                let kk = l.constant(k);
                                (l.div(x, kk), l.constant(1.0 / k))
                            }
                            Law::Nonlinear(law) => l.law(law.clone(), x, false, need),
                        };
                        let d = match (need, z) {
                            (true, Some(z)) => {
                                let unit = l.unknown(*z);
                                l.scale(&unit, slope)
                            }
                            _ => Form::default(),
                        };
                        (Form::value(v), d)
                    }
                    OpKind::Sum(terms) => {
                        let mut parts = Vec::with_capacity(terms.len());
                        let mut dparts = Vec::new();
                        for &(s, k) in terms {
                            let kk = l.constant(k);
                            parts.push(l.scale(&val[s], kk));
                            if need {
                                dparts.push(l.scale(&der[s], kk));
                            }
                        }
                        let v = l.combine(&parts.iter().collect::<Vec<_>>());
                        let d = if need {
                            l.combine(&dparts.iter().collect::<Vec<_>>())
                        } else {
                            Form::default()
                        };
                        (v, d)
                    }
                    OpKind::Scale { input, k } => {
                        let kk = l.constant(*k);
                        let v = l.scale(&val[*input], kk);
                        let d = if need {
                            l.scale(&der[*input], kk)
                        } else {
                            Form::default()
                        };
                        (v, d)
                    }
                    OpKind::Modulated {
                        input,
                        modulus,
                        invert,
                    } => {
                        let (m, md) = mod_out[*modulus];
                        let one = l.constant(1.0);
                        let k = if *invert { l.div(one, m) } else { m };
                        let v = l.scale(&val[*input], k);
                        let d = if need {
                            let kd = if *invert {
                                let mm = l.mul(m, m);
                                l.div(md, mm).map(|t| t.negated())
                            } else {
                                md
                            };
                            // The input is free of unknowns (checked in stage 5).
                            let spin = Form::value(l.mul(kd, val[*input].c0()));
                            let scaled = l.scale(&der[*input], k);
                            l.combine(&[&scaled, &spin])
                        } else {
                            Form::default()
                        };
                        (v, d)
                    }
                    OpKind::Derivative { input, k } => {
                        let kk = l.constant(*k);
                        (l.scale(&der[*input], kk), Form::default())
                    }
                    OpKind::Nonlinear {
                        input,
                        law,
                        inverse,
                    } => {
                        let (v, slope) = l.law(law.clone(), val[*input].c0(), *inverse, need);
                        let d = if need {
                            l.scale(&der[*input], slope)
                        } else {
                            Form::default()
                        };
                        (Form::value(v), d)
                    }
                    OpKind::Unknown { z } => (l.unknown(*z), Form::default()),
                };
                val[op.out] = v;
                if need {
                    der[op.out] = d;
                }
            }
        }
    }
    // The implicit rows, each scaled by its storage parameter so a
    // mechanical system's matrix comes out as its symmetric mass matrix.
    let storage_param = |state: usize| {
        ops.iter().find_map(|op| match &op.kind {
            OpKind::Storage {
                state: s,
                law: Law::Linear(k),
                ..
            } if *s == state && *k > 0.0 => Some(*k),
            _ => None,
        })
    };
    let rows = ordered
        .unknowns
        .iter()
        .map(|u| match *u {
            Unknown::StateRate {
                state,
                signal,
                sign,
            } => (val[signal].clone(), sign < 0.0, storage_param(state)),
            Unknown::Tear { slot, .. } => (val[slot].clone(), false, None),
        })
        .collect();
    let symmetric = reciprocal && symmetric_unknowns(eq, ops, &ordered.unknowns);
    let mut state_rates: Vec<(Form, bool)> = eq
        .rate_of
        .iter()
        .map(|&(s, sign)| (val[s].clone(), sign < 0.0))
        .collect();
    if symmetric || cut_width.is_some() {
        // The rate of a state whose rate is an unknown is that unknown, as
        // solved: its own row's form would need every coefficient of the
        // row, both triangles of the system (or, cut, the cuts' unknowns
        // the row names, which the solution has anyway).
        for (z, u) in ordered.unknowns.iter().enumerate() {
            if let Unknown::StateRate { state, .. } = *u {
                state_rates[state] = (l.unknown(z), false);
            }
        }
    }
    val.truncate(2 * eq.g.bonds.len());
    // The hot signals: the effort and flow of each source and resistor,
    // which the energy ledger (`ledger::Accounts`) integrates at every
    // stage.
    let mut hot = vec![false; val.len()];
    for (i, el) in eq.g.elements().iter().enumerate() {
        if matches!(el.kind, Kind::Se(_) | Kind::Sf(_) | Kind::R(_)) {
            for (b, _) in eq.g.bonds_at(ElementId(i as u32)) {
                hot[sig(b, Variable::Effort)] = true;
                hot[sig(b, Variable::Flow)] = true;
            }
        }
    }
    Ok(l.finish(rows, state_rates, positions, val, hot, symmetric))
}

/// Whether `op` keeps the implicit system symmetric: it carries no unknown
/// (in its inputs' values or rates), or it is a junction's sum with unit
/// signs, a transformer (constant or modulated) or an inertia's derivative
/// (linear law). Those are power-conserving and reciprocal: what maps the
/// unknowns' rates forward to the dependent inertias' flow rates, `T`, maps
/// their efforts back as `T^T`, so the scaled system is
/// `K + T^T diag(m) T` (see [`symmetric_unknowns`]). A gyrator, resistor,
/// capacitor or nonlinear law on the path would break that.
fn carries_unknowns_reciprocally(eq: &Equations<'_>, op: &Op, val: &[Form], der: &[Form]) -> bool {
    let carries = |s: usize| val[s].has_unknowns() || der[s].has_unknowns();
    if !op.inputs().into_iter().any(carries) {
        return true;
    }
    let kind = &eq.g.elements()[op.element.index()].kind;
    match (&op.kind, kind) {
        (OpKind::Sum(terms), Kind::Zero | Kind::One) => {
            terms.iter().all(|&(_, k)| k == 1.0 || k == -1.0)
        }
        (OpKind::Scale { .. } | OpKind::Modulated { .. }, Kind::Tf(_)) => true,
        // Any sign: the unit pairs' `-1` is symmetric too (definiteness is
        // Cholesky's to find).
        (OpKind::Derivative { .. }, Kind::I(Law::Linear(_))) => true,
        _ => false,
    }
}

/// Whether every unknown is the rate of an inertia's momentum with a
/// positive linear law (no torn loop signal, no capacitor): with
/// [`carries_unknowns_reciprocally`] on every op, the implicit system
/// scaled by those inertias is a symmetric mass matrix by construction.
fn symmetric_unknowns(eq: &Equations<'_>, ops: &[Op], unknowns: &[Unknown]) -> bool {
    !unknowns.is_empty()
        && unknowns.iter().all(|u| match *u {
            Unknown::StateRate { state, .. } => ops.iter().any(|op| {
                matches!(op.kind, OpKind::Storage { state: s, law: Law::Linear(k), .. }
                    if s == state && k > 0.0)
                    && matches!(eq.g.elements()[op.element.index()].kind, Kind::I(_))
            }),
            Unknown::Tear { .. } => false,
        })
}

type Val = super::program::Val;

/// Time as a traced number, with unit rate when rates are wanted.
fn time_sym(l: &mut Lowering, rate: bool) -> Sym {
    let d = if rate { l.constant(1.0) } else { None };
    Sym::new(l.time_reg(), d)
}

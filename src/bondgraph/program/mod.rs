//! The flat program an evaluation runs.
//!
//! [`super::compile`] orders the causal equations; this stage lowers them,
//! once, to straight-line instructions over one array of f64 registers, and
//! runs them. What the lowering decides at compile time, so an evaluation
//! does not:
//!
//! - **Affine forms with a fixed sparsity.** Every signal is `c0 + sum c_j z_j`
//!   over the unknowns `z` of the implicit part (state rates coupled through
//!   derivative causality, torn loop signals). Which `c_j` are nonzero is
//!   known from the graph, so only those are computed.
//! - **Aliases.** A junction's common variable, a sign flip, a product with
//!   an exact `+-1`: none costs an instruction, a signal just names another
//!   signal's register with a sign.
//! - **Constants folded.** Products and sums of constants are computed at
//!   compile time with the same operations in the same order as at run time,
//!   so folding never moves a bit.
//! - **Common subexpressions merged**: one register per distinct product,
//!   quotient or sum.
//! - **The implicit system** of a mechanical graph, scaled column by column
//!   by the storage parameters, is the symmetric positive-definite mass
//!   matrix: it is factored by Cholesky, with partial-pivoting LU as the
//!   general fallback (loops, mixed or non-symmetric couplings). When the
//!   compiler shows it symmetric by construction, one triangle, the cheaper
//!   to compute, is assembled and mirrored, and a state whose rate is an
//!   unknown takes that unknown as solved (its row's form would need both
//!   triangles, and reading it back amplifies the row's round-off).
//! - **Stages compute less.** An integrator's stage (`Model::evaluate_rates`)
//!   runs only what the state rates and the energy accounts' signals (each
//!   source's and resistor's effort and flow) need; a full evaluation
//!   computes every bond signal. The rates are the same bits.
//! - **Reads on demand.** An evaluation computes the state rates; a bond's
//!   effort or flow is `c0 + c . z` from the registers, summed when read.
//! - **Or a sparse system.** With a cut width (the sparse form, see
//!   module `sparse`), a form with more unknowns than the width becomes one
//!   fresh unknown `w` whose own row is `w = sum c_j z_j`: forms stay
//!   narrow, the system grows by the cuts and stays sparse, and it is solved
//!   by an elimination compiled once (static pivots, checked; partial
//!   pivoting LU of the same system as the fallback).
//! - **Runs of one kind.** The instructions are executed in an order that
//!   groups independent instructions of one shape (a product, a sum of two
//!   products, ...) into runs over typed arrays (module `code`): one dispatch per
//!   run instead of per instruction, the same operations, the same bits.
//! - **Native code.** After [`NATIVE_AFTER`] runs ([`Execution`]), a
//!   code's arithmetic runs as machine code that Cranelift made from the
//!   same walk over its instructions (module `native`): no interpreter
//!   bookkeeping per operation, the same operations in the same order, the
//!   same bits. A code too large to gain stays interpreted.
//!
//! Modulus functions and groups stay opaque closures over dual numbers; the
//! program calls each once per evaluation and keeps its values and rates in
//! registers.

mod batch;
mod code;
mod native;
mod sparse;

use std::collections::HashMap;
use std::sync::Arc;

pub(super) use batch::{Batch, LANES};
use code::Code;
pub use code::{Execution, NATIVE_AFTER};
use sparse::{Sparse, SparseWork};

use super::dual::Dual;
use super::graph::{GroupFn, ModulusFn, ModulusInput, NonlinearLaw, TimeFn};
use crate::linalg::lu_solve;

/// A register index.
type Reg = u32;

/// A register read with a sign: `+r` or `-r`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(super) struct Term {
    reg: Reg,
    neg: bool,
}

impl Term {
    fn pos(reg: Reg) -> Term {
        Term { reg, neg: false }
    }
    pub(super) fn negated(self) -> Term {
        Term {
            reg: self.reg,
            neg: !self.neg,
        }
    }
    #[inline(always)]
    fn read(self, r: &[f64]) -> f64 {
        let v = get(r, self.reg);
        if self.neg { -v } else { v }
    }
}

/// Register `i`. Every register a program names is below the length of
/// its register file: [`Lowering::finish`] checks it, and [`Program::run`]
/// checks the file it is given, so the hot loop reads without bounds checks.
#[inline(always)]
fn get(r: &[f64], i: Reg) -> f64 {
    debug_assert!((i as usize) < r.len());
    // SAFETY: `i < r.len()`, checked when the program was built and the
    // file's length checked at the start of the run (see above).
    unsafe { *r.get_unchecked(i as usize) }
}

/// Writes register `i` (same invariant as [`get`]).
#[inline(always)]
fn set(r: &mut [f64], i: Reg, v: f64) {
    debug_assert!((i as usize) < r.len());
    // SAFETY: as in `get`.
    unsafe { *r.get_unchecked_mut(i as usize) = v }
}

/// A value known to be zero at compile time is `None`.
pub(super) type Val = Option<Term>;

pub(super) fn neg(v: Val) -> Val {
    v.map(Term::negated)
}

/// A signal as an affine form over the unknowns: `c0 + sum_j c_j z_j`, with
/// only the structurally nonzero `c_j`, in increasing `j`.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Form {
    c0: Val,
    z: Vec<(u32, Term)>,
}

impl Form {
    /// Calls `f` with every register the form reads (its unknowns apart).
    fn registers(&self, mut f: impl FnMut(Reg)) {
        self.c0.iter().for_each(|t| f(t.reg));
        self.z.iter().for_each(|(_, t)| f(t.reg));
    }

    /// A form with only a constant part.
    pub(super) fn value(c0: Val) -> Form {
        Form { c0, z: Vec::new() }
    }
    /// The constant part.
    pub(super) fn c0(&self) -> Val {
        self.c0
    }
    /// Whether the form depends on any unknown.
    pub(super) fn has_unknowns(&self) -> bool {
        !self.z.is_empty()
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Instr {
    /// `out = a + b`.
    Add { out: Reg, a: Term, b: Term },
    /// `out = sum of the terms pool[start..start + len]` (in order).
    Lin { out: Reg, start: u32, len: u32 },
    /// `out = sum of +-a*b over dots[start..start + len]` (in order): a sum
    /// whose single-use products are fused into it (a plain term multiplies
    /// by the register holding 1, exactly).
    Dot { out: Reg, start: u32, len: u32 },
    /// `out = a * b`.
    Mul { out: Reg, a: Reg, b: Reg },
    /// `out = a / b`.
    Div { out: Reg, a: Reg, b: Reg },
    /// `sin = sin(a)`, `cos = cos(a)`.
    SinCos { sin: Reg, cos: Reg, a: Reg },
    /// `out = f(t)` for time function `f`.
    Time { out: Reg, f: u32 },
    /// A nonlinear law at `input`: `out = phi(input)` (or `phi^-1`), and its
    /// slope `d out / d input` into `slope` when wanted.
    Law {
        out: Reg,
        slope: Option<Reg>,
        input: Term,
        law: u32,
        inverse: bool,
    },
    /// A modulus function or group.
    Call(u32),
}

#[derive(Clone)]
enum CallFn {
    Group(GroupFn),
    Modulus(ModulusFn),
}

#[derive(Clone)]
struct Call {
    f: CallFn,
    /// Each displacement: its state's register and its rate (if wanted).
    displacements: Vec<(Reg, Val)>,
    /// Bond signals a modulus reads (values only).
    signals: Vec<Val>,
    /// Whether time carries a unit rate.
    time_rate: bool,
    /// Each output: the register of its value and of its rate (if wanted).
    outputs: Vec<(Reg, Option<Reg>)>,
}

impl Call {
    /// Calls `f` with every register the call reads.
    fn inputs(&self, mut f: impl FnMut(Reg)) {
        for &(s, rate) in &self.displacements {
            f(s);
            rate.iter().for_each(|t| f(t.reg));
        }
        self.signals.iter().flatten().for_each(|t| f(t.reg));
    }

    /// Calls `f` with every register the call writes.
    fn outputs(&self, mut f: impl FnMut(Reg)) {
        for &(v, d) in &self.outputs {
            f(v);
            d.into_iter().for_each(&mut f);
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Mul(Reg, Reg),
    Div(Reg, Reg),
}

/// The implicit system `z = c0 + C z`, assembled as `S y = b` with
/// `S = (1 - C) K`, `z = K y`, where `K` is the diagonal of the unknowns'
/// storage parameters (1 for a torn signal or a cut). For a mechanical
/// graph in the dense form `S` is the mass matrix of the independent
/// momenta: symmetric positive definite. The sparse elimination solves
/// `(1 - C) z = c0` unscaled (its pivots are checked row by row).
#[derive(Clone, Debug, Default, PartialEq)]
struct Implicit {
    n: usize,
    /// Right-hand side of each row: `sign * c0`.
    rhs: Vec<(Val, bool)>,
    /// Nonzero coefficients `(row, column, c)` with the row's sign applied.
    entries: Vec<(u32, u32, Term)>,
    /// For a system symmetric by construction: the entries of the one
    /// triangle that is assembled and mirrored (the cheaper to compute),
    /// so the other triangle's coefficients are not computed in a stage.
    triangle: Option<Vec<(u32, u32, Term)>>,
    /// Column scales `K` (None: 1).
    scale: Vec<Option<Reg>>,
}

impl Implicit {
    /// Calls `f` with every register the system's solution reads.
    fn registers(&self, mut f: impl FnMut(Reg)) {
        self.rhs
            .iter()
            .for_each(|(c0, _)| c0.iter().for_each(|t| f(t.reg)));
        self.solved_entries().iter().for_each(|&(_, _, t)| f(t.reg));
        self.scale.iter().flatten().for_each(|&r| f(r));
    }

    /// The entries the solution assembles: one triangle when the system is
    /// symmetric by construction, else all.
    fn solved_entries(&self) -> &[(u32, u32, Term)] {
        self.triangle.as_deref().unwrap_or(&self.entries)
    }

    /// `s = (1 - C) K` over `entries` (each read by `read`) and `b`, the
    /// right-hand side.
    fn fill(
        &self,
        entries: &[(u32, u32, Term)],
        s: &mut [f64],
        b: &mut [f64],
        r: &[f64],
        read: impl Fn(Term) -> f64,
    ) {
        let n = self.n;
        s.fill(0.0);
        for i in 0..n {
            s[i * n + i] = 1.0;
        }
        for &(row, col, c) in entries {
            s[row as usize * n + col as usize] -= read(c);
        }
        for (col, k) in self.scale.iter().enumerate() {
            if let Some(k) = k {
                let k = r[*k as usize];
                for row in 0..n {
                    s[row * n + col] *= k;
                }
            }
        }
        for (b, &(c0, negate)) in b.iter_mut().zip(&self.rhs) {
            let v = c0.map_or(0.0, |t| t.read(r));
            *b = if negate { -v } else { v };
        }
    }
}

/// Which factorization solved the last evaluation's implicit system.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Factorization {
    /// No implicit system.
    None,
    /// Cholesky: the scaled system was symmetric positive definite.
    Cholesky,
    /// Partial-pivoting LU.
    Lu,
    /// The compiled sparse elimination (module `sparse`).
    Sparse,
    /// Partial-pivoting LU of the sparse form's system, after a pivot of
    /// its static order was too small.
    SparseFallback,
}

/// A lowered model: immutable, shared by the model and its workspaces.
#[derive(Clone)]
pub(super) struct Program {
    /// The instructions, in the lowering's order (for counts).
    instrs: Vec<Instr>,
    /// The same, scheduled for execution: the state rates and every bond
    /// signal.
    code: Code,
    /// What an integrator's stage needs, scheduled: the state rates and the
    /// hot signals.
    hot_code: Code,
    /// Which bond signals are current after a stage.
    hot: Vec<bool>,
    /// What the position-like states' rates need, scheduled.
    pos_code: Code,
    /// The position-like states.
    pos_states: Vec<usize>,
    /// Whether their rates need the implicit system.
    pos_solve: bool,
    /// Registers whose product was fused into a sum: its operands, for
    /// reading a bond signal that names the register.
    fused: Vec<Option<(Reg, Reg)>>,
    calls: Vec<Call>,
    times: Vec<TimeFn>,
    laws: Vec<Arc<dyn NonlinearLaw>>,
    init: Vec<f64>,
    n_states: usize,
    n_inputs: usize,
    t_reg: Reg,
    /// Each unknown's register.
    z_regs: Vec<Reg>,
    /// The implicit part's own unknowns (the first of `z_regs`).
    n_unknowns: usize,
    implicit: Implicit,
    /// The compiled sparse elimination, when the lowering cut forms.
    sparse: Option<Sparse>,
    /// Each state's rate.
    rates: Vec<Form>,
    /// Each input's forward cone in the stage's instructions.
    cones: Vec<Cone>,
    /// Every bond signal, `[e0, f0, e1, f1, ...]`.
    signals: Vec<Form>,
    max_displacements: usize,
    max_signals: usize,
    max_outputs: usize,
}

/// What a change of one input alone changes in an integrator's stage: the
/// stage's instructions that read it, directly or not, in their order, and
/// whether any of them reaches the implicit system's matrix (then a change
/// of the input needs a new factorization, not only a new right-hand
/// side).
#[derive(Clone)]
struct Cone {
    code: Code,
    matrix: bool,
}

/// Counts of a lowered program, for reports and benchmarks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProgramStats {
    /// Registers.
    pub registers: usize,
    /// Sums.
    pub sums: usize,
    /// Products and quotients.
    pub products: usize,
    /// Sine-cosine pairs.
    pub trig: usize,
    /// Calls of modulus functions and groups, time functions and laws.
    pub calls: usize,
    /// Nonzero coefficients of the implicit system.
    pub implicit_entries: usize,
    /// Floating-point additions and multiplications of the instructions
    /// (the implicit system's assembly and solution apart).
    pub flops: usize,
    /// Runs of instructions of one kind a full evaluation executes: the
    /// dispatches it pays.
    pub runs: usize,
    /// Additions and multiplications of an integrator's stage, which
    /// computes the state rates and the energy accounts' signals only.
    pub stage_flops: usize,
    /// Whether the implicit system is symmetric by construction, so one
    /// triangle is computed and factored by Cholesky.
    pub symmetric: bool,
    /// Unknowns of the implicit system, cuts included.
    pub unknowns: usize,
    /// Of those, forms cut into unknowns of their own (the sparse form).
    pub cuts: usize,
    /// Additions, multiplications and divisions of assembling and solving
    /// the implicit system once (counted, for the dense form, as `n^2` to
    /// assemble and Cholesky's `n^3 / 3 + 2 n^2`).
    pub solve_flops: usize,
    /// Whether the system is solved by the compiled sparse elimination.
    pub sparse: bool,
}

/// Builds a program: registers, instructions, and the forms of signals.
pub(super) struct Lowering {
    instrs: Vec<Instr>,
    pool: Vec<Term>,
    dots: Vec<(Reg, Reg, bool)>,
    calls: Vec<Call>,
    times: Vec<TimeFn>,
    laws: Vec<Arc<dyn NonlinearLaw>>,
    /// Compile-time value of each register, if constant.
    konst: Vec<Option<f64>>,
    consts: HashMap<u64, Reg>,
    cse: HashMap<Key, Reg>,
    sums: HashMap<Vec<Term>, Reg>,
    sincos: HashMap<Term, (Reg, Reg)>,
    n_states: usize,
    n_inputs: usize,
    n_unknowns: usize,
    t_reg: Reg,
    /// Each unknown's register: the implicit part's own unknowns at
    /// `t_reg + 1 ..`, then the cuts'.
    z_regs: Vec<Reg>,
    /// With a width, a form wider than it is cut into a fresh unknown
    /// (see [`Lowering::combine`] and module `sparse`).
    pub(super) cut_width: Option<usize>,
    /// Each cut's row: the linear part it stands for.
    cut_rows: Vec<Form>,
    /// Whether to schedule the instructions into runs of one kind (else
    /// they run in the order emitted).
    pub(super) schedule: bool,
}

impl Lowering {
    /// Registers for the states, the inputs, time and the unknowns.
    pub(super) fn new(n_states: usize, n_inputs: usize, n_unknowns: usize) -> Lowering {
        let fixed = n_states + n_inputs + 1 + n_unknowns;
        let t_reg = (n_states + n_inputs) as Reg;
        Lowering {
            instrs: Vec::new(),
            pool: Vec::new(),
            dots: Vec::new(),
            calls: Vec::new(),
            times: Vec::new(),
            laws: Vec::new(),
            konst: vec![None; fixed],
            consts: HashMap::new(),
            cse: HashMap::new(),
            sums: HashMap::new(),
            sincos: HashMap::new(),
            n_states,
            n_inputs,
            n_unknowns,
            t_reg,
            z_regs: (0..n_unknowns as Reg).map(|j| t_reg + 1 + j).collect(),
            cut_width: None,
            cut_rows: Vec::new(),
            schedule: true,
        }
    }

    fn fresh(&mut self) -> Reg {
        self.konst.push(None);
        (self.konst.len() - 1) as Reg
    }

    /// State `k`.
    pub(super) fn state(&self, k: usize) -> Val {
        Some(Term::pos(k as Reg))
    }
    /// Time.
    pub(super) fn time_reg(&self) -> Val {
        Some(Term::pos(self.t_reg))
    }
    /// Input `k`.
    pub(super) fn input(&self, k: usize) -> Val {
        Some(Term::pos((self.n_states + k) as Reg))
    }
    /// Unknown `j` as a form.
    pub(super) fn unknown(&mut self, j: usize) -> Form {
        let one = self.constant(1.0).expect("one is not zero");
        Form {
            c0: None,
            z: vec![(j as u32, one)],
        }
    }

    /// A constant: zero is `None`, a negative one a negated register.
    pub(super) fn constant(&mut self, v: f64) -> Val {
        if v == 0.0 {
            return None;
        }
        let (mag, negative) = if v < 0.0 { (-v, true) } else { (v, false) };
        let reg = match self.consts.get(&mag.to_bits()) {
            Some(&r) => r,
            None => {
                let r = self.fresh();
                self.konst[r as usize] = Some(mag);
                self.consts.insert(mag.to_bits(), r);
                r
            }
        };
        Some(Term { reg, neg: negative })
    }

    fn value_of(&self, v: Val) -> Option<f64> {
        match v {
            None => Some(0.0),
            Some(t) => self.konst[t.reg as usize].map(|k| if t.neg { -k } else { k }),
        }
    }

    /// A register holding `v` (the zero constant for `None`), with its sign.
    fn materialize(&mut self, v: Val) -> Term {
        match v {
            Some(t) => t,
            None => {
                // A register that is never written: 0 from `init`.
                let r = self.fresh();
                self.konst[r as usize] = Some(0.0);
                Term::pos(r)
            }
        }
    }

    fn emit(&mut self, key: Key, make: impl FnOnce(Reg) -> Instr) -> Reg {
        if let Some(&r) = self.cse.get(&key) {
            return r;
        }
        let out = self.fresh();
        self.instrs.push(make(out));
        self.cse.insert(key, out);
        out
    }

    /// `a * b`.
    pub(super) fn mul(&mut self, a: Val, b: Val) -> Val {
        let (ta, tb) = (a?, b?);
        match (self.value_of(a), self.value_of(b)) {
            (Some(x), Some(y)) => return self.constant(x * y),
            (Some(1.0), _) => return b,
            (Some(-1.0), _) => return neg(b),
            (_, Some(1.0)) => return a,
            (_, Some(-1.0)) => return neg(a),
            _ => {}
        }
        // IEEE products commute, and (-x) y = -(x y): sign out, operands sorted.
        let (p, q) = (ta.reg.min(tb.reg), ta.reg.max(tb.reg));
        let out = self.emit(Key::Mul(p, q), |out| Instr::Mul { out, a: p, b: q });
        Some(Term {
            reg: out,
            neg: ta.neg != tb.neg,
        })
    }

    /// `a / b`.
    pub(super) fn div(&mut self, a: Val, b: Val) -> Val {
        // 0 / b is 0 (a zero b gives NaN, which the value shows anyway).
        a?;
        if let (Some(x), Some(y)) = (self.value_of(a), self.value_of(b)) {
            return self.constant(x / y);
        }
        if self.value_of(b) == Some(1.0) {
            return a;
        }
        let ta = self.materialize(a);
        let tb = self.materialize(b);
        let out = self.emit(Key::Div(ta.reg, tb.reg), |out| Instr::Div {
            out,
            a: ta.reg,
            b: tb.reg,
        });
        Some(Term {
            reg: out,
            neg: ta.neg != tb.neg,
        })
    }

    /// The sum of `terms` in order (zeros dropped: adding an exact zero
    /// changes nothing).
    pub(super) fn sum(&mut self, terms: &[Val]) -> Val {
        let live: Vec<Term> = terms.iter().flatten().copied().collect();
        match live.len() {
            0 => return None,
            1 => return Some(live[0]),
            _ => {}
        }
        if live.iter().all(|t| self.konst[t.reg as usize].is_some()) {
            let mut acc = 0.0;
            for (k, t) in live.iter().enumerate() {
                let v = self.value_of(Some(*t)).expect("constant");
                acc = if k == 0 { v } else { acc + v };
            }
            return self.constant(acc);
        }
        // -(a + b) = (-a) + (-b) in IEEE arithmetic: lead with a plus sign.
        let flip = live[0].neg;
        let canon: Vec<Term> = live
            .iter()
            .map(|t| if flip { t.negated() } else { *t })
            .collect();
        let out = match self.sums.get(&canon) {
            Some(&r) => r,
            None => {
                let out = self.fresh();
                if let [a, b] = canon[..] {
                    self.instrs.push(Instr::Add { out, a, b });
                } else {
                    let start = self.pool.len() as u32;
                    let len = canon.len() as u32;
                    self.pool.extend_from_slice(&canon);
                    self.instrs.push(Instr::Lin { out, start, len });
                }
                self.sums.insert(canon, out);
                out
            }
        };
        Some(Term {
            reg: out,
            neg: flip,
        })
    }

    /// `(sin a, cos a)`, computed once per argument.
    pub(super) fn sin_cos(&mut self, a: Val) -> (Val, Val) {
        if let Some(x) = self.value_of(a) {
            return (self.constant(x.sin()), self.constant(x.cos()));
        }
        let t = a.expect("a constant zero is folded above");
        let (sin, cos) = match self.sincos.get(&t) {
            Some(&p) => p,
            None => {
                let arg = if t.neg {
                    // A negated argument needs its own register.
                    let out = self.fresh();
                    let start = self.pool.len() as u32;
                    self.pool.push(t);
                    self.instrs.push(Instr::Lin { out, start, len: 1 });
                    out
                } else {
                    t.reg
                };
                let (sin, cos) = (self.fresh(), self.fresh());
                self.instrs.push(Instr::SinCos { sin, cos, a: arg });
                self.sincos.insert(t, (sin, cos));
                (sin, cos)
            }
        };
        (Some(Term::pos(sin)), Some(Term::pos(cos)))
    }

    /// `k * f`, component by component.
    pub(super) fn scale(&mut self, f: &Form, k: Val) -> Form {
        let c0 = self.mul(k, f.c0);
        let mut z = Vec::with_capacity(f.z.len());
        for &(j, c) in &f.z {
            if let Some(t) = self.mul(k, Some(c)) {
                z.push((j, t));
            }
        }
        Form { c0, z }
    }

    /// `sum_i f_i`, component by component, terms in the order given.
    ///
    /// Every form's unknowns are sorted and distinct (a form is built only
    /// by [`Form::value`], [`Lowering::unknown`], [`Lowering::scale`] and
    /// this, which all keep them so), so the parts are merged with one
    /// cursor each: `O(p u)` for `p` parts and `u` unknowns in their union.
    /// Looking each unknown up in each part was `O(p u^2)`, and cubic in
    /// the length of a resistive ladder, whose forms grow with it.
    pub(super) fn combine(&mut self, parts: &[&Form]) -> Form {
        let c0s: Vec<Val> = parts.iter().map(|f| f.c0).collect();
        let c0 = self.sum(&c0s);
        debug_assert!(
            parts
                .iter()
                .all(|f| f.z.windows(2).all(|w| w[0].0 < w[1].0))
        );
        let mut cursor = vec![0usize; parts.len()];
        let mut z = Vec::new();
        let mut cs: Vec<Val> = Vec::with_capacity(parts.len());
        loop {
            // The smallest unknown any part has left.
            let next = parts
                .iter()
                .zip(&cursor)
                .filter_map(|(f, &k)| f.z.get(k).map(|e| e.0))
                .min();
            let Some(j) = next else { break };
            cs.clear();
            for (f, k) in parts.iter().zip(cursor.iter_mut()) {
                match f.z.get(*k) {
                    Some(&(i, t)) if i == j => {
                        cs.push(Some(t));
                        *k += 1;
                    }
                    _ => cs.push(None),
                }
            }
            if let Some(t) = self.sum(&cs) {
                z.push((j, t));
            }
        }
        match self.cut_width {
            Some(w) if z.len() > w => Form {
                c0,
                z: vec![self.cut(z)],
            },
            _ => Form { c0, z },
        }
    }

    /// A fresh unknown `w = sum c_j z_j` (its own row of the implicit
    /// system), as the coefficient 1 on `w`.
    fn cut(&mut self, z: Vec<(u32, Term)>) -> (u32, Term) {
        let j = self.z_regs.len() as u32;
        let reg = self.fresh();
        self.z_regs.push(reg);
        self.cut_rows.push(Form { c0: None, z });
        (j, self.constant(1.0).expect("one is not zero"))
    }

    /// `f(t)`.
    pub(super) fn time(&mut self, f: TimeFn) -> Val {
        self.times.push(f);
        let out = self.fresh();
        self.instrs.push(Instr::Time {
            out,
            f: (self.times.len() - 1) as u32,
        });
        Some(Term::pos(out))
    }

    /// A nonlinear law at `input`: its value and, when `slope`, its slope.
    pub(super) fn law(
        &mut self,
        law: Arc<dyn NonlinearLaw>,
        input: Val,
        inverse: bool,
        slope: bool,
    ) -> (Val, Val) {
        let input = self.materialize(input);
        self.laws.push(law);
        let out = self.fresh();
        let slope = slope.then(|| self.fresh());
        self.instrs.push(Instr::Law {
            out,
            slope,
            input,
            law: (self.laws.len() - 1) as u32,
            inverse,
        });
        (Some(Term::pos(out)), slope.map(Term::pos))
    }

    /// Calls a group: each output's value and, when `rate`, its rate.
    pub(super) fn group(
        &mut self,
        f: GroupFn,
        displacements: Vec<(usize, Val)>,
        outputs: usize,
        rate: bool,
    ) -> Vec<(Val, Val)> {
        self.call(CallFn::Group(f), displacements, Vec::new(), outputs, rate)
    }

    /// Calls a modulus function: its value and, when `rate`, its rate.
    pub(super) fn modulus(
        &mut self,
        f: ModulusFn,
        displacements: Vec<(usize, Val)>,
        signals: Vec<Val>,
        rate: bool,
    ) -> (Val, Val) {
        self.call(CallFn::Modulus(f), displacements, signals, 1, rate)[0]
    }

    fn call(
        &mut self,
        f: CallFn,
        displacements: Vec<(usize, Val)>,
        signals: Vec<Val>,
        outputs: usize,
        rate: bool,
    ) -> Vec<(Val, Val)> {
        let outs: Vec<(Reg, Option<Reg>)> = (0..outputs)
            .map(|_| {
                let v = self.fresh();
                (v, rate.then(|| self.fresh()))
            })
            .collect();
        self.calls.push(Call {
            f,
            displacements: displacements
                .into_iter()
                .map(|(s, r)| (s as Reg, if rate { r } else { None }))
                .collect(),
            signals,
            time_rate: rate,
            outputs: outs.clone(),
        });
        self.instrs.push(Instr::Call((self.calls.len() - 1) as u32));
        outs.into_iter()
            .map(|(v, d)| (Some(Term::pos(v)), d.map(Term::pos)))
            .collect()
    }

    /// The finished program: the implicit rows (each unknown's form and
    /// sign, and its storage parameter), the state rates (form and sign) and
    /// every bond signal's form.
    pub(super) fn finish(
        mut self,
        rows: Vec<(Form, bool, Option<f64>)>,
        rates: Vec<(Form, bool)>,
        positions: &[bool],
        signals: Vec<Form>,
        hot: Vec<bool>,
        symmetric: bool,
    ) -> Program {
        debug_assert_eq!(rows.len(), self.n_unknowns);
        debug_assert_eq!(hot.len(), signals.len());
        let cut_rows = std::mem::take(&mut self.cut_rows);
        let rows: Vec<(Form, bool, Option<f64>)> = rows
            .into_iter()
            .chain(cut_rows.into_iter().map(|f| (f, false, None)))
            .collect();
        let mut implicit = Implicit {
            n: rows.len(),
            ..Implicit::default()
        };
        for (r, (form, negate, k)) in rows.iter().enumerate() {
            implicit.rhs.push((form.c0, *negate));
            for &(c, t) in &form.z {
                implicit
                    .entries
                    .push((r as u32, c, if *negate { t.negated() } else { t }));
            }
            let k = k.and_then(|k| self.constant(k)).map(|t| t.reg);
            implicit
                .scale
                .push(k.filter(|&r| self.konst[r as usize] != Some(1.0)));
        }
        let minus = self.constant(-1.0);
        let rates: Vec<Form> = rates
            .into_iter()
            .map(|(f, negate)| if negate { self.scale(&f, minus) } else { f })
            .collect();
        self.eliminate_dead_code(&rates, &signals, &implicit);
        let sparse = (self.cut_width.is_some() && implicit.n > 0).then(|| {
            let pattern: Vec<(u32, u32)> =
                implicit.entries.iter().map(|&(r, c, _)| (r, c)).collect();
            let konst: Vec<Option<f64>> = implicit
                .entries
                .iter()
                .map(|&(_, _, t)| self.value_of(Some(t)))
                .collect();
            Sparse::new(implicit.n, &pattern, &konst)
        });
        let symmetric = symmetric && sparse.is_none();
        if symmetric {
            implicit.triangle = Some(self.cheaper_triangle(&rates, &signals, &hot, &implicit));
        }
        let fused = self.fuse_products(&rates, &implicit);
        // What the position-like states' rates alone need (the second
        // evaluation of semi-implicit Euler).
        let pos_states: Vec<usize> = (0..rates.len()).filter(|&k| positions[k]).collect();
        let pos_roots: Vec<&Form> = pos_states.iter().map(|&k| &rates[k]).collect();
        let pos_solve = pos_roots.iter().any(|f| !f.z.is_empty());
        let keep = self.live_instructions(&pos_roots, pos_solve.then_some(&implicit), &fused);
        let pos_instrs = self.kept(&keep);
        // What an integrator's stage needs: the rates, the implicit system
        // and the hot signals (a signal may name a fused product).
        let hot_roots: Vec<&Form> = rates
            .iter()
            .chain(
                signals
                    .iter()
                    .zip(&hot)
                    .filter_map(|(f, &h)| h.then_some(f)),
            )
            .collect();
        let keep = self.live_instructions(&hot_roots, Some(&implicit), &fused);
        let hot_instrs = self.kept(&keep);
        let cones: Vec<(Vec<Instr>, bool)> = (0..self.n_inputs)
            .map(|i| self.cone(&hot_instrs, (self.n_states + i) as Reg, &implicit))
            .collect();
        let init = self.konst.iter().map(|k| k.unwrap_or(0.0)).collect();
        self.check_registers(&rates, &signals, &implicit);
        let build = if self.schedule {
            Code::schedule
        } else {
            Code::in_order
        };
        let code = build(&self, &self.instrs);
        let hot_code = build(&self, &hot_instrs);
        let pos_code = build(&self, &pos_instrs);
        let cones = cones
            .iter()
            .map(|(instrs, matrix)| Cone {
                code: build(&self, instrs),
                matrix: *matrix,
            })
            .collect();
        let most = |f: fn(&Call) -> usize| self.calls.iter().map(f).max().unwrap_or(0);
        let max_displacements = most(|c| c.displacements.len());
        let max_signals = most(|c| c.signals.len());
        let max_outputs = most(|c| c.outputs.len());
        Program {
            instrs: self.instrs,
            code,
            hot_code,
            hot,
            pos_code,
            pos_states,
            pos_solve,
            fused,
            calls: self.calls,
            times: self.times,
            laws: self.laws,
            init,
            n_states: self.n_states,
            n_inputs: self.n_inputs,
            t_reg: self.t_reg,
            z_regs: self.z_regs,
            n_unknowns: self.n_unknowns,
            implicit,
            sparse,
            rates,
            cones,
            signals,
            max_displacements,
            max_signals,
            max_outputs,
        }
    }
}

impl Lowering {
    /// Calls `f` with every register `ins` reads.
    fn inputs(&self, ins: &Instr, mut f: impl FnMut(Reg)) {
        match *ins {
            Instr::Add { a, b, .. } => {
                f(a.reg);
                f(b.reg);
            }
            Instr::Lin { start, len, .. } => self.pool[start as usize..(start + len) as usize]
                .iter()
                .for_each(|t| f(t.reg)),
            Instr::Dot { start, len, .. } => {
                for &(a, b, _) in &self.dots[start as usize..(start + len) as usize] {
                    f(a);
                    f(b);
                }
            }
            Instr::Mul { a, b, .. } | Instr::Div { a, b, .. } => {
                f(a);
                f(b);
            }
            Instr::SinCos { a, .. } => f(a),
            Instr::Time { .. } => {}
            Instr::Law { input, .. } => f(input.reg),
            Instr::Call(c) => self.calls[c as usize].inputs(f),
        }
    }

    /// Calls `f` with every register `ins` writes.
    fn outputs(&self, ins: &Instr, mut f: impl FnMut(Reg)) {
        match *ins {
            Instr::Lin { out, .. }
            | Instr::Dot { out, .. }
            | Instr::Add { out, .. }
            | Instr::Mul { out, .. }
            | Instr::Div { out, .. }
            | Instr::Time { out, .. } => f(out),
            Instr::SinCos { sin, cos, .. } => {
                f(sin);
                f(cos);
            }
            Instr::Law { out, slope, .. } => {
                f(out);
                slope.into_iter().for_each(f);
            }
            Instr::Call(c) => self.calls[c as usize].outputs(f),
        }
    }

    /// Every register the program names exists: the bound [`get`] and
    /// [`set`] rely on.
    fn check_registers(&self, rates: &[Form], signals: &[Form], implicit: &Implicit) {
        let n = self.konst.len() as Reg;
        let ok = |r: Reg| assert!(r < n, "register {r} of {n}");
        for f in rates.iter().chain(signals) {
            f.registers(ok);
            f.z.iter().for_each(|&(j, _)| ok(self.z_regs[j as usize]));
        }
        implicit.registers(ok);
        self.pool.iter().for_each(|t| ok(t.reg));
        for ins in &self.instrs {
            match *ins {
                Instr::Lin { start, len, .. } => {
                    assert!(len > 0 && (start + len) as usize <= self.pool.len())
                }
                Instr::Dot { start, len, .. } => {
                    assert!(len > 0 && (start + len) as usize <= self.dots.len())
                }
                _ => {}
            }
            self.inputs(ins, ok);
            self.outputs(ins, ok);
        }
        ok(self.t_reg);
    }

    /// Fuses each product read only by one sum into that sum (a `Dot`):
    /// one dispatch instead of several, the same operations in the same
    /// order, so the same bits.
    ///
    /// Bond signals are read on demand, rarely: a signal whose register was
    /// fused away is read as the product itself (see [`Program::signal`]),
    /// so only the state rates and the implicit system count as readers.
    /// Returns the operands of each fused product.
    fn fuse_products(&mut self, rates: &[Form], implicit: &Implicit) -> Vec<Option<(Reg, Reg)>> {
        let one = self.constant(1.0).expect("one is not zero").reg;
        let n = self.konst.len();
        let mut uses = vec![0u32; n];
        let mut bump = |r: Reg| uses[r as usize] += 1;
        rates.iter().for_each(|f| f.registers(&mut bump));
        implicit.registers(&mut bump);
        let mut product: Vec<Option<(Reg, Reg)>> = vec![None; n];
        for ins in &self.instrs {
            self.inputs(ins, &mut bump);
            if let Instr::Mul { out, a, b } = *ins {
                product[out as usize] = Some((a, b));
            }
        }
        let mut fused = vec![false; n];
        let mut instrs = std::mem::take(&mut self.instrs);
        for ins in instrs.iter_mut() {
            let (out, terms): (Reg, Vec<Term>) = match *ins {
                Instr::Add { out, a, b } => (out, vec![a, b]),
                Instr::Lin { out, start, len } => (
                    out,
                    self.pool[start as usize..(start + len) as usize].to_vec(),
                ),
                _ => continue,
            };
            let single = |t: &Term| uses[t.reg as usize] == 1 && product[t.reg as usize].is_some();
            if !terms.iter().any(single) {
                continue;
            }
            let start = self.dots.len() as u32;
            for t in &terms {
                match product[t.reg as usize].filter(|_| single(t)) {
                    Some((a, b)) => {
                        fused[t.reg as usize] = true;
                        self.dots.push((a, b, t.neg));
                    }
                    None => self.dots.push((t.reg, one, t.neg)),
                }
            }
            *ins = Instr::Dot {
                out,
                start,
                len: terms.len() as u32,
            };
        }
        instrs.retain(|i| !matches!(*i, Instr::Mul { out, .. } if fused[out as usize]));
        self.instrs = instrs;
        (0..n).map(|r| product[r].filter(|_| fused[r])).collect()
    }

    /// Drops every instruction whose outputs nothing reads: the state rates,
    /// the bond signals and the implicit system are what is read. (A traced
    /// group computes all its outputs; the graph may use only some.)
    fn eliminate_dead_code(&mut self, rates: &[Form], signals: &[Form], implicit: &Implicit) {
        let roots: Vec<&Form> = rates.iter().chain(signals).collect();
        let keep = self.live_instructions(&roots, Some(implicit), &[]);
        let mut k = 0;
        self.instrs.retain(|_| {
            k += 1;
            keep[k - 1]
        });
    }

    /// Of the two triangles of a symmetric implicit system, the one whose
    /// coefficients cost fewer operations in a stage (rates, hot signals
    /// and the system): its entries, the diagonal included.
    fn cheaper_triangle(
        &self,
        rates: &[Form],
        signals: &[Form],
        hot: &[bool],
        implicit: &Implicit,
    ) -> Vec<(u32, u32, Term)> {
        let roots: Vec<&Form> = rates
            .iter()
            .chain(signals.iter().zip(hot).filter_map(|(f, &h)| h.then_some(f)))
            .collect();
        let pick = |lower: bool| -> Vec<(u32, u32, Term)> {
            let e = implicit.entries.iter();
            e.filter(|&&(r, c, _)| if lower { r >= c } else { r <= c })
                .copied()
                .collect()
        };
        let cost = |entries: Vec<(u32, u32, Term)>| {
            let sys = Implicit {
                triangle: Some(entries),
                ..implicit.clone()
            };
            let keep = self.live_instructions(&roots, Some(&sys), &[]);
            (flops(&self.kept(&keep)), sys.triangle.expect("set above"))
        };
        let (lower, upper) = (cost(pick(true)), cost(pick(false)));
        if upper.0 < lower.0 { upper.1 } else { lower.1 }
    }

    /// The instructions of `instrs` (in an order where each follows what it
    /// reads) that read register `input`, directly or not, and whether the
    /// implicit matrix (an entry or a column scale) reads any register
    /// they write. `O(instructions + registers)`.
    fn cone(&self, instrs: &[Instr], input: Reg, implicit: &Implicit) -> (Vec<Instr>, bool) {
        let mut dirty = vec![false; self.konst.len()];
        dirty[input as usize] = true;
        let mut cone = Vec::new();
        for ins in instrs {
            let mut reads = false;
            self.inputs(ins, |r| reads |= dirty[r as usize]);
            if reads {
                self.outputs(ins, |r| dirty[r as usize] = true);
                cone.push(*ins);
            }
        }
        let matrix = implicit
            .entries
            .iter()
            .any(|&(_, _, t)| dirty[t.reg as usize])
            || implicit.scale.iter().flatten().any(|&r| dirty[r as usize]);
        (cone, matrix)
    }

    /// The instructions `keep` marks, in order.
    fn kept(&self, keep: &[bool]) -> Vec<Instr> {
        self.instrs
            .iter()
            .zip(keep)
            .filter_map(|(i, &k)| k.then_some(*i))
            .collect()
    }

    /// Which instructions the forms `roots` (and the implicit system, when
    /// given) read, directly or not. A root naming a product fused away
    /// (`fused`, empty before fusion) reads that product's operands.
    fn live_instructions(
        &self,
        roots: &[&Form],
        implicit: Option<&Implicit>,
        fused: &[Option<(Reg, Reg)>],
    ) -> Vec<bool> {
        let mut live = vec![false; self.konst.len()];
        let mut mark = |r: Reg| {
            live[r as usize] = true;
            if let Some(&Some((a, b))) = fused.get(r as usize) {
                live[a as usize] = true;
                live[b as usize] = true;
            }
        };
        roots.iter().for_each(|f| f.registers(&mut mark));
        if let Some(implicit) = implicit {
            implicit.registers(&mut mark);
        }
        let mut keep = vec![false; self.instrs.len()];
        for (k, ins) in self.instrs.iter().enumerate().rev() {
            let mut used = false;
            self.outputs(ins, |r| used |= live[r as usize]);
            if used {
                keep[k] = true;
                self.inputs(ins, |r| live[r as usize] = true);
            }
        }
        keep
    }
}

/// Additions and multiplications `instrs` do.
fn flops(instrs: &[Instr]) -> usize {
    instrs
        .iter()
        .map(|i| match *i {
            Instr::Add { .. } | Instr::Mul { .. } | Instr::Div { .. } => 1,
            Instr::Lin { len, .. } => len as usize - 1,
            Instr::Dot { len, .. } => 2 * len as usize - 1,
            Instr::SinCos { .. } | Instr::Time { .. } | Instr::Law { .. } | Instr::Call(_) => 0,
        })
        .sum()
}

/// The implicit system is singular.
#[derive(Debug, Clone, Copy)]
pub(super) struct Singular;

/// Everything a program's run writes, allocated once.
#[derive(Clone)]
pub(super) struct Registers {
    pub(super) r: Vec<f64>,
    duals: Vec<Dual>,
    outs: Vec<Dual>,
    args: Vec<f64>,
    s: Vec<f64>,
    b: Vec<f64>,
    y: Vec<f64>,
    /// The unknowns of the run an input response started from, to put
    /// back.
    z: Vec<f64>,
    /// The sparse elimination's values, when the program has one.
    sparse: SparseWork,
    pub(super) factorization: Factorization,
    /// What the last run computed, so which bond signals are current.
    current: Part,
    /// Whether the file holds every register the last run wrote: not after
    /// a lane's run in a [`Batch`], which copies only what the solution,
    /// the rates and the bond signals read.
    complete: bool,
}

/// What a run computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Part {
    /// The state rates and every bond signal.
    All,
    /// An integrator's stage: the state rates and the hot signals (each
    /// source's and resistor's effort and flow) only.
    Stage,
    /// The position-like states' rates only, no bond signal (semi-implicit
    /// Euler's second stage).
    Positions,
}

impl Program {
    /// Fresh registers: constants set, everything else zero.
    pub(super) fn registers(&self) -> Registers {
        let n = self.implicit.n;
        Registers {
            r: self.init.clone(),
            duals: vec![Dual::default(); self.max_displacements],
            outs: vec![Dual::default(); self.max_outputs],
            args: vec![0.0; self.max_signals],
            // The sparse form's dense fallback allocates on first use.
            s: if self.sparse.is_some() {
                Vec::new()
            } else {
                vec![0.0; n * n]
            },
            b: vec![0.0; n],
            y: vec![0.0; n],
            z: vec![0.0; self.z_regs.len()],
            sparse: self.sparse.as_ref().map(Sparse::work).unwrap_or_default(),
            factorization: Factorization::None,
            current: Part::All,
            complete: true,
        }
    }

    /// Counted operations of assembling and solving the implicit system.
    fn solve_flops(&self) -> usize {
        let n = self.implicit.n;
        let assembled = self.implicit.solved_entries().len();
        match &self.sparse {
            Some(sp) => assembled + sp.slots() + sp.flops(),
            None if n == 0 => 0,
            None => assembled + n * n + n * n * n / 3 + 2 * n * n,
        }
    }

    /// What an integrator's stage costs, counted: its instructions and the
    /// implicit system's solution. The measure by which the compiler keeps
    /// the dense or the sparse form.
    pub(super) fn stage_cost(&self) -> usize {
        self.hot_code.flops() + self.solve_flops()
    }

    /// Every scheduled code: the full evaluation's, the stage's, the
    /// positions' and each input's cone.
    fn codes(&self) -> impl Iterator<Item = &Code> {
        [&self.code, &self.hot_code, &self.pos_code]
            .into_iter()
            .chain(self.cones.iter().map(|c| &c.code))
    }

    /// Sets how every code runs.
    pub(super) fn set_execution(&mut self, execution: Execution) {
        for code in [&mut self.code, &mut self.hot_code, &mut self.pos_code]
            .into_iter()
            .chain(self.cones.iter_mut().map(|c| &mut c.code))
        {
            code.set_execution(execution);
        }
    }

    /// Bytes of native code made so far, over every code, and the first
    /// reason a code has none where its making failed.
    pub(super) fn native(&self) -> (usize, Option<String>) {
        let bytes = self.codes().map(Code::native_bytes).sum();
        let failure = self
            .codes()
            .find_map(Code::native_failure)
            .map(str::to_owned);
        (bytes, failure)
    }

    /// Counts of what the program does per evaluation.
    pub(super) fn stats(&self) -> ProgramStats {
        let mut s = ProgramStats {
            registers: self.init.len(),
            sums: 0,
            products: 0,
            trig: 0,
            calls: 0,
            implicit_entries: self.implicit.entries.len(),
            flops: self.code.flops(),
            runs: self.code.n_runs(),
            stage_flops: self.hot_code.flops(),
            symmetric: self.implicit.triangle.is_some(),
            unknowns: self.implicit.n,
            cuts: self.implicit.n - self.n_unknowns,
            solve_flops: self.solve_flops(),
            sparse: self.sparse.is_some(),
        };
        for i in &self.instrs {
            match i {
                Instr::Lin { .. } | Instr::Add { .. } | Instr::Dot { .. } => s.sums += 1,
                Instr::Mul { .. } | Instr::Div { .. } => s.products += 1,
                Instr::SinCos { .. } => s.trig += 1,
                Instr::Time { .. } | Instr::Law { .. } | Instr::Call(_) => s.calls += 1,
            }
        }
        s
    }

    /// Evaluates `part`: loads `t, x, u`, runs its instructions, solves
    /// the implicit system when it needs it and writes the state rates
    /// (for [`Part::Positions`], only the position-like states' rates; the
    /// other entries of `dx` are left as they are).
    pub(super) fn run(
        &self,
        part: Part,
        ws: &mut Registers,
        t: f64,
        x: &[f64],
        u: &[f64],
        dx: &mut [f64],
    ) -> Result<(), Singular> {
        self.load(ws, t, x, u);
        self.exec(self.code_of(part), ws, t);
        self.finish(part, ws, dx)
    }

    /// Calls `f` with every register what follows `part`'s instructions
    /// may read: the implicit system's (every entry, for the diagnostic
    /// matrix), the rates' and the bond signals `part` computes, with the
    /// operands of products fused into sums.
    fn live_out(&self, part: Part, mut f: impl FnMut(Reg)) {
        let imp = &self.implicit;
        imp.registers(&mut f);
        let mut terms = |t: Term| {
            f(t.reg);
            if let Some((a, b)) = self.fused[t.reg as usize] {
                f(a);
                f(b);
            }
        };
        imp.entries.iter().for_each(|&(_, _, t)| terms(t));
        let forms = self
            .signals
            .iter()
            .enumerate()
            .filter(|&(s, _)| match part {
                Part::All => true,
                Part::Stage => self.hot[s],
                Part::Positions => false,
            });
        for f in self.rates.iter().chain(forms.map(|(_, f)| f)) {
            f.c0.iter().for_each(|&t| terms(t));
            f.z.iter().for_each(|&(_, t)| terms(t));
        }
    }

    /// The scheduled instructions `part` runs.
    fn code_of(&self, part: Part) -> &Code {
        match part {
            Part::All => &self.code,
            Part::Stage => &self.hot_code,
            Part::Positions => &self.pos_code,
        }
    }

    /// What a run of `part` does once its instructions have run on
    /// `ws.r`: solves the implicit system when it needs it and writes the
    /// state rates.
    fn finish(&self, part: Part, ws: &mut Registers, dx: &mut [f64]) -> Result<(), Singular> {
        ws.current = part;
        if part == Part::Positions {
            if self.pos_solve {
                self.solve(ws)?;
            }
            for &k in &self.pos_states {
                dx[k] = self.read_form(&ws.r, &self.rates[k]);
            }
        } else {
            self.solve(ws)?;
            for (d, f) in dx.iter_mut().zip(&self.rates) {
                *d = self.read_form(&ws.r, f);
            }
        }
        Ok(())
    }

    fn load(&self, ws: &mut Registers, t: f64, x: &[f64], u: &[f64]) {
        ws.complete = true;
        let r = &mut ws.r;
        // The invariant `get` and `set` rely on.
        assert_eq!(r.len(), self.init.len(), "registers of another program");
        r[..self.n_states].copy_from_slice(x);
        r[self.n_states..self.n_states + self.n_inputs].copy_from_slice(u);
        r[self.t_reg as usize] = t;
    }

    fn exec(&self, code: &Code, ws: &mut Registers, t: f64) {
        let Registers {
            r,
            duals,
            outs,
            args,
            ..
        } = ws;
        code.exec(r, |r, ins| self.other(ins, r, duals, outs, args, t));
    }

    /// A call, law, time function or sine-cosine pair.
    fn other(
        &self,
        ins: &Instr,
        r: &mut [f64],
        duals: &mut [Dual],
        outs: &mut [Dual],
        args: &mut [f64],
        t: f64,
    ) {
        match *ins {
            Instr::SinCos { sin, cos, a } => {
                let x = r[a as usize];
                r[sin as usize] = x.sin();
                r[cos as usize] = x.cos();
            }
            Instr::Time { out, f } => r[out as usize] = (self.times[f as usize])(t),
            Instr::Law {
                out,
                slope,
                input,
                law,
                inverse,
            } => {
                let law = &self.laws[law as usize];
                let xin = input.read(r);
                let (v, k) = if inverse {
                    let y = law.inverse(xin).unwrap_or(f64::NAN);
                    (y, 1.0 / law.derivative(y))
                } else {
                    (law.value(xin), law.derivative(xin))
                };
                r[out as usize] = v;
                if let Some(s) = slope {
                    r[s as usize] = k;
                }
            }
            Instr::Call(c) => {
                let c = &self.calls[c as usize];
                for (d, &(s, rate)) in duals.iter_mut().zip(&c.displacements) {
                    *d = Dual::new(r[s as usize], rate.map_or(0.0, |t| t.read(r)));
                }
                let time = Dual::new(t, if c.time_rate { 1.0 } else { 0.0 });
                let nd = c.displacements.len();
                let no = c.outputs.len();
                match &c.f {
                    CallFn::Group(f) => f(&duals[..nd], time, &mut outs[..no]),
                    CallFn::Modulus(f) => {
                        for (a, s) in args.iter_mut().zip(&c.signals) {
                            *a = s.map_or(0.0, |t| t.read(r));
                        }
                        outs[0] = f(&ModulusInput {
                            displacements: &duals[..nd],
                            signals: &args[..c.signals.len()],
                            time,
                        });
                    }
                }
                for (o, &(v, d)) in outs.iter().zip(&c.outputs) {
                    r[v as usize] = o.v;
                    if let Some(d) = d {
                        r[d as usize] = o.d;
                    }
                }
            }
            Instr::Add { .. }
            | Instr::Lin { .. }
            | Instr::Dot { .. }
            | Instr::Mul { .. }
            | Instr::Div { .. } => unreachable!("arithmetic runs in its own kind"),
        }
    }

    /// A bond signal after a run. A register whose product was fused into
    /// a sum is computed again from its operands (the same product, the
    /// same bits).
    pub(super) fn signal(&self, ws: &Registers, s: usize) -> f64 {
        assert!(
            match ws.current {
                Part::All => true,
                Part::Stage => self.hot[s],
                Part::Positions => false,
            },
            "bond signal {s} read after an evaluation that does not compute it"
        );
        let r = &ws.r;
        self.eval_form(r, &self.signals[s], |t| self.term(r, t))
    }

    #[inline]
    fn read_form(&self, r: &[f64], f: &Form) -> f64 {
        self.eval_form(r, f, |t| t.read(r))
    }

    /// `c0 + sum c_j z_j`, each term read by `term`, in the order of the form.
    #[inline(always)]
    fn eval_form(&self, r: &[f64], f: &Form, term: impl Fn(Term) -> f64) -> f64 {
        let c0 = f.c0.map_or(0.0, &term);
        let Some((&(j, c), rest)) = f.z.split_first() else {
            return c0;
        };
        let z = |j: u32| get(r, self.z_regs[j as usize]);
        let mut acc = term(c) * z(j);
        for &(j, c) in rest {
            acc += term(c) * z(j);
        }
        c0 + acc
    }

    /// The implicit system's matrix `S` of the last run, row-major `n x n`.
    /// Every entry assembled, both triangles even where one is solved (a
    /// product fused away is computed from its operands): after a full
    /// evaluation, so a test can see the symmetry the solution relies on.
    pub(super) fn implicit_matrix(&self, ws: &Registers) -> (usize, Vec<f64>) {
        let n = self.implicit.n;
        let mut s = vec![0.0; n * n];
        let mut b = vec![0.0; n];
        self.implicit
            .fill(&self.implicit.entries, &mut s, &mut b, &ws.r, |t| {
                self.term(&ws.r, t)
            });
        (n, s)
    }

    /// A register read with its sign; a product fused into a sum is
    /// computed again from its operands (the same product, the same bits).
    #[inline]
    fn term(&self, r: &[f64], t: Term) -> f64 {
        let v = match self.fused[t.reg as usize] {
            Some((a, b)) => get(r, a) * get(r, b),
            None => get(r, t.reg),
        };
        if t.neg { -v } else { v }
    }

    /// Assembles the system to solve; a triangle is mirrored.
    fn assemble(&self, ws: &mut Registers) {
        let r = &ws.r;
        let imp = &self.implicit;
        imp.fill(imp.solved_entries(), &mut ws.s, &mut ws.b, r, |t| t.read(r));
        if let Some(triangle) = &imp.triangle {
            let n = imp.n;
            for &(row, col, _) in triangle {
                let (row, col) = (row as usize, col as usize);
                ws.s[col * n + row] = ws.s[row * n + col];
            }
        }
    }

    fn solve(&self, ws: &mut Registers) -> Result<(), Singular> {
        let n = self.implicit.n;
        if n == 0 {
            ws.factorization = Factorization::None;
            return Ok(());
        }
        if let Some(sp) = &self.sparse {
            let r = &ws.r;
            let imp = &self.implicit;
            for (b, &(c0, negate)) in ws.y.iter_mut().zip(&imp.rhs) {
                let v = c0.map_or(0.0, |t| t.read(r));
                *b = if negate { -v } else { v };
            }
            if sp.solve(&mut ws.sparse, |k| imp.entries[k].2.read(r), &mut ws.y) {
                ws.factorization = Factorization::Sparse;
                for (j, &z) in ws.y.iter().enumerate() {
                    set(&mut ws.r, self.z_regs[j], z);
                }
                return Ok(());
            }
            // A pivot too small for the static order at this point: the
            // same system, dense, as below.
            ws.s.resize(n * n, 0.0);
        }
        self.assemble(ws);
        let check = self.implicit.triangle.is_none();
        if cholesky(&mut ws.s, n, &ws.b, &mut ws.y, check) {
            ws.factorization = Factorization::Cholesky;
        } else {
            // Cholesky overwrote the matrix: assemble it again.
            self.assemble(ws);
            if !lu_solve(&mut ws.s, n, &mut ws.b, &mut ws.y) {
                return Err(Singular);
            }
            ws.factorization = Factorization::Lu;
        }
        if self.sparse.is_some() {
            ws.factorization = Factorization::SparseFallback;
        }
        self.set_dense_unknowns(ws);
        Ok(())
    }

    /// The unknowns from the dense solution `ws.y` (columns scaled back).
    fn set_dense_unknowns(&self, ws: &mut Registers) {
        for (j, y) in ws.y.iter().enumerate() {
            let z = match self.implicit.scale[j] {
                Some(k) => ws.r[k as usize] * y,
                None => *y,
            };
            set(&mut ws.r, self.z_regs[j], z);
        }
    }

    /// The rates' response to input `input` raised by one from the run
    /// last made in `ws` (a stage or a full evaluation at time `t`, its
    /// rates `base`), into `out`: `rates(u + e_input) - rates(u)`, bit for
    /// bit what two evaluations give, at the cost of the input's forward
    /// cone (run twice, up and back) and a substitution with the factors
    /// that run left. `ws` is left as that run left it. False,
    /// with nothing changed, where the factors cannot be reused: the input
    /// reaches the implicit matrix, or the run was solved by LU (its
    /// pivots are not kept) or not solved at all (a positions-only run).
    pub(super) fn input_response(
        &self,
        ws: &mut Registers,
        t: f64,
        input: usize,
        base: &[f64],
        out: &mut [f64],
    ) -> bool {
        let cone = &self.cones[input];
        let reusable = match ws.factorization {
            Factorization::None => self.implicit.n == 0,
            Factorization::Cholesky => self.sparse.is_none(),
            Factorization::Sparse => true,
            Factorization::Lu | Factorization::SparseFallback => false,
        };
        if cone.matrix || !reusable || ws.current == Part::Positions || !ws.complete {
            return false;
        }
        let reg = self.n_states + input;
        let u = ws.r[reg];
        for (z, &r) in ws.z.iter_mut().zip(&self.z_regs) {
            *z = get(&ws.r, r);
        }
        ws.r[reg] = u + 1.0;
        self.exec(&cone.code, ws, t);
        self.resolve(ws);
        for ((o, f), b) in out.iter_mut().zip(&self.rates).zip(base) {
            *o = self.read_form(&ws.r, f) - b;
        }
        // Back: the cone again at the old input gives its registers'
        // old bits, and the unknowns are put back as they were.
        ws.r[reg] = u;
        self.exec(&cone.code, ws, t);
        for (&z, &r) in ws.z.iter().zip(&self.z_regs) {
            set(&mut ws.r, r, z);
        }
        true
    }

    /// The unknowns for the right-hand side the registers hold now, with
    /// the factors of the last solve (which [`Program::input_response`]
    /// checked can be reused): the operations of [`Program::solve`] on
    /// the right-hand side, without factoring.
    fn resolve(&self, ws: &mut Registers) {
        let imp = &self.implicit;
        if imp.n == 0 {
            return;
        }
        let r = &ws.r;
        let rhs = if self.sparse.is_some() {
            &mut ws.y
        } else {
            &mut ws.b
        };
        for (b, &(c0, negate)) in rhs.iter_mut().zip(&imp.rhs) {
            let v = c0.map_or(0.0, |t| t.read(r));
            *b = if negate { -v } else { v };
        }
        if let Some(sp) = &self.sparse {
            sp.resolve(&ws.sparse, &mut ws.y);
            for (j, &z) in ws.y.iter().enumerate() {
                set(&mut ws.r, self.z_regs[j], z);
            }
        } else {
            cholesky_substitute(&ws.s, imp.n, &ws.b, &mut ws.y);
            self.set_dense_unknowns(ws);
        }
    }
}

/// Relative asymmetry up to which a matrix counts as symmetric: what
/// assembling the two triangles along different paths can leave in round-off.
const SYMMETRY_TOL: f64 = 64.0 * f64::EPSILON;

/// Solves `s y = b` by Cholesky when `s` is symmetric (to round-off, when
/// `check`; exactly, by construction, otherwise) and positive definite;
/// returns false, leaving `s` overwritten, otherwise.
fn cholesky(s: &mut [f64], n: usize, b: &[f64], y: &mut [f64], check: bool) -> bool {
    for i in 0..n {
        let sii = s[i * n + i];
        if sii.is_nan() || sii <= 0.0 {
            return false;
        }
        if !check {
            continue;
        }
        for j in 0..i {
            let (a, c) = (s[i * n + j], s[j * n + i]);
            // |a - c| > tol sqrt(s_ii s_jj), squared: no square root per
            // entry (both sides are non-negative; s_jj > 0 was checked).
            let d = a - c;
            if d * d > SYMMETRY_TOL * SYMMETRY_TOL * (sii * s[j * n + j]) {
                return false;
            }
            s[i * n + j] = 0.5 * (a + c);
        }
    }
    // Lower factor in place: s = L L^T.
    for j in 0..n {
        let mut d = s[j * n + j];
        for k in 0..j {
            d -= s[j * n + k] * s[j * n + k];
        }
        if d.is_nan() || d <= 1e-14 * s[j * n + j] {
            return false;
        }
        let l = d.sqrt();
        s[j * n + j] = l;
        for i in j + 1..n {
            let mut v = s[i * n + j];
            for k in 0..j {
                v -= s[i * n + k] * s[j * n + k];
            }
            s[i * n + j] = v / l;
        }
    }
    cholesky_substitute(s, n, b, y);
    true
}

/// `y = (L L^T)^-1 b` for the factor [`cholesky`] left in the lower
/// triangle of `s`.
fn cholesky_substitute(s: &[f64], n: usize, b: &[f64], y: &mut [f64]) {
    for i in 0..n {
        let mut v = b[i];
        for k in 0..i {
            v -= s[i * n + k] * y[k];
        }
        y[i] = v / s[i * n + i];
    }
    for i in (0..n).rev() {
        let mut v = y[i];
        for k in i + 1..n {
            v -= s[k * n + i] * y[k];
        }
        y[i] = v / s[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_and_lu_agree_on_a_mass_matrix() {
        let m = [4.0, 1.0, 0.5, 1.0, 3.0, 0.25, 0.5, 0.25, 2.0];
        let b = [1.0, -2.0, 0.5];
        let (mut s, mut y1) = (m, [0.0; 3]);
        assert!(cholesky(&mut s, 3, &b, &mut y1, true));
        let (mut a, mut bb, mut y2) = (m, b, [0.0; 3]);
        assert!(lu_solve(&mut a, 3, &mut bb, &mut y2), "regular");
        for i in 0..3 {
            let resid: f64 = (0..3).map(|k| m[i * 3 + k] * y1[k]).sum::<f64>() - b[i];
            assert!(resid.abs() < 1e-15, "residual {resid}");
            assert!((y1[i] - y2[i]).abs() < 1e-15);
        }
    }

    #[test]
    fn cholesky_refuses_asymmetric_and_indefinite_matrices() {
        let b = [1.0, 1.0];
        let mut y = [0.0; 2];
        let mut asym = [2.0, 1.0, 0.0, 2.0];
        assert!(!cholesky(&mut asym, 2, &b, &mut y, true));
        let mut indef = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky(&mut indef, 2, &b, &mut y, true));
        let mut indef = [1.0, 2.0, 2.0, 1.0];
        assert!(
            !cholesky(&mut indef, 2, &b, &mut y, false),
            "unchecked symmetry"
        );
        let mut sing = [1.0, 1.0, 1.0, 1.0];
        let mut bb = b;
        assert!(!lu_solve(&mut sing, 2, &mut bb, &mut y));
    }

    #[test]
    fn folding_keeps_the_run_time_arithmetic() {
        let mut l = Lowering::new(1, 0, 0);
        let a = l.constant(0.1);
        let b = l.constant(0.2);
        let c = l.constant(0.3);
        let s = l.sum(&[a, b, c]);
        assert_eq!(l.value_of(s), Some(0.1 + 0.2 + 0.3));
        let p = l.mul(a, neg(b));
        assert_eq!(l.value_of(p), Some(-(0.1 * 0.2)));
        // Products with +-1 and 0 are aliases, not instructions.
        let x = l.state(0);
        let one = l.constant(1.0);
        assert_eq!(l.mul(x, neg(one)), neg(x));
        assert_eq!(l.mul(x, None), None);
        assert!(l.instrs.is_empty());
        // A repeated product is one register.
        let p1 = l.mul(x, a);
        let p2 = l.mul(a, x);
        assert_eq!(p1, p2);
        assert_eq!(l.instrs.len(), 1);
    }
}

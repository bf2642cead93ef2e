//! The executable form of an instruction list: the same instructions,
//! reordered into runs of one kind and stored in one typed array per kind.
//!
//! An interpreter that dispatches on every instruction pays a jump per few
//! flops, and a sum's terms wait on each other. Any order in which every
//! instruction comes after the instructions it reads is as good as the
//! lowering's, so [`Code::schedule`] picks one that puts instructions of the
//! same kind side by side: each step takes every ready instruction of the
//! kind with the most ready ones. A run then loops over independent
//! instructions of one shape (a product, a sum of two products, ...), with
//! no dispatch inside and nothing for the processor to wait on between
//! iterations.
//!
//! Each instruction computes the same operations in the same order as
//! before (a sign is applied by flipping the sign bit, which is what
//! negation does), so the reordering moves no bit.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};

use super::native::{self, Native, NoNative};
use super::{Instr, Lowering, Reg, Term};

/// A register read with a sign, packed: the top bit is the sign.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Signed(u32);

impl Signed {
    fn new(reg: Reg, neg: bool) -> Signed {
        assert!(reg < SIGN, "register {reg} beyond the packed range");
        Signed(reg | if neg { SIGN } else { 0 })
    }
    fn term(t: Term) -> Signed {
        Signed::new(t.reg, t.neg)
    }
    #[inline(always)]
    fn reg(self) -> Reg {
        self.0 & !SIGN
    }
    /// The sign as a mask for the bits of an f64.
    #[inline(always)]
    fn mask(self) -> u64 {
        u64::from(self.0 >> 31) << 63
    }
}

const SIGN: u32 = 1 << 31;

/// `v` with its sign bit flipped where `mask` has it: `-v` or `v`.
#[inline(always)]
fn flip(v: f64, mask: u64) -> f64 {
    f64::from_bits(v.to_bits() ^ mask)
}

/// One term of a sum of products: `+-a*b` (the sign on `b`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Prod {
    a: Reg,
    b: Signed,
}

impl Prod {
    /// `+-a*b` (the sign by flipping the sign bit).
    #[inline(always)]
    fn eval<M: Machine>(self, m: &mut M) -> M::V {
        let (a, b) = (m.get(self.a), m.get(self.b.reg()));
        let v = m.mul(a, b);
        m.sign(v, self.b)
    }
}

impl Signed {
    /// The register's value with the sign applied.
    #[inline(always)]
    fn read<M: Machine>(self, m: &mut M) -> M::V {
        let v = m.get(self.reg());
        m.sign(v, self)
    }

    /// Whether the read negates.
    pub(super) fn neg(self) -> bool {
        self.0 & SIGN != 0
    }
}

/// What a code's arithmetic runs on: values of registers, and the four
/// operations. The interpreter's machine computes ([`Lanes`]: `K` register
/// files side by side); the native one emits instructions
/// (`super::native`). Either way [`Code::arith`] is the one definition of
/// which operations an instruction does and in which order.
pub(super) trait Machine {
    /// A register's value.
    type V: Copy;
    fn get(&mut self, r: Reg) -> Self::V;
    fn set(&mut self, r: Reg, v: Self::V);
    fn mul(&mut self, a: Self::V, b: Self::V) -> Self::V;
    fn div(&mut self, a: Self::V, b: Self::V) -> Self::V;
    fn add(&mut self, a: Self::V, b: Self::V) -> Self::V;
    /// `-v` where `s` negates (the sign bit flipped), `v` otherwise.
    fn sign(&mut self, v: Self::V, s: Signed) -> Self::V;
}

/// `K` lane-interleaved register files, computed on.
pub(super) struct Lanes<'a, const K: usize>(pub(super) &'a mut [f64]);

impl<const K: usize> Machine for Lanes<'_, K> {
    type V = [f64; K];
    #[inline(always)]
    fn get(&mut self, r: Reg) -> [f64; K] {
        lanes::<K>(self.0, r)
    }
    #[inline(always)]
    fn set(&mut self, r: Reg, v: [f64; K]) {
        set_lanes::<K>(self.0, r, v)
    }
    #[inline(always)]
    fn mul(&mut self, a: [f64; K], b: [f64; K]) -> [f64; K] {
        std::array::from_fn(|l| a[l] * b[l])
    }
    #[inline(always)]
    fn div(&mut self, a: [f64; K], b: [f64; K]) -> [f64; K] {
        std::array::from_fn(|l| a[l] / b[l])
    }
    #[inline(always)]
    fn add(&mut self, a: [f64; K], b: [f64; K]) -> [f64; K] {
        std::array::from_fn(|l| a[l] + b[l])
    }
    #[inline(always)]
    fn sign(&mut self, v: [f64; K], s: Signed) -> [f64; K] {
        let m = s.mask();
        std::array::from_fn(|l| flip(v[l], m))
    }
}

/// Register `i` in each of `K` lanes of a lane-interleaved file (lane `l`
/// of register `i` at `i * K + l`). Every register a code or form names is
/// below the file's register count: [`super::Batch`] makes the file for
/// its programs and checks its length before it runs a code on it.
#[inline(always)]
pub(super) fn lanes<const K: usize>(r: &[f64], i: Reg) -> [f64; K] {
    let at = i as usize * K;
    debug_assert!(at + K <= r.len());
    // SAFETY: `at + K <= r.len()`, the invariant above; `[f64; K]` has the
    // alignment of `f64`.
    unsafe { *(r.as_ptr().add(at) as *const [f64; K]) }
}

/// Writes register `i` in each of `K` lanes (same invariant as [`lanes`]).
#[inline(always)]
pub(super) fn set_lanes<const K: usize>(r: &mut [f64], i: Reg, v: [f64; K]) {
    let at = i as usize * K;
    debug_assert!(at + K <= r.len());
    // SAFETY: as in `lanes`.
    unsafe { *(r.as_mut_ptr().add(at) as *mut [f64; K]) = v }
}

/// Entries of a run emitted at once into a native function (which closes
/// after [`native::MAX_FUNCTION`] instructions, so at most this many
/// entries' more).
const CHUNK: u32 = 64;

/// The shape of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Mul,
    Dot2,
    Dot3,
    Dot4,
    Add,
    DotN,
    Lin,
    Div,
    /// Calls, laws, time functions, sine-cosine pairs: executed one by one.
    Other,
}

const KINDS: usize = 9;

impl Kind {
    fn of(ins: &Instr) -> Kind {
        match *ins {
            Instr::Mul { .. } => Kind::Mul,
            Instr::Dot { len: 2, .. } => Kind::Dot2,
            Instr::Dot { len: 3, .. } => Kind::Dot3,
            Instr::Dot { len: 4, .. } => Kind::Dot4,
            Instr::Dot { .. } => Kind::DotN,
            Instr::Add { .. } => Kind::Add,
            Instr::Lin { .. } => Kind::Lin,
            Instr::Div { .. } => Kind::Div,
            Instr::SinCos { .. } | Instr::Time { .. } | Instr::Law { .. } | Instr::Call(_) => {
                Kind::Other
            }
        }
    }
}

/// A run: entries `start..end` of its kind's array.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Run {
    kind: Kind,
    start: u32,
    end: u32,
}

/// An instruction list as runs over typed arrays. Two codes are equal
/// when they run the same instructions on the same registers in the same
/// order: what lets one code run several programs' register files side
/// by side ([`Code::exec_lanes`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Code {
    runs: Vec<Run>,
    muls: Vec<(Reg, Reg, Reg)>,
    divs: Vec<(Reg, Reg, Reg)>,
    adds: Vec<(Reg, Signed, Signed)>,
    dot2: Vec<(Reg, [Prod; 2])>,
    dot3: Vec<(Reg, [Prod; 3])>,
    dot4: Vec<(Reg, [Prod; 4])>,
    /// Longer sums of products: output and a range of `prods`.
    dotn: Vec<(Reg, u32, u32)>,
    prods: Vec<Prod>,
    /// Sums of terms: output and a range of `terms`.
    lins: Vec<(Reg, u32, u32)>,
    terms: Vec<Signed>,
    others: Vec<Instr>,
    /// How it runs: interpreted, or its native form once made.
    tier: Tier,
}

/// How a program's instructions run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Execution {
    /// Always by the interpreter (the reference).
    Interpreted,
    /// By native code (module `native`) once each code has run `after`
    /// times interpreted: a code run a few times is not worth its compile
    /// (about 1.5 to 2 us per operation), one run for a whole trajectory
    /// is. Where this processor has no native form, or the code is too
    /// large to gain, interpreted.
    Native {
        /// Interpreted runs before the native form is made.
        after: u32,
    },
}

impl Default for Execution {
    /// Native after [`NATIVE_AFTER`] runs.
    fn default() -> Execution {
        Execution::Native {
            after: NATIVE_AFTER,
        }
    }
}

/// Interpreted runs of a code before its native form is made, by default:
/// about the runs whose savings pay for the compile, so a code run any
/// number of times costs at most about twice what it would had the choice
/// been made knowing that number (the rent-or-buy argument). Measured here
/// (RK4 stages): compiling takes 1.5 to 2 us per operation (the UR5's
/// stage of 1,283 operations 1.9 to 2.6 ms, a 16-link chain's 8,801 13 ms)
/// and saves 0.2 to 0.4 ns per operation and run, so it pays after 4,000 to
/// 10,000 runs; a trajectory of 12 s at 1 ms runs each stage code 48,000
/// times.
pub const NATIVE_AFTER: u32 = 4096;

/// A code's way of running, and its native form once made (shared by the
/// code's clones, so by every workspace of a model).
#[derive(Default)]
struct Tier {
    execution: Execution,
    runs: AtomicU32,
    native: OnceLock<Result<Native, NoNative>>,
}

impl Clone for Tier {
    fn clone(&self) -> Tier {
        Tier {
            execution: self.execution,
            runs: AtomicU32::new(self.runs.load(Ordering::Relaxed)),
            native: self.native.clone(),
        }
    }
}

impl std::fmt::Debug for Tier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tier")
            .field("execution", &self.execution)
            .field(
                "native",
                &self.native.get().map(|n| n.as_ref().map(Native::bytes)),
            )
            .finish()
    }
}

/// Codes that compute the same are equal however they run.
impl PartialEq for Tier {
    fn eq(&self, _: &Tier) -> bool {
        true
    }
}

impl Tier {
    /// The native form to run now, if any: made by the run that finds the
    /// code has run interpreted `after` times.
    #[inline]
    fn native(&self, code: &Code) -> Option<&Native> {
        if let Some(n) = self.native.get() {
            return n.as_ref().ok();
        }
        let Execution::Native { after } = self.execution else {
            return None;
        };
        if self.runs.load(Ordering::Relaxed) < after {
            self.runs.fetch_add(1, Ordering::Relaxed);
            return None;
        }
        self.native
            .get_or_init(|| code.compile_native())
            .as_ref()
            .ok()
    }
}

impl Code {
    /// The runs executed per evaluation.
    pub(super) fn n_runs(&self) -> usize {
        self.runs.len()
    }

    /// Additions and multiplications per execution.
    pub(super) fn flops(&self) -> usize {
        let sum = |v: &[(Reg, u32, u32)], per: usize| -> usize {
            v.iter().map(|&(_, _, len)| per * len as usize - 1).sum()
        };
        self.muls.len()
            + self.divs.len()
            + self.adds.len()
            + 3 * self.dot2.len()
            + 5 * self.dot3.len()
            + 7 * self.dot4.len()
            + sum(&self.dotn, 2)
            + sum(&self.lins, 1)
    }

    /// `instrs` in their own order (each follows what it reads, as the
    /// lowering emits them), as runs: the reference the schedule is tested
    /// against.
    pub(super) fn in_order(l: &Lowering, instrs: &[Instr]) -> Code {
        let mut code = Code::default();
        instrs.iter().for_each(|ins| code.push(l, ins));
        code
    }

    /// Schedules `instrs` (in an order where each instruction follows what
    /// it reads, as the lowering emits them) into runs.
    pub(super) fn schedule(l: &Lowering, instrs: &[Instr]) -> Code {
        let n = instrs.len();
        // The instruction writing each register, if any.
        let mut producer = vec![u32::MAX; l.konst.len()];
        for (k, ins) in instrs.iter().enumerate() {
            l.outputs(ins, |r| {
                debug_assert_eq!(producer[r as usize], u32::MAX, "register {r} written twice");
                producer[r as usize] = k as u32;
            });
        }
        let mut waiting = vec![0u32; n];
        let mut readers: Vec<Vec<u32>> = vec![Vec::new(); n];
        for (k, ins) in instrs.iter().enumerate() {
            let mut deps: Vec<u32> = Vec::new();
            l.inputs(ins, |r| {
                let p = producer[r as usize];
                if p != u32::MAX {
                    debug_assert!((p as usize) < k, "instruction {k} reads a later result");
                    deps.push(p);
                }
            });
            deps.sort_unstable();
            deps.dedup();
            waiting[k] = deps.len() as u32;
            for p in deps {
                readers[p as usize].push(k as u32);
            }
        }
        let mut ready: [Vec<u32>; KINDS] = Default::default();
        for (k, ins) in instrs.iter().enumerate() {
            if waiting[k] == 0 {
                ready[Kind::of(ins) as usize].push(k as u32);
            }
        }
        let mut code = Code::default();
        let mut done = 0;
        while done < n {
            // The kind with the most ready instructions (the first on ties).
            let kind = (0..KINDS)
                .max_by_key(|&k| (ready[k].len(), std::cmp::Reverse(k)))
                .expect("kinds");
            let mut batch = std::mem::take(&mut ready[kind]);
            assert!(!batch.is_empty(), "a dependency cycle in the program");
            batch.sort_unstable();
            for &k in &batch {
                code.push(l, &instrs[k as usize]);
                for &q in &readers[k as usize] {
                    waiting[q as usize] -= 1;
                    if waiting[q as usize] == 0 {
                        ready[Kind::of(&instrs[q as usize]) as usize].push(q);
                    }
                }
            }
            done += batch.len();
        }
        code
    }

    /// Appends `ins` to its kind's array, extending the last run or
    /// starting one.
    fn push(&mut self, l: &Lowering, ins: &Instr) {
        let kind = Kind::of(ins);
        let prod = |&(a, b, neg): &(Reg, Reg, bool)| Prod {
            a,
            b: Signed::new(b, neg),
        };
        let index = match *ins {
            Instr::Mul { out, a, b } => {
                self.muls.push((out, a, b));
                self.muls.len()
            }
            Instr::Div { out, a, b } => {
                self.divs.push((out, a, b));
                self.divs.len()
            }
            Instr::Add { out, a, b } => {
                self.adds.push((out, Signed::term(a), Signed::term(b)));
                self.adds.len()
            }
            Instr::Dot { out, start, len } => {
                let t = &l.dots[start as usize..(start + len) as usize];
                match kind {
                    Kind::Dot2 => {
                        self.dot2.push((out, [prod(&t[0]), prod(&t[1])]));
                        self.dot2.len()
                    }
                    Kind::Dot3 => {
                        self.dot3
                            .push((out, [prod(&t[0]), prod(&t[1]), prod(&t[2])]));
                        self.dot3.len()
                    }
                    Kind::Dot4 => {
                        let p = [prod(&t[0]), prod(&t[1]), prod(&t[2]), prod(&t[3])];
                        self.dot4.push((out, p));
                        self.dot4.len()
                    }
                    _ => {
                        let start = self.prods.len() as u32;
                        self.prods.extend(t.iter().map(prod));
                        self.dotn.push((out, start, len));
                        self.dotn.len()
                    }
                }
            }
            Instr::Lin { out, start, len } => {
                let first = self.terms.len() as u32;
                let t = &l.pool[start as usize..(start + len) as usize];
                self.terms.extend(t.iter().map(|&t| Signed::term(t)));
                self.lins.push((out, first, len));
                self.lins.len()
            }
            Instr::SinCos { .. } | Instr::Time { .. } | Instr::Law { .. } | Instr::Call(_) => {
                self.others.push(*ins);
                self.others.len()
            }
        } as u32;
        match self.runs.last_mut() {
            Some(run) if run.kind == kind => run.end = index,
            _ => self.runs.push(Run {
                kind,
                start: index - 1,
                end: index,
            }),
        }
    }

    /// Runs the code on the registers `r`; `other` executes a call, law,
    /// time function or sine-cosine pair.
    #[inline]
    pub(super) fn exec(&self, r: &mut [f64], other: impl FnMut(&mut [f64], &Instr)) {
        match self.tier.native(self) {
            Some(n) => n.exec(&self.others, r, other),
            // One register file is one lane.
            None => self.exec_lanes::<1>(r, other),
        }
    }

    /// Sets how the code runs; a native form already made is kept for
    /// [`Execution::Native`] and dropped for [`Execution::Interpreted`].
    pub(super) fn set_execution(&mut self, execution: Execution) {
        self.tier.execution = execution;
        self.tier.runs = AtomicU32::new(0);
        if execution == Execution::Interpreted {
            self.tier.native = OnceLock::new();
        }
    }

    /// Bytes of native code, once made (0 before, or without one).
    pub(super) fn native_bytes(&self) -> usize {
        match self.tier.native.get() {
            Some(Ok(n)) => n.bytes(),
            _ => 0,
        }
    }

    /// Why the code has no native form, once its making failed (not
    /// where it was too large to pay).
    pub(super) fn native_failure(&self) -> Option<&str> {
        match self.tier.native.get() {
            Some(Err(NoNative::Failed(e))) => Some(e),
            _ => None,
        }
    }

    /// The code's native form: each arithmetic run emitted by the walk the
    /// interpreter computes with ([`Code::arith`]), in runs of at most
    /// [`CHUNK`] entries, the calls left to the caller; none for a code of
    /// more than [`native::MAX_NATIVE_FLOPS`] operations.
    fn compile_native(&self) -> Result<Native, NoNative> {
        if self.flops() > native::MAX_NATIVE_FLOPS {
            return Err(NoNative::TooLarge);
        }
        let mut b = native::Builder::new()?;
        for &run in &self.runs {
            if run.kind == Kind::Other {
                b.other(run.start, run.end)?;
                continue;
            }
            let mut start = run.start;
            while start < run.end {
                let end = run.end.min(start + CHUNK);
                let part = Run { start, end, ..run };
                b.arith(|m| self.arith(part, m))?;
                start = end;
            }
        }
        b.finish()
    }

    /// The code on `K` register files side by side, lane-interleaved (lane
    /// `l` of register `i` at `i * K + l`; one file is `K = 1`,
    /// [`Code::exec`]): each instruction's operations in each lane, in the
    /// same order whatever `K`, so each lane's registers get the bits a
    /// run of its own gives.
    /// `other` executes a call, law, time function or sine-cosine pair in
    /// every lane.
    #[inline(always)]
    pub(super) fn exec_lanes<const K: usize>(
        &self,
        r: &mut [f64],
        mut other: impl FnMut(&mut [f64], &Instr),
    ) {
        for &run in &self.runs {
            if run.kind == Kind::Other {
                for ins in &self.others[run.start as usize..run.end as usize] {
                    other(r, ins);
                }
            } else {
                self.arith(run, &mut Lanes::<K>(r));
            }
        }
    }

    /// The arithmetic of `run` (any kind but [`Kind::Other`]) on `m`.
    #[inline(always)]
    fn arith<M: Machine>(&self, run: Run, m: &mut M) {
        let (s, e) = (run.start as usize, run.end as usize);
        match run.kind {
            Kind::Mul => {
                for &(o, a, b) in &self.muls[s..e] {
                    let (a, b) = (m.get(a), m.get(b));
                    let v = m.mul(a, b);
                    m.set(o, v);
                }
            }
            Kind::Dot2 => {
                for &(o, [p, q]) in &self.dot2[s..e] {
                    let (p, q) = (p.eval(m), q.eval(m));
                    let v = m.add(p, q);
                    m.set(o, v);
                }
            }
            Kind::Dot3 => {
                for &(o, [p, q, w]) in &self.dot3[s..e] {
                    let (p, q) = (p.eval(m), q.eval(m));
                    let v = m.add(p, q);
                    let w = w.eval(m);
                    let v = m.add(v, w);
                    m.set(o, v);
                }
            }
            Kind::Dot4 => {
                for &(o, [p, q, w, x]) in &self.dot4[s..e] {
                    let (p, q) = (p.eval(m), q.eval(m));
                    let v = m.add(p, q);
                    let w = w.eval(m);
                    let v = m.add(v, w);
                    let x = x.eval(m);
                    let v = m.add(v, x);
                    m.set(o, v);
                }
            }
            Kind::Add => {
                for &(o, a, b) in &self.adds[s..e] {
                    let (a, b) = (a.read(m), b.read(m));
                    let v = m.add(a, b);
                    m.set(o, v);
                }
            }
            Kind::DotN => {
                for &(o, start, len) in &self.dotn[s..e] {
                    let t = &self.prods[start as usize..(start + len) as usize];
                    let mut acc = t[0].eval(m);
                    for p in &t[1..] {
                        let p = p.eval(m);
                        acc = m.add(acc, p);
                    }
                    m.set(o, acc);
                }
            }
            Kind::Lin => {
                for &(o, start, len) in &self.lins[s..e] {
                    let t = &self.terms[start as usize..(start + len) as usize];
                    let mut acc = t[0].read(m);
                    for x in &t[1..] {
                        let x = x.read(m);
                        acc = m.add(acc, x);
                    }
                    m.set(o, acc);
                }
            }
            Kind::Div => {
                for &(o, a, b) in &self.divs[s..e] {
                    let (a, b) = (m.get(a), m.get(b));
                    let v = m.div(a, b);
                    m.set(o, v);
                }
            }
            Kind::Other => unreachable!("calls run through the caller's `other`"),
        }
    }

    /// Calls `f` with every register the code's arithmetic writes (the
    /// calls, laws, time functions and sine-cosine pairs apart).
    pub(super) fn arithmetic_outputs(&self, mut f: impl FnMut(Reg)) {
        self.muls.iter().for_each(|m| f(m.0));
        self.divs.iter().for_each(|m| f(m.0));
        self.adds.iter().for_each(|m| f(m.0));
        self.dot2.iter().for_each(|m| f(m.0));
        self.dot3.iter().for_each(|m| f(m.0));
        self.dot4.iter().for_each(|m| f(m.0));
        self.dotn.iter().for_each(|m| f(m.0));
        self.lins.iter().for_each(|m| f(m.0));
    }

    /// The calls, laws, time functions and sine-cosine pairs the code
    /// runs.
    pub(super) fn others(&self) -> &[Instr] {
        &self.others
    }
}

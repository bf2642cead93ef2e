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
    /// `+-a*b` in each of `K` lanes (the sign by flipping the sign bit).
    #[inline(always)]
    fn eval_lanes<const K: usize>(self, r: &[f64]) -> [f64; K] {
        let (a, b) = (lanes::<K>(r, self.a), lanes::<K>(r, self.b.reg()));
        let m = self.b.mask();
        std::array::from_fn(|l| flip(a[l] * b[l], m))
    }
}

impl Signed {
    /// The register's value with the sign applied, in each of `K` lanes.
    #[inline(always)]
    fn read_lanes<const K: usize>(self, r: &[f64]) -> [f64; K] {
        let v = lanes::<K>(r, self.reg());
        let m = self.mask();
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

/// `a + b` in each lane.
#[inline(always)]
fn add<const K: usize>(a: [f64; K], b: [f64; K]) -> [f64; K] {
    std::array::from_fn(|l| a[l] + b[l])
}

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
        // One register file is one lane.
        self.exec_lanes::<1>(r, other)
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
        for run in &self.runs {
            let (s, e) = (run.start as usize, run.end as usize);
            match run.kind {
                Kind::Mul => {
                    for &(o, a, b) in &self.muls[s..e] {
                        let (a, b) = (lanes::<K>(r, a), lanes::<K>(r, b));
                        set_lanes::<K>(r, o, std::array::from_fn(|l| a[l] * b[l]));
                    }
                }
                Kind::Dot2 => {
                    for &(o, [p, q]) in &self.dot2[s..e] {
                        let v = add(p.eval_lanes::<K>(r), q.eval_lanes(r));
                        set_lanes(r, o, v);
                    }
                }
                Kind::Dot3 => {
                    for &(o, [p, q, w]) in &self.dot3[s..e] {
                        let v = add(p.eval_lanes::<K>(r), q.eval_lanes(r));
                        set_lanes(r, o, add(v, w.eval_lanes(r)));
                    }
                }
                Kind::Dot4 => {
                    for &(o, [p, q, w, x]) in &self.dot4[s..e] {
                        let v = add(p.eval_lanes::<K>(r), q.eval_lanes(r));
                        let v = add(add(v, w.eval_lanes(r)), x.eval_lanes(r));
                        set_lanes(r, o, v);
                    }
                }
                Kind::Add => {
                    for &(o, a, b) in &self.adds[s..e] {
                        set_lanes(r, o, add(a.read_lanes::<K>(r), b.read_lanes(r)));
                    }
                }
                Kind::DotN => {
                    for &(o, start, len) in &self.dotn[s..e] {
                        let t = &self.prods[start as usize..(start + len) as usize];
                        let mut acc = t[0].eval_lanes::<K>(r);
                        for p in &t[1..] {
                            acc = add(acc, p.eval_lanes(r));
                        }
                        set_lanes(r, o, acc);
                    }
                }
                Kind::Lin => {
                    for &(o, start, len) in &self.lins[s..e] {
                        let t = &self.terms[start as usize..(start + len) as usize];
                        let mut acc = t[0].read_lanes::<K>(r);
                        for x in &t[1..] {
                            acc = add(acc, x.read_lanes(r));
                        }
                        set_lanes(r, o, acc);
                    }
                }
                Kind::Div => {
                    for &(o, a, b) in &self.divs[s..e] {
                        let (a, b) = (lanes::<K>(r, a), lanes::<K>(r, b));
                        set_lanes::<K>(r, o, std::array::from_fn(|l| a[l] / b[l]));
                    }
                }
                Kind::Other => {
                    for ins in &self.others[s..e] {
                        other(r, ins);
                    }
                }
            }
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

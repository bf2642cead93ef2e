//! Several programs of one structure run side by side.
//!
//! A parameter sweep compiles one graph per parameter set. Where the sets
//! differ only in values (masses, lengths, ratios), the lowerings differ
//! only in their constants: the same instructions on the same registers.
//! A [`Batch`] runs such programs' instructions once for all of them, on a
//! lane-interleaved register file (lane `l` of register `i` at
//! `i * LANES + l`): one dispatch and one decode per instruction for every
//! lane, and each instruction's lanes are one vector operation. Each lane
//! makes its own program's operations in its own order, so its registers
//! get the bits its own run gives.
//!
//! What follows the instructions: where the implicit system is dense and
//! symmetric by construction (or absent), [`Batch::solve_lanes`] assembles
//! and factors it side by side with the scalar Cholesky's operations, and
//! the rates and bond signals are read from the lanes. Otherwise (the
//! sparse form, a system that may need LU, a pivot a lane refuses) each
//! lane finishes on its own [`Registers`] ([`Batch::finish`]), into which
//! the lane's time, state and inputs and what of the instructions'
//! results the rest reads are copied (only those: an input response from
//! such registers is refused, and made by evaluations instead). A call,
//! law, time function or sine-cosine pair runs lane by lane, with the
//! lane's own functions, on a scratch file that holds what it reads.
//!
//! Cost: a run is the scalar run's instructions once, in `LANES` lanes, a
//! dense solve in lanes (`n^3 / 3` per lane for `n` unknowns, as the
//! scalar one), and per lane the sines and cosines, calls and laws, and
//! where it finishes alone the copy of the results read after the
//! instructions (at most one per instruction) and the scalar rest.

use std::sync::Arc;

use super::code::Code;
use super::{Call, Instr, Part, Program, Reg, Registers, Singular};

/// Lanes of a batch: eight f64, two 256-bit vectors per instruction.
pub(in crate::bondgraph) const LANES: usize = 8;

/// Up to [`LANES`] programs of one structure, run side by side.
pub(in crate::bondgraph) struct Batch {
    programs: Vec<Arc<Program>>,
    /// The lane-interleaved registers: constants set from each lane's
    /// program (lanes past the programs repeat the first one's).
    file: Vec<f64>,
    /// Per lane, where its calls, laws, time functions and sine-cosine
    /// pairs run.
    scratch: Vec<Registers>,
    /// The part of the last [`Batch::exec`].
    part: Part,
    /// Whether a stage's implicit system can be solved in lanes: none, or
    /// dense and symmetric by construction (Cholesky without the check).
    lane_solve: bool,
    /// Scratch of the lane solve: the matrix, right-hand side and
    /// solution, lane-interleaved.
    s: Vec<[f64; LANES]>,
    b: Vec<[f64; LANES]>,
    y: Vec<[f64; LANES]>,
    /// Per part (all, stage, positions), the registers its instructions
    /// write that what follows them reads ([`Program::live_out`]), sorted.
    written: [Vec<Reg>; 3],
}

/// Why programs cannot run as one batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(in crate::bondgraph) enum Mismatch {
    /// None, or more than [`LANES`].
    Lanes,
    /// Their instructions differ (a value that folds differently, such as
    /// an exact zero or one, or two constants that coincide in one set).
    Code,
}

impl Batch {
    /// A batch of `programs`, when they run the same instructions on the
    /// same registers.
    pub(in crate::bondgraph) fn new(programs: Vec<Arc<Program>>) -> Result<Batch, Mismatch> {
        let Some(first) = programs.first() else {
            return Err(Mismatch::Lanes);
        };
        if programs.len() > LANES {
            return Err(Mismatch::Lanes);
        }
        if !programs[1..].iter().all(|p| same_code(first, p)) {
            return Err(Mismatch::Code);
        }
        let n = first.init.len();
        let mut file = vec![0.0; n * LANES];
        for (i, lanes) in file.chunks_exact_mut(LANES).enumerate() {
            for (l, v) in lanes.iter_mut().enumerate() {
                *v = programs.get(l).unwrap_or(first).init[i];
            }
        }
        let written = [Part::All, Part::Stage, Part::Positions].map(|part| {
            let code = first.code_of(part);
            let mut w = Vec::new();
            code.arithmetic_outputs(|r| w.push(r));
            for ins in code.others() {
                other_io(first, ins, |_| {}, |r| w.push(r));
            }
            let mut live = vec![false; n];
            first.live_out(part, |r| live[r as usize] = true);
            w.retain(|&r| live[r as usize]);
            w.sort_unstable();
            w.dedup();
            w
        });
        let imp = &first.implicit;
        let lane_solve = imp.n == 0 || (first.sparse.is_none() && imp.triangle.is_some());
        let nn = if lane_solve { imp.n } else { 0 };
        Ok(Batch {
            part: Part::All,
            lane_solve,
            s: vec![[0.0; LANES]; nn * nn],
            b: vec![[0.0; LANES]; nn],
            y: vec![[0.0; LANES]; nn],
            scratch: programs.iter().map(|p| p.registers()).collect(),
            programs,
            file,
            written,
        })
    }

    /// Whether `a` and `b` can run in one batch.
    pub(in crate::bondgraph) fn fits(a: &Program, b: &Program) -> bool {
        same_code(a, b)
    }

    /// The lanes in use.
    pub(in crate::bondgraph) fn lanes(&self) -> usize {
        self.programs.len()
    }

    /// Lane `lane`'s program.
    pub(in crate::bondgraph) fn program(&self, lane: usize) -> &Arc<Program> {
        &self.programs[lane]
    }

    /// Loads `t, x, u` into lane `lane`.
    pub(in crate::bondgraph) fn load(&mut self, lane: usize, t: f64, x: &[f64], u: &[f64]) {
        let p = &self.programs[lane];
        assert_eq!(
            (x.len(), u.len()),
            (p.n_states, p.n_inputs),
            "state and input lengths"
        );
        let f = &mut self.file;
        for (i, &v) in x.iter().chain(u).enumerate() {
            f[i * LANES + lane] = v;
        }
        f[p.t_reg as usize * LANES + lane] = t;
    }

    /// Runs `part`'s instructions in every lane (each loaded).
    pub(in crate::bondgraph) fn exec(&mut self, part: Part, t: f64) {
        self.part = part;
        let Batch {
            programs,
            file,
            scratch,
            ..
        } = self;
        // The invariant of the code's lane reads and writes.
        assert_eq!(file.len(), programs[0].init.len() * LANES);
        exec_lanes(programs[0].code_of(part), file, |file, ins| {
            for (l, (p, ws)) in programs.iter().zip(scratch.iter_mut()).enumerate() {
                other_io(
                    p,
                    ins,
                    |r| ws.r[r as usize] = file[r as usize * LANES + l],
                    |_| {},
                );
                let Registers {
                    r,
                    duals,
                    outs,
                    args,
                    ..
                } = ws;
                p.other(ins, r, duals, outs, args, t);
                other_io(
                    p,
                    ins,
                    |_| {},
                    |r| file[r as usize * LANES + l] = ws.r[r as usize],
                );
            }
        });
    }

    /// Lane `lane`'s run of `part` after [`Batch::exec`]: the lane's time,
    /// state and inputs and what the instructions wrote into `ws`, then
    /// the rest of the lane's own run ([`Program::run`]'s bits).
    pub(in crate::bondgraph) fn finish(
        &self,
        lane: usize,
        part: Part,
        ws: &mut Registers,
        dx: &mut [f64],
    ) -> Result<(), Singular> {
        let p = &self.programs[lane];
        // The invariant `get` and `set` rely on, as `Program::load` checks.
        assert_eq!(ws.r.len(), p.init.len(), "registers of another program");
        let loaded = (0..p.n_states + p.n_inputs).chain([p.t_reg as usize]);
        for r in loaded {
            ws.r[r] = self.file[r * LANES + lane];
        }
        for &r in &self.written[part as usize] {
            ws.r[r as usize] = self.file[r as usize * LANES + lane];
        }
        ws.complete = false;
        self.programs[lane].finish(part, ws, dx)
    }
}

impl Batch {
    /// After [`Batch::exec`] of a stage or a full evaluation: every lane's
    /// implicit system solved in lanes, the operations of
    /// [`Program::solve`]'s Cholesky in each, the unknowns written into the lanes' registers, so
    /// [`Batch::rate_lanes`] and [`Batch::signal_lanes`] can read. False,
    /// with no register written, where the system is sparse or not
    /// symmetric by construction, or a lane's Cholesky meets a pivot it
    /// refuses (the scalar solve then tries LU): then [`Batch::finish`]
    /// each lane.
    pub(in crate::bondgraph) fn solve_lanes(&mut self) -> bool {
        let p = &self.programs[0];
        let imp = &p.implicit;
        let n = imp.n;
        if !self.lane_solve || self.part == Part::Positions {
            return false;
        }
        if n == 0 {
            return true;
        }
        let file = &self.file;
        let read = |t: super::Term| -> [f64; LANES] {
            let v = lanes(file, t.reg);
            if t.neg { v.map(|x| -x) } else { v }
        };
        let (s, b, y) = (&mut self.s, &mut self.b, &mut self.y);
        // Implicit::fill over the one triangle, then the mirror.
        s.iter_mut().for_each(|v| *v = [0.0; LANES]);
        for i in 0..n {
            s[i * n + i] = [1.0; LANES];
        }
        for &(row, col, c) in imp.solved_entries() {
            let (e, v) = (&mut s[row as usize * n + col as usize], read(c));
            *e = std::array::from_fn(|l| e[l] - v[l]);
        }
        for (col, k) in imp.scale.iter().enumerate() {
            if let Some(k) = k {
                let k = lanes(file, *k);
                for row in 0..n {
                    let e = &mut s[row * n + col];
                    *e = std::array::from_fn(|l| e[l] * k[l]);
                }
            }
        }
        for (b, &(c0, negate)) in b.iter_mut().zip(&imp.rhs) {
            let v = c0.map_or([0.0; LANES], read);
            *b = if negate { v.map(|x| -x) } else { v };
        }
        if let Some(triangle) = &imp.triangle {
            for &(row, col, _) in triangle {
                let (row, col) = (row as usize, col as usize);
                s[col * n + row] = s[row * n + col];
            }
        }
        // `cholesky` without the symmetry check, lane by lane in step.
        let lanes_in_use = self.programs.len();
        let refused = |v: &[f64; LANES], floor: &[f64; LANES]| {
            (0..lanes_in_use).any(|l| v[l].is_nan() || v[l] <= floor[l])
        };
        if (0..n).any(|i| refused(&s[i * n + i], &[0.0; LANES])) {
            return false;
        }
        for j in 0..n {
            let mut d = s[j * n + j];
            for k in 0..j {
                let a = s[j * n + k];
                d = std::array::from_fn(|l| d[l] - a[l] * a[l]);
            }
            let sjj = s[j * n + j];
            if refused(&d, &sjj.map(|x| 1e-14 * x)) {
                return false;
            }
            let l = d.map(f64::sqrt);
            s[j * n + j] = l;
            for i in j + 1..n {
                let mut v = s[i * n + j];
                for k in 0..j {
                    let (a, c) = (s[i * n + k], s[j * n + k]);
                    v = std::array::from_fn(|q| v[q] - a[q] * c[q]);
                }
                s[i * n + j] = std::array::from_fn(|q| v[q] / l[q]);
            }
        }
        // `cholesky_substitute`.
        for i in 0..n {
            let mut v = b[i];
            for k in 0..i {
                let (a, c) = (s[i * n + k], y[k]);
                v = std::array::from_fn(|q| v[q] - a[q] * c[q]);
            }
            let d = s[i * n + i];
            y[i] = std::array::from_fn(|q| v[q] / d[q]);
        }
        for i in (0..n).rev() {
            let mut v = y[i];
            for k in i + 1..n {
                let (a, c) = (s[k * n + i], y[k]);
                v = std::array::from_fn(|q| v[q] - a[q] * c[q]);
            }
            let d = s[i * n + i];
            y[i] = std::array::from_fn(|q| v[q] / d[q]);
        }
        // `set_dense_unknowns`.
        for (j, y) in y.iter().enumerate() {
            let z = match imp.scale[j] {
                Some(k) => {
                    let k = lanes(&self.file, k);
                    std::array::from_fn(|q| k[q] * y[q])
                }
                None => *y,
            };
            set_lanes(&mut self.file, p.z_regs[j], z);
        }
        true
    }

    /// State `k`'s rate in every lane, after [`Batch::solve_lanes`].
    pub(in crate::bondgraph) fn rate_lanes(&self, k: usize) -> [f64; LANES] {
        let p = &self.programs[0];
        self.form_lanes(&p.rates[k], |t| self.read(t))
    }

    /// Bond signal `s` in every lane after [`Batch::solve_lanes`] (after a
    /// stage, a signal a stage computes): [`Program::signal`]'s operations
    /// in each.
    pub(in crate::bondgraph) fn signal_lanes(&self, s: usize) -> [f64; LANES] {
        let p = &self.programs[0];
        assert!(
            self.part == Part::All || p.hot[s],
            "bond signal {s} read after an evaluation that does not compute it"
        );
        self.form_lanes(&p.signals[s], |t| {
            let v = match p.fused[t.reg as usize] {
                Some((a, b)) => {
                    let (a, b) = (lanes(&self.file, a), lanes(&self.file, b));
                    std::array::from_fn(|l| a[l] * b[l])
                }
                None => lanes(&self.file, t.reg),
            };
            if t.neg { v.map(|x| -x) } else { v }
        })
    }

    fn read(&self, t: super::Term) -> [f64; LANES] {
        let v = lanes(&self.file, t.reg);
        if t.neg { v.map(|x| -x) } else { v }
    }

    /// [`Program::eval_form`] in every lane.
    fn form_lanes(
        &self,
        f: &super::Form,
        term: impl Fn(super::Term) -> [f64; LANES],
    ) -> [f64; LANES] {
        let p = &self.programs[0];
        let c0 = f.c0.map_or([0.0; LANES], &term);
        let Some((&(j, c), rest)) = f.z.split_first() else {
            return c0;
        };
        let z = |j: u32| lanes(&self.file, p.z_regs[j as usize]);
        let mul = |a: [f64; LANES], b: [f64; LANES]| -> [f64; LANES] {
            std::array::from_fn(|l| a[l] * b[l])
        };
        let mut acc = mul(term(c), z(j));
        for &(j, c) in rest {
            let v = mul(term(c), z(j));
            acc = std::array::from_fn(|l| acc[l] + v[l]);
        }
        std::array::from_fn(|l| c0[l] + acc[l])
    }
}

/// Register `i` in every lane of a batch's file (every register a batch's
/// programs name is below the file's count: the file is made for them,
/// [`Batch::new`]).
#[inline(always)]
fn lanes(file: &[f64], i: Reg) -> [f64; LANES] {
    super::code::lanes::<LANES>(file, i)
}

/// Writes register `i` in every lane.
#[inline(always)]
fn set_lanes(file: &mut [f64], i: Reg, v: [f64; LANES]) {
    super::code::set_lanes::<LANES>(file, i, v)
}

/// [`Code::exec_lanes`] in [`LANES`] lanes, compiled for AVX2 where the
/// processor has it (four f64 to a vector instruction instead of two; the same
/// operations, so the same bits: no fused multiply-add is enabled).
fn exec_lanes(code: &Code, file: &mut [f64], other: impl FnMut(&mut [f64], &Instr)) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor has AVX2, checked just above.
        return unsafe { exec_lanes_avx2(code, file, other) };
    }
    code.exec_lanes::<LANES>(file, other)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn exec_lanes_avx2(code: &Code, file: &mut [f64], other: impl FnMut(&mut [f64], &Instr)) {
    code.exec_lanes::<LANES>(file, other)
}

/// Whether `a` and `b` run the same instructions on the same registers
/// (constants apart) and read and write the same registers around them:
/// their implicit systems, rates and bond signals the same forms.
fn same_code(a: &Program, b: &Program) -> bool {
    a.init.len() == b.init.len()
        && (a.n_states, a.n_inputs, a.t_reg) == (b.n_states, b.n_inputs, b.t_reg)
        && a.code == b.code
        && a.hot_code == b.hot_code
        && a.pos_code == b.pos_code
        && (&a.implicit, &a.rates, &a.signals) == (&b.implicit, &b.rates, &b.signals)
        && (&a.z_regs, &a.fused, &a.hot) == (&b.z_regs, &b.fused, &b.hot)
        && a.sparse.is_some() == b.sparse.is_some()
        && a.calls.len() == b.calls.len()
        && (a.calls.iter().zip(&b.calls)).all(|(x, y)| CallShape::of(x) == CallShape::of(y))
}

/// A call's registers, which the code's `Call` does not name.
#[derive(PartialEq)]
struct CallShape<'a> {
    displacements: &'a [(Reg, super::Val)],
    signals: &'a [super::Val],
    time_rate: bool,
    outputs: &'a [(Reg, Option<Reg>)],
}

impl CallShape<'_> {
    fn of(c: &Call) -> CallShape<'_> {
        CallShape {
            displacements: &c.displacements,
            signals: &c.signals,
            time_rate: c.time_rate,
            outputs: &c.outputs,
        }
    }
}

/// Calls `input` with every register a call, law, time function or
/// sine-cosine pair reads and `output` with every one it writes.
fn other_io(p: &Program, ins: &Instr, mut input: impl FnMut(Reg), mut output: impl FnMut(Reg)) {
    match *ins {
        Instr::SinCos { sin, cos, a } => {
            input(a);
            output(sin);
            output(cos);
        }
        Instr::Time { out, .. } => output(out),
        Instr::Law {
            out,
            slope,
            input: i,
            ..
        } => {
            input(i.reg);
            output(out);
            slope.into_iter().for_each(output);
        }
        Instr::Call(c) => {
            let c = &p.calls[c as usize];
            c.inputs(input);
            c.outputs(output);
        }
        Instr::Add { .. }
        | Instr::Lin { .. }
        | Instr::Dot { .. }
        | Instr::Mul { .. }
        | Instr::Div { .. } => unreachable!("arithmetic runs in its own kind"),
    }
}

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
//! What follows the instructions (the implicit system's solution, the
//! rates, the bond signals a caller reads) runs lane by lane, scalar, on
//! each lane's own [`Registers`], into which a run copies what of the
//! instructions' results those read (the rest stays in the batch: an
//! input response from such registers is refused, and made by
//! evaluations instead). A call, law, time function or sine-cosine pair runs
//! lane by lane too, with the lane's own functions, on a scratch file that
//! holds what it reads.
//!
//! Cost: a run is the scalar run's instructions once, in `LANES` lanes,
//! plus per lane the copy of the results read after them (at most one per
//! instruction) and the scalar rest.

use std::sync::Arc;

use super::code::Code;
use super::{Call, Instr, Part, Program, Reg, Registers, Singular};

/// Lanes of a batch: four f64, one 256-bit vector.
pub(in crate::bondgraph) const LANES: usize = 4;

/// Up to [`LANES`] programs of one structure, run side by side.
pub(in crate::bondgraph) struct Batch {
    programs: Vec<Arc<Program>>,
    /// The lane-interleaved registers: constants set from each lane's
    /// program (lanes past the programs repeat the first one's).
    file: Vec<f64>,
    /// Per lane, where its calls, laws, time functions and sine-cosine
    /// pairs run.
    scratch: Vec<Registers>,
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
        Ok(Batch {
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

    /// Loads `t, x, u` into lane `lane` and into its registers `ws`.
    pub(in crate::bondgraph) fn load(
        &mut self,
        lane: usize,
        ws: &mut Registers,
        t: f64,
        x: &[f64],
        u: &[f64],
    ) {
        let p = &self.programs[lane];
        p.load(ws, t, x, u);
        let f = &mut self.file;
        for (i, &v) in x.iter().chain(u).enumerate() {
            f[i * LANES + lane] = v;
        }
        f[p.t_reg as usize * LANES + lane] = t;
    }

    /// Runs `part`'s instructions in every lane (each loaded).
    pub(in crate::bondgraph) fn exec(&mut self, part: Part, t: f64) {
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

    /// Lane `lane`'s run of `part` after [`Batch::exec`]: what the
    /// instructions wrote into `ws` (loaded by [`Batch::load`]), then the
    /// rest of the lane's own run ([`Program::run`]'s bits).
    pub(in crate::bondgraph) fn finish(
        &self,
        lane: usize,
        part: Part,
        ws: &mut Registers,
        dx: &mut [f64],
    ) -> Result<(), Singular> {
        let w = &self.written[part as usize];
        for &r in w {
            ws.r[r as usize] = self.file[r as usize * LANES + lane];
        }
        ws.complete = false;
        self.programs[lane].finish(part, ws, dx)
    }
}

/// [`Code::exec_lanes`] in [`LANES`] lanes, compiled for AVX2 where the
/// processor has it (four lanes to an instruction instead of two; the same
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
/// (constants apart) and read and write the same registers around them.
fn same_code(a: &Program, b: &Program) -> bool {
    a.init.len() == b.init.len()
        && (a.n_states, a.n_inputs, a.t_reg) == (b.n_states, b.n_inputs, b.t_reg)
        && a.code == b.code
        && a.hot_code == b.hot_code
        && a.pos_code == b.pos_code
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
            for &(s, rate) in &c.displacements {
                input(s);
                rate.iter().for_each(|t| input(t.reg));
            }
            c.signals.iter().flatten().for_each(|t| input(t.reg));
            for &(v, d) in &c.outputs {
                output(v);
                d.into_iter().for_each(&mut output);
            }
        }
        Instr::Add { .. }
        | Instr::Lin { .. }
        | Instr::Dot { .. }
        | Instr::Mul { .. }
        | Instr::Div { .. } => unreachable!("arithmetic runs in its own kind"),
    }
}

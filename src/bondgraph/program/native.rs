//! Native code for a program's arithmetic: the interpreter's instructions,
//! lowered by Cranelift to machine code for this processor.
//!
//! The interpreter (module `code`) pays for each operation its loop's
//! bookkeeping: three register indices read, three addresses computed, a
//! loop test. Here every arithmetic run between two calls becomes a
//! straight-line function over the register file (one load per operand, the
//! operation, one store per result, the register offsets as immediates),
//! emitted by the same walk over the instructions that the interpreter
//! computes with ([`Code::arith`](super::code) through the [`Machine`]
//! trait), so both do the same operations in the same order. Cranelift
//! never contracts a product and a sum into a fused multiply-add (it emits
//! one only for its explicit `fma` instruction, never used here), and its
//! optimizer is off (`opt_level = none`), so each operation is the IEEE
//! operation the interpreter does and a register gets the same bits; the
//! tests compare the two bit for bit (`tests/native_code.rs`). Calls, laws,
//! time functions and sine-cosine pairs stay with the interpreter's caller,
//! between the functions.
//!
//! Cost: compiling is linear in the instructions (one function per at most
//! [`MAX_FUNCTION`] of them, so the register allocator's work per function
//! is bounded), about 2 ms for the UR5's stage of 1,283 operations; memory
//! is the machine code, about 19 bytes per operation, one mapping per code.
//! A code of more than [`MAX_NATIVE_FLOPS`] operations stays interpreted:
//! its machine code would run slower.

use std::sync::{Arc, OnceLock};

use cranelift_codegen::control::ControlPlane;
use cranelift_codegen::cursor::{Cursor, FuncCursor};
use cranelift_codegen::ir::{
    AbiParam, Block, Function, InstBuilder, MemFlagsData, Signature, UserFuncName, Value, types,
};
use cranelift_codegen::isa::{CallConv, OwnedTargetIsa};
use cranelift_codegen::settings::{self, Configurable};

use super::code::{Machine, Signed};
use super::{Instr, Reg};

/// Instructions per native function at most: bounds what the register
/// allocator sees at once (its cost grows faster than linearly in a
/// function's length) at the price of one call per this many instructions.
pub(super) const MAX_FUNCTION: usize = 2048;

/// Additions and multiplications of a code above which it stays with the
/// interpreter. The machine code takes about 19 bytes per operation (a
/// load or two, the operation, a store, each with a 32-bit offset), the
/// interpreter's arrays 5 to 12 bytes per operation (a product's three
/// register numbers, a sum of four products' nine). Measured here (RK4
/// bare step, alternating, a 2-core AMD EPYC with 32 KiB of L1
/// instruction cache and 1 MiB of L2 per core): native
/// code is 0.67 to 0.81 of the interpreter's time from 2 to 16 links and on
/// the UR5 (up to 8.8 k operations, 153 KB of code), 0.84 to 0.91 for
/// chains of 24 to 64 links (up to 19 k operations, 341 KB), and 1.10 on
/// the G1 humanoid with hands (40 k operations, 753 KB: instruction fetch
/// bound).
pub(super) const MAX_NATIVE_FLOPS: usize = 25_000;

/// A native function over a register file.
type NativeFn = unsafe extern "C" fn(*mut f64);

/// What a native code runs, in order.
#[derive(Clone, Copy, Debug)]
pub(super) enum Piece {
    /// A native function of arithmetic runs.
    Native(NativeFn),
    /// Entries `start..end` of the code's calls, laws, time functions and
    /// sine-cosine pairs, run by the caller.
    Other(u32, u32),
}

/// A code's native form: its pieces and the executable mapping the
/// functions live in.
#[derive(Clone, Debug)]
pub(super) struct Native {
    pieces: Vec<Piece>,
    /// Registers the functions address: a register file at least this
    /// long is safe to run them on.
    pub(super) registers: usize,
    map: Arc<Map>,
}

impl Native {
    /// Bytes of machine code.
    pub(super) fn bytes(&self) -> usize {
        self.map.len
    }

    /// Runs the pieces on `r`, handing each call to `other`.
    #[inline]
    pub(super) fn exec(
        &self,
        others: &[Instr],
        r: &mut [f64],
        mut other: impl FnMut(&mut [f64], &Instr),
    ) {
        assert!(
            r.len() >= self.registers,
            "a register file too short for the native code"
        );
        for &piece in &self.pieces {
            match piece {
                // SAFETY: the function reads and writes registers below
                // `self.registers` only (each offset is one of the code's
                // registers, all below it), and `r` has that many; the
                // mapping it lives in is alive while `self` is.
                Piece::Native(f) => unsafe { f(r.as_mut_ptr()) },
                Piece::Other(s, e) => {
                    for ins in &others[s as usize..e as usize] {
                        other(r, ins);
                    }
                }
            }
        }
    }
}

/// Why a code has no native form.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) enum NoNative {
    /// More than [`MAX_NATIVE_FLOPS`] operations: its machine code would
    /// run slower than the interpreter.
    TooLarge,
    /// Making it failed (this processor, Cranelift, the operating system).
    Failed(String),
}

/// Builds a native form, piece by piece: the caller walks its code and
/// calls [`Builder::arith`] for each arithmetic run and [`Builder::other`]
/// for each run of calls.
pub(super) struct Builder {
    isa: OwnedTargetIsa,
    ctx: cranelift_codegen::Context,
    /// The function being built, its block and register-file argument, and
    /// its instruction count.
    open: Option<(Function, Block, Value, usize)>,
    /// Finished pieces: a function's offset in `text`, or a call range.
    pieces: Vec<Result<usize, (u32, u32)>>,
    text: Vec<u8>,
    registers: usize,
}

impl Builder {
    pub(super) fn new() -> Result<Builder, NoNative> {
        Ok(Builder {
            isa: isa()?,
            ctx: cranelift_codegen::Context::new(),
            open: None,
            pieces: Vec::new(),
            text: Vec::new(),
            registers: 0,
        })
    }

    /// Emits arithmetic through `emit` into the open function (a new one
    /// when none is open or this one has [`MAX_FUNCTION`] instructions).
    pub(super) fn arith(&mut self, emit: impl FnOnce(&mut Emitter<'_>)) -> Result<(), NoNative> {
        if matches!(self.open, Some((.., n)) if n >= MAX_FUNCTION) {
            self.close()?;
        }
        let (func, block, base, n) = match &mut self.open {
            Some(open) => open,
            None => {
                let mut sig = Signature::new(CallConv::triple_default(self.isa.triple()));
                sig.params.push(AbiParam::new(self.isa.pointer_type()));
                let mut func = Function::with_name_signature(UserFuncName::default(), sig);
                let block = func.dfg.make_block();
                func.layout.append_block(block);
                let base = func.dfg.append_block_param(block, self.isa.pointer_type());
                self.open.insert((func, block, base, 0))
            }
        };
        let mut e = Emitter {
            pos: FuncCursor::new(func).at_bottom(*block),
            base: *base,
            max: 0,
            count: 0,
            bad: None,
        };
        emit(&mut e);
        *n += e.count;
        self.registers = self.registers.max(e.max);
        e.bad.map_or(Ok(()), Err)
    }

    /// A run of calls: entries `start..end` of the code's others (a code's
    /// runs of calls are maximal, so two never follow each other).
    pub(super) fn other(&mut self, start: u32, end: u32) -> Result<(), NoNative> {
        self.close()?;
        self.pieces.push(Err((start, end)));
        Ok(())
    }

    /// Finishes the open function, if any: compiles it and appends its
    /// machine code.
    fn close(&mut self) -> Result<(), NoNative> {
        let Some((mut func, block, ..)) = self.open.take() else {
            return Ok(());
        };
        FuncCursor::new(&mut func)
            .at_bottom(block)
            .ins()
            .return_(&[]);
        self.ctx.clear();
        self.ctx.func = func;
        let code = self
            .ctx
            .compile(&*self.isa, &mut ControlPlane::default())
            .map_err(|e| NoNative::Failed(format!("Cranelift: {:?}", e.inner)))?;
        if !code.buffer.relocs().is_empty() {
            return Err(NoNative::Failed(
                "the machine code needs relocations".into(),
            ));
        }
        // Functions start on 16-byte boundaries, as a linker would place them.
        self.text.resize(self.text.len().next_multiple_of(16), 0xcc);
        self.pieces.push(Ok(self.text.len()));
        self.text.extend_from_slice(code.code_buffer());
        Ok(())
    }

    /// The native form: the machine code mapped executable.
    pub(super) fn finish(mut self) -> Result<Native, NoNative> {
        self.close()?;
        let map = Arc::new(Map::new(&self.text)?);
        let pieces = self
            .pieces
            .iter()
            .map(|p| match *p {
                // SAFETY: `at` is the start of a function compiled with
                // this signature (one pointer argument, the platform's C
                // convention), inside the mapping.
                Ok(at) => Piece::Native(unsafe {
                    std::mem::transmute::<*const u8, NativeFn>(map.ptr.add(at).cast_const())
                }),
                Err((s, e)) => Piece::Other(s, e),
            })
            .collect();
        Ok(Native {
            pieces,
            registers: self.registers,
            map,
        })
    }
}

/// The machine a code's walk emits into: each read a load from the
/// register file, each result a store to it.
pub(super) struct Emitter<'f> {
    pos: FuncCursor<'f>,
    base: Value,
    /// One past the highest register addressed.
    max: usize,
    /// Instructions emitted.
    count: usize,
    /// A register beyond what an offset can address.
    bad: Option<NoNative>,
}

impl Emitter<'_> {
    /// The byte offset of register `r`.
    fn offset(&mut self, r: Reg) -> i32 {
        self.count += 1;
        self.max = self.max.max(r as usize + 1);
        i32::try_from(r as usize * 8).unwrap_or_else(|_| {
            self.bad = Some(NoNative::Failed(format!(
                "register {r} beyond a 32-bit offset"
            )));
            0
        })
    }
}

impl Machine for Emitter<'_> {
    type V = Value;
    fn get(&mut self, r: Reg) -> Value {
        let at = self.offset(r);
        // The register file is aligned and every access in bounds.
        self.pos
            .ins()
            .load(types::F64, MemFlagsData::trusted(), self.base, at)
    }
    fn set(&mut self, r: Reg, v: Value) {
        let at = self.offset(r);
        self.pos
            .ins()
            .store(MemFlagsData::trusted(), v, self.base, at);
    }
    fn mul(&mut self, a: Value, b: Value) -> Value {
        self.count += 1;
        self.pos.ins().fmul(a, b)
    }
    fn div(&mut self, a: Value, b: Value) -> Value {
        self.count += 1;
        self.pos.ins().fdiv(a, b)
    }
    fn add(&mut self, a: Value, b: Value) -> Value {
        self.count += 1;
        self.pos.ins().fadd(a, b)
    }
    fn sign(&mut self, v: Value, s: Signed) -> Value {
        // Cranelift's negation flips the sign bit, as the interpreter's.
        if s.neg() {
            self.count += 1;
            self.pos.ins().fneg(v)
        } else {
            v
        }
    }
}

/// This processor's instruction set for Cranelift, found once.
fn isa() -> Result<OwnedTargetIsa, NoNative> {
    static ISA: OnceLock<Result<OwnedTargetIsa, NoNative>> = OnceLock::new();
    ISA.get_or_init(|| {
        let fail = |what: &str, e: &dyn std::fmt::Display| NoNative::Failed(format!("{what}: {e}"));
        let mut flags = settings::builder();
        for (k, v) in [
            ("opt_level", "none"),
            ("enable_verifier", "false"),
            ("regalloc_algorithm", "single_pass"),
        ] {
            flags.set(k, v).map_err(|e| fail(k, &e))?;
        }
        let host = cranelift_native::builder().map_err(|e| fail("this processor", &e))?;
        host.finish(settings::Flags::new(flags))
            .map_err(|e| fail("Cranelift's instruction set", &e))
    })
    .clone()
}

/// Machine code mapped read and execute, unmapped when dropped.
#[derive(Debug)]
struct Map {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: the mapping is written once, before `Map::new` returns, and only
// read (executed) afterwards; the pointer is owned by the `Map` alone.
unsafe impl Send for Map {}
// SAFETY: as above: shared references only execute immutable code.
unsafe impl Sync for Map {}

impl Map {
    fn new(text: &[u8]) -> Result<Map, NoNative> {
        let len = text.len().max(1);
        // SAFETY: an anonymous private mapping of `len` bytes, checked
        // below; nothing else refers to it.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(NoNative::Failed(format!(
                "mmap: {}",
                std::io::Error::last_os_error()
            )));
        }
        let map = Map {
            ptr: ptr.cast(),
            len,
        };
        // SAFETY: `text.len() <= len` bytes into a fresh writable mapping;
        // then the mapping becomes read and execute only.
        unsafe {
            std::ptr::copy_nonoverlapping(text.as_ptr(), map.ptr, text.len());
            if libc::mprotect(ptr, len, libc::PROT_READ | libc::PROT_EXEC) != 0 {
                return Err(NoNative::Failed(format!(
                    "mprotect: {}",
                    std::io::Error::last_os_error()
                )));
            }
        }
        Ok(map)
    }
}

impl Drop for Map {
    fn drop(&mut self) {
        // SAFETY: the mapping `Map::new` made; no function in it runs any
        // more (every `Native` holding it is gone).
        unsafe {
            libc::munmap(self.ptr.cast(), self.len);
        }
    }
}

//! Tracing modulus functions into the compiled program.
//!
//! A modulus group or function written generically over its number type can
//! be run once at compile time over [`Sym`], a dual number whose value and
//! rate are registers of the program being built: each operation emits its
//! instruction (or folds, when its operands are constants), so the moduli
//! become part of the same flat program as the junction structure, with
//! constant subexpressions (a link's fixed rotations, its principal axes)
//! computed once at compile time, exact zeros dropped, and `sin` and `cos` of
//! each angle shared. The arithmetic is that of [`Dual`](super::Dual), term
//! for term, so a traced modulus gives the bits its dual-number run gives.
//!
//! A `Sym` exists only while the compiler traces; using one outside a trace
//! is a programming error and panics.

use std::cell::RefCell;
use std::ops::{Add, Div, Mul, Neg, Sub};
use std::sync::Arc;

use super::program::{Lowering, Val, neg};

thread_local! {
    static TAPE: RefCell<Option<Lowering>> = const { RefCell::new(None) };
}

/// A traced dual number: the registers (or folded constants) of a value and
/// of its rate along the motion.
#[derive(Clone, Copy, Debug)]
pub struct Sym {
    v: Val,
    d: Val,
}

/// What a traced modulus function of an MTF or MGY may read.
pub struct TracedInput<'a> {
    /// The displacement states it declared: value and rate.
    pub displacements: &'a [Sym],
    /// The bond signals it declared (values only).
    pub signals: &'a [Sym],
    /// Time, with unit rate.
    pub time: Sym,
}

/// A modulus function over traced numbers: the same function as the
/// modulus's [`ModulusFn`](super::graph::ModulusFn), instantiated over [`Sym`].
pub type TracedModulusFn = Arc<dyn Fn(&TracedInput<'_>) -> Sym + Send + Sync>;

/// A modulus group over traced numbers: the same function as the group's
/// [`GroupFn`](super::graph::GroupFn), instantiated over [`Sym`].
pub type TracedGroupFn = Arc<dyn Fn(&[Sym], Sym, &mut [Sym]) + Send + Sync>;

fn with<R>(f: impl FnOnce(&mut Lowering) -> R) -> R {
    TAPE.with(|t| {
        let mut t = t.borrow_mut();
        f(t.as_mut().expect("a traced value is used outside a trace"))
    })
}

/// Runs `f` with `l` as the tape that `Sym` operations write to.
pub(super) fn traced<R>(l: &mut Lowering, f: impl FnOnce() -> R) -> R {
    let taken = std::mem::replace(l, Lowering::new(0, 0, 0));
    TAPE.with(|t| *t.borrow_mut() = Some(taken));
    let r = f();
    *l = TAPE
        .with(|t| t.borrow_mut().take())
        .expect("the tape outlives the trace");
    r
}

impl Sym {
    pub(super) fn new(v: Val, d: Val) -> Sym {
        Sym { v, d }
    }
    pub(super) fn value(self) -> Val {
        self.v
    }
    pub(super) fn rate(self) -> Val {
        self.d
    }
    /// Sine.
    pub fn sin(self) -> Sym {
        with(|l| {
            let (s, c) = l.sin_cos(self.v);
            Sym::new(s, l.mul(self.d, c))
        })
    }
    /// Cosine.
    pub fn cos(self) -> Sym {
        with(|l| {
            let (s, c) = l.sin_cos(self.v);
            Sym::new(c, l.mul(neg(self.d), s))
        })
    }
}

impl From<f64> for Sym {
    fn from(v: f64) -> Sym {
        with(|l| Sym::new(l.constant(v), None))
    }
}

impl Add for Sym {
    type Output = Sym;
    fn add(self, o: Sym) -> Sym {
        with(|l| Sym::new(l.sum(&[self.v, o.v]), l.sum(&[self.d, o.d])))
    }
}
impl Sub for Sym {
    type Output = Sym;
    fn sub(self, o: Sym) -> Sym {
        // x - y is x + (-y) in IEEE arithmetic.
        with(|l| Sym::new(l.sum(&[self.v, neg(o.v)]), l.sum(&[self.d, neg(o.d)])))
    }
}
impl Mul for Sym {
    type Output = Sym;
    fn mul(self, o: Sym) -> Sym {
        with(|l| {
            let v = l.mul(self.v, o.v);
            let a = l.mul(self.d, o.v);
            let b = l.mul(self.v, o.d);
            Sym::new(v, l.sum(&[a, b]))
        })
    }
}
impl Div for Sym {
    type Output = Sym;
    fn div(self, o: Sym) -> Sym {
        with(|l| {
            let v = l.div(self.v, o.v);
            let a = l.mul(self.d, o.v);
            let b = l.mul(self.v, o.d);
            let num = l.sum(&[a, neg(b)]);
            let den = l.mul(o.v, o.v);
            Sym::new(v, l.div(num, den))
        })
    }
}
impl Neg for Sym {
    type Output = Sym;
    fn neg(self) -> Sym {
        Sym::new(neg(self.v), neg(self.d))
    }
}

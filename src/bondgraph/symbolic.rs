//! Symbolic numbers: a function written generically over its number type
//! (a modulus group's kinematics, say) run once over [`Term`] records the
//! expression it computes, so a graph built in code can be written out as
//! a model file whose expressions compute the same thing.
//!
//! A `Term` is a handle into the arena of the current [`session`]: each
//! operation adds a node (or finds the same node already there: equal
//! subexpressions are one node) after folding what IEEE arithmetic folds
//! exactly (`x * 1`, `x + 0`, `x * 0`, constants with constants, `--x`).
//! The operations recorded are the operations run, in their order and
//! association, and [`render`] writes them with the parentheses that keep
//! that order, so the written expression evaluates to the same bits.
//!
//! [`render`] turns the outputs into text: a node that is shared (used by
//! two or more others), labelled, or too deep or long to inline becomes a
//! named definition; the rest is written inline. Cost: linear in the nodes
//! reachable from the outputs.
//!
//! A `Term` exists only inside a session; using one outside is a
//! programming error and panics, as with the compiler's traced numbers.

use std::cell::RefCell;
use std::collections::HashMap;
use std::ops::{Add, Div, Mul, Neg, Sub};

use super::expr::Traceable;

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
enum Node {
    /// A number, by its bits.
    Num(u64),
    /// A name, written as given (a displacement, `t`, `flow(bond)`, a
    /// parameter).
    Name(u32),
    Neg(u32),
    Add(u32, u32),
    Sub(u32, u32),
    Mul(u32, u32),
    Div(u32, u32),
    Sin(u32),
    Cos(u32),
}

#[derive(Default)]
struct Arena {
    nodes: Vec<Node>,
    index: HashMap<Node, u32>,
    names: Vec<String>,
    name_index: HashMap<String, u32>,
    labels: HashMap<u32, String>,
}

impl Arena {
    fn add(&mut self, n: Node) -> u32 {
        if let Some(&k) = self.index.get(&n) {
            return k;
        }
        let k = self.nodes.len() as u32;
        self.nodes.push(n);
        self.index.insert(n, k);
        k
    }
    fn num(&self, k: u32) -> Option<f64> {
        match self.nodes[k as usize] {
            Node::Num(b) => Some(f64::from_bits(b)),
            _ => None,
        }
    }
    fn constant(&mut self, v: f64) -> u32 {
        self.add(Node::Num(v.to_bits()))
    }
}

thread_local! {
    static ARENA: RefCell<Option<Arena>> = const { RefCell::new(None) };
}

fn with<R>(f: impl FnOnce(&mut Arena) -> R) -> R {
    ARENA.with(|a| {
        let mut a = a.borrow_mut();
        f(a.as_mut()
            .expect("a symbolic term is used outside a session"))
    })
}

/// Runs `f` with a fresh arena that the [`Term`]s made inside it live in;
/// the arena is dropped when `f` returns. Sessions do not nest.
pub fn session<R>(f: impl FnOnce() -> R) -> R {
    ARENA.with(|a| {
        let mut a = a.borrow_mut();
        assert!(a.is_none(), "symbolic sessions do not nest");
        *a = Some(Arena::default());
    });
    struct Reset;
    impl Drop for Reset {
        fn drop(&mut self) {
            ARENA.with(|a| *a.borrow_mut() = None);
        }
    }
    let _reset = Reset;
    f()
}

/// A symbolic number: a node of the current [`session`]'s expression graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Term(u32);

impl Term {
    /// A name, written as `text` wherever it is used (a displacement, `t`,
    /// `flow(bond)`, a parameter): the caller makes it a valid name of the
    /// file it writes.
    pub fn name(text: &str) -> Term {
        with(|a| {
            let k = match a.name_index.get(text) {
                Some(&k) => k,
                None => {
                    let k = a.names.len() as u32;
                    a.names.push(text.to_owned());
                    a.name_index.insert(text.to_owned(), k);
                    k
                }
            };
            Term(a.add(Node::Name(k)))
        })
    }

    /// Asks for this term to be written as a definition named `name` (the
    /// first label given wins; a number or a name stays inline).
    pub fn label(self, name: impl FnOnce() -> String) -> Term {
        with(|a| {
            if !matches!(a.nodes[self.0 as usize], Node::Num(_) | Node::Name(_)) {
                a.labels.entry(self.0).or_insert_with(name);
            }
        });
        self
    }

    /// The number this term is, when it folded to one.
    pub fn constant(self) -> Option<f64> {
        with(|a| a.num(self.0))
    }
}

impl From<f64> for Term {
    fn from(v: f64) -> Term {
        with(|a| Term(a.constant(v)))
    }
}

impl Add for Term {
    type Output = Term;
    fn add(self, o: Term) -> Term {
        with(|a| {
            Term(match (a.num(self.0), a.num(o.0)) {
                (Some(x), Some(y)) => a.constant(x + y),
                (_, Some(0.0)) => self.0,
                (Some(0.0), _) => o.0,
                _ => a.add(Node::Add(self.0, o.0)),
            })
        })
    }
}

impl Sub for Term {
    type Output = Term;
    fn sub(self, o: Term) -> Term {
        with(|a| {
            Term(match (a.num(self.0), a.num(o.0)) {
                (Some(x), Some(y)) => a.constant(x - y),
                (_, Some(0.0)) => self.0,
                (Some(0.0), _) => negate(a, o.0),
                _ => a.add(Node::Sub(self.0, o.0)),
            })
        })
    }
}

impl Mul for Term {
    type Output = Term;
    fn mul(self, o: Term) -> Term {
        with(|a| {
            Term(match (a.num(self.0), a.num(o.0)) {
                (Some(x), Some(y)) => a.constant(x * y),
                (Some(0.0), _) | (_, Some(0.0)) => a.constant(0.0),
                (Some(1.0), _) => o.0,
                (_, Some(1.0)) => self.0,
                (Some(-1.0), _) => negate(a, o.0),
                (_, Some(-1.0)) => negate(a, self.0),
                _ => a.add(Node::Mul(self.0, o.0)),
            })
        })
    }
}

impl Div for Term {
    type Output = Term;
    fn div(self, o: Term) -> Term {
        with(|a| {
            Term(match (a.num(self.0), a.num(o.0)) {
                (Some(x), Some(y)) => a.constant(x / y),
                (_, Some(1.0)) => self.0,
                _ => a.add(Node::Div(self.0, o.0)),
            })
        })
    }
}

fn negate(a: &mut Arena, k: u32) -> u32 {
    match a.nodes[k as usize] {
        Node::Num(b) => a.constant(-f64::from_bits(b)),
        Node::Neg(x) => x,
        _ => a.add(Node::Neg(k)),
    }
}

impl Neg for Term {
    type Output = Term;
    fn neg(self) -> Term {
        with(|a| Term(negate(a, self.0)))
    }
}

impl Traceable for Term {
    fn sin(self) -> Term {
        with(|a| {
            Term(match a.num(self.0) {
                Some(x) => a.constant(x.sin()),
                None => a.add(Node::Sin(self.0)),
            })
        })
    }
    fn cos(self) -> Term {
        with(|a| {
            Term(match a.num(self.0) {
                Some(x) => a.constant(x.cos()),
                None => a.add(Node::Cos(self.0)),
            })
        })
    }
    fn label(self, name: impl FnOnce() -> String) -> Term {
        Term::label(self, name)
    }
}

/// Outputs written as text: the definitions they share, in an order where
/// each reads only those before it, and one expression per output.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// `(name, expression)`, each reading only names given and the
    /// definitions before it.
    pub definitions: Vec<(String, String)>,
    /// Per output, its expression.
    pub outputs: Vec<String>,
}

/// Deepest nesting written inline (parentheses, calls, unary minus); a
/// deeper subexpression becomes a definition. The model file accepts 64.
pub const MAX_INLINE_DEPTH: usize = 24;

/// Longest expression written inline, bytes; a longer subexpression
/// becomes a definition. The model file accepts 64 KiB.
pub const MAX_INLINE_LEN: usize = 1024;

/// Precedence of what a node is written as: 1 sum, 2 product, 3 unary
/// minus (and negative numbers), 4 atom.
fn level(n: Node, text: &str) -> u8 {
    match n {
        Node::Add(..) | Node::Sub(..) => 1,
        Node::Mul(..) | Node::Div(..) => 2,
        Node::Neg(_) => 3,
        Node::Num(_) if text.starts_with('-') => 3,
        _ => 4,
    }
}

/// Writes `outputs` (terms of the current session) as expressions with
/// the definitions they need. `fresh` turns a label, or `None` for an
/// unlabelled shared node, into a name unique in the file being written
/// (it must not use terms: the session is borrowed while it runs).
/// Linear in the reachable nodes.
pub fn render(outputs: &[Term], fresh: &mut dyn FnMut(Option<&str>) -> String) -> Rendered {
    with(|a| {
        let n = a.nodes.len();
        // Reachable nodes and how many parents (or outputs) use each.
        let mut uses = vec![0usize; n];
        let mut reached = vec![false; n];
        let mut stack: Vec<u32> = outputs.iter().map(|t| t.0).collect();
        for t in outputs {
            uses[t.0 as usize] += 1;
        }
        while let Some(k) = stack.pop() {
            if std::mem::replace(&mut reached[k as usize], true) {
                continue;
            }
            for c in children(a.nodes[k as usize]) {
                uses[c as usize] += 1;
                stack.push(c);
            }
        }
        // Children have lower indices than their parents: one pass in index
        // order sees every child first.
        let mut text: Vec<String> = vec![String::new(); n];
        let mut depth = vec![0usize; n];
        let mut defined: Vec<Option<String>> = vec![None; n];
        let mut definitions = Vec::new();
        for k in 0..n {
            if !reached[k] {
                continue;
            }
            let node = a.nodes[k];
            let (t, d) = inline(a, node, &text, &depth, &defined);
            let trivial = match node {
                Node::Num(_) | Node::Name(_) | Node::Neg(_) => true,
                Node::Sin(x) | Node::Cos(x) => {
                    matches!(a.nodes[x as usize], Node::Name(_) | Node::Num(_))
                }
                _ => false,
            };
            let label = a.labels.get(&(k as u32));
            let define = label.is_some()
                || (!trivial && (uses[k] >= 2 || d > MAX_INLINE_DEPTH || t.len() > MAX_INLINE_LEN));
            if define {
                let name = fresh(label.map(String::as_str));
                definitions.push((name.clone(), t));
                text[k] = name.clone();
                depth[k] = 0;
                defined[k] = Some(name);
            } else {
                text[k] = t;
                depth[k] = d;
            }
        }
        Rendered {
            definitions,
            outputs: outputs.iter().map(|t| text[t.0 as usize].clone()).collect(),
        }
    })
}

fn children(n: Node) -> Vec<u32> {
    match n {
        Node::Num(_) | Node::Name(_) => vec![],
        Node::Neg(x) | Node::Sin(x) | Node::Cos(x) => vec![x],
        Node::Add(x, y) | Node::Sub(x, y) | Node::Mul(x, y) | Node::Div(x, y) => vec![x, y],
    }
}

/// A node written inline from its children's text, and its nesting depth.
fn inline(
    a: &Arena,
    node: Node,
    text: &[String],
    depth: &[usize],
    defined: &[Option<String>],
) -> (String, usize) {
    // The level a child is written at: a name once it is a definition.
    let lv = |k: u32| {
        if defined[k as usize].is_some() {
            4
        } else {
            level(a.nodes[k as usize], &text[k as usize])
        }
    };
    let wrap = |k: u32, parens: bool| -> (String, usize) {
        let (t, d) = (&text[k as usize], depth[k as usize]);
        if parens {
            (format!("({t})"), d + 1)
        } else {
            (t.clone(), d)
        }
    };
    let binary = |x: u32, y: u32, op: &str, at: u8| {
        // The left operand in parentheses below the operator's level, the
        // right one at or below it: the operations keep their association.
        let (l, dl) = wrap(x, lv(x) < at);
        let (r, dr) = wrap(y, lv(y) <= at);
        (format!("{l} {op} {r}"), dl.max(dr))
    };
    match node {
        Node::Num(b) => (format!("{:?}", f64::from_bits(b)), 0),
        Node::Name(k) => (a.names[k as usize].clone(), 0),
        Node::Neg(x) => {
            let (t, d) = wrap(x, lv(x) < 3);
            (format!("-{t}"), d + 1)
        }
        Node::Add(x, y) => binary(x, y, "+", 1),
        Node::Sub(x, y) => binary(x, y, "-", 1),
        Node::Mul(x, y) => binary(x, y, "*", 2),
        Node::Div(x, y) => binary(x, y, "/", 2),
        Node::Sin(x) => (format!("sin({})", text[x as usize]), depth[x as usize] + 1),
        Node::Cos(x) => (format!("cos({})", text[x as usize]), depth[x as usize] + 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bondgraph::expr::{self, Allowed, Names, Symbol};

    struct Q;
    impl Names for Q {
        fn parameter(&self, _: &str) -> Option<usize> {
            None
        }
        fn displacement(&self, n: &str) -> Option<usize> {
            ["q1", "q2"].iter().position(|x| *x == n)
        }
        fn bond(&self, _: &str) -> Option<usize> {
            None
        }
    }

    fn f<T: Traceable>(q1: T, q2: T) -> T {
        let c = q1.cos() * T::from(0.3) - -q2.sin() / T::from(7.0);
        (c - (T::from(1.0) - q1 * q2)) * (c + T::from(0.0)) - T::from(-0.25) * (q1 - (q2 - q1))
    }

    #[test]
    fn a_rendered_expression_evaluates_to_the_bits_of_the_function() {
        let r = session(|| {
            let out = f(Term::name("q1"), Term::name("q2"));
            let mut n = 0;
            render(&[out], &mut |_| {
                n += 1;
                format!("k{n}")
            })
        });
        assert_eq!(r.definitions.len(), 1, "the shared `c`: {r:?}");
        let defs: Vec<expr::Expr> = r
            .definitions
            .iter()
            .map(|(_, t)| expr::parse(t, &Q, Allowed::Definition).unwrap())
            .collect();
        struct D<'a>(&'a Rendered);
        impl Names for D<'_> {
            fn parameter(&self, _: &str) -> Option<usize> {
                None
            }
            fn displacement(&self, n: &str) -> Option<usize> {
                Q.displacement(n)
            }
            fn bond(&self, _: &str) -> Option<usize> {
                None
            }
            fn definition(&self, n: &str) -> Option<usize> {
                self.0.definitions.iter().position(|d| d.0 == n)
            }
        }
        let e = expr::parse(&r.outputs[0], &D(&r), Allowed::Modulus).unwrap();
        for (q1, q2) in [(0.3, -1.2), (2.0, 0.7), (-3.1, 1e-3)] {
            let k1 = defs[0].eval(&|s| match s {
                Symbol::Displacement(0) => q1,
                Symbol::Displacement(1) => q2,
                _ => f64::NAN,
            });
            let v = e.eval(&|s| match s {
                Symbol::Displacement(0) => q1,
                Symbol::Displacement(1) => q2,
                Symbol::Definition(0) => k1,
                _ => f64::NAN,
            });
            assert_eq!(
                v.to_bits(),
                f(q1, q2).to_bits(),
                "{} at {q1}, {q2}",
                r.outputs[0]
            );
        }
    }

    #[test]
    fn exact_identities_fold_and_labels_name_definitions() {
        let r = session(|| {
            let q = Term::name("q");
            let one = Term::from(1.0);
            let zero = Term::from(0.0);
            let a = (q * one + zero) * Term::from(2.0);
            let b = (q.sin() * zero + q.cos()).label(|| "c_q".into());
            let c = -(-(a * b));
            assert_eq!((Term::from(2.0) * Term::from(3.0)).constant(), Some(6.0));
            render(&[a, c, b], &mut |l| l.unwrap_or("k").to_owned())
        });
        // `a` is shared (an output and a factor of `c`): a definition.
        assert_eq!(r.outputs, ["k", "k * c_q", "c_q"]);
        let defs: Vec<(&str, &str)> = r
            .definitions
            .iter()
            .map(|(n, t)| (n.as_str(), t.as_str()))
            .collect();
        assert_eq!(defs, [("k", "q * 2.0"), ("c_q", "cos(q)")]);
    }

    #[test]
    fn deep_expressions_are_cut_into_definitions_within_the_file_s_limits() {
        let r = session(|| {
            let mut x = Term::name("q");
            for k in 0..500 {
                x = (x * Term::from(1.5) + Term::from(k as f64)).sin();
            }
            let mut n = 0;
            render(&[x], &mut |_| {
                n += 1;
                format!("k{n}")
            })
        });
        assert!(!r.definitions.is_empty());
        for (_, t) in &r.definitions {
            expr::parse(t, &AnyDef, Allowed::Definition).unwrap();
        }
        struct AnyDef;
        impl Names for AnyDef {
            fn parameter(&self, _: &str) -> Option<usize> {
                None
            }
            fn displacement(&self, n: &str) -> Option<usize> {
                (n == "q").then_some(0)
            }
            fn bond(&self, _: &str) -> Option<usize> {
                None
            }
            fn definition(&self, n: &str) -> Option<usize> {
                n.strip_prefix('k').and_then(|k| k.parse().ok())
            }
        }
    }
}

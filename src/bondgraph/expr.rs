//! Expressions in model files: `"l2 * cos(theta1 + theta2)"`, `"m2 * g"`.
//!
//! Grammar (usual precedence; `^` binds tighter than unary minus and
//! associates to the right, so `-x^2` is `-(x^2)` and `2^3^2` is `2^9`):
//!
//! ```text
//! expr    = term { ("+" | "-") term }
//! term    = unary { ("*" | "/") unary }
//! unary   = "-" unary | power
//! power   = atom [ "^" unary ]
//! atom    = number | name | call | "(" expr ")"
//! call    = function "(" expr { "," expr } ")"
//!         | ("flow" | "effort") "(" bond ")"
//! ```
//!
//! Functions: `sin cos tan exp log sqrt abs` of one argument, `atan2 min
//! max` of two. A name is letters, digits, `_` and `.`, not starting with a
//! digit or a dot: a parameter, `t` (time), a displacement, or (as the
//! argument of `flow` or `effort`) a bond. What a name may be depends on
//! where the expression stands ([`Allowed`]): a value or a parameter is a
//! constant (parameters only), a modulus may read time, displacements and
//! bond signals.
//!
//! An expression is parsed once into an [`Expr`] whose names are resolved
//! to [`Symbol`]s, then evaluated over any [`Scalar`]: `f64` for constants,
//! [`Dual`] for moduli, so a modulus's rate along the motion is exact (no
//! finite differences). Errors carry the byte offset in the expression text
//! ([`ExprError`]); the model file turns it into a line and column. Cost:
//! parsing and resolving are linear in the text; evaluation is linear in
//! the number of nodes, and the nesting depth is bounded
//! ([`MAX_DEPTH`]) so no input can overflow the stack.

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::dual::Dual;

/// Deepest nesting of parentheses, calls and unary minus accepted: an
/// expression is a line of a model file, not a program.
pub const MAX_DEPTH: usize = 64;

/// Longest expression accepted, bytes.
pub const MAX_LEN: usize = 64 << 10;

/// The operations the compiler can trace into its program (and a symbolic
/// number can write out): arithmetic, sine and cosine. An expression that
/// uses only these ([`Expr::traceable`]) is evaluated over any such number
/// by [`Expr::eval_traced`].
pub trait Traceable:
    Copy
    + From<f64>
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// The name to write this value under, for a number that writes itself
    /// out ([`Term`](super::symbolic::Term)); every other number ignores it
    /// (and never calls `name`).
    fn label(self, _name: impl FnOnce() -> String) -> Self {
        self
    }
}

/// A number type every expression is evaluated over.
pub trait Scalar: Traceable {
    /// The value part (for a dual number, without its derivative).
    fn value(self) -> f64;
    /// Tangent.
    fn tan(self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Absolute value (derivative `sign(x)`, 0 at 0).
    fn abs(self) -> Self;
    /// `atan2(self, x)`.
    fn atan2(self, x: Self) -> Self;
    /// `self^e`: an integer power when `e` is a constant integer (any base),
    /// else `exp(e ln self)`.
    fn pow(self, e: Self) -> Self;
}

impl Traceable for f64 {
    fn sin(self) -> f64 {
        f64::sin(self)
    }
    fn cos(self) -> f64 {
        f64::cos(self)
    }
}

impl Traceable for Dual {
    fn sin(self) -> Dual {
        Dual::sin(self)
    }
    fn cos(self) -> Dual {
        Dual::cos(self)
    }
}

impl Traceable for super::trace::Sym {
    fn sin(self) -> Self {
        super::trace::Sym::sin(self)
    }
    fn cos(self) -> Self {
        super::trace::Sym::cos(self)
    }
}

impl Scalar for f64 {
    fn value(self) -> f64 {
        self
    }
    fn tan(self) -> f64 {
        f64::tan(self)
    }
    fn exp(self) -> f64 {
        f64::exp(self)
    }
    fn ln(self) -> f64 {
        f64::ln(self)
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    fn abs(self) -> f64 {
        f64::abs(self)
    }
    fn atan2(self, x: f64) -> f64 {
        f64::atan2(self, x)
    }
    fn pow(self, e: f64) -> f64 {
        match integer(e) {
            Some(n) => self.powi(n),
            None => self.powf(e),
        }
    }
}

/// Largest integer exponent traced as a product of factors.
pub const MAX_TRACED_POWER: i32 = 8;

/// The exponent of a power the compiler traces: a written integer (or its
/// negation) of at most [`MAX_TRACED_POWER`] in size.
fn traced_power(e: &Expr) -> Option<i32> {
    let v = match e {
        Expr::Num(v) => *v,
        Expr::Neg(a) => match **a {
            Expr::Num(v) => -v,
            _ => return None,
        },
        _ => return None,
    };
    integer(v).filter(|n| n.abs() <= MAX_TRACED_POWER)
}

/// `e` as an `i32` when it is one exactly.
fn integer(e: f64) -> Option<i32> {
    (e.fract() == 0.0 && e.abs() <= 1e6).then_some(e as i32)
}

impl Scalar for Dual {
    fn value(self) -> f64 {
        self.v
    }
    fn tan(self) -> Dual {
        let t = self.v.tan();
        Dual::new(t, self.d * (1.0 + t * t))
    }
    fn exp(self) -> Dual {
        Dual::exp(self)
    }
    fn ln(self) -> Dual {
        Dual::new(self.v.ln(), self.d / self.v)
    }
    fn sqrt(self) -> Dual {
        Dual::sqrt(self)
    }
    fn abs(self) -> Dual {
        let s = if self.v > 0.0 {
            1.0
        } else if self.v < 0.0 {
            -1.0
        } else {
            0.0
        };
        Dual::new(self.v.abs(), s * self.d)
    }
    fn atan2(self, x: Dual) -> Dual {
        // d atan2(y, x) = (x dy - y dx) / (x^2 + y^2).
        let r2 = x.v * x.v + self.v * self.v;
        Dual::new(self.v.atan2(x.v), (x.v * self.d - self.v * x.d) / r2)
    }
    fn pow(self, e: Dual) -> Dual {
        match (e.d == 0.0).then(|| integer(e.v)).flatten() {
            Some(n) => Dual::powi(self, n),
            None => Scalar::exp(e * Scalar::ln(self)),
        }
    }
}

/// Whether `name` is a function of the expression language (a function's
/// name cannot be a definition's).
pub fn is_function(name: &str) -> bool {
    Func::ALL.iter().any(|(f, _)| *f == name) || name == "flow" || name == "effort"
}

/// A function of an expression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Func {
    /// Sine.
    Sin,
    /// Cosine.
    Cos,
    /// Tangent.
    Tan,
    /// Exponential.
    Exp,
    /// Natural logarithm.
    Log,
    /// Square root.
    Sqrt,
    /// Absolute value.
    Abs,
    /// Two-argument arctangent, `atan2(y, x)`.
    Atan2,
    /// The smaller of two.
    Min,
    /// The larger of two.
    Max,
}

impl Func {
    const ALL: [(&'static str, Func); 10] = [
        ("sin", Func::Sin),
        ("cos", Func::Cos),
        ("tan", Func::Tan),
        ("exp", Func::Exp),
        ("log", Func::Log),
        ("sqrt", Func::Sqrt),
        ("abs", Func::Abs),
        ("atan2", Func::Atan2),
        ("min", Func::Min),
        ("max", Func::Max),
    ];

    /// The function's name as written.
    pub fn name(self) -> &'static str {
        Func::ALL
            .iter()
            .find(|(_, f)| *f == self)
            .map_or("?", |(n, _)| n)
    }

    fn arity(self) -> usize {
        match self {
            Func::Atan2 | Func::Min | Func::Max => 2,
            _ => 1,
        }
    }
}

/// What a name in an expression stands for, once resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Symbol {
    /// Parameter `k` (a number fixed when the file is read).
    Parameter(usize),
    /// Time.
    Time,
    /// Displacement `k` of the model (value and rate).
    Displacement(usize),
    /// The flow of bond `k` (value only).
    Flow(usize),
    /// The effort of bond `k` (value only).
    Effort(usize),
    /// Definition `k` of the model (a named expression over time and
    /// displacements: value and rate).
    Definition(usize),
}

/// A binary operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`.
    Add,
    /// `-`.
    Sub,
    /// `*`.
    Mul,
    /// `/`.
    Div,
    /// `^`.
    Pow,
}

/// A parsed, resolved expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A number.
    Num(f64),
    /// A name, resolved.
    Sym(Symbol),
    /// `-a`.
    Neg(Box<Expr>),
    /// `a op b`.
    Bin(BinOp, Box<Expr>, Box<Expr>),
    /// `f(args)`.
    Call(Func, Vec<Expr>),
}

/// Why an expression cannot be used, with the byte offset in its text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct ExprError {
    /// Byte offset in the expression text.
    pub offset: usize,
    /// What is wrong.
    pub message: String,
}

/// What names may stand for where an expression is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Allowed {
    /// A constant: parameters only (element values, parameters).
    Constant,
    /// A modulus: parameters, time, displacements, definitions, bond
    /// signals.
    Modulus,
    /// A definition: parameters, time, displacements and other definitions
    /// (no bond signals: a definition is shared by the moduli that read it,
    /// computed once per evaluation before any bond signal is known).
    Definition,
}

/// Looks up names while an expression is resolved.
pub trait Names {
    /// A parameter by name.
    fn parameter(&self, name: &str) -> Option<usize>;
    /// A displacement by name.
    fn displacement(&self, name: &str) -> Option<usize>;
    /// A bond by name.
    fn bond(&self, name: &str) -> Option<usize>;
    /// A definition by name.
    fn definition(&self, _name: &str) -> Option<usize> {
        None
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Num(f64),
    Name(String),
    Op(char),
}

fn tokens(text: &str) -> Result<Vec<(usize, Token)>, ExprError> {
    let err = |offset: usize, message: String| ExprError { offset, message };
    if text.len() > MAX_LEN {
        return Err(err(
            0,
            format!(
                "the expression is {} bytes, longer than the {MAX_LEN}-byte limit",
                text.len()
            ),
        ));
    }
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c.is_ascii_whitespace() {
            i += 1;
        } else if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
                i += 1;
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let save = i;
                i += 1;
                if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
                    i += 1;
                }
                if i < b.len() && b[i].is_ascii_digit() {
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                } else {
                    i = save;
                }
            }
            let s = &text[start..i];
            let v: f64 = s
                .parse()
                .map_err(|_| err(start, format!("`{s}` is not a number")))?;
            out.push((start, Token::Num(v)));
        } else if c.is_ascii_alphabetic() || c == b'_' {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'.') {
                i += 1;
            }
            out.push((start, Token::Name(text[start..i].to_owned())));
        } else if b"+-*/^(),".contains(&c) {
            out.push((i, Token::Op(c as char)));
            i += 1;
        } else {
            let ch = text[i..].chars().next().unwrap_or('?');
            return Err(err(i, format!("unexpected character `{ch}`")));
        }
    }
    Ok(out)
}

struct Parser<'a> {
    tokens: Vec<(usize, Token)>,
    pos: usize,
    end: usize,
    names: &'a dyn Names,
    allowed: Allowed,
    depth: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.pos).map(|t| &t.1)
    }
    fn offset(&self) -> usize {
        self.tokens.get(self.pos).map_or(self.end, |t| t.0)
    }
    fn err<T>(&self, offset: usize, message: impl Into<String>) -> Result<T, ExprError> {
        Err(ExprError {
            offset,
            message: message.into(),
        })
    }
    fn eat(&mut self, c: char) -> bool {
        if self.peek() == Some(&Token::Op(c)) {
            self.pos += 1;
            true
        } else {
            false
        }
    }
    fn expect(&mut self, c: char, what: &str) -> Result<(), ExprError> {
        if self.eat(c) {
            Ok(())
        } else {
            let found = match self.peek() {
                None => "the end".to_owned(),
                Some(Token::Num(v)) => format!("`{v}`"),
                Some(Token::Name(n)) => format!("`{n}`"),
                Some(Token::Op(o)) => format!("`{o}`"),
            };
            self.err(self.offset(), format!("expected {what}, found {found}"))
        }
    }
    fn deeper(&mut self) -> Result<(), ExprError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return self.err(
                self.offset(),
                format!("the expression nests deeper than {MAX_DEPTH} levels"),
            );
        }
        Ok(())
    }

    fn expr(&mut self) -> Result<Expr, ExprError> {
        let mut a = self.term()?;
        loop {
            let op = if self.eat('+') {
                BinOp::Add
            } else if self.eat('-') {
                BinOp::Sub
            } else {
                return Ok(a);
            };
            let b = self.term()?;
            a = Expr::Bin(op, Box::new(a), Box::new(b));
        }
    }
    fn term(&mut self) -> Result<Expr, ExprError> {
        let mut a = self.unary()?;
        loop {
            let op = if self.eat('*') {
                BinOp::Mul
            } else if self.eat('/') {
                BinOp::Div
            } else {
                return Ok(a);
            };
            let b = self.unary()?;
            a = Expr::Bin(op, Box::new(a), Box::new(b));
        }
    }
    fn unary(&mut self) -> Result<Expr, ExprError> {
        if self.eat('-') {
            self.deeper()?;
            let a = self.unary()?;
            self.depth -= 1;
            return Ok(Expr::Neg(Box::new(a)));
        }
        self.power()
    }
    fn power(&mut self) -> Result<Expr, ExprError> {
        let a = self.atom()?;
        if self.eat('^') {
            self.deeper()?;
            let b = self.unary()?;
            self.depth -= 1;
            return Ok(Expr::Bin(BinOp::Pow, Box::new(a), Box::new(b)));
        }
        Ok(a)
    }
    fn atom(&mut self) -> Result<Expr, ExprError> {
        let at = self.offset();
        match self.tokens.get(self.pos).map(|t| t.1.clone()) {
            None => self.err(at, "the expression ends where a value is expected"),
            Some(Token::Num(v)) => {
                self.pos += 1;
                Ok(Expr::Num(v))
            }
            Some(Token::Op('(')) => {
                self.pos += 1;
                self.deeper()?;
                let e = self.expr()?;
                self.depth -= 1;
                self.expect(')', "`)`")?;
                Ok(e)
            }
            Some(Token::Op(o)) => self.err(at, format!("`{o}` where a value is expected")),
            Some(Token::Name(n)) => {
                self.pos += 1;
                if self.peek() == Some(&Token::Op('(')) {
                    self.pos += 1;
                    self.deeper()?;
                    let e = self.call(&n, at)?;
                    self.depth -= 1;
                    Ok(e)
                } else {
                    self.name(&n, at).map(Expr::Sym)
                }
            }
        }
    }
    fn call(&mut self, f: &str, at: usize) -> Result<Expr, ExprError> {
        if f == "flow" || f == "effort" {
            let arg_at = self.offset();
            let bond = match self.tokens.get(self.pos).map(|t| t.1.clone()) {
                Some(Token::Name(b)) => b,
                _ => return self.err(arg_at, format!("`{f}(...)` takes the name of a bond")),
            };
            self.pos += 1;
            self.expect(')', &format!("`)` after the bond of `{f}`"))?;
            if self.allowed == Allowed::Constant {
                return self.err(
                    at,
                    format!("`{f}({bond})` reads a bond signal: a value here is a constant (parameters only)"),
                );
            }
            if self.allowed == Allowed::Definition {
                return self.err(
                    at,
                    format!("`{f}({bond})` reads a bond signal: a definition may read parameters, `t`, displacements and other definitions (a modulus may read bond signals)"),
                );
            }
            let k = self
                .names
                .bond(&bond)
                .ok_or(())
                .or_else(|()| self.err(arg_at, format!("unknown bond `{bond}`")))?;
            return Ok(Expr::Sym(if f == "flow" {
                Symbol::Flow(k)
            } else {
                Symbol::Effort(k)
            }));
        }
        let Some(func) = Func::ALL.iter().find(|(n, _)| *n == f).map(|x| x.1) else {
            return self.err(
                at,
                format!(
                    "unknown function `{f}` (sin cos tan exp log sqrt abs atan2 min max, flow and effort of a bond)"
                ),
            );
        };
        let mut args = vec![self.expr()?];
        while self.eat(',') {
            args.push(self.expr()?);
        }
        self.expect(')', &format!("`,` or `)` in the arguments of `{f}`"))?;
        if args.len() != func.arity() {
            return self.err(
                at,
                format!(
                    "`{f}` takes {} argument{}, got {}",
                    func.arity(),
                    if func.arity() == 1 { "" } else { "s" },
                    args.len()
                ),
            );
        }
        Ok(Expr::Call(func, args))
    }
    fn name(&self, n: &str, at: usize) -> Result<Symbol, ExprError> {
        if let Some(k) = self.names.parameter(n) {
            return Ok(Symbol::Parameter(k));
        }
        let constant = self.allowed == Allowed::Constant;
        if n == "t" {
            return if constant {
                self.err(
                    at,
                    "`t` (time) in a constant: a value here may use parameters only",
                )
            } else {
                Ok(Symbol::Time)
            };
        }
        if let Some(k) = self.names.displacement(n) {
            return if constant {
                self.err(
                    at,
                    format!("`{n}` is a displacement: a value here is a constant (parameters only); a modulus may read it"),
                )
            } else {
                Ok(Symbol::Displacement(k))
            };
        }
        if let Some(k) = self.names.definition(n) {
            return if constant {
                self.err(
                    at,
                    format!("`{n}` is a definition: a value here is a constant (parameters only); a modulus may read it"),
                )
            } else {
                Ok(Symbol::Definition(k))
            };
        }
        if self.names.bond(n).is_some() {
            return self.err(
                at,
                format!("`{n}` is a bond: write `flow({n})` or `effort({n})`"),
            );
        }
        if Func::ALL.iter().any(|(f, _)| *f == n) || n == "flow" || n == "effort" {
            return self.err(at, format!("`{n}` is a function: write `{n}(...)`"));
        }
        self.err(
            at,
            match self.allowed {
                Allowed::Constant => {
                    format!("unknown parameter `{n}` (a value here may use parameters only)")
                }
                Allowed::Definition => format!(
                    "unknown name `{n}` (a definition may use parameters, `t`, displacements and definitions)"
                ),
                Allowed::Modulus => format!(
                    "unknown name `{n}` (a modulus may use parameters, `t`, displacements, definitions and `flow(bond)`, `effort(bond)`)"
                ),
            },
        )
    }
}

/// Parses `text` and resolves its names through `names`, as `allowed` says.
pub fn parse(text: &str, names: &dyn Names, allowed: Allowed) -> Result<Expr, ExprError> {
    let tokens = tokens(text)?;
    if tokens.is_empty() {
        return Err(ExprError {
            offset: 0,
            message: "the expression is empty".into(),
        });
    }
    let mut p = Parser {
        tokens,
        pos: 0,
        end: text.len(),
        names,
        allowed,
        depth: 0,
    };
    let e = p.expr()?;
    if p.pos < p.tokens.len() {
        let at = p.offset();
        return p.err(at, "unexpected text after the end of the expression");
    }
    Ok(e)
}

/// Where a value came out not finite: the operation and its operand.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what}")]
pub struct DomainError {
    /// What went wrong, e.g. "division by zero" or "log of -2".
    pub what: String,
}

impl Expr {
    /// The value over any scalar, each symbol's value from `env`.
    pub fn eval<T: Scalar>(&self, env: &dyn Fn(Symbol) -> T) -> T {
        match self {
            Expr::Num(v) => T::from(*v),
            Expr::Sym(s) => env(*s),
            Expr::Neg(a) => -a.eval(env),
            Expr::Bin(op, a, b) => {
                let (a, b) = (a.eval(env), b.eval(env));
                match op {
                    BinOp::Add => a + b,
                    BinOp::Sub => a - b,
                    BinOp::Mul => a * b,
                    BinOp::Div => a / b,
                    BinOp::Pow => a.pow(b),
                }
            }
            Expr::Call(f, args) => {
                let x = args[0].eval(env);
                match f {
                    Func::Sin => x.sin(),
                    Func::Cos => x.cos(),
                    Func::Tan => x.tan(),
                    Func::Exp => x.exp(),
                    Func::Log => x.ln(),
                    Func::Sqrt => x.sqrt(),
                    Func::Abs => x.abs(),
                    Func::Atan2 => x.atan2(args[1].eval(env)),
                    Func::Min => {
                        let y = args[1].eval(env);
                        if y.value() < x.value() { y } else { x }
                    }
                    Func::Max => {
                        let y = args[1].eval(env);
                        if y.value() > x.value() { y } else { x }
                    }
                }
            }
        }
    }

    /// Whether the expression uses only what [`Traceable`] numbers have:
    /// numbers, names, `+ - * /`, unary minus, `sin`, `cos`, and `^` with
    /// a constant integer exponent of at most [`MAX_TRACED_POWER`].
    pub fn traceable(&self) -> bool {
        match self {
            Expr::Num(_) | Expr::Sym(_) => true,
            Expr::Neg(a) => a.traceable(),
            Expr::Bin(BinOp::Pow, a, b) => a.traceable() && traced_power(b).is_some(),
            Expr::Bin(_, a, b) => a.traceable() && b.traceable(),
            Expr::Call(Func::Sin | Func::Cos, args) => args[0].traceable(),
            Expr::Call(..) => false,
        }
    }

    /// The value over a [`Traceable`] number (a traced one, for the
    /// compiler), or `None` where the expression uses more
    /// ([`Expr::traceable`] is false). An integer power is a product of
    /// factors, so it agrees with [`Expr::eval`]'s to round-off, not bits.
    pub fn eval_traced<T: Traceable>(&self, env: &dyn Fn(Symbol) -> T) -> Option<T> {
        Some(match self {
            Expr::Num(v) => T::from(*v),
            Expr::Sym(s) => env(*s),
            Expr::Neg(a) => -a.eval_traced(env)?,
            Expr::Bin(BinOp::Pow, a, b) => {
                let n = traced_power(b)?;
                let x = a.eval_traced(env)?;
                let mut p = T::from(1.0);
                for _ in 0..n.unsigned_abs() {
                    p = p * x;
                }
                if n < 0 { T::from(1.0) / p } else { p }
            }
            Expr::Bin(op, a, b) => {
                let (a, b) = (a.eval_traced(env)?, b.eval_traced(env)?);
                match op {
                    BinOp::Add => a + b,
                    BinOp::Sub => a - b,
                    BinOp::Mul => a * b,
                    BinOp::Div => a / b,
                    BinOp::Pow => unreachable!("handled above"),
                }
            }
            Expr::Call(Func::Sin, args) => args[0].eval_traced(env)?.sin(),
            Expr::Call(Func::Cos, args) => args[0].eval_traced(env)?.cos(),
            Expr::Call(..) => return None,
        })
    }

    /// The value in f64, or the first operation whose result is not finite
    /// from finite operands: a division by zero, a log or square root of a
    /// negative number, an overflow. For messages after a run goes wrong.
    pub fn eval_checked(&self, env: &dyn Fn(Symbol) -> f64) -> Result<f64, DomainError> {
        let fail = |what: String| Err(DomainError { what });
        let v = match self {
            Expr::Num(v) => *v,
            Expr::Sym(s) => env(*s),
            Expr::Neg(a) => -a.eval_checked(env)?,
            Expr::Bin(op, a, b) => {
                let (x, y) = (a.eval_checked(env)?, b.eval_checked(env)?);
                let v = match op {
                    BinOp::Add => x + y,
                    BinOp::Sub => x - y,
                    BinOp::Mul => x * y,
                    BinOp::Div if y == 0.0 => return fail(format!("division of {x} by zero")),
                    BinOp::Div => x / y,
                    BinOp::Pow => x.pow(y),
                };
                if !v.is_finite() && x.is_finite() && y.is_finite() {
                    return fail(format!("{x} {} {y} is {v}", op_symbol(*op)));
                }
                v
            }
            Expr::Call(f, args) => {
                let x = args[0].eval_checked(env)?;
                let y = args.get(1).map(|a| a.eval_checked(env)).transpose()?;
                match (f, y) {
                    (Func::Log, _) if x <= 0.0 => return fail(format!("log of {x}")),
                    (Func::Sqrt, _) if x < 0.0 => return fail(format!("sqrt of {x}")),
                    _ => {}
                }
                let v = self.eval(&|s| env(s));
                if !v.is_finite() && x.is_finite() && y.is_none_or(f64::is_finite) {
                    return fail(format!("{}({x}) is {v}", f.name()));
                }
                v
            }
        };
        Ok(v)
    }

    /// Whether the expression reads any symbol `pred` accepts.
    pub fn reads(&self, pred: &dyn Fn(Symbol) -> bool) -> bool {
        match self {
            Expr::Num(_) => false,
            Expr::Sym(s) => pred(*s),
            Expr::Neg(a) => a.reads(pred),
            Expr::Bin(_, a, b) => a.reads(pred) || b.reads(pred),
            Expr::Call(_, args) => args.iter().any(|a| a.reads(pred)),
        }
    }

    /// Every symbol read, in the order met (with repeats).
    pub fn symbols(&self, out: &mut Vec<Symbol>) {
        match self {
            Expr::Num(_) => {}
            Expr::Sym(s) => out.push(*s),
            Expr::Neg(a) => a.symbols(out),
            Expr::Bin(_, a, b) => {
                a.symbols(out);
                b.symbols(out);
            }
            Expr::Call(_, args) => args.iter().for_each(|a| a.symbols(out)),
        }
    }
}

fn op_symbol(op: BinOp) -> &'static str {
    match op {
        BinOp::Add => "+",
        BinOp::Sub => "-",
        BinOp::Mul => "*",
        BinOp::Div => "/",
        BinOp::Pow => "^",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct N;
    impl Names for N {
        fn parameter(&self, n: &str) -> Option<usize> {
            ["a", "b", "rod6.mass"].iter().position(|x| *x == n)
        }
        fn displacement(&self, n: &str) -> Option<usize> {
            ["theta1", "theta2"].iter().position(|x| *x == n)
        }
        fn bond(&self, n: &str) -> Option<usize> {
            ["b1", "b2"].iter().position(|x| *x == n)
        }
    }

    fn value(text: &str) -> f64 {
        let e = parse(text, &N, Allowed::Modulus).unwrap();
        e.eval(&|s| match s {
            Symbol::Parameter(k) => [2.0, 3.0, 0.11][k],
            Symbol::Time => 0.5,
            Symbol::Displacement(k) => [0.3, -0.2][k],
            Symbol::Flow(k) | Symbol::Effort(k) => [10.0, 20.0][k],
            Symbol::Definition(_) => f64::NAN,
        })
    }

    fn error(text: &str, allowed: Allowed) -> ExprError {
        parse(text, &N, allowed).unwrap_err()
    }

    #[test]
    fn precedence_and_associativity_are_the_usual_ones() {
        assert_eq!(value("1 + 2 * 3"), 7.0);
        assert_eq!(value("(1 + 2) * 3"), 9.0);
        assert_eq!(value("2 ^ 3 ^ 2"), 512.0);
        assert_eq!(value("-2 ^ 2"), -4.0);
        assert_eq!(value("8 / 4 / 2"), 1.0);
        assert_eq!(value("1 - 2 - 3"), -4.0);
        assert_eq!(value("2 * -3"), -6.0);
        assert_eq!(value("1.5e3 + .5"), 1500.5);
        assert_eq!(value("a * rod6.mass"), 2.0 * 0.11);
    }

    #[test]
    fn functions_names_and_signals_evaluate() {
        let c = 0.3f64.cos() * 3.0 + (0.3f64 - 0.2).sin();
        assert_eq!(value("b * cos(theta1) + sin(theta1 + theta2)"), c);
        assert_eq!(value("atan2(1, -1)"), 1f64.atan2(-1.0));
        assert_eq!(value("min(a, b) + max(a, b)"), 5.0);
        assert_eq!(value("sqrt(16) + abs(-2) + log(exp(1)) + tan(0)"), 7.0);
        assert_eq!(value("t * flow(b1) + effort(b2)"), 25.0);
    }

    #[test]
    fn a_modulus_rate_is_exact_through_every_function() {
        // d/dt of each at theta1 = 0.3 moving at 2 rad/s, against the
        // derivative written by hand.
        let q = 0.3f64;
        for (text, dv) in [
            ("sin(theta1)", 2.0 * q.cos()),
            ("tan(theta1)", 2.0 / (q.cos() * q.cos())),
            ("log(theta1)", 2.0 / q),
            ("sqrt(theta1)", 1.0 / q.sqrt()),
            ("abs(-theta1)", 2.0),
            ("theta1 ^ 3", 3.0 * q * q * 2.0),
            ("2 ^ theta1", 2f64.powf(q) * 2f64.ln() * 2.0),
            ("atan2(theta1, 1)", 2.0 / (1.0 + q * q)),
            ("exp(2 * theta1)", 4.0 * (2.0 * q).exp()),
        ] {
            let e = parse(text, &N, Allowed::Modulus).unwrap();
            let d = e.eval(&|s| match s {
                Symbol::Displacement(0) => Dual::new(q, 2.0),
                _ => Dual::constant(0.0),
            });
            assert!(
                (d.d - dv).abs() <= 1e-14 * dv.abs().max(1.0),
                "{text}: {} vs {dv}",
                d.d
            );
        }
    }

    #[test]
    fn errors_name_what_is_wrong_and_where() {
        let e = error("a * nope", Allowed::Modulus);
        assert_eq!(e.offset, 4);
        assert!(e.message.contains("unknown name `nope`"), "{e}");
        let e = error("a +", Allowed::Modulus);
        assert_eq!(e.offset, 3);
        assert!(e.message.contains("ends where a value"), "{e}");
        assert!(
            error("(a", Allowed::Modulus)
                .message
                .contains("expected `)`")
        );
        assert!(
            error("a b", Allowed::Modulus)
                .message
                .contains("after the end")
        );
        assert!(
            error("sin(a, b)", Allowed::Modulus)
                .message
                .contains("takes 1 argument, got 2")
        );
        assert!(
            error("atan2(a)", Allowed::Modulus)
                .message
                .contains("takes 2 arguments")
        );
        assert!(
            error("foo(a)", Allowed::Modulus)
                .message
                .contains("unknown function `foo`")
        );
        assert!(
            error("sin", Allowed::Modulus)
                .message
                .contains("is a function")
        );
        assert!(
            error("b1 * 2", Allowed::Modulus)
                .message
                .contains("write `flow(b1)`")
        );
        assert!(
            error("flow(a)", Allowed::Modulus)
                .message
                .contains("unknown bond `a`")
        );
        assert!(error("", Allowed::Modulus).message.contains("empty"));
        assert!(
            error("a $ b", Allowed::Modulus)
                .message
                .contains("unexpected character `$`")
        );
        // Type misuse: a constant reads no time, displacement or signal.
        assert!(
            error("a * t", Allowed::Constant)
                .message
                .contains("`t` (time) in a constant")
        );
        assert!(
            error("cos(theta1)", Allowed::Constant)
                .message
                .contains("is a displacement")
        );
        assert!(
            error("flow(b1)", Allowed::Constant)
                .message
                .contains("reads a bond signal")
        );
    }

    #[test]
    fn nesting_is_bounded_at_its_limit() {
        let ok = format!("{}1{}", "(".repeat(MAX_DEPTH), ")".repeat(MAX_DEPTH));
        assert_eq!(value(&ok), 1.0);
        let deep = format!(
            "{}1{}",
            "(".repeat(MAX_DEPTH + 1),
            ")".repeat(MAX_DEPTH + 1)
        );
        assert!(
            error(&deep, Allowed::Modulus)
                .message
                .contains("deeper than 64")
        );
        let minus = format!("{}1", "-".repeat(10_000));
        assert!(
            error(&minus, Allowed::Modulus)
                .message
                .contains("deeper than 64")
        );
        let long = "1+".repeat(MAX_LEN);
        assert!(error(&long, Allowed::Modulus).message.contains("limit"));
    }

    #[test]
    fn domain_errors_are_named() {
        let e = parse("a / (b - 3)", &N, Allowed::Constant).unwrap();
        let env = |s: Symbol| match s {
            Symbol::Parameter(k) => [2.0, 3.0, 0.0][k],
            _ => 0.0,
        };
        assert!(
            e.eval_checked(&env)
                .unwrap_err()
                .what
                .contains("division of 2 by zero")
        );
        let e = parse("log(a - b)", &N, Allowed::Constant).unwrap();
        assert!(e.eval_checked(&env).unwrap_err().what.contains("log of -1"));
        let e = parse("sqrt(a - b) + 1", &N, Allowed::Constant).unwrap();
        assert!(
            e.eval_checked(&env)
                .unwrap_err()
                .what
                .contains("sqrt of -1")
        );
        let e = parse("exp(1000 * a)", &N, Allowed::Constant).unwrap();
        assert!(
            e.eval_checked(&env)
                .unwrap_err()
                .what
                .contains("exp(2000) is inf")
        );
    }
}

//! The bond-graph model file (TOML), so a model can be edited without
//! recompiling.
//!
//! ```toml
//! [parameters]            # optional: named numbers, used by name in `value`
//! Rm = 2.3
//!
//! [[input]]               # optional: external inputs, set for each step
//! name = "u"
//!
//! [[element]]
//! name = "V"
//! kind = "Se"             # Se Sf R C I TF GY MTF MGY 0 1
//! input = "u"             # Se/Sf: an input, `value = 12.0` for a constant, or a
//!                         # waveform: signal = { fn = "step", at = 0.1, after = 12.0 }
//!                         # (step, ramp, sine, table: see `docs/model-file.md`)
//!
//! [[element]]
//! name = "Ra"
//! kind = "R"
//! value = "Rm"            # a number, or a parameter's name; or for R, C, I a
//!                         # nonlinear law: law = { poly = [k, 0, a] } is
//!                         # k x + a x^3, `odd = true` uses x |x|^n
//!
//! [[element]]             # MTF/MGY modulus: an expression over parameters, t,
//! name = "arm"            # displacements, definitions, flow(bond), effort(bond)
//! kind = "MTF"
//! modulus = "0.5 * cos(theta)"   # or the table { fn = "cos", of = "theta", gain = 0.5 }
//!
//! [definitions]           # optional: named expressions over parameters, t,
//! c = "cos(theta)"        # displacements and each other, shared by the moduli
//!
//! [[bond]]                # power is positive from `from` to `to`
//! name = "b1"
//! from = "V"
//! to = "J1"
//! domain = "electrical"   # optional: units (electrical rotational translational hydraulic)
//!
//! [[displacement]]        # a state: the integral of a bond's flow
//! name = "theta"
//! bond = "b5"
//!
//! [initial]               # initial values of states, by state name (default 0)
//! theta = 0.1
//! L = { flow = 2.0 }      # an inertia's flow (p = I f); `{ effort = x }` for a C
//! ```
//!
//! Every name that does not resolve is an error with the file, line and column.
//! `docs/model-file.md` documents the format with worked examples.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Deserialize;
use toml::Spanned;

use super::compile::{CompileError, Model};
use super::dual::Dual;
use super::expr::{self, Allowed, Expr, ExprError, Names, Symbol};
use super::graph::{
    BondGraph, GraphError, Kind, Law, Modulus, ModulusFn, Signal, Source, Variable,
};
use super::simulate::{Domain, System};
use super::trace::Sym;
use super::waveform::Waveform;

/// An error in a model file, with its position where known.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be read.
    #[error("cannot read model file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A syntax or reference error.
    #[error("{path}:{line}:{column}: {message}")]
    At {
        /// The file.
        path: PathBuf,
        /// Line, from 1.
        line: usize,
        /// Column, from 1.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// The graph is valid text but not a valid model.
    #[error("{path}: {message}")]
    Model {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    parameters: HashMap<Spanned<String>, Spanned<Value>>,
    #[serde(default)]
    input: Vec<RawInput>,
    #[serde(default)]
    element: Vec<RawElement>,
    #[serde(default)]
    bond: Vec<RawBond>,
    #[serde(default)]
    displacement: Vec<RawDisplacement>,
    #[serde(default)]
    initial: HashMap<Spanned<String>, Spanned<RawInitial>>,
    #[serde(default)]
    definitions: HashMap<Spanned<String>, Spanned<String>>,
    robot: Option<Spanned<RawRobot>>,
    tolerance: Option<toml::Table>,
}

/// The `[robot]` section: how the model attaches to a robot.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    gravity: Option<Spanned<String>>,
    #[serde(default)]
    joints: std::collections::BTreeMap<Spanned<String>, Spanned<RawJointMap>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJointMap {
    angle: Spanned<String>,
    speed: Spanned<String>,
    command: Spanned<String>,
    current: Option<Spanned<String>>,
}

/// A name in a model file with where it stands, for messages that check it
/// against something the file does not know (a robot).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Located {
    /// The name.
    pub name: String,
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub column: usize,
}

impl std::fmt::Display for Located {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}: `{}`", self.line, self.column, self.name)
    }
}

/// How a model's variables stand for one joint of a robot.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMap {
    /// The robot's joint (a URDF joint name).
    pub joint: Located,
    /// The displacement that is the joint's angle (or position).
    pub angle: Located,
    /// The bond whose flow is the joint's speed and whose effort is the
    /// torque (force) on the link.
    pub speed: Located,
    /// The input that carries the joint's command: a torque (force), or a
    /// supply voltage for a joint with a drive.
    pub command: Located,
    /// For a joint with a drive: the bond whose flow is the motor current.
    pub current: Option<Located>,
}

/// The `[robot]` section: per joint its [`JointMap`], and the parameter
/// that is gravity (bound to the scenario's gravity).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobotMap {
    /// Where the section starts.
    pub line: usize,
    /// The parameter that is the magnitude of gravity, m/s^2.
    pub gravity: Option<Located>,
    /// The joints, in the order of the file.
    pub joints: Vec<JointMap>,
}

/// An initial value: the state itself, or for a linear storage element the
/// flow (an I element's speed or current) or effort (a C element's force or
/// voltage) it starts with.
#[derive(Deserialize)]
#[serde(untagged)]
enum RawInitial {
    State(f64),
    Flow { flow: f64 },
    Effort { effort: f64 },
}

/// A source's waveform, every field optional here so that a missing one
/// is named in the error.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSignal {
    #[serde(rename = "fn")]
    function: Spanned<String>,
    at: Option<f64>,
    before: Option<f64>,
    after: Option<f64>,
    t0: Option<f64>,
    t1: Option<f64>,
    from: Option<f64>,
    to: Option<f64>,
    amplitude: Option<f64>,
    frequency: Option<f64>,
    phase: Option<f64>,
    offset: Option<f64>,
    t: Option<Vec<f64>>,
    v: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    name: Spanned<String>,
}

/// A number, or an expression in a string (a name is an expression).
#[derive(Deserialize)]
#[serde(untagged)]
enum Value {
    Number(f64),
    Expr(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModulus {
    #[serde(rename = "fn")]
    function: String,
    of: Option<String>,
    #[serde(default = "one")]
    gain: f64,
    #[serde(default)]
    phase: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawElement {
    name: Spanned<String>,
    kind: Spanned<String>,
    value: Option<Spanned<Value>>,
    input: Option<Spanned<String>>,
    signal: Option<Spanned<RawSignal>>,
    /// An expression (a string), or the table form `{ fn, of, gain, phase }`.
    modulus: Option<Spanned<toml::Value>>,
    law: Option<Spanned<RawLaw>>,
}

/// A nonlinear law: `phi(x) = sum_k c[k] x^(k+1)` (`odd`: `x |x|^k`, the
/// same sign as `x`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLaw {
    poly: Vec<f64>,
    #[serde(default)]
    odd: bool,
}

/// The polynomial law of a model file: `phi(x) = sum_k c[k] x^(k+1)`, or
/// with `odd`, `sum_k c[k] x |x|^k` (a drag `c f |f|` is `poly = [0, c]`,
/// `odd = true`). Its derivative and stored energy are exact.
#[derive(Debug, Clone, PartialEq)]
pub struct PolynomialLaw {
    /// Coefficients of x, x^2, x^3, ...
    pub coefficients: Vec<f64>,
    /// Odd powers of |x| with the sign of x, instead of plain powers.
    pub odd: bool,
}

impl PolynomialLaw {
    /// `|x|^e` for an odd law, `x^e` otherwise.
    fn pow(&self, x: f64, e: i32) -> f64 {
        if self.odd { x.abs().powi(e) } else { x.powi(e) }
    }
}

impl super::graph::NonlinearLaw for PolynomialLaw {
    fn value(&self, x: f64) -> f64 {
        self.coefficients
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let k = k as i32;
                c * if self.odd {
                    x * self.pow(x, k)
                } else {
                    self.pow(x, k + 1)
                }
            })
            .sum()
    }
    fn derivative(&self, x: f64) -> f64 {
        // d/dx x |x|^k = (k + 1) |x|^k; d/dx x^(k+1) = (k + 1) x^k.
        self.coefficients
            .iter()
            .enumerate()
            .map(|(k, c)| c * (k as f64 + 1.0) * self.pow(x, k as i32))
            .sum()
    }
    fn energy(&self, x: f64) -> f64 {
        // The integral of phi from 0: x^(k+2) / (k+2), or |x|^(k+2) / (k+2).
        self.coefficients
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let e = k as i32 + 2;
                c * self.pow(x, e) / e as f64
            })
            .sum()
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBond {
    name: Spanned<String>,
    from: Spanned<String>,
    to: Spanned<String>,
    domain: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDisplacement {
    name: Spanned<String>,
    bond: Spanned<String>,
}

/// A model read from a file: the compiled model, its initial state, the
/// waveforms of its time-varying sources and the domains of its bonds.
pub struct ModelFile {
    /// The file (as given), for messages.
    pub path: PathBuf,
    /// The compiled model.
    pub model: Model,
    /// The parameters with their values (after overrides), in name order.
    pub parameters: Vec<(String, f64)>,
    /// The parameter values by the index the expressions use.
    pub parameter_values: Vec<f64>,
    /// The parameters the file gives as numbers (not expressions).
    pub number_parameters: Vec<String>,
    /// The moduli written as expressions: the element's name and the
    /// expression, for naming the one that fails during a run.
    pub expressions: Vec<(String, Expr)>,
    /// The `[definitions]`, by the index the expressions use: name and
    /// expression.
    pub definitions: Vec<(String, Expr)>,
    /// The definitions in an order where each reads only those before it.
    pub definition_order: Vec<usize>,
    /// The `[robot]` section, if the file has one.
    pub robot: Option<RobotMap>,
    /// The `[tolerance]` section as it stands, if any (read by the
    /// harness, which knows what a tolerance is).
    pub tolerance: Option<toml::Table>,
    /// Initial state, in the model's state order.
    pub initial: Vec<f64>,
    /// Waveform-driven inputs: (input index, waveform). Each source with a
    /// `signal` drives an input of its own, named `<source>.signal`.
    pub signals: Vec<(usize, Waveform)>,
    /// Each bond's domain (for units), in bond order; `None` where the file
    /// gives none.
    pub domains: Vec<Option<Domain>>,
}

impl ModelFile {
    /// The first expression, definitions first, whose evaluation meets a
    /// division by zero, a log or square root of a negative number or an
    /// overflow, with each name's value from `env` (a definition's from its
    /// own evaluation): what it is (`the definition `c``, `the modulus of
    /// `arm``) and what went wrong. For messages after a run goes wrong.
    pub fn domain_error(&self, env: &dyn Fn(Symbol) -> f64) -> Option<(String, expr::DomainError)> {
        let mut defs = vec![f64::NAN; self.definitions.len()];
        for &k in &self.definition_order {
            let (name, e) = &self.definitions[k];
            let env = |s: Symbol| match s {
                Symbol::Definition(j) => defs[j],
                other => env(other),
            };
            match e.eval_checked(&env) {
                Ok(v) => defs[k] = v,
                Err(d) => return Some((format!("the definition `{name}`"), d)),
            }
        }
        self.expressions.iter().find_map(|(element, e)| {
            e.eval_checked(&|s| match s {
                Symbol::Definition(j) => defs[j],
                other => env(other),
            })
            .err()
            .map(|d| (format!("the modulus of `{element}`"), d))
        })
    }

    /// The model as an ODE system with its waveforms attached (every other
    /// input zero until set).
    pub fn system(&self) -> System<'_> {
        let mut sys = System::new(&self.model);
        for (k, w) in &self.signals {
            sys.drive_input(*k, w.clone());
        }
        sys
    }
}

struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn at(&self, span: std::ops::Range<usize>, message: impl Into<String>) -> FileError {
        let before = &self.text[..span.start.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
        FileError::At {
            path: self.path.to_owned(),
            line,
            column,
            message: message.into(),
        }
    }
    fn graph(&self, span: std::ops::Range<usize>, e: GraphError) -> FileError {
        self.at(span, e.to_string())
    }
    /// An expression's error at its place in the file: the string's span
    /// plus the offset in its text (past the opening quotes).
    fn expr_at(&self, span: std::ops::Range<usize>, e: &ExprError) -> FileError {
        let rest = &self.text[span.start.min(self.text.len())..];
        let quote = if rest.starts_with(r#"""""#) || rest.starts_with("'''") {
            3
        } else {
            1
        };
        let at = (span.start + quote + e.offset).min(span.end.max(span.start));
        self.at(at..at, e.message.clone())
    }
    /// A name with its place.
    fn located(&self, s: &Spanned<String>) -> Located {
        let before = &self.text[..s.span().start.min(self.text.len())];
        Located {
            name: s.get_ref().clone(),
            line: before.matches('\n').count() + 1,
            column: before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1,
        }
    }
    /// The `[robot]` section with every name's place.
    fn robot_map(&self, r: &Spanned<RawRobot>) -> RobotMap {
        let before = &self.text[..r.span().start.min(self.text.len())];
        RobotMap {
            line: before.matches('\n').count() + 1,
            gravity: r.get_ref().gravity.as_ref().map(|g| self.located(g)),
            joints: r
                .get_ref()
                .joints
                .iter()
                .map(|(name, m)| {
                    let m = m.get_ref();
                    JointMap {
                        joint: self.located(name),
                        angle: self.located(&m.angle),
                        speed: self.located(&m.speed),
                        command: self.located(&m.command),
                        current: m.current.as_ref().map(|c| self.located(c)),
                    }
                })
                .collect(),
        }
    }
}

/// Largest model file read, bytes: a model file is kilobytes; the bound
/// keeps a wrong path (`/dev/zero`, a log) from exhausting memory.
pub const MAX_FILE_BYTES: u64 = 4 << 20;

/// Reads (at most [`MAX_FILE_BYTES`]) and compiles a model file.
pub fn load(path: &Path) -> Result<ModelFile, FileError> {
    use std::io::Read as _;
    let io = |source| FileError::Io {
        path: path.to_owned(),
        source,
    };
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_FILE_BYTES + 1).read_to_string(&mut text))
        .map_err(io)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(io(std::io::Error::other(format!(
            "larger than the {MAX_FILE_BYTES}-byte limit for a model file"
        ))));
    }
    parse(&text, path)
}

/// Parses and compiles model text; `path` names it in errors.
pub fn parse(text: &str, path: &Path) -> Result<ModelFile, FileError> {
    parse_with(text, path, &Options::default())
}

/// What [`parse_with`] changes in the model as the file gives it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Options<'a> {
    /// Parameters set to these values before anything that depends on
    /// them is evaluated (each name must be a parameter of the file): how a
    /// harness binds the file's gravity to its own, or a fit tries values.
    pub overrides: &'a [(&'a str, f64)],
}

/// [`parse`] with the model changed as `options` says.
pub fn parse_with(text: &str, path: &Path, options: &Options<'_>) -> Result<ModelFile, FileError> {
    let overrides = options.overrides;
    let cx = Ctx { path, text };
    let raw: RawFile = toml::from_str(text).map_err(|e| {
        let span = e.span().unwrap_or(0..0);
        cx.at(span, e.message().to_owned())
    })?;
    let mut g = BondGraph::new();
    for i in &raw.input {
        g.add_input(i.name.get_ref())
            .map_err(|e| cx.graph(i.name.span(), e))?;
    }
    // Displacements and bonds are declared after the elements, but moduli
    // name them: number them by their order in the file (the order the
    // graph gives them ids in).
    let names = FileNames {
        parameters: raw
            .parameters
            .keys()
            .enumerate()
            .map(|(k, n)| (n.get_ref().clone(), k))
            .collect(),
        displacements: raw
            .displacement
            .iter()
            .enumerate()
            .map(|(k, d)| (d.name.get_ref().clone(), k))
            .collect(),
        bonds: raw
            .bond
            .iter()
            .enumerate()
            .map(|(k, b)| (b.name.get_ref().clone(), k))
            .collect(),
        definitions: HashMap::new(),
    };
    let params = parameter_values(&cx, &raw, &names, overrides)?;
    let mut names = names;
    let defs = definitions(&cx, &raw, &mut names)?;
    let names = names;
    // Every modulus written as an expression, parsed before the elements
    // are built: those that read a definition share one modulus group.
    let mut parsed_moduli: Vec<Option<Expr>> = Vec::with_capacity(raw.element.len());
    for el in &raw.element {
        parsed_moduli.push(match &el.modulus {
            Some(m) if matches!(el.kind.get_ref().as_str(), "MTF" | "MGY") => match m.get_ref() {
                toml::Value::String(text) => Some(
                    expr::parse(text, &names, Allowed::Modulus)
                        .map_err(|e| cx.expr_at(m.span(), &e))?,
                ),
                _ => None,
            },
            _ => None,
        });
    }
    let mut group_slot: Vec<Option<usize>> = vec![None; raw.element.len()];
    let mut grouped: Vec<Expr> = Vec::new();
    for (k, e) in parsed_moduli.iter().enumerate() {
        let Some(e) = e else { continue };
        if !e.reads(&|s| matches!(s, Symbol::Definition(_))) {
            continue;
        }
        if e.reads(&|s| matches!(s, Symbol::Flow(_) | Symbol::Effort(_))) {
            let el = &raw.element[k];
            return Err(cx.at(
                el.modulus.as_ref().map_or(el.name.span(), |m| m.span()),
                format!(
                    "`{}`: a modulus that reads a bond signal cannot read a definition (definitions are computed before any bond signal is known); write the definition out",
                    el.name.get_ref()
                ),
            ));
        }
        group_slot[k] = Some(grouped.len());
        grouped.push(e.clone());
    }
    let group = if grouped.is_empty() {
        None
    } else {
        Some(
            definitions_group(&mut g, &defs, grouped, &params).map_err(|e| FileError::Model {
                path: path.to_owned(),
                message: e.to_string(),
            })?,
        )
    };
    // A constant expression: parameters only, evaluated now.
    let constant = |v: &Spanned<Value>, what: &str| -> Result<f64, FileError> {
        let x = match v.get_ref() {
            Value::Number(x) => *x,
            Value::Expr(text) => {
                let e = expr::parse(text, &names, Allowed::Constant)
                    .map_err(|e| cx.expr_at(v.span(), &e))?;
                e.eval_checked(&|s| match s {
                    Symbol::Parameter(k) => params[k],
                    _ => f64::NAN,
                })
                .map_err(|d| cx.at(v.span(), format!("{what}: {d}")))?
            }
        };
        if x.is_finite() {
            Ok(x)
        } else {
            Err(cx.at(
                v.span(),
                format!("{what}: value {x} is not a finite number"),
            ))
        }
    };
    let mut signals = Vec::new();
    let mut expressions = Vec::new();
    for (index, el) in raw.element.iter().enumerate() {
        let name = el.name.get_ref();
        if el.signal.is_some() && !matches!(el.kind.get_ref().as_str(), "Se" | "Sf") {
            return Err(cx.at(
                el.name.span(),
                format!("`{name}`: only a source (Se, Sf) takes a `signal`"),
            ));
        }
        let value = || -> Result<f64, FileError> {
            let v = el.value.as_ref().ok_or_else(|| {
                cx.at(el.name.span(), format!("element `{name}` needs a `value`"))
            })?;
            constant(v, &format!("element `{name}`"))
        };
        let mut source = |g: &mut BondGraph| -> Result<Source, FileError> {
            match (&el.input, &el.value, &el.signal) {
                (Some(i), None, None) => g
                    .input_id(i.get_ref())
                    .map(Source::Input)
                    .ok_or_else(|| cx.at(i.span(), format!("unknown input `{}`", i.get_ref()))),
                (None, Some(_), None) => Ok(Source::Constant(value()?)),
                (None, None, Some(sig)) => {
                    let w = waveform(sig.get_ref())
                        .map_err(|m| cx.at(sig.span(), format!("source `{name}`: {m}")))?;
                    let input = format!("{name}.signal");
                    let id = g
                        .add_input(&input)
                        .map_err(|e| cx.graph(el.name.span(), e))?;
                    signals.push((id.index(), w));
                    Ok(Source::Input(id))
                }
                _ => Err(cx.at(
                    el.name.span(),
                    format!("source `{name}` needs exactly one of `value`, `input` and `signal`"),
                )),
            }
        };
        let mut modulus = || -> Result<Modulus, FileError> {
            let m = el
                .modulus
                .as_ref()
                .ok_or_else(|| cx.at(el.name.span(), format!("`{name}` needs a `modulus`")))?;
            let raw_m: RawModulus = match m.get_ref() {
                toml::Value::String(_) => {
                    let e = parsed_moduli[index].clone().expect("parsed above");
                    let modulus = match (group, group_slot[index]) {
                        (Some(group), Some(index)) => Modulus::Group { group, index },
                        _ => expression_modulus(&e, &params),
                    };
                    expressions.push((name.clone(), e));
                    return Ok(modulus);
                }
                toml::Value::Table(t) => t.clone().try_into().map_err(|e: toml::de::Error| {
                    cx.at(m.span(), format!("`{name}`: modulus: {}", e.message()))
                })?,
                _ => {
                    return Err(cx.at(
                        m.span(),
                        format!("`{name}`: a modulus is an expression in a string, or a table {{ fn, of, gain, phase }}"),
                    ));
                }
            };
            let f = raw_m.function.as_str();
            let (gain, phase) = (raw_m.gain, raw_m.phase);
            if !(gain.is_finite() && phase.is_finite()) {
                return Err(cx.at(
                    m.span(),
                    format!("`{name}`: the modulus's `gain` ({gain}) and `phase` ({phase}) must be finite numbers"),
                ));
            }
            if f == "const" {
                return Ok(Modulus::Constant(gain));
            }
            let of = raw_m.of.as_ref().ok_or_else(|| {
                cx.at(
                    m.span(),
                    "a `sin` or `cos` modulus needs `of = \"<displacement>\"`",
                )
            })?;
            let d = names
                .displacement(of)
                .ok_or_else(|| cx.at(m.span(), format!("unknown displacement `{of}`")))?;
            let func: ModulusFn = match f {
                "sin" => Arc::new(move |i| (i.displacements[0] + phase).sin() * gain),
                "cos" => Arc::new(move |i| (i.displacements[0] + phase).cos() * gain),
                other => {
                    return Err(cx.at(
                        m.span(),
                        format!("unknown modulus function `{other}` (const, sin, cos; or write an expression)"),
                    ));
                }
            };
            Ok(Modulus::Modulated {
                f: func,
                displacements: vec![super::graph::DisplacementId(d as u32)],
                signals: vec![],
                traced: None,
            })
        };
        // A linear `value`, or a polynomial `law`: one of the two.
        let law = || -> Result<Law, FileError> {
            match (&el.value, &el.law) {
                (_, None) => Ok(Law::Linear(value()?)),
                (None, Some(l)) => {
                    let raw = l.get_ref();
                    if raw.poly.is_empty() || raw.poly.iter().any(|c| !c.is_finite()) {
                        return Err(cx.at(
                            l.span(),
                            format!("`{name}`: `poly` needs at least one coefficient, every one a finite number"),
                        ));
                    }
                    Ok(Law::Nonlinear(Arc::new(PolynomialLaw {
                        coefficients: raw.poly.clone(),
                        odd: raw.odd,
                    })))
                }
                (Some(_), Some(l)) => Err(cx.at(
                    l.span(),
                    format!("`{name}` has both a `value` and a `law`: give one"),
                )),
            }
        };
        if el.law.is_some() && !matches!(el.kind.get_ref().as_str(), "R" | "C" | "I") {
            return Err(cx.at(
                el.name.span(),
                format!("`{name}`: only R, C and I take a `law`"),
            ));
        }
        let kind = match el.kind.get_ref().as_str() {
            "Se" => Kind::Se(source(&mut g)?),
            "Sf" => Kind::Sf(source(&mut g)?),
            "R" => Kind::R(law()?),
            "C" => Kind::C(law()?),
            "I" => Kind::I(law()?),
            "TF" => Kind::Tf(Modulus::Constant(value()?)),
            "GY" => Kind::Gy(Modulus::Constant(value()?)),
            "MTF" => Kind::Tf(modulus()?),
            "MGY" => Kind::Gy(modulus()?),
            "0" => Kind::Zero,
            "1" => Kind::One,
            other => {
                return Err(cx.at(
                    el.kind.span(),
                    format!("unknown element kind `{other}` (Se Sf R C I TF GY MTF MGY 0 1)"),
                ));
            }
        };
        g.add(name, kind).map_err(|e| cx.graph(el.name.span(), e))?;
    }
    let mut domains = Vec::with_capacity(raw.bond.len());
    for b in &raw.bond {
        let port = |r: &Spanned<String>, out: bool| -> Result<super::graph::Port, FileError> {
            let id = g
                .element_id(r.get_ref())
                .ok_or_else(|| cx.at(r.span(), format!("unknown element `{}`", r.get_ref())))?;
            Ok(match g.elements()[id.index()].kind {
                Kind::Tf(_) | Kind::Gy(_) => {
                    if out {
                        id.p2()
                    } else {
                        id.p1()
                    }
                }
                _ => id.port(),
            })
        };
        let (from, to) = (port(&b.from, true)?, port(&b.to, false)?);
        g.bond(b.name.get_ref(), from, to)
            .map_err(|e| cx.graph(b.name.span(), e))?;
        domains.push(match &b.domain {
            None => None,
            Some(d) => Some(
                Domain::ALL
                    .iter()
                    .find(|(n, _)| n == d.get_ref())
                    .map(|(_, d)| *d)
                    .ok_or_else(|| {
                        cx.at(
                            d.span(),
                            format!(
                                "unknown domain `{}` ({})",
                                d.get_ref(),
                                Domain::ALL.map(|(n, _)| n).join(", ")
                            ),
                        )
                    })?,
            ),
        });
    }
    for d in &raw.displacement {
        let bond = g.bond_id(d.bond.get_ref()).ok_or_else(|| {
            cx.at(
                d.bond.span(),
                format!("unknown bond `{}`", d.bond.get_ref()),
            )
        })?;
        g.add_displacement(d.name.get_ref(), bond)
            .map_err(|e| cx.graph(d.name.span(), e))?;
    }
    if g.elements().is_empty() {
        return Err(FileError::Model {
            path: path.to_owned(),
            message: "the model has no elements: add [[element]] tables (see docs/model-file.md)"
                .into(),
        });
    }
    let model = Model::compile(g).map_err(|e: CompileError| FileError::Model {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let mut initial = vec![0.0; model.n_states()];
    for (name, v) in &raw.initial {
        let k = model.state_index(name.get_ref()).ok_or_else(|| {
            cx.at(
                name.span(),
                format!(
                    "`{}` is not a state; the states are: {}",
                    name.get_ref(),
                    model
                        .states()
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })?;
        let state = initial_state(&model, k, v.get_ref()).map_err(|m| {
            cx.at(
                v.span(),
                format!("initial value of `{}`: {m}", name.get_ref()),
            )
        })?;
        initial[k] = state;
    }
    let robot = raw.robot.as_ref().map(|r| cx.robot_map(r));
    let mut parameters: Vec<(String, f64)> = names
        .parameters
        .iter()
        .map(|(n, &k)| (n.clone(), params[k]))
        .collect();
    parameters.sort_by(|a, b| a.0.cmp(&b.0));
    let number_parameters = raw
        .parameters
        .iter()
        .filter(|(_, v)| matches!(v.get_ref(), Value::Number(_)))
        .map(|(k, _)| k.get_ref().clone())
        .collect();
    Ok(ModelFile {
        path: path.to_owned(),
        model,
        parameters,
        parameter_values: params,
        number_parameters,
        expressions,
        definitions: defs
            .exprs
            .into_iter()
            .zip(defs.names)
            .map(|(e, n)| (n, e))
            .collect(),
        definition_order: defs.order,
        robot,
        tolerance: raw.tolerance,
        initial,
        signals,
        domains,
    })
}

/// The names a model file's expressions may use.
struct FileNames {
    parameters: HashMap<String, usize>,
    displacements: HashMap<String, usize>,
    bonds: HashMap<String, usize>,
    definitions: HashMap<String, usize>,
}

impl Names for FileNames {
    fn parameter(&self, name: &str) -> Option<usize> {
        self.parameters.get(name).copied()
    }
    fn displacement(&self, name: &str) -> Option<usize> {
        self.displacements.get(name).copied()
    }
    fn bond(&self, name: &str) -> Option<usize> {
        self.bonds.get(name).copied()
    }
    fn definition(&self, name: &str) -> Option<usize> {
        self.definitions.get(name).copied()
    }
}

/// The values of the parameters (by the index of `names`): a number, or an
/// expression of other parameters, evaluated in the order they depend on
/// one another (a cycle is an error naming it); `overrides` replace values
/// first (an override of a name the file does not have is an error).
/// Linear in the parameters and their expressions.
fn parameter_values(
    cx: &Ctx<'_>,
    raw: &RawFile,
    names: &FileNames,
    overrides: &[(&str, f64)],
) -> Result<Vec<f64>, FileError> {
    let n = names.parameters.len();
    let mut by_index: Vec<Option<(&Spanned<String>, &Spanned<Value>)>> = vec![None; n];
    for (k, v) in &raw.parameters {
        by_index[names.parameters[k.get_ref()]] = Some((k, v));
    }
    let by_index: Vec<(&Spanned<String>, &Spanned<Value>)> = by_index
        .into_iter()
        .map(|x| x.expect("every name indexed"))
        .collect();
    let mut fixed: Vec<Option<f64>> = vec![None; n];
    for (name, v) in overrides {
        let k = names
            .parameters
            .get(*name)
            .ok_or_else(|| FileError::Model {
                path: cx.path.to_owned(),
                message: format!("the model has no parameter `{name}` to set"),
            })?;
        fixed[*k] = Some(*v);
    }
    // Parse every expression once, then evaluate depth first.
    let mut parsed: Vec<Option<Expr>> = Vec::with_capacity(n);
    for (k, (_, v)) in by_index.iter().enumerate() {
        parsed.push(match (v.get_ref(), fixed[k]) {
            (Value::Expr(text), None) => Some(
                expr::parse(text, names, Allowed::Constant)
                    .map_err(|e| cx.expr_at(v.span(), &e))?,
            ),
            _ => None,
        });
    }
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done(f64),
    }
    let mut marks = vec![Mark::New; n];
    for start in 0..n {
        // An explicit stack: a chain of a thousand parameters each naming
        // the last must not overflow the program's.
        let mut stack = vec![start];
        while let Some(&k) = stack.last() {
            match marks[k] {
                Mark::Done(_) => {
                    stack.pop();
                    continue;
                }
                Mark::New => marks[k] = Mark::Open,
                Mark::Open => {}
            }
            let (name, v) = by_index[k];
            let value = match (&parsed[k], fixed[k], v.get_ref()) {
                (_, Some(x), _) => Some(x),
                (None, None, Value::Number(x)) => Some(*x),
                (Some(e), None, _) => {
                    let mut deps = Vec::new();
                    e.symbols(&mut deps);
                    let mut pending = None;
                    for d in deps {
                        if let Symbol::Parameter(j) = d {
                            match marks[j] {
                                Mark::Done(_) => {}
                                Mark::Open => {
                                    return Err(cx.at(
                                        name.span(),
                                        format!(
                                            "parameter `{}` depends on itself through `{}`",
                                            name.get_ref(),
                                            by_index[j].0.get_ref()
                                        ),
                                    ));
                                }
                                Mark::New => {
                                    pending = Some(j);
                                    break;
                                }
                            }
                        }
                    }
                    match pending {
                        Some(j) => {
                            stack.push(j);
                            None
                        }
                        None => Some(
                            e.eval_checked(&|s| match s {
                                Symbol::Parameter(j) => match marks[j] {
                                    Mark::Done(x) => x,
                                    _ => f64::NAN,
                                },
                                _ => f64::NAN,
                            })
                            .map_err(|d| {
                                cx.at(v.span(), format!("parameter `{}`: {d}", name.get_ref()))
                            })?,
                        ),
                    }
                }
                (None, None, Value::Expr(_)) => unreachable!("parsed above"),
            };
            if let Some(x) = value {
                if !x.is_finite() {
                    return Err(cx.at(
                        v.span(),
                        format!("parameter `{}` is {x}, not a finite number", name.get_ref()),
                    ));
                }
                marks[k] = Mark::Done(x);
                stack.pop();
            }
        }
    }
    Ok(marks
        .into_iter()
        .map(|m| match m {
            Mark::Done(x) => x,
            _ => unreachable!("every parameter evaluated"),
        })
        .collect())
}

/// The `[definitions]` of a file, parsed: by index (file order), and an
/// order where each reads only those before it.
struct Definitions {
    names: Vec<String>,
    exprs: Vec<Expr>,
    order: Vec<usize>,
}

/// Parses the `[definitions]` (adding their names to `names` first, so
/// they may read one another in any order) and orders them by what each
/// reads; a cycle, or a name that is already a parameter or a displacement,
/// is an error naming it. Linear in the definitions and their expressions.
fn definitions(
    cx: &Ctx<'_>,
    raw: &RawFile,
    names: &mut FileNames,
) -> Result<Definitions, FileError> {
    let mut entries: Vec<(&Spanned<String>, &Spanned<String>)> = raw.definitions.iter().collect();
    entries.sort_by_key(|(k, _)| k.span().start);
    for (k, (name, _)) in entries.iter().enumerate() {
        let n = name.get_ref();
        let clash = if names.parameters.contains_key(n) {
            Some("a parameter")
        } else if names.displacements.contains_key(n) {
            Some("a displacement")
        } else if n == "t" {
            Some("time")
        } else if expr::is_function(n) {
            Some("a function")
        } else {
            None
        };
        if let Some(what) = clash {
            return Err(cx.at(
                name.span(),
                format!("definition `{n}`: the name is {what}'s; give the definition another"),
            ));
        }
        names.definitions.insert(n.clone(), k);
    }
    let mut exprs = Vec::with_capacity(entries.len());
    for (_, text) in &entries {
        exprs.push(
            expr::parse(text.get_ref(), &*names, Allowed::Definition)
                .map_err(|e| cx.expr_at(text.span(), &e))?,
        );
    }
    // Depth first with an explicit stack (a chain of thousands must not
    // overflow the program's), marking each definition open while its
    // dependencies are visited.
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    let n = entries.len();
    let deps: Vec<Vec<usize>> = exprs
        .iter()
        .map(|e| {
            let mut syms = Vec::new();
            e.symbols(&mut syms);
            syms.into_iter()
                .filter_map(|s| match s {
                    Symbol::Definition(j) => Some(j),
                    _ => None,
                })
                .collect()
        })
        .collect();
    let mut marks = vec![Mark::New; n];
    let mut order = Vec::with_capacity(n);
    for start in 0..n {
        let mut stack = vec![(start, 0usize)];
        while let Some(&mut (k, ref mut next)) = stack.last_mut() {
            if marks[k] == Mark::Done {
                stack.pop();
                continue;
            }
            marks[k] = Mark::Open;
            if let Some(&j) = deps[k].get(*next) {
                *next += 1;
                match marks[j] {
                    Mark::Done => {}
                    Mark::Open => {
                        return Err(cx.at(
                            entries[k].0.span(),
                            format!(
                                "definition `{}` depends on itself through `{}`",
                                entries[k].0.get_ref(),
                                entries[j].0.get_ref()
                            ),
                        ));
                    }
                    Mark::New => stack.push((j, 0)),
                }
            } else {
                marks[k] = Mark::Done;
                order.push(k);
                stack.pop();
            }
        }
    }
    Ok(Definitions {
        names: entries.iter().map(|(k, _)| k.get_ref().clone()).collect(),
        exprs,
        order,
    })
}

thread_local! {
    /// The definitions' values during one evaluation of a file's modulus
    /// group (grown once, then reused: an evaluation allocates nothing).
    static DEFINITION_VALUES: std::cell::RefCell<Vec<Dual>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The one modulus group of a file's moduli that read definitions: its
/// outputs are `moduli` in order; at each evaluation it computes the
/// definitions they need (once each, in dependency order), then the
/// moduli. Traced into the compiled program when every expression it
/// evaluates is [traceable](Expr::traceable), else called over dual numbers.
/// Cost per evaluation: linear in the nodes of those expressions.
fn definitions_group(
    g: &mut BondGraph,
    defs: &Definitions,
    moduli: Vec<Expr>,
    params: &[f64],
) -> Result<super::graph::GroupId, GraphError> {
    // The definitions needed, in dependency order.
    let mut needed = vec![false; defs.exprs.len()];
    let mut syms = Vec::new();
    for e in &moduli {
        e.symbols(&mut syms);
    }
    let mut stack: Vec<usize> = syms
        .iter()
        .filter_map(|s| match s {
            Symbol::Definition(j) => Some(*j),
            _ => None,
        })
        .collect();
    while let Some(k) = stack.pop() {
        if std::mem::replace(&mut needed[k], true) {
            continue;
        }
        let mut inner = Vec::new();
        defs.exprs[k].symbols(&mut inner);
        syms.extend(inner.iter().copied());
        stack.extend(inner.into_iter().filter_map(|s| match s {
            Symbol::Definition(j) => Some(j),
            _ => None,
        }));
    }
    let order: Vec<usize> = defs.order.iter().copied().filter(|&k| needed[k]).collect();
    let mut displacements: Vec<usize> = Vec::new();
    for s in &syms {
        if let Symbol::Displacement(d) = *s
            && !displacements.contains(&d)
        {
            displacements.push(d);
        }
    }
    let slot = |d: usize| displacements.iter().position(|x| *x == d);
    let disp_slot: Vec<Option<usize>> = (0..displacements.iter().max().map_or(0, |m| m + 1))
        .map(slot)
        .collect();
    let traceable =
        moduli.iter().all(Expr::traceable) && order.iter().all(|&k| defs.exprs[k].traceable());
    let exprs: Arc<Vec<Expr>> = Arc::new(defs.exprs.clone());
    let moduli = Arc::new(moduli);
    let params: Arc<Vec<f64>> = Arc::new(params.to_vec());
    let order = Arc::new(order);
    let disp_slot = Arc::new(disp_slot);
    let n_defs = defs.exprs.len();
    let outputs = moduli.len();
    let f: super::graph::GroupFn = {
        let (exprs, moduli, params, order, disp_slot) = (
            Arc::clone(&exprs),
            Arc::clone(&moduli),
            Arc::clone(&params),
            Arc::clone(&order),
            Arc::clone(&disp_slot),
        );
        Arc::new(move |q: &[Dual], t: Dual, out: &mut [Dual]| {
            DEFINITION_VALUES.with(|v| {
                let mut v = v.borrow_mut();
                v.resize(n_defs, Dual::constant(0.0));
                let leaf = |s: Symbol, v: &[Dual]| match s {
                    Symbol::Parameter(k) => Dual::constant(params[k]),
                    Symbol::Time => t,
                    Symbol::Displacement(d) => {
                        disp_slot[d].map_or(Dual::constant(f64::NAN), |k| q[k])
                    }
                    Symbol::Definition(j) => v[j],
                    Symbol::Flow(_) | Symbol::Effort(_) => Dual::constant(f64::NAN),
                };
                for &k in order.iter() {
                    let x = exprs[k].eval(&|s| leaf(s, &v));
                    v[k] = x;
                }
                for (o, e) in out.iter_mut().zip(moduli.iter()) {
                    *o = e.eval(&|s| leaf(s, &v));
                }
            })
        })
    };
    let ids: Vec<super::graph::DisplacementId> = displacements
        .iter()
        .map(|&d| super::graph::DisplacementId(d as u32))
        .collect();
    if !traceable {
        return g.add_modulus_group("definitions", ids, outputs, f);
    }
    let traced: super::trace::TracedGroupFn =
        Arc::new(move |q: &[Sym], t: Sym, out: &mut [Sym]| {
            let nan = || Sym::from(f64::NAN);
            let mut v: Vec<Option<Sym>> = vec![None; n_defs];
            let leaf = |s: Symbol, v: &[Option<Sym>]| match s {
                Symbol::Parameter(k) => Sym::from(params[k]),
                Symbol::Time => t,
                Symbol::Displacement(d) => disp_slot[d].map_or_else(nan, |k| q[k]),
                Symbol::Definition(j) => v[j].unwrap_or_else(nan),
                Symbol::Flow(_) | Symbol::Effort(_) => nan(),
            };
            for &k in order.iter() {
                v[k] = exprs[k].eval_traced(&|s| leaf(s, &v));
            }
            for (o, e) in out.iter_mut().zip(moduli.iter()) {
                *o = e.eval_traced(&|s| leaf(s, &v)).unwrap_or_else(nan);
            }
        });
    g.add_traced_modulus_group("definitions", ids, outputs, f, traced)
}

/// The modulus of an expression: a constant when it reads nothing that
/// varies, else a modulated modulus reading the displacements and bond
/// signals it names, evaluated over dual numbers so its rate is exact.
fn expression_modulus(e: &Expr, params: &[f64]) -> Modulus {
    let mut syms = Vec::new();
    e.symbols(&mut syms);
    let mut displacements: Vec<usize> = Vec::new();
    let mut bond_signals: Vec<(usize, Variable)> = Vec::new();
    for s in &syms {
        match *s {
            Symbol::Displacement(d) if !displacements.contains(&d) => displacements.push(d),
            Symbol::Flow(b) if !bond_signals.contains(&(b, Variable::Flow)) => {
                bond_signals.push((b, Variable::Flow))
            }
            Symbol::Effort(b) if !bond_signals.contains(&(b, Variable::Effort)) => {
                bond_signals.push((b, Variable::Effort))
            }
            _ => {}
        }
    }
    let varies =
        !displacements.is_empty() || !bond_signals.is_empty() || syms.contains(&Symbol::Time);
    if !varies {
        return Modulus::Constant(e.eval(&|s| match s {
            Symbol::Parameter(k) => params[k],
            _ => f64::NAN,
        }));
    }
    let params = params.to_vec();
    let (ds, bs) = (displacements.clone(), bond_signals.clone());
    let expr = e.clone();
    let closure_params = params.clone();
    let f: ModulusFn = Arc::new(move |input| {
        let params = &closure_params;
        expr.eval(&|s| match s {
            Symbol::Parameter(k) => Dual::constant(params[k]),
            Symbol::Time => input.time,
            Symbol::Displacement(d) => {
                input.displacements[ds.iter().position(|x| *x == d).expect("declared")]
            }
            Symbol::Flow(b) => Dual::constant(
                input.signals[bs
                    .iter()
                    .position(|x| *x == (b, Variable::Flow))
                    .expect("declared")],
            ),
            Symbol::Effort(b) => Dual::constant(
                input.signals[bs
                    .iter()
                    .position(|x| *x == (b, Variable::Effort))
                    .expect("declared")],
            ),
            Symbol::Definition(_) => Dual::constant(f64::NAN),
        })
    });
    let traced: Option<super::trace::TracedModulusFn> = e.traceable().then(|| {
        let expr = e.clone();
        let params = params.clone();
        let (ds, bs) = (displacements.clone(), bond_signals.clone());
        let f: super::trace::TracedModulusFn = Arc::new(move |input| {
            let nan = || Sym::from(f64::NAN);
            expr.eval_traced(&|s| match s {
                Symbol::Parameter(k) => Sym::from(params[k]),
                Symbol::Time => input.time,
                Symbol::Displacement(d) => ds
                    .iter()
                    .position(|x| *x == d)
                    .map_or_else(nan, |k| input.displacements[k]),
                Symbol::Flow(b) => bs
                    .iter()
                    .position(|x| *x == (b, Variable::Flow))
                    .map_or_else(nan, |k| input.signals[k]),
                Symbol::Effort(b) => bs
                    .iter()
                    .position(|x| *x == (b, Variable::Effort))
                    .map_or_else(nan, |k| input.signals[k]),
                Symbol::Definition(_) => nan(),
            })
            .unwrap_or_else(nan)
        });
        f
    });
    Modulus::Modulated {
        f,
        displacements: displacements
            .iter()
            .map(|&d| super::graph::DisplacementId(d as u32))
            .collect(),
        signals: bond_signals
            .iter()
            .map(|&(b, var)| Signal {
                bond: super::graph::BondId(b as u32),
                var,
            })
            .collect(),
        traced,
    }
}

/// The state value of an initial value: as given, or an I element's
/// momentum `p = I f` from its flow, or a C element's charge `q = C e`
/// from its effort.
fn initial_state(model: &Model, k: usize, v: &RawInitial) -> Result<f64, String> {
    use super::compile::StateKind;
    let st = &model.states()[k];
    let law = st
        .element
        .map(|e| &model.graph().elements()[e.index()].kind);
    let (x, what) = match (v, st.kind, law) {
        (RawInitial::State(x), _, _) => (*x, "value"),
        (RawInitial::Flow { flow }, StateKind::Momentum, Some(Kind::I(Law::Linear(i)))) => {
            (i * flow, "flow")
        }
        (RawInitial::Effort { effort }, StateKind::Charge, Some(Kind::C(Law::Linear(c)))) => {
            (c * effort, "effort")
        }
        (
            RawInitial::Flow { .. } | RawInitial::Effort { .. },
            _,
            Some(Kind::I(Law::Nonlinear(_)) | Kind::C(Law::Nonlinear(_))),
        ) => {
            return Err(format!(
                "`{}` has a nonlinear law: give its state itself (a number), not a flow or an effort",
                st.name
            ));
        }
        (RawInitial::Flow { .. }, ..) => {
            return Err(format!(
                "`{}` is a {:?} state: a `flow` sets only an I element's momentum",
                st.name, st.kind
            ));
        }
        (RawInitial::Effort { .. }, ..) => {
            return Err(format!(
                "`{}` is a {:?} state: an `effort` sets only a C element's charge",
                st.name, st.kind
            ));
        }
    };
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("the {what} gives {x}, not a finite number"))
    }
}

/// A waveform from its file form; the message names what is missing or wrong.
fn waveform(r: &RawSignal) -> Result<Waveform, String> {
    let f = r.function.get_ref().as_str();
    let need =
        |x: Option<f64>, field: &str| x.ok_or_else(|| format!("a `{f}` signal needs `{field}`"));
    let given: Vec<&str> = [
        ("at", r.at.is_some()),
        ("before", r.before.is_some()),
        ("after", r.after.is_some()),
        ("t0", r.t0.is_some()),
        ("t1", r.t1.is_some()),
        ("from", r.from.is_some()),
        ("to", r.to.is_some()),
        ("amplitude", r.amplitude.is_some()),
        ("frequency", r.frequency.is_some()),
        ("phase", r.phase.is_some()),
        ("offset", r.offset.is_some()),
        ("t", r.t.is_some()),
        ("v", r.v.is_some()),
    ]
    .into_iter()
    .filter_map(|(n, g)| g.then_some(n))
    .collect();
    let (w, fields): (Waveform, &[&str]) = match f {
        "step" => (
            Waveform::Step {
                at: need(r.at, "at")?,
                before: r.before.unwrap_or(0.0),
                after: need(r.after, "after")?,
            },
            &["at", "before", "after"],
        ),
        "ramp" => (
            Waveform::Ramp {
                t0: need(r.t0, "t0")?,
                t1: need(r.t1, "t1")?,
                from: r.from.unwrap_or(0.0),
                to: need(r.to, "to")?,
            },
            &["t0", "t1", "from", "to"],
        ),
        "sine" => (
            Waveform::Sine {
                amplitude: need(r.amplitude, "amplitude")?,
                frequency: need(r.frequency, "frequency")?,
                phase: r.phase.unwrap_or(0.0),
                offset: r.offset.unwrap_or(0.0),
            },
            &["amplitude", "frequency", "phase", "offset"],
        ),
        "table" => (
            Waveform::Table {
                t: r.t.clone().ok_or("a `table` signal needs `t`")?,
                v: r.v.clone().ok_or("a `table` signal needs `v`")?,
            },
            &["t", "v"],
        ),
        other => {
            return Err(format!(
                "unknown signal function `{other}` (step, ramp, sine, table)"
            ));
        }
    };
    if let Some(extra) = given.iter().find(|g| !fields.contains(g)) {
        return Err(format!(
            "a `{f}` signal takes {}, not `{extra}`",
            fields
                .iter()
                .map(|x| format!("`{x}`"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    w.check().map_err(|e| format!("`{f}` signal: {e}"))?;
    Ok(w)
}

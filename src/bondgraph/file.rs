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
//! input = "u"             # Se/Sf: an input ... or `value = 12.0` for a constant
//!
//! [[element]]
//! name = "Ra"
//! kind = "R"
//! value = "Rm"            # a number, or a parameter's name
//!
//! [[element]]             # MTF/MGY modulus: gain * f(displacement + phase)
//! name = "arm"
//! kind = "MTF"
//! modulus = { fn = "cos", of = "theta", gain = 0.5, phase = 0.0 }   # fn: const sin cos
//!
//! [[bond]]                # power is positive from `from` to `to`
//! name = "b1"
//! from = "V"
//! to = "J1"
//!
//! [[displacement]]        # a state: the integral of a bond's flow
//! name = "theta"
//! bond = "b5"
//!
//! [initial]               # initial values of states, by state name (default 0)
//! theta = 0.1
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
use super::graph::{BondGraph, GraphError, Kind, Law, Modulus, ModulusFn, Source};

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
    parameters: HashMap<String, f64>,
    #[serde(default)]
    input: Vec<RawInput>,
    #[serde(default)]
    element: Vec<RawElement>,
    #[serde(default)]
    bond: Vec<RawBond>,
    #[serde(default)]
    displacement: Vec<RawDisplacement>,
    #[serde(default)]
    initial: HashMap<Spanned<String>, f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    name: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Value {
    Number(f64),
    Name(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModulus {
    #[serde(rename = "fn")]
    function: Spanned<String>,
    of: Option<Spanned<String>>,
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
    modulus: Option<Spanned<RawModulus>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBond {
    name: Spanned<String>,
    from: Spanned<String>,
    to: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDisplacement {
    name: Spanned<String>,
    bond: Spanned<String>,
}

/// A model read from a file: the compiled model and its initial state.
pub struct ModelFile {
    /// The compiled model.
    pub model: Model,
    /// Initial state, in the model's state order.
    pub initial: Vec<f64>,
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
    // Displacements are declared after bonds, but moduli name them: number
    // them by their order in the file.
    let disp_index: HashMap<&str, usize> = raw
        .displacement
        .iter()
        .enumerate()
        .map(|(k, d)| (d.name.get_ref().as_str(), k))
        .collect();
    for el in &raw.element {
        let name = el.name.get_ref();
        let value = || -> Result<f64, FileError> {
            let v = el.value.as_ref().ok_or_else(|| {
                cx.at(el.name.span(), format!("element `{name}` needs a `value`"))
            })?;
            let x = match v.get_ref() {
                Value::Number(x) => *x,
                Value::Name(p) => raw
                    .parameters
                    .get(p)
                    .copied()
                    .ok_or_else(|| cx.at(v.span(), format!("unknown parameter `{p}`")))?,
            };
            if x.is_finite() {
                Ok(x)
            } else {
                Err(cx.at(
                    v.span(),
                    format!("element `{name}`: value {x} is not a finite number"),
                ))
            }
        };
        let source = || -> Result<Source, FileError> {
            match (&el.input, &el.value) {
                (Some(i), None) => g
                    .input_id(i.get_ref())
                    .map(Source::Input)
                    .ok_or_else(|| cx.at(i.span(), format!("unknown input `{}`", i.get_ref()))),
                (None, Some(_)) => Ok(Source::Constant(value()?)),
                _ => Err(cx.at(
                    el.name.span(),
                    format!("source `{name}` needs exactly one of `value` and `input`"),
                )),
            }
        };
        let modulus = || -> Result<Modulus, FileError> {
            let m = el
                .modulus
                .as_ref()
                .ok_or_else(|| cx.at(el.name.span(), format!("`{name}` needs a `modulus`")))?;
            let raw_m = m.get_ref();
            let f = raw_m.function.get_ref().as_str();
            let (gain, phase) = (raw_m.gain, raw_m.phase);
            if f == "const" {
                return Ok(Modulus::Constant(gain));
            }
            let of = raw_m.of.as_ref().ok_or_else(|| {
                cx.at(
                    m.span(),
                    "a `sin` or `cos` modulus needs `of = \"<displacement>\"`",
                )
            })?;
            let d = *disp_index.get(of.get_ref().as_str()).ok_or_else(|| {
                cx.at(
                    of.span(),
                    format!("unknown displacement `{}`", of.get_ref()),
                )
            })?;
            let func: ModulusFn = match f {
                "sin" => Arc::new(move |i| (i.displacements[0] + phase).sin() * gain),
                "cos" => Arc::new(move |i| (i.displacements[0] + phase).cos() * gain),
                other => {
                    return Err(cx.at(
                        raw_m.function.span(),
                        format!("unknown modulus function `{other}` (const, sin, cos)"),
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
        let kind = match el.kind.get_ref().as_str() {
            "Se" => Kind::Se(source()?),
            "Sf" => Kind::Sf(source()?),
            "R" => Kind::R(Law::Linear(value()?)),
            "C" => Kind::C(Law::Linear(value()?)),
            "I" => Kind::I(Law::Linear(value()?)),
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
            message: "the model has no elements: add [[element]] tables (see docs in src/bondgraph/file.rs)".into(),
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
        if !v.is_finite() {
            return Err(cx.at(
                name.span(),
                format!(
                    "initial value of `{}` is {v}, not a finite number",
                    name.get_ref()
                ),
            ));
        }
        initial[k] = *v;
    }
    Ok(ModelFile { model, initial })
}

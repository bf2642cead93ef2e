//! A bond graph written as a model file (the format [`super::file`] reads),
//! so a graph built in code can be edited as text.
//!
//! The structure comes from the graph: every input, element, bond and
//! displacement in the graph's order (so the file compiles to the same
//! causality and the same states), each under a name the file can use
//! ([`Naming`]: the graph's own where it is a valid name, else a cleaned
//! one). What the graph cannot say comes from the caller ([`Annotations`]):
//! the expression for each modulated modulus (a closure has no text: run
//! the function over [`super::symbolic::Term`]s to get one), expressions of
//! named parameters in place of numbers, comments, and a `[robot]` section.
//! An element the file cannot express (a nonlinear law, a waveform source,
//! a modulated modulus without an expression) is an error naming it.
//!
//! Cost: linear in the graph and the annotations (names that clean to one
//! base included: their suffixes are counted, not searched).

use std::collections::{HashMap, HashSet};

use toml_edit::{ArrayOfTables, DocumentMut, Item, Table, Value, value};

use super::expr;
use super::graph::{BondGraph, ElementId, Kind, Law, Modulus, Source};

/// Turns any text into a name the model file's expressions accept:
/// letters, digits, `_` and `.`, starting with a letter or `_`; any other
/// character becomes `_`, a leading digit or dot gets a `_` before it, and
/// a name the language reserves (`t`, a function) gets one after it.
pub fn identifier(text: &str) -> String {
    let mut s: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
        s.insert(0, '_');
    }
    if s == "t" || expr::is_function(&s) {
        s.push('_');
    }
    s
}

/// The names a graph's parts get in the file, each a valid
/// [`identifier`] and unique in the file (a name that cleaning would make
/// equal to another gets a numbered suffix), with room for the caller's own
/// (parameters, definitions) through [`Naming::fresh`].
#[derive(Debug, Clone)]
pub struct Naming {
    elements: Vec<String>,
    bonds: Vec<String>,
    displacements: Vec<String>,
    inputs: Vec<String>,
    taken: HashSet<String>,
    /// Per cleaned base, the suffix to try next, so names that clean to one
    /// base cost O(1) each rather than a walk over the suffixes taken.
    next: HashMap<String, usize>,
}

impl Naming {
    /// Names for every part of `g`. Linear in the parts.
    pub fn of(g: &BondGraph) -> Naming {
        let mut n = Naming {
            elements: Vec::new(),
            bonds: Vec::new(),
            displacements: Vec::new(),
            inputs: Vec::new(),
            taken: HashSet::new(),
            next: HashMap::new(),
        };
        // The graph's own names first, so a clean name keeps itself and
        // only a cleaned one can meet a clash.
        let all: Vec<&str> = g
            .inputs()
            .iter()
            .map(String::as_str)
            .chain(g.elements().iter().map(|e| e.name.as_str()))
            .chain(g.bonds().iter().map(|b| b.name.as_str()))
            .chain(g.displacements().iter().map(|d| d.name.as_str()))
            .collect();
        for name in &all {
            if identifier(name) == *name {
                n.taken.insert((*name).to_owned());
            }
        }
        let own = |name: &str, n: &mut Naming| {
            if identifier(name) == name {
                name.to_owned()
            } else {
                n.fresh(name)
            }
        };
        n.inputs = g.inputs().iter().map(|x| own(x, &mut n)).collect();
        n.elements = g.elements().iter().map(|e| own(&e.name, &mut n)).collect();
        n.bonds = g.bonds().iter().map(|b| own(&b.name, &mut n)).collect();
        n.displacements = g
            .displacements()
            .iter()
            .map(|d| own(&d.name, &mut n))
            .collect();
        n
    }

    /// A new name made from `base`, unique in the file, reserved.
    pub fn fresh(&mut self, base: &str) -> String {
        let base = identifier(base);
        let mut name = base.clone();
        let k = self.next.entry(base.clone()).or_insert(2);
        while self.taken.contains(&name) {
            name = format!("{base}_{k}");
            *k += 1;
        }
        self.taken.insert(name.clone());
        name
    }

    /// An element's name in the file.
    pub fn element(&self, id: ElementId) -> &str {
        &self.elements[id.index()]
    }
    /// A bond's name in the file.
    pub fn bond(&self, id: super::graph::BondId) -> &str {
        &self.bonds[id.index()]
    }
    /// A displacement's name in the file.
    pub fn displacement(&self, id: super::graph::DisplacementId) -> &str {
        &self.displacements[id.index()]
    }
    /// An input's name in the file.
    pub fn input(&self, id: super::graph::InputId) -> &str {
        &self.inputs[id.index()]
    }
}

/// One joint of a `[robot]` section, every name the file's.
#[derive(Debug, Clone)]
pub struct JointSection {
    /// The robot's joint (written as given: a TOML key, quoted as needed).
    pub joint: String,
    /// The displacement that is its angle.
    pub angle: String,
    /// The bond whose flow is its speed and effort its torque.
    pub speed: String,
    /// The input that carries its command.
    pub command: String,
    /// With a drive: the bond whose flow is the motor current.
    pub current: Option<String>,
}

/// What the file says that the graph does not.
#[derive(Debug, Clone, Default)]
pub struct Annotations {
    /// Comment lines at the top of the file (without `#`).
    pub header: Vec<String>,
    /// `[parameters]`: name, value, comment (may be empty).
    pub parameters: Vec<(String, f64, String)>,
    /// `[definitions]`: name and expression.
    pub definitions: Vec<(String, String)>,
    /// An expression written in place of an element's number (a linear R,
    /// C or I, a constant source, a TF's or GY's modulus).
    pub values: HashMap<ElementId, String>,
    /// The expression of each modulated modulus (MTF, MGY).
    pub moduli: HashMap<ElementId, String>,
    /// A comment line above an element.
    pub comments: HashMap<ElementId, String>,
    /// The `[robot]` section: the parameter that is gravity, and the joints.
    pub robot: Option<(Option<String>, Vec<JointSection>)>,
}

/// Why a graph cannot be written as a model file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("element `{element}` cannot be written as a model file: {why}")]
pub struct WriteError {
    /// The element.
    pub element: String,
    /// Why.
    pub why: String,
}

/// The model file of `g` with `naming`'s names and `a`'s annotations.
pub fn write(g: &BondGraph, naming: &Naming, a: &Annotations) -> Result<String, WriteError> {
    let mut doc = DocumentMut::new();
    if !a.parameters.is_empty() {
        let mut t = Table::new();
        for (name, v, comment) in &a.parameters {
            let mut val = Value::from(*v);
            if !comment.is_empty() {
                val.decor_mut()
                    .set_suffix(format!("  # {}", one_line(comment)));
            }
            t.insert(name, Item::Value(val));
        }
        doc.insert("parameters", Item::Table(t));
    }
    if !a.definitions.is_empty() {
        let mut t = Table::new();
        for (name, text) in &a.definitions {
            t.insert(name, value(text.as_str()));
        }
        doc.insert("definitions", Item::Table(t));
    }
    if !g.inputs().is_empty() {
        let mut arr = ArrayOfTables::new();
        for k in 0..g.inputs().len() {
            let mut t = Table::new();
            t.insert("name", value(naming.inputs[k].as_str()));
            arr.push(t);
        }
        doc.insert("input", Item::ArrayOfTables(arr));
    }
    let mut arr = ArrayOfTables::new();
    for (k, el) in g.elements().iter().enumerate() {
        let id = ElementId(k as u32);
        let name = naming.element(id);
        let fail = |why: &str| WriteError {
            element: el.name.clone(),
            why: why.to_owned(),
        };
        let number = |v: f64| -> Item {
            match a.values.get(&id) {
                Some(text) => value(text.as_str()),
                None => value(v),
            }
        };
        let mut t = Table::new();
        t.insert("name", value(name));
        t.insert("kind", value(el.kind.short()));
        match &el.kind {
            Kind::Se(src) | Kind::Sf(src) => match src {
                Source::Constant(v) => {
                    t.insert("value", number(*v));
                }
                Source::Input(i) => {
                    t.insert("input", value(naming.input(*i)));
                }
                Source::Time(_) => return Err(fail("a source's time function has no text")),
            },
            Kind::R(law) | Kind::C(law) | Kind::I(law) => match law {
                Law::Linear(v) => {
                    t.insert("value", number(*v));
                }
                Law::Nonlinear(_) => return Err(fail("a nonlinear law in code has no text")),
            },
            Kind::Tf(m) | Kind::Gy(m) => match m {
                Modulus::Constant(v) => {
                    t.insert("value", number(*v));
                }
                Modulus::Modulated { .. } | Modulus::Group { .. } => {
                    let text = a.moduli.get(&id).ok_or_else(|| {
                        fail("its modulus is a closure and no expression was given")
                    })?;
                    t.insert("modulus", value(text.as_str()));
                }
            },
            Kind::Zero | Kind::One => {}
        }
        if let Some(c) = a.comments.get(&id) {
            t.decor_mut().set_prefix(format!("\n# {}\n", one_line(c)));
        }
        arr.push(t);
    }
    doc.insert("element", Item::ArrayOfTables(arr));
    let mut arr = ArrayOfTables::new();
    for (k, b) in g.bonds().iter().enumerate() {
        let mut t = Table::new();
        t.insert("name", value(naming.bonds[k].as_str()));
        t.insert("from", value(naming.element(b.from.element)));
        t.insert("to", value(naming.element(b.to.element)));
        arr.push(t);
    }
    doc.insert("bond", Item::ArrayOfTables(arr));
    if !g.displacements().is_empty() {
        let mut arr = ArrayOfTables::new();
        for (k, d) in g.displacements().iter().enumerate() {
            let mut t = Table::new();
            t.insert("name", value(naming.displacements[k].as_str()));
            t.insert("bond", value(naming.bond(d.bond)));
            arr.push(t);
        }
        doc.insert("displacement", Item::ArrayOfTables(arr));
    }
    if let Some((gravity, joints)) = &a.robot {
        let mut robot = Table::new();
        if let Some(g) = gravity {
            robot.insert("gravity", value(g.as_str()));
        }
        let mut js = Table::new();
        js.set_implicit(true);
        for j in joints {
            let mut t = Table::new();
            t.insert("angle", value(j.angle.as_str()));
            t.insert("speed", value(j.speed.as_str()));
            t.insert("command", value(j.command.as_str()));
            if let Some(c) = &j.current {
                t.insert("current", value(c.as_str()));
            }
            js.insert(&j.joint, Item::Table(t));
        }
        robot.insert("joints", Item::Table(js));
        doc.insert("robot", Item::Table(robot));
    }
    let mut text: String = a
        .header
        .iter()
        .map(|l| format!("# {}\n", one_line(l)))
        .collect();
    if !text.is_empty() {
        text.push('\n');
    }
    text.push_str(&doc.to_string());
    Ok(text)
}

/// A comment's text on one line: a control character (a newline in a
/// name from a robot file, say) would end the comment and turn the rest
/// into TOML, so each becomes a space.
fn one_line(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers_are_cleaned_and_kept_apart() {
        assert_eq!(identifier("shoulder_pan_joint"), "shoulder_pan_joint");
        assert_eq!(identifier("link.mx"), "link.mx");
        assert_eq!(identifier("arm-1 joint"), "arm_1_joint");
        assert_eq!(identifier("3rd"), "_3rd");
        assert_eq!(identifier(".x"), "_.x");
        assert_eq!(identifier(""), "_");
        assert_eq!(identifier("t"), "t_");
        assert_eq!(identifier("sin"), "sin_");
        assert_eq!(identifier("ä"), "_");
        let mut g = BondGraph::new();
        g.add("a-b", Kind::One).unwrap();
        g.add("a_b", Kind::One).unwrap();
        let mut n = Naming::of(&g);
        assert_eq!(n.element(ElementId(1)), "a_b", "a clean name keeps itself");
        assert_eq!(n.element(ElementId(0)), "a_b_2");
        assert_eq!(n.fresh("a_b"), "a_b_3");
    }

    #[test]
    fn names_that_clean_to_one_base_are_numbered_in_order() {
        // 20,000 names of one CJK character each all clean to `_` (the
        // suffix search resumes where it stopped: O(1) a name).
        let mut g = BondGraph::new();
        let n = 20_000u32;
        for k in 0..n {
            let c = char::from_u32(0x4e00 + k).unwrap();
            g.add(&c.to_string(), Kind::One).unwrap();
        }
        let naming = Naming::of(&g);
        assert_eq!(naming.element(ElementId(0)), "_");
        assert_eq!(naming.element(ElementId(1)), "__2");
        assert_eq!(naming.element(ElementId(n - 1)), format!("__{n}"));
        let all: HashSet<&str> = (0..n).map(|k| naming.element(ElementId(k))).collect();
        assert_eq!(all.len(), n as usize);
    }
}

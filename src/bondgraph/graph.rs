//! Elements, bonds and the builder of a bond graph.
//!
//! A bond joins a port of one element to a port of another and carries an
//! effort and a flow; its half-arrow points from `from` to `to`, the
//! direction in which `effort * flow` counts as positive power. Two-port
//! elements (TF, GY, MTF, MGY) have port 1 (power in) and port 2 (power out).
//! TF: `e1 = m e2`, `f2 = m f1`. GY: `e1 = r f2`, `e2 = r f1`.

use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

use super::dual::Dual;
use super::trace::{TracedGroupFn, TracedModulusFn};

/// Handle of an element in a [`BondGraph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ElementId(pub(crate) u32);

/// Handle of a bond in a [`BondGraph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BondId(pub(crate) u32);

/// Handle of a displacement state (the time integral of a bond's flow).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct DisplacementId(pub(crate) u32);

/// Handle of an external input signal (e.g. a motor voltage).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct InputId(pub(crate) u32);

/// A port of an element: one-port elements have only port 0; two-ports have
/// ports 1 (in) and 2 (out); junctions have one port per bond.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Port {
    /// The element.
    pub element: ElementId,
    /// The port index.
    pub index: u8,
}

impl ElementId {
    /// The element's single port (sources, R, C, I) or a junction's next port.
    pub fn port(self) -> Port {
        Port {
            element: self,
            index: 0,
        }
    }
    /// Port 1 (power in) of a two-port.
    pub fn p1(self) -> Port {
        Port {
            element: self,
            index: 1,
        }
    }
    /// Port 2 (power out) of a two-port.
    pub fn p2(self) -> Port {
        Port {
            element: self,
            index: 2,
        }
    }
    /// Index, for arrays indexed by element.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl BondId {
    /// Index, for arrays indexed by bond.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl DisplacementId {
    /// Index into the displacement states.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl InputId {
    /// Index into the input vector.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// A function of time with its derivative (the derivative is used only when
/// a derivative-causality element needs the rate of a source).
pub type TimeFn = Arc<dyn Fn(f64) -> f64 + Send + Sync>;

/// What a source imposes.
#[derive(Clone)]
pub enum Source {
    /// A constant.
    Constant(f64),
    /// A function of time.
    Time(TimeFn),
    /// An external input, set for each evaluation (held over a time step).
    Input(InputId),
}

impl fmt::Debug for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Constant(v) => write!(f, "Constant({v})"),
            Source::Time(_) => write!(f, "Time(fn)"),
            Source::Input(i) => write!(f, "Input({})", i.0),
        }
    }
}

/// A nonlinear constitutive law `y = phi(x)` with its derivative and,
/// for storage, the stored energy as a function of the state.
pub trait NonlinearLaw: Send + Sync {
    /// `phi(x)`.
    fn value(&self, x: f64) -> f64;
    /// `phi'(x)`.
    fn derivative(&self, x: f64) -> f64;
    /// For storage: energy stored at state `x` (integral of phi). For R: unused.
    fn energy(&self, x: f64) -> f64;
    /// The inverse `x = phi^-1(y)` (R elements in the other causality), if known.
    fn inverse(&self, _y: f64) -> Option<f64> {
        None
    }
}

/// A constitutive law: linear with a parameter, or nonlinear.
#[derive(Clone)]
pub enum Law {
    /// I: `f = p / I`; C: `e = q / C`; R: `e = R f`.
    Linear(f64),
    /// I: `f = phi(p)`; C: `e = phi(q)`; R: `e = phi(f)` (integral causality /
    /// flow-in causality only, and outside algebraic loops).
    Nonlinear(Arc<dyn NonlinearLaw>),
}

impl fmt::Debug for Law {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Law::Linear(v) => write!(f, "Linear({v})"),
            Law::Nonlinear(_) => write!(f, "Nonlinear"),
        }
    }
}

/// What a modulus function of an MTF or MGY may read.
pub struct ModulusInput<'a> {
    /// The displacement states it declared, as duals: value and rate.
    pub displacements: &'a [Dual],
    /// The bond signals it declared (values only).
    pub signals: &'a [f64],
    /// Time, as a dual with unit rate.
    pub time: Dual,
}

/// A modulus function, written over dual numbers so its rate is exact.
pub type ModulusFn = Arc<dyn Fn(&ModulusInput<'_>) -> Dual + Send + Sync>;

/// Which signal of a bond.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variable {
    /// The effort.
    Effort,
    /// The flow.
    Flow,
}

/// A signal: the effort or flow of a bond.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Signal {
    /// The bond.
    pub bond: BondId,
    /// Effort or flow.
    pub var: Variable,
}

/// Handle of a modulus group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct GroupId(pub(crate) u32);

/// A vector-valued modulus function: reads the displacements (as duals:
/// value and rate) and time, writes all its outputs. Many MTFs can share one
/// group, so shared work (e.g. the forward kinematics behind every entry of a
/// Jacobian) is done once per evaluation.
pub type GroupFn = Arc<dyn Fn(&[Dual], Dual, &mut [Dual]) + Send + Sync>;

/// A modulus group: a function and the displacements it reads.
#[derive(Clone)]
pub struct ModulusGroup {
    /// Name, for messages.
    pub name: String,
    /// The displacements it reads, in this order.
    pub displacements: Vec<DisplacementId>,
    /// Number of outputs.
    pub outputs: usize,
    /// The function.
    pub f: GroupFn,
    /// The same function over traced numbers, if it has one: the compiler
    /// then traces it into the program instead of calling `f`.
    pub traced: Option<TracedGroupFn>,
}

impl fmt::Debug for ModulusGroup {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ModulusGroup({}, {} outputs)", self.name, self.outputs)
    }
}

/// The modulus of a TF or GY.
#[derive(Clone)]
pub enum Modulus {
    /// A constant modulus (TF, GY).
    Constant(f64),
    /// A modulated modulus (MTF, MGY).
    Modulated {
        /// The function.
        f: ModulusFn,
        /// The displacement states it reads (in this order).
        displacements: Vec<DisplacementId>,
        /// The bond signals it reads (values only; its rate may then not be needed).
        signals: Vec<Signal>,
        /// The same function over traced numbers, if it has one: the
        /// compiler then traces it into the program instead of calling `f`.
        traced: Option<TracedModulusFn>,
    },
    /// Output `index` of a modulus group (an MTF or MGY).
    Group {
        /// The group.
        group: GroupId,
        /// Which output.
        index: usize,
    },
}

impl fmt::Debug for Modulus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Modulus::Constant(v) => write!(f, "Constant({v})"),
            Modulus::Modulated { .. } => write!(f, "Modulated"),
            Modulus::Group { group, index } => write!(f, "Group({}, {index})", group.0),
        }
    }
}

/// The kind of an element and its parameters.
#[derive(Clone, Debug)]
pub enum Kind {
    /// Effort source.
    Se(Source),
    /// Flow source.
    Sf(Source),
    /// Resistor.
    R(Law),
    /// Capacitor (state: displacement q).
    C(Law),
    /// Inertia (state: momentum p).
    I(Law),
    /// Transformer (constant or modulated).
    Tf(Modulus),
    /// Gyrator (constant or modulated).
    Gy(Modulus),
    /// 0-junction: common effort, flows sum.
    Zero,
    /// 1-junction: common flow, efforts sum.
    One,
}

impl Kind {
    /// Short name: Se, Sf, R, C, I, TF, MTF, GY, MGY, 0, 1.
    pub fn short(&self) -> &'static str {
        match self {
            Kind::Se(_) => "Se",
            Kind::Sf(_) => "Sf",
            Kind::R(_) => "R",
            Kind::C(_) => "C",
            Kind::I(_) => "I",
            Kind::Tf(Modulus::Constant(_)) => "TF",
            Kind::Tf(_) => "MTF",
            Kind::Gy(Modulus::Constant(_)) => "GY",
            Kind::Gy(_) => "MGY",
            Kind::Zero => "0",
            Kind::One => "1",
        }
    }

    fn ports(&self) -> PortCount {
        match self {
            Kind::Se(_) | Kind::Sf(_) | Kind::R(_) | Kind::C(_) | Kind::I(_) => PortCount::One,
            Kind::Tf(_) | Kind::Gy(_) => PortCount::Two,
            Kind::Zero | Kind::One => PortCount::Many,
        }
    }
}

enum PortCount {
    One,
    Two,
    Many,
}

/// An element: a name and a kind.
#[derive(Clone, Debug)]
pub struct Element {
    /// Unique name.
    pub name: String,
    /// Kind and parameters.
    pub kind: Kind,
}

/// A bond between two ports; power is positive from `from` to `to`.
#[derive(Clone, Debug)]
pub struct Bond {
    /// Unique name.
    pub name: String,
    /// Where the half-arrow starts.
    pub from: Port,
    /// Where it points.
    pub to: Port,
}

/// A displacement state: `d/dt q = flow of bond`.
#[derive(Clone, Debug)]
pub struct Displacement {
    /// Unique name, e.g. "q5".
    pub name: String,
    /// The bond whose flow it integrates.
    pub bond: BondId,
}

/// An error building a graph.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// Two things with one name.
    #[error("duplicate name `{0}`")]
    DuplicateName(String),
    /// An empty name.
    #[error("a name must not be empty")]
    EmptyName,
    /// A port that does not exist or is already used.
    #[error("bond `{bond}`: {message}")]
    BadPort {
        /// The bond being added.
        bond: String,
        /// What is wrong.
        message: String,
    },
    /// An element whose ports are not all connected.
    #[error("element `{element}`: {message}")]
    Unconnected {
        /// The element.
        element: String,
        /// What is missing.
        message: String,
    },
    /// A bad parameter.
    #[error("element `{element}`: {message}")]
    BadParameter {
        /// The element.
        element: String,
        /// What is wrong.
        message: String,
    },
}

/// A bond graph under construction (and, once complete, the input of
/// [`super::causality::assign`]).
///
/// Names are looked up in hash maps and each element keeps the bonds at it,
/// so building a graph of `n` elements and bonds costs `O(n)` expected
/// time, and a lookup by name or the bonds at an element `O(1)` and
/// `O(degree)`.
#[derive(Clone, Debug, Default)]
pub struct BondGraph {
    pub(crate) elements: Vec<Element>,
    pub(crate) bonds: Vec<Bond>,
    pub(crate) displacements: Vec<Displacement>,
    pub(crate) inputs: Vec<String>,
    pub(crate) groups: Vec<ModulusGroup>,
    /// Every name given, to the thing that has it.
    names: HashMap<String, Named>,
    /// Per element, the bonds at it: (port index, bond, whether it points in).
    incident: Vec<Vec<(u8, BondId, bool)>>,
}

/// What a name in a graph names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Named {
    Element(u32),
    Bond(u32),
    Displacement(u32),
    Input(u32),
}

impl BondGraph {
    /// An empty graph.
    pub fn new() -> BondGraph {
        BondGraph::default()
    }

    fn check_name(&self, name: &str) -> Result<(), GraphError> {
        if name.is_empty() {
            Err(GraphError::EmptyName)
        } else if self.names.contains_key(name) {
            Err(GraphError::DuplicateName(name.to_owned()))
        } else {
            Ok(())
        }
    }

    /// Adds an element.
    pub fn add(&mut self, name: &str, kind: Kind) -> Result<ElementId, GraphError> {
        self.check_name(name)?;
        let bad = |message: String| GraphError::BadParameter {
            element: name.to_owned(),
            message,
        };
        match &kind {
            Kind::Se(Source::Constant(v)) | Kind::Sf(Source::Constant(v)) if !v.is_finite() => {
                return Err(bad(format!("source value must be finite, got {v}")));
            }
            Kind::R(Law::Linear(v)) if !(v.is_finite() && *v >= 0.0) => {
                return Err(bad(format!("resistance must be finite and >= 0, got {v}")));
            }
            // A negative parameter is only usable in derivative causality,
            // where it cancels a positive twin exactly (checked at compile).
            Kind::C(Law::Linear(v)) | Kind::I(Law::Linear(v)) if !(v.is_finite() && *v != 0.0) => {
                return Err(bad(format!(
                    "parameter must be finite and non-zero, got {v}"
                )));
            }
            Kind::Tf(Modulus::Constant(v)) | Kind::Gy(Modulus::Constant(v))
                if !(v.is_finite() && *v != 0.0) =>
            {
                return Err(bad(format!("modulus must be finite and non-zero, got {v}")));
            }
            Kind::Tf(Modulus::Group { group, index })
            | Kind::Gy(Modulus::Group { group, index }) => {
                match self.groups.get(group.0 as usize) {
                    Some(g) if *index < g.outputs => {}
                    _ => {
                        return Err(bad(format!(
                            "no output {index} in modulus group {}",
                            group.0
                        )));
                    }
                }
            }
            _ => {}
        }
        let id = self.elements.len() as u32;
        self.names.insert(name.to_owned(), Named::Element(id));
        self.elements.push(Element {
            name: name.to_owned(),
            kind,
        });
        self.incident.push(Vec::new());
        Ok(ElementId(id))
    }

    /// Declares an external input signal.
    pub fn add_input(&mut self, name: &str) -> Result<InputId, GraphError> {
        self.check_name(name)?;
        let id = self.inputs.len() as u32;
        self.names.insert(name.to_owned(), Named::Input(id));
        self.inputs.push(name.to_owned());
        Ok(InputId(id))
    }

    /// Connects two ports; power is positive from `from` to `to`. For a
    /// junction pass `junction.port()`: each bond takes the next port.
    pub fn bond(&mut self, name: &str, from: Port, to: Port) -> Result<BondId, GraphError> {
        self.check_name(name)?;
        let mut ends = [from, to];
        for (k, end) in ends.iter_mut().enumerate() {
            let bad = |message: String| GraphError::BadPort {
                bond: name.to_owned(),
                message,
            };
            let el = self
                .elements
                .get(end.element.index())
                .ok_or_else(|| bad("no such element".into()))?;
            let used: Vec<u8> = self.incident[end.element.index()]
                .iter()
                .map(|&(port, _, _)| port)
                .collect();
            match el.kind.ports() {
                PortCount::One => {
                    if end.index != 0 || !used.is_empty() {
                        return Err(bad(format!(
                            "one-port `{}` already has its bond (or port {} is not 0)",
                            el.name, end.index
                        )));
                    }
                }
                PortCount::Two => {
                    let want = if k == 0 { 2 } else { 1 };
                    if end.index != want {
                        return Err(bad(format!(
                            "two-port `{}`: power flows into port 1 and out of port 2, so a bond {} it must use port {want}",
                            el.name,
                            if k == 0 { "leaving" } else { "entering" }
                        )));
                    }
                    if used.contains(&end.index) {
                        return Err(bad(format!(
                            "port {} of `{}` is already used",
                            end.index, el.name
                        )));
                    }
                }
                PortCount::Many => {
                    end.index = u8::try_from(used.len()).map_err(|_| {
                        bad(format!(
                            "junction `{}` already has {} bonds, the most one takes",
                            el.name,
                            u8::MAX as usize + 1
                        ))
                    })?;
                }
            }
        }
        if ends[0].element == ends[1].element {
            return Err(GraphError::BadPort {
                bond: name.to_owned(),
                message: "a bond joins two elements, not an element to itself".into(),
            });
        }
        let id = BondId(self.bonds.len() as u32);
        self.names.insert(name.to_owned(), Named::Bond(id.0));
        self.incident[ends[0].element.index()].push((ends[0].index, id, false));
        self.incident[ends[1].element.index()].push((ends[1].index, id, true));
        self.bonds.push(Bond {
            name: name.to_owned(),
            from: ends[0],
            to: ends[1],
        });
        Ok(id)
    }

    /// Declares a displacement state: the time integral of a bond's flow
    /// (e.g. a joint angle, the integral of the joint's speed).
    pub fn add_displacement(
        &mut self,
        name: &str,
        bond: BondId,
    ) -> Result<DisplacementId, GraphError> {
        self.check_name(name)?;
        if bond.index() >= self.bonds.len() {
            return Err(GraphError::DuplicateName(format!("{name}: no such bond")));
        }
        let id = self.displacements.len() as u32;
        self.names.insert(name.to_owned(), Named::Displacement(id));
        self.displacements.push(Displacement {
            name: name.to_owned(),
            bond,
        });
        Ok(DisplacementId(id))
    }

    /// Adds a modulus group with `outputs` outputs; MTFs and MGYs use its
    /// outputs through [`Modulus::Group`]. The compiler calls `f` at every
    /// evaluation.
    pub fn add_modulus_group(
        &mut self,
        name: &str,
        displacements: Vec<DisplacementId>,
        outputs: usize,
        f: GroupFn,
    ) -> Result<GroupId, GraphError> {
        self.push_group(name, displacements, outputs, f, None)
    }

    /// As [`BondGraph::add_modulus_group`], with the same function over
    /// traced numbers too (write it once, generic over the number type, and
    /// pass both instances): the compiler traces it into the program, so it
    /// costs only the arithmetic its outputs need.
    pub fn add_traced_modulus_group(
        &mut self,
        name: &str,
        displacements: Vec<DisplacementId>,
        outputs: usize,
        f: GroupFn,
        traced: TracedGroupFn,
    ) -> Result<GroupId, GraphError> {
        self.push_group(name, displacements, outputs, f, Some(traced))
    }

    fn push_group(
        &mut self,
        name: &str,
        displacements: Vec<DisplacementId>,
        outputs: usize,
        f: GroupFn,
        traced: Option<TracedGroupFn>,
    ) -> Result<GroupId, GraphError> {
        // The displacements may be declared later (a model file declares
        // them after the elements that use the group): the compiler checks
        // that each exists.
        self.groups.push(ModulusGroup {
            name: name.to_owned(),
            displacements,
            outputs,
            f,
            traced,
        });
        Ok(GroupId(self.groups.len() as u32 - 1))
    }

    /// The modulus groups.
    pub fn groups(&self) -> &[ModulusGroup] {
        &self.groups
    }

    /// The elements.
    pub fn elements(&self) -> &[Element] {
        &self.elements
    }
    /// The bonds.
    pub fn bonds(&self) -> &[Bond] {
        &self.bonds
    }
    /// The handles of all bonds, in order.
    pub fn bond_ids(&self) -> impl Iterator<Item = BondId> + use<> {
        (0..self.bonds.len() as u32).map(BondId)
    }
    /// The displacement states.
    pub fn displacements(&self) -> &[Displacement] {
        &self.displacements
    }
    /// The input names.
    pub fn inputs(&self) -> &[String] {
        &self.inputs
    }
    /// An element by name.
    pub fn element_id(&self, name: &str) -> Option<ElementId> {
        match self.names.get(name) {
            Some(Named::Element(i)) => Some(ElementId(*i)),
            _ => None,
        }
    }
    /// A bond by name.
    pub fn bond_id(&self, name: &str) -> Option<BondId> {
        match self.names.get(name) {
            Some(Named::Bond(i)) => Some(BondId(*i)),
            _ => None,
        }
    }
    /// A displacement by name.
    pub fn displacement_id(&self, name: &str) -> Option<DisplacementId> {
        match self.names.get(name) {
            Some(Named::Displacement(i)) => Some(DisplacementId(*i)),
            _ => None,
        }
    }
    /// An input by name.
    pub fn input_id(&self, name: &str) -> Option<InputId> {
        match self.names.get(name) {
            Some(Named::Input(i)) => Some(InputId(*i)),
            _ => None,
        }
    }

    /// The bonds at an element in port order, with `true` where the bond
    /// points into it.
    pub(crate) fn bonds_at(&self, e: ElementId) -> Vec<(BondId, bool)> {
        let mut v = self.incident[e.index()].clone();
        v.sort_by_key(|x| x.0);
        v.into_iter().map(|(_, b, inward)| (b, inward)).collect()
    }

    /// Checks that every element has all its ports connected.
    pub(crate) fn check_complete(&self) -> Result<(), GraphError> {
        for (i, el) in self.elements.iter().enumerate() {
            let n = self.bonds_at(ElementId(i as u32)).len();
            let message = match el.kind.ports() {
                PortCount::One if n != 1 => "needs exactly one bond",
                PortCount::Two if n != 2 => "needs a bond on port 1 and one on port 2",
                PortCount::Many if n < 2 => "a junction needs at least two bonds",
                _ => continue,
            };
            return Err(GraphError::Unconnected {
                element: el.name.clone(),
                message: message.into(),
            });
        }
        Ok(())
    }
}

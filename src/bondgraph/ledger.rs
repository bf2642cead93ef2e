//! The energy ledger: power on every bond, energy supplied by each source,
//! dissipated by each R, stored in each C and I (from its constitutive law,
//! not by integrating power), and the balance residual
//! `supplied - dissipated - change in stored`.

use super::compile::{Model, StateKind, Workspace};
use super::graph::{BondId, ElementId, Kind, Law};

/// One accounted element: its bond, and the sign that makes `sign * e * f`
/// the power it delivers (sources) or absorbs (resistors).
#[derive(Debug, Clone, Copy)]
pub struct Entry {
    /// The element.
    pub element: ElementId,
    /// Its bond.
    pub bond: BondId,
    /// +1 or -1 by the bond's direction.
    pub sign: f64,
    /// For storage in integral causality: its state index.
    pub state: Option<usize>,
}

impl Entry {
    /// The power the element delivers (a source) or absorbs (a resistor)
    /// at its bond's `effort` and `flow`: `sign * effort * flow`.
    #[inline]
    pub fn power(&self, effort: f64, flow: f64) -> f64 {
        self.sign * effort * flow
    }
}

/// Which elements the ledger accounts for, found once per model.
#[derive(Debug, Clone)]
pub struct Accounts {
    /// Sources (power delivered is positive).
    pub sources: Vec<Entry>,
    /// Resistors (power dissipated is positive).
    pub resistors: Vec<Entry>,
    /// Storage elements: every I and C, whatever its causality.
    pub storages: Vec<Entry>,
}

impl Accounts {
    /// The accounts of a model.
    pub fn of(model: &Model) -> Accounts {
        let g = model.graph();
        let mut a = Accounts {
            sources: vec![],
            resistors: vec![],
            storages: vec![],
        };
        for (i, el) in g.elements().iter().enumerate() {
            let element = ElementId(i as u32);
            let Some(&(bond, inward)) = g.bonds_at(element).first() else {
                continue;
            };
            let into = if inward { 1.0 } else { -1.0 };
            let state = model
                .states()
                .iter()
                .position(|s| s.element == Some(element) && s.kind != StateKind::Displacement);
            let entry = |sign| Entry {
                element,
                bond,
                sign,
                state,
            };
            match el.kind {
                Kind::Se(_) | Kind::Sf(_) => a.sources.push(entry(-into)),
                Kind::R(_) => a.resistors.push(entry(into)),
                Kind::I(_) | Kind::C(_) => a.storages.push(entry(into)),
                _ => {}
            }
        }
        a
    }

    fn power(ws: &Workspace, e: &Entry) -> f64 {
        e.power(ws.effort(e.bond), ws.flow(e.bond))
    }

    /// Power delivered by each source, W (after an evaluation).
    pub fn source_powers(&self, ws: &Workspace, out: &mut [f64]) {
        for (o, e) in out.iter_mut().zip(&self.sources) {
            *o = Self::power(ws, e);
        }
    }

    /// Power dissipated by each resistor, W (after an evaluation).
    pub fn resistor_powers(&self, ws: &Workspace, out: &mut [f64]) {
        for (o, e) in out.iter_mut().zip(&self.resistors) {
            *o = Self::power(ws, e);
        }
    }

    /// Energy stored in each storage element, J, from its constitutive law:
    /// from the state in integral causality, from the bond's flow (I) or
    /// effort (C) in derivative causality (after an evaluation at `x`).
    pub fn stored(&self, model: &Model, ws: &Workspace, x: &[f64], out: &mut [f64]) {
        let g = model.graph();
        for (o, e) in out.iter_mut().zip(&self.storages) {
            let b = e.bond;
            *o = match (&g.elements()[e.element.index()].kind, e.state) {
                (Kind::I(Law::Linear(i)) | Kind::C(Law::Linear(i)), Some(k)) => {
                    x[k] * x[k] / (2.0 * i)
                }
                (Kind::I(Law::Nonlinear(l)) | Kind::C(Law::Nonlinear(l)), Some(k)) => {
                    l.energy(x[k])
                }
                (Kind::I(Law::Linear(i)), None) => 0.5 * i * ws.flow(b) * ws.flow(b),
                (Kind::C(Law::Linear(c)), None) => 0.5 * c * ws.effort(b) * ws.effort(b),
                _ => f64::NAN,
            };
        }
    }
}

/// Energy totals of a run, J, per element, with the balance residual.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Ledger {
    /// Energy delivered by each source.
    pub supplied: Vec<(String, f64)>,
    /// Energy dissipated in each resistor.
    pub dissipated: Vec<(String, f64)>,
    /// Energy stored in each storage element at the start.
    pub stored_start: Vec<(String, f64)>,
    /// Energy stored in each storage element at the end.
    pub stored_end: Vec<(String, f64)>,
}

impl Ledger {
    /// Total supplied.
    pub fn total_supplied(&self) -> f64 {
        self.supplied.iter().map(|x| x.1).sum()
    }
    /// Total dissipated.
    pub fn total_dissipated(&self) -> f64 {
        self.dissipated.iter().map(|x| x.1).sum()
    }
    /// Change in total stored energy.
    pub fn stored_change(&self) -> f64 {
        self.stored_end.iter().map(|x| x.1).sum::<f64>()
            - self.stored_start.iter().map(|x| x.1).sum::<f64>()
    }
    /// `supplied - dissipated - change in stored`: zero for an exact solution.
    pub fn residual(&self) -> f64 {
        self.total_supplied() - self.total_dissipated() - self.stored_change()
    }
    /// The largest energy that moved, the scale to judge the residual against.
    pub fn scale(&self) -> f64 {
        self.supplied
            .iter()
            .chain(&self.dissipated)
            .map(|x| x.1.abs())
            .chain(
                self.stored_start
                    .iter()
                    .zip(&self.stored_end)
                    .map(|(a, b)| (b.1 - a.1).abs()),
            )
            .fold(0.0, f64::max)
    }
}

impl std::fmt::Display for Ledger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "energy ledger (J)")?;
        for (n, v) in &self.supplied {
            writeln!(f, "  supplied    {n:<24} {v:>16.9e}")?;
        }
        for (n, v) in &self.dissipated {
            writeln!(f, "  dissipated  {n:<24} {v:>16.9e}")?;
        }
        for ((n, a), (_, b)) in self.stored_start.iter().zip(&self.stored_end) {
            writeln!(f, "  stored      {n:<24} {a:>16.9e} -> {b:>16.9e}")?;
        }
        writeln!(
            f,
            "  residual (supplied - dissipated - change in stored): {:.3e} ({:.3e} of the largest flow of energy)",
            self.residual(),
            self.residual() / self.scale().max(f64::MIN_POSITIVE)
        )
    }
}

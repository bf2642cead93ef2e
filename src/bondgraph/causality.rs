//! Causality: the Sequential Causality Assignment Procedure (SCAP).
//!
//! 1. Sources take their fixed causality, propagated through the junction,
//!    TF and GY rules.
//! 2. Storage elements, in the order they were added, take integral
//!    causality where their bond is still free, each propagated at once;
//!    those the propagation already forced are left in derivative causality.
//! 3. R elements take resistance causality (`e = R f`) where still free.
//! 4. Bonds still free (zero-order causal paths) take an arbitrary choice.
//!
//! Every choice is propagated before the next one; a contradiction is a
//! causal conflict, reported with the element and its bonds.

use super::graph::{BondGraph, BondId, ElementId, Kind};

/// Which end of a bond sets its effort (the other end sets its flow).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// The element the half-arrow starts at.
    From,
    /// The element the half-arrow points to.
    To,
}

/// A causal conflict or an incomplete graph.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CausalityError {
    /// The graph is not complete.
    #[error(transparent)]
    Graph(#[from] super::graph::GraphError),
    /// Two causal constraints contradict each other.
    #[error("causal conflict at {kind} `{element}` (bonds {bonds}): {message}")]
    Conflict {
        /// Kind of the element, e.g. "0-junction".
        kind: String,
        /// Its name.
        element: String,
        /// Names of its bonds.
        bonds: String,
        /// What contradicts.
        message: String,
    },
}

/// The causality of every bond, and what the procedure had to accept.
#[derive(Debug, Clone, PartialEq)]
pub struct Causality {
    /// For each bond, which end sets the effort.
    pub effort_by: Vec<End>,
    /// Storage elements left in derivative causality, in the order found.
    pub derivative: Vec<ElementId>,
    /// Bonds whose causality was an arbitrary choice in step 4.
    pub arbitrary: Vec<BondId>,
}

impl Causality {
    /// Whether element `e` sets the effort on bond `b` (which must touch it).
    pub fn sets_effort(&self, g: &BondGraph, e: ElementId, b: BondId) -> bool {
        let bond = &g.bonds[b.index()];
        match self.effort_by[b.index()] {
            End::From => bond.from.element == e,
            End::To => bond.to.element == e,
        }
    }
}

struct Scap<'g> {
    g: &'g BondGraph,
    effort_by: Vec<Option<End>>,
    at: Vec<Vec<(BondId, bool)>>,
}

impl Scap<'_> {
    fn end_of(&self, b: BondId, e: ElementId) -> End {
        if self.g.bonds[b.index()].from.element == e {
            End::From
        } else {
            End::To
        }
    }

    fn other_end(&self, b: BondId, e: ElementId) -> ElementId {
        let bond = &self.g.bonds[b.index()];
        if bond.from.element == e {
            bond.to.element
        } else {
            bond.from.element
        }
    }

    /// `Some(true)` if `e` sets the effort on `b`, `None` if unassigned.
    fn sets(&self, e: ElementId, b: BondId) -> Option<bool> {
        self.effort_by[b.index()].map(|end| end == self.end_of(b, e))
    }

    fn conflict(&self, e: ElementId, message: impl Into<String>) -> CausalityError {
        let el = &self.g.elements[e.index()];
        let kind = match el.kind {
            Kind::Zero => "0-junction".to_owned(),
            Kind::One => "1-junction".to_owned(),
            ref k => k.short().to_owned(),
        };
        CausalityError::Conflict {
            kind,
            element: el.name.clone(),
            bonds: self.at[e.index()]
                .iter()
                .map(|(b, _)| format!("`{}`", self.g.bonds[b.index()].name))
                .collect::<Vec<_>>()
                .join(", "),
            message: message.into(),
        }
    }

    /// Assigns bond `b` so that `e` sets its effort (or not), then propagates.
    fn assign(&mut self, b: BondId, e: ElementId, e_sets: bool) -> Result<(), CausalityError> {
        let mut work = vec![(b, e, e_sets)];
        while let Some((b, e, e_sets)) = work.pop() {
            let end = self.end_of(b, e);
            let want = if e_sets {
                end
            } else if end == End::From {
                End::To
            } else {
                End::From
            };
            match self.effort_by[b.index()] {
                Some(have) if have == want => continue,
                Some(_) => {
                    return Err(self.conflict(
                        e,
                        format!(
                            "bond `{}` is already causal the other way",
                            self.g.bonds[b.index()].name
                        ),
                    ));
                }
                None => self.effort_by[b.index()] = Some(want),
            }
            let bond = &self.g.bonds[b.index()];
            for el in [bond.from.element, bond.to.element] {
                self.propagate(el, &mut work)?;
            }
        }
        Ok(())
    }

    fn propagate(
        &self,
        e: ElementId,
        work: &mut Vec<(BondId, ElementId, bool)>,
    ) -> Result<(), CausalityError> {
        let bonds: Vec<BondId> = self.at[e.index()].iter().map(|x| x.0).collect();
        let states: Vec<Option<bool>> = bonds.iter().map(|b| self.sets(e, *b)).collect();
        match self.g.elements[e.index()].kind {
            Kind::Tf(_) => {
                if let (Some(s), None) = (states[0], states[1]) {
                    work.push((bonds[1], e, !s));
                } else if let (None, Some(s)) = (states[0], states[1]) {
                    work.push((bonds[0], e, !s));
                } else if let (Some(a), Some(b)) = (states[0], states[1])
                    && a == b
                {
                    return Err(self.conflict(e, "a transformer must pass effort through: it sets effort on exactly one port"));
                }
            }
            Kind::Gy(_) => {
                if let (Some(s), None) = (states[0], states[1]) {
                    work.push((bonds[1], e, s));
                } else if let (None, Some(s)) = (states[0], states[1]) {
                    work.push((bonds[0], e, s));
                } else if let (Some(a), Some(b)) = (states[0], states[1])
                    && a != b
                {
                    return Err(
                        self.conflict(e, "a gyrator sets effort on both ports or on neither")
                    );
                }
            }
            // 0-junction: exactly one bond brings the effort in (the junction
            // does not set it); 1-junction: exactly one bond brings the flow
            // in (the junction sets its effort).
            Kind::Zero | Kind::One => {
                let special = matches!(self.g.elements[e.index()].kind, Kind::One);
                let n_special = states.iter().filter(|s| **s == Some(special)).count();
                let n_other = states.iter().filter(|s| **s == Some(!special)).count();
                let n_free = states.iter().filter(|s| s.is_none()).count();
                let what = if special { "flow" } else { "effort" };
                if n_special > 1 {
                    return Err(
                        self.conflict(e, format!("more than one bond imposes the common {what}"))
                    );
                }
                if n_special == 0 && n_free == 0 {
                    return Err(self.conflict(e, format!("no bond imposes the common {what}")));
                }
                for (b, s) in bonds.iter().zip(&states) {
                    if s.is_none() {
                        if n_special == 1 {
                            work.push((*b, e, !special));
                        } else if n_free == 1 && n_other == bonds.len() - 1 {
                            work.push((*b, e, special));
                        }
                    }
                }
            }
            // A source overruled: the element at the bond's other end forced
            // it, so name that one (typically the junction with two sources).
            Kind::Se(_) if states[0] == Some(false) => {
                return Err(self.conflict(
                    self.other_end(bonds[0], e),
                    format!(
                        "effort source `{}` cannot set its effort: another bond already imposes it",
                        self.g.elements[e.index()].name
                    ),
                ));
            }
            Kind::Sf(_) if states[0] == Some(true) => {
                return Err(self.conflict(
                    self.other_end(bonds[0], e),
                    format!(
                        "flow source `{}` cannot set its flow: another bond already imposes it",
                        self.g.elements[e.index()].name
                    ),
                ));
            }
            _ => {}
        }
        Ok(())
    }
}

/// Assigns causality to a complete graph by SCAP.
pub fn assign(g: &BondGraph) -> Result<Causality, CausalityError> {
    g.check_complete()?;
    let at = (0..g.elements.len())
        .map(|i| g.bonds_at(ElementId(i as u32)))
        .collect();
    let mut s = Scap {
        g,
        effort_by: vec![None; g.bonds.len()],
        at,
    };
    let ids: Vec<ElementId> = (0..g.elements.len()).map(|i| ElementId(i as u32)).collect();
    // 1. Sources.
    for &e in &ids {
        let b = match g.elements[e.index()].kind {
            Kind::Se(_) | Kind::Sf(_) => s.at[e.index()][0].0,
            _ => continue,
        };
        let sets = matches!(g.elements[e.index()].kind, Kind::Se(_));
        s.assign(b, e, sets)?;
    }
    // 2. Storage, preferring integral causality.
    let mut derivative = Vec::new();
    for &e in &ids {
        let integral_sets = match g.elements[e.index()].kind {
            Kind::I(_) => false,
            Kind::C(_) => true,
            _ => continue,
        };
        let b = s.at[e.index()][0].0;
        match s.sets(e, b) {
            None => s.assign(b, e, integral_sets)?,
            Some(x) if x != integral_sets => derivative.push(e),
            Some(_) => {}
        }
    }
    // 3. Resistors: e = R f where free.
    for &e in &ids {
        if let Kind::R(_) = g.elements[e.index()].kind {
            let b = s.at[e.index()][0].0;
            if s.sets(e, b).is_none() {
                s.assign(b, e, true)?;
            }
        }
    }
    // 4. Whatever is left.
    let mut arbitrary = Vec::new();
    for b in 0..g.bonds.len() {
        if s.effort_by[b].is_none() {
            let id = BondId(b as u32);
            arbitrary.push(id);
            let e = g.bonds[b].from.element;
            s.assign(id, e, true)?;
        }
    }
    Ok(Causality {
        effort_by: s
            .effort_by
            .into_iter()
            .map(|x| x.expect("all assigned"))
            .collect(),
        derivative,
        arbitrary,
    })
}

//! Graphviz DOT of a bond graph with power half-arrows and causal strokes.
//!
//! Each bond is an edge from `from` to `to` with a half arrowhead (the power
//! direction) and a perpendicular stroke (`tee`) at the end where the effort
//! is imposed on the element, i.e. away from the element that sets it.

use std::fmt::Write as _;

use super::causality::End;
use super::compile::Model;

fn quote(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// The DOT text of a compiled model (with its causality).
pub fn to_dot(model: &Model) -> String {
    let g = model.graph();
    let c = model.causality();
    let mut s = String::from(
        "digraph bondgraph {\n  rankdir=LR;\n  node [shape=plaintext, fontname=\"Helvetica\"];\n  edge [fontname=\"Helvetica\", fontsize=9];\n",
    );
    for (i, el) in g.elements().iter().enumerate() {
        let derivative = c.derivative.iter().any(|e| e.index() == i);
        let label = format!(
            "{}:{}{}",
            el.kind.short(),
            el.name,
            if derivative { " (derivative)" } else { "" }
        );
        let _ = writeln!(
            s,
            "  e{i} [label={}{}];",
            quote(&label),
            if derivative { ", fontcolor=red" } else { "" }
        );
    }
    for (i, b) in g.bonds().iter().enumerate() {
        // The stroke sits at the end that receives the effort.
        let (head, tail) = match c.effort_by[i] {
            End::From => ("lnormaltee", "none"),
            End::To => ("lnormal", "tee"),
        };
        let _ = writeln!(
            s,
            "  e{} -> e{} [label={}, dir=both, arrowhead={head}, arrowtail={tail}];",
            b.from.element.index(),
            b.to.element.index(),
            quote(&b.name)
        );
    }
    s.push_str("}\n");
    s
}

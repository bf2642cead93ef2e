//! A general bond-graph engine. It knows nothing of arms: users model their
//! own electromechanical systems with it.
//!
//! The stages, named after what they do:
//! [`graph`] (elements and bonds) -> [`causality::assign`] (SCAP) ->
//! [`compile::Model::compile`] (an evaluation order, derivative causality and
//! algebraic loops solved as one small linear system per evaluation) ->
//! [`program`] (the order lowered to a flat program over f64 registers) ->
//! [`integrate`] (RK4, semi-implicit Euler, adaptive DOPRI5) ->
//! [`ledger`] (energy supplied, dissipated, stored, and the residual).
//! [`mod@file`] reads a model file ([`mod@write`] writes a graph as one, with
//! [`symbolic`] numbers for its moduli), [`run`] runs one on its own, [`dot`]
//! draws the graph.

pub mod causality;
pub mod compile;
pub mod dot;
pub mod dual;
pub mod expr;
pub mod file;
pub mod graph;
pub mod integrate;
pub mod ledger;
pub mod linear;
pub mod program;
pub mod reference;
pub mod run;
pub mod simulate;
pub mod stability;
pub mod symbolic;
pub mod trace;
pub mod waveform;
pub mod write;

pub use compile::{
    CUT_WIDTH, FormCosts, Model, ModelBatch, SPARSE_MIN_UNKNOWNS, SystemForm, Workspace,
};
pub use dual::Dual;
pub use graph::{
    BondGraph, BondId, DisplacementId, ElementId, InputId, Kind, Law, Modulus, Source,
};
pub use program::{Execution, Factorization, NATIVE_AFTER, ProgramStats};
pub use trace::{Sym, TracedGroupFn, TracedInput, TracedModulusFn};

//! The bond graph of joints V and VI (the paper's Figure 3): the generated
//! graph of [`crate::robot::bondgraph`] for the arm's robot, with the
//! paper's names for its states.
//!
//! On this arm the storage rule picks rod 5's `Izz` for joint V and rod 6's
//! `Izz` for joint VI (each component's flow is exactly its joint's speed),
//! so the states are the paper's `p1 = I5zz q5_dot`, `p5 = I6zz q6_dot`,
//! `p65 = Le i5`, `p74 = Le i6` and the two angles.

use super::params::{ArmParams, LoadMode};
use crate::robot::bondgraph::{RobotGraph, RobotGraphError};

/// The arm's graph in one load mode.
pub fn for_mode(params: &ArmParams, mode: LoadMode) -> Result<RobotGraph, RobotGraphError> {
    RobotGraph::build(super::robot(params, mode)?, params.gravity)
}

/// The paper's state names with their indices in the graph's state vector:
/// `p1`, `p5` (the joints' momenta), `p65`, `p74` (the windings' flux linkages).
pub fn paper_states(g: &RobotGraph) -> Vec<(&'static str, usize)> {
    let mut v = Vec::new();
    if let [a, b] = g.joints.as_slice() {
        v.push(("p1", a.momentum_state));
        v.push(("p5", b.momentum_state));
        if let (Some(i5), Some(i6)) = (a.current_state, b.current_state) {
            v.push(("p65", i5));
            v.push(("p74", i6));
        }
    }
    v
}

/// A state index by the paper's name (`p1`, `p5`, `p65`, `p74`) or the model's.
pub fn state(g: &RobotGraph, name: &str) -> Option<usize> {
    paper_states(g)
        .into_iter()
        .find(|(n, _)| *n == name)
        .map(|x| x.1)
        .or_else(|| g.model.state_index(name))
}

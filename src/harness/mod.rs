//! Trajectories, the shared controller, the engines behind one trait, and
//! the run loop that drives them.

pub mod bondgraph_engine;
pub mod controller;
pub mod engine;
pub mod mujoco_engine;
pub mod trajectory;

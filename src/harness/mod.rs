//! The generic harness: trajectories, the shared controller, the engines
//! behind one trait, the scenario that compiles a robot's models once and
//! hands out engines, the comparison and the verification matrix,
//! convergence and inverse dynamics, recordings, plots and the benchmark
//! timing. Nothing here knows the paper's arm: the `arm` room is a client
//! of this one, never the other way.

pub mod analysis;
#[cfg(feature = "record")]
pub mod bench;
pub mod bondgraph_engine;
pub mod compare;
pub mod controller;
pub mod diagnose;
pub mod engine;
pub mod fit;
pub mod mjcf_input;
pub mod mujoco_engine;
pub mod plot;
#[cfg(feature = "record")]
pub mod record;
pub mod scenario;
pub mod shard;
pub mod trajectory;
pub mod user_model;
pub mod verify;
pub mod versions;
